"""nmsim.io.osim_import and ``nmsim model import-osim`` against OpenSim itself.

Needs the opensim package (``pip install "nmsim[opensim]"``; it is in the test extra,
so CI runs these).
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

osim = pytest.importorskip("opensim")

from nmsim.cli.main import cli  # noqa: E402
from nmsim.io.osim_import import (BOX_MARGIN, OsimImportError, default_box, euler_xyz,  # noqa: E402
                                  glitch_summary, import_osim, parse_box)
from nmsim.models.loader import load_model, model_from_dict, model_to_dict  # noqa: E402
from nmsim.skeleton.chain import rotation_xyz  # noqa: E402

ARM26 = Path("/work/shared/opensim/arm26/arm26.osim")
#: The built-in's command line (see the header of builtin/arm26.toml).
ARM26_BOX = {"r_shoulder_elev": (-0.95, 0.5), "r_elbow_flex": (-0.02, 2.45)}

needs_arm26 = pytest.mark.skipif(not ARM26.is_file(), reason="shared/opensim/arm26 is not on this machine")


def _tiny(path: Path, joint="pin", muscle="thelen", constraint=False, weld=False) -> Path:
    """A one-joint model: ground -> body (PinJoint with rotated, offset frames),
    optionally a second body welded to it, one muscle from the ground to the body."""
    m = osim.Model()
    m.setName("tiny")
    b = osim.Body("link", 1.3, osim.Vec3(0.01, -0.2, 0.03), osim.Inertia(0.02, 0.004, 0.018, 0.001, -0.0005, 0.0007))
    m.addBody(b)
    g = m.getGround()
    if joint == "pin":
        j = osim.PinJoint("hinge", g, osim.Vec3(0.1, 0.5, -0.05), osim.Vec3(0.2, -0.3, 0.4),
                          b, osim.Vec3(0.0, 0.05, 0.01), osim.Vec3(-0.1, 0.15, 0.05))
    elif joint == "slider":
        j = osim.SliderJoint("hinge", g, osim.Vec3(0), osim.Vec3(0), b, osim.Vec3(0), osim.Vec3(0))
    else:       # a CustomJoint whose coordinate drives two rotations, or translation1 alone
        st = osim.SpatialTransform()
        names = osim.ArrayStr()
        names.append("hinge_q")
        for k, slope in ((3, 1.0),) if joint == "translational" else ((0, 1.0), (1, 0.5)):
            ax = st.updTransformAxis(k)
            ax.setCoordinateNames(names)
            ax.set_function(osim.LinearFunction(slope, 0.0))
        j = osim.CustomJoint("hinge", g, osim.Vec3(0), osim.Vec3(0), b, osim.Vec3(0), osim.Vec3(0), st)
    m.addJoint(j)
    c = j.upd_coordinates(0)
    c.setName("hinge_q")
    c.setRangeMin(-1.0)
    c.setRangeMax(1.0)
    if weld:
        w = osim.Body("weight", 0.7, osim.Vec3(0.02, -0.01, 0.0), osim.Inertia(0.001, 0.002, 0.0015))
        m.addBody(w)
        m.addJoint(osim.WeldJoint("fix", b, osim.Vec3(0.03, -0.4, 0.02), osim.Vec3(0.3, 0.1, -0.2),
                                  w, osim.Vec3(0.0, 0.01, 0.0), osim.Vec3(0.0, 0.0, 0.25)))
    if muscle in ("thelen", "thelen_no_activation"):  # (OpenSim 4.6's Thelen2003Muscle refuses a rigid tendon itself)
        mus = osim.Thelen2003Muscle("flexor", 300.0, 0.08, 0.12, 0.1)
        mus.set_ignore_activation_dynamics(muscle == "thelen_no_activation")
    elif muscle == "degroote":
        mus = osim.DeGrooteFregly2016Muscle()
        mus.setName("flexor")
    else:
        mus = osim.Millard2012EquilibriumMuscle("flexor", 300.0, 0.08, 0.12, 0.1)
        mus.set_ignore_tendon_compliance(muscle == "millard_rigid")
        mus.set_ignore_activation_dynamics(muscle == "millard_no_activation")
    mus.addNewPathPoint("origin", g, osim.Vec3(0.15, 0.45, 0.0))
    mus.addNewPathPoint("insertion", b, osim.Vec3(0.04, -0.15, 0.0))
    m.addForce(mus)
    if constraint:
        m.addConstraint(osim.ConstantDistanceConstraint(g, osim.Vec3(0), b, osim.Vec3(0, -0.1, 0), 0.5))
    m.finalizeConnections()
    m.printToXML(str(path))
    return path


def _opensim_dynamics(path, qs, qds, qdds):
    m = osim.Model(str(path))
    m.updForceSet().clearAndDestroy()
    s = m.initSystem()
    cs = m.getCoordinateSet()
    n = cs.getSize()
    ids = osim.InverseDynamicsSolver(m)
    out = []
    for q, qd, qdd in zip(qs, qds, qdds):
        for k in range(n):
            cs.get(k).setValue(s, float(q[k]), False)
            cs.get(k).setSpeedValue(s, float(qd[k]))
        m.realizeDynamics(s)
        M = osim.Matrix()
        m.getMatterSubsystem().calcM(s, M)
        v = osim.Vector(n, 0.0)
        for k in range(n):
            v.set(k, float(qdd[k]))
        t = ids.solve(s, v)
        out.append((np.array([[M.get(i, k) for k in range(n)] for i in range(n)]),
                    np.array([t.get(k) for k in range(n)])))
    return out


def test_euler_xyz_inverts_rotation_xyz():
    rng = np.random.default_rng(0)
    for a in rng.uniform(-1.4, 1.4, (20, 3)):
        np.testing.assert_allclose(rotation_xyz(euler_xyz(rotation_xyz(a))), rotation_xyz(a), atol=1e-14)


def test_tiny_pin_and_weld_dynamics_match_opensim(tmp_path):
    """Rotated, offset joint frames and a welded body with its own frames: the
    skeleton agrees with OpenSim's calcM and inverse dynamics."""
    path = _tiny(tmp_path / "tiny.osim", weld=True)
    m = model_from_dict(import_osim(path), origin="tiny")
    assert m.segment_names == ("link",) and m.joint_names == ("hinge_q",)
    _check_dynamics(path, m, "rad", n=10)


