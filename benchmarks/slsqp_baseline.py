"""The naive baseline: the force-sharing QP by ``scipy.optimize.minimize(method="SLSQP")``.

What a user would write first; kept only as the baseline (a) of
``benchmarks/bench.py`` and never used by the simulator (so it is not part of
the installed package). Same problem and result fields as
:func:`nmsim.control.force_sharing.qp.solve_qp`.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from scipy.optimize import minimize


def solve_qp_slsqp(w, c, lb, ub, A, b):
    """Minimize ``sum w (x - c)^2`` s.t. ``A x = b``, ``lb <= x <= ub`` with SLSQP.
    ``status`` is 0 on success, 1 when SLSQP reports failure (its ``x`` kept)."""
    w, c, lb, ub = (np.asarray(v, dtype=float) for v in (w, c, lb, ub))
    A, b = np.asarray(A, dtype=float), np.asarray(b, dtype=float)
    x0 = np.clip(c, lb, ub)
    res = minimize(
        lambda x: float(np.sum(w * (x - c) ** 2)), x0, jac=lambda x: 2.0 * w * (x - c),
        method="SLSQP", bounds=list(zip(lb, np.where(np.isinf(ub), None, ub))),
        constraints=[{"type": "eq", "fun": lambda x: A @ x - b, "jac": lambda x: A}],
        options={"ftol": 1e-12, "maxiter": 200},
    )
    x = np.clip(res.x, lb, ub)
    return SimpleNamespace(x=x, status=0 if res.success else 1, iterations=int(res.nit), torque_achieved=A @ x)
