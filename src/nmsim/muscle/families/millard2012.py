"""The Millard (2012) musculotendon unit as OpenSim 4.6's ``Millard2012EquilibriumMuscle`` computes it.

Millard M, Uchida T, Seth A, Delp SL (2013) "Flexing computational muscle:
modeling and simulation of musculotendon dynamics", J Biomech Eng 135(2):021005,
with OpenSim 4.6's implementation choices (``Millard2012EquilibriumMuscle``,
``MuscleFixedWidthPennationModel``, ``MuscleFirstOrderActivationDynamicModel``).
The curves are :mod:`nmsim.muscle.families.millard_curves` (OpenSim's quintic
Bézier curves, evaluated by :func:`~nmsim.muscle.families.millard_curves.bezier_curve_eval`).

The family ``millard2012`` of model files (:class:`Millard2012`), registered in
:mod:`nmsim.muscle.families.dispatch`: its model-file parameters are OpenSim's
property names (:attr:`Millard2012.parameters`), the packed kernel row is
derived from them at pack time (:func:`row_from_params`).

Two notations, each function saying which it takes:

- OpenSim's (the functions that mirror OpenSim's own, :func:`fiber_state`,
  :func:`damped_fiber_velocity`, :func:`undamped_fiber_velocity`):
  ``v = (dlm/dt)/(lo vmax)``, OpenSim's *normalized* fiber velocity
  (dimensionless, -1 = shortening at vmax);
- the kernel's (the contract of :mod:`~nmsim.muscle.families.dispatch`:
  :func:`fiber_velocity`, :func:`envelope`, :func:`activation_for_velocity`,
  :func:`wanted_velocity`, :func:`rigid_tendon_state`, ...): ``v = dL/dt``
  in 1/s, as thelen2003's, i.e. ``vmax`` times OpenSim's normalized velocity.

Everywhere ``L = lm/lo`` (normalized fiber length, lm the fiber itself, not
along the tendon) and forces are normalized by ``fo``. Lengths passed in metres
are named ``lmt`` (the path length) and ``lt`` (tendon).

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
  calcMuscleDynamicsInfo]. In the kernel such a fiber has no state: its length is
  the path's (:func:`rigid_fiber_length`, which the integrators set), and its force
  is algebraic in the activation and the path's speed (:func:`output_force`,
  :func:`wanted_activation`);
- the fiber state is clamped (v = 0, fv = 1, no fiber force) when
  ``L < Lmin`` or ``L = Lmin`` and ``v <= 0`` [isFiberStateClamped];
- first-order activation ``da/dt = (u - a)/tau``, ``tau = tau_act (0.5 + 1.5 a)``
  up, ``tau_deact/(0.5 + 1.5 a)`` down (Millard et al. 2013 eq 1, from Thelen 2003)
  [MuscleFirstOrderActivationDynamicModel::calcDerivative]: the same model as
  thelen2003's, whose compiled laws this family calls (same columns, asserted).

Packed row (float64, length :data:`ROW_LENGTH`): the :data:`SCALARS` (in that
order; the column indices below are derived from it), then the five packed
curves of :func:`~nmsim.muscle.families.millard_curves.curves_from_properties` at
:data:`CURVE_BASE` (their offsets within the row: :data:`OFF_FAL`, ...). Built
by :func:`row_from_params` (from a model file's parameters) or
:func:`row_from_xml` (from an .osim element, through the same code). Functions
compiled with ``error_model="numpy"``: nothing raises inside; failures are
flags, or NaN in the kernel's laws (the run then stops on a non-finite state).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit

from nmsim.errors import ModelFileError
from nmsim.muscle.families import equilibrium as _eq
from nmsim.muscle.families import thelen2003 as _th
from nmsim.muscle.families.base import MuscleFamily, Parameter
from nmsim.muscle.families.millard_curves import (CURVE_DEFAULTS, MIN_NONZERO_DAMPING, SIGNIFICANT_REAL,
                                                  SIMTK_EPS, bezier_curve_eval, curve_inverse, curve_limits,
                                                  curve_properties_from_xml, curves_from_properties)

#: The scalar head of the packed row, in order: (name, unit, meaning). Derived
#: entries (marked "derived") are computed at pack time with OpenSim's arithmetic.
#: The activation columns (5, 6, 15) are thelen2003's: both families integrate
#: OpenSim's MuscleFirstOrderActivationDynamicModel with thelen2003's laws.
SCALARS = (
    ("max_isometric_force", "N", "fo"),
    ("optimal_fiber_length", "m", "lo"),
    ("tendon_slack_length", "m", "ls"),
    ("pennation_angle_at_optimal", "rad", "phi_o"),
    ("max_contraction_velocity", "lo/s", "vmax"),
    ("activation_time_constant", "s", "tau_act (OpenSim default 0.01)"),
    ("deactivation_time_constant", "s", "tau_deact (default 0.04)"),
    ("maximum_pennation_angle", "rad", "default acos(0.1)"),
    ("fiber_damping", "-", "beta, set to 0 below 0.001 (the undamped model)"),
    ("ignore_tendon_compliance", "0/1", "rigid tendon"),
    ("ignore_activation_dynamics", "0/1", "a = clamped excitation"),
    ("parallelogram_height", "m", "derived: lo sin(phi_o)"),
    ("max_sin_pennation", "-", "derived: sin(maximum_pennation_angle)"),
    ("pennation_min_fiber_length", "m", "derived: h/sin(max pennation), or 0.01 lo"),
    ("pennation_min_fiber_length_along_tendon", "m", "derived: the above times cos(max pennation)"),
    ("minimum_activation", "-", "a_min (default 0.01)"),
    ("min_fiber_length", "m", "derived: the muscle's clamp, max(SignificantReal, Lmin_active lo, the above)"),
    ("tendon_slack_stiffness", "-", "derived: d fse/d(lt/ls) at the toe's foot (tendon_slack_stiffness)"),
)
_NAMES = [s[0] for s in SCALARS]
(FO, LO, LS, PENNATION, VMAX, TAU_ACT, TAU_DEACT, A_MIN, MAX_PENNATION, BETA, RIGID, NO_ACT_DYN,
 HEIGHT, MAX_SIN, PEN_LMIN, PEN_LMIN_AT, LMIN, K_SLACK) = (_NAMES.index(k) for k in (
    "max_isometric_force", "optimal_fiber_length", "tendon_slack_length", "pennation_angle_at_optimal",
    "max_contraction_velocity", "activation_time_constant", "deactivation_time_constant",
    "minimum_activation", "maximum_pennation_angle", "fiber_damping", "ignore_tendon_compliance",
    "ignore_activation_dynamics", "parallelogram_height", "max_sin_pennation",
    "pennation_min_fiber_length", "pennation_min_fiber_length_along_tendon", "min_fiber_length",
    "tendon_slack_stiffness"))
assert (TAU_ACT, TAU_DEACT, A_MIN) == (_th.TAU_ACT, _th.TAU_DEACT, _th.A_MIN_P), \
    "millard2012 calls thelen2003's activation laws: the activation columns must be the same"
CURVE_BASE = len(SCALARS)
#: offsets in the row of the five curves (segment counts 5, 4, 4, 2, 2 are fixed
#: by OpenSim's factory, so every muscle's row has the same length). numpy integers, not
#: Python ints: numba types a Python int constant argument as a literal and compiles the
#: curve evaluation once per offset (five times); an np.int64 is a plain int64.
OFF_FAL, OFF_FV, OFF_FVINV, OFF_FPE, OFF_FSE = (np.int64(CURVE_BASE + o) for o in (0, 1067, 1922, 2777, 3208))
ROW_LENGTH = CURVE_BASE + 3639

#: calcDampedNormFiberVelocity: Newton's iteration cap and its tolerance 1e-10 fo (N),
#: at least 100 SignificantReal.
DAMPED_MAX_ITER: int = 20
DAMPED_TOL: float = 1e-10

_KW = dict(cache=True, error_model="numpy")


# ---------------------------------------------------------------- the family's model-file parameters
#: The curve elements whose properties are parameters, in order (OpenSim's class names).
CURVES = ("ActiveForceLengthCurve", "ForceVelocityCurve", "FiberForceLengthCurve", "TendonForceLengthCurve")


def curve_key(kind: str, prop: str) -> str:
    """The model-file key of the property ``prop`` of OpenSim's curve element
    ``kind``: ``"<kind>_<prop>"``, e.g. ``TendonForceLengthCurve_strain_at_one_norm_force``
    (flat, since the fiber and the tendon curves share property names).

    >>> curve_key("TendonForceLengthCurve", "curviness")
    'TendonForceLengthCurve_curviness'
    """
    return f"{kind}_{prop}"


def _curve_parameters() -> dict:
    out = {}
    for kind in CURVES:
        for prop, default in CURVE_DEFAULTS[kind].items():
            out[curve_key(kind, prop)] = Parameter(
                "-", f"{kind}/{prop} (OpenSim's property; dimensionless)" + (
                    "; optional: absent, OpenSim's fitted value (all of the curve's optional "
                    "properties are given, or none)" if default is None else ""),
                default, positive=False, optional=default is None)
    return out


class Millard2012(MuscleFamily):
    """Millard et al. (2013) with OpenSim 4.6's choices
    (``Millard2012EquilibriumMuscle``). The parameters carry OpenSim's property
    names and defaults; the curves' properties are ``<curve class>_<property>``
    (:func:`curve_key`). The first three are the contract's shared columns (fo,
    lo, ls). The packed row is not these parameters but
    :func:`row_from_params` of them (the Bézier control points of the curves).

    >>> Millard2012.parameter_names()[:3]
    ('max_isometric_force', 'optimal_fiber_length', 'tendon_slack_length')
    >>> Millard2012.parameters["TendonForceLengthCurve_strain_at_one_norm_force"].default
    0.049
    """

    name = "millard2012"
    citation = ("Millard M, Uchida T, Seth A, Delp SL (2013) J Biomech Eng 135(2):021005; as implemented "
                "by OpenSim 4.6 Millard2012EquilibriumMuscle")
    parameters = {
        # OpenSim's shared Muscle properties, declared once (thelen2003's)
        **{k: _th.Thelen2003.parameters[k] for k in ("max_isometric_force", "optimal_fiber_length",
                                                     "tendon_slack_length", "pennation_angle_at_optimal")},
        "max_contraction_velocity": Parameter("lo/s", "maximal contraction velocity vmax", 10.0),
        "activation_time_constant": Parameter("s", "activation time constant", 0.01),
        "deactivation_time_constant": Parameter("s", "deactivation time constant", 0.04),
        "minimum_activation": Parameter("-", "minimal activation (at least 0.01 for the undamped model)", 0.01,
                                        positive=False),
        "maximum_pennation_angle": Parameter("rad", "maximal pennation angle (sets a minimal fiber length)",
                                             math.acos(0.1)),
        "fiber_damping": Parameter("-", "fiber damping beta (/fo per lo vmax; below 0.001: the undamped "
                                        "model, Millard et al. 2013 eq 6 instead of eq 8)", 0.1, positive=False),
        "ignore_tendon_compliance": Parameter("0/1", "1: a rigid tendon (OpenSim's ignore_tendon_compliance; "
                                                     "the fiber has no state, its force is algebraic in the "
                                                     "activation and the path's speed)", 0.0, positive=False),
        "ignore_activation_dynamics": Parameter("0/1", "1: no activation dynamics (OpenSim's "
                                                       "ignore_activation_dynamics; the activation is the "
                                                       "excitation clamped to [minimum_activation, 1])", 0.0,
                                                positive=False),
        **_curve_parameters(),
    }

    @classmethod
    def packed_row(cls, params: dict, name: str = "(unnamed)") -> np.ndarray:
        """The kernel row of the muscle ``name``: :func:`row_from_params`, remembered for
        the same parameters and name (a pure function of them: a model rebuilt by
        ``Model.replace``, or packed and checked again, does not build its Bezier curves
        again); a fresh copy each call."""
        return _remembered_row(tuple(sorted((str(k), float(v)) for k, v in dict(params).items())), name).copy()


@functools.lru_cache(maxsize=2048)
def _remembered_row(items: tuple, name: str) -> np.ndarray:
    row = row_from_params(dict(items), name)
    row.setflags(write=False)
    return row


# ---------------------------------------------------------------- packing
#: OpenSim 4.6's defaults of the three properties a model file must give (an
#: .osim element may leave them out).
_OPENSIM_SHARED_DEFAULTS = dict(max_isometric_force=1000.0, optimal_fiber_length=0.1, tendon_slack_length=0.2)
#: The muscle's switches (0 or 1), read by :func:`row_from_params`; both are also family
#: parameters, and the kernel honours both (:func:`tendon_is_rigid`, :func:`activation_step`).
FLAGS = ("ignore_tendon_compliance", "ignore_activation_dynamics")


def _text(el, name):
    child = el.find(name)
    if child is None or not (child.text or "").strip():
        return None
    return child.text.strip()


def params_from_xml(muscle_element) -> dict:
    """The parameters (:attr:`Millard2012.parameters`' keys, and :data:`FLAGS`
    as 0/1) that a ``Millard2012EquilibriumMuscle`` element (an
    ``xml.etree.ElementTree.Element``) gives: its properties, absent ones at
    OpenSim 4.6's defaults, the curves' optional properties absent where the
    file leaves them empty (:func:`~nmsim.muscle.families.millard_curves.curve_properties_from_xml`).
    A value that is not a number is one :class:`~nmsim.errors.ModelFileError` line."""
    name = muscle_element.get("name") or "(unnamed)"
    out = {}
    for key, par in Millard2012.parameters.items():
        if key.split("_")[0] in CURVES or key in FLAGS:
            continue
        text = _text(muscle_element, key)
        try:
            out[key] = float(text) if text is not None else (
                par.default if par.default is not None else _OPENSIM_SHARED_DEFAULTS[key])
        except ValueError:
            raise ModelFileError(f"muscle {name!r}: {key} must be a number, got {text!r}") from None
    for flag in FLAGS:
        out[flag] = float((_text(muscle_element, flag) or "false").lower() == "true")
    props = curve_properties_from_xml(muscle_element)
    for kind in CURVES:
        for prop, value in props[kind].items():
            if value is not None:
                out[curve_key(kind, prop)] = value
    return out


def row_from_params(params: dict, name: str = "(unnamed)") -> np.ndarray:
    """The packed row of a muscle from its parameters (a dict with
    :attr:`Millard2012.parameters`' keys; absent ones take the family's
    defaults, optional curve properties absent are OpenSim's fitted values; and
    optionally :data:`FLAGS`, 0 or 1, default 0), adjusted as
    Millard2012EquilibriumMuscle::extendFinalizeFromProperties adjusts them
    (fiber damping below 0.001 becomes 0; the curves' adjustments of
    :func:`~nmsim.muscle.families.millard_curves.muscle_curve_properties`), with
    OpenSim's checks (one :class:`~nmsim.errors.ModelFileError` line naming
    the muscle ``name``, e.g. the undamped model's ``minimum_activation >= 0.01``).

    >>> p = row_from_params(dict(max_isometric_force=1000.0, optimal_fiber_length=0.1,
    ...                          tendon_slack_length=0.2))
    >>> p.shape == (ROW_LENGTH,), round(min_fiber_length(p), 4)      # the active curve's minimum
    (True, 0.4441)
    >>> v, fv, fm_at, ft, clamped, ok = fiber_state(1.0, 1.0, 0.1 + 0.2 * 1.049, 0.0, p)
    >>> round(ft, 6), ok, clamped      # tendon at its strain of one fo: the fiber lengthens
    (1.0, True, False)
    """
    pars = Millard2012.parameters
    where = f"muscle {name!r}"
    unknown = sorted(set(params) - set(pars) - set(FLAGS))
    if unknown:
        raise ModelFileError(f"{where}: unknown millard2012 parameter {unknown[0]!r}")

    def value(key):
        v = params.get(key)
        if v is None:
            v = pars[key].default
        if v is None:
            raise ModelFileError(f"{where}: {key} is required (family millard2012)")
        return float(v)

    for flag in FLAGS:
        if float(params.get(flag, 0.0) or 0.0) not in (0.0, 1.0):
            raise ModelFileError(f"{where}: {flag} must be 0 or 1, got {params[flag]!r}")
    rigid = bool(params.get("ignore_tendon_compliance", 0.0))
    props = {kind: {prop: params.get(curve_key(kind, prop), default)
                    for prop, default in CURVE_DEFAULTS[kind].items()} for kind in CURVES}
    props["muscle"] = dict(fiber_damping=value("fiber_damping"), ignore_tendon_compliance=rigid)
    c = curves_from_properties(props, name)
    fo, lo, ls = value("max_isometric_force"), value("optimal_fiber_length"), value("tendon_slack_length")
    phi_o, max_pen, a_min = value("pennation_angle_at_optimal"), value("maximum_pennation_angle"), \
        value("minimum_activation")
    if not rigid and not c.use_fiber_damping and not a_min >= 0.01:
        raise ModelFileError(f"{where}: minimum_activation = {a_min!r} must be >= 0.01 for the undamped model "
                             f"with an elastic tendon (OpenSim's check: eq 6 divides by the activation)")
    # MuscleFixedWidthPennationModel::extendFinalizeFromProperties
    h = lo * math.sin(phi_o)
    max_sin = math.sin(max_pen)
    pen_lmin = h / max_sin if max_pen > SIGNIFICANT_REAL else lo * 0.01
    pen_lmin_at = pen_lmin * math.cos(max_pen)
    lmin = max(SIGNIFICANT_REAL, max(c.active_force_length.properties["min_norm_active_fiber_length"] * lo,
                                     pen_lmin))
    vals = dict(max_isometric_force=fo, optimal_fiber_length=lo, tendon_slack_length=ls,
                pennation_angle_at_optimal=phi_o, max_contraction_velocity=value("max_contraction_velocity"),
                activation_time_constant=value("activation_time_constant"),
                deactivation_time_constant=value("deactivation_time_constant"),
                minimum_activation=a_min, maximum_pennation_angle=max_pen,
                fiber_damping=c.fiber_damping, ignore_tendon_compliance=float(rigid),
                ignore_activation_dynamics=float(bool(params.get("ignore_activation_dynamics", 0.0))),
                parallelogram_height=h, max_sin_pennation=max_sin, pennation_min_fiber_length=pen_lmin,
                pennation_min_fiber_length_along_tendon=pen_lmin_at, min_fiber_length=lmin,
                tendon_slack_stiffness=math.nan)
    assert tuple(c.offsets) == tuple(o - CURVE_BASE for o in (OFF_FAL, OFF_FV, OFF_FVINV, OFF_FPE, OFF_FSE))
    row = np.empty(ROW_LENGTH)
    row[:CURVE_BASE] = [vals[k] for k in _NAMES]
    row[CURVE_BASE:] = c.data
    row[K_SLACK] = _slack_stiffness(row)       # from the packed tendon curve
    return row


def row_from_xml(muscle_element) -> np.ndarray:
    """The packed row of a ``Millard2012EquilibriumMuscle`` element (an
    ``xml.etree.ElementTree.Element``): :func:`row_from_params` of
    :func:`params_from_xml` (absent properties: OpenSim 4.6's defaults).

    >>> import xml.etree.ElementTree as ET
    >>> p = row_from_xml(ET.fromstring('<Millard2012EquilibriumMuscle name="m"/>'))   # all defaults
    >>> p.shape == (ROW_LENGTH,), round(min_fiber_length(p), 4)
    (True, 0.4441)
    """
    name = muscle_element.get("name") or "(unnamed)"
    return row_from_params(params_from_xml(muscle_element), name)


# ---------------------------------------------------------------- fixed-width pennation
@njit(**_KW)
def min_fiber_length(p):
    """The muscle's minimum fiber length / lo (dimensionless): ``max(SignificantReal,
    min_norm_active_fiber_length lo, h/sin(maximum_pennation_angle))/lo``
    (Millard2012EquilibriumMuscle::getMinimumFiberLength)."""
    return p[LMIN] / p[LO]


@njit(**_KW)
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


@njit(**_KW)
def geometry(L, lmt, p):
    """Length state (calcMuscleLengthInfo, elastic tendon): ``(Lc, phi, cos phi,
    lm cos phi (m), lt (m))`` with the clamped fiber ``Lc = max(L lo, lmin)/lo``
    (clampFiberLength) and ``lt = lmt - lm cos(phi)`` (calcTendonLength)."""
    lm = max(L * p[LO], p[LMIN])
    phi = pennation_angle_m(lm, p)
    c = math.cos(phi)
    at = lm * c
    return lm / p[LO], phi, c, at, lmt - at


@njit(**_KW)
def _geometry_slopes(L, lmt, p):
    """:func:`geometry` and its slopes in L: ``(Lc, cos phi, lt (m), d(lm cos phi)/dL
    (m), d(cos phi)/dL, above)``. Above the clamp (``above``: ``L lo > lmin``, where
    the fixed width gives ``phi = asin(h/lm) < maximum_pennation_angle``),
    ``d cos(phi)/dL = s^2/(L cos phi)`` with ``s = sin(phi)`` and
    ``d(lm cos phi)/dL = lo (cos phi + L d cos(phi)/dL) = lo/cos(phi)``; below
    it both are 0 (the fiber is held at lmin)."""
    Lc, phi, c, _, lt = geometry(L, lmt, p)
    if not L * p[LO] > p[LMIN]:
        return Lc, c, lt, 0.0, 0.0, False
    s = math.sin(phi)
    dc = s * s / (Lc * c) if phi > 0.0 else 0.0
    return Lc, c, lt, p[LO] * (c + Lc * dc), dc, True


@njit(**_KW)
def fiber_length_for_tendon(lmt, lt, p):
    """Normalized fiber length that leaves ``lt`` (m) of ``lmt`` (m) to the
    tendon: MuscleFixedWidthPennationModel::calcFiberLength, ``sqrt(h^2 + (lmt -
    lt)^2)`` when ``lmt - lt`` reaches the pennation model's minimum along the
    tendon, else that model's minimum fiber length; then clampFiberLength (/lo)."""
    at = lmt - lt
    if at >= p[PEN_LMIN_AT]:
        lm = math.sqrt(p[HEIGHT] * p[HEIGHT] + at * at)
    else:
        lm = p[PEN_LMIN]
    return max(lm, p[LMIN]) / p[LO]


