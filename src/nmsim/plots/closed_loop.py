"""Figures 10-13 of Rengifo et al. (2010): closed-loop results.

- Fig. 10/11 (:func:`force_figure`): per muscle, desired force (dotted), actual
  musculotendon force (solid) and the envelope ``ft_min``/``ft_max`` of (12)
  (dashed), normalized by ``fo``; time windows where the desired force leaves
  the envelope are shaded (red above ``ft_max``, blue below ``ft_min``).
- Fig. 12 (:func:`activation_figure`): activations of one or more runs (the
  first dashed red, the second solid black, as in the paper, then others).
- Fig. 13 (:func:`tracking_error_figure`): elbow tracking error ``q_des - q``
  in degrees of one or more runs (the other joints in a small second panel).
- :func:`result_figures`: the three figures of one result or batch member
  (what ``nmsim plot RESULT.nc --out DIR`` writes).

Each function takes result Datasets (layout of :mod:`nmsim.io.dataset`): a run
of :func:`nmsim.simulate`, a batch of :func:`nmsim.simulate_batch` (its runs)
or a list of them; writes one PNG (matplotlib Agg backend, 200 dpi) with
:func:`nmsim.io.safety.atomic_write` (an existing file is replaced only with
``force=True``) and returns its path. The figure-object API is used
throughout, so no pyplot state leaks.

>>> import nmsim, tempfile, pathlib
>>> out = pathlib.Path(tempfile.mkdtemp())
>>> c21 = nmsim.simulate(criterion=21, duration=0.05)
>>> c27 = nmsim.simulate(criterion=27, duration=0.05)
>>> activation_figure([c21, c27], out / "fig12.png").name
'fig12.png'
>>> tracking_error_figure(c27, out / "fig13.png", labels=["criterion (27)"]).name
'fig13.png'
>>> [p.name for p in result_figures(c21, out / "c21")]
['forces.png', 'activations.png', 'tracking_error.png']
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

from nmsim.analysis.summary import batch_member, is_batch, muscle_fo, out_of_envelope_windows  # noqa: E402

__all__ = ["force_figure", "activation_figure", "tracking_error_figure", "result_figures", "muscle_fo",
           "RESULT_FIGURES"]

#: Columns of the muscle grids; rows follow (3 x 2 for six muscles: m1 m2 / m3 m4 / m5 m6).
GRID_COLUMNS = 2
#: Files written by :func:`result_figures`.
RESULT_FIGURES = ("forces.png", "activations.png", "tracking_error.png")
#: Shading of the windows where force_des > force_max (red) and < force_min (blue).
ABOVE_COLOR, BELOW_COLOR, SHADE_ALPHA = "#f4a6a6", "#a6c8f4", 0.45
#: Line styles of the two overlaid runs of Figs. 12-13 (first dashed, second solid).
STYLE_A = {"color": "tab:red", "linestyle": (0, (5, 2.5)), "linewidth": 1.4}
STYLE_B = {"color": "black", "linestyle": "-", "linewidth": 1.2}
#: Styles of further runs (then repeated).
STYLES_MORE = ({"color": "tab:blue", "linestyle": ":", "linewidth": 1.6},
               {"color": "tab:green", "linestyle": "-.", "linewidth": 1.3},
               {"color": "tab:purple", "linestyle": (0, (1, 1.5, 4, 1.5)), "linewidth": 1.3},
               {"color": "tab:orange", "linestyle": "-", "linewidth": 1.0})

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


def _style(k: int, n: int = 2) -> dict:
    """Line style of run ``k`` of ``n``: a single run solid black; else the paper's
    dashed red then solid black, then :data:`STYLES_MORE`."""
    if n == 1:
        return STYLE_B
    return (STYLE_A, STYLE_B, *STYLES_MORE)[k] if k < 2 + len(STYLES_MORE) else STYLES_MORE[(k - 2) % len(STYLES_MORE)]


def _as_runs(runs) -> list:
    """A Dataset (single run or batch) or a sequence of them -> a list of single runs."""
    import xarray as xr

    items = [runs] if isinstance(runs, xr.Dataset) else list(runs)
    out = []
    for ds in items:
        if not isinstance(ds, xr.Dataset):
            raise TypeError(f"runs must be result Datasets (or a list of them), got {type(ds).__name__}")
        out += [batch_member(ds, i) for i in range(ds.sizes["run"])] if is_batch(ds) else [ds]
    if not out:
        raise ValueError("runs is empty: give at least one result")
    return out


def _criterion_label(ds, default: str) -> str:
    """``criterion (27)`` for the paper's numbered criteria, ``criterion
    activation-squared`` for a named one (``attrs["criterion"]`` is the number,
    else the name), ``default`` when the result does not say."""
    crit = str(ds.attrs.get("criterion") or "").strip()
    if not crit:
        return default
    return f"criterion ({crit})" if crit.isdigit() else f"criterion {crit}"


def _default_labels(runs) -> list[str]:
    labels = []
    for ds in runs:
        label = _criterion_label(ds, "run")
        if "batch_run" in ds.attrs:
            label = f"run {ds.attrs['batch_run']}: {label}"
        labels.append(label)
    if len(set(labels)) < len(labels):
        labels = [f"{i}: {lab}" for i, lab in enumerate(labels)]
    return labels


def _check_path(path, labels):
    import xarray as xr

    if isinstance(path, xr.Dataset):
        raise TypeError("path is a Dataset: pass the runs as one list, e.g. activation_figure([a, b], path)")
    if labels is not None and isinstance(labels, str):
        raise TypeError("labels must be a list of strings, one per run")


def _muscle_axes(fig: Figure, n: int):
    cols = GRID_COLUMNS
    rows = max(1, -(-n // cols))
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


def force_figure(ds, path, title=None, *, fo=None, tol_fraction=1e-6, force: bool = False) -> Path:
    """Fig. 10/11: normalized musculotendon forces of one run, one panel per
    muscle (3 x 2, model order): ``force_des/fo`` dotted, ``force/fo`` solid,
    ``force_min/fo`` and ``force_max/fo`` dashed. The windows where
    ``force_des > force_max + tol*fo`` are shaded light red, those where
    ``force_des < force_min - tol*fo`` light blue. ``fo`` (N, per muscle)
    defaults to :func:`muscle_fo` (read from the model text of ``ds``). ``ds``
    is one run (for a batch, pick one with
    :func:`nmsim.analysis.batch_member`)."""
    _check_path(path, None)
    if is_batch(ds):
        raise ValueError(f"force_figure draws one run; the batch has {ds.sizes['run']}: "
                         "pick one with nmsim.analysis.batch_member(ds, i)")
    names = [str(m) for m in ds["muscle"].values]
    fo = muscle_fo(ds) if fo is None else np.broadcast_to(np.asarray(fo, dtype=float), (len(names),))
    t = _time(ds)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    windows = out_of_envelope_windows(ds, fo=fo, tol_fraction=tol_fraction)
    get = lambda var, j: np.asarray(ds[var].isel(muscle=j).values, dtype=float) / fo[j]  # noqa: E731
    shaded = set()
    with rc_context(_RC):
        fig = Figure(figsize=(8.6, 2.8 * max(1, -(-len(names) // GRID_COLUMNS))), layout="constrained")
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
        return save_figure(fig, path, force=force)


def activation_figure(runs, path, labels=None, *, title=None, force: bool = False) -> Path:
    """Fig. 12: activations ``a1..an`` of one or more runs versus time, one panel
    per muscle (model order, two columns), y from 0 to 1. ``runs``: a result,
    a batch (each of its runs) or a list of them, all with the same muscles;
    the first is drawn dashed red and the second solid black, as in the paper.
    ``labels`` (one per run) default to the runs' criteria."""
    _check_path(path, labels)
    runs = _as_runs(runs)
    labels = _default_labels(runs) if labels is None else [str(lab) for lab in labels]
    if len(labels) != len(runs):
        raise ValueError(f"labels has {len(labels)} entries for {len(runs)} runs")
    names = [str(m) for m in runs[0]["muscle"].values]
    for ds in runs[1:]:
        if [str(m) for m in ds["muscle"].values] != names:
            raise ValueError("the results have different muscles")
    with rc_context(_RC):
        fig = Figure(figsize=(8.6, 2.55 * max(1, -(-len(names) // GRID_COLUMNS))), layout="constrained")
        panels, axes = _muscle_axes(fig, len(names))
        for j, ax in enumerate(panels):
            for k, ds in enumerate(runs):
                style = _style(k, len(runs))
                ax.plot(_time(ds), ds["activation"].isel(muscle=j).values, clip_on=False, **style)
                _mark_stop(ax, ds, style)
            ax.set_title(_panel_title(j, names[j]), loc="left")
            ax.set_ylabel(rf"$a_{{{j + 1}}}$")
            ax.set_ylim(0.0, 1.0)
            ax.set_yticks([0.0, 0.5, 1.0])
            ax.set_xlim(0.0, _t_end(*runs))
        _label_time(axes)
        handles = [Line2D([], [], label=lab, **_style(k, len(runs))) for k, lab in enumerate(labels)]
        fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 4), frameon=False,
                   handlelength=2.4, columnspacing=1.6)
        if title:
            fig.suptitle(title)
        return save_figure(fig, path, force=force)


def _joint(ds, name: str, fallback: int) -> int:
    joints = [str(j) for j in ds["joint"].values]
    return joints.index(name) if name in joints else fallback


def _error_shown(ds, name: str, fallback: int) -> tuple[np.ndarray, str]:
    """``q_des - q`` of joint ``name`` as plotted, and its unit: degrees for a rotation, mm
    for a translation (the ``units`` coordinate)."""
    from nmsim.io.dataset import coordinate_units_of

    k = _joint(ds, name, fallback)
    err = np.asarray((ds["q_des"] - ds["q"]).isel(joint=k).values, dtype=float)
    return (1e3 * err, "mm") if coordinate_units_of(ds)[k] == "m" else (np.degrees(err), "deg")


def tracking_error_figure(runs, path, labels=None, *, shoulder=True, title=None,
                          force: bool = False) -> Path:
    """Fig. 13: elbow tracking error ``q_des - q`` (degrees; mm for a translation) of one or more runs
    versus time (the joint named ``"elbow"``, else the last joint); with
    ``shoulder=True`` a small second panel shows the other joint(s). ``runs``
    and ``labels`` as in :func:`activation_figure`."""
    _check_path(path, labels)
    runs = _as_runs(runs)
    labels = _default_labels(runs) if labels is None else [str(lab) for lab in labels]
    if len(labels) != len(runs):
        raise ValueError(f"labels has {len(labels)} entries for {len(runs)} runs")
    joints = [str(j) for j in runs[0]["joint"].values]
    main = _joint(runs[0], "elbow", len(joints) - 1)
    others = [k for k in range(len(joints)) if k != main] if shoulder else []
    with rc_context(_RC):
        if others:
            fig = Figure(figsize=(7.2, 4.2 + 1.4 * len(others)), layout="constrained")
            axs = fig.subplots(1 + len(others), 1, sharex=True,
                               gridspec_kw={"height_ratios": [2.6] + [1.0] * len(others)})
            rows = [(axs[0], joints[main], main)] + [(axs[i + 1], joints[k], k) for i, k in enumerate(others)]
        else:
            fig = Figure(figsize=(7.2, 4.2), layout="constrained")
            rows = [(fig.subplots(), joints[main], main)]
        ax = rows[0][0]
        for a, joint, idx in rows:
            a.axhline(0.0, color="0.6", lw=0.8)
            lim = 0.0
            for k, ds in enumerate(runs):
                style = _style(k, len(runs))
                err, unit = _error_shown(ds, joint, idx)
                a.plot(_time(ds), err, **style)
                _mark_stop(a, ds, style)
                if np.isfinite(err).any():
                    lim = max(lim, float(np.nanmax(np.abs(err))))
            a.set_ylabel(f"{joint} error ({unit})" if a is ax else f"{joint} ({unit})")
            a.set_xlim(0.0, _t_end(*runs))
            if np.isfinite(lim) and lim > 0:
                a.set_ylim(-1.1 * lim, 1.1 * lim)
        if not title:
            ax.set_title(rf"{joints[main]} position tracking error $q_{{d{main + 1}}} - q_{main + 1}$", loc="left")
        rows[-1][0].set_xlabel("time (s)")
        handles = [Line2D([], [], label=lab, **_style(k, len(runs))) for k, lab in enumerate(labels)]
        ax.legend(handles=handles, loc="best", frameon=False)
        if title:
            fig.suptitle(title)
        return save_figure(fig, path, force=force)


def result_figures(ds, out_dir, *, run=None, force: bool = False) -> list[Path]:
    """The figures of one result, written into ``out_dir`` (created if missing)
    as :data:`RESULT_FIGURES`: forces against their envelope
    (:func:`force_figure`), activations (:func:`activation_figure`) and
    tracking errors (:func:`tracking_error_figure`). For a batch, ``run`` (an
    index) picks the member. Every target is checked before the first figure is
    drawn. A model without muscles (actuators only) has no forces or activations to
    draw: only the tracking errors are. Returns the paths written."""
    from nmsim.io.safety import check_output_folder, check_output_target

    if is_batch(ds):
        if run is None:
            raise ValueError(f"the result is a batch of {ds.sizes['run']} runs; choose one with run=0..{ds.sizes['run'] - 1}")
        ds = batch_member(ds, run)
    elif run is not None:
        raise ValueError("run applies to a batch only; this result is a single run")
    out = check_output_folder(out_dir)
    paths = [out / name for name in RESULT_FIGURES]
    for p in paths:
        check_output_target(p, force=force)
    what = _criterion_label(ds, "result")
    if "batch_run" in ds.attrs:
        what = f"run {ds.attrs['batch_run']}, {what}"
    if ds.sizes.get("muscle", 0) == 0:
        tracking_error_figure(ds, paths[2], labels=[what], force=force)
        return [paths[2]]
    force_figure(ds, paths[0], f"forces and their envelope (12), {what}", force=force)
    activation_figure(ds, paths[1], labels=[what], title=f"activations, {what}", force=force)
    tracking_error_figure(ds, paths[2], labels=[what], force=force)
    return paths
