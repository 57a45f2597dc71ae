"""Open-loop forward dynamics: prescribed excitations in, motion out (OpenSim's ForwardTool).

:func:`forward` integrates the plant of any model (skeleton (13), activation,
contraction dynamics of each muscle's family, paths) under given excitations,
from rest with every fiber in static equilibrium. There is no controller: it
is how a user checks a model (and how nmsim is checked against OpenSim's own
forward run, ``tests/test_forward.py``).

The compiled loop (:func:`forward_kernel`) reuses the closed loop's laws: the
state checks of :func:`nmsim.simulation.kernel.measure` and the step of
:func:`nmsim.simulation.integrators.split.split_step`; ``integrator="radau"``
runs scipy's Radau on the same right-hand side
(:func:`nmsim.simulation.integrators.radau.plant_rhs`) as the oracle, through
the same ``advance`` as the closed loop's.
"""

from __future__ import annotations

import json
import time as _time

import numpy as np
import xarray as xr
from numba import njit

from nmsim import __version__
from nmsim._nonliteral import FALSE
from nmsim.errors import OptionValueError
from nmsim.io.dataset import CONVENTIONS, VARIABLE_META, annotate
from nmsim.models.loader import load_model
from nmsim.muscle.families import dispatch as fam
from nmsim.simulation import status as st
from nmsim.simulation.data import make_work, pack_loads, pack_model
from nmsim.simulation.integrators.split import split_step
from nmsim.simulation.kernel import external_forces, measure, tick_velocity_envelope

#: Integration step of :func:`forward`, s (an explicit-split step small enough for the
#: stiffest tendon of the built-in models; OpenSim's ForwardTool steps are error-controlled).
DT_FORWARD = 1e-4
#: Output rate of :func:`forward`, Hz.
SAVE_RATE_DEFAULT = 200.0
#: The Dataset variables of a forward run, in the kernel's output order.
FORWARD_VARIABLES = ("q", "qdot", "torque", "force", "force_min", "force_max", "activation", "excitation",
                     "fiber_length_norm", "fiber_velocity_norm", "lmt", "step_flags")
_META = dict(VARIABLE_META)
_META["excitation"] = (("time", "muscle"), "1", "muscle excitation u, prescribed")
_META["force_min"] = (("time", "muscle"), "N", "minimal force the muscle can produce at its fiber state "
                                              "(activation at its minimum)")
_META["force_max"] = (("time", "muscle"), "N", "maximal force the muscle can produce at its fiber state "
                                              "(activation 1)")
_META["step_flags"] = (("time",), "1", "bitmask of events since the previous saved step, see "
                                       "nmsim.simulation.status")


@njit(cache=True, error_model="numpy")
def _record(j, t, q, qd, a, L, u, wk, pk, flags, out_t, out_j, out_m, out_flags):
    nj, nm = q.shape[0], a.shape[0]
    out_t[j] = t
    out_flags[j] = flags
    for k in range(nj):
        tau = 0.0
        for i in range(nm):
            tau += wk.R[k, i] * wk.ft[i]
        out_j[0, j, k] = q[k]
        out_j[1, j, k] = qd[k]
        out_j[2, j, k] = tau
    for i in range(nm):
        p = pk.mus[i]
        v, fmin, fmax, _, _ = tick_velocity_envelope(pk.family[i], L[i], a[i], wk.lmt[i], wk.lmt_dot[i], wk.v_root[i],
                                                     FALSE, 0.0, 0.0, p)
        fo = p[fam.FO]
        out_m[0, j, i] = wk.ft[i]
        out_m[1, j, i] = fmin * fo
        out_m[2, j, i] = fmax * fo
        out_m[3, j, i] = a[i]
        out_m[4, j, i] = u[i]
        out_m[5, j, i] = L[i]
        out_m[6, j, i] = v
        out_m[7, j, i] = wk.lmt[i]


@njit(cache=True, error_model="numpy")
def _observe(pk, U, h, save_every, k, q, qd, a, L, wk, paths_current, carry, n_saved, out_t, out_j, out_m,
             out_flags):
    """Step ``k``'s state check (:func:`~nmsim.simulation.kernel.measure`) and,
    on a saved step or a stop, its record. ``carry``: the events since the last
    saved step. Returns ``(n_saved, carry, stop)``; on a stop ``carry`` holds
    the step's flags."""
    flags = measure(pk, q, qd, a, L, wk, paths_current) | carry
    stop = (flags & st.STOP_FLAGS) != 0
    if stop or k % save_every == 0:
        _record(n_saved, k * h, q, qd, a, L, U[min(k, U.shape[0] - 1)], wk, pk, flags, out_t, out_j, out_m,
                out_flags)
        return n_saved + 1, flags if stop else 0, stop
    return n_saved, flags, stop   # events between saved steps reach the next saved one


