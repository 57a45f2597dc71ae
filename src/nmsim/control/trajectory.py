"""Desired joint trajectories: the paper's elbow motion (16) and a general
trajectory given as samples.

A trajectory maps time (s) to desired angles (rad), velocities (rad/s) and
accelerations (rad/s^2), each of shape ``(len(t), n_joints)``.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_interp_spline

#: Final elbow angle of (16), rad (paper, Section 3.5: 5 pi / 9 = 100 deg).
QF_PAPER = 5.0 * math.pi / 9.0


@dataclass(frozen=True)
class PaperTrajectory:
    """Desired motion (16): shoulder held at ``q1_d``, elbow flexes from 0 to
    ``qf`` in ``tm`` seconds and returns in the next ``tm``; periodic with period
    ``2 tm`` (the paper calls the motion periodic).

    ``q2d = (qf/tm) (t - (tm/2pi) sin(2 pi t/tm))`` on ``[0, tm)`` and
    ``q2d = qf - (qf/tm) ((t - tm) - (tm/2pi) sin(2 pi t/tm))`` on ``[tm, 2 tm)``
    (the ``- tm`` shift lost by the paper's extraction makes ``q2d(tm) = qf``).

    >>> tr = PaperTrajectory(tm=3.0)
    >>> q, qd, qdd = tr.evaluate([0.0, 3.0, 6.0])
    >>> np.round(q[:, 1], 6).tolist()
    [0.0, 1.745329, 0.0]
    """

    tm: float = 3.0
    qf: float = QF_PAPER
    q1_d: float = 0.0

    def __post_init__(self):
        for name in ("tm", "qf", "q1_d"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise TypeError(f"{name} must be a number, got {type(v).__name__} {v!r}")
        if not (math.isfinite(self.tm) and self.tm > 0):
            raise ValueError(f"tm must be a finite number > 0 (s), got {self.tm!r}")
        for name in ("qf", "q1_d"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite (rad), got {getattr(self, name)!r}")

    n_joints = 2

    def evaluate(self, t):
        """Desired (q, qd, qdd) of (16) at times ``t`` (s); analytic derivatives."""
        t = np.asarray(t, dtype=float)
        tm, qf = self.tm, self.qf
        tau = np.mod(t, 2.0 * tm)
        w = 2.0 * math.pi / tm
        second = tau >= tm
        sign = np.where(second, -1.0, 1.0)
        shifted = np.where(second, tau - tm, tau)
        q2 = np.where(second, qf, 0.0) + sign * (qf / tm) * (shifted - np.sin(w * tau) / w)
        qd2 = sign * (qf / tm) * (1.0 - np.cos(w * tau))
        qdd2 = sign * (qf / tm) * w * np.sin(w * tau)
        q = np.stack([np.full_like(t, self.q1_d), q2], -1)
        qd = np.stack([np.zeros_like(t), qd2], -1)
        qdd = np.stack([np.zeros_like(t), qdd2], -1)
        return q, qd, qdd

    def describe(self) -> dict:
        return {"kind": "rengifo2010-(16)", "tm": self.tm, "qf": self.qf, "q1_d": self.q1_d}


def _float_array(name, value):
    """``value`` as a float array; a non-numeric input names the argument."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"trajectory {name} must be numbers, got {type(value).__name__} "
                        f"{_short_repr(value)}") from None


def _short_repr(value, limit=60):
    r = repr(value)
    return r if len(r) <= limit else r[:limit - 3] + "..."


