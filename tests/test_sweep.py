"""Sweeps on Dask (issue 11): specs and their errors, the design, metrics against
``summarize``, a local cluster, a real ``dask scheduler`` with two ``dask worker``
processes one of which is killed mid-sweep, resuming, and failure isolation.

Every sweep here is small (runs of 0.2-0.3 s, a few dozen runs) so that the file
stays well under 90 s on two cores.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

import nmsim
from nmsim.models.loader import model_from_dict
from nmsim.sweep.spec import SpecError, load_spec, spec_from_text

DURATION = 0.3
BASE = f'model = "rengifo2010"\n[run]\ncriterion = 21\nduration = {DURATION}\n'

#: 3 alphas x 2 fo of m3 x 2 tendon stiffnesses: Kt = 2 stops every run at t = 0
#: (tendon past rupture), so a third of the runs fail numerically.
GRID = BASE + """
[parameters]
alpha = [0.2, 0.3, 0.4]
"muscles.m3_elbow_flexor.fo" = [800.0, 1000.0]
"muscles.*.Kt" = [2.0, 37.5]

[output]
keep = "traces"
save_rate = 100
variables = ["q", "force"]
"""


# --------------------------------------------------------------------------- helpers
def _reference_runs(spec):
    """The runs of ``spec`` built by hand (not through nmsim.sweep's paths)."""
    base = nmsim.load_model("rengifo2010")
    runs = []
    for i in range(spec.n_runs):
        alpha = float(spec.coordinate("alpha")[i])
        fo3 = float(spec.coordinate("muscles.m3_elbow_flexor.fo")[i])
        kt = float(spec.coordinate("muscles.*.Kt")[i])
        d = tomllib.loads(base.source)
        d["muscles"][2]["fo"] = fo3
        for m in d["muscles"]:
            m["Kt"] = kt
        runs.append({"criterion": 21, "alpha": alpha, "model": model_from_dict(d, origin="test")})
    return runs


def _peak(batch):
    return np.nanmax(np.abs((batch["q_des"] - batch["q"]).transpose("run", "time", "joint").values), axis=1)


@pytest.fixture(scope="module")
def client():
    """A LocalCluster with 2 single-threaded worker processes (the numba cache is
    warmed here first, so that the workers load it instead of compiling)."""
    distributed = pytest.importorskip("distributed")
    nmsim.simulate_batch([{"criterion": 21}], duration=0.01, save_every=1)
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=":0", silence_logs=50)
    c = distributed.Client(cluster, set_as_default=False)
    try:
        yield c
    finally:
        c.close()
        cluster.close()


# --------------------------------------------------------------------------- spec
SPEC_ERRORS = [
    ("modle = 'x'\n", "unknown key 'modle' (did you mean 'model'?)"),
    (BASE + '[parameters]\n"muscles.m3_elbow_flexor.foo" = [1.0]\n', "has no field 'foo' (did you mean 'fo'?)"),
    (BASE + '[parameters]\n"muscles.m9*.fo" = [1.0]\n', "'muscles' has no item named 'm9*'"),
    (BASE + '[parameters]\nalpah = [0.1]\n', "unknown parameter 'alpah' (did you mean 'alpha'?)"),
    (BASE + '[sample]\nmethod = "random"\nn = 4\n[parameters]\n"muscles.m3_elbow_flexor.fo" = [-5.0, 900.0]\n',
     'parameters."muscles.m3_elbow_flexor.fo": low -5.0 is out of the field\'s valid range: '
     'muscles[2](m3_elbow_flexor).fo: must be > 0'),
    (BASE + '[parameters]\nalpha = [0.2, 1.5]\n', "parameters.alpha: value 1.5 is out of the field's valid range"),
    (BASE + '[sample]\nmethod = "sobol"\nn = 4\n[parameters]\n"segments.forearm.com" = [0.1, 0.3]\n'
            '"segments.forearm.length" = [0.25, 0.4]\n', "the corner segments.forearm.com = 0.3"),
    (BASE + '[parameters]\nduration = [1.0]\n', "'duration' must be the same for every run"),
    (BASE + '[sample]\nmethod = "latin"\n[parameters]\nalpha = [0.1]\n', "sample.method: must be one of"),
    (BASE + '[parameters]\n"muscles.*.Kt" = [30.0]\n"muscles.m3_elbow_flexor.Kt" = [31.0]\n',
     "both set muscles.m3_elbow_flexor.Kt"),
    (BASE + '[output]\nkeep = "traces"\nsave_rate = 300\n[parameters]\nalpha = [0.2]\n', "must divide the control rate"),
    ('model = "nope"\n[run]\ncriterion = 21\n[parameters]\nalpha = [0.1]\n', "model: nope: no such file"),
    (BASE + '[parameters]\nangle_reference = ["hanging", "vertical"]\n', "value 'vertical' is out of the field's"),
    ('model = "rengifo2010"\n[run]\ncriterion = 27\n[parameters]\nalpha = [0.2]\n', "alpha applies to criterion (21) only"),
]


