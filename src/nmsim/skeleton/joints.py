"""Joint models: the transform X_J(q), motion subspace S(q) and velocity-product term c_J of each joint type.

A joint connects a frame F fixed in the parent body (its *parent-side* frame) to
a frame M fixed in the child body (its *child-side* frame); F and M coincide at
q = 0 unless a custom joint's constant axes say otherwise. Each joint type
gives, for its ``nq`` coordinates (0 to 6, Featherstone 2008, §4.4 and Table 4.1):

- ``X_J(q) = (R, p)``: ``R`` (3x3) maps M coordinates to F coordinates and ``p``
  (m) is M's origin in F; as a Plücker transform of motion vectors from F to M,
  ``X_J (w, v) = (R^T w, R^T (v - p x w))``;
- ``S(q)`` (6 x nq, angular first, in M coordinates): the spatial velocity of M
  relative to F is ``v_J = S(q) qd``; a column of a rotational coordinate is in
  (rad/s, m/s) per rad/s, of a translational one in (rad/s, m/s) per m/s;
- ``c_J = (dS/dt) qd`` (rad/s^2, m/s^2): the component-wise derivative of S in
  M coordinates times qd, so that M's acceleration relative to F is
  ``S qdd + c_J`` (Featherstone 2008, §4.4: the apparent derivative of S).

Generalized speeds are the coordinates' time derivatives (``u = qd``) for every
type, as in OpenSim's joints other than Ball, Free and Ellipsoid.

Types (the opensim-core 4.6 joint each one reproduces, and its Simbody mobilizer):

=================  ====  ======================================================================
type               nq    coordinates
=================  ====  ======================================================================
``weld``           0     none (WeldJoint): R = 1, p = 0
``revolute``       1     angle about ``axis`` (PinJoint is ``axis = z``): R = Rot(axis, q)
``prismatic``      1     displacement along ``axis`` (SliderJoint is ``axis = x``): p = q axis
``universal``      2     angle about ``axis1``, then about ``axis2`` of the turned frame
                         (UniversalJoint: x, then the new y): R = Rot(a1, q0) Rot(a2, q1)
``planar``         3     angle about z, then translations along F's x and y (PlanarJoint,
                         Simbody's Planar mobilizer, coordinates ``rz, tx, ty``)
``free``           6     body-fixed X-Y-Z angles, then translations along F's x, y, z: a
                         custom joint with identity functions (not OpenSim's FreeJoint, whose
                         rotation is a quaternion and whose speeds are the angular velocity)
``custom``         1..6  OpenSim's CustomJoint: see below
=================  ====  ======================================================================

Custom joint (OpenSim's ``SpatialTransform``, Simbody's ``MobilizedBody::FunctionBased``):
six transform axes, three rotations ``r1, r2, r3`` about unit axes ``a1, a2, a3``
and three translations along unit axes ``t1, t2, t3``, each of value ``f_k(q_j)``,
a function of one coordinate ``j`` of the joint (or a constant of none):

    R = Rot(a1, f1) Rot(a2, f2) Rot(a3, f3)      (body-fixed: a2 is in the frame turned by f1)
    p = f4 t1 + f5 t2 + f6 t3                    (t1, t2, t3 in F)

The axes are normalized, never orthogonalized (Simbody's FunctionBased takes them
as given; OpenSim refuses collinear axes within 1e-5, and so does :func:`custom`).
The coordinates of an OpenSim CustomJoint are those named by its axes, in the order
they first appear (``SpatialTransform::getCoordinateNames``).

Derivation of S and c_J (shared by ``free`` and ``custom``). With ``w_k`` the unit
rotation axis k in M coordinates (``w3 = a3``, ``w2 = R3^T a2``, ``w1 = R3^T R2^T
a1``) and ``u_k = R^T t_k``, the joint's velocity is ``v_J = (sum_k fd_k w_k,
sum_k fd_{3+k} u_k)`` with ``fd_k = f_k'(q_j) qd_j``. A vector fixed in an
intermediate frame, seen in M, turns with minus the angular velocity of M
relative to it, so ``dw_k/dt = w_k x sum_{m>k} fd_m w_m`` and ``du_k/dt = u_k x w``:

    c_J = ( sum_k f_k'' qd_j^2 w_k + sum_{k<m} fd_k fd_m (w_k x w_m),
            sum_k f_{3+k}'' qd_j^2 u_k + v_lin x w )

where ``w`` and ``v_lin`` are the angular and linear parts of v_J.

Compiled interface: :func:`joint_calc` writes one joint's ``R``, ``p``, ``S`` and
(on request) ``c_J`` into a float64 array at given offsets, dispatching on the
type code to one small function per type; it allocates nothing and returns 0, or
:data:`JOINT_UNKNOWN_TYPE`. The Python side builds a :class:`Joint` with
:func:`weld`, :func:`revolute`, :func:`prismatic`, :func:`universal`,
:func:`planar`, :func:`free` or :func:`custom`; :func:`joint_kinematics` evaluates
one joint from Python.

>>> J = revolute([0.0, 0.0, 1.0])
>>> R, p, S, c = joint_kinematics(J, [np.pi / 2], [1.0])
>>> np.round(R @ [1.0, 0.0, 0.0], 12), S[:, 0]
(array([0., 1., 0.]), array([0., 0., 1., 0., 0., 0.]))
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from nmsim._nonliteral import AXES, TRUE, ZERO
from nmsim.skeleton.chain import _cross   # each law once
from nmsim.skeleton.functions import (FN_CONSTANT, FN_LINEAR, FunctionData, constant, evaluate, fn_eval, linear,
                                      pack_functions)

__all__ = [
    "AXIS_TOL",
    "COLLINEAR_TOL",
    "COORD_COUPLED",
    "COORD_KIND_NAMES",
    "COORD_ROTATIONAL",
    "COORD_TRANSLATIONAL",
    "JOINT_CUSTOM",
    "JOINT_FREE",
    "JOINT_NAMES",
    "JOINT_PLANAR",
    "JOINT_PRISMATIC",
    "JOINT_REVOLUTE",
    "JOINT_UNIVERSAL",
    "JOINT_UNKNOWN_TYPE",
    "JOINT_WELD",
    "MAX_NQ",
    "N_JINT",
    "N_JPAR",
    "Joint",
    "custom",
    "free",
    "joint_calc",
    "joint_kinematics",
    "planar",
    "prismatic",
    "revolute",
    "universal",
    "weld",
]

# --------------------------------------------------------------------------- codes

JOINT_WELD = 0
JOINT_REVOLUTE = 1
JOINT_PRISMATIC = 2
JOINT_UNIVERSAL = 3
JOINT_PLANAR = 4
JOINT_FREE = 5
JOINT_CUSTOM = 6
JOINT_NAMES = {JOINT_WELD: "weld", JOINT_REVOLUTE: "revolute", JOINT_PRISMATIC: "prismatic",
               JOINT_UNIVERSAL: "universal", JOINT_PLANAR: "planar", JOINT_FREE: "free",
               JOINT_CUSTOM: "custom"}

JOINT_UNKNOWN_TYPE = 1
"""joint_calc's return value for a type code that names no joint model (outputs untouched)."""

