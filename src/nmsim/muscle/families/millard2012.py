"""The Millard (2012) musculotendon unit as OpenSim 4.6's ``Millard2012EquilibriumMuscle`` computes it.

Millard M, Uchida T, Seth A, Delp SL (2013) "Flexing computational muscle:
modeling and simulation of musculotendon dynamics", J Biomech Eng 135(2):021005,
with OpenSim 4.6's implementation choices (``Millard2012EquilibriumMuscle``,
``MuscleFixedWidthPennationModel``, ``MuscleFirstOrderActivationDynamicModel``).
The curves are :mod:`nmsim.muscle.families.millard_curves` (OpenSim's quintic
Bézier curves, evaluated by :func:`~nmsim.muscle.families.millard_curves.bezier_curve_eval`).

Standalone laws; the family is not yet registered in ``dispatch.py`` (no kernel use).

Notation: ``L = lm/lo`` (normalized fiber length, lm the fiber itself, not along
the tendon); ``v = (dlm/dt)/(lo vmax)``, OpenSim's *normalized* fiber velocity
(dimensionless, -1 = shortening at vmax; NB: thelen2003's v is dL/dt in 1/s);
forces normalized by ``fo``. Lengths passed in metres are named ``lmt`` (the
path length) and ``lt`` (tendon).

Laws (Millard et al. 2013 equation numbers; OpenSim's function in brackets):

- fixed-width pennation ``lm sin(phi) = h = lo sin(phi_o)`` [calcPennationAngle],
  the fiber clamped to ``Lmin = max(SignificantReal, min_norm_active_fiber_length lo,
  h/sin(maximum_pennation_angle))`` [extendFinalizeFromProperties, clampFiberLength];
- tendon ``ft = fse(lt/ls)``, ``lt = lmt - lm cos(phi)`` [calcMuscleLengthInfo];
- eq (6) undamped, elastic tendon: ``v = fvInv((fse/cos(phi) - fpe)/(a fal))``;
- eq (8) damped: ``a fal fv(v) + fpe + beta v = fse/cos(phi)`` solved for v by
  OpenSim's Newton [calcDampedNormFiberVelocity];
- rigid tendon: ``v = cos(phi) lmt_dot/(lo vmax)`` (0 while the tendon is
  buckled), ``ft = max(a fal fv + fpe + beta v, 0) cos(phi)`` [calcFiberVelocityInfo,
  calcMuscleDynamicsInfo];
- the fiber state is clamped (v = 0, fv = 1, no fiber force) when
  ``L < Lmin`` or ``L = Lmin`` and ``v <= 0`` [isFiberStateClamped];
- first-order activation ``da/dt = (u - a)/tau``, ``tau = tau_act (0.5 + 1.5 a)``
  up, ``tau_deact/(0.5 + 1.5 a)`` down (Millard et al. 2013 eq 1, from Thelen 2003)
  [MuscleFirstOrderActivationDynamicModel::calcDerivative].

Packed row (float64, length :data:`ROW_LENGTH`): the :data:`SCALARS` (in that
order; the column indices below are derived from it), then the five packed
curves of :func:`~nmsim.muscle.families.millard_curves.curves_from_xml` at
:data:`CURVE_BASE` (their offsets within the row: :data:`OFF_FAL`, ...). Built
by :func:`row_from_xml`. Functions compiled with ``error_model="numpy"``:
nothing raises inside; failures are flags.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from nmsim.muscle.families.millard_curves import (MIN_NONZERO_DAMPING, SIGNIFICANT_REAL, SIMTK_EPS,
                                                  bezier_curve_eval, curves_from_xml)

#: The scalar head of the packed row, in order: (name, unit, meaning). Derived
#: entries (marked "derived") are computed at pack time with OpenSim's arithmetic.
SCALARS = (
    ("max_isometric_force", "N", "fo"),
    ("optimal_fiber_length", "m", "lo"),
    ("tendon_slack_length", "m", "ls"),
    ("pennation_angle_at_optimal", "rad", "phi_o"),
    ("max_contraction_velocity", "lo/s", "vmax"),
    ("activation_time_constant", "s", "tau_act (OpenSim default 0.01)"),
    ("deactivation_time_constant", "s", "tau_deact (default 0.04)"),
    ("minimum_activation", "-", "a_min (default 0.01)"),
    ("maximum_pennation_angle", "rad", "default acos(0.1)"),
    ("fiber_damping", "-", "beta, set to 0 below 0.001 (the undamped model)"),
    ("ignore_tendon_compliance", "0/1", "rigid tendon"),
    ("ignore_activation_dynamics", "0/1", "a = clamped excitation"),
    ("parallelogram_height", "m", "derived: lo sin(phi_o)"),
    ("max_sin_pennation", "-", "derived: sin(maximum_pennation_angle)"),
    ("pennation_min_fiber_length", "m", "derived: h/sin(max pennation), or 0.01 lo"),
    ("pennation_min_fiber_length_along_tendon", "m", "derived: the above times cos(max pennation)"),
    ("min_fiber_length", "m", "derived: the muscle's clamp, max(SignificantReal, Lmin_active lo, the above)"),
)
_NAMES = [s[0] for s in SCALARS]
(FO, LO, LS, PENNATION, VMAX, TAU_ACT, TAU_DEACT, A_MIN, MAX_PENNATION, BETA, RIGID, NO_ACT_DYN,
 HEIGHT, MAX_SIN, PEN_LMIN, PEN_LMIN_AT, LMIN) = (_NAMES.index(k) for k in (
    "max_isometric_force", "optimal_fiber_length", "tendon_slack_length", "pennation_angle_at_optimal",
    "max_contraction_velocity", "activation_time_constant", "deactivation_time_constant",
    "minimum_activation", "maximum_pennation_angle", "fiber_damping", "ignore_tendon_compliance",
    "ignore_activation_dynamics", "parallelogram_height", "max_sin_pennation",
    "pennation_min_fiber_length", "pennation_min_fiber_length_along_tendon", "min_fiber_length"))
CURVE_BASE = len(SCALARS)
#: offsets in the row of the five curves (segment counts 5, 4, 4, 2, 2 are fixed
#: by OpenSim's factory, so every muscle's row has the same length)
OFF_FAL, OFF_FV, OFF_FVINV, OFF_FPE, OFF_FSE = (CURVE_BASE + o for o in (0, 1067, 1922, 2777, 3208))
ROW_LENGTH = CURVE_BASE + 3639

#: calcDampedNormFiberVelocity: Newton's iteration cap and its tolerance 1e-10 fo (N),
#: at least 100 SignificantReal.
DAMPED_MAX_ITER: int = 20
DAMPED_TOL: float = 1e-10

_KW = dict(cache=True, error_model="numpy")


# ---------------------------------------------------------------- packing
def _text(el, name, default):
    child = el.find(name)
    if child is None or not (child.text or "").strip():
        return default
    return child.text.strip()


def row_from_xml(muscle_element) -> np.ndarray:
    """The packed row of a ``Millard2012EquilibriumMuscle`` element (an
    ``xml.etree.ElementTree.Element``): its properties (absent: OpenSim 4.6's
    defaults), adjusted as extendFinalizeFromProperties adjusts them (fiber
    damping below 0.001 becomes 0), and its curves (:func:`curves_from_xml`).

    >>> import xml.etree.ElementTree as ET
    >>> p = row_from_xml(ET.fromstring('<Millard2012EquilibriumMuscle name="m"/>'))   # all defaults
    >>> p.shape == (ROW_LENGTH,), round(min_fiber_length(p), 4)      # the active curve's minimum
    (True, 0.4441)
    >>> v, fv, fm_at, ft, clamped, ok = fiber_state(1.0, 1.0, 0.1 + 0.2 * 1.049, 0.0, p)
    >>> round(ft, 6), ok, clamped      # tendon at its strain of one fo: the fiber lengthens
    (1.0, True, False)
    """
    c = curves_from_xml(muscle_element)
    f = lambda name, d: float(_text(muscle_element, name, d))  # noqa: E731
    b = lambda name: _text(muscle_element, name, "false").lower() == "true"  # noqa: E731
    fo, lo, ls = f("max_isometric_force", 1000.0), f("optimal_fiber_length", 0.1), f("tendon_slack_length", 0.2)
    phi_o = f("pennation_angle_at_optimal", 0.0)
    max_pen = f("maximum_pennation_angle", math.acos(0.1))
    # MuscleFixedWidthPennationModel::extendFinalizeFromProperties
    h = lo * math.sin(phi_o)
    max_sin = math.sin(max_pen)
    pen_lmin = h / max_sin if max_pen > SIGNIFICANT_REAL else lo * 0.01
    pen_lmin_at = pen_lmin * math.cos(max_pen)
    lmin = max(SIGNIFICANT_REAL, max(c.active_force_length.properties["min_norm_active_fiber_length"] * lo,
                                     pen_lmin))
    vals = dict(max_isometric_force=fo, optimal_fiber_length=lo, tendon_slack_length=ls,
                pennation_angle_at_optimal=phi_o, max_contraction_velocity=f("max_contraction_velocity", 10.0),
                activation_time_constant=f("activation_time_constant", 0.01),
                deactivation_time_constant=f("deactivation_time_constant", 0.04),
                minimum_activation=f("minimum_activation", 0.01), maximum_pennation_angle=max_pen,
                fiber_damping=c.fiber_damping, ignore_tendon_compliance=float(c.ignore_tendon_compliance),
                ignore_activation_dynamics=float(b("ignore_activation_dynamics")),
                parallelogram_height=h, max_sin_pennation=max_sin, pennation_min_fiber_length=pen_lmin,
                pennation_min_fiber_length_along_tendon=pen_lmin_at, min_fiber_length=lmin)
    assert tuple(c.offsets) == tuple(o - CURVE_BASE for o in (OFF_FAL, OFF_FV, OFF_FVINV, OFF_FPE, OFF_FSE))
    row = np.empty(ROW_LENGTH)
    row[:CURVE_BASE] = [vals[k] for k in _NAMES]
    row[CURVE_BASE:] = c.data
    return row


# ---------------------------------------------------------------- fixed-width pennation
@njit(inline="always", **_KW)
def min_fiber_length(p):
    """The muscle's minimum fiber length / lo (dimensionless): ``max(SignificantReal,
    min_norm_active_fiber_length lo, h/sin(maximum_pennation_angle))/lo``
    (Millard2012EquilibriumMuscle::getMinimumFiberLength)."""
    return p[LMIN] / p[LO]


@njit(inline="always", **_KW)
def pennation_angle_m(lm, p):
    """Pennation angle (rad) at fiber length ``lm`` (m), MuscleFixedWidthPennationModel::
    calcPennationAngle: 0 if phi_o <= SimTK::Eps; ``asin(h/lm)`` while lm is above the
    pennation model's minimum and ``h/lm < sin(maximum_pennation_angle)``, else the maximum."""
    if not p[PENNATION] > SIMTK_EPS:
        return 0.0
    if lm > p[PEN_LMIN]:
        s = p[HEIGHT] / lm
        return math.asin(s) if s < p[MAX_SIN] else p[MAX_PENNATION]
    return p[MAX_PENNATION]


