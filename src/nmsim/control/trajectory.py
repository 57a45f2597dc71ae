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
