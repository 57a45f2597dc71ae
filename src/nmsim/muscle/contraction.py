"""Tendon and contraction dynamics, equations (2), (6)-(11) of Rengifo et al. (2010).

Arrays broadcast over muscles (and any leading batch axes). Muscle parameters
``fo`` (N), ``lo`` (m), ``ls`` (m), ``Kt`` (dimensionless tendon stiffness) are
arrays of the same trailing shape. Pennation is zero.
"""

from __future__ import annotations

import numpy as np

from nmsim.muscle.curves import A_MIN, dfl_dlbar, dfp_dlbar, dgcd_dfv, fl, fp, fv, gcd

#: Tendon strain at rupture: lt = 1.1 ls (paper, Section 2.2, from Zajac 1989).
TENDON_RUPTURE_STRAIN = 0.1


def tendon_force(lt, fo, ls, Kt):
    """Tendon force (2) in N: ``Kt (lt - ls)/ls fo`` for ``lt >= ls``, 0 below
    slack (a slack tendon carries no force). ``lt``, ``ls`` in m, ``fo`` in N.

    >>> round(float(tendon_force(0.021, 900.0, 0.02, 37.5)), 6)
    1687.5
    """
    lt = np.asarray(lt, dtype=float)
    return Kt * np.maximum(lt - ls, 0.0) / ls * fo


def tendon_length(lmt, lbar, lo):
    """Tendon length ``lt = lmt - lbar lo`` in m (Fig. 2, zero pennation)."""
    return np.asarray(lmt, dtype=float) - np.asarray(lbar, dtype=float) * lo


def output_force(lbar, lmt, fo, lo, ls, Kt):
    """Output force of the unit, equation (11), in N:
    ``Kt (lmt - lbar lo - ls)/ls fo`` (0 when the tendon is slack)."""
    return tendon_force(tendon_length(lmt, lbar, lo), fo, ls, Kt)


def fv_star(lbar, a, lmt, fo, lo, ls, Kt):
    """The argument of (8), from the fiber equilibrium (7), equation (9).

    ``fv* = (ft(lmt - lbar lo) - fp(lbar)) / (a fl(lbar) fo)``, dimensionless,
    with ``a`` floored at ``A_MIN`` so the division is defined.
    """
    a = np.maximum(np.asarray(a, dtype=float), A_MIN)
    ft = output_force(lbar, lmt, fo, lo, ls, Kt)
    return (ft - fp(lbar) * fo) / (a * fl(lbar) * fo)


def fiber_velocity(lbar, a, lmt, fo, lo, ls, Kt):
    """Contraction dynamics (10): ``d(lbar)/dt = gcd(fv*(lbar, a, lmt))`` in 1/s,
    with (8) for ``gcd`` and (9) for ``fv*``."""
    return gcd(fv_star(lbar, a, lmt, fo, lo, ls, Kt))


def fiber_velocity_dlbar(lbar, a, lmt, fo, lo, ls, Kt):
    """Partial derivative of (10) with respect to ``lbar`` (1/s per unit lbar),
    the stiff eigenvalue of the fiber ODE. Zero on the saturated branches of (8)."""
    lbar = np.asarray(lbar, dtype=float)
    a = np.maximum(np.asarray(a, dtype=float), A_MIN)
    lt = tendon_length(lmt, lbar, lo)
    taut = lt > ls
    ft = tendon_force(lt, fo, ls, Kt) / fo          # normalized
    dft = np.where(taut, -Kt * lo / ls, 0.0)        # d(ft/fo)/d(lbar)
    num = ft - fp(lbar)
    dnum = dft - dfp_dlbar(lbar)
    den = a * fl(lbar)
    dden = a * dfl_dlbar(lbar)
    fstar = num / den
    dfstar = (dnum * den - num * dden) / den**2
    return dgcd_dfv(fstar) * dfstar


def equilibrium_residual(lbar, vbar, a, lmt, fo, lo, ls, Kt):
    """Residual of the fiber equilibrium (7) in N:
    ``ft(lmt - lbar lo) - fp(lbar) - a fl(lbar) fv(vbar) fo``. Zero along a
    trajectory of (10) whenever (8) is on its middle branch."""
    return (output_force(lbar, lmt, fo, lo, ls, Kt)
            - fp(lbar) * fo - np.asarray(a) * fl(lbar) * fv(vbar) * fo)
