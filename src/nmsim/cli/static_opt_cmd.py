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

import click

from nmsim.cli.main import OneLineCommand, cli, option_errors
from nmsim.cli.options import interrupt_writes_nothing, motion_command_inputs, options, print_warnings

#: Exit status of a run with infeasible frames (the result files are still written).
EXIT_INFEASIBLE = 1
_OPTION_NAMES = ("t_start", "t_end", "cutoff", "alpha", "criterion", "motion", "external_loads", "actuators")


@cli.command("static-opt", cls=OneLineCommand,
             short_help="Static optimization of a measured motion (OpenSim's SO).")
@options("model", "motion", "criterion", "alpha", "cutoff", "t_start", "t_end",
         t_start={"help": "First frame kept, s (default: the motion's first)."},
         t_end={"help": "Last frame kept, s (default: the motion's last)."},
         criterion={"help": "Criterion: activation-squared (OpenSim's sum a^2), 20, 21, 25, 27 or a name."})
@click.option("--passive-force", is_flag=True,
              help="Add the passive fiber force to the muscle forces (OpenSim's SO leaves it out).")
@options("external_loads", "actuators", "allow_out_of_range", "strict", "out", "sto", "force",
         sto={"help": "Also write PREFIX_activation.sto and PREFIX_force.sto (OpenSim storage files)."})
@click.pass_context
def static_opt_cmd(ctx, model, motion, criterion, alpha, cutoff, t_start, t_end, passive_force, external_loads,
                   actuators, allow_out_of_range, strict, out, sto, force):
    """Static optimization of FILE (OpenSim's StaticOptimization with
    use_muscle_physiology): per frame, inverse dynamics, rigid-tendon force
    limits and the criterion's QP. Writes FILE.nc (and the .sto files with
    --sto); prints, per muscle, the mean and largest activation."""
    from nmsim.analysis import static_optimization as so

    sto_files = so.sto_paths(sto) if sto is not None else {}
    m, hz = motion_command_inputs(targets=[out, *sto_files.values()], force=force, model=model,   # (1), (2)
                                  strict=strict, criterion=criterion, alpha=alpha, motion=motion, cutoff=cutoff,
                                  option_names=_OPTION_NAMES)
    from nmsim.cli.options import run_extras
    from nmsim.io.dataset import write_netcdf

    m, loads = run_extras(m, external_loads, actuators, _OPTION_NAMES)

    with interrupt_writes_nothing(ctx, out):
        with option_errors(options=_OPTION_NAMES):   # its checks raise Option*Error; anything else is a bug
            ds = so.static_optimization(m, motion, criterion=criterion, alpha=alpha, cutoff_hz=hz,   # (3)
                                        t_start=t_start, t_end=t_end, passive_force=passive_force,
                                        allow_out_of_range=allow_out_of_range, external_loads=loads)
        write_netcdf(ds, out, force=force)                                   # (4)
        if sto is not None:
            so.write_sto(ds, sto, force=force)

    import json

    import numpy as np

    n = ds.sizes["time"]                                                     # (5)
    click.echo(f"static optimization, criterion {ds.attrs['criterion_name']}, model {ds.attrs['model_name']!r}, "
               f"{n} frames {ds.attrs['t_start']:.6g}-{ds.attrs['t_end']:.6g} s, cut-off "
               f"{ds.attrs['cutoff_hz'] or 'none'} Hz")
    width = max((len(str(x)) for x in ds.muscle.values), default=0)
    for name in ds.muscle.values:
        a = ds.activation.sel(muscle=name).values
        click.echo(f"  {str(name):<{width}}  activation mean {np.mean(a):.4f}  max {np.max(a):.4f}")
    if "actuator" in ds.coords:
        wa = max(len(str(x)) for x in ds.actuator.values)
        for name in ds.actuator.values:
            f = ds.actuator_force.sel(actuator=name).values
            click.echo(f"  {str(name):<{wa}}  force RMS {np.sqrt(np.mean(f ** 2)):.4g}  max |f| {np.max(np.abs(f)):.4g}")
    click.echo(f"infeasible frames: {ds.attrs['n_infeasible']} of {n} (per joint {ds.attrs['n_infeasible_per_joint']})")
    print_warnings([out, *sto_files.values()], json.loads(ds.attrs["run_warnings"]))
    if ds.attrs["n_infeasible"] or ds.attrs["n_qp_failed"]:
        ctx.exit(EXIT_INFEASIBLE)
