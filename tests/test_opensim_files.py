"""OpenSim files in and out (nmsim.io.opensim_files): OpenSim's own files read
back, nmsim's files loaded by OpenSim itself (the independent oracle: opensim 4.x
TimeSeriesTable, Storage, StatesTrajectory with arm26.osim), exact round trips,
and one-line errors naming the file and line for every malformed case."""

import re
from pathlib import Path

import numpy as np
import pytest

import nmsim
from nmsim.errors import MotionFileError
from nmsim.io import opensim_files as of
from nmsim.models.loader import model_from_text, model_to_toml

ARM26 = Path("/work/shared/opensim/arm26")
SO = ARM26 / "static_optimization_test"
needs_data = pytest.mark.skipif(not ARM26.is_dir(), reason="OpenSim arm26 reference files not present")

JOINTS = {"shoulder": "r_shoulder_elev", "elbow": "r_elbow_flex"}
MUSCLES = ("TRIlong", "TRIlat", "TRImed", "BIClong", "BICshort", "BRA")


def arm26_named_model():
    """The paper's arm with arm26's coordinate and muscle names (as an OpenSim
    import names them: each joint after its coordinate)."""
    base = nmsim.load_model("rengifo2010")
    text = model_to_toml(base)
    for old, new in zip(base.muscle_names, MUSCLES):
        text = text.replace(f'"{old}"', f'"{new}"')
    for old, new in JOINTS.items():
        text = text.replace(f'name = "{old}"', f'name = "{new}"')
        text = re.sub(rf"(?<=[{{,] ){old}(?= = )", new, text)
    return model_from_text(text, origin="arm26-named rengifo2010")


@pytest.fixture(scope="module")
def model():
    return arm26_named_model()


@pytest.fixture(scope="module")
def result(model):
    return nmsim.simulate(model, criterion=21, duration=0.05)


# ------------------------------------------------------------ OpenSim's files
@needs_data
def test_reads_ik_mot_in_degrees(model):
    ds = of.read_motion(ARM26 / "arm26_InverseKinematics.mot", model)
    tab = of.read_sto(ARM26 / "arm26_InverseKinematics.mot")
    assert tab.in_degrees and tab.metadata["version"] == 1 and ds.sizes["time"] == 121
    np.testing.assert_allclose(ds.q.values, np.deg2rad(tab.data), rtol=0, atol=1e-15)
    assert set(ds.data_vars) == {"q"}


@needs_data
def test_reads_cmc_states_3x_names(model):
    ds = of.read_motion(ARM26 / "std_arm26_CMC_states.sto", model)
    tab = of.read_sto(ARM26 / "std_arm26_CMC_states.sto")
    assert not tab.in_degrees
    np.testing.assert_array_equal(ds.qdot.sel(joint="r_elbow_flex").values, tab.column("r_elbow_flex_u"))
    np.testing.assert_array_equal(ds.fiber_length.sel(muscle="BRA").values, tab.column("BRA.fiber_length"))
    np.testing.assert_array_equal(ds.activation.sel(muscle="TRIlong").values, tab.column("TRIlong.activation"))
    assert not np.isnan(ds.q.values).any()


@needs_data
def test_reads_static_optimization_files(model):
    act = of.read_motion(SO / "std_arm26_StaticOptimization_activation.sto", model)
    force = of.read_motion(SO / "std_arm26_StaticOptimization_force.sto", model)
    assert act.muscle_value.shape == (121, 6) and float(force.muscle_value.max()) > 10.0
    ik = SO / "arm26_InverseKinematics.mot"       # SIMM header, no version: degrees, marker columns
    with pytest.raises(MotionFileError, match=r"arm26_InverseKinematics\.mot:12: column 'r_acromion_tx'"):
        of.read_motion(ik, model)
    ds = of.read_motion(ik, model, unknown="ignore")
    assert len(ds.attrs["ignored_columns"]) == 9
    np.testing.assert_allclose(ds.q.values[:, 1], np.deg2rad(of.read_sto(ik).column("r_elbow_flex")))
    idt = of.read_sto(SO / "std_arm26_InverseDynamics.sto")
    assert idt.labels == ("r_shoulder_elev_moment", "r_elbow_flex_moment") and idt.time[0] < 0


