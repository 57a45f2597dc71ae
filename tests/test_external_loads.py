"""External loads and inverse dynamics (issue 18's wrench layer, issue 19's ID tool)
against independent oracles: pinocchio's joint Jacobians for the wrench's generalized
forces on random trees of every joint type, and OpenSim 4.6's Inverse Dynamics tool on
its own Gait10dof18musc walk with ground reactions (run live, and its reference file)."""

from __future__ import annotations

import dataclasses
import json

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from test_joints import PinTree, needs_opensim, needs_pin, random_model

from nmsim.errors import InputFileNotFoundError
from nmsim.io.external_loads import ExternalLoadsError, read_external_loads
from nmsim.skeleton import tree as tr

try:
    import pinocchio as pin
except ImportError:                 # pragma: no cover
    pin = None

GAIT = Path(os.environ.get("NMSIM_OPENSIM_GAIT", "/work/shared/opensim/gait10dof18musc"))
needs_gait = pytest.mark.skipif(not (GAIT / "subject01.osim").is_file(), reason="OpenSim's gait pipeline not here")
GRF = GAIT / "ExperimentalData" / "subject01_walk_grf.xml"
IK = GAIT / "IK" / "subject01_walk_IK.mot"

WRENCH_RTOL = 1e-12
#: issue 19: ID within 1 % of each coordinate's peak |tau| (RMS over frames); measured ~1e-5 of the peak
ID_PEAK_FRACTION = 1e-3


# --------------------------------------------------------------------------- the wrench, against pinocchio

def _pin_wrench_forces(ref, tree, q, body, point, F, T):
    """pinocchio: tau = T^T J^T f, J the body's joint Jacobian in the world frame at the
    world's origin (linear, angular), f = (F, T + x x F) the wrench at the origin."""
    model, data = ref.model, ref.data
    qp, Tmap, _ = ref.coordinates(tree, q, np.zeros_like(q))
    pin.forwardKinematics(model, data, qp)
    pin.computeJointJacobians(model, data, qp)
    jid = ref.pin_joint[body]
    x = data.oMi[jid].act(np.asarray(point, float))            # M_body is pinocchio's joint frame
    J = pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.WORLD)
    f = np.concatenate([F, T + np.cross(x, F)])
    return Tmap.T @ (J.T @ f), x


@needs_pin
@pytest.mark.parametrize("seed", range(12))
def test_wrench_forces_match_pinocchio(seed):
    """Random branching trees of every joint type (custom joints with spline axes, child
    offsets): J_p^T F + J_w^T T on each moving body, the point given in the body's frame
    and in the ground frame, to 1e-12 relative; and again in a workspace whose every
    entry is NaN, because wrench_forces evaluates the joints of bodies 0..body only (an
    ancestor always has a lower index) and must read nothing else."""
    rng = np.random.default_rng(seed)
    kw = random_model(rng, int(rng.integers(2, 9)))
    tree, ref = tr.build_tree(**kw), PinTree(kw)
    nv = int(tree.qstart[-1])
    q = rng.uniform(-1.2, 1.2, nv)
    for body in ref.pin_joint:
        point, F, T = rng.normal(0, 0.2, 3), rng.normal(0, 100, 3), rng.normal(0, 10, 3)
        want, x = _pin_wrench_forces(ref, tree, q, body, point, F, T)
        got = tr.wrench_generalized_forces(tree, q, body, point, F, T)
        scale = max(np.linalg.norm(want), 1e-300)
        assert np.linalg.norm(got - want) / scale < WRENCH_RTOL, (seed, body, got, want)
        got_g = tr.wrench_generalized_forces(tree, q, body, x, F, T, in_ground=True)
        assert np.linalg.norm(got_g - want) / scale < WRENCH_RTOL
        got_n, work = np.zeros(nv), np.full(tr.make_workspace(tree).shape, np.nan)
        assert tr.wrench_forces(tree, q, body, point, False, F, T, False, got_n, work) == tr.TREE_OK
        assert np.isfinite(got_n).all() and np.linalg.norm(got_n - want) / scale < WRENCH_RTOL


@needs_pin
def test_wrench_comparison_can_fail():
    """A point 1 mm off is caught by the comparison above."""
    rng = np.random.default_rng(5)
    kw = random_model(rng, 4, types=("revolute", "custom"))
    tree, ref = tr.build_tree(**kw), PinTree(kw)
    q = rng.uniform(-1, 1, int(tree.qstart[-1]))
    body = max(ref.pin_joint)
    point, F = rng.normal(0, 0.2, 3), rng.normal(0, 100, 3)
    want, _ = _pin_wrench_forces(ref, tree, q, body, point, F, np.zeros(3))
    got = tr.wrench_generalized_forces(tree, q, body, point + [0.001, 0, 0], F)
    assert np.linalg.norm(got - want) / np.linalg.norm(want) > 1e-6