@njit(cache=True, error_model="numpy")
def forward_kernel(pk, U, h, save_every, q0, qd0, a0, L0, out_t, out_j, out_m, out_flags):
    """Integrate ``U.shape[0]`` steps of ``h`` s, excitation ``U[k]`` held over
    step ``k`` (zero-order hold), the external loads of ``pk.loads`` (row k at
    step k's start, if any) acting; keep every ``save_every``-th state (the first
    included). Outputs: ``out_t`` (s), ``out_j`` (q rad, qdot rad/s, torque
    N m) x saved x joint, ``out_m`` (force N, force_min N, force_max N,
    activation, excitation, L, v 1/s, lmt m) x saved x muscle, ``out_flags``.
    Returns ``(n_saved, stop_flags, stop_step)`` (``stop_step = -1`` when
    completed)."""
    wk = make_work(pk)
    q, qd, a, L = q0.copy(), qd0.copy(), a0.copy(), L0.copy()
    n = U.shape[0]
    n_saved = np.int64(0)   # not the literal 0: numba would compile the tick for it too
    carry = np.int64(0)
    for k in range(n + 1):
        # split_step leaves the paths current after the first step
        n_saved, carry, stop = _observe(pk, U, h, save_every, k, q, qd, a, L, wk, k > 0, carry, n_saved,
                                        out_t, out_j, out_m, out_flags)
        if stop:
            return n_saved, carry & st.STOP_FLAGS, k
        if k == n:
            break
        for i in range(a.shape[0]):
            wk.u[i] = U[k, i]
        if pk.loads.shape[0] > 0 and external_forces(pk, k, q, wk.tau_ext, wk.skeleton_ws) != 0:
            carry |= st.FLAG_NONFINITE
        carry |= split_step(pk, wk.u, h, q, qd, a, L, wk)
    return n_saved, 0, -1


def _python_run(pk, U, h, save_every, q0, qd0, a0, L0, out_t, out_j, out_m, out_flags, integrator):
    """:func:`forward_kernel` with a non-compiled integrator over each step
    (``integrator.advance``, e.g. scipy's Radau, the oracle); a failed step
    (FLAG_INTEGRATOR_FAILED) stops the run at the next step's check."""
    wk = make_work(pk)
    q, qd, a, L = q0.copy(), qd0.copy(), a0.copy(), L0.copy()
    n = U.shape[0]
    n_saved, carry = 0, 0
    for k in range(n + 1):
        n_saved, carry, stop = _observe(pk, U, h, save_every, k, q, qd, a, L, wk, False, carry, n_saved,
                                        out_t, out_j, out_m, out_flags)
        if stop:
            return n_saved, carry & st.STOP_FLAGS, k
        if k == n:
            break
        carry |= int(integrator.advance(pk, np.ascontiguousarray(U[k]), h, q, qd, a, L, wk))
    return n_saved, 0, -1


def excitation_table(excitation, times, muscle_names, excitation_time=None) -> np.ndarray:
    """The excitations (n_times x n_muscles, each in [0, 1]) at ``times`` (s).

    ``excitation``: one number (every muscle); one number per muscle (a
    sequence, or a dict ``{muscle: value}`` naming every muscle); an array
    (time x muscle) sampled at ``excitation_time`` (s, increasing; linear
    interpolation, held constant outside); or a callable ``u(t) -> (n_muscles,)``.
    Values outside [0, 1] are an error, never clipped silently.

    >>> excitation_table(0.3, np.array([0.0, 0.1]), ("a", "b")).tolist()
    [[0.3, 0.3], [0.3, 0.3]]
    """
    nm = len(muscle_names)
    times = np.asarray(times, dtype=float)
    if callable(excitation):
        rows = [np.asarray(excitation(float(t)), dtype=float) for t in times]
        bad = next((r for r in rows if r.shape != (nm,)), None)
        if bad is not None:
            raise OptionValueError(f"excitation(t) must return {nm} values (one per muscle), got shape {bad.shape}")
        U = np.array(rows)
    elif isinstance(excitation, dict):
        unknown = sorted(set(excitation) - set(muscle_names))
        missing = [m for m in muscle_names if m not in excitation]
        if unknown or missing:
            wrong = [f"{what} {names}" for what, names in (("unknown muscles", unknown), ("missing", missing)) if names]
            raise OptionValueError(f"excitation dict: {', '.join(wrong)} (the model's muscles are {', '.join(muscle_names)})")
        U = np.tile([float(excitation[m]) for m in muscle_names], (times.size, 1))
    else:
        arr = np.asarray(excitation, dtype=float)
        if arr.ndim == 0:
            U = np.full((times.size, nm), float(arr))
        elif arr.ndim == 1:
            if arr.size != nm:
                raise OptionValueError(f"excitation: {arr.size} values for {nm} muscles")
            U = np.tile(arr, (times.size, 1))
        elif arr.ndim == 2:
            if arr.shape[1] != nm:
                raise OptionValueError(f"excitation array: {arr.shape[1]} columns for {nm} muscles (time x muscle)")
            if excitation_time is None:
                raise OptionValueError("an excitation array (time x muscle) needs excitation_time=, its sample times (s)")
            te = np.asarray(excitation_time, dtype=float)
            if te.shape != (arr.shape[0],) or np.any(np.diff(te) <= 0):
                raise OptionValueError(f"excitation_time must be {arr.shape[0]} increasing times (s)")
            U = np.column_stack([np.interp(times, te, arr[:, i]) for i in range(nm)])
        else:
            raise OptionValueError(f"excitation: expected a number, one value per muscle, a (time x muscle) array "
                                 f"or a callable, got an array of shape {arr.shape}")
    if U.size and (not np.all(np.isfinite(U)) or U.min() < 0.0 or U.max() > 1.0):
        raise OptionValueError(f"excitations must be finite and in [0, 1], got values in [{np.nanmin(U):g}, "
                             f"{np.nanmax(U):g}]")
    return np.ascontiguousarray(U)


