"""The Hill-type musculotendon unit of Rengifo et al. (2010), Section 2.

Every law of the family is written once here, as a small compiled scalar
function; the closed-loop kernel composes them and the NumPy functions of
:mod:`nmsim.muscle` are vectorized views of the same functions.

Notation: ``L = lbar = lm/lo`` (normalized fiber length), ``v = vbar =
dL/dt`` (1/s, shortening < 0), forces normalized by ``fo`` unless stated.
A muscle's parameters are one row ``p`` of the packed muscle table, in the
order of :attr:`Rengifo2010.parameters` (the indices below are derived from
that order, never kept in sync by hand). Pennation is zero.

Laws (paper's equation numbers):

- (1)  activation dynamics, first order, ``tau_a`` up / ``tau_d`` down;
- (2)  linear tendon ``ft = Kt (lt - ls)/ls`` for ``lt > ls``, 0 when slack;
- (4)  active force-length ``fl``; passive ``fp = 2.5/(1 + exp(-12 (L - 1.425)))``;
- (5)  force-velocity ``fv``; (8) its inverse ``gcd``;
- (9)-(10) contraction dynamics ``dL/dt = gcd((ft - fp)/(a fl))``;
- (12) envelope ``[fp + a_min fl fv, fp + fl fv]``.

Divisions are guarded (a fault becomes a saturated branch or a flag upstream,
never a NaN reported as success); functions are compiled with numba's
``error_model="numpy"`` so nothing raises inside the kernel.
"""

from __future__ import annotations

import math

from numba import njit

from nmsim.muscle.families.base import MuscleFamily, Parameter

#: Minimal activation a_min (paper, after (9)): keeps (9) from dividing by zero.
A_MIN: float = 1e-6
#: Lower bound of the middle branch of (5), 1/s (paper, from Zajac 1989).
V_MIN: float = -1.0
#: fv at v_min, deduced in the paper: 2 / (1 + e^6) ~= 0.004945.
FV_MIN: float = 2.0 / (1.0 + math.exp(6.0))
#: Eccentric force plateau of (5) (paper, from Zajac 1989).
FV_MAX: float = 1.8
#: Upper bound of the middle branch of (5), 1/s: -(1/6) ln(2/1.8 - 1) ~= 0.36620.
V_MAX: float = -math.log(2.0 / FV_MAX - 1.0) / 6.0
#: Passive curve: fp = FP_SCALE / (1 + exp(-FP_SLOPE (L - FP_SHIFT))).
FP_SCALE, FP_SLOPE, FP_SHIFT = 2.5, 12.0, 1.425
#: Active force-length (4): fl = sig(FL_SLOPE (L - FL_LOW)) + sig(-FL_SLOPE (L - FL_HIGH)) - 1.
FL_SLOPE, FL_LOW, FL_HIGH = 12.0, 0.6, 1.4
#: Force-velocity slope of (5).
FV_SLOPE = 6.0
#: Tendon strain at rupture: lt = 1.1 ls (paper, Section 2.2, from Zajac 1989).
TENDON_RUPTURE_STRAIN = 0.1
#: Curvature factor of the fiber solve's landing-point stop (s): for ``v = gcd(f(L))``
#: the curvature of (8) gives ``K = |g''|/(2|g'|) <~ (FV_SLOPE / 2) |dv/dL|`` = 3 s
#: ``|dv/dL|`` (``gcd'' = 6 s (f - 1) gcd'^2``), measured at most 1.8 s ``|dv/dL|`` over
#: the 300,000 solves of the (21) and (27) paper runs (``benchmarks/fiber_stats.py``);
#: 10 s keeps a margin. At a kink of (8), or where ``a`` is tiny, ``|dv/dL|`` is huge
#: and the estimate sends the solve on.
FIBER_CURVATURE_S = 10.0
#: Normalized fiber lengths over which the curves (4)-(5) are fitted, lo: outside, the
#: state is flagged FLAG_FIBER_RANGE (information).
FIBER_RANGE = (0.25, 1.75)

# fl's two sigmoids and fp share their slope, so with e2 = exp(12 (L - 1.4)):
# exp(-12 (L - 0.6)) = exp(-12 (1.4 - 0.6)) / e2 and exp(-12 (L - 1.425)) =
# exp(12 (FP_SHIFT - FL_HIGH)) / e2: one exp serves all three.
assert FL_SLOPE == FP_SLOPE
_FP_FACTOR = math.exp(FP_SLOPE * (FP_SHIFT - FL_HIGH))
_FL_FACTOR = math.exp(-FL_SLOPE * (FL_HIGH - FL_LOW))
#: Smallest a fl used as a divisor in (9); fl underflows to exactly 0 for L >~ 4.5.
_DEN_FLOOR = 1e-300

