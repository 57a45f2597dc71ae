"""The stiff reference integrator: ``scipy.integrate.solve_ivp(method="Radau")``.

Used by the convergence tests as an oracle that shares no integration code with
:mod:`~nmsim.simulation.integrators.split`; slow (a Python call per right-hand
side), never the default.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from nmsim.geometry.paths import lengthening_speed, path_eval
from nmsim.muscle.families import dispatch as fam
from nmsim.simulation import status as st
from nmsim.simulation.integrators.base import Integrator
from nmsim.skeleton.forces import add_actuator_forces, add_passive_forces
from nmsim.skeleton.reduction import reduced_forward_dynamics


@njit(cache=True, error_model="numpy")
def plant_rhs(pk, u, x, dx, wk):
    """Right-hand side of the plant state ``x = (q, qd, a, lbar)`` with ``u``
    held: (13) with the muscles' and the passive elements' generalized forces, (1) and (10), into ``dx`` (rad/s, rad/s^2, 1/s, 1/s)."""
    nj = pk.red.ni
    nm = pk.mus.shape[0]
    q = x[:nj].copy()
    qd = x[nj:2 * nj].copy()
    path_eval(pk.paths, q, wk.lmt, wk.R, wk.path_ws)
    for j in range(nj):
        wk.tau[j] = 0.0
    for i in range(nm):
        L = x[2 * nj + nm + i]
        wk.lmt_dot[i] = lengthening_speed(wk.R, qd, i)     # a rigid tendon's force and fiber read it
        f = fam.output_force(pk.family[i], L, x[2 * nj + i], wk.lmt[i], wk.lmt_dot[i], pk.mus[i])
        for j in range(nj):
            wk.tau[j] += wk.R[j, i] * f
    # the passive elements
    add_passive_forces(pk.forces, pk.fpaths, pk.fpath_table, q, qd, 1.0, wk.tau, wk.fp_lmt, wk.fp_R, wk.fp_ws)
    if pk.actuators.shape[0] > 0:    # the ideal actuators, controls held (no call without any)
        add_actuator_forces(pk.tree, pk.red, pk.actuators, q, wk.act_u, wk.tau, wk.act_cols, wk.skeleton_ws,
                            pk.fpaths, wk.fp_lmt, wk.fp_R, wk.fp_ws)
    reduced_forward_dynamics(pk.tree, pk.red, q, qd, wk.tau, wk.qdd, wk.skeleton_ws)
    for j in range(nj):
        dx[j] = qd[j]
        dx[nj + j] = wk.qdd[j]
    for i in range(nm):
        a = x[2 * nj + i]
        dx[2 * nj + i] = fam.activation_rate(pk.family[i], u[i], a, pk.mus[i])
        dx[2 * nj + nm + i] = fam.fiber_velocity(pk.family[i], x[2 * nj + nm + i], a, wk.lmt[i], wk.lmt_dot[i],
                                                 pk.mus[i])[0]


class RadauReference(Integrator):
    """``solve_ivp(method="Radau", rtol=1e-10, atol=1e-12)`` over each control step."""

    name = "radau"
    description = "scipy solve_ivp Radau (rtol 1e-10, atol 1e-12) per control step: the test oracle"
    compiled = False
    rtol = 1e-10
    atol = 1e-12

    def advance(self, pk, u, dt, q, qd, a, L, wk):
        from scipy.integrate import solve_ivp

        nj, nm = q.shape[0], a.shape[0]
        dx = np.empty(2 * nj + 2 * nm)
        for i in range(nm):     # no activation dynamics: the activation is the clamped excitation (rate 0)
            if fam.activation_is_excitation(pk.family[i], pk.mus[i]):
                a[i] = fam.activation_step(pk.family[i], u[i], a[i], dt, pk.mus[i])

        def rhs(t, x):
            plant_rhs(pk, u, np.ascontiguousarray(x), dx, wk)
            return dx.copy()

        sol = solve_ivp(rhs, (0.0, dt), np.concatenate([q, qd, a, L]), method="Radau",
                        rtol=self.rtol, atol=self.atol)
        x = sol.y[:, -1]
        q[:], qd[:], a[:], L[:] = x[:nj], x[nj:2 * nj], x[2 * nj:2 * nj + nm], x[2 * nj + nm:]
        return 0 if sol.success else st.FLAG_INTEGRATOR_FAILED
