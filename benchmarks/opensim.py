"""nmsim against OpenSim 4.6 on arm26, side by side: ``python -m benchmarks.opensim``.

Not part of the installed package (top-level ``benchmarks/``). In ONE process
on one machine it runs, on OpenSim's own arm26 example files
(``/work/shared/opensim/arm26``, ``NMSIM_OPENSIM_ARM26`` overrides):

1. OpenSim's Static Optimization (AnalyzeTool, the shipped
   ``static_optimization_test/`` setup, 0.25-0.75 s, 61 frames) on a copy in a
   temporary folder, every ``<minimum_activation>``/``<min_control>`` of the
   model raised to 0.01 (OpenSim 4.6 refuses lower values), ``--so-reps`` times;
2. OpenSim's CMC (CMCTool, the shipped tutorial setup: tasks, reserve
   actuators, kp = 100, kv = 20) on a copy, ``--cmc-reps`` times; its
   ``states.sto`` is read in-process right after ``run()`` (at interpreter
   exit OpenSim 4.6 writes an empty header over the file's first bytes);
3. :func:`nmsim.static_optimization` on the same motion and frames, and
4. :func:`nmsim.track` on the CMC motion (0-1 s), each once to warm up, then
   ``--reps`` times.

It prints one table: wall time (min and median of the repeats) per frame (SO)
and per simulated second (CMC, track), the speed ratios, the tracking error
against the filtered IK motion (OpenSim's 6 Hz IIR,
:class:`~nmsim.control.trajectory.MeasuredTrajectory`) per coordinate for CMC
and nmsim over CMC's output span, and the per-muscle activation differences
(nmsim SO vs OpenSim SO at the same frames, nmsim track vs CMC at CMC's
times). ``--figures DIR`` also draws the overlays (coordinates, activations,
forces with nmsim's envelope ``force_min..force_max``) as
``DIR/opensim_*.png``. ``--sweep`` prints the kp/kd/kf sweep of
docs/opensim.md instead. The numbers of docs/opensim.md come from one run.
"""

from __future__ import annotations

import os
import sys

if __name__ == "opensim":   # pragma: no cover - benchmarks/ put on sys.path (tests/test_benchmarks.py
    # does) would make this file shadow the real OpenSim: hand the real one over instead
    import importlib.machinery
    import importlib.util

    _here = os.path.dirname(os.path.abspath(__file__))
    _spec = importlib.machinery.PathFinder.find_spec(
        "opensim", [p for p in sys.path if os.path.abspath(p or os.curdir) != _here])
    if _spec is None:
        raise ImportError("the real opensim package is not installed (this is benchmarks/opensim.py)")
    _real = importlib.util.module_from_spec(_spec)
    sys.modules["opensim"] = _real
    _spec.loader.exec_module(_real)

import argparse
import re
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

MUSCLES = ("TRIlong", "TRIlat", "TRImed", "BIClong", "BICshort", "BRA")
COORDS = ("r_shoulder_elev", "r_elbow_flex")
ARM26 = Path(os.environ.get("NMSIM_OPENSIM_ARM26", "/work/shared/opensim/arm26"))
SO_DIR = ARM26 / "static_optimization_test"
CMC_FILES = ("arm26.osim", "arm26_InverseKinematics.mot", "arm26_Setup_ComputedMuscleControl.xml",
             "arm26_ComputedMuscleControl_Tasks.xml", "arm26_Reserve_Actuators.xml")
#: OpenSim 4.6 refuses a Thelen2003 minimum activation below this.
MIN_ACTIVATION = 0.01
#: Targets of issue 10 (reported, met or not).
TARGET_TRACK_SPEEDUP = 1000.0
TARGET_SO_SPEEDUP = 100.0
TARGET_SO_ACTIVATION_RMS = 0.02


def load_info() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"


class _Quiet:
    """Send file descriptors 1 and 2 to /dev/null for a block: OpenSim's tools print
    pages from C++ whatever its Logger level, which would bury the table."""

    def __enter__(self):
        sys.stdout.flush()
        sys.stderr.flush()
        self._saved = [os.dup(1), os.dup(2)]
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 1)
        os.dup2(null, 2)
        os.close(null)

    def __exit__(self, *exc):
        for fd, saved in zip((1, 2), self._saved):
            os.dup2(saved, fd)
            os.close(saved)
        return False


