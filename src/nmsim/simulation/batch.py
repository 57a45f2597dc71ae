"""Many closed-loop runs in one call: :func:`simulate_batch`.

All runs are validated up front (each run's options through
:func:`nmsim.simulation.settings.make_settings`, exactly as :func:`nmsim.simulate`
does), their initial states are computed in Python
(:func:`nmsim.simulation.initial.initial_state`, shared between runs that
have the same model, criterion and starting posture), their parameters are
packed into stacked arrays, and one compiled driver loops over the runs with
``numba.prange``, calling the same kernel as :func:`nmsim.simulate`
(:func:`nmsim.simulation.kernel.closed_loop_kernel`) on slices of stacked
preallocated outputs. A batch run is therefore bit-for-bit the single run with
the same options and ``save_every`` on the saved grid; a run that stops off
the grid has its stop tick as an extra row in :func:`nmsim.simulate`'s result
only (the batch's rows are the common grid; ``stop_time`` gives the stop).

All runs share ``duration``, ``control_rate`` and the model's joints and
muscles (names and count); everything else (criterion, alpha, motion, gains,
inner loop, substeps, model parameters) may differ per run.
"""

from __future__ import annotations

import json
import math
import time as _time

import numba
import numpy as np
import xarray as xr
from numba.typed import List

from nmsim import __version__
from nmsim.control.force_sharing.criteria import CRITERION_TYPE
from nmsim.control.trajectory import PaperTrajectory, default_trajectory
from nmsim.io.dataset import ACTUATOR_META, VARIABLE_META, annotate
from nmsim.io.limits import check_output_size
from nmsim.models.loader import load_model
from nmsim.models.model import Model
from nmsim.simulation import status as st
from nmsim.simulation.data import (OUTPUT_SHAPES, Outputs, allocate_outputs, pack_settings,
                                   recorded_variables)
from nmsim.simulation.initial import initial_state
from nmsim.simulation.runner import criterion_list, packed_with_perturbations, typed_list
from nmsim.simulation.settings import SAVE_EVERY_DEFAULT, check_reserve_cover, make_settings

#: Options that may differ from run to run (keys of each dict of ``runs``).
RUN_KEYS = ("criterion", "alpha", "tm", "trajectory", "kp", "kd", "kf", "inner_loop", "substeps",
            "start", "envelope", "reserve_cover", "sensory_delay", "force_delay", "motor_noise", "sensory_noise_q",
            "sensory_noise_qdot", "seed", "perturbation", "model", "model_changes")
#: Options that must be the same for all runs (keywords of :func:`simulate_batch` only).
SHARED_KEYS = ("duration", "control_rate")
#: Options accepted as ``**common`` (apply to every run; a run's own value wins).
COMMON_KEYS = tuple(k for k in RUN_KEYS if k != "model") + SHARED_KEYS

#: Padding of the integer per-tick variables after a run's stop tick.
INT_PAD = -1


# ---------------------------------------------------------------- validation
def _check_keys(where, d, allowed):
    if not isinstance(d, dict):
        raise TypeError(f"{where} must be a dict of run options, got {type(d).__name__} {d!r}")
    for key in d:
        if key not in allowed:
            if key in SHARED_KEYS:
                raise TypeError(f"{where}: {key!r} must be the same for all runs; pass it as "
                                f"simulate_batch(..., {key}=...)")
            raise TypeError(f"{where}: unknown run option {key!r}; allowed: {', '.join(allowed)}")


def _resolve_model(where, base, opts, cache):
    m = opts.get("model", base)
    if not isinstance(m, Model):
        key = ("load", m if isinstance(m, str) else id(m))
        if key not in cache:
            try:
                cache[key] = load_model(m)
            except (TypeError, ValueError) as exc:
                raise type(exc)(f"{where}: model: {exc}") from None
        m = cache[key]
    changes = opts.get("model_changes")
    if changes is None:
        return m, {}
    if not isinstance(changes, dict):
        raise TypeError(f"{where}: model_changes must be a dict of Model.replace() fields, "
                        f"got {type(changes).__name__}")
    if not changes:
        return m, {}
    try:
        return m.replace(**changes), dict(changes)
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"{where}: model_changes: {exc}") from None


