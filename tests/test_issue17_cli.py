"""Issue 17, the command-line items: what a new user met (motions in degrees, NaN
in a motion, a closed pipe, misleading messages, time spans, CMC's controls
file) and the package data the built-in models need."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import nmsim

PY = sys.executable
ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "nmsim"


def _cli(capsys, *args):
    """Run ``nmsim ARGS`` in this process: (exit status, stdout, stderr)."""
    from nmsim.cli.main import main

    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def _one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("nmsim: error: ")]
    assert len(errors) == 1 and "Traceback" not in err, err
    return errors[0]


# ------------------------------------------------------------------ item 10: package data
def test_arm26_motions_ship_with_the_package():
    """The motions the built-in arm26 needs are nmsim's package data, and no
    library source names the shared folder."""
    from nmsim.analysis.static_optimization import ARM26_MOTION
    from nmsim.analysis.track import ARM26_IK

    for path in (ARM26_IK, ARM26_MOTION):
        p = Path(path).resolve()
        assert p.is_file() and p.is_relative_to(Path(nmsim.__file__).resolve().parent), p
    assert "/work/shared" not in "".join(p.read_text() for p in SRC.rglob("*.py")
                                         if p.name not in ("opensim_files.py",))   # a +SKIP doctest there
    text = (ROOT / "pyproject.toml").read_text()
    assert '"motions/*.mot"' in text


# ------------------------------------------------------------------ item 15: a closed pipe
@pytest.mark.parametrize("args", [["model", "show", "rengifo2010"], ["--help"], ["simulate", "--list-criteria"]])
def test_closed_stdout_exits_quietly(tmp_path, args):
    """``nmsim ... | head -1``: a stdout whose reader has gone is no bug: no
    traceback, no message, exit 141 (128 + SIGPIPE)."""
    import os

    r, w = os.pipe()
    os.close(r)                                   # the reader is gone before nmsim writes
    try:
        proc = subprocess.run([PY, "-m", "nmsim", *args], stdout=w, stderr=subprocess.PIPE, text=True,
                              cwd=tmp_path, timeout=120)
    finally:
        os.close(w)
    assert proc.returncode == 141, proc.stderr
    assert proc.stderr == ""


# ------------------------------------------------------------------ motions
def _ik_lines():
    from nmsim.analysis.track import ARM26_IK

    return Path(ARM26_IK).read_text().splitlines()


def _write_csv(path, t, q):
    rows = ["time,r_shoulder_elev,r_elbow_flex"] + [f"{a!r},{b!r},{c!r}" for a, b, c in zip(t.tolist(), q[:, 0].tolist(), q[:, 1].tolist())]
    path.write_text("\n".join(rows) + "\n")
    return path


# ------------------------------------------------------------------ item 14: NaN in a motion
@pytest.mark.parametrize("command", [["track"], ["static-opt"], ["simulate", "--criterion", "activation-squared"]])
@pytest.mark.parametrize("kind", ["mot", "csv"])
def test_nan_in_a_motion_is_the_users_error(capsys, tmp_path, command, kind):
    """One line naming the file, its line, the row and the column; exit 2."""
    if kind == "mot":
        lines = _ik_lines()
        row = lines.index(next(ln for ln in lines if ln.strip().startswith("time"))) + 9   # data row 9
        lines[row] = "\t".join(lines[row].split("\t")[:-1] + ["nan"])
        motion = tmp_path / "bad.mot"
        motion.write_text("\n".join(lines) + "\n")
        line = row + 1
    else:
        t = np.linspace(0.0, 0.5, 51)
        q = np.column_stack([0 * t, 0.5 + 0.2 * t])
        q[8, 1] = np.nan
        motion, line = _write_csv(tmp_path / "bad.csv", t, q), 10
    opt = "--trajectory" if command[0] == "simulate" else "--motion"
    rc, _, err = _cli(capsys, *command, "--model", "arm26", opt, motion, "--out", tmp_path / "x.nc")
    msg = _one_error_line(err)
    assert rc == 2
    assert f"{motion}:{line}:" in msg and "'r_elbow_flex'" in msg and "row 9" in msg and "nan" in msg, msg
    assert not (tmp_path / "x.nc").exists()


# ------------------------------------------------------------------ item 12: track's --substeps help
def test_track_help_states_its_substeps_default(capsys):
    from nmsim.analysis.track import TRACK_SUBSTEPS

    rc, out, _ = _cli(capsys, "track", "--help")
    assert rc == 0
    text = " ".join(out.split())
    assert f"Integration steps per control step (default {TRACK_SUBSTEPS}," in text, text


# ------------------------------------------------------------------ item 19 (and 18): one rule for time spans
@pytest.mark.parametrize("command", ["track", "static-opt"])
@pytest.mark.parametrize("span, words", [
    (["--t-start", "-1"], "--t-start (-1 s) must lie within the motion, 0-1 s"),
    (["--t-end", "5"], "--t-end (5 s) must lie within the motion, 0-1 s"),
    (["--t-start", "0.8", "--t-end", "0.2"], "--t-start (0.8 s) must be before --t-end (0.2 s)"),
    (["--t-start", "0.5", "--t-end", "0.5"], "--t-start (0.5 s) must be before --t-end (0.5 s)"),
])
def test_time_spans_follow_one_rule(capsys, tmp_path, command, span, words):
    """track and static-opt refuse the same spans with the same message (static-opt
    took --t-start -1 silently; track spelled --t-start-t_end)."""
    from nmsim.analysis.track import ARM26_IK

    rc, _, err = _cli(capsys, command, "--motion", ARM26_IK, *span, "--out", tmp_path / "x.nc")
    assert rc == 2
    assert _one_error_line(err) == f"nmsim: error: {words}"


def test_a_span_with_no_control_step_names_both_options(capsys, tmp_path):
    from nmsim.analysis.track import ARM26_IK

    rc, _, err = _cli(capsys, "track", "--motion", ARM26_IK, "--t-start", "0.5", "--t-end", "0.5004",
                      "--out", tmp_path / "x.nc")
    assert rc == 2
    assert _one_error_line(err) == ("nmsim: error: the span from --t-start to --t-end, 0.5-0.5004 s, holds no "
                                    "whole control step of 1/--control-rate = 0.001 s")


def test_simulate_warns_when_duration_outlasts_the_trajectory(capsys, tmp_path):
    t = np.linspace(0.0, 0.03, 31)
    motion = _write_csv(tmp_path / "short.csv", t, np.column_stack([0 * t, 0.5 + t]))
    rc, _, err = _cli(capsys, "simulate", "--model", "arm26", "--criterion", "activation-squared",
                      "--trajectory", motion, "--duration", "0.05", "--out", tmp_path / "x.nc")
    assert rc == 0, err
    assert (f"nmsim: warning: --duration (0.05 s) runs past the end of --trajectory {motion} (0.03 s): the "
            f"desired motion holds its last sample for the last 0.02 s") in err
    rc, _, err = _cli(capsys, "simulate", "--model", "arm26", "--criterion", "activation-squared",
                      "--trajectory", motion, "--duration", "0.03", "--out", tmp_path / "y.nc")
    assert rc == 0 and "runs past the end" not in err


# ------------------------------------------------------------------ item 13: a motion in degrees
def _radians_header(tmp_path):
    """OpenSim's arm26 IK motion (degrees) with its header saying radians."""
    lines = [("inDegrees=no" if ln.strip() == "inDegrees=yes" else ln) for ln in _ik_lines()]
    path = tmp_path / "deg_as_rad.mot"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("command", [["track"], ["static-opt"], ["simulate", "--criterion", "activation-squared"]])
