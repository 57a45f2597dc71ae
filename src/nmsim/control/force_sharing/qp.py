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
iteration does not converge, ``b`` is on the edge of ``Z`` to roundoff (or
outside ``Z``) and the exact machinery below takes over (one path for every m):
the BVLS projection and the face steps.  Status ``QP_OPTIMAL`` when ``b`` is
within the feasibility tolerance of ``Z``, else ``QP_INFEASIBLE_FALLBACK``.  A
Newton solve that converged only on the looser floor (``lambda`` large: ``b``
within roundoff of the edge of ``Z``) is handed to the face steps too, whose
answer is exact there (the Newton iterate is kept if they fail).  Typical
iteration counts are 1-4 for the paper's problem.

Feasibility (exact)
-------------------
The Newton solve runs first: a converged iterate is a box-feasible ``x`` with
``A x = b`` to the residual tolerance above, which certifies feasibility, so the
test below runs only when the Newton solve fails (it is then what tells an
infeasible ``b`` from one on the edge of ``Z``).

``b* = A x_ls`` with ``x_ls`` minimizing ``|A x - b|_2`` over the box, by bounded-variable least squares (the active-set
method of Stark & Parker 1995, ``_bvls``): the free variables solve their
least-squares problem by Gram-Schmidt QR (twice, so the residual is orthogonal
to roundoff), the others sit at a bound with a gradient of the right sign.  A
variable is freed only when its gradient exceeds ``_BVLS_GTOL = 1e-15`` of its
roundoff scale ``sum_j |a_jk| (|b_j| + sum_i |A_ji x_i|)``, and one whose
least-squares value would leave the box on its own side is put back, so
roundoff cannot cycle it.  ``b*`` is unique even when ``x_ls`` is not.  For this
construction only, an infinite bound is replaced by ``max(lb, 0) + _INF_CAP``
(``min(ub, 0) - _INF_CAP``), ``_INF_CAP = 1e6`` normalized force, so a torque
that would need more than about 1e6 fo is not reproduced.  ``x_ls`` within
``_SNAP_RTOL (1 + |bound|)`` of a bound is put on it.  ``b`` is feasible iff
``|b - b*|_2 <= _FEAS_RTOL * scale``, ``scale = |b|_1 + sum_k |a_k|
max(|finite lb_k|, |finite ub_k|, |x_ls_k|)`` (N m).

Infeasible fallback (never raise, never a silent wrong answer)
--------------------------------------------------------------
When ``b`` is outside ``Z`` (this happens for (25)/(27) when the envelopes
cannot produce ``Gamma_d``), the solver returns status
``QP_INFEASIBLE_FALLBACK`` and

1. computes ``b*``, the achievable torque closest to ``b`` in the Euclidean
   norm (N m): the projection of ``b`` on ``Z``, the BVLS point above (an
   infinite bound replaced by its finite stand-in *for this construction only*);
2. solves the criterion restricted to ``A x = b*``.  On the boundary the
   multipliers diverge, so this is done face by face (``_face_solve``; the same
   steps give the exact optimum when a feasible ``b`` lies on the edge of ``Z``,
   with ``b*`` = ``b``):

   a. *A normal at b* (``_find_normal``).*  ``Z - b* = A(box - x_ls)``, so the
      tangent cone of ``Z`` at ``b*`` is the image of the box's tangent cone at
      ``x_ls``: ``T = {A y : y_k >= 0 where x_ls_k = lb_k, y_k <= 0 where
      x_ls_k = ub_k, y_k free otherwise}``.  With ``v = b* - A x_c`` for a point
      ``x_c`` inside the box, ``d = v - proj_T(v)`` lies in the normal cone of
      ``Z`` at ``b*`` and vanishes iff ``b*`` is in the relative interior of ``Z``
      (the ray from an interior point leaves ``Z`` at ``b*`` iff ``b*`` is on its
      boundary).  ``proj_T(v)`` is a sign-constrained least-squares problem: the
      span of the free columns is projected out, then BVLS with bounds
      ``[0, Y]`` / ``[-Y, 0]``.  No small parameter: ``d`` is exact to roundoff.
   b. *The face.*  Every feasible ``x`` maximizes ``d.(A x)`` over the box, so
      the variables with ``d.a_k > _FACE_RTOL |d||a_k|`` sit at ``ub_k``, those
      with ``d.a_k < -_FACE_RTOL |d||a_k|`` at ``lb_k`` (where ``x_ls`` has them).
      Their torque moves to the right-hand side; the other columns lie in the
      face: their ``d``-component is dropped and the rows are replaced by an
      orthonormal basis of their span (Gram-Schmidt with column pivoting, rank
      tolerance ``_RANK_RTOL``, entries at roundoff set to zero), so the number
      of rows drops by at least one.  Exactly parallel, zero and rank-deficient
      columns need no special case.
   c. *The reduced QP.*  The Newton solve on the new rows.  If it diverges again
      or converges only on the loose floor or with a huge multiplier (``b*`` on
      the edge of the face too, to roundoff), repeat from (a) with the same
      ``x_ls``, which stays feasible: at most m levels.  When no normal is left
      (the target is in the relative interior) and the Newton solve still fails
      (close to, not on, the edge), a primal active-set method started from
      ``x_ls`` finishes (``_primal_as``): its working set keeps the free columns
      of full row rank, so its multipliers are unique, and it ends after finitely
      many steps.

   The answer is checked on the original rows: ``QP_OPTIMAL`` needs
   ``|b - b*| <= tol`` and ``|A x - b| <= tol_x``, ``QP_INFEASIBLE_FALLBACK``
   needs ``|A x - b*| <= tol_x`` (``tol = _FEAS_RTOL * scale``,
   ``tol_x = 2 (tol + _FEAS_RTOL sum_k |a_k| |x_k|)``); otherwise the
   status is ``QP_MAX_ITER`` with ``x`` the Newton iterate (feasible ``b``) or
   ``x_ls`` (infeasible ``b``).