@njit(inline="always", **_KW)
def geometry(L, lmt, p):
    """Length state (calcMuscleLengthInfo, elastic tendon): ``(Lc, phi, cos phi,
    lm cos phi (m), lt (m))`` with the clamped fiber ``Lc = max(L lo, lmin)/lo``
    (clampFiberLength) and ``lt = lmt - lm cos(phi)`` (calcTendonLength)."""
    lm = max(L * p[LO], p[LMIN])
    phi = pennation_angle_m(lm, p)
    c = math.cos(phi)
    at = lm * c
    return lm / p[LO], phi, c, at, lmt - at


@njit(inline="always", **_KW)
def rigid_fiber_length(lmt, p):
    """Normalized fiber length with an inextensible tendon (lt = ls):
    MuscleFixedWidthPennationModel::calcFiberLength, ``sqrt(h^2 + (lmt - ls)^2)``
    when ``lmt - ls`` reaches the pennation model's minimum along the tendon, else
    that model's minimum fiber length; then clampFiberLength."""
    at = lmt - p[LS]
    if at >= p[PEN_LMIN_AT]:
        lm = math.sqrt(p[HEIGHT] * p[HEIGHT] + at * at)
    else:
        lm = p[PEN_LMIN]
    return max(lm, p[LMIN]) / p[LO]