_KW = dict(cache=True, error_model="numpy")


class Rengifo2010(MuscleFamily):
    """Rengifo, Aoustin, Plestan & Chevallereau (2010), J. Biomech. Eng. 132(4),
    Section 2: activation (1), linear tendon (2), sigmoid curves (4)-(5) and
    the inverse (8), zero pennation.

    >>> Rengifo2010.parameter_names()
    ('fo', 'lo', 'ls', 'Kt', 'tau_a', 'tau_d')
    """

    name = "rengifo2010"
    citation = "Rengifo C, Aoustin Y, Plestan F, Chevallereau C (2010) J Biomech Eng 132(4):041009"
    parameters = {
        "fo": Parameter("N", "maximal isometric force"),
        "lo": Parameter("m", "optimal fiber length"),
        "ls": Parameter("m", "tendon slack length"),
        "Kt": Parameter("-", "tendon stiffness of (2): ft = Kt (lt - ls)/ls fo"),
        "tau_a": Parameter("s", "activation time constant of (1)"),
        "tau_d": Parameter("s", "deactivation time constant of (1)"),
    }
    a_min = A_MIN


FO, LO, LS, KT, TAU_A, TAU_D = (list(Rengifo2010.parameters).index(k)
                                for k in ("fo", "lo", "ls", "Kt", "tau_a", "tau_d"))
N_PARAMS = len(Rengifo2010.parameters)


# ---------------------------------------------------------------- curves (4), (5), (8)
@njit(**_KW)
def curves(L):
    """fl (4), fp and their slopes at ``L``: ``(fl, fp, dfl/dL, dfp/dL)``,
    normalized by fo (dimensionless). One exp for the four values; the
    ``1/(1 + c/e2)`` form keeps the limits exact where ``e2`` under- or
    overflows (|L| >~ 60)."""
    e2 = math.exp(FL_SLOPE * (L - FL_HIGH))
    s1 = 1.0 / (1.0 + _FL_FACTOR / e2)
    s2 = 1.0 / (1.0 + e2)
    s3 = 1.0 / (1.0 + _FP_FACTOR / e2)
    fl = s1 + s2 - 1.0
    dfl = FL_SLOPE * (s1 * (1.0 - s1) - s2 * (1.0 - s2))
    return fl, FP_SCALE * s3, dfl, FP_SCALE * FP_SLOPE * s3 * (1.0 - s3)


@njit(**_KW)
def fl(L):
    """Active force-length relation (4), dimensionless; ``fl(1) = 0.98367``."""
    return curves(L)[0]


@njit(**_KW)
def fp(L):
    """Passive fiber force / fo, dimensionless; ``fp(1.425) = 1.25``."""
    return curves(L)[1]


@njit(**_KW)
def fv(v):
    """Force-velocity relation (5), dimensionless; ``v`` in 1/s. Saturated to
    FV_MIN below V_MIN and exactly FV_MAX at and above V_MAX."""
    if v >= V_MAX:
        return FV_MAX
    if v < V_MIN:
        v = V_MIN
    return 2.0 / (1.0 + math.exp(-FV_SLOPE * v))


@njit(**_KW)
def gcd(f):
    """Inverse force-velocity relation (8): ``(vbar, d vbar/d f)``, 1/s.
    ``-(1/6) ln(2/f - 1)`` on ``[FV_MIN, FV_MAX]``, V_MIN below (also f <= 0),
    V_MAX above; the slope is 0 on the saturated branches."""
    if f < FV_MIN or f != f:
        return V_MIN, 0.0
    if f > FV_MAX:
        return V_MAX, 0.0
    return -math.log(2.0 / f - 1.0) / FV_SLOPE, 2.0 / (FV_SLOPE * f * (2.0 - f))


# ---------------------------------------------------------------- tendon (2), contraction (9)-(11)
@njit(**_KW)
def tendon_force(lt, p):
    """Tendon force (2) / fo and its slope ``d(ft/fo)/d lt`` (1/m): linear
    above slack, zero below (a slack tendon carries no force). ``lt`` in m."""
    ls = p[LS]
    if lt > ls:
        return p[KT] * (lt - ls) / ls, p[KT] / ls
    return 0.0, 0.0


@njit(**_KW)
def tendon_stiffness(lt, p):
    """Slope of (2) in N/m, ``Kt fo / ls``: the taut branch's, also used when
    slack so the inner loop (feedback linearization of (11)) stays defined."""
    return p[KT] * p[FO] / p[LS]