@njit(**_KW)
def rigid_fiber_length(lmt, p):
    """Normalized fiber length with an inextensible tendon (lt = ls):
    :func:`fiber_length_for_tendon` at ``lt = ls``."""
    return fiber_length_for_tendon(lmt, p[LS], p)


@njit(**_KW)
def tendon_is_rigid(p):
    """Whether the row's tendon is inextensible (``ignore_tendon_compliance``): its
    fiber has no state, its length is :func:`rigid_fiber_length` of the path's."""
    return p[RIGID] != 0.0


@njit(**_KW)
def tendon_length(lmt, L, p):
    """Tendon length (m): ``lmt - lm cos(phi)`` at the clamped fiber (calcTendonLength).
    A rigid tendon is ``ls`` (the fiber, at :func:`rigid_fiber_length`, takes the rest),
    unless it is buckled: shorter than ``ls - SignificantReal`` at the fiber's minimum."""
    if p[RIGID] != 0.0:
        lt_r = geometry(rigid_fiber_length(lmt, p), lmt, p)[4]
        return p[LS] if lt_r >= p[LS] - SIGNIFICANT_REAL else lt_r
    return geometry(L, lmt, p)[4]


# ---------------------------------------------------------------- curves
@njit(**_KW)
def tendon_force_multiplier(lt, p):
    """``(fse, dfse/d(lt/ls))`` (dimensionless) at tendon length lt (m): the
    TendonForceLengthCurve at ``lt/ls`` (calcFiberVelocityInfo)."""
    y, dy, _ = bezier_curve_eval(p, OFF_FSE, lt / p[LS])
    return y, dy


