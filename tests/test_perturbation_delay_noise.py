"""Issue 21, in the kernel: perturbations the controller does not know, feedback delays
and seeded noise. Each is checked against what it must be, rebuilt from the record with
independent code: the outer loop's torque from the model's inverse dynamics (pinocchio-
checked) at the delayed, noisy state; the force loop's excitation from the inner-loop
law at the delayed force; the field's velocity and force from pinocchio's Jacobian."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

import nmsim
from nmsim.control.trajectory import ReachingTrajectory
from nmsim.errors import OptionTypeError, OptionValueError
from nmsim.simulation.noise import normal_samples, standard_normal
from nmsim.simulation.perturbation import CoordinateTorque, ForceField, PointForce

try:
    import pinocchio as pin
except ImportError:   # pragma: no cover
    pin = None

HAND = "r_ulna_radius_hand"
PT = (0.0, -0.24, 0.0)
#: arm26's motion in these tests: a reach of both joints and back
ARM_MOTION = ReachingTrajectory((0.5, 1.5), (0.8, 1.1), move_time=0.15, hold_time=0.05)
VARS = ("q", "qdot", "activation", "excitation", "force", "force_des", "torque_des", "fiber_length_norm")


def _same(a, b):
    for v in VARS:
        assert np.array_equal(a[v].values, b[v].values, equal_nan=True), v


@pytest.mark.parametrize("model,criterion", [("rengifo2010", 27), ("arm26", "activation-squared")])
def test_zero_delay_noise_and_field_are_bit_identical(model, criterion):
    kw = dict(criterion=criterion, duration=0.3)
    if model == "arm26":
        kw["trajectory"] = ARM_MOTION
    plain = nmsim.simulate(model, **kw)
    m = nmsim.load_model(model)
    frame = m.frame_names[-1]
    zero = nmsim.simulate(model, **kw, sensory_delay=0.0, force_delay=0.0, motor_noise=0.0, sensory_noise_q=0.0,
                          sensory_noise_qdot=0.0, seed=7,
                          perturbation=[ForceField(frame, [[0.0, 0.0], [0.0, 0.0]]),
                                        CoordinateTorque(m.coordinate_names[0], 0.0),
                                        PointForce(frame, (0.0, 0.0, 0.0))])
    _same(plain, zero)
    assert plain.attrs["settings"] != zero.attrs["settings"]    # the zero perturbations are recorded
    assert "perturbation" not in plain.attrs["settings"]


def test_torque_pulse_acts_in_its_window_and_the_controller_does_not_know_it():
    kw = dict(criterion=27, duration=0.4)
    plain = nmsim.simulate("arm26", trajectory=ARM_MOTION, **kw)
    pulse = nmsim.simulate("arm26", trajectory=ARM_MOTION, **kw, perturbation=CoordinateTorque("r_elbow_flex", 1.5, t_start=0.1,
                                                                       duration=0.05))
    t = plain.time.values
    before = t <= 0.1 + 1e-12           # the tick at 0.1 s is computed before the pulse acts
    for v in VARS:
        assert np.array_equal(plain[v].values[before], pulse[v].values[before], equal_nan=True), v
    dq = np.abs(pulse.q.values - plain.q.values)[:, 1]
    assert dq[t > 0.12].max() > 1e-3          # the elbow is pushed (rad)
    # the controller meets it through the state only: at the ticks of the pulse its torque is the
    # computed torque (17) at the recorded state, with no term for the pulse
    m = nmsim.load_model("arm26")
    kp, kd = 400.0, 80.0
    for k in np.flatnonzero((t > 0.1) & (t < 0.15))[::10]:
        q, qd = pulse.q.values[k], pulse.qdot.values[k]
        _, _, qdd_des = _desired(pulse, k)
        eta = qdd_des + kp * (pulse.q_des.values[k] - q) + kd * (pulse.qdot_des.values[k] - qd)
        np.testing.assert_allclose(pulse.torque_des.values[k], m.inverse_dynamics(q, qd, eta), rtol=1e-9, atol=1e-9)


def _desired(ds, k):
    """(q_des, qd_des, qdd_des) of ARM_MOTION at tick k of ``ds``."""
    return [v[0] for v in ARM_MOTION.evaluate(np.array([ds.time.values[k]]))]


def test_point_force_pulse_is_the_wrench_of_the_model():
    """A 10 N pulse at the hand for one control step: the velocity jump over the step is
    M^-1 J^T F h to first order (the wrench's virtual work, Model.wrench_forces)."""
    kw = dict(criterion=27, duration=0.2, substeps=5)
    F = np.array([10.0, -5.0, 0.0])
    plain = nmsim.simulate("arm26", trajectory=ARM_MOTION, **kw)
    hit = nmsim.simulate("arm26", trajectory=ARM_MOTION, **kw, perturbation=PointForce(HAND, F, point=PT, t_start=0.1, duration=0.001))
    m = nmsim.load_model("arm26")
    k = int(np.argmin(np.abs(plain.time.values - 0.1)))
    q = plain.q.values[k]
    dqd = hit.qdot.values[k + 1] - plain.qdot.values[k + 1]
    expect = np.linalg.solve(m.mass_matrix(q), m.wrench_forces(q, HAND, PT, F)) * 1e-3
    np.testing.assert_allclose(dqd, expect, rtol=0.05)


@pytest.mark.skipif(pin is None, reason="pinocchio is not installed")
def test_field_velocity_and_force_against_pinocchio():
    """The kernel's field: F = B v with v = J qd, tau = J^T F; J from pinocchio's frame
    Jacobian of arm26 built from its joint axes and origins."""
    from nmsim.simulation.data import pack_model
    from nmsim.simulation.perturbation import pack_perturbations, perturbation_forces, perturbation_work_size
    from nmsim.skeleton.reduction import make_reduction_workspace

    m = nmsim.load_model("arm26")
    pm = pin.Model()
    parent = 0
    for j in m.joints:
        axis = np.asarray(j.axis, dtype=float)
        parent = pm.addJoint(parent, pin.JointModelRevoluteUnaligned(axis / np.linalg.norm(axis)),
                             pin.SE3(np.eye(3), np.asarray(j.origin, dtype=float)), j.name)
    fid = pm.addFrame(pin.Frame("hand", parent, 0, pin.SE3(np.eye(3), np.array(PT)), pin.FrameType.OP_FRAME))
    data = pm.createData()
    B = np.array([[0.3, 13.0, 0.1], [-13.0, 0.2, 0.0], [0.5, 0.0, 1.0]])
    table = pack_perturbations(m, (ForceField(HAND, B, point=PT),))
    pk = pack_model(m)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform([-0.5, 0.1], [1.5, 2.0])
        qd = rng.normal(size=2) * 2.0
        pin.forwardKinematics(pm, data, q)
        pin.updateFramePlacements(pm, data)
        np.testing.assert_allclose(m.point_position(q, HAND, PT), data.oMf[fid].translation, atol=1e-12)
        J = pin.computeFrameJacobian(pm, data, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
        np.testing.assert_allclose(m.point_jacobian(q, HAND, PT), J, atol=1e-12)
        out = np.zeros(2)
        assert perturbation_forces(pk.tree, pk.red, table, 0.0, q, qd, out, np.zeros(perturbation_work_size(2)),
                                   make_reduction_workspace(m.tree)) == 0
        np.testing.assert_allclose(out, J.T @ (B @ (J @ qd)), rtol=1e-12, atol=1e-12)


def test_field_is_off_outside_its_window():
    from nmsim.simulation.data import pack_model
    from nmsim.simulation.perturbation import pack_perturbations, perturbation_forces, perturbation_work_size
    from nmsim.skeleton.reduction import make_reduction_workspace

    m = nmsim.load_model("arm26")
    pk = pack_model(m)
    table = pack_perturbations(m, (ForceField(HAND, [[0, 13], [-13, 0]], point=PT, t_start=0.2, duration=0.1),))
    out = np.ones(2)
    for t, on in ((0.1999, False), (0.2, True), (0.2999, True), (0.3001, False)):
        perturbation_forces(pk.tree, pk.red, table, t, np.array([0.3, 1.0]), np.array([1.0, -1.0]), out,
                            np.zeros(perturbation_work_size(2)), make_reduction_workspace(m.tree))
        assert (np.abs(out).max() > 0) == on, t


def test_sensory_delay_and_noise_feed_the_outer_loop_the_old_noisy_state():
    """torque_des at tick k is (17) at q, qdot of tick k - d plus the seeded noise: rebuilt
    from the record with the model's inverse dynamics and the noise's own generator."""
    d, sq, sqd, seed = 20, 2e-3, 1e-2, 11
    ds = nmsim.simulate("arm26", trajectory=ARM_MOTION, criterion=27, duration=0.3, sensory_delay=d * 1e-3, sensory_noise_q=sq,
                        sensory_noise_qdot=sqd, seed=seed)
    assert ds.attrs["run_status"] == "completed"
    m = nmsim.load_model("arm26")
    n, nm = 2, m.n_muscles
    for k in (0, 5, 19, 20, 21, 150, 300):
        src = max(k - d, 0)
        q = ds.q.values[src] + sq * np.array([standard_normal(seed, k * (2 * n + nm) + j) for j in range(n)])
        qd = ds.qdot.values[src] + sqd * np.array([standard_normal(seed, k * (2 * n + nm) + n + j) for j in range(n)])
        _, _, qdd_des = _desired(ds, k)
        eta = qdd_des + 400.0 * (ds.q_des.values[k] - q) + 80.0 * (ds.qdot_des.values[k] - qd)
        np.testing.assert_allclose(ds.torque_des.values[k], m.inverse_dynamics(q, qd, eta), rtol=1e-9, atol=1e-9)


def _inner_loop_excitation(m, ds, k, force, settings_kf=10.0):
    """The inner loop's excitation at tick k for the tendon forces ``force`` (N), from the
    recorded state (inverse-activation mode, the default)."""
    from nmsim.control.inner_loop import INNER_MODE_CODES, excitation
    from nmsim.muscle.families.dispatch import FAMILY_CODES
    from nmsim.simulation.data import pack_model

    pk = pack_model(m)
    R = ds.moment_arm.values if ds.moment_arm.ndim == 2 else ds.moment_arm.values[k]
    lmt_dot = -R.T @ ds.qdot.values[k]
    u = np.empty(m.n_muscles)
    for i in range(m.n_muscles):
        u[i] = excitation(INNER_MODE_CODES["inverse-activation"], FAMILY_CODES.index(m.muscles[i].family),
                          ds.force_des.values[k, i], force[i], ds.fiber_length_norm.values[k, i],
                          ds.lmt.values[k, i], lmt_dot[i], ds.activation.values[k, i], settings_kf, 1e-3,
                          pk.mus[i])[0]
    return u


def test_force_delay_feeds_the_force_loop_the_old_force():
    d = 15
    ds = nmsim.simulate("arm26", trajectory=ARM_MOTION, criterion=27, duration=0.2, force_delay=d * 1e-3)
    m = nmsim.load_model("arm26")
    for k in (3, 15, 16, 120):
        u = _inner_loop_excitation(m, ds, k, ds.force.values[max(k - d, 0)])
        np.testing.assert_allclose(ds.excitation.values[k], u, rtol=1e-12, atol=1e-12)
    undelayed = _inner_loop_excitation(m, ds, 120, ds.force.values[120])
    assert np.abs(undelayed - ds.excitation.values[120]).max() > 1e-6


def test_motor_noise_is_signal_dependent_and_seeded():
    k_noise, seed = 0.2, 5
    ds = nmsim.simulate("arm26", trajectory=ARM_MOTION, criterion=27, duration=0.2, motor_noise=k_noise, seed=seed)
    m = nmsim.load_model("arm26")
    n, nm = 2, m.n_muscles
    for k in (0, 1, 77, 200):
        u = _inner_loop_excitation(m, ds, k, ds.force.values[k])
        xi = np.array([standard_normal(seed, k * (2 * n + nm) + 2 * n + i) for i in range(nm)])
        np.testing.assert_allclose(ds.excitation.values[k], np.clip(u * (1 + k_noise * xi), 0, 1), rtol=1e-12,
                                   atol=1e-14)
    again = nmsim.simulate("arm26", trajectory=ARM_MOTION, criterion=27, duration=0.2, motor_noise=k_noise, seed=seed)
    other = nmsim.simulate("arm26", trajectory=ARM_MOTION, criterion=27, duration=0.2, motor_noise=k_noise, seed=seed + 1)
    _same(ds, again)
    assert np.abs(ds.q.values - other.q.values).max() > 1e-6


def test_clipped_noisy_excitations_are_flagged_and_said():
    """At k = 1 the noisy excitation u (1 + k xi) leaves [0, 1] often: exactly the ticks
    where some recorded excitation sits at 0 or 1 carry FLAG_NOISE_CLIPPED, and the run's
    warnings count them; without noise no tick does."""
    from nmsim.codes import FLAG_NOISE_CLIPPED

    ds = nmsim.simulate("arm26", trajectory=ARM_MOTION, criterion=27, duration=0.2, motor_noise=1.0, seed=3)
    u = ds.excitation.values
    at_bound = np.any((u == 0.0) | (u == 1.0), axis=1)
    flagged = (ds.step_flags.values & FLAG_NOISE_CLIPPED) != 0
    assert at_bound.sum() > 20
    np.testing.assert_array_equal(flagged, at_bound)
    warned = json.loads(ds.attrs["run_warnings"])
    assert any(w.startswith("noise_clipped: ") and f"on {int(flagged.sum())} of" in w for w in warned), warned
    clean = nmsim.simulate("arm26", trajectory=ARM_MOTION, criterion=27, duration=0.2)
    assert not np.any(clean.step_flags.values & FLAG_NOISE_CLIPPED)


def test_batch_varies_seeds_and_reproduces_single_runs():
    runs = [{"seed": s, "motor_noise": 0.2} for s in (1, 2, 1)] + [{"sensory_delay": 0.01}]
    b = nmsim.simulate_batch(runs, model="arm26", trajectory=ARM_MOTION, criterion=27, duration=0.2, workers=2)
    assert b.seed.values.tolist() == [1, 2, 1, 0]
    assert np.array_equal(b.q.values[0], b.q.values[2])
    assert not np.array_equal(b.q.values[0], b.q.values[1])
    single = nmsim.simulate("arm26", trajectory=ARM_MOTION, criterion=27, duration=0.2, motor_noise=0.2, seed=2)
    assert np.array_equal(b.q.values[1], single.q.values)
    delayed = nmsim.simulate("arm26", trajectory=ARM_MOTION, criterion=27, duration=0.2, sensory_delay=0.01)
    assert np.array_equal(b.q.values[3], delayed.q.values)


def test_the_generator_is_standard_normal_and_counter_based():
    x = np.empty(200_000)
    normal_samples(123, 0, x.size, x)
    assert stats.kstest(x, "norm").pvalue > 1e-3
    assert abs(np.corrcoef(x[:-1], x[1:])[0, 1]) < 0.01        # consecutive counters independent
    y = np.empty(1000)
    normal_samples(124, 0, y.size, y)                           # neighbouring seeds too
    assert abs(np.corrcoef(x[:1000], y)[0, 1]) < 0.1
    assert standard_normal(123, 5) == x[5]                      # a pure function of (seed, counter)


@pytest.mark.parametrize("kw,err", [
    (dict(sensory_delay=-0.01), OptionValueError), (dict(sensory_delay=0.0105), OptionValueError),
    (dict(force_delay=2.0), OptionValueError), (dict(motor_noise=1.5), OptionValueError),
    (dict(sensory_noise_q="a"), OptionTypeError), (dict(seed=-1), OptionValueError), (dict(seed=1.5), OptionValueError),
    (dict(perturbation=ForceField("nowhere", [[0, 1], [1, 0]])), OptionValueError),
    (dict(perturbation=CoordinateTorque("nope", 1.0)), OptionValueError),
    (dict(perturbation={"kind": "gust"}), OptionValueError),
    (dict(perturbation="field"), OptionTypeError),
])
def test_bad_options_say_what_is_wrong(kw, err):
    with pytest.raises(err):
        nmsim.simulate("arm26", trajectory=ARM_MOTION, criterion=27, duration=0.01, **kw)


def test_perturbation_dicts_and_recorded_force():
    ds = nmsim.simulate("arm26", trajectory=ARM_MOTION, criterion=27, duration=0.2,
                        perturbation={"kind": "field", "frame": HAND, "point": PT, "B": [[0, 13], [-13, 0]]})
    assert ds.perturbation_force.dims == ("time", "perturbation", "xyz")
    m = nmsim.load_model("arm26")
    k = 150
    v = m.point_jacobian(ds.q.values[k], HAND, PT) @ ds.qdot.values[k]
    np.testing.assert_allclose(ds.perturbation_force.values[k, 0, :2], [13 * v[1], -13 * v[0]], rtol=1e-12)
    assert '"force field"' in ds.attrs["settings"]


def test_a_sweep_varies_seeds_and_noise_like_any_parameter():
    """A sweep spec takes seed, motor_noise and the delays as run settings; a chunk's runs
    are simulate_batch's runs with those settings, bit for bit."""
    from nmsim import __version__
    from nmsim.sweep import spec_from_text
    from nmsim.sweep.execute import run_chunk

    spec = spec_from_text('model = "rengifo2010"\n[run]\ncriterion = 27\nduration = 0.2\nmotor_noise = 0.2\n'
                          '[parameters]\nseed = [1, 2, 3]\nsensory_delay = [0.0, 0.01]\n', "<test>")
    assert spec.n_runs == 6
    base = nmsim.load_model("rengifo2010")
    runs = [({"criterion": 27, "motor_noise": 0.2, "seed": s}, []) for s in (1, 2, 1)]
    payload = {"index": 0, "lo": 0, "model_source": base.source, "model_origin": base.path, "runs": runs,
               "common": {"duration": 0.2}, "summary_every": 1, "trace_every": 1, "variables": [],
               "max_windows": 2, "nmsim_version": __version__}
    res = run_chunk(payload)
    pe = res["metrics"]["peak_error"]
    assert np.array_equal(pe[0], pe[2]) and not np.array_equal(pe[0], pe[1])
    alone = nmsim.simulate_batch([{"criterion": 27, "motor_noise": 0.2, "seed": 2}], duration=0.2)
    err = np.abs(alone.q.values[0] - alone.q_des.values[0]).max(axis=0)
    np.testing.assert_array_equal(pe[1], err)
