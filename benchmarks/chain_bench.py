"""Timing of the compiled revolute-tree dynamics (nmsim.skeleton.chain).

Each kernel (forward_dynamics, rnea, crba) runs in a numba loop of N calls on
pre-generated random states, after a warm-up, for the paper's planar arm and
random 3-D serial chains of 2, 3, 6 and 12 joints (offsets, orientations,
oblique axes, full inertias). "fd, chained" is forward_dynamics with each
call's input depending on the previous call's output, as in the closed-loop
integrator (latency rather than throughput). Times are the CPU time of the calling
thread (``time.thread_time``, blind to the time other processes take the
core from it), per call, min and median over the repeats.

Run:  python benchmarks/chain_bench.py [N] [REPEATS]
"""

from __future__ import annotations

import sys
import time

import numpy as np
from numba import njit

from nmsim.skeleton.chain import (build_chain, crba, forward_dynamics, make_workspace,
                                  planar_chain_arrays, rnea)


@njit
def loop_fd(chain, Q, QD, TAU, out, work):
    status = 0
    for k in range(Q.shape[0]):
        status |= forward_dynamics(chain, Q[k], QD[k], TAU[k], out, work)
    return status


@njit
def loop_rnea(chain, Q, QD, TAU, out, work):
    status = 0
    for k in range(Q.shape[0]):
        status |= rnea(chain, Q[k], QD[k], TAU[k], out, work)
    return status


@njit
def loop_crba(chain, Q, QD, TAU, M, work):
    status = 0
    for k in range(Q.shape[0]):
        status |= crba(chain, Q[k], M, work)
    return status


@njit
def loop_chained(chain, Q, QD, TAU, qdd, work):
    """Each call's q depends on the previous call's qdd, so calls cannot overlap."""
    q = Q[0].copy()
    qdd[:] = 0.0
    status = 0
    for k in range(Q.shape[0]):
        for i in range(q.shape[0]):
            q[i] = Q[k, i] + 1e-30 * qdd[i]
        status |= forward_dynamics(chain, q, QD[k], TAU[k], qdd, work)
    return status


def random_serial(n, seed=0):
    """A random 3-D serial chain of n joints."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    inertia = np.empty((n, 6))
    for i in range(n):
        s = rng.uniform(0.01, 0.1, 3)
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        I = Q @ np.diag([s[1] + s[2], s[0] + s[2], s[0] + s[1]]) @ Q.T
        inertia[i] = I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]
    return build_chain(parent=np.arange(n) - 1, origin=rng.normal(0, 0.3, (n, 3)),
                       orientation=rng.uniform(-np.pi, np.pi, (n, 3)), axis=axis,
                       mass=rng.uniform(0.5, 5.0, n), com=rng.normal(0, 0.2, (n, 3)),
                       inertia=inertia, gravity=[0.0, -9.81, 0.0])


def time_loop(fn, chain, Q, QD, TAU, out, repeats):
    """(min, median) of the thread CPU time per call, in us."""
    work = make_workspace(chain)
    fn(chain, Q[:10], QD[:10], TAU[:10], out, work)            # compile
    fn(chain, Q, QD, TAU, out, work)                           # warm up
    times = []
    for _ in range(repeats):
        t0 = time.thread_time()
        status = fn(chain, Q, QD, TAU, out, work)
        times.append((time.thread_time() - t0) / Q.shape[0] * 1e6)
        assert status == 0, status
    return min(times), float(np.median(times))


def main(N=1_000_000, repeats=7):
    rng = np.random.default_rng(1)
    chains = [("2 (paper arm, planar)", build_chain(**planar_chain_arrays(
        [1.8, 1.6], [0.32, 0.3], [0.16, 0.16], [0.015, 0.013], 9.81, "hanging")))]
    chains += [(f"{n} (3-D serial)", random_serial(n, seed=n)) for n in (2, 3, 6, 12)]
    columns = (("forward_dynamics", loop_fd), ("rnea", loop_rnea), ("crba", loop_crba),
               ("fd, chained", loop_chained))
    print(f"{N} calls per timing, {repeats} repeats; us per call, min / median")
    print(f"{'joints':<24}" + "".join(f"{name:>20}" for name, _ in columns))
    for label, chain in chains:
        n = chain.parent.shape[0]
        Q = rng.uniform(-np.pi, np.pi, (N, n))
        QD = rng.uniform(-5.0, 5.0, (N, n))
        TAU = rng.uniform(-20.0, 20.0, (N, n))
        cells = []
        for name, fn in columns:
            out = np.empty((n, n)) if name == "crba" else np.empty(n)
            mn, md = time_loop(fn, chain, Q, QD, TAU, out, repeats)
            cells.append(f"{mn:>11.3f} /{md:>7.3f}")
        print(f"{label:<24}" + "".join(cells), flush=True)


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