@njit(**_KW)
def fiber_force_length(Lc, p):
    """``(fal, fpe)`` at the clamped normalized fiber length (calcMuscleLengthInfo)."""
    return bezier_curve_eval(p, OFF_FAL, Lc)[0], bezier_curve_eval(p, OFF_FPE, Lc)[0]


@njit(**_KW)
def clamp_activation(a, p):
    """MuscleFirstOrderActivationDynamicModel::clampActivation: a in [minimum_activation, 1]."""
    return min(max(a, p[A_MIN]), 1.0)


@njit(**_KW)
def output_force(L, a, lmt, lmt_dot, p):
    """Tendon force (N), getTendonForce: ``fo fse(lt/ls)`` at the fiber length L (/lo)
    with an elastic tendon (also when the fiber is clamped; ``a`` and ``lmt_dot`` unused);
    with a rigid tendon the fiber force along it, ``fo (a fal fv + fpe + beta vn)
    cos(phi)`` floored at 0, at activation ``a`` (clamped to [minimum_activation, 1]),
    the path's length ``lmt`` (m) and lengthening speed ``lmt_dot`` (m/s)
    (:func:`fiber_state`; ``L`` unused: the fiber is :func:`rigid_fiber_length`)."""
    if p[RIGID] != 0.0:
        return p[FO] * fiber_state(L, a, lmt, lmt_dot, p)[3]
    return p[FO] * tendon_force_multiplier(tendon_length(lmt, L, p), p)[0]


