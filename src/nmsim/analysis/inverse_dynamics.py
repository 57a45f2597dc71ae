"""Inverse dynamics of a measured motion, with external loads: OpenSim 4.6's Inverse Dynamics tool.

Per frame of the motion (its own samples within ``[t_start, t_end]``), the
generalized forces that produce the motion (13), generalized to any tree:

    tau = M(q) qdd + C(q, qd) qd + G(q) - tau_passive(q, qd) - tau_ext(t, q)      (N m or N)

with q, qd, qdd the motion filtered and differentiated as OpenSim's tools do
(:class:`~nmsim.control.trajectory.MeasuredTrajectory`: the coordinates padded and
low-pass filtered at ``cutoff_hz``, then an interpolating quintic spline),
``tau_passive`` the model's passive force elements (:attr:`nmsim.Model.forces`;
OpenSim's ID leaves out only the muscles) and ``tau_ext`` the external loads'
virtual work (:class:`nmsim.io.external_loads.ExternalLoads`). Muscles and
actuators contribute nothing, as in OpenSim's setups (``forces_to_exclude``
Muscles; ideal actuators at zero control).

Where OpenSim differs: it reports every coordinate of the model, dependent and
locked ones included (its solver ignores constraints); nmsim reports the
independent coordinates (:attr:`nmsim.Model.coordinate_names`), the coupled ones
folded in through the coupler map's Jacobian, ``J^T tau``.
"""

from __future__ import annotations

import json
import time as _time
from pathlib import Path

import numpy as np

from nmsim.analysis.motion import load_motion, time_arg
from nmsim.errors import OptionTypeError
from nmsim.io.dataset import FORCE_UNITS

__all__ = ["inverse_dynamics", "write_sto", "sto_label"]


def _loads(external_loads, model):
    from nmsim.io.external_loads import ExternalLoads, read_external_loads

    if external_loads is None:
        return None
    if isinstance(external_loads, ExternalLoads):
        loads = external_loads
    elif isinstance(external_loads, (str, Path)):
        loads = read_external_loads(external_loads)
    else:
        raise OptionTypeError(f"external_loads must be an ExternalLoads XML file, an ExternalLoads or None, "
                              f"got {type(external_loads).__name__} {external_loads!r}")
    loads.check_model(model)
    return loads


def with_actuators(model, actuators):
    """``model`` with ``actuators`` added for one run: an OpenSim actuator-set file
    (:func:`nmsim.io.actuator_set.read_actuator_set`), a list of
    :class:`~nmsim.skeleton.forces.Actuator`, or None (the model as it is)."""
    from nmsim.io.actuator_set import read_actuator_set
    from nmsim.skeleton.forces import Actuator

    if actuators is None:
        return model
    if isinstance(actuators, (str, Path)):
        extra = read_actuator_set(actuators)
    elif isinstance(actuators, (list, tuple)) and all(isinstance(a, Actuator) for a in actuators):
        extra = list(actuators)
    else:
        raise OptionTypeError(f"actuators must be an OpenSim actuator-set file, a list of Actuator or None, "
                              f"got {type(actuators).__name__} {actuators!r}")
    return model.replace(actuators=[*model.actuators, *extra])