def test_tiny_paths_match_opensim(tmp_path):
    path = _tiny(tmp_path / "tiny.osim")
    d = import_osim(path, degree=8, sampler="grid")
    m = model_from_dict(d, origin="tiny")
    om = osim.Model(str(path))
    s = om.initSystem()
    c, mu = om.getCoordinateSet().get(0), om.getMuscles().get(0)
    for q in np.linspace(-1, 1, 7):
        c.setValue(s, float(q), False)
        om.realizePosition(s)
        assert m.musculotendon_lengths([q])[0] == pytest.approx(mu.getLength(s), abs=1e-5)
        assert m.moment_arms([q])[0, 0] == pytest.approx(mu.computeMomentArm(s, c), abs=1e-4)
    assert d["provenance"]["degree_rule"] == "fixed" and d["provenance"]["fits"][0]["degree"] == 8
    np.testing.assert_array_equal(m.path_box, [[-1.0 - BOX_MARGIN, 1.0 + BOX_MARGIN]])   # default_box
    # every thelen2003 parameter comes from OpenSim's muscle, defaults included
    assert m.muscles[0].params["max_isometric_force"] == 300.0
    assert m.muscles[0].params["pennation_angle_at_optimal"] == 0.1
    assert m.muscles[0].params["maximum_pennation_angle"] == pytest.approx(math.acos(0.1))


def test_millard_rigid_tendon_imports(tmp_path):
    """A Millard muscle's rigid tendon is imported (tests/test_rigid_tendon.py runs it)."""
    m = model_from_dict(import_osim(_tiny(tmp_path / "rigid.osim", muscle="millard_rigid")))
    assert m.muscles[0].params["ignore_tendon_compliance"] == 1.0


def test_thelen_without_activation_dynamics_is_refused_in_one_line(tmp_path):
    """OpenSim 4.6 itself refuses a Thelen2003Muscle's ignore_activation_dynamics at initSystem;
    the import passes its reason on, one line naming the file."""
    path = _tiny(tmp_path / "bad.osim", muscle="thelen_no_activation")
    with pytest.raises(OsimImportError) as exc:
        import_osim(path)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(f"{path}: OpenSim cannot load it") and "not currently implemented" in msg


