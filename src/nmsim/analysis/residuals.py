"""Honest residuals: how much of each coordinate's generalized force the reserve and
residual actuators carry, per step, and where they carry more than a set share.

A tracking run (or a static optimization) that leans on its residuals or reserves tracks
the motion with forces no muscle produced; the run must say so, as it says when the QP is
infeasible: which actuator, on which coordinate, when, and by how much. For each tick and
coordinate ``j`` the actuator ``k``'s share is

    share_kj = |g_kj| / (|(R F)_j| + sum_k' |g_k'j| + |tau_ext_j|)

the fraction of the gross generalized force on ``j`` (N m or N) that it supplies: ``g_k``
its generalized forces (its force times :func:`nmsim.skeleton.forces.actuator_column`,
the wrench's virtual work for point and torque actuators), ``R F`` the muscles' and
``tau_ext`` the external loads'. The share is in [0, 1] and does not blow up where the
net torque crosses zero. The default limit, 5 %, is the residual-force guideline of Hicks
et al. (2015, J. Biomech. Eng. 137(2), "Is my model good enough?"): residual forces below
5 % of the external force.
"""

from __future__ import annotations

import json

import numpy as np
import xarray as xr

from nmsim.skeleton.forces import actuator_generalized_forces

#: Share of a coordinate's gross generalized force above which an actuator's tick is flagged.
SHARE_LIMIT_DEFAULT = 0.05


def check_share_limit(limit) -> float:
    """``limit`` as a float in (0, 1], else a one-line OptionValueError."""
    import numbers

    from nmsim.errors import OptionValueError

    if isinstance(limit, bool) or not isinstance(limit, numbers.Real) or not 0.0 < float(limit) <= 1.0:
        raise OptionValueError(f"actuator_share_limit must be a number in (0, 1] (a share of a coordinate's "
                               f"generalized force), got {limit!r}")
    return float(limit)


def actuator_shares(g, muscle_forces, external=None) -> np.ndarray:
    """``share`` (n_ticks, n_actuators, n_coordinates) of the module docstring from the
    actuators' generalized forces ``g`` (:func:`nmsim.skeleton.forces.actuator_generalized_forces`), the
    muscles' ``R F`` (n_ticks, n) and the external loads' (n_ticks, n, or None); 0 where
    nothing acts on a coordinate."""
    gross = np.abs(muscle_forces) + np.abs(g).sum(axis=1)
    if external is not None:
        gross = gross + np.abs(external)
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.abs(g) / gross[:, None, :]
    return np.where(gross[:, None, :] > 0.0, share, 0.0)


def add_residual_report(ds: xr.Dataset, model, *, muscle_forces, external=None, time=None,
                        limit=SHARE_LIMIT_DEFAULT) -> xr.Dataset:
    """Add to ``ds`` (which has ``q`` and ``actuator_force`` over ``time``) the actuators'
    per-step honesty report and return it:

    - ``actuator_share`` (time, actuator): the largest share over coordinates;
    - ``actuator_share_coordinate`` (time, actuator): the coordinate where it is;
    - ``actuator_over_limit`` (time, actuator): share > ``limit``;
    - attrs ``actuator_share_limit`` and ``actuator_share_report`` (JSON list, one entry
      per actuator over the limit on some tick: the coordinate of its peak, the ticks
      over, the first and last such time and the peak share with its time), and one line
      per such actuator appended to ``run_warnings``. A model without muscles has its
      actuators as its only drivers, not as reserves: the report is made, but no line is
      added (each would say 100 %).

    ``time`` (s) is the clock the report's times are in (default ``ds.time``)."""
    limit = check_share_limit(limit)
    q = ds.q.values
    g = actuator_generalized_forces(model, q, ds.actuator_force.values)
    share = actuator_shares(g, muscle_forces, external)
    names = list(model.coordinate_names)
    jmax = share.argmax(axis=2)
    peak = np.take_along_axis(share, jmax[..., None], axis=2)[..., 0]
    ds["actuator_share"] = (("time", "actuator"), peak, {
        "units": "1", "long_name": "largest share of a coordinate's gross generalized force that the actuator "
                                   "supplies (nmsim.analysis.residuals)"})
    ds["actuator_share_coordinate"] = (("time", "actuator"), np.asarray(names, dtype=str)[jmax],
                                       {"long_name": "the coordinate of actuator_share"})
    over = peak > limit
    ds["actuator_over_limit"] = (("time", "actuator"), over, {
        "long_name": f"actuator_share above the limit {limit:g}"})
    t = ds.time.values if time is None else np.asarray(time, dtype=float)
    report, lines = [], []
    for k, a in enumerate(ds.actuator.values):
        if not over[:, k].any():
            continue
        ticks = np.flatnonzero(over[:, k])
        i = int(peak[:, k].argmax())
        coord = names[int(jmax[i, k])]
        report.append({"actuator": str(a), "coordinate": coord, "ticks_over": int(ticks.size),
                       "ticks": int(t.size), "first_s": float(t[ticks[0]]), "last_s": float(t[ticks[-1]]),
                       "peak_share": float(peak[i, k]), "peak_time_s": float(t[i])})
        lines.append(f"actuator {a} carries more than {100 * limit:g} % of a coordinate's generalized force on "
                     f"{ticks.size} of {t.size} ticks ({t[ticks[0]]:.4g}-{t[ticks[-1]]:.4g} s); peak "
                     f"{100 * peak[i, k]:.0f} % of {coord} at t = {t[i]:.4g} s")
    if model.n_muscles == 0:
        lines = []
    ds.attrs["actuator_share_limit"] = float(limit)
    ds.attrs["actuator_share_report"] = json.dumps(report)
    warnings = json.loads(ds.attrs.get("run_warnings", "[]"))
    ds.attrs["run_warnings"] = json.dumps(warnings + lines)
    return ds
