"""Robustness (issue 5): bad inputs at every public entry, injected numerical
faults, and output safety. Every case here is a row of docs/robustness.md.

Bad inputs: the API raises ``ValueError``/``TypeError`` (or a subclass) whose
message names the argument and the value received; the CLI prints exactly one
line ``nmsim: error: ...`` and exits with status 2. Injected faults: the run
completes or stops cleanly, flags what happened per tick (``step_flags``,
``qp_status``), says why it stopped (``run_status``) and keeps every tick it
computed. Output: atomic writes, no overwrite without ``force``.
"""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import nmsim
from nmsim.control.force_sharing.criteria import get_criterion
from nmsim.control.force_sharing.qp import solve_qp
from nmsim.control.trajectory import PaperTrajectory, SampledTrajectory
from nmsim.errors import ModelFileError
from nmsim.io.dataset import read_netcdf, write_netcdf
from nmsim.models.loader import builtin_text, model_to_toml
from nmsim.simulation import status as st
from nmsim.simulation.settings import QD_LIMIT, Q_LIMIT, make_settings

MODEL = nmsim.load_model("rengifo2010")
D = 0.01  # s, duration of the runs that must not even start
_T = np.linspace(0.0, 1.0, 11)
_Q = np.stack([0.0 * _T, _T], -1)


def _sim(**kw):
    kw.setdefault("duration", D)
    return nmsim.simulate(MODEL, **kw)


def _bad_model_file(tmp_path, old, new, name="bad.toml"):
    text = builtin_text("rengifo2010")
    assert old in text
    p = tmp_path / name
    p.write_text(text.replace(old, new, 1))
    return p


# =============================================================== 1. bad inputs, API
# (id, callable, exception type, substrings the message must contain)
BAD_API = [
    # criterion and its options
    ("criterion-unknown-number", lambda: _sim(criterion=22), ValueError, ["criterion", "22"]),
    ("criterion-unknown-name", lambda: _sim(criterion="foo"), ValueError, ["criterion", "'foo'"]),
    ("criterion-float", lambda: _sim(criterion=21.0), TypeError, ["criterion", "21.0"]),
    ("criterion-none", lambda: _sim(criterion=None), TypeError, ["criterion", "None"]),
    ("criterion-missing", lambda: nmsim.simulate(MODEL, duration=D), TypeError, ["criterion"]),
    ("alpha-above-1", lambda: _sim(criterion=21, alpha=1.5), ValueError, ["alpha", "1.5"]),
    ("alpha-negative", lambda: _sim(criterion=21, alpha=-0.1), ValueError, ["alpha", "-0.1"]),
    ("alpha-nan", lambda: _sim(criterion=21, alpha=float("nan")), ValueError, ["alpha", "nan"]),
    ("alpha-string", lambda: _sim(criterion=21, alpha="0.3"), TypeError, ["alpha", "'0.3'"]),
    ("alpha-with-27", lambda: _sim(criterion=27, alpha=0.3), ValueError, ["alpha", "(27)"]),
    # gains
    ("kp-negative", lambda: _sim(criterion=27, kp=-1), ValueError, ["kp", "-1"]),
    ("kd-negative-one-joint", lambda: _sim(criterion=27, kd=(80, -5)), ValueError, ["kd", "-5"]),
    ("kp-three-values", lambda: _sim(criterion=27, kp=(1, 2, 3)), ValueError, ["kp", "(1, 2, 3)", "2 numbers"]),
    ("kp-nan", lambda: _sim(criterion=27, kp=float("nan")), ValueError, ["kp", "nan"]),
    ("kp-not-a-number", lambda: _sim(criterion=27, kp="abc"), TypeError, ["kp", "'abc'"]),
    ("kp-numeric-string", lambda: _sim(criterion=27, kp="400"), TypeError, ["kp", "'400'"]),
    ("kf-zero", lambda: _sim(criterion=27, kf=0), ValueError, ["kf", "0"]),
    ("kf-negative", lambda: _sim(criterion=27, kf=-1), ValueError, ["kf", "-1"]),
    # durations and rates
    ("duration-zero", lambda: _sim(criterion=27, duration=0), ValueError, ["duration", "0"]),
    ("duration-negative", lambda: _sim(criterion=27, duration=-1), ValueError, ["duration", "-1"]),
    ("duration-string", lambda: _sim(criterion=27, duration="5"), TypeError, ["duration", "'5'"]),
    ("duration-inf", lambda: _sim(criterion=27, duration=float("inf")), ValueError, ["duration", "inf"]),
    ("duration-bool", lambda: _sim(criterion=27, duration=True), TypeError, ["duration", "True"]),
    ("duration-not-whole-control-steps", lambda: _sim(criterion=27, duration=0.0105), ValueError,
     ["duration", "0.0105", "control steps", "0.001"]),
    ("duration-below-one-control-step", lambda: _sim(criterion=27, duration=1e-4), ValueError,
     ["duration", "0.0001", "control steps"]),
    ("control-rate-zero", lambda: _sim(criterion=27, control_rate=0), ValueError, ["control_rate", "0"]),
    ("control-rate-negative", lambda: _sim(criterion=27, control_rate=-1000), ValueError, ["control_rate", "-1000"]),
    ("control-rate-not-dividing-duration", lambda: _sim(criterion=27, control_rate=333), ValueError,
     ["duration", "0.01", "1/control_rate"]),
    ("substeps-zero", lambda: _sim(criterion=27, substeps=0), ValueError, ["substeps", "0"]),
    ("substeps-fractional", lambda: _sim(criterion=27, substeps=2.5), ValueError, ["substeps", "2.5"]),
    ("save-every-zero", lambda: _sim(criterion=27, save_every=0), ValueError, ["save_every", "0"]),
    ("save-every-fractional", lambda: _sim(criterion=27, save_every=1.5), ValueError, ["save_every", "1.5"]),
    # other options
    ("integrator-typo", lambda: _sim(criterion=27, integrator="rk4"), ValueError, ["integrator", "'rk4'"]),
    ("inner-loop-typo", lambda: _sim(criterion=27, inner_loop="papr"), ValueError, ["inner_loop", "'papr'"]),
    ("unknown-keyword", lambda: _sim(criterion=27, duraton=0.01), TypeError, ["duraton"]),
    # the motion
    ("tm-zero", lambda: _sim(criterion=27, tm=0), ValueError, ["tm", "0"]),
    ("tm-negative", lambda: _sim(criterion=27, tm=-3), ValueError, ["tm", "-3"]),
    ("tm-string", lambda: _sim(criterion=27, tm="3"), TypeError, ["tm", "'3'"]),
    ("tm-and-trajectory", lambda: _sim(criterion=27, tm=3.0, trajectory=PaperTrajectory()), ValueError,
     ["tm", "trajectory"]),
    ("trajectory-wrong-type", lambda: _sim(criterion=27, trajectory=[1, 2, 3]), TypeError, ["trajectory", "list"]),
    ("trajectory-wrong-joint-count",
     lambda: _sim(criterion=27, trajectory=SampledTrajectory(_T, np.stack([_T, _T, _T], -1))), ValueError,
     ["trajectory", "3 joints", "2"]),
    # SampledTrajectory
    ("sampled-time-non-monotonic", lambda: SampledTrajectory([0, 1, 2, 1.5, 3, 4, 5], np.zeros((7, 2))),
     ValueError, ["time", "strictly increasing", "time[3] = 1.5"]),
    ("sampled-time-repeated", lambda: SampledTrajectory([0, 1, 1, 2, 3, 4, 5], np.zeros((7, 2))),
     ValueError, ["time", "time[2] = 1.0"]),
    ("sampled-q-nan", lambda: SampledTrajectory(_T, np.where(_T[:, None] > 0.55, np.nan, _Q)),
     ValueError, ["q", "finite", "q[6, 0] = nan"]),
    ("sampled-time-inf", lambda: SampledTrajectory(np.r_[_T[:-1], np.inf], _Q), ValueError,
     ["time", "finite", "time[10] = inf"]),
    ("sampled-too-short", lambda: SampledTrajectory(_T[:5], _Q[:5]), ValueError, ["6 samples", "got 5"]),
    ("sampled-q-wrong-length", lambda: SampledTrajectory(_T, _Q[:-1]), ValueError, ["q", "(10, 2)"]),
    ("sampled-q-1d", lambda: SampledTrajectory(_T, _T), ValueError, ["q", "(11,)"]),
    ("sampled-time-2d", lambda: SampledTrajectory(_Q, _Q), ValueError, ["time", "1-D", "(11, 2)"]),
    ("sampled-time-strings", lambda: SampledTrajectory(["a"] * 11, _Q), TypeError, ["time", "'a'"]),
    # PaperTrajectory
    ("paper-tm-zero", lambda: PaperTrajectory(tm=0), ValueError, ["tm", "0"]),
    ("paper-tm-nan", lambda: PaperTrajectory(tm=float("nan")), ValueError, ["tm", "nan"]),
    ("paper-tm-string", lambda: PaperTrajectory(tm="3"), TypeError, ["tm", "'3'"]),
    ("paper-tm-bool", lambda: PaperTrajectory(tm=True), TypeError, ["tm", "True"]),
    ("paper-qf-nan", lambda: PaperTrajectory(qf=float("nan")), ValueError, ["qf", "nan"]),
    ("paper-qf-string", lambda: PaperTrajectory(qf="x"), TypeError, ["qf", "'x'"]),
    # get_criterion, solve_qp
    ("get-criterion-unknown", lambda: get_criterion(99), ValueError, ["criterion", "99"]),
    ("get-criterion-alpha-2", lambda: get_criterion(21, alpha=2), ValueError, ["alpha", "2"]),
    ("qp-zero-weight", lambda: solve_qp([0], [0], [0], [1], [[1]], [0.5]), ValueError, ["w", "0."]),
    ("qp-nan-torque", lambda: solve_qp([1], [0], [0], [1], [[1]], [np.nan]), ValueError, ["b", "nan"]),
    ("qp-lb-above-ub", lambda: solve_qp([1], [0], [2], [1], [[1]], [0.5]), ValueError, ["lb[0]=2.0", "ub[0]=1.0"]),
    ("qp-wrong-length", lambda: solve_qp([1, 1], [0], [0], [1], [[1]], [0.5]), ValueError, ["w", "length 1", "2"]),
    # models (most model-file cases live in tests/test_models.py)
    ("model-wrong-type", lambda: nmsim.simulate(42, criterion=27, duration=D), TypeError, ["source", "int"]),
    ("model-missing-file", lambda: nmsim.simulate("nosuch.toml", criterion=27, duration=D), ModelFileError,
     ["nosuch.toml", "no such file"]),
    ("model-name-typo", lambda: nmsim.simulate("rengifo2011", criterion=27, duration=D), ModelFileError,
     ["rengifo2011", "rengifo2010"]),
]


