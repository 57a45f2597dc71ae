"""Rigid-body dynamics of a tree of joint models (Featherstone 2008): ``M(q) qdd + C(q, qd) qd + G(q) = tau``.

The skeletal equation (13) of Rengifo et al. (2010) for any tree of the joints
of :mod:`nmsim.skeleton.joints` (OpenSim's weld, pin, slider, universal,
planar and custom joints, and a six-coordinate free joint): ``nb`` bodies, one
joint each, ``nv`` coordinates in all. q is in rad or m per coordinate
(``Tree.coordinate_kind``), qd in rad/s or m/s, qdd in rad/s^2 or m/s^2, tau in
N m or N, M in kg m^2, kg m or kg.

Model (the data a model file gives, validated by :func:`build_tree`):

- bodies ``0..nb-1`` in topological order, ``parent[i] < i`` or ``-1`` (ground);
  body i is moved by ``joints[i]``, whose coordinates are
  ``q[qstart[i]:qstart[i+1]]`` (joint order, then each joint's own order);
- ``origin[i]`` (m) and ``orientation[i]`` (rad, body-fixed X-Y-Z, see
  :func:`rotation_xyz`) place joint i's parent-side frame F in the parent's
  body frame (the ground's for a root); ``child_origin[i]`` and
  ``child_orientation[i]`` place its child-side frame M in body i's frame
  (OpenSim's child offset frame; zero by default: M is body i's frame);
- body i: ``mass[i]`` (kg), ``com[i]`` (m, body frame) and ``inertia[i] =
  [Ixx, Iyy, Izz, Ixy, Ixz, Iyz]`` (kg m^2, about the centre of mass, body frame,
  OpenSim's order); ``gravity`` (m/s^2, ground frame).

The kernels work in each body's child-side frame M_i: :func:`build_tree` moves the
mass properties and the children's placements into it once.

Algorithms (Featherstone, *Rigid Body Dynamics Algorithms*, Springer 2008), each
one generic pass that asks the joint models (:func:`nmsim.skeleton.joints.joint_calc`)
for X_J, S and c_J and never names a joint type: the recursive Newton-Euler
algorithm (Table 5.1) for tau and for the bias ``C qd + G`` (gravity as a
fictitious base acceleration ``-g``), the composite-rigid-body algorithm (Table
6.2) for M, and forward dynamics either by a Cholesky solve of M or by the
articulated-body algorithm (Table 7.1, with multi-coordinate joints).
Spatial vectors are pairs of 3-vectors in each body's frame, angular first.

Compiled interface (``@njit(cache=True)``, allocation-free, callable from other
compiled code and from Python): ``crba(tree, q, M_out, work)``,
``rnea(tree, q, qd, qdd, tau_out, work)``, ``bias(tree, q, qd, out, work)``,
``forward_dynamics(tree, q, qd, tau, qdd_out, work)`` (Cholesky) and
``aba(tree, q, qd, tau, qdd_out, work)`` take a :class:`Tree` and a float64
workspace of at least :func:`workspace_size` entries (:func:`make_workspace`; its
contents need not be initialized) and return a status code
(:data:`TREE_STATUS_REASON`), never raise. The Python conveniences
:func:`mass_matrix`, :func:`bias_forces`, :func:`inverse_dynamics`,
:func:`forward_dynamics_py` and :func:`body_poses` validate, allocate and turn a
bad status into a ``ValueError``.

>>> from nmsim.skeleton import joints as jt
>>> pendulum = build_tree([jt.revolute([0, 0, 1])], parent=[-1], origin=[[0, 0, 0]],
...                       orientation=[[0, 0, 0]], mass=[2.0], com=[[0.5, 0, 0]],
...                       inertia=[[0.1, 0.1, 0.1, 0, 0, 0]], gravity=[0, -9.81, 0])
>>> mass_matrix(pendulum, [0.3])          # 0.1 + 2 * 0.5^2 kg m^2
array([[0.6]])
>>> np.round(bias_forces(pendulum, [0.0], [0.0]), 12)   # m g c, N m
array([9.81])
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from nmsim._nonliteral import FALSE, TRUE, ZERO
from nmsim.skeleton.chain import _add_transformed_inertia, _cross, _rot, _rot_t   # each law once
from nmsim.skeleton.functions import pack_functions
from nmsim.skeleton.joints import JOINT_REVOLUTE, N_JINT, N_JPAR, Joint, joint_calc

__all__ = [
    "N_BODY",
    "TREE_BAD_JOINT",
    "TREE_BAD_SIZE",
    "TREE_NONFINITE",
    "TREE_NOT_POSITIVE_DEFINITE",
    "TREE_OK",
    "TREE_STATUS_REASON",
    "Tree",
    "aba",
    "bias",
    "bias_forces",
    "body_poses",
    "build_tree",
    "crba",
    "forward_dynamics",
    "forward_dynamics_py",
    "inverse_dynamics",
    "make_workspace",
    "mass_matrix",
    "rnea",
    "rotation_xyz",
    "workspace_size",
    "wrench_forces",
    "wrench_generalized_forces",
]

TREE_OK = 0
"""Success."""
TREE_NOT_POSITIVE_DEFINITE = 1
"""A Cholesky pivot of M (or of a joint's articulated D = S^T I^A S) is not positive: qdd is NaN."""
TREE_BAD_SIZE = 2
"""An input, output or the workspace is shorter than the tree needs: nothing computed, outputs NaN."""
TREE_NONFINITE = 3
"""The result is not finite (NaN or inf in q, qd or tau): outputs NaN."""
TREE_BAD_JOINT = 4
"""A joint's type code names no joint model (a Tree not made by build_tree): outputs NaN."""

TREE_STATUS_REASON = {
    TREE_OK: "ok",
    TREE_NOT_POSITIVE_DEFINITE: "mass matrix not positive definite: non-finite q, a body whose mass and "
                                "inertia cannot resist its joint's motion, or a singular joint (a free "
                                "or custom joint at gimbal lock)",
    TREE_BAD_SIZE: "an array is shorter than the tree needs, or the workspace is smaller than "
                   "workspace_size(nb, nv): use make_workspace(tree)",
    TREE_NONFINITE: "non-finite result: check q, qd, qdd and tau for NaN or inf",
    TREE_BAD_JOINT: "unknown joint type code: build the tree with build_tree",
}

_PIVOT_RTOL = 1e-14
"""A Cholesky pivot below this fraction of its diagonal entry means the matrix is singular."""
_INERTIA_RTOL = 1e-12
"""Slack, relative to the trace, of the inertia's positivity check."""

# --------------------------------------------------------------------------- packed constants
#
# Row i of Tree.body: body i's constants in its child-side frame M_i.
_E0, _R0 = 0, 9            # placement of joint i's parent-side frame in the parent's M frame: E0 row-major
_M, _H, _J = 12, 13, 16    # (parent <- F), r0 (m); mass (kg), first moment h = m c (kg m), rotational
_K1, _K2 = 22, 31          # inertia J about M's origin (kg m^2) as (xx, yy, zz, xy, xz, yz);
N_BODY = 40                # a revolute joint's E0 [a]x and E0 [a]x^2 (row-major; zero for other joints)


class Tree(NamedTuple):
    """The packed, immutable model of a tree of joints (one numba argument).

    All arrays are C-contiguous and read-only; nb bodies, nv coordinates; SI
    units. ``jpar``/``jint`` are the joints' rows (layout in
    :mod:`nmsim.skeleton.joints`), ``body`` the bodies' (``_E0`` ... ``_J``
    above), ``fn_*`` the table of every custom joint's axis functions
    (:func:`nmsim.skeleton.functions.pack_functions`).
    """

    parent: np.ndarray           #: int64 (nb,): parent body, -1 for the ground; parent[i] < i
    jtype: np.ndarray            #: int64 (nb,): joint type codes (joints.JOINT_*)
    qstart: np.ndarray           #: int64 (nb + 1,): body i's coordinates are q[qstart[i]:qstart[i+1]]
    jpar: np.ndarray             #: (nb, N_JPAR): joint constants (axes, constant transform values)
    jint: np.ndarray             #: int64 (nb, N_JINT): custom axes' coordinates and functions
    body: np.ndarray             #: (nb, N_BODY): placement and mass properties, child-side frame
    gravity: np.ndarray          #: (3,) m/s^2, ground frame
    fn_kinds: np.ndarray         #: int64 (nf,): law codes of the axis functions
    fn_offsets: np.ndarray       #: int64 (nf + 1,): their records in fn_data
    fn_data: np.ndarray          #: float64: the records
    coordinate_kind: np.ndarray  #: int64 (nv,): joints.COORD_ROTATIONAL (rad), _TRANSLATIONAL (m), _COUPLED


# --------------------------------------------------------------------------- building

def rotation_xyz(orientation) -> np.ndarray:
    """Rotation matrix (3, 3) of body-fixed X-Y-Z angles ``(rx, ry, rz)`` in rad:
    ``R = Rx(rx) @ Ry(ry) @ Rz(rz)`` (OpenSim's frame orientation); it maps
    coordinates in the rotated frame to the reference frame.

    >>> np.round(rotation_xyz([0.0, 0.0, np.pi / 2]) @ [1.0, 0.0, 0.0], 12)
    array([0., 1., 0.])
    """
    rx, ry, rz = np.asarray(orientation, dtype=float).reshape(3)
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    Ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    Rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    return Rx @ Ry @ Rz


def _frozen(a, dtype=float):
    arr = np.array(a, dtype=dtype, order="C")      # a copy: the caller's array stays writeable
    arr.setflags(write=False)
    return arr


def _array(name, value, shape):
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be finite, got {arr}")
    return arr


def _check_inertia(i, I3):
    """Positive semi-definite. The triangle inequality I1 + I2 >= I3 of a physical body is
    not required: OpenSim accepts bodies that break it (leg6dof9musc's toes_r, moments
    0, 0, 9.0e-4 kg m^2), and a positive semi-definite inertia keeps M so."""
    lam = np.linalg.eigvalsh(I3)
    if lam[0] < -_INERTIA_RTOL * abs(np.trace(I3)):
        raise ValueError(f"inertia[{i}]: not positive semi-definite (principal moments {lam} kg m^2)")


def build_tree(joints, parent, origin, orientation, mass, com, inertia, gravity,
               child_origin=None, child_orientation=None) -> Tree:
    """Validate a tree of joints and pack it into a :class:`Tree`.

    ``joints``: nb :class:`~nmsim.skeleton.joints.Joint` (one per body). Shapes:
    ``parent`` (nb,) int, ``origin`` (nb, 3) m, ``orientation`` (nb, 3) rad
    (body-fixed X-Y-Z), ``mass`` (nb,) kg, ``com`` (nb, 3) m, ``inertia`` (nb, 6)
    ``[Ixx, Iyy, Izz, Ixy, Ixz, Iyz]`` kg m^2 about the centre of mass,
    ``gravity`` (3,) m/s^2; ``child_origin`` (nb, 3) m and ``child_orientation``
    (nb, 3) rad, zero if None. See the module docstring for the frames. Raises
    ``ValueError`` naming the argument and the body (a negative mass, an inertia
    that is not positive semi-definite, non-finite numbers, a parent out of order).
    """
    joints = list(joints)
    par = np.asarray(parent)
    if par.ndim != 1 or par.shape[0] < 1:
        raise ValueError(f"parent: expected a non-empty 1-D array, got shape {par.shape}")
    if not np.issubdtype(par.dtype, np.integer):
        if not np.all(np.equal(np.mod(par, 1), 0)):
            raise ValueError(f"parent: expected integers, got {par}")
    par = par.astype(np.int64)
    nb = par.shape[0]
    if len(joints) != nb:
        raise ValueError(f"joints: expected {nb} (one per body), got {len(joints)}")
    for i, p in enumerate(par):
        if not -1 <= p < i:
            raise ValueError(f"parent[{i}] = {p}: bodies must be in topological order "
                             f"(-1 for the ground or a parent index < {i})")
    for i, joint in enumerate(joints):
        if not isinstance(joint, Joint):
            raise ValueError(f"joints[{i}]: expected a Joint (joints.revolute(...), ...), "
                             f"got {type(joint).__name__}")
    origin = _array("origin", origin, (nb, 3))
    orientation = _array("orientation", orientation, (nb, 3))
    mass = _array("mass", mass, (nb,))
    com = _array("com", com, (nb, 3))
    inertia = _array("inertia", inertia, (nb, 6))
    gravity = _array("gravity", gravity, (3,))
    child_origin = np.zeros((nb, 3)) if child_origin is None else _array("child_origin", child_origin, (nb, 3))
    child_orientation = (np.zeros((nb, 3)) if child_orientation is None
                         else _array("child_orientation", child_orientation, (nb, 3)))

    # joints: coordinates, constants, and one table of every custom joint's functions
    qstart = np.zeros(nb + 1, dtype=np.int64)
    jtype = np.empty(nb, dtype=np.int64)
    jpar = np.empty((nb, N_JPAR))
    jint = np.empty((nb, N_JINT), dtype=np.int64)
    functions, kinds = [], []
    for i, joint in enumerate(joints):
        qstart[i + 1] = qstart[i] + joint.nq
        jtype[i] = joint.type
        jpar[i] = joint.jpar
        jint[i] = joint.jint
        for k in range(6, N_JINT):
            if jint[i, k] >= 0:
                jint[i, k] = len(functions) + joint.jint[k]
        functions.extend(joint.functions)
        kinds.extend(joint.coordinate_kind)
    fn_kinds, fn_offsets, fn_data = pack_functions(functions)

    # bodies: everything in the child-side frame M_i = (Rc, rc) in body i's frame B_i
    Rc = np.array([rotation_xyz(child_orientation[i]) for i in range(nb)])
    body = np.empty((nb, N_BODY))
    for i in range(nb):
        if not mass[i] >= 0.0:
            raise ValueError(f"mass[{i}]: must be >= 0 kg, got {mass[i]}")
        Ixx, Iyy, Izz, Ixy, Ixz, Iyz = inertia[i]
        I3 = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])
        _check_inertia(i, I3)
        R = Rc[i].T                                   # B_i coordinates -> M_i coordinates
        c = R @ (com[i] - child_origin[i])
        J = R @ I3 @ R.T + mass[i] * (c @ c * np.eye(3) - np.outer(c, c))   # parallel axes: about M's origin
        E0, r0 = rotation_xyz(orientation[i]), origin[i].copy()
        p = par[i]
        if p >= 0:                                    # F_i placed in B_p: move it into M_p
            E0 = Rc[p].T @ E0
            r0 = Rc[p].T @ (r0 - child_origin[p])
        body[i, _E0:_E0 + 9] = E0.ravel()
        body[i, _R0:_R0 + 3] = r0
        body[i, _K1:] = 0.0
        if joints[i].type == JOINT_REVOLUTE:          # E0 Rot(a, q) = E0 + sin q E0 [a]x + (1 - cos q) E0 [a]x^2
            A = np.cross(np.eye(3), joints[i].jpar[:3])    # [a]x: row k is e_k x a, so A v = a x v
            body[i, _K1:_K1 + 9] = (E0 @ A).ravel()
            body[i, _K2:_K2 + 9] = (E0 @ A @ A).ravel()
        body[i, _M] = mass[i]
        body[i, _H:_H + 3] = mass[i] * c
        body[i, _J:_J + 6] = J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]
    return Tree(parent=_frozen(par, np.int64), jtype=_frozen(jtype, np.int64), qstart=_frozen(qstart, np.int64),
                jpar=_frozen(jpar), jint=_frozen(jint, np.int64), body=_frozen(body), gravity=_frozen(gravity),
                fn_kinds=_frozen(fn_kinds, np.int64), fn_offsets=_frozen(fn_offsets, np.int64),
                fn_data=_frozen(fn_data), coordinate_kind=_frozen(np.array(kinds, dtype=np.int64), np.int64))


