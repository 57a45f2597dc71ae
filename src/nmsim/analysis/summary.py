"""Summary numbers of one closed-loop result (Section 5 of Rengifo et al. 2010).

:func:`summarize` turns a result :class:`xarray.Dataset` (layout of
:mod:`nmsim.io.dataset`) into a plain, JSON-serialisable ``dict``: the peak
joint tracking errors (degrees, Fig. 13), the time windows where a muscle's
desired force leaves its envelope (12) (Figs. 10-11: "muscle 3 cannot track
the desired force in [1.3, 2.1] s"), the time with saturated activations
(Fig. 12) and the force-sharing QP statistics.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np

__all__ = ["muscle_fo", "out_of_envelope_windows", "summarize", "window_overlap",
           "SATURATION_LEVEL", "SATURATION_AFTER_S"]

#: An activation at or above this level counts as saturated (a <= 1 by (1)).
SATURATION_LEVEL = 0.99
#: Start of the "after the initial transient" saturation count, s.
SATURATION_AFTER_S = 0.2
#: Slack on time comparisons, s (ticks are multiples of the control step).
_T_EPS = 1e-9


def muscle_fo(ds) -> np.ndarray:
    """Maximal isometric force ``fo`` (N) of each muscle of ``ds``, in the order
    of its ``muscle`` coordinate, read from the model TOML text kept in
    ``ds.attrs["model"]``. Raises ``ValueError`` if it cannot be found.

    >>> import xarray as xr
    >>> ds = xr.Dataset(coords={"muscle": ["a", "b"]},
    ...                 attrs={"model": '[[muscles]]\\nname = "b"\\nfo = 2.0\\n'
    ...                                 '[[muscles]]\\nname = "a"\\nfo = 1.0\\n'})
    >>> muscle_fo(ds).tolist()
    [1.0, 2.0]
    """
    names = [str(m) for m in ds["muscle"].values]
    text = ds.attrs.get("model")
    if not isinstance(text, str) or not text.strip():
        raise ValueError("the result has no model text (attrs['model']); pass fo explicitly")
    try:
        muscles = tomllib.loads(text).get("muscles", [])
        by_name = {str(m["name"]): float(m["fo"]) for m in muscles}
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"cannot read the muscles' fo from attrs['model']: {exc}") from None
    if all(n in by_name for n in names):
        return np.array([by_name[n] for n in names], dtype=float)
    if len(muscles) == len(names):  # names changed but the order is the model's
        return np.array([float(m["fo"]) for m in muscles], dtype=float)
    raise ValueError(f"attrs['model'] has muscles {sorted(by_name)}, the result has {names}")


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) indices of the contiguous runs of True in a 1-D mask."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(np.int8))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist()))


def _windows(time: np.ndarray, mask: np.ndarray) -> list[list[float]]:
    return [[_t(time[a]), _t(time[b])] for a, b in _runs(mask)]


def _t(x) -> float:
    """A time (s) as a float, rounded to 1e-12 s to drop the noise of t = k dt."""
    return round(float(x), 12)


def _tick(time: np.ndarray) -> float:
    """Spacing of the saved ticks, s (0 for a single tick)."""
    if time.size < 2:
        return 0.0
    return float(np.median(np.diff(time)))


def out_of_envelope_windows(ds, *, fo=None, tol_fraction=1e-6) -> dict:
    """Per muscle, the time windows ``[t_start, t_end]`` (s; the end is the last
    tick inside) where ``force_des > force_max + tol*fo`` (``"above_max"``) and
    where ``force_des < force_min - tol*fo`` (``"below_min"``)."""
    time = np.asarray(ds["time"].values, dtype=float)
    fo = muscle_fo(ds) if fo is None else np.broadcast_to(np.asarray(fo, dtype=float), (ds.sizes["muscle"],))
    fd = np.asarray(ds["force_des"].transpose("time", "muscle").values, dtype=float)
    fmin = np.asarray(ds["force_min"].transpose("time", "muscle").values, dtype=float)
    fmax = np.asarray(ds["force_max"].transpose("time", "muscle").values, dtype=float)
    tol = tol_fraction * fo
    out = {}
    with np.errstate(invalid="ignore"):
        above = fd > fmax + tol
        below = fd < fmin - tol
    for j, name in enumerate(ds["muscle"].values):
        out[str(name)] = {"above_max": _windows(time, above[:, j]),
                          "below_min": _windows(time, below[:, j])}
    return out


def window_overlap(windows, interval) -> tuple[float, float]:
    """Length (s) of the overlap of the union of ``windows`` with ``interval``,
    and the length of the union of both: their ratio is the Jaccard index of a
    simulated failure window against e.g. the paper's ``[1.3, 2.1]`` s.

    >>> window_overlap([[1.0, 1.5], [1.8, 2.5]], (1.3, 2.1))
    (0.5, 1.5)
    """
    lo, hi = float(interval[0]), float(interval[1])
    if not hi >= lo:
        raise ValueError(f"interval must be (start, end) with end >= start, got {interval!r}")
    spans = sorted((float(a), float(b)) for a, b in windows)
    for a, b in spans:
        if not b >= a:
            raise ValueError(f"each window must be [start, end] with end >= start, got {[a, b]!r}")
    merged: list[list[float]] = []
    for a, b in spans:
        if merged and a <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    covered = sum(b - a for a, b in merged)
    overlap = sum(max(0.0, min(b, hi) - max(a, lo)) for a, b in merged)
    union = covered + (hi - lo) - overlap
    return float(overlap), float(union)


def _joint_index(ds, name: str, fallback: int) -> int | None:
    joints = [str(j) for j in ds["joint"].values]
    if name in joints:
        return joints.index(name)
    return fallback if fallback < len(joints) else None


def _peak_deg(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.degrees(np.max(np.abs(x)))) if x.size else None


def _criterion(value):
    try:
        return int(str(value))
    except ValueError:
        return str(value)


def summarize(ds, tol_fraction=1e-6, *, fo=None) -> dict:
    """Summary of one result, as plain JSON-serialisable types.

    Keys: ``criterion``; ``peak_elbow_error_deg`` and ``peak_shoulder_error_deg``
    (max over time of ``|q_des - q|``, degrees; joints named ``"elbow"`` and
    ``"shoulder"``, else indices 1 and 0); ``envelope_windows`` (per muscle,
    ``above_max`` / ``below_min`` windows ``[t_start, t_end]`` s, see
    :func:`out_of_envelope_windows`) with ``envelope_time_s`` (per muscle, the
    time out of the envelope, ticks times the tick spacing) and
    ``worst_muscle`` (the muscle longest out of its envelope, ``None`` if none
    is); ``saturated_time_s`` (time with any activation >= 0.99),
    ``saturated_time_after_0.2s_s`` (same, ticks with t > 0.2 s) and
    ``saturated_time_per_muscle_s``; ``qp_fallback_steps`` (qp_status == 1),
    ``qp_nonoptimal_steps`` (qp_status != 0); ``run_status``; ``wall_time_s``
    (``None`` if not recorded); ``duration_s`` and ``n_ticks``.

    ``tol_fraction`` scales the envelope test's slack ``tol * fo``; ``fo`` (N,
    per muscle) defaults to :func:`muscle_fo`.
    """
    time = np.asarray(ds["time"].values, dtype=float)
    dt = _tick(time)
    err = np.asarray((ds["q_des"] - ds["q"]).transpose("time", "joint").values, dtype=float)
    i_sh, i_el = _joint_index(ds, "shoulder", 0), _joint_index(ds, "elbow", 1)

    windows = out_of_envelope_windows(ds, fo=fo, tol_fraction=tol_fraction)
    # Time out of the envelope per muscle: ticks in windows times the tick spacing.
    index = {_t(t): k for k, t in enumerate(time)}
    env_time = {}
    for name, w in windows.items():
        n = sum(index[b] - index[a] + 1 for a, b in w["above_max"] + w["below_min"])
        env_time[name] = _t(n * dt)
    worst = max(env_time, key=env_time.get) if env_time and max(env_time.values()) > 0 else None
    if worst is None and any(w["above_max"] or w["below_min"] for w in windows.values()):
        worst = next(n for n, w in windows.items() if w["above_max"] or w["below_min"])

    act = np.asarray(ds["activation"].transpose("time", "muscle").values, dtype=float)
    with np.errstate(invalid="ignore"):
        sat = act >= SATURATION_LEVEL
    any_sat = sat.any(axis=1)
    late = time > SATURATION_AFTER_S + _T_EPS
    qp = np.asarray(ds["qp_status"].values)
    wall = ds.attrs.get("wall_time_s")
    return {
        "criterion": _criterion(ds.attrs.get("criterion")),
        "peak_elbow_error_deg": None if i_el is None else _peak_deg(err[:, i_el]),
        "peak_shoulder_error_deg": None if i_sh is None else _peak_deg(err[:, i_sh]),
        "envelope_windows": windows,
        "envelope_time_s": env_time,
        "worst_muscle": worst,
        "saturated_time_s": _t(np.count_nonzero(any_sat) * dt),
        f"saturated_time_after_{SATURATION_AFTER_S:g}s_s": _t(np.count_nonzero(any_sat & late) * dt),
        "saturated_time_per_muscle_s": {str(m): _t(np.count_nonzero(sat[:, j]) * dt)
                                        for j, m in enumerate(ds["muscle"].values)},
        "qp_fallback_steps": int(np.count_nonzero(qp == 1)),
        "qp_nonoptimal_steps": int(np.count_nonzero(qp != 0)),
        "run_status": str(ds.attrs.get("run_status", "unknown")),
        "wall_time_s": None if wall is None or not math.isfinite(float(wall)) else float(wall),
        "duration_s": _t(time[-1] - time[0]) if time.size else 0.0,
        "n_ticks": int(time.size),
    }
