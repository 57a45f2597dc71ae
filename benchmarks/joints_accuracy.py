"""Accuracy of nmsim.skeleton.tree against its oracles, the numbers of docs/joints.md.

Reuses tests/test_joints.py's model builders and comparisons (the tests assert the
bounds; this prints the worst relative errors measured): pinocchio per joint type and on
random mixed trees, chain.py on revolute trees, OpenSim 4.6 live on a built model with
every joint type and on model files of the shared folder (NMSIM_OPENSIM_MODELS).

Run:  python benchmarks/joints_accuracy.py [N_TREES]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import test_joints as T  # noqa: E402  (the tests' helpers)

from nmsim.skeleton import chain as ch  # noqa: E402
from nmsim.skeleton import tree as tr  # noqa: E402


def pinocchio(n_trees):
    print("pinocchio 4 (M, rnea, bias; forward dynamics: backward error, Cholesky and ABA)")
    for name in T.JOINT_TYPES[1:]:
        rng = np.random.default_rng(sum(map(ord, name)))
        w = np.max([T.check_against_pinocchio(T.random_model(rng, 6, types=(name,)), int(rng.integers(2**31)))
                    for _ in range(5)], axis=0)
        print(f"  {name:<18} M {w[0]:.1e}  tau {w[1]:.1e}  bias {w[2]:.1e}  qdd {w[3]:.1e}")
    rng = np.random.default_rng(2024)
    w = np.max([T.check_against_pinocchio(T.random_model(rng, int(rng.integers(1, 13)),
                                                         branching=bool(rng.integers(2))), int(rng.integers(2**31)))
                for _ in range(n_trees)], axis=0)
    print(f"  {n_trees} mixed trees     M {w[0]:.1e}  tau {w[1]:.1e}  bias {w[2]:.1e}  qdd {w[3]:.1e}")


def chain():
    worst = [0.0, 0.0, 0.0]
    for nb, branching in ((2, False), (6, False), (6, True), (12, True)):
        rng = np.random.default_rng(nb)
        kw = T.random_model(rng, nb, types=("revolute",), branching=branching, child_offsets=False)
        c = ch.build_chain(parent=kw["parent"], origin=kw["origin"], orientation=kw["orientation"],
                           axis=np.array([j.jpar[:3] for j in kw["joints"]]), mass=kw["mass"], com=kw["com"],
                           inertia=kw["inertia"], gravity=kw["gravity"])
        t = tr.build_tree(**kw)
        for _ in range(20):
            q, qd, qdd, tau = rng.uniform(-np.pi, np.pi, nb), *T.random_state(rng, t)[1:]
            worst = np.maximum(worst, [T.rel_err(tr.mass_matrix(t, q), ch.mass_matrix(c, q)),
                                       T.rel_err(tr.inverse_dynamics(t, q, qd, qdd),
                                                 ch.inverse_dynamics(c, q, qd, qdd)),
                                       T.rel_err(tr.forward_dynamics_py(t, q, qd, tau),
                                                 ch.forward_dynamics_py(c, q, qd, tau))])
    print(f"chain.py (revolute trees of 2-12)  M {worst[0]:.1e}  tau {worst[1]:.1e}  qdd {worst[2]:.1e}")


def opensim():
    import opensim as osim

    print("OpenSim 4.6 (calcM, InverseDynamicsSolver)")
    rng = np.random.default_rng(18)
    oracle = T.OpenSimOracle(T.built_opensim_model(rng))
    nv = len(oracle.names)
    w = T.check_against_opensim(oracle, rng, 20, (np.full(nv, -1.2), np.full(nv, 1.2)))
    print(f"  built model, every joint type ({nv} coordinates)  M {w[0]:.1e}  tau {w[1]:.1e}")
    for path in ("Gait10dof18musc/gait10dof18musc.osim", "Leg6Dof9Musc/leg6dof9musc.osim",
                 "Rajagopal/Rajagopal2016.osim"):
        if not (T.MODELS / path).is_file():
            print(f"  {path}: not on this machine")
            continue
        model = osim.Model(str(T.MODELS / path))
        oracle = T.OpenSimOracle(model)
        cs = model.getCoordinateSet()
        lo = np.array([cs.get(n).getRangeMin() for n in oracle.names])
        hi = np.array([cs.get(n).getRangeMax() for n in oracle.names])
        frozen = T._walker_knee_speeds(oracle)
        w = T.check_against_opensim(oracle, np.random.default_rng(10), 20, (lo, hi), frozen)
        line = f"  {Path(path).name} ({len(oracle.names)} coordinates)  M {w[0]:.1e}  tau {w[1]:.1e}"
        if frozen:                                     # the walker knees' speeds too: Simbody's Hdot
            tree, r, gap = tr.build_tree(**oracle.kw), np.random.default_rng(11), 0.0
            for _ in range(20):
                q = r.uniform(lo, hi)
                qd, qdd = r.uniform(-2.0, 2.0, q.size), r.uniform(-10.0, 10.0, q.size)
                gap = max(gap, T.rel_err(tr.inverse_dynamics(tree, q, qd, qdd), oracle.inverse_dynamics(q, qd, qdd)))
            line += f" (walker knee speeds 0; with them tau differs by up to {gap:.1e})"
        print(line)


if __name__ == "__main__":
    pinocchio(int(sys.argv[1]) if len(sys.argv) > 1 else 100)
    chain()
    opensim()
