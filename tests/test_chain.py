"""Revolute-tree dynamics (13), generalized (nmsim.skeleton.chain), against
independent oracles: pinocchio (3-D trees), the planar closed form of
tests/oracles/two_link.py (the paper's arm), and physical properties."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from nmsim.skeleton import chain as ch
from oracles import two_link as sk

pin = pytest.importorskip("pinocchio")

RTOL = 1e-10
SIZES = (1, 2, 3, 5, 8, 12)


# --------------------------------------------------------------------------- random models

def random_inertia(rng):
    """Non-diagonal, positive definite, triangle inequality: I = Q diag(s2+s3, s1+s3, s1+s2) Q^T."""
    s = rng.uniform(0.005, 0.08, 3)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    I = Q @ np.diag([s[1] + s[2], s[0] + s[2], s[0] + s[1]]) @ Q.T
    return [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]


def random_tree(n, branching, seed):
    """build_chain keywords of a random serial chain or branching tree of n joints."""
    rng = np.random.default_rng(seed)
    parent = [-1] + [int(rng.integers(-1, i)) if branching else i - 1 for i in range(1, n)]
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    return dict(parent=parent, origin=rng.normal(0.0, 0.3, (n, 3)),
                orientation=rng.uniform(-np.pi, np.pi, (n, 3)), axis=axis,
                mass=rng.uniform(0.3, 5.0, n), com=rng.normal(0.0, 0.2, (n, 3)),
                inertia=np.array([random_inertia(rng) for _ in range(n)]),
                gravity=np.array([0.0, -9.81, 0.0]) + rng.normal(0.0, 2.0, 3))


CASES = [(n, branching, 100 * n + branching) for n in SIZES for branching in (False, True) if n > 1 or not branching]


def _case_id(case):
    n, branching, _ = case
    return f"{n}-{'tree' if branching else 'serial'}"


def depth_first_order(parent):
    """Pre-order of the tree (pinocchio's crba assumes each subtree is contiguous)."""
    children = [[] for _ in parent]
    roots = []
    for i, p in enumerate(parent):
        (roots if p < 0 else children[p]).append(i)
    order, stack = [], roots[::-1]
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(children[i][::-1])
    return np.array(order)


def pinocchio_model(chain):
    """The same tree in pinocchio, joints added in depth-first order.

    Returns the model and ``order``: pinocchio's k-th joint is our joint ``order[k]``.
    """
    order = depth_first_order(chain.parent)
    pin_id = {-1: 0}
    model = pin.Model()
    for i in order:
        jid = model.addJoint(pin_id[int(chain.parent[i])], pin.JointModelRevoluteUnaligned(chain.axis[i]),
                             pin.SE3(chain.E0[i], chain.r0[i]), f"joint{i}")
        pin_id[int(i)] = jid
        model.appendBodyToJoint(jid, pin.Inertia(chain.mass[i], chain.com[i], chain.inertia3[i]),
                                pin.SE3.Identity())
    model.gravity.linear = chain.gravity
    return model, order


def rel_err(got, ref):
    return np.linalg.norm(np.asarray(got) - ref) / np.linalg.norm(ref)


# --------------------------------------------------------------------------- pinocchio

@pytest.fixture(params=CASES, ids=_case_id)
def tree(request):
    n, branching, seed = request.param
    chain = ch.build_chain(**random_tree(n, branching, seed))
    model, order = pinocchio_model(chain)
    return chain, model, order, np.random.default_rng(seed + 1)


def test_against_pinocchio(tree):
    chain, model, order, rng = tree
    data = model.createData()
    n = chain.parent.shape[0]
    for _ in range(5):
        q, qd, qdd = rng.uniform(-np.pi, np.pi, n), rng.uniform(-4.0, 4.0, n), rng.uniform(-20.0, 20.0, n)
        qp, vp, ap = q[order], qd[order], qdd[order]
        Mp = pin.crba(model, data, qp).copy()
        Mp = np.triu(Mp) + np.triu(Mp, 1).T                 # pinocchio fills the upper triangle
        M = ch.mass_matrix(chain, q)
        assert rel_err(M[np.ix_(order, order)], Mp) < RTOL
        tau_p = pin.rnea(model, data, qp, vp, ap).copy()
        tau = ch.inverse_dynamics(chain, q, qd, qdd)
        assert rel_err(tau[order], tau_p) < RTOL
        nle = pin.nonLinearEffects(model, data, qp, vp).copy()
        assert rel_err(ch.bias_forces(chain, q, qd)[order], nle) < RTOL
        tau_in = rng.uniform(-30.0, 30.0, n)
        acc = pin.aba(model, data, qp, vp, tau_in[order]).copy()
        assert rel_err(ch.forward_dynamics_py(chain, q, qd, tau_in)[order], acc) < RTOL


def test_pinocchio_frames_follow_our_convention():
    """Segment i's frame is the joint frame turned by +q_i about the axis (right-hand rule)."""
    chain = ch.build_chain(**random_tree(4, True, 7))
    model, order = pinocchio_model(chain)
    data = model.createData()
    q = np.array([0.3, -1.1, 2.0, 0.7])
    pin.forwardKinematics(model, data, q[order])
    for k, i in enumerate(order):
        a = chain.axis[i]
        A = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        turn = np.eye(3) + np.sin(q[i]) * A + (1.0 - np.cos(q[i])) * A @ A
        np.testing.assert_allclose(data.liMi[k + 1].rotation, chain.E0[i] @ turn, atol=1e-14)
        np.testing.assert_allclose(data.liMi[k + 1].translation, chain.r0[i], atol=1e-15)
    # a pendulum about +z with its mass along +x swings up for q > 0: gravity torque m g c cos q > 0
    pend = ch.build_chain(parent=[-1], origin=[[0, 0, 0]], orientation=[[0, 0, 0]], axis=[[0, 0, 1]],
                          mass=[2.0], com=[[0.5, 0, 0]], inertia=[[0.1, 0.1, 0.1, 0, 0, 0]],
                          gravity=[0, -9.81, 0])
    np.testing.assert_allclose(ch.bias_forces(pend, [0.4], [0.0]), [2.0 * 9.81 * 0.5 * np.cos(0.4)], rtol=1e-14)


# --------------------------------------------------------------------------- the paper's arm

@pytest.fixture(scope="module", params=("hanging", "horizontal"))
def arm(request):
    """The paper's arm: the closed-form oracle's parameters and the model the
    loader builds from the format-1 file (its conversion mapping; the plant's
    dynamics are the joint tree's, nmsim.skeleton.reduction)."""
    from nmsim.models.loader import builtin_text, model_from_text

    text = builtin_text("rengifo2010").replace('angle_reference = "hanging"',
                                               f'angle_reference = "{request.param}"')
    return sk.planar_arm(angle_reference=request.param), model_from_text(text), None


def test_two_link_closed_form(arm):
    model, plant, _ = arm
    rng = np.random.default_rng(11)
    for _ in range(200):
        q, qd = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-6.0, 6.0, 2)
        tau = rng.uniform(-40.0, 40.0, 2)
        M_ref = sk.mass_matrix(model, q)
        b_ref = sk.coriolis(model, q, qd) + sk.gravity_torque(model, q)
        assert rel_err(plant.mass_matrix(q), M_ref) < 1e-12
        assert rel_err(plant.bias_forces(q, qd), b_ref) < 1e-12
        assert rel_err(plant.forward_dynamics(q, qd, tau), sk.forward_dynamics(model, q, qd, tau)) < 1e-12
        qdd = rng.uniform(-50.0, 50.0, 2)
        assert rel_err(plant.inverse_dynamics(q, qd, qdd), sk.inverse_dynamics(model, q, qd, qdd)) < 1e-12