COORD_ROTATIONAL = 0
"""A coordinate in rad (its speed in rad/s): an angle about an axis."""
COORD_TRANSLATIONAL = 1
"""A coordinate in m (m/s): a displacement along an axis."""
COORD_COUPLED = 2
"""A coordinate whose unit its axis functions define (OpenSim's MotionType Coupled)."""
COORD_KIND_NAMES = {COORD_ROTATIONAL: "rotational", COORD_TRANSLATIONAL: "translational",
                    COORD_COUPLED: "coupled"}

MAX_NQ = 6
"""Most coordinates one joint has (a free or six-coordinate custom joint)."""

AXIS_TOL = 1e-9
"""A revolute, prismatic or universal axis whose norm differs from 1 by more than this is rejected."""
COLLINEAR_TOL = 1e-5
"""Two custom-joint axes of one kind whose cross product is shorter than this are collinear (OpenSim's
CustomJoint::extendFinalizeFromProperties refuses them with the same tolerance)."""

# --------------------------------------------------------------------------- parameter layout
#
# Row i of Tree.jpar (float64, N_JPAR) and Tree.jint (int64, N_JINT): joint i's constants.
#   revolute, prismatic: jpar[0:3] = unit axis
#   universal:           jpar[0:3] = axis1, jpar[3:6] = axis2
#   planar, weld:        nothing
#   free, custom:        jpar[0:9] = rotation axes a1, a2, a3; jpar[9:18] = translation axes
#                        t1, t2, t3 (unit); jpar[18:24] = the value of each transform axis
#                        without a coordinate (a constant, rad or m);
#                        jint[0:6] = each transform axis's coordinate, 0..nq-1 within the
#                        joint, or -1 for none; jint[6:12] = its function's index in the
#                        tree's function table (custom only; -1 for none)
_ROT, _TRANS, _CONST = 0, 9, 18
N_JPAR = 24
_COORD, _FUNC = 0, 6
N_JINT = 12