# --------------------------------------------------------------------------- compile options
#
# As in chain.py: no reference counting (the kernels allocate nothing, numba refuses
# to compile an allocation then). Only the smallest helpers are inlined (``_INLINE``); the passes are
# real calls, compiled once: docs/performance.md, "Compile time".
_JIT = dict(cache=True, error_model="numpy", _nrt=False)
_INLINE = dict(_JIT, inline="always")


# --------------------------------------------------------------------------- workspace

@njit(**_INLINE)
def _layout(nb, nv):
    """Offsets of the workspace regions (and its size, last):

    X 12 nb (each body's R, r in its parent's frame) | S 6 nv | c_J 6 nb | v, a, f 6 nb each |
    composite inertia 10 nb | M nv^2 | rhs nv | scratch 114 |
    articulated inertia 36 nb | p^A 6 nb | U 6 nv | D's factor 36 nb | u nv
    """
    oX = 0
    oS = oX + 12 * nb
    oC = oS + 6 * nv
    oV = oC + 6 * nb
    oA = oV + 6 * nb
    oF = oA + 6 * nb
    oI = oF + 6 * nb
    oM = oI + 10 * nb
    oB = oM + nv * nv
    oT = oB + nv
    oIA = oT + 114
    oPA = oIA + 36 * nb
    oU = oPA + 6 * nb
    oD = oU + 6 * nv
    ou = oD + 36 * nb
    return oX, oS, oC, oV, oA, oF, oI, oM, oB, oT, oIA, oPA, oU, oD, ou, ou + nv


