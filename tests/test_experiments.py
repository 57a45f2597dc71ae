"""Issue 21: reaching in hand space, the curl-field, noise and delay experiments as claims, and
the animation of a run. The experiments' claims are asserted on the experiments as
``nmsim experiment`` runs them (tolerances in each test's docstring)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import nmsim
from nmsim.control.reaching import HandReach, inverse_kinematics, minimum_jerk, reach
from nmsim.errors import OptionValueError
from nmsim.experiments import (ARM26_CENTRE, ARM26_HAND, curl_field, delay, delay_margin, endpoint_ellipse, noise,
                               one_joint_model, realized_force_loop, richardson)

FRAME, PT = ARM26_HAND


def test_minimum_jerk_is_flash_and_hogan():
    t = np.linspace(0, 0.6, 601)
    x, xd, xdd = minimum_jerk([0, 0, 0], [0.1, -0.2, 0], 0.5, t)
    s = np.clip(t / 0.5, 0, 1)
    np.testing.assert_allclose(x[:, 0], 0.1 * (10 * s**3 - 15 * s**4 + 6 * s**5), atol=1e-15)
    np.testing.assert_allclose(xd[:, 1], np.gradient(x[:, 1], t), atol=2e-3)
    assert abs(xd[t <= 0.5, 0].max() - 1.875 * 0.1 / 0.5) < 1e-6        # the peak speed, at mid-move
    assert np.all(xd[t > 0.5] == 0) and np.all(xdd[t > 0.5] == 0)


def test_inverse_kinematics_reaches_the_targets_and_keeps_the_posture_where_redundant():
    """arm3: 3 joints for a 2-D hand task. Each solution puts the hand on the target to
    1e-10 m and is the one closest to the posture: its offset from the posture has no
    component along the task's null space (first-order optimality, 1e-7)."""
    m = nmsim.load_model("arm3")
    q0 = np.array([0.5, 1.2, 0.0])
    x0 = m.point_position(q0, "hand", (0, -0.04, 0))
    targets = x0 + np.array([[0.05, 0.0, 0.0], [0.0, 0.05, 0.0], [-0.03, -0.04, 0.0]])
    q = inverse_kinematics(m, "hand", (0, -0.04, 0), targets, q0)
    for qk, xk in zip(q, targets):
        np.testing.assert_allclose(m.point_position(qk, "hand", (0, -0.04, 0))[:2], xk[:2], atol=1e-10)
        J = m.point_jacobian(qk, "hand", (0, -0.04, 0))[:2]
        null = np.linalg.svd(J)[2][-1]               # the task's null direction
        assert abs(null @ (qk - q0)) < 1e-7
    with pytest.raises(OptionValueError, match="did not converge"):
        inverse_kinematics(m, "hand", (0, -0.04, 0), x0 + np.array([[2.0, 0.0, 0.0]]), q0)


def test_a_hand_reach_carries_the_hand_path():
    r = HandReach(FRAME, ARM26_CENTRE, (0.0, 0.1), point=PT, move_time=0.5, hold_time=0.2)
    ds = reach("arm26", r, criterion=27, kf=40.0)
    assert ds.attrs["run_status"] == "completed"
    m = nmsim.load_model("arm26")
    k = 250
    np.testing.assert_allclose(ds.hand_position.values[k], m.point_position(ds.q.values[k], FRAME, PT), atol=1e-15)
    t = ds.time.values
    fd = np.gradient(ds.hand_position.values[:, 1], t)
    assert np.abs(fd - ds.hand_velocity.values[:, 1]).max() < 0.01 * np.abs(ds.hand_velocity.values[:, 1]).max()
    des = ds.hand_position_des.values
    np.testing.assert_allclose(des[0], ds.hand_position.values[0], atol=1e-12)
    np.testing.assert_allclose(des[-1, :2] - des[0, :2], [0.0, 0.1], atol=1e-12)
    err = np.abs(ds.hand_position.values - des)[:, :2].max()
    assert err < 0.005, err                         # the cascade tracks the reach to 5 mm
    assert json.loads(ds.attrs["reach"])["displacement_m"] == [0.0, 0.1, 0.0]


@pytest.fixture(scope="module")
def curl():
    return curl_field()


