"""OpenSim's scalar functions of one variable, evaluated as OpenSim 4.6 evaluates them.

A CustomJoint's ``SpatialTransform`` moves its child along or about each
``TransformAxis`` by a function of one coordinate (the knee's translations are
SimmSplines of the knee angle), and a ``CoordinateCouplerConstraint`` makes one
coordinate a function of another. This module gives those functions, with their
first and second derivatives, in compiled code. Units are those of the model:
``x`` is the independent coordinate (rad for a rotational coordinate, m for a
translational one), ``f`` the axis's displacement or the dependent coordinate
(rad or m); ``df`` is f's unit per x's unit, ``ddf`` per x's unit squared.

Types (opensim-core 4.6, ``OpenSim/Common``; SimTK's functions from simbody's
``SimTKcommon/internal/Function.h``):

- ``Constant`` (``OpenSim::Constant``): ``f = value``, derivatives 0;
- ``LinearFunction`` (``OpenSim::LinearFunction`` -> ``SimTK::Function::Linear``):
  ``f = slope x + intercept``, coefficients ``[slope, intercept]``;
- ``PolynomialFunction`` (``OpenSim::PolynomialFunction`` ->
  ``SimTK::Function::Polynomial``): coefficients highest order first, Horner's
  rule; the derivatives by Horner's rule on the coefficients multiplied by their
  powers, as SimTK does;
- ``SimmSpline`` (``OpenSim::SimmSpline``): SIMM's cubic spline through the
  knots, end conditions from third divided differences (``calcCoefficients``),
  ``f = y_k + dx (b_k + dx (c_k + dx d_k))`` on the interval found by binary
  search; outside the knots linear extrapolation with the end slope (``ddf = 0``),
  and within 2e-13 of an end knot that knot's value, slope and ``2 c``;
- ``NaturalCubicSpline``: OpenSim 4.6 reads it as a SimmSpline
  (``Object::renameType("NaturalCubicSpline", "SimmSpline")``, also
  ``natCubicSpline``), so it is one here too (:data:`FN_NATURAL_CUBIC` is
  :data:`FN_SIMMSPLINE`);
- ``MultiplierFunction`` (``OpenSim::MultiplierFunction``): any of the above
  times ``scale``, value and derivatives alike.

``GCVSpline`` and the other OpenSim functions (StepFunction, PiecewiseLinearFunction,
Sine, ExpressionBasedFunction...) are refused: no model of OpenSim's model
library uses them in a joint or a coupler.

Representation: a :class:`FunctionData` is one law code ``kind`` and one float64
record ``data``::

    data = [m, s_1 .. s_m, payload...]

``m`` multiplier layers (0 unless a MultiplierFunction) with their scales, the
innermost first, then the law's payload:

=====================  ==============================================================
kind                   payload
=====================  ==============================================================
``FN_CONSTANT``        ``value``
``FN_LINEAR``          ``slope, intercept``
``FN_SIMMSPLINE``      ``n, x[n], y[n], b[n], c[n], d[n]`` (coefficients at pack time)
``FN_POLYNOMIAL``      ``m, a[m], a1[m-1], a2[m-2]`` (a1, a2: derivative coefficients)
=====================  ==============================================================

The scales are applied one by one after the law, innermost first, as OpenSim's
nested ``calcValue(x) * _scale`` does, so the result is bit-for-bit OpenSim's.
Every coefficient is computed once in Python (:func:`simm_spline`,
:func:`polynomial`...) with OpenSim's operations in OpenSim's order; the
compiled law :func:`fn_eval` only evaluates. :func:`pack_functions` lays many
records end to end for a kernel; :func:`evaluate` is the vectorised Python view
of the same compiled law.

>>> knee_tx = simm_spline([-2.0944, -1.0472, 0.0, 2.0944], [-0.0032, 0.0041, -0.0031, -0.00525])
>>> f, df, ddf = fn_eval(knee_tx.kind, knee_tx.data, 0, -1.0472)
>>> round(f, 6)
0.0041
>>> evaluate(multiplier(knee_tx, 2.0), [-3.0, 0.0]).round(6).tolist()
[-0.0396, -0.0062]
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
from numba import njit

from nmsim.errors import ModelFileError, OptionValueError

#: Law codes (the ``kind`` of a record). Unknown codes evaluate to NaN.
FN_CONSTANT = 0
FN_LINEAR = 1
FN_SIMMSPLINE = 2
#: OpenSim 4.6 reads a NaturalCubicSpline as a SimmSpline (RegisterTypes_osimCommon.cpp).
FN_NATURAL_CUBIC = FN_SIMMSPLINE
FN_POLYNOMIAL = 3

#: OpenSim's names of the laws, by code (for messages and reprs).
KIND_NAMES = {FN_CONSTANT: "Constant", FN_LINEAR: "LinearFunction", FN_SIMMSPLINE: "SimmSpline",
              FN_POLYNOMIAL: "PolynomialFunction"}

#: SimmMacros.h: knot spacings below TINY_NUMBER are raised to it; |x - end knot|
#: <= ROUNDOFF_ERROR counts as the end knot (SimmSpline::calcValue).
TINY_NUMBER = 1e-7
ROUNDOFF_ERROR = 2e-13


@dataclass(frozen=True, eq=False)
class FunctionData:
    """One OpenSim function of one variable as a law code and a float64 record
    (layout in the module docstring). Build it with :func:`constant`,
    :func:`linear`, :func:`polynomial`, :func:`simm_spline`, :func:`multiplier`
    or :func:`function_from_xml`, never by hand: the record holds coefficients
    computed from the knots.

    >>> fd = multiplier(linear(2.0, 0.5), 3.0)
    >>> fd.type_name, fd.scale, fd.data.tolist()
    ('MultiplierFunction(LinearFunction)', 3.0, [1.0, 3.0, 2.0, 0.5])
    """

    kind: int
    data: np.ndarray

    def __post_init__(self):
        data = np.ascontiguousarray(self.data, dtype=np.float64)
        data.setflags(write=False)
        object.__setattr__(self, "data", data)
        object.__setattr__(self, "kind", int(self.kind))

    @property
    def scales(self) -> tuple[float, ...]:
        """The MultiplierFunction scales, innermost first (``()`` if none)."""
        m = int(self.data[0])
        return tuple(float(s) for s in self.data[1:1 + m])

    @property
    def scale(self) -> float:
        """The product of the MultiplierFunction scales (1.0 if none)."""
        return float(math.prod(self.scales))

    @property
    def payload(self) -> np.ndarray:
        """The law's own numbers, after the scales."""
        return self.data[1 + int(self.data[0]):]

    @property
    def type_name(self) -> str:
        """OpenSim's class name(s): ``SimmSpline``, ``MultiplierFunction(SimmSpline)``."""
        name = KIND_NAMES.get(self.kind, f"kind {self.kind}")
        for _ in self.scales:
            name = f"MultiplierFunction({name})"
        return name

    def __repr__(self) -> str:
        return f"FunctionData({self.type_name}, {self.data.size} numbers)"


