"""The schema of a TOML model file of format 2 (pydantic v2), and its error messages.

A format-2 file describes a tree of revolute joints in 3-D with muscles of any
registered family (``docs/models.md`` is the reference). Top-level keys:
``format = 2``, ``name``, ``gravity = [gx, gy, gz]`` (m/s^2, ground frame), and
the arrays of tables ``[[segments]]``, ``[[joints]]`` and ``[[muscles]]``:

- segment: ``name``, ``mass`` (kg), ``com = [x, y, z]`` (m, segment frame),
  ``inertia = [Ixx, Iyy, Izz, Ixy, Ixz, Iyz]`` (kg m^2 about the centre of mass,
  segment frame, OpenSim's order; the matrix is
  ``[[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]]``);
- joint: ``name``, ``parent`` (``"ground"`` or a segment), ``child`` (a
  segment), ``origin`` (m) and ``orientation`` (rad, body-fixed X-Y-Z) of the
  joint frame in the parent's frame, ``axis`` (unit vector, joint frame),
  ``q_rest`` and ``range = [lo, hi]`` (rad);
- muscle: ``name``, ``family`` (a key of
  :data:`nmsim.muscle.families.FAMILIES`), that family's parameters (its
  ``parameters``: a :class:`~nmsim.muscle.families.Parameter` whose ``default`` is
  None is required unless it is ``optional``, ``positive`` means > 0), and a ``[muscles.path]`` table,
  either ``type = "constant"`` with ``moment_arms = {joint = r, ...}`` (m) and
  ``lmt_rest`` (m), or ``type = "polynomial"`` with ``coordinates`` (joint
  names), ``exponents`` (one row of non-negative integers per term, one per
  coordinate, each <= :data:`MAX_EXPONENT`) and ``coefficients`` (m).

Types are strict, as in format 1 (:mod:`nmsim.models.schema`): a number takes a
TOML integer or float, never a string or a boolean, never ``nan`` or ``inf``;
an exponent takes an integer only. Unknown keys are errors, with a did-you-mean.

Checks on one item: ``mass > 0``; inertia positive semi-definite (the triangle
inequality of its principal moments, ``I1 + I2 >= I3``, is a plausibility warning); ``|axis|``
within :data:`AXIS_TOL` of 1; ``range`` with ``lo < hi`` and ``q_rest`` inside
it; a segment not named ``"ground"``; a polynomial with at least one term, one
exponent per coordinate in each row, one coefficient per row, no repeated
coordinate; ``lmt_rest > 0``.

Cross-checks (:meth:`ModelSchema2._cross_checks`): at least one segment and one
joint (``muscles = []`` is a model driven by its actuators alone, such as
OpenSim's pendulums, or a passive one, which runs forward only); unique names
among the segments, among the joints and among the muscles; the tree: each joint's child is a segment that no earlier
joint moves, each joint's parent is ``"ground"`` or the child of an *earlier*
joint (joints are listed from the root outwards, so every chain of joints ends
at the ground and there are no cycles; several roots at the ground are
allowed), and every segment is the child of exactly one joint; paths only over
existing joints.

:func:`format_validation_error` turns a :class:`pydantic.ValidationError` of
either format into the one-line message ``"<field path>: <what is wrong>"``, the
path naming the item, e.g. ``muscles[2](m3_elbow_flexor).path.moment_arms``.

>>> ModelSchema2.model_json_schema()["required"]
['format', 'name', 'gravity', 'segments', 'joints', 'muscles']
"""

from __future__ import annotations

import difflib
import math
from typing import Annotated, Any, Literal, Optional, Union

import numpy as np
from pydantic import (BaseModel, ConfigDict, Field, ValidationError, create_model,
                      model_validator)

from nmsim.models import schema1 as _format1
from nmsim.models.model import GROUND
from nmsim.models.schema1 import (Finite, Name, NonNegative, Positive, SchemaProblem, _got,
                                  format_loc)
from nmsim.muscle.families import FAMILIES

__all__ = ["AXIS_TOL", "FORMAT", "GROUND", "MAX_EXPONENT", "ConstantPathSchema", "FitSchema",
           "GlitchSchema", "JointSchema2", "ProvenanceSchema", "ModelSchema1", "ModelSchema2", "PolynomialPathSchema",
           "SchemaProblem", "SegmentSchema2", "format_validation_error", "muscle_schema",
           "principal_moments", "problem_message"]

#: The format number of this schema (``format = 2`` in the file).
FORMAT = 2
#: A joint axis is a unit vector to within this (a typed-in 0.7071 is not).
AXIS_TOL = 1e-6
#: Largest exponent of a polynomial path: bounds the kernel's table of powers.
MAX_EXPONENT = 10
#: Slack of the inertia checks, relative to the trace (rounding of exact cases
#: such as a thin plate, I3 = I1 + I2, or an isotropic body).
INERTIA_RTOL = 1e-12

#: The format-1 schema (the planar two-link files of version 0.1), unchanged.
ModelSchema1 = _format1.ModelSchema

_Strict = ConfigDict(extra="forbid", strict=True, frozen=True)


def _vector(n: int):
    return Annotated[list[Finite], Field(min_length=n, max_length=n)]


