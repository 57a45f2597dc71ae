"""Sweeps on Dask: many closed loops from one TOML spec, results streamed to Zarr.

``nmsim.sweep(spec, out)`` (or ``nmsim sweep SPEC.toml --out RESULTS.zarr``)
turns a spec (:mod:`nmsim.sweep.spec`) into runs, splits them into chunks, runs
each chunk as one compiled :func:`nmsim.simulate_batch` call on a Dask worker
(:mod:`nmsim.sweep.execute`) and writes each chunk's summaries, and optionally
its traces, into a Zarr store as it arrives (:mod:`nmsim.sweep.store`).
Re-running the same sweep on the same store resumes it. Sobol sensitivity
analysis of a Saltelli sweep: :mod:`nmsim.sweep.sensitivity`.

This package is cheap to import: Dask, Zarr and SALib are imported only when a
sweep runs. The package itself is callable, ``nmsim.sweep(...)`` being
:func:`sweep`, so that ``nmsim.sweep`` means the same whichever of
``import nmsim.sweep`` and ``from nmsim import sweep`` ran first.

>>> import nmsim
>>> spec = nmsim.sweep.load_spec({"model": "rengifo2010", "run": {"criterion": 27, "duration": 0.1},
...                              "parameters": {"kp": [300.0, 400.0]}})
>>> spec.n_runs
2
"""

from __future__ import annotations

import importlib
import inspect
import sys
import types

__all__ = ["SpecError", "SweepError", "SweepSpec", "load_spec", "spec_from_text", "sweep"]

_LAZY = {
    "SpecError": "nmsim.sweep.spec",
    "SweepSpec": "nmsim.sweep.spec",
    "load_spec": "nmsim.sweep.spec",
    "spec_from_text": "nmsim.sweep.spec",
    "SweepError": "nmsim.errors",
}


def sweep(spec, out, *, scheduler=None, workers=None, chunk_size=None, force=False, progress=True,
          callback=None):
    """Run the sweep ``spec`` and stream its results into the Zarr store ``out``;
    returns the store, opened with :func:`xarray.open_zarr`.

    Parameters
    ----------
    spec : a spec file (path), a dict of the same form, or a :class:`SweepSpec`.
    out : the Zarr store (a directory). If it holds this same sweep, finished
        chunks are skipped (resume); if it holds another sweep, it is refused
        unless ``force=True``, which replaces it.
    scheduler : ``None`` for a local cluster (one single-threaded worker process
        per core), the address of a running scheduler (``"tcp://HOST:PORT"``,
        from ``dask scheduler``), or a :class:`distributed.Client`.
    workers : worker processes of the local cluster (default: one per core).
    chunk_size : runs per chunk, one :func:`nmsim.simulate_batch` call each
        (default 50, or the store's when resuming).
    progress : show a progress bar (chunks done, runs per second, ETA).
    callback : called as ``callback(done, total)`` (chunks) after each stored chunk.

    The full description is in :func:`nmsim.sweep.execute.run_sweep`.
    """
    from nmsim.sweep.execute import run_sweep

    return run_sweep(spec, out, scheduler=scheduler, workers=workers, chunk_size=chunk_size, force=force,
                     progress=progress, callback=callback)


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'nmsim.sweep' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


class _CallableModule(types.ModuleType):
    """``nmsim.sweep(...)`` calls :func:`sweep`."""

    def __call__(self, *args, **kwargs):
        return sweep(*args, **kwargs)


__signature__ = inspect.signature(sweep)
sys.modules[__name__].__class__ = _CallableModule
