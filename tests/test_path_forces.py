"""Path forces and path actuators: OpenSim's PathSpring (nmsim.skeleton.forces.PathForce)
and PathActuator (an Actuator of type ``path``), each along a path of its own fitted with
the muscles' paths, against OpenSim 4.6 run live: the tension law, the generalized forces
of an imported element (OpenSim's inverse dynamics with it on less off), forward runs whose
motion a spring changes, the force-sharing QP's and static optimization's share of the
torque, and the model file."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from nmsim.errors import ModelFileError
from nmsim.skeleton import forces as fe

osim = pytest.importorskip("opensim")

MODELS = Path(os.environ.get("NMSIM_OPENSIM_MODELS", "/work/shared/opensim/models"))
ARM26 = MODELS / "Arm26" / "arm26.osim"
GAIT_SPRING = MODELS / "Gait10dof18musc" / "subject01_metabolics_path_spring.osim"
GAIT_ACTUATOR = MODELS / "Gait10dof18musc" / "subject01_metabolics_path_actuator.osim"
#: arm26's added spring: over the front of the elbow, from the humerus to the forearm (SI).
BAND = {"stiffness": 5000.0, "dissipation": 0.05, "stretch": 0.9}


def _need(path):
    if not path.is_file():
        pytest.skip(f"{path} is not on this machine")


def _over_the_elbow(model, force):
    """Give ``force`` (a PathSpring or PathActuator) the band's path, from the humerus to the
    forearm over the front of the elbow, and add it to arm26's ``model``."""
    bodies = model.getBodySet()
    gp = force.updGeometryPath()
    gp.appendNewPathPoint("on_humerus", bodies.get("r_humerus"), osim.Vec3(0.03, -0.18, 0.0))
    gp.appendNewPathPoint("on_forearm", bodies.get("r_ulna_radius_hand"), osim.Vec3(0.03, -0.06, 0.0))
    model.addForce(force)


def _arm26_with_band(tmp_path, resting_length=None) -> Path:
    """arm26 with a PathSpring over the front of the elbow (a band from the humerus to the
    forearm; flexing the elbow shortens it: it flexes the elbow until slack), its resting
    length 90 % of its length in the default pose unless given, written as a new .osim."""
    osim.Logger.setLevelString("error")
    model = osim.Model(str(ARM26))
    ps = osim.PathSpring()
    ps.setName("elbow_band")
    ps.setStiffness(BAND["stiffness"])
    ps.setDissipation(BAND["dissipation"])
    ps.setRestingLength(0.1)
    _over_the_elbow(model, ps)
    state = model.initSystem()
    model.realizePosition(state)
    ps = osim.PathSpring.safeDownCast(model.getForceSet().get("elbow_band"))
    ps.setRestingLength(BAND["stretch"] * ps.getLength(state) if resting_length is None else resting_length)
    out = tmp_path / "arm26_band.osim"
    model.printToXML(str(out))
    return out


def _arm26_with_path_actuator(tmp_path) -> Path:
    """arm26 with a PathActuator along the band's path (optimal force 40 N, controls in
    [-1, 1]), written as a new .osim."""
    osim.Logger.setLevelString("error")
    model = osim.Model(str(ARM26))
    pa = osim.PathActuator()
    pa.setName("elbow_assist")
    pa.setOptimalForce(40.0)
    pa.setMinControl(-1.0)
    pa.setMaxControl(1.0)
    _over_the_elbow(model, pa)
    model.finalizeConnections()
    out = tmp_path / "arm26_assist.osim"
    model.printToXML(str(out))
    return out


def _opensim_actuator_columns(path, name, m, qs, tension=30.0):
    """OpenSim's generalized forces (in ``m``'s coordinates) per newton of the actuator
    ``name`` at the postures ``qs`` (at rest): :func:`_opensim_element_forces` with its force
    overridden to ``tension``, over ``tension``."""
    return _opensim_element_forces(path, name, m, qs, np.zeros_like(qs), tension) / tension


