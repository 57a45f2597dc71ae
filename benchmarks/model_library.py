"""OpenSim's model library through nmsim's skeleton blocks (issue 18): a markdown table, one
row per .osim file of the shared folder, of what tree_from_opensim and reduction_from_opensim
build and how close the result is to OpenSim 4.6, the numbers of docs/opensim.md.

For each file: bodies, coordinates (full / independent after couplers and locks), joint
types and constraint counts as OpenSim holds them, the time to build the Tree and the
Reduction (tree_from_opensim + build_tree + reduction_from_opensim, the model already
loaded), and where it builds the worst relative errors at 3 random states of

- M and inverse dynamics in full coordinates against OpenSim's calcM and
  InverseDynamicsSolver (tests/test_joints.py's OpenSimOracle: forces and constraints off,
  locks off), at full states the reduction makes from random independent coordinates within
  their ranges, accelerations J qdd_i + Jdot qd_i (tests/test_reduction.py);
- the reduced M and inverse dynamics against J^T M_opensim J and J^T tau_opensim.

Walker knees (one coordinate driving several rotations, outside Simbody's exact class,
docs/joints.md) have zero speed, as in the tests. A file that does not build gives the
exception's message instead. The last column counts, by OpenSim class name, the ForceSet
entries nmsim's importer cannot take yet (every force but Thelen2003Muscle).

Run:  python benchmarks/model_library.py [MODELS_DIR]
(MODELS_DIR defaults to ../shared/opensim/models from the repository root.)
"""

from __future__ import annotations

import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import test_joints as T  # noqa: E402  (the tests' OpenSim oracle)

from nmsim.skeleton import reduction as rd  # noqa: E402
from nmsim.skeleton import tree as tr  # noqa: E402
from nmsim.skeleton.opensim_tree import reduction_from_opensim, tree_from_opensim  # noqa: E402

N_STATES = 3
IMPORTABLE = {"Thelen2003Muscle"}


def _one_line(exc: BaseException) -> str:
    msg = " ".join(str(exc).split()) or "(no message)"
    msg = msg if len(msg) <= 140 else msg[:137] + "..."
    return f"{type(exc).__name__}: {msg}".replace("|", "\\|")


def _counts(c: Counter) -> str:
    return ", ".join(f"{k}×{v}" if v > 1 else k for k, v in sorted(c.items())) or "—"


def describe(model) -> dict:
    """What the file holds, read from OpenSim before anything is changed."""
    js, cs, fs, cons = model.getJointSet(), model.getCoordinateSet(), model.getForceSet(), model.getConstraintSet()
    constraints = Counter(cons.get(k).getConcreteClassName() for k in range(cons.getSize())
                          if cons.get(k).get_isEnforced())
    return {"bodies": model.getBodySet().getSize(),
            "ncoord": cs.getSize(),
            "joints": Counter(js.get(k).getConcreteClassName() for k in range(js.getSize())),
            "couplers": constraints.pop("CoordinateCouplerConstraint", 0),
            "other_constraints": constraints,
            "locked": sum(bool(cs.get(k).get_locked()) for k in range(cs.getSize())),
            "forces": Counter(fs.get(k).getConcreteClassName() for k in range(fs.getSize())
                              if fs.get(k).getConcreteClassName() not in IMPORTABLE)}


