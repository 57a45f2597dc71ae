"""OpenSim's scalar functions (:mod:`nmsim.skeleton.functions`) against OpenSim 4.6 run live.

What is checked, with ``opensim`` as the oracle (the module skips without it):

1. Every function of OpenSim's model library (``shared/opensim/models``, every
   ``.osim`` file, read with ElementTree): each CustomJoint's six TransformAxis
   functions, each CoordinateCouplerConstraint's coupled_coordinates_function and
   each MovingPathPoint's x/y/z_location. Each is parsed by
   :func:`function_from_xml` from the raw file and compared with the function
   object OpenSim built when it loaded the same file (``opensim.Model``), value,
   first and second derivative, at a grid over [-2 pi, 2 pi] and, for splines,
   at every knot, between knots, 1e-14 and 1e-12 from each knot and 1 beyond the
   ends (extrapolation). Agreement required: 1e-12 relative + 1e-16 absolute.
   Measured with OpenSim 4.6: 1,747 functions (1,416 transform axes, 25
   couplers, 306 path-point coordinates) in the 27 of 35 files that have any,
   291,882 numbers: every one bit-for-bit OpenSim's (max error 0) for Constant,
   LinearFunction, PolynomialFunction, SimmSpline, MultiplierFunction(SimmSpline)
   and MultiplierFunction(Constant), the only types the library uses there.
2. Synthetic functions drawn by hypothesis (random knots and values, random
   polynomial coefficients, slopes, constants, multiplier scales), compared the
   same way with OpenSim objects built through its API or, for
   MultiplierFunction and NaturalCubicSpline, loaded from the same XML text
   (measured apart: 2,000 random splines of 2-20 knots and 2,000 polynomials of
   degree 0-8, 348,528 points, max error 0).
3. Malformed or unsupported XML raises a one-line ModelFileError naming the type.
4. The comparison itself can fail: a 1e-9 relative change of one spline
   coefficient breaks the tolerance, and a one-ulp change shows in the measured
   error, which is 0 for the true record.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nmsim.errors import ModelFileError, OptionValueError
from nmsim.skeleton import functions as fn
from nmsim.skeleton.functions import (
    FN_SIMMSPLINE,
    FunctionData,
    constant,
    evaluate,
    fn_eval,
    function_from_xml,
    linear,
    multiplier,
    pack_functions,
    polynomial,
    simm_spline,
)

osim = pytest.importorskip("opensim")
osim.Logger.setLevelString("error")

ROOT = Path(__file__).resolve().parents[1]
#: OpenSim's model library, next to the repository (``../shared/opensim/models``).
MODELS = ROOT.parent / "shared" / "opensim" / "models"
if not MODELS.is_dir():
    MODELS = Path("/work/shared/opensim/models")
OSIM_FILES = sorted(MODELS.rglob("*.osim")) if MODELS.is_dir() else []
needs_models = pytest.mark.skipif(not OSIM_FILES, reason=f"{MODELS} is not on this machine")

RTOL, ATOL = 1e-12, 1e-16
FUNCTION_TAGS = {"Constant", "LinearFunction", "PolynomialFunction", "SimmSpline", "NaturalCubicSpline",
                 "natCubicSpline", "MultiplierFunction", "GCVSpline", "StepFunction", "PiecewiseLinearFunction",
                 "PiecewiseConstantFunction", "Sine", "ExpressionBasedFunction", "MultivariatePolynomialFunction"}
GRID = np.linspace(-2 * math.pi, 2 * math.pi, 33)


# --------------------------------------------------------------------------- the oracle

def opensim_eval(of, x: float, derivative: int) -> float:
    if derivative == 0:
        return of.calcValue(osim.Vector(1, float(x)))
    return of.calcDerivative(osim.StdVectorInt([0] * derivative), osim.Vector(1, float(x)))


def probe_points(fd: FunctionData) -> np.ndarray:
    """The grid, plus for a spline its knots, midpoints, quarter points, points
    1e-14 and 1e-12 on either side of each knot and 1 beyond each end."""
    xs = [GRID]
    if fd.kind == FN_SIMMSPLINE:
        n = int(fd.payload[0])
        k = fd.payload[1:1 + n]
        h = np.diff(k)
        xs += [k, k[:-1] + h / 2, k[:-1] + h / 4, k[:-1] + 3 * h / 4,
               k - 1e-14, k + 1e-14, k - 1e-12, k + 1e-12, [k[0] - 1.0, k[-1] + 1.0]]
    return np.concatenate(xs)


def disagreement(fd: FunctionData, of, xs) -> tuple[list[float], list[str]]:
    """Max relative error per derivative order (0 where bit-equal) and the
    points beyond RTOL/ATOL, described."""
    worst, bad = [0.0, 0.0, 0.0], []
    for d in range(3):
        ours = evaluate(fd, xs, d)
        ref = np.array([opensim_eval(of, x, d) for x in xs])
        err = np.abs(ours - ref)
        both_nan = np.isnan(ours) & np.isnan(ref)
        err[both_nan] = 0.0
        rel = np.where(err == 0, 0.0, err / np.maximum(np.abs(ref), np.finfo(float).tiny))
        worst[d] = float(np.max(rel)) if rel.size else 0.0
        for i in np.flatnonzero(~(err <= RTOL * np.abs(ref) + ATOL)):
            bad.append(f"d{d} at x={xs[i]!r}: nmsim {ours[i]!r}, OpenSim {ref[i]!r}")
    return worst, bad


# --------------------------------------------------------------------------- the model library

def read_osim(path: Path) -> ET.Element:
    """The file's XML. OpenSim writes names like ``HuntCrossleyForce::ContactParameters``,
    which are not well-formed XML names: ``::`` is spelled ``__`` first (those
    elements hold no functions)."""
    text = path.read_text(encoding="utf-8")
    return ET.fromstring(re.sub(r"(</?[A-Za-z_][\w.-]*)::", r"\1__", text))


def function_element(holder: ET.Element) -> ET.Element | None:
    """The function inside a property element: ``<function><T/></function>``,
    ``<T name="function"/>`` or ``<x_location><T/></x_location>``."""
    for child in holder:
        if child.tag in FUNCTION_TAGS:
            return child
        if child.tag == "function" and len(child):
            return child[0]
    return None


def library_functions(path: Path):
    """[(where, xml element, getter(model) -> opensim Function)] of one file."""
    root = read_osim(path)
    out = []
    for j in root.iter("CustomJoint"):
        axes = j.find("SpatialTransform").findall("TransformAxis")
        for k, ax in enumerate(axes):
            def get(model, jname=j.get("name"), k=k, aname=ax.get("name")):
                st_ = osim.CustomJoint.safeDownCast(model.getJointSet().get(jname)).getSpatialTransform()
                axis = st_.getTransformAxis(k)
                assert axis.getName() == aname
                return axis.getFunction()
            out.append((f"{j.get('name')}/{ax.get('name')}", function_element(ax), get))
    for c in root.iter("CoordinateCouplerConstraint"):
        def get(model, cname=c.get("name")):
            return osim.CoordinateCouplerConstraint.safeDownCast(model.getConstraintSet().get(cname)).getFunction()
        out.append((c.get("name"), function_element(c.find("coupled_coordinates_function")), get))
    for force in root.iter():
        if force.find("GeometryPath") is None:
            continue
        for p in force.iter("MovingPathPoint"):
            for axis in "xyz":
                def get(model, key=f"/forceset/{force.get('name')}/path/{p.get('name')}", axis=axis):
                    point = osim.MovingPathPoint.safeDownCast(model.getComponent(key))
                    return getattr(point, f"get_{axis}_location")()
                out.append((f"{force.get('name')}/{p.get('name')}/{axis}_location",
                            function_element(p.find(f"{axis}_location")), get))
    return out


@needs_models
def test_the_library_uses_only_supported_types():
    """The walk finds every function of a joint, a coupler or a moving path point
    (as many as the raw text has TransformAxis, CoordinateCouplerConstraint and
    3 x MovingPathPoint elements); each is one of the supported types (so
    refusing GCVSpline and the rest is safe), and every expected type occurs."""
    seen, total = {}, 0
    for path in OSIM_FILES:
        text = path.read_text(encoding="utf-8")
        expected = sum(len(re.findall(rf"<{tag}[\s>]", text)) * k for tag, k in
                       (("TransformAxis", 1), ("CoordinateCouplerConstraint", 1), ("MovingPathPoint", 3)))
        cases = library_functions(path)
        assert len(cases) == expected, path.name
        for where, el, _ in cases:
            assert el is not None, f"{path.name}: {where}: no function element found"
            assert not any(e.tag in fn.UNSUPPORTED for e in el.iter()), f"{path.name}: {where}: {el.tag}"
            name = function_from_xml(el).type_name
            seen[name] = seen.get(name, 0) + 1
        total += len(cases)
    print(f"{total} functions in {len(OSIM_FILES)} files: {seen}")
    assert {"Constant", "LinearFunction", "PolynomialFunction", "SimmSpline", "MultiplierFunction(SimmSpline)",
            "MultiplierFunction(Constant)"} <= set(seen), seen
    assert total > 1000


@needs_models
@pytest.mark.parametrize("path", OSIM_FILES, ids=[str(p.relative_to(MODELS)) for p in OSIM_FILES])
def test_library_function_agrees_with_opensim(path):
    """Each function of the file, parsed from the raw XML, against the object
    OpenSim built from the same file: value, slope and curvature."""
    model = osim.Model(str(path))
    model.finalizeFromProperties()
    cases = library_functions(path)
    failures, worst = [], {}
    for where, el, get in cases:
        fd = function_from_xml(el, where=f"{path.name}: {where}: ")
        of = get(model)
        assert of.getConcreteClassName() == ("SimmSpline" if el.tag in fn.SIMMSPLINE_TAGS else el.tag), where
        w, bad = disagreement(fd, of, probe_points(fd))
        worst[fd.type_name] = max(worst.get(fd.type_name, 0.0), *w)
        failures += [f"{where}: {b}" for b in bad[:3]]
    print(f"{path.name}: {len(cases)} functions, max relative error by type {worst}")
    assert not failures, f"{len(failures)} disagreements, first: " + "; ".join(failures[:5])


def test_the_comparison_can_fail():
    """A 1e-9 relative change of one spline coefficient fails the tolerance; a
    one-ulp change shows in the measured error (which is 0 for the real record)."""
    x, y = [0.0, 0.3, 0.9, 1.4, 2.0], [0.01, -0.02, 0.015, 0.0, 0.03]
    of = opensim_spline(x, y)
    good = simm_spline(x, y)
    assert disagreement(good, of, probe_points(good)) == ([0.0, 0.0, 0.0], [])
    c2 = 1 + 1 + 3 * 5 + 2                          # [m, n, x(5), y(5), b(5), c(5)...]: c_2
    changes = ((lambda v: v * (1 + 1e-9), "tolerance"), (lambda v: np.nextafter(v, np.inf), "measure"))
    for change, caught in changes:
        data = good.data.copy()
        data[c2] = change(data[c2])
        worst, bad = disagreement(FunctionData(good.kind, data), of, probe_points(good))
        assert (bool(bad) if caught == "tolerance" else max(worst) > 0), caught


# --------------------------------------------------------------------------- synthetic functions

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def knots(draw):
    n = draw(st.integers(2, 20))
    x = sorted(draw(st.lists(st.floats(-5.0, 5.0, allow_nan=False), min_size=n, max_size=n, unique=True)))
    y = draw(st.lists(finite, min_size=n, max_size=n))
    return x, y


def opensim_spline(x, y):
    of = osim.SimmSpline()
    for a, b in zip(x, y):
        of.addPoint(a, b)
    return of


def assert_agree(fd, of, xs):
    _, bad = disagreement(fd, of, np.asarray(xs, dtype=float))
    assert not bad, bad[:5]


@SETTINGS
@given(knots(), st.lists(st.floats(-8.0, 8.0, allow_nan=False), max_size=10))
def test_random_simm_spline(kn, extra):
    x, y = kn
    fd = simm_spline(x, y)
    assert_agree(fd, opensim_spline(x, y), np.concatenate([probe_points(fd), extra]))


@SETTINGS
@given(st.lists(finite, min_size=1, max_size=9), st.lists(st.floats(-3.0, 3.0, allow_nan=False), max_size=10))
def test_random_polynomial(coefficients, extra):
    fd = polynomial(coefficients)
    assert_agree(fd, osim.PolynomialFunction(osim.Vector(coefficients)), np.concatenate([GRID, extra]))


@SETTINGS
@given(finite, finite, finite)
def test_random_linear_and_constant(slope, intercept, value):
    assert_agree(linear(slope, intercept), osim.LinearFunction(slope, intercept), GRID)
    assert_agree(constant(value), osim.Constant(value), GRID)


def opensim_from_xml(text: str):
    """The OpenSim function in ``text`` (one function element), as OpenSim reads a file."""
    fd, name = tempfile.mkstemp(suffix=".xml")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(f'<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000">\n{text}\n'
                    f"</OpenSimDocument>\n")
        return osim.Function.safeDownCast(osim.OpenSimObject.makeObjectFromFile(name))
    finally:
        os.unlink(name)


def numbers(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def spline_xml(tag: str, x, y) -> str:
    return f"<{tag}><x>{numbers(x)}</x><y>{numbers(y)}</y></{tag}>"


inner_functions = st.one_of(
    knots().map(lambda k: spline_xml("SimmSpline", *k)),
    knots().map(lambda k: spline_xml("NaturalCubicSpline", *k)),
    st.lists(finite, min_size=1, max_size=7).map(
        lambda a: f"<PolynomialFunction><coefficients>{numbers(a)}</coefficients></PolynomialFunction>"),
    st.tuples(finite, finite).map(lambda a: f"<LinearFunction><coefficients>{numbers(a)}</coefficients>"
                                            f"</LinearFunction>"),
    finite.map(lambda v: f"<Constant><value>{v!r}</value></Constant>"),
)


@settings(max_examples=60, deadline=None)
@given(inner_functions, st.lists(st.floats(-3.0, 3.0, allow_nan=False), max_size=2))
def test_random_xml_functions_and_multipliers(inner, scales):
    """The same XML text read by nmsim and by OpenSim, wrapped in zero, one or
    two MultiplierFunctions."""
    text = inner
    for s in scales:
        text = f"<MultiplierFunction><function>{text}</function><scale>{s!r}</scale></MultiplierFunction>"
    fd = function_from_xml(ET.fromstring(text))
    assert fd.scales == tuple(scales)
    assert_agree(fd, opensim_from_xml(text), probe_points(fd))


def test_natural_cubic_spline_is_a_simm_spline_in_opensim():
    text = "<NaturalCubicSpline><x>0 1 2 3.5</x><y>0 1 0 2</y></NaturalCubicSpline>"
    of = opensim_from_xml(text)
    assert of.getConcreteClassName() == "SimmSpline"
    fd = function_from_xml(ET.fromstring(text))
    assert fd.kind == fn.FN_NATURAL_CUBIC == FN_SIMMSPLINE
    assert_agree(fd, of, probe_points(fd))


def test_xml_defaults_are_opensims():
    """Missing optional fields take OpenSim's defaults: Constant 0, LinearFunction
    [1 0], PolynomialFunction [1], MultiplierFunction scale 1."""
    for text in ("<Constant/>", "<LinearFunction/>", "<PolynomialFunction/>",
                 "<MultiplierFunction><function><LinearFunction/></function></MultiplierFunction>"):
        fd = function_from_xml(ET.fromstring(text))
        assert_agree(fd, opensim_from_xml(text), GRID)


def test_docstring_example_matches_opensim():
    """The module docstring's numbers are OpenSim's."""
    x, y = [-2.0944, -1.0472, 0.0, 2.0944], [-0.0032, 0.0041, -0.0031, -0.00525]
    of = opensim_spline(x, y)
    assert evaluate(multiplier(simm_spline(x, y), 2.0), -3.0) == 2.0 * opensim_eval(of, -3.0, 0)


# --------------------------------------------------------------------------- packing and the Python view

def test_pack_functions_evaluates_each_record():
    fds = [constant(0.25), simm_spline([0, 1, 2], [0, 1, 4]), multiplier(polynomial([1, -2, 3]), 0.5),
           linear(-1.0, 0.1), multiplier(multiplier(simm_spline([0, 1], [1, 0]), 2.0), 3.0)]
    kinds, offsets, data = pack_functions(fds)
    assert kinds.dtype == offsets.dtype == np.int64 and data.dtype == np.float64
    assert offsets[0] == 0 and offsets[-1] == data.size and offsets.size == len(fds) + 1
    for i, fd in enumerate(fds):
        np.testing.assert_array_equal(data[offsets[i]:offsets[i + 1]], fd.data)
        for x in (-1.5, 0.0, 0.5, 1.0, 3.0):
            assert fn_eval(kinds[i], data, offsets[i], x) == tuple(evaluate(fd, x, d) for d in range(3))
    kinds, offsets, data = pack_functions([])
    assert kinds.size == 0 and offsets.tolist() == [0] and data.size == 0


def test_evaluate_shapes_and_bad_arguments():
    fd = polynomial([2.0, 1.0])
    assert isinstance(evaluate(fd, 1.0), float)
    assert evaluate(fd, np.zeros((2, 3)), 1).shape == (2, 3)
    with pytest.raises(OptionValueError, match="derivative must be 0, 1 or 2"):
        evaluate(fd, 0.0, derivative=3)
    with pytest.raises(TypeError, match="not a FunctionData"):
        pack_functions([fd, 1.0])


def test_unknown_kind_is_nan():
    f = fn_eval(99, np.array([0.0, 1.0]), 0, 0.5)
    assert all(math.isnan(v) for v in f)


def test_polynomial_of_degree_zero_and_one():
    for a in ([3.0], [2.0, -1.0]):
        assert_agree(polynomial(a), osim.PolynomialFunction(osim.Vector(a)), GRID)


# --------------------------------------------------------------------------- errors

@pytest.mark.parametrize("text, message", [
    ("<Foo><x>1</x></Foo>", "unknown function type 'Foo'"),
    ("<GCVSpline><x>0 1</x><y>0 1</y></GCVSpline>", "GCVSpline is not supported"),
    ("<StepFunction/>", "StepFunction is not supported"),
    ("<SimmSpline><x>0 1 2</x><y>0 1</y></SimmSpline>", "SimmSpline: x has 3 values, y has 2"),
    ("<SimmSpline><x>0 2 1</x><y>0 1 2</y></SimmSpline>", "SimmSpline: x must increase strictly, x\\[2\\]"),
    ("<NaturalCubicSpline><x>0 1 1</x><y>0 1 2</y></NaturalCubicSpline>", "NaturalCubicSpline: x must increase"),
    ("<SimmSpline><x>0</x><y>0</y></SimmSpline>", "SimmSpline: needs at least 2 knots"),
    ("<SimmSpline><y>0 1</y></SimmSpline>", "SimmSpline: no <x>"),
    ("<SimmSpline><x>0 one</x><y>0 1</y></SimmSpline>", "SimmSpline: <x> holds 'one', not a number"),
    ("<SimmSpline><x>0 nan</x><y>0 1</y></SimmSpline>", "SimmSpline: x must be finite"),
    ("<LinearFunction><coefficients>1 2 3</coefficients></LinearFunction>",
     "LinearFunction: <coefficients> must be 2"),
    ("<PolynomialFunction><coefficients></coefficients></PolynomialFunction>", "PolynomialFunction: coefficients"),
    ("<Constant><value>1 2</value></Constant>", "Constant: <value> must be one number"),
    ("<MultiplierFunction><scale>2</scale></MultiplierFunction>", "MultiplierFunction: <function> must hold one"),
    ("<MultiplierFunction><function><Foo/></function></MultiplierFunction>", "unknown function type 'Foo'"),
    ("<MultiplierFunction><function><SimmSpline><x>0 1</x><y>1</y></SimmSpline></function></MultiplierFunction>",
     "SimmSpline: x has 2 values, y has 1"),
])
def test_malformed_or_unsupported_xml_is_one_line_error(text, message):
    with pytest.raises(ModelFileError, match=message) as info:
        function_from_xml(ET.fromstring(text))
    assert "\n" not in str(info.value)
    assert isinstance(info.value, ValueError)


def test_error_names_where():
    with pytest.raises(ModelFileError, match=r"^leg\.osim: knee_r/translation1: SimmSpline: x has 2 values"):
        function_from_xml(ET.fromstring("<SimmSpline><x>0 1</x><y>0</y></SimmSpline>"),
                          where="leg.osim: knee_r/translation1: ")


def test_constructors_validate():
    with pytest.raises(ModelFileError, match="MultiplierFunction: scale must be finite"):
        multiplier(constant(1.0), math.inf)
    with pytest.raises(ModelFileError, match="LinearFunction: coefficients must be finite"):
        linear(math.nan, 0.0)
