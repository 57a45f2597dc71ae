"""Import an OpenSim model (``.osim``) as a format-2 model file (``docs/models.md``).

``import_osim("arm26.osim")`` returns the format-2 dict of the model
(``model_from_dict`` validates it, ``model_to_toml`` writes it); the command is
``nmsim model import-osim MODEL.osim -o MODEL.toml [--box COORD=LO:HI ...] [--degree N]``.
The ``opensim`` package is needed only here, and is imported only when an
import runs (``pip install "nmsim[opensim]"``).

What is imported, and how (OpenSim 4.x API):

1. **Topology.** Any tree of ``PinJoint``, ``SliderJoint``, ``UniversalJoint``,
   ``PlanarJoint``, ``CustomJoint`` (a ``revolute`` joint when it is one plain
   rotation, else a ``custom`` joint with its whole SpatialTransform, functions as
   :mod:`nmsim.skeleton.functions` tables) and ``WeldJoint`` (the child body merged
   into the parent: mass, centre of mass and inertia by the parallel-axis theorem;
   into the ground it is dropped). CoordinateCouplerConstraints become
   ``[[couplers]]``, locked coordinates ``[locked]``, CoordinateLimitForces and
   SpringGeneralizedForces ``[[forces]]`` (SI; OpenSim's per-degree properties
   converted), CoordinateActuators ``[[actuators]]``; such an element on a locked
   coordinate is dropped (the lock takes its force), listed in ``[[provenance.dropped]]``
   and warned about by every load. Anything else is refused with
   :class:`OsimImportError`, one line naming the component: FreeJoint and BallJoint,
   other constraints, prescribed coordinates, other forces (torque, point and path
   actuators, path springs, other muscle classes; contact forces unless ``drop_forces``
   names them), Thelen muscles with ``ignore_tendon_compliance`` or
   ``ignore_activation_dynamics`` (OpenSim refuses both itself; a Millard muscle's
   rigid tendon and its ``ignore_activation_dynamics`` are imported), paths that are not a
   ``GeometryPath``. Conditional and moving path
   points are read through OpenSim's own lengths; their coordinates count as crossed.
2. **Skeleton.** nmsim's segment frame is the joint's child frame (the two
   coincide at q = 0, :mod:`nmsim.skeleton.tree`), so each body's centre of
   mass and inertia are re-expressed in it; each joint frame is the parent
   frame expressed in the parent segment's frame (origin and body-fixed X-Y-Z
   angles); the axis is normalized. Joint names are the coordinate names,
   ``q_rest`` the default value, ``range`` the coordinate range.
3. **Muscles.** A ``Thelen2003Muscle`` becomes family ``thelen2003``
   (:class:`nmsim.muscle.families.thelen2003.Thelen2003`), a
   ``Millard2012EquilibriumMuscle`` family ``millard2012``
   (:class:`nmsim.muscle.families.millard2012.Millard2012`): every property of
   the family (OpenSim's names; millard2012's curve properties as
   ``<curve class>_<property>``) is read from the muscle, defaults included, and
   written to the file (an optional curve property that OpenSim leaves empty, to
   fit it, is left out, and fitted the same way by nmsim).
4. **Paths.** By default (``sampler="sobol"``) :func:`nmsim.io.path_fit.fit_muscle_paths`:
   each muscle's crossed independent coordinates (through the tree and the
   couplers), a space-filling design over the box (default: 60 % of each range),
   OpenSim's ``Muscle.getLength`` and ``computeMomentArm`` sampled there, and
   ``lmt(q)`` a polynomial fitted jointly to lengths and moment arms, its degree
   chosen on held-out points (docs/models.md). ``sampler="grid"`` is 0.2's
   method: a grid over the box widened by :data:`BOX_MARGIN`, glitches of
   OpenSim's wrapping paths (a length change that misses the trapezoid prediction
   of the moment arms by more than ``glitch_tol``) dropped and listed in
   ``[[provenance.glitches]]``, the degree chosen on the grid's checkerboard.
   Residuals go to ``[[provenance.fits]]``.
5. **Provenance.** ``[provenance]`` records the source file and its sha256, the
   OpenSim version and the fit settings; ``[path_box]`` the box where the paths
   are valid.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import math
import os
import time
from pathlib import Path

import numpy as np

from nmsim.errors import ModelFileError, NmsimError
from nmsim.io.path_fit import (DEGREE_SLACK, GLITCH_TOL, MOMENT_ARM_WEIGHT, PATH_FORCE_CLASSES,  # noqa: F401
                               OpenSimMissingError, _errors, _fit, _opensim)
from nmsim.models.model import GROUND
from nmsim.muscle.families import FAMILIES
from nmsim.muscle.families import millard2012 as _millard
from nmsim.muscle.families.millard2012 import Millard2012
from nmsim.muscle.families.millard_curves import CURVE_DEFAULTS
from nmsim.muscle.families.thelen2003 import Thelen2003

__all__ = ["BOX_MARGIN", "DEGREE_SLACK", "GLITCH_TOL", "GRID_STEP", "MAX_DEGREE", "MOMENT_ARM_WEIGHT",
           "OpenSimMissingError", "OsimImportError", "default_box", "glitch_summary", "import_osim",
           "parse_box"]

#: rad, grid spacing of the path samples (the trapezoid rule's error at this
#: spacing is far below GLITCH_TOL for smooth paths).
GRID_STEP = 0.025
#: At most this many grid points per set of crossed coordinates (coarser grid beyond).
MAX_POINTS = 20000
#: Largest total degree tried for a path polynomial (the file allows exponents <= 10).
MAX_DEGREE = 8
#: rad, how far the default box reaches past each coordinate's range on both
#: sides: measured motions stray a little past the nominal ranges (IK noise, the
#: filter's overshoot; arm26's IK motion starts at r_elbow_flex = -0.00095 rad,
#: below its range's 0), and a run that starts there must not be flagged
#: path_extrapolated. One grid step (1.4 deg).
BOX_MARGIN = GRID_STEP
#: The muscle classes imported, and their families.
THELEN_CLASS, THELEN_FAMILY = "Thelen2003Muscle", Thelen2003.name
MILLARD_CLASS, MILLARD_FAMILY = "Millard2012EquilibriumMuscle", Millard2012.name
MUSCLE_CLASSES = {THELEN_CLASS: THELEN_FAMILY, MILLARD_CLASS: MILLARD_FAMILY}
#: Passive generalized-force elements imported as ``[[forces]]`` (:mod:`nmsim.skeleton.forces`).
FORCE_CLASSES = ("CoordinateLimitForce", "SpringGeneralizedForce")
#: Ideal actuators imported as ``[[actuators]]``.
ACTUATOR_CLASSES = ("CoordinateActuator",)
#: Contact forces: nmsim has no contact model. A model with one is refused, unless the
#: force is dropped by name (``drop_forces``, ``--drop-force``).
CONTACT_CLASSES = ("HuntCrossleyForce", "ElasticFoundationForce", "SmoothSphereHalfSpaceForce")



class OsimImportError(NmsimError, ValueError):
    """The .osim model holds something the importer cannot represent; the
    one-line message names the component."""


# --------------------------------------------------------------------------- small helpers

def _vec(v, n=3) -> np.ndarray:
    return np.array([v.get(i) for i in range(n)], dtype=float)


def _transform(T) -> tuple[np.ndarray, np.ndarray]:
    """(R, p) of a SimTK Transform (R maps the frame's coordinates to its base's)."""
    R = T.R()
    return np.array([[R.get(i, k) for k in range(3)] for i in range(3)]), _vec(T.p())


def _compose(a, b):
    return a[0] @ b[0], a[0] @ b[1] + a[1]


def _inverse(a):
    return a[0].T, -a[0].T @ a[1]


_IDENTITY = (np.eye(3), np.zeros(3))


def euler_xyz(R) -> list[float]:
    """Body-fixed X-Y-Z angles (rad) of the rotation ``R = Rx(rx) Ry(ry) Rz(rz)``
    (:func:`nmsim.skeleton.chain.rotation_xyz`).

    >>> from nmsim.skeleton.chain import rotation_xyz
    >>> np.round(euler_xyz(rotation_xyz([0.1, -0.2, 0.3])), 12).tolist()
    [0.1, -0.2, 0.3]
    """
    R = np.asarray(R, dtype=float)
    ry = math.asin(max(-1.0, min(1.0, R[0, 2])))
    if abs(R[0, 2]) < 1.0 - 1e-12:
        rx = math.atan2(-R[1, 2], R[2, 2])
        rz = math.atan2(-R[0, 1], R[0, 0])
    else:                                   # gimbal lock: put the whole X-Z rotation in rx
        rx, rz = math.atan2(R[2, 1], R[1, 1]), 0.0
    return [_signless(rx), _signless(ry), _signless(rz)]


def _signless(x: float) -> float:
    x = float(x)
    return x if x != 0.0 else 0.0


def _clean(v) -> list[float]:
    return [_signless(x) for x in v]


def _inertia6(I3) -> list[float]:
    return _clean([I3[0, 0], I3[1, 1], I3[2, 2], I3[0, 1], I3[0, 2], I3[1, 2]])


def parse_box(items) -> dict[str, tuple[float, float]]:
    """``{"coord": (lo, hi)}`` from ``["coord=lo:hi", ...]`` (rad), as the
    command's ``--box`` options give them.

    >>> parse_box(["r_elbow_flex=0:2.45"])
    {'r_elbow_flex': (0.0, 2.45)}
    """
    out = {}
    for item in items:
        name, sep, rng = str(item).partition("=")
        lo, sep2, hi = rng.partition(":")
        try:
            if not (sep and sep2 and name.strip()):
                raise ValueError
            lo_f, hi_f = float(lo), float(hi)
        except ValueError:
            raise OsimImportError(f"--box {item!r}: expected COORD=LO:HI (rad), e.g. "
                                  f"r_elbow_flex=0:2.45") from None
        if not (math.isfinite(lo_f) and math.isfinite(hi_f) and lo_f < hi_f):
            raise OsimImportError(f"--box {item!r}: need finite LO < HI (rad)")
        out[name.strip()] = (lo_f, hi_f)
    return out


def default_box(joints) -> dict[str, tuple[float, float]]:
    """The box the paths are fitted over where none is given (rad), per joint
    (format-2 dicts, as the importer builds them): the usable part of the
    coordinate's range, at most a turn (pi either side of ``q_rest``), widened
    by :data:`BOX_MARGIN` on both sides, so that it holds the default pose and
    a measured motion that strays a little past the range.

    >>> default_box([{"name": "r_elbow_flex", "q_rest": 0.0, "range": [0.0, 2.26892803]}])
    {'r_elbow_flex': (-0.025, 2.29392803)}
    >>> default_box([{"name": "free", "q_rest": 0.5, "range": [-99999.0, 99999.0]}])["free"]
    (-2.666592653589793, 3.666592653589793)
    """
    out = {}
    for j in joints:
        q0, (lo, hi) = float(j["q_rest"]), j["range"]
        lo, hi = max(float(lo), q0 - math.pi), min(float(hi), q0 + math.pi)
        out[j["name"]] = (min(lo, q0) - BOX_MARGIN, max(hi, q0) + BOX_MARGIN)
    return out


def glitch_summary(glitches) -> list[str]:
    """One line per muscle about the path jumps the import found
    (``provenance.glitches``): how many, and the worst one.

    >>> glitch_summary([{"muscle": "BIClong", "coordinate": "r_shoulder_elev", "between": [0.525, 0.55],
    ...                  "at": {"r_elbow_flex": 0.0}, "mismatch": 0.0021},
    ...                 {"muscle": "BIClong", "coordinate": "r_shoulder_elev", "between": [0.525, 0.55],
    ...                  "at": {"r_elbow_flex": 0.025}, "mismatch": 0.0034}])
    ["BIClong: OpenSim's path jumps 2 times over the box, by up to 3.4 mm (between
      r_shoulder_elev = 0.525 and 0.55 rad, r_elbow_flex = 0.025); the samples ..."]
    """
    by_muscle: dict[str, list] = {}
    for g in glitches:
        by_muscle.setdefault(g["muscle"], []).append(g)
    lines = []
    for muscle, gs in by_muscle.items():
        w = max(gs, key=lambda g: g["mismatch"])
        at = "".join(f", {k} = {v:.4g}" for k, v in w["at"].items())
        times = "once" if len(gs) == 1 else f"{len(gs)} times"
        lines.append(f"{muscle}: OpenSim's path jumps {times} over the box, by up to "
                     f"{w['mismatch'] * 1e3:.3g} mm (between {w['coordinate']} = {w['between'][0]:.4g} "
                     f"and {w['between'][1]:.4g} rad{at}); the samples on both sides of each jump are "
                     f"left out of the fit ([[provenance.glitches]] lists them)")
    return lines


# --------------------------------------------------------------------------- topology, skeleton

#: OpenSim joint types read, and the model-file type each becomes (CustomJoint: "custom",
#: or "revolute" when it is one LinearFunction(1, 0) rotation and constant zeros).
JOINT_TYPES = {"PinJoint": "revolute", "SliderJoint": "prismatic", "PlanarJoint": "planar",
               "UniversalJoint": "universal", "CustomJoint": "custom", "WeldJoint": "weld"}
_REFUSED_JOINTS = {"FreeJoint": "its speeds are not the coordinates' derivatives (a quaternion joint)",
                   "BallJoint": "a quaternion joint", "EllipsoidJoint": "not modelled",
                   "GimbalJoint": "not modelled", "ScapulothoracicJoint": "not modelled"}


def _joint_table(osim, j) -> dict:
    """The type-specific keys of a joint's ``[[joints]]`` table (``type``,
    ``axis`` / ``axes`` / ``transform``), or :class:`OsimImportError`."""
    from nmsim.skeleton.functions import function_to_dict
    from nmsim.skeleton.opensim_tree import _function

    cls, name = j.getConcreteClassName(), j.getAbsolutePathString()
    if cls in _REFUSED_JOINTS:
        raise OsimImportError(f"{name}: joint type {cls} is not supported ({_REFUSED_JOINTS[cls]})")
    if cls not in JOINT_TYPES:
        raise OsimImportError(f"{name}: joint type {cls} is not supported (supported: "
                              f"{', '.join(JOINT_TYPES)})")
    if cls == "PinJoint":
        return {"type": "revolute", "axis": [0.0, 0.0, 1.0]}
    if cls == "SliderJoint":
        return {"type": "prismatic", "axis": [1.0, 0.0, 0.0]}
    if cls == "UniversalJoint":
        return {"type": "universal", "axes": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]}
    if cls in ("PlanarJoint", "WeldJoint"):
        return {"type": JOINT_TYPES[cls]}
    names = [j.get_coordinates(i).getName() for i in range(j.numCoordinates())]
    st = osim.CustomJoint.safeDownCast(j).getSpatialTransform()
    transform = []
    for k in range(6):
        ta = st.getTransformAxis(k)
        cn = ta.getCoordinateNamesInArray()
        if cn.getSize() > 1:
            raise OsimImportError(f"{name}/{ta.getName()}: a transform axis of {cn.getSize()} coordinates "
                                  f"is not supported (one at most)")
        try:
            fd = _function(ta.get_function())
        except NotImplementedError as exc:
            raise OsimImportError(f"{name}/{ta.getName()}: function type {exc} is not supported") from None
        if not cn.getSize() and fd.kind != 0:
            raise OsimImportError(f"{name}/{ta.getName()}: a {fd.type_name} without a coordinate is not "
                                  f"supported (an axis that follows no coordinate must be a Constant)")
        axis = _vec(ta.getAxis())
        transform.append({"axis": _clean(axis / np.linalg.norm(axis)),
                          **({"coordinate": cn.get(0)} if cn.getSize() else {}),
                          "function": function_to_dict(fd)})
    moving = [t for t in transform if "coordinate" in t]
    still = all(t["function"] == {"type": "constant", "value": 0.0} for t in transform if "coordinate" not in t)
    if (len(names) == 1 and len(moving) == 1 and still and transform.index(moving[0]) < 3
            and moving[0]["function"] == {"type": "linear", "slope": 1.0, "intercept": 0.0}):
        return {"type": "revolute", "axis": moving[0]["axis"]}    # one plain rotation: nmsim's revolute joint
    return {"type": "custom", "transform": transform}


def _coordinate(osim, c) -> dict:
    """The coordinate table ``{name, q_rest, range}`` (rad or m) of an OpenSim coordinate."""
    name = c.getAbsolutePathString()
    if c.get_prescribed():
        raise OsimImportError(f"{name}: a prescribed coordinate is not supported")
    lo, hi, q0 = c.getRangeMin(), c.getRangeMax(), c.getDefaultValue()
    if not lo < hi:
        raise OsimImportError(f"{name}: range [{lo!r}, {hi!r}] must have lo < hi")
    if not lo <= q0 <= hi:
        raise OsimImportError(f"{name}: default value {q0!r} is outside its range [{lo!r}, {hi!r}]")
    return {"name": c.getName(), "q_rest": float(q0), "range": [float(lo), float(hi)]}


def _skeleton(osim, model):
    """Segments, joints (format-2 dicts), the body -> (segment, X_segment_body)
    map, each coordinate's OpenSim path, the couplers (dicts) and the locked
    coordinates ``{name: value}``."""
    from nmsim.skeleton.functions import function_to_dict
    from nmsim.skeleton.opensim_tree import couplers_from_opensim

    try:
        couplers = [{"dependent": c.dependent, "independent": c.independent,
                     "function": function_to_dict(c.function), "scale": float(c.scale)}
                    for c in couplers_from_opensim(model)]
    except (ValueError, NotImplementedError) as exc:
        raise OsimImportError(f"constraintset: {exc}") from None
    locked = {}
    where = {"ground": (GROUND, _IDENTITY)}        # body name -> (segment, X_segment_body)
    mass_parts: dict[str, list] = {}                # segment -> [(mass, com, I3)] in its frame
    segments, joints = {}, []
    coordinate_paths = {}                           # coordinate -> its OpenSim path, for .sto labels
    pending = list(model.getJointSet())
    while pending:
        progressed = False
        for j in list(pending):
            pf, cf = j.getParentFrame(), j.getChildFrame()
            pbody, cbody = pf.findBaseFrame().getName(), cf.findBaseFrame().getName()
            if pbody not in where:
                continue
            pending.remove(j)
            progressed = True
            pseg, X_seg_pbody = where[pbody]
            X_pseg_F = _compose(X_seg_pbody, _transform(pf.findTransformInBaseFrame()))
            X_body_M = _transform(cf.findTransformInBaseFrame())
            table = _joint_table(osim, j)
            if table["type"] == "weld":
                # the child body is rigidly fixed in the parent segment: X_seg_child = X_seg_F X_M_child
                where[cbody] = (pseg, _compose(X_pseg_F, _inverse(X_body_M)))
            else:
                if cbody in segments:
                    raise OsimImportError(f"{j.getAbsolutePathString()}: body {cbody!r} is the "
                                          f"child of two joints (a closed loop)")
                coords = []
                for k in range(j.numCoordinates()):
                    c = j.get_coordinates(k)
                    coords.append(_coordinate(osim, c))
                    coordinate_paths[c.getName()] = f"{j.getAbsolutePathString()}/{c.getName()}"
                    if c.get_locked():
                        locked[c.getName()] = float(c.getDefaultValue())
                where[cbody] = (cbody, _inverse(X_body_M))
                segments[cbody] = None
                d = {"name": j.getName(), "type": table["type"], "parent": pseg, "child": cbody,
                     "origin": _clean(X_pseg_F[1]), "orientation": euler_xyz(X_pseg_F[0])}
                d.update({k: v for k, v in table.items() if k != "type"})
                if table["type"] in ("revolute", "prismatic"):   # one coordinate: the joint takes its name
                    d.update(name=coords[0]["name"], q_rest=coords[0]["q_rest"], range=coords[0]["range"])
                else:
                    d["coordinates"] = coords
                if d["type"] == "revolute":
                    del d["type"]
                joints.append(d)
            seg, X = where[cbody]
            b = model.getBodySet().get(cbody)
            inert = b.getInertia()
            mom, prod = _vec(inert.getMoments()), _vec(inert.getProducts())
            I_B = np.array([[mom[0], prod[0], prod[1]], [prod[0], mom[1], prod[2]],
                            [prod[1], prod[2], mom[2]]])
            mass_parts.setdefault(seg, []).append(
                (b.getMass(), X[0] @ _vec(b.getMassCenter()) + X[1], X[0] @ I_B @ X[0].T))
        if not progressed:
            names = ", ".join(j.getAbsolutePathString() for j in pending)
            raise OsimImportError(f"{names}: not connected to the ground")
    for seg in segments:
        parts = mass_parts[seg]
        m = sum(p[0] for p in parts)
        if not m > 0.0:
            raise OsimImportError(f"/bodyset/{seg}: a body moved by a joint must have a mass > 0")
        com = sum(p[0] * p[1] for p in parts) / m
        I3 = np.zeros((3, 3))
        for mk, ck, Ik in parts:                    # parallel axes to the composite centre of mass
            d = ck - com
            I3 += Ik + mk * (d @ d * np.eye(3) - np.outer(d, d))
        segments[seg] = {"name": seg, "mass": float(m), "com": _clean(com), "inertia": _inertia6(I3)}
    return list(segments.values()), joints, where, coordinate_paths, couplers, locked


def _frames(where) -> list[dict]:
    """``[[frames]]``: each OpenSim body whose frame is not its segment's frame (a body
    welded to a segment, or a body frame offset from its joint's child frame), under
    the body's name, placed in its segment (the loads and actuators of OpenSim's files
    name bodies). A body welded to the ground (arm26's base) is not recorded: nothing
    applied to it moves the model."""
    out = []
    for body, (seg, (R, p)) in where.items():
        if seg == GROUND or (body == seg and np.allclose(R, np.eye(3), rtol=0, atol=1e-15)
                                and np.allclose(p, 0.0, rtol=0, atol=1e-15)):
            continue
        out.append({"name": body, "segment": seg, "origin": _clean(p), "orientation": euler_xyz(R)})
    return out


# --------------------------------------------------------------------------- muscles

#: Path points read (the lengths are OpenSim's own, sampled: the points' behaviour needs no model).
PATH_POINTS = ("PathPoint", "ConditionalPathPoint", "MovingPathPoint")


def _muscle_params(osim, mus, cls) -> dict:
    """The family parameters of an OpenSim muscle of class ``cls`` (a key of
    :data:`MUSCLE_CLASSES`), OpenSim's property names, defaults included:
    thelen2003's scalars; millard2012's scalars and its four curves' properties
    (``<curve class>_<property>``, :func:`nmsim.muscle.families.millard2012.curve_key`),
    an optional curve property left empty in OpenSim (fitted by it) left out."""
    def value(obj, name):
        prop = obj.getPropertyByName(name)
        return float(osim.PropertyHelper.getValueDouble(prop)) if prop.size() > 0 else None

    family = FAMILIES[MUSCLE_CLASSES[cls]]
    if cls == THELEN_CLASS:
        return {k: value(mus, k) for k in family.parameters}
    mus = osim.Millard2012EquilibriumMuscle.safeDownCast(mus)
    out = {k: value(mus, k) for k in family.parameters
           if k.split("_")[0] not in _millard.CURVES and k not in _millard.FLAGS}
    out["ignore_tendon_compliance"] = float(mus.get_ignore_tendon_compliance())
    out["ignore_activation_dynamics"] = float(mus.get_ignore_activation_dynamics())
    for kind in _millard.CURVES:
        curve = getattr(mus, f"get{kind}")()
        for prop in CURVE_DEFAULTS[kind]:
            v = value(curve, prop)
            if v is not None:
                out[_millard.curve_key(kind, prop)] = v
    return out


def _coordinate_elements(osim, model, follows, classes, what, dropped):
    """``(name, class, element downcast, coordinate)`` of each ForceSet entry of ``classes``
    (one-coordinate elements). One on a locked coordinate (or one coupled to a locked one:
    ``follows[c]`` is None) is dropped and recorded in ``dropped``: the lock takes any
    generalized force there, so dropping it changes no motion and no other force. A
    disabled one, or one on a coupled coordinate, is refused in one line (``what``:
    "force element", "actuator")."""
    a_what = ("an " if what[0] in "aeiou" else "a ") + what
    for f in model.getForceSet():
        name, cls = f.getAbsolutePathString(), f.getConcreteClassName()
        if cls not in classes or any(d["name"] == f.getName() for d in dropped):
            continue
        if not f.get_appliesForce():
            raise OsimImportError(f"{name}: appliesForce = false (a disabled {what}) is not supported")
        e = getattr(osim, cls).safeDownCast(f)
        coord = e.get_coordinate()
        if coord in follows and follows[coord] is None:
            dropped.append({"name": f.getName(), "osim_class": cls,
                            "reason": f"acts on the locked coordinate {coord!r}, which takes no generalized force"})
            continue
        if coord in follows:
            raise OsimImportError(f"{name}: its coordinate {coord!r} is coupled or locked ({a_what} acts on an "
                                  f"independent coordinate in nmsim)")
        yield f.getName(), cls, e, coord


def _force_elements(osim, model, follows, dropped) -> list[dict]:
    """The ``[[forces]]`` tables (SI; :mod:`nmsim.skeleton.forces`) of the model's
    CoordinateLimitForces and SpringGeneralizedForces. OpenSim gives a rotational
    coordinate's limits, transition and stiffnesses per degree; they are converted."""
    out = []
    for name, cls, e, coord in _coordinate_elements(osim, model, follows, FORCE_CLASSES, "force element", dropped):
        rotational = model.getCoordinateSet().get(coord).getMotionType() == osim.Coordinate.Rotational
        w = math.pi / 180.0 if rotational else 1.0     # OpenSim's degrees -> rad
        if cls == "CoordinateLimitForce":
            params = {"upper_stiffness": e.getUpperStiffness() / w, "upper_limit": e.getUpperLimit() * w,
                      "lower_stiffness": e.getLowerStiffness() / w, "lower_limit": e.getLowerLimit() * w,
                      "damping": e.getDamping() / w, "transition": e.getTransition() * w}
            kind = "coordinate_limit"
        else:   # SpringGeneralizedForce: SI already
            params = {"stiffness": e.getStiffness(), "rest_value": e.getRestLength(), "viscosity": e.getViscosity()}
            kind = "spring"
        out.append({"name": name, "type": kind, "coordinate": coord, **{k: float(v) for k, v in params.items()}})
    return out


def _pathed(osim, model, cls, drop):
    """``(name, element)`` of each force of class ``cls`` (PathSpring, PathActuator) not in
    ``drop``, downcast; one line refusing one that applies no force or has no GeometryPath."""
    for f in model.getForceSet():
        if f.getConcreteClassName() != cls or f.getName() in drop:
            continue
        e, name = getattr(osim, cls).safeDownCast(f), f.getAbsolutePathString()
        if not e.get_appliesForce():
            raise OsimImportError(f"{name}: appliesForce = false (a disabled {cls}) is not supported")
        if e.getPath().getConcreteClassName() != "GeometryPath":
            raise OsimImportError(f"{name}: path class {e.getPath().getConcreteClassName()} is not supported "
                                  f"(only GeometryPath)")
        yield name, e


def _path_forces(osim, model, drop=()) -> list[dict]:
    """The ``[[forces]]`` tables (SI) of the model's PathSprings, without their paths
    (fitted with the muscles'): stiffness N/m, resting length m, dissipation s/m, as
    OpenSim gives them."""
    return [{"name": e.getName(), "type": "path_spring", "stiffness": float(e.getStiffness()),
             "resting_length": float(e.getRestingLength()), "dissipation": float(e.getDissipation())}
            for _, e in _pathed(osim, model, "PathSpring", drop)]


def _path_actuators(osim, model, drop=()) -> list[dict]:
    """The ``[[actuators]]`` tables of the model's PathActuators, without their paths (fitted
    with the muscles'): optimal force N per unit control and control bounds."""
    out = []
    for name, a in _pathed(osim, model, "PathActuator", drop):
        lo, hi = float(a.getMinControl()), float(a.getMaxControl())
        if not lo < hi:
            raise OsimImportError(f"{name}: control bounds [{lo!r}, {hi!r}] must have min < max")
        out.append({"name": a.getName(), "type": "path", "optimal_force": float(a.getOptimalForce()),
                    "min_control": lo, "max_control": hi})
    return out


def _actuators(osim, model, follows, dropped) -> list[dict]:
    """The ``[[actuators]]`` tables of the model's CoordinateActuators: optimal force (N m
    or N per unit control) and control bounds (OpenSim's defaults: unbounded)."""
    out = []
    for name, _, a, coord in _coordinate_elements(osim, model, follows, ACTUATOR_CLASSES, "actuator", dropped):
        lo, hi = float(a.getMinControl()), float(a.getMaxControl())
        if not lo < hi:
            raise OsimImportError(f"/forceset/{name}: control bounds [{lo!r}, {hi!r}] must have min < max")
        out.append({"name": name, "type": "coordinate", "coordinate": coord,
                    "optimal_force": float(a.getOptimalForce()), "min_control": lo, "max_control": hi})
    return out


def _requested_drops(model, names) -> list[dict]:
    """The ``[[provenance.dropped]]`` entries of the ForceSet entries named in ``names``
    (``--drop-force``); a name the ForceSet does not have is refused."""
    fs = model.getForceSet()
    have = [fs.get(k).getName() for k in range(fs.getSize())]
    out = []
    for n in names:
        if n not in have:
            raise OsimImportError(f"--drop-force {n}: the model has no force named {n!r}"
                                  + "".join(f" (did you mean {c!r}?)" for c in difflib.get_close_matches(n, have, 1)))
        cls = fs.get(n).getConcreteClassName()
        why = "a contact force (nmsim has no contact)" if cls in CONTACT_CLASSES else "a force"
        out.append({"name": n, "osim_class": cls, "reason": f"is {why}, left out on request (--drop-force)"})
    return out


def _muscles(osim, model, where, joints, follows, drop=()):
    """The family (:data:`MUSCLE_CLASSES`), parameters and crossed independent coordinates of each muscle."""
    parent = {j["child"]: j for j in joints}
    out = []
    for f in model.getForceSet():
        name, cls = f.getAbsolutePathString(), f.getConcreteClassName()
        if cls in FORCE_CLASSES or cls in ACTUATOR_CLASSES or cls in PATH_FORCE_CLASSES or f.getName() in drop:
            continue      # a passive element or an actuator (_force_elements, _actuators, _path_forces), or dropped
        if cls in CONTACT_CLASSES:
            raise OsimImportError(f"{name}: {cls} is a contact force, and nmsim has no contact; "
                                  f"--drop-force {f.getName()} imports the model without it")
        if cls not in MUSCLE_CLASSES:
            raise OsimImportError(f"{name}: force class {cls} is not supported (only "
                                  + ", ".join(f"{c} (family {fam!r})" for c, fam in MUSCLE_CLASSES.items())
                                  + ", " + ", ".join(FORCE_CLASSES + PATH_FORCE_CLASSES + ACTUATOR_CLASSES) + ")")
        family = MUSCLE_CLASSES[cls]
        mus = osim.Muscle.safeDownCast(f)
        for flag in ("ignore_tendon_compliance", "ignore_activation_dynamics"):
            if mus.getPropertyByName(flag).toString() == "true" and family != MILLARD_FAMILY:
                raise OsimImportError(f"{name}: {flag} = true is not supported for family {family!r} "
                                      + ("(a compliant tendon in nmsim; millard2012 has a rigid one)"
                                         if flag == "ignore_tendon_compliance" else
                                         "(OpenSim 4.6's Thelen2003Muscle refuses it at initSystem, before "
                                         "this check; millard2012 honours it)"))
        if not mus.get_appliesForce():
            raise OsimImportError(f"{name}: appliesForce = false (a disabled muscle) is not supported")
        path = mus.getPath()
        if path.getConcreteClassName() != "GeometryPath":
            raise OsimImportError(f"{name}: path class {path.getConcreteClassName()} is not "
                                  f"supported (only GeometryPath)")
        pps = osim.GeometryPath.safeDownCast(path).getPathPointSet()
        segs, extra = [], set()
        for k in range(pps.getSize()):
            pp = pps.get(k)
            kind = pp.getConcreteClassName()
            if kind not in PATH_POINTS:
                raise OsimImportError(f"{pp.getAbsolutePathString()}: a {kind} is not supported "
                                      f"(only {', '.join(PATH_POINTS)})")
            segs.append(where[pp.getParentFrame().findBaseFrame().getName()][0])
            if kind == "ConditionalPathPoint":   # its condition's coordinate moves it in and out
                extra.add(osim.ConditionalPathPoint.safeDownCast(pp).getCoordinate().getName())
            elif kind == "MovingPathPoint":      # its location is a function of coordinates
                mp = osim.MovingPathPoint.safeDownCast(pp)
                for get in (mp.getXCoordinate, mp.getYCoordinate, mp.getZCoordinate):
                    try:
                        extra.add(get().getName())
                    except RuntimeError:          # that axis has no coordinate
                        pass
        params = _muscle_params(osim, mus, cls)
        try:   # the family's own checks (millard2012: OpenSim's curve checks), one line naming the muscle
            FAMILIES[family].packed_row(params, mus.getName())
        except ModelFileError as exc:
            raise OsimImportError(f"{name}: {exc}") from None
        crosses = _crossed(segs, parent, follows)
        for c in extra:                           # a dependent coordinate counts as its independent one
            c = follows.get(c, c)
            if c is not None and c not in crosses:
                crosses.append(c)
        order = [c for j in joints for c in _joint_coordinates(j)]
        out.append({"name": mus.getName(), "family": family, "params": params,
                    "crosses": sorted(crosses, key=order.index)})
    return out


def _joint_coordinates(j: dict) -> list[str]:
    """The coordinate names of a ``[[joints]]`` dict."""
    return [c["name"] for c in j["coordinates"]] if "coordinates" in j else [j["name"]]


def _crossed(segs, parent, follows) -> list[str]:
    """Independent coordinates between the segments: those of the joints of the
    smallest subtree that spans them, without its root, in the tree's order; a
    coupled coordinate counts as its independent one (``follows``: dependent ->
    independent, locked -> None), a locked one not at all."""
    def chain(s):
        out = []
        while s != GROUND:
            out.append(parent[s]["name"])
            s = parent[s]["parent"]
        return out
    chains = [chain(s) for s in segs]
    common = set.intersection(*(set(c) for c in chains)) if chains else set()
    crossed = set().union(*(set(c) for c in chains)) - common
    names = {follows.get(c, c) for j in parent.values() if j["name"] in crossed for c in _joint_coordinates(j)}
    order = [c for j in parent.values() for c in _joint_coordinates(j)]
    return [c for c in order if c in names]


# --------------------------------------------------------------------------- sampling

def _grid(box, coords):
    n_max = max(3, int(MAX_POINTS ** (1.0 / max(len(coords), 1))))
    axes = []
    for c in coords:
        lo, hi = box[c]
        n = min(n_max, max(3, int(math.ceil((hi - lo) / GRID_STEP - 1e-9)) + 1))
        axes.append(np.linspace(lo, hi, n))
    return axes


def _sample(osim, model, state, group, coords, axes, couplers=()):
    """L (shape grid, n_muscles) and R (grid, n_coords, n_muscles) over the grid
    of the independent coordinates ``coords``; the others at their defaults, and
    each coupled coordinate at its coupler's value (``couplers``: dicts)."""
    from nmsim.skeleton.functions import evaluate, function_from_dict

    cs = model.getCoordinateSet()
    for k in range(cs.getSize()):
        cs.get(k).setValue(state, cs.get(k).getDefaultValue(), False)
    follow = [(cs.get(c["dependent"]), cs.get(c["independent"]), function_from_dict(c["function"]), c["scale"])
              for c in couplers]
    cobj = [cs.get(c) for c in coords]
    mobj = [model.getMuscles().get(m) for m in group]
    shape = tuple(len(a) for a in axes)
    L = np.empty(shape + (len(group),))
    R = np.empty(shape + (len(coords), len(group)))
    for idx in itertools.product(*(range(n) for n in shape)):
        for c, a, i in zip(cobj, axes, idx):
            c.setValue(state, float(a[i]), False)
        for dep, ind, f, scale in follow:
            dep.setValue(state, scale * float(evaluate(f, ind.getValue(state))), False)
        model.realizePosition(state)
        for k, mu in enumerate(mobj):
            L[idx + (k,)] = mu.getLength(state)
            for j, c in enumerate(cobj):
                R[idx + (j, k)] = mu.computeMomentArm(state, c)
    return L, R


def _glitches(L, R, axes, coords, muscle, tol):
    """Points to drop (grid-shaped bool) and the list of jumps of one muscle."""
    bad = np.zeros(L.shape, dtype=bool)
    found = []
    for j, a in enumerate(axes):
        dq = np.diff(a)
        shp = [1] * L.ndim
        shp[j] = -1
        miss = np.diff(L, axis=j) + 0.5 * (np.take(R[..., j], range(1, len(a)), axis=j)
                                           + np.take(R[..., j], range(len(a) - 1), axis=j)) * dq.reshape(shp)
        hit = np.abs(miss) > tol
        if not hit.any():
            continue
        lo_sl = [slice(None)] * L.ndim
        hi_sl = [slice(None)] * L.ndim
        lo_sl[j], hi_sl[j] = slice(0, -1), slice(1, None)
        bad[tuple(lo_sl)] |= hit
        bad[tuple(hi_sl)] |= hit
        for idx in zip(*np.nonzero(hit)):
            found.append({"muscle": muscle, "coordinate": coords[j],
                          "between": [float(a[idx[j]]), float(a[idx[j] + 1])],
                          "at": {coords[k]: float(axes[k][i]) for k, i in enumerate(idx) if k != j},
                          "mismatch": float(abs(miss[idx]))})
    return bad, found


# --------------------------------------------------------------------------- fitting

# --------------------------------------------------------------------------- the import

def import_osim(source, *, box=None, degree=None, glitch_tol=GLITCH_TOL, name=None,
                moment_arm_weight=MOMENT_ARM_WEIGHT, max_degree=MAX_DEGREE, log=None, sampler="sobol",
                drop_forces=(), motion=None) -> dict:
    """The format-2 dict of the OpenSim model file ``source`` (module docstring).

    ``box``: ``{coordinate: (lo, hi)}`` (rad) where the paths are sampled and
    fitted (default, per coordinate not given: :func:`default_box`); ``degree``: the total degree of
    every path polynomial (default: chosen per muscle by held-out error, up to
    ``max_degree``); ``glitch_tol`` (m): the glitch threshold;
    ``moment_arm_weight`` (rad): the weight of moment-arm rows; ``name``: the
    model's name (default: OpenSim's); ``log``: a callable taking one line of
    progress; ``sampler``: ``"sobol"`` (default: :func:`nmsim.io.path_fit.fit_muscle_paths`,
    the crossed coordinates found through the tree and checked numerically, a
    space-filling design over the box, its default :func:`nmsim.io.path_fit.default_box`,
    60 % of each range, errors measured on held-out points) or ``"grid"`` (the
    regular grid of :data:`GRID_STEP` over :func:`default_box`, errors on the
    samples; the built-in arm26 was made so); ``drop_forces``: names of ForceSet
    entries to leave out (a contact force, which is refused otherwise: the model then
    moves without it), each recorded in ``[[provenance.dropped]]`` and warned about by
    every load; ``motion``: a motion file (``.mot``/``.sto``/CSV) whose span, plus 10
    degrees or 1 cm and within the ranges (:func:`nmsim.io.path_fit.box_from_motion`, as
    OpenSim 4.5's PolynomialPathFitter), is the box of every crossed coordinate that
    ``box`` does not give (sobol sampler only). Raises :class:`OsimImportError` (one line,
    naming the component) or :class:`OpenSimMissingError`.
    """
    if sampler not in ("sobol", "grid"):
        raise OsimImportError(f"sampler must be 'sobol' or 'grid', got {sampler!r}")
    if motion is not None and sampler != "sobol":
        raise OsimImportError("a motion's box (--motion) needs the sobol sampler")
    osim = _opensim()
    src = Path(source)
    try:
        raw = src.read_bytes()
    except OSError as exc:
        raise OsimImportError(f"{os.fspath(source)}: cannot read: {exc.strerror or exc}") from None
    if degree is not None and not (isinstance(degree, int) and 1 <= degree <= 10):
        raise OsimImportError(f"degree must be an integer 1-10, got {degree!r}")
    if not 1 <= max_degree <= 10:
        raise OsimImportError(f"max_degree must be 1-10, got {max_degree!r}")
    log = log or (lambda line: None)
    t0 = time.perf_counter()
    level = osim.Logger.getLevelString()
    osim.Logger.setLevelString("error")
    try:
        try:
            model = osim.Model(os.fspath(src))
            state = model.initSystem()
        except RuntimeError as exc:
            raise OsimImportError(f"{os.fspath(source)}: OpenSim cannot load it: "
                                  f"{' '.join(str(exc).split())[:300]}") from None
        segments, joints, where, coordinate_paths, couplers, locked = _skeleton(osim, model)
        follows = {c: None for c in locked}
        for c in couplers:
            follows[c["dependent"]] = None if c["independent"] in locked else c["independent"]
        coords = [c for j in joints for c in (j["coordinates"] if "coordinates" in j else [j])]
        independent = [{"name": c["name"], "q_rest": c["q_rest"], "range": c["range"]}
                       for c in coords if c["name"] not in follows]
        dropped = _requested_drops(model, drop_forces)
        muscles = _muscles(osim, model, where, joints, follows, drop_forces)
        forces = _force_elements(osim, model, follows, dropped)
        springs = _path_forces(osim, model, drop_forces)
        path_acts = _path_actuators(osim, model, drop_forces)
        pathed = springs + path_acts           # fitted with the muscles' paths, after them
        if pathed and sampler != "sobol":
            raise OsimImportError(f"/forceset/{pathed[0]['name']}: a path force's or path actuator's path is "
                                  f"fitted by the sobol sampler only (sampler={sampler!r})")
        actuators = _actuators(osim, model, follows, dropped)
        for d in dropped:
            log(f"dropped /forceset/{d['name']} ({d['osim_class']}): it {d['reason']}")
        frames = _frames(where)
        jnames = [c["name"] for c in independent]
        fit_box = default_box(independent)
        for c, rng in (box or {}).items():
            if c not in fit_box:
                raise OsimImportError(f"box: no coordinate named {c!r} (coordinates: "
                                      f"{', '.join(jnames)})")
            fit_box[c] = (float(rng[0]), float(rng[1]))
        g = _vec(model.getGravity())
        out_muscles, glitches, fits, used = [], [], [], set()
        paths = {}
        for m in muscles:
            if not m["crosses"]:
                raise OsimImportError(f"/forceset/{m['name']}: its path crosses no joint")
        if sampler == "sobol" and (muscles or pathed):   # no paths (the pendulums): nothing to fit below
            from nmsim.io.path_fit import PathFitError, crossed_coordinates, fit_muscle_paths

            def progress(done, total, message):
                if done == total:
                    log(message)
            t1 = time.perf_counter()
            try:
                crossed = {c for m in muscles for c in m["crosses"]}   # a box over no path is not used
                for f in pathed:
                    crossed.update(crossed_coordinates(model, state, f["name"], check=False))
                use_box = {c: v for c, v in (box or {}).items() if c in crossed}
                if motion is not None:
                    from nmsim.io import path_fit as pf

                    kinds = pf.coordinate_kinds(model)
                    rest = sorted(c for c in crossed if c not in use_box)
                    ranges = pf.default_box(model, rest, fraction=1.0, margin=0.0, margin_m=0.0)
                    use_box = {**pf.box_from_motion(motion, {c: kinds[c] for c in rest}, within=ranges), **use_box}
                    log(f"box from the motion {Path(motion).name}: " + ", ".join(
                        f"{c} [{use_box[c][0]:.4g}, {use_box[c][1]:.4g}]" for c in sorted(use_box)))
                pfits, samples = fit_muscle_paths(model, [m["name"] for m in muscles + pathed], box=use_box,
                                                  degree=degree, max_degree=max_degree, state=state,
                                                  glitch_tol=glitch_tol, progress=progress)
            except PathFitError as exc:
                raise OsimImportError(str(exc)) from None
            for i, (f, smp) in enumerate(zip(pfits, samples)):
                paths[i] = f.as_dict()
                used.update(f.coordinates)
                fit_box.update({c: tuple(map(float, smp.box[c])) for c in f.coordinates})
                glitches += [{k: g[k] for k in ("muscle", "coordinate", "between", "at", "mismatch")}
                             for g in smp.glitches]
                st = f.stats
                fits.append({"muscle": f.muscle, "degree": int(f.degree), "samples": int(st["samples"]),
                             "dropped": int(st["dropped"]), "lmt_max": st["lmt_max"], "lmt_rms": st["lmt_rms"],
                             "r_max": dict(st["r_max"]), "r_rms": dict(st["r_rms"])})
                log(f"  {f.muscle}: degree {f.degree} over {', '.join(f.coordinates)}, held-out lmt RMS "
                    f"{st['lmt_rms'] * 1e3:.3f} mm, R RMS "
                    + ", ".join(f"{cn} {v * 1e3:.3f} mm" for cn, v in st["r_rms"].items()))
            log(f"sampled and fitted {len(pfits)} paths in {time.perf_counter() - t1:.1f} s")
        else:
            groups: dict[tuple, list[int]] = {}
            for i, m in enumerate(muscles):
                if not m["crosses"]:
                    raise OsimImportError(f"/forceset/{m['name']}: its path crosses no joint")
                groups.setdefault(tuple(m["crosses"]), []).append(i)
            for coords, idx in groups.items():
                axes = _grid(fit_box, coords)
                t1 = time.perf_counter()
                L, R = _sample(osim, model, state, [muscles[i]["name"] for i in idx], list(coords), axes, couplers)
                log(f"sampled {', '.join(muscles[i]['name'] for i in idx)} over "
                    f"{' x '.join(f'{c} [{fit_box[c][0]:g}, {fit_box[c][1]:g}] ({len(a)})' for c, a in zip(coords, axes))}"
                    f" in {time.perf_counter() - t1:.1f} s")
                used.update(coords)
                grids = np.meshgrid(*axes, indexing="ij")
                Q = np.stack([gq.ravel() for gq in grids], axis=1)
                checker = (sum(np.meshgrid(*(np.arange(len(a)) for a in axes), indexing="ij")).ravel() % 2) == 1
                for k, i in enumerate(idx):
                    mname = muscles[i]["name"]
                    bad, found = _glitches(L[..., k], R[..., k], axes, list(coords), mname, glitch_tol)
                    glitches += found
                    keep = ~bad.ravel()
                    q, lmt = Q[keep], L[..., k].ravel()[keep]
                    r = R[..., k].reshape(-1, len(coords))[keep]
                    [(E, c, d, _)] = _fit(q, lmt, r, checker[keep], degree, moment_arm_weight, max_degree)
                    el, er = _errors(q, lmt, r, E, c)
                    paths[i] = {"type": "polynomial", "coordinates": list(coords),
                                "exponents": E.tolist(), "coefficients": [float(x) for x in c]}
                    fits.append({"muscle": mname, "degree": int(d), "samples": int(keep.sum()),
                                 "dropped": int((~keep).sum()),
                                 "lmt_max": float(np.max(np.abs(el))),
                                 "lmt_rms": float(np.sqrt(np.mean(el ** 2))),
                                 "r_max": {cn: float(np.max(np.abs(er[:, j]))) for j, cn in enumerate(coords)},
                                 "r_rms": {cn: float(np.sqrt(np.mean(er[:, j] ** 2)))
                                           for j, cn in enumerate(coords)}})
                    log(f"  {mname}: degree {d}, lmt max {fits[-1]['lmt_max'] * 1e3:.3f} mm, r max "
                        + ", ".join(f"{cn} {v * 1e3:.3f} mm" for cn, v in fits[-1]["r_max"].items())
                        + (f", {(~keep).sum()} glitch samples dropped" if (~keep).any() else ""))
        for i, m in enumerate(muscles):
            out_muscles.append({"name": m["name"], "family": m["family"], **m["params"],
                                "path": paths[i]})
        forces += [{**f, "path": paths[len(muscles) + k]} for k, f in enumerate(springs)]
        actuators += [{**a, "path": paths[len(muscles) + len(springs) + k]} for k, a in enumerate(path_acts)]
        order = {m["name"]: k for k, m in enumerate(muscles + pathed)}
        fits.sort(key=lambda f: order[f["muscle"]])
        provenance = {
            "source": src.name,
            "source_sha256": hashlib.sha256(raw).hexdigest(),
            "opensim_version": str(osim.GetVersionAndDate()),
            "importer": "nmsim.io.osim_import",
            "sampler": sampler,
            **({"grid_step": GRID_STEP} if sampler == "grid" else {}),
            "glitch_tol": float(glitch_tol),
            "moment_arm_weight": float(moment_arm_weight),
            "degree_rule": "fixed" if degree is not None else "held-out",
            "max_degree": int(degree if degree is not None else max_degree),
            "coordinate_paths": coordinate_paths,
            "glitches": glitches,
            "fits": fits,
            **({"dropped": dropped} if dropped else {}),
            **({"motion": Path(motion).name} if motion is not None else {}),
        }
        log(f"import took {time.perf_counter() - t0:.1f} s")
        return {
            "format": 2,
            "name": name or model.getName(),
            "gravity": _clean(g),
            "path_box": {c: [float(fit_box[c][0]), float(fit_box[c][1])] for c in jnames if c in used},
            "provenance": provenance,
            "segments": segments,
            "joints": joints,
            **({"couplers": couplers} if couplers else {}),
            **({"locked": locked} if locked else {}),
            **({"forces": forces} if forces else {}),
            **({"actuators": actuators} if actuators else {}),
            **({"frames": frames} if frames else {}),
            "muscles": out_muscles,
        }
    finally:
        osim.Logger.setLevelString(level)
