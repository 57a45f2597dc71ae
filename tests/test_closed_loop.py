"""The closed loop: integrator convergence against solve_ivp(Radau), the
reproduced numbers of the paper's Section 5 (pinned), and the same numbers as
nmsim 0.1 before the general-models redesign (tests/data, 1e-6 relative)."""

import json
from pathlib import Path

import numpy as np
import pytest

import nmsim
from nmsim.analysis.summary import summarize, window_overlap
from nmsim.simulation import status as st
from nmsim.simulation.settings import SUBSTEPS_DEFAULT

PINS = json.loads((Path(__file__).parent / "data" / "rengifo2010_v01_pins.json").read_text())


@pytest.fixture(scope="module")
def model():
    return nmsim.load_model("rengifo2010")


def _rel(a, b):
    scale = np.maximum(np.abs(b), 1.0)
    return float(np.max(np.abs(a - b) / scale))


def test_fast_motion_exercises_limits(model):
    """The fast case above is not trivial: forces leave the envelope and
    activations saturate, so the comparison covers the clipped branches."""
    ds = nmsim.simulate(model, criterion=21, tm=0.6, duration=0.6)
    assert (ds.force_des > ds.force_max).any()
    assert (ds.activation >= 0.99).any()


def test_decimation_keeps_every_nth_tick(model):
    full = nmsim.simulate(model, criterion=27, duration=0.1)
    dec = nmsim.simulate(model, criterion=27, duration=0.1, save_every=10)
    np.testing.assert_array_equal(dec.time.values, full.time.values[::10])
    np.testing.assert_array_equal(dec.q.values, full.q.values[::10])


def test_initial_state_is_static_equilibrium(model):
    for crit in (20, 21, 25, 27):
        ds = nmsim.simulate(model, criterion=crit, duration=0.01)
        first = ds.isel(time=0)
        # at a = a_min (criterion (20) leaves muscles at the envelope floor) one ulp of
        # lbar moves vbar by ~1e-8 1/s, so 1e-6 1/s is the meaningful floor here
        np.testing.assert_allclose(first.fiber_velocity_norm.values, 0.0, atol=1e-6)
        np.testing.assert_allclose(first.torque.values, first.torque_des.values, atol=1e-6)
        assert np.all(first.qdot.values == 0.0)


def test_lie_split_converges_to_stiff_radau_reference(model):
    """Against solve_ivp(Radau, rtol 1e-10) between the same compiled control
    ticks: the error of the default integrator is small and first order
    (halves when the step halves)."""
    common = dict(criterion=27, tm=0.6, duration=0.05)
    radau = nmsim.simulate(model, integrator="radau", **common)
    errs = []
    for sub in (10, 20):
        ds = nmsim.simulate(model, substeps=sub, **common)
        errs.append(float(np.max(np.abs(ds.q.values - radau.q.values))))
    assert errs[0] < 1e-5           # rad
    assert 1.6 < errs[0] / errs[1] < 2.5


@pytest.mark.parametrize("crit", ["21", "27"])
def test_same_results_as_before_the_redesign(model, crit):
    """nmsim 0.1's (21)/(27) paper runs (tests/data, made by the pre-redesign
    code): peaks and the traces every 0.1 s agree to 1e-6 relative."""
    pin = PINS["runs"][crit]
    ds = nmsim.simulate(model, criterion=int(crit), duration=5.0)
    s = summarize(ds)
    assert s["peak_elbow_error_deg"] == pytest.approx(pin["peak_elbow_error_deg"], rel=1e-6)
    np.testing.assert_allclose(np.abs(ds.q_des - ds.q).max("time").values, pin["peak_error_rad"], rtol=1e-6)
    sel = slice(None, None, 100)
    np.testing.assert_array_equal(ds.time.values[sel], pin["time"])
    for name in ("q", "force", "activation", "force_des"):
        assert _rel(ds[name].values[sel], np.array(pin[name])) < 1e-6, name
    for m, w in pin["windows"].items():
        for kind in ("above_max", "below_min"):
            got = s["envelope_windows"][m][kind]
            assert len(got) == len(w[kind]), (m, kind)
            for (a0, a1), (b0, b1) in zip(got, w[kind]):
                assert abs(a0 - b0) <= 1e-3 and abs(a1 - b1) <= 1e-3