@pytest.mark.parametrize("call,exc,words", [c[1:] for c in BAD_API], ids=[c[0] for c in BAD_API])
def test_bad_api_input(call, exc, words):
    with pytest.raises(exc) as info:
        call()
    msg = str(info.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)


def test_bad_model_file_fields(tmp_path):
    """Model files: a negative fo, a misspelled key, a file that is not TOML."""
    cases = [
        (_bad_model_file(tmp_path, "fo = 900.0", "fo = -3.0", "neg.toml"), ["neg.toml", "fo", "-3.0"]),
        (_bad_model_file(tmp_path, "tau_a = 0.04", "tau_act = 0.04", "typo.toml"), ["typo.toml", "tau_act"]),
        (_bad_model_file(tmp_path, "gravity = 9.81", "gravity = ", "toml.toml"), ["toml.toml", "TOML"]),
    ]
    for path, words in cases:
        with pytest.raises(ModelFileError) as info:
            nmsim.simulate(path, criterion=27, duration=D)
        for w in words:
            assert w in str(info.value), (w, str(info.value))


def test_write_and_read_bad_input(tmp_path):
    ds = _sim(criterion=27)
    with pytest.raises(TypeError, match=r"ds must be an xarray.Dataset.*dict"):
        write_netcdf({"q": 1}, tmp_path / "a.nc")
    with pytest.raises(TypeError, match=r"force must be True or False, got 'yes'"):
        write_netcdf(ds, tmp_path / "a.nc", force="yes")
    with pytest.raises(TypeError, match=r"path must be a str or os.PathLike, got int 42"):
        write_netcdf(ds, 42)
    existing = tmp_path / "exists.nc"
    existing.write_bytes(b"precious")
    with pytest.raises(FileExistsError, match=r"exists.nc exists; pass force=True"):
        write_netcdf(ds, existing)
    assert existing.read_bytes() == b"precious"
    with pytest.raises(FileNotFoundError, match=r"nosuch.nc: no such file"):
        read_netcdf(tmp_path / "nosuch.nc")
    junk = tmp_path / "junk.nc"
    junk.write_text("not netcdf")
    with pytest.raises(OSError, match=r"junk.nc: cannot read as NetCDF"):
        read_netcdf(junk)
    assert not list(tmp_path.glob("*.partial")) and not list(tmp_path.glob(".*.partial"))