def test_millard_without_activation_dynamics_imports(tmp_path):
    """A Millard muscle's ignore_activation_dynamics is imported (tests/test_ignore_activation_dynamics.py
    runs it against OpenSim)."""
    m = model_from_dict(import_osim(_tiny(tmp_path / "noact.osim", muscle="millard_no_activation")))
    assert m.muscles[0].params["ignore_activation_dynamics"] == 1.0
    assert m.muscles[0].params["ignore_tendon_compliance"] == 0.0


@pytest.mark.parametrize("variant, message", [
    ({"constraint": True}, "constraintset: constraint 'constantdistanceconstraint': ConstantDistanceConstraint "
                           "is not supported"),
    ({"muscle": "degroote"}, "/forceset/flexor: force class DeGrooteFregly2016Muscle is not supported "
                             "(only Thelen2003Muscle (family 'thelen2003'), Millard2012EquilibriumMuscle "
                             "(family 'millard2012'), CoordinateLimitForce, SpringGeneralizedForce, "
                             "PathSpring, PathActuator, CoordinateActuator)"),
])
def test_refusals_name_the_component(tmp_path, variant, message):
    path = _tiny(tmp_path / "bad.osim", **variant)
    with pytest.raises(OsimImportError) as exc:
        import_osim(path)
    assert str(exc.value) == message
    res = CliRunner().invoke(cli, ["model", "import-osim", str(path), "-o", str(tmp_path / "bad.toml")])
    assert res.exit_code == 2 and res.output.strip().splitlines()[-1] == f"nmsim: error: {message}"
    assert not (tmp_path / "bad.toml").exists()


def _check_dynamics(path, m, unit, n=6):
    """The imported one-coordinate model's M and inverse dynamics against OpenSim's at n states."""
    assert m.coordinate_units == (unit,)
    rng = np.random.default_rng(2)
    qs, qds, qdds = rng.uniform(-1, 1, (n, 1)), rng.uniform(-3, 3, (n, 1)), rng.uniform(-20, 20, (n, 1))
    for (M_ref, tau_ref), q, qd, qdd in zip(_opensim_dynamics(path, qs, qds, qdds), qs, qds, qdds):
        assert np.abs(m.mass_matrix(q) - M_ref).max() <= 1e-12 * np.abs(M_ref).max()
        assert np.abs(m.inverse_dynamics(q, qd, qdd) - tau_ref).max() <= 1e-12 * np.abs(tau_ref).max()


def test_slider_joint_is_a_prismatic_joint(tmp_path):
    """A SliderJoint (translation along x, in m) imports as a prismatic joint."""
    path = _tiny(tmp_path / "slider.osim", joint="slider")
    m = model_from_dict(import_osim(path, degree=3), origin="slider")
    assert [j.type for j in m.joints] == ["prismatic"]
    _check_dynamics(path, m, "m")


def test_coupled_custom_joint_is_a_custom_joint(tmp_path):
    """A CustomJoint whose coordinate drives two rotations imports with its SpatialTransform."""
    path = _tiny(tmp_path / "coupled.osim", joint="coupled")
    m = model_from_dict(import_osim(path, degree=3), origin="coupled")
    assert [j.type for j in m.joints] == ["custom"]
    _check_dynamics(path, m, "rad")


def test_translational_custom_joint_is_in_metres(tmp_path):
    """A CustomJoint whose coordinate drives translation1 only: a translational coordinate (m)."""
    path = _tiny(tmp_path / "t.osim", joint="translational")
    m = model_from_dict(import_osim(path, degree=3), origin="t")
    assert m.joints[0].coordinates[0].kind == "translational"
    _check_dynamics(path, m, "m")


def test_constant_axis_with_a_function_is_refused(tmp_path):
    """A transform axis without a coordinate whose function is not a Constant: one line."""
    text = _tiny(tmp_path / "c.osim", joint="coupled").read_text()
    (tmp_path / "c.osim").write_text(text.replace("<coordinates>hinge_q</coordinates>", "<coordinates></coordinates>", 1))
    with pytest.raises(OsimImportError, match=r"^/jointset/hinge/rotation1: a LinearFunction without a coordinate "
                                              r"is not supported \(an axis that follows no coordinate must be a "
                                              r"Constant\)$"):
        import_osim(tmp_path / "c.osim")


def test_parse_box_errors():
    assert parse_box(["a=-1:2.5"]) == {"a": (-1.0, 2.5)}
    with pytest.raises(OsimImportError, match="expected COORD=LO:HI"):
        parse_box(["a=1"])
    with pytest.raises(OsimImportError, match="need finite LO < HI"):
        parse_box(["a=2:1"])


