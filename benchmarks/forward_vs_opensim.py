"""nmsim.forward on arm26 against OpenSim 4.6's own forward run, and how the
drift over the whole second depends on the path fit.

Run from the repository root (needs ``opensim`` for the re-imports)::

    python benchmarks/forward_vs_opensim.py [--out docs]

It (1) runs the built-in arm26 (the importer's held-out degree choice) and
overlays it on ``shared/opensim/reference-4.6/arm26_forward.csv`` (figure
``docs/figures/forward_arm26.png``); (2) re-imports arm26.osim with every
path polynomial of one fixed degree (3 to 8) over the built-in's box and runs
the same forward simulation with each, printing the path-fit errors against
``arm26_paths.csv`` next to the angle drift; (3) times nmsim.forward (min and
median of 7 runs after a warm-up) against OpenSim's 1.31 s (the reference
README). Prints one table in Markdown and writes it to OUT/forward.md's
"measured" block when ``--out`` is given.
"""

from __future__ import annotations

import argparse
import csv
import statistics
import time
from pathlib import Path

import numpy as np

import nmsim
from nmsim.models.loader import model_from_dict

SHARED = Path("/work/shared/opensim")
REF = SHARED / "reference-4.6"
EXC = {"TRIlong": 0.3, "TRIlat": 0.3, "TRImed": 0.3, "BIClong": 0.4, "BICshort": 0.4, "BRA": 0.4}
OPENSIM_WALL_S = 1.31   # reference README, section 4: the sampled 1-s run
BOX = {"r_shoulder_elev": (-0.95, 0.5), "r_elbow_flex": (-0.02, 2.45)}


def _csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def _run(model):
    return nmsim.forward(model, excitation=EXC, duration=1.0, q0=[0.0, 1.0], save_rate=200.0)


def _errors(model, ds, ref, paths):
    names = model.muscle_names
    first = ref["time"] <= 0.1 + 1e-12
    dq = np.abs(ds.q.values - np.column_stack([ref["q_shoulder"], ref["q_elbow"]]))
    F = np.column_stack([ref[f"{m}_tendon_force"] for m in names])
    dF = np.abs(ds.force.values - F) / model.fo
    q = np.column_stack([paths["q_shoulder"], paths["q_elbow"]])
    lmt = np.array([model.musculotendon_lengths(x) for x in q])
    R = np.array([model.moment_arms(x) for x in q])
    lmt_err = np.max(np.abs(lmt - np.column_stack([paths[f"{m}_lmt"] for m in names])))
    r_ref = np.stack([np.column_stack([paths[f"{m}_r_shoulder"] for m in names]),
                      np.column_stack([paths[f"{m}_r_elbow"] for m in names])], axis=1)
    r_err = np.max(np.abs(R - r_ref))
    return {"lmt_mm": 1e3 * lmt_err, "r_mm": 1e3 * r_err, "dq01": dq[first].max(), "dq1": dq.max(),
            "dF01": dF[first].max()}


def _figure(ds, ref, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model = nmsim.load_model("arm26")
    t = ds.time.values
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))
    for j, (col, lab) in enumerate((("q_shoulder", "shoulder"), ("q_elbow", "elbow"))):
        ax[0].plot(t, np.degrees(ref[col]), "k-", lw=2.5, alpha=0.35, label=f"OpenSim {lab}" if j == 0 else None)
        ax[0].plot(t, np.degrees(ds.q.values[:, j]), "--", label=f"nmsim {lab}")
    ax[0].set(xlabel="time (s)", ylabel="joint angle (deg)", title="angles")
    ax[0].legend(fontsize=7)
    for i, m in enumerate(model.muscle_names):
        line, = ax[1].plot(t, ds.force.values[:, i], "--", label=m)
        ax[1].plot(t, ref[f"{m}_tendon_force"], "-", color=line.get_color(), lw=2.5, alpha=0.35)
    ax[1].set(xlabel="time (s)", ylabel="tendon force (N)", title="forces (thick: OpenSim)")
    ax[1].legend(fontsize=7, ncol=2)
    dq = np.degrees(ds.q.values - np.column_stack([ref["q_shoulder"], ref["q_elbow"]]))
    ax[2].plot(t, dq[:, 0], label="shoulder")
    ax[2].plot(t, dq[:, 1], label="elbow")
    ax[2].set(xlabel="time (s)", ylabel="nmsim - OpenSim (deg)", title="angle difference")
    ax[2].legend(fontsize=7)
    fig.suptitle("arm26, excitations 0.3 (triceps) / 0.4 (biceps, brachialis), from q = (0, 1) rad at rest")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="docs folder: write figures/forward_arm26.png")
    ap.add_argument("--degrees", default="3,4,5,6,7,8")
    args = ap.parse_args(argv)
    ref, paths = _csv(REF / "arm26_forward.csv"), _csv(REF / "arm26_paths.csv")
    base = nmsim.load_model("arm26")
    ds = _run(base)
    walls = []
    for _ in range(7):
        t0 = time.perf_counter()
        _run(base)
        walls.append(time.perf_counter() - t0)
    rows = [("built-in (held-out degrees 6-8)", _errors(base, ds, ref, paths))]
    if args.out:
        _figure(ds, ref, args.out / "figures" / "forward_arm26.png")
    from nmsim.io.osim_import import import_osim

    for deg in (int(x) for x in args.degrees.split(",")):
        d = import_osim(SHARED / "arm26" / "arm26.osim", box=BOX, degree=deg, log=lambda *a, **k: None)
        m = model_from_dict(d, origin=f"arm26 degree {deg}")
        rows.append((f"degree {deg}", _errors(m, _run(m), ref, paths)))
    print("| paths | lmt max err (mm) | moment arm max err (mm) | max abs dq, first 0.1 s (rad) | "
          "max abs dq, 1 s (rad) | max tendon force err, first 0.1 s (% fo) |")
    print("|---|---|---|---|---|---|")
    for name, e in rows:
        print(f"| {name} | {e['lmt_mm']:.3f} | {e['r_mm']:.3f} | {e['dq01']:.5f} | {e['dq1']:.4f} | "
              f"{100 * e['dF01']:.2f} |")
    print()
    print(f"nmsim.forward, 1 s of arm26 at dt = 1e-4 s: min {1e3 * min(walls):.1f} ms, median "
          f"{1e3 * statistics.median(walls):.1f} ms; OpenSim 4.6 Manager (RungeKuttaMerson, accuracy 1e-8): "
          f"{OPENSIM_WALL_S:.2f} s -> {OPENSIM_WALL_S / statistics.median(walls):.0f}x (median)")


if __name__ == "__main__":
    main()
