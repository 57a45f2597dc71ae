"""``nmsim inverse-dynamics``: OpenSim's Inverse Dynamics tool, with external loads.

Order of work, as ``nmsim static-opt``: (1) the output targets are checked
(``--out``; with ``--sto FILE`` that file too; ``--force`` replaces them); (2)
the model, the motion, the cut-off and the external loads are loaded and checked;
(3) the run; (4) the atomic writes; (5) one line per coordinate (RMS and peak of
its generalized force). Bad options print one line ``nmsim: error: ...`` and exit 2.
"""

from __future__ import annotations

from pathlib import Path

import click

from nmsim.cli.main import OneLineCommand, cli, option_errors
from nmsim.cli.options import interrupt_writes_nothing, motion_command_inputs, options

_OPTION_NAMES = ("t_start", "t_end", "cutoff", "motion", "external_loads")


@cli.command("inverse-dynamics", cls=OneLineCommand,
             short_help="Inverse dynamics with external loads (OpenSim's ID tool).")
@options("model", "motion", "cutoff", "t_start", "t_end",
         t_start={"help": "First frame kept, s (default: the motion's first)."},
         t_end={"help": "Last frame kept, s (default: the motion's last)."})
@options("external_loads", "allow_out_of_range", "strict", "out", "force")
@click.option("--sto", type=click.Path(dir_okay=False, path_type=Path), default=None, metavar="FILE.sto",
              help="Also write the generalized forces as OpenSim's ID tool does (columns <coordinate>_moment/_force).")
@click.pass_context
def inverse_dynamics_cmd(ctx, model, motion, cutoff, t_start, t_end, external_loads, allow_out_of_range, strict,
                         out, force, sto):
    """Inverse dynamics of FILE: per frame, the generalized forces (N m or N) that
    produce the filtered motion under gravity and the external loads. Writes
    FILE.nc (and the .sto with --sto); prints, per coordinate, the RMS and the peak."""
    from nmsim.analysis import inverse_dynamics as idm
    from nmsim.cli.options import run_extras
    from nmsim.io.dataset import write_netcdf

    m, hz = motion_command_inputs(targets=[out, *([sto] if sto is not None else [])], force=force,   # (1), (2)
                                  model=model, strict=strict, criterion="activation-squared", alpha=None,
                                  motion=motion, cutoff=cutoff, option_names=_OPTION_NAMES)
    m, loads = run_extras(m, external_loads, None, _OPTION_NAMES)
    with interrupt_writes_nothing(ctx, out):
        with option_errors(options=_OPTION_NAMES):
            ds = idm.inverse_dynamics(m, motion, external_loads=loads, cutoff_hz=hz, t_start=t_start,   # (3)
                                      t_end=t_end, allow_out_of_range=allow_out_of_range)
        write_netcdf(ds, out, force=force)                                   # (4)
        if sto is not None:
            idm.write_sto(ds, sto, force=force)

    import numpy as np

    n = ds.sizes["time"]                                                     # (5)
    click.echo(f"inverse dynamics, model {ds.attrs['model_name']!r}, {n} frames {ds.attrs['t_start']:.6g}-"
               f"{ds.attrs['t_end']:.6g} s, cut-off {ds.attrs['cutoff_hz'] or 'none'} Hz, external loads "
               f"{ds.attrs['external_loads_file'] or 'none'}")
    width = max(len(str(c)) for c in ds.coordinate.values)
    for c, u in zip(ds.coordinate.values, ds.force_units.values):
        v = ds.generalized_force.sel(coordinate=c).values
        click.echo(f"  {str(c):<{width}}  RMS {np.sqrt(np.mean(v ** 2)):9.3f} {u:<3}  peak {np.max(np.abs(v)):9.3f} {u}")
