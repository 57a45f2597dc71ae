"""Musculotendon paths: constant (14)-(15) and polynomial lmt(q), R = -d lmt/dq.

Oracles: sympy's exact differentiation of the same polynomial, the paper's
(14)-(15) written out, and virtual work (tau . dq = -F . dlmt).
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

import nmsim
from nmsim.geometry.paths import build_path_table, moment_arms, musculotendon_lengths, path_eval


def _random_table(rng, n_joints, n_muscles, n_terms, max_deg):
    terms = []
    for _ in range(n_terms):
        i = int(rng.integers(n_muscles))
        k = int(rng.integers(1, n_joints + 1))
        joints = rng.choice(n_joints, size=k, replace=False)
        exps = {int(j): int(rng.integers(0, max_deg + 1)) for j in joints}
        terms.append((i, float(rng.normal(0.0, 0.05)), exps))
    return terms


def _sympy_oracle(terms, n_joints, n_muscles, q):
    qs = sp.symbols(f"q0:{n_joints}")
    lmt = [sp.Integer(0)] * n_muscles
    for i, c, e in terms:
        term = sp.Float(c, 30)
        for j, p in e.items():
            term *= qs[j] ** p
        lmt[i] += term
    subs = {qs[j]: sp.Float(float(q[j]), 30) for j in range(n_joints)}
    L = np.array([float(x.subs(subs)) for x in lmt])
    R = np.array([[float(-sp.diff(lmt[i], qs[j]).subs(subs)) for i in range(n_muscles)]
                  for j in range(n_joints)])
    return L, R


@pytest.mark.parametrize("seed", range(6))
def test_polynomial_path_matches_sympy(seed):
    rng = np.random.default_rng(seed)
    nj, nm = int(rng.integers(1, 5)), int(rng.integers(1, 6))
    terms = _random_table(rng, nj, nm, 12, 5)
    table = build_path_table(nj, terms)
    q = rng.uniform(-1.5, 1.5, nj)
    L = np.empty(nm)
    R = np.empty((nj, nm))
    path_eval(table, q, L, R, np.empty(nj * (int(table.max_degree[0]) + 1)))
    L_ref, R_ref = _sympy_oracle(terms, nj, nm, q)
    np.testing.assert_allclose(L, L_ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(R, R_ref, rtol=1e-12, atol=1e-15)


def test_constant_path_is_the_papers_14_15():
    m = nmsim.load_model("rengifo2010")
    rng = np.random.default_rng(1)
    R_paper = np.array([[0.025, -0.025, 0.0, 0.0, 0.02, -0.02],
                        [0.0, 0.0, 0.025, -0.025, 0.03, -0.03]])
    lmt_rest = np.array([0.13, 0.13, 0.13, 0.13, 0.21, 0.21])
    q_rest = np.array([-np.pi / 4, np.pi / 4])
    for _ in range(20):
        q = rng.uniform(-2.0, 2.0, 2)
        np.testing.assert_allclose(m.musculotendon_lengths(q), lmt_rest - R_paper.T @ (q - q_rest),
                                   rtol=1e-14, atol=1e-15)
        np.testing.assert_array_equal(m.moment_arms(q), R_paper)
    assert m.constant_paths


def test_arm3_paths_depend_on_posture_and_obey_virtual_work():
    """For arm3 (polynomial paths) R changes with q, and R = -d lmt/dq holds
    against central differences (virtual work: tau . dq = -F . dlmt)."""
    m = nmsim.load_model("arm3")
    assert not m.constant_paths
    rng = np.random.default_rng(2)
    lo, hi = m.q_range[:, 0], m.q_range[:, 1]
    for _ in range(10):
        q = rng.uniform(lo, hi)
        R = m.moment_arms(q)
        h = 1e-6
        for j in range(m.n_joints):
            dq = np.zeros(m.n_joints)
            dq[j] = h
            fd = -(m.musculotendon_lengths(q + dq) - m.musculotendon_lengths(q - dq)) / (2 * h)
            np.testing.assert_allclose(R[j], fd, atol=1e-9)
    qa, qb = rng.uniform(lo, hi), rng.uniform(lo, hi)
    assert np.abs(m.moment_arms(qa) - m.moment_arms(qb)).max() > 1e-4


def test_vectorized_forms_match_single_postures():
    m = nmsim.load_model("arm3")
    q = np.random.default_rng(3).uniform(m.q_range[:, 0], m.q_range[:, 1], (4, 5, m.n_joints))
    L = musculotendon_lengths(m, q)
    R = moment_arms(m, q)
    assert L.shape == (4, 5, m.n_muscles) and R.shape == (4, 5, m.n_joints, m.n_muscles)
    np.testing.assert_array_equal(L[2, 3], m.musculotendon_lengths(q[2, 3]))
    np.testing.assert_array_equal(R[1, 4], m.moment_arms(q[1, 4]))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3))
def test_torque_is_the_transpose_of_the_length_change(qlist):
    """tau = R(q) F: the power R F . qd equals -F . d lmt/dt for any forces.

    d lmt/dt comes from lengths only: along ``q + s qd`` each lmt is a
    polynomial in s of degree at most the paths' total degree, so a fit of that
    degree through Chebyshev samples gives its slope at s = 0 to roundoff (a
    central difference could not: its rounding error, ~eps lmt/h, is ~1e-6 of
    the power at h = 1e-6)."""
    m = nmsim.load_model("arm3")
    q = np.array(qlist)
    qd = np.array([0.3, -0.7, 1.1])
    F = np.linspace(10.0, 80.0, m.n_muscles)
    deg = max(int(np.asarray(mu.path.exponents).sum(axis=1).max()) for mu in m.muscles)   # total degree
    x = np.cos(np.pi * (np.arange(2 * deg + 1) + 0.5) / (2 * deg + 1))      # Chebyshev nodes in [-1, 1]
    scale = 0.1                                                            # s = scale x
    L = np.array([m.musculotendon_lengths(q + scale * xi * qd) for xi in x])
    dlmt = np.array([np.polynomial.chebyshev.Chebyshev.fit(x, L[:, i], deg, domain=[-1, 1]).deriv()(0.0)
                     for i in range(m.n_muscles)]) / scale
    assert float(m.moment_arms(q) @ F @ qd) == pytest.approx(float(-F @ dlmt), rel=1e-9, abs=1e-11)


def _dense_eval(table, q):
    """path_eval's sums over every joint of every term (its form before the sparse
    exponents), in plain Python: the products in the same order."""
    nj, nm = q.shape[0], int(table.muscle.max()) + 1
    L, R = np.zeros(nm), np.zeros((nj, nm))
    for t in range(table.coef.shape[0]):
        i, c = table.muscle[t], table.coef[t]
        val = c
        for j in range(nj):
            if table.exps[t, j] > 0:
                val *= _power(q[j], table.exps[t, j])
        L[i] += val
        for j in range(nj):
            e = table.exps[t, j]
            if e > 0:
                d = c * e * _power(q[j], e - 1)
                for k in range(nj):
                    if k != j and table.exps[t, k] > 0:
                        d *= _power(q[k], table.exps[t, k])
                R[j, i] -= d
    return L, R


def _power(x, e):
    p = 1.0
    for _ in range(int(e)):   # path_eval's table of powers: repeated products
        p *= x
    return p


@pytest.mark.parametrize("seed", range(4))
def test_sparse_exponents_give_the_dense_sums_bit_for_bit(seed):
    """The sparse exponent lists (the coordinates a term has, 1-4 of gait10dof18musc's
    10) change the cost of path_eval, not one bit of lmt or R."""
    rng = np.random.default_rng(100 + seed)
    nj, nm = 10, 5
    terms = [(i, 0.01, {}) for i in range(nm)] + _random_table(rng, nj, nm, 60, 4)
    table = build_path_table(nj, terms)
    assert table.nz_joint.shape[1] == table.nz_count.max() <= nj
    q = rng.uniform(-1.5, 1.5, nj)
    L, R = np.empty(nm), np.empty((nj, nm))
    path_eval(table, q, L, R, np.empty(nj * (int(table.max_degree[0]) + 1)))
    L_ref, R_ref = _dense_eval(table, q)
    assert np.array_equal(L, L_ref) and np.array_equal(R, R_ref)
