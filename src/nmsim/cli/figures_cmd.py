"""``nmsim figures``: write Figs. 3, 5 and 6 of Rengifo et al. (2010) and print check values."""

from __future__ import annotations

from pathlib import Path

import click

from nmsim.cli.main import OneLineCommand, cli


def check_values() -> list[tuple[str, float]]:
    """Reference values of the curves and envelope (12), normalized by fo:
    ``ft_min/fo`` and ``ft_max/fo`` at ``(lbar, vbar) = (1.5, 0.5)``,
    ``ft_max/fo`` at ``(1, 0.5)`` and ``fl(1)``.

    >>> [round(v, 2) for _, v in check_values()]
    [1.78, 2.19, 1.79, 0.98]
    """
    from nmsim.muscle.curves import fl
    from nmsim.muscle.envelope import force_envelope

    lo_15, hi_15 = force_envelope(1.5, 0.5)
    _, hi_10 = force_envelope(1.0, 0.5)
    return [
        ("ft_min/fo (lbar=1.5, vbar=0.5)", float(lo_15)),
        ("ft_max/fo (lbar=1.5, vbar=0.5)", float(hi_15)),
        ("ft_max/fo (lbar=1.0, vbar=0.5)", float(hi_10)),
        ("fl(1)", float(fl(1.0))),
    ]


@cli.command("figures", cls=OneLineCommand,
             short_help="Write Figs. 3, 5, 6 of the paper: muscle curves, envelope.")
@click.option("--out", "out_dir", default="figs", show_default=True,
              type=click.Path(file_okay=False, path_type=Path),
              help="Directory for the PNGs (created if missing).")
@click.option("--force", is_flag=True, help="Overwrite existing PNGs in DIR (regular files only).")
def figures(out_dir: Path, force: bool) -> None:
    """Write Figs. 3, 5 and 6 of the paper (fl/fv curves, ft_min/fo, ft_max/fo)
    into DIR and print check values. Existing PNGs are kept unless --force."""
    from nmsim.io.safety import check_output_folder

    check_output_folder(out_dir)   # before importing matplotlib and the curves
    from nmsim.plots.paper_figures import write_paper_figures

    for path in write_paper_figures(out_dir, force=force):
        click.echo(str(path))
    for name, value in check_values():
        click.echo(f"{name} = {value:.5f}")