# --------------------------------------------------------------------------- building records

def _record(kind: int, payload, scales=()) -> FunctionData:
    return FunctionData(kind, np.concatenate([[float(len(scales))], np.asarray(scales, float),
                                              np.asarray(payload, float)]))


def _finite(name: str, field: str, values) -> np.ndarray:
    a = np.asarray(values, dtype=np.float64).ravel()
    if not np.all(np.isfinite(a)):
        raise ModelFileError(f"{name}: {field} must be finite numbers, got {a.tolist()}")
    return a


def constant(value: float) -> FunctionData:
    """``f(x) = value`` (OpenSim::Constant, opensim-core 4.6); f in the unit of
    the quantity it sets (m or rad), derivatives 0."""
    return _record(FN_CONSTANT, _finite("Constant", "value", [value]))


def linear(slope: float, intercept: float) -> FunctionData:
    """``f(x) = slope x + intercept`` (OpenSim::LinearFunction with coefficients
    ``[slope, intercept]``, evaluated by SimTK::Function::Linear, opensim-core
    4.6); ``df = slope``, ``ddf = 0``. slope in f's unit per x's unit."""
    return _record(FN_LINEAR, _finite("LinearFunction", "coefficients", [slope, intercept]))


def polynomial(coefficients) -> FunctionData:
    """``f(x) = a_0 x^p + a_1 x^(p-1) + ... + a_p`` (OpenSim::PolynomialFunction,
    coefficients highest order first, evaluated by SimTK::Function::Polynomial,
    opensim-core 4.6). The derivative coefficients are SimTK's ``a_i (p-i)`` and
    ``a_i (p-i) (p-i-1)``, multiplied in that order."""
    a = _finite("PolynomialFunction", "coefficients", coefficients)
    if a.size < 1:
        raise ModelFileError("PolynomialFunction: coefficients must hold at least one number")
    p = a.size - 1
    a1 = [float(a[i]) * (p - i) for i in range(p)]
    a2 = [float(a[i]) * (p - i) * (p - i - 1) for i in range(p - 1)]
    return _record(FN_POLYNOMIAL, [float(a.size), *a, *a1, *a2])