Vec3 = _vector(3)
Exponent = Annotated[int, Field(strict=True, ge=0, le=MAX_EXPONENT)]


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def principal_moments(inertia) -> tuple[np.ndarray, float]:
    """``(lam, scale)``: the eigenvalues ``lam * scale`` (ascending, kg m^2) of
    the inertia matrix of ``[Ixx, Iyy, Izz, Ixy, Ixz, Iyz]``, computed on the
    matrix divided by its largest entry ``scale``, so that huge finite values
    neither overflow nor make the checks compare ``inf`` with ``inf``.

    >>> lam, scale = principal_moments([2.0, 3.0, 4.0, 0.0, 0.0, 0.0])
    >>> (lam * scale).tolist()
    [2.0, 3.0, 4.0]
    """
    Ixx, Iyy, Izz, Ixy, Ixz, Iyz = (float(v) for v in inertia)
    m = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])
    scale = float(np.max(np.abs(m)))
    if scale == 0.0:
        return np.zeros(3), 1.0
    return np.linalg.eigvalsh(m / scale), scale


class SegmentSchema2(BaseModel):
    """One rigid segment: mass, centre of mass and inertia in its own frame."""

    model_config = _Strict

    name: Name
    mass: Positive = Field(description="kg")
    com: Vec3 = Field(description="m, centre of mass in the segment frame")
    inertia: _vector(6) = Field(description="kg m^2, [Ixx, Iyy, Izz, Ixy, Ixz, Iyz] about "
                                            "the centre of mass, segment frame")

    @model_validator(mode="after")
    def _checks(self):
        if self.name == GROUND:
            raise SchemaProblem(("name",), f"{GROUND!r} is the fixed frame's name; "
                                           "choose another segment name")
        lam, scale = principal_moments(self.inertia)
        with np.errstate(over="ignore"):
            shown = "[" + ", ".join(_fmt(v) for v in lam * scale) + "] kg m^2"
        if not lam[0] >= -INERTIA_RTOL * float(np.sum(np.abs(lam))):
            raise SchemaProblem(("inertia",), f"must be positive semi-definite, got principal "
                                              f"moments {shown}")
        # the triangle inequality I1 + I2 >= I3 of a rigid body is a plausibility warning:
        # OpenSim's model library has bodies that break it (Leg39's toes, [0, 0, 0.0009] kg m^2)
        return self


class FrameSchema(BaseModel):
    """A named frame fixed on a segment (an OpenSim body welded to it, or offset from its
    joint's child frame): where loads, points and actuators given on it act."""

    model_config = _Strict

    name: Name
    segment: Name
    origin: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0], description="m, in the segment's frame")
    orientation: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0],
                              description="rad, body-fixed X-Y-Z rotations from the segment's frame")

    @model_validator(mode="after")
    def _checks(self):
        if self.name == GROUND:
            raise SchemaProblem(("name",), f"{GROUND!r} is the fixed frame's name; choose another frame name")
        return self


def _check_range(where: tuple, q_rest: float, rng, unit: str) -> None:
    lo, hi = rng
    if not lo < hi:
        raise SchemaProblem(where + ("range",), f"must be [lo, hi] with lo < hi ({unit}), got [{lo!r}, {hi!r}]")
    if not lo <= q_rest <= hi:
        raise SchemaProblem(where + ("q_rest",), f"must be within range [{lo!r}, {hi!r}] {unit}, got {q_rest!r}")


def _check_unit(where: tuple, v) -> None:
    norm = math.hypot(*v)
    if not abs(norm - 1.0) <= AXIS_TOL:
        raise SchemaProblem(where, f"must be a unit vector (|axis| within {AXIS_TOL:g} of 1), got norm {norm!r}")


class CoordinateSchema(BaseModel):
    """One coordinate of a joint: its name, rest value and range (rad or m, by its joint's model)."""

    model_config = _Strict

    name: Name
    q_rest: Finite = Field(description="rad or m, rest posture")
    range: _vector(2) = Field(description="rad or m, [lo, hi]")

    @model_validator(mode="after")
    def _checks(self):
        _check_range((), self.q_rest, self.range, "rad or m")
        return self


class TransformAxisSchema(BaseModel):
    """One axis of a custom joint's SpatialTransform: a unit ``axis``, the
    ``coordinate`` it follows (none: a constant) and its ``function`` of it."""

    model_config = _Strict

    axis: Vec3 = Field(description="unit vector")
    coordinate: Optional[Name] = Field(None, description="the coordinate it follows (none: constant)")
    function: Optional[dict[str, Any]] = Field(
        None, description="rad or m of the coordinate (docs/models.md); default linear(1, 0) with a "
                          "coordinate, constant 0 without")

    @model_validator(mode="after")
    def _checks(self):
        from nmsim.errors import ModelFileError
        from nmsim.skeleton.functions import function_from_dict

        _check_unit(("axis",), self.axis)
        if self.function is not None:
            try:
                fd = function_from_dict(self.function)
            except ModelFileError as exc:
                raise SchemaProblem(("function",), str(exc)) from None
            if self.coordinate is None and fd.kind != 0:
                raise SchemaProblem(("function",), "an axis without a coordinate must be a constant function")
        return self


#: Coordinates of each joint type (custom: as many as its axes follow).
JOINT_NQ = {"revolute": 1, "prismatic": 1, "universal": 2, "planar": 3, "weld": 0, "free": 6}


