"""Results as :class:`xarray.Dataset` and NetCDF files.

Dimensions ``time``, ``joint``, ``muscle`` (names from the model file), SI
units (rad, N, N m, s) recorded per variable in ``attrs["units"]``.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import xarray as xr

from nmsim import __version__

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


def records_to_dataset(model, settings, rec, *, wall_time=None) -> xr.Dataset:
    """Build the result Dataset of one run from the records of either path."""
    data_vars = {}
    for name, (dims, units, long_name) in VARIABLE_META.items():
        data_vars[name] = (dims, np.asarray(rec[name]), {"units": units, "long_name": long_name})
    data_vars["moment_arm"] = (("joint", "muscle"), np.array(model.moment_arms),
                               {"units": "m", "long_name": "moment-arm matrix R (14), constant"})
    coords = {
        "time": ("time", np.asarray(rec["time"]), {"units": "s"}),
        "joint": ("joint", list(model.joint_names)),
        "muscle": ("muscle", list(model.muscle_names)),
    }
    ds = xr.Dataset(data_vars, coords=coords)
    ds.attrs.update({
        "criterion": settings.criterion.equation,
        "criterion_name": settings.criterion.name,
        "model": model.source,
        "model_name": model.name,
        "settings": settings.to_json(),
        "nmsim_version": __version__,
        "run_status": rec["run_status"],
        "initial_qp_status": int(rec["initial_qp_status"]),
        "qp_fallback_steps": int(np.sum(np.asarray(rec["qp_status"]) == 1)),
    })
    if wall_time is not None:
        ds.attrs["wall_time_s"] = float(wall_time)
    return ds


def write_netcdf(ds: xr.Dataset, path, *, force: bool = False) -> Path:
    """Write ``ds`` to NetCDF (h5netcdf) atomically: to a temporary file in the
    same folder, then renamed. Refuses to overwrite an existing file unless
    ``force=True`` (raises ``FileExistsError``)."""
    if not isinstance(ds, xr.Dataset):
        raise TypeError(f"ds must be an xarray.Dataset (a result of nmsim.simulate), got {type(ds).__name__}")
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__} {path!r}")
    if not isinstance(force, bool):
        raise TypeError(f"force must be True or False, got {force!r}")
    path = Path(path)
    if path.exists() and not force:
        raise FileExistsError(f"{path} exists; pass force=True (CLI: --force) to overwrite it")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    os.close(fd)
    try:
        ds.to_netcdf(tmp, engine="h5netcdf")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)   # mkstemp makes 0600; give the file the usual mode
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def read_netcdf(path) -> xr.Dataset:
    """Open a result file written by :func:`write_netcdf` (loaded into memory).
    A missing file raises ``FileNotFoundError``, a file that is not NetCDF/HDF5
    ``OSError``; both messages name the file."""
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__} {path!r}")
    if not Path(path).exists():
        raise FileNotFoundError(f"{os.fspath(path)}: no such file")
    try:
        with xr.open_dataset(path, engine="h5netcdf") as ds:
            return ds.load()
    except OSError as exc:
        raise OSError(f"{os.fspath(path)}: cannot read as NetCDF: {' '.join(str(exc).split())}") from None
