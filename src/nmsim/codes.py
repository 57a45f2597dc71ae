"""Every status code of nmsim in one low-level module: step flags, QP statuses, run tallies.

This module imports nothing of nmsim, so any package (the kernel, the QP, io,
analysis) reads the codes from here without an import cycle.

- ``FLAG_*``: the bits of a tick's ``step_flags``; a flag in :data:`STOP_FLAGS`
  ends the run (the data up to that tick are kept and ``run_status`` says why).
  A saved tick carries the OR of the flags of every tick since the previous
  saved one, so no event is lost between saved ticks.
- ``QP_*``: the force-sharing QP's status of a tick (``qp_status``); a saved
  tick keeps the worst (largest) status since the previous saved one.
- ``TALLY_*``: the per-run counts the kernel keeps over *every* tick (saved or
  not): ticks per QP status and ticks per flag bit, from which the result's
  ``qp_fallback_steps`` and warnings are computed whatever ``save_every`` is.
"""

from __future__ import annotations

FLAG_NONFINITE = 1          # stop: NaN or inf in the state
FLAG_FIBER_RANGE = 2        # lbar outside the family's valid range (its curves' fitted range): information
FLAG_TENDON_RUPTURE = 4     # stop: lt > (1 + the family's rupture strain) ls
FLAG_RUNAWAY = 8            # stop: |q| or |qd| beyond the runaway limits of RunSettings
FLAG_FIBER_NEWTON = 16      # the backward-Euler fiber solve hit its iteration cap (bisection result kept)
FLAG_TENDON_SLACK = 32      # some tendon is below slack (carries no force): information
FLAG_ACTIVATION_CLIPPED = 64  # the inner loop asked for a > 1 or a < a_min and was clipped: information
FLAG_FIBER_COLLAPSE = 128   # stop: lbar <= 0 (fiber length non-positive)
FLAG_PATH_EXTRAPOLATED = 256  # some q is outside the model's path box (Model.path_box): the paths extrapolate
FLAG_ENVELOPE_CLAMPED = 512   # some envelope (12) was not an interval 0 <= fbar_min <= fbar_max and was clamped
FLAG_INTEGRATOR_FAILED = 1024  # stop: a non-compiled integrator (e.g. Radau) reported a failed step
FLAG_RESERVE_CLIPPED = 2048    # reserve_cover: a reserve's control hit its bound, the shortfall not all covered
FLAG_NOISE_CLIPPED = 4096      # motor_noise: a noisy excitation fell outside [0, 1] and was clipped: information

STOP_FLAGS = FLAG_NONFINITE | FLAG_TENDON_RUPTURE | FLAG_RUNAWAY | FLAG_FIBER_COLLAPSE | FLAG_INTEGRATOR_FAILED

FLAG_NAMES = {
    FLAG_NONFINITE: "non-finite state",
    FLAG_FIBER_RANGE: "fiber length outside its family's valid range",
    FLAG_TENDON_RUPTURE: "tendon past rupture (lt > (1 + rupture strain) ls)",
    FLAG_RUNAWAY: "runaway joint (|q| or |qdot| beyond limits)",
    FLAG_FIBER_NEWTON: "fiber solver iteration cap",
    FLAG_TENDON_SLACK: "tendon slack",
    FLAG_ACTIVATION_CLIPPED: "activation command clipped to [a_min, 1]",
    FLAG_FIBER_COLLAPSE: "fiber length <= 0",
    FLAG_PATH_EXTRAPOLATED: "path_extrapolated (q outside the path box)",
    FLAG_ENVELOPE_CLAMPED: "force envelope clamped to 0 <= ft_min <= ft_max",
    FLAG_INTEGRATOR_FAILED: "integrator step failed",
    FLAG_RESERVE_CLIPPED: "reserve_cover: a reserve's control clipped to its bounds",
    FLAG_NOISE_CLIPPED: "motor_noise: a noisy excitation clipped to [0, 1]",
}
#: Number of flag bits the tallies count (every FLAG_* is below 2**N_FLAG_BITS).
N_FLAG_BITS = 16
assert max(FLAG_NAMES) < 2 ** N_FLAG_BITS