``x`` is in the box and ``A x = b*`` (reported as ``torque_achieved``).

Compiled interface
------------------
``qp_solve(w, c, lb, ub, A, b, x_out, work) -> (status, iterations)`` is a
numba ``@njit(cache=True)`` function that allocates nothing: ``work`` is a
float64 1-D array of at least ``qp_work_size(n, m)`` entries, ``A`` is any
float64 2-D array (copied into ``work``).  On return ``work[:m]`` holds the
multipliers ``lambda`` of a ``QP_OPTIMAL`` Newton solve (zero after a
fallback, whose multipliers diverge); ``qp_solve_warm`` starts from them (from
0 where they are not finite), for callers whose consecutive problems are close:
the closed-loop kernel and static optimization start each tick or frame from the
last one's multipliers. The QP is strictly convex, so its minimizer is unique
and the warm start changes the iterations (on the walk of Gait10dof18musc, 28
variables and 10 rows: a median of 2 instead of 15), not the answer beyond
roundoff.  ``solve_qp`` is the validating Python wrapper.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from nmsim._nonliteral import FALSE, TRUE
from nmsim.codes import QP_BAD_INPUT, QP_INFEASIBLE_FALLBACK, QP_MAX_ITER, QP_OPTIMAL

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

# The statuses (defined once, in nmsim.codes):
# QP_OPTIMAL: exact optimum, KKT satisfied, |A x - b| at roundoff (1e-13 relative);
# QP_INFEASIBLE_FALLBACK: b outside the achievable set: closest achievable torque b*, then the
#   criterion on A x = b*;
# QP_MAX_ITER: iteration limit hit (or a fallback step failed): last iterate returned, inside the box;
# QP_BAD_INPUT: NaN/inf in w, c, b or A, w <= 0, NaN or lb > ub, or inconsistent shapes: x is NaN.

QP_STATUS_REASON = {
    QP_OPTIMAL: "optimal",
    QP_INFEASIBLE_FALLBACK: "desired torque not achievable: closest achievable torque used, then the criterion",
    QP_MAX_ITER: "iteration limit reached: last iterate returned (inside the box); check the data (w, A, b)",
    QP_BAD_INPUT: "bad input (non-finite w, c, A or b, w <= 0, lb > ub, or shapes): x is NaN",
}

_MAX_ITER = np.int64(100)   # numpy, not a Python int: no literal specialization (nmsim._nonliteral)
"""Newton iterations per solve; the paper's problems take 1-4."""
_RES_RTOL = 1e-13
"""Converged when |A x - b|_j <= _RES_RTOL * (roundoff scale of row j) (about 450 eps)."""
_RES_FLOOR = 1e-10
"""Also converged when |F_j| is below _RES_RTOL of its roundoff scale including |A^T lambda|/(2w) and below this."""
_RES_LOOSE = 1e-10
"""If the line search stalls at roundoff, the iterate is accepted when the residual is below this."""
_FEAS_RTOL = 1e-12
"""Relative tolerance of the feasibility test |b - b*| <= _FEAS_RTOL * scale."""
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
_RANK_RTOL = 1e-12
"""A column whose part outside the span of others is below this fraction of the longest is dependent."""
_SNAP_RTOL = 1e-13
"""A BVLS variable this close (normalized force, relative to 1 + |bound|) to a bound is on it."""
_ZERO_RTOL = 1e-14
"""After a change of basis, entries below this fraction of their column's norm are roundoff: set to 0."""
_FACE_RTOL = 1e-10
"""Face step: |d.a_k| <= _FACE_RTOL |d||a_k| puts column k in the face of normal d."""
_BVLS_GTOL = 1e-15
"""BVLS frees a variable only if its gradient a_k.(t - A x) exceeds this fraction of sum_j |a_jk| (roundoff scale of row j)."""

# core return codes (internal)
_C_CONV = 0  # residual at roundoff: |F_j| <= _RES_RTOL (|b_j| + sum_k |A_jk x_k|)
_C_UNBOUNDED = 1
_C_MAXIT = 2
_C_LOOSE = 3  # converged on the looser floor only (lambda large, or a stall below _RES_LOOSE)


@njit(cache=True)
def qp_work_size(n, m):
    """Length of the float64 workspace for ``n`` variables and ``m`` rows (njit and Python)."""
    return 18 * n + 3 * m * n + 5 * m * m + 8 * m


# ------------------------------------------------------------- linear algebra
# Flat row-major storage throughout: matrix G (r x n) has G[j, k] at G[j * n + k];
# vector i of an orthonormal set Q (row stride ld) is Q[i * ld : i * ld + r].
@njit(cache=True, error_model="numpy", inline="always")
def _col_norm(G, r, n, k):
    """|G[:, k]|_2 of the flat (r, n) matrix G."""
    s = 0.0
    for j in range(r):
        v = G[j * n + k]
        s += v * v
    return np.sqrt(s)


@njit(cache=True, error_model="numpy", inline="always")
def _cholesky(J, L, m, mu):
    """L L^T = J + mu I for the lower triangle of J (m x m, row-major).  False when a
    pivot is below _PIVOT_RTOL of its diagonal (singular), L then incomplete."""
    for j in range(m):
        djj = J[j * m + j] + mu
        d = djj
        for l2 in range(j):
            d -= L[j * m + l2] * L[j * m + l2]
        if not (d > _PIVOT_RTOL * djj) or not (d > 0.0):
            return False
        L[j * m + j] = np.sqrt(d)
        for i in range(j + 1, m):
            v = J[i * m + j]
            for l2 in range(j):
                v -= L[i * m + l2] * L[j * m + l2]
            L[i * m + j] = v / L[j * m + j]
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _chol_solve(L, m, rhs, sgn, out):
    """out = (L L^T)^-1 (sgn rhs), forward then back substitution."""
    for j in range(m):
        v = sgn * rhs[j]
        for l2 in range(j):
            v -= L[j * m + l2] * out[l2]
        out[j] = v / L[j * m + j]
    for j in range(m - 1, -1, -1):
        v = out[j]
        for i in range(j + 1, m):
            v -= L[i * m + j] * out[i]
        out[j] = v / L[j * m + j]


