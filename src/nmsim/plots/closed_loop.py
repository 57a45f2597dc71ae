"""Figures 10-13 of Rengifo et al. (2010): closed-loop results.

- Fig. 10/11 (:func:`force_figure`): per muscle, desired force (dotted), actual
  musculotendon force (solid) and the envelope ``ft_min``/``ft_max`` of (12)
  (dashed), normalized by ``fo``; time windows where the desired force leaves
  the envelope are shaded (red above ``ft_max``, blue below ``ft_min``).
- Fig. 12 (:func:`activation_figure`): activations of two runs, dashed / solid.
- Fig. 13 (:func:`tracking_error_figure`): elbow tracking error ``q_des - q``
  in degrees of two runs, dashed / solid (shoulder in a small second panel).

Each function takes result Datasets (layout of :mod:`nmsim.io.dataset`),
writes one PNG (matplotlib Agg backend, 200 dpi) and returns its path. The
figure-object API is used throughout, so no pyplot state leaks.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib import rc_context  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from nmsim.plots.style import DPI, FONT_SIZE, save_figure  # noqa: E402,F401
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from nmsim.analysis.summary import muscle_fo, out_of_envelope_windows  # noqa: E402

__all__ = ["force_figure", "activation_figure", "tracking_error_figure", "muscle_fo"]

#: Panels of the 3 x 2 muscle grids, in model order row by row (m1 m2 / m3 m4 / m5 m6).
GRID = (3, 2)
#: Shading of the windows where force_des > force_max (red) and < force_min (blue).
ABOVE_COLOR, BELOW_COLOR, SHADE_ALPHA = "#f4a6a6", "#a6c8f4", 0.45
#: Line styles of the two overlaid runs of Figs. 12-13 (first dashed, second solid).
STYLE_A = {"color": "tab:red", "linestyle": (0, (5, 2.5)), "linewidth": 1.4}
STYLE_B = {"color": "black", "linestyle": "-", "linewidth": 1.2}

_RC = {
    "font.size": FONT_SIZE,
    "axes.titlesize": FONT_SIZE,
    "axes.labelsize": FONT_SIZE,
    "xtick.labelsize": FONT_SIZE - 1,
    "ytick.labelsize": FONT_SIZE - 1,
    "legend.fontsize": FONT_SIZE - 1,
    "figure.titlesize": FONT_SIZE + 1,
    "mathtext.fontset": "dejavusans",
    "axes.grid": True,
    "grid.color": "0.88",
    "grid.linewidth": 0.6,
    "axes.spines.top": False,
    "axes.spines.right": False,
}


def _time(ds) -> np.ndarray:
    return np.asarray(ds["time"].values, dtype=float)


def _t_end(*dss) -> float:
    """Right end of the time axis: the planned duration (so a run that stopped
    early shows where), else the last tick."""
    ends = []
    for ds in dss:
        try:
            ends.append(float(json.loads(ds.attrs["settings"])["duration_s"]))
        except (KeyError, TypeError, ValueError):
            ends.append(float(_time(ds)[-1]))
    return max(ends)


def _mark_stop(ax, ds, style=None) -> None:
    """A vertical line at the last tick of a run that stopped early."""
    if str(ds.attrs.get("run_status", "completed")).startswith("stopped"):
        kw = {"color": "0.3", "linewidth": 0.9, "linestyle": "-."}
        if style:
            kw["color"] = style["color"]
        ax.axvline(_time(ds)[-1], **kw)


def _muscle_axes(fig: Figure, n: int):
    rows, cols = GRID
    if n > rows * cols:
        raise ValueError(f"the figure has {rows * cols} panels, the result has {n} muscles")
    axes = fig.subplots(rows, cols, sharex=True, squeeze=False)
    for k, ax in enumerate(axes.flat):
        if k >= n:
            ax.set_visible(False)
    return list(axes.flat)[:n], axes


def _label_time(axes) -> None:
    for ax in axes[-1, :]:
        ax.set_xlabel("time (s)")
        ax.tick_params(labelbottom=True)


def _panel_title(j: int, name: str) -> str:
    """``m3 elbow flexor`` from ``m3_elbow_flexor``; ``m3: NAME`` otherwise."""
    name = str(name).replace("_", " ")
    tag = f"m{j + 1}"
    return name if name.split(" ")[0] == tag else f"{tag}: {name}"


def force_figure(ds, path, title=None, *, fo=None, tol_fraction=1e-6) -> Path:
    """Fig. 10/11: normalized musculotendon forces of one run, one panel per
    muscle (3 x 2, model order): ``force_des/fo`` dotted, ``force/fo`` solid,
    ``force_min/fo`` and ``force_max/fo`` dashed. The windows where
    ``force_des > force_max + tol*fo`` are shaded light red, those where
    ``force_des < force_min - tol*fo`` light blue. ``fo`` (N, per muscle)
    defaults to :func:`muscle_fo` (read from the model text of ``ds``)."""
    names = [str(m) for m in ds["muscle"].values]
    fo = muscle_fo(ds) if fo is None else np.broadcast_to(np.asarray(fo, dtype=float), (len(names),))
    t = _time(ds)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    windows = out_of_envelope_windows(ds, fo=fo, tol_fraction=tol_fraction)
    get = lambda var, j: np.asarray(ds[var].isel(muscle=j).values, dtype=float) / fo[j]  # noqa: E731
    shaded = set()
    with rc_context(_RC):
        fig = Figure(figsize=(8.6, 8.4), layout="constrained")
        panels, axes = _muscle_axes(fig, len(names))
        for j, ax in enumerate(panels):
            for key, color in (("above_max", ABOVE_COLOR), ("below_min", BELOW_COLOR)):
                for a, b in windows[names[j]][key]:
                    ax.axvspan(a - dt / 2, b + dt / 2, color=color, alpha=SHADE_ALPHA, lw=0, zorder=0)
                    shaded.add(key)
            ax.plot(t, get("force_min", j), color="0.45", ls="--", lw=1.0)
            ax.plot(t, get("force_max", j), color="0.45", ls="--", lw=1.0)
            ax.plot(t, get("force", j), color="black", ls="-", lw=1.3)
            ax.plot(t, get("force_des", j), color="tab:blue", ls=":", lw=1.8)
            _mark_stop(ax, ds)
            ax.set_title(_panel_title(j, names[j]), loc="left")
            ax.set_ylabel(rf"$f_{{mt{j + 1}}}/f_{{o{j + 1}}}$")
            ax.set_ylim(bottom=0.0)
            ax.set_xlim(0.0, _t_end(ds))
        _label_time(axes)
        handles = [Line2D([], [], color="tab:blue", ls=":", lw=1.8, label="desired force"),
                   Line2D([], [], color="black", ls="-", lw=1.3, label="musculotendon force"),
                   Line2D([], [], color="0.45", ls="--", lw=1.0, label="min / max achievable (12)")]
        if "above_max" in shaded:
            handles.append(Patch(color=ABOVE_COLOR, alpha=SHADE_ALPHA + 0.2, label="desired > max"))
        if "below_min" in shaded:
            handles.append(Patch(color=BELOW_COLOR, alpha=SHADE_ALPHA + 0.2, label="desired < min"))
        fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), frameon=False,
                   handlelength=2.4, columnspacing=1.2)
        if title:
            fig.suptitle(title)
        return save_figure(fig, path)


def activation_figure(ds_a, ds_b, path, labels=("criterion (21)", "criterion (27)"),
                      title=None) -> Path:
    """Fig. 12: activations ``a1..a6`` of two runs versus time, 3 x 2 panels
    (model order), ``ds_a`` dashed and ``ds_b`` solid, y from 0 to 1."""
    names = [str(m) for m in ds_b["muscle"].values]
    if [str(m) for m in ds_a["muscle"].values] != names:
        raise ValueError("the two results have different muscles")
    with rc_context(_RC):
        fig = Figure(figsize=(8.6, 7.6), layout="constrained")
        panels, axes = _muscle_axes(fig, len(names))
        for j, ax in enumerate(panels):
            for ds, style in ((ds_a, STYLE_A), (ds_b, STYLE_B)):
                ax.plot(_time(ds), ds["activation"].isel(muscle=j).values, clip_on=False, **style)
                _mark_stop(ax, ds, style)
            ax.set_title(_panel_title(j, names[j]), loc="left")
            ax.set_ylabel(rf"$a_{{{j + 1}}}$")
            ax.set_ylim(0.0, 1.0)
            ax.set_yticks([0.0, 0.5, 1.0])
            ax.set_xlim(0.0, _t_end(ds_a, ds_b))
        _label_time(axes)
        handles = [Line2D([], [], label=labels[0], **STYLE_A), Line2D([], [], label=labels[1], **STYLE_B)]
        fig.legend(handles=handles, loc="outside lower center", ncol=2, frameon=False,
                   handlelength=2.4, columnspacing=1.6)
        if title:
            fig.suptitle(title)
        return save_figure(fig, path)


def _joint(ds, name: str, fallback: int) -> int:
    joints = [str(j) for j in ds["joint"].values]
    return joints.index(name) if name in joints else fallback


def _error_deg(ds, name: str, fallback: int) -> np.ndarray:
    k = _joint(ds, name, fallback)
    return np.degrees(np.asarray((ds["q_des"] - ds["q"]).isel(joint=k).values, dtype=float))


def tracking_error_figure(ds_a, ds_b, path, labels=("criterion (21)", "criterion (27)"), *,
                          shoulder=True, title=None) -> Path:
    """Fig. 13: elbow tracking error ``q_des - q`` (degrees) of two runs versus
    time, ``ds_a`` dashed and ``ds_b`` solid; with ``shoulder=True`` a small
    second panel shows the shoulder error."""
    with rc_context(_RC):
        if shoulder:
            fig = Figure(figsize=(7.2, 5.6), layout="constrained")
            ax, ax2 = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [2.6, 1.0]})
            rows = ((ax, "elbow", 1), (ax2, "shoulder", 0))
        else:
            fig = Figure(figsize=(7.2, 4.2), layout="constrained")
            ax = fig.subplots()
            rows = ((ax, "elbow", 1),)
        for a, joint, idx in rows:
            a.axhline(0.0, color="0.6", lw=0.8)
            for ds, style in ((ds_a, STYLE_A), (ds_b, STYLE_B)):
                a.plot(_time(ds), _error_deg(ds, joint, idx), **style)
                _mark_stop(a, ds, style)
            a.set_ylabel(f"{joint} error (deg)" if joint == "elbow" else f"{joint} (deg)")
            a.set_xlim(0.0, _t_end(ds_a, ds_b))
            lim = max(float(np.nanmax(np.abs(_error_deg(ds, joint, idx)))) for ds in (ds_a, ds_b))
            if np.isfinite(lim) and lim > 0:
                a.set_ylim(-1.1 * lim, 1.1 * lim)
        if not title:
            ax.set_title(r"elbow position tracking error $q_{d2} - q_2$", loc="left")
        rows[-1][0].set_xlabel("time (s)")
        handles = [Line2D([], [], label=labels[0], **STYLE_A), Line2D([], [], label=labels[1], **STYLE_B)]
        ax.legend(handles=handles, loc="best", frameon=False)
        if title:
            fig.suptitle(title)
        return save_figure(fig, path)
