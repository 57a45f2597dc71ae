"""Joint models (nmsim.skeleton.joints) and tree dynamics (nmsim.skeleton.tree)
against independent oracles: finite differences of each joint's own transform,
pinocchio (every joint type it has, random branching trees), today's revolute
chain (nmsim.skeleton.chain), and OpenSim 4.6 run live (models built here with
every joint type nmsim reads, and gait10dof18musc.osim with its SimmSpline knees)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nmsim.skeleton import chain as ch
from nmsim.skeleton import functions as fn
from nmsim.skeleton import joints as jt
from nmsim.skeleton import tree as tr
from nmsim.skeleton.opensim_tree import _vec, tree_from_opensim

try:
    import pinocchio as pin
except ImportError:                 # pragma: no cover - the oracle is optional
    pin = None
try:
    import opensim as osim
except ImportError:                 # pragma: no cover
    osim = None

needs_pin = pytest.mark.skipif(pin is None, reason="pinocchio is not installed")
needs_opensim = pytest.mark.skipif(osim is None, reason="opensim is not installed")

MODELS = Path(os.environ.get("NMSIM_OPENSIM_MODELS", "/work/shared/opensim/models"))
PIN_RTOL = 1e-12
CHAIN_RTOL = 1e-13
OPENSIM_RTOL = 1e-9


def rel_err(got, ref):
    ref = np.asarray(ref, dtype=float)
    return float(np.linalg.norm(np.asarray(got) - ref) / max(np.linalg.norm(ref), 1e-300))


# --------------------------------------------------------------------------- random joints and trees

def random_unit(rng):
    a = rng.normal(size=3)
    return a / np.linalg.norm(a)


def random_frame(rng):
    """Two orthonormal unit vectors (pinocchio's universal joint wants orthogonal axes)."""
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return Q[:, 0], Q[:, 1]


def random_function(rng, scale):
    """A random axis function of one coordinate: linear, quadratic/cubic polynomial or a
    SimmSpline on [-2.5, 2.5] (values of size ``scale``), maybe inside a MultiplierFunction."""
    pick = rng.integers(4)
    if pick == 0:
        f = fn.linear(rng.uniform(0.5, 1.5) * rng.choice([-1, 1]), rng.uniform(-0.3, 0.3) * scale)
    elif pick == 1:
        f = fn.polynomial(rng.uniform(-0.4, 0.4, int(rng.integers(3, 5))) * scale)
    elif pick == 2:
        # knots at least 0.5 apart: sorted uniform draws put two knots 1e-5 apart now and then, a
        # spline slope of 1e5 and a mass matrix of 1e10 kg m^2 (cond 1e12), where pinocchio and
        # nmsim both lose their last 11 digits to roundoff (hypothesis found one: weld + custom)
        x = np.linspace(-2.5, 2.5, 6) + rng.uniform(-0.25, 0.25, 6)
        x[0], x[-1] = -2.5, 2.5
        f = fn.simm_spline(x, rng.uniform(-1.0, 1.0, 6) * scale)
    else:
        f = fn.linear(1.0, 0.0)
    return fn.multiplier(f, rng.uniform(0.5, 1.5)) if rng.random() < 0.2 else f


def random_custom(rng, orthogonal=False):
    """A CustomJoint: non-orthogonal axes (unless ``orthogonal``), 1-6 coordinates, some
    driving several axes (coupled), some axes constant (a fixed offset)."""
    nq = int(rng.integers(1, 7))
    coords = list(range(nq)) + [int(c) for c in rng.integers(-1, nq, 6 - nq)]
    rng.shuffle(coords)
    if orthogonal:
        axes = np.vstack([np.linalg.qr(rng.normal(size=(3, 3)))[0].T, np.linalg.qr(rng.normal(size=(3, 3)))[0].T])
    else:
        axes = np.array([random_unit(rng) for _ in range(6)])
    functions = []
    for k in range(6):
        scale = 1.0 if k < 3 else 0.1
        functions.append(random_function(rng, scale) if coords[k] >= 0
                         else fn.constant(rng.uniform(-0.5, 0.5) * scale))
    return jt.custom(axes, coords, functions)


JOINT_TYPES = ("weld", "revolute", "revolute_aligned", "prismatic", "universal", "planar", "free", "custom")


def random_joint(rng, name):
    if name == "weld":
        return jt.weld()
    if name == "revolute":
        return jt.revolute(random_unit(rng))
    if name == "revolute_aligned":
        return jt.revolute(np.eye(3)[rng.integers(3)])
    if name == "prismatic":
        return jt.prismatic(random_unit(rng))
    if name == "universal":
        return jt.universal(*random_frame(rng))
    if name == "planar":
        return jt.planar()
    if name == "free":
        return jt.free()
    return random_custom(rng)


def random_inertia(rng):
    """Non-diagonal, positive definite, triangle inequality: I = Q diag(s2+s3, s1+s3, s1+s2) Q^T."""
    s = rng.uniform(0.005, 0.08, 3)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    I = Q @ np.diag([s[1] + s[2], s[0] + s[2], s[0] + s[1]]) @ Q.T
    return [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]


def random_model(rng, nb, types=JOINT_TYPES, branching=True, child_offsets=True):
    """build_tree keywords of a random tree of nb bodies whose joints are drawn from ``types``."""
    parent = [-1] + [int(rng.integers(-1, i)) if branching else i - 1 for i in range(1, nb)]
    joints = [random_joint(rng, types[int(rng.integers(len(types)))]) for _ in range(nb)]
    if all(j.nq == 0 for j in joints):
        joints[-1] = jt.revolute(random_unit(rng))
    kw = dict(joints=joints, parent=parent, origin=rng.normal(0.0, 0.3, (nb, 3)),
              orientation=rng.uniform(-np.pi, np.pi, (nb, 3)), mass=rng.uniform(0.3, 5.0, nb),
              com=rng.normal(0.0, 0.2, (nb, 3)), inertia=np.array([random_inertia(rng) for _ in range(nb)]),
              gravity=np.array([0.0, -9.81, 0.0]) + rng.normal(0.0, 2.0, 3))
    if child_offsets:
        kw["child_origin"] = rng.normal(0.0, 0.1, (nb, 3))
        kw["child_orientation"] = rng.uniform(-np.pi, np.pi, (nb, 3))
    return kw


def random_state(rng, tree):
    """q away from the free joint's gimbal lock (|ry| < pi/2), qd, qdd, tau."""
    nv = int(tree.qstart[-1])
    q = rng.uniform(-1.2, 1.2, nv)
    return q, rng.uniform(-3.0, 3.0, nv), rng.uniform(-10.0, 10.0, nv), rng.uniform(-20.0, 20.0, nv)


# --------------------------------------------------------------------------- joints: finite differences

def _skew_vector(W):
    return np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]]) / 2.0


def _along(joint, q, qd, h):
    """The joint's (R, p, S) at q + h qd."""
    R, p, S, _ = jt.joint_kinematics(joint, q + h * qd, qd)
    return R, p, S