def test_integration_step_is_a_divisor_of_the_control_step_by_construction():
    """There is no separate integration step to get wrong: no entry point takes
    one (h = 1/(control_rate * substeps), substeps an integer >= 1, checked by
    A29-A30). Issue 17: the arithmetic this test used to check (dt_control == 7
    dt) could not fail; what can is a new step option, refused here by name."""
    import inspect

    from nmsim.simulation.batch import simulate_batch

    step_words = {"dt", "h", "step", "time_step", "integration_step", "dt_integration"}
    for fn in (nmsim.simulate, simulate_batch, make_settings, nmsim.track):
        taken = step_words & set(inspect.signature(fn).parameters)
        assert not taken, (fn.__name__, taken)
    with pytest.raises(TypeError, match="unexpected keyword argument 'dt'"):
        make_settings(2, criterion=27, dt=1e-4)
    with pytest.raises(TypeError, match="'dt'"):
        nmsim.simulate(criterion=27, duration=D, dt=1e-4)


def test_batch_bad_input():
    batch = pytest.importorskip("nmsim.simulation.batch")
    with pytest.raises(ValueError, match="runs is empty"):
        batch.simulate_batch([], duration=D)
    with pytest.raises(TypeError, match="'foo'"):
        batch.simulate_batch([{"criterion": 27, "foo": 1}], duration=D)
    with pytest.raises(ValueError, match=r"workers.*got 0"):
        batch.simulate_batch([{"criterion": 27}], duration=D, workers=0)


# ------------------------------------------------------------- meta: unknown kwargs
def _public_calls(tmp_path):
    ds = _sim(criterion=27)
    nc = write_netcdf(ds, tmp_path / "ok.nc")
    calls = {
        "nmsim.simulate": lambda **kw: nmsim.simulate(MODEL, criterion=27, duration=D, **kw),
        "nmsim.load_model": lambda **kw: nmsim.load_model("rengifo2010", **kw),
        "Model.replace": lambda **kw: MODEL.replace(**kw),
        "make_settings": lambda **kw: make_settings(2, criterion=27, **kw),
        "get_criterion": lambda **kw: get_criterion(27, **kw),
        "solve_qp": lambda **kw: solve_qp([1.0], [0.0], [0.0], [1.0], [[1.0]], [0.5], **kw),
        "write_netcdf": lambda **kw: write_netcdf(ds, tmp_path / "new.nc", **kw),
        "read_netcdf": lambda **kw: read_netcdf(nc, **kw),
        "SampledTrajectory": lambda **kw: SampledTrajectory(_T, _Q, **kw),
        "PaperTrajectory": lambda **kw: PaperTrajectory(**kw),
    }
    try:
        from nmsim.analysis.summary import summarize
        calls["summarize"] = lambda **kw: summarize(ds, **kw)
    except ImportError:
        pass
    try:
        from nmsim.simulation.batch import simulate_batch
        calls["simulate_batch"] = lambda **kw: simulate_batch([{"criterion": 27}], duration=D, **kw)
    except ImportError:
        pass
    try:
        from nmsim.reproduce import reproduce
        calls["reproduce"] = lambda **kw: reproduce(tmp_path / "repro", progress=False, **kw)
    except ImportError:
        pass
    return calls


def test_every_public_function_rejects_unknown_keywords(tmp_path):
    calls = _public_calls(tmp_path)
    for name, call in calls.items():
        with pytest.raises(TypeError) as info:
            call(no_such_option=1)
        assert "no_such_option" in str(info.value), (name, str(info.value))
    assert not (tmp_path / "new.nc").exists()


def test_reproduce_rejects_unknown_keyword_before_touching_disk(tmp_path):
    from nmsim.reproduce import reproduce

    with pytest.raises(TypeError):
        reproduce(tmp_path / "repro", progress=False, no_such_option=1)
    assert not (tmp_path / "repro").exists()


# =============================================================== 1. bad inputs, CLI
def _cli(capsys, *args):
    from nmsim.cli.main import main

    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def _one_error_line(err, words):
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("nmsim: error: "), err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], (w, lines[0])


SIM = ("simulate", "--criterion", "27", "--duration", "0.01")

BAD_CLI = [
    ("criterion-unknown", ("simulate", "--criterion", "22", "--out", "{out}"), ["--criterion", "'22'"]),
    ("duration-not-a-number", ("simulate", "--criterion", "27", "--duration", "abc", "--out", "{out}"),
     ["--duration", "'abc'"]),
    ("duration-zero", ("simulate", "--criterion", "27", "--duration", "0", "--out", "{out}"), ["duration", "0.0"]),
    ("duration-not-whole-steps", ("simulate", "--criterion", "27", "--duration", "0.0105", "--out", "{out}"),
     ["duration", "0.0105", "control steps"]),
    ("alpha-above-1", ("simulate", "--criterion", "21", "--alpha", "2", "--duration", "0.01", "--out", "{out}"),
     ["alpha", "2.0"]),
    ("alpha-with-27", SIM + ("--alpha", "0.3", "--out", "{out}"), ["alpha", "(27)"]),
    ("kp-not-a-number", SIM + ("--kp", "abc", "--out", "{out}"), ["--kp", "'abc'"]),
    ("kp-negative", SIM + ("--kp=-5", "--out", "{out}"), ["kp", "-5.0"]),
    ("kd-three-values", SIM + ("--kd", "1,2,3", "--out", "{out}"), ["kd", "(1.0, 2.0, 3.0)"]),
    ("tm-negative", SIM + ("--tm=-1", "--out", "{out}"), ["tm", "-1.0"]),
    ("save-every-zero", SIM + ("--save-every", "0", "--out", "{out}"), ["--save-every", "0"]),
    ("integrator-typo", SIM + ("--integrator", "rk4", "--out", "{out}"), ["--integrator", "'rk4'"]),
    ("inner-loop-typo", SIM + ("--inner-loop", "papr", "--out", "{out}"), ["--inner-loop", "'papr'"]),
    ("model-missing", SIM + ("--model", "nosuch.toml", "--out", "{out}"), ["nosuch.toml", "no such file"]),
    ("model-bad-field", SIM + ("--model", "{bad}", "--out", "{out}"), ["bad.toml", "fo", "-3.0"]),
    ("out-missing", SIM, ["--out"]),
    ("unknown-option", SIM + ("--out", "{out}", "--bogus"), ["--bogus"]),
    ("out-is-directory", SIM + ("--out", "{dir}"), ["--out", "directory"]),
    ("model-check-bad-file", ("model", "check", "{bad}"), ["bad.toml", "fo", "-3.0"]),
    ("model-show-unknown", ("model", "show", "nosuch"), ["'nosuch'", "rengifo2010"]),
]


