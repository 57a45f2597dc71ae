"""Two builds of the QP side by side in ONE process, interleaved (the machine is shared and noisy:
two processes minutes apart are not comparable): benchmarks/qp_bench.py's 100,000 paper-like
instances, the feasible ones (Newton path) and the fallback ones (b outside the achievable set)
separately; 15 rounds each, min and median us/solve.

Run:  git show REV:src/nmsim/control/force_sharing/qp.py > /tmp/qp_old_mod.py
      python benchmarks/qp_ab.py [/tmp/qp_old_mod.py]
"""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parent))
from qp_bench import make_instances  # noqa: E402

from nmsim.control.force_sharing import qp as new  # noqa: E402

OLD = sys.argv[1] if len(sys.argv) > 1 else "/tmp/qp_old_mod.py"
spec = importlib.util.spec_from_file_location("qp_old_mod", OLD)
old = importlib.util.module_from_spec(spec)
spec.loader.exec_module(old)


def make_loop(solve):
    @njit
    def loop(W, C, LB, UB, AA, B, X, work, S):
        for i in range(W.shape[0]):
            st, it = solve(W[i], C[i], LB[i], UB[i], AA[i], B[i], X[i], work)
            S[i] = st
    return loop


loops = {"old": make_loop(old.qp_solve), "new": make_loop(new.qp_solve)}
W, C, LB, UB, AA, B = make_instances(100_000)
X = np.empty_like(W)
S = np.empty(len(W), np.int64)
work = np.zeros(max(old.qp_work_size(6, 2), new.qp_work_size(6, 2)))
for loop in loops.values():
    loop(W, C, LB, UB, AA, B, X, work, S)
fb = S != 0
res = {}
for name, sel in (("feasible", ~fb), ("fallback", fb)):
    args = [np.ascontiguousarray(a[sel]) for a in (W, C, LB, UB, AA, B)]
    Xs = np.empty_like(args[0])
    Ss = np.empty(len(Xs), np.int64)
    ts = {"old": [], "new": []}
    for _ in range(15):
        for k, loop in loops.items():
            t0 = time.perf_counter()
            loop(*args, Xs, work, Ss)
            ts[k].append(time.perf_counter() - t0)
    for k in ts:
        res[f"{name} {k}"] = (1e6 * min(ts[k]) / len(Xs), 1e6 * float(np.median(ts[k])) / len(Xs), len(Xs))
for k, (mn, md, n) in res.items():
    print(f"{k:16s} min {mn:7.3f} us  median {md:7.3f} us  ({n} instances)")
for name in ("feasible", "fallback"):
    new_t, old_t = res[f"{name} new"], res[f"{name} old"]
    print(f"{name}: new/old median {new_t[1] / old_t[1]:.3f}, min {new_t[0] / old_t[0]:.3f}")
