"""Ideal actuators (CoordinateActuator, nmsim.skeleton.forces.Actuator) in the force-sharing
QP: static optimization against daqp solving the same QP in activations and controls, the
closed loop's torque balance and infeasibility, the importer against OpenSim's properties,
and the model file's checks."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import nmsim
from nmsim.errors import ModelFileError
from nmsim.skeleton.forces import Actuator

SHARED = Path("/work/shared/opensim")
MOTION = SHARED / "arm26/static_optimization_test/arm26_InverseKinematics.mot"
ARM26_OSIM = SHARED / "models" / "Arm26" / "arm26.osim"
needs_shared = pytest.mark.skipif(not MOTION.is_file(), reason="the shared OpenSim files are not on this machine")

#: Reserves on both of arm26's coordinates: 5 N m per unit control, control within +-100.
RESERVES = [Actuator("reserve_shoulder", "r_shoulder_elev", 5.0, -100.0, 100.0),
            Actuator("reserve_elbow", "r_elbow_flex", 5.0, -100.0, 100.0)]


@pytest.fixture(scope="module")
def weak():
    """arm26 at 5 % of its muscles' strength: infeasible on the IK motion without reserves."""
    m = nmsim.load_model("arm26")
    return m.replace(max_isometric_force=0.05 * np.asarray(m.fo))


def _daqp(daqp, H, A, b, lo, hi):
    n, m = H.shape[0], A.shape[0]
    sense = np.zeros(n + m, dtype=np.int32)
    sense[n:] = 5
    x, _, flag, _ = daqp.solve(np.ascontiguousarray(H), np.zeros(n), np.ascontiguousarray(A),
                               np.concatenate([hi, b]), np.concatenate([lo, b]), sense,
                               primal_tol=1e-13, dual_tol=1e-14, zero_tol=1e-15, pivot_tol=1e-12)
    assert flag == 1
    return x


