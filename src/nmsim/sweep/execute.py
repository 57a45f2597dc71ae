"""Running a sweep on Dask: chunks of runs, one compiled batch each, streamed to Zarr.

The client (this process) validates the spec, prepares the store
(:mod:`nmsim.sweep.store`), and submits one task per chunk of runs that is not
stored yet. A task (:func:`run_chunk`, on a worker) builds the chunk's models
from the model file's text, runs the chunk as **one**
:func:`nmsim.simulate_batch` call single-threaded (``workers=1``: each Dask
worker is one process with one thread, so the cores are not oversubscribed),
and returns the chunk's metrics (:mod:`nmsim.sweep.metrics`) and, if asked,
its decimated traces. The client writes each result into the store as it
arrives, then flags the chunk done. At most a few chunks per worker are in
flight at a time, so memory is bounded on the workers and on the client
whatever the sweep's size.

What is not lost:

- a worker that dies mid-chunk: the scheduler runs its chunk again on another
  worker (Dask's own rescheduling);
- a run that fails numerically: it is stored with its ``run_status``, like
  every run; a run whose batch raises is retried on its own, and one that still
  raises is stored as ``"failed: ..."`` with NaN metrics, the rest of its chunk
  unaffected;
- a crash or Ctrl-C of the client: running the same sweep on the same store
  again skips the chunks already flagged done.

Clusters: by default a :class:`distributed.LocalCluster` with one worker
process per core; or an existing cluster (``dask scheduler`` and
``dask worker`` commands) given by its scheduler address; or a
:class:`distributed.Client` of the caller's. Workers need the same nmsim
version (checked per chunk).
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import math
import os
import signal
import socket
import sys
import threading
import time
import tomllib
import uuid
from collections import deque
from pathlib import Path

import numpy as np

from nmsim.errors import SweepError

__all__ = ["DEFAULT_CHUNK_SIZE", "ChunksFailedError", "SweepError", "default_workers", "run_chunk", "run_sweep"]

#: Runs per chunk when not given: about 2 s of work per task for 5-s paper runs,
#: small next to it the per-task cost of Dask and Zarr, and 50 x 5001 ticks of
#: every variable (~140 MB) on a worker at the 1-kHz summary rate.
DEFAULT_CHUNK_SIZE = 50
#: Chunks in flight per worker thread (one running, one queued).
IN_FLIGHT_PER_THREAD = 2
#: Seconds to wait for a scheduler given by address.
CONNECT_TIMEOUT_S = 20


class ChunksFailedError(SweepError):
    """Some chunks kept failing and are not stored (the others are); running the
    same sweep again retries them."""


def default_workers() -> int:
    """Worker processes of the local cluster: one per usable core."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


# --------------------------------------------------------------------------- worker side
def _peak_rss_mib() -> float:
    try:
        import resource

        kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return kib / 1024.0 if sys.platform != "darwin" else kib / 2**20
    except (ImportError, OSError):
        return math.nan


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"


def _one_line(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}"


def run_chunk(payload: dict) -> dict:
    """Run one chunk (on a worker) and return its metrics, traces and bookkeeping.

    ``payload``: ``index``, ``lo``, ``runs`` (per run: keyword arguments of
    :func:`nmsim.simulate_batch`'s runs, and model changes: pairs of keys into
    the parsed model file and value), ``model_source`` and ``model_origin``
    (the model file's text), ``common`` (``duration``, ``control_rate``),
    ``summary_every``, ``trace_every``, ``variables``, ``max_windows`` and
    ``nmsim_version`` (the client's; a worker with another version refuses)."""
    import numba

    from nmsim import __version__
    from nmsim.models.loader import model_from_dict, model_from_text
    from nmsim.simulation.batch import simulate_batch
    from nmsim.sweep.metrics import METRIC_INPUTS, failed_metrics, run_metrics
    from nmsim.sweep.paths import apply_model_changes

    t0, c0 = time.perf_counter(), time.process_time()
    if payload["nmsim_version"] != __version__:
        raise SweepError(f"worker {_worker_name()} runs nmsim {__version__}, the client {payload['nmsim_version']}: "
                         f"install the same version on every worker")
    numba.set_num_threads(1)
    origin = payload["model_origin"]
    base = model_from_text(payload["model_source"], origin=origin)
    base_dict = None
    models, runs, status = {}, [], {}
    for k, (opts, changes) in enumerate(payload["runs"]):
        run = dict(opts)
        if changes:
            key = json.dumps(changes, default=str)
            if key not in models:
                if base_dict is None:
                    base_dict = tomllib.loads(payload["model_source"])
                try:
                    models[key] = model_from_dict(apply_model_changes(base_dict, [(tuple(a), v) for a, v in changes]),
                                                  origin=f"{origin} (swept)")
                except Exception as exc:  # noqa: BLE001 - stored as the run's status
                    models[key] = exc
            m = models[key]
            if isinstance(m, Exception):
                status[k] = f"failed: model: {_one_line(m)}"
                continue
            run["model"] = m
        runs.append((k, run))

    n = len(payload["runs"])
    out = failed_metrics(n, base.n_joints, base.n_muscles, payload["max_windows"],
                         [status.get(k, "failed: not run") for k in range(n)])
    traces = {}
    every = payload["trace_every"] // payload["summary_every"]
    common = dict(payload["common"])

    keep = sorted(set(METRIC_INPUTS) | set(payload["variables"] or ()))   # what the metrics and traces read

    def batch(items):
        return simulate_batch([r for _, r in items], model=base, save_every=payload["summary_every"], workers=1,
                              variables=keep, **common)

    def store(items, ds):
        pos = np.array([k for k, _ in items])
        fo = np.stack([np.asarray(r["model"].fo if "model" in r else base.fo, dtype=float) for _, r in items])
        met = run_metrics(ds, fo, max_windows=payload["max_windows"])
        for name, arr in met.items():
            out[name][pos] = arr
        if payload["variables"]:
            dec = ds.isel(time=slice(None, None, every))
            for name in payload["variables"]:
                var = dec[name]
                if name not in traces:
                    shape = (n,) + var.shape[1:]
                    kind = np.int64 if var.dtype.kind in "iu" else np.float64
                    traces[name] = np.full(shape, -1 if kind is np.int64 else np.nan, dtype=kind)
                traces[name][pos] = var.values

    if runs:
        try:
            store(runs, batch(runs))
        except Exception:  # noqa: BLE001 - one run's problem must not sink its chunk: run them one by one
            for item in runs:
                try:
                    store([item], batch([item]))
                except Exception as exc:  # noqa: BLE001
                    out["run_status"][item[0]] = f"failed: {_one_line(exc)}"
    return {"index": payload["index"], "lo": payload["lo"], "metrics": out, "traces": traces,
            "worker": _worker_name(), "wall_time": time.perf_counter() - t0, "cpu_time": time.process_time() - c0,
            "peak_rss_mib": _peak_rss_mib()}