@needs_arm26
def test_arm26_import_reproduces_the_builtin(tmp_path):
    """The importer, run as the built-in's header says, gives the committed file:
    the skeleton and muscle parameters exactly (to 1e-15), the same degrees, and
    paths within 1 um (lmt) and 1 um (moment arms) over the box."""
    shutil.copy(ARM26, tmp_path / "arm26.osim")
    out = tmp_path / "arm26.toml"
    res = CliRunner().invoke(cli, ["model", "import-osim", str(tmp_path / "arm26.osim"), "-o", str(out),
                                   "--box", "r_shoulder_elev=-0.95:0.5", "--box", "r_elbow_flex=-0.02:2.45",
                                   "--sampler", "grid"])
    assert res.exit_code == 0, res.output
    new, ref = load_model(str(out)), load_model("arm26")
    dn, dr = model_to_dict(new), model_to_dict(ref)
    for kind in ("segments", "joints"):
        for a, b in zip(dn[kind], dr[kind]):
            for k in a:
                np.testing.assert_allclose(a[k], b[k], rtol=1e-15, atol=1e-15) if k not in ("name", "parent", "child") \
                    else None
    for a, b in zip(dn["muscles"], dr["muscles"]):
        assert {k: v for k, v in a.items() if k != "path"} == {k: v for k, v in b.items() if k != "path"}
    assert dn["path_box"] == dr["path_box"]
    pn, pr = dn["provenance"], dr["provenance"]
    assert pn["source_sha256"] == pr["source_sha256"]
    assert [f["degree"] for f in pn["fits"]] == [f["degree"] for f in pr["fits"]]
    grid = np.stack(np.meshgrid(np.linspace(-0.95, 0.5, 13), np.linspace(-0.02, 2.45, 17)), -1).reshape(-1, 2)
    assert np.abs(new.musculotendon_lengths(grid) - ref.musculotendon_lengths(grid)).max() <= 1e-6
    assert np.abs(new.moment_arms(grid) - ref.moment_arms(grid)).max() <= 1e-6
    assert new.warnings == ()


@needs_arm26
def test_arm26_import_lists_glitches_outside_the_builtin_box():
    """Up to q_shoulder = 0.8 OpenSim's BIClong and TRIlong paths jump (reference-4.6
    README): the jumps are found, listed and left out of the fit."""
    d = import_osim(ARM26, box={"r_shoulder_elev": (0.3, 0.8), "r_elbow_flex": (0.0, 0.5)}, degree=3,
                    sampler="grid")
    jumps = {(g["muscle"], g["coordinate"], tuple(round(x, 3) for x in g["between"]))
             for g in d["provenance"]["glitches"]}
    assert ("BIClong", "r_shoulder_elev", (0.525, 0.55)) in jumps
    assert ("TRIlong", "r_shoulder_elev", (0.725, 0.75)) in jumps
    assert all(g["mismatch"] > 1e-3 for g in d["provenance"]["glitches"])
    fits = {f["muscle"]: f for f in d["provenance"]["fits"]}
    assert fits["BIClong"]["dropped"] > 0 and fits["TRIlat"]["dropped"] == 0
    model_from_dict(d)          # a valid file


def test_missing_file_is_one_line(tmp_path):
    with pytest.raises(OsimImportError, match=r"nope.osim: cannot read"):
        import_osim(tmp_path / "nope.osim")


def test_locked_coordinate_is_held(tmp_path):
    """A locked coordinate is held at its default value ([locked]); here it is the only
    one, so the muscle crosses no free coordinate, which is refused in one line."""
    path = _tiny(tmp_path / "locked.osim")
    text = path.read_text()
    assert text.count("<range>-1 1</range>") == 1
    path.write_text(text.replace("<range>-1 1</range>", "<range>-1 1</range><locked>true</locked>"))
    with pytest.raises(OsimImportError, match=r"^/forceset/flexor: its path crosses no joint$"):
        import_osim(path)


