"""The three defects found by a new-user run and a line-by-line review (issue 8),
each pinned by a test that failed before its fix.

1. A custom criterion was silently replaced by (27) on the compiled backend.
2. The backward-Euler fiber Newton accepted steps landing exactly on a bracket
   end; where (8) is flat it jumped between the ends and stopped at its
   iteration cap (about 1,650 of 5,001 ticks of a criterion-(20) run).
3. fl(lbar) is exactly 0 for lbar >~ 4.5; the reference path divided by it and a
   model with ``lmt_rest = 6 lo + ls`` "completed" with NaN activations.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

import nmsim
from nmsim.simulation import status as st


@pytest.fixture(scope="module")
def model():
    return nmsim.load_model("rengifo2010")


# ---------------------------------------------------------------- 2. fiber solve
def _fiber_solve():
    from nmsim.simulation.integrators import fiber_backward_euler
    return fiber_backward_euler


def _params(model, i):
    from nmsim.simulation.data import pack_model
    return pack_model(model).mus[i]


def _residual(model, i, L0, a, lmt, h):
    from nmsim.muscle.families.rengifo2010 import fiber_velocity
    p = _params(model, i)

    def g(L):
        return L - L0 - h * fiber_velocity(L, a, lmt, p)[0]
    return g


CASES = [
    # (muscle, lbar0, activation, lmt offset from rest (m), h): flat and steep regions of (8)
    (2, 1.0, 1e-6, 0.0, 2e-4),       # a at a_min: fv* far above fv_max, (8) flat at v_max
    (2, 1.0, 1e-6, -0.02, 2e-4),     # slack tendon: fv* < fv_min, (8) flat at v_min
    (2, 1.0, 0.01, 0.0002, 2e-4),    # low activation: steep (eigenvalue ~ -7e3 1/s)
    (0, 0.8, 0.3, 0.001, 2e-4),      # moderate
    (4, 1.2, 0.02, 0.0005, 1e-3),    # steep, larger step
    (4, 1.2, 0.002, 0.00005, 2e-4),  # near the flat/steep boundary
]


@pytest.mark.parametrize("i,L0,a,dlmt,h", CASES)
def test_fiber_solve_matches_brentq(model, i, L0, a, dlmt, h):
    """The root of ``L - L0 - h gcd(L, a, lmt) = 0`` in ``L0 + h [v_min, v_max]``
    (which always holds it) equals scipy's brentq to 1e-12, without the cap."""
    lo, ls = model.lo[i], model.ls[i]
    lmt = L0 * lo + ls + dlmt
    g = _residual(model, i, L0, a, lmt, h)
    lo_b, hi_b = L0 + h * -1.0, L0 + h * 0.3662040962227033
    # widened by 1e-9: on a flat branch of (8) the root is a bracket end itself
    ref = brentq(g, lo_b - 1e-9, hi_b + 1e-9, xtol=1e-15, rtol=1e-15, maxiter=500)
    from nmsim.muscle.families.dispatch import RENGIFO2010
    L, capped = _fiber_solve()(RENGIFO2010, L0, a, lmt, h, _params(model, i), math.nan)
    assert not capped
    assert abs(L - ref) <= 1e-12 * abs(ref)


@pytest.mark.parametrize("i,L0,a,dlmt,h", CASES)
@pytest.mark.parametrize("offset", [-1e-9, -1e-10, 1e-10, 1e-9])
def test_fiber_solve_from_a_close_guess_lands_on_the_root(model, i, L0, a, dlmt, h, offset):
    """A warm start close to the root (the kernel's linear velocity predictor
    gives ~1e-11 on the paper runs) may end after one Newton step, on the
    quadratic-convergence estimate of its landing point's error
    (FIBER_CURVATURE_S, FIBER_LANDING_RTOL); the landing point is then at
    brentq's root to 1e-14 relative, where the guess was 1e-9 off. In the stiff
    cases (tiny a, near a kink of (8)) the estimate sends the solve on."""
    from nmsim.muscle.families.dispatch import RENGIFO2010

    lo, ls = model.lo[i], model.ls[i]
    lmt = L0 * lo + ls + dlmt
    g = _residual(model, i, L0, a, lmt, h)
    ref = brentq(g, L0 - h - 1e-9, L0 + 0.3662040962227033 * h + 1e-9, xtol=1e-15, rtol=1e-15, maxiter=500)
    guess = (ref * (1.0 + offset) - L0) / h
    L, capped = _fiber_solve()(RENGIFO2010, L0, a, lmt, h, _params(model, i), guess)
    assert not capped
    assert abs(L - ref) <= 1e-14 * abs(ref)


