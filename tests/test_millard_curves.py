"""Millard's curves (nmsim.muscle.families.millard_curves) against OpenSim 4.6 run
live: the default curves, the curves of every Millard2012EquilibriumMuscle of
the shared model library, random valid properties (hypothesis), OpenSim's own
property checks, and the muscle's adjustments of its curves (damped, undamped,
rigid tendon).

The measure (:func:`compare`): for each order (value, first, second derivative)
the error at x divided by ``max(|OpenSim(x)|, FLOOR * scale)``, ``scale`` the
largest |OpenSim| of that order over the grid: relative where the value or
slope is not near 0, relative to the curve's scale where it crosses 0.

It must be <= RTOL = 1e-10, except where OpenSim's own rounding is larger.
OpenSim evaluates the Bézier polynomials expanded in powers of u and stops
Newton's method on x(u) = x at ``|x(u) - x| <= UTOL = 100 eps``: an order moves
by its u-slope times the u this leaves open, and the power form loses the
digits of a small x'(u) (a segment short next to |x| ~ 1: the tendon's toe
with a small strain, the inverse force-velocity curve's ends), which the
second derivative divides by three times. Where the two differ by more than
RTOL, a 30-digit evaluation of nmsim's control points (mpmath) referees
(:func:`referee`): nmsim's u must meet OpenSim's tolerance, nmsim must be
within REFEREE_TOL (beyond its own, smaller, Bernstein-form rounding) of the
exact curve at that u, and OpenSim within a first-order bound of its own
rounding (:func:`opensim_bound`) of the exact curve at x. Together they say the
difference is OpenSim's rounding, not another law or other control points."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nmsim.errors import ModelFileError, OptionValueError
from nmsim.muscle.families import millard_curves as mc

SHARED = Path("/work/shared/opensim")
MODELS = SHARED / "models"
OSIM_FILES = sorted(p for p in MODELS.rglob("*.osim")
                    if "Millard2012EquilibriumMuscle" in p.read_text(errors="replace")) if MODELS.is_dir() else []
needs_models = pytest.mark.skipif(not OSIM_FILES, reason=f"{MODELS} (OpenSim's model library) is not on this machine")

#: The agreement asked of every curve, order and point (see the module docstring).
RTOL = 1e-10
#: Below FLOOR * (the order's largest |OpenSim| on the grid) the error is measured against that floor.
FLOOR = 1e-3
#: Where nmsim and OpenSim differ by more than RTOL: nmsim's error from the exact curve at its u,
#: beyond its own rounding (NMSIM_ROUNDING carried through the chain rule).
REFEREE_TOL = RTOL
#: The rounding of nmsim's Bernstein-form Bézier polynomial (order 0, 1, 2 in u), per unit of the
#: largest |control point|, eps times: a few operations on terms that sum to at most that unit.
NMSIM_ROUNDING = tuple(16 * k * 2.220446049250313e-16 for k in (1, 5, 20))
#: The rounding of OpenSim's power-form Bézier polynomial (order 0, 1, 2 in u), per
#: unit of the largest |control point|, eps times: the sum of the magnitudes of
#: its terms, at most 2^5 * 10 for the value, times 5 and 20 for the derivatives.
POWER_FORM_ROUNDING = tuple(320 * k * 2.220446049250313e-16 for k in (1, 5, 20))
KINDS = ("ActiveForceLengthCurve", "ForceVelocityCurve", "ForceVelocityInverseCurve", "FiberForceLengthCurve",
         "TendonForceLengthCurve")
BUILDERS = dict(zip(KINDS, (mc.active_force_length_curve, mc.force_velocity_curve, mc.force_velocity_inverse_curve,
                            mc.fiber_force_length_curve, mc.tendon_force_length_curve)))
FIELDS = dict(zip(KINDS, ("active_force_length", "force_velocity", "force_velocity_inverse", "fiber_force_length",
                          "tendon_force_length")))
#: per (kind, order): the worst error against OpenSim; per kind: the points compared and
#: the (point, order) pairs refereed. Printed by the last test (pytest -s).
WORST: dict = {}
COUNT: dict = {}
REFEREED: dict = {}


@pytest.fixture(scope="module")
def osim():
    osim = pytest.importorskip("opensim")
    osim.Logger.setLevelString("error")
    return osim


@pytest.fixture(scope="module", autouse=True)
def report():
    """After this file's tests: the worst errors, points and referee calls of the
    run, printed (``pytest -s``); docs/millard2012.md quotes them."""
    yield
    print(f"\nlibrary: {len(MUSCLES_CHECKED)} muscles in {len({p for p, _ in MUSCLES_CHECKED})} files, "
          f"{len(SEEN)} distinct curves compared point by point")
    for (cat, kind, j), e in sorted(WORST.items()):
        print(f"{cat:9s} {kind:26s} order {j}: worst {e:.2e}")
    for (cat, kind), n in sorted(COUNT.items()):
        print(f"{cat:9s} {kind:26s} {n} points, {REFEREED.get((cat, kind), 0)} (point, order) refereed, "
              f"{OPENSIM_THREW.get((cat, kind), 0)} where OpenSim threw")


# --------------------------------------------------------------------------- the measure

def grid(curve, n=2001) -> np.ndarray:
    """A grid over the curve's domain widened by a quarter on each side (both
    extrapolation lines), plus every segment joint and its neighbours one ulp
    either side, and points 1e-9 and 1e-6 of the domain either side of each joint."""
    lo, hi = curve.domain
    w = hi - lo
    j = curve.joints
    near = [j + d * w for d in (-1e-6, -1e-9, 1e-9, 1e-6)]
    return np.unique(np.concatenate([np.linspace(lo - 0.25 * w, hi + 0.25 * w, n), j,
                                     np.nextafter(j, -np.inf), np.nextafter(j, np.inf), *near]))


#: Points where OpenSim's own Newton for u failed and it threw (calcU's "tolerance ... not met"),
#: per (category, kind): nmsim's bracketed fallback is refereed alone there (:func:`compare`).
OPENSIM_THREW: dict = {}


def opensim_eval(ref, xs) -> np.ndarray:
    """OpenSim's orders 0-2 at each x; a row of NaN where OpenSim throws because its Newton on
    x(u) = x did not converge (SegmentedQuinticBezierToolkit::calcU, the departure the
    millard_curves docstring names); any other error propagates."""
    rows = []
    for x in xs:
        try:
            rows.append([ref.calcValue(x), ref.calcDerivative(x, 1), ref.calcDerivative(x, 2)])
        except RuntimeError as exc:
            if "calcU" not in str(exc):
                raise
            rows.append([math.nan] * 3)
    return np.array(rows)


def bernstein(mp, p, u, order):
    """The order-th u-derivative of the quintic Bézier polynomial of the points p, at u (mpmath)."""
    n, q = 5, [mp.mpf(float(v)) for v in p]
    for _ in range(order):
        q = [n * (q[i + 1] - q[i]) for i in range(n)]
        n -= 1
    v = 1 - u
    return sum(math.comb(n, i) * u ** i * v ** (n - i) * q[i] for i in range(n + 1))


def exact_at_u(mp, X, Y, u) -> list:
    """``[y, dy/dx, d2y/dx2]`` of the segment (X, Y) at the parameter u, exactly (chain rule)."""
    dx, ddx = bernstein(mp, X, u, 1), bernstein(mp, X, u, 2)
    dydx = bernstein(mp, Y, u, 1) / dx
    return [bernstein(mp, Y, u, 0), dydx, (bernstein(mp, Y, u, 2) - dydx * ddx) / dx ** 2]


def rounding_bound(mp, X, Y, u, rounding) -> list:
    """First-order bound of the error in each order from rounding the Bézier
    polynomials by ``rounding[k]`` (order k in u) per unit of the largest
    |control point|, carried through dy/dx = y'/x' and d2y/dx2 = (y'' - y_x
    x'')/x'^2 at u."""
    x1, x2 = bernstein(mp, X, u, 1), bernstein(mp, X, u, 2)
    y1, y2 = bernstein(mp, Y, u, 1), bernstein(mp, Y, u, 2)
    r0, r1, r2 = rounding
    mx, my = max(abs(float(v)) for v in X), max(abs(float(v)) for v in Y)
    o1 = y1 / x1
    o2 = (y2 - o1 * x2) / x1 ** 2
    round1 = (r1 * my + abs(o1) * r1 * mx) / abs(x1)
    round2 = (r2 * my + abs(o1) * r2 * mx + abs(x2) * round1) / x1 ** 2 + 2 * abs(o2) * r1 * mx / abs(x1)
    return [float(r0 * my), float(round1), float(round2)]