def test_a_motion_in_degrees_is_refused(capsys, tmp_path, command):
    motion = _radians_header(tmp_path)
    opt = "--trajectory" if command[0] == "simulate" else "--motion"
    rc, _, err = _cli(capsys, *command, "--model", "arm26", opt, motion, "--out", tmp_path / "x.nc")
    assert rc == 2
    msg = _one_error_line(err)
    assert f"{motion}: joint 'r_elbow_flex' reaches 90.17 rad" in msg and "in degrees?" in msg, msg
    assert "--allow-out-of-range" in msg and not (tmp_path / "x.nc").exists()


def test_a_motion_in_degrees_is_refused_in_python(tmp_path):
    from nmsim.analysis.motion import check_motion_range
    from nmsim.control.trajectory import MeasuredTrajectory

    motion = _radians_header(tmp_path)
    for run in (nmsim.track, nmsim.static_optimization):
        with pytest.raises(ValueError, match=r"in degrees\?.*allow_out_of_range=True"):
            run("arm26", motion)
    # radians, a little past the nominal range (the IK motion's elbow starts at -0.05 rad): fine
    from nmsim.analysis.track import ARM26_IK

    check_motion_range(MeasuredTrajectory.from_file(ARM26_IK, "arm26"), nmsim.load_model("arm26"))