def test_conditional_path_point_is_read_through_opensims_lengths(tmp_path):
    """A path point that exists only over part of a coordinate's range: OpenSim's lengths
    jump where it switches, the samples at the jumps are dropped and listed, and the fit
    follows OpenSim's path on each side."""
    path = _tiny(tmp_path / "via.osim")
    text = path.read_text()
    via = ('<ConditionalPathPoint name="via"><socket_parent_frame>/bodyset/link</socket_parent_frame>'
           '<location>0.02 -0.05 0</location><socket_coordinate>/jointset/hinge/hinge_q</socket_coordinate>'
           '<range>-0.5 0.5</range></ConditionalPathPoint>')
    i = text.index('<PathPoint name="insertion">')
    path.write_text(text[:i] + via + text[i:])
    d = import_osim(path, box={"hinge_q": (-0.45, 0.45)}, degree=6)
    m = model_from_dict(d, origin="via")
    om = osim.Model(str(path))
    s = om.initSystem()
    c, mu = om.getCoordinateSet().get(0), om.getMuscles().get(0)
    for q in np.linspace(-0.45, 0.45, 7):
        c.setValue(s, float(q), False)
        om.realizePosition(s)
        assert m.musculotendon_lengths([q])[0] == pytest.approx(mu.getLength(s), abs=1e-5)


def test_default_box_holds_the_default_pose_and_the_usable_range():
    """The range widened by BOX_MARGIN on both sides; a range wider than a turn
    is cut to pi either side of the default value, which is always inside."""
    box = default_box([{"name": "a", "q_rest": 0.3, "range": [-1.0, 2.0]},
                       {"name": "free", "q_rest": 1.0, "range": [-1e5, 1e5]}])
    assert box["a"] == (-1.0 - BOX_MARGIN, 2.0 + BOX_MARGIN)
    assert box["free"] == pytest.approx((1.0 - math.pi - BOX_MARGIN, 1.0 + math.pi + BOX_MARGIN))


@needs_arm26
def test_default_box_holds_arm26s_ik_motion():
    """Issue 17 #20: over the coordinate ranges (the old default), tracking arm26's
    IK motion left the box on its first ticks (r_elbow_flex starts at -0.00095
    rad, below its range's 0): path_extrapolated on 7 of 1,001 ticks. The default
    box, here put on the built-in's fitted paths, holds the whole run."""
    import json

    import nmsim
    from nmsim.simulation import status as st

    joints = model_to_dict(load_model("arm26"))["joints"]     # the importer's joints (test above)
    motion = str(ARM26.parent / "arm26_InverseKinematics.mot")
    old = nmsim.load_model("arm26").replace(path_box={j["name"]: tuple(j["range"]) for j in joints})
    new = nmsim.load_model("arm26").replace(path_box=default_box(joints))
    flags = {}
    for label, model in (("ranges", old), ("default", new)):
        ds = nmsim.track(model, motion, criterion="activation-squared")
        flags[label] = int(((ds.step_flags.values & st.FLAG_PATH_EXTRAPOLATED) != 0).sum())
        if label == "default":
            assert not any("path_extrapolated" in w for w in json.loads(ds.attrs["run_warnings"]))
            lo, hi = new.path_box[:, 0], new.path_box[:, 1]
            assert ((ds.q.values >= lo) & (ds.q.values <= hi)).all()
    assert flags["ranges"] > 0 and flags["default"] == 0, flags


@needs_arm26
def test_import_cli_says_one_line_per_muscle_about_path_jumps(tmp_path):
    """Issue 17 #20: not one warning per jump (736 for arm26 over its ranges), but
    one per muscle with the count and the worst jump."""
    out = tmp_path / "a.toml"
    res = CliRunner().invoke(cli, ["model", "import-osim", str(ARM26), "-o", str(out), "--degree", "3",
                                   "--box", "r_shoulder_elev=0.3:0.8", "--box", "r_elbow_flex=0:0.5",
                                   "--sampler", "grid"])
    assert res.exit_code == 0, res.output
    jumps = [ln for ln in res.output.splitlines() if "path jumps" in ln]
    glitches = load_model(str(out)).provenance["glitches"]
    per_muscle = {g["muscle"]: [] for g in glitches}
    for g in glitches:
        per_muscle[g["muscle"]].append(g)
    assert len(glitches) > len(per_muscle) == len(jumps) == 2          # BIClong and TRIlong
    for line, (muscle, gs) in zip(jumps, per_muscle.items()):
        worst = max(g["mismatch"] for g in gs)
        assert line.startswith(f"nmsim: warning: {muscle}: OpenSim's path jumps {len(gs)} times over the box, "
                               f"by up to {worst * 1e3:.3g} mm (between r_shoulder_elev = ")
    assert glitch_summary([]) == []
