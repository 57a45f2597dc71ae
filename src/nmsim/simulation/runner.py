"""Python side of one run: validate, pack, start at rest, call the kernel, unpack."""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.typed import List

from nmsim.control.force_sharing.criteria import CRITERION_TYPE
from nmsim.simulation import status as st
from nmsim.simulation.data import OUTPUT_SHAPES, allocate_outputs, pack_model, pack_settings, recorded_variables
from nmsim.simulation.initial import initial_state


def criterion_list(criteria):
    """A numba typed List of the criteria's compiled terms (first-class functions)."""
    lst = List.empty_list(CRITERION_TYPE)
    for c in criteria:
        lst.append(c.terms)
    return lst


@njit(cache=True)
def _one_item_list(item):
    lst = List()
    lst.append(item)
    return lst


@njit(cache=True)
def _append(lst, item):
    lst.append(item)


def typed_list(items):
    """A numba typed List of ``items`` (one type, at least one item), built by
    cached compiled helpers: ``List()`` and ``append`` from Python compile their
    implementation for each item type in every fresh process (about 0.2-0.6 s
    per type, measured), which a batch or a Dask worker would pay at its start."""
    it = iter(items)
    try:
        lst = _one_item_list(next(it))
    except StopIteration:
        raise ValueError("typed_list needs at least one item") from None
    for x in it:
        _append(lst, x)
    return lst


def trajectory_samples(settings):
    """``(times, q_des, qd_des, qdd_des)`` at every control tick (C-contiguous)."""
    times = np.arange(settings.n_steps + 1) * settings.dt_control
    return (times,) + tuple(np.ascontiguousarray(v, dtype=float) for v in settings.trajectory.evaluate(times))


def n_saved_max(settings) -> int:
    """Rows to allocate: the kept ticks, plus one for a stop tick."""
    return settings.n_steps // settings.save_every + 2


def unpack(out, r, n_saved, stop_flags, stop_tick, times):
    """The record dict of run ``r``: one array per output variable (time
    first), ``run_status``."""
    rec = {name: getattr(out, name)[r, :n_saved] for name in OUTPUT_SHAPES}
    if stop_tick >= 0:
        rec["run_status"] = f"stopped at t = {times[stop_tick]:.4f} s: {st.describe_flags(int(stop_flags))}"
    else:
        rec["run_status"] = "completed"
    return rec


def integrator_of(name):
    """The registered integrator ``name`` (:data:`nmsim.simulation.integrators.INTEGRATORS`),
    an instance: the compiled kernel's own step (``split``) or a Python
    ``advance`` (``compiled = False``). A compiled integrator other than the
    kernel's is refused: the kernel has one step compiled in, and running it in
    another's place would be a silent substitution."""
    from nmsim.errors import OptionValueError
    from nmsim.simulation.integrators import INTEGRATORS, LieSplit

    if name not in INTEGRATORS:
        raise OptionValueError(f"unknown integrator {name!r}; choose one of {', '.join(INTEGRATORS)}")
    cls = INTEGRATORS[name]
    if cls.compiled and cls is not LieSplit:
        raise OptionValueError(f"integrator {name!r} is compiled, but the compiled kernel runs only its own "
                               f"step ({LieSplit.name!r}); register it with compiled = False and a Python "
                               "advance(pk, u, dt, q, qd, a, lbar, work) instead")
    return cls()


def packed_with_perturbations(model, settings):
    """:func:`~nmsim.simulation.data.pack_model` of ``model`` with the settings'
    perturbations packed on it (:func:`nmsim.simulation.perturbation.pack_perturbations`)."""
    from nmsim.simulation.perturbation import pack_perturbations

    pk = pack_model(model)
    if settings.perturbation:
        pk = pk._replace(perturb=pack_perturbations(model, settings.perturbation))
    return pk


def run_single(model, settings, external_loads=None):
    """Run one closed loop; returns the record dict (see :func:`unpack`) with
    ``initial_qp_status``, ``initial_no_root`` (muscles without a static
    equilibrium at t = 0) and ``tally`` (the counts over every tick,
    :mod:`nmsim.codes`). ``external_loads`` (:class:`nmsim.io.external_loads.ExternalLoads`,
    on the run's clock: :meth:`~nmsim.io.external_loads.ExternalLoads.shifted`) act on the
    plant at every substep, and the controller subtracts them from the torque it asks for."""
    from nmsim.errors import OptionValueError
    from nmsim.simulation.data import pack_loads
    from nmsim.simulation.kernel import closed_loop_kernel, run_python_loop

    integ = integrator_of(settings.integrator)
    q0, a0, L0, init_status, no_root = initial_state(model, settings, external_loads)
    pk, ps = packed_with_perturbations(model, settings), pack_settings(settings)
    if settings.perturbation and not integ.compiled:
        raise OptionValueError(f"perturbations act in the compiled kernel's split step only, not with "
                               f"integrator {settings.integrator!r}")
    if external_loads is not None:
        if not integ.compiled:
            raise OptionValueError(f"external loads run in the compiled kernel's split step only, not with "
                                   f"integrator {settings.integrator!r}")
        try:
            h = settings.dt_control / settings.substeps
            loads, info = pack_loads(model, external_loads, h * np.arange(settings.n_steps * settings.substeps + 1))
        except ValueError as exc:
            raise OptionValueError(str(exc)) from None
        pk = pk._replace(loads=loads, load_info=info)
    times, qdes, qddes, qdddes = trajectory_samples(settings)
    out = allocate_outputs(1, n_saved_max(settings), model.n_joints, model.n_muscles,
                           keep=recorded_variables([model]), n_actuators=model.n_actuators)
    crits = criterion_list([settings.criterion])
    tally = np.zeros(st.N_TALLY, dtype=np.int64)
    if integ.compiled:
        n_saved, stop_flags, stop_tick = closed_loop_kernel(pk, ps, crits, 0, qdes, qddes, qdddes, q0, a0, L0, out,
                                                            tally)
    else:
        n_saved, stop_flags, stop_tick = run_python_loop(pk, ps, crits, qdes, qddes, qdddes, q0, a0, L0, out,
                                                         tally, integ)
    rec = unpack(out, 0, n_saved, stop_flags, stop_tick, times)
    if model.constant_paths:
        del rec["moment_arm"]    # the Dataset stores the constant R once
    rec["initial_qp_status"] = init_status
    rec["initial_no_root"] = [model.muscle_names[i] for i in no_root]
    rec["tally"] = tally
    return rec
