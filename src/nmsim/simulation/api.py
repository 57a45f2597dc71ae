"""The public entry point :func:`simulate`."""

from __future__ import annotations

import time as _time

from nmsim.io.dataset import records_to_dataset
from nmsim.models.loader import load_model
from nmsim.simulation.settings import (
    CONTROL_RATE_DEFAULT,
    INNER_DEFAULT,
    KD_DEFAULT,
    KP_DEFAULT,
    SUBSTEPS_DEFAULT,
    make_settings,
)
from nmsim.control.inner_loop import KF_PAPER

BACKENDS = ("compiled", "reference")


def simulate(model="rengifo2010", *, criterion, duration=5.0, alpha=None, tm=None, trajectory=None,
             kp=KP_DEFAULT, kd=KD_DEFAULT, kf=KF_PAPER, inner_loop=INNER_DEFAULT,
             control_rate=CONTROL_RATE_DEFAULT, substeps=SUBSTEPS_DEFAULT, save_every=1,
             backend="compiled", progress=False):
    """Simulate the closed loop of Rengifo et al. (2010) and return an
    :class:`xarray.Dataset` (dims ``time``, ``joint``, ``muscle``; SI units).

    Parameters
    ----------
    model : built-in name, path of a TOML model file, or :class:`nmsim.Model`.
    criterion : force-sharing criterion ``20``, ``21``, ``25`` or ``27`` (or a name).
    duration : simulated time, s (a whole number of control steps).
    alpha : shift of criterion (21), in [0, 1] (default 1/3).
    tm : half period of the paper's motion (16), s (default 3.0);
        or ``trajectory``: a :class:`~nmsim.control.trajectory.SampledTrajectory`.
    kp, kd : outer-loop gains (18) per joint, 1/s^2 and 1/s.
    kf : inner force-loop gain, 1/s (paper: 10).
    inner_loop : ``"paper"`` (u = a) or ``"inverse-activation"``.
    control_rate : controller rate, Hz (sample and hold); ``substeps`` integration
        steps per control step.
    save_every : keep every n-th control tick.
    backend : ``"compiled"`` (numba kernel) or ``"reference"`` (NumPy).
    progress : show a progress bar (reference backend).

    Example
    -------
    >>> import nmsim
    >>> ds = nmsim.simulate("rengifo2010", criterion=27, duration=0.05)
    >>> ds.sizes["muscle"], str(ds.attrs["run_status"])
    (6, 'completed')
    """
    m = load_model(model)
    settings = make_settings(m.n_joints, criterion=criterion, alpha=alpha, duration=duration, tm=tm,
                             trajectory=trajectory, kp=kp, kd=kd, kf=kf, inner_loop=inner_loop,
                             control_rate=control_rate, substeps=substeps, save_every=save_every)
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if not isinstance(progress, bool):
        raise TypeError(f"progress must be True or False, got {progress!r}")
    t0 = _time.perf_counter()
    if backend == "reference":
        from nmsim.simulation.reference import run_reference

        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=100, desc=f"criterion ({settings.criterion.equation})", unit="%")

        def _progress(frac):
            if bar is not None:
                bar.n = int(100 * frac)
                bar.refresh()

        rec = run_reference(m, settings, progress=_progress)
        if bar is not None:
            bar.close()
    else:
        from nmsim.simulation.kernel import run_compiled

        rec = run_compiled(m, settings)
    return records_to_dataset(m, settings, rec, wall_time=_time.perf_counter() - t0)
