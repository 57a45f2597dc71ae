"""One build's timings, for alternating old and new builds in separate processes: the 5-s paper run
(criteria 21, 27; 7 runs each, min and median ms of nmsim.simulate) and the compiled QP loop over
benchmarks/qp_bench.py's 100,000 instances (feasible and fallback apart). Prints one JSON line and
saves q and the QP's x as /tmp/*_LABEL.npy to compare the builds' results.

Run, e.g. with an old checkout in /tmp/old:
  for r in 1 2 3; do PYTHONPATH=/tmp/old/src python benchmarks/paper_ab.py old; \
                     PYTHONPATH=src python benchmarks/paper_ab.py new; done
"""
import json, sys, time
import numpy as np
from numba import njit
import nmsim
from nmsim.control.force_sharing.qp import qp_solve, qp_work_size, QP_OPTIMAL
sys.path.insert(0, __import__("os").path.dirname(__file__))
from qp_bench import make_instances

@njit(cache=False)
def loop(W, C, LB, UB, AA, B, X, work, S):
    it_sum = 0
    for i in range(W.shape[0]):
        st, it = qp_solve(W[i], C[i], LB[i], UB[i], AA[i], B[i], X[i], work)
        S[i] = st
        it_sum += it
    return it_sum

out = {"src": nmsim.__file__.split("/src/")[0]}
W, C, LB, UB, AA, B = make_instances(100_000)
X = np.empty_like(W); S = np.empty(W.shape[0], np.int64); work = np.zeros(qp_work_size(6, 2))
loop(W[:10], C[:10], LB[:10], UB[:10], AA[:10], B[:10], X[:10], work, S[:10])
loop(W, C, LB, UB, AA, B, X, work, S)
fb = S != QP_OPTIMAL
out["n_fallback"] = int(fb.sum()); out["X_sum"] = float(np.nansum(X)); out["X"] = None
np.save(f"/tmp/qpX_{sys.argv[1]}.npy", X); np.save(f"/tmp/qpS_{sys.argv[1]}.npy", S)
for name, sel in (("feasible", ~fb), ("fallback", fb)):
    args = [np.ascontiguousarray(a[sel]) for a in (W, C, LB, UB, AA, B)]
    Xs = np.empty_like(args[0]); Ss = np.empty(len(Xs), np.int64)
    ts = []
    for _ in range(7):
        t0 = time.perf_counter(); loop(*args, Xs, work, Ss); ts.append(time.perf_counter() - t0)
    out[f"qp_{name}_min_us"] = 1e6 * min(ts) / len(Xs); out[f"qp_{name}_med_us"] = 1e6 * float(np.median(ts)) / len(Xs)
for c in (21, 27):
    nmsim.simulate(criterion=c, duration=0.1)
    ts = []
    for _ in range(7):
        t0 = time.perf_counter(); ds = nmsim.simulate(criterion=c, duration=5.0); ts.append(time.perf_counter() - t0)
    out[f"paper{c}_min_ms"] = 1e3 * min(ts); out[f"paper{c}_med_ms"] = 1e3 * float(np.median(ts))
    out[f"paper{c}_peak_elbow_deg"] = float(np.degrees(np.abs(ds.q_des - ds.q).sel(joint="elbow").max()))
    np.save(f"/tmp/paper{c}_{sys.argv[1]}.npy", ds.q.values)
print(json.dumps(out))
