"""Models without muscles: OpenSim's double pendulums (two revolute joints, each driven by a
CoordinateActuator, no muscles) import, round-trip through the model file, and run in
every tool; against OpenSim 4.6 run live (its Manager, its inverse dynamics). And an
actuator on a locked coordinate (RajagopalLaiUhlrich2023's wrists) is dropped, recorded
and warned about."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

osim = pytest.importorskip("opensim")

import nmsim  # noqa: E402
from nmsim.io.osim_import import import_osim  # noqa: E402
from nmsim.models.loader import model_from_dict, model_from_text, model_to_toml  # noqa: E402

MODELS = Path("/work/shared/opensim/models")
PENDULUMS = ["DoublePendulum/double_pendulum.osim", "Pendulum/double_pendulum.osim"]


@pytest.fixture(scope="module", params=PENDULUMS)
def pendulum(request):
    path = MODELS / request.param
    if not path.is_file():
        pytest.skip(f"{path} is not on this machine")
    return path, model_from_dict(import_osim(path))


def _motion(m, path, T=1.0, n=201):
    """Sinusoids about the default pose (0.4 and 0.3 rad, 1 Hz) in a CSV motion file."""
    t = np.linspace(0.0, T, n)
    q = np.stack([m.q_rest[0] + 0.4 * np.sin(2 * np.pi * t), m.q_rest[1] + 0.3 * np.sin(2 * np.pi * t + 0.5)], -1)
    lines = ["time," + ",".join(m.coordinate_names)]
    lines += [f"{float(ti)!r}," + ",".join(repr(float(v)) for v in row) for ti, row in zip(t, q)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_imports_with_its_actuators_and_round_trips(pendulum):
    """Two coordinates, two coordinate actuators, no muscles; the model file says
    ``muscles = []`` and reads back to the same model; no plausibility warning asks for
    actuators (each coordinate has one)."""
    path, m = pendulum
    assert m.n_muscles == 0 and list(m.coordinate_names) == ["q1", "q2"]
    assert [a.coordinate for a in m.actuators] == list(m.coordinate_names)
    text = model_to_toml(m)
    assert "muscles = []" in text
    back = model_from_text(text)
    assert back.n_muscles == 0 and back.actuator_names == m.actuator_names
    q = np.array([0.3, -0.7])
    np.testing.assert_array_equal(back.mass_matrix(q), m.mass_matrix(q))
    assert not any("no muscle crosses" in w for w in m.warnings), m.warnings


def test_a_passive_model_runs_forward_and_the_controllers_refuse_it(tmp_path):
    """Without its actuators the pendulum is passive: the model file loads, a forward run
    swings it, and the closed loop and static optimization refuse it in one line."""
    from nmsim.errors import OptionValueError

    d = import_osim(MODELS / PENDULUMS[0])
    d["actuators"] = []
    m = model_from_dict(d)
    ds = nmsim.forward(m, excitation=0.0, duration=0.1, q0=np.array(m.q_rest) + 0.5)
    assert str(ds.attrs["run_status"]) == "completed"
    motion = _motion(m, tmp_path / "swing.csv")
    with pytest.raises(OptionValueError, match="neither muscles nor actuators"):
        nmsim.track(m, motion, t_end=0.5)
    with pytest.raises(OptionValueError, match="neither muscles nor actuators"):
        nmsim.static_optimization(m, motion)


def test_forward_swing_matches_opensims_manager(pendulum):
    """Released at rest 0.6 and -0.4 rad from the default pose, controls zero: after 0.5 s
    each coordinate is within 0.01 rad of OpenSim's Manager (accuracy 1e-8), and the
    pendulum has swung (some coordinate moved more than 0.2 rad, so the check can fail)."""
    from oracles.opensim_forward import opensim_forward

    path, m = pendulum
    q0 = np.array(m.q_rest) + np.array([0.6, -0.4])
    ds = nmsim.forward(m, excitation=0.0, duration=0.5, q0=q0)
    assert str(ds.attrs["run_status"]) == "completed"
    ref, _, _ = opensim_forward(path, 0.0, 0.5, q0=dict(zip(m.coordinate_names, q0)))
    q = ds.q.isel(time=-1).values
    err = [abs(float(q[k]) - ref[n]) for k, n in enumerate(m.coordinate_names)]
    assert max(err) <= 0.01, err
    assert max(abs(float(q[k]) - q0[k]) for k in range(2)) > 0.2


def test_static_optimization_actuators_give_opensims_inverse_dynamics(pendulum, tmp_path):
    """With no muscles, static optimization's actuator torques (control x optimal force)
    are the motion's inverse dynamics: against OpenSim's InverseDynamicsSolver at the
    motion's own analytic q, qdot, qddot, within 1 % of the peak torque (the difference is
    SO's spline derivatives of the sampled motion); nothing infeasible, no reserve warning."""
    from test_model_library import OpenSimDynamics

    path, m = pendulum
    motion = _motion(m, tmp_path / "swing.csv")
    ds = nmsim.static_optimization(m, motion, cutoff_hz=None, t_start=0.1, t_end=0.9)
    assert ds.attrs["n_infeasible"] == 0
    assert not any("carries more than" in w for w in json.loads(ds.attrs["run_warnings"]))
    od = OpenSimDynamics(path)
    w = 2 * np.pi
    tau_nm = np.zeros((ds.sizes["time"], 2))
    tau_os = np.zeros_like(tau_nm)
    amp, phase = np.array([0.4, 0.3]), np.array([0.0, 0.5])
    for i, t in enumerate(ds.time.values):
        q = np.array(m.q_rest) + amp * np.sin(w * t + phase)
        qd = amp * w * np.cos(w * t + phase)
        qdd = -amp * w * w * np.sin(w * t + phase)
        names = list(m.coordinate_names)
        _, tau = od.at(dict(zip(names, q)), dict(zip(names, qd)), dict(zip(names, qdd)))
        tau_os[i] = [tau[od.names.index(n)] for n in names]
        for k, a in enumerate(m.actuators):
            tau_nm[i, names.index(a.coordinate)] += float(ds.actuator_force.values[i, k])
    scale = np.abs(tau_os).max()
    assert scale > 1.0
    assert np.abs(tau_nm - tau_os).max() <= 0.01 * scale, np.abs(tau_nm - tau_os).max() / scale


