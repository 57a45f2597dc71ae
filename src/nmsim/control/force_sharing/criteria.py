"""Force-sharing criteria of Rengifo et al. (2010), Section 4.

Each criterion turns the normalized force envelope of (12) at the current fiber
state into the data of one quadratic program in normalized forces
``x_i = f_i / fo_i``::

    minimize  sum_i w_i (x_i - c_i)^2   subject to  R diag(fo) x = Gamma_d,  lb <= x <= ub

solved at every control step by :mod:`nmsim.control.force_sharing.qp`.
A criterion is a small immutable object; :func:`get_criterion` finds one by the
paper's equation number or by name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Criterion:
    """Contract: a criterion has a ``name``, the paper's ``equation`` number, an
    integer ``code`` shared with the compiled kernel, and implements
    :meth:`qp_terms` returning ``(w, c, lb, ub)`` arrays (dimensionless) from the
    normalized envelope ``fbar_min, fbar_max``."""

    name = "abstract"
    equation = ""
    code = -1

    def qp_terms(self, fbar_min, fbar_max):
        raise NotImplementedError

    @property
    def alpha(self) -> float:
        return float("nan")

    def describe(self) -> dict:
        return {"criterion": self.equation, "name": self.name}


@dataclass(frozen=True)
class MinSquaredForces(Criterion):
    """Criterion (20): minimize ``sum (f_i/fo_i)^2`` subject to ``Gamma_d = R F``,
    ``f_i >= 0`` (Buchanan & Shreeve 1996)."""

    name = "min-squared-forces"
    equation = "20"
    code = 20

    def qp_terms(self, fbar_min, fbar_max):
        n = np.shape(fbar_min)
        return np.ones(n), np.zeros(n), np.zeros(n), np.full(n, np.inf)


@dataclass(frozen=True)
class ShiftedSquaredForces(Criterion):
    """Criterion (21): minimize ``sum (f_i/fo_i - alpha)^2`` subject to
    ``Gamma_d = R F``, ``f_i >= 0`` (Forster et al. 2004). ``alpha`` in [0, 1]
    sets the co-contraction; the paper tests ``alpha = 1/3``."""

    shift: float = 1.0 / 3.0
    name = "shifted-squared-forces"
    equation = "21"
    code = 21

    def __post_init__(self):
        a = self.shift
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not math.isfinite(a) or not 0.0 <= a <= 1.0:
            raise ValueError(f"alpha must be a number in [0, 1], got {a!r}")

    @property
    def alpha(self) -> float:
        return float(self.shift)

    def qp_terms(self, fbar_min, fbar_max):
        n = np.shape(fbar_min)
        return np.ones(n), np.full(n, float(self.shift)), np.zeros(n), np.full(n, np.inf)

    def describe(self) -> dict:
        return {"criterion": self.equation, "name": self.name, "alpha": self.alpha}


@dataclass(frozen=True)
class EnvelopeCentered(Criterion):
    """Criterion (25): minimize ``sum (f_i/fo_i - alpha_i)^2`` subject to
    ``Gamma_d = R F`` and ``ft_min,i <= f_i <= ft_max,i`` (12), with the
    envelope centre ``alpha_i = fbar_min,i + (fbar_max,i - fbar_min,i)/2`` (26)."""

    name = "envelope-centered"
    equation = "25"
    code = 25

    def qp_terms(self, fbar_min, fbar_max):
        fbar_min = np.asarray(fbar_min, dtype=float)
        fbar_max = np.asarray(fbar_max, dtype=float)
        return np.ones(fbar_min.shape), 0.5 * (fbar_min + fbar_max), fbar_min.copy(), fbar_max.copy()


@dataclass(frozen=True)
class EnvelopeWeighted(Criterion):
    """Criterion (27): as (25) with the weights ``w_i = 1/(fbar_max,i - fbar_min,i)``
    (the paper's proposal: a narrow envelope pulls hard towards its centre)."""

    name = "envelope-weighted"
    equation = "27"
    code = 27

    def qp_terms(self, fbar_min, fbar_max):
        fbar_min = np.asarray(fbar_min, dtype=float)
        fbar_max = np.asarray(fbar_max, dtype=float)
        width = np.maximum(fbar_max - fbar_min, WIDTH_FLOOR)
        return 1.0 / width, 0.5 * (fbar_min + fbar_max), fbar_min.copy(), fbar_max.copy()


#: Floor on the envelope width in (27)'s weight: the width is
#: (1 - a_min) fl fv, which reaches ~5e-3 at v_min; the floor only guards 1/0.
WIDTH_FLOOR = 1e-12

_BY_KEY = {
    "20": MinSquaredForces, "min-squared-forces": MinSquaredForces,
    "21": ShiftedSquaredForces, "shifted-squared-forces": ShiftedSquaredForces, "forster2004": ShiftedSquaredForces,
    "25": EnvelopeCentered, "envelope-centered": EnvelopeCentered,
    "27": EnvelopeWeighted, "envelope-weighted": EnvelopeWeighted, "rengifo2010": EnvelopeWeighted,
}
CRITERIA = ("20", "21", "25", "27")


def get_criterion(criterion, *, alpha=None) -> Criterion:
    """A criterion object from an equation number (``20``, ``"21"``...), a name,
    or a :class:`Criterion` (returned as is). ``alpha`` applies to (21) only
    (default 1/3).

    >>> get_criterion(21, alpha=0.2).alpha
    0.2
    >>> get_criterion("27").name
    'envelope-weighted'
    """
    if isinstance(criterion, Criterion):
        if alpha is not None and not isinstance(criterion, ShiftedSquaredForces):
            raise ValueError(f"alpha applies to criterion (21) only, not ({criterion.equation})")
        return criterion
    if isinstance(criterion, bool) or not isinstance(criterion, (int, str)):
        raise TypeError(f"criterion must be one of {CRITERIA} or a name, got {type(criterion).__name__} {criterion!r}")
    key = str(criterion).strip().lower().strip("()")
    if key not in _BY_KEY:
        raise ValueError(f"unknown criterion {criterion!r}; choose one of {', '.join(CRITERIA)} "
                         f"or a name: {', '.join(k for k in _BY_KEY if not k.isdigit())}")
    cls = _BY_KEY[key]
    if cls is ShiftedSquaredForces:
        return cls() if alpha is None else cls(alpha)
    if alpha is not None:
        raise ValueError(f"alpha applies to criterion (21) only, not ({cls.equation})")
    return cls()