def test_wrench_status_and_bad_input():
    rng = np.random.default_rng(0)
    tree = tr.build_tree(**random_model(rng, 3, types=("revolute",)))
    with pytest.raises(ValueError, match="body: expected an index 0..2"):
        tr.wrench_generalized_forces(tree, np.zeros(3), 3, np.zeros(3), np.ones(3))
    with pytest.raises(ValueError, match="force: expected shape"):
        tr.wrench_generalized_forces(tree, np.zeros(3), 0, np.zeros(3), np.ones(2))
    out = np.zeros(3)
    assert tr.wrench_forces(tree, np.zeros(2), 0, np.zeros(3), False, np.ones(3), np.zeros(3), False, out,
                            tr.make_workspace(tree)) == tr.TREE_BAD_SIZE
    assert not out.any()


# --------------------------------------------------------------------------- the model's frames and points

@pytest.fixture(scope="module")
def gait_model():
    pytest.importorskip("opensim")
    if not (GAIT / "subject01.osim").is_file():
        pytest.skip("OpenSim's gait pipeline not here")
    from nmsim.io.osim_import import import_osim
    from nmsim.models.loader import model_from_dict

    return model_from_dict(import_osim(GAIT / "subject01.osim"))


@needs_opensim
@needs_gait
def test_imported_frames_place_welded_bodies_as_opensim(gait_model):
    """calcn and toes are welded to the talus: the importer records their frames, and
    Model.frame_pose puts each OpenSim body where OpenSim does, at random poses."""
    import opensim as osim

    m = gait_model
    assert {f.name for f in m.frames} >= {"calcn_r", "calcn_l", "toes_r", "toes_l"}
    om = osim.Model(str(GAIT / "subject01.osim"))
    state = om.initSystem()
    rng = np.random.default_rng(2)
    names = list(m.coordinate_names)
    cs = om.getCoordinateSet()
    for _ in range(3):
        q = np.array([rng.uniform(*c.range) * 0.6 for c in m.coordinates])
        for k, n in enumerate(names):
            cs.get(n).setValue(state, float(q[k]), False)
        om.realizePosition(state)
        for b in ["pelvis", "femur_r", "tibia_l", "talus_r", "calcn_r", "toes_l", "torso"]:
            body = om.getBodySet().get(b)
            T = body.getTransformInGround(state)
            p_os = np.array([T.p().get(i) for i in range(3)])
            R_os = np.array([[T.R().get(i, j) for j in range(3)] for i in range(3)])
            R, p = m.frame_pose(q, b)
            assert np.abs(p - p_os).max() < 1e-12 and np.abs(R - R_os).max() < 1e-12, b
            pt = np.array([0.05, -0.02, 0.01])
            st = body.findStationLocationInGround(state, osim.Vec3(*pt))
            assert np.abs(m.point_position(q, b, pt) - [st.get(i) for i in range(3)]).max() < 1e-12


@needs_opensim
@needs_gait
def test_point_jacobian_by_finite_differences(gait_model):
    m = gait_model
    q = np.array([c.q_rest for c in m.coordinates]) + 0.1
    J = m.point_jacobian(q, "calcn_r", [0.1, -0.01, 0.02])
    h = 1e-6
    fd = np.stack([(m.point_position(q + h * e, "calcn_r", [0.1, -0.01, 0.02])
                    - m.point_position(q - h * e, "calcn_r", [0.1, -0.01, 0.02])) / (2 * h)
                   for e in np.eye(m.n_coordinates)], axis=1)
    assert J.shape == (3, m.n_coordinates)
    assert np.abs(J - fd).max() < 1e-8


