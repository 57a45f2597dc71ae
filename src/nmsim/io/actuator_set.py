"""OpenSim actuator-set files: the reserve and residual actuators of CMC's and SO's setups.

An OpenSim ``ForceSet`` XML file (``gait10dof_Reserve_Actuators.xml``) of
``CoordinateActuator``, ``PointActuator`` and ``TorqueActuator`` objects becomes a list of
:class:`nmsim.skeleton.forces.Actuator`, read without OpenSim (their properties, OpenSim
4.6's defaults where a property is absent: control bounds -inf/inf, ``point_is_global``
false, ``force_is_global`` false, ``torque_is_global`` true, ``optimal_force`` 1).
Add them to a model for one run with ``model.replace(actuators=[*model.actuators, *extra])``
or the ``actuators=`` argument of :func:`nmsim.static_optimization` and :func:`nmsim.track`
(``--actuators FILE.xml`` on the command line). A disabled actuator (``isDisabled``,
``appliesForce`` false) is left out; any other force class is refused in one line
naming the file and the object.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

from nmsim.errors import InputFileError, InputFileNotFoundError

__all__ = ["ActuatorSetError", "read_actuator_set", "ACTUATOR_CLASSES"]

#: The classes read, and the Actuator type each becomes.
ACTUATOR_CLASSES = {"CoordinateActuator": "coordinate", "PointActuator": "point", "TorqueActuator": "torque"}


class ActuatorSetError(InputFileError):
    """An actuator-set file is malformed or holds a class nmsim does not read: one line."""


def _num(path, name, el, tag, default):
    child = el.find(tag)
    if child is None or child.text is None or not child.text.strip():
        return default
    text = child.text.strip()
    try:
        return float({"inf": "inf", "-inf": "-inf"}.get(text.lower(), text))
    except ValueError:
        raise ActuatorSetError(f"{path}: {name}: <{tag}> must be a number, got {text!r}") from None


def _vec(path, name, el, tag, default):
    child = el.find(tag)
    if child is None or child.text is None or not child.text.strip():
        return default
    parts = child.text.split()
    try:
        v = tuple(float(x) for x in parts)
    except ValueError:
        v = ()
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise ActuatorSetError(f"{path}: {name}: <{tag}> must be 3 numbers, got {child.text.strip()!r}")
    return v


def _flag(el, tag, default):
    child = el.find(tag)
    if child is None or child.text is None or not child.text.strip():
        return default
    return child.text.strip().lower() == "true"


def _body(el, tag):
    """A body property: a name, or a socket path (``/bodyset/pelvis``, ``/ground``)."""
    child = el.find(tag)
    text = "" if child is None or child.text is None else child.text.strip()
    return text.rsplit("/", 1)[-1]


def read_actuator_set(path) -> list:
    """The :class:`~nmsim.skeleton.forces.Actuator` s of an OpenSim actuator-set file
    (module docstring). Raises :class:`ActuatorSetError` or ``InputFileNotFoundError``."""
    from nmsim.skeleton.forces import Actuator

    path = Path(path)
    if not path.is_file():
        raise InputFileNotFoundError(f"actuator file {os.fspath(path)!r} does not exist or is not a file")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ActuatorSetError(f"{path}: not an XML file: {exc}") from None
    fs = root if root.tag == "ForceSet" else root.find("ForceSet")
    objects = None if fs is None else fs.find("objects")
    if objects is None:
        raise ActuatorSetError(f"{path}: no <ForceSet><objects> (is it an OpenSim actuator-set file?)")
    out = []
    for el in objects:
        if not isinstance(el.tag, str):
            continue                                   # comments
        name = el.get("name", "")
        if el.tag not in ACTUATOR_CLASSES:
            raise ActuatorSetError(f"{path}: {el.tag} {name!r} is not supported (nmsim reads "
                                   f"{', '.join(ACTUATOR_CLASSES)})")
        if _flag(el, "isDisabled", False) or not _flag(el, "appliesForce", True):
            continue
        kind = ACTUATOR_CLASSES[el.tag]
        common = dict(optimal_force=_num(path, name, el, "optimal_force", 1.0),
                      min_control=_num(path, name, el, "min_control", -math.inf),
                      max_control=_num(path, name, el, "max_control", math.inf), type=kind)
        try:
            if kind == "coordinate":
                coord = _body(el, "coordinate")
                if not coord:
                    raise ValueError(f"actuator {name!r}: no <coordinate>")
                out.append(Actuator(name, coord, **common))
            elif kind == "point":
                out.append(Actuator(name, "", body=_body(el, "body"), point=_vec(path, name, el, "point", (0, 0, 0)),
                                    point_is_global=_flag(el, "point_is_global", False),
                                    direction=_vec(path, name, el, "direction", (1, 0, 0)),
                                    force_is_global=_flag(el, "force_is_global", False), **common))
            else:
                out.append(Actuator(name, "", body=_body(el, "bodyA"), body_b=_body(el, "bodyB") or "ground",
                                    direction=_vec(path, name, el, "axis", (0, 0, 1)),
                                    force_is_global=_flag(el, "torque_is_global", True), **common))
        except ValueError as exc:
            raise ActuatorSetError(f"{path}: {exc}") from None
    return out
