"""Generalized-force elements: passive forces that act on one coordinate.

A model file's ``[[forces]]`` (docs/models.md) lists them; each acts on one
independent coordinate ``q`` (rad or m) with speed ``qd`` (rad/s or m/s) and
gives a generalized force (N m on a rotational coordinate, N on a translational
one). The kernel adds them to the muscles' ``R F`` wherever the skeleton is
integrated (:func:`nmsim.simulation.integrators.split.split_step`, Radau), and the
controllers and static optimization subtract them from the torque the muscles must
give (the controller knows the model's passive elements as it knows its skeleton).

Types, written as OpenSim 4.6 computes them, in SI units (OpenSim's rotational
properties are per degree; the importer converts them):

- ``coordinate_limit``: OpenSim's ``CoordinateLimitForce``,
  ``f = -K_up s_up (q - q_up) + K_lo s_lo (q_lo - q) - c (s_up + s_lo) qd``
  with ``s_up = step((q - q_up) / t)`` and ``s_lo = 1 - step((q - q_lo + t) / t)``,
  ``step(x) = x^3 (10 - 15 x + 6 x^2)`` clamped to [0, 1] (Simbody's
  ``Function::Step``), ``t`` the transition. OpenSim writes the damping term as
  ``-c (K_up(q)/K_up + K_lo(q)/K_lo) qd``, which is the same where a stiffness
  is non-zero; here it stays defined when one is zero.
- ``spring``: OpenSim's ``SpringGeneralizedForce``, ``f = -k (q - q_0) - c qd``.

**Ideal actuators** (``[[actuators]]``, :class:`Actuator`): OpenSim's
``CoordinateActuator``, a generalized force ``optimal_force x control`` on one
coordinate, the control within ``[min_control, max_control]`` (infinite bounds
allowed). The force-sharing QP shares the torque over the muscles and the
actuators: an actuator's variable is its control (its force over its optimal
force), its term is the control squared under every criterion (CMC's and SO's
``sum control^2`` under activation-squared; ``(F / optimal force)^2`` under the
paper's criteria), its bounds its control bounds. The control is held over the
control step like an excitation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
from numba import njit

#: Force type names in code order (the packed table's TYPE column).
FORCE_TYPES = ("coordinate_limit", "spring")
COORDINATE_LIMIT, SPRING = range(len(FORCE_TYPES))

#: Each type's parameters, in the packed table's order, and their units on a
#: rotational coordinate (a translational one: m for rad, N for N m).
FORCE_PARAMETERS = {
    "coordinate_limit": {"upper_stiffness": "N m/rad", "upper_limit": "rad", "lower_stiffness": "N m/rad",
                         "lower_limit": "rad", "damping": "N m s/rad", "transition": "rad"},
    "spring": {"stiffness": "N m/rad", "rest_value": "rad", "viscosity": "N m s/rad"},
}

#: Columns of the packed table: type code, coordinate index (the independent q), parameters.
TYPE, COORD, P0 = 0, 1, 2
N_COLUMNS = P0 + max(len(p) for p in FORCE_PARAMETERS.values())


@dataclass(frozen=True)
class GeneralizedForce:
    """One ``[[forces]]`` element: ``name``, ``type`` (:data:`FORCE_TYPES`), the
    ``coordinate`` it acts on and its ``params`` (:data:`FORCE_PARAMETERS`, SI)."""

    name: str
    type: str
    coordinate: str
    params: object = field(default_factory=dict)

    def __post_init__(self):
        if self.type not in FORCE_PARAMETERS:
            raise ValueError(f"force {self.name!r}: type {self.type!r} is not one of {', '.join(FORCE_TYPES)}")
        want = FORCE_PARAMETERS[self.type]
        got = {str(k): float(v) for k, v in dict(self.params).items()}
        missing = [k for k in want if k not in got]
        unknown = [k for k in got if k not in want]
        if missing or unknown:
            raise ValueError(f"force {self.name!r} ({self.type}): "
                             + "; ".join(s for s in (f"missing {', '.join(missing)}" if missing else "",
                                                     f"unknown {', '.join(unknown)}" if unknown else "") if s))
        bad = [k for k, v in got.items() if not math.isfinite(v)]
        if bad:
            raise ValueError(f"force {self.name!r}: {', '.join(bad)} must be finite")
        if self.type == "coordinate_limit":
            if got["transition"] <= 0:
                raise ValueError(f"force {self.name!r}: transition must be > 0, got {got['transition']!r}")
            if got["lower_limit"] > got["upper_limit"]:
                raise ValueError(f"force {self.name!r}: lower_limit {got['lower_limit']!r} is above "
                                 f"upper_limit {got['upper_limit']!r}")
        object.__setattr__(self, "params", MappingProxyType(got))

    def row(self, index: int) -> np.ndarray:
        """The packed row of this element acting on independent coordinate ``index``."""
        r = np.zeros(N_COLUMNS)
        r[TYPE], r[COORD] = FORCE_TYPES.index(self.type), index
        for k, name in enumerate(FORCE_PARAMETERS[self.type]):
            r[P0 + k] = self.params[name]
        return r


@dataclass(frozen=True)
class Actuator:
    """One ``[[actuators]]`` element: a CoordinateActuator ``name`` on ``coordinate``,
    ``optimal_force`` (N m or N per unit control, > 0) and the control's bounds."""

    name: str
    coordinate: str
    optimal_force: float
    min_control: float = -math.inf
    max_control: float = math.inf
    type: str = "coordinate"

    def __post_init__(self):
        if self.type != "coordinate":
            raise ValueError(f"actuator {self.name!r}: type {self.type!r} is not supported (only 'coordinate')")
        f, lo, hi = float(self.optimal_force), float(self.min_control), float(self.max_control)
        if not (math.isfinite(f) and f > 0):
            raise ValueError(f"actuator {self.name!r}: optimal_force must be finite and > 0, got {self.optimal_force!r}")
        if math.isnan(lo) or math.isnan(hi) or not lo < hi or lo == math.inf or hi == -math.inf:
            raise ValueError(f"actuator {self.name!r}: need min_control < max_control, got [{lo!r}, {hi!r}]")
        for k, v in (("optimal_force", f), ("min_control", lo), ("max_control", hi)):
            object.__setattr__(self, k, v)