def _osim():
    import opensim as osim

    osim.Logger.setLevelString("error")
    return osim


def _table(path):
    """``(time, labels, data)`` of a storage file read by opensim.TimeSeriesTable."""
    osim = _osim()
    tb = osim.TimeSeriesTable(str(path))
    labels = list(tb.getColumnLabels())
    t = np.array(list(tb.getIndependentColumn()))
    data = np.array([[tb.getDependentColumnAtIndex(j)[i] for j in range(len(labels))]
                     for i in range(tb.getNumRows())]).reshape(len(t), len(labels))
    return t, labels, data


def _cmc_states(path):
    """CMC's states file, read as generate.py reads it (label row re-joined if split)."""
    lines = Path(path).read_text().split("\n")
    i = lines.index("endheader") + 1
    label_lines = []
    while True:
        try:
            [float(x) for x in lines[i].split()]
            break
        except ValueError:
            label_lines.append(lines[i])
            i += 1
    labels = [x.strip() for x in "\t".join(label_lines).split("\t") if x.strip()]
    data = np.loadtxt([ln for ln in lines[i:] if ln.strip()])
    return data[:, 0], labels[1:], data[:, 1:]


# ------------------------------------------------------------------ OpenSim
def run_opensim_so(work, reps):
    """OpenSim's Static Optimization ``reps`` times; walls (s), times, activations, forces."""
    osim = _osim()
    wd = Path(work) / "so"
    shutil.copytree(SO_DIR, wd)
    model = wd / "arm26.osim"
    text = model.read_text()
    text = re.sub(r"<minimum_activation>\s*[-0-9.eE+]+\s*</minimum_activation>",
                  f"<minimum_activation>{MIN_ACTIVATION}</minimum_activation>", text)
    text = re.sub(r"<min_control>\s*[-0-9.eE+]+\s*</min_control>", f"<min_control>{MIN_ACTIVATION}</min_control>", text)
    model.write_text(text)
    walls = []
    cwd = os.getcwd()
    os.chdir(wd)
    try:
        for rep in range(reps):
            tool = osim.AnalyzeTool("arm26_Setup_StaticOptimization.xml")
            tool.setName(f"rep{rep}")
            w = time.perf_counter()
            tool.run()
            walls.append(time.perf_counter() - w)
    finally:
        os.chdir(cwd)
    t, la, A = _table(wd / "Results" / f"rep{reps - 1}_StaticOptimization_activation.sto")
    _, lf, F = _table(wd / "Results" / f"rep{reps - 1}_StaticOptimization_force.sto")
    return {"walls": walls, "time": t, "activation": A[:, [la.index(k) for k in MUSCLES]],
            "force": F[:, [lf.index(k) for k in MUSCLES]]}


def run_opensim_cmc(work, reps):
    """OpenSim's CMC ``reps`` times; walls (s), times, q, activations, excitations, forces."""
    osim = _osim()
    out = {"walls": []}
    for rep in range(reps):
        wd = Path(work) / f"cmc{rep}"
        wd.mkdir()
        for f in CMC_FILES:
            shutil.copy(ARM26 / f, wd)
        cwd = os.getcwd()
        os.chdir(wd)
        try:
            tool = osim.CMCTool("arm26_Setup_ComputedMuscleControl.xml")
            tool.setName("cmc")
            tool.setResultsDir("Results")
            w = time.perf_counter()
            ok = tool.run()
            out["walls"].append(time.perf_counter() - w)
        finally:
            os.chdir(cwd)
        if not ok:
            raise RuntimeError(f"OpenSim CMC failed (run {rep})")
        R = wd / "Results"
        t, lab, S = _cmc_states(R / "cmc_states.sto")   # now, before interpreter exit spoils the header
        tc, lc, C = _table(R / "cmc_controls.sto")
        tf, lf, F = _table(R / "cmc_Actuation_force.sto")
    jq = [next(i for i, s in enumerate(lab) if s.endswith(f"/{c}/value")) for c in COORDS]
    out.update(time=t, q=S[:, jq], activation=S[:, [lab.index(f"/forceset/{k}/activation") for k in MUSCLES]],
               excitation=np.column_stack([np.interp(t, tc, C[:, lc.index(k)]) for k in MUSCLES]),
               force=np.column_stack([np.interp(t, tf, F[:, lf.index(k)]) for k in MUSCLES]))
    return out


