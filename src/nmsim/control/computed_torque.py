"""Outer loop: computed torque control, equations (17)-(18)."""

from __future__ import annotations

import numpy as np
from numba import njit

from nmsim.skeleton.reduction import reduced_inverse_dynamics


@njit(cache=True, error_model="numpy", _nrt=False)
def computed_torque(tree, red, q, qd, q_des, qd_des, qdd_des, kp, kd, eta, tau_out, work):
    """Desired generalized forces (17), N m (N for a translational
    coordinate), into ``tau_out``: ``Gamma_d = M(q) eta + C(q, qd) qd + G(q)``
    = RNEA(q, qd, eta) in the independent coordinates ``q`` of ``red``
    (:func:`nmsim.skeleton.reduction.reduced_inverse_dynamics`), with the
    commanded accelerations (18) ``eta_i = qdd_d,i + kp_i (q_d,i - q_i) +
    kd_i (qd_d,i - qd_i)`` (rad/s^2 or m/s^2; ``kp`` 1/s^2, ``kd`` 1/s)
    written to ``eta``. Returns the skeleton's status (TREE_OK = 0)."""
    for j in range(q.shape[0]):
        eta[j] = qdd_des[j] + kp[j] * (q_des[j] - q[j]) + kd[j] * (qd_des[j] - qd[j])
    return reduced_inverse_dynamics(tree, red, q, qd, eta, tau_out, work)


def outer_loop_acceleration(q, qd, q_des, qd_des, qdd_des, kp, kd):
    """Commanded accelerations (18), rad/s^2 (NumPy, broadcasting over time)."""
    return qdd_des + np.asarray(kp) * (q_des - q) + np.asarray(kd) * (qd_des - qd)