@pytest.mark.parametrize("args,words", [c[1:] for c in BAD_CLI], ids=[c[0] for c in BAD_CLI])
def test_bad_cli_input(capsys, tmp_path, args, words):
    bad = _bad_model_file(tmp_path, "fo = 900.0", "fo = -3.0")
    out = tmp_path / "out.nc"
    subst = {"{out}": str(out), "{bad}": str(bad), "{dir}": str(tmp_path)}
    rc, _, err = _cli(capsys, *(subst.get(a, a) for a in args))
    assert rc == 2
    _one_error_line(err, words)
    assert not out.exists()
    assert not list(tmp_path.glob(".*.partial"))


def test_cli_refuses_to_overwrite_without_force(capsys, tmp_path):
    out = tmp_path / "r.nc"
    out.write_bytes(b"an earlier result")
    rc, _, err = _cli(capsys, *SIM, "--out", out)
    assert rc == 2
    _one_error_line(err, [str(out), "exists", "--force"])
    assert out.read_bytes() == b"an earlier result"
    rc, _, _ = _cli(capsys, *SIM, "--out", out, "--force")
    assert rc == 0
    assert read_netcdf(out).attrs["run_status"] == "completed"


@pytest.mark.parametrize("args", [("simulat", "--criterion", "27"), ("model", "check"),
                                  ("figures", "--out", "{file}")],
                         ids=["unknown-subcommand", "model-check-no-file", "figures-out-is-file"])
def test_cli_usage_errors_are_one_line(capsys, tmp_path, args):
    f = tmp_path / "file"
    f.write_text("")
    rc, _, err = _cli(capsys, *(str(f) if a == "{file}" else a for a in args))
    assert rc == 2
    _one_error_line(err, [])


