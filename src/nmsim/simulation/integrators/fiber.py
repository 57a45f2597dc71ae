"""Backward Euler on the stiff contraction dynamics (10), one muscle at a time."""

from __future__ import annotations

import math

from numba import njit

from nmsim.muscle.families import dispatch as fam

#: Newton iteration cap of the fiber solve (bisection alone needs ~50 from h*1.37).
FIBER_MAX_ITER = 60
#: Relative step size at which the fiber Newton stops (the quadratic
#: convergence makes the next step ~1e-24: the root is at roundoff).
FIBER_RTOL = 1e-12
#: The fiber Newton also stops after a step ``s`` whose landing point is
#: already at the root to FIBER_LANDING_RTOL (relative), by quadratic
#: convergence: its error is ``K s^2`` with ``K = |g''| / (2 |g'|)``, bounded
#: by ``S |dv/dL|`` with ``S`` (s) a property of the family's velocity law
#: (:func:`nmsim.muscle.families.dispatch.fiber_curvature_s`: rengifo2010
#: 10 s, thelen2003 1000 s, each measured by ``benchmarks/fiber_stats.py``), or
#: the family's own estimate where it writes the step's residual directly
#: (:func:`nmsim.muscle.families.dispatch.backward_euler_residual`: millard2012's
#: damped tendon, 32 times its residual's |R''| / (2 |R'|) at the iterate).
FIBER_LANDING_RTOL = 1e-14
#: |g| above which a solve that ended on a bracket end is reported (it is not a root there).
_END_TOL = 1e-10


@njit(cache=True, error_model="numpy", _nrt=False)
def fiber_backward_euler(family, L0, a, lmt, h, p, v_guess):
    """One backward-Euler step of (10) over ``h`` s: the root of
    ``g(L) = L - L0 - h v(L, a, lmt)`` (dimensionless), ``v`` the contraction
    dynamics of the muscle's ``family`` (a code of
    :data:`nmsim.muscle.families.dispatch.FAMILY_CODES`).

    ``v`` is bounded by the family's ``velocity_bounds(a) = [v_lo, v_hi]``
    (rengifo2010: ``gcd`` (8) saturates there), so the root lies in the bracket
    ``L0 + h [v_lo, v_hi]``; Newton, started from ``L0 + h v_guess`` (NaN:
    the explicit-Euler predictor), is safeguarded by bisection: a Newton step
    is taken if it lands inside the current bracket, or on one of the initial
    (never evaluated) ends, where (8) is flat and the root lies exactly; a step
    onto an end already evaluated (where g != 0) would never shrink the
    bracket, so it is replaced by bisection. It stops after a Newton step of
    at most FIBER_RTOL (relative), or one whose landing point's estimated
    error ``K step^2`` (by default ``K = S max(|dv/dL|, 1/s)``, ``S`` the family's
    :func:`~nmsim.muscle.families.dispatch.fiber_curvature_s`; millard2012's damped
    tendon estimates K from its residual's own derivatives) is at most
    FIBER_LANDING_RTOL (relative), and returns that landing point: with the
    kernel's velocity predictor most solves take one evaluation of (10).
    A rigid tendon (:func:`~nmsim.muscle.families.dispatch.tendon_is_rigid`) has
    no equation to solve: ``L`` is the path's fiber length at ``lmt``.
    Returns ``(L, capped)``, ``capped`` True if FIBER_MAX_ITER was reached, or
    if the solve ended on a bracket end where ``g != 0`` (the velocity law
    left the family's bounds: the result is the bound, not a root).
    """
    if fam.tendon_is_rigid(family, p):    # no fiber state: the path's fiber, exactly
        return fam.rigid_fiber_length(family, lmt, p), False
    if fam.has_own_residual(family):
        L, capped, _, _, _ = fiber_newton(family, L0, a, lmt, h, p, v_guess, FIBER_LANDING_RTOL)
    else:   # the same iteration, compiled with the velocity law's residual alone (a tighter loop)
        L, capped, _, _, _ = _newton(fam.velocity_law_residual, family, L0, a, lmt, h, p, v_guess,
                                     FIBER_LANDING_RTOL)
    return L, capped


