"""The contract of a muscle family: one class per published set of laws.

A family (as sympy's ``physics.biomechanics`` curve classes) names its source,
lists its parameters with units (:attr:`MuscleFamily.parameters`, which the
model-file schema validates), and provides small compiled scalar functions
that the closed-loop kernel composes. ``nmsim.muscle.families.FAMILIES`` maps
a model file's ``family = "..."`` to its class.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Parameter(NamedTuple):
    """One family parameter: ``unit`` (SI), ``description``, ``default`` (None:
    required in the model file), and validity: ``positive`` (> 0) or any
    finite, and ``above`` (a value it must exceed, e.g. Thelen's ``Flen > 1``,
    where its law divides by ``Flen - 1``; None: no such bound). ``optional``:
    the key may be absent from a model file (``default`` is then None and the
    family's row builder decides, e.g. millard2012's fitted curve properties),
    and the muscle's ``params`` then lacks it."""

    unit: str
    description: str
    default: float | None = None
    positive: bool = True
    above: float | None = None
    optional: bool = False


class MuscleFamily:
    """Contract for implementers (class attributes):

    1. ``name``: the ``family`` string of model files; ``citation``: the source.
    2. ``parameters``: ``{name: Parameter}`` in the order of the packed
       per-muscle parameter row (column ``k`` of the kernel's muscle table).
    3. compiled scalar laws (``@njit``), all normalized by ``fo`` where forces
       appear, named in each family module's docstring;
    4. :meth:`packed_row`: the muscle's row of the kernel's muscle table from
       its ``params`` (by default the parameters themselves, in order; a family
       may derive a longer row, as millard2012's Bézier curves).
    """

    name = "abstract"
    citation = ""
    parameters: dict = {}

    @classmethod
    def parameter_names(cls) -> tuple:
        return tuple(cls.parameters)

    @classmethod
    def packed_row(cls, params: dict, name: str = "(unnamed)") -> np.ndarray:
        """The kernel row of the muscle ``name`` (float64): ``params[k]`` for
        each parameter k, in :attr:`parameters` order."""
        return np.array([params[k] for k in cls.parameters], dtype=float)
