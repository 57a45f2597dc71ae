"""Rigid-body dynamics (13) of a tree of revolute joints in 3-D (Featherstone 2008).

``M(q) qdd + C(q, qd) qd + G(q) = tau``, the skeletal equation (13) of Rengifo
et al. (2010) generalized from the planar two-link arm to any tree of
one-degree-of-freedom revolute joints: q in rad, qd in rad/s, qdd in rad/s^2,
tau in N m, M in kg m^2.

Model (the data a model file gives, validated by :func:`build_chain`):

- joints ``0..n-1`` in topological order, ``parent[i] < i`` or ``-1`` (ground);
  joint i moves segment i;
- ``origin[i]`` (m) and ``orientation[i]`` (rad, body-fixed X-Y-Z, see
  :func:`rotation_xyz`) place joint i's frame in its parent's segment frame;
- ``axis[i]``: unit vector in the joint frame; segment i's frame is the joint
  frame rotated by ``+q_i`` about it (right-hand rule), so the two coincide at
  ``q_i = 0``;
- segment i: ``mass[i]`` (kg), ``com[i]`` (m, segment frame) and ``inertia[i] =
  [Ixx, Iyy, Izz, Ixy, Ixz, Iyz]`` (kg m^2, about the centre of mass, segment
  frame, OpenSim's order); ``gravity`` (m/s^2, ground frame).

Algorithms (Featherstone, *Rigid Body Dynamics Algorithms*, Springer 2008):
the recursive Newton-Euler algorithm (Table 5.1) for ``tau`` and for the bias
``C qd + G`` (gravity as a fictitious base acceleration ``-g``), the
composite-rigid-body algorithm (Table 6.2) for ``M``, and a Cholesky solve for
forward dynamics. Spatial vectors are written out as pairs of 3-vectors in each
segment's own frame (angular first), and every 6x6 product is done with scalars.

Compiled interface (``@njit(cache=True)``, allocation-free, callable from
other compiled code and from Python): ``crba(chain, q, M_out, work)``,
``rnea(chain, q, qd, qdd, tau_out, work)``, ``bias(chain, q, qd, out, work)``
and ``forward_dynamics(chain, q, qd, tau, qdd_out, work)`` take a
:class:`Chain` and a float64 workspace of at least :func:`workspace_size`
entries (:func:`make_workspace`; its contents need not be initialized) and
return a status code (:data:`CHAIN_STATUS_REASON`), never raise. The Python
conveniences :func:`mass_matrix`, :func:`bias_forces`,
:func:`inverse_dynamics` and :func:`forward_dynamics_py` validate, allocate and
turn a bad status into a ``ValueError``.

Cost (``benchmarks/chain_bench.py``): forward_dynamics about 0.22 us for two
joints, 0.35 us for three, 0.7 us for six and 1.9 us for twelve.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from nmsim._nonliteral import FALSE, TRUE, ZERO

__all__ = [
    "CHAIN_BAD_SIZE",
    "CHAIN_NONFINITE",
    "CHAIN_NOT_POSITIVE_DEFINITE",
    "CHAIN_OK",
    "CHAIN_STATUS_REASON",
    "Chain",
    "AXIS_TOL",
    "N_PACKED",
    "bias",
    "bias_forces",
    "build_chain",
    "crba",
    "forward_dynamics",
    "forward_dynamics_py",
    "inverse_dynamics",
    "make_workspace",
    "mass_matrix",
    "rnea",
    "rotation_xyz",
    "workspace_size",
]

CHAIN_OK = 0
"""Success."""
CHAIN_NOT_POSITIVE_DEFINITE = 1
"""A Cholesky pivot of M is not positive (NaN in q, or a joint moving no mass or inertia): qdd is NaN."""
CHAIN_BAD_SIZE = 2
"""An input, output or the workspace is shorter than the chain needs: nothing computed, outputs NaN."""
CHAIN_NONFINITE = 3
"""The result is not finite (NaN or inf in qd, qdd or tau): outputs NaN."""

CHAIN_STATUS_REASON = {
    CHAIN_OK: "ok",
    CHAIN_NOT_POSITIVE_DEFINITE: "mass matrix not positive definite: non-finite q, or a segment whose "
                                 "mass and inertia cannot resist its joint's motion",
    CHAIN_BAD_SIZE: "an array is shorter than the number of joints, or the workspace is smaller than "
                    "workspace_size(n): use make_workspace(chain)",
    CHAIN_NONFINITE: "non-finite result: check q, qd, qdd and tau for NaN or inf",
}

AXIS_TOL = 1e-9
"""A joint axis whose norm differs from 1 by more than this is rejected, not normalized."""
_PIVOT_RTOL = 1e-14
"""A Cholesky pivot below this fraction of its diagonal entry of M means M is singular."""
_INERTIA_RTOL = 1e-12
"""Slack, relative to the trace, of the inertia's positivity and triangle-inequality checks."""


