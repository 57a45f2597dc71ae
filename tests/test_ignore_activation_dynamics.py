"""Millard muscles without activation dynamics (OpenSim's ``ignore_activation_dynamics``).

OpenSim 4.6's Millard2012EquilibriumMuscle then has no activation state: its activation is
the excitation clamped to [minimum_activation, 1]. (Its Thelen2003Muscle refuses the flag at
``initSystem``: "not currently implemented", and nmsim's import passes that reason on.)
Checked here against OpenSim run live: the activation it reports for controls inside and
outside the bounds, and forward runs under a step of the excitation against its Manager; and
in nmsim's own closed loop and reference integrator."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

osim = pytest.importorskip("opensim")

import nmsim  # noqa: E402
from nmsim.control.trajectory import ReachingTrajectory  # noqa: E402
from nmsim.io.osim_import import OsimImportError, import_osim  # noqa: E402
from nmsim.models.loader import model_from_dict, model_from_text, model_to_toml  # noqa: E402
from nmsim.skeleton.forces import Actuator  # noqa: E402
from test_rigid_tendon import _box  # noqa: E402

MODELS = Path("/work/shared/opensim/models")
FILES = {"tug": MODELS / "Tug_of_War/Tug_of_War_Millard.osim",
         "gait": MODELS / "Gait10dof18musc/gait10dof18musc.osim"}
#: The excitation: U0 until T_STEP, then U1 (a ramp of one 0.1-ms step), for T s; the
#: points of the piecewise-linear function both sides are given.
U0, U1, T_STEP, T = 0.05, 0.6, 0.03, 0.1
STEP_POINTS = ((0.0, U0), (T_STEP, U0), (T_STEP + 1e-4, U1), (1.0, U1))


def _flagged(src, tmp):
    """``src`` with every Millard muscle's ignore_activation_dynamics set, printed to ``tmp``."""
    if not src.is_file():
        pytest.skip(f"{src} is not on this machine")
    model = osim.Model(str(src))
    for i in range(model.getMuscles().getSize()):
        mu = osim.Millard2012EquilibriumMuscle.safeDownCast(model.getMuscles().get(i))
        if mu is not None:
            mu.set_ignore_activation_dynamics(True)
    out = tmp / f"{src.stem}_noactdyn.osim"
    model.finalizeFromProperties()
    model.printToXML(str(out))
    return out


@pytest.fixture(scope="module", params=sorted(FILES))
def case(request, tmp_path_factory):
    path = _flagged(FILES[request.param], tmp_path_factory.mktemp("noactdyn"))
    box = _box(path, 0.25) if request.param == "gait" else None
    return request.param, path, model_from_dict(import_osim(path, box=box, log=lambda s: None))


def _opensim_run(path, times):
    """OpenSim's Manager (accuracy 1e-8) from the default pose at rest, every muscle's control
    the step STEP_POINTS (a PiecewiseLinearFunction), the fibers equilibrated:
    q (rad or m), tendon forces (N) and activations at ``times``."""
    m = osim.Model(str(path))
    pc = osim.PrescribedController()
    mus = [m.getMuscles().get(i) for i in range(m.getMuscles().getSize())]
    for mu in mus:
        fn = osim.PiecewiseLinearFunction()
        for t, u in STEP_POINTS:
            fn.addPoint(t, u)
        pc.addActuator(mu)
        pc.prescribeControlForActuator(mu.getName(), fn)
    m.addController(pc)
    s = m.initSystem()
    s.setTime(0.0)
    m.equilibrateMuscles(s)
    mgr = osim.Manager(m)
    mgr.setIntegratorAccuracy(1e-8)
    mgr.initialize(s)
    cs = m.getCoordinateSet()
    Q, F, A = [], [], []
    for t in times:
        st = mgr.integrate(float(t)) if t > 0.0 else s
        m.realizeDynamics(st)
        Q.append([cs.get(k).getValue(st) for k in range(cs.getSize())])
        F.append([mu.getTendonForce(st) for mu in mus])
        A.append([mu.getActivation(st) for mu in mus])
    names = [cs.get(k).getName() for k in range(cs.getSize())]
    return names, np.array(Q), np.array(F), np.array(A)


