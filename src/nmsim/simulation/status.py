"""Per-step event flags, stop causes and QP statuses of a run: see :mod:`nmsim.codes`.

Kept as the simulation package's name for them: everything here is imported
from :mod:`nmsim.codes`, the one low-level module that defines them. The
validity limits a state is checked against (fiber range, tendon rupture)
belong to each muscle family (``valid_ranges`` in
:mod:`nmsim.muscle.families.dispatch`).
"""

from nmsim.codes import (FLAG_ACTIVATION_CLIPPED, FLAG_ENVELOPE_CLAMPED, FLAG_FIBER_COLLAPSE,  # noqa: F401
                         FLAG_FIBER_NEWTON, FLAG_FIBER_RANGE, FLAG_INTEGRATOR_FAILED, FLAG_NAMES,
                         FLAG_NOISE_CLIPPED, FLAG_NONFINITE, FLAG_PATH_EXTRAPOLATED, FLAG_RESERVE_CLIPPED, FLAG_RUNAWAY, FLAG_TENDON_RUPTURE,
                         FLAG_TENDON_SLACK, N_FLAG_BITS, N_TALLY, QP_BAD_INPUT, QP_INFEASIBLE_FALLBACK,
                         QP_MAX_ITER, QP_NOT_RUN, QP_OPTIMAL, QP_SOLVED_STATUSES, STOP_FLAGS, TALLY_FLAGS,
                         TALLY_QP, describe_flags, fallback_warning, flag_counts, flag_warnings, qp_warnings,
                         tally_from_flags)
