"""Activation dynamics, equation (1) of Rengifo et al. (2010), as NumPy ufuncs
over the compiled laws of :mod:`nmsim.muscle.families.rengifo2010`."""

from __future__ import annotations

import numpy as np
from numba import njit, vectorize

from nmsim.muscle.families import rengifo2010 as _r

_S4 = ["float64(float64, float64, float64, float64)"]
_S5 = ["float64(float64, float64, float64, float64, float64)"]


@njit(cache=True)
def _row(tau_a, tau_d):
    p = np.zeros(_r.N_PARAMS)
    p[_r.TAU_A], p[_r.TAU_D] = tau_a, tau_d
    return p


@vectorize(_S4, cache=True)
def activation_rate(u, a, tau_a, tau_d):
    """Activation dynamics (1): da/dt in 1/s.

    ``(u - a)/tau_a`` if ``u >= a`` (activation), else ``(u - a)/tau_d``
    (deactivation). ``u`` and ``a`` are dimensionless in ``[A_MIN, 1]``;
    ``tau_a``, ``tau_d`` in s.

    >>> float(activation_rate(1.0, 0.0, 0.04, 0.07))
    25.0
    """
    return _r.activation_rate(u, a, _row(tau_a, tau_d))


@vectorize(_S5, cache=True)
def activation_step(u, a0, dt, tau_a, tau_d):
    """Exact solution of (1) over ``dt`` seconds with ``u`` held constant:
    ``a(dt) = u + (a0 - u) exp(-dt / tau)``, ``tau = tau_a`` if ``u >= a0`` else
    ``tau_d``. Dimensionless; ``dt``, ``tau`` in s."""
    return _r.activation_step(u, a0, dt, _row(tau_a, tau_d))


@vectorize(_S5, cache=True)
def excitation_for_activation(a_target, a0, dt, tau_a, tau_d):
    """Invert the exact step of (1): the constant excitation ``u`` that brings
    the activation from ``a0`` to ``a_target`` in ``dt`` seconds, clipped to
    ``[A_MIN, 1]``. Dimensionless."""
    return _r.excitation_for_activation(a_target, a0, dt, _row(tau_a, tau_d))


__all__ = ["activation_rate", "activation_step", "excitation_for_activation", "np"]