def opensim_bound(mp, X, Y, u) -> list:
    """First-order bound of OpenSim's error in each order at the exact u: the
    rounding of its power-form polynomials (:func:`rounding_bound` with
    POWER_FORM_ROUNDING), plus each order's u-slope times the u that its Newton
    tolerance (UTOL, and the rounding of x(u)) leaves open."""
    x1, x2, x3 = (bernstein(mp, X, u, k) for k in (1, 2, 3))
    y1, y2, y3 = (bernstein(mp, Y, u, k) for k in (1, 2, 3))
    mx = max(abs(float(v)) for v in X)
    o1 = y1 / x1
    o2 = (y2 - o1 * x2) / x1 ** 2
    do1 = o2 * x1                                          # d(dy/dx)/du
    do2 = (y3 - do1 * x2 - o1 * x3) / x1 ** 2 - 2 * (y2 - o1 * x2) * x2 / x1 ** 3
    du = (mc.UTOL + POWER_FORM_ROUNDING[0] * mx) / abs(x1)
    r = rounding_bound(mp, X, Y, u, POWER_FORM_ROUNDING)
    return [r[0] + float(abs(y1) * du), r[1] + float(abs(do1) * du), r[2] + float(abs(do2) * du)]


def referee(curve, x: float) -> tuple[float, list, list, list, list]:
    """With 30 digits (mpmath), at x in the curve's domain: ``(|x(u) - x| less
    x_rounding, exact orders at u, nmsim's rounding bound there, exact orders at
    x, OpenSim's error bound at x)`` for nmsim's u (:func:`mc.solve_u`); the
    exact u of x by Newton's method from nmsim's."""
    mp = pytest.importorskip("mpmath")
    mp.mp.dps = 30
    X, Y = curve.control_points
    s = next((i for i in range(len(X)) if X[i, 0] <= x < X[i, 5]), len(X) - 1)
    u = mp.mpf(mc.solve_u(curve.data, mc.HEADER + mc.SEGMENT * s, x))
    u_exact = u
    for _ in range(4):
        u_exact = min(max(u_exact - (bernstein(mp, X[s], u_exact, 0) - x) / bernstein(mp, X[s], u_exact, 1),
                          mp.mpf(0)), mp.mpf(1))
    return (float(abs(bernstein(mp, X[s], u, 0) - mp.mpf(x))) - x_rounding(X[s]), exact_at_u(mp, X[s], Y[s], u),
            rounding_bound(mp, X[s], Y[s], u, NMSIM_ROUNDING), exact_at_u(mp, X[s], Y[s], u_exact),
            opensim_bound(mp, X[s], Y[s], u_exact))


