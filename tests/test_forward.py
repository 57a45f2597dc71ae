"""Open-loop forward dynamics (:func:`nmsim.forward`) against OpenSim 4.6's own forward run.

The reference is ``shared/opensim/reference-4.6/arm26_forward.csv``: OpenSim's
Manager (RungeKuttaMerson, accuracy 1e-8) on arm26 from q = (0, 1) rad at rest,
fibers equilibrated, excitations 0.3 (triceps) and 0.4 (biceps, brachialis)
held for 1 s (the folder's README, section 4). No opensim is needed here.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

import nmsim
from nmsim.errors import OptionValueError
from nmsim.simulation import status as st

REF = Path(__file__).resolve().parents[2] / "shared" / "opensim" / "reference-4.6" / "arm26_forward.csv"
if not REF.exists():   # the checkout may sit elsewhere than next to shared/
    REF = Path("/work/shared/opensim/reference-4.6/arm26_forward.csv")
EXCITATION = {"TRIlong": 0.3, "TRIlat": 0.3, "TRImed": 0.3, "BIClong": 0.4, "BICshort": 0.4, "BRA": 0.4}


def _reference():
    with open(REF, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


@pytest.fixture(scope="module")
def ref():
    return _reference()


@pytest.fixture(scope="module")
def run():
    return nmsim.forward("arm26", excitation=EXCITATION, duration=1.0, q0=[0.0, 1.0], save_rate=200.0)


def test_forward_matches_opensim_activations_whole_second(run, ref):
    """Activations over the whole second within 1e-3 (issue 9 table)."""
    model = nmsim.load_model("arm26")
    assert run.attrs["run_status"] == "completed"
    np.testing.assert_allclose(run.time.values, ref["time"], atol=1e-12)
    for i, m in enumerate(model.muscle_names):
        assert np.max(np.abs(run.activation.values[:, i] - ref[f"{m}_activation"])) <= 1e-3
        assert np.all(run.excitation.values[:, i] == EXCITATION[m])


def test_forward_matches_opensim_first_tenth(run, ref):
    """First 0.1 s: joint angles within 0.01 rad, tendon forces within 2 % of
    the maximal isometric force (issue 9 table)."""
    model = nmsim.load_model("arm26")
    first = ref["time"] <= 0.1 + 1e-12
    assert first.sum() == 21
    for j, col in enumerate(("q_shoulder", "q_elbow")):
        assert np.max(np.abs(run.q.values[first, j] - ref[col][first])) <= 0.01
    for i, m in enumerate(model.muscles):
        fo = m.params["max_isometric_force"]
        err = np.abs(run.force.values[first, i] - ref[f"{m.name}_tendon_force"][first])
        assert np.max(err) <= 0.02 * fo, (m.name, np.max(err) / fo)


def test_forward_initial_equilibrium_matches_opensim(run, ref):
    """The fibers start in static equilibrium as OpenSim's equilibrateMuscles:
    the fiber lengths at t = 0 agree to 0.1 mm (the path fit's lmt error is <= 0.07 mm)."""
    model = nmsim.load_model("arm26")
    for i, m in enumerate(model.muscles):
        lm = run.fiber_length_norm.values[0, i] * m.params["optimal_fiber_length"]
        assert abs(lm - ref[f"{m.name}_fiber_length"][0]) <= 1e-4, m.name


def test_forward_stays_in_path_box_and_reports_nothing(run):
    """The reference swing stays inside arm26's path box: no path_extrapolated flag, no warning."""
    assert not np.any(run.step_flags.values & st.FLAG_PATH_EXTRAPOLATED)
    assert json.loads(run.attrs["run_warnings"]) == []


def test_forward_flags_leaving_the_path_box():
    """Starting outside the box sets path_extrapolated on every step and says so in run_warnings."""
    model = nmsim.load_model("arm26")
    q0 = [model.path_box[0, 1] + 0.05, 1.0]
    ds = nmsim.forward(model, excitation=0.05, duration=0.01, q0=q0)
    assert np.all(ds.step_flags.values & st.FLAG_PATH_EXTRAPOLATED)
    assert any("path_extrapolated" in w for w in json.loads(ds.attrs["run_warnings"]))


def test_forward_split_converges_to_radau():
    """The compiled split integrator against scipy's Radau (rtol 1e-10) on the
    same plant, over 20 ms of arm26: first order (the error halves with the
    step) and, at the default step, angles within 5e-4 rad and forces within
    0.1 % of fo; the activation is solved exactly by both."""
    kw = dict(excitation=EXCITATION, duration=0.02, q0=[0.0, 1.0], save_rate=1000.0)
    ref = nmsim.forward("arm26", integrator="radau", dt=1e-4, **kw)
    fo = np.array([m.params["max_isometric_force"] for m in nmsim.load_model("arm26").muscles])
    errs = []
    for dt in (1e-4, 5e-5):
        a = nmsim.forward("arm26", dt=dt, **kw)
        errs.append(np.max(np.abs(a.q.values - ref.q.values)))
        if dt == 1e-4:
            assert errs[0] <= 5e-4
            assert np.max(np.abs(a.force.values - ref.force.values) / fo) <= 1e-3
            assert np.max(np.abs(a.activation.values - ref.activation.values)) <= 1e-9
    assert 1.7 <= errs[0] / errs[1] <= 2.3, errs


def test_forward_excitation_forms_agree():
    """A number, a dict, a (time x muscle) array and a callable giving the same
    excitations give the same run, bit for bit."""
    model = nmsim.load_model("arm26")
    kw = dict(duration=0.01, q0=[0.1, 0.8])
    names = model.muscle_names
    u = np.array([EXCITATION[m] for m in names])
    base = nmsim.forward(model, excitation=EXCITATION, **kw)
    for exc, extra in ((list(u), {}), (lambda t: u, {}),
                       (np.tile(u, (3, 1)), {"excitation_time": [0.0, 0.005, 0.01]})):
        other = nmsim.forward(model, excitation=exc, **kw, **extra)
        np.testing.assert_array_equal(other.q.values, base.q.values)


def test_forward_rising_excitation_raises_activation():
    """A callable excitation that steps up at 5 ms, on the paper's arm: the
    activation is flat before and follows (1)'s closed form after."""
    ds = nmsim.forward("rengifo2010", excitation=lambda t: np.full(6, 0.05 if t < 0.005 else 0.6),
                       duration=0.02, q0=[0.3, 0.5], save_rate=1000.0)
    a = ds.activation.values
    t = ds.time.values
    tau_a = nmsim.load_model("rengifo2010").tau_a
    after = t >= 0.005
    assert np.all(np.abs(a[~after] - 0.05) < 1e-12)
    exact = 0.6 - 0.55 * np.exp(-(t[after, None] - 0.005) / tau_a)     # (1) solved in closed form
    assert np.max(np.abs(a[after] - exact)) < 1e-9


@pytest.mark.parametrize("kwargs,words", [
    (dict(excitation=1.5), ["[0, 1]"]),
    (dict(excitation=[0.1, 0.2]), ["2 values", "6 muscles"]),
    (dict(excitation={"TRIlong": 0.1}), ["missing"]),
    (dict(excitation=np.zeros((3, 6))), ["excitation_time"]),
    (dict(excitation=0.1, duration=-1.0), ["duration"]),
    (dict(excitation=0.1, save_rate=3000.0), ["save_rate"]),
    (dict(excitation=0.1, integrator="euler"), ["integrator"]),
    (dict(excitation=0.1, q0=[0.0, 0.1, 0.2]), ["q0"]),
])
def test_forward_bad_input_is_one_line(kwargs, words):
    kw = dict(duration=0.01)
    kw.update(kwargs)
    with pytest.raises(OptionValueError) as exc:
        nmsim.forward("arm26", **kw)
    msg = str(exc.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg


def test_forward_cli_writes_netcdf_and_sto_that_opensim_labels(tmp_path):
    """``nmsim forward`` writes FILE.nc and, with --sto, states labelled with
    arm26's own OpenSim coordinate paths; a bad excitation is one line, exit 2."""
    from click.testing import CliRunner

    from nmsim.cli.main import cli
    from nmsim.io.opensim_files import read_sto

    out = tmp_path / "fw.nc"
    spec = ",".join(f"{k}={v}" for k, v in EXCITATION.items())
    res = CliRunner().invoke(cli, ["forward", "--excitation", spec, "--duration", "0.05", "--q0", "0,1",
                                   "--out", str(out), "--sto", str(tmp_path / "fw")])
    assert res.exit_code == 0, res.output
    assert "run status: completed" in res.output
    ds = nmsim.read_netcdf(out)
    assert ds.sizes["time"] == 11
    labels = read_sto(tmp_path / "fw_states.sto").labels
    assert "/jointset/r_elbow/r_elbow_flex/value" in labels
    bad = CliRunner().invoke(cli, ["forward", "--excitation", "1.5", "--duration", "0.05",
                                   "--out", str(tmp_path / "bad.nc")])
    assert bad.exit_code == 2
    assert not (tmp_path / "bad.nc").exists()