def test_frames_round_trip_and_schema_errors():
    from nmsim.errors import ModelFileError
    from nmsim.models import load_model
    from nmsim.models.loader import model_from_text, model_to_dict, model_to_toml

    d = model_to_dict(load_model("arm26"))
    d["frames"] = [{"name": "hand", "segment": d["segments"][-1]["name"], "origin": [0.0, -0.3, 0.0],
                    "orientation": [0.0, 0.0, 0.5]}]
    from nmsim.models.loader import model_from_dict

    m = model_from_dict(d)
    m2 = model_from_text(model_to_toml(m))
    assert [(f.name, f.segment, tuple(f.origin)) for f in m2.frames] == [("hand", d["segments"][-1]["name"],
                                                                          (0.0, -0.3, 0.0))]
    q = np.array([0.3, 1.0])
    R, p = m2.frame_pose(q, "hand")
    Rs, ps = m2.frame_pose(q, d["segments"][-1]["name"])
    assert np.allclose(p, ps + Rs @ [0.0, -0.3, 0.0], atol=1e-15)
    assert np.allclose(R, Rs @ tr.rotation_xyz([0, 0, 0.5]), atol=1e-15)
    with pytest.raises(ValueError, match="no frame named 'hnad'.*hand"):
        m2.point_position(q, "hnad")
    bad = dict(d, frames=[{"name": "hand", "segment": "nope"}])
    with pytest.raises(ModelFileError, match="no segment named 'nope'"):
        model_from_dict(bad)


# --------------------------------------------------------------------------- the ExternalLoads reader

def test_external_loads_reader_and_its_errors(tmp_path):
    if not GRF.is_file():
        pytest.skip("OpenSim's gait pipeline not here")
    loads = read_external_loads(GRF)
    assert [(f.name, f.body) for f in loads.forces] == [("right", "calcn_r"), ("left", "calcn_l")]
    F, P, T = loads.values(loads.time[10])[0]            # at a sample, the data themselves
    from nmsim.io.opensim_files import read_table

    table = read_table(GRF.parent / "subject01_walk_grf.mot")
    assert np.allclose(F, [table.column(f"ground_force_v{a}")[10] for a in "xyz"], rtol=0, atol=1e-9)
    assert np.allclose(P, [table.column(f"ground_force_p{a}")[10] for a in "xyz"], rtol=0, atol=1e-12)
    # a bad identifier: one line naming the file and the identifier
    xml = tmp_path / "grf.xml"
    xml.write_text(GRF.read_text().replace("<force_identifier>1_ground_force_v", "<force_identifier>2_ground_force_v"))
    shutil.copy(GRF.parent / "subject01_walk_grf.mot", tmp_path)
    with pytest.raises(ExternalLoadsError, match=r"grf.xml: ExternalForce 'left': force_identifier "
                                                 r"'2_ground_force_v'.*no column '2_ground_force_vx'"):
        read_external_loads(xml)
    (tmp_path / "subject01_walk_grf.mot").unlink()
    with pytest.raises(InputFileNotFoundError, match="data file"):
        read_external_loads(xml)
    with pytest.raises(InputFileNotFoundError):
        read_external_loads(tmp_path / "none.xml")


@needs_opensim
@needs_gait
def test_loads_naming_an_unknown_body_are_refused(gait_model, tmp_path):
    xml = tmp_path / "grf.xml"
    xml.write_text(GRF.read_text().replace("<applied_to_body>calcn_l", "<applied_to_body>calcn_x"))
    shutil.copy(GRF.parent / "subject01_walk_grf.mot", tmp_path)
    with pytest.raises(ExternalLoadsError, match="'left': applied_to_body 'calcn_x' is not a body"):
        read_external_loads(xml).check_model(gait_model)


# --------------------------------------------------------------------------- inverse dynamics, against OpenSim

def _opensim_id_live(tmp_path):
    """OpenSim 4.6's InverseDynamicsTool on the pipeline's own setup, run here."""
    import opensim as osim

    work = tmp_path / "gait"
    shutil.copytree(GAIT, work, ignore=shutil.ignore_patterns("CMC", "RRA"))
    cwd = os.getcwd()
    try:
        os.chdir(work / "ID")
        tool = osim.InverseDynamicsTool("walk_Setup_ID.xml")
        tool.setResultsDir(str(work / "ID" / "live"))
        assert tool.run()
    finally:
        os.chdir(cwd)
    from nmsim.io.opensim_files import read_sto

    return read_sto(work / "ID" / "live" / "subject01_walk_ID.sto")


