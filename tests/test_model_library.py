"""OpenSim's model library through nmsim's importer: the model file's skeleton (any joint,
coupled and locked coordinates) against OpenSim 4.6 run live.

Each file is imported with ``import_osim`` (paths fitted over a small box, to keep the
test fast: the path fits are another test's subject), loaded as a :class:`nmsim.Model`, and
its mass matrix and inverse dynamics in the independent coordinates compared with OpenSim's
``calcM`` and ``InverseDynamicsSolver`` (forces off, constraints off: the full-coordinate
quantities) projected through the coupler Jacobian, ``J^T M J`` and ``J^T tau``, at random
states within the coordinates' ranges. The dependent coordinates are compared with the
couplers' functions evaluated by OpenSim."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

osim = pytest.importorskip("opensim")

from nmsim.io.osim_import import import_osim  # noqa: E402
from nmsim.models.loader import model_from_dict, model_to_toml, model_from_text  # noqa: E402
from nmsim.skeleton import reduction as rd  # noqa: E402

MODELS = Path("/work/shared/opensim/models")
RTOL = 1e-9
#: Thelen-muscle files whose skeleton has joint types, couplers or locks beyond revolute joints,
#: the double pendulums (no muscles: two coordinate actuators), and Rajagopal2016 (80 Millard
#: muscles, 34 of them with a rigid tendon; walker knees, couplers, locked wrists, reserves).
FILES = ["Leg6Dof9Musc/leg6dof9musc.osim", "Leg39/leg39.osim", "Tug_of_War/Tug_of_War.osim",
         "Gait2354_Simbody/gait2354_simbody.osim", "Arm26/arm26.osim", "DoublePendulum/double_pendulum.osim",
         "Pendulum/double_pendulum.osim", "Rajagopal/Rajagopal2016.osim"]


def rel_err(got, ref):
    return float(np.max(np.abs(np.asarray(got) - ref)) / max(np.max(np.abs(ref)), 1e-300))


def _vec(v):
    return np.array([v.get(i) for i in range(v.size())])


def _small_box(path):
    """A box of +-0.05 (rad or m) around every independent coordinate's default: few path samples."""
    from nmsim.skeleton.opensim_tree import reduction_from_opensim

    m = osim.Model(str(path))
    cs = m.getCoordinateSet()
    return {n: (cs.get(n).getDefaultValue() - 0.05, cs.get(n).getDefaultValue() + 0.05)
            for n in reduction_from_opensim(m).coordinate_names}


@pytest.fixture(scope="module", params=FILES)
def imported(request):
    path = MODELS / request.param
    if not path.is_file():
        pytest.skip(f"{path} is not on this machine")
    box = _small_box(path)
    d = import_osim(path, box={k: v for k, v in box.items()}, degree=2)
    return path, model_from_dict(d)


class OpenSimDynamics:
    """calcM and the inverse dynamics of an OpenSim model with forces, constraints, locks and
    clamps off, by coordinate name."""

    def __init__(self, path):
        osim.Logger.setLevelString("error")
        model = osim.Model(str(path))
        for k in range(model.getForceSet().getSize()):
            model.getForceSet().get(k).set_appliesForce(False)
        for k in range(model.getConstraintSet().getSize()):
            model.getConstraintSet().get(k).set_isEnforced(False)
        cs = model.getCoordinateSet()
        for k in range(cs.getSize()):
            cs.get(k).set_clamped(False)
            cs.get(k).set_locked(False)
            cs.get(k).set_prescribed(False)
        self.state = model.initSystem()
        self.model = model
        self.names = [cs.get(k).getName() for k in range(cs.getSize())]
        s = self.state
        self.uindex = []
        for n in self.names:
            s.setU(osim.Vector(s.getNU(), 0.0))
            cs.get(n).setSpeedValue(s, 1.0)
            self.uindex.append(int(np.flatnonzero(_vec(s.getU()))[0]))
        s.setU(osim.Vector(s.getNU(), 0.0))

    def at(self, q, qd, qdd):
        """(M, tau) in OpenSim's coordinate order at full q, qd, qdd (dicts by name)."""
        s, cs = self.state, self.model.getCoordinateSet()
        for n in self.names:
            cs.get(n).setValue(s, float(q[n]), False)
            cs.get(n).setSpeedValue(s, float(qd[n]))
        self.model.realizeVelocity(s)
        Mo = osim.Matrix()
        self.model.getMatterSubsystem().calcM(s, Mo)
        Mo = np.array([[Mo.get(i, j) for j in range(Mo.ncol())] for i in range(Mo.nrow())])
        Mo = Mo[np.ix_(self.uindex, self.uindex)]
        udot = osim.Vector(s.getNU(), 0.0)
        for k, n in zip(self.uindex, self.names):
            udot.set(k, float(qdd[n]))
        tau = _vec(osim.InverseDynamicsSolver(self.model).solve(s, udot))[self.uindex]
        return Mo, tau


