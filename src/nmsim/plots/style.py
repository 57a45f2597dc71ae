"""House style shared by every nmsim figure: resolution, font size, saving."""

from __future__ import annotations

from pathlib import Path

from matplotlib.figure import Figure

#: Resolution of every PNG (dots per inch).
DPI = 200
#: Base font size, pt.
FONT_SIZE = 11


def save_figure(fig: Figure, path) -> Path:
    """Write ``fig`` as a PNG at :data:`DPI` (creating the folder), free it, return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    fig.clf()
    return path