def _d_dt(joint, q, qd, h):
    """d/dt of (R, p, S) along q(t) = q + t qd at t = 0, by the fourth-order central difference."""
    f2, f1, m1, m2 = (_along(joint, q, qd, k * h) for k in (2, 1, -1, -2))
    return [(-a + 8 * b - 8 * c + d) / (12 * h) for a, b, c, d in zip(f2, f1, m1, m2)]


@pytest.mark.parametrize("name", JOINT_TYPES[1:] + ("custom_orthogonal",))
def test_joint_velocity_and_bias_by_finite_differences(name):
    """S qd is the velocity of M relative to F in M (from X_J(q(t)) by central
    differences), and c_J is the component-wise derivative of S along qd times qd."""
    rng = np.random.default_rng(sum(map(ord, name)))
    for trial in range(12):
        joint = random_custom(rng, orthogonal=True) if name == "custom_orthogonal" else random_joint(rng, name)
        q, qd = rng.uniform(-1.2, 1.2, joint.nq), rng.uniform(-3.0, 3.0, joint.nq)
        R, p, S, c = jt.joint_kinematics(joint, q, qd)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        h = 1e-3 / (1.0 + np.linalg.norm(S @ qd))            # a step of about 1e-3 rad or m
        Rdot, pdot, Sdot = _d_dt(joint, q, qd, h)
        vJ = np.concatenate([_skew_vector(R.T @ Rdot), R.T @ pdot])
        assert np.linalg.norm(S @ qd - vJ) <= 1e-9 * (1.0 + np.linalg.norm(vJ)), (name, trial)
        c_fd = Sdot @ qd
        assert np.linalg.norm(c - c_fd) <= 1e-8 * (1.0 + np.linalg.norm(c_fd)), (name, trial, c, c_fd)


def test_finite_difference_check_can_fail():
    """The same check on a joint whose c_J is deliberately wrong (the planar joint's c_J
    dropped) fails: the oracle sees the term."""
    joint = jt.planar()
    q, qd, h = np.array([0.4, 0.1, -0.2]), np.array([1.5, -0.7, 0.9]), 1e-5
    _, _, Sp, _ = jt.joint_kinematics(joint, q + h * qd, qd)
    _, _, Sm, _ = jt.joint_kinematics(joint, q - h * qd, qd)
    c_fd = (Sp - Sm) / (2 * h) @ qd
    assert np.linalg.norm(c_fd) > 0.5                         # a zero c_J would fail the test above


def test_joint_conventions_by_hand():
    """Each joint's documented convention, at one state, by hand."""
    c, s = np.cos, np.sin
    # planar: rotation about z, then translation along F's x and y
    R, p, S, _ = jt.joint_kinematics(jt.planar(), [0.5, 0.2, -0.3], [0, 0, 0])
    np.testing.assert_allclose(R, [[c(0.5), -s(0.5), 0], [s(0.5), c(0.5), 0], [0, 0, 1]], atol=1e-15)
    np.testing.assert_allclose(p, [0.2, -0.3, 0.0], atol=1e-15)
    # universal: about x, then about the new y
    R, p, S, _ = jt.joint_kinematics(jt.universal(), [0.3, -0.8], [0, 0])
    Rx = np.array([[1, 0, 0], [0, c(0.3), -s(0.3)], [0, s(0.3), c(0.3)]])
    Ry = np.array([[c(-0.8), 0, s(-0.8)], [0, 1, 0], [-s(-0.8), 0, c(-0.8)]])
    np.testing.assert_allclose(R, Rx @ Ry, atol=1e-15)
    # free: body-fixed X-Y-Z, as the placement angles
    q = np.array([0.3, -0.7, 1.9, 0.1, 0.2, 0.3])
    R, p, _, _ = jt.joint_kinematics(jt.free(), q, np.zeros(6))
    np.testing.assert_allclose(R, tr.rotation_xyz(q[:3]), atol=1e-15)
    np.testing.assert_allclose(p, q[3:], atol=1e-15)
    # custom: the translations along F's axes, whatever the rotations; a constant axis is an offset
    joint = jt.custom(np.vstack([np.eye(3), np.eye(3)]), [0, -1, -1, 0, -1, -1],
                      [None, fn.constant(0.2), None, fn.linear(0.5, 0.1), None, None])
    R, p, S, _ = jt.joint_kinematics(joint, [0.4], [0.0])
    np.testing.assert_allclose(R, tr.rotation_xyz([0.4, 0.2, 0.0]), atol=1e-15)
    np.testing.assert_allclose(p, [0.5 * 0.4 + 0.1, 0, 0], atol=1e-15)
    assert joint.coordinate_kind == (jt.COORD_ROTATIONAL,)
    # prismatic along a, revolute about a
    a = np.array([0.0, 0.6, 0.8])
    _, p, S, _ = jt.joint_kinematics(jt.prismatic(a), [0.3], [0.0])
    np.testing.assert_allclose(p, 0.3 * a)
    np.testing.assert_allclose(S[:, 0], np.r_[0, 0, 0, a])
    R, _, _, _ = jt.joint_kinematics(jt.revolute(a), [0.3], [0.0])
    np.testing.assert_allclose(R @ a, a, atol=1e-15)


def test_coordinate_kinds_follow_opensim():
    """OpenSim's rule (CustomJoint::constructCoordinates): a LinearFunction of slope +-1 on a
    rotation makes a rotational coordinate, on a translation a translational one; else coupled."""
    ax = np.vstack([np.eye(3), np.eye(3)])
    spline = fn.simm_spline([-2, 0, 2], [0.01, 0.0, 0.02])
    knee = jt.custom(ax, [0, -1, -1, 0, 0, -1], [None, None, None, spline, spline, None])
    assert knee.coordinate_kind == (jt.COORD_ROTATIONAL,)
    slide = jt.custom(ax, [-1, -1, -1, 0, -1, -1], [None, None, None, fn.linear(-1.0, 0.0), None, None])
    assert slide.coordinate_kind == (jt.COORD_TRANSLATIONAL,)
    coupled = jt.custom(ax, [0, -1, -1, -1, -1, -1], [fn.linear(0.5, 0.0)] + [None] * 5)
    assert coupled.coordinate_kind == (jt.COORD_COUPLED,)
    scaled = jt.custom(ax, [0, -1, -1, -1, -1, -1], [fn.multiplier(fn.linear(1.0, 0.0), 2.0)] + [None] * 5)
    assert scaled.coordinate_kind == (jt.COORD_COUPLED,)
    assert jt.planar().coordinate_kind == (0, 1, 1) and jt.free().coordinate_kind == (0, 0, 0, 1, 1, 1)
    t = tr.build_tree([jt.planar(), jt.prismatic()], parent=[-1, 0], origin=np.zeros((2, 3)),
                      orientation=np.zeros((2, 3)), mass=[1, 1], com=np.zeros((2, 3)),
                      inertia=[[0.1, 0.1, 0.1, 0, 0, 0]] * 2, gravity=[0, -9.81, 0])
    assert t.coordinate_kind.tolist() == [0, 1, 1, 1]


