"""Where a closed-loop tick goes: each part of the kernel timed alone, in a compiled loop.

    python benchmarks/tick_profile.py [paper | gait | walk]

``paper``: rengifo2010, criterion (27), the paper's settings (1 kHz, 5 substeps), at t = 1.25 s.
``gait``: gait10dof18musc on benchmarks/scaling.py's library case (a 0.1-rad reach of the
muscle-crossed rotations, reserves on every coordinate) at track's settings (activation-squared,
reachable bounds, kf 400, 2 substeps), at t = 0.25 s. ``walk``: issue 19's track of the walk
(benchmarks/walking.py: subject01 with its reserves and ground reactions, RRA's kinematics over
0.6-1.9 s, kp 20000, kf 1000, reserve_cover 1; needs OpenSim and the pipeline's files), the
kernel's own arguments as ``nmsim.track`` passes them, at its tick 650 (t = 1.25 s), with a row
for the external loads' generalized forces (once per substep). The state is the run's own at that tick;
each part runs N times on it (the same inputs: the QP's warm start is the tick's own, the fiber
solve starts from the explicit-Euler predictor, a cold start, and again from the tick's fiber velocity, a warm one; the velocities the kernel takes
from the last substep, Work.v_root, are set to the velocity law's at that state). Prints µs per call, min and
median of 5 repeats, and the whole loop's ms per simulated second, then the substep count's
effect on the whole loop (1, 2 and 4 substeps). A profile, not a sum: the parts overlap (the
control tick includes its parts) and each alone runs hotter in cache than in the loop.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

import nmsim
from nmsim.codes import N_TALLY
from nmsim.control.computed_torque import computed_torque
from nmsim.control.force_sharing.qp import qp_solve_warm
from nmsim.control.inner_loop import excitation
from nmsim.geometry.paths import path_eval
from nmsim.muscle.families import dispatch as fam
from nmsim.simulation import runner
from nmsim.simulation.data import (DT_CONTROL, ENVELOPE, ENVELOPE_REACHABLE, INNER_MODE, KF, SUBSTEPS,
                                   allocate_outputs, make_work_for, pack_model, pack_settings)
from nmsim.simulation.initial import initial_state
from nmsim.simulation.integrators.fiber import fiber_backward_euler
from nmsim.simulation.integrators.split import split_step
from nmsim.simulation.kernel import (closed_loop_kernel, control_tick, measure, reachable_activations,
                                     substep_forces, tick_velocity_envelope)
from nmsim.simulation.settings import make_settings
from nmsim.skeleton.forces import add_actuator_forces
from nmsim.skeleton.reduction import reduced_forward_dynamics

N = 2000


def case(name, substeps=None):
    """``(model, settings, tick)`` of the case ``name``."""
    if name == "paper":
        m = nmsim.load_model("rengifo2010")
        kw = dict(criterion="27", duration=5.0)
        if substeps:
            kw["substeps"] = substeps
        return m, make_settings(m.n_joints, **kw), 1250
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from scaling import library_case
    from nmsim.analysis.track import TRACK_ENVELOPE, TRACK_GAINS, TRACK_INNER_LOOP, TRACK_SUBSTEPS

    m, tr = library_case(nmsim.load_model("gait10dof18musc"))
    kw = dict(criterion="activation-squared", trajectory=tr, duration=1.0, envelope=TRACK_ENVELOPE,
              inner_loop=TRACK_INNER_LOOP, substeps=substeps or TRACK_SUBSTEPS, **TRACK_GAINS)
    return m, make_settings(m.n_joints, **kw), 250


def _timed_kernel(pk, ps, crits, qdes, qddes, qdddes, q0, a0, L0, out):
    """min and median (s) of 5 kernel runs after a warm-up."""
    tally = np.zeros(N_TALLY, dtype=np.int64)
    ts = []
    for _ in range(6):
        t = time.perf_counter()
        closed_loop_kernel(pk, ps, crits, 0, qdes, qddes, qdddes, q0, a0, L0, out, tally)
        ts.append(time.perf_counter() - t)
    ts = ts[1:]
    return min(ts), float(np.median(ts))


def walk_loop(substeps=None):
    """:func:`loop` for the walk: the kernel's arguments as ``nmsim.track`` passes them
    (captured from its call), timed the same way; also returns the control period (s)."""
    import warnings

    from nmsim.simulation import kernel as kernel_module

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import walking

    model, with_res, loads = walking.walk_case()
    seen = {}

    def capture(*args):
        seen["args"] = args
        return closed_loop_kernel(*args)

    kernel_module.closed_loop_kernel = capture     # runner.run_single imports it at call time
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")     # RRA's file repeats a row (the reader says so)
            kw = dict(external_loads=loads, t_start=walking.T0, t_end=walking.T1, cutoff_hz=None, kp=20000.0,
                      kd=2.0 * 20000.0 ** 0.5, kf=1000.0, reserve_cover=1.0)
            if substeps:
                kw["substeps"] = substeps
            nmsim.track(with_res, walking.RRA, **kw)
    finally:
        kernel_module.closed_loop_kernel = closed_loop_kernel
    pk, ps, crits, _, qdes, qddes, qdddes, q0, a0, L0, out, _ = seen["args"]
    return (out, pk, ps, crits, (qdes, qddes, qdddes),
            _timed_kernel(pk, ps, crits, qdes, qddes, qdddes, q0, a0, L0, out), with_res)


def loop(m, settings):
    """The whole closed loop: ``(outputs, pk, ps, crits, samples, (min, median) s)``."""
    q0, a0, L0, _, _ = initial_state(m, settings)
    pk, ps = pack_model(m), pack_settings(settings)
    _, qdes, qddes, qdddes = runner.trajectory_samples(settings)
    out = allocate_outputs(1, runner.n_saved_max(settings), m.n_joints, m.n_muscles, n_actuators=m.n_actuators)
    crits = runner.criterion_list([settings.criterion])
    return out, pk, ps, crits, (qdes, qddes, qdddes), _timed_kernel(pk, ps, crits, qdes, qddes, qdddes, q0, a0, L0,
                                                                     out)


@njit
def _paths(pk, q, wk, n):
    for _ in range(n):
        path_eval(pk.paths, q, wk.lmt, wk.R, wk.path_ws)


@njit
def _dynamics(pk, q, qd, wk, n):
    for _ in range(n):
        reduced_forward_dynamics(pk.tree, pk.red, q, qd, wk.tau, wk.qdd, wk.skeleton_ws)


@njit
def _fibers(pk, a, L, wk, h, guess, n):
    """The fiber solves from the velocity guesses ``guess`` (NaN: the explicit-Euler predictor)."""
    s = 0.0
    for _ in range(n):
        for i in range(L.shape[0]):
            s += fiber_backward_euler(pk.family[i], L[i], a[i], wk.lmt[i], h, pk.mus[i], guess[i])[0]
    return s


@njit
def _actuators(pk, q, wk, n):
    for _ in range(n):
        add_actuator_forces(pk.tree, pk.red, pk.actuators, q, wk.act_u, wk.tau, wk.act_cols, wk.skeleton_ws,
                            pk.fpaths, wk.fp_lmt, wk.fp_R, wk.fp_ws)


@njit
def _forces(pk, a, L, wk, n):
    s = 0.0
    for _ in range(n):
        for i in range(L.shape[0]):
            s += fam.output_force(pk.family[i], L[i], a[i], wk.lmt[i], wk.lmt_dot[i], pk.mus[i])
    return s


@njit
def _loads(pk, g, h, q, qd, wk, n):
    s = 0
    for _ in range(n):
        s += substep_forces(pk, g, h, q, qd, wk)
    return s


@njit
def _substep(pk, u, h, q, qd, a, L, wk, n):
    for _ in range(n):
        q2, qd2, a2, L2 = q.copy(), qd.copy(), a.copy(), L.copy()
        path_eval(pk.paths, q2, wk.lmt, wk.R, wk.path_ws)
        split_step(pk, u, h, q2, qd2, a2, L2, wk)


@njit
def _measure(pk, q, qd, a, L, wk, n):
    s = 0
    for _ in range(n):
        s += measure(pk, q, qd, a, L, wk, False)
    return s


@njit
def _tick(pk, ps, crits, q, qd, a, L, qdes, qddes, qdddes, wk, j, n):
    for _ in range(n):
        control_tick(pk, ps, crits[0], j, q, qd, a, L, qdes[j], qddes[j], qdddes[j], wk)


@njit
def _outer(pk, ps, q, qd, qdes, qddes, qdddes, wk, j, n):
    for _ in range(n):
        computed_torque(pk.tree, pk.red, q, qd, qdes[j], qddes[j], qdddes[j], ps.kp, ps.kd, wk.eta, wk.torque_des,
                        wk.skeleton_ws)


@njit
def _envelopes(pk, a, L, wk, reachable, n):
    """As the kernel's control tick: from the last substep's velocity where it is the
    dynamics' own (Work.v_root), else the fused law."""
    s = 0.0
    for _ in range(n):
        for i in range(L.shape[0]):
            p = pk.mus[i]
            a_lo = a_hi = 0.0
            if reachable:
                a_lo, a_hi = reachable_activations(pk.family[i], a[i], 1e-3, p)
            s += tick_velocity_envelope(pk.family[i], L[i], a[i], wk.lmt[i], wk.lmt_dot[i], wk.v_root[i], reachable,
                                        a_lo, a_hi, p)[1]
    return s