def test_coordinate_joint_names_both_match(tmp_path, model):
    """A 4.x path with the OpenSim joint, the coordinate alone, or the nmsim joint name."""
    p = tmp_path / "m.sto"
    p.write_text("x\nversion=1\nnRows=2\nnColumns=3\ninDegrees=no\nendheader\n"
                 "time\t/jointset/r_shoulder/r_shoulder_elev/value\t/jointset/r_elbow/elbowcoord/speed\n"
                 "0\t0.1\t0.2\n0.01\t0.3\t0.4\n")
    ds = of.read_motion(p, model, coordinates={"r_elbow_flex": "/jointset/r_elbow/elbowcoord"})
    assert ds.q.values[:, 0].tolist() == [0.1, 0.3] and ds.qdot.values[:, 1].tolist() == [0.2, 0.4]
    with pytest.raises(MotionFileError, match=r"m\.sto:7: column '/jointset/r_elbow/elbowcoord/speed'"):
        of.read_motion(p, model)


# ------------------------------------------------------------ nmsim -> OpenSim
@needs_data
def test_states_load_in_opensim(tmp_path, result, model):
    opensim = pytest.importorskip("opensim")
    path = of.write_states(result, tmp_path / "states.sto",
                           coordinates=of.coordinate_paths(ARM26 / "arm26.osim"))
    table = opensim.TimeSeriesTable(str(path))
    labels = list(table.getColumnLabels())
    assert labels[0] == "/jointset/r_shoulder/r_shoulder_elev/value" and len(labels) == 16
    col = table.getDependentColumn("/forceset/BRA/fiber_length").to_numpy()
    np.testing.assert_allclose(col, result.fiber_length_norm.sel(muscle="BRA").values * model.lo[5], rtol=1e-15)
    sto = opensim.Storage(str(path))
    assert sto.getSize() == result.sizes["time"] and not sto.isInDegrees()
    osim = opensim.Model(str(ARM26 / "arm26.osim"))
    osim.initSystem()
    traj = opensim.StatesTrajectory.createFromStatesTable(osim, table)
    assert traj.getSize() == result.sizes["time"]
    state = traj.get(traj.getSize() - 1)
    elbow = osim.getCoordinateSet().get("r_elbow_flex")
    assert elbow.getValue(state) == pytest.approx(float(result.q.values[-1, 1]), abs=1e-15)
    assert elbow.getSpeedValue(state) == pytest.approx(float(result.qdot.values[-1, 1]), abs=1e-15)


@needs_data
def test_controls_and_forces_load_in_opensim(tmp_path, result):
    opensim = pytest.importorskip("opensim")
    c = opensim.TimeSeriesTable(str(of.write_controls(result, tmp_path / "controls.sto")))
    np.testing.assert_array_equal(c.getDependentColumn("/forceset/TRIlong").to_numpy(),
                                  result.excitation.sel(muscle="TRIlong").values)
    f = opensim.Storage(str(of.write_forces(result, tmp_path / "forces.sto")))
    assert f.getColumnLabels().get(1) == "TRIlong" and f.getSize() == result.sizes["time"]


def test_round_trip_is_exact(tmp_path, result, model):
    path = of.write_states(result, tmp_path / "s.sto")       # default /jointset/<name>/<name>/
    back = of.read_motion(path, model)
    for var in ("q", "qdot", "activation"):
        np.testing.assert_allclose(back[var].values, result[var].values, rtol=0, atol=1e-12)
        assert np.array_equal(back[var].values, result[var].values)      # %.17g: bit for bit
    np.testing.assert_allclose(back.fiber_length.values, result.fiber_length_norm.values * model.lo, atol=1e-12)
    np.testing.assert_array_equal(back.time.values, result.time.values)
    f = of.read_motion(of.write_forces(result, tmp_path / "f.sto"), model)
    np.testing.assert_array_equal(f.muscle_value.values, result.force.values)
    with pytest.raises(FileExistsError):
        of.write_forces(result, tmp_path / "f.sto")


# ------------------------------------------------------------ malformed files
GOOD_HEAD = "t\nversion=1\nnRows=3\nnColumns=3\ninDegrees=no\nendheader\ntime\tr_shoulder_elev\tr_elbow_flex\n"
GOOD_ROWS = "0\t0\t0\n0.01\t0.1\t0.2\n0.02\t0.2\t0.3\n"


