"""Force-sharing criteria: data plus one compiled function that returns the QP's terms.

At every control step the desired joint torque ``Gamma_d`` is shared among the
muscles by one quadratic program in normalized forces ``x_i = f_i / fo_i``::

    minimize  sum_i w_i (x_i - c_i)^2   subject to  R diag(fo) x = Gamma_d,  lb <= x <= ub

solved by :mod:`nmsim.control.force_sharing.qp`. A criterion supplies the terms
``(w, c, lb, ub)`` from the muscles' current state, through a compiled function
of the signature :data:`CRITERION_SIG`::

    terms(params, state, w, c, lb, ub) -> None

- ``params``: the criterion's own float64 parameters (e.g. ``alpha`` of (21));
- ``state``: one row per muscle, columns named by :data:`STATE_COLUMNS` (use the
  index constants ``FO``, ``FBAR_MIN``...): ``fo`` (N), the normalized envelope
  (12) ``fbar_min``, ``fbar_max``, its passive part ``fbar_passive`` = fp and
  active capacity ``fbar_active`` = fl fv (so ``fbar_max = fbar_passive +
  fbar_active``), the activation, ``lbar`` and ``vbar`` (1/s);
- ``w, c, lb, ub``: outputs, one entry per muscle (``w > 0``; ``ub`` may be inf).

Every backend and the initial state call the same function (the kernel
receives it as a numba first-class function), so a criterion never runs as
anything but itself.

Writing your own
----------------
Decorate a function with :func:`criterion_terms` and wrap it in
:class:`UserCriterion`::

    >>> import numpy as np
    >>> from nmsim.control.force_sharing.criteria import (FBAR_MAX, UserCriterion,
    ...                                                  criterion_terms)
    >>> @criterion_terms
    ... def weighted(params, state, w, c, lb, ub):
    ...     for i in range(w.shape[0]):
    ...         w[i] = 1.0 + params[0] * state[i, FBAR_MAX]
    ...         c[i] = 0.0
    ...         lb[i] = 0.0
    ...         ub[i] = np.inf
    >>> crit = UserCriterion("weighted", weighted, params=(10.0,))
    >>> crit.name
    'weighted'

then pass ``criterion=crit`` to :func:`nmsim.simulate` or
:func:`nmsim.simulate_batch`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit, types

from nmsim.errors import NmsimError, OptionTypeError, OptionValueError

#: Columns of the per-muscle state table given to a criterion (in this order).
STATE_COLUMNS = ("fo", "fbar_min", "fbar_max", "fbar_passive", "fbar_active", "activation", "lbar", "vbar")
FO, FBAR_MIN, FBAR_MAX, FBAR_PASSIVE, FBAR_ACTIVE, ACTIVATION, LBAR, VBAR = range(len(STATE_COLUMNS))
N_STATE = len(STATE_COLUMNS)

#: The compiled signature of a criterion's terms function.
CRITERION_SIG = types.void(types.float64[::1], types.float64[:, ::1], types.float64[::1],
                           types.float64[::1], types.float64[::1], types.float64[::1])
#: Its numba first-class function type (what the kernel receives).
CRITERION_TYPE = types.FunctionType(CRITERION_SIG)

#: Floor on the envelope width in (27)'s weight and on fl fv in activation-squared:
#: the width is (1 - a_min) fl fv, ~5e-3 at v_min; the floor only guards 1/0.
WIDTH_FLOOR = 1e-12


@njit(inline="always", cache=True, error_model="numpy")
def fill_state_row(row, fo, fbar_min, fbar_max, fbar_passive, fbar_active, activation, lbar, vbar):
    """Write one muscle's row of the state table (:data:`STATE_COLUMNS`; the
    one function that fills it, for the kernel, static optimization and the
    initial state). The envelope (12) is stored as a valid interval of
    tendon forces, ``0 <= fbar_min <= fbar_max`` (/fo): ``fbar_max`` floored
    at 0 (a tendon cannot push) and ``fbar_min`` clamped into ``[0,
    fbar_max]``. A family's envelope leaves that interval when the fiber
    shortens faster than its maximal velocity (Thelen's unfloored inverse
    force-velocity gives negative "forces" there, fbar_min > fbar_max below
    ``-(0.25 + 0.75 a_min) vmax``). Returns True when it had to clamp (the
    caller flags the tick, FLAG_ENVELOPE_CLAMPED)."""
    clamped = False
    hi = fbar_max
    if hi < 0.0:
        hi = 0.0
        clamped = True
    lo = fbar_min
    if lo < 0.0:
        lo = 0.0
        clamped = True
    if lo > hi:          # NaN compares False everywhere above: it is kept, for the QP to report
        lo = hi
        clamped = True
    row[FO] = fo
    row[FBAR_MIN] = lo
    row[FBAR_MAX] = hi
    row[FBAR_PASSIVE] = fbar_passive
    row[FBAR_ACTIVE] = fbar_active
    row[ACTIVATION] = activation
    row[LBAR] = lbar
    row[VBAR] = vbar
    return clamped


def criterion_terms(fn=None, *, cache=False):
    """Compile ``fn`` as a criterion's terms function (signature
    :data:`CRITERION_SIG`, numba ``error_model="numpy"``)."""
    def wrap(f):
        return njit(CRITERION_SIG, cache=cache, error_model="numpy")(f)
    return wrap if fn is None else wrap(fn)


class CriterionError(NmsimError, ValueError):
    """A criterion was given in a form nmsim cannot run."""


# ---------------------------------------------------------------- the built-in terms
@criterion_terms(cache=True)
def _terms_min_squared(params, state, w, c, lb, ub):
    """(20): w = 1, c = 0, x >= 0."""
    for i in range(w.shape[0]):
        w[i] = 1.0
        c[i] = 0.0
        lb[i] = 0.0
        ub[i] = np.inf


@criterion_terms(cache=True)
def _terms_shifted(params, state, w, c, lb, ub):
    """(21): w = 1, c = alpha = params[0], x >= 0."""
    for i in range(w.shape[0]):
        w[i] = 1.0
        c[i] = params[0]
        lb[i] = 0.0
        ub[i] = np.inf


@criterion_terms(cache=True)
def _terms_envelope_centered(params, state, w, c, lb, ub):
    """(25)-(26): w = 1, c = envelope centre, x in the envelope (12)."""
    for i in range(w.shape[0]):
        w[i] = 1.0
        c[i] = 0.5 * (state[i, FBAR_MIN] + state[i, FBAR_MAX])
        lb[i] = state[i, FBAR_MIN]
        ub[i] = state[i, FBAR_MAX]


@criterion_terms(cache=True)
def _terms_envelope_weighted(params, state, w, c, lb, ub):
    """(27): as (25) with w = 1 / envelope width."""
    for i in range(w.shape[0]):
        w[i] = 1.0 / max(state[i, FBAR_MAX] - state[i, FBAR_MIN], WIDTH_FLOOR)
        c[i] = 0.5 * (state[i, FBAR_MIN] + state[i, FBAR_MAX])
        lb[i] = state[i, FBAR_MIN]
        ub[i] = state[i, FBAR_MAX]


@criterion_terms(cache=True)
def _terms_activation_squared(params, state, w, c, lb, ub):
    """min sum a_i^2 with x = fp + a fl fv: w = 1/(fl fv)^2, c = fp, a in [a_min, 1]."""
    for i in range(w.shape[0]):
        act = max(state[i, FBAR_ACTIVE], WIDTH_FLOOR)
        w[i] = 1.0 / (act * act)
        c[i] = state[i, FBAR_PASSIVE]
        lb[i] = state[i, FBAR_MIN]
        ub[i] = state[i, FBAR_MAX]


# ---------------------------------------------------------------- criterion objects
@dataclass(frozen=True)
class Criterion:
    """Contract: a criterion has a ``name``, an ``equation`` label (the paper's
    number, or "" for criteria not in the paper), a compiled ``terms``
    function (:data:`CRITERION_SIG`) and float64 :meth:`params`."""

    name = "abstract"
    equation = ""
    summary = ""
    terms = None

    def params(self) -> np.ndarray:
        return np.zeros(1)

    @property
    def alpha(self) -> float:
        return float("nan")

    @property
    def label(self) -> str:
        """``(27)`` for the paper's criteria, else the name."""
        return f"({self.equation})" if self.equation else self.name

    def qp_terms(self, state):
        """``(w, c, lb, ub)`` for the state table ``state`` (n_muscles x
        N_STATE), by the same compiled function the kernel calls."""
        state = np.ascontiguousarray(state, dtype=float)
        n = state.shape[0]
        w, c, lb, ub = (np.empty(n) for _ in range(4))
        self.terms(np.ascontiguousarray(self.params(), dtype=float), state, w, c, lb, ub)
        return w, c, lb, ub

    def describe(self) -> dict:
        return {"criterion": self.equation or self.name, "name": self.name}


