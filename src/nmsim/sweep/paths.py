"""Dotted paths of a sweep spec: run settings and fields of a model file.

A path names either a **run setting** of :func:`nmsim.simulate` (``alpha``,
``tm``, ``kp``, ``kd``, ``kf``, ``criterion``, ``inner_loop``, ``substeps``;
``kp.elbow`` or ``kp.1`` sets one joint's gain) or a **field of the model
file**, addressed in the file's own parsed TOML (``tomllib.loads(model.source)``),
so it works for any model-file format:

- a table's key by its name: ``gravity``, ``angle_reference``;
- an item of a list of named tables (``muscles``, ``segments``, ``joints``) by
  its ``name``: ``muscles.m3_elbow_flexor.fo``;
- an item of any other list by its index from 0 (``moment_arms.1.2``: row 1,
  column 2); the rows and columns of ``moment_arms`` also by joint and muscle
  name (``moment_arms.elbow.m3_elbow_flexor``);
- any part may be a shell-style pattern (``muscles.*.Kt``, ``muscles.m[34]*.fo``):
  one parameter then sets every field it matches to the same value.

A path that matches nothing is an error that says what the path's last good
part holds.

>>> d = {"gravity": 9.81, "muscles": [{"name": "m1", "fo": 1.0}, {"name": "m2", "fo": 2.0}]}
>>> [t.label for t in resolve("muscles.*.fo", d)]
['muscles.m1.fo', 'muscles.m2.fo']
>>> resolve("muscles.m3.fo", d)
Traceback (most recent call last):
...
nmsim.sweep.paths.PathError: 'muscles' has no item named 'm3' (names: m1, m2)
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from fnmatch import fnmatchcase

__all__ = ["PER_JOINT_KEYS", "RUN_KEYS", "SHARED_KEYS", "PathError", "Target", "apply_model_changes",
           "resolve"]

#: Run settings a sweep may vary from run to run (keywords of :func:`nmsim.simulate`).
RUN_KEYS = ("criterion", "alpha", "tm", "kp", "kd", "kf", "inner_loop", "substeps", "sensory_delay", "force_delay",
            "motor_noise", "sensory_noise_q", "sensory_noise_qdot", "seed")
#: Run settings every run of one sweep shares (one compiled batch needs one time grid).
SHARED_KEYS = ("duration", "control_rate")
#: Run settings with one value per joint (``kp.elbow`` sets one of them).
PER_JOINT_KEYS = ("kp", "kd")


class PathError(ValueError):
    """A dotted path that names nothing; the message says what is there instead."""


@dataclass(frozen=True)
class Target:
    """One concrete place a parameter's value goes.

    ``kind`` is ``"run"`` (``keys`` = ``(setting,)`` or ``(setting, joint index)``)
    or ``"model"`` (``keys`` = the keys and list indices into the parsed model
    file); ``label`` is the concrete dotted path, for messages."""

    kind: str
    keys: tuple
    label: str


def _is_named_list(node) -> bool:
    return (isinstance(node, list) and bool(node)
            and all(isinstance(it, dict) and isinstance(it.get("name"), str) for it in node))


def _names(items) -> str:
    items = [str(i) for i in items]
    return ", ".join(items) if len(items) <= 12 else ", ".join(items[:12]) + ", ..."


def _suggest(word, candidates) -> str:
    close = difflib.get_close_matches(word, [str(c) for c in candidates], n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _list_aliases(trail: tuple, root: dict) -> list[str] | None:
    """Names for the indices of an unnamed list: the joints and muscles of ``moment_arms``."""
    def names(key):
        items = root.get(key)
        return [it["name"] for it in items] if _is_named_list(items) else None

    if trail == ("moment_arms",):
        return names("joints")
    if len(trail) == 2 and trail[0] == "moment_arms":
        return names("muscles")
    return None


def _walk(node, parts, trail, labels, root):
    where = ".".join(labels) or "the model file"
    if not parts:
        if isinstance(node, (dict, list)):
            kind = "table" if isinstance(node, dict) else "list"
            inside = _names(node) if isinstance(node, dict) else f"{len(node)} items"
            raise PathError(f"{where!r} is a {kind} ({inside}), not a value: the path must end at a field")
        yield Target("model", tuple(trail), ".".join(labels))
        return
    part, rest = parts[0], parts[1:]
    if isinstance(node, dict):
        keys = [k for k in node if fnmatchcase(str(k), part)]
        if not keys:
            raise PathError(f"{where!r} has no field {part!r}{_suggest(part, node)} (fields: {_names(node)})")
        for k in keys:
            yield from _walk(node[k], rest, trail + [k], labels + [str(k)], root)
    elif _is_named_list(node):
        names = [it["name"] for it in node]
        hits = [i for i, n in enumerate(names) if fnmatchcase(n, part)]
        if not hits and part.isdigit() and int(part) < len(node):
            hits = [int(part)]
        if not hits:
            raise PathError(f"{where!r} has no item named {part!r}{_suggest(part, names)} (names: {_names(names)})")
        for i in hits:
            yield from _walk(node[i], rest, trail + [i], labels + [names[i]], root)
    elif isinstance(node, list):
        aliases = _list_aliases(tuple(trail), root)
        hits = [i for i in range(len(node)) if fnmatchcase(str(i), part)]
        if not hits and aliases is not None and len(aliases) == len(node):
            hits = [i for i, n in enumerate(aliases) if fnmatchcase(n, part)]
        if not hits:
            also = f" or one of {_names(aliases)}" if aliases else ""
            raise PathError(f"{where!r} is a list of {len(node)} items: give an index 0-{len(node) - 1}"
                            f"{also}, got {part!r}")
        for i in hits:
            yield from _walk(node[i], rest, trail + [i], labels + [str(i)], root)
    else:
        raise PathError(f"{where!r} is a value ({node!r}), it has no field {part!r}")


def resolve(path: str, model_dict: dict, joint_names=()) -> list[Target]:
    """The concrete targets of ``path`` (see the module docstring); raises
    :class:`PathError` when it matches nothing.

    >>> resolve("kp.elbow", {}, joint_names=("shoulder", "elbow"))
    [Target(kind='run', keys=('kp', 1), label='kp.elbow')]
    >>> resolve("moment_arms.elbow.m2", {"joints": [{"name": "shoulder"}, {"name": "elbow"}],
    ...         "muscles": [{"name": "m1"}, {"name": "m2"}], "moment_arms": [[1, 2], [3, 4]]})[0].keys
    ('moment_arms', 1, 1)
    """
    if not isinstance(path, str) or not path.strip() or any(not p for p in path.split(".")):
        raise PathError(f"a parameter path must be dotted names such as 'alpha' or "
                        f"'muscles.m3_elbow_flexor.fo', got {path!r}")
    parts = path.split(".")
    head = parts[0]
    if head in SHARED_KEYS:
        raise PathError(f"{head!r} must be the same for every run of a sweep (one compiled batch "
                        f"shares one time grid): set it in [run], not in [parameters]")
    if head in RUN_KEYS:
        if len(parts) == 1:
            return [Target("run", (head,), head)]
        if head not in PER_JOINT_KEYS or len(parts) != 2:
            raise PathError(f"run setting {head!r} has no parts: use {head!r}"
                            + (f" or {head}.<joint>" if head in PER_JOINT_KEYS else ""))
        joints = list(joint_names)
        j = joints.index(parts[1]) if parts[1] in joints else (
            int(parts[1]) if parts[1].isdigit() and int(parts[1]) < len(joints) else None)
        if j is None:
            raise PathError(f"{path!r}: no joint {parts[1]!r}{_suggest(parts[1], joints)} "
                            f"(joints: {_names(joints)}, or an index 0-{len(joints) - 1})")
        return [Target("run", (head, j), f"{head}.{joints[j]}")]
    if head not in model_dict and not any(fnmatchcase(str(k), head) for k in model_dict):
        known = list(RUN_KEYS) + [str(k) for k in model_dict]
        raise PathError(f"unknown parameter {path!r}{_suggest(head, known)}: not a run setting "
                        f"({', '.join(RUN_KEYS)}) nor a field of the model file ({_names(model_dict)})")
    targets = list(_walk(model_dict, parts, [], [], model_dict))
    return targets


def apply_model_changes(model_dict: dict, changes) -> dict:
    """A copy of ``model_dict`` with ``changes`` (pairs of model-target ``keys``
    and value) applied; the input is not modified.

    >>> d = {"muscles": [{"name": "m1", "fo": 1.0}]}
    >>> apply_model_changes(d, [(("muscles", 0, "fo"), 5.0)]), d["muscles"][0]["fo"]
    ({'muscles': [{'name': 'm1', 'fo': 5.0}]}, 1.0)
    """
    import copy

    out = copy.deepcopy(model_dict)
    for keys, value in changes:
        node = out
        for k in keys[:-1]:
            node = node[k]
        node[keys[-1]] = value
    return out
