"""Issue 17, the kernel's defects: each test failed on the code before its fix.

1 model_changes of every kind in a batch; 2 events of unsaved ticks; 3 the
Thelen envelope at fast shortening; 4 warnings for every non-optimal QP
status; 5 the memory estimate; 6 Thelen's Flen; 7 the integrator registry;
8 a failed integrator step; 9 no family fallback, has_root, fv_star; 11 the
validity limits belong to the family.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import nmsim
from nmsim import codes
from nmsim.control.force_sharing import criteria as cr
from nmsim.control.force_sharing.qp import qp_solve, qp_work_size
from nmsim.errors import ModelFileError, OptionValueError
from nmsim.io.dataset import run_warnings
from nmsim.io.limits import estimate_run_bytes, output_bytes
from nmsim.muscle.families import dispatch as fam
from nmsim.muscle.families import rengifo2010, thelen2003
from nmsim.simulation import integrators
from nmsim.simulation.batch import simulate_batch
from nmsim.simulation.data import allocate_outputs, pack_model, recorded_variables
from nmsim.simulation.integrators.base import Integrator
from nmsim.simulation.integrators.split import split_step

PAPER = nmsim.load_model("rengifo2010")


# ---------------------------------------------------------------- 1 model_changes in a batch
@pytest.mark.parametrize("changes, dims", [
    ({"Kt": [30.0, 40.0]}, ("run",)),                                   # muscle parameter
    ({"mass": [[2.0, 1.0], [2.5, 1.2]]}, ("run", "segment")),           # segment field
    ({"inertia": [0.02, 0.03]}, ("run", "segment", "inertia_component")),
    ({"q_rest": [[0.1, 0.2], [0.3, 0.4]]}, ("run", "joint")),           # joint field
    ({"gravity": [[0.0, -9.81, 0.0], [0.0, -1.62, 0.0]]}, ("run", "xyz")),
    ({"path_box": [{"elbow": (0.0, 2.0)}, {"elbow": (0.1, 2.1)}]}, ("run", "joint", "bound")),
    ({"lmt_rest": [0.30, 0.31]}, ("run",)),
])
def test_every_replace_key_works_in_a_batch(changes, dims):
    """Each kind of field Model.replace accepts gives a run coordinate with
    the model's actual value (the old code raised AttributeError on mass and
    inertia, and a dims clash on gravity and path_box, after every run)."""
    (key, values), = changes.items()
    runs = [{"criterion": 27, "model_changes": {key: v}} for v in values]
    ds = simulate_batch(runs, duration=0.01)
    assert ds[key].dims == dims
    for r, v in enumerate(values):
        expect = PAPER.replace(**{key: v})
        if key == "mass":
            assert ds[key].values[r].tolist() == [s.mass for s in expect.segments]
        elif key == "inertia":
            assert np.array_equal(ds[key].values[r], [s.inertia for s in expect.segments])
        elif key == "gravity":
            assert ds[key].values[r].tolist() == list(expect.gravity)
        elif key == "q_rest":
            assert ds[key].values[r].tolist() == list(expect.q_rest)
        elif key == "path_box":
            assert np.array_equal(ds[key].values[r], np.asarray(expect.path_box))
        else:
            assert ds[key].values[r] == pytest.approx(v)
    assert list(ds.run_status.values) == ["completed"] * len(values)


def test_a_batch_refuses_an_unknown_model_change_before_running():
    with pytest.raises(TypeError, match="unexpected field 'bogus'"):
        simulate_batch([{"criterion": 27, "model_changes": {"bogus": 1.0}}], duration=0.01)


# ---------------------------------------------------------------- 2 events of unsaved ticks
@pytest.fixture(scope="module")
def every_tick():
    """The issue's case: criterion 21, tm = 0.3, 0.6 s, every tick kept."""
    return nmsim.simulate(criterion=21, tm=0.3, duration=0.6, save_every=1)