def _uindex(model, state, names):
    """Each coordinate's index in OpenSim's generalized speeds (its mobility order)."""
    cs, out = model.getCoordinateSet(), []
    for n in names:
        state.setU(osim.Vector(state.getNU(), 0.0))
        cs.get(n).setSpeedValue(state, 1.0)
        out.append(int(np.flatnonzero([state.getU().get(i) for i in range(state.getNU())])[0]))
    state.setU(osim.Vector(state.getNU(), 0.0))
    return out


def _opensim_element_forces(path, name, m, qs, qds, tension=None):
    """OpenSim's generalized forces (in ``m``'s coordinates) of the force ``name`` alone at
    the states ``qs``, ``qds``: its inverse dynamics at zero acceleration with every other
    force off, less that with all off; an actuator's force overridden to ``tension`` (N)."""
    runs = []
    for on in (True, False):
        model = osim.Model(str(path))
        fs = model.getForceSet()
        for k in range(fs.getSize()):
            fs.get(k).set_appliesForce(on and fs.get(k).getName() == name)
        s = model.initSystem()
        if on and tension is not None:
            act = osim.ScalarActuator.safeDownCast(model.getForceSet().get(name))
            act.overrideActuation(s, True)
            act.setOverrideActuation(s, tension)
        runs.append((model, s))
    idx = _uindex(*runs[0], m.coordinate_names)
    out = []
    for q, qd in zip(qs, qds):
        taus = []
        for model, s in runs:
            cs = model.getCoordinateSet()
            for n, v in m.full_coordinates(q).items():
                cs.get(n).setValue(s, float(v), False)
            for n, v in zip(m.coordinate_names, qd):
                cs.get(n).setSpeedValue(s, float(v))
            model.realizeVelocity(s)
            tau = osim.InverseDynamicsSolver(model).solve(s, osim.Vector(s.getNU(), 0.0))
            taus.append(np.array([tau.get(i) for i in range(tau.size())]))
        out.append((taus[1] - taus[0])[idx])
    return np.array(out)


def _agree_where_crossed(m, got, ref, crossed, floor, share=0.03):
    """nmsim's generalized forces ``got`` and OpenSim's ``ref`` (states x coordinates): on each
    coordinate of ``crossed`` (indices) OpenSim's peak is above ``floor`` and they agree within
    ``share`` of it; elsewhere nmsim's are zero and OpenSim's below 1e-9."""
    for j in range(m.n_coordinates):
        if j in crossed:
            peak = np.abs(ref[:, j]).max()
            assert peak > floor and np.abs(got[:, j] - ref[:, j]).max() <= share * peak, m.coordinate_names[j]
        else:
            assert np.all(got[:, j] == 0.0) and np.abs(ref[:, j]).max() < 1e-9, m.coordinate_names[j]


def _random_states(m, n, seed):
    rng = np.random.default_rng(seed)
    lo, hi = m.path_box[:, 0], m.path_box[:, 1]
    qs = np.tile(np.asarray(m.q_rest, float), (n, 1))
    for j in range(m.n_coordinates):
        if np.isfinite(lo[j]):
            qs[:, j] = rng.uniform(lo[j], hi[j], n)
    return qs, rng.normal(scale=2.0, size=(n, m.n_coordinates))


