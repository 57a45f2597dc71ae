"""Import every model file the model-library issue (18) names, as a new user would, and print
one markdown row per file: the import time, independent (all) coordinates, muscles, force
elements and actuators, the worst held-out path errors, or the one-line refusal.

Each file is imported with the defaults of ``nmsim model import-osim`` (nmsim.io.path_fit's
Sobol design over 60 % of each range) in this process, one after the other; the model file
is then loaded (validated) from the dict. Needs opensim.

Run:  python benchmarks/import_library.py [MODELS_DIR] [--only SUBSTRING]
(MODELS_DIR defaults to ../shared/opensim/models from the repository root.)
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

#: The 24 files of issue 18's demand, by folder.
FILES = (
    ["Arm26/arm26.osim", "Arm26/arm26_with_bucket.osim",
     "DoublePendulum/double_pendulum.osim", "Pendulum/double_pendulum.osim"]
    + [f"Gait10dof18musc/{n}.osim" for n in ("gait10dof18musc", "subject01", "subject01_metabolics",
                                            "subject01_metabolics_path_actuator", "subject01_metabolics_path_spring",
                                            "subject01_metabolics_spring")]
    + ["Gait2354_Simbody/gait2354_simbody.osim", "Gait2354_Simbody/subject01_simbody.osim"]
    + [f"Gait2392_Simbody/{n}.osim" for n in ("gait2392_thelen2003muscle", "gait2392_millard2012muscle",
                                             "subject01", "subject01_adjusted", "subject01_simbody_adjusted")]
    + ["Hamner/FullBodyModel_Hamner2010_v2_0.osim", "Leg39/leg39.osim", "Leg6Dof9Musc/leg6dof9musc.osim",
       "Rajagopal/Rajagopal2016.osim", "Rajagopal/RajagopalLaiUhlrich2023.osim",
       "Tug_of_War/Tug_of_War.osim", "Tug_of_War/Tug_of_War_Millard.osim"]
)


def row(models: Path, rel: str) -> str:
    from nmsim.io.osim_import import OsimImportError, import_osim
    from nmsim.models.loader import model_from_dict

    t0 = time.perf_counter()
    try:
        d = import_osim(models / rel, log=lambda s: None)
        m = model_from_dict(d)
    except OsimImportError as exc:
        return f"| {rel} | {time.perf_counter() - t0:.1f} | refused: {str(exc)[:160]} | | | | | |"
    dt = time.perf_counter() - t0
    fits = d["provenance"]["fits"]
    n_all = len(m.all_coordinates)
    errors = "no paths | no paths"                # a model of actuators alone (the pendulums)
    if fits:
        errors = (f"{max(f['lmt_rms'] for f in fits) * 1e3:.3f} | "
                  f"{max(max(f['r_rms'].values()) for f in fits) * 1e3:.3f}")
    return (f"| {rel} | {dt:.1f} | {m.n_coordinates} ({n_all}) | {m.n_muscles} | {len(m.forces) + len(m.path_forces)} | "
            f"{m.n_actuators} | {errors} |")


def main(argv):
    only = None
    if "--only" in argv:
        k = argv.index("--only")
        only, argv = argv[k + 1], argv[:k] + argv[k + 2:]
    models = Path(argv[1]) if len(argv) > 1 else Path(__file__).resolve().parents[2] / "shared/opensim/models"
    print("| file | import (s) | coordinates: independent (all) | muscles | force elements | actuators "
          "| worst lmt RMS (mm) | worst R RMS (mm) |")
    print("|---|---|---|---|---|---|---|---|")
    for rel in FILES:
        if only and only not in rel:
            continue
        if not (models / rel).is_file():
            print(f"| {rel} | | not on this machine | | | | | |")
            continue
        print(row(models, rel), flush=True)


if __name__ == "__main__":
    main(sys.argv)
