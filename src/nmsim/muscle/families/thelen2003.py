"""The Thelen (2003) musculotendon unit as OpenSim 4.x's ``Thelen2003Muscle`` computes it.

Thelen DG (2003) "Adjustment of muscle mechanics model parameters to simulate
dynamic contractions in older adults", J Biomech Eng 125(1):70-77, with
OpenSim's implementation choices (opensim-core 4.6, ``Thelen2003Muscle``,
``MuscleFixedWidthPennationModel``, ``MuscleFirstOrderActivationDynamicModel``).

Notation as in :mod:`nmsim.muscle.families.rengifo2010`: ``L = lm/lo``
(normalized fiber length, lm the fiber itself, not along the tendon), ``v =
dL/dt`` (1/s; OpenSim's normalized fiber velocity is ``v/vmax``), forces
normalized by ``fo`` unless stated. A muscle's parameters are one row ``p`` of
the packed muscle table, in the order of :attr:`Thelen2003.parameters` (the
column indices below are derived from that order).

Laws (paper's equation numbers; OpenSim's function in brackets):

- (1) activation, ``tau = tau_act (0.5 + 1.5 a)`` up, ``tau_deact/(0.5 + 1.5 a)``
  down, a in [minimum_activation, 1] [calcDerivative]; integrated exactly;
- (2) passive ``fpe = (exp(kpe (L - 1)/e0) - 1)/(exp(kpe) - 1)`` for L > 1 [calcfpe];
- (3) active ``fal = exp(-(L - 1)^2/KshapeActive)`` [calcfal];
- (4) tendon: exponential toe up to strain eToe, then linear [calcfse], with
  OpenSim's exact ``eToe = 99 e0 e^3/(166 e^3 - 67)``, ``klin = 0.67/(e0 - eToe)``;
- (6)-(7) force-velocity, inverted for the velocity: ``v/vmax = (0.25 + 0.75 a)
  g(fv)`` with ``fv = (ft/cos(phi) - fpe)/(a fal)``, linearly extrapolated below
  fv = 0 and above ``fv_linear_extrap_threshold Flen`` [calcdlceN];
- fixed-width pennation ``lm sin(phi) = lo sin(phi_o)``, the fiber clamped to
  ``Lmin = sin(phi_o)/sin(maximum_pennation_angle)``, where it cannot shorten
  [clampFiberLength, calcPennationAngle, isFiberStateClamped].

Divisions are guarded (``a fal`` at 1e-300, cos(phi) at 1e-12); functions are
compiled with numba's ``error_model="numpy"`` so nothing raises inside the kernel.
"""

from __future__ import annotations

import math

from numba import njit

from nmsim.muscle.families.base import MuscleFamily, Parameter


class Thelen2003(MuscleFamily):
    """Thelen (2003) with OpenSim 4.x's choices. The parameters carry OpenSim's
    property names and defaults (``opensim.Thelen2003Muscle()``, 4.6); the
    first three are the contract's shared columns (fo, lo, ls).

    >>> Thelen2003.parameter_names()[:3]
    ('max_isometric_force', 'optimal_fiber_length', 'tendon_slack_length')
    """

    name = "thelen2003"
    citation = ("Thelen DG (2003) J Biomech Eng 125(1):70-77; as implemented by "
                "OpenSim 4.x Thelen2003Muscle")
    parameters = {
        "max_isometric_force": Parameter("N", "maximal isometric force fo"),
        "optimal_fiber_length": Parameter("m", "optimal fiber length lo"),
        "tendon_slack_length": Parameter("m", "tendon slack length ls"),
        "pennation_angle_at_optimal": Parameter("rad", "pennation angle at the optimal fiber length", 0.0,
                                                positive=False),
        "max_contraction_velocity": Parameter("lo/s", "maximal contraction velocity at full activation", 10.0),
        "activation_time_constant": Parameter("s", "activation time constant", 0.015),
        "deactivation_time_constant": Parameter("s", "deactivation time constant", 0.05),
        "FmaxTendonStrain": Parameter("-", "tendon strain at maximal isometric force", 0.04),
        "FmaxMuscleStrain": Parameter("-", "passive fiber strain at maximal isometric force", 0.6),
        "KshapeActive": Parameter("-", "shape factor of the Gaussian active force-length curve", 0.45),
        "KshapePassive": Parameter("-", "exponential shape factor of the passive force-length curve", 5.0),
        "Af": Parameter("-", "force-velocity shape factor", 0.25),
        "Flen": Parameter("-", "maximal normalized lengthening force", 1.4, above=1.0),
        "fv_linear_extrap_threshold": Parameter("-", "fv above which the force-velocity inverse is "
                                                "extrapolated linearly", 0.95),
        "maximum_pennation_angle": Parameter("rad", "maximal pennation angle (sets the minimal fiber length)",
                                             math.acos(0.1)),
        "minimum_activation": Parameter("-", "minimal activation", 0.01),
    }


_NAMES = list(Thelen2003.parameters)
# column indices of the packed row, derived from the order above (never by hand)
(FO, LO, LS, PENNATION, VMAX, TAU_ACT, TAU_DEACT, FMAX_TENDON_STRAIN, FMAX_MUSCLE_STRAIN,
 KSHAPE_ACTIVE, KSHAPE_PASSIVE, AF, FLEN, FV_EXTRAP, MAX_PENNATION, A_MIN_P) = (_NAMES.index(k) for k in (
    "max_isometric_force", "optimal_fiber_length", "tendon_slack_length", "pennation_angle_at_optimal",
    "max_contraction_velocity", "activation_time_constant", "deactivation_time_constant",
    "FmaxTendonStrain", "FmaxMuscleStrain", "KshapeActive", "KshapePassive", "Af", "Flen",
    "fv_linear_extrap_threshold", "maximum_pennation_angle", "minimum_activation"))