def test_path_spring_tension_is_opensims(tmp_path):
    """``path_spring_tension`` from OpenSim's own length and lengthening speed is OpenSim's
    ``getTension`` to 1e-12 relative at 200 random states, stretched (the resting length
    below the path) and slack (above it: no tension), shortening faster than 1/c included
    (OpenSim does not clamp: the spring pushes)."""
    _need(ARM26)
    for rest, slack in ((None, False), (0.5, True)):
        path = _arm26_with_band(tmp_path, rest)
        model = osim.Model(str(path))
        state = model.initSystem()
        ps = osim.PathSpring.safeDownCast(model.getForceSet().get("elbow_band"))
        cs = model.getCoordinateSet()
        rng = np.random.default_rng(8)
        tensions = []
        for k in range(100):
            cs.get("r_elbow_flex").setValue(state, rng.uniform(0.0, 2.2), False)
            cs.get("r_shoulder_elev").setValue(state, rng.uniform(-1.0, 2.0), False)
            cs.get("r_elbow_flex").setSpeedValue(state, rng.normal(scale=10.0) if k % 10 else 800.0)   # flexing fast: shortening
            model.realizeVelocity(state)
            ref = ps.getTension(state)
            got = fe.path_spring_tension(ps.getLength(state), ps.getLengtheningSpeed(state), BAND["stiffness"],
                                         ps.getRestingLength(), BAND["dissipation"])
            assert got == pytest.approx(ref, rel=1e-12, abs=1e-12)
            tensions.append(ref)
        tensions = np.array(tensions)
        if slack:
            assert np.all(tensions == 0.0)
        else:
            assert tensions.max() > 10.0 and tensions.min() < 0.0     # the pushes at fast shortening


@pytest.fixture(scope="module")
def band(tmp_path_factory):
    from nmsim.io.osim_import import import_osim
    from nmsim.models.loader import model_from_dict

    _need(ARM26)
    path = _arm26_with_band(tmp_path_factory.mktemp("band"))
    d = import_osim(path)
    return path, d, model_from_dict(d)


def test_imported_path_spring_gives_opensims_generalized_forces(band):
    """arm26 with the band, imported: the spring is a ``path_spring`` force with OpenSim's
    parameters and a fitted path over the elbow, and its generalized forces at 40 random
    states (speeds too) are OpenSim's (its inverse dynamics with the spring on less off) to
    1 % of their peak; on the shoulder, which it does not cross, they are zero."""
    path, d, m = band
    [f] = [f for f in d["forces"] if f["type"] == "path_spring"]
    assert f["name"] == "elbow_band" and f["stiffness"] == BAND["stiffness"]
    assert f["path"]["coordinates"] == ["r_elbow_flex"]
    assert [p.name for p in m.path_forces] == ["elbow_band"] and not m.forces
    qs, qds = _random_states(m, 40, 2)
    ref = _opensim_element_forces(path, "elbow_band", m, qs, qds)
    got = np.array([m.generalized_forces(q, qd) for q, qd in zip(qs, qds)])
    e = m.coordinate_names.index("r_elbow_flex")
    assert np.abs(ref[:, e]).max() > 1.0                    # it pulls
    assert np.abs(got[:, e] - ref[:, e]).max() <= 0.01 * np.abs(ref[:, e]).max(), (got[:, e], ref[:, e])
    assert np.all(got[:, 1 - e] == 0.0) and np.abs(ref[:, 1 - e]).max() < 1e-9


def test_forward_run_with_a_path_spring_against_opensim(band):
    """A 0.2-s forward run of arm26 with the band at excitation 0.05: what the band changes
    (the run with it less the run without) is OpenSim's Manager's to 5 % + 0.5 mrad on each
    coordinate and large (> 20 mrad), and the run ends within the issue's 0.01 rad of
    OpenSim's."""
    import nmsim
    from oracles.opensim_forward import opensim_forward

    path, _, m = band
    ref_with, _, _ = opensim_forward(path, 0.05, 0.2)
    ref_bare, _, _ = opensim_forward(ARM26, 0.05, 0.2)
    end = nmsim.forward(m, excitation=0.05, duration=0.2).q.isel(time=-1).values
    bare = nmsim.forward(m.replace(forces=None), excitation=0.05, duration=0.2).q.isel(time=-1).values
    for k, n in enumerate(m.coordinate_names):
        change, ref_change = float(end[k] - bare[k]), ref_with[n] - ref_bare[n]
        assert abs(change - ref_change) <= 0.05 * abs(ref_change) + 5e-4, (n, change, ref_change)
        assert abs(float(end[k]) - ref_with[n]) <= 0.01, n
    assert max(abs(ref_with[n] - ref_bare[n]) for n in m.coordinate_names) > 20e-3