@dataclass(frozen=True)
class MinSquaredForces(Criterion):
    """Criterion (20): minimize ``sum (f_i/fo_i)^2`` subject to ``Gamma_d = R F``,
    ``f_i >= 0`` (Buchanan & Shreeve 1996)."""

    name = "min-squared-forces"
    equation = "20"
    summary = "(20) minimize sum (f/fo)^2, forces >= 0 (Buchanan & Shreeve 1996)"
    terms = staticmethod(_terms_min_squared)


@dataclass(frozen=True)
class ShiftedSquaredForces(Criterion):
    """Criterion (21): minimize ``sum (f_i/fo_i - alpha)^2`` subject to
    ``Gamma_d = R F``, ``f_i >= 0`` (Forster et al. 2004). ``alpha`` in [0, 1]
    sets the co-contraction; the paper tests ``alpha = 1/3``."""

    shift: float = 1.0 / 3.0
    name = "shifted-squared-forces"
    equation = "21"
    summary = "(21) minimize sum (f/fo - alpha)^2, forces >= 0: co-contraction set by alpha (Forster et al. 2004)"
    terms = staticmethod(_terms_shifted)

    def __post_init__(self):
        a = self.shift
        if isinstance(a, bool) or not isinstance(a, (int, float, np.floating, np.integer)):
            raise OptionTypeError(f"alpha must be a number in [0, 1], got {type(a).__name__} {a!r}")
        if not math.isfinite(a) or not 0.0 <= a <= 1.0:
            raise OptionValueError(f"alpha must be a number in [0, 1], got {a!r}")

    def params(self):
        return np.array([float(self.shift)])

    @property
    def alpha(self) -> float:
        return float(self.shift)

    def describe(self) -> dict:
        return {"criterion": self.equation, "name": self.name, "alpha": self.alpha}


