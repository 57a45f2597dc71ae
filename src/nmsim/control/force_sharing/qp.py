"""Exact force-sharing QP of Rengifo et al. (2010), specialised to its structure.

At every control step the desired joint torque ``Gamma_d`` (N m, ``m`` rows) is
distributed over ``n`` muscles (``n = 6`` in the paper, never assumed here).
In normalized forces ``x_i = f_i / fo_i`` (dimensionless) every criterion of the
paper is the separable, strictly convex QP

    minimize    sum_i w_i (x_i - c_i)^2                      (w_i > 0)
    subject to  A x = b,          A = R diag(fo)   (m x n, N m)
                lb_i <= x_i <= ub_i                          (ub_i may be +inf)

with ``b = Gamma_d`` (N m) and

* (20)  w = 1, c = 0,                   lb = 0, ub = +inf;
* (21)  w = 1, c = alpha,               lb = 0, ub = +inf   (alpha = 1/3 in Sec. 5);
* (25)  w = 1, c = (lb + ub)/2 = (26),  lb, ub = the normalized force envelope (12);
* (27)  as (25) with w_i = 1/(ub_i - lb_i).

The criteria objects build ``(w, c, lb, ub, A, b)``; this module only solves.

Method (exact, finite)
----------------------
Semismooth Newton on the ``m`` equality multipliers ``lambda`` (N m per unit
normalized force squared, i.e. the units of ``w / A``).  For any ``lambda``

    x(lambda) = clip(c + A^T lambda / (2 w), lb, ub)

satisfies stationarity, complementarity and the bounds exactly; the only
remaining KKT condition is ``F(lambda) = A x(lambda) - b = 0``, the gradient of
the concave, piecewise-quadratic dual.  Each iteration takes the Newton
direction ``(J + mu I) d = -F`` with the generalized Jacobian
``J = A diag(free / (2 w)) A^T`` (``mu = 0`` unless a Cholesky pivot is below
1e-14 of its diagonal, then a Levenberg term ``mu = 1e-13 trace``), followed by
an *exact* line search on the dual: ``phi'(t) = d.(b - A x(lambda + t d))`` is
monotone and piecewise linear with at most ``2 n`` breakpoints, so its root is
found by evaluating the breakpoints and interpolating inside the bracketing
piece.  On the final piece the full Newton step solves ``A x = b`` exactly on
the identified free set, so the iteration stops when the residual is at
roundoff: ``|F_j| <= 1e-13 (|b_j| + sum_k |A_jk x_k|)`` for every row ``j``
(or, when ill-conditioning puts the roundoff floor higher, ``|F_j| <= 1e-13`` of
the scale that includes ``|A^T lambda|/(2w)`` of the free variables and
``<= 1e-10 (|b_j| + sum_k |A_jk x_k|)``).
If ``lambda`` grows so large that ``c + A^T lambda/(2w)`` loses 8 digits, or the
iteration does not converge, ``b`` is on the edge of ``Z`` to roundoff and (for
m = 2) the edge solution below is used instead: status ``QP_OPTIMAL`` when ``b``
is within the feasibility tolerance of it, else ``QP_INFEASIBLE_FALLBACK``
(possible only within 1e-12 of a sharp vertex of ``Z``).
Typical iteration counts are 1-4 for the paper's problem.  The Newton solve
supports any small ``m``; the infeasibility machinery below needs ``m <= 2``.

Feasibility (exact, ``m <= 2``)
-------------------------------
The Newton solve runs first: a converged iterate is a box-feasible ``x`` with
``A x = b`` to the residual tolerance above, which certifies feasibility, so the
test below runs only when the Newton solve fails (it is then what tells an
infeasible ``b`` from one on the edge of ``Z``).
The achievable torques ``Z = {A x : lb <= x <= ub}`` form an interval (m = 1)
or a zonotope, i.e. a convex polygon (m = 2).  ``b`` is feasible iff for every
facet normal ``d`` (unit vector perpendicular to a column ``a_k``, both signs)
``d.b <= h(d) = sum_k max(d.a_k lb_k, d.a_k ub_k)``, with tolerance
``_FEAS_RTOL = 1e-12`` times ``|b|_1 + sum_k |a_k| max|finite bound_k|``.  ``h(d) = +inf``
when some ``k`` has ``d.a_k > 0`` and ``ub_k = +inf`` (or ``d.a_k < 0`` and
``lb_k = -inf``).  The directions ``+-a_k0/|a_k0|`` of the longest column are
tested too, which makes the test exact for a rank-1 ``A`` (segment ``Z``).

Infeasible fallback (never raise, never a silent wrong answer)
--------------------------------------------------------------
When ``b`` is outside ``Z`` (this happens for (25)/(27) when the envelopes
cannot produce ``Gamma_d``), the solver returns status
``QP_INFEASIBLE_FALLBACK`` and

1. computes ``b*``, the achievable torque closest to ``b`` in the Euclidean
   norm (N m): the projection of ``b`` on ``Z``.  For m = 2 it is the nearest
   point over the polygon's edges; an infinite bound is replaced by
   ``+-_INF_CAP = 1e6`` (normalized units) *for this construction only*, so a
   torque that would need more than 1e6 fo is not reproduced;
2. solves the criterion restricted to ``A x = b*``.  On the boundary the
   multipliers diverge, so this is done directly: with ``d`` the outward normal
   of the edge that contains ``b*`` (``(b - b*)/|b - b*|`` when ``b*`` is
   inside that edge), variables with ``d.a_i > eps`` go to ``ub_i``, those with
   ``d.a_i < -eps`` go to ``lb_i`` (``eps = 1e-13 |a_i|``), and the remaining
   columns (parallel to the edge, including zero columns) solve the 1-row QP
   along the edge direction with the same Newton routine (m = 1).  For m = 1
   the interval end is taken: ``a_i > 0`` to the bound on the side of ``b``,
   zero columns to ``clip(c_i)``.

``x`` is in the box and ``A x = b*`` (reported as ``torque_achieved``).
For ``m > 2`` there is no feasibility test; an infeasible ``b`` shows as
``QP_MAX_ITER`` (dual unbounded), never as ``QP_OPTIMAL``.

Compiled interface
------------------
``qp_solve(w, c, lb, ub, A, b, x_out, work) -> (status, iterations)`` is a
numba ``@njit(cache=True)`` function that allocates nothing: ``work`` is a
float64 1-D array of at least ``qp_work_size(n, m)`` entries, ``A`` is any
float64 2-D array (copied into ``work``).  On return ``work[:m]`` holds the
multipliers ``lambda`` of a ``QP_OPTIMAL`` solve;
``qp_solve_warm`` starts from them (useful at 1 kHz, where consecutive
problems are close).  ``solve_qp`` is the validating Python wrapper.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = [
    "QP_BAD_INPUT",
    "QP_INFEASIBLE_FALLBACK",
    "QP_MAX_ITER",
    "QP_OPTIMAL",
    "QP_STATUS_REASON",
    "QPResult",
    "qp_solve",
    "qp_solve_warm",
    "qp_work_size",
    "solve_qp",
]

QP_OPTIMAL = 0
"""Exact optimum: KKT satisfied, ``|A x - b|`` at roundoff (1e-13 relative)."""
QP_INFEASIBLE_FALLBACK = 1
"""``b`` outside the achievable set: closest achievable torque ``b*``, then the criterion on ``A x = b*``."""
QP_MAX_ITER = 2
"""Iteration limit hit (or dual unbounded for m > 2): last iterate returned, inside the box, flagged."""
QP_BAD_INPUT = 3
"""NaN/inf in w, c, b or A, w <= 0, NaN or lb > ub, or inconsistent shapes: x filled with NaN."""

QP_STATUS_REASON = {
    QP_OPTIMAL: "optimal",
    QP_INFEASIBLE_FALLBACK: "desired torque not achievable: closest achievable torque used, then the criterion",
    QP_MAX_ITER: "iteration limit reached: last iterate returned (inside the box), increase max_iter or check the data",
    QP_BAD_INPUT: "bad input (non-finite w, c, A or b, w <= 0, lb > ub, or shapes): x is NaN",
}

_MAX_ITER = 100
"""Newton iterations per solve; the paper's problems take 1-4."""
_RES_RTOL = 1e-13
"""Converged when |A x - b|_j <= _RES_RTOL * (roundoff scale of row j) (about 450 eps)."""
_RES_FLOOR = 1e-10
"""Also converged when |F_j| is below _RES_RTOL of its roundoff scale including |A^T lambda|/(2w) and below this."""
_RES_LOOSE = 1e-10
"""If the line search stalls at roundoff, the iterate is accepted when the residual is below this."""
_FEAS_RTOL = 1e-12
"""Relative tolerance of the zonotope feasibility test."""
_PAR_RTOL = 1e-13
"""Column a_k counts as parallel to an edge (normal d) when |d.a_k| <= _PAR_RTOL |a_k|."""
_PIVOT_RTOL = 1e-14
"""A Cholesky pivot below this fraction of its diagonal means a singular Jacobian."""
_LM_RTOL = 1e-13
"""Levenberg term mu = _LM_RTOL * trace(J) used when the Jacobian is singular."""
_SLOPE_RTOL = 1e-24
"""Beyond the last breakpoint a dual slope below this fraction means an unbounded dual."""
_BLOWUP = 1e8
"""|A^T lambda/(2w)| beyond this multiple of |x| loses 8 digits: treated as b on the edge of Z."""
_FLAT_RTOL = 1e-14
"""In the line search a dual slope phi' below this fraction of its terms is zero."""
_INF_CAP = 1e6
"""Finite stand-in (normalized force) for an infinite bound, only to project b on Z."""