def test_static_optimization_and_the_closed_loop_take_the_path_spring(band, tmp_path):
    """SO's torque_des is inverse dynamics less the spring's generalized forces at each
    frame (computed apart in Python), and a closed-loop track's desired torque likewise:
    the kernel's controllers know the spring as they know the coordinate elements."""
    import nmsim

    _, _, m = band
    t = np.linspace(0.0, 1.0, 101)
    q = np.stack([0.3 + 0.2 * np.sin(2 * t), 0.05 + 0.3 * t ** 2], axis=1)   # the band stretched throughout
    motion = tmp_path / "motion.csv"
    np.savetxt(motion, np.column_stack([t, q]), delimiter=",", comments="",
               header="time," + ",".join(m.coordinate_names))
    ds = nmsim.static_optimization(m, motion, cutoff_hz=None)
    qv, qdv = ds.q.values, ds.qdot.values
    spring = np.array([m.generalized_forces(a, b) for a, b in zip(qv, qdv)])
    assert np.abs(spring).max() > 1.0
    ref = np.array([m.inverse_dynamics(a, b, c) for a, b, c in zip(qv, qdv, ds.qddot.values)]) - spring
    np.testing.assert_allclose(ds.torque_des.values, ref, rtol=1e-9, atol=1e-9)
    bare = nmsim.static_optimization(m.replace(forces=None), motion, cutoff_hz=None)
    assert np.abs(bare.torque_des.values - ds.torque_des.values).max() > 1.0
    # the closed loop: at each tick the QP's muscle forces give the outer loop's torque less the band's
    tr = nmsim.track(m, motion)
    ok = tr.qp_status.values == 0
    assert ok.mean() > 0.9
    band = np.array([m.generalized_forces(a, b) for a, b in zip(tr.q.values, tr.qdot.values)])
    share = np.einsum("tjm,tm->tj", tr.moment_arm.values, tr.force_des.values)
    assert np.abs(band[ok]).max() > 1.0
    np.testing.assert_allclose(share[ok] + band[ok], tr.torque_des.values[ok], rtol=1e-7, atol=1e-7)


def test_gait10dof18musc_path_spring_file_against_opensim():
    """OpenSim's ``subject01_metabolics_path_spring.osim`` (its BiarticularSpringDamper on
    the right gastrocnemius's path) imports with the default sampler; the spring's
    generalized forces at 30 random states are OpenSim's to 3 % of their peak on the knee
    and the ankle (its path has the gastrocnemius's ConditionalPathPoint, whose step the
    polynomial smooths), zero elsewhere; a 0.1-s forward run from the default pose (the
    pelvis falling) at excitation 0.3 ends within 0.01 rad or m of OpenSim's Manager on
    every coordinate and 2 % of Fmax on every tendon force."""
    from nmsim.io.osim_import import import_osim
    from nmsim.models.loader import model_from_dict
    from oracles.opensim_forward import forward_errors

    _need(GAIT_SPRING)
    m = model_from_dict(import_osim(GAIT_SPRING))
    assert [p.name for p in m.path_forces] == ["BiarticularSpringDamper"]
    qs, qds = _random_states(m, 30, 4)
    ref = _opensim_element_forces(GAIT_SPRING, "BiarticularSpringDamper", m, qs, qds)
    got = np.array([m.generalized_forces(q, qd) for q, qd in zip(qs, qds)])
    crossed = [m.coordinate_names.index(n) for n in ("knee_angle_r", "ankle_angle_r")]
    _agree_where_crossed(m, got, ref, crossed, floor=5.0)
    status, dq, dF = forward_errors(m, GAIT_SPRING, 0.3, 0.1)
    assert status == "completed" and max(dq) <= 0.01 and max(dF) <= 0.02, (dq, dF)


