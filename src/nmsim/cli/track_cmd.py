"""``nmsim track``: the closed loop tracking a measured motion (nmsim's CMC) to
NetCDF, and OpenSim ``.sto`` files.

Order of work, as ``nmsim simulate``: (1) every output target is checked
(``--out``, and with ``--sto PREFIX`` the files ``PREFIX_states.sto``,
``PREFIX_controls.sto`` and ``PREFIX_forces.sto``; ``--force`` replaces them);
(2) the options are validated and the model and motion loaded; (3) the memory
the run needs is estimated; (4) the run (:func:`nmsim.track`); (5) the atomic
writes; (6) the summary: the run's line of the ``nmsim reproduce`` table and
the tracking error per joint against the filtered motion.

Bad options print one line ``nmsim: error: ...`` and exit 2. Exit 0 when the
run completed, 1 when it stopped early (the files still hold the data up to
the stop) or when its QP fell back on more than half of the ticks (run status
``"unreliable: ..."``).
"""

from __future__ import annotations

import click

from nmsim.cli.main import OneLineCommand, cli, option_errors, user_input
from nmsim.cli.options import (DISTURBANCE_OPTIONS, disturbance_run_options, interrupt_writes_nothing,
                               motion_command_inputs, options, parse_gains, print_warnings, say_if_compiling)
from nmsim.cli.simulate_cmd import exit_unless_completed

#: Exit status of a run that stopped early (the result files are still written).
EXIT_STOPPED = 1
_OPTION_NAMES = ("t_start", "t_end", "cutoff_hz", "control_rate", "save_every", "inner_loop", "substeps",
                 "kp", "kd", "kf", "integrator", "criterion", "alpha", "motion", "start", "envelope", "external_loads",
                 "actuators", "reserve_cover", *DISTURBANCE_OPTIONS[1:])


@cli.command("track", cls=OneLineCommand,
             short_help="Track a measured motion in closed loop (OpenSim's CMC).")
@options("model", "motion", "criterion", "alpha", "cutoff", "t_start", "t_end", "kp", "kd", "kf", "inner_loop",
         "start", "envelope", "reserve_cover", "control_rate", "save_every", "substeps", "external_loads", "actuators",
         *DISTURBANCE_OPTIONS, "allow_out_of_range",
         "strict", "out", "sto", "force",
         t_start={"help": "Start of the span tracked, s (default: the motion's first sample)."},
         t_end={"help": "End of the span tracked, s (default: the motion's last sample)."},
         kp={"help": "Outer-loop gain kp, 1/s^2: one number or one per joint (a,b) (default 5000)."},
         kd={"help": "Outer-loop gain kd, 1/s: one number or one per joint (a,b) (default 141.42 = 2 sqrt(5000))."},
         kf={"help": "Inner force-loop gain kf, 1/s (default 400)."},
         inner_loop={"help": "Inner force loop (default inverse-activation)."},
         start={"help": "Initial state: moving with the motion (trajectory, default) or at rest."},
         envelope={"help": "The QP's force bounds: the forces the activations reach by the next tick "
                           "(reachable, default) or the envelope (12) now (instantaneous)."},
         substeps={"help": "Integration steps per control step (default 2, i.e. h = 0.5 ms at 1 kHz)."},
         allow_out_of_range={"help": "Track a motion far outside the model's joint ranges (refused by default: "
                                     "degrees?)."},
         sto={"help": "Also write PREFIX_states.sto, PREFIX_controls.sto and PREFIX_forces.sto (OpenSim storage "
                      "files)."})
@click.pass_context
def track_cmd(ctx, model, motion, criterion, alpha, cutoff, t_start, t_end, kp, kd, kf, inner_loop, start, envelope,
              reserve_cover, control_rate, save_every, substeps, external_loads, actuators, perturbation, sensory_delay,
              force_delay, motor_noise, sensory_noise_q, sensory_noise_qdot, seed, allow_out_of_range, strict, out, sto,
              force):
    """Track the measured motion FILE with the closed loop (computed torque,
    the criterion's QP, the inner force loop) over the motion's time span and
    write FILE.nc (and the .sto files with --sto, timed in the motion's time).
    Prints the run's summary line and the tracking error per joint. Exit 0 when
    the run completed, 1 when it stopped early or fell back on more than half
    of its ticks (run status "unreliable"), 2 for a user error."""
    from nmsim.analysis import track as tk

    sto_files = tk.sto_paths(sto) if sto is not None else {}
    m, hz = motion_command_inputs(targets=[out, *sto_files.values()], force=force, model=model,   # (1), (2)
                                  strict=strict, criterion=criterion, alpha=alpha, motion=motion, cutoff=cutoff,
                                  option_names=_OPTION_NAMES)

    from nmsim.analysis.summary import summarize, summary_lines
    from nmsim.cli.options import run_extras
    from nmsim.io.dataset import write_netcdf

    m, loads = run_extras(m, external_loads, actuators, _OPTION_NAMES)

    with user_input(options=_OPTION_NAMES):
        run_options = {"kp": parse_gains("--kp", kp), "kd": parse_gains("--kd", kd), "kf": kf, "inner_loop": inner_loop,
                   "start": start, "control_rate": control_rate, "substeps": substeps, "save_every": save_every,
                   "alpha": alpha, "envelope": envelope, "reserve_cover": reserve_cover}
        run_options = {k: v for k, v in run_options.items() if v is not None}
    run_options.update(disturbance_run_options(m, perturbation, sensory_delay=sensory_delay, force_delay=force_delay,
                                               motor_noise=motor_noise, sensory_noise_q=sensory_noise_q,
                                               sensory_noise_qdot=sensory_noise_qdot, seed=seed))
    say_if_compiling("closed loop")
    with interrupt_writes_nothing(ctx, out):   # (3) nmsim.simulate refuses a run too large for memory before it allocates
        with option_errors(options=_OPTION_NAMES):   # its checks raise Option*Error; anything else is a bug
            ds = tk.track(m, motion, criterion=criterion, cutoff_hz=hz, t_start=t_start, t_end=t_end,   # (4)
                          allow_out_of_range=allow_out_of_range, external_loads=loads, **run_options)
        write_netcdf(ds, out, force=force)                                   # (5)
        if sto is not None:
            tk.write_sto(ds, sto, force=force)

    import json

    s = summarize(ds)                                                        # (6)
    status = s["run_status"]
    label = s["criterion"] or ds.attrs.get("criterion_name") or str(criterion)
    click.echo(f"track {motion.name}, criterion {label}, model "
               f"{ds.attrs.get('model_name', model)!r}, {ds.attrs['t_start']:.6g}-{ds.attrs['t_end']:.6g} s, "
               f"cut-off {ds.attrs['cutoff_hz'] or 'none'} Hz")
    for line in summary_lines({str(label): s}):
        click.echo(line)
    e_max, e_rms = json.loads(ds.attrs["tracking_error_max"]), json.loads(ds.attrs["tracking_error_rms"])
    unit = {j: "mrad" if u == "rad" else "mm" for j, u in json.loads(ds.attrs["tracking_error_units"]).items()}
    width = max(len(j) for j in e_max)
    for j in e_max:
        click.echo(f"  {j:<{width}}  tracking error max {1e3 * e_max[j]:.3f} {unit[j]}, RMS {1e3 * e_rms[j]:.3f} "
                   f"{unit[j]}")
    click.echo(f"run status: {status}")
    print_warnings([out, *sto_files.values()], s["run_warnings"])
    exit_unless_completed(ctx, status, out, s["duration_s"])