class SampledTrajectory:
    """A desired trajectory from samples ``time`` (s, strictly increasing) and
    ``q`` (rad, shape ``(len(time), n_joints)``), differentiated smoothly by a
    quintic interpolating spline (C4, so the acceleration is C2). Outside the
    sampled interval the trajectory holds its end values at rest.

    >>> t = np.linspace(0.0, 1.0, 101)
    >>> tr = SampledTrajectory(t, np.stack([0 * t, np.sin(t)], -1))
    >>> q, qd, qdd = tr.evaluate([0.5])
    >>> bool(abs(qd[0, 1] - np.cos(0.5)) < 1e-8)
    True
    """

    def __init__(self, time, q):
        time = _float_array("time", time)
        q = _float_array("q", q)
        if time.ndim != 1:
            raise ValueError(f"trajectory time must be 1-D, got shape {time.shape}")
        if time.size < 6:
            raise ValueError(f"trajectory needs at least 6 samples for a quintic spline, got {time.size}")
        if q.ndim != 2 or q.shape[0] != time.size:
            raise ValueError(f"trajectory q must have shape (len(time), n_joints) = ({time.size}, n), got {q.shape}")
        for name, v in (("time", time), ("q", q)):
            if not np.all(np.isfinite(v)):
                idx = tuple(int(i) for i in np.argwhere(~np.isfinite(v))[0])
                where = ", ".join(map(str, idx))
                raise ValueError(f"trajectory {name} must be finite (no NaN or inf), got {name}[{where}] = {v[idx]}")
        if np.any(np.diff(time) <= 0):
            k = int(np.argmax(np.diff(time) <= 0))
            raise ValueError(f"trajectory time must be strictly increasing; time[{k + 1}] = {time[k + 1]} <= time[{k}] = {time[k]}")
        self.time, self.q = time, q
        self.n_joints = q.shape[1]
        self._spline = make_interp_spline(time, q, k=5)

    def evaluate(self, t):
        """Desired (q, qd, qdd) at times ``t`` (s)."""
        t = np.asarray(t, dtype=float)
        tc = np.clip(t, self.time[0], self.time[-1])
        inside = ((t >= self.time[0]) & (t <= self.time[-1]))[..., None]
        q = self._spline(tc)
        qd = np.where(inside, self._spline(tc, 1), 0.0)
        qdd = np.where(inside, self._spline(tc, 2), 0.0)
        return q, qd, qdd

    def describe(self) -> dict:
        return {"kind": "sampled", "t0": float(self.time[0]), "t1": float(self.time[-1]), "samples": int(self.time.size)}


@dataclass(frozen=True)
class ReachingTrajectory:
    """A smooth point-to-point reach: minimum jerk (Flash & Hogan 1985) from
    ``q_start`` to ``q_goal`` (rad, one value per joint) in ``move_time`` s,
    a hold of ``hold_time`` s, then (``returns=True``) the same motion back,
    repeating with period ``2 (move_time + hold_time)``.

    ``q = q0 + (q1 - q0) (10 s^3 - 15 s^4 + 6 s^5)``, ``s = t / move_time``;
    velocity and acceleration are analytic and zero at both ends.

    >>> tr = ReachingTrajectory((0.0, 0.3), (0.6, 1.4), move_time=1.0, hold_time=0.5)
    >>> q, qd, qdd = tr.evaluate([0.0, 0.5, 1.2, 3.0])
    >>> np.round(q[:, 1], 4).tolist(), float(abs(qd[2]).max())
    ([0.3, 0.85, 1.4, 0.3], 0.0)
    """

    q_start: tuple
    q_goal: tuple
    move_time: float = 1.0
    hold_time: float = 0.5
    returns: bool = True

    def __post_init__(self):
        q0, q1 = _float_array("q_start", self.q_start), _float_array("q_goal", self.q_goal)
        if q0.ndim != 1 or q0.shape != q1.shape or not (np.all(np.isfinite(q0)) and np.all(np.isfinite(q1))):
            raise ValueError(f"q_start and q_goal must be finite, one value per joint, got {self.q_start!r} "
                             f"and {self.q_goal!r}")
        object.__setattr__(self, "q_start", tuple(float(x) for x in q0))
        object.__setattr__(self, "q_goal", tuple(float(x) for x in q1))
        for name in ("move_time", "hold_time"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v) or v < 0:
                raise ValueError(f"{name} must be a finite number >= 0 (s), got {v!r}")
        if not self.move_time > 0:
            raise ValueError(f"move_time must be > 0 (s), got {self.move_time!r}")

    @property
    def n_joints(self) -> int:
        return len(self.q_start)

    def evaluate(self, t):
        """Desired (q, qd, qdd) at times ``t`` (s); analytic derivatives."""
        t = np.asarray(t, dtype=float)
        T, H = self.move_time, self.hold_time
        q0, q1 = np.array(self.q_start), np.array(self.q_goal)
        half = T + H
        tau = np.mod(t, 2.0 * half) if self.returns else t
        back = (tau >= half) if self.returns else np.zeros(t.shape, dtype=bool)
        s = np.clip(np.where(back, tau - half, tau) / T, 0.0, 1.0)
        moving = (np.where(back, tau - half, tau) < T)[..., None]
        p = 10 * s**3 - 15 * s**4 + 6 * s**5
        dp = (30 * s**2 - 60 * s**3 + 30 * s**4) / T
        ddp = (60 * s - 180 * s**2 + 120 * s**3) / T**2
        start = np.where(back[..., None], q1, q0)
        delta = np.where(back[..., None], q0 - q1, q1 - q0)
        q = start + delta * p[..., None]
        qd = np.where(moving, delta * dp[..., None], 0.0)
        qdd = np.where(moving, delta * ddp[..., None], 0.0)
        return q, qd, qdd

    def describe(self) -> dict:
        return {"kind": "minimum-jerk reach", "q_start": list(self.q_start), "q_goal": list(self.q_goal),
                "move_time": self.move_time, "hold_time": self.hold_time, "returns": self.returns}


