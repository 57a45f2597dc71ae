"""The static-equilibrium search of the families with a compliant tendon toe
(thelen2003, millard2012): the longest-fiber root of the family's residual at rest.

Each family gives its residual ``_equilibrium_residual(a, lmt, L, p)`` (tendon
force minus the fiber force along the tendon at v = 0, / fo; negative at the
tendon's slack end) and its own ends; :func:`longest_root` scans and bisects,
once for both. The family modules call it through their
``equilibrium_fiber_length``; this module imports them (thelen2003 imports it
back at its end: the names are looked up when numba compiles, after every
module is complete).
"""

from __future__ import annotations

from numba import njit

from nmsim.muscle.families import millard2012 as _ml
from nmsim.muscle.families import thelen2003 as _th

#: The residuals :func:`longest_root` knows.
THELEN2003, MILLARD2012 = 0, 1
#: Samples of the scan from the slack end (quadratic spacing).
EQ_SCAN: int = 64


@njit(cache=True, error_model="numpy")
def _residual(kind, a, lmt, L, p):
    if kind == MILLARD2012:
        return _ml._equilibrium_residual(a, lmt, L, p)
    return _th._equilibrium_residual(a, lmt, L, p)


@njit(cache=True, error_model="numpy")
def longest_root(kind, a, lmt, top, lmin, p):
    """``(L, found)``: the longest normalized fiber length below ``top`` (the
    slack end, where the residual of ``kind`` is negative) with a root of the
    residual. A scan from ``top`` down to ``lmin`` (EQ_SCAN points, each
    ``L_i = L_(i-1) - (L_(i-1) - lmin) (i/EQ_SCAN)^2``: dense near the slack end,
    where a compliant toe can make several roots) stops at the first positive
    residual; bisection then narrows the bracket to the last bit. ``(top,
    False)`` when no sample is positive."""
    hi = top
    lo_ = hi
    found = False
    for i in range(1, EQ_SCAN + 1):
        t = i / EQ_SCAN
        L = hi - (hi - lmin) * t * t
        r = _residual(kind, a, lmt, L, p)
        if r > 0.0:
            lo_ = L
            found = True
            break
        hi = L
    if not found:
        return top, False
    for _ in range(200):
        mid = 0.5 * (lo_ + hi)
        if mid <= min(lo_, hi) or mid >= max(lo_, hi):
            break
        if _residual(kind, a, lmt, mid, p) > 0.0:
            lo_ = mid
        else:
            hi = mid
    return 0.5 * (lo_ + hi), True