def test_mass_matrix_and_inverse_dynamics_against_opensim(imported):
    assert_dynamics_match(*imported)


#: The library's other files (docs/opensim.md's table), each imported here with a box of +-0.05
#: and degree-1 paths (the import's pipeline, not its fits: benchmarks/import_library.py times
#: and measures the full imports), so that a test covers every one of issue 18's 24 files.
OTHER_FILES = ["Arm26/arm26_with_bucket.osim", "Gait2392_Simbody/gait2392_thelen2003muscle.osim",
               "Gait2392_Simbody/gait2392_millard2012muscle.osim",
               "Gait2392_Simbody/subject01.osim", "Gait2392_Simbody/subject01_adjusted.osim",
               "Gait2392_Simbody/subject01_simbody_adjusted.osim", "Gait2354_Simbody/subject01_simbody.osim",
               "Hamner/FullBodyModel_Hamner2010_v2_0.osim", "Gait10dof18musc/subject01.osim",
               "Gait10dof18musc/subject01_metabolics.osim", "Rajagopal/RajagopalLaiUhlrich2023.osim"]


@pytest.mark.parametrize("rel", OTHER_FILES)
def test_every_other_library_file_imports_and_matches_opensim(rel):
    """Each imports whole (every muscle, its enabled actuators), and its mass matrix and inverse
    dynamics agree with OpenSim's as above."""
    path = MODELS / rel
    if not path.is_file():
        pytest.skip(f"{path} is not on this machine")
    model = model_from_dict(import_osim(path, box=_small_box(path), degree=1, log=lambda s: None))
    om = osim.Model(str(path))
    assert model.n_muscles == om.getMuscles().getSize() > 0
    assert_dynamics_match(path, model, n_states=2)


def assert_dynamics_match(path, model, n_states=3):
    """M and ID of ``model`` (independent coordinates) against OpenSim's, projected through the
    couplers' Jacobian, at ``n_states`` random states within the ranges, to RTOL."""
    ref = OpenSimDynamics(path)
    red = model.reduction
    full = [c.name for c in model.all_coordinates]
    assert sorted(full) == sorted(ref.names)
    P = np.array([[1.0 if a == b else 0.0 for b in full] for a in ref.names])   # ours -> OpenSim's order
    rng = np.random.default_rng(11)
    lo, hi = model.q_range[:, 0], model.q_range[:, 1]
    worst = [0.0, 0.0]
    for _ in range(n_states):
        qi = rng.uniform(np.maximum(lo, -3.0), np.minimum(hi, 3.0))
        qdi, qddi = rng.uniform(-2, 2, qi.size), rng.uniform(-10, 10, qi.size)
        if path.name.startswith("Rajagopal"):   # the walker knees: test_reduction.WALKER_KNEES
            for knee in ("knee_angle_r", "knee_angle_l"):
                qdi[model.coordinate_names.index(knee)] = 0.0
        q, qd = rd.full_state_py(red.reduction, qi, qdi)
        J, jd = rd.jacobian(red.reduction, qi, qdi)
        qdd = J @ qddi + jd
        Mo, tau_o = ref.at(dict(zip(full, q)), dict(zip(full, qd)), dict(zip(full, qdd)))
        Jo = P @ J                                                   # OpenSim's order
        worst[0] = max(worst[0], rel_err(model.mass_matrix(qi), Jo.T @ Mo @ Jo))
        worst[1] = max(worst[1], rel_err(model.inverse_dynamics(qi, qdi, qddi), Jo.T @ tau_o))
    assert worst[0] < RTOL and worst[1] < RTOL, (path.name, worst)