# core return codes (internal)
_C_CONV = 0
_C_UNBOUNDED = 1
_C_MAXIT = 2


@njit(cache=True)
def qp_work_size(n, m):
    """Length of the float64 workspace for ``n`` variables and ``m`` rows (njit and Python)."""
    return 9 * n + m * n + 2 * m * m + 3 * m + 2


# --------------------------------------------------------------------------- core
@njit(cache=True, error_model="numpy")
def _line_search(lb, ub, w, m, n, b, u, s, q, bp, F, dl, Af):
    """Exact maximization of the dual along ``dl``; returns (t, unbounded)."""
    phi0 = 0.0
    db = 0.0
    for j in range(m):
        phi0 -= dl[j] * F[j]
        db += dl[j] * b[j]
    if not (phi0 > 0.0):
        return 0.0, False
    nb = 0
    for k in range(n):
        qk = 0.0
        for j in range(m):
            qk += Af[j * n + k] * dl[j]
        q[k] = qk
        sk = qk / (2.0 * w[k])
        s[k] = sk
        if sk == 0.0 or not (lb[k] < ub[k]):
            continue
        if sk > 0.0:
            t1 = (lb[k] - u[k]) / sk
            t2 = (ub[k] - u[k]) / sk
        else:
            t1 = (ub[k] - u[k]) / sk
            t2 = (lb[k] - u[k]) / sk
        if t1 > 0.0 and t1 < np.inf:
            bp[nb] = t1
            nb += 1
        if t2 > 0.0 and t2 < np.inf:
            bp[nb] = t2
            nb += 1
    tL = 0.0
    pL = phi0
    tR = np.inf
    pR = 0.0
    for i in range(nb):
        t = bp[i]
        if t <= tL or t >= tR:
            continue  # phi' is monotone: sign already known
        p = db
        psc = abs(db)
        for k in range(n):
            xk = u[k] + t * s[k]
            if xk < lb[k]:
                xk = lb[k]
            if xk > ub[k]:
                xk = ub[k]
            p -= q[k] * xk
            psc += abs(q[k] * xk)
        # phi' at roundoff counts as zero: stop at the first flat point, which
        # keeps lambda small (no cancellation in c + A^T lambda / (2 w))
        if p > _FLAT_RTOL * psc:
            tL = t
            pL = p
        else:
            tR = t
            pR = p
    if tR < np.inf:
        den = pL - pR
        if den > 0.0:
            return tL + (tR - tL) * (pL / den), False
        return tR, False
    # beyond every breakpoint: only variables with an infinite far bound still move
    slope = 0.0
    sabs = 0.0
    for k in range(n):
        sk = s[k]
        if sk == 0.0 or not (lb[k] < ub[k]):
            continue
        v = q[k] * sk
        sabs += v
        if (sk > 0.0 and ub[k] == np.inf) or (sk < 0.0 and lb[k] == -np.inf):
            slope += v
    if slope > _SLOPE_RTOL * sabs and slope > 0.0:
        return tL + pL / slope, False
    return tL, True


