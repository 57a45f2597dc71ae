"""How the closed loop's cost grows with joints and muscles: synthetic planar
chains of 2, 3, 6 and 12 joints (format-2 models built here), each joint with
a flexor/extensor pair and each pair of neighbouring joints with a
bi-articular pair (4n - 2 muscles), polynomial paths, a minimum-jerk reach.

    python benchmarks/scaling.py [--repeats 5] [--criterion 27]

Prints one table (min and median of the repeats, kernel time of a 5-s run,
after a warm-up run) and the per-part costs per call.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import nmsim
from nmsim.control.trajectory import ReachingTrajectory
from nmsim.models.loader import model_from_dict
from nmsim.simulation import runner
from nmsim.simulation.data import allocate_outputs, pack_model, pack_settings
from nmsim.simulation.initial import initial_state
from nmsim.codes import N_TALLY
from nmsim.simulation.kernel import closed_loop_kernel
from nmsim.simulation.settings import make_settings


def chain_model(n):
    """A hanging planar chain of ``n`` links: 0.6 m and 3 kg in all, like the paper's arm."""
    segs, joints, muscles = [], [], []
    for k in range(n):
        segs.append({"name": f"s{k}", "mass": 3.0 / n, "com": [0.0, -0.3 / n, 0.0],
                     "inertia": [0.024 / n**3, 0.004 / n**3, 0.024 / n**3, 0.0, 0.0, 0.0]})
        joints.append({"name": f"j{k}", "parent": "ground" if k == 0 else f"s{k - 1}", "child": f"s{k}",
                       "origin": [0.0, 0.0 if k == 0 else -0.6 / n, 0.0], "orientation": [0.0, 0.0, 0.0],
                       "axis": [0.0, 0.0, 1.0], "q_rest": 0.3, "range": [-1.5, 2.0]})

    def muscle(name, coords, sign, r):
        # lmt = c0 - sign * sum(r q) + 0.004 sum q^2: posture-dependent moment arms
        rows, coefs = [[0] * len(coords)], [0.13 + sign * r * 0.3 * len(coords) - 0.004 * 0.09 * len(coords)]
        for j in range(len(coords)):
            e1 = [0] * len(coords)
            e1[j] = 1
            e2 = [0] * len(coords)
            e2[j] = 2
            rows += [e1, e2]
            coefs += [-sign * r, 0.004]
        return {"name": name, "family": "rengifo2010", "fo": 1500.0, "lo": 0.11, "ls": 0.02, "Kt": 37.5,
                "tau_a": 0.04, "tau_d": 0.07,
                "path": {"type": "polynomial", "coordinates": coords, "exponents": rows, "coefficients": coefs}}

    for k in range(n):
        muscles += [muscle(f"f{k}", [f"j{k}"], 1.0, 0.025), muscle(f"e{k}", [f"j{k}"], -1.0, 0.025)]
    for k in range(n - 1):
        muscles += [muscle(f"bf{k}", [f"j{k}", f"j{k + 1}"], 1.0, 0.02),
                    muscle(f"be{k}", [f"j{k}", f"j{k + 1}"], -1.0, 0.02)]
    d = {"format": 2, "name": f"chain{n}", "gravity": [0.0, -9.81, 0.0], "segments": segs, "joints": joints,
         "muscles": muscles}
    return model_from_dict(d, origin=f"synthetic chain of {n}")


def time_kernel(model, settings, repeats):
    q0, a0, L0, _, _ = initial_state(model, settings)
    pk, ps = pack_model(model), pack_settings(settings)
    times, qdes, qddes, qdddes = runner.trajectory_samples(settings)
    out = allocate_outputs(1, runner.n_saved_max(settings), model.n_joints, model.n_muscles)
    crits = runner.criterion_list([settings.criterion])
    tally = np.zeros(N_TALLY, dtype=np.int64)
    closed_loop_kernel(pk, ps, crits, 0, qdes, qddes, qdddes, q0, a0, L0, out, tally)
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        n_saved, flags, tick = closed_loop_kernel(pk, ps, crits, 0, qdes, qddes, qdddes, q0, a0, L0, out,
                                                  tally)
        ts.append(time.perf_counter() - t)
    status = "completed" if tick < 0 else f"stopped at tick {tick}"
    qp = out.qp_status[0, :n_saved]
    return min(ts), float(np.median(ts)), status, int(np.sum(qp == 1))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--criterion", default="27")
    args = ap.parse_args(argv)
    rows = []
    for name in ("rengifo2010", "arm3"):
        m = nmsim.load_model(name)
        from nmsim.control.trajectory import default_trajectory

        s = make_settings(m.n_joints, criterion=args.criterion, duration=5.0, trajectory=default_trajectory(m))
        rows.append((name, m.n_joints, m.n_muscles) + time_kernel(m, s, args.repeats))
    for n in (2, 3, 6, 12):
        m = chain_model(n)
        tr = ReachingTrajectory(tuple([0.3] * n), tuple([0.5] * n), move_time=1.5, hold_time=1.0)
        s = make_settings(n, criterion=args.criterion, duration=5.0, trajectory=tr)
        rows.append((m.name, n, m.n_muscles) + time_kernel(m, s, args.repeats))
    print(f"criterion {args.criterion}, 5-s run, 1 kHz control, 5 substeps; kernel time (ms)")
    print(f"| model | joints | muscles | min | median | per tick (us) | status | fallback ticks |")
    print("|---|---|---|---|---|---|---|---|")
    for name, nj, nm, tmin, tmed, status, fb in rows:
        print(f"| {name} | {nj} | {nm} | {tmin * 1e3:.1f} | {tmed * 1e3:.1f} | {tmin / 5001 * 1e6:.1f} | "
              f"{status} | {fb} |")


if __name__ == "__main__":
    main()
