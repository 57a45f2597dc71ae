"""Memory bounds of a run, checked before anything is allocated.

A run keeps ``n_steps // save_every + 1`` ticks of every result variable, but
its desired trajectory (16) is sampled at *every* control step whatever
``save_every`` is, so ``duration = 1e6`` s needs ~100 GiB even with
``save_every = 1000``. :func:`check_output_size` estimates both parts and
refuses, with one line, a run above the limit: by default half of the memory
available now (``MemAvailable``, capped by a cgroup limit), or the
``NMSIM_MEMORY_LIMIT`` environment variable (bytes, or with a unit:
``"4GiB"``, ``"500M"``).

>>> estimate_run_bytes(5000, 2, 6)          # 5 s at 1 kHz, every variable kept: ~3.7 MB
3746386
>>> no_R = set(OUTPUT_SHAPES) - {"moment_arm"}   # constant paths: R is stored once, not per tick
>>> estimate_run_bytes(5000, 2, 6, keep=no_R)    # the paper's 5-s run
3266194
>>> check_output_size(10**7, 2, 6, limit_bytes=2**31, keep=no_R)   # 10,000 s at 1 kHz
Traceback (most recent call last):
...
nmsim.errors.OutputTooLargeError: the run would need about 6.08 GiB of memory (10,000,001 ticks kept, 10,000,000 control steps), above the limit of 2 GiB (limit_bytes); keep fewer ticks with save_every (e.g. save_every=6) or shorten duration
"""

from __future__ import annotations

import math
import os
import re

from nmsim.errors import OutputTooLargeError

__all__ = ["available_memory", "check_output_size", "estimate_run_bytes", "memory_limit", "output_bytes",
           "parse_size", "ENV_LIMIT", "OUTPUT_SHAPES", "OUTPUT_DTYPES"]

#: Environment variable overriding the default limit (half the available memory).
ENV_LIMIT = "NMSIM_MEMORY_LIMIT"
#: Every per-tick result variable and its shape per kept tick: "" scalar, "j" joints,
#: "m" muscles, "jm" both, "a" ideal actuators. The one table of the result variables: the kernel's
#: outputs (:mod:`nmsim.simulation.data`) are allocated from it and sized by it.
OUTPUT_SHAPES = {
    "time": "", "q": "j", "qdot": "j", "q_des": "j", "qdot_des": "j", "torque_des": "j", "torque": "j",
    "force_des": "m", "force": "m", "force_min": "m", "force_max": "m", "activation": "m",
    "excitation": "m", "fiber_length_norm": "m", "fiber_velocity_norm": "m", "lmt": "m",
    "moment_arm": "jm", "actuator_force": "a", "qp_status": "", "step_flags": "",
}
#: Their dtypes (float64 unless named).
OUTPUT_DTYPES = {"qp_status": "int8", "step_flags": "int32"}
#: Outputs always recorded (the time grid, and what marks a stop and its padding).
ALWAYS_RECORDED = ("time", "qp_status", "step_flags")
#: Bytes per control step of the sampled trajectory: the time grid (8) and
#: q_des, qdot_des, qddot_des per joint (3 x 8), times 2 for the temporaries of
#: their evaluation.
TRAJECTORY_FACTOR = 2


def output_bytes(n_runs, n_save, n_joints, n_muscles, keep=None, n_actuators=0) -> int:
    """Bytes of the outputs of ``n_runs`` runs of ``n_save`` kept ticks: every
    variable of :data:`OUTPUT_SHAPES`, or those of ``keep`` (and
    :data:`ALWAYS_RECORDED`), as :func:`nmsim.simulation.data.allocate_outputs`
    allocates them.

    >>> output_bytes(1, 1, 2, 6)        # one tick, 2 joints, 6 muscles: 79 float64, an int8 and an int32
    637
    """
    import numpy as np

    per = {"": 1, "j": n_joints, "m": n_muscles, "jm": n_joints * n_muscles, "a": n_actuators}
    return int(sum(int(n_runs) * int(n_save) * per[kind] * np.dtype(OUTPUT_DTYPES.get(name, "float64")).itemsize
                   for name, kind in OUTPUT_SHAPES.items()
                   if keep is None or name in keep or name in ALWAYS_RECORDED))


_UNITS = {"": 1, "b": 1, "k": 10**3, "kb": 10**3, "m": 10**6, "mb": 10**6, "g": 10**9, "gb": 10**9,
          "t": 10**12, "tb": 10**12, "kib": 2**10, "mib": 2**20, "gib": 2**30, "tib": 2**40}


def parse_size(text) -> int:
    """Bytes from ``"4GiB"``, ``"500M"``, ``"1e9"`` or a number.

    >>> parse_size("4GiB"), parse_size("500 MB"), parse_size(1e9)
    (4294967296, 500000000, 1000000000)
    """
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        value, unit = float(text), ""
    else:
        m = re.fullmatch(r"\s*([0-9.]+(?:[eE][+-]?[0-9]+)?)\s*([A-Za-z]*)\s*", str(text))
        if not m or m.group(2).lower() not in _UNITS:
            raise ValueError(f"a memory size must be a number of bytes, optionally with a unit "
                             f"(k, M, G, KiB, MiB, GiB), got {text!r}")
        value, unit = float(m.group(1)), m.group(2).lower()
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"a memory size must be > 0, got {text!r}")
    return int(value * _UNITS[unit])


