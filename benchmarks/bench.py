"""Performance benchmark of nmsim: ``python benchmarks/bench.py [--quick]``.

Not part of the installed package: it lives in the repository's top-level
``benchmarks/`` folder with its baseline, :mod:`slsqp_baseline` (the naive
SLSQP force sharing), and ``qp_bench.py`` / ``chain_bench.py``. A smoke test
(``tests/test_benchmarks.py``) checks that it imports and formats its table.

Measures, in one process run on one machine, and prints a markdown table:

(a) the naive baseline: a Python-driven loop over the same compiled laws with
    ``scipy.optimize.minimize(method="SLSQP")`` per step (a 0.5-s segment is
    timed and extrapolated to the 5-s paper run);
(b) that Python-driven loop with the exact QP (5-s paper run);
(c) the compiled path (:func:`nmsim.simulate`, 5-s paper run, 1 kHz, all
    ticks kept), criteria (21) and (27), after warm-up;
(d) a batch of 1,000 paper runs with :func:`nmsim.simulation.batch.simulate_batch`
    (both cores, saved at 100 Hz), in a subprocess that also gives
(g) the batch's peak memory (``ru_maxrss`` of that process);
(e) the QP alone on the instances of a paper run: the exact solver in a
    compiled loop vs daqp and quadprog called from Python;
(f) first-call JIT time of a fresh process with an empty on-disk cache
    (``NUMBA_CACHE_DIR`` = empty temp dir) and with the warm default cache, and
    whole-process times of ``nmsim simulate`` and ``nmsim reproduce``.

Then issue 20's table, each row with its target and met / not met: the paper run (c27), the
cold first ``simulate`` (f), ``nmsim.forward("arm26", excitation=0.3, duration=1, q0=[0, 1])``,
a sweep of 2,000 paper runs on the local cluster scaled to 100,000 (an upper bound: the cluster's
start-up is scaled with it), and ``nmsim.track`` on benchmarks/walking.py's walk per simulated
second (needs OpenSim and the pipeline's files; skipped without them).

``--quick`` shortens every case (for a smoke test; its numbers are not the
targets' measurements).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))   # slsqp_baseline, next to this file

PAPER_DURATION = 5.0
CRITERIA = (21, 27)


# ---------------------------------------------------------------- machine
def machine_info() -> dict:
    import numba
    import scipy

    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    mem = "unknown"
    try:
        with open("/proc/meminfo") as fh:
            kb = int(fh.readline().split()[1])
            mem = f"{kb / 2**20:.1f} GiB"
    except (OSError, ValueError, IndexError):
        pass
    info = {"cpu": cpu, "cores": f"{os.cpu_count()} logical, {usable} usable", "memory": mem,
            "os": platform.platform(), "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "scipy": scipy.__version__,
            "numba threads": str(numba.config.NUMBA_NUM_THREADS)}
    for mod in ("daqp", "quadprog"):
        try:
            from importlib.metadata import version

            info[mod] = version(mod)
        except Exception:  # noqa: BLE001 - optional
            info[mod] = "not installed"
    return info


# ---------------------------------------------------------------- helpers
def _settings(criterion, duration, save_every=1):
    from nmsim.simulation.settings import make_settings

    return make_settings(2, criterion=criterion, duration=duration, save_every=save_every)


def _fmt_t(s):
    if s != s:  # NaN
        return "n/a"
    if s >= 1.0:
        return f"{s:.2f} s"
    if s >= 1e-3:
        return f"{s * 1e3:.1f} ms"
    return f"{s * 1e6:.2f} us"


def _python_loop(model, settings, qp):
    """The closed loop driven from Python with a pluggable ``qp`` (the baseline
    of rows (a)/(b)): the same compiled laws as the kernel (paths, RNEA, the
    criterion's terms, the family's envelope and inner loop, the split step),
    with the QP called from Python. Returns the run status."""
    from nmsim.control.computed_torque import computed_torque
    from nmsim.control.force_sharing import criteria as cr
    from nmsim.control.inner_loop import excitation
    from nmsim.muscle.families import rengifo2010 as fam
    from nmsim.simulation import data as dt
    from nmsim.simulation import runner
    from nmsim.simulation.initial import initial_state
    from nmsim.simulation.integrators.split import split_step
    from nmsim.simulation.kernel import measure
    from nmsim.simulation import status as st

    q, a, L, _, _ = initial_state(model, settings)
    qd = np.zeros_like(q)
    pk, ps = dt.pack_model(model), dt.pack_settings(settings)
    wk = dt.make_work(pk)
    _, qdes, qddes, qdddes = runner.trajectory_samples(settings)
    sc = ps.scalars
    nsub = int(sc[dt.SUBSTEPS])
    h = sc[dt.DT_CONTROL] / nsub
    mus = pk.mus
    for k in range(qdes.shape[0]):
        if measure(pk, q, qd, a, L, wk) & st.STOP_FLAGS:
            return f"stopped at tick {k}"
        computed_torque(pk.tree, pk.red, q, qd, qdes[k], qddes[k], qdddes[k], ps.kp, ps.kd, wk.eta,
                        wk.torque_des, wk.skeleton_ws)
        state = np.zeros((model.n_muscles, cr.N_STATE))
        for i in range(model.n_muscles):
            v = fam.fiber_velocity(L[i], a[i], wk.lmt[i], mus[i])[0]
            fmin, fmax, fpas, act = fam.envelope(L[i], v, mus[i])
            state[i] = (mus[i, fam.FO], fmin, fmax, fpas, act, a[i], L[i], v)
        w, c, lb, ub = settings.criterion.qp_terms(state)
        x = qp(w, c, lb, ub, wk.R * mus[:, fam.FO], wk.torque_des.copy()).x
        for i in range(model.n_muscles):
            wk.u[i] = excitation(int(sc[dt.INNER_MODE]), pk.family[i], x[i] * mus[i, fam.FO], wk.ft[i], L[i],
                                 wk.lmt[i], wk.lmt_dot[i], a[i], sc[dt.KF], sc[dt.DT_CONTROL], mus[i])[0]
        if k == qdes.shape[0] - 1:
            break
        for _ in range(nsub):
            split_step(pk, wk.u, h, q, qd, a, L, wk)
    return "completed"


class _Recorder:
    """A qp callable that records every QP it is given."""

    def __init__(self, qp):
        self.qp, self.instances = qp, []

    def __call__(self, w, c, lb, ub, A, b):
        self.instances.append((w, c, lb, ub, b))
        return self.qp(w, c, lb, ub, A, b)


def _time_reference(model, criterion, duration, qp, record=False):
    s = _settings(criterion, duration)
    fn = _Recorder(qp) if record else qp
    t0 = time.perf_counter()
    status = _python_loop(model, s, fn)
    wall = time.perf_counter() - t0
    return wall, status, (fn.instances if record else None)


def _time_compiled(criterion, repeats):
    import nmsim

    nmsim.simulate(criterion=criterion, duration=PAPER_DURATION)  # warm-up (JIT / cache load)
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        ds = nmsim.simulate(criterion=criterion, duration=PAPER_DURATION)
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls), min(walls), ds.attrs["run_status"]


def _time_kernel(model, criterion, repeats):
    """The compiled kernel alone (no initial state, trajectory or Dataset)."""
    from nmsim.simulation import runner
    from nmsim.simulation.data import allocate_outputs, pack_model, pack_settings
    from nmsim.simulation.initial import initial_state
    from nmsim.codes import N_TALLY
    from nmsim.simulation.kernel import closed_loop_kernel

    s = _settings(criterion, PAPER_DURATION)
    t0 = time.perf_counter()
    q, a, lbar, _, _ = initial_state(model, s)
    t_init = time.perf_counter() - t0
    pk, ps = pack_model(model), pack_settings(s)
    _, qdes, qddes, qdddes = runner.trajectory_samples(s)
    out = allocate_outputs(1, runner.n_saved_max(s), model.n_joints, model.n_muscles)
    crits = runner.criterion_list([s.criterion])
    tally = np.zeros(N_TALLY, dtype=np.int64)
    closed_loop_kernel(pk, ps, crits, 0, qdes, qddes, qdddes, q, a, lbar, out, tally)
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        closed_loop_kernel(pk, ps, crits, 0, qdes, qddes, qdddes, q, a, lbar, out, tally)
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls), min(walls), t_init


# ---------------------------------------------------------------- (e) QP alone
def _qp_compiled_loop():
    from numba import njit

    from nmsim.control.force_sharing.qp import qp_solve, qp_work_size

    @njit(cache=True)
    def loop(W, C, LB, UB, A, B, X, reps):
        n = W.shape[1]
        work = np.empty(qp_work_size(n, A.shape[0]))
        x = np.empty(n)
        iters = 0
        for _ in range(reps):
            for k in range(W.shape[0]):
                _st, it = qp_solve(W[k], C[k], LB[k], UB[k], A, B[k], x, work)
                iters += it
                for i in range(n):
                    X[k, i] = x[i]
        return iters

    return loop


def bench_qp(model, instances, reps):
    """Per-solve time of the exact QP in a compiled loop, daqp and quadprog from
    Python, over the recorded QP instances of a run. Returns a dict."""
    from nmsim.control.force_sharing.qp import solve_qp

    W, C, LB, UB, B = (np.ascontiguousarray(np.stack([inst[j] for inst in instances])) for j in range(5))
    A = np.ascontiguousarray(model.moment_arms() * model.fo)
    N, n = W.shape
    X = np.empty((N, n))
    loop = _qp_compiled_loop()
    loop(W[:2], C[:2], LB[:2], UB[:2], A, B[:2], X[:2], 1)
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        iters = loop(W, C, LB, UB, A, B, X, reps)
        best = min(best, (time.perf_counter() - t0) / (reps * N))
    out = {"n": N, "compiled_s": best, "compiled_iters": iters / (reps * N)}
    # the Python wrapper of the same solver, for reference
    t0 = time.perf_counter()
    for k in range(N):
        solve_qp(W[k], C[k], LB[k], UB[k], A, B[k], validate=False)
    out["wrapper_s"] = (time.perf_counter() - t0) / N
    try:
        import daqp

        H = [np.diag(2.0 * W[k]) for k in range(N)]
        f = [-2.0 * W[k] * C[k] for k in range(N)]
        bu = [np.concatenate([np.where(np.isinf(UB[k]), 1e30, UB[k]), B[k]]) for k in range(N)]
        bl = [np.concatenate([LB[k], B[k]]) for k in range(N)]
        sense = np.array([0] * n + [5] * A.shape[0], dtype=np.int32)
        Xd = np.empty((N, n))
        t0 = time.perf_counter()
        for k in range(N):
            Xd[k] = daqp.solve(H[k], f[k], A, bu[k], bl[k], sense)[0]
        out["daqp_s"] = (time.perf_counter() - t0) / N
        out["daqp_maxdiff"] = float(np.max(np.abs(Xd - X)))
    except ImportError:
        out["daqp_s"] = float("nan")
    try:
        import quadprog

        G = [np.diag(2.0 * W[k]) for k in range(N)]
        a = [2.0 * W[k] * C[k] for k in range(N)]
        Cs, bs = [], []
        for k in range(N):
            fin = np.isfinite(UB[k])
            Cm = np.vstack([A, np.eye(n), -np.eye(n)[fin]]).T
            Cs.append(np.ascontiguousarray(Cm))
            bs.append(np.concatenate([B[k], LB[k], -UB[k][fin]]))
        Xq = np.empty((N, n))
        t0 = time.perf_counter()
        for k in range(N):
            Xq[k] = quadprog.solve_qp(G[k], a[k], Cs[k], bs[k], A.shape[0])[0]
        out["quadprog_s"] = (time.perf_counter() - t0) / N
        out["quadprog_maxdiff"] = float(np.max(np.abs(Xq - X)))
    except ImportError:
        out["quadprog_s"] = float("nan")
    return out


# ---------------------------------------------------------------- (d)+(g) batch subprocess
def paper_batch_runs(n_runs):
    """``n_runs`` paper runs: criteria (21) and (27) alternately, tm spread over
    [2.5, 3.5] s (the motion (16) at 1 kHz for 5 s)."""
    tms = np.linspace(2.5, 3.5, max(1, (n_runs + 1) // 2))
    return [{"criterion": CRITERIA[i % 2], "tm": float(tms[i // 2])} for i in range(n_runs)]


def _batch_child(n_runs, save_every, duration):
    """Body of the batch subprocess: warm up, run the batch, print one JSON line."""
    from nmsim.simulation.batch import simulate_batch

    t0 = time.perf_counter()
    simulate_batch(paper_batch_runs(2), duration=0.01, save_every=save_every)  # JIT / cache load
    t_warm = time.perf_counter() - t0
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    ds = simulate_batch(paper_batch_runs(n_runs), duration=duration, save_every=save_every)
    wall = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    print(json.dumps({"wall_s": wall, "warmup_s": t_warm, "maxrss_mib": rss / 1024,
                      "maxrss_before_mib": rss_before / 1024, "dataset_mib": ds.nbytes / 2**20,
                      "completed": int(ds.attrs["runs_completed"]), "n_runs": int(ds.sizes["run"]),
                      "n_time": int(ds.sizes["time"]), "workers": int(ds.attrs["workers"])}))


def bench_batch(n_runs, save_every=10, duration=PAPER_DURATION):
    cmd = [sys.executable, os.path.abspath(__file__), "--child-batch", str(n_runs), str(save_every), str(duration)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------- (f) fresh processes
_FIRST_CALL = r"""
import time
t0 = time.perf_counter()
import nmsim
from nmsim.simulation.batch import simulate_batch
t1 = time.perf_counter()
nmsim.simulate(criterion=27, duration=0.01)
t2 = time.perf_counter()
simulate_batch([{"criterion": 21}, {"criterion": 27}], duration=0.01)
t3 = time.perf_counter()
import json
print(json.dumps({"import_s": t1 - t0, "simulate_s": t2 - t1, "batch_s": t3 - t2}))
"""


def bench_first_call():
    res = {}
    with tempfile.TemporaryDirectory(prefix="nmsim-bench-cache-") as empty:
        for label, env_extra in (("cold", {"NUMBA_CACHE_DIR": empty}), ("warm", {})):
            env = {k: v for k, v in os.environ.items() if not (label == "warm" and k == "NUMBA_CACHE_DIR")}
            env.update(env_extra)
            t0 = time.perf_counter()
            out = subprocess.run([sys.executable, "-c", _FIRST_CALL], env=env, check=True,
                                 capture_output=True, text=True)
            whole = time.perf_counter() - t0
            d = json.loads(out.stdout.strip().splitlines()[-1])
            d["process_s"] = whole
            res[label] = d
    return res


def _nmsim_cmd():
    exe = shutil.which("nmsim")
    return [exe] if exe else [sys.executable, "-m", "nmsim"]


def bench_cli(quick):
    """Whole-process wall time of ``nmsim simulate`` and ``nmsim reproduce``
    (warm cache); a command that does not exist is reported as skipped."""
    res = {}
    base = _nmsim_cmd()
    help_out = subprocess.run(base + ["--help"], capture_output=True, text=True)
    with tempfile.TemporaryDirectory(prefix="nmsim-bench-cli-") as tmp:
        if " simulate " in help_out.stdout:
            walls = []
            for i in range(2):
                out_file = os.path.join(tmp, f"sim{i}.nc")
                cmd = base + ["simulate", "--criterion", "27", "--duration", "5", "--out", out_file]
                t0 = time.perf_counter()
                p = subprocess.run(cmd, capture_output=True, text=True)
                walls.append(time.perf_counter() - t0)
                if p.returncode != 0:
                    res["simulate"] = {"skipped": f"exit {p.returncode}: {p.stderr.strip()[-200:]}"}
                    break
            else:
                res["simulate"] = {"wall_s": min(walls), "cmd": "nmsim simulate --criterion 27 --duration 5 --out tmp.nc"}
        else:
            res["simulate"] = {"skipped": "no `nmsim simulate` command"}
        if quick:
            res["reproduce"] = {"skipped": "--quick"}
        elif " reproduce " in help_out.stdout:
            cmd = base + ["reproduce", "--out", os.path.join(tmp, "repro"), "--no-progress"]
            t0 = time.perf_counter()
            p = subprocess.run(cmd, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            res["reproduce"] = ({"wall_s": wall, "cmd": "nmsim reproduce --out DIR --no-progress"} if p.returncode == 0
                                else {"skipped": f"exit {p.returncode}: {p.stderr.strip()[-200:]}"})
        else:
            res["reproduce"] = {"skipped": "no `nmsim reproduce` command"}
    return res


# ---------------------------------------------------------------- issue 20's rows
def bench_forward(repeats):
    """Issue 20's open-loop row: ``nmsim.forward("arm26", excitation=0.3, duration=1, q0=[0, 1])``,
    min and median of ``repeats`` calls after a warm-up (s)."""
    import nmsim

    call = dict(excitation=0.3, duration=1.0, q0=[0.0, 1.0])
    ds = nmsim.forward("arm26", **call)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        ds = nmsim.forward("arm26", **call)
        ts.append(time.perf_counter() - t0)
    return {"min_s": min(ts), "median_s": statistics.median(ts), "status": str(ds.attrs.get("run_status", ""))}


def bench_walk(repeats):
    """Issue 20's walk row: ``nmsim.track`` with its defaults on benchmarks/walking.py's walk
    (:func:`walking.walk_case`: subject01 with the ground reactions and the reserve set; RRA's
    kinematics over 0.6-1.9 s), seconds per simulated second (min, median of ``repeats`` after a
    warm-up). Needs the pipeline's files and OpenSim (the model is imported from its .osim):
    else ``{"skipped": why}``."""
    import importlib.util
    import warnings

    import walking

    missing = [str(f) for f in (walking.GAIT / "subject01.osim", walking.RESERVES, walking.GRF, walking.RRA)
               if not f.is_file()]
    if missing:
        return {"skipped": f"no {missing[0]}"}
    if importlib.util.find_spec("opensim") is None:
        return {"skipped": "opensim is not installed (the walk's model is imported from its .osim)"}
    import nmsim

    _, model, loads = walking.walk_case()
    t0, t1 = walking.T0, walking.T1

    def call():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return nmsim.track(model, walking.RRA, external_loads=loads, t_start=t0, t_end=t1, cutoff_hz=None)

    ds = call()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        ds = call()
        ts.append(time.perf_counter() - t)
    return {"min_s_per_s": min(ts) / (t1 - t0), "median_s_per_s": statistics.median(ts) / (t1 - t0),
            "status": str(ds.attrs["run_status"])}


def bench_sweep(n_runs):
    """Issue 20's sweep row: a sweep of ``n_runs`` paper runs on the local cluster
    (benchmarks/sweep_bench.py's case, in a subprocess), its wall time (s) and that time
    scaled to 100,000 runs (linear: the cluster's start-up counted 100,000/n_runs times, so
    the scaled time is an upper bound)."""
    import sweep_bench

    with tempfile.TemporaryDirectory(prefix="nmsim-bench-sweep-") as work:
        r = sweep_bench._run_child({"case": "sweep", "n_runs": n_runs, "workdir": work})
    r["scaled_100k_s"] = r["wall_s"] * 100_000 / r["n_runs"]
    return r


def issue20_rows(R, quick=False) -> list[str]:
    """Issue 20's table: each row with its target and met / not met (``R`` from :func:`run`)."""
    rows = ["| issue 20's case | measured | target | met? |", "|---|---|---|---|"]
    c = R["c27"]
    rows.append(f"| one 5-s paper run, criterion (27), 1 kHz, all ticks kept (median; min {_fmt_t(c['min_s'])}) "
                f"| {_fmt_t(c['wall_s'])} | <= 10 ms median | {'yes' if c['wall_s'] <= 0.010 else '**no**'} |")
    cold = R["f"]["cold"]
    rows.append(f"| first `simulate` in a fresh process, empty numba cache (compile and run) "
                f"| {_fmt_t(cold['simulate_s'])} | <= 30 s of compile | "
                f"{'yes' if cold['simulate_s'] <= 30.0 else '**no**'} |")
    fw = R["fwd"]
    rows.append(f"| `nmsim.forward(\"arm26\", excitation=0.3, duration=1, q0=[0, 1])` (median; min "
                f"{_fmt_t(fw['min_s'])}; {fw['status']}) | {_fmt_t(fw['median_s'])} | <= 5 ms (>= 250x ForwardTool's "
                f"1.31 s) | {'yes' if fw['median_s'] <= 0.005 else '**no**'} |")
    sw = R["sweep"]
    ok = sw["completed"] == sw["n_runs"]
    rows.append(f"| sweep of paper runs, local cluster: {sw['n_runs']} runs in {_fmt_t(sw['wall_s'])} "
                f"({sw['completed']} completed), scaled to 100,000 (an upper bound) | {sw['scaled_100k_s'] / 60:.0f} min "
                f"| 100,000 runs <= 10 min | "
                f"{'' if quick else ('yes' if ok and sw['scaled_100k_s'] <= 600 else '**no**')} |")
    wk = R["walk"]
    if "skipped" in wk:
        rows.append(f"| gait10dof18musc track per simulated second: skipped ({wk['skipped']}) | n/a | <= 25 ms | |")
    else:
        rows.append(f"| gait10dof18musc track (subject01's walk, loads and reserves, track's defaults) per simulated "
                    f"second (median; min {_fmt_t(wk['min_s_per_s'])}; {wk['status']}) | {_fmt_t(wk['median_s_per_s'])} "
                    f"| <= 25 ms | {'yes' if wk['median_s_per_s'] <= 0.025 else '**no**'} |")
    return rows


# ---------------------------------------------------------------- table
def _row(case, wall, per, ratio, target, met):
    mark = "" if met is None else ("yes" if met else "**no**")
    return f"| {case} | {wall} | {per} | {ratio} | {target} | {mark} |"


def run(quick=False, log=print):
    import nmsim
    from nmsim.control.force_sharing.qp import solve_qp
    from slsqp_baseline import solve_qp_slsqp

    model = nmsim.load_model("rengifo2010")
    naive_seg = 0.1 if quick else 0.5
    ref_dur = 0.5 if quick else PAPER_DURATION
    repeats = 3 if quick else 7
    n_batch = 40 if quick else 1000
    R = {}
    # warm the JIT of every compiled piece before timing anything
    nmsim.simulate(criterion=27, duration=0.01)
    solve_qp([1.0, 1.0], [0.0, 0.0], [0.0, 0.0], [np.inf, np.inf], [[1.0, -1.0]], [0.1])

    for c in CRITERIA:
        log(f"(a) Python loop + SLSQP, criterion ({c}), {naive_seg} s segment ...")
        wall, status, _ = _time_reference(model, c, naive_seg, solve_qp_slsqp)
        R[f"a{c}"] = {"wall_s": wall * PAPER_DURATION / naive_seg, "segment_s": naive_seg, "measured_s": wall,
                      "status": status}
    for c in CRITERIA:
        log(f"(b) Python loop + exact QP, criterion ({c}), {ref_dur} s ...")
        wall, status, inst = _time_reference(model, c, ref_dur, solve_qp, record=True)
        R[f"b{c}"] = {"wall_s": wall * PAPER_DURATION / ref_dur, "measured_s": wall, "segment_s": ref_dur,
                      "status": status}
        R[f"inst{c}"] = inst
    for c in CRITERIA:
        log(f"(c) compiled, criterion ({c}), {PAPER_DURATION} s ...")
        med, best, status = _time_compiled(c, repeats)
        kmed, kbest, t_init = _time_kernel(model, c, repeats)
        R[f"c{c}"] = {"wall_s": med, "min_s": best, "status": status, "kernel_s": kmed, "kernel_min_s": kbest,
                      "initial_state_s": t_init}
    for c in CRITERIA:
        log(f"(e) QP alone, criterion ({c}) instances ...")
        R[f"e{c}"] = bench_qp(model, R.pop(f"inst{c}"), reps=3 if quick else 20)
    log(f"(d)+(g) batch of {n_batch} paper runs (subprocess) ...")
    R["d"] = bench_batch(n_batch)
    log("(f) first call in fresh processes (cold and warm cache) ...")
    R["f"] = bench_first_call()
    log("(f) whole-process CLI ...")
    R["cli"] = bench_cli(quick)
    log("issue 20: open-loop forward run of arm26 ...")
    R["fwd"] = bench_forward(repeats)
    log("issue 20: track on the walk ...")
    R["walk"] = bench_walk(2 if quick else 5)
    n_sweep = 100 if quick else 2000
    log(f"issue 20: sweep of {n_sweep} paper runs (subprocess) ...")
    R["sweep"] = bench_sweep(n_sweep)
    return R


def table(R, quick=False) -> str:
    rows = ["| case | wall time | per simulated s / per solve | ratio vs baseline | target | met? |",
            "|---|---|---|---|---|---|"]
    P = PAPER_DURATION
    for c in CRITERIA:
        a = R[f"a{c}"]
        rows.append(_row(f"(a{c}) naive baseline: Python loop + SLSQP, criterion ({c}), 5-s run "
                         f"(extrapolated from a {a['segment_s']} s segment: {_fmt_t(a['measured_s'])})",
                         _fmt_t(a["wall_s"]), _fmt_t(a["wall_s"] / P), "1x (baseline)", "", None))
    for c in CRITERIA:
        b, a = R[f"b{c}"], R[f"a{c}"]
        ext = "" if b["segment_s"] == P else f" (extrapolated from {b['segment_s']} s)"
        rows.append(_row(f"(b{c}) Python loop + exact QP, criterion ({c}), 5-s run{ext}", _fmt_t(b["wall_s"]),
                         _fmt_t(b["wall_s"] / P), f"{a['wall_s'] / b['wall_s']:.1f}x faster than (a{c})", "", None))
    for c in CRITERIA:
        cc, a = R[f"c{c}"], R[f"a{c}"]
        ratio = a["wall_s"] / cc["wall_s"]
        target, met = "", None
        if c == 27:
            target = "<= 50 ms (stretch <= 10 ms); >= 100x faster than (a)"
            met = cc["wall_s"] <= 0.050 and ratio >= 100
        rows.append(_row(f"(c{c}) compiled `nmsim.simulate`, criterion ({c}), 5-s run, 1 kHz, all ticks kept "
                         f"(median; min {_fmt_t(cc['min_s'])})", _fmt_t(cc["wall_s"]), _fmt_t(cc["wall_s"] / P),
                         f"{ratio:.0f}x faster than (a{c})", target, met))
        rows.append(_row(f"(c{c}') of which the kernel alone (median; min {_fmt_t(cc['kernel_min_s'])}); "
                         f"initial state {_fmt_t(cc['initial_state_s'])}", _fmt_t(cc["kernel_s"]),
                         _fmt_t(cc["kernel_s"] / P), f"{a['wall_s'] / cc['kernel_s']:.0f}x", "", None))
    d = R["d"]
    serial = sum(R[f"c{c}"]["wall_s"] for c in CRITERIA) / len(CRITERIA) * d["n_runs"]
    a_mean = sum(R[f"a{c}"]["wall_s"] for c in CRITERIA) / len(CRITERIA)
    full = d["n_runs"] == 1000
    rows.append(_row(f"(d) `simulate_batch`, {d['n_runs']} paper runs (criteria 21/27, tm 2.5-3.5 s), "
                     f"saved at 100 Hz, {d['workers']} threads", _fmt_t(d["wall_s"]),
                     f"{_fmt_t(d['wall_s'] / d['n_runs'])} per run",
                     f"{serial / d['wall_s']:.2f}x faster than {d['n_runs']} serial (c); "
                     f"{a_mean * d['n_runs'] / d['wall_s']:.0f}x faster than {d['n_runs']} x (a)",
                     "<= 30 s for 1,000 runs" if full else "(quick: not 1,000 runs)",
                     (d["wall_s"] <= 30.0) if full else None))
    for c in CRITERIA:
        e = R[f"e{c}"]
        ratio = e["daqp_s"] / e["compiled_s"]
        target, met = "", None
        if c == 27:
            target = "<= 2 us/solve and >= 5x faster than daqp"
            met = e["compiled_s"] <= 2e-6 and ratio >= 5
        rows.append(_row(f"(e{c}) QP alone, exact solver in a compiled loop, {e['n']} instances of a criterion "
                         f"({c}) run ({e['compiled_iters']:.2f} Newton it./solve)", "",
                         f"{_fmt_t(e['compiled_s'])}/solve", f"{ratio:.1f}x faster than daqp", target, met))
        rows.append(_row(f"(e{c}) daqp from Python (prebuilt arrays; max abs(dx) {e.get('daqp_maxdiff', float('nan')):.1e})",
                         "", f"{_fmt_t(e['daqp_s'])}/solve", "1x", "", None))
        rows.append(_row(f"(e{c}) quadprog from Python (prebuilt arrays; max abs(dx) "
                         f"{e.get('quadprog_maxdiff', float('nan')):.1e})", "", f"{_fmt_t(e['quadprog_s'])}/solve",
                         f"{e['quadprog_s'] / e['compiled_s']:.1f}x slower than compiled", "", None))
        rows.append(_row(f"(e{c}) exact solver through its Python wrapper `solve_qp`", "",
                         f"{_fmt_t(e['wrapper_s'])}/solve", "", "", None))
    f = R["f"]
    for label, text in (("cold", "empty NUMBA_CACHE_DIR"), ("warm", "warm on-disk cache")):
        x = f[label]
        rows.append(_row(f"(f) fresh process, {text}: import {_fmt_t(x['import_s'])} + first `simulate` "
                         f"{_fmt_t(x['simulate_s'])} + first `simulate_batch` {_fmt_t(x['batch_s'])}",
                         _fmt_t(x["process_s"]), "whole process", "", "", None))
    cli = R["cli"]
    for name, target, limit in (("simulate", "<= 3 s", 3.0), ("reproduce", "<= 15 s", 15.0)):
        x = cli[name]
        if "skipped" in x:
            rows.append(_row(f"(f) `nmsim {name}` whole process: skipped ({x['skipped']})", "n/a", "", "",
                             target, None))
        else:
            rows.append(_row(f"(f) `{x['cmd']}`, whole process, warm cache", _fmt_t(x["wall_s"]), "", "",
                             target, x["wall_s"] <= limit))
    rows.append(_row(f"(g) peak memory (max RSS) of the process running (d); Dataset {d['dataset_mib']:.0f} MiB, "
                     f"RSS before the batch {d['maxrss_before_mib']:.0f} MiB", f"{d['maxrss_mib']:.0f} MiB", "", "",
                     "<= 1.5 GB at 100 Hz" if full else "(quick)", (d["maxrss_mib"] * 2**20 <= 1.5e9) if full else None))
    return "\n".join(rows)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python benchmarks/bench.py", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter cases (smoke test; not the targets' numbers)")
    ap.add_argument("--json", metavar="FILE", help="also write the raw measurements as JSON")
    ap.add_argument("--child-batch", nargs=3, metavar=("N", "SAVE_EVERY", "DURATION"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child_batch:
        n, se, dur = args.child_batch
        _batch_child(int(n), int(se), float(dur))
        return 0
    t0 = time.perf_counter()
    info = machine_info()
    R = run(quick=args.quick, log=lambda s: print(s, file=sys.stderr, flush=True))
    print("## Machine\n")
    for k, v in info.items():
        print(f"- {k}: {v}")
    print(f"\n## Results{' (--quick)' if args.quick else ''}\n")
    print(table(R, args.quick))
    print("\n## Issue 20's targets\n")
    print("\n".join(issue20_rows(R, args.quick)))
    print(f"\n(benchmark wall time {time.perf_counter() - t0:.0f} s)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"machine": info, "results": R, "quick": args.quick}, fh, indent=1, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
