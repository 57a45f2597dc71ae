"""``nmsim animate RESULT.nc --out run.gif``: an animation of any run
(:func:`nmsim.plots.animation.animate`)."""

from __future__ import annotations

from pathlib import Path

import click

from nmsim.cli.main import OneLineCommand, cli


@cli.command("animate", cls=OneLineCommand, short_help="Animate a run: segments, muscles, hand path.")
@click.argument("result", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--out", "out_path", default=None, type=click.Path(dir_okay=False, path_type=Path),
              help="The animation: .gif, .mp4 (needs ffmpeg) or .html (default: RESULT with .gif).")
@click.option("--fps", type=float, default=25.0, show_default=True, help="Frames per second of the file.")
@click.option("--speed", type=float, default=1.0, show_default=True,
              help="Simulated seconds per second of playback (0.25: four times slower).")
@click.option("--view", type=click.Choice(["xy", "xz", "zy"]), default="xy", show_default=True,
              help="The ground plane drawn (xy: the built-in arms' plane of motion).")
@click.option("--force", is_flag=True, help="Replace an existing file.")
def animate_cmd(result, out_path, fps, speed, view, force):
    """Animate the run in RESULT (a NetCDF file of nmsim simulate, track or a reach):
    the segments, the muscles as arcs at the joints they cross coloured by activation,
    the hand's path and the perturbation's force where the run has them."""
    from nmsim.io.safety import check_output_target
    from nmsim.plots.animation import animate

    out_path = out_path or result.with_suffix(".gif")
    check_output_target(out_path, force=force)
    path = animate(result, out_path, fps=fps, speed=speed, view=view, force=force)
    click.echo(str(path))