@pytest.fixture(scope="module")
def assist(tmp_path_factory):
    from nmsim.io.osim_import import import_osim
    from nmsim.models.loader import model_from_dict

    _need(ARM26)
    path = _arm26_with_path_actuator(tmp_path_factory.mktemp("assist"))
    return path, model_from_dict(import_osim(path))


def test_imported_path_actuator_gives_opensims_generalized_forces(assist):
    """arm26 with a PathActuator, imported: an actuator of type ``path`` with OpenSim's
    optimal force and control bounds, and its generalized forces per newton at 40 random
    postures are OpenSim's (inverse dynamics with its force overridden, less without) to
    1 % of their peak on the elbow, zero on the shoulder it does not cross."""
    from nmsim.skeleton.forces import actuator_generalized_forces

    path, m = assist
    [a] = m.actuators
    assert (a.type, a.optimal_force, a.min_control, a.max_control) == ("path", 40.0, -1.0, 1.0)
    qs, _ = _random_states(m, 40, 6)
    ref = _opensim_actuator_columns(path, "elbow_assist", m, qs)
    got = actuator_generalized_forces(m, qs, np.ones((len(qs), 1)))[:, 0, :]
    e = m.coordinate_names.index("r_elbow_flex")
    peak = np.abs(ref[:, e]).max()
    assert peak > 0.01 and np.abs(got[:, e] - ref[:, e]).max() <= 0.01 * peak, (got[:, e], ref[:, e])
    assert np.all(got[:, 1 - e] == 0.0) and np.abs(ref[:, 1 - e]).max() < 1e-12


def test_the_qp_shares_the_torque_with_a_path_actuator(assist, tmp_path):
    """Static optimization and a closed-loop track of arm26 with the PathActuator: at each
    frame and tick the muscles' ``R F`` and the actuator's ``G u`` (its columns computed apart,
    by ``actuator_generalized_forces``) give the torque asked for, the actuator carries some
    of it, and its force stays within its control bounds times its optimal force."""
    import nmsim
    from nmsim.skeleton.forces import actuator_generalized_forces

    _, m = assist
    t = np.linspace(0.0, 1.0, 101)
    q = np.stack([0.3 + 0.2 * np.sin(2 * t), 0.05 + 0.3 * t ** 2], axis=1)
    motion = tmp_path / "motion.csv"
    np.savetxt(motion, np.column_stack([t, q]), delimiter=",", comments="",
               header="time," + ",".join(m.coordinate_names))
    so = nmsim.static_optimization(m, motion, cutoff_hz=None)
    tr = nmsim.track(m, motion)
    for ds, muscles in ((so, so.force.values), (tr, tr.force_des.values)):
        ok = ds.qp_status.values == 0
        assert ok.mean() > 0.9
        f = ds.actuator_force.sel(actuator="elbow_assist").values
        assert np.abs(f[ok]).max() > 1e-3 and np.all(np.abs(f) <= 40.0 + 1e-9)
        g = actuator_generalized_forces(m, ds.q.values, ds.actuator_force.values).sum(axis=1)
        total = np.einsum("tjm,tm->tj", ds.moment_arm.values, muscles) + g
        np.testing.assert_allclose(total[ok], ds.torque_des.values[ok], rtol=1e-7, atol=1e-7)


