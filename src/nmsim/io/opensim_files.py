"""OpenSim motion and storage files (``.mot``, ``.sto``) in and out, and motion CSVs.

Reading
    :func:`read_sto` parses a file as it is (header, labels, numbers);
    :func:`read_motion` maps its columns onto a model's joints and muscles and
    converts degrees to radians. A column names a joint ``j`` whose OpenSim
    coordinate is ``c`` (``coordinates={j: c}``, default ``c = j``; an OpenSim
    import names each joint after its coordinate) in any of these spellings:

    ============================  =====================================
    quantity                      labels accepted
    ============================  =====================================
    angle (rad)                   ``/jointset/<any>/<c or j>/value``, ``c``, ``j``
    angular speed (rad/s)         ``/jointset/<any>/<c or j>/speed``, ``c_u``, ``j_u``
    activation (-)                ``/forceset/<m>/activation``, ``m.activation``
    fiber length (m)              ``/forceset/<m>/fiber_length``, ``m.fiber_length``
    per-muscle value              ``/forceset/<m>``, ``m`` (controls, Static
                                  Optimization activations or forces)
    ============================  =====================================

    Angles and speeds are converted from degrees when the file is in degrees:
    ``inDegrees=yes``, or the line ``Angles are in degrees.``, or (as OpenSim
    does) an unversioned ``.mot`` file without either. Muscle columns and
    unmapped columns are never converted.

Writing
    :func:`write_states`, :func:`write_controls` and :func:`write_forces`
    write an nmsim result (:func:`nmsim.simulate`) as OpenSim 4.x ``.sto``
    files (``version=1``, ``inDegrees=no``, ``%.17g``: a write-read round trip
    is exact) that ``opensim.TimeSeriesTable``, ``opensim.Storage`` and
    ``opensim.StatesTrajectory.createFromStatesTable`` load.

Errors are :class:`nmsim.errors.MotionFileError`, one line ``FILE:LINE: ...``.

>>> import io, tempfile, os
>>> text = "demo\\nversion=1\\nnRows=2\\nnColumns=2\\ninDegrees=yes\\nendheader\\ntime\\tr_elbow_flex\\n0\\t90\\n1\\t180\\n"
>>> p = os.path.join(tempfile.mkdtemp(), "demo.mot"); _ = open(p, "w").write(text)
>>> tab = read_sto(p)
>>> tab.labels, tab.in_degrees, tab.data[:, 0].tolist()
(('r_elbow_flex',), True, [90.0, 180.0])
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nmsim.errors import MotionFileError

#: Header keys whose value must be an integer (OpenSim's ``Storage::parseHeaders`` spellings).
_INT_KEYS = {"version", "nRows", "nr", "datarows", "nColumns", "nc", "datacolumns"}
_ROW_KEYS = ("nRows", "nr", "datarows")
_COL_KEYS = ("nColumns", "nc", "datacolumns")
#: Digits written: ``%.17g`` round-trips every double exactly.
NUMBER_FORMAT = "%.17g"

_PATH_VALUE = re.compile(r"^/jointset/([^/]+)/([^/]+)/(value|speed)$")
_PATH_MUSCLE = re.compile(r"^/forceset/([^/]+)/(activation|fiber_length)$")
_PATH_ACTUATOR = re.compile(r"^/forceset/([^/]+)$")


@dataclass(frozen=True, eq=False)
class StoTable:
    """An OpenSim file as written: ``name`` (first header line), ``metadata``
    (the header's ``key=value`` pairs, strings), ``in_degrees``, ``labels`` (the
    columns after ``time``), ``time`` (s, strictly increasing) and ``data``
    (``(len(time), len(labels))``, the file's units); ``path``,
    ``label_line``/``first_data_line`` and ``data_lines`` (each row's line;
    all 1-based) for messages."""

    path: str
    name: str
    metadata: dict
    in_degrees: bool
    labels: tuple
    time: np.ndarray
    data: np.ndarray
    label_line: int = 0
    first_data_line: int = 0
    data_lines: tuple = ()

    def line_of(self, row: int) -> int:
        """The file's line (1-based) of data row ``row`` (0-based)."""
        return self.data_lines[row] if row < len(self.data_lines) else self.first_data_line + row

    def column(self, label: str) -> np.ndarray:
        """The column ``label`` (a ``KeyError`` lists the labels)."""
        try:
            return self.data[:, self.labels.index(label)]
        except ValueError:
            raise KeyError(f"{self.path} has no column {label!r}; its columns are {list(self.labels)}") from None


def _float(path, lineno, token, what):
    try:
        return float(token)
    except ValueError:
        raise MotionFileError(path, lineno, f"{what} is not a number: {token!r}") from None


def _parse_rows(path, lines, start, labels):
    """The numeric rows ``lines[start:]`` (blank lines skipped) as (line numbers, array)."""
    width = len(labels) + 1
    numbers = [i + 1 for i in range(start, len(lines)) if lines[i].strip()]
    if not numbers:
        return numbers, np.empty((0, width))
    try:        # the common case in one go (numpy's C parser); a bad row is then found and named below
        data = np.loadtxt([lines[n - 1] for n in numbers], dtype=float, comments=None, ndmin=2)
        if data.shape == (len(numbers), width):
            return numbers, data
    except ValueError:
        pass
    rows, numbers = [], []
    for i in range(start, len(lines)):
        tokens = lines[i].split()
        if not tokens:
            continue
        if len(tokens) != width:
            raise MotionFileError(path, i + 1, f"row has {len(tokens)} values, the labels name {width} columns")
        rows.append([_float(path, i + 1, tok, f"column {labels[k - 1] if k else 'time'!r}")
                     for k, tok in enumerate(tokens)])
        numbers.append(i + 1)
    return numbers, np.array(rows, dtype=float).reshape(len(rows), width)


def _check_time(path, line_numbers, time):
    bad = np.flatnonzero(~np.isfinite(time))
    if bad.size:
        raise MotionFileError(path, line_numbers[bad[0]], f"time is not finite: {time[bad[0]]}")
    steps = np.diff(time)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0)) + 1
        raise MotionFileError(path, line_numbers[k], f"time must increase: {time[k]!r} follows {time[k - 1]!r}")


