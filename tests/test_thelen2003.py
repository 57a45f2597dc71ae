"""The Thelen (2003) family as OpenSim 4.6's Thelen2003Muscle computes it:
OpenSim's own numbers (the reference CSV, no opensim needed), then independent
oracles (brentq, Radau, finite differences, round trips), then a few direct
OpenSim evaluations on states the CSV does not cover (normal force-velocity
branches, the clamp at the minimum fiber length, activation dynamics, equilibrium)."""

from __future__ import annotations

import csv
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from nmsim.muscle.families import thelen2003 as th
from nmsim.muscle.families.thelen2003 import Thelen2003

SHARED = Path("/work/shared/opensim")
OSIM = SHARED / "arm26" / "arm26.osim"
CSV = SHARED / "reference-4.6" / "thelen2003_states.csv"
MUSCLES = ("TRIlong", "TRIlat", "TRImed", "BIClong", "BICshort", "BRA")
#: The shared folder's files are not part of nmsim: the tests that read them skip without them.
needs_osim = pytest.mark.skipif(not OSIM.is_file(), reason=f"{OSIM} is not on this machine")


def arm26_rows() -> dict:
    """{muscle: packed parameter row}: each parameter from the .osim file, or
    the family default (OpenSim's) when the file leaves it out. Without the
    file, the built-in arm26's rows (imported from that file: the same numbers)."""
    rows = {}
    if not OSIM.is_file():
        from nmsim.models import load_model

        return {mu.name: np.array([mu.params.get(name, par.default) for name, par in Thelen2003.parameters.items()])
                for mu in load_model("arm26").muscles}
    for el in ET.parse(OSIM).getroot().iter("Thelen2003Muscle"):
        row = []
        for name, par in Thelen2003.parameters.items():
            child = el.find(name)
            row.append(float(child.text) if child is not None else par.default)
        rows[el.get("name")] = np.array(row)
    return rows


P = arm26_rows()
PENNATED = P["TRIlong"]          # phi_o = 0.209 rad, Lmin = 0.209
PLAIN = P["BIClong"]             # phi_o = 0, Lmin = 0


def x_threshold(p):
    return p[th.FV_EXTRAP] * p[th.FLEN]


def close(mine, ref, rtol, atol=0.0):
    """Worst relative error, after checking |mine - ref| <= rtol |ref| + atol."""
    mine, ref = np.asarray(mine, float), np.asarray(ref, float)
    assert np.all(np.isfinite(mine))
    np.testing.assert_allclose(mine, ref, rtol=rtol, atol=atol)
    nz = ref != 0
    return float(np.max(np.abs(mine[nz] - ref[nz]) / np.abs(ref[nz]))) if nz.any() else 0.0


# --------------------------------------------------------------------------- 1. OpenSim's CSV

def read_csv():
    with open(CSV) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 600
    return rows


def evaluate_rows(rows):
    out = {k: [] for k in ("norm_fiber_length", "pennation_angle", "active_fl_multiplier",
                           "passive_force_multiplier", "tendon_force", "fiber_velocity", "tendon_length",
                           "tendon_strain", "fv_multiplier", "norm_fiber_velocity")}
    ref = {k: np.array([float(r[k]) for r in rows]) for k in out}
    for r in rows:
        p = P[r["muscle"]]
        a, lmt = float(r["activation"]), float(r["lmt"])
        L = float(r["fiber_length"]) / p[th.LO]
        v, _ = th.fiber_velocity(L, a, lmt, p)
        lt = th.tendon_length(lmt, L, p)
        out["norm_fiber_length"].append(max(L, th.min_fiber_length(p)))
        out["pennation_angle"].append(th.pennation_angle(L, p))
        out["active_fl_multiplier"].append(th.active_force_length(L, p)[0])
        out["passive_force_multiplier"].append(th.passive_force_length(L, p)[0])
        out["tendon_force"].append(th.output_force(L, lmt, p))
        out["fiber_velocity"].append(v * p[th.LO])
        out["tendon_length"].append(lt)
        out["tendon_strain"].append(lt / p[th.LS] - 1.0)
        out["fv_multiplier"].append(th.force_velocity_multiplier(L, a, lmt, p))
        out["norm_fiber_velocity"].append(v / p[th.VMAX])
    return {k: np.array(v) for k, v in out.items()}, ref


