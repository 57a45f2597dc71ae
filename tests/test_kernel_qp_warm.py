"""The closed loop's QP starts each tick from the last tick's multipliers
(``qp_solve_warm``): its answer is daqp's at every tick of a tracking run.

The loop is driven here from Python with the kernel's own compiled pieces (the tick
``loop_tick`` and the split step), on the arguments the kernel was called with; the
forces it asks for equal the kernel's recorded ones, so the QPs checked are the run's."""

from __future__ import annotations

import numpy as np
import pytest

import nmsim
import nmsim.simulation.kernel as kernel
from nmsim.analysis.track import ARM26_IK
from nmsim.control.force_sharing import criteria as cr
from nmsim.muscle.families import dispatch as fam
from nmsim.simulation import data as dt
from nmsim.simulation import status as st
from nmsim.simulation.integrators.split import split_step

daqp = pytest.importorskip("daqp")

BIG = 1e30   # daqp's stand-in for an infinite bound


def _daqp(w, c, lb, ub, A, b):
    m, n = A.shape
    bu = np.concatenate([np.where(np.isinf(ub), BIG, ub), b])
    bl = np.concatenate([np.where(np.isinf(lb), -BIG, lb), b])
    sense = np.zeros(n + m, dtype=np.int32)
    sense[n:] = 5   # equality rows
    x, _, flag, _ = daqp.solve(np.diag(2.0 * w), -2.0 * w * c, np.ascontiguousarray(A), bu, bl, sense,
                               primal_tol=1e-13, dual_tol=1e-14, zero_tol=1e-15, pivot_tol=1e-12)
    return np.asarray(x), flag


def _captured_run(monkeypatch, **kw):
    got = {}
    original = kernel.closed_loop_kernel

    def spy(*args):
        got["args"] = args
        return original(*args)

    monkeypatch.setattr(kernel, "closed_loop_kernel", spy)
    ds = nmsim.track("arm26", ARM26_IK, **kw)
    monkeypatch.setattr(kernel, "closed_loop_kernel", original)
    return ds, got["args"]


@pytest.mark.parametrize("criterion", ["activation-squared", 27])
def test_every_tick_of_a_track_run_is_daqp_optimum(monkeypatch, criterion):
    ds, (pk, ps, crits, _r, qdes, qddes, qdddes, q0, a0, L0, out, tally) = _captured_run(
        monkeypatch, criterion=criterion, t_end=0.3)
    assert ds.attrs["run_status"] == "completed"
    wk = dt.make_work(pk)
    q, a, L = q0.copy(), a0.copy(), L0.copy()
    qd = qddes[0].copy()
    for i in range(L.shape[0]):
        wk.state[i, cr.FO] = pk.mus[i, fam.FO]
    nsub = int(ps.scalars[dt.SUBSTEPS])
    h = ps.scalars[dt.DT_CONTROL] / nsub
    n_saved, carry = np.int64(0), np.int64(0)
    pending = np.array([0, st.QP_NOT_RUN], dtype=np.int64)
    mine = np.zeros_like(tally)
    worst, fdes = 0.0, []
    for k in range(qdes.shape[0]):
        n_saved, _, stop = kernel.loop_tick(pk, ps, crits, 0, np.int64(k), q, qd, a, L, qdes, qddes, qdddes, out,
                                            n_saved, carry, pending, mine, wk, k > 0)
        assert not stop
        n = wk.w.shape[0]
        ref, flag = _daqp(wk.w, wk.c, wk.lb, wk.ub, wk.A[:, :n], wk.tau)
        assert flag == 1, k
        worst = max(worst, float(np.max(np.abs(wk.x - ref) / np.maximum(1.0, np.abs(ref)))))
        fdes.append(wk.fdes.copy())
        if k == qdes.shape[0] - 1:
            break
        carry = np.int64(0)
        for _ in range(nsub):
            carry |= split_step(pk, wk.u, h, q, qd, a, L, wk)
    assert worst <= 1e-8
    np.testing.assert_allclose(np.array(fdes), ds.force_des.values, rtol=1e-12, atol=1e-9)