def test_dependent_coordinates_are_the_couplers_functions(imported):
    path, model = imported
    if not model.couplers:
        pytest.skip(f"{path.name} has no coupler")
    fresh = osim.Model(str(path))
    cs = fresh.getConstraintSet()
    rng = np.random.default_rng(3)
    lo, hi = model.q_range[:, 0], model.q_range[:, 1]
    for _ in range(10):
        full = model.full_coordinates(rng.uniform(np.maximum(lo, -3.0), np.minimum(hi, 3.0)))
        for k in range(cs.getSize()):
            cc = osim.CoordinateCouplerConstraint.safeDownCast(cs.get(k))
            x = osim.Vector(1, full[cc.getIndependentCoordinateNames().get(0)])
            scale = osim.PropertyHelper.getValueDouble(cc.getPropertyByName("scale_factor"))
            assert abs(scale * cc.getFunction().calcValue(x) - full[cc.getDependentCoordinateName()]) <= 1e-12


def test_model_file_round_trip(imported):
    """The TOML of the imported model reloads to the same model, number for number."""
    _, model = imported
    text = model_to_toml(model)
    again = model_from_text(text)
    assert model_to_toml(again) == text
    q = np.asarray(model.q_rest)
    np.testing.assert_array_equal(again.mass_matrix(q), model.mass_matrix(q))


def test_coordinates_carry_their_units(imported):
    path, model = imported
    fresh = osim.Model(str(path))
    cs = fresh.getCoordinateSet()
    kinds = {cs.get(k).getName(): cs.get(k).getMotionType() for k in range(cs.getSize())}
    for c in model.coordinates:
        assert c.unit == ("m" if kinds[c.name] == osim.Coordinate.Translational else "rad"), c.name
    locked = {cs.get(k).getName() for k in range(cs.getSize()) if cs.get(k).get_locked()}
    assert locked == set(model.locked)
    assert not locked & set(model.coordinate_names)
    # the kernel's runaway limits follow the unit: 4 pi rad and 200 rad/s, or 100 m and 50 m/s
    from nmsim.simulation.data import pack_model
    from nmsim.simulation.settings import QD_LIMIT, QD_LIMIT_M, Q_LIMIT, Q_LIMIT_M

    for c, row in zip(model.coordinates, pack_model(model).runaway):
        assert tuple(row) == ((Q_LIMIT_M, QD_LIMIT_M) if c.unit == "m" else (Q_LIMIT, QD_LIMIT)), c.name