@needs_opensim
@needs_gait
def test_inverse_dynamics_matches_opensim_on_the_walk(gait_model, tmp_path):
    """nmsim.inverse_dynamics with the ground reactions against OpenSim's ID of the same
    files (6 Hz), run live and its reference file: every coordinate within 0.1 % of its
    peak |tau| (RMS over frames); without the loads it is far off (the check can fail)."""
    import nmsim
    from nmsim.analysis.inverse_dynamics import sto_label
    from nmsim.io.opensim_files import read_sto

    ds = nmsim.inverse_dynamics(gait_model, IK, external_loads=GRF, cutoff_hz=6)
    assert ds.generalized_force.dims == ("time", "coordinate")
    assert dict(zip(ds.coordinate.values, ds.force_units.values))["pelvis_tx"] == "N"
    # inDegrees=yes converts the angles only: pelvis_tx is in m (0.61 m at t = 0)
    assert abs(float(ds.q.sel(coordinate="pelvis_tx")[0]) - 0.61213494) < 1e-3
    bare = nmsim.inverse_dynamics(gait_model, IK, cutoff_hz=6)
    live = _opensim_id_live(tmp_path)
    for ref in (live, read_sto(GAIT / "ID" / "subject01_walk_ID.sto")):
        for c, u in zip(ds.coordinate.values, ds.units.values):
            r = ref.column(sto_label(str(c), str(u)))
            ours = np.interp(ref.time, ds.time.values, ds.generalized_force.sel(coordinate=c).values)
            peak = np.max(np.abs(r))
            assert np.sqrt(np.mean((ours - r) ** 2)) < ID_PEAK_FRACTION * peak, c
        r = ref.column("pelvis_ty_force")
        off = np.interp(ref.time, bare.time.values, bare.generalized_force.sel(coordinate="pelvis_ty").values)
        assert np.sqrt(np.mean((off - r) ** 2)) > 0.5 * np.max(np.abs(r))     # body weight, uncarried


@needs_opensim
@needs_gait
def test_inverse_dynamics_command_writes_opensim_storage(gait_model, tmp_path):
    from click.testing import CliRunner

    from nmsim.cli.main import cli
    from nmsim.io.opensim_files import read_sto
    from nmsim.models.loader import model_to_toml

    model = tmp_path / "subject01.toml"
    model.write_text(model_to_toml(gait_model))
    out, sto = tmp_path / "id.nc", tmp_path / "id.sto"
    res = CliRunner().invoke(cli, ["inverse-dynamics", "--model", str(model), "--motion", str(IK),
                                   "--external-loads", str(GRF), "--out", str(out), "--sto", str(sto)])
    assert res.exit_code == 0, res.output
    assert "pelvis_ty" in res.output and "N m" in res.output
    got, ref = read_sto(sto), read_sto(GAIT / "ID" / "subject01_walk_ID.sto")
    assert got.labels == ref.labels
    k = ref.labels.index("ankle_angle_r_moment")
    assert np.abs(got.data[:, k] - ref.data[:, k]).max() < 0.01 * np.abs(ref.data[:, k]).max()
    bad = CliRunner().invoke(cli, ["inverse-dynamics", "--model", str(model), "--motion", str(IK),
                                   "--external-loads", str(tmp_path / "no.xml"), "--out", str(tmp_path / "x.nc")])
    assert bad.exit_code == 2 and "no.xml" in bad.output


# --------------------------------------------------------------------------- static optimization with loads and reserves

RESERVES = GAIT / "gait10dof_Reserve_Actuators.xml"
#: issue 19: activation RMS <= 0.02 per muscle against OpenSim's SO (measured <= 0.0123)
SO_ACTIVATION_RMS = 0.02


def test_actuator_set_reader(tmp_path):
    from nmsim.io.actuator_set import ActuatorSetError, read_actuator_set

    if not RESERVES.is_file():
        pytest.skip("OpenSim's gait pipeline not here")
    acts = read_actuator_set(RESERVES)
    by = {a.name: a for a in acts}
    assert [a.type for a in acts[:3]] == ["point", "point", "torque"] and len(acts) == 10
    assert by["FY"].body == "pelvis" and by["FY"].optimal_force == 2.0 and by["FY"].direction == (0.0, 1.0, 0.0)
    assert by["FX"].point == (-0.034, 0.0, 0.0) and by["FX"].force_is_global and not by["FX"].point_is_global
    assert by["MZ"].body_b == "ground" and by["MZ"].direction == (0.0, 0.0, 1.0)
    assert by["hip_flexion_r_reserve"].coordinate == "hip_flexion_r"
    bad = tmp_path / "bad.xml"
    bad.write_text(RESERVES.read_text().replace("<CoordinateActuator name=\"hip_flexion_r_reserve\">",
                                                "<PathActuator name=\"hip_flexion_r_reserve\">", 1)
                   .replace("</CoordinateActuator>", "</PathActuator>", 1))
    with pytest.raises(ActuatorSetError, match="PathActuator 'hip_flexion_r_reserve' is not supported"):
        read_actuator_set(bad)
    bad.write_text(RESERVES.read_text().replace("<direction>0 1 0</direction>", "<direction>0 1</direction>"))
    with pytest.raises(ActuatorSetError, match="FY: <direction> must be 3 numbers"):
        read_actuator_set(bad)