def test_a_run_that_mostly_falls_back_is_not_completed(capsys, tmp_path):
    """Allowed, the degrees-as-radians run falls back on nearly all of its ticks (97.5 % with
    track's earlier gains, 99.5 % with today's): run status "unreliable: ...", in the file
    too, with the file's own fraction in the message, and exit 1 (it was "completed", exit 0)."""
    motion = _radians_header(tmp_path)
    out = tmp_path / "r.nc"
    rc, stdout, err = _cli(capsys, "track", "--model", "arm26", "--motion", motion, "--allow-out-of-range",
                           "--t-end", "0.2", "--out", out)
    assert rc == 1, err
    assert "run status: unreliable: the QP fell back on" in stdout
    ds = nmsim.read_netcdf(out)
    frac = 100 * float(ds.attrs["qp_fallback_fraction"])
    assert frac > 90 and ds.attrs["run_status"].startswith("unreliable")
    assert err.splitlines()[-1] == (f"nmsim: run unreliable: the QP fell back on {frac:.1f} % of the ticks (> 50 %); "
                                    f"{out} holds the whole run")


def test_mark_unreliable_threshold():
    import xarray as xr

    from nmsim.analysis.motion import mark_unreliable

    def status(frac, run_status="completed"):
        ds = xr.Dataset(attrs={"run_status": run_status, "qp_fallback_fraction": frac})
        return mark_unreliable(ds).attrs["run_status"]

    assert status(0.5) == "completed" and status(0.0) == "completed"
    assert status(0.51) == "unreliable: the QP fell back on 51.0 % of the ticks (> 50 %)"
    assert status(0.9, "stopped at t = 0.1 s: x") == "stopped at t = 0.1 s: x"


# ------------------------------------------------------------------ item 18: messages that mislead
def test_a_bad_criterion_in_cross_is_blamed_on_the_criterion():
    from nmsim.sweep.spec import SpecError, spec_from_text

    text = ('model = "rengifo2010"\n[run]\ncriterion = 21\nduration = 0.3\n'
            '[parameters]\nalpha = [0.2, 0.3]\n[cross]\ncriterion = [21, 72]\n')
    with pytest.raises(SpecError) as info:
        spec_from_text(text, origin="s.toml")
    assert str(info.value).startswith("s.toml: cross.criterion: value 72 "), str(info.value)
    assert "alpha" not in str(info.value).split("unknown criterion")[0]


def test_no_angle_column_lists_the_files_columns(capsys, tmp_path):
    t = np.linspace(0.0, 0.5, 11)
    path = tmp_path / "names.csv"
    path.write_text("time,shoulder,elbow\n" + "".join(f"{x!r},0.0,{x!r}\n" for x in t.tolist()))
    rc, _, err = _cli(capsys, "track", "--motion", path, "--out", tmp_path / "x.nc")
    assert rc == 2
    assert _one_error_line(err) == (f"nmsim: error: {path}: no angle column for joint(s) ['r_shoulder_elev', "
                                    f"'r_elbow_flex'] (the file's columns: ['shoulder', 'elbow'])")


@pytest.mark.parametrize("spec, words", [
    ("TRIlong=0.1", "--excitation: no value for muscle(s) TRIlat, TRImed, BIClong, BICshort, BRA: give NAME=U "
                    "for every muscle, or one number for all"),
    ("TRIlong=0.1,Foo=0.2", "--excitation: Foo is not a muscle of the model (its muscles: TRIlong, TRIlat, "
                            "TRImed, BIClong, BICshort, BRA)"),
])
def test_forward_excitation_names_what_is_wrong(capsys, tmp_path, spec, words):
    rc, _, err = _cli(capsys, "forward", "--excitation", spec, "--duration", "0.1", "--out", tmp_path / "x.nc")
    assert rc == 2 and _one_error_line(err) == f"nmsim: error: {words}"


