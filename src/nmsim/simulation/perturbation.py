"""Perturbations: forces the plant feels and the controller does not know.

The classic experiments of motor control push the limb while it moves (a robot
handle, a force field) and watch how the controller copes. A perturbation is
applied to the plant at every integration substep, like the external loads
(:mod:`nmsim.io.external_loads`), but unlike them it is **not** subtracted from the
torque the controller asks for: the cascade meets it as a disturbance.

Kinds, each on during ``[t_start, t_start + duration)`` (s; ``duration`` inf: the
whole run):

- :class:`PointForce`: a force ``F`` (3,) N, in the ground frame, at a point fixed
  in a frame of the model (a segment, a marker frame): constant, or a pulse.
- :class:`ForceField`: a velocity-dependent field at such a point,
  ``F = B v_point`` (N; B (2, 2) or (3, 3) N s/m, the 2x2 acting in the ground's x-y
  plane, the plane of motion of the built-in arms), as in Shadmehr and
  Mussa-Ivaldi (1994), whose curl field is ``B = [[0, 13], [-13, 0]]`` N s/m.
- :class:`CoordinateTorque`: a generalized force (N m, or N on a translational
  coordinate) on one independent coordinate: a torque pulse.

Their generalized forces are the wrench's virtual work, ``tau = J^T F``
(:func:`nmsim.skeleton.reduction.reduced_wrench_forces`, the same law as the
external loads'), and the point's velocity is ``v = J qd``, its rows the virtual
work of a unit force along each ground axis (:func:`perturbation_forces`).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
from numba import njit

from nmsim._nonliteral import FALSE
from nmsim.errors import OptionTypeError, OptionValueError
from nmsim.skeleton.reduction import reduced_wrench_forces

#: Kind codes of the packed table's first column.
POINT_FORCE, FORCE_FIELD, COORDINATE_TORQUE = 0, 1, 2
#: Columns of the packed table (one row per perturbation): kind, tree body, point in
#: the body's child-side frame M (m), values (a force (3,) N in ground, a field's B (9,)
#: row-major N s/m, or a torque (1,)), coordinate index, t_start, t_end (s).
P_KIND, P_BODY, P_POINT, P_VALUES, P_COORD, P_T0, P_T1 = 0, 1, 2, 5, 14, 15, 16
P_WIDTH = 17


def _time(name, value, allow_inf=False):
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise OptionTypeError(f"perturbation {name} must be a number (s), got {type(value).__name__} {value!r}")
    v = float(value)
    if math.isnan(v) or v < 0 or (math.isinf(v) and not allow_inf):
        raise OptionValueError(f"perturbation {name} must be a number >= 0 (s){' or inf' if allow_inf else ''}, "
                               f"got {value!r}")
    return v


def _vector(name, value, n):
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise OptionTypeError(f"perturbation {name} must be {n} numbers, got {value!r}") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise OptionValueError(f"perturbation {name} must be {n} finite numbers, got {value!r}")
    return tuple(float(x) for x in v)


def _check_common(p, point=True):
    """Validate, in place, the fields the kinds share: ``point`` (3 numbers, m; not for a
    coordinate torque), ``t_start`` and ``duration`` (s)."""
    if point:
        object.__setattr__(p, "point", _vector("point", p.point, 3))
    object.__setattr__(p, "t_start", _time("t_start", p.t_start))
    object.__setattr__(p, "duration", _time("duration", p.duration, allow_inf=True))


@dataclass(frozen=True)
class PointForce:
    """A force ``force`` (3,) N in the ground frame at ``point`` (3,) m fixed in ``frame``,
    on during ``[t_start, t_start + duration)`` s (a pulse; ``duration`` inf: constant)."""

    frame: str
    force: tuple
    point: tuple = (0.0, 0.0, 0.0)
    t_start: float = 0.0
    duration: float = math.inf

    def __post_init__(self):
        object.__setattr__(self, "force", _vector("force", self.force, 3))
        _check_common(self)

    def describe(self) -> dict:
        return {"kind": "point force", "frame": self.frame, "point_m": list(self.point),
                "force_N": list(self.force), "t_start_s": self.t_start, "duration_s": self.duration}


@dataclass(frozen=True)
class ForceField:
    """A velocity-dependent force ``F = B v`` (N) at ``point`` (3,) m fixed in ``frame``,
    ``v`` the point's velocity in the ground frame (m/s), ``B`` (2, 2) (the ground's x-y
    plane) or (3, 3) N s/m; on during ``[t_start, t_start + duration)`` s."""

    frame: str
    B: tuple
    point: tuple = (0.0, 0.0, 0.0)
    t_start: float = 0.0
    duration: float = math.inf

    def __post_init__(self):
        try:
            B = np.asarray(self.B, dtype=float)
        except (TypeError, ValueError):
            raise OptionTypeError(f"force field B must be a 2x2 or 3x3 matrix (N s/m), got {self.B!r}") from None
        if B.shape not in ((2, 2), (3, 3)) or not np.all(np.isfinite(B)):
            raise OptionValueError(f"force field B must be a finite 2x2 or 3x3 matrix (N s/m), got {self.B!r}")
        object.__setattr__(self, "B", tuple(tuple(float(x) for x in row) for row in B))
        _check_common(self)

    @property
    def matrix(self) -> np.ndarray:
        """B as (3, 3) N s/m (a 2x2 embedded in the x-y block)."""
        B = np.zeros((3, 3))
        b = np.asarray(self.B)
        B[:b.shape[0], :b.shape[1]] = b
        return B

    def describe(self) -> dict:
        return {"kind": "force field", "frame": self.frame, "point_m": list(self.point),
                "B_N_s_per_m": [list(r) for r in self.B], "t_start_s": self.t_start, "duration_s": self.duration}


@dataclass(frozen=True)
class CoordinateTorque:
    """A generalized force ``torque`` (N m, or N on a translational coordinate) on the
    independent coordinate ``coordinate``, on during ``[t_start, t_start + duration)`` s."""

    coordinate: str
    torque: float
    t_start: float = 0.0
    duration: float = math.inf

    def __post_init__(self):
        if isinstance(self.torque, bool) or not isinstance(self.torque, numbers.Real) or not math.isfinite(self.torque):
            raise OptionValueError(f"perturbation torque must be a finite number (N m or N), got {self.torque!r}")
        object.__setattr__(self, "torque", float(self.torque))
        _check_common(self, point=False)

    def describe(self) -> dict:
        return {"kind": "coordinate torque", "coordinate": self.coordinate, "torque": self.torque,
                "t_start_s": self.t_start, "duration_s": self.duration}


KINDS = (PointForce, ForceField, CoordinateTorque)


def as_perturbations(value) -> tuple:
    """``value`` (None, one perturbation, a list of them, or dicts with a ``kind`` key
    ``"force"``, ``"field"`` or ``"torque"`` and the fields of the classes, as a TOML
    table gives them) as a tuple of perturbations; anything else is an OptionTypeError."""
    if value is None:
        return ()
    if isinstance(value, (dict, *KINDS)):
        value = [value]
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise OptionTypeError(f"perturbation must be a PointForce, ForceField, CoordinateTorque, a dict or a "
                              f"list of them, got {type(value).__name__} {value!r}")
    out = []
    for p in value:
        if isinstance(p, dict):
            d = dict(p)
            kind = d.pop("kind", None)
            cls = {"force": PointForce, "field": ForceField, "torque": CoordinateTorque}.get(kind)
            if cls is None:
                raise OptionValueError(f"perturbation kind must be 'force', 'field' or 'torque', got {kind!r}")
            try:
                p = cls(**d)
            except TypeError as exc:
                raise OptionTypeError(f"perturbation {kind!r}: {exc}") from None
        if not isinstance(p, KINDS):
            raise OptionTypeError(f"a perturbation must be a PointForce, ForceField or CoordinateTorque, "
                                  f"got {type(p).__name__}")
        out.append(p)
    return tuple(out)


def read_perturbations(path) -> tuple:
    """The perturbations of a TOML file: ``[[perturbation]]`` tables, each with a ``kind``
    (``"force"``, ``"field"`` or ``"torque"``) and the fields of its class, e.g.::

        [[perturbation]]
        kind = "field"
        frame = "r_ulna_radius_hand"
        point = [0.0, -0.23559, 0.0]
        B = [[0.0, 13.0], [-13.0, 0.0]]

    A missing file is an InputFileNotFoundError, bad TOML or fields an OptionValueError
    naming the file."""
    import tomllib
    from pathlib import Path

    from nmsim.errors import InputFileNotFoundError

    path = Path(path)
    if not path.is_file():
        raise InputFileNotFoundError(f"perturbation file {str(path)!r} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise OptionValueError(f"{path}: not a TOML file ({exc})") from None
    tables = data.get("perturbation")
    if not isinstance(tables, list) or not tables:
        raise OptionValueError(f"{path}: no [[perturbation]] table (each one has a kind: force, field or torque)")
    try:
        return as_perturbations(tables)
    except (OptionTypeError, OptionValueError) as exc:
        raise OptionValueError(f"{path}: {exc}") from None


def pack_perturbations(model, perturbations) -> np.ndarray:
    """The (n, :data:`P_WIDTH`) table the kernel reads; frames and coordinates are
    resolved on ``model`` (an unknown one is an OptionValueError naming it)."""
    table = np.zeros((len(perturbations), P_WIDTH))
    for k, p in enumerate(perturbations):
        row = table[k]
        row[P_T0] = p.t_start
        row[P_T1] = p.t_start + p.duration
        if isinstance(p, CoordinateTorque):
            names = list(model.coordinate_names)
            if p.coordinate not in names:
                raise OptionValueError(f"perturbation: no coordinate {p.coordinate!r} in model {model.name!r} "
                                       f"(its coordinates: {', '.join(names)})")
            row[P_KIND] = COORDINATE_TORQUE
            row[P_COORD] = names.index(p.coordinate)
            row[P_VALUES] = p.torque
            continue
        try:
            b, R, pf = model._frame_in_tree(p.frame)
        except ValueError as exc:
            raise OptionValueError(f"perturbation: {exc}") from None
        if b < 0:
            raise OptionValueError(f"perturbation on {p.frame!r}: a force on the ground moves nothing")
        row[P_BODY] = b
        row[P_POINT:P_POINT + 3] = R @ np.asarray(p.point) + pf
        if isinstance(p, PointForce):
            row[P_KIND] = POINT_FORCE
            row[P_VALUES:P_VALUES + 3] = p.force
        else:
            row[P_KIND] = FORCE_FIELD
            row[P_VALUES:P_VALUES + 9] = p.matrix.ravel()
    return np.ascontiguousarray(table)


@njit(cache=True)
def perturbation_work_size(n):
    """Floats of the scratch :func:`perturbation_forces` takes for ``n`` coordinates."""
    return n + 9


@njit(cache=True, error_model="numpy", _nrt=False)
def point_force(tree, red, row, q, qd, F, scratch, work):
    """``F`` (3,) N in ground: the force of the point force or field ``row`` (a row of
    :func:`pack_perturbations`) at the independent ``q``, ``qd``: the constant force, or
    the field's ``F = B v`` with the point's ground velocity ``v_a = (J^T e_a) . qd``
    (m/s). ``scratch`` (:func:`perturbation_work_size`; its slots n..n+3 and n+6..n+9
    are used), ``work`` the reduced dynamics' workspace. Returns the first non-zero tree
    status, else 0. The one place the perturbations' force law is written: the kernel's
    :func:`perturbation_forces` and the recorded ``perturbation_force`` call it."""
    n = q.shape[0]
    kind = int(row[P_KIND])
    if kind == POINT_FORCE:
        for c in range(3):
            F[c] = row[P_VALUES + c]
        return 0
    col = scratch[:n]
    e = scratch[n:n + 3]
    zero = scratch[n + 6:n + 9]
    for c in range(3):
        zero[c] = 0.0
        F[c] = 0.0
    body = int(row[P_BODY])
    point = row[P_POINT:P_POINT + 3]
    status = 0
    for a in range(3):                    # v_a = (J^T e_a) . qd
        for c in range(3):
            e[c] = 1.0 if c == a else 0.0
        for j in range(n):
            col[j] = 0.0
        s = reduced_wrench_forces(tree, red, q, body, point, FALSE, e, zero, FALSE, col, work)
        if s != 0 and status == 0:
            status = s
        v = 0.0
        for j in range(n):
            v += col[j] * qd[j]
        for c in range(3):                # F += B[:, a] v_a
            F[c] += row[P_VALUES + 3 * c + a] * v
    return status


@njit(cache=True, error_model="numpy", _nrt=False)
def perturbation_forces(tree, red, table, t, q, qd, out, scratch, work):
    """``out`` (n,) = the generalized forces (N m or N) of the perturbations of
    ``table`` (:func:`pack_perturbations`) on at time ``t`` (s), at the independent
    ``q``, ``qd``: ``J^T F`` of each force (virtual work; ``F`` from
    :func:`point_force`), a torque on its coordinate. ``scratch``
    (:func:`perturbation_work_size`), ``work`` the reduced dynamics' workspace. Returns
    the first non-zero tree status, else 0."""
    n = out.shape[0]
    for j in range(n):
        out[j] = 0.0
    F = scratch[n + 3:n + 6]
    zero = scratch[n + 6:n + 9]
    status = 0
    for k in range(table.shape[0]):
        row = table[k]
        if not (row[P_T0] <= t < row[P_T1]):
            continue
        if int(row[P_KIND]) == COORDINATE_TORQUE:
            out[int(row[P_COORD])] += row[P_VALUES]
            continue
        s = point_force(tree, red, row, q, qd, F, scratch, work)
        if s != 0 and status == 0:
            status = s
        for c in range(3):
            zero[c] = 0.0
        s = reduced_wrench_forces(tree, red, q, int(row[P_BODY]), row[P_POINT:P_POINT + 3], FALSE, F, zero, FALSE,
                                  out, work)
        if s != 0 and status == 0:
            status = s
    return status


@njit(cache=True, error_model="numpy", _nrt=False)
def _force_table(tree, red, table, time, Q, QD, out, scratch, work):
    """``out[i, k]`` (3,) N: :func:`point_force` of perturbation ``k`` at tick ``i``
    where it is on (left as it is elsewhere, and for a coordinate torque)."""
    status = 0
    for i in range(time.shape[0]):
        for k in range(table.shape[0]):
            row = table[k]
            if int(row[P_KIND]) == COORDINATE_TORQUE or not (row[P_T0] <= time[i] < row[P_T1]):
                continue
            s = point_force(tree, red, row, Q[i], QD[i], out[i, k], scratch, work)
            if s != 0 and status == 0:
                status = s
    return status


def perturbation_force_series(model, perturbations, time, q, qdot) -> np.ndarray:
    """The force (n_ticks, n_perturbations, 3) N in ground of each point force or field at
    the recorded ticks (NaN for a coordinate torque, and where it is off), by the
    kernel's own law (:func:`point_force`) at the recorded ``q`` and ``qdot``."""
    from nmsim.skeleton.reduction import make_reduction_workspace

    table = pack_perturbations(model, perturbations)
    time = np.ascontiguousarray(time, dtype=float)
    Q = np.ascontiguousarray(q, dtype=float).reshape(time.shape[0], model.n_coordinates)
    QD = np.ascontiguousarray(qdot, dtype=float).reshape(time.shape[0], model.n_coordinates)
    out = np.full((time.shape[0], len(perturbations), 3), np.nan)
    _force_table(model.tree, model.reduction.reduction, table, time, Q, QD, out,
                 np.zeros(perturbation_work_size(model.n_coordinates)), make_reduction_workspace(model.tree))
    return out
