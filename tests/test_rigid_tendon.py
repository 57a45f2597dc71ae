"""Millard muscles with a rigid tendon (OpenSim's ``ignore_tendon_compliance``) in the kernel.

Such a fiber has no state: its length is the path's, and its force is algebraic in the
activation and the path's speed. The kernel's contract carries both (``output_force`` and
``fiber_velocity`` take ``a`` and ``lmt_dot``; ``tendon_is_rigid``; ``wanted_activation``).
Checked here against OpenSim 4.6 run live (its Manager on the same files, every Millard
muscle turned rigid), and in the closed loop against the force loop's own law; the laws
one by one are in tests/test_millard_family.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

osim = pytest.importorskip("opensim")

import nmsim  # noqa: E402
from nmsim.control.trajectory import ReachingTrajectory  # noqa: E402
from nmsim.io.osim_import import import_osim  # noqa: E402
from nmsim.models.loader import model_from_dict, model_from_text, model_to_toml  # noqa: E402
from nmsim.skeleton.forces import Actuator  # noqa: E402
from oracles.opensim_forward import opensim_forward  # noqa: E402
from test_millard2012 import variant  # noqa: E402

MODELS = Path("/work/shared/opensim/models")
GAIT = MODELS / "Gait10dof18musc/gait10dof18musc.osim"


def _rigid_file(rel, tmp_path):
    src = MODELS / rel
    if not src.is_file():
        pytest.skip(f"{src} is not on this machine")
    variant(osim, src, tmp_path, "rigid")
    return tmp_path / f"{src.stem}_rigid.osim"


def _box(path, half):
    """``half`` (rad or m) either side of each independent coordinate's default."""
    from nmsim.skeleton.opensim_tree import reduction_from_opensim

    m = osim.Model(str(path))
    cs = m.getCoordinateSet()
    return {n: (cs.get(n).getDefaultValue() - half, cs.get(n).getDefaultValue() + half)
            for n in reduction_from_opensim(m).coordinate_names}


@pytest.fixture(scope="module")
def rigid_gait(tmp_path_factory):
    path = _rigid_file("Gait10dof18musc/gait10dof18musc.osim", tmp_path_factory.mktemp("rigid"))
    return path, model_from_dict(import_osim(path, box=_box(path, 0.25), log=lambda s: None))


def test_rigid_tendon_imports_and_round_trips(rigid_gait):
    """Every muscle of the rigid variant imports as a rigid millard2012 muscle, and the
    model file keeps the switch."""
    _, m = rigid_gait
    assert m.n_muscles == 18
    assert all(mu.family == "millard2012" and mu.params["ignore_tendon_compliance"] == 1.0 for mu in m.muscles)
    back = model_from_text(model_to_toml(m))
    assert [mu.params["ignore_tendon_compliance"] for mu in back.muscles] == [1.0] * 18


@pytest.mark.parametrize("rel", ["Gait10dof18musc/gait10dof18musc.osim", "Tug_of_War/Tug_of_War_Millard.osim"])
def test_rigid_forward_run_against_opensim(rel, rigid_gait, tmp_path):
    """0.1 s from the default pose at constant excitation 0.3 (floating bases falling),
    every Millard muscle rigid: the end state within 0.01 rad (or m) of OpenSim's Manager
    and the tendon forces within 2 % of Fmax. The comparison can fail: the force errors are
    less than half of what tells OpenSim's elastic run from its rigid one. (They are the
    path fit's: a rigid tendon passes lmt's error to the fiber whole, e.g. gait's vasti
    0.6 % of Fmax from 0.2-0.3 mm; the law itself agrees to 1e-10 Fmax, test_millard_family.)"""
    if rel.startswith("Gait"):
        path, m = rigid_gait
    else:
        path = _rigid_file(rel, tmp_path)
        m = model_from_dict(import_osim(path, log=lambda s: None))
    U, T = 0.3, 0.1
    ds = nmsim.forward(m, excitation=U, duration=T)
    assert str(ds.attrs["run_status"]) == "completed"
    q_ref, f_ref, _ = opensim_forward(path, U, T)
    q, f = ds.q.isel(time=-1).values, ds.force.isel(time=-1).values
    dq = [abs(float(q[k]) - q_ref[n]) for k, n in enumerate(m.coordinate_names)]
    dF = [abs(float(f[k]) - f_ref[n]) / float(m.fo[k]) for k, n in enumerate(m.muscle_names)]
    assert max(dq) <= 0.01 and max(dF) <= 0.02, (dq, dF)
    _, f_elastic, _ = opensim_forward(MODELS / rel, U, T)
    d_el = max(abs(f_elastic[n] - f_ref[n]) / float(m.fo[k]) for k, n in enumerate(m.muscle_names))
    print(f"\n{rel}: max dq {max(dq):.2e}, max dF {max(dF):.2e} Fmax; elastic vs rigid {d_el:.2e} Fmax")
    assert max(dF) < 0.5 * d_el


