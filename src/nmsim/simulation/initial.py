"""The initial state of a closed-loop run: rest at ``q_des(0)`` in static equilibrium."""

from __future__ import annotations

import numpy as np

from nmsim.control.force_sharing import criteria as cr
from nmsim.control.force_sharing.qp import solve_qp
from nmsim.muscle.families import dispatch as fam
from nmsim.simulation.data import pack_model
from nmsim.skeleton.forces import actuator_generalized_forces


def initial_state(model, settings, external_loads=None):
    """The state at ``q_des(0)``, fibers in static equilibrium.

    The joint torques must equal ``G(q0)`` (``settings.start == "rest"``:
    ``qd = 0``), or the inverse dynamics of the desired motion at t = 0
    (``"trajectory"``: the kernel starts with ``qd = qd_des(0)``; the fibers
    are still taken at rest, ``vbar = 0``, a first-tick approximation), less
    the passive elements' and the ``external_loads``' (at t = 0 of the run's
    clock) generalized forces, as the kernel's ticks take them off; the
    model's ideal actuators (reserves, residuals) join the QP as in the kernel
    (term ``control^2``, their control bounds, their generalized forces at
    unit control as columns). The muscles' forces come from the run's own
    criterion (the same compiled terms the kernel calls, with the state table
    at ``vbar = 0`` and activation ``a_min``), its bounds intersected with the
    envelope (12) at ``vbar = 0`` (a criterion without bounds would otherwise
    ask for forces a resting muscle cannot hold); fiber lengths follow from the
    tendon (2), iterated 5 times because the envelope depends on ``lbar``.
    The activation is then chosen so each fiber is exactly at rest (``fv* =
    1``, clipped to ``[a_min, 1]``) and ``lbar`` re-solved from (7).
    Returns ``(q, a, lbar, qp_status, no_root)``, ``no_root`` the indices of
    the muscles whose fiber has no static equilibrium there (their fiber
    starts at the tendon's slack length; the caller warns).
    """
    model.check_drivers("the closed loop")
    pk = pack_model(model)
    mus, fid = pk.mus, pk.family
    nm = model.n_muscles
    q_des, qd_des, qdd_des = settings.trajectory.evaluate(np.array([0.0]))
    q = np.ascontiguousarray(q_des[0], dtype=float)
    lmt = model.musculotendon_lengths(q)
    A = model.moment_arms(q) * mus[:, fam.FO]
    if settings.start == "trajectory":   # moving: the torque of the desired motion
        tau = model.inverse_dynamics(q, qd_des[0], qdd_des[0])
    else:
        tau = model.gravity_torque(q)
    qd0 = qd_des[0] if settings.start == "trajectory" else np.zeros_like(q)
    if model.forces or model.path_forces:
        tau = tau - model.generalized_forces(q, qd0)
    if external_loads is not None:
        tau = tau - external_loads.generalized_forces(model, 0.0, q)
    na = model.n_actuators
    if na:   # the ideal actuators' columns, terms and bounds, as fill_actuator_terms gives the kernel
        unit = np.array([[a.optimal_force for a in model.actuators]])
        A = np.hstack([A, actuator_generalized_forces(model, q[None, :], unit)[0].T])
        act_lb = np.array([a.min_control for a in model.actuators], dtype=float)
        act_ub = np.array([a.max_control for a in model.actuators], dtype=float)
    lbar = np.array([fam.fiber_length_for_tendon(fid[i], lmt[i], mus[i, fam.LS], mus[i]) for i in range(nm)])
    state = np.zeros((nm, cr.N_STATE))   # filled by cr.fill_state_row below
    a_min = np.array([fam.a_min(fid[i], mus[i]) for i in range(nm)])
    status, x = 0, np.zeros(nm)
    for _ in range(5):
        for i in range(nm):
            fmin, fmax, fpas, act = fam.envelope(fid[i], lbar[i], 0.0, mus[i])
            cr.fill_state_row(state[i], mus[i, fam.FO], fmin, fmax, fpas, act, a_min[i], lbar[i], 0.0)
        w, c, lb, ub = settings.criterion.qp_terms(state)
        lb, ub = np.maximum(lb, state[:, cr.FBAR_MIN]), np.minimum(ub, state[:, cr.FBAR_MAX])
        if na:
            w, c = np.concatenate([w, np.ones(na)]), np.concatenate([c, np.zeros(na)])
            lb, ub = np.concatenate([lb, act_lb]), np.concatenate([ub, act_ub])
        res = solve_qp(w, c, lb, ub, A, tau)
        status, x = res.status, res.x[:nm]
        lbar = np.array([fam.fiber_length_for_tendon(fid[i], lmt[i], fam.tendon_length_for_force(fid[i], x[i], mus[i]),
                                                     mus[i]) for i in range(nm)])
    a = np.array([min(max(fam.activation_for_velocity(fid[i], lbar[i], 0.0, x[i], mus[i]), a_min[i]), 1.0)
                  for i in range(nm)])
    roots = [fam.equilibrium_fiber_length(fid[i], a[i], lmt[i], mus[i]) for i in range(nm)]
    lbar = np.array([L for L, _ in roots])
    return q, a, lbar, int(status), [i for i, (_, ok) in enumerate(roots) if not ok]
