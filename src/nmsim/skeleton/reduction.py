"""Coupled and locked coordinates eliminated: the dynamics of a tree in its independent coordinates.

A ``CoordinateCouplerConstraint`` of OpenSim 4.6 makes its dependent coordinate
``q_dep = scale_factor * f(q_ind)`` (``CompoundFunction::calcValue`` in
opensim-core's ``CoordinateCouplerConstraint.cpp``: the residual is
``scale_factor * f(x_ind) - x_dep``). A locked coordinate is a constant.
The ``n_i`` independent, unlocked coordinates ``q_i`` then give the tree's ``n``
coordinates (Featherstone 2008, §3.2, constraints eliminated by a change of
variables):

    q = g(q_i),     qd = J(q_i) qd_i,     qdd = J qdd_i + Jdot qd_i,

J (n x n_i) having an identity column entry for an independent coordinate,
``scale f'(q_ind)`` for a coupled one and a zero row for a locked one; and
``(Jdot qd_i)_k = scale f''(q_ind) qd_ind^2`` for a coupled one. By the principle
of virtual work the reduced equations of motion are

    (J^T M J) qdd_i + J^T (C qd + G + M Jdot qd_i) = tau_i,

tau_i being the generalized forces in the independent coordinates (``J^T tau``
of the full ones). Units follow the coordinates: q in rad or m (each coordinate's
``Tree.coordinate_kind``), qd in rad/s or m/s, tau in N m or N, M in kg m^2, kg m
or kg. A coupler's function maps the independent coordinate's unit to the
dependent's (``docs/functions.md``).

Only one independent coordinate per coupler is supported (every coupler of
OpenSim's model library has one). A coupler whose independent coordinate is itself
dependent is refused; one whose independent coordinate is locked makes its
dependent locked too, at ``scale f(value)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from nmsim._nonliteral import TRUE, ZERO
from nmsim.skeleton import functions as fn
from nmsim.skeleton import tree as tr

__all__ = ["RED_INDEPENDENT", "RED_COUPLED", "RED_LOCKED", "Reduction", "ReducedCoordinates", "Coupler",
           "build_reduction", "full_state", "jacobian", "reduced_mass_matrix", "reduced_inverse_dynamics",
           "reduced_forward_dynamics", "reduced_wrench_forces", "reduction_workspace_size", "make_reduction_workspace"]

RED_INDEPENDENT = 0   #: q[k] = q_i[index[k]]
RED_COUPLED = 1       #: q[k] = scale[k] * f_k(q_i[index[k]])
RED_LOCKED = 2        #: q[k] = value[k]


class Reduction(NamedTuple):
    """The packed map ``q_i (n_i,) -> q (n,)`` (one numba argument; arrays read-only).

    Full coordinate k is of ``role[k]``: RED_INDEPENDENT (``q_i[index[k]]``),
    RED_COUPLED (``value[k] * f_k(q_i[index[k]])``, value the scale factor, f_k
    the function at ``fn_offsets[k]`` of ``fn_data``, law ``fn_kinds[k]``) or
    RED_LOCKED (``value[k]``, rad or m).
    """

    role: np.ndarray        #: int64 (n,)
    index: np.ndarray       #: int64 (n,): the independent coordinate it follows, -1 if locked
    value: np.ndarray       #: float64 (n,): the scale factor (coupled), the constant (locked), 1.0 (independent)
    fn_kinds: np.ndarray    #: int64 (n,): law codes (a Constant 0 where unused)
    fn_offsets: np.ndarray  #: int64 (n + 1,)
    fn_data: np.ndarray     #: float64: the records
    ni: int                 #: number of independent coordinates
    identity: bool          #: every coordinate independent, in order (q = q_i): the tree's own kernels serve


@dataclass(frozen=True)
class Coupler:
    """``q[dependent] = scale * function(q[independent])`` (names of the source model)."""

    dependent: str
    independent: str
    function: fn.FunctionData
    scale: float = 1.0


def _frozen(a, dtype):
    a = np.ascontiguousarray(a, dtype=dtype)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class ReducedCoordinates:
    """A Reduction with the names of the source model's coordinates.

    ``names``: every coordinate, in the tree's order; ``coordinate_names``: the
    independent, unlocked ones, in order (q_i's order); ``reduction``: the packed map.
    """

    names: tuple
    coordinate_names: tuple
    reduction: Reduction

    def full_coordinates(self, qi) -> dict:
        """``{name: value}`` (rad or m) of every coordinate of the source model at q_i."""
        q, _ = full_state_py(self.reduction, qi, np.zeros(self.reduction.ni))
        return dict(zip(self.names, q.tolist()))


def build_reduction(names, couplers=(), locked=None) -> ReducedCoordinates:
    """The reduction of the coordinates ``names`` (the tree's order) by ``couplers``
    (:class:`Coupler`) and ``locked`` (``{name: value}``, rad or m).

    Raises ValueError (one line) for an unknown name, a coordinate coupled twice or both
    coupled and locked, or a coupler whose independent coordinate is itself dependent.
    """
    names = tuple(str(n) for n in names)
    pos = {n: k for k, n in enumerate(names)}
    if len(pos) != len(names):
        raise ValueError("coordinate names are not unique")
    locked = dict(locked or {})
    n = len(names)
    role = np.full(n, RED_INDEPENDENT, dtype=np.int64)
    value = np.ones(n)
    funcs = [fn.constant(0.0)] * n
    for name, v in locked.items():
        if name not in pos:
            raise ValueError(f"locked coordinate {name!r} is not a coordinate of the model")
        if not math.isfinite(float(v)):
            raise ValueError(f"locked coordinate {name!r}: value {v!r} is not finite")
        role[pos[name]], value[pos[name]] = RED_LOCKED, float(v)
    follows = np.full(n, -1, dtype=np.int64)
    for c in couplers:
        for which in (c.dependent, c.independent):
            if which not in pos:
                raise ValueError(f"coupler of {c.dependent!r}: {which!r} is not a coordinate of the model")
        k = pos[c.dependent]
        if role[k] != RED_INDEPENDENT:
            raise ValueError(f"coordinate {c.dependent!r} is coupled twice, or coupled and locked")
        if not math.isfinite(float(c.scale)):
            raise ValueError(f"coupler of {c.dependent!r}: scale factor {c.scale!r} is not finite")
        role[k], value[k], funcs[k], follows[k] = RED_COUPLED, float(c.scale), c.function, pos[c.independent]
    for k in np.flatnonzero(role == RED_COUPLED):
        j = follows[k]
        if role[j] == RED_COUPLED:
            raise ValueError(f"coupler of {names[k]!r}: its independent coordinate {names[j]!r} is itself coupled")
        if role[j] == RED_LOCKED:                       # a constant too
            f = fn.evaluate(funcs[k], np.array([value[j]]))[0]
            role[k], value[k], funcs[k] = RED_LOCKED, value[k] * f, fn.constant(0.0)
    free = np.flatnonzero(role == RED_INDEPENDENT)
    index = np.full(n, -1, dtype=np.int64)
    index[free] = np.arange(free.size)
    coupled = role == RED_COUPLED
    index[coupled] = index[follows[coupled]]
    kinds, offsets, data = fn.pack_functions(funcs)
    red = Reduction(_frozen(role, np.int64), _frozen(index, np.int64), _frozen(value, np.float64),
                    _frozen(kinds, np.int64), _frozen(offsets, np.int64), _frozen(data, np.float64), int(free.size),
                    bool(free.size == n))
    return ReducedCoordinates(names, tuple(names[k] for k in free), red)


# --------------------------------------------------------------------------- compiled

_JIT = dict(cache=True, error_model="numpy", _nrt=False)


@njit(**_JIT)
def _map(red, qi, qdi, q_out, qd_out, j_out, jdqd_out):
    """q = g(q_i) (rad or m), qd = J qd_i (rad/s or m/s), J's one entry per row
    (j_out[k] = dq_k/dq_i[index[k]], 0 for locked) and Jdot qd_i (rad/s^2 or m/s^2)."""
    n = red.role.shape[0]
    for k in range(n):
        r = red.role[k]
        if r == RED_INDEPENDENT:
            x, w = qi[red.index[k]], qdi[red.index[k]]
            q_out[k], qd_out[k], j_out[k], jdqd_out[k] = x, w, 1.0, 0.0
        elif r == RED_COUPLED:
            x, w = qi[red.index[k]], qdi[red.index[k]]
            f, df, ddf = fn.fn_eval(red.fn_kinds[k], red.fn_data, red.fn_offsets[k], x)
            s = red.value[k]
            q_out[k], j_out[k] = s * f, s * df
            qd_out[k] = s * df * w
            jdqd_out[k] = s * ddf * w * w
        else:
            q_out[k], qd_out[k], j_out[k], jdqd_out[k] = red.value[k], 0.0, 0.0, 0.0


@njit(**_JIT)
def reduction_workspace_size(nb, n):
    """Length of the float64 workspace of the reduced kernels: the tree's and 5 n + n^2."""
    return tr.workspace_size(nb, n) + 5 * n + n * n


def make_reduction_workspace(tree: tr.Tree) -> np.ndarray:
    """A zeroed workspace for the reduced kernels of ``tree``."""
    return np.zeros(reduction_workspace_size(tree.parent.shape[0], int(tree.qstart[-1])))


@njit(**_JIT)
def _sizes_ok(tree, red, work, qi):
    nb = tree.parent.shape[0]
    n = tree.qstart[nb]
    return (red.role.shape[0] == n and qi.shape[0] >= red.ni
            and work.shape[0] >= reduction_workspace_size(nb, n))


@njit(**_JIT)
def full_state(red, qi, qdi, q_out, qd_out):
    """The full coordinates q = g(q_i) (rad or m) and speeds qd = J(q_i) qd_i (rad/s or m/s).

    Returns TREE_OK, or TREE_BAD_SIZE (outputs NaN) for arrays too short.
    """
    n = red.role.shape[0]
    if qi.shape[0] < red.ni or qdi.shape[0] < red.ni or q_out.shape[0] < n or qd_out.shape[0] < n:
        for k in range(q_out.shape[0]):
            q_out[k] = np.nan
        for k in range(qd_out.shape[0]):
            qd_out[k] = np.nan
        return tr.TREE_BAD_SIZE
    for k in range(n):
        r = red.role[k]
        if r == RED_LOCKED:
            q_out[k], qd_out[k] = red.value[k], 0.0
        elif r == RED_INDEPENDENT:
            q_out[k], qd_out[k] = qi[red.index[k]], qdi[red.index[k]]
        else:
            f, df, ddf = fn.fn_eval(red.fn_kinds[k], red.fn_data, red.fn_offsets[k], qi[red.index[k]])
            q_out[k] = red.value[k] * f
            qd_out[k] = red.value[k] * df * qdi[red.index[k]]
    return tr.TREE_OK


@njit(**_JIT)
def _offsets(tree):
    nb = tree.parent.shape[0]
    n = tree.qstart[nb]
    o = tr.workspace_size(nb, n)
    return n, o, o + n, o + 2 * n, o + 3 * n, o + 4 * n, o + 5 * n   # n, q, qd, J, Jdot qd, vector, M


@njit(**_JIT)
def _reduced_mass(red, n, work, oJ, oM, M_out):
    """M_out = J^T M J from M at work[oM:] (row-major n x n)."""
    ni = red.ni
    for a in range(ni):
        for b in range(ni):
            M_out[a, b] = 0.0
    for k in range(n):
        a = red.index[k]
        if a < 0:
            continue
        jk = work[oJ + k]
        for m in range(n):
            b = red.index[m]
            if b >= 0:
                M_out[a, b] += jk * work[oJ + m] * work[oM + k * n + m]


@njit(**_JIT)
def reduced_mass_matrix(tree, red, qi, M_out, work):
    """The reduced mass matrix ``J^T M(g(q_i)) J`` (n_i x n_i) into M_out; q_i rad or m.

    Entries in kg m^2, kg m or kg by the independent coordinates' kinds. M is the
    tree's CRBA (Featherstone 2008, Table 6.2). Returns TREE_OK, TREE_BAD_SIZE or
    TREE_BAD_JOINT (M_out NaN).
    """
    ni = red.ni
    if not _sizes_ok(tree, red, work, qi) or M_out.shape[0] < ni or M_out.shape[1] < ni:
        for a in range(M_out.shape[0]):
            for b in range(M_out.shape[1]):
                M_out[a, b] = np.nan
        return tr.TREE_BAD_SIZE
    if red.identity:     # q = q_i, J = 1: M itself
        return tr.crba(tree, qi, M_out, work)
    n, oq, oqd, oJ, oJd, ov, oM = _offsets(tree)
    q, qd = work[oq:oq + n], work[oqd:oqd + n]
    _map(red, qi, qi, q, qd, work[oJ:oJ + n], work[oJd:oJd + n])
    Mfull = work[oM:oM + n * n].reshape((n, n))
    status = tr.crba(tree, q, Mfull, work)
    if status != tr.TREE_OK:
        for a in range(ni):
            for b in range(ni):
                M_out[a, b] = np.nan
        return status
    _reduced_mass(red, n, work, oJ, oM, M_out)
    return tr.TREE_OK


@njit(**_JIT)
def reduced_inverse_dynamics(tree, red, qi, qdi, qddi, tau_out, work):
    """Generalized forces in the independent coordinates,
    ``tau_i = J^T tau(q, qd, J qdd_i + Jdot qd_i)`` (N m or N), into tau_out (n_i,).

    tau is the tree's RNEA (Featherstone 2008, Table 5.1) at q = g(q_i), qd = J qd_i;
    q_i rad or m, qd_i rad/s or m/s, qdd_i rad/s^2 or m/s^2. Returns TREE_OK,
    TREE_BAD_SIZE or TREE_BAD_JOINT (tau_out NaN).
    """
    ni = red.ni
    if (not _sizes_ok(tree, red, work, qi) or qdi.shape[0] < ni or qddi.shape[0] < ni
            or tau_out.shape[0] < ni):
        for a in range(tau_out.shape[0]):
            tau_out[a] = np.nan
        return tr.TREE_BAD_SIZE
    if red.identity:     # q = q_i, J = 1: the tree's RNEA itself
        return tr.rnea(tree, qi, qdi, qddi, tau_out, work)
    n, oq, oqd, oJ, oJd, ov, oM = _offsets(tree)
    q, qd, qdd, tau = work[oq:oq + n], work[oqd:oqd + n], work[oJd:oJd + n], work[oM:oM + n]
    _map(red, qi, qdi, q, qd, work[oJ:oJ + n], qdd)
    for k in range(n):
        if red.index[k] >= 0:
            qdd[k] += work[oJ + k] * qddi[red.index[k]]
    status = tr.rnea(tree, q, qd, qdd, tau, work)
    for a in range(ni):
        tau_out[a] = 0.0 if status == tr.TREE_OK else np.nan
    if status != tr.TREE_OK:
        return status
    for k in range(n):
        if red.index[k] >= 0:
            tau_out[red.index[k]] += work[oJ + k] * tau[k]
    return tr.TREE_OK


@njit(**_JIT)
def reduced_wrench_forces(tree, red, qi, body, point, in_ground, force, torque, in_body, taui_out, work):
    """``taui_out += J^T (J_p^T F + J_w^T T)`` (N m or N): a wrench on tree body ``body``
    (:func:`nmsim.skeleton.tree.wrench_forces`, same arguments) in the independent
    coordinates, by virtual work through the coupler map's Jacobian J; q_i rad or m.
    Returns TREE_OK, TREE_BAD_SIZE or TREE_BAD_JOINT (nothing added)."""
    if not _sizes_ok(tree, red, work, qi) or taui_out.shape[0] < red.ni:
        return tr.TREE_BAD_SIZE
    if red.identity:
        return tr.wrench_forces(tree, qi, body, point, in_ground, force, torque, in_body, taui_out, work)
    n, oq, oqd, oJ, oJd, ov, oM = _offsets(tree)
    q, tau = work[oq:oq + n], work[oM:oM + n]
    _map(red, qi, qi, q, work[oqd:oqd + n], work[oJ:oJ + n], work[oJd:oJd + n])
    for k in range(n):
        tau[k] = 0.0
    status = tr.wrench_forces(tree, q, body, point, in_ground, force, torque, in_body, tau, work)
    if status != tr.TREE_OK:
        return status
    for k in range(n):
        if red.index[k] >= 0:
            taui_out[red.index[k]] += work[oJ + k] * tau[k]
    return tr.TREE_OK


@njit(**_JIT)
def reduced_forward_dynamics(tree, red, qi, qdi, taui, qddi_out, work):
    """Accelerations of the independent coordinates (rad/s^2 or m/s^2):
    ``qdd_i = (J^T M J)^-1 (tau_i - J^T (C qd + G + M Jdot qd_i))``, into qddi_out.

    ``C qd + G + M Jdot qd_i`` is one RNEA pass (Featherstone 2008, Table 5.1) at
    qdd = Jdot qd_i, M the CRBA (Table 6.2), both on one evaluation of the
    joints; the reduced matrix is solved by Cholesky. tau_i (N m or N) are the generalized forces in the independent
    coordinates. Returns TREE_OK, TREE_NOT_POSITIVE_DEFINITE, TREE_NONFINITE,
    TREE_BAD_SIZE or TREE_BAD_JOINT; qddi_out is NaN unless TREE_OK.
    """
    ni = red.ni
    if (not _sizes_ok(tree, red, work, qi) or qdi.shape[0] < ni or taui.shape[0] < ni
            or qddi_out.shape[0] < ni):
        for a in range(qddi_out.shape[0]):
            qddi_out[a] = np.nan
        return tr.TREE_BAD_SIZE
    if red.identity:     # q = q_i, J = 1, Jdot = 0: the tree's forward dynamics itself
        return tr.forward_dynamics(tree, qi, qdi, taui, qddi_out, work)
    n, oq, oqd, oJ, oJd, ov, oM = _offsets(tree)
    nb = tree.parent.shape[0]
    q, qd, jdqd, tau = work[oq:oq + n], work[oqd:oqd + n], work[oJd:oJd + n], work[ov:ov + n]
    _map(red, qi, qdi, q, qd, work[oJ:oJ + n], jdqd)
    # one joint pass shared by the CRBA and the RNEA, as tree.forward_dynamics
    oX, oS, oC, oV, oA, oF, oI, oMt, oB, oT = tr._layout(nb, n)[:10]
    if tr._kinematics(tree, nb, q, qd, TRUE, work, oX, oS, oC) != tr.TREE_OK:
        for a in range(ni):
            qddi_out[a] = np.nan
        return tr.TREE_BAD_JOINT
    tr._crba_pass(tree, nb, n, work, oX, oS, oI, oMt, oT)
    tr._rnea_pass(tree, nb, qd, jdqd, TRUE, tau, ZERO, work, oX, oS, oC, oV, oA, oF)
    for a in range(ni):
        qddi_out[a] = taui[a]
    for k in range(n):
        if red.index[k] >= 0:
            qddi_out[red.index[k]] -= work[oJ + k] * tau[k]
    # J^T M J (n_i x n_i) into the reduction's matrix region, then Cholesky there
    _reduced_mass(red, n, work, oJ, oMt, work[oM:oM + ni * ni].reshape((ni, ni)))
    if not tr._chol_factor(work, oM, ni):
        for a in range(ni):
            qddi_out[a] = np.nan
        return tr.TREE_NOT_POSITIVE_DEFINITE
    tr._chol_solve(work, oM, ni, qddi_out, 0)
    for a in range(ni):
        if not math.isfinite(qddi_out[a]):
            for b in range(ni):
                qddi_out[b] = np.nan
            return tr.TREE_NONFINITE
    return tr.TREE_OK


# --------------------------------------------------------------------------- Python conveniences

def _red(r):
    return r.reduction if isinstance(r, ReducedCoordinates) else r


def full_state_py(red, qi, qdi):
    """``(q, qd)`` of the tree (rad or m, rad/s or m/s) at independent q_i, qd_i (new arrays)."""
    red = _red(red)
    n = red.role.shape[0]
    q, qd = np.empty(n), np.empty(n)
    tr._raise_on(full_state(red, tr._vector("qi", qi, red.ni), tr._vector("qdi", qdi, red.ni), q, qd),
                 "full_state")
    return q, qd


def jacobian(red, qi, qdi=None):
    """``(J (n, n_i), Jdot qd_i (n,))`` at q_i (and qd_i, zero by default): dq/dq_i
    (dimensionless, or m/rad, rad/m for a coupler across kinds) and rad/s^2 or m/s^2."""
    red = _red(red)
    n = red.role.shape[0]
    qi = tr._vector("qi", qi, red.ni)
    qdi = np.zeros(red.ni) if qdi is None else tr._vector("qdi", qdi, red.ni)
    q, qd, j, jd = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    _map(red, qi, qdi, q, qd, j, jd)
    J = np.zeros((n, red.ni))
    rows = np.flatnonzero(red.index >= 0)
    J[rows, red.index[rows]] = j[rows]
    return J, jd


def _check(tree, red):
    if red.role.shape[0] != int(tree.qstart[-1]):
        raise ValueError(f"reduction of {red.role.shape[0]} coordinates for a tree of {int(tree.qstart[-1])}")


def mass_matrix(tree, red, qi) -> np.ndarray:
    """``J^T M J`` (n_i, n_i) at q_i (rad or m): :func:`reduced_mass_matrix`."""
    red = _red(red)
    _check(tree, red)
    M = np.empty((red.ni, red.ni))
    tr._raise_on(reduced_mass_matrix(tree, red, tr._vector("qi", qi, red.ni), M, make_reduction_workspace(tree)),
                 "reduced mass_matrix")
    return M


def inverse_dynamics(tree, red, qi, qdi, qddi) -> np.ndarray:
    """tau_i (n_i,), N m or N: :func:`reduced_inverse_dynamics`."""
    red = _red(red)
    _check(tree, red)
    out = np.empty(red.ni)
    tr._raise_on(reduced_inverse_dynamics(tree, red, tr._vector("qi", qi, red.ni), tr._vector("qdi", qdi, red.ni),
                                          tr._vector("qddi", qddi, red.ni), out, make_reduction_workspace(tree)),
                 "reduced inverse_dynamics")
    return out


def forward_dynamics_py(tree, red, qi, qdi, taui) -> np.ndarray:
    """qdd_i (n_i,), rad/s^2 or m/s^2: :func:`reduced_forward_dynamics`."""
    red = _red(red)
    _check(tree, red)
    out = np.empty(red.ni)
    tr._raise_on(reduced_forward_dynamics(tree, red, tr._vector("qi", qi, red.ni), tr._vector("qdi", qdi, red.ni),
                                          tr._vector("taui", taui, red.ni), out, make_reduction_workspace(tree)),
                 "reduced forward_dynamics")
    return out
