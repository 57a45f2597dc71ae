"""``simulate(start="trajectory")``: a measured motion rarely starts at rest.

arm26's IK motion starts with the elbow at 0.16 rad/s; starting at rest makes a
transient that the moving start removes (issue 10, tracking measured motion).
"""

from __future__ import annotations

import numpy as np
import pytest

import nmsim

from nmsim.analysis.track import ARM26_IK as MOT   # shipped with nmsim (package data)
KW = dict(criterion="activation-squared", trajectory=MOT, duration=0.1, kf=300.0, kp=1600.0, kd=80.0)


@pytest.fixture(scope="module")
def runs():
    return {s: nmsim.simulate("arm26", start=s, **KW) for s in ("rest", "trajectory")}


def test_moving_start_has_the_desired_velocity(runs):
    rest, moving = runs["rest"], runs["trajectory"]
    assert np.all(rest.qdot.values[0] == 0.0)
    np.testing.assert_array_equal(moving.qdot.values[0], moving.qdot_des.values[0])
    assert abs(moving.qdot_des.values[0, 1]) > 0.1          # the elbow moves at t = 0
    assert "qdot = qdot_des(0)" in moving.attrs["settings"]


def test_moving_start_removes_the_start_transient(runs):
    """Over the first 0.1 s the elbow error of the moving start is at most half the rest start's."""
    err = {s: float(np.max(np.abs(ds.q_des.values[:, 1] - ds.q.values[:, 1]))) for s, ds in runs.items()}
    assert err["trajectory"] <= 0.5 * err["rest"], err


def test_start_is_validated():
    with pytest.raises(ValueError, match="start"):
        nmsim.simulate("rengifo2010", criterion=27, duration=0.01, start="moving")


def test_rest_start_is_the_default_and_unchanged():
    """On a motion that moves at t = 0 (elbow at 0.5 rad/s), where the two
    starts differ (issue 17: the paper's motion starts at rest, so the old
    test compared the default with itself whatever the default was): the
    default starts at rest, is the same run as start="rest", and differs
    from start="trajectory"."""
    t = np.linspace(0.0, 0.2, 41)
    motion = nmsim.SampledTrajectory(t, np.stack([0.0 * t, 0.3 + 0.5 * t], -1))
    kw = dict(criterion=27, trajectory=motion, duration=0.05)
    default = nmsim.simulate("rengifo2010", **kw)
    rest = nmsim.simulate("rengifo2010", start="rest", **kw)
    moving = nmsim.simulate("rengifo2010", start="trajectory", **kw)
    np.testing.assert_array_equal(default.qdot.values[0], [0.0, 0.0])
    assert moving.qdot.values[0, 1] == pytest.approx(0.5, rel=1e-6)
    for name in ("q", "qdot", "activation", "force"):
        np.testing.assert_array_equal(default[name].values, rest[name].values)
    assert not np.array_equal(default.q.values, moving.q.values)


def test_closed_loop_says_when_it_leaves_the_path_box():
    """A desired elbow swing past arm26's path box (2.45 rad): the ticks out of
    the box carry path_extrapolated, and run_warnings says so; inside, nothing."""
    import json

    from nmsim.simulation import status as st

    t = np.linspace(0.0, 0.3, 31)
    q = np.column_stack([np.zeros_like(t), 2.2 + 0.4 * (1 - np.cos(np.pi * t / 0.3)) / 2])   # 2.2 -> 2.6 rad
    ds = nmsim.simulate("arm26", criterion="activation-squared", trajectory=nmsim.SampledTrajectory(t, q),
                        duration=0.3, kf=300.0, kp=1600.0, kd=80.0)
    out = ds.q.values[:, 1] > nmsim.load_model("arm26").path_box[1, 1]
    flagged = (ds.step_flags.values & st.FLAG_PATH_EXTRAPOLATED) != 0
    assert out.any() and (~out).any()
    np.testing.assert_array_equal(flagged, out)
    assert any(w.startswith("path_extrapolated") for w in json.loads(ds.attrs["run_warnings"]))