@njit(**_KW)
def tendon_length_for_force(ft, p):
    """The tendon length (m) carrying ``ft`` (/fo): ``ls x`` with ``fse(x) = ft``
    (the TendonForceLengthCurve inverted,
    :func:`~nmsim.muscle.families.millard_curves.curve_inverse`); ``ls`` for
    ``ft <= 0`` (the slack end), and for any force with a rigid tendon."""
    if p[RIGID] != 0.0:
        return p[LS]
    return p[LS] * curve_inverse(p, OFF_FSE, ft)


# ---------------------------------------------------------------- fiber velocity
@njit(**_KW)
def _damped_residual(v, a, fal, fpe, fse, c, p):
    """Eq (8)'s residual as calcDampedNormFiberVelocity computes it, at the normalized
    velocity v: ``(err, d err/dv, fv, dfv/dv)``, ``err = fo (a fal fv(v) + fpe + beta v)
    cos(phi) - fo fse`` (N)."""
    fo = p[FO]
    beta = p[BETA]
    fv, dfv, _ = bezier_curve_eval(p, OFF_FV, v)
    fm = fo * (a * fal * fv) + (fo * fpe + fo * beta * v)
    return fm * c - fse * fo, fo * (a * fal * dfv + beta) * c, fv, dfv


@njit(**_KW)
def _damped_newton(a, fal, fpe, fse, c, p):
    """:func:`damped_fiber_velocity`, also returning ``dfv/dv`` at the result:
    ``(v, fv, dfv/dv, err, converged)``."""
    fo = p[FO]
    tol = max(DAMPED_TOL * fo, SIGNIFICANT_REAL * 100.0)
    fv = (fse / max(c, 0.01) - fpe) / (max(a, 0.01) * max(fal, 0.01))
    v = bezier_curve_eval(p, OFF_FVINV, fv)[0]
    v = min(max(v, -1.0), 1.0)
    err = 1.0e10
    dfv = 0.0
    it = 0
    while abs(err) > tol and it < DAMPED_MAX_ITER:
        err, derr, fv, dfv = _damped_residual(v, a, fal, fpe, fse, c, p)
        if abs(err) > tol and abs(derr) > SIGNIFICANT_REAL:
            v = v + (-err / derr)
        it += 1
    ok = abs(err) <= tol
    if not ok:
        v = -1.0
    return v, fv, dfv, err, ok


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
    v, fv, _, err, ok = _damped_newton(a, fal, fpe, fse, c, p)
    return v, fv, err, ok


@njit(**_KW)
def undamped_fiber_velocity(a, fal, fpe, fse, c, p):
    """Millard et al. 2013 eq 6 (elastic tendon, no damping), OpenSim's
    calcUndampedFiberForceVelocityMultiplier and the ForceVelocityInverseCurve:
    ``fv = (fse/cos(phi) - fpe)/(a fal)``, ``v = fvInv(fv)``. Returns ``(v, fv, ok,
    dv/dfv)``; ok is False where OpenSim's checks throw (cos(phi), a or fal not above
    SignificantReal), and then v, fv are NaN."""
    if not (c > SIGNIFICANT_REAL and a > SIGNIFICANT_REAL and fal > SIGNIFICANT_REAL):
        return math.nan, math.nan, False, math.nan
    fv = (fse / c - fpe) / (a * fal)
    v, dv, _ = bezier_curve_eval(p, OFF_FVINV, fv)
    return v, fv, True, dv


