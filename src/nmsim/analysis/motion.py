"""The measured-motion arguments shared by :func:`nmsim.track` and
:func:`nmsim.static_optimization`: a span's times and the motion itself.

One rule for a span of a motion, in every command (:func:`check_span`): a
given ``t_start`` or ``t_end`` lies within the motion (its first to its last
sample), and ``t_start`` comes before ``t_end``; otherwise a one-line
:class:`~nmsim.errors.OptionValueError`.
"""

from __future__ import annotations

import math
import numbers
import os
from pathlib import Path

import numpy as np

from nmsim.errors import InputFileNotFoundError, OptionTypeError, OptionValueError


def time_arg(name, value):
    """``value`` (s) as a float, or None; a ``TypeError`` naming ``name`` otherwise."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise OptionTypeError(f"{name} must be a finite number of seconds or None, "
                              f"got {type(value).__name__} {value!r}")
    return float(value)


#: Times within this much (s) of a motion's ends count as inside it: printed times carry 8 decimals.
SPAN_TOL = 1e-9
#: A motion is refused (unless allowed) when a sample lies more than this many widths of its
#: joint's range outside the range and beyond :data:`FAR_ABS_RAD` (rad): degrees read as radians
#: (an elbow flexed 90 degrees read as 90 rad) land there, a measured motion in radians that
#: strays a little past a model's nominal range does not.
FAR_RANGE_WIDTHS = 1.0
FAR_ABS_RAD = math.pi
#: A closed-loop run whose QP fell back on more than this fraction of its ticks tracked the
#: closest torque, not the criterion's forces: it is not "completed" (:func:`mark_unreliable`).
FALLBACK_LIMIT = 0.5


def check_motion_range(trajectory, model, source="motion", *, allow_out_of_range=False):
    """Refuse a motion whose samples lie far outside ``model``'s joint ranges
    (:data:`FAR_RANGE_WIDTHS`, :data:`FAR_ABS_RAD`), most likely a motion in
    degrees read as radians, with an :class:`~nmsim.errors.OptionValueError`
    naming ``source``, the joint and the sample; nothing with
    ``allow_out_of_range``.

    >>> import numpy as np
    >>> from nmsim.control.trajectory import SampledTrajectory
    >>> from nmsim.models import load_model
    >>> t = np.linspace(0.0, 1.0, 11)
    >>> deg = SampledTrajectory(t, np.column_stack([0 * t, 90 * t]))
    >>> check_motion_range(deg, load_model("arm26"), "flex.csv")
    Traceback (most recent call last):
    ...
    nmsim.errors.OptionValueError: flex.csv: joint 'r_elbow_flex' reaches 90 rad at t = 1 s, far outside its range [0, 2.269] rad: is the motion in degrees? (an OpenSim file in degrees says inDegrees=yes in its header); pass allow_out_of_range=True to use it as it is
    """
    if allow_out_of_range:
        return
    q = np.asarray(getattr(trajectory, "q", ()), dtype=float)
    times = np.asarray(getattr(trajectory, "time", ()), dtype=float)
    if q.ndim != 2 or q.shape[1] != model.n_joints or q.shape[0] != times.size:
        return
    rng = np.asarray(model.q_range, dtype=float)
    for j, name in enumerate(model.joint_names):
        lo, hi = rng[j]
        if not (math.isfinite(lo) and math.isfinite(hi)):
            continue
        w = FAR_RANGE_WIDTHS * (hi - lo)
        far = ((q[:, j] < lo - w) | (q[:, j] > hi + w)) & (np.abs(q[:, j]) > FAR_ABS_RAD)
        if far.any():
            k = int(np.argmax(np.where(far, np.abs(q[:, j]), -np.inf)))
            head = (f"{source}: joint {name!r} reaches {q[k, j]:.4g} rad at t = {times[k]:g} s, far outside its "
                    f"range [{lo:.4g}, {hi:.4g}] rad: is the motion in degrees? (an OpenSim file in degrees "
                    f"says inDegrees=yes in its header); pass ")
            raise OptionValueError(head + "allow_out_of_range=True to use it as it is",
                                   cli_message=head + "--allow-out-of-range to use it as it is")


def mark_unreliable(ds, limit=FALLBACK_LIMIT):
    """``ds`` (a closed-loop result), its ``run_status`` changed from
    ``"completed"`` to ``"unreliable: ..."`` when the QP fell back on more than
    ``limit`` of the ticks (``qp_fallback_fraction``): such a run tracked the
    closest achievable torque, not the criterion's forces. Returns ``ds``."""
    frac = float(ds.attrs.get("qp_fallback_fraction", 0.0))
    if ds.attrs.get("run_status") == "completed" and frac > limit:
        ds.attrs["run_status"] = f"unreliable: the QP fell back on {100 * frac:.1f} % of the ticks (> {100 * limit:g} %)"
    return ds


def span_message(lo, hi, what: str) -> str:
    """The message about the span ``lo``-``hi`` (s) that ``what`` says is wrong.

    >>> span_message(0.5, 0.5004, "holds no whole control step of 1/control_rate = 0.001 s")
    'the span from t_start to t_end, 0.5-0.5004 s, holds no whole control step of 1/control_rate = 0.001 s'
    """
    return f"the span from t_start to t_end, {lo:g}-{hi:g} s, {what}"


