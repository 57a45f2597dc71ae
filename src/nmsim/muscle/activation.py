"""Activation dynamics, equation (1) of Rengifo et al. (2010)."""

from __future__ import annotations

import numpy as np

from nmsim.muscle.curves import A_MIN


def activation_rate(u, a, tau_a, tau_d):
    """Activation dynamics (1): da/dt in 1/s.

    ``(u - a)/tau_a`` if ``u >= a`` (activation), else ``(u - a)/tau_d``
    (deactivation). ``u`` and ``a`` are dimensionless in ``[A_MIN, 1]``;
    ``tau_a``, ``tau_d`` in s.

    >>> float(activation_rate(1.0, 0.0, 0.04, 0.07))
    25.0
    """
    u = np.asarray(u, dtype=float)
    a = np.asarray(a, dtype=float)
    tau = np.where(u >= a, tau_a, tau_d)
    return (u - a) / tau


def activation_step(u, a0, dt, tau_a, tau_d):
    """Exact solution of (1) over ``dt`` seconds with ``u`` held constant.

    (1) is linear in ``a`` for a fixed branch, and ``a`` moves monotonically
    towards ``u`` so the branch never changes within the step:
    ``a(dt) = u + (a0 - u) exp(-dt / tau)``, ``tau = tau_a`` if ``u >= a0`` else
    ``tau_d``. Dimensionless; ``dt``, ``tau`` in s.
    """
    u = np.asarray(u, dtype=float)
    a0 = np.asarray(a0, dtype=float)
    tau = np.where(u >= a0, tau_a, tau_d)
    return u + (a0 - u) * np.exp(-dt / tau)


def excitation_for_activation(a_target, a0, dt, tau_a, tau_d):
    """Invert the exact step of (1): the constant excitation ``u`` that brings
    the activation from ``a0`` to ``a_target`` in ``dt`` seconds, clipped to
    ``[A_MIN, 1]``. Dimensionless.

    ``u = (a_target - a0 e) / (1 - e)``, ``e = exp(-dt/tau)``, ``tau = tau_a``
    when ``a_target >= a0`` (then ``u >= a0`` too) else ``tau_d``.
    """
    a_target = np.asarray(a_target, dtype=float)
    a0 = np.asarray(a0, dtype=float)
    tau = np.where(a_target >= a0, tau_a, tau_d)
    e = np.exp(-dt / tau)
    return np.clip((a_target - a0 * e) / (1.0 - e), A_MIN, 1.0)
