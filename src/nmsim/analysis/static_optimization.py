"""Static optimization: muscle activations and forces frame by frame from a measured motion.

For every frame of a motion (inverse kinematics, ``.mot``/``.sto``/CSV), as
OpenSim 4.6's ``StaticOptimization`` analysis with ``use_muscle_physiology``:

1. the coordinates, filtered as OpenSim's tools filter them
   (:class:`~nmsim.control.trajectory.MeasuredTrajectory`: pad, 3rd order
   Butterworth forward and backward at ``cutoff_hz``), and their analytic
   derivatives ``q, qdot, qddot``;
2. inverse dynamics ``torque_des = M(q) qddot + C(q, qdot) qdot + G(q) - tau_e(q, qdot)``
   (:func:`nmsim.skeleton.reduction.reduced_inverse_dynamics`; ``tau_e`` the model's
   passive elements, :mod:`nmsim.skeleton.forces`, as OpenSim's SO counts the model's
   non-muscle forces): what the muscles must give;
3. each muscle with its tendon held rigid (``lt = ls``), the law
   :func:`nmsim.muscle.families.dispatch.rigid_tendon_state`: fiber length from
   ``lmt - ls`` with the family's pennation, fiber velocity from ``dlmt/dt =
   -R^T qdot``, and the force linear in the activation,
   ``f = fo (fbar_passive + a fbar_active)`` with ``fbar_active`` the force at
   full activation (OpenSim's ``calcInextensibleTendonActiveFiberForce(s, 1)``,
   ``fal fv cos(phi)``). OpenSim overrides each muscle's whole actuation with
   ``a fo fbar_active``, so it leaves the passive force out; so does
   ``passive_force=False`` (the default), ``True`` adds it;
   the model's ideal actuators (:class:`nmsim.skeleton.forces.Actuator`) join the QP
   with the control squared as their term and their control bounds, as in OpenSim's SO,
   and their forces are the result's ``actuator_force``;
4. the criterion's QP (:mod:`nmsim.control.force_sharing`) in ``x = f/fo``
   under ``R diag(fo) x = torque_des`` and the muscles' force limits
   ``a in [a_min, 1]``: the criterion's own bounds are clipped into
   ``[fbar_passive + a_min fbar_active, fbar_passive + fbar_active]``. With
   ``activation-squared`` the QP is OpenSim's ``sum a^2`` (activation exponent 2).

The state table a criterion reads is filled as the closed loop fills it
(:func:`nmsim.simulation.kernel.control_tick`); its ``activation`` column is
the previous frame's solution, as OpenSim starts each frame from the last one
(``setDefaultActivation``); the first frame is solved twice, the second time
from the activations of the first.

A torque the muscles cannot produce never aborts the run: the QP returns the
closest achievable torque (then the criterion on it), ``qp_status`` is 1, and
``torque_residual = torque_des - torque - the actuators' torque`` says which
joint lacks how much (a reserve actuator would have to supply it).

The per-frame loop is compiled (:func:`so_kernel`): no Python per frame.

>>> import nmsim
>>> from nmsim.analysis.static_optimization import ARM26_MOTION
>>> ds = nmsim.static_optimization("arm26", ARM26_MOTION, t_start=0.25, t_end=0.75)
>>> ds.sizes["time"], int(ds.attrs["n_infeasible"])
(61, 0)
"""

from __future__ import annotations

import json
import math
import time as _time
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.typed import List

from nmsim.analysis.motion import check_span, load_motion, span_message, time_arg

from nmsim.control.force_sharing import criteria as cr
from nmsim.control.force_sharing.qp import QP_BAD_INPUT, QP_INFEASIBLE_FALLBACK, qp_solve_warm, qp_work_size
from nmsim.errors import OptionTypeError, OptionValueError
from nmsim.geometry.paths import path_eval
from nmsim.io.dataset import VARIABLE_META
from nmsim.models.builtin import motion_path
from nmsim.muscle.families import dispatch as fam
from nmsim.simulation import status as st
from nmsim.analysis.residuals import SHARE_LIMIT_DEFAULT, add_residual_report, check_share_limit
from nmsim.skeleton.forces import A_FORCE, add_passive_forces, fill_actuator_terms
from nmsim.skeleton.reduction import reduced_inverse_dynamics, reduction_workspace_size
from nmsim.skeleton.tree import TREE_OK

