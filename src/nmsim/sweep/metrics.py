"""Per-run summary metrics of a batch, as fixed-shape arrays for a Zarr store.

The same quantities as :func:`nmsim.analysis.summary.summarize` (and the same
definitions: its saturation level and time, its envelope tolerance), computed
for all runs of one :func:`nmsim.simulate_batch` result at once, in SI units
(rad, s) and with a fixed number of envelope windows per muscle, NaN-padded,
so that every chunk of a sweep fills the same arrays. ``tests/test_sweep.py``
checks them against ``summarize`` run by run.

Variables (dims after ``run``):

- ``peak_error`` (joint), rad: max over time of ``|q_des - q|``;
  ``peak_error_time`` (joint), s, when it happens; ``rms_error`` (joint), rad;
- ``above_max_windows`` / ``below_min_windows`` (muscle, window, bound), s: the
  first ``max_windows`` windows ``[start, end]`` where ``force_des > force_max``
  (resp. ``< force_min``), as :func:`~nmsim.analysis.summary.out_of_envelope_windows`;
  ``above_max_count`` / ``below_min_count`` (muscle): all such windows;
  ``above_max_time`` / ``below_min_time`` (muscle), s; ``envelope_time``
  (muscle), s, their sum (``envelope_time_s`` of ``summarize``);
- ``saturated_time``, s, with any activation >= 0.99; ``saturated_time_after_transient``
  (ticks after 0.2 s); ``saturated_time_muscle`` (muscle), s; ``max_activation`` (muscle);
- ``qp_fallback_steps``, ``qp_nonoptimal_steps``, ``initial_qp_status``,
  ``run_status`` (text) and ``stop_time`` (s, NaN if completed).
"""

from __future__ import annotations

import numpy as np

from nmsim.codes import QP_INFEASIBLE_FALLBACK, QP_OPTIMAL

from nmsim.analysis.summary import SATURATION_AFTER_S, SATURATION_LEVEL

__all__ = ["ENVELOPE_TOL_FRACTION", "METRIC_DIMS", "METRIC_INPUTS", "failed_metrics", "run_metrics"]

#: Slack of the envelope test, as a fraction of fo (summarize's default ``tol_fraction``).
ENVELOPE_TOL_FRACTION = 1e-6
#: Slack on time comparisons, s (ticks are multiples of the control step).
_T_EPS = 1e-9

#: Dimensions (after ``run``) and units of every metric.
METRIC_DIMS = {
    "peak_error": (("joint",), "rad"),
    "peak_error_time": (("joint",), "s"),
    "rms_error": (("joint",), "rad"),
    "above_max_windows": (("muscle", "window", "bound"), "s"),
    "below_min_windows": (("muscle", "window", "bound"), "s"),
    "above_max_count": (("muscle",), "1"),
    "below_min_count": (("muscle",), "1"),
    "above_max_time": (("muscle",), "s"),
    "below_min_time": (("muscle",), "s"),
    "envelope_time": (("muscle",), "s"),
    "saturated_time": ((), "s"),
    "saturated_time_after_transient": ((), "s"),
    "saturated_time_muscle": (("muscle",), "s"),
    "max_activation": (("muscle",), "1"),
    "qp_fallback_steps": ((), "1"),
    "qp_nonoptimal_steps": ((), "1"),
    "initial_qp_status": ((), "1"),
    "stop_time": ((), "s"),
    "run_status": ((), ""),
}
#: The per-tick variables of a batch that :func:`run_metrics` reads.
METRIC_INPUTS = ("q", "q_des", "force_des", "force_min", "force_max", "activation", "qp_status", "step_flags")
_INT_METRICS = ("above_max_count", "below_min_count", "qp_fallback_steps", "qp_nonoptimal_steps",
                "initial_qp_status")


def _t(x: float) -> float:
    return round(float(x), 12)