def test_criterion_20_converges_in_the_step(model):
    """With the fiber solve fixed (no capped Newton), (20)'s peak elbow error
    is the same at 2, 5 and 20 substeps (it moved by +-20 % before)."""
    peaks = []
    for sub in (2, 5, 20):
        ds = nmsim.simulate(model, criterion=20, duration=5.0, substeps=sub)
        assert not ((ds.step_flags.values & st.FLAG_FIBER_NEWTON) != 0).any()
        peaks.append(summarize(ds)["peak_elbow_error_deg"])
    assert max(peaks) - min(peaks) < 0.01 * min(peaks), peaks


@pytest.fixture(scope="module")
def paper_runs(model):
    # the built-in step (SUBSTEPS_DEFAULT substeps per control step) and half of it
    return {sub: {c: nmsim.simulate(model, criterion=c, duration=5.0, substeps=sub) for c in (21, 27)}
            for sub in (SUBSTEPS_DEFAULT, 2 * SUBSTEPS_DEFAULT)}


def test_halving_the_step_changes_little(paper_runs):
    for crit in (21, 27):
        a = summarize(paper_runs[SUBSTEPS_DEFAULT][crit])["peak_elbow_error_deg"]
        b = summarize(paper_runs[2 * SUBSTEPS_DEFAULT][crit])["peak_elbow_error_deg"]
        assert abs(a - b) / b < 0.01, (crit, a, b)
    w10 = summarize(paper_runs[SUBSTEPS_DEFAULT][21])["envelope_windows"]["m3_elbow_flexor"]["above_max"]
    w20 = summarize(paper_runs[2 * SUBSTEPS_DEFAULT][21])["envelope_windows"]["m3_elbow_flexor"]["above_max"]
    assert len(w10) == len(w20) == 1
    assert abs(w10[0][0] - w20[0][0]) < 0.005 and abs(w10[0][1] - w20[0][1]) < 0.005


def test_reproduced_numbers_are_pinned(paper_runs):
    """Regression pins of docs/reproduction.md (built-in model and settings).
    The paper's claims these support or refute are discussed there."""
    s21 = summarize(paper_runs[SUBSTEPS_DEFAULT][21])
    s27 = summarize(paper_runs[SUBSTEPS_DEFAULT][27])
    # (21): m3 alone exceeds its maximal force, in one window matching [1.3, 2.1] s
    over = {m: w["above_max"] for m, w in s21["envelope_windows"].items() if w["above_max"]}
    assert list(over) == ["m3_elbow_flexor"]
    (start, end), = over["m3_elbow_flexor"]
    assert start == pytest.approx(1.304, abs=0.01) and end == pytest.approx(2.036, abs=0.01)
    ov, un = window_overlap(over["m3_elbow_flexor"], (1.3, 2.1))
    assert ov / un >= 0.5
    ds = paper_runs[SUBSTEPS_DEFAULT][21]
    inside = (ds.time >= start) & (ds.time <= end)
    assert float(ds.activation.sel(muscle="m3_elbow_flexor").where(inside).max()) >= 0.99
    assert s21["peak_elbow_error_deg"] == pytest.approx(6.80, abs=0.05)
    assert 3.0 <= s21["peak_elbow_error_deg"] <= 10.0
    # (27): inside the envelope, never saturated after 0.2 s ...
    assert all(not w["above_max"] and not w["below_min"] for w in s27["envelope_windows"].values())
    assert s27["saturated_time_after_0.2s_s"] == 0.0
    assert s27["qp_fallback_steps"] == 0
    # ... but its peak elbow error is NOT a third of (21)'s (docs/reproduction.md, "what fails")
    assert s27["peak_elbow_error_deg"] == pytest.approx(8.06, abs=0.05)


@pytest.mark.parametrize("crit", [21, 27, "activation-squared"])
def test_arm3_reaches(crit):
    """arm3 (3 joints, 8 muscles, polynomial paths) on its built-in reach, with
    the force loop at kf = 40 1/s (at the paper's kf = 10 the light hand is not
    controllable by (21)/(27): docs/models.md): every criterion completes
    without a fallback, tracks within 30 deg, and its envelope windows are
    reported per muscle."""
    ds = nmsim.simulate("arm3", criterion=crit, duration=5.0, kf=40.0, save_every=10)
    assert ds.attrs["run_status"] == "completed"
    assert ds.attrs["qp_fallback_steps"] == 0
    assert ds.moment_arm.dims == ("time", "joint", "muscle")
    assert float(np.abs(ds.q_des - ds.q).max()) < np.radians(30.0)
    s = summarize(ds)
    assert set(s["envelope_windows"]) == set(ds.muscle.values.tolist())
