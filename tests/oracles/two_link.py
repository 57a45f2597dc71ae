"""Test oracle: skeletal dynamics (13) of a planar two-link chain in closed form
(Rengifo et al. 2010, Section 3.1). nmsim itself uses the general chain
(:mod:`nmsim.skeleton.chain`); this file is kept only to check it.

The functions take a :class:`PlanarArm` (or any object with its attributes),
made from a format-1 model file by :func:`planar_arm`.

``D(q2) qdd + C(q, qd) qd + G(q) = Gamma`` with joint angles ``q = (q1, q2)``
in rad (shoulder, elbow), torques in N m. Functions broadcast over leading batch
axes: ``q`` and ``qd`` have shape ``(..., 2)``.

Angle reference for gravity (a model option; the paper's footnote is lost):

- ``"horizontal"``: q1 is the upper arm's angle from the horizontal, so the
  gravity torque is ``g (M1 c1 + M2 l1) cos q1 + g M2 c2 cos(q1 + q2)``;
- ``"hanging"``: q1 is measured from the downward vertical (q = 0 is the arm
  hanging straight down), so cos becomes sin.

Positive angles rotate each link counter-clockwise, the elbow relative to the
upper arm.
"""

from __future__ import annotations

import numpy as np

from typing import NamedTuple

ANGLE_REFERENCES = ("horizontal", "hanging")


class PlanarArm(NamedTuple):
    """The planar two-link parameters of a format-1 model file (SI units)."""

    mass: np.ndarray
    length: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    gravity: float
    angle_reference: str


def planar_arm(source="rengifo2010", **changes) -> PlanarArm:
    """The :class:`PlanarArm` of a format-1 model file (a built-in name or TOML
    text), with optional field ``changes`` (e.g. ``angle_reference="horizontal"``)."""
    import tomllib

    from nmsim.models.loader import BUILTIN_MODELS, builtin_text

    d = tomllib.loads(builtin_text(source) if source in BUILTIN_MODELS else source)
    segs = d["segments"]
    arm = PlanarArm(*(np.array([float(s[k]) for s in segs]) for k in ("mass", "length", "com", "inertia")),
                    float(d["gravity"]), d["angle_reference"])
    return arm._replace(**changes)


def _params(model):
    (M1, M2), (l1, _), (c1, c2), (I1, I2) = model.mass, model.length, model.com, model.inertia
    return M1, M2, l1, c1, c2, I1, I2


def mass_matrix(model, q):
    """Inertia matrix D(q2) of (13), kg m^2, shape ``(..., 2, 2)``; symmetric
    positive definite for every q2."""
    M1, M2, l1, c1, c2, I1, I2 = _params(model)
    cos2 = np.cos(np.asarray(q, dtype=float)[..., 1])
    d11 = I1 + I2 + M1 * c1**2 + M2 * (l1**2 + c2**2 + 2.0 * l1 * c2 * cos2)
    d12 = I2 + M2 * (c2**2 + l1 * c2 * cos2)
    d22 = np.broadcast_to(I2 + M2 * c2**2, d11.shape)
    return np.stack([np.stack([d11, d12], -1), np.stack([d12, d22], -1)], -2)


def coriolis(model, q, qd):
    """Coriolis and centrifugal torques ``C(q, qd) qd`` of (13), N m:
    ``[-h (2 qd1 qd2 + qd2^2), h qd1^2]`` with ``h = M2 l1 c2 sin q2``."""
    M1, M2, l1, c1, c2, I1, I2 = _params(model)
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    h = M2 * l1 * c2 * np.sin(q[..., 1])
    return np.stack([-h * (2.0 * qd[..., 0] * qd[..., 1] + qd[..., 1] ** 2), h * qd[..., 0] ** 2], -1)


def gravity_torque(model, q):
    """Gravity torques G(q) of (13), N m, for the model's angle reference."""
    M1, M2, l1, c1, c2, I1, I2 = _params(model)
    q = np.asarray(q, dtype=float)
    if model.angle_reference not in ANGLE_REFERENCES:
        raise ValueError(f"angle_reference must be one of {ANGLE_REFERENCES}, got {model.angle_reference!r}")
    trig = np.sin if model.angle_reference == "hanging" else np.cos
    g = model.gravity
    t12 = g * M2 * c2 * trig(q[..., 0] + q[..., 1])
    return np.stack([g * (M1 * c1 + M2 * l1) * trig(q[..., 0]) + t12, t12], -1)


def forward_dynamics(model, q, qd, torque):
    """Joint accelerations from (13): ``qdd = D^-1 (Gamma - C qd - G)`` in rad/s^2."""
    D = mass_matrix(model, q)
    rhs = np.asarray(torque, dtype=float) - coriolis(model, q, qd) - gravity_torque(model, q)
    return np.linalg.solve(D, rhs[..., None])[..., 0]


def inverse_dynamics(model, q, qd, qdd):
    """Joint torques from (13): ``Gamma = D qdd + C qd + G`` in N m."""
    D = mass_matrix(model, q)
    return (D @ np.asarray(qdd, dtype=float)[..., None])[..., 0] + coriolis(model, q, qd) + gravity_torque(model, q)


def kinetic_energy(model, q, qd):
    """Kinetic energy ``qd^T D(q2) qd / 2`` in J."""
    qd = np.asarray(qd, dtype=float)
    return 0.5 * np.einsum("...i,...ij,...j->...", qd, mass_matrix(model, q), qd)


def potential_energy(model, q):
    """Gravitational potential energy in J (zero at the shoulder's height), such
    that ``G = dV/dq`` for the model's angle reference."""
    M1, M2, l1, c1, c2, I1, I2 = _params(model)
    q = np.asarray(q, dtype=float)
    g = model.gravity
    if model.angle_reference == "hanging":   # height = -cos(angle) along the link
        h1, h12 = -np.cos(q[..., 0]), -np.cos(q[..., 0] + q[..., 1])
    else:
        h1, h12 = np.sin(q[..., 0]), np.sin(q[..., 0] + q[..., 1])
    return g * ((M1 * c1 + M2 * l1) * h1 + M2 * c2 * h12)