N_PARAMS = len(Thelen2003.parameters)


# ---------------------------------------------------------------- constants
#: Tendon toe (Thelen 2003 eq 4; OpenSim calcfse): exponential shape and the
#: normalized force at the toe's end, where the linear part begins.
KTOE: float = 3.0
FTOE: float = 0.33
#: exp(KTOE), computed once (OpenSim recomputes ``exp(0.3e1)`` in every call).
_E3: float = math.exp(3.0)
#: SimTK::Eps: OpenSim's calcPennationAngle treats a smaller pennation_angle_at_optimal as 0.
_SIMTK_EPS: float = 2.220446049250313e-16
#: SimTK::SignificantReal = Eps**(7/8): below it maximum_pennation_angle is "zero", and the
#: minimum fiber length becomes 1% of lo (MuscleFixedWidthPennationModel).
_SIGNIFICANT_REAL: float = _SIMTK_EPS ** 0.875
#: OpenSim's default minimum fiber length, / lo, when maximum_pennation_angle is ~0.
_LMIN_NO_PENNATION: float = 0.01
#: Smallest ``a fal`` used as a divisor: fal underflows to 0 for |L - 1| >~ 27 sqrt(KshapeActive).
_DEN_FLOOR: float = 1e-300
#: |fv multiplier| cap: beyond it the extrapolated line would give |v| > 1e100 vmax, and the
#: products with it would overflow; reached only through _DEN_FLOOR.
_X_CAP: float = 1e100
#: Largest exponent of the passive curve: exp(700) ~ 1e304 keeps fpe and its products finite.
_EXP_CAP: float = 700.0
#: Smallest cos(pennation) used as a divisor (maximum_pennation_angle = pi/2 is allowed).
_COS_FLOOR: float = 1e-12
#: velocity_bounds: the bracket's ends are the velocities at fv multipliers x = (ft/cos(phi)
#: - fpe)/(a fal) of -X_BELOW and of X_ABOVE above the extrapolation threshold.
X_BELOW: float = 10.0
X_ABOVE: float = 10.0

#: Tendon strain taken as rupture, a stop: OpenSim's Thelen2003Muscle checks none; nmsim
#: applies the physiological limit of any tendon (Zajac 1989: about 10 % strain), the
#: same as the rengifo2010 family's.
TENDON_RUPTURE_STRAIN: float = 0.1
#: Longest normalized fiber length taken as valid: OpenSim bounds none (only the
#: minimal fiber length of the pennation model, :func:`min_fiber_length`, where the
#: fiber state is clamped); nmsim flags none either.
FIBER_MAX: float = math.inf

_KW = dict(cache=True, error_model="numpy")


# ---------------------------------------------------------------- tendon: eq (4), OpenSim calcfse
@njit(**_KW)
def tendon_toe(p):
    """OpenSim's tendon constants from FmaxTendonStrain e0 (calcfse): ``(eToe,
    klin)``, the strain where the toe ends ``99 e0 e^3/(166 e^3 - 67)`` and the
    linear slope ``0.67/(e0 - eToe)`` (per unit strain), the exact values behind
    the paper's rounded ``eToe = 0.609 e0``, ``klin = 1.712/e0``."""
    e0 = p[FMAX_TENDON_STRAIN]
    etoe = 99.0 * e0 * _E3 / (166.0 * _E3 - 67.0)
    return etoe, (1.0 - FTOE) / (e0 - etoe)


@njit(**_KW)
def tendon_force_strain(x, p):
    """Tendon force-strain curve (Thelen 2003 eq 4, OpenSim calcfse and
    calcDfseDtlN): ``(ft/fo, d(ft/fo)/dx)`` at strain ``x = lt/ls - 1``;
    ``FTOE (exp(KTOE x/eToe) - 1)/(exp(KTOE) - 1)`` on ``0 < x <= eToe``,
    ``klin (x - eToe) + FTOE`` above, 0 when slack (``x <= 0``)."""
    etoe, klin = tendon_toe(p)
    if x > etoe:
        return klin * (x - etoe) + FTOE, klin
    if x > 0.0:
        c = FTOE / (_E3 - 1.0)
        e = math.exp(KTOE * x / etoe)
        return c * (e - 1.0), c * KTOE / etoe * e
    return 0.0, 0.0


@njit(**_KW)
def tendon_force(lt, p):
    """Tendon force / fo and its slope ``d(ft/fo)/d lt`` (1/m) at tendon length
    ``lt`` (m): eq (4) at strain ``lt/ls - 1``; ``(0, 0)`` when slack."""
    ls = p[LS]
    f, df = tendon_force_strain(lt / ls - 1.0, p)
    return f, df / ls


@njit(**_KW)
def tendon_slack_stiffness(p):
    """d(ft/fo)/d lt (1/m) at strain 0+: the toe's slope where it starts,
    ``FTOE KTOE/((exp(KTOE) - 1) eToe ls)``; the floor of wanted_velocity."""
    etoe, _ = tendon_toe(p)
    return FTOE * KTOE / ((_E3 - 1.0) * etoe * p[LS])


