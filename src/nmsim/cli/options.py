"""The options and the steps that nmsim's run commands share, each written once.

``simulate``, ``track``, ``static-opt`` and ``forward`` take many of the same
options (the model, the motion and its cut-off, the criterion, the gains, the
output files) and go through the same steps (check the output targets, load
the model, parse the cut-off and the gains, run and write with Ctrl-C leaving
nothing behind, print the run's warnings). They are defined here; a command
lists the ones it takes, with its own help text where its meaning differs::

    @options("model", "motion", "criterion", model={"default": "arm26"})
    def cmd(model, motion, criterion): ...

Options are added in the order given, so ``--help`` lists them in that order.
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import click

from nmsim.cli.main import EXIT_INTERRUPTED, warning_line

__all__ = ["COMPILED", "OPTIONS", "check_input_file", "compile_notice", "interrupt_writes_nothing",
           "motion_command_inputs", "options", "parse_cutoff", "parse_gains", "print_warnings", "say_if_compiling",
           "LazyChoice"]


class LazyChoice(click.ParamType):
    """A choice whose values come from a module imported only when needed, so
    that ``nmsim --help`` and the early output checks do not import it."""

    name = "choice"

    def __init__(self, load):
        self._load = load

    def get_metavar(self, param, *args, **kwargs):
        return "[" + "|".join(self._load()) + "]"

    def convert(self, value, param, ctx):
        choices = tuple(self._load())
        if value in choices:
            return value
        self.fail(f"{value!r} is not one of {', '.join(map(repr, choices))}.", param, ctx)


def _inner_modes():
    from nmsim.control.inner_loop import INNER_MODES

    return INNER_MODES


def _integrators():
    from nmsim.simulation.integrators import INTEGRATORS

    return tuple(INTEGRATORS)


_FILE = click.Path(dir_okay=False, path_type=Path)

#: Every shared option: name -> (flags, click.option keyword arguments).
OPTIONS = {
    "model": (("--model",), dict(default="arm26", show_default=True, metavar="NAME|FILE",
                                 help="Built-in model name or TOML model file.")),
    "motion": (("--motion",), dict(required=True, type=_FILE, metavar="FILE",
                                   help="Motion: .mot/.sto (OpenSim IK) or CSV (time, then one column per joint, "
                                        "rad).")),
    "criterion": (("--criterion",), dict(default="activation-squared", show_default=True, metavar="CRITERION",
                                         help="Force-sharing criterion: activation-squared (OpenSim's sum a^2), "
                                              "20, 21, 25, 27 or a name.")),
    "alpha": (("--alpha",), dict(type=float, default=None, help="Shift of criterion (21), in [0, 1] (default 1/3).")),
    "cutoff": (("--cutoff",), dict(default=None, metavar="HZ",
                                   help="Low-pass cut-off of the coordinates, Hz, as OpenSim filters them "
                                        "(default 6; 0 or none: no filtering).")),
    "t_start": (("--t-start",), dict(type=float, default=None,
                                     help="Start of the span, s (default: the motion's first sample).")),
    "t_end": (("--t-end",), dict(type=float, default=None,
                                 help="End of the span, s (default: the motion's last sample).")),
    "duration": (("--duration",), dict(type=float, required=True, help="Simulated time, s.")),
    "kp": (("--kp",), dict(default=None, metavar="KP",
                           help="Outer-loop gain kp, 1/s^2: one number or one per joint (a,b).")),
    "kd": (("--kd",), dict(default=None, metavar="KD",
                           help="Outer-loop gain kd, 1/s: one number or one per joint (a,b).")),
    "kf": (("--kf",), dict(type=float, default=None, help="Inner force-loop gain kf, 1/s.")),
    "inner_loop": (("--inner-loop",), dict(type=LazyChoice(_inner_modes), default=None,
                                           help="Inner force loop: the paper's u = a, or inverting the activation "
                                                "dynamics.")),
    "start": (("--start",), dict(type=click.Choice(["rest", "trajectory"]), default=None,
                                 help="Initial state: at rest at q_des(0), or moving with qdot_des(0).")),
    "envelope": (("--envelope",), dict(type=click.Choice(["instantaneous", "reachable"]), default=None,
                                       help="The QP's force bounds: the envelope (12) now, or the forces "
                                            "the activations reach by the next tick.")),
    "reserve_cover": (("--reserve-cover",), dict(type=float, default=None, metavar="SHARE",
                                                 help="Share in [0, 1] of the muscles' torque shortfall R (F_des - F) "
                                                      "that the coordinate actuators (reserves) take at each tick "
                                                      "(default 0).")),
    "perturbation": (("--perturbation",), dict(type=_FILE, default=None, metavar="FILE.toml",
                                               help="Perturbations the controller does not know: a TOML file of "
                                                    "[[perturbation]] tables (kind = force, field or torque; "
                                                    "docs/experiments.md).")),
    "sensory_delay": (("--sensory-delay",), dict(type=float, default=None, metavar="S",
                                                 help="Delay of the q and qdot the outer loop senses, s (whole control "
                                                      "steps; default 0).")),
    "force_delay": (("--force-delay",), dict(type=float, default=None, metavar="S",
                                             help="Delay of the tendon forces the force loop senses, s (default 0).")),
    "motor_noise": (("--motor-noise",), dict(type=float, default=None, metavar="K",
                                             help="Signal-dependent excitation noise, SD = K u (default 0).")),
    "sensory_noise_q": (("--sensory-noise-q",), dict(type=float, default=None, metavar="SD",
                                                     help="Noise on the sensed q, SD in rad or m (default 0).")),
    "sensory_noise_qdot": (("--sensory-noise-qdot",), dict(type=float, default=None, metavar="SD",
                                                           help="Noise on the sensed qdot, SD in rad/s or m/s "
                                                                "(default 0).")),
    "seed": (("--seed",), dict(type=int, default=None, help="Seed of the noise (default 0).")),
    "control_rate": (("--control-rate",), dict(type=float, default=None, help="Controller rate, Hz (default 1000).")),
    "save_every": (("--save-every",), dict(type=int, default=None,
                                           help="Keep every n-th control tick (default 1: all).")),
    "substeps": (("--substeps",), dict(type=int, default=None, help="Integration steps per control step.")),
    "integrator": (("--integrator",), dict(type=LazyChoice(_integrators), default=None,
                                           help="Plant integrator: split (compiled, default) or radau (slow oracle).")),
    "allow_out_of_range": (("--allow-out-of-range",), dict(
        is_flag=True, help="Use a motion far outside the model's joint ranges (refused by default: degrees?).")),
    "strict": (("--strict",), dict(is_flag=True, help="Refuse a model with plausibility warnings (exit 2).")),
    "out": (("--out", "out"), dict(required=True, type=_FILE, metavar="FILE.nc",
                                   help="Result file (NetCDF), written atomically.")),
    "sto": (("--sto", "sto"), dict(default=None, metavar="PREFIX",
                                   help="Also write OpenSim storage files PREFIX_*.sto.")),
    "force": (("--force",), dict(is_flag=True, help="Overwrite existing output files (regular files only).")),
    "external_loads": (("--external-loads",), dict(type=_FILE, default=None, metavar="FILE.xml",
                                                   help="OpenSim ExternalLoads file (its data file next to it): "
                                                        "ground reactions and other measured loads.")),
    "actuators": (("--actuators",), dict(type=_FILE, default=None, metavar="FILE.xml",
                                         help="OpenSim actuator set (CoordinateActuator, PointActuator, "
                                              "TorqueActuator): reserves and residuals added for this run.")),
}


#: The options of issue 21's disturbances, in the order the commands list them.
DISTURBANCE_OPTIONS = ("perturbation", "sensory_delay", "force_delay", "motor_noise", "sensory_noise_q",
                       "sensory_noise_qdot", "seed")


def disturbance_run_options(model, perturbation=None, **values) -> dict:
    """The run options of the disturbance flags given (``None``: not given), with the
    ``--perturbation`` file read and its frames and coordinates checked on ``model``
    (a bad file is the user's one-line error); the delays' and noises' values are
    validated by the run's settings."""
    from nmsim.cli.main import user_input

    out = {k: v for k, v in values.items() if v is not None}
    if perturbation is not None:
        from nmsim.simulation.perturbation import pack_perturbations, read_perturbations

        with user_input("--perturbation: "):
            out["perturbation"] = read_perturbations(perturbation)
            pack_perturbations(model, out["perturbation"])
    return out


def run_extras(model, external_loads, actuators, option_names=()):
    """``(model with the --actuators added, ExternalLoads or None)``: the files read and
    checked against the model, a bad file the user's one-line error."""
    from nmsim.analysis.inverse_dynamics import with_actuators
    from nmsim.cli.main import user_input
    from nmsim.io.external_loads import read_external_loads

    if actuators is not None:
        with user_input("--actuators: ", options=option_names):
            model = with_actuators(model, actuators)
    loads = None
    if external_loads is not None:
        with user_input("--external-loads: ", options=option_names):
            loads = read_external_loads(external_loads)
            loads.check_model(model)
    return model, loads


def options(*names, **overrides):
    """Decorator adding the shared options ``names`` (keys of :data:`OPTIONS`)
    to a click command, in that order; ``overrides[name]`` is a dict of
    click.option arguments that replace the shared ones for this command
    (its own default or help text)."""
    unknown = sorted(set(names).union(overrides) - set(OPTIONS))
    if unknown:
        raise KeyError(f"no shared option {', '.join(unknown)}")

    def decorate(f):
        for name in reversed(names):   # click lists the options in the order they decorate
            flags, kwargs = OPTIONS[name]
            f = click.option(*flags, **{**kwargs, **overrides.get(name, {})})(f)
        return f

    return decorate


def parse_cutoff(text, option: str = "--cutoff"):
    """``--cutoff`` text -> Hz; None for ``0``/``none`` (no filtering); the
    default (``text`` None) is 6 Hz, OpenSim's."""
    value = "6" if text is None else str(text).strip().lower()
    if value in ("none", "0", "0.0"):
        return None
    try:
        hz = float(value)
    except ValueError:
        raise ValueError(f"{option} must be a frequency in Hz, 0 or 'none', got {text!r}") from None
    if not hz > 0:
        raise ValueError(f"{option} must be > 0 Hz (or 0/'none' for no filtering), got {text!r}")
    return hz


def parse_gains(name: str, text: str | None):
    """``"400"`` -> 400.0; ``"400,300"`` -> (400.0, 300.0) (one per joint); None -> None."""
    if text is None:
        return None
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"{name} must be a number or comma-separated numbers (one per joint), "
                         f"got {text!r}") from None
    return values[0] if len(values) == 1 else values


