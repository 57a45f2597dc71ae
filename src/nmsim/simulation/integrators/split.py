"""The compiled integrator of the closed loop: a Lie splitting at step ``h``.

One step of ``h`` seconds with the excitation ``u`` held:

1. activation (1), solved exactly (it is linear on each branch);
2. skeleton (13), semi-implicit Euler with the tendon forces (11) at the
   current fiber lengths (a rigid tendon's at the new ``a`` and the path's
   speed) and the model's passive elements
   (:mod:`nmsim.skeleton.forces`): ``qd += h qdd(q, qd, R(q) F + tau_e(q, qd))``,
   then ``q += h qd``;
3. fibers (10), backward Euler at the new ``a`` and ``lmt(q)`` (a rigid
   tendon's fiber takes the path's length, :func:`~nmsim.simulation.integrators.fiber.fiber_backward_euler`), each muscle's
   scalar equation by safeguarded Newton
   (:func:`~nmsim.simulation.integrators.fiber.fiber_backward_euler`), warm
   started from the fiber velocity extrapolated linearly from the two
   previous steps (:func:`velocity_predictor`).

First order overall; the convergence against ``solve_ivp(Radau)`` is tested
and tabulated in docs/reproduction.md.
"""

from __future__ import annotations

import math

from numba import njit

from nmsim.geometry.paths import lengthening_speed, path_eval
from nmsim.muscle.families import dispatch as fam
from nmsim.simulation import status as st
from nmsim.simulation.integrators.base import Integrator
from nmsim.simulation.integrators.fiber import fiber_backward_euler
from nmsim.skeleton.forces import add_actuator_forces, add_passive_forces
from nmsim.skeleton.reduction import reduced_forward_dynamics


@njit(inline="always", cache=True, error_model="numpy")
def velocity_predictor(v1, v2):
    """Warm start of a fiber solve, 1/s: the linear extrapolation ``2 v1 - v2``
    of the fiber velocities of the last two steps (``v1`` the latest; equal
    steps ``h``), ``v1`` alone after the first step (``v2`` NaN), NaN before
    it (the solver's explicit-Euler predictor then). The root's error is
    O(h^3) instead of O(h^2) for ``v1`` alone: on the paper runs the first
    Newton step drops from ~2e-9 to ~1e-11 relative (median), so that one
    evaluation of (10) per solve suffices (docs/performance.md)."""
    if math.isnan(v2):
        return v1
    return 2.0 * v1 - v2


@njit(cache=True, error_model="numpy", _nrt=False)
def split_step(pk, u, h, q, qd, a, L, wk):
    """Advance ``(q, qd, a, L)`` in place by one step of ``h`` s (see module
    docstring). On entry ``wk.lmt`` and ``wk.R`` must hold ``lmt(q)`` and
    ``R(q)``; on exit they hold them at the new ``q``. Returns event flags (FLAG_FIBER_NEWTON when a fiber solve hit
    its cap, FLAG_NONFINITE when the skeleton solve failed)."""
    nm = pk.mus.shape[0]
    nj = q.shape[0]
    flags = 0
    for i in range(nm):
        a[i] = fam.activation_step(pk.family[i], u[i], a[i], h, pk.mus[i])
    # wk.lmt and wk.R hold lmt(q) and R(q): from measure() at a control tick,
    # else from the end of the previous step (path_eval below)
    for j in range(nj):
        wk.tau[j] = 0.0
    for i in range(nm):
        wk.lmt_dot[i] = lengthening_speed(wk.R, qd, i)     # at this step's qd: a rigid tendon's force reads it
        f = fam.output_force(pk.family[i], L[i], a[i], wk.lmt[i], wk.lmt_dot[i], pk.mus[i])
        for j in range(nj):
            wk.tau[j] += wk.R[j, i] * f
    # the passive elements
    add_passive_forces(pk.forces, pk.fpaths, pk.fpath_table, q, qd, 1.0, wk.tau, wk.fp_lmt, wk.fp_R, wk.fp_ws)
    for j in range(nj):       # the external loads and the perturbations (the caller's, at this step)
        wk.tau[j] += wk.tau_ext[j] + wk.tau_pert[j]
    if pk.actuators.shape[0] > 0:    # the ideal actuators, controls held (no call without any)
        add_actuator_forces(pk.tree, pk.red, pk.actuators, q, wk.act_u, wk.tau, wk.act_cols, wk.skeleton_ws,
                            pk.fpaths, wk.fp_lmt, wk.fp_R, wk.fp_ws)
    if reduced_forward_dynamics(pk.tree, pk.red, q, qd, wk.tau, wk.qdd, wk.skeleton_ws) != 0:
        flags |= st.FLAG_NONFINITE
    for j in range(nj):
        qd[j] += h * wk.qdd[j]
        q[j] += h * qd[j]
    path_eval(pk.paths, q, wk.lmt, wk.R, wk.path_ws)
    for i in range(nm):
        L0 = L[i]
        L[i], capped = fiber_backward_euler(pk.family[i], L0, a[i], wk.lmt[i], h, pk.mus[i],
                                            velocity_predictor(wk.vguess[i], wk.vprev[i]))
        wk.vprev[i] = wk.vguess[i]
        wk.vguess[i] = (L[i] - L0) / h
        # the step's velocity is the dynamics' own at the new L where the step solved them directly
        wk.v_root[i] = (wk.vguess[i] if not capped and fam.velocity_is_step_root(pk.family[i], L[i], pk.mus[i])
                        else math.nan)
        if capped:
            flags |= st.FLAG_FIBER_NEWTON
    return flags


class LieSplit(Integrator):
    """Exact activation (1), semi-implicit Euler skeleton (13), backward-Euler
    fiber (10) by safeguarded Newton: :func:`split_step`."""

    name = "split"
    description = ("lie-split: exact activation (1), semi-implicit Euler skeleton (13), "
                   "backward-Euler fiber (10) by safeguarded Newton")
    compiled = True
    step = staticmethod(split_step)