__all__ = ["static_optimization", "so_kernel", "SO_VARIABLES", "ARM26_MOTION"]

#: The IK motion of OpenSim's arm26 static-optimization test, shipped with nmsim (package
#: data: nmsim/models/builtin/motions/, see its README.md).
ARM26_MOTION = motion_path("arm26_static_optimization_InverseKinematics.mot")
#: Frames within this much (s) of t_start/t_end are kept: printed times carry 8 decimals.
TIME_TOL = 1e-9
#: A joint counts as short of torque at a frame when |torque_residual| exceeds this (N m);
#: the QP's own residual at a feasible frame is ~1e-12 N m.
RESIDUAL_TOL = 1e-6
#: Below this fbar_active (/fo) a muscle cannot be activated usefully: its activation is
#: reported as a_min (OpenSim's sum a^2 sends such a free activation to its lower bound).
ACTIVE_FLOOR = cr.WIDTH_FLOOR

#: Long names of the result's variables where they differ from nmsim.simulate's (same
#: names, dims and units: :data:`nmsim.io.dataset.VARIABLE_META`), then SO's own.
_SO_LONG_NAMES = {
    "q": "joint angle, filtered",
    "qdot": "joint angular velocity, filtered",
    "torque_des": "joint torque by inverse dynamics M qddot + C qdot + G, less the passive elements'",
    "torque": "joint torque R F produced by the muscle forces",
    "activation": "muscle activation a in [a_min, 1]",
    "force": "musculotendon force fo (fbar_passive + a fbar_active), rigid tendon",
    "force_min": "force at a = a_min, rigid tendon",
    "force_max": "force at a = 1, rigid tendon",
    "fiber_length_norm": "normalized fiber length lm/lo, rigid tendon",
    "fiber_velocity_norm": "normalized fiber velocity d(lm/lo)/dt, rigid tendon",
    "lmt": "musculotendon length",
    "qp_status": "QP status: 0 optimal, 1 infeasible -> closest achievable torque then criterion, "
                 "2 iteration cap, 3 bad input",
    "step_flags": "bitmask of events at this frame, see nmsim.codes",
}
_SO_OWN = {
    "qddot": (("time", "joint"), "rad/s^2", "joint angular acceleration, filtered"),
    "torque_residual": (("time", "joint"), "N m",
                        "torque_des - torque - the actuators' torque: what the muscles (and actuators) cannot produce (0 when feasible)"),
    "moment_arm": (("time", "joint", "muscle"), "m", "moment-arm matrix R = -dlmt/dq"),
}
#: (dims, units, long name) of the result's variables, in the result's order.
SO_VARIABLES = {name: _SO_OWN[name] if name in _SO_OWN else VARIABLE_META[name][:2] + (_SO_LONG_NAMES[name],)
                for name in ("q", "qdot", "qddot", "torque_des", "torque", "torque_residual", "activation", "force",
                             "force_min", "force_max", "fiber_length_norm", "fiber_velocity_norm", "lmt",
                             "moment_arm", "qp_status", "step_flags")}
_INT = {"qp_status": np.int8, "step_flags": np.int32}