def check_input_file(path: Path) -> None:
    """``ValueError`` unless ``path`` is an existing file."""
    if not Path(path).is_file():
        raise ValueError(f"{path} does not exist or is not a file")


def motion_command_inputs(*, targets, force, model, strict, criterion, alpha, motion, cutoff, option_names):
    """The first steps of a command on a measured motion (track, static-opt),
    in the order that makes a mistake cost nothing: (1) every output target
    checked (:func:`nmsim.io.safety.check_output_target`), (2) the model
    loaded (its warnings printed, or refused with ``strict``), the criterion,
    the motion file and the cut-off checked. Returns ``(model, cutoff_hz)``;
    a bad input raises the user's one-line error."""
    from nmsim.cli.main import user_input
    from nmsim.cli.simulate_cmd import load_checked_model
    from nmsim.control.force_sharing.criteria import get_criterion
    from nmsim.io.safety import check_output_target

    for target in targets:
        check_output_target(target, force=force)
    m = load_checked_model(model, strict=strict)
    with user_input("--criterion: "):
        get_criterion(criterion, alpha=alpha)
    with user_input("--motion: ", options=option_names):
        check_input_file(motion)
    with user_input(options=option_names):
        hz = parse_cutoff(cutoff)
    return m, hz


@contextmanager
def interrupt_writes_nothing(ctx, out):
    """Run and write inside: Ctrl-C prints that nothing was written to ``out``
    (the writes are atomic) and exits with :data:`EXIT_INTERRUPTED`."""
    try:
        yield
    except KeyboardInterrupt:
        click.echo(f"nmsim: interrupted; nothing written to {out}", err=True)
        ctx.exit(EXIT_INTERRUPTED)


