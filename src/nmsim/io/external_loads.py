"""OpenSim's ExternalLoads: measured forces (ground reactions) applied to a model's bodies.

An ExternalLoads XML file (OpenSim 4.6, ``ExternalLoads`` with ``ExternalForce``
objects) names, for each force, the body it is ``applied_to_body``, the frames its
force (``force_expressed_in_body``) and point (``point_expressed_in_body``) are
expressed in ("ground" or a body), and the identifiers of its columns in the data
file (``force_identifier`` + ``x``/``y``/``z``, likewise point and torque); the
``datafile`` (``.mot``/``.sto``) is found next to the XML. They are applied as
OpenSim 4.6 applies them (opensim-core ``ExternalForce``):

- each column is a function of time: an interpolating cubic spline through all the
  samples (OpenSim's ``GCVSpline(3, ...)`` with zero error variance, a natural
  spline: no smoothing), linear for 2-3 samples, constant for one; the data are
  never filtered;
- at time t and pose q, the force F (N) and torque T (N m) are re-expressed in
  ground from their frame; the point (m) is where the point, fixed in its frame at
  that instant, is; F acts at that point of the applied body and T is a free torque
  on it. Their generalized forces are the virtual work ``J_p^T F + J_w^T T``
  (:meth:`nmsim.Model.wrench_forces`).

A force with no point identifier acts at the applied body's origin; with no
torque identifier it has no torque. A disabled force (``isDisabled``) is left out.
A missing file, body or column is a one-line :class:`ExternalLoadsError` naming
the file and the identifier.

>>> loads = read_external_loads(GRF_XML)                   # doctest: +SKIP
>>> [f.body for f in loads.forces]                         # doctest: +SKIP
['calcn_r', 'calcn_l']
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nmsim.errors import InputFileError, InputFileNotFoundError

__all__ = ["ExternalForce", "ExternalLoads", "ExternalLoadsError", "read_external_loads"]

GROUND = "ground"


class ExternalLoadsError(InputFileError):
    """An ExternalLoads XML file or its data file is malformed, or does not fit the model:
    one line naming the file and the force or identifier."""


@dataclass(frozen=True)
class ExternalForce:
    """One ExternalForce: ``name``, ``body`` (applied to), ``force_frame`` and
    ``point_frame`` (a body name or ``"ground"``), and its data: ``force`` (nt, 3) N,
    ``point`` (nt, 3) m or None (the body's origin), ``torque`` (nt, 3) N m or None,
    sampled at the loads' ``time``."""

    name: str
    body: str
    force_frame: str
    point_frame: str
    force: np.ndarray
    point: np.ndarray | None
    torque: np.ndarray | None


def _interpolant(time, values):
    """OpenSim's ExternalForce function of time for each column of values (nt, k)."""
    from scipy.interpolate import CubicSpline, interp1d

    if time.size == 1:
        v = values[0].copy()
        return lambda t: np.broadcast_to(v, np.shape(t) + v.shape).copy()
    if time.size <= 3:
        return interp1d(time, values, axis=0, fill_value="extrapolate", assume_sorted=True)
    return CubicSpline(time, values, axis=0, bc_type="natural")


class ExternalLoads:
    """The external forces of an ExternalLoads file, functions of time; ``source`` (the
    XML) and ``datafile`` (the data) for messages and attrs; ``time`` (s) the data's samples."""

    def __init__(self, forces, time, *, source: str = "", datafile: str = "", offset: float = 0.0):
        self.offset = float(offset)
        self.forces = tuple(forces)
        self.time = np.asarray(time, dtype=float)
        self.source, self.datafile = str(source), str(datafile)
        self._fn = []
        for f in self.forces:
            cols = [f.force] + [a for a in (f.point, f.torque) if a is not None]
            self._fn.append(_interpolant(self.time, np.concatenate(cols, axis=1)))

    def __repr__(self) -> str:
        shift = f", shifted {self.offset:g} s" if self.offset else ""
        return (f"ExternalLoads({[f.name for f in self.forces]}, {self.time.size} samples "
                f"over [{self.time[0]:g}, {self.time[-1]:g}] s, from {self.source!r}{shift})")

    def shifted(self, offset: float) -> "ExternalLoads":
        """The same loads on a clock ``offset`` s behind the data's: ``shifted(0.6).sample([0])``
        is the data at 0.6 s (a run that starts at 0.6 s of the motion, as :func:`nmsim.track`)."""
        return ExternalLoads(self.forces, self.time, source=self.source, datafile=self.datafile,
                             offset=self.offset + float(offset))

    @property
    def names(self) -> tuple:
        return tuple(f.name for f in self.forces)

    def sample(self, times):
        """``[(F (nt, 3) N, P (nt, 3) m or None, T (nt, 3) N m or None)]`` per force at
        ``times`` (s), in each force's own frames; held at the end values outside the data."""
        t = np.clip(np.asarray(times, dtype=float) + self.offset, self.time[0], self.time[-1])
        out = []
        for f, fn in zip(self.forces, self._fn):
            v = np.asarray(fn(t), dtype=float).reshape(t.size, -1)
            k = 3
            P = T = None
            if f.point is not None:
                P, k = v[:, k:k + 3], k + 3
            if f.torque is not None:
                T = v[:, k:k + 3]
            out.append((v[:, :3], P, T))
        return out

    def values(self, t: float):
        """``[(F (3,) N, P (3,) m or None, T (3,) N m or None)]`` per force at time t (s),
        in each force's own frames (the data, interpolated)."""
        out = []
        for f, fn in zip(self.forces, self._fn):
            v = np.asarray(fn(float(t) + self.offset), dtype=float)
            k = 3
            P = T = None
            if f.point is not None:
                P, k = v[k:k + 3], k + 3
            if f.torque is not None:
                T = v[k:k + 3]
            out.append((v[:3], P, T))
        return out

    def generalized_forces_at(self, model, times, q) -> np.ndarray:
        """The loads' generalized forces (len(times), n_coordinates), N m or N, at each of
        ``times`` (s) and its row of the independent ``q`` (len(times), n): the compiled
        loop of :func:`nmsim.skeleton.forces.load_forces_frames` over the data sampled at
        once; the same as :meth:`generalized_forces` frame by frame."""
        from nmsim.simulation.data import pack_loads
        from nmsim.skeleton.forces import load_forces_frames
        from nmsim.skeleton.reduction import make_reduction_workspace

        try:
            data, info = pack_loads(model, self, times)
        except ValueError as exc:
            raise ExternalLoadsError(f"{self.source}: {exc}") from None
        q = np.ascontiguousarray(q, dtype=float).reshape(len(times), model.n_coordinates)
        out = np.zeros_like(q)
        status = load_forces_frames(model.tree, model.reduction.reduction, data, info, q, out,
                                    make_reduction_workspace(model.tree))
        if status != 0:
            from nmsim.skeleton.tree import TREE_STATUS_REASON

            raise ValueError(f"external loads: {TREE_STATUS_REASON[status]}")
        return out

    def check_model(self, model) -> None:
        """Every body and frame the loads name is one of ``model``'s frames
        (:attr:`nmsim.Model.frame_names`), else a one-line :class:`ExternalLoadsError`."""
        names = model.frame_names
        for f in self.forces:
            for what, frame in (("applied_to_body", f.body), ("force_expressed_in_body", f.force_frame),
                                ("point_expressed_in_body", f.point_frame)):
                if frame not in names:
                    raise ExternalLoadsError(f"{self.source}: ExternalForce {f.name!r}: {what} {frame!r} is not a "
                                             f"body of model {model.name!r} (its frames: {', '.join(names)})")

    def generalized_forces(self, model, t: float, q) -> np.ndarray:
        """The loads' generalized forces (n_coordinates,) N m or N on ``model`` at time t
        (s) and the independent q (rad or m): the sum over forces of
        :meth:`nmsim.Model.wrench_forces`, frames as OpenSim applies them (module docstring)."""
        tau = np.zeros(model.n_coordinates)
        for f, (F, P, T) in zip(self.forces, self.values(t)):
            if f.force_frame != GROUND:       # force and torque re-expressed in ground
                R = model.frame_pose(q, f.force_frame)[0]
                F = R @ F
                T = None if T is None else R @ T
            if P is None:
                tau += model.wrench_forces(q, f.body, np.zeros(3), F, T)
            elif f.point_frame == GROUND:
                tau += model.wrench_forces(q, f.body, P, F, T, point_in_ground=True)
            elif f.point_frame == f.body:
                tau += model.wrench_forces(q, f.body, P, F, T)
            else:
                tau += model.wrench_forces(q, f.body, model.point_position(q, f.point_frame, P), F, T,
                                           point_in_ground=True)
        return tau


def _text(el, tag, default=""):
    child = el.find(tag)
    return default if child is None or child.text is None else child.text.strip()


def read_external_loads(path, datafile=None) -> ExternalLoads:
    """Read an OpenSim ExternalLoads XML file and its data file (``datafile``
    overrides the XML's ``<datafile>``, which is relative to the XML's folder).
    Returns :class:`ExternalLoads`; raises :class:`ExternalLoadsError` (one line:
    the file and the force or identifier) or ``InputFileNotFoundError``."""
    from nmsim.errors import MotionFileError
    from nmsim.io.opensim_files import read_table

    path = Path(path)
    if not path.is_file():
        raise InputFileNotFoundError(f"external loads file {os.fspath(path)!r} does not exist or is not a file")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ExternalLoadsError(f"{path}: not an XML file: {exc}") from None
    el = root if root.tag == "ExternalLoads" else root.find("ExternalLoads")
    if el is None:
        raise ExternalLoadsError(f"{path}: no <ExternalLoads> element (is it an OpenSim external loads file?)")
    if datafile is None:
        name = _text(el, "datafile")
        if not name:
            raise ExternalLoadsError(f"{path}: <datafile> is empty; give the data file (datafile=)")
        datafile = path.parent / name
    datafile = Path(datafile)
    if not datafile.is_file():
        raise InputFileNotFoundError(f"{path}: its data file {os.fspath(datafile)!r} does not exist")
    try:
        table = read_table(datafile)
    except MotionFileError as exc:
        raise ExternalLoadsError(f"{path}: data file: {exc}") from None
    labels = set(table.labels)
    forces = []
    objects = el.find("objects")
    for ef in ([] if objects is None else objects.findall("ExternalForce")):
        name = ef.get("name", "")
        if _text(ef, "isDisabled", "false").lower() == "true":
            continue
        body = _text(ef, "applied_to_body")
        if not body:
            raise ExternalLoadsError(f"{path}: ExternalForce {name!r} has no applied_to_body")

        def columns(kind, required):
            ident = _text(ef, f"{kind}_identifier")
            if not ident:
                if required:
                    raise ExternalLoadsError(f"{path}: ExternalForce {name!r} has no {kind}_identifier")
                return None
            want = [ident + a for a in "xyz"]
            missing = [w for w in want if w not in labels]
            if missing:
                raise ExternalLoadsError(f"{path}: ExternalForce {name!r}: {kind}_identifier {ident!r}: data file "
                                         f"{datafile} has no column {missing[0]!r}")
            data = np.stack([table.column(w) for w in want], axis=1)
            bad = np.flatnonzero(~np.isfinite(data).all(axis=1))
            if bad.size:
                raise ExternalLoadsError(f"{datafile}:{table.line_of(int(bad[0]))}: {kind}_identifier {ident!r} of "
                                         f"ExternalForce {name!r} is not finite at t = {table.time[bad[0]]:g} s")
            return data

        forces.append(ExternalForce(name=name, body=body,
                                    force_frame=_text(ef, "force_expressed_in_body", GROUND) or GROUND,
                                    point_frame=_text(ef, "point_expressed_in_body", GROUND) or GROUND,
                                    force=columns("force", True), point=columns("point", False),
                                    torque=columns("torque", False)))
    if not forces:
        raise ExternalLoadsError(f"{path}: no enabled ExternalForce")
    return ExternalLoads(forces, table.time, source=str(path), datafile=str(datafile))
