"""``nmsim plot RESULT.nc --out DIR``: the figures of one result or batch member
(forces against their envelope (12), activations, tracking error)."""

from __future__ import annotations

from pathlib import Path

import click

from nmsim.cli.main import OneLineCommand, cli, user_input


@cli.command("plot", cls=OneLineCommand,
             short_help="Plot a result: forces vs envelope, activations, errors.")
@click.argument("result", metavar="RESULT.nc", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Directory for forces.png, activations.png and tracking_error.png (created if missing).")
@click.option("--run", "run", type=int, default=None, metavar="N",
              help="For a batch result: the index of the run to plot (0-based).")
@click.option("--force", is_flag=True, help="Overwrite existing PNGs in DIR (regular files only).")
def plot_cmd(result: Path, out_dir: Path, run: int | None, force: bool) -> None:
    """Plot RESULT.nc (written by nmsim simulate, reproduce or a batch) into DIR:
    forces.png (forces against their envelope (12), windows out of it shaded),
    activations.png and tracking_error.png. A batch needs --run N."""
    from nmsim.io.safety import check_output_folder, check_output_target

    check_output_folder(out_dir)
    from nmsim.plots.closed_loop import RESULT_FIGURES, result_figures

    for name in RESULT_FIGURES:
        check_output_target(out_dir / name, force=force)

    from nmsim.analysis.summary import is_batch
    from nmsim.io.dataset import read_netcdf

    ds = read_netcdf(result)
    with user_input(f"{result}: "):
        if is_batch(ds) and run is None:
            raise ValueError(f"a batch of {ds.sizes['run']} runs; choose one with --run 0..{ds.sizes['run'] - 1}")
        if not is_batch(ds) and run is not None:
            raise ValueError("--run applies to a batch; this result is a single run")
        if run is not None:
            from nmsim.analysis.summary import batch_member

            ds = batch_member(ds, run)
        missing = [v for v in ("force_des", "force_min", "force_max", "activation", "q", "q_des") if v not in ds]
        if missing:
            raise ValueError(f"not an nmsim result (no {', '.join(missing)})")
    for path in result_figures(ds, out_dir, force=force):
        click.echo(str(path))