@njit(**_KW)
def tendon_length_for_force(ft, p):
    """Inverse of eq (4): the tendon length (m) carrying ``ft`` (/fo);
    ``ls`` for ``ft <= 0`` (the slack end), ``ls (1 + eToe ln(1 + ft (e^3 - 1)/FTOE)/3)``
    on the toe, ``ls (1 + eToe + (ft - FTOE)/klin)`` on the linear part."""
    etoe, klin = tendon_toe(p)
    if not ft > 0.0:
        x = 0.0
    elif ft < FTOE:
        x = etoe / KTOE * math.log1p(ft * (_E3 - 1.0) / FTOE)
    else:
        x = etoe + (ft - FTOE) / klin
    return p[LS] * (1.0 + x)


# ---------------------------------------------------------------- fiber curves: eqs (2)-(3)
@njit(**_KW)
def active_force_length(L, p):
    """Active force-length (Thelen 2003 eq 3, OpenSim calcfal / calcDfalDlceN):
    ``(fal, dfal/dL)``, ``fal = exp(-(L - 1)^2/KshapeActive)`` (Gaussian, 1 at L = 1)."""
    d = L - 1.0
    k = p[KSHAPE_ACTIVE]
    f = math.exp(-d * d / k)
    return f, -2.0 * d / k * f


@njit(**_KW)
def passive_force_length(L, p):
    """Passive force-length (Thelen 2003 eq 2, OpenSim calcfpe / calcDfpeDlceN):
    ``(fpe, dfpe/dL)``, ``(exp(kpe (L - 1)/e0) - 1)/(exp(kpe) - 1)`` for L > 1
    (kpe = KshapePassive, e0 = FmaxMuscleStrain; 1 at L = 1 + e0), 0 below.
    The exponent is capped at _EXP_CAP (L >~ 1 + 175 e0/kpe), so it stays finite."""
    if not L > 1.0:
        return 0.0, 0.0
    kpe = p[KSHAPE_PASSIVE]
    e0 = p[FMAX_MUSCLE_STRAIN]
    e = math.exp(min(kpe * (L - 1.0) / e0, _EXP_CAP))
    den = math.exp(kpe) - 1.0
    return (e - 1.0) / den, kpe / e0 * e / den


# ---------------------------------------------------------------- fixed-width pennation
@njit(**_KW)
def min_fiber_length(p):
    """Minimum fiber length / lo (MuscleFixedWidthPennationModel):
    ``sin(pennation_angle_at_optimal)/sin(maximum_pennation_angle)``, or 0.01
    when maximum_pennation_angle is below SimTK::SignificantReal."""
    if p[MAX_PENNATION] > _SIGNIFICANT_REAL:
        return math.sin(p[PENNATION]) / math.sin(p[MAX_PENNATION])
    return _LMIN_NO_PENNATION


@njit(**_KW)
def _geometry(L, p):
    """Clamped fiber and its pennation: ``(Lc, phi, cos phi, d(Lc cos phi)/dL,
    d(cos phi)/dL)``. ``Lc = max(L, Lmin)`` (clampFiberLength); phi =
    ``asin(sin(phi_o)/Lc)`` above Lmin and while that sine is below
    sin(maximum_pennation_angle), else maximum_pennation_angle; 0 when
    phi_o <= SimTK::Eps (calcPennationAngle). Both slopes are 0 below Lmin."""
    lmin = min_fiber_length(p)
    phi_o = p[PENNATION]
    moving = L > lmin
    Lc = L if moving else lmin
    if not phi_o > _SIMTK_EPS:
        return Lc, 0.0, 1.0, 1.0 if moving else 0.0, 0.0
    if moving:
        s = math.sin(phi_o) / Lc
        if s < math.sin(p[MAX_PENNATION]):
            phi = math.asin(s)
            c = math.cos(phi)
            dc = s * s / (Lc * max(c, _COS_FLOOR))
            return Lc, phi, c, c + Lc * dc, dc
        phi = p[MAX_PENNATION]
        c = math.cos(phi)
        return Lc, phi, c, c, 0.0
    phi = p[MAX_PENNATION]
    return Lc, phi, math.cos(phi), 0.0, 0.0


@njit(**_KW)
def pennation_angle(L, p):
    """Pennation angle (rad) of the fixed-width (constant-height parallelogram)
    model at the clamped fiber length: ``asin(sin(phi_o)/L)``, at most
    maximum_pennation_angle (MuscleFixedWidthPennationModel::calcPennationAngle)."""
    return _geometry(L, p)[1]


@njit(**_KW)
def tendon_length(lmt, L, p):
    """Tendon length (m): ``lmt - lo Lc cos(phi)`` with the clamped fiber
    length Lc (fixed-width pennation, calcTendonLength)."""
    Lc, _, c, _, _ = _geometry(L, p)
    return lmt - p[LO] * Lc * c


@njit(**_KW)
def output_force(L, lmt, p):
    """Tendon force (N) = fo ft(lt): what OpenSim's getTendonForce (and the
    actuation) reports, also when the fiber is clamped."""
    return p[FO] * tendon_force(tendon_length(lmt, L, p), p)[0]


# ---------------------------------------------------------------- force-velocity: eqs (6)-(7)
@njit(**_KW)
def _eccentric(p):
    """The constants of the eccentric branch, eq (7), and of its linear
    extrapolation: ``(kb, x0, g0, g1)`` with ``kb = (2 + 2/Af)/(Flen - 1)``
    (eq (7)'s denominator factor; Flen > 1 is checked by the model file's
    schema), ``x0 = th Flen`` the extrapolation threshold (th =
    fv_linear_extrap_threshold), and ``g0``, ``g1`` the law's value and slope
    at ``x0`` (dimensionless)."""
    flen = p[FLEN]
    x0 = p[FV_EXTRAP] * flen
    kb = (2.0 + 2.0 / p[AF]) / (flen - 1.0)
    b0 = kb * max(flen - x0, _DEN_FLOOR)
    return kb, x0, (x0 - 1.0) / b0, kb * (flen - 1.0) / (b0 * b0)