def x_rounding(X) -> float:
    """What nmsim's double-precision x(u) may round off (16 eps of the largest |x
    control point|): its Newton stops on the rounded |x(u) - x| <= UTOL."""
    return 16 * 2.220446049250313e-16 * float(np.max(np.abs(X)))


def compare(curve, ref, xs=None, category="") -> list[float]:
    """Worst error of each order against OpenSim (see the module docstring):
    each <= RTOL, or, where not, the referee's two conditions hold."""
    xs = grid(curve) if xs is None else xs
    mine = np.column_stack(curve.eval(xs))
    theirs = opensim_eval(ref, xs)
    assert np.all(np.isfinite(mine))
    threw = np.isnan(theirs).any(axis=1)
    # where OpenSim's Newton failed, nmsim's fallback answers alone: its u must meet OpenSim's
    # tolerance and its orders be the exact curve's at that u, to its rounding (the referee);
    # such points must stay rare (at most 1 % of the grid), or the comparison would say little
    assert threw.sum() <= 0.01 * len(xs), f"{curve.kind}: OpenSim threw at {threw.sum()} of {len(xs)} points"
    scale = np.maximum(np.nanmax(np.abs(np.where(threw[:, None], mine, theirs)), axis=0), 1e-300)
    for i in np.flatnonzero(threw):
        x = float(xs[i])
        dist, at_u, mine_bound, _, _ = referee(curve, x)
        assert dist <= mc.UTOL, f"{curve.kind} at x = {x!r}: nmsim's u leaves |x(u) - x| = {dist:.2e}"
        for j in range(3):
            d = max(abs(float(at_u[j])), FLOOR * scale[j])
            assert abs(mine[i, j] - float(at_u[j])) / d <= REFEREE_TOL + mine_bound[j] / d, (
                f"{curve.kind} at x = {x!r} (OpenSim threw): order {j}, nmsim {mine[i, j]!r}, exact {at_u[j]}")
        OPENSIM_THREW[(category, curve.kind)] = OPENSIM_THREW.get((category, curve.kind), 0) + 1
    theirs = np.where(threw[:, None], mine, theirs)     # those points are checked: no OpenSim error there
    denom = np.maximum(np.abs(theirs), FLOOR * scale)
    err = np.abs(mine - theirs) / denom
    lo, hi = curve.domain
    for i in np.flatnonzero(np.any(err > RTOL, axis=1)):
        x = float(xs[i])
        where = f"{curve.kind} at x = {x!r}: nmsim {mine[i].tolist()}, OpenSim {theirs[i].tolist()}"
        assert lo <= x <= hi, f"{where} (on an end line: no rounding excuses that)"
        dist, at_u, mine_bound, at_x, bound = referee(curve, x)
        assert dist <= mc.UTOL, f"{where}: nmsim's u leaves |x(u) - x| = {dist:.2e} (less its rounding)"
        for j in np.flatnonzero(err[i] > RTOL):
            e_mine = abs(mine[i, j] - float(at_u[j])) / denom[i, j]
            e_theirs = abs(theirs[i, j] - float(at_x[j]))
            assert e_mine <= REFEREE_TOL + mine_bound[j] / denom[i, j], (
                f"{where}: order {j}, nmsim {e_mine:.2e} from the exact curve at its u, more than its "
                f"rounding ({mine_bound[j] / denom[i, j]:.2e})")
            assert e_theirs <= bound[j] + RTOL * denom[i, j], (
                f"{where}: order {j}, OpenSim {e_theirs:.2e} from the exact curve, more than its "
                f"rounding ({bound[j]:.2e}): not the same control points?")
            REFEREED[(category, curve.kind)] = REFEREED.get((category, curve.kind), 0) + 1
    if category:
        for j in range(3):
            key = (category, curve.kind, j)
            WORST[key] = max(WORST.get(key, 0.0), float(np.max(err[:, j])))
        COUNT[(category, curve.kind)] = COUNT.get((category, curve.kind), 0) + xs.size
    return [float(np.max(err[:, j])) for j in range(3)]


# --------------------------------------------------------------------------- OpenSim's curves

def opensim_curve(osim, kind: str, props: dict):
    """OpenSim's curve object with these properties (None: an optional property not set)."""
    p = props
    if kind == "ActiveForceLengthCurve":
        return osim.ActiveForceLengthCurve(p["min_norm_active_fiber_length"], p["transition_norm_fiber_length"],
                                           p["max_norm_active_fiber_length"], p["shallow_ascending_slope"],
                                           p["minimum_value"])
    if kind in ("ForceVelocityCurve", "ForceVelocityInverseCurve"):
        cls = getattr(osim, kind)
        return cls(*(p[k] for k in mc._FV_NAMES))
    if kind == "FiberForceLengthCurve":
        if p["curviness"] is None:
            c = osim.FiberForceLengthCurve()
            c.setCurveStrains(p["strain_at_zero_force"], p["strain_at_one_norm_force"])
            return c
        return osim.FiberForceLengthCurve(p["strain_at_zero_force"], p["strain_at_one_norm_force"],
                                          p["stiffness_at_low_force"], p["stiffness_at_one_norm_force"],
                                          p["curviness"])
    if kind == "TendonForceLengthCurve":
        if p["curviness"] is None:
            return osim.TendonForceLengthCurve(p["strain_at_one_norm_force"])
        return osim.TendonForceLengthCurve(p["strain_at_one_norm_force"], p["stiffness_at_one_norm_force"],
                                           p["norm_force_at_toe_end"], p["curviness"])
    raise AssertionError(kind)