@pytest.mark.parametrize("make, message", [
    (lambda: jt.revolute([0, 0, 2]), r"axis: must be a unit vector"),
    (lambda: jt.prismatic([0, np.nan, 1]), r"axis: expected a finite 3-vector"),
    (lambda: jt.universal([1, 0, 0], [1, 0, 0]), "collinear"),
    (lambda: jt.custom(np.vstack([np.eye(3), np.eye(3)])[[0, 0, 2, 3, 4, 5]], [0, -1, -1, -1, -1, -1]),
     "rotation axes 1 and 2 are collinear"),
    (lambda: jt.custom(np.vstack([np.eye(3), np.eye(3)]), [0, -1, -1, -1, -1, 2]), "coordinate 1 drives no"),
    (lambda: jt.custom(np.vstack([np.eye(3), np.eye(3)]), [-1] * 6), "no transform axis has a coordinate"),
    (lambda: jt.custom(np.vstack([np.eye(3), np.eye(3)]), [0, -1, -1, -1, -1, -1],
                       [None, fn.linear(1.0, 0.0), None, None, None, None]), "must be a Constant"),
    (lambda: jt.custom(np.eye(3), [0, -1, -1, -1, -1, -1]), r"axes: expected shape \(6, 3\)"),
    (lambda: jt.custom(np.vstack([np.eye(3), np.eye(3)]), [0, -1, -1, -1, -1, -1], [None] * 5),
     "functions: expected 6"),
    (lambda: jt.custom(np.vstack([np.eye(3), np.eye(3)]), [0, -1, -1, -1, -1, -1], coordinate_kind=[7]),
     "coordinate_kind"),
])
def test_bad_joints(make, message):
    with pytest.raises(ValueError, match=message):
        make()


# --------------------------------------------------------------------------- pinocchio

def _se3(R, p):
    return pin.SE3(np.asarray(R, dtype=float), np.asarray(p, dtype=float))


def _pin_joint(joint):
    """The same joint in pinocchio; for a custom joint a composite of 3 prismatic then
    3 revolute sub-joints whose coordinates are the six axis values."""
    a = joint.jpar
    if joint.type == jt.JOINT_REVOLUTE:
        for k, cls in enumerate((pin.JointModelRX, pin.JointModelRY, pin.JointModelRZ)):
            if np.array_equal(a[:3], np.eye(3)[k]):
                return cls()
        return pin.JointModelRevoluteUnaligned(a[:3].copy())
    if joint.type == jt.JOINT_PRISMATIC:
        return pin.JointModelPrismaticUnaligned(a[:3].copy())
    if joint.type == jt.JOINT_UNIVERSAL:
        return pin.JointModelUniversal(a[:3].copy(), a[3:6].copy())
    if joint.type == jt.JOINT_PLANAR:
        return pin.JointModelPlanar()
    comp = pin.JointModelComposite()
    for k in range(3):
        comp.addJoint(pin.JointModelPrismaticUnaligned(a[9 + 3 * k:12 + 3 * k].copy()))
    for k in range(3):
        comp.addJoint(pin.JointModelRevoluteUnaligned(a[3 * k:3 * k + 3].copy()))
    return comp


def _pin_coordinates(joint, q, qd):
    """(q_pin, T, Tdot qd): pinocchio's configuration of ``joint`` at our q, and the map
    ``v_pin = T qd`` with ``a_pin = T qdd + Tdot qd``."""
    if joint.type in (jt.JOINT_REVOLUTE, jt.JOINT_PRISMATIC, jt.JOINT_UNIVERSAL):
        return q.copy(), np.eye(joint.nq), np.zeros(joint.nq)
    if joint.type == jt.JOINT_PLANAR:            # pin: (x, y, cos, sin), v = (R^T (xd, yd), wz)
        th, x, y = q
        c, s = np.cos(th), np.sin(th)
        T = np.array([[0.0, c, s], [0.0, -s, c], [1.0, 0.0, 0.0]])
        Td = qd[0] * np.array([[0.0, -s, c], [0.0, -c, -s], [0.0, 0.0, 0.0]])
        return np.array([x, y, c, s]), T, Td @ qd
    # free or custom: the composite's coordinates are (f4, f5, f6, f1, f2, f3)
    qp, T, Tdqd = np.empty(6), np.zeros((6, joint.nq)), np.zeros(6)
    for row, k in enumerate((3, 4, 5, 0, 1, 2)):
        j = joint.jint[k]
        if j < 0:
            qp[row] = joint.jpar[18 + k]
            continue
        if joint.type == jt.JOINT_FREE:
            f, df, ddf = q[j], 1.0, 0.0
        else:
            f, df, ddf = (fn.evaluate(joint.functions[k], q[j], derivative=d) for d in (0, 1, 2))
        qp[row], T[row, j], Tdqd[row] = f, df, ddf * qd[j] ** 2
    return qp, T, Tdqd


def depth_first_order(parent):
    """Pre-order of the tree (pinocchio's algorithms want each subtree contiguous)."""
    children = [[] for _ in parent]
    roots = []
    for i, p in enumerate(parent):
        (roots if p < 0 else children[p]).append(i)
    order, stack = [], roots[::-1]
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(children[i][::-1])
    return order


class PinTree:
    """The model of :func:`random_model`'s keywords in pinocchio, from the raw inputs
    (pinocchio composes the child offsets and welds by its own algebra)."""

    def __init__(self, kw):
        self.kw, joints, parent = kw, kw["joints"], kw["parent"]
        nb = len(joints)
        child_origin = kw.get("child_origin", np.zeros((nb, 3)))
        child_orientation = kw.get("child_orientation", np.zeros((nb, 3)))
        model = pin.Model()
        anchor = {}                                # body -> (pin joint, B_i in that joint's frame)
        self.pin_joint = {}
        for i in depth_first_order(parent):
            p = parent[i]
            jid_p, X_p = (0, pin.SE3.Identity()) if p < 0 else anchor[p]
            X_F = X_p * _se3(tr.rotation_xyz(kw["orientation"][i]), kw["origin"][i])
            X_MB = _se3(tr.rotation_xyz(child_orientation[i]), child_origin[i]).inverse()
            Ixx, Iyy, Izz, Ixy, Ixz, Iyz = kw["inertia"][i]
            inertia = pin.Inertia(float(kw["mass"][i]), np.asarray(kw["com"][i], float),
                                  np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]]))
            if joints[i].type == jt.JOINT_WELD:
                model.appendBodyToJoint(jid_p, inertia, X_F * X_MB)
                anchor[i] = (jid_p, X_F * X_MB)
            else:
                jid = model.addJoint(jid_p, _pin_joint(joints[i]), X_F, f"joint{i}")
                model.appendBodyToJoint(jid, inertia, X_MB)
                anchor[i] = (jid, X_MB)
                self.pin_joint[i] = jid
        model.gravity.linear = np.asarray(kw["gravity"], float)
        self.model, self.data = model, model.createData()

    def coordinates(self, tree, q, qd):
        model = self.model
        qp, T, Tdqd = np.zeros(model.nq), np.zeros((model.nv, len(q))), np.zeros(model.nv)
        for i, jid in self.pin_joint.items():
            joint = self.kw["joints"][i]
            a, b = tree.qstart[i], tree.qstart[i + 1]
            qj, Tj, Tdj = _pin_coordinates(joint, q[a:b], qd[a:b])
            iq, iv = model.joints[jid].idx_q, model.joints[jid].idx_v
            qp[iq:iq + qj.size] = qj
            T[iv:iv + Tj.shape[0], a:b] = Tj
            Tdqd[iv:iv + Tj.shape[0]] = Tdj
        return qp, T, Tdqd

    def reference(self, tree, q, qd, qdd, tau):
        """pinocchio's M, tau, bias and qdd mapped to our coordinates."""
        model, data = self.model, self.data
        qp, T, Tdqd = self.coordinates(tree, q, qd)
        vp = T @ qd
        Mp = pin.crba(model, data, qp).copy()
        Mp = np.triu(Mp) + np.triu(Mp, 1).T                   # pinocchio fills the upper triangle
        M = T.T @ Mp @ T
        tau_id = T.T @ pin.rnea(model, data, qp, vp, T @ qdd + Tdqd)
        b = T.T @ pin.rnea(model, data, qp, vp, Tdqd)
        if T.shape[0] == T.shape[1]:                          # invertible map: pinocchio's own ABA
            ap = pin.aba(model, data, qp, vp, np.linalg.solve(T.T, tau))
            acc = np.linalg.solve(T, ap - Tdqd)
        else:                                                 # custom joints with < 6 coordinates
            acc = np.linalg.solve(M, tau - b)
        return M, tau_id, b, acc


