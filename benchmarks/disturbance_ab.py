"""The 5-s paper run of (27) with and without issue 21's disturbances, one build per process.

Prints one JSON line (min and median ms of ``n`` runs after a warm-up) for the plain run
and, with ``--disturbed``, for the run with a 50-ms sensory delay, a 10-ms force delay,
motor noise k = 0.1 and sensory noise, and for a 1 N m, 0.1-s torque pulse. Alternate it
between an old build (its own checkout and cache) and this one, e.g.::

    for r in 1 2 3 4 5; do
        XDG_CACHE_HOME=/tmp/cache-old PYTHONPATH=/tmp/old/src python benchmarks/disturbance_ab.py old
        python benchmarks/disturbance_ab.py new --disturbed
    done

(docs/performance.md, "Perturbations, delays and noise in the kernel").
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def timed(n, **kw):
    import nmsim

    nmsim.simulate("rengifo2010", criterion=27, duration=5.0, **kw)
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        nmsim.simulate("rengifo2010", criterion=27, duration=5.0, **kw)
        ts.append(time.perf_counter() - t0)
    return {"min_ms": round(1e3 * min(ts), 1), "median_ms": round(1e3 * float(np.median(ts)), 1)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("label", help="a name for this build in the output")
    ap.add_argument("--disturbed", action="store_true", help="also time the disturbed runs (new builds only)")
    ap.add_argument("-n", type=int, default=11, help="runs per case (default 11)")
    a = ap.parse_args(argv)
    out = {"label": a.label, "plain": timed(a.n)}
    if a.disturbed:
        from nmsim.simulation.perturbation import CoordinateTorque

        out["delays_and_noise"] = timed(a.n, sensory_delay=0.05, force_delay=0.01, motor_noise=0.1,
                                        sensory_noise_q=1e-3, seed=1)
        out["torque_pulse"] = timed(a.n, perturbation=CoordinateTorque("elbow", 1.0, t_start=1.0, duration=0.1))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