@njit(**_JIT)
def workspace_size(nb, nv):
    """Length of the float64 workspace for nb bodies and nv coordinates (njit and Python)."""
    return _layout(nb, nv)[-1]


def make_workspace(tree: Tree) -> np.ndarray:
    """A zeroed float64 workspace of :func:`workspace_size` entries for ``tree``."""
    return np.zeros(workspace_size(tree.parent.shape[0], int(tree.qstart[-1])))


# --------------------------------------------------------------------------- spatial algebra
#
# A body's transform from its parent (R, r) sits at work[o:o+12]: R row-major maps
# the body's coordinates to the parent's, r (m) is the body frame's origin in the
# parent's. As Plücker transforms (Featherstone 2008, ch. 2):
#   X (w, v)   = (R^T w, R^T (v - r x w))            motion, parent -> body
#   X^T (n, f) = (R n + r x R f, R f)                force,  body -> parent


@njit(**_INLINE)
def _x_motion(work, o, k):
    """X m for the motion vector m at work[k:k+6], X at work[o:o+12]."""
    tx, ty, tz = _cross(work[o + 9], work[o + 10], work[o + 11], work[k], work[k + 1], work[k + 2])
    wx, wy, wz = _rot_t(work, o, work[k], work[k + 1], work[k + 2])
    vx, vy, vz = _rot_t(work, o, work[k + 3] - tx, work[k + 4] - ty, work[k + 5] - tz)
    return wx, wy, wz, vx, vy, vz


@njit(**_INLINE)
def _xt_force_add(work, o, nx, ny, nz, fx, fy, fz, k):
    """work[k:k+6] += X^T (n, f), X at work[o:o+12]."""
    fx, fy, fz = _rot(work, o, fx, fy, fz)
    nx, ny, nz = _rot(work, o, nx, ny, nz)
    tx, ty, tz = _cross(work[o + 9], work[o + 10], work[o + 11], fx, fy, fz)
    work[k] += nx + tx
    work[k + 1] += ny + ty
    work[k + 2] += nz + tz
    work[k + 3] += fx
    work[k + 4] += fy
    work[k + 5] += fz


@njit(**_INLINE)
def _inertia_times(m, hx, hy, hz, Jxx, Jyy, Jzz, Jxy, Jxz, Jyz, wx, wy, wz, vx, vy, vz):
    """Rigid-body inertia times a motion vector: ``I (w, v) = (J w + h x v, m v - h x w)``
    about a point other than the centre of
    mass (Featherstone 2008, ch. 2)."""
    tx, ty, tz = _cross(hx, hy, hz, vx, vy, vz)
    nx = Jxx * wx + Jxy * wy + Jxz * wz + tx
    ny = Jxy * wx + Jyy * wy + Jyz * wz + ty
    nz = Jxz * wx + Jyz * wy + Jzz * wz + tz
    tx, ty, tz = _cross(hx, hy, hz, wx, wy, wz)
    return nx, ny, nz, m * vx - tx, m * vy - ty, m * vz - tz


@njit(**_INLINE)
def _fill_nan(x, n):
    for i in range(min(n, x.shape[0])):
        x[i] = np.nan


# --------------------------------------------------------------------------- passes

@njit(**_JIT)
def _kinematics(tree, nb, q, qd, with_c, work, oX, oS, oC):
    """Each joint's X_J, S and (if with_c) c_J from its joint model; then body i's
    transform from its parent, ``R = E0 R_J``, ``r = r0 + E0 p_J``, into work[oX+12i:].
    Returns TREE_OK or TREE_BAD_JOINT."""
    B = tree.body
    for i in range(nb):
        qo = tree.qstart[i]
        o = oX + 12 * i
        if tree.jtype[i] == JOINT_REVOLUTE:
            # the revolute joint model (joints._revolute: R_J = Rot(a, q) by Rodrigues, p_J = 0,
            # S = (a, 0), c_J = 0) composed with E0 through the constants of build_tree
            sq = math.sin(q[qo])
            vq = 1.0 - math.cos(q[qo])
            for k in range(9):
                work[o + k] = B[i, _E0 + k] + sq * B[i, _K1 + k] + vq * B[i, _K2 + k]
            work[o + 9], work[o + 10], work[o + 11] = B[i, _R0], B[i, _R0 + 1], B[i, _R0 + 2]
            s = oS + 6 * qo
            work[s], work[s + 1], work[s + 2] = tree.jpar[i, 0], tree.jpar[i, 1], tree.jpar[i, 2]
            work[s + 3] = work[s + 4] = work[s + 5] = 0.0
            if with_c:
                c = oC + 6 * i
                for k in range(6):
                    work[c + k] = 0.0
            continue
        if joint_calc(tree.jtype[i], i, tree.qstart[i + 1] - qo, tree.jpar, tree.jint, tree.fn_kinds,
                      tree.fn_offsets, tree.fn_data, q, qd, qo, with_c, work, o, oS + 6 * qo, oC + 6 * i) != 0:
            return TREE_BAD_JOINT
        px, py, pz = work[o + 9], work[o + 10], work[o + 11]
        a0, a1, a2, a3, a4, a5, a6, a7, a8 = (work[o], work[o + 1], work[o + 2], work[o + 3], work[o + 4],
                                              work[o + 5], work[o + 6], work[o + 7], work[o + 8])
        for r in range(3):
            e0, e1, e2 = B[i, _E0 + 3 * r], B[i, _E0 + 3 * r + 1], B[i, _E0 + 3 * r + 2]
            work[o + 3 * r] = e0 * a0 + e1 * a3 + e2 * a6
            work[o + 3 * r + 1] = e0 * a1 + e1 * a4 + e2 * a7
            work[o + 3 * r + 2] = e0 * a2 + e1 * a5 + e2 * a8
            work[o + 9 + r] = B[i, _R0 + r] + e0 * px + e1 * py + e2 * pz
    return TREE_OK


