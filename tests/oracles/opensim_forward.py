"""OpenSim 4.6's own forward run of a model file (its Manager), for comparisons with nmsim.forward."""

from __future__ import annotations

import time


def opensim_forward(path, U, T, external_loads=None, q0=None):
    """The model at ``path`` from its default pose at rest, every muscle's excitation held at
    ``U`` (a PrescribedController of Constants; activations starting at ``U``, the fibers in
    equilibrium: ``equilibrateMuscles``), integrated for ``T`` s by a Manager at accuracy
    1e-8, with the ExternalLoads file ``external_loads`` added to the model if given and
    the coordinates of ``q0`` (``{name: value}``) set instead of their defaults:
    ``({coordinate: value at T}, {muscle: tendon force at T}, wall seconds)``."""
    import opensim as osim
    osim.Logger.setLevelString("error")
    model = osim.Model(str(path))
    if external_loads is not None:
        model.addModelComponent(osim.ExternalLoads(str(external_loads), True))
    ctrl = osim.PrescribedController()
    muscles = model.getMuscles()
    for k in range(muscles.getSize()):
        ctrl.addActuator(muscles.get(k))
        ctrl.prescribeControlForActuator(muscles.get(k).getName(), osim.Constant(U))
    model.addController(ctrl)
    state = model.initSystem()
    for name, value in (q0 or {}).items():
        model.getCoordinateSet().get(name).setValue(state, float(value), False)
    model.assemble(state)
    for k in range(muscles.getSize()):
        muscles.get(k).setActivation(state, U)
    model.equilibrateMuscles(state)
    t0 = time.perf_counter()
    manager = osim.Manager(model)
    manager.setIntegratorAccuracy(1e-8)
    state.setTime(0.0)
    manager.initialize(state)
    state = manager.integrate(T)
    wall = time.perf_counter() - t0
    model.realizeDynamics(state)
    cs = model.getCoordinateSet()
    q = {cs.get(k).getName(): cs.get(k).getValue(state) for k in range(cs.getSize())}
    force = {muscles.get(k).getName(): muscles.get(k).getTendonForce(state) for k in range(muscles.getSize())}
    return q, force, wall


def forward_errors(m, path, U, T):
    """A ``T``-s forward run of the nmsim model ``m`` (``nmsim.forward`` at excitation ``U``)
    against :func:`opensim_forward` of ``path``: ``(status, dq, dF)``, the run's status, the
    end-of-run |q - q_OpenSim| per coordinate (rad or m) and |F - F_OpenSim| / Fmax per muscle."""
    import nmsim

    ds = nmsim.forward(m, excitation=U, duration=T)
    q_ref, f_ref, _ = opensim_forward(path, U, T)
    q, f = ds.q.isel(time=-1).values, ds.force.isel(time=-1).values
    dq = [abs(float(q[k]) - q_ref[n]) for k, n in enumerate(m.coordinate_names)]
    dF = [abs(float(f[k]) - f_ref[n]) / float(m.fo[k]) for k, n in enumerate(m.muscle_names)]
    return str(ds.attrs["run_status"]), dq, dF
