"""The integrator contract (after scipy's ``integrate._ivp.base.OdeSolver``).

The plant state is ``(q, qd, a, lbar)``: joint angles (rad) and speeds
(rad/s), activations and normalized fiber lengths, with the excitation ``u``
held constant over a control step (sample and hold). An integrator advances it
over one control step of ``dt`` seconds.

A concrete integrator must provide (class attributes):

1. ``name`` (the ``integrator=`` option) and ``description`` (one line, stored
   in the result's ``settings``);
2. either ``compiled = True`` and a numba function ``step`` with the signature
   of :func:`nmsim.simulation.integrators.split.split_step`, which the kernel
   calls ``substeps`` times per control step and which returns event flags
   (:mod:`nmsim.simulation.status`) instead of raising; or ``compiled = False``
   and a Python method ``advance(pk, u, dt, q, qd, a, lbar, work) -> flags``
   that updates the state arrays in place (used by the Python driver of
   :func:`nmsim.simulation.kernel.run_python_loop`, for oracles only).
"""

from __future__ import annotations


class Integrator:
    """Base class: see the module docstring for the contract."""

    name = "abstract"
    description = ""
    compiled = False
