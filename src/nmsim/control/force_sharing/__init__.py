"""Force sharing: the criteria ((20), (21), (25), (27), activation-squared, user-defined)
and their exact QP solver."""

from nmsim.control.force_sharing.criteria import (
    CRITERIA,
    ActivationSquared,
    Criterion,
    EnvelopeCentered,
    EnvelopeWeighted,
    MinSquaredForces,
    ShiftedSquaredForces,
    UserCriterion,
    criterion_terms,
    get_criterion,
    list_criteria,
)

__all__ = ["CRITERIA", "ActivationSquared", "Criterion", "EnvelopeCentered", "EnvelopeWeighted",
           "MinSquaredForces", "ShiftedSquaredForces", "UserCriterion", "criterion_terms", "get_criterion",
           "list_criteria"]
