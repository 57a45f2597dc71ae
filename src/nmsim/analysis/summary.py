"""Summary numbers of one closed-loop result (Section 5 of Rengifo et al. 2010).

:func:`summarize` turns a result :class:`xarray.Dataset` (layout of
:mod:`nmsim.io.dataset`) into a plain, JSON-serialisable ``dict``: the peak
joint tracking errors (degrees, Fig. 13), the time windows where a muscle's
desired force leaves its envelope (12) (Figs. 10-11: "muscle 3 cannot track
the desired force in [1.3, 2.1] s"), the time with saturated activations
(Fig. 12) and the force-sharing QP statistics.

It works on a single run of :func:`nmsim.simulate` (a ``dict``) and on a batch
of :func:`nmsim.simulate_batch` (a table, one row per run); :func:`batch_member`
turns one run of a batch into a single-run Dataset that every helper and
figure accepts. :func:`summary_lines` formats summaries as the table that
``nmsim simulate`` and ``nmsim reproduce`` print.

>>> import nmsim
>>> ds = nmsim.simulate(criterion=21, duration=0.05)
>>> s = nmsim.summarize(ds)
>>> s["criterion"], s["n_ticks"], s["run_status"], sorted(s["envelope_windows"]["m3_elbow_flexor"])
(21, 51, 'completed', ['above_max', 'below_min'])
>>> print(summary_lines({"21": s})[0])
criterion  elbow err (deg)  worst muscle out of envelope (s)  a>=0.99 (s)  QP fallback  wall (s)  status
>>> batch = nmsim.simulate_batch([{"criterion": 21}, {"criterion": 27}], duration=0.05)
>>> table = nmsim.summarize(batch)
>>> table[["criterion", "qp_fallback_steps", "run_status"]].values.tolist()
[[21, 0, 'completed'], [27, 0, 'completed']]
>>> batch_member(batch, 1).attrs["criterion"]
'27'
"""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np

from nmsim.codes import QP_INFEASIBLE_FALLBACK, QP_OPTIMAL

__all__ = ["batch_member", "envelope_text", "is_batch", "muscle_fo", "out_of_envelope_windows",
           "peak_errors_deg", "peak_errors_m", "summarize", "summary_lines", "window_overlap", "SATURATION_LEVEL", "SATURATION_AFTER_S"]

#: An activation at or above this level counts as saturated (a <= 1 by (1)).
SATURATION_LEVEL = 0.99
#: Start of the "after the initial transient" saturation count, s.
SATURATION_AFTER_S = 0.2
#: Slack on time comparisons, s (ticks are multiples of the control step).
_T_EPS = 1e-9


def _fo(muscle: dict) -> float:
    """The maximal isometric force (N) of a model file's muscle table, any
    family (the first column of every family's row; format 1 has ``fo``)."""
    from nmsim.muscle.families import FAMILIES

    family = muscle.get("family")
    return float(muscle[FAMILIES[family].parameter_names()[0] if family in FAMILIES else "fo"])


def muscle_fo(ds) -> np.ndarray:
    """Maximal isometric force ``fo`` (N) of each muscle of ``ds``, in the order
    of its ``muscle`` coordinate, read from the model TOML text kept in
    ``ds.attrs["model"]`` (or from a ``fo`` coordinate, as a batch run with
    ``model_changes={"fo": ...}`` has). Raises ``ValueError`` if it cannot be found.

    >>> import xarray as xr
    >>> ds = xr.Dataset(coords={"muscle": ["a", "b"]},
    ...                 attrs={"model": '[[muscles]]\\nname = "b"\\nfo = 2.0\\n'
    ...                                 '[[muscles]]\\nname = "a"\\nfo = 1.0\\n'})
    >>> muscle_fo(ds).tolist()
    [1.0, 2.0]
    """
    names = [str(m) for m in ds["muscle"].values]
    if "fo" in ds.coords and set(ds["fo"].dims) <= {"muscle"}:   # a batch run's model_changes
        return np.broadcast_to(np.asarray(ds["fo"].values, dtype=float), (len(names),)).copy()
    text = ds.attrs.get("model")
    if not isinstance(text, str) or not text.strip():
        raise ValueError("the result has no model text (attrs['model']); pass fo explicitly")
    try:
        muscles = tomllib.loads(text).get("muscles", [])
        by_name = {str(m["name"]): _fo(m) for m in muscles}
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"cannot read the muscles' fo from attrs['model']: {exc}") from None
    if all(n in by_name for n in names):
        return np.array([by_name[n] for n in names], dtype=float)
    if len(muscles) == len(names):  # names changed but the order is the model's
        return np.array([_fo(m) for m in muscles], dtype=float)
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


