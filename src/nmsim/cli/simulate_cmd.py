"""``nmsim simulate`` (one closed-loop run to NetCDF) and ``nmsim reproduce``
(the four runs and Figs. 10-13 of Rengifo et al. 2010).

Bad options print one line ``nmsim: error: ...`` and exit 2 (no usage block,
no traceback). ``nmsim simulate`` exits 0 when the run completed and 1 when it
stopped early (the file is still written, holding the data up to the stop).
"""

from __future__ import annotations

import math
from pathlib import Path

import click

from nmsim.cli.main import EXIT_USAGE, cli
from nmsim.control.inner_loop import INNER_MODES
from nmsim.simulation.api import BACKENDS

#: Exit status of a run that stopped early (the result file is still written).
EXIT_STOPPED = 1
#: Exit status after Ctrl-C (128 + SIGINT).
EXIT_INTERRUPTED = 130
_CRITERIA = ("20", "21", "25", "27")
#: File-system refusals the group does not turn into one line itself.
_FS_ERRORS = (FileExistsError, NotADirectoryError, IsADirectoryError)


class _OneLineCommand(click.Command):
    """A command whose option errors are one line ``nmsim: error: ...``, exit 2:
    click's usage errors become ``ValueError``, which the ``nmsim`` group reports."""

    def make_context(self, info_name, args, parent=None, **extra):
        try:
            return super().make_context(info_name, args, parent=parent, **extra)
        except click.UsageError as exc:
            raise ValueError(f"{info_name}: {' '.join(exc.format_message().split())}") from None


def _fail(message: str) -> None:
    click.echo(f"nmsim: error: {message}", err=True)
    raise click.exceptions.Exit(EXIT_USAGE)


def _gains(name: str, text: str | None):
    """``"400"`` -> 400.0; ``"400,300"`` -> (400.0, 300.0) (one per joint)."""
    if text is None:
        return None
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"{name} must be a number or comma-separated numbers (one per joint), "
                         f"got {text!r}") from None
    return values[0] if len(values) == 1 else values


def _deg(x) -> str:
    return "n/a" if x is None else f"{x:.2f} deg"


@cli.command("simulate", cls=_OneLineCommand)
@click.option("--model", default="rengifo2010", show_default=True, metavar="NAME|FILE",
              help="Built-in model name or TOML model file.")
@click.option("--criterion", required=True, type=click.Choice(_CRITERIA),
              help="Force-sharing criterion: equation (20), (21), (25) or (27).")
@click.option("--alpha", type=float, default=None, help="Shift of criterion (21), in [0, 1] (default 1/3).")
@click.option("--tm", type=float, default=None, help="Half period of motion (16), s (default 3).")
@click.option("--duration", type=float, default=5.0, show_default=True, help="Simulated time, s.")
@click.option("--kp", default=None, metavar="KP", help="Outer-loop gain kp, 1/s^2: one number or one per joint (a,b).")
@click.option("--kd", default=None, metavar="KD", help="Outer-loop gain kd, 1/s: one number or one per joint (a,b).")
@click.option("--inner-loop", type=click.Choice(INNER_MODES), default=None,
              help="Inner force loop: the paper's u = a, or inverting the activation dynamics.")
@click.option("--save-every", type=int, default=1, show_default=True, help="Keep every n-th control tick.")
@click.option("--substeps", type=int, default=None,
              help="Integration steps per 1-kHz control step (default 5, i.e. h = 0.2 ms).")
@click.option("--backend", type=click.Choice(BACKENDS), default="compiled", show_default=True)
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False, path_type=Path),
              metavar="FILE.nc", help="Result file (NetCDF), written atomically.")
