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


def load_motion(motion, model, cutoff_hz, *, keep_measured=False):
    """``(trajectory, motion_file)`` from a motion file (``.mot``/``.sto``/CSV,
    filtered at ``cutoff_hz`` by :class:`~nmsim.control.trajectory.MeasuredTrajectory`;
    columns that match no joint are ignored) or a trajectory object, used as it
    is (``motion_file`` is then ``""``). A ``cutoff_hz`` other than the default
    with a trajectory object is an error, except, with ``keep_measured``, for a
    ``MeasuredTrajectory`` (already filtered at its own cut-off)."""
    from nmsim.control.trajectory import CUTOFF_DEFAULT_HZ, MeasuredTrajectory, SampledTrajectory

    if isinstance(motion, SampledTrajectory):
        if cutoff_hz != CUTOFF_DEFAULT_HZ and not (keep_measured and isinstance(motion, MeasuredTrajectory)):
            raise OptionValueError("cutoff_hz filters a motion file; a trajectory object is used as it is "
                                   "(build a MeasuredTrajectory with the cut-off you want)")
        if motion.n_joints != model.n_joints:
            raise OptionValueError(f"motion has {motion.n_joints} joints, model {model.name!r} has {model.n_joints}")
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
    return MeasuredTrajectory.from_file(path, model, cutoff_hz=cutoff_hz, unknown="ignore"), str(path)
