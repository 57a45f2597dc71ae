"""How many evaluations of (10) a backward-Euler fiber solve takes, and how far
its result is from a fully converged root, under the stop rules and warm starts
of :mod:`nmsim.simulation.integrators.fiber` (docs/performance.md).

1. A child process runs the (21) and (27) paper runs (5 s, 5 substeps per
   control step: 150,000 solves each) and an open-loop arm26 run of the
   thelen2003 family, and the same arm26 with millard2012 muscles (:data:`CASES`),
   with numba's JIT disabled and records the
   inputs ``(L0, a, lmt, h, p, v_guess)`` and result of every fiber solve.
2. The parent replays each solve with the solver's own iteration
   (``fiber_newton``, which counts the evaluations of the step's residual), for three
   variants: the warm start of nmsim <= 0.2 (the last step's velocity) with the
   1e-12 step rule alone; the linear predictor with that rule; and the linear
   predictor with the landing-point rule as well (nmsim's default). It compares
   every result against the same solve converged with the 1e-12 rule and, for
   the steps above 1e-9, measures the ratio ``error / (K s^2)`` of the first landing
   point's error to the stop rule's own estimate (K: the residual's curvature factor,
   ``S max(|dv/dL|, 1)`` with the family's FIBER_CURVATURE_S S, or millard2012's
   damped tendon's estimate from its direct residual); the rule is safe where the
   ratio stays below 1.

Run:  python benchmarks/fiber_stats.py [CASE ...]   (about 3 min; CASE: keys of CASES, default all)
"""

from __future__ import annotations

import math
import os
import pickle
import subprocess
import sys
import tempfile

import numpy as np

#: The runs replayed: the (21) and (27) paper runs (rengifo2010 family, 5 substeps of
#: 0.2 ms), and an open-loop arm26 run (thelen2003 family, steps of 0.1 ms) under
#: excitations that sweep [0.05, 0.95] at 2 Hz, out of phase between muscles.
CASES = {"(21)": "rengifo2010", "(27)": "rengifo2010", "arm26 forward": "arm26",
         "arm26 millard2012 forward": "arm26_millard"}
#: An error above this (relative) is measurable: 64 eps, well above the roundoff of L.
_MEASURABLE = 64 * 2.0**-52
#: The family of each case's model (its muscles are all of one family).
_FAMILY = {"rengifo2010": "rengifo2010", "arm26": "thelen2003", "arm26_millard": "millard2012"}
#: arm26 with its muscles as millard2012 (OpenSim's defaults: damped) with the
#: Thelen muscles' fo, lo, ls, pennation and vmax, as tests/test_millard_family.py's arm26 variant
_ARM26_MILLARD = (
    'from nmsim.models.loader import model_from_dict, model_to_dict; d = model_to_dict(nmsim.load_model("arm26")); '
    'keep = ("name", "path", "max_isometric_force", "optimal_fiber_length", "tendon_slack_length", '
    '"pennation_angle_at_optimal", "max_contraction_velocity"); '
    'd["muscles"] = [dict({k: m[k] for k in keep}, family="millard2012") for m in d["muscles"]]; '
    'd.pop("provenance", None); arm26_millard = model_from_dict(d)')


def _curvature_s(model_name):
    """The curvature factor S (s) that the fiber solve of ``model_name``'s family uses."""
    import importlib

    return importlib.import_module(f"nmsim.muscle.families.{_FAMILY[model_name]}").FIBER_CURVATURE_S


_RUN = {
    "(21)": 'nmsim.simulate("rengifo2010", criterion=21, duration=5.0)',
    "(27)": 'nmsim.simulate("rengifo2010", criterion=27, duration=5.0)',
    "arm26 forward": ('nmsim.forward("arm26", duration=0.5, q0=[0.0, 1.0], excitation=lambda t: '
                      '0.5 + 0.45 * np.sin(2 * np.pi * 2.0 * t + np.arange(6)))'),
    "arm26 millard2012 forward": (_ARM26_MILLARD + '; nmsim.forward(arm26_millard, duration=0.5, q0=[0.0, 1.0], '
                                  'excitation=lambda t: 0.5 + 0.45 * np.sin(2 * np.pi * 2.0 * t + np.arange(6)))'),
}
_CHILD = r"""
import pickle, sys
import numpy as np
import nmsim
from nmsim.simulation.integrators import fiber, split
rec, rows = [], {}
orig = fiber.fiber_backward_euler
def recording(family, L0, a, lmt, h, p, v_guess):
    out = orig(family, L0, a, lmt, h, p, v_guess)
    k = rows.setdefault(p.tobytes(), len(rows))     # each distinct row once (millard2012's are 3,656 long)
    rec.append((family, L0, a, lmt, h, v_guess, out[0], k))   # [5] unused: the guess given
    return out
split.fiber_backward_euler = recording
exec(sys.argv[1])
with open(sys.argv[2], "wb") as fh:
    pickle.dump((rec, [np.frombuffer(b) for b in rows]), fh)
"""