def check_against_pinocchio(kw, seed, n_states=3):
    """M, inverse dynamics and bias to PIN_RTOL; forward dynamics (Cholesky and ABA) to
    PIN_RTOL in the normwise backward error of pinocchio's equation ``M qdd + b = tau``,
    and in qdd itself up to M's condition number over 1e3 (random coupled custom joints
    can make M ill-conditioned, cond up to 1e7, and then no solve is accurate to 1e-12 in
    qdd). Returns the worst errors (M, tau, bias, forward dynamics)."""
    tree = tr.build_tree(**kw)
    ref = PinTree(kw)
    rng = np.random.default_rng(seed)
    worst = np.zeros(4)
    for _ in range(n_states):
        q, qd, qdd, tau = random_state(rng, tree)
        M, tau_id, b, acc = ref.reference(tree, q, qd, qdd, tau)
        cond = np.linalg.cond(M)
        errs = [rel_err(tr.mass_matrix(tree, q), M), rel_err(tr.inverse_dynamics(tree, q, qd, qdd), tau_id),
                rel_err(tr.bias_forces(tree, q, qd), b)]
        for method in ("cholesky", "aba"):
            a = tr.forward_dynamics_py(tree, q, qd, tau, method=method)
            # normwise backward error of pinocchio's equation M a + b = tau, and the forward error
            backward = np.linalg.norm(M @ a + b - tau) / (np.linalg.norm(M, 2) * np.linalg.norm(a)
                                                          + np.linalg.norm(tau - b))
            forward = rel_err(a, acc)
            assert backward < PIN_RTOL and forward < PIN_RTOL * max(1.0, cond / 1e3), \
                (method, backward, forward, cond, [j.name for j in kw["joints"]])
            errs.append(max(backward, forward / max(1.0, cond / 1e3)))
        assert max(errs) < PIN_RTOL, (errs, [j.name for j in kw["joints"]])
        worst = np.maximum(worst, errs[:3] + [max(errs[3:])])
    return worst


@needs_pin
@pytest.mark.parametrize("name", JOINT_TYPES[1:])
def test_each_joint_type_against_pinocchio(name):
    """A branching tree of 6 bodies, every joint of one type, offsets on both sides."""
    rng = np.random.default_rng(sum(map(ord, name)))
    for _ in range(3):
        check_against_pinocchio(random_model(rng, 6, types=(name,)), int(rng.integers(2**31)))


@needs_pin
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(nb=st.integers(1, 12), seed=st.integers(0, 2**32 - 1), branching=st.booleans())
def test_random_trees_against_pinocchio(nb, seed, branching):
    """Mixed joint types (welds included), serial chains and branching trees."""
    rng = np.random.default_rng(seed)
    check_against_pinocchio(random_model(rng, nb, branching=branching), seed + 1)


@needs_pin
def test_pinocchio_comparison_can_fail():
    """A model whose pinocchio twin has one body's centre of mass 1 mm off is caught."""
    rng = np.random.default_rng(3)
    kw = random_model(rng, 4, types=("universal",))
    wrong = dict(kw, com=kw["com"] + np.r_[0, 0, 0, 0, 0, 0, 0, 0, 0, 0.001, 0, 0].reshape(4, 3))
    tree, ref = tr.build_tree(**kw), PinTree(wrong)
    q, qd, qdd, tau = random_state(rng, tree)
    assert rel_err(tr.mass_matrix(tree, q), ref.reference(tree, q, qd, qdd, tau)[0]) > 1e-6


# --------------------------------------------------------------------------- today's revolute chain

@pytest.mark.parametrize("nb, branching", [(1, False), (2, False), (6, False), (6, True), (12, True)])
def test_revolute_trees_match_chain(nb, branching):
    """Same M and tau as nmsim.skeleton.chain for revolute-only trees (its model, its keywords)."""
    rng = np.random.default_rng(100 + nb + branching)
    kw = random_model(rng, nb, types=("revolute",), branching=branching, child_offsets=False)
    axis = np.array([j.jpar[:3] for j in kw["joints"]])
    chain = ch.build_chain(parent=kw["parent"], origin=kw["origin"], orientation=kw["orientation"], axis=axis,
                           mass=kw["mass"], com=kw["com"], inertia=kw["inertia"], gravity=kw["gravity"])
    tree = tr.build_tree(**kw)
    for _ in range(10):
        q, qd, qdd, tau = random_state(rng, tree)
        q = rng.uniform(-np.pi, np.pi, nb)
        assert rel_err(tr.mass_matrix(tree, q), ch.mass_matrix(chain, q)) < CHAIN_RTOL
        assert rel_err(tr.inverse_dynamics(tree, q, qd, qdd), ch.inverse_dynamics(chain, q, qd, qdd)) < CHAIN_RTOL
        assert rel_err(tr.forward_dynamics_py(tree, q, qd, tau), ch.forward_dynamics_py(chain, q, qd, tau)) < 1e-12


# --------------------------------------------------------------------------- properties

@pytest.mark.parametrize("seed", range(4))
def test_mass_matrix_spd_round_trip_and_aba(seed):
    rng = np.random.default_rng(seed)
    kw = random_model(rng, 9)
    tree = tr.build_tree(**kw)
    for _ in range(4):
        q, qd, qdd, _ = random_state(rng, tree)
        M = tr.mass_matrix(tree, q)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0.0
        tau = tr.inverse_dynamics(tree, q, qd, qdd)
        assert rel_err(M @ qdd + tr.bias_forces(tree, q, qd), tau) < 1e-12
        for method in ("cholesky", "aba"):
            assert rel_err(tr.forward_dynamics_py(tree, q, qd, tau, method=method), qdd) < 1e-11