def simm_spline_coefficients(x, y):
    """``(b, c, d)`` of OpenSim::SimmSpline::calcCoefficients (opensim-core 4.6),
    the same operations in the same order (so the same doubles): the spline on
    ``[x_k, x_{k+1}]`` is ``y_k + dx (b_k + dx (c_k + dx d_k))``. Two knots give
    the straight line; knot spacings are raised to at least TINY_NUMBER."""
    x = [float(v) for v in x]
    y = [float(v) for v in y]
    n = len(x)
    b, c, d = [0.0] * n, [0.0] * n, [0.0] * n
    if n == 2:
        t = max(TINY_NUMBER, x[1] - x[0])
        b[0] = b[1] = (y[1] - y[0]) / t
        return b, c, d
    nm1, nm2 = n - 1, n - 2
    # tridiagonal system: b diagonal, d off-diagonal, c right-hand side
    d[0] = max(TINY_NUMBER, x[1] - x[0])
    c[1] = (y[1] - y[0]) / d[0]
    for i in range(1, nm1):
        d[i] = max(TINY_NUMBER, x[i + 1] - x[i])
        b[i] = 2.0 * (d[i - 1] + d[i])
        c[i + 1] = (y[i + 1] - y[i]) / d[i]
        c[i] = c[i + 1] - c[i]
    # end conditions: third derivatives at the end knots from divided differences
    b[0] = -d[0]
    b[nm1] = -d[nm2]
    c[0] = 0.0
    c[nm1] = 0.0
    if n > 3:
        d31 = max(TINY_NUMBER, x[3] - x[1])
        d20 = max(TINY_NUMBER, x[2] - x[0])
        d1 = max(TINY_NUMBER, x[nm1] - x[n - 3])
        d2 = max(TINY_NUMBER, x[nm2] - x[n - 4])
        d30 = max(TINY_NUMBER, x[3] - x[0])
        d3 = max(TINY_NUMBER, x[nm1] - x[n - 4])
        c[0] = c[2] / d31 - c[1] / d20
        c[nm1] = c[nm2] / d1 - c[n - 3] / d2
        c[0] = c[0] * d[0] * d[0] / d30
        c[nm1] = -c[nm1] * d[nm2] * d[nm2] / d3
    # forward elimination, back substitution
    for i in range(1, n):
        t = d[i - 1] / b[i - 1]
        b[i] -= t * d[i - 1]
        c[i] -= t * c[i - 1]
    c[nm1] /= b[nm1]
    for j in range(nm1):
        i = nm2 - j
        c[i] = (c[i] - d[i] * c[i + 1]) / b[i]
    # polynomial coefficients
    b[nm1] = (y[nm1] - y[nm2]) / d[nm2] + d[nm2] * (c[nm2] + 2.0 * c[nm1])
    for i in range(nm1):
        b[i] = (y[i + 1] - y[i]) / d[i] - d[i] * (c[i + 1] + 2.0 * c[i])
        d[i] = (c[i + 1] - c[i]) / d[i]
        c[i] *= 3.0
    c[nm1] *= 3.0
    d[nm1] = d[nm2]
    return b, c, d