@njit(**_KW)
def _fv_core(x, p):
    """Thelen's velocity law as OpenSim computes it (calcdlceN /
    calcDdlceDaFalFv), divided by ``0.25 + 0.75 a``: ``(g, dg/dx)`` with
    ``dlceN = (0.25 + 0.75 a) g(x)``, ``x = Fm/(a fal)`` (Fm = a fal fv the
    active fiber force / fo). OpenSim's expressions are homogeneous of degree
    0 in ``a fal``, so they depend on x alone:

    - ``x <= 0``: line from (0, -1), slope ``1 + 1/Af`` (OpenSim's extrapolation);
    - ``0 < x <= 1`` eq (6), concentric: ``(x - 1)/(1 + x/Af)``;
    - ``1 < x < th Flen`` eq (7), eccentric: ``(x - 1)(Flen - 1)/((2 + 2/Af)(Flen - x))``;
    - ``x >= th Flen``: the tangent line at the threshold (th = fv_linear_extrap_threshold).
    """
    af = p[AF]
    flen = p[FLEN]
    x0 = p[FV_EXTRAP] * flen
    if x > 0.0 and x < x0:
        if x <= 1.0:
            b = 1.0 + x / af
            return (x - 1.0) / b, (1.0 + 1.0 / af) / (b * b)
        kb, _, _, _ = _eccentric(p)
        b = kb * (flen - x)
        return (x - 1.0) / b, kb * (flen - 1.0) / (b * b)
    if x <= 0.0:
        k = 1.0 + 1.0 / af
        return -1.0 + k * x, k
    _, x0, g0, g1 = _eccentric(p)
    return g0 + g1 * (x - x0), g1


@njit(**_KW)
def _fv_core_inverse(z, p):
    """x with ``_fv_core(x) = z``: each branch inverted in closed form (the
    law is linear-fractional in x on each of its four branches)."""
    af = p[AF]
    flen = p[FLEN]
    if z <= -1.0:
        return (z + 1.0) / (1.0 + 1.0 / af)
    if z <= 0.0:
        return (1.0 + z) / (1.0 - z / af)
    kb, x0, g0, g1 = _eccentric(p)
    if z < g0:
        return (z * kb * flen + 1.0) / (1.0 + z * kb)
    return x0 + (z - g0) / g1


@njit(**_KW)
def _clamp_activation(a, p):
    """OpenSim's clampActivation: a in [minimum_activation, 1]."""
    return min(max(a, p[A_MIN_P]), 1.0)


@njit(**_KW)
def _velocity_state(L, a, lmt, p):
    """Thelen2003Muscle::calcFiberVelocityInfo at (a, L, lmt): ``(v, dv/dL, fv,
    clamped)`` with v = dlceN vmax (1/s). ``Fm = ft/cos(phi) - fpe`` and
    ``x = Fm/(a fal)``; the fiber state is clamped (v = 0, fv = 1) when
    ``L <= Lmin`` and the law would shorten it (isFiberStateClamped)."""
    a = _clamp_activation(a, p)
    s = 0.25 + 0.75 * a
    vmax = p[VMAX]
    Lc, _, c, dlcos, dc = _geometry(L, p)
    ft, dft = tendon_force(lmt - p[LO] * Lc * c, p)
    fal, dfal = active_force_length(Lc, p)
    fpe, dfpe = passive_force_length(Lc, p)
    cg = max(c, _COS_FLOOR)
    fm = ft / cg - fpe
    den = max(a * fal, _DEN_FLOOR)
    x = min(max(fm / den, -_X_CAP), _X_CAP)
    g, dg = _fv_core(x, p)
    v = vmax * s * g
    if L <= min_fiber_length(p):
        if v <= 0.0:
            return 0.0, 0.0, 1.0, True
        return v, 0.0, x, False
    # dFm/dL: the tendon stretch lo d(L cos phi)/dL, the 1/cos(phi) factor, fpe
    dfm = -dft * p[LO] * dlcos / cg - ft * dc / (cg * cg) - dfpe
    dx = (dfm - x * a * dfal) / den
    if abs(x) >= _X_CAP:
        dx = 0.0
    return v, vmax * s * dg * dx, x, False


@njit(**_KW)
def fiber_velocity(L, a, lmt, p):
    """Fiber velocity ``(v, dv/dL)`` in 1/s (Thelen 2003 eqs 6-7 inverted for
    the velocity, OpenSim calcdlceN): OpenSim's getFiberVelocity / lo at
    activation a (clamped to [minimum_activation, 1]), normalized fiber length
    L and musculotendon length lmt (m); dv/dL at fixed a and lmt, analytic.
    0 (and slope 0) when L <= Lmin and the fiber would shorten."""
    v, dv, _, _ = _velocity_state(L, a, lmt, p)
    return v, dv


@njit(**_KW)
def force_velocity_multiplier(L, a, lmt, p):
    """OpenSim's getForceVelocityMultiplier: ``fv = (ft/cos(phi) - fpe)/(a fal)``
    (dimensionless; any sign on the extrapolation branches), 1 when clamped."""
    return _velocity_state(L, a, lmt, p)[2]