def test_cli_console_script_prints_no_traceback(tmp_path):
    """The installed entry point, out of process: a bad option is one line, exit 2."""
    proc = subprocess.run([sys.executable, "-m", "nmsim", "simulate", "--criterion", "21", "--alpha", "7",
                           "--duration", "0.01", "--out", str(tmp_path / "x.nc")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    _one_error_line(proc.stderr, ["alpha", "7.0"])


# =============================================================== 2./5. injected faults
def _flags_any(ds):
    return int(np.bitwise_or.reduce(ds.step_flags.values.astype(np.int64)))


def _assert_completed_and_finite(ds, n_ticks):
    assert ds.attrs["run_status"] == "completed"
    assert ds.sizes["time"] == n_ticks
    for name in ("q", "qdot", "torque_des", "torque", "force_des", "force", "force_min", "force_max",
                 "activation", "excitation", "fiber_length_norm", "fiber_velocity_norm", "lmt"):
        assert np.all(np.isfinite(ds[name].values)), name
    assert np.all(ds.qp_status.values >= 0)
    assert ds.attrs["qp_fallback_steps"] == int(np.sum(ds.qp_status.values == 1))


MEASURED = ("q", "qdot", "q_des", "qdot_des", "activation", "fiber_length_norm", "lmt")
COMMANDED = ("torque_des", "torque", "force_des", "force", "force_min", "force_max", "excitation",
             "fiber_velocity_norm")


def _assert_stopped_cleanly(ds, t_stop, n_ticks, cause_flag, *, nonfinite=False):
    """Stopped at ``t_stop`` for ``cause_flag``; every tick before the stop is
    finite; the stop tick keeps the measured state and marks the controller's
    outputs NaN (never a made-up number) with qp_status = -1."""
    status = ds.attrs["run_status"]
    assert status.startswith(f"stopped at t = {t_stop:.4f} s: "), status
    assert st.FLAG_NAMES[cause_flag] in status
    assert ds.sizes["time"] == n_ticks
    assert float(ds.time[-1]) == pytest.approx(t_stop)
    assert ds.step_flags.values[-1] & cause_flag
    assert not np.any(ds.step_flags.values[:-1] & st.STOP_FLAGS)
    assert ds.qp_status.values[-1] == st.QP_NOT_RUN and np.all(ds.qp_status.values[:-1] >= 0)
    for name in MEASURED + COMMANDED:
        assert np.all(np.isfinite(ds[name].values[:-1])), name
    for name in COMMANDED:
        assert np.all(np.isnan(ds[name].values[-1])), name
    if not nonfinite:
        for name in MEASURED:
            assert np.all(np.isfinite(ds[name].values[-1])), name


def _inside_envelope(ds, rtol=1e-9):
    tol = rtol * np.maximum(ds.force_max.values, 1.0)
    return bool(np.all(ds.force_des.values >= ds.force_min.values - tol)
                and np.all(ds.force_des.values <= ds.force_max.values + tol))


def _backends():
    """The backends simulate() offers: ("compiled", "reference") before the
    integrator redesign, the default only after it (split vs Radau agreement is
    tests/test_closed_loop.py's)."""
    import inspect

    return ["compiled", "reference"] if "backend" in inspect.signature(nmsim.simulate).parameters else [None]


def _backend(backend):
    return {} if backend is None else {"backend": backend}


@pytest.mark.parametrize("backend", _backends(), ids=lambda b: b or "default")
def test_fault_impossible_torque_tiny_fo(backend):
    """fo = 1 N for every muscle: the muscles cannot hold the arm, so criterion
    (27)'s QP is infeasible; the fallback keeps force_des inside the envelope and
    gets as close as possible to the desired torque."""
    ds = nmsim.simulate(MODEL.replace(fo=1.0), criterion=27, duration=0.1, **_backend(backend))
    _assert_completed_and_finite(ds, 101)
    fb = ds.qp_status.values == 1
    assert fb.sum() == 57
    assert _inside_envelope(ds)
    # a fallback tick does not reach the demanded torque (it is not achievable) ...
    R = ds.moment_arm.transpose(..., "joint", "muscle").values   # (joint, muscle) or, posture-dependent, (time, joint, muscle)
    produced = np.einsum("...jm,tm->tj", R, ds.force_des.values) if R.ndim == 2 else \
        np.einsum("tjm,tm->tj", R, ds.force_des.values)
    gap = np.abs(ds.torque_des.values - produced).max(axis=1)
    assert np.all(gap[fb] > 1e-6)
    # ... an optimal tick does
    assert np.all(gap[~fb] < 1e-6 * np.maximum(np.abs(ds.torque_des.values[~fb]).max(axis=1), 1.0))


def test_fault_impossible_torque_huge_gains():
    ds = _sim(criterion=27, kp=1e6, kd=2000.0, duration=0.1)
    _assert_completed_and_finite(ds, 101)
    assert ds.attrs["qp_fallback_steps"] == 16
    assert _inside_envelope(ds)


def test_fault_extreme_trajectory_amplitude():
    """A desired motion of 1e200 rad: the torque demand is absurd but finite;
    every tick after the first falls back to the closest achievable torque."""
    ds = _sim(criterion=27, trajectory=PaperTrajectory(qf=1e200), duration=0.05)
    _assert_completed_and_finite(ds, 51)
    assert ds.qp_status.values[0] == 0 and np.all(ds.qp_status.values[1:] == 1)
    assert _inside_envelope(ds)


@pytest.mark.parametrize("criterion", [21, 27])
def test_fault_very_weak_muscle(criterion):
    """m3 (elbow flexor) with fo = 1 N: the others take over; nothing breaks."""
    fo = MODEL.fo.copy()
    fo[2] = 1.0
    ds = nmsim.simulate(MODEL.replace(fo=fo), criterion=criterion, duration=0.2)
    _assert_completed_and_finite(ds, 201)
    m3 = ds.force.sel(muscle="m3_elbow_flexor").values
    assert np.all(np.abs(m3) < 5.0)  # N: a 1 N muscle never produces a large force
    if criterion == 27:
        assert _inside_envelope(ds)


def test_fault_very_fast_motion_saturates():
    """tm = 0.3 s: criterion (21) asks for more than m3 can give (force_des >
    force_max, activation saturates, clipped commands flagged); criterion (27)
    falls back on most ticks. Both complete with every tick finite."""
    d21 = _sim(criterion=21, tm=0.3, duration=0.6)
    _assert_completed_and_finite(d21, 601)
    assert _flags_any(d21) & st.FLAG_ACTIVATION_CLIPPED
    assert (d21.force_des > d21.force_max).any()
    assert float(d21.activation.max()) >= 0.99
    d27 = _sim(criterion=27, tm=0.3, duration=0.6)
    _assert_completed_and_finite(d27, 601)
    assert d27.attrs["qp_fallback_steps"] == 340
    assert _inside_envelope(d27)


def test_fault_tendon_goes_slack():
    """Short fibers (lo = 2 cm, so they shorten at most 2 cm/s, (5)) on a fast
    motion: the path shortens faster than the fibers can, and tendons go slack
    (FLAG_TENDON_SLACK, an information flag); a slack tendon carries exactly
    zero force. (With the paper's lo the fibers keep up: since the fiber solve
    no longer stalls, lmt_rest = 0.6 (lo + ls) keeps every tendon taut.)"""
    m = MODEL.replace(lo=0.02, lmt_rest=0.02 + MODEL.ls)
    ds = nmsim.simulate(m, criterion=20, tm=0.6, duration=0.3)
    _assert_completed_and_finite(ds, 301)
    slack_ticks = (ds.step_flags.values & st.FLAG_TENDON_SLACK) != 0
    assert slack_ticks.any()
    lt = ds.lmt.values - ds.fiber_length_norm.values * m.lo
    slack = lt < m.ls
    assert np.array_equal(slack.any(axis=1), slack_ticks)
    assert np.all(ds.force.values[slack] == 0.0)


def test_fault_fiber_outside_valid_range():
    """lmt_rest = 0.5 (lo + ls): fibers leave [0.25, 1.75] lo, the curves'
    fitted range. Flagged on exactly those ticks; the run goes on (not a stop)."""
    m = MODEL.replace(lmt_rest=0.5 * MODEL.lmt_rest)
    ds = nmsim.simulate(m, criterion=27, tm=0.6, duration=0.3)
    _assert_completed_and_finite(ds, 301)
    from nmsim.muscle.families.rengifo2010 import FIBER_RANGE   # the range is the family's (issue 17 #11)

    lbar = ds.fiber_length_norm.values
    out = ((lbar < FIBER_RANGE[0]) | (lbar > FIBER_RANGE[1])).any(axis=1)
    assert out.any()
    assert np.array_equal(out, (ds.step_flags.values & st.FLAG_FIBER_RANGE) != 0)


def test_fault_infeasible_from_the_start():
    """lmt_rest = lmt_rest + 0.2 m: even the initial equilibrium is infeasible
    (initial_qp_status = 1); every tick falls back, the run completes."""
    ds = nmsim.simulate(MODEL.replace(lmt_rest=MODEL.lmt_rest + 0.2), criterion=27, duration=0.05)
    _assert_completed_and_finite(ds, 51)
    assert ds.attrs["initial_qp_status"] == 1
    assert np.all(ds.qp_status.values == 1)
    assert _flags_any(ds) & st.FLAG_FIBER_RANGE


def test_fault_fiber_collapse_stops_at_t0():
    """lmt_rest = 0.3 x built-in: the equilibrium fiber length is <= 0; the run
    stops at its first tick (fiber collapse), keeping that tick."""
    ds = nmsim.simulate(MODEL.replace(lmt_rest=0.3 * MODEL.lmt_rest), criterion=27, duration=0.05)
    _assert_stopped_cleanly(ds, 0.0, 1, st.FLAG_FIBER_COLLAPSE)
    assert np.any(ds.fiber_length_norm.values[-1] <= 0.0)


KT2 = MODEL.replace(Kt=2.0)


#: The rupture scenarios pin their integration step (h = 0.1 ms): the tick at which
#: a non-physical Kt = 2 tendon passes 1.1 ls moves by a millisecond with h.
RUPTURE_SUBSTEPS = 10


@pytest.mark.parametrize("backend", _backends(), ids=lambda b: b or "default")
def test_fault_tendon_rupture_mid_run(backend):
    """Kt = 2 and the fast motion tm = 0.3 s: a tendon passes 1.1 ls at
    t = 0.055 s (0.054 s before the fiber-solve fix of issue 8); the 55 ticks
    before are kept and finite; both backends agree."""
    ds = nmsim.simulate(KT2, criterion=20, tm=0.3, duration=0.1, substeps=RUPTURE_SUBSTEPS, **_backend(backend))
    _assert_stopped_cleanly(ds, 0.055, 56, st.FLAG_TENDON_RUPTURE)
    lt = ds.lmt.values[-1] - ds.fiber_length_norm.values[-1] * KT2.lo
    assert np.any(lt > 1.1 * KT2.ls)
    lt_before = ds.lmt.values[:-1] - ds.fiber_length_norm.values[:-1] * KT2.lo
    assert np.all(lt_before <= 1.1 * KT2.ls)


def test_fault_tendon_rupture_at_rest():
    """Kt = 1: holding the arm at rest already stretches a tendon past rupture."""
    ds = nmsim.simulate(MODEL.replace(Kt=1.0), criterion=27, duration=0.05)
    _assert_stopped_cleanly(ds, 0.0, 1, st.FLAG_TENDON_RUPTURE)


def test_fault_stop_tick_kept_when_decimating():
    """save_every = 10: the stop tick (0.055 s, off the saved grid) is kept."""
    ds = nmsim.simulate(KT2, criterion=20, tm=0.3, duration=0.1, substeps=RUPTURE_SUBSTEPS, save_every=10)
    assert ds.time.values[:-1] == pytest.approx([0.0, 0.01, 0.02, 0.03, 0.04, 0.05])
    assert float(ds.time[-1]) == pytest.approx(0.055)
    assert ds.attrs["run_status"].startswith("stopped at t = 0.0550 s")


def test_fault_runaway_joint():
    """Segments of 1 g and 1e-6 kg m^2: the muscles fling the arm; the run stops
    at 2 ms on runaway (and rupture), keeping the ticks before."""
    ds = nmsim.simulate(MODEL.replace(inertia=1e-6, mass=1e-3), criterion=27, duration=0.1)
    _assert_stopped_cleanly(ds, 0.002, 3, st.FLAG_RUNAWAY)
    last = ds.isel(time=-1)
    assert np.any(np.abs(last.q.values) > Q_LIMIT) or np.any(np.abs(last.qdot.values) > QD_LIMIT)


def test_fault_nan_in_state_injected(monkeypatch):
    """NaN injected into the plant state after 20 control steps (an integrator
    registered for the test: the compiled split step, then the poison): the
    run stops at t = 0.020 s on 'non-finite state'; ticks 0..19 are kept."""
    from nmsim.simulation import integrators as integ

    class Poisoned(integ.Integrator):
        name, description, compiled = "poisoned", "split step, NaN after 20 control steps (test)", False
        calls = 0

        def advance(self, pk, u, dt, q, qd, a, L, wk):
            Poisoned.calls += 1
            nsub = 5
            for _ in range(nsub):
                integ.split_step(pk, u, dt / nsub, q, qd, a, L, wk)
            if Poisoned.calls == 20:
                q[:] = np.nan
            return 0

    monkeypatch.setitem(integ.INTEGRATORS, "poisoned", Poisoned)
    ds = _sim(criterion=27, duration=0.05, integrator="poisoned")
    _assert_stopped_cleanly(ds, 0.020, 21, st.FLAG_NONFINITE, nonfinite=True)
    assert ds.step_flags.values[-1] == st.FLAG_NONFINITE
    assert np.all(np.isnan(ds.q.values[-1]))


# =============================================================== 3. output safety
def test_stopped_run_round_trips_through_netcdf(tmp_path):
    ds = nmsim.simulate(KT2, criterion=20, tm=0.3, duration=0.1)
    back = read_netcdf(write_netcdf(ds, tmp_path / "stopped.nc"))
    assert back.attrs["run_status"] == ds.attrs["run_status"]
    assert back.sizes == ds.sizes
    for name in ds.data_vars:
        np.testing.assert_array_equal(back[name].values, ds[name].values)


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), OSError(28, "No space left on device")],
                         ids=["ctrl-c", "disk-full"])