@njit(**_JIT)
def _rnea_pass(tree, nb, qd, qdd, with_qdd, out, o_out, work, oX, oS, oC, oV, oA, oF):
    """Featherstone (2008) Table 5.1 with the base accelerating at -g; joints already evaluated.

    Forward: ``v_J = S qd``, ``v_i = X_i v_p + v_J``, ``a_i = X_i a_p + S qdd + c_J +
    v_i x v_J``, ``f_i = I_i a_i + v_i x* I_i v_i``; backward: ``tau_i = S_i^T f_i``,
    ``f_p += X_i^T f_i``. v in (rad/s, m/s), a in (rad/s^2, m/s^2), f in (N m, N);
    tau (N m or N) into out[o_out:o_out+nv]; qdd is not read unless with_qdd.
    """
    B = tree.body
    g = tree.gravity
    for i in range(nb):
        p = tree.parent[i]
        o = oX + 12 * i
        qo = tree.qstart[i]
        nq = tree.qstart[i + 1] - qo
        if p < 0:       # the ground: v_p = 0, a_p = (0, -g)
            wx = wy = wz = vx = vy = vz = bx = by = bz = 0.0
            cx, cy, cz = _rot_t(work, o, -g[0], -g[1], -g[2])
        else:
            wx, wy, wz, vx, vy, vz = _x_motion(work, o, oV + 6 * p)
            bx, by, bz, cx, cy, cz = _x_motion(work, o, oA + 6 * p)
        k = oC + 6 * i                                  # + c_J
        bx, by, bz = bx + work[k], by + work[k + 1], bz + work[k + 2]
        cx, cy, cz = cx + work[k + 3], cy + work[k + 4], cz + work[k + 5]
        jwx = jwy = jwz = jvx = jvy = jvz = 0.0         # v_J = S qd; + S qdd
        for d in range(nq):
            s = oS + 6 * (qo + d)
            u = qd[qo + d]
            jwx, jwy, jwz = jwx + work[s] * u, jwy + work[s + 1] * u, jwz + work[s + 2] * u
            jvx, jvy, jvz = jvx + work[s + 3] * u, jvy + work[s + 4] * u, jvz + work[s + 5] * u
            if with_qdd:
                u = qdd[qo + d]
                bx, by, bz = bx + work[s] * u, by + work[s + 1] * u, bz + work[s + 2] * u
                cx, cy, cz = cx + work[s + 3] * u, cy + work[s + 4] * u, cz + work[s + 5] * u
        # + v_i x v_J = (X v_p) x v_J = (w x jw, w x jv + v x jw)
        tx, ty, tz = _cross(wx, wy, wz, jwx, jwy, jwz)
        bx, by, bz = bx + tx, by + ty, bz + tz
        tx, ty, tz = _cross(wx, wy, wz, jvx, jvy, jvz)
        t2x, t2y, t2z = _cross(vx, vy, vz, jwx, jwy, jwz)
        cx, cy, cz = cx + tx + t2x, cy + ty + t2y, cz + tz + t2z
        wx, wy, wz, vx, vy, vz = wx + jwx, wy + jwy, wz + jwz, vx + jvx, vy + jvy, vz + jvz
        k = oV + 6 * i
        work[k], work[k + 1], work[k + 2], work[k + 3], work[k + 4], work[k + 5] = wx, wy, wz, vx, vy, vz
        k = oA + 6 * i
        work[k], work[k + 1], work[k + 2], work[k + 3], work[k + 4], work[k + 5] = bx, by, bz, cx, cy, cz
        # f = I a + v x* (I v), with I v = (L, Q): v x* (L, Q) = (w x L + v x Q, w x Q)
        m = B[i, _M]
        hx, hy, hz = B[i, _H], B[i, _H + 1], B[i, _H + 2]
        Jxx, Jyy, Jzz, Jxy, Jxz, Jyz = B[i, _J], B[i, _J + 1], B[i, _J + 2], B[i, _J + 3], B[i, _J + 4], B[i, _J + 5]
        Lx, Ly, Lz, Qx, Qy, Qz = _inertia_times(m, hx, hy, hz, Jxx, Jyy, Jzz, Jxy, Jxz, Jyz, wx, wy, wz, vx, vy, vz)
        nx, ny, nz, fx, fy, fz = _inertia_times(m, hx, hy, hz, Jxx, Jyy, Jzz, Jxy, Jxz, Jyz, bx, by, bz, cx, cy, cz)
        tx, ty, tz = _cross(wx, wy, wz, Lx, Ly, Lz)
        t2x, t2y, t2z = _cross(vx, vy, vz, Qx, Qy, Qz)
        t3x, t3y, t3z = _cross(wx, wy, wz, Qx, Qy, Qz)
        k = oF + 6 * i
        work[k], work[k + 1], work[k + 2] = nx + tx + t2x, ny + ty + t2y, nz + tz + t2z
        work[k + 3], work[k + 4], work[k + 5] = fx + t3x, fy + t3y, fz + t3z
    for i in range(nb - 1, -1, -1):
        k = oF + 6 * i
        qo = tree.qstart[i]
        for d in range(tree.qstart[i + 1] - qo):
            s = oS + 6 * (qo + d)
            out[o_out + qo + d] = (work[s] * work[k] + work[s + 1] * work[k + 1] + work[s + 2] * work[k + 2]
                                   + work[s + 3] * work[k + 3] + work[s + 4] * work[k + 4]
                                   + work[s + 5] * work[k + 5])
        p = tree.parent[i]
        if p >= 0:
            _xt_force_add(work, oX + 12 * i, work[k], work[k + 1], work[k + 2], work[k + 3], work[k + 4],
                          work[k + 5], oF + 6 * p)


@njit(**_INLINE)
def _dot6(work, a, b):
    return (work[a] * work[b] + work[a + 1] * work[b + 1] + work[a + 2] * work[b + 2]
            + work[a + 3] * work[b + 3] + work[a + 4] * work[b + 4] + work[a + 5] * work[b + 5])


@njit(**_JIT)
def _crba_pass(tree, nb, nv, work, oX, oS, oI, oM, oT):
    """Featherstone (2008) Table 6.2; joints already evaluated; M (kg m^2, kg m or kg)
    into work[oM:oM+nv^2], row-major.

    For i = nb-1..0: ``F = I^c_i S_i`` (6 x nq_i), ``M_ii = S_i^T F``; then repeatedly
    ``F = X_j^T F``, ``j = parent(j)``, ``M_ji = M_ij^T = S_j^T F`` up to the root;
    finally ``I^c_parent(i) += X_i^T I^c_i X_i``.
    """
    B = tree.body
    for k in range(oM, oM + nv * nv):     # entries of unrelated branches stay zero
        work[k] = 0.0
    for i in range(nb):
        for k in range(10):
            work[oI + 10 * i + k] = B[i, _M + k]
    for i in range(nb - 1, -1, -1):
        k = oI + 10 * i
        m = work[k]
        hx, hy, hz = work[k + 1], work[k + 2], work[k + 3]
        Jxx, Jyy, Jzz, Jxy, Jxz, Jyz = work[k + 4], work[k + 5], work[k + 6], work[k + 7], work[k + 8], work[k + 9]
        qo = tree.qstart[i]
        nq = tree.qstart[i + 1] - qo
        for d in range(nq):
            s = oS + 6 * (qo + d)
            f = oT + 6 * d
            (work[f], work[f + 1], work[f + 2], work[f + 3], work[f + 4],
             work[f + 5]) = _inertia_times(m, hx, hy, hz, Jxx, Jyy, Jzz, Jxy, Jxz, Jyz, work[s], work[s + 1],
                                           work[s + 2], work[s + 3], work[s + 4], work[s + 5])
            for e in range(d + 1):
                mij = _dot6(work, oS + 6 * (qo + e), f)
                work[oM + (qo + d) * nv + qo + e] = mij
                work[oM + (qo + e) * nv + qo + d] = mij
        j = i
        while nq > 0 and tree.parent[j] >= 0:
            o = oX + 12 * j
            for d in range(nq):
                f = oT + 6 * d
                nx, ny, nz = _rot(work, o, work[f], work[f + 1], work[f + 2])
                fx, fy, fz = _rot(work, o, work[f + 3], work[f + 4], work[f + 5])
                tx, ty, tz = _cross(work[o + 9], work[o + 10], work[o + 11], fx, fy, fz)
                work[f], work[f + 1], work[f + 2] = nx + tx, ny + ty, nz + tz
                work[f + 3], work[f + 4], work[f + 5] = fx, fy, fz
            j = tree.parent[j]
            qj = tree.qstart[j]
            for e in range(tree.qstart[j + 1] - qj):
                s = oS + 6 * (qj + e)
                for d in range(nq):
                    mij = _dot6(work, s, oT + 6 * d)
                    work[oM + (qj + e) * nv + qo + d] = mij
                    work[oM + (qo + d) * nv + qj + e] = mij
        p = tree.parent[i]
        if p >= 0:
            o = oX + 12 * i   # X = (R at work[o:o+9], r at work[o+9:o+12]): I_p += X^T I_c X
            _add_transformed_inertia(work, o, work[o + 9], work[o + 10], work[o + 11], k, oI + 10 * p)