# ---------------------------------------------------------------- curves
@njit(inline="always", **_KW)
def tendon_force_multiplier(lt, p):
    """``(fse, dfse/d(lt/ls))`` (dimensionless) at tendon length lt (m): the
    TendonForceLengthCurve at ``lt/ls`` (calcFiberVelocityInfo)."""
    y, dy, _ = bezier_curve_eval(p, OFF_FSE, lt / p[LS])
    return y, dy


@njit(inline="always", **_KW)
def fiber_force_length(Lc, p):
    """``(fal, fpe)`` at the clamped normalized fiber length (calcMuscleLengthInfo)."""
    return bezier_curve_eval(p, OFF_FAL, Lc)[0], bezier_curve_eval(p, OFF_FPE, Lc)[0]


@njit(inline="always", **_KW)
def clamp_activation(a, p):
    """MuscleFirstOrderActivationDynamicModel::clampActivation: a in [minimum_activation, 1]."""
    return min(max(a, p[A_MIN]), 1.0)


# ---------------------------------------------------------------- fiber velocity
@njit(**_KW)
def damped_fiber_velocity(a, fal, fpe, fse, c, p):
    """The damped equilibrium (Millard et al. 2013 eq 8) solved for the
    normalized fiber velocity v, as OpenSim 4.6's calcDampedNormFiberVelocity:
    ``fo (a fal fv(v) + fpe + beta v) cos(phi) - fo fse = err`` (N). Start:
    ``fvInv((fse/max(c, .01) - fpe)/(max(a, .01) max(fal, .01)))`` clamped to
    [-1, 1]; Newton until ``|err| <= max(1e-10 fo, 100 SignificantReal)`` or 20
    iterations. Returns ``(v, fv, err, converged)``; not converged: v = -1 and fv
    the last evaluated (OpenSim then throws; here it is the flag). OpenSim's
    random perturbation when the slope vanishes (|d err/dv| < SignificantReal,
    impossible for beta >= 0.001 and cos(phi) > 1e-13) is replaced by no step."""
    fo = p[FO]
    beta = p[BETA]
    tol = max(DAMPED_TOL * fo, SIGNIFICANT_REAL * 100.0)
    fv = (fse / max(c, 0.01) - fpe) / (max(a, 0.01) * max(fal, 0.01))
    v = bezier_curve_eval(p, OFF_FVINV, fv)[0]
    v = min(max(v, -1.0), 1.0)
    err = 1.0e10
    it = 0
    while abs(err) > tol and it < DAMPED_MAX_ITER:
        fv, dfv, _ = bezier_curve_eval(p, OFF_FV, v)
        fm = fo * (a * fal * fv) + (fo * fpe + fo * beta * v)
        err = fm * c - fse * fo
        derr = fo * (a * fal * dfv + beta) * c
        if abs(err) > tol and abs(derr) > SIGNIFICANT_REAL:
            v = v + (-err / derr)
        it += 1
    ok = abs(err) <= tol
    if not ok:
        v = -1.0
    return v, fv, err, ok