def test_track_follows_the_motion_on_its_actuators(pendulum, tmp_path):
    """``nmsim.track`` on the swing: it completes, tracks to 1 mrad RMS, and reports no
    actuator as a reserve carrying a coordinate (they are the model's only drivers)."""
    path, m = pendulum
    motion = _motion(m, tmp_path / "swing.csv")
    ds = nmsim.track(m, motion, t_start=0.1, t_end=0.9)
    assert str(ds.attrs["run_status"]) == "completed"
    e = (ds.q - ds.q_des).values
    assert np.sqrt(np.mean(e ** 2)) < 1e-3
    assert not any("carries more than" in w for w in json.loads(ds.attrs["run_warnings"]))
    assert ds.sizes["muscle"] == 0 and ds.sizes["actuator"] == 2


def test_cli_imports_and_simulates_a_pendulum(tmp_path):
    """``nmsim model import-osim`` then ``nmsim simulate`` on the motion and ``nmsim forward``
    without --excitation (nothing to excite) all exit 0 on the pendulum."""
    from click.testing import CliRunner

    from nmsim.cli.main import cli

    src = MODELS / PENDULUMS[0]
    if not src.is_file():
        pytest.skip(f"{src} is not on this machine")
    out = tmp_path / "pendulum.toml"
    r = CliRunner().invoke(cli, ["model", "import-osim", str(src), "--output", str(out)])
    assert r.exit_code == 0, r.output
    m = nmsim.load_model(out)
    motion = _motion(m, tmp_path / "swing.csv")
    r = CliRunner().invoke(cli, ["simulate", "--model", str(out), "--criterion", "27", "--trajectory", str(motion),
                                 "--duration", "0.5", "--out", str(tmp_path / "run.nc")])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(cli, ["forward", "--model", str(out), "--duration", "0.05", "--out",
                                 str(tmp_path / "fw.nc")])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(cli, ["model", "check", str(out)])
    assert r.exit_code == 0, r.output


def test_an_actuator_on_a_locked_coordinate_is_dropped_and_said(tmp_path):
    """The double pendulum with q2 locked (saved by OpenSim): its actuator Torq2 acts on
    the locked coordinate, so the import drops it (as RajagopalLaiUhlrich2023's wrist
    reserves), records it in the provenance, and every load warns of it; the model left
    has q1 alone, driven by Torq1, and its mass matrix is OpenSim's with q2 held."""
    src = MODELS / PENDULUMS[0]
    if not src.is_file():
        pytest.skip(f"{src} is not on this machine")
    osim.Logger.setLevelString("error")
    om = osim.Model(str(src))
    om.getCoordinateSet().get("q2").set_locked(True)
    om.getCoordinateSet().get("q2").set_default_value(0.4)
    locked = tmp_path / "locked.osim"
    om.printToXML(str(locked))
    m = model_from_dict(import_osim(locked))
    assert list(m.coordinate_names) == ["q1"] and list(m.actuator_names) == ["Torq1"]
    [d] = m.provenance["dropped"]
    assert d["name"] == "Torq2" and d["osim_class"] == "CoordinateActuator" and "locked coordinate 'q2'" in d["reason"]
    assert any("dropped Torq2" in w for w in m.warnings)
    back = model_from_text(model_to_toml(m))
    assert any("dropped Torq2" in w for w in back.warnings)
    from test_model_library import OpenSimDynamics

    od = OpenSimDynamics(locked)
    M, _ = od.at({"q1": 0.3, "q2": 0.4}, {"q1": 0.0, "q2": 0.0}, {"q1": 0.0, "q2": 0.0})
    i = od.names.index("q1")
    assert abs(float(m.mass_matrix(np.array([0.3]))[0, 0]) / M[i, i] - 1) < 1e-9