def test_interrupted_write_leaves_nothing(tmp_path, monkeypatch, exc):
    """to_netcdf dies half way (Ctrl-C, disk full): no target, no temporary file;
    an existing target (with force=True) is left intact."""
    ds = _sim(criterion=27)
    real = xr.Dataset.to_netcdf

    def dies_mid_write(self, path, *args, **kwargs):
        Path(path).write_bytes(b"\x89HDF\r\n half a file")
        raise exc

    monkeypatch.setattr(xr.Dataset, "to_netcdf", dies_mid_write)
    target = tmp_path / "r.nc"
    with pytest.raises(type(exc)):
        write_netcdf(ds, target)
    assert list(tmp_path.iterdir()) == []
    target.write_bytes(b"earlier result")
    with pytest.raises(type(exc)):
        write_netcdf(ds, target, force=True)
    assert target.read_bytes() == b"earlier result"
    assert [p.name for p in tmp_path.iterdir()] == ["r.nc"]
    monkeypatch.setattr(xr.Dataset, "to_netcdf", real)
    write_netcdf(ds, target, force=True)
    assert read_netcdf(target).sizes["time"] == 11


def test_cli_faulting_run_writes_file_and_exits_1(capsys, tmp_path):
    model = tmp_path / "kt2.toml"
    model.write_text(model_to_toml(KT2))
    out = tmp_path / "f.nc"
    rc, stdout, err = _cli(capsys, "simulate", "--model", model, "--criterion", "20", "--tm", "0.3",
                           "--duration", "0.1", "--substeps", str(RUPTURE_SUBSTEPS), "--out", out)
    assert rc == 1
    assert "Traceback" not in err
    assert "run status: stopped at t = 0.0550 s: tendon past rupture" in stdout
    assert "stopped early" in err and "t = 0.055 s" in err and str(out) in err
    ds = read_netcdf(out)
    assert ds.sizes["time"] == 56
    assert ds.attrs["run_status"].startswith("stopped at t = 0.0550 s")
    assert np.all(np.isfinite(ds.q.values))