@pytest.fixture(scope="module")
def csv_eval():
    if not CSV.is_file():
        pytest.skip(f"{CSV} is not on this machine")
    rows = read_csv()
    mine, ref = evaluate_rows(rows)
    return rows, mine, ref


# absolute floors: 1e-12 of each quantity's scale (only exact zeros need one)
FLOORS = {"norm_fiber_length": 1e-12, "pennation_angle": 1e-12, "active_fl_multiplier": 1e-12,
          "passive_force_multiplier": 1e-12, "tendon_force": 1e-9, "fiber_velocity": 1e-12,
          "tendon_length": 1e-12, "tendon_strain": 1e-12, "fv_multiplier": 1e-12,
          "norm_fiber_velocity": 1e-12}


@pytest.mark.parametrize("quantity", list(FLOORS))
def test_csv_all_rows_match_opensim(csv_eval, quantity):
    _, mine, ref = csv_eval
    worst = close(mine[quantity], ref[quantity], rtol=1e-8, atol=FLOORS[quantity])
    assert worst < 1e-8


def test_csv_covers_both_extrapolation_branches(csv_eval):
    """The rows are mostly off the curved branches: a slack tendon on x <= 0
    and an over-stretched one beyond the threshold; both lines must match."""
    rows, mine, ref = csv_eval
    thr = np.array([x_threshold(P[r["muscle"]]) for r in rows])
    x = ref["fv_multiplier"]
    low, high = x <= 0.0, x >= thr
    assert low.sum() >= 300 and high.sum() >= 200
    assert (ref["tendon_strain"] > 0.1).sum() == 202
    for mask in (low, high):
        close(mine["fiber_velocity"][mask], ref["fiber_velocity"][mask], rtol=1e-8, atol=1e-12)
    # the slack rows with L <= 1: fpe = 0 so x = 0 and dlceN = -(0.25 + 0.75 a) exactly
    slack = (ref["tendon_force"] == 0.0) & (ref["passive_force_multiplier"] == 0.0)
    a = np.array([float(r["activation"]) for r in rows])
    close(mine["norm_fiber_velocity"][slack], -(0.25 + 0.75 * a[slack]), rtol=1e-14)


@needs_osim
def test_csv_parameters_come_from_the_file():
    """The .osim overrides five defaults (e.g. Flen 1.8, Af 0.3) and leaves
    three (threshold, maximum pennation, minimum activation) to OpenSim."""
    p = P["TRIlong"]
    assert p[th.FLEN] == 1.8 and p[th.AF] == pytest.approx(0.3) and p[th.KSHAPE_ACTIVE] == 0.5
    assert p[th.FV_EXTRAP] == 0.95 and p[th.A_MIN_P] == 0.01
    assert p[th.MAX_PENNATION] == pytest.approx(math.acos(0.1), abs=1e-15)


# --------------------------------------------------------------------------- 2. curves

def test_curve_reference_values():
    p = PLAIN
    assert th.active_force_length(1.0, p) == (1.0, 0.0)
    assert th.passive_force_length(1.0, p) == (0.0, 0.0)
    assert th.passive_force_length(1.0 + p[th.FMAX_MUSCLE_STRAIN], p)[0] == pytest.approx(1.0, rel=1e-14)
    etoe, klin = th.tendon_toe(p)
    e0 = p[th.FMAX_TENDON_STRAIN]
    assert etoe == pytest.approx(0.609 * e0, rel=1e-3)         # the paper's rounded value
    assert klin == pytest.approx(1.712 / e0, rel=1e-3)
    ls = p[th.LS]
    assert th.tendon_force(ls * (1 + e0), p)[0] == pytest.approx(1.0, rel=1e-14)   # fo at e0
    assert th.tendon_force(ls * (1 + etoe), p)[0] == pytest.approx(th.FTOE, rel=1e-14)
    assert th.tendon_force(ls, p) == (0.0, 0.0)
    assert th.tendon_force(0.9 * ls, p) == (0.0, 0.0)
    # toe and linear part meet with one slope (C1 at eToe)
    d_toe = th.tendon_force(ls * (1 + etoe * (1 - 1e-12)), p)[1]
    d_lin = th.tendon_force(ls * (1 + etoe * (1 + 1e-12)), p)[1]
    assert d_toe == pytest.approx(d_lin, rel=1e-9)
    assert th.tendon_slack_stiffness(p) == pytest.approx(th.tendon_force(ls * (1 + 1e-13), p)[1], rel=1e-9)


