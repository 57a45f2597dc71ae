"""Loading model files: TOML text -> validated schema -> immutable :class:`Model`.

Two file formats are read (``docs/models.md`` is the reference):

- **format 2** (``format = 2``): a tree of revolute joints in 3-D, muscles of
  any registered family with constant or polynomial paths
  (:mod:`nmsim.models.schema`);
- **format 1** (no ``format`` key, or ``format = 1``): the planar two-link files
  of version 0.1, such as ``builtin/rengifo2010.toml``, validated by the
  format-1 rules (:data:`~nmsim.models.schema.ModelSchema1`) and then
  converted to the format-2 structure:

  - gravity ``[0, -g, 0]``: the chain moves in the vertical x-y plane;
  - joint 1's parent is ``"ground"``, origin ``[0, 0, 0]``; joint k's parent is
    segment k-1, its origin at the end of that segment; joint k moves segment k;
    all orientations ``[0, 0, 0]``, all axes ``[0, 0, 1]``;
  - ``angle_reference = "hanging"``: each segment's long axis is -y in its own
    frame (``com = [0, -c, 0]``, next joint at ``[0, -l, 0]``), so q = 0 hangs
    straight down; ``"horizontal"``: +x (``com = [c, 0, 0]``, next joint at
    ``[l, 0, 0]``). The last segment's ``length`` places nothing and is dropped;
  - ``inertia = [I, I, I, 0, 0, 0]``: only Izz enters planar motion, and an
    isotropic body satisfies the triangle inequality;
  - each joint's ``range`` is ``[-pi, pi]``, widened to contain ``q_rest``
    (format 1 has no ranges);
  - each muscle is of family ``"rengifo2010"`` with a constant path:
    ``moment_arms = {joint: R[j][i]}`` over the joints where R of (14) is
    nonzero, and its ``lmt_rest``.

  The skeletal dynamics are then exactly the paper's (13): for ``"hanging"``,
  ``G1 = g (M1 c1 + M2 l1) sin q1 + g M2 c2 sin(q1 + q2)``, ``G2 = g M2 c2 sin(q1 + q2)``;
  cos for ``"horizontal"``. ``Model.file_format`` is 1 and
  ``Model.angle_reference`` keeps the file's value.

Every malformed input raises :class:`~nmsim.errors.ModelFileError` with a one-line
message ``"<file>: <field path>: <what is wrong>"``, e.g.
``"arm.toml: muscles[2](m3_elbow_flexor).fo: must be > 0, got -3.0"``. A model
that loads may still carry plausibility warnings (:mod:`nmsim.models.plausibility`)
in ``Model.warnings``.

>>> m = load_model("rengifo2010")
>>> m.n_joints, m.n_muscles, m.path, m.file_format
(2, 6, 'builtin:rengifo2010', 1)
>>> load_model("arm3").n_muscles
8
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import tomli_w
from pydantic import ValidationError

from nmsim.errors import ModelFileError
from nmsim.models.model import (GROUND, ConstantPath, Coordinate, Frame, Joint, Model, Muscle, PolynomialPath,
                                   Segment, TransformAxis, thaw)
from nmsim.models.plausibility import plausibility_warnings
from nmsim.models.schema import (FORMAT, ModelSchema1, ModelSchema2, _got, actuator_from_schema,
                                    format_validation_error, problem_message)
from nmsim.muscle.families import FAMILIES, MuscleFamily
from nmsim.skeleton.functions import constant, function_from_dict, function_to_dict, linear
from nmsim.skeleton.forces import FORCE_PARAMETERS, PATH_FORCE_PARAMETERS, GeneralizedForce, PathForce
from nmsim.skeleton.reduction import Coupler

__all__ = ["BUILTIN_MODELS", "builtin_text", "format1_to_format2", "load_model",
           "model_from_dict", "model_from_text", "model_to_dict", "model_to_toml"]

_BUILTIN_DIR = resources.files("nmsim.models").joinpath("builtin")

#: Names of the built-in model files (``nmsim/models/builtin/NAME.toml``).
BUILTIN_MODELS: tuple[str, ...] = tuple(sorted(
    entry.name[:-len(".toml")] for entry in _BUILTIN_DIR.iterdir()
    if entry.name.endswith(".toml") and entry.is_file()))

#: The family of every muscle of a converted format-1 file.
FORMAT1_FAMILY = "rengifo2010"
_FORMAT1_MUSCLE_KEYS = ("fo", "lo", "ls", "Kt", "tau_a", "tau_d")


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def builtin_text(name: str) -> str:
    """The TOML text of the built-in model ``name``.

    >>> builtin_text("rengifo2010").splitlines()[0][:24]
    '# The two-joint, six-mus'
    """
    if not isinstance(name, str) or name not in BUILTIN_MODELS:
        raise ModelFileError(f"{name!r}: no such built-in model "
                             f"(available: {', '.join(BUILTIN_MODELS)})")
    return _BUILTIN_DIR.joinpath(f"{name}.toml").read_text(encoding="utf-8")


#: The built-in models loaded so far, by name (see :func:`load_model`).
_BUILTIN_MODELS_LOADED: dict = {}


def load_model(source) -> Model:
    """A :class:`Model` from ``source``: a ``Model`` (returned as is), the name of
    a built-in model (see :data:`BUILTIN_MODELS`), or the path of a TOML file
    of format 1 or 2.

    An existing file takes precedence over a built-in of the same name.

    >>> load_model("rengifo2010").muscle_names[0]
    'm1_shoulder_flexor'
    """
    if isinstance(source, Model):
        return source
    if not isinstance(source, (str, os.PathLike)):
        raise TypeError(f"load_model(): source must be a Model, a built-in model name "
                        f"or a path (str or pathlib.Path), got {type(source).__name__}")
    path = Path(source)
    if isinstance(source, str) and source in BUILTIN_MODELS and not path.exists():
        # a Model is immutable, so one per built-in serves every call (and keeps its packed
        # form and caches: arm26's TOML alone takes ~5 ms to parse)
        if source not in _BUILTIN_MODELS_LOADED:
            _BUILTIN_MODELS_LOADED[source] = model_from_text(builtin_text(source), origin=f"builtin:{source}")
        return _BUILTIN_MODELS_LOADED[source]
    origin = os.fspath(source)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        hint = ""
        if isinstance(source, str) and os.sep not in source and not source.endswith(".toml"):
            hint = f" and not a built-in model (available: {', '.join(BUILTIN_MODELS)})"
        raise ModelFileError(f"{origin}: no such file{hint}") from None
    except IsADirectoryError:
        raise ModelFileError(f"{origin}: is a directory, not a model file") from None
    except OSError as exc:
        raise ModelFileError(f"{origin}: cannot read: {_one_line(exc.strerror or exc)}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ModelFileError(f"{origin}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at "
                             f"offset {exc.start})") from None
    return model_from_text(text, origin=origin)


def model_from_text(text: str, origin: str = "<string>") -> Model:
    """A :class:`Model` from the TOML text of a model file (format 1 or 2);
    ``origin`` names it in error messages and warnings and becomes
    ``Model.path``; ``Model.source`` is ``text``.

    >>> model_from_text(builtin_text("arm3"), origin="arm.toml").path
    'arm.toml'
    """
    if not isinstance(text, str):
        raise TypeError(f"model_from_text(): text must be a str, got {type(text).__name__}")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelFileError(f"{origin}: not valid TOML: {_one_line(exc)}") from None
    return _load(data, origin, source=text)


def model_from_dict(d: dict, origin: str = "<dict>") -> Model:
    """A :class:`Model` from the dict form of a model file of format 1 or 2 (as
    parsed from TOML, or from :func:`model_to_dict`); ``Model.source`` is
    regenerated as TOML (of the dict's format).

    >>> d = model_to_dict(load_model("arm3"))
    >>> d["muscles"][0]["fo"] = 1500.0
    >>> float(model_from_dict(d, origin="edited").fo[0])
    1500.0
    """
    if not isinstance(d, dict):
        raise TypeError(f"model_from_dict(): d must be a dict, got {type(d).__name__}")
    return _load(d, origin, source=None)


def format1_to_format2(d: dict, origin: str = "<dict>") -> dict:
    """The format-2 dict of the format-1 model file dict ``d`` (validated by the
    format-1 rules first; the mapping is in this module's docstring).

    >>> import tomllib
    >>> d2 = format1_to_format2(tomllib.loads(builtin_text("rengifo2010")))
    >>> d2["joints"][1]["origin"], d2["segments"][1]["com"]
    ([0.0, -0.32, 0.0], [0.0, -0.16, 0.0])
    """
    if not isinstance(d, dict):
        raise TypeError(f"format1_to_format2(): d must be a dict, got {type(d).__name__}")
    d = dict(d)
    if _read_format(d, origin) != 1:
        raise ModelFileError(f"{origin}: format: must be 1 for a conversion, got {d['format']!r}")
    d.pop("format", None)
    return _convert_format1(_validate1(d, origin))


def actuator_dict(a) -> dict:
    """The ``[[actuators]]`` table of an :class:`~nmsim.skeleton.forces.Actuator` (the keys its type uses)."""
    d = {"name": a.name, "type": a.type}
    if a.type == "coordinate":
        d["coordinate"] = a.coordinate
    d.update(optimal_force=float(a.optimal_force), min_control=float(a.min_control),
             max_control=float(a.max_control))
    if a.type in ("point", "torque"):
        d.update(body=a.body, direction=[float(x) for x in a.direction], force_is_global=bool(a.force_is_global))
    if a.type == "point":
        d.update(point=[float(x) for x in a.point], point_is_global=bool(a.point_is_global))
    if a.type == "torque":
        d["body_b"] = a.body_b
    if a.type == "path":
        d["path"] = path_dict(a.path)
    return d


def model_to_dict(model: Model) -> dict:
    """The format-2 dict form of ``model`` (plain Python floats, ints, strings,
    lists and dicts, ``"format": 2`` included), accepted back by
    :func:`model_from_dict`. Muscle parameters sit directly in each muscle's
    dict, next to ``name``, ``family`` and ``path``.

    >>> sorted(model_to_dict(load_model("rengifo2010")))
    ['format', 'gravity', 'joints', 'muscles', 'name', 'segments']
    """
    if not isinstance(model, Model):
        raise TypeError(f"model_to_dict(): model must be a Model, got {type(model).__name__}")

    def floats(a):
        return [float(x) for x in a]

    out = {
        "format": FORMAT,
        "name": model.name,
        "gravity": floats(model.gravity),
        "segments": [{"name": s.name, "mass": float(s.mass), "com": floats(s.com),
                      "inertia": floats(s.inertia)} for s in model.segments],
        "joints": [_joint_dict(j) for j in model.joints],
        "muscles": [{"name": m.name, "family": m.family,
                     **{k: float(v) for k, v in m.params.items()}, "path": path_dict(m.path)}
                    for m in model.muscles],
    }
    if model.couplers:
        out["couplers"] = [{"dependent": c.dependent, "independent": c.independent,
                            "function": function_to_dict(c.function), "scale": float(c.scale)}
                           for c in model.couplers]
    if model.locked:
        out["locked"] = {k: float(v) for k, v in model.locked.items()}
    if model.actuators:
        out["actuators"] = [actuator_dict(a) for a in model.actuators]
    if model.frames:
        out["frames"] = [{"name": f.name, "segment": f.segment, "origin": floats(f.origin),
                          "orientation": floats(f.orientation)} for f in model.frames]
    if model.forces or model.path_forces:
        out["forces"] = [force_dict(f) for f in model.forces + model.path_forces]
    box = {n: floats(b) for n, b in zip(model.coordinate_names, model.path_box) if np.all(np.isfinite(b))}
    if box:
        out["path_box"] = box
    if model.provenance is not None:
        out["provenance"] = thaw(model.provenance)
    return out


def path_dict(p) -> dict:
    """The ``[muscles.path]`` (or ``[forces.path]``) table of a path."""
    if p.type == "constant":
        return {"type": "constant", "moment_arms": {str(k): float(v) for k, v in p.moment_arms.items()},
                "lmt_rest": float(p.lmt_rest)}
    return {"type": "polynomial", "coordinates": [str(c) for c in p.coordinates],
            "exponents": [[int(e) for e in row] for row in p.exponents],
            "coefficients": [float(x) for x in p.coefficients]}


def force_dict(f) -> dict:
    """The ``[[forces]]`` table of a :class:`GeneralizedForce` or a :class:`PathForce`."""
    if hasattr(f, "path"):
        return {"name": f.name, "type": f.type, **{k: float(v) for k, v in f.params.items()}, "path": path_dict(f.path)}
    return {"name": f.name, "type": f.type, "coordinate": f.coordinate, **{k: float(v) for k, v in f.params.items()}}


def _joint_dict(j: Joint) -> dict:
    """The ``[[joints]]`` table of ``j``: keys its type takes, and no defaults (a
    revolute joint's table is the same as before joint types existed)."""
    def floats(a):
        return [float(x) for x in a]

    d = {"name": j.name}
    if j.type != "revolute":
        d["type"] = j.type
    d.update({"parent": j.parent, "child": j.child, "origin": floats(j.origin),
              "orientation": floats(j.orientation)})
    if np.any(j.child_origin != 0.0) or np.any(j.child_orientation != 0.0):
        d["child_origin"], d["child_orientation"] = floats(j.child_origin), floats(j.child_orientation)
    if j.type in ("revolute", "prismatic"):
        d.update({"axis": floats(j.axis), "q_rest": float(j.q_rest), "range": floats(j.range)})
        return d
    if j.type == "universal":
        d["axes"] = [floats(a) for a in j.axes]
    if j.type == "custom":
        d["transform"] = [{"axis": floats(a.axis), **({} if a.coordinate is None else {"coordinate": a.coordinate}),
                           "function": function_to_dict(a.function)} for a in j.axes]
    d["coordinates"] = [{"name": c.name, "q_rest": float(c.q_rest), "range": floats(c.range)}
                        for c in j.coordinates]
    return d


def model_to_toml(model: Model) -> str:
    """``model`` as the text of a TOML model file of format 2: one
    ``[[segments]]``, ``[[joints]]`` or ``[[muscles]]`` table per item, inline
    arrays, a ``[muscles.path]`` table per muscle. Numbers are written exactly
    (shortest round-trip repr), so ``model_from_text(model_to_toml(m))`` has
    every number of ``m``.

    >>> m = load_model("arm3")
    >>> model_to_toml(model_from_text(model_to_toml(m))) == model_to_toml(m)
    True
    """
    return _dict_to_toml(model_to_dict(model))


# --------------------------------------------------------------------------- loading

def _read_format(data: dict, origin: str) -> int:
    fmt = data.get("format", 1)
    if isinstance(fmt, int) and not isinstance(fmt, bool) and fmt in (1, FORMAT):
        return fmt
    raise ModelFileError(f"{origin}: format: must be 1 or {FORMAT} (the model-file format; "
                         f"a file without it is format 1), got {_got(fmt)}")


def _looks_like_format2(data: dict) -> bool:
    def items(kind):
        v = data.get(kind)
        return [x for x in v if isinstance(x, dict)] if isinstance(v, list) else []
    return (isinstance(data.get("gravity"), list)
            or any("parent" in j or "axis" in j for j in items("joints"))
            or any("path" in m or "family" in m for m in items("muscles")))


def _validate1(data: dict, origin: str):
    try:
        return ModelSchema1.model_validate(data)
    except ValidationError as exc:
        msg = f"{origin}: {format_validation_error(exc, data)}"
        if _looks_like_format2(data):
            msg += (" (the file has no 'format' key, so it was read as format 1; "
                    "write format = 2 at the top of a format-2 file)")
        raise ModelFileError(msg) from None


def _validate2(data: dict, origin: str) -> ModelSchema2:
    try:
        return ModelSchema2.model_validate(data)
    except ValidationError as exc:
        raise ModelFileError(f"{origin}: {format_validation_error(exc, data)}") from None


def _load(data: dict, origin: str, source: str | None) -> Model:
    if _read_format(data, origin) == 1:
        d1 = {k: v for k, v in data.items() if k != "format"}
        s1 = _validate1(d1, origin)
        d2 = _convert_format1(s1)
        if source is None:
            source = tomli_w.dumps(s1.model_dump())
        model = _build(_validate2(d2, origin), d2, source=source, origin=origin,
                       file_format=1, angle_reference=s1.angle_reference)
    else:
        s2 = _validate2(data, origin)
        model = _build(s2, data, source=source or "", origin=origin, file_format=FORMAT,
                       angle_reference="")
        if source is None:
            model = dataclasses.replace(model, source=model_to_toml(model))
    return dataclasses.replace(model, warnings=plausibility_warnings(model))


def _signless(x: float) -> float:
    """``x`` with a zero written as 0.0, never -0.0."""
    return float(x) if x != 0.0 else 0.0


def _convert_format1(s) -> dict:
    """The format-2 dict of a validated format-1 schema (module docstring)."""
    hanging = s.angle_reference == "hanging"

    def along(x: float) -> list[float]:
        return [0.0, _signless(-x), 0.0] if hanging else [_signless(x), 0.0, 0.0]

    segs, jnts = s.segments, s.joints
    joints = []
    for k, j in enumerate(jnts):
        lo, hi = min(-math.pi, j.q_rest), max(math.pi, j.q_rest)
        joints.append({
            "name": j.name, "parent": GROUND if k == 0 else segs[k - 1].name,
            "child": segs[k].name, "origin": [0.0, 0.0, 0.0] if k == 0 else along(segs[k - 1].length),
            "orientation": [0.0, 0.0, 0.0], "axis": [0.0, 0.0, 1.0],
            "q_rest": float(j.q_rest), "range": [float(lo), float(hi)]})
    muscles = []
    for i, m in enumerate(s.muscles):
        arms = {jnts[j].name: float(row[i]) for j, row in enumerate(s.moment_arms) if row[i] != 0.0}
        muscles.append({"name": m.name, "family": FORMAT1_FAMILY,
                        **{k: float(getattr(m, k)) for k in _FORMAT1_MUSCLE_KEYS},
                        "path": {"type": "constant", "moment_arms": arms,
                                 "lmt_rest": float(m.lmt_rest)}})
    return {
        "format": FORMAT,
        "name": s.name,
        "gravity": [0.0, _signless(-s.gravity), 0.0],
        "segments": [{"name": g.name, "mass": float(g.mass), "com": along(g.com),
                      "inertia": [float(g.inertia)] * 3 + [0.0, 0.0, 0.0]} for g in segs],
        "joints": joints,
        "muscles": muscles,
    }


def _build(s: ModelSchema2, data: dict, *, source: str, origin: str, file_format: int,
           angle_reference: str) -> Model:
    by_name = {g.name: g for g in s.segments}
    segments = [by_name[j.child] for j in s.joints]   # Model's contract: segments[i] is joints[i].child

    def path(p):
        if p.type == "constant":
            return ConstantPath(moment_arms=dict(p.moment_arms), lmt_rest=float(p.lmt_rest))
        n = len(p.coordinates)
        return PolynomialPath(coordinates=tuple(p.coordinates),
                              exponents=np.array(p.exponents, dtype=np.int64).reshape(len(p.exponents), n),
                              coefficients=np.array(p.coefficients, dtype=float))

    model = Model(
        name=s.name,
        gravity=s.gravity,
        segments=[Segment(name=g.name, mass=float(g.mass), com=g.com, inertia=g.inertia)
                  for g in segments],
        joints=[_joint(j, origin) for j in s.joints],
        couplers=[Coupler(c.dependent, c.independent, function_from_dict(c.function), float(c.scale))
                  for c in s.couplers],
        locked=dict(s.locked),
        forces=[GeneralizedForce(f.name, f.type, f.coordinate,
                                 {k: float(getattr(f, k)) for k in FORCE_PARAMETERS[f.type]})
                for f in s.forces if f.type in FORCE_PARAMETERS],
        path_forces=[PathForce(f.name, f.type, path(f.path),
                               {k: float(getattr(f, k)) for k in PATH_FORCE_PARAMETERS[f.type]})
                     for f in s.forces if f.type in PATH_FORCE_PARAMETERS],
        actuators=[actuator_from_schema(a, None if a.path is None else path(a.path)) for a in s.actuators],
        frames=[Frame(f.name, f.segment, f.origin, f.orientation) for f in s.frames],
        muscles=[Muscle(name=m.name, family=m.family,
                        params={k: float(getattr(m, k)) for k in FAMILIES[m.family].parameters
                                if getattr(m, k) is not None},     # an optional parameter left out
                        path=path(m.path)) for m in s.muscles],
        source=source,
        path=origin,
        file_format=file_format,
        angle_reference=angle_reference,
        path_box=_box(s),
        provenance=None if s.provenance is None else s.provenance.model_dump(exclude_none=True),
    )
    _check_rest_lengths(model, data, origin)
    _check_derived_rows(model, origin)
    return model


def _joint(j, origin: str) -> Joint:
    """The :class:`Joint` of a validated ``[[joints]]`` table."""
    common = dict(name=j.name, parent=j.parent, child=j.child, origin=j.origin, orientation=j.orientation,
                  type=j.type, child_origin=j.child_origin, child_orientation=j.child_orientation)
    if j.type in ("revolute", "prismatic"):
        return Joint(axis=j.axis, q_rest=float(j.q_rest), range=j.range, **common)
    coords = [Coordinate(c.name, float(c.q_rest), c.range) for c in j.coordinates]
    axes = ()
    if j.type == "universal":
        axes = tuple(j.axes)
    elif j.type == "custom":
        axes = tuple(TransformAxis(a.axis, a.coordinate,
                                   function_from_dict(a.function) if a.function is not None
                                   else linear(1.0, 0.0) if a.coordinate is not None else constant(0.0))
                     for a in j.transform)
    try:
        return Joint(coordinates=coords, axes=axes, **common)
    except ValueError as exc:   # the joint model's own checks (collinear axes...)
        raise ModelFileError(f"{origin}: joints({j.name}): {exc}") from None


def _box(s) -> list:
    """The path box rows of the independent coordinates (+-inf where none is given)."""
    dependent = set(s.locked) | {c.dependent for c in s.couplers}
    names = [n for j in s.joints for n in j.coordinate_names() if n not in dependent]
    return [s.path_box.get(n, [-math.inf, math.inf]) for n in names]


def _check_derived_rows(model: Model, origin: str) -> None:
    """A family that derives its kernel row from the parameters (millard2012's
    curves) checks them there, as OpenSim does: its one-line error, at load time."""
    for m in model.muscles:
        cls = FAMILIES[m.family]
        if cls.packed_row.__func__ is not MuscleFamily.packed_row.__func__:
            try:
                cls.packed_row(m.params, m.name)
            except ModelFileError as exc:
                raise ModelFileError(f"{origin}: {exc}") from None


def _check_rest_lengths(model: Model, data: dict, origin: str) -> None:
    """A polynomial path must give a positive, finite length at q_rest (a
    constant path's ``lmt_rest > 0`` is a field rule)."""
    poly = [i for i, m in enumerate(model.muscles) if m.path.type == "polynomial"]
    if not poly:
        return
    with np.errstate(all="ignore"):
        lmt = model.musculotendon_lengths(np.array(model.q_rest))
    for i in poly:
        if not (math.isfinite(lmt[i]) and lmt[i] > 0.0):
            raise ModelFileError(f"{origin}: " + problem_message(
                ("muscles", i, "path"), f"the musculotendon length at q_rest must be > 0 m, "
                                        f"got {float(lmt[i])!r} (check the coefficients)", data))


# --------------------------------------------------------------------------- TOML writer

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f",
            "\r": "\\r"}


def _string(s: str) -> str:
    """A TOML basic string (control characters and DEL escaped)."""
    out = []
    for ch in s:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _key(k: str) -> str:
    return k if _BARE_KEY.fullmatch(k) else _string(k)


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)      # shortest repr that round-trips; 'inf'/'nan' are TOML too
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        if not v:
            return "{}"
        return "{ " + ", ".join(f"{_key(str(k))} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


#: Arrays whose inline form would make a line longer than this are written one item a line.
_LINE = 88


def _table(d: dict) -> list[str]:
    lines = []
    for k, v in d.items():
        if isinstance(v, list) and len(v) > 1 and len(f"{_key(k)} = {_value(v)}") > _LINE:
            lines.append(f"{_key(k)} = [")
            lines += [f"    {_value(x)}," for x in v]
            lines.append("]")
        else:
            lines.append(f"{_key(k)} = {_value(v)}")
    return lines


def _dict_to_toml(d: dict) -> str:
    lines = [f"# Model {d['name']!r}: a model file of format {FORMAT} (docs/models.md), "
             f"written by nmsim.", "# SI units: kg, m, kg m^2, N, s, rad.",
             *_table({k: d[k] for k in ("format", "name", "gravity")})]
    if not d["muscles"]:                        # a top-level key: before the first table
        lines += ["# no muscles: the actuators drive the model", "muscles = []"]
    if d.get("path_box"):
        lines += ["", "# rad or m: where the paths are valid (the box they were fitted over)",
                  "[path_box]", *_table(d["path_box"])]
    if d.get("provenance"):
        prov = d["provenance"]
        lines += ["", "[provenance]", *_table({k: v for k, v in prov.items()
                                               if k not in ("glitches", "fits", "dropped")})]
        for kind in ("glitches", "fits", "dropped"):
            for item in prov.get(kind, ()):
                lines += ["", f"[[provenance.{kind}]]", *_table(item)]
    for kind in ("segments", "joints", "frames", "couplers", "forces", "actuators"):
        for item in d.get(kind, ()):
            lines += ["", f"[[{kind}]]", *_table({k: v for k, v in item.items() if k != "path"})]
            if "path" in item:                  # a path force's path: its own table, as a muscle's
                lines += ["", f"[{kind}.path]", *_table(item["path"])]
    if d.get("locked"):
        lines += ["", "# rad or m: coordinates held at these values", "[locked]", *_table(d["locked"])]
    for m in d["muscles"]:
        lines += ["", "[[muscles]]", *_table({k: v for k, v in m.items() if k != "path"}),
                  "", "[muscles.path]", *_table(m["path"])]
    return "\n".join(lines) + "\n"
