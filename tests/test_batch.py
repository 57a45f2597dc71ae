"""simulate_batch: parallel runs equal the single runs, coordinates, validation."""

import math

import numpy as np
import pytest

import nmsim
from nmsim.simulation.batch import simulate_batch

DUR = 0.2
RUNS = [
    {"criterion": 21},
    {"criterion": 21, "alpha": 0.2, "tm": 2.0},
    {"criterion": 27, "kp": [300.0, 500.0], "kd": 30.0, "inner_loop": "paper"},
    {"criterion": 25, "model_changes": {"Kt": 30.0}},
]


def _single(run, save_every):
    kw = {k: v for k, v in run.items() if k != "model_changes"}
    model = nmsim.load_model("rengifo2010")
    if "model_changes" in run:
        model = model.replace(**run["model_changes"])
    return nmsim.simulate(model, duration=DUR, save_every=save_every, **kw)


@pytest.fixture(scope="module")
def batch():
    return simulate_batch(RUNS, duration=DUR, save_every=10)


def test_batch_equals_single_runs(batch):
    assert batch.sizes["run"] == len(RUNS)
    for i, run in enumerate(RUNS):
        single = _single(run, 10)
        np.testing.assert_array_equal(batch.time.values, single.time.values)
        for name in single.data_vars:
            b = batch[name].isel(run=i) if "run" in batch[name].dims else batch[name]
            np.testing.assert_array_equal(b.values, single[name].values, err_msg=f"run {i} {name}")
        assert str(batch.run_status.values[i]) == single.attrs["run_status"]
        assert int(batch.initial_qp_status.values[i]) == single.attrs["initial_qp_status"]


def test_save_every_one_and_workers_one():
    runs = RUNS[:2]
    ds = simulate_batch(runs, duration=0.05, save_every=1, workers=1)
    for i, run in enumerate(runs):
        single = nmsim.simulate(duration=0.05, **run)
        for name in ("q", "force", "activation", "qp_status"):
            np.testing.assert_array_equal(ds[name].isel(run=i).values, single[name].values)


def test_coordinates(batch):
    assert batch.criterion.values.tolist() == ["21", "21", "27", "25"]
    a = batch.alpha.values
    assert a[0] == pytest.approx(1 / 3) and a[1] == 0.2 and math.isnan(a[2]) and math.isnan(a[3])
    assert batch.tm.values.tolist() == [3.0, 2.0, 3.0, 3.0]
    assert batch.kp_shoulder.values[2] == 300.0 and batch.kp_elbow.values[2] == 500.0
    assert batch.kd_shoulder.values[2] == 30.0 and batch.kd_elbow.values[2] == 30.0
    assert str(batch.inner_loop.values[2]) == "paper"
    assert batch.Kt.values.tolist() == [37.5, 37.5, 37.5, 30.0]
    assert all(str(s) == "completed" for s in batch.run_status.values)
    assert np.all(np.isnan(batch.stop_time.values))
    # qp_status_value: the QP statuses counted over every tick (qp_status_counts, issue 17 #2)
    assert dict(batch.sizes) == {"run": 4, "time": 21, "joint": 2, "muscle": 6, "qp_status_value": 4}
    assert batch.qp_status_counts.sum("qp_status_value").values.tolist() == batch.qp_ticks.values.tolist()


def test_stopped_run_is_nan_padded():
    # A very compliant tendon (Kt = 3) is past rupture at the start: the run stops at t = 0.
    runs = [{"criterion": 21, "model_changes": {"Kt": 3.0}}, {"criterion": 21}]
    ds = simulate_batch(runs, duration=0.2, save_every=10)
    single = _single(runs[0], 10)
    status = [str(s) for s in ds.run_status.values]
    assert status == [single.attrs["run_status"], "completed"]
    assert status[0].startswith("stopped at t = 0.0000 s") and "rupture" in status[0]
    assert ds.stop_time.values[0] == 0.0 and math.isnan(ds.stop_time.values[1])
    n = single.sizes["time"]  # the stop tick, on the saved grid
    for name in single.data_vars:
        if "time" not in single[name].dims:
            continue
        b = ds[name].isel(run=0).values
        np.testing.assert_array_equal(b[:n], single[name].values, err_msg=name)
        if b.dtype.kind == "f":
            assert np.all(np.isnan(b[n:])), name
        else:
            assert np.all(b[n:] == -1), name
    assert not np.any(np.isnan(ds.q.isel(run=1).values))