@njit(cache=True, error_model="numpy")
def _core(w, c, lb, ub, Af, m, n, b, x, lam, ws, maxit):
    """Semismooth Newton on lambda.  Returns (code, iterations); x = x(lambda)."""
    u = ws[0:n]
    s = ws[n : 2 * n]
    q = ws[2 * n : 3 * n]
    bp = ws[3 * n : 5 * n]
    o = 5 * n
    J = ws[o : o + m * m]
    o += m * m
    L = ws[o : o + m * m]
    o += m * m
    F = ws[o : o + m]
    o += m
    dl = ws[o : o + m]
    it = 0
    while True:
        # primal point x(lambda) and residual F = A x - b
        for k in range(n):
            t = 0.0
            for j in range(m):
                t += Af[j * n + k] * lam[j]
            uk = c[k] + t / (2.0 * w[k])
            u[k] = uk
            if uk < lb[k]:
                uk = lb[k]
            if uk > ub[k]:
                uk = ub[k]
            x[k] = uk
        conv = True
        loose = True
        for j in range(m):
            r = -b[j]
            sc = abs(b[j])
            scl = 0.0  # roundoff carried by free x_k = c_k + A^T lambda / (2 w_k)
            for k in range(n):
                ajk = Af[j * n + k]
                v = ajk * x[k]
                r += v
                sc += abs(v)
                if lb[k] < u[k] and u[k] < ub[k]:
                    e = 0.0
                    for l2 in range(m):
                        e += abs(Af[l2 * n + k] * lam[l2])
                    scl += abs(ajk) * e / (2.0 * w[k])
            F[j] = r
            ar = abs(r)
            if ar > _RES_RTOL * sc and (ar > _RES_RTOL * (sc + scl) or ar > _RES_FLOOR * sc):
                conv = False
            if ar > _RES_LOOSE * sc:
                loose = False
        if conv:
            return _C_CONV, it
        if it >= maxit:
            return _C_MAXIT, it
        # lambda so large that c + A^T lambda/(2w) cancels: b is on the edge of
        # Z to roundoff (the caller then solves on that edge directly)
        for k in range(n):
            if lb[k] < u[k] and u[k] < ub[k]:
                e = 0.0
                for j in range(m):
                    e += abs(Af[j * n + k] * lam[j])
                if e / (2.0 * w[k]) > _BLOWUP * (1.0 + abs(c[k]) + abs(x[k])):
                    return _C_UNBOUNDED, it
        it += 1
        # generalized Jacobian J = A diag(free/(2w)) A^T (lower triangle)
        for j in range(m * m):
            J[j] = 0.0
        trf = 0.0
        for k in range(n):
            h = 1.0 / (2.0 * w[k])
            free = lb[k] < ub[k] and u[k] >= lb[k] and u[k] <= ub[k]
            for j in range(m):
                ajk = Af[j * n + k]
                trf += ajk * ajk * h
                if free:
                    ah = ajk * h
                    for l2 in range(j + 1):
                        J[j * m + l2] += ah * Af[l2 * n + k]
        tr = 0.0
        for j in range(m):
            tr += J[j * m + j]
        # Cholesky of J + mu I, Levenberg term only if singular
        mu = 0.0
        for attempt in range(2):
            ok = True
            for j in range(m):
                djj = J[j * m + j] + mu
                d = djj
                for l2 in range(j):
                    d -= L[j * m + l2] * L[j * m + l2]
                if not (d > _PIVOT_RTOL * djj) or not (d > 0.0):
                    ok = False
                    break
                L[j * m + j] = np.sqrt(d)
                for i in range(j + 1, m):
                    v = J[i * m + j]
                    for l2 in range(j):
                        v -= L[i * m + l2] * L[j * m + l2]
                    L[i * m + j] = v / L[j * m + j]
            if ok:
                break
            mu = _LM_RTOL * tr
            if not (mu > 0.0):
                mu = _LM_RTOL * trf
            if not (mu > 0.0):
                mu = 1.0
        # solve L L^T dl = -F
        for j in range(m):
            v = -F[j]
            for l2 in range(j):
                v -= L[j * m + l2] * dl[l2]
            dl[j] = v / L[j * m + j]
        for j in range(m - 1, -1, -1):
            v = dl[j]
            for i in range(j + 1, m):
                v -= L[i * m + j] * dl[i]
            dl[j] = v / L[j * m + j]
        t, unbounded = _line_search(lb, ub, w, m, n, b, u, s, q, bp, F, dl, Af)
        if unbounded:
            return _C_UNBOUNDED, it
        moved = False
        for j in range(m):
            nl = lam[j] + t * dl[j]
            if nl != lam[j]:
                moved = True
            lam[j] = nl
        if not moved:  # stalled at roundoff
            if loose:
                return _C_CONV, it
            return _C_MAXIT, it