@settings(max_examples=300, deadline=None)
@given(muscle=st.sampled_from(MUSCLES), ft=st.floats(0.0, 50.0))
def test_tendon_length_for_force_inverts_tendon_force(muscle, ft):
    p = P[muscle]
    lt = th.tendon_length_for_force(ft, p)
    assert th.tendon_force(lt, p)[0] == pytest.approx(ft, rel=1e-12, abs=1e-15)
    if ft == 0.0:
        assert lt == p[th.LS]


@settings(max_examples=300, deadline=None)
@given(muscle=st.sampled_from(MUSCLES), strain=st.floats(1e-6, 0.3))
def test_tendon_slope_is_the_derivative(muscle, strain):
    p = P[muscle]
    etoe, _ = th.tendon_toe(p)
    lt = p[th.LS] * (1 + strain)
    h = 1e-7 * p[th.LS]
    if abs(strain - etoe) * p[th.LS] < 2 * h or strain * p[th.LS] < 2 * h:
        return
    fd = (th.tendon_force(lt + h, p)[0] - th.tendon_force(lt - h, p)[0]) / (2 * h)
    assert th.tendon_force(lt, p)[1] == pytest.approx(fd, rel=1e-6)


def test_pennation_fixed_width_and_clamp():
    p = PENNATED
    hn = math.sin(p[th.PENNATION])
    lmin = th.min_fiber_length(p)
    assert lmin == pytest.approx(hn / math.sin(p[th.MAX_PENNATION]), rel=1e-15)
    for L in (0.5, 1.0, 1.7):
        assert math.sin(th.pennation_angle(L, p)) * L == pytest.approx(hn, rel=1e-14)   # constant height
    assert th.pennation_angle(1.0, p) == pytest.approx(p[th.PENNATION], rel=1e-14)
    # at and below Lmin: maximum pennation, and the clamped fiber's tendon length
    for L in (lmin, 0.5 * lmin, 0.0):
        assert th.pennation_angle(L, p) == p[th.MAX_PENNATION]
        assert th.tendon_length(0.3, L, p) == pytest.approx(0.3 - p[th.LO] * lmin * 0.1, rel=1e-14)
    assert th.pennation_angle(0.7, PLAIN) == 0.0
    assert th.min_fiber_length(PLAIN) == 0.0


# --------------------------------------------------------------------------- 3. velocity law

