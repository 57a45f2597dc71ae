"""nmsim.forward on models imported from OpenSim's library against OpenSim 4.6's Manager, run live.

For each file: import it (``import_osim``, default box), start both from the default pose at
rest with the fibers in equilibrium (OpenSim's ``equilibrateMuscles``), hold every muscle's
excitation at ``U`` for ``T`` s (OpenSim: a PrescribedController of Constants; activation
starting at ``U`` as nmsim.forward does), and compare the independent coordinates (rad or m)
and the tendon forces (% of each muscle's max isometric force) at the end; floating bases
fall freely. OpenSim integrates with its default error-controlled integrator at accuracy
1e-8; nmsim with its split step at dt = 1e-4 s.

With ``--excitation U`` another excitation, and with ``--set NAME=VALUE`` (repeatable) both
start with that coordinate (rad or m) instead of its default: Rajagopal's knees start at
their range's end (0), and at 0.3 they hyperextend out of the range and the paths' box
within 50 ms, where no fit holds; ``--set knee_angle_r=0.6 --set knee_angle_l=0.6
--excitation 0.05`` keeps the 0.1 s inside it. The table says which coordinates left the box.

Run:  python benchmarks/library_forward.py [--excitation U] [--set NAME=VALUE ...] [FILE.osim ...]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from oracles.opensim_forward import opensim_forward  # noqa: E402

MODELS = Path("/work/shared/opensim/models")
FILES = ["Leg6Dof9Musc/leg6dof9musc.osim", "Tug_of_War/Tug_of_War.osim", "Arm26/arm26.osim"]
U, T = 0.3, 0.1


def compare(path, U=U, q0=None):
    import nmsim
    from nmsim.io.osim_import import import_osim
    from nmsim.models.loader import model_from_dict
    t0 = time.perf_counter()
    m = model_from_dict(import_osim(path))
    t_import = time.perf_counter() - t0
    start = np.array(m.q_rest, dtype=float)
    for name, value in (q0 or {}).items():
        start[m.coordinate_names.index(name)] = value
    nmsim.forward(m, excitation=U, duration=0.001, q0=list(start))            # compile / warm up
    t0 = time.perf_counter()
    ds = nmsim.forward(m, excitation=U, duration=T, q0=list(start))
    wall = time.perf_counter() - t0
    q_ref, f_ref, wall_ref = opensim_forward(path, U, T, q0=q0)
    box, qq = np.asarray(m.path_box), ds.q.values
    left = [n for k, n in enumerate(m.coordinate_names) if (qq[:, k] < box[k, 0]).any() or (qq[:, k] > box[k, 1]).any()]
    q = ds.q.isel(time=-1).values
    dq = {n: abs(float(q[k]) - q_ref[n]) for k, n in enumerate(m.coordinate_names)}
    f = ds.force.isel(time=-1).values
    df = {n: abs(float(f[k]) - f_ref[n]) / float(m.fo[k]) for k, n in enumerate(m.muscle_names)}
    worst_q = max(dq, key=dq.get)
    worst_f = max(df, key=df.get)
    units = dict(zip(m.coordinate_names, m.coordinate_units))
    return {"file": str(path.relative_to(MODELS)), "coordinates": m.n_coordinates, "muscles": m.n_muscles,
            "import_s": t_import, "dq": dq[worst_q], "dq_at": f"{worst_q} ({units[worst_q]})",
            "dF": 100 * df[worst_f], "dF_at": worst_f, "nmsim_ms": 1e3 * wall, "opensim_ms": 1e3 * wall_ref,
            "status": str(ds.attrs["run_status"]), "left_box": ", ".join(left) or "none"}


def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*", default=FILES)
    ap.add_argument("--excitation", type=float, default=U)
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="start with this coordinate at VALUE (rad or m), in both")
    args = ap.parse_args(argv)
    q0 = {}
    for item in args.set:
        name, _, value = item.partition("=")
        q0[name] = float(value)
    print(f"excitation {args.excitation}, start {q0 or 'default pose'}")
    print(f"| file | coordinates | muscles | import (s) | max q error at {T} s | max tendon-force error (% Fmax) "
          f"| nmsim forward (ms) | OpenSim Manager (ms) | run | left the paths' box |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for f in args.files:
        p = Path(f) if Path(f).is_file() else MODELS / f
        r = compare(p, args.excitation, q0)
        print(f"| {r['file']} | {r['coordinates']} | {r['muscles']} | {r['import_s']:.1f} | {r['dq']:.2e} "
              f"{r['dq_at']} | {r['dF']:.3f} {r['dF_at']} | {r['nmsim_ms']:.1f} | {r['opensim_ms']:.0f} "
              f"| {r['status']} | {r['left_box']} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