# ------------------------------------------------------------------ one-row solve
@njit(cache=True, error_model="numpy")
def _end_point(w, c, lb, ub, row, n, sgn, x):
    """x at the end of the achievable interval of row.x in direction sgn (+1/-1)."""
    for k in range(n):
        a = row[k] * sgn
        if a > 0.0:
            x[k] = ub[k]
        elif a < 0.0:
            x[k] = lb[k]
        else:
            x[k] = min(max(c[k], lb[k]), ub[k])


@njit(cache=True, error_model="numpy")
def _solve_1row(w, c, lb, ub, row, n, beta, x, lam1, ws, maxit, warm):
    """m = 1 problem row.x = beta[0]; returns (status, iterations)."""
    lo = 0.0
    hi = 0.0
    sc = abs(beta[0])
    for k in range(n):
        a = row[k]
        if a == 0.0:
            continue
        if lb[k] == ub[k]:  # fixed variable (finite)
            lo += a * lb[k]
            hi += a * lb[k]
            sc += abs(a * lb[k])
            continue
        if a > 0.0:
            lo += a * lb[k]
            hi += a * ub[k]
        else:
            lo += a * ub[k]
            hi += a * lb[k]
        if abs(lb[k]) < np.inf:
            sc += abs(a * lb[k])
        if abs(ub[k]) < np.inf:
            sc += abs(a * ub[k])
    tol = _FEAS_RTOL * sc
    if beta[0] > hi + tol:
        _end_point(w, c, lb, ub, row, n, 1.0, x)
        return QP_INFEASIBLE_FALLBACK, 0
    if beta[0] < lo - tol:
        _end_point(w, c, lb, ub, row, n, -1.0, x)
        return QP_INFEASIBLE_FALLBACK, 0
    if not warm:
        lam1[0] = 0.0
    code, it = _core(w, c, lb, ub, row, 1, n, beta, x, lam1, ws, maxit)
    if code == _C_CONV:
        return QP_OPTIMAL, it
    if code == _C_UNBOUNDED:  # beta within tol of an interval end
        r = -beta[0]
        for k in range(n):
            r += row[k] * x[k]
        _end_point(w, c, lb, ub, row, n, 1.0 if r < 0.0 else -1.0, x)
        return QP_OPTIMAL, it
    return QP_MAX_ITER, it