# --------------------------------------------------------------------------- properties

@pytest.mark.parametrize("case", CASES, ids=[_case_id(c) for c in CASES])
def test_mass_matrix_spd_and_round_trip(case):
    n, branching, seed = case
    chain = ch.build_chain(**random_tree(n, branching, seed))
    rng = np.random.default_rng(seed + 2)
    for _ in range(5):
        q, qd, qdd = rng.uniform(-np.pi, np.pi, n), rng.uniform(-4.0, 4.0, n), rng.uniform(-20.0, 20.0, n)
        M = ch.mass_matrix(chain, q)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0.0
        tau = ch.inverse_dynamics(chain, q, qd, qdd)
        assert rel_err(ch.forward_dynamics_py(chain, q, qd, tau), qdd) < RTOL
        # rnea = M qdd + bias
        assert rel_err(M @ qdd + ch.bias_forces(chain, q, qd), tau) < RTOL


def test_workspace_state_does_not_leak():
    """Kernels overwrite everything they read: a workspace full of NaN or of another
    call's data gives the same results (unrelated branches of M stay exactly 0)."""
    chain = ch.build_chain(**random_tree(8, True, 3))
    rng = np.random.default_rng(4)
    q, qd, tau = rng.uniform(-3, 3, 8), rng.uniform(-3, 3, 8), rng.uniform(-9, 9, 8)
    out = {}
    for fill in (0.0, np.nan, 1e300):
        work = np.full(ch.workspace_size(8), fill)
        M, t, b, a = np.empty((8, 8)), np.empty(8), np.empty(8), np.empty(8)
        assert ch.crba(chain, q, M, work) == ch.CHAIN_OK
        assert ch.rnea(chain, q, qd, tau, t, work) == ch.CHAIN_OK
        assert ch.bias(chain, q, qd, b, work) == ch.CHAIN_OK
        assert ch.forward_dynamics(chain, q, qd, tau, a, work) == ch.CHAIN_OK
        out[fill] = (M, t, b, a)
    for fill in (np.nan, 1e300):
        for x, y in zip(out[0.0], out[fill]):
            np.testing.assert_array_equal(x, y)
    M = out[0.0][0]
    anc = [{i} for i in range(8)]
    for i, p in enumerate(chain.parent):
        if p >= 0:
            anc[i] |= anc[p]
    for i in range(8):
        for j in range(8):
            assert (M[i, j] != 0.0) == (j in anc[i] or i in anc[j])