def test_curl_field_paths_bow_with_the_field_and_grow_with_its_strength(curl):
    """Shadmehr and Mussa-Ivaldi's claims on arm26 (8 targets, 10 cm, 0.5 s): every reach
    in the field deviates, relative to the same reach without it, in the field's direction
    (positive peak, at least 1 mm at |B| = 6.5 N s/m); the mean field-induced peak grows
    with |B| and nearly in proportion (26 vs 13 N s/m: 1.6-2.4x)."""
    assert curl["all_runs_completed"]
    assert curl["every_path_bows_with_field"] and curl["deviation_grows_with_B"]
    rows = {r["B_N_s_per_m"]: r for r in curl["table"]}
    assert rows[6.5]["field_induced_min_mm"] > 1.0
    ratio = rows[26.0]["field_induced_mean_mm"] / rows[13.0]["field_induced_mean_mm"]
    assert 1.6 < ratio < 2.4, ratio


def test_noise_endpoint_ellipse_grows_with_speed():
    """van Beers et al.'s claim under Harris and Wolpert's signal-dependent noise (k = 0.2,
    100 seeds per movement time): the endpoints' 1-SD ellipse area falls strictly as the
    10-cm reach slows from 0.3 s to 0.5 s to 0.8 s, the fastest at least 1.5x the slowest."""
    s = noise()
    areas = [r["area_mm2"] for r in s["table"]]
    assert s["area_grows_with_speed"], areas
    assert areas[0] > 1.5 * areas[-1]
    assert all(r["completed"] == 100 for r in s["table"])


def test_endpoint_ellipse_of_known_covariance():
    rng = np.random.default_rng(0)
    C = np.array([[4.0, 1.0], [1.0, 1.0]]) * 1e-6
    e = endpoint_ellipse(rng.multivariate_normal([0, 0], C, size=20000))
    assert abs(e["area_m2"] / (np.pi * np.sqrt(np.linalg.det(C))) - 1) < 0.03
    w, V = np.linalg.eigh(C)
    assert abs(abs(np.cos(e["angle_rad"] - np.arctan2(V[1, 1], V[0, 1])))) > 0.999


def _pade_delay(T, order):
    """Numerator and denominator (numpy.poly1d) of the (order, order) Pade approximant of
    exp(-s T): the coefficients of the textbook formula, independent of nmsim."""
    from math import factorial

    c = [factorial(2 * order - k) * factorial(order) / (factorial(2 * order) * factorial(k) * factorial(order - k))
         for k in range(order + 1)]
    num = np.poly1d([c[k] * (-T) ** k for k in range(order, -1, -1)])
    den = np.poly1d([c[k] * T ** k for k in range(order, -1, -1)])
    return num, den


def _rightmost_root(kp, kf, T, zeta=1.0):
    """The largest real part of the roots of s^2 (s + kf) + kf (kp + kd s) e^{-sT} = 0
    (kd = 2 zeta sqrt(kp)), the delay by an order-12 Pade approximant: numpy's roots."""
    kd = 2 * zeta * np.sqrt(kp)
    plant = np.poly1d([1.0, kf, 0.0, 0.0])
    ctrl = np.poly1d([kf * kd, kf * kp])
    if T == 0:
        return np.roots(plant + ctrl).real.max()
    num, den = _pade_delay(T, 12)
    return np.roots(plant * den + ctrl * num).real.max()


@pytest.mark.parametrize("T", [0.0, 0.025, 0.05, 0.15])
def test_delay_margin_is_where_the_delayed_loop_loses_stability(T):
    """The analytic margin of the delay experiment, against independent algebra: with no
    delay it is Routh-Hurwitz's (2 zeta kf)^2; with a delay, the characteristic
    polynomial (the delay by a Pade approximant, its roots by numpy) has every root in the
    left half-plane 1 % below the margin and one in the right half-plane 1 % above."""
    kf = 10.0
    ka = delay_margin(T, kf)
    if T == 0:
        assert abs(ka / (2 * kf) ** 2 - 1) < 1e-9
    assert _rightmost_root(0.99 * ka, kf, T) < 0 < _rightmost_root(1.01 * ka, kf, T)