@pytest.mark.parametrize("text, expected", SPEC_ERRORS)
def test_spec_errors_are_one_line_naming_the_key(text, expected):
    with pytest.raises(SpecError) as err:
        spec_from_text(text, origin="s.toml")
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("s.toml: ")
    assert expected in msg


def test_bad_spec_on_the_command_line_is_one_line_and_starts_nothing(tmp_path, capsys):
    from nmsim.cli.main import main

    spec = tmp_path / "bad.toml"
    spec.write_text(BASE + '[parameters]\n"muscles.m3_elbow_flexor.fo" = [0.0, 900.0]\n')
    out = tmp_path / "r.zarr"
    assert main(["sweep", str(spec), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("nmsim: error: ") and "must be > 0" in err[0]
    assert not out.exists()


def test_paths_design_and_cross():
    spec = spec_from_text(BASE + """
[sample]
method = "saltelli"
n = 8
seed = 3
[parameters]
ra = { low = 0.02, high = 0.035, set = { "moment_arms.shoulder.m1_shoulder_flexor" = 1.0, "moment_arms.1.3" = -1.0 } }
"muscles.*.Kt" = { low = 30.0, high = 45.0, log = true }
"muscles.m3_elbow_flexor.fo" = { mean = 900.0, sd = 60.0, low = 800.0, high = 1000.0 }
angle_reference = { choices = ["hanging", "horizontal"] }
"kp.elbow" = [200.0, 600.0]
[cross]
criterion = [21, 27]
""")
    assert spec.n_points == 8 * (5 + 2) and spec.n_runs == 2 * spec.n_points
    assert spec.coordinate("criterion")[:4].tolist() == [21, 27, 21, 27]
    assert np.array_equal(spec.coordinate("ra")[0::2], spec.coordinate("ra")[1::2])   # one point, two criteria
    fo = spec.coordinate("muscles.m3_elbow_flexor.fo")
    assert fo.min() >= 800.0 and fo.max() <= 1000.0
    kt = spec.coordinate("muscles.*.Kt")
    assert kt.min() >= 30.0 and kt.max() <= 45.0
    assert set(spec.coordinate("angle_reference")) == {"hanging", "horizontal"}
    run21, changes = spec.run_options(0)
    run27, _ = spec.run_options(1)
    assert "alpha" not in run27 and run21["criterion"] == 21 and run27["criterion"] == 27
    assert run21["kp"][0] == 400.0 and run21["kp"][1] == spec.coordinate("kp.elbow")[0]
    keys = dict(changes)
    ra = spec.coordinate("ra")[0]
    assert keys[("moment_arms", 0, 0)] == ra and keys[("moment_arms", 1, 3)] == -ra
    assert all(keys[("muscles", j, "Kt")] == kt[0] for j in range(6))
    # the same seed gives the same design; another seed another one
    again = spec_from_text(spec.text)
    assert np.array_equal(again.coordinate("ra"), spec.coordinate("ra"))
    assert again.sha256() == spec.sha256()
    other = spec_from_text(spec.text.replace("seed = 3", "seed = 4"))
    assert not np.array_equal(other.coordinate("ra"), spec.coordinate("ra")) and other.sha256() != spec.sha256()


def test_importing_nmsim_does_not_import_dask():
    code = ("import sys, nmsim; from nmsim.sweep import sweep, load_spec; "
            "s = load_spec({'model': 'rengifo2010', 'run': {'criterion': 27}, 'parameters': {'tm': [2.0]}}); "
            "print(callable(nmsim.sweep), [m for m in ('dask', 'distributed', 'zarr', 'SALib') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True []"


# --------------------------------------------------------------------------- metrics and chunks
def test_metrics_match_summarize_run_by_run():
    from nmsim.analysis.summary import batch_member, summarize
    from nmsim.sweep.metrics import run_metrics

    base = nmsim.load_model("rengifo2010")
    runs = [{"criterion": 21, "tm": 0.6}, {"criterion": 27, "tm": 0.6}, {"criterion": 21, "kp": 40000.0, "kd": 0.0},
            {"criterion": 20, "model_changes": {"fo": 50.0}}, {"criterion": 21, "model_changes": {"Kt": 2.0}}]
    ds = nmsim.simulate_batch(runs, duration=1.0, save_every=1)
    fo = np.stack([base.fo] * len(runs))
    fo[3] = 50.0
    met = run_metrics(ds, fo, max_windows=3)
    assert met["run_status"][4].startswith("stopped")
    for i in range(len(runs)):
        s = summarize(batch_member(ds, i), fo=fo[i])
        for j, joint in enumerate(("shoulder", "elbow")):
            assert np.degrees(met["peak_error"][i, j]) == s[f"peak_{joint}_error_deg"]
        for k, name in enumerate(ds["muscle"].values):
            w = s["envelope_windows"][name]
            for key in ("above_max", "below_min"):
                assert met[f"{key}_count"][i, k] == len(w[key])
                stored = met[f"{key}_windows"][i, k]
                assert stored[:len(w[key])].tolist() == w[key][:3]
                assert np.isnan(stored[len(w[key]):]).all()
            assert met["envelope_time"][i, k] == s["envelope_time_s"][name]
            assert met["saturated_time_muscle"][i, k] == s["saturated_time_per_muscle_s"][name]
        assert met["saturated_time"][i] == s["saturated_time_s"]
        assert met["saturated_time_after_transient"][i] == s["saturated_time_after_0.2s_s"]
        assert met["qp_fallback_steps"][i] == s["qp_fallback_steps"]
        assert met["qp_nonoptimal_steps"][i] == s["qp_nonoptimal_steps"]
        assert met["run_status"][i] == s["run_status"]


def test_a_failing_run_does_not_sink_its_chunk():
    from nmsim import __version__
    from nmsim.sweep.execute import run_chunk

    base = nmsim.load_model("rengifo2010")
    payload = {"index": 0, "lo": 0, "model_source": base.source, "model_origin": base.path,
               "runs": [({"criterion": 21}, []),
                        ({"criterion": 21}, [(("muscles", 2, "fo"), -1.0)]),      # not a valid model
                        ({"criterion": 99}, []),                                   # the batch raises
                        ({"criterion": 27}, [(("muscles", 2, "fo"), 950.0)])],
               "common": {"duration": 0.2}, "summary_every": 1, "trace_every": 1, "variables": [],
               "max_windows": 2, "nmsim_version": __version__}
    res = run_chunk(payload)
    status = list(res["metrics"]["run_status"])
    assert status[0] == "completed" and status[3] == "completed"
    assert status[1].startswith("failed: model: ") and "must be > 0" in status[1]
    assert status[2].startswith("failed: ") and "criterion" in status[2]
    assert np.isnan(res["metrics"]["peak_error"][1]).all() and np.isfinite(res["metrics"]["peak_error"][0]).all()
    alone = nmsim.simulate_batch([{"criterion": 21}], duration=0.2, save_every=1)
    assert np.array_equal(res["metrics"]["peak_error"][0], _peak(alone)[0])


# --------------------------------------------------------------------------- on a cluster
def test_local_cluster_results_equal_simulate_batch_bit_for_bit(tmp_path, client):
    spec = spec_from_text(GRID)
    out = tmp_path / "grid.zarr"
    ds = nmsim.sweep(spec, out, scheduler=client, chunk_size=4, progress=False)
    assert ds.sizes["run"] == 12 and int(ds["chunk_done"].sum()) == 3
    runs = _reference_runs(spec)
    ref = nmsim.simulate_batch(runs, save_every=1, duration=DURATION)
    assert np.array_equal(ds["peak_error"].values, _peak(ref))
    assert list(ds["run_status"].values) == list(ref["run_status"].values)
    assert np.array_equal(ds["qp_fallback_steps"].values, ref["qp_fallback_steps"].values)
    stopped = ds["muscles.*.Kt"].values == 2.0
    assert all(str(s).startswith("stopped") for s in ds["run_status"].values[stopped])
    assert all(str(s) == "completed" for s in ds["run_status"].values[~stopped])
    # traces at 100 Hz are simulate_batch's save_every=10 (NaN after a stop included)
    ref10 = nmsim.simulate_batch(runs, save_every=10, duration=DURATION)
    for name in ("q", "force"):
        assert np.array_equal(ds[name].values, ref10[name].values, equal_nan=True)
    # the runs that complete are the same without the failing ones
    ok = [r for r, s in zip(runs, stopped) if not s]
    assert np.array_equal(ds["peak_error"].values[~stopped], _peak(nmsim.simulate_batch(ok, save_every=1,
                                                                                         duration=DURATION)))
    # coordinates named as in the spec, and the record of what was run
    assert ds["alpha"].values.tolist() == [0.2] * 4 + [0.3] * 4 + [0.4] * 4
    assert ds.attrs["spec"] == GRID and ds.attrs["model"] == spec.model.source
    assert ds.attrs["nmsim_version"] == nmsim.__version__
    sessions = json.loads(ds.attrs["sessions"])
    assert sessions[-1]["chunks_stored"] == 3 and sessions[-1]["outcome"] == "finished"
    assert np.all(ds["chunk_peak_rss"].values > 0)


def test_resume_after_an_interrupted_sweep_and_refusals(tmp_path, client):
    from nmsim.sweep.execute import SweepError

    text = BASE + '[parameters]\ntm = [2.0, 2.5, 3.0]\nkd = [60.0, 80.0, 100.0]\n'
    spec = spec_from_text(text)
    out = tmp_path / "resume.zarr"
    calls = []

    def stop_after_two(done, total):
        calls.append(done)
        if len(calls) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        nmsim.sweep(spec, out, scheduler=client, chunk_size=2, progress=False, callback=stop_after_two)
    from nmsim.sweep.store import open_store

    part = open_store(out)
    assert int(part["chunk_done"].sum()) == 2 and part.sizes["chunk"] == 5
    assert json.loads(part.attrs["sessions"])[-1]["outcome"] == "interrupted"
    # another sweep may not take this store over, nor another chunk size resume it
    with pytest.raises(SweepError, match="holds another sweep"):
        nmsim.sweep(spec_from_text(text.replace("3.0]", "3.5]")), out, scheduler=client, progress=False)
    with pytest.raises(SweepError, match="chunk_size=2"):
        nmsim.sweep(spec, out, scheduler=client, chunk_size=3, progress=False)
    seen = []
    ds = nmsim.sweep(spec, out, scheduler=client, progress=False, callback=lambda d, t: seen.append(d))
    assert len(seen) == 3 and seen[-1] == 5        # only the three missing chunks ran
    last = json.loads(ds.attrs["sessions"])[-1]
    assert last["resumed"] and last["chunks_before"] == 2 and last["chunks_stored"] == 3
    runs = [{"criterion": 21, "tm": float(t), "kd": float(k)} for t in (2.0, 2.5, 3.0) for k in (60.0, 80.0, 100.0)]
    ref = nmsim.simulate_batch(runs, save_every=1, duration=DURATION)
    assert np.array_equal(ds["peak_error"].values, _peak(ref))
    # nothing left to do: a third call runs nothing; force replaces the store
    again = nmsim.sweep(spec, out, scheduler=client, progress=False)
    assert json.loads(again.attrs["sessions"])[-1]["chunks_stored"] == 0
    fresh = nmsim.sweep(spec, out, scheduler=client, progress=False, force=True, chunk_size=9)
    assert fresh.sizes["chunk"] == 1 and len(json.loads(fresh.attrs["sessions"])) == 1


def test_chunks_that_keep_failing_are_reported_and_retried_by_the_next_run(tmp_path, client, monkeypatch):
    from nmsim.sweep import execute

    real = execute._payloads

    def wrong_version(*args):   # workers refuse a client of another nmsim version
        for p in real(*args):
            yield {**p, "nmsim_version": "0.0.0"}

    spec = spec_from_text(BASE + "[parameters]\ntm = [2.0, 2.5, 3.0]\n")
    out = tmp_path / "failing.zarr"
    monkeypatch.setattr(execute, "_payloads", wrong_version)
    with pytest.raises(execute.ChunksFailedError, match=r"3 of 3 chunks failed .* runs nmsim"):
        nmsim.sweep(spec, out, scheduler=client, chunk_size=1, progress=False)
    monkeypatch.setattr(execute, "_payloads", real)
    ds = nmsim.sweep(spec, out, scheduler=client, progress=False)
    assert int(ds["chunk_done"].sum()) == 3 and all(str(s) == "completed" for s in ds["run_status"].values)


def test_command_line_sweep_on_its_own_local_cluster(tmp_path, capsys):
    from nmsim.cli.main import main
    from nmsim.sweep.store import open_store

    spec = tmp_path / "small.toml"
    spec.write_text(BASE.replace(f"duration = {DURATION}", "duration = 0.2") + "[parameters]\ntm = [2.0, 3.0]\n"
                    "[cross]\ncriterion = [21, 27]\n")
    out = tmp_path / "small.zarr"
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "4 runs (2 points: 2 x 2 (criterion))" in printed
    assert "stored 4 runs" in printed and "4 completed, 0 stopped early, 0 failed" in printed
    ds = open_store(out)
    assert ds["criterion"].values.tolist() == [21, 27, 21, 27]
    assert json.loads(ds.attrs["sessions"])[-1]["cluster"] == "local cluster of 1 worker process"
    # the same command again: everything is stored, nothing runs
    assert main(["sweep", str(spec), "--out", str(out), "--no-progress"]) == 0
    assert json.loads(open_store(out).attrs["sessions"])[-1]["outcome"] == "nothing to do"


def _dask(*args):
    return [sys.executable, "-m", "dask", *args]


def test_real_scheduler_and_a_worker_killed_mid_sweep(tmp_path, client):
    """A ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1; one
    worker is killed (SIGKILL) while it holds chunks: every run is still stored,
    equal bit for bit to simulate_batch."""
    distributed = pytest.importorskip("distributed")
    sched_file = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(subprocess.Popen(_dask("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                            "--scheduler-file", str(sched_file)),
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        for name in ("wA", "wB"):
            procs.append(subprocess.Popen(_dask("worker", "--scheduler-file", str(sched_file), "--nthreads", "1",
                                                "--no-nanny", "--no-dashboard", "--host", "127.0.0.1",
                                                "--name", name, "--death-timeout", "60"),
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                          start_new_session=True))
        watcher = distributed.Client(address, set_as_default=False, timeout=30)
        watcher.wait_for_workers(2, timeout=60)
        pids = watcher.run(os.getpid)                       # worker address -> pid (no nanny: the CLI process)
        worker_procs = {a: next(p for p in procs[1:] if p.pid == pid) for a, pid in pids.items()}
        killed = {}

        def kill_when_busy(done, total):
            if killed or done < 2:
                return
            # chunks take milliseconds: at the moment a chunk is stored a worker may be between two of
            # its own, so watch both for up to 2 s (the other chunks go on meanwhile) and kill the first
            # one seen holding a chunk
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                held = watcher.processing(workers=list(worker_procs))
                busy = [a for a in worker_procs if held.get(a)]
                if busy:
                    os.killpg(worker_procs[busy[0]].pid, signal.SIGKILL)
                    killed.update(addr=busy[0], held=len(held[busy[0]]), done=done)
                    return
                time.sleep(0.005)

        spec = spec_from_text(BASE + '[parameters]\ntm = [2.0, 2.25, 2.5, 2.75, 3.0, 3.25]\n'
                                     'alpha = [0.2, 0.3, 0.4, 0.5]\n')
        out = tmp_path / "killed.zarr"
        ds = nmsim.sweep(spec, out, scheduler=address, chunk_size=2, progress=False, callback=kill_when_busy)
        assert killed and killed["held"] >= 1, "no worker was seen holding a chunk while the sweep ran"
        assert worker_procs[killed["addr"]].wait(timeout=10) == -signal.SIGKILL
        assert int(ds["chunk_done"].sum()) == 12 and all(str(s) == "completed" for s in ds["run_status"].values)
        workers = [str(w) for w in ds["chunk_worker"].values]
        assert workers.count(killed["addr"]) <= killed["done"]  # what the victim held went elsewhere
        runs = [{"criterion": 21, "tm": t, "alpha": a} for t in (2.0, 2.25, 2.5, 2.75, 3.0, 3.25)
                for a in (0.2, 0.3, 0.4, 0.5)]
        ref = nmsim.simulate_batch(runs, save_every=1, duration=DURATION)
        assert np.array_equal(ds["peak_error"].values, _peak(ref))
        assert f"scheduler {address}" == json.loads(ds.attrs["sessions"])[-1]["cluster"]
        watcher.close()
    finally:
        for p in procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                    p.wait(timeout=15)
                except (ProcessLookupError, subprocess.TimeoutExpired):
                    os.killpg(p.pid, signal.SIGKILL)


def test_unreachable_scheduler_is_one_line(tmp_path, monkeypatch):
    from nmsim.sweep import execute

    monkeypatch.setattr(execute, "CONNECT_TIMEOUT_S", 2)
    spec = spec_from_text(BASE + "[parameters]\ntm = [2.0]\n")
    with pytest.raises(execute.SweepError, match="cannot reach the Dask scheduler at tcp://127.0.0.1:9"):
        nmsim.sweep(spec, tmp_path / "x.zarr", scheduler="tcp://127.0.0.1:9", progress=False)


def test_load_spec_from_a_file_resolves_the_model_next_to_it(tmp_path):
    (tmp_path / "arm.toml").write_text(nmsim.load_model("rengifo2010").source.replace("fo = 900.0", "fo = 950.0"))
    (tmp_path / "s.toml").write_text('model = "arm.toml"\n[run]\ncriterion = 27\n[parameters]\ntm = [2.0]\n')
    spec = load_spec(tmp_path / "s.toml")
    assert float(spec.model.fo[2]) == 950.0 and spec.model_ref == "arm.toml"