def test_excitation_dict_lists_only_what_is_wrong():
    with pytest.raises(ValueError) as info:
        nmsim.forward("arm26", excitation={"TRIlong": 0.1}, duration=0.01)
    assert "unknown muscles []" not in str(info.value) and "missing ['TRIlat'" in str(info.value)


@pytest.mark.parametrize("args, words", [
    (["simulate", "--model", "arm3", "--tm", "2", "--criterion", "27"],
     "--tm sets the paper's two-joint motion (16); model 'arm3' has 3 joints: give --trajectory FILE"),
    (["simulate", "--model", "arm26", "--criterion", "27"], "give --trajectory FILE (a .mot/.sto or CSV motion)"),
    (["forward", "--excitation", "0.1", "--duration", "-1"], "--duration must be a positive number of seconds"),
    (["forward", "--excitation", "0.1", "--duration", "0.1", "--dt", "0.3"], "--dt must be in (0, duration]"),
])
def test_command_errors_name_options_not_python(capsys, tmp_path, args, words):
    rc, _, err = _cli(capsys, *args, "--out", tmp_path / "x.nc")
    msg = _one_error_line(err)
    assert rc == 2 and words in msg, msg
    assert "=" not in msg.split("give")[-1] and "nmsim." not in msg, msg


def test_model_warnings_name_the_file_once(capsys, tmp_path):
    from nmsim.models.loader import builtin_text

    text = builtin_text("rengifo2010").replace("lo = ", "lo = 5.0  # ", 1)
    path = tmp_path / "deg2.toml"
    path.write_text(text)
    rc, _, err = _cli(capsys, "simulate", "--model", path, "--criterion", "99", "--out", tmp_path / "x.nc")
    assert rc == 2
    warns = [ln for ln in err.splitlines() if ln.startswith("nmsim: warning: ")]
    assert warns and all(ln.count("deg2.toml:") == 1 for ln in warns), warns
    rc, _, err = _cli(capsys, "simulate", "--model", path, "--criterion", "27", "--strict", "--out", tmp_path / "x.nc")
    assert rc == 2 and _one_error_line(err).count("deg2.toml:") == 1


# ------------------------------------------------------------------ item 21: CMC's controls file
def test_forward_takes_cmc_controls_with_reserve_columns(capsys, tmp_path):
    """OpenSim CMC's controls name the reserve actuators too: ignored, and said so."""
    muscles = ["TRIlong", "TRIlat", "TRImed", "BIClong", "BICshort", "BRA"]
    reserves = ["r_shoulder_elev_reserve", "r_elbow_flex_reserve"]
    lines = ["arm26_controls", "version=1", "nRows=3", "nColumns=9", "inDegrees=no", "endheader",
             "\t".join(["time"] + muscles + reserves)]
    lines += ["\t".join([f"{t}"] + ["0.1"] * 6 + ["-3.5", "12.0"]) for t in (0.0, 0.05, 0.1)]
    controls = tmp_path / "arm26_controls.sto"
    controls.write_text("\n".join(lines) + "\n")
    rc, _, err = _cli(capsys, "forward", "--excitation-file", controls, "--duration", "0.1",
                      "--out", tmp_path / "f.nc")
    assert rc == 0, err
    assert (f"nmsim: warning: {controls}: ignored 2 columns that name no muscle of the model: "
            f"r_shoulder_elev_reserve, r_elbow_flex_reserve") in err.splitlines()
    ds = nmsim.read_netcdf(tmp_path / "f.nc")
    np.testing.assert_allclose(ds.excitation.values, 0.1)
    # a muscle missing is still an error, naming it and the file's columns
    (tmp_path / "short.sto").write_text("\n".join(lines).replace("\tBRA\t", "\tBRX\t") + "\n")
    rc, _, err = _cli(capsys, "forward", "--excitation-file", tmp_path / "short.sto", "--duration", "0.1",
                      "--out", tmp_path / "g.nc")
    assert rc == 2 and "no column for muscle(s) BRA (the file's columns: TRIlong" in _one_error_line(err)