# ---------------------------------------------------------------- QP statuses
#: qp_status of a tick where no QP was solved (the run stopped at that tick).
QP_NOT_RUN = -1
#: the KKT system was solved and the solution satisfies every constraint.
QP_OPTIMAL = 0
#: Gamma_d is not reachable inside the box: the closest achievable torque, then the criterion.
QP_INFEASIBLE_FALLBACK = 1
#: the active-set iteration reached its cap (its last iterate, inside the box, is returned).
QP_MAX_ITER = 2
#: non-finite or inconsistent data (lb > ub, w <= 0, shapes): x is NaN.
QP_BAD_INPUT = 3
#: The statuses a solved QP can have, best first.
QP_SOLVED_STATUSES = (QP_OPTIMAL, QP_INFEASIBLE_FALLBACK, QP_MAX_ITER, QP_BAD_INPUT)
QP_STATUS_NAMES = {
    QP_NOT_RUN: "not_run",
    QP_OPTIMAL: "optimal",
    QP_INFEASIBLE_FALLBACK: "infeasible_closest_achievable_torque",
    QP_MAX_ITER: "iteration_cap",
    QP_BAD_INPUT: "bad_input",
}

# ---------------------------------------------------------------- tallies
#: tally[TALLY_QP + s]: ticks whose QP ended with status s (s in QP_SOLVED_STATUSES).
TALLY_QP = 0
#: tally[TALLY_FLAGS + b]: ticks with flag bit b set (bit b is the flag 2**b).
TALLY_FLAGS = TALLY_QP + len(QP_SOLVED_STATUSES)
N_TALLY = TALLY_FLAGS + N_FLAG_BITS


def describe_flags(flags: int) -> str:
    """Comma-separated names of the bits set in ``flags``.

    >>> describe_flags(FLAG_NONFINITE | FLAG_TENDON_SLACK)
    'non-finite state, tendon slack'
    """
    return ", ".join(name for bit, name in FLAG_NAMES.items() if flags & bit) or "none"


def flag_counts(tally) -> dict:
    """``{flag: ticks}`` of a run's tally, for the flags set at least once."""
    return {bit: int(tally[TALLY_FLAGS + bit.bit_length() - 1]) for bit in FLAG_NAMES
            if tally[TALLY_FLAGS + bit.bit_length() - 1]}


def tally_from_flags(step_flags, qp_status=None):
    """The tally of a record whose every step is kept (or whose saved steps
    carry the events between them, as :func:`nmsim.forward`'s do): counts of
    the saved steps per flag bit and per QP status."""
    import numpy as np

    flags = np.asarray(step_flags).astype(np.int64)
    tally = np.zeros(N_TALLY, dtype=np.int64)
    for b in range(N_FLAG_BITS):
        tally[TALLY_FLAGS + b] = int(np.count_nonzero((flags >> b) & 1))
    if qp_status is not None:
        qp = np.asarray(qp_status)
        for s in QP_SOLVED_STATUSES:
            tally[TALLY_QP + s] = int(np.count_nonzero(qp == s))
    return tally


