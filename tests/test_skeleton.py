"""Skeletal dynamics (13) and geometry (14)-(15) of the arm of Rengifo et al. (2010),
Section 3, with the built-in model."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from nmsim import load_model
from nmsim.geometry import moment_arms as geo
from nmsim.skeleton import two_link as sk

REFERENCES = ("hanging", "horizontal")


@pytest.fixture(scope="module")
def model():
    return load_model("rengifo2010")


@pytest.fixture(scope="module", params=REFERENCES)
def model_ref(request, model):
    return model if model.angle_reference == request.param else model.replace(
        angle_reference=request.param)


def _random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (n, 2))
    qd = rng.uniform(-5.0, 5.0, (n, 2))
    return rng, q, qd


# --------------------------------------------------------------------------- D(q2)

def test_mass_matrix_symmetric_positive_definite(model):
    q2 = np.linspace(-np.pi, np.pi, 721)
    q = np.stack([np.zeros_like(q2), q2], -1)
    D = sk.mass_matrix(model, q)
    assert D.shape == (721, 2, 2)
    np.testing.assert_array_equal(D, np.swapaxes(D, -1, -2))
    eig = np.linalg.eigvalsh(D)
    assert np.all(eig > 0.0)
    assert eig.min() > 1e-3                     # well conditioned, not merely positive
    # independent of q1
    q_shift = q + np.array([1.234, 0.0])
    np.testing.assert_array_equal(sk.mass_matrix(model, q_shift), D)


def test_mass_matrix_table1_values(model):
    M1, M2, l1, c1, c2, I1, I2 = 1.8, 1.6, 0.32, 0.16, 0.16, 0.015, 0.013
    D = sk.mass_matrix(model, np.array([0.3, 0.0]))
    d11 = I1 + I2 + M1 * c1**2 + M2 * (l1**2 + c2**2 + 2 * l1 * c2)
    d12 = I2 + M2 * (c2**2 + l1 * c2)
    d22 = I2 + M2 * c2**2
    np.testing.assert_allclose(D, [[d11, d12], [d12, d22]], rtol=1e-14)


# --------------------------------------------------------------------------- (13)

def test_inverse_forward_round_trip(model_ref):
    rng, q, qd = _random_states(500)
    tau = rng.uniform(-50.0, 50.0, (500, 2))
    qdd = sk.forward_dynamics(model_ref, q, qd, tau)
    np.testing.assert_allclose(sk.inverse_dynamics(model_ref, q, qd, qdd), tau,
                               rtol=1e-10, atol=1e-10)
    qdd2 = rng.uniform(-100.0, 100.0, (500, 2))
    back = sk.forward_dynamics(model_ref, q, qd, sk.inverse_dynamics(model_ref, q, qd, qdd2))
    np.testing.assert_allclose(back, qdd2, rtol=1e-10, atol=1e-9)
    # unbatched call agrees with the batch
    np.testing.assert_allclose(sk.forward_dynamics(model_ref, q[7], qd[7], tau[7]), qdd[7],
                               rtol=1e-13)


def test_coriolis_is_consistent_with_mass_matrix(model):
    """C(q, qd) qd = dD/dt qd - 1/2 d(qd^T D qd)/dq (Lagrange), by finite differences."""
    _, q, qd = _random_states(50, seed=3)
    h = 1e-6
    dD_dq2 = (sk.mass_matrix(model, q + [0, h]) - sk.mass_matrix(model, q - [0, h])) / (2 * h)
    Ddot = dD_dq2 * qd[:, 1, None, None]
    expected = np.einsum("nij,nj->ni", Ddot, qd)
    expected[:, 1] -= 0.5 * np.einsum("ni,nij,nj->n", qd, dD_dq2, qd)
    np.testing.assert_allclose(sk.coriolis(model, q, qd), expected, rtol=1e-7, atol=1e-8)


def test_gravity_is_gradient_of_potential(model_ref):
    _, q, _ = _random_states(200, seed=1)
    h = 1e-6
    grad = np.stack([
        (sk.potential_energy(model_ref, q + e) - sk.potential_energy(model_ref, q - e)) / (2 * h)
        for e in (np.array([h, 0.0]), np.array([0.0, h]))], -1)
    G = sk.gravity_torque(model_ref, q)
    np.testing.assert_allclose(G, grad, rtol=0, atol=1e-7)
    assert np.abs(G).max() > 1.0                # non-trivial torques


def test_gravity_reference_postures(model):
    g = model.gravity
    hanging = model if model.angle_reference == "hanging" else model.replace(angle_reference="hanging")
    horizontal = model.replace(angle_reference="horizontal")
    # hanging straight down is an equilibrium; horizontal arm needs the full static torque
    np.testing.assert_allclose(sk.gravity_torque(hanging, np.zeros(2)), 0.0, atol=1e-14)
    full = np.array([g * (1.8 * 0.16 + 1.6 * 0.32 + 1.6 * 0.16), g * 1.6 * 0.16])
    np.testing.assert_allclose(sk.gravity_torque(horizontal, np.zeros(2)), full, rtol=1e-14)
    np.testing.assert_allclose(sk.gravity_torque(hanging, [np.pi / 2, 0.0]), full, rtol=1e-14)
    with pytest.raises(ValueError):
        model.replace(angle_reference="sideways")


def _integrate_passive(model, q0, qd0, t_end=1.0):
    def rhs(t, y):
        qdd = sk.forward_dynamics(model, y[:2], y[2:], np.zeros(2))
        return np.concatenate([y[2:], qdd])

    sol = solve_ivp(rhs, (0.0, t_end), np.concatenate([q0, qd0]), method="DOP853",
                    rtol=1e-12, atol=1e-12, t_eval=np.linspace(0.0, t_end, 201))
    assert sol.success
    return sol.y[:2].T, sol.y[2:].T


def test_passive_chain_without_gravity_conserves_kinetic_energy(model):
    m0 = model.replace(gravity=0.0)
    q, qd = _integrate_passive(m0, np.array([-0.5, 0.8]), np.array([3.0, -4.0]))
    ke = sk.kinetic_energy(m0, q, qd)
    assert np.ptp(q[:, 1]) > 0.5                # the elbow really moves (D varies)
    assert np.max(np.abs(ke - ke[0])) / ke[0] < 1e-8
    np.testing.assert_allclose(sk.potential_energy(m0, q), 0.0, atol=0)


def test_passive_chain_with_gravity_conserves_energy(model_ref):
    q, qd = _integrate_passive(model_ref, np.array([0.6, 0.9]), np.array([1.0, -2.0]))
    ke = sk.kinetic_energy(model_ref, q, qd)
    pe = sk.potential_energy(model_ref, q)
    e = ke + pe
    scale = max(abs(e[0]), ke.max(), np.ptp(pe))
    assert np.ptp(pe) > 0.5                      # gravity does work along the path
    assert np.max(np.abs(e - e[0])) / scale < 1e-8


def test_kinetic_energy_formula(model):
    _, q, qd = _random_states(20, seed=4)
    D = sk.mass_matrix(model, q)
    np.testing.assert_allclose(sk.kinetic_energy(model, q, qd),
                               [0.5 * v @ Di @ v for v, Di in zip(qd, D)], rtol=1e-14)


# --------------------------------------------------------------------------- geometry

def test_moment_arm_structure(model):
    R = geo.moment_arm_matrix(model)
    assert R.shape == (2, 6)
    ra = R[0, 0]
    rb, rc = R[0, 4], R[1, 4]
    expected = np.array([[ra, -ra, 0, 0, rb, -rb], [0, 0, ra, -ra, rc, -rc]])
    np.testing.assert_array_equal(R, expected)
    assert ra > 0 and rb > 0 and rc > 0


def test_lmt_at_rest_posture(model):
    np.testing.assert_allclose(geo.musculotendon_length(model, model.q_rest), model.lmt_rest,
                               rtol=0, atol=1e-15)
    np.testing.assert_allclose(model.q_rest, [-np.pi / 4, np.pi / 4], rtol=1e-15)


def test_lmt_formula_and_flexors_shorten(model):
    R = model.moment_arms
    q = model.q_rest + np.array([0.2, -0.3])
    np.testing.assert_allclose(geo.musculotendon_length(model, q),
                               model.lmt_rest - R.T @ (q - model.q_rest), rtol=1e-14)
    # flexing the elbow shortens its flexor and lengthens its extensor
    lmt = geo.musculotendon_length(model, model.q_rest + np.array([0.0, 0.1]))
    assert lmt[2] < model.lmt_rest[2] and lmt[3] > model.lmt_rest[3]


def test_musculotendon_velocity_is_time_derivative(model):
    t = np.linspace(0.0, 2.0, 101)
    w = np.array([1.3, 2.1])

    def path(t):
        t = np.asarray(t)[..., None]
        return model.q_rest + np.array([0.4, 0.7]) * np.sin(w * t)

    def path_d(t):
        t = np.asarray(t)[..., None]
        return np.array([0.4, 0.7]) * w * np.cos(w * t)

    h = 1e-6
    fd = (geo.musculotendon_length(model, path(t + h))
          - geo.musculotendon_length(model, path(t - h))) / (2 * h)
    vel = geo.musculotendon_velocity(model, path(t), path_d(t))
    assert vel.shape == (101, 6)
    np.testing.assert_allclose(vel, fd, rtol=0, atol=1e-9)
    assert np.abs(vel).max() > 0.01


def test_joint_torques_equal_R_F(model):
    rng = np.random.default_rng(5)
    F = rng.uniform(0.0, 2000.0, (30, 6))
    tau = geo.joint_torques(model, F)
    assert tau.shape == (30, 2)
    R = model.moment_arms
    np.testing.assert_allclose(tau, (R @ F.T).T, rtol=1e-14)
    ra, rb, rc = R[0, 0], R[0, 4], R[1, 4]
    np.testing.assert_allclose(tau[:, 0], ra * (F[:, 0] - F[:, 1]) + rb * (F[:, 4] - F[:, 5]),
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(tau[:, 1], ra * (F[:, 2] - F[:, 3]) + rc * (F[:, 4] - F[:, 5]),
                               rtol=1e-12, atol=1e-12)
    # virtual work: Gamma . qd = -F . dlmt/dt (muscles shortening do positive work)
    qd = rng.uniform(-2.0, 2.0, (30, 2))
    np.testing.assert_allclose(np.sum(tau * qd, -1),
                               -np.sum(F * geo.musculotendon_velocity(model, model.q_rest, qd), -1),
                               rtol=1e-12)