class JointSchema2(BaseModel):
    """One joint: its frames, its type's joint model and its coordinates."""

    model_config = _Strict

    name: Name
    type: Literal["revolute", "prismatic", "universal", "planar", "weld", "free", "custom"] = Field(
        "revolute", description="its joint model (docs/models.md)")
    parent: Name = Field(description='"ground" or a segment that an earlier joint moves')
    child: Name = Field(description="the segment this joint moves")
    origin: Vec3 = Field(description="m, the joint frame's origin in the parent's frame")
    orientation: Vec3 = Field(description="rad, body-fixed X-Y-Z rotations of the joint "
                                          "frame in the parent's frame")
    child_origin: Optional[Vec3] = Field(None, description="m, the joint's child-side frame in the child's frame")
    child_orientation: Optional[Vec3] = Field(None, description="rad, body-fixed X-Y-Z, the same frame")
    axis: Optional[Vec3] = Field(None, description="revolute, prismatic: unit vector in the joint frame")
    q_rest: Optional[Finite] = Field(None, description="revolute, prismatic: rad or m, rest posture")
    range: Optional[_vector(2)] = Field(None, description="revolute, prismatic: rad or m, [lo, hi]")
    axes: Optional[list[Vec3]] = Field(None, description="universal: its two unit axes")
    transform: Optional[list[TransformAxisSchema]] = Field(
        None, description="custom: three rotations, then three translations")
    coordinates: Optional[list[CoordinateSchema]] = Field(
        None, description="the coordinates of a universal, planar, free or custom joint")

    @model_validator(mode="after")
    def _checks(self):
        t = self.type
        one = t in ("revolute", "prismatic")
        allowed = {"axis", "q_rest", "range"} if one else {"coordinates"}
        allowed |= {"axes"} if t == "universal" else {"transform"} if t == "custom" else set()
        for key in ("axis", "q_rest", "range", "axes", "transform", "coordinates"):
            if getattr(self, key) is not None and key not in allowed:
                raise SchemaProblem((key,), f"a {t} joint takes no {key!r} (it takes "
                                            f"{', '.join(sorted(allowed))})")
            if getattr(self, key) is None and key in allowed:
                raise SchemaProblem((key,), "missing required field" + ("" if t == "revolute"
                                                                        else f" (a {t} joint needs it)"))
        if one:
            _check_unit(("axis",), self.axis)
            _check_range((), self.q_rest, self.range, "rad" if t == "revolute" else "m")
            return self
        names = [c.name for c in self.coordinates]
        for k, n in enumerate(names):
            if n in names[:k]:
                raise SchemaProblem(("coordinates", k, "name"), f"duplicate coordinate {n!r}")
        if t == "universal":
            if len(self.axes) != 2:
                raise SchemaProblem(("axes",), f"a universal joint has 2 axes, got {len(self.axes)}")
            for k, v in enumerate(self.axes):
                _check_unit(("axes", k), v)
        if t == "custom":
            if len(self.transform) != 6:
                raise SchemaProblem(("transform",), f"must hold 6 axes (3 rotations, then 3 translations), "
                                                    f"got {len(self.transform)}")
            followed = [a.coordinate for a in self.transform if a.coordinate is not None]
            for k, a in enumerate(self.transform):
                if a.coordinate is not None and a.coordinate not in names:
                    raise SchemaProblem(("transform", k, "coordinate"), _no_such("coordinate", a.coordinate, names))
            unused = [n for n in names if n not in followed]
            if unused or not names:
                raise SchemaProblem(("coordinates",), f"each coordinate must drive an axis of the transform"
                                                      + (f"; {', '.join(map(repr, unused))} drives none"
                                                         if unused else ", and there is none"))
        elif len(names) != JOINT_NQ[t]:
            raise SchemaProblem(("coordinates",), f"a {t} joint has {JOINT_NQ[t]} coordinates, got {len(names)}")
        return self

    def coordinate_names(self) -> list:
        """Its coordinates' names (a revolute or prismatic joint's is the joint's)."""
        return [self.name] if self.coordinates is None else [c.name for c in self.coordinates]


class CouplerSchema(BaseModel):
    """A CoordinateCouplerConstraint: ``dependent = scale f(independent)`` (rad or m)."""

    model_config = _Strict

    dependent: Name
    independent: Name
    function: dict[str, Any] = Field(description="docs/models.md's function table")
    scale: Finite = 1.0

    @model_validator(mode="after")
    def _checks(self):
        from nmsim.errors import ModelFileError
        from nmsim.skeleton.functions import function_from_dict

        try:
            function_from_dict(self.function)
        except ModelFileError as exc:
            raise SchemaProblem(("function",), str(exc)) from None
        return self


class ConstantPathSchema(BaseModel):
    """The paper's path (14)-(15): ``lmt = lmt_rest - sum_j r_j (q_j - q_rest_j)``."""

    model_config = _Strict

    type: Literal["constant"]
    moment_arms: dict[str, Finite] = Field(description="m, {joint name: r}")
    lmt_rest: Positive = Field(description="m, musculotendon length at q_rest")