@njit(**_KW)
def velocity_bounds(a, p):
    """A bracket ``(vlo, vhi)`` (1/s) for a backward-Euler solve of the fiber
    ODE at activation a (clamped as in fiber_velocity): the velocities of
    ``x = -X_BELOW`` and ``x = th Flen + X_ABOVE`` (x = (ft/cos(phi) -
    fpe)/(a fal), the fv multiplier): ``vlo = -(1 + 10 (1 + 1/Af)) (0.25 +
    0.75 a) vmax`` (-51 vmax at a = 1 with OpenSim's defaults) and ``vhi = (g0 +
    10 g1) (0.25 + 0.75 a) vmax`` with g0, g1 the law's value and slope at the
    threshold (32.8 vmax at a = 1 with the defaults, 174 times g0). Guarantee: every fiber state whose tendon force
    lies within ``[(fpe - 10 a fal) cos(phi), (fpe + (th Flen + 10) a fal) cos(phi)]``
    moves within the bracket, and so does every clamped fiber (v = 0). The law
    is linear and unbounded beyond (extrapolation branches): a state outside
    (e.g. a slack tendon on a stretched fiber at low activation) has a velocity
    outside, and a solve restricted to the bracket returns the end it hits
    (the caller should report it)."""
    a = _clamp_activation(a, p)
    s = 0.25 + 0.75 * a
    glo, _ = _fv_core(-X_BELOW, p)
    ghi, _ = _fv_core(p[FV_EXTRAP] * p[FLEN] + X_ABOVE, p)
    return p[VMAX] * s * glo, p[VMAX] * s * ghi


@njit(**_KW)
def envelope(L, v, p):
    """Tendon-direction forces / fo that the fiber carries at ``(L, v)``:
    ``(fbar_min, fbar_max, fbar_passive, fbar_active)`` = ``((a_min fal
    fv(a_min, v) + fpe) cos(phi), (fal fv(1, v) + fpe) cos(phi), fpe cos(phi),
    fbar_max - fbar_passive)``. ``fv(a, v)`` is the exact inverse of the
    velocity law (eqs 6-7 with OpenSim's extrapolations) at ``v/vmax/(0.25 +
    0.75 a)``, in closed form per branch; unlike OpenSim's calcfvInv it is not
    floored at 0, so for ``v < -vmax`` (faster than the law's concentric
    asymptote at a = 1) the "forces" are negative, and below ``-(0.25 +
    0.75 a_min) vmax`` fbar_min can exceed fbar_max."""
    fal, fpe, c = _fiber_curves_at(L, p)
    f_pas = fpe * c
    f_max = _force_at(fal, fpe, c, v, 1.0, p)
    return _force_at(fal, fpe, c, v, p[A_MIN_P], p), f_max, f_pas, f_max - f_pas


@njit(**_KW)
def _fiber_curves_at(L, p):
    """``(fal, fpe, cos(phi))`` at normalized fiber length ``L`` (eqs 2-3, the
    fixed-width pennation; L floored at the minimum fiber length)."""
    Lc, _, c, _, _ = _geometry(L, p)
    return active_force_length(Lc, p)[0], passive_force_length(Lc, p)[0], c


@njit(**_KW)
def _force_at(fal, fpe, c, v, a, p):
    """``(a fal fv(a, v) + fpe) cos(phi)`` (/fo): the velocity law (eqs 6-7)
    inverted at ``v/vmax/(0.25 + 0.75 a)``."""
    return (a * fal * _fv_core_inverse(v / p[VMAX] / (0.25 + 0.75 * a), p) + fpe) * c


@njit(**_KW)
def force_at(L, v, a, p):
    """Tendon-direction force / fo that the fiber carries at ``(L, v)`` (v in
    1/s) and activation ``a``: ``(a fal fv(a, v) + fpe) cos(phi)``, the
    inverse of the velocity law (eqs 6-7) as in :func:`envelope`, whose ends
    are this at ``a_min`` and 1. Not linear in ``a``: the law's maximal
    shortening velocity scales with ``0.25 + 0.75 a``."""
    fal, fpe, c = _fiber_curves_at(L, p)
    return _force_at(fal, fpe, c, v, a, p)


@njit(**_KW)
def _branch_roots(alpha, beta, gamma, delta, F, f, y):
    """Both roots in a of ``y (gamma F + delta a f) = (0.25 + 0.75 a)(alpha F
    + beta a f)``: one branch ``g = (alpha x + beta)/(gamma x + delta)`` of the
    velocity law at ``x = F/(a f)``, cleared of denominators (a quadratic;
    the leading coefficient ``0.75 beta f`` is negative on every branch).
    Stable form; a negative discriminant (rounding, or no root) counts as 0."""
    A = 0.75 * beta * f
    B = 0.25 * beta * f + 0.75 * alpha * F - y * delta * f
    C = (0.25 * alpha - y * gamma) * F
    disc = max(B * B - 4.0 * A * C, 0.0)
    q = -0.5 * (B + math.copysign(math.sqrt(disc), B))
    if q == 0.0:
        return 0.0, 0.0
    return q / A, C / q