#: The built-in motion of each built-in model that is not the paper's arm.
BUILTIN_MOTIONS = {
    # arm3: shoulder 0 -> 0.5 rad, elbow 0.3 -> 1.2 rad, wrist 0 -> 0.2 rad in 2 s, hold 0.5 s, back
    # (a forward reach at a comfortable pace; docs/models.md: track it with kf = 40 1/s)
    "arm3": ReachingTrajectory((0.0, 0.3, 0.0), (0.5, 1.2, 0.2), move_time=2.0, hold_time=0.5),
}


#: The model whose motion is the paper's (16): it is the default only there.
PAPER_MODEL = "rengifo2010"


def default_trajectory(model, tm=None):
    """The motion a run uses when none is given.

    - ``tm`` given: the paper's (16) with that half period, on any two-joint
      model (asking for ``tm`` asks for (16));
    - the paper's model (:data:`PAPER_MODEL`): (16) with ``tm = 3`` s;
    - a model with a built-in motion (:data:`BUILTIN_MOTIONS`, e.g. arm3's reach):
      that motion;
    - any other model: ``ValueError`` saying that it needs a motion. (16) is
      not its default: its joint 1 is not the paper's elbow, nor its range the
      paper's.
    """
    if tm is not None:
        if model.n_joints != 2:
            raise ValueError(f"tm sets the paper's two-joint motion (16); model {model.name!r} has "
                             f"{model.n_joints} joints: give a trajectory instead")
        return PaperTrajectory(tm=tm)   # validates tm
    if model.name == PAPER_MODEL and model.n_joints == 2:
        return PaperTrajectory(tm=3.0)
    if model.name in BUILTIN_MOTIONS and BUILTIN_MOTIONS[model.name].n_joints == model.n_joints:
        return BUILTIN_MOTIONS[model.name]
    paper = (f"; or tm (s) for the paper's motion (16) on its {model.joint_names[1]!r} joint"
             if model.n_joints == 2 else "")
    raise ValueError(f"model {model.name!r} has no default motion (only {PAPER_MODEL!r} has the paper's "
                     f"motion (16), and {', '.join(map(repr, BUILTIN_MOTIONS))} a built-in one): give a "
                     f"trajectory (a motion file, nmsim.SampledTrajectory(time, q), a ReachingTrajectory){paper}")