def inverse_dynamics(model, motion, *, external_loads=None, cutoff_hz=6.0, t_start=None, t_end=None,
                     allow_out_of_range=False):
    """Inverse dynamics of ``motion`` on ``model`` with ``external_loads`` (module docstring).

    Parameters
    ----------
    model : :class:`nmsim.Model`, built-in name or model file.
    motion : a motion file (``.mot``/``.sto``/CSV, degrees converted where the
        header says so; columns that match no coordinate are ignored) or a
        :class:`~nmsim.control.trajectory.SampledTrajectory`.
    external_loads : an OpenSim ExternalLoads XML file (its data file next to it),
        an :class:`~nmsim.io.external_loads.ExternalLoads`, or None.
    cutoff_hz : the coordinates' low-pass cut-off (Hz, OpenSim's
        ``lowpass_cutoff_frequency_for_coordinates``; 6 Hz by default, 0 or None: unfiltered).
    t_start, t_end : the frames kept (s, inclusive; default the whole motion).

    Returns an :class:`xarray.Dataset` with dims ``time`` and ``coordinate``:
    ``generalized_force`` (N m for a rotational coordinate, N for a translational
    one: the coordinate variable ``force_units`` says which), ``q``, ``qdot``,
    ``qddot`` (the filtered motion, rad or m and derivatives) and ``external_force``
    (the loads' share of the generalized forces); attrs name the model, the files
    and the cut-off.
    """
    import xarray as xr

    from nmsim import __version__
    from nmsim.analysis.static_optimization import _frames
    from nmsim.io.dataset import CONVENTIONS
    from nmsim.models import Model, load_model

    t0 = _time.perf_counter()
    m = model if isinstance(model, Model) else load_model(model)
    t_start, t_end = time_arg("t_start", t_start), time_arg("t_end", t_end)
    loads = _loads(external_loads, m)
    tr, motion_file = load_motion(motion, m, cutoff_hz, keep_measured=True, allow_out_of_range=allow_out_of_range)
    times = _frames(np.asarray(tr.time, dtype=float), t_start, t_end)
    q, qd, qdd = (np.ascontiguousarray(v, dtype=float) for v in tr.evaluate(times))
    n = m.n_coordinates
    tau = np.empty((times.size, n))
    for k in range(times.size):
        tau[k] = m.inverse_dynamics(q[k], qd[k], qdd[k])
        if m.forces:
            tau[k] -= m.generalized_forces(q[k], qd[k])
    ext = np.zeros((times.size, n)) if loads is None else loads.generalized_forces_at(m, times, q)
    tau -= ext
    units = list(m.coordinate_units)
    force_units = [FORCE_UNITS[u] for u in units]
    dims = ("time", "coordinate")
    ds = xr.Dataset(
        {"generalized_force": (dims, tau, {"units": "N m or N (force_units)",
                                           "long_name": "generalized force: inverse dynamics less the "
                                                        "passive elements and the external loads"}),
         "external_force": (dims, ext, {"units": "N m or N (force_units)",
                                        "long_name": "the external loads' generalized forces"}),
         "q": (dims, q, {"units": "rad or m (units)", "long_name": "coordinate, filtered"}),
         "qdot": (dims, qd, {"units": "rad/s or m/s", "long_name": "coordinate speed"}),
         "qddot": (dims, qdd, {"units": "rad/s^2 or m/s^2", "long_name": "coordinate acceleration"})},
        coords={"time": ("time", times, {"units": "s", "long_name": "time", "axis": "T"}),
                "coordinate": ("coordinate", list(m.coordinate_names)),
                "units": ("coordinate", units, {"long_name": "unit of the coordinate"}),
                "force_units": ("coordinate", force_units, {"long_name": "unit of its generalized force"})})
    ds.attrs.update({
        "Conventions": CONVENTIONS,
        "title": f"nmsim inverse dynamics, model {m.name}",
        "source": f"nmsim {__version__}",
        "analysis": "inverse_dynamics",
        "method": "RNEA on the filtered motion, less passive elements and external loads (OpenSim 4.6 ID tool)",
        "model": m.source,
        "model_name": m.name,
        "motion_file": motion_file,
        "external_loads_file": "" if loads is None else loads.source,
        "external_loads_datafile": "" if loads is None else loads.datafile,
        "external_forces": json.dumps([] if loads is None else [
            {"name": f.name, "body": f.body, "force_frame": f.force_frame, "point_frame": f.point_frame}
            for f in loads.forces]),
        "cutoff_hz": float(getattr(tr, "cutoff_hz", None) or 0.0),
        "t_start": float(times[0]),
        "t_end": float(times[-1]),
        "n_frames": int(times.size),
        "wall_time_s": _time.perf_counter() - t0,
    })
    return ds


def sto_label(coordinate: str, unit: str) -> str:
    """OpenSim's ID column label: ``<coordinate>_moment`` (rad) or ``_force`` (m)."""
    return f"{coordinate}_{'moment' if unit == 'rad' else 'force'}"


def write_sto(ds, path, *, force=False):
    """Write ``ds.generalized_force`` as OpenSim's ID tool writes it (``Inverse Dynamics
    Generalized Forces``, columns ``<coordinate>_moment``/``_force``). Returns the path."""
    from nmsim.io import opensim_files as of

    labels = [sto_label(str(c), str(u)) for c, u in zip(ds.coordinate.values, ds.units.values)]
    vals = np.asarray(ds.generalized_force.values, float)
    text = of._format_table("Inverse Dynamics Generalized Forces", labels, ds.time.values,
                            [vals[:, i] for i in range(len(labels))])
    return of._write(Path(path), text, force)