#: Two rows at the same time whose values agree to this (relative, and absolute near 0) are one sample.
REPEAT_TOL = 1e-9


def _drop_repeated_rows(path, rows, numbers):
    """A row that repeats the row before it (the same time, every value within
    :data:`REPEAT_TOL` relative and absolute: OpenSim's RRA writes its last row twice,
    the second time rounded in the 10th decimal) is dropped, with a warning naming the
    lines; a repeated time with other values stays an error (:func:`_check_time`)."""
    if rows.shape[0] < 2:
        return rows, numbers
    a, b = rows[1:], rows[:-1]
    same = (a[:, 0] == b[:, 0]) & np.all(np.abs(a - b) <= REPEAT_TOL * (1.0 + np.abs(b)), axis=1)
    if not same.any():
        return rows, numbers
    import warnings

    drop = np.flatnonzero(same) + 1
    lines = ", ".join(str(numbers[i]) for i in drop[:3]) + (" ..." if drop.size > 3 else "")
    warnings.warn(f"{path}: dropped {drop.size} row(s) that repeat the row before (the same time, values "
                  f"within {REPEAT_TOL:g}: line {lines})", stacklevel=3)
    keep = np.ones(rows.shape[0], dtype=bool)
    keep[drop] = False
    return rows[keep], [n for n, k in zip(numbers, keep) if k]