# --------------------------------------------------------------------------- packed constants
#
# Row i of Chain.packed, the kernels' copy of joint i's and segment i's constants:
_E0, _K1, _K2 = 0, 9, 18   # E0, E0 [a]x, E0 [a]x^2, row-major: R(q) = E0 + sin q K1 + (1 - cos q) K2
_R0, _AX = 27, 30          # joint origin r0 (m, parent frame), unit axis a
_M, _H, _J = 33, 34, 37    # mass (kg), first moment h = m c (kg m), and the rotational
N_PACKED = 43              # inertia J about the segment origin (kg m^2) as (xx, yy, zz, xy, xz, yz)


class Chain(NamedTuple):
    """The packed, immutable model of a revolute tree (one numba argument).

    All arrays are C-contiguous and read-only; n joints; SI units. The first
    eight fields are the model as given (inertia as a matrix); ``packed`` holds
    what the kernels read besides ``parent`` and ``gravity``, derived by
    :func:`build_chain`: one row per joint (columns ``_E0`` ... ``_J`` above).
    """

    parent: np.ndarray        #: int64 (n,): parent joint, -1 for the ground; parent[i] < i
    E0: np.ndarray            #: (n, 3, 3): joint frame's rotation in the parent frame (parent <- joint)
    r0: np.ndarray            #: (n, 3) m: joint frame's origin in the parent frame
    axis: np.ndarray          #: (n, 3): unit joint axis, joint (= segment) frame
    mass: np.ndarray          #: (n,) kg
    com: np.ndarray           #: (n, 3) m, segment frame
    inertia3: np.ndarray      #: (n, 3, 3) kg m^2 about the centre of mass, segment frame
    gravity: np.ndarray       #: (3,) m/s^2, ground frame
    packed: np.ndarray        #: (n, N_PACKED): the kernels' copy of the constants, one row per joint


# --------------------------------------------------------------------------- building