# ------------------------------------------------------------------ nmsim
def _repeat(fn, reps):
    fn()   # warm-up: compiled code loaded, caches filled
    walls, result = [], None
    for _ in range(reps):
        w = time.perf_counter()
        result = fn()
        walls.append(time.perf_counter() - w)
    return walls, result


def run_nmsim_so(reps, model):
    """``(walls, last result)`` of nmsim.static_optimization; the model is loaded
    once outside the timing, as OpenSim's AnalyzeTool loads it in its constructor."""
    import nmsim

    if not hasattr(nmsim, "static_optimization"):   # HOOK: nmsim.static_optimization not available
        return None
    return _repeat(lambda: nmsim.static_optimization(model, SO_DIR / "arm26_InverseKinematics.mot",
                                                     t_start=0.25, t_end=0.75), reps)


def run_nmsim_track(reps, model, **gains):
    """``(walls, last result)`` of nmsim.track on the CMC motion; model loaded once, as CMCTool does."""
    import nmsim

    return _repeat(lambda: nmsim.track(model, ARM26 / "arm26_InverseKinematics.mot", **gains), reps)


# ------------------------------------------------------------------ comparison
def _rms(x, axis=0):
    return np.sqrt(np.mean(np.square(x), axis=axis))


def compare(so, cmc, nso, ntr):
    """Every number of the table, from the runs (dicts; None for a run not made)."""
    from nmsim.control.trajectory import MeasuredTrajectory

    r = {}
    if so is not None:
        r["so_ms_per_frame"] = [1e3 * w / so["time"].size for w in so["walls"]]
    if nso is not None:
        walls, ds = nso
        r["nso_ms_per_frame"] = [1e3 * w / ds.sizes["time"] for w in walls]
        r["nso_kernel_ms_per_frame"] = 1e3 * float(ds.attrs["kernel_time_s"]) / ds.sizes["time"]
        if so is not None:
            a = ds.activation.values
            t_ok = np.abs(ds.time.values - so["time"]).max() if a.shape[0] == so["time"].size else np.inf
            if t_ok > 1e-5:
                a = np.column_stack([np.interp(so["time"], ds.time.values, a[:, k]) for k in range(a.shape[1])])
            d = a - so["activation"]
            r["so_da_rms"], r["so_da_max"] = _rms(d), np.abs(d).max(axis=0)
    if cmc is not None:
        span = cmc["time"][-1] - cmc["time"][0]
        r["cmc_s_per_s"] = [w / span for w in cmc["walls"]]
        r["cmc_span"] = (cmc["time"][0], cmc["time"][-1])
        ik = MeasuredTrajectory.from_file(ARM26 / "arm26_InverseKinematics.mot", "arm26")
        e = cmc["q"] - ik.evaluate(cmc["time"])[0]
        r["cmc_err_max"], r["cmc_err_rms"] = np.abs(e).max(axis=0), _rms(e)
    if ntr is not None:
        walls, ds = ntr
        r["track_ms_per_s"] = [1e3 * w / float(ds.attrs["t_end"] - ds.attrs["t_start"]) for w in walls]
        r["track_kernel_ms_per_s"] = 1e3 * float(ds.attrs["wall_time_s"]) / float(ds.attrs["t_end"] - ds.attrs["t_start"])
        t = ds.time.values + float(ds.attrs["time_offset_s"])
        e = ds.q.values - ds.q_des.values
        r["track_err_max_all"], r["track_err_rms_all"] = np.abs(e).max(axis=0), _rms(e)
        lo, hi = r.get("cmc_span", (t[0], t[-1]))
        inside = (t >= lo - 1e-9) & (t <= hi + 1e-9)
        r["track_err_max"], r["track_err_rms"] = np.abs(e[inside]).max(axis=0), _rms(e[inside])
        r["track_fallbacks"] = int(ds.attrs["qp_fallback_steps"])
        if cmc is not None:
            a = np.column_stack([np.interp(cmc["time"], t, ds.activation.values[:, k]) for k in range(len(MUSCLES))])
            d = a - cmc["activation"]
            r["track_da_rms"], r["track_da_max"] = _rms(d), np.abs(d).max(axis=0)
    return r


