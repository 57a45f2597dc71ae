"""Hill-type musculotendon units: curves (4), (5), (8); activation (1);
contraction (2), (9)-(11); force envelope (12)."""

from nmsim.muscle.activation import activation_rate, activation_step, excitation_for_activation
from nmsim.muscle.contraction import (
    equilibrium_residual,
    fiber_velocity,
    fv_star,
    output_force,
    tendon_force,
    tendon_length,
)
from nmsim.muscle.curves import A_MIN, FV_MAX, FV_MIN, V_MAX, V_MIN, fl, fp, fv, gcd
from nmsim.muscle.envelope import force_envelope

__all__ = [
    "A_MIN", "FV_MAX", "FV_MIN", "V_MAX", "V_MIN",
    "activation_rate", "activation_step", "excitation_for_activation",
    "equilibrium_residual", "fiber_velocity", "fv_star", "output_force",
    "tendon_force", "tendon_length", "fl", "fp", "fv", "gcd", "force_envelope",
]
