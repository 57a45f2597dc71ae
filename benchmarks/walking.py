"""OpenSim's Gait10dof18musc walking pipeline, nmsim and OpenSim 4.6 side by side (issue 19).

    python benchmarks/walking.py [--repeats 5] [--cmc]

Runs, in one process on this machine: OpenSim's Inverse Dynamics tool and its Static
Optimization (AnalyzeTool, exponent 2, muscle physiology) on the pipeline's own files
with the ground reactions and the reserve set, run live; nmsim's inverse dynamics, static
optimization and closed-loop tracking (``nmsim.track`` over CMC's 0.6-1.9 s on RRA's
kinematics, unfiltered as CMC's setup says, with the loads and the reserves). ``--cmc`` also
runs OpenSim's CMC live (about 75 s) for its wall time; without it CMC's wall time is the
pipeline README's (58 s per simulated second). Tracking and residuals are compared with
CMC's reference results (``CMC/reference``, a run over the whole walk) over 0.65-1.9 s. nmsim times are min and median of the repeats
after one warm-up call. Prints one table: each row, nmsim, OpenSim, the ratio or the error,
issue 19's target and whether it is met.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

GAIT = Path(os.environ.get("NMSIM_OPENSIM_GAIT", "/work/shared/opensim/gait10dof18musc"))
GRF = GAIT / "ExperimentalData" / "subject01_walk_grf.xml"
IK = GAIT / "IK" / "subject01_walk_IK.mot"
RRA = GAIT / "RRA" / "subject_adjusted_Kinematics_q.sto"
RESERVES = GAIT / "gait10dof_Reserve_Actuators.xml"
#: The pipeline README's CMC wall time per simulated second (s), when CMC is not run here.
CMC_S_PER_S = 58.0
T0, T1 = 0.6, 1.9


def _timed(fn, repeats):
    fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return out, min(ts), statistics.median(ts)


def _opensim_id(work):
    import opensim as osim

    cwd = os.getcwd()
    try:
        os.chdir(work / "ID")
        tool = osim.InverseDynamicsTool("walk_Setup_ID.xml")
        tool.setResultsDir(str(work / "ID" / "live"))
        t = time.perf_counter()
        assert tool.run()
        return time.perf_counter() - t
    finally:
        os.chdir(cwd)


def _opensim_so(work):
    import opensim as osim

    out = work / "so"
    out.mkdir()
    setup = out / "setup.xml"
    setup.write_text(f"""<?xml version="1.0" encoding="UTF-8"?>
<OpenSimDocument Version="30000"><AnalyzeTool name="so">
  <model_file>{GAIT / 'subject01.osim'}</model_file>
  <replace_force_set>false</replace_force_set><force_set_files>{RESERVES}</force_set_files>
  <results_directory>{out}</results_directory><initial_time>{T0}</initial_time><final_time>{T1}</final_time>
  <solve_for_equilibrium_for_auxiliary_states>false</solve_for_equilibrium_for_auxiliary_states>
  <AnalysisSet name="Analyses"><objects><StaticOptimization name="StaticOptimization"><on>true</on>
    <start_time>{T0}</start_time><end_time>{T1}</end_time><step_interval>1</step_interval>
    <in_degrees>true</in_degrees><use_model_force_set>true</use_model_force_set>
    <activation_exponent>2</activation_exponent><use_muscle_physiology>true</use_muscle_physiology>
  </StaticOptimization></objects><groups/></AnalysisSet>
  <ControllerSet name="Controllers"><objects/><groups/></ControllerSet>
  <external_loads_file>{GRF}</external_loads_file><states_file></states_file>
  <coordinates_file>{IK}</coordinates_file><speeds_file></speeds_file>
  <lowpass_cutoff_frequency_for_coordinates>6</lowpass_cutoff_frequency_for_coordinates>