# ---------------------------------------------------------------- compiled part
class SOWork(NamedTuple):
    """Workspace of :func:`so_kernel` (allocated once per run)."""

    lmt: np.ndarray      # (m,) m
    lmt_dot: np.ndarray  # (m,) m/s
    R: np.ndarray        # (n, m) m
    A: np.ndarray        # (n, m + n_act) R diag(fo), then the actuators' optimal forces; N m or N
    state: np.ndarray    # (m, N_STATE) criterion input
    w: np.ndarray
    c: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    x: np.ndarray        # (m + n_act,) QP solution: f/fo, then the actuators' controls
    a_prev: np.ndarray   # (m,) the previous frame's activation
    tau: np.ndarray      # (n,) N m
    skeleton_ws: np.ndarray
    qp_ws: np.ndarray
    path_ws: np.ndarray
    act_cols: np.ndarray  # (n_act, n) each actuator's generalized forces at unit control and q
    fp_lmt: np.ndarray    # (n_p,) the path forces' path lengths, m (nmsim.skeleton.forces.add_passive_forces)
    fp_R: np.ndarray      # (n, n_p) their moment arms
    fp_ws: np.ndarray     # their paths' powers workspace


class SOOutputs(NamedTuple):
    """The kernel's result arrays, one row per frame (see :data:`SO_VARIABLES`)."""

    torque_des: np.ndarray
    torque: np.ndarray
    torque_residual: np.ndarray
    activation: np.ndarray
    force: np.ndarray
    force_min: np.ndarray
    force_max: np.ndarray
    fiber_length_norm: np.ndarray
    fiber_velocity_norm: np.ndarray
    lmt: np.ndarray
    moment_arm: np.ndarray
    actuator_force: np.ndarray
    qp_status: np.ndarray
    step_flags: np.ndarray


def allocate_outputs(n_frames, n_joints, n_muscles, n_actuators=0) -> SOOutputs:
    shapes = {"j": (n_joints,), "m": (n_muscles,), "jm": (n_joints, n_muscles), "": (), "a": (n_actuators,)}
    kinds = {"torque_des": "j", "torque": "j", "torque_residual": "j", "moment_arm": "jm",
             "qp_status": "", "step_flags": "", "actuator_force": "a"}
    return SOOutputs(*(np.empty((n_frames,) + shapes[kinds.get(name, "m")], dtype=_INT.get(name, float))
                       for name in SOOutputs._fields))


@njit(cache=True)
def make_so_work(pk):
    """An :class:`SOWork` for the packed model ``pk``."""
    n = pk.red.ni
    m = pk.mus.shape[0]
    v = m + pk.actuators.shape[0]     # the QP's variables: muscles, then actuators
    deg = pk.paths.max_degree[0]
    npf = pk.fpath_table.shape[0]
    return SOWork(np.empty(m), np.empty(m), np.empty((n, m)), np.zeros((n, v)), np.empty((m, cr.N_STATE)),
                  np.empty(v), np.empty(v), np.empty(v), np.empty(v), np.zeros(v), np.empty(m), np.empty(n),
                  np.empty(reduction_workspace_size(pk.tree.parent.shape[0], pk.tree.qstart[-1])),
                  np.zeros(qp_work_size(v, n)), np.empty(n * (deg + 1)), np.zeros((pk.actuators.shape[0], n)),
                  np.zeros(npf), np.zeros((n, npf)), np.zeros(n * (pk.fpaths.max_degree[0] + 1)))