def flag_warnings(tally, n_ticks, what="ticks") -> list:
    """The warnings a run's event tally calls for (one string each): ticks
    outside the model's path box (``path_extrapolated``), fiber solves that hit
    their cap or a velocity bound, envelopes that had to be clamped. ``tally``:
    the run's :data:`N_TALLY` counts (or one count per flag bit from
    :func:`tally_from_flags`); ``n_ticks`` the ticks counted. Empty when there
    is nothing to say.

    >>> w = flag_warnings(tally_from_flags([0, FLAG_PATH_EXTRAPOLATED]), 2)
    >>> len(w), w[0].split(":")[0]
    (1, 'path_extrapolated')
    """
    counts = flag_counts(tally)
    out = []
    n = counts.get(FLAG_PATH_EXTRAPOLATED, 0)
    if n:
        out.append(f"path_extrapolated: q left the model's path box (Model.path_box) on {n} of {n_ticks} "
                   f"{what}; lengths and moment arms there are extrapolated polynomials")
    n = counts.get(FLAG_FIBER_NEWTON, 0)
    if n:
        out.append(f"fiber_newton: the fiber solve hit its cap or a velocity bound on {n} of {n_ticks} {what}")
    n = counts.get(FLAG_ENVELOPE_CLAMPED, 0)
    if n:
        out.append(f"envelope_clamped: a muscle's force envelope (12) was not an interval 0 <= ft_min <= ft_max "
                   f"on {n} of {n_ticks} {what} (fiber shortening faster than its maximal velocity) and was "
                   "clamped to one")
    n = counts.get(FLAG_RESERVE_CLIPPED, 0)
    if n:
        out.append(f"reserve_clipped: a reserve's control reached its bound while taking the muscles' shortfall "
                   f"(reserve_cover) on {n} of {n_ticks} {what}; the rest stayed with the outer loop")
    n = counts.get(FLAG_NOISE_CLIPPED, 0)
    if n:
        out.append(f"noise_clipped: a noisy excitation u (1 + k xi) fell outside [0, 1] and was clipped on {n} of "
                   f"{n_ticks} {what}: the noise there is not Gaussian (its SD is below k u)")
    return out


def fallback_warning(n_fallback: int, n_ticks: int, fraction: float = 0.05) -> str | None:
    """The warning of a run where more than ``fraction`` of the ticks fell
    back (:data:`QP_INFEASIBLE_FALLBACK`), else ``None``.

    >>> fallback_warning(57, 101)
    'the force-sharing QP fell back on 57 of 101 ticks (56.4 % > 5 %): the muscles cannot produce the desired torque there (qp_status = 1)'
    """
    if n_ticks <= 0 or n_fallback <= fraction * n_ticks:
        return None
    return (f"the force-sharing QP fell back on {n_fallback} of {n_ticks} ticks "
            f"({100 * n_fallback / n_ticks:.1f} % > {100 * fraction:g} %): the muscles "
            f"cannot produce the desired torque there (qp_status = {QP_INFEASIBLE_FALLBACK})")


def qp_warnings(tally, initial_qp_status, fallback_fraction) -> list:
    """The warnings of a closed-loop run's QP statuses: more than
    ``fallback_fraction`` of the ticks fell back (:data:`QP_INFEASIBLE_FALLBACK`),
    any tick hit the iteration cap or had bad input, or the initial state's QP
    was not optimal.

    >>> t = [90, 10, 1, 0] + [0] * N_FLAG_BITS
    >>> [w.split(":")[0] for w in qp_warnings(t, QP_OPTIMAL, 0.05)]
    ['the force-sharing QP fell back on 10 of 101 ticks (9.9 % > 5 %)', 'qp_iteration_cap']
    """
    n_ticks = sum(int(tally[TALLY_QP + s]) for s in QP_SOLVED_STATUSES)
    out = [w for w in (fallback_warning(int(tally[TALLY_QP + QP_INFEASIBLE_FALLBACK]), n_ticks,
                                        fallback_fraction),) if w]
    n = int(tally[TALLY_QP + QP_MAX_ITER])
    if n:
        out.append(f"qp_iteration_cap: the force-sharing QP stopped at its iteration cap on {n} of {n_ticks} "
                   "ticks (qp_status = 2): its last iterate, inside the bounds, was used")
    n = int(tally[TALLY_QP + QP_BAD_INPUT])
    if n:
        out.append(f"qp_bad_input: the force-sharing QP was given non-finite or inconsistent terms on {n} of "
                   f"{n_ticks} ticks (qp_status = 3): its result was NaN")
    if int(initial_qp_status) != QP_OPTIMAL:
        out.append(f"initial_qp_status: the QP of the initial state ended with status {int(initial_qp_status)} "
                   f"({QP_STATUS_NAMES.get(int(initial_qp_status), 'unknown')}): the run starts from "
                   "forces that do not meet the criterion exactly")
    return out