_JIT = dict(cache=True, error_model="numpy", _nrt=False)
_INLINE = dict(_JIT, inline="always")


# --------------------------------------------------------------------------- 3-vector and 3x3 algebra

@njit(**_INLINE)
def _rot_axis(ax, ay, az, theta):
    """Rot(a, theta) row-major (9-tuple): ``c 1 + s [a]x + (1 - c) a a^T`` (Rodrigues), a unit."""
    s = math.sin(theta)
    c = math.cos(theta)
    v = 1.0 - c
    return (c + v * ax * ax, v * ax * ay - s * az, v * ax * az + s * ay,
            v * ax * ay + s * az, c + v * ay * ay, v * ay * az - s * ax,
            v * ax * az - s * ay, v * ay * az + s * ax, c + v * az * az)


@njit(**_INLINE)
def _matmul(A, B):
    """A B of two row-major 3x3 9-tuples."""
    return (A[0] * B[0] + A[1] * B[3] + A[2] * B[6], A[0] * B[1] + A[1] * B[4] + A[2] * B[7],
            A[0] * B[2] + A[1] * B[5] + A[2] * B[8],
            A[3] * B[0] + A[4] * B[3] + A[5] * B[6], A[3] * B[1] + A[4] * B[4] + A[5] * B[7],
            A[3] * B[2] + A[4] * B[5] + A[5] * B[8],
            A[6] * B[0] + A[7] * B[3] + A[8] * B[6], A[6] * B[1] + A[7] * B[4] + A[8] * B[7],
            A[6] * B[2] + A[7] * B[5] + A[8] * B[8])


@njit(**_INLINE)
def _tmul(A, x, y, z):
    """A^T v of a row-major 3x3 9-tuple."""
    return (A[0] * x + A[3] * y + A[6] * z, A[1] * x + A[4] * y + A[7] * z, A[2] * x + A[5] * y + A[8] * z)


@njit(**_INLINE)
def _put_transform(out, o, R, px, py, pz):
    for k in range(9):
        out[o + k] = R[k]
    out[o + 9] = px
    out[o + 10] = py
    out[o + 11] = pz


@njit(**_INLINE)
def _put6(out, o, a, b, c, d, e, f):
    out[o] = a
    out[o + 1] = b
    out[o + 2] = c
    out[o + 3] = d
    out[o + 4] = e
    out[o + 5] = f


_IDENTITY = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


# --------------------------------------------------------------------------- joint models

@njit(**_INLINE)
def _weld(out, oX):
    """WeldJoint: nq = 0, R = 1, p = 0; no S, c_J = 0."""
    _put_transform(out, oX, _IDENTITY, 0.0, 0.0, 0.0)