def _read_int(path: str) -> int | None:
    try:
        with open(path) as fh:
            text = fh.read().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def available_memory() -> int | None:
    """Bytes of memory available now: ``MemAvailable`` of ``/proc/meminfo``
    (else the physical memory), capped by the cgroup limit minus its usage;
    ``None`` if unknown."""
    avail = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = None
    for limit_file, usage_file in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                                   ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                                    "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        limit = _read_int(limit_file)
        if limit is not None and limit < 2**60:
            left = max(limit - (_read_int(usage_file) or 0), 0)
            avail = left if avail is None else min(avail, left)
            break
    return avail


def memory_limit() -> tuple[int | None, str]:
    """The default limit and where it comes from: ``NMSIM_MEMORY_LIMIT``, else
    half of :func:`available_memory` (``None`` if that is unknown)."""
    env = os.environ.get(ENV_LIMIT)
    if env:
        try:
            return parse_size(env), ENV_LIMIT
        except ValueError as exc:
            raise OutputTooLargeError(f"{ENV_LIMIT}: {exc}") from None
    avail = available_memory()
    return (None if avail is None else avail // 2), "half the available memory"


def _parts(n_steps, n_joints, n_muscles, save_every, n_runs, n_trajectories, keep=None):
    """(bytes of the kept ticks, bytes of the sampled trajectories, bytes per kept tick)."""
    n_steps, save_every, n_runs = int(n_steps), int(save_every), int(n_runs)
    n_traj = n_runs if n_trajectories is None else int(n_trajectories)
    per_tick = output_bytes(1, 1, n_joints, n_muscles, keep)
    kept = n_runs * (n_steps // save_every + 2) * per_tick
    per_step = TRAJECTORY_FACTOR * (8 + 3 * 8 * n_joints)
    return kept, n_traj * (n_steps + 1) * per_step, per_tick


def estimate_run_bytes(n_steps: int, n_joints: int, n_muscles: int, *, save_every: int = 1,
                       n_runs: int = 1, n_trajectories: int | None = None, keep=None) -> int:
    """Bytes a run (or ``n_runs`` runs) of ``n_steps`` control steps needs: the
    kept ticks (``n_steps // save_every + 2`` rows, the last for an off-grid
    stop tick) of every result variable (:func:`output_bytes`; ``keep``: only
    those named), plus the trajectory sampled at every control step
    (``n_trajectories`` of them, default ``n_runs``)."""
    kept, trajectory, _ = _parts(n_steps, n_joints, n_muscles, save_every, n_runs, n_trajectories, keep)
    return kept + trajectory


def _gib(n: float) -> str:
    g = n / 2**30
    return f"{g:.3g} GiB" if g < 10 else f"{g:,.0f} GiB"


def check_output_size(n_steps: int, n_joints: int, n_muscles: int, *, save_every: int = 1,
                      n_runs: int = 1, n_trajectories: int | None = None,
                      limit_bytes: int | None = None, keep=None) -> int:
    """Refuse a run whose :func:`estimate_run_bytes` is above ``limit_bytes``
    (default :func:`memory_limit`) with :class:`~nmsim.errors.OutputTooLargeError`
    (a ``ValueError``), one line, suggesting ``save_every`` (CLI:
    ``--save-every``) when fewer kept ticks would fit and a shorter duration
    when the trajectory alone does not. Returns the estimate (bytes)."""
    kept, trajectory, per_tick = _parts(n_steps, n_joints, n_muscles, save_every, n_runs, n_trajectories, keep)
    need = kept + trajectory
    if limit_bytes is None:
        limit, source = memory_limit()
    else:
        limit, source = int(limit_bytes), "limit_bytes"
    if limit is None or need <= limit:
        return need
    runs = f"{n_runs:,} runs, " if n_runs != 1 else ""
    head = (f"the run would need about {_gib(need)} of memory ({runs}{n_steps // save_every + 1:,} "
            f"ticks kept, {n_steps:,} control steps), above the limit of {_gib(limit)} ({source})")
    cli_source = {"limit_bytes": "the limit given"}.get(source, source)
    cli_head = head.replace(f"({source})", f"({cli_source})")
    if trajectory > limit:
        tail = ("; shorten duration: its trajectory, sampled at every control step, alone needs "
                f"{_gib(trajectory)} whatever save_every is")
        raise OutputTooLargeError(head + tail, cli_message=cli_head + tail.replace("duration", "--duration", 1)
                                  .replace("save_every is", "--save-every is"))
    fits = max(int((limit - trajectory) / (per_tick * n_runs)) - 2, 1)
    every = max(save_every + 1, math.ceil(n_steps / fits))
    raise OutputTooLargeError(
        head + f"; keep fewer ticks with save_every (e.g. save_every={every}) or shorten duration",
        cli_message=cli_head + f"; keep fewer ticks with --save-every (e.g. --save-every {every}) "
                               "or shorten --duration")