@njit(**_KW)
def _elastic_velocity(L, a, lmt, p):
    """The fiber velocity of an elastic tendon (calcFiberVelocityInfo) and its
    slope in L at fixed a (clamped here to [minimum_activation, 1]) and lmt (m):
    ``(v, dv/dL, fv, fal, fpe, fse, cos phi, clamped, converged)``, v normalized
    (OpenSim's). Damped (beta >= 0.001), eq (8): OpenSim's Newton
    (:func:`damped_fiber_velocity`), then the implicit-function slope of
    ``G(v, L) = (a fal fv(v) + fpe + beta v) cos(phi) - fse``:
    ``dv/dL = -(dG/dL)/(dG/dv)``, ``dG/dv = (a fal fv'(v) + beta) cos(phi)``,
    ``dG/dL = (a fal' fv + fpe') cos(phi) + (a fal fv + fpe + beta v) dcos(phi)/dL
    - fse' d(lt/ls)/dL``. Undamped, eq (6): ``v = fvInv(fv)``, ``fv = (fse/cos(phi)
    - fpe)/(a fal)``, ``dv/dL = fvInv'(fv) dfv/dL``. The tendon stretches by
    ``d(lt/ls)/dL = -d(lm cos phi)/dL / ls`` (:func:`_geometry_slopes`). Clamped
    (isFiberStateClamped: at lmin and not lengthening): v = 0, fv = 1; the slope is 0
    at or below lmin."""
    a = clamp_activation(a, p)
    Lc, c, lt, dat, dc, above = _geometry_slopes(L, lmt, p)
    fal, dfal, _ = bezier_curve_eval(p, OFF_FAL, Lc)
    fpe, dfpe, _ = bezier_curve_eval(p, OFF_FPE, Lc)
    fse, dfse_x = tendon_force_multiplier(lt, p)
    dfse = -dfse_x * dat / p[LS]
    if p[BETA] >= MIN_NONZERO_DAMPING:
        v, fv, dfv, _, ok = _damped_newton(a, fal, fpe, fse, c, p)
        dG_dv = (a * fal * dfv + p[BETA]) * c
        dG_dL = (a * dfal * fv + dfpe) * c + (a * fal * fv + fpe + p[BETA] * v) * dc - dfse
        dv = -dG_dL / dG_dv
    else:
        v, fv, ok, dv_dfv = undamped_fiber_velocity(a, fal, fpe, fse, c, p)
        dfv = (dfse / c - fse * dc / (c * c) - dfpe - fv * a * dfal) / (a * fal)
        dv = dv_dfv * dfv
    clamped = not above and v <= 0.0
    if clamped:
        return 0.0, 0.0, 1.0, fal, fpe, fse, c, True, ok
    return v, (dv if above else 0.0), fv, fal, fpe, fse, c, False, ok


@njit(**_KW)
def _rigid_fiber(lmt, lmt_dot, p):
    """The fiber of an inextensible tendon (calcMuscleLengthInfo,
    calcFiberVelocityInfo with ignore_tendon_compliance): ``(L, cos phi, fal, fpe,
    v, fv, clamped)``, L = :func:`rigid_fiber_length`, v normalized: ``cos(phi)
    lmt_dot/(lo vmax)`` (calcFiberVelocity with a tendon velocity of 0), or 0
    with fv = 1 while the tendon is buckled (shorter than ls - SignificantReal);
    clamped as isFiberStateClamped (then v = 0, fv = 1)."""
    L = rigid_fiber_length(lmt, p)
    Lc, _, c, _, lt = geometry(L, lmt, p)
    fal, fpe = fiber_force_length(Lc, p)
    if lt < p[LS] - SIGNIFICANT_REAL:
        v, fv = 0.0, 1.0
    else:
        v = c * lmt_dot / (p[LO] * p[VMAX])
        fv = bezier_curve_eval(p, OFF_FV, v)[0]
    clamped = L * p[LO] <= p[LMIN] and v <= 0.0
    if clamped:
        v, fv = 0.0, 1.0
    return L, c, fal, fpe, v, fv, clamped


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
    fse = 0.0
    ok = True
    if rigid:
        _, c, fal, fpe, v, fv, clamped = _rigid_fiber(lmt, lmt_dot, p)
    else:
        v, _, fv, fal, fpe, fse, c, clamped, ok = _elastic_velocity(L, a, lmt, p)
    fm_at = 0.0
    if not clamped:
        fm = a * fal * fv + fpe + p[BETA] * v
        if rigid and fm < 0.0:
            fm = 0.0
        fm_at = fm * c
    return v, fv, fm_at, (fm_at if rigid else fse), clamped, ok


# ---------------------------------------------------------------- the kernel's contract: v = dL/dt (1/s)
@njit(**_KW)
def fiber_velocity(L, a, lmt, lmt_dot, p):
    """Fiber velocity ``(v, dv/dL)`` in 1/s: OpenSim's getFiberVelocity / lo
    (``vmax`` times the normalized velocity of :func:`_elastic_velocity`: eq (8)
    damped, eq (6) undamped) at activation a (clamped to [minimum_activation, 1]),
    normalized fiber length L and musculotendon length lmt (m); dv/dL at fixed a
    and lmt, analytic (the implicit-function derivative of eq (8) when damped).
    0 (and slope 0) when the fiber state is clamped. NaN where OpenSim throws
    (the damped Newton did not converge; the undamped model's cos(phi), a or fal
    at most SignificantReal): the kernel stops on the non-finite state.
    ``lmt_dot`` (m/s) is read by a rigid tendon only, whose fiber follows the path:
    ``(cos(phi) lmt_dot / lo, 0)`` (:func:`_rigid_fiber`; 0 while buckled or clamped)."""
    if p[RIGID] != 0.0:
        return p[VMAX] * _rigid_fiber(lmt, lmt_dot, p)[4], 0.0
    v, dv, _, _, _, _, _, _, ok = _elastic_velocity(L, a, lmt, p)
    if not ok:
        return math.nan, math.nan
    return p[VMAX] * v, p[VMAX] * dv


#: The margin on the curvature estimate of :func:`backward_euler_residual`: its ``K`` is
#: the residual's own ``|R''| / (2 |R'|)`` at the iterate, times this (the landing point
#: lies within one step, where R'' may differ: the Bézier curves' second derivatives jump
#: at their segments' joins and vanish on their end lines). Measured by
#: ``benchmarks/fiber_stats.py "arm26 millard2012 forward"`` (2026-12-21, session 7): the
#: first landing point's error is at most 18.2 times the local estimate ``|R''| s^2 /
#: (2 |R'|)`` over the 29,954 solves whose first step exceeds 1e-9 (median 1.0); 32 keeps a
#: margin of 1.8.
DIRECT_CURVATURE_MARGIN: float = 32.0


