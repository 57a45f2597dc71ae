"""Musculoskeletal geometry: moment arms (14) and musculotendon lengths (15).

The moment-arm matrix R (n_joints x n_muscles, m) is data from the model file.
It is constant in the paper's arm; these functions take ``q`` so a
posture-dependent R(q) can replace :func:`moment_arm_matrix` later without
changing callers.
"""

from __future__ import annotations

import numpy as np


def moment_arm_matrix(model, q=None):
    """The moment-arm matrix R of (14) in m, shape (n_joints, n_muscles).
    Constant for the models of this version, so ``q`` is unused."""
    return model.moment_arms


def joint_torques(model, forces, q=None):
    """Joint torques (14): ``Gamma = R F`` in N m, forces in N (shape (..., n_m))."""
    return np.asarray(forces, dtype=float) @ moment_arm_matrix(model, q).T


def musculotendon_length(model, q):
    """Musculotendon lengths (15): ``lmt = lmt_rest - R^T (q - q_rest)`` in m."""
    dq = np.asarray(q, dtype=float) - model.q_rest
    return model.lmt_rest - dq @ moment_arm_matrix(model, q)


def musculotendon_velocity(model, q, qd):
    """Time derivative of (15): ``dlmt/dt = -R^T qd`` in m/s."""
    return -np.asarray(qd, dtype=float) @ moment_arm_matrix(model, q)