def _spans(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and last indices of the runs of True of a 1-D mask."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1


def _dtype(name):
    return np.int64 if name in _INT_METRICS else (object if name == "run_status" else float)


def failed_metrics(n_runs: int, n_joints: int, n_muscles: int, max_windows: int, status) -> dict:
    """Metrics of runs that produced no result: NaN (counts -1) and ``status``.

    >>> m = failed_metrics(2, 2, 6, 4, "failed: model")
    >>> m["peak_error"].shape, m["above_max_windows"].shape, m["qp_fallback_steps"].tolist(), m["run_status"][0]
    ((2, 2), (2, 6, 4, 2), [-1, -1], 'failed: model')
    """
    out = {}
    sizes = {"joint": n_joints, "muscle": n_muscles, "window": max_windows, "bound": 2}
    for name, (dims, _) in METRIC_DIMS.items():
        shape = (n_runs,) + tuple(sizes[d] for d in dims)
        if name == "run_status":
            out[name] = np.array([status] * n_runs if isinstance(status, str) else list(status), dtype=object)
        elif name in _INT_METRICS:
            out[name] = np.full(shape, -1, dtype=np.int64)
        else:
            out[name] = np.full(shape, np.nan)
    return out


def run_metrics(ds, fo: np.ndarray, *, max_windows: int) -> dict:
    """The metrics (:data:`METRIC_DIMS`) of every run of the batch ``ds``; ``fo``
    (run, muscle) N is each run's maximal isometric forces (the envelope slack)."""
    time = np.asarray(ds["time"].values, dtype=float)
    n_runs, n_t = ds.sizes["run"], time.size
    dt = float(np.median(np.diff(time))) if n_t > 1 else 0.0
    n_mus = ds.sizes["muscle"]

    def arr(name, last):
        return np.asarray(ds[name].transpose("run", "time", last).values, dtype=float)

    err = np.abs(arr("q_des", "joint") - arr("q", "joint"))
    finite = np.isfinite(err)
    with np.errstate(invalid="ignore"):
        e0 = np.where(finite, err, -np.inf)
        k = np.argmax(e0, axis=1)
        peak = np.take_along_axis(e0, k[:, None, :], axis=1)[:, 0, :]
        n_f = np.count_nonzero(finite, axis=1)
        any_f = n_f > 0
        peak = np.where(any_f, peak, np.nan)
        peak_time = np.where(any_f, time[k], np.nan)
        rms = np.where(any_f, np.sqrt(np.sum(np.where(finite, err, 0.0) ** 2, axis=1) / np.maximum(n_f, 1)),
                       np.nan)

    fd, fmin, fmax = arr("force_des", "muscle"), arr("force_min", "muscle"), arr("force_max", "muscle")
    tol = ENVELOPE_TOL_FRACTION * np.asarray(fo, dtype=float)[:, None, :]
    with np.errstate(invalid="ignore"):
        above = fd > fmax + tol
        below = fd < fmin - tol
    out = {}
    ticks = {}
    for key, mask in (("above_max", above), ("below_min", below)):
        win = np.full((n_runs, n_mus, max_windows, 2), np.nan)
        count = np.zeros((n_runs, n_mus), dtype=np.int64)
        ticks[key] = np.count_nonzero(mask, axis=1)
        for r, j in np.argwhere(ticks[key] > 0):   # only the (run, muscle) pairs that leave the envelope
            a, b = _spans(np.ascontiguousarray(mask[r, :, j]))
            count[r, j] = a.size
            m = min(a.size, max_windows)
            win[r, j, :m, 0] = [_t(x) for x in time[a[:m]]]
            win[r, j, :m, 1] = [_t(x) for x in time[b[:m]]]
        out[f"{key}_windows"] = win
        out[f"{key}_count"] = count
        out[f"{key}_time"] = np.round(ticks[key] * dt, 12)
    out["envelope_time"] = np.round((ticks["above_max"] + ticks["below_min"]) * dt, 12)

    act = arr("activation", "muscle")
    with np.errstate(invalid="ignore"):
        sat = act >= SATURATION_LEVEL
    max_act = np.fmax.reduce(act, axis=1)   # NaN (padding after a stop) ignored; all NaN -> NaN
    any_sat = sat.any(axis=2)
    late = time > SATURATION_AFTER_S + _T_EPS
    out["saturated_time"] = np.round(np.count_nonzero(any_sat, axis=1) * dt, 12)
    out["saturated_time_after_transient"] = np.round(np.count_nonzero(any_sat & late[None, :], axis=1) * dt, 12)
    out["saturated_time_muscle"] = np.round(np.count_nonzero(sat, axis=1) * dt, 12)
    out["max_activation"] = max_act

    # counted by the kernel over every tick, saved or not (nmsim.codes' tally)
    counts = np.asarray(ds["qp_status_counts"].transpose("run", "qp_status_value").values, dtype=np.int64)
    status = list(ds["qp_status_value"].values)
    out["qp_fallback_steps"] = counts[:, status.index(QP_INFEASIBLE_FALLBACK)]
    out["qp_nonoptimal_steps"] = counts.sum(axis=1) - counts[:, status.index(QP_OPTIMAL)]
    out["initial_qp_status"] = np.asarray(ds["initial_qp_status"].values, dtype=np.int64)
    out["stop_time"] = np.asarray(ds["stop_time"].values, dtype=float)
    out["run_status"] = np.asarray([str(s) for s in ds["run_status"].values], dtype=object)
    out["peak_error"] = peak
    out["peak_error_time"] = peak_time
    out["rms_error"] = rms
    return {name: out[name] for name in METRIC_DIMS}
