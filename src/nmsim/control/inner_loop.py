"""Inner loop: the feedback-linearizing muscle-force controller (Section 4).

Differentiating (11) gives ``dft/dt = (Kt fo/ls)(dlmt/dt - lo vbar)``. Imposing
``dft/dt = kf (ft_d - ft)`` fixes the wanted fiber velocity

    vbar_w = (dlmt/dt - ls kf (ft_d - ft) / (Kt fo)) / lo                 (1/s)

and the activation that produces it follows from (9) on the middle branch of (8):

    a_w = (ft - fp(lbar)) / (fl(lbar) fv(vbar_w) fo)                        (-)

clipped to ``[a_min, 1]``. The excitation ``u`` then comes from one of the modes:

- ``"paper"``: ``u = a_w``, the paper's choice ("a gain equal to 1"): the
  design ignores the activation dynamics (1) between ``u`` and ``a``;
- ``"inverse-activation"``: ``u`` is the constant excitation that brings the
  activation exactly to ``a_w`` by the end of the control step, inverting the
  exact solution of (1) over one step (clipped to ``[a_min, 1]``).

Why ``"paper"`` fails with (1) in the plant: the stiff fiber keeps
``ft ~ fp + a fl fo`` and the command differs from the current activation only by
``a_w - a ~ 3 a |vbar_w| = 3 a ls kf (ft_d - ft) / (Kt fo lo)``; (1) turns that into
``da/dt = (a_w - a)/tau_a``, so ``dft/dt ~ (3 a fl ls kf / (Kt lo tau_a)) (ft_d - ft)``,
about 1.4 1/s for the paper's arm instead of kf = 10 1/s (docs/reproduction.md).
"""

from __future__ import annotations

import numpy as np

from nmsim.muscle.activation import excitation_for_activation
from nmsim.muscle.curves import A_MIN, fl, fp, fv

#: Force-loop gain of the paper, 1/s (Section 4: kf = 10).
KF_PAPER = 10.0
INNER_MODES = ("paper", "inverse-activation")
INNER_MODE_CODES = {"paper": 0, "inverse-activation": 1}
#: Floor on fl fv in the division above (fl > 0 always; fv >= fv_min ~ 5e-3).
ACTIVE_FLOOR = 1e-12


def wanted_fiber_velocity(force_des, force, lmt_dot, fo, lo, ls, Kt, kf=KF_PAPER):
    """Fiber velocity that makes ``dft/dt = kf (ft_d - ft)``, in 1/s (forces N,
    ``lmt_dot`` m/s)."""
    return (lmt_dot - ls * kf * (force_des - force) / (Kt * fo)) / lo


def wanted_activation(force_des, force, lbar, lmt_dot, fo, lo, ls, Kt, kf=KF_PAPER, *, clip=True):
    """Activation from the inversion of (9) at the wanted velocity (dimensionless),
    clipped to ``[A_MIN, 1]`` unless ``clip=False``."""
    v = wanted_fiber_velocity(force_des, force, lmt_dot, fo, lo, ls, Kt, kf)
    active = np.maximum(fl(lbar) * fv(v), ACTIVE_FLOOR)
    raw = (force / fo - fp(lbar)) / active
    return np.clip(raw, A_MIN, 1.0) if clip else raw


def excitation(mode, a_wanted, a, dt, tau_a, tau_d):
    """Excitation ``u`` for the inner-loop ``mode`` (see module docstring)."""
    if mode == "paper":
        return np.asarray(a_wanted, dtype=float).copy()
    if mode == "inverse-activation":
        return excitation_for_activation(a_wanted, a, dt, tau_a, tau_d)
    raise ValueError(f"unknown inner-loop mode {mode!r}; choose one of {INNER_MODES}")
