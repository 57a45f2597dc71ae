"""nmsim.io.path_fit on OpenSim's model library: one markdown row per model file and box.

For each file, every muscle's path is fitted (``fit_muscle_paths``: crossed
coordinates, sampling, fit) over the default box (``default_box``, DEFAULT_FRACTION of
each range unless ``--fraction``) and, with ``--motion MODEL=MOTION``, over the box of a
motion (``box_from_motion``, +-10 degrees). The errors are against OpenSim at the held-out
uniform random points of each group (never seen by the fit; glitch points, where OpenSim's
own length and moment arm disagree, are counted, not measured). Targets (the project's
path-fitting issue): lmt RMS <= 0.5 mm and moment-arm RMS <= 2 mm per muscle over the
default box, <= 0.1 mm and <= 1 mm over a motion's box (clipped to the coordinate
ranges, ``box_from_motion(..., within=...)``); the whole fit of
gait2392_thelen2003muscle.osim's 92 muscles, sampling included, in <= 3 min.

Columns: muscles; the most crossed (independent) coordinates of a muscle; OpenSim
evaluations (design + held-out points, each with its partner); wall time of the whole
``fit_muscle_paths`` call (model loaded); worst lmt RMS and worst moment-arm RMS over the
muscles (mm); the muscles over target. Below each table, every muscle over target with its
figures and why: OpenSim's own jumps at ConditionalPathPoint switches inside the box
(``conditional_jumps``), a wrap surface, or neither (a smooth path of large curvature).

Run:  python benchmarks/path_fit.py [--fraction F] [--models a.osim,b.osim] [--motion MODEL=MOTION ...]
(default: leg6dof9musc, gait2392_thelen2003muscle, gait10dof18musc, leg39 and arm26 of
../shared/opensim/models, and gait10dof18musc over its IK motion.)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "opensim"
MODELS = ["Leg6Dof9Musc/leg6dof9musc.osim", "Gait2392_Simbody/gait2392_thelen2003muscle.osim",
          "Gait10dof18musc/gait10dof18musc.osim", "Leg39/leg39.osim", "Arm26/arm26.osim"]
MOTIONS = ["Gait10dof18musc/gait10dof18musc.osim=" + str(SHARED / "gait10dof18musc/IK/subject01_walk_IK.mot")]
#: m: (lmt RMS, moment-arm RMS) targets over the default box and over a motion's box.
TARGETS = {"default": (0.5e-3, 2e-3), "motion": (0.1e-3, 1e-3)}


def run(path, box_kind, fraction, motion=None, log=None):
    """One row: fit every muscle of ``path`` over its box; returns (row dict, over-target lines)."""
    import opensim

    from nmsim.io import path_fit as pf

    opensim.Logger.setLevelString("error")
    model = opensim.Model(str(path))
    state = model.initSystem()
    t0 = time.perf_counter()
    ms = model.getMuscles()
    names = [ms.get(i).getName() for i in range(ms.getSize())]
    coords = sorted({c for n in names for c in pf.crossed_coordinates(model, state, n)})
    if motion is None:
        box = pf.default_box(model, coords, fraction=fraction)
    else:
        kinds = pf.coordinate_kinds(model)
        box = pf.box_from_motion(motion, {c: kinds[c] for c in coords},
                                 within=pf.default_box(model, coords, fraction=1.0, margin=0.0, margin_m=0.0))
    last = [0.0]

    def progress(done, total, message):
        if log is not None and time.perf_counter() - last[0] > 10:
            last[0] = time.perf_counter()
            log(f"  {done}/{total} {message}")
    fits, samples = pf.fit_muscle_paths(model, names, box, state=state, progress=progress)
    wall = time.perf_counter() - t0
    lmt_t, r_t = TARGETS[box_kind]
    over = []
    for f, s in zip(fits, samples):
        st = f.stats
        r_rms = max(st["r_rms"].values())
        if st["lmt_rms"] > lmt_t or r_rms > r_t:
            worst = max(st["r_rms"], key=st["r_rms"].get)
            jumps = [j for j in pf.conditional_jumps(model, f.muscle, box, state=state) if j["jump_max"] > 1e-4]
            why = "; ".join(f"OpenSim's length jumps by up to {j['jump_max'] * 1e3:.1f} mm (RMS "
                            f"{j['jump_rms'] * 1e3:.1f}) across {j['coordinate']} = {j['at']:g} "
                            f"({j['point'].rsplit('/', 1)[-1]} switches)" for j in jumps)
            if opensim.GeometryPath.safeDownCast(ms.get(f.muscle).getPath()).getWrapSet().getSize():
                why = "; ".join(x for x in (why, "wraps over a surface") if x)
            over.append(f"{f.muscle} ({len(f.coordinates)} coords, degree {f.degree}): lmt RMS "
                        f"{st['lmt_rms'] * 1e3:.3f} mm (max {st['lmt_max'] * 1e3:.2f}), moment arm RMS "
                        f"{r_rms * 1e3:.3f} mm about {worst} (max {max(st['r_max'].values()) * 1e3:.2f}); "
                        f"glitch points {st['dropped']} + {st['test_dropped']} held out"
                        + (f"; {why}" if why else "; no jump, no wrap: a smooth path the degree cannot follow"))
    evaluations = sum(2 * (len(s.q) + len(s.q_test)) for s in {s.coordinates: s for s in samples}.values())
    row = {"file": str(Path(path).relative_to(path.parents[1])), "box": box_kind if motion is None else
           f"motion {Path(motion).name}", "fraction": fraction if motion is None else None,
           "muscles": len(fits), "coords": max(len(f.coordinates) for f in fits), "samples": evaluations,
           "wall": wall, "lmt": max(f.stats["lmt_rms"] for f in fits),
           "r": max(max(f.stats["r_rms"].values()) for f in fits), "over": len(over)}
    return row, over


def table(rows) -> str:
    head = ("| file | box | muscles | crossed coords (max) | OpenSim evaluations | fit time (s) | "
            "worst lmt RMS (mm) | worst R RMS (mm) | muscles over target |\n|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        box = f"default ({r['fraction']:g} of range)" if r["fraction"] is not None else r["box"]
        lines.append(f"| {r['file']} | {box} | {r['muscles']} | {r['coords']} | {r['samples']} | {r['wall']:.1f} | "
                     f"{r['lmt'] * 1e3:.3f} | {r['r'] * 1e3:.3f} | {r['over']} |")
    return "\n".join(lines)


def main(argv=None):
    from nmsim.io import path_fit as pf

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fraction", type=float, default=pf.DEFAULT_FRACTION)
    ap.add_argument("--models", default=",".join(str(SHARED / "models" / m) for m in MODELS))
    ap.add_argument("--motion", action="append", default=None, help="MODEL=MOTION (model relative to the library)")
    args = ap.parse_args(argv)
    try:
        load = os.getloadavg()
    except OSError:
        load = (float("nan"),) * 3
    print(f"load average before: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores")
    rows, notes = [], []
    jobs = [(Path(m), "default", None) for m in args.models.split(",") if m]
    for spec in (args.motion if args.motion is not None else MOTIONS):
        model, _, motion = spec.partition("=")
        jobs.append((SHARED / "models" / model if not os.path.isabs(model) else Path(model), "motion", motion))
    for path, kind, motion in jobs:
        if not path.is_file() or (motion and not Path(motion).is_file()):
            print(f"skipped (not on this machine): {path} {motion or ''}")
            continue
        print(f"{path.name} ({kind}) ...", flush=True)
        row, over = run(path, kind, args.fraction, motion, log=lambda s: print(s, flush=True))
        rows.append(row)
        notes.append((row, over))
    print()
    print(table(rows))
    for row, over in notes:
        if over:
            print(f"\n{row['file']}, {row['box']}: over target")
            for line in over:
                print(f"- {line}")
    load = os.getloadavg()
    print(f"\nload average after: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")


if __name__ == "__main__":
    sys.exit(main())
