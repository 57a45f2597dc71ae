"""Trees (:mod:`nmsim.skeleton.tree`) built from a live ``opensim.Model``, read through
OpenSim 4.6's API (not its file): a reference for the tests, and the model data
(:func:`tree_from_opensim`) and coupled and locked coordinates
(:func:`nmsim.skeleton.opensim_tree.reduction_from_opensim`) of a loaded model.

``opensim`` is imported when a function is called, so this module imports without it.
"""

from __future__ import annotations

import numpy as np

from nmsim.skeleton import functions as fn
from nmsim.skeleton import joints as jt


def _osim():
    import opensim
    return opensim


def _vec(v):
    return np.array([v.get(i) for i in range(v.size())])


def _mat33(R):
    return np.array([[R.get(i, j) for j in range(3)] for i in range(3)])


def _function(f):
    """An OpenSim function as a FunctionData, read through the API."""
    name = f.getConcreteClassName()
    if name == "Constant":
        return fn.constant(_osim().Constant.safeDownCast(f).getValue())
    if name == "LinearFunction":
        lf = _osim().LinearFunction.safeDownCast(f)
        return fn.linear(lf.getSlope(), lf.getIntercept())
    if name == "SimmSpline":
        s = _osim().SimmSpline.safeDownCast(f)
        return fn.simm_spline([s.getX(i) for i in range(s.getSize())], [s.getY(i) for i in range(s.getSize())])
    if name == "PolynomialFunction":
        return fn.polynomial(_vec(_osim().PolynomialFunction.safeDownCast(f).getCoefficients()))
    if name == "MultiplierFunction":
        m = _osim().MultiplierFunction.safeDownCast(f)
        return fn.multiplier(_function(m.getFunction()), m.getScale())
    raise NotImplementedError(name)


def _joint(j):
    """(Joint, its coordinates' names in the Joint's order) of an OpenSim joint."""
    kind = j.getConcreteClassName()
    names = [j.get_coordinates(i).getName() for i in range(j.numCoordinates())]
    simple = {"PinJoint": lambda: jt.revolute([0, 0, 1]), "SliderJoint": lambda: jt.prismatic([1, 0, 0]),
              "WeldJoint": jt.weld, "PlanarJoint": jt.planar, "UniversalJoint": jt.universal}
    if kind in simple:
        return simple[kind](), names
    if kind != "CustomJoint":
        raise NotImplementedError(kind)
    st_ = _osim().CustomJoint.safeDownCast(j).getSpatialTransform()
    axes, coords, functions = [], [], []
    for k in range(6):
        ta = st_.getTransformAxis(k)
        axes.append(_vec(ta.getAxis()))
        cn = ta.getCoordinateNamesInArray()
        coords.append(names.index(cn.get(0)) if cn.getSize() else -1)
        functions.append(_function(ta.getFunction()))
    return jt.custom(axes, coords, functions), names


def tree_from_opensim(model) -> tuple[dict, list[str]]:
    """build_tree's keywords and the coordinate names (in the tree's order) of an OpenSim
    model: bodies in breadth-first order from the ground, frames through the API."""
    js = model.getJointSet()
    by_parent = {}
    for k in range(js.getSize()):
        j = js.get(k)
        by_parent.setdefault(j.getParentFrame().findBaseFrame().getName(), []).append(j)
    ground = model.getGround().getName()
    queue, order = [(ground, -1)], []
    while queue:
        name, idx = queue.pop(0)
        for j in by_parent.get(name, []):
            order.append((j, idx))
            queue.append((j.getChildFrame().findBaseFrame().getName(), len(order) - 1))
    kw = {k: [] for k in ("joints", "parent", "origin", "orientation", "mass", "com", "inertia",
                          "child_origin", "child_orientation")}
    coordinates = []
    for j, p in order:
        joint, names = _joint(j)
        coordinates += names
        body = _osim().Body.safeDownCast(j.getChildFrame().findBaseFrame())
        Xp, Xc = j.getParentFrame().findTransformInBaseFrame(), j.getChildFrame().findTransformInBaseFrame()
        I = body.getInertia()
        kw["joints"].append(joint)
        kw["parent"].append(p)
        kw["origin"].append(_vec(Xp.p()))
        kw["orientation"].append(_vec(Xp.R().convertRotationToBodyFixedXYZ()))
        kw["child_origin"].append(_vec(Xc.p()))
        kw["child_orientation"].append(_vec(Xc.R().convertRotationToBodyFixedXYZ()))
        kw["mass"].append(body.getMass())
        kw["com"].append(_vec(body.getMassCenter()))
        kw["inertia"].append(np.r_[_vec(I.getMoments()), _vec(I.getProducts())])
    kw["gravity"] = _vec(model.getGravity())
    return kw, coordinates


def couplers_from_opensim(model) -> list:
    """Each enforced ``CoordinateCouplerConstraint`` (one independent coordinate) of a
    live ``opensim.Model`` as a :class:`nmsim.skeleton.reduction.Coupler`:
    ``q_dep = scale_factor * f(q_ind)``. Raises ValueError on one line for a coupler of
    several independent coordinates or another enforced constraint type."""
    from nmsim.skeleton.reduction import Coupler
    osim = _osim()
    couplers = []
    cs = model.getConstraintSet()
    for k in range(cs.getSize()):
        c = cs.get(k)
        if not c.get_isEnforced():
            continue
        if c.getConcreteClassName() != "CoordinateCouplerConstraint":
            raise ValueError(f"constraint {c.getName()!r}: {c.getConcreteClassName()} is not supported")
        cc = osim.CoordinateCouplerConstraint.safeDownCast(c)
        ind = cc.getIndependentCoordinateNames()
        if ind.getSize() != 1:
            raise ValueError(f"constraint {c.getName()!r}: {ind.getSize()} independent coordinates, "
                             "only one is supported")
        couplers.append(Coupler(cc.getDependentCoordinateName(), ind.get(0), _function(cc.getFunction()),
                                osim.PropertyHelper.getValueDouble(cc.getPropertyByName("scale_factor"))))
    return couplers


def reduction_from_opensim(model, names=None, *, locked=None):
    """The coupled and locked coordinates of a live ``opensim.Model`` as a
    :class:`nmsim.skeleton.reduction.ReducedCoordinates` over ``names`` (the tree's
    coordinate order, :func:`tree_from_opensim`'s by default).

    Each enforced ``CoordinateCouplerConstraint`` (one independent coordinate) is
    ``q_dep = scale_factor * f(q_ind)``; each coordinate whose ``locked`` property is
    true is held at its default value, unless ``locked`` (``{name: value}``, rad or m)
    gives another (or locks more). Raises ValueError on one line for a coupler of
    several independent coordinates or another enforced constraint type.
    """
    from nmsim.skeleton.reduction import build_reduction
    if names is None:
        names = tree_from_opensim(model)[1]
    couplers = couplers_from_opensim(model)
    held = {}
    coords = model.getCoordinateSet()
    for k in range(coords.getSize()):
        c = coords.get(k)
        if c.get_locked():
            held[c.getName()] = c.getDefaultValue()
    held.update(locked or {})
    return build_reduction(names, couplers, held)