def test_child_offsets_are_only_a_change_of_body_frame():
    """Moving each body's frame (child_origin/orientation) while keeping the physical body
    (com, inertia and children's placements re-expressed by hand) changes nothing."""
    rng = np.random.default_rng(8)
    kw = random_model(rng, 7, child_offsets=False)
    plain = tr.build_tree(**kw)
    nb = len(kw["joints"])
    Rc = [tr.rotation_xyz(a) for a in rng.uniform(-np.pi, np.pi, (nb, 3))]
    rc = rng.normal(0.0, 0.2, (nb, 3))
    # new body frames B with each joint's child-side frame M at (Rc, rc) in B: everything in B
    com, inertia = kw["com"].copy(), kw["inertia"].copy()
    origin, orientation = kw["origin"].copy(), kw["orientation"].copy()
    child_orientation = np.zeros((nb, 3))
    for i in range(nb):
        com[i] = Rc[i] @ kw["com"][i] + rc[i]
        Ixx, Iyy, Izz, Ixy, Ixz, Iyz = kw["inertia"][i]
        I = Rc[i] @ np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]]) @ Rc[i].T
        inertia[i] = I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]
        child_orientation[i] = _xyz_angles(Rc[i])
        p = kw["parent"][i]
        if p >= 0:
            origin[i] = Rc[p] @ kw["origin"][i] + rc[p]
            orientation[i] = _xyz_angles(Rc[p] @ tr.rotation_xyz(kw["orientation"][i]))
    moved = dict(kw, com=com, inertia=inertia, origin=origin, orientation=orientation, child_origin=rc,
                 child_orientation=child_orientation)
    shifted = tr.build_tree(**moved)
    for _ in range(3):
        q, qd, qdd, _ = random_state(rng, plain)
        assert rel_err(tr.mass_matrix(shifted, q), tr.mass_matrix(plain, q)) < 1e-12
        assert rel_err(tr.inverse_dynamics(shifted, q, qd, qdd), tr.inverse_dynamics(plain, q, qd, qdd)) < 1e-12


def _xyz_angles(R):
    """Body-fixed X-Y-Z angles of R (inverse of tree.rotation_xyz, |ry| < pi/2)."""
    ry = np.arcsin(np.clip(R[0, 2], -1.0, 1.0))
    return np.array([np.arctan2(-R[1, 2], R[2, 2]), ry, np.arctan2(-R[0, 1], R[0, 0])])


def test_kinetic_energy_conserved_without_gravity():
    """Free motion of a mixed tree (every joint type) keeps its kinetic energy (RK4, 1 ms)."""
    rng = np.random.default_rng(21)
    kw = random_model(rng, 7)
    spline = fn.simm_spline([-2.0, -1.0, 0.0, 1.0, 2.0], [0.01, -0.02, 0.0, 0.015, 0.03])
    knee = jt.custom(np.vstack([np.eye(3), np.eye(3)]), [-1, -1, 0, 0, 0, -1], [None, None, None, spline, spline, None])
    kw["joints"] = [jt.planar(), jt.universal(), knee, jt.prismatic(random_unit(rng)), jt.revolute(random_unit(rng)),
                    jt.weld(), jt.free()]
    kw["gravity"] = np.zeros(3)
    tree = tr.build_tree(**kw)
    nv = int(tree.qstart[-1])
    q, qd = rng.uniform(-0.5, 0.5, nv), rng.uniform(-1.0, 1.0, nv)
    zero = np.zeros(nv)

    def f(y):
        return np.concatenate([y[nv:], tr.forward_dynamics_py(tree, y[:nv], y[nv:], zero, method="aba")])

    def energy(y):
        return 0.5 * y[nv:] @ tr.mass_matrix(tree, y[:nv]) @ y[nv:]

    y, h = np.concatenate([q, qd]), 1e-3
    e0 = energy(y)
    for _ in range(300):
        k1 = f(y)
        k2 = f(y + 0.5 * h * k1)
        k3 = f(y + 0.5 * h * k2)
        k4 = f(y + h * k3)
        y = y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert np.ptp(y[:nv] - q) > 0.05                    # it really moved
    assert abs(energy(y) - e0) / e0 < 1e-6


def test_workspace_state_does_not_leak():
    """Kernels overwrite everything they read: a workspace full of NaN or of another
    call's data gives the same results bit for bit; unrelated branches of M stay exactly 0."""
    rng = np.random.default_rng(4)
    kw = random_model(rng, 8)
    tree = tr.build_tree(**kw)
    nb, nv = 8, int(tree.qstart[-1])
    q, qd, qdd, tau = random_state(rng, tree)
    out = {}
    for fill in (0.0, np.nan, 1e300):
        work = np.full(tr.workspace_size(nb, nv), fill)
        M, t, b, a, a2 = np.empty((nv, nv)), np.empty(nv), np.empty(nv), np.empty(nv), np.empty(nv)
        assert tr.crba(tree, q, M, work) == tr.TREE_OK
        assert tr.rnea(tree, q, qd, qdd, t, work) == tr.TREE_OK
        assert tr.bias(tree, q, qd, b, work) == tr.TREE_OK
        assert tr.forward_dynamics(tree, q, qd, tau, a, work) == tr.TREE_OK
        assert tr.aba(tree, q, qd, tau, a2, work) == tr.TREE_OK
        out[fill] = (M, t, b, a, a2)
    for fill in (np.nan, 1e300):
        for x, y in zip(out[0.0], out[fill]):
            np.testing.assert_array_equal(x, y)
    M = out[0.0][0]
    anc = [{i} for i in range(nb)]
    for i, p in enumerate(kw["parent"]):
        if p >= 0:
            anc[i] |= anc[p]
    body_of = np.repeat(np.arange(nb), np.diff(tree.qstart))
    for r in range(nv):
        for c in range(nv):
            i, j = body_of[r], body_of[c]
            if not (j in anc[i] or i in anc[j]):
                assert M[r, c] == 0.0


def test_body_poses_follow_the_joints():
    """A root planar joint and a custom child: poses composed by hand."""
    t = tr.build_tree([jt.planar(), jt.revolute([1, 0, 0])], parent=[-1, 0], origin=[[0, 0, 0], [0.5, 0, 0]],
                      orientation=[[0, 0, 0], [0, 0, 0]], mass=[1, 1], com=np.zeros((2, 3)),
                      inertia=[[0.1, 0.1, 0.1, 0, 0, 0]] * 2, gravity=[0, -9.81, 0])
    R, p = tr.body_poses(t, [np.pi / 2, 1.0, 2.0, 0.3])
    np.testing.assert_allclose(p, [[1.0, 2.0, 0.0], [1.0, 2.5, 0.0]], atol=1e-15)
    np.testing.assert_allclose(R[1], tr.rotation_xyz([0, 0, np.pi / 2]) @ tr.rotation_xyz([0.3, 0, 0]), atol=1e-15)


# --------------------------------------------------------------------------- status codes and bad input

