"""Timing of the generic tree dynamics (nmsim.skeleton.tree) against the revolute chain
(nmsim.skeleton.chain) on the same random 3-D serial chains of 2, 6 and 12 revolute joints.

Each kernel runs in a numba loop of N calls on pre-generated random states, after a
warm-up: forward dynamics (chain: CRBA + Cholesky; tree: the same, and the ABA), rnea and
crba. Times are the CPU time of the calling thread (``time.thread_time``, blind to the
time other processes take the core from it), per call, min and median over the repeats;
the chain's and the tree's repeats alternate, so that a change in load hits both.

Run:  python benchmarks/tree_bench.py [N] [REPEATS]
"""

from __future__ import annotations

import sys
import time

import numpy as np
from numba import njit

from nmsim.skeleton import chain as ch
from nmsim.skeleton import joints as jt
from nmsim.skeleton import tree as tr


def _loops(fd, rnea, crba):
    @njit
    def loop_fd(model, Q, QD, TAU, out, work):
        status = 0
        for k in range(Q.shape[0]):
            status |= fd(model, Q[k], QD[k], TAU[k], out, work)
        return status

    @njit
    def loop_rnea(model, Q, QD, TAU, out, work):
        status = 0
        for k in range(Q.shape[0]):
            status |= rnea(model, Q[k], QD[k], TAU[k], out, work)
        return status

    @njit
    def loop_crba(model, Q, QD, TAU, M, work):
        status = 0
        for k in range(Q.shape[0]):
            status |= crba(model, Q[k], M, work)
        return status

    return loop_fd, loop_rnea, loop_crba


CHAIN_LOOPS = _loops(ch.forward_dynamics, ch.rnea, ch.crba)
TREE_LOOPS = _loops(tr.forward_dynamics, tr.rnea, tr.crba)
TREE_ABA = _loops(tr.aba, tr.rnea, tr.crba)[0]


def random_serial(n, seed=0):
    """build_chain keywords of a random 3-D serial chain of n revolute joints."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    inertia = np.empty((n, 6))
    for i in range(n):
        s = rng.uniform(0.01, 0.1, 3)
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        I = Q @ np.diag([s[1] + s[2], s[0] + s[2], s[0] + s[1]]) @ Q.T
        inertia[i] = I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]
    return dict(parent=np.arange(n) - 1, origin=rng.normal(0, 0.3, (n, 3)),
                orientation=rng.uniform(-np.pi, np.pi, (n, 3)), axis=axis, mass=rng.uniform(0.5, 5.0, n),
                com=rng.normal(0, 0.2, (n, 3)), inertia=inertia, gravity=[0.0, -9.81, 0.0])


def both(n, seed=0):
    """The same serial chain as a Chain and as a Tree of revolute joints."""
    kw = random_serial(n, seed)
    chain = ch.build_chain(**kw)
    axis = kw.pop("axis")
    tree = tr.build_tree([jt.revolute(a) for a in axis], **kw)
    return chain, tree


def _once(fn, model, work, Q, QD, TAU, out):
    t0 = time.thread_time()
    status = fn(model, Q, QD, TAU, out, work)
    assert status == 0, status
    return (time.thread_time() - t0) / Q.shape[0] * 1e6


def time_pair(a, b, repeats, Q, QD, TAU, out):
    """(min, median) per call in us of two (loop, model, workspace) runs, interleaved so
    that a change in the machine's load hits both alike."""
    for fn, model, work in (a, b):
        fn(model, Q[:10], QD[:10], TAU[:10], out, work)        # compile
        fn(model, Q, QD, TAU, out, work)                       # warm up
    times = [[], []]
    for _ in range(repeats):
        for k, (fn, model, work) in enumerate((a, b)):
            times[k].append(_once(fn, model, work, Q, QD, TAU, out))
    return [(min(t), float(np.median(t))) for t in times]


def main(N=300_000, repeats=7):
    rng = np.random.default_rng(1)
    print(f"{N} calls per timing, {repeats} repeats interleaved; us per call, min / median")
    head = ("joints", "kernel", "chain.py", "tree.py", "tree / chain")
    print(f"{head[0]:<8}{head[1]:<22}{head[2]:>18}{head[3]:>18}{head[4]:>14}")
    for n in (2, 6, 12):
        chain, tree = both(n, seed=n)
        Q = rng.uniform(-np.pi, np.pi, (N, n))
        QD = rng.uniform(-5.0, 5.0, (N, n))
        TAU = rng.uniform(-20.0, 20.0, (N, n))
        wc, wt = ch.make_workspace(chain), tr.make_workspace(tree)
        rows = [("forward (Cholesky)", CHAIN_LOOPS[0], TREE_LOOPS[0], np.empty(n)),
                ("forward (tree: ABA)", CHAIN_LOOPS[0], TREE_ABA, np.empty(n)),
                ("rnea", CHAIN_LOOPS[1], TREE_LOOPS[1], np.empty(n)),
                ("crba", CHAIN_LOOPS[2], TREE_LOOPS[2], np.empty((n, n)))]
        for name, f_chain, f_tree, out in rows:
            c, t = time_pair((f_chain, chain, wc), (f_tree, tree, wt), repeats, Q, QD, TAU, out)
            print(f"{n:<8}{name:<22}{c[0]:>9.3f} /{c[1]:>6.3f}{t[0]:>9.3f} /{t[1]:>6.3f}{t[0] / c[0]:>14.2f}",
                  flush=True)


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
