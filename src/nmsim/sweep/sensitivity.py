"""Sobol sensitivity of the paper's claims to the values it lost.

A Saltelli sweep (``[sample] method = "saltelli"``) of the spec shipped as
:data:`PAPER_SPEC` (``nmsim sensitivity --print-spec``) runs every sample
point of (ra, rb, rc, Kt, kp, kd, angle reference) with criterion (21) and
with (27). :func:`paper_outcomes` reads, per point, the outcomes the paper's
claims are about:

- ``m3_start``, ``m3_end`` (s): first and last tick of (21)'s windows where m3
  is asked more than its maximal force (NaN when it never is);
- ``m3_overlap``: overlap over union of those windows with the paper's
  [1.3, 2.1] s (0 when there is none) (:func:`nmsim.analysis.summary.window_overlap`);
- ``m3_present``: 1 if m3 leaves its envelope at all in (21);
- ``peak21``, ``peak27`` (deg): peak elbow errors; ``ratio``: peak27 / peak21
  (the paper: well below 1);
- ``out27`` (s): the time (27)'s forces spend outside their envelopes, summed
  over muscles (the paper: 0).

:func:`sobol_indices` gives first-order (S1) and total (ST) indices with
bootstrap confidence intervals (``SALib.analyze.sobol``). An outcome that is
NaN at some points (``m3_start``/``m3_end`` where there is no window) is
analysed over the base samples whose every point is defined, and the number
used is reported.
"""

from __future__ import annotations

import json
import math
import warnings
from importlib import resources

import numpy as np

__all__ = ["OUTCOMES", "PAPER_WINDOW", "binned", "claims", "paper_outcomes", "paper_spec_text", "plot_indices",
           "sobol_indices"]

#: The paper's failure window of m3 under criterion (21), s (Section 5, Fig. 10).
PAPER_WINDOW = (1.3, 2.1)
#: Outcome name -> (label, unit) for tables and the figure.
OUTCOMES = {
    "m3_start": ("(21) m3 window start", "s"),
    "m3_end": ("(21) m3 window end", "s"),
    "m3_overlap": ("(21) m3 window overlap/union with [1.3, 2.1] s", "1"),
    "m3_present": ("(21) m3 over its maximum at all", "1"),
    "peak21": ("(21) peak elbow error", "deg"),
    "peak27": ("(27) peak elbow error", "deg"),
    "ratio": ("(27)/(21) peak elbow error", "1"),
    "out27": ("(27) time out of the envelopes", "s"),
}
_M3 = "m3_elbow_flexor"


def paper_spec_text() -> str:
    """The TOML text of the shipped sensitivity spec (``paper_sensitivity.toml``)."""
    return resources.files("nmsim.sweep").joinpath("paper_sensitivity.toml").read_text(encoding="utf-8")


def _by_criterion(ds, code):
    crit = np.asarray(ds["criterion"].values)
    sel = np.flatnonzero(crit == code)
    points = np.asarray(ds["point"].values)[sel]
    order = np.argsort(points, kind="stable")
    return sel[order], points[order]