def test_cli_ctrl_c_during_run_writes_nothing(capsys, tmp_path, monkeypatch):
    import nmsim.simulation.api as api

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(api, "simulate", interrupted)
    out = tmp_path / "r.nc"
    rc, _, err = _cli(capsys, *SIM, "--out", out)
    assert rc == 130
    assert "interrupted" in err and "nothing written" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_cli_write_failure_is_one_line(capsys, tmp_path, monkeypatch):
    def disk_full(self, *args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", disk_full)
    out = tmp_path / "r.nc"
    try:
        rc, _, err = _cli(capsys, *SIM, "--out", out)
    finally:
        assert list(tmp_path.iterdir()) == []  # atomic: nothing left behind either way
    assert rc != 0
    _one_error_line(err, ["No space left"])


# =============================================================== 4. issue 12: the edges
# Rows S1-S... of docs/robustness.md; the out-of-process versions of the CLI
# cases are in tests/test_cli_safety.py.
from nmsim.errors import NmsimError, OutputExistsError, OutputPathError, OutputTooLargeError  # noqa: E402
from nmsim.io.limits import check_output_size  # noqa: E402
from nmsim.io.safety import atomic_write, check_output_folder, check_output_target  # noqa: E402


def _targets(tmp_path):
    os.mkfifo(tmp_path / "fifo")
    os.symlink("fifo", tmp_path / "link_to_fifo")
    os.symlink("nowhere.nc", tmp_path / "dangling.nc")
    (tmp_path / "adir").mkdir()
    (tmp_path / "afile").write_text("a file")
    (tmp_path / "run42.nc").write_bytes(b"old")
    os.symlink("run42.nc", tmp_path / "latest.nc")


SAFETY = [  # (id, target, force, exception, exact message with {d} for the folder)
    ("dev-null", "/dev/null", True, OutputPathError,
     "/dev/null is a character device, not a regular file; refusing to replace it (even with force=True)"),
    ("fifo", "{d}/fifo", True, OutputPathError,
     "{d}/fifo is a FIFO (named pipe), not a regular file; refusing to replace it (even with force=True)"),
    ("symlink-to-fifo", "{d}/link_to_fifo", True, OutputPathError,
     "{d}/link_to_fifo (a symbolic link to {d}/fifo) is a FIFO (named pipe), not a regular file; "
     "refusing to replace it (even with force=True)"),
    ("dangling-symlink", "{d}/dangling.nc", True, OutputPathError,
     "{d}/dangling.nc is a symbolic link to {d}/nowhere.nc, which does not exist; refusing to write through it"),
    ("directory", "{d}/adir", True, OutputPathError,
     "{d}/adir is a directory, not a regular file; refusing to replace it (even with force=True)"),
    ("parent-is-a-file", "{d}/afile/x.nc", True, OutputPathError,
     "cannot write {d}/afile/x.nc: {d}/afile is a regular file, not a directory"),
    ("proc", "/proc/x.nc", True, OutputPathError,
     "cannot write /proc/x.nc: cannot create files in /proc: No such file or directory"),
    ("symlink-to-file-no-force", "{d}/latest.nc", False, OutputExistsError,
     "{d}/latest.nc exists; pass force=True to overwrite it"),
]


@pytest.mark.parametrize("target,force,exc,message", [c[1:] for c in SAFETY], ids=[c[0] for c in SAFETY])
def test_output_target_refused(tmp_path, target, force, exc, message):
    """Every writer (NetCDF here; figures, summary.json, .sto and Zarr share
    atomic_write) refuses these targets before writing, whatever force says."""
    _targets(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    ds = xr.Dataset({"step_flags": ("time", np.zeros(2, dtype=np.int32))}, coords={"time": [0.0, 1.0]})
    target = target.format(d=tmp_path)
    with pytest.raises(exc) as info:
        write_netcdf(ds, target, force=force)
    assert str(info.value) == message.format(d=tmp_path)
    assert isinstance(info.value, NmsimError) and isinstance(info.value, OSError)
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert stat.S_ISFIFO(os.lstat(tmp_path / "fifo").st_mode) and stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_output_symlink_to_a_regular_file_is_written_through(tmp_path):
    _targets(tmp_path)
    ds = xr.Dataset({"x": ("t", np.arange(3.0))})
    assert write_netcdf(ds, tmp_path / "latest.nc", force=True) == tmp_path / "run42.nc"
    assert os.readlink(tmp_path / "latest.nc") == "run42.nc"
    assert read_netcdf(tmp_path / "latest.nc").x.values.tolist() == [0.0, 1.0, 2.0]


def test_cli_symlink_to_a_regular_file_is_written_through(capsys, tmp_path):
    """A link to a regular file: refused without --force; with --force the file
    it names is replaced (atomically) and the link is kept."""
    _targets(tmp_path)
    rc, _, err = _cli(capsys, *SIM, "--out", tmp_path / "latest.nc")
    assert rc == 2
    _one_error_line(err, ["latest.nc exists; pass --force to overwrite it"])
    rc, _, err = _cli(capsys, *SIM, "--out", tmp_path / "latest.nc", "--force")
    assert rc == 0, err
    assert os.readlink(tmp_path / "latest.nc") == "run42.nc"
    assert read_netcdf(tmp_path / "run42.nc").sizes["time"] == 11
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".partial")]


def test_output_zarr_store_targets(tmp_path):
    """kind="directory" (a Zarr store): absent, empty or an existing store (with
    force) only; written to a temporary folder, then renamed."""
    store = tmp_path / "s.zarr"

    def write(tmp):
        (Path(tmp) / ".zgroup").write_text('{"zarr_format": 2}')

    assert atomic_write(store, write, kind="directory") == store
    with pytest.raises(OutputExistsError, match=r"s.zarr exists \(a Zarr store\); pass force=True"):
        check_output_target(store, kind="directory")
    atomic_write(store, write, force=True, kind="directory")
    (tmp_path / "empty").mkdir()
    assert check_output_target(tmp_path / "empty", kind="directory") == tmp_path / "empty"
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "notes.txt").write_text("mine")
    with pytest.raises(OutputPathError, match="neither empty nor a Zarr store"):
        check_output_target(tmp_path / "full", force=True, kind="directory")
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputPathError, match="is a regular file, not a directory"):
        check_output_target(tmp_path / "f", force=True, kind="directory")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "f", "full", "s.zarr"]