# --------------------------------------------------------------------------- client side
def _payloads(spec, chunk_size, indices):
    from nmsim import __version__

    common = {k: v for k, v in spec.common.items()}
    for i in indices:
        lo, hi = i * chunk_size, min(spec.n_runs, (i + 1) * chunk_size)
        runs = [spec.run_options(r) for r in range(lo, hi)]
        yield {"index": i, "lo": lo, "hi": hi, "runs": runs, "model_source": spec.model.source,
               "model_origin": str(getattr(spec.model, "path", "") or spec.model_ref), "common": common,
               "summary_every": spec.output.summary_every,
               "trace_every": spec.output.trace_every,
               "variables": list(spec.output.variables) if spec.output.keep == "traces" else [],
               "max_windows": spec.output.max_windows, "nmsim_version": __version__}


def _connect(scheduler, workers):
    """``(client, cluster or None, description, own)``: our client and, for the
    local default, the cluster we started."""
    import distributed

    if isinstance(scheduler, distributed.Client):
        if workers is not None:
            raise SweepError("workers applies to the local cluster only, not to a given client")
        return scheduler, None, f"client {scheduler.scheduler.address}", False
    if scheduler is not None:
        if workers is not None:
            raise SweepError("workers applies to the local cluster only; a scheduler's cluster has its own",
                             cli_message="--workers applies to the local cluster only; with --scheduler the "
                                         "cluster's workers are used")
        if not isinstance(scheduler, str) or not scheduler.strip():
            raise SweepError(f"scheduler must be an address such as 'tcp://HOST:PORT', got {scheduler!r}")
        try:
            client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise SweepError(f"cannot reach the Dask scheduler at {scheduler}: {' '.join(str(exc).split())}") \
                from None
        return client, None, f"scheduler {scheduler}", True
    n = default_workers() if workers is None else workers
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise SweepError(f"workers must be an integer >= 1, got {workers!r}",
                         cli_message=f"--workers must be an integer >= 1, got {workers!r}")
    # Ctrl-C in a terminal reaches the whole process group, our worker processes
    # too, which would each print a traceback: they are started with SIGINT
    # ignored (an ignored signal stays ignored across exec), and a worker that
    # is restarted later ignores it from its plugin's setup on. The client
    # alone handles Ctrl-C, and closes the cluster.
    main = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           dashboard_address=":0", silence_logs=logging.ERROR)
    finally:
        if old is not None:
            signal.signal(signal.SIGINT, old)
    client = distributed.Client(cluster, set_as_default=False)
    from nmsim.sweep._worker_plugins import IgnoreSigint

    client.register_plugin(IgnoreSigint(), name="nmsim-ignore-sigint")
    return client, cluster, f"local cluster of {n} worker process{'es' if n > 1 else ''}", True