def random_states(n, seed, strain=(-0.02, 0.12), Lrange=(0.4, 1.7)):
    """(muscle, a, L, lmt) with a chosen tendon strain: lmt = lt + lm cos(phi)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        m = MUSCLES[rng.integers(6)]
        p = P[m]
        a = rng.uniform(0.0, 1.05)
        L = rng.uniform(*Lrange)
        lt = p[th.LS] * (1 + rng.uniform(*strain))
        lmt = lt + p[th.LO] * max(L, th.min_fiber_length(p)) * math.cos(th.pennation_angle(L, p))
        out.append((m, a, L, lmt))
    return out


def branch(p, L, a, lmt):
    x = th.force_velocity_multiplier(L, a, lmt, p)
    strain = th.tendon_length(lmt, L, p) / p[th.LS] - 1.0
    etoe, _ = th.tendon_toe(p)
    return (int(np.searchsorted([0.0, 1.0, x_threshold(p)], x)),
            int(np.searchsorted([0.0, etoe], strain)), L > 1.0)


def test_dv_dL_against_finite_differences():
    n = 0
    for m, a, L, lmt in random_states(3000, 1):
        p = P[m]
        if L <= th.min_fiber_length(p) + 1e-3:
            continue
        h = 1e-7
        if not (branch(p, L - h, a, lmt) == branch(p, L, a, lmt) == branch(p, L + h, a, lmt)):
            continue                     # a kink (x = 0, 1, threshold; slack; eToe; L = 1) in reach
        v, dv = th.fiber_velocity(L, a, lmt, p)
        fd = (th.fiber_velocity(L + h, a, lmt, p)[0] - th.fiber_velocity(L - h, a, lmt, p)[0]) / (2 * h)
        assert dv == pytest.approx(fd, rel=2e-5, abs=1e-6 * p[th.VMAX])
        n += 1
    assert n > 2500


def test_velocity_law_is_continuous_and_matches_thelen_eq6():
    p = PLAIN
    x0 = x_threshold(p)
    for x in (0.0, 1.0, x0):
        g_minus = th._fv_core(x * (1 - 1e-12) - 1e-300, p)[0]
        g_plus = th._fv_core(x * (1 + 1e-12) + 1e-300, p)[0]
        assert g_minus == pytest.approx(g_plus, abs=1e-10)
    af = p[th.AF]
    # eq (6) isometric and the concentric asymptote
    assert th._fv_core(1.0, p)[0] == 0.0 and th._fv_core(0.0, p)[0] == -1.0
    assert th._fv_core(0.5, p)[0] == pytest.approx((0.5 - 1) / (1 + 0.5 / af), rel=1e-15)
    # the extrapolation is the tangent at the threshold (C1 there)
    assert th._fv_core(x0 * (1 - 1e-9), p)[1] == pytest.approx(th._fv_core(x0 * (1 + 1e-9), p)[1], rel=1e-6)


@settings(max_examples=400, deadline=None)
@given(muscle=st.sampled_from(MUSCLES), z=st.floats(-50.0, 50.0))
def test_fv_inverse_round_trip(muscle, z):
    p = P[muscle]
    x = th._fv_core_inverse(z, p)
    assert th._fv_core(x, p)[0] == pytest.approx(z, rel=1e-12, abs=1e-13)


def test_activation_for_velocity_inverts_fiber_velocity():
    n_pos = n_neg = 0
    for m, a, L, lmt in random_states(4000, 2, strain=(-0.01, 0.2)):
        p = P[m]
        if L <= th.min_fiber_length(p):
            continue
        ac = min(max(a, p[th.A_MIN_P]), 1.0)
        v, _ = th.fiber_velocity(L, a, lmt, p)
        ft = th.tendon_force(th.tendon_length(lmt, L, p), p)[0]
        a2 = th.activation_for_velocity(L, v, ft, p)
        assert math.isfinite(a2)
        F = ft / math.cos(th.pennation_angle(L, p)) - th.passive_force_length(L, p)[0]
        if F > 0.0:
            assert a2 == pytest.approx(ac, rel=1e-9)     # unique for F > 0
            n_pos += 1
        elif F < 0.0 and p[th.A_MIN_P] <= a2 <= 1.0:
            # two activations give v: the larger one is returned, and it does give v
            assert a2 >= ac * (1 - 1e-9)
            assert th.fiber_velocity(L, a2, lmt, p)[0] == pytest.approx(v, rel=1e-9)
            n_neg += 1
    assert n_pos > 1500 and n_neg > 100


def test_activation_for_velocity_edge_cases_are_finite():
    p = PLAIN
    for L in (0.0, 1.0, 30.0, 1e3):
        for v in (-1e6, -10.0, 0.0, 1e-300, 3.0, 1e6):
            for ft in (-1.0, 0.0, 1e-300, 0.5, 1e4):
                assert math.isfinite(th.activation_for_velocity(L, v, ft, p))
    # F = 0 (tendon force = passive force): linear in a
    assert th.activation_for_velocity(0.9, -0.5 * p[th.VMAX], 0.0, p) == pytest.approx((0.5 - 0.25) / 0.75)


def test_no_nan_on_extreme_inputs():
    """Underflowing fal (L >~ 20), overflowing fpe (L >~ 100), zero or huge
    lengths: finite outputs everywhere (the guards, not luck)."""
    for p in (PLAIN, PENNATED):
        for L in (0.0, 1e-3, 1.0, 25.0, 300.0, 1e6):
            for lmt in (0.0, p[th.LS], 1.0, 1e3):
                for a in (0.0, 0.5, 1.0):
                    assert all(math.isfinite(z) for z in th.fiber_velocity(L, a, lmt, p))
                    assert math.isfinite(th.force_velocity_multiplier(L, a, lmt, p))
                    assert math.isfinite(th.output_force(L, lmt, p))
                    assert math.isfinite(th.equilibrium_fiber_length(a, lmt, p)[0])
                    assert math.isfinite(th.wanted_velocity(L, lmt, 1.0, 1e3, p))
            for v in (-1e3, 0.0, 1e3):
                fmin, fmax, fpas, fact = th.envelope(L, v, p)
                assert all(math.isfinite(z) for z in (fmin, fmax, fpas, fact))


def test_envelope_states_move_at_v():
    """With the tendon carrying fbar_max (a = 1) or fbar_min (a = a_min), the
    fiber moves at v; and the parts add up."""
    rng = np.random.default_rng(3)
    n = 0
    for _ in range(2000):
        m = MUSCLES[rng.integers(6)]
        p = P[m]
        L = rng.uniform(0.45, 1.7)
        v = rng.uniform(-1.2, 1.5) * p[th.VMAX]
        fmin, fmax, fpas, fact = th.envelope(L, v, p)
        assert fmax - fpas == fact
        assert fpas == pytest.approx(th.passive_force_length(L, p)[0] * math.cos(th.pennation_angle(L, p)))
        if v > -0.25 * p[th.VMAX]:
            assert fmin <= fmax
        geom = p[th.LO] * max(L, th.min_fiber_length(p)) * math.cos(th.pennation_angle(L, p))
        for a, f in ((1.0, fmax), (p[th.A_MIN_P], fmin)):
            if f <= 1e-6:
                continue
            lmt = th.tendon_length_for_force(f, p) + geom
            assert th.fiber_velocity(L, a, lmt, p)[0] == pytest.approx(v, rel=1e-8, abs=1e-9 * p[th.VMAX])
            n += 1
    assert n > 2500


def test_velocity_bounds_contain_the_guaranteed_states():
    for m in MUSCLES:
        p = P[m]
        for a in (0.0, 0.01, 0.3, 1.0, 2.0):
            vlo, vhi = th.velocity_bounds(a, p)
            ac = min(max(a, 0.01), 1.0)
            assert vlo == pytest.approx(-(1 + 10 * (1 + 1 / p[th.AF])) * (0.25 + 0.75 * ac) * p[th.VMAX])
            assert vlo < -(0.25 + 0.75 * ac) * p[th.VMAX] and vhi > 0.0
            # the states at the guaranteed ends of the force range move at the bounds
            L = 1.1
            c = math.cos(th.pennation_angle(L, p))
            fal, fpe = th.active_force_length(L, p)[0], th.passive_force_length(L, p)[0]
            geom = p[th.LO] * L * c
            for x, vb in ((-th.X_BELOW, vlo), (x_threshold(p) + th.X_ABOVE, vhi)):
                ft = (fpe + x * ac * fal) * c
                if ft > 0:
                    lmt = th.tendon_length_for_force(ft, p) + geom
                    assert th.fiber_velocity(L, a, lmt, p)[0] == pytest.approx(vb, rel=1e-9)
    # and every random state with x in range moves within the bracket
    for m, a, L, lmt in random_states(3000, 4, strain=(-0.05, 0.1)):
        p = P[m]
        x = th.force_velocity_multiplier(L, a, lmt, p)
        if -th.X_BELOW <= x <= x_threshold(p) + th.X_ABOVE:
            vlo, vhi = th.velocity_bounds(a, p)
            assert vlo <= th.fiber_velocity(L, a, lmt, p)[0] <= vhi


def test_wanted_velocity_gives_the_force_rate():
    rng = np.random.default_rng(5)
    n = 0
    for m, a, L, lmt in random_states(1500, 5, strain=(0.002, 0.1), Lrange=(0.5, 1.6)):
        p = P[m]
        lmt_dot = rng.uniform(-0.5, 0.5)
        rate = rng.uniform(-3, 3) * p[th.FO]
        v = th.wanted_velocity(L, lmt, lmt_dot, rate, p)
        h = 1e-6
        if not (branch(p, L - v * h, a, lmt - lmt_dot * h)[1] == branch(p, L, a, lmt)[1]
                == branch(p, L + v * h, a, lmt + lmt_dot * h)[1]):
            continue                     # eToe within reach
        f1 = th.output_force(L + v * h, lmt + lmt_dot * h, p)
        f0 = th.output_force(L - v * h, lmt - lmt_dot * h, p)
        assert (f1 - f0) / (2 * h) == pytest.approx(rate, rel=1e-5, abs=1e-6 * p[th.FO])
        n += 1
    assert n > 1000
    # slack tendon: the stiffness at strain 0+ (finite velocity, continuous with the taut side)
    p, L = PENNATED, 1.0
    c = math.cos(th.pennation_angle(L, p))
    lmt = 0.9 * p[th.LS] + p[th.LO] * L * c
    v = th.wanted_velocity(L, lmt, 0.1, 50.0, p)
    assert v == pytest.approx(c * (0.1 - 50.0 / (p[th.FO] * th.tendon_slack_stiffness(p))) / p[th.LO])
    lmt_taut = p[th.LS] * (1 + 1e-12) + p[th.LO] * L * c
    assert th.wanted_velocity(L, lmt_taut, 0.1, 50.0, p) == pytest.approx(v, rel=1e-8)


def test_min_length_clamp():
    """At L <= Lmin the fiber cannot shorten (v = 0, fv = 1); it may lengthen."""
    p = PENNATED
    lmin = th.min_fiber_length(p)
    geom = p[th.LO] * lmin * 0.1
    slack = 0.5 * p[th.LS] + geom
    assert th.fiber_velocity(0.5 * lmin, 0.5, slack, p) == (0.0, 0.0)
    assert th.fiber_velocity(lmin, 0.5, slack, p) == (0.0, 0.0)
    assert th.force_velocity_multiplier(lmin, 0.5, slack, p) == 1.0
    taut = p[th.LS] * 1.05 + geom
    v, dv = th.fiber_velocity(0.5 * lmin, 0.5, taut, p)
    assert v > 0.0 and dv == 0.0
    assert v == th.fiber_velocity(lmin, 0.5, taut, p)[0]


# --------------------------------------------------------------------------- 4. equilibrium

def residual(a, lmt, L, p):
    """v = 0 balance from the (CSV-checked) public curves."""
    lt = th.tendon_length(lmt, L, p)
    fal = th.active_force_length(L, p)[0]
    fpe = th.passive_force_length(L, p)[0]
    return th.tendon_force(lt, p)[0] - (a * fal + fpe) * math.cos(th.pennation_angle(L, p))


def test_equilibrium_against_brentq():
    rng = np.random.default_rng(6)
    n = 0
    for _ in range(120):
        m = MUSCLES[rng.integers(6)]
        p = P[m]
        a = rng.uniform(0.01, 1.0)
        lmt = p[th.LS] + p[th.LO] * rng.uniform(0.3, 1.8)
        L, ok = th.equilibrium_fiber_length(a, lmt, p)
        lmin = th.min_fiber_length(p)
        grid = np.linspace(max(lmin, 1e-9), 4.0, 4001)
        r = np.array([residual(a, lmt, x, p) for x in grid])
        roots = [brentq(lambda x: residual(a, lmt, x, p), grid[i], grid[i + 1], xtol=1e-15, rtol=1e-15)
                 for i in np.flatnonzero((r[:-1] > 0) & (r[1:] <= 0))]
        if not roots:
            assert not ok
            continue
        assert ok
        assert L == pytest.approx(max(roots), rel=1e-12)        # the longest-fiber root
        assert abs(th.fiber_velocity(L, a, lmt, p)[0]) < 1e-8 * p[th.VMAX]
        n += 1
    assert n > 100


def test_equilibrium_without_root():
    p = PENNATED
    lmin = th.min_fiber_length(p)
    # the musculotendon shorter than the slack tendon plus the shortest fiber
    L, ok = th.equilibrium_fiber_length(0.5, p[th.LS] + 0.5 * p[th.LO] * lmin * 0.1, p)
    assert (L, ok) == (lmin, False)


# --------------------------------------------------------------------------- 5. activation

def test_activation_rate_branches():
    p = P["BIClong"]
    ta, td = p[th.TAU_ACT], p[th.TAU_DEACT]
    assert th.activation_rate(0.8, 0.2, p) == pytest.approx(0.6 / (ta * (0.5 + 0.3)))
    assert th.activation_rate(0.2, 0.8, p) == pytest.approx(-0.6 * (0.5 + 1.2) / td)
    # u clamped to [a_min, 1], a clamped too
    assert th.activation_rate(1.7, 0.2, p) == th.activation_rate(1.0, 0.2, p)
    assert th.activation_rate(-1.0, 0.2, p) == th.activation_rate(0.01, 0.2, p)
    assert th.activation_rate(0.01, 0.0, p) == 0.0
    assert th.a_min(p) == 0.01


@settings(max_examples=40, deadline=None)
@given(u=st.floats(0.0, 1.0), a=st.floats(0.01, 1.0), h=st.floats(1e-4, 0.3))
def test_activation_step_against_radau(u, a, h):
    p = P["TRIlat"]
    sol = solve_ivp(lambda t, y: [th.activation_rate(u, y[0], p)], (0.0, h), [a], method="Radau",
                    rtol=1e-12, atol=1e-14)
    a1 = th.activation_step(u, a, h, p)
    assert a1 == pytest.approx(sol.y[0, -1], rel=1e-9, abs=1e-12)
    uc = min(max(u, 0.01), 1.0)
    assert min(a, uc) - 1e-15 <= a1 <= max(a, uc) + 1e-15


def test_activation_step_is_a_flow():
    """Exact solution: two half steps make one step (to rounding)."""
    p = P["TRIlat"]
    for u, a in ((1.0, 0.01), (0.6, 0.3), (0.05, 0.9), (0.01, 1.0)):
        for h in (1e-3, 0.02, 0.5):
            half = th.activation_step(u, th.activation_step(u, a, h / 2, p), h / 2, p)
            assert half == pytest.approx(th.activation_step(u, a, h, p), rel=1e-13, abs=1e-15)
    assert th.activation_step(0.7, 0.3, 0.0, p) == 0.3


@settings(max_examples=400, deadline=None)
@given(u=st.floats(0.01, 1.0), a=st.floats(0.01, 1.0), dt=st.floats(1e-4, 0.05))
def test_excitation_for_activation_inverts_activation_step(u, a, dt):
    p = P["BRA"]
    a1 = th.activation_step(u, a, dt, p)
    u2 = th.excitation_for_activation(a1, a, dt, p)
    assert 0.01 <= u2 <= 1.0
    assert th.activation_step(u2, a, dt, p) == pytest.approx(a1, abs=1e-12)


def test_excitation_for_activation_stops_at_roundoff(monkeypatch):
    """The safeguarded Newton stops once its time residual is at roundoff (64 ulps of dt)
    or its bracket is a few ulps wide: at most 6 evaluations of the time law, the clip
    test included, on 1-ms steps whose target lies within 5 % of a. (It ran to its cap of
    200 on about 6 % of them: the bracket ended one ulp wide, just over its 2e-16 relative
    test, and every step landed on an end; others wandered in the residual's roundoff for
    up to 10 evaluations after converging.) Counted through the pure-Python function,
    the time law patched to count its calls; the result still inverts the step to 1e-13."""
    p = P["BRA"]
    calls = []
    law = th._time_to_reach
    monkeypatch.setattr(th, "_time_to_reach", lambda *args: calls.append(1) or law(*args))
    rng = np.random.default_rng(5)
    worst = 0
    for _ in range(2000):
        a = float(rng.uniform(0.01, 0.9))
        target = a * (1.0 + float(rng.uniform(-0.05, 0.05)))
        calls.clear()
        u = th.excitation_for_activation.py_func(target, a, 1e-3, p)
        worst = max(worst, len(calls))
        if p[th.A_MIN_P] < u < 1.0:
            assert th.activation_step(u, a, 1e-3, p) == pytest.approx(target, rel=1e-13)
    assert worst <= 6, worst


def test_excitation_for_activation_clips():
    p = P["BRA"]
    assert th.excitation_for_activation(0.99, 0.01, 1e-3, p) == 1.0     # unreachable rise
    assert th.excitation_for_activation(0.011, 0.9, 1e-3, p) == 0.01    # unreachable fall
    assert th.excitation_for_activation(1.5, 0.5, 0.1, p) == 1.0
    assert th.excitation_for_activation(0.4, 0.4, 0.1, p) == 0.4
    assert th.excitation_for_activation(0.4, 0.2, 0.0, p) == 0.4


# --------------------------------------------------------------------------- 6. OpenSim directly

@pytest.fixture(scope="module")
def arm26():
    osim = pytest.importorskip("opensim")
    if not OSIM.is_file():
        pytest.skip(f"{OSIM} is not on this machine")
    model = osim.Model(str(OSIM))
    state = model.initSystem()
    cs = model.getCoordinateSet()
    return osim, model, state, (cs.get("r_shoulder_elev"), cs.get("r_elbow_flex"))


def opensim_eval(arm26, name, q, a, lm):
    osim, model, s, (c1, c2) = arm26
    mu = osim.Thelen2003Muscle.safeDownCast(model.getMuscles().get(name))
    c1.setValue(s, float(q[0]), False)
    c2.setValue(s, float(q[1]), False)
    c1.setSpeedValue(s, 0.0)
    c2.setSpeedValue(s, 0.0)
    mu.setActivation(s, a)
    mu.setFiberLength(s, lm)
    model.realizeDynamics(s)
    return mu, s


def test_normal_branches_against_opensim(arm26):
    """States near equilibrium, where the CSV has few rows: every branch of the
    velocity law (concentric, eccentric, both extrapolations) against OpenSim."""
    rng = np.random.default_rng(7)
    seen = set()
    for name in MUSCLES:
        p = P[name]
        for _ in range(40):
            q = (rng.uniform(-0.5, 1.5), rng.uniform(0.1, 2.2))
            a = rng.uniform(0.01, 1.0)
            mu, s = opensim_eval(arm26, name, q, a, p[th.LO])
            lmt = mu.getLength(s)
            Leq, ok = th.equilibrium_fiber_length(a, lmt, p)
            if not ok:
                continue
            L = Leq * (1 + rng.uniform(-0.04, 0.04))
            mu, s = opensim_eval(arm26, name, q, a, L * p[th.LO])
            v, _ = th.fiber_velocity(L, a, lmt, p)
            x = th.force_velocity_multiplier(L, a, lmt, p)
            seen.add(int(np.searchsorted([0.0, 1.0, x_threshold(p)], x)))
            assert v * p[th.LO] == pytest.approx(mu.getFiberVelocity(s), rel=1e-8, abs=1e-12)
            assert x == pytest.approx(mu.getForceVelocityMultiplier(s), rel=1e-8, abs=1e-12)
            assert th.output_force(L, lmt, p) == pytest.approx(mu.getTendonForce(s), rel=1e-8, abs=1e-9)
    assert seen == {0, 1, 2, 3}


def test_min_length_clamp_against_opensim(arm26):
    name, p = "TRIlong", PENNATED
    lmin = th.min_fiber_length(p)
    for q in ((0.0, 0.2), (0.0, 2.2), (1.0, 1.0)):
        for L in (0.3 * lmin, lmin):
            mu, s = opensim_eval(arm26, name, q, 0.6, L * p[th.LO])
            lmt = mu.getLength(s)
            assert mu.getNormalizedFiberLength(s) == pytest.approx(lmin, rel=1e-12)
            assert th.pennation_angle(L, p) == pytest.approx(mu.getPennationAngle(s), rel=1e-12)
            assert th.output_force(L, lmt, p) == pytest.approx(mu.getTendonForce(s), rel=1e-9, abs=1e-9)
            assert th.fiber_velocity(L, 0.6, lmt, p)[0] * p[th.LO] == pytest.approx(
                mu.getFiberVelocity(s), rel=1e-9, abs=1e-12)
            assert th.force_velocity_multiplier(L, 0.6, lmt, p) == pytest.approx(
                mu.getForceVelocityMultiplier(s), rel=1e-9, abs=1e-12)


def test_activation_rate_against_opensim(arm26):
    osim, model, _, _ = arm26
    for name in ("TRIlong", "BRA"):
        mu = osim.Thelen2003Muscle.safeDownCast(model.getMuscles().get(name))
        act = mu.getActivationModel()
        p = P[name]
        for u in (0.01, 0.2, 0.5, 1.0):
            for a in (0.0, 0.01, 0.3, 0.5, 0.99, 1.0, 1.2):
                assert th.activation_rate(u, a, p) == pytest.approx(act.calcDerivative(a, u), rel=1e-14)


def test_equilibrium_against_opensim(arm26):
    """OpenSim's Newton (tolerance 1e-8 fo on the force) lands on our root."""
    osim, model, s, (c1, c2) = arm26
    rng = np.random.default_rng(8)
    for _ in range(5):
        q = (rng.uniform(-0.3, 1.0), rng.uniform(0.3, 2.0))
        a = rng.uniform(0.05, 1.0)
        c1.setValue(s, q[0], False)
        c2.setValue(s, q[1], False)
        c1.setSpeedValue(s, 0.0)
        c2.setSpeedValue(s, 0.0)
        for name in MUSCLES:
            osim.Thelen2003Muscle.safeDownCast(model.getMuscles().get(name)).setActivation(s, a)
        model.equilibrateMuscles(s)
        model.realizeDynamics(s)
        for name in MUSCLES:
            mu = osim.Thelen2003Muscle.safeDownCast(model.getMuscles().get(name))
            p = P[name]
            L, ok = th.equilibrium_fiber_length(a, mu.getLength(s), p)
            assert ok
            assert L == pytest.approx(mu.getNormalizedFiberLength(s), rel=1e-6)
