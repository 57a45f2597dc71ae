"""Tracking a measured motion with the closed loop: nmsim's counterpart of OpenSim's CMC.

:func:`track` runs :func:`nmsim.simulate` on a measured motion (inverse
kinematics, ``.mot``/``.sto``/CSV) over the motion's own time span:

1. the coordinates are filtered as OpenSim's tools filter them
   (:class:`~nmsim.control.trajectory.MeasuredTrajectory`: pad, 3rd order
   Butterworth forward and backward at ``cutoff_hz``), and the quintic spline
   through the filtered samples is the desired trajectory ``q_des``;
2. the simulation starts at ``t_start`` (default: the motion's first sample)
   at ``q_des(t_start)``, moving with ``qdot_des(t_start)`` (``start="trajectory"``:
   a measured motion rarely starts at rest), and runs the whole control steps
   that fit in ``[t_start, t_end]``. The result's ``time`` starts at 0;
   ``attrs["time_offset_s"]`` (= ``t_start``) turns it into the motion's time;
3. the loop is the usual one: computed torque (kp, kd), the criterion's QP, the
   inner force loop (kf), with the gains of :data:`TRACK_GAINS`, chosen for
   measured motion on arm26 (docs/opensim.md: the paper's kf = 10 1/s lags a
   measured motion by degrees).

The result is :func:`nmsim.simulate`'s Dataset, force envelope included
(``force_min``/``force_max``), plus attrs ``analysis = "track"``,
``motion_file``, ``cutoff_hz``, ``time_offset_s``, ``t_start``/``t_end`` (s,
the motion's time) and the tracking error against the filtered motion per
joint (``tracking_error_max``, ``tracking_error_rms``, JSON ``{joint: value}``, each
in its coordinate's unit, rad or m: ``tracking_error_units``, and the coordinate
``units``). A run
whose QP fell back on more than half of its ticks tracked the closest torque,
not the criterion's forces: its ``run_status`` is ``"unreliable: ..."``
(:func:`nmsim.analysis.motion.mark_unreliable`), not ``"completed"``.

>>> import nmsim
>>> from nmsim.analysis.track import ARM26_IK
>>> ds = nmsim.track("arm26", ARM26_IK, t_end=0.1)
>>> ds.sizes["time"], ds.attrs["run_status"], ds.attrs["qp_fallback_steps"]
(101, 'completed', 0)
>>> bool(abs(ds.q - ds.q_des).max() < 0.01)
True
"""

from __future__ import annotations

import json
import math
import numbers
from pathlib import Path

import numpy as np

from nmsim.analysis.motion import check_span, load_motion, mark_unreliable, span_message, time_arg
from nmsim.analysis.residuals import SHARE_LIMIT_DEFAULT, add_residual_report, check_share_limit
from nmsim.control.trajectory import CUTOFF_DEFAULT_HZ, SampledTrajectory
from nmsim.errors import OptionTypeError, OptionValueError
from nmsim.models.builtin import motion_path

__all__ = ["track", "write_sto", "sto_paths", "TRACK_GAINS", "ARM26_IK"]

#: The IK motion of OpenSim's arm26 CMC tutorial, shipped with nmsim (package data:
#: nmsim/models/builtin/motions/, see its README.md).
ARM26_IK = motion_path("arm26_InverseKinematics.mot")
#: OpenSim's inverse kinematics of the Gait10dof18musc pipeline's walk (degrees), the motion the
#: built-in ``gait10dof18musc``'s path box covers.
GAIT_WALK_IK = motion_path("gait10dof18musc_walk_IK.mot")
#: Gains for measured motion (kp 1/s^2, kd 1/s, kf 1/s), from the sweeps of docs/opensim.md
#: (arm26, every criterion) and docs/walking.md (the walk), with the reachable force bounds
#: (TRACK_ENVELOPE): kd = 2 sqrt(kp), the outer loop critically damped at 70.7 rad/s (11 Hz);
#: the force loop kf dt = 0.4 at 1 kHz. Stiffer outer loops track the walk and activation-squared
#: tighter still, but criterion (20), which never co-contracts, cannot reverse a torque faster
#: than an antagonist activates and loses the arm26 motion from kp = 10000 on.
TRACK_GAINS = {"kp": 5000.0, "kd": 2.0 * math.sqrt(5000.0), "kf": 400.0}
#: Inner loop and initial state for measured motion (docs/opensim.md).
TRACK_INNER_LOOP = "inverse-activation"
TRACK_START = "trajectory"
#: The QP's force bounds for measured motion: what the activations reach by the next tick
#: (docs/walking.md: on the walk the instantaneous envelope (12) asks for forces the muscles
#: cannot deliver in one tick; at track's gains its tracking error is 5-12 times larger).
TRACK_ENVELOPE = "reachable"
#: Integration substeps per 1-ms control step for measured motion (h = 0.5 ms; simulate's default is
#: 5, h = 0.2 ms). On arm26's IK motion the joint angles at 2 substeps are within 0.1 mrad of those at
#: 20 (ten times less than the tracking error, 1.1 mrad RMS) and the activations within 0.006;
#: tests/test_track.py keeps it so, and docs/opensim.md tabulates 1-20 substeps.
TRACK_SUBSTEPS = 2
#: Control ticks closer than this (in steps) to the end of the span still count as inside it:
#: printed motion times carry 8 decimals.
STEP_TOL = 1e-6
#: The options of nmsim.simulate that track passes on; the others it sets itself.
SIMULATE_OPTIONS = ("alpha", "inner_loop", "start", "envelope", "reserve_cover", "control_rate", "substeps",
                    "save_every", "integrator", "perturbation", "sensory_delay", "force_delay", "motor_noise",
                    "sensory_noise_q", "sensory_noise_qdot", "seed")
