"""Timing of the exact force-sharing QP (nmsim.control.force_sharing.qp) for any m.

(a) the paper's problem (n = 6 muscles, m = 2 joints; criteria (21), (25), (27)
    mixed, 5 % of the (25)/(27) instances outside the achievable set), and
(b) dense random problems with m = 3, 6, 12 rows and n = 4 m + 4 variables
    (normalized-force boxes as in (25)/(27), a third with ub = +inf as in (21)),
    feasible (b = A x0, x0 in the box) and infeasible (b beyond a support point
    of Z by half its size: the BVLS fallback).

Every solve runs inside one compiled numba loop with one workspace, best of
``reps`` runs.  Run:  python benchmarks/qp_anym_bench.py [N]
"""

from __future__ import annotations

import sys
import time

import numpy as np
from numba import njit

from nmsim.control.force_sharing.qp import QP_STATUS_REASON, qp_solve, qp_work_size

try:                      # python benchmarks/qp_anym_bench.py (its folder is sys.path[0])
    from qp_bench import make_instances
except ImportError:       # python -m benchmarks.qp_anym_bench
    from benchmarks.qp_bench import make_instances


def paper_instances(N, seed=0):
    """Paper-like (21)/(25)/(27) instances, n = 6, m = 2: those of qp_bench.py."""
    return make_instances(N, seed)


def dense_instances(N, m, feasible, seed=0):
    """Dense A (m, 4 m + 4), boxes as (25)/(27) (a third with ub = inf as (21))."""
    rng = np.random.default_rng(seed + 1000 * m + int(feasible))
    n = 4 * m + 4
    W, C, LB, UB = (np.empty((N, n)) for _ in range(4))
    AA, B = np.empty((N, m, n)), np.empty((N, m))
    for i in range(N):
        while True:
            A = rng.normal(size=(m, n)) * 20.0
            lb = rng.uniform(0.0, 1.0, n)
            ub = lb + rng.uniform(0.05, 0.6, n)
            if i % 3 == 0:
                ub[rng.random(n) < 0.3] = np.inf
            ubf = np.where(np.isinf(ub), lb + 1.0, ub)
            w = 1.0 / (ubf - lb)
            c = (lb + ubf) / 2
            if feasible:
                b = A @ rng.uniform(lb, ubf)
                break
            # a support point of Z in a direction where Z is bounded (none if the
            # unbounded columns positively span R^m: draw again)
            for _ in range(200):
                d = rng.normal(size=m)
                d /= np.linalg.norm(d)
                s = d @ A
                if not np.any((s > 0) & np.isinf(ub)):
                    break
            else:
                continue
            b = A @ np.where(s > 0, ub, lb) + 0.5 * np.linalg.norm(np.abs(A) @ (ubf - lb)) * d
            break
        W[i], C[i], LB[i], UB[i], AA[i], B[i] = w, c, lb, ub, A, b
    return W, C, LB, UB, AA, B


@njit(cache=True)
def _loop(W, C, LB, UB, AA, B, X, work, counts):
    it_sum = 0
    for i in range(W.shape[0]):
        st, it = qp_solve(W[i], C[i], LB[i], UB[i], AA[i], B[i], X[i], work)
        counts[st] += 1
        it_sum += it
    return it_sum


def time_set(inst, reps=5):
    """Best-of-reps mean time per solve (us), status counts, mean iterations."""
    W, C, LB, UB, AA, B = inst
    N, n = W.shape
    m = AA.shape[1]
    X = np.empty_like(W)
    work = np.zeros(qp_work_size(n, m))
    counts = np.zeros(4, dtype=np.int64)
    _loop(W[:2], C[:2], LB[:2], UB[:2], AA[:2], B[:2], X[:2], work, counts)  # compile
    best = np.inf
    for _ in range(reps):
        counts[:] = 0
        t = time.perf_counter()
        it_sum = _loop(W, C, LB, UB, AA, B, X, work, counts)
        best = min(best, time.perf_counter() - t)
    return best / N * 1e6, counts.copy(), it_sum / N


def main(N=100_000):
    rows = [("paper n=6 m=2 ((21)/(25)/(27), ~3% infeasible)", paper_instances(N))]
    for m in (3, 6, 12):
        Nm = max(200, N // (10 * m))
        rows.append((f"dense m={m:<2} n={4 * m + 4:<2} feasible", dense_instances(Nm, m, True)))
        rows.append((f"dense m={m:<2} n={4 * m + 4:<2} infeasible", dense_instances(max(100, Nm // 5), m, False)))
    print(f"{'problem':<50}{'N':>8}{'us/solve':>11}{'iters':>8}   statuses")
    for name, inst in rows:
        us, counts, its = time_set(inst)
        sts = ", ".join(f"{QP_STATUS_REASON[s].split(':')[0]} {c}" for s, c in enumerate(counts) if c)
        print(f"{name:<50}{inst[0].shape[0]:>8}{us:>11.3f}{its:>8.2f}   {sts}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 100_000)