@pytest.mark.parametrize("every", [7, 10])
def test_a_saved_tick_carries_the_events_of_its_block(every_tick, every):
    """Saved tick j*n carries the OR of the flags and the worst QP status of
    ticks (j-1)*n+1 .. j*n of the run that keeps every tick (the dynamics do
    not depend on save_every); the counts are the same at 1, 7 and 10."""
    ds = nmsim.simulate(criterion=21, tm=0.3, duration=0.6, save_every=every)
    f1, q1 = every_tick.step_flags.values, every_tick.qp_status.values
    assert (f1 != 0).any() and len(set(f1.tolist())) > 1   # there are events to lose
    fn, qn = ds.step_flags.values, ds.qp_status.values
    assert fn[0] == f1[0] and qn[0] == q1[0]
    lost = 0
    for j in range(1, fn.size):
        block = slice((j - 1) * every + 1, j * every + 1)
        assert fn[j] == np.bitwise_or.reduce(f1[block]), j
        assert qn[j] == q1[block].max(), j
        lost += f1[j * every] != fn[j]
    assert lost > 0   # blocks whose own saved tick was clean: lost by the old code
    for key in ("qp_fallback_steps", "qp_ticks", "qp_nonoptimal_steps", "run_warnings"):
        assert ds.attrs[key] == every_tick.attrs[key], key


def test_batch_counts_every_tick(every_tick):
    b = simulate_batch([{"criterion": 21, "tm": 0.3}], duration=0.6, save_every=10)
    assert int(b.qp_fallback_steps[0]) == every_tick.attrs["qp_fallback_steps"]
    assert int(b.qp_ticks[0]) == every_tick.attrs["qp_ticks"] == 601


# ---------------------------------------------------------------- 3 the envelope is an interval
ARM26 = nmsim.load_model("arm26")
P26 = pack_model(ARM26)


def test_thelen_envelope_at_fast_shortening_is_clamped_and_flagged():
    p = P26.mus[0]
    v = -1.05 * p[thelen2003.VMAX]
    fmin, fmax, fpas, act = fam.envelope(P26.family[0], 1.0, v, p)
    assert fmin > fmax and fmax < 0          # the reproduction: -0.0069 > -0.0113
    row = np.zeros(cr.N_STATE)
    assert cr.fill_state_row(row, p[fam.FO], fmin, fmax, fpas, act, 0.5, 1.0, v)
    assert 0.0 <= row[cr.FBAR_MIN] <= row[cr.FBAR_MAX]


def test_clamped_envelope_along_a_sweep_of_velocity_gives_a_finite_qp():
    """Along v from -2 vmax to +1 vmax every stored envelope is an interval
    0 <= lb <= ub, flagged exactly where the family's was not one, and the
    QP of criterion (27) on all six muscles is finite (it returned
    QP_BAD_INPUT with NaN on the inverted bounds)."""
    nm, nj = ARM26.n_muscles, ARM26.n_joints
    A = ARM26.moment_arms(np.array([0.0, 1.0])) * P26.mus[:, fam.FO]
    tau = np.array([0.5, 2.0])
    crit = cr.get_criterion(27)
    for frac in np.linspace(-2.0, 1.0, 61):
        state = np.zeros((nm, cr.N_STATE))
        raw_bad = False
        for i in range(nm):
            p = P26.mus[i]
            v = frac * p[thelen2003.VMAX]
            fmin, fmax, fpas, act = fam.envelope(P26.family[i], 1.0, v, p)
            bad = not (0.0 <= fmin <= fmax)
            raw_bad |= bad
            assert cr.fill_state_row(state[i], p[fam.FO], fmin, fmax, fpas, act, 0.5, 1.0, v) == bad
            assert 0.0 <= state[i, cr.FBAR_MIN] <= state[i, cr.FBAR_MAX]
        w, c, lb, ub = crit.qp_terms(state)
        x = np.empty(nm)
        status, _ = qp_solve(w, c, lb, ub, A, tau, x, np.empty(qp_work_size(nm, nj)))
        assert status != codes.QP_BAD_INPUT and np.isfinite(x).all(), frac
        assert (x >= lb - 1e-12).all() and (x <= ub + 1e-12).all()
        if frac < -1.5:
            assert raw_bad


def test_envelope_clamp_keeps_nan_for_the_qp_to_report():
    row = np.zeros(cr.N_STATE)
    assert not cr.fill_state_row(row, 1.0, math.nan, math.nan, 0.0, 0.0, 0.5, 1.0, 0.0)
    assert math.isnan(row[cr.FBAR_MIN]) and math.isnan(row[cr.FBAR_MAX])


# ---------------------------------------------------------------- 4 warnings for every status
def _tally(**by_status):
    t = np.zeros(codes.N_TALLY, dtype=np.int64)
    for s, n in by_status.items():
        t[codes.TALLY_QP + getattr(codes, s)] = n
    return t


