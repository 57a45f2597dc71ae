"""Tests of the exact force-sharing QP (nmsim.control.force_sharing.qp).

References: daqp (primary, run with tight tolerances), quadprog (secondary,
interior instances), scipy lsq_linear/BVLS (closest achievable torque) and an
independent KKT check (an LP finds the best multipliers, then the violation is
recomputed exactly in NumPy).  For m > 2 rows the fallback is checked against
BVLS, a projection certificate (the optimality conditions of min |A x - b| over
the box, recomputed in NumPy) and daqp on the well-posed problem left after
fixing the variables that cross the face of Z containing b*.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numba import njit
from scipy.optimize import linprog, lsq_linear
from scipy.spatial import ConvexHull

daqp = pytest.importorskip("daqp")
quadprog = pytest.importorskip("quadprog")

from nmsim.control.force_sharing.qp import (  # noqa: E402
    QP_BAD_INPUT,
    QP_INFEASIBLE_FALLBACK,
    QP_MAX_ITER,
    QP_OPTIMAL,
    QPResult,
    qp_solve,
    qp_solve_warm,
    qp_work_size,
    solve_qp,
)

TOL = 1e-9
BIG = 1e30  # daqp's stand-in for an infinite bound
INF_CAP = 1e6  # the solver's documented stand-in for an infinite bound when projecting b on Z


# ------------------------------------------------------------------ references
def daqp_solve(w, c, lb, ub, A, b):
    """daqp with tolerances tightened well below the 1e-9 comparison."""
    m, n = A.shape
    bu = np.concatenate([np.where(np.isinf(ub), BIG, ub), b])
    bl = np.concatenate([lb, b])
    sense = np.zeros(n + m, dtype=np.int32)
    sense[n:] = 5  # equality rows
    x, _, flag, _ = daqp.solve(
        np.diag(2.0 * w), -2.0 * w * c, np.ascontiguousarray(A), bu, bl, sense,
        primal_tol=1e-13, dual_tol=1e-14, zero_tol=1e-15, pivot_tol=1e-12,
    )
    return np.asarray(x), flag


def quadprog_solve(w, c, lb, ub, A, b):
    n = A.shape[1]
    fin = np.isfinite(ub)
    C = np.hstack([A.T, np.eye(n), -np.eye(n)[:, fin]])
    bb = np.concatenate([b, lb, -ub[fin]])
    return quadprog.solve_qp(np.diag(2.0 * w), 2.0 * w * c, C, bb, A.shape[0])[0]


def kkt_violation(w, c, lb, ub, A, b, x):
    """Largest relative KKT violation of x for the QP (independent of the solver).

    Primal: |A x - b| relative to |b| + |A||x|, bounds relative to max(1, |x|).
    Dual: an LP picks lambda minimizing the worst stationarity/sign violation of
    r = 2 w (x - c) - A^T lambda (r = 0 free, r >= 0 at lb, r <= 0 at ub), each
    scaled by |2 w (x - c)| + 2 w max(1, |x|); the violation is then recomputed
    in NumPy from that lambda.
    """
    m, n = A.shape
    xs = np.maximum(1.0, np.abs(x))
    v_eq = np.max(np.abs(A @ x - b) / (np.abs(b) + np.abs(A) @ np.abs(x) + 1e-300))
    v_box = max(np.max((lb - x) / xs), np.max((x - ub) / xs), 0.0)
    g = 2.0 * w * (x - c)
    gs = np.abs(g) + 2.0 * w * xs
    atl = x - lb <= TOL * xs
    atu = ub - x <= TOL * xs
    rows, rhs = [], []
    for i in range(n):
        a, gi = A[:, i] / gs[i], g[i] / gs[i]
        if not atl[i]:  # need r_i <= s
            rows.append(np.r_[-a, -1.0])
            rhs.append(-gi)
        if not atu[i]:  # need r_i >= -s
            rows.append(np.r_[a, -1.0])
            rhs.append(gi)
    if not rows:
        return max(v_eq, v_box)
    res = linprog(
        np.r_[np.zeros(m), 1.0], A_ub=np.array(rows), b_ub=np.array(rhs),
        bounds=[(None, None)] * m + [(0, None)], method="highs",
        options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
    )
    if res.status != 0:
        return np.inf
    lam = res.x[:m]
    r = (g - A.T @ lam) / gs
    v_st = np.max(np.where(~atl, np.maximum(r, 0.0), 0.0), initial=0.0)
    v_st = max(v_st, np.max(np.where(~atu, np.maximum(-r, 0.0), 0.0), initial=0.0))
    return max(v_eq, v_box, v_st)


def closest_residual(A, b, lb, ub, cap=False):
    """min |A x - b| over the box (BVLS), N m.  ``cap``: infinite bounds replaced as
    the solver documents (max(lb, 0) + 1e6), so that degenerate instances compare
    like with like."""
    if cap:
        lb = np.where(np.isinf(lb), np.minimum(ub, 0.0) - INF_CAP, lb)
        ub = np.where(np.isinf(ub), np.maximum(lb, 0.0) + INF_CAP, ub)
    fixed = lb == ub  # lsq_linear needs lb < ub: substitute fixed variables
    x = lb.astype(float).copy()
    free = ~fixed
    if np.any(free):
        args = (A[:, free], b - A[:, fixed] @ lb[fixed])
        with np.errstate(all="ignore"):
            r = lsq_linear(*args, bounds=(lb[free], ub[free]), method="bvls", tol=1e-15)
        if not np.all(np.isfinite(r.x)):  # BVLS breaks down on some degenerate A
            r = lsq_linear(*args, bounds=(lb[free], ub[free]), method="trf", tol=1e-15,
                           lsq_solver="exact")
        x[free] = np.clip(r.x, lb[free], ub[free])
    return np.linalg.norm(A @ x - b), x


def corner_hull_distance(A, b, lb, ub, cap=1e4):
    """Distance from b to Z built independently: hull of the 2^n box corners mapped by A.

    Infinite bounds are replaced by lb + cap (an inner approximation of Z, so the
    result is an upper bound of the true distance that is exact when the closest
    point needs less than cap in each variable)."""
    m, n = A.shape
    ubc = np.where(np.isinf(ub), lb + cap, ub)
    if m == 1:
        a = A[0]
        lo = np.sum(np.minimum(a * lb, a * ubc))
        hi = np.sum(np.maximum(a * lb, a * ubc))
        return float(max(0.0, lo - b[0], b[0] - hi))
    bits = (np.arange(2**n)[:, None] >> np.arange(n)) & 1
    P = (np.where(bits == 1, ubc, lb)) @ A.T
    cen = P.mean(axis=0)
    _, S, Vt = np.linalg.svd(P - cen)
    if S[0] <= 1e-300:
        return float(np.linalg.norm(b - cen))
    if S[1] <= 1e-12 * S[0]:  # collinear: a segment
        e = Vt[0]
        t = (P - cen) @ e
        tb = np.clip((b - cen) @ e, t.min(), t.max())
        return float(np.linalg.norm(b - cen - tb * e))
    hull = ConvexHull(P)
    if np.all(hull.equations[:, :2] @ b + hull.equations[:, 2] <= 0):
        return 0.0
    best = np.inf
    for i, j in hull.simplices:
        p, q = P[i], P[j]
        g = q - p
        t = np.clip((b - p) @ g / (g @ g), 0.0, 1.0)
        best = min(best, np.linalg.norm(b - p - t * g))
    return float(best)


def closest_distance(A, b, lb, ub):
    """Best of two independent upper bounds of dist(b, Z): BVLS and the corner hull
    (the hull only for m <= 2 and few columns; BVLS with capped bounds otherwise)."""
    d1, _ = closest_residual(A, b, lb, ub)
    d1 = d1 if np.isfinite(d1) else np.inf
    if A.shape[0] > 2 or A.shape[1] > 12:
        d2, _ = closest_residual(A, b, lb, ub, cap=True)
        return min(d1, d2 if np.isfinite(d2) else np.inf)
    return min(d1, corner_hull_distance(A, b, lb, ub))


def projection_violation(A, b, lb, ub, x, scale):
    """How far A x is from being the projection of b on Z = {A x : lb <= x <= ub}.

    Optimality of min |A x - b|^2 over the box, recomputed in NumPy: with
    d = b - A x, x must maximize d.(A x') over the box, i.e. the support gap
    h(d) - d.(A x) = sum_k max(s_k (ub_k - x_k), s_k (lb_k - x_k)), s = A^T d,
    must vanish (an infinite side counts the gain of a move by 1 + |x_k|).
    Returns gap / scale^2: roundoff in d is ~1e-16 scale, so the gap's own
    roundoff is ~1e-16 scale^2 (a misplaced b* by delta gives |d| delta)."""
    d = b - A @ x
    s = d @ A
    up = np.where(np.isinf(ub), 1.0 + np.abs(x), ub - x)
    dn = np.where(np.isinf(lb), 1.0 + np.abs(x), x - lb)
    gap = np.where(s > 0, s * up, np.where(s < 0, -s * dn, 0.0))
    return float(np.sum(gap) / scale**2)


def torque_scale(A, b, lb, ub):
    """|b|_1 + sum_k |a_k| max(|finite bound|, 2): the scale of the feasibility tolerance (N m)."""
    bb = np.maximum(np.where(np.isinf(lb), 2.0, np.abs(lb)), np.where(np.isinf(ub), 2.0, np.abs(ub)))
    return float(np.abs(b).sum() + np.linalg.norm(A, axis=0) @ bb) + 1e-300


def face_oracle(w, c, lb, ub, A, bstar, d, rtol=1e-9):
    """The criterion on {A x = b*, box} for b* on the face of Z with outward normal d,
    as a well-posed problem for daqp.

    Every feasible x maximizes d.(A x) over the box, so x_k is at ub_k where
    d.a_k > 0 and at lb_k where d.a_k < 0 (|d.a_k| > rtol |d||a_k|).  The other
    columns lie in the face: their rows are replaced by an orthonormal basis of
    their span (SVD, rank tolerance 1e-10), which makes the equalities independent
    and b* - (fixed torque) interior to their zonotope for generic data.  Returns
    (x, daqp flag)."""
    s = d @ A
    cross = np.abs(s) > rtol * np.linalg.norm(d) * np.linalg.norm(A, axis=0)
    x = np.where(s > 0, ub, lb).astype(float)
    x[~cross] = 0.0
    rest = ~cross
    if not np.any(rest):
        return x, 1
    target = bstar - A[:, cross] @ x[cross]
    U, S, _ = np.linalg.svd(A[:, rest], full_matrices=False)
    rank = int(np.sum(S > 1e-10 * max(S[0], 1e-300))) if S.size else 0
    if rank == 0:
        x[rest] = np.clip(c[rest], lb[rest], ub[rest])
        return x, 1
    Q = U[:, :rank]
    xr, flag = daqp_retry(w[rest], c[rest], lb[rest], ub[rest], Q.T @ A[:, rest], Q.T @ target)
    x[rest] = xr
    return x, flag


# ------------------------------------------------------------------ instances
def paper_A(rng):
    """R diag(fo) with the sign structure of (14), random ra, rb, rc, fo."""
    ra, rb, rc = rng.uniform(0.01, 0.05, 3)
    fo = rng.uniform(300.0, 3000.0, 6)
    R = np.array([[ra, -ra, 0, 0, rb, -rb], [0, 0, ra, -ra, rc, -rc]])
    return R * fo


def dense_A(rng, m=2, n=6):
    return rng.normal(size=(m, n)) * rng.uniform(1.0, 100.0)


def random_box(rng, n, inf_frac):
    lb = rng.uniform(0.0, 1.5, n)
    ub = lb + rng.uniform(0.05, 1.5, n)
    ub[rng.random(n) < inf_frac] = np.inf
    return lb, ub


def support_point(A, lb, ub, d):
    """x maximizing d.(A x) over the box (None when unbounded)."""
    s = d @ A
    if np.any((s > 0) & np.isinf(ub)):
        return None
    return np.where(s > 0, ub, lb)



def random_support_point(rng, A, lb, ub, tries=100):
    """A random unit direction d and the box corner whose image A x is Z's support
    point in that direction (``(d, None)`` if every try hit an unbounded direction)."""
    for _ in range(tries):
        d = rng.normal(size=A.shape[0])
        d /= np.linalg.norm(d)
        xs = support_point(A, lb, ub, d)
        if xs is not None:
            return d, xs
    return d, None


def random_instance(rng, i):
    """Cycle through A type, b type (inside / 1e-8 from the edge / many active)."""
    A = paper_A(rng) if i % 2 == 0 else dense_A(rng)
    n = A.shape[1]
    kind = i % 3
    lb, ub = random_box(rng, n, 0.3 if i % 4 else 0.0)
    w = rng.uniform(0.2, 5.0, n)
    c = rng.uniform(-0.5, 2.5, n)
    ubf = np.where(np.isinf(ub), lb + 2.0, ub)
    if kind == 2:  # targets far outside the box: many active bounds
        lo_side = rng.random(n) < 0.5
        c = np.where(lo_side, lb - rng.uniform(0, 1, n), ubf + rng.uniform(0, 1, n))
    if kind == 1:  # boundary point pulled in by 1e-8 of the size of Z
        d, xs = random_support_point(rng, A, lb, ub)
        if xs is None:
            return None
        p = A @ xs
        b = p + 1e-8 * (A @ ((lb + ubf) / 2) - p)
    else:
        b = A @ rng.uniform(lb, ubf)
    return w, c, lb, ub, A, b, kind


def rel_err(x, ref):
    return float(np.max(np.abs(x - ref) / np.maximum(1.0, np.abs(ref))))


# ------------------------------------------------------------------ tests
def test_worked_example_22_24():
    """(22)-(24): one joint, arms r and -r, criterion (21), exact formulas."""
    r, fo, alpha = 0.03, 1200.0, 1.0 / 3.0
    A = np.array([[r * fo, -r * fo]])
    edge = 2 * alpha * r * fo
    for G in np.concatenate([np.linspace(-3 * edge, 3 * edge, 61), [edge, -edge, 0.0]]):
        res = solve_qp([1, 1], [alpha, alpha], [0, 0], [np.inf, np.inf], A, [G])
        f1 = alpha * fo + G / (2 * r) if G >= -edge else 0.0
        f2 = alpha * fo - G / (2 * r) if G <= edge else 0.0
        # outside the co-contraction band the active muscle alone carries G
        if G > edge:
            f1 = G / r
        if G < -edge:
            f2 = -G / r
        assert res.status == QP_OPTIMAL
        np.testing.assert_allclose(res.x * fo, [f1, f2], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(res.torque_achieved, [G], rtol=1e-12, atol=1e-12)


def test_against_daqp_10000():
    rng = np.random.default_rng(20100401)
    n_tested = n_kkt = 0
    worst = worst_kkt = 0.0
    by_kind = [0, 0, 0]
    i = 0
    while n_tested < 10_000:
        inst = random_instance(rng, i)
        i += 1
        if inst is None:
            continue
        w, c, lb, ub, A, b, kind = inst
        res = solve_qp(w, c, lb, ub, A, b)
        assert res.status == QP_OPTIMAL, (i, res)
        xd, flag = daqp_solve(w, c, lb, ub, A, b)
        err = rel_err(res.x, xd) if flag == 1 else np.inf
        if err <= TOL:
            worst = max(worst, err)
        else:  # reference inaccurate: certify our x by KKT instead
            v = kkt_violation(w, c, lb, ub, A, b, res.x)
            assert v <= TOL, (i, kind, err, v)
            n_kkt += 1
            worst_kkt = max(worst_kkt, v)
        n_tested += 1
        by_kind[kind] += 1
    print(f"\n[daqp] instances={n_tested} by kind={by_kind} max rel err={worst:.3e} "
          f"checked by KKT instead={n_kkt} (max KKT violation {worst_kkt:.3e})")
    assert n_kkt < 0.01 * n_tested


def test_against_quadprog_interior():
    rng = np.random.default_rng(7)
    worst = 0.0
    done = 0
    for i in range(3000):
        inst = random_instance(rng, 3 * i)  # kind 0: b inside Z
        w, c, lb, ub, A, b, _ = inst
        res = solve_qp(w, c, lb, ub, A, b)
        try:
            xq = quadprog_solve(w, c, lb, ub, A, b)
        except ValueError:  # quadprog's own degeneracy failures
            continue
        err = rel_err(res.x, xq)
        if err > TOL:
            assert kkt_violation(w, c, lb, ub, A, b, res.x) <= TOL
        else:
            worst = max(worst, err)
        done += 1
    print(f"\n[quadprog] instances={done} max rel err={worst:.3e}")
    assert done > 2500


def _outside_instance(rng, i):
    A = paper_A(rng) if i % 2 == 0 else dense_A(rng)
    n = A.shape[1]
    lb, ub = random_box(rng, n, 0.3 if i % 3 == 0 else 0.0)
    w = rng.uniform(0.2, 5.0, n)
    c = rng.uniform(-0.5, 2.5, n)
    if i % 5 == 0:
        w, c = 1.0 / (np.where(np.isinf(ub), lb + 2, ub) - lb), (lb + np.where(np.isinf(ub), lb + 2, ub)) / 2
    d, xs = random_support_point(rng, A, lb, ub)
    if xs is None:
        return None
    size = np.linalg.norm(np.abs(A) @ (np.where(np.isinf(ub), lb + 2, ub) - lb))
    b = A @ xs + d * size * rng.choice([1e-6, 1e-3, 0.1, 1.0, 10.0])
    return w, c, lb, ub, A, b


def test_infeasible_fallback_projection_and_criterion():
    rng = np.random.default_rng(11)
    worst_res = worst_abs = worst_kkt = 0.0
    done = 0
    for i in range(600):
        inst = _outside_instance(rng, i)
        if inst is None:
            continue
        w, c, lb, ub, A, b = inst
        res = solve_qp(w, c, lb, ub, A, b)
        assert res.status == QP_INFEASIBLE_FALLBACK
        assert np.all(res.x >= lb) and np.all(res.x <= ub)
        np.testing.assert_allclose(res.torque_achieved, A @ res.x)
        ours = np.linalg.norm(res.torque_achieved - b)
        d_bvls, xlsq = closest_residual(A, b, lb, ub)
        d_hull = corner_hull_distance(A, b, lb, ub)
        ref = min(d_bvls, d_hull)
        # 1e-9 relative to the distance, plus roundoff of b* itself (1e-12 of the torque scale)
        scale = np.abs(b).sum() + np.abs(A).sum(axis=0) @ np.where(np.isinf(ub), np.abs(lb), np.abs(ub))
        slack = TOL * ref + 1e-12 * scale
        assert abs(d_hull - d_bvls) <= slack  # the two references agree
        rel = abs(ours - ref) / ref
        worst_res = max(worst_res, rel)
        worst_abs = max(worst_abs, abs(ours - ref) / scale)
        assert abs(ours - ref) <= slack, (i, ours, d_bvls, d_hull)
        # b* is unique: compare the achieved torques too
        np.testing.assert_allclose(res.torque_achieved, A @ xlsq, rtol=0, atol=1e-7 * np.linalg.norm(b))
        # x minimizes the criterion among box-feasible x with A x = b*
        v = kkt_violation(w, c, lb, ub, A, res.torque_achieved, res.x)
        worst_kkt = max(worst_kkt, v)
        assert v <= TOL, (i, v)
        done += 1
    print(f"\n[infeasible] instances={done} |b - A x| vs BVLS/hull: max rel diff={worst_res:.3e}, "
          f"max diff / torque scale={worst_abs:.3e}; "
          f"max KKT violation on A x = b*={worst_kkt:.3e}")
    assert done > 500


def test_infeasible_m1_interval():
    A = np.array([[30.0, -20.0, 0.0]])
    lb, ub = np.array([0.1, 0.2, 0.0]), np.array([0.5, 0.9, 1.0])
    res = solve_qp(np.ones(3), [0.3, 0.3, 2.0], lb, ub, A, [100.0])
    assert res.status == QP_INFEASIBLE_FALLBACK
    np.testing.assert_allclose(res.x, [0.5, 0.2, 1.0])
    np.testing.assert_allclose(res.torque_achieved, [30 * 0.5 - 20 * 0.2])


def test_general_m3_feasible_and_infeasible_flagged():
    rng = np.random.default_rng(3)
    for _ in range(300):
        A = rng.normal(size=(3, 8)) * 20
        lb, ub = random_box(rng, 8, 0.2)
        w, c = rng.uniform(0.2, 5, 8), rng.uniform(-0.5, 2.5, 8)
        b = A @ rng.uniform(lb, np.where(np.isinf(ub), lb + 2, ub))
        res = solve_qp(w, c, lb, ub, A, b)
        assert res.status == QP_OPTIMAL
        xd, flag = daqp_solve(w, c, lb, ub, A, b)
        if flag != 1 or rel_err(res.x, xd) > TOL:
            assert kkt_violation(w, c, lb, ub, A, b, res.x) <= TOL
    # outside the unit cube: b* = (1, .5, .5), reached by the only x with A x = b*
    res = solve_qp(np.ones(3), np.zeros(3), np.zeros(3), np.ones(3), np.eye(3), [2.0, 0.5, 0.5])
    assert res.status == QP_INFEASIBLE_FALLBACK
    np.testing.assert_allclose(res.x, [1.0, 0.5, 0.5], rtol=0, atol=1e-15)
    # b* on an edge of the cube's image with a free direction: A = [I, e1 + e2]
    A = np.hstack([np.eye(3), [[1.0], [1.0], [0.0]]])
    res = solve_qp(np.ones(4), [0.0, 0.0, 0.0, 0.9], np.zeros(4), np.ones(4), A, [5.0, 5.0, 0.25])
    assert res.status == QP_INFEASIBLE_FALLBACK
    np.testing.assert_allclose(res.x, [1.0, 1.0, 0.25, 1.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(res.torque_achieved, [2.0, 2.0, 0.25], rtol=0, atol=1e-14)


# ------------------------------------------------------------------ any number of rows
def rows_A(rng, m, n, structure):
    """(m, n) moment-arm-like matrices: 'dense' (generic: every face of Z has a single
    preimage) or 'pairs' (agonist/antagonist pairs a, -s a as in (14): faces of Z
    have preimages of positive dimension, so the criterion matters on them)."""
    scale = 10 ** rng.uniform(0, 2)
    if structure == "dense":
        return rng.normal(size=(m, n)) * scale
    h = (n + 1) // 2
    B = rng.normal(size=(m, h)) * scale
    A = np.hstack([B, -B * rng.uniform(0.5, 2.0, h)])[:, :n]
    return np.ascontiguousarray(A[:, rng.permutation(n)])   # C, as the kernel passes it (an F copy would compile the QP again)


def rows_instance(rng, m, kind, structure="dense", inf_frac=0.3):
    """A random problem with m rows, n in m..3m+6 variables and b by ``kind``:

    'inside'  b = A x0, x0 uniform in the box (ub = +inf replaced by lb + 2 for x0);
    'active'  the same with targets c outside the box (many bounds active);
    'near'    a support point of Z pulled inside by 1e-8 of its size (x0 near a vertex);
    'face'    b exactly on a face of Z: d is orthogonal to k < m columns (which are
              put in a common k-dim subspace, three more than k of them, so the
              face's preimage is not a point), x0 maximizes d.(A x) with those inside;
    'outside' beyond a support point by 0.1, 1 or 10 times the size of Z.
    'pairs' use n >= 2 m (full row rank); boxes are finite for 'near' (bounded Z).
    Returns (w, c, lb, ub, A, b, d) with d the face normal for 'face'/'outside'."""
    n = int(rng.integers(m if structure == "dense" else 2 * m, 3 * m + 7))
    if kind == "near":
        inf_frac = 0.0
    A = rows_A(rng, m, n, structure)
    lb, ub = random_box(rng, n, inf_frac)
    w = rng.uniform(0.2, 5.0, n)
    c = rng.uniform(-0.5, 2.5, n)
    ubf = np.where(np.isinf(ub), lb + 2.0, ub)
    if kind == "active":
        c = np.where(rng.random(n) < 0.5, lb - rng.uniform(0, 1, n), ubf + rng.uniform(0, 1, n))
    if kind in ("inside", "active"):
        return w, c, lb, ub, A, A @ rng.uniform(lb, ubf), None
    if kind == "face":
        k = int(rng.integers(0, m))
        free = rng.choice(n, size=min(k + 3, n) if k else 0, replace=False)
        d = rng.normal(size=m)
        if k:
            V, _ = np.linalg.qr(rng.normal(size=(m, k)))
            A[:, free] = V @ rng.normal(size=(k, free.size)) * np.abs(A).mean()
            d -= V @ (V.T @ d)
        d /= np.linalg.norm(d)
        s = d @ A
        s[free] = 0.0
        if np.any((s > 0) & np.isinf(ub)):
            return None
        x0 = np.where(s > 0, ub, lb)
        x0[free] = rng.uniform(lb[free], ubf[free])
        return w, c, lb, ub, A, A @ x0, d
    d, xs = random_support_point(rng, A, lb, ub)
    if xs is None:
        return None
    p = A @ xs
    if kind == "near":
        return w, c, lb, ub, A, p + 1e-8 * (A @ ((lb + ubf) / 2) - p), None
    size = np.linalg.norm(np.abs(A) @ (ubf - lb))
    return w, c, lb, ub, A, p + d * size * rng.choice([0.1, 1.0, 10.0]), d


def daqp_retry(w, c, lb, ub, A, b):
    """daqp with tight tolerances, then (if it reports failure) with its defaults."""
    x, flag = daqp_solve(w, c, lb, ub, A, b)
    if flag == 1:
        return x, flag
    m, n = A.shape
    sense = np.zeros(n + m, dtype=np.int32)
    sense[n:] = 5
    x, _, flag, _ = daqp.solve(np.diag(2.0 * w), -2.0 * w * c, np.ascontiguousarray(A),
                               np.concatenate([np.where(np.isinf(ub), BIG, ub), b]),
                               np.concatenate([lb, b]), sense)
    return np.asarray(x), flag


def check_against(w, c, lb, ub, A, target, x, ref, flag):
    """x equals the daqp reference to TOL, or (reference inaccurate) passes the KKT check.
    Returns (relative error or None, KKT violation or None)."""
    err = rel_err(x, ref) if flag == 1 else np.inf
    if err <= TOL:
        return err, None
    v = kkt_violation(w, c, lb, ub, A, target, x)
    assert v <= TOL, (err, v)
    return None, v


def test_rows_1_to_12_feasible_against_daqp():
    """m = 1..12 rows, b achievable (inside, many bounds active, within 1e-8 of a
    vertex of Z): status QP_OPTIMAL and x = daqp's to 1e-9 (KKT check when daqp is
    inaccurate, which must stay rare)."""
    rng = np.random.default_rng(2024)
    worst, n_kkt, done = 0.0, 0, 0
    for m in range(1, 13):
        for i in range(36):
            inst = rows_instance(rng, m, ("inside", "active", "near")[i % 3],
                                 ("dense", "pairs")[(i // 3) % 2], 0.3 if i % 4 else 0.0)
            if inst is None:
                continue
            w, c, lb, ub, A, b, _ = inst
            res = solve_qp(w, c, lb, ub, A, b)
            assert res.status == QP_OPTIMAL, (m, i, res.status)
            assert np.all(res.x >= lb) and np.all(res.x <= ub)
            err, v = check_against(w, c, lb, ub, A, b, res.x, *daqp_retry(w, c, lb, ub, A, b))
            worst = max(worst, err or 0.0)
            n_kkt += v is not None
            done += 1
    print(f"\n[rows feasible] instances={done} max rel err vs daqp={worst:.3e} KKT instead={n_kkt}")
    assert done > 400 and n_kkt < 0.02 * done


def test_rows_exactly_on_a_face():
    """b exactly on a face of Z (dimension 0..m-1) with a face preimage of positive
    dimension: status QP_OPTIMAL, A x = b, and x = the criterion's minimizer, by daqp
    on the well-posed problem left after fixing the columns that cross the face
    (the construction's normal d, see ``face_oracle``)."""
    rng = np.random.default_rng(77)
    worst, n_kkt, done = 0.0, 0, 0
    for m in range(1, 13):
        for i in range(14):
            inst = rows_instance(rng, m, "face", ("dense", "pairs")[i % 2], 0.3 if i % 4 == 0 else 0.0)
            if inst is None:
                continue
            w, c, lb, ub, A, b, d = inst
            res = solve_qp(w, c, lb, ub, A, b)
            assert res.status == QP_OPTIMAL, (m, i, res.status)
            assert np.all(res.x >= lb) and np.all(res.x <= ub)
            assert np.linalg.norm(A @ res.x - b) <= 2e-12 * torque_scale(A, b, lb, ub)
            err, v = check_against(w, c, lb, ub, A, b, res.x, *face_oracle(w, c, lb, ub, A, b, d))
            worst = max(worst, err or 0.0)
            n_kkt += v is not None
            done += 1
    print(f"\n[rows on a face] instances={done} max rel err vs face oracle={worst:.3e} KKT instead={n_kkt}")
    assert done > 120 and n_kkt < 0.05 * done


def test_rows_1_to_12_infeasible_fallback():
    """b far outside Z, m = 1..12: QP_INFEASIBLE_FALLBACK; A x = A x_bvls (scipy's
    BVLS, unique) to 1e-8 of |b|; A x is the projection of b on Z by its own
    certificate (``projection_violation``); and x is the criterion's minimizer on
    A x = b*, by daqp on the problem left after fixing the columns with
    |d.a_k| > 1e-9 |d||a_k| (d = b - A x_bvls) to their bounds and projecting the
    rows on the span of the rest (``face_oracle``), with the KKT check as backup.
    Boxes are finite here (scipy's BVLS needs no stand-in for infinite bounds)."""
    rng = np.random.default_rng(4242)
    worst_t, worst_x, n_kkt, done = 0.0, 0.0, 0, 0
    for m in range(1, 13):
        for i in range(24):
            inst = rows_instance(rng, m, "outside", ("pairs", "dense", "pairs")[i % 3], 0.0)
            if inst is None:
                continue
            w, c, lb, ub, A, b, _ = inst
            if i % 5 == 0:  # criterion (27)
                w, c = 1.0 / (ub - lb), (lb + ub) / 2
            res = solve_qp(w, c, lb, ub, A, b)
            assert res.status == QP_INFEASIBLE_FALLBACK, (m, i, res.status)
            assert np.all(res.x >= lb) and np.all(res.x <= ub)
            r = lsq_linear(A, b, bounds=(lb, ub), method="bvls", tol=1e-15)
            bstar = A @ r.x
            et = np.linalg.norm(res.torque_achieved - bstar) / np.linalg.norm(b)
            assert et <= 1e-8, (m, i, et)
            worst_t = max(worst_t, et)
            scale = torque_scale(A, b, lb, ub)
            assert projection_violation(A, b, lb, ub, res.x, scale) <= 1e-12
            tq = res.torque_achieved
            err, v = check_against(w, c, lb, ub, A, tq, res.x, *face_oracle(w, c, lb, ub, A, tq, b - bstar))
            worst_x = max(worst_x, err or 0.0)
            n_kkt += v is not None
            done += 1
    print(f"\n[rows infeasible] instances={done} |A x - A x_bvls|/|b| max={worst_t:.3e} "
          f"x vs face oracle max rel err={worst_x:.3e} KKT instead={n_kkt}")
    assert done > 250 and n_kkt < 0.05 * done


@njit(cache=True)
def _solve_loop(w, c, lb, ub, A, B, X, work, warm):
    """qp_solve (or qp_solve_warm) over the rows of B inside numba: total iterations,
    -1 if a status other than optimal / fallback occurs."""
    total = 0
    for i in range(B.shape[0]):
        if warm:
            st_, it = qp_solve_warm(w, c, lb, ub, A, B[i], X[i], work)
        else:
            st_, it = qp_solve(w, c, lb, ub, A, B[i], X[i], work)
        total += it
        if st_ != 0 and st_ != 1:
            return -1
    return total


def test_rows_compiled_layouts_and_warm_start():
    """qp_solve from numba with A C-contiguous or a strided (non-contiguous) view gives
    the same x (feasible and fallback b, m = 5); warm starts along a smooth torque
    path take fewer iterations and agree with cold solves."""
    rng = np.random.default_rng(8)
    m, n = 5, 17
    A = rows_A(rng, m, n, "pairs")
    lb, ub = random_box(rng, n, 0.0)
    w, c = 1.0 / (ub - lb), (lb + ub) / 2
    x0 = rng.uniform(lb, ub)
    B = np.array([A @ x0 * (1 + 0.01 * t) for t in range(20)] + [A @ x0 * 3.0, -A @ x0 * 5.0])
    big = np.zeros((m, 3 * n))
    big[:, ::3] = A
    outs = []
    for Av in (A, big[:, ::3]):
        X = np.empty((B.shape[0], n))
        work = np.zeros(qp_work_size(n, m))
        assert _solve_loop(w, c, lb, ub, Av, B, X, work, False) >= 0
        outs.append(X)
    for X in outs[1:]:
        np.testing.assert_array_equal(X, outs[0])
    for i, b in enumerate(B):
        ref = solve_qp(w, c, lb, ub, A, b)
        assert ref.status == (QP_OPTIMAL if i < 20 else QP_INFEASIBLE_FALLBACK)
        np.testing.assert_array_equal(outs[0][i], ref.x)
    Xw = np.empty((20, n))
    work = np.zeros(qp_work_size(n, m))
    it_cold = _solve_loop(w, c, lb, ub, A, B[:20], Xw, work, False)
    it_warm = _solve_loop(w, c, lb, ub, A, B[:20], Xw, work, True)
    assert 0 <= it_warm < it_cold
    assert rel_err(Xw, outs[0][:20]) <= 1e-12


def test_rows_fallback_allocates_nothing():
    """The any-m fallback (BVLS, face steps, Newton on reduced rows) allocates
    nothing: NRT allocation counts of a compiled loop do not grow with the number
    of solves (numba's NRT statistics need a fresh interpreter)."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent("""
        import numpy as np
        from numba import njit
        from numba.core.runtime import rtsys
        from nmsim.control.force_sharing.qp import qp_solve, qp_work_size

        @njit
        def loop(w, c, lb, ub, A, b, x, work, K):
            s = 0
            for _ in range(K):
                st, it = qp_solve(w, c, lb, ub, A, b, x, work)
                s += st
            return s

        rng = np.random.default_rng(0)
        m, n = 6, 15
        A = rng.normal(size=(m, 2 * n))[:, ::2]
        lb, ub, w, c = np.zeros(n), np.ones(n), np.ones(n), np.full(n, 0.3)
        x, work = np.empty(n), np.zeros(qp_work_size(n, m))
        counts = []
        for b in (A @ rng.uniform(0, 1, n), A @ rng.uniform(0, 1, n) * 5):
            loop(w, c, lb, ub, A, b, x, work, 1)
            for K in (1, 50):
                s0 = rtsys.get_allocation_stats()
                status = loop(w, c, lb, ub, A, b, x, work, K)
                s1 = rtsys.get_allocation_stats()
                counts.append((status // K, s1.alloc - s0.alloc))
        print(counts)
    """)
    env = dict(__import__("os").environ, NUMBA_NRT_STATS="1")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    counts = eval(out.stdout.strip().splitlines()[-1])
    assert [s for s, _ in counts] == [QP_OPTIMAL, QP_OPTIMAL, QP_INFEASIBLE_FALLBACK, QP_INFEASIBLE_FALLBACK]
    # only the arguments' boxing allocates, the same for 1 and 50 solves
    assert counts[0][1] == counts[1][1] and counts[2][1] == counts[3][1], counts
def test_bad_input_status_and_errors():
    A = np.array([[1.0, -1.0]])
    good = dict(w=[1.0, 1.0], c=[0.0, 0.0], lb=[0.0, 0.0], ub=[1.0, np.inf], A=A, b=[0.5])
    for key, val in [("w", [np.nan, 1.0]), ("w", [0.0, 1.0]), ("c", [np.inf, 0.0]),
                     ("b", [np.nan]), ("A", [[np.inf, 1.0]]), ("lb", [2.0, 0.0]),
                     ("ub", [np.nan, 1.0])]:
        kw = dict(good, **{key: val})
        with pytest.raises(ValueError, match=key if key != "ub" else "NaN"):
            solve_qp(**kw)
        res = solve_qp(**kw, validate=False)
        assert res.status == QP_BAD_INPUT and np.all(np.isnan(res.x))
    with pytest.raises(ValueError, match="length"):
        solve_qp([1.0], [0.0, 0.0], [0.0, 0.0], [1.0, 1.0], A, [0.5])
    with pytest.raises(ValueError, match="b must have length 1"):
        solve_qp(**dict(good, b=[0.5, 0.5]))
    # compiled entry point: too small a workspace is bad input, never a crash
    x = np.empty(2)
    st_, _ = qp_solve(np.ones(2), np.zeros(2), np.zeros(2), np.ones(2), A, np.array([0.5]), x, np.empty(3))
    assert st_ == QP_BAD_INPUT and np.all(np.isnan(x))


def test_compiled_interface_and_warm_start():
    rng = np.random.default_rng(5)
    A = paper_A(rng)
    lb, ub = random_box(rng, 6, 0.0)
    w, c = 1 / (ub - lb), (lb + ub) / 2
    b = A @ rng.uniform(lb, ub)
    work = np.zeros(qp_work_size(6, 2))
    assert work.size == qp_work_size.py_func(6, 2)
    x = np.empty(6)
    st_, it = qp_solve(w, c, lb, ub, A, b, x, work)
    assert st_ == QP_OPTIMAL
    x2 = np.empty(6)
    st2, it2 = qp_solve_warm(w, c, lb, ub, A, b * (1 + 1e-6), x2, work)
    assert st2 == QP_OPTIMAL and it2 <= it
    ref = solve_qp(w, c, lb, ub, A, b * (1 + 1e-6))
    assert isinstance(ref, QPResult)
    assert rel_err(x2, ref.x) <= 1e-12
    np.testing.assert_allclose(A @ x, b, rtol=1e-12)


# ------------------------------------------------------------------ hypothesis
def make_degenerate(m, n, seed, structure, inf_frac, where):
    """Degenerate moment-arm matrices and b near/beyond the achievable edge."""
    rng = np.random.default_rng(seed)
    if structure == "paper" and m == 2:
        A = paper_A(rng)
        n = 6
    else:
        A = rng.normal(size=(m, n)) * 10 ** rng.uniform(-1, 2)
    if structure == "zero_cols":
        A[:, rng.random(n) < 0.4] = 0.0
    elif structure == "parallel" and n > 1:
        for k in range(1, n):
            if rng.random() < 0.5:
                A[:, k] = A[:, rng.integers(0, k)] * rng.choice([-2.0, -1.0, 0.5, 1.0, 3.0])
    elif structure == "rank1":
        A = np.outer(rng.normal(size=m), rng.normal(size=n)) * 10
    lb = rng.uniform(-1.0, 1.5, n)
    width = rng.uniform(0.0, 2.0, n) * (rng.random(n) > 0.1)  # some fixed variables
    ub = lb + width
    ub[rng.random(n) < inf_frac] = np.inf
    w = 10 ** rng.uniform(-1, 1, n)
    c = rng.uniform(-2.0, 3.0, n)
    ubf = np.where(np.isinf(ub), lb + 2.0, ub)
    if where == "inside":
        b = A @ rng.uniform(lb, ubf)
    else:
        d = rng.normal(size=m)
        d /= np.linalg.norm(d)
        s = d @ A
        xs = np.where(s > 0, ubf, lb)
        p = A @ xs
        size = np.linalg.norm(np.abs(A) @ (ubf - lb)) + 1e-3
        step = {"edge": 0.0, "near_in": -1e-8, "near_out": 1e-8, "outside": 0.3}[where]
        b = p + step * size * d
    return w, c, lb, ub, A, b


STRUCTURES = ["dense", "paper", "zero_cols", "parallel", "rank1"]
WHERE = ["inside", "edge", "near_in", "near_out", "outside"]


@st.composite
def degenerate_problems(draw):
    return make_degenerate(
        draw(st.integers(1, 2)), draw(st.integers(1, 7)), draw(st.integers(0, 2**32 - 1)),
        draw(st.sampled_from(STRUCTURES)), draw(st.sampled_from([0.0, 0.3, 1.0])),
        draw(st.sampled_from(WHERE)),
    )


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(degenerate_problems())
def test_property_kkt_and_flags(prob):
    check_degenerate(*prob)


def check_degenerate(w, c, lb, ub, A, b):
    res = solve_qp(w, c, lb, ub, A, b)  # must never raise
    assert res.status in (QP_OPTIMAL, QP_INFEASIBLE_FALLBACK)
    assert np.all(np.isfinite(res.x))
    assert np.all(res.x >= lb) and np.all(res.x <= ub)
    scale = np.abs(b).sum() + np.abs(A) @ np.where(np.isinf(ub), np.abs(lb) + 2, np.maximum(np.abs(lb), np.abs(ub)))
    scale = float(np.max(scale)) + 1e-300
    if res.status == QP_OPTIMAL:
        # x itself (in the box, A x = b) certifies that b is achievable; KKT
        # (which includes the 1e-9 primal check) certifies optimality
        assert kkt_violation(w, c, lb, ub, A, b, res.x) <= TOL
    else:
        # b is not achievable, A x is the closest achievable torque,
        # and x is optimal for A x = b*
        ref = closest_distance(A, b, lb, ub)
        assert ref > 1e-13 * scale
        ours = np.linalg.norm(res.torque_achieved - b)
        assert abs(ours - ref) <= TOL * max(ref, 1e-12 * scale) + 1e-12 * scale
        assert kkt_violation(w, c, lb, ub, A, res.torque_achieved, res.x) <= TOL


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([20, 21, 25, 27]))
def test_property_paper_criteria(seed, crit):
    """The four criteria as the criteria objects build them, b anywhere."""
    rng = np.random.default_rng(seed)
    A = paper_A(rng)
    if crit in (20, 21):
        lb, ub = np.zeros(6), np.full(6, np.inf)
        w, c = np.ones(6), np.full(6, 0.0 if crit == 20 else 1.0 / 3.0)
    else:
        lb = rng.uniform(0.0, 2.0, 6)
        ub = lb + rng.uniform(0.01, 0.6, 6)
        c = (lb + ub) / 2
        w = np.ones(6) if crit == 25 else 1.0 / (ub - lb)
    b = rng.normal(size=2) * rng.choice([1.0, 10.0, 100.0])
    res = solve_qp(w, c, lb, ub, A, b)
    if crit in (20, 21):  # the paper's R positively spans R^2: always feasible
        assert res.status == QP_OPTIMAL
    assert res.status in (QP_OPTIMAL, QP_INFEASIBLE_FALLBACK)
    target = b if res.status == QP_OPTIMAL else res.torque_achieved
    assert kkt_violation(w, c, lb, ub, A, target, res.x) <= TOL


@st.composite
def degenerate_problems_any_m(draw):
    m = draw(st.integers(1, 12))
    return make_degenerate(
        m, draw(st.integers(1, 3 * m + 6)), draw(st.integers(0, 2**32 - 1)),
        draw(st.sampled_from(STRUCTURES)), draw(st.sampled_from([0.0, 0.3, 1.0])),
        draw(st.sampled_from(WHERE)),
    )


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(degenerate_problems_any_m())
def test_property_any_m_status_box_residual(prob):
    """m = 1..12 with degenerate A (zero, parallel, rank-1 columns, fixed variables,
    infinite bounds) and b inside, on, 1e-8 inside/outside the edge of Z, or far
    outside.  Never raises and never QP_MAX_ITER; x in the box; the status agrees
    with the distance from b to Z: QP_OPTIMAL certifies itself (A x = b, x in the
    box) and passes the KKT check; QP_INFEASIBLE_FALLBACK has A x certified as the
    projection of b on Z (with infinite bounds replaced by the documented 1e6 stand-in),
    no farther from b than scipy's BVLS, b at least 1e-13 of the torque scale away,
    and x passes the KKT check on A x = b*."""
    w, c, lb, ub, A, b = prob
    res = solve_qp(w, c, lb, ub, A, b)
    assert res.status in (QP_OPTIMAL, QP_INFEASIBLE_FALLBACK), res.status
    assert np.all(np.isfinite(res.x)) and np.all(res.x >= lb) and np.all(res.x <= ub)
    scale = torque_scale(A, b, lb, ub)
    ours = np.linalg.norm(res.torque_achieved - b)
    if res.status == QP_OPTIMAL:
        # the documented residual floor: 1e-10 of |b| + sum_k |a_k| |x_k|
        assert ours <= 1e-10 * (scale + np.linalg.norm(A, axis=0) @ np.abs(res.x))
        assert kkt_violation(w, c, lb, ub, A, b, res.x) <= TOL
        return
    # an infinite bound reached at the documented stand-in counts as a bound
    lbc = np.where(np.isinf(lb) & (res.x <= np.minimum(ub, 0.0) - INF_CAP), res.x, lb)
    ubc = np.where(np.isinf(ub) & (res.x >= np.maximum(lb, 0.0) + INF_CAP), res.x, ub)
    assert projection_violation(A, b, lbc, ubc, res.x, scale) <= 1e-11
    # scipy's BVLS, with true and with capped bounds; its own roundoff grows with
    # |x| (up to the 1e6 stand-in, where it can exploit roundoff-thin slivers of Z)
    refs = [closest_residual(A, b, lb, ub, cap=cap) for cap in (False, True)]
    ref, xref = min(((d, x) for d, x in refs if np.isfinite(d)), key=lambda t: t[0])
    slack = 1e-12 * (scale + np.linalg.norm(A, axis=0) @ np.abs(xref))
    assert ours <= ref + TOL * ref + slack, (ours, ref)
    assert ours > 1e-13 * scale
    assert kkt_violation(w, c, lb, ub, A, res.torque_achieved, res.x) <= TOL


@pytest.mark.parametrize("start", [np.nan, np.inf, -np.inf])
def test_warm_start_from_a_multiplier_that_is_not_finite(start):
    """A warm start whose multipliers are not finite (a fresh workspace, a diverged solve)
    starts at 0 instead: before, a NaN lambda returned QP_OPTIMAL after 0 iterations
    with every force NaN. The answer is daqp's."""
    rng = np.random.default_rng(11)
    A = rows_A(rng, 4, 12, "dense")
    lb, ub = random_box(rng, 12, 0.2)
    w, c = rng.uniform(0.5, 2.0, 12), rng.uniform(-0.5, 0.5, 12)
    b = A @ rng.uniform(lb, np.where(np.isinf(ub), lb + 1.0, ub))
    work = np.zeros(qp_work_size(12, 4))
    work[:4] = start
    work[1] = 0.3   # one finite multiplier among them is kept
    x = np.empty(12)
    st_, it = qp_solve_warm(w, c, lb, ub, A, b, x, work)
    ref, flag = daqp_solve(w, c, lb, ub, A, b)
    assert flag == 1 and st_ == QP_OPTIMAL and it > 0
    assert np.all(np.isfinite(work[:4]))
    assert rel_err(x, ref) <= 1e-9


def test_solve_qp_is_qp_solve_exactly():
    """solve_qp runs the kernel's entry point (qp_solve_warm from lambda = 0, so that a run
    compiles one solver): the same forces, status and iterations as qp_solve, bit for bit,
    on feasible and infeasible (fallback) problems."""
    rng = np.random.default_rng(2026)
    n_fallback = 0
    for trial in range(200):
        m, n = int(rng.integers(1, 5)), int(rng.integers(4, 13))
        A = rows_A(rng, m, n, "dense")
        lb, ub = random_box(rng, n, 0.2)
        w, c = rng.uniform(0.5, 2.0, n), rng.uniform(-0.5, 0.5, n)
        b = A @ rng.uniform(lb, np.where(np.isinf(ub), lb + 1.0, ub)) * (1.0 if trial % 3 else 50.0)
        x = np.empty(n)
        st_, it = qp_solve(w, c, lb, ub, A, b, x, np.zeros(qp_work_size(n, m)))
        res = solve_qp(w, c, lb, ub, A, b)
        assert (res.status, res.iterations) == (st_, it)
        assert np.array_equal(res.x, x)
        n_fallback += st_ == QP_INFEASIBLE_FALLBACK
    assert n_fallback >= 10
