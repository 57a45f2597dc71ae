"""Motor-control experiments on the closed loop, as claims with figures (docs/experiments.md).

- :func:`curl_field`: reaches to 8 targets in a velocity-dependent curl field
  (Shadmehr and Mussa-Ivaldi 1994, ``F = B v``, ``B = [[0, 13], [-13, 0]]`` N s/m), at
  several field strengths: the hand paths bow in the field's direction, and the peak
  perpendicular deviation grows with ``|B|``.
- :func:`noise`: a reach under signal-dependent motor noise (Harris and Wolpert 1998,
  SD = k u) over many seeds at several durations: the endpoints' covariance ellipse
  (van Beers et al. 2004) grows with the movement's speed.

Each returns a summary dict (also written as ``summary.json`` with ``out=``, next to
its figures); ``nmsim experiment NAME --out DIR`` runs one.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from nmsim.control.reaching import point_path
from nmsim.simulation.settings import KD_DEFAULT, KP_DEFAULT

#: arm26's hand point: in r_ulna_radius_hand, the radius styloid's distance below the
#: elbow (arm26.osim's marker r_radius_styloid, its y), on the forearm's long axis, m.
ARM26_HAND = ("r_ulna_radius_hand", (0.0, -0.23559, 0.0))
#: The posture at the centre of the targets, rad: shoulder -0.2, elbow 1.3 (the hand in
#: front of the waist). Every 10-cm reach from here is within the muscles' reach at
#: 0.5 s (no activation clipped, no QP fallback); from shoulder 0.5, elbow 1.5 the
#: stretched TRIlong's passive force leaves the shoulder flexors short of holding the arm.
ARM26_CENTRE = (-0.2, 1.3)
#: The force-loop gain of the experiments, 1/s (the paper's 10 lags a 0.5-s reach; arm3's
#: docs use 40).
KF_EXPERIMENTS = 40.0
#: Shadmehr and Mussa-Ivaldi's (1994) curl field, N s/m.
CURL_B = ((0.0, 13.0), (-13.0, 0.0))


def _targets(n, distance):
    th = 2 * np.pi * np.arange(n) / n
    return th, distance * np.stack([np.cos(th), np.sin(th)], -1)


def _write_summary(out, summary):
    from nmsim.io.safety import atomic_write

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "summary.json"
    text = json.dumps(summary, indent=1, sort_keys=True) + "\n"
    atomic_write(path, lambda tmp: Path(tmp).write_text(text), force=True)
    return path


def _reach_batch(model, reaches, criterion, options, progress, kf=KF_EXPERIMENTS, kp=KP_DEFAULT, kd=KD_DEFAULT):
    """One batch of the reaches (each one's inverse kinematics once) with per-run options."""
    from nmsim.simulation.batch import simulate_batch

    motions = {}
    runs = []
    for r, opts in zip(reaches, options):
        if r not in motions:
            motions[r] = r.trajectory(model)
        runs.append({"trajectory": motions[r], **opts})
    return simulate_batch(runs, model=model, criterion=criterion, duration=reaches[0].duration, kf=kf, kp=kp,
                          kd=kd, progress=progress, variables=("q", "qdot", "activation", "excitation"))


def curl_field(model="arm26", *, scales=(0.0, 0.5, 1.0, 2.0), n_targets=8, distance=0.1, move_time=0.5,
               hold_time=0.3, criterion=27, kp=KP_DEFAULT, kd=KD_DEFAULT, kf=KF_EXPERIMENTS, out=None,
               progress=False) -> dict:
    """Reaches of ``distance`` m from :data:`ARM26_CENTRE` to ``n_targets`` targets in
    ``move_time`` s, in the curl field ``scale x`` :data:`CURL_B` (``scale`` 0: no field).

    For each reach, the hand's signed perpendicular deviation from the straight line,
    positive in the direction the field pushes a hand moving toward the target (90 deg
    clockwise of it), and its peak (the largest |deviation|, with its sign); the
    field-induced deviation is the same less the no-field reach's to that target (the
    cascade's own path is not straight either). Summary: per field strength ``|B|``
    (N s/m), the mean and largest peak deviation and the field-induced one's mean and
    smallest (mm), whether every path bows in the field's direction and whether the
    deviation grows with ``|B|``. The outer-loop gains ``kp`` (1/s^2) and ``kd`` (1/s)
    default to :func:`nmsim.simulate`'s, ``kf`` (1/s) to :data:`KF_EXPERIMENTS`."""
    from nmsim.control.reaching import HandReach
    from nmsim.models.loader import load_model
    from nmsim.simulation.perturbation import ForceField

    m = load_model(model)
    frame, point = ARM26_HAND
    th, disp = _targets(n_targets, distance)
    reaches, opts, keys = [], [], []
    for s in scales:
        for i in range(n_targets):
            reaches.append(HandReach(frame, ARM26_CENTRE, disp[i], point=point, move_time=move_time,
                                     hold_time=hold_time))
            B = np.asarray(CURL_B) * s
            opts.append({"perturbation": ForceField(frame, B, point=point)} if s else {})
            keys.append((s, i))
    ds = _reach_batch(m, reaches, criterion, opts, progress, kf=kf, kp=kp, kd=kd)
    x = point_path(m, frame, point, ds.q.values)
    normal = np.stack([np.sin(th), -np.cos(th)], -1)        # the field's push at a velocity toward the target
    dev = np.einsum("rtc,rc->rt", x[:, :, :2] - x[:, :1, :2], normal[[i for _, i in keys]])   # m, per tick
    null = {i: dev[r] for r, (s, i) in enumerate(keys) if s == 0}

    def signed_peak(d):
        return float(d[int(np.nanargmax(np.abs(d)))])
    peaks = np.array([[signed_peak(dev[keys.index((s, i))]) for i in range(n_targets)] for s in scales])
    rows = []
    for a, s in enumerate(scales):
        row = {"B_N_s_per_m": 13.0 * s, "peak_deviation_mean_mm": 1e3 * float(np.mean(peaks[a])),
               "peak_deviation_max_mm": 1e3 * float(np.max(np.abs(peaks[a])))}
        if 0.0 in scales and s:
            induced = np.array([signed_peak(dev[keys.index((s, i))] - null[i]) for i in range(n_targets)])
            row.update(field_induced_mean_mm=1e3 * float(induced.mean()), field_induced_min_mm=1e3 * float(induced.min()),
                       bows_with_field=bool(np.all(induced > 0)))
        rows.append(row)
    induced_means = [r["field_induced_mean_mm"] for r in rows if "field_induced_mean_mm" in r]
    summary = {"experiment": "curl-field", "model": m.name, "criterion": str(criterion), "targets": n_targets,
               "distance_m": distance, "move_time_s": move_time, "kf_per_s": kf, "kp_per_s2": kp, "kd_per_s": kd,
               "field": "B = scale x [[0, 13], [-13, 0]] N s/m at the hand",
               "deviation": "signed, perpendicular to the straight path, positive in the field's push (90 deg "
                            "clockwise of the target's direction); field-induced: less the no-field path's",
               "table": rows, "all_runs_completed": bool(np.all(ds.run_status.values == "completed")),
               "every_path_bows_with_field": all(r.get("bows_with_field", True) for r in rows),
               "deviation_grows_with_B": bool(len(induced_means) > 1 and np.all(np.diff(induced_means) > 0)),
               "peaks_mm": (1e3 * peaks).round(3).tolist()}
    if out is not None:
        _write_summary(out, summary)
        _curl_figure(x, keys, scales, disp, ds.time.values, move_time, Path(out) / "curl_field.png")
    summary["_paths"] = x
    return summary


def _curl_figure(x, keys, scales, targets, time, move_time, path):
    """Hand paths as in Shadmehr and Mussa-Ivaldi's (1994) Fig. 10: one panel per field
    strength (none, 13 and 26 N s/m where run), the targets and the straight paths dotted."""
    from matplotlib.figure import Figure

    from nmsim.plots.style import save_figure

    shown = [s for s in scales if s in (0.0, 1.0, 2.0)] or list(scales)[:3]
    fig = Figure(figsize=(4.0 * len(shown), 4.2), constrained_layout=True)
    axes = fig.subplots(1, len(shown), squeeze=False)[0]
    moving = time <= move_time + 0.1
    for ax, s in zip(axes, shown):
        for r, (sr, i) in enumerate(keys):
            if sr != s:
                continue
            p = 1e2 * (x[r] - x[r, 0])
            ax.plot([0, 1e2 * targets[i, 0]], [0, 1e2 * targets[i, 1]], ":", color="0.5", lw=0.8)
            ax.plot(1e2 * targets[i, 0], 1e2 * targets[i, 1], "o", ms=9, mfc="none", color="0.3")
            ax.plot(p[moving, 0], p[moving, 1], lw=1.4, color="C0" if s == 0 else "C3")
        ax.set_aspect("equal")
        ax.set_xlabel("hand x (cm)")
        ax.set_ylabel("hand y (cm)")
        ax.set_title("no field" if s == 0 else f"curl field, |B| = {13 * s:g} N s/m")
    return save_figure(fig, path, force=True)


def endpoint_ellipse(xy) -> dict:
    """The covariance (2, 2) m^2 of endpoints ``xy`` (n, 2) m and its 1-SD ellipse: the
    semi-axes (m), the major axis's angle (rad) and its area ``pi sqrt(det C)`` (m^2)."""
    C = np.cov(np.asarray(xy).T)
    w, V = np.linalg.eigh(C)
    return {"cov_m2": C.tolist(), "semi_axes_m": np.sqrt(np.maximum(w[::-1], 0)).tolist(),
            "angle_rad": float(math.atan2(V[1, 1], V[0, 1])), "area_m2": float(math.pi * math.sqrt(max(np.linalg.det(C), 0)))}


def noise(model="arm26", *, durations=(0.3, 0.5, 0.8), n_seeds=100, k=0.2, distance=0.1, angle=0.25 * math.pi,
          hold_time=0.0, criterion=27, kf=KF_EXPERIMENTS, out=None, progress=False) -> dict:
    """``n_seeds`` reaches of ``distance`` m from :data:`ARM26_CENTRE` in the direction
    ``angle`` (rad), under motor noise SD = ``k`` u, for each movement time of
    ``durations`` (s). The endpoint is the hand at the end of the movement; summary: its
    covariance ellipse per duration (area mm^2; the figure's endpoints are drawn from the
    target) and whether the area shrinks as the movement slows (grows with speed)."""
    from nmsim.control.reaching import HandReach
    from nmsim.models.loader import load_model

    m = load_model(model)
    frame, point = ARM26_HAND
    d = distance * np.array([math.cos(angle), math.sin(angle)])
    rows, ends = [], {}
    for T in durations:
        r = HandReach(frame, ARM26_CENTRE, d, point=point, move_time=T, hold_time=hold_time)
        ds = _reach_batch(m, [r] * n_seeds, criterion, [{"motor_noise": k, "seed": s} for s in range(n_seeds)],
                          progress, kf=kf)
        x = point_path(m, frame, point, ds.q.values[:, -1])[:, :2]
        e = endpoint_ellipse(x)
        ends[T] = x - (m.point_position(np.array(ARM26_CENTRE), frame, point)[:2] + d)    # from the target
        rows.append({"move_time_s": T, "peak_speed_m_per_s": 1.875 * distance / T, "area_mm2": 1e6 * e["area_m2"],
                     "semi_axes_mm": [1e3 * a for a in e["semi_axes_m"]], "angle_deg": math.degrees(e["angle_rad"]),
                     "completed": int(np.sum(ds.run_status.values == "completed"))})
    areas = [r["area_mm2"] for r in rows]
    summary = {"experiment": "noise", "model": m.name, "criterion": str(criterion), "seeds": n_seeds,
               "motor_noise_k": k, "distance_m": distance, "angle_deg": math.degrees(angle), "table": rows,
               "area_grows_with_speed": bool(np.all(np.diff(areas) < 0))}
    if out is not None:
        _write_summary(out, summary)
        _noise_figure(ends, Path(out) / "noise_endpoints.png")
    summary["_endpoints"] = ends
    return summary


def _noise_figure(ends, path):
    from matplotlib.figure import Figure

    from nmsim.plots.style import save_figure

    fig = Figure(figsize=(7.5, 4.5), constrained_layout=True)
    ax = fig.subplots()
    t = np.linspace(0, 2 * np.pi, 200)
    for c, (T, x) in enumerate(sorted(ends.items())):
        p = 1e3 * x
        e = endpoint_ellipse(x)
        a, b = (1e3 * s for s in e["semi_axes_m"])
        ang = e["angle_rad"]
        mu = p.mean(axis=0)
        ax.plot(p[:, 0], p[:, 1], ".", ms=3, color=f"C{c}", alpha=0.6)
        ax.plot(mu[0] + a * np.cos(t) * math.cos(ang) - b * np.sin(t) * math.sin(ang),
                mu[1] + a * np.cos(t) * math.sin(ang) + b * np.sin(t) * math.cos(ang), color=f"C{c}",
                label=f"{T:g} s: {1e6 * e['area_m2']:.2f} mm²")
    ax.set_aspect("equal")
    ax.plot(0, 0, "k+", ms=12)
    ax.set_xlabel("endpoint x less the target's (mm)")
    ax.set_ylabel("endpoint y less the target's (mm)")
    ax.legend(title="movement time: 1-SD ellipse area", fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    return save_figure(fig, path, force=True)


EXPERIMENTS = {"curl-field": curl_field, "noise": noise}


def run_experiment(name, out, **options) -> dict:
    """Run the experiment ``name`` (:data:`EXPERIMENTS`) and write its figures and
    ``summary.json`` into ``out``; returns the summary (without its arrays)."""
    from nmsim.errors import OptionValueError

    if name not in EXPERIMENTS:
        raise OptionValueError(f"unknown experiment {name!r}; choose one of {', '.join(EXPERIMENTS)}")
    s = EXPERIMENTS[name](out=out, **options)
    return {k: v for k, v in s.items() if not k.startswith("_")}
