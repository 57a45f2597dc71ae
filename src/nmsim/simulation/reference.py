"""Reference path: the closed loop of Section 4 as readable NumPy.

Slow (Python per step) but plain; the compiled kernel in
:mod:`nmsim.simulation.kernel` implements the same algorithm and the tests
compare the two. One control step of ``dt_control`` seconds:

1. measure: ``lmt`` (15), ``ft`` (11), ``vbar`` (10), envelope (12);
2. outer loop (17)-(18) -> ``Gamma_d``; criterion + exact QP -> ``F_d``;
3. inner loop -> excitation ``u``, held for the step (sample and hold);
4. ``substeps`` integration steps of ``h``: activation (1) solved exactly,
   skeleton (13) by semi-implicit Euler with the current tendon forces, then the
   stiff fiber ODE (10) by backward Euler at the new ``a`` and ``lmt``, each
   muscle's scalar equation solved by Newton safeguarded by bisection inside
   the bracket ``lbar0 + h [V_MIN, V_MAX]`` (which always holds the root).
"""

from __future__ import annotations

import numpy as np

from nmsim.control.computed_torque import computed_torque
from nmsim.control.force_sharing.qp import solve_qp
from nmsim.control.inner_loop import excitation, wanted_activation
from nmsim.geometry import musculotendon_length, musculotendon_velocity
from nmsim.muscle.activation import activation_rate, activation_step
from nmsim.muscle.contraction import (
    TENDON_RUPTURE_STRAIN,
    fiber_velocity,
    fiber_velocity_dlbar,
    output_force,
    tendon_length,
)
from nmsim.muscle.curves import A_MIN, V_MAX, V_MIN, fl, fp
from nmsim.muscle.envelope import force_envelope
from nmsim.simulation import status as st
from nmsim.simulation.status import QP_NOT_RUN
from nmsim.simulation.settings import QD_LIMIT, Q_LIMIT
from nmsim.skeleton import forward_dynamics, gravity_torque

#: Newton iteration cap of the fiber solve (bisection alone needs ~50 from h*1.37).
FIBER_MAX_ITER = 60
#: Relative step size at which the fiber Newton stops (a few ulp).
FIBER_TOL = 4e-16

VARIABLES = ("q", "qdot", "q_des", "qdot_des", "torque_des", "torque", "force_des", "force",
             "force_min", "force_max", "activation", "excitation", "fiber_length_norm",
             "fiber_velocity_norm", "lmt")


def fiber_backward_euler(lbar0, a, lmt, h, fo, lo, ls, Kt, v_guess=None):
    """One backward-Euler step of the contraction dynamics (10) over ``h`` s.

    Solves ``L = lbar0 + h gcd(L, a, lmt)`` per muscle, Newton started from
    ``lbar0 + h v_guess`` (default: the explicit-Euler predictor; the
    integrator passes the previous substep's velocity, which saves one
    evaluation of (10) per solve). The root lies in ``lbar0 + h [V_MIN, V_MAX]``
    because ``gcd`` is bounded; Newton steps that leave the current bracket are
    replaced by bisection. Returns ``(L, capped)`` with ``capped`` True where the
    iteration cap was reached.
    """
    lo_b = lbar0 + h * V_MIN
    hi_b = lbar0 + h * V_MAX
    if v_guess is None:
        v_guess = fiber_velocity(lbar0, a, lmt, fo, lo, ls, Kt)
    L = np.clip(lbar0 + h * v_guess, lo_b, hi_b)
    active = np.ones(L.shape, dtype=bool)
    for _ in range(FIBER_MAX_ITER):
        g = L - lbar0 - h * fiber_velocity(L, a, lmt, fo, lo, ls, Kt)
        lo_b = np.where(active & (g < 0.0), L, lo_b)
        hi_b = np.where(active & (g > 0.0), L, hi_b)
        dg = 1.0 - h * fiber_velocity_dlbar(L, a, lmt, fo, lo, ls, Kt)
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = L - g / dg
        bisect = ~((dg > 0.0) & (newton >= lo_b) & (newton <= hi_b))
        L_new = np.where(bisect, 0.5 * (lo_b + hi_b), newton)
        done = (np.abs(L_new - L) <= FIBER_TOL * np.abs(L)) | (g == 0.0)
        L = np.where(active, np.where(g == 0.0, L, L_new), L)
        active &= ~done
        if not active.any():
            break
    return L, active