def test_leg6dof9musc_paths_and_forward_run_against_opensim():
    """Imported with the default sampler (nmsim.io.path_fit over 60 % of each range): every
    path within the issue's figures on held-out points (lmt RMS <= 0.5 mm, moment-arm RMS
    <= 2 mm), and a 0.1-s forward run at constant excitation 0.3 from the default pose (the
    pelvis falling freely) that ends within 0.01 rad or m of OpenSim's Manager on every
    coordinate and within 2 % of Fmax on every tendon force."""
    import nmsim
    from oracles.opensim_forward import opensim_forward

    path = MODELS / "Leg6Dof9Musc/leg6dof9musc.osim"
    if not path.is_file():
        pytest.skip(f"{path} is not on this machine")
    d = import_osim(path)
    assert d["provenance"]["sampler"] == "sobol"
    for f in d["provenance"]["fits"]:
        assert f["lmt_rms"] <= 0.5e-3 and max(f["r_rms"].values()) <= 2e-3, f
    m = model_from_dict(d)
    ds = nmsim.forward(m, excitation=0.3, duration=0.1)
    assert str(ds.attrs["run_status"]) == "completed"
    q_ref, f_ref, _ = opensim_forward(path, 0.3, 0.1)
    q, f = ds.q.isel(time=-1).values, ds.force.isel(time=-1).values
    dq = [abs(float(q[k]) - q_ref[n]) for k, n in enumerate(m.coordinate_names)]
    dF = [abs(float(f[k]) - f_ref[n]) / float(m.fo[k]) for k, n in enumerate(m.muscle_names)]
    assert max(dq) <= 0.01 and max(dF) <= 0.02, (dq, dF)
    # the comparison can fail: the pelvis has fallen, and a run 10 ms shorter is far off
    assert q_ref["pelvis_ty"] < m.q_rest[m.coordinate_names.index("pelvis_ty")] - 0.04
    short = nmsim.forward(m, excitation=0.3, duration=0.09).q.isel(time=-1).values
    assert max(abs(float(short[k]) - q_ref[n]) for k, n in enumerate(m.coordinate_names)) > 0.01


def test_builtin_gait10dof18musc_against_opensim():
    """The built-in ``gait10dof18musc`` (imported with ``--motion`` on the pipeline's walk):
    its paths over the walk meet the issue's motion-box figures on held-out points
    (lmt RMS <= 0.1 mm, moment-arm RMS <= 1 mm per muscle); at 25 frames of the walk,
    OpenSim's own musculotendon lengths (Gait10dof18musc.osim, run live) agree to 0.1 mm
    RMS, and the mass matrix and inverse dynamics to 1e-9 relative."""
    import nmsim
    from nmsim.analysis.track import GAIT_WALK_IK
    from nmsim.io.opensim_files import read_motion

    path = MODELS / "Gait10dof18musc/gait10dof18musc.osim"
    if not path.is_file():
        pytest.skip(f"{path} is not on this machine")
    m = nmsim.load_model("gait10dof18musc")
    assert (m.n_coordinates, m.n_muscles) == (10, 18)
    assert m.provenance["motion"] == "subject01_walk_IK.mot"
    for f in m.provenance["fits"]:
        assert f["lmt_rms"] <= 0.1e-3 and max(f["r_rms"].values()) <= 1e-3, f
    Q = read_motion(GAIT_WALK_IK, m, unknown="ignore").q.values
    frames = np.linspace(0, len(Q) - 1, 25).astype(int)
    osim.Logger.setLevelString("error")
    om = osim.Model(str(path))
    s = om.initSystem()
    cs, mus = om.getCoordinateSet(), om.getMuscles()
    err = []
    od = OpenSimDynamics(path)
    rng = np.random.default_rng(5)
    for i in frames:
        q = np.asarray(Q[i], dtype=float)
        for n, v in m.full_coordinates(q).items():
            cs.get(n).setValue(s, float(v), False)
        om.realizePosition(s)
        L = np.array([mus.get(k).getLength(s) for k in range(mus.getSize())])
        names = [mus.get(k).getName() for k in range(mus.getSize())]
        err.append(np.asarray(m.musculotendon_lengths(q)) - L[[names.index(n) for n in m.muscle_names]])
        qd, qdd = rng.normal(size=10), rng.normal(size=10)
        full = m.full_coordinates(q)
        Mo, tau = od.at(full, dict(zip(m.coordinate_names, qd)), dict(zip(m.coordinate_names, qdd)))
        idx = [od.names.index(n) for n in m.coordinate_names]
        assert rel_err(m.mass_matrix(q), Mo[np.ix_(idx, idx)]) <= RTOL
        assert rel_err(m.inverse_dynamics(q, qd, qdd), tau[idx]) <= RTOL
    rms = np.sqrt(np.mean(np.square(err), axis=0))
    assert rms.max() <= 0.1e-3, dict(zip(m.muscle_names, rms))
