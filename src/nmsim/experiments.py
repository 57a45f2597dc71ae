"""Motor-control experiments on the closed loop, as claims with figures (docs/experiments.md).

- :func:`curl_field`: reaches to 8 targets in a velocity-dependent curl field
  (Shadmehr and Mussa-Ivaldi 1994, ``F = B v``, ``B = [[0, 13], [-13, 0]]`` N s/m), at
  several field strengths: the hand paths bow in the field's direction, and the peak
  perpendicular deviation grows with ``|B|``.
- :func:`noise`: a reach under signal-dependent motor noise (Harris and Wolpert 1998,
  SD = k u) over many seeds at several durations: the endpoints' covariance ellipse
  (van Beers et al. 2004) grows with the movement's speed.
- :func:`delay`: the stability boundary (the largest stable outer-loop gain) of a
  one-joint arm against the outer loop's sensory delay, per criterion, next to the
  linearized cascade's analytic margin (:func:`delay_margin`); and the peak error of a
  reach against the delay.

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


#: The rest fiber length of the delay experiment's muscles, lbar (-): on the ascending limb,
#: where the passive force's slope (4) is 1/36 of that at lo. A resting antagonist (under
#: activation-squared it sits at its activation floor) is then no spring on the joint: at
#: lbar = 1 its passive force, which the force loop does not control, adds a stiffness of
#: the order of the outer loop's at long delays, and activation-squared's boundary was
#: 7-29 % above the analytic margin (docs/experiments.md).
ELBOW1_LBAR_REST = 0.7
#: The one-joint arm of the delay experiment: the paper's forearm (Table 1: 1.6 kg, its
#: centre of mass 0.16 m from the elbow, 0.013 kg m^2 about it) on one revolute joint in
#: the vertical plane, moved by the paper's elbow flexor and extensor (Table 2, m3 and m4)
#: at the constant moment arm ra = 25 mm that the paper's model uses (MODEL.md), fibers at
#: :data:`ELBOW1_LBAR_REST` and tendons at their slack length at the rest angle. At rest
#: (q = pi/2) the forearm is horizontal: gravity's torque (2.5 N m) keeps the flexor
#: active under every criterion (activation-squared included, whose antagonist rests at
#: its floor), and its slope is zero there, so the outer loop's late sight of q does not
#: change the gravity term to first order and the linearized loop is that of an inertia.
ELBOW1 = {
    "format": 2, "name": "elbow1", "gravity": [0.0, -9.81, 0.0],
    "segments": [{"name": "forearm", "mass": 1.6, "com": [0.0, -0.16, 0.0],
                  "inertia": [0.013, 0.003, 0.013, 0.0, 0.0, 0.0]}],
    "joints": [{"name": "elbow", "parent": "ground", "child": "forearm", "origin": [0.0, 0.0, 0.0],
                "orientation": [0.0, 0.0, 0.0], "axis": [0.0, 0.0, 1.0], "q_rest": 0.5 * math.pi,
                "range": [0.0, 2.6]}],
    "muscles": [{"name": name, "family": "rengifo2010", "fo": 900.0, "lo": 0.11, "ls": 0.02, "Kt": 37.5,
                 "tau_a": 0.04, "tau_d": 0.07,
                 "path": {"type": "polynomial", "coordinates": ["elbow"], "exponents": [[0], [1]],
                          "coefficients": [ELBOW1_LBAR_REST * 0.11 + 0.02 + sign * 0.025 * 0.5 * math.pi,
                                           -sign * 0.025]}}
                for name, sign in (("m3_elbow_flexor", 1.0), ("m4_elbow_extensor", -1.0))],
}
#: The delay experiment's criteria (the issue's: (21), (27) and activation-squared).
DELAY_CRITERIA = (21, 27, "activation-squared")


def one_joint_model():
    """:data:`ELBOW1` as a :class:`nmsim.Model`."""
    from nmsim.models.loader import model_from_dict

    return model_from_dict(ELBOW1)


def delay_margin(delay, kf, *, zeta=1.0, hold=0.0) -> float:
    """The largest stable ``kp`` (1/s^2) of the linearized one-joint cascade, with
    ``kd = 2 zeta sqrt(kp)`` (1/s).

    The loop: computed torque (17) cancels the inertia, so the plant from the wanted
    acceleration is ``1/s^2``; the force loop imposes ``dft/dt = kf (ft_d - ft)`` on
    each muscle, so the torque follows the wanted one through ``kf / (s + kf)``; the
    outer loop senses q and qdot ``delay`` s late, and a control step's zero-order hold
    adds ``hold`` s (half a step). The open loop is

        L(s) = (kp + kd s) kf exp(-s (delay + hold)) / (s^2 (s + kf)),

    and the margin is the kp at which L's phase at its gain crossover is -pi (scipy's
    brentq, twice: the crossover of |L| = 1, then the phase margin's zero in log kp).
    Without delay it is the Routh-Hurwitz bound ``kp = (2 zeta kf)^2``."""
    from scipy.optimize import brentq

    T = delay + hold

    def phase_margin(log_kp):
        kp = math.exp(log_kp)
        kd = 2 * zeta * math.sqrt(kp)
        wc = crossover(kp, kd, kf)
        # pi + arg L(j wc): 1/s^2 gives -pi, the zero +atan(kd w / kp), the lag -atan(w / kf), the delay -w T
        return math.atan2(kd * wc, kp) - math.atan(wc / kf) - wc * T
    return math.exp(brentq(phase_margin, math.log(1e-3), math.log(1e8)))


def crossover(kp, kd, kf) -> float:
    """The gain crossover (rad/s) of :func:`delay_margin`'s open loop: ``|L(j w)| = 1``."""
    from scipy.optimize import brentq

    def log_gain(log_w):
        w = math.exp(log_w)
        return math.log(abs((kp + 1j * kd * w) * kf / ((1j * w) ** 2 * (1j * w + kf))))
    return math.exp(brentq(log_gain, -12.0, 14.0))