def _equilibrium_fiber(a, lmt, fo, lo, ls, Kt):
    """Fiber lengths at rest (vbar = 0, fv = 1): roots of
    ``ft(L) - fp(L) fo - a fl(L) fo`` by bisection on ``[0.05, (lmt - ls)/lo]``;
    where no root exists (slack tendon at any fiber length) the upper end."""
    hi = (lmt - ls) / lo
    lo_ = np.minimum(np.full_like(hi, 0.05), hi)

    def resid(L):
        return output_force(L, lmt, fo, lo, ls, Kt) - fp(L) * fo - a * fl(L) * fo

    has_root = resid(lo_) > 0.0
    for _ in range(200):
        mid = 0.5 * (lo_ + hi)
        pos = resid(mid) > 0.0
        lo_, hi = np.where(pos, mid, lo_), np.where(pos, hi, mid)
    return np.where(has_root, 0.5 * (lo_ + hi), (lmt - ls) / lo)


def initial_state(model, settings):
    """Rest at ``q_des(0)`` in static equilibrium.

    The joint torques must equal ``G(q0)``. The forces come from the run's own
    criterion with its bounds intersected with the envelope (12) at ``vbar = 0``
    (a criterion without bounds would otherwise ask for forces a resting muscle
    cannot hold); fiber lengths follow from the tendon (2), iterated 5 times
    because the envelope depends on ``lbar``. The activation is then chosen so
    each fiber is exactly at rest (``fv* = 1``) and ``lbar`` re-solved from (7).
    Returns ``(q, qd, a, lbar, qp_status)``.
    """
    fo, lo, ls, Kt = model.fo, model.lo, model.ls, model.Kt
    q_des, _, _ = settings.trajectory.evaluate(np.array([0.0]))
    q = q_des[0].copy()
    qd = np.zeros_like(q)
    lmt = musculotendon_length(model, q)
    tau = gravity_torque(model, q)
    A = model.moment_arms * fo
    lbar = (lmt - ls) / lo
    status = 0
    for _ in range(5):
        fmin, fmax = force_envelope(lbar, 0.0)
        w, c, lb, ub = settings.criterion.qp_terms(fmin, fmax)
        res = solve_qp(w, c, np.maximum(lb, fmin), np.minimum(ub, fmax), A, tau)
        status = res.status
        force = res.x * fo
        lbar = (lmt - ls * (1.0 + force / (Kt * fo))) / lo
    a = np.clip((force / fo - fp(lbar)) / fl(lbar), A_MIN, 1.0)
    lbar = _equilibrium_fiber(a, lmt, fo, lo, ls, Kt)
    return q, qd, a, lbar, status


def _state_flags(model, q, qd, lbar, lmt):
    """Flags of a measured state (see :mod:`nmsim.simulation.status`)."""
    flags = 0
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.all(np.isfinite(lbar))):
        return st.FLAG_NONFINITE
    if np.any(np.abs(q) > Q_LIMIT) or np.any(np.abs(qd) > QD_LIMIT):
        flags |= st.FLAG_RUNAWAY
    if np.any(lbar <= 0.0):
        flags |= st.FLAG_FIBER_COLLAPSE
    if np.any((lbar < st.LBAR_VALID_MIN) | (lbar > st.LBAR_VALID_MAX)):
        flags |= st.FLAG_FIBER_RANGE
    lt = tendon_length(lmt, lbar, model.lo)
    if np.any(lt > (1.0 + TENDON_RUPTURE_STRAIN) * model.ls):
        flags |= st.FLAG_TENDON_RUPTURE
    if np.any(lt < model.ls):
        flags |= st.FLAG_TENDON_SLACK
    return flags


