"""An animation of any closed-loop run (``nmsim animate RESULT.nc``).

Drawn from the result alone (its ``q`` and the model TOML in ``attrs["model"]``):

- the segments, as lines from each joint centre to the next one down the tree (a
  segment with no child joint to twice its centre of mass), in a plane of the ground
  frame (``view``: ``"xy"``, the built-in arms' plane of motion, ``"xz"`` or ``"zy"``);
- the muscles, as arcs at the joints they cross (nmsim's paths are functions
  ``lmt(q)``, not points): at each joint a muscle's arc has a radius that grows with
  its moment arm, on the side of its sign, coloured by its activation (0 white, 1 red);
- the hand's path (``hand_position``, when the result has one) and each perturbation's
  force at it (``perturbation_force``) as an arrow.

``.gif`` (pillow), ``.mp4`` (where ffmpeg exists) or ``.html`` (matplotlib's JavaScript
player); ``fps`` frames per second of the file, ``speed`` simulated seconds per second
of playback.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

VIEWS = {"xy": (0, 1), "xz": (0, 2), "zy": (2, 1)}
FORMATS = (".gif", ".mp4", ".html")


def _joint_points(model, q):
    """(n_joints, 3) the joint centres in ground, and each joint's segment tip (3,) m."""
    centres, tips = [], []
    child_joint = {j.parent: j for j in model.joints}
    for j in model.joints:
        R, p = model.frame_pose(q, j.child)
        centres.append(p)
        nxt = child_joint.get(j.child)
        if nxt is not None:
            tips.append(model.frame_pose(q, nxt.child)[1])
        else:
            seg = next(s for s in model.segments if s.name == j.child)
            tips.append(p + R @ (2.0 * np.asarray(seg.com)))
    return np.array(centres), np.array(tips)