def test_run_warnings_name_every_non_optimal_status():
    assert run_warnings(_tally(QP_OPTIMAL=100), codes.QP_OPTIMAL) == []
    w = run_warnings(_tally(QP_OPTIMAL=100, QP_MAX_ITER=1), codes.QP_OPTIMAL)
    assert len(w) == 1 and "iteration cap on 1 of 101" in w[0]
    w = run_warnings(_tally(QP_OPTIMAL=100, QP_BAD_INPUT=2), codes.QP_OPTIMAL)
    assert len(w) == 1 and "2 of 102" in w[0] and "qp_status = 3" in w[0]
    w = run_warnings(_tally(QP_OPTIMAL=100), codes.QP_INFEASIBLE_FALLBACK)
    assert len(w) == 1 and w[0].startswith("initial_qp_status")
    w = run_warnings(_tally(QP_OPTIMAL=100), codes.QP_OPTIMAL, initial_no_root=["m1"])
    assert len(w) == 1 and "no static equilibrium at t = 0 for m1" in w[0]


def test_initial_no_root_reaches_the_result(monkeypatch):
    from nmsim.simulation import initial, runner

    real = initial.initial_state

    def no_root(model, settings, external_loads=None):
        q, a, L, status, _ = real(model, settings, external_loads)
        return q, a, L, status, [2]
    monkeypatch.setattr(runner, "initial_state", no_root)
    ds = nmsim.simulate(criterion=27, duration=0.01)
    assert any("no static equilibrium at t = 0 for m3_elbow_flexor" in w for w in json.loads(ds.attrs["run_warnings"]))