@njit(inline="always", **_KW)
def undamped_fiber_velocity(a, fal, fpe, fse, c, p):
    """Millard et al. 2013 eq 6 (elastic tendon, no damping), OpenSim's
    calcUndampedFiberForceVelocityMultiplier and the ForceVelocityInverseCurve:
    ``fv = (fse/cos(phi) - fpe)/(a fal)``, ``v = fvInv(fv)``. Returns ``(v, fv, ok)``;
    ok is False where OpenSim's checks throw (cos(phi), a or fal not above
    SignificantReal), and then v, fv are NaN."""
    if not (c > SIGNIFICANT_REAL and a > SIGNIFICANT_REAL and fal > SIGNIFICANT_REAL):
        return math.nan, math.nan, False
    fv = (fse / c - fpe) / (a * fal)
    return bezier_curve_eval(p, OFF_FVINV, fv)[0], fv, True


@njit(**_KW)
def fiber_state(L, a, lmt, lmt_dot, p):
    """The whole velocity and force state of OpenSim 4.6's calcFiberVelocityInfo and
    calcMuscleDynamicsInfo at fiber length L (/lo; ignored with a rigid tendon,
    where :func:`rigid_fiber_length` gives it), activation a (clamped to
    [minimum_activation, 1]), path length lmt (m) and lengthening speed lmt_dot
    (m/s, used by the rigid tendon only). Returns ``(v, fv, fm_at, ft, clamped,
    converged)``: v the normalized fiber velocity (dimensionless; OpenSim's
    getFiberVelocity = v lo vmax), fv the force-velocity multiplier, fm_at the
    fiber force along the tendon / fo (active + passive elastic + damping, times
    cos phi; 0 when clamped; floored at 0 with a rigid tendon), ft the tendon
    force / fo (fse(lt/ls) for an elastic tendon, fm_at for a rigid one),
    clamped (isFiberStateClamped) and converged (False only where OpenSim throws:
    damped Newton not converged, or the undamped singularity checks)."""
    a = clamp_activation(a, p)
    rigid = p[RIGID] != 0.0
    if rigid:
        L = rigid_fiber_length(lmt, p)
    Lc, _, c, _, lt = geometry(L, lmt, p)
    lm = max(L * p[LO], p[LMIN])
    fal, fpe = fiber_force_length(Lc, p)
    ok = True
    fse = 0.0
    if rigid:
        if lt < p[LS] - SIGNIFICANT_REAL:
            v, fv = 0.0, 1.0
        else:
            # calcFiberVelocity(cos, lmt_dot, 0) = cos(phi) (lmt_dot - 0)
            v = c * lmt_dot / (p[LO] * p[VMAX])
            fv = bezier_curve_eval(p, OFF_FV, v)[0]
    else:
        fse, _ = tendon_force_multiplier(lt, p)
        if p[BETA] >= MIN_NONZERO_DAMPING:
            v, fv, _, ok = damped_fiber_velocity(a, fal, fpe, fse, c, p)
        else:
            v, fv, ok = undamped_fiber_velocity(a, fal, fpe, fse, c, p)
    # isFiberStateClamped on the clamped length (so ``lm < lmin`` never holds)
    dlce = v * p[LO] * p[VMAX]
    clamped = (lm <= p[LMIN] and dlce <= 0.0) or lm < p[LMIN]
    fm_at = 0.0
    if clamped:
        v, fv = 0.0, 1.0
    else:
        fm = a * fal * fv + fpe + p[BETA] * v
        if rigid and fm < 0.0:
            fm = 0.0
        fm_at = fm * c
    return v, fv, fm_at, (fm_at if rigid else fse), clamped, ok