def _prepare(runs, model, save_every, common):
    """Validate and build ``(models, settings, changes)`` per run."""
    if isinstance(runs, (dict, str, bytes)) or not hasattr(runs, "__iter__"):
        raise TypeError(f"runs must be a list of dicts of run options, got {type(runs).__name__}")
    runs = list(runs)
    if not runs:
        raise ValueError("runs is empty: give at least one dict of run options")
    _check_keys("simulate_batch()", common, COMMON_KEYS)
    if isinstance(save_every, bool) or not isinstance(save_every, (int, np.integer)) or save_every < 1:
        raise ValueError(f"save_every must be an integer >= 1 (keep every n-th control tick), got {save_every!r}")
    base = load_model(model)
    cache = {}
    models, settings, changes = [], [], []
    for i, run in enumerate(runs):
        where = f"runs[{i}]"
        _check_keys(where, run, RUN_KEYS)
        opts = {**common, **run}
        if "model_changes" in common and "model_changes" in run:
            opts["model_changes"] = {**common["model_changes"], **(run["model_changes"] or {})}
        if "criterion" not in opts:
            raise TypeError(f"{where}: missing 'criterion' (give it per run or as a keyword of simulate_batch)")
        m, ch = _resolve_model(where, base, opts, cache)
        try:
            kw = {k: v for k, v in opts.items() if k not in ("model", "model_changes")}
            if kw.get("trajectory") is None:
                kw["trajectory"] = default_trajectory(m, kw.pop("tm", None))
            s = make_settings(m.n_joints, save_every=int(save_every), **kw)
            check_reserve_cover(m, s.reserve_cover)
        except (TypeError, ValueError) as exc:
            raise type(exc)(f"{where}: {exc}") from None
        if i and (m.muscle_names != models[0].muscle_names or m.joint_names != models[0].joint_names):
            raise ValueError(f"{where}: all runs must have the same joints and muscles; model "
                             f"{m.name!r} differs from runs[0]'s {models[0].name!r}")
        models.append(m)
        settings.append(s)
        changes.append(ch)
    return models, settings, changes


# ---------------------------------------------------------------- coordinates
#: Extra dimensions of the model_changes coordinates (name: labels).
CHANGE_DIMS = {"xyz": ["x", "y", "z"], "inertia_component": ["Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz"],
               "bound": ["lo", "hi"]}


def _model_values(key, m):
    """``(dims, values)`` of field ``key`` (any key :meth:`nmsim.Model.replace`
    accepts) in model ``m``, dims without the run axis."""
    if key in ("name", "angle_reference"):
        return (), np.array(str(getattr(m, key)))
    if key == "gravity":
        return ("xyz",), np.asarray(m.gravity, dtype=float)
    if key == "mass":
        return ("segment",), np.array([s.mass for s in m.segments], dtype=float)
    if key == "inertia":
        return ("segment", "inertia_component"), np.array([s.inertia for s in m.segments], dtype=float)
    if key == "q_rest":
        return ("joint",), np.asarray(m.q_rest, dtype=float)
    if key == "path_box":
        return ("joint", "bound"), np.asarray(m.path_box, dtype=float)
    if key == "lmt_rest":
        return ("muscle",), np.array([getattr(mu.path, "lmt_rest", np.nan) for mu in m.muscles], dtype=float)
    if any(key in mu.params for mu in m.muscles):
        return ("muscle",), np.array([mu.params.get(key, np.nan) for mu in m.muscles], dtype=float)
    raise TypeError(f"model_changes: no coordinate for key {key!r}")


def _model_change_coord(key, models):
    """Actual value of field ``key`` in every run's model: ``(dims, values)``;
    a per-muscle, per-segment or per-joint field whose values are the same
    within every run is one value per run."""
    parts = [_model_values(key, m) for m in models]
    dims = parts[0][0]
    vals = np.stack([v for _, v in parts])
    if len(dims) == 1 and dims[0] != "xyz" and all(np.array_equal(v, np.full_like(v, v.flat[0]), equal_nan=True)
                                                   for v in vals):
        return ("run",), vals[:, 0]
    return ("run",) + dims, vals


