"""Skeletal dynamics (13) of loaded models, through ``Model.mass_matrix``,
``bias_forces``, ``inverse_dynamics`` and ``forward_dynamics`` (the general
chain), against the paper's Table 1 written out, the planar closed form
(tests/oracles/two_link.py) and energy conservation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from nmsim import load_model
from nmsim.models.loader import builtin_text, model_from_text
from oracles import two_link as sk

REFERENCES = ("hanging", "horizontal")


def _model(reference, gravity=None):
    text = builtin_text("rengifo2010").replace('angle_reference = "hanging"', f'angle_reference = "{reference}"')
    if gravity is not None:
        text = text.replace("gravity = 9.81", f"gravity = {gravity}")
    return model_from_text(text, origin=f"rengifo2010-{reference}")


@pytest.fixture(scope="module", params=REFERENCES)
def model_ref(request):
    return _model(request.param), sk.planar_arm(angle_reference=request.param)


def _random_states(n, seed=0, nj=2):
    rng = np.random.default_rng(seed)
    return rng, rng.uniform(-np.pi, np.pi, (n, nj)), rng.uniform(-5.0, 5.0, (n, nj))


def test_mass_matrix_table1_values():
    M1, M2, l1, c1, c2, I1, I2 = 1.8, 1.6, 0.32, 0.16, 0.16, 0.015, 0.013
    m = load_model("rengifo2010")
    for q2 in (0.0, 0.7, -2.0):
        D = m.mass_matrix(np.array([0.3, q2]))
        c = np.cos(q2)
        d11 = I1 + I2 + M1 * c1**2 + M2 * (l1**2 + c2**2 + 2 * l1 * c2 * c)
        d12 = I2 + M2 * (c2**2 + l1 * c2 * c)
        d22 = I2 + M2 * c2**2
        np.testing.assert_allclose(D, [[d11, d12], [d12, d22]], rtol=1e-14)


def test_matches_the_planar_closed_form(model_ref):
    model, arm = model_ref
    rng, q, qd = _random_states(200)
    for k in range(200):
        np.testing.assert_allclose(model.mass_matrix(q[k]), sk.mass_matrix(arm, q[k]), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(model.bias_forces(q[k], qd[k]),
                                   sk.coriolis(arm, q[k], qd[k]) + sk.gravity_torque(arm, q[k]),
                                   rtol=1e-12, atol=1e-12)


def test_gravity_reference_postures():
    g = 9.81
    hanging, horizontal = _model("hanging"), _model("horizontal")
    np.testing.assert_allclose(hanging.gravity_torque(np.zeros(2)), 0.0, atol=1e-14)
    full = np.array([g * (1.8 * 0.16 + 1.6 * 0.32 + 1.6 * 0.16), g * 1.6 * 0.16])
    np.testing.assert_allclose(horizontal.gravity_torque(np.zeros(2)), full, rtol=1e-14)
    np.testing.assert_allclose(hanging.gravity_torque([np.pi / 2, 0.0]), full, rtol=1e-14)


def test_inverse_forward_round_trip(model_ref):
    model, _ = model_ref
    rng, q, qd = _random_states(100)
    for k in range(100):
        qdd = rng.uniform(-100.0, 100.0, 2)
        tau = model.inverse_dynamics(q[k], qd[k], qdd)
        np.testing.assert_allclose(model.forward_dynamics(q[k], qd[k], tau), qdd, rtol=1e-10, atol=1e-9)


def _energy_drift(model, q0, qd0, potential, t_end=1.0):
    nj = model.n_joints

    def rhs(t, y):
        return np.concatenate([y[nj:], model.forward_dynamics(y[:nj], y[nj:], np.zeros(nj))])

    sol = solve_ivp(rhs, (0.0, t_end), np.concatenate([q0, qd0]), method="DOP853",
                    rtol=1e-12, atol=1e-12, t_eval=np.linspace(0.0, t_end, 101))
    assert sol.success
    q, qd = sol.y[:nj].T, sol.y[nj:].T
    ke = np.array([0.5 * v @ model.mass_matrix(x) @ v for x, v in zip(q, qd)])
    e = ke + np.array([potential(x) for x in q])
    return np.ptp(q, axis=0), np.max(np.abs(e - e[0])) / max(abs(e[0]), ke.max())


def test_passive_arm_conserves_energy(model_ref):
    model, arm = model_ref
    moved, drift = _energy_drift(model, np.array([0.6, 0.9]), np.array([1.0, -2.0]),
                                 lambda q: float(sk.potential_energy(arm, q)))
    assert moved[1] > 0.5 and drift < 1e-8


def test_arm3_without_gravity_conserves_kinetic_energy():
    """The 3-joint arm3 (a tree from a format-2 file): a free swing without
    gravity keeps its kinetic energy."""
    text = builtin_text("arm3")
    m = load_model("arm3").replace(gravity=[0.0, 0.0, 0.0])
    assert "gravity" in text
    moved, drift = _energy_drift(m, np.array([0.2, 0.9, 0.1]), np.array([2.0, -3.0, 4.0]), lambda q: 0.0)
    assert moved.min() > 0.1 and drift < 1e-8