def animate(ds, path, *, fps=25.0, speed=1.0, view="xy", progress=True, force=False):
    """Write the animation of the result ``ds`` (an :class:`xarray.Dataset` of
    :func:`nmsim.simulate`, or a path to its NetCDF file) to ``path``; returns the path.
    An unknown format, view, or a result without its model is an OptionValueError; an
    ``.mp4`` without ffmpeg says so (no silent substitution). An existing ``path`` is
    replaced only with ``force``."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib import animation as anim
    from matplotlib.figure import Figure

    from nmsim.errors import OptionValueError
    from nmsim.models.loader import model_from_text

    path = Path(path)
    if path.suffix not in FORMATS:
        raise OptionValueError(f"animation file must end in {', '.join(FORMATS)}, got {path.name!r}")
    if view not in VIEWS:
        raise OptionValueError(f"view must be one of {', '.join(VIEWS)}, got {view!r}")
    if not (fps > 0 and speed > 0):
        raise OptionValueError(f"fps and speed must be > 0, got {fps!r} and {speed!r}")
    if path.suffix == ".mp4" and not anim.FFMpegWriter.isAvailable():
        raise OptionValueError("writing .mp4 needs ffmpeg, which is not on this machine: write a .gif or .html")
    if isinstance(ds, (str, Path)):
        import xarray as xr

        ds = xr.load_dataset(ds)
    if "model" not in ds.attrs:
        raise OptionValueError("the result carries no model (attrs['model']): it was not made by nmsim.simulate")
    model = model_from_text(ds.attrs["model"], "<result>")
    t = ds["time"].values
    q = ds["q"].values
    ok = np.all(np.isfinite(q), axis=1)
    t, q = t[ok], q[ok]
    frames = np.searchsorted(t, np.arange(t[0], t[-1] + 1e-12, speed / fps))
    frames = frames[frames < len(t)]
    a = ds["activation"].values[ok] if "activation" in ds else np.zeros((len(t), model.n_muscles))
    R = ds["moment_arm"].values
    R = R[ok] if R.ndim == 3 else np.broadcast_to(R, (len(t),) + R.shape)
    hand = ds["hand_position"].values[ok] if "hand_position" in ds else None
    pforce = ds["perturbation_force"].values[ok] if "perturbation_force" in ds else None
    ix, iy = VIEWS[view]

    pts = [_joint_points(model, qq) for qq in q[frames]]
    allp = np.concatenate([np.concatenate([c, tp]) for c, tp in pts])
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = 0.1 * max(hi[ix] - lo[ix], hi[iy] - lo[iy], 0.1)
    rmax = max(np.abs(R).max(initial=0.0), 1e-6)

    fig = Figure(figsize=(5.5, 5.5), constrained_layout=True)
    ax = fig.subplots()
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    ax.set_xlim(lo[ix] - pad, hi[ix] + pad)
    ax.set_ylim(lo[iy] - pad, hi[iy] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel(f"{'xyz'[ix]} (m)")
    ax.set_ylabel(f"{'xyz'[iy]} (m)")
    bones = [ax.plot([], [], "-", color="0.2", lw=4, solid_capstyle="round")[0] for _ in model.joints]
    joints = ax.plot([], [], "o", color="0.1", ms=6)[0]
    cmap = matplotlib.colormaps["Reds"]
    arcs = {}
    for i in range(model.n_muscles):
        for j in range(model.n_joints):
            if np.abs(R[:, j, i]).max() > 1e-4:
                arcs[(i, j)] = ax.plot([], [], "-", lw=2.5, alpha=0.9)[0]
    trace = ax.plot([], [], "-", color="C0", lw=1)[0] if hand is not None else None
    arrows = []
    title = ax.set_title("")
    theta = np.linspace(-0.6, 0.6, 15)

    def draw(f):
        k = frames[f]
        centres, tips = pts[f]
        for b, (c, tp) in enumerate(zip(centres, tips)):
            bones[b].set_data([c[ix], tp[ix]], [c[iy], tp[iy]])
        joints.set_data(centres[:, ix], centres[:, iy])
        for (i, j), line in arcs.items():
            r = R[k, j, i]
            c = centres[j]
            d = tips[j] - c
            base = np.arctan2(d[iy], d[ix]) + (np.pi / 2 if r > 0 else -np.pi / 2)
            rad = 0.02 + 0.05 * abs(r) / rmax
            line.set_data(c[ix] + rad * np.cos(base + theta), c[iy] + rad * np.sin(base + theta))
            line.set_color(cmap(0.15 + 0.85 * float(np.clip(a[k, i], 0, 1))))
        for ar in arrows:
            ar.remove()
        arrows.clear()
        if hand is not None:
            trace.set_data(hand[:k + 1, ix], hand[:k + 1, iy])
            if pforce is not None:
                for F in pforce[k]:
                    if np.all(np.isfinite(F)) and np.abs(F).max() > 0:
                        s = 0.01                                   # m per N
                        arrows.append(ax.arrow(hand[k, ix], hand[k, iy], s * F[ix], s * F[iy], width=0.002,
                                               color="C2", length_includes_head=True))
        title.set_text(f"{model.name}  t = {t[k]:.3f} s")
        return []

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(frames), desc=f"animate {path.name}", unit="frame")

    def step(f):
        out = draw(f)
        if bar is not None:
            bar.update(1)
        return out

    movie = anim.FuncAnimation(fig, step, frames=len(frames), init_func=lambda: [], interval=1000.0 / fps,
                               blit=False)
    try:
        from nmsim.io.safety import atomic_write

        if path.suffix == ".html":
            html = movie.to_jshtml(fps=fps)
            atomic_write(path, lambda tmp: Path(tmp).write_text(html), force=force)
        else:
            writer = anim.PillowWriter(fps=fps) if path.suffix == ".gif" else anim.FFMpegWriter(fps=fps)
            def write(tmp):       # the writers take the format from the name's suffix
                named = tmp + path.suffix
                try:
                    movie.save(named, writer=writer)
                    os.replace(named, tmp)
                finally:
                    if os.path.exists(named):
                        os.remove(named)
            atomic_write(path, write, force=force)
    finally:
        if bar is not None:
            bar.close()
    return path
