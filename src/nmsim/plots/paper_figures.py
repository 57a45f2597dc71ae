"""Figures 3, 5 and 6 of Rengifo et al. (2010): the muscle curves and the force envelope.

- Fig. 3: active force-length ``fl`` (4) and force-velocity ``fv`` (5) relations.
- Fig. 5: minimal normalized tendon force ``ft_min/fo`` of (12), ``a = a_min = 1e-6``.
- Fig. 6: maximal normalized tendon force ``ft_max/fo`` of (12), ``a = 1``.

Each function writes one PNG (matplotlib Agg backend, 200 dpi) and returns its
path; an existing file is replaced only with ``force=True``. The figure-object
API is used throughout, so no pyplot state leaks.

>>> import tempfile, pathlib
>>> out = pathlib.Path(tempfile.mkdtemp())
>>> figure3(out / "fig3.png").name
'fig3.png'
>>> figure3(out / "fig3.png")
Traceback (most recent call last):
...
nmsim.errors.OutputExistsError: .../fig3.png exists; pass force=True to overwrite it
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib import cm  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from nmsim.plots.style import DPI, FONT_SIZE, save_figure  # noqa: E402,F401

__all__ = ["figure3", "figure5", "figure6", "write_paper_figures", "FIGURE_FILES"]

#: Grid of Figs. 5-6: lbar in [0.5, 1.5], vbar in [-1, 0.5], 61 x 61 points (paper's axes).
LBAR_RANGE, VBAR_RANGE, N_GRID = (0.5, 1.5), (-1.0, 0.5), 61
#: View of the surfaces (deg), close to the paper's: vbar axis on the left, lbar on the right.
ELEV, AZIM = 28.0, -50.0
#: Output file names of :func:`write_paper_figures`.
FIGURE_FILES = ("fig3_force_length_velocity.png", "fig5_ft_min.png", "fig6_ft_max.png")

_CITE = "Rengifo et al. (2010)"
_LBAR_LABEL = r"normalized fiber length $l_m/l_o$ (-)"
_VBAR_LABEL = r"normalized fiber velocity $\dot l_m/l_o$ (1/s)"
_RC = {
    "font.size": FONT_SIZE,
    "axes.titlesize": FONT_SIZE + 1,
    "axes.labelsize": FONT_SIZE,
    "xtick.labelsize": FONT_SIZE - 1,
    "ytick.labelsize": FONT_SIZE - 1,
    "legend.fontsize": FONT_SIZE - 1,
    "mathtext.fontset": "dejavusans",
}


def figure3(path, *, force: bool = False) -> Path:
    """Fig. 3: ``fl`` (4) over ``lbar in [0.25, 1.75]`` and ``fv`` (5) over
    ``vbar in [-1, 1]`` 1/s, with v_min, v_max and fv_max marked. Returns the path."""
    from nmsim.muscle.curves import FV_MAX, FV_MIN, V_MAX, V_MIN, fl, fv

    with matplotlib.rc_context(_RC):
        fig = Figure(figsize=(9.0, 3.8), layout="constrained")
        ax_l, ax_v = fig.subplots(1, 2)

        lbar = np.linspace(0.25, 1.75, 601)
        ax_l.plot(lbar, fl(lbar), color="C0", lw=2.0)
        ax_l.axvline(1.0, color="0.5", lw=0.8, ls="--")
        ax_l.axhline(float(fl(1.0)), color="0.5", lw=0.8, ls="--")
        ax_l.text(1.02, float(fl(1.0)) + 0.025, rf"$f_l(1) = {float(fl(1.0)):.5f}$",
                  va="bottom", fontsize=FONT_SIZE - 1)
        ax_l.set(xlim=(0.25, 1.75), ylim=(0.0, 1.12), xlabel=_LBAR_LABEL,
                 ylabel=r"$f_l$ (-)", title="(a) force-length, eq. (4)")
        ax_l.set_xticks([0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75])
        ax_l.grid(alpha=0.3)

        vbar = np.linspace(-1.0, 1.0, 801)
        ax_v.plot(vbar, fv(vbar), color="C1", lw=2.0)
        ax_v.axvline(V_MIN, color="0.4", lw=0.8, ls="--")
        ax_v.axvline(V_MAX, color="0.4", lw=0.8, ls="--")
        ax_v.axhline(FV_MAX, color="0.4", lw=0.8, ls="--")
        ax_v.axhline(1.0, color="0.7", lw=0.6, ls=":")
        ax_v.axvline(0.0, color="0.7", lw=0.6, ls=":")
        ax_v.text(V_MIN + 0.03, 1.05, rf"$\dot l_{{\min}}/l_o = {V_MIN:g}$" "\n"
                  rf"$f_{{v,\min}} = {FV_MIN:.5f}$", va="bottom", fontsize=FONT_SIZE - 1)
        ax_v.text(V_MAX + 0.03, 0.35, rf"$\dot l_{{\max}}/l_o = {V_MAX:.4f}$",
                  va="bottom", fontsize=FONT_SIZE - 1)
        ax_v.text(0.97, FV_MAX + 0.04, rf"$f_{{v,\max}} = {FV_MAX:g}$", ha="right",
                  va="bottom", transform=ax_v.get_yaxis_transform(), fontsize=FONT_SIZE - 1)
        ax_v.set(xlim=(-1.05, 1.0), ylim=(0.0, 2.05), xlabel=_VBAR_LABEL,
                 ylabel=r"$f_v$ (-)", title="(b) force-velocity, eq. (5)")
        ax_v.set_yticks([0.0, 0.5, 1.0, 1.5, 1.8, 2.0])
        ax_v.grid(alpha=0.3)

        fig.suptitle(f"{_CITE}, Fig. 3: active force-length and force-velocity relations")
        return save_figure(fig, path, force=force)


def _envelope_surface(path, which: str, force: bool) -> Path:
    from nmsim.muscle.envelope import force_envelope

    lbar = np.linspace(*LBAR_RANGE, N_GRID)
    vbar = np.linspace(*VBAR_RANGE, N_GRID)
    L, V = np.meshgrid(lbar, vbar)
    ft_min, ft_max = force_envelope(L, V)          # fo = 1: normalized
    if which == "min":
        Z, zlabel = ft_min, r"$f_{t,\min}/f_o$ (-)"
        title = f"{_CITE}, Fig. 5: minimal force ft_min/fo"
        label = r"activation $a = a_{\min} = 10^{-6}$"
    else:
        Z, zlabel = ft_max, r"$f_{t,\max}/f_o$ (-)"
        title = f"{_CITE}, Fig. 6: maximal force ft_max/fo"
        label = r"activation $a = a_{\max} = 1$"

    with matplotlib.rc_context(_RC):
        fig = Figure(figsize=(7.4, 6.0))
        ax = fig.add_axes((0.0, 0.04, 0.82, 0.86), projection="3d")
        surf = ax.plot_surface(V, L, Z, cmap=cm.viridis, rstride=1, cstride=1,
                               linewidth=0.15, edgecolor=(0, 0, 0, 0.15),
                               antialiased=True, vmin=0.0, vmax=2.5)
        ax.set_xlabel(_VBAR_LABEL, labelpad=10)
        ax.set_ylabel(_LBAR_LABEL, labelpad=10)
        ax.set_zlabel(zlabel, labelpad=8)
        ax.set_xlim(*VBAR_RANGE)
        ax.set_ylim(*LBAR_RANGE)
        ax.set_zlim(0.0, 2.5)
        ax.set_xticks([-1.0, -0.5, 0.0, 0.5])
        ax.set_yticks([0.6, 0.8, 1.0, 1.2, 1.4])
        ax.set_zticks([0.0, 0.5, 1.0, 1.5, 2.0, 2.5])
        # Paper's view: vbar axis running along the left edge, lbar along the right.
        ax.view_init(elev=ELEV, azim=AZIM)
        ax.set_box_aspect(None, zoom=0.84)
        cax = fig.add_axes((0.84, 0.18, 0.03, 0.6))
        cb = fig.colorbar(surf, cax=cax)
        cb.set_label(zlabel)
        fig.text(0.46, 0.94, title, ha="center", va="center", fontsize=FONT_SIZE + 1)
        fig.text(0.46, 0.90, label + ", eq. (12)", ha="center", va="center",
                 fontsize=FONT_SIZE - 1, color="0.25")
        return save_figure(fig, path, force=force)


def figure5(path, *, force: bool = False) -> Path:
    """Fig. 5: surface of ``ft_min/fo`` (12) with ``a = A_MIN = 1e-6`` over
    ``lbar in [0.5, 1.5]``, ``vbar in [-1, 0.5]`` 1/s (61 x 61 grid). Returns the path."""
    return _envelope_surface(path, "min", force)


def figure6(path, *, force: bool = False) -> Path:
    """Fig. 6: surface of ``ft_max/fo`` (12) with ``a = 1`` on the grid of
    :func:`figure5`. Returns the path."""
    return _envelope_surface(path, "max", force)


def write_paper_figures(out_dir, *, force: bool = False) -> list[Path]:
    """Write Figs. 3, 5 and 6 into ``out_dir`` (created if missing) as
    :data:`FIGURE_FILES`; returns the three paths in that order. Every target
    is checked before the first figure is drawn: an existing one raises
    ``FileExistsError`` unless ``force=True``."""
    from nmsim.io.safety import check_output_folder, check_output_target

    out = check_output_folder(out_dir)
    for name in FIGURE_FILES:
        check_output_target(out / name, force=force)
    return [f(out / name, force=force) for f, name in zip((figure3, figure5, figure6), FIGURE_FILES)]
