"""Per-step event flags and stop causes shared by the reference and compiled paths.

``step_flags`` in a result is a bitmask per control tick; a flag marked *stop*
ends the run early (the data up to that tick are kept and ``run_status`` says
why).
"""

FLAG_NONFINITE = 1          # stop: NaN or inf in the state
FLAG_FIBER_RANGE = 2        # lbar outside [LBAR_VALID_MIN, LBAR_VALID_MAX], the curves' fitted range
FLAG_TENDON_RUPTURE = 4     # stop: lt > 1.1 ls, past the tendon's rupture length (Section 2.2)
FLAG_RUNAWAY = 8            # stop: |q| or |qd| beyond the runaway limits of RunSettings
FLAG_FIBER_NEWTON = 16      # the backward-Euler fiber solve hit its iteration cap (bisection result kept)
FLAG_TENDON_SLACK = 32      # some tendon is below slack (carries no force): information
FLAG_ACTIVATION_CLIPPED = 64  # the inner loop asked for a > 1 or a < a_min and was clipped: information
FLAG_FIBER_COLLAPSE = 128   # stop: lbar <= 0 (fiber length non-positive)
FLAG_PATH_EXTRAPOLATED = 256  # some q is outside the model's path box (Model.path_box): the paths extrapolate

STOP_FLAGS = FLAG_NONFINITE | FLAG_TENDON_RUPTURE | FLAG_RUNAWAY | FLAG_FIBER_COLLAPSE

FLAG_NAMES = {
    FLAG_NONFINITE: "non-finite state",
    FLAG_FIBER_RANGE: "fiber length outside [0.25, 1.75] lo",
    FLAG_TENDON_RUPTURE: "tendon past rupture (lt > 1.1 ls)",
    FLAG_RUNAWAY: "runaway joint (|q| or |qdot| beyond limits)",
    FLAG_FIBER_NEWTON: "fiber solver iteration cap",
    FLAG_TENDON_SLACK: "tendon slack",
    FLAG_ACTIVATION_CLIPPED: "activation command clipped to [a_min, 1]",
    FLAG_FIBER_COLLAPSE: "fiber length <= 0",
    FLAG_PATH_EXTRAPOLATED: "path_extrapolated (q outside the path box)",
}

LBAR_VALID_MIN = 0.25
#: Tendon strain past which the tendon is taken as ruptured (a stop), every family
#: (Rengifo et al. 2010, Section 2.2, from Zajac 1989: lt = 1.1 ls).
from nmsim.muscle.families.rengifo2010 import TENDON_RUPTURE_STRAIN  # noqa: E402
LBAR_VALID_MAX = 1.75


def describe_flags(flags: int) -> str:
    """Comma-separated names of the bits set in ``flags``."""
    return ", ".join(name for bit, name in FLAG_NAMES.items() if flags & bit) or "none"

#: qp_status of a tick where no QP was solved (the run stopped at that tick).
QP_NOT_RUN = -1


def flag_warnings(step_flags) -> list:
    """The warnings a run's ``step_flags`` call for (one string each): steps
    outside the model's path box (``path_extrapolated``) and fiber solves that
    hit their cap or a velocity bound. Empty when there is nothing to say.

    >>> w = flag_warnings([0, FLAG_PATH_EXTRAPOLATED])
    >>> len(w), w[0].split(":")[0]
    (1, 'path_extrapolated')
    """
    import numpy as np

    flags = np.asarray(step_flags)
    out = []
    n = int(np.count_nonzero(flags & FLAG_PATH_EXTRAPOLATED))
    if n:
        out.append(f"path_extrapolated: q left the model's path box (Model.path_box) on {n} of {flags.size} "
                   "saved steps; lengths and moment arms there are extrapolated polynomials")
    n = int(np.count_nonzero(flags & FLAG_FIBER_NEWTON))
    if n:
        out.append(f"fiber_newton: the fiber solve hit its cap or a velocity bound on {n} of {flags.size} "
                   "saved steps")
    return out