def test_status_codes():
    rng = np.random.default_rng(9)
    tree = tr.build_tree(**random_model(rng, 3, types=("planar", "revolute")))
    nv = int(tree.qstart[-1])
    work = tr.make_workspace(tree)
    z, out = np.zeros(nv), np.empty(nv)
    for kernel in (tr.forward_dynamics, tr.aba):
        assert kernel(tree, z, z, np.r_[np.inf, z[1:]], out, work) == tr.TREE_NONFINITE
        assert np.all(np.isnan(out))
        assert kernel(tree, z, z, z, out, work[:-1]) == tr.TREE_BAD_SIZE
    assert tr.rnea(tree, z, z, z[:-1], out, work) == tr.TREE_BAD_SIZE and np.all(np.isnan(out))
    assert tr.bias(tree, z, z[:-1], out, work) == tr.TREE_BAD_SIZE
    M = np.zeros((nv - 1, nv - 1))
    assert tr.crba(tree, z, M, work) == tr.TREE_BAD_SIZE and np.all(np.isnan(M))
    # a distal joint that moves nothing: a massless body
    kw = random_model(rng, 2, types=("universal",))
    kw["mass"][1] = 0.0
    kw["inertia"][1] = 0.0
    massless = tr.build_tree(**kw)
    out = np.empty(4)
    for kernel in (tr.forward_dynamics, tr.aba):
        assert kernel(massless, np.zeros(4), np.zeros(4), np.zeros(4), out,
                      tr.make_workspace(massless)) == tr.TREE_NOT_POSITIVE_DEFINITE
        assert np.all(np.isnan(out))
    with pytest.raises(ValueError, match="not positive definite"):
        tr.forward_dynamics_py(massless, np.zeros(4), np.zeros(4), np.zeros(4), method="aba")
    with pytest.raises(ValueError, match="non-finite"):
        tr.forward_dynamics_py(tree, np.r_[np.nan, z[1:]], z, z)
    with pytest.raises(ValueError, match=rf"q: expected shape \({nv},\)"):
        tr.mass_matrix(tree, z[:-1])
    with pytest.raises(ValueError, match="method"):
        tr.forward_dynamics_py(tree, z, z, z, method="lu")
    # a packed tree with an unknown joint code (not made by build_tree) is a status, not a crash
    jtype = np.array([99, 1, 1], dtype=np.int64)
    jtype.setflags(write=False)                 # the same numba type as build_tree's arrays
    bad = tree._replace(jtype=jtype)
    out = np.empty(nv)
    assert tr.rnea(bad, z, z, z, out, work) == tr.TREE_BAD_JOINT and np.all(np.isnan(out))


def _bad(**changes):
    kw = random_model(np.random.default_rng(2), 3, types=("revolute",), branching=False)
    kw.update(changes)
    return kw


@pytest.mark.parametrize("changes, message", [
    (dict(parent=[-1, 1, 0]), r"parent\[1\] = 1: bodies must be in topological order"),
    (dict(parent=[-2, 0, 1]), r"parent\[0\] = -2"),
    (dict(parent=[[-1, 0, 1]]), "parent: expected a non-empty 1-D array"),
    (dict(parent=[-1, 0.5, 1]), "parent: expected integers"),
    (dict(joints=[jt.weld()]), r"joints: expected 3 \(one per body\)"),
    (dict(joints=[jt.weld(), "pin", jt.weld()]), r"joints\[1\]: expected a Joint"),
    (dict(origin=np.zeros((3, 2))), r"origin: expected shape \(3, 3\), got \(3, 2\)"),
    (dict(mass=[1.0, -2.0, 1.0]), r"mass\[1\]: must be >= 0"),
    (dict(com=np.full((3, 3), np.nan)), "com: must be finite"),
    (dict(child_origin=np.zeros(3)), r"child_origin: expected shape \(3, 3\)"),
    (dict(inertia=[[0.1, 0.1, 0.1, 0, 0, 0], [0.1, 0.1, 0.1, 0, 0, 0], [0.1, 0.1, -0.1, 0, 0, 0]]),
     r"inertia\[2\]: not positive semi-definite"),
    (dict(gravity=[0.0, -9.81]), r"gravity: expected shape \(3,\)"),
])
def test_bad_trees(changes, message):
    with pytest.raises(ValueError, match=message):
        tr.build_tree(**_bad(**changes))


def test_inertia_breaking_the_triangle_inequality_is_accepted_as_in_opensim():
    """leg6dof9musc's toes_r: moments (0, 0, 9.0e-4) kg m^2; OpenSim takes it, so does the tree."""
    kw = _bad(inertia=[[0.1, 0.1, 0.1, 0, 0, 0], [0.0, 0.0, 0.00090462, 0, 0, 0], [0.1, 0.1, 0.1, 0, 0, 0]])
    tree = tr.build_tree(**kw)
    assert np.linalg.eigvalsh(tr.mass_matrix(tree, np.zeros(3))).min() > 0.0


def test_tree_is_frozen_and_rotation_xyz_matches_chain():
    tree = tr.build_tree(**random_model(np.random.default_rng(5), 4))
    for name, arr in tree._asdict().items():
        assert arr.flags.c_contiguous and not arr.flags.writeable, name
    angles = np.array([0.3, -0.7, 1.9])
    np.testing.assert_array_equal(tr.rotation_xyz(angles), ch.rotation_xyz(angles))


def test_numba_cache_is_hit_by_a_second_process(tmp_path):
    """The kernels take a Tree (a NamedTuple of arrays) with a custom joint's functions and
    still cache on disk: a second process loads forward_dynamics instead of compiling it."""
    code = textwrap.dedent("""
        import numpy as np
        from nmsim.skeleton import functions as fn, joints as jt, tree as tr
        knee = jt.custom(np.vstack([np.eye(3), np.eye(3)]), [0, -1, -1, 0, -1, -1],
                         [None, None, None, fn.simm_spline([-2, 0, 2], [0.01, 0.0, 0.02]), None, None])
        t = tr.build_tree([jt.planar(), knee], parent=[-1, 0], origin=np.zeros((2, 3)),
                          orientation=np.zeros((2, 3)), mass=[1.0, 2.0], com=[[0, -0.1, 0], [0, -0.2, 0]],
                          inertia=[[0.1, 0.1, 0.1, 0, 0, 0]] * 2, gravity=[0, -9.81, 0])
        out = np.empty(4)
        assert tr.forward_dynamics(t, np.zeros(4), np.zeros(4), np.zeros(4), out, tr.make_workspace(t)) == 0
        s = tr.forward_dynamics.stats
        print(sum(s.cache_hits.values()), sum(s.cache_misses.values()))
    """)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))

    def run():
        res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
        return res.stdout.split()

    assert run() == ["0", "1"]        # compiled and saved
    assert run() == ["1", "0"]        # loaded from the cache


# --------------------------------------------------------------------------- OpenSim, live

