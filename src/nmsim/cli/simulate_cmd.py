"""``nmsim simulate`` (one closed-loop run to NetCDF) and ``nmsim reproduce``
(the four runs and Figs. 10-13 of Rengifo et al. 2010).

Order of work, so that a mistake costs nothing: (1) the output target is
checked (:func:`nmsim.io.safety.check_output_target`: folder writable, target
a regular file or absent, ``--force`` to replace one); (2) every option is
validated and the model loaded (its plausibility warnings printed, or refused
with ``--strict``); (3) the memory the run needs is estimated and a run above
the limit refused (:func:`nmsim.io.limits.check_output_size`); only then (4)
the run, (5) the atomic write and (6) the summary line.

Bad options print one line ``nmsim: error: ...`` and exit 2 (no usage block,
no traceback). ``nmsim simulate`` exits 0 when the run completed and 1 when it
stopped early (the file is still written, holding the data up to the stop).
"""

from __future__ import annotations

from pathlib import Path

import click

from nmsim.cli.main import EXIT_INTERRUPTED, OneLineCommand, cli, user_input, warning_line
from nmsim.cli.options import (DISTURBANCE_OPTIONS, disturbance_run_options, interrupt_writes_nothing, options,
                               parse_cutoff, parse_gains, print_warnings, say_if_compiling)

#: Exit status of a run that stopped early (the result file is still written).
EXIT_STOPPED = 1
#: Python names of the options, for messages spelled with option names.
_OPTION_NAMES = ("save_every", "control_rate", "inner_loop", "duration", "substeps", "alpha", "tm",
                 "kp", "kd", "kf", "integrator", "criterion", "start", "envelope", *DISTURBANCE_OPTIONS[1:])


def criteria_lines() -> list[str]:
    """One line per force-sharing criterion: key, name and what it minimizes."""
    from nmsim.control.force_sharing import criteria as cr

    listing = getattr(cr, "list_criteria", None)
    if listing is not None:
        pairs = listing()
    else:   # older criteria module: the first sentence of each class docstring
        pairs = [(k, " ".join((type(cr.get_criterion(k)).__doc__ or "").split(". ")[0].split()).replace("``", ""))
                 for k in cr.CRITERIA]
    rows = []
    for key, text in pairs:
        name = cr.get_criterion(key).name
        rows.append((str(key) if str(key).isdigit() else "", name, text))
    w = max(len(r[1]) for r in rows)
    return [f"{k:<4} {n:<{w}}  {t}".rstrip() for k, n, t in rows]


def _list_criteria(ctx, param, value):
    if not value or ctx.resilient_parsing:
        return
    for line in criteria_lines():
        click.echo(line)
    ctx.exit(0)


def load_checked_model(source, *, strict: bool):
    """Load a model for a command: print each plausibility warning as
    ``nmsim: warning: ...`` or, with ``strict``, refuse the model (one line,
    exit 2). Returns the model."""
    from nmsim.errors import ModelWarningError
    from nmsim.models import load_model

    with user_input("--model: ", ()):
        model = load_model(source)
    warnings = model_warning_lines(source, getattr(model, "warnings", ()) or ())
    if strict and warnings:
        more = f" (and {len(warnings) - 1} more warning{'s' if len(warnings) > 2 else ''})" if len(warnings) > 1 else ""
        raise ModelWarningError(f"{warnings[0]}{more}; --strict turns model warnings into errors")
    for w in warnings:
        warning_line(w)
    return model


@cli.command("simulate", cls=OneLineCommand,
             short_help="Run one closed-loop simulation into a NetCDF file.")
@click.option("--list-criteria", is_flag=True, is_eager=True, expose_value=False, callback=_list_criteria,
              help="List the force-sharing criteria, one line each, and exit.")
@options("model", "criterion", "alpha", model={"default": "rengifo2010"},
         criterion={"default": None, "required": True, "show_default": False,
                    "help": "Force-sharing criterion: 20, 21, 25, 27 or a name (see --list-criteria)."})
@click.option("--tm", type=float, default=None, help="Half period of motion (16), s (default 3).")
@click.option("--trajectory", "trajectory_file", default=None, metavar="FILE",
              type=click.Path(dir_okay=False, path_type=Path),
              help="Desired motion: .mot/.sto (OpenSim) or CSV (time, then one column per joint, rad).")