@njit(**_JIT)
def _revolute(jpar, i, q, qo, with_c, out, oX, oS, oc):
    """Revolute about the unit axis a (F = M coordinates on the axis): R = Rot(a, q) (q rad),
    p = 0, S = (a, 0), c_J = 0 (Featherstone 2008, Table 4.1)."""
    ax, ay, az = jpar[i, 0], jpar[i, 1], jpar[i, 2]
    _put_transform(out, oX, _rot_axis(ax, ay, az, q[qo]), 0.0, 0.0, 0.0)
    _put6(out, oS, ax, ay, az, 0.0, 0.0, 0.0)
    if with_c:
        _put6(out, oc, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@njit(**_JIT)
def _prismatic(jpar, i, q, qo, with_c, out, oX, oS, oc):
    """Prismatic along the unit axis a: R = 1, p = q a (q m), S = (0, a), c_J = 0
    (Featherstone 2008, Table 4.1)."""
    ax, ay, az = jpar[i, 0], jpar[i, 1], jpar[i, 2]
    d = q[qo]
    _put_transform(out, oX, _IDENTITY, d * ax, d * ay, d * az)
    _put6(out, oS, 0.0, 0.0, 0.0, ax, ay, az)
    if with_c:
        _put6(out, oc, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@njit(**_JIT)
def _universal(jpar, i, q, qd, qo, with_c, out, oX, oS, oc):
    """Universal (OpenSim UniversalJoint, a1 = x, a2 = y): R = Rot(a1, q0) Rot(a2, q1) (rad),
    p = 0; S = [(R2^T a1, 0), (a2, 0)]; c_J = (qd0 qd1 (R2^T a1) x a2, 0)."""
    a1x, a1y, a1z = jpar[i, 0], jpar[i, 1], jpar[i, 2]
    a2x, a2y, a2z = jpar[i, 3], jpar[i, 4], jpar[i, 5]
    R2 = _rot_axis(a2x, a2y, a2z, q[qo + 1])
    _put_transform(out, oX, _matmul(_rot_axis(a1x, a1y, a1z, q[qo]), R2), 0.0, 0.0, 0.0)
    wx, wy, wz = _tmul(R2, a1x, a1y, a1z)
    _put6(out, oS, wx, wy, wz, 0.0, 0.0, 0.0)
    _put6(out, oS + 6, a2x, a2y, a2z, 0.0, 0.0, 0.0)
    if with_c:
        r = qd[qo] * qd[qo + 1]
        cx, cy, cz = _cross(wx, wy, wz, a2x, a2y, a2z)
        _put6(out, oc, r * cx, r * cy, r * cz, 0.0, 0.0, 0.0)


@njit(**_JIT)
def _planar(q, qd, qo, with_c, out, oX, oS, oc):
    """Planar (OpenSim PlanarJoint, Simbody's Planar): coordinates (rz rad, tx m, ty m);
    R = Rot(z, rz), p = (tx, ty, 0) in F. S = [(z, 0), (0, R^T x), (0, R^T y)];
    c_J = (0, v_lin x w) with w = (0, 0, rz'), v_lin = R^T (tx', ty', 0)."""
    s = math.sin(q[qo])
    c = math.cos(q[qo])
    _put_transform(out, oX, (c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0), q[qo + 1], q[qo + 2], 0.0)
    _put6(out, oS, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    _put6(out, oS + 6, 0.0, 0.0, 0.0, c, -s, 0.0)
    _put6(out, oS + 12, 0.0, 0.0, 0.0, s, c, 0.0)
    if with_c:
        w = qd[qo]
        vx = c * qd[qo + 1] + s * qd[qo + 2]
        vy = -s * qd[qo + 1] + c * qd[qo + 2]
        _put6(out, oc, 0.0, 0.0, 0.0, vy * w, -vx * w, 0.0)


@njit(**_JIT)
def _axis_value(jtype, jpar, jint, i, k, fk, fo, fd, q, qo):
    """(f, f', f'') of transform axis k (0-2 rotations, 3-5 translations) of a free or
    custom joint: rad or m, per unit of its coordinate and per unit squared."""
    j = jint[i, _COORD + k]
    if j < 0:
        return jpar[i, _CONST + k], 0.0, 0.0
    if jtype == JOINT_FREE:
        return q[qo + j], 1.0, 0.0
    g = jint[i, _FUNC + k]
    return fn_eval(fk[g], fd, fo[g], q[qo + j])


@njit(**_JIT)
def _rate(jint, i, k, df, ddf, qd, qo):
    """(f' qd_j, f'' qd_j^2) of transform axis k driven by coordinate j; zeros without one."""
    j = jint[i, _COORD + k]
    if j < 0:
        return 0.0, 0.0
    u = qd[qo + j]
    return df * u, ddf * u * u


@njit(**_JIT)
def _spatial_transform(jtype, jpar, jint, i, nq, fk, fo, fd, q, qd, qo, with_c, out, oX, oS, oc):
    """Free and custom joints (OpenSim's SpatialTransform): the module docstring's formulas.

    ``R = Rot(a1, f1) Rot(a2, f2) Rot(a3, f3)``, ``p = f4 t1 + f5 t2 + f6 t3``;
    column j of S sums ``f_k'(q_j) (w_k, 0)`` and ``f_{3+k}'(q_j) (0, u_k)`` over
    the axes k that coordinate j drives.
    """
    f0, d0, e0 = _axis_value(jtype, jpar, jint, i, AXES[0], fk, fo, fd, q, qo)
    f1, d1, e1 = _axis_value(jtype, jpar, jint, i, AXES[1], fk, fo, fd, q, qo)
    f2, d2, e2 = _axis_value(jtype, jpar, jint, i, AXES[2], fk, fo, fd, q, qo)
    f3, d3, e3 = _axis_value(jtype, jpar, jint, i, AXES[3], fk, fo, fd, q, qo)
    f4, d4, e4 = _axis_value(jtype, jpar, jint, i, AXES[4], fk, fo, fd, q, qo)
    f5, d5, e5 = _axis_value(jtype, jpar, jint, i, AXES[5], fk, fo, fd, q, qo)
    a = _ROT
    t = _TRANS
    R1 = _rot_axis(jpar[i, a], jpar[i, a + 1], jpar[i, a + 2], f0)
    R2 = _rot_axis(jpar[i, a + 3], jpar[i, a + 4], jpar[i, a + 5], f1)
    R3 = _rot_axis(jpar[i, a + 6], jpar[i, a + 7], jpar[i, a + 8], f2)
    R23 = _matmul(R2, R3)
    R = _matmul(R1, R23)
    px = f3 * jpar[i, t] + f4 * jpar[i, t + 3] + f5 * jpar[i, t + 6]
    py = f3 * jpar[i, t + 1] + f4 * jpar[i, t + 4] + f5 * jpar[i, t + 7]
    pz = f3 * jpar[i, t + 2] + f4 * jpar[i, t + 5] + f5 * jpar[i, t + 8]
    _put_transform(out, oX, R, px, py, pz)
    # unit directions in M: rotation axes w_k, translation axes u_k
    w1 = _tmul(R23, jpar[i, a], jpar[i, a + 1], jpar[i, a + 2])
    w2 = _tmul(R3, jpar[i, a + 3], jpar[i, a + 4], jpar[i, a + 5])
    w3 = (jpar[i, a + 6], jpar[i, a + 7], jpar[i, a + 8])
    u1 = _tmul(R, jpar[i, t], jpar[i, t + 1], jpar[i, t + 2])
    u2 = _tmul(R, jpar[i, t + 3], jpar[i, t + 4], jpar[i, t + 5])
    u3 = _tmul(R, jpar[i, t + 6], jpar[i, t + 7], jpar[i, t + 8])
    for k in range(6 * nq):
        out[oS + k] = 0.0
    dirs = (w1, w2, w3, u1, u2, u3)
    slopes = (d0, d1, d2, d3, d4, d5)
    for k in range(6):
        j = jint[i, _COORD + k]
        if j >= 0:
            o = oS + 6 * j + (0 if k < 3 else 3)
            out[o] += slopes[k] * dirs[k][0]
            out[o + 1] += slopes[k] * dirs[k][1]
            out[o + 2] += slopes[k] * dirs[k][2]
    if not with_c:
        return
    # rates fd_k = f_k' qd_j and the second-derivative terms f_k'' qd_j^2
    r0, s0 = _rate(jint, i, 0, d0, e0, qd, qo)
    r1, s1 = _rate(jint, i, 1, d1, e1, qd, qo)
    r2, s2 = _rate(jint, i, 2, d2, e2, qd, qo)
    r3, s3 = _rate(jint, i, 3, d3, e3, qd, qo)
    r4, s4 = _rate(jint, i, 4, d4, e4, qd, qo)
    r5, s5 = _rate(jint, i, 5, d5, e5, qd, qo)
    wx = r0 * w1[0] + r1 * w2[0] + r2 * w3[0]
    wy = r0 * w1[1] + r1 * w2[1] + r2 * w3[1]
    wz = r0 * w1[2] + r1 * w2[2] + r2 * w3[2]
    vx = r3 * u1[0] + r4 * u2[0] + r5 * u3[0]
    vy = r3 * u1[1] + r4 * u2[1] + r5 * u3[1]
    vz = r3 * u1[2] + r4 * u2[2] + r5 * u3[2]
    c12 = _cross(w1[0], w1[1], w1[2], w2[0], w2[1], w2[2])
    c13 = _cross(w1[0], w1[1], w1[2], w3[0], w3[1], w3[2])
    c23 = _cross(w2[0], w2[1], w2[2], w3[0], w3[1], w3[2])
    vw = _cross(vx, vy, vz, wx, wy, wz)
    r01, r02, r12 = r0 * r1, r0 * r2, r1 * r2
    for k in range(3):
        out[oc + k] = (s0 * w1[k] + s1 * w2[k] + s2 * w3[k]
                       + r01 * c12[k] + r02 * c13[k] + r12 * c23[k])
        out[oc + 3 + k] = s3 * u1[k] + s4 * u2[k] + s5 * u3[k] + vw[k]


@njit(**_JIT)
def joint_calc(jtype, i, nq, jpar, jint, fk, fo, fd, q, qd, qo, with_c, out, oX, oS, oc):
    """Joint i's ``X_J(q)``, ``S(q)`` and, if ``with_c``, ``c_J = (dS/dt) qd``, into ``out``.

    ``jtype`` is joint i's type code, ``nq`` its number of coordinates, ``jpar``
    and ``jint`` the tree's joint-parameter rows (layout above), ``(fk, fo, fd)``
    the tree's function table (``functions.pack_functions``), and joint i's
    coordinates are ``q[qo:qo+nq]`` (rad or m), its speeds ``qd[qo:qo+nq]`` (read
    only if ``with_c``). Writes ``R`` (row-major, M to F) at ``out[oX:oX+9]`` and
    ``p`` (m, in F) at ``out[oX+9:oX+12]``, column k of S at ``out[oS+6k:oS+6k+6]``
    and ``c_J`` at ``out[oc:oc+6]`` (only if ``with_c``). Returns 0, or
    :data:`JOINT_UNKNOWN_TYPE` with nothing written.
    """
    if jtype == JOINT_REVOLUTE:
        _revolute(jpar, i, q, qo, with_c, out, oX, oS, oc)
    elif jtype == JOINT_WELD:
        _weld(out, oX)
        if with_c:
            _put6(out, oc, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    elif jtype == JOINT_PRISMATIC:
        _prismatic(jpar, i, q, qo, with_c, out, oX, oS, oc)
    elif jtype == JOINT_UNIVERSAL:
        _universal(jpar, i, q, qd, qo, with_c, out, oX, oS, oc)
    elif jtype == JOINT_PLANAR:
        _planar(q, qd, qo, with_c, out, oX, oS, oc)
    elif jtype == JOINT_FREE or jtype == JOINT_CUSTOM:
        _spatial_transform(jtype, jpar, jint, i, nq, fk, fo, fd, q, qd, qo, with_c, out, oX, oS, oc)
    else:
        return JOINT_UNKNOWN_TYPE
    return 0


#: The offset of S in joint_calc's output after R (9) and p (3), as a plain int64 (nmsim._nonliteral).
_R_AND_P = np.int64(12)


@njit(**_JIT)
def _joint_calc_one(jtype, nq, jpar, jint, fk, fo, fd, q, qd, out):
    """joint_calc of a one-joint table into out = [R (9), p (3), S (6 nq), c_J (6)]."""
    return joint_calc(jtype, ZERO, nq, jpar, jint, fk, fo, fd, q, qd, ZERO, TRUE, out, ZERO, _R_AND_P,
                      _R_AND_P + 6 * nq)


# --------------------------------------------------------------------------- Python side

@dataclass(frozen=True, eq=False)
class Joint:
    """One joint model as data: its type code, coordinates and constants.

    Build it with :func:`weld`, :func:`revolute`, :func:`prismatic`,
    :func:`universal`, :func:`planar`, :func:`free` or :func:`custom`.
    ``jpar`` and ``jint`` are this joint's rows of the tree's tables (layout in
    the source); a custom joint's ``jint[6:12]`` index its own ``functions``
    (``tree.build_tree`` renumbers them into the tree's function table).
    ``coordinate_kind`` gives each coordinate's :data:`COORD_ROTATIONAL` (rad),
    :data:`COORD_TRANSLATIONAL` (m) or :data:`COORD_COUPLED`.
    """

    type: int
    nq: int
    jpar: np.ndarray
    jint: np.ndarray
    coordinate_kind: tuple
    functions: tuple = ()

    def __post_init__(self):
        for name, dtype, size in (("jpar", np.float64, N_JPAR), ("jint", np.int64, N_JINT)):
            arr = np.array(getattr(self, name), dtype=dtype).reshape(size)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "coordinate_kind", tuple(int(k) for k in self.coordinate_kind))
        object.__setattr__(self, "functions", tuple(self.functions))

    @property
    def name(self) -> str:
        """The type's name: ``"revolute"``, ``"custom"``..."""
        return JOINT_NAMES[self.type]

    def __repr__(self):
        return f"Joint({self.name}, nq={self.nq})"


def _unit(name, value, tol=None):
    """A finite, non-zero 3-vector made unit (within ``tol`` of unit length if given)."""
    a = np.asarray(value, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected a finite 3-vector, got {value!r}")
    norm = float(np.linalg.norm(a))
    if tol is not None and abs(norm - 1.0) > tol:
        raise ValueError(f"{name}: must be a unit vector (within {tol}), got norm {norm}")
    if not norm > 0.0:
        raise ValueError(f"{name}: must not be zero")
    return a / norm


def _params(*vectors):
    jpar = np.zeros(N_JPAR)
    for k, v in enumerate(vectors):
        jpar[3 * k:3 * k + 3] = v
    return jpar


def _no_ints():
    return np.full(N_JINT, -1, dtype=np.int64)


def weld() -> Joint:
    """OpenSim's WeldJoint: no coordinate; the child-side frame is the parent-side frame."""
    return Joint(JOINT_WELD, 0, np.zeros(N_JPAR), _no_ints(), ())


def revolute(axis=(0.0, 0.0, 1.0)) -> Joint:
    """A rotation (rad) about the unit ``axis`` (in F = M coordinates); OpenSim's PinJoint is
    the default z axis. Rejects an axis further than :data:`AXIS_TOL` from unit length."""
    return Joint(JOINT_REVOLUTE, 1, _params(_unit("axis", axis, AXIS_TOL)), _no_ints(), (COORD_ROTATIONAL,))


def prismatic(axis=(1.0, 0.0, 0.0)) -> Joint:
    """A translation (m) along the unit ``axis``; OpenSim's SliderJoint is the default x axis."""
    return Joint(JOINT_PRISMATIC, 1, _params(_unit("axis", axis, AXIS_TOL)), _no_ints(), (COORD_TRANSLATIONAL,))


def universal(axis1=(1.0, 0.0, 0.0), axis2=(0.0, 1.0, 0.0)) -> Joint:
    """A rotation (rad) about ``axis1``, then one about ``axis2`` of the turned frame;
    OpenSim's UniversalJoint is the default x then y. The axes must be unit vectors
    and not collinear (within :data:`COLLINEAR_TOL`)."""
    a1, a2 = _unit("axis1", axis1, AXIS_TOL), _unit("axis2", axis2, AXIS_TOL)
    if np.linalg.norm(np.cross(a1, a2)) < COLLINEAR_TOL:
        raise ValueError(f"universal: axis1 {a1} and axis2 {a2} are collinear")
    return Joint(JOINT_UNIVERSAL, 2, _params(a1, a2), _no_ints(), (COORD_ROTATIONAL,) * 2)


def planar() -> Joint:
    """OpenSim's PlanarJoint: coordinates ``(rz, tx, ty)``, a rotation (rad) about z, then
    translations (m) along the parent-side frame's x and y axes."""
    return Joint(JOINT_PLANAR, 3, np.zeros(N_JPAR), _no_ints(),
                 (COORD_ROTATIONAL, COORD_TRANSLATIONAL, COORD_TRANSLATIONAL))


def free() -> Joint:
    """Six coordinates ``(rx, ry, rz, tx, ty, tz)``: body-fixed X-Y-Z angles (rad), then
    translations (m) along the parent-side frame's axes; speeds are the coordinates'
    derivatives (singular at ry = +-pi/2). A custom joint with identity functions, not
    OpenSim's FreeJoint (a quaternion and the angular velocity as speeds)."""
    jint = _no_ints()
    jint[_COORD:_COORD + 6] = np.arange(6)
    return Joint(JOINT_FREE, 6, _params(*np.eye(3), *np.eye(3)), jint, (COORD_ROTATIONAL,) * 3
                 + (COORD_TRANSLATIONAL,) * 3)


def _opensim_motion_type(k_axes, functions):
    """OpenSim's CustomJoint::constructCoordinates rule for one coordinate driving the
    transform axes ``k_axes``: an axis whose function is a LinearFunction of slope +-1
    makes it rotational (axes 0-2) or translational (3-5), the last such axis winning;
    otherwise it is coupled."""
    kind = None
    for k in k_axes:
        fn = functions[k]
        pure = (fn.kind == FN_LINEAR and not getattr(fn, "scales", ())
                and abs(evaluate(fn, 0.0, derivative=1)) == 1.0)
        if pure:
            kind = COORD_ROTATIONAL if k < 3 else COORD_TRANSLATIONAL
        elif kind is None:
            kind = COORD_COUPLED
    return kind


def custom(axes, coordinates, functions=None, coordinate_kind=None) -> Joint:
    """OpenSim's CustomJoint: a SpatialTransform of three rotations then three translations.

    ``axes`` (6, 3): rotation1-3 then translation1-3 axes (normalized here; the
    rotations body-fixed, the translations in the parent-side frame F; see the
    module docstring). ``coordinates`` (6,): the joint coordinate, ``0..nq-1``,
    that each transform axis is a function of, or -1 for none; every coordinate
    ``0..nq-1`` must drive some axis. ``functions``: six
    :class:`~nmsim.skeleton.functions.FunctionData` (rad or m of the coordinate's
    unit), or None for each axis's OpenSim default (a LinearFunction of slope 1 if
    it has a coordinate, a Constant 0 if not); an axis without a coordinate must be
    a Constant. ``coordinate_kind`` (nq,) overrides OpenSim's rule
    (:func:`_opensim_motion_type`) for the kinds of the coordinates.

    Raises ``ValueError`` for collinear rotation or translation axes (OpenSim's
    tolerance :data:`COLLINEAR_TOL`), a coordinate that drives nothing, or a
    non-constant axis without a coordinate.
    """
    ax = np.asarray(axes, dtype=float)
    if ax.shape != (6, 3):
        raise ValueError(f"axes: expected shape (6, 3), got {ax.shape}")
    units = [_unit(f"axes[{k}]", ax[k]) for k in range(6)]
    for start, what in ((0, "rotation"), (3, "translation")):
        for a, b in ((0, 1), (0, 2), (1, 2)):
            if np.linalg.norm(np.cross(units[start + a], units[start + b])) < COLLINEAR_TOL:
                raise ValueError(f"custom: {what} axes {a + 1} and {b + 1} are collinear "
                                 f"({units[start + a]}, {units[start + b]})")
    coords = np.asarray(coordinates)
    if coords.shape != (6,) or not np.all(np.equal(np.mod(coords, 1), 0)):
        raise ValueError(f"coordinates: expected 6 integers (-1 for none), got {coordinates!r}")
    coords = coords.astype(np.int64)
    if np.any(coords < -1) or np.any(coords > MAX_NQ - 1):
        raise ValueError(f"coordinates: each must be -1 or 0..{MAX_NQ - 1}, got {coords.tolist()}")
    nq = int(coords.max()) + 1
    if nq < 1:
        raise ValueError("custom: no transform axis has a coordinate (use weld for a fixed joint)")
    for j in range(nq):
        if j not in coords:
            raise ValueError(f"custom: coordinate {j} drives no transform axis (coordinates {coords.tolist()})")
    if functions is None:
        functions = [None] * 6
    functions = list(functions)
    if len(functions) != 6:
        raise ValueError(f"functions: expected 6 (one per transform axis), got {len(functions)}")
    for k in range(6):
        if functions[k] is None:
            functions[k] = linear(1.0, 0.0) if coords[k] >= 0 else constant(0.0)
        if not isinstance(functions[k], FunctionData):
            raise ValueError(f"functions[{k}]: expected a FunctionData, got {type(functions[k]).__name__}")
    jpar = _params(*units)
    jint = _no_ints()
    jint[_COORD:_COORD + 6] = coords
    for k in range(6):
        if coords[k] >= 0:
            jint[_FUNC + k] = k
        else:
            if functions[k].kind != FN_CONSTANT:
                raise ValueError(f"custom: transform axis {k} has no coordinate, so its function must be a "
                                 f"Constant (kind {FN_CONSTANT}), got kind {functions[k].kind}")
            value = float(evaluate(functions[k], 0.0))
            if not math.isfinite(value):
                raise ValueError(f"custom: transform axis {k}: constant {value} is not finite")
            jpar[_CONST + k] = value
    if coordinate_kind is None:
        coordinate_kind = [_opensim_motion_type([k for k in range(6) if coords[k] == j], functions)
                           for j in range(nq)]
    coordinate_kind = tuple(int(c) for c in coordinate_kind)
    if len(coordinate_kind) != nq or any(c not in COORD_KIND_NAMES for c in coordinate_kind):
        raise ValueError(f"coordinate_kind: expected {nq} of {sorted(COORD_KIND_NAMES)}, got {coordinate_kind}")
    return Joint(JOINT_CUSTOM, nq, jpar, jint, coordinate_kind, tuple(functions))


def joint_kinematics(joint: Joint, q, qd):
    """``(R (3, 3), p (3,), S (6, nq), c_J (6,))`` of ``joint`` at coordinates ``q``
    (rad or m) and speeds ``qd``, by the compiled :func:`joint_calc` (see the
    module docstring for the frames and units)."""
    nq = joint.nq
    q = np.ascontiguousarray(q, dtype=float).reshape(-1)
    qd = np.ascontiguousarray(qd, dtype=float).reshape(-1)
    if q.shape != (nq,) or qd.shape != (nq,):
        raise ValueError(f"q, qd: expected shape ({nq},), got {q.shape} and {qd.shape}")
    fk, fo, fd = pack_functions(joint.functions)
    out = np.empty(18 + 6 * nq)
    status = _joint_calc_one(joint.type, nq, joint.jpar.reshape(1, N_JPAR), joint.jint.reshape(1, N_JINT),
                             fk, fo, fd, np.append(q, 0.0), np.append(qd, 0.0), out)
    if status != 0:
        raise ValueError(f"joint type {joint.type}: no such joint model")
    return out[:9].reshape(3, 3), out[9:12].copy(), out[12:12 + 6 * nq].reshape(nq, 6).T.copy(), out[-6:].copy()