@needs_opensim
@needs_gait
def test_point_and_torque_actuators_round_trip(gait_model):
    from nmsim.io.actuator_set import read_actuator_set
    from nmsim.models.loader import model_from_text, model_to_toml

    m = gait_model.replace(actuators=read_actuator_set(RESERVES))
    m2 = model_from_text(model_to_toml(m))
    assert [(a.name, a.type, a.body, a.direction, a.optimal_force) for a in m2.actuators] == \
           [(a.name, a.type, a.body, a.direction, a.optimal_force) for a in m.actuators]


def _opensim_so_live(tmp_path):
    """OpenSim 4.6's AnalyzeTool with StaticOptimization (exponent 2, muscle physiology) on
    the walk over CMC's interval, 6 Hz, with the ground reactions and the reserve set."""
    from oracles.opensim_so import opensim_so

    out = tmp_path / "so"
    opensim_so(GAIT / "subject01.osim", RESERVES, GRF, IK, out, 0.6, 1.9)
    from nmsim.io.opensim_files import read_sto

    return (read_sto(out / "so_StaticOptimization_activation.sto"),
            read_sto(out / "so_StaticOptimization_force.sto"))


@needs_opensim
@needs_gait
def test_static_optimization_with_loads_and_reserves_matches_opensim(gait_model, tmp_path):
    """nmsim.static_optimization with the ground reactions and the pipeline's reserve set
    (PointActuators FX, FY and TorqueActuator MZ on the pelvis, a CoordinateActuator per
    joint) against OpenSim's SO of the same files, run live: activation RMS <= 0.02 per
    muscle; each reserve's and residual's force per frame within 1 % of its RMS + 0.01."""
    import nmsim

    ds = nmsim.static_optimization(gait_model, IK, external_loads=GRF, actuators=RESERVES, t_start=0.6, t_end=1.9)
    act, force = _opensim_so_live(tmp_path)
    assert ds.attrs["n_infeasible"] == 0
    assert list(ds.actuator.values)[:3] == ["FX", "FY", "MZ"]
    for mu in ds.muscle.values:
        r = act.column(str(mu))
        ours = np.interp(act.time, ds.time.values, ds.activation.sel(muscle=mu).values)
        assert np.sqrt(np.mean((ours - r) ** 2)) <= SO_ACTIVATION_RMS, mu
    for a in ds.actuator.values:
        r = force.column(str(a))
        ours = np.interp(force.time, ds.time.values, ds.actuator_force.sel(actuator=a).values)
        assert np.sqrt(np.mean((ours - r) ** 2)) <= 0.01 * np.sqrt(np.mean(r ** 2)) + 0.01, a
    # without the ground reactions the residual FY carries the body's weight: far from OpenSim's
    bare = nmsim.static_optimization(gait_model, IK, actuators=RESERVES, t_start=0.6, t_end=1.9)
    r = force.column("FY")
    off = np.interp(force.time, bare.time.values, bare.actuator_force.sel(actuator="FY").values)
    assert np.sqrt(np.mean((off - r) ** 2)) > 10 * np.sqrt(np.mean(r ** 2))


def test_repeated_last_row_is_dropped_with_a_warning(tmp_path):
    """OpenSim's RRA writes its last row twice (rounded in the 10th decimal): one sample,
    said in a warning; the same time with other values stays an error."""
    from nmsim.errors import MotionFileError
    from nmsim.io.opensim_files import read_sto

    head = "Coordinates\nversion=1\nnRows=3\nnColumns=2\ninDegrees=no\nendheader\ntime\ta\n"
    p = tmp_path / "q.sto"
    p.write_text(head + "0\t1.0\n0.01\t1.5\n0.01\t1.5000000001\n")
    with pytest.warns(UserWarning, match=r"dropped 1 row\(s\) that repeat the row before.*line 10"):
        t = read_sto(p)
    assert t.time.tolist() == [0.0, 0.01] and t.data[:, 0].tolist() == [1.0, 1.5]
    p.write_text(head + "0\t1.0\n0.01\t1.5\n0.01\t1.6\n")
    with pytest.raises(MotionFileError, match="time must increase"):
        read_sto(p)