def growth_rates(ds, t_from) -> np.ndarray:
    """Per run of the batch ``ds``, the growth rate (1/s) of the joint error's envelope
    after ``t_from`` s: the slope of a line through the log of the largest |q - q_des| in
    six equal windows. A run that stopped, fell back from the QP or drove an activation to
    1 (the oscillation then meets the muscles' limits: a limit cycle, not a decay) gives
    +inf. (An activation held at its floor is no limit: under activation-squared the
    antagonist rests there.)"""
    from nmsim.codes import QP_OPTIMAL

    t = ds.time.values
    out = np.empty(ds.sizes["run"])
    for r in range(ds.sizes["run"]):
        e = np.abs(ds.q.values[r, :, 0] - ds.q_des.values[r, :, 0])
        sel = (t > t_from) & np.isfinite(e)
        if (str(ds.run_status.values[r]) != "completed" or np.nanmax(ds.activation.values[r]) >= 1.0
                or np.any(ds.qp_status.values[r] > QP_OPTIMAL) or sel.sum() < 12):
            out[r] = np.inf
            continue
        edges = np.linspace(t[sel][0], t[sel][-1], 7)
        peaks = [e[sel & (t >= a) & (t <= b)].max() for a, b in zip(edges[:-1], edges[1:])]
        out[r] = np.polyfit(0.5 * (edges[:-1] + edges[1:]), np.log(np.maximum(peaks, 1e-300)), 1)[0]
    return out


def _hold_and_pulse(model, duration, pulse=0.05):
    """A hold of ``model``'s rest posture for ``duration`` s (a trajectory that stays there
    beyond it) and the delay experiment's disturbance: ``pulse`` N m on the first
    coordinate for 20 ms at 0.05 s."""
    from nmsim.control.trajectory import ReachingTrajectory
    from nmsim.simulation.perturbation import CoordinateTorque

    q0 = tuple(float(v) for v in model.q_rest)
    return (ReachingTrajectory(q0, q0, move_time=duration + 1.0, hold_time=0.0, returns=False),
            CoordinateTorque(model.coordinate_names[0], pulse, t_start=0.05, duration=0.02))