def test_rigid_closed_loop_force_follows_the_force_law(rigid_gait):
    """A closed-loop reach of the rigid gait model (hips, knees and ankles by 0.1 rad in
    0.5 s; reserves on every coordinate, as benchmarks/scaling.py's library case) completes
    and tracks; and each tick's tendon force moves as the inner loop asks,
    ``F(k+1) - F(k) = kf dt (F_d(k) - F(k))``, where the activation asked for was not
    clipped and the change asked is above 1 N (inverse-activation mode: the activation is
    reached exactly; the rest of the difference is the fiber state's change over the step,
    which dominates the smaller changes); the force stays within 3 % (RMS) of the desired."""
    _, m = rigid_gait
    q0 = np.asarray(m.q_rest, dtype=float)
    crossed = np.any(np.abs(m.moment_arms(q0)) > 1e-9, axis=1)
    acts = [Actuator(f"reserve_{c}", c, optimal_force=1.0 if crossed[j] else 1000.0, type="coordinate")
            for j, c in enumerate(m.coordinate_names)]
    turn = crossed & (np.asarray(m.coordinate_units) == "rad")
    q1 = q0 + np.where(turn, 0.1, 0.0)
    kf, dt = 400.0, 1e-3
    ds = nmsim.simulate(m.replace(actuators=acts), criterion="activation-squared",
                        trajectory=ReachingTrajectory(tuple(q0), tuple(q1), move_time=0.5, hold_time=0.3),
                        duration=0.8, kp=5000.0, kd=141.0, kf=kf, envelope="reachable",
                        inner_loop="inverse-activation", substeps=2)
    assert str(ds.attrs["run_status"]) == "completed", ds.attrs["run_status"]
    assert float(np.abs(ds.q.values - ds.q_des.values).max()) < 2e-3
    F, Fd = ds.force.values, ds.force_des.values
    asked = kf * dt * (Fd[:-1] - F[:-1])
    got = F[1:] - F[:-1]
    a = ds.activation.values
    free = (a[1:] > 0.011) & (a[1:] < 0.999) & (np.abs(asked) > 1.0)
    assert free.sum() > 200
    rel = np.abs(got[free] - asked[free]) / np.abs(asked[free])
    assert np.median(rel) < 0.05, np.percentile(rel, [50, 90, 99])     # measured 0.026
    assert np.sqrt(np.mean((F - Fd) ** 2)) < 0.03 * np.sqrt(np.mean(Fd ** 2))   # measured 0.011



def test_rigid_split_step_converges_to_the_radau_oracle(rigid_gait):
    """The split step on rigid tendons against scipy's Radau (rtol 1e-10 per step), 30 ms of
    the rigid gait model's fall at excitation 0.3: first order, the error 4 times smaller for a
    step 4 times shorter (measured 4.1), and within 1e-4 rad (or m) at dt = 25 µs (5.2e-5)."""
    _, m = rigid_gait
    ref = nmsim.forward(m, excitation=0.3, duration=0.03, integrator="radau")
    assert str(ref.attrs["run_status"]) == "completed"
    err = {}
    for dt in (1e-4, 2.5e-5):
        ds = nmsim.forward(m, excitation=0.3, duration=0.03, dt=dt)
        err[dt] = float(np.abs(ds.q.values[-1] - ref.q.values[-1]).max())
    assert err[2.5e-5] < 1e-4 and err[1e-4] / err[2.5e-5] > 3.0, err
