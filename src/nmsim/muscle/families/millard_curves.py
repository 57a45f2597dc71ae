"""Millard's muscle curves as OpenSim 4.6 builds and evaluates them.

Millard M, Uchida T, Seth A, Delp SL (2013) "Flexing computational muscle:
modeling and simulation of musculotendon dynamics", J Biomech Eng 135(2):021005.
OpenSim 4.6 (opensim-core ``Millard2012EquilibriumMuscle``) describes each of
its curves by a few properties, turns them into quintic Bézier "corner"
segments (``SmoothSegmentedFunctionFactory``,
``SegmentedQuinticBezierToolkit::calcQuinticBezierCornerControlPoints``) and
evaluates the segments (``SmoothSegmentedFunction``); this module does the same,
law for law:

- ``ActiveForceLengthCurve``: fal(L), 5 segments, L = lm/lo the normalized fiber length;
- ``ForceVelocityCurve``: fv(v), 4 segments, v = (dlm/dt)/(lo vmax) the fiber
  velocity normalized by the maximal contraction velocity (v = -1 at vmax
  shortening, +1 at vmax lengthening);
- ``ForceVelocityInverseCurve``: v(fv), the same control points with x and y
  swapped (the muscle builds its own, with finite end slopes);
- ``FiberForceLengthCurve``: fpe(L), 2 segments;
- ``TendonForceLengthCurve``: fse(lt/ls), 2 segments, lt/ls the tendon length
  normalized by the tendon slack length.

Forces are normalized by fo (max_isometric_force); every curve is dimensionless.

Two steps:

1. **Pack time** (Python): :func:`active_force_length_curve` and its siblings
   take OpenSim's property names and defaults, run OpenSim's checks (an
   invalid property is one :class:`~nmsim.errors.OptionValueError` line, or a
   :class:`~nmsim.errors.ModelFileError` naming the muscle when read from a file)
   and compute the control points with the factory's arithmetic, in the same
   order, into one float64 array (:class:`BezierCurve`, layout below).
2. **Evaluation** (compiled): :func:`bezier_curve_eval` ``(data, off, x) ->
   (y, dy/dx, d2y/dx2)``. Outside ``[x_lo, x_hi]`` the curve is the straight
   line OpenSim extrapolates (second derivative 0); inside, the segment is the
   first whose ``[x_0, x_5)`` holds x (the last one also holds its end,
   ``calcIndex``), the Bézier parameter u solves ``x(u) = x`` to OpenSim's
   tolerance ``|x(u) - x| <= 100 eps`` (``calcU``, see :func:`solve_u`), and
   ``dy/dx = y'(u)/x'(u)``, ``d2y/dx2 = (y''(u) - dy/dx x''(u))/x'(u)^2``
   (chain rule, ``calcQuinticBezierCurveDerivDYDX``). NaN gives NaN.

Packed layout of one curve, from its offset ``off`` (``HEADER + SEGMENT n`` numbers)::

    off + 0        n, the number of segments (a float holding an integer)
    off + 1, 2     x_lo, x_hi: the domain of the Bézier part
    off + 3, 4     y_lo, dydx_lo: the line y_lo + dydx_lo (x - x_lo) for x < x_lo
    off + 5, 6     y_hi, dydx_hi: the line y_hi + dydx_hi (x - x_hi) for x > x_hi
    k = off + 7 + SEGMENT s    segment s (SEGMENT = 12 + 2 N_SPLINE = 212 numbers):
    k + 0..5                   its 6 x control points; its x-range is [first, last] of them
    k + 6..11                  its 6 y control points
    k + 12..111                N_SPLINE = 100 knots x(u_i), u_i = i/99: OpenSim's first
                               guess for u is the natural cubic spline u(x) through them...
    k + 112..211               ...whose second derivatives d2u/dx2 at the knots are these

Several curves live in one array at their own offsets (:func:`pack`).

Finding u as OpenSim does (``calcU``): a first guess from the natural cubic
spline u(x) through 100 samples of the segment (packed with it), clamped to
[0, 1], then Newton steps ``u <- clamp(u - (x(u) - x)/x'(u))`` until ``|x(u) -
x| <= 100 eps`` (at most 20). Following OpenSim's path matters: its tolerance
leaves u open by ``2e-14/x'(u)``, and a solver that stopped elsewhere in that
gap would differ from OpenSim by that much times each order's slope (1e-9 of
the second derivative on steep corners) instead of by rounding.

Where nmsim departs from OpenSim, on purpose:

- The Bézier polynomials are evaluated in Bernstein form (OpenSim expands them
  in powers of u, which loses the digits of a small x'(u) next to |x| ~ 1);
  the results differ by OpenSim's rounding (``docs/millard2012.md``: ~1e-12 of
  values and slopes, up to ~1e-8 of second derivatives where they are small,
  more on extreme properties).
- Where OpenSim's Newton fails (no convergence in 20 steps, x'(u) = 0) it
  throws; nmsim goes on with a bracketed Newton (:func:`solve_u`).
- The integrals OpenSim computes for the potential energies
  (``FiberForceLengthCurve::calcIntegral``, ``TendonForceLengthCurve::calcIntegral``,
  numerical quadrature splined over 100 points per segment) are not provided.

>>> fal = active_force_length_curve()
>>> [round(v, 12) for v in fal.eval(0.9)]           # fal, dfal/dL, d2fal/dL2 at L = 0.9
[0.956759832543, 0.850816261977, -0.636793553314]
>>> fal(0.3) == fal(0.0) == 0.1      # below min_norm_active_fiber_length: minimum_value
True
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from nmsim.errors import ModelFileError, OptionValueError

__all__ = ["HEADER", "SEGMENT", "BezierCurve", "MillardCurves", "active_force_length_curve",
           "bezier_curve_eval", "curve_inverse", "curve_limits", "curve_properties_from_xml",
           "curves_from_properties", "curves_from_xml", "fiber_force_length_curve",
           "force_velocity_curve", "force_velocity_inverse_curve", "muscle_curve_properties", "pack",
           "solve_u", "tendon_force_length_curve"]

# ---------------------------------------------------------------- constants
#: SimTK::Eps, the float64 machine epsilon.
SIMTK_EPS: float = 2.220446049250313e-16
#: SimTK::SqrtEps: OpenSim's threshold for "parallel" corner tangents and for
#: the active curve's knots being distinct; also the smallest near-vmax slope
#: Millard2012EquilibriumMuscle accepts.
SQRT_EPS: float = math.sqrt(SIMTK_EPS)
#: SimTK::SignificantReal = Eps**(7/8): the inverse force-velocity curve's end
#: slopes must exceed it.
SIGNIFICANT_REAL: float = SIMTK_EPS ** 0.875
#: SmoothSegmentedFunction's UTOL: Newton on x(u) = x stops at |x(u) - x| <= UTOL.
UTOL: float = 100.0 * SIMTK_EPS
#: SmoothSegmentedFunction's MAXITER: OpenSim's Newton steps on x(u) = x at most.
MAXITER_OPENSIM: int = 20
#: Further steps of :func:`solve_u`'s fallback at most (where OpenSim would throw):
#: each at least halves the bracket, so u is at the last bit long before.
MAX_ITER: int = 100
#: Samples per segment of OpenSim's first-guess spline u(x) (SmoothSegmentedFunction's NUM_SAMPLE_PTS).
N_SPLINE: int = 100
#: Fiber damping below which Millard2012EquilibriumMuscle switches to the
#: undamped model (MIN_NONZERO_DAMPING_COEFFICIENT) and sets the damping to 0.
MIN_NONZERO_DAMPING: float = 0.001

#: Numbers before the first segment, and per segment (layout in the module docstring).
HEADER: int = 7
SEGMENT: int = 12 + 2 * N_SPLINE
_N, _XLO, _XHI, _YLO, _DLO, _YHI, _DHI = range(HEADER)

_KW = dict(cache=True, error_model="numpy")


# ---------------------------------------------------------------- compiled evaluation
@njit(**_KW)
def _bezier(p, k, u):
    """A quintic Bézier polynomial and its first two u-derivatives at ``u``, from
    the 6 control points ``p[k:k+6]``, in Bernstein form:
    ``B(u) = sum C(5,i) u^i (1-u)^(5-i) p_i``, ``B' = 5 sum C(4,i) u^i (1-u)^(4-i) (p_{i+1} - p_i)``,
    ``B'' = 20 sum C(3,i) u^i (1-u)^(3-i) (p_{i+2} - 2 p_{i+1} + p_i)``."""
    s = 1.0 - u
    u2, s2 = u * u, s * s
    u3, s3 = u2 * u, s2 * s
    p0, p1, p2, p3, p4, p5 = p[k], p[k + 1], p[k + 2], p[k + 3], p[k + 4], p[k + 5]
    b = (s3 * s2 * p0 + 5.0 * u * s2 * s2 * p1 + 10.0 * u2 * s3 * p2
         + 10.0 * u3 * s2 * p3 + 5.0 * u2 * u2 * s * p4 + u3 * u2 * p5)
    d0, d1, d2, d3, d4 = p1 - p0, p2 - p1, p3 - p2, p4 - p3, p5 - p4
    db = 5.0 * (s2 * s2 * d0 + 4.0 * u * s3 * d1 + 6.0 * u2 * s2 * d2 + 4.0 * u3 * s * d3 + u2 * u2 * d4)
    ddb = 20.0 * (s3 * (d1 - d0) + 3.0 * u * s2 * (d2 - d1) + 3.0 * u2 * s * (d3 - d2) + u3 * (d4 - d3))
    return b, db, ddb


@njit(**_KW)
def _spline_guess(data, k, x):
    """OpenSim's first guess of u: the natural cubic spline through the segment's
    N_SPLINE samples ``(x(u_i), u_i)``, ``u_i = i/(N_SPLINE - 1)``, knots at
    ``data[k + 12:]``, second derivatives after them (SimTK::SplineFitter with
    degree 3 and smoothing 0, SmoothSegmentedFunction's ``_arraySplineUX``)."""
    kx = k + 12
    km = kx + N_SPLINE
    i, j = 0, N_SPLINE - 1
    while j - i > 1:                       # knots[i] <= x < knots[j]
        mid = (i + j) // 2
        if x >= data[kx + mid]:
            i = mid
        else:
            j = mid
    h = data[kx + j] - data[kx + i]
    a = (data[kx + j] - x) / h
    b = (x - data[kx + i]) / h
    ui, uj = i / (N_SPLINE - 1.0), j / (N_SPLINE - 1.0)
    return a * ui + b * uj + ((a * a * a - a) * data[km + i] + (b * b * b - b) * data[km + j]) * (h * h) / 6.0


@njit(**_KW)
def solve_u(data, k, x):
    """The Bézier parameter u in [0, 1] of the segment at ``data[k:]`` (its x
    control points first) with ``x(u) = x``, as SegmentedQuinticBezierToolkit::calcU
    finds it: from the spline guess (:func:`_spline_guess`) clamped to [0, 1],
    Newton steps ``u <- clamp(u - f/x'(u))`` while ``|f| = |x(u) - x| > UTOL``,
    at most MAXITER_OPENSIM of them. Where OpenSim would throw (no convergence,
    x'(u) = 0) nmsim goes on instead with a bracketed Newton (bisection when a
    step leaves the bracket; x(u) increases at OpenSim's samples, checked when
    packing) to the same tolerance, to one ulp, or for MAX_ITER more steps."""
    u = min(max(_spline_guess(data, k, x), 0.0), 1.0)
    xu, dxu, _ = _bezier(data, k, u)
    f = xu - x
    it = 0
    while abs(f) > UTOL and it < MAXITER_OPENSIM and dxu != 0.0:
        u = min(max(u - f / dxu, 0.0), 1.0)
        xu, dxu, _ = _bezier(data, k, u)
        f = xu - x
        it += 1
    if abs(f) <= UTOL:
        return u
    return _bracketed_u(data, k, x, u, f, dxu)     # the fallback, where OpenSim throws


@njit(**_KW)
def _bracketed_u(data, k, target, u, f, df):
    """u in [0, 1] with ``B(u) = target`` for the quintic at ``data[k:k+6]``
    (increasing in u), from ``u`` with ``f = B(u) - target`` and ``df = B'(u)``:
    Newton steps kept inside the bracket (bisection when a step leaves it),
    until ``|f| <= UTOL``, to one ulp, or MAX_ITER steps."""
    lo, hi = 0.0, 1.0
    for _ in range(MAX_ITER):
        if f < 0.0:
            lo = u
        else:
            hi = u
        un = u - f / df if df > 0.0 else -1.0
        if not (lo < un < hi):
            un = 0.5 * (lo + hi)
        if un == u or not (lo < un < hi):
            break
        u = un
        bu, df, _ = _bezier(data, k, u)
        f = bu - target
        if abs(f) <= UTOL:
            break
    return u


@njit(**_KW)
def bezier_curve_eval(data, off, x):
    """``(y, dy/dx, d2y/dx2)`` of the packed curve at ``data[off:]`` (layout in
    the module docstring) at ``x`` (units of the curve's argument): OpenSim's
    SmoothSegmentedFunction::calcDerivative, orders 0, 1 and 2.

    - ``x < x_lo``: ``(y_lo + dydx_lo (x - x_lo), dydx_lo, 0)``; ``x > x_hi`` likewise;
    - else the segment s whose ``[x_0, x_5)`` holds x (the last segment also its
      end), u from :func:`solve_u`, and the chain rule on the Bézier
      polynomials: ``dy/dx = y'/x'``, ``d2y/dx2 = (y'' - (dy/dx) x'')/x'^2``
      (x' > 0 wherever x(u) increases, which OpenSim checks at 100 samples
      per segment and the packer checks with it; x' = 0 gives inf or NaN, as in OpenSim);
    - NaN for a NaN x."""
    n = int(data[off + _N])
    xlo, xhi = data[off + _XLO], data[off + _XHI]
    if x < xlo:
        d = data[off + _DLO]
        return data[off + _YLO] + d * (x - xlo), d, 0.0
    if x > xhi:
        d = data[off + _DHI]
        return data[off + _YHI] + d * (x - xhi), d, 0.0
    if not x <= xhi:
        return math.nan, math.nan, math.nan
    k = off + HEADER + SEGMENT * (n - 1)
    for s in range(n):
        ks = off + HEADER + SEGMENT * s
        if data[ks] <= x < data[ks + 5]:
            k = ks
            break
    u = solve_u(data, k, x)
    _, dx, ddx = _bezier(data, k, u)
    y, dy, ddy = _bezier(data, k + 6, u)
    dydx = dy / dx
    return y, dydx, (ddy - dydx * ddx) / (dx * dx)


@njit(**_KW)
def curve_limits(data, off):
    """``(x_lo, x_hi, y_lo, y_hi)`` of the packed curve at ``data[off:]``: the
    ends of its Bézier part (beyond them, the end lines)."""
    return data[off + _XLO], data[off + _XHI], data[off + _YLO], data[off + _YHI]


@njit(**_KW)
def curve_inverse(data, off, y):
    """The x with ``curve(x) = y`` for an increasing packed curve (its y control
    points nondecreasing: the tendon, force-velocity and inverse force-velocity
    curves): below ``y_lo`` or above ``y_hi`` the end line inverted (its end x
    where that line is flat); inside, the segment whose ``[y_0, y_5)`` holds y
    (the last one also its end), u with ``y(u) = y`` by the bracketed Newton of
    :func:`solve_u`'s fallback from the linear guess ``(y - y_0)/(y_5 - y_0)``
    (to ``|y(u) - y| <= UTOL``), then ``x(u)``. NaN gives NaN."""
    n = int(data[off + _N])
    xlo, xhi, ylo, yhi = curve_limits(data, off)
    if y <= ylo:
        d = data[off + _DLO]
        return xlo + (y - ylo) / d if d > 0.0 else xlo
    if y >= yhi:
        d = data[off + _DHI]
        return xhi + (y - yhi) / d if d > 0.0 else xhi
    if not y < yhi:
        return math.nan
    k = off + HEADER + SEGMENT * (n - 1)
    for s in range(n):
        ks = off + HEADER + SEGMENT * s
        if data[ks + 6] <= y < data[ks + 11]:
            k = ks
            break
    y0, y5 = data[k + 6], data[k + 11]
    u = min(max((y - y0) / (y5 - y0), 0.0), 1.0) if y5 > y0 else 0.5
    bu, dbu, _ = _bezier(data, k + 6, u)
    if abs(bu - y) > UTOL:
        u = _bracketed_u(data, k + 6, y, u, bu - y, dbu)
    return _bezier(data, k, u)[0]


@njit(**_KW)
def _eval_many(data, off, x, out):
    """:func:`bezier_curve_eval` over a flat array: ``out[i] = (y, dy, ddy)`` at ``x[i]``."""
    for i in range(x.size):
        out[i, 0], out[i, 1], out[i, 2] = bezier_curve_eval(data, off, x[i])


# ---------------------------------------------------------------- the Python view
@dataclass(frozen=True, eq=False)
class BezierCurve:
    """One packed curve: ``kind`` (OpenSim's class name), ``properties`` (the
    values in use, OpenSim's names, defaults filled in), ``data`` (the packed
    float64 array, offset 0, read-only). Calling it evaluates the compiled law
    (:func:`bezier_curve_eval`) element-wise over an array of x."""

    kind: str
    properties: dict
    data: np.ndarray = field(repr=False)

    @property
    def n_segments(self) -> int:
        return int(self.data[_N])

    @property
    def domain(self) -> tuple[float, float]:
        """``(x_lo, x_hi)``: where the curve is Bézier; straight lines outside."""
        return float(self.data[_XLO]), float(self.data[_XHI])

    @property
    def control_points(self) -> tuple[np.ndarray, np.ndarray]:
        """``(X, Y)``, each ``(n_segments, 6)``: the control points of each segment."""
        seg = self.data[HEADER:].reshape(self.n_segments, SEGMENT)
        return seg[:, :6].copy(), seg[:, 6:12].copy()

    @property
    def joints(self) -> np.ndarray:
        """The x where segments meet, the domain's ends included (n_segments + 1 values)."""
        X, _ = self.control_points
        return np.append(X[:, 0], X[-1, 5])

    def eval(self, x):
        """``(y, dy/dx, d2y/dx2)``, each shaped like ``x`` (a float for a scalar x)."""
        xa = np.asarray(x, dtype=float)
        out = np.empty((xa.size, 3))
        _eval_many(self.data, 0, xa.ravel(), out)
        if xa.ndim == 0:
            return float(out[0, 0]), float(out[0, 1]), float(out[0, 2])
        return tuple(out[:, j].reshape(xa.shape) for j in range(3))

    def __call__(self, x):
        return self.eval(x)[0]

    def derivative(self, x, order: int = 1):
        """``d^order y/dx^order`` for order 0, 1 or 2 (OpenSim's calcDerivative(x, order))."""
        if order not in (0, 1, 2):
            raise OptionValueError(f"order must be 0, 1 or 2, got {order!r}")
        return self.eval(x)[order]


def pack(curves) -> tuple[np.ndarray, tuple[int, ...]]:
    """Concatenate the packed arrays of ``curves``: ``(data, offsets)``, curve i
    at ``data[offsets[i]:]`` (read-only), for :func:`bezier_curve_eval`."""
    offsets, at = [], 0
    for c in curves:
        offsets.append(at)
        at += c.data.size
    data = np.concatenate([c.data for c in curves]) if curves else np.empty(0)
    data.flags.writeable = False
    return data, tuple(offsets)


# ---------------------------------------------------------------- pack time: checks and corners
class _CurveError(Exception):
    """A property out of OpenSim's range: ``(kind, message)``; the public
    functions turn it into OptionValueError or, from a file, ModelFileError."""


def _require(ok: bool, kind: str, message: str) -> None:
    if not ok:
        raise _CurveError(f"{kind}: {message}")


def _div(a: float, b: float) -> float:
    """``a/b`` as C++ divides (IEEE: inf or nan for b = 0), where OpenSim divides before it checks."""
    if b == 0.0:
        return math.nan if a == 0.0 or a != a else math.copysign(math.inf, a) * math.copysign(1.0, b)
    return a / b


def _scale_curviness(c: float) -> float:
    """SmoothSegmentedFunctionFactory::scaleCurviness: the property's [0, 1]
    mapped to the corner's [0.1, 0.9]."""
    return 0.1 + 0.8 * c


def _corner(kind: str, seg: int, x0, y0, dydx0, x1, y1, dydx1, c) -> tuple[list, list]:
    """Control points of a quintic Bézier corner from (x0, y0) with slope dydx0
    to (x1, y1) with slope dydx1 (calcQuinticBezierCornerControlPoints): the two
    tangent lines meet at C (the midpoint's x when the slopes differ by at most
    SqrtEps); the inner points sit a fraction c of the way from each end to C,
    doubled: ``X = (x0, m0, m0, m1, m1, x1)`` with ``m0 = x0 + c (xC - x0)``,
    ``m1 = x1 + c (xC - x1)``, Y likewise. C must make a C-shaped corner: the
    chord longer than either end's distance to C (OpenSim's check)."""
    if abs(dydx0 - dydx1) > SQRT_EPS:
        xc = (y1 - y0 - x1 * dydx1 + x0 * dydx0) / (dydx0 - dydx1)
    else:
        xc = (x1 + x0) / 2
    yc = (xc - x1) * dydx1 + y1
    a = (xc - x0) * (xc - x0) + (yc - y0) * (yc - y0)
    b = (xc - x1) * (xc - x1) + (yc - y1) * (yc - y1)
    chord = (x1 - x0) * (x1 - x0) + (y1 - y0) * (y1 - y0)
    _require(chord > a and chord > b, kind,
             f"segment {seg}'s end tangents do not meet in a C-shaped corner (OpenSim's "
             f"calcQuinticBezierCornerControlPoints refuses these properties)")
    xm0, ym0 = x0 + c * (xc - x0), y0 + c * (yc - y0)
    xm1, ym1 = x1 + c * (xc - x1), y1 + c * (yc - y1)
    return [x0, xm0, xm0, xm1, xm1, x1], [y0, ym0, ym0, ym1, ym1, y1]


@njit(**_KW)
def _segment_knots(ctrl_x):
    """x(u_i) at the N_SPLINE parameters ``u_i = i/(N_SPLINE - 1)`` of one
    segment (its 6 x control points): the knots of OpenSim's u(x) spline."""
    out = np.empty(N_SPLINE)
    for i in range(N_SPLINE):
        out[i] = _bezier(ctrl_x, 0, i / (N_SPLINE - 1.0))[0]
    return out


def _natural_spline(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Second derivatives at the knots of the natural cubic spline through (x, y)
    (0 at both ends): the tridiagonal system of its continuous slope, by the
    Thomas algorithm. SimTK::SplineFitter::fitForSmoothingParameter(3, x, y, 0)
    gives the same interpolant (GCVSPL, smoothing 0)."""
    n = x.size
    h = np.diff(x)
    rhs = 6.0 * (np.diff(y[1:]) / h[1:] - np.diff(y[:-1]) / h[:-1])
    diag = 2.0 * (h[:-1] + h[1:])
    off = h[1:-1].copy()
    m = np.zeros(n)
    c, d = np.empty(n - 2), np.empty(n - 2)
    c[0], d[0] = off[0] / diag[0] if n > 3 else 0.0, rhs[0] / diag[0]
    for i in range(1, n - 2):
        den = diag[i] - h[i] * c[i - 1]
        c[i] = off[i] / den if i < n - 3 else 0.0
        d[i] = (rhs[i] - h[i] * d[i - 1]) / den
    m[n - 2] = d[n - 3]
    for i in range(n - 4, -1, -1):
        m[i + 1] = d[i] - c[i] * m[i + 2]
    return m


def _build(kind: str, properties: dict, corners, x_lo, x_hi, y_lo, y_hi, dydx_lo, dydx_hi,
           swap: bool = False) -> BezierCurve:
    """Pack the corners ``[(X, Y), ...]`` (``swap``: Y as the argument, the
    inverse curve) with the end lines and, per segment, OpenSim's u(x) spline.
    OpenSim's own condition on a segment: its N_SPLINE samples x(u_i) strictly
    increase (the spline fit, GCVSPL, refuses them otherwise)."""
    data = [float(len(corners)), x_lo, x_hi, y_lo, dydx_lo, y_hi, dydx_hi]
    u = np.arange(N_SPLINE) / (N_SPLINE - 1.0)
    for s, (X, Y) in enumerate(corners):
        if swap:
            X, Y = Y, X
        X, Y = np.array(X, dtype=float), np.array(Y, dtype=float)
        _require(bool(np.all(np.isfinite(X)) and np.all(np.isfinite(Y))), kind,
                 "the properties give non-finite control points")
        knots = _segment_knots(X)
        _require(bool(np.all(np.diff(knots) > 0.0)), kind,
                 f"segment {s}'s x(u) does not increase (x control points {np.round(X, 6).tolist()}; "
                 f"OpenSim's spline fit of u(x), GCVSPL, refuses it)")
        data.extend(np.concatenate([X, Y, knots, _natural_spline(knots, u)]))
    arr = np.array(data, dtype=np.float64)
    _require(bool(np.all(np.isfinite(arr))), kind, "the properties give non-finite numbers")
    arr.flags.writeable = False
    return BezierCurve(kind, dict(properties), arr)


def _number(kind: str, name: str, v) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise _CurveError(f"{kind}: {name} must be a number, got {v!r}") from None
    return f


def _public(fn):
    """The public builder of ``fn`` (same signature and docstring, its name without
    the underscore): a _CurveError becomes one OptionValueError line."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except _CurveError as exc:
            raise OptionValueError(str(exc)) from None
    wrapper.__name__ = wrapper.__qualname__ = fn.__name__.lstrip("_") + "_curve"
    return wrapper


# ---------------------------------------------------------------- the four curves
def _active_force_length(min_norm_active_fiber_length=0.47 - 0.0259, transition_norm_fiber_length=0.73,
                         max_norm_active_fiber_length=1.8123, shallow_ascending_slope=0.8616,
                         minimum_value=0.1):
    """OpenSim's ``ActiveForceLengthCurve``: fal(L),
    L = lm/lo, dimensionless, 1 at L = 1 (Millard et al. 2013, fig. and eq. for
    ``f_L``; ``SmoothSegmentedFunctionFactory::createFiberActiveForceLengthCurve``).

    Five corners through the knots min_norm_active_fiber_length (value
    minimum_value, slope 0), the middle of the steep ascending limb, the middle of
    the shallow one (slope shallow_ascending_slope), 1 (value 1, slope 0), the
    middle of the descending limb and max_norm_active_fiber_length (value
    minimum_value, slope 0); curviness fixed at 1. Constant minimum_value outside.
    Defaults are OpenSim's (min 0.47 - 0.0259, transition 0.73, max 1.8123, slope
    0.8616, minimum 0.1). OpenSim's checks: 0 <= min < transition < 1 < max,
    minimum_value >= 0, 0 <= slope < (1 - minimum_value)/(1 - transition).

    >>> fal = active_force_length_curve(minimum_value=0.0)
    >>> fal.n_segments, fal.domain
    (5, (0.4441, 1.8123))
    """
    kind = "ActiveForceLengthCurve"
    props = dict(min_norm_active_fiber_length=min_norm_active_fiber_length,
                 transition_norm_fiber_length=transition_norm_fiber_length,
                 max_norm_active_fiber_length=max_norm_active_fiber_length,
                 shallow_ascending_slope=shallow_ascending_slope, minimum_value=minimum_value)
    props = {k: _number(kind, k, v) for k, v in props.items()}
    x0, x1 = props["min_norm_active_fiber_length"], props["transition_norm_fiber_length"]
    x3, dydx, ylow = props["max_norm_active_fiber_length"], props["shallow_ascending_slope"], props["minimum_value"]
    x2 = 1.0                      # the optimal fiber length (ActiveForceLengthCurve passes 1)
    _require(x0 >= 0 and x1 > x0 + SQRT_EPS and x2 > x1 + SQRT_EPS and x3 > x2 + SQRT_EPS, kind,
             f"need 0 <= min_norm_active_fiber_length ({x0!r}) < transition_norm_fiber_length "
             f"({x1!r}) < 1 < max_norm_active_fiber_length ({x3!r}), each gap above SqrtEps")
    _require(ylow >= 0, kind, f"minimum_value must be >= 0, got {ylow!r}")
    upper = (1 - ylow) / (x2 - x1)
    _require(dydx >= 0 and dydx < upper, kind,
             f"shallow_ascending_slope must be >= 0 and < (1 - minimum_value)/(1 - "
             f"transition_norm_fiber_length) = {upper!r}, got {dydx!r}")
    c = _scale_curviness(1.0)     # the active curve's curviness is fixed at 1
    # the knots of the 5 corners (createFiberActiveForceLengthCurve)
    x_delta = 0.05 * x2                       # half the shoulder's width
    xs = x2 - x_delta                         # where the shallow plateau meets the shoulder
    y0, y1 = 0.0, 1 - dydx * (xs - x1)
    dydx01 = _div(1.25 * (y1 - y0), x1 - x0)  # steep ascending limb
    x01, y01 = x0 + 0.5 * (x1 - x0), y0 + 0.5 * (y1 - y0)
    x1s, y1s = x1 + 0.5 * (xs - x1), y1 + 0.5 * (1 - y1)
    y2, y3 = 1.0, 0.0
    x23 = (x2 + x_delta) + 0.5 * (x3 - (x2 + x_delta))     # middle of the descending limb
    y23 = y2 + 0.5 * (y3 - y2)
    dydx23 = _div(y3 - y2, (x3 - x_delta) - (x2 + x_delta))
    knots = [(x0, ylow, 0.0), (x01, y01, dydx01), (x1s, y1s, dydx), (x2, y2, 0.0), (x23, y23, dydx23),
             (x3, ylow, 0.0)]
    corners = [_corner(kind, s, *knots[s], *knots[s + 1], c) for s in range(5)]
    return _build(kind, props, corners, x0, x3, ylow, ylow, 0.0, 0.0)


def _fv_corners(kind, fmax_e, dydx_c, dydx_near_c, dydx_iso, dydx_e, dydx_near_e, conc_curv, ecc_curv):
    """The 4 corners of the force-velocity curve (createFiberForceVelocityCurve):
    (-1, 0) -> (-0.9, near-vmax value) -> (0, 1) -> (0.9, ...) -> (1, fmaxE)."""
    cc, ce = _scale_curviness(conc_curv), _scale_curviness(ecc_curv)
    xc, yc = -1.0, 0.0
    xnc = -0.9
    ync = yc + 0.5 * dydx_near_c * (xnc - xc) + 0.5 * dydx_c * (xnc - xc)
    xiso, yiso = 0.0, 1.0
    xe, ye = 1.0, fmax_e
    xne = 0.9
    yne = ye + 0.5 * dydx_near_e * (xne - xe) + 0.5 * dydx_e * (xne - xe)
    return [_corner(kind, 0, xc, yc, dydx_c, xnc, ync, dydx_near_c, cc),
            _corner(kind, 1, xnc, ync, dydx_near_c, xiso, yiso, dydx_iso, cc),
            _corner(kind, 2, xiso, yiso, dydx_iso, xne, yne, dydx_near_e, ce),
            _corner(kind, 3, xne, yne, dydx_near_e, xe, ye, dydx_e, ce)]


_FV_NAMES = ("concentric_slope_at_vmax", "concentric_slope_near_vmax", "isometric_slope",
             "eccentric_slope_at_vmax", "eccentric_slope_near_vmax",
             "max_eccentric_velocity_force_multiplier", "concentric_curviness", "eccentric_curviness")


def _fv_props(kind, values):
    props = {k: _number(kind, k, v) for k, v in zip(_FV_NAMES, values)}
    return props, [props[k] for k in _FV_NAMES]


def _force_velocity(concentric_slope_at_vmax=0.0, concentric_slope_near_vmax=0.25, isometric_slope=5.0,
                    eccentric_slope_at_vmax=0.0, eccentric_slope_near_vmax=0.15,
                    max_eccentric_velocity_force_multiplier=1.4, concentric_curviness=0.6,
                    eccentric_curviness=0.9):
    """OpenSim's ``ForceVelocityCurve``: fv(v), v the fiber
    velocity / (lo vmax) (-1: shortening at vmax), dimensionless, fv(0) = 1
    (Millard et al. 2013, ``f_V``; ``createFiberForceVelocityCurve``).

    Four corners: (-1, 0) slope concentric_slope_at_vmax; (-0.9, .) slope
    concentric_slope_near_vmax; (0, 1) slope isometric_slope; (0.9, .) slope
    eccentric_slope_near_vmax; (1, max_eccentric_velocity_force_multiplier) slope
    eccentric_slope_at_vmax; curviness concentric_curviness on the shortening side,
    eccentric_curviness on the lengthening side. Lines beyond |v| = 1. Defaults are
    OpenSim's (0, 0.25, 5, 0, 0.15, 1.4, 0.6, 0.9). OpenSim's checks: fmax > 1,
    0 <= conc. at vmax < conc. near vmax <= 1, isometric > 1, 0 <= ecc. at vmax <=
    ecc. near vmax < fmax - 1, curvinesses in [0, 1].

    >>> round(force_velocity_curve()(0.0), 15), force_velocity_curve()(-2.0)
    (1.0, 0.0)
    """
    kind = "ForceVelocityCurve"
    props, (dc, dnc, diso, de, dne, fmax, ccurv, ecurv) = _fv_props(kind, (
        concentric_slope_at_vmax, concentric_slope_near_vmax, isometric_slope, eccentric_slope_at_vmax,
        eccentric_slope_near_vmax, max_eccentric_velocity_force_multiplier, concentric_curviness,
        eccentric_curviness))
    _require(fmax > 1.0, kind, f"max_eccentric_velocity_force_multiplier must be > 1, got {fmax!r}")
    _require(0.0 <= dc < 1, kind, f"concentric_slope_at_vmax must be >= 0 and < 1, got {dc!r}")
    _require(dc < dnc <= 1, kind, f"concentric_slope_near_vmax must be > concentric_slope_at_vmax "
                                  f"({dc!r}) and <= 1, got {dnc!r}")
    _require(diso > 1, kind, f"isometric_slope must be > 1, got {diso!r}")
    _require(0.0 <= de < fmax - 1, kind, f"eccentric_slope_at_vmax must be >= 0 and < "
                                         f"max_eccentric_velocity_force_multiplier - 1 ({fmax - 1!r}), got {de!r}")
    _require(de <= dne < fmax - 1, kind, f"eccentric_slope_near_vmax must be >= eccentric_slope_at_vmax "
                                         f"({de!r}) and < max_eccentric_velocity_force_multiplier - 1 "
                                         f"({fmax - 1!r}), got {dne!r}")
    for name, v in (("concentric_curviness", ccurv), ("eccentric_curviness", ecurv)):
        _require(0 <= v <= 1.0, kind, f"{name} must be in [0, 1], got {v!r}")
    corners = _fv_corners(kind, fmax, dc, dnc, diso, de, dne, ccurv, ecurv)
    return _build(kind, props, corners, -1.0, 1.0, 0.0, fmax, dc, de)


def _force_velocity_inverse(concentric_slope_at_vmax=0.1, concentric_slope_near_vmax=0.25,
                            isometric_slope=5.0, eccentric_slope_at_vmax=0.1, eccentric_slope_near_vmax=0.15,
                            max_eccentric_velocity_force_multiplier=1.4, concentric_curviness=0.6,
                            eccentric_curviness=0.9):
    """OpenSim's ``ForceVelocityInverseCurve``: v(fv),
    the normalized fiber velocity (/ lo vmax) where the force-velocity multiplier
    is fv; the force-velocity curve's control points with x and y swapped
    (``createFiberForceVelocityInverseCurve``), end slopes 1/concentric_slope_at_vmax
    and 1/eccentric_slope_at_vmax, which must therefore be > SignificantReal.
    Defaults are this class's (0.1, 0.25, 5, 0.1, 0.15, 1.4, 0.6, 0.9). The
    muscle builds its own with slopes at vmax half the near-vmax ones
    (:func:`muscle_curve_properties`).

    >>> inv = force_velocity_inverse_curve()
    >>> round(inv(force_velocity_curve(0.1, 0.25, 5, 0.1)(0.3)), 12)
    0.3
    """
    kind = "ForceVelocityInverseCurve"
    props, (dc, dnc, diso, de, dne, fmax, ccurv, ecurv) = _fv_props(kind, (
        concentric_slope_at_vmax, concentric_slope_near_vmax, isometric_slope, eccentric_slope_at_vmax,
        eccentric_slope_near_vmax, max_eccentric_velocity_force_multiplier, concentric_curviness,
        eccentric_curviness))
    _require(fmax > 1.0, kind, f"max_eccentric_velocity_force_multiplier must be > 1, got {fmax!r}")
    _require(SIGNIFICANT_REAL < dc < 1, kind, f"concentric_slope_at_vmax must be > 0 and < 1, got {dc!r}")
    _require(dc < dnc < 1, kind, f"concentric_slope_near_vmax must be > concentric_slope_at_vmax "
                                 f"({dc!r}) and < 1, got {dnc!r}")
    _require(diso > 1, kind, f"isometric_slope must be > 1, got {diso!r}")
    _require(SIGNIFICANT_REAL < de < fmax - 1, kind,
             f"eccentric_slope_at_vmax must be > 0 and < max_eccentric_velocity_force_multiplier - 1 "
             f"({fmax - 1!r}), got {de!r}")
    _require(de <= dne < fmax - 1, kind, f"eccentric_slope_near_vmax must be >= eccentric_slope_at_vmax "
                                         f"({de!r}) and < max_eccentric_velocity_force_multiplier - 1 "
                                         f"({fmax - 1!r}), got {dne!r}")
    for name, v in (("concentric_curviness", ccurv), ("eccentric_curviness", ecurv)):
        _require(0 <= v <= 1.0, kind, f"{name} must be in [0, 1], got {v!r}")
    corners = _fv_corners(kind, fmax, dc, dnc, diso, de, dne, ccurv, ecurv)
    # the force-velocity curve's control points with x and y swapped (createFiberForceVelocityInverseCurve)
    return _build(kind, props, corners, 0.0, fmax, -1.0, 1.0, 1 / dc, 1 / de, swap=True)


def _optional_set(kind: str, props: dict, names: tuple) -> bool:
    """True when every optional property is set, False when none is; else OpenSim's error."""
    given = [props[k] is not None for k in names]
    _require(all(given) or not any(given), kind,
             f"the optional properties {', '.join(names)} must be all set or all empty")
    return all(given)


def _fiber_force_length(strain_at_zero_force=0.0, strain_at_one_norm_force=0.7, stiffness_at_low_force=None,
                        stiffness_at_one_norm_force=None, curviness=None):
    """OpenSim's ``FiberForceLengthCurve``: fpe(L), the
    passive fiber force / fo at L = lm/lo (Millard et al. 2013, ``f_PE``;
    ``createFiberForceLengthCurve``).

    0 up to L = 1 + strain_at_zero_force, then a foot of slope
    stiffness_at_low_force and a corner to 1 at L = 1 + strain_at_one_norm_force
    with slope stiffness_at_one_norm_force, a line beyond. The optional
    stiffness_at_low_force, stiffness_at_one_norm_force and curviness are all given
    or all None; None fills OpenSim's fitted values 0.2, 2/(e1 - e0) and 0.75.
    OpenSim's checks: e1 > e0, k_iso > 1/(e1 - e0), 0 < k_low < 1/(e1 - e0),
    curviness in [0, 1].

    >>> fpe = fiber_force_length_curve()
    >>> fpe.properties["stiffness_at_one_norm_force"], fpe(1.0), round(fpe(1.7), 12)
    (2.857142857142857, 0.0, 1.0)
    """
    kind = "FiberForceLengthCurve"
    optional = ("stiffness_at_low_force", "stiffness_at_one_norm_force", "curviness")
    props = dict(strain_at_zero_force=strain_at_zero_force, strain_at_one_norm_force=strain_at_one_norm_force,
                 stiffness_at_low_force=stiffness_at_low_force,
                 stiffness_at_one_norm_force=stiffness_at_one_norm_force, curviness=curviness)
    props = {k: (None if v is None and k in optional else _number(kind, k, v)) for k, v in props.items()}
    e0, e1 = props["strain_at_zero_force"], props["strain_at_one_norm_force"]
    if not _optional_set(kind, props, optional):
        # OpenSim's fitted default (FiberForceLengthCurve::ensureCurveUpToDate)
        props.update(stiffness_at_one_norm_force=_div(2.0, e1 - e0), stiffness_at_low_force=0.2, curviness=0.75)
    k_low, k_iso, curv = props["stiffness_at_low_force"], props["stiffness_at_one_norm_force"], props["curviness"]
    _require(e1 > e0, kind, f"strain_at_one_norm_force ({e1!r}) must be > strain_at_zero_force ({e0!r})")
    _require(k_iso > 1.0 / (e1 - e0), kind, f"stiffness_at_one_norm_force must be > 1/(strain_at_one_norm_force "
                                            f"- strain_at_zero_force) = {1.0 / (e1 - e0)!r}, got {k_iso!r}")
    _require(0.0 < k_low < 1 / (e1 - e0), kind, f"stiffness_at_low_force must be > 0 and < 1/("
                                                f"strain_at_one_norm_force - strain_at_zero_force) = "
                                                f"{1 / (e1 - e0)!r}, got {k_low!r}")
    _require(0 <= curv <= 1, kind, f"curviness must be in [0, 1], got {curv!r}")
    c = _scale_curviness(curv)
    x_zero, y_zero = 1 + e0, 0.0
    x_iso, y_iso = 1 + e1, 1.0
    delta = min(0.1 * (1.0 / k_iso), 0.1 * (x_iso - x_zero))
    x_low = x_zero + delta                       # end of the foot, where the slope is k_low
    x_foot = x_zero + 0.5 * (x_low - x_zero)
    y_low = 0.0 + k_low * (x_low - x_foot)
    corners = [_corner(kind, 0, x_zero, y_zero, 0.0, x_low, y_low, k_low, c),
               _corner(kind, 1, x_low, y_low, k_low, x_iso, y_iso, k_iso, c)]
    return _build(kind, props, corners, x_zero, x_iso, y_zero, y_iso, 0.0, k_iso)


def _tendon_force_length(strain_at_one_norm_force=0.049, stiffness_at_one_norm_force=None,
                         norm_force_at_toe_end=None, curviness=None):
    """OpenSim's ``TendonForceLengthCurve``: fse(lt/ls),
    the tendon force / fo at the tendon length / tendon slack length (Millard et
    al. 2013, ``f_T``; ``createTendonForceLengthCurve``).

    0 when slack (lt/ls <= 1), a two-corner toe up to norm_force_at_toe_end, then
    a line of slope stiffness_at_one_norm_force through 1 at 1 +
    strain_at_one_norm_force. The optional stiffness_at_one_norm_force,
    norm_force_at_toe_end and curviness are all given or all None; None fills
    OpenSim's fitted values 1.375/strain, 2/3 and 0.5. OpenSim's checks: strain >
    0, 0 < toe force < 1, stiffness > 1/strain, curviness in [0, 1].

    >>> fse = tendon_force_length_curve()
    >>> round(fse.properties["stiffness_at_one_norm_force"], 6), round(fse(1.049), 12)
    (28.061224, 1.0)
    """
    kind = "TendonForceLengthCurve"
    optional = ("stiffness_at_one_norm_force", "norm_force_at_toe_end", "curviness")
    props = dict(strain_at_one_norm_force=strain_at_one_norm_force,
                 stiffness_at_one_norm_force=stiffness_at_one_norm_force,
                 norm_force_at_toe_end=norm_force_at_toe_end, curviness=curviness)
    props = {k: (None if v is None and k in optional else _number(kind, k, v)) for k, v in props.items()}
    e_iso = props["strain_at_one_norm_force"]
    if not _optional_set(kind, props, optional):
        # OpenSim's fitted default (TendonForceLengthCurve::ensureCurveUpToDate)
        props.update(stiffness_at_one_norm_force=_div(1.375, e_iso), norm_force_at_toe_end=2.0 / 3.0, curviness=0.5)
    k_iso, f_toe, curv = props["stiffness_at_one_norm_force"], props["norm_force_at_toe_end"], props["curviness"]
    _require(e_iso > 0, kind, f"strain_at_one_norm_force must be > 0, got {e_iso!r}")
    _require(0 < f_toe < 1, kind, f"norm_force_at_toe_end must be > 0 and < 1, got {f_toe!r}")
    _require(k_iso > 1 / e_iso, kind, f"stiffness_at_one_norm_force must be > 1/strain_at_one_norm_force "
                                      f"= {1 / e_iso!r}, got {k_iso!r}")
    _require(0 <= curv <= 1, kind, f"curviness must be in [0, 1], got {curv!r}")
    c = _scale_curviness(curv)
    x0, y0 = 1.0, 0.0
    x_iso, y_iso = 1.0 + e_iso, 1.0
    y_toe = f_toe
    x_toe = (y_toe - 1) / k_iso + x_iso          # where the toe becomes the line of slope k_iso
    x_foot, y_foot = 1.0 + (x_toe - 1.0) / 10.0, 0.0
    y_toe_mid = y_toe * 0.5
    x_toe_mid = (y_toe_mid - y_iso) / k_iso + x_iso
    dydx_toe_mid = _div(y_toe_mid - y_foot, x_toe_mid - x_foot)
    x_toe_ctrl = x_foot + 0.5 * (x_toe_mid - x_foot)
    y_toe_ctrl = y_foot + dydx_toe_mid * (x_toe_ctrl - x_foot)
    corners = [_corner(kind, 0, x0, y0, 0.0, x_toe_ctrl, y_toe_ctrl, dydx_toe_mid, c),
               _corner(kind, 1, x_toe_ctrl, y_toe_ctrl, dydx_toe_mid, x_toe, y_toe, k_iso, c)]
    return _build(kind, props, corners, x0, x_toe, y0, y_toe, 0.0, k_iso)




active_force_length_curve = _public(_active_force_length)
force_velocity_curve = _public(_force_velocity)
force_velocity_inverse_curve = _public(_force_velocity_inverse)
fiber_force_length_curve = _public(_fiber_force_length)
tendon_force_length_curve = _public(_tendon_force_length)


# ---------------------------------------------------------------- the muscle's curves
class MillardCurves(NamedTuple):
    """The five curves a Millard2012EquilibriumMuscle evaluates, as its
    extendFinalizeFromProperties leaves them, packed into one array: ``data``
    (read-only) and ``offsets`` in the order of the curve fields, for
    :func:`bezier_curve_eval`; ``fiber_damping`` (0 when the muscle uses the
    undamped model) and the muscle's name."""

    muscle: str
    active_force_length: BezierCurve
    force_velocity: BezierCurve
    force_velocity_inverse: BezierCurve
    fiber_force_length: BezierCurve
    tendon_force_length: BezierCurve
    fiber_damping: float
    ignore_tendon_compliance: bool
    data: np.ndarray
    offsets: tuple

    @property
    def use_fiber_damping(self) -> bool:
        """The muscle solves the damped equilibrium (Millard et al. eq. 8) when True,
        inverts the force-velocity curve (eq. 6) when False (elastic tendon)."""
        return self.fiber_damping >= MIN_NONZERO_DAMPING


#: The four curve elements of a Millard2012EquilibriumMuscle and their properties, OpenSim's defaults.
CURVE_DEFAULTS = {
    "ActiveForceLengthCurve": dict(min_norm_active_fiber_length=0.47 - 0.0259, transition_norm_fiber_length=0.73,
                                   max_norm_active_fiber_length=1.8123, shallow_ascending_slope=0.8616,
                                   minimum_value=0.1),
    "ForceVelocityCurve": dict(concentric_slope_at_vmax=0.0, concentric_slope_near_vmax=0.25, isometric_slope=5.0,
                               eccentric_slope_at_vmax=0.0, eccentric_slope_near_vmax=0.15,
                               max_eccentric_velocity_force_multiplier=1.4, concentric_curviness=0.6,
                               eccentric_curviness=0.9),
    "FiberForceLengthCurve": dict(strain_at_zero_force=0.0, strain_at_one_norm_force=0.7,
                                  stiffness_at_low_force=None, stiffness_at_one_norm_force=None, curviness=None),
    "TendonForceLengthCurve": dict(strain_at_one_norm_force=0.049, stiffness_at_one_norm_force=None,
                                   norm_force_at_toe_end=None, curviness=None),
}
#: OpenSim's defaults of the muscle's own properties that decide how it adjusts the curves.
MUSCLE_DEFAULTS = dict(fiber_damping=0.1, ignore_tendon_compliance=False)


def _muscle_name(el) -> str:
    return el.get("name") or "(unnamed)"


def curve_properties_from_xml(muscle_element) -> dict:
    """The curve properties a Millard2012EquilibriumMuscle element (an
    ``xml.etree.ElementTree.Element``) gives, as written: ``{"ActiveForceLengthCurve":
    {...}, ..., "muscle": {"fiber_damping": ..., "ignore_tendon_compliance": ...}}``.
    An absent curve element or property takes OpenSim's default
    (:data:`CURVE_DEFAULTS`, :data:`MUSCLE_DEFAULTS`); an optional property
    left empty (``<curviness></curviness>``) is None ("not set"). A value that
    is not a number, or an empty required property, is one
    :class:`~nmsim.errors.ModelFileError` line naming the muscle and the
    property (OpenSim silently keeps the default there, and reads ``0.6abc``
    as 0.6). A ``<defaults>`` block of the model is not applied."""
    name = _muscle_name(muscle_element)
    out = {}
    for kind, defaults in CURVE_DEFAULTS.items():
        props = dict(defaults)
        el = muscle_element.find(kind)
        if el is not None:
            for prop, default in defaults.items():
                child = el.find(prop)
                if child is None:
                    continue
                text = (child.text or "").strip()
                if not text:
                    if default is not None:
                        raise ModelFileError(f"muscle {name!r}: {kind}/{prop} is empty (it needs a number)")
                    props[prop] = None
                    continue
                try:
                    props[prop] = float(text)
                except ValueError:
                    raise ModelFileError(f"muscle {name!r}: {kind}/{prop} must be a number, "
                                         f"got {text!r}") from None
        out[kind] = props
    muscle = dict(MUSCLE_DEFAULTS)
    child = muscle_element.find("fiber_damping")
    if child is not None and (child.text or "").strip():
        try:
            muscle["fiber_damping"] = float(child.text)
        except ValueError:
            raise ModelFileError(f"muscle {name!r}: fiber_damping must be a number, "
                                 f"got {child.text.strip()!r}") from None
    child = muscle_element.find("ignore_tendon_compliance")
    if child is not None and (child.text or "").strip():
        muscle["ignore_tendon_compliance"] = child.text.strip().lower() == "true"
    out["muscle"] = muscle
    return out


def muscle_curve_properties(properties: dict, where: str = "muscle") -> dict:
    """The curve properties as Millard2012EquilibriumMuscle::extendFinalizeFromProperties
    leaves them (from :func:`curve_properties_from_xml`'s dict; a new dict,
    with ``"ForceVelocityInverseCurve"`` added):

    - fiber_damping below MIN_NONZERO_DAMPING (0.001) becomes 0: the undamped model;
    - concentric_slope_near_vmax and eccentric_slope_near_vmax must be >= SqrtEps;
    - elastic tendon, undamped (Millard et al. eq. 6): minimum_value at least 0.1,
      each slope at vmax at least half its near-vmax slope;
    - damped, or rigid tendon (eq. 8): minimum_value at most 0, slopes at vmax at most 0;
    - the inverse force-velocity curve (which the damped model uses for its
      first guess, the undamped one to get the fiber velocity) takes the
      force-velocity properties with both slopes at vmax half the near-vmax slopes.

    ``where`` names the muscle in the error message."""
    p = {k: dict(v) for k, v in properties.items()}
    m = p["muscle"]
    if not m["fiber_damping"] >= MIN_NONZERO_DAMPING:
        m["fiber_damping"] = 0.0
    damped = m["fiber_damping"] >= MIN_NONZERO_DAMPING
    fal, fv = p["ActiveForceLengthCurve"], p["ForceVelocityCurve"]
    for side in ("concentric", "eccentric"):
        near = fv[f"{side}_slope_near_vmax"]
        if near < SQRT_EPS:
            raise ModelFileError(f"{where}: ForceVelocityCurve/{side}_slope_near_vmax = {near!r} must be "
                                 f">= SqrtEps (1.49e-8) (Millard2012EquilibriumMuscle's check)")
    if not m["ignore_tendon_compliance"] and not damped:
        if fal["minimum_value"] < 0.1:
            fal["minimum_value"] = 0.1
        for side in ("concentric", "eccentric"):
            half = fv[f"{side}_slope_near_vmax"] * 0.5
            if fv[f"{side}_slope_at_vmax"] < half:
                fv[f"{side}_slope_at_vmax"] = half
    else:
        if fal["minimum_value"] > 0.0:
            fal["minimum_value"] = 0.0
        for side in ("concentric", "eccentric"):
            if fv[f"{side}_slope_at_vmax"] > 0.0:
                fv[f"{side}_slope_at_vmax"] = 0.0
    inv = dict(fv)
    inv["concentric_slope_at_vmax"] = fv["concentric_slope_near_vmax"] * 0.5
    inv["eccentric_slope_at_vmax"] = fv["eccentric_slope_near_vmax"] * 0.5
    p["ForceVelocityInverseCurve"] = inv
    return p


def curves_from_xml(muscle_element) -> MillardCurves:
    """The packed curves of a Millard2012EquilibriumMuscle element (an
    ``xml.etree.ElementTree.Element`` of a .osim file), as the muscle evaluates
    them: the file's properties (absent ones: OpenSim's defaults,
    :func:`curve_properties_from_xml`), adjusted as the muscle adjusts them
    (:func:`muscle_curve_properties`), built and checked as OpenSim builds and
    checks them. Errors are one :class:`~nmsim.errors.ModelFileError` line
    naming the muscle and the curve.

    >>> el = ET.fromstring('<Millard2012EquilibriumMuscle name="soleus"><TendonForceLengthCurve>'
    ...                    '<strain_at_one_norm_force>0.1</strain_at_one_norm_force>'
    ...                    '</TendonForceLengthCurve></Millard2012EquilibriumMuscle>')
    >>> c = curves_from_xml(el)
    >>> c.tendon_force_length.properties["stiffness_at_one_norm_force"], c.use_fiber_damping
    (13.75, True)
    >>> c.active_force_length(0.2)      # the damped model sets minimum_value to 0
    0.0
    """
    name = _muscle_name(muscle_element)
    return curves_from_properties(curve_properties_from_xml(muscle_element), name)


def curves_from_properties(properties: dict, name: str = "(unnamed)") -> MillardCurves:
    """The packed curves of a Millard2012EquilibriumMuscle named ``name`` from
    its properties as written (the dict of :func:`curve_properties_from_xml`:
    one dict per curve element, and ``"muscle"``), adjusted
    (:func:`muscle_curve_properties`), built and checked as OpenSim does; the
    second half of :func:`curves_from_xml`, shared with
    :func:`nmsim.muscle.families.millard2012.row_from_params`. Errors are one
    :class:`~nmsim.errors.ModelFileError` line naming the muscle and the curve."""
    where = f"muscle {name!r}"
    p = muscle_curve_properties(properties, where)
    builders = (("ActiveForceLengthCurve", _active_force_length), ("ForceVelocityCurve", _force_velocity),
                ("ForceVelocityInverseCurve", _force_velocity_inverse),
                ("FiberForceLengthCurve", _fiber_force_length), ("TendonForceLengthCurve", _tendon_force_length))
    curves = []
    for kind, build in builders:
        try:
            curves.append(build(**p[kind]))
        except _CurveError as exc:
            raise ModelFileError(f"{where}: {exc}") from None
    data, offsets = pack(curves)
    return MillardCurves(name, *curves, fiber_damping=p["muscle"]["fiber_damping"],
                         ignore_tendon_compliance=p["muscle"]["ignore_tendon_compliance"],
                         data=data, offsets=offsets)