def rotation_xyz(orientation) -> np.ndarray:
    """Rotation matrix (3, 3) of body-fixed X-Y-Z angles ``(rx, ry, rz)`` in rad:
    ``R = Rx(rx) @ Ry(ry) @ Rz(rz)`` (OpenSim's joint-frame orientation); it maps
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


def _skew(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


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
    """Positive semi-definite, principal moments satisfying the triangle inequality."""
    lam = np.linalg.eigvalsh(I3)
    tol = _INERTIA_RTOL * abs(np.trace(I3))
    if lam[0] < -tol:
        raise ValueError(f"inertia[{i}]: not positive semi-definite (principal moments {lam} kg m^2)")
    if lam[0] + lam[1] < lam[2] - tol:
        raise ValueError(f"inertia[{i}]: principal moments {lam} kg m^2 violate the triangle "
                         "inequality I1 + I2 >= I3")


def build_chain(parent, origin, orientation, axis, mass, com, inertia, gravity) -> Chain:
    """Validate a revolute tree and pack it into a :class:`Chain`.

    Shapes (n joints): ``parent`` (n,) int, ``origin`` (n, 3) m, ``orientation``
    (n, 3) rad (body-fixed X-Y-Z), ``axis`` (n, 3) unit vectors, ``mass`` (n,) kg,
    ``com`` (n, 3) m, ``inertia`` (n, 6) ``[Ixx, Iyy, Izz, Ixy, Ixz, Iyz]`` kg m^2
    about the centre of mass, ``gravity`` (3,) m/s^2. See the module docstring for
    the frames. Axes within :data:`AXIS_TOL` of unit length are normalized.
    Raises ``ValueError`` naming the argument and the joint.

    A pendulum of 2 kg, centre of mass 0.5 m from the pivot, 0.1 kg m^2 about it:
    ``M = 0.1 + 2 * 0.5^2`` kg m^2, and horizontal it needs ``2 * 9.81 * 0.5`` N m.

    >>> chain = build_chain(parent=[-1], origin=[[0, 0, 0]], orientation=[[0, 0, 0]],
    ...                     axis=[[0, 0, 1]], mass=[2.0], com=[[0.5, 0, 0]],
    ...                     inertia=[[0.1, 0.1, 0.1, 0, 0, 0]], gravity=[0, -9.81, 0])
    >>> mass_matrix(chain, [0.3])
    array([[0.6]])
    >>> np.round(bias_forces(chain, [0.0], [0.0]), 12)
    array([9.81])
    """
    par = np.asarray(parent)
    if par.ndim != 1 or par.shape[0] < 1:
        raise ValueError(f"parent: expected a non-empty 1-D array, got shape {par.shape}")
    if not np.issubdtype(par.dtype, np.integer):
        if not np.all(np.equal(np.mod(par, 1), 0)):
            raise ValueError(f"parent: expected integers, got {par}")
    par = par.astype(np.int64)
    n = par.shape[0]
    for i, p in enumerate(par):
        if not -1 <= p < i:
            raise ValueError(f"parent[{i}] = {p}: joints must be in topological order "
                             f"(-1 for the ground or a parent index < {i})")
    origin = _array("origin", origin, (n, 3))
    orientation = _array("orientation", orientation, (n, 3))
    axis = _array("axis", axis, (n, 3)).copy()
    mass = _array("mass", mass, (n,))
    com = _array("com", com, (n, 3))
    inertia = _array("inertia", inertia, (n, 6))
    gravity = _array("gravity", gravity, (3,))

    E0 = np.empty((n, 3, 3))
    I3 = np.empty((n, 3, 3))
    P = np.empty((n, N_PACKED))
    for i in range(n):
        norm = np.linalg.norm(axis[i])
        if abs(norm - 1.0) > AXIS_TOL:
            raise ValueError(f"axis[{i}]: must be a unit vector (within {AXIS_TOL}), got norm {norm}")
        axis[i] /= norm
        if not mass[i] >= 0.0:
            raise ValueError(f"mass[{i}]: must be >= 0 kg, got {mass[i]}")
        Ixx, Iyy, Izz, Ixy, Ixz, Iyz = inertia[i]
        I3[i] = [[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]]
        _check_inertia(i, I3[i])
        E0[i] = rotation_xyz(orientation[i])
        A = _skew(axis[i])
        c = com[i]
        J = I3[i] + mass[i] * (c @ c * np.eye(3) - np.outer(c, c))   # parallel axes: about the origin
        P[i, _E0:_E0 + 9] = E0[i].ravel()
        P[i, _K1:_K1 + 9] = (E0[i] @ A).ravel()
        P[i, _K2:_K2 + 9] = (E0[i] @ A @ A).ravel()
        P[i, _R0:_R0 + 3] = origin[i]
        P[i, _AX:_AX + 3] = axis[i]
        P[i, _M] = mass[i]
        P[i, _H:_H + 3] = mass[i] * c
        P[i, _J:_J + 6] = J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]
    return Chain(parent=_frozen(par, np.int64), E0=_frozen(E0), r0=_frozen(origin), axis=_frozen(axis),
                 mass=_frozen(mass), com=_frozen(com), inertia3=_frozen(I3), gravity=_frozen(gravity),
                 packed=_frozen(P))


@njit(cache=True)
def workspace_size(n):
    """Length of the float64 workspace for an n-joint chain (njit and Python)."""
    return n * n + 38 * n


def make_workspace(chain: Chain) -> np.ndarray:
    """A zeroed float64 workspace of :func:`workspace_size` entries for ``chain``."""
    return np.zeros(workspace_size(chain.parent.shape[0]))


# --------------------------------------------------------------------------- compile options
#
# Without numba's reference counting (``_nrt=False``): the kernels allocate
# nothing (numba refuses to compile an allocation then), and the incref/decref
# of the Chain's arrays at every call cost a third of a 2-joint
# forward_dynamics (measured: 0.31 -> 0.22 us). No fastmath: it gained < 3 %.
# Only the smallest helpers are inlined (``_INLINE``): docs/performance.md, "Compile time".
_JIT = dict(cache=True, error_model="numpy", _nrt=False)
_INLINE = dict(_JIT, inline="always")


# --------------------------------------------------------------------------- 3-vector algebra


@njit(**_INLINE)
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(**_INLINE)
def _rot(w, o, x, y, z):
    """R v with R row-major in w[o:o+9]."""
    return (w[o] * x + w[o + 1] * y + w[o + 2] * z,
            w[o + 3] * x + w[o + 4] * y + w[o + 5] * z,
            w[o + 6] * x + w[o + 7] * y + w[o + 8] * z)


@njit(**_INLINE)
def _rot_t(w, o, x, y, z):
    """R^T v with R row-major in w[o:o+9]."""
    return (w[o] * x + w[o + 3] * y + w[o + 6] * z,
            w[o + 1] * x + w[o + 4] * y + w[o + 7] * z,
            w[o + 2] * x + w[o + 5] * y + w[o + 8] * z)


# --------------------------------------------------------------------------- passes

@njit(**_JIT)
def _joint_rotations(P, n, q, work):
    """``R_i = E0_i Rot(a_i, q_i) = E0 + sin q K1 + (1 - cos q) K2`` (Rodrigues) into work[9i:9i+9]."""
    for i in range(n):
        s = math.sin(q[i])
        vc = 1.0 - math.cos(q[i])
        o = 9 * i
        for k in range(9):
            work[o + k] = P[i, _E0 + k] + s * P[i, _K1 + k] + vc * P[i, _K2 + k]


@njit(**_JIT)
def _rnea_pass(P, parent, g, n, qd, qdd, with_qdd, out, o_out, work):
    """Featherstone (2008) Table 5.1 with the base accelerating at -g; rotations already in work.

    Forward: ``v_i = X_i v_p + S qd``, ``a_i = X_i a_p + S qdd + v_i x S qd``,
    ``f_i = I_i a_i + v_i x* I_i v_i``; backward: ``tau_i = S^T f_i``,
    ``f_p += X_i^T f_i``. Here ``S = (a, 0)``, ``X_i (w, v) = (R^T w, R^T (v - r x w))``,
    ``X_i^T (n, f) = (R n + r x R f, R f)`` and ``I (w, v) = (J w + h x v, m v - h x w)``.
    Writes tau (N m) to out[o_out:o_out+n]; qdd is not read unless with_qdd.
    """
    oV, oA, oF = 9 * n, 15 * n, 21 * n
    for i in range(n):
        p = parent[i]
        o = 9 * i
        sx, sy, sz = P[i, _AX], P[i, _AX + 1], P[i, _AX + 2]
        if p < 0:       # the ground: v_p = 0, a_p = (0, -g)
            wx = wy = wz = vx = vy = vz = bx = by = bz = 0.0
            cx, cy, cz = _rot_t(work, o, -g[0], -g[1], -g[2])
        else:           # X_i v_p, X_i a_p
            rx, ry, rz = P[i, _R0], P[i, _R0 + 1], P[i, _R0 + 2]
            k = oV + 6 * p
            wx, wy, wz = _rot_t(work, o, work[k], work[k + 1], work[k + 2])
            tx, ty, tz = _cross(rx, ry, rz, work[k], work[k + 1], work[k + 2])
            vx, vy, vz = _rot_t(work, o, work[k + 3] - tx, work[k + 4] - ty, work[k + 5] - tz)
            k = oA + 6 * p
            bx, by, bz = _rot_t(work, o, work[k], work[k + 1], work[k + 2])
            tx, ty, tz = _cross(rx, ry, rz, work[k], work[k + 1], work[k + 2])
            cx, cy, cz = _rot_t(work, o, work[k + 3] - tx, work[k + 4] - ty, work[k + 5] - tz)
        ux, uy, uz = sx * qd[i], sy * qd[i], sz * qd[i]          # S qd
        wx, wy, wz = wx + ux, wy + uy, wz + uz
        if with_qdd:
            bx, by, bz = bx + sx * qdd[i], by + sy * qdd[i], bz + sz * qdd[i]
        tx, ty, tz = _cross(wx, wy, wz, ux, uy, uz)
        bx, by, bz = bx + tx, by + ty, bz + tz
        tx, ty, tz = _cross(vx, vy, vz, ux, uy, uz)
        cx, cy, cz = cx + tx, cy + ty, cz + tz
        k = oV + 6 * i
        work[k], work[k + 1], work[k + 2], work[k + 3], work[k + 4], work[k + 5] = wx, wy, wz, vx, vy, vz
        k = oA + 6 * i
        work[k], work[k + 1], work[k + 2], work[k + 3], work[k + 4], work[k + 5] = bx, by, bz, cx, cy, cz
        # momentum I v = (L, Q); force f = I a + (w x L + v x Q, w x Q)
        m = P[i, _M]
        hx, hy, hz = P[i, _H], P[i, _H + 1], P[i, _H + 2]
        Jxx, Jyy, Jzz, Jxy, Jxz, Jyz = (P[i, _J], P[i, _J + 1], P[i, _J + 2],
                                        P[i, _J + 3], P[i, _J + 4], P[i, _J + 5])
        tx, ty, tz = _cross(hx, hy, hz, vx, vy, vz)
        Lx = Jxx * wx + Jxy * wy + Jxz * wz + tx
        Ly = Jxy * wx + Jyy * wy + Jyz * wz + ty
        Lz = Jxz * wx + Jyz * wy + Jzz * wz + tz
        tx, ty, tz = _cross(hx, hy, hz, wx, wy, wz)
        Qx, Qy, Qz = m * vx - tx, m * vy - ty, m * vz - tz
        tx, ty, tz = _cross(hx, hy, hz, cx, cy, cz)
        t2x, t2y, t2z = _cross(wx, wy, wz, Lx, Ly, Lz)
        t3x, t3y, t3z = _cross(vx, vy, vz, Qx, Qy, Qz)
        k = oF + 6 * i
        work[k] = Jxx * bx + Jxy * by + Jxz * bz + tx + t2x + t3x
        work[k + 1] = Jxy * bx + Jyy * by + Jyz * bz + ty + t2y + t3y
        work[k + 2] = Jxz * bx + Jyz * by + Jzz * bz + tz + t2z + t3z
        tx, ty, tz = _cross(hx, hy, hz, bx, by, bz)
        t2x, t2y, t2z = _cross(wx, wy, wz, Qx, Qy, Qz)
        work[k + 3], work[k + 4], work[k + 5] = m * cx - tx + t2x, m * cy - ty + t2y, m * cz - tz + t2z
    for i in range(n - 1, -1, -1):
        k = oF + 6 * i
        nx, ny, nz, fx, fy, fz = work[k], work[k + 1], work[k + 2], work[k + 3], work[k + 4], work[k + 5]
        out[o_out + i] = P[i, _AX] * nx + P[i, _AX + 1] * ny + P[i, _AX + 2] * nz
        p = parent[i]
        if p >= 0:
            fx, fy, fz = _rot(work, 9 * i, fx, fy, fz)
            nx, ny, nz = _rot(work, 9 * i, nx, ny, nz)
            tx, ty, tz = _cross(P[i, _R0], P[i, _R0 + 1], P[i, _R0 + 2], fx, fy, fz)
            k = oF + 6 * p
            work[k] += nx + tx
            work[k + 1] += ny + ty
            work[k + 2] += nz + tz
            work[k + 3] += fx
            work[k + 4] += fy
            work[k + 5] += fz


@njit(**_JIT)
def _add_transformed_inertia(work, o, rx, ry, rz, kc, kp):
    """Add the composite inertia at work[kc:kc+10] (child frame; R at work[o:o+9],
    origin r in the parent frame) to the one at work[kp:kp+10] (parent frame).

    With u = R h: ``m' = m``, ``h' = u + m r`` and, by parallel axes,
    ``J' = R J R^T - (u r^T + r u^T) + 2 (r.u) 1 + m (|r|^2 1 - r r^T)``.
    """
    m = work[kc]
    ux, uy, uz = _rot(work, o, work[kc + 1], work[kc + 2], work[kc + 3])
    Jxx, Jyy, Jzz, Jxy, Jxz, Jyz = work[kc + 4], work[kc + 5], work[kc + 6], work[kc + 7], work[kc + 8], work[kc + 9]
    R00, R01, R02 = work[o], work[o + 1], work[o + 2]
    R10, R11, R12 = work[o + 3], work[o + 4], work[o + 5]
    R20, R21, R22 = work[o + 6], work[o + 7], work[o + 8]
    # a_c = J (row c of R), so that (R J R^T)_rc = (row r of R) . a_c
    a0x = Jxx * R00 + Jxy * R01 + Jxz * R02
    a0y = Jxy * R00 + Jyy * R01 + Jyz * R02
    a0z = Jxz * R00 + Jyz * R01 + Jzz * R02
    a1x = Jxx * R10 + Jxy * R11 + Jxz * R12
    a1y = Jxy * R10 + Jyy * R11 + Jyz * R12
    a1z = Jxz * R10 + Jyz * R11 + Jzz * R12
    a2x = Jxx * R20 + Jxy * R21 + Jxz * R22
    a2y = Jxy * R20 + Jyy * R21 + Jyz * R22
    a2z = Jxz * R20 + Jyz * R21 + Jzz * R22
    d = 2.0 * (rx * ux + ry * uy + rz * uz) + m * (rx * rx + ry * ry + rz * rz)
    work[kp] += m
    work[kp + 1] += ux + m * rx
    work[kp + 2] += uy + m * ry
    work[kp + 3] += uz + m * rz
    work[kp + 4] += R00 * a0x + R01 * a0y + R02 * a0z - 2.0 * ux * rx + d - m * rx * rx
    work[kp + 5] += R10 * a1x + R11 * a1y + R12 * a1z - 2.0 * uy * ry + d - m * ry * ry
    work[kp + 6] += R20 * a2x + R21 * a2y + R22 * a2z - 2.0 * uz * rz + d - m * rz * rz
    work[kp + 7] += R00 * a1x + R01 * a1y + R02 * a1z - (ux * ry + rx * uy) - m * rx * ry
    work[kp + 8] += R00 * a2x + R01 * a2y + R02 * a2z - (ux * rz + rx * uz) - m * rx * rz
    work[kp + 9] += R10 * a2x + R11 * a2y + R12 * a2z - (uy * rz + ry * uz) - m * ry * rz


@njit(**_JIT)
def _crba_pass(P, parent, n, work):
    """Featherstone (2008) Table 6.2; rotations already in work; M (kg m^2) into work[37n:37n+n^2].

    For i = n-1..0: ``F = I^c_i S_i = (J a, a x h)``, ``M_ii = S_i^T F``; then
    repeatedly ``F = X_j^T F``, ``j = parent(j)``, ``M_ij = M_ji = S_j^T F`` up to
    the root; finally ``I^c_parent(i) += X_i^T I^c_i X_i``.
    """
    oI, oM = 27 * n, 37 * n
    for k in range(oM, oM + n * n):     # entries of unrelated branches stay zero
        work[k] = 0.0
    for i in range(n):
        for k in range(10):
            work[oI + 10 * i + k] = P[i, _M + k]
    for i in range(n - 1, -1, -1):
        k = oI + 10 * i
        hx, hy, hz = work[k + 1], work[k + 2], work[k + 3]
        Jxx, Jyy, Jzz, Jxy, Jxz, Jyz = work[k + 4], work[k + 5], work[k + 6], work[k + 7], work[k + 8], work[k + 9]
        sx, sy, sz = P[i, _AX], P[i, _AX + 1], P[i, _AX + 2]
        nx = Jxx * sx + Jxy * sy + Jxz * sz
        ny = Jxy * sx + Jyy * sy + Jyz * sz
        nz = Jxz * sx + Jyz * sy + Jzz * sz
        fx, fy, fz = _cross(sx, sy, sz, hx, hy, hz)
        work[oM + i * n + i] = sx * nx + sy * ny + sz * nz
        j = i
        while parent[j] >= 0:
            fx, fy, fz = _rot(work, 9 * j, fx, fy, fz)
            nx, ny, nz = _rot(work, 9 * j, nx, ny, nz)
            tx, ty, tz = _cross(P[j, _R0], P[j, _R0 + 1], P[j, _R0 + 2], fx, fy, fz)
            nx, ny, nz = nx + tx, ny + ty, nz + tz
            j = parent[j]
            mij = P[j, _AX] * nx + P[j, _AX + 1] * ny + P[j, _AX + 2] * nz
            work[oM + i * n + j] = mij
            work[oM + j * n + i] = mij
        p = parent[i]
        if p >= 0:
            _add_transformed_inertia(work, 9 * i, P[i, _R0], P[i, _R0 + 1], P[i, _R0 + 2], k, oI + 10 * p)


@njit(**_JIT)
def _cholesky_solve(work, oM, ob, n, x):
    """Solve ``M x = b`` by Cholesky, ``M = L L^T`` with L over M's lower triangle in work
    (its diagonal holding ``1 / L_jj``).

    Returns CHAIN_NOT_POSITIVE_DEFINITE if a pivot is below _PIVOT_RTOL of its
    diagonal entry (or NaN), CHAIN_NONFINITE if x is not finite; x is NaN then.
    """
    for j in range(n):
        kj = oM + j * n
        d = work[kj + j]
        for k in range(j):
            d -= work[kj + k] * work[kj + k]
        if not (d > _PIVOT_RTOL * abs(work[kj + j])):
            _fill_nan(x, n)
            return CHAIN_NOT_POSITIVE_DEFINITE
        inv = 1.0 / math.sqrt(d)
        work[kj + j] = inv                  # the factor's diagonal is stored inverted
        for i in range(j + 1, n):
            ki = oM + i * n
            s = work[ki + j]
            for k in range(j):
                s -= work[ki + k] * work[kj + k]
            work[ki + j] = s * inv
    for i in range(n):                  # L y = b
        ki = oM + i * n
        s = work[ob + i]
        for k in range(i):
            s -= work[ki + k] * x[k]
        x[i] = s * work[ki + i]
    finite = True
    for i in range(n - 1, -1, -1):      # L^T x = y
        s = x[i]
        for k in range(i + 1, n):
            s -= work[oM + k * n + i] * x[k]
        x[i] = s * work[oM + i * n + i]
        finite = finite and math.isfinite(x[i])
    if not finite:
        _fill_nan(x, n)
        return CHAIN_NONFINITE
    return CHAIN_OK


@njit(**_JIT)
def _fill_nan(x, n):
    for i in range(min(n, x.shape[0])):
        x[i] = np.nan


# --------------------------------------------------------------------------- kernels

@njit(**_JIT)
def crba(chain, q, M_out, work):
    """Joint-space mass matrix M(q) of (13), generalized: kg m^2 into M_out (n, n); q rad.

    Composite-rigid-body algorithm (Featherstone 2008, Table 6.2). Returns
    CHAIN_OK, or CHAIN_BAD_SIZE (M_out NaN) for a short q, M_out or workspace.
    """
    n = chain.parent.shape[0]
    if work.shape[0] < workspace_size(n) or q.shape[0] < n or M_out.shape[0] < n or M_out.shape[1] < n:
        for i in range(M_out.shape[0]):
            _fill_nan(M_out[i], M_out.shape[1])
        return CHAIN_BAD_SIZE
    _joint_rotations(chain.packed, n, q, work)
    _crba_pass(chain.packed, chain.parent, n, work)
    oM = 37 * n
    for i in range(n):
        for j in range(n):
            M_out[i, j] = work[oM + i * n + j]
    return CHAIN_OK


@njit(**_JIT)
def rnea(chain, q, qd, qdd, tau_out, work):
    """Inverse dynamics of (13), generalized: ``tau = M qdd + C qd + G`` in N m into tau_out.

    Recursive Newton-Euler (Featherstone 2008, Table 5.1), gravity included;
    q rad, qd rad/s, qdd rad/s^2. Returns CHAIN_OK or CHAIN_BAD_SIZE (tau_out NaN).
    """
    n = chain.parent.shape[0]
    if (work.shape[0] < workspace_size(n) or q.shape[0] < n or qd.shape[0] < n or qdd.shape[0] < n
            or tau_out.shape[0] < n):
        _fill_nan(tau_out, n)
        return CHAIN_BAD_SIZE
    _joint_rotations(chain.packed, n, q, work)
    _rnea_pass(chain.packed, chain.parent, chain.gravity, n, qd, qdd, TRUE, tau_out, ZERO, work)
    return CHAIN_OK


@njit(**_JIT)
def bias(chain, q, qd, out, work):
    """Bias torques ``C(q, qd) qd + G(q)`` of (13), generalized, N m into out (rnea with qdd = 0).

    q rad, qd rad/s. Returns CHAIN_OK or CHAIN_BAD_SIZE (out NaN).
    """
    n = chain.parent.shape[0]
    if work.shape[0] < workspace_size(n) or q.shape[0] < n or qd.shape[0] < n or out.shape[0] < n:
        _fill_nan(out, n)
        return CHAIN_BAD_SIZE
    _joint_rotations(chain.packed, n, q, work)
    _rnea_pass(chain.packed, chain.parent, chain.gravity, n, qd, qd, FALSE, out, ZERO, work)
    return CHAIN_OK


@njit(**_JIT)
def forward_dynamics(chain, q, qd, tau, qdd_out, work):
    """Forward dynamics of (13), generalized: ``qdd = M^-1 (tau - C qd - G)`` in rad/s^2.

    The joint rotations are computed once and shared by the CRBA (M) and the
    RNEA bias pass; M is solved by Cholesky. q rad, qd rad/s, tau N m.
    Returns CHAIN_OK, CHAIN_NOT_POSITIVE_DEFINITE, CHAIN_NONFINITE or
    CHAIN_BAD_SIZE; qdd_out is NaN unless CHAIN_OK.
    """
    n = chain.parent.shape[0]
    if (work.shape[0] < workspace_size(n) or q.shape[0] < n or qd.shape[0] < n or tau.shape[0] < n
            or qdd_out.shape[0] < n):
        _fill_nan(qdd_out, n)
        return CHAIN_BAD_SIZE
    P = chain.packed
    _joint_rotations(P, n, q, work)
    _crba_pass(P, chain.parent, n, work)
    ob = 37 * n + n * n
    _rnea_pass(P, chain.parent, chain.gravity, n, qd, qd, FALSE, work, ob, work)
    for i in range(n):
        work[ob + i] = tau[i] - work[ob + i]
    return _cholesky_solve(work, 37 * n, ob, n, qdd_out)


# --------------------------------------------------------------------------- Python conveniences

def _vector(name, value, n):
    arr = np.ascontiguousarray(value, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {arr.shape}")
    return arr


def _raise_on(status, what):
    if status != CHAIN_OK:
        raise ValueError(f"{what}: {CHAIN_STATUS_REASON[status]}")


def mass_matrix(chain: Chain, q) -> np.ndarray:
    """Mass matrix M(q) of (13), generalized, kg m^2, shape (n, n); q (n,) rad.
    Symmetric positive definite (new array; see :func:`build_chain` for an example)."""
    n = chain.parent.shape[0]
    M = np.empty((n, n))
    _raise_on(crba(chain, _vector("q", q, n), M, make_workspace(chain)), "mass_matrix")
    return M


def bias_forces(chain: Chain, q, qd) -> np.ndarray:
    """Bias torques ``C(q, qd) qd + G(q)`` of (13), generalized, N m, shape (n,);
    q rad, qd rad/s."""
    n = chain.parent.shape[0]
    out = np.empty(n)
    _raise_on(bias(chain, _vector("q", q, n), _vector("qd", qd, n), out, make_workspace(chain)),
              "bias_forces")
    return out


def inverse_dynamics(chain: Chain, q, qd, qdd) -> np.ndarray:
    """Joint torques ``tau = M qdd + C qd + G`` of (13), generalized, N m, shape (n,);
    q rad, qd rad/s, qdd rad/s^2."""
    n = chain.parent.shape[0]
    out = np.empty(n)
    _raise_on(rnea(chain, _vector("q", q, n), _vector("qd", qd, n), _vector("qdd", qdd, n), out,
                   make_workspace(chain)), "inverse_dynamics")
    return out


def forward_dynamics_py(chain: Chain, q, qd, tau) -> np.ndarray:
    """Joint accelerations ``qdd = M^-1 (tau - C qd - G)`` of (13), generalized,
    rad/s^2, shape (n,); q rad, qd rad/s, tau N m. Raises ``ValueError`` with
    the reason if the compiled :func:`forward_dynamics` reports a fault."""
    n = chain.parent.shape[0]
    out = np.empty(n)
    _raise_on(forward_dynamics(chain, _vector("q", q, n), _vector("qd", qd, n), _vector("tau", tau, n), out,
                               make_workspace(chain)), "forward_dynamics")
    return out
