"""MeasuredTrajectory: measured coordinates filtered as OpenSim's tools filter
them (checked against opensim.Storage's own pad + lowpassIIR, the independent
oracle), bounded derivatives under measurement noise, the trajectory contract,
and files given to nmsim.simulate and ``nmsim simulate --trajectory``."""

from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import make_interp_spline

import nmsim
from nmsim.control.trajectory import MeasuredTrajectory, SampledTrajectory, lowpass_opensim
from nmsim.errors import MotionFileError
from nmsim.io.opensim_files import read_sto

IK = Path("/work/shared/opensim/arm26/arm26_InverseKinematics.mot")
needs_data = pytest.mark.skipif(not IK.is_file(), reason="OpenSim arm26 reference files not present")
#: Measurement noise of the test, rad (about 0.1 deg: a good IK solution).
NOISE = 0.002


def write_mot(path, time, q_deg, labels):
    head = (f"noisy\nversion=1\nnRows={time.size}\nnColumns={len(labels) + 1}\ninDegrees=yes\nendheader\n"
            + "\t".join(["time", *labels]) + "\n")
    rows = "\n".join("\t".join("%.17g" % v for v in row) for row in np.column_stack([time, q_deg]))
    Path(path).write_text(head + rows + "\n")
    return path


def opensim_filtered(path, cutoff_hz):
    """OpenSim's AnalyzeTool filtering: Storage.pad(size/2) then lowpassIIR."""
    opensim = pytest.importorskip("opensim")
    s = opensim.Storage(str(path))
    s.pad(s.getSize() // 2)
    s.lowpassIIR(cutoff_hz)
    t = opensim.ArrayDouble()
    s.getTimeColumn(t)
    labels = s.getColumnLabels()
    cols = []
    for i in range(1, labels.getSize()):
        a = opensim.ArrayDouble()
        s.getDataColumn(labels.get(i), a, -1e30)
        cols.append([a.get(k) for k in range(a.getSize())])
    return np.array([t.get(k) for k in range(t.getSize())]), np.array(cols).T


@pytest.fixture(scope="module")
def noisy():
    tab = read_sto(IK)
    q = np.deg2rad(tab.data)
    return tab.time, q, q + NOISE * np.random.default_rng(0).standard_normal(q.shape)


@needs_data
@pytest.mark.parametrize("cutoff", [6.0, 3.0, 15.0])
def test_filter_matches_opensim(tmp_path, noisy, cutoff):
    t, _, qn = noisy
    path = write_mot(tmp_path / "noisy.mot", t, np.rad2deg(qn), ["r_shoulder_elev", "r_elbow_flex"])
    grid_os, q_os = opensim_filtered(path, cutoff)
    tr = MeasuredTrajectory.from_file(path, cutoff_hz=cutoff)
    np.testing.assert_array_equal(tr.filtered_time, grid_os)
    np.testing.assert_allclose(tr.filtered_q, np.deg2rad(q_os), rtol=0, atol=1e-12)


@needs_data
def test_filter_matches_opensim_on_its_own_file():
    """The tutorial file as OpenSim reads it (degrees, printed times: resampled)."""
    tab = read_sto(IK)
    grid_os, q_os = opensim_filtered(IK, 6.0)
    grid, q = lowpass_opensim(tab.time, tab.data, 6.0)
    np.testing.assert_array_equal(grid, grid_os)
    np.testing.assert_allclose(q, q_os, rtol=0, atol=1e-11)     # degrees, values up to 128


@needs_data
def test_noise_derivatives_bounded(noisy):
    t, q, qn = noisy
    tt = np.linspace(t[0], t[-1], 2001)
    raw = make_interp_spline(t, qn, k=5)              # what SampledTrajectory does with noisy samples
    tr = MeasuredTrajectory(t, qn, cutoff_hz=6.0)
    clean = MeasuredTrajectory(t, q, cutoff_hz=6.0)
    jerk_raw = np.abs(raw(tt, 3)).max()
    jerk = np.abs(tr.derivative(tt, 3)).max()
    jerk_clean = np.abs(clean.derivative(tt, 3)).max()
    # measured: raw ~4.4e5 rad/s^3, filtered ~160 (the clean motion's own: ~162)
    assert jerk_raw > 1e5 and jerk < 300 and jerk < 2.0 * jerk_clean, (jerk_raw, jerk, jerk_clean)
    assert np.abs(raw(tt, 2)).max() > 500 and np.abs(tr.evaluate(tt)[2]).max() < 20
    qf = tr.evaluate(t)[0]
    assert np.abs(qf - qn).max() < 0.012      # measured 0.0081 rad from the noisy samples
    assert np.abs(qf - q).max() < 0.005       # measured 0.0026 rad from the noise-free ones


def test_contract_and_unfiltered():
    t = np.linspace(0.0, 1.0, 121)
    q = np.stack([np.sin(t), t**3], -1)
    tr = MeasuredTrajectory(t, q, cutoff_hz=None)
    assert isinstance(tr, SampledTrajectory) and tr.n_joints == 2
    out = tr.evaluate(np.array([-1.0, 0.5, 2.0]))
    assert len(out) == 3 and all(v.shape == (3, 2) for v in out)
    np.testing.assert_allclose(out[0][[0, 2]], q[[0, -1]])
    assert np.all(out[1][[0, 2]] == 0) and np.all(out[2][[0, 2]] == 0)
    np.testing.assert_allclose(tr.derivative([0.5], 3)[0], [-np.cos(0.5), 6.0], atol=1e-5)
    from nmsim.simulation.settings import make_settings

    assert make_settings(2, criterion=21, duration=0.1, trajectory=MeasuredTrajectory(t, q)).trajectory.n_joints == 2
    with pytest.raises(ValueError, match="cutoff_hz must be a number in"):
        MeasuredTrajectory(t, q, cutoff_hz=70.0)
    with pytest.raises(TypeError, match="cutoff_hz must be a number"):
        MeasuredTrajectory(t, q, cutoff_hz="6")


def test_from_file_needs_every_joint(tmp_path):
    p = tmp_path / "m.csv"
    p.write_text("time,elbow\n" + "\n".join(f"{k / 100},{k / 100}" for k in range(10)) + "\n")
    with pytest.raises(MotionFileError, match=r"no angle column for joint\(s\) \['shoulder'\]"):
        MeasuredTrajectory.from_file(p, "rengifo2010")


@pytest.fixture(scope="module")
def reach_file(tmp_path_factory):
    """2 s of a smooth elbow flexion sampled at 100 Hz, in degrees, columns
    named after the paper arm's joints."""
    t = np.arange(201) * 0.01
    elbow = 0.5 * (1 - np.cos(np.pi * t / 2.0))          # 0 -> 1 rad
    q = np.stack([np.zeros_like(t), elbow], -1)
    path = write_mot(tmp_path_factory.mktemp("mot") / "reach.mot", t, np.rad2deg(q), ["shoulder", "elbow"])
    return path, t, q


def test_simulate_follows_a_file(reach_file):
    path, t, q = reach_file
    ds = nmsim.simulate("rengifo2010", criterion=21, trajectory=str(path), duration=0.2)
    assert ds.attrs["run_status"] == "completed"
    tr = MeasuredTrajectory.from_file(path, "rengifo2010")
    np.testing.assert_allclose(ds.q_des.values, tr.evaluate(ds.time.values)[0], atol=1e-12)
    np.testing.assert_allclose(ds.q_des.values[:, 1], np.interp(ds.time.values, t, q[:, 1]), atol=0.01)
    err = float(np.abs(ds.q - ds.q_des).max())
    exact = nmsim.simulate("rengifo2010", criterion=21, trajectory=SampledTrajectory(t, q), duration=0.2)
    err_exact = float(np.abs(exact.q - exact.q_des).max())
    # measured: 0.0177 rad with the filtered file, 0.0176 with the samples unfiltered
    assert err < 0.03 and abs(err - err_exact) < 1e-3, (err, err_exact)
    assert ds.attrs["qp_fallback_fraction"] < 0.05


def test_cli_trajectory(reach_file, tmp_path):
    from click.testing import CliRunner

    from nmsim.cli.main import cli

    path = reach_file[0]
    out = tmp_path / "r.nc"
    res = CliRunner().invoke(cli, ["simulate", "--criterion", "21", "--trajectory", str(path), "--cutoff", "none",
                                   "--duration", "0.05", "--out", str(out)])
    assert res.exit_code == 0, res.output
    ds = nmsim.read_netcdf(out)
    unfiltered = MeasuredTrajectory.from_file(path, "rengifo2010", cutoff_hz=None)
    np.testing.assert_allclose(ds.q_des.values, unfiltered.evaluate(ds.time.values)[0], atol=1e-12)
    res = CliRunner().invoke(cli, ["simulate", "--criterion", "21", "--trajectory", str(path), "--cutoff", "fast",
                                   "--duration", "0.05", "--out", str(tmp_path / "x.nc")])
    assert res.exit_code == 2 and "--cutoff must be a frequency" in res.output


def test_lowpass_resampling_grid_is_opensims_accumulated_sums():
    """The resampled grid of a non-uniform motion is t0, t0 + dt, (t0 + dt) + dt, ... up to
    the last padded time, each the sum of the one before and dt as OpenSim's Storage loop
    adds them: equal bit for bit to that loop, written out here."""
    from nmsim.control.trajectory import _pad_opensim

    rng = np.random.default_rng(3)
    time = np.cumsum(rng.uniform(0.008, 0.012, 300))
    values = np.sin(time)[:, None]
    grid, _ = lowpass_opensim(time, values, 6.0)
    t = _pad_opensim(time, time.size // 2)
    dt = float(np.diff(t).min())
    loop = [t[0]]
    while loop[-1] + dt <= t[-1]:
        loop.append(loop[-1] + dt)
    assert grid.size == len(loop) > time.size and np.array_equal(grid, np.array(loop))