@njit(**_INLINE)
def _chol_factor(work, o, n):
    """``A = L L^T`` in place over the lower triangle of the row-major n x n A at work[o:],
    its diagonal holding ``1 / L_jj``. False if a pivot is below _PIVOT_RTOL of its
    diagonal entry (or NaN)."""
    for j in range(n):
        kj = o + j * n
        d = work[kj + j]
        for k in range(j):
            d -= work[kj + k] * work[kj + k]
        if not (d > _PIVOT_RTOL * abs(work[kj + j])):
            return False
        inv = 1.0 / math.sqrt(d)
        work[kj + j] = inv
        for i in range(j + 1, n):
            ki = o + i * n
            s = work[ki + j]
            for k in range(j):
                s -= work[ki + k] * work[kj + k]
            work[ki + j] = s * inv
    return True


@njit(**_INLINE)
def _chol_solve(work, o, n, x, ox):
    """Solve ``L L^T y = x`` in place on x[ox:ox+n], L from :func:`_chol_factor` at work[o:]."""
    for i in range(n):                  # L z = x
        ki = o + i * n
        s = x[ox + i]
        for k in range(i):
            s -= work[ki + k] * x[ox + k]
        x[ox + i] = s * work[ki + i]
    for i in range(n - 1, -1, -1):      # L^T y = z
        s = x[ox + i]
        for k in range(i + 1, n):
            s -= work[o + k * n + i] * x[ox + k]
        x[ox + i] = s * work[o + i * n + i]


@njit(**_JIT)
def _add_articulated_inertia(work, o, kc, kt, kp):
    """``I_p += X^T I X`` for the symmetric 6 x 6 I = [[A, B], [B^T, C]] at work[kc:kc+36]
    (row-major, child frame; X at work[o:o+12]), into work[kp:kp+36]. Blockwise, with
    A', B', C' = R (A, B, C) R^T: ``[[A' + [r]x B'^T - (B' + [r]x C') [r]x, B' + [r]x C'],
    [..^T, C']]``; work[kt:kt+36]
    is scratch."""
    for blk in range(3):                        # A', B', C' into kt + 9 blk
        r0 = 0 if blk < 2 else 3
        c0 = 0 if blk == 0 else 3
        for r in range(3):                      # T = (block) R^T, row r
            for c in range(3):
                acc = 0.0
                for k in range(3):
                    acc += work[kc + 6 * (r0 + r) + c0 + k] * work[o + 3 * c + k]
                work[kt + 27 + 3 * r + c] = acc
        for r in range(3):                      # R T
            for c in range(3):
                acc = 0.0
                for k in range(3):
                    acc += work[o + 3 * r + k] * work[kt + 27 + 3 * k + c]
                work[kt + 9 * blk + 3 * r + c] = acc
    rx, ry, rz = work[o + 9], work[o + 10], work[o + 11]
    kA, kB, kC = kt, kt + 9, kt + 18
    for c in range(3):                          # TR = B' + [r]x C' (column c), into kp's top right
        x, y, z = _cross(rx, ry, rz, work[kC + c], work[kC + 3 + c], work[kC + 6 + c])
        work[kt + 27 + c] = work[kB + c] + x
        work[kt + 30 + c] = work[kB + 3 + c] + y
        work[kt + 33 + c] = work[kB + 6 + c] + z
    for r in range(3):
        for c in range(3):
            # ([r]x B'^T)_rc = (r x (row c of B'))_r;  (TR [r]x)_rc = -(r x (row r of TR))_c
            bx, by, bz = _cross(rx, ry, rz, work[kB + 3 * c], work[kB + 3 * c + 1], work[kB + 3 * c + 2])
            tx, ty, tz = _cross(rx, ry, rz, work[kt + 27 + 3 * r], work[kt + 28 + 3 * r], work[kt + 29 + 3 * r])
            rb = bx if r == 0 else (by if r == 1 else bz)
            tr_ = tx if c == 0 else (ty if c == 1 else tz)
            work[kp + 6 * r + c] += work[kA + 3 * r + c] + rb + tr_
            work[kp + 6 * r + 3 + c] += work[kt + 27 + 3 * r + c]
            work[kp + 6 * (3 + c) + r] += work[kt + 27 + 3 * r + c]
            work[kp + 6 * (3 + r) + 3 + c] += work[kC + 3 * r + c]


