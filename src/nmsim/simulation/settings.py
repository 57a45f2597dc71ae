"""Run settings: every option of a closed-loop run, validated once.

A :class:`RunSettings` is immutable and serialises to JSON (the ``settings``
attribute of every result), so a result says exactly how it was made.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from nmsim.control.force_sharing.criteria import Criterion, get_criterion
from nmsim.control.inner_loop import INNER_MODES, KF_PAPER
from nmsim.control.trajectory import PaperTrajectory, ReachingTrajectory, SampledTrajectory
from nmsim.errors import OptionTypeError, OptionValueError
from nmsim.simulation.integrators import INTEGRATORS

#: Built-in outer-loop gains (1/s^2 and 1/s, every joint), settled in docs/reproduction.md.
KP_DEFAULT = 400.0
KD_DEFAULT = 80.0
#: Inner-loop mode of the built-in runs (docs/reproduction.md).
INNER_DEFAULT = "inverse-activation"
#: Initial states: at rest at q_des(0) (the paper), or moving with the desired
#: velocity qd_des(0) (measured motion, which rarely starts at rest).
START_MODES = ("rest", "trajectory")
START_DEFAULT = "rest"
START_DESCRIPTIONS = {"rest": "at q_des(0) with qdot = 0",
                      "trajectory": "at q_des(0) with qdot = qdot_des(0)"}
#: The QP's force bounds: the instantaneous envelope (12) (the paper: any activation in
#: [a_min, 1] now), or the forces the activation dynamics reach by the next tick
#: (:func:`nmsim.simulation.kernel.reachable_envelope`; docs/walking.md).
ENVELOPE_MODES = ("instantaneous", "reachable")
ENVELOPE_DEFAULT = "instantaneous"
ENVELOPE_DESCRIPTIONS = {
    "instantaneous": "(12) at the fiber state, activation anywhere in [a_min, 1]",
    "reachable": "(12)'s forces at the activations (1) reaches in one control step under u = a_min and u = 1"}
#: The share of the muscles' torque shortfall ``R (F_des - F)`` at a tick that the
#: coordinate actuators take over the step (:func:`nmsim.simulation.kernel.cover_shortfall`):
#: 0, the default, leaves the muscles' lag to the outer loop's feedback.
RESERVE_COVER_DEFAULT = 0.0
#: Feedback delays and noise (issue 21; docs/experiments.md): none by default. The delays
#: are whole control steps, at most MAX_DELAY s.
MAX_DELAY = 1.0
#: The largest motor-noise gain k (excitation SD = k u).
MAX_MOTOR_NOISE = 1.0
#: Controller rate, Hz (sample and hold).
CONTROL_RATE_DEFAULT = 1000.0
#: Integration substeps per control step (h = 0.2 ms at 1 kHz; convergence table in docs/reproduction.md).
SUBSTEPS_DEFAULT = 5
#: Keep every n-th control tick, the default of simulate() and simulate_batch() alike.
SAVE_EVERY_DEFAULT = 1
#: Integrator of the built-in runs (:mod:`nmsim.simulation.integrators`).
INTEGRATOR_DEFAULT = "split"
#: Runaway limits: a run stops when |q| or |qd| of a rotational coordinate exceeds these (rad, rad/s)
Q_LIMIT = 4.0 * math.pi
QD_LIMIT = 200.0
#: ... and of a translational one these (m, m/s: the plausibility checks' largest translation, and
#: a speed no body part of a person reaches)
Q_LIMIT_M = 100.0
QD_LIMIT_M = 50.0


def runaway_limits(units) -> np.ndarray:
    """(n, 2) float64, ``[|q| limit, |qd| limit]`` per coordinate of ``units`` ("rad" or "m")."""
    return np.array([[Q_LIMIT_M, QD_LIMIT_M] if u == "m" else [Q_LIMIT, QD_LIMIT] for u in units],
                    dtype=np.float64).reshape(len(units), 2)


def _positive(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise OptionTypeError(f"{name} must be a number, got {type(value).__name__} {value!r}")
    if not math.isfinite(value) or value <= 0:
        raise OptionValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _nonnegative(name, value, unit):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise OptionTypeError(f"{name} must be a number ({unit}), got {type(value).__name__} {value!r}")
    if not math.isfinite(value) or value < 0:
        raise OptionValueError(f"{name} must be a finite number >= 0 ({unit}), got {value!r}")
    return float(value)


def _gains(name, value, n):
    if isinstance(value, (str, bytes, bool)) or value is None:
        raise OptionTypeError(f"{name} must be a number or {n} numbers (one per joint), got {type(value).__name__} {value!r}")
    try:
        np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise OptionTypeError(f"{name} must be a number or {n} numbers (one per joint), got {type(value).__name__} {value!r}") from None
    arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)) if np.ndim(value) == 0 else np.asarray(value, dtype=float)
    if arr.shape != (n,):
        raise OptionValueError(f"{name} must be a number or {n} numbers (one per joint), got {value!r}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise OptionValueError(f"{name} must be finite and >= 0, got {value!r}")
    return tuple(float(x) for x in arr)


@dataclass(frozen=True)
class RunSettings:
    """All options of one closed-loop run (SI units)."""

    criterion: Criterion
    duration: float = 5.0
    kp: tuple = KP_DEFAULT
    kd: tuple = KD_DEFAULT
    kf: float = KF_PAPER
    inner_loop: str = INNER_DEFAULT
    control_rate: float = CONTROL_RATE_DEFAULT
    substeps: int = SUBSTEPS_DEFAULT
    save_every: int = SAVE_EVERY_DEFAULT
    trajectory: object = field(default_factory=PaperTrajectory)
    integrator: str = INTEGRATOR_DEFAULT
    start: str = START_DEFAULT
    envelope: str = ENVELOPE_DEFAULT
    reserve_cover: float = RESERVE_COVER_DEFAULT
    sensory_delay: float = 0.0
    force_delay: float = 0.0
    motor_noise: float = 0.0
    sensory_noise_q: float = 0.0
    sensory_noise_qdot: float = 0.0
    seed: int = 0
    perturbation: tuple = ()

    def delay_ticks(self, delay) -> int:
        """A delay (s) in control ticks."""
        return int(round(delay * self.control_rate))

    @property
    def disturbed(self) -> bool:
        """Whether the run has a delay, noise or a perturbation (issue 21's experiments)."""
        return bool(self.sensory_delay or self.force_delay or self.motor_noise or self.sensory_noise_q
                    or self.sensory_noise_qdot or self.perturbation)

    @property
    def dt_control(self) -> float:
        return 1.0 / self.control_rate

    @property
    def dt(self) -> float:
        return 1.0 / (self.control_rate * self.substeps)

    @property
    def n_steps(self) -> int:
        """Number of control steps; the result has ``n_steps + 1`` ticks before decimation."""
        return int(round(self.duration * self.control_rate))

    def to_json(self) -> str:
        d = {
            "criterion": self.criterion.describe(),
            "duration_s": self.duration,
            "kp_per_s2": list(self.kp),
            "kd_per_s": list(self.kd),
            "kf_per_s": self.kf,
            "inner_loop": self.inner_loop,
            "control_rate_hz": self.control_rate,
            "substeps": self.substeps,
            "integration_step_s": self.dt,
            "integrator": INTEGRATORS[self.integrator].description,
            "save_every": self.save_every,
            "trajectory": self.trajectory.describe(),
            "initial_state": (START_DESCRIPTIONS[self.start]
                              + ", fibers in static equilibrium (nmsim.simulation.initial)"),
            "force_bounds": ENVELOPE_DESCRIPTIONS[self.envelope],
            "reserve_cover": self.reserve_cover,
        }
        if self.disturbed:   # only when asked: the undisturbed runs' settings stay as they were
            d.update(sensory_delay_s=self.sensory_delay, force_delay_s=self.force_delay,
                     motor_noise=self.motor_noise, sensory_noise_q=self.sensory_noise_q,
                     sensory_noise_qdot=self.sensory_noise_qdot, seed=self.seed,
                     perturbation=[p.describe() for p in self.perturbation])
        if not math.isnan(self.criterion.alpha):   # only for the criteria that have one, (21)
            d["alpha"] = self.criterion.alpha
        return json.dumps(d, sort_keys=True)


def check_reserve_cover(model, reserve_cover) -> None:
    """Refuse ``reserve_cover > 0`` on a model without a coordinate actuator, where it
    would do nothing (``OptionValueError``; give the reserves with ``actuators=``)."""
    if reserve_cover and not any(a.type == "coordinate" for a in getattr(model, "actuators", ())):
        raise OptionValueError(f"reserve_cover ({reserve_cover:g}) needs coordinate actuators (reserves) to take "
                               f"the muscles' shortfall; model {model.name!r} has none (give them with actuators=, "
                               f"or --actuators FILE.xml)")


def make_settings(n_joints, *, criterion, alpha=None, duration=5.0, tm=None, trajectory=None,
                  kp=KP_DEFAULT, kd=KD_DEFAULT, kf=KF_PAPER, inner_loop=INNER_DEFAULT,
                  control_rate=CONTROL_RATE_DEFAULT, substeps=SUBSTEPS_DEFAULT, save_every=SAVE_EVERY_DEFAULT,
                  integrator=INTEGRATOR_DEFAULT, start=START_DEFAULT, envelope=ENVELOPE_DEFAULT,
                  reserve_cover=RESERVE_COVER_DEFAULT, sensory_delay=0.0, force_delay=0.0, motor_noise=0.0,
                  sensory_noise_q=0.0, sensory_noise_qdot=0.0, seed=0, perturbation=None) -> RunSettings:
    """Validate every run option and build :class:`RunSettings`; raises
    ``ValueError``/``TypeError`` naming the argument and the value received."""
    crit = get_criterion(criterion, alpha=alpha)
    duration = _positive("duration", duration)
    control_rate = _positive("control_rate", control_rate)
    kf = _positive("kf", kf)
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise OptionValueError(f"substeps must be an integer >= 1 (integration steps per control step), "
                               f"got {substeps!r}")
    if isinstance(save_every, bool) or not isinstance(save_every, (int, np.integer)) or save_every < 1:
        raise OptionValueError(f"save_every must be an integer >= 1 (keep every n-th control tick), got {save_every!r}")
    n_steps = duration * control_rate
    if abs(n_steps - round(n_steps)) > 1e-9 * max(1.0, n_steps) or round(n_steps) < 1:
        raise OptionValueError(f"duration ({duration} s) must be a whole number (>= 1) of control steps of 1/control_rate = {1 / control_rate} s")
    if not isinstance(integrator, str) or integrator not in INTEGRATORS:
        raise OptionValueError(f"unknown integrator {integrator!r}; choose one of {', '.join(INTEGRATORS)}")
    if inner_loop not in INNER_MODES:
        raise OptionValueError(f"unknown inner_loop {inner_loop!r}; choose one of {INNER_MODES}")
    if start not in START_MODES:
        raise OptionValueError(f"unknown start {start!r}; choose one of {START_MODES}")
    if envelope not in ENVELOPE_MODES:
        raise OptionValueError(f"unknown envelope {envelope!r}; choose one of {ENVELOPE_MODES}")
    if (isinstance(reserve_cover, bool) or not isinstance(reserve_cover, (int, float, np.integer, np.floating))
            or not 0.0 <= float(reserve_cover) <= 1.0):
        raise OptionValueError(f"reserve_cover must be a number in [0, 1] (the share of the muscles' torque "
                               f"shortfall the coordinate actuators take), got {reserve_cover!r}")
    delays = {}
    for name, value in (("sensory_delay", sensory_delay), ("force_delay", force_delay)):
        v = _nonnegative(name, value, "s")
        ticks = v * control_rate
        if v > MAX_DELAY or abs(ticks - round(ticks)) > 1e-6:
            raise OptionValueError(f"{name} must be a whole number of control steps of {1 / control_rate:g} s, "
                                   f"in [0, {MAX_DELAY:g}] s, got {value!r}")
        delays[name] = v
    motor_noise = _nonnegative("motor_noise", motor_noise, "(excitation SD = motor_noise x excitation)")
    if motor_noise > MAX_MOTOR_NOISE:
        raise OptionValueError(f"motor_noise must be in [0, {MAX_MOTOR_NOISE:g}] (excitation SD = motor_noise x "
                               f"excitation), got {motor_noise!r}")
    noise_q = _nonnegative("sensory_noise_q", sensory_noise_q, "rad or m, SD")
    noise_qd = _nonnegative("sensory_noise_qdot", sensory_noise_qdot, "rad/s or m/s, SD")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) < 2**53:
        raise OptionValueError(f"seed must be an integer in [0, 2^53), got {seed!r}")
    from nmsim.simulation.perturbation import as_perturbations

    perturbation = as_perturbations(perturbation)
    if trajectory is not None and tm is not None:
        raise OptionValueError("give either tm (the paper's motion (16)) or trajectory, not both")
    if trajectory is None:
        trajectory = PaperTrajectory(tm=3.0 if tm is None else _positive("tm", tm))
    elif not isinstance(trajectory, (PaperTrajectory, SampledTrajectory, ReachingTrajectory)):
        raise OptionTypeError(f"trajectory must be a PaperTrajectory, SampledTrajectory or ReachingTrajectory, "
                              f"got {type(trajectory).__name__}")
    if trajectory.n_joints != n_joints:
        raise OptionValueError(f"trajectory has {trajectory.n_joints} joints, the model has {n_joints}")
    return RunSettings(criterion=crit, duration=duration, kp=_gains("kp", kp, n_joints),
                       kd=_gains("kd", kd, n_joints), kf=kf, inner_loop=inner_loop,
                       control_rate=control_rate, substeps=int(substeps), save_every=int(save_every),
                       trajectory=trajectory, integrator=integrator, start=start, envelope=envelope,
                       reserve_cover=float(reserve_cover), sensory_delay=delays["sensory_delay"],
                       force_delay=delays["force_delay"], motor_noise=motor_noise, sensory_noise_q=noise_q,
                       sensory_noise_qdot=noise_qd, seed=int(seed), perturbation=perturbation)