# ----------------------------------------------------------------- two-row pieces
@njit(cache=True, error_model="numpy")
def _scale2(lb, ub, Af, n, b):
    """Torque scale |b|_1 + sum_k |a_k| max|finite bound_k| (N m) of the m = 2 tolerances."""
    sc = abs(b[0]) + abs(b[1])
    for k in range(n):
        bb = 0.0
        if abs(lb[k]) < np.inf:
            bb = abs(lb[k])
        if abs(ub[k]) < np.inf and abs(ub[k]) > bb:
            bb = abs(ub[k])
        sc += np.hypot(Af[k], Af[n + k]) * bb
    return sc


@njit(cache=True, error_model="numpy", inline="always")
def _side(d0, d1, a0, a1, norm):
    """Which way column ``a = (a0, a1)`` (length ``norm``) points across a face
    with normal ``d``: +1 (out, the variable sits at its upper bound on that face),
    -1 (in, lower bound), 0 (parallel to the face, within _PAR_RTOL)."""
    sk = d0 * a0 + d1 * a1
    tiny = _PAR_RTOL * norm
    if sk > tiny:
        return 1
    if sk < -tiny:
        return -1
    return 0


@njit(cache=True, error_model="numpy")
def _feasible2(lb, ub, Af, n, b, nrm):
    """Exact zonotope test b in {A x : lb <= x <= ub} for m = 2 (tolerance _FEAS_RTOL).
    ``nrm`` (length n) is scratch: it receives the column norms, computed once."""
    kmax = -1
    nmax = 0.0
    for k in range(n):
        nk = np.hypot(Af[k], Af[n + k])
        nrm[k] = nk
        if nk > nmax:
            nmax = nk
            kmax = k
    if kmax < 0:  # A = 0: Z = {0}
        return b[0] == 0.0 and b[1] == 0.0
    tol = _FEAS_RTOL * _scale2(lb, ub, Af, n, b)
    for jj in range(n + 1):
        j = jj if jj < n else kmax
        nj = nrm[j]
        if nj == 0.0:
            continue
        if jj < n:  # normal of the edges parallel to column j
            d0 = -Af[n + j] / nj
            d1 = Af[j] / nj
        else:  # along the longest column (exactness for rank-1 A)
            d0 = Af[j] / nj
            d1 = Af[n + j] / nj
        for sg in range(2):
            if sg == 1:
                d0 = -d0
                d1 = -d1
            db = d0 * b[0] + d1 * b[1]
            h = 0.0
            infinite = False
            for k in range(n):
                a0 = Af[k]
                a1 = Af[n + k]
                sk = d0 * a0 + d1 * a1
                side = _side(d0, d1, a0, a1, nrm[k])
                if side > 0:
                    if ub[k] == np.inf:
                        infinite = True
                        break
                    h += sk * ub[k]
                elif side < 0:
                    if lb[k] == -np.inf:
                        infinite = True
                        break
                    h += sk * lb[k]
                # |sk| <= tiny: column parallel to the edge, contributes 0
            if infinite:
                continue
            if db > h + tol:
                return False
    return True