@njit(**_KW)
def activation_for_velocity(L, v, ft, p):
    """The activation a (unclipped) at which fiber_velocity gives ``v`` (1/s)
    when the tendon carries ``ft`` (/fo): ``v/vmax = (0.25 + 0.75 a)
    g(F/(a fal))`` with ``F = ft/cos(phi) - fpe``, solved in closed form on the
    branch that the sign of v and the threshold's velocity select (a
    quadratic per branch). For F > 0 the velocity decreases strictly with a
    from +inf to -inf, so the root is unique (``a = F/fal`` at v = 0). For
    ``F <= 0`` (tendon force at most the passive force) every a shortens the
    fiber at least at ``(0.25 + 0.75 a) vmax``: F = 0 gives the linear
    ``a = -(v/vmax + 0.25)/0.75``, F < 0 the larger root, or the a of the
    fastest-lengthening state when v is out of reach. The clamp at Lmin is
    ignored. NaN-free: fal is floored at 1e-300."""
    Lc, _, c, _, _ = _geometry(L, p)
    fal, _ = active_force_length(Lc, p)
    fpe, _ = passive_force_length(Lc, p)
    f = max(fal, _DEN_FLOOR)
    # capped like fiber_velocity's x (fpe reaches ~1e304 for L >~ 1 + 175 e0/kpe)
    F = min(max(ft / max(c, _COS_FLOOR) - fpe, -_X_CAP), _X_CAP)
    y = min(max(v / p[VMAX], -_X_CAP), _X_CAP)
    af = p[AF]
    flen = p[FLEN]
    k = 1.0 + 1.0 / af
    if not F > 0.0:
        if F == 0.0 or F != F:
            return -(y + 0.25) / 0.75
        B = -0.25 * f + 0.75 * k * F - y * f
        if B * B + 0.75 * f * k * F < 0.0:     # B^2 - 4 A C < 0: v out of reach
            return math.sqrt(-k * F / (3.0 * f))   # the a of the largest v
        r1, r2 = _branch_roots(k, -1.0, 0.0, 1.0, F, f, y)
        return max(r1, r2)
    if y == 0.0:
        return F / f
    kb, x0, g0, g1 = _eccentric(p)
    a_thr = F / (f * x0)
    if y < 0.0:          # concentric, eq (6): 0 < x < 1, a in (F/f, inf)
        r1, r2 = _branch_roots(1.0, -1.0, 1.0 / af, 1.0, F, f, y)
        a_lo, a_hi = F / f, math.inf
    elif y < (0.25 + 0.75 * a_thr) * g0:      # eccentric, eq (7): 1 < x < th Flen
        r1, r2 = _branch_roots(1.0 / kb, -1.0 / kb, -1.0, flen, F, f, y)
        a_lo, a_hi = a_thr, F / f
    else:                # beyond the threshold: the tangent line
        r1, r2 = _branch_roots(g1, g0 - g1 * x0, 0.0, 1.0, F, f, y)
        a_lo, a_hi = 0.0, a_thr
    d1 = max(a_lo - r1, r1 - a_hi, 0.0)
    d2 = max(a_lo - r2, r2 - a_hi, 0.0)
    return r1 if d1 <= d2 else r2


@njit(**_KW)
def wanted_velocity(L, lmt, lmt_dot, ft_rate, p):
    """The fiber velocity v (1/s) that makes the tendon force change at
    ``ft_rate`` (N/s) while the musculotendon lengthens at ``lmt_dot`` (m/s),
    from the tendon's local stiffness k_t = fo d(ft/fo)/d lt and the geometry
    ``d lt/dt = lmt_dot - lo v d(L cos phi)/dL`` (= ``lmt_dot - lo v/cos(phi)``,
    fixed width): ``v = cos(phi) (lmt_dot - ft_rate/k_t)/lo``. A slack tendon
    (k_t = 0) uses the stiffness at strain 0+, the toe's starting slope
    (tendon_slack_stiffness): the velocity then takes the tendon up to its
    slack length at the rate the first tension needs, and stays continuous
    with the taut side; a zero floor would divide by zero. At L <= Lmin the
    geometry of Lmin is used (the limit from above)."""
    Lc, _, c, _, _ = _geometry(L, p)
    _, k = tendon_force(lmt - p[LO] * Lc * c, p)
    k = max(k, tendon_slack_stiffness(p))
    return c * (lmt_dot - ft_rate / (p[FO] * k)) / p[LO]


# ---------------------------------------------------------------- activation dynamics
@njit(**_KW)
def a_min(p):
    """minimum_activation (dimensionless): the floor of activation and excitation."""
    return p[A_MIN_P]


@njit(**_KW)
def activation_rate(u, a, p):
    """da/dt (1/s), MuscleFirstOrderActivationDynamicModel::calcDerivative:
    ``(u - a)/tau`` with a clamped to [a_min, 1], ``tau = tau_act (0.5 + 1.5 a)``
    if ``u > a``, else ``tau_deact/(0.5 + 1.5 a)`` (Thelen 2003 eq 1). u is clamped to
    [a_min, 1], the muscle's control bounds (OpenSim sets min_control =
    minimum_activation and max_control = 1; calcDerivative itself does not clamp u)."""
    a = _clamp_activation(a, p)
    u = _clamp_activation(u, p)
    w = 0.5 + 1.5 * a
    if u > a:
        return (u - a) / (p[TAU_ACT] * w)
    return (u - a) * w / p[TAU_DEACT]


@njit(**_KW)
def activation_step(u, a, h, p):
    """Activation after ``h`` s with u held (activation_rate, integrated
    exactly; a and u clamped to [a_min, 1]; a moves monotonically towards u
    so the branch never changes). With ``d = |u - a|``:

    - rise: ``tau_act (0.5 + 1.5 u) ln(d0/d1) - 1.5 tau_act (d0 - d1) = h``,
      solved for ``S = ln d1`` by Newton from ``S = ln d0 - k d0 - h/(tau_act
      (0.5+1.5u))`` (``k = 1.5/(0.5+1.5u)``; the function is concave and
      increasing, so the iterates rise monotonically to the root);
    - fall: ``d/(0.5 + 1.5 a)`` decays as ``exp(-(0.5 + 1.5 u) h/tau_deact)``,
      closed form."""
    a = _clamp_activation(a, p)
    u = _clamp_activation(u, p)
    if not h > 0.0 or u == a:
        return a
    c = 0.5 + 1.5 * u
    if u > a:
        d0 = u - a
        k = 1.5 / c
        rhs = math.log(d0) - k * d0 - h / (p[TAU_ACT] * c)
        S = rhs
        for _ in range(60):
            e = math.exp(S)
            step = (rhs - S + k * e) / (1.0 - k * e)
            S += step
            if abs(step) <= 1e-15 * max(1.0, abs(S)):
                break
        return u - math.exp(S)
    d0 = a - u
    r = d0 / (c + 1.5 * d0) * math.exp(-c * h / p[TAU_DEACT])
    return u + c * r / (1.0 - 1.5 * r)