def test_force_loop_realizes_its_design_as_the_step_shrinks():
    """The one-joint arm's force loop, fitted over a pulse response
    (``d tau/dt = c_tau (tau - tau0) + c_q dq + c_qd qdot``): at 100 kHz every coefficient
    is within 5 % of the design's (``-kf``, ``-kf I kp``, ``-kf I kd``), at the paper's
    1 kHz the torque's own rate is more than twice the design's (the feedback
    linearization holds at the start of a step only)."""
    m = one_joint_model()
    fast = realized_force_loop(m, control_rate=100000.0)
    for k in ("c_tau_per_s", "c_q", "c_qd"):
        design = fast["design_" + k]
        assert abs(fast[k] / design - 1) < 0.05, (k, fast[k], design)
    assert fast["r2"] > 0.9999
    slow = realized_force_loop(m, control_rate=1000.0)
    assert slow["c_tau_per_s"] < 2 * slow["design_c_tau_per_s"], slow


def test_richardson_removes_the_first_and_second_order_terms():
    b = lambda h: 3.0 + 2.0 * h - 5.0 * h ** 2  # noqa: E731
    assert richardson(b(0.4), b(0.2), b(0.1)) == pytest.approx(3.0, abs=1e-12)
    assert abs(richardson(1.0, 1.0, 1.0) - 1.0) < 1e-15


def test_delay_experiment_boundary_matches_the_linearized_loops_margin(tmp_path):
    """The delay experiment's claim, whole, as ``nmsim experiment delay`` runs it (about a
    minute): the one-joint arm under (21), (27) and activation-squared, at sensory delays
    0-150 ms (kf = 10 1/s, kd = 2 sqrt(kp)). At every (criterion, delay) the simulated
    stability boundary falls toward the analytic margin as the control rate rises (1, 5,
    10, 20 kHz: the sampled force loop's error shrinks with the step), and Richardson's
    extrapolation of the last three to a zero step agrees with the margin within 10 %
    (measured: within 2.1 %). The figure and summary.json are written."""
    s = delay(out=tmp_path)
    assert s["boundary_within_10_percent"] and s["worst_extrapolated_vs_analytic"] <= 0.10, s
    for row in s["table"]:
        ka = row["kp_analytic"]
        for c in s["criteria"]:
            b = [row[f"kp_{c}_{r / 1000:g}kHz"] for r in s["control_rates_hz"]]
            assert all(x > y for x, y in zip(b, b[1:])) and b[-1] > ka, (c, row["delay_ms"], b, ka)
            assert abs(row[f"kp_{c}_extrapolated"] / ka - 1) <= 0.10, (c, row)
    assert json.loads((tmp_path / "summary.json").read_text())["experiment"] == "delay"
    assert (tmp_path / "delay.png").stat().st_size > 10000