class OpenSimOracle:
    """M (calcM) and inverse dynamics (InverseDynamicsSolver) of an OpenSim model with
    its forces (muscles...) and constraints disabled, in the tree's coordinate order."""

    def __init__(self, model):
        for k in range(model.getForceSet().getSize()):
            model.getForceSet().get(k).set_appliesForce(False)
        for k in range(model.getConstraintSet().getSize()):
            model.getConstraintSet().get(k).set_isEnforced(False)
        cs = model.getCoordinateSet()
        for k in range(cs.getSize()):
            cs.get(k).set_locked(False)
            cs.get(k).set_prescribed(False)
        self.state = model.initSystem()
        self.model = model
        self.kw, self.names = tree_from_opensim(model)
        self.coord = [cs.get(name) for name in self.names]
        s = self.state
        self.uindex = []                          # each coordinate's mobility (u) index
        for c in self.coord:
            for other in self.coord:
                other.setSpeedValue(s, 0.0)
            c.setSpeedValue(s, 1.0)
            u = _vec(s.getU())
            assert np.count_nonzero(u) == 1
            self.uindex.append(int(np.flatnonzero(u)[0]))

    def set_state(self, q, qd):
        s = self.state
        for c, v, w in zip(self.coord, q, qd):
            c.setValue(s, float(v), False)
        for c, w in zip(self.coord, qd):
            c.setSpeedValue(s, float(w))
        self.model.realizeVelocity(s)

    def mass_matrix(self, q):
        self.set_state(q, np.zeros(len(q)))
        M = osim.Matrix()
        self.model.getMatterSubsystem().calcM(self.state, M)
        Mo = np.array([[M.get(i, j) for j in range(M.ncol())] for i in range(M.nrow())])
        return Mo[np.ix_(self.uindex, self.uindex)]

    def inverse_dynamics(self, q, qd, qdd):
        self.set_state(q, qd)
        udot = osim.Vector(len(q), 0.0)
        for k, a in zip(self.uindex, qdd):
            udot.set(k, float(a))
        tau = _vec(osim.InverseDynamicsSolver(self.model).solve(self.state, udot))
        return tau[self.uindex]


def check_against_opensim(oracle, rng, n_states, q_range, frozen=()):
    """M and inverse dynamics to OPENSIM_RTOL at random states (the speeds of ``frozen``
    coordinates zero); returns the worst errors."""
    tree = tr.build_tree(**oracle.kw)
    worst = [0.0, 0.0]
    for _ in range(n_states):
        lo, hi = q_range
        q = rng.uniform(lo, hi)
        qd, qdd = rng.uniform(-2.0, 2.0, q.size), rng.uniform(-10.0, 10.0, q.size)
        qd[list(frozen)] = 0.0
        e_M = rel_err(tr.mass_matrix(tree, q), oracle.mass_matrix(q))
        e_t = rel_err(tr.inverse_dynamics(tree, q, qd, qdd), oracle.inverse_dynamics(q, qd, qdd))
        assert e_M < OPENSIM_RTOL and e_t < OPENSIM_RTOL, (e_M, e_t)
        worst = [max(worst[0], e_M), max(worst[1], e_t)]
    return worst


def _opensim_body(rng, name):
    I = random_inertia(rng)
    return osim.Body(name, float(rng.uniform(0.5, 5.0)), osim.Vec3(*rng.normal(0.0, 0.2, 3)),
                     osim.Inertia(*I))


def built_opensim_model(rng, coupled_rotations=False):
    """A branching OpenSim model with every joint type nmsim reads: pin, slider, universal,
    planar, weld and custom joints (non-orthogonal axes, coordinates driving several axes,
    constant offsets, Linear, Polynomial, SimmSpline and Multiplier functions), offsets both
    sides. With ``coupled_rotations``, one body on a custom joint whose first coordinate
    drives its first and third rotations."""
    model = osim.Model()
    model.setGravity(osim.Vec3(*(np.array([0.0, -9.81, 0.0]) + rng.normal(0.0, 2.0, 3))))
    bodies = [model.getGround()]

    def add(joint_cls_or_fn, parent):
        b = _opensim_body(rng, f"b{len(bodies)}")
        model.addBody(b)
        args = (f"j{len(bodies)}", bodies[parent], osim.Vec3(*rng.normal(0, 0.3, 3)),
                osim.Vec3(*rng.uniform(-np.pi, np.pi, 3)), b, osim.Vec3(*rng.normal(0, 0.1, 3)),
                osim.Vec3(*rng.uniform(-np.pi, np.pi, 3)))
        model.addJoint(joint_cls_or_fn(*args))
        bodies.append(b)

    def knee(*args):                       # one coordinate: a rotation, two spline translations, offsets
        tf = osim.SpatialTransform()
        axes = [random_unit(rng) for _ in range(6)]
        name = f"{args[0]}_q"
        for k in range(6):
            ta = tf.updTransformAxis(k)
            ta.setAxis(osim.Vec3(*axes[k]))
            if k in (0, 3, 4):
                names = osim.ArrayStr()
                names.append(name)
                ta.setCoordinateNames(names)
                if k == 0:
                    ta.set_function(osim.LinearFunction(1.0, 0.0))
                else:
                    s = osim.SimmSpline()
                    for x, y in zip(np.linspace(-2.5, 2.5, 7), rng.uniform(-0.03, 0.03, 7)):
                        s.addPoint(float(x), float(y))
                    if k == 4:
                        m = osim.MultiplierFunction()
                        inner = s.clone()
                        inner.thisown = False            # the MultiplierFunction owns it
                        m.setFunction(inner)
                        m.setScale(1.3)
                        ta.set_function(m)
                    else:
                        ta.set_function(s)
            else:
                ta.set_function(osim.Constant(float(rng.uniform(-0.2, 0.2))))
        return osim.CustomJoint(*args, tf)

    def six(*args, coordinate=(0, 1, 2, 0, -1, 1)):
        """Three coordinates, each driving one rotation in order (Simbody's FunctionBased Hdot
        is exact then, see test_opensim_coupled_rotations_differ_by_simbodys_hdot) and the first
        two also a translation; a polynomial on the third rotation."""
        tf = osim.SpatialTransform()
        axes = [random_unit(rng) for _ in range(6)]
        for k in range(6):
            ta = tf.updTransformAxis(k)
            ta.setAxis(osim.Vec3(*axes[k]))
            if coordinate[k] >= 0:
                names = osim.ArrayStr()
                names.append(f"{args[0]}_c{coordinate[k]}")
                ta.setCoordinateNames(names)
                if k == 2:
                    ta.set_function(osim.PolynomialFunction(osim.Vector([0.3, -0.5, 0.8, 0.1])))
                else:
                    ta.set_function(osim.LinearFunction(float(rng.uniform(0.5, 1.5)), float(rng.uniform(-0.2, 0.2))))
            else:
                ta.set_function(osim.Constant(0.05))
        return osim.CustomJoint(*args, tf)

    if coupled_rotations:
        add(lambda *args: six(*args, coordinate=(0, 1, 0, 2, -1, 1)), 0)
        model.finalizeConnections()
        return model
    add(osim.PlanarJoint, 0)
    add(six, 1)
    add(knee, 2)
    add(osim.PinJoint, 1)
    add(osim.UniversalJoint, 4)
    add(osim.WeldJoint, 4)
    add(osim.SliderJoint, 6)
    add(knee, 7)
    add(six, 0)
    model.finalizeConnections()
    return model


@needs_opensim
def test_built_model_against_opensim():
    rng = np.random.default_rng(18)
    oracle = OpenSimOracle(built_opensim_model(rng))
    assert {j.name for j in oracle.kw["joints"]} == {"planar", "custom", "revolute", "universal", "weld",
                                                       "prismatic"}
    nv = len(oracle.names)
    check_against_opensim(oracle, rng, 10, (np.full(nv, -1.2), np.full(nv, 1.2)))