def simm_spline(x, y, *, type_name: str = "SimmSpline") -> FunctionData:
    """OpenSim::SimmSpline (opensim-core 4.6) through the knots ``(x, y)``: x
    strictly increasing (rad or m, the coordinate's unit), y in f's unit, at
    least two knots. Outside ``[x_0, x_{n-1}]`` it is extended linearly with the
    end slope, as OpenSim does. ``type_name`` only names the function in errors
    (``NaturalCubicSpline`` is read as a SimmSpline by OpenSim 4.6)."""
    x = _finite(type_name, "x", x)
    y = _finite(type_name, "y", y)
    if x.size != y.size:
        raise ModelFileError(f"{type_name}: x has {x.size} values, y has {y.size}")
    if x.size < 2:
        raise ModelFileError(f"{type_name}: needs at least 2 knots, got {x.size}")
    bad = np.flatnonzero(np.diff(x) <= 0)
    if bad.size:
        k = int(bad[0])
        raise ModelFileError(f"{type_name}: x must increase strictly, x[{k + 1}] = {float(x[k + 1])!r} "
                             f"follows x[{k}] = {float(x[k])!r}")
    b, c, d = simm_spline_coefficients(x, y)
    return _record(FN_SIMMSPLINE, [float(x.size), *x, *y, *b, *c, *d])


def multiplier(function: FunctionData, scale: float) -> FunctionData:
    """OpenSim::MultiplierFunction (opensim-core 4.6): ``function`` times
    ``scale`` (dimensionless), value and derivatives alike. Nesting is kept
    layer by layer, so nested multipliers round as OpenSim's do."""
    s = float(_finite("MultiplierFunction", "scale", [scale])[0])
    return _record(function.kind, function.payload, (*function.scales, s))


# --------------------------------------------------------------------------- compiled law

@njit(cache=True, error_model="numpy")
def fn_eval(kind, data, off, x):
    """``(f, df/dx, d2f/dx2)`` of the record of law ``kind`` starting at
    ``data[off]``, at ``x`` (the coordinate, rad or m), exactly as OpenSim 4.6's
    ``calcValue``/``calcDerivative`` compute them (see the module docstring for
    the laws and the layout). An unknown ``kind`` gives NaNs; never raises."""
    m = int(data[off])
    p = off + 1 + m                      # first number of the payload
    if kind == FN_CONSTANT:              # OpenSim::Constant
        f, df, ddf = data[p], 0.0, 0.0
    elif kind == FN_LINEAR:              # SimTK::Function::Linear, value = 0; += x a0; += a1
        f = 0.0
        f += x * data[p]
        f += data[p + 1]
        df, ddf = data[p], 0.0
    elif kind == FN_SIMMSPLINE:          # OpenSim::SimmSpline::calcValue / calcDerivative
        n = int(data[p])
        xs, ys, bs, cs, ds = p + 1, p + 1 + n, p + 1 + 2 * n, p + 1 + 3 * n, p + 1 + 4 * n
        last = n - 1
        if x < data[xs]:                             # linear extrapolation below the knots
            f = data[ys] + (x - data[xs]) * data[bs]
            df, ddf = data[bs], 0.0
        elif x > data[xs + last]:                    # ... and above them
            f = data[ys + last] + (x - data[xs + last]) * data[bs + last]
            df, ddf = data[bs + last], 0.0
        elif abs(x - data[xs]) <= ROUNDOFF_ERROR:    # at an end knot
            f, df, ddf = data[ys], data[bs], 2.0 * data[cs]
        elif abs(x - data[xs + last]) <= ROUNDOFF_ERROR:
            f, df, ddf = data[ys + last], data[bs + last], 2.0 * data[cs + last]
        else:
            k = 0
            if n >= 3:                               # binary search for x_k <= x <= x_{k+1}
                i, j = 0, n
                while True:
                    k = (i + j) // 2
                    if x < data[xs + k]:
                        j = k
                    elif x > data[xs + k + 1]:
                        i = k
                    else:
                        break
            dx = x - data[xs + k]
            b, c, d = data[bs + k], data[cs + k], data[ds + k]
            f = data[ys + k] + dx * (b + dx * (c + dx * d))
            df = b + dx * (2.0 * c + 3.0 * dx * d)
            ddf = 2.0 * c + 6.0 * dx * d
    elif kind == FN_POLYNOMIAL:          # SimTK::Function::Polynomial, Horner from 0
        na = int(data[p])
        a, a1, a2 = p + 1, p + 1 + na, p + 1 + na + max(na - 1, 0)
        f, df, ddf = 0.0, 0.0, 0.0
        for i in range(na):
            f = f * x + data[a + i]
        for i in range(na - 1):
            df = df * x + data[a1 + i]
        for i in range(na - 2):
            ddf = ddf * x + data[a2 + i]
    else:
        return np.nan, np.nan, np.nan
    for i in range(m):                   # MultiplierFunction layers, innermost first
        s = data[off + 1 + i]
        f *= s
        df *= s
        ddf *= s
    return f, df, ddf


