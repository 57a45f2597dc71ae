"""Criteria as data plus one compiled terms function, honoured by every path.

Oracle for activation-squared: daqp solving min sum a^2 directly in the
activations (a different parametrization from nmsim's normalized forces).
"""

from __future__ import annotations

import numpy as np
import pytest

import nmsim
from nmsim.control.force_sharing import criteria as cr
from nmsim.control.force_sharing.qp import QP_OPTIMAL, solve_qp


def _state(rng, n):
    s = np.zeros((n, cr.N_STATE))
    s[:, cr.FO] = rng.uniform(300.0, 2000.0, n)
    s[:, cr.FBAR_PASSIVE] = rng.uniform(0.0, 0.3, n)
    s[:, cr.FBAR_ACTIVE] = rng.uniform(0.05, 1.6, n)
    s[:, cr.FBAR_MIN] = s[:, cr.FBAR_PASSIVE] + 1e-6 * s[:, cr.FBAR_ACTIVE]
    s[:, cr.FBAR_MAX] = s[:, cr.FBAR_PASSIVE] + s[:, cr.FBAR_ACTIVE]
    s[:, cr.ACTIVATION] = rng.uniform(0.0, 1.0, n)
    s[:, cr.LBAR] = rng.uniform(0.7, 1.3, n)
    s[:, cr.VBAR] = rng.uniform(-0.5, 0.3, n)
    return s


@pytest.mark.parametrize("seed", range(8))
def test_activation_squared_matches_daqp_in_activations(seed):
    daqp = pytest.importorskip("daqp")

    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(4, 10)), int(rng.integers(1, 4))
    s = _state(rng, n)
    R = rng.normal(0.0, 0.03, (m, n))
    fo, fp, act = s[:, cr.FO], s[:, cr.FBAR_PASSIVE], s[:, cr.FBAR_ACTIVE]
    a_true = rng.uniform(0.05, 0.6, n)
    tau = R @ (fo * (fp + a_true * act))
    # nmsim: the criterion's terms in x = f/fo
    w, c, lb, ub = cr.ActivationSquared().qp_terms(s)
    res = solve_qp(w, c, lb, ub, R * fo, tau)
    assert res.status == QP_OPTIMAL
    a_nmsim = (res.x - fp) / act
    # daqp: min 1/2 a^T (2 I) a  s.t.  (R diag(fo act)) a = tau - R (fo fp), a_min <= a <= 1
    H = 2.0 * np.eye(n)
    f = np.zeros(n)
    Aeq = R * (fo * act)
    beq = tau - R @ (fo * fp)
    bupper = np.concatenate([np.ones(n), beq])
    blower = np.concatenate([np.full(n, 1e-6), beq])
    sense = np.zeros(n + m, dtype=np.int32)
    sense[n:] = 5   # equality rows
    x, fval, exitflag, info = daqp.solve(H, f, np.ascontiguousarray(Aeq), bupper, blower, sense,
                                         primal_tol=1e-13, dual_tol=1e-14, zero_tol=1e-15, pivot_tol=1e-12)
    assert exitflag == 1
    np.testing.assert_allclose(a_nmsim, x, rtol=1e-7, atol=1e-9)


def test_builtin_terms_are_the_papers():
    rng = np.random.default_rng(0)
    s = _state(rng, 6)
    lo, hi = s[:, cr.FBAR_MIN], s[:, cr.FBAR_MAX]
    w, c, lb, ub = cr.get_criterion(21, alpha=0.25).qp_terms(s)
    assert np.all(w == 1) and np.all(c == 0.25) and np.all(lb == 0) and np.all(np.isinf(ub))
    w, c, lb, ub = cr.get_criterion(20).qp_terms(s)
    assert np.all(w == 1) and np.all(c == 0) and np.all(lb == 0) and np.all(np.isinf(ub))
    w, c, lb, ub = cr.get_criterion(25).qp_terms(s)
    np.testing.assert_array_equal(c, 0.5 * (lo + hi))
    assert np.all(w == 1) and np.array_equal(lb, lo) and np.array_equal(ub, hi)
    w, c, lb, ub = cr.get_criterion(27).qp_terms(s)
    np.testing.assert_allclose(w, 1.0 / (hi - lo), rtol=1e-15)


def test_criteria_are_listed_with_one_line_each():
    rows = cr.list_criteria()
    assert [k for k, _ in rows] == list(cr.CRITERIA)
    assert all(summary and "\n" not in summary for _, summary in rows)


def test_a_python_function_is_refused_not_replaced():
    def not_compiled(params, state, w, c, lb, ub):
        pass

    with pytest.raises(cr.CriterionError, match="criterion_terms"):
        cr.UserCriterion("mine", not_compiled)
    with pytest.raises(cr.CriterionError, match="non-empty name"):
        cr.UserCriterion("  ", cr.MinSquaredForces.terms)


def test_alpha_as_a_string_is_a_type_error():
    with pytest.raises(TypeError, match="alpha must be a number"):
        cr.get_criterion(21, alpha="0.3")


@pytest.mark.parametrize("model", ["rengifo2010", "arm3"])
def test_activation_squared_runs_on_every_model(model):
    ds = nmsim.simulate(model, criterion="activation-squared", duration=0.2)
    assert ds.attrs["run_status"] == "completed"
    assert ds.attrs["criterion_name"] == "activation-squared"
    assert float(ds.activation.max()) <= 1.0