def read_sto(path) -> StoTable:
    """Read an OpenSim ``.mot``/``.sto`` file (versions 0 and 1, or a SIMM motion
    header) without interpreting its columns; see :class:`StoTable`.

    The header ends at ``endheader``; ``nRows``/``nColumns`` (or ``nr``/``nc``,
    ``datarows``/``datacolumns``), when present, must match the file, and
    ``inDegrees`` must be ``yes`` or ``no``. The first label is ``time``.
    Raises :class:`~nmsim.errors.MotionFileError` naming the file and line.
    """
    shown = os.fspath(path)
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        from nmsim.errors import InputFileNotFoundError

        raise InputFileNotFoundError(f"{shown}: no such file") from None
    except OSError as exc:
        raise MotionFileError(shown, None, f"cannot read: {exc.strerror or exc}") from None
    lines = text.splitlines()
    meta, name, version, degrees = {}, "", 0, None
    end = None
    for i, raw in enumerate(lines):
        line = raw.strip()
        if not line:
            continue
        if line == "endheader":
            end = i
            break
        m = re.match(r"^([A-Za-z_][A-Za-z0-9_]*)\s*=\s*(.*)$", line)
        if i == 0 and not m:
            name = line
            continue
        if m:
            key, value = m.group(1), m.group(2).strip()
            if key in _INT_KEYS:
                try:
                    meta[key] = int(value)
                except ValueError:
                    raise MotionFileError(shown, i + 1, f"{key} must be an integer, got {value!r}") from None
                if key == "version":
                    version = meta[key]
            elif key == "inDegrees":
                if value.lower() not in ("yes", "y", "no", "n"):
                    raise MotionFileError(shown, i + 1, f"inDegrees must be yes or no, got {value!r}")
                degrees = value.lower() in ("yes", "y")
                meta[key] = value
            else:
                meta[key] = value
            continue
        words = line.split(None, 1)   # SIMM style "datarows 121"
        if words[0] in _INT_KEYS and len(words) == 2:
            try:
                meta[words[0]] = int(words[1])
            except ValueError:
                raise MotionFileError(shown, i + 1, f"{words[0]} must be an integer, got {words[1]!r}") from None
        elif line == "Angles are in degrees." and degrees is None:
            degrees = True
        elif line == "Angles are in radians." and degrees is None:
            degrees = False
    if end is None:
        raise MotionFileError(shown, len(lines) or None, "no 'endheader' line: not an OpenSim .mot/.sto file")
    if degrees is None:   # OpenSim: unversioned .mot files (SIMM's) are in degrees
        degrees = version < 1 and shown.lower().endswith(".mot")
    k = end + 1
    while k < len(lines) and not lines[k].strip():
        k += 1
    if k == len(lines):
        raise MotionFileError(shown, end + 1, "no column labels after 'endheader'")
    labels = lines[k].split("\t") if "\t" in lines[k] else lines[k].split()
    labels = [s.strip() for s in labels if s.strip()]
    if labels[0].lower() != "time":
        raise MotionFileError(shown, k + 1, f"the first column must be 'time', got {labels[0]!r}")
    seen = set()
    for lab in labels:
        if lab in seen:
            raise MotionFileError(shown, k + 1, f"column {lab!r} appears twice")
        seen.add(lab)
    labels = tuple(labels[1:])
    numbers, rows = _parse_rows(shown, lines, k + 1, labels)
    ncol = next((meta[c] for c in _COL_KEYS if c in meta), None)
    if ncol is not None and ncol != len(labels) + 1:
        line_of = next(i for i, s in enumerate(lines) if re.match(rf"^\s*({'|'.join(_COL_KEYS)})\b", s)) + 1
        raise MotionFileError(shown, line_of, f"header says {ncol} columns, the labels name {len(labels) + 1}")
    nrow = next((meta[r] for r in _ROW_KEYS if r in meta), None)
    if nrow is not None and nrow != rows.shape[0]:
        line_of = next(i for i, s in enumerate(lines) if re.match(rf"^\s*({'|'.join(_ROW_KEYS)})\b", s)) + 1
        raise MotionFileError(shown, line_of, f"header says {nrow} rows, the file has {rows.shape[0]} (truncated?)")
    if rows.shape[0] == 0:
        raise MotionFileError(shown, k + 1, "no data rows")
    rows, numbers = _drop_repeated_rows(shown, rows, numbers)
    _check_time(shown, numbers, rows[:, 0])
    return StoTable(shown, name, meta, bool(degrees), labels, rows[:, 0].copy(), rows[:, 1:].copy(),
                    label_line=k + 1, first_data_line=numbers[0], data_lines=tuple(numbers))