# ------------------------------------------------------------------ item 22: model check, sweep plan
def _mixed_model():
    """rengifo2010 with its first muscle a Thelen2003 muscle (arm26's TRIlong): two families."""
    from nmsim.models.loader import model_from_dict, model_to_dict

    d = model_to_dict(nmsim.load_model("rengifo2010"))
    thelen = model_to_dict(nmsim.load_model("arm26"))["muscles"][0]
    d["muscles"][0] = dict(thelen, name=d["muscles"][0]["name"], path=d["muscles"][0]["path"])
    return model_from_dict(d, origin="mixed.toml")


@pytest.mark.parametrize("name", ["mixed", "arm26", "rengifo2010"])
def test_model_check_fits_the_screen_and_names_muscles(name):
    from nmsim.cli.model_cmd import TABLE_WIDTH, summary

    model = _mixed_model() if name == "mixed" else nmsim.load_model(name)
    text = summary(model)
    assert max(len(line) for line in text.splitlines()) <= TABLE_WIDTH, text
    arms = text.split("moment arms R(q_rest)")[1].split("\nat rest")[0]
    for muscle in model.muscle_names:
        assert muscle in arms
    assert " m1 " not in arms and "m2 " not in arms.replace("m2_", "")
    for family in {m.family for m in model.muscles}:
        assert f"muscles, family {family}:" in text


def test_a_resumed_sweeps_plan_line_uses_the_stores_chunks(capsys, tmp_path):
    """A store started with --chunk-size 4: resuming without the option runs its
    chunks of 4 (10 of them), and the plan line says so (it said 1 chunk of up to 50)."""
    from nmsim.sweep import store
    from nmsim.sweep.spec import load_spec

    values = ", ".join(f"{0.1 + 0.01 * i:.2f}" for i in range(40))
    path = tmp_path / "s.toml"
    path.write_text(f'model = "rengifo2010"\n[run]\ncriterion = 21\nduration = 0.3\n[parameters]\nalpha = [{values}]\n')
    spec = load_spec(path)
    out = tmp_path / "r.zarr"
    store.create(out, spec, 4)
    rc, stdout, _ = _cli(capsys, "sweep", path, "--out", out, "--dry-run")
    assert rc == 0 and "; 10 chunks of up to 4 runs (0 of 10 stored: resuming);" in stdout, stdout
    rc, stdout, _ = _cli(capsys, "sweep", path, "--out", tmp_path / "new.zarr", "--dry-run")
    assert rc == 0 and "; 1 chunk of up to 50 runs;" in stdout, stdout


# ------------------------------------------------------------------ seams: one option set
@pytest.mark.parametrize("bad, message", [
    ("abc", "nmsim: error: --cutoff must be a frequency in Hz, 0 or 'none', got 'abc'"),
    ("-3", "nmsim: error: --cutoff must be > 0 Hz (or 0/'none' for no filtering), got '-3'"),
])
def test_the_commands_share_one_cutoff_and_one_output_check(capsys, tmp_path, bad, message):
    """simulate, track and static-opt parse --cutoff with one parser (three copies
    of it were in the commands, issue 17 seams): the same line for the same bad
    value; and an existing --out is refused first, by all of them, before any input
    is read."""
    from nmsim.analysis.track import ARM26_IK

    commands = {"simulate": ["--criterion", "21", "--trajectory", ARM26_IK],
                "track": ["--motion", ARM26_IK], "static-opt": ["--motion", ARM26_IK]}
    model = {"simulate": ["--model", "arm26"], "track": [], "static-opt": []}
    for cmd, args in commands.items():
        rc, _, err = _cli(capsys, cmd, *model[cmd], *args, "--cutoff", bad, "--out", tmp_path / f"{cmd}.nc")
        assert rc == 2 and _one_error_line(err) == message, (cmd, err)
        taken = tmp_path / "taken.nc"
        taken.write_text("")
        rc, _, err = _cli(capsys, cmd, *args, "--cutoff", bad, "--out", taken)
        assert rc == 2 and "exists" in _one_error_line(err), (cmd, err)