def controller(model, settings, q, qd, a, lbar, q_des, qd_des, qdd_des, qp=solve_qp):
    """One evaluation of the cascade at a control tick. Returns a dict of the
    measured and commanded quantities of that tick (SI units)."""
    fo, lo, ls, Kt = model.fo, model.lo, model.ls, model.Kt
    lmt = musculotendon_length(model, q)
    lmt_dot = musculotendon_velocity(model, q, qd)
    force = output_force(lbar, lmt, fo, lo, ls, Kt)
    vbar = fiber_velocity(lbar, a, lmt, fo, lo, ls, Kt)
    torque_des = computed_torque(model, q, qd, q_des, qd_des, qdd_des, settings.kp, settings.kd)
    fbar_min, fbar_max = force_envelope(lbar, vbar)
    w, c, lb, ub = settings.criterion.qp_terms(fbar_min, fbar_max)
    res = qp(w, c, lb, ub, model.moment_arms * fo, torque_des)
    force_des = res.x * fo
    raw = wanted_activation(force_des, force, lbar, lmt_dot, fo, lo, ls, Kt, settings.kf, clip=False)
    a_w = np.clip(raw, A_MIN, 1.0)
    u = excitation(settings.inner_loop, a_w, a, settings.dt_control, model.tau_a, model.tau_d)
    flags = st.FLAG_ACTIVATION_CLIPPED if np.any((raw > 1.0) | (raw < A_MIN)) else 0
    return {
        "q": q, "qdot": qd, "q_des": q_des, "qdot_des": qd_des, "torque_des": torque_des,
        "torque": model.moment_arms @ force, "force_des": force_des, "force": force,
        "force_min": fbar_min * fo, "force_max": fbar_max * fo, "activation": a, "excitation": u,
        "fiber_length_norm": lbar, "fiber_velocity_norm": vbar, "lmt": lmt,
        "qp_status": res.status, "flags": flags,
    }


def integrate_control_step(model, settings, q, qd, a, lbar, u):
    """Advance the plant over one control step with ``u`` held. Returns
    ``(q, qd, a, lbar, flags)``."""
    h = settings.dt
    fo, lo, ls, Kt = model.fo, model.lo, model.ls, model.Kt
    flags = 0
    v_guess = None
    for _ in range(settings.substeps):
        a = activation_step(u, a, h, model.tau_a, model.tau_d)
        force = output_force(lbar, musculotendon_length(model, q), fo, lo, ls, Kt)
        qdd = forward_dynamics(model, q, qd, model.moment_arms @ force)
        qd = qd + h * qdd
        q = q + h * qd
        lbar0 = lbar
        lbar, capped = fiber_backward_euler(lbar0, a, musculotendon_length(model, q), h, fo, lo, ls, Kt, v_guess)
        v_guess = (lbar - lbar0) / h
        if capped.any():
            flags |= st.FLAG_FIBER_NEWTON
    return q, qd, a, lbar, flags


def plant_rhs(model, u, x):
    """Right-hand side of the full plant state ``x = (q, qd, a, lbar)`` with the
    excitation ``u`` held: (13), (1) and (10). Units: rad/s, rad/s^2, 1/s, 1/s."""
    nj, nm = model.n_joints, model.n_muscles
    q, qd, a, lbar = x[:nj], x[nj:2 * nj], x[2 * nj:2 * nj + nm], x[2 * nj + nm:]
    lmt = musculotendon_length(model, q)
    force = output_force(lbar, lmt, model.fo, model.lo, model.ls, model.Kt)
    qdd = forward_dynamics(model, q, qd, model.moment_arms @ force)
    da = activation_rate(u, a, model.tau_a, model.tau_d)
    dl = fiber_velocity(lbar, a, lmt, model.fo, model.lo, model.ls, model.Kt)
    return np.concatenate([qd, qdd, da, dl])


