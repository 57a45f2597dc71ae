"""Static optimization (nmsim.static_optimization, 'nmsim static-opt').

Oracles: OpenSim 4.6's own Static Optimization of arm26 (reference-4.6/
arm26_static_optimization.csv: 61 frames, 0.25-0.75 s, minimum activation 0.01,
activation exponent 2, 6 Hz filter, no reserve actuators); daqp solving the
same QP in activations; scipy's bounded least squares for the closest
achievable torque of an infeasible frame. No opensim needed. Timing lives in
benchmarks/static_opt_bench.py, never here.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import nmsim
from nmsim.analysis import static_optimization as so
from nmsim.control.force_sharing import criteria as cr
from nmsim.control.trajectory import SampledTrajectory

SHARED = Path("/work/shared/opensim")
MOTION = SHARED / "arm26/static_optimization_test/arm26_InverseKinematics.mot"
REFERENCE = SHARED / "reference-4.6/arm26_static_optimization.csv"
#: The brief's demand: RMS over the frames of each muscle's activation difference.
RMS_TOL = 0.02

needs_shared = pytest.mark.skipif(not (MOTION.is_file() and REFERENCE.is_file()),
                                  reason="the shared OpenSim reference files are not on this machine")


@pytest.fixture(scope="module")
def arm26():
    return nmsim.load_model("arm26")


@pytest.fixture(scope="module")
def reference():
    data = np.genfromtxt(REFERENCE, delimiter=",", names=True)
    return data


@pytest.fixture(scope="module")
def ds(arm26):
    return nmsim.static_optimization(arm26, MOTION, t_start=0.25, t_end=0.75)


# ---------------------------------------------------------------- OpenSim's numbers
@needs_shared
def test_matches_opensim_static_optimization(ds, reference, arm26):
    assert ds.sizes["time"] == reference.size == 61
    np.testing.assert_allclose(ds.time.values, reference["time"], atol=1e-6)   # OpenSim's resampled grid
    assert int(ds.attrs["n_infeasible"]) == 0 and np.all(ds.qp_status.values == 0)
    for i, name in enumerate(arm26.muscle_names):
        d = ds.activation.values[:, i] - reference[f"{name}_activation"]
        rms = math.sqrt(np.mean(d ** 2))
        assert rms <= RMS_TOL, (name, rms)
        assert np.abs(d).max() <= 0.01, (name, np.abs(d).max())
        # OpenSim's force is a fo fal fv cos(phi): its ratio to a is the muscle's force limit
        ratio = reference[f"{name}_force"] / reference[f"{name}_activation"]
        np.testing.assert_allclose(ds.force_max.values[:, i], ratio, rtol=0.02, err_msg=name)


@needs_shared
def test_opensim_leaves_the_passive_force_out(arm26, reference, ds):
    """With the passive force added the activations leave OpenSim's (BIClong
    by ~0.13 RMS): OpenSim overrides the whole actuation with a * fOpt."""
    with_passive = nmsim.static_optimization(arm26, MOTION, t_start=0.25, t_end=0.75, passive_force=True)
    i = arm26.muscle_names.index("BIClong")
    d = with_passive.activation.values[:, i] - reference["BIClong_activation"]
    assert math.sqrt(np.mean(d ** 2)) > 5 * RMS_TOL
    assert np.all(with_passive.force_min.values >= ds.force_min.values - 1e-12)


@needs_shared
def test_result_is_consistent(ds, arm26):
    fo = np.asarray(arm26.fo)
    a, f = ds.activation.values, ds.force.values
    assert np.all(a >= 0.01 - 1e-12) and np.all(a <= 1 + 1e-12)
    np.testing.assert_allclose(f, a * ds.force_max.values, rtol=1e-9, atol=1e-9)   # no passive: f = a fmax
    np.testing.assert_allclose(ds.force_min.values, 0.01 * ds.force_max.values, rtol=1e-12)
    torque = np.einsum("tjm,tm->tj", ds.moment_arm.values, f)
    np.testing.assert_allclose(ds.torque.values, torque, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(ds.torque.values, ds.torque_des.values, rtol=1e-9, atol=1e-9)
    assert float(np.abs(ds.torque_residual).max()) < 1e-9
    # inverse dynamics against the model's own (Python) inverse dynamics
    k = 17
    tau = arm26.inverse_dynamics(ds.q.values[k], ds.qdot.values[k], ds.qddot.values[k])
    np.testing.assert_allclose(ds.torque_des.values[k], tau, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ds.lmt.values[k], arm26.musculotendon_lengths(ds.q.values[k]), rtol=1e-12)
    assert fo.shape == (6,)
    for key in ("criterion", "model", "motion_file", "cutoff_hz", "n_infeasible", "n_infeasible_per_joint"):
        assert key in ds.attrs
    assert ds.attrs["cutoff_hz"] == 6.0 and ds.attrs["motion_file"].endswith("arm26_InverseKinematics.mot")
    for name in ("activation", "force", "force_min", "force_max", "torque_des", "torque", "q", "qdot", "qp_status"):
        assert ds[name].attrs["units"] == nmsim.io.dataset.VARIABLE_META[name][1]


@needs_shared
def test_frames_are_the_files_own(arm26):
    whole = nmsim.static_optimization(arm26, MOTION)
    assert whole.sizes["time"] == 121 and whole.time.values[0] == 0.0 and whole.time.values[-1] == 1.0
    one = nmsim.static_optimization(arm26, MOTION, t_start=0.5, t_end=0.505)   # frames 1/120 s apart
    assert one.sizes["time"] == 1


# ---------------------------------------------------------------- daqp as the QP's oracle
def _daqp_activations(daqp, A, b, act, amin):
    """min sum a^2 s.t. A diag(act) a = b, amin <= a <= 1, by daqp."""
    n, m = A.shape[1], A.shape[0]
    Aeq = np.ascontiguousarray(A * act)
    bupper = np.concatenate([np.ones(n), b])
    blower = np.concatenate([np.full(n, amin), b])
    sense = np.zeros(n + m, dtype=np.int32)
    sense[n:] = 5
    x, _, exitflag, _ = daqp.solve(2.0 * np.eye(n), np.zeros(n), Aeq, bupper, blower, sense,
                                   primal_tol=1e-13, dual_tol=1e-14, zero_tol=1e-15, pivot_tol=1e-12)
    assert exitflag == 1
    return x


@needs_shared
@pytest.mark.parametrize("k", [0, 13, 30, 47, 60])
def test_qp_matches_daqp(ds, arm26, k):
    daqp = pytest.importorskip("daqp")
    fo = np.asarray(arm26.fo)
    A = ds.moment_arm.values[k] * fo
    act = ds.force_max.values[k] / fo
    a = _daqp_activations(daqp, A, ds.torque_des.values[k], act, 0.01)
    np.testing.assert_allclose(ds.activation.values[k], a, rtol=1e-7, atol=1e-9)


@needs_shared
def test_criterion_27_matches_daqp(arm26):
    daqp = pytest.importorskip("daqp")
    d27 = nmsim.static_optimization(arm26, MOTION, criterion=27, t_start=0.4, t_end=0.45)
    fo = np.asarray(arm26.fo)
    for k in range(d27.sizes["time"]):
        lo, hi = d27.force_min.values[k] / fo, d27.force_max.values[k] / fo
        w, c = 1.0 / (hi - lo), 0.5 * (lo + hi)
        A = d27.moment_arm.values[k] * fo
        b = d27.torque_des.values[k]
        n = fo.size
        sense = np.zeros(n + 2, dtype=np.int32)
        sense[n:] = 5
        x, _, flag, _ = daqp.solve(np.diag(2 * w), -2 * w * c, np.ascontiguousarray(A),
                                   np.concatenate([hi, b]), np.concatenate([lo, b]), sense,
                                   primal_tol=1e-13, dual_tol=1e-14, zero_tol=1e-15, pivot_tol=1e-12)
        assert flag == 1
        np.testing.assert_allclose(d27.force.values[k] / fo, x, rtol=1e-7, atol=1e-9)


# ---------------------------------------------------------------- every criterion
@needs_shared
@pytest.mark.parametrize("key", [k for k, _ in cr.list_criteria()])
def test_every_builtin_criterion_runs(arm26, key):
    d = nmsim.static_optimization(arm26, MOTION, criterion=key, t_start=0.3, t_end=0.4)
    assert d.sizes["time"] == 13
    assert np.all(d.qp_status.values == 0), key
    np.testing.assert_allclose(d.torque.values, d.torque_des.values, rtol=1e-8, atol=1e-8)
    assert np.all(d.force.values >= d.force_min.values - 1e-9) and np.all(d.force.values <= d.force_max.values + 1e-9)
    assert np.all((d.activation.values >= 0.01 - 1e-12) & (d.activation.values <= 1 + 1e-12))


@needs_shared
def test_user_criterion_reads_the_previous_activation(arm26):
    """An activation-dependent criterion sees the previous frame's activation
    (the first frame: its own first solution)."""
    @cr.criterion_terms
    def stay(params, state, w, c, lb, ub):
        for i in range(w.shape[0]):
            act = max(state[i, cr.FBAR_ACTIVE], 1e-12)
            w[i] = 1.0 / (act * act)
            c[i] = state[i, cr.FBAR_PASSIVE] + state[i, cr.ACTIVATION] * act   # pull towards a_prev
            lb[i] = 0.0
            ub[i] = np.inf

    d = nmsim.static_optimization(arm26, MOTION, criterion=cr.UserCriterion("stay", stay), t_start=0.3, t_end=0.35)
    assert np.all(d.qp_status.values == 0)
    np.testing.assert_allclose(d.torque.values, d.torque_des.values, rtol=1e-8, atol=1e-8)


# ---------------------------------------------------------------- infeasible frames
def _closest_torque(A, b, lo, hi):
    from scipy.optimize import lsq_linear

    r = lsq_linear(A, b, bounds=(lo, hi), method="bvls", tol=1e-15, lsmr_tol=None)
    return A @ r.x


@needs_shared
def test_weak_model_is_flagged_not_aborted(arm26):
    weak = arm26.replace(max_isometric_force=0.02 * np.asarray(arm26.fo))
    d = nmsim.static_optimization(weak, MOTION, t_start=0.25, t_end=0.75)
    assert d.sizes["time"] == 61                       # the run completes
    infeasible = d.qp_status.values == 1
    assert infeasible.any() and int(d.attrs["n_infeasible"]) == int(infeasible.sum())
    fo = np.asarray(weak.fo)
    for k in np.flatnonzero(infeasible)[:: max(1, infeasible.sum() // 6)]:
        A = d.moment_arm.values[k] * fo
        b = d.torque_des.values[k]
        bstar = _closest_torque(A, b, d.force_min.values[k] / fo, d.force_max.values[k] / fo)
        np.testing.assert_allclose(d.torque.values[k], bstar, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(d.torque_residual.values[k], b - bstar, rtol=1e-6, atol=1e-6)
    per_joint = json.loads(d.attrs["n_infeasible_per_joint"])
    short = np.abs(d.torque_residual.values) > so.RESIDUAL_TOL
    assert per_joint == {j: int(n) for j, n in zip(weak.joint_names, short.sum(axis=0))}
    assert np.all(np.abs(d.torque_residual.values[~infeasible]) < 1e-9)
    assert "infeasible" in json.loads(d.attrs["run_warnings"])[0]


def test_huge_acceleration_is_flagged_with_the_closest_torque(arm26):
    """The elbow alone accelerates at 100 rad/s^2 from t = 0.25 s (and drags
    the shoulder through the coupling of the mass matrix): from some frame on
    the muscles cannot keep up. Every frame is still solved; each infeasible
    frame's residual is b - b*, b* the achievable torque closest to the
    inverse-dynamics torque (scipy's BVLS), so the joints short of torque and
    by how much are the oracle's."""
    t = np.linspace(0.0, 0.5, 61)
    q = np.stack([np.zeros_like(t), 1.0 + 50.0 * np.where(t > 0.25, (t - 0.25) ** 2, 0.0)], -1)
    d = nmsim.static_optimization(arm26, SampledTrajectory(t, q))
    assert d.sizes["time"] == 61
    status = d.qp_status.values
    assert np.all(status[d.time.values < 0.25] == 0) and np.sum(status == 1) >= 10
    fo = np.asarray(arm26.fo)
    for k in np.flatnonzero(status == 1):
        A = d.moment_arm.values[k] * fo
        b = d.torque_des.values[k]
        bstar = _closest_torque(A, b, d.force_min.values[k] / fo, d.force_max.values[k] / fo)
        np.testing.assert_allclose(d.torque_residual.values[k], b - bstar, rtol=1e-6, atol=1e-6)
        assert np.linalg.norm(b - bstar) > 1e-3
    assert np.all(np.abs(d.torque_residual.values[status == 0]) < 1e-9)


# ---------------------------------------------------------------- laws
def test_rigid_tendon_state_is_the_envelope_at_a_1(arm26):
    """fbar_active at a = 1 is the envelope's fbar_max minus its passive part at
    the rigid-tendon fiber state (same fv inverse), for both families."""
    from nmsim.muscle.families import dispatch as fam
    from nmsim.simulation.data import pack_model

    pk = pack_model(arm26)
    for i in range(arm26.n_muscles):
        p = pk.mus[i]
        for lmt_dot in (-0.3, -0.05, 0.0, 0.1):
            lmt = p[fam.LS] + p[fam.LO] * 1.05
            L, v, fpas, act = fam.rigid_tendon_state(pk.family[i], lmt, lmt_dot, p)
            _, fmax, fp2, _ = fam.envelope(pk.family[i], L, v, p)
            assert math.isclose(fpas, fp2, rel_tol=1e-13, abs_tol=1e-15)
            assert math.isclose(act, fmax - fp2, rel_tol=1e-12, abs_tol=1e-15)
    paper = pack_model(nmsim.load_model("rengifo2010"))
    p = paper.mus[0]
    L, v, fpas, act = fam.rigid_tendon_state(paper.family[0], p[fam.LS] + p[fam.LO], 0.0, p)
    assert (L, v) == (1.0, 0.0)
    _, fmax, fp2, fa2 = fam.envelope(paper.family[0], 1.0, 0.0, p)
    assert math.isclose(act, fa2, rel_tol=1e-14) and math.isclose(fpas, fp2, rel_tol=1e-14)


def test_rigid_tendon_thelen_limits(arm26):
    from nmsim.muscle.families import dispatch as fam
    from nmsim.muscle.families import thelen2003 as th
    from nmsim.simulation.data import pack_model

    pk = pack_model(arm26)
    p = pk.mus[0]
    # at lo along the tendon, isometric: fal = fv = 1
    L, v, fpas, act = th.rigid_tendon_state(p[fam.LS] + p[fam.LO] * math.cos(p[th.PENNATION]) * 0 + p[fam.LO], 0.0, p)
    assert math.isclose(L, math.hypot(1.0, math.sin(p[th.PENNATION])), rel_tol=1e-14)
    # shortening faster than vmax: fv floored at 0 (OpenSim's calcfvInv)
    _, _, _, act = th.rigid_tendon_state(p[fam.LS] + p[fam.LO], -2.0 * p[th.VMAX] * p[fam.LO], p)
    assert act == 0.0
    # fiber at or below its minimum length: no active force
    _, _, _, act = th.rigid_tendon_state(p[fam.LS] - 0.01, 0.0, p)
    assert act == 0.0


# ---------------------------------------------------------------- bad inputs
@pytest.mark.parametrize("kwargs, exc, text", [
    (dict(criterion="nope"), ValueError, "unknown criterion"),
    (dict(t_start=0.8, t_end=0.2), ValueError, "t_start"),
    (dict(t_start=5.0, t_end=6.0), ValueError, "t_start (5 s) must lie within the motion"),
    (dict(t_start=0.501, t_end=0.502), ValueError, "holds no frame"),
    (dict(t_start="0.1"), TypeError, "t_start"),
    (dict(cutoff_hz=-1.0), ValueError, "cutoff_hz"),
    (dict(passive_force="yes"), TypeError, "passive_force"),
    (dict(alpha=0.3), ValueError, "alpha"),
    (dict(bogus=1), TypeError, "bogus"),
])
@needs_shared
def test_bad_inputs_are_one_line_errors(arm26, kwargs, exc, text):
    with pytest.raises(exc) as info:
        nmsim.static_optimization(arm26, MOTION, **kwargs)
    assert text in str(info.value) and "\n" not in str(info.value)


def test_bad_motion(arm26, tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        nmsim.static_optimization(arm26, tmp_path / "missing.mot")
    with pytest.raises(TypeError, match="motion must be"):
        nmsim.static_optimization(arm26, 3.0)
    with pytest.raises(ValueError, match="joints"):
        t = np.linspace(0, 1, 11)
        nmsim.static_optimization(arm26, SampledTrajectory(t, np.zeros((11, 3))))


# ---------------------------------------------------------------- the command
def _run(argv, capsys):
    from nmsim.cli.main import main

    rc = main(argv)
    return rc, capsys.readouterr()


@needs_shared
def test_cli_writes_netcdf_and_sto(tmp_path, capsys):
    from nmsim.io.opensim_files import read_sto

    out = tmp_path / "so.nc"
    rc, cap = _run(["static-opt", "--model", "arm26", "--motion", str(MOTION), "--criterion", "activation-squared",
                    "--out", str(out), "--sto", str(tmp_path / "arm26_SO"), "--t-start", "0.25", "--t-end", "0.75"],
                   capsys)
    assert rc == 0, cap.err
    back = nmsim.read_netcdf(out)
    assert back.sizes["time"] == 61 and back.attrs["criterion_name"] == "activation-squared"
    act = read_sto(tmp_path / "arm26_SO_activation.sto")
    np.testing.assert_allclose(act.column("BIClong"), back.activation.sel(muscle="BIClong").values, rtol=1e-15)
    force = read_sto(tmp_path / "arm26_SO_force.sto")
    np.testing.assert_allclose(force.column("BRA"), back.force.sel(muscle="BRA").values, rtol=1e-15)
    assert "BIClong" in cap.out and "infeasible frames: 0 of 61" in cap.out
    rc, cap = _run(["static-opt", "--motion", str(MOTION), "--out", str(out)], capsys)   # exists
    assert rc == 2 and cap.err.count("\n") == 1 and "--force" in cap.err


@needs_shared
@pytest.mark.parametrize("extra, text", [
    (["--criterion", "99"], "--criterion"),
    (["--cutoff", "abc"], "--cutoff"),
    (["--t-start", "0.9", "--t-end", "0.1"], "--t-start"),
    (["--alpha", "2", "--criterion", "21"], "alpha"),
    (["--model", "no-such-model"], "no-such-model"),
])
def test_cli_bad_options_are_one_line(tmp_path, capsys, extra, text):
    rc, cap = _run(["static-opt", "--motion", str(MOTION), "--out", str(tmp_path / "x.nc"), *extra], capsys)
    assert rc == 2
    assert cap.err.startswith("nmsim: error:") and cap.err.count("\n") == 1 and text in cap.err
    assert not (tmp_path / "x.nc").exists()


def test_cli_missing_motion(tmp_path, capsys):
    rc, cap = _run(["static-opt", "--motion", str(tmp_path / "none.mot"), "--out", str(tmp_path / "x.nc")], capsys)
    assert rc == 2 and cap.err.count("\n") == 1 and "--motion" in cap.err


@needs_shared
def test_cli_infeasible_exits_1(tmp_path, capsys):
    m = nmsim.load_model("arm26").replace(max_isometric_force=0.02 * np.asarray(nmsim.load_model("arm26").fo))
    model_file = tmp_path / "weak.toml"
    model_file.write_text(m.source)
    rc, cap = _run(["static-opt", "--model", str(model_file), "--motion", str(MOTION), "--out",
                    str(tmp_path / "w.nc"), "--t-start", "0.25", "--t-end", "0.3"], capsys)
    assert rc == 1 and (tmp_path / "w.nc").is_file()
    assert "warning" in cap.err and "infeasible" in cap.err