@njit(**_KW)
def backward_euler_residual(L, L0, h, a, lmt, p):
    """The residual of a backward-Euler step of the damped equilibrium (Millard et
    al. 2013 eq 8) over ``h`` s, written directly in the fiber length: ``(R, dR/dL,
    K)`` at the normalized fiber length L (1/lo units of L), from ``L0``, at
    activation a (clamped to [minimum_activation, 1]) and path length lmt (m):

    ``R(L) = G(vn(L), L) = (a fal(L) fv(vn) + fpe(L) + beta vn) cos(phi) - fse(lt/ls)``
    (/fo), ``vn = (L - L0)/(h vmax)``,

    so that ``R(L) = 0`` is ``L = L0 + h v(L)`` with v eq (8)'s root at L (what
    :func:`fiber_velocity` finds by OpenSim's Newton, to 1e-10 fo), without an inner
    solve. G increases in vn (``dG/dvn = (a fal fv' + beta) cos(phi) > 0`` for beta >=
    0.001), so R has the sign of ``L - L0 - h v(L)``, and a bracketed Newton on either
    keeps the same bracket. ``dR/dL = w G_v + G_L`` and ``R'' = w^2 G_vv + 2 w G_vL +
    G_LL`` (``w = 1/(h vmax)``), every partial derivative from the curves' first and
    second derivatives, the fixed-width pennation (``d cos(phi)/dL = s^2/(L c)``,
    ``d^2 cos(phi)/dL^2 = -(s^2/(L^2 c)) (3 + s^2/c^2)``, ``s = sin(phi)``, ``c =
    cos(phi)``) and the tendon's stretch ``d(lt/ls)/dL = -lo/(c ls)``,
    ``d^2(lt/ls)/dL^2 = lo c'/(c^2 ls)``. ``K = DIRECT_CURVATURE_MARGIN |R''|/(2 |R'|)``
    (1/lo units): a Newton step s from L lands within ``K s^2`` of the root (measured).
    Only for a damped, elastic tendon above the fiber's clamp (``L lo > Lmin``):
    the caller uses the velocity law elsewhere (:func:`has_direct_residual`)."""
    a = clamp_activation(a, p)
    lo, ls, beta = p[LO], p[LS], p[BETA]
    Lc, phi, c, _, lt = geometry(L, lmt, p)
    s2 = math.sin(phi) ** 2
    dc = s2 / (Lc * c)
    ddc = -(s2 / (Lc * Lc * c)) * (3.0 + s2 / (c * c))
    dx = -lo / (c * ls)                  # d(lt/ls)/dL
    ddx = lo * dc / (c * c * ls)
    fal, dfal, ddfal = bezier_curve_eval(p, OFF_FAL, Lc)
    fpe, dfpe, ddfpe = bezier_curve_eval(p, OFF_FPE, Lc)
    fse, dfse, ddfse = bezier_curve_eval(p, OFF_FSE, lt / ls)
    w = 1.0 / (h * p[VMAX])
    vn = (L - L0) * w
    fv, dfv, ddfv = bezier_curve_eval(p, OFF_FV, vn)
    act = a * fal * fv + fpe + beta * vn
    R = act * c - fse
    G_v = (a * fal * dfv + beta) * c
    G_L = (a * dfal * fv + dfpe) * c + act * dc - dfse * dx
    G_vv = a * fal * ddfv * c
    G_vL = a * dfal * dfv * c + (a * fal * dfv + beta) * dc
    G_LL = ((a * ddfal * fv + ddfpe) * c + 2.0 * (a * dfal * fv + dfpe) * dc + act * ddc
            - (ddfse * dx * dx + dfse * ddx))
    dR = w * G_v + G_L
    ddR = w * w * G_vv + 2.0 * w * G_vL + G_LL
    return R, dR, DIRECT_CURVATURE_MARGIN * abs(ddR) / (2.0 * abs(dR))


@njit(**_KW)
def has_direct_residual(L, p):
    """Whether :func:`backward_euler_residual` applies at L: a damped (beta >= 0.001),
    elastic tendon, the fiber above its clamp (``L lo > Lmin``, where eq 8 holds
    with no clamping)."""
    return p[RIGID] == 0.0 and p[BETA] >= MIN_NONZERO_DAMPING and L * p[LO] > p[LMIN]


#: velocity_bounds: the bracket covers the fiber states whose force ``fse/cos(phi) -
#: fpe`` (/fo) lies in ``[-X_BELOW, fmax + X_ABOVE]`` (fmax the eccentric plateau).
X_BELOW: float = 10.0
X_ABOVE: float = 10.0


@njit(**_KW)
def velocity_bounds(a, p):
    """A bracket ``(v_lo, v_hi)`` (1/s) for a backward-Euler solve of the fiber
    velocity at activation a. With F = ``fse/cos(phi) - fpe`` (/fo) and fmax =
    max_eccentric_velocity_force_multiplier:

    - damped (eq 8, ``a fal fv(v) + beta v = F`` with ``0 <= a fal fv <= fmax``,
      the damped model's fv being flat beyond |v| = 1): ``vmax (-(X_BELOW +
      fmax)/beta, (X_ABOVE + fmax)/beta)`` holds every state with F in
      ``[-X_BELOW, X_ABOVE]``, whatever a (+-114 vmax with OpenSim's defaults);
    - undamped (eq 6, ``v = fvInv(F/(a fal))``): ``vmax (fvInv(-X_BELOW),
      fvInv(fmax + X_ABOVE))``, the inverse curve's end lines (-81 and +75 vmax
      with OpenSim's defaults), holding every state with ``F/(a fal)`` in
      ``[-X_BELOW, fmax + X_ABOVE]``.

    Clamped fibers (v = 0) are inside. A state outside moves outside, and a
    solve restricted to the bracket returns the end it hits (flagged by the caller)."""
    fmax = curve_limits(p, OFF_FV)[3]
    if p[BETA] >= MIN_NONZERO_DAMPING:
        return -p[VMAX] * (X_BELOW + fmax) / p[BETA], p[VMAX] * (X_ABOVE + fmax) / p[BETA]
    return (p[VMAX] * bezier_curve_eval(p, OFF_FVINV, -X_BELOW)[0],
            p[VMAX] * bezier_curve_eval(p, OFF_FVINV, fmax + X_ABOVE)[0])


@njit(**_KW)
def envelope(L, v, p):
    """Tendon-direction fiber forces / fo at the fiber state (L, v), v = dL/dt in
    1/s (the normalized ``vn = v/vmax`` enters the curves): ``(fbar_min, fbar_max,
    fbar_passive, fbar_active)`` = ``((a_min fal fv(vn) + fpe + beta vn) cos(phi),
    (fal fv(vn) + fpe + beta vn) cos(phi), (fpe + beta vn) cos(phi), fbar_max -
    fbar_passive)`` (eqs 6/8's fiber force, linear in a; a_min =
    minimum_activation). A clamped fiber state (isFiberStateClamped: at the
    minimum length, not lengthening) carries nothing: all 0. With a rigid tendon
    the fiber force is floored at 0, as calcMuscleDynamicsInfo does. With ``fv <
    0`` (the undamped model's curve below vn = -1), fbar_min can exceed fbar_max."""
    return envelope_reaching(L, v, p[A_MIN], 1.0, p)


@njit(**_KW)
def envelope_reaching(L, v, a_lo, a_hi, p):
    """:func:`envelope` with its ends at activations ``a_lo`` and ``a_hi`` instead of
    a_min and 1: ``(force_at(a_lo), force_at(a_hi), fbar_passive, fbar_active)`` (/fo)
    from one evaluation of the curves (the kernel's reachable bounds,
    :func:`nmsim.simulation.kernel.reachable_envelope`); ``fbar_passive`` and
    ``fbar_active`` are :func:`envelope`'s."""
    act, pas, c = _fiber_parts(L, v, p)
    f_top = _floored(act + pas, p)
    pas_f = _floored(pas, p)
    return (_floored(a_lo * act + pas, p) * c, _floored(a_hi * act + pas, p) * c, pas_f * c,
            (f_top - pas_f) * c)