# ------------------------------------------------------------ measured motion
#: OpenSim's tools (AnalyzeTool, InverseDynamicsTool, StaticOptimization) filter
#: measured coordinates at 6 Hz in their setups; the default cut-off here, Hz.
CUTOFF_DEFAULT_HZ = 6.0
#: ``Storage::lowpassIIR`` resamples when the mean step exceeds the smallest
#: one by more than this (SimTK::Eps, the double epsilon), s.
_UNIFORM_TOL = np.finfo(float).eps


def _pad_opensim(x, n_pad):
    """OpenSim's ``Signal::Pad``: prepend and append ``n_pad`` samples reflected
    about the end points and negated (``2 x[0] - x[n_pad - i]``), which keeps
    the value and the slope at each end. ``x`` is ``(n,)`` or ``(n, k)``;
    a pad longer than the signal is applied repeatedly, as OpenSim does."""
    x = np.asarray(x, dtype=float)
    target = x.shape[0] + 2 * n_pad
    pad = n_pad
    while x.shape[0] < target:
        size = x.shape[0]
        p = min(pad, size - 1)
        head = 2.0 * x[0] - x[p:0:-1]
        tail = 2.0 * x[-1] - x[-2:-2 - p:-1]
        x = np.concatenate([head, x, tail])
        pad = (target - x.shape[0]) // 2
    return x


def _butterworth3_opensim(dt, cutoff_hz):
    """Numerator and denominator of OpenSim's ``Signal::LowpassIIR``: a 3rd
    order Butterworth low-pass by the bilinear transform with pre-warping,
    ``wa = tan(pi fc T)``."""
    wa = math.tan(2.0 * math.pi * cutoff_hz * dt / 2.0)
    wa2, wa3 = wa * wa, wa * wa * wa
    den = (wa + 1.0) * (wa2 + wa + 1.0)
    b = np.array([1.0, 3.0, 3.0, 1.0]) * wa3 / den
    a = np.array([1.0, (3 * wa3 + 2 * wa2 - 2 * wa - 3) / den, (3 * wa3 - 2 * wa2 - 2 * wa + 3) / den,
                  (wa - 1.0) * (wa2 - wa + 1.0) / den])
    return b, a


def _one_pass(b, a, x):
    """One causal pass of ``Signal::LowpassIIR``: the first three outputs are
    the inputs, the recursion starts at the fourth sample."""
    from scipy.signal import lfilter, lfiltic

    y = np.empty_like(x)
    y[:3] = x[:3]
    zi = np.stack([lfiltic(b, a, y[2::-1, k], x[2::-1, k]) for k in range(x.shape[1])], -1)
    y[3:] = lfilter(b, a, x[3:], axis=0, zi=zi)[0]
    return y