def record(case: str, path: str) -> None:
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    subprocess.run([sys.executable, "-c", _CHILD, _RUN[case], path], check=True, env=env)


def _solver():
    from numba import njit

    from nmsim.simulation.integrators.fiber import fiber_newton

    @njit
    def replay(fams, L0s, As, lmts, hs, v1, P, row, landing_rtol, predictor, nm):
        """Solve every recorded step again; ``v1[k]``: the fiber velocity of the
        same muscle's previous step (NaN for the first); ``P[row[k]]`` its parameter row."""
        N = L0s.shape[0]
        out, ns = np.empty(N), np.empty(N, np.int64)
        firsts, ks = np.empty(N), np.empty(N)
        for k in range(N):
            vg = v1[k]
            if predictor and k >= nm and not math.isnan(vg) and not math.isnan(v1[k - nm]):
                vg = 2.0 * vg - v1[k - nm]      # the linear predictor of split.velocity_predictor
            out[k], _, ns[k], firsts[k], ks[k] = fiber_newton(fams[k], L0s[k], As[k], lmts[k], hs[k], P[row[k]], vg,
                                                               landing_rtol)
        return out, ns, firsts, ks

    return replay


def main() -> int:
    from nmsim.simulation.integrators.fiber import FIBER_LANDING_RTOL

    import nmsim

    replay = _solver()
    print("| run | warm start | stop rule | evaluations of (10) per solve | 1 / 2 / 3+ evaluations | "
          "median first step (relative) | max relative difference vs converged |")
    print("|---|---|---|---|---|---|---|")
    ratios = {}
    with tempfile.TemporaryDirectory() as tmp:
        for crit in sys.argv[1:] or CASES:        # the cases named on the command line, else all
            model = CASES[crit]
            nm = nmsim.load_model(model.removesuffix("_millard")).n_muscles
            path = os.path.join(tmp, "rec.pkl")
            record(crit, path)
            with open(path, "rb") as fh:
                rec, rows = pickle.load(fh)
            cols = list(zip(*rec))
            fams = np.array(cols[0], dtype=np.int64)
            L0s, As, lmts, hs = (np.array(c, dtype=float) for c in cols[1:5])
            res = np.array(cols[6], dtype=float)
            P, row = np.array(rows, dtype=float), np.array(cols[7], dtype=np.int64)
            v1 = np.full(res.size, np.nan)         # each solve's previous step of the same muscle, 1/s
            v1[nm:] = (res[:-nm] - L0s[:-nm]) / hs[:-nm]
            # the reference: the warm start of nmsim <= 0.2 (the last velocity), the 1e-12 step rule
            ref, *_ = replay(fams, L0s, As, lmts, hs, v1, P, row, 0.0, False, nm)
            for label, pred, rule, tol in (("last velocity", False, "step 1e-12", 0.0),
                                           ("linear predictor", True, "step 1e-12", 0.0),
                                           ("linear predictor", True, "step 1e-12 or landing 1e-14",
                                            FIBER_LANDING_RTOL)):
                out, ns, first, _ = replay(fams, L0s, As, lmts, hs, v1, P, row, tol, pred, nm)
                hist = np.bincount(np.minimum(ns, 3), minlength=4)[1:]
                diff = float(np.max(np.abs(out - ref) / np.abs(ref)))
                rel = first[first > 0] / np.abs(ref[first > 0])
                print(f"| {crit} | {label} | {rule} | {ns.mean():.3f} | {' / '.join(str(int(x)) for x in hist)} | "
                      f"{np.median(rel):.1e} | {diff:.1e} |")
            # the curvature factor: stop after the first step whatever its size, against the converged root
            out, ns, first, k1 = replay(fams, L0s, As, lmts, hs, v1, P, row, math.inf, False, nm)
            big = first > 1e-9 * np.abs(ref)
            err = np.abs(out - ref)[big]
            ratio = err / (k1[big] * first[big] ** 2)
            # where the error is at roundoff (a few eps of L) the ratio measures roundoff / step^2,
            # not the curvature: the bound is read where the error is measurable
            measurable = err > _MEASURABLE * np.abs(ref[big])
            ratios[crit] = (ratio, ratio[measurable])
    print()
    for crit, (r, rm) in ratios.items():
        print(f"{crit}: error of the first Newton landing point / the stop rule's estimate K s^2, over "
              f"{r.size} solves whose first step exceeds 1e-9: median {np.median(r):.3f}, max {r.max():.3f}; "
              f"over the {rm.size} whose error exceeds {_MEASURABLE:g} (relative, above roundoff): max "
              f"{rm.max() if rm.size else float('nan'):.3f} (safe below 1; the family's FIBER_CURVATURE_S = "
              f"{_curvature_s(CASES[crit]):g} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
