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

from pathlib import Path

import click

from nmsim.cli.main import EXIT_INTERRUPTED, OneLineCommand, cli, option_errors, user_input, warning_line
from nmsim.cli.simulate_cmd import _LazyChoice, exit_unless_completed
from nmsim.cli.static_opt_cmd import _cutoff

#: Exit status of a run that stopped early (the result files are still written).
EXIT_STOPPED = 1
_OPTION_NAMES = ("t_start", "t_end", "cutoff_hz", "control_rate", "save_every", "inner_loop", "substeps",
                 "kp", "kd", "kf", "integrator", "criterion", "alpha", "motion", "start")


def _inner_modes():
    from nmsim.control.inner_loop import INNER_MODES

    return INNER_MODES


@cli.command("track", cls=OneLineCommand,
             short_help="Track a measured motion with the closed loop (OpenSim's CMC).")
@click.option("--model", default="arm26", show_default=True, metavar="NAME|FILE",
              help="Built-in model name or TOML model file.")
@click.option("--motion", required=True, type=click.Path(dir_okay=False, path_type=Path), metavar="FILE",
              help="Motion: .mot/.sto (OpenSim IK) or CSV (time, then one column per joint, rad).")
@click.option("--criterion", default="activation-squared", show_default=True, metavar="CRITERION",
              help="Force-sharing criterion: activation-squared (OpenSim's sum a^2), 20, 21, 25, 27 or a name.")
@click.option("--alpha", type=float, default=None, help="Shift of criterion (21), in [0, 1] (default 1/3).")
@click.option("--cutoff", default=None, metavar="HZ",
              help="Low-pass cut-off of the coordinates, Hz, as OpenSim filters them (default 6; 0 or none: no filtering).")
@click.option("--t-start", type=float, default=None, help="Start of the span tracked, s (default: the motion's first sample).")
@click.option("--t-end", type=float, default=None, help="End of the span tracked, s (default: the motion's last sample).")
@click.option("--kp", default=None, metavar="KP",
              help="Outer-loop gain kp, 1/s^2: one number or one per joint (a,b) (default 2500).")
@click.option("--kd", default=None, metavar="KD",
              help="Outer-loop gain kd, 1/s: one number or one per joint (a,b) (default 100).")
@click.option("--kf", type=float, default=None, help="Inner force-loop gain kf, 1/s (default 200).")
@click.option("--inner-loop", type=_LazyChoice(_inner_modes), default=None,
              help="Inner force loop (default inverse-activation).")
@click.option("--start", type=click.Choice(["rest", "trajectory"]), default=None,
              help="Initial state: moving with the motion (trajectory, default) or at rest.")
@click.option("--control-rate", type=float, default=None, help="Controller rate, Hz (default 1000).")
@click.option("--save-every", type=int, default=None, help="Keep every n-th control tick (default 1: all).")
@click.option("--substeps", type=int, default=None, help="Integration steps per control step (default 2, i.e. h = 0.5 ms at 1 kHz).")
@click.option("--allow-out-of-range", is_flag=True,
              help="Track a motion far outside the model's joint ranges (refused by default: degrees?).")
@click.option("--strict", is_flag=True, help="Refuse a model with plausibility warnings (exit 2).")
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False, path_type=Path),
              metavar="FILE.nc", help="Result file (NetCDF), written atomically.")
@click.option("--sto", "sto", default=None, metavar="PREFIX",
              help="Also write PREFIX_states.sto, PREFIX_controls.sto and PREFIX_forces.sto (OpenSim storage files).")
@click.option("--force", is_flag=True, help="Overwrite existing output files (regular files only).")
@click.pass_context
def track_cmd(ctx, model, motion, criterion, alpha, cutoff, t_start, t_end, kp, kd, kf, inner_loop, start,
              control_rate, save_every, substeps, allow_out_of_range, strict, out, sto, force):
    """Track the measured motion FILE with the closed loop (computed torque,
    the criterion's QP, the inner force loop) over the motion's time span and
    write FILE.nc (and the .sto files with --sto, timed in the motion's time).
    Prints the run's summary line and the tracking error per joint. Exit 0 when
    the run completed, 1 when it stopped early or fell back on more than half
    of its ticks (run status "unreliable"), 2 for a user error."""
    from nmsim.io.safety import check_output_target

    check_output_target(out, force=force)                                    # (1) before any work
    from nmsim.analysis import track as tk

    sto_files = tk.sto_paths(sto) if sto is not None else {}
    for p in sto_files.values():
        check_output_target(p, force=force)

    from nmsim.analysis.summary import summarize, summary_lines
    from nmsim.cli.simulate_cmd import _gains, load_checked_model
    from nmsim.control.force_sharing.criteria import get_criterion
    from nmsim.io.dataset import write_netcdf

    m = load_checked_model(model, strict=strict)                             # (2)
    with user_input("--criterion: "):
        get_criterion(criterion, alpha=alpha)
    with user_input("--motion: ", options=_OPTION_NAMES):
        if not motion.is_file():
            raise ValueError(f"{motion} does not exist or is not a file")
    with user_input(options=_OPTION_NAMES):
        hz = _cutoff(cutoff)
        options = {"kp": _gains("--kp", kp), "kd": _gains("--kd", kd), "kf": kf, "inner_loop": inner_loop,
                   "start": start, "control_rate": control_rate, "substeps": substeps, "save_every": save_every,
                   "alpha": alpha}
        options = {k: v for k, v in options.items() if v is not None}
    try:   # (3) nmsim.simulate refuses a run too large for memory before it allocates
        with option_errors(options=_OPTION_NAMES):   # its checks raise Option*Error; anything else is a bug
            ds = tk.track(m, motion, criterion=criterion, cutoff_hz=hz, t_start=t_start, t_end=t_end,   # (4)
                          allow_out_of_range=allow_out_of_range, **options)
        write_netcdf(ds, out, force=force)                                   # (5)
        if sto is not None:
            tk.write_sto(ds, sto, force=force)
    except KeyboardInterrupt:
        click.echo(f"nmsim: interrupted; nothing written to {out}", err=True)
        ctx.exit(EXIT_INTERRUPTED)

    import json

    s = summarize(ds)                                                        # (6)
    status = s["run_status"]
    label = s["criterion"] or ds.attrs.get("criterion_name") or str(criterion)
    click.echo(f"track {motion.name}, criterion {label}, model "
               f"{ds.attrs.get('model_name', model)!r}, {ds.attrs['t_start']:.6g}-{ds.attrs['t_end']:.6g} s, "
               f"cut-off {ds.attrs['cutoff_hz'] or 'none'} Hz")
    for line in summary_lines({str(label): s}):
        click.echo(line)
    e_max, e_rms = json.loads(ds.attrs["tracking_error_max_rad"]), json.loads(ds.attrs["tracking_error_rms_rad"])
    width = max(len(j) for j in e_max)
    for j in e_max:
        click.echo(f"  {j:<{width}}  tracking error max {1e3 * e_max[j]:.3f} mrad, RMS {1e3 * e_rms[j]:.3f} mrad")
    click.echo(f"run status: {status}")
    click.echo(f"wrote {out}" + "".join(f", {p}" for p in sto_files.values()))
    for w in s["run_warnings"]:
        warning_line(w)
    exit_unless_completed(ctx, status, out, s["duration_s"])