def test_opensim_activation_is_the_clamped_excitation(tmp_path):
    """The law nmsim implements, read off OpenSim live: with the flag the muscle has no
    activation state and getActivation is the control clamped to [minimum_activation, 1]."""
    path = _flagged(FILES["tug"], tmp_path)
    for u in (-0.2, 0.003, 0.4, 1.5):
        m = osim.Model(str(path))
        pc = osim.PrescribedController()
        for i in range(m.getMuscles().getSize()):
            pc.addActuator(m.getMuscles().get(i))
            pc.prescribeControlForActuator(m.getMuscles().get(i).getName(), osim.Constant(u))
        m.addController(pc)
        s = m.initSystem()
        names = [m.getStateVariableNames().get(i) for i in range(m.getNumStateVariables())]
        assert not any(n.endswith("/activation") for n in names), names
        m.realizeDynamics(s)
        mu = osim.Millard2012EquilibriumMuscle.safeDownCast(m.getMuscles().get(0))
        assert mu.getActivation(s) == min(max(u, mu.get_minimum_activation()), 1.0)


def test_imports_round_trips_and_the_law(case):
    """Every Millard muscle imports with the switch on, the model file keeps it, and the
    family's activation laws are the clamp: the step from any activation over any time, its
    inverse, a zero rate (nmsim.muscle's dispatch, on the packed rows)."""
    from nmsim.muscle.families import dispatch as fam
    from nmsim.simulation.data import pack_model

    _, _, m = case
    assert all(mu.family == "millard2012" and mu.params["ignore_activation_dynamics"] == 1.0 for mu in m.muscles)
    back = model_from_text(model_to_toml(m))
    assert [mu.params["ignore_activation_dynamics"] for mu in back.muscles] == [1.0] * m.n_muscles
    pk = pack_model(m)
    for i in range(m.n_muscles):
        code, p = pk.family[i], pk.mus[i]
        amin = float(m.muscles[i].params["minimum_activation"])
        assert fam.activation_is_excitation(code, p)
        for u, a, h in ((0.4, 0.9, 1e-3), (-0.5, 0.3, 0.0), (1.7, 0.02, 10.0), (0.003, 0.5, 1e-4)):
            assert fam.activation_step(code, u, a, h, p) == min(max(u, amin), 1.0)
            assert fam.excitation_for_activation(code, u, a, h, p) == min(max(u, amin), 1.0)
            assert fam.activation_rate(code, u, a, p) == 0.0
    plain = pack_model(model_from_dict(import_osim(FILES[case[0]], box=None if case[0] == "tug" else
                                                   _box(FILES[case[0]], 0.25), log=lambda s: None)))
    assert not any(fam.activation_is_excitation(plain.family[i], plain.mus[i]) for i in range(m.n_muscles))


def test_forward_under_an_excitation_step_against_opensim(case):
    """A step of the excitation (0.05 to 0.6 at 30 ms) from the default pose: nmsim's
    activation is the clamped excitation at every saved step, as OpenSim's, and q and the
    tendon forces follow OpenSim's Manager over 0.1 s within 0.01 rad (or m) and 2 % of Fmax
    (the tolerances of the model-library runs). The comparison can fail: the same model with
    activation dynamics is at least twice as far from OpenSim's forces just after the step."""
    name, path, m = case
    times, values = np.array(STEP_POINTS).T

    def run(model):
        return nmsim.forward(model, excitation=np.repeat(values[:, None], model.n_muscles, 1),
                             excitation_time=times, duration=T, save_rate=200.0)

    ds = run(m)
    assert str(ds.attrs["run_status"]) == "completed"
    names, Q, F, A = _opensim_run(path, ds.time.values)
    amin = np.array([float(mu.params["minimum_activation"]) for mu in m.muscles])
    # each saved step's activation is the excitation of the 0.1-ms step before it, clamped
    # (the saved times are 5 ms apart, none inside the ramp)
    t = ds.time.values[1:, None]
    np.testing.assert_array_equal(ds.activation.values[1:], np.clip(np.where(t <= T_STEP + 1e-9, U0, U1), amin, 1.0))
    np.testing.assert_allclose(A[1:], ds.activation.values[1:], rtol=0, atol=1e-12)
    cols = [names.index(c) for c in m.coordinate_names]
    fo = np.asarray(m.fo, dtype=float)
    dq = np.abs(ds.q.values - Q[:, cols]).max()
    dF = (np.abs(ds.force.values - F) / fo).max()
    plain = run(m.replace(ignore_activation_dynamics=0.0))
    after = (ds.time.values > T_STEP) & (ds.time.values <= T_STEP + 0.02)
    dF_plain = (np.abs(plain.force.values - F) / fo)[after].max()
    print(f"\n{name}: max |q - q_OpenSim| {dq:.2e}, max |F - F_OpenSim| {100 * dF:.3f} % Fmax; "
          f"with activation dynamics {100 * dF_plain:.3f} % Fmax after the step")
    assert dq <= 0.01 and dF <= 0.02, (dq, dF)
    assert dF_plain > 2.0 * (np.abs(ds.force.values - F) / fo)[after].max()