# ---------------------------------------------------------------- 5 one size function
@pytest.mark.parametrize("model", ["arm3", "rengifo2010"])
def test_memory_estimate_is_what_the_kernel_allocates(model):
    m = nmsim.load_model(model)
    keep = recorded_variables([m])
    n_steps, every = 1000, 1
    out = allocate_outputs(1, n_steps // every + 2, m.n_joints, m.n_muscles, keep=keep)
    allocated = sum(a.nbytes for a in out)
    trajectory = estimate_run_bytes(n_steps, m.n_joints, m.n_muscles, keep=keep) - allocated
    assert trajectory == 2 * (8 + 3 * 8 * m.n_joints) * (n_steps + 1)   # the sampled trajectory, 2 copies
    assert output_bytes(1, n_steps + 2, m.n_joints, m.n_muscles, keep) == allocated


def test_memory_estimate_counts_moment_arms_of_a_large_polynomial_model():
    nj, nm = 20, 90
    per_tick = output_bytes(1, 1, nj, nm)
    assert per_tick == 8 * (1 + 6 * nj + 9 * nm + nj * nm) + 1 + 4    # the old estimate left out nj * nm
    assert per_tick > 2.5 * (8 * (6 * nj + 9 * nm) + 13)


# ---------------------------------------------------------------- 6 Flen
@pytest.mark.parametrize("flen", [1.0, 0.9])
def test_thelen_flen_must_exceed_one(flen):
    with pytest.raises(ModelFileError, match=r"Flen: must be > 1"):
        ARM26.replace(Flen=flen)


# ---------------------------------------------------------------- 7-8 the integrator registry
class CountingSplit(Integrator):
    """A Python integrator for the test: the kernel's split step, twice per control step, counted."""

    name = "counting-split"
    description = "split_step from Python (test)"
    compiled = False
    calls = 0

    def advance(self, pk, u, dt, q, qd, a, L, wk):
        type(self).calls += 1
        flags = 0
        for _ in range(2):
            flags |= split_step(pk, u, dt / 2, q, qd, a, L, wk)
        return flags


class Failing(Integrator):
    name = "failing"
    description = "fails at its third step (test)"
    compiled = False

    def __init__(self):
        self.n = 0

    def advance(self, pk, u, dt, q, qd, a, L, wk):
        self.n += 1
        return codes.FLAG_INTEGRATOR_FAILED if self.n == 3 else split_step(pk, u, dt, q, qd, a, L, wk)


class FakeCompiled(Integrator):
    name = "fake-compiled"
    compiled = True


@pytest.fixture
def registry(monkeypatch):
    reg = dict(integrators.INTEGRATORS)
    for cls in (CountingSplit, Failing, FakeCompiled):
        reg[cls.name] = cls
    import nmsim.simulation.settings as settings
    monkeypatch.setattr(integrators, "INTEGRATORS", reg)
    monkeypatch.setattr(settings, "INTEGRATORS", reg)
    CountingSplit.calls = 0
    return reg


def test_a_registered_integrator_is_the_one_that_runs(registry):
    """The Python integrator is called once per control step, and since it
    takes the compiled kernel's step it gives the compiled run bit for bit."""
    ref = nmsim.simulate(criterion=27, duration=0.05, substeps=2)
    ds = nmsim.simulate(criterion=27, duration=0.05, substeps=2, integrator="counting-split")
    assert CountingSplit.calls == 50
    assert np.array_equal(ds.q.values, ref.q.values) and np.array_equal(ds.force.values, ref.force.values)
    fw = nmsim.forward("rengifo2010", excitation=0.2, duration=0.01, q0=[0.3, 0.5], integrator="counting-split")
    fw_ref = nmsim.forward("rengifo2010", excitation=0.2, duration=0.01, q0=[0.3, 0.5], dt=5e-5)
    assert CountingSplit.calls == 50 + 100   # one call per step of 1e-4 s, two split steps of 5e-5 s each
    assert np.array_equal(fw.q.values, fw_ref.q.values) and np.array_equal(fw.force.values, fw_ref.force.values)


def test_a_compiled_integrator_other_than_split_is_refused(registry):
    with pytest.raises(OptionValueError, match="compiled kernel runs only its own step"):
        nmsim.simulate(criterion=27, duration=0.01, integrator="fake-compiled")
    with pytest.raises(OptionValueError, match="compiled kernel runs only its own step"):
        nmsim.forward("rengifo2010", excitation=0.2, duration=0.01, integrator="fake-compiled")


def test_a_failed_integrator_step_stops_the_run_with_its_own_flag(registry):
    ds = nmsim.simulate(criterion=27, duration=0.01, integrator="failing")
    assert ds.attrs["run_status"] == "stopped at t = 0.0030 s: integrator step failed"
    assert ds.step_flags.values[-1] & codes.FLAG_INTEGRATOR_FAILED
    assert not ds.step_flags.values[-1] & (codes.FLAG_FIBER_NEWTON | codes.FLAG_NONFINITE)
    fw = nmsim.forward("rengifo2010", excitation=0.2, duration=0.001, q0=[0.3, 0.5], integrator="failing")
    assert fw.attrs["run_status"] == "stopped at t = 0.0003 s: integrator step failed"


def test_radau_reports_a_failed_solve_as_an_integrator_failure(monkeypatch):
    import scipy.integrate

    pk = pack_model(PAPER)
    from nmsim.simulation.data import make_work

    q, qd, a, L = np.array([0.3, 0.5]), np.zeros(2), np.full(6, 0.1), np.ones(6)
    monkeypatch.setattr(scipy.integrate, "solve_ivp",
                        lambda *a, **k: type("R", (), {"success": False, "y": np.zeros((16, 1))})())
    flags = integrators.RadauReference().advance(pk, np.full(6, 0.1), 1e-3, q, qd, a, L, make_work(pk))
    assert flags == codes.FLAG_INTEGRATOR_FAILED


# ---------------------------------------------------------------- 9 no silent fallbacks
def test_an_unknown_family_code_gets_nan_not_rengifo():
    p = pack_model(PAPER).mus[0]
    assert math.isfinite(fam.output_force(fam.RENGIFO2010, 1.0, 0.1, 0.3, 0.0, p))
    assert math.isnan(fam.output_force(99, 1.0, 0.1, 0.3, 0.0, p))
    assert all(math.isnan(x) for x in fam.envelope(99, 1.0, 0.0, p))
    L, ok = fam.equilibrium_fiber_length(99, 0.1, 0.3, p)
    assert math.isnan(L) and not ok


def test_fv_star_view_is_the_compiled_law_and_never_divides_by_zero():
    from nmsim.muscle.contraction import fv_star

    p = pack_model(PAPER).mus[0]
    fo, lo, ls, Kt = p[rengifo2010.FO], p[rengifo2010.LO], p[rengifo2010.LS], p[rengifo2010.KT]
    with np.errstate(all="raise"):
        val = fv_star(5.0, 0.5, 5.0 * lo + 1.05 * ls, fo, lo, ls, Kt)   # fl(5) is exactly 0
    assert math.isfinite(val)
    for L in (0.7, 1.0, 1.3):
        lmt = L * lo + 1.01 * ls
        assert fv_star(L, 0.3, lmt, fo, lo, ls, Kt) == rengifo2010.fv_star(L, 0.3, lmt, p)


# ---------------------------------------------------------------- 11 limits per family
def test_validity_limits_belong_to_the_family():
    p_r = pack_model(PAPER).mus[0]
    assert fam.valid_ranges(fam.RENGIFO2010, p_r) == (0.25, 1.75, 1.1 * p_r[fam.LS])
    p_t = P26.mus[0]
    lo, hi, rupture = fam.valid_ranges(fam.THELEN2003, p_t)
    assert lo == thelen2003.min_fiber_length(p_t) < 0.25 and hi == math.inf
    assert rupture == pytest.approx(1.1 * p_t[fam.LS])


def test_a_thelen_fiber_below_rengifos_range_is_not_flagged():
    """A Thelen fiber at 0.22 lo is inside its family's range (above its
    minimal length): the old code flagged it with Rengifo's [0.25, 1.75]."""
    from nmsim.simulation.data import make_work
    from nmsim.simulation.kernel import measure

    q = np.array([0.0, 1.0])
    L = np.full(ARM26.n_muscles, 0.22)
    wk = make_work(P26)
    flags = measure(P26, q, np.zeros(2), np.full(ARM26.n_muscles, 0.1), L, wk)
    assert not flags & codes.FLAG_FIBER_RANGE


# ------------------------------------------------ item 11: the fiber solve's curvature factor is the family's
def test_fiber_curvature_factor_is_each_familys():
    """FIBER_CURVATURE_S was derived from Rengifo's (8) and applied to every
    family; benchmarks/fiber_stats.py measured Thelen's ratio up to 337 s
    (arm26 forward). Each family now gives its own, an unknown family none."""
    from nmsim.muscle.families import dispatch as fam
    from nmsim.muscle.families import rengifo2010, thelen2003

    assert fam.fiber_curvature_s(fam.RENGIFO2010) == rengifo2010.FIBER_CURVATURE_S == 10.0
    assert fam.fiber_curvature_s(fam.THELEN2003) == thelen2003.FIBER_CURVATURE_S >= 2 * 337.0   # measured 337 s
    assert math.isnan(fam.fiber_curvature_s(99))


def test_thelen_fiber_solve_lands_on_brentqs_root():
    """States of an arm26 forward run (Thelen muscles, excitations swept over
    [0.05, 0.95]: the force-velocity inverse and its linear extrapolations):
    from guesses 1e-9 off the root, as the kernel's predictor gives, the fiber
    solve ends at scipy's brentq root of g(L) = L - L0 - h v(L) to 1e-13 relative."""
    from scipy.optimize import brentq

    from nmsim.muscle.families import dispatch as fam
    from nmsim.simulation.data import pack_model
    from nmsim.simulation.integrators import fiber_backward_euler

    model = nmsim.load_model("arm26")
    pk = pack_model(model)
    ds = nmsim.forward(model, duration=0.3, q0=[0.0, 1.0], save_rate=100.0,
                       excitation=lambda t: 0.5 + 0.45 * np.sin(2 * np.pi * 2.0 * t + np.arange(6)))
    h = 1e-4
    done = 0
    worst = 0.0
    for j in range(1, ds.sizes["time"]):
        for i in range(model.n_muscles):
            p = pk.mus[i]
            L0 = float(ds.fiber_length_norm.values[j, i])
            a = float(ds.activation.values[j, i])
            lmt = float(ds.lmt.values[j, i])

            def g(L):
                return L - L0 - h * fam.fiber_velocity(fam.THELEN2003, L, a, lmt, 0.0, p)[0]
            v_lo, v_hi = fam.velocity_bounds(fam.THELEN2003, a, p)
            lo, hi = L0 + h * v_lo, L0 + h * v_hi
            if not g(lo) < 0.0 < g(hi):
                continue
            ref = brentq(g, lo, hi, xtol=1e-16, rtol=8.9e-16, maxiter=500)
            for offset in (-1e-9, 1e-9):
                L, capped = fiber_backward_euler(fam.THELEN2003, L0, a, lmt, h, p,
                                                 (ref * (1.0 + offset) - L0) / h)
                assert not capped
                worst = max(worst, abs(L - ref) / abs(ref))
                done += 1
    assert done > 300
    assert worst <= 1e-13, worst