@needs_shared
def test_static_optimization_with_reserves_matches_daqp(weak):
    """The weak arm is infeasible without reserves; with them every frame is feasible, the
    residual is zero, and activations and actuator forces are daqp's minimum of
    ``sum a^2 + sum u^2`` s.t. ``A diag(act) a + B u = tau``, ``a_min <= a <= 1``,
    ``|u| <= 100`` (OpenSim SO's problem with reserves) at every 6th frame."""
    daqp = pytest.importorskip("daqp")
    bare = nmsim.static_optimization(weak, MOTION, t_start=0.25, t_end=0.75)
    assert (bare.qp_status.values == 1).sum() > 10
    m = weak.replace(actuators=RESERVES)
    ds = nmsim.static_optimization(m, MOTION, t_start=0.25, t_end=0.75)
    assert list(ds.actuator.values) == ["reserve_shoulder", "reserve_elbow"]
    assert np.all(ds.qp_status.values == 0) and int(ds.attrs["n_infeasible"]) == 0
    np.testing.assert_allclose(ds.torque_residual.values, 0.0, atol=1e-8)
    assert np.abs(ds.actuator_force.values).max() > 1.0          # the reserves carry torque
    fo = np.asarray(m.fo)
    B = np.diag([5.0, 5.0])
    for k in range(0, ds.sizes["time"], 6):
        act = ds.force_max.values[k] / fo
        A = np.hstack([ds.moment_arm.values[k] * fo * act, B])
        n = fo.size
        lo = np.concatenate([np.full(n, 0.01), [-100.0, -100.0]])
        hi = np.concatenate([np.ones(n), [100.0, 100.0]])
        x = _daqp(daqp, 2.0 * np.eye(n + 2), A, ds.torque_des.values[k], lo, hi)
        np.testing.assert_allclose(ds.activation.values[k], x[:n], rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(ds.actuator_force.values[k], 5.0 * x[n:], rtol=1e-7, atol=1e-8)


@needs_shared
def test_closed_loop_shares_the_torque_with_the_actuators(weak):
    """Tracking the IK motion with the weak arm: without reserves many ticks are infeasible;
    with them none is, the tracking error is smaller, and at every tick the muscles' desired
    torque R F_des plus the actuators' forces is the outer loop's torque."""
    bare = nmsim.track(weak, MOTION, t_start=0.3, t_end=0.5)
    m = weak.replace(actuators=RESERVES)
    ds = nmsim.track(m, MOTION, t_start=0.3, t_end=0.5)
    assert (bare.qp_status.values == 1).mean() > 0.2
    assert np.all(ds.qp_status.values == 0)
    err = lambda d: float(np.abs(d.q.values - d.q_des.values).max())   # noqa: E731
    assert err(ds) < err(bare)
    R = ds.moment_arm.values                                           # (time, joint, muscle)
    muscles = np.einsum("tjm,tm->tj", R, ds.force_des.values)
    np.testing.assert_allclose(muscles + ds.actuator_force.values, ds.torque_des.values, rtol=1e-8, atol=1e-8)
    assert np.abs(ds.actuator_force.values).max() > 1.0


def test_bounded_actuator_meets_its_bound_and_infeasibility_is_reported():
    """A reserve bounded to |u| <= 0.1 (0.5 N m) is not enough for the weak arm: the
    actuator sits at its bound where the QP falls back, and the fallback is reported."""
    if not MOTION.is_file():
        pytest.skip("the shared OpenSim files are not on this machine")
    m = nmsim.load_model("arm26")
    m = m.replace(max_isometric_force=0.05 * np.asarray(m.fo),
                  actuators=[Actuator("small", "r_elbow_flex", 5.0, -0.1, 0.1)])
    ds = nmsim.static_optimization(m, MOTION, t_start=0.25, t_end=0.75)
    bad = ds.qp_status.values == 1
    assert bad.any()
    assert np.all(np.abs(ds.actuator_force.values) <= 0.5 + 1e-9)
    assert np.isclose(np.abs(ds.actuator_force.values[bad]), 0.5).mean() > 0.5


def test_model_file_round_trip_and_checks():
    """[[actuators]] round-trip through TOML (infinite bounds included); an actuator on an
    unknown coordinate, with optimal_force <= 0, or min >= max is one line."""
    from nmsim.models.loader import model_from_dict, model_from_text, model_to_dict, model_to_toml

    m = nmsim.load_model("arm26").replace(actuators=[Actuator("free", "r_elbow_flex", 2.0)])
    again = model_from_text(model_to_toml(m))
    assert again.actuators == m.actuators and again.actuators[0].max_control == math.inf
    d = model_to_dict(m)
    for bad, words in (({"coordinate": "elbow"}, "no coordinate named 'elbow'"),
                       ({"optimal_force": 0.0}, "optimal_force"),
                       ({"min_control": 1.0, "max_control": 1.0}, "min_control < max_control")):
        with pytest.raises(ModelFileError, match=words):
            model_from_dict({**d, "actuators": [{**d["actuators"][0], **bad}]})
    with pytest.raises(ModelFileError, match="also a muscle's name"):
        model_from_dict({**d, "actuators": [{**d["actuators"][0], "name": "BRA"}]})


def test_importer_reads_coordinate_actuators(tmp_path):
    """arm26 with two CoordinateActuators added in OpenSim: imported with OpenSim's optimal
    force and control bounds (the unbounded default included)."""
    osim = pytest.importorskip("opensim")
    from nmsim.io.osim_import import import_osim

    if not ARM26_OSIM.is_file():
        pytest.skip(f"{ARM26_OSIM} is not on this machine")
    osim.Logger.setLevelString("error")
    model = osim.Model(str(ARM26_OSIM))
    for coord, force, bounds in (("r_shoulder_elev", 3.0, (-2.0, 4.0)), ("r_elbow_flex", 7.5, None)):
        a = osim.CoordinateActuator(coord)
        a.setName(f"{coord}_reserve")
        a.setOptimalForce(force)
        if bounds:
            a.setMinControl(bounds[0])
            a.setMaxControl(bounds[1])
        model.addForce(a)
    path = tmp_path / "arm26_reserves.osim"
    model.printToXML(str(path))
    d = import_osim(path)
    assert d["actuators"] == [
        {"name": "r_shoulder_elev_reserve", "type": "coordinate", "coordinate": "r_shoulder_elev",
         "optimal_force": 3.0, "min_control": -2.0, "max_control": 4.0},
        {"name": "r_elbow_flex_reserve", "type": "coordinate", "coordinate": "r_elbow_flex",
         "optimal_force": 7.5, "min_control": -math.inf, "max_control": math.inf}]
