"""Results as :class:`xarray.Dataset` and NetCDF files.

Dimensions ``time``, ``joint``, ``muscle`` (names from the model file), SI
units (rad or m, N, N m, s) recorded per variable in ``attrs["units"]``, and each
coordinate's own in the coordinates ``units`` and ``force_units``. The files
describe themselves (CF-1.10): ``step_flags`` carries ``flag_masks`` and
``flag_meanings``, ``qp_status`` ``flag_values`` and ``flag_meanings``, and
``q`` the angle reference and the joint axes.

>>> import nmsim
>>> ds = nmsim.simulate(criterion=27, duration=0.01)
>>> ds.attrs["Conventions"], ds.step_flags.attrs["flag_meanings"].split()[:2]
('CF-1.10', ['nonfinite', 'fiber_range'])
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import xarray as xr

from nmsim import __version__, codes
from nmsim.codes import fallback_warning  # noqa: F401  (its home is nmsim.codes)
from nmsim.io.safety import atomic_write

#: CF conventions the files follow.
CONVENTIONS = "CF-1.10"
#: Above this fraction of ticks where the QP fell back, a run carries a warning.
FALLBACK_WARNING_FRACTION = 0.05
#: Joint axes of a model that does not state them (the planar two-link chain (13)).
PLANAR_AXES = "z axis of the planar chain"

#: (dims, units, long name) of every per-tick variable of a result.
VARIABLE_META = {
    "q": (("time", "joint"), "rad", "joint angle"),
    "qdot": (("time", "joint"), "rad/s", "joint angular velocity"),
    "q_des": (("time", "joint"), "rad", "desired joint angle (16)"),
    "qdot_des": (("time", "joint"), "rad/s", "desired joint angular velocity"),
    "torque_des": (("time", "joint"), "N m", "desired joint torque, computed torque (17)"),
    "torque": (("time", "joint"), "N m", "joint torque R F produced by the muscles (14)"),
    "force_des": (("time", "muscle"), "N", "desired musculotendon force from the criterion's QP"),
    "force": (("time", "muscle"), "N", "musculotendon (tendon) force (11)"),
    "force_min": (("time", "muscle"), "N", "minimal achievable force ft_min (12)"),
    "force_max": (("time", "muscle"), "N", "maximal achievable force ft_max (12)"),
    "activation": (("time", "muscle"), "1", "muscle activation a (1)"),
    "excitation": (("time", "muscle"), "1", "muscle excitation u held over the control step"),
    "fiber_length_norm": (("time", "muscle"), "1", "normalized fiber length lm/lo"),
    "fiber_velocity_norm": (("time", "muscle"), "1/s", "normalized fiber velocity d(lm/lo)/dt (10)"),
    "lmt": (("time", "muscle"), "m", "musculotendon length (15)"),
    "qp_status": (("time",), "1", "force-sharing QP status: 0 optimal, 1 infeasible -> closest achievable torque then criterion, 2 iteration cap, 3 bad input, -1 not run"),
    "step_flags": (("time",), "1", "bitmask of events at this tick, see nmsim.simulation.status"),
}
#: The unit of a coordinate's generalized force, by the coordinate's unit.
FORCE_UNITS = {"rad": "N m", "m": "N"}
#: Each per-joint variable's unit at a rotational and at a translational coordinate
#: (:func:`add_coordinate_units`): the generalized force of a slider is a force, and a
#: musculotendon length's derivative along it (the moment arm) is a ratio.
COORDINATE_VARIABLE_UNITS = {
    "q": ("rad", "m"), "q_des": ("rad", "m"), "qdot": ("rad/s", "m/s"), "qdot_des": ("rad/s", "m/s"),
    "torque_des": ("N m", "N"), "torque": ("N m", "N"), "torque_residual": ("N m", "N"), "moment_arm": ("m", "1"),
}
#: The ideal actuators' variable, in a result only when the model has actuators.
ACTUATOR_META = (("time", "actuator"), "N m or N",
                 "ideal actuator's generalized force, optimal force x control from the force-sharing QP")


# ---------------------------------------------------------------- CF attributes
def step_flag_attrs(dtype=np.int32) -> dict:
    """CF attributes of ``step_flags``: ``flag_masks`` (the bits of
    :mod:`nmsim.codes`), ``flag_meanings`` (one word per bit, from the
    constant's name) and a ``comment`` with each bit's description; stop
    causes are marked.

    >>> a = step_flag_attrs()
    >>> a["flag_masks"][:3].tolist(), a["flag_meanings"].split()[2]
    ([1, 2, 4], 'tendon_rupture')
    """
    bits = sorted((v, k) for k, v in vars(codes).items()
                  if k.startswith("FLAG_") and isinstance(v, int) and v > 0 and v & (v - 1) == 0)
    described = [f"{v}: {codes.FLAG_NAMES.get(v, k[5:].lower())}{' (stops the run)' if v & codes.STOP_FLAGS else ''}"
                 for v, k in bits]
    return {"flag_masks": np.array([v for v, _ in bits], dtype=dtype),
            "flag_meanings": " ".join(k[5:].lower() for _, k in bits),
            "comment": "bits set at this tick or at an unsaved tick since the previous saved one; "
                       + "; ".join(described)}


def qp_status_attrs(dtype=np.int8) -> dict:
    """CF attributes of ``qp_status``: ``flag_values`` and ``flag_meanings``.

    >>> qp_status_attrs()["flag_meanings"]
    'not_run optimal infeasible_closest_achievable_torque iteration_cap bad_input'
    """
    names = codes.QP_STATUS_NAMES
    return {"flag_values": np.array(list(names), dtype=dtype), "flag_meanings": " ".join(names.values()),
            "comment": "the worst status of this tick and of the unsaved ticks since the previous saved one"}


def _model_text_value(text, key):
    import tomllib

    try:
        return tomllib.loads(text).get(key) if isinstance(text, str) and text.strip() else None
    except tomllib.TOMLDecodeError:
        return None


def joint_attrs(model=None, model_text=None) -> dict:
    """Attributes of ``q`` (and ``q_des``): ``angle_reference`` (the model's,
    e.g. ``"hanging"``) and ``joint_axes`` (JSON list of unit axes, one per
    joint, when the model has joints with an ``axis``; else
    :data:`PLANAR_AXES`). ``model_text`` (TOML) is read when no model is given.

    >>> joint_attrs(model_text='angle_reference = "hanging"')
    {'angle_reference': 'hanging', 'joint_axes': 'z axis of the planar chain'}
    """
    if model is not None:
        reference = getattr(model, "angle_reference", "") or ""
        joints = getattr(model, "joints", None)
    else:
        reference = _model_text_value(model_text, "angle_reference") or ""
        joints = None
    axes = PLANAR_AXES
    try:
        if joints and all(hasattr(j, "axis") for j in joints):
            axes = json.dumps([[float(x) for x in j.axis] for j in joints])
    except TypeError:
        pass
    return {"angle_reference": str(reference), "joint_axes": axes}


def add_coordinate_units(ds: xr.Dataset, units) -> xr.Dataset:
    """Record each coordinate's unit in ``ds`` (in place; returns it): the coordinates
    ``units`` (``"rad"`` or ``"m"``, one per ``joint``) and ``force_units`` (``"N m"`` or
    ``"N"``), and each per-joint variable's ``units`` attribute
    (:data:`COORDINATE_VARIABLE_UNITS`): ``"rad"`` when every coordinate turns, ``"m"``
    when every one slides, ``"rad or m (units)"`` for a model with both, e.g. a pelvis
    with translations. The unit of a value is then ``ds.units.sel(joint=name)``.

    >>> ds = xr.Dataset({"q": (("time", "joint"), [[0.1, 0.9]])}, coords={"joint": ["pelvis_tilt", "pelvis_ty"]})
    >>> ds = add_coordinate_units(ds, ["rad", "m"])
    >>> ds.q.attrs["units"], ds.units.values.tolist(), ds.force_units.values.tolist()
    ('rad or m (units)', ['rad', 'm'], ['N m', 'N'])
    """
    units = [str(u) for u in units]
    if any(u not in FORCE_UNITS for u in units):
        raise ValueError(f"a coordinate's unit is 'rad' or 'm', got {units}")
    ds.coords["units"] = ("joint", units, {"long_name": "unit of the coordinate"})
    ds.coords["force_units"] = ("joint", [FORCE_UNITS[u] for u in units],
                                {"long_name": "unit of its generalized force"})
    kinds = set(units)
    for name, (rot, trans) in COORDINATE_VARIABLE_UNITS.items():
        if name in ds.data_vars and "joint" in ds[name].dims:
            ds[name].attrs["units"] = (rot if kinds == {"rad"} else trans if kinds == {"m"}
                                       else f"{rot} or {trans} ({'force_units' if rot.startswith('N') else 'units'})")
    return ds


def coordinate_units_of(ds) -> list:
    """Each ``joint``'s unit (``"rad"`` or ``"m"``) from ``ds``'s ``units`` coordinate
    (:func:`add_coordinate_units`); ``"rad"`` for every joint of a file without it
    (nmsim before 0.4 wrote rotational models only)."""
    if "units" in ds.coords and "joint" in ds["units"].dims:
        return [str(u) for u in ds["units"].values]
    return ["rad"] * (ds.sizes["joint"] if "joint" in ds.dims else 0)


def annotate(ds: xr.Dataset, model=None) -> xr.Dataset:
    """Add the CF attributes (``Conventions``, the flag attributes of
    ``step_flags`` and ``qp_status``, the joint attributes of ``q`` and
    ``q_des``) to ``ds`` in place, keeping any already there, and, given a model,
    each coordinate's unit (:func:`add_coordinate_units`); returns ``ds``.
    Works on a single run and on a batch of :func:`nmsim.simulate_batch`."""
    units = getattr(model, "coordinate_units", None)
    if (units is not None and "units" not in ds.coords and "joint" in ds.dims
            and ds.sizes["joint"] == len(units)):
        add_coordinate_units(ds, units)
    ds.attrs.setdefault("Conventions", CONVENTIONS)
    if "step_flags" in ds and "flag_masks" not in ds["step_flags"].attrs:
        ds["step_flags"].attrs.update(step_flag_attrs(ds["step_flags"].dtype))
    if "qp_status" in ds and "flag_values" not in ds["qp_status"].attrs:
        ds["qp_status"].attrs.update(qp_status_attrs(ds["qp_status"].dtype))
    joint = joint_attrs(model, ds.attrs.get("model"))
    for name in ("q", "q_des"):
        if name in ds:
            for key, value in joint.items():
                ds[name].attrs.setdefault(key, value)
    return ds


def _moment_arms(model):
    arms = getattr(model, "moment_arms")
    return np.asarray(arms() if callable(arms) else arms, dtype=float)


def run_warnings(tally, initial_qp_status, step_flags_meaning="ticks", initial_no_root=()) -> list:
    """The warnings of a closed-loop run from its tally over every tick
    (:mod:`nmsim.codes`): more than :data:`FALLBACK_WARNING_FRACTION` of the
    ticks fell back, any tick at the QP's iteration cap or with bad input, a
    non-optimal initial QP, muscles without a static equilibrium at t = 0,
    and the events of :func:`nmsim.codes.flag_warnings`."""
    n_ticks = sum(int(tally[codes.TALLY_QP + s]) for s in codes.QP_SOLVED_STATUSES)
    out = codes.qp_warnings(tally, initial_qp_status, FALLBACK_WARNING_FRACTION)
    if initial_no_root:
        out.append(f"no static equilibrium at t = 0 for {', '.join(initial_no_root)}: fibers start with the "
                   "tendon at slack length")
    return out + codes.flag_warnings(tally, n_ticks, step_flags_meaning)


def records_to_dataset(model, settings, rec, *, wall_time=None) -> xr.Dataset:
    """Build the result Dataset of one run from its record (:func:`nmsim.simulation.runner.run_single`).

    Besides the variables, attrs record the run: ``criterion``, ``model`` (TOML
    text), ``settings`` (JSON), ``run_status``, ``qp_fallback_steps`` and
    ``qp_fallback_fraction``, ``model_warnings`` (JSON list of the model's
    plausibility warnings) and ``run_warnings`` (JSON list, e.g. more than 5 %
    of the ticks fell back: :func:`run_warnings`). ``rec["tally"]`` holds the
    counts over every tick (:mod:`nmsim.codes`), so the fallback count and the
    warnings do not depend on ``save_every``."""
    data_vars = {}
    for name, (dims, units, long_name) in VARIABLE_META.items():
        data_vars[name] = (dims, np.asarray(rec[name]), {"units": units, "long_name": long_name})
    if "moment_arm" in rec:   # posture-dependent paths: one matrix per tick
        data_vars["moment_arm"] = (("time", "joint", "muscle"), np.asarray(rec["moment_arm"]),
                                   {"units": "m", "long_name": "moment-arm matrix R (14) at each tick"})
    else:
        data_vars["moment_arm"] = (("joint", "muscle"), _moment_arms(model),
                                   {"units": "m", "long_name": "moment-arm matrix R (14), constant"})
    coords = {
        "time": ("time", np.asarray(rec["time"]), {"units": "s", "long_name": "time", "axis": "T"}),
        "joint": ("joint", list(model.joint_names)),
        "muscle": ("muscle", list(model.muscle_names)),
    }
    if model.n_actuators:
        dims, units, long_name = ACTUATOR_META
        data_vars["actuator_force"] = (dims, np.asarray(rec["actuator_force"]), {"units": units, "long_name": long_name})
        coords["actuator"] = ("actuator", list(model.actuator_names))
    if settings.envelope == "reachable":   # the QP's bounds, not (12)'s
        for name, end in (("force_min", "minimal"), ("force_max", "maximal")):
            data_vars[name][2]["long_name"] = (f"{end} force reachable by the next tick: (12) at the "
                                               f"activation (1) reaches in one control step")
    ds = xr.Dataset(data_vars, coords=coords)
    tally = rec["tally"]   # counts over every tick, saved or not
    n_fallback = int(tally[codes.TALLY_QP + codes.QP_INFEASIBLE_FALLBACK])
    n_ticks = sum(int(tally[codes.TALLY_QP + s]) for s in codes.QP_SOLVED_STATUSES)   # a stop tick solves no QP
    warnings = run_warnings(tally, rec["initial_qp_status"], initial_no_root=rec.get("initial_no_root", ()))
    ds.attrs.update({
        "Conventions": CONVENTIONS,
        "title": f"nmsim closed-loop run, criterion {settings.criterion.label}, model {model.name}",
        "source": f"nmsim {__version__}",
        "criterion": settings.criterion.equation or settings.criterion.name,   # a name when it has no number
        "criterion_name": settings.criterion.name,
        "model": model.source,
        "model_name": model.name,
        "settings": settings.to_json(),
        "nmsim_version": __version__,
        "run_status": rec["run_status"],
        "initial_qp_status": int(rec["initial_qp_status"]),
        "qp_fallback_steps": n_fallback,
        "qp_fallback_fraction": n_fallback / n_ticks if n_ticks else 0.0,
        "qp_ticks": n_ticks,
        "qp_nonoptimal_steps": n_ticks - int(tally[codes.TALLY_QP + codes.QP_OPTIMAL]),
        "model_warnings": json.dumps([str(w) for w in getattr(model, "warnings", ())]),
        "run_warnings": json.dumps(warnings),
    })
    if wall_time is not None:
        ds.attrs["wall_time_s"] = float(wall_time)
    return annotate(ds, model)


def write_netcdf(ds: xr.Dataset, path, *, force: bool = False) -> Path:
    """Write ``ds`` to NetCDF (h5netcdf) atomically with
    :func:`nmsim.io.safety.atomic_write`: to a temporary file in the same
    folder, then renamed. Refuses to overwrite an existing file unless
    ``force=True`` (``FileExistsError``), and any target that is not a regular
    file whatever ``force`` says; a symbolic link is written through. The CF
    attributes of :func:`annotate` are added to the file if missing. Returns
    the path written.

    >>> import nmsim, tempfile, pathlib
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "c27.nc"
    >>> ds = nmsim.simulate(criterion=27, duration=0.01)
    >>> nmsim.write_netcdf(ds, path).name, nmsim.read_netcdf(path).sizes["time"]
    ('c27.nc', 11)
    """
    if not isinstance(ds, xr.Dataset):
        raise TypeError(f"ds must be an xarray.Dataset (a result of nmsim.simulate), got {type(ds).__name__}")
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__} {path!r}")
    if not isinstance(force, bool):
        raise TypeError(f"force must be True or False, got {force!r}")
    out = annotate(ds.copy(deep=False))
    return atomic_write(path, lambda tmp: out.to_netcdf(tmp, engine="h5netcdf"), force=force)


def read_netcdf(path) -> xr.Dataset:
    """Open a result file written by :func:`write_netcdf` (loaded into memory).
    A missing file raises :class:`~nmsim.errors.InputFileNotFoundError` (a
    ``FileNotFoundError``), a file that is not NetCDF/HDF5
    :class:`~nmsim.errors.InputFileError` (an ``OSError``); both messages name
    the file."""
    from nmsim.errors import InputFileError, InputFileNotFoundError

    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__} {path!r}")
    if not Path(path).exists():
        raise InputFileNotFoundError(f"{os.fspath(path)}: no such file")
    if Path(path).is_dir():
        raise InputFileError(f"{os.fspath(path)}: is a directory, not a NetCDF file")
    try:
        with xr.open_dataset(path, engine="h5netcdf") as ds:
            return ds.load()
    except (OSError, ValueError) as exc:
        raise InputFileError(f"{os.fspath(path)}: cannot read as NetCDF: {' '.join(str(exc).split())}") from None
