"""OpenSim's Gait10dof18musc walking pipeline, nmsim and OpenSim 4.6 side by side (issue 19).

    python benchmarks/walking.py [--repeats 5] [--cmc] [--figures DIR] [--sweep | --cover-sweep] [--reserve-cover SHARE]
                                 [--kp KP] [--kf KF]

Runs, in one process on this machine: OpenSim's Inverse Dynamics tool and its Static
Optimization (AnalyzeTool, exponent 2, muscle physiology) on the pipeline's own files
with the ground reactions and the reserve set, run live; nmsim's inverse dynamics, static
optimization and closed-loop tracking (``nmsim.track`` over CMC's 0.6-1.9 s on RRA's
kinematics, unfiltered as CMC's setup says, with the loads and the reserves). ``--cmc`` also
runs OpenSim's CMC live (about 75 s) for its wall time, its tracking errors, residuals and
activations; without it CMC's wall time is the pipeline README's (58 s per simulated second)
and tracking and residuals are compared with CMC's reference results (``CMC/reference``,
shipped with the pipeline), over 0.65-1.9 s either way (the residuals over 0.6-1.9 s), each an
RMS over time (:func:`time_rms`: CMC's rows, at its integrator's variable steps, weighted by
their steps); so are the reserves' forces, RMS per
reserve (``--reserve-cover SHARE``: the share of the muscles' torque shortfall the reserves take
in track, :func:`nmsim.simulate`'s ``reserve_cover``; default 0). nmsim times are min and median of the repeats
after one warm-up call. Prints one table: each row, nmsim, OpenSim, the ratio or the error,
issue 19's target and whether it is met.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from oracles.opensim_so import opensim_so  # noqa: E402

GAIT = Path(os.environ.get("NMSIM_OPENSIM_GAIT", "/work/shared/opensim/gait10dof18musc"))
GRF = GAIT / "ExperimentalData" / "subject01_walk_grf.xml"
IK = GAIT / "IK" / "subject01_walk_IK.mot"
RRA = GAIT / "RRA" / "subject_adjusted_Kinematics_q.sto"
RESERVES = GAIT / "gait10dof_Reserve_Actuators.xml"
#: Issue 19's ankle-spring variant: subject01 with a CoordinateLimitForce on the right ankle.
SPRING = Path(os.environ.get("NMSIM_OPENSIM_MODELS", "/work/shared/opensim/models")) / \
    "Gait10dof18musc" / "subject01_metabolics_spring.osim"
#: The pipeline README's CMC wall time per simulated second (s), when CMC is not run here.
CMC_S_PER_S = 58.0
T0, T1 = 0.6, 1.9


def time_rms(t, y):
    """RMS over time of the samples ``y`` at the times ``t`` (s), each weighted by its share of
    the span (trapezoids): OpenSim's CMC writes its results at its integrator's variable steps,
    from 4 µs to 2 ms, the short ones bunched where the motion is fast (heel strikes), so a
    plain mean over its rows is not an RMS over time (its FY: 7.30 N by rows, 7.52 N over time;
    nmsim's FY sampled at CMC's rows: 7.43 N, over its uniform ticks 7.67 N)."""
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    return float(np.sqrt(np.trapezoid(y ** 2, t) / (t[-1] - t[0])))


def walk_case():
    """``(model, model with the reserve set, ground reactions)`` of the walk: subject01 imported
    from its .osim (needs OpenSim: the importer samples its paths), RESERVES, GRF."""
    from nmsim.io.actuator_set import read_actuator_set
    from nmsim.io.external_loads import read_external_loads
    from nmsim.io.osim_import import import_osim
    from nmsim.models.loader import model_from_dict

    model = model_from_dict(import_osim(GAIT / "subject01.osim"))
    return model, model.replace(actuators=read_actuator_set(RESERVES)), read_external_loads(GRF)


def required_residuals(with_res, loads):
    """``(time, forces)``: the residuals FX, FY (N) and MZ (N m) that RRA's kinematics
    themselves require over T0-T1, tracked exactly: nmsim's inverse dynamics of the file
    (unfiltered, its quintic spline's accelerations, the ground reactions; within 1e-5 of
    OpenSim's ID tool to 0.1 % of each peak, measured 1e-5: tests/test_external_loads.py), its three pelvis rows solved for
    the three residual actuators' forces through their generalized-force columns at each
    frame's q (the reserves act on the other coordinates only). Any plant that follows
    the kinematics exactly carries these: they are the data's dynamic inconsistency."""
    import nmsim
    from nmsim.skeleton.forces import actuator_generalized_forces

    ds = nmsim.inverse_dynamics(with_res, RRA, external_loads=loads, cutoff_hz=None, t_start=T0, t_end=T1)
    names, coords = list(with_res.actuator_names), list(ds.coordinate.values)
    ai = [names.index(a) for a in ("FX", "FY", "MZ")]
    ci = [coords.index(c) for c in ("pelvis_tilt", "pelvis_tx", "pelvis_ty")]
    q = ds.q.values
    # each actuator's generalized forces per N (or N m) of its force, at every frame, in one pass
    cols = actuator_generalized_forces(with_res, q, np.ones((q.shape[0], len(names))))[:, ai][:, :, ci]
    tau = ds.generalized_force.values[:, ci]
    return ds.time.values, np.linalg.solve(np.transpose(cols, (0, 2, 1)), tau[..., None])[..., 0]


def opensim_limit_torque(path, force, q, qd, names):
    """The generalized force (N m) of the CoordinateLimitForce ``force`` of the model file
    ``path`` at each row of ``q``, ``qd`` (rad, rad/s; the coordinates ``names``), by OpenSim
    4.6 run live (``calcLimitForce``): the oracle of the ankle-spring variant's rows."""
    import opensim as osim

    m = osim.Model(str(path))
    s = m.initSystem()
    clf = osim.CoordinateLimitForce.safeDownCast(m.getForceSet().get(force))
    cs = m.getCoordinateSet()
    out = np.empty(q.shape[0])
    for k in range(q.shape[0]):
        for i, n in enumerate(names):
            cs.get(n).setValue(s, float(q[k, i]), False)
            cs.get(n).setSpeedValue(s, float(qd[k, i]))
        m.realizeVelocity(s)
        out[k] = clf.calcLimitForce(s)
    return out


def spring_comparison(plain_ds, tk):
    """The ankle-spring variant (``SPRING``, issue 19) beside the plain walk ``plain_ds``:
    nmsim's track on it with the same options ``tk`` (loads included), the spring's torque
    by OpenSim at that run's states (:func:`opensim_limit_torque`), and what the plain run's
    muscles and ankle reserve supply at the right ankle beyond the spring run's (it should
    be the spring's torque where it acts, 0 elsewhere). A dict: ``ds`` (the spring run),
    ``t`` (s, the motion's clock), ``tau`` and ``diff`` (N m per tick), ``on`` (the ticks
    where the spring's torque exceeds 1 % of its peak) and ``soleus`` (soleus_r's mean force
    there, N: plain, spring)."""
    import nmsim
    from nmsim.io.actuator_set import read_actuator_set
    from nmsim.io.osim_import import import_osim
    from nmsim.models.loader import model_from_dict

    m = model_from_dict(import_osim(SPRING, log=lambda s: None)).replace(actuators=read_actuator_set(RESERVES))
    ds = nmsim.track(m, RRA, **tk)
    names = [str(c) for c in ds.joint.values]
    j = names.index("ankle_angle_r")
    tau = opensim_limit_torque(SPRING, "AnkleLimitSpringDamper", ds.q.values, ds.qdot.values, names)
    on = np.abs(tau) > 0.01 * np.abs(tau).max()

    def share(d):
        return d.torque.values[:, j] + d.actuator_force.sel(actuator="ankle_angle_r_reserve").values

    return dict(ds=ds, t=ds.time.values + T0, tau=tau, on=on, diff=share(plain_ds) - share(ds),
                soleus=tuple(float(d.force.sel(muscle="soleus_r").values[on].mean()) for d in (plain_ds, ds)))


def spring_figure(plain_ds, c, out_dir):
    """Two panels of :func:`spring_comparison` ``c``, in the motion's time: the spring's torque
    (OpenSim) with the plain run's extra muscle and reserve torque at the right ankle, and
    soleus_r's force in both runs. Returns the PNG's path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    a1.plot(c["t"], c["tau"], "k-", lw=2.5, alpha=0.4, label="the spring's torque (OpenSim)")
    a1.plot(c["t"], c["diff"], "C3-", lw=1, label="muscles + ankle reserve, plain - spring (nmsim)")
    a1.set_ylabel("right ankle, N m")
    a1.legend(fontsize=8)
    a2.plot(c["t"], plain_ds.force.sel(muscle="soleus_r").values, "C0-", label="plain subject01")
    a2.plot(c["t"], c["ds"].force.sel(muscle="soleus_r").values, "C1-", label="with the ankle spring")
    a2.set_ylabel("soleus_r force, N")
    a2.set_xlabel("time, s")
    a2.legend(fontsize=8)
    return _save(fig, "nmsim track of the walk, subject01 and subject01_metabolics_spring", out_dir,
                 "walk_spring.png", 110)


def spring_rows(plain_ds, tk, figures=None):
    """The table's rows of :func:`spring_comparison` (and its figure in ``figures``, a folder)."""
    c = spring_comparison(plain_ds, tk)
    if figures is not None:
        print(f"figure: {spring_figure(plain_ds, c, Path(figures))}")
    status, tau, on, diff, t = str(c["ds"].attrs["run_status"]), c["tau"], c["on"], c["diff"], c["t"]
    return [
        ("ankle-spring variant (subject01_metabolics_spring.osim): track", status, "", "", "runs",
         "met" if status == "completed" else "not met"),
        ("  the spring's torque (OpenSim at the run's states)", f"peak {np.abs(tau).max():.1f} N m, acting "
         f"{t[on].min():.3f}-{t[on].max():.3f} s", "", "", "", ""),
        ("  muscles + ankle reserve, plain - spring, against the spring's torque",
         f"RMS {np.sqrt(np.mean((diff - tau) ** 2)):.3f} N m (where it does not act: "
         f"{np.sqrt(np.mean(diff[~on] ** 2)):.3f})", "", "", "differs where the spring acts",
         "met" if np.abs(diff[on]).max() > 0.5 * np.abs(tau).max() else "not met"),
        ("  soleus_r mean force where the spring acts, plain / spring",
         f"{c['soleus'][0]:.0f} / {c['soleus'][1]:.0f} N", "", "", "", ""),
    ]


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
    out = work / "so"
    return opensim_so(GAIT / "subject01.osim", RESERVES, GRF, IK, out, T0, T1), out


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


def activation_figure(ds, cmc, is_states, who, out_dir):
    """One panel per muscle: nmsim track's activation (or excitation, when CMC's file is
    its controls) against CMC's, in the motion's time. Returns the PNG's path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    var = "activation" if is_states else "excitation"
    muscles = [str(m) for m in ds.muscle.values]
    fig, axes = plt.subplots(3, 6, figsize=(18, 8), sharex=True, sharey=True)
    t = ds.time.values + T0
    for ax, mu in zip(axes.flat, muscles):
        lab = next(lb for lb in cmc.labels if lb == mu or lb == f"/forceset/{mu}/activation")
        win = (cmc.time >= T0) & (cmc.time <= T1)
        ax.plot(cmc.time[win], cmc.column(lab)[win], "C1-", lw=1.2, label=who)
        ax.plot(t, ds[var].sel(muscle=mu).values, "k-", lw=0.8, label="nmsim track")
        ax.set_title(mu, fontsize=9)
        ax.set_ylim(0, 1)
    for ax in axes[-1]:
        ax.set_xlabel("time, s")
    for ax in axes[:, 0]:
        ax.set_ylabel(var)
    axes.flat[0].legend(fontsize=8, loc="upper right")
    return _save(fig, f"Gait10dof18musc walk, 0.6-1.9 s: {var} per muscle, nmsim track (defaults) against {who}",
                 out_dir, "walking_activations.png", 90)


def _save(fig, title, out_dir, name, dpi):
    """``fig`` titled, laid out and written to ``out_dir / name`` (created), then closed: its path."""
    import matplotlib.pyplot as plt

    fig.suptitle(title)
    fig.tight_layout()
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / name
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


SWEEP = [(kp, kf, envelope, 0.0) for envelope in ("instantaneous", "reachable")
         for kp in (2500.0, 5000.0, 10000.0, 20000.0) for kf in (200.0, 400.0, 1000.0)]
#: ``--cover-sweep``: kp x kf x reserve_cover at the reachable force bounds.
COVER_SWEEP = [(kp, kf, "reachable", cover) for kp in (5000.0, 10000.0, 20000.0) for kf in (400.0, 1000.0)
               for cover in (0.0, 0.5, 1.0)]


def sweep_lines(cases=SWEEP) -> list[str]:
    """Track on the walk (0.6-1.9 s, loads and reserves, RRA's kinematics unfiltered) at each
    ``(kp, kf, force bounds, reserve_cover)`` of ``cases`` (kd = 2 sqrt(kp)): tracking RMS over
    0.65-1.9 s (the worst of each pair of coordinates, mrad; the pelvis translations in mm),
    residual RMS, the joint reserves' RMS (lowest-highest, N m) and QP fallbacks."""
    import nmsim

    _, model, loads = walk_case()
    groups = {"pelvis tilt": ("pelvis_tilt",), "pelvis tx, ty (mm)": ("pelvis_tx", "pelvis_ty"),
              "hips": ("hip_flexion_r", "hip_flexion_l"), "knees": ("knee_angle_r", "knee_angle_l"),
              "ankles": ("ankle_angle_r", "ankle_angle_l"), "lumbar": ("lumbar_extension",)}
    lines = ["| force bounds | kp, 1/s^2 | kf, 1/s | reserve_cover | " + " | ".join(groups)
             + " | FX, FY, MZ | joint reserves, N m | fallbacks |", "|---" * (7 + len(groups)) + "|"]
    for kp, kf, envelope, cover in cases:
        ds = nmsim.track(model, RRA, external_loads=loads, t_start=T0, t_end=T1, cutoff_hz=None, kp=kp,
                         kd=2.0 * kp ** 0.5, kf=kf, envelope=envelope, reserve_cover=cover)
        keep = ds.time.values + T0 >= 0.65
        err = ds.q.values[keep] - ds.q_des.values[keep]
        rms = dict(zip(map(str, ds.joint.values), 1e3 * np.sqrt(np.mean(err ** 2, axis=0))))
        cells = [f"{max(rms[c] for c in cs):.2f}" for cs in groups.values()]
        res = ", ".join(f"{np.sqrt(np.mean(ds.actuator_force.sel(actuator=a).values ** 2)):.2f}"
                        for a in ("FX", "FY", "MZ"))
        reserves = [str(a) for a in ds.actuator.values if str(a).endswith("_reserve") and "lumbar" not in str(a)]
        rr = np.sqrt(np.mean(ds.actuator_force.sel(actuator=reserves).values[keep] ** 2, axis=0))
        status = "" if ds.attrs["run_status"] == "completed" else " (" + ds.attrs["run_status"].split(":")[0] + ")"
        lines.append(f"| {envelope} | {kp:g} | {kf:g} | {cover:g} | " + " | ".join(cells) +
                     f" | {res} | {rr.min():.2f}-{rr.max():.2f} | {ds.attrs['qp_fallback_steps']}{status} |")
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cmc", action="store_true", help="also run OpenSim's CMC live (about 75 s)")
    ap.add_argument("--figures", default=None, metavar="DIR",
                    help="draw each muscle's activation, nmsim track against CMC, into DIR/walking_activations.png")
    ap.add_argument("--sweep", action="store_true", help="print the kp x kf x force-bounds sweep of the walk's "
                                                         "tracking and exit")
    ap.add_argument("--cover-sweep", action="store_true", help="print the kp x kf x reserve_cover sweep and exit")
    ap.add_argument("--reserve-cover", type=float, default=0.0, metavar="SHARE",
                    help="track's reserve_cover: the share of the muscles' torque shortfall the reserves take")
    ap.add_argument("--kp", type=float, default=None, help="track's kp (1/s^2; kd = 2 sqrt(kp)); default track's")
    ap.add_argument("--kf", type=float, default=None, help="track's kf (1/s); default track's")
    ap.add_argument("--spring", action="store_true", help="also track the ankle-spring variant "
                                                          "(subject01_metabolics_spring.osim) and compare")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore", UserWarning)         # RRA's repeated last row, said once per read

    import nmsim
    from nmsim.analysis.inverse_dynamics import sto_label
    from nmsim.io.opensim_files import read_sto

    if args.sweep or args.cover_sweep:
        for line in sweep_lines(COVER_SWEEP if args.cover_sweep else SWEEP):
            print(line, flush=True)
        return 0
    work = Path(tempfile.mkdtemp(prefix="nmsim-walking-"))
    shutil.copytree(GAIT, work / "gait")
    work = work / "gait"
    rows = []
    t = time.perf_counter()
    model, with_res, loads = walk_case()
    rows.append(("import subject01.osim (18 Millard muscles), read the reserves and loads",
                 f"{time.perf_counter() - t:.1f} s", "", "", "", ""))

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
    tk = dict(external_loads=loads, t_start=T0, t_end=T1, cutoff_hz=None, reserve_cover=args.reserve_cover)
    if args.kp is not None:
        tk.update(kp=args.kp, kd=2.0 * args.kp ** 0.5)
    if args.kf is not None:
        tk["kf"] = args.kf
    ds, lo, med = _timed(lambda: nmsim.track(with_res, RRA, **tk), args.repeats)
    per_s = med / (T1 - T0)
    gains = "" if args.kp is None and args.kf is None else f", kp {tk.get('kp', 'default')}, kf {tk.get('kf', 'default')}"
    rows.append((f"track 0.6-1.9 s, loads + reserves, reserve_cover {args.reserve_cover:g}{gains}", f"{lo / (T1 - T0) * 1e3:.0f} / {per_s * 1e3:.0f} ms per sim. s",
                 f"{cmc_s:.0f} s per sim. s" + ("" if args.cmc else " (README)"), f"{cmc_s / per_s:.0f}x", ">= 1000x",
                 "met" if cmc_s / per_s >= 1000 else "not met"))
    cmc_dir = work / "CMC" / "live" if args.cmc else GAIT / "CMC" / "reference"
    who = "CMC live" if args.cmc else "CMC ref."
    perr = read_sto(cmc_dir / "walk_subject_pErr.sto")
    err = ds.q.values - ds.q_des.values
    keep = ds.time.values + T0 >= 0.65
    for j, c in enumerate(ds.joint.values):
        lab = next((lb for lb in perr.labels if lb == str(c) or lb.endswith("/" + str(c))), None)
        ours = time_rms(ds.time.values[keep], err[keep, j])
        if lab is None:
            continue
        pe = perr.column(lab)
        win = (perr.time >= 0.65) & (perr.time <= T1)
        theirs = time_rms(perr.time[win], pe[win])
        unit = "mm" if model.coordinate_units[j] == "m" else "mrad"
        rows.append((f"  tracking RMS {c}", f"{ours * 1e3:.3f} {unit}", f"{theirs * 1e3:.3f} {unit} ({who})",
                     "", "<= CMC's", "met" if ours <= theirs else "not met"))
    force = read_sto(cmc_dir / "walk_subject_Actuation_force.sto")
    ref = read_sto(GAIT / "CMC" / "reference" / "walk_subject_Actuation_force.sto") if args.cmc else None
    t_req, req = required_residuals(with_res, loads)
    for k, a in enumerate(("FX", "FY", "MZ")):
        ours = time_rms(ds.time.values, ds.actuator_force.sel(actuator=a).values)
        win = (force.time >= T0) & (force.time <= T1)
        theirs = time_rms(force.time[win], force.column(a)[win])
        unit = "N m" if a == "MZ" else "N"
        extra = ""
        if ref is not None:
            rw = (ref.time >= T0) & (ref.time <= T1)
            extra = f"; the pipeline's reference run {time_rms(ref.time[rw], ref.column(a)[rw]):.2f}"
        rows.append((f"  residual RMS {a} (the kinematics' own, by ID: {time_rms(t_req, req[:, k]):.2f} {unit})",
                     f"{ours:.2f} {unit}", f"{theirs:.2f} {unit} ({who}{extra})", "", "<= CMC's",
                     "met" if ours <= theirs else "not met"))
    for a in ds.actuator.values:
        if str(a) in ("FX", "FY", "MZ"):
            continue
        ours = time_rms(ds.time.values[keep], ds.actuator_force.sel(actuator=a).values[keep])
        win = (force.time >= 0.65) & (force.time <= T1)
        lab = next((lb for lb in force.labels if lb == str(a) or lb.endswith("/" + str(a))), None)
        theirs = time_rms(force.time[win], force.column(lab)[win]) if lab else float("nan")
        over = int(ds.actuator_over_limit.sel(actuator=a).values.sum())
        rows.append((f"  reserve RMS {a}", f"{ours:.3f} N m ({over} ticks over 5 %)", f"{theirs:.3f} N m ({who})",
                     "", "", ""))
    clamped = int(((ds.step_flags.values & 512) > 0).sum())
    rows.append(("  ticks with a clamped envelope (fiber beyond vmax)", f"{clamped} of {ds.sizes['time']}", "", "", "",
                 ""))
    states = cmc_dir / "walk_subject_states.sto"   # read now: OpenSim 4.6 clobbers it at exit
    cmc_act = read_sto(states) if states.is_file() else None
    if cmc_act is not None:
        win = (cmc_act.time >= 0.65) & (cmc_act.time <= T1)
        rms = {str(mu): time_rms(cmc_act.time[win], np.interp(cmc_act.time[win], ds.time.values + T0,
                                                              ds.activation.sel(muscle=mu).values)
                                 - cmc_act.column(f"/forceset/{mu}/activation")[win])
               for mu in ds.muscle.values}
        worst = max(rms, key=rms.get)
        rows.append((f"  activation RMS nmsim - {who}, {len(rms)} muscles", f"median {np.median(list(rms.values())):.3f}, "
                     f"max {rms[worst]:.3f} ({worst})", "", "", "", ""))
    if args.spring:
        rows += spring_rows(ds, tk, args.figures)
    if args.figures:
        path = activation_figure(ds, cmc_act if cmc_act is not None else read_sto(
            cmc_dir / "walk_subject_controls.sto"), cmc_act is not None, who, Path(args.figures))
        print(f"figure: {path}")

    head = ("case", "nmsim (min / median)", "OpenSim", "ratio", "target", "met?")
    widths = [max(len(str(r[k])) for r in rows + [head]) for k in range(len(head))]
    print("| " + " | ".join(h.ljust(w) for h, w in zip(head, widths)) + " |")
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in rows:
        print("| " + " | ".join(str(x).ljust(w) for x, w in zip(r, widths)) + " |")


if __name__ == "__main__":
    main()
