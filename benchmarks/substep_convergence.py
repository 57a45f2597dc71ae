"""Issue 20's convergence table: the closed loop's peak tracking errors against the integration step.

    python benchmarks/substep_convergence.py [--substeps 1 2 5 10 20 40] [--radau]

For each built-in two- or three-joint model (the paper's rengifo2010 and arm26 on the paper's
motion (16), tm = 3 s; arm3 on its built-in reach, kf 40) and each paper criterion (20), (21), (25),
(27), one 5-s run (arm3: its motion's length) at 1 kHz per number of integration substeps
(h = 1 ms / substeps): the peak error, the largest |q - q_des| over time and joints (deg), and
its relative difference from the finest step's, with the kernel's time (ms). Issue 20 allows
fewer substeps than the built-in 5 where every case stays within 0.05 % of the reference.
``--radau`` also runs the oracle integrator (``integrator="radau"``: scipy's Radau at rtol 1e-10
over each control step, a Python loop: minutes per run) on the paper model, criterion (27).

Prints markdown tables; nothing is asserted (tests/test_closed_loop.py tests the integrator's
convergence order).
"""

from __future__ import annotations

import argparse
import time

import nmsim
from nmsim.analysis.summary import peak_errors_deg

#: arm3 at kf 40, as README.md runs it (at the paper's kf 10 its wrist is unstable: docs/models.md)
CASES = (("rengifo2010", dict()), ("arm26", dict(tm=3.0)), ("arm3", dict(kf=40.0)))
CRITERIA = ("20", "21", "25", "27")
TOLERANCE = 5e-4   # issue 20: within 0.05 % of the reference


def peak(ds) -> float:
    """The run's peak error (deg): the largest of its joints' peak |q - q_des|."""
    return max(peak_errors_deg(ds).values())


def run(model, criterion, substeps, integrator="split", **kw):
    duration = 5.0 if model != "arm3" else None
    args = dict(criterion=criterion, substeps=substeps, integrator=integrator, **kw)
    if duration is not None:
        args["duration"] = duration
    t0 = time.perf_counter()
    ds = nmsim.simulate(model, **args)
    wall = time.perf_counter() - t0
    if ds.attrs["run_status"] != "completed":        # a stop is a result: the cell says so
        return float("nan"), str(ds.attrs["run_status"]).split(":")[-1].strip()
    return peak(ds), float(ds.attrs.get("kernel_time_s", wall)) * 1e3


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--substeps", type=int, nargs="+", default=[1, 2, 5, 10, 20, 40])
    ap.add_argument("--radau", action="store_true", help="also the Radau oracle on rengifo2010 (27)")
    args = ap.parse_args(argv)
    subs = sorted(args.substeps)
    ref = subs[-1]
    for model, kw in CASES:
        print(f"\n{model}: peak error (deg), relative difference from {ref} substeps, kernel ms")
        print("| criterion | " + " | ".join(f"{s} (h = {1.0 / s:g} ms)" for s in subs) + " | within 0.05 % from |")
        print("|---" * (len(subs) + 2) + "|")
        for c in CRITERIA:
            run(model, c, subs[0], **kw)                      # compile / warm up
            res = {s: run(model, c, s, **kw) for s in subs}
            p_ref = res[ref][0]
            cells, ok_from = [], None
            for s in subs:
                p, ms = res[s]
                rel = abs(p - p_ref) / p_ref
                if rel <= TOLERANCE and ok_from is None:
                    ok_from = s
                elif not rel <= TOLERANCE:
                    ok_from = None
                cells.append(f"{p:.4f} ({rel * 100:.3f} %, {ms:.0f} ms)" if p == p else f"stopped ({ms})")
            verdict = f"{ok_from} substeps" if ok_from is not None else "none"
            print(f"| ({c}) | " + " | ".join(cells) + f" | {verdict} |", flush=True)
    if args.radau:
        p_r, ms = run("rengifo2010", "27", 1, integrator="radau")
        print(f"\nrengifo2010 (27), Radau oracle (rtol 1e-10 per control step): peak {p_r:.4f} deg ({ms / 1e3:.0f} s)")
        for s in subs:
            p, _ = run("rengifo2010", "27", s)
            print(f"  split at {s} substeps: {p:.4f} deg, {abs(p - p_r) / p_r * 100:.3f} % from Radau")


if __name__ == "__main__":
    main()