#: Columns of the packed actuator table: coordinate index, optimal force, control bounds.
A_COORD, A_FORCE, A_MIN, A_MAX = range(4)


def _pack(items, coordinate_names, what, width, row) -> np.ndarray:
    """The read-only (len(items), width) float64 table of ``row(item, index)``, index the
    item's coordinate among ``coordinate_names``; ValueError (one line) for an item on a
    coordinate that is not one of them (dependent, locked or unknown)."""
    names = list(coordinate_names)
    rows = []
    for it in items:
        if it.coordinate not in names:
            raise ValueError(f"{what} {it.name!r}: coordinate {it.coordinate!r} is not an independent coordinate "
                             f"of the model ({', '.join(names)})")
        rows.append(row(it, names.index(it.coordinate)))
    table = np.array(rows, dtype=np.float64).reshape(len(rows), width)
    table.setflags(write=False)
    return table


def pack_actuators(actuators, coordinate_names) -> np.ndarray:
    """The (n_actuators, 4) table of ``actuators``: ``[index, optimal_force, min_control,
    max_control]`` (:func:`_pack`)."""
    return _pack(actuators, coordinate_names, "actuator", 4,
                 lambda a, k: [k, a.optimal_force, a.min_control, a.max_control])


def pack_forces(forces, coordinate_names) -> np.ndarray:
    """The (n_forces, :data:`N_COLUMNS`) table of ``forces`` (:func:`_pack`, rows
    :meth:`GeneralizedForce.row`)."""
    return _pack(forces, coordinate_names, "force", N_COLUMNS, lambda f, k: f.row(k))


# --------------------------------------------------------------------------- compiled laws

_JIT = dict(cache=True, error_model="numpy", _nrt=False)


@njit(**_JIT)
def smooth_step(x):
    """Simbody's quintic step: 0 for x <= 0, 1 for x >= 1, ``x^3 (10 - 15 x + 6 x^2)`` between."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    return x * x * x * (10.0 + x * (6.0 * x - 15.0))


@njit(**_JIT)
def coordinate_limit_force(q, qd, k_up, q_up, k_lo, q_lo, damping, transition):
    """OpenSim's CoordinateLimitForce (module docstring), N m or N: stiffnesses N m/rad
    or N/m, limits and transition rad or m, damping N m s/rad or N s/m."""
    s_up = smooth_step((q - q_up) / transition)
    s_lo = 1.0 - smooth_step((q - q_lo + transition) / transition)
    return -k_up * s_up * (q - q_up) + k_lo * s_lo * (q_lo - q) - damping * (s_up + s_lo) * qd


@njit(**_JIT)
def spring_force(q, qd, stiffness, rest_value, viscosity):
    """OpenSim's SpringGeneralizedForce, ``-k (q - q_0) - c qd`` (N m or N)."""
    return -stiffness * (q - rest_value) - viscosity * qd


@njit(**_JIT)
def add_generalized_forces(table, q, qd, sign, out):
    """``out[c] += sign * f_e(q_c, qd_c)`` for each element e of the packed ``table``
    (:func:`pack_forces`) on its coordinate c; N m or N. A table of no rows does nothing."""
    for e in range(table.shape[0]):
        r = table[e]
        c = int(r[COORD])
        if int(r[TYPE]) == COORDINATE_LIMIT:
            f = coordinate_limit_force(q[c], qd[c], r[P0], r[P0 + 1], r[P0 + 2], r[P0 + 3], r[P0 + 4], r[P0 + 5])
        elif int(r[TYPE]) == SPRING:
            f = spring_force(q[c], qd[c], r[P0], r[P0 + 1], r[P0 + 2])
        else:
            f = math.nan     # no law: the run stops on a non-finite state, never a substitute
        out[c] += sign * f


@njit(**_JIT)
def add_actuator_forces(table, controls, out):
    """``out[c] += optimal_force * control`` for each actuator of the packed ``table``
    (:func:`pack_actuators`); N m or N."""
    for k in range(table.shape[0]):
        out[int(table[k, A_COORD])] += table[k, A_FORCE] * controls[k]


@njit(**_JIT)
def fill_actuator_terms(table, nm, w, c, lb, ub, A):
    """The actuators' entries of the force-sharing QP after the ``nm`` muscles' (module
    docstring): term ``control^2`` (w = 1, c = 0), bounds the control bounds, and column
    ``nm + k`` of A the optimal force (N m or N) on the actuator's coordinate."""
    for k in range(table.shape[0]):
        col = nm + k
        w[col], c[col] = 1.0, 0.0
        lb[col], ub[col] = table[k, A_MIN], table[k, A_MAX]
        for j in range(A.shape[0]):
            A[j, col] = 0.0
        A[int(table[k, A_COORD]), col] = table[k, A_FORCE]


def generalized_forces(forces, coordinate_names, q, qd) -> np.ndarray:
    """The elements' generalized forces (n_coordinates,), N m or N, at ``q``, ``qd``."""
    table = pack_forces(forces, coordinate_names)
    out = np.zeros(len(coordinate_names))
    add_generalized_forces(table, np.asarray(q, dtype=float), np.asarray(qd, dtype=float), 1.0, out)
    return out