@njit(cache=True, error_model="numpy")
def _capped(v):
    if v > _INF_CAP:
        return _INF_CAP
    if v < -_INF_CAP:
        return -_INF_CAP
    return v


@njit(cache=True, error_model="numpy")
def _fallback2(w, c, lb, ub, Af, n, b, x, sublb, subub, srow, beta, lam1, ws, maxit):
    """Projection of b on the polygon Z, then the criterion on that edge.

    Returns (status of the 1-row solve, iterations)."""
    best = np.inf
    bj = -1
    bsg = 1.0
    bbeta = 0.0
    for j in range(n):
        nj = np.hypot(Af[j], Af[n + j])
        if nj == 0.0:
            continue
        e0 = Af[j] / nj
        e1 = Af[n + j] / nj
        for sgi in range(2):
            sg = 1.0 if sgi == 0 else -1.0
            d0 = -e1 * sg
            d1 = e0 * sg
            p0 = 0.0
            p1 = 0.0
            lo = 0.0
            hi = 0.0
            for k in range(n):
                a0 = Af[k]
                a1 = Af[n + k]
                side = _side(d0, d1, a0, a1, np.hypot(a0, a1))
                if side > 0:
                    v = _capped(ub[k])
                    p0 += a0 * v
                    p1 += a1 * v
                elif side < 0:
                    v = _capped(lb[k])
                    p0 += a0 * v
                    p1 += a1 * v
                else:
                    ek = e0 * a0 + e1 * a1
                    vl = ek * _capped(lb[k])
                    vu = ek * _capped(ub[k])
                    lo += min(vl, vu)
                    hi += max(vl, vu)
            be = e0 * (b[0] - p0) + e1 * (b[1] - p1)
            if be < lo:
                be = lo
            if be > hi:
                be = hi
            r0 = b[0] - p0 - be * e0
            r1 = b[1] - p1 - be * e1
            dist = r0 * r0 + r1 * r1
            if dist < best:
                best = dist
                bj = j
                bsg = sg
                bbeta = be
    if bj < 0:  # A = 0: Z = {0}, every x gives A x = 0
        for k in range(n):
            x[k] = min(max(c[k], lb[k]), ub[k])
        return QP_OPTIMAL, 0
    nj = np.hypot(Af[bj], Af[n + bj])
    e0 = Af[bj] / nj
    e1 = Af[n + bj] / nj
    d0 = -e1 * bsg
    d1 = e0 * bsg
    for k in range(n):
        a0 = Af[k]
        a1 = Af[n + k]
        side = _side(d0, d1, a0, a1, np.hypot(a0, a1))
        if side > 0:
            v = _capped(ub[k])
            sublb[k] = v
            subub[k] = v
            srow[k] = 0.0
        elif side < 0:
            v = _capped(lb[k])
            sublb[k] = v
            subub[k] = v
            srow[k] = 0.0
        else:
            sublb[k] = lb[k]
            subub[k] = ub[k]
            srow[k] = e0 * a0 + e1 * a1
    beta[0] = bbeta
    return _solve_1row(w, c, sublb, subub, srow, n, beta, x, lam1, ws, maxit, False)


