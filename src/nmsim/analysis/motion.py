"""The measured-motion arguments shared by :func:`nmsim.track` and
:func:`nmsim.static_optimization`: a span's times and the motion itself."""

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