def build(kind: str, props: dict):
    return BUILDERS[kind](**props)


# --------------------------------------------------------------------------- 1. defaults

@pytest.mark.parametrize("kind", KINDS)
def test_default_curve_matches_opensim(osim, kind):
    mine = BUILDERS[kind]()
    ref = getattr(osim, kind)()
    compare(mine, ref, grid(mine, n=6001), "default")


def test_default_properties_are_opensims(osim):
    """The properties in use of each default curve are OpenSim's (fitted ones included)."""
    fpe, fse = mc.fiber_force_length_curve(), mc.tendon_force_length_curve()
    ofpe, ofse = osim.FiberForceLengthCurve(), osim.TendonForceLengthCurve()
    assert fpe.properties["stiffness_at_one_norm_force"] == ofpe.getStiffnessAtOneNormForceInUse()
    assert fpe.properties["stiffness_at_low_force"] == ofpe.getStiffnessAtLowForceInUse()
    assert fpe.properties["curviness"] == ofpe.getCurvinessInUse()
    assert fse.properties["stiffness_at_one_norm_force"] == ofse.getStiffnessAtOneNormForceInUse()
    assert fse.properties["norm_force_at_toe_end"] == ofse.getNormForceAtToeEndInUse()
    assert fse.properties["curviness"] == ofse.getCurvinessInUse()
    fal, ofal = mc.active_force_length_curve(), osim.ActiveForceLengthCurve()
    assert fal.properties["min_norm_active_fiber_length"] == ofal.getMinActiveFiberLength()
    assert fal.properties["minimum_value"] == ofal.getMinValue()
    for kind in KINDS:
        mine = BUILDERS[kind]()
        d = getattr(osim, kind)().getCurveDomain()
        assert mine.domain == (d.get(0), d.get(1))


# --------------------------------------------------------------------------- 2. the model library

def library_muscles(path: Path):
    """The Millard2012EquilibriumMuscle elements of a .osim file, those of a
    ``<defaults>`` block left out (they are templates, not muscles)."""
    root = ET.parse(path).getroot()
    skip = {id(e) for d in root.iter("defaults") for e in d.iter()}
    return [e for e in root.iter("Millard2012EquilibriumMuscle") if id(e) not in skip]


def inverse_as_the_muscle_builds_it(osim, fv):
    """The muscle's private ForceVelocityInverseCurve (extendFinalizeFromProperties):
    its force-velocity curve's properties, both slopes at vmax half the near ones."""
    return osim.ForceVelocityInverseCurve(
        0.5 * fv.getConcentricSlopeNearVmax(), fv.getConcentricSlopeNearVmax(), fv.getIsometricSlope(),
        0.5 * fv.getEccentricSlopeNearVmax(), fv.getEccentricSlopeNearVmax(),
        fv.getMaxEccentricVelocityForceMultiplier(), fv.getConcentricCurviness(), fv.getEccentricCurviness())


def properties_in_use(osim_curve, kind: str) -> dict:
    """The properties OpenSim's curve object uses (fitted values of the optional ones included)."""
    c = osim_curve
    if kind == "ActiveForceLengthCurve":
        return dict(min_norm_active_fiber_length=c.getMinActiveFiberLength(),
                    transition_norm_fiber_length=c.getTransitionFiberLength(),
                    max_norm_active_fiber_length=c.getMaxActiveFiberLength(),
                    shallow_ascending_slope=c.getShallowAscendingSlope(), minimum_value=c.getMinValue())
    if kind == "ForceVelocityCurve":
        return dict(zip(mc._FV_NAMES, (
            c.getConcentricSlopeAtVmax(), c.getConcentricSlopeNearVmax(), c.getIsometricSlope(),
            c.getEccentricSlopeAtVmax(), c.getEccentricSlopeNearVmax(), c.getMaxEccentricVelocityForceMultiplier(),
            c.getConcentricCurviness(), c.getEccentricCurviness())))
    if kind == "FiberForceLengthCurve":
        return dict(strain_at_zero_force=c.getStrainAtZeroForce(), strain_at_one_norm_force=c.getStrainAtOneNormForce(),
                    stiffness_at_low_force=c.getStiffnessAtLowForceInUse(),
                    stiffness_at_one_norm_force=c.getStiffnessAtOneNormForceInUse(), curviness=c.getCurvinessInUse())
    if kind == "TendonForceLengthCurve":
        return dict(strain_at_one_norm_force=c.getStrainAtOneNormForce(),
                    stiffness_at_one_norm_force=c.getStiffnessAtOneNormForceInUse(),
                    norm_force_at_toe_end=c.getNormForceAtToeEndInUse(), curviness=c.getCurvinessInUse())
    raise AssertionError(kind)


#: (kind, properties in use) already compared point by point: the library repeats most curves.
SEEN: set = set()


