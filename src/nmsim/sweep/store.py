"""The Zarr store of a sweep: its layout, chunk-by-chunk writes, and resuming.

Layout (Zarr format 2, whose text arrays every Zarr reader understands):

- dimension ``run``; coordinates ``run`` (0..n-1), ``point`` (the sample point
  of each run: runs of one point differ only in their ``[cross]`` values) and
  one per parameter, named as in the spec (``alpha``,
  ``muscles.m3_elbow_flexor.fo``...), with each run's value;
- the metrics of :mod:`nmsim.sweep.metrics` (``peak_error`` (run, joint) in
  rad, ``run_status``, ``qp_fallback_steps``, the envelope windows per
  muscle...) and, with ``keep = "traces"``, the per-tick variables of
  :func:`nmsim.simulate` at the spec's ``save_rate``, dims (run, time, ...);
- per chunk of runs: ``chunk_done`` (1 once the chunk's runs are all written),
  ``chunk_wall_time`` and ``chunk_cpu_time`` (s, of its task on its worker),
  ``chunk_worker`` (the worker's address) and
  ``chunk_peak_rss`` (MiB, the worker process's peak resident memory so far);
- attributes: ``spec`` (the spec's TOML text), ``spec_resolved`` (JSON),
  ``spec_sha256`` (the sweep's identity), ``nmsim_version``,
  ``source_fingerprint``, ``model`` (the model file's text), ``model_path``,
  ``chunk_size``, ``n_runs``, ``n_chunks``, ``created`` and ``sessions`` (JSON:
  when each invocation ran, where, and how many chunks it stored).

Every array is chunked by ``chunk_size`` runs along ``run`` (one chunk of the
sweep is one Zarr chunk), and the ``chunk_*`` arrays by 1, so each chunk of the
sweep writes files of its own. The writer is the client alone, one chunk after
the other: the chunk's data first, its ``chunk_done`` flag last, so a chunk
cut off by a crash is simply run again on resume.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import shutil
import warnings
from pathlib import Path

import numpy as np

from nmsim.errors import SweepError
from nmsim.sweep.metrics import METRIC_DIMS

__all__ = ["FORMAT", "StoreState", "create", "is_sweep_store", "open_store", "prepare", "read_attrs",
           "record_session", "write_chunk"]

#: Version of this layout (``attrs["nmsim_sweep_format"]``).
FORMAT = 1
#: Zarr format written (2: text arrays with a stable, widely read encoding).
ZARR_FORMAT = 2
_BOUNDS = ("start", "end")


@contextlib.contextmanager
def _quiet_zarr():
    """Zarr's notes on consolidated metadata and format 2 are expected here."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*[Cc]onsolidated metadata.*")
        warnings.filterwarnings("ignore", category=FutureWarning, module="zarr")
        yield


def read_attrs(out) -> dict | None:
    """The attributes of the sweep store ``out``, or ``None`` if it is none."""
    import zarr

    p = Path(out)
    if not (p / ".zgroup").is_file():
        return None
    try:
        attrs = dict(zarr.open_group(str(p), mode="r", zarr_format=ZARR_FORMAT).attrs)
    except Exception:  # noqa: BLE001 - unreadable: not ours
        return None
    return attrs if attrs.get("nmsim_sweep_format") is not None else None


def is_sweep_store(out) -> bool:
    """True if ``out`` is a Zarr store written by :mod:`nmsim.sweep`."""
    return read_attrs(out) is not None


def chunk_bounds(n_runs: int, chunk_size: int, index: int) -> tuple[int, int]:
    lo = index * chunk_size
    return lo, min(n_runs, lo + chunk_size)


class StoreState:
    """What :func:`prepare` found: ``chunk_size``, ``n_chunks`` and ``done``
    (a bool per chunk), ``resumed`` (the store held this sweep already)."""

    def __init__(self, chunk_size, done, resumed):
        self.chunk_size = int(chunk_size)
        self.done = np.asarray(done, dtype=bool)
        self.n_chunks = int(self.done.size)
        self.resumed = bool(resumed)


def _done_flags(out) -> np.ndarray:
    import zarr

    g = zarr.open_group(str(out), mode="r", zarr_format=ZARR_FORMAT)
    return np.asarray(g["chunk_done"][:]) == 1