@options("cutoff", "duration", "kp", "kd", "kf", "inner_loop", "control_rate", "save_every", "substeps", "integrator",
         "start", "envelope", *DISTURBANCE_OPTIONS, "allow_out_of_range", "strict", "out", "force",
         cutoff={"help": "Low-pass cut-off for --trajectory, Hz, as OpenSim filters coordinates "
                         "(default 6; 0 or none: no filtering)."},
         duration={"default": 5.0, "required": False, "show_default": True},
         kf={"help": "Inner force-loop gain kf, 1/s (paper: 10)."},
         substeps={"help": "Integration steps per control step (default 5, i.e. h = 0.2 ms at 1 kHz)."},
         start={"help": "Initial state: at rest at q_des(0) (default), or moving with qdot_des(0) (measured motion)."},
         allow_out_of_range={"help": "Use a --trajectory far outside the model's joint ranges (refused by default: "
                                     "degrees?)."},
         force={"help": "Overwrite FILE.nc if it exists (a regular file only)."})
@click.pass_context
def simulate_cmd(ctx, model, criterion, alpha, tm, trajectory_file, cutoff, duration, kp, kd, kf, inner_loop, control_rate,
                 save_every, substeps, integrator, start, envelope, perturbation, sensory_delay, force_delay,
                 motor_noise, sensory_noise_q, sensory_noise_qdot, seed, allow_out_of_range, strict, out, force):
    """Run one closed loop of Rengifo et al. (2010) and write it to FILE.nc.

    Prints the run's line of the ``nmsim reproduce`` table (peak elbow error,
    the worst muscle's windows out of its envelope, time with saturated
    activation, QP fallbacks) and warns when more than 5 % of the ticks fell
    back. Exit 0 when the run completed, 1 when it stopped early (the file
    still holds the data up to the stop) or fell back on more than half of
    its ticks (run status "unreliable"), 2 for a user error.
    """
    from nmsim.io.safety import check_output_target

    check_output_target(out, force=force)                 # (1) before any work

    from nmsim.analysis.summary import summarize, summary_lines
    from nmsim.control import trajectory as trajectory_module
    from nmsim.control.force_sharing.criteria import get_criterion
    from nmsim.io.dataset import write_netcdf
    from nmsim.io.limits import check_output_size
    from nmsim.simulation.settings import make_settings

    m = load_checked_model(model, strict=strict)         # (2)
    with user_input("--criterion: "):
        get_criterion(criterion)
    with user_input(options=_OPTION_NAMES):
        run_options = {"kp": parse_gains("--kp", kp), "kd": parse_gains("--kd", kd), "kf": kf, "inner_loop": inner_loop,
                   "control_rate": control_rate, "substeps": substeps, "save_every": save_every,
                   "integrator": integrator, "start": start, "envelope": envelope}
        run_options = {k: v for k, v in run_options.items() if v is not None}
    run_options.update(disturbance_run_options(m, perturbation, sensory_delay=sensory_delay, force_delay=force_delay,
                                               motor_noise=motor_noise, sensory_noise_q=sensory_noise_q,
                                               sensory_noise_qdot=sensory_noise_qdot, seed=seed))
    with user_input(options=_OPTION_NAMES):
        motion = {"tm": tm}
        default = getattr(trajectory_module, "default_trajectory", None)
        if trajectory_file is not None:
            motion = {"trajectory": _measured(trajectory_module, trajectory_file, m, cutoff, tm)}
            from nmsim.analysis.motion import check_motion_range

            check_motion_range(motion["trajectory"], m, str(trajectory_file), allow_out_of_range=allow_out_of_range)
        elif cutoff is not None:
            raise ValueError("--cutoff filters --trajectory FILE; give --trajectory too")
        elif default is not None:   # the motion simulate() will use (validates tm)
            motion = {"trajectory": _default_motion(default, m, tm)}
        settings = make_settings(m.n_joints, criterion=criterion, alpha=alpha, duration=duration,
                                 **motion, **run_options)
    check_output_size(settings.n_steps, m.n_joints, m.n_muscles, save_every=settings.save_every)  # (3)
    if trajectory_file is not None:
        from nmsim.analysis.motion import past_end_warning

        late = past_end_warning(motion["trajectory"], duration, names=("--duration", f"--trajectory {trajectory_file}"))
        if late:
            warning_line(late)

    from nmsim.analysis.motion import mark_unreliable
    from nmsim.simulation import api

    say_if_compiling("closed loop")
    with interrupt_writes_nothing(ctx, out):
        ds = api.simulate(m, criterion=criterion, alpha=alpha, duration=duration, **run_options,  # (4)
                          **(motion if trajectory_file is not None else {"tm": tm}))
        mark_unreliable(ds)
        write_netcdf(ds, out, force=force)                                        # (5)

    s = summarize(ds)                                                             # (6)
    status = s["run_status"]
    label = s["criterion"] or criterion   # a named criterion has no equation number
    click.echo(f"criterion ({label}) {ds.attrs.get('criterion_name', '')}, model "
               f"{ds.attrs.get('model_name', model)!r}, {duration:g} s")
    for line in summary_lines({str(label): s}):
        click.echo(line)
    click.echo(f"run status: {status}")
    print_warnings([out], s["run_warnings"])
    exit_unless_completed(ctx, status, out, s["duration_s"])