def _t(values, unit, scale=1.0):
    if not values:
        return "n/a"
    v = [x * scale for x in values]
    return f"{min(v):.4g} / {statistics.median(v):.4g} {unit}"


def table_lines(r) -> list[str]:
    """The one table (markdown) of the benchmark."""
    rows = [("quantity", "OpenSim 4.6", "nmsim", "ratio or difference", "target")]

    def ratio(a, b):
        return f"{statistics.median(a) / statistics.median(b):.0f}x faster (median), " \
               f"{min(a) / min(b):.0f}x (min)" if a and b else "n/a"

    so, nso = r.get("so_ms_per_frame", []), r.get("nso_ms_per_frame", [])
    so_met = bool(so and nso and statistics.median(so) / statistics.median(nso) >= TARGET_SO_SPEEDUP)
    rows.append(("SO (its own motion, 0.25-0.75 s) wall per frame, min / median", _t(so, "ms"), _t(nso, "ms") if nso else "HOOK: not run",
                 ratio(so, nso), f">= {TARGET_SO_SPEEDUP:.0f}x: {'met' if so_met else 'not met'}"))
    cmc, trk = r.get("cmc_s_per_s", []), r.get("track_ms_per_s", [])
    trk_s = [x / 1e3 for x in trk]
    sp_met = bool(cmc and trk and statistics.median(cmc) / statistics.median(trk_s) >= TARGET_TRACK_SPEEDUP)
    rows.append(("CMC / track (CMC motion) wall per simulated s, min / median", _t(cmc, "s"), _t(trk, "ms"),
                 ratio(cmc, trk_s), f">= {TARGET_TRACK_SPEEDUP:.0f}x: {'met' if sp_met else 'not met'}"))
    if "nso_kernel_ms_per_frame" in r or "track_kernel_ms_per_s" in r:
        k_so, k_tr = r.get("nso_kernel_ms_per_frame", np.nan), r.get("track_kernel_ms_per_s", np.nan)
        rows.append(("nmsim compiled part only (last run): SO per frame / track per simulated s", "",
                     f"{1e3 * k_so:.3g} us / {k_tr:.3g} ms",
                     f"{statistics.median(so) / k_so:.0f}x / {statistics.median(cmc) * 1e3 / k_tr:.0f}x"
                     if so and cmc else "n/a", "(for scale, not the target)"))
    if "cmc_err_max" in r or "track_err_max" in r:
        lo, hi = r.get("cmc_span", (np.nan, np.nan))
        for k, c in enumerate(COORDS):
            cm, cr_ = r.get("cmc_err_max", [np.nan] * 2)[k], r.get("cmc_err_rms", [np.nan] * 2)[k]
            tm, tr_ = r.get("track_err_max", [np.nan] * 2)[k], r.get("track_err_rms", [np.nan] * 2)[k]
            met = "met" if tr_ <= cr_ else "not met"
            rows.append((f"tracking error {c} vs filtered IK ({lo:.2f}-{hi:.2f} s), max / RMS",
                         f"{1e3 * cm:.2f} / {1e3 * cr_:.2f} mrad", f"{1e3 * tm:.2f} / {1e3 * tr_:.2f} mrad",
                         f"RMS ratio nmsim/CMC {tr_ / cr_:.2f}", f"RMS <= CMC's: {met}"))
    for k, m in enumerate(MUSCLES):
        if "so_da_rms" in r:
            met = "met" if r["so_da_rms"][k] <= TARGET_SO_ACTIVATION_RMS else "not met"
            rows.append((f"activation {m}: nmsim SO - OpenSim SO, RMS / max", "", "",
                         f"{r['so_da_rms'][k]:.4f} / {r['so_da_max'][k]:.4f}",
                         f"RMS <= {TARGET_SO_ACTIVATION_RMS}: {met}"))
    for k, m in enumerate(MUSCLES):
        if "track_da_rms" in r:
            rows.append((f"activation {m}: nmsim track - CMC, RMS / max", "", "",
                         f"{r['track_da_rms'][k]:.4f} / {r['track_da_max'][k]:.4f}", ""))
    w = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = ["| " + " | ".join(c.ljust(w[i]) for i, c in enumerate(row)) + " |" for row in rows]
    lines.insert(1, "|" + "|".join("-" * (x + 2) for x in w) + "|")
    return lines


