"""nmsim.track and ``nmsim track``: the closed loop tracking OpenSim's arm26 IK
motion (every built-in criterion, and the motion with 0.002 rad of noise), the
time span and offset, the OpenSim files written, and one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import nmsim
from nmsim.analysis.track import ARM26_IK, TRACK_GAINS, sto_paths
from nmsim.control.force_sharing.criteria import CRITERIA
from nmsim.control.trajectory import MeasuredTrajectory
from nmsim.io.opensim_files import read_sto

pytestmark = pytest.mark.skipif(not Path(ARM26_IK).is_file(), reason=f"{ARM26_IK} not available")

#: "Without fallback on most ticks": at most this fraction of the ticks fell back
#: (measured: 0 on every criterion, noisy or not, with the default gains).
FALLBACK_FRACTION_MAX = 0.05
#: Tracking error against the filtered motion with the default gains, rad (measured on
#: the clean motion: max 2.8 mrad elbow for sum a^2, up to 6.1 mrad for (21); noisy: 2.6-2.8 mrad).
ERROR_MAX = 0.010
#: Noise added to the motion's angles, rad (docs/opensim_files.md's case).
NOISE_RAD = 0.002
#: The noisy run against the noise-free filtered motion, rad: the tracking error plus
#: what the 6 Hz filter lets through of the noise (<= 0.003 rad, docs/opensim_files.md).
NOISY_VS_CLEAN_MAX = 0.008


@pytest.fixture(scope="module")
def arm26():
    return nmsim.load_model("arm26")


def _fallback_fraction(ds):
    return float(ds.attrs["qp_fallback_fraction"])


def _noisy_copy(path, out, seed):
    """The .mot at ``path`` with NOISE_RAD of Gaussian noise on every angle (the file is
    in degrees), header kept, written to ``out``."""
    tab = read_sto(path)
    lines = Path(path).read_text().splitlines()
    header = lines[:lines.index("endheader") + 2]   # through the label row
    rng = np.random.default_rng(seed)
    scale = np.degrees(NOISE_RAD) if tab.in_degrees else NOISE_RAD
    data = tab.data + scale * rng.standard_normal(tab.data.shape)
    rows = ["\t".join(f"{v:.10f}" for v in (t, *row)) for t, row in zip(tab.time, data)]
    Path(out).write_text("\n".join(header + rows) + "\n")
    return out


@pytest.mark.parametrize("criterion", list(CRITERIA))
def test_every_builtin_criterion_tracks_the_ik_motion(arm26, criterion):
    ds = nmsim.track(arm26, ARM26_IK, criterion=criterion)
    assert ds.attrs["run_status"] == "completed"
    assert ds.sizes["time"] == 1001 and ds.time.values[-1] == pytest.approx(1.0)
    assert _fallback_fraction(ds) <= FALLBACK_FRACTION_MAX
    err = np.abs(ds.q.values - ds.q_des.values)
    assert err.max() < ERROR_MAX
    assert json.loads(ds.attrs["tracking_error_max"])["r_elbow_flex"] == pytest.approx(err[:, 1].max())
    # the envelope is in the result, and the forces stay within it
    assert {"force_min", "force_max"} <= set(ds.data_vars)
    assert np.all(ds.force.values <= ds.force_max.values * 1.01 + 1.0)


def test_defaults_and_attrs(arm26):
    ds = nmsim.track(arm26, ARM26_IK)
    settings = json.loads(ds.attrs["settings"])
    assert settings["kp_per_s2"] == [TRACK_GAINS["kp"]] * 2 and settings["kf_per_s"] == TRACK_GAINS["kf"]
    assert "qdot = qdot_des(0)" in settings["initial_state"]   # starts with the motion's velocity
    assert ds.attrs["analysis"] == "track" and ds.attrs["motion_file"] == str(ARM26_IK)
    assert ds.attrs["cutoff_hz"] == 6.0 and ds.attrs["time_offset_s"] == 0.0
    ik = MeasuredTrajectory.from_file(ARM26_IK, arm26)
    np.testing.assert_allclose(ds.q_des.values, ik.evaluate(ds.time.values)[0], atol=1e-12)
    np.testing.assert_allclose(ds.qdot.values[0], ik.evaluate([0.0])[1][0], atol=1e-12)
    # the chosen gains beat the paper's kf = 10 by far (docs/opensim.md)
    assert float(np.abs(ds.q - ds.q_des).max()) < 0.005


def test_noisy_motion(arm26, tmp_path):
    clean = MeasuredTrajectory.from_file(ARM26_IK, arm26)
    for seed in (1, 2):
        noisy = _noisy_copy(ARM26_IK, tmp_path / f"noisy{seed}.mot", seed)
        ds = nmsim.track(arm26, noisy)
        assert ds.attrs["run_status"] == "completed"
        assert _fallback_fraction(ds) <= FALLBACK_FRACTION_MAX
        assert float(np.abs(ds.q - ds.q_des).max()) < ERROR_MAX
        assert float(np.sqrt(((ds.q - ds.q_des) ** 2).mean())) < ERROR_MAX / 2
        away = np.abs(ds.q.values - clean.evaluate(ds.time.values)[0]).max()
        assert away < NOISY_VS_CLEAN_MAX


def test_span_and_time_offset(arm26):
    ds = nmsim.track(arm26, ARM26_IK, t_start=0.25, t_end=0.7505, save_every=2)
    assert ds.attrs["time_offset_s"] == 0.25 and ds.attrs["t_end"] == pytest.approx(0.75)
    assert ds.time.values[0] == 0.0 and ds.time.values[-1] == pytest.approx(0.5)   # whole steps within
    ik = MeasuredTrajectory.from_file(ARM26_IK, arm26)
    np.testing.assert_allclose(ds.q_des.values, ik.evaluate(ds.time.values + 0.25)[0], atol=1e-12)
    assert ds.attrs["run_status"] == "completed" and _fallback_fraction(ds) == 0.0
    unfiltered = nmsim.track(arm26, ARM26_IK, cutoff_hz=None, t_end=0.05)
    assert unfiltered.attrs["cutoff_hz"] == 0.0


@pytest.mark.parametrize("kwargs, exc, words", [
    ({"t_start": 0.8, "t_end": 0.5}, ValueError, "t_start (0.8 s) must be before t_end (0.5 s)"),
    ({"t_start": 0.5, "t_end": 0.5004}, ValueError, "0.5-0.5004 s, holds no whole control step"),
    ({"t_end": 3.0}, ValueError, "t_end (3 s) must lie within the motion"),
    ({"t_start": "0"}, TypeError, "t_start must be a finite number"),
    ({"duration": 1.0}, TypeError, "sets duration from the motion"),
    ({"trajectory": None}, TypeError, "sets trajectory"),
    ({"kpp": 1.0}, TypeError, "unexpected keyword argument 'kpp'"),
    ({"cutoff_hz": -1.0}, ValueError, "cutoff_hz must be > 0"),
    ({"kf": 0.0}, ValueError, "kf must be a finite number > 0"),
    ({"control_rate": -5.0}, ValueError, "control_rate"),
    ({"reserve_cover": 1.5}, ValueError, "reserve_cover must be a number in [0, 1]"),
    ({"reserve_cover": float("nan")}, ValueError, "reserve_cover must be a number in [0, 1]"),
    ({"reserve_cover": True}, ValueError, "reserve_cover must be a number in [0, 1]"),
    ({"reserve_cover": 1.0}, ValueError, "needs coordinate actuators (reserves)"),   # arm26 has none
])
def test_bad_arguments(arm26, kwargs, exc, words):
    with pytest.raises(exc, match=None) as info:
        nmsim.track(arm26, ARM26_IK, **kwargs)
    assert words in str(info.value)


def test_bad_motion(arm26, tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        nmsim.track(arm26, tmp_path / "nope.mot")
    with pytest.raises(TypeError, match="motion must be a motion file"):
        nmsim.track(arm26, 3.0)
    bad = tmp_path / "bad.mot"
    bad.write_text("x\nversion=1\nnRows=2\nnColumns=2\ninDegrees=yes\nendheader\ntime\tr_elbow_flex\n0\t1\n")
    with pytest.raises(OSError, match="bad.mot"):
        nmsim.track(arm26, bad)


# ---------------------------------------------------------------- the command
def _cli(capsys, *args):
    from nmsim.cli.main import main

    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def _one_error_line(err, words):
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("nmsim: error: ") and "Traceback" not in err, err
    assert words in lines[0], err


def test_cli_writes_netcdf_and_sto(capsys, tmp_path):
    out, prefix = tmp_path / "run.nc", tmp_path / "run"
    rc, text, err = _cli(capsys, "track", "--model", "arm26", "--motion", ARM26_IK, "--criterion",
                         "activation-squared", "--t-start", "0.2", "--t-end", "0.6", "--out", out, "--sto", prefix)
    assert rc == 0, err
    assert "r_elbow_flex" in text and "tracking error max" in text and "run status: completed" in text
    ds = nmsim.read_netcdf(out)
    assert ds.attrs["time_offset_s"] == pytest.approx(0.2) and ds.sizes["time"] == 401
    files = sto_paths(prefix)
    states = read_sto(files["states"])
    np.testing.assert_allclose(states.time, ds.time.values + 0.2)   # in the motion's time
    np.testing.assert_array_equal(states.column("/jointset/r_elbow/r_elbow_flex/value"),
                                  ds.q.sel(joint="r_elbow_flex").values)
    np.testing.assert_array_equal(read_sto(files["controls"]).column("/forceset/BRA"),
                                  ds.excitation.sel(muscle="BRA").values)
    np.testing.assert_array_equal(read_sto(files["forces"]).column("BIClong"), ds.force.sel(muscle="BIClong").values)

    osim = pytest.importorskip("opensim")
    table = osim.TimeSeriesTable(str(files["states"]))
    assert table.getNumRows() == 401
    assert "/forceset/TRIlong/activation" in list(table.getColumnLabels())
    assert osim.TimeSeriesTable(str(files["forces"])).getNumColumns() == 6

    # an existing target is refused before any work, whichever it is
    rc, _, err = _cli(capsys, "track", "--motion", ARM26_IK, "--out", tmp_path / "new.nc", "--sto", prefix)
    assert rc == 2 and not (tmp_path / "new.nc").exists()
    _one_error_line(err, "run_states.sto exists; pass --force")


@pytest.mark.parametrize("args, words", [
    (["--motion", "nope.mot"], "--motion: nope.mot does not exist"),
    (["--motion", ARM26_IK, "--t-start", "2"], "--t-start (2 s) must lie within the motion"),
    (["--motion", ARM26_IK, "--kf", "-3"], "--kf must be a finite number > 0"),
    (["--motion", ARM26_IK, "--kp", "a,b"], "--kp must be a number"),
    (["--motion", ARM26_IK, "--cutoff", "abc"], "--cutoff must be a frequency"),
    (["--motion", ARM26_IK, "--criterion", "99"], "--criterion: unknown criterion '99'"),
    (["--motion", ARM26_IK, "--start", "later"], "track:"),
    (["--motion", ARM26_IK, "--reserve-cover", "-0.5"], "--reserve-cover must be a number in [0, 1]"),
    (["--motion", ARM26_IK, "--reserve-cover", "1"], "needs coordinate actuators (reserves)"),
    (["--out-file", "x"], "track:"),
])
def test_cli_bad_input_is_one_line(capsys, tmp_path, args, words):
    rc, _, err = _cli(capsys, "track", *(["--out", tmp_path / "x.nc"] if "--out-file" not in args else []), *args)
    assert rc == 2
    _one_error_line(err, words)
    assert not (tmp_path / "x.nc").exists()


# ---------------------------------------------------------------- the benchmark
def test_benchmark_table_from_made_up_numbers():
    """benchmarks/opensim.py (not installed) imports, and builds its one table from
    measurements; the real numbers are docs/opensim.md's."""
    import importlib.util

    path = Path(__file__).resolve().parent.parent / "benchmarks" / "opensim.py"
    spec = importlib.util.spec_from_file_location("benchmarks_opensim", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    r = {"so_ms_per_frame": [5.0, 6.0], "nso_ms_per_frame": [0.05, 0.05], "nso_kernel_ms_per_frame": 0.004,
         "cmc_s_per_s": [25.0], "track_ms_per_s": [20.0, 30.0], "track_kernel_ms_per_s": 18.0,
         "cmc_span": (0.03, 0.99), "cmc_err_max": np.array([7e-4, 3e-3]), "cmc_err_rms": np.array([4e-4, 1.7e-3]),
         "track_err_max": np.array([5e-4, 2.8e-3]), "track_err_rms": np.array([3e-4, 2e-3]),
         "so_da_rms": np.full(6, 0.001), "so_da_max": np.full(6, 0.004),
         "track_da_rms": np.full(6, 0.01), "track_da_max": np.full(6, 0.03)}
    lines = bench.table_lines(r)
    text = "\n".join(lines)
    assert len(lines) == 2 + 2 + 1 + 2 + 12
    assert "110x faster (median)" in text and ">= 100x: met" in text
    assert "1000x faster (median)" in text and ">= 1000x: met" in text
    assert "RMS <= CMC's: met" in text and "RMS <= CMC's: not met" in text   # shoulder met, elbow not
    assert text.count("RMS <= 0.02: met") == 6


def test_track_default_step_is_converged():
    """track integrates at h = 0.5 ms (TRACK_SUBSTEPS = 2). With track's default gains and
    either force bound its joint angles are within 0.2 mrad of a run at 40 substeps and the
    difference shrinks with the step (first order: 0.094 mrad at 2 substeps, 0.032 at 10,
    measured with the reachable bounds); its tracking RMS is within 20 % of the 40-substep
    run's. With the reachable bounds the activations away from the motion's last 0.1 s are
    within 0.01 of it; in that last 0.1 s, where the IK motion's filtered end moves fastest,
    the split between the twin triceps heads (TRIlat, TRImed) depends on which head's bound
    is active and differs by up to 0.04 at every step tried (1-20 substeps), while the joint
    angles stay converged. (With (12) at these gains the split differs by 0.022 already
    before 0.9 s, measured: another reason for the reachable default.)"""
    from nmsim.analysis.track import ARM26_IK, TRACK_ENVELOPE, TRACK_SUBSTEPS

    assert TRACK_SUBSTEPS == 2 and TRACK_ENVELOPE == "reachable"
    m = nmsim.load_model("arm26")
    for envelope in ("instantaneous", "reachable"):
        runs = {s: nmsim.track(m, ARM26_IK, substeps=s, envelope=envelope) for s in (2, 10, 40)}
        assert json.loads(runs[2].attrs["settings"])["substeps"] == 2
        dq = {s: np.max(np.abs(runs[s].q.values - runs[40].q.values)) for s in (2, 10)}
        assert dq[2] <= 2e-4 and dq[10] < dq[2], (envelope, dq)
        rms = {s: max(json.loads(runs[s].attrs["tracking_error_rms"]).values()) for s in (2, 40)}
        assert abs(rms[2] - rms[40]) <= 0.2 * rms[40], (envelope, rms)
        if envelope == "reachable":
            early = runs[2].time.values < 0.9
            da = np.abs(runs[2].activation.values - runs[40].activation.values)
            assert da[early].max() <= 0.01, da[early].max()