# ------------------------------------------------------------------- entry points
@njit(cache=True, error_model="numpy")
def _qp_solve_impl(w, c, lb, ub, A, b, x_out, work, warm, maxit):
    n = x_out.shape[0]
    m = A.shape[0]
    bad = (
        w.shape[0] != n
        or c.shape[0] != n
        or lb.shape[0] != n
        or ub.shape[0] != n
        or A.shape[1] != n
        or b.shape[0] != m
        or work.shape[0] < qp_work_size(n, m)
    )
    if not bad:
        for k in range(n):
            if (not np.isfinite(w[k])) or not (w[k] > 0.0) or not np.isfinite(c[k]):
                bad = True
            elif np.isnan(lb[k]) or np.isnan(ub[k]) or lb[k] > ub[k]:
                bad = True
            elif lb[k] == np.inf or ub[k] == -np.inf:
                bad = True
        for j in range(m):
            if not np.isfinite(b[j]):
                bad = True
            for k in range(n):
                if not np.isfinite(A[j, k]):
                    bad = True
    if bad:
        for k in range(n):
            x_out[k] = np.nan
        return QP_BAD_INPUT, 0
    # workspace layout
    lam = work[0:m]
    o = m
    Af = work[o : o + m * n]
    o += m * n
    sublb = work[o : o + n]
    o += n
    subub = work[o : o + n]
    o += n
    srow = work[o : o + n]
    o += n
    beta = work[o : o + 1]
    lam1 = work[o + 1 : o + 2]
    o += 2
    xkeep = work[o : o + n]
    o += n
    ws = work[o:]
    for j in range(m):
        for k in range(n):
            Af[j * n + k] = A[j, k]
        if not warm:
            lam[j] = 0.0
    if m == 1:
        beta[0] = b[0]
        st, it = _solve_1row(w, c, lb, ub, Af, n, beta, x_out, lam, ws, maxit, True)
        return st, it
    # A converged dual iterate is a box-feasible x with A x = b: that certifies
    # feasibility, so the exact zonotope test runs only when the dual fails.
    code, it = _core(w, c, lb, ub, Af, m, n, b, x_out, lam, ws, maxit)
    if code == _C_CONV:
        return QP_OPTIMAL, it
    if m == 2:
        if not _feasible2(lb, ub, Af, n, b, srow):  # srow: scratch until the fallback
            st, it2 = _fallback2(w, c, lb, ub, Af, n, b, x_out, sublb, subub, srow, beta, lam1, ws, maxit)
            if st == QP_MAX_ITER:
                return QP_MAX_ITER, it + it2
            return QP_INFEASIBLE_FALLBACK, it + it2
        # b passed the feasibility test but the dual diverges or stalls: b is on
        # the edge of Z.  The edge solution is exact if b is within tolerance of it.
        for k in range(n):
            xkeep[k] = x_out[k]
        st, it2 = _fallback2(w, c, lb, ub, Af, n, b, x_out, sublb, subub, srow, beta, lam1, ws, maxit)
        it += it2
        if st != QP_MAX_ITER:
            r0 = -b[0]
            r1 = -b[1]
            for k in range(n):
                r0 += Af[k] * x_out[k]
                r1 += Af[n + k] * x_out[k]
            if np.hypot(r0, r1) <= _FEAS_RTOL * _scale2(lb, ub, Af, n, b):
                return QP_OPTIMAL, it
            # b passed every facet test by < _FEAS_RTOL yet is farther than that
            # from Z (a sharp vertex): honest answer is the flagged fallback
            return QP_INFEASIBLE_FALLBACK, it
        for k in range(n):
            x_out[k] = xkeep[k]
    return QP_MAX_ITER, it


@njit(cache=True, error_model="numpy")
def qp_solve(w, c, lb, ub, A, b, x_out, work):
    """Solve the force-sharing QP (20)/(21)/(25)/(27) in normalized forces, allocation-free.

    Parameters (float64 arrays; n muscles, m joints)
    ------------------------------------------------
    w, c, lb, ub : (n,)  weights (> 0), targets, bounds (ub may be +inf, lb -inf)
    A : (m, n)           R diag(fo), N m per unit normalized force
    b : (m,)             desired torque, N m
    x_out : (n,)         output normalized forces f/fo
    work : (>= qp_work_size(n, m),) scratch; work[:m] = lambda on return

    Returns ``(status, iterations)``, status one of ``QP_OPTIMAL``,
    ``QP_INFEASIBLE_FALLBACK`` (m <= 2), ``QP_MAX_ITER``, ``QP_BAD_INPUT``.
    """
    return _qp_solve_impl(w, c, lb, ub, A, b, x_out, work, False, _MAX_ITER)