@needs_opensim
@needs_gait
def test_compiled_loads_equal_the_per_frame_path(gait_model):
    """ExternalLoads.generalized_forces_at (the compiled loop SO and the closed loop use)
    equals generalized_forces (Model.wrench_forces, checked above against OpenSim's ID)."""
    loads = read_external_loads(GRF)
    rng = np.random.default_rng(4)
    times = np.sort(rng.uniform(0.1, 2.4, 7))
    q = np.array([[rng.uniform(*c.range) * 0.5 for c in gait_model.coordinates] for _ in times])
    got = loads.generalized_forces_at(gait_model, times, q)
    want = np.stack([loads.generalized_forces(gait_model, t, qk) for t, qk in zip(times, q)])
    assert np.abs(got - want).max() <= 1e-12 * np.abs(want).max()
    shifted = loads.shifted(0.5)
    assert np.allclose(shifted.generalized_forces_at(gait_model, times - 0.5, q), got, rtol=0, atol=1e-9)


# --------------------------------------------------------------------------- the closed loop with loads and residuals

RRA = GAIT / "RRA" / "subject_adjusted_Kinematics_q.sto"


def _actuator_wrenches(m, ds):
    """(time, actuator, coordinate): each actuator's generalized forces at each tick, from its
    recorded force through Model.wrench_forces (a coordinate actuator: its force on its coordinate)."""
    q = ds.q.values
    g = np.zeros((q.shape[0], m.n_actuators, m.n_coordinates))
    for i, a in enumerate(m.actuators):
        u = ds.actuator_force.sel(actuator=a.name).values / a.optimal_force
        if a.type == "coordinate":
            g[:, i, m.coordinate_names.index(a.coordinate)] = a.optimal_force * u
        elif a.type == "point":
            for k in range(q.shape[0]):
                g[k, i] = u[k] * m.wrench_forces(q[k], a.body, a.point, a.optimal_force * np.asarray(a.direction))
        else:
            for k in range(q.shape[0]):
                g[k, i] = u[k] * m.wrench_forces(q[k], a.body, np.zeros(3), np.zeros(3),
                                                 a.optimal_force * np.asarray(a.direction))
    return g


@needs_opensim
@needs_gait
def test_reserve_cover_makes_up_the_muscles_shortfall(gait_model):
    """reserve_cover = 1: the reserves take the muscles' torque shortfall R (F_des - F) at each
    tick, so what the plant gets at the tick, the muscles' torque at their actual tendon forces
    R F, the actuators' wrenches (through Model.wrench_forces) and the ground reactions, is the
    outer loop's torque on every coordinate; without it the same sum misses by R (F_des - F).
    Every coordinate tracks tighter, and the reserves carry more (reported, not hidden)."""
    import warnings

    import nmsim
    from nmsim.io.actuator_set import read_actuator_set

    loads, acts = read_external_loads(GRF), read_actuator_set(RESERVES)
    m = gait_model.replace(actuators=acts)
    runs = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)        # RRA's repeated last row
        for share in (0.0, 1.0):
            runs[share] = nmsim.track(gait_model, RRA, external_loads=loads, actuators=acts, t_start=0.6,
                                      t_end=0.75, reserve_cover=share)
    miss = {}
    for share, ds in runs.items():
        assert ds.attrs["run_status"] == "completed"
        assert json.loads(ds.attrs["settings"])["reserve_cover"] == share
        ext = loads.generalized_forces_at(m, ds.time.values + 0.6, ds.q.values)
        total = (np.einsum("tjm,tm->tj", ds.moment_arm.values, ds.force.values) + ext
                 + _actuator_wrenches(m, ds).sum(axis=1))
        miss[share] = np.abs(total - ds.torque_des.values).max() / np.abs(ds.torque_des.values).max()
    assert miss[1.0] <= 1e-7 < 1e-3 < miss[0.0], miss
    rms = {s: json.loads(d.attrs["tracking_error_rms"]) for s, d in runs.items()}
    assert all(rms[1.0][c] < rms[0.0][c] for c in rms[0.0]), rms
    reserve = [a.name for a in acts if a.type == "coordinate"]
    carried = {s: float(np.sqrt(np.mean(d.actuator_force.sel(actuator=reserve).values ** 2))) for s, d in runs.items()}
    assert carried[1.0] > carried[0.0], carried
    assert not (runs[1.0].step_flags.values & 2048).any()       # unbounded reserves: never clipped
    # reserves bounded to |u| <= 0.2 (N m at optimal force 1) cannot take it all: the ticks say so
    # (FLAG_RESERVE_CLIPPED), the run's warnings count them, and the controls keep their bounds
    tight = [dataclasses.replace(a, min_control=-0.2, max_control=0.2)
             if a.type == "coordinate" and "lumbar" not in a.name else a for a in acts]   # no muscle: no shortfall
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        ds = nmsim.track(gait_model, RRA, external_loads=loads, actuators=tight, t_start=0.6, t_end=0.65,
                         reserve_cover=1.0)
    clipped = int(((ds.step_flags.values & 2048) > 0).sum())
    assert clipped > 0
    warned = json.loads(ds.attrs["run_warnings"])
    assert any(w.startswith("reserve_clipped: ") and f"on {clipped} of" in w for w in warned), warned
    for a in tight:
        if a.type == "coordinate" and "lumbar" not in a.name:
            assert np.all(np.abs(ds.actuator_force.sel(actuator=a.name).values) <= 0.2 * a.optimal_force + 1e-12)
    with pytest.raises(ValueError, match="needs coordinate actuators"):
        nmsim.track(gait_model, RRA, external_loads=loads, actuators=[a for a in acts if a.type != "coordinate"],
                    t_start=0.6, t_end=0.65, reserve_cover=1.0)