# ------------------------------------------------------------------ figures
def figures(out_dir, so, cmc, nso, ntr):
    """In ``out_dir``: ``opensim_coordinates.png`` (CMC motion), ``opensim_activations.png`` and
    ``opensim_forces.png`` (CMC vs nmsim track), ``opensim_so_activations.png`` and
    ``opensim_so_forces.png`` (the SO example's own motion: OpenSim SO vs nmsim SO)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nmsim.control.trajectory import MeasuredTrajectory
    from nmsim.io.opensim_files import read_motion

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    mot = ARM26 / "arm26_InverseKinematics.mot"
    raw = read_motion(mot, "arm26")
    ik = MeasuredTrajectory.from_file(mot, "arm26")
    tt = np.linspace(0.0, 1.0, 1001)
    qf = ik.evaluate(tt)[0]
    ds = ntr[1] if ntr is not None else None
    t_tr = ds.time.values + float(ds.attrs["time_offset_s"]) if ds is not None else None
    paths = []

    fig, ax = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    for k, c in enumerate(COORDS):
        ax[0, k].plot(raw.time, np.degrees(raw.q.values[:, k]), ".", ms=3, color="0.6", label="IK (raw)")
        ax[0, k].plot(tt, np.degrees(qf[:, k]), "k-", lw=1, label="IK, 6 Hz")
        if cmc is not None:
            ax[0, k].plot(cmc["time"], np.degrees(cmc["q"][:, k]), "C0--", label="OpenSim CMC")
            ax[1, k].plot(cmc["time"], 1e3 * (cmc["q"][:, k] - ik.evaluate(cmc["time"])[0][:, k]), "C0", label="CMC")
        if ds is not None:
            ax[0, k].plot(t_tr, np.degrees(ds.q.values[:, k]), "C3:", label="nmsim track")
            ax[1, k].plot(t_tr, 1e3 * (ds.q.values[:, k] - ds.q_des.values[:, k]), "C3", label="nmsim track")
        ax[0, k].set_title(c)
        ax[0, k].set_ylabel("angle, deg")
        ax[1, k].set_ylabel("q - IK (6 Hz), mrad")
        ax[1, k].set_xlabel("time, s")
        ax[1, k].axhline(0, color="0.8", lw=0.5)
    ax[0, 1].legend(fontsize=8)
    ax[1, 1].legend(fontsize=8)
    fig.tight_layout()
    paths.append(out_dir / "opensim_coordinates.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    def muscles_figure(name, title, ylabel, curves, envelope=None):
        """One panel per muscle: ``curves`` = [(time, values (n, 6), style, label)],
        ``envelope`` = (time, force_min, force_max) shaded."""
        fig, ax = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
        for k, m in enumerate(MUSCLES):
            a = ax.flat[k]
            if envelope is not None:
                t, lo, hi = envelope
                a.fill_between(t, lo[:, k], hi[:, k], color="C3", alpha=0.12, lw=0,
                               label="nmsim force_min..force_max")
            for t, values, style, label in curves:
                a.plot(t, values[:, k], style, lw=1, ms=2.5, label=label)
            a.set_title(m)
            a.set_ylabel(ylabel)
            if envelope is not None:   # the envelope reaches thousands of N: keep the forces readable
                a.set_ylim(0, 1.6 * max(np.nanmax(v[:, k]) for _, v, _, _ in curves) + 1.0)
        for a in ax[1]:
            a.set_xlabel("time, s")
        ax.flat[0].legend(fontsize=7)
        fig.suptitle(title, fontsize=10)
        fig.tight_layout()
        paths.append(out_dir / name)
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)

    for var, ylabel in (("activation", "activation"), ("force", "force, N")):
        curves = []
        if ds is not None:
            curves.append((t_tr, ds[var].values, "C3-", "nmsim track"))
        if cmc is not None:
            curves.append((cmc["time"], cmc[var], "C0--", "OpenSim CMC"))
        env = (t_tr, ds.force_min.values, ds.force_max.values) if var == "force" and ds is not None else None
        if curves:
            muscles_figure(f"opensim_{var}s.png", f"CMC motion (arm26_InverseKinematics.mot): {var}", ylabel,
                           curves, env)
        curves = []
        if so is not None:
            curves.append((so["time"], so[var], "C2o", "OpenSim SO"))
        if nso is not None:
            curves.append((nso[1].time.values, nso[1][var].values, "k-", "nmsim SO"))
        env = ((nso[1].time.values, nso[1].force_min.values, nso[1].force_max.values)
               if var == "force" and nso is not None else None)
        if curves:
            muscles_figure(f"opensim_so_{var}s.png", f"Static Optimization motion (static_optimization_test/): {var}",
                           ylabel, curves, env)
    return paths


# ------------------------------------------------------------------ gain sweep
SWEEP_KP = (900.0, 2500.0, 5000.0, 10000.0, 20000.0)
SWEEP_KF = (30.0, 200.0, 400.0, 1000.0)


def sweep_lines(envelopes=("instantaneous", "reachable")) -> list[str]:
    """kp x kf (kd = 2 sqrt(kp): critical damping of the outer loop) x the QP's force
    bounds on the arm26 IK motion: max and RMS error (mrad) and QP fallbacks."""
    import nmsim

    mot = ARM26 / "arm26_InverseKinematics.mot"
    nmsim.track("arm26", mot)   # warm-up
    lines = ["| force bounds | kp, 1/s^2 | kd, 1/s | kf, 1/s | max elbow, mrad | RMS elbow, mrad | "
             "max shoulder, mrad | RMS shoulder, mrad | fallbacks | wall, ms |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for envelope in envelopes:
        for kp in SWEEP_KP:
            kd = 2.0 * np.sqrt(kp)
            for kf in SWEEP_KF:
                w = time.perf_counter()
                ds = nmsim.track("arm26", mot, kp=kp, kd=kd, kf=kf, envelope=envelope)
                w = time.perf_counter() - w
                e = np.abs(ds.q.values - ds.q_des.values)
                rms = _rms(e)
                lines.append(f"| {envelope} | {kp:g} | {kd:g} | {kf:g} | {1e3 * e[:, 1].max():.2f} | "
                             f"{1e3 * rms[1]:.2f} | {1e3 * e[:, 0].max():.2f} | {1e3 * rms[0]:.2f} | "
                             f"{ds.attrs['qp_fallback_steps']} | {1e3 * w:.0f} |")
    return lines


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--reps", type=int, default=30, help="timed repeats of each nmsim run after one warm-up")
    p.add_argument("--so-reps", type=int, default=5, help="runs of OpenSim's Static Optimization")
    p.add_argument("--cmc-reps", type=int, default=2, help="runs of OpenSim's CMC (about 25 s each)")
    p.add_argument("--figures", default=None, metavar="DIR", help="draw the overlays into DIR/opensim_*.png")
    p.add_argument("--sweep", action="store_true", help="print the kp/kd/kf sweep of nmsim track and exit")
    a = p.parse_args(argv)
    if a.sweep:
        print(load_info())
        for line in sweep_lines():
            print(line)
        print(load_info())
        return 0
    print(f"nmsim vs OpenSim 4.6 on arm26 ({ARM26}); before: {load_info()}", flush=True)
    with tempfile.TemporaryDirectory(prefix="nmsim-osim-") as work, _Quiet():
        so = run_opensim_so(work, a.so_reps)
        cmc = run_opensim_cmc(work, a.cmc_reps)
    import nmsim

    model = nmsim.load_model("arm26")
    nso = run_nmsim_so(a.reps, model)
    ntr = run_nmsim_track(a.reps, model)
    print(f"after: {load_info()}; repeats: OpenSim SO {a.so_reps}, CMC {a.cmc_reps}, nmsim {a.reps} "
          f"after one warm-up")
    if nso is None:
        print("HOOK: nmsim.static_optimization is not available: its rows are empty")
    r = compare(so, cmc, nso, ntr)
    for line in table_lines(r):
        print(line)
    e, s = r["track_err_max_all"], r["track_err_rms_all"]
    print(f"nmsim track over its whole 0-1 s: max {1e3 * e[0]:.2f} / {1e3 * e[1]:.2f} mrad, RMS "
          f"{1e3 * s[0]:.2f} / {1e3 * s[1]:.2f} mrad ({', '.join(COORDS)}); QP fallbacks {r['track_fallbacks']}")
    if a.figures:
        for path in figures(a.figures, so, cmc, nso, ntr):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
