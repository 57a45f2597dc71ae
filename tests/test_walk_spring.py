"""Issue 19's ankle-spring variant: OpenSim's walking pipeline on
``subject01_metabolics_spring.osim`` (subject01 with a CoordinateLimitForce, the right
ankle's spring-damper beyond 5 degrees of dorsiflexion) beside the plain subject01.

The walk (RRA's kinematics, the ground reactions, the pipeline's reserve set) is run by
nmsim's inverse dynamics and track on both models. Where the spring acts, the plain model's
muscles and ankle reserve must supply what the spring supplies in the other: their torque at
the right ankle, plain minus spring, is checked against the spring's torque as OpenSim 4.6
computes it (``CoordinateLimitForce.calcLimitForce``, run live at the spring run's states).
Elsewhere the two runs ask the same of the muscles."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

osim = pytest.importorskip("opensim")

import nmsim  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
import walking  # noqa: E402

SPRING = walking.SPRING
needs_files = pytest.mark.skipif(not (SPRING.is_file() and (walking.GAIT / "subject01.osim").is_file()),
                                 reason="OpenSim's gait pipeline or model library not here")
TRACK = dict(t_start=walking.T0, t_end=walking.T1, cutoff_hz=None, reserve_cover=1.0, kp=20000.0,
             kd=2.0 * 20000.0 ** 0.5, kf=1000.0)


@pytest.fixture(scope="module")
def runs():
    from nmsim.io.actuator_set import read_actuator_set
    from nmsim.io.osim_import import import_osim
    from nmsim.models.loader import model_from_dict

    _, plain, loads = walking.walk_case()
    spring = model_from_dict(import_osim(SPRING, log=lambda s: None)).replace(
        actuators=read_actuator_set(walking.RESERVES))
    assert [f.name for f in spring.forces] == ["AnkleLimitSpringDamper"] and not plain.forces
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")     # RRA's file repeats its last row (the reader says so)
        tk = dict(TRACK, external_loads=loads)
        dp = nmsim.track(plain, walking.RRA, **tk)
        ids = [nmsim.inverse_dynamics(m, walking.RRA, external_loads=loads, cutoff_hz=None,
                                      t_start=walking.T0, t_end=walking.T1) for m in (plain, spring)]
        return dp, walking.spring_comparison(dp, tk), ids


@needs_files
def test_track_on_the_spring_variant_differs_by_the_spring(runs):
    """Both walks complete and track alike (within 0.5 mrad or mm); the spring acts in the
    right stance only (0.85-1.37 s, peaking near 75 N m); there the muscles' and the ankle
    reserve's torque of the plain run exceeds the spring run's by the spring's own torque,
    RMS within 1 % of its peak (measured 0.05 %, the worst tick 0.45 %), and elsewhere the two
    agree to 1 % of that peak (measured 0.07 % RMS); the right soleus, which the spring
    relieves, carries at least 20 % less where it acts (measured 880 against 449 N)."""
    dp, c, _ = runs
    for d in (dp, c["ds"]):
        assert str(d.attrs["run_status"]) == "completed"
        assert float(np.abs(d.q.values - d.q_des.values).max()) < 5e-4
    tau, on, diff, t = c["tau"], c["on"], c["diff"], c["t"]
    peak = float(np.abs(tau).max())
    assert 50.0 < peak < 100.0 and t[on].min() > 0.85 and t[on].max() < 1.37, (peak, t[on].min(), t[on].max())
    rms_on = float(np.sqrt(np.mean((diff - tau) ** 2)))
    rms_off = float(np.sqrt(np.mean(diff[~on] ** 2)))
    print(f"\nspring peak {peak:.1f} N m, acting {t[on].min():.3f}-{t[on].max():.3f} s; plain - spring "
          f"ankle torque against the spring's: RMS {rms_on:.3f} N m, worst {np.abs(diff - tau).max():.3f}; "
          f"where it does not act: RMS {rms_off:.3f} N m")
    assert rms_on <= 0.01 * peak and rms_off <= 0.01 * peak, (rms_on, rms_off)
    assert c["soleus"][1] < 0.8 * c["soleus"][0], c["soleus"]


@needs_files
def test_inverse_dynamics_of_the_spring_variant_nets_out_the_spring(runs):
    """Inverse dynamics gives the generalized forces less the passive elements': at the right
    ankle the plain model's minus the spring model's is the spring's torque at each frame's
    state (OpenSim live) to 1e-6 of its peak, and every other coordinate is unchanged."""
    _, _, (ip, isp) = runs
    names = [str(c) for c in isp.coordinate.values]
    tau = walking.opensim_limit_torque(SPRING, "AnkleLimitSpringDamper", isp.q.values, isp.qdot.values, names)
    diff = ip.generalized_force.values - isp.generalized_force.values
    j = names.index("ankle_angle_r")
    peak = float(np.abs(tau).max())
    assert peak > 50.0
    assert float(np.abs(diff[:, j] - tau).max()) <= 1e-6 * peak
    others = [k for k in range(len(names)) if k != j]
    assert float(np.abs(diff[:, others]).max()) <= 1e-9 * float(np.abs(ip.generalized_force.values).max())