@njit(**_KW)
def tendon_length_for_force(ft, p):
    """Inverse of (2) on its taut branch: the tendon length (m) carrying
    ``ft`` (/fo, >= 0): ``ls (1 + ft/Kt)``."""
    return p[LS] * (1.0 + ft / p[KT])


@njit(**_KW)
def tendon_length(lmt, L, p):
    """Tendon length ``lt = lmt - L lo`` (m), zero pennation (Fig. 2)."""
    return lmt - L * p[LO]


@njit(**_KW)
def fiber_length_for_tendon(lmt, lt, p):
    """Inverse of :func:`tendon_length` in L: ``(lmt - lt)/lo`` (zero pennation)."""
    return (lmt - lt) / p[LO]


@njit(**_KW)
def output_force(L, lmt, p):
    """Output force (11) in N: ``fo Kt (lmt - L lo - ls)/ls``, 0 when slack."""
    return p[FO] * tendon_force(lmt - L * p[LO], p)[0]


@njit(**_KW)
def _fv_star_terms(L, a, lmt, p):
    """(9) and the terms of its slope: ``(fv*, a, a fl, dft/dlt, dfl/dL,
    dfp/dL)`` with ``a`` floored at A_MIN and ``a fl`` at 1e-300."""
    if a < A_MIN:
        a = A_MIN
    ft, dft_dlt = tendon_force(lmt - L * p[LO], p)
    fl_, fp_, dfl, dfp = curves(L)
    den = a * fl_
    if den < _DEN_FLOOR:
        den = _DEN_FLOOR
    return (ft - fp_) / den, a, den, dft_dlt, dfl, dfp


@njit(**_KW)
def fv_star(L, a, lmt, p):
    """The argument of (8) from the fiber equilibrium (7), equation (9):
    ``fv* = (ft(lmt - L lo) - fp(L)) / (a fl(L))`` (dimensionless, forces /
    fo), ``a`` floored at A_MIN and ``a fl`` at 1e-300 (fl is exactly 0 for
    L >~ 4.5)."""
    return _fv_star_terms(L, a, lmt, p)[0]


@njit(**_KW)
def fiber_velocity(L, a, lmt, p):
    """Contraction dynamics (10) with (8)-(9): ``(dL/dt, d(dL/dt)/dL)``, 1/s.

    ``fv* = (ft - fp) / (a fl)`` (9) (:func:`fv_star`: with ``a`` floored at
    A_MIN and ``a fl`` at 1e-300, fl being exactly 0 for L >~ 4.5, the
    quotient then saturates (8) instead of dividing by zero); the slope is the
    stiff eigenvalue of the fiber ODE (0 on the saturated branches)."""
    f, a, den, dft_dlt, dfl, dfp = _fv_star_terms(L, a, lmt, p)
    v, dv_df = gcd(f)
    if dv_df == 0.0:
        return v, 0.0
    dnum = -dft_dlt * p[LO] - dfp
    df = (dnum - f * a * dfl) / den
    return v, dv_df * df


@njit(**_KW)
def envelope_curves(L, v):
    """Normalized force envelope (12) at ``(L, v)``: ``(fbar_min, fbar_max,
    fp, fl fv)`` = ``(fp + a_min fl fv, fp + fl fv, fp, fl fv)``."""
    fl_, fp_, _, _ = curves(L)
    act = fl_ * fv(v)
    return fp_ + A_MIN * act, fp_ + act, fp_, act


@njit(**_KW)
def envelope(L, v, p):
    """The family contract's envelope: (12) at ``(L, v)`` (:func:`envelope_curves`;
    the curves of (12) carry no per-muscle parameter)."""
    return envelope_curves(L, v)


@njit(**_KW)
def force_at(L, v, a, p):
    """Tendon force / fo that (8)-(9) carry at ``(L, v)`` and activation ``a``:
    ``fp + a fl fv`` (the ends of (12) are this at ``A_MIN`` and 1)."""
    _, _, fp_, act = envelope_curves(L, v)
    return fp_ + a * act


@njit(**_KW)
def activation_for_velocity(L, v, ft, p):
    """The activation that makes (9) give ``v`` at tendon force ``ft`` (/fo):
    ``a = (ft - fp) / (fl fv(v))`` (the middle branch of (8) inverted);
    unclipped, the divisor floored at 1e-300."""
    fl_, fp_, _, _ = curves(L)
    act = fl_ * fv(v)
    if act < _DEN_FLOOR:
        act = _DEN_FLOOR
    return (ft - fp_) / act