@needs_models
@pytest.mark.parametrize("path", OSIM_FILES, ids=[str(p.relative_to(MODELS)) for p in OSIM_FILES])
def test_library_muscles_match_opensim(osim, path):
    """Every Millard2012EquilibriumMuscle of the file: curves_from_xml of its
    element against OpenSim's loaded muscle (after finalizeFromProperties,
    where the muscle adjusts its curves): the properties each curve uses, and
    the curves point by point (once per distinct set of properties)."""
    model = osim.Model(str(path))
    model.finalizeFromProperties()
    elements = {e.get("name"): e for e in library_muscles(path)}
    muscles = model.getMuscles()
    checked = 0
    for i in range(muscles.getSize()):
        mu = osim.Millard2012EquilibriumMuscle.safeDownCast(muscles.get(i))
        if mu is None:
            continue
        mine = mc.curves_from_xml(elements[mu.getName()])
        assert mine.fiber_damping == mu.getFiberDamping()
        assert mine.use_fiber_damping == mu.getUseFiberDamping()
        fv = mu.getForceVelocityCurve()
        refs = dict(ActiveForceLengthCurve=mu.getActiveForceLengthCurve(), ForceVelocityCurve=fv,
                    ForceVelocityInverseCurve=inverse_as_the_muscle_builds_it(osim, fv),
                    FiberForceLengthCurve=mu.getFiberForceLengthCurve(),
                    TendonForceLengthCurve=mu.getTendonForceLengthCurve())
        for kind in KINDS:
            curve = getattr(mine, FIELDS[kind])
            if kind != "ForceVelocityInverseCurve":
                assert curve.properties == properties_in_use(refs[kind], kind), (mu.getName(), kind)
            key = (kind, tuple(sorted(curve.properties.items())))
            if key not in SEEN:
                compare(curve, refs[kind], grid(curve, n=301), "library")
                SEEN.add(key)
        checked += 1
        MUSCLES_CHECKED.add((str(path), mu.getName()))
    assert checked == len(elements) > 0


MUSCLES_CHECKED: set = set()


# --------------------------------------------------------------------------- 3. random valid properties

unit = st.floats(0.0, 1.0)
frac = st.floats(0.001, 0.999)


@st.composite
def fal_props(draw):
    """Around the library's ranges (min 0.25-0.5, transition 0.6-0.8, max 1.6-1.9);
    about a fifth of these make a corner OpenSim refuses (both must refuse it)."""
    x0 = draw(st.floats(0.1, 0.6))
    x1 = x0 + (0.95 - x0) * draw(st.floats(0.2, 0.9))
    x3 = draw(st.floats(1.4, 2.4))
    ylow = draw(st.floats(0.0, 0.3))
    slope = (1 - ylow) / (1.0 - x1) * draw(st.floats(0.0, 0.95))
    return dict(min_norm_active_fiber_length=x0, transition_norm_fiber_length=x1, max_norm_active_fiber_length=x3,
                shallow_ascending_slope=slope, minimum_value=ylow)


@st.composite
def fv_props(draw, inverse=False):
    fmax = 1.0 + draw(st.floats(0.05, 1.5))
    lo = 1e-6 if inverse else 0.0
    dc = draw(st.floats(lo, 0.9))
    dnc = dc + (1.0 - dc) * draw(frac)
    iso = 1.0 + draw(st.floats(0.01, 20.0))
    de = (fmax - 1) * draw(st.floats(lo, 0.9))
    dne = de + (fmax - 1 - de) * draw(st.floats(0.0, 0.999))
    return dict(zip(mc._FV_NAMES, (dc, dnc, iso, de, dne, fmax, draw(unit), draw(unit))))


@st.composite
def fpe_props(draw):
    e0 = draw(st.floats(-0.5, 0.5))
    span = draw(st.floats(0.05, 1.5))
    p = dict(strain_at_zero_force=e0, strain_at_one_norm_force=e0 + span, stiffness_at_low_force=None,
             stiffness_at_one_norm_force=None, curviness=None)
    if draw(st.booleans()):
        p.update(stiffness_at_low_force=draw(frac) / span,
                 stiffness_at_one_norm_force=(1.0 + draw(st.floats(0.01, 10.0))) / span, curviness=draw(unit))
    return p


@st.composite
def fse_props(draw):
    e = draw(st.floats(0.005, 0.2))
    p = dict(strain_at_one_norm_force=e, stiffness_at_one_norm_force=None, norm_force_at_toe_end=None,
             curviness=None)
    if draw(st.booleans()):
        p.update(stiffness_at_one_norm_force=(1.0 + draw(st.floats(0.01, 5.0))) / e,
                 norm_force_at_toe_end=draw(frac), curviness=draw(unit))
    return p


STRATEGIES = dict(ActiveForceLengthCurve=fal_props(), ForceVelocityCurve=fv_props(),
                  ForceVelocityInverseCurve=fv_props(inverse=True), FiberForceLengthCurve=fpe_props(),
                  TendonForceLengthCurve=fse_props())


def agree_or_both_refuse(osim, kind, props):
    """OpenSim and nmsim both refuse the properties, or both build the curve and agree."""
    try:
        ref = opensim_curve(osim, kind, props)
    except RuntimeError:
        ref = None
    try:
        mine = build(kind, props)
    except OptionValueError as exc:
        assert ref is None, f"nmsim refuses {props} ({exc}), OpenSim builds the curve"
        assert "\n" not in str(exc)
        return False
    assert ref is not None, f"OpenSim refuses {props}, nmsim builds the curve"
    compare(mine, ref, grid(mine, n=201), "random")
    return True


@pytest.mark.parametrize("kind", KINDS)
def test_random_properties_match_opensim(osim, kind):
    built = []

    @settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow],
              database=None)
    @given(STRATEGIES[kind])
    def check(props):
        built.append(agree_or_both_refuse(osim, kind, props))

    check()
    assert sum(built) >= 0.6 * len(built), f"only {sum(built)} of {len(built)} random {kind}s were valid"


# --------------------------------------------------------------------------- 4. OpenSim's checks