#: What a run command compiles on its first call: (module, function, what, about how long on 2 cores),
#: the times those of the README (benchmarks/bench.py (f), fresh venvs; the closed loop's 4 min 13 s
#: in the README's `nmsim reproduce` of 2026-12-21, session 5).
COMPILED = {
    "closed loop": ("simulation/kernel", "closed_loop_kernel", "the closed-loop kernel", "2-5 min"),
    "forward": ("simulation/forward", "forward_kernel", "the forward-run kernel", "about 1-3 min"),
}


def compile_notice(kind: str) -> str | None:
    """The line a command prints (on stderr) before a run whose kernel is not
    in nmsim's cache yet, so that a first run's wait is explained and not a
    progress bar at 0 %; None when it is cached (or nmsim cannot tell:
    :func:`nmsim._jit_cache.is_cached`)."""
    from nmsim._jit_cache import is_cached

    module, function, what, how_long = COMPILED[kind]
    if is_cached(module, function) is not False:
        return None
    return (f"nmsim: compiling {what}, once for this version of nmsim ({how_long} on 2 cores); "
            f"later runs load it from the cache")


def say_if_compiling(kind: str) -> None:
    """Print :func:`compile_notice` on stderr if there is one."""
    line = compile_notice(kind)
    if line:
        click.echo(line, err=True)


def print_warnings(written, warnings) -> None:
    """The last lines of a run command: ``wrote FILE, ...`` then each of the
    run's warnings as ``nmsim: warning: ...``."""
    click.echo("wrote " + ", ".join(map(str, written)))
    for w in warnings:
        warning_line(w)