@njit(**_JIT)
def _aba_pass(tree, nb, qd, tau, qdd, work, oX, oS, oC, oV, oA, oT, oIA, oPA, oU, oD, ou):
    """Featherstone (2008) Table 7.1 (articulated-body algorithm) with multi-coordinate
    joints (D = S^T U is nq x nq); joints already evaluated (with c_J). Returns a status;
    qdd (rad/s^2 or m/s^2) into qdd[0:nv].

    Forward: ``v_i = X_i v_p + v_J``, ``c_i = c_J + v_i x v_J``, ``I^A_i = I_i``,
    ``p^A_i = v_i x* I_i v_i``. Backward: ``U_i = I^A_i S_i``, ``D_i = S_i^T U_i``,
    ``u_i = tau_i - S_i^T p^A_i``; ``I^a = I^A - U D^-1 U^T``,
    ``p^a = p^A + I^a c + U D^-1 u``; ``I^A_p += X^T I^a X``, ``p^A_p += X^T p^a``.
    Forward: ``a' = X_i a_p + c_i`` (a_ground = (0, -g)), ``qdd_i = D^-1 (u_i - U_i^T a')``,
    ``a_i = a' + S_i qdd_i``.
    """
    B = tree.body
    g = tree.gravity
    oW, oIa, oTmp, oy = oT, oT + 36, oT + 72, oT + 108
    for i in range(nb):
        p = tree.parent[i]
        o = oX + 12 * i
        qo = tree.qstart[i]
        nq = tree.qstart[i + 1] - qo
        if p < 0:
            wx = wy = wz = vx = vy = vz = 0.0
        else:
            wx, wy, wz, vx, vy, vz = _x_motion(work, o, oV + 6 * p)
        jwx = jwy = jwz = jvx = jvy = jvz = 0.0
        for d in range(nq):
            s = oS + 6 * (qo + d)
            u = qd[qo + d]
            jwx, jwy, jwz = jwx + work[s] * u, jwy + work[s + 1] * u, jwz + work[s + 2] * u
            jvx, jvy, jvz = jvx + work[s + 3] * u, jvy + work[s + 4] * u, jvz + work[s + 5] * u
        k = oC + 6 * i                  # c_i = c_J + (X v_p) x v_J, kept in a_i's place until pass 3
        tx, ty, tz = _cross(wx, wy, wz, jwx, jwy, jwz)
        t2x, t2y, t2z = _cross(wx, wy, wz, jvx, jvy, jvz)
        t3x, t3y, t3z = _cross(vx, vy, vz, jwx, jwy, jwz)
        a = oA + 6 * i
        work[a], work[a + 1], work[a + 2] = work[k] + tx, work[k + 1] + ty, work[k + 2] + tz
        work[a + 3] = work[k + 3] + t2x + t3x
        work[a + 4] = work[k + 4] + t2y + t3y
        work[a + 5] = work[k + 5] + t2z + t3z
        wx, wy, wz, vx, vy, vz = wx + jwx, wy + jwy, wz + jwz, vx + jvx, vy + jvy, vz + jvz
        k = oV + 6 * i
        work[k], work[k + 1], work[k + 2], work[k + 3], work[k + 4], work[k + 5] = wx, wy, wz, vx, vy, vz
        m = B[i, _M]
        hx, hy, hz = B[i, _H], B[i, _H + 1], B[i, _H + 2]
        Jxx, Jyy, Jzz, Jxy, Jxz, Jyz = B[i, _J], B[i, _J + 1], B[i, _J + 2], B[i, _J + 3], B[i, _J + 4], B[i, _J + 5]
        Lx, Ly, Lz, Qx, Qy, Qz = _inertia_times(m, hx, hy, hz, Jxx, Jyy, Jzz, Jxy, Jxz, Jyz, wx, wy, wz, vx, vy, vz)
        tx, ty, tz = _cross(wx, wy, wz, Lx, Ly, Lz)
        t2x, t2y, t2z = _cross(vx, vy, vz, Qx, Qy, Qz)
        t3x, t3y, t3z = _cross(wx, wy, wz, Qx, Qy, Qz)
        k = oPA + 6 * i
        work[k], work[k + 1], work[k + 2] = tx + t2x, ty + t2y, tz + t2z
        work[k + 3], work[k + 4], work[k + 5] = t3x, t3y, t3z
        # I^A_i = I_i = [[J, [h]x], [[h]x^T, m 1]], row-major 6 x 6
        k = oIA + 36 * i
        vals = (Jxx, Jxy, Jxz, 0.0, -hz, hy,
                Jxy, Jyy, Jyz, hz, 0.0, -hx,
                Jxz, Jyz, Jzz, -hy, hx, 0.0,
                0.0, hz, -hy, m, 0.0, 0.0,
                -hz, 0.0, hx, 0.0, m, 0.0,
                hy, -hx, 0.0, 0.0, 0.0, m)
        for r in range(36):
            work[k + r] = vals[r]
    for i in range(nb - 1, -1, -1):
        p = tree.parent[i]
        o = oX + 12 * i
        qo = tree.qstart[i]
        nq = tree.qstart[i + 1] - qo
        kI = oIA + 36 * i
        kp = oPA + 6 * i
        for d in range(nq):                             # U = I^A S, u = tau - S^T p^A
            s = oS + 6 * (qo + d)
            uo = oU + 6 * (qo + d)
            for r in range(6):
                acc = 0.0
                for c in range(6):
                    acc += work[kI + 6 * r + c] * work[s + c]
                work[uo + r] = acc
            work[ou + qo + d] = tau[qo + d] - _dot6(work, s, kp)
        kD = oD + 36 * i                                # D = S^T U, factored
        for d in range(nq):
            for e in range(nq):
                work[kD + d * nq + e] = _dot6(work, oS + 6 * (qo + d), oU + 6 * (qo + e))
        if not _chol_factor(work, kD, nq):
            return TREE_NOT_POSITIVE_DEFINITE
        if p < 0:
            continue
        for r in range(6):                              # W = U D^-1, row by row
            for d in range(nq):
                work[oW + 6 * r + d] = work[oU + 6 * (qo + d) + r]
            _chol_solve(work, kD, nq, work, oW + 6 * r)
        for d in range(nq):                             # y = D^-1 u
            work[oy + d] = work[ou + qo + d]
        _chol_solve(work, kD, nq, work, oy)
        for r in range(6):                              # I^a = I^A - W U^T
            for c in range(6):
                acc = work[kI + 6 * r + c]
                for d in range(nq):
                    acc -= work[oW + 6 * r + d] * work[oU + 6 * (qo + d) + c]
                work[oIa + 6 * r + c] = acc
        kc = oA + 6 * i                                 # p^a = p^A + I^a c + U y, into work[oTmp:]
        for r in range(6):
            acc = work[kp + r]
            for c in range(6):
                acc += work[oIa + 6 * r + c] * work[kc + c]
            for d in range(nq):
                acc += work[oU + 6 * (qo + d) + r] * work[oy + d]
            work[oTmp + r] = acc
        _xt_force_add(work, o, work[oTmp], work[oTmp + 1], work[oTmp + 2], work[oTmp + 3], work[oTmp + 4],
                      work[oTmp + 5], oPA + 6 * p)
        _add_articulated_inertia(work, o, oIa, oTmp, oIA + 36 * p)
    for i in range(nb):
        p = tree.parent[i]
        o = oX + 12 * i
        qo = tree.qstart[i]
        nq = tree.qstart[i + 1] - qo
        a = oA + 6 * i
        if p < 0:
            bx, by, bz = 0.0, 0.0, 0.0
            cx, cy, cz = _rot_t(work, o, -g[0], -g[1], -g[2])
        else:
            bx, by, bz, cx, cy, cz = _x_motion(work, o, oA + 6 * p)
        bx, by, bz = bx + work[a], by + work[a + 1], bz + work[a + 2]
        cx, cy, cz = cx + work[a + 3], cy + work[a + 4], cz + work[a + 5]
        for d in range(nq):                             # qdd = D^-1 (u - U^T a')
            uo = oU + 6 * (qo + d)
            qdd[qo + d] = work[ou + qo + d] - (work[uo] * bx + work[uo + 1] * by + work[uo + 2] * bz
                                               + work[uo + 3] * cx + work[uo + 4] * cy + work[uo + 5] * cz)
        _chol_solve(work, oD + 36 * i, nq, qdd, qo)
        for d in range(nq):                             # a = a' + S qdd
            s = oS + 6 * (qo + d)
            u = qdd[qo + d]
            bx, by, bz = bx + work[s] * u, by + work[s + 1] * u, bz + work[s + 2] * u
            cx, cy, cz = cx + work[s + 3] * u, cy + work[s + 4] * u, cz + work[s + 5] * u
        work[a], work[a + 1], work[a + 2], work[a + 3], work[a + 4], work[a + 5] = bx, by, bz, cx, cy, cz
    return TREE_OK


# --------------------------------------------------------------------------- kernels

@njit(**_JIT)
def crba(tree, q, M_out, work):
    """Joint-space mass matrix M(q) of (13), generalized: into M_out (nv, nv); q rad or m.

    Composite-rigid-body algorithm (Featherstone 2008, Table 6.2). Entry (i, j) is in
    kg m^2 (two rotational coordinates), kg m (one of each) or kg (two translational).
    Returns TREE_OK, TREE_BAD_SIZE (M_out NaN) for a short q, M_out or workspace, or
    TREE_BAD_JOINT.
    """
    nb = tree.parent.shape[0]
    nv = tree.qstart[nb]
    if (work.shape[0] < workspace_size(nb, nv) or q.shape[0] < nv or M_out.shape[0] < nv
            or M_out.shape[1] < nv):
        for i in range(M_out.shape[0]):
            _fill_nan(M_out[i], M_out.shape[1])
        return TREE_BAD_SIZE
    oX, oS, oC, oV, oA, oF, oI, oM, oB, oT = _layout(nb, nv)[:10]
    if _kinematics(tree, nb, q, q, FALSE, work, oX, oS, oC) != TREE_OK:
        for i in range(nv):
            _fill_nan(M_out[i], nv)
        return TREE_BAD_JOINT
    _crba_pass(tree, nb, nv, work, oX, oS, oI, oM, oT)
    for i in range(nv):
        for j in range(nv):
            M_out[i, j] = work[oM + i * nv + j]
    return TREE_OK