@njit(cache=True, error_model="numpy")
def _project_out(Q, ld, nq, v, vo, vs, r, passes, R, ro, rs):
    """Gram-Schmidt: v <- v - sum_i (q_i.v) q_i over the orthonormal q_i, i < nq
    (modified Gram-Schmidt, ``passes`` times: twice makes v orthogonal to roundoff).
    v is ``v[vo + j * vs]``, j < r (a column of a flat matrix: vs = its row stride).
    When ro >= 0 the coefficients are added to ``R[ro + i * rs]``.  Returns |v|_2."""
    for _ in range(passes):
        for i in range(nq):
            qi = i * ld
            p = 0.0
            for j in range(r):
                p += Q[qi + j] * v[vo + j * vs]
            if ro >= 0:
                R[ro + i * rs] += p
            for j in range(r):
                v[vo + j * vs] -= p * Q[qi + j]
    s = 0.0
    for j in range(r):
        s += v[vo + j * vs] * v[vo + j * vs]
    return np.sqrt(s)


@njit(cache=True, error_model="numpy")
def _append_column(Gs, r, n, kb, scale, Qb, ld, nq):
    """Pivoted Gram-Schmidt step: q = Gs[:, kb] / scale, re-orthogonalized against
    Qb's nq vectors and normalized, becomes vector nq of Qb, and every column of
    Gs loses its component along q.  False (nothing changed but Qb's slot nq) when
    q keeps less than half its length: it was already in their span."""
    qi = nq * ld
    for j in range(r):
        Qb[qi + j] = Gs[j * n + kb] / scale
    nv = _project_out(Qb, ld, nq, Qb, qi, 1, r, 2, Qb, -1, 0)
    if not (nv > 0.5):
        return False
    for j in range(r):
        Qb[qi + j] /= nv
    for k in range(n):
        p = 0.0
        for j in range(r):
            p += Qb[qi + j] * Gs[j * n + k]
        for j in range(r):
            Gs[j * n + k] -= p * Qb[qi + j]
    return True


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
        strict = True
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
            if ar > _RES_RTOL * sc:
                strict = False
                if ar > _RES_RTOL * (sc + scl) or ar > _RES_FLOOR * sc:
                    conv = False
            if ar > _RES_LOOSE * sc:
                loose = False
        if conv:
            return (_C_CONV if strict else _C_LOOSE), it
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
        # Cholesky of J + mu I, Levenberg term only if singular; L L^T dl = -F
        if not _cholesky(J, L, m, 0.0):
            mu = _LM_RTOL * tr
            if not (mu > 0.0):
                mu = _LM_RTOL * trf
            if not (mu > 0.0):
                mu = 1.0
            _cholesky(J, L, m, mu)
        _chol_solve(L, m, F, -1.0, dl)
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
                return _C_LOOSE, it
            return _C_MAXIT, it


# ------------------------------------------------------ feasibility and fallback
@njit(cache=True, error_model="numpy", inline="always")
def _cap_lo(lo, hi):
    """Finite stand-in for the lower bound (normalized force), used only to project b on Z."""
    if lo > -np.inf:
        return lo
    if hi < np.inf:
        return min(hi, 0.0) - _INF_CAP
    return -_INF_CAP


@njit(cache=True, error_model="numpy", inline="always")
def _cap_hi(lo, hi):
    """Finite stand-in for the upper bound (normalized force), used only to project b on Z."""
    if hi < np.inf:
        return hi
    if lo > -np.inf:
        return max(lo, 0.0) + _INF_CAP
    return _INF_CAP


@njit(cache=True, error_model="numpy")
def _qr_free(G, r, n, fidx, nf, Qf, Rf, ld):
    """Gram-Schmidt (twice) QR of the free columns ``G[:, fidx[:nf]]``: ``Qf[i*ld:]``
    orthonormal, ``Rf`` upper triangular (row stride ld).  Returns the position of
    the first column whose part outside the previous ones is below _RANK_RTOL of
    its norm (linearly dependent), else -1."""
    for i in range(nf):
        k = int(fidx[i])
        qi = i * ld
        nk2 = 0.0
        for j in range(r):
            v = G[j * n + k]
            Qf[qi + j] = v
            nk2 += v * v
        for l2 in range(i):
            Rf[l2 * ld + i] = 0.0
        nv = _project_out(Qf, ld, i, Qf, qi, 1, r, 2, Rf, i, ld)
        if not (nv > _RANK_RTOL * np.sqrt(nk2)):
            return i
        Rf[i * ld + i] = nv
        for j in range(r):
            Qf[qi + j] /= nv
    return -1