INVALID = [
    ("ActiveForceLengthCurve", dict(minimum_value=-0.1), "minimum_value"),
    ("ActiveForceLengthCurve", dict(transition_norm_fiber_length=0.3), "transition_norm_fiber_length"),
    ("ActiveForceLengthCurve", dict(max_norm_active_fiber_length=1.0), "max_norm_active_fiber_length"),
    ("ActiveForceLengthCurve", dict(min_norm_active_fiber_length=-0.1), "min_norm_active_fiber_length"),
    ("ActiveForceLengthCurve", dict(shallow_ascending_slope=5.0), "shallow_ascending_slope"),
    ("ActiveForceLengthCurve", dict(shallow_ascending_slope=-0.1), "shallow_ascending_slope"),
    ("ForceVelocityCurve", dict(max_eccentric_velocity_force_multiplier=1.0),
     "max_eccentric_velocity_force_multiplier"),
    ("ForceVelocityCurve", dict(concentric_slope_at_vmax=-0.1), "concentric_slope_at_vmax"),
    ("ForceVelocityCurve", dict(concentric_slope_near_vmax=1.5), "concentric_slope_near_vmax"),
    ("ForceVelocityCurve", dict(concentric_slope_at_vmax=0.3), "concentric_slope_near_vmax"),
    ("ForceVelocityCurve", dict(isometric_slope=1.0), "isometric_slope"),
    ("ForceVelocityCurve", dict(eccentric_slope_at_vmax=0.5), "eccentric_slope_at_vmax"),
    ("ForceVelocityCurve", dict(eccentric_slope_near_vmax=0.4), "eccentric_slope_near_vmax"),
    ("ForceVelocityCurve", dict(concentric_curviness=1.1), "concentric_curviness"),
    ("ForceVelocityCurve", dict(eccentric_curviness=-0.1), "eccentric_curviness"),
    ("ForceVelocityInverseCurve", dict(concentric_slope_at_vmax=0.0), "concentric_slope_at_vmax"),
    ("ForceVelocityInverseCurve", dict(eccentric_slope_at_vmax=0.0), "eccentric_slope_at_vmax"),
    ("ForceVelocityInverseCurve", dict(concentric_slope_near_vmax=1.0), "concentric_slope_near_vmax"),
    ("FiberForceLengthCurve", dict(strain_at_one_norm_force=-0.1), "strain_at_one_norm_force"),
    ("FiberForceLengthCurve", dict(stiffness_at_low_force=0.2, stiffness_at_one_norm_force=1.0, curviness=0.5),
     "stiffness_at_one_norm_force"),
    ("FiberForceLengthCurve", dict(stiffness_at_low_force=2.0, stiffness_at_one_norm_force=5.0, curviness=0.5),
     "stiffness_at_low_force"),
    ("FiberForceLengthCurve", dict(stiffness_at_low_force=0.2, stiffness_at_one_norm_force=5.0, curviness=2.0),
     "curviness"),
    ("TendonForceLengthCurve", dict(strain_at_one_norm_force=0.0), "strain_at_one_norm_force"),
    ("TendonForceLengthCurve", dict(stiffness_at_one_norm_force=10.0, norm_force_at_toe_end=0.5, curviness=0.5),
     "stiffness_at_one_norm_force"),
    ("TendonForceLengthCurve", dict(stiffness_at_one_norm_force=30.0, norm_force_at_toe_end=1.0, curviness=0.5),
     "norm_force_at_toe_end"),
    ("TendonForceLengthCurve", dict(stiffness_at_one_norm_force=30.0, norm_force_at_toe_end=0.5, curviness=-1.0),
     "curviness"),
]


def with_defaults(kind: str, changes: dict) -> dict:
    sig = BUILDERS[kind].__wrapped__.__defaults__
    names = BUILDERS[kind].__wrapped__.__code__.co_varnames[:len(sig)]
    return {**dict(zip(names, sig)), **changes}


@pytest.mark.parametrize("kind,changes,prop", INVALID, ids=[f"{k}-{p}" for k, _, p in INVALID])
def test_invalid_properties_are_refused_like_opensim(osim, kind, changes, prop):
    props = with_defaults(kind, changes)
    with pytest.raises(RuntimeError):
        opensim_curve(osim, kind, props)
    with pytest.raises(OptionValueError) as exc:
        build(kind, props)
    msg = str(exc.value)
    assert "\n" not in msg and kind in msg and prop in msg


def test_c_shaped_corner_check(osim):
    """A property set that passes every range check but makes a corner OpenSim
    refuses (calcQuinticBezierCornerControlPoints): both refuse it."""
    props = with_defaults("ActiveForceLengthCurve", dict(min_norm_active_fiber_length=0.0,
                                                         transition_norm_fiber_length=0.9,
                                                         shallow_ascending_slope=0.0))
    refused_by_opensim = True
    try:
        opensim_curve(osim, "ActiveForceLengthCurve", props)
        refused_by_opensim = False
    except RuntimeError:
        pass
    try:
        build("ActiveForceLengthCurve", props)
        refused_by_nmsim = False
    except OptionValueError as exc:
        refused_by_nmsim = True
        assert "C-shaped" in str(exc)
    assert refused_by_opensim == refused_by_nmsim


def test_optional_properties_all_or_none():
    with pytest.raises(OptionValueError, match="all set or all empty"):
        mc.fiber_force_length_curve(stiffness_at_low_force=0.2)
    with pytest.raises(OptionValueError, match="all set or all empty"):
        mc.tendon_force_length_curve(curviness=0.5)


# --------------------------------------------------------------------------- 5. the muscle's adjustments