@njit(cache=True, error_model="numpy", _nrt=False)
def so_frame(pk, crit, crit_params, passive, q, qd, qdd, ext, wk):
    """One frame: inverse dynamics less the external loads' generalized forces ``ext``
    (N m or N) into ``wk.tau``, paths, the rigid-tendon
    state table (``activation`` column from ``wk.a_prev``), the criterion's
    terms clipped into the force limits, and the QP into ``wk.x``. Returns
    ``(qp_status, flags)``."""
    nm = pk.mus.shape[0]
    nj = q.shape[0]
    flags = 0
    if reduced_inverse_dynamics(pk.tree, pk.red, q, qd, qdd, wk.tau, wk.skeleton_ws) != TREE_OK:
        flags |= st.FLAG_NONFINITE
    # the muscles' share: less the passive elements'
    add_passive_forces(pk.forces, pk.fpaths, pk.fpath_table, q, qd, -1.0, wk.tau, wk.fp_lmt, wk.fp_R, wk.fp_ws)
    for j in range(nj):                                        # and the external loads'
        wk.tau[j] -= ext[j]
    path_eval(pk.paths, q, wk.lmt, wk.R, wk.path_ws)
    for j in range(nj):
        if not (math.isfinite(q[j]) and math.isfinite(qd[j]) and math.isfinite(qdd[j])):
            flags |= st.FLAG_NONFINITE
        if q[j] < pk.path_box[j, 0] or q[j] > pk.path_box[j, 1]:
            flags |= st.FLAG_PATH_EXTRAPOLATED
    for i in range(nm):
        p = pk.mus[i]
        code = pk.family[i]
        s = 0.0
        for j in range(nj):
            s -= wk.R[j, i] * qd[j]
        wk.lmt_dot[i] = s
        L, v, fpas, act = fam.rigid_tendon_state(code, wk.lmt[i], s, p)
        if not passive:
            fpas = 0.0
        amin = fam.a_min(code, p)
        L_lo, L_hi, _ = fam.valid_ranges(code, p)
        if L < L_lo or L > L_hi:
            flags |= st.FLAG_FIBER_RANGE
        if wk.lmt[i] < p[fam.LS]:
            flags |= st.FLAG_TENDON_SLACK
        if cr.fill_state_row(wk.state[i], p[fam.FO], fpas + amin * act, fpas + act, fpas, act, wk.a_prev[i], L, v):
            flags |= st.FLAG_ENVELOPE_CLAMPED
        for j in range(nj):
            wk.A[j, i] = wk.R[j, i] * p[fam.FO]
    crit(crit_params, wk.state, wk.w[:nm], wk.c[:nm], wk.lb[:nm], wk.ub[:nm])
    for i in range(nm):
        # the criterion's bounds clipped into the muscle's force limits (monotone: lb <= ub stays)
        lo = wk.state[i, cr.FBAR_MIN]
        hi = wk.state[i, cr.FBAR_MAX]
        wk.lb[i] = min(max(wk.lb[i], lo), hi)
        wk.ub[i] = min(max(wk.ub[i], lo), hi)
    fill_actuator_terms(pk.tree, pk.red, pk.actuators, q, nm, wk.w, wk.c, wk.lb, wk.ub, wk.A,   # the actuators':
                        wk.act_cols, wk.skeleton_ws, pk.fpaths, wk.fp_lmt, wk.fp_R, wk.fp_ws)   # control^2, bounds
    status, _ = qp_solve_warm(wk.w, wk.c, wk.lb, wk.ub, wk.A, wk.tau, wk.x, wk.qp_ws)   # from the last frame's lambda
    return status, flags


@njit(cache=True, error_model="numpy", _nrt=False)
def _activation_of(pk, i, xi, row):
    """The activation of force ``xi`` (/fo): ``(xi - fbar_passive)/fbar_active`` in [a_min, 1];
    a_min when the muscle has (almost) no active force to give."""
    amin = fam.a_min(pk.family[i], pk.mus[i])
    act = row[cr.FBAR_ACTIVE]
    if not act > ACTIVE_FLOOR or not math.isfinite(xi):
        return amin
    return min(max((xi - row[cr.FBAR_PASSIVE]) / act, amin), 1.0)