@pytest.mark.parametrize("runs, common, exc, word", [
    ([{"criterion": 21, "gain": 3}], {}, TypeError, "'gain'"),
    ([{"criterion": 21, "duration": 1.0}], {}, TypeError, "'duration'"),
    ([{"criterion": 21}], {"bogus": 1}, TypeError, "'bogus'"),
    ([{"criterion": 99}], {}, ValueError, "runs[0]"),
    ([{"criterion": 27, "alpha": 0.2}], {}, ValueError, "alpha"),
    ([{"criterion": 21}, {"criterion": 21, "model_changes": {"Kx": 1.0}}], {}, TypeError, "Kx"),
    ([{"alpha": 0.2}], {}, TypeError, "criterion"),
    ([], {}, ValueError, "empty"),
    ("criterion", {}, TypeError, "list"),
    ([3], {}, TypeError, "dict"),
])
def test_bad_runs_rejected_up_front(runs, common, exc, word):
    with pytest.raises(exc) as info:
        simulate_batch(runs, duration=DUR, **common)
    assert word in str(info.value)


def test_common_options_apply_and_run_wins():
    ds = simulate_batch([{"tm": 2.0}, {}], criterion=27, tm=2.5, duration=0.02, save_every=5)
    assert ds.tm.values.tolist() == [2.0, 2.5]
    assert ds.criterion.values.tolist() == ["27", "27"]
    assert ds.sizes["time"] == 5


def test_variables_keeps_only_those_and_the_same_values(batch):
    """``variables`` records only the named per-tick variables (a sweep's
    summaries read 8 of 17): the kept ones equal the full batch's bit for bit,
    stops are still padded, and the status variables are always there."""
    runs = RUNS + [{"criterion": 21, "model_changes": {"Kt": 3.0}}]   # the last one stops at t = 0
    full = simulate_batch(runs, duration=DUR, save_every=10)
    sub = simulate_batch(runs, duration=DUR, save_every=10, variables=["q", "force_max"])
    per_tick = {n for n in sub.data_vars if "time" in sub[n].dims}
    assert per_tick == {"q", "force_max", "qp_status", "step_flags"}
    assert "moment_arm" not in sub
    for name in ("q", "force_max", "qp_status", "step_flags"):
        np.testing.assert_array_equal(sub[name].values, full[name].values, err_msg=name)
    assert np.all(np.isnan(sub.q.isel(run=-1).values[1:]))
    np.testing.assert_array_equal(sub.run_status.values, full.run_status.values)


def test_variables_on_posture_dependent_paths():
    """arm26 (polynomial paths): R is recorded per tick only when asked for.
    (arm26 has no default motion: tm asks for the paper's (16).)"""
    run = [{"criterion": 27, "tm": 3.0}]
    full = simulate_batch(run, model="arm26", duration=0.02)
    sub = simulate_batch(run, model="arm26", duration=0.02, variables=["moment_arm", "q"])
    assert full.moment_arm.dims == ("run", "time", "joint", "muscle")
    np.testing.assert_array_equal(sub.moment_arm.values, full.moment_arm.values)
    assert "moment_arm" not in simulate_batch(run, model="arm26", duration=0.02, variables=["q"])


@pytest.mark.parametrize("variables, exc, word", [
    (["q", "bogus"], ValueError, "'bogus'"),
    (["time"], ValueError, "'time'"),
    ("q", TypeError, "list"),
])
def test_bad_variables_rejected(variables, exc, word):
    with pytest.raises(exc) as info:
        simulate_batch([{"criterion": 21}], duration=0.01, variables=variables)
    assert word in str(info.value)