class PolynomialPathSchema(BaseModel):
    """``lmt = sum_k coefficients[k] prod_j q_{coordinates[j]}^exponents[k][j]`` (m)."""

    model_config = _Strict

    type: Literal["polynomial"]
    coordinates: list[Name] = Field(description="joint names")
    exponents: list[list[Exponent]] = Field(description="one row per term, one exponent "
                                                        "per coordinate")
    coefficients: list[Finite] = Field(description="m, one per term")

    @model_validator(mode="after")
    def _checks(self):
        seen: dict[str, int] = {}
        for k, c in enumerate(self.coordinates):
            if c in seen:
                raise SchemaProblem(("coordinates", k),
                                    f"duplicate coordinate {c!r} (also coordinates[{seen[c]}])")
            seen[c] = k
        if not self.exponents:
            raise SchemaProblem(("exponents",), "at least one term is needed, got none")
        n = len(self.coordinates)
        for k, row in enumerate(self.exponents):
            if len(row) != n:
                raise SchemaProblem(("exponents", k), (
                    f"must have one exponent per coordinate ({n}: "
                    f"{', '.join(map(repr, self.coordinates)) or 'none'}), got {len(row)}"))
        if len(self.coefficients) != len(self.exponents):
            raise SchemaProblem(("coefficients",), (
                f"must have one coefficient per row of exponents ({len(self.exponents)}), "
                f"got {len(self.coefficients)}"))
        return self


Path = Annotated[Union[ConstantPathSchema, PolynomialPathSchema], Field(discriminator="type")]
_PATHS = {"constant": ConstantPathSchema, "polynomial": PolynomialPathSchema}


class _MuscleBase(BaseModel):
    model_config = _Strict

    name: Name
    path: Path


def muscle_schema(family: str) -> type[BaseModel]:
    """The schema of a ``[[muscles]]`` table of ``family``: ``name``, ``family``,
    ``path`` and the family's parameters (:attr:`MuscleFamily.parameters`).

    >>> list(muscle_schema("rengifo2010").model_fields)
    ['name', 'path', 'family', 'fo', 'lo', 'ls', 'Kt', 'tau_a', 'tau_d']
    """
    cls = FAMILIES[family]
    fields: dict[str, Any] = {"family": (Literal[family], Field(description="muscle family"))}
    for key, p in cls.parameters.items():
        typ = Positive if p.positive else Finite
        if p.above is not None:
            typ = Annotated[typ, Field(gt=p.above)]
        if p.optional:        # may be absent: None, and the muscle's params then lack it
            typ, default = Optional[typ], None
        else:
            default = ... if p.default is None else float(p.default)
        fields[key] = (typ, Field(default, description=f"{p.unit}, {p.description}"))
    return create_model(f"Muscle_{family}", __base__=_MuscleBase,
                        __doc__=f"A muscle of family {family!r} ({cls.citation}).", **fields)


_MUSCLES = {name: muscle_schema(name) for name in FAMILIES}
Muscle = Annotated[Union[tuple(_MUSCLES.values())], Field(discriminator="family")]


Range = _vector(2)
Count = Annotated[int, Field(strict=True, ge=0)]
Sha256 = Annotated[str, Field(strict=True, pattern=r"^[0-9a-f]{64}$")]


class GlitchSchema(BaseModel):
    """A jump of the source's path found by the importer: between two grid
    neighbours along ``coordinate`` the length change missed the trapezoid
    prediction of the source's moment arms by ``mismatch`` (m); both samples
    were left out of the fit."""

    model_config = _Strict

    muscle: Name
    coordinate: Name = Field(description="the joint along which the neighbours differ")
    between: Range = Field(description="rad, that joint's values at the two neighbours")
    at: dict[str, Finite] = Field(default_factory=dict, description="rad, the other crossed joints")
    mismatch: Positive = Field(description="m, |length change - trapezoid prediction|")


class FitSchema(BaseModel):
    """How well one muscle's polynomial path fits the samples it was fitted to."""

    model_config = _Strict

    muscle: Name
    degree: Exponent = Field(description="total degree of the polynomial")
    samples: Count = Field(description="samples fitted (glitches excluded)")
    dropped: Count = Field(description="glitch samples left out")
    lmt_max: NonNegative = Field(description="m, max |lmt error|")
    lmt_rms: NonNegative = Field(description="m, RMS lmt error")
    r_max: dict[str, NonNegative] = Field(description="m, max |moment-arm error| per joint")
    r_rms: dict[str, NonNegative] = Field(description="m, RMS moment-arm error per joint")


class DroppedSchema(BaseModel):
    """A component of the source model that the import left out (a plausibility warning
    of every load says so)."""

    model_config = _Strict

    name: Name
    osim_class: Name = Field(description="its OpenSim class")
    reason: str = Field(min_length=1)


