"""``nmsim experiment NAME --out DIR``: one of the motor-control experiments of
:mod:`nmsim.experiments` (``curl-field``, ``noise``, ``delay``), its figures and ``summary.json``
in DIR, and its table printed."""

from __future__ import annotations

from pathlib import Path

import click

from nmsim.cli.main import OneLineCommand, cli

_NAMES = ("curl-field", "noise", "delay")


@cli.command("experiment", cls=OneLineCommand,
             short_help="Run a motor-control experiment: figures, summary.json.")
@click.argument("name", type=click.Choice(_NAMES))
@click.option("--out", "out_dir", default="experiment", show_default=True,
              type=click.Path(file_okay=False, path_type=Path), help="Directory for the figures and summary.json.")
@click.option("--criterion", default=None,
              help="Force-sharing criterion of the runs (default 27; delay: 21, 27 and activation-squared).")
@click.option("--seeds", type=int, default=None, help="noise: the number of seeds per movement time (default 100).")
def experiment_cmd(name, out_dir, criterion, seeds):
    """Run experiment NAME and write its figures and summary.json into DIR
    (docs/experiments.md): curl-field, reaches of arm26 to 8 targets in Shadmehr and
    Mussa-Ivaldi's curl field at four strengths; noise, 100 seeds of an arm26 reach under
    signal-dependent motor noise at three movement times; delay, the stability boundary
    of a one-joint arm against the outer loop's delay, next to the linearized loop's
    analytic margin (about a minute: it runs the loop at up to 20 kHz)."""
    from nmsim.io.safety import check_output_folder

    check_output_folder(out_dir)
    from nmsim.experiments import run_experiment

    opts = {"progress": True}
    if criterion is not None:
        c = int(criterion) if criterion.isdigit() else criterion
        if name == "delay":
            opts["criteria"] = (c,)
        else:
            opts["criterion"] = c
    if seeds is not None:
        if name != "noise":
            raise click.UsageError("--seeds is an option of the noise experiment")
        opts["n_seeds"] = seeds
    summary = run_experiment(name, out_dir, **opts)
    for row in summary["table"]:
        click.echo("  ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}" for k, v in row.items()))
    for k, v in summary.items():
        if isinstance(v, bool):
            click.echo(f"{k}: {'yes' if v else 'no'}")
    click.echo(str(out_dir / "summary.json"))
