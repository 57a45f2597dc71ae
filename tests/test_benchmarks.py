"""Smoke test of the benchmarks (top-level ``benchmarks/``, not installed):
they import, the SLSQP baseline agrees with the exact QP, and the report table
is built from measurements. The timings themselves are docs/performance.md."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def _load(name):
    if str(BENCH) not in sys.path:
        sys.path.insert(0, str(BENCH))
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_benchmarks_are_not_in_the_installed_package():
    import nmsim

    pkg = Path(nmsim.__file__).parent
    assert not (pkg / "bench.py").exists()
    assert (BENCH / "bench.py").is_file() and (BENCH / "qp_bench.py").is_file()
    assert (BENCH / "slsqp_baseline.py").is_file()


def test_bench_smoke():
    bench = _load("bench")
    slsqp = _load("slsqp_baseline")
    qp_bench = _load("qp_bench")

    # the naive baseline returns feasible forces on paper-like QPs (b inside the envelope)
    W, C, LB, UB, AA, B = qp_bench.make_instances(6, seed=1)
    for k in (1, 2, 4, 5):   # (25)/(27)-like instances
        naive = slsqp.solve_qp_slsqp(W[k], C[k], LB[k], UB[k], AA[k], B[k])
        assert np.all(naive.x >= LB[k] - 1e-9) and np.all(naive.x <= UB[k] + 1e-9)
        if naive.status == 0:
            np.testing.assert_allclose(AA[k] @ naive.x, B[k], rtol=1e-6, atol=1e-6)
    # helpers
    assert bench._fmt_t(0.0123) == "12.3 ms" and bench._fmt_t(float("nan")) == "n/a"
    assert bench._fmt_t(2.5) == "2.50 s" and bench._fmt_t(1.5e-6) == "1.50 us"
    runs = bench.paper_batch_runs(4)
    assert [r["criterion"] for r in runs] == [21, 27, 21, 27]
    assert {"cpu", "cores", "numba"} <= set(bench.machine_info())


def _measurements(c27_wall_s=0.04, n_runs=40):
    """Made-up measurements of every case of ``bench.table``."""
    R = {}
    for c in (21, 27):
        R[f"a{c}"] = {"wall_s": 10.0, "segment_s": 0.5, "measured_s": 1.0}
        R[f"b{c}"] = {"wall_s": 2.0, "segment_s": 5.0, "measured_s": 2.0}
        R[f"c{c}"] = {"wall_s": 0.04, "min_s": 0.03, "kernel_s": 0.03, "kernel_min_s": 0.02,
                      "initial_state_s": 0.001}
        R[f"e{c}"] = {"n": 10, "compiled_s": 1e-6, "compiled_iters": 2.0, "wrapper_s": 1e-5,
                      "daqp_s": 5e-6, "quadprog_s": 8e-6}
    R["c27"]["wall_s"] = c27_wall_s
    R["d"] = {"n_runs": n_runs, "wall_s": 1.0, "workers": 2, "dataset_mib": 10.0, "maxrss_mib": 300.0,
              "maxrss_before_mib": 200.0}
    R["f"] = {k: {"import_s": 1.0, "simulate_s": 0.1, "batch_s": 0.2, "process_s": 1.5} for k in ("cold", "warm")}
    R["cli"] = {"simulate": {"skipped": "test"}, "reproduce": {"skipped": "test"}}
    return R


def _cells(table, case):
    """The cells of the row whose case starts with ``case`` (exactly one)."""
    rows = [line for line in table.splitlines() if line.startswith(f"| {case}")]
    assert len(rows) == 1, (case, rows)
    return [c.strip() for c in rows[0].strip("|").split("|")]


def test_bench_table_reports_the_measurements():
    """The report table against numbers worked out by hand from the inputs
    (issue 17: the old smoke test only counted the table's lines): wall times,
    per simulated second (5-s runs), the speed-up ratios and the targets met or
    missed."""
    bench = _load("bench")
    assert bench.CRITERIA == (21, 27) and bench.PAPER_DURATION == 5.0   # the numbers below assume these
    table = bench.table(_measurements(), quick=True)
    assert _cells(table, "(a27) naive baseline")[1:4] == ["10.00 s", "2.00 s", "1x (baseline)"]
    assert _cells(table, "(b27)")[1:4] == ["2.00 s", "400.0 ms", "5.0x faster than (a27)"]
    c27 = _cells(table, "(c27) compiled")
    assert c27[1:4] == ["40.0 ms", "8.0 ms", "250x faster than (a27)"] and c27[5] == "yes"
    assert _cells(table, "(c21) compiled")[5] == ""        # targets are set for (27) only
    assert _cells(table, "(c27')")[1:4] == ["30.0 ms", "6.0 ms", "333x"]
    d = _cells(table, "(d)")
    assert d[1:3] == ["1.00 s", "25.0 ms per run"]
    assert d[3] == "1.60x faster than 40 serial (c); 400x faster than 40 x (a)"
    assert d[4:6] == ["(quick: not 1,000 runs)", ""]
    e27 = _cells(table, "(e27) QP alone")
    assert e27[2:4] == ["1.00 us/solve", "5.0x faster than daqp"] and e27[5] == "yes"
    assert _cells(table, "(e27) quadprog")[3] == "8.0x slower than compiled"
    assert all(line.count("|") == 7 for line in table.splitlines()), "a '|' inside a cell splits the row"
    assert "(f) `nmsim simulate` whole process: skipped (test)" in table
    # a missed target says so: (c27) at 60 ms is over 50 ms; 1,000 runs in 1 s meet (d)'s 30 s
    slow = bench.table(_measurements(c27_wall_s=0.06, n_runs=1000), quick=False)
    assert _cells(slow, "(c27) compiled")[5] == "**no**"
    assert _cells(slow, "(d)")[4:6] == ["<= 30 s for 1,000 runs", "yes"]


def test_issue20_rows_report_targets():
    """Issue 20's table from made-up measurements: each row's value, target and verdict,
    the sweep scaled to 100,000 runs, and a walk without OpenSim's files reported as skipped."""
    bench = _load("bench")
    R = _measurements(c27_wall_s=0.009)
    R["f"]["cold"]["simulate_s"] = 226.0
    R["fwd"] = {"min_s": 0.004, "median_s": 0.0045, "status": "completed"}
    R["sweep"] = {"n_runs": 2000, "wall_s": 30.0, "completed": 2000, "scaled_100k_s": 1500.0}
    R["walk"] = {"min_s_per_s": 0.09, "median_s_per_s": 0.1, "status": "completed"}
    rows = bench.issue20_rows(R)
    assert all(line.count("|") == 5 for line in rows), "a '|' inside a cell splits the row"
    assert _cells("\n".join(rows), "one 5-s paper run")[1:] == ["9.0 ms", "<= 10 ms median", "yes"]
    assert _cells("\n".join(rows), "first `simulate`")[1:] == ["226.00 s", "<= 30 s of compile", "**no**"]
    assert _cells("\n".join(rows), "`nmsim.forward")[1:] == ["4.5 ms", "<= 5 ms (>= 250x ForwardTool's 1.31 s)",
                                                                "yes"]
    assert _cells("\n".join(rows), "sweep of paper runs")[1:] == ["25 min", "100,000 runs <= 10 min", "**no**"]
    assert _cells("\n".join(rows), "gait10dof18musc track")[1:] == ["100.0 ms", "<= 25 ms", "**no**"]
    R["walk"] = {"skipped": "no subject01.osim"}
    walk = _cells("\n".join(bench.issue20_rows(R)), "gait10dof18musc track")
    assert walk[0].endswith("skipped (no subject01.osim)") and walk[3] == ""


@pytest.mark.parametrize("script", ["bench.py", "qp_bench.py", "chain_bench.py", "substep_convergence.py",
                                    "tick_profile.py", "walking.py", "library_forward.py"])
def test_bench_scripts_parse(script):
    if not (BENCH / script).exists():
        pytest.skip(f"benchmarks/{script} not written yet")
    compile((BENCH / script).read_text(), script, "exec")
    if script == "bench.py":
        proc = subprocess.run([sys.executable, str(BENCH / script), "--help"], capture_output=True, text=True,
                              timeout=120)
        assert proc.returncode == 0 and "--quick" in proc.stdout, proc.stderr


def test_disturbance_ab_prints_its_json_line(capsys):
    import json

    mod = _load("disturbance_ab")
    mod.main(["new", "--disturbed", "-n", "1"])
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"label", "plain", "delays_and_noise", "torque_pulse"}
    assert out["plain"]["min_ms"] > 0


def test_walking_time_rms_weights_rows_by_their_steps():
    """benchmarks/walking.py compares RMS values over time: CMC's rows come at its integrator's
    variable steps, bunched where the motion is fast, and a plain mean over them is biased."""
    walking = _load("walking")
    t_uniform = np.linspace(0.0, 1.0, 20001)
    y = np.sin(2 * np.pi * 3 * t_uniform) + (t_uniform > 0.5)
    exact = walking.time_rms(t_uniform, y)
    rng = np.random.default_rng(5)
    t = np.sort(np.concatenate([[0.0, 1.0], rng.uniform(0.0, 1.0, 3000), rng.uniform(0.5, 0.52, 3000)]))
    ys = np.sin(2 * np.pi * 3 * t) + (t > 0.5)
    assert walking.time_rms(t, ys) == pytest.approx(exact, rel=2e-3)
    assert abs(float(np.sqrt(np.mean(ys ** 2))) - exact) > 0.02      # the rows' plain mean: 3.6 % off