@njit(inline="always", cache=True, error_model="numpy", _nrt=False)
def fiber_newton(family, L0, a, lmt, h, p, v_guess, landing_rtol):
    """:func:`_newton` with the family's residual
    (:func:`~nmsim.muscle.families.dispatch.backward_euler_residual`), as
    :func:`fiber_backward_euler` runs it."""
    return _newton(fam.backward_euler_residual, family, L0, a, lmt, h, p, v_guess, landing_rtol)


@njit(inline="always", cache=True, error_model="numpy", _nrt=False)
def _newton(residual, family, L0, a, lmt, h, p, v_guess, landing_rtol):
    """The iteration of :func:`fiber_backward_euler`, with its landing-point
    tolerance as an argument (0: the FIBER_RTOL step rule alone) and its
    bookkeeping: ``(L, capped, evaluations of the residual, |first Newton step|, the
    curvature factor K at the first iterate)``. The residual, its slope and K are
    the family's :func:`~nmsim.muscle.families.dispatch.backward_euler_residual`
    (by default ``L - L0 - h v(L)`` from the velocity law of an elastic tendon,
    which does not read the path's speed; millard2012's damped tendon writes eq 8's
    residual at ``v = (L - L0)/h`` directly, with no inner solve). Inlined into
    the kernel, where the unused bookkeeping is compiled away;
    ``benchmarks/fiber_stats.py`` reads it. ``residual``: the residual function, the
    family's (``backward_euler_residual``) or the velocity law's alone
    (``velocity_law_residual``, the same for every family but millard2012's); numba
    compiles the iteration once for each."""
    n = 0
    first = 0.0
    k_first = 0.0
    v_lo, v_hi = fam.velocity_bounds(family, a, p)
    lo_b = L0 + h * v_lo
    hi_b = L0 + h * v_hi
    lo_end, hi_end = lo_b, hi_b
    if math.isnan(v_guess):
        v_guess = fam.fiber_velocity(family, L0, a, lmt, 0.0, p)[0]
        n += 1
    L = min(max(L0 + h * v_guess, lo_b), hi_b)
    lo_seen = False   # was g evaluated at lo_b (so g(lo_b) < 0)?
    hi_seen = False
    for it in range(FIBER_MAX_ITER):
        g, dg, kappa = residual(family, L, L0, h, a, lmt, p)
        n += 1
        if g < 0.0:
            lo_b = L
            lo_seen = True
        elif g > 0.0:
            hi_b = L
            hi_seen = True
        else:
            return L, False, n, first, k_first
        Ln = 0.5 * (lo_b + hi_b)
        if dg > 0.0:
            step = g / dg
            if it == 0:
                first, k_first = abs(step), kappa
            if abs(step) <= FIBER_RTOL * abs(L) or kappa * step * step <= landing_rtol * abs(L):
                return L - step, False, n, first, k_first   # converged: the landing point is off by ~K step^2
            newton = L - step
            if ((newton > lo_b or (newton == lo_b and not lo_seen))
                    and (newton < hi_b or (newton == hi_b and not hi_seen))):
                Ln = newton
        if abs(Ln - L) <= FIBER_RTOL * abs(L) or not hi_b > lo_b:
            # the bracket has collapsed onto the root, or onto an end the root lies beyond
            if Ln == lo_end or Ln == hi_end:
                miss = abs(Ln - L0 - h * fam.fiber_velocity(family, Ln, a, lmt, 0.0, p)[0])
                return Ln, miss > _END_TOL, n + 1, first, k_first
            return Ln, False, n, first, k_first
        L = Ln
    return L, True, n, first, k_first
