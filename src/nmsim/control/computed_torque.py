"""Outer loop: computed torque control, equations (17)-(18)."""

from __future__ import annotations

import numpy as np

from nmsim.skeleton import coriolis, gravity_torque, mass_matrix


def outer_loop_acceleration(q, qd, q_des, qd_des, qdd_des, kp, kd):
    """Commanded accelerations (18), rad/s^2:
    ``eta_i = qdd_d,i + kp_i (q_d,i - q_i) + kd_i (qd_d,i - qd_i)``; ``kp`` in 1/s^2,
    ``kd`` in 1/s, per joint."""
    return qdd_des + np.asarray(kp) * (q_des - q) + np.asarray(kd) * (qd_des - qd)


def computed_torque(model, q, qd, q_des, qd_des, qdd_des, kp, kd):
    """Desired joint torques (17), N m: ``Gamma_d = D(q2) eta + C(q, qd) qd + G(q)``."""
    eta = outer_loop_acceleration(q, qd, q_des, qd_des, qdd_des, kp, kd)
    D = mass_matrix(model, q)
    return (D @ eta[..., None])[..., 0] + coriolis(model, q, qd) + gravity_torque(model, q)