def lowpass_opensim(time, values, cutoff_hz=CUTOFF_DEFAULT_HZ):
    """Filter sampled coordinates exactly as OpenSim's tools do
    (``AnalyzeTool``, ``InverseDynamicsTool``, Static Optimization):
    ``Storage::pad(size / 2)`` then ``Storage::lowpassIIR(cutoff_hz)``.

    1. Pad: ``n // 2`` samples before and after, reflected about the end point
       and negated (time too, so the padded times run before and after).
    2. Resample if the steps are not uniform (mean step - smallest step >
       machine epsilon, which printed times always trip): a natural quintic
       interpolating spline (OpenSim's ``GCVSpline`` of degree 5 with zero
       error variance) evaluated at ``t0, t0 + dt, ...`` (accumulated sums, as
       OpenSim does) up to the last padded time, ``dt`` the smallest step.
    3. A 3rd order Butterworth (bilinear, pre-warped) run forward, then
       backward (zero phase, an effective 6th order with -6 dB at
       ``cutoff_hz``); each pass copies its first three samples unfiltered.

    Returns ``(grid, filtered)``: the padded (resampled) times (s) and the
    filtered values on them, ``(len(grid), k)``. ``cutoff_hz`` must be below
    half the sampling rate (OpenSim would quietly lower it to 0.49 fs).

    >>> t = np.linspace(0.0, 1.0, 101)
    >>> grid, f = lowpass_opensim(t, np.stack([np.sin(2 * np.pi * t)], -1), 6.0)
    >>> grid.size, bool(abs(f[np.searchsorted(grid, 0.25), 0] - 1.0) < 2e-3)
    (201, True)
    """
    time = np.asarray(time, dtype=float)
    values = np.asarray(values, dtype=float)
    squeeze = values.ndim == 1
    values = values[:, None] if squeeze else values
    if time.ndim != 1 or values.shape[0] != time.size or time.size < 4:
        raise ValueError(f"lowpass_opensim needs at least 4 samples and values of shape (len(time), k), "
                         f"got time {time.shape} and values {values.shape}")
    n_pad = time.size // 2
    t = _pad_opensim(time, n_pad)
    x = _pad_opensim(values, n_pad)
    steps = np.diff(t)
    dt = float(steps.min())
    if not dt > 0:
        raise ValueError(f"time must be strictly increasing, got a step of {dt}")
    if (t[-1] - t[0]) / (t.size - 1) - dt > _UNIFORM_TOL:
        natural = [(3, np.zeros(x.shape[1])), (4, np.zeros(x.shape[1]))]
        spline = make_interp_spline(t, x, k=5, bc_type=(natural, natural))
        # t0, t0 + dt, (t0 + dt) + dt, ... while <= the last time: cumsum adds in sequence, so
        # these are the accumulated sums of OpenSim's loop (and of a Python one) bit for bit
        sums = np.cumsum(np.concatenate([[t[0]], np.full(int((t[-1] - t[0]) / dt) + 2, dt)]))
        t = sums[sums <= t[-1]]
        x = spline(t)
    fs = 1.0 / dt
    if not (isinstance(cutoff_hz, numbers.Real) and math.isfinite(cutoff_hz) and 0 < cutoff_hz < 0.5 * fs):
        raise ValueError(f"cutoff_hz must be a number in (0, {0.5 * fs:g}) Hz (half the sampling rate "
                         f"{fs:g} Hz), got {cutoff_hz!r}")
    b, a = _butterworth3_opensim(dt, float(cutoff_hz))
    y = _one_pass(b, a, x)
    y = _one_pass(b, a, y[::-1])[::-1]
    return t, (y[:, 0] if squeeze else y)


