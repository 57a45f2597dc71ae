"""``nmsim static-opt``: static optimization of a measured motion to NetCDF
(and OpenSim ``.sto`` files), as OpenSim's AnalyzeTool with a
StaticOptimization analysis.

Order of work, as ``nmsim simulate``: (1) every output target is checked
(``--out``, and with ``--sto PREFIX`` the files ``PREFIX_activation.sto`` and
``PREFIX_force.sto``; ``--force`` replaces them); (2) the options are validated
and the model and motion loaded; (3) the run; (4) the atomic writes; (5) one
summary line per muscle. Bad options print one line ``nmsim: error: ...`` and
exit 2. Exit 0 when every frame was feasible, 1 when some frame was not (the
files are still written; ``torque_residual`` says which joint lacked how much).
"""

from __future__ import annotations

from pathlib import Path

import click

from nmsim.cli.main import EXIT_INTERRUPTED, OneLineCommand, cli, option_errors, user_input, warning_line

#: Exit status of a run with infeasible frames (the result files are still written).
EXIT_INFEASIBLE = 1
_OPTION_NAMES = ("t_start", "t_end", "cutoff", "alpha", "criterion", "motion")


def _cutoff(text):
    """``--cutoff`` text -> Hz, or None for ``0``/``none`` (no filtering)."""
    value = "6" if text is None else str(text).strip().lower()
    if value in ("none", "0", "0.0"):
        return None
    try:
        hz = float(value)
    except ValueError:
        raise ValueError(f"--cutoff must be a frequency in Hz, 0 or 'none', got {text!r}") from None
    if not hz > 0:
        raise ValueError(f"--cutoff must be > 0 Hz (or 0/'none' for no filtering), got {text!r}")
    return hz


@cli.command("static-opt", cls=OneLineCommand,
             short_help="Static optimization of a measured motion (OpenSim's SO).")
@click.option("--model", default="arm26", show_default=True, metavar="NAME|FILE",
              help="Built-in model name or TOML model file.")
@click.option("--motion", required=True, type=click.Path(dir_okay=False, path_type=Path), metavar="FILE",
              help="Motion: .mot/.sto (OpenSim IK) or CSV (time, then one column per joint, rad).")
@click.option("--criterion", default="activation-squared", show_default=True, metavar="CRITERION",
              help="Criterion: activation-squared (OpenSim's sum a^2), 20, 21, 25, 27 or a name.")
@click.option("--alpha", type=float, default=None, help="Shift of criterion (21), in [0, 1] (default 1/3).")
@click.option("--cutoff", default=None, metavar="HZ",
              help="Low-pass cut-off of the coordinates, Hz, as OpenSim filters them (default 6; 0 or none: no filtering).")
@click.option("--t-start", type=float, default=None, help="First frame kept, s (default: the motion's first).")
@click.option("--t-end", type=float, default=None, help="Last frame kept, s (default: the motion's last).")
@click.option("--passive-force", is_flag=True,
              help="Add the passive fiber force to the muscle forces (OpenSim's SO leaves it out).")
@click.option("--allow-out-of-range", is_flag=True,
              help="Use a motion far outside the model's joint ranges (refused by default: degrees?).")
@click.option("--strict", is_flag=True, help="Refuse a model with plausibility warnings (exit 2).")
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False, path_type=Path),
              metavar="FILE.nc", help="Result file (NetCDF), written atomically.")
@click.option("--sto", "sto", default=None, metavar="PREFIX",
              help="Also write PREFIX_activation.sto and PREFIX_force.sto (OpenSim storage files).")
@click.option("--force", is_flag=True, help="Overwrite existing output files (regular files only).")
@click.pass_context
def static_opt_cmd(ctx, model, motion, criterion, alpha, cutoff, t_start, t_end, passive_force, allow_out_of_range,
                   strict, out, sto, force):
    """Static optimization of FILE (OpenSim's StaticOptimization with
    use_muscle_physiology): per frame, inverse dynamics, rigid-tendon force
    limits and the criterion's QP. Writes FILE.nc (and the .sto files with
    --sto); prints, per muscle, the mean and largest activation."""
    from nmsim.io.safety import check_output_target

    check_output_target(out, force=force)                                    # (1)
    from nmsim.analysis import static_optimization as so

    sto_files = so.sto_paths(sto) if sto is not None else {}
    for p in sto_files.values():
        check_output_target(p, force=force)

    from nmsim.cli.simulate_cmd import load_checked_model
    from nmsim.control.force_sharing.criteria import get_criterion
    from nmsim.io.dataset import write_netcdf

    m = load_checked_model(model, strict=strict)                             # (2)
    with user_input("--criterion: "):
        get_criterion(criterion, alpha=alpha)
    with user_input(options=_OPTION_NAMES):
        hz = _cutoff(cutoff)
    with user_input("--motion: ", options=_OPTION_NAMES):
        if not motion.is_file():
            raise ValueError(f"{motion} does not exist or is not a file")
    try:
        with option_errors(options=_OPTION_NAMES):   # its checks raise Option*Error; anything else is a bug
            ds = so.static_optimization(m, motion, criterion=criterion, alpha=alpha, cutoff_hz=hz,   # (3)
                                        t_start=t_start, t_end=t_end, passive_force=passive_force,
                                        allow_out_of_range=allow_out_of_range)
        write_netcdf(ds, out, force=force)                                   # (4)
        if sto is not None:
            so.write_sto(ds, sto, force=force)
    except KeyboardInterrupt:
        click.echo(f"nmsim: interrupted; nothing written to {out}", err=True)
        ctx.exit(EXIT_INTERRUPTED)

    import json

    import numpy as np

    n = ds.sizes["time"]                                                     # (5)
    click.echo(f"static optimization, criterion {ds.attrs['criterion_name']}, model {ds.attrs['model_name']!r}, "
               f"{n} frames {ds.attrs['t_start']:.6g}-{ds.attrs['t_end']:.6g} s, cut-off "
               f"{ds.attrs['cutoff_hz'] or 'none'} Hz")
    width = max(len(str(x)) for x in ds.muscle.values)
    for name in ds.muscle.values:
        a = ds.activation.sel(muscle=name).values
        click.echo(f"  {str(name):<{width}}  activation mean {np.mean(a):.4f}  max {np.max(a):.4f}")
    click.echo(f"infeasible frames: {ds.attrs['n_infeasible']} of {n} (per joint {ds.attrs['n_infeasible_per_joint']})")
    click.echo(f"wrote {out}" + "".join(f", {p}" for p in sto_files.values()))
    for w in json.loads(ds.attrs["run_warnings"]):
        warning_line(w)
    if ds.attrs["n_infeasible"] or ds.attrs["n_qp_failed"]:
        ctx.exit(EXIT_INFEASIBLE)
