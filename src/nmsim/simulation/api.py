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
             external_loads=None, reserve_cover=RESERVE_COVER_DEFAULT, perturbation=None, sensory_delay=0.0,
             force_delay=0.0, motor_noise=0.0, sensory_noise_q=0.0, sensory_noise_qdot=0.0, seed=0):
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
    perturbation : forces the plant feels and the controller does not know
        (:mod:`nmsim.simulation.perturbation`): a
        :class:`~nmsim.simulation.perturbation.PointForce` (constant or a pulse), a
        :class:`~nmsim.simulation.perturbation.ForceField` (``F = B v`` at a point, e.g.
        the curl field of Shadmehr and Mussa-Ivaldi 1994), a
        :class:`~nmsim.simulation.perturbation.CoordinateTorque` (a torque pulse), a dict
        with a ``kind`` (``"force"``, ``"field"``, ``"torque"``), or a list of them. The
        result then has ``perturbation_force`` (N, in ground, per tick) and the settings
        describe them.
    sensory_delay, force_delay : s, whole control steps: the outer loop (17)-(18) sees q
        and qdot, the force loop the tendon forces, that long ago (a ring buffer in the
        kernel; before the delay has passed, the first tick's).
    motor_noise : k in [0, 1]: signal-dependent noise on the excitations, SD = k u
        (Harris and Wolpert 1998), drawn at each control tick and held over it.
    sensory_noise_q, sensory_noise_qdot : SD of Gaussian noise on the q (rad or m) and
        qdot (rad/s or m/s) the outer loop senses.
    seed : integer seed of the noise (the same seed gives the same run, bit for bit,
        in any batch and on any thread: :mod:`nmsim.simulation.noise`).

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
                             reserve_cover=reserve_cover, perturbation=perturbation, sensory_delay=sensory_delay,
                             force_delay=force_delay, motor_noise=motor_noise, sensory_noise_q=sensory_noise_q,
                             sensory_noise_qdot=sensory_noise_qdot, seed=seed)
    check_reserve_cover(m, settings.reserve_cover)
    check_output_size(settings.n_steps, m.n_joints, m.n_muscles, save_every=settings.save_every,
                      keep=recorded_variables([m]))
    from nmsim.simulation.runner import run_single

    t0 = _time.perf_counter()
    rec = run_single(m, settings, external_loads=loads)
    ds = records_to_dataset(m, settings, rec, wall_time=_time.perf_counter() - t0)
    if settings.perturbation:
        ds = add_perturbation_force(ds, m, settings.perturbation)
    if loads is not None:
        ds.attrs.update(external_loads_file=loads.source, external_loads_offset_s=loads.offset,
                        external_forces=", ".join(f"{f.name} on {f.body}" for f in loads.forces))
    return ds


def add_perturbation_force(ds, model, perturbations):
    """Add ``perturbation_force`` (time, perturbation, xyz; N in ground) to the result
    ``ds`` of a run with ``perturbations``: each point force's or field's force at the
    kept ticks (NaN where it is off, and for a coordinate torque)
    (:func:`nmsim.simulation.perturbation.perturbation_force_series`)."""
    import numpy as np

    from nmsim.simulation.perturbation import perturbation_force_series

    f = perturbation_force_series(model, perturbations, ds["time"].values, ds["q"].values, ds["qdot"].values)
    ds["perturbation_force"] = (("time", "perturbation", "xyz"), f,
                                {"units": "N", "long_name": "force of each perturbation, in the ground frame"})
    ds = ds.assign_coords(perturbation=np.array([p.describe()["kind"] for p in perturbations]),
                          xyz=np.array(["x", "y", "z"]))
    return ds
