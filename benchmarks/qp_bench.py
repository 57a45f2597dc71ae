"""Timing of the exact force-sharing QP (nmsim.control.force_sharing.qp).

(a) compiled qp_solve inside a numba loop over 100,000 pre-generated paper-like
    instances (criteria (21), (25), (27) mixed; b inside the achievable set, plus
    5% outside to exercise the fallback); (b) the Python wrapper solve_qp;
    (c) daqp and (d) quadprog called from Python on the same instances.

Run:  python benchmarks/qp_bench.py [N]
"""

from __future__ import annotations

import sys
import time

import numpy as np
from numba import njit

from nmsim.control.force_sharing.qp import QP_OPTIMAL, qp_solve, qp_work_size, solve_qp


def make_instances(N, seed=0):
    rng = np.random.default_rng(seed)
    n, m = 6, 2
    W = np.empty((N, n)); C = np.empty((N, n)); LB = np.empty((N, n)); UB = np.empty((N, n))
    AA = np.empty((N, m, n)); B = np.empty((N, m))
    for i in range(N):
        ra, rb, rc = rng.uniform(0.01, 0.05, 3)
        fo = rng.uniform(300.0, 3000.0, n)
        A = np.array([[ra, -ra, 0, 0, rb, -rb], [0, 0, ra, -ra, rc, -rc]]) * fo
        crit = i % 3
        if crit == 0:  # (21)
            lb, ub = np.zeros(n), np.full(n, np.inf)
            w, c = np.ones(n), np.full(n, 1 / 3)
            x0 = rng.uniform(0, 1.5, n)
        else:  # (25) / (27)
            lb = rng.uniform(0.0, 2.0, n)
            ub = lb + rng.uniform(0.05, 0.6, n)
            c = (lb + ub) / 2
            w = np.ones(n) if crit == 1 else 1 / (ub - lb)
            x0 = rng.uniform(lb, ub)
        b = A @ x0
        if crit != 0 and rng.random() < 0.05:
            b = b * 3.0  # mostly outside the envelope: fallback
        W[i], C[i], LB[i], UB[i], AA[i], B[i] = w, c, lb, ub, A, b
    return W, C, LB, UB, AA, B


@njit(cache=True)
def loop_solve(W, C, LB, UB, AA, B, X, work):
    status_sum = 0
    it_sum = 0
    for i in range(W.shape[0]):
        st, it = qp_solve(W[i], C[i], LB[i], UB[i], AA[i], B[i], X[i], work)
        status_sum += st
        it_sum += it
    return status_sum, it_sum


def daqp_call(daqp, w, c, lb, ub, A, b):
    n, m = 6, 2
    bu = np.concatenate([np.where(np.isinf(ub), 1e30, ub), b])
    bl = np.concatenate([lb, b])
    sense = np.zeros(n + m, dtype=np.int32)
    sense[n:] = 5
    return daqp.solve(np.diag(2 * w), -2 * w * c, A, bu, bl, sense)[0]


def quadprog_call(quadprog, w, c, lb, ub, A, b):
    fin = np.isfinite(ub)
    Cm = np.hstack([A.T, np.eye(6), -np.eye(6)[:, fin]])
    bb = np.concatenate([b, lb, -ub[fin]])
    try:
        return quadprog.solve_qp(np.diag(2 * w), 2 * w * c, Cm, bb, 2)[0]
    except ValueError:  # infeasible
        return None


def main(N=100_000):
    import daqp
    import quadprog

    inst = make_instances(N)
    W, C, LB, UB, AA, B = inst
    X = np.empty_like(W)
    work = np.zeros(qp_work_size(6, 2))
    loop_solve(W[:10], C[:10], LB[:10], UB[:10], AA[:10], B[:10], X[:10], work)  # compile
    reps = 5
    best = np.inf
    for _ in range(reps):
        t = time.perf_counter()
        st_sum, it_sum = loop_solve(W, C, LB, UB, AA, B, X, work)
        best = min(best, time.perf_counter() - t)
    t_loop = best / N * 1e6
    # statuses
    st = np.array([solve_qp(W[i], C[i], LB[i], UB[i], AA[i], B[i]).status for i in range(min(N, 20000))])

    Np = min(N, 20_000)
    t = time.perf_counter()
    for i in range(Np):
        solve_qp(W[i], C[i], LB[i], UB[i], AA[i], B[i])
    t_wrap = (time.perf_counter() - t) / Np * 1e6
    t = time.perf_counter()
    for i in range(Np):
        daqp_call(daqp, W[i], C[i], LB[i], UB[i], AA[i], B[i])
    t_daqp = (time.perf_counter() - t) / Np * 1e6
    t = time.perf_counter()
    for i in range(Np):
        quadprog_call(quadprog, W[i], C[i], LB[i], UB[i], AA[i], B[i])
    t_qp = (time.perf_counter() - t) / Np * 1e6

    print(f"instances: {N} (paper-like, n=6, m=2; (21)/(25)/(27) mixed, "
          f"{np.mean(st != QP_OPTIMAL) * 100:.1f}% infeasible -> fallback); "
          f"mean Newton iterations {it_sum / N:.2f}")
    print(f"{'method':<44}{'us/solve':>10}{'ratio':>9}")
    rows = [("(a) qp_solve, compiled numba loop", t_loop),
            ("(b) solve_qp Python wrapper", t_wrap),
            ("(c) daqp from Python", t_daqp),
            ("(d) quadprog from Python", t_qp)]
    for name, v in rows:
        print(f"{name:<44}{v:>10.3f}{v / t_loop:>9.1f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 100_000)