def test_shared_options_are_defined_once():
    """Every run command takes its shared options from nmsim.cli.options: the
    same flags, type and default, whatever help text it gives them."""
    import click

    from nmsim.cli.main import cli
    from nmsim.cli.options import OPTIONS, options

    expected_defaults = {"model": {"simulate": "rengifo2010", "reproduce": "rengifo2010"},
                         "duration": {"simulate": 5.0}, "criterion": {"simulate": None},   # simulate: required
                         "integrator": {"forward": "split"}}
    for cmd in ("simulate", "track", "static-opt", "forward", "reproduce"):
        command = cli.get_command(click.Context(cli), cmd)
        params = {p.name: p for p in command.params if isinstance(p, click.Option)}
        for name, (flags, kwargs) in OPTIONS.items():
            if name not in params:
                continue
            p = params[name]
            assert p.opts == [flags[0]], (cmd, name, p.opts)
            own = {"default": expected_defaults[name][cmd]} if cmd in expected_defaults.get(name, {}) else {}
            ref = click.Option([flags[0]], **{**kwargs, **own})   # the shared definition, as click builds it
            assert (p.default, p.is_flag, type(p.type)) == (ref.default, ref.is_flag, type(ref.type)), (cmd, name)
    with pytest.raises(KeyError, match="no shared option --typo"):
        options("--typo")


# ------------------------------------------------------------------ issue 20: say when it compiles
def test_is_cached_reads_nmsims_cache_folder(tmp_path, monkeypatch):
    """The kernel counts as cached when nmsim's folder for these sources holds
    its numba index; nmsim cannot tell when numba's own locators are in charge."""
    from numba.core import config

    from nmsim import _jit_cache as jc

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv(jc.ENV_OPT_OUT, raising=False)
    monkeypatch.setattr(config, "CACHE_DIR", "")
    assert jc.is_cached("simulation/kernel", "closed_loop_kernel") is False
    folder = tmp_path / "nmsim" / "numba" / jc.source_fingerprint() / "simulation"
    folder.mkdir(parents=True)
    (folder / "kernel.closed_loop_kernel-150.py311.nbi").write_bytes(b"")
    assert jc.is_cached("simulation/kernel", "closed_loop_kernel") is True
    assert jc.is_cached("simulation/forward", "forward_kernel") is False
    monkeypatch.setenv(jc.ENV_OPT_OUT, "numba")
    assert jc.is_cached("simulation/kernel", "closed_loop_kernel") is None
    monkeypatch.delenv(jc.ENV_OPT_OUT)
    monkeypatch.setattr(config, "CACHE_DIR", str(tmp_path / "elsewhere"))
    assert jc.is_cached("simulation/kernel", "closed_loop_kernel") is None


@pytest.mark.parametrize("cached", [False, True, None])
def test_a_first_run_says_it_compiles(capsys, tmp_path, monkeypatch, cached):
    """Issue 20: a first run printed a progress bar stuck at 0 % for two
    minutes. simulate, track and forward now say first that they compile
    (on stderr), and only when the kernel is not cached."""
    from nmsim import _jit_cache
    from nmsim.analysis.track import ARM26_IK

    monkeypatch.setattr(_jit_cache, "is_cached", lambda module, function: cached)
    runs = {"simulate": ["--criterion", "27", "--duration", "0.01"],
            "track": ["--motion", ARM26_IK, "--t-end", "0.01"],
            "forward": ["--excitation", "0.3", "--duration", "0.01"]}
    for cmd, args in runs.items():
        rc, _, err = _cli(capsys, cmd, *args, "--out", tmp_path / f"{cmd}_{cached}.nc")
        assert rc == 0, (cmd, err)
        said = [ln for ln in err.splitlines() if ln.startswith("nmsim: compiling")]
        if cached is False:
            assert len(said) == 1 and "once for this version of nmsim" in said[0], (cmd, err)
            assert ("forward-run" in said[0]) == (cmd == "forward"), said
        else:
            assert not said, (cmd, err)
