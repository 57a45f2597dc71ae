"""Tendon and contraction dynamics, equations (2), (6)-(11) of Rengifo et al. (2010),
as NumPy ufuncs over the compiled laws of :mod:`nmsim.muscle.families.rengifo2010`.

Arrays broadcast over muscles (and any leading batch axes). Muscle parameters
``fo`` (N), ``lo`` (m), ``ls`` (m), ``Kt`` (dimensionless tendon stiffness)
broadcast with them. Pennation is zero.
"""

from __future__ import annotations

import numpy as np
from numba import njit, vectorize

from nmsim.muscle.curves import fl, fp, fv
from nmsim.muscle.families import rengifo2010 as _r
from nmsim.muscle.families.rengifo2010 import A_MIN, TENDON_RUPTURE_STRAIN  # noqa: F401

_S4 = ["float64(float64, float64, float64, float64)"]
_S7 = ["float64(float64, float64, float64, float64, float64, float64, float64)"]


@njit(cache=True)
def _row(fo, lo, ls, Kt):
    p = np.zeros(_r.N_PARAMS)
    p[_r.FO], p[_r.LO], p[_r.LS], p[_r.KT] = fo, lo, ls, Kt
    return p


@vectorize(_S4, cache=True)
def tendon_force(lt, fo, ls, Kt):
    """Tendon force (2) in N: ``Kt (lt - ls)/ls fo`` for ``lt >= ls``, 0 below
    slack (a slack tendon carries no force). ``lt``, ``ls`` in m, ``fo`` in N.

    >>> round(float(tendon_force(0.021, 900.0, 0.02, 37.5)), 6)
    1687.5
    """
    return fo * _r.tendon_force(lt, _row(fo, 1.0, ls, Kt))[0]


def tendon_length(lmt, lbar, lo):
    """Tendon length ``lt = lmt - lbar lo`` in m (Fig. 2, zero pennation)."""
    return np.asarray(lmt, dtype=float) - np.asarray(lbar, dtype=float) * lo


@vectorize(["float64(float64, float64, float64, float64, float64, float64)"], cache=True)
def output_force(lbar, lmt, fo, lo, ls, Kt):
    """Output force of the unit, equation (11), in N:
    ``Kt (lmt - lbar lo - ls)/ls fo`` (0 when the tendon is slack)."""
    return _r.output_force(lbar, lmt, _row(fo, lo, ls, Kt))


@vectorize(_S7, cache=True)
def fv_star(lbar, a, lmt, fo, lo, ls, Kt):
    """The argument of (8), from the fiber equilibrium (7), equation (9):
    ``fv* = (ft(lmt - lbar lo) - fp(lbar)) / (a fl(lbar) fo)``, dimensionless,
    the compiled law of the kernel (``a`` floored at ``A_MIN``, ``a fl`` at
    1e-300, so it never divides by zero)."""
    return _r.fv_star(lbar, a, lmt, _row(fo, lo, ls, Kt))


@vectorize(_S7, cache=True)
def fiber_velocity(lbar, a, lmt, fo, lo, ls, Kt):
    """Contraction dynamics (10): ``d(lbar)/dt = gcd(fv*(lbar, a, lmt))`` in 1/s,
    with (8) for ``gcd`` and (9) for ``fv*``."""
    return _r.fiber_velocity(lbar, a, lmt, _row(fo, lo, ls, Kt))[0]


@vectorize(_S7, cache=True)
def fiber_velocity_dlbar(lbar, a, lmt, fo, lo, ls, Kt):
    """Partial derivative of (10) with respect to ``lbar`` (1/s per unit lbar),
    the stiff eigenvalue of the fiber ODE. Zero on the saturated branches of (8)."""
    return _r.fiber_velocity(lbar, a, lmt, _row(fo, lo, ls, Kt))[1]


def equilibrium_residual(lbar, vbar, a, lmt, fo, lo, ls, Kt):
    """Residual of the fiber equilibrium (7) in N:
    ``ft(lmt - lbar lo) - fp(lbar) - a fl(lbar) fv(vbar) fo``. Zero along a
    trajectory of (10) whenever (8) is on its middle branch."""
    return (output_force(lbar, lmt, fo, lo, ls, Kt)
            - fp(lbar) * fo - np.asarray(a) * fl(lbar) * fv(vbar) * fo)