# ---------------------------------------------------------------- activation dynamics
@njit(inline="always", **_KW)
def activation_rate(u, a, p):
    """da/dt (1/s), MuscleFirstOrderActivationDynamicModel::calcDerivative as
    Millard2012EquilibriumMuscle::getActivationDerivative calls it: 0 with
    ignore_activation_dynamics; else a clamped to [minimum_activation, 1],
    ``tau = tau_act (0.5 + 1.5 a)`` if ``u > a``, else ``tau_deact/(0.5 + 1.5 a)``,
    ``(u - a)/tau`` (u, the excitation, not clamped: OpenSim's min_control does that)."""
    if p[NO_ACT_DYN] != 0.0:
        return 0.0
    a = clamp_activation(a, p)
    if u > a:
        tau = p[TAU_ACT] * (0.5 + 1.5 * a)
    else:
        tau = p[TAU_DEACT] / (0.5 + 1.5 * a)
    return (u - a) / tau


# ---------------------------------------------------------------- force envelope
@njit(**_KW)
def envelope(L, v, p):
    """Tendon-direction fiber forces / fo at the fiber state (L, v) (v normalized,
    as in :func:`fiber_state`): ``(fbar_min, fbar_max, fbar_passive, fbar_active)``
    = ``((a_min fal fv(v) + fpe + beta v) cos(phi), (fal fv(v) + fpe + beta v) cos(phi),
    (fpe + beta v) cos(phi), fbar_max - fbar_passive)``, the force-velocity curve
    taken forward (the damped model's fv; a_min = minimum_activation). A clamped
    fiber state (isFiberStateClamped: at the minimum length, not lengthening)
    carries nothing: all 0. With a rigid tendon
    the fiber force is floored at 0, as calcMuscleDynamicsInfo does."""
    lm = max(L * p[LO], p[LMIN])
    if lm <= p[LMIN] and v <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    Lc = lm / p[LO]
    c = math.cos(pennation_angle_m(lm, p))
    fal, fpe = fiber_force_length(Lc, p)
    fv = bezier_curve_eval(p, OFF_FV, v)[0]
    pas = fpe + p[BETA] * v
    f_lo = p[A_MIN] * fal * fv + pas
    f_hi = fal * fv + pas
    if p[RIGID] != 0.0:
        f_lo, f_hi, pas = max(f_lo, 0.0), max(f_hi, 0.0), max(pas, 0.0)
    return f_lo * c, f_hi * c, pas * c, (f_hi - pas) * c