def test_gait10dof18musc_path_actuator_file_against_opensim():
    """OpenSim's ``subject01_metabolics_path_actuator.osim`` (its PlantarFlexAssist, a
    PathActuator from the shank to the heel) imports with the default sampler; its
    generalized forces per newton at 30 random postures are OpenSim's to 3 % of their peak
    on the coordinates it crosses, zero elsewhere; a 0.1-s forward run (the actuator's
    control 0, as OpenSim's without a controller for it) ends within 0.01 rad or m of
    OpenSim's Manager and 2 % of Fmax on every tendon force."""
    from nmsim.io.osim_import import import_osim
    from nmsim.models.loader import model_from_dict
    from nmsim.skeleton.forces import actuator_generalized_forces
    from oracles.opensim_forward import forward_errors

    _need(GAIT_ACTUATOR)
    m = model_from_dict(import_osim(GAIT_ACTUATOR))
    [a] = m.actuators
    assert a.type == "path" and a.name == "PlantarFlexAssist"
    crossed = [m.coordinate_names.index(c) for c in a.path.coordinates]
    qs, _ = _random_states(m, 30, 7)
    ref = _opensim_actuator_columns(GAIT_ACTUATOR, "PlantarFlexAssist", m, qs)
    got = actuator_generalized_forces(m, qs, np.ones((len(qs), 1)))[:, 0, :]
    _agree_where_crossed(m, got, ref, crossed, floor=0.01)
    status, dq, dF = forward_errors(m, GAIT_ACTUATOR, 0.3, 0.1)
    assert status == "completed" and max(dq) <= 0.01 and max(dF) <= 0.02, (dq, dF)


def test_model_file_round_trip_and_checks():
    """A path spring is written as ``[[forces]]`` with a ``[forces.path]`` table and read back
    the same (its generalized forces equal), a path actuator as ``[[actuators]]`` with an
    ``[actuators.path]``; a path over an unknown coordinate, a negative stiffness or a
    missing path is one line naming it."""
    import nmsim
    from nmsim.models.loader import model_from_dict, model_from_text, model_to_dict, model_to_toml
    from nmsim.models.schema import _FORCE_TYPES

    assert _FORCE_TYPES == fe.FORCE_TYPES + fe.PATH_FORCE_TYPES
    d = model_to_dict(nmsim.load_model("arm26"))
    good = {"name": "band", "type": "path_spring", "stiffness": 500.0, "resting_length": 0.05,
            "dissipation": 0.1, "path": {"type": "polynomial", "coordinates": ["r_elbow_flex"],
                                         "exponents": [[0], [1]], "coefficients": [0.12, -0.02]}}
    m = model_from_dict({**d, "forces": [good]})
    q, qd = np.array([0.2, 1.0]), np.array([0.0, 0.5])
    # l = 0.12 - 0.02 q = 0.1, dl/dt = -0.02 qd = -0.01, T = 500 (0.1 - 0.05)(1 - 0.001), tau = R T, R = 0.02
    assert m.generalized_forces(q, qd) == pytest.approx([0.0, 0.02 * 500 * 0.05 * (1 - 0.001)], rel=1e-12)
    text = model_to_toml(m)
    assert "[forces.path]" in text
    back = model_from_text(text)
    assert back.generalized_forces(q, qd) == pytest.approx(m.generalized_forces(q, qd), rel=1e-15)
    act = {"name": "assist", "type": "path", "optimal_force": 20.0, "min_control": -1.0, "max_control": 1.0,
           "path": good["path"]}
    ma = model_from_dict({**d, "actuators": [act]})
    assert "[actuators.path]" in model_to_toml(ma)
    again = model_from_text(model_to_toml(ma))
    [a] = again.actuators
    assert a.type == "path" and list(a.path.coefficients) == [0.12, -0.02] and again.path_row("assist") == 0
    with pytest.raises(ModelFileError, match="needs its path"):
        model_from_dict({**d, "actuators": [{k: v for k, v in act.items() if k != "path"}]})
    for bad, words in (({"path": {**good["path"], "coordinates": ["elbow"]}},
                        r"forces\[0\].path.coordinates\[0\]: no joint named 'elbow'"),
                       ({"stiffness": -1.0}, "stiffness"),
                       ({"path": None}, "path")):
        with pytest.raises(ModelFileError, match=words):
            model_from_dict({**d, "forces": [{**good, **bad}]})