@njit(**_KW)
def _time_to_reach(u, a, a1, p):
    """Time (s) activation_rate needs to take a to a1 with u held, and its
    derivative in u: the separable integral of Thelen's eq (1). Rising
    (``a < a1 < u``): ``tau_act ((0.5 + 1.5u) ln((u - a)/(u - a1)) - 1.5 (a1 - a))``;
    falling (``u < a1 < a``): ``tau_deact (ln((a - u)/(a1 - u)) + ln((0.5 + 1.5 a1)/(0.5 + 1.5 a)))/(0.5 + 1.5 u)``."""
    c = 0.5 + 1.5 * u
    if a1 > a:
        lg = math.log((u - a) / (u - a1))
        t = p[TAU_ACT] * (c * lg - 1.5 * (a1 - a))
        dt = p[TAU_ACT] * (1.5 * lg + c * (1.0 / (u - a) - 1.0 / (u - a1)))
        return t, dt
    lg = math.log((a - u) / (a1 - u)) + math.log((0.5 + 1.5 * a1) / (0.5 + 1.5 * a))
    t = p[TAU_DEACT] * lg / c
    dlg = -1.0 / (a - u) + 1.0 / (a1 - u)
    return t, p[TAU_DEACT] * (dlg / c - 1.5 * lg / (c * c))


#: Machine epsilon, and the width (in it, relative) at which excitation_for_activation's
#: bracket is spent: 4 ulps, so a bracket one or two floats wide ends the search (a test at
#: 2e-16, under one ulp of some u, let the Newton run to its cap of 200 there).
_EPS: float = 2.220446049250313e-16
_U_ULPS: float = 4.0
#: ... and the time residual (relative to dt) below which it stops: the roundoff of the time
#: law's terms, measured 2-10 ulps of dt once the Newton has converged (it then wandered in
#: that noise for up to 10 more evaluations).
_T_ULPS: float = 64.0


@njit(**_KW)
def excitation_for_activation(a_target, a, dt, p):
    """The constant excitation u in [a_min, 1] that takes a to a_target in dt
    s (the inverse of activation_step), clipped: 1 (or a_min) when even the
    full (or minimal) excitation cannot get there. Solves ``T(u) = dt`` for the
    time T of _time_to_reach, which is monotone in u (infinite at u =
    a_target), by Newton's method safeguarded with bisection on the bracket
    between a_target and the clip value, until the time residual is within 64 ulps
    of dt (its roundoff), the bracket is 4 ulps wide or a Newton step is at most one
    ulp. a is clamped to [a_min, 1];
    ``dt <= 0`` returns a_target clipped."""
    lo_ = p[A_MIN_P]
    a = _clamp_activation(a, p)
    if not dt > 0.0 or a_target == a:
        return _clamp_activation(a_target, p)
    if a_target > a:
        if a_target >= 1.0 or _time_to_reach(1.0, a, a_target, p)[0] >= dt:
            return 1.0
        u_in, u_out = a_target, 1.0        # T(u_in) = +inf > dt >= T(u_out)
    else:
        if a_target <= lo_ or _time_to_reach(lo_, a, a_target, p)[0] >= dt:
            return lo_
        u_in, u_out = a_target, lo_
    # first guess: the linear ODE with tau frozen at the midpoint's activation
    am = 0.5 * (a + a_target)
    tau = p[TAU_ACT] * (0.5 + 1.5 * am) if a_target > a else p[TAU_DEACT] / (0.5 + 1.5 * am)
    e = math.exp(-dt / tau)
    u = (a_target - a * e) / (1.0 - e)
    for _ in range(200):
        if not (min(u_in, u_out) < u < max(u_in, u_out)):
            u = 0.5 * (u_in + u_out)
        t, dtdu = _time_to_reach(u, a, a_target, p)
        r = t - dt
        if r > 0.0:
            u_in = u
        else:
            u_out = u
        if abs(r) <= _T_ULPS * _EPS * dt or abs(u_out - u_in) <= _U_ULPS * _EPS * abs(u):
            break
        u_new = u - r / dtdu if dtdu != 0.0 else 0.5 * (u_in + u_out)
        if abs(u_new - u) <= _EPS * abs(u):
            u = u_new
            break
        u = u_new
    return min(max(u, lo_), 1.0)


# ---------------------------------------------------------------- static equilibrium
@njit(**_KW)
def _equilibrium_residual(a, lmt, L, p):
    """Tendon force minus the fiber force along the tendon at v = 0 (fv(0) = 1), / fo."""
    Lc, _, c, _, _ = _geometry(L, p)
    fal, _ = active_force_length(Lc, p)
    fpe, _ = passive_force_length(Lc, p)
    ft, _ = tendon_force(lmt - p[LO] * Lc * c, p)
    return ft - (a * fal + fpe) * c


