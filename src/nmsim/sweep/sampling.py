"""Sampling plans of a sweep: the points of a grid, or of the unit hypercube.

Every random plan first draws points ``u`` in ``[0, 1)^d`` and then maps each
column through its parameter's inverse CDF (:meth:`nmsim.sweep.spec.Parameter.from_unit`),
so a normal, log-uniform or categorical parameter works with every method:

- ``"random"``: independent uniform draws, ``numpy.random.default_rng(seed)``;
- ``"sobol"``: a scrambled Sobol sequence (``scipy.stats.qmc.Sobol``), space
  filling; its balance is best when ``n`` is a power of 2;
- ``"saltelli"``: Saltelli's design for Sobol sensitivity indices
  (``SALib.sample.sobol.sample``): ``n * (d + 2)`` points, or ``n * (2 d + 2)``
  with second-order indices, in the order ``SALib.analyze.sobol.analyze`` expects.

>>> grid_indices([2, 3]).tolist()
[[0, 0], [0, 1], [0, 2], [1, 0], [1, 1], [1, 2]]
>>> unit_sample("random", 4, 2, seed=1).shape
(4, 2)
>>> unit_sample("saltelli", 8, 3, seed=1).shape
(40, 3)
"""

from __future__ import annotations

import warnings

import numpy as np

__all__ = ["METHODS", "RANDOM_METHODS", "grid_indices", "n_points", "unit_sample"]

#: Sampling methods of ``[sample] method``.
METHODS = ("grid", "random", "sobol", "saltelli")
#: The methods that draw points in the unit hypercube (parameters give bounds or distributions).
RANDOM_METHODS = ("random", "sobol", "saltelli")


def grid_indices(sizes) -> np.ndarray:
    """All index combinations of a grid with ``sizes`` values per axis, the last
    axis varying fastest: shape ``(prod(sizes), len(sizes))``."""
    sizes = [int(s) for s in sizes]
    if not sizes:
        return np.zeros((1, 0), dtype=np.int64)
    return np.indices(sizes).reshape(len(sizes), -1).T.astype(np.int64)


def n_points(method: str, n: int, d: int, second_order: bool = False) -> int:
    """Number of points ``unit_sample`` returns."""
    if method == "saltelli":
        return n * (2 * d + 2 if second_order else d + 2)
    return n


def unit_sample(method: str, n: int, d: int, *, seed: int, second_order: bool = False) -> np.ndarray:
    """``n_points(method, n, d)`` points in ``[0, 1)^d`` (rows), reproducible from ``seed``."""
    if method == "random":
        return np.random.default_rng(seed).random((n, d))
    if method == "sobol":
        from scipy.stats import qmc

        with warnings.catch_warnings():  # "balance properties ... n = 2^m": documented, not an error
            warnings.simplefilter("ignore", UserWarning)
            return qmc.Sobol(d, scramble=True, seed=seed).random(n)
    if method == "saltelli":
        from SALib.sample import sobol as salib_sobol

        problem = {"num_vars": d, "names": [f"x{i}" for i in range(d)], "bounds": [[0.0, 1.0]] * d}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            u = salib_sobol.sample(problem, n, calc_second_order=second_order, scramble=True, seed=seed)
        return np.clip(np.asarray(u, dtype=float), 0.0, np.nextafter(1.0, 0.0))
    raise ValueError(f"unknown sampling method {method!r}; choose one of {', '.join(METHODS)}")