@dataclass(frozen=True)
class EnvelopeCentered(Criterion):
    """Criterion (25): minimize ``sum (f_i/fo_i - alpha_i)^2`` subject to
    ``Gamma_d = R F`` and ``ft_min,i <= f_i <= ft_max,i`` (12), with the
    envelope centre ``alpha_i = fbar_min,i + (fbar_max,i - fbar_min,i)/2`` (26)."""

    name = "envelope-centered"
    equation = "25"
    summary = "(25) minimize distance to each envelope's centre (26), forces inside the envelope (12)"
    terms = staticmethod(_terms_envelope_centered)


@dataclass(frozen=True)
class EnvelopeWeighted(Criterion):
    """Criterion (27): as (25) with the weights ``w_i = 1/(fbar_max,i - fbar_min,i)``
    (the paper's proposal: a narrow envelope pulls hard towards its centre)."""

    name = "envelope-weighted"
    equation = "27"
    summary = "(27) as (25), weighted by 1/envelope width: the paper's proposal (Rengifo et al. 2010)"
    terms = staticmethod(_terms_envelope_weighted)


@dataclass(frozen=True)
class ActivationSquared(Criterion):
    """Minimize ``sum a_i^2`` (OpenSim static optimization's default). With
    ``f = fo (fp + a fl fv)`` it is the same separable QP in ``x = f/fo``:
    ``w_i = 1/(fl fv)^2``, ``c_i = fp``, bounds ``a in [a_min, 1]``, i.e. the
    envelope (12).

    Exact where the force is linear in the activation at the fiber's
    velocity: always for rengifo2010 ((12): fv depends on v alone), for
    millard2012 (``a fal fv(v) + fpe + beta v``, Millard et al. 2013 eq 8) and for a
    rigid tendon (static optimization at the motion's velocity), but for the
    thelen2003 family only at ``v = 0``: Thelen's force-velocity law scales the
    velocity by ``0.25 + 0.75 a``, so away from isometry ``f(a)`` is not linear
    and the criterion minimizes ``sum ((f/fo - fp)/(f(1)/fo - fp))^2``, the
    activation read off the line through ``f(0) = fp`` and ``f(1)``, not
    ``sum a^2`` exactly (the bounds are exact: ``f(a_min)``, ``f(1)``)."""

    name = "activation-squared"
    equation = ""
    summary = "minimize sum a^2, activations in [a_min, 1] (OpenSim static optimization's default)"
    terms = staticmethod(_terms_activation_squared)


