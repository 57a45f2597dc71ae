"""Muscle model of Rengifo et al. (2010), Section 2: curves (4)-(5), the inverse
(8), tendon (2), activation (1), contraction dynamics (9)-(10), the
equilibrium (7) and the envelope (12)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from nmsim.muscle import activation, contraction
from nmsim.muscle.curves import (
    A_MIN, FV_MAX, FV_MIN, V_MAX, V_MIN, dfl_dlbar, dfp_dlbar, dgcd_dfv, fl, fp, fv, gcd,
)
from nmsim.muscle.envelope import force_envelope


def central_difference(f, x, h):
    return (f(x + h) - f(x - h)) / (2.0 * h)


# --------------------------------------------------------------------------- constants

def test_constants_are_the_papers():
    assert V_MIN == -1.0
    assert FV_MAX == 1.8
    assert FV_MIN == pytest.approx(2.0 / (1.0 + math.exp(6.0)), abs=1e-15)
    assert FV_MIN == pytest.approx(0.0049452, abs=1e-7)
    assert V_MAX == pytest.approx(-math.log(2.0 / 1.8 - 1.0) / 6.0, abs=1e-15)
    assert V_MAX == pytest.approx(0.366204, abs=1e-6)
    assert A_MIN == 1e-6


# --------------------------------------------------------------------------- fv (5)

def test_fv_reference_values():
    assert float(fv(0.0)) == pytest.approx(1.0, abs=1e-15)
    assert abs(float(fv(V_MAX)) - 1.8) < 1e-12
    assert abs(float(fv(V_MIN)) - FV_MIN) < 1e-15
    # the middle branch is 2 / (1 + exp(-6 v))
    for v in (-0.7, -0.2, 0.1, 0.3):
        assert float(fv(v)) == pytest.approx(2.0 / (1.0 + math.exp(-6.0 * v)), rel=1e-14)


def test_fv_saturates_beyond_both_ends():
    below = np.array([-1e6, -10.0, -2.0, V_MIN - 1e-9])
    above = np.array([V_MAX + 1e-9, 0.5, 1.0, 10.0, 1e6])
    # fv clips vbar then evaluates the sigmoid, so the plateaus are the branch values
    # at the breakpoints, equal to FV_MIN / FV_MAX within rounding (1 ulp measured)
    np.testing.assert_allclose(fv(below), FV_MIN, rtol=0, atol=1e-15)
    np.testing.assert_allclose(fv(above), FV_MAX, rtol=0, atol=1e-15)
    assert np.ptp(fv(below)) == 0.0 and np.ptp(fv(above)) == 0.0     # flat plateaus


@pytest.mark.parametrize("v_break", [V_MIN, V_MAX])
def test_fv_continuous_at_breakpoints(v_break):
    for eps in (1e-6, 1e-9):
        jump = abs(float(fv(v_break + eps)) - float(fv(v_break - eps)))
        # slope of the middle branch is at most 3 (at v = 0): a jump would be O(1)
        assert jump <= 3.0 * eps + 1e-15


# --------------------------------------------------------------------------- fl (4), fp

def test_fl_peaks_at_one():
    lbar = np.linspace(0.25, 1.75, 1_500_001)          # spacing 1e-6
    values = fl(lbar)
    i = int(np.argmax(values))
    assert abs(lbar[i] - 1.0) < 1e-6
    assert float(fl(1.0)) == pytest.approx(0.98367, abs=5e-6)
    assert float(values.max()) == pytest.approx(float(fl(1.0)), abs=1e-12)
    # symmetric about 1: fl(1 + x) = fl(1 - x)
    x = np.linspace(0.0, 0.75, 101)
    np.testing.assert_allclose(fl(1.0 + x), fl(1.0 - x), rtol=0, atol=1e-14)


def test_fl_formula():
    lbar = np.linspace(0.0, 2.0, 41)
    expected = (1.0 / (1.0 + np.exp(-12.0 * (lbar - 0.6)))
                + 1.0 / (1.0 + np.exp(12.0 * (lbar - 1.4))) - 1.0)
    np.testing.assert_allclose(fl(lbar), expected, rtol=0, atol=1e-15)


@pytest.mark.filterwarnings("ignore:divide by zero:RuntimeWarning", "ignore:overflow:RuntimeWarning")
@pytest.mark.parametrize("lbar", [-1e300, -1e3, -61.0, 61.0, 1e3, 1e300, math.inf, -math.inf])
def test_curves_keep_their_limits_where_the_exp_overflows(lbar):
    """fl, fp and their slopes share one exp, exp(12 (L - 1.4)), which is 0 or
    inf for |L| >~ 60: the curves are still their limits there, never NaN."""
    vals = [float(f(lbar)) for f in (fl, fp, dfl_dlbar, dfp_dlbar)]
    assert vals == [0.0, 2.5 if lbar > 0 else 0.0, 0.0, 0.0]


def test_fp_reference_values():
    assert float(fp(1.425)) == pytest.approx(1.25, abs=1e-15)
    assert float(fp(1.0)) == pytest.approx(2.5 / (1.0 + math.exp(12.0 * 0.425)), rel=1e-14)
    assert float(fp(10.0)) == pytest.approx(2.5, abs=1e-12)
    assert float(fp(0.0)) < 1e-7


# --------------------------------------------------------------------------- gcd (8)

def test_gcd_inverts_fv_on_middle_branch():
    v = np.linspace(V_MIN, V_MAX, 20_001)
    np.testing.assert_allclose(gcd(fv(v)), v, rtol=0, atol=1e-12)
    # and the other way round on [FV_MIN, FV_MAX]
    f = np.linspace(FV_MIN, FV_MAX, 20_001)
    np.testing.assert_allclose(fv(gcd(f)), f, rtol=1e-12, atol=1e-15)


def test_gcd_breakpoints():
    assert abs(float(gcd(FV_MIN)) - V_MIN) < 1e-12
    assert abs(float(gcd(FV_MAX)) - V_MAX) < 1e-12
    assert float(gcd(1.0)) == 0.0


def test_gcd_saturation():
    for f in (-np.inf, -100.0, -1.0, -1e-12, 0.0, 1e-12, FV_MIN / 2, FV_MIN * (1 - 1e-9)):
        assert float(gcd(f)) == pytest.approx(V_MIN, abs=1e-12), f
    for f in (FV_MAX * (1 + 1e-9), 1.9, 2.0, 5.0, np.inf):
        assert float(gcd(f)) == pytest.approx(V_MAX, abs=1e-12), f
    assert np.all(np.isfinite(gcd(np.array([-1.0, 0.0, 2.0, 3.0]))))


# --------------------------------------------------------------------------- derivatives

def test_dfl_dlbar_matches_finite_differences():
    lbar = np.linspace(0.25, 1.75, 301)
    np.testing.assert_allclose(dfl_dlbar(lbar), central_difference(fl, lbar, 1e-6),
                               rtol=0, atol=1e-7)
    assert abs(float(dfl_dlbar(1.0))) < 1e-14   # the peak


def test_dfp_dlbar_matches_finite_differences():
    lbar = np.linspace(0.25, 1.75, 301)
    np.testing.assert_allclose(dfp_dlbar(lbar), central_difference(fp, lbar, 1e-6),
                               rtol=0, atol=1e-7)
    assert float(dfp_dlbar(1.425)) == pytest.approx(2.5 * 12.0 / 4.0, rel=1e-14)


def test_dgcd_dfv_matches_finite_differences():
    f = np.linspace(FV_MIN * 1.5, FV_MAX * 0.999, 400)
    np.testing.assert_allclose(dgcd_dfv(f), central_difference(gcd, f, 1e-7),
                               rtol=1e-6, atol=0)
    # reciprocal of fv' on the middle branch
    v = np.linspace(-0.9, 0.35, 50)
    np.testing.assert_allclose(dgcd_dfv(fv(v)) * central_difference(fv, v, 1e-7), 1.0,
                               rtol=1e-6)
    # zero on the saturated branches
    np.testing.assert_array_equal(dgcd_dfv(np.array([-1.0, 0.0, FV_MIN / 2, 1.9, 3.0])), 0.0)


def _states_on_middle_branch(rng, n, fo, lo, ls, Kt):
    """(lbar, a, lmt) with the tendon taut and fv* of (9) well inside (FV_MIN, FV_MAX)."""
    lbar = rng.uniform(0.7, 1.3, n)
    a = rng.uniform(0.2, 1.0, n)
    fstar = rng.uniform(0.2, 1.7, n)
    ft = fp(lbar) + a * fl(lbar) * fstar                # normalized tendon force
    lmt = lbar * lo + ls * (1.0 + ft / Kt)
    return lbar, a, lmt, fstar


def test_fiber_velocity_dlbar_matches_finite_differences():
    fo, lo, ls, Kt = 900.0, 0.11, 0.02, 37.5
    rng = np.random.default_rng(0)
    lbar, a, lmt, fstar = _states_on_middle_branch(rng, 200, fo, lo, ls, Kt)
    np.testing.assert_allclose(contraction.fv_star(lbar, a, lmt, fo, lo, ls, Kt), fstar,
                               rtol=1e-10)

    def vel(x):
        return contraction.fiber_velocity(x, a, lmt, fo, lo, ls, Kt)

    analytic = contraction.fiber_velocity_dlbar(lbar, a, lmt, fo, lo, ls, Kt)
    fd = central_difference(vel, lbar, 1e-7)
    np.testing.assert_allclose(analytic, fd, rtol=1e-5, atol=1e-6)
    # the stiff eigenvalue is negative, about -(Kt lo/ls)/(3 a fl) near fv* = 1 (spec 1)
    assert np.all(analytic < 0)
    near1 = np.abs(fstar - 1.0) < 0.05
    approx = -(Kt * lo / ls) / (3.0 * a * fl(lbar))
    np.testing.assert_allclose(analytic[near1], approx[near1], rtol=0.25)


def test_fiber_velocity_dlbar_zero_when_saturated():
    fo, lo, ls, Kt = 900.0, 0.11, 0.02, 37.5
    # slack tendon: fv* = -fp/(a fl) < 0, gcd saturates at V_MIN
    lbar, a = np.array([0.9, 1.0, 1.1]), np.array([0.5, 0.5, 0.5])
    lmt = lbar * lo + 0.5 * ls
    assert np.all(contraction.fiber_velocity(lbar, a, lmt, fo, lo, ls, Kt) == V_MIN)
    np.testing.assert_array_equal(contraction.fiber_velocity_dlbar(lbar, a, lmt, fo, lo, ls, Kt), 0.0)
    # overloaded: fv* > FV_MAX, gcd saturates at V_MAX
    lmt = lbar * lo + ls * (1.0 + 0.09)                 # ft/fo = 3.375
    assert np.all(contraction.fiber_velocity(lbar, a, lmt, fo, lo, ls, Kt) == pytest.approx(V_MAX))
    np.testing.assert_array_equal(contraction.fiber_velocity_dlbar(lbar, a, lmt, fo, lo, ls, Kt), 0.0)


# --------------------------------------------------------------------------- envelope (12)

def _grid(n=61):
    return np.meshgrid(np.linspace(0.5, 1.5, n), np.linspace(-1.0, 0.5, n))


def test_envelope_ordered_everywhere():
    L, V = _grid()
    ft_min, ft_max = force_envelope(L, V)
    assert np.all(ft_min <= ft_max)
    assert np.all(ft_min >= 0.0)
    np.testing.assert_allclose(ft_min, fp(L) + A_MIN * fl(L) * fv(V), rtol=1e-15)
    np.testing.assert_allclose(ft_max, fp(L) + fl(L) * fv(V), rtol=1e-15)
    # the paper's figures: the minimum reaches ~2, the maximum ~2.5 (with fv plateau 1.8)
    assert 1.7 < ft_min.max() < 2.0
    assert 2.0 < ft_max.max() < 2.5


def test_envelope_reference_values():
    lo_, hi = force_envelope(1.5, 0.5)
    assert float(lo_) == pytest.approx(1.78, abs=0.01)
    assert float(hi) == pytest.approx(2.19, abs=0.01)
    _, hi1 = force_envelope(1.0, 0.5)
    assert float(hi1) == pytest.approx(1.79, abs=0.01)
    # in newtons: scales with fo
    lo_n, hi_n = force_envelope(1.5, 0.5, fo=900.0)
    assert float(lo_n) == pytest.approx(900.0 * float(lo_), rel=1e-14)
    assert float(hi_n) == pytest.approx(900.0 * float(hi), rel=1e-14)


def test_envelope_at_activation_is_between_and_increasing():
    L, V = _grid(31)
    ft_min, ft_max = force_envelope(L, V)
    previous = None
    for a in (A_MIN, 1e-3, 0.1, 0.3, 0.5, 0.9, 1.0):
        f_a, f_a2 = force_envelope(L, V, a_min=a, a_max=a)
        np.testing.assert_array_equal(f_a, f_a2)
        assert np.all(f_a >= ft_min - 1e-15)
        assert np.all(f_a <= ft_max + 1e-15)
        if previous is not None:
            assert np.all(f_a > previous)       # fl fv > 0 on this grid: strictly
        previous = f_a


# --------------------------------------------------------------------------- tendon (2)

def test_tendon_force_zero_below_slack_and_linear_above():
    fo, ls, Kt = 900.0, 0.02, 37.5
    below = np.linspace(0.0, ls, 50)
    np.testing.assert_array_equal(contraction.tendon_force(below, fo, ls, Kt), 0.0)
    lt = np.linspace(ls, 1.1 * ls, 51)
    ft = contraction.tendon_force(lt, fo, ls, Kt)
    np.testing.assert_allclose(ft, Kt * (lt - ls) / ls * fo, rtol=1e-13, atol=1e-9)
    np.testing.assert_allclose(np.diff(ft, 2), 0.0, atol=1e-8)      # linear
    assert float(contraction.tendon_force(1.1 * ls, fo, ls, Kt)) == pytest.approx(0.1 * Kt * fo)
    assert float(contraction.tendon_force(0.021, 900.0, 0.02, 37.5)) == pytest.approx(1687.5)


def test_output_force_is_tendon_force_of_remaining_length():
    fo, lo, ls, Kt = 600.0, 0.17, 0.04, 37.5
    lbar, lmt = 1.05, 0.22
    lt = lmt - lbar * lo
    assert float(contraction.tendon_length(lmt, lbar, lo)) == pytest.approx(lt, abs=1e-15)
    assert float(contraction.output_force(lbar, lmt, fo, lo, ls, Kt)) == pytest.approx(
        Kt * (lt - ls) / ls * fo, rel=1e-12)


# --------------------------------------------------------------------------- activation (1)

TAU_A, TAU_D = 0.04, 0.07


def test_activation_rate_signs_and_time_constants():
    assert float(activation.activation_rate(0.8, 0.3, TAU_A, TAU_D)) == pytest.approx(0.5 / TAU_A)
    assert float(activation.activation_rate(0.3, 0.8, TAU_A, TAU_D)) == pytest.approx(-0.5 / TAU_D)
    assert float(activation.activation_rate(0.4, 0.4, TAU_A, TAU_D)) == 0.0
    rng = np.random.default_rng(1)
    u, a = rng.uniform(A_MIN, 1.0, 500), rng.uniform(A_MIN, 1.0, 500)
    rate = activation.activation_rate(u, a, TAU_A, TAU_D)
    assert np.all(np.sign(rate) == np.sign(u - a))
    np.testing.assert_allclose(rate, np.where(u >= a, (u - a) / TAU_A, (u - a) / TAU_D))


def _integrate_activation(u, a0, dt, n=4000):
    """Classical RK4 on (1) with u held constant."""
    a, h = a0, dt / n
    for _ in range(n):
        k1 = activation.activation_rate(u, a, TAU_A, TAU_D)
        k2 = activation.activation_rate(u, a + 0.5 * h * k1, TAU_A, TAU_D)
        k3 = activation.activation_rate(u, a + 0.5 * h * k2, TAU_A, TAU_D)
        k4 = activation.activation_rate(u, a + h * k3, TAU_A, TAU_D)
        a = a + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return a


@pytest.mark.parametrize("u, a0, dt", [(0.9, 0.1, 0.02), (0.1, 0.9, 0.02), (1.0, A_MIN, 0.1),
                                       (A_MIN, 1.0, 0.2), (0.5, 0.5, 0.01), (0.6, 0.59, 0.5)])
def test_activation_step_matches_fine_integration(u, a0, dt):
    exact = float(activation.activation_step(u, a0, dt, TAU_A, TAU_D))
    assert exact == pytest.approx(float(_integrate_activation(u, a0, dt)), abs=1e-10)
    # and the closed form with the right time constant
    tau = TAU_A if u >= a0 else TAU_D
    assert exact == pytest.approx(u + (a0 - u) * math.exp(-dt / tau), abs=1e-15)


def test_excitation_for_activation_inverts_step():
    rng = np.random.default_rng(2)
    a0 = rng.uniform(0.05, 0.95, 1000)
    dt = 0.005
    # reachable targets: those produced by some admissible u
    u_true = rng.uniform(A_MIN, 1.0, 1000)
    a_target = activation.activation_step(u_true, a0, dt, TAU_A, TAU_D)
    u = activation.excitation_for_activation(a_target, a0, dt, TAU_A, TAU_D)
    np.testing.assert_allclose(u, u_true, rtol=0, atol=1e-12)
    np.testing.assert_allclose(activation.activation_step(u, a0, dt, TAU_A, TAU_D), a_target,
                               rtol=0, atol=1e-12)
    # unreachable targets: clipped to the bounds of u, the step falls short
    u_hi = activation.excitation_for_activation(1.0, 0.1, dt, TAU_A, TAU_D)
    assert float(u_hi) == 1.0
    assert float(activation.activation_step(u_hi, 0.1, dt, TAU_A, TAU_D)) < 1.0
    u_lo = activation.excitation_for_activation(A_MIN, 0.9, dt, TAU_A, TAU_D)
    assert float(u_lo) == A_MIN
    assert float(activation.activation_step(u_lo, 0.9, dt, TAU_A, TAU_D)) > 0.5


# --------------------------------------------------------------------------- equilibrium (7)

def _builtin_model():
    from nmsim import load_model
    return load_model("rengifo2010")


@pytest.mark.parametrize("i", [0, 2, 4])
def test_equilibrium_identity_along_trajectory(i):
    m = _builtin_model()
    fo, lo, ls, Kt = (float(x[i]) for x in (m.fo, m.lo, m.ls, m.Kt))
    lmt0 = float(m.lmt_rest[i])
    amp, w = 0.004, 2.0 * np.pi * 1.0                   # m, rad/s

    def lmt(t):
        return lmt0 + amp * np.sin(w * t)

    def act(t):                                          # in [0.2, 0.9]
        return 0.55 + 0.35 * np.sin(2.0 * np.pi * 0.7 * t + 0.3)

    def rhs(t, y):
        return np.atleast_1d(contraction.fiber_velocity(y, act(t), lmt(t), fo, lo, ls, Kt))

    # start in equilibrium (7) with vbar = 0
    lbar0 = brentq(lambda x: float(contraction.equilibrium_residual(x, 0.0, act(0.0), lmt(0.0),
                                                                    fo, lo, ls, Kt)),
                   0.5, (lmt(0.0) - ls) / lo)
    sol = solve_ivp(rhs, (0.0, 2.0), [lbar0], method="Radau", rtol=1e-10, atol=1e-12,
                    dense_output=True, t_eval=np.linspace(0.0, 2.0, 401))
    assert sol.success
    t, lbar = sol.t, sol.y[0]
    a, l_mt = act(t), lmt(t)
    vbar = contraction.fiber_velocity(lbar, a, l_mt, fo, lo, ls, Kt)
    middle = (vbar > V_MIN) & (vbar < V_MAX)
    assert middle.sum() > 300                            # the test must exercise the branch
    res = contraction.equilibrium_residual(lbar, vbar, a, l_mt, fo, lo, ls, Kt) / fo
    assert np.max(np.abs(res[middle])) < 1e-9
    # the tendon is taut and carries the fiber's force
    assert np.all(contraction.tendon_length(l_mt, lbar, lo) > ls)
    # the integrated state follows vbar: d(lbar)/dt from the dense output agrees
    h = 1e-5
    tt = t[5:-5]
    vd = (sol.sol(tt + h)[0] - sol.sol(tt - h)[0]) / (2 * h)
    np.testing.assert_allclose(vd, vbar[5:-5], rtol=0, atol=1e-6)   # measured 7e-8
    # with vbar from the dense output, (7) still holds to the integration accuracy
    res_d = contraction.equilibrium_residual(lbar[5:-5], vd, a[5:-5], l_mt[5:-5],
                                             fo, lo, ls, Kt) / fo
    assert np.max(np.abs(res_d[middle[5:-5]])) < 1e-6                # measured 1e-7
    # a wrong fiber length breaks (7): the check is not vacuous
    res_bad = contraction.equilibrium_residual(lbar + 1e-4, vbar, a, l_mt, fo, lo, ls, Kt) / fo
    assert np.min(np.abs(res_bad[middle])) > 1e-3


# --------------------------------------------------------------------------- properties

finite = st.floats(min_value=-5.0, max_value=5.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=-10.0, max_value=10.0, allow_nan=False))
def test_fl_range(lbar):
    value = float(fl(lbar))
    assert -0.02 < value <= 1.0
    assert value <= float(fl(1.0)) + 1e-15


@settings(max_examples=300, deadline=None)
@given(finite, finite)
def test_fv_monotone_nondecreasing(v1, v2):
    lo_, hi = min(v1, v2), max(v1, v2)
    assert float(fv(lo_)) <= float(fv(hi))
    assert FV_MIN <= float(fv(lo_)) <= FV_MAX


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=-2.0, max_value=4.0, allow_nan=False),
       st.floats(min_value=-2.0, max_value=4.0, allow_nan=False))
def test_gcd_monotone_nondecreasing(f1, f2):
    lo_, hi = min(f1, f2), max(f1, f2)
    assert float(gcd(lo_)) <= float(gcd(hi))
    assert V_MIN - 1e-12 <= float(gcd(lo_)) <= V_MAX + 1e-12