def _integration_substeps(control_rate):
    """Substeps per control step that keep the integration step at the paper's 200 us
    (1 kHz, 5 substeps) or below: 1 from 5 kHz up."""
    return max(1, int(math.ceil(5000.0 / control_rate - 1e-9)))


def _next_probes(points, rel_tol):
    """The next two log-kp probes of one case of :func:`stability_boundaries`, from its
    ``points`` ``[(log kp, growth rate)]`` so far, or None when the boundary is bracketed
    to ``rel_tol``. The growth rate is smooth in log kp through zero at the boundary:
    between a stable and an unstable point it is interpolated linearly (bisected when the
    unstable one has no finite rate), outside them extrapolated (clipped to a factor of 4),
    and the pair is placed a third of the tolerance either side of the estimate, so a
    good estimate ends the case in one more round."""
    stable = [x for x, g in points if g < 0]
    unstable = [x for x, g in points if not g < 0]
    tol = math.log1p(rel_tol)
    lo, hi = (max(stable) if stable else None), (min(unstable) if unstable else None)
    if lo is not None and hi is not None:
        if hi - lo <= tol:
            return None
        g_lo, g_hi = dict(points)[lo], dict(points)[hi]
        x = lo + (hi - lo) * (-g_lo / (g_hi - g_lo)) if math.isfinite(g_hi) else 0.5 * (lo + hi)
        x = min(max(x, lo + 0.5 * tol), hi - 0.5 * tol)
    else:
        # all on one side: extrapolate the two nearest to the boundary's side
        side = sorted(points, key=lambda p: p[0], reverse=hi is None)[:2]
        (x1, g1), (x2, g2) = side[0], side[1] if len(side) > 1 else side[0]
        step = math.log(2.0)
        if len(side) > 1 and math.isfinite(g1) and math.isfinite(g2) and g1 != g2:
            step = min(max(abs(x1 - g1 * (x1 - x2) / (g1 - g2) - x1), math.log(1.05)), math.log(4.0))
        x = x1 + (step if hi is None else -step)
    return (x - tol / 3, x + tol / 3)


def stability_boundaries(model, cases, *, control_rate=1000.0, kf=10.0, zeta=1.0, rel_tol=0.02,
                         pulse=0.05, guesses=None, progress=None) -> list:
    """The stability boundary (the largest kp, 1/s^2, with ``kd = 2 zeta sqrt(kp)``) of
    the loop holding ``model``'s rest posture, for each ``(criterion, delay)`` of
    ``cases``, at ``control_rate`` Hz, to ``rel_tol``.

    A torque pulse (``pulse`` N m for 20 ms at 0.05 s) starts the response; the loop is
    stable when the error's envelope decays (:func:`growth_rates` < 0). The search per
    case starts with a pair of gains 5 % either side of its guess (``guesses``, default
    the analytic margin :func:`delay_margin`), and goes on by pairs placed by
    interpolating the growth rate in log kp (:func:`_next_probes`), until a stable and an
    unstable gain are within ``rel_tol``; the boundary is their geometric mean. A round's
    runs of one delay are one batch; each run lasts six periods of the analytic loop's
    crossover at the batch's smallest kp (at least 1.5 s), so the envelope's trend is seen
    over whole cycles. The integration step is the paper's 200 us or less
    (:func:`_integration_substeps`)."""
    from nmsim.simulation.batch import simulate_batch

    every = max(1, int(round(control_rate / 1000.0)))
    substeps = _integration_substeps(control_rate)
    if guesses is None:
        guesses = [delay_margin(d, kf, zeta=zeta, hold=0.5 / control_rate) for _, d in cases]
    points = [[] for _ in cases]
    probes = {i: (math.log(g) - math.log(1.05), math.log(g) + math.log(1.05)) for i, g in enumerate(guesses)}
    rounds = 0
    while probes:
        rounds += 1
        if rounds > 12:
            raise RuntimeError(f"delay experiment: no boundary bracketed to {rel_tol:g} in 12 rounds at "
                               f"{control_rate:g} Hz for cases {[cases[i] for i in probes]}")
        for d in sorted({cases[i][1] for i in probes}):
            runs = [(i, math.exp(x)) for i in probes if cases[i][1] == d for x in probes[i]]
            period = max(2 * math.pi / crossover(kp, 2 * zeta * math.sqrt(kp), kf) for _, kp in runs)
            duration = round(0.1 + max(1.5, 6 * period) + d, 2)
            hold, push = _hold_and_pulse(model, duration, pulse)
            ds = simulate_batch([{"criterion": cases[i][0], "sensory_delay": d, "kp": kp,
                                  "kd": 2 * zeta * math.sqrt(kp)} for i, kp in runs],
                                model=model, trajectory=hold, duration=duration, control_rate=control_rate,
                                kf=kf, substeps=substeps, perturbation=push, save_every=every,
                                variables=("q", "q_des", "activation"))
            for (i, kp), g in zip(runs, growth_rates(ds, 0.1 + d)):
                points[i].append((math.log(kp), float(g)))
        probes = {i: p for i, p in ((i, _next_probes(points[i], rel_tol)) for i in probes) if p is not None}
        if progress is not None:
            progress(len(probes))
    out = []
    for pts in points:
        lo = max(x for x, g in pts if g < 0)
        hi = min(x for x, g in pts if not g < 0)
        out.append(math.exp(0.5 * (lo + hi)))
    return out


