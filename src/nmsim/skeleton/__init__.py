"""Skeletal dynamics (13) of the planar two-link chain."""

from nmsim.skeleton.two_link import (
    coriolis,
    forward_dynamics,
    gravity_torque,
    inverse_dynamics,
    kinetic_energy,
    mass_matrix,
    potential_energy,
)

__all__ = ["coriolis", "forward_dynamics", "gravity_torque", "inverse_dynamics",
           "kinetic_energy", "mass_matrix", "potential_energy"]