#: Joints whose peak error also has a key of its own, ``peak_<name>_error_deg``
#: (the paper's arm; ``nmsim reproduce``'s summary.json and docs/reproduction.md).
NAMED_JOINT_KEYS = ("shoulder", "elbow")


def _peak(x: np.ndarray) -> float | None:
    """max |x| over the finite values of ``x``, None if there are none."""
    x = x[np.isfinite(x)]
    return float(np.max(np.abs(x))) if x.size else None


def _peak_deg(x: np.ndarray) -> float | None:
    p = _peak(x)
    return None if p is None else float(np.degrees(p))


def _peak_errors(ds, unit: str, scale) -> dict:
    from nmsim.io.dataset import coordinate_units_of

    err = np.asarray((ds["q_des"] - ds["q"]).transpose("time", "joint").values, dtype=float)
    units = coordinate_units_of(ds)
    return {str(name): scale(err[:, j]) for j, name in enumerate(ds["joint"].values) if units[j] == unit}


def peak_errors_m(ds) -> dict:
    """Peak tracking error of every translational coordinate (unit ``m`` in the
    ``units`` coordinate, e.g. a pelvis translation), ``{name: max over time of
    |q_des - q|}`` in m (``None`` with no finite value); empty for a model whose
    coordinates all turn."""
    return _peak_errors(ds, "m", _peak)


def peak_errors_deg(ds) -> dict:
    """Peak tracking error of every rotational joint, ``{joint name: max over time of
    |q_des - q|}`` in degrees (``None`` for a joint with no finite value), in
    the order of the ``joint`` coordinate; translations (unit ``m`` in the ``units``
    coordinate) are in :func:`peak_errors_m` instead.

    >>> import xarray as xr
    >>> ds = xr.Dataset({"q": (("time", "joint"), [[0.0, 0.0], [0.0, 0.1]]),
    ...                  "q_des": (("time", "joint"), [[0.0, -0.2], [0.05, 0.0]])},
    ...                 coords={"joint": ["hip", "knee"]})
    >>> {k: round(v, 3) for k, v in peak_errors_deg(ds).items()}
    {'hip': 2.865, 'knee': 11.459}
    """
    return _peak_errors(ds, "rad", _peak_deg)


def _worst_joint(peaks: dict):
    """``(name, deg)`` of the joint with the largest peak error, ``(None, None)`` if none has one."""
    known = {k: v for k, v in peaks.items() if v is not None}
    if not known:
        return None, None
    name = max(known, key=known.get)
    return name, known[name]


def _criterion(ds):
    """The criterion of a run: the ``criterion`` coordinate of a batch member, else the attribute."""
    value = ds["criterion"].values.item() if "criterion" in ds.coords and ds["criterion"].ndim == 0 \
        else ds.attrs.get("criterion")
    if value is None:
        return None
    try:
        return int(str(value))
    except ValueError:
        return str(value)


def is_batch(ds) -> bool:
    """True for a batch of :func:`nmsim.simulate_batch` (a ``run`` dimension)."""
    return "run" in ds.dims


def batch_member(ds, run: int):
    """Run ``run`` (an index along ``run``) of a batch as a single-run Dataset:
    the ticks after its stop (NaN padding) are dropped and its per-run
    coordinates become the attributes :func:`nmsim.simulate` sets
    (``criterion``, ``run_status``, ``settings``, ``qp_fallback_steps``...).
    The batch's wall time is not a run's and is left out."""
    if not is_batch(ds):
        raise ValueError("batch_member needs a batch (a Dataset with a 'run' dimension)")
    n = ds.sizes["run"]
    if isinstance(run, bool) or not isinstance(run, (int, np.integer)):
        raise TypeError(f"run must be an integer index, got {type(run).__name__} {run!r}")
    if not -n <= run < n:
        raise ValueError(f"run must be in 0..{n - 1} (the batch has {n} runs), got {run}")
    one = ds.isel(run=int(run))
    if "step_flags" in one:
        valid = np.asarray(one["step_flags"].values) >= 0
        if not valid.all():
            one = one.isel(time=np.flatnonzero(valid))
    attrs = {k: v for k, v in ds.attrs.items() if k not in ("wall_time_s", "n_runs", "runs_completed", "workers")}
    for key in ("criterion", "run_status", "model_name", "initial_qp_status", "qp_fallback_steps", "qp_ticks"):
        if key in one.coords:
            value = one[key].values.item()
            attrs[key] = str(value) if key == "criterion" else value
    if "qp_status_counts" in one.coords:   # the run's tally over every tick, as simulate() records it
        counts = dict(zip(one["qp_status_value"].values.tolist(), one["qp_status_counts"].values.tolist()))
        attrs["qp_nonoptimal_steps"] = int(sum(c for v, c in counts.items() if v != QP_OPTIMAL))
    if "run_settings" in one:
        attrs["settings"] = str(one["run_settings"].values.item())
    attrs["batch_run"] = int(run) % n
    one.attrs = attrs
    return one