class ProvenanceSchema(BaseModel):
    """Where an imported model came from (``nmsim model import-osim``)."""

    model_config = _Strict

    source: Name = Field(description="the source file's name")
    source_sha256: Sha256 = Field(description="sha256 of the source file (lower-case hex)")
    opensim_version: Name = Field(description="opensim.GetVersionAndDate() of the import")
    importer: Name = Field(description="the module that wrote the file")
    sampler: Literal["grid", "sobol"] = Field("grid", description="how the paths were sampled")
    grid_step: Optional[Positive] = Field(None, description="rad, spacing of the path samples (grid)")
    glitch_tol: Positive = Field(description="m, threshold of the glitch test")
    moment_arm_weight: Positive = Field(description="rad, weight of moment-arm rows in the fit")
    degree_rule: Literal["held-out", "fixed"] = Field(description="how the degree was chosen")
    max_degree: Exponent = Field(description="largest degree tried (or the fixed degree)")
    coordinate_paths: dict[Name, Name] = Field(
        default_factory=dict, description="joint -> its OpenSim coordinate path (/jointset/<joint>/<coordinate>), "
                                          "the labels of the .sto files nmsim writes")
    glitches: list[GlitchSchema] = Field(default_factory=list)
    fits: list[FitSchema] = Field(default_factory=list)
    dropped: list[DroppedSchema] = Field(default_factory=list,
                                         description="the source's components left out, and why")
    motion: Optional[Name] = Field(None, description="the motion file whose span (plus a margin) is the path box")


def _check_unique(items, kind: str) -> None:
    seen: dict[str, int] = {}
    for i, item in enumerate(items):
        if item.name in seen:
            raise SchemaProblem((kind, i, "name"),
                                f"duplicate name {item.name!r} (also {kind}[{seen[item.name]}])")
        seen[item.name] = i


def _did_you_mean(name: str, known: list[str], kind: str) -> str:
    close = difflib.get_close_matches(name, known, n=1)
    if close:
        return f" (did you mean {close[0]!r}?)"
    return f" ({kind}: {', '.join(map(repr, known))})" if known else ""


class CoordinateLimitSchema(BaseModel):
    """OpenSim's CoordinateLimitForce on one coordinate (:mod:`nmsim.skeleton.forces`), SI units:
    on a translational coordinate read m for rad and N for N m."""

    model_config = _Strict

    name: Name
    type: Literal["coordinate_limit"]
    coordinate: Name
    upper_stiffness: NonNegative = Field(description="N m/rad")
    upper_limit: Finite = Field(description="rad")
    lower_stiffness: NonNegative = Field(description="N m/rad")
    lower_limit: Finite = Field(description="rad")
    damping: NonNegative = Field(description="N m s/rad")
    transition: Positive = Field(description="rad")

    @model_validator(mode="after")
    def _checks(self):   # the element's own checks (nmsim.skeleton.forces.GeneralizedForce), one line
        from nmsim.skeleton.forces import FORCE_PARAMETERS, GeneralizedForce

        try:
            GeneralizedForce(self.name, self.type, self.coordinate,
                             {k: getattr(self, k) for k in FORCE_PARAMETERS[self.type]})
        except ValueError as exc:
            raise SchemaProblem(("lower_limit",), str(exc)) from None
        return self


class SpringForceSchema(BaseModel):
    """OpenSim's SpringGeneralizedForce on one coordinate, ``-k (q - q_0) - c qd`` (SI)."""

    model_config = _Strict

    name: Name
    type: Literal["spring"]
    coordinate: Name
    stiffness: Finite = Field(description="N m/rad")
    rest_value: Finite = Field(description="rad")
    viscosity: Finite = Field(description="N m s/rad")


class PathSpringSchema(BaseModel):
    """OpenSim's PathSpring along a path of its own (:class:`nmsim.skeleton.forces.PathForce`):
    tension ``k max(0, l - l_0) (1 + c dl/dt)`` (SI), its path a ``[forces.path]`` table as a
    muscle's."""

    model_config = _Strict

    name: Name
    type: Literal["path_spring"]
    stiffness: NonNegative = Field(description="N/m")
    resting_length: NonNegative = Field(description="m")
    dissipation: Finite = Field(description="s/m")
    path: Path


class ActuatorSchema(BaseModel):
    """An ideal actuator (:class:`nmsim.skeleton.forces.Actuator`): OpenSim's
    CoordinateActuator (``type = "coordinate"``, ``optimal_force x control`` on one
    coordinate, N m or N), PointActuator (``"point"``: a force at a body's point) or
    TorqueActuator (``"torque"``: a torque on a body, its reaction on ``body_b``) or
    PathActuator (``"path"``: a tension along its ``[actuators.path]``, a table as a
    muscle's path), the control in ``[min_control, max_control]`` (``-inf``/``inf`` allowed)."""

    model_config = _Strict

    name: Name
    type: Literal["coordinate", "point", "torque", "path"] = "coordinate"
    coordinate: str = Field("", description="coordinate actuators: the coordinate")
    optimal_force: Positive = Field(description="N m or N per unit control")
    min_control: float = Field(-math.inf, description="dimensionless")
    max_control: float = Field(math.inf, description="dimensionless")
    body: str = Field("", description="point and torque actuators: the frame (bodyA) it acts on")
    point: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0], description="m, in body's frame or ground")
    point_is_global: bool = False
    direction: Vec3 = Field(default_factory=lambda: [1.0, 0.0, 0.0],
                            description="the force's direction or the torque's axis (normalized)")
    force_is_global: bool = True
    body_b: str = Field("ground", description="torque actuators: the body that takes the reaction")
    path: Optional[Path] = Field(None, description="path actuators: the path")

    @model_validator(mode="after")
    def _checks(self):   # the element's own checks (nmsim.skeleton.forces.Actuator), one line
        try:
            actuator_from_schema(self)
        except ValueError as exc:
            raise SchemaProblem(("min_control",), str(exc)) from None
        return self