@njit(cache=True, error_model="numpy")
def _bvls(G, r, n, t, lo, hi, x, st, rej, fidx, z, res, Qf, Rf, ld, maxit):
    """Bounded-variable least squares: x minimizing |G x - t|_2 over lo <= x <= hi.

    Active-set method of Stark & Parker (1995), exact to roundoff: the free
    variables solve their least-squares problem by Gram-Schmidt QR, the others
    sit at a bound with a gradient of the right sign.  ``G`` is (r, n), row
    stride n, flat; lo, hi finite, ``lo == hi`` marks a fixed variable.  The
    image ``G x`` is unique even when x is not.  Returns (converged, iterations).
    """
    for k in range(n):
        rej[k] = 0.0
        if lo[k] == hi[k]:
            st[k] = 2.0
            x[k] = lo[k]
        elif abs(lo[k]) <= abs(hi[k]):
            st[k] = -1.0
            x[k] = lo[k]
        else:
            st[k] = 1.0
            x[k] = hi[k]
    nf = 0
    it = 0
    while it < maxit:
        it += 1
        for j in range(r):
            v = t[j]
            rs = abs(v)  # roundoff scale of res[j] (kept in Rf until the QR)
            for k in range(n):
                a = G[j * n + k] * x[k]
                v -= a
                rs += abs(a)
            res[j] = v
            Rf[j] = rs
        # the bound variable whose gradient most wants it to move (per unit column)
        kb = -1
        best = 0.0
        for k in range(n):
            s = st[k]
            if s == 0.0 or s == 2.0 or rej[k] != 0.0:
                continue
            gk = 0.0
            noise = 0.0
            for j in range(r):
                gjk = G[j * n + k]
                gk += gjk * res[j]
                noise += abs(gjk) * Rf[j]
            nk = _col_norm(G, r, n, k)
            v = gk if s < 0.0 else -gk
            if v > _BVLS_GTOL * noise and v > best * nk:
                best = v / nk
                kb = k
        if kb < 0:
            return True, it
        if nf >= r:  # the free columns already span the rows: roundoff, not a descent
            rej[kb] = 1.0
            continue
        prev = st[kb]
        st[kb] = 0.0
        fidx[nf] = kb
        nf += 1
        first = True
        while nf > 0:
            # right-hand side of the free least-squares problem
            for j in range(r):
                v = t[j]
                for k in range(n):
                    if st[k] != 0.0:
                        v -= G[j * n + k] * x[k]
                res[j] = v
            dep = _qr_free(G, r, n, fidx, nf, Qf, Rf, ld)
            if dep >= 0:  # dependent column: back to its bound, not retried this round
                k = int(fidx[dep])
                for i in range(dep, nf - 1):
                    fidx[i] = fidx[i + 1]
                nf -= 1
                if k == kb and first:
                    st[k] = prev
                elif x[k] - lo[k] <= hi[k] - x[k]:
                    st[k] = -1.0
                    x[k] = lo[k]
                else:
                    st[k] = 1.0
                    x[k] = hi[k]
                rej[k] = 1.0
                if first:
                    break
                continue
            # z = R^-1 Q^T rhs (modified Gram-Schmidt on the right-hand side)
            for i in range(nf):
                z[i] = 0.0
            _project_out(Qf, ld, nf, res, 0, 1, r, 1, z, 0, 1)
            for i in range(nf - 1, -1, -1):
                v = z[i]
                for l2 in range(i + 1, nf):
                    v -= Rf[i * ld + l2] * z[l2]
                z[i] = v / Rf[i * ld + i]
            if first:
                first = False
                # roundoff guard: the freed variable must leave its bound inwards
                zk = z[nf - 1]
                if (prev < 0.0 and not (zk > lo[kb])) or (prev > 0.0 and not (zk < hi[kb])):
                    nf -= 1
                    st[kb] = prev
                    rej[kb] = 1.0
                    break
            alpha = 1.0
            ia = -1
            for i in range(nf):
                k = int(fidx[i])
                zi = z[i]
                if zi < lo[k]:
                    a = (x[k] - lo[k]) / (x[k] - zi)
                elif zi > hi[k]:
                    a = (hi[k] - x[k]) / (zi - x[k])
                else:
                    continue
                if a < alpha or ia < 0:
                    alpha = a
                    ia = i
            if ia < 0:  # interior least-squares point: accept, forget rejections
                for i in range(nf):
                    x[int(fidx[i])] = z[i]
                for k in range(n):
                    rej[k] = 0.0
                break
            # partial step to the first bound hit; variables on it leave the free set
            nn = 0
            for i in range(nf):
                k = int(fidx[i])
                zi = z[i]
                xk = x[k] + alpha * (zi - x[k])
                to = 0
                if i == ia:
                    to = -1 if zi < lo[k] else 1
                elif zi < lo[k] and xk <= lo[k]:
                    to = -1
                elif zi > hi[k] and xk >= hi[k]:
                    to = 1
                if to < 0:
                    x[k] = lo[k]
                    st[k] = -1.0
                elif to > 0:
                    x[k] = hi[k]
                    st[k] = 1.0
                else:
                    x[k] = min(max(xk, lo[k]), hi[k])
                    fidx[nn] = k
                    nn += 1
            nf = nn
    return False, it


@njit(cache=True, error_model="numpy")
def _reduce_basis(G, r, n, g, d, use_d, Gs, Qb, ld, tmp):
    """New coordinates for the columns of ``G`` (r rows): an orthonormal basis Q
    of their span (projected on ``d``-perp when ``use_d``), by Gram-Schmidt with
    column pivoting and rank detection (_RANK_RTOL of the longest column).
    Overwrites ``G <- Q^T G`` (r2 rows, row stride n) and ``g <- Q^T g``; Q is
    kept in ``Qb`` (vector i at ``Qb[i*ld:]``).  Returns r2."""
    dn = 0.0
    if use_d:
        for j in range(r):
            dn += d[j] * d[j]
        dn = np.sqrt(dn)
        if not (dn > 0.0):
            use_d = False
    cmax = 0.0
    for k in range(n):
        s = 0.0
        if use_d:
            for j in range(r):
                s += d[j] * G[j * n + k]
            s /= dn * dn
        nk2 = 0.0
        for j in range(r):
            v = G[j * n + k]
            if use_d:
                v -= s * d[j]
            Gs[j * n + k] = v
            nk2 += v * v
        cmax = max(cmax, np.sqrt(nk2))
    r2 = 0
    for _ in range(r):
        kb = -1
        best = 0.0
        for k in range(n):
            nk = _col_norm(Gs, r, n, k)
            if nk > best:
                best = nk
                kb = k
        if kb < 0 or not (best > _RANK_RTOL * cmax):
            break
        if not _append_column(Gs, r, n, kb, best, Qb, ld, r2):
            break
        r2 += 1
    for i in range(r2):
        for k in range(n):
            p = 0.0
            for j in range(r):
                p += Qb[i * ld + j] * G[j * n + k]
            Gs[i * n + k] = p
    # entries at roundoff of their column become exact zeros: a multiplier that
    # diverges on a row (g on the edge there) must not multiply noise
    for k in range(n):
        tiny = _ZERO_RTOL * _col_norm(G, r, n, k)
        for i in range(r2):
            v = Gs[i * n + k]
            G[i * n + k] = v if abs(v) > tiny else 0.0
    _apply_qt(Qb, ld, r, r2, g, tmp)
    return r2