def _n_threads(client) -> int:
    try:
        return max(1, sum(client.nthreads().values()))
    except Exception:  # noqa: BLE001
        return 1


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def run_sweep(spec, out, *, scheduler=None, workers=None, chunk_size=None, force=False, progress=True,
              callback=None):
    """Run a sweep (see :func:`nmsim.sweep.sweep` for the parameters) and return
    its store opened with :func:`xarray.open_zarr`.

    Raises :class:`~nmsim.sweep.spec.SpecError` for a bad spec (before anything
    starts), :class:`SweepError` when the store holds another sweep, the
    scheduler cannot be reached or some chunks failed (the others are stored;
    running again retries those), and ``KeyboardInterrupt`` after cleaning up
    (the chunks already stored are kept for the next run)."""
    from nmsim.sweep import store
    from nmsim.sweep.spec import load_spec

    spec = load_spec(spec)
    if not isinstance(force, bool):
        raise TypeError(f"force must be True or False, got {force!r}")
    if not isinstance(progress, bool):
        raise TypeError(f"progress must be True or False, got {progress!r}")
    if callback is not None and not callable(callback):
        raise TypeError(f"callback must be callable as callback(done, total), got {callback!r}")
    if chunk_size is not None and (isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer))
                                   or chunk_size < 1):
        raise SweepError(f"chunk_size must be an integer >= 1, got {chunk_size!r}",
                         cli_message=f"--chunk-size must be an integer >= 1, got {chunk_size!r}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, (int, np.integer))
                                or workers < 1):
        raise SweepError(f"workers must be an integer >= 1, got {workers!r}",
                         cli_message=f"--workers must be an integer >= 1, got {workers!r}")
    out = Path(out)
    state = store.prepare(out, spec, chunk_size, force=force, default_chunk_size=DEFAULT_CHUNK_SIZE)
    cs, n_chunks = state.chunk_size, state.n_chunks
    todo = [i for i in range(n_chunks) if not state.done[i]]
    session = {"started": _now(), "host": socket.gethostname(), "resumed": state.resumed,
               "chunks_before": int(state.done.sum()), "chunks_to_run": len(todo)}
    if not todo:
        session.update({"finished": _now(), "chunks_stored": 0, "outcome": "nothing to do"})
        store.record_session(out, session)
        return store.open_store(out)

    t_start, c_start = time.perf_counter(), time.process_time()
    client, cluster, where, own = _connect(scheduler, workers)
    session["cluster"] = where
    t_compute = time.perf_counter()   # runs per second from here: the cluster is up
    done_now, runs_now, failures = 0, 0, []
    bar = None
    futures = {}
    outcome = "interrupted"
    try:
        import distributed

        session["workers"] = len(client.scheduler_info().get("workers", {}))
        window = max(4, IN_FLIGHT_PER_THREAD * _n_threads(client))
        pending = deque(todo)   # payloads are built as chunks are submitted: the client's memory stays bounded
        nonce = uuid.uuid4().hex[:8]

        def submit():
            p = next(_payloads(spec, cs, [pending.popleft()]))
            f = client.submit(run_chunk, p, key=f"nmsim-sweep-{nonce}-chunk-{p['index']}", pure=False, retries=1)
            futures[f.key] = (f, p["index"], p["lo"], p["hi"])
            return f

        first = [submit() for _ in range(min(window, len(pending)))]
        queue = distributed.as_completed(first, loop=client.loop)
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=n_chunks, initial=n_chunks - len(todo), unit="chunk", desc=f"sweep {out.name}",
                       file=sys.stderr, dynamic_ncols=True, smoothing=0.1)
        for fut in queue:
            f, index, lo, hi = futures.pop(fut.key)
            try:
                res = fut.result()
            except Exception as exc:  # noqa: BLE001 - a chunk that kept failing: keep going, report at the end
                failures.append((index, _one_line(exc)))
                res = None
            if res is not None:
                data = dict(res["metrics"])
                data.update(res["traces"])
                store.write_chunk(out, index, lo, hi, data, wall_time=res["wall_time"], cpu_time=res["cpu_time"],
                                  worker=res["worker"], peak_rss_mib=res["peak_rss_mib"])
                done_now += 1
                runs_now += hi - lo
            fut.release()
            if pending:
                queue.add(submit())
            if bar is not None:
                bar.update(1)
                rate = runs_now / max(time.perf_counter() - t_compute, 1e-9)
                bar.set_postfix_str(f"{rate:.1f} runs/s", refresh=False)
            if callback is not None:
                callback(n_chunks - len(todo) + done_now, n_chunks)
        outcome = "finished" if not failures else f"{len(failures)} chunks failed"
    finally:
        if bar is not None:
            bar.close()
        for f, *_ in futures.values():
            f.cancel()
        if own:
            try:
                client.close(timeout=10)
            except Exception:  # noqa: BLE001 - closing on the way out
                pass
        if cluster is not None:
            try:
                cluster.close(timeout=10)
            except Exception:  # noqa: BLE001
                pass
        wall = time.perf_counter() - t_start
        session.update({"finished": _now(), "wall_time_s": round(wall, 3),
                        "client_cpu_time_s": round(time.process_time() - c_start, 3), "chunks_stored": done_now,
                        "runs_stored": runs_now, "outcome": outcome,
                        "runs_per_s": round(runs_now / wall, 3) if wall > 0 else None})
        store.record_session(out, session)
    if failures:
        index, msg = failures[0]
        raise ChunksFailedError(f"{len(failures)} of {len(todo)} chunks failed and are not stored (chunk {index}: "
                                f"{msg}); the other chunks are; run the same sweep again to retry them")
    return store.open_store(out)