def integrate_control_step_radau(model, settings, q, qd, a, lbar, u, rtol=1e-10, atol=1e-12):
    """The stiff reference integrator: the same control step solved by
    ``scipy.integrate.solve_ivp(method="Radau")`` at tight tolerances. Used by the
    convergence tests, never by default. Returns ``(q, qd, a, lbar, flags)``."""
    from scipy.integrate import solve_ivp

    nj, nm = model.n_joints, model.n_muscles
    x0 = np.concatenate([q, qd, a, lbar])
    sol = solve_ivp(lambda t, x: plant_rhs(model, u, x), (0.0, settings.dt_control), x0,
                    method="Radau", rtol=rtol, atol=atol)
    x = sol.y[:, -1]
    return x[:nj], x[nj:2 * nj], x[2 * nj:2 * nj + nm], x[2 * nj + nm:], 0 if sol.success else st.FLAG_FIBER_NEWTON


def run_reference(model, settings, *, qp=solve_qp, progress=None, integrator=None):
    """Run the closed loop on the reference path.

    Returns a dict: one array per name of :data:`VARIABLES` with the time axis
    first, plus ``time``, ``qp_status``, ``step_flags``, ``run_status`` (a
    string) and ``initial_qp_status``. Ticks are kept every ``save_every``; when
    the run stops early the last tick kept is the one where it stopped.
    ``progress`` is an optional callable given the fraction done; ``integrator``
    replaces :func:`integrate_control_step` (e.g. by
    :func:`integrate_control_step_radau`).
    """
    q, qd, a, lbar, init_status = initial_state(model, settings)
    n = settings.n_steps
    times = np.arange(n + 1) * settings.dt_control
    q_des_all, qd_des_all, qdd_des_all = settings.trajectory.evaluate(times)
    rows = {name: [] for name in VARIABLES}
    kept_t, qp_status, step_flags = [], [], []
    run_status = "completed"
    carry_flags = 0
    for k in range(n + 1):
        lmt = musculotendon_length(model, q)
        sflags = _state_flags(model, q, qd, lbar, lmt) | carry_flags
        stop = bool(sflags & st.STOP_FLAGS)
        if stop:
            rec = {name: np.full_like(np.asarray(v, dtype=float), np.nan) for name, v in rows_template(model).items()}
            rec.update(q=q, qdot=qd, activation=a, fiber_length_norm=lbar, lmt=lmt,
                       q_des=q_des_all[k], qdot_des=qd_des_all[k])
            rec["qp_status"], rec["flags"] = QP_NOT_RUN, sflags
        else:
            rec = controller(model, settings, q, qd, a, lbar, q_des_all[k], qd_des_all[k], qdd_des_all[k], qp)
            rec["flags"] |= sflags
        if stop or k % settings.save_every == 0:
            for name in VARIABLES:
                rows[name].append(np.array(rec[name], dtype=float))
            kept_t.append(times[k])
            qp_status.append(rec["qp_status"])
            step_flags.append(rec["flags"])
        if stop:
            run_status = f"stopped at t = {times[k]:.4f} s: {st.describe_flags(sflags & st.STOP_FLAGS)}"
            break
        if k == n:
            break
        q, qd, a, lbar, carry_flags = (integrator or integrate_control_step)(model, settings, q, qd, a, lbar,
                                                                              rec["excitation"])
        if progress is not None and k % 100 == 0:
            progress((k + 1) / n)
    out = {name: np.stack(v) for name, v in rows.items()}
    out.update(time=np.array(kept_t), qp_status=np.array(qp_status, dtype=np.int8),
               step_flags=np.array(step_flags, dtype=np.int32), run_status=run_status,
               initial_qp_status=int(init_status))
    return out


def rows_template(model):
    """Zero arrays with each variable's per-tick shape (used for stop ticks)."""
    nj, nm = model.n_joints, model.n_muscles
    shapes = {"q": nj, "qdot": nj, "q_des": nj, "qdot_des": nj, "torque_des": nj, "torque": nj}
    return {name: np.zeros(shapes.get(name, nm)) for name in VARIABLES}