def _tm_of(s):
    return float(s.trajectory.tm) if isinstance(s.trajectory, PaperTrajectory) else math.nan


# ---------------------------------------------------------------- entry point
def simulate_batch(runs, *, model="rengifo2010", save_every=SAVE_EVERY_DEFAULT, workers=None, progress=False,
                   variables=None, **common):
    """Run many closed loops of Rengifo et al. (2010) in parallel and return one
    :class:`xarray.Dataset` with dims ``(run, time, joint, muscle)``.

    Parameters
    ----------
    runs : list of dicts, one per run, of any of ``criterion``, ``alpha``, ``tm``,
        ``trajectory``, ``kp``, ``kd``, ``kf``, ``inner_loop``, ``substeps``,
        ``start``, ``envelope``, ``reserve_cover``, ``perturbation``, ``sensory_delay``, ``force_delay``,
        ``motor_noise``, ``sensory_noise_q``, ``sensory_noise_qdot``, ``seed`` (same meaning as in
        :func:`nmsim.simulate`), ``model`` (a
        :class:`nmsim.Model`, built-in name or model file replacing the batch's
        ``model``) and ``model_changes`` (a dict for :meth:`nmsim.Model.replace`,
        e.g. ``{"Kt": 30.0}``). Unknown keys raise ``TypeError``.
    model : the model of runs without their own ``model``.
    save_every : keep every n-th control tick (default 1, as :func:`nmsim.simulate`;
        10 = 100 Hz at the 1 kHz control rate); the same ticks a single
        :func:`nmsim.simulate` keeps. Output larger than the memory limit is
        refused up front (:func:`nmsim.io.limits.check_output_size`).
    workers : threads (default: all cores numba sees).
    progress : show a progress bar (the batch is then run in chunks).
    variables : names of the per-tick variables to keep (default: all of
        :func:`nmsim.simulate`'s); the others are not recorded, which saves the
        kernel's memory traffic and the memory (a sweep keeps only what its
        summaries read). ``qp_status`` and ``step_flags`` are always kept.
    **common : options applied to every run (a run's own value wins), among
        them ``duration`` and ``control_rate``, which must be common.

    Returns
    -------
    The variables of :func:`nmsim.simulate` with a leading ``run`` dimension and
    the coordinates ``criterion`` (equation number), ``alpha`` (NaN unless
    (21)), ``tm`` (NaN for a sampled trajectory), ``kp_<joint>``, ``kd_<joint>``,
    ``kf``, ``inner_loop``, ``envelope``, ``reserve_cover``, ``substeps``, ``sensory_delay``, ``force_delay``,
    ``motor_noise``, ``seed``, ``model_name``, ``run_status``,
    ``stop_time`` (NaN when completed), ``initial_qp_status``,
    ``qp_fallback_steps`` and one per ``model_changes`` key (the run's actual
    value; per muscle when the muscles differ). ``run_settings`` holds each
    run's settings JSON. A run that stopped early is NaN after its stop tick
    (``qp_status`` and ``step_flags`` are -1 there); its stop tick itself is
    kept when it falls on the saved grid (as in :func:`nmsim.simulate`).

    Example
    -------
    >>> from nmsim.simulation.batch import simulate_batch
    >>> ds = simulate_batch([{"criterion": 21}, {"criterion": 27, "tm": 2.0}], duration=0.05)
    >>> dict(ds.sizes)["run"], ds.criterion.values.tolist()
    (2, ['21', '27'])
    """
    if not isinstance(progress, bool):
        raise TypeError(f"progress must be True or False, got {progress!r}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, (int, np.integer))
                                or workers < 1):
        raise ValueError(f"workers must be an integer >= 1 or None, got {workers!r}")
    keep = _variables(variables)
    t_start = _time.perf_counter()
    models, settings, changes = _prepare(runs, model, save_every, common)
    n_runs = len(settings)
    s0, m0 = settings[0], models[0]
    nm = m0.n_muscles
    n = s0.n_steps
    dtc = s0.dt_control
    for i, m in enumerate(models):
        if m.actuator_names != m0.actuator_names:
            raise ValueError(f"runs[{i}]: all runs must have the same actuators (model {m.name!r} has "
                             f"{list(m.actuator_names)}, runs[0] {list(m0.actuator_names)})")
    for i, s in enumerate(settings):  # duration and control_rate are common; double-check
        if s.n_steps != n or s.dt_control != dtc:
            raise ValueError(f"runs[{i}]: all runs must share duration and control_rate")

    recorded = recorded_variables(models, keep)
    check_output_size(n, m0.n_joints, nm, save_every=int(save_every), n_runs=n_runs, keep=recorded)
    # the coordinates of model_changes, before any run (a key without one fails here, not after the runs)
    change_coords = {key: _model_change_coord(key, models) for key in sorted({k for ch in changes for k in ch})}

    # ---- trajectories, shared between runs with the same motion
    times = np.arange(n + 1) * dtc
    traj_key, traj_list, traj_idx = {}, [], np.empty(n_runs, dtype=np.int64)
    for i, s in enumerate(settings):
        tr = s.trajectory
        key = json.dumps(tr.describe(), sort_keys=True) if isinstance(tr, PaperTrajectory) else ("id", id(tr))
        if key not in traj_key:
            traj_key[key] = len(traj_list)
            traj_list.append(tr.evaluate(times))
        traj_idx[i] = traj_key[key]
    qdes = np.ascontiguousarray(np.stack([t[0] for t in traj_list]))
    qddes = np.ascontiguousarray(np.stack([t[1] for t in traj_list]))
    qdddes = np.ascontiguousarray(np.stack([t[2] for t in traj_list]))
    del traj_list

    # ---- initial states (Python), shared between identical (model, criterion, q_des(0))
    nj = m0.n_joints
    q_init = np.empty((n_runs, nj))
    a_init = np.empty((n_runs, nm))
    lbar_init = np.empty((n_runs, nm))
    init_qp = np.empty(n_runs, dtype=np.int64)
    init_cache, init_no_root = {}, []
    for i, (m, s) in enumerate(zip(models, settings)):
        motion = qdes[traj_idx[i], 0].tobytes() if s.start == "rest" else traj_idx[i]   # moving: q, qd, qdd at 0
        key = (id(m), json.dumps(s.criterion.describe(), sort_keys=True), s.start, motion)
        if key not in init_cache:
            init_cache[key] = initial_state(m, s)
        q_init[i], a_init[i], lbar_init[i], init_qp[i], no_root = init_cache[key]
        init_no_root.append(", ".join(m.muscle_names[k] for k in no_root))

    # ---- packed models, settings and criteria, one per run
    pks = typed_list(packed_with_perturbations(m, s) for m, s in zip(models, settings))
    pss = typed_list(pack_settings(s) for s in settings)
    crits = criterion_list([s.criterion for s in settings])

    # ---- stacked outputs: the kept grid plus one row for an off-grid stop tick
    n_grid = n // int(save_every) + 1
    n_rows = n_grid + 1
    out = allocate_outputs(n_runs, n_rows, nj, nm, keep=recorded, n_actuators=m0.n_actuators)
    result = np.zeros((n_runs, 3), dtype=np.int64)
    tally = np.zeros((n_runs, st.N_TALLY), dtype=np.int64)

    # ---- run
    from nmsim.simulation.kernel import batch_driver

    old_threads = numba.get_num_threads()
    nthreads = min(int(workers) if workers is not None else numba.config.NUMBA_NUM_THREADS,
                   numba.config.NUMBA_NUM_THREADS)
    set_chunk = getattr(numba, "set_parallel_chunksize", None)
    old_chunk = set_chunk(1) if set_chunk is not None else None  # dynamic scheduling: runs differ in cost
    numba.set_num_threads(nthreads)
    try:
        chunk = max(nthreads * 4, -(-n_runs // 50)) if progress else n_runs
        bounds = list(range(0, n_runs, chunk)) + [n_runs]
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=n_runs, desc="simulate_batch", unit="run")
        for lo, hi in zip(bounds[:-1], bounds[1:]):
            if lo == 0 and hi == n_runs:
                sub = (pks, pss, crits)
            else:
                sub = tuple(_sublist(x, lo, hi) for x in (pks, pss, crits))
            batch_driver(*sub, traj_idx[lo:hi], qdes, qddes, qdddes, q_init[lo:hi], a_init[lo:hi],
                         lbar_init[lo:hi], Outputs(*(o[lo:hi] for o in out)), result[lo:hi], tally[lo:hi])
            if bar is not None:
                bar.update(hi - lo)
        if bar is not None:
            bar.close()
    finally:
        numba.set_num_threads(old_threads)
        if set_chunk is not None:
            set_chunk(old_chunk)
    wall = _time.perf_counter() - t_start

    # ---- NaN-pad stopped runs, build the Dataset
    rec = out._asdict()
    run_status, stop_time = [], np.full(n_runs, np.nan)
    for i in range(n_runs):
        n_saved, flags, tick = (int(v) for v in result[i])
        if tick < 0:
            run_status.append("completed")
            continue
        stop_time[i] = times[tick]
        run_status.append(f"stopped at t = {times[tick]:.4f} s: {st.describe_flags(flags)}")
        valid = n_saved if tick % int(save_every) == 0 else n_saved - 1
        for name, arr in rec.items():
            if name == "time" or arr.shape[1] == 0:
                continue
            arr[i, valid:] = INT_PAD if arr.dtype.kind == "i" else np.nan

    grid_time = np.arange(n_grid) * int(save_every) * dtc
    data_vars = {}
    for name, (dims, units, long_name) in VARIABLE_META.items():
        if rec[name].shape[1] > 0:
            data_vars[name] = (("run",) + dims, rec[name][:, :n_grid], {"units": units, "long_name": long_name})
    if keep is None or "moment_arm" in keep:
        data_vars["moment_arm"] = _moment_arm_var(models, rec["moment_arm"][:, :n_grid])
    if m0.n_actuators and rec["actuator_force"].shape[1] > 0:
        dims, units, long_name = ACTUATOR_META
        data_vars["actuator_force"] = (("run",) + dims, rec["actuator_force"][:, :n_grid],
                                       {"units": units, "long_name": long_name})
    data_vars["run_settings"] = (("run",), np.array([s.to_json() for s in settings]),
                                 {"long_name": "settings of each run (JSON, as attrs['settings'] of simulate)"})
    coords = {
        "run": ("run", np.arange(n_runs)),
        "time": ("time", grid_time, {"units": "s"}),
        "joint": ("joint", list(m0.joint_names)),
        "muscle": ("muscle", list(m0.muscle_names)),
        **({"actuator": ("actuator", list(m0.actuator_names))} if m0.n_actuators else {}),
        "criterion": ("run", np.array([s.criterion.equation or s.criterion.name for s in settings]),
                      {"long_name": "force-sharing criterion (the paper's equation number, or its name)"}),
        "alpha": ("run", np.array([s.criterion.alpha for s in settings], dtype=float),
                  {"long_name": "shift alpha of criterion (21); NaN for the others"}),
        "tm": ("run", np.array([_tm_of(s) for s in settings]), {"units": "s",
               "long_name": "half period of the motion (16); NaN for a sampled trajectory"}),
        "kf": ("run", np.array([s.kf for s in settings]), {"units": "1/s"}),
        "inner_loop": ("run", np.array([s.inner_loop for s in settings])),
        "envelope": ("run", np.array([s.envelope for s in settings]),
                     {"long_name": "the QP's force bounds (RunSettings.envelope)"}),
        "reserve_cover": ("run", np.array([s.reserve_cover for s in settings]),
                          {"long_name": "share of the muscles' torque shortfall the coordinate actuators take"}),
        "substeps": ("run", np.array([s.substeps for s in settings])),
        "sensory_delay": ("run", np.array([s.sensory_delay for s in settings]), {"units": "s"}),
        "force_delay": ("run", np.array([s.force_delay for s in settings]), {"units": "s"}),
        "motor_noise": ("run", np.array([s.motor_noise for s in settings]),
                        {"long_name": "excitation noise gain k (SD = k u)"}),
        "seed": ("run", np.array([s.seed for s in settings], dtype=np.int64)),
        "model_name": ("run", np.array([m.name for m in models])),
        "run_status": ("run", np.array(run_status)),
        "stop_time": ("run", stop_time, {"units": "s", "long_name": "time of the stop tick; NaN when completed"}),
        "initial_qp_status": ("run", init_qp),
        "qp_fallback_steps": ("run", tally[:, st.TALLY_QP + st.QP_INFEASIBLE_FALLBACK].copy(),
                              {"long_name": "ticks (saved or not) whose QP fell back to the closest "
                                            "achievable torque"}),
        "qp_ticks": ("run", tally[:, st.TALLY_QP:st.TALLY_QP + len(st.QP_SOLVED_STATUSES)].sum(axis=1),
                     {"long_name": "ticks that solved a QP"}),
        "qp_status_counts": (("run", "qp_status_value"), tally[:, st.TALLY_QP:st.TALLY_QP +
                                                                 len(st.QP_SOLVED_STATUSES)].copy(),
                             {"long_name": "ticks (saved or not) per QP status"}),
        "qp_status_value": ("qp_status_value", np.array(st.QP_SOLVED_STATUSES)),
        "initial_no_root": ("run", np.array(init_no_root),
                            {"long_name": "muscles without a static equilibrium at t = 0 (comma-separated)"}),
    }
    for j, jn in enumerate(m0.joint_names):
        coords[f"kp_{jn}"] = ("run", np.array([s.kp[j] for s in settings]), {"units": "1/s^2"})
        coords[f"kd_{jn}"] = ("run", np.array([s.kd[j] for s in settings]), {"units": "1/s"})
    for key, (dims, vals) in change_coords.items():
        name = f"model_{key}" if key in coords else key   # e.g. model_name: the run coordinate is taken
        coords[name] = (dims, vals, {"long_name": f"model field {key} of each run (Model.replace)"})
        for dim in dims[1:]:
            if dim == "segment":
                coords.setdefault("segment", ("segment", list(m0.segment_names)))
            elif dim in CHANGE_DIMS:
                coords.setdefault(dim, (dim, CHANGE_DIMS[dim]))
    ds = xr.Dataset(data_vars, coords=coords)
    ds.attrs.update({
        "model": m0.source,
        "model_name": m0.name,
        "duration_s": s0.duration,
        "control_rate_hz": s0.control_rate,
        "save_every": int(save_every),
        "n_runs": n_runs,
        "runs_completed": int(sum(r == "completed" for r in run_status)),
        "nmsim_version": __version__,
        "wall_time_s": float(wall),
        "workers": int(nthreads),
        "padding": "after a run's stop tick: NaN; qp_status and step_flags -1",
        "model_warnings": json.dumps(sorted({str(w) for m in models for w in getattr(m, "warnings", ())})),
    })
    return annotate(ds, m0)


def _moment_arm_var(models, R_all):
    """The Dataset variable of R: constant (once, or per run) for constant paths, else per tick."""
    if all(m.constant_paths for m in models):
        R_runs = np.stack([m.moment_arms() for m in models])
        if all(np.array_equal(R, R_runs[0]) for R in R_runs):
            return (("joint", "muscle"), R_runs[0],
                    {"units": "m", "long_name": "moment-arm matrix R (14), constant"})
        return (("run", "joint", "muscle"), R_runs,
                {"units": "m", "long_name": "moment-arm matrix R (14) of each run"})
    return (("run", "time", "joint", "muscle"), R_all,
            {"units": "m", "long_name": "moment arms R(q) = -d lmt/dq at each tick"})


def _variables(variables):
    """The set of output names to keep (None: all), checked against :data:`OUTPUT_SHAPES`."""
    if variables is None:
        return None
    if isinstance(variables, (str, bytes)) or not hasattr(variables, "__iter__"):
        raise TypeError(f"variables must be a list of variable names or None, got {variables!r}")
    names = [str(v) for v in variables]
    known = [n for n in OUTPUT_SHAPES if n != "time"]
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"variables: unknown {', '.join(map(repr, unknown))}; the per-tick variables are "
                         f"{', '.join(known)}")
    return frozenset(names)


def _sublist(lst, lo, hi):
    """Items ``lo:hi`` of a numba typed List, as a new typed List."""
    if lst._dtype == CRITERION_TYPE:
        sub = List.empty_list(lst._dtype)
        for i in range(lo, hi):
            sub.append(lst[i])
        return sub
    return typed_list(lst[i] for i in range(lo, hi))