@njit(**_KW)
def velocity_envelope(L, a, lmt, lmt_dot, a_lo, a_hi, p):
    """:func:`fiber_velocity`'s v (1/s) and :func:`envelope_reaching` at ``(L, v)`` with
    its ends at activations ``a_lo``, ``a_hi``, in one call: ``(v, fbar(a_lo), fbar(a_hi),
    fbar_passive, fbar_active)`` (/fo). With a damped elastic tendon the curves are
    evaluated once: the damped Newton's fal, fpe, fv(vn) and cos(phi) at its root vn are the
    envelope's (a separate envelope evaluates fv at ``(vmax vn)/vmax``, the same to
    roundoff). Undamped (the inverse curve is not the fv curve's exact inverse) and rigid
    tendons call the two laws in turn. NaN everywhere where :func:`fiber_velocity` is NaN."""
    if p[RIGID] != 0.0 or not p[BETA] >= MIN_NONZERO_DAMPING:
        v = fiber_velocity(L, a, lmt, lmt_dot, p)[0]
        f_lo, f_hi, fpas, fact = envelope_reaching(L, v, a_lo, a_hi, p)
        return v, f_lo, f_hi, fpas, fact
    vn, _, fv, fal, fpe, _, c, clamped, ok = _elastic_velocity(L, a, lmt, p)
    if not ok:
        return math.nan, math.nan, math.nan, math.nan, math.nan
    if clamped:     # the envelope of a clamped fiber state carries nothing (_fiber_parts)
        return 0.0, 0.0, 0.0, 0.0, 0.0
    act = fal * fv
    pas = fpe + p[BETA] * vn
    return p[VMAX] * vn, (a_lo * act + pas) * c, (a_hi * act + pas) * c, pas * c, ((act + pas) - pas) * c


@njit(**_KW)
def _fiber_parts(L, v, p):
    """``(fal fv(vn), fpe + beta vn, cos(phi))`` at the fiber state (L, v), the
    parts of eqs 6/8's fiber force; all 0 in a clamped fiber state."""
    vn = v / p[VMAX]
    lm = max(L * p[LO], p[LMIN])
    if lm <= p[LMIN] and vn <= 0.0:
        return 0.0, 0.0, 0.0
    fal, fpe = fiber_force_length(lm / p[LO], p)
    return fal * bezier_curve_eval(p, OFF_FV, vn)[0], fpe + p[BETA] * vn, math.cos(pennation_angle_m(lm, p))


@njit(**_KW)
def _floored(f, p):
    """A fiber force floored at 0 with a rigid tendon (calcMuscleDynamicsInfo), else ``f``."""
    return max(f, 0.0) if p[RIGID] != 0.0 else f


@njit(**_KW)
def force_at(L, v, a, p):
    """Tendon-direction fiber force / fo at the fiber state (L, v) (1/s) and
    activation ``a``: ``(a fal fv(vn) + fpe + beta vn) cos(phi)`` (eqs 6/8,
    linear in a; :func:`envelope`'s ends are this at ``a_min`` and 1)."""
    act, pas, c = _fiber_parts(L, v, p)
    return _floored(a * act + pas, p) * c


#: Smallest |fal fv| used as a divisor by activation_for_velocity (fv = 0 below
#: vn = -1 in the damped model), and smallest cos(phi).
_DEN_FLOOR: float = 1e-300
_COS_FLOOR: float = 1e-12


@njit(**_KW)
def activation_for_velocity(L, v, ft, p):
    """The activation a (unclipped) at which :func:`fiber_velocity` gives ``v``
    (1/s) when the tendon carries ``ft`` (/fo), in closed form at the normalized
    ``vn = v/vmax``, with ``F = ft/cos(phi) - fpe``:

    - damped, eq (8) solved for a: ``a = (F - beta vn)/(fal fv(vn))``;
    - undamped, eq (6): ``a = F/(fal fv*)`` with ``fvInv(fv*) = vn`` (the
      inverse curve inverted, :func:`~nmsim.muscle.families.millard_curves.curve_inverse`).

    Both are linear in 1/a or a, so the root is unique where the divisor is not
    0; ``|fal fv| < 1e-300`` is floored there (sign kept: a huge a, which the
    caller clips). The clamp at Lmin is ignored."""
    Lc, _, c, _, _ = geometry(L, 0.0, p)
    return _activation_at(Lc, c, v, ft, p)


@njit(**_KW)
def _activation_at(Lc, c, v, ft, p):
    """:func:`activation_for_velocity` at the clamped fiber length ``Lc`` (lo) and its
    ``cos(phi)`` (:func:`geometry`'s)."""
    fal, fpe = fiber_force_length(Lc, p)
    vn = v / p[VMAX]
    F = ft / max(c, _COS_FLOOR) - fpe
    if p[BETA] >= MIN_NONZERO_DAMPING:
        fv = bezier_curve_eval(p, OFF_FV, vn)[0]
        F -= p[BETA] * vn
    else:
        fv = curve_inverse(p, OFF_FVINV, vn)
    den = fal * fv
    if abs(den) < _DEN_FLOOR:
        den = math.copysign(_DEN_FLOOR, den)
    return F / den


@njit(**_KW)
def _slack_stiffness(p):
    """:func:`tendon_slack_stiffness` from the row's packed tendon curve (at pack time)."""
    x_toe = curve_limits(p, OFF_FSE)[1]
    return bezier_curve_eval(p, OFF_FSE, 1.0 + 0.1 * (x_toe - 1.0))[1]


@njit(**_KW)
def tendon_slack_stiffness(p):
    """The tendon stiffness floor of :func:`wanted_velocity`, d fse/d(lt/ls) at the
    toe's foot ``1 + (x_toe - 1)/10`` (dimensionless; x_toe = the curve's end of
    the toe, where createTendonForceLengthCurve puts its foot point): the tendon
    curve starts with slope 0 at lt = ls, where the wanted velocity would divide by 0.
    A constant of the muscle, evaluated once when its row is packed (``K_SLACK``)."""
    return p[K_SLACK]


@njit(**_KW)
def wanted_velocity(L, lmt, lmt_dot, ft_rate, p):
    """The fiber velocity v (1/s) that makes the tendon force change at
    ``ft_rate`` (N/s) while the musculotendon lengthens at ``lmt_dot`` (m/s):
    ``v = cos(phi) (lmt_dot - ft_rate/k_t)/lo`` from ``d lt/dt = lmt_dot -
    (lo/cos(phi)) v`` (fixed width) and the tendon stiffness ``k_t = fo
    fse'(lt/ls)/ls`` (N/m), the slope floored at :func:`tendon_slack_stiffness`
    (the curve's own slope beyond the toe's foot, where the slope increases; a
    slack or barely taut tendon uses the foot's). At L <= Lmin the geometry of
    Lmin is used."""
    _, _, c, _, lt = geometry(L, lmt, p)
    return _wanted_velocity_at(c, lt, lmt_dot, ft_rate, p)


@njit(**_KW)
def _wanted_velocity_at(c, lt, lmt_dot, ft_rate, p):
    """:func:`wanted_velocity` at the fiber's ``cos(phi)`` and tendon length ``lt`` (m)."""
    k = max(tendon_force_multiplier(lt, p)[1], tendon_slack_stiffness(p))
    return c * (lmt_dot - ft_rate * p[LS] / (p[FO] * k)) / p[LO]


@njit(**_KW)
def wanted_activation(L, lmt, lmt_dot, force, ft_rate, dt, p):
    """The (unclipped) activation of the inner loop's force law ``dft/dt = ft_rate``
    (N/s) at the tendon force ``force`` (N). Elastic tendon: the activation that gives
    the :func:`wanted_velocity` at ``force`` (:func:`activation_for_velocity`). Rigid
    tendon, where the force is algebraic in a at the path's fiber state: the activation
    whose force is ``force + ft_rate dt`` after the control period ``dt`` (s), at the
    fiber length and velocity of ``lmt`` (m), ``lmt_dot`` (m/s) (``L`` unused)."""
    if p[RIGID] != 0.0:
        Lr, _, _, _, v, _, _ = _rigid_fiber(lmt, lmt_dot, p)
        return activation_for_velocity(Lr, p[VMAX] * v, (force + ft_rate * dt) / p[FO], p)
    Lc, _, c, _, lt = geometry(L, lmt, p)      # once for both laws
    return _activation_at(Lc, c, _wanted_velocity_at(c, lt, lmt_dot, ft_rate, p), force / p[FO], p)