def actuator_from_schema(a, path=None):
    """The :class:`nmsim.skeleton.forces.Actuator` of an ``[[actuators]]`` table (validated);
    ``path``: a path actuator's path as the model takes it (default: the table's, for the checks)."""
    from nmsim.skeleton.forces import Actuator

    return Actuator(a.name, a.coordinate, float(a.optimal_force), float(a.min_control), float(a.max_control), a.type,
                    body=a.body, point=tuple(a.point), point_is_global=a.point_is_global,
                    direction=tuple(a.direction), force_is_global=a.force_is_global, body_b=a.body_b,
                    path=a.path if path is None else path)


ForceElement = Annotated[Union[CoordinateLimitSchema, SpringForceSchema, PathSpringSchema],
                         Field(discriminator="type")]
_FORCE_TYPES = tuple(t.model_fields["type"].annotation.__args__[0]
                     for t in (CoordinateLimitSchema, SpringForceSchema, PathSpringSchema))


def _no_such(kind: str, name: str, known: list[str]) -> str:
    return f"no {kind} named {name!r}{_did_you_mean(name, known, kind + 's')}"


class ModelSchema2(BaseModel):
    """The whole model file, format 2."""

    model_config = _Strict

    format: Literal[2]
    name: Name
    gravity: Vec3 = Field(description="m/s^2, ground frame")
    segments: list[SegmentSchema2]
    joints: list[JointSchema2]
    muscles: list[Muscle]
    couplers: list[CouplerSchema] = Field(default_factory=list, description="coupled coordinates")
    locked: dict[str, Finite] = Field(default_factory=dict, description="rad or m, {coordinate: value}")
    forces: list[ForceElement] = Field(default_factory=list, description="passive generalized-force elements")
    actuators: list[ActuatorSchema] = Field(default_factory=list, description="ideal actuators")
    frames: list[FrameSchema] = Field(default_factory=list, description="named frames fixed on segments")
    path_box: dict[str, Range] = Field(default_factory=dict,
                                       description="rad or m, {coordinate: [lo, hi]}: where the paths are valid")
    provenance: Optional[ProvenanceSchema] = Field(None, description="an imported model's origin")

    @model_validator(mode="after")
    def _cross_checks(self):
        for kind in ("segments", "joints"):
            if not getattr(self, kind):
                raise SchemaProblem((kind,), f"at least one {kind[:-1]} is needed, got none")
        _check_unique(self.segments, "segments")
        _check_unique(self.joints, "joints")
        _check_unique(self.muscles, "muscles")
        segments = [s.name for s in self.segments]
        moved_by: dict[str, int] = {}          # segment -> the joint that moves it
        for k, j in enumerate(self.joints):
            if j.child not in segments:
                raise SchemaProblem(("joints", k, "child"), (
                    f"must be a segment, got {j.child!r}"
                    f"{_did_you_mean(j.child, segments, 'segments')}"))
            if j.child in moved_by:
                other = moved_by[j.child]
                raise SchemaProblem(("joints", k, "child"), (
                    f"segment {j.child!r} is already the child of joints[{other}]"
                    f"({self.joints[other].name}); each segment is moved by exactly one joint"))
            if j.parent != GROUND:
                if j.parent not in segments:
                    raise SchemaProblem(("joints", k, "parent"), (
                        f"must be {GROUND!r} or a segment, got {j.parent!r}"
                        f"{_did_you_mean(j.parent, [GROUND] + segments, 'segments')}"))
                if j.parent not in moved_by:
                    later = next((m for m, o in enumerate(self.joints) if o.child == j.parent), None)
                    if later == k:
                        where = "it is this joint's own child"
                    elif later is not None:
                        where = (f"it is the child of joints[{later}]({self.joints[later].name}), "
                                 f"which is not listed before this joint")
                    else:
                        where = "no joint moves it"
                    raise SchemaProblem(("joints", k, "parent"), (
                        f"segment {j.parent!r} must be {GROUND!r} or the child of an earlier joint, "
                        f"but {where}: list the joints from the root outwards"))
            moved_by[j.child] = k
        _check_unique(self.frames, "frames")
        for k, f in enumerate(self.frames):
            if f.segment not in segments:
                raise SchemaProblem(("frames", k, "segment"), _no_such("segment", f.segment, segments))
        for i, s in enumerate(self.segments):
            if s.name not in moved_by:
                raise SchemaProblem(("segments", i), (
                    "is not the child of any joint (each segment is moved by exactly one joint)"))
        every = [c for j in self.joints for c in j.coordinate_names()]
        for k, c in enumerate(every):
            if c in every[:k]:
                raise SchemaProblem(("joints",), f"duplicate coordinate name {c!r}")
        dependent = set(self.locked)
        for k, name in enumerate(self.locked):
            if name not in every:
                raise SchemaProblem(("locked", name), _no_such("coordinate", name, every))
        for k, c in enumerate(self.couplers):
            for field in ("dependent", "independent"):
                if getattr(c, field) not in every:
                    raise SchemaProblem(("couplers", k, field), _no_such("coordinate", getattr(c, field), every))
            if c.dependent in dependent:
                raise SchemaProblem(("couplers", k, "dependent"), f"{c.dependent!r} is coupled twice, or "
                                                                  f"coupled and locked")
            dependent.add(c.dependent)
        for k, c in enumerate(self.couplers):
            if c.independent in {d.dependent for d in self.couplers}:
                raise SchemaProblem(("couplers", k, "independent"), f"{c.independent!r} is itself coupled")
        # the independent coordinates: what paths, boxes and the kernel's q are over
        joints = [c for c in every if c not in dependent]
        frames = [GROUND] + segments + [f.name for f in self.frames]
        for k, a in enumerate(self.actuators):
            for field in (("body", "body_b") if a.type in ("point", "torque") else ()):
                if getattr(a, field) not in frames:
                    raise SchemaProblem(("actuators", k, field), _no_such("frame", getattr(a, field), frames))
        for kind in ("forces", "actuators"):
            _check_unique(getattr(self, kind), kind)
            for k, f in enumerate(getattr(self, kind)):
                if (kind == "actuators" and f.type != "coordinate") or getattr(f, "path", None) is not None:
                    continue        # on a body, or along a path (checked with the muscles' paths below)
                if f.coordinate not in joints:
                    why = (f"it is coupled or locked ({kind} act on an independent coordinate)"
                           if f.coordinate in every else _no_such("coordinate", f.coordinate, joints))
                    raise SchemaProblem((kind, k, "coordinate"), f"{f.coordinate!r}: {why}")
        clash = set(m.name for m in self.muscles) & set(a.name for a in self.actuators)
        if clash:
            raise SchemaProblem(("actuators",), f"{sorted(clash)[0]!r} is also a muscle's name")
        pathed = [("muscles", i, m) for i, m in enumerate(self.muscles)]
        pathed += [("forces", i, f) for i, f in enumerate(self.forces) if hasattr(f, "path")]
        pathed += [("actuators", i, a) for i, a in enumerate(self.actuators) if a.path is not None]
        for kind, i, item in pathed:
            p = item.path
            if p.type == "constant":
                for jn in p.moment_arms:
                    if jn not in joints:
                        raise SchemaProblem((kind, i, "path", "moment_arms"), _no_such("joint", jn, joints))
            else:
                for k, c in enumerate(p.coordinates):
                    if c not in joints:
                        raise SchemaProblem((kind, i, "path", "coordinates", k), _no_such("joint", c, joints))
        for jn, (lo, hi) in self.path_box.items():
            if jn not in joints:
                raise SchemaProblem(("path_box",), _no_such("joint", jn, joints))
            if not lo < hi:
                raise SchemaProblem(("path_box", jn), f"must be [lo, hi] with lo < hi (rad), got "
                                                      f"[{lo!r}, {hi!r}]")
        if self.provenance is not None:
            _check_provenance(self.provenance, joints, [m.name for m in self.muscles]
                              + [f.name for f in self.forces if hasattr(f, "path")]
                              + [a.name for a in self.actuators if a.path is not None])
        return self