@njit(cache=True, error_model="numpy")
def _apply_qt(Qb, ld, r, r2, v, tmp):
    """v[:r2] <- Q^T v[:r] for the basis of _reduce_basis."""
    for i in range(r2):
        p = 0.0
        for j in range(r):
            p += Qb[i * ld + j] * v[j]
        tmp[i] = p
    for i in range(r2):
        v[i] = tmp[i]


@njit(cache=True, error_model="numpy")
def _check_normal(G, r, n, g, d, clo, chi, tolv):
    """Sanity check of an outward normal ``d`` of Z = G(box) at g that fixes a column.

    With the columns split as in the face step (|d.a_k| > _FACE_RTOL |d||a_k|
    fixed at the bound maximizing d.a_k x_k, the rest in the face), g must lie on
    the supporting hyperplane: |h(d) - d.g| <= tolv |d|."""
    dn = 0.0
    dg = 0.0
    for j in range(r):
        dn += d[j] * d[j]
        dg += d[j] * g[j]
    dn = np.sqrt(dn)
    if not (dn > 0.0):
        return False
    h = 0.0
    anyfix = False
    for k in range(n):
        if clo[k] == chi[k]:
            continue
        s = 0.0
        for j in range(r):
            s += d[j] * G[j * n + k]
        if abs(s) > _FACE_RTOL * dn * _col_norm(G, r, n, k):
            anyfix = True
            h += max(s * clo[k], s * chi[k])
    return anyfix and abs(h - dg) <= tolv * dn


@njit(cache=True, error_model="numpy")
def _lam_moderate(w, c, G, r, n, x, lam, clo, chi):
    """Accept a (strictly) converged Newton solve of a face level only if no
    |a_k.lambda|/(2 w_k) exceeds _BLOWUP (1 + |c_k| + |x_k|): a huge multiplier
    means the target is on the edge of Z there to roundoff (its rows carry
    roundoff), where the face step or the primal active-set method is exact."""
    for k in range(n):
        if clo[k] == chi[k]:
            continue
        e = 0.0
        for j in range(r):
            e += abs(G[j * n + k] * lam[j])
        if e / (2.0 * w[k]) > _BLOWUP * (1.0 + abs(c[k]) + abs(x[k])):
            return False
    return True


# outcomes of _find_normal
_N_FOUND = 0
_N_INTERIOR = 1
_N_FAILED = 2


@njit(cache=True, error_model="numpy")
def _find_normal(lb, ub, clo, chi, G, r, n, g, xf, d, tolv, y, lo2, hi2, Gs, bst, rej, fidx, zb, res, Qf, Rf, ld):
    """Outward normal ``d`` of Z = G(box) at g = G xf, or the news that g is interior.

    The tangent cone of Z at g is the image of the box's tangent cone at *any*
    feasible xf (Z - g = G(box - xf)):  T = {G y : y_k >= 0 where xf_k is at its
    lower bound, y_k <= 0 at its upper bound, y_k free inside}.  With v = g - g_c
    for an interior point g_c = G x_c, d = v - proj_T(v) is in the normal cone
    at g, and it is zero iff g is in the relative interior of Z (a ray from an
    interior point leaves Z at g iff g is on its boundary).  proj_T(v) is a
    sign-constrained least-squares problem: the free columns' span S is
    projected out (Gram-Schmidt), then BVLS on the rest with bounds [0, Y] or
    [-Y, 0] (Y = _INF_CAP |v| / |a_k|).  No small parameter: d is exact to
    roundoff relative to |v|.  Returns (outcome, BVLS iterations): _N_FOUND,
    _N_INTERIOR (|d| <= _RANK_RTOL |v|) or _N_FAILED (BVLS did not converge, or
    d fails the sanity check _check_normal)."""
    # v = g - g_c, x_c inside the box
    for j in range(r):
        d[j] = g[j]
    for k in range(n):
        if clo[k] == chi[k]:
            continue
        if lb[k] > -np.inf and ub[k] < np.inf:
            xc = 0.5 * (lb[k] + ub[k])
        elif lb[k] > -np.inf:
            xc = lb[k] + 1.0
        elif ub[k] < np.inf:
            xc = ub[k] - 1.0
        else:
            xc = 0.0
        for j in range(r):
            d[j] -= G[j * n + k] * xc
    vn = 0.0
    for j in range(r):
        vn += d[j] * d[j]
    vn = np.sqrt(vn)
    if not (vn > 0.0):
        return _N_INTERIOR, 0
    # orthonormal basis (Qf) of the span S of the columns free in xf
    ns = 0
    for k in range(n):
        if clo[k] == chi[k] or not (clo[k] < xf[k] and xf[k] < chi[k]):
            continue
        qi = ns * ld
        if ns >= r:
            break
        nk = _col_norm(G, r, n, k)
        for j in range(r):
            Qf[qi + j] = G[j * n + k]
        nq = _project_out(Qf, ld, ns, Qf, qi, 1, r, 2, Qf, -1, 0)
        if nq > _RANK_RTOL * nk:
            for j in range(r):
                Qf[qi + j] /= nq
            ns += 1
    # project S out of v and of the bound columns; sign-constrained bounds
    _project_out(Qf, ld, ns, d, 0, 1, r, 2, Qf, -1, 0)
    for k in range(n):
        lo2[k] = 0.0
        hi2[k] = 0.0
        side = 0
        if clo[k] < chi[k]:
            if xf[k] <= clo[k]:
                side = -1
            elif xf[k] >= chi[k]:
                side = 1
        for j in range(r):
            Gs[j * n + k] = G[j * n + k] if side != 0 else 0.0
        if side == 0:
            continue
        nk = _project_out(Qf, ld, ns, Gs, k, n, r, 2, Qf, -1, 0)
        if not (nk > _RANK_RTOL * _col_norm(G, r, n, k)):
            for j in range(r):
                Gs[j * n + k] = 0.0
            continue
        if side < 0:  # at its lower bound: may only increase
            hi2[k] = _INF_CAP * vn / nk
        else:
            lo2[k] = -_INF_CAP * vn / nk
    ok, its = _bvls(Gs, r, n, d, lo2, hi2, y, bst, rej, fidx, zb, res, Qf, Rf, ld, 5 * n + 20)
    if not ok:
        return _N_FAILED, its
    dn = 0.0
    for j in range(r):
        v = d[j]
        for k in range(n):
            v -= Gs[j * n + k] * y[k]
        res[j] = v
        dn += v * v
    dn = np.sqrt(dn)
    for j in range(r):
        d[j] = res[j]
    if not (dn > _RANK_RTOL * vn):
        return _N_INTERIOR, its
    if not _check_normal(G, r, n, g, d, clo, chi, tolv):
        return _N_FAILED, its
    return _N_FOUND, its


