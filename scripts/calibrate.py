"""Calibration sweeps of the open choices of the spec's section 6.

Runs the paper's scenario (tm = 3 s, 0-5 s) with criteria (21) and (27) over
one-at-a-time variations of each open choice around the built-in values, and
a kp x kd grid, and writes ``docs/reproduction_sweeps.json`` plus figures under
``docs/figures/``. Takes about two minutes on two cores:

    python scripts/calibrate.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import nmsim  # noqa: E402
from nmsim.analysis.summary import summarize, window_overlap  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "docs"
PAPER_WINDOW = (1.3, 2.1)


def acceptance(ds21, ds27, flexor_index=2):
    """The acceptance quantities of issue 3 from the (21) and (27) results."""
    s21, s27 = summarize(ds21), summarize(ds27)
    flexor = str(ds21.muscle.values[flexor_index])
    w = s21["envelope_windows"][flexor]["above_max"]
    ov, un = window_overlap(w, PAPER_WINDOW) if w else (0.0, PAPER_WINDOW[1] - PAPER_WINDOW[0])
    t = ds21.time.values
    a3 = ds21.activation.values[:, flexor_index]
    inside = np.zeros(t.shape, dtype=bool)
    for a, b in w:
        inside |= (t >= a - 1e-9) & (t <= b + 1e-9)
    r = {
        "c21_peak_elbow_deg": s21["peak_elbow_error_deg"],
        "c27_peak_elbow_deg": s27["peak_elbow_error_deg"],
        "c21_m3_windows": w,
        "c21_m3_overlap_over_union": ov / un if un > 0 else 0.0,
        "c21_m3_max_activation_in_window": float(a3[inside].max()) if inside.any() else 0.0,
        "c21_other_muscles_over_max": sorted(k for k, v in s21["envelope_windows"].items()
                                              if v["above_max"] and k != flexor),
        "c21_saturated_s": s21["saturated_time_s"],
        "c27_out_of_envelope_windows": sum(len(v["above_max"]) + len(v["below_min"])
                                           for v in s27["envelope_windows"].values()),
        "c27_saturated_after_0p2_s": s27["saturated_time_after_0.2s_s"],
        "c21_status": s21["run_status"], "c27_status": s27["run_status"],
    }
    r["ratio_c27_c21"] = r["c27_peak_elbow_deg"] / r["c21_peak_elbow_deg"]
    r["checks"] = {
        "c21_window": r["c21_m3_overlap_over_union"] >= 0.5,
        "c21_m3_saturates_in_window": r["c21_m3_max_activation_in_window"] >= 0.99,
        "c21_peak_3_10": 3.0 <= r["c21_peak_elbow_deg"] <= 10.0,
        "c27_inside_envelope": r["c27_out_of_envelope_windows"] == 0,
        "c27_no_saturation": r["c27_saturated_after_0p2_s"] == 0.0,
        "c27_third_of_c21": r["ratio_c27_c21"] <= 1 / 3,
    }
    return r


def evaluate(model, **options):
    """Run (21) with alpha = 1/3 and (27), tm = 3 s over 0-5 s; acceptance quantities."""
    ds21 = nmsim.simulate(model, criterion=21, alpha=1 / 3, tm=3.0, duration=5.0, **options)
    ds27 = nmsim.simulate(model, criterion=27, tm=3.0, duration=5.0, **options)
    return acceptance(ds21, ds27)


def main(quick=False):
    base = nmsim.load_model("rengifo2010")
    R = np.array(base.moment_arms)
    ra, rb, rc = R[0, 0], R[0, 4], R[1, 4]

    def arms(ra_, rb_, rc_):
        return [[ra_, -ra_, 0, 0, rb_, -rb_], [0, 0, ra_, -ra_, rc_, -rc_]]

    variants = {"built-in": (base, {})}
    for v in (0.02, 0.03, 0.035):
        variants[f"ra={v}"] = (base.replace(moment_arms=arms(v, rb, rc)), {})
    for v in (0.015, 0.025):
        variants[f"rb={v}"] = (base.replace(moment_arms=arms(ra, v, rc)), {})
    for v in (0.025, 0.035):
        variants[f"rc={v}"] = (base.replace(moment_arms=arms(ra, rb, v)), {})
    variants["Kt=1/0.033"] = (base.replace(Kt=1 / 0.033), {})
    variants["horizontal"] = (base.replace(angle_reference="horizontal"), {})
    variants["inner=paper"] = (base, {"inner_loop": "paper"})
    variants["inner=paper, kp=100, kd=20"] = (base, {"inner_loop": "paper", "kp": 100.0, "kd": 20.0})
    variants["kf=30 (not the paper's)"] = (base, {"kf": 30.0})
    results = {}
    for name, (model, opts) in variants.items():
        results[name] = evaluate(model, **opts)
        print(f"{name:28s} c21 {results[name]['c21_peak_elbow_deg']:6.2f} deg  c27 {results[name]['c27_peak_elbow_deg']:6.2f} deg "
              f" m3 overlap {results[name]['c21_m3_overlap_over_union']:.2f}  checks {sum(results[name]['checks'].values())}/6",
              flush=True)
    kps = [100.0, 200.0, 400.0, 800.0, 1600.0] if not quick else [200.0, 800.0]
    kds = [20.0, 40.0, 80.0, 160.0] if not quick else [40.0, 80.0]
    grid = {}
    for kp in kps:
        for kd in kds:
            grid[f"{kp:g},{kd:g}"] = evaluate(base, kp=kp, kd=kd)
            g = grid[f"{kp:g},{kd:g}"]
            print(f"kp={kp:6g} kd={kd:5g}  c21 {g['c21_peak_elbow_deg']:6.2f}  c27 {g['c27_peak_elbow_deg']:6.2f}  "
                  f"ratio {g['ratio_c27_c21']:.2f}  m3 overlap {g['c21_m3_overlap_over_union']:.2f}", flush=True)
    OUT.mkdir(exist_ok=True)
    (OUT / "figures").mkdir(exist_ok=True)
    (OUT / "reproduction_sweeps.json").write_text(json.dumps({"variants": results, "gain_grid": grid}, indent=1, default=float))
    # figure: gain grid
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
    for ax, key, title in zip(axes, ("c21_peak_elbow_deg", "ratio_c27_c21", "c21_m3_overlap_over_union"),
                              ("peak |elbow error|, criterion (21) (deg)", "peak error ratio (27)/(21)",
                               "m3 window overlap / union with [1.3, 2.1] s")):
        M = np.array([[grid[f"{kp:g},{kd:g}"][key] for kd in kds] for kp in kps])
        im = ax.imshow(M, origin="lower", cmap="viridis", aspect="auto")
        ax.set_xticks(range(len(kds)), [f"{k:g}" for k in kds])
        ax.set_yticks(range(len(kps)), [f"{k:g}" for k in kps])
        ax.set_xlabel("kd (1/s)")
        ax.set_ylabel("kp (1/s$^2$)")
        ax.set_title(title, fontsize=10)
        for i in range(len(kps)):
            for j in range(len(kds)):
                ax.text(j, i, f"{M[i, j]:.2f}", ha="center", va="center", color="w", fontsize=8)
        fig.colorbar(im, ax=ax)
    fig.savefig(OUT / "figures" / "sweep_gains.png", dpi=150)
    plt.close(fig)
    return results, grid


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