def test_experiment_cli_passes_the_delay_experiments_criterion(tmp_path, monkeypatch):
    """``nmsim experiment delay --criterion 21`` runs the delay experiment on (21) alone
    (the experiment itself is tested whole above: here a recorder stands in for it)."""
    from click.testing import CliRunner

    import nmsim.experiments as ex
    from nmsim.cli.main import cli

    seen = {}

    def fake(**opts):
        seen.update(opts)
        return {"experiment": "delay", "table": [{"delay_ms": 0.0}], "boundary_within_10_percent": True}
    monkeypatch.setitem(ex.EXPERIMENTS, "delay", fake)
    res = CliRunner().invoke(cli, ["experiment", "delay", "--criterion", "21", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert seen["criteria"] == (21,) and "criterion" not in seen
    assert "boundary_within_10_percent: yes" in res.output


def test_experiment_cli_writes_figures_and_summary(tmp_path):
    from click.testing import CliRunner

    from nmsim.cli.main import cli

    res = CliRunner().invoke(cli, ["experiment", "noise", "--out", str(tmp_path), "--seeds", "10"])
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["seeds"] == 10 and len(summary["table"]) == 3
    assert (tmp_path / "noise_endpoints.png").stat().st_size > 10_000
    bad = CliRunner().invoke(cli, ["experiment", "curl-field", "--seeds", "3", "--out", str(tmp_path)])
    assert bad.exit_code == 2


def test_animate_a_run(tmp_path):
    from click.testing import CliRunner

    from nmsim.cli.main import cli
    from nmsim.io.dataset import write_netcdf
    from nmsim.simulation.perturbation import PointForce

    r = HandReach(FRAME, ARM26_CENTRE, (0.05, 0.0), point=PT, move_time=0.2, hold_time=0.0)
    ds = reach("arm26", r, criterion=27, kf=40.0, perturbation=PointForce(FRAME, (0.0, -5.0, 0.0), point=PT))
    nc = tmp_path / "reach.nc"
    write_netcdf(ds, nc)
    res = CliRunner().invoke(cli, ["animate", str(nc), "--fps", "20"])
    assert res.exit_code == 0, res.output
    gif = tmp_path / "reach.gif"
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 5                         # 0.2 s at 20 frames per simulated second
    again = CliRunner().invoke(cli, ["animate", str(nc), "--fps", "20"])
    assert again.exit_code == 2 and "exists" in again.output     # not replaced without --force
    bad = CliRunner().invoke(cli, ["animate", str(nc), "--out", str(tmp_path / "run.avi")])
    assert bad.exit_code == 2 and ".gif" in bad.output
    html = tmp_path / "run.html"
    assert CliRunner().invoke(cli, ["animate", str(nc), "--out", str(html), "--fps", "10"]).exit_code == 0
    assert "<script" in html.read_text()


def test_simulate_cli_takes_perturbations_delays_and_noise(tmp_path):
    from click.testing import CliRunner

    from nmsim.cli.main import cli

    toml = tmp_path / "push.toml"
    toml.write_text('[[perturbation]]\nkind = "torque"\ncoordinate = "elbow"\ntorque = 5.0\n'
                    't_start = 0.1\nduration = 0.05\n')
    out = tmp_path / "run.nc"
    args = ["simulate", "--criterion", "27", "--duration", "0.3", "--out", str(out)]
    res = CliRunner().invoke(cli, args + ["--perturbation", str(toml), "--sensory-delay", "0.02", "--motor-noise",
                                          "0.1", "--seed", "4"])
    assert res.exit_code == 0, res.output
    import xarray as xr

    with xr.open_dataset(out) as ds:
        s = json.loads(ds.attrs["settings"])
        assert s["sensory_delay_s"] == 0.02 and s["seed"] == 4 and s["perturbation"][0]["kind"] == "coordinate torque"
    toml.write_text('[[perturbation]]\nkind = "torque"\ncoordinate = "knee"\ntorque = 5.0\n')
    bad = CliRunner().invoke(cli, args + ["--force", "--perturbation", str(toml)])
    assert bad.exit_code == 2 and "knee" in bad.output
    bad = CliRunner().invoke(cli, args + ["--force", "--sensory-delay", "0.0005"])
    assert bad.exit_code == 2 and "sensory" in bad.output


def test_track_cli_takes_perturbations_and_delays(tmp_path):
    """nmsim track passes the disturbances to the run like nmsim simulate (the run's settings
    record them), and a 5-ms sensory delay and a 5-N push at the wrist worsen the tracking
    RMS more than tenfold.
    (At track's stiff gains, kp 5000 1/s^2, a 30-ms delay makes the loop run away.)"""
    from pathlib import Path

    from click.testing import CliRunner

    from nmsim.cli.main import cli

    motion = Path(nmsim.__file__).parent / "models" / "builtin" / "motions" / "arm26_InverseKinematics.mot"
    toml = tmp_path / "push.toml"
    toml.write_text('[[perturbation]]\nkind = "force"\nframe = "r_ulna_radius_hand"\nforce = [0.0, -5.0, 0.0]\n'
                    'point = [0.0, -0.23559, 0.0]\nt_start = 0.1\nduration = 0.1\n')
    base = ["track", "--model", "arm26", "--motion", str(motion), "--t-end", "0.4"]
    import xarray as xr

    rms = {}
    for name, extra in (("plain", []), ("late", ["--sensory-delay", "0.005", "--perturbation", str(toml)])):
        out = tmp_path / f"{name}.nc"
        res = CliRunner().invoke(cli, base + ["--out", str(out)] + extra)
        assert res.exit_code == 0, res.output
        with xr.open_dataset(out) as ds:
            rms[name] = float(np.sqrt(((ds.q - ds.q_des) ** 2).mean()))
            s = json.loads(ds.attrs["settings"])
            if name == "late":
                assert s["sensory_delay_s"] == 0.005 and s["perturbation"][0]["kind"] == "point force"
    assert rms["late"] > 10 * rms["plain"], rms          # 59x, measured


def test_delay_experiment_refuses_rates_it_cannot_extrapolate():

    for rates in ((1000.0,), (10000.0, 20000.0), (1000.0, 50000.0, 80000.0), (20000.0, 10000.0, 5000.0),
                  (1000.0, 5000.0, 10000.0, 30000.0)):
        with pytest.raises(OptionValueError, match="twice the one before"):
            delay(rates=rates)