@njit(cache=True, error_model="numpy")
def _primal_as(w, c, lb, ub, G, r, n, g, x, st, Gs, Qb, ld, J, L, mu, rr, p, maxit):
    """Primal active-set method for the criterion on {G x = g, lb <= x <= ub} from a
    feasible ``x`` (box, ``G x = g`` to roundoff), for g inside Z but too close to
    its boundary for the dual Newton solve.  The working set (variables held at a
    bound, ``st = -1/+1``; ``st = 2`` fixed) keeps the free columns of full row rank
    r, so every equality subproblem has unique multipliers ``mu``: solve it (the
    same ``J = G_F diag(1/2w) G_F^T`` as the Newton solve, with the residual
    ``g - G x`` corrected), step to the first bound it crosses, or, at its minimizer,
    release the bound variable whose multiplier has the wrong sign.  Returns (ok,
    iterations); ok False if the free columns cannot reach rank r (g on the edge
    of Z) or a pivot is singular."""
    for k in range(n):
        if lb[k] == ub[k]:
            st[k] = 2.0
            x[k] = lb[k]
        elif x[k] <= lb[k]:
            st[k] = -1.0
            x[k] = lb[k]
        elif x[k] >= ub[k]:
            st[k] = 1.0
            x[k] = ub[k]
        else:
            st[k] = 0.0
    # rank completion: free columns first, then release bound columns (pivoted
    # Gram-Schmidt) until the free columns span the r rows
    cmax = 0.0
    for k in range(n):
        for j in range(r):
            Gs[j * n + k] = G[j * n + k]
        cmax = max(cmax, _col_norm(G, r, n, k))
    rf = 0
    for phase in range(2):
        while rf < r:
            kb = -1
            best = 0.0
            for k in range(n):
                if (phase == 0 and st[k] != 0.0) or (phase == 1 and not (st[k] == -1.0 or st[k] == 1.0)):
                    continue
                nk = _col_norm(Gs, r, n, k)
                if nk > _RANK_RTOL * cmax and nk > best:
                    best = nk
                    kb = k
            if kb < 0 or not _append_column(Gs, r, n, kb, best, Qb, ld, rf):
                break
            rf += 1
            if phase == 1:
                st[kb] = 0.0
    if rf < r:
        return False, 0
    it = 0
    full = False
    while it < maxit:
        it += 1
        # residual and the equality subproblem on the free set
        for j in range(r):
            v = g[j]
            for k in range(n):
                v -= G[j * n + k] * x[k]
            rr[j] = v
        for j in range(r * r):
            J[j] = 0.0
        for k in range(n):
            if st[k] != 0.0:
                continue
            h = 1.0 / (2.0 * w[k])
            ck = c[k] - x[k]
            for j in range(r):
                ajk = G[j * n + k]
                rr[j] -= ajk * ck
                ah = ajk * h
                for l2 in range(j + 1):
                    J[j * r + l2] += ah * G[l2 * n + k]
        if not _cholesky(J, L, r, 0.0):
            return False, it
        _chol_solve(L, r, rr, 1.0, mu)
        # step p_F = c_F - x_F + G_F^T mu / (2 w_F); first bound crossed
        small = True
        alpha = 1.0
        jb = -1
        for k in range(n):
            if st[k] != 0.0:
                p[k] = 0.0
                continue
            t = 0.0
            ta = 0.0
            for j in range(r):
                v = G[j * n + k] * mu[j]
                t += v
                ta += abs(v)
            pk = c[k] - x[k] + t / (2.0 * w[k])
            p[k] = pk
            if abs(pk) > _RES_RTOL * (abs(c[k]) + abs(x[k]) + ta / (2.0 * w[k])):
                small = False
        if full:  # after an unblocked step the subproblem is solved: p is roundoff
            small = True
        full = False
        if not small:  # a roundoff-sized step (residual correction) blocks nothing
            for k in range(n):
                if st[k] != 0.0:
                    continue
                pk = p[k]
                if pk < 0.0 and x[k] + pk < lb[k]:
                    a = (lb[k] - x[k]) / pk
                elif pk > 0.0 and x[k] + pk > ub[k]:
                    a = (ub[k] - x[k]) / pk
                else:
                    continue
                if a < alpha:
                    alpha = a
                    jb = k
        for k in range(n):
            if st[k] == 0.0:
                x[k] = min(max(x[k] + alpha * p[k], lb[k]), ub[k])
        if jb >= 0:
            if p[jb] < 0.0:
                x[jb] = lb[jb]
                st[jb] = -1.0
            else:
                x[jb] = ub[jb]
                st[jb] = 1.0
            continue
        if not small:
            full = True
            continue
        # minimizer on the working set: release the worst wrong-signed bound
        kd = -1
        worst = 0.0
        for k in range(n):
            if not (st[k] == -1.0 or st[k] == 1.0):
                continue
            t = 0.0
            ta = 0.0
            for j in range(r):
                v = G[j * n + k] * mu[j]
                t += v
                ta += abs(v)
            nu = 2.0 * w[k] * (x[k] - c[k]) - t  # >= 0 at lb, <= 0 at ub
            sc = 2.0 * w[k] * (abs(x[k]) + abs(c[k])) + ta
            viol = -nu if st[k] < 0.0 else nu
            if viol > _RES_RTOL * sc and viol > worst * sc:
                worst = viol / sc
                kd = k
        if kd < 0:
            return True, it
        st[kd] = 0.0
    return False, it


