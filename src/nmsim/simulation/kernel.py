"""Compiled path: the whole closed-loop step as one numba kernel.

The algorithm is exactly that of :mod:`nmsim.simulation.reference` (see its
docstring); the tests compare the two. Parameters are packed once into flat
float64 arrays (:func:`pack_model`, :func:`pack_settings`), all work arrays are
allocated before the time loop, and the loop itself allocates nothing. Faults
are status codes (:mod:`nmsim.simulation.status`), never exceptions.

Scalar muscle functions mirror :mod:`nmsim.muscle.curves` (4), (5), (8) and
:mod:`nmsim.muscle.contraction` (2), (9)-(11); the constants come from there.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from nmsim.control.force_sharing.criteria import WIDTH_FLOOR
from nmsim.control.force_sharing.qp import qp_solve, qp_work_size
from nmsim.control.inner_loop import ACTIVE_FLOOR, INNER_MODE_CODES
from nmsim.muscle.contraction import TENDON_RUPTURE_STRAIN
from nmsim.muscle.curves import (
    A_MIN, FL_HIGH, FL_LOW, FL_SLOPE, FP_SCALE, FP_SHIFT, FP_SLOPE, FV_MAX, FV_MIN, FV_SLOPE, V_MAX, V_MIN,
)
from nmsim.simulation import status as st
from nmsim.simulation.reference import FIBER_MAX_ITER, FIBER_TOL, initial_state
from nmsim.simulation.settings import QD_LIMIT, Q_LIMIT

# Column layout of the packed muscle table.
FO, LO, LS, KT, TAU_A, TAU_D, LMT_REST = range(7)
N_MUSCLE_PARAMS = 7
# Layout of the packed skeleton vector.
M1, M2, L1, C1, C2, I1, I2, GRAV, HANGING, QR0, QR1 = range(11)
# Layout of the packed control vector.
KP0, KP1, KD0, KD1, KF, ALPHA, CRIT, INNER, DT_CTRL, SUBSTEPS, SAVE_EVERY = range(11)

_RUPTURE = 1.0 + TENDON_RUPTURE_STRAIN
_F_NONFINITE, _F_FIBER_RANGE, _F_RUPTURE, _F_RUNAWAY = st.FLAG_NONFINITE, st.FLAG_FIBER_RANGE, st.FLAG_TENDON_RUPTURE, st.FLAG_RUNAWAY
_F_NEWTON, _F_SLACK, _F_CLIPPED, _F_COLLAPSE = st.FLAG_FIBER_NEWTON, st.FLAG_TENDON_SLACK, st.FLAG_ACTIVATION_CLIPPED, st.FLAG_FIBER_COLLAPSE
_STOP = st.STOP_FLAGS
_LB_MIN, _LB_MAX = st.LBAR_VALID_MIN, st.LBAR_VALID_MAX
_QP_NOT_RUN = st.QP_NOT_RUN


# ---------------------------------------------------------------- muscle (scalar)
@njit(cache=True, inline="always")
def _sig(x):
    return 1.0 / (1.0 + math.exp(-x))


@njit(cache=True, inline="always")
def fl_s(L):
    """(4)."""
    return _sig(FL_SLOPE * (L - FL_LOW)) + _sig(-FL_SLOPE * (L - FL_HIGH)) - 1.0


@njit(cache=True, inline="always")
def dfl_s(L):
    s1 = _sig(FL_SLOPE * (L - FL_LOW))
    s2 = _sig(-FL_SLOPE * (L - FL_HIGH))
    return FL_SLOPE * (s1 * (1.0 - s1) - s2 * (1.0 - s2))


@njit(cache=True, inline="always")
def fp_s(L):
    """Passive force / fo."""
    return FP_SCALE * _sig(FP_SLOPE * (L - FP_SHIFT))


@njit(cache=True, inline="always")
def dfp_s(L):
    s = _sig(FP_SLOPE * (L - FP_SHIFT))
    return FP_SCALE * FP_SLOPE * s * (1.0 - s)


@njit(cache=True, inline="always")
def fv_s(v):
    """(5)."""
    if v >= V_MAX:
        return FV_MAX
    v = max(v, V_MIN)
    return 2.0 / (1.0 + math.exp(-FV_SLOPE * v))


@njit(cache=True)
def fiber_velocity_s(L, a, lmt, fo, lo, ls, kt):
    """(10) with (8)-(9): returns (vbar, d vbar / d L)."""
    a = max(a, A_MIN)
    lt = lmt - L * lo
    if lt > ls:
        ft = kt * (lt - ls) / ls
        dft = -kt * lo / ls
    else:
        ft = 0.0
        dft = 0.0
    fl = fl_s(L)
    num = ft - fp_s(L)
    den = a * fl
    f = (ft * fo - fp_s(L) * fo) / (a * fl * fo)
    if f < FV_MIN:
        return V_MIN, 0.0
    if f > FV_MAX:
        return V_MAX, 0.0
    dnum = dft - dfp_s(L)
    dden = a * dfl_s(L)
    df = (dnum * den - num * dden) / (den * den)
    return -math.log(2.0 / f - 1.0) / FV_SLOPE, 2.0 / (FV_SLOPE * f * (2.0 - f)) * df


@njit(cache=True)
def fiber_backward_euler_s(L0, a, lmt, h, fo, lo, ls, kt, v_guess):
    """Backward Euler on (10) for one muscle, Newton started from
    ``L0 + h v_guess``; returns (L, capped). Same iteration as the reference
    ``fiber_backward_euler``."""
    lo_b = L0 + h * V_MIN
    hi_b = L0 + h * V_MAX
    if math.isnan(v_guess):
        v_guess, _ = fiber_velocity_s(L0, a, lmt, fo, lo, ls, kt)
    L = min(max(L0 + h * v_guess, lo_b), hi_b)
    for _ in range(FIBER_MAX_ITER):
        v, dv = fiber_velocity_s(L, a, lmt, fo, lo, ls, kt)
        g = L - L0 - h * v
        if g < 0.0:
            lo_b = L
        elif g > 0.0:
            hi_b = L
        else:
            return L, False
        dg = 1.0 - h * dv
        if dg > 0.0:
            newton = L - g / dg
            if newton >= lo_b and newton <= hi_b:
                Ln = newton
            else:
                Ln = 0.5 * (lo_b + hi_b)
        else:
            Ln = 0.5 * (lo_b + hi_b)
        done = abs(Ln - L) <= FIBER_TOL * abs(L)
        L = Ln
        if done:
            return L, False
    return L, True


# ---------------------------------------------------------------- skeleton (13)
@njit(cache=True)
def skeleton_terms(sk, q0, q1, qd0, qd1, out):
    """Fill out[0:3] = d11, d12, d22; out[3:5] = C qd; out[5:7] = G."""
    m1, m2, l1, c1, c2, i1, i2, g = sk[M1], sk[M2], sk[L1], sk[C1], sk[C2], sk[I1], sk[I2], sk[GRAV]
    cos2 = math.cos(q1)
    out[0] = i1 + i2 + m1 * c1 * c1 + m2 * (l1 * l1 + c2 * c2 + 2.0 * l1 * c2 * cos2)
    out[1] = i2 + m2 * (c2 * c2 + l1 * c2 * cos2)
    out[2] = i2 + m2 * c2 * c2
    h = m2 * l1 * c2 * math.sin(q1)
    out[3] = -h * (2.0 * qd0 * qd1 + qd1 * qd1)
    out[4] = h * qd0 * qd0
    if sk[HANGING] > 0.5:
        t1, t12 = math.sin(q0), math.sin(q0 + q1)
    else:
        t1, t12 = math.cos(q0), math.cos(q0 + q1)
    out[6] = g * m2 * c2 * t12
    out[5] = g * (m1 * c1 + m2 * l1) * t1 + out[6]


# ---------------------------------------------------------------- the kernel
@njit(cache=True)
def closed_loop_kernel(mus, sk, R, ctrl, qdes, qddes, qdddes, q_init, a_init, lbar_init,
                       o_time, o_q, o_qd, o_qdes, o_qddes, o_taud, o_tau, o_fd, o_f, o_fmin, o_fmax,
                       o_a, o_u, o_lbar, o_vbar, o_lmt, o_qp, o_flags):
    """Run the closed loop; outputs are written into the preallocated ``o_*``.
    Returns ``(n_saved, stop_flags, stop_tick)`` (``stop_tick = -1`` when completed)."""
    nm = mus.shape[0]
    n_steps = qdes.shape[0] - 1
    kp0, kp1, kd0, kd1, kf = ctrl[KP0], ctrl[KP1], ctrl[KD0], ctrl[KD1], ctrl[KF]
    alpha, crit, inner = ctrl[ALPHA], int(ctrl[CRIT]), int(ctrl[INNER])
    dtc = ctrl[DT_CTRL]
    nsub = int(ctrl[SUBSTEPS])
    save_every = int(ctrl[SAVE_EVERY])
    h = dtc / nsub
    # work arrays: allocated once, before the loop
    A = np.empty((2, nm))
    for i in range(nm):
        A[0, i] = R[0, i] * mus[i, FO]
        A[1, i] = R[1, i] * mus[i, FO]
    w = np.empty(nm)
    c = np.empty(nm)
    lb = np.empty(nm)
    ub = np.empty(nm)
    x = np.empty(nm)
    b = np.empty(2)
    qpw = np.empty(qp_work_size(nm, 2))
    a = a_init.copy()
    L = lbar_init.copy()
    u = np.empty(nm)
    lmt = np.empty(nm)
    lmtd = np.empty(nm)
    ft = np.empty(nm)
    vb = np.empty(nm)
    fbmin = np.empty(nm)
    fbmax = np.empty(nm)
    fdes = np.empty(nm)
    terms = np.empty(7)
    vguess = np.empty(nm)
    q0, q1 = q_init[0], q_init[1]
    qd0, qd1 = 0.0, 0.0
    qr0, qr1 = sk[QR0], sk[QR1]
    n_saved = 0
    carry = 0
    for k in range(n_steps + 1):
        # ---- measure the state and check it
        flags = carry
        finite = math.isfinite(q0) and math.isfinite(q1) and math.isfinite(qd0) and math.isfinite(qd1)
        for i in range(nm):
            lmt[i] = mus[i, LMT_REST] - (R[0, i] * (q0 - qr0) + R[1, i] * (q1 - qr1))
            lmtd[i] = -(R[0, i] * qd0 + R[1, i] * qd1)
            if not math.isfinite(L[i]):
                finite = False
        if not finite:
            flags = _F_NONFINITE
        else:
            if abs(q0) > Q_LIMIT or abs(q1) > Q_LIMIT or abs(qd0) > QD_LIMIT or abs(qd1) > QD_LIMIT:
                flags |= _F_RUNAWAY
            for i in range(nm):
                lt = lmt[i] - L[i] * mus[i, LO]
                if L[i] <= 0.0:
                    flags |= _F_COLLAPSE
                if L[i] < _LB_MIN or L[i] > _LB_MAX:
                    flags |= _F_FIBER_RANGE
                if lt > _RUPTURE * mus[i, LS]:
                    flags |= _F_RUPTURE
                if lt < mus[i, LS]:
                    flags |= _F_SLACK
        stop = (flags & _STOP) != 0
        keep = stop or (k % save_every == 0)
        qp_status = _QP_NOT_RUN
        if not stop:
            # ---- outer loop (17)-(18)
            skeleton_terms(sk, q0, q1, qd0, qd1, terms)
            eta0 = qdddes[k, 0] + kp0 * (qdes[k, 0] - q0) + kd0 * (qddes[k, 0] - qd0)
            eta1 = qdddes[k, 1] + kp1 * (qdes[k, 1] - q1) + kd1 * (qddes[k, 1] - qd1)
            b[0] = terms[0] * eta0 + terms[1] * eta1 + terms[3] + terms[5]
            b[1] = terms[1] * eta0 + terms[2] * eta1 + terms[4] + terms[6]
            # ---- forces, fiber velocities, envelope (12), criterion terms
            for i in range(nm):
                fo, lo, ls, kt = mus[i, FO], mus[i, LO], mus[i, LS], mus[i, KT]
                ft[i] = kt * max(lmt[i] - L[i] * lo - ls, 0.0) / ls * fo
                vb[i], _ = fiber_velocity_s(L[i], a[i], lmt[i], fo, lo, ls, kt)
                act = fl_s(L[i]) * fv_s(vb[i])
                pas = fp_s(L[i])
                fbmin[i] = pas + A_MIN * act
                fbmax[i] = pas + 1.0 * act
                if crit == 20 or crit == 21:
                    w[i] = 1.0
                    c[i] = alpha if crit == 21 else 0.0
                    lb[i] = 0.0
                    ub[i] = np.inf
                else:
                    c[i] = 0.5 * (fbmin[i] + fbmax[i])
                    w[i] = 1.0 if crit == 25 else 1.0 / max(fbmax[i] - fbmin[i], WIDTH_FLOOR)
                    lb[i] = fbmin[i]
                    ub[i] = fbmax[i]
            qp_status, _ = qp_solve(w, c, lb, ub, A, b, x, qpw)
            # ---- inner loop
            for i in range(nm):
                fo, lo, ls, kt = mus[i, FO], mus[i, LO], mus[i, LS], mus[i, KT]
                fdes[i] = x[i] * fo
                vw = (lmtd[i] - ls * kf * (fdes[i] - ft[i]) / (kt * fo)) / lo
                act = max(fl_s(L[i]) * fv_s(vw), ACTIVE_FLOOR)
                raw = (ft[i] / fo - fp_s(L[i])) / act
                if raw > 1.0 or raw < A_MIN:
                    flags |= _F_CLIPPED
                aw = min(max(raw, A_MIN), 1.0)
                if inner == 0:
                    u[i] = aw
                else:
                    tau = mus[i, TAU_A] if aw >= a[i] else mus[i, TAU_D]
                    e = math.exp(-dtc / tau)
                    u[i] = min(max((aw - a[i] * e) / (1.0 - e), A_MIN), 1.0)
        # ---- record
        if keep:
            j = n_saved
            o_time[j] = k * dtc
            o_q[j, 0], o_q[j, 1] = q0, q1
            o_qd[j, 0], o_qd[j, 1] = qd0, qd1
            o_qdes[j, 0], o_qdes[j, 1] = qdes[k, 0], qdes[k, 1]
            o_qddes[j, 0], o_qddes[j, 1] = qddes[k, 0], qddes[k, 1]
            o_qp[j] = qp_status
            o_flags[j] = flags
            for i in range(nm):
                o_a[j, i] = a[i]
                o_lbar[j, i] = L[i]
                o_lmt[j, i] = lmt[i]
            if stop:
                for r in range(2):
                    o_taud[j, r] = np.nan
                    o_tau[j, r] = np.nan
                for i in range(nm):
                    o_fd[j, i] = np.nan
                    o_f[j, i] = np.nan
                    o_fmin[j, i] = np.nan
                    o_fmax[j, i] = np.nan
                    o_u[j, i] = np.nan
                    o_vbar[j, i] = np.nan
            else:
                o_taud[j, 0], o_taud[j, 1] = b[0], b[1]
                t0 = 0.0
                t1 = 0.0
                for i in range(nm):
                    t0 += R[0, i] * ft[i]
                    t1 += R[1, i] * ft[i]
                    fo = mus[i, FO]
                    o_fd[j, i] = fdes[i]
                    o_f[j, i] = ft[i]
                    o_fmin[j, i] = fbmin[i] * fo
                    o_fmax[j, i] = fbmax[i] * fo
                    o_u[j, i] = u[i]
                    o_vbar[j, i] = vb[i]
                o_tau[j, 0], o_tau[j, 1] = t0, t1
            n_saved += 1
        if stop:
            return n_saved, flags & _STOP, k
        if k == n_steps:
            break
        # ---- integrate one control step with u held
        carry = 0
        for i in range(nm):
            vguess[i] = np.nan       # first substep: explicit-Euler predictor
        for _ in range(nsub):
            for i in range(nm):
                tau = mus[i, TAU_A] if u[i] >= a[i] else mus[i, TAU_D]
                a[i] = u[i] + (a[i] - u[i]) * math.exp(-h / tau)
            t0 = 0.0
            t1 = 0.0
            for i in range(nm):
                fo, lo, ls, kt = mus[i, FO], mus[i, LO], mus[i, LS], mus[i, KT]
                lm = mus[i, LMT_REST] - (R[0, i] * (q0 - qr0) + R[1, i] * (q1 - qr1))
                f = kt * max(lm - L[i] * lo - ls, 0.0) / ls * fo
                t0 += R[0, i] * f
                t1 += R[1, i] * f
            skeleton_terms(sk, q0, q1, qd0, qd1, terms)
            r0 = t0 - terms[3] - terms[5]
            r1 = t1 - terms[4] - terms[6]
            det = terms[0] * terms[2] - terms[1] * terms[1]
            qdd0 = (terms[2] * r0 - terms[1] * r1) / det
            qdd1 = (terms[0] * r1 - terms[1] * r0) / det
            qd0 += h * qdd0
            qd1 += h * qdd1
            q0 += h * qd0
            q1 += h * qd1
            for i in range(nm):
                fo, lo, ls, kt = mus[i, FO], mus[i, LO], mus[i, LS], mus[i, KT]
                lm = mus[i, LMT_REST] - (R[0, i] * (q0 - qr0) + R[1, i] * (q1 - qr1))
                L0 = L[i]
                L[i], capped = fiber_backward_euler_s(L0, a[i], lm, h, fo, lo, ls, kt, vguess[i])
                vguess[i] = (L[i] - L0) / h   # next substep starts from this velocity
                if capped:
                    carry |= _F_NEWTON
    return n_saved, 0, -1


# ---------------------------------------------------------------- packing + driver
def pack_model(model):
    """Flat float64 arrays of a model: (muscle table n_m x 7, skeleton vector, R)."""
    if model.n_joints != 2:
        raise ValueError(f"the compiled kernel is for the two-link chain, got {model.n_joints} joints")
    mus = np.ascontiguousarray(np.stack([model.fo, model.lo, model.ls, model.Kt, model.tau_a,
                                         model.tau_d, model.lmt_rest], axis=1), dtype=float)
    sk = np.array([model.mass[0], model.mass[1], model.length[0], model.com[0], model.com[1],
                   model.inertia[0], model.inertia[1], model.gravity,
                   1.0 if model.angle_reference == "hanging" else 0.0,
                   model.q_rest[0], model.q_rest[1]], dtype=float)
    return mus, sk, np.ascontiguousarray(model.moment_arms, dtype=float)


def pack_settings(settings):
    """Flat float64 control vector of a :class:`RunSettings`."""
    alpha = settings.criterion.alpha
    return np.array([settings.kp[0], settings.kp[1], settings.kd[0], settings.kd[1], settings.kf,
                     0.0 if math.isnan(alpha) else alpha, settings.criterion.code,
                     INNER_MODE_CODES[settings.inner_loop], settings.dt_control, settings.substeps,
                     settings.save_every], dtype=float)


def allocate_outputs(n_save, nm):
    """The kernel's output arrays for ``n_save`` kept ticks, in call order."""
    two = [np.empty((n_save, 2)) for _ in range(6)]   # q, qd, qdes, qddes, taud, tau
    per_m = [np.empty((n_save, nm)) for _ in range(9)]  # fd, f, fmin, fmax, a, u, lbar, vbar, lmt
    return ([np.empty(n_save)] + two + per_m
            + [np.empty(n_save, dtype=np.int8), np.empty(n_save, dtype=np.int32)])