@njit(cache=True, error_model="numpy")
def _eval_many(kind, data, x, derivative, out):
    for i in range(x.size):
        r = fn_eval(kind, data, 0, x[i])
        out[i] = r[0] if derivative == 0 else (r[1] if derivative == 1 else r[2])


# --------------------------------------------------------------------------- Python views

def evaluate(fd: FunctionData, x, derivative: int = 0):
    """The function ``fd`` (``derivative=0``), its first (1) or second (2)
    derivative at every ``x`` (rad or m; any shape), by the compiled
    :func:`fn_eval`. Returns an array of x's shape (a float for a scalar x).

    >>> evaluate(polynomial([1.0, 0.0, -2.0]), [0.0, 3.0], derivative=1).tolist()
    [0.0, 6.0]
    """
    if derivative not in (0, 1, 2):
        raise OptionValueError(f"derivative must be 0, 1 or 2, got {derivative!r}")
    xa = np.asarray(x, dtype=np.float64)
    flat = np.ascontiguousarray(xa).ravel()
    out = np.empty(flat.size)
    _eval_many(fd.kind, fd.data, flat, int(derivative), out)
    return float(out[0]) if xa.ndim == 0 else out.reshape(xa.shape)


def pack_functions(functions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One table of many functions for a kernel: ``(kinds int64[n], offsets
    int64[n+1], data float64[:])``; function i is ``fn_eval(kinds[i], data,
    offsets[i], x)``, its record ``data[offsets[i]:offsets[i+1]]``.

    >>> kinds, offsets, data = pack_functions([constant(0.1), linear(1.0, 0.0)])
    >>> kinds.tolist(), offsets.tolist(), fn_eval(kinds[1], data, offsets[1], 0.5)
    ([0, 1], [0, 2, 5], (0.5, 1.0, 0.0))
    """
    functions = list(functions)
    for k, fd in enumerate(functions):
        if not isinstance(fd, FunctionData):
            raise TypeError(f"functions[{k}] is a {type(fd).__name__}, not a FunctionData")
    kinds = np.array([fd.kind for fd in functions], dtype=np.int64)
    offsets = np.zeros(len(functions) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([fd.data.size for fd in functions], dtype=np.int64)
    data = np.concatenate([fd.data for fd in functions]) if functions else np.zeros(0)
    return kinds, offsets, np.ascontiguousarray(data, dtype=np.float64)


# --------------------------------------------------------------------------- .osim XML

#: OpenSim function types this module refuses, with the reason.
UNSUPPORTED = {
    "GCVSpline": "no joint or coupler of OpenSim's model library uses it",
    "StepFunction": "no joint or coupler of OpenSim's model library uses it",
    "PiecewiseLinearFunction": "no joint or coupler of OpenSim's model library uses it",
    "PiecewiseConstantFunction": "no joint or coupler of OpenSim's model library uses it",
    "Sine": "no joint or coupler of OpenSim's model library uses it",
    "ExpressionBasedFunction": "no joint or coupler of OpenSim's model library uses it",
    "MultivariatePolynomialFunction": "a function of several variables",
}
#: Element names OpenSim 4.6 reads as a SimmSpline (Object::renameType).
SIMMSPLINE_TAGS = ("SimmSpline", "NaturalCubicSpline", "natCubicSpline")


def _numbers(el, field: str, *, default=None) -> np.ndarray:
    child = el.find(field)
    if child is None:
        if default is not None:
            return np.asarray(default, dtype=np.float64)
        raise ModelFileError(f"{el.tag}: no <{field}>")
    tokens = (child.text or "").split()
    try:
        return np.array([float(t) for t in tokens], dtype=np.float64)
    except ValueError:
        bad = next(t for t in tokens if not _is_float(t))
        raise ModelFileError(f"{el.tag}: <{field}> holds {bad!r}, not a number") from None


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def function_from_xml(element: ET.Element, *, where: str = "") -> FunctionData:
    """The function an OpenSim XML element describes, as in a 4.x ``.osim`` file:

    - ``<Constant><value>v</value></Constant>`` (value 0 if absent, as OpenSim);
    - ``<LinearFunction><coefficients>slope intercept</coefficients>`` ([1 0] if absent);
    - ``<PolynomialFunction><coefficients>a0 a1 ...</coefficients>`` (highest order
      first; [1] if absent);
    - ``<SimmSpline><x>...</x><y>...</y></SimmSpline>`` (also ``NaturalCubicSpline``
      and ``natCubicSpline``, which OpenSim 4.6 reads as SimmSplines);
    - ``<MultiplierFunction><function><T>...</T></function><scale>s</scale>``
      (scale 1 if absent) wrapping any of these.

    The ``name`` attribute is ignored. An unknown or unsupported type, a
    missing or non-numeric field, x and y of different lengths, fewer than two
    knots or x not strictly increasing raise a one-line
    :class:`~nmsim.errors.ModelFileError` naming the type; ``where`` (for
    example ``"leg.osim: knee_r/translation1: "``) is put in front of it.

    >>> el = ET.fromstring("<MultiplierFunction><function><Constant><value>0.5</value>"
    ...                    "</Constant></function><scale>2</scale></MultiplierFunction>")
    >>> evaluate(function_from_xml(el), 7.0)
    1.0
    """
    try:
        return _from_xml(element)
    except ModelFileError as exc:
        if not where:
            raise
        raise ModelFileError(f"{where}{exc}") from None


def _from_xml(element: ET.Element) -> FunctionData:
    tag = element.tag
    if tag == "Constant":
        v = _numbers(element, "value", default=[0.0])
        if v.size != 1:
            raise ModelFileError(f"Constant: <value> must be one number, got {v.size}")
        return constant(v[0])
    if tag == "LinearFunction":
        a = _numbers(element, "coefficients", default=[1.0, 0.0])
        if a.size != 2:
            raise ModelFileError(f"LinearFunction: <coefficients> must be 2 numbers (slope intercept) "
                                 f"for a function of one coordinate, got {a.size}")
        return linear(a[0], a[1])
    if tag == "PolynomialFunction":
        return polynomial(_numbers(element, "coefficients", default=[1.0]))
    if tag in SIMMSPLINE_TAGS:
        return simm_spline(_numbers(element, "x"), _numbers(element, "y"), type_name=tag)
    if tag == "MultiplierFunction":
        scale = _numbers(element, "scale", default=[1.0])
        if scale.size != 1:
            raise ModelFileError(f"MultiplierFunction: <scale> must be one number, got {scale.size}")
        return multiplier(_from_xml(_multiplier_inner(element)), scale[0])
    if tag in UNSUPPORTED:
        raise ModelFileError(f"{tag} is not supported: {UNSUPPORTED[tag]}")
    raise ModelFileError(f"unknown function type {tag!r}; supported: Constant, LinearFunction, "
                         f"PolynomialFunction, SimmSpline, NaturalCubicSpline, MultiplierFunction")


def _multiplier_inner(element: ET.Element) -> ET.Element:
    """The wrapped function of a MultiplierFunction: the one element inside
    ``<function>``, or a child element named ``function`` (``name="function"``)."""
    box = element.find("function")
    candidates = list(box) if box is not None else [c for c in element if c.get("name") == "function"]
    if len(candidates) != 1:
        raise ModelFileError(f"MultiplierFunction: <function> must hold one function, got {len(candidates)}")
    return candidates[0]


# --------------------------------------------------------------------------- model files

#: The ``type`` of a function table in a model file, by law code.
DICT_TYPES = {FN_CONSTANT: "constant", FN_LINEAR: "linear", FN_SIMMSPLINE: "simm_spline",
              FN_POLYNOMIAL: "polynomial"}
_DICT_KEYS = {"constant": ("value",), "linear": ("slope", "intercept"), "simm_spline": ("x", "y"),
              "polynomial": ("coefficients",)}


def function_to_dict(fd: FunctionData) -> dict:
    """The model-file table of ``fd`` (``docs/models.md``): ``{type = "constant", value}``,
    ``{type = "linear", slope, intercept}``, ``{type = "simm_spline", x, y}`` or
    ``{type = "polynomial", coefficients}`` (highest order first), with ``scales``
    (MultiplierFunction layers, innermost first) when there are any. The inverse of
    :func:`function_from_dict`, number for number.

    >>> function_to_dict(multiplier(linear(2.0, 0.5), 3.0))
    {'type': 'linear', 'slope': 2.0, 'intercept': 0.5, 'scales': [3.0]}
    """
    p = fd.payload
    if fd.kind == FN_CONSTANT:
        out = {"type": "constant", "value": float(p[0])}
    elif fd.kind == FN_LINEAR:
        out = {"type": "linear", "slope": float(p[0]), "intercept": float(p[1])}
    elif fd.kind == FN_SIMMSPLINE:
        n = int(p[0])
        out = {"type": "simm_spline", "x": p[1:1 + n].tolist(), "y": p[1 + n:1 + 2 * n].tolist()}
    elif fd.kind == FN_POLYNOMIAL:
        m = int(p[0])
        out = {"type": "polynomial", "coefficients": p[1:1 + m].tolist()}
    else:
        raise ValueError(f"function_to_dict: unknown law code {fd.kind}")
    if fd.scales:
        out["scales"] = list(fd.scales)
    return out


def function_from_dict(d, *, where: str = "") -> FunctionData:
    """The function of a model-file table (:func:`function_to_dict`'s form). A
    missing or unknown ``type``, a missing or extra key, or numbers the law
    refuses raise a one-line :class:`~nmsim.errors.ModelFileError`, ``where``
    in front of it.

    >>> evaluate(function_from_dict({"type": "simm_spline", "x": [0, 1, 2], "y": [0, 1, 4]}), 1.0)
    1.0
    """
    try:
        if not isinstance(d, dict):
            raise ModelFileError(f"expected a table {{type = ...}}, got {type(d).__name__}")
        kind = d.get("type")
        if kind not in _DICT_KEYS:
            raise ModelFileError(f"type: must be one of {', '.join(map(repr, _DICT_KEYS))}, got {kind!r}")
        keys = _DICT_KEYS[kind]
        extra = sorted(set(d) - set(keys) - {"type", "scales"})
        missing = [k for k in keys if k not in d]
        if extra or missing:
            raise ModelFileError(f"a {kind} function takes {', '.join(keys)} (and scales), "
                                 + (f"missing {', '.join(missing)}" if missing else f"not {', '.join(extra)}"))
        if kind == "constant":
            fd = constant(d["value"])
        elif kind == "linear":
            fd = linear(d["slope"], d["intercept"])
        elif kind == "simm_spline":
            fd = simm_spline(d["x"], d["y"])
        else:
            fd = polynomial(d["coefficients"])
        for s in d.get("scales", ()):
            fd = multiplier(fd, s)
        return fd
    except (ModelFileError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{where}{exc}") from None