class MeasuredTrajectory(SampledTrajectory):
    """A desired trajectory from measured coordinates (inverse kinematics):
    low-pass filtered as OpenSim's tools filter them (:func:`lowpass_opensim`,
    ``cutoff_hz`` default 6 Hz; ``None`` or 0 keeps the samples as they are),
    then a quintic interpolating spline through the filtered samples
    (including the padding, so the ends are not special) gives ``q`` and its
    derivatives analytically. Noise of 0.002 rad on 120 Hz data makes the
    unfiltered spline's jerk reach about 10^5 rad/s^3; filtered, it stays near
    the motion's own (see docs/opensim_files.md).

    ``time`` (s, strictly increasing) and ``q`` (rad, ``(len(time), n_joints)``)
    are the raw samples; outside ``[time[0], time[-1]]`` the trajectory holds
    its end values at rest, like :class:`SampledTrajectory` (a subclass).
    ``names``: the joints the columns are (for messages and :meth:`describe`).

    >>> t = np.linspace(0.0, 1.0, 121)
    >>> rng = np.random.default_rng(0)
    >>> q = np.stack([0 * t, 1.5 * t**2], -1) + 0.002 * rng.standard_normal((121, 2))
    >>> tr = MeasuredTrajectory(t, q, cutoff_hz=6.0)
    >>> qf, qd, qdd = tr.evaluate([0.5])
    >>> bool(abs(qd[0, 1] - 1.5) < 0.05), bool(abs(tr.derivative([0.5], 3)).max() < 50)
    (True, True)
    """

    def __init__(self, time, q, *, cutoff_hz=CUTOFF_DEFAULT_HZ, names=None):
        super().__init__(time, q)   # validates the samples
        if cutoff_hz is not None and (isinstance(cutoff_hz, bool) or not isinstance(cutoff_hz, numbers.Real)):
            raise TypeError(f"cutoff_hz must be a number (Hz) or None, got {type(cutoff_hz).__name__} {cutoff_hz!r}")
        self.cutoff_hz = None if cutoff_hz is None or cutoff_hz == 0 else float(cutoff_hz)
        self.names = tuple(names) if names is not None else None
        if self.names is not None and len(self.names) != self.n_joints:
            raise ValueError(f"names must name the {self.n_joints} columns of q, got {len(self.names)}")
        if self.cutoff_hz is None:
            self.filtered_time, self.filtered_q = self.time, self.q
        else:
            self.filtered_time, self.filtered_q = lowpass_opensim(self.time, self.q, self.cutoff_hz)
            self._spline = make_interp_spline(self.filtered_time, self.filtered_q, k=5)

    @classmethod
    def from_file(cls, path, model=None, *, cutoff_hz=CUTOFF_DEFAULT_HZ, coordinates=None, unknown="error"):
        """The coordinates of an OpenSim ``.mot``/``.sto`` file or a motion CSV
        (``time`` then one column per joint, rad), read by
        :func:`nmsim.io.opensim_files.read_motion` (degrees converted).

        With ``model`` (a :class:`nmsim.Model`, built-in name or file) the
        columns are mapped onto its joints, in its order (``coordinates`` and
        ``unknown`` as in ``read_motion``); every joint needs a column. Without,
        every coordinate column of the file is a joint, in file order.
        """
        from nmsim.errors import MotionFileError
        from nmsim.io import opensim_files as of

        if model is None:
            table = of.read_table(path)
            labels = [lab for lab in table.labels if of.classify_label(lab)[0] in ("value", "plain")
                      and not lab.endswith("_u")]
            if not labels:
                raise MotionFileError(table.path, table.label_line, "no coordinate columns")
            scale = math.pi / 180.0 if table.in_degrees else 1.0
            q = np.stack([table.column(lab) for lab in labels], -1) * scale
            names = [of.classify_label(lab)[1] for lab in labels]
            return cls(table.time, q, cutoff_hz=cutoff_hz, names=names)
        table, m, arrays, _, mapping = of.motion_arrays(path, model, coordinates=coordinates, unknown=unknown)
        q = arrays.get("value", np.full((table.time.size, m.n_joints), np.nan))
        if np.isnan(q).all(axis=0).any():
            missing = [j for j, gone in zip(m.joint_names, np.isnan(q).all(axis=0)) if gone]
            raise MotionFileError(table.path, None, f"no angle column for joint(s) {missing} "
                                                    f"(the file's columns: {list(table.labels)})")
        return cls(table.time, q, cutoff_hz=cutoff_hz, names=list(m.joint_names))

    def derivative(self, t, n):
        """The ``n``-th time derivative of the desired angles at ``t`` (s),
        ``(len(t), n_joints)``: the spline's own; zero outside the samples
        (``n >= 1``). ``n = 3`` is the jerk (rad/s^3)."""
        t = np.asarray(t, dtype=float)
        if n == 0:
            return self.evaluate(t)[0]
        tc = np.clip(t, self.time[0], self.time[-1])
        inside = ((t >= self.time[0]) & (t <= self.time[-1]))[..., None]
        return np.where(inside, self._spline(tc, n), 0.0)

    def describe(self) -> dict:
        d = {"kind": "measured", "t0": float(self.time[0]), "t1": float(self.time[-1]),
             "samples": int(self.time.size), "cutoff_hz": self.cutoff_hz,
             "filter": "OpenSim pad(n/2) + lowpassIIR (3rd order Butterworth, forward-backward)"
             if self.cutoff_hz else "none"}
        if self.names is not None:
            d["joints"] = list(self.names)
        return d
