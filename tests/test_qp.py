"""Tests of the exact force-sharing QP (nmsim.control.force_sharing.qp).

References: daqp (primary, run with tight tolerances), quadprog (secondary,
interior instances), scipy lsq_linear/BVLS (closest achievable torque) and an
independent KKT check (an LP finds the best multipliers, then the violation is
recomputed exactly in NumPy).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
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


def closest_residual(A, b, lb, ub):
    """min |A x - b| over the box (BVLS), N m."""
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
    """Best of two independent upper bounds of dist(b, Z): BVLS and the corner hull."""
    d1, _ = closest_residual(A, b, lb, ub)
    return min(d1 if np.isfinite(d1) else np.inf, corner_hull_distance(A, b, lb, ub))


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
        d = rng.normal(size=2)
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
    res = solve_qp(np.ones(3), np.zeros(3), np.zeros(3), np.ones(3), np.eye(3), [2.0, 0.5, 0.5])
    assert res.status == QP_MAX_ITER  # m > 2: no infeasibility machinery, but flagged
    assert np.all(res.x >= 0) and np.all(res.x <= 1)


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
