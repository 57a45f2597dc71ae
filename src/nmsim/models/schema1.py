"""The schema of a TOML model file (pydantic v2), and its error messages.

A model file has the top-level keys ``name``, ``gravity`` (m/s^2) and
``angle_reference``, the arrays of tables ``[[segments]]``, ``[[joints]]`` and
``[[muscles]]``, and ``moment_arms``, the matrix R of (14) as n_joints rows of
n_muscles numbers (m). SI units throughout: kg, m, kg m^2, N, s, rad.

Types are strict: a number field takes a TOML integer or float, never a string
or a boolean, and never ``nan`` or ``inf``. Unknown keys are errors (a misspelled
key would otherwise be silently ignored).

Cross-checks, after the fields: at least one muscle; names unique within
segments, joints and muscles; exactly 2 segments and 2 joints (the skeleton of
(13) is a planar two-link chain); ``moment_arms`` of shape n_joints x n_muscles;
``0 <= com <= length`` per segment. ``lmt_rest`` need only be > 0: a rest length
that leaves a tendon below slack is physically allowed (it carries no force).

:func:`format_validation_error` turns a :class:`pydantic.ValidationError` into
the one-line message ``"<field path>: <what is wrong>"``.

>>> ModelSchema.model_json_schema()["required"]
['name', 'gravity', 'angle_reference', 'segments', 'joints', 'muscles', 'moment_arms']
"""

from __future__ import annotations

import difflib
import math
from typing import Annotated, Any, Literal

from pydantic import (AfterValidator, BaseModel, ConfigDict, Field, ValidationError, create_model,
                      model_validator)

from nmsim.muscle.families.rengifo2010 import Rengifo2010

__all__ = ["JointSchema", "ModelSchema", "MuscleSchema", "SegmentSchema",
           "SchemaProblem", "format_validation_error"]

#: The skeletal dynamics (13) are those of a planar two-link chain.
N_SEGMENTS = 2
N_JOINTS = 2


class SchemaProblem(ValueError):
    """A cross-check failure, with the location (relative to the model being
    validated) of the offending field, so the message can name it."""

    def __init__(self, loc: tuple, message: str):
        super().__init__(message)
        self.loc = tuple(loc)
        self.message = message


def _nonblank(s: str) -> str:
    if not s.strip():
        raise SchemaProblem((), "must not be empty")
    return s


def _as_float(x: float) -> float:
    return float(x)  # a TOML integer is accepted; store it as a float


_Strict = ConfigDict(extra="forbid", strict=True, frozen=True)

Name = Annotated[str, Field(strict=True), AfterValidator(_nonblank)]
Finite = Annotated[float, Field(strict=True, allow_inf_nan=False), AfterValidator(_as_float)]
Positive = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0),
                     AfterValidator(_as_float)]
NonNegative = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0),
                        AfterValidator(_as_float)]


class SegmentSchema(BaseModel):
    """One rigid segment of the chain (Table 1)."""

    model_config = _Strict

    name: Name
    mass: Positive = Field(description="kg")
    length: Positive = Field(description="m")
    com: NonNegative = Field(description="m, centre of mass from the proximal joint")
    inertia: Positive = Field(description="kg m^2, about the centre of mass")

    @model_validator(mode="after")
    def _com_on_segment(self):
        if self.com > self.length:
            raise SchemaProblem(("com",), f"must be <= length ({self.length!r} m), "
                                          f"got {self.com!r}")
        return self


class JointSchema(BaseModel):
    """One revolute joint; ``q_rest`` (rad) is the rest posture of (15)."""

    model_config = _Strict

    name: Name
    q_rest: Finite = Field(description="rad")


class _MuscleName(BaseModel):
    model_config = _Strict

    name: Name


#: One Hill-type musculotendon unit (Table 2, (1)-(11), (15)): its name, the rengifo2010
#: family's parameters (listed once, in :attr:`Rengifo2010.parameters`) and ``lmt_rest``.
MuscleSchema = create_model(
    "MuscleSchema", __base__=_MuscleName,
    __doc__="One Hill-type musculotendon unit (Table 2, (1)-(11), (15)).",
    **{key: (Positive, Field(description=f"{p.unit}, {p.description}"))
       for key, p in Rengifo2010.parameters.items()},
    lmt_rest=(Positive, Field(description="m, musculotendon length at q_rest (15)")))


def _check_unique(items, kind: str) -> None:
    seen: dict[str, int] = {}
    for i, item in enumerate(items):
        if item.name in seen:
            raise SchemaProblem((kind, i, "name"),
                                f"duplicate name {item.name!r} (also {kind}[{seen[item.name]}])")
        seen[item.name] = i