_SET_BY_TRACK = ("duration", "trajectory", "tm")


class ShiftedTrajectory(SampledTrajectory):
    """``base`` read from ``offset`` on: ``q(t) = base.q(t + offset)`` (s), the
    same spline, so a window of a motion is tracked from simulation time 0
    without refiltering. Satisfies the trajectory contract
    (``evaluate``, ``n_joints``, ``describe``)."""

    def __init__(self, base, offset):   # noqa: D107 - no samples of its own: the base's, shifted
        self.base, self.offset = base, float(offset)
        self.time, self.q, self.n_joints = base.time - self.offset, base.q, base.n_joints

    def evaluate(self, t):
        """Desired (q, qd, qdd) at simulation times ``t`` (s)."""
        return self.base.evaluate(np.asarray(t, dtype=float) + self.offset)

    def derivative(self, t, n):
        """The ``n``-th derivative of the desired angles at simulation times ``t``."""
        return self.base.derivative(np.asarray(t, dtype=float) + self.offset, n)

    def describe(self) -> dict:
        return dict(self.base.describe(), time_offset_s=self.offset)


def _span(times, t_start, t_end, control_rate):
    """``(t_start, t_end, n_steps)``: the span tracked (the motion's time, s) and
    the whole control steps in it."""
    lo, hi = check_span(times, t_start, t_end)
    n = math.floor((hi - lo) * control_rate + STEP_TOL)
    if n < 1:
        raise OptionValueError(span_message(lo, hi, f"holds no whole control step of 1/control_rate = "
                                                    f"{1 / control_rate:g} s"))
    return lo, hi, n


