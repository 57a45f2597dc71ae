"""Loading model files: TOML text -> validated schema -> immutable :class:`Model`.

Every malformed input raises :class:`~nmsim.errors.ModelFileError` with a one-line
message ``"<file>: <field path>: <what is wrong>"``, e.g.
``"arm.toml: muscles[2](m3_elbow_flexor).fo: must be > 0, got -3.0"``.

>>> m = load_model("rengifo2010")
>>> m.n_joints, m.n_muscles, m.path
(2, 6, 'builtin:rengifo2010')
"""

from __future__ import annotations

import os
import tomllib
from importlib import resources
from pathlib import Path

import tomli_w
from pydantic import ValidationError

from nmsim.errors import ModelFileError
from nmsim.models.model import Model
from nmsim.models.schema import ModelSchema, format_validation_error

__all__ = ["BUILTIN_MODELS", "builtin_text", "load_model", "model_from_dict",
           "model_from_text", "model_to_dict", "model_to_toml"]

_BUILTIN_DIR = resources.files("nmsim.models").joinpath("builtin")

#: Names of the built-in model files (``nmsim/models/builtin/NAME.toml``).
BUILTIN_MODELS: tuple[str, ...] = tuple(sorted(
    entry.name[:-len(".toml")] for entry in _BUILTIN_DIR.iterdir()
    if entry.name.endswith(".toml") and entry.is_file()))

_MUSCLE_KEYS = ("fo", "lo", "ls", "Kt", "tau_a", "tau_d", "lmt_rest")
_SEGMENT_KEYS = ("mass", "length", "com", "inertia")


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


def load_model(source) -> Model:
    """A :class:`Model` from ``source``: a ``Model`` (returned as is), the name of
    a built-in model (see :data:`BUILTIN_MODELS`), or the path of a TOML file.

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
        return model_from_text(builtin_text(source), origin=f"builtin:{source}")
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
    """A :class:`Model` from the TOML text of a model file; ``origin`` names it in
    error messages and becomes ``Model.path``.

    >>> model_from_text(builtin_text("rengifo2010"), origin="arm.toml").path
    'arm.toml'
    """
    if not isinstance(text, str):
        raise TypeError(f"model_from_text(): text must be a str, got {type(text).__name__}")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelFileError(f"{origin}: not valid TOML: {_one_line(exc)}") from None
    return _build(_validate(data, origin), source=text, origin=origin)


def model_from_dict(d: dict, origin: str = "<dict>") -> Model:
    """A :class:`Model` from the dict form of a model file (as parsed from TOML,
    or from :func:`model_to_dict`); ``Model.source`` is regenerated as TOML.

    >>> d = model_to_dict(load_model("rengifo2010"))
    >>> d["muscles"][0]["fo"] = 1500.0
    >>> float(model_from_dict(d, origin="edited").fo[0])
    1500.0
    """
    if not isinstance(d, dict):
        raise TypeError(f"model_from_dict(): d must be a dict, got {type(d).__name__}")
    schema = _validate(d, origin)
    return _build(schema, source=tomli_w.dumps(schema.model_dump()), origin=origin)


def model_to_dict(model: Model) -> dict:
    """The dict form of ``model`` (plain Python floats and lists), accepted back by
    :func:`model_from_dict`.

    >>> sorted(model_to_dict(load_model("rengifo2010")))[:3]
    ['angle_reference', 'gravity', 'joints']
    """
    if not isinstance(model, Model):
        raise TypeError(f"model_to_dict(): model must be a Model, got {type(model).__name__}")
    return {
        "name": model.name,
        "gravity": float(model.gravity),
        "angle_reference": model.angle_reference,
        "segments": [{"name": n, **{k: float(getattr(model, k)[i]) for k in _SEGMENT_KEYS}}
                     for i, n in enumerate(model.segment_names)],
        "joints": [{"name": n, "q_rest": float(model.q_rest[i])}
                   for i, n in enumerate(model.joint_names)],
        "muscles": [{"name": n, **{k: float(getattr(model, k)[i]) for k in _MUSCLE_KEYS}}
                    for i, n in enumerate(model.muscle_names)],
        "moment_arms": [[float(x) for x in row] for row in model.moment_arms],
    }


def model_to_toml(model: Model) -> str:
    """``model`` as the text of a TOML model file (no comments).

    >>> m = load_model("rengifo2010")
    >>> bool((model_from_text(model_to_toml(m)).moment_arms == m.moment_arms).all())
    True
    """
    return tomli_w.dumps(model_to_dict(model))


# --------------------------------------------------------------------------- internals

def _validate(data: dict, origin: str) -> ModelSchema:
    try:
        return ModelSchema.model_validate(data)
    except ValidationError as exc:
        raise ModelFileError(f"{origin}: {format_validation_error(exc, data)}") from None


def _build(s: ModelSchema, source: str, origin: str) -> Model:
    def col(items, key):
        return [getattr(it, key) for it in items]

    return Model(
        name=s.name,
        gravity=float(s.gravity),
        angle_reference=s.angle_reference,
        segment_names=tuple(col(s.segments, "name")),
        **{k: col(s.segments, k) for k in _SEGMENT_KEYS},
        joint_names=tuple(col(s.joints, "name")),
        q_rest=col(s.joints, "q_rest"),
        muscle_names=tuple(col(s.muscles, "name")),
        **{k: col(s.muscles, k) for k in _MUSCLE_KEYS},
        moment_arms=s.moment_arms,
        source=source,
        path=origin,
    )
