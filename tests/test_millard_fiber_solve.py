"""The backward-Euler fiber step of a damped Millard muscle, written directly in the fiber
length (millard2012.backward_euler_residual, no inner Newton for eq 8's velocity).

(a) The residual's slope and curvature against central differences of the residual
itself (scipy-free, any machine). (b) The root of a solve, from the kernel's cold and warm
starts, is OpenSim 4.6's own equilibrium: at the returned fiber length OpenSim's fiber
velocity is ``(L - L0)/h`` to its Newton's tolerance (damped and undamped variants of
gait10dof18musc and Tug_of_War_Millard, run live). (c) The landing-point stop returns
scipy brentq's root of the same residual to 1e-14 relative. Skips (b) and (c) without
opensim, scipy or the shared models."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import nmsim
from nmsim.muscle.families import dispatch as fam
from nmsim.muscle.families import millard2012 as mm
from nmsim.simulation.data import pack_model
from nmsim.simulation.integrators.fiber import fiber_newton
from test_millard2012 import muscles, random_state
from test_millard_family import FILES, arm26_millard, check, elastic, needs_files, osim  # noqa: F401  (fixtures)

M = fam.MILLARD2012
STEPS = (1e-4, 5e-4, 1e-3)


@pytest.fixture(scope="module")
def gait_rows():
    pk = pack_model(nmsim.load_model("gait10dof18musc"))
    return [np.ascontiguousarray(pk.mus[i]) for i in range(pk.mus.shape[0])]


def _random_point(rng, p):
    """A fiber state above the clamp, a path length whose tendon is stretched by 0-5 %, an
    activation, a step and a start ``L0`` within 0.5 vmax h of L."""
    lo, ls = p[mm.LO], p[mm.LS]
    L = float(rng.uniform(max(p[mm.LMIN] / lo * 1.01, 0.5), 1.6))
    _, _, c, at, _ = mm.geometry(L, 0.0, p)
    lmt = at + ls * (1.0 + rng.uniform(0.0, 0.05))
    h = float(rng.choice(STEPS))
    L0 = L - h * p[mm.VMAX] * rng.uniform(-0.5, 0.5)
    return L, L0, h, float(rng.uniform(0.02, 1.0)), lmt


def test_direct_residual_slopes_are_its_derivatives(gait_rows):
    """dR/dL and d2R/dL2 (which the landing stop's K is made of) against central
    differences of R and of dR/dL, at 200 random states per muscle row."""
    rng = np.random.default_rng(8)
    n = 0
    for p in gait_rows:
        assert mm.has_direct_residual(1.0, p)
        for _ in range(200):
            L, L0, h, a, lmt = _random_point(rng, p)
            R, dR, K = mm.backward_euler_residual(L, L0, h, a, lmt, p)
            d = 1e-6 * h * p[mm.VMAX]      # the scale of vn: differences of 1e-6 in it
            Rm, dRm, _ = mm.backward_euler_residual(L - d, L0, h, a, lmt, p)
            Rp, dRp, _ = mm.backward_euler_residual(L + d, L0, h, a, lmt, p)
            assert dR > 0.0
            assert (Rp - Rm) / (2 * d) == pytest.approx(dR, rel=1e-6, abs=1e-6 * abs(dR))
            ddR = 2.0 * dR * K / mm.DIRECT_CURVATURE_MARGIN      # K = margin |R''| / (2 |R'|)
            # a curve's second derivative is continuous inside its Bézier segments, not across
            # their joins or its ends: compare where the two one-sided differences agree
            left, right = (dR - dRm) / d, (dRp - dR) / d
            if abs(left - right) <= 1e-3 * max(abs(left), abs(right), 1e-3 * abs(dR)):
                assert abs((dRp - dRm) / (2 * d)) == pytest.approx(ddR, rel=1e-3, abs=1e-6 * abs(dR))
                n += 1
    assert n > 0.9 * 200 * len(gait_rows)


def test_the_direct_residual_has_the_sign_of_the_velocity_form(gait_rows):
    """R(L) and L - L0 - h v(L) (v: eq 8's root by OpenSim's Newton) have the same sign,
    so either keeps the safeguarded Newton's bracket, and vanish together."""
    rng = np.random.default_rng(9)
    for p in gait_rows:
        for _ in range(200):
            L, L0, h, a, lmt = _random_point(rng, p)
            R = mm.backward_euler_residual(L, L0, h, a, lmt, p)[0]
            v = fam.fiber_velocity(M, L, a, lmt, 0.0, p)[0]
            g = L - L0 - h * v
            if abs(g) > 1e-9 * h * p[mm.VMAX]:        # beyond eq 8's own tolerance (1e-10 fo)
                assert math.copysign(1.0, R) == math.copysign(1.0, g)


def _opensim_velocity(model, s, mu, lm):
    """OpenSim's fiber velocity (m/s) at fiber length ``lm`` (m), the rest of the state kept."""
    mu.setFiberLength(s, lm)
    model.realizeDynamics(s)
    return mu.getFiberVelocity(s)


@needs_files
def test_the_step_lands_on_opensims_equilibrium(osim, elastic):
    """At random coordinates, speeds, activations and fiber lengths (the states of
    test_millard_family), one backward-Euler step of h in STEPS from that fiber length,
    cold (the explicit predictor) and warm (a guess 1e-10 off the root, as the kernel's
    linear predictor: fiber_stats.py's median first step 3.5e-10): the returned L
    is a root of OpenSim's own equation, ``(L - L0)/h`` = OpenSim's fiber velocity at L
    to 1e-7 1/s (OpenSim's Newton stops at 1e-10 fo, about 1e-9 vmax); the solve is
    neither capped nor on a bracket end, and the warm start takes one evaluation. The
    damped variants: an undamped tendon keeps the velocity-law residual."""
    kind, model, s, rows = elastic
    if kind != "damped":
        pytest.skip("an undamped tendon's step keeps the velocity law's residual (unchanged)")
    rng = np.random.default_rng(2013)
    n = one = 0
    for _ in range(max(4, 60 // len(rows))):
        random_state(osim, model, s, rng)
        for mu in muscles(osim, model):
            p = rows[mu.getName()]
            lo, ls = p[mm.LO], p[mm.LS]
            lmt = mu.getLength(s)
            at = lmt - ls * (1.0 + rng.uniform(0.0, 0.04))
            lm = max(math.sqrt(max(at, 0.0) ** 2 + p[mm.HEIGHT] ** 2), 1.02 * p[mm.LMIN])
            a = float(rng.uniform(0.02, 1.0))
            mu.setActivation(s, a)
            L0 = lm / lo
            h = float(rng.choice(STEPS))
            try:
                _opensim_velocity(model, s, mu, lm)
            except RuntimeError:      # OpenSim's Newton fails at L0: nothing to compare
                continue
            L, capped, evals, _, _ = fiber_newton(M, L0, a, lmt, h, p, math.nan, 1e-14)
            assert not capped
            v_os = _opensim_velocity(model, s, mu, L * lo) / lo
            check("backward-Euler root: (L - L0)/h against OpenSim's velocity (1/s)", (L - L0) / h, v_os,
                  1e-7, rtol=1e-8)
            guess = ((L * (1.0 + 1e-10)) - L0) / h
            Lw, capped, evals, _, _ = fiber_newton(M, L0, a, lmt, h, p, guess, 1e-14)
            assert not capped
            assert abs(Lw - L) <= 1e-13 * L
            n += 1
            one += evals == 1
    assert n >= 40
    assert one >= 0.9 * n, (one, n)


def test_the_landing_stop_returns_brentqs_root(gait_rows):
    """From the kernel's warm start (a guess within 1e-8 of the root), the solve returns
    the root of the direct residual that scipy's brentq brackets to 1e-15: within 1e-14
    relative (FIBER_LANDING_RTOL), whether it stopped on the landing estimate or went on."""
    brentq = pytest.importorskip("scipy.optimize").brentq
    rng = np.random.default_rng(10)
    n = 0
    for p in gait_rows:
        for _ in range(60):
            L, L0, h, a, lmt = _random_point(rng, p)
            lmt_eq = lmt
            v_lo, v_hi = fam.velocity_bounds(M, a, p)

            def R(x):
                return mm.backward_euler_residual(x, L0, h, a, lmt_eq, p)[0]

            lo_b, hi_b = max(L0 + h * v_lo, 1.0001 * p[mm.LMIN] / p[mm.LO]), L0 + h * v_hi
            if not (R(lo_b) < 0.0 < R(hi_b)):
                continue
            ref = brentq(R, lo_b, hi_b, xtol=1e-15, rtol=8.9e-16, maxiter=500)
            if not ref * p[mm.LO] > 1.001 * p[mm.LMIN]:
                continue
            for off in (-1e-8, -1e-10, 1e-10, 1e-8):
                guess = (ref * (1.0 + off) - L0) / h
                out, capped, _, _, _ = fiber_newton(M, L0, a, lmt_eq, h, p, guess, 1e-14)
                assert not capped
                assert abs(out - ref) <= 1e-14 * ref, (out, ref, off)
            n += 1
    assert n >= 200


def _check_recorded_velocities(ds, model, reach_dt=None):
    """Every saved state after the first: the recorded fiber velocity (the last substep's,
    Work.v_root) is eq 8's root at the recorded (L, a, lmt) as OpenSim's Newton finds it
    (fiber_velocity, checked against OpenSim to 1e-8 in test_millard_family), to that
    Newton's own tolerance (1e-10 fo, about 1e-9 vmax; 1e-7 1/s here); the maximal force
    is the envelope (12) at that velocity to 1e-8 fo (its reachable form over ``reach_dt``
    s when given). Returns the number of states checked."""
    from nmsim.simulation.kernel import reachable_envelope

    pk = pack_model(model)
    V, Lr, A, LMT = (ds[k].values for k in ("fiber_velocity_norm", "fiber_length_norm", "activation", "lmt"))
    fmax = ds.force_max.values
    n = 0
    for j in range(1, ds.time.size):
        for i in range(pk.mus.shape[0]):
            p = pk.mus[i]
            if not mm.has_direct_residual(Lr[j, i], p):
                continue
            v_law = fam.fiber_velocity(M, Lr[j, i], A[j, i], LMT[j, i], 0.0, p)[0]
            assert abs(V[j, i] - v_law) <= 1e-7, (j, i, V[j, i], v_law)
            if reach_dt is None:
                f_law = fam.envelope(M, Lr[j, i], v_law, p)[1] * p[mm.FO]
            else:
                f_law = reachable_envelope(M, Lr[j, i], v_law, A[j, i], reach_dt, p)[1] * p[mm.FO]
            assert abs(fmax[j, i] - f_law) <= 1e-8 * p[mm.FO], (j, i, fmax[j, i], f_law)
            n += 1
    return n


def test_forward_records_the_dynamics_velocity():
    """A 50-ms forward run of the built-in gait10dof18musc (every muscle damped, elastic):
    the velocities that the recorder takes from the fiber steps are eq 8's at each state."""
    model = nmsim.load_model("gait10dof18musc")
    ds = nmsim.forward(model, excitation=0.3, duration=0.05, save_rate=1000.0)
    assert ds.attrs["run_status"] == "completed"
    assert np.ptp(ds.fiber_velocity_norm.values) > 0.1       # the fibers move: the check means something
    assert _check_recorded_velocities(ds, model) >= 0.9 * 50 * model.n_muscles


@needs_files
def test_track_records_the_dynamics_velocity(arm26_millard):
    """The closed loop on the Millard arm (test_millard_family's track): the control
    tick's velocities, taken from the fiber steps, are eq 8's at each tick's state, and so
    is its envelope (track's: the reachable one over the 1-ms control step)."""
    from nmsim.analysis.track import ARM26_IK

    if not Path(ARM26_IK).is_file():
        pytest.skip(f"{ARM26_IK} not available")
    _, model = arm26_millard
    ds = nmsim.track(model, ARM26_IK, t_end=0.2)
    assert ds.attrs["run_status"] == "completed"
    assert float(ds.time[1] - ds.time[0]) == pytest.approx(1e-3)
    assert _check_recorded_velocities(ds, model, reach_dt=1e-3) >= 0.9 * (ds.time.size - 1) * model.n_muscles