def realized_force_loop(model, *, control_rate=1000.0, kf=10.0, kp=300.0, criterion=27) -> dict:
    """The force loop the cascade realizes on the one-joint arm at ``control_rate`` Hz:
    the least-squares fit of ``d tau/dt = c_tau (tau - tau0) + c_q (q - q0) + c_qd qdot``
    over the response to a torque pulse (tau the muscles' joint torque, N m, tau0 its
    value holding the rest posture against gravity, whose slope is zero there), next to
    the design's ``-kf``, ``-kf I kp`` and ``-kf I kd`` (I the joint's inertia, kg m^2):
    the design's loop ``dtau/dt = kf (tau_d - tau)`` holds when they agree."""
    from nmsim.simulation.api import simulate

    q0 = np.asarray(model.q_rest, dtype=float)
    kd = 2 * math.sqrt(kp)
    hold, push = _hold_and_pulse(model, 1.0)
    ds = simulate(model, criterion=criterion, trajectory=hold, duration=1.0, kp=kp, kd=kd, kf=kf,
                  control_rate=control_rate, perturbation=push)
    t = ds.time.values
    tau, q, qd = ds.torque.values[:, 0], ds.q.values[:, 0] - q0[0], ds.qdot.values[:, 0]
    tau = tau - tau[0]
    rate = np.diff(tau) / np.diff(t)
    sel = (t[:-1] > 0.08) & (t[:-1] < 0.6)
    A = np.stack([tau[:-1], q[:-1], qd[:-1]], -1)[sel]
    c, *_ = np.linalg.lstsq(A, rate[sel], rcond=None)
    r2 = 1.0 - np.var(rate[sel] - A @ c) / np.var(rate[sel])
    inertia = float(model.mass_matrix(q0)[0, 0])
    return {"control_rate_hz": control_rate, "kp_per_s2": kp, "c_tau_per_s": float(c[0]), "design_c_tau_per_s": -kf,
            "c_q": float(c[1]), "design_c_q": -kf * inertia * kp, "c_qd": float(c[2]),
            "design_c_qd": -kf * inertia * kd, "r2": float(r2)}


def richardson(b1, b2, b3) -> float:
    """Richardson's extrapolation to a zero step of a quantity ``b`` measured at the steps
    h, h/2 and h/4 (``b1``, ``b2``, ``b3``), removing the error's terms in h and h^2:
    ``(8 b3 - 6 b2 + b1) / 3``."""
    return (8.0 * b3 - 6.0 * b2 + b1) / 3.0


