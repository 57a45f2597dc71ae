"""Summary numbers, Figs. 10-13 and the ``nmsim simulate`` / ``reproduce`` commands."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import xarray as xr
from click.testing import CliRunner

from nmsim.analysis import muscle_fo, summarize, window_overlap
from nmsim.cli import main as cli_main
from nmsim.io.dataset import read_netcdf, write_netcdf

MODEL_TOML = """name = "toy"
[[muscles]]
name = "m1_flexor"
fo = 100.0
[[muscles]]
name = "m2_extensor"
fo = 200.0
"""

RESULT_VARIABLES = {"q", "qdot", "q_des", "qdot_des", "torque_des", "torque", "force_des", "force",
                    "force_min", "force_max", "activation", "excitation", "fiber_length_norm",
                    "fiber_velocity_norm", "lmt", "moment_arm", "qp_status"}


def synthetic(joints=("shoulder", "elbow"), run_status="completed") -> xr.Dataset:
    """11 ticks 0.1 s apart, 2 joints, 2 muscles with known envelope windows,
    tracking errors, saturated ticks and QP statuses."""
    n = 11
    t = np.arange(n) * 0.1
    fmin = np.tile([10.0, 20.0], (n, 1))
    fmax = np.tile([50.0, 100.0], (n, 1))
    fd = np.tile([30.0, 50.0], (n, 1))
    fd[2:5, 0] = 60.0          # m1 above max: ticks 2-4 -> [0.2, 0.4]
    fd[7, 0] = 5.0             # m1 below min: tick 7 -> [0.7, 0.7]
    fd[9, 0] = 50.0 + 1e-5     # within tol * fo = 1e-4: not a violation
    fd[9:, 1] = 150.0          # m2 above max: ticks 9-10 -> [0.9, 1.0]
    q = np.zeros((n, 2))
    q_des = np.zeros((n, 2))
    q_des[1, 0] = 0.05         # shoulder error peak 0.05 rad
    q_des[5, 1] = 0.1
    q_des[6, 1] = -0.2         # elbow error peak |-0.2| rad
    act = np.full((n, 2), 0.5)
    act[1, 0], act[2, 0] = 0.995, 1.0
    act[2, 1], act[8, 1] = 0.99, 0.999   # 0.99 counts as saturated
    qp = np.zeros(n, dtype=np.int8)
    qp[1:3] = 1                # two fallback steps
    qp[3] = 2
    qp[10] = 3                 # four non-optimal steps in all
    tj, tm = ("time", "joint"), ("time", "muscle")
    zj, zm = np.zeros((n, 2)), np.zeros((n, 2))
    data = {
        "q": (tj, q), "qdot": (tj, zj), "q_des": (tj, q_des), "qdot_des": (tj, zj),
        "torque_des": (tj, zj), "torque": (tj, zj),
        "force_des": (tm, fd), "force": (tm, np.minimum(fd, fmax)), "force_min": (tm, fmin),
        "force_max": (tm, fmax), "activation": (tm, act), "excitation": (tm, act),
        "fiber_length_norm": (tm, zm + 1.0), "fiber_velocity_norm": (tm, zm), "lmt": (tm, zm + 0.3),
        "qp_status": (("time",), qp), "step_flags": (("time",), np.zeros(n, dtype=np.int32)),
        "moment_arm": (("joint", "muscle"), np.array([[0.02, -0.02], [0.03, -0.03]])),
    }
    return xr.Dataset(data, coords={"time": t, "joint": list(joints), "muscle": ["m1_flexor", "m2_extensor"]},
                      attrs={"criterion": "27", "model": MODEL_TOML, "run_status": run_status,
                             "wall_time_s": 1.5, "settings": json.dumps({"duration_s": 1.0}),
                             "nmsim_version": "test"})


# --- summarize ---------------------------------------------------------------

def test_summarize_exact_values():
    s = summarize(synthetic())
    assert s["criterion"] == 27
    assert s["peak_elbow_error_deg"] == pytest.approx(math.degrees(0.2), abs=1e-12)
    assert s["peak_shoulder_error_deg"] == pytest.approx(math.degrees(0.05), abs=1e-12)
    assert s["peak_error_deg"] == {"shoulder": s["peak_shoulder_error_deg"], "elbow": s["peak_elbow_error_deg"]}
    assert s["envelope_windows"] == {
        "m1_flexor": {"above_max": [[0.2, 0.4]], "below_min": [[0.7, 0.7]]},
        "m2_extensor": {"above_max": [[0.9, 1.0]], "below_min": []},
    }
    assert s["envelope_time_s"] == {"m1_flexor": pytest.approx(0.4), "m2_extensor": pytest.approx(0.2)}
    assert s["worst_muscle"] == "m1_flexor"
    assert s["saturated_time_s"] == pytest.approx(0.3)            # ticks 1, 2, 8
    assert s["saturated_time_after_0.2s_s"] == pytest.approx(0.1)  # tick 8 only (t > 0.2)
    assert s["saturated_time_per_muscle_s"] == {"m1_flexor": pytest.approx(0.2),
                                                "m2_extensor": pytest.approx(0.2)}
    assert s["qp_fallback_steps"] == 2
    assert s["qp_nonoptimal_steps"] == 4
    assert s["run_status"] == "completed"
    assert s["wall_time_s"] == 1.5
    assert s["n_ticks"] == 11
    json.dumps(s)  # plain types only


def test_summarize_tolerance_and_fallbacks():
    ds = synthetic(joints=("j0", "j1"))
    del ds.attrs["wall_time_s"]
    s = summarize(ds, tol_fraction=0.0)
    # without the slack, tick 9 of m1 (1e-5 N above the max) joins the windows
    assert s["envelope_windows"]["m1_flexor"]["above_max"] == [[0.2, 0.4], [0.9, 0.9]]
    # joints named otherwise: every joint by its name, and no joint taken for an elbow by position
    assert s["peak_error_deg"] == {"j0": pytest.approx(math.degrees(0.05)), "j1": pytest.approx(math.degrees(0.2))}
    assert "peak_elbow_error_deg" not in s and "peak_shoulder_error_deg" not in s
    assert s["wall_time_s"] is None
    # a looser tolerance (0.2 fo = 20 N for m1) removes m1's windows but not m2's (100 % over)
    loose = summarize(ds, tol_fraction=0.2)["envelope_windows"]
    assert loose["m1_flexor"] == {"above_max": [], "below_min": []}
    assert loose["m2_extensor"]["above_max"] == [[0.9, 1.0]]


def test_muscle_fo_from_model_text():
    assert muscle_fo(synthetic()).tolist() == [100.0, 200.0]
    ds = synthetic()
    ds.attrs["model"] = ""
    with pytest.raises(ValueError, match="fo"):
        muscle_fo(ds)


def test_window_overlap():
    assert window_overlap([[1.0, 1.5], [1.8, 2.5]], (1.3, 2.1)) == pytest.approx((0.5, 1.5))
    assert window_overlap([[1.3, 2.1]], (1.3, 2.1)) == pytest.approx((0.8, 0.8))
    assert window_overlap([[0.0, 1.0], [0.5, 2.0]], (3.0, 4.0)) == pytest.approx((0.0, 3.0))
    assert window_overlap([], (1.3, 2.1)) == pytest.approx((0.0, 0.8))
    with pytest.raises(ValueError):
        window_overlap([[2.0, 1.0]], (0.0, 1.0))


# --- figures -----------------------------------------------------------------

def synthetic_batch() -> xr.Dataset:
    """Three runs of :func:`synthetic` stacked as simulate_batch stacks them: per-run
    coordinates, run 1 stopped after tick 6 (padding: NaN, step_flags -1)."""
    runs = [synthetic() for _ in range(3)]
    runs[1]["force_des"][7:] = np.nan
    runs[1]["step_flags"][7:] = -1
    runs[1]["qp_status"][6:] = -1
    ds = xr.concat([r.drop_attrs() if hasattr(r, "drop_attrs") else r for r in runs], dim="run")
    ds = ds.assign_coords(run=np.arange(3), criterion=("run", [21, 27, 25]), alpha=("run", [1 / 3, np.nan, np.nan]),
                          run_status=("run", ["completed", "stopped at t = 0.6000 s: runaway joint", "completed"]),
                          qp_fallback_steps=("run", [2, 2, 2]))
    ds["run_settings"] = ("run", np.array([json.dumps({"duration_s": 1.0})] * 3))
    ds["moment_arm"] = runs[0]["moment_arm"]
    ds.attrs = {"model": MODEL_TOML, "model_name": "toy", "n_runs": 3, "wall_time_s": 9.0, "save_every": 1}
    return ds


def test_summarize_batch_is_a_table_per_run():
    table = summarize(synthetic_batch())
    assert list(table.index) == [0, 1, 2]
    assert table["criterion"].tolist() == [21, 27, 25]
    assert table.loc[0, "peak_elbow_error_deg"] == pytest.approx(math.degrees(0.2))
    assert table.loc[0, "envelope"] == "m1 >max 0.20-0.40, <min 0.70-0.70"
    assert table.loc[1, "n_ticks"] == 7 and table.loc[1, "run_status"].startswith("stopped")
    assert table.loc[1, "qp_fallback_steps"] == 2 and table.loc[0, "qp_fallback_fraction"] == pytest.approx(2 / 11)
    assert "wall_time_s" not in table.columns   # a batch's wall time is not a run's


def test_batch_member_is_a_single_run():
    from nmsim.analysis import batch_member

    one = batch_member(synthetic_batch(), 1)
    s = summarize(one)
    assert s["criterion"] == 27            # not "None"
    assert s["n_ticks"] == 7 and s["run_status"].startswith("stopped")
    assert s["wall_time_s"] is None
    with pytest.raises(ValueError, match=r"run must be in 0..2"):
        batch_member(synthetic_batch(), 3)


def test_figures_write_pngs(tmp_path):
    from nmsim.errors import OutputExistsError
    from nmsim.plots.closed_loop import activation_figure, force_figure, result_figures, tracking_error_figure

    a, b = synthetic(), synthetic(run_status="stopped at t = 1.0000 s: runaway joint")
    paths = [force_figure(a, tmp_path / "f10.png", "criterion (27)"),
             force_figure(a, tmp_path / "f10_fo.png", None, fo=[100.0, 200.0]),
             activation_figure([a, b], tmp_path / "f12.png"),
             activation_figure(a, tmp_path / "f12_one.png"),                        # one run
             activation_figure([a, b, synthetic()], tmp_path / "f12_three.png"),    # three
             activation_figure(synthetic_batch(), tmp_path / "f12_batch.png"),     # a batch's runs
             tracking_error_figure([a, b], tmp_path / "f13.png", labels=("A", "B")),
             tracking_error_figure([a, b], tmp_path / "f13_elbow.png", shoulder=False),
             *result_figures(synthetic_batch(), tmp_path / "member", run=1)]
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    with pytest.raises(OutputExistsError, match="f12.png exists; pass force=True"):
        activation_figure([a, b], tmp_path / "f12.png")
    activation_figure([a, b], tmp_path / "f12.png", force=True)
    with pytest.raises(TypeError, match="pass the runs as one list"):
        activation_figure(a, b, tmp_path / "x.png")
    with pytest.raises(ValueError, match="choose one with run="):
        result_figures(synthetic_batch(), tmp_path / "batch")
    assert not list(tmp_path.glob("**/.*.partial"))


# --- CLI -----------------------------------------------------------------------

@pytest.fixture(scope="module")
def runner():
    cli_main._register()
    return CliRunner()


def _one_error_line(result):
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("nmsim: error: "), result.stderr
    assert "Traceback" not in result.output


def test_simulate_cli_writes_netcdf_and_refuses_overwrite(runner, tmp_path):
    out = tmp_path / "run.nc"
    args = ["simulate", "--criterion", "27", "--duration", "0.05", "--out", str(out)]
    result = runner.invoke(cli_main.cli, args)
    assert result.exit_code == 0, result.output + result.stderr
    assert "run status: completed" in result.stdout
    # the same per-run line as reproduce: peak error, windows out of the envelope, saturation, fallbacks
    header, row = result.stdout.splitlines()[1:3]
    assert header.split() == ["criterion", "elbow", "err", "(deg)", "worst", "muscle", "out", "of", "envelope",
                              "(s)", "a>=0.99", "(s)", "QP", "fallback", "wall", "(s)", "status"]
    assert row.startswith("(27)") and row.endswith("completed")
    ds = read_netcdf(out)
    assert RESULT_VARIABLES <= set(ds.data_vars)
    assert {"criterion", "model", "settings", "nmsim_version", "Conventions", "model_warnings",
            "run_warnings"} <= set(ds.attrs)
    assert str(ds.attrs["criterion"]) == "27" and ds.sizes["time"] == 51
    assert json.loads(ds.attrs["settings"])["duration_s"] == 0.05

    before = out.read_bytes()
    again = runner.invoke(cli_main.cli, args)
    assert again.exit_code == 2
    _one_error_line(again)
    assert "exists" in again.stderr and out.read_bytes() == before


def test_simulate_cli_bad_options(runner, tmp_path):
    for extra in (["--criterion", "22"], [], ["--criterion", "21", "--alpha", "2"],
                  ["--criterion", "21", "--kp", "abc"]):
        result = runner.invoke(cli_main.cli, ["simulate", *extra, "--duration", "0.05",
                                              "--out", str(tmp_path / "bad.nc")])
        assert result.exit_code == 2, (extra, result.output)
        _one_error_line(result)
    assert not list(tmp_path.iterdir())


def test_simulate_cli_stopped_run_exits_1(runner, tmp_path, monkeypatch):
    import nmsim.simulation.api as api

    stopped = synthetic(run_status="stopped at t = 1.0000 s: runaway joint")
    monkeypatch.setattr(api, "simulate", lambda *a, **k: stopped)
    out = tmp_path / "stopped.nc"
    result = runner.invoke(cli_main.cli, ["simulate", "--criterion", "27", "--out", str(out)])
    assert result.exit_code == 1, result.output
    assert "stopped early" in result.stderr and "runaway" in result.stderr
    assert read_netcdf(out).attrs["run_status"].startswith("stopped")


def test_reproduce_refuses_before_running(runner, tmp_path, monkeypatch):
    import nmsim.simulation.api as api
    from nmsim.reproduce import reproduce

    def boom(*a, **k):
        raise AssertionError("simulate must not run when a target exists")

    monkeypatch.setattr(api, "simulate", boom)
    write_netcdf(synthetic(), tmp_path / "c25.nc")
    with pytest.raises(FileExistsError, match="c25.nc"):
        reproduce(tmp_path, progress=False)
    result = runner.invoke(cli_main.cli, ["reproduce", "--out", str(tmp_path), "--no-progress"])
    assert result.exit_code == 2
    _one_error_line(result)
    with pytest.raises(TypeError, match="criterion"):
        reproduce(tmp_path / "new", progress=False, criterion=20)


def test_plot_cli_single_run_and_batch_member(runner, tmp_path):
    write_netcdf(synthetic(), tmp_path / "r.nc")
    write_netcdf(synthetic_batch(), tmp_path / "b.nc")
    result = runner.invoke(cli_main.cli, ["plot", str(tmp_path / "r.nc"), "--out", str(tmp_path / "p")])
    assert result.exit_code == 0, result.output + result.stderr
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == ["activations.png", "forces.png",
                                                                 "tracking_error.png"]
    again = runner.invoke(cli_main.cli, ["plot", str(tmp_path / "r.nc"), "--out", str(tmp_path / "p")])
    assert again.exit_code == 2
    _one_error_line(again)
    assert "exists; pass --force" in again.stderr
    forced = runner.invoke(cli_main.cli, ["plot", str(tmp_path / "r.nc"), "--out", str(tmp_path / "p"), "--force"])
    assert forced.exit_code == 0, forced.stderr
    batch = runner.invoke(cli_main.cli, ["plot", str(tmp_path / "b.nc"), "--out", str(tmp_path / "q")])
    assert batch.exit_code == 2
    _one_error_line(batch)
    assert "--run 0..2" in batch.stderr and not (tmp_path / "q").exists()
    member = runner.invoke(cli_main.cli, ["plot", str(tmp_path / "b.nc"), "--out", str(tmp_path / "q"),
                                          "--run", "1"])
    assert member.exit_code == 0, member.stderr
    assert len(list((tmp_path / "q").iterdir())) == 3


def test_figures_cli_refuses_to_overwrite(runner, tmp_path):
    (tmp_path / "fig5_ft_min.png").write_bytes(b"an earlier figure")
    result = runner.invoke(cli_main.cli, ["figures", "--out", str(tmp_path)])
    assert result.exit_code == 2
    _one_error_line(result)
    assert "fig5_ft_min.png exists; pass --force to overwrite it" in result.stderr
    assert (tmp_path / "fig5_ft_min.png").read_bytes() == b"an earlier figure"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig5_ft_min.png"]