def forward(model="arm26", *, excitation, duration, q0=None, qdot0=None, excitation_time=None, dt=DT_FORWARD,
            save_rate=SAVE_RATE_DEFAULT, integrator="split", activation0=None, external_loads=None) -> xr.Dataset:
    """Open-loop forward dynamics of ``model`` under prescribed excitations.

    Parameters
    ----------
    model : built-in name, path of a TOML model file, or :class:`nmsim.Model`.
    excitation : a number, one per muscle (sequence or ``{muscle: value}``), an
        array (time x muscle) with ``excitation_time``, or ``u(t)``; in [0, 1]
        (see :func:`excitation_table`). Held constant over each step of ``dt``.
    duration : simulated time, s.
    q0, qdot0 : initial joint angles (rad; default the model's ``q_rest``) and
        velocities (rad/s; default 0).
    dt : integration step, s; ``save_rate`` output rate, Hz (a divisor of 1/dt).
    integrator : a name of :data:`nmsim.simulation.integrators.INTEGRATORS`, as
        for :func:`nmsim.simulate`: ``"split"`` (compiled) or ``"radau"``
        (scipy's Radau per step: slow, the oracle), or one registered there
        with a Python ``advance``.
    activation0 : initial activations (default: the excitation at t = 0, as
        OpenSim's ForwardTool starts).
    external_loads : an OpenSim ExternalLoads XML file or an
        :class:`~nmsim.io.external_loads.ExternalLoads` (t = 0 is the data's 0 unless
        :meth:`~nmsim.io.external_loads.ExternalLoads.shifted`), acting at every step
        (the compiled ``split`` integrator only).

    The fibers start in static equilibrium at ``(q0, activation0)``, as
    OpenSim's ``equilibrateMuscles``. Returns an :class:`xarray.Dataset` with
    the variables of :func:`nmsim.simulate` that apply (``q``, ``qdot``,
    ``torque``, ``force``, ``force_min``, ``force_max``, ``activation``,
    ``excitation``, ``fiber_length_norm``, ``fiber_velocity_norm``, ``lmt``,
    ``step_flags``) and ``attrs["run_status"]``.

    Example
    -------
    >>> import nmsim
    >>> ds = nmsim.forward("rengifo2010", excitation=0.2, duration=0.05, q0=[0.3, 0.5])
    >>> ds.sizes["time"], str(ds.attrs["run_status"])
    (11, 'completed')
    """
    from nmsim.analysis.inverse_dynamics import _loads

    m = load_model(model)
    nj, nm = m.n_joints, m.n_muscles
    loads = _loads(external_loads, m)
    if not (np.isfinite(duration) and duration > 0):
        raise OptionValueError(f"duration must be a positive number of seconds, got {duration!r}")
    if not (np.isfinite(dt) and 0 < dt <= duration):
        raise OptionValueError(f"dt must be in (0, duration], got {dt!r}")
    n_steps = int(round(duration / dt))
    if abs(n_steps * dt - duration) > 1e-9 * max(1.0, duration):
        raise OptionValueError(f"duration {duration} s is not a whole number of steps of dt = {dt} s")
    save_every = int(round(1.0 / (save_rate * dt)))
    if save_every < 1 or abs(save_every * save_rate * dt - 1.0) > 1e-9:
        raise OptionValueError(f"save_rate {save_rate} Hz must divide the step rate 1/dt = {1 / dt:g} Hz")
    from nmsim.simulation.runner import integrator_of

    integ = integrator_of(integrator)   # the registry of simulate: split (compiled) or a Python advance

    def vec(x, default, n, what):
        v = np.array(default if x is None else x, dtype=float).reshape(-1)
        if v.size == 1:
            v = np.full(n, v[0])
        if v.shape != (n,) or not np.all(np.isfinite(v)):
            raise OptionValueError(f"{what} must be one or {n} finite values, got {np.size(x)}")
        return np.ascontiguousarray(v)

    q = vec(q0, m.q_rest, nj, "q0")
    qd = vec(qdot0, np.zeros(nj), nj, "qdot0")
    times = np.arange(n_steps) * dt
    U = excitation_table(excitation, times, m.muscle_names, excitation_time)
    pk = pack_model(m)
    if loads is not None:
        if not integ.compiled:
            raise OptionValueError(f"external loads run in the compiled split step only, not with integrator "
                                   f"{integrator!r}")
        try:
            pk = pk._replace(**dict(zip(("loads", "load_info"), pack_loads(m, loads, np.arange(n_steps + 1) * dt))))
        except ValueError as exc:
            raise OptionValueError(str(exc)) from None
    a = vec(activation0, [max(U[0, i], fam.a_min(pk.family[i], pk.mus[i])) for i in range(nm)], nm, "activation0")
    lmt = m.musculotendon_lengths(q)
    L = np.empty(nm)
    no_root = []
    for i in range(nm):
        L[i], ok = fam.equilibrium_fiber_length(pk.family[i], a[i], lmt[i], pk.mus[i])
        if not ok:
            no_root.append(m.muscle_names[i])
    n_save = n_steps // save_every + 2
    out_t, out_flags = np.empty(n_save), np.zeros(n_save, dtype=np.int32)
    out_j, out_m = np.empty((3, n_save, nj)), np.empty((8, n_save, nm))
    t0 = _time.perf_counter()
    if integ.compiled:
        n_saved, stop_flags, stop_step = forward_kernel(pk, U, float(dt), save_every, q, qd, a, L, out_t, out_j,
                                                        out_m, out_flags)
    else:
        n_saved, stop_flags, stop_step = _python_run(pk, U, float(dt), save_every, q, qd, a, L, out_t, out_j,
                                                     out_m, out_flags, integ)
    wall = _time.perf_counter() - t0
    values = dict(zip(("q", "qdot", "torque"), out_j[:, :n_saved]))
    values.update(zip(("force", "force_min", "force_max", "activation", "excitation", "fiber_length_norm",
                       "fiber_velocity_norm", "lmt"), out_m[:, :n_saved]))
    values["step_flags"] = out_flags[:n_saved]
    data_vars = {k: (_META[k][0], values[k], {"units": _META[k][1], "long_name": _META[k][2]})
                 for k in FORWARD_VARIABLES}
    coords = {"time": ("time", out_t[:n_saved], {"units": "s", "long_name": "time", "axis": "T"}),
              "joint": ("joint", list(m.joint_names)), "muscle": ("muscle", list(m.muscle_names))}
    ds = xr.Dataset(data_vars, coords=coords)
    status = ("completed" if stop_step < 0 else
              f"stopped at t = {stop_step * dt:.4f} s: {st.describe_flags(int(stop_flags))}")
    # a saved step carries the events since the previous one: counts of saved steps
    warnings = st.flag_warnings(st.tally_from_flags(ds["step_flags"].values), n_saved, "saved steps")
    if no_root:
        warnings.append(f"no static equilibrium at t = 0 for {', '.join(no_root)}: fibers start with the tendon "
                        "at slack length")
    if m.n_actuators:   # open loop prescribes the muscles' excitations only
        warnings.append(f"the model's ideal actuators ({', '.join(m.actuator_names)}) are idle (control 0) in a "
                        "forward run")
    ds.attrs.update({"Conventions": CONVENTIONS, "title": f"nmsim open-loop forward run, model {m.name}",
                     "source": f"nmsim {__version__}", "nmsim_version": __version__, "model": m.source,
                     "model_name": m.name, "run_status": status, "run_warnings": json.dumps(warnings),
                     "external_loads_file": "" if loads is None else loads.source,
                     "integrator": integrator, "dt_s": float(dt), "wall_time_s": wall,
                     "model_warnings": json.dumps([str(w) for w in getattr(m, "warnings", ())])})
    return annotate(ds, m)