def _json_list(value) -> list:
    if value is None:
        return []
    if isinstance(value, str):
        try:
            got = json.loads(value)
        except ValueError:
            return [line for line in value.splitlines() if line.strip()]
        return [str(w) for w in got] if isinstance(got, list) else [str(got)]
    return [str(w) for w in value]


def summarize(ds, tol_fraction=1e-6, *, fo=None):
    """Summary of one result, as plain JSON-serialisable types; for a batch, a
    table (:class:`pandas.DataFrame`, one row per run, see below).

    Keys: ``criterion``; ``peak_error_deg`` (per rotational joint, by name: max over time
    of ``|q_des - q|``, degrees, see :func:`peak_errors_deg`); ``peak_error_m`` (the same
    for the translational coordinates, m, :func:`peak_errors_m`; empty for most models); for a model
    with joints named ``"elbow"`` or ``"shoulder"`` (the paper's arm, arm3)
    also ``peak_elbow_error_deg`` / ``peak_shoulder_error_deg``, the same
    numbers (a model without such a joint has no such key: no joint is taken
    for an elbow by its position); ``envelope_windows`` (per muscle,
    ``above_max`` / ``below_min`` windows ``[t_start, t_end]`` s, see
    :func:`out_of_envelope_windows`) with ``envelope_time_s`` (per muscle, the
    time out of the envelope, ticks times the tick spacing) and
    ``worst_muscle`` (the muscle longest out of its envelope, ``None`` if none
    is); ``saturated_time_s`` (time with any activation >= 0.99),
    ``saturated_time_after_0.2s_s`` (same, ticks with t > 0.2 s) and
    ``saturated_time_per_muscle_s``; ``qp_fallback_steps`` (qp_status == 1),
    ``qp_nonoptimal_steps`` (qp_status != 0); ``run_status``; ``wall_time_s``
    (``None`` if not recorded); ``duration_s`` and ``n_ticks``.

    ``qp_fallback_fraction`` (fallback ticks over ticks where a QP was solved);
    ``model_warnings`` and ``run_warnings`` (lists of one-line strings).

    ``tol_fraction`` scales the envelope test's slack ``tol * fo``; ``fo`` (N,
    per muscle) defaults to :func:`muscle_fo`.

    A batch gives one row per run, indexed by ``run``: the run's coordinates
    (``criterion``, ``alpha``, ``tm``, gains...) then the scalar entries of the
    dict above, the peak errors as one column per joint (``peak_<joint>_error_deg``),
    with the envelope windows as text (``envelope``, e.g.
    ``"m3 >max 1.30-2.04"``, see :func:`envelope_text`) and the time the worst
    muscle spends out of its envelope (``worst_muscle_out_s``).
    """
    if is_batch(ds):
        return _summarize_batch(ds, tol_fraction=tol_fraction, fo=fo)
    time = np.asarray(ds["time"].values, dtype=float)
    dt = _tick(time)
    peaks = peak_errors_deg(ds)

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
    # counts over every tick (the kernel's tally, in the attrs since nmsim 0.3); a file of an
    # older nmsim has only its saved ticks to count
    n_solved = int(ds.attrs.get("qp_ticks", np.count_nonzero(qp >= 0)))
    n_fallback = int(ds.attrs.get("qp_fallback_steps", np.count_nonzero(qp == QP_INFEASIBLE_FALLBACK)))
    n_nonoptimal = int(ds.attrs.get("qp_nonoptimal_steps", np.count_nonzero((qp >= 0) & (qp != QP_OPTIMAL))))
    named = {f"peak_{j}_error_deg": peaks[j] for j in reversed(NAMED_JOINT_KEYS) if j in peaks}
    return {
        "criterion": _criterion(ds),
        "peak_error_deg": peaks,
        "peak_error_m": peak_errors_m(ds),
        **named,
        "envelope_windows": windows,
        "envelope_time_s": env_time,
        "worst_muscle": worst,
        "saturated_time_s": _t(np.count_nonzero(any_sat) * dt),
        f"saturated_time_after_{SATURATION_AFTER_S:g}s_s": _t(np.count_nonzero(any_sat & late) * dt),
        "saturated_time_per_muscle_s": {str(m): _t(np.count_nonzero(sat[:, j]) * dt)
                                        for j, m in enumerate(ds["muscle"].values)},
        "qp_fallback_steps": n_fallback,
        "qp_fallback_fraction": n_fallback / n_solved if n_solved else 0.0,
        "qp_nonoptimal_steps": n_nonoptimal,
        "run_status": str(ds.attrs.get("run_status", "unknown")),
        "wall_time_s": None if wall is None or not math.isfinite(float(wall)) else float(wall),
        "duration_s": _t(time[-1] - time[0]) if time.size else 0.0,
        "n_ticks": int(time.size),
        "model_warnings": _json_list(ds.attrs.get("model_warnings")),
        "run_warnings": _json_list(ds.attrs.get("run_warnings")),
    }