@needs_opensim
@needs_gait
def test_track_with_loads_and_residuals_balances_every_tick(gait_model):
    """nmsim.track on the walk with the ground reactions and the reserve set: at every
    tick the outer loop's torque is what the muscles (R F_des), the actuators (each one's
    wrench at the tick's q times its control, computed here through Model.wrench_forces)
    and the ground reactions (ExternalLoads.generalized_forces at the motion's time) give;
    the residual FY then carries far less than the body's weight."""
    import warnings

    import nmsim
    from nmsim.io.actuator_set import read_actuator_set

    loads = read_external_loads(GRF)
    acts = read_actuator_set(RESERVES)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)        # RRA's repeated last row
        ds = nmsim.track(gait_model, RRA, external_loads=loads, actuators=acts, t_start=0.6, t_end=0.75)
        bare = nmsim.track(gait_model, RRA, actuators=acts, t_start=0.6, t_end=0.75)
    assert ds.attrs["run_status"] == "completed" and "right on calcn_r" in ds.attrs["external_forces"]
    m = gait_model.replace(actuators=acts)
    q, t = ds.q.values, ds.time.values + 0.6
    ext = loads.generalized_forces_at(m, t, q)
    R = ds.moment_arm.values
    total = np.einsum("tjm,tm->tj", R, ds.force_des.values) + ext
    g = _actuator_wrenches(m, ds)
    total += g.sum(axis=1)
    scale = np.abs(ds.torque_des.values).max()
    np.testing.assert_allclose(total, ds.torque_des.values, rtol=0, atol=1e-7 * scale)
    # the honest-residuals report: each actuator's largest share of a coordinate's gross generalized
    # force (muscles' R F, the actuators', the loads'), recomputed here from the wrenches above
    gross = np.abs(ds.torque.values) + np.abs(g).sum(axis=1) + np.abs(ext)
    share = np.where(gross[:, None, :] > 0, np.abs(g) / np.where(gross > 0, gross, 1.0)[:, None, :], 0.0)
    np.testing.assert_allclose(ds.actuator_share.values, share.max(axis=2), rtol=1e-9, atol=1e-12)
    over = ds.actuator_over_limit.values
    assert np.array_equal(over, share.max(axis=2) > 0.05)
    report = {r["actuator"]: r for r in json.loads(ds.attrs["actuator_share_report"])}
    assert set(report) == {a.name for k, a in enumerate(m.actuators) if over[:, k].any()}
    assert report["FY"]["coordinate"] == "pelvis_ty" and report["FY"]["first_s"] >= 0.6
    # the initial state's QP has the actuators and the loads (the pelvis has no muscle): feasible
    assert ds.attrs["initial_qp_status"] == 0
    # track's default force bounds (reachable) against the envelope (12) on the same span and
    # gains: (12) asks for forces the activations cannot reach and clamps nearly every tick;
    # the reachable bounds track every coordinate tighter
    paper = nmsim.track(gait_model, RRA, external_loads=loads, actuators=acts, t_start=0.6, t_end=0.75,
                        envelope="instantaneous")
    clamped = lambda d: int(((d.step_flags.values & 512) > 0).sum())  # noqa: E731
    assert clamped(ds) <= 0.1 * ds.sizes["time"] and clamped(paper) >= 0.5 * paper.sizes["time"]
    rms = {k: json.loads(d.attrs["tracking_error_rms"]) for k, d in (("reach", ds), ("paper", paper))}
    assert all(rms["reach"][c] < rms["paper"][c] for c in rms["paper"]), rms
    weight = 9.81 * sum(s.mass for s in m.segments)
    fy = lambda d: float(np.sqrt(np.mean(d.actuator_force.sel(actuator="FY").values ** 2)))  # noqa: E731
    assert fy(bare) > 0.5 * weight > 5 * fy(ds)