@njit(cache=True, error_model="numpy")
def so_kernel(pk, crits, crit_params, passive, q, qd, qdd, ext, out):
    """Static optimization of every frame ``k`` of ``q, qd, qdd`` (n_frames x
    n_joints; rad, rad/s, rad/s^2), the external loads' generalized forces ``ext``
    (n_frames x n_joints, N m or N; zeros without loads) with criterion ``crits[0]`` (a numba typed
    list holding one first-class terms function) and its ``crit_params``;
    ``passive`` adds the passive fiber force. Writes row ``k`` of every array
    of ``out`` (:class:`SOOutputs`)."""
    crit = crits[0]
    wk = make_so_work(pk)
    nm = pk.mus.shape[0]
    nj = q.shape[1]
    for i in range(nm):
        wk.a_prev[i] = fam.a_min(pk.family[i], pk.mus[i])
    for k in range(q.shape[0]):
        status, flags = so_frame(pk, crit, crit_params, passive, q[k], qd[k], qdd[k], ext[k], wk)
        if k == 0:   # the first frame has no previous one: solve again from its own activations
            for i in range(nm):
                wk.a_prev[i] = _activation_of(pk, i, wk.x[i], wk.state[i])
            status, flags = so_frame(pk, crit, crit_params, passive, q[k], qd[k], qdd[k], ext[k], wk)
        out.qp_status[k] = status
        out.step_flags[k] = flags
        for i in range(nm):
            row = wk.state[i]
            fo = row[cr.FO]
            a = _activation_of(pk, i, wk.x[i], row)
            wk.a_prev[i] = a
            out.activation[k, i] = a
            out.force[k, i] = wk.x[i] * fo
            out.force_min[k, i] = row[cr.FBAR_MIN] * fo
            out.force_max[k, i] = row[cr.FBAR_MAX] * fo
            out.fiber_length_norm[k, i] = row[cr.LBAR]
            out.fiber_velocity_norm[k, i] = row[cr.VBAR]
            out.lmt[k, i] = wk.lmt[i]
        for j in range(nj):
            tq = 0.0
            for i in range(nm):
                tq += wk.A[j, i] * wk.x[i]
                out.moment_arm[k, j, i] = wk.R[j, i]
            ta = 0.0
            for a in range(pk.actuators.shape[0]):
                ta += wk.A[j, nm + a] * wk.x[nm + a]
            out.torque_des[k, j] = wk.tau[j]
            out.torque[k, j] = tq
            out.torque_residual[k, j] = wk.tau[j] - tq - ta
        for a in range(pk.actuators.shape[0]):
            out.actuator_force[k, a] = wk.x[nm + a] * pk.actuators[a, A_FORCE]
    return 0


# ---------------------------------------------------------------- Python boundary
def _criterion_list(criterion):
    lst = List.empty_list(cr.CRITERION_TYPE)
    lst.append(criterion.terms)
    return lst


def _frames(times, t_start, t_end):
    lo, hi = check_span(times, t_start, t_end)
    keep = (times >= lo - TIME_TOL) & (times <= hi + TIME_TOL)
    if not keep.any():
        raise OptionValueError(span_message(lo, hi, "holds no frame of the motion"))
    return times[keep]


