"""Benchmark of ``nmsim.sweep`` on the local Dask cluster (issue 11).

Each case runs in a fresh subprocess (so start-up, imports and peak memory are
its own) and prints one JSON line; the parent prints a markdown table.

Cases, on the paper runs of ``benchmarks/bench.py`` (d) (criteria (21) and (27)
alternately, tm spread over [2.5, 3.5] s, 5 s at 1 kHz):

(s10k)   a sweep of 10,000 runs, summaries only, default settings (summaries
         at the 1-kHz control rate, chunks of 50, one worker process per core);
(sN')    sweeps of N runs with summaries at 100 Hz (N = 2,000 and 10,000 by
         default), like for like with (bN);
(bN)     the same N runs as one ``simulate_batch`` call (both cores,
         ``save_every=10``: 100 Hz), the time Dask's overhead is measured against
         (after a warm-up call: its process's imports and JIT-cache loads are not
         timed, while a sweep's workers pay theirs inside the sweep's wall time,
         so the overhead has a fixed part and a part per chunk; two sizes
         separate them);
(s1k)    a sweep of 1,000 runs (default settings): peak memory per worker
         against (s10k).

A sweep's wall time includes starting and closing the local cluster and
writing the Zarr store. "worker CPU" is the sum over chunks of each task's CPU
time (``chunk_cpu_time`` in the store), which the load of other processes on a
shared machine does not inflate as it does wall time.

Run:  python benchmarks/sweep_bench.py [--runs 10000] [--overhead-runs 2000,10000] [--small 1000]
                                      [--json raw.json] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np


def spec_text(n_runs: int, summary_rate: float | None = None) -> str:
    """The sweep spec of ``n_runs`` paper runs (``n_runs / 2`` tm values x 2 criteria)."""
    tms = np.linspace(2.5, 3.5, max(1, n_runs // 2))
    lines = ['name = "paper runs"', 'model = "rengifo2010"', "[run]", "duration = 5.0", "[parameters]",
             "tm = [" + ", ".join(repr(float(t)) for t in tms) + "]", "[cross]", "criterion = [21, 27]"]
    if summary_rate is not None:
        lines += ["[output]", f"summary_rate = {summary_rate}"]
    return "\n".join(lines) + "\n"


def _child_sweep(n_runs, summary_rate, workdir):
    import nmsim
    from nmsim.sweep.spec import spec_from_text

    spec = spec_from_text(spec_text(n_runs, summary_rate), origin="bench")
    out = os.path.join(workdir, f"sweep_{n_runs}_{summary_rate}.zarr")
    t0 = time.perf_counter()
    ds = nmsim.sweep(spec, out, progress=False)
    wall = time.perf_counter() - t0
    session = json.loads(ds.attrs["sessions"])[-1]
    cpu = np.asarray(ds["chunk_cpu_time"].values)
    rss = np.asarray(ds["chunk_peak_rss"].values)
    status = [str(s) for s in ds["run_status"].values]
    size = sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(out) for f in fs)
    return {"case": "sweep", "n_runs": n_runs, "summary_rate": summary_rate, "wall_s": wall,
            "session_wall_s": session["wall_time_s"], "worker_cpu_s": float(cpu.sum()),
            "client_cpu_s": session.get("client_cpu_time_s"), "chunks": int(cpu.size),
            "chunk_wall_median_s": float(np.median(ds["chunk_wall_time"].values)),
            "worker_peak_rss_mib_max": float(rss.max()), "worker_peak_rss_mib_median": float(np.median(rss)),
            "client_peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "completed": sum(s == "completed" for s in status), "store_mib": size / 2**20}


def _child_batch(n_runs, save_every):
    import nmsim

    tms = np.linspace(2.5, 3.5, max(1, n_runs // 2))
    runs = [{"criterion": c, "tm": float(t)} for t in tms for c in (21, 27)]
    nmsim.simulate_batch(runs[:2], duration=0.01, save_every=save_every)   # JIT cache load
    t0, c0 = time.perf_counter(), time.process_time()
    ds = nmsim.simulate_batch(runs, duration=5.0, save_every=save_every)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"case": "batch", "n_runs": len(runs), "save_every": save_every, "wall_s": wall, "cpu_s": cpu,
            "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "dataset_mib": ds.nbytes / 2**20,
            "completed": int(sum(str(s) == "completed" for s in ds["run_status"].values))}


def _run_child(args):
    proc = subprocess.run([sys.executable, __file__, "--child", json.dumps(args)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"case {args} failed:\n{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _machine():
    import platform

    load = os.getloadavg()
    return {"cpu": platform.processor() or platform.machine(), "cores": len(os.sched_getaffinity(0)),
            "python": platform.python_version(), "load_avg_1_5_15": [round(x, 2) for x in load]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10000)
    ap.add_argument("--overhead-runs", default="2000,10000",
                    help="sizes of the like-for-like overhead comparison, comma-separated")
    ap.add_argument("--small", type=int, default=1000)
    ap.add_argument("--json", default=None, help="also write the raw numbers here")
    ap.add_argument("--quick", action="store_true", help="a smoke test: 200 and 40 runs")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child is not None:
        args = json.loads(a.child)
        if args["case"] == "sweep":
            print(json.dumps(_child_sweep(args["n_runs"], args.get("summary_rate"), args["workdir"])))
        else:
            print(json.dumps(_child_batch(args["n_runs"], args["save_every"])))
        return 0
    big, small = (200, 40) if a.quick else (a.runs, a.small)
    overs = [100] if a.quick else [int(x) for x in str(a.overhead_runs).split(",") if x.strip()]
    workdir = tempfile.mkdtemp(prefix="nmsim-sweep-bench-")
    results = {"machine_before": _machine(), "s_over_100hz": {}, "b_over": {}}
    try:
        import nmsim

        nmsim.simulate_batch([{"criterion": 21}], duration=0.01, save_every=1)   # warm the on-disk JIT cache
        results["s_big"] = _run_child({"case": "sweep", "n_runs": big, "workdir": workdir})
        for n in overs:
            results["s_over_100hz"][n] = _run_child({"case": "sweep", "n_runs": n, "summary_rate": 100,
                                                     "workdir": workdir})
            results["b_over"][n] = _run_child({"case": "batch", "n_runs": n, "save_every": 10})
        results["s_small"] = _run_child({"case": "sweep", "n_runs": small, "workdir": workdir})
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    results["machine_after"] = _machine()
    sb, ss = results["s_big"], results["s_small"]
    rows = [(f"(s{big}) sweep, {big} runs, summaries at 1 kHz", sb)]
    rows += [(f"(s{n}') sweep, {n} runs, summaries at 100 Hz", results["s_over_100hz"][n]) for n in overs]
    rows += [(f"(s{small}) sweep, {small} runs, summaries at 1 kHz", ss)]
    print("| case | wall | per run | worker CPU | client CPU | chunks | peak RSS per worker (max) | client peak RSS |")
    print("|---|---|---|---|---|---|---|---|")
    for label, r in rows:
        print(f"| {label} | {r['wall_s']:.1f} s | {1e3 * r['wall_s'] / r['n_runs']:.1f} ms | {r['worker_cpu_s']:.1f} s | "
              f"{r['client_cpu_s']:.1f} s | {r['chunks']} | {r['worker_peak_rss_mib_max']:.0f} MiB | "
              f"{r['client_peak_rss_mib']:.0f} MiB |")
    for n in overs:
        bb = results["b_over"][n]
        print(f"| (b{n}) one simulate_batch, {bb['n_runs']} runs, 100 Hz, 2 threads | {bb['wall_s']:.1f} s | "
              f"{1e3 * bb['wall_s'] / bb['n_runs']:.1f} ms | {bb['cpu_s']:.1f} s (process) | - | - | "
              f"{bb['peak_rss_mib']:.0f} MiB (process) | - |")
    print()
    for n in overs:
        sh, bb = results["s_over_100hz"][n], results["b_over"][n]
        print(f"Dask overhead, like for like (s{n}') against (b{n}): wall {sh['wall_s'] / bb['wall_s'] - 1:+.1%} "
              f"({sh['wall_s'] - bb['wall_s']:+.1f} s); CPU {sh['worker_cpu_s'] / bb['cpu_s'] - 1:+.1%} (workers), "
              f"{(sh['worker_cpu_s'] + sh['client_cpu_s']) / bb['cpu_s'] - 1:+.1%} (workers and client)")
    if len(overs) >= 2:
        n1, n2 = overs[0], overs[-1]
        d1 = results["s_over_100hz"][n1]["wall_s"] - results["b_over"][n1]["wall_s"]
        d2 = results["s_over_100hz"][n2]["wall_s"] - results["b_over"][n2]["wall_s"]
        per_run = (d2 - d1) / (n2 - n1)
        print(f"overhead split (two sizes): fixed {d1 - per_run * n1:.1f} s, per run {1e3 * per_run:.2f} ms "
              f"({per_run / (results['b_over'][n2]['wall_s'] / n2):+.1%} of the batch's time per run)")
    sh = results["s_over_100hz"][overs[0]]
    print(f"1-kHz summaries cost per run: {1e3 * sb['worker_cpu_s'] / sb['n_runs']:.1f} ms worker CPU, against "
          f"{1e3 * sh['worker_cpu_s'] / sh['n_runs']:.1f} ms at 100 Hz")
    print(f"peak RSS per worker: {small} runs {ss['worker_peak_rss_mib_max']:.0f} MiB, "
          f"{big} runs {sb['worker_peak_rss_mib_max']:.0f} MiB")
    print(f"load average before {results['machine_before']['load_avg_1_5_15']}, "
          f"after {results['machine_after']['load_avg_1_5_15']}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(results, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