@njit(**_JIT)
def rnea(tree, q, qd, qdd, tau_out, work):
    """Inverse dynamics of (13), generalized: ``tau = M qdd + C qd + G`` (N m or N) into tau_out.

    Recursive Newton-Euler (Featherstone 2008, Table 5.1), gravity included;
    q rad or m, qd rad/s or m/s, qdd rad/s^2 or m/s^2. Returns TREE_OK,
    TREE_BAD_SIZE or TREE_BAD_JOINT (tau_out NaN).
    """
    nb = tree.parent.shape[0]
    nv = tree.qstart[nb]
    if (work.shape[0] < workspace_size(nb, nv) or q.shape[0] < nv or qd.shape[0] < nv or qdd.shape[0] < nv
            or tau_out.shape[0] < nv):
        _fill_nan(tau_out, nv)
        return TREE_BAD_SIZE
    oX, oS, oC, oV, oA, oF = _layout(nb, nv)[:6]
    if _kinematics(tree, nb, q, qd, TRUE, work, oX, oS, oC) != TREE_OK:
        _fill_nan(tau_out, nv)
        return TREE_BAD_JOINT
    _rnea_pass(tree, nb, qd, qdd, TRUE, tau_out, ZERO, work, oX, oS, oC, oV, oA, oF)
    return TREE_OK


@njit(**_JIT)
def bias(tree, q, qd, out, work):
    """Bias forces ``C(q, qd) qd + G(q)`` of (13), generalized (N m or N) into out: rnea with qdd = 0.

    q rad or m, qd rad/s or m/s. Returns TREE_OK, TREE_BAD_SIZE or TREE_BAD_JOINT (out NaN).
    """
    nb = tree.parent.shape[0]
    nv = tree.qstart[nb]
    if work.shape[0] < workspace_size(nb, nv) or q.shape[0] < nv or qd.shape[0] < nv or out.shape[0] < nv:
        _fill_nan(out, nv)
        return TREE_BAD_SIZE
    oX, oS, oC, oV, oA, oF = _layout(nb, nv)[:6]
    if _kinematics(tree, nb, q, qd, TRUE, work, oX, oS, oC) != TREE_OK:
        _fill_nan(out, nv)
        return TREE_BAD_JOINT
    _rnea_pass(tree, nb, qd, qd, FALSE, out, ZERO, work, oX, oS, oC, oV, oA, oF)
    return TREE_OK


@njit(**_JIT)
def forward_dynamics(tree, q, qd, tau, qdd_out, work):
    """Forward dynamics of (13), generalized: ``qdd = M^-1 (tau - C qd - G)`` (rad/s^2 or m/s^2).

    The joints are evaluated once and shared by the CRBA (M, Featherstone 2008,
    Table 6.2) and the RNEA bias pass (Table 5.1); M is solved by Cholesky.
    q rad or m, qd rad/s or m/s, tau N m or N. Returns TREE_OK,
    TREE_NOT_POSITIVE_DEFINITE, TREE_NONFINITE, TREE_BAD_SIZE or TREE_BAD_JOINT;
    qdd_out is NaN unless TREE_OK.
    """
    nb = tree.parent.shape[0]
    nv = tree.qstart[nb]
    if (work.shape[0] < workspace_size(nb, nv) or q.shape[0] < nv or qd.shape[0] < nv or tau.shape[0] < nv
            or qdd_out.shape[0] < nv):
        _fill_nan(qdd_out, nv)
        return TREE_BAD_SIZE
    oX, oS, oC, oV, oA, oF, oI, oM, oB, oT = _layout(nb, nv)[:10]
    if _kinematics(tree, nb, q, qd, TRUE, work, oX, oS, oC) != TREE_OK:
        _fill_nan(qdd_out, nv)
        return TREE_BAD_JOINT
    _crba_pass(tree, nb, nv, work, oX, oS, oI, oM, oT)
    _rnea_pass(tree, nb, qd, qd, FALSE, qdd_out, ZERO, work, oX, oS, oC, oV, oA, oF)
    for i in range(nv):
        qdd_out[i] = tau[i] - qdd_out[i]
    if not _chol_factor(work, oM, nv):
        _fill_nan(qdd_out, nv)
        return TREE_NOT_POSITIVE_DEFINITE
    _chol_solve(work, oM, nv, qdd_out, 0)
    for i in range(nv):
        if not math.isfinite(qdd_out[i]):
            _fill_nan(qdd_out, nv)
            return TREE_NONFINITE
    return TREE_OK


@njit(**_JIT)
def aba(tree, q, qd, tau, qdd_out, work):
    """Forward dynamics of (13), generalized, by the articulated-body algorithm
    (Featherstone 2008, Table 7.1): the same qdd as :func:`forward_dynamics`
    (rad/s^2 or m/s^2) in O(nb) instead of O(nv^3). Same arguments and status codes.
    """
    nb = tree.parent.shape[0]
    nv = tree.qstart[nb]
    if (work.shape[0] < workspace_size(nb, nv) or q.shape[0] < nv or qd.shape[0] < nv or tau.shape[0] < nv
            or qdd_out.shape[0] < nv):
        _fill_nan(qdd_out, nv)
        return TREE_BAD_SIZE
    oX, oS, oC, oV, oA, oF, oI, oM, oB, oT, oIA, oPA, oU, oD, ou = _layout(nb, nv)[:15]
    if _kinematics(tree, nb, q, qd, TRUE, work, oX, oS, oC) != TREE_OK:
        _fill_nan(qdd_out, nv)
        return TREE_BAD_JOINT
    status = _aba_pass(tree, nb, qd, tau, qdd_out, work, oX, oS, oC, oV, oA, oT, oIA, oPA, oU, oD, ou)
    if status != TREE_OK:
        _fill_nan(qdd_out, nv)
        return status
    for i in range(nv):
        if not math.isfinite(qdd_out[i]):
            _fill_nan(qdd_out, nv)
            return TREE_NONFINITE
    return TREE_OK


@njit(**_JIT)
def _poses(tree, q, R_out, p_out, work):
    """Each body's child-side frame in the ground frame: R_out (nb, 3, 3), p_out (nb, 3) m."""
    nb = tree.parent.shape[0]
    nv = tree.qstart[nb]
    oX, oS, oC = _layout(nb, nv)[:3]
    if _kinematics(tree, nb, q, q, FALSE, work, oX, oS, oC) != TREE_OK:
        return TREE_BAD_JOINT
    for i in range(nb):
        o = oX + 12 * i
        p = tree.parent[i]
        for r in range(3):
            for c in range(3):
                if p < 0:
                    R_out[i, r, c] = work[o + 3 * r + c]
                else:
                    R_out[i, r, c] = (R_out[p, r, 0] * work[o + c] + R_out[p, r, 1] * work[o + 3 + c]
                                      + R_out[p, r, 2] * work[o + 6 + c])
            if p < 0:
                p_out[i, r] = work[o + 9 + r]
            else:
                p_out[i, r] = (p_out[p, r] + R_out[p, r, 0] * work[o + 9] + R_out[p, r, 1] * work[o + 10]
                               + R_out[p, r, 2] * work[o + 11])
    return TREE_OK