def read_csv(path) -> StoTable:
    """A motion CSV: a header row ``time,<joint>,...`` then numbers (rad); the
    same checks and errors as :func:`read_sto` (``in_degrees`` is false)."""
    import csv

    shown = os.fspath(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        from nmsim.errors import InputFileNotFoundError

        raise InputFileNotFoundError(f"{shown}: no such file") from None
    rows = list(csv.reader(text.splitlines()))
    first = next((i for i, r in enumerate(rows) if any(c.strip() for c in r)), None)
    if first is None:
        raise MotionFileError(shown, None, "empty file")
    labels = [c.strip() for c in rows[first]]
    if labels[0].lower() != "time":
        raise MotionFileError(shown, first + 1, f"the first column must be 'time', got {labels[0]!r}")
    if len(set(labels)) != len(labels):
        dup = next(x for x in labels if labels.count(x) > 1)
        raise MotionFileError(shown, first + 1, f"column {dup!r} appears twice")
    numbers, data = [], []
    for i in range(first + 1, len(rows)):
        r = rows[i]
        if not any(c.strip() for c in r):
            continue
        if len(r) != len(labels):
            raise MotionFileError(shown, i + 1, f"row has {len(r)} values, the header names {len(labels)} columns")
        data.append([_float(shown, i + 1, c.strip(), f"column {labels[k]!r}") for k, c in enumerate(r)])
        numbers.append(i + 1)
    if not data:
        raise MotionFileError(shown, first + 1, "no data rows")
    arr = np.array(data, dtype=float)
    _check_time(shown, numbers, arr[:, 0])
    return StoTable(shown, Path(shown).stem, {}, False, tuple(labels[1:]), arr[:, 0].copy(), arr[:, 1:].copy(),
                    label_line=first + 1, first_data_line=numbers[0], data_lines=tuple(numbers))


def read_table(path) -> StoTable:
    """:func:`read_csv` for ``.csv``, else :func:`read_sto`."""
    return read_csv(path) if os.fspath(path).lower().endswith(".csv") else read_sto(path)


# ------------------------------------------------------------------ mapping
def classify_label(label: str):
    """``(kind, name)`` of a column label: kind ``"value"``, ``"speed"``,
    ``"activation"``, ``"fiber_length"``, ``"actuator"`` (``/forceset/<m>``) or
    ``"plain"`` (a bare name: a coordinate or a muscle, decided by the model).

    >>> classify_label("/jointset/r_elbow/r_elbow_flex/speed"), classify_label("TRIlong.activation")
    (('speed', 'r_elbow_flex'), ('activation', 'TRIlong'))
    """
    m = _PATH_VALUE.match(label)
    if m:
        return m.group(3), m.group(2)
    m = _PATH_MUSCLE.match(label)
    if m:
        return m.group(2), m.group(1)
    m = _PATH_ACTUATOR.match(label)
    if m:
        return "actuator", m.group(1)
    for suffix in ("activation", "fiber_length"):
        if label.endswith("." + suffix):
            return suffix, label[: -len(suffix) - 1]
    return "plain", label


def _coordinate_name(path_or_name: str) -> str:
    return path_or_name.rstrip("/").split("/")[-1]


def coordinate_paths(osim_file) -> dict:
    """``{coordinate name: "/jointset/<joint>/<coordinate>"}`` of every
    coordinate of an OpenSim model file (``.osim``), read from its XML; pass
    it as ``coordinates=`` to :func:`write_states` (an OpenSim import names
    each nmsim joint after its coordinate).

    >>> coordinate_paths("/work/shared/opensim/arm26/arm26.osim")  # doctest: +SKIP
    {'r_shoulder_elev': '/jointset/r_shoulder/r_shoulder_elev', 'r_elbow_flex': '/jointset/r_elbow/r_elbow_flex'}
    """
    import xml.etree.ElementTree as ET

    root = ET.parse(os.fspath(osim_file)).getroot()
    out = {}
    for jointset in root.iter("JointSet"):
        for objects in jointset.findall("objects"):
            for joint in objects:
                jname = joint.get("name")
                for coord in joint.iter("Coordinate"):
                    out[coord.get("name")] = f"/jointset/{jname}/{coord.get('name')}"
    return out


def _resolve_model(model):
    if model is None:
        return None
    from nmsim.models.model import Model

    if isinstance(model, Model):
        return model
    from nmsim.models.loader import load_model

    return load_model(model)


def _joint_spellings(joint_names, coordinates):
    """{label: (kind, joint index)} for the joint columns a file may hold."""
    coordinates = dict(coordinates or {})
    unknown = set(coordinates) - set(joint_names)
    if unknown:
        raise ValueError(f"coordinates names joints the model does not have: {sorted(unknown)}; "
                         f"its joints are {list(joint_names)}")
    names = {}
    for j, jn in enumerate(joint_names):
        c = _coordinate_name(coordinates.get(jn, jn))
        for n in {jn, c}:
            names[n] = j
    return names


def _map_columns(table, joint_names, muscle_names, coordinates):
    """(mapping {label: (kind, index)}, unknown labels) for a table."""
    joints = _joint_spellings(joint_names, coordinates)
    muscles = {m: i for i, m in enumerate(muscle_names)}
    mapping, unknown = {}, []
    for lab in table.labels:
        kind, name = classify_label(lab)
        if kind in ("value", "speed") and name in joints:
            mapping[lab] = (kind, joints[name])
        elif kind in ("activation", "fiber_length", "actuator") and name in muscles:
            mapping[lab] = ("muscle_value" if kind == "actuator" else kind, muscles[name])
        elif kind == "plain" and name in joints:
            mapping[lab] = ("value", joints[name])
        elif kind == "plain" and name.endswith("_u") and name[:-2] in joints:
            mapping[lab] = ("speed", joints[name[:-2]])
        elif kind == "plain" and name in muscles:
            mapping[lab] = ("muscle_value", muscles[name])
        else:
            unknown.append(lab)
    return mapping, unknown


UNKNOWN_CHOICES = ("error", "ignore")


def read_motion(path, model, *, coordinates=None, unknown="error"):
    """Read a ``.mot``/``.sto``/``.csv`` file onto ``model``'s joints and
    muscles (a :class:`nmsim.Model`, built-in name or model file); returns an
    :class:`xarray.Dataset` with dims ``time``, ``joint``, ``muscle`` and the
    variables the file holds, in SI units: ``q`` (rad, or m for a translation: the
    coordinate ``units`` says which), ``qdot`` (rad/s or m/s),
    ``activation``, ``fiber_length`` (m) and ``muscle_value`` (a bare
    ``/forceset/<m>`` or ``<m>`` column: controls, Static Optimization's
    activations or forces; as written). A joint or muscle the file lacks is NaN.

    ``coordinates`` maps joint names to OpenSim coordinate names or paths
    (default: each joint is its coordinate). ``unknown="error"`` (default)
    refuses a column that matches nothing, naming it and the labels' line;
    ``"ignore"`` keeps the labels in ``attrs["ignored_columns"]``.
    A duplicate mapping (two columns for one joint's angle) is an error.
    """
    import xarray as xr

    table, m, arrays, unmatched, mapping = motion_arrays(path, model, coordinates=coordinates, unknown=unknown)
    spec = {"value": ("q", "joint", "rad", "joint angle"),
            "speed": ("qdot", "joint", "rad/s", "joint angular velocity"),
            "activation": ("activation", "muscle", "1", "muscle activation"),
            "fiber_length": ("fiber_length", "muscle", "m", "fiber length"),
            "muscle_value": ("muscle_value", "muscle", "", "per-muscle column (control, activation or force)")}
    data_vars = {}
    for kind, arr in arrays.items():
        var, dim, units, long_name = spec[kind]
        data_vars[var] = xr.DataArray(arr, dims=("time", dim), attrs={"units": units, "long_name": long_name})
    ds = xr.Dataset(data_vars, coords={"time": table.time, "joint": list(m.joint_names),
                                       "muscle": list(m.muscle_names)})
    ds.attrs.update(source_file=table.path, in_degrees=int(table.in_degrees),
                    ignored_columns=list(unmatched), columns=[f"{k}={v[0]}" for k, v in mapping.items()])
    from nmsim.io.dataset import add_coordinate_units

    return add_coordinate_units(ds, m.coordinate_units)


def _check_finite(table, label, column):
    """A coordinate column must hold a number in every row: a
    :class:`~nmsim.errors.MotionFileError` naming the line, the row and the column."""
    bad = np.flatnonzero(~np.isfinite(column))
    if bad.size:
        k = int(bad[0])
        more = f" (and {bad.size - 1} more row{'s' if bad.size > 2 else ''})" if bad.size > 1 else ""
        raise MotionFileError(table.path, table.line_of(k),
                              f"column {label!r} is {column[k]} in data row {k + 1} (t = {table.time[k]:g} s)"
                              f"{more}; a motion needs a finite value in every row")


def motion_arrays(path, model, *, coordinates=None, unknown="error"):
    """:func:`read_motion` without the Dataset (what the analyses need, without
    xarray's cost): ``(table, model, arrays, unmatched, mapping)``, ``arrays``
    keyed ``"value"`` (rad), ``"speed"`` (rad/s), ``"activation"``,
    ``"fiber_length"`` (m), ``"muscle_value"``, each (time x joint or muscle),
    NaN where the file has no column. A coordinate (angle or speed) that is
    not finite in some row is a :class:`~nmsim.errors.MotionFileError`."""
    if unknown not in UNKNOWN_CHOICES:
        raise ValueError(f"unknown must be one of {UNKNOWN_CHOICES}, got {unknown!r}")
    m = _resolve_model(model)
    table = read_table(path)
    mapping, unmatched = _map_columns(table, m.joint_names, m.muscle_names, coordinates)
    if unmatched and unknown == "error":
        more = f" (and {len(unmatched) - 1} more)" if len(unmatched) > 1 else ""
        raise MotionFileError(table.path, table.label_line,
                              f"column {unmatched[0]!r}{more} matches no joint or muscle of model {m.name!r} "
                              f"(joints {list(m.joint_names)}); pass unknown='ignore' to skip such columns")
    n = table.time.size
    shapes = {"value": m.n_joints, "speed": m.n_joints, "activation": m.n_muscles,
              "fiber_length": m.n_muscles, "muscle_value": m.n_muscles}
    arrays, seen = {}, {}
    scale = math.pi / 180.0 if table.in_degrees else 1.0
    units = m.coordinate_units
    for lab, (kind, idx) in mapping.items():
        if (kind, idx) in seen:
            raise MotionFileError(table.path, table.label_line,
                                  f"columns {seen[(kind, idx)]!r} and {lab!r} both give the same {kind}")
        seen[(kind, idx)] = lab
        arr = arrays.setdefault(kind, np.full((n, shapes[kind]), np.nan))
        col = table.column(lab)
        if kind in ("value", "speed"):
            _check_finite(table, lab, col)
        # inDegrees=yes converts the rotational coordinates only: a translation (pelvis_tx) stays in m
        arr[:, idx] = col * (scale if units[idx] == "rad" else 1.0) if kind in ("value", "speed") else col
    return table, m, arrays, unmatched, mapping


# ------------------------------------------------------------------ writing
def _format_table(name, labels, time, columns) -> str:
    """An OpenSim 4.x (``version=1``) storage text."""
    data = np.column_stack([time] + list(columns)) if columns else np.asarray(time)[:, None]
    head = [name, "version=1", f"nRows={data.shape[0]}", f"nColumns={data.shape[1]}", "inDegrees=no",
            "endheader", "\t".join(["time", *labels])]
    body = ["\t".join(NUMBER_FORMAT % v for v in row) for row in data]
    return "\n".join(head + body) + "\n"


def _write(path, text, force):
    from nmsim.io.safety import atomic_write

    def write(tmp):
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)

    return atomic_write(path, write, force=force)