@needs_opensim
@needs_gait
def test_forward_run_with_ground_reactions_against_opensim(gait_model):
    """subject01 at rest in the walk's first pose (IK at t = 0, where the ground reactions'
    points are under the feet), excitation 0.05, with and without the walk's ground
    reactions, 20 ms, nmsim.forward against OpenSim's Manager with the same ExternalLoads:
    what the loads change on each coordinate is OpenSim's change to 5 % + 1 mrad (or 1 mm),
    the change is large (the right ankle turns 0.86 rad: the loads act on a foot that is free),
    and the run ends within 0.01 rad or m of OpenSim's. (Later the free ankle leaves the box its
    paths were fitted over, and the runs part: that is the paths, not the loads.)"""
    import nmsim
    from nmsim.io.opensim_files import read_motion
    from oracles.opensim_forward import opensim_forward

    q0 = read_motion(IK, gait_model, unknown="ignore").q.values[0]
    start = dict(zip(gait_model.coordinate_names, q0))
    T = 0.02
    ref_with, _, _ = opensim_forward(GAIT / "subject01.osim", 0.05, T, external_loads=GRF, q0=start)
    ref_bare, _, _ = opensim_forward(GAIT / "subject01.osim", 0.05, T, q0=start)
    runs = [nmsim.forward(gait_model, excitation=0.05, duration=T, q0=q0, external_loads=loads)
            for loads in (GRF, None)]
    assert [r.attrs["run_status"] for r in runs] == ["completed"] * 2
    end, bare = (r.q.isel(time=-1).values for r in runs)
    for k, n in enumerate(gait_model.coordinate_names):
        change, ref_change = float(end[k] - bare[k]), ref_with[n] - ref_bare[n]
        assert abs(change - ref_change) <= 0.05 * abs(ref_change) + 1e-3, (n, change, ref_change)
        assert abs(float(end[k]) - ref_with[n]) <= 0.01, (n, float(end[k]), ref_with[n])
    assert max(abs(ref_with[n] - ref_bare[n]) for n in gait_model.coordinate_names) > 0.5


@needs_opensim
def test_wrench_through_a_coupler_by_virtual_work():
    """leg6dof9musc couples knee_angle_pat_r to knee_angle_r: Model.wrench_forces and the
    compiled reduced_wrench_forces, in the independent coordinates, equal the virtual work
    of the force and torque along finite differences of the point's and the body's motion
    (Model.point_position and frame_pose, checked against OpenSim above), 1e-8 relative."""
    from nmsim.io.osim_import import import_osim
    from nmsim.models.loader import model_from_dict
    from nmsim.skeleton.reduction import make_reduction_workspace, reduced_wrench_forces

    path = Path(os.environ.get("NMSIM_OPENSIM_MODELS", "/work/shared/opensim/models")) / "Leg6Dof9Musc" / \
        "leg6dof9musc.osim"
    if not path.is_file():
        pytest.skip("OpenSim's model library is not here")
    m = model_from_dict(import_osim(path))
    assert m.couplers and not m.reduction.reduction.identity
    rng = np.random.default_rng(0)
    h = 1e-6
    for _ in range(2):
        q = np.array([c.q_rest for c in m.coordinates]) + rng.uniform(-0.3, 0.3, m.n_coordinates)
        for seg in [s.name for s in m.segments]:
            pt, F, T = rng.normal(0, 0.1, 3), rng.normal(0, 100, 3), rng.normal(0, 10, 3)
            Rb = m.frame_pose(q, seg)[0]
            fd = np.zeros(m.n_coordinates)
            for k, e in enumerate(h * np.eye(m.n_coordinates)):
                dx = (m.point_position(q + e, seg, pt) - m.point_position(q - e, seg, pt)) / (2 * h)
                W = (m.frame_pose(q + e, seg)[0] - m.frame_pose(q - e, seg)[0]) / (2 * h) @ Rb.T
                fd[k] = F @ dx + T @ np.array([W[2, 1], W[0, 2], W[1, 0]])
            b, R, p = m._frame_in_tree(seg)
            compiled = np.zeros(m.n_coordinates)
            assert reduced_wrench_forces(m.tree, m.reduction.reduction, q, b, R @ pt + p, False, F, T, False,
                                         compiled, make_reduction_workspace(m.tree)) == 0
            scale = np.abs(fd).max()
            assert np.abs(m.wrench_forces(q, seg, pt, F, T) - fd).max() <= 1e-8 * scale, seg
            assert np.abs(compiled - fd).max() <= 1e-8 * scale, seg