@njit(**_KW)
def equilibrium_fiber_length(a, lmt, p):
    """Static equilibrium at v = 0: ``(L, has_root)`` with ``ft(lt(L)) = (a
    fal(L) + fpe(L)) cos(phi(L))`` (fv(0) = 1; the fiber_velocity of that
    state is 0), a clamped to [a_min, 1] as fiber_velocity does.

    The residual is negative at the slack end ``L_s = sqrt(((lmt - ls)/lo)^2 +
    sin(phi_o)^2)`` (tendon force 0, fal > 0). A scan from L_s down to Lmin
    (EQ_SCAN points, denser near L_s, where a compliant toe can make several
    roots) finds the first point with a positive residual, then bisection to
    the last bit (:func:`nmsim.muscle.families.equilibrium.longest_root`,
    shared with millard2012): the longest-fiber root (OpenSim's own Newton starts near the
    slack end, at tendon strain 0.01). ``(L_s, False)`` when no sample is
    positive (``(Lmin, False)`` when even Lmin leaves the tendon slack)."""
    a = _clamp_activation(a, p)
    lmin = min_fiber_length(p)
    hn = math.sin(p[PENNATION]) if p[PENNATION] > _SIMTK_EPS else 0.0
    d = (lmt - p[LS]) / p[LO]
    # the fiber length along the tendon at Lmin
    _, _, cmin, _, _ = _geometry(lmin, p)
    if d <= lmin * cmin:
        return lmin, False
    return _eq.longest_root(_eq.THELEN2003, a, lmt, max(math.sqrt(d * d + hn * hn), lmin), lmin, p)


@njit(**_KW)
def fiber_length_for_tendon(lmt, lt, p):
    """Inverse of :func:`tendon_length` in L (/lo) for fixed-width pennation:
    the fiber's projection ``lmt - lt`` (m) and its constant height
    ``lo sin(phi_o)`` give ``L = sqrt((lmt - lt)^2 + (lo sin phi_o)^2)/lo``,
    at least the minimum fiber length (calcFiberLengthAlongTendon inverted)."""
    h = p[LO] * math.sin(p[PENNATION])
    x = lmt - lt
    return max(math.sqrt(x * x + h * h) / p[LO], min_fiber_length(p))


# ---------------------------------------------------------------- rigid tendon (static optimization)
@njit(**_KW)
def rigid_tendon_state(lmt, lmt_dot, p):
    """The fiber with an inextensible tendon (``lt = ls``), as OpenSim 4.6's
    Static Optimization sees a Thelen2003Muscle
    (Thelen2003Muscle::calcInextensibleTendonActiveFiberForce): ``(L, v,
    fbar_passive, fbar_active)``, forces / fo along the tendon.

    - fiber length (fixed width, MuscleFixedWidthPennationModel::calcFiberLength):
      ``L = sqrt(sin(phi_o)^2 + ((lmt - ls)/lo)^2)`` when the fiber along the
      tendon ``(lmt - ls)/lo`` is at least ``Lmin cos(maximum_pennation_angle)``,
      else ``Lmin`` (:func:`min_fiber_length`);
    - fiber velocity (calcFiberVelocity with a tendon velocity of 0):
      ``v = cos(phi) lmt_dot/lo`` (1/s);
    - active force at full activation (calcActiveFiberForceAlongTendon with
      a = 1): ``fal(L) fv(v) cos(phi)``, eqs (3) and (6)-(7) inverted for fv at
      a = 1 (``v/vmax = g(fv)``, the closed-form inverse of OpenSim's
      calcfvInv, floored at 0 as calcfvInv is); 0 when ``L <= Lmin``;
    - passive ``fpe(L) cos(phi)`` (eq 2). OpenSim's SO leaves it out (it
      overrides the whole actuation with ``a fo fbar_active``).

    The static-optimization force is linear in the activation:
    ``f = fo (fbar_passive + a fbar_active)``."""
    lmin = min_fiber_length(p)
    x_at = (lmt - p[LS]) / p[LO]
    L = fiber_length_for_tendon(lmt, p[LS], p) if x_at >= lmin * math.cos(p[MAX_PENNATION]) else lmin
    Lc, _, c, _, _ = _geometry(L, p)
    v = c * lmt_dot / p[LO]
    fpe, _ = passive_force_length(Lc, p)
    if not L > lmin:
        return L, v, fpe * c, 0.0
    fal, _ = active_force_length(Lc, p)
    fv = max(_fv_core_inverse(v / p[VMAX], p), 0.0)
    return L, v, fpe * c, fal * fv * c


#: Curvature factor of the fiber solve's landing-point stop (s), see
#: :func:`nmsim.muscle.families.dispatch.fiber_curvature_s`: measured at most 337 s
#: ``|dv/dL|`` over the 29,853 solves (first step > 1e-9) of an arm26 forward run under
#: excitations sweeping [0.05, 0.95] (``benchmarks/fiber_stats.py``, 2026-12-20), where
#: the force-velocity inverse meets its linear extrapolations; Rengifo's 10 s, which
#: this family used before, was 34x too small. 1000 s keeps a margin of about 3.
FIBER_CURVATURE_S = 1000.0


@njit(**_KW)
def valid_ranges(p):
    """The family's validity limits: ``(L_lo, L_hi, lt_rupture)``: the fiber
    range OpenSim's Thelen2003Muscle enforces (from :func:`min_fiber_length`,
    where it clamps the fiber, to :data:`FIBER_MAX`; lo) and the tendon length
    taken as rupture, ``(1 + TENDON_RUPTURE_STRAIN) ls`` (m)."""
    return min_fiber_length(p), FIBER_MAX, (1.0 + TENDON_RUPTURE_STRAIN) * p[LS]


# the equilibrium search shared with millard2012 (it imports this module: looked up at compile time)
from nmsim.muscle.families import equilibrium as _eq  # noqa: E402