def prepare(out, spec, chunk_size, *, force: bool, default_chunk_size: int) -> StoreState:
    """Check ``out`` and make it ready: resume it if it holds this sweep, else
    (after the checks of :func:`nmsim.io.safety.check_output_target`) create it.

    Raises :class:`~nmsim.errors.SweepError` if it holds another sweep
    (or this sweep from another nmsim version) and ``force`` is false."""
    from nmsim import __version__
    from nmsim.io.safety import check_output_target

    out = Path(out)
    attrs = read_attrs(out)
    if attrs is not None and not force:
        same = attrs.get("spec_sha256") == spec.sha256()
        if not same:
            raise SweepError(f"{out} holds another sweep (its spec or model differs from this one); "
                             f"choose another output, or pass force=True to replace it",
                             cli_message=f"{out} holds another sweep (its spec or model differs from this "
                                         f"one); choose another --out, or pass --force to replace it")
        if attrs.get("nmsim_version") != __version__:
            raise SweepError(f"{out} was started by nmsim {attrs.get('nmsim_version')}, this is {__version__}: "
                             f"resuming would mix results of two versions; pass force=True to start over",
                             cli_message=f"{out} was started by nmsim {attrs.get('nmsim_version')}, this is "
                                         f"{__version__}: resuming would mix results of two versions; pass "
                                         f"--force to start over")
        stored = int(attrs["chunk_size"])
        if chunk_size is not None and int(chunk_size) != stored:
            raise SweepError(f"{out} was started with chunk_size={stored}; resume with the same chunk "
                             f"size (or leave it out)",
                             cli_message=f"{out} was started with --chunk-size {stored}; resume with the "
                                         f"same chunk size (or leave it out)")
        return StoreState(stored, _done_flags(out), resumed=True)
    target = check_output_target(out, force=force, kind="directory")
    if target.exists():
        if any(target.iterdir()):   # a store (check_output_target allows only that, with force)
            shutil.rmtree(target)
        else:
            target.rmdir()
    cs = int(default_chunk_size if chunk_size is None else chunk_size)
    n_chunks = max(1, math.ceil(spec.n_runs / cs))
    create(target, spec, cs)
    return StoreState(cs, np.zeros(n_chunks, dtype=bool), resumed=False)


