"""The public entry point :func:`simulate`."""

from __future__ import annotations

import os
import time as _time

from nmsim.control.inner_loop import KF_PAPER
from nmsim.control.trajectory import default_trajectory
from nmsim.io.dataset import records_to_dataset
from nmsim.io.limits import check_output_size
from nmsim.models.loader import load_model
from nmsim.simulation.data import recorded_variables
from nmsim.simulation.settings import (
    CONTROL_RATE_DEFAULT,
    ENVELOPE_DEFAULT,
    INNER_DEFAULT,
    INTEGRATOR_DEFAULT,
    KD_DEFAULT,
    KP_DEFAULT,
    RESERVE_COVER_DEFAULT,
    SAVE_EVERY_DEFAULT,
    START_DEFAULT,
    SUBSTEPS_DEFAULT,
    check_reserve_cover,
    make_settings,
)


def simulate(model="rengifo2010", *, criterion, duration=5.0, alpha=None, tm=None, trajectory=None,
             kp=KP_DEFAULT, kd=KD_DEFAULT, kf=KF_PAPER, inner_loop=INNER_DEFAULT,
             control_rate=CONTROL_RATE_DEFAULT, substeps=SUBSTEPS_DEFAULT, save_every=SAVE_EVERY_DEFAULT,
             integrator=INTEGRATOR_DEFAULT, start=START_DEFAULT, envelope=ENVELOPE_DEFAULT,
             external_loads=None, reserve_cover=RESERVE_COVER_DEFAULT):
    """Simulate the closed loop of Rengifo et al. (2010) on any model and return
    an :class:`xarray.Dataset` (dims ``time``, ``joint``, ``muscle``; SI units).

    Parameters
    ----------
    model : built-in name, path of a TOML model file, or :class:`nmsim.Model`.
    criterion : force-sharing criterion ``20``, ``21``, ``25``, ``27``,
        ``"activation-squared"`` (or a name), or a
        :class:`~nmsim.control.force_sharing.criteria.Criterion` object,
        including a user-defined one.
    duration : simulated time, s (a whole number of control steps).
    alpha : shift of criterion (21), in [0, 1] (default 1/3).
    tm : half period of the paper's motion (16), s (any two-joint model;
        default 3.0 on the paper's ``rengifo2010``); or ``trajectory``: a :class:`nmsim.SampledTrajectory` or
        :class:`~nmsim.control.trajectory.ReachingTrajectory`, or the path of
        a ``.mot``/``.sto``/``.csv`` motion (columns mapped onto the model's
        joints, filtered at 6 Hz as OpenSim does:
        :meth:`~nmsim.control.trajectory.MeasuredTrajectory.from_file`; build
        one yourself for another cut-off). Default: (16) for ``rengifo2010``,
        the model's built-in motion for arm3; any other model needs a motion
        (``ValueError`` without one; :func:`~nmsim.control.trajectory.default_trajectory`).
    kp, kd : outer-loop gains (18) per joint, 1/s^2 and 1/s.
    kf : inner force-loop gain, 1/s (paper: 10).
    inner_loop : ``"paper"`` (u = a) or ``"inverse-activation"``.
    control_rate : controller rate, Hz (sample and hold); ``substeps`` integration
        steps per control step.
    save_every : keep every n-th control tick.
    integrator : ``"split"`` (compiled, the default) or ``"radau"`` (scipy's
        Radau between the same compiled control ticks: the slow oracle).
    start : ``"rest"`` (the paper: at ``q_des(0)``, ``qdot = 0``) or
        ``"trajectory"`` (moving with ``qdot_des(0)``, for measured motion).
    envelope : the QP's force bounds: ``"instantaneous"`` (the paper's (12):
        any activation in ``[a_min, 1]`` now) or ``"reachable"`` (the forces at
        the activations that (1) reaches by the next tick under ``u = a_min``
        and ``u = 1``, so the QP asks only for what the muscle can deliver in
        one control step; :func:`nmsim.simulation.kernel.reachable_envelope`).
    external_loads : an OpenSim ExternalLoads XML file or an
        :class:`~nmsim.io.external_loads.ExternalLoads` (on the run's clock: t = 0 is
        the data's 0 unless :meth:`~nmsim.io.external_loads.ExternalLoads.shifted`):
        applied to the plant at every substep, and known to the controller, which asks
        the muscles and actuators for the torque less the loads' (as CMC does).
    reserve_cover : in [0, 1], the share of the muscles' torque shortfall ``R (F_d - F)``
        at each tick (the QP's forces less the tendon forces they have now) that the
        model's coordinate actuators (reserves) take over the step
        (:func:`nmsim.simulation.kernel.cover_shortfall`). Default 0: the force loop's
        lag is left to the outer loop. On the walk of Gait10dof18musc, 1 tracks every
        joint tighter than OpenSim's CMC at track's gains and every coordinate at kp 20000,
        kf 1000, the joint reserves then carrying 0.4-1.0 N m RMS each (CMC's: 0.002-0.07;
        docs/walking.md); the recorded ``actuator_force`` includes it.

    Example
    -------
    >>> import nmsim
    >>> ds = nmsim.simulate("rengifo2010", criterion=27, duration=0.05)
    >>> ds.sizes["muscle"], str(ds.attrs["run_status"])
    (6, 'completed')
    """
    from nmsim.analysis.inverse_dynamics import _loads

    m = load_model(model)
    loads = _loads(external_loads, m)
    if isinstance(trajectory, (str, os.PathLike)):   # a measured motion file, filtered at 6 Hz
        from nmsim.control.trajectory import MeasuredTrajectory

        trajectory = MeasuredTrajectory.from_file(trajectory, m)
    if trajectory is None:
        trajectory = default_trajectory(m, tm)
        tm = None
    settings = make_settings(m.n_joints, criterion=criterion, alpha=alpha, duration=duration, tm=tm,
                             trajectory=trajectory, kp=kp, kd=kd, kf=kf, inner_loop=inner_loop,
                             control_rate=control_rate, substeps=substeps, save_every=save_every,
                             integrator=integrator, start=start, envelope=envelope,
                             reserve_cover=reserve_cover)
    check_reserve_cover(m, settings.reserve_cover)
    check_output_size(settings.n_steps, m.n_joints, m.n_muscles, save_every=settings.save_every,
                      keep=recorded_variables([m]))
    from nmsim.simulation.runner import run_single

    t0 = _time.perf_counter()
    rec = run_single(m, settings, external_loads=loads)
    ds = records_to_dataset(m, settings, rec, wall_time=_time.perf_counter() - t0)
    if loads is not None:
        ds.attrs.update(external_loads_file=loads.source, external_loads_offset_s=loads.offset,
                        external_forces=", ".join(f"{f.name} on {f.body}" for f in loads.forces))
    return ds