class ModelSchema(BaseModel):
    """The whole model file."""

    model_config = _Strict

    name: Name
    gravity: NonNegative = Field(description="m/s^2")
    angle_reference: Literal["horizontal", "hanging"]
    segments: list[SegmentSchema]
    joints: list[JointSchema]
    muscles: list[MuscleSchema]
    moment_arms: list[list[Finite]] = Field(description="m, R of (14), joints x muscles")

    @model_validator(mode="after")
    def _cross_checks(self):
        if len(self.segments) != N_SEGMENTS:
            raise SchemaProblem(("segments",), (
                f"the skeleton is a planar two-link chain, so exactly {N_SEGMENTS} "
                f"segments are needed, got {len(self.segments)}"))
        if len(self.joints) != N_JOINTS:
            raise SchemaProblem(("joints",), (
                f"the skeleton is a planar two-link chain, so exactly {N_JOINTS} "
                f"joints are needed, got {len(self.joints)}"))
        if not self.muscles:
            raise SchemaProblem(("muscles",), "at least one muscle is needed, got none")
        _check_unique(self.segments, "segments")
        _check_unique(self.joints, "joints")
        _check_unique(self.muscles, "muscles")
        n_j, n_m = len(self.joints), len(self.muscles)
        rows = self.moment_arms
        widths = sorted({len(r) for r in rows})
        if len(rows) != n_j or widths != [n_m]:
            found = (f"{len(rows)} x {widths[0]}" if len(widths) == 1
                     else f"{len(rows)} rows of lengths {[len(r) for r in rows]}")
            raise SchemaProblem(("moment_arms",), (
                f"must have shape n_joints x n_muscles = {n_j} x {n_m} "
                f"(one row per joint, one column per muscle), got {found}"))
        return self


# --------------------------------------------------------------------------- errors

def _got(x: Any) -> str:
    """A short, one-line, TOML-flavoured description of an input value."""
    if isinstance(x, bool):
        return "boolean true" if x else "boolean false"
    if isinstance(x, float):
        if math.isnan(x):
            return "nan"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return repr(x)
    if isinstance(x, int):
        s = repr(x)
        return s if len(s) <= 20 else f"{s[:8]}... (an integer of {len(s)} digits)"
    if isinstance(x, str):
        s = repr(x)
        return "string " + (s if len(s) <= 40 else s[:37] + "...'")
    if isinstance(x, dict):
        return "a table"
    if isinstance(x, list):
        return f"an array of {len(x)} item{'' if len(x) == 1 else 's'}"
    s = str(x)
    return f"{type(x).__name__} {s if len(s) <= 40 else s[:37] + '...'}"


def format_loc(loc: tuple) -> str:
    """``("muscles", 2, "fo")`` -> ``"muscles[2].fo"``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


_FIELDS = {"": ModelSchema, "segments": SegmentSchema, "joints": JointSchema,
           "muscles": MuscleSchema}


def _describe(err: dict) -> tuple[tuple, str]:
    """(location, message) for one pydantic error dict."""
    loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-")))
    typ, inp, ctx = err["type"], err.get("input"), err.get("ctx") or {}
    if typ == "extra_forbidden":
        key = str(loc[-1]) if loc else "?"
        loc = loc[:-1]
        owner = _FIELDS.get(str(loc[0]) if loc else "", ModelSchema)
        known = list(owner.model_fields)
        msg = f"unknown field {key!r}"
        if loc and key in ModelSchema.model_fields:
            return loc, msg + (f" (it follows a [[{loc[0]}]] header, so TOML puts it in that"
                               f" table: move top-level keys above the first [[...]] header)")
        close = ([k for k in known if k.lower() == key.lower()]
                 or difflib.get_close_matches(key, known, n=1))
        msg += f" (did you mean {close[0]!r}?)" if close else f" (expected one of {', '.join(known)})"
        return loc, msg
    if typ == "missing":
        return loc, "missing required field"
    if typ in ("float_type", "float_parsing"):
        return loc, f"must be a number, got {_got(inp)}"
    if typ == "finite_number":
        return loc, f"must be a finite number, got {_got(inp)}"
    if typ in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        op = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<",
              "less_than_equal": "<="}[typ]
        bound = next(iter(ctx.values()))
        bound = int(bound) if float(bound).is_integer() else bound
        return loc, f"must be {op} {bound}, got {_got(inp)}"
    if typ == "string_type":
        return loc, f"must be a string, got {_got(inp)}"
    if typ == "literal_error":
        return loc, f"must be one of {ctx.get('expected', '?')}, got {_got(inp)}"
    if typ == "list_type":
        return loc, f"must be an array, got {_got(inp)}"
    if typ in ("model_type", "model_attributes_type", "dict_type"):
        return loc, f"must be a table, got {_got(inp)}"
    if typ == "value_error":
        exc = ctx.get("error")
        if isinstance(exc, SchemaProblem):
            return loc + exc.loc, exc.message
        return loc, str(exc) if exc is not None else err["msg"]
    return loc, err["msg"]


def _with_name(loc: tuple, data: Any) -> str:
    """The path, with the item's name when the input names it:
    ``muscles[2](m3_elbow_flexor).fo``."""
    path = format_loc(loc)
    if (len(loc) >= 3 and loc[0] in ("segments", "joints", "muscles")
            and isinstance(loc[1], int) and loc[2] != "name" and isinstance(data, dict)):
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
    ``exc``, plus ``" (and N more problems)"``; ``data`` (the validated input)
    lets the path carry the item's name.
    """
    errors = exc.errors(include_url=False)
    # An unknown key usually explains a missing one (a typo): report it first.
    errors.sort(key=lambda e: e["type"] != "extra_forbidden")
    loc, msg = _describe(errors[0])
    path = _with_name(loc, data) or "top level"
    line = f"{path}: {msg}"
    if len(errors) > 1:
        n = len(errors) - 1
        line += f" (and {n} more problem{'s' if n > 1 else ''})"
    return " ".join(line.split())