_OUT_NAMES = ("time", "q", "qdot", "q_des", "qdot_des", "torque_des", "torque", "force_des", "force",
              "force_min", "force_max", "activation", "excitation", "fiber_length_norm",
              "fiber_velocity_norm", "lmt", "qp_status", "step_flags")


def run_compiled(model, settings):
    """Run one closed loop on the compiled path; returns the same record dict as
    :func:`nmsim.simulation.reference.run_reference`."""
    q, qd, a, lbar, init_status = initial_state(model, settings)
    mus, sk, R = pack_model(model)
    ctrl = pack_settings(settings)
    n = settings.n_steps
    times = np.arange(n + 1) * settings.dt_control
    qdes, qddes, qdddes = (np.ascontiguousarray(v) for v in settings.trajectory.evaluate(times))
    n_save = n // settings.save_every + 2
    outs = allocate_outputs(n_save, model.n_muscles)
    n_saved, stop_flags, stop_tick = closed_loop_kernel(mus, sk, R, ctrl, qdes, qddes, qdddes, q, a, lbar, *outs)
    rec = {name: arr[:n_saved] for name, arr in zip(_OUT_NAMES, outs)}
    if stop_tick >= 0:
        rec["run_status"] = f"stopped at t = {times[stop_tick]:.4f} s: {st.describe_flags(int(stop_flags))}"
    else:
        rec["run_status"] = "completed"
    rec["initial_qp_status"] = int(init_status)
    return rec