def paper_outcomes(ds) -> dict:
    """The outcomes (:data:`OUTCOMES`) per sample point of a sweep store whose
    ``[cross]`` has ``criterion = [21, 27]``: a dict of arrays (n_points,)."""
    from nmsim.analysis.summary import window_overlap

    if "criterion" not in ds.coords or "point" not in ds.coords:
        raise ValueError("the store has no criterion/point coordinates: its spec needs [cross] criterion = [21, 27]")
    i21, p21 = _by_criterion(ds, 21)
    i27, p27 = _by_criterion(ds, 27)
    if i21.size == 0 or i27.size == 0 or not np.array_equal(p21, p27):
        raise ValueError("every sample point must be run with criterion 21 and with 27 ([cross] criterion = [21, 27])")
    muscles = [str(m) for m in ds["muscle"].values]
    joints = [str(j) for j in ds["joint"].values]
    m3 = muscles.index(_M3) if _M3 in muscles else 2
    el = joints.index("elbow") if "elbow" in joints else 1
    win = np.asarray(ds["above_max_windows"].isel(muscle=m3).values)[i21]    # (n, window, 2)
    count = np.asarray(ds["above_max_count"].isel(muscle=m3).values)[i21]
    n = i21.size
    start, end, overlap = np.full(n, np.nan), np.full(n, np.nan), np.zeros(n)
    for k in range(n):
        w = win[k][np.isfinite(win[k, :, 0])]
        if w.size:
            start[k], end[k] = w[0, 0], w[-1, 1]
            ov, union = window_overlap(w.tolist(), PAPER_WINDOW)
            overlap[k] = ov / union if union > 0 else 0.0
    peak = np.degrees(np.asarray(ds["peak_error"].isel(joint=el).values))
    env = np.asarray(ds["envelope_time"].values)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = peak[i27] / peak[i21]
    return {"m3_start": start, "m3_end": end, "m3_overlap": overlap,
            "m3_present": (count > 0).astype(float), "peak21": peak[i21], "peak27": peak[i27],
            "ratio": ratio, "out27": env[i27].sum(axis=1)}


def claims(outcomes: dict) -> dict:
    """Fraction of sample points (all equally likely) where each claim of the
    paper's Section 5 holds in this model."""
    masks = _claim_masks(outcomes)
    out = {k: float(np.mean(v)) for k, v in masks.items()}
    both = masks["(21) m3 window overlap/union with [1.3, 2.1] s >= 0.8"] & masks["(27) peak elbow error < (21)'s"]
    out["both: (21) m3 window overlap/union >= 0.8 and (27) peak < (21)'s"] = float(np.mean(both))
    return out


def _claim_masks(o: dict) -> dict:
    with np.errstate(invalid="ignore"):
        return {
            "(21) m3 over its maximum": o["m3_present"] > 0,
            "(21) m3 window overlap/union with [1.3, 2.1] s >= 0.8": o["m3_overlap"] >= 0.8,
            "(27) every force inside its envelope": o["out27"] == 0,
            "(27) peak elbow error < (21)'s": o["ratio"] < 1,
            "(27) peak elbow error <= 1/3 of (21)'s": o["ratio"] <= 1 / 3,
        }


def binned(ds, outcomes: dict, *, n_bins: int = 6) -> dict:
    """Per sampled numeric parameter, ``n_bins`` equal-width bins of its range:
    the number of points, the median of each outcome and the fraction of points
    where each claim holds; per categorical parameter, the same per value."""
    spec = json.loads(ds.attrs["spec_resolved"])
    i21, _ = _by_criterion(ds, 21)
    masks = _claim_masks(outcomes)
    out = {}
    for p in spec["parameters"]:
        x = np.asarray(ds[p["name"]].values)[i21]
        if x.dtype.kind in "fiu" and p["dist"] != "choices":
            edges = np.linspace(float(np.min(x)), float(np.max(x)), n_bins + 1)
            groups = [(f"{lo:.4g}-{hi:.4g}", (x >= lo) & ((x < hi) | (k == n_bins - 1)))
                      for k, (lo, hi) in enumerate(zip(edges[:-1], edges[1:]))]
        else:
            groups = [(str(v), x == v) for v in sorted(set(x.tolist()), key=str)]
        rows = []
        for label, sel in groups:
            row = {"bin": label, "n": int(sel.sum())}
            for k, y in outcomes.items():
                v = y[sel][np.isfinite(y[sel])]
                row[f"median_{k}"] = float(np.median(v)) if v.size else None
            row["claims"] = {c: float(m[sel].mean()) if sel.any() else None for c, m in masks.items()}
            rows.append(row)
        out[p["name"]] = rows
    return out