def test_kinetic_energy_conserved_without_gravity():
    kw = random_tree(6, True, 21)
    kw["gravity"] = np.zeros(3)
    chain = ch.build_chain(**kw)
    rng = np.random.default_rng(5)
    q, qd = rng.uniform(-1, 1, 6), rng.uniform(-2, 2, 6)
    zero = np.zeros(6)

    def f(y):
        return np.concatenate([y[6:], ch.forward_dynamics_py(chain, y[:6], y[6:], zero)])

    def energy(y):
        return 0.5 * y[6:] @ ch.mass_matrix(chain, y[:6]) @ y[6:]

    y, h = np.concatenate([q, qd]), 1e-3
    e0 = energy(y)
    for _ in range(300):
        k1 = f(y)
        k2 = f(y + 0.5 * h * k1)
        k3 = f(y + 0.5 * h * k2)
        k4 = f(y + h * k3)
        y = y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert np.ptp(y[:6] - q) > 0.1                     # it really moved
    assert abs(energy(y) - e0) / e0 < 1e-6


# --------------------------------------------------------------------------- status codes

def test_status_codes():
    chain = ch.build_chain(**random_tree(3, False, 9))
    work = ch.make_workspace(chain)
    z, out = np.zeros(3), np.empty(3)
    assert ch.forward_dynamics(chain, z, z, np.array([np.inf, 0, 0]), out, work) == ch.CHAIN_NONFINITE
    assert np.all(np.isnan(out))
    assert ch.forward_dynamics(chain, z, z, z, out, work[:-1]) == ch.CHAIN_BAD_SIZE
    assert ch.rnea(chain, z, z, z[:2], out, work) == ch.CHAIN_BAD_SIZE
    assert np.all(np.isnan(out))
    M = np.zeros((2, 2))
    assert ch.crba(chain, z, M, work) == ch.CHAIN_BAD_SIZE and np.all(np.isnan(M))
    # a distal joint that moves nothing: a massless segment with its centre of mass on the axis
    kw = random_tree(2, False, 1)
    kw["mass"][1] = 0.0
    kw["inertia"][1] = 0.0
    massless = ch.build_chain(**kw)
    out = np.empty(2)
    assert ch.forward_dynamics(massless, np.zeros(2), np.zeros(2), np.zeros(2), out,
                               ch.make_workspace(massless)) == ch.CHAIN_NOT_POSITIVE_DEFINITE
    assert np.all(np.isnan(out))
    with pytest.raises(ValueError, match="not positive definite"):
        ch.forward_dynamics_py(massless, np.zeros(2), np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="non-finite"):
        ch.forward_dynamics_py(chain, [np.nan, 0, 0], z, z)
    with pytest.raises(ValueError, match=r"q: expected shape \(3,\)"):
        ch.mass_matrix(chain, [0.0, 0.0])


# --------------------------------------------------------------------------- bad input

def _bad(**changes):
    kw = random_tree(3, False, 2)
    kw.update(changes)
    return kw