def exit_unless_completed(ctx, status: str, out, duration_s: float) -> None:
    """After a closed-loop run that did not complete (stopped early, or
    ``"unreliable"``: its QP fell back on most ticks), its last line, then exit
    :data:`EXIT_STOPPED`; nothing after a completed run."""
    if status == "completed":
        return
    if status.startswith("unreliable"):
        click.echo(f"nmsim: run {status}; {out} holds the whole run", err=True)
    else:
        click.echo(f"nmsim: run stopped early ({status}); {out} holds the data up to t = {duration_s:g} s", err=True)
    ctx.exit(EXIT_STOPPED)


def _default_motion(default, model, tm):
    """``default(model, tm)``, its refusal spelled for the command: the motion
    to give is ``--trajectory FILE``, not a Python object."""
    import re

    try:
        return default(model, tm)
    except ValueError as exc:
        text = " ".join(str(exc).split())
        raise ValueError(re.sub(r"give (a )?trajectory\b.*$", "give --trajectory FILE (a .mot/.sto or CSV motion)",
                                text)) from None


def model_warning_lines(source, warnings) -> list[str]:
    """The model's plausibility warnings, each naming ``source`` once (a
    warning about a file names it already)."""
    from pathlib import Path

    names = (f"{source}:", f"{Path(str(source)).name}:")
    return [w if w.startswith(names) else f"{source}: {w}" for w in map(str, warnings)]


def _measured(trajectory_module, path, model, cutoff, tm):
    """The :class:`~nmsim.control.trajectory.MeasuredTrajectory` of
    ``--trajectory FILE --cutoff HZ`` (``none`` or 0: unfiltered)."""
    if tm is not None:
        raise ValueError("--tm sets the paper's motion (16); it cannot go with --trajectory")
    return trajectory_module.MeasuredTrajectory.from_file(path, model, cutoff_hz=parse_cutoff(cutoff))


def summary_table(summary: dict) -> list[str]:
    """The lines of the table printed by ``nmsim reproduce`` (see
    :func:`nmsim.analysis.summary.summary_lines`)."""
    from nmsim.analysis.summary import summary_lines

    return summary_lines(summary)


@cli.command("reproduce", cls=OneLineCommand,
             short_help="Reproduce the paper's Section 5: 4 runs, Figs. 10-13.")
@click.option("--out", "out_dir", default="reproduction", show_default=True,
              type=click.Path(file_okay=False, path_type=Path),
              help="Directory for c20.nc ... c27.nc, Figs. 10-13 and summary.json.")
@options("model", "strict", "force", model={"default": "rengifo2010"},
         force={"help": "Overwrite existing files in DIR (regular files only)."})
@click.option("--no-progress", is_flag=True, help="Do not show the progress bar.")
@click.pass_context
def reproduce_cmd(ctx, out_dir, model, strict, force, no_progress):
    """Run the paper's Section 5 (tm = 3 s, 0-5 s; criteria 20, 21, 25, 27) and
    write results, Figs. 10-13 and summary.json into DIR. Every target is
    checked before the first run."""
    from nmsim import reproduce as rp

    rp.check_targets(out_dir, force=force)
    m = load_checked_model(model, strict=strict)
    say_if_compiling("closed loop")
    try:
        summary = rp.reproduce(out_dir, force=force, progress=not no_progress, model=m)
    except KeyboardInterrupt:
        click.echo(f"nmsim: interrupted; files already finished in {out_dir} are complete", err=True)
        ctx.exit(EXIT_INTERRUPTED)
    for line in summary_table(summary):
        click.echo(line)
    for key, s in summary.items():
        if key != "settings":
            for w in s.get("run_warnings", []):
                warning_line(f"criterion ({key}): {w}")
    click.echo(f"wrote {out_dir}/ (c20.nc c21.nc c25.nc c27.nc, fig10-13 PNGs, summary.json)")

