"""Force sharing: the criteria (20), (21), (25), (27) and their exact QP solver."""

from nmsim.control.force_sharing.criteria import (
    CRITERIA,
    Criterion,
    EnvelopeCentered,
    EnvelopeWeighted,
    MinSquaredForces,
    ShiftedSquaredForces,
    get_criterion,
)

__all__ = ["CRITERIA", "Criterion", "EnvelopeCentered", "EnvelopeWeighted", "MinSquaredForces",
           "ShiftedSquaredForces", "get_criterion"]
