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

**Path forces** (``[[forces]]`` with a ``path`` instead of a ``coordinate``,
:class:`PathForce`): an element pulling along a path of its own, fitted like a
muscle's (lmt(q), R(q) = -d lmt/dq, :mod:`nmsim.geometry.paths`), whose tension T (N)
gives the generalized forces ``R T``:

- ``path_spring``: OpenSim's ``PathSpring``,
  ``T = k max(0, l - l_0) (1 + c dl/dt)``, k N/m, l_0 m, c s/m, the path's lengthening
  speed ``dl/dt = -R^T qd``. As in OpenSim the tension is not clamped: a path shortening
  faster than 1/c pushes.

**Ideal actuators** (``[[actuators]]``, :class:`Actuator`): OpenSim's
``CoordinateActuator`` (a generalized force ``optimal_force x control`` on one
coordinate), ``PointActuator`` and ``TorqueActuator`` (a force at a body's point or a
torque on a body, their generalized forces the wrench's virtual work at the current q),
``PathActuator`` (a tension ``optimal_force x control`` along a path of its own, fitted as
a path force's: generalized forces ``R T``),
the control within ``[min_control, max_control]`` (infinite bounds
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

from nmsim._nonliteral import FALSE
from nmsim.geometry.paths import path_eval
from nmsim.skeleton.reduction import make_reduction_workspace, reduced_wrench_forces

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


def _checked_params(name, kind, params, laws) -> dict:
    """``params`` as ``{name: float}`` when they are exactly those of the law ``kind`` of
    ``laws`` (:data:`FORCE_PARAMETERS`, :data:`PATH_FORCE_PARAMETERS`) and finite; else one
    ValueError line naming the force."""
    if kind not in laws:
        raise ValueError(f"force {name!r}: type {kind!r} is not one of {', '.join(laws)}")
    want = laws[kind]
    got = {str(k): float(v) for k, v in dict(params).items()}
    missing = [k for k in want if k not in got]
    unknown = [k for k in got if k not in want]
    if missing or unknown:
        raise ValueError(f"force {name!r} ({kind}): "
                         + "; ".join(s for s in (f"missing {', '.join(missing)}" if missing else "",
                                                 f"unknown {', '.join(unknown)}" if unknown else "") if s))
    bad = [k for k, v in got.items() if not math.isfinite(v)]
    if bad:
        raise ValueError(f"force {name!r}: {', '.join(bad)} must be finite")
    return got


@dataclass(frozen=True)
class GeneralizedForce:
    """One ``[[forces]]`` element: ``name``, ``type`` (:data:`FORCE_TYPES`), the
    ``coordinate`` it acts on and its ``params`` (:data:`FORCE_PARAMETERS`, SI)."""

    name: str
    type: str
    coordinate: str
    params: object = field(default_factory=dict)

    def __post_init__(self):
        got = _checked_params(self.name, self.type, self.params, FORCE_PARAMETERS)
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


#: Path-force types (the packed path-force table's PF_TYPE column) and their
#: parameters, SI, in that table's order.
PATH_FORCE_TYPES = ("path_spring",)
PATH_SPRING = 0
#: The PF_TYPE of a path actuator's row (its path is in the same table; its force is the actuator's).
PATH_OF_ACTUATOR = -1
PATH_FORCE_PARAMETERS = {"path_spring": {"stiffness": "N/m", "resting_length": "m", "dissipation": "s/m"}}
PF_TYPE, PF_P0 = 0, 1
N_PF_COLUMNS = PF_P0 + max(len(p) for p in PATH_FORCE_PARAMETERS.values())


@dataclass(frozen=True)
class PathForce:
    """One ``[[forces]]`` element with a path of its own: ``name``, ``type``
    (:data:`PATH_FORCE_TYPES`), ``path`` (a muscle's path kind,
    :class:`nmsim.models.model.PolynomialPath` or ``ConstantPath``) and ``params``
    (:data:`PATH_FORCE_PARAMETERS`, SI: stiffness and resting length >= 0)."""

    name: str
    type: str
    path: object
    params: object = field(default_factory=dict)

    def __post_init__(self):
        got = _checked_params(self.name, self.type, self.params, PATH_FORCE_PARAMETERS)
        neg = [k for k in ("stiffness", "resting_length") if got[k] < 0]
        if neg:
            raise ValueError(f"force {self.name!r}: {', '.join(neg)} must be >= 0")
        object.__setattr__(self, "params", MappingProxyType(got))

    def row(self) -> np.ndarray:
        """The packed row of this element (its path is row ``k`` of the model's path-force table)."""
        r = np.zeros(N_PF_COLUMNS)
        r[PF_TYPE] = PATH_FORCE_TYPES.index(self.type)
        for k, name in enumerate(PATH_FORCE_PARAMETERS[self.type]):
            r[PF_P0 + k] = self.params[name]
        return r


def pack_path_forces(path_forces, n_path_actuators=0) -> np.ndarray:
    """The read-only (n_path_forces + ``n_path_actuators``, :data:`N_PF_COLUMNS`) table of
    ``path_forces``, then a row of type :data:`PATH_OF_ACTUATOR` per path actuator (the rows
    of :attr:`nmsim.Model.path_force_table`)."""
    rows = [f.row() for f in path_forces] + [np.r_[PATH_OF_ACTUATOR, np.zeros(N_PF_COLUMNS - 1)]] * n_path_actuators
    table = np.array(rows, dtype=np.float64).reshape(len(rows), N_PF_COLUMNS)
    table.setflags(write=False)
    return table


#: Actuator types (the packed table's A_TYPE column): OpenSim's CoordinateActuator,
#: PointActuator, TorqueActuator and PathActuator.
ACTUATOR_TYPES = ("coordinate", "point", "torque", "path")
ACT_COORDINATE, ACT_POINT, ACT_TORQUE, ACT_PATH = range(len(ACTUATOR_TYPES))


def _vec3(name, what, v):
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"actuator {name!r}: {what} must be 3 finite numbers, got {v!r}")
    return tuple(float(x) for x in a)


@dataclass(frozen=True)
class Actuator:
    """One ``[[actuators]]`` element, an ideal actuator of ``optimal_force`` (> 0) per unit
    control, the control within ``[min_control, max_control]``, of ``type``
    (:data:`ACTUATOR_TYPES`), as OpenSim 4.6 applies them:

    - ``coordinate`` (CoordinateActuator): a generalized force ``optimal_force x control``
      (N m or N) on ``coordinate``;
    - ``point`` (PointActuator): a force ``optimal_force x control`` (N) along the unit
      ``direction`` (normalized, as OpenSim's ``UnitVec3``), in the ground frame if
      ``force_is_global`` else in ``body``'s frame, applied at ``point`` (m) of ``body``
      (the point in the ground frame if ``point_is_global``: the body's point that is there);
    - ``torque`` (TorqueActuator): a torque ``optimal_force x control`` (N m) about the
      unit ``direction`` (its ``axis``; in the ground frame if ``force_is_global``, its
      ``torque_is_global``, else in ``body``'s frame) on ``body`` (its bodyA), and the
      opposite torque on ``body_b`` (``"ground"``: none);
    - ``path`` (PathActuator): a tension ``optimal_force x control`` (N) along ``path`` (a
      muscle's path kind), whose generalized forces are ``R(q) T``.

    ``body`` and ``body_b`` name a model frame (:attr:`nmsim.Model.frame_names`)."""

    name: str
    coordinate: str
    optimal_force: float
    min_control: float = -math.inf
    max_control: float = math.inf
    type: str = "coordinate"
    body: str = ""
    point: tuple = (0.0, 0.0, 0.0)
    point_is_global: bool = False
    direction: tuple = (1.0, 0.0, 0.0)
    force_is_global: bool = True
    body_b: str = "ground"
    path: object = None

    def __post_init__(self):
        if self.type not in ACTUATOR_TYPES:
            raise ValueError(f"actuator {self.name!r}: type {self.type!r} is not one of {', '.join(ACTUATOR_TYPES)}")
        f, lo, hi = float(self.optimal_force), float(self.min_control), float(self.max_control)
        if not (math.isfinite(f) and f > 0):
            raise ValueError(f"actuator {self.name!r}: optimal_force must be finite and > 0, got {self.optimal_force!r}")
        if math.isnan(lo) or math.isnan(hi) or not lo < hi or lo == math.inf or hi == -math.inf:
            raise ValueError(f"actuator {self.name!r}: need min_control < max_control, got [{lo!r}, {hi!r}]")
        for k, v in (("optimal_force", f), ("min_control", lo), ("max_control", hi)):
            object.__setattr__(self, k, v)
        if self.type == "coordinate":
            if not self.coordinate:
                raise ValueError(f"actuator {self.name!r}: a coordinate actuator needs its coordinate")
            return
        if self.type == "path":
            if self.path is None:
                raise ValueError(f"actuator {self.name!r}: a path actuator needs its path")
            object.__setattr__(self, "coordinate", "")
            return
        if not self.body:
            raise ValueError(f"actuator {self.name!r}: a {self.type} actuator needs its body")
        d = _vec3(self.name, "direction" if self.type == "point" else "axis", self.direction)
        norm = math.sqrt(sum(x * x for x in d))
        if not norm > 0:
            raise ValueError(f"actuator {self.name!r}: its {'direction' if self.type == 'point' else 'axis'} "
                             f"is the zero vector")
        object.__setattr__(self, "direction", tuple(x / norm for x in d))
        object.__setattr__(self, "point", _vec3(self.name, "point", self.point))
        object.__setattr__(self, "point_is_global", bool(self.point_is_global))
        object.__setattr__(self, "force_is_global", bool(self.force_is_global))
        object.__setattr__(self, "coordinate", "")
        if self.type == "torque" and self.body_b != "ground" and not self.force_is_global:
            raise ValueError(f"actuator {self.name!r}: a torque actuator between two bodies with its axis in "
                             f"bodyA's frame is not supported (give torque_is_global, or bodyB = ground)")


#: Columns of the packed actuator table: type, coordinate index (coordinate actuators; path
#: actuators: their path's row of the path-force table, :attr:`nmsim.Model.path_force_table`; else -1),
#: optimal force, control bounds; the tree body (-1: ground) and, in its child-side frame M
#: unless the flags say ground, the point (m) and the unit direction or axis; the flags; the
#: second body of a torque actuator (-1: ground); three zeros (a zero vector for the wrench).
(A_TYPE, A_COORD, A_FORCE, A_MIN, A_MAX, A_BODY, A_P, A_PG, A_D, A_DG, A_BODYB,
 A_ZERO) = (0, 1, 2, 3, 4, 5, 6, 9, 10, 13, 14, 15)
N_ACT_COLUMNS = 18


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


def pack_actuators(actuators, coordinate_names, frame=None, path_row=None) -> np.ndarray:
    """The (n_actuators, :data:`N_ACT_COLUMNS`) table of ``actuators`` (columns above).
    ``frame(name) -> (tree body, R, p)`` places a named frame in its tree body's child-side
    frame (:meth:`nmsim.Model._frame_in_tree`); needed for point and torque actuators.
    ``path_row(name)`` is a path actuator's row of the model's path-force table.
    ValueError (one line) for a coordinate actuator on a coordinate that is not an
    independent one, or a body that is not a frame of the model."""
    names = list(coordinate_names)
    rows = []
    for a in actuators:
        r = np.zeros(N_ACT_COLUMNS)
        r[A_TYPE], r[A_COORD], r[A_FORCE], r[A_MIN], r[A_MAX] = (ACTUATOR_TYPES.index(a.type), -1, a.optimal_force,
                                                                  a.min_control, a.max_control)
        r[A_BODY] = r[A_BODYB] = -1
        if a.type == "coordinate":
            if a.coordinate not in names:
                raise ValueError(f"actuator {a.name!r}: coordinate {a.coordinate!r} is not an independent "
                                 f"coordinate of the model ({', '.join(names)})")
            r[A_COORD] = names.index(a.coordinate)
        elif a.type == "path":
            if path_row is None:
                raise ValueError(f"actuator {a.name!r}: a path actuator needs the model's path-force table")
            r[A_COORD] = path_row(a.name)
        else:
            if frame is None:
                raise ValueError(f"actuator {a.name!r}: a {a.type} actuator needs the model's frames")
            b, R, p = frame(a.body)
            r[A_BODY] = b
            pt, d = np.asarray(a.point, float), np.asarray(a.direction, float)
            r[A_P:A_P + 3] = pt if a.point_is_global else R @ pt + p
            r[A_PG] = float(a.point_is_global)
            r[A_D:A_D + 3] = d if a.force_is_global else R @ d
            r[A_DG] = float(a.force_is_global)
            if a.type == "torque":
                r[A_BODYB] = frame(a.body_b)[0]
        rows.append(r)
    table = np.array(rows, dtype=np.float64).reshape(len(rows), N_ACT_COLUMNS)
    table.setflags(write=False)
    return table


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
def path_spring_tension(length, lengthening_speed, stiffness, resting_length, dissipation):
    """OpenSim 4.6's PathSpring tension, N: ``k max(0, l - l_0) (1 + c dl/dt)`` (module
    docstring; k N/m, l and l_0 m, dl/dt m/s, c s/m), not clamped."""
    return stiffness * max(0.0, length - resting_length) * (1.0 + dissipation * lengthening_speed)


@njit(**_JIT)
def add_path_forces(paths, table, q, qd, sign, out, lmt, R, powers):
    """``out += sign * R_p(q) T_p`` (N m or N) for each path force p of the packed
    ``table`` (:func:`pack_path_forces`), its path row p of ``paths`` (a
    :class:`nmsim.geometry.paths.PathTable`): :func:`nmsim.geometry.paths.path_eval` fills
    ``lmt`` (n_p,) m and ``R`` (n, n_p) m, ``powers`` its workspace; the lengthening speed
    is ``-R^T qd``. The path actuators' rows, which follow the path forces', are skipped
    (their force is the actuator's, :func:`add_actuator_forces`): a table without path
    forces does nothing, not even evaluate the paths."""
    if table.shape[0] == 0 or int(table[0, PF_TYPE]) == PATH_OF_ACTUATOR:
        return
    path_eval(paths, q, lmt, R, powers)
    n = q.shape[0]
    for p in range(table.shape[0]):
        r = table[p]
        if int(r[PF_TYPE]) == PATH_OF_ACTUATOR:
            break            # the path actuators' rows: the path forces are done
        ldot = 0.0
        for j in range(n):
            ldot -= R[j, p] * qd[j]
        if int(r[PF_TYPE]) == PATH_SPRING:
            t = path_spring_tension(lmt[p], ldot, r[PF_P0], r[PF_P0 + 1], r[PF_P0 + 2])
        else:
            t = math.nan     # no law: the run stops on a non-finite state, never a substitute
        for j in range(n):
            out[j] += sign * R[j, p] * t


@njit(inline="always", **_JIT)
def add_passive_forces(forces, fpaths, fpath_table, q, qd, sign, out, lmt, R, powers):
    """``out += sign *`` the passive elements' generalized forces (N m or N) at q, qd: the
    coordinate elements ``forces`` (:func:`add_generalized_forces`) and the path forces
    (:func:`add_path_forces`: ``fpaths``, ``fpath_table`` and the workspace ``lmt``, ``R``,
    ``powers``; :class:`nmsim.simulation.data.PackedModel`'s and ``Work``'s). It sits in
    every substep: inlined, and given these arrays rather than the whole packed model and
    workspace (docs/performance.md, "Path forces in the kernel")."""
    add_generalized_forces(forces, q, qd, sign, out)
    if fpath_table.shape[0] > 0 and int(fpath_table[0, PF_TYPE]) != PATH_OF_ACTUATOR:   # path forces first
        add_path_forces(fpaths, fpath_table, q, qd, sign, out, lmt, R, powers)


@njit(**_JIT)
def actuator_column(tree, red, row, q, col, work, pR):
    """``col`` (n,) = the generalized forces (N m or N) of one actuator (packed ``row``) at
    unit control and the independent q: the optimal force on its coordinate; for a
    point or torque actuator, its wrench's virtual work (:func:`nmsim.skeleton.reduction.reduced_wrench_forces`);
    for a path actuator, the optimal force times its path's moment arms, column
    ``row[A_COORD]`` of ``pR`` (:func:`eval_actuator_paths`, at this q).
    ``work`` is a reduced-dynamics workspace. Returns the tree's status code."""
    for j in range(col.shape[0]):
        col[j] = 0.0
    t = int(row[A_TYPE])
    if t == ACT_COORDINATE:
        col[int(row[A_COORD])] = row[A_FORCE]
        return 0
    zero = row[A_ZERO:A_ZERO + 3]
    body = int(row[A_BODY])
    status = 0
    if t == ACT_POINT:
        if body >= 0:
            status = reduced_wrench_forces(tree, red, q, body, row[A_P:A_P + 3], row[A_PG] != 0.0,
                                           row[A_D:A_D + 3], zero, row[A_DG] == 0.0, col, work)
    elif t == ACT_PATH:
        p = int(row[A_COORD])
        for j in range(col.shape[0]):
            col[j] = pR[j, p]
    elif t == ACT_TORQUE:
        if body >= 0:
            status = reduced_wrench_forces(tree, red, q, body, zero, FALSE, zero, row[A_D:A_D + 3],
                                           row[A_DG] == 0.0, col, work)
        bb = int(row[A_BODYB])
        if bb >= 0 and status == 0:     # the reaction on body B: -T (global, checked when packed)
            for j in range(col.shape[0]):
                col[j] = -col[j]
            status = reduced_wrench_forces(tree, red, q, bb, zero, FALSE, zero, row[A_D:A_D + 3], FALSE, col, work)
            for j in range(col.shape[0]):
                col[j] = -col[j]
    else:
        status = -1
    for j in range(col.shape[0]):
        col[j] = col[j] * row[A_FORCE] if status == 0 else math.nan   # no law: NaN, never a substitute
    return status


@njit(**_JIT)
def eval_actuator_paths(table, fpaths, q, lmt, R, powers):
    """Where the packed actuator ``table`` has a path actuator, its paths' lengths ``lmt``
    (m) and moment arms ``R`` (m or dimensionless) at q: :func:`nmsim.geometry.paths.path_eval`
    of the path-force table ``fpaths``, ``powers`` its workspace."""
    for k in range(table.shape[0]):
        if int(table[k, A_TYPE]) == ACT_PATH:
            path_eval(fpaths, q, lmt, R, powers)
            return


@njit(**_JIT)
def add_actuator_forces(tree, red, table, q, controls, out, cols, work, fpaths, plmt, pR, pws):
    """``out += G_k(q) * control_k`` for each actuator of the packed ``table``
    (:func:`pack_actuators`), G_k its generalized forces at unit control
    (:func:`actuator_column`, into row k of ``cols``); N m or N. ``fpaths``, ``plmt``,
    ``pR``, ``pws``: the path-force table and its workspace (:func:`eval_actuator_paths`)."""
    eval_actuator_paths(table, fpaths, q, plmt, pR, pws)
    for k in range(table.shape[0]):
        if int(table[k, A_TYPE]) == ACT_COORDINATE:
            out[int(table[k, A_COORD])] += table[k, A_FORCE] * controls[k]
            continue
        actuator_column(tree, red, table[k], q, cols[k], work, pR)
        for j in range(out.shape[0]):
            out[j] += cols[k, j] * controls[k]


@njit(**_JIT)
def fill_actuator_terms(tree, red, table, q, nm, w, c, lb, ub, A, cols, work, fpaths, plmt, pR, pws):
    """The actuators' entries of the force-sharing QP after the ``nm`` muscles' (module
    docstring): term ``control^2`` (w = 1, c = 0), bounds the control bounds, and column
    ``nm + k`` of A the actuator's generalized forces at unit control and q (N m or N:
    :func:`actuator_column`, kept in row k of ``cols``; the path-force table and its
    workspace as in :func:`add_actuator_forces`)."""
    eval_actuator_paths(table, fpaths, q, plmt, pR, pws)
    for k in range(table.shape[0]):
        col = nm + k
        w[col], c[col] = 1.0, 0.0
        lb[col], ub[col] = table[k, A_MIN], table[k, A_MAX]
        actuator_column(tree, red, table[k], q, cols[k], work, pR)
        for j in range(A.shape[0]):
            A[j, col] = cols[k, j]


@njit(**_JIT)
def load_forces(tree, red, data, info, q, out, work):
    """``out`` (n,) = the generalized forces (N m or N) of external loads at the
    independent q: load f has force ``data[f, 0:3]`` (N), point ``data[f, 3:6]`` (m) and
    torque ``data[f, 6:9]`` (N m) on tree body ``info[f, 0]``, the point in ground if
    ``info[f, 1]`` else in the body's child-side frame M, force and torque in M if
    ``info[f, 2]`` else in ground (:func:`nmsim.simulation.data.pack_loads`); each one's
    wrench by virtual work (:func:`nmsim.skeleton.reduction.reduced_wrench_forces`).
    Returns the first non-zero tree status, else 0."""
    for j in range(out.shape[0]):
        out[j] = 0.0
    status = 0
    for f in range(info.shape[0]):
        d = data[f]
        s = reduced_wrench_forces(tree, red, q, int(info[f, 0]), d[3:6], info[f, 1] != 0.0, d[0:3], d[6:9],
                                  info[f, 2] != 0.0, out, work)
        if s != 0 and status == 0:
            status = s
    return status


@njit(**_JIT)
def load_forces_frames(tree, red, data, info, q, out, work):
    """:func:`load_forces` at each frame k: ``data[k]`` and ``q[k]`` into ``out[k]``."""
    status = 0
    for k in range(q.shape[0]):
        s = load_forces(tree, red, data[k], info, q[k], out[k], work)
        if s != 0 and status == 0:
            status = s
    return status


@njit(**_JIT)
def actuator_forces_frames(tree, red, table, q, forces, out, col, work, fpaths, plmt, pR, pws):
    """Each actuator's generalized forces (N m or N) at each frame: ``out[t, k]`` =
    ``G_k(q[t]) forces[t, k] / optimal_force_k`` (:func:`actuator_column`; ``forces`` in
    N or N m; the path-force table and its workspace as in :func:`add_actuator_forces`).
    Returns the first non-zero tree status, else 0."""
    status = 0
    for t in range(q.shape[0]):
        eval_actuator_paths(table, fpaths, q[t], plmt, pR, pws)
        for k in range(table.shape[0]):
            s = actuator_column(tree, red, table[k], q[t], col, work, pR)
            if s != 0 and status == 0:
                status = s
            for j in range(col.shape[0]):
                out[t, k, j] = col[j] * (forces[t, k] / table[k, A_FORCE])
    return status


def actuator_generalized_forces(model, q, actuator_force) -> np.ndarray:
    """``g`` (n_ticks, n_actuators, n_coordinates), N m or N: each actuator's generalized
    forces at each tick's independent ``q`` (n_ticks, n) for its force ``actuator_force``
    (n_ticks, n_actuators; N or N m, control times optimal force)."""
    q = np.ascontiguousarray(q, dtype=float)
    f = np.ascontiguousarray(actuator_force, dtype=float)
    table = pack_actuators(model.actuators, model.coordinate_names, model._frame_in_tree, model.path_row)
    g = np.zeros((q.shape[0], table.shape[0], q.shape[1]))
    paths, n, rows = model.path_force_table, q.shape[1], model.n_path_rows
    status = actuator_forces_frames(model.tree, model.reduction.reduction, table, q, f, g, np.zeros(n),
                                    make_reduction_workspace(model.tree), paths, np.empty(rows), np.empty((n, rows)),
                                    np.empty(n * (int(paths.max_degree[0]) + 1)))
    if status != 0:
        from nmsim.skeleton.tree import TREE_STATUS_REASON

        raise ValueError(f"actuator forces: {TREE_STATUS_REASON[status]}")
    return g


def generalized_forces(forces, coordinate_names, q, qd, path_forces=(), path_table=None,
                       n_path_actuators=0) -> np.ndarray:
    """The elements' generalized forces (n_coordinates,), N m or N, at ``q``, ``qd``: the
    coordinate elements ``forces`` and the ``path_forces`` (their paths the first rows of
    ``path_table``, :attr:`nmsim.Model.path_force_table`, whose last ``n_path_actuators``
    rows are the path actuators')."""
    table = pack_forces(forces, coordinate_names)
    out = np.zeros(len(coordinate_names))
    q, qd = np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(qd, dtype=float)
    add_generalized_forces(table, q, qd, 1.0, out)
    if path_forces:
        n, rows = len(coordinate_names), len(path_forces) + n_path_actuators
        add_path_forces(path_table, pack_path_forces(path_forces, n_path_actuators), q, qd, 1.0, out,
                        np.empty(rows), np.empty((n, rows)), np.empty(n * (int(path_table.max_degree[0]) + 1)))
    return out