def static_optimization(model, motion, *, criterion="activation-squared", alpha=None, cutoff_hz=6.0,
                        t_start=None, t_end=None, passive_force=False, allow_out_of_range=False,
                        external_loads=None, actuators=None, actuator_share_limit=SHARE_LIMIT_DEFAULT):
    """Static optimization of ``motion`` on ``model``: per frame, the
    activations and forces that produce the inverse-dynamics torques and
    minimize the criterion (see the module docstring for the method).

    Parameters
    ----------
    model : :class:`nmsim.Model`, built-in name (``"arm26"``) or model file.
    motion : motion file (``.mot``/``.sto`` of OpenSim, or CSV: time then one
        column per joint, rad), its columns mapped onto the model's joints
        (other columns, e.g. markers, are ignored); or a
        :class:`~nmsim.control.trajectory.SampledTrajectory` (used as is).
    criterion : any criterion of nmsim (``"activation-squared"``, OpenSim's
        ``sum a^2``; 20, 21, 25, 27; a :class:`~nmsim.control.force_sharing.criteria.Criterion`).
    alpha : the shift of criterion (21).
    cutoff_hz : low-pass cut-off of the coordinates (Hz), as OpenSim's
        ``lowpass_cutoff_frequency_for_coordinates``; 0 or None: unfiltered.
    t_start, t_end : the frames kept (s, inclusive; default the whole motion),
        within the motion and ``t_start < t_end``
        (:func:`nmsim.analysis.motion.check_span`, as for :func:`nmsim.track`).
        The frames are the motion file's own samples.
    passive_force : add the passive fiber force to the muscle force (OpenSim's
        SO leaves it out; default False, as OpenSim).
    allow_out_of_range : use a motion far outside the model's joint ranges
        (refused by default: most likely degrees read as radians,
        :func:`nmsim.analysis.motion.check_motion_range`).
    external_loads : an OpenSim ExternalLoads XML file or an
        :class:`~nmsim.io.external_loads.ExternalLoads` (ground reactions): their
        generalized forces are taken off the inverse-dynamics torque (as in
        :func:`nmsim.inverse_dynamics`).
    actuators : reserve and residual actuators added to the model for this run: an
        OpenSim actuator-set file (:func:`nmsim.io.actuator_set.read_actuator_set`) or
        a list of :class:`~nmsim.skeleton.forces.Actuator`.
    actuator_share_limit : with actuators, frames where one supplies more than this share
        of a coordinate's gross generalized force are flagged (``actuator_share``,
        ``actuator_over_limit``, a ``run_warnings`` line each:
        :func:`nmsim.analysis.residuals.add_residual_report`; default 0.05).

    Returns an :class:`xarray.Dataset` with dims ``time``, ``joint``,
    ``muscle`` and the variables of :data:`SO_VARIABLES`; attrs record the
    criterion, the model (TOML), the motion file, the cut-off, the frame and
    infeasible-frame counts (``n_infeasible``, ``n_infeasible_per_joint``)
    and ``run_warnings``.

    >>> import nmsim
    >>> ds = nmsim.static_optimization("arm26", ARM26_MOTION, t_start=0.5, t_end=0.52)
    >>> ds.activation.dims, float(abs(ds.torque_residual).max()) < 1e-6
    (('time', 'muscle'), True)
    """
    import xarray as xr

    from nmsim import __version__
    from nmsim.io.dataset import CONVENTIONS, annotate
    from nmsim.models import Model, load_model
    from nmsim.simulation.data import pack_model

    from nmsim.analysis.inverse_dynamics import _loads, with_actuators

    t0 = _time.perf_counter()
    m = with_actuators(model if isinstance(model, Model) else load_model(model), actuators)
    m.check_drivers("static optimization")
    loads = _loads(external_loads, m)
    crit = cr.get_criterion(criterion, alpha=alpha)
    t_start = time_arg("t_start", t_start)
    t_end = time_arg("t_end", t_end)
    actuator_share_limit = check_share_limit(actuator_share_limit)
    if not isinstance(passive_force, bool):
        raise OptionTypeError(f"passive_force must be True or False, "
                              f"got {type(passive_force).__name__} {passive_force!r}")
    tr, motion_file = load_motion(motion, m, cutoff_hz, keep_measured=True, allow_out_of_range=allow_out_of_range)
    times = _frames(np.asarray(tr.time, dtype=float), t_start, t_end)
    q, qd, qdd = (np.ascontiguousarray(v, dtype=float) for v in tr.evaluate(times))
    ext = np.zeros_like(q) if loads is None else loads.generalized_forces_at(m, times, q)
    pk = pack_model(m)
    out = allocate_outputs(times.size, m.n_joints, m.n_muscles, m.n_actuators)
    t1 = _time.perf_counter()
    so_kernel(pk, _criterion_list(crit), np.ascontiguousarray(crit.params(), dtype=float), passive_force,
              q, qd, qdd, ext, out)
    t2 = _time.perf_counter()

    values = dict(out._asdict(), q=q, qdot=qd, qddot=qdd)
    data_vars = {name: (dims, values[name], {"units": units, "long_name": long_name})
                 for name, (dims, units, long_name) in SO_VARIABLES.items()}
    coords = {"time": ("time", times, {"units": "s", "long_name": "time", "axis": "T"}),
              "joint": ("joint", list(m.joint_names)), "muscle": ("muscle", list(m.muscle_names))}
    if m.n_actuators:   # reserves and residuals: each one's force per frame, named as in the model
        coords["actuator"] = ("actuator", list(m.actuator_names))
        data_vars["actuator_force"] = (("time", "actuator"), out.actuator_force,
                                       {"units": "N m or N", "long_name": "ideal actuator's generalized force, "
                                                                         "optimal force x control"})
    ds = xr.Dataset(data_vars, coords=coords)
    status = out.qp_status
    short = np.abs(out.torque_residual) > RESIDUAL_TOL
    n_infeasible = int(np.sum(status == QP_INFEASIBLE_FALLBACK))
    per_joint = {str(j): int(n) for j, n in zip(m.joint_names, short.sum(axis=0))}
    warnings = []
    if n_infeasible:
        k, j = np.unravel_index(int(np.argmax(np.abs(out.torque_residual))), out.torque_residual.shape)
        warnings.append(f"{n_infeasible} of {times.size} frames infeasible: the muscles cannot produce "
                        f"the inverse-dynamics torque there (qp_status = 1); the largest residual is "
                        f"{out.torque_residual[k, j]:.6g} N m at {m.joint_names[j]}, t = {times[k]:.6g} s "
                        f"(torque_residual)")
    n_failed = int(np.sum((status != 0) & (status != QP_INFEASIBLE_FALLBACK)))
    if n_failed:
        warnings.append(f"the QP failed on {n_failed} frames (qp_status 2: iteration cap, "
                        f"{QP_BAD_INPUT}: bad input, e.g. non-finite motion)")
    if np.any(out.step_flags & st.FLAG_PATH_EXTRAPOLATED):
        warnings.append("some frames lie outside the model's path box: the paths extrapolate there "
                        "(step_flags bit 256)")
    ds.attrs.update({
        "Conventions": CONVENTIONS,
        "title": f"nmsim static optimization, criterion {crit.label}, model {m.name}",
        "source": f"nmsim {__version__}",
        "analysis": "static_optimization",
        "method": ("inverse dynamics, rigid tendon, force = fo (passive + a active(a=1)), criterion QP "
                   "under a in [a_min, 1] (OpenSim 4.6 StaticOptimization with use_muscle_physiology)"),
        "criterion": crit.equation or crit.name,
        "criterion_name": crit.name,
        "criterion_params": json.dumps([float(v) for v in crit.params()]),
        "model": m.source,
        "model_name": m.name,
        "motion_file": motion_file,
        "external_loads_file": "" if loads is None else loads.source,
        "cutoff_hz": float(getattr(tr, "cutoff_hz", None) or 0.0),
        "passive_force": int(passive_force),
        "t_start": float(times[0]),
        "t_end": float(times[-1]),
        "n_frames": int(times.size),
        "n_infeasible": n_infeasible,
        "n_infeasible_per_joint": json.dumps(per_joint),
        "n_qp_failed": n_failed,
        "residual_tol": RESIDUAL_TOL,
        "wall_time_s": t2 - t0,
        "kernel_time_s": t2 - t1,
        "run_warnings": json.dumps(warnings),
    })
    if m.n_actuators:   # which reserve or residual carries more than its share, when (residuals.py)
        add_residual_report(ds, m, muscle_forces=out.torque, external=ext, limit=actuator_share_limit)
    return annotate(ds, m)


def write_sto(ds, prefix, *, force=False):
    """Write ``PREFIX_activation.sto`` and ``PREFIX_force.sto`` (OpenSim 4.x
    storage files, one column per muscle named as OpenSim's Static
    Optimization names them, the bare muscle name). Returns the two paths."""
    from nmsim.io import opensim_files as of

    muscles = [str(x) for x in ds.muscle.values]
    paths = []
    for var, title in (("activation", "Static Optimization activations"), ("force", "Static Optimization forces")):
        vals = np.asarray(ds[var].values, float)
        text = of._format_table(title, muscles, ds.time.values, [vals[:, i] for i in range(len(muscles))])
        paths.append(of._write(sto_paths(prefix)[var], text, force))
    return tuple(paths)


def sto_paths(prefix) -> dict:
    """The files :func:`write_sto` writes for ``prefix``: ``{"activation": ..., "force": ...}``."""
    p = str(prefix)
    return {"activation": Path(p + "_activation.sto"), "force": Path(p + "_force.sto")}