@njit(cache=True, error_model="numpy")
def qp_solve_warm(w, c, lb, ub, A, b, x_out, work):
    """As ``qp_solve`` but starts the Newton iteration from ``lambda = work[:m]``."""
    return _qp_solve_impl(w, c, lb, ub, A, b, x_out, work, True, _MAX_ITER)


# ---------------------------------------------------------------- Python wrapper
class QPResult(NamedTuple):
    """Result of ``solve_qp``.

    x : normalized forces f/fo (n,);  status : QP_* code;  iterations : Newton
    iterations;  torque_achieved : A x (m,), N m (equals b when status is
    QP_OPTIMAL, the closest achievable torque when QP_INFEASIBLE_FALLBACK).
    """

    x: np.ndarray
    status: int
    iterations: int
    torque_achieved: np.ndarray

    @property
    def reason(self) -> str:
        """One-line meaning of ``status``."""
        return QP_STATUS_REASON[self.status]


def _vec(name, v, n=None):
    a = np.ascontiguousarray(v, dtype=np.float64)
    if a.ndim == 0:
        a = a.reshape(1)
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    if n is not None and a.shape[0] != n:
        raise ValueError(f"{name} must have length {n}, got {a.shape[0]}")
    return a


def solve_qp(w, c, lb, ub, A, b, *, validate=True) -> QPResult:
    """Solve ``min sum w (x - c)^2  s.t.  A x = b, lb <= x <= ub`` exactly.

    Thin wrapper around the compiled ``qp_solve``; see the module docstring for
    the criteria (20), (21), (25), (27), units and the infeasible fallback.
    ``A`` is (m, n) = R diag(fo) in N m, ``b`` (m,) in N m, the rest (n,) in
    normalized force.  With ``validate=True`` (default) bad shapes or values
    raise ``ValueError``; with ``validate=False`` bad values give status
    ``QP_BAD_INPUT`` and NaN forces instead.

    Examples
    --------
    Worked example (22)-(24): one joint, two antagonists, criterion (21).

    >>> r, fo, alpha = 0.03, 1000.0, 1 / 3
    >>> res = solve_qp([1, 1], [alpha, alpha], [0, 0], [np.inf, np.inf],
    ...                [[r * fo, -r * fo]], [5.0])
    >>> res.status == QP_OPTIMAL
    True
    >>> np.allclose(res.x * fo, [alpha * fo + 5 / (2 * r), alpha * fo - 5 / (2 * r)])
    True
    """
    Am = np.ascontiguousarray(A, dtype=np.float64)
    if Am.ndim == 1:
        Am = Am.reshape(1, -1)
    if Am.ndim != 2:
        raise ValueError(f"A must be 2-D (m, n), got shape {Am.shape}")
    m, n = Am.shape
    if m < 1 or n < 1:
        raise ValueError(f"A must have at least one row and one column, got shape {Am.shape}")
    w = _vec("w", w, n)
    c = _vec("c", c, n)
    lb = _vec("lb", lb, n)
    ub = _vec("ub", ub, n)
    b = _vec("b", b, m)
    if validate:
        for name, v in (("w", w), ("c", c), ("A", Am), ("b", b)):
            if not np.all(np.isfinite(v)):
                raise ValueError(f"{name} must be finite, got {v}")
        if not np.all(w > 0):
            raise ValueError(f"w must be > 0, got {w}")
        if np.any(np.isnan(lb)) or np.any(np.isnan(ub)):
            raise ValueError("lb and ub must not contain NaN")
        if np.any(lb > ub):
            i = int(np.argmax(lb > ub))
            raise ValueError(f"lb must be <= ub, got lb[{i}]={lb[i]} > ub[{i}]={ub[i]}")
        if np.any(lb == np.inf) or np.any(ub == -np.inf):
            raise ValueError("lb must be < +inf and ub > -inf")
    x = np.empty(n)
    work = np.zeros(qp_work_size(n, m))
    status, iters = qp_solve(w, c, lb, ub, Am, b, x, work)
    tq = Am @ x if status != QP_BAD_INPUT else np.full(m, np.nan)
    return QPResult(x, int(status), int(iters), tq)
