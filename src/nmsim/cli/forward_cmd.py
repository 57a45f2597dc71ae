"""``nmsim forward``: open-loop forward dynamics under prescribed excitations
(OpenSim's ForwardTool), to NetCDF and optionally OpenSim ``.sto`` files.

Same order of work as ``nmsim simulate``: the output targets are checked
first, then the options and the model, then the run. Exit 0 when the run
completed, 1 when it stopped early (the file still holds the data up to the
stop), 2 for a user error.
"""

from __future__ import annotations

from pathlib import Path

import click

from nmsim.cli.main import OneLineCommand, cli, option_errors, user_input, warning_line
from nmsim.cli.options import interrupt_writes_nothing, options, print_warnings, say_if_compiling

EXIT_STOPPED = 1
#: forward()'s arguments that are options of the command, for messages spelled with option names.
_OPTION_NAMES = ("duration", "dt", "save_rate", "q0", "integrator", "external_loads")


def _excitation(spec, file, muscle_names):
    """``--excitation`` (one number, or ``NAME=VALUE,...`` naming every muscle)
    or ``--excitation-file`` (.sto/.mot/CSV: time, one column per muscle,
    named as the muscle or ``/forceset/<muscle>``; other columns, e.g. CMC's
    reserve actuators, are ignored) -> (excitation, times, ignored columns)."""
    if not muscle_names and spec is None and file is None:
        return 0.0, None, []                      # a model without muscles: nothing to excite
    if (spec is None) == (file is None):
        raise ValueError("give exactly one of --excitation and --excitation-file")
    if file is not None:
        import numpy as np

        from nmsim.io.opensim_files import read_table

        table = read_table(file)
        names = [lab.split("/")[-1] if lab.startswith("/forceset/") else lab for lab in table.labels]
        missing = [m for m in muscle_names if m not in names]
        if missing:
            raise ValueError(f"{file}: no column for muscle(s) {', '.join(missing)} (the file's columns: "
                             f"{', '.join(table.labels)})")
        cols = [names.index(m) for m in muscle_names]
        ignored = [lab for lab, n in zip(table.labels, names) if n not in muscle_names]
        return np.ascontiguousarray(table.data[:, cols], dtype=float), table.time, ignored
    if "=" not in spec:
        return float(spec), None, []
    values = {}
    for item in spec.split(","):
        name, _, value = item.partition("=")
        values[name.strip()] = float(value)
    unknown = [n for n in values if n not in muscle_names]
    missing = [m for m in muscle_names if m not in values]
    if unknown:
        raise ValueError(f"--excitation: {', '.join(unknown)} {'is not a muscle' if len(unknown) == 1 else 'are not muscles'} "
                         f"of the model (its muscles: {', '.join(muscle_names)})")
    if missing:
        raise ValueError(f"--excitation: no value for muscle(s) {', '.join(missing)}: give NAME=U for every muscle, "
                         f"or one number for all")
    return values, None, []


@cli.command("forward", cls=OneLineCommand,
             short_help="Open-loop run under given excitations (ForwardTool).")
@options("model")
@click.option("--excitation", default=None, metavar="U|NAME=U,...",
              help="Constant excitation in [0, 1]: one number for every muscle, or NAME=U for each muscle.")
@click.option("--excitation-file", default=None, type=click.Path(dir_okay=False, path_type=Path), metavar="FILE",
              help="Excitations over time: .sto/.mot (e.g. OpenSim controls) or CSV, one column per muscle.")
@options("duration")
@click.option("--q0", default=None, metavar="Q", help="Initial joint angles, rad: one number or one per joint (a,b).")
@click.option("--dt", type=float, default=None, help="Integration step, s (default 1e-4).")
@click.option("--save-rate", type=float, default=None, help="Output rate, Hz (default 200).")
@options("integrator", integrator={"default": "split", "show_default": True,
                                   "help": "split (compiled) or radau (scipy, slow: the oracle)."})
@options("external_loads", "out", "sto", "force",
         sto={"help": "Also write PREFIX_states.sto, PREFIX_controls.sto and PREFIX_forces.sto (OpenSim 4.x)."})
@click.pass_context
def forward_cmd(ctx, model, excitation, excitation_file, duration, q0, dt, save_rate, integrator, external_loads,
                out, sto, force):
    """Integrate MODEL from rest (fibers in static equilibrium) under the
    given excitations and write the motion, activations, fiber states and
    forces to FILE.nc (the variables of ``nmsim simulate``). Prints the final
    posture, the largest force relative to the maximal one, and any step
    flag (e.g. path_extrapolated when the motion leaves the model's path box)."""
    from nmsim.io.safety import check_output_target

    targets = [out] + ([Path(f"{sto}_{k}.sto") for k in ("states", "controls", "forces")] if sto else [])
    for target in targets:
        check_output_target(target, force=force)

    import json

    import numpy as np

    from nmsim.cli.simulate_cmd import load_checked_model
    from nmsim.io.dataset import write_netcdf
    from nmsim.simulation.forward import DT_FORWARD, SAVE_RATE_DEFAULT, forward

    m = load_checked_model(model, strict=False)
    with user_input():
        exc, exc_time, ignored = _excitation(excitation, excitation_file, m.muscle_names)
        q_init = None if q0 is None else [float(x) for x in q0.split(",")]
    from nmsim.cli.options import run_extras

    m, loads = run_extras(m, external_loads, None, _OPTION_NAMES)
    if ignored:
        warning_line(f"{excitation_file}: ignored {len(ignored)} column{'s' if len(ignored) > 1 else ''} that "
                     f"name{'s' if len(ignored) == 1 else ''} no muscle of the model: {', '.join(ignored)}")
    if integrator == "split":
        say_if_compiling("forward")
    with interrupt_writes_nothing(ctx, out):
        with option_errors(options=_OPTION_NAMES):   # forward's checks raise OptionValueError; anything else is a bug
            ds = forward(m, excitation=exc, excitation_time=exc_time, duration=duration, q0=q_init,
                         dt=DT_FORWARD if dt is None else dt,
                         save_rate=SAVE_RATE_DEFAULT if save_rate is None else save_rate, integrator=integrator,
                         external_loads=loads)
        write_netcdf(ds, out, force=force)
        if sto:
            from nmsim.io.opensim_files import write_controls, write_forces, write_states

            write_states(ds, f"{sto}_states.sto", m, force=force)
            write_controls(ds, f"{sto}_controls.sto", force=force)
            write_forces(ds, f"{sto}_forces.sto", force=force)

    final = [f"{j} {np.degrees(v):.2f} deg" if u == "rad" else f"{j} {v:.4f} m"
             for j, v, u in zip(m.joint_names, ds.q.values[-1], m.coordinate_units)]
    click.echo(f"forward run, model {m.name!r}, {ds.time.values[-1]:g} s ({ds.attrs['wall_time_s']:.3f} s wall)")
    click.echo("final q: " + ", ".join(final))
    if m.n_muscles:
        frac = np.nanmax(ds.force.values, axis=0) / m.fo
        worst = int(np.nanargmax(frac))
        click.echo(f"largest force: {m.muscle_names[worst]} {100 * frac[worst]:.1f} % of its maximal isometric "
                   f"force")
    click.echo(f"run status: {ds.attrs['run_status']}")
    print_warnings(targets, json.loads(ds.attrs["run_warnings"]))
    if ds.attrs["run_status"] != "completed":
        ctx.exit(EXIT_STOPPED)