def muscle_xml(name="m", damping=None, rigid=None, fal=None, fv=None, fpe=None, fse=None) -> ET.Element:
    el = ET.Element("Millard2012EquilibriumMuscle", name=name)
    if damping is not None:
        ET.SubElement(el, "fiber_damping").text = repr(damping)
    if rigid is not None:
        ET.SubElement(el, "ignore_tendon_compliance").text = "true" if rigid else "false"
    for kind, props in (("ActiveForceLengthCurve", fal), ("ForceVelocityCurve", fv), ("FiberForceLengthCurve", fpe),
                        ("TendonForceLengthCurve", fse)):
        if props is not None:
            c = ET.SubElement(el, kind, name=f"{name}_{kind}")
            for k, v in props.items():
                ET.SubElement(c, k).text = "" if v is None else repr(v)
    return el


def opensim_muscle(osim, el: ET.Element):
    """The muscle of ``el`` as OpenSim loads it: a one-muscle model (path on the
    ground) written to text, read back, finalized."""
    doc = ET.Element("OpenSimDocument", Version="40000")
    model = ET.SubElement(doc, "Model", name="one")
    fs = ET.SubElement(ET.SubElement(model, "ForceSet", name="forceset"), "objects")
    mu = ET.fromstring(ET.tostring(el))
    path = ET.SubElement(mu, "GeometryPath", name="path")
    pps = ET.SubElement(ET.SubElement(path, "PathPointSet"), "objects")
    for i, y in enumerate((0.0, 0.3)):
        pp = ET.SubElement(pps, "PathPoint", name=f"p{i}")
        ET.SubElement(pp, "socket_parent_frame").text = "/ground"
        ET.SubElement(pp, "location").text = f"0 {y} 0"
    for k, v in (("max_isometric_force", "100"), ("optimal_fiber_length", "0.1"), ("tendon_slack_length", "0.2")):
        ET.SubElement(mu, k).text = v
    fs.append(mu)
    import tempfile
    with tempfile.NamedTemporaryFile("w", suffix=".osim", delete=False) as f:
        f.write(ET.tostring(doc, encoding="unicode"))
    m = osim.Model(f.name)
    Path(f.name).unlink()
    m.finalizeFromProperties()
    return m, osim.Millard2012EquilibriumMuscle.safeDownCast(m.getMuscles().get(0))


ADJUST = [
    dict(),                                              # damped (0.1): minimum_value 0, slopes at vmax 0
    dict(damping=0.0),                                   # undamped: minimum_value >= 0.1, slopes >= half near
    dict(damping=0.0009),                                # below MIN_NONZERO_DAMPING: undamped
    dict(damping=0.0, rigid=True),                       # rigid tendon: as damped
    dict(damping=0.0, fal=dict(minimum_value=0.05), fv=dict(concentric_slope_at_vmax=0.2,
                                                            eccentric_slope_at_vmax=0.02)),
    dict(damping=0.5, fal=dict(minimum_value=0.2), fv=dict(concentric_slope_at_vmax=0.2,
                                                           eccentric_slope_at_vmax=0.02)),
    dict(fpe=dict(strain_at_zero_force=0.1, stiffness_at_low_force=None, curviness=None),
         fse=dict(strain_at_one_norm_force=0.033, stiffness_at_one_norm_force=None)),
    dict(fpe=dict(stiffness_at_low_force=0.5, stiffness_at_one_norm_force=4.0, curviness=0.2),
         fse=dict(stiffness_at_one_norm_force=40.0, norm_force_at_toe_end=0.4, curviness=0.9)),
]


@pytest.mark.parametrize("case", ADJUST, ids=[str(i) for i in range(len(ADJUST))])
def test_muscle_adjusts_its_curves_like_opensim(osim, case):
    el = muscle_xml(**case)
    _, mu = opensim_muscle(osim, el)
    mine = mc.curves_from_xml(el)
    assert mine.muscle == "m"
    assert mine.fiber_damping == mu.getFiberDamping() and mine.use_fiber_damping == mu.getUseFiberDamping()
    fv = mu.getForceVelocityCurve()
    refs = dict(ActiveForceLengthCurve=mu.getActiveForceLengthCurve(), ForceVelocityCurve=fv,
                ForceVelocityInverseCurve=inverse_as_the_muscle_builds_it(osim, fv),
                FiberForceLengthCurve=mu.getFiberForceLengthCurve(),
                TendonForceLengthCurve=mu.getTendonForceLengthCurve())
    for kind in KINDS:
        compare(getattr(mine, FIELDS[kind]), refs[kind], category="adjusted")


def test_near_vmax_slope_below_sqrt_eps_is_refused(osim):
    el = muscle_xml(name="tiny", fv=dict(eccentric_slope_near_vmax=1e-9))
    with pytest.raises(Exception):
        opensim_muscle(osim, el)
    with pytest.raises(ModelFileError) as exc:
        mc.curves_from_xml(el)
    msg = str(exc.value)
    assert "\n" not in msg and "'tiny'" in msg and "eccentric_slope_near_vmax" in msg


@pytest.mark.parametrize("text", ["abc", "", "0.6abc"])
def test_bad_file_values_name_muscle_and_property(osim, text):
    """A value that is empty or not a number is one ModelFileError line naming the
    muscle and the property. OpenSim silently keeps the default instead (and reads
    a number's prefix): a deliberate departure, checked here so that it is noticed
    if OpenSim changes."""
    prop = "transition_norm_fiber_length"
    el = muscle_xml(name="vastus", fal={prop: 0.6})
    el.find(f"ActiveForceLengthCurve/{prop}").text = text
    with pytest.raises(ModelFileError) as exc:
        mc.curves_from_xml(el)
    msg = str(exc.value)
    assert "\n" not in msg and "'vastus'" in msg and f"ActiveForceLengthCurve/{prop}" in msg
    _, mu = opensim_muscle(osim, el)
    assert mu.getActiveForceLengthCurve().getTransitionFiberLength() == (0.6 if text == "0.6abc" else 0.73)