def _check_provenance(p: ProvenanceSchema, joints: list[str], muscles: list[str]) -> None:
    for kind, items in (("glitches", p.glitches), ("fits", p.fits)):
        for k, item in enumerate(items):
            where = ("provenance", kind, k)
            if item.muscle not in muscles:
                raise SchemaProblem(where + ("muscle",), _no_such("muscle", item.muscle, muscles))
            named = ([("coordinate", item.coordinate)] + [("at", jn) for jn in item.at]
                     if kind == "glitches" else
                     [("r_max", jn) for jn in item.r_max] + [("r_rms", jn) for jn in item.r_rms])
            for field, jn in named:
                if jn not in joints:
                    raise SchemaProblem(where + (field,), _no_such("joint", jn, joints))


# --------------------------------------------------------------------------- errors

_TOP = list(ModelSchema2.model_fields)
_ITEMS = {"segments": SegmentSchema2, "joints": JointSchema2}
#: Nested tables of [provenance]: location -> schema (for the did-you-mean of unknown keys).
_PROVENANCE = {1: ProvenanceSchema, "glitches": GlitchSchema, "fits": FitSchema}


def _strip_tags(loc: tuple) -> tuple[tuple, str | None, str | None]:
    """Drop the union tags pydantic inserts into an error location: the family
    after ``("muscles", i)`` and the path type after ``"path"``. Returns the
    location and the two tags (None where absent)."""
    loc = tuple(p for p in loc if not (isinstance(p, str) and p.startswith("function-")))
    family = ptype = None
    if len(loc) >= 3 and loc[0] == "muscles" and isinstance(loc[1], int) and loc[2] in _MUSCLES:
        family, loc = loc[2], loc[:2] + loc[3:]
        if len(loc) >= 4 and loc[2] == "path" and loc[3] in _PATHS:
            ptype, loc = loc[3], loc[:3] + loc[4:]
    return loc, family, ptype