def _trace_layout(spec):
    """``(time values, {name: (dims, units, long_name)})`` of the kept traces."""
    from nmsim.io.dataset import VARIABLE_META

    control_rate = float(spec.common.get("control_rate", 1000.0))
    n_steps = int(round(spec.duration * control_rate))
    every = spec.output.trace_every
    times = np.arange(n_steps // every + 1) * every / control_rate
    return times, {v: VARIABLE_META[v] for v in spec.output.variables}


def _trace_dtype(name):
    return np.int64 if name in ("qp_status", "step_flags") else np.float64


def create(out, spec, chunk_size: int) -> None:
    """Write the empty store: coordinates, metadata, and arrays to be filled chunk by chunk."""
    import dask.array as da
    import xarray as xr

    from nmsim import __version__
    from nmsim._jit_cache import source_fingerprint

    model = spec.model
    n, cs = spec.n_runs, int(chunk_size)
    n_chunks = max(1, math.ceil(n / cs))
    sizes = {"joint": model.n_joints, "muscle": model.n_muscles, "window": spec.output.max_windows,
             "bound": 2}
    data_vars, encoding = {}, {}
    for name, (dims, units) in METRIC_DIMS.items():
        shape = (n,) + tuple(sizes[d] for d in dims)
        chunks = (cs,) + shape[1:]
        if name == "run_status":
            data = np.full(n, "not run", dtype=object)
        elif name in ("above_max_count", "below_min_count", "qp_fallback_steps", "qp_nonoptimal_steps",
                      "initial_qp_status"):
            data = da.full(shape, -1, dtype=np.int64, chunks=chunks)
        else:
            data = da.full(shape, np.nan, dtype=np.float64, chunks=chunks)
        if units == "rad" and "joint" in dims and "m" in model.coordinate_units:   # a translation: its error in m
            units = "m" if set(model.coordinate_units) == {"m"} else "rad or m (the model's coordinates)"
        data_vars[name] = (("run",) + dims, data, {"units": units} if units else {})
        encoding[name] = {"chunks": chunks}
    coords = {
        "run": ("run", np.arange(n)),
        "point": ("run", np.arange(n) // spec.n_cross, {"long_name": "sample point of the run"}),
        "joint": ("joint", list(model.joint_names)),
        "muscle": ("muscle", list(model.muscle_names)),
        "window": ("window", np.arange(spec.output.max_windows)),
        "bound": ("bound", list(_BOUNDS)),
        "chunk": ("chunk", np.arange(n_chunks)),
    }
    for p in spec.all_parameters:
        vals = spec.coordinate(p.name)
        coords[p.name] = ("run", vals, {"long_name": "swept parameter: " + ", ".join(t.label for t, _ in p.targets),
                                        "distribution": p.dist})
    if spec.output.keep == "traces":
        times, meta = _trace_layout(spec)
        coords["time"] = ("time", times, {"units": "s"})
        nt = times.size
        for name, (dims, units, long_name) in meta.items():
            shape = (n, nt) + tuple(sizes[d] for d in dims if d != "time")
            chunks = (cs,) + shape[1:]
            dtype = _trace_dtype(name)
            data = da.full(shape, -1 if dtype is np.int64 else np.nan, dtype=dtype, chunks=chunks)
            data_vars[name] = (("run",) + dims, data, {"units": units, "long_name": long_name})
            encoding[name] = {"chunks": chunks}
    data_vars["chunk_done"] = (("chunk",), da.zeros(n_chunks, dtype=np.int8, chunks=1),
                               {"long_name": "1 once every run of the chunk is written"})
    data_vars["chunk_wall_time"] = (("chunk",), da.full(n_chunks, np.nan, chunks=1),
                                    {"units": "s", "long_name": "wall time of the chunk's task on its worker"})
    data_vars["chunk_cpu_time"] = (("chunk",), da.full(n_chunks, np.nan, chunks=1),
                                   {"units": "s", "long_name": "CPU time of the chunk's task on its worker"})
    data_vars["chunk_peak_rss"] = (("chunk",), da.full(n_chunks, np.nan, chunks=1),
                                   {"units": "MiB", "long_name": "peak resident memory of the worker process"})
    data_vars["chunk_worker"] = (("chunk",), np.full(n_chunks, "", dtype=object))
    for name in ("chunk_done", "chunk_wall_time", "chunk_cpu_time", "chunk_peak_rss", "chunk_worker"):
        encoding[name] = {"chunks": (1,)}
    ds = xr.Dataset(data_vars, coords=coords)
    ds.attrs.update({
        "title": f"nmsim sweep{': ' + spec.name if spec.name else ''}",
        "nmsim_sweep_format": FORMAT,
        "spec": spec.text,
        "spec_origin": spec.origin,
        "spec_resolved": json.dumps(spec.describe(), sort_keys=True, default=str),
        "spec_sha256": spec.sha256(),
        "nmsim_version": __version__,
        "source_fingerprint": source_fingerprint(),
        "model": model.source,
        "model_path": str(getattr(model, "path", "")),
        "chunk_size": cs,
        "n_runs": n,
        "n_chunks": n_chunks,
        "sample_method": spec.method,
        "parameters": json.dumps([p.name for p in spec.parameters]),
        "cross": json.dumps([c.name for c in spec.cross]),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "sessions": "[]",
    })
    with _quiet_zarr():
        ds.to_zarr(str(out), mode="w-", compute=False, consolidated=True, zarr_format=ZARR_FORMAT,
                   encoding=encoding)


def write_chunk(out, index: int, lo: int, hi: int, data: dict, *, wall_time: float, cpu_time: float,
                worker: str, peak_rss_mib: float) -> None:
    """Write chunk ``index``: the runs ``lo:hi`` of every variable in ``data``
    (name -> array with a leading run axis) and the chunk's bookkeeping, with
    ``to_zarr(region=...)``; then, in a call of its own, its ``chunk_done`` flag."""
    import xarray as xr

    dims = {name: ("run",) + d for name, (d, _) in METRIC_DIMS.items()}
    if any(name not in dims for name in data):
        from nmsim.io.dataset import VARIABLE_META

        for name, (d, _, _) in VARIABLE_META.items():
            dims.setdefault(name, ("run",) + d)
    ds = xr.Dataset({name: (dims[name], arr) for name, arr in data.items()})
    ds["chunk_wall_time"] = ("chunk", [float(wall_time)])
    ds["chunk_cpu_time"] = ("chunk", [float(cpu_time)])
    ds["chunk_peak_rss"] = ("chunk", [float(peak_rss_mib)])
    ds["chunk_worker"] = ("chunk", np.array([str(worker)], dtype=object))
    region = {"run": slice(lo, hi), "chunk": slice(index, index + 1)}
    flag = xr.Dataset({"chunk_done": ("chunk", np.array([1], dtype=np.int8))})
    with _quiet_zarr():
        # consolidated=True: the layout is read from .zmetadata once, not array by array
        ds.to_zarr(str(out), region=region, mode="r+", consolidated=True, zarr_format=ZARR_FORMAT)
        flag.to_zarr(str(out), region={"chunk": slice(index, index + 1)}, mode="r+", consolidated=True,
                     zarr_format=ZARR_FORMAT)


def record_session(out, session: dict) -> None:
    """Append one invocation's record to ``attrs["sessions"]`` and refresh the
    consolidated metadata."""
    import zarr

    with _quiet_zarr():
        g = zarr.open_group(str(out), mode="r+", zarr_format=ZARR_FORMAT)
        sessions = json.loads(g.attrs.get("sessions", "[]"))
        sessions.append(session)
        g.attrs["sessions"] = json.dumps(sessions, default=str)
        zarr.consolidate_metadata(str(out), zarr_format=ZARR_FORMAT)


def open_store(out):
    """The store as an :class:`xarray.Dataset` (lazy)."""
    import xarray as xr

    with _quiet_zarr():
        return xr.open_zarr(os.fspath(out), consolidated=True)