def test_invalid_file_curve_names_muscle():
    el = muscle_xml(name="soleus", fse=dict(strain_at_one_norm_force=-0.01))
    with pytest.raises(ModelFileError) as exc:
        mc.curves_from_xml(el)
    msg = str(exc.value)
    assert "\n" not in msg and "'soleus'" in msg and "TendonForceLengthCurve" in msg
    assert "strain_at_one_norm_force" in msg


# --------------------------------------------------------------------------- 6. the compiled law itself

def test_packed_array_and_offsets_evaluate_each_curve():
    c = mc.curves_from_xml(muscle_xml())
    assert c.data.flags.writeable is False
    for kind, off in zip(KINDS, c.offsets):
        curve = getattr(c, FIELDS[kind])
        assert c.data[off:off + curve.data.size].tolist() == curve.data.tolist()
        for x in curve.joints.tolist() + [curve.domain[0] - 1.0, 0.5 * sum(curve.domain), curve.domain[1] + 1.0]:
            assert mc.bezier_curve_eval(c.data, off, x) == curve.eval(x)
        assert c.data.size == sum(mc.HEADER + mc.SEGMENT * getattr(c, FIELDS[k]).n_segments for k in KINDS)


def test_nan_gives_nan_and_extrapolation_is_linear():
    fse = mc.tendon_force_length_curve()
    assert all(math.isnan(v) for v in fse.eval(math.nan))
    lo, hi = fse.domain
    k = fse.properties["stiffness_at_one_norm_force"]
    y_hi = fse(hi)
    assert fse.eval(hi + 0.5) == pytest.approx((y_hi + 0.5 * k, k, 0.0), rel=1e-15)
    assert fse.eval(lo - 0.5) == (0.0, 0.0, 0.0)


def test_shapes_and_derivative_orders():
    fal = mc.active_force_length_curve()
    x = np.linspace(0.3, 2.0, 12).reshape(3, 4)
    y, d1, d2 = fal.eval(x)
    assert y.shape == d1.shape == d2.shape == (3, 4)
    assert np.array_equal(fal(x), y) and np.array_equal(fal.derivative(x, 2), d2)
    with pytest.raises(OptionValueError):
        fal.derivative(1.0, 3)


def test_against_high_precision():
    """nmsim's two steps against 40 digits (mpmath) for every default curve: its u
    meets OpenSim's tolerance, |x(u) - x| <= UTOL (plus the rounding of one
    evaluation), and its y, dy/dx, d2y/dx2 at that u are exact to ~1e-15 of each
    order's scale (OpenSim's power form and u only to its tolerance)."""
    mp = pytest.importorskip("mpmath")
    mp.mp.dps = 40
    for kind in KINDS:
        curve = BUILDERS[kind]()
        X, Y = curve.control_points
        lo, hi = curve.domain
        scale = np.max(np.abs(np.column_stack(curve.eval(np.linspace(lo, hi, 2001)))), axis=0)
        for x in np.linspace(lo, hi, 61)[1:-1]:
            s = next(i for i in range(len(X)) if X[i, 0] <= x < X[i, 5])
            u = mc.solve_u(curve.data, mc.HEADER + mc.SEGMENT * s, x)
            assert abs(bernstein(mp, X[s], mp.mpf(u), 0) - mp.mpf(x)) <= mc.UTOL + x_rounding(X[s]), (kind, x)
            exact = exact_at_u(mp, X[s], Y[s], mp.mpf(u))
            mine = curve.eval(float(x))
            for j in range(3):
                assert abs(mine[j] - float(exact[j])) <= 1e-14 * scale[j], (kind, x, j)


def test_compare_catches_other_control_points(osim):
    """The measure and its referee are no excuse for another curve: moving one
    control point of the default active curve by 1e-9 fails the comparison."""
    good = mc.active_force_length_curve()
    data = good.data.copy()
    data[mc.HEADER + mc.SEGMENT * 2 + 7] *= 1 + 1e-9         # segment 2, second y control point
    bad = mc.BezierCurve(good.kind, good.properties, data)
    with pytest.raises(AssertionError):
        compare(bad, osim.ActiveForceLengthCurve(), grid(bad, n=501))
    compare(good, osim.ActiveForceLengthCurve(), grid(good, n=501))


def test_where_opensim_throws_nmsim_is_refereed(osim):
    """Properties hypothesis found (CI, 2026-12-21) where OpenSim's inverse force-velocity curve
    throws at x = 2.4999999975: its Newton for u stops short of its own tolerance. nmsim's
    bracketed fallback answers there, and the 30-digit referee checks it alone."""
    kind, x = "ForceVelocityInverseCurve", 2.4999999975
    props = {"concentric_slope_at_vmax": 0.5, "concentric_slope_near_vmax": 0.75, "isometric_slope": 2.0,
             "eccentric_slope_at_vmax": 0.5546393116176538, "eccentric_slope_near_vmax": 0.5546393116176538,
             "max_eccentric_velocity_force_multiplier": 2.5, "concentric_curviness": 0.0, "eccentric_curviness": 0.0}
    ref, mine = opensim_curve(osim, kind, props), build(kind, props)
    with pytest.raises(RuntimeError, match="calcU"):
        ref.calcValue(x)
    before = OPENSIM_THREW.get(("threw", kind), 0)
    compare(mine, ref, np.append(grid(mine, n=201), x), "threw")
    assert OPENSIM_THREW[("threw", kind)] > before     # x, and any grid point where OpenSim throws too