@njit
def _envelopes_law(pk, a, L, wk, reachable, n):
    """The velocity law and the envelope in one call per muscle (the fused law, as the
    control tick called it before session 7)."""
    s = 0.0
    for _ in range(n):
        for i in range(L.shape[0]):
            p = pk.mus[i]
            if reachable:
                a_lo, a_hi = reachable_activations(pk.family[i], a[i], 1e-3, p)
                s += fam.velocity_envelope_reaching(pk.family[i], L[i], a[i], wk.lmt[i], wk.lmt_dot[i], a_lo, a_hi,
                                                    p)[1]
            else:
                s += fam.velocity_envelope(pk.family[i], L[i], a[i], wk.lmt[i], wk.lmt_dot[i], p)[1]
    return s


@njit
def _envelopes_separate(pk, a, L, wk, reachable, n):
    """The same velocities and envelopes by two laws per muscle, as the kernel called them before
    session 6 (fiber_velocity, then the envelope at its velocity): the fused law's saving, measured
    in the same process."""
    s = 0.0
    for _ in range(n):
        for i in range(L.shape[0]):
            p = pk.mus[i]
            v, _ = fam.fiber_velocity(pk.family[i], L[i], a[i], wk.lmt[i], wk.lmt_dot[i], p)
            if reachable:
                a_lo, a_hi = reachable_activations(pk.family[i], a[i], 1e-3, p)
                s += fam.envelope_reaching(pk.family[i], L[i], v, a_lo, a_hi, p)[0]
            else:
                s += fam.envelope(pk.family[i], L[i], v, p)[0]
    return s