def _unknown_field(loc: tuple, family: str | None, ptype: str | None) -> tuple[tuple, str]:
    key = str(loc[-1]) if loc else "?"
    loc = loc[:-1]
    if not loc:
        known = _TOP
    elif loc[0] in _ITEMS and len(loc) == 2:
        known = list(_ITEMS[loc[0]].model_fields)
    elif loc[0] == "muscles" and len(loc) == 2 and family:
        known = list(_MUSCLES[family].model_fields)
    elif loc[0] == "muscles" and len(loc) == 3 and ptype:
        known = list(_PATHS[ptype].model_fields)
    elif loc[0] == "provenance" and len(loc) == 1:
        known = list(ProvenanceSchema.model_fields)
    elif loc[0] == "provenance" and len(loc) == 3 and loc[1] in _PROVENANCE:
        known = list(_PROVENANCE[loc[1]].model_fields)
    else:
        known = []
    msg = f"unknown field {key!r}"
    if loc and key in _TOP:
        return loc, msg + (f" (it follows a [[{loc[0]}]] header, so TOML puts it in that table: "
                           f"move top-level keys above the first [[...]] header)")
    if len(loc) == 3 and loc[2] == "path" and family and key in _MUSCLES[family].model_fields:
        return loc, msg + (" (it follows a [muscles.path] header, so TOML puts it in the path: "
                           "move the muscle's keys above its [muscles.path] header)")
    close = ([k for k in known if k.lower() == key.lower()]
             or difflib.get_close_matches(key, known, n=1))
    if close:
        msg += f" (did you mean {close[0]!r}?)"
    elif known:
        msg += f" (expected one of {', '.join(known)})"
    return loc, msg


def _describe2(err: dict) -> tuple[tuple, str]:
    """(location, message) for one pydantic error of a format-2 model."""
    loc, family, ptype = _strip_tags(err["loc"])
    typ, inp, ctx = err["type"], err.get("input"), err.get("ctx") or {}
    if typ == "extra_forbidden":
        return _unknown_field(loc, family, ptype)
    if typ in ("union_tag_not_found", "union_tag_invalid"):
        if loc and loc[0] == "forces":
            key, tags, what = "type", _FORCE_TYPES, "force element types of nmsim.skeleton.forces"
        elif loc and loc[-1] == "path":
            key, tags, what = "type", _PATHS, "path types"
        else:
            key, tags, what = "family", _MUSCLES, "muscle families of nmsim.muscle.families"
        allowed = ", ".join(map(repr, tags))
        if typ == "union_tag_not_found":
            return loc + (key,), f"missing required field (one of {allowed})"
        got = inp.get(key) if isinstance(inp, dict) else inp
        return loc + (key,), f"must be one of {allowed} (the {what}), got {_got(got)}"
    if typ in ("too_short", "too_long"):
        lo, hi = ctx.get("min_length"), ctx.get("max_length")
        n = ctx.get("actual_length")
        want = (f"exactly {lo}" if typ == "too_short" else f"exactly {hi}")
        return loc, f"must have {want} items, got {n if n is not None else '?'}"
    if typ in ("int_type", "int_parsing", "int_from_float"):
        return loc, f"must be an integer, got {_got(inp)}"
    if typ == "string_pattern_mismatch" and loc[-1:] == ("source_sha256",):
        return loc, f"must be a sha256 in 64 lower-case hex digits, got {_got(inp)}"
    if typ == "literal_error" and loc == ("format",):
        return loc, f"must be {FORMAT}, got {_got(inp)}"
    return _format1._describe({**err, "loc": loc})


def _with_name(loc: tuple, data: Any) -> str:
    """The path, with the item's name when the input names it:
    ``muscles[2](m3_elbow_flexor).fo``, ``segments[0](upper_arm)`` (not for the
    ``name`` field itself, the subject of the message)."""
    path = format_loc(loc)
    if (len(loc) >= 2 and loc[0] in ("segments", "joints", "muscles") and isinstance(loc[1], int)
            and loc[2:3] != ("name",) and isinstance(data, dict)):
        items = data.get(loc[0])
        if isinstance(items, list) and 0 <= loc[1] < len(items):
            item = items[loc[1]]
            name = item.get("name") if isinstance(item, dict) else None
            if isinstance(name, str) and name.strip() and len(name) <= 40 and name.isprintable():
                head = format_loc(loc[:2])
                path = f"{head}({name})" + path[len(head):]
    return path


def format_validation_error(exc: ValidationError, data: Any = None) -> str:
    """One line ``"<field path>: <what is wrong>"`` for the first error of
    ``exc`` (from :class:`ModelSchema2` or the format-1 :data:`ModelSchema1`),
    plus ``" (and N more problems)"``; ``data`` (the validated input) lets the
    path carry the item's name: ``muscles[2](m3_elbow_flexor).fo``.
    """
    if exc.title == ModelSchema1.__name__:
        return _format1.format_validation_error(exc, data)
    errors = exc.errors(include_url=False)
    # An unknown key usually explains a missing one (a typo): report it first.
    errors.sort(key=lambda e: e["type"] != "extra_forbidden")
    loc, msg = _describe2(errors[0])
    path = _with_name(loc, data) or "top level"
    line = f"{path}: {msg}"
    if len(errors) > 1:
        n = len(errors) - 1
        line += f" (and {n} more problem{'s' if n > 1 else ''})"
    return " ".join(line.split())


def problem_message(loc: tuple, message: str, data: Any = None) -> str:
    """The one-line ``"<field path>: <message>"`` of a problem found after
    validation (e.g. by the loader), in the style of :func:`format_validation_error`.

    >>> problem_message(("muscles", 0, "path"), "bad", {"muscles": [{"name": "m1"}]})
    'muscles[0](m1).path: bad'
    """
    return " ".join(f"{_with_name(tuple(loc), data) or format_loc(tuple(loc)) or 'top level'}: "
                    f"{message}".split())