@pytest.mark.parametrize("changes, message", [
    (dict(parent=[-1, 1, 0]), r"parent\[1\] = 1: joints must be in topological order"),
    (dict(parent=[-1, 0, 3]), r"parent\[2\] = 3"),
    (dict(parent=[-2, 0, 1]), r"parent\[0\] = -2"),
    (dict(parent=[[-1, 0, 1]]), "parent: expected a non-empty 1-D array"),
    (dict(parent=[-1, 0.5, 1]), "parent: expected integers"),
    (dict(axis=[[0, 0, 1], [0, 0.5, 0], [1, 0, 0]]), r"axis\[1\]: must be a unit vector"),
    (dict(axis=[[0, 0, 0], [0, 1, 0], [1, 0, 0]]), r"axis\[0\]: must be a unit vector"),
    (dict(origin=np.zeros((3, 2))), r"origin: expected shape \(3, 3\), got \(3, 2\)"),
    (dict(orientation=np.zeros(3)), r"orientation: expected shape \(3, 3\)"),
    (dict(mass=[1.0, 2.0]), r"mass: expected shape \(3,\)"),
    (dict(mass=[1.0, -2.0, 1.0]), r"mass\[1\]: must be >= 0"),
    (dict(com=np.full((3, 3), np.nan)), "com: must be finite"),
    (dict(inertia=np.zeros((3, 3))), r"inertia: expected shape \(3, 6\)"),
    (dict(inertia=[[0.1, 0.1, 0.1, 0, 0, 0], [0.1, 0.1, 0.1, 0, 0, 0], [0.1, 0.1, -0.1, 0, 0, 0]]),
     r"inertia\[2\]: not positive semi-definite"),
    (dict(inertia=[[0.1, 0.1, 0.1, 0, 0, 0], [0.01, 0.01, 0.1, 0, 0, 0], [0.1, 0.1, 0.1, 0, 0, 0]]),
     r"inertia\[1\]: .*triangle inequality"),
    (dict(gravity=[0.0, -9.81]), r"gravity: expected shape \(3,\)"),
])
def test_bad_input(changes, message):
    with pytest.raises(ValueError, match=message):
        ch.build_chain(**_bad(**changes))


def test_nearly_unit_axis_is_normalized_and_arrays_frozen():
    kw = _bad(axis=[[0, 0, 1 + 5e-10], [0, 1, 0], [1, 0, 0]])
    chain = ch.build_chain(**kw)
    assert np.linalg.norm(chain.axis[0]) == 1.0
    for name, arr in chain._asdict().items():
        assert arr.flags.c_contiguous and not arr.flags.writeable, name
    assert chain.parent.dtype == np.int64
    kw["mass"][0] = 1.0                               # the caller's arrays are copied, not frozen


def test_rotation_xyz_is_body_fixed_x_then_y_then_z():
    rx, ry, rz = 0.3, -0.7, 1.9
    c, s = np.cos, np.sin
    Rx = np.array([[1, 0, 0], [0, c(rx), -s(rx)], [0, s(rx), c(rx)]])
    Ry = np.array([[c(ry), 0, s(ry)], [0, 1, 0], [-s(ry), 0, c(ry)]])
    Rz = np.array([[c(rz), -s(rz), 0], [s(rz), c(rz), 0], [0, 0, 1]])
    np.testing.assert_allclose(ch.rotation_xyz([rx, ry, rz]), Rx @ Ry @ Rz, atol=1e-15)


# --------------------------------------------------------------------------- compiled code

def test_numba_cache_is_hit_by_a_second_process(tmp_path):
    """The kernels take a Chain (a NamedTuple of arrays) and still cache on disk."""
    code = textwrap.dedent("""
        import numpy as np
        from nmsim.skeleton import chain as ch
        c = ch.build_chain(parent=[-1, 0], origin=[[0, 0, 0], [0, -0.32, 0]], orientation=np.zeros((2, 3)),
                           axis=[[0, 0, 1], [0, 0, 1]], mass=[1.8, 1.6], com=[[0, -0.16, 0], [0, -0.16, 0]],
                           inertia=[[0.015] * 3 + [0] * 3, [0.013] * 3 + [0] * 3], gravity=[0, -9.81, 0])
        out = np.empty(2)
        assert ch.forward_dynamics(c, np.zeros(2), np.zeros(2), np.zeros(2), out, ch.make_workspace(c)) == 0
        s = ch.forward_dynamics.stats
        print(sum(s.cache_hits.values()), sum(s.cache_misses.values()))
    """)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))

    def run():
        res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
        return res.stdout.split()

    assert run() == ["0", "1"]        # compiled and saved
    assert run() == ["1", "0"]        # loaded from the cache