@njit(**_JIT)
def wrench_forces(tree, q, body, point, in_ground, force, torque, in_body, tau_out, work):
    """Generalized forces of a wrench applied to a body, by virtual work:
    ``tau_out += J_p(q)^T F + J_w(q)^T T`` (N m or N), added to tau_out (nv,).

    ``force`` F (3,) N and ``torque`` T (3,) N m are in the ground frame; F acts at
    ``point`` (3,) m, given in body ``body``'s child-side frame M_body, or in the
    ground frame if ``in_ground`` (OpenSim's ExternalForce with its point expressed
    in ground: the point of the body that is there at q); with ``in_body`` the force
    and torque are given in M_body instead (a force that turns with the body); J_p is the
    point's linear-velocity Jacobian and J_w the body's angular-velocity Jacobian
    (Featherstone 2008, §2.8, the power ``F . v_x + T . w`` of the wrench). For each
    ancestor j of the body (itself included) and each of its coordinates with
    motion subspace column ``S = (s_w, s_v)`` in M_j: ``tau += (R_j s_w) . (T + (x - p_j)
    x F) + (R_j s_v) . F``, with (R_j, p_j) the pose of M_j and x the point, both in
    ground. Only the joints of bodies ``0..body`` are evaluated (the tree's
    topological order puts every ancestor there): a wrench on the pelvis of
    gait10dof18musc's 8-body tree evaluates one joint, not eight. Uses the workspace's
    articulated-inertia region for the poses (not to be called between the passes
    of another kernel). Returns TREE_OK, TREE_BAD_SIZE (nothing added) or
    TREE_BAD_JOINT.
    """
    nb = tree.parent.shape[0]
    nv = tree.qstart[nb]
    if (work.shape[0] < workspace_size(nb, nv) or q.shape[0] < nv or tau_out.shape[0] < nv
            or body < 0 or body >= nb or point.shape[0] < 3 or force.shape[0] < 3 or torque.shape[0] < 3):
        return TREE_BAD_SIZE
    oX, oS, oC, oV, oA, oF, oI, oM, oB, oT, oIA = _layout(nb, nv)[:11]
    if _kinematics(tree, body + 1, q, q, FALSE, work, oX, oS, oC) != TREE_OK:
        return TREE_BAD_JOINT
    for i in range(body + 1):             # ground poses of M_0..M_body at oIA + 12 i (R row-major, p)
        o = oX + 12 * i
        g = oIA + 12 * i
        p = tree.parent[i]
        if p < 0:
            for k in range(12):
                work[g + k] = work[o + k]
            continue
        gp = oIA + 12 * p
        for r in range(3):
            for c in range(3):
                work[g + 3 * r + c] = (work[gp + 3 * r] * work[o + c] + work[gp + 3 * r + 1] * work[o + 3 + c]
                                       + work[gp + 3 * r + 2] * work[o + 6 + c])
            work[g + 9 + r] = (work[gp + 9 + r] + work[gp + 3 * r] * work[o + 9]
                               + work[gp + 3 * r + 1] * work[o + 10] + work[gp + 3 * r + 2] * work[o + 11])
    gb = oIA + 12 * body
    if in_ground:
        xx, xy, xz = point[0], point[1], point[2]
    else:
        xx, xy, xz = _rot(work, gb, point[0], point[1], point[2])
        xx, xy, xz = xx + work[gb + 9], xy + work[gb + 10], xz + work[gb + 11]
    fx, fy, fz = force[0], force[1], force[2]
    Tx, Ty, Tz = torque[0], torque[1], torque[2]
    if in_body:
        fx, fy, fz = _rot(work, gb, fx, fy, fz)
        Tx, Ty, Tz = _rot(work, gb, Tx, Ty, Tz)
    j = body
    while j >= 0:
        g = oIA + 12 * j
        mx, my, mz = _cross(xx - work[g + 9], xy - work[g + 10], xz - work[g + 11], fx, fy, fz)
        mx, my, mz = mx + Tx, my + Ty, mz + Tz
        qo = tree.qstart[j]
        for d in range(tree.qstart[j + 1] - qo):
            s = oS + 6 * (qo + d)
            wx, wy, wz = _rot(work, g, work[s], work[s + 1], work[s + 2])
            vx, vy, vz = _rot(work, g, work[s + 3], work[s + 4], work[s + 5])
            tau_out[qo + d] += wx * mx + wy * my + wz * mz + vx * fx + vy * fy + vz * fz
        j = tree.parent[j]
    return TREE_OK


# --------------------------------------------------------------------------- Python conveniences

def _vector(name, value, n):
    arr = np.ascontiguousarray(value, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {arr.shape}")
    return arr


def _raise_on(status, what):
    if status != TREE_OK:
        raise ValueError(f"{what}: {TREE_STATUS_REASON[status]}")


def _nv(tree):
    return int(tree.qstart[-1])


def mass_matrix(tree: Tree, q) -> np.ndarray:
    """Mass matrix M(q) of (13), generalized, shape (nv, nv); q (nv,) rad or m.
    Symmetric positive definite for a well-posed tree (new array)."""
    nv = _nv(tree)
    M = np.empty((nv, nv))
    _raise_on(crba(tree, _vector("q", q, nv), M, make_workspace(tree)), "mass_matrix")
    return M


def bias_forces(tree: Tree, q, qd) -> np.ndarray:
    """Bias forces ``C(q, qd) qd + G(q)`` of (13), generalized, N m or N, shape (nv,)."""
    nv = _nv(tree)
    out = np.empty(nv)
    _raise_on(bias(tree, _vector("q", q, nv), _vector("qd", qd, nv), out, make_workspace(tree)), "bias_forces")
    return out


def inverse_dynamics(tree: Tree, q, qd, qdd) -> np.ndarray:
    """Generalized forces ``tau = M qdd + C qd + G`` of (13), generalized, N m or N, shape (nv,)."""
    nv = _nv(tree)
    out = np.empty(nv)
    _raise_on(rnea(tree, _vector("q", q, nv), _vector("qd", qd, nv), _vector("qdd", qdd, nv), out,
                   make_workspace(tree)), "inverse_dynamics")
    return out


def forward_dynamics_py(tree: Tree, q, qd, tau, method: str = "cholesky") -> np.ndarray:
    """Accelerations ``qdd = M^-1 (tau - C qd - G)`` of (13), generalized, rad/s^2 or m/s^2,
    shape (nv,), by ``method`` ``"cholesky"`` (:func:`forward_dynamics`) or ``"aba"``
    (:func:`aba`). Raises ``ValueError`` with the reason if the kernel reports a fault."""
    kernels = {"cholesky": forward_dynamics, "aba": aba}
    if method not in kernels:
        raise ValueError(f"method: expected 'cholesky' or 'aba', got {method!r}")
    nv = _nv(tree)
    out = np.empty(nv)
    _raise_on(kernels[method](tree, _vector("q", q, nv), _vector("qd", qd, nv), _vector("tau", tau, nv), out,
                              make_workspace(tree)), f"forward_dynamics ({method})")
    return out


def body_poses(tree: Tree, q):
    """``(R (nb, 3, 3), p (nb, 3))``: each body's child-side frame M_i in the ground frame
    (R maps M_i coordinates to ground coordinates, p in m) at q (nv,) rad or m."""
    nb, nv = tree.parent.shape[0], _nv(tree)
    R, p = np.empty((nb, 3, 3)), np.empty((nb, 3))
    _raise_on(_poses(tree, _vector("q", q, nv), R, p, make_workspace(tree)), "body_poses")
    return R, p


def wrench_generalized_forces(tree: Tree, q, body: int, point, force, torque=None, *,
                              in_ground: bool = False, in_body: bool = False) -> np.ndarray:
    """Generalized forces (N m or N, shape (nv,)) of a force ``force`` (3,) N at
    ``point`` (3,) m of body ``body`` (in its child-side frame M_body, or in the
    ground frame if ``in_ground``), and a torque ``torque`` (3,) N m (zero if
    None), both in the ground frame (in M_body if ``in_body``), at q (nv,):
    :func:`wrench_forces` (``J_p^T F + J_w^T T``)."""
    nb, nv = tree.parent.shape[0], _nv(tree)
    if not (isinstance(body, (int, np.integer)) and 0 <= body < nb):
        raise ValueError(f"body: expected an index 0..{nb - 1}, got {body!r}")
    out = np.zeros(nv)
    T = np.zeros(3) if torque is None else _vector("torque", torque, 3)
    _raise_on(wrench_forces(tree, _vector("q", q, nv), int(body), _vector("point", point, 3), bool(in_ground),
                            _vector("force", force, 3), T, bool(in_body), out, make_workspace(tree)),
              "wrench_forces")
    return out