@pytest.mark.parametrize("text, line, words", [
    (GOOD_HEAD.replace("nRows=3", "nRows=three") + GOOD_ROWS, 3, "nRows must be an integer"),
    (GOOD_HEAD.replace("inDegrees=no", "inDegrees=maybe") + GOOD_ROWS, 5, "inDegrees must be yes or no"),
    (GOOD_HEAD.replace("version=1", "version=x") + GOOD_ROWS, 2, "version must be an integer"),
    (GOOD_HEAD.replace("endheader\n", "") + GOOD_ROWS, 9, "no 'endheader'"),
    (GOOD_HEAD.replace("nColumns=3", "nColumns=4") + GOOD_ROWS, 4, "header says 4 columns"),
    (GOOD_HEAD.replace("nRows=3", "nRows=5") + GOOD_ROWS, 3, "header says 5 rows"),
    (GOOD_HEAD.replace("time\t", "t\t") + GOOD_ROWS, 7, "first column must be 'time'"),
    (GOOD_HEAD + "0\t0\t0\n0.01\t0.1\n0.02\t0.2\t0.3\n", 9, "row has 2 values"),
    (GOOD_HEAD + "0\t0\t0\n0.01\tx\t0.2\n0.02\t0.2\t0.3\n", 9, "'r_shoulder_elev' is not a number"),
    (GOOD_HEAD + "0\t0\t0\n0.02\t0.1\t0.2\n0.02\t0.2\t0.3\n", 10, "time must increase"),
    (GOOD_HEAD + "0\t0\t0\n0.03\t0.1\t0.2\n0.02\t0.2\t0.3\n", 10, "time must increase"),
    (GOOD_HEAD.replace("r_elbow_flex\n", "r_wrist\n") + GOOD_ROWS, 7, "column 'r_wrist' matches no joint"),
    (GOOD_HEAD.replace("r_elbow_flex\n", "r_shoulder_elev\n") + GOOD_ROWS, 7, "appears twice"),
])
def test_malformed_one_line_error(tmp_path, model, text, line, words):
    p = tmp_path / "bad.sto"
    p.write_text(text)
    with pytest.raises(MotionFileError) as info:
        of.read_motion(p, model)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"{p}:{line}: ") and words in msg, msg
    assert info.value.line == line and info.value.path == str(p)


def test_csv_errors_and_reading(tmp_path, model):
    p = tmp_path / "m.csv"
    p.write_text("time,r_shoulder_elev,r_elbow_flex\n0,0,0\n0.01,0.1,0.2\n0.005,0.2,0.3\n")
    with pytest.raises(MotionFileError, match=r"m\.csv:4: time must increase"):
        of.read_motion(p, model)
    p.write_text("time,r_shoulder_elev,r_elbow_flex\n0,0,0\n0.01,0.1,0.2\n")
    assert of.read_motion(p, model).q.values.tolist() == [[0, 0], [0.1, 0.2]]


def test_numbers_parse_as_python_floats(tmp_path):
    """The rows' one-pass parse (numpy's C parser) gives each token's Python float() bit for
    bit: random values of every magnitude written as OpenSim (%.10f), repr, %e, with a '+'
    sign, nan and inf; and OpenSim's own RRA file, token by token."""
    rng = np.random.default_rng(3)
    vals = rng.standard_normal((200, 3)) * 10.0 ** rng.integers(-12, 12, (200, 3))
    fmts = ["%.10f", "%r", "%.17e", "%+.6g", "%.3E"]
    rows = []
    for k, (a, b, c) in enumerate(vals):
        f = fmts[k % len(fmts)]
        b_txt = "nan" if k == 7 else "-inf" if k == 8 else (f % b if f != "%r" else repr(float(b)))
        rows.append(f"{k * 0.01!r}\t{(f % a) if f != '%r' else repr(float(a))}\t{b_txt}")
    p = tmp_path / "many.sto"
    p.write_text(GOOD_HEAD.replace("nRows=3", f"nRows={len(rows)}") + "\n".join(rows) + "\n")
    tab = of.read_sto(p)
    want = np.array([[float(t) for t in r.split()] for r in rows])
    assert np.array_equal(np.column_stack([tab.time, tab.data]), want, equal_nan=True)
    rra = Path("/work/shared/opensim/gait10dof18musc/RRA/subject_adjusted_Kinematics_q.sto")
    if rra.is_file():
        lines = rra.read_text().splitlines()
        body = [ln.split() for ln in lines[lines.index("endheader") + 2:] if ln.strip()]
        with pytest.warns(UserWarning, match="repeat the row before"):
            tab = of.read_sto(rra)
        want = np.array([[float(t) for t in r] for r in body])
        keep = np.ones(len(body), dtype=bool)
        keep[1:] = ~((want[1:, 0] == want[:-1, 0]))
        assert np.array_equal(np.column_stack([tab.time, tab.data]), want[keep])


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such file"):
        of.read_sto(tmp_path / "nope.mot")