def track(model, motion, *, criterion="activation-squared", cutoff_hz=CUTOFF_DEFAULT_HZ, t_start=None,
          t_end=None, kp=TRACK_GAINS["kp"], kd=TRACK_GAINS["kd"], kf=TRACK_GAINS["kf"], allow_out_of_range=False,
          external_loads=None, actuators=None, actuator_share_limit=SHARE_LIMIT_DEFAULT, **simulate_options):
    """Track the measured ``motion`` on ``model`` with the closed loop (see the
    module docstring) and return :func:`nmsim.simulate`'s Dataset.

    Parameters
    ----------
    model : :class:`nmsim.Model`, built-in name (``"arm26"``) or model file.
    motion : motion file (``.mot``/``.sto`` of OpenSim, or CSV: time then one
        column per joint, rad), its columns mapped onto the model's joints
        (other columns are ignored); or a
        :class:`~nmsim.control.trajectory.SampledTrajectory` (used as is).
    criterion : any criterion of nmsim (default ``"activation-squared"``,
        OpenSim's ``sum a^2``).
    cutoff_hz : low-pass cut-off of the coordinates, Hz (OpenSim's 6 Hz); 0 or None: unfiltered.
    t_start, t_end : the span tracked, s in the motion's time (default: all of it),
        within the motion and ``t_start < t_end``
        (:func:`nmsim.analysis.motion.check_span`, as for :func:`nmsim.static_optimization`);
        the run is the whole control steps within it.
    kp, kd : outer-loop gains, 1/s^2 and 1/s (one number or one per joint);
        kf : inner force-loop gain, 1/s. Defaults: :data:`TRACK_GAINS`.
    allow_out_of_range : track a motion far outside the model's joint ranges
        (refused by default: most likely degrees read as radians,
        :func:`nmsim.analysis.motion.check_motion_range`).
    external_loads : an OpenSim ExternalLoads XML file or an
        :class:`~nmsim.io.external_loads.ExternalLoads` on the motion's clock (ground
        reactions): they act on the plant and the controller knows them, as in CMC.
    actuators : reserves and residuals added for this run (an OpenSim actuator-set
        file or a list of :class:`~nmsim.skeleton.forces.Actuator`); their forces are
        the result's ``actuator_force`` (``time``, ``actuator``).
    actuator_share_limit : with actuators, ticks where one supplies more than this share
        of a coordinate's gross generalized force are flagged (``actuator_share``,
        ``actuator_over_limit``, a ``run_warnings`` line each, times in the motion's
        clock: :func:`nmsim.analysis.residuals.add_residual_report`; default 0.05).
    simulate_options : passed to :func:`nmsim.simulate`: ``alpha``,
        ``inner_loop`` (default ``"inverse-activation"``), ``start`` (default
        ``"trajectory"``), ``envelope`` (default ``"reachable"``,
        :data:`TRACK_ENVELOPE`), ``reserve_cover`` (default 0: the share of the muscles'
        torque shortfall the coordinate actuators take, :func:`nmsim.simulate`),
        ``control_rate``, ``substeps`` (default 2: h = 0.5 ms,
        :data:`TRACK_SUBSTEPS`), ``save_every``,
        ``integrator``, and the perturbations, delays and noise of docs/experiments.md
        (``perturbation``, ``sensory_delay``, ``force_delay``, ``motor_noise``,
        ``sensory_noise_q``, ``sensory_noise_qdot``, ``seed``; none by default).

    >>> import nmsim
    >>> ds = nmsim.track("arm26", ARM26_IK, t_start=0.5, t_end=0.55)
    >>> ds.attrs["time_offset_s"], ds.sizes["time"], "force_max" in ds
    (0.5, 51, True)
    """
    from nmsim.models import Model, load_model
    from nmsim.simulation import api
    from nmsim.simulation.settings import CONTROL_RATE_DEFAULT

    for name in simulate_options:
        if name in _SET_BY_TRACK:
            raise OptionTypeError(f"track() sets {name} from the motion; give t_start/t_end instead")
        if name not in SIMULATE_OPTIONS:
            raise OptionTypeError(f"track() got an unexpected keyword argument {name!r}; "
                                  f"it passes on {', '.join(SIMULATE_OPTIONS)}")
    from nmsim.analysis.inverse_dynamics import _loads, with_actuators

    m = with_actuators(model if isinstance(model, Model) else load_model(model), actuators)
    loads = _loads(external_loads, m)
    t_start, t_end = time_arg("t_start", t_start), time_arg("t_end", t_end)
    actuator_share_limit = check_share_limit(actuator_share_limit)
    options = {"inner_loop": TRACK_INNER_LOOP, "start": TRACK_START, "envelope": TRACK_ENVELOPE,
               "substeps": TRACK_SUBSTEPS,
               **simulate_options}
    rate = options.get("control_rate", CONTROL_RATE_DEFAULT)
    if isinstance(rate, bool) or not isinstance(rate, numbers.Real) or not (math.isfinite(rate) and rate > 0):
        raise OptionValueError(f"control_rate must be a finite number > 0 (Hz), got {rate!r}")
    tr, motion_file = load_motion(motion, m, cutoff_hz, allow_out_of_range=allow_out_of_range)
    lo, hi, n_steps = _span(np.asarray(tr.time, dtype=float), t_start, t_end, float(rate))
    desired = ShiftedTrajectory(tr, lo) if lo != 0.0 else tr
    ds = api.simulate(m, criterion=criterion, trajectory=desired, duration=n_steps / float(rate),
                      kp=kp, kd=kd, kf=kf, external_loads=None if loads is None else loads.shifted(lo), **options)
    err = np.asarray(ds.q.values - ds.q_des.values, dtype=float)
    joints = [str(j) for j in ds.joint.values]
    ds.attrs.update({
        "analysis": "track",
        "motion_file": motion_file,
        "cutoff_hz": float(getattr(tr, "cutoff_hz", None) or 0.0),
        "time_offset_s": lo,
        "t_start": lo,
        "t_end": lo + n_steps / float(rate),
        "tracking_error_max": json.dumps(dict(zip(joints, np.abs(err).max(axis=0).tolist()))),
        "tracking_error_rms": json.dumps(dict(zip(joints, np.sqrt(np.mean(err ** 2, axis=0)).tolist()))),
        "tracking_error_units": json.dumps(dict(zip(joints, m.coordinate_units))),
    })
    if m.n_actuators:   # which reserve or residual carries more than its share, when (residuals.py)
        t = ds.time.values + lo
        ext = None if loads is None else loads.generalized_forces_at(m, t, ds.q.values)
        add_residual_report(ds, m, muscle_forces=ds.torque.values, external=ext, time=t, limit=actuator_share_limit)
    return mark_unreliable(ds)


def sto_paths(prefix) -> dict:
    """The files :func:`write_sto` writes for ``prefix``:
    ``{"states": PREFIX_states.sto, "controls": PREFIX_controls.sto, "forces": PREFIX_forces.sto}``."""
    p = str(prefix)
    return {k: Path(f"{p}_{k}.sto") for k in ("states", "controls", "forces")}


def write_sto(ds, prefix, *, force=False):
    """Write a :func:`track` result as OpenSim 4.x storage files, as CMC names
    them: ``PREFIX_states.sto`` (coordinates, speeds, activations, fiber
    lengths), ``PREFIX_controls.sto`` (excitations) and ``PREFIX_forces.sto``
    (tendon forces, N), timed in the motion's time (``time + time_offset_s``).
    Returns the three paths."""
    from nmsim.io import opensim_files as of

    shifted = ds.assign_coords(time=ds.time.values + float(ds.attrs.get("time_offset_s", 0.0)))
    paths = sto_paths(prefix)
    return (of.write_states(shifted, paths["states"], force=force),
            of.write_controls(shifted, paths["controls"], force=force),
            of.write_forces(shifted, paths["forces"], force=force))
