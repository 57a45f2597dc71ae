"""Moment arms (14) and musculotendon lengths (15)."""

from nmsim.geometry.moment_arms import (
    joint_torques,
    moment_arm_matrix,
    musculotendon_length,
    musculotendon_velocity,
)

__all__ = ["joint_torques", "moment_arm_matrix", "musculotendon_length", "musculotendon_velocity"]