def compare(model, names, tree, red, rng) -> tuple[list[float], bool]:
    """Worst [M full, ID full, M reduced, ID reduced] relative errors against OpenSim, and
    whether walker-knee speeds were held at zero."""
    oracle = T.OpenSimOracle(model)                    # forces, constraints and locks off
    assert oracle.names == names, "OpenSim's coordinate order changed after initSystem"
    cs = model.getCoordinateSet()
    free = [names.index(n) for n in red.coordinate_names]
    lo = np.array([cs.get(names[i]).getRangeMin() for i in free])
    hi = np.array([cs.get(names[i]).getRangeMax() for i in free])
    frozen = {names[i] for i in T._walker_knee_speeds(oracle)}
    still = [k for k, n in enumerate(red.coordinate_names) if n in frozen]
    worst = np.zeros(4)
    for _ in range(N_STATES):
        qi = rng.uniform(lo, hi)
        qdi, qddi = rng.uniform(-2.0, 2.0, qi.size), rng.uniform(-10.0, 10.0, qi.size)
        qdi[still] = 0.0
        q, qd = rd.full_state_py(red, qi, qdi)
        J, jd = rd.jacobian(red, qi, qdi)
        qdd = J @ qddi + jd
        Mo = oracle.mass_matrix(q)
        tau_o = oracle.inverse_dynamics(q, qd, qdd)
        worst = np.maximum(worst, [
            T.rel_err(tr.mass_matrix(tree, q), Mo),
            T.rel_err(tr.inverse_dynamics(tree, q, qd, qdd), tau_o),
            T.rel_err(rd.mass_matrix(tree, red, qi), J.T @ Mo @ J),
            T.rel_err(rd.inverse_dynamics(tree, red, qi, qdi, qddi), J.T @ tau_o)])
    return list(worst), bool(frozen)


def row(path: Path, models: Path, osim) -> tuple[str, float | None, bool]:
    """One table row, the build time (None if it does not build) and whether it built."""
    name = str(path.relative_to(models))
    cells = {"file": name, "bodies": "?", "coords": "?", "joints": "?", "couplers": "?", "locked": "?",
             "time": "—", "M": "—", "ID": "—", "red": "—", "forces": "?"}
    built, t_build = False, None
    try:
        model = osim.Model(str(path))
        d = describe(model)
        cells.update(bodies=str(d["bodies"]), coords=f"{d['ncoord']} / ?", joints=_counts(d["joints"]),
                     couplers=str(d["couplers"]), locked=str(d["locked"]), forces=_counts(d["forces"]))
        if d["other_constraints"]:
            cells["couplers"] += f" (+ {_counts(d['other_constraints'])})"
        model.initSystem()
        t0 = time.perf_counter()
        kw, names = tree_from_opensim(model)
        tree = tr.build_tree(**kw)
        red = reduction_from_opensim(model, names)
        t_build = time.perf_counter() - t0
        built = True
        cells.update(coords=f"{len(names)} / {len(red.coordinate_names)}", time=f"{t_build:.2f}")
        seed = sum(map(ord, name))
        errs, frozen = compare(model, names, tree, red, np.random.default_rng(seed))
        mark = "*" if frozen else ""
        cells.update(M=f"{errs[0]:.1e}", ID=f"{errs[1]:.1e}{mark}", red=f"{errs[2]:.1e} / {errs[3]:.1e}{mark}")
        if not np.any(np.asarray(kw["mass"]) > 0):       # wrist.osim: M and tau are 0 on both sides
            cells["M"] += " (every body massless)"
    except Exception as exc:                   # one file never stops the table
        where = "compare" if built else "build"
        cells["M"] = f"{where}: {_one_line(exc)}"
    return "| " + " | ".join(cells.values()) + " |", t_build, built


def main(models: Path) -> None:
    import opensim as osim

    osim.Logger.setLevelString("error")
    files = sorted(models.rglob("*.osim"))
    t_all = time.perf_counter()
    print("| file | bodies | coordinates (full / independent) | joint types | couplers | locked "
          "| build (s) | M rel. err. | ID rel. err. | reduced M / ID rel. err. | forces nmsim cannot import yet |")
    print("|" + "---|" * 11)
    times, n_built = [], 0
    for path in files:
        line, t, built = row(path, models, osim)
        print(line, flush=True)
        n_built += built
        if t is not None:
            times.append(t)
    total = time.perf_counter() - t_all
    print()
    print(f"{n_built} of {len(files)} files build; build time min {min(times, default=float('nan')):.3f} s, "
          f"max {max(times, default=float('nan')):.3f} s; total run {total:.0f} s "
          f"(loading, building and {N_STATES} states compared per file)")
    print("* walker-knee speeds held at zero (Simbody's approximate velocity-product term, docs/joints.md)")
    print("The first file's build time includes loading numba's compiled functions.")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else (ROOT / ".." / "shared/opensim/models").resolve())