@njit(**_KW)
def wanted_velocity(L, lmt, lmt_dot, ft_rate, p):
    """The fiber velocity (1/s) that makes the tendon force (11) change at
    ``ft_rate`` N/s while ``lmt`` changes at ``lmt_dot`` m/s: differentiating
    (11), ``dft/dt = k_t (dlmt/dt - lo v)`` with ``k_t = Kt fo/ls`` (N/m,
    :func:`tendon_stiffness`, also used when slack), so
    ``v = (lmt_dot - ft_rate/k_t)/lo``."""
    return (lmt_dot - ft_rate / tendon_stiffness(lmt - L * p[LO], p)) / p[LO]


@njit(**_KW)
def velocity_bounds(a, p):
    """Bracket of (10) for a backward-Euler solve: ``gcd`` (8) is saturated to
    ``[V_MIN, V_MAX]`` (1/s) whatever the state."""
    return V_MIN, V_MAX


@njit(**_KW)
def a_min(p):
    """Minimal activation of (9), A_MIN (the same for every muscle)."""
    return A_MIN


# ---------------------------------------------------------------- activation (1)
@njit(**_KW)
def activation_rate(u, a, p):
    """Activation dynamics (1): ``da/dt = (u - a)/tau`` (1/s), ``tau = tau_a``
    if ``u >= a`` else ``tau_d``."""
    tau = p[TAU_A] if u >= a else p[TAU_D]
    return (u - a) / tau


@njit(**_KW)
def activation_step(u, a, h, p):
    """Exact solution of (1) over ``h`` s with ``u`` held: ``u + (a - u)
    exp(-h/tau)`` (the branch cannot change within the step: a moves
    monotonically towards u)."""
    tau = p[TAU_A] if u >= a else p[TAU_D]
    return u + (a - u) * math.exp(-h / tau)


@njit(**_KW)
def excitation_for_activation(a_target, a, dt, p):
    """The constant excitation that takes (1) from ``a`` to ``a_target`` in
    ``dt`` s: ``(a_target - a e)/(1 - e)``, ``e = exp(-dt/tau)``, clipped to
    ``[A_MIN, 1]``."""
    tau = p[TAU_A] if a_target >= a else p[TAU_D]
    e = math.exp(-dt / tau)
    u = (a_target - a * e) / (1.0 - e)
    return min(max(u, A_MIN), 1.0)


# ---------------------------------------------------------------- static equilibrium (7)
@njit(**_KW)
def equilibrium_fiber_length(a, lmt, p):
    """Fiber length at rest (``v = 0``, ``fv = 1``) from (7): the root of
    ``ft(lmt - L lo) - fp(L) - a fl(L)`` on ``[0.05, (lmt - ls)/lo]`` by 200
    bisections; ``(lmt - ls)/lo`` (tendon at slack) when there is no root.
    Returns ``(L, has_root)``."""
    hi = (lmt - p[LS]) / p[LO]
    lo_ = min(0.05, hi)

    def resid(L):
        fl_, fp_, _, _ = curves(L)
        return tendon_force(lmt - L * p[LO], p)[0] - fp_ - a * fl_

    if not resid(lo_) > 0.0:
        return hi, False
    for _ in range(200):
        mid = 0.5 * (lo_ + hi)
        if resid(mid) > 0.0:
            lo_ = mid
        else:
            hi = mid
    return 0.5 * (lo_ + hi), True


# ---------------------------------------------------------------- rigid tendon (static optimization)
@njit(**_KW)
def rigid_tendon_state(lmt, lmt_dot, p):
    """The fiber with an inextensible tendon (``lt = ls`` in (2), zero
    pennation): ``(L, v, fbar_passive, fbar_active)`` = ``((lmt - ls)/lo,
    lmt_dot/lo, fp(L), fl(L) fv(v))``, forces / fo ((4), (5)); the
    static-optimization force ``f = fo (fp + a fl fv)`` is linear in a (12)."""
    L = (lmt - p[LS]) / p[LO]
    v = lmt_dot / p[LO]
    fl_, fp_, _, _ = curves(L)
    return L, v, fp_, fl_ * fv(v)


@njit(**_KW)
def valid_ranges(p):
    """The family's validity limits: ``(L_lo, L_hi, lt_rupture)``, the fiber
    range of the fitted curves (:data:`FIBER_RANGE`, lo) and the tendon length
    at rupture ``(1 + TENDON_RUPTURE_STRAIN) ls`` (m, Section 2.2)."""
    return FIBER_RANGE[0], FIBER_RANGE[1], (1.0 + TENDON_RUPTURE_STRAIN) * p[LS]