def sobol_indices(ds, outcomes: dict, *, num_resamples: int = 200, conf_level: float = 0.95,
                  seed: int = 0) -> dict:
    """First-order and total Sobol indices of each outcome (arrays over sample
    points, in the store's order) to the store's sampled parameters.

    Returns ``{outcome: {"S1": {param: x}, "S1_conf": ..., "ST": ..., "ST_conf": ...,
    "n_base": N used, "n_base_total": N, "mean", "sd", "min", "max"}}``; an outcome
    constant over the points has no indices (``"constant": true``)."""
    from SALib.analyze import sobol as salib_sobol

    spec = json.loads(ds.attrs["spec_resolved"])
    if spec.get("method") != "saltelli":
        raise ValueError(f"Sobol indices need a Saltelli sweep ([sample] method = \"saltelli\"), "
                         f"this store's method is {spec.get('method')!r}")
    names = [p["name"] for p in spec["parameters"]]
    d = len(names)
    step = 2 * d + 2 if spec.get("second_order") else d + 2
    problem = {"num_vars": d, "names": names, "bounds": [[0.0, 1.0]] * d}
    result = {}
    for key, y in outcomes.items():
        y = np.asarray(y, dtype=float)
        if y.size % step:
            raise ValueError(f"outcome {key!r} has {y.size} points, not a multiple of {step} (a Saltelli design)")
        groups = y.reshape(-1, step)
        keep = np.all(np.isfinite(groups), axis=1)
        used = groups[keep]
        entry = {"n_base": int(keep.sum()), "n_base_total": int(groups.shape[0])}
        finite = y[np.isfinite(y)]
        if finite.size:
            entry.update({"mean": float(finite.mean()), "sd": float(finite.std()), "min": float(finite.min()),
                          "max": float(finite.max())})
        if used.shape[0] < 8 or float(np.var(used)) == 0.0:
            entry["constant" if used.size and float(np.var(used)) == 0.0 else "too_few"] = True
            result[key] = entry
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            si = salib_sobol.analyze(problem, used.ravel(), calc_second_order=bool(spec.get("second_order")),
                                     num_resamples=num_resamples, conf_level=conf_level, seed=seed)
        for k in ("S1", "S1_conf", "ST", "ST_conf"):
            entry[k] = {n: float(v) for n, v in zip(names, np.asarray(si[k]))}
        result[key] = entry
    return result


def plot_indices(indices: dict, path, *, title: str = "") -> None:
    """A bar chart of S1 and ST (with their confidence intervals) per outcome."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k for k in OUTCOMES if k in indices]
    ncol = 4
    nrow = math.ceil(len(keys) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.4 * ncol, 2.9 * nrow), sharey=True, squeeze=False)
    for ax, key in zip(axes.ravel(), keys):
        e = indices[key]
        label, unit = OUTCOMES[key]
        ax.set_title(label if unit == "1" else f"{label} ({unit})", fontsize=8.5)
        if "S1" not in e:
            ax.text(0.5, 0.5, "constant" if e.get("constant") else "too few points", ha="center",
                    va="center", transform=ax.transAxes)
            ax.set_xticks([])
            continue
        names = list(e["S1"])
        x = np.arange(len(names))
        ax.bar(x - 0.2, [e["S1"][n] for n in names], 0.4, yerr=[e["S1_conf"][n] for n in names], label="S1",
               color="#4c72b0", capsize=2)
        ax.bar(x + 0.2, [e["ST"][n] for n in names], 0.4, yerr=[e["ST_conf"][n] for n in names], label="ST",
               color="#dd8452", capsize=2)
        ax.set_xticks(x, [n if n != "angle_reference" else "angle ref" for n in names], rotation=45,
                      fontsize=8)
        ax.axhline(0, color="k", lw=0.5)
        if e["n_base"] < e["n_base_total"]:
            ax.text(0.98, 0.95, f"N = {e['n_base']}/{e['n_base_total']}", ha="right", va="top",
                    transform=ax.transAxes, fontsize=7)
    for ax in axes.ravel()[len(keys):]:
        ax.axis("off")
    with_bars = [ax for ax, key in zip(axes.ravel(), keys) if "S1" in indices[key]]
    if with_bars:
        with_bars[0].legend(fontsize=8)
    axes[0, 0].set_ylim(-0.1, 1.1)
    for r in range(nrow):
        axes[r, 0].set_ylabel("Sobol index")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130, format="png")
    plt.close(fig)
