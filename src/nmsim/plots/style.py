"""House style shared by every nmsim figure: resolution, font size, saving."""

from __future__ import annotations

from pathlib import Path

from matplotlib.figure import Figure

from nmsim.io.safety import atomic_write

#: Resolution of every PNG (dots per inch).
DPI = 200
#: Base font size, pt.
FONT_SIZE = 11


def save_figure(fig: Figure, path, *, force: bool = False) -> Path:
    """Write ``fig`` as a PNG at :data:`DPI` with
    :func:`nmsim.io.safety.atomic_write` (folder created, an existing file
    replaced only with ``force=True``, never a target that is not a regular
    file), free it, and return the path written."""
    try:
        return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=DPI, format="png"), force=force)
    finally:
        fig.clf()
