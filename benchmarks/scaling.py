"""How the closed loop's cost grows with joints and muscles.

    python benchmarks/scaling.py [--repeats 5] [--criterion 27]
    python benchmarks/scaling.py --library [--models DIR] [--only SUBSTRING] [--repeats 3]

Without ``--library``: synthetic planar chains of 2, 3, 6 and 12 joints (format-2 models
built here), each joint with a flexor/extensor pair and each pair of neighbouring joints
with a bi-articular pair (4n - 2 muscles), polynomial paths, a minimum-jerk reach; one table
(min and median of the repeats, kernel time of a 5-s run, after a warm-up run).

With ``--library`` (issue 18): OpenSim's model files of benchmarks/import_library.py, each
imported with ``nmsim model import-osim``'s defaults, then per model (whole calls, min and
median of the repeats after a warm-up call, ms per simulated second):

- **forward**: ``nmsim.forward`` from the default pose at rest, every excitation 0.05, 0.2 s
  at dt = 1e-4 s (floating bases fall freely);
- **closed loop**: ``nmsim.simulate`` at track's settings (criterion activation-squared,
  kp 5000, kd 141, kf 400, reachable force bounds, 2 substeps, 1 kHz), 1 s: a 0.5-s
  minimum-jerk move of every rotational coordinate that a muscle crosses by 0.1 rad (towards
  the middle of its range) from the default pose, then a 0.5-s hold; every coordinate has a
  coordinate actuator, 1 N m (or N) where muscles cross it and 1000 where none does (a
  pelvis: what holds the body up), so that every run has a feasible QP.

Needs opensim (the import). Prints one markdown table.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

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


def library_case(m):
    """The closed-loop case of ``--library`` for model ``m``: ``(model with the actuators,
    trajectory)`` (module docstring)."""
    from nmsim.skeleton.forces import Actuator

    q0 = np.asarray(m.q_rest, dtype=float)
    R = m.moment_arms(q0)
    crossed = np.any(np.abs(R) > 1e-9, axis=1)
    acts = [Actuator(f"reserve_{c}", c, optimal_force=1.0 if crossed[j] else 1000.0, type="coordinate")
            for j, c in enumerate(m.coordinate_names)]
    lo, hi = np.asarray(m.q_range, dtype=float).T
    turn = crossed & (np.asarray(m.coordinate_units) == "rad")
    q1 = q0 + np.where(turn, np.where(q0 < 0.5 * (lo + hi), 0.1, -0.1), 0.0)
    return m.replace(actuators=acts), ReachingTrajectory(tuple(q0), tuple(q1), move_time=0.5, hold_time=0.5)


def library_rows(models: Path, only, repeats):
    """Yield one markdown row per file of import_library.FILES (module docstring)."""
    from nmsim.analysis.track import TRACK_ENVELOPE, TRACK_GAINS, TRACK_INNER_LOOP, TRACK_SUBSTEPS
    from nmsim.io.osim_import import OsimImportError, import_osim

    try:
        from import_library import FILES
        from walking import _timed           # (result, min, median) of repeated calls after a warm-up
    except ImportError:
        from benchmarks.import_library import FILES
        from benchmarks.walking import _timed
    for rel in FILES:
        if only and only not in rel:
            continue
        if not (models / rel).is_file():
            yield f"| {rel} | not on this machine | | | | | | |"
            continue
        t0 = time.perf_counter()
        try:
            m = model_from_dict(import_osim(models / rel, log=lambda s: None))
        except OsimImportError as exc:
            yield f"| {rel} | refused: {str(exc)[:120]} | | | | | | |"
            continue
        t_imp = time.perf_counter() - t0
        T_fw = 0.2
        fw, f_lo, f_med = _timed(lambda: nmsim.forward(m, excitation=0.05, duration=T_fw), repeats)
        mc, tr = library_case(m)
        kw = dict(criterion="activation-squared", trajectory=tr, duration=1.0, envelope=TRACK_ENVELOPE,
                  inner_loop=TRACK_INNER_LOOP, substeps=TRACK_SUBSTEPS, **TRACK_GAINS)
        cl, c_lo, c_med = _timed(lambda: nmsim.simulate(mc, **kw), repeats)
        err = np.abs(cl.q.values - cl.q_des.values).max()
        yield (f"| {rel} | {t_imp:.1f} | {m.n_coordinates} | {m.n_muscles} | {f_lo / T_fw * 1e3:.0f} / "
               f"{f_med / T_fw * 1e3:.0f} ({fw.attrs['run_status']}) | {c_lo * 1e3:.0f} / {c_med * 1e3:.0f} | "
               f"{cl.attrs['run_status'][:40]}, fallback {cl.attrs['qp_fallback_steps']} | {err * 1e3:.2f} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=None, help="default 5 (3 with --library)")
    ap.add_argument("--criterion", default="27")
    ap.add_argument("--library", action="store_true", help="OpenSim's model library instead of the chains")
    ap.add_argument("--models", type=Path, default=Path(__file__).resolve().parents[2] / "shared/opensim/models")
    ap.add_argument("--only", default=None, help="with --library: only the files whose path contains this")
    args = ap.parse_args(argv)
    if args.library:
        import warnings

        warnings.simplefilter("ignore", UserWarning)
        print("OpenSim's model library: import, then ms per simulated second (min / median of "
              f"{args.repeats or 3} calls after a warm-up)")
        print("| file | import (s) | coordinates | muscles | forward | closed loop | closed-loop status "
              "| max tracking error (mrad or mm) |")
        print("|---|---|---|---|---|---|---|---|")
        for line in library_rows(args.models, args.only, args.repeats or 3):
            print(line, flush=True)
        return
    args.repeats = args.repeats or 5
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