@njit
def _qp(wk, n):
    s = 0
    for _ in range(n):
        s += qp_solve_warm(wk.w, wk.c, wk.lb, wk.ub, wk.A, wk.tau, wk.x, wk.qp_ws)[0]
    return s


@njit
def _inner(pk, ps, a, L, wk, mode, n):
    s = 0.0
    for _ in range(n):
        for i in range(L.shape[0]):
            s += excitation(mode, pk.family[i], wk.fdes[i], wk.ft[i], L[i], wk.lmt[i], wk.lmt_dot[i], a[i], ps.scalars[KF],
                            1e-3, pk.mus[i])[0]
    return s


def per_call(f, *args):
    """µs per call of ``f(*args, N)``: (min, median) of 5 repeats after a warm-up."""
    f(*args, 1)
    ts = []
    for _ in range(5):
        t = time.perf_counter()
        f(*args, N)
        ts.append(time.perf_counter() - t)
    return min(ts) / N * 1e6, float(np.median(ts)) / N * 1e6


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    name = argv[0] if argv else "paper"
    if name not in ("paper", "gait", "walk"):
        raise SystemExit(f"usage: tick_profile.py [paper | gait | walk], got {name!r}")
    if name == "walk":
        out, pk, ps, crits, (qdes, qddes, qdddes), (lo, med), m = walk_loop()
        j = 650
        dt_c, nsub = ps.scalars[DT_CONTROL], int(ps.scalars[SUBSTEPS])
        reachable, mode = ps.scalars[ENVELOPE] == ENVELOPE_REACHABLE, int(ps.scalars[INNER_MODE])
    else:
        m, settings, j = case(name)
        out, pk, ps, crits, (qdes, qddes, qdddes), (lo, med) = loop(m, settings)
        dt_c, nsub = settings.dt_control, settings.substeps
        reachable, mode = settings.envelope == "reachable", 0 if settings.inner_loop == "paper" else 1
    T = (qdes.shape[0] - 1) * dt_c
    h = dt_c / nsub
    q, qd = out.q[0, j].copy(), out.qdot[0, j].copy()
    a, L, u = out.activation[0, j].copy(), out.fiber_length_norm[0, j].copy(), out.excitation[0, j].copy()
    wk = make_work_for(pk, ps)
    substep_forces(pk, j * nsub, h, q, qd, wk)    # the loads at the tick, if any (the walk's)
    measure(pk, q, qd, a, L, wk, False)
    for i in range(m.n_muscles):   # as after a substep: the velocities the fiber steps solved directly
        if fam.velocity_is_step_root(pk.family[i], L[i], pk.mus[i]):
            wk.v_root[i] = fam.fiber_velocity(pk.family[i], L[i], a[i], wk.lmt[i], wk.lmt_dot[i], pk.mus[i])[0]
    control_tick(pk, ps, crits[0], j, q, qd, a, L, qdes[j], qddes[j], qdddes[j], wk)
    print(f"{name}: {m.n_coordinates} coordinates, {m.n_muscles} muscles, {m.n_actuators} actuators, "
          f"{nsub} substeps; the whole loop {lo / T * 1e3:.1f} / {med / T * 1e3:.1f} ms per simulated second "
          f"(min / median of 5)\n")
    print("| part | µs per call (min / median) | calls per tick |")
    print("|---|---|---|")
    rows = [("control tick (outer loop, envelopes, criterion, actuators, QP, inner loop)",
             per_call(_tick, pk, ps, crits, q, qd, a, L, qdes, qddes, qdddes, wk, j), "1"),
            ("  outer loop (computed torque)", per_call(_outer, pk, ps, q, qd, qdes, qddes, qdddes, wk, j), "1"),
            ("  fiber velocities and envelopes, all muscles", per_call(_envelopes, pk, a, L, wk, reachable), "1"),
            ("  the same by the velocity law (before session 7)", per_call(_envelopes_law, pk, a, L, wk, reachable),
             ""),
            ("  the same by two laws per muscle (before session 6)",
             per_call(_envelopes_separate, pk, a, L, wk, reachable), ""),
            ("  QP (warm start)", per_call(_qp, wk), "1"),
            ("  inner loop, all muscles", per_call(_inner, pk, ps, a, L, wk, mode), "1"),
            ("measure (paths, tendon forces, state checks)", per_call(_measure, pk, q, qd, a, L, wk), "1"),
            ("integration substep (split step, paths after it)", per_call(_substep, pk, u, h, q, qd, a, L, wk),
             str(nsub)),
            ("external loads' generalized forces (0 without loads)", per_call(_loads, pk, j * nsub, h, q, qd, wk),
             str(nsub) if pk.loads.shape[0] else ""),
            ("  paths, all muscles", per_call(_paths, pk, q, wk), ""),
            ("  skeleton forward dynamics", per_call(_dynamics, pk, q, qd, wk), ""),
            ("  fiber solves, all muscles (cold start)", per_call(_fibers, pk, a, L, wk, h, np.full(L.shape, np.nan)),
             ""),
            ("  fiber solves, all muscles (warm: the tick's fiber velocity as the guess)",
             per_call(_fibers, pk, a, L, wk, h, wk.vb.copy()), ""),
            ("  actuators' generalized forces (0 without actuators)", per_call(_actuators, pk, q, wk), ""),
            ("  tendon forces, all muscles", per_call(_forces, pk, a, L, wk), "")]
    for part, (p_lo, p_med), calls in rows:
        print(f"| {part} | {p_lo:.2f} / {p_med:.2f} | {calls} |")
    print("\n| substeps | whole loop, ms per simulated second (min / median) |")
    print("|---|---|")
    for ns in (1, 2, 4):
        if name == "walk":
            lo2, med2 = walk_loop(ns)[5]
        else:
            m2, s2, _ = case(name, ns)
            *_, (lo2, med2) = loop(m2, s2)
        print(f"| {ns} | {lo2 / T * 1e3:.1f} / {med2 / T * 1e3:.1f} |")


if __name__ == "__main__":
    main()