def test_closed_loop_activation_follows_the_excitation(case):
    """A closed-loop reach (reserves on every coordinate, as tests/test_rigid_tendon.py's)
    of the flagged model (0.1 rad of the hips, knees and ankles in 0.5 s) completes, tracks
    within 0.01 rad (or m) and does not chatter, and each tick's activation is the last tick's
    excitation clamped: the inner loop asks for the wanted activation itself. The force-loop
    gain is kf = 100 1/s: without the activation's lag gait's loop oscillates at the tick rate
    at kf = 400 (the activation's change flips sign on 2 ticks of 3, tracking error 0.018
    rad), and at kf = 100 too on a reach in 0.3 s (10 % of ticks, 0.024 rad; measured), as
    docs/millard2012.md says."""
    name, _, m = case
    q0 = np.asarray(m.q_rest, dtype=float)
    crossed = np.any(np.abs(m.moment_arms(q0)) > 1e-9, axis=1)
    acts = [Actuator(f"reserve_{c}", c, optimal_force=1.0 if crossed[j] else 1000.0, type="coordinate")
            for j, c in enumerate(m.coordinate_names)]
    turn = crossed & (np.asarray(m.coordinate_units) == "rad")
    q1 = q0 + np.where(turn, 0.1, 0.0) if turn.any() else q0 + np.where(crossed, 0.005, 0.0)
    ds = nmsim.simulate(m.replace(actuators=acts), criterion="activation-squared",
                        trajectory=ReachingTrajectory(tuple(q0), tuple(q1), move_time=0.5, hold_time=0.3),
                        duration=0.8, kp=5000.0, kd=141.0, kf=100.0, envelope="reachable",
                        inner_loop="inverse-activation", substeps=2)
    assert str(ds.attrs["run_status"]) == "completed", ds.attrs["run_status"]
    err = float(np.abs(ds.q.values - ds.q_des.values).max())
    da = np.diff(ds.activation.values, axis=0)
    flips = float((da[1:] * da[:-1] < 0).mean())
    print(f"\n{name}: max tracking error {err:.2e}, sign flips of the activation's change on {100 * flips:.1f} % of ticks")
    assert err < 1e-2 and flips < 0.05, (err, flips)
    amin = np.array([float(mu.params["minimum_activation"]) for mu in m.muscles])
    np.testing.assert_array_equal(ds.activation.values[1:], np.clip(ds.excitation.values[:-1], amin, 1.0))


def test_split_step_converges_to_the_radau_oracle(case):
    """The split step against scipy's Radau (rtol 1e-10 per step), which holds the flagged
    activations at the clamped excitation (rate 0): 30 ms of gait's fall under an excitation
    step from U0 to U1 at 10 ms (every step from 10 ms on sees U1, at both steps), within
    1e-4 rad (or m) at dt = 25 µs, first order. (Tug_of_War's block does not move.)"""
    name, _, m = case
    if name == "tug":
        pytest.skip("Tug_of_War's block stays where it is: nothing to converge")

    def u(t):
        return np.full(m.n_muscles, U0 if t < 0.01 - 1e-9 else U1)

    ref = nmsim.forward(m, excitation=u, duration=0.03, integrator="radau")
    assert str(ref.attrs["run_status"]) == "completed"
    err = {}
    for dt in (1e-4, 2.5e-5):
        ds = nmsim.forward(m, excitation=u, duration=0.03, dt=dt)
        err[dt] = float(np.abs(ds.q.values[-1] - ref.q.values[-1]).max())
    print(f"\n{name}: split vs Radau {err}")
    assert err[2.5e-5] < 1e-4 and err[1e-4] / err[2.5e-5] > 3.0, err


def test_thelen_muscle_with_the_flag_is_refused(tmp_path):
    """OpenSim's Thelen2003Muscle refuses the flag itself; nmsim's importer says so in one line."""
    src = MODELS / "Tug_of_War/Tug_of_War.osim"
    if not src.is_file():
        pytest.skip(f"{src} is not on this machine")
    model = osim.Model(str(src))
    for i in range(model.getMuscles().getSize()):
        model.getMuscles().get(i).set_ignore_activation_dynamics(True)
    out = tmp_path / "tug_thelen_noactdyn.osim"
    model.printToXML(str(out))
    with pytest.raises(OsimImportError) as info:
        import_osim(out, log=lambda s: None)
    msg = str(info.value)
    assert "\n" not in msg and "ignore_activation_dynamics" in msg and "not currently implemented" in msg, msg
    assert msg.startswith(f"{out}: OpenSim cannot load it"), msg
