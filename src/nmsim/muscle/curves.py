"""Normalized Hill-model curves of Rengifo et al. (2010), Section 2.2.

All curves are dimensionless and vectorized over NumPy arrays (scalars work
too). ``lbar = lm / lo`` is the normalized fiber length and ``vbar = d(lbar)/dt``
its time derivative in 1/s (shortening is ``vbar < 0``).

The constants below are the paper's; every other module takes them from here.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "A_MIN",
    "V_MIN",
    "V_MAX",
    "FV_MIN",
    "FV_MAX",
    "fl",
    "fv",
    "fp",
    "gcd",
    "dfl_dlbar",
    "dfp_dlbar",
    "dgcd_dfv",
]

#: Minimal activation a_min (paper, after (9)): keeps (9) from dividing by zero.
A_MIN: float = 1e-6
#: Lower bound of the middle branch of (5), 1/s (paper, from Zajac 1989).
V_MIN: float = -1.0
#: fv at v_min, deduced in the paper: 2 / (1 + e^6) ~= 0.004945.
FV_MIN: float = 2.0 / (1.0 + math.exp(6.0))
#: Eccentric force plateau of (5) (paper, from Zajac 1989).
FV_MAX: float = 1.8
#: Upper bound of the middle branch of (5), 1/s: -(1/6) ln(2/1.8 - 1) ~= 0.36620.
V_MAX: float = -math.log(2.0 / FV_MAX - 1.0) / 6.0

#: Passive curve constants: fp = FP_SCALE / (1 + exp(-FP_SLOPE (lbar - FP_SHIFT))).
FP_SCALE, FP_SLOPE, FP_SHIFT = 2.5, 12.0, 1.425
#: Active force-length constants of (4).
FL_SLOPE, FL_LOW, FL_HIGH = 12.0, 0.6, 1.4
#: Force-velocity slope of (5).
FV_SLOPE = 6.0


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def fl(lbar):
    """Active force-length relation fl(lbar), equation (4). Dimensionless.

    ``fl = 1/(1+exp(-12 (lbar-0.6))) + 1/(1+exp(12 (lbar-1.4))) - 1``; it peaks
    at ``lbar = 1`` with ``fl(1) = 0.98367``.

    >>> round(float(fl(1.0)), 4)
    0.9837
    """
    lbar = np.asarray(lbar, dtype=float)
    return _sigmoid(FL_SLOPE * (lbar - FL_LOW)) + _sigmoid(-FL_SLOPE * (lbar - FL_HIGH)) - 1.0


def dfl_dlbar(lbar):
    """Derivative of (4) with respect to lbar. Dimensionless."""
    lbar = np.asarray(lbar, dtype=float)
    s1 = _sigmoid(FL_SLOPE * (lbar - FL_LOW))
    s2 = _sigmoid(-FL_SLOPE * (lbar - FL_HIGH))
    return FL_SLOPE * (s1 * (1.0 - s1) - s2 * (1.0 - s2))


def fp(lbar):
    """Passive fiber force normalized by fo, fp(lbar)/fo (Section 2.2). Dimensionless.

    ``fp = 2.5 / (1 + exp(-12 (lbar - 1.425)))``, so ``fp(1.425) = 1.25``.

    >>> float(fp(1.425))
    1.25
    """
    lbar = np.asarray(lbar, dtype=float)
    return FP_SCALE * _sigmoid(FP_SLOPE * (lbar - FP_SHIFT))


def dfp_dlbar(lbar):
    """Derivative of the normalized passive force with respect to lbar."""
    s = _sigmoid(FP_SLOPE * (np.asarray(lbar, dtype=float) - FP_SHIFT))
    return FP_SCALE * FP_SLOPE * s * (1.0 - s)


def fv(vbar):
    """Force-velocity relation fv(vbar), equation (5). Dimensionless; vbar in 1/s.

    ``2 / (1 + exp(-6 vbar))`` on ``[V_MIN, V_MAX]``, saturated to ``FV_MIN``
    below and ``FV_MAX = 1.8`` above.

    >>> float(fv(0.0)), float(fv(1.0))
    (1.0, 1.8)
    """
    v = np.clip(np.asarray(vbar, dtype=float), V_MIN, V_MAX)
    # the upper plateau is FV_MAX exactly (the sigmoid at V_MAX is 1 ulp below it)
    return np.where(v >= V_MAX, FV_MAX, 2.0 / (1.0 + np.exp(-FV_SLOPE * v)))


def gcd(fv_star):
    """Inverse force-velocity relation, equation (8). Returns vbar in 1/s.

    ``-(1/6) ln(2/fv* - 1)`` for ``fv* in [FV_MIN, FV_MAX]``, saturated to
    ``V_MIN`` below and ``V_MAX`` above (this also covers ``fv* <= 0``).

    >>> float(gcd(1.0)) == 0.0
    True
    """
    f = np.clip(np.asarray(fv_star, dtype=float), FV_MIN, FV_MAX)
    return -np.log(2.0 / f - 1.0) / FV_SLOPE


def dgcd_dfv(fv_star):
    """Derivative of (8) with respect to fv*: ``2 / (6 f (2 - f))`` on the middle
    branch, 0 on the saturated ones (1/s per unit fv)."""
    f = np.asarray(fv_star, dtype=float)
    inside = (f >= FV_MIN) & (f <= FV_MAX)
    fc = np.clip(f, FV_MIN, FV_MAX)
    return np.where(inside, 2.0 / (FV_SLOPE * fc * (2.0 - fc)), 0.0)
