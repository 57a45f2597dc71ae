"""The initial state of a closed-loop run: rest at ``q_des(0)`` in static equilibrium."""

from __future__ import annotations

import numpy as np

from nmsim.control.force_sharing import criteria as cr
from nmsim.control.force_sharing.qp import solve_qp
from nmsim.muscle.families import dispatch as fam
from nmsim.simulation.data import pack_model


def initial_state(model, settings):
    """The state at ``q_des(0)``, fibers in static equilibrium.

    The joint torques must equal ``G(q0)`` (``settings.start == "rest"``:
    ``qd = 0``), or the inverse dynamics of the desired motion at t = 0
    (``"trajectory"``: the kernel starts with ``qd = qd_des(0)``; the fibers
    are still taken at rest, ``vbar = 0``, a first-tick approximation). The forces come from the run's own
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
    lbar = np.array([fam.fiber_length_for_tendon(fid[i], lmt[i], mus[i, fam.LS], mus[i]) for i in range(nm)])
    state = np.zeros((nm, cr.N_STATE))   # filled by cr.fill_state_row below
    a_min = np.array([fam.a_min(fid[i], mus[i]) for i in range(nm)])
    status, x = 0, np.zeros(nm)
    for _ in range(5):
        for i in range(nm):
            fmin, fmax, fpas, act = fam.envelope(fid[i], lbar[i], 0.0, mus[i])
            cr.fill_state_row(state[i], mus[i, fam.FO], fmin, fmax, fpas, act, a_min[i], lbar[i], 0.0)
        w, c, lb, ub = settings.criterion.qp_terms(state)
        res = solve_qp(w, c, np.maximum(lb, state[:, cr.FBAR_MIN]), np.minimum(ub, state[:, cr.FBAR_MAX]), A, tau)
        status, x = res.status, res.x
        lbar = np.array([fam.fiber_length_for_tendon(fid[i], lmt[i], fam.tendon_length_for_force(fid[i], x[i], mus[i]),
                                                     mus[i]) for i in range(nm)])
    a = np.array([min(max(fam.activation_for_velocity(fid[i], lbar[i], 0.0, x[i], mus[i]), a_min[i]), 1.0)
                  for i in range(nm)])
    roots = [fam.equilibrium_fiber_length(fid[i], a[i], lmt[i], mus[i]) for i in range(nm)]
    lbar = np.array([L for L, _ in roots])
    return q, a, lbar, int(status), [i for i, (_, ok) in enumerate(roots) if not ok]