</AnalyzeTool></OpenSimDocument>""")
    tool = osim.AnalyzeTool(str(setup))
    t = time.perf_counter()
    assert tool.run()
    return time.perf_counter() - t, out


def _opensim_cmc(work):
    import opensim as osim

    cwd = os.getcwd()
    try:
        os.chdir(work / "CMC")
        text = (work / "CMC" / "walk_Setup_CMC.xml").read_text()
        (work / "CMC" / "setup.xml").write_text(text.replace("<results_directory>Results", "<results_directory>live"))
        tool = osim.CMCTool("setup.xml")
        t = time.perf_counter()
        tool.run()
        return time.perf_counter() - t
    finally:
        os.chdir(cwd)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cmc", action="store_true", help="also run OpenSim's CMC live (about 75 s)")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore", UserWarning)         # RRA's repeated last row, said once per read

    import nmsim
    from nmsim.analysis.inverse_dynamics import sto_label
    from nmsim.io.actuator_set import read_actuator_set
    from nmsim.io.external_loads import read_external_loads
    from nmsim.io.opensim_files import read_sto
    from nmsim.io.osim_import import import_osim
    from nmsim.models.loader import model_from_dict

    work = Path(tempfile.mkdtemp(prefix="nmsim-walking-"))
    shutil.copytree(GAIT, work / "gait")
    work = work / "gait"
    rows = []
    t = time.perf_counter()
    model = model_from_dict(import_osim(GAIT / "subject01.osim"))
    rows.append(("import subject01.osim (18 Millard muscles)", f"{time.perf_counter() - t:.1f} s", "", "", "", ""))
    loads = read_external_loads(GRF)
    with_res = model.replace(actuators=read_actuator_set(RESERVES))

    # inverse dynamics
    os_id = _opensim_id(work)
    ds, lo, med = _timed(lambda: nmsim.inverse_dynamics(model, IK, external_loads=loads), args.repeats)
    ref = read_sto(work / "ID" / "live" / "subject01_walk_ID.sto")
    worst = 0.0
    for c, u in zip(ds.coordinate.values, ds.units.values):
        r = ref.column(sto_label(str(c), str(u)))
        ours = np.interp(ref.time, ds.time.values, ds.generalized_force.sel(coordinate=c).values)
        worst = max(worst, np.sqrt(np.mean((ours - r) ** 2)) / np.max(np.abs(r)))
    rows.append(("inverse dynamics, 151 frames", f"{lo * 1e3:.1f} / {med * 1e3:.1f} ms", f"{os_id * 1e3:.0f} ms",
                 f"{os_id / med:.0f}x", "RMS <= 1 % of peak", f"{worst * 100:.4f} %: {'met' if worst <= 0.01 else 'not met'}"))

    # static optimization
    os_so, so_dir = _opensim_so(work)
    kw = dict(external_loads=loads, t_start=T0, t_end=T1)
    ds, lo, med = _timed(lambda: nmsim.static_optimization(with_res, IK, **kw), args.repeats)
    nf = ds.sizes["time"]
    act = read_sto(so_dir / "so_StaticOptimization_activation.sto")
    worst_a = max(float(np.sqrt(np.mean((np.interp(act.time, ds.time.values, ds.activation.sel(muscle=mu).values)
                                         - act.column(str(mu))) ** 2))) for mu in ds.muscle.values)
    kernel = float(ds.attrs["kernel_time_s"])
    ratio = os_so / nf / (med / nf)
    rows.append((f"static optimization, {nf} frames, loads + reserves", f"{lo / nf * 1e3:.2f} / {med / nf * 1e3:.2f} ms/frame",
                 f"{os_so / nf * 1e3:.1f} ms/frame", f"{ratio:.0f}x (loop alone {os_so / kernel:.0f}x)",
                 ">= 100x; activation RMS <= 0.02",
                 f"{'met' if ratio >= 100 else 'not met'}; {worst_a:.4f}: {'met' if worst_a <= 0.02 else 'not met'}"))

    # tracking, CMC's job
    cmc_s = _opensim_cmc(work) / (T1 - T0) if args.cmc else CMC_S_PER_S
    tk = dict(external_loads=loads, t_start=T0, t_end=T1, cutoff_hz=None)
    ds, lo, med = _timed(lambda: nmsim.track(with_res, RRA, **tk), args.repeats)
    per_s = med / (T1 - T0)
    rows.append(("track 0.6-1.9 s, loads + reserves", f"{lo / (T1 - T0) * 1e3:.0f} / {per_s * 1e3:.0f} ms per sim. s",
                 f"{cmc_s:.0f} s per sim. s" + ("" if args.cmc else " (README)"), f"{cmc_s / per_s:.0f}x", ">= 1000x",
                 "met" if cmc_s / per_s >= 1000 else "not met"))
    perr = read_sto(GAIT / "CMC" / "reference" / "walk_subject_pErr.sto")
    err = ds.q.values - ds.q_des.values
    keep = ds.time.values + T0 >= 0.65
    for j, c in enumerate(ds.joint.values):
        lab = next((lb for lb in perr.labels if lb == str(c) or lb.endswith("/" + str(c))), None)
        ours = float(np.sqrt(np.mean(err[keep, j] ** 2)))
        if lab is None:
            continue
        pe = perr.column(lab)
        win = (perr.time >= 0.65) & (perr.time <= T1)
        theirs = float(np.sqrt(np.mean(pe[win] ** 2)))
        unit = "mm" if model.coordinate_units[j] == "m" else "mrad"
        rows.append((f"  tracking RMS {c}", f"{ours * 1e3:.3f} {unit}", f"{theirs * 1e3:.3f} {unit} (CMC)",
                     "", "<= CMC's", "met" if ours <= theirs else "not met"))
    force = read_sto(GAIT / "CMC" / "reference" / "walk_subject_Actuation_force.sto")
    for a in ("FX", "FY", "MZ"):
        ours = float(np.sqrt(np.mean(ds.actuator_force.sel(actuator=a).values ** 2)))
        win = (force.time >= T0) & (force.time <= T1)
        theirs = float(np.sqrt(np.mean(force.column(a)[win] ** 2)))
        unit = "N m" if a == "MZ" else "N"
        rows.append((f"  residual RMS {a}", f"{ours:.2f} {unit}", f"{theirs:.2f} {unit} (CMC)", "", "<= CMC's",
                     "met" if ours <= theirs else "not met"))
    clamped = int(((ds.step_flags.values & 512) > 0).sum())
    rows.append(("  ticks with a clamped envelope (fiber beyond vmax)", f"{clamped} of {ds.sizes['time']}", "", "", "",
                 ""))

    head = ("case", "nmsim (min / median)", "OpenSim", "ratio", "target", "met?")
    widths = [max(len(str(r[k])) for r in rows + [head]) for k in range(len(head))]
    print("| " + " | ".join(h.ljust(w) for h, w in zip(head, widths)) + " |")
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in rows:
        print("| " + " | ".join(str(x).ljust(w) for x, w in zip(r, widths)) + " |")


if __name__ == "__main__":
    main()