def test_output_folder_checks(tmp_path):
    (tmp_path / "afile").write_text("")
    assert check_output_folder(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()          # nothing created by a check
    with pytest.raises(OutputPathError, match=r"afile is a regular file, not a directory"):
        check_output_folder(tmp_path / "afile" / "figs")
    assert list(tmp_path.iterdir()) == [tmp_path / "afile"]


def test_write_error_names_the_target_not_the_temporary(tmp_path, monkeypatch):
    def disk_full(self, path, *args, **kwargs):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(xr.Dataset, "to_netcdf", disk_full)
    with pytest.raises(OutputPathError) as info:
        write_netcdf(xr.Dataset(), tmp_path / "r.nc")
    assert str(info.value) == f"cannot write {tmp_path / 'r.nc'}: [Errno 28] No space left on device"
    assert ".partial" not in str(info.value) and list(tmp_path.iterdir()) == []


def test_output_size_refused_before_allocating():
    # without keep= the guard counts every variable a run may record, the moment arms
    # (2 x 6 per tick) included: 698 GiB, not the 608 GiB of a constant-path model (issue 17 #5)
    with pytest.raises(OutputTooLargeError) as info:
        check_output_size(10**9, 2, 6, limit_bytes=2**33)
    assert str(info.value) == (
        "the run would need about 698 GiB of memory (1,000,000,001 ticks kept, 1,000,000,000 control steps), "
        "above the limit of 8 GiB (limit_bytes); shorten duration: its trajectory, sampled at every control "
        "step, alone needs 104 GiB whatever save_every is")
    with pytest.raises(OutputTooLargeError) as info:
        check_output_size(10**7, 2, 6, limit_bytes=2**31)
    assert "keep fewer ticks with save_every (e.g. save_every=" in str(info.value)
    assert "--save-every" in info.value.cli_message and "save_every=" not in info.value.cli_message
    assert check_output_size(5000, 2, 6) < 10 * 2**20       # the paper's run: a few MB


def test_cli_huge_duration_is_refused_in_one_line(capsys, tmp_path, monkeypatch):
    import nmsim.simulation.api as api

    monkeypatch.setattr(api, "simulate", lambda *a, **k: pytest.fail("must not run"))
    for extra in ((), ("--save-every", "1000")):
        rc, _, err = _cli(capsys, "simulate", "--criterion", "27", "--duration", "1e6", *extra,
                          "--out", tmp_path / "big.nc")
        assert rc == 2
        _one_error_line(err, ["GiB", "--duration"])
        assert "save_every" not in err
    assert list(tmp_path.iterdir()) == []


def test_cli_internal_error_is_a_bug_not_a_user_error(capsys, tmp_path, monkeypatch):
    import nmsim.simulation.api as api

    def broken(*args, **kwargs):
        raise TypeError("injected internal error")

    monkeypatch.setattr(api, "simulate", broken)
    rc, _, err = _cli(capsys, *SIM, "--out", tmp_path / "x.nc")
    assert rc == 1
    assert "Traceback (most recent call last)" in err and "TypeError: injected internal error" in err
    assert err.strip().splitlines()[-1].startswith("nmsim: this is a bug in nmsim")
    assert "nmsim: error:" not in err and list(tmp_path.iterdir()) == []


def _with_warnings(model, warnings):
    m = model.replace()
    object.__setattr__(m, "warnings", tuple(warnings))
    return m


def test_cli_model_warnings_are_printed_stored_and_strict(capsys, tmp_path, monkeypatch):
    import nmsim.models

    warned = _with_warnings(MODEL, ["m3_elbow_flexor: lmt_rest puts the tendon 40 % past slack",
                                    "upper_arm: inertia below a uniform rod's"])
    monkeypatch.setattr(nmsim.models, "load_model", lambda source: warned)
    out = tmp_path / "w.nc"
    rc, _, err = _cli(capsys, *SIM, "--out", out)
    assert rc == 0, err
    assert err.strip().splitlines() == [
        "nmsim: warning: rengifo2010: m3_elbow_flexor: lmt_rest puts the tendon 40 % past slack",
        "nmsim: warning: rengifo2010: upper_arm: inertia below a uniform rod's"]
    assert json.loads(read_netcdf(out).attrs["model_warnings"]) == list(warned.warnings)
    rc, _, err = _cli(capsys, *SIM, "--out", tmp_path / "s.nc", "--strict")
    assert rc == 2
    _one_error_line(err, ["lmt_rest", "(and 1 more warning)", "--strict"])
    assert not (tmp_path / "s.nc").exists()


def test_cli_fallback_warning_and_result_record_it(capsys, tmp_path, monkeypatch):
    """F1's run (fo = 1 N): 57 of 101 ticks fall back, > 5 %: a warning line, and the file says so;
    more than half: run status "unreliable", exit 1 (issue 17 #13)."""
    import nmsim.models

    monkeypatch.setattr(nmsim.models, "load_model", lambda source: MODEL.replace(fo=1.0))
    out = tmp_path / "weak.nc"
    rc, stdout, err = _cli(capsys, "simulate", "--criterion", "27", "--duration", "0.1", "--out", out)
    assert rc == 1, err
    line = ("nmsim: warning: the force-sharing QP fell back on 57 of 101 ticks (56.4 % > 5 %): the muscles "
            "cannot produce the desired torque there (qp_status = 1)")
    lines = err.strip().splitlines()
    assert lines[-2] == line and all(ln.startswith("nmsim: warning: ") for ln in lines[:-1])  # model warnings first
    assert lines[-1] == f"nmsim: run unreliable: the QP fell back on 56.4 % of the ticks (> 50 %); {out} holds the whole run"
    ds = read_netcdf(out)
    assert ds.attrs["run_status"] == "unreliable: the QP fell back on 56.4 % of the ticks (> 50 %)"
    assert json.loads(ds.attrs["run_warnings"]) == [line[len("nmsim: warning: "):]]
    assert ds.attrs["qp_fallback_fraction"] == pytest.approx(57 / 101)


def test_cli_simulate_options_and_criterion_names(capsys, tmp_path):
    out = tmp_path / "o.nc"
    rc, stdout, err = _cli(capsys, "simulate", "--criterion", "envelope-weighted", "--duration", "0.02",
                           "--kf", "20", "--control-rate", "500", "--inner-loop", "paper", "--out", out)
    assert rc == 0, err
    s = json.loads(read_netcdf(out).attrs["settings"])
    assert (s["kf_per_s"], s["control_rate_hz"], s["inner_loop"]) == (20.0, 500.0, "paper")
    assert read_netcdf(out).sizes["time"] == 11
    rc, stdout, _ = _cli(capsys, "simulate", "--list-criteria")
    assert rc == 0
    lines = stdout.strip().splitlines()
    assert [ln.split()[0] for ln in lines[:4]] == ["20", "21", "25", "27"]
    assert all("minimize" in ln or "as (25)" in ln for ln in lines)


def test_results_describe_themselves(tmp_path):
    """CF-1.10: flag_masks/flag_meanings of step_flags from nmsim.simulation.status,
    flag_values of qp_status, angle reference and joint axes on q; kept in the file."""
    ds = read_netcdf(write_netcdf(_sim(criterion=27), tmp_path / "cf.nc"))
    assert ds.attrs["Conventions"] == "CF-1.10"
    fl = ds.step_flags.attrs
    bits = sorted((v, k[5:].lower()) for k, v in vars(st).items()
                  if k.startswith("FLAG_") and isinstance(v, int) and v > 0 and v & (v - 1) == 0)
    assert fl["flag_masks"].tolist() == [b for b, _ in bits]
    assert fl["flag_meanings"].split() == [n for _, n in bits]
    assert len(fl["flag_meanings"].split()) == len(fl["flag_masks"])
    assert ds.qp_status.attrs["flag_values"].tolist() == [-1, 0, 1, 2, 3]
    assert ds.q.attrs["angle_reference"] == getattr(MODEL, "angle_reference", "")
    axes = ds.q.attrs["joint_axes"]
    assert axes == "z axis of the planar chain" or len(json.loads(axes)) == MODEL.n_joints


def test_single_and_batch_default_save_every_agree():
    """Run both with their defaults and compare what they saved (issue 17: the
    old test compared two signatures that read the same constant): the same
    ticks, every control tick of the run (0, 1, ..., 50 ms at 1 kHz), and the
    same values."""
    from nmsim.simulation.batch import simulate_batch

    single = nmsim.simulate(criterion=27, duration=0.05)
    batch = simulate_batch([{"criterion": 27}], duration=0.05)
    expected = np.arange(51) * 1e-3
    np.testing.assert_allclose(single.time.values, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(batch.time.values, expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(batch.q.values[0], single.q.values)
