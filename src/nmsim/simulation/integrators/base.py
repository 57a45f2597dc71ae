"""The integrator contract (after scipy's ``integrate._ivp.base.OdeSolver``).

The plant state is ``(q, qd, a, lbar)``: joint angles (rad) and speeds
(rad/s), activations and normalized fiber lengths, with the excitation ``u``
held constant over a control step (sample and hold). An integrator advances it
over one control step of ``dt`` seconds.

A concrete integrator provides (class attributes):

1. ``name`` (the ``integrator=`` option of :func:`nmsim.simulate` and
   :func:`nmsim.forward`) and ``description`` (one line, stored in the
   result's ``settings``);
2. ``compiled = False`` and a Python method ``advance(pk, u, dt, q, qd, a,
   lbar, work) -> flags`` that advances the state arrays in place over
   ``dt`` and returns event flags (:mod:`nmsim.codes`; a failed step is
   ``FLAG_INTEGRATOR_FAILED``, which stops the run). The Python drivers
   (:func:`nmsim.simulation.kernel.run_python_loop`, the forward runs) call it
   between the compiled ticks: slow, for oracles and experiments.

The one compiled integrator is the kernel's own step,
:class:`~nmsim.simulation.integrators.split.LieSplit` (``compiled = True``),
compiled into the kernel; another integrator registered with ``compiled =
True`` is refused (:func:`nmsim.simulation.runner.integrator_of`), never run
as the split step. Register one in
:data:`nmsim.simulation.integrators.INTEGRATORS` under its ``name``.
"""

from __future__ import annotations


class Integrator:
    """Base class: see the module docstring for the contract."""

    name = "abstract"
    description = ""
    compiled = False