def _next_rate_guesses(found, rate, margins):
    """The guesses of the boundaries at control rate ``rate`` (Hz) from ``found``, the
    boundaries at the lower rates before it (``{rate: list per case}``), and the analytic
    ``margins``: the error to the margin is taken to fall as ``step^p``, p fitted to the
    last two rates (first order, p = 1, with one)."""
    if not found:
        return list(margins)
    r1 = max(found)
    out = []
    for i, ka in enumerate(margins):
        e1, p = found[r1][i] - ka, 1.0
        if len(found) > 1:
            r0 = max(r for r in found if r < r1)
            e0 = found[r0][i] - ka
            if e0 > 0 and e1 > 0:
                p = min(max(math.log(e0 / e1) / math.log(r1 / r0), 0.5), 2.0)
        out.append(ka + e1 * (r1 / rate) ** p if e1 > 0 else ka)
    return out


def delay(*, delays=(0.0, 0.025, 0.05, 0.1, 0.15), criteria=DELAY_CRITERIA, kf=10.0,
          rates=(1000.0, 5000.0, 10000.0, 20000.0), gain_margin=0.5, rel_tol=0.005, out=None,
          progress=False) -> dict:
    """The stability boundary of the one-joint arm (:func:`one_joint_model`) against the
    outer loop's sensory delay (s), per criterion, at each control rate of ``rates``
    (Hz), next to the linearized cascade's analytic margin (:func:`delay_margin`).

    The boundary depends on the control rate: the force loop is a feedback
    linearization of the tendon law at the start of each step, and over a finite step
    the stiff tendon and the joint move on, so the loop realizes its design only as the
    step shrinks (:func:`realized_force_loop` measures it at the first and last rate).
    The last three rates, each twice the one before, give Richardson's extrapolation to a
    zero step (:func:`richardson`), which is the continuous loop the analytic margin
    describes; the claim is that it agrees within 10 %. (The error is near, not exactly,
    first order in the step at these rates: docs/experiments.md.) Also the price of a
    delay: the peak error of a 1-rad elbow reach through the rest angle in 1 s (held
    0.5 s), at the first rate, with the gains a design with a gain margin would choose at
    that delay, ``kp = gain_margin x`` the analytic margin and ``kd = 2 sqrt(kp)``."""
    from nmsim.control.trajectory import ReachingTrajectory
    from nmsim.simulation.batch import simulate_batch

    from nmsim.errors import OptionValueError

    if (len(rates) < 3 or list(rates) != sorted(set(rates))
            or any(abs(rates[i] / rates[i - 1] - 2.0) > 1e-9 for i in (-1, -2))):
        raise OptionValueError(f"delay: rates must rise and end with three control rates, each twice the one before "
                               f"(Richardson's extrapolation), got {tuple(rates)}")
    m = one_joint_model()
    cases = [(c, d) for d in delays for c in criteria]
    bar = None
    if progress:
        from tqdm import tqdm
        # a run's cost grows with its control rate: the bar moves by each rate's share
        bar = tqdm(total=sum(rates), desc="delay: the boundaries at " + ", ".join(f"{r / 1000:g}" for r in rates)
                   + " kHz", bar_format="{l_bar}{bar}| {elapsed}<{remaining}")
    boundary, found = {}, {}
    for r in rates:
        margins = [delay_margin(d, kf, hold=0.5 / r) for _, d in cases]
        found[r] = stability_boundaries(m, cases, control_rate=r, kf=kf, rel_tol=rel_tol,
                                        guesses=_next_rate_guesses(found, r, margins))
        boundary[r] = dict(zip(cases, found[r]))
        if bar is not None:
            bar.update(r)
    if bar is not None:
        bar.close()
    reach = ReachingTrajectory((0.5 * math.pi - 0.5,), (0.5 * math.pi + 0.5,), move_time=1.0, hold_time=0.5,
                               returns=False)
    gains = {d: gain_margin * delay_margin(d, kf) for d in delays}
    ds = simulate_batch([{"criterion": c, "sensory_delay": d, "kp": gains[d], "kd": 2 * math.sqrt(gains[d])}
                         for c, d in cases], model=m, trajectory=reach, duration=1.5, kf=kf,
                        control_rate=rates[0], variables=("q", "q_des"))
    err = np.abs(ds.q.values[:, :, 0] - ds.q_des.values[:, :, 0])
    rows, worst = [], 0.0
    for d in delays:
        ka = delay_margin(d, kf)
        row = {"delay_ms": 1e3 * d, "kp_analytic": ka, "reach_kp": gains[d]}
        for c in criteria:
            for r in rates:
                row[f"kp_{c}_{r / 1000:g}kHz"] = boundary[r][(c, d)]
            extrap = richardson(*(boundary[r][(c, d)] for r in rates[-3:]))
            row[f"kp_{c}_extrapolated"] = extrap
            worst = max(worst, abs(extrap / ka - 1))
            i = cases.index((c, d))
            completed = str(ds.run_status.values[i]) == "completed"
            row[f"peak_error_deg_{c}"] = math.degrees(float(np.nanmax(err[i]))) if completed else float("nan")
        rows.append(row)
    loops = [realized_force_loop(m, control_rate=r, kf=kf) for r in (rates[0], rates[-1])]
    summary = {"experiment": "delay", "model": "elbow1 (one joint, horizontal forearm at rest; experiments.ELBOW1)",
               "criteria": [str(c) for c in criteria], "kf_per_s": kf, "kd": "2 sqrt(kp)",
               "control_rates_hz": list(rates), "reach": "pi/2 - 0.5 -> pi/2 + 0.5 rad in 1 s, held 0.5 s",
               "reach_gains": f"kp = {gain_margin:g} x kp_analytic at the delay, kd = 2 sqrt(kp)", "table": rows,
               "realized_force_loop": loops,
               "worst_extrapolated_vs_analytic": worst, "boundary_within_10_percent": bool(worst <= 0.10)}
    if out is not None:
        _write_summary(out, summary)
        _delay_figure(rows, criteria, rates, Path(out) / "delay.png")
    return summary