def check_span(times, t_start, t_end):
    """``(lo, hi)``: the span (s, the motion's time) that ``t_start`` and
    ``t_end`` (None: the motion's first or last sample) select from a motion
    sampled at ``times``, by the rule of the module docstring.

    >>> check_span([0.0, 0.5, 1.0], None, 0.75)
    (0.0, 0.75)
    >>> check_span([0.0, 0.5, 1.0], -1.0, None)
    Traceback (most recent call last):
    ...
    nmsim.errors.OptionValueError: t_start (-1 s) must lie within the motion, 0-1 s
    >>> check_span([0.0, 0.5, 1.0], 0.8, 0.2)
    Traceback (most recent call last):
    ...
    nmsim.errors.OptionValueError: t_start (0.8 s) must be before t_end (0.2 s)
    """
    t0, t1 = float(times[0]), float(times[-1])
    lo = t0 if t_start is None else float(t_start)
    hi = t1 if t_end is None else float(t_end)
    for name, v in (("t_start", lo), ("t_end", hi)):
        if not t0 - SPAN_TOL <= v <= t1 + SPAN_TOL:
            raise OptionValueError(f"{name} ({v:g} s) must lie within the motion, {t0:g}-{t1:g} s")
    if not lo < hi:
        raise OptionValueError(f"t_start ({lo:g} s) must be before t_end ({hi:g} s)")
    return lo, hi


def past_end_warning(trajectory, duration, *, names=("duration", "trajectory")):
    """The warning for a run of ``duration`` (s) that outlasts a sampled
    ``trajectory`` (its desired angles hold their last sample from its end on),
    else None; ``names`` spell the two arguments (options for a command).

    >>> import numpy as np
    >>> from nmsim.control.trajectory import SampledTrajectory
    >>> t = np.linspace(0.0, 3.0, 7)
    >>> past_end_warning(SampledTrajectory(t, t[:, None] / 3), 10.0)
    'duration (10 s) runs past the end of trajectory (3 s): the desired motion holds its last sample for the last 7 s'
    """
    times = getattr(trajectory, "time", None)
    if times is None or len(times) == 0:
        return None
    end = float(times[-1])
    if not duration > end + SPAN_TOL:
        return None
    return (f"{names[0]} ({duration:g} s) runs past the end of {names[1]} ({end:g} s): the desired motion "
            f"holds its last sample for the last {duration - end:g} s")


def load_motion(motion, model, cutoff_hz, *, keep_measured=False, allow_out_of_range=False):
    """``(trajectory, motion_file)`` from a motion file (``.mot``/``.sto``/CSV,
    filtered at ``cutoff_hz`` by :class:`~nmsim.control.trajectory.MeasuredTrajectory`;
    columns that match no joint are ignored) or a trajectory object, used as it
    is (``motion_file`` is then ``""``). A ``cutoff_hz`` other than the default
    with a trajectory object is an error, except, with ``keep_measured``, for a
    ``MeasuredTrajectory`` (already filtered at its own cut-off). A motion far
    outside the model's ranges is refused (:func:`check_motion_range`) unless
    ``allow_out_of_range``."""
    from nmsim.control.trajectory import CUTOFF_DEFAULT_HZ, MeasuredTrajectory, SampledTrajectory

    if not isinstance(allow_out_of_range, bool):
        raise OptionTypeError(f"allow_out_of_range must be True or False, got {type(allow_out_of_range).__name__} "
                              f"{allow_out_of_range!r}")
    if isinstance(motion, SampledTrajectory):
        if cutoff_hz != CUTOFF_DEFAULT_HZ and not (keep_measured and isinstance(motion, MeasuredTrajectory)):
            raise OptionValueError("cutoff_hz filters a motion file; a trajectory object is used as it is "
                                   "(build a MeasuredTrajectory with the cut-off you want)")
        if motion.n_joints != model.n_joints:
            raise OptionValueError(f"motion has {motion.n_joints} joints, model {model.name!r} has {model.n_joints}")
        check_motion_range(motion, model, "motion", allow_out_of_range=allow_out_of_range)
        return motion, ""
    if not isinstance(motion, (str, os.PathLike)):
        raise OptionTypeError(f"motion must be a motion file (.mot, .sto, .csv) or a SampledTrajectory, "
                              f"got {type(motion).__name__} {motion!r}")
    path = Path(motion)
    if not path.is_file():
        raise InputFileNotFoundError(f"motion file {str(motion)!r} does not exist or is not a file")
    if cutoff_hz is not None and (isinstance(cutoff_hz, bool) or not isinstance(cutoff_hz, numbers.Real)):
        raise OptionTypeError(f"cutoff_hz must be a number (Hz), 0 or None, "
                              f"got {type(cutoff_hz).__name__} {cutoff_hz!r}")
    if cutoff_hz is not None and cutoff_hz != 0 and not (math.isfinite(cutoff_hz) and cutoff_hz > 0):
        raise OptionValueError(f"cutoff_hz must be > 0 Hz (or 0/None: no filtering), got {cutoff_hz!r}")
    tr = MeasuredTrajectory.from_file(path, model, cutoff_hz=cutoff_hz, unknown="ignore")
    check_motion_range(tr, model, str(motion), allow_out_of_range=allow_out_of_range)
    return tr, str(path)