def _need(ds, names, what):
    missing = [v for v in names if v not in ds]
    if missing:
        raise ValueError(f"the result has no {', '.join(missing)}: cannot write {what}")


def _result_model(ds, model):
    if model is not None:
        return _resolve_model(model)
    source = ds.attrs.get("model")
    if not source:
        raise ValueError("give model=...: the result does not carry its model (attrs['model'])")
    from nmsim.models.loader import model_from_text

    return model_from_text(source, origin="the result's attrs['model']")


def state_labels(joint_names, muscle_names, coordinates=None) -> list:
    """The 4.x state labels :func:`write_states` writes, in its order: per joint
    ``<path>/value`` then ``<path>/speed``, per muscle ``/forceset/<m>/activation``
    then ``/forceset/<m>/fiber_length``. ``coordinates`` maps a joint name to
    ``"/jointset/<joint>/<coordinate>"`` (:func:`coordinate_paths`) or to a
    coordinate name; default ``/jointset/<name>/<name>``.

    >>> state_labels(["r_elbow_flex"], ["BRA"], {"r_elbow_flex": "/jointset/r_elbow/r_elbow_flex"})
    ['/jointset/r_elbow/r_elbow_flex/value', '/jointset/r_elbow/r_elbow_flex/speed', '/forceset/BRA/activation', '/forceset/BRA/fiber_length']
    """
    coordinates = dict(coordinates or {})
    labels = []
    for jn in joint_names:
        p = coordinates.get(jn, jn)
        if not p.startswith("/"):
            p = f"/jointset/{p}/{p}" if p == jn else f"/jointset/{jn}/{p}"
        labels += [f"{p}/value", f"{p}/speed"]
    for mn in muscle_names:
        labels += [f"/forceset/{mn}/activation", f"/forceset/{mn}/fiber_length"]
    return labels


