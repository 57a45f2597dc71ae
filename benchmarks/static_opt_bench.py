"""Static optimization per frame: nmsim's compiled loop and whole call against OpenSim 4.6.

OpenSim 4.6's Static Optimization of arm26 (shared/opensim/reference-4.6, README
section 5) takes 5.8 ms per frame (median of 3 AnalyzeTool runs, 61 frames);
the target is >= 100x faster per frame, <= 58 us.

    NMSIM_NUMBA_CACHE=numba python benchmarks/static_opt_bench.py [--repeats 20] [--frames 61]

Rows: the compiled per-frame loop alone (so_kernel: inverse dynamics, paths,
rigid-tendon limits, criterion, QP, for every frame), and the whole
nmsim.static_optimization call (reading and filtering the motion, spline,
packing, the loop, the Dataset) divided by the frames. Min and median of the
repeats, after one warm-up call (compilation or cache load).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import nmsim
from nmsim.analysis import static_optimization as so
from nmsim.control.force_sharing import criteria as cr
from nmsim.control.trajectory import MeasuredTrajectory
from nmsim.simulation.data import pack_model

#: OpenSim 4.6 Static Optimization, arm26, per frame (s).
OPENSIM_PER_FRAME = 5.8e-3


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--criterion", default="activation-squared")
    args = ap.parse_args()

    model = nmsim.load_model("arm26")
    crit = cr.get_criterion(args.criterion)
    tr = MeasuredTrajectory.from_file(so.ARM26_MOTION, model, unknown="ignore")
    times = so._frames(tr.time, 0.25, 0.75)
    q, qd, qdd = (np.ascontiguousarray(v) for v in tr.evaluate(times))
    pk = pack_model(model)
    crits = so._criterion_list(crit)
    params = np.ascontiguousarray(crit.params(), dtype=float)
    out = so.allocate_outputs(times.size, model.n_joints, model.n_muscles)
    nf = times.size

    so.so_kernel(pk, crits, params, False, q, qd, qdd, out)          # warm-up
    kernel = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        so.so_kernel(pk, crits, params, False, q, qd, qdd, out)
        kernel.append((time.perf_counter() - t0) / nf)
    nmsim.static_optimization(model, so.ARM26_MOTION, criterion=crit, t_start=0.25, t_end=0.75)
    whole = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        nmsim.static_optimization(model, so.ARM26_MOTION, criterion=crit, t_start=0.25, t_end=0.75)
        whole.append((time.perf_counter() - t0) / nf)

    print(f"arm26 static optimization, criterion {crit.name}, {nf} frames, {args.repeats} repeats")
    print(f"{'':36s} {'min us':>9s} {'median us':>10s} {'x OpenSim':>10s}")
    for label, xs in (("compiled per-frame loop (so_kernel)", kernel),
                      ("whole static_optimization call", whole)):
        med = statistics.median(xs)
        print(f"{label:36s} {1e6 * min(xs):9.2f} {1e6 * med:10.2f} {OPENSIM_PER_FRAME / med:10.0f}")
    print(f"{'OpenSim 4.6 AnalyzeTool (README 5)':36s} {'':9s} {1e6 * OPENSIM_PER_FRAME:10.0f} {1:10d}")


if __name__ == "__main__":
    main()