@dataclass(frozen=True)
class UserCriterion(Criterion):
    """A user-defined criterion: ``name``, a compiled ``terms`` function (from
    :func:`criterion_terms`) and its ``params`` (a sequence of floats)."""

    user_name: str = ""
    user_terms: object = None
    user_params: tuple = field(default=(0.0,))

    def __init__(self, name, terms, params=(0.0,)):
        object.__setattr__(self, "user_name", name)
        object.__setattr__(self, "user_terms", terms)
        object.__setattr__(self, "user_params", tuple(float(p) for p in np.atleast_1d(params)) or (0.0,))
        self.__post_init__()

    def __post_init__(self):
        if not isinstance(self.user_name, str) or not self.user_name.strip():
            raise CriterionError(f"a user criterion needs a non-empty name, got {self.user_name!r}")
        sigs = getattr(self.user_terms, "nopython_signatures", None)
        if not sigs or all(s.args != CRITERION_SIG.args for s in sigs):
            raise CriterionError(
                f"criterion {self.user_name!r}: terms must be compiled with the criterion signature; "
                f"decorate it with nmsim.control.force_sharing.criteria.criterion_terms")

    @property
    def name(self):
        return self.user_name

    @property
    def terms(self):
        return self.user_terms

    def params(self):
        return np.array(self.user_params, dtype=float)

    def describe(self) -> dict:
        return {"criterion": self.user_name, "name": self.user_name, "params": list(self.user_params),
                "user_defined": True}


_BY_KEY = {
    "20": MinSquaredForces, "min-squared-forces": MinSquaredForces,
    "21": ShiftedSquaredForces, "shifted-squared-forces": ShiftedSquaredForces, "forster2004": ShiftedSquaredForces,
    "25": EnvelopeCentered, "envelope-centered": EnvelopeCentered,
    "27": EnvelopeWeighted, "envelope-weighted": EnvelopeWeighted, "rengifo2010": EnvelopeWeighted,
    "activation-squared": ActivationSquared,
}
#: The built-in criteria, by their usual key.
CRITERIA = ("20", "21", "25", "27", "activation-squared")


def list_criteria() -> list[tuple[str, str]]:
    """``(key, one-line summary)`` of each built-in criterion.

    >>> [k for k, _ in list_criteria()]
    ['20', '21', '25', '27', 'activation-squared']
    """
    return [(k, _BY_KEY[k].summary) for k in CRITERIA]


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
            raise OptionValueError(f"alpha applies to criterion (21) only, not {criterion.label}")
        return criterion
    if isinstance(criterion, bool) or not isinstance(criterion, (int, str)):
        raise OptionTypeError(f"criterion must be one of {', '.join(CRITERIA)}, a name or a Criterion, "
                              f"got {type(criterion).__name__} {criterion!r}")
    key = str(criterion).strip().lower().strip("()")
    if key not in _BY_KEY:
        raise OptionValueError(f"unknown criterion {criterion!r}; choose one of {', '.join(CRITERIA)} "
                               f"or a name: {', '.join(k for k in _BY_KEY if not k.isdigit())}")
    cls = _BY_KEY[key]
    if cls is ShiftedSquaredForces:
        return cls() if alpha is None else cls(alpha)
    if alpha is not None:
        raise OptionValueError(f"alpha applies to criterion (21) only, not {cls().label}")
    return cls()