# ---------------------------------------------------------------- activation dynamics
@njit(**_KW)
def a_min(p):
    """minimum_activation (dimensionless): the floor of activation and excitation."""
    return p[A_MIN]


@njit(**_KW)
def ignores_activation_dynamics(p):
    """Whether the row's muscle has no activation dynamics (``ignore_activation_dynamics``):
    Millard2012EquilibriumMuscle then has no activation state, and its activation is the
    excitation clamped to [minimum_activation, 1] (OpenSim 4.6, checked live in
    tests/test_ignore_activation_dynamics.py)."""
    return p[NO_ACT_DYN] != 0.0


@njit(**_KW)
def activation_step(u, a, h, p):
    """The activation (dimensionless) after ``h`` s with the excitation ``u`` held: with
    ``ignore_activation_dynamics``, ``u`` clamped to [minimum_activation, 1] whatever ``h``
    and ``a`` (the activation is the excitation); else the first-order model (1) of
    :func:`activation_rate`, integrated exactly by thelen2003's
    :func:`~nmsim.muscle.families.thelen2003.activation_step` (the same model, on the same
    columns)."""
    if ignores_activation_dynamics(p):
        return clamp_activation(u, p)
    return _th.activation_step(u, a, h, p)


@njit(**_KW)
def excitation_for_activation(a_target, a, dt, p):
    """The constant excitation in [minimum_activation, 1] that takes the activation from
    ``a`` to ``a_target`` in ``dt`` s, clipped (the inverse of :func:`activation_step`):
    with ``ignore_activation_dynamics``, ``a_target`` clamped; else thelen2003's
    :func:`~nmsim.muscle.families.thelen2003.excitation_for_activation`."""
    if ignores_activation_dynamics(p):
        return clamp_activation(a_target, p)
    return _th.excitation_for_activation(a_target, a, dt, p)


@njit(**_KW)
def activation_rate(u, a, p):
    """da/dt (1/s), MuscleFirstOrderActivationDynamicModel::calcDerivative as
    Millard2012EquilibriumMuscle::getActivationDerivative calls it: 0 with
    ignore_activation_dynamics; else a clamped to [minimum_activation, 1],
    ``tau = tau_act (0.5 + 1.5 a)`` if ``u > a``, else ``tau_deact/(0.5 + 1.5 a)``,
    ``(u - a)/tau`` (u, the excitation, not clamped: OpenSim's min_control does that).
    The kernel's activation laws are thelen2003's (the same model, with u clamped
    to [minimum_activation, 1], the muscle's control bounds)."""
    if ignores_activation_dynamics(p):
        return 0.0
    a = clamp_activation(a, p)
    if u > a:
        tau = p[TAU_ACT] * (0.5 + 1.5 * a)
    else:
        tau = p[TAU_DEACT] / (0.5 + 1.5 * a)
    return (u - a) / tau


# ---------------------------------------------------------------- static equilibrium
@njit(**_KW)
def _equilibrium_residual(a, lmt, L, p):
    """Tendon force minus the fiber force along the tendon at rest, / fo: v = 0
    in eq (8) or (6) (fv(0) = 1, no damping force): ``fse - (a fal + fpe) cos(phi)``."""
    Lc, _, c, _, lt = geometry(L, lmt, p)
    fal, fpe = fiber_force_length(Lc, p)
    return tendon_force_multiplier(lt, p)[0] - (a * fal + fpe) * c


@njit(**_KW)
def equilibrium_fiber_length(a, lmt, p):
    """Static equilibrium at v = 0 (OpenSim's computeInitialFiberEquilibrium,
    estimateMuscleFiberState with a static solution): ``(L, has_root)`` with
    ``fse(lt(L)/ls) = (a fal(L) + fpe(L)) cos(phi(L))``, a clamped to
    [minimum_activation, 1]. The residual is negative at the slack end ``L_s =``
    :func:`fiber_length_for_tendon` ``(lmt, ls)`` (tendon force 0); the longest
    root below it, by the scan from L_s down to Lmin and bisection that
    thelen2003 uses (:func:`nmsim.muscle.families.equilibrium.longest_root`).
    ``(L_s, False)`` when no sample is positive (e.g. a slack musculotendon:
    then L_s = Lmin). A rigid tendon's fiber is ``(L_s, True)``: the path's, at any a."""
    from_slack = fiber_length_for_tendon(lmt, p[LS], p)
    if p[RIGID] != 0.0:
        return from_slack, True
    return _eq.longest_root(_eq.MILLARD2012, clamp_activation(a, p), lmt, from_slack, min_fiber_length(p), p)


# ---------------------------------------------------------------- rigid tendon (static optimization)
@njit(**_KW)
def rigid_tendon_state(lmt, lmt_dot, p):
    """The fiber with an inextensible tendon (``lt = ls``): ``(L, v, fbar_passive,
    fbar_active)``, v = dL/dt in 1/s, forces / fo along the tendon, from
    :func:`_rigid_fiber` (OpenSim's ignore_tendon_compliance state):
    ``fbar_passive = (fpe + beta vn) cos(phi)`` (elastic and damping, vn =
    v/vmax), ``fbar_active = fal fv(vn) cos(phi)`` (eq 8's active force at a =
    1, OpenSim's Muscle::calcInextensibleTendonActiveFiberForce per unit
    activation). All 0 (v = 0) when the fiber state is clamped. The static
    optimization's force is ``fo (fbar_passive + a fbar_active)``, not floored
    at 0 (OpenSim floors the rigid tendon's fiber force in calcMuscleDynamicsInfo)."""
    L, c, fal, fpe, v, fv, clamped = _rigid_fiber(lmt, lmt_dot, p)
    if clamped:
        return L, 0.0, 0.0, 0.0
    return L, p[VMAX] * v, (fpe + p[BETA] * v) * c, fal * fv * c


#: Curvature factor of the fiber solve's landing-point stop (s), see
#: :func:`nmsim.muscle.families.dispatch.fiber_curvature_s`: measured at most 0.25 s
#: ``|dv/dL|`` over the 29,954 solves (first step > 1e-9) of an arm26 forward run with
#: millard2012 muscles (damped, OpenSim's defaults) under excitations sweeping [0.05, 0.95]
#: (``benchmarks/fiber_stats.py "arm26 millard2012 forward"``, 2026-12-20; 0.07 s over the
#: 17,567 whose error is above roundoff): the Bézier curves are smooth, unlike Thelen's
#: extrapolated force-velocity inverse (337 s). 1 s keeps a margin of 4.
FIBER_CURVATURE_S = 1.0

#: Tendon strain taken as rupture (a stop): OpenSim checks none; nmsim applies the
#: physiological limit of any tendon, the same as the other families'.
TENDON_RUPTURE_STRAIN: float = _th.TENDON_RUPTURE_STRAIN


@njit(**_KW)
def valid_ranges(p):
    """``(L_lo, L_hi, lt_rupture)``: the fiber range OpenSim enforces (from
    :func:`min_fiber_length`, where it clamps the fiber, to +inf; lo) and the
    tendon length taken as rupture, ``(1 + TENDON_RUPTURE_STRAIN) ls`` (m)."""
    return min_fiber_length(p), math.inf, (1.0 + TENDON_RUPTURE_STRAIN) * p[LS]