def write_states(ds, path, model=None, *, coordinates=None, force=False):
    """Write the states of an nmsim result ``ds`` as an OpenSim 4.x states file:
    ``q`` (rad), ``qdot`` (rad/s), ``activation`` and the fiber length
    ``fiber_length_norm * lo`` (m, ``lo`` the model's optimal fiber lengths),
    labelled by :func:`state_labels`. ``model`` defaults to the one the result
    carries (``attrs["model"]``); ``coordinates`` as in :func:`state_labels`.
    Returns the path written (atomically; ``force=True`` replaces a file).
    """
    _need(ds, ("q", "qdot", "activation", "fiber_length_norm"), "states")
    m = _result_model(ds, model)
    joints, muscles = [str(j) for j in ds.joint.values], [str(x) for x in ds.muscle.values]
    if list(m.muscle_names) != muscles:
        raise ValueError(f"the model's muscles {list(m.muscle_names)} are not the result's {muscles}")
    if coordinates is None:   # an imported model knows its OpenSim coordinate paths
        coordinates = dict((getattr(m, "provenance", None) or {}).get("coordinate_paths", {}))
    lo = np.asarray(m.lo, dtype=float)
    q, qd = np.asarray(ds.q.values, float), np.asarray(ds.qdot.values, float)
    a, lm = np.asarray(ds.activation.values, float), np.asarray(ds.fiber_length_norm.values, float) * lo
    cols = []
    for j in range(len(joints)):
        cols += [q[:, j], qd[:, j]]
    for i in range(len(muscles)):
        cols += [a[:, i], lm[:, i]]
    text = _format_table("states", state_labels(joints, muscles, coordinates), ds.time.values, cols)
    return _write(path, text, force)


def write_controls(ds, path, *, force=False):
    """Write the excitations ``u`` of a result as an OpenSim 4.x controls file
    (one column ``/forceset/<muscle>`` per muscle). Returns the path written."""
    _need(ds, ("excitation",), "controls")
    muscles = [str(x) for x in ds.muscle.values]
    u = np.asarray(ds.excitation.values, float)
    text = _format_table("controls", [f"/forceset/{x}" for x in muscles], ds.time.values,
                         [u[:, i] for i in range(len(muscles))])
    return _write(path, text, force)


def write_forces(ds, path, *, force=False):
    """Write the musculotendon forces (N) of a result, one column per muscle
    named as OpenSim's force reports name them (the bare muscle name).
    Returns the path written."""
    _need(ds, ("force",), "forces")
    muscles = [str(x) for x in ds.muscle.values]
    f = np.asarray(ds.force.values, float)
    text = _format_table("forces", muscles, ds.time.values, [f[:, i] for i in range(len(muscles))])
    return _write(path, text, force)