@needs_opensim
def test_opensim_comparison_can_fail():
    """One custom axis function changed by 1 % in the tree only is caught."""
    rng = np.random.default_rng(18)
    oracle = OpenSimOracle(built_opensim_model(rng))
    kw = dict(oracle.kw)
    k = next(i for i, j in enumerate(kw["joints"]) if j.name == "custom")
    j = kw["joints"][k]
    functions = list(j.functions)
    functions[0] = fn.multiplier(functions[0], 1.01)
    kw["joints"] = kw["joints"][:k] + [jt.custom(j.jpar[:18].reshape(6, 3), j.jint[:6], functions)] \
        + kw["joints"][k + 1:]
    tree = tr.build_tree(**kw)
    q = rng.uniform(-1.2, 1.2, len(oracle.names))
    assert rel_err(tr.mass_matrix(tree, q), oracle.mass_matrix(q)) > 1e-5


def simbody_hdot_error(joint, q, qd):
    """Simbody's FunctionBased mobilizer (simbody MobilizedBodyImpl.h, ``buildHdot``) minus the
    exact angular part of ``dH/dt u``, in F (rad/s^2).

    Simbody differentiates ``W = [a1, R1 a2, R1 R2 a3]`` with ``V1 x W_2`` and ``V2 x W_3``,
    taking the angular velocities of the frames after the first and second rotations as
    ``V1 = H (u0, 0, ...)`` and ``V2 = H (u with u2 = 0)``: exact when mobility k drives
    rotation k only (the exact ones are ``a1 th1'`` and ``a1 th1' + R1 a2 th2'``).
    """
    th, dth = np.zeros(3), np.zeros(3)
    Fq = np.zeros((3, joint.nq))
    for k in range(3):
        j = joint.jint[k]
        if j < 0:
            th[k] = joint.jpar[18 + k]
        else:
            th[k] = fn.evaluate(joint.functions[k], q[j])
            Fq[k, j] = fn.evaluate(joint.functions[k], q[j], derivative=1)
    a = joint.jpar[:9].reshape(3, 3)
    R1 = jt.joint_kinematics(jt.revolute(a[0]), [th[0]], [0.0])[0]
    R2 = jt.joint_kinematics(jt.revolute(a[1]), [th[1]], [0.0])[0]
    W = np.column_stack([a[0], R1 @ a[1], R1 @ R2 @ a[2]])
    dth = Fq @ qd
    u1 = np.where(np.arange(joint.nq) == 0, qd, 0.0)
    u2 = qd.copy()
    if joint.nq > 2:
        u2[2] = 0.0
    V1, V2 = W @ Fq @ u1, W @ Fq @ u2
    w1, w2 = a[0] * dth[0], a[0] * dth[0] + W[:, 1] * dth[1]
    return np.cross(V1 - w1, W[:, 1]) * dth[1] + np.cross(V2 - w2, W[:, 2]) * dth[2]


@needs_opensim
def test_opensim_coupled_rotations_differ_by_simbodys_hdot():
    """A custom joint whose first coordinate drives its first and third rotations: pinocchio
    agrees with the tree (test_random_trees_against_pinocchio draws such joints), OpenSim
    differs in the velocity terms, by exactly the part of dH/dt u that Simbody's
    FunctionBased mobilizer approximates (:func:`simbody_hdot_error`). One body on the
    ground: ``delta tau = S^T I (R^T delta, 0)`` with I about the child-side frame."""
    rng = np.random.default_rng(19)
    oracle = OpenSimOracle(built_opensim_model(rng, coupled_rotations=True))
    tree = tr.build_tree(**oracle.kw)
    joint = oracle.kw["joints"][0]
    assert joint.jint[:3].tolist() == [0, 1, 0]
    m, c = oracle.kw["mass"][0], np.asarray(oracle.kw["com"][0])
    Rc, rc = tr.rotation_xyz(oracle.kw["child_orientation"][0]), np.asarray(oracle.kw["child_origin"][0])
    Ixx, Iyy, Izz, Ixy, Ixz, Iyz = oracle.kw["inertia"][0]
    c_M = Rc.T @ (c - rc)                                   # the body in the joint's child-side frame
    J = Rc.T @ np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]]) @ Rc + m * (c_M @ c_M * np.eye(3)
                                                                                     - np.outer(c_M, c_M))
    worst_gap, worst_explained = 0.0, 0.0
    for _ in range(5):
        q, qd, qdd = rng.uniform(-1.2, 1.2, 3), rng.uniform(-2.0, 2.0, 3), rng.uniform(-10.0, 10.0, 3)
        R, _, S, _ = jt.joint_kinematics(joint, q, qd)
        dw = R.T @ simbody_hdot_error(joint, q, qd)
        delta = S[:3].T @ (J @ dw) + S[3:].T @ (-m * np.cross(c_M, dw))
        ours, theirs = tr.inverse_dynamics(tree, q, qd, qdd), oracle.inverse_dynamics(q, qd, qdd)
        assert rel_err(tr.mass_matrix(tree, q), oracle.mass_matrix(q)) < OPENSIM_RTOL
        worst_gap = max(worst_gap, rel_err(ours, theirs))
        worst_explained = max(worst_explained, rel_err(ours + delta, theirs))
    assert worst_gap > 1e-4                       # a real difference...
    assert worst_explained < OPENSIM_RTOL         # ...and all of it is Simbody's approximation


def _walker_knee_speeds(oracle):
    """Coordinates of custom joints outside Simbody's exact class (one coordinate driving
    several rotations, as Rajagopal's walker knee)."""
    out = []
    for joint, start in zip(oracle.kw["joints"], np.cumsum([0] + [j.nq for j in oracle.kw["joints"]])):
        rot = [int(j) for j in joint.jint[:3] if j >= 0] if joint.type == jt.JOINT_CUSTOM else []
        if len(set(rot)) < len(rot) or any(j != k for k, j in enumerate(rot)):
            out += [start + j for j in set(rot)]
    return out


@needs_opensim
@pytest.mark.parametrize("path", ["Gait10dof18musc/gait10dof18musc.osim", "Leg6Dof9Musc/leg6dof9musc.osim",
                                  "Rajagopal/Rajagopal2016.osim"])
def test_model_files_against_opensim(path):
    """OpenSim's gait10dof18musc (planar pelvis, SimmSpline knees, pins, welds), Leg6Dof9Musc
    (its patella's coupler disabled: the patella is a coordinate here) and Rajagopal2016
    (walker knees, universal joints; 39 coordinates), muscles off, at random states within
    the coordinates' ranges. Rajagopal's walker knee drives three rotations with one
    coordinate, outside Simbody's exact class: its speeds are zero here (the difference they
    make is test_opensim_coupled_rotations_differ_by_simbodys_hdot's)."""
    if not (MODELS / path).is_file():
        pytest.skip(f"{MODELS / path} is not on this machine")
    model = osim.Model(str(MODELS / path))
    oracle = OpenSimOracle(model)
    cs = model.getCoordinateSet()
    lo = np.array([cs.get(n).getRangeMin() for n in oracle.names])
    hi = np.array([cs.get(n).getRangeMax() for n in oracle.names])
    frozen = _walker_knee_speeds(oracle)
    assert (len(frozen) == 2) == path.startswith("Rajagopal")
    check_against_opensim(oracle, np.random.default_rng(10), 6, (lo, hi), frozen)