def _short(muscle: str) -> str:
    head = muscle.split("_")[0]
    return head if head[:1] == "m" and head[1:].isdigit() else muscle


def envelope_text(summary: dict, max_windows: int = 2) -> str:
    """The out-of-envelope windows of a summary's worst muscle as text:
    ``"m3 >max 1.30-2.04"``, ``"none"`` if every force stayed inside.

    >>> envelope_text({"worst_muscle": "m3_elbow_flexor", "envelope_windows":
    ...     {"m3_elbow_flexor": {"above_max": [[1.3, 2.04]], "below_min": []}}})
    'm3 >max 1.30-2.04'
    """
    name = summary.get("worst_muscle")
    if name is None:
        return "none"
    w = summary["envelope_windows"][name]
    spans = sorted([(a, b, ">max") for a, b in w["above_max"]] + [(a, b, "<min") for a, b in w["below_min"]])
    cells = [f"{kind} {a:.2f}-{b:.2f}" for a, b, kind in spans[:max_windows]]
    more = f" +{len(spans) - max_windows}" if len(spans) > max_windows else ""
    return f"{_short(name)} {', '.join(cells)}{more}"


def _fmt(x, spec: str) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def summary_lines(summaries: dict) -> list[str]:
    """The table printed by ``nmsim simulate`` and ``nmsim reproduce``: a header
    and one line per ``{label: summary}`` (labels are criteria; a key
    ``"settings"`` is skipped): peak elbow error (``elbow err``, when every run
    has a joint named ``"elbow"``; else ``peak err``, the largest over the
    joints, with the joint's name), the worst muscle's windows out of its
    envelope, time with a saturated activation, QP fallbacks, wall time and
    run status."""
    runs = {k: s for k, s in summaries.items() if k != "settings"}
    elbow = bool(runs) and all("peak_elbow_error_deg" in s for s in runs.values())
    header = ["criterion", "elbow err (deg)" if elbow else "peak err (deg)", "worst muscle out of envelope (s)",
              "a>=0.99 (s)", "QP fallback", "wall (s)", "status"]
    rows = []
    for key, s in runs.items():
        label = str(key) if str(key).startswith("(") else f"({key})"
        if elbow:
            err = _fmt(s["peak_elbow_error_deg"], ".2f")
        else:
            joint, deg = _worst_joint(s.get("peak_error_deg", {}))
            err = "n/a" if joint is None else f"{_fmt(deg, '.2f')} {joint}"
        rows.append([label, err, envelope_text(s),
                     _fmt(s["saturated_time_s"], ".3f"), str(s["qp_fallback_steps"]),
                     _fmt(s["wall_time_s"], ".2f"), s["run_status"]])
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)]
    left = {0, 2, 6}

    def fmt(cells):
        return "  ".join(c.ljust(w) if i in left else c.rjust(w)
                         for i, (c, w) in enumerate(zip(cells, widths))).rstrip()

    return [fmt(header)] + [fmt(r) for r in rows]


_ROW_SKIP = ("envelope_windows", "envelope_time_s", "saturated_time_per_muscle_s", "model_warnings",
             "run_warnings", "wall_time_s", "criterion", "peak_error_deg", "peak_error_m")


def _summarize_batch(ds, *, tol_fraction, fo):
    import pandas as pd

    rows = []
    run_coords = [k for k, c in ds.coords.items() if c.dims == ("run",) and k not in ("run", "run_status")]
    for i in range(ds.sizes["run"]):
        one = batch_member(ds, i)
        s = summarize(one, tol_fraction=tol_fraction, fo=fo)
        row = {"run": int(ds["run"].values[i])}
        for k in run_coords:
            v = ds[k].values[i]
            row[k] = v.item() if hasattr(v, "item") else v
        if "criterion" in row:
            row["criterion"] = s["criterion"]   # 21, not "21"
        row.update({k: v for k, v in s.items() if k not in _ROW_SKIP})
        row.update({f"peak_{j}_error_deg": v for j, v in s["peak_error_deg"].items()})
        row.update({f"peak_{j}_error_m": v for j, v in s["peak_error_m"].items()})
        row["envelope"] = envelope_text(s)
        row["worst_muscle_out_s"] = s["envelope_time_s"].get(s["worst_muscle"], 0.0) if s["worst_muscle"] else 0.0
        row["warnings"] = "; ".join(s["run_warnings"])
        rows.append(row)
    return pd.DataFrame(rows).set_index("run")
