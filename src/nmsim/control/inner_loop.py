"""Inner loop: the feedback-linearizing muscle-force controller (Section 4).

Differentiating the tendon law (11) gives ``dft/dt = k_t (dlmt/dt - lo vbar)``
with ``k_t`` the tendon's local stiffness (N/m; ``Kt fo/ls`` for (2)). Imposing
``dft/dt = kf (ft_d - ft)`` fixes the wanted fiber velocity

    vbar_w = (dlmt/dt - kf (ft_d - ft) / k_t) / lo                         (1/s)

and the activation that produces it follows from (9) on the middle branch of (8):

    a_w = (ft - fp(lbar)) / (fl(lbar) fv(vbar_w))          (forces / fo, -)

clipped to ``[a_min, 1]``. The excitation ``u`` then comes from one of the modes:

- ``"paper"``: ``u = a_w``, the paper's choice ("a gain equal to 1"): the
  design ignores the activation dynamics (1) between ``u`` and ``a``;
- ``"inverse-activation"``: ``u`` is the constant excitation that brings the
  activation exactly to ``a_w`` by the end of the control step, inverting the
  exact solution of (1) over one step (clipped to ``[a_min, 1]``).

(A third mode that added the backward-differenced rate of the QP's desired
force was tried on arm26's measured motion and tracked 5-15 times worse: the
desired forces carry the outer loop's feedback, and their one-step difference
closes a delayed derivative loop. It is not offered.)

The law is family-generic: ``k_t``, the pennation geometry and the inverse of
the velocity law come from the muscle's family
(:mod:`nmsim.muscle.families.dispatch`: ``wanted_activation``, which composes
``wanted_velocity`` and ``activation_for_velocity``; ``excitation_for_activation``).
A rigid tendon (millard2012's ``ignore_tendon_compliance``) has no fiber velocity
to choose: its force is algebraic in ``a`` at the path's fiber state, and the same law
``dft/dt = kf (ft_d - ft)`` over one control step asks for the activation whose force
is ``ft + kf (ft_d - ft) dt``.

Why ``"paper"`` fails with (1) in the plant: the stiff fiber keeps
``ft ~ fp + a fl fo`` and the command differs from the current activation only by
``a_w - a ~ 3 a |vbar_w| = 3 a ls kf (ft_d - ft) / (Kt fo lo)``; (1) turns that into
``da/dt = (a_w - a)/tau_a``, so ``dft/dt ~ (3 a fl ls kf / (Kt lo tau_a)) (ft_d - ft)``,
about 1.4 1/s for the paper's arm instead of kf = 10 1/s (docs/reproduction.md).
"""

from __future__ import annotations

from numba import njit

from nmsim.muscle.families import dispatch as fam

#: Force-loop gain of the paper, 1/s (Section 4: kf = 10).
KF_PAPER = 10.0
#: Inner-loop modes; the kernel receives a mode's index in this tuple.
INNER_MODES = ("paper", "inverse-activation")
INNER_MODE_CODES = {m: i for i, m in enumerate(INNER_MODES)}
_PAPER = INNER_MODE_CODES["paper"]


@njit(cache=True, error_model="numpy", _nrt=False)
def excitation(mode, family, force_des, force, lbar, lmt, lmt_dot, a, kf, dt, p):
    """Excitation ``u`` of one muscle for the inner-loop ``mode`` (an index of
    :data:`INNER_MODES`) and ``family`` (a code of
    :data:`nmsim.muscle.families.dispatch.FAMILY_CODES`): forces in N, ``lmt`` m, ``lmt_dot`` m/s, ``kf`` 1/s,
    ``dt`` the control period (s), ``p`` the muscle's parameter row. Returns
    ``(u, clipped)`` with ``clipped`` True when the wanted activation was
    outside ``[a_min, 1]``."""
    raw = fam.wanted_activation(family, lbar, lmt, lmt_dot, force, kf * (force_des - force), dt, p)
    a_lo = fam.a_min(family, p)
    clipped = raw > 1.0 or raw < a_lo or raw != raw
    a_w = min(max(raw, a_lo), 1.0)
    if mode == _PAPER:
        return a_w, clipped
    return fam.excitation_for_activation(family, a_w, a, dt, p), clipped