def test_no_paper_run_hits_the_fiber_cap(model):
    """No tick of the paper's runs (every criterion, tm = 3 s, 5 s) sets the
    fiber-cap flag; before the fix criterion (20) set it on ~1,650 ticks."""
    for crit in (20, 21, 25, 27):
        ds = nmsim.simulate(model, criterion=crit, duration=5.0)
        capped = int(((ds.step_flags.values & st.FLAG_FIBER_NEWTON) != 0).sum())
        assert capped == 0, (crit, capped)


# ---------------------------------------------------------------- 3. NaN as success
def test_long_fiber_model_never_reports_nan_as_success(model):
    """``lmt_rest = 6 lo + ls`` passes validation; fl(6) == 0 exactly. No step
    may divide by it (the initial state, which the old reference path shared,
    included): the run never raises, no value is NaN, and every tick says the
    fibers are outside the curves' valid range."""
    from nmsim.models.loader import model_from_dict, model_to_dict
    from nmsim.simulation.initial import initial_state
    from nmsim.simulation.settings import make_settings

    d = model_to_dict(model)
    for mus in d["muscles"]:
        mus["path"]["lmt_rest"] = 6.0 * mus["lo"] + mus["ls"]
    long = model_from_dict(d, origin="long-fibers")
    q, a, lbar, _, _ = initial_state(long, make_settings(2, criterion=27, duration=0.02))
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(lbar))
    ds = nmsim.simulate(long, criterion=27, duration=0.02)
    for v in ("activation", "force", "force_des", "excitation", "q", "fiber_length_norm"):
        assert not np.isnan(ds[v].values).any(), v
    assert np.all(ds.step_flags.values & st.FLAG_FIBER_RANGE)


# ---------------------------------------------------------------- 1. custom criterion
def test_custom_criterion_runs_identically_on_every_backend(model):
    """A user-defined criterion is what runs, on both integrators' paths: a
    user copy of (27) gives (27) bit for bit; a different one (weights 1 + 10
    fbar_max, no envelope bounds) differs from every built-in and keeps its name."""
    from nmsim.control.force_sharing import criteria as cr

    @cr.criterion_terms
    def my27(params, state, w, c, lb, ub):
        for i in range(w.shape[0]):
            w[i] = 1.0 / max(state[i, cr.FBAR_MAX] - state[i, cr.FBAR_MIN], 1e-12)
            c[i] = 0.5 * (state[i, cr.FBAR_MIN] + state[i, cr.FBAR_MAX])
            lb[i] = state[i, cr.FBAR_MIN]
            ub[i] = state[i, cr.FBAR_MAX]

    @cr.criterion_terms
    def heavy(params, state, w, c, lb, ub):
        for i in range(w.shape[0]):
            w[i] = 1.0 + params[0] * state[i, cr.FBAR_MAX]
            c[i] = 0.0
            lb[i] = 0.0
            ub[i] = np.inf

    for integrator, dur in (("split", 0.2), ("radau", 0.01)):
        mine = nmsim.simulate(model, criterion=cr.UserCriterion("my27", my27), duration=dur, integrator=integrator)
        c27 = nmsim.simulate(model, criterion=27, duration=dur, integrator=integrator)
        np.testing.assert_array_equal(mine.force_des.values, c27.force_des.values)
        assert mine.attrs["criterion_name"] == "my27"
    hv = nmsim.simulate(model, criterion=cr.UserCriterion("heavy", heavy, params=(10.0,)), duration=0.2)
    assert hv.attrs["criterion_name"] == "heavy"
    for other in (20, 21, 25, 27):
        ref = nmsim.simulate(model, criterion=other, duration=0.2)
        assert np.abs(hv.force_des.values[1:] - ref.force_des.values[1:]).max() > 1.0, other