@njit(cache=True, error_model="numpy")
def _face_solve(w, c, lb, ub, clo, chi, sublb, subub, G, r, n, g, x, xf, d, tolv,
                y, lo2, hi2, Gs, bst, rej, fidx, zb, res, Qf, Rf, ld, Qb, tmp, lam2, ws, maxit):
    """The criterion on {lb <= x <= ub, G x = g} for g = G xf in Z, maybe on its boundary.

    Face by face: find an outward normal d at g (_find_normal), fix the columns
    that cross the face (|d.a_k| > _FACE_RTOL |d||a_k|) at the bound maximizing
    d.a_k x_k (where every feasible x, xf included, has them), move their torque to
    the right-hand side, drop the d-component of the rest and change to an
    orthonormal basis of their span (the rank drops by at least one); then the
    Newton solve on the new rows, and again while it diverges (or converges only
    loosely, or with a huge multiplier: _lam_moderate).  Once g is in the
    relative interior (no normal), a Newton failure is left to the primal
    active-set method from xf.  Fixed columns have clo == chi on return.
    Returns (ok, iterations)."""
    its = 0
    try_newton = False
    for _ in range(r + 2):
        if r == 0:  # no rows left: the remaining columns are zero
            for k in range(n):
                if clo[k] == chi[k]:
                    x[k] = clo[k]
                else:
                    x[k] = min(max(c[k], lb[k]), ub[k])
            return True, its
        if try_newton:
            for j in range(r):
                lam2[j] = 0.0
            code, it = _core(w, c, sublb, subub, G, r, n, g, x, lam2, ws, maxit)
            its += it
            if code == _C_CONV and _lam_moderate(w, c, G, r, n, x, lam2, clo, chi):
                return True, its
        out, itb = _find_normal(lb, ub, clo, chi, G, r, n, g, xf, d, tolv, y, lo2, hi2, Gs,
                                bst, rej, fidx, zb, res, Qf, Rf, ld)
        its += itb
        if out == _N_FAILED:
            return False, its
        if out == _N_INTERIOR:
            if not try_newton:
                for j in range(r):
                    lam2[j] = 0.0
                code, it = _core(w, c, sublb, subub, G, r, n, g, x, lam2, ws, maxit)
                its += it
                if code == _C_CONV and _lam_moderate(w, c, G, r, n, x, lam2, clo, chi):
                    return True, its
            for k in range(n):
                x[k] = xf[k]
            ok, itb = _primal_as(w, c, sublb, subub, G, r, n, g, x, bst, Gs, Qb, ld, Qf, Rf,
                                 lam2, res, zb, 10 * n + 50)
            return ok, its + itb
        dn = 0.0
        for j in range(r):
            dn += d[j] * d[j]
        dn = np.sqrt(dn)
        for k in range(n):
            if clo[k] == chi[k]:
                continue
            s = 0.0
            for j in range(r):
                s += d[j] * G[j * n + k]
            tiny = _FACE_RTOL * dn * _col_norm(G, r, n, k)
            if s > tiny:
                v = chi[k]
            elif s < -tiny:
                v = clo[k]
            else:
                continue
            clo[k] = v
            chi[k] = v
            sublb[k] = v
            subub[k] = v
            x[k] = v
            for j in range(r):
                g[j] -= G[j * n + k] * v
                G[j * n + k] = 0.0
        r = _reduce_basis(G, r, n, g, d, TRUE, Gs, Qb, ld, tmp)
        try_newton = True
    return False, its