@click.option("--force", is_flag=True, help="Overwrite FILE.nc if it exists.")
@click.pass_context
def simulate_cmd(ctx, model, criterion, alpha, tm, duration, kp, kd, inner_loop, save_every,
                 substeps, backend, out, force):
    """Run one closed loop of Rengifo et al. (2010) and write it to FILE.nc."""
    from nmsim.analysis.summary import summarize
    from nmsim.io.dataset import write_netcdf
    from nmsim.simulation.api import simulate

    if out.exists() and not force:  # refuse before running, not after
        _fail(f"{out} exists; pass --force to overwrite it")
    if out.is_dir():
        _fail(f"{out} is a directory")
    options = {"kp": _gains("--kp", kp), "kd": _gains("--kd", kd), "inner_loop": inner_loop,
               "substeps": substeps}
    options = {k: v for k, v in options.items() if v is not None}
    try:
        ds = simulate(model, criterion=int(criterion), alpha=alpha, tm=tm, duration=duration,
                      save_every=save_every, backend=backend, progress=backend == "reference",
                      **options)
        write_netcdf(ds, out, force=force)
    except _FS_ERRORS as exc:
        _fail(str(exc))
    except KeyboardInterrupt:
        click.echo(f"nmsim: interrupted; nothing written to {out}", err=True)
        ctx.exit(EXIT_INTERRUPTED)

    s = summarize(ds)
    status = s["run_status"]
    click.echo(f"criterion ({s['criterion']}) {ds.attrs.get('criterion_name', '')}, model "
               f"{ds.attrs.get('model_name', model)!r}, {duration:g} s, {backend} backend")
    click.echo(f"run status: {status}")
    click.echo(f"peak tracking error: elbow {_deg(s['peak_elbow_error_deg'])}, "
               f"shoulder {_deg(s['peak_shoulder_error_deg'])}")
    click.echo(f"QP fallback steps: {s['qp_fallback_steps']} of {s['n_ticks']} ticks "
               f"(non-optimal: {s['qp_nonoptimal_steps']})")
    wall = s["wall_time_s"]
    click.echo(f"wall time: {'n/a' if wall is None else f'{wall:.2f} s'}")
    click.echo(f"wrote {out}")
    if status != "completed":
        click.echo(f"nmsim: run stopped early ({status}); {out} holds the data up to "
                   f"t = {s['duration_s']:g} s", err=True)
        ctx.exit(EXIT_STOPPED)


def _short(muscle: str) -> str:
    head = muscle.split("_")[0]
    return head if head[:1] == "m" and head[1:].isdigit() else muscle


def _windows_cell(s: dict, max_windows: int = 2) -> str:
    """Out-of-envelope windows of the worst muscle: ``m3 >max 1.30-2.10``."""
    name = s.get("worst_muscle")
    if name is None:
        return "none"
    w = s["envelope_windows"][name]
    spans = [(a, b, ">max") for a, b in w["above_max"]] + [(a, b, "<min") for a, b in w["below_min"]]
    spans.sort()
    cells = [f"{kind} {a:.2f}-{b:.2f}" for a, b, kind in spans[:max_windows]]
    more = f" +{len(spans) - max_windows}" if len(spans) > max_windows else ""
    return f"{_short(name)} {', '.join(cells)}{more}"


def _fmt(x, spec: str) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def summary_table(summary: dict) -> list[str]:
    """The lines of the table printed by ``nmsim reproduce``."""
    header = ["criterion", "elbow err (deg)", "worst muscle out of envelope (s)",
              "a>=0.99 (s)", "QP fallback", "wall (s)", "status"]
    rows = []
    for key, s in summary.items():
        if key == "settings":
            continue
        rows.append([f"({key})", _fmt(s["peak_elbow_error_deg"], ".2f"), _windows_cell(s),
                     _fmt(s["saturated_time_s"], ".3f"), str(s["qp_fallback_steps"]),
                     _fmt(s["wall_time_s"], ".2f"), s["run_status"]])
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)]
    left = {0, 2, 6}
    fmt = lambda cells: "  ".join(  # noqa: E731
        c.ljust(w) if i in left else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths))).rstrip()
    return [fmt(header)] + [fmt(r) for r in rows]


@cli.command("reproduce", cls=_OneLineCommand)
@click.option("--out", "out_dir", default="reproduction", show_default=True,
              type=click.Path(file_okay=False, path_type=Path),
              help="Directory for c20.nc ... c27.nc, Figs. 10-13 and summary.json.")
@click.option("--force", is_flag=True, help="Overwrite existing files in DIR.")
@click.option("--no-progress", is_flag=True, help="Do not show the progress bar.")
@click.pass_context
def reproduce_cmd(ctx, out_dir, force, no_progress):
    """Run the paper's Section 5 (tm = 3 s, 0-5 s; criteria 20, 21, 25, 27) and
    write results, Figs. 10-13 and summary.json."""
    from nmsim.reproduce import reproduce

    try:
        summary = reproduce(out_dir, force=force, progress=not no_progress)
    except _FS_ERRORS as exc:
        _fail(str(exc))
    except KeyboardInterrupt:
        click.echo(f"nmsim: interrupted; files already finished in {out_dir} are complete", err=True)
        ctx.exit(EXIT_INTERRUPTED)
    for line in summary_table(summary):
        click.echo(line)
    click.echo(f"wrote {out_dir}/ (c20.nc c21.nc c25.nc c27.nc, fig10-13 PNGs, summary.json)")