def _delay_figure(rows, criteria, rates, path):
    from matplotlib.figure import Figure

    from nmsim.plots.style import save_figure

    fig = Figure(figsize=(10, 4.0), constrained_layout=True)
    a1, a2 = fig.subplots(1, 2)
    d = [r["delay_ms"] for r in rows]
    a1.semilogy(d, [r["kp_analytic"] for r in rows], "k-", lw=2.5, alpha=0.5, label="linearized loop (analytic)")
    marks = ("s", "^", "o")
    for i, c in enumerate(criteria):
        a1.semilogy(d, [r[f"kp_{c}_{rates[0] / 1000:g}kHz"] for r in rows], marks[i % 3] + ":", color=f"C{i}",
                    mfc="none", label=f"({c}) at {rates[0] / 1000:g} kHz" if c != "activation-squared"
                    else f"act.² at {rates[0] / 1000:g} kHz")
        a1.semilogy(d, [r[f"kp_{c}_extrapolated"] for r in rows], marks[i % 3] + "-", color=f"C{i}", ms=4,
                    label=f"({c}), step → 0" if c != "activation-squared" else "act.², step → 0")
        a2.plot(d, [r[f"peak_error_deg_{c}"] for r in rows], marks[i % 3] + "-", color=f"C{i}",
                label=f"criterion {c}")
    a1.set_xlabel("outer-loop sensory delay (ms)")
    a1.set_ylabel("largest stable kp (1/s²), kd = 2√kp")
    a1.legend(fontsize=7)
    a2.set_xlabel("outer-loop sensory delay (ms)")
    a2.set_ylabel("peak error of a 1-rad reach in 1 s (deg),\nkp = half the analytic margin")
    a2.legend(fontsize=8)
    return save_figure(fig, path, force=True)


EXPERIMENTS = {"curl-field": curl_field, "noise": noise, "delay": delay}


def run_experiment(name, out, **options) -> dict:
    """Run the experiment ``name`` (:data:`EXPERIMENTS`) and write its figures and
    ``summary.json`` into ``out``; returns the summary (without its arrays)."""
    from nmsim.errors import OptionValueError

    if name not in EXPERIMENTS:
        raise OptionValueError(f"unknown experiment {name!r}; choose one of {', '.join(EXPERIMENTS)}")
    s = EXPERIMENTS[name](out=out, **options)
    return {k: v for k, v in s.items() if not k.startswith("_")}
