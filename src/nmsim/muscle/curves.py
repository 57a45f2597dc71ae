"""Normalized Hill-model curves of Rengifo et al. (2010), Section 2.2, as NumPy ufuncs.

The laws are written once, as compiled scalar functions in
:mod:`nmsim.muscle.families.rengifo2010`; these are their vectorized views
(numba ufuncs calling the same functions), for plots, tests and analysis.
``lbar = lm / lo`` is the normalized fiber length and ``vbar = d(lbar)/dt`` its
time derivative in 1/s (shortening is ``vbar < 0``).
"""

from __future__ import annotations

from numba import vectorize

from nmsim.muscle.families import rengifo2010 as _r
from nmsim.muscle.families.rengifo2010 import (  # noqa: F401  (the paper's constants, re-exported)
    A_MIN, FL_HIGH, FL_LOW, FL_SLOPE, FP_SCALE, FP_SHIFT, FP_SLOPE, FV_MAX, FV_MIN, FV_SLOPE, V_MAX, V_MIN,
)

__all__ = ["A_MIN", "V_MIN", "V_MAX", "FV_MIN", "FV_MAX", "fl", "fv", "fp", "gcd",
           "dfl_dlbar", "dfp_dlbar", "dgcd_dfv"]

_SIG = ["float64(float64)"]


@vectorize(_SIG, cache=True)
def fl(lbar):
    """Active force-length relation fl(lbar), equation (4). Dimensionless.

    ``fl = 1/(1+exp(-12 (lbar-0.6))) + 1/(1+exp(12 (lbar-1.4))) - 1``; it peaks
    at ``lbar = 1`` with ``fl(1) = 0.98367``.

    >>> round(float(fl(1.0)), 4)
    0.9837
    """
    return _r.curves(lbar)[0]


@vectorize(_SIG, cache=True)
def dfl_dlbar(lbar):
    """Derivative of (4) with respect to lbar. Dimensionless."""
    return _r.curves(lbar)[2]


@vectorize(_SIG, cache=True)
def fp(lbar):
    """Passive fiber force normalized by fo, fp(lbar)/fo (Section 2.2). Dimensionless.

    ``fp = 2.5 / (1 + exp(-12 (lbar - 1.425)))``, so ``fp(1.425) = 1.25``.

    >>> float(fp(1.425))
    1.25
    """
    return _r.curves(lbar)[1]


@vectorize(_SIG, cache=True)
def dfp_dlbar(lbar):
    """Derivative of the normalized passive force with respect to lbar."""
    return _r.curves(lbar)[3]


@vectorize(_SIG, cache=True)
def fv(vbar):
    """Force-velocity relation fv(vbar), equation (5). Dimensionless; vbar in 1/s.

    ``2 / (1 + exp(-6 vbar))`` on ``[V_MIN, V_MAX]``, saturated to ``FV_MIN``
    below and ``FV_MAX = 1.8`` above.

    >>> float(fv(0.0)), float(fv(1.0))
    (1.0, 1.8)
    """
    return _r.fv(vbar)


@vectorize(_SIG, cache=True)
def gcd(fv_star):
    """Inverse force-velocity relation, equation (8). Returns vbar in 1/s.

    ``-(1/6) ln(2/fv* - 1)`` for ``fv* in [FV_MIN, FV_MAX]``, saturated to
    ``V_MIN`` below and ``V_MAX`` above (this also covers ``fv* <= 0``).

    >>> float(gcd(1.0)) == 0.0
    True
    """
    return _r.gcd(fv_star)[0]


@vectorize(_SIG, cache=True)
def dgcd_dfv(fv_star):
    """Derivative of (8) with respect to fv*: ``2 / (6 f (2 - f))`` on the middle
    branch, 0 on the saturated ones (1/s per unit fv)."""
    return _r.gcd(fv_star)[1]
