"""Integrators of the plant (13), (1), (10) between control ticks.

One contract (:class:`~nmsim.simulation.integrators.base.Integrator`, after
scipy's ``OdeSolver``) and small concrete methods: the compiled
:class:`~nmsim.simulation.integrators.split.LieSplit` that the kernel uses, and
:class:`~nmsim.simulation.integrators.radau.RadauReference`, scipy's
``solve_ivp(method="Radau")`` at tight tolerances, the independent oracle of
the convergence tests.
"""

from nmsim.simulation.integrators.base import Integrator
from nmsim.simulation.integrators.fiber import FIBER_MAX_ITER, FIBER_LANDING_RTOL, FIBER_RTOL, fiber_backward_euler
from nmsim.simulation.integrators.radau import RadauReference, plant_rhs
from nmsim.simulation.integrators.split import LieSplit, split_step

INTEGRATORS = {LieSplit.name: LieSplit, RadauReference.name: RadauReference}

__all__ = ["FIBER_MAX_ITER", "FIBER_LANDING_RTOL", "FIBER_RTOL", "INTEGRATORS", "Integrator", "LieSplit",
           "RadauReference", "fiber_backward_euler", "plant_rhs", "split_step"]