@njit(cache=True, error_model="numpy")
def _general(w, c, lb, ub, Af, m, n, b, x, xkeep, sublb, subub, ws, gw):
    """Feasibility and fallback for any m, after the Newton solve failed.

    b* = A x_ls by BVLS (infinite bounds capped, _cap_lo/_cap_hi); feasible iff
    |b - b*| <= _FEAS_RTOL * scale; then the criterion on A x = b* by
    _face_solve.  Returns (status, iterations); x in the box."""
    o = 0
    clo = gw[o : o + n]
    o += n
    chi = gw[o : o + n]
    o += n
    xls = gw[o : o + n]
    o += n
    y = gw[o : o + n]
    o += n
    lo2 = gw[o : o + n]
    o += n
    hi2 = gw[o : o + n]
    o += n
    bst = gw[o : o + n]
    o += n
    rej = gw[o : o + n]
    o += n
    fidx = gw[o : o + n]
    o += n
    zb = gw[o : o + n]
    o += n
    G = gw[o : o + m * n]
    o += m * n
    Gs = gw[o : o + m * n]
    o += m * n
    Qb = gw[o : o + m * m]
    o += m * m
    Qf = gw[o : o + m * m]
    o += m * m
    Rf = gw[o : o + m * m]
    o += m * m
    g = gw[o : o + m]
    o += m
    d = gw[o : o + m]
    o += m
    res = gw[o : o + m]
    o += m
    tmp = gw[o : o + m]
    o += m
    lam2 = gw[o : o + m]
    for k in range(n):
        xkeep[k] = x[k]
        clo[k] = _cap_lo(lb[k], ub[k])
        chi[k] = _cap_hi(lb[k], ub[k])
    ok, its = _bvls(Af, m, n, b, clo, chi, xls, bst, rej, fidx, zb, res, Qf, Rf, m, 5 * n + 20)
    if not ok:
        return QP_MAX_ITER, its
    # free x_ls within roundoff of a bound sits on it (the face step reads the
    # tangent cone of Z at b* from which bounds x_ls touches)
    for k in range(n):
        if clo[k] < chi[k]:
            if xls[k] - clo[k] <= _SNAP_RTOL * (1.0 + abs(clo[k])):
                xls[k] = clo[k]
            elif chi[k] - xls[k] <= _SNAP_RTOL * (1.0 + abs(chi[k])):
                xls[k] = chi[k]
    # b* = A x_ls and the torque scale of the tolerances
    scale = 0.0
    for j in range(m):
        scale += abs(b[j])
    for k in range(n):
        bb = abs(xls[k])
        if abs(lb[k]) < np.inf:
            bb = max(bb, abs(lb[k]))
        if abs(ub[k]) < np.inf:
            bb = max(bb, abs(ub[k]))
        scale += _col_norm(Af, m, n, k) * bb
    tolv = _FEAS_RTOL * scale
    dist = 0.0
    for j in range(m):
        v = 0.0
        for k in range(n):
            v += Af[j * n + k] * xls[k]
        g[j] = v
        dist += (b[j] - v) ** 2
    feasible = np.sqrt(dist) <= tolv
    # level 0 of the face solve: fixed variables out, rows on the span of the rest
    for k in range(n):
        sublb[k] = lb[k]
        subub[k] = ub[k]
    for j in range(m):
        for k in range(n):
            a = Af[j * n + k]
            if clo[k] == chi[k]:
                g[j] -= a * clo[k]
                a = 0.0
            G[j * n + k] = a
    r = _reduce_basis(G, m, n, g, d, FALSE, Gs, Qb, m, tmp)
    fok, it2 = _face_solve(w, c, lb, ub, clo, chi, sublb, subub, G, r, n, g, x, xls, d, tolv,
                           y, lo2, hi2, Gs, bst, rej, fidx, zb, res, Qf, Rf, m, Qb, tmp, lam2, ws,
                           _MAX_ITER)
    its += it2
    if fok:
        # residual on the original rows against b (feasible) or b* (fallback),
        # tolerance 2 tol with the final x in the scale
        rb = 0.0
        rs = 0.0
        for j in range(m):
            v = 0.0
            vs = 0.0
            for k in range(n):
                v += Af[j * n + k] * x[k]
                vs += Af[j * n + k] * xls[k]
            rb += (v - b[j]) ** 2
            rs += (v - vs) ** 2
        xs_sc = 0.0
        for k in range(n):
            xs_sc += _col_norm(Af, m, n, k) * abs(x[k])
        tolx = 2.0 * (tolv + _FEAS_RTOL * xs_sc)
        if feasible and np.sqrt(rb) <= tolx:
            return QP_OPTIMAL, its
        if np.sqrt(rs) <= tolx:
            return QP_INFEASIBLE_FALLBACK, its
    # face solve failed: flagged, with a box-feasible x
    for k in range(n):
        x[k] = xkeep[k] if feasible else xls[k]
    return QP_MAX_ITER, its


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
    xkeep = work[o : o + n]
    o += n
    ws = work[o : o + 5 * n + 2 * m * m + 2 * m]
    o += 5 * n + 2 * m * m + 2 * m
    gw = work[o:]
    for j in range(m):
        for k in range(n):
            Af[j * n + k] = A[j, k]
        if not warm or not np.isfinite(lam[j]):
            lam[j] = 0.0
    # A converged dual iterate is a box-feasible x with A x = b: that certifies
    # feasibility, so the exact feasibility test runs only when the dual fails.
    code, it = _core(w, c, lb, ub, Af, m, n, b, x_out, lam, ws, maxit)
    if code == _C_CONV:
        return QP_OPTIMAL, it
    st, it2 = _general(w, c, lb, ub, Af, m, n, b, x_out, xkeep, sublb, subub, ws, gw)
    if code == _C_LOOSE:
        # converged only on the loose roundoff floor (lambda large: b within
        # roundoff of the edge of Z): the face solve is exact there, else keep x
        if st == QP_OPTIMAL:
            for j in range(m):
                lam[j] = 0.0
        else:
            for k in range(n):
                x_out[k] = xkeep[k]
        return QP_OPTIMAL, it + it2
    for j in range(m):  # the multipliers diverged: a later warm start begins at 0
        lam[j] = 0.0
    return st, it + it2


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
    ``QP_INFEASIBLE_FALLBACK``, ``QP_MAX_ITER``, ``QP_BAD_INPUT``; iterations
    counts the Newton iterations, plus the BVLS and active-set iterations of the
    fallback when it runs.
    """
    return _qp_solve_impl(w, c, lb, ub, A, b, x_out, work, FALSE, _MAX_ITER)


@njit(cache=True, error_model="numpy")
def qp_solve_warm(w, c, lb, ub, A, b, x_out, work):
    """As ``qp_solve`` but starts the Newton iteration from ``lambda = work[:m]``
    (a multiplier that is not finite starts at 0, as in ``qp_solve``)."""
    return _qp_solve_impl(w, c, lb, ub, A, b, x_out, work, TRUE, _MAX_ITER)


# ---------------------------------------------------------------- Python wrapper
class QPResult(NamedTuple):
    """Result of ``solve_qp``.

    x : normalized forces f/fo (n,);  status : QP_* code;  iterations : Newton
    iterations (plus BVLS/active-set iterations of the fallback);  torque_achieved : A x (m,), N m (equals b when status is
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

    Thin wrapper around the compiled solver (``qp_solve_warm`` from ``lambda = 0``, which is
    ``qp_solve``: the kernel's entry point, so that a run compiles one); see the module docstring for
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
    status, iters = qp_solve_warm(w, c, lb, ub, Am, b, x, work)   # work is zeroed: lambda starts at 0
    tq = Am @ x if status != QP_BAD_INPUT else np.full(m, np.nan)
    return QPResult(x, int(status), int(iters), tq)
