"""The closed loop of Section 4, compiled: it composes the laws and owns no physics.

One control step of ``dt_control`` seconds (:func:`control_tick`):

1. measure: ``lmt(q)``, ``R(q)`` (paths), ``dlmt/dt = -R^T qd``, tendon forces
   (11), fiber velocities (10), envelope (12) (or, with ``envelope = "reachable"``,
   the forces at the activations reachable by the next tick:
   :func:`reachable_envelope`); check the state (:mod:`nmsim.simulation.status`);
2. outer loop (17)-(18) -> ``Gamma_d``; the criterion's compiled terms and
   the exact QP -> ``F_d``, whose torque is ``Gamma_d`` less the model's passive
   elements' (:mod:`nmsim.skeleton.forces`; none in the paper's models);
3. inner loop -> excitation ``u``, held for the step (sample and hold); with
   ``reserve_cover > 0`` the coordinate actuators also take that share of the
   muscles' torque shortfall ``R (F_d - F)`` (:func:`cover_shortfall`);

then ``substeps`` steps of the integrator
(:func:`nmsim.simulation.integrators.split.split_step`), each after the plant's applied
forces at that substep (:func:`substep_forces`: the external loads, which the controller
knows, and the perturbations, which it does not). With a sensory or force-feedback delay
or noise (docs/experiments.md), step 2 sees the state through :func:`sense` and step 3's
excitations carry :func:`motor_noise`; without them the tick is unchanged. Faults are status
codes, never exceptions. Inputs: one :class:`~nmsim.simulation.data.PackedModel`,
one :class:`~nmsim.simulation.data.PackedSettings`, the criterion as a numba
first-class function, the sampled trajectory, the initial state and the
:class:`~nmsim.simulation.data.Outputs` (run ``r`` of them).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from nmsim.control.computed_torque import computed_torque
from nmsim.control.force_sharing import criteria as cr
from nmsim.control.force_sharing.qp import qp_solve_warm
from nmsim.control.inner_loop import excitation
from nmsim.geometry.paths import lengthening_speed, path_eval
from nmsim.muscle.families import dispatch as fam
from nmsim.simulation import data as dt
from nmsim.simulation import status as st
from nmsim.simulation.integrators.split import split_step
from nmsim.simulation.noise import sample_index, standard_normal
from nmsim.simulation.perturbation import perturbation_forces
from nmsim.skeleton.forces import A_FORCE, add_passive_forces, fill_actuator_terms, load_forces


@njit(cache=True, error_model="numpy", _nrt=False)
def measure(pk, q, qd, a, L, wk, paths_current=False):
    """Step 1: paths, forces and state flags at ``(q, qd, a, L)``; fills
    ``wk.lmt``, ``wk.lmt_dot``, ``wk.R``, ``wk.ft``. ``paths_current``: the
    caller guarantees ``wk.lmt`` and ``wk.R`` already hold ``lmt(q)``,
    ``R(q)`` (the split step leaves them so), and they are not re-evaluated.
    Returns the flags."""
    nm = pk.mus.shape[0]
    nj = q.shape[0]
    if not paths_current:
        path_eval(pk.paths, q, wk.lmt, wk.R, wk.path_ws)
    finite = True
    for j in range(nj):
        finite = finite and math.isfinite(q[j]) and math.isfinite(qd[j])
    for i in range(nm):
        wk.lmt_dot[i] = lengthening_speed(wk.R, qd, i)
        wk.ft[i] = fam.output_force(pk.family[i], L[i], a[i], wk.lmt[i], wk.lmt_dot[i], pk.mus[i])
        finite = finite and math.isfinite(L[i]) and math.isfinite(a[i]) and math.isfinite(wk.ft[i])
    if not finite:
        return st.FLAG_NONFINITE
    flags = 0
    for j in range(nj):
        if abs(q[j]) > pk.runaway[j, 0] or abs(qd[j]) > pk.runaway[j, 1]:   # by the coordinate's unit
            flags |= st.FLAG_RUNAWAY
        if q[j] < pk.path_box[j, 0] or q[j] > pk.path_box[j, 1]:
            flags |= st.FLAG_PATH_EXTRAPOLATED
    for i in range(nm):
        p = pk.mus[i]
        lt = fam.tendon_length(pk.family[i], wk.lmt[i], L[i], p)
        L_lo, L_hi, lt_rupture = fam.valid_ranges(pk.family[i], p)
        if L[i] <= 0.0:
            flags |= st.FLAG_FIBER_COLLAPSE
        if L[i] < L_lo or L[i] > L_hi:
            flags |= st.FLAG_FIBER_RANGE
        if lt > lt_rupture:
            flags |= st.FLAG_TENDON_RUPTURE
        if lt < p[fam.LS]:
            flags |= st.FLAG_TENDON_SLACK
    return flags


@njit(cache=True, error_model="numpy", _nrt=False)
def external_forces(pk, g, q, out, work):
    """``out`` (n,) = the external loads' generalized forces (N m or N) at substep ``g`` of
    the run (row g of ``pk.loads``, the last row past the end) and the independent q
    (:func:`nmsim.skeleton.forces.load_forces`). Returns the first non-zero tree status, else 0."""
    ng = pk.loads.shape[0]
    if ng == 0:
        for j in range(out.shape[0]):
            out[j] = 0.0
        return 0
    return load_forces(pk.tree, pk.red, pk.loads[min(g, ng - 1)], pk.load_info, q, out, work)


@njit(cache=True, error_model="numpy")
def reachable_envelope(family, L, v, a, h, p):
    """``(fbar_min, fbar_max, fbar_passive, fbar_active)`` (/fo): the tendon forces the
    fiber carries at its state ``(L, v)`` at the activations that the activation
    dynamics (1) reach from ``a`` in ``h`` s (one control step) under ``u = a_min`` and
    ``u = 1``, and (12)'s passive and active parts at ``(L, v)``. The forces the muscle
    can deliver by the next tick, a sub-interval of the instantaneous envelope (12),
    which assumes any activation in ``[a_min, 1]`` now (``RunSettings.envelope =
    "reachable"``)."""
    a_lo, a_hi = reachable_activations(family, a, h, p)
    return fam.envelope_reaching(family, L, v, a_lo, a_hi, p)


@njit(cache=True, error_model="numpy")
def reachable_activations(family, a, h, p):
    """``(a_lo, a_hi)``: the activations that the activation dynamics (1) reach from ``a`` in
    ``h`` s under ``u = a_min`` and ``u = 1`` (the ends of :func:`reachable_envelope`)."""
    return (fam.activation_step(family, fam.a_min(family, p), a, h, p),
            fam.activation_step(family, 1.0, a, h, p))


@njit(inline="always", cache=True, error_model="numpy", _nrt=False)
def tick_velocity_envelope(family, L, a, lmt, lmt_dot, v_root, reachable, a_lo, a_hi, p):
    """``(v (1/s), fbar_min, fbar_max, fbar_passive, fbar_active)`` (/fo) of a muscle at a
    tick: the fiber velocity and the envelope (12) at it, with its ends at ``a_lo`` and
    ``a_hi`` if ``reachable`` (:func:`reachable_activations`), else the instantaneous one.
    ``v_root``: the last substep's velocity where it solved the dynamics at L itself
    (``Work.v_root``), taken as the velocity; NaN: the family's velocity law
    (:func:`~nmsim.muscle.families.dispatch.velocity_envelope`, one call with the envelope).
    Inlined into its callers: called, it cost the paper's control tick about 0.2 µs of its
    2 µs (benchmarks/tick_profile.py paper: the envelopes 0.58 against 0.50 µs, the whole
    loop 12.8-13.0 against 11.6-12.0 ms per simulated second)."""
    if math.isnan(v_root):
        if reachable:
            return fam.velocity_envelope_reaching(family, L, a, lmt, lmt_dot, a_lo, a_hi, p)
        return fam.velocity_envelope(family, L, a, lmt, lmt_dot, p)
    if reachable:
        fmin, fmax, fpas, act = fam.envelope_reaching(family, L, v_root, a_lo, a_hi, p)
    else:
        fmin, fmax, fpas, act = fam.envelope(family, L, v_root, p)
    return v_root, fmin, fmax, fpas, act


@njit(cache=True, error_model="numpy", _nrt=False)
def cover_shortfall(nm, share, wk):
    """The coordinate actuators take ``share`` (in [0, 1]) of the muscles' torque
    shortfall at this tick, ``s = R (F_des - F)`` (N m or N: the QP's forces less the
    tendon forces of the current state, which the force loop reaches only over the next
    ticks), held over the step like the QP's controls. On each coordinate ``j`` the
    actuators whose column (generalized force per unit control, ``wk.A[:, nm + k]``) is
    non-zero on ``j`` alone split ``share s_j`` by the QP's weighted least norm,
    ``du_k = (A_jk / w_k) share s_j / sum_k' (A_jk'^2 / w_k')``, each clipped into what is
    left of its control bounds. A shortfall on a coordinate without such an actuator
    stays with the outer loop's feedback. Adds to the controls ``wk.act_u``; the tick
    then turns them into ``wk.act_f`` (the recorded ``actuator_force``). Returns True when a
    control was clipped (the tick's FLAG_RESERVE_CLIPPED)."""
    nj = wk.R.shape[0]
    na = wk.act_u.shape[0]
    clipped = False
    for j in range(nj):
        s = 0.0
        for i in range(nm):
            s += wk.R[j, i] * (wk.fdes[i] - wk.ft[i])
        if s == 0.0:
            continue
        norm = 0.0
        for k in range(na):
            if _single_coordinate(wk.A, nm + k, j):
                norm += wk.A[j, nm + k] * wk.A[j, nm + k] / wk.w[nm + k]
        if norm == 0.0:
            continue
        for k in range(na):
            if _single_coordinate(wk.A, nm + k, j):
                u = wk.act_u[k] + wk.A[j, nm + k] / wk.w[nm + k] * share * s / norm
                wk.act_u[k] = min(max(u, wk.lb[nm + k]), wk.ub[nm + k])
                clipped = clipped or wk.act_u[k] != u
    return clipped


@njit(inline="always", cache=True, error_model="numpy", _nrt=False)
def _single_coordinate(A, col, j):
    """Whether column ``col`` of ``A`` is non-zero on row ``j`` and on no other."""
    if A[j, col] == 0.0:
        return False
    for r in range(A.shape[0]):
        if r != j and A[r, col] != 0.0:
            return False
    return True


@njit(cache=True, error_model="numpy", _nrt=False)
def control_tick(pk, ps, crit, k, q, qd, a, L, q_des, qd_des, qdd_des, wk):
    """Steps 2-3 at tick ``k`` (after :func:`measure`): fills ``wk.torque_des``,
    ``wk.vb``, ``wk.state`` (envelope), ``wk.x``, ``wk.fdes`` and ``wk.u``.
    Returns ``(qp_status, flags)``; the envelope is stored as a valid
    interval (:func:`~nmsim.control.force_sharing.criteria.fill_state_row`),
    and a tick where it had to be clamped is flagged FLAG_ENVELOPE_CLAMPED.
    With a sensory delay or noise the outer loop sees ``q``, ``qd`` through
    :func:`sense`, with a force delay the force loop sees the tendon forces of an
    earlier tick, and with motor noise the excitations carry it (:func:`motor_noise`).
    A muscle whose last substep solved its contraction dynamics at L directly
    (``wk.v_root``, :func:`~nmsim.muscle.families.dispatch.velocity_is_step_root`:
    millard2012's damped tendon) takes that step's velocity instead of its velocity
    law's, and the envelope at it."""
    nm = pk.mus.shape[0]
    nj = q.shape[0]
    sc = ps.scalars
    flags = 0
    sensed = (sc[dt.SENSORY_DELAY] != 0.0 or sc[dt.NOISE_Q] != 0.0 or sc[dt.NOISE_QDOT] != 0.0
              or sc[dt.FORCE_DELAY] != 0.0)
    if sensed:
        sense(ps, k, q, qd, wk)
        computed_torque(pk.tree, pk.red, wk.q_s, wk.qd_s, q_des, qd_des, qdd_des, ps.kp, ps.kd, wk.eta,
                        wk.torque_des, wk.skeleton_ws)
    else:
        computed_torque(pk.tree, pk.red, q, qd, q_des, qd_des, qdd_des, ps.kp, ps.kd, wk.eta, wk.torque_des,
                        wk.skeleton_ws)
    for i in range(nm):
        p = pk.mus[i]
        reachable = sc[dt.ENVELOPE] == dt.ENVELOPE_REACHABLE
        a_lo = a_hi = 0.0
        if reachable:
            a_lo, a_hi = reachable_activations(pk.family[i], a[i], sc[dt.DT_CONTROL], p)
        v, fmin, fmax, fpas, act = tick_velocity_envelope(pk.family[i], L[i], a[i], wk.lmt[i], wk.lmt_dot[i],
                                                          wk.v_root[i], reachable, a_lo, a_hi, p)
        wk.vb[i] = v
        if cr.fill_state_row(wk.state[i], p[fam.FO], fmin, fmax, fpas, act, a[i], L[i], v):
            flags |= st.FLAG_ENVELOPE_CLAMPED
        for j in range(nj):
            wk.A[j, i] = wk.R[j, i] * p[fam.FO]
    crit(ps.crit_params, wk.state, wk.w[:nm], wk.c[:nm], wk.lb[:nm], wk.ub[:nm])
    if pk.actuators.shape[0] > 0:    # the actuators' terms and columns
        fill_actuator_terms(pk.tree, pk.red, pk.actuators, q, nm, wk.w, wk.c, wk.lb, wk.ub, wk.A, wk.act_cols,
                            wk.skeleton_ws, pk.fpaths, wk.fp_lmt, wk.fp_R, wk.fp_ws)
    # the muscles' and actuators' share: the outer loop's torque less the passive elements' and the
    # external loads' (wk.tau_ext, at this tick; wk.tau is free here)
    for j in range(nj):
        wk.tau[j] = wk.torque_des[j] - wk.tau_ext[j]
    add_passive_forces(pk.forces, pk.fpaths, pk.fpath_table, q, qd, -1.0, wk.tau, wk.fp_lmt, wk.fp_R, wk.fp_ws)
    status, _ = qp_solve_warm(wk.w, wk.c, wk.lb, wk.ub, wk.A, wk.tau, wk.x, wk.qp_ws)   # from the last tick's lambda
    for k in range(pk.actuators.shape[0]):      # held over the step, like the excitations
        wk.act_u[k] = wk.x[nm + k]
    mode = int(sc[dt.INNER_MODE])
    for i in range(nm):
        p = pk.mus[i]
        wk.fdes[i] = wk.x[i] * p[fam.FO]
        u, clipped = excitation(mode, pk.family[i], wk.fdes[i], wk.ft_s[i] if sensed else wk.ft[i], L[i],
                                wk.lmt[i], wk.lmt_dot[i], a[i], sc[dt.KF], sc[dt.DT_CONTROL], p)
        wk.u[i] = u
        if clipped:
            flags |= st.FLAG_ACTIVATION_CLIPPED
    if sc[dt.MOTOR_NOISE] != 0.0:
        flags |= motor_noise(ps, k, nj, wk.u)
    if sc[dt.RESERVE_COVER] > 0.0 and pk.actuators.shape[0] > 0:
        if cover_shortfall(nm, sc[dt.RESERVE_COVER], wk):
            flags |= st.FLAG_RESERVE_CLIPPED
    for k in range(pk.actuators.shape[0]):
        wk.act_f[k] = wk.act_u[k] * pk.actuators[k, A_FORCE]
    return status, flags


@njit(cache=True, error_model="numpy", _nrt=False)
def _ring(hist, k, d, values, out):
    """Push ``values`` as tick ``k`` into the ring ``hist`` (d + 1 rows) and write into ``out``
    the values of tick ``k - d`` (of tick 0 before tick d: the first measurement)."""
    rows = hist.shape[0]
    slot = k % rows
    for j in range(values.shape[0]):
        hist[slot, j] = values[j]
    src = (k - d) % rows if k >= d else 0
    for j in range(values.shape[0]):
        out[j] = hist[src, j]


@njit(cache=True, error_model="numpy", _nrt=False)
def sense(ps, k, q, qd, wk):
    """What the controller senses at tick ``k``: the outer loop's ``wk.q_s``, ``wk.qd_s``
    (rad or m, rad/s or m/s) are ``q``, ``qd`` of ``d = sensory_delay`` ticks before
    (:func:`_ring`), plus Gaussian noise of SD ``sensory_noise_q``, ``sensory_noise_qdot``
    (seeded, :mod:`nmsim.simulation.noise`: channels ``j`` and ``n + j`` of the tick);
    the force loop's ``wk.ft_s`` (N) the tendon forces ``force_delay`` ticks before."""
    sc = ps.scalars
    nj = q.shape[0]
    nm = wk.ft.shape[0]
    n_ch = 2 * nj + nm
    seed = np.int64(sc[dt.SEED])
    _ring(wk.hist_q, k, int(sc[dt.SENSORY_DELAY]), q, wk.q_s)
    _ring(wk.hist_qd, k, int(sc[dt.SENSORY_DELAY]), qd, wk.qd_s)
    _ring(wk.hist_ft, k, int(sc[dt.FORCE_DELAY]), wk.ft, wk.ft_s)
    if sc[dt.NOISE_Q] != 0.0 or sc[dt.NOISE_QDOT] != 0.0:
        for j in range(nj):
            wk.q_s[j] += sc[dt.NOISE_Q] * standard_normal(seed, sample_index(k, j, n_ch))
            wk.qd_s[j] += sc[dt.NOISE_QDOT] * standard_normal(seed, sample_index(k, nj + j, n_ch))


@njit(cache=True, error_model="numpy", _nrt=False)
def motor_noise(ps, k, nj, u):
    """Signal-dependent motor noise (Harris and Wolpert 1998) on the excitations of tick
    ``k``: ``u_i (1 + motor_noise xi_i)``, ``xi_i`` N(0, 1) (seeded: channel ``2 n + i``
    of the tick), clipped into [0, 1]; held over the step like the excitation. Returns
    FLAG_NOISE_CLIPPED when some excitation was clipped, else 0."""
    sc = ps.scalars
    nm = u.shape[0]
    n_ch = 2 * nj + nm
    seed = np.int64(sc[dt.SEED])
    flags = 0
    for i in range(nm):
        v = u[i] * (1.0 + sc[dt.MOTOR_NOISE] * standard_normal(seed, sample_index(k, 2 * nj + i, n_ch)))
        if v < 0.0 or v > 1.0:
            flags = st.FLAG_NOISE_CLIPPED
        u[i] = min(max(v, 0.0), 1.0)
    return flags


@njit(cache=True, error_model="numpy", _nrt=False)
def substep_forces(pk, g, h, q, qd, wk):
    """The plant's applied generalized forces at substep ``g`` (time ``g h`` s): the
    external loads' into ``wk.tau_ext`` (:func:`external_forces`) and the perturbations'
    into ``wk.tau_pert`` (:func:`nmsim.simulation.perturbation.perturbation_forces`);
    each only where the run has them. Returns FLAG_NONFINITE when a tree pass failed."""
    flags = 0
    if pk.loads.shape[0] > 0 and external_forces(pk, g, q, wk.tau_ext, wk.skeleton_ws) != 0:
        flags |= st.FLAG_NONFINITE
    if pk.perturb.shape[0] > 0 and perturbation_forces(pk.tree, pk.red, pk.perturb, g * h, q, qd, wk.tau_pert,
                                                       wk.pert_ws, wk.skeleton_ws) != 0:
        flags |= st.FLAG_NONFINITE
    return flags


@njit(inline="always", cache=True, error_model="numpy", _nrt=False)
def _keep(arr, r, j, values, blank):
    """``arr[r, j, :] = values`` (NaN if ``blank``), unless ``arr`` has no rows (a variable not kept)."""
    if arr.shape[1] > 0:
        for k in range(values.shape[0]):
            arr[r, j, k] = np.nan if blank else values[k]


@njit(cache=True, error_model="numpy", _nrt=False)
def record(out, r, j, t, q, qd, a, L, q_des, qd_des, wk, qp_status, flags, stopped):
    """Write tick ``j`` of run ``r`` into the outputs (NaN for the quantities
    of a stop tick, where no control was computed). An output allocated with
    no rows (``shape[1] == 0``, a variable not kept) is skipped."""
    nm = a.shape[0]
    nj = q.shape[0]
    out.time[r, j] = t
    out.qp_status[r, j] = qp_status
    out.step_flags[r, j] = flags
    _keep(out.q, r, j, q, False)
    _keep(out.qdot, r, j, qd, False)
    _keep(out.q_des, r, j, q_des, False)
    _keep(out.qdot_des, r, j, qd_des, False)
    _keep(out.torque_des, r, j, wk.torque_des, stopped)
    _keep(out.activation, r, j, a, False)
    _keep(out.fiber_length_norm, r, j, L, False)
    _keep(out.lmt, r, j, wk.lmt, False)
    _keep(out.force_des, r, j, wk.fdes, stopped)
    _keep(out.force, r, j, wk.ft, stopped)
    _keep(out.excitation, r, j, wk.u, stopped)
    _keep(out.fiber_velocity_norm, r, j, wk.vb, stopped)
    _keep(out.actuator_force, r, j, wk.act_f, stopped)
    if out.torque.shape[1] > 0:
        for k in range(nj):
            tau = 0.0
            for i in range(nm):
                tau += wk.R[k, i] * wk.ft[i]
            out.torque[r, j, k] = np.nan if stopped else tau
    if out.moment_arm.shape[1] > 0:
        for k in range(nj):
            for i in range(nm):
                out.moment_arm[r, j, k, i] = wk.R[k, i]
    for i in range(nm):
        fo = wk.state[i, cr.FO]
        if out.force_min.shape[1] > 0:
            out.force_min[r, j, i] = np.nan if stopped else wk.state[i, cr.FBAR_MIN] * fo
        if out.force_max.shape[1] > 0:
            out.force_max[r, j, i] = np.nan if stopped else wk.state[i, cr.FBAR_MAX] * fo


@njit(inline="always", cache=True, error_model="numpy", _nrt=False)
def count_tick(tally, qp_status, flags):
    """Add one tick to the run's tally (:mod:`nmsim.codes`): its QP status
    (a stop tick solves none) and each flag bit set."""
    if qp_status >= 0:
        tally[st.TALLY_QP + qp_status] += 1
    for b in range(st.N_FLAG_BITS):
        if (flags >> b) & 1:
            tally[st.TALLY_FLAGS + b] += 1


@njit(cache=True, error_model="numpy")
def loop_tick(pk, ps, crits, r, k, q, qd, a, L, qdes, qddes, qdddes, out, n_saved, carry, pending, tally, wk,
              paths_current):
    """Tick ``k`` of run ``r``: measure, control (criterion ``crits[r]``),
    count (``tally``, every tick) and record when the tick is kept. ``carry``
    holds the integrator's flags since the last tick; ``pending`` (2 int64:
    flags, worst QP status) the events of the unsaved ticks since the last
    saved one, so that a saved tick carries the OR of the flags and the worst
    QP status of its block (a stop tick, which solves no QP, keeps
    ``QP_NOT_RUN`` unless a tick of its block did worse than optimal);
    ``paths_current`` as in :func:`measure`. Returns ``(n_saved, flags, stop)``."""
    flags = measure(pk, q, qd, a, L, wk, paths_current) | carry
    stop = (flags & st.STOP_FLAGS) != 0
    qp_status = st.QP_NOT_RUN
    if not stop:
        qp_status, cflags = control_tick(pk, ps, crits[r], k, q, qd, a, L, qdes[k], qddes[k], qdddes[k], wk)
        flags |= cflags
    count_tick(tally, qp_status, flags)
    if stop or k % int(ps.scalars[dt.SAVE_EVERY]) == 0:
        if stop:
            row_qp = pending[1] if pending[1] > st.QP_OPTIMAL else st.QP_NOT_RUN
        else:
            row_qp = max(pending[1], qp_status)
        record(out, r, n_saved, k * ps.scalars[dt.DT_CONTROL], q, qd, a, L, qdes[k], qddes[k], wk,
               row_qp, flags | pending[0], stop)
        n_saved += 1
        pending[0] = 0
        pending[1] = st.QP_NOT_RUN
    else:
        pending[0] |= flags
        pending[1] = max(pending[1], qp_status)
    return n_saved, flags, stop


@njit(cache=True, error_model="numpy")
def closed_loop_kernel(pk, ps, crits, r, qdes, qddes, qdddes, q0, a0, L0, out, tally):
    """Run closed loop ``r`` (its criterion is ``crits[r]``) from rest at
    ``(q0, a0, L0)``; writes run ``r`` of ``out`` and adds every tick to
    ``tally`` (int64, :data:`nmsim.codes.N_TALLY`, zeroed by the caller).
    Returns ``(n_saved, stop_flags, stop_tick)`` (``stop_tick = -1`` when
    completed)."""
    wk = dt.make_work_for(pk, ps)
    q = q0.copy()
    qd = qddes[0].copy() if ps.scalars[dt.START_MOVING] != 0.0 else np.zeros_like(q0)
    a = a0.copy()
    L = L0.copy()
    nsub = int(ps.scalars[dt.SUBSTEPS])
    h = ps.scalars[dt.DT_CONTROL] / nsub
    n_steps = qdes.shape[0] - 1
    for i in range(L.shape[0]):
        wk.state[i, cr.FO] = pk.mus[i, fam.FO]
    n_saved = np.int64(0)   # not the literal 0: numba would compile the tick for it too
    carry = np.int64(0)
    pending = np.array([0, st.QP_NOT_RUN], dtype=np.int64)
    applied = pk.loads.shape[0] > 0 or pk.perturb.shape[0] > 0
    for k in range(n_steps + 1):
        if applied:
            carry |= substep_forces(pk, k * nsub, h, q, qd, wk)
        n_saved, flags, stop = loop_tick(pk, ps, crits, r, k, q, qd, a, L, qdes, qddes, qdddes, out, n_saved,
                                         carry, pending, tally, wk, k > 0)   # after a split step the paths are current
        if stop:
            return n_saved, flags & st.STOP_FLAGS, k
        if k == n_steps:
            break
        carry = 0
        for i in range(nsub):
            if applied and i > 0:
                carry |= substep_forces(pk, k * nsub + i, h, q, qd, wk)
            carry |= split_step(pk, wk.u, h, q, qd, a, L, wk)
    return n_saved, 0, -1


@njit(parallel=True, cache=True)
def batch_driver(pks, pss, crits, traj_idx, qdes, qddes, qdddes, q0, a0, L0, out, result, tally):
    """Run ``len(pks)`` closed loops in parallel (``numba.prange``): run ``r``
    has model ``pks[r]``, settings ``pss[r]``, criterion ``crits[r]``,
    trajectory ``traj_idx[r]`` of the stacked ``qdes``...; ``result[r] =
    (n_saved, stop_flags, stop_tick)``; ``tally[r]`` the run's counts over
    every tick (int64, :data:`nmsim.codes.N_TALLY`, zeroed by the caller)."""
    n = np.int64(len(pks))
    for k in prange(n):
        r = np.int64(k)   # the prange index is unsigned; typed Lists take int64
        t = traj_idx[r]
        ns, fl, tick = closed_loop_kernel(pks[r], pss[r], crits, r, qdes[t], qddes[t], qdddes[t],
                                          q0[r], a0[r], L0[r], out, tally[r])
        result[r, 0] = ns
        result[r, 1] = fl
        result[r, 2] = tick


def run_python_loop(pk, ps, crits, qdes, qddes, qdddes, q0, a0, L0, out, tally, integrator):
    """The loop of :func:`closed_loop_kernel` driven from Python with a
    non-compiled integrator (``integrator.advance``, e.g. Radau) between the
    same compiled ticks (:func:`loop_tick`). For oracles only (slow). The
    integrator returns event flags; a failed step (FLAG_INTEGRATOR_FAILED)
    stops the run at the next tick."""
    wk = dt.make_work_for(pk, ps)
    q, a, L = q0.copy(), a0.copy(), L0.copy()
    qd = qddes[0].copy() if ps.scalars[dt.START_MOVING] != 0.0 else np.zeros_like(q0)
    wk.state[:, cr.FO] = pk.mus[:, fam.FO]
    dtc = ps.scalars[dt.DT_CONTROL]
    n_steps = qdes.shape[0] - 1
    n_saved, carry = 0, 0
    pending = np.array([0, st.QP_NOT_RUN], dtype=np.int64)
    for k in range(n_steps + 1):
        n_saved, flags, stop = loop_tick(pk, ps, crits, 0, k, q, qd, a, L, qdes, qddes, qdddes, out, n_saved,
                                         carry, pending, tally, wk, False)
        if stop:
            return n_saved, flags & st.STOP_FLAGS, k
        if k == n_steps:
            break
        carry = int(integrator.advance(pk, wk.u.copy(), dtc, q, qd, a, L, wk))
    return n_saved, 0, -1
