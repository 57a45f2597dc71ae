"""nmsim.io.path_fit against OpenSim 4.6, run live on OpenSim's own leg models.

Leg39 has five CoordinateCouplerConstraints (the knee translations and the
patella follow knee_angle_r) and three locked coordinates (pelvis_tilt,
subtalar, mtp); leg6dof9musc has conditional and moving path points. Skipped
without the opensim package or the shared model library.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

osim = pytest.importorskip("opensim")

from nmsim.io import path_fit as pf  # noqa: E402

MODELS = Path("/work/shared/opensim/models")
LEG39 = MODELS / "Leg39" / "leg39.osim"
LEG6 = MODELS / "Leg6Dof9Musc" / "leg6dof9musc.osim"
ARM26 = MODELS / "Arm26" / "arm26.osim"
IK = Path("/work/shared/opensim/gait10dof18musc/IK/subject01_walk_IK.mot")
GAIT10 = MODELS / "Gait10dof18musc" / "gait10dof18musc.osim"


def _need(*paths):
    missing = [str(p) for p in paths if not p.is_file()]
    return pytest.mark.skipif(bool(missing), reason=f"not on this machine: {', '.join(missing)}")


def _load(path, patella_muscle=False):
    osim.Logger.setLevelString("error")
    m = osim.Model(str(path))
    m.set_assembly_accuracy(1e-13)              # OpenSim's assembler as the reference (default 1e-9)
    if patella_muscle:              # a path from the tibia to the patella: only coupled coordinates between
        mus = osim.Thelen2003Muscle("pat_lig", 500.0, 0.05, 0.02, 0.0)
        mus.addNewPathPoint("p1", m.getBodySet().get("tibia_r"), osim.Vec3(0.04, -0.05, 0.0))
        mus.addNewPathPoint("p2", m.getBodySet().get("patella_r"), osim.Vec3(0.005, 0.01, 0.0))
        m.addForce(mus)
        m.finalizeConnections()
    return m, m.initSystem()


def _assembled(m, s, values):
    """OpenSim's own way: set the independent coordinates ``values`` and let the
    assembler move the dependent ones (setValue with enforceConstraints on the
    last); positions realized."""
    cs = m.getCoordinateSet()
    names = list(values)
    for k, n in enumerate(names):
        cs.get(n).setValue(s, float(values[n]), k == len(names) - 1)
    m.realizePosition(s)
    return s


@_need(LEG39)
def test_crossed_coordinates_follow_couplers_and_skip_locks():
    """Crossed = the independent coordinates whose perturbation moves the path
    (checked numerically at random states, dependents set by OpenSim's assembler)."""
    m, s = _load(LEG39, patella_muscle=True)
    got = {mu: pf.crossed_coordinates(m, s, mu) for mu in
           ("bifemlh_r", "rect_fem_r", "vas_int_r", "med_gas_r", "soleus_r", "pat_lig", "psoas_r")}
    assert got["soleus_r"] == ("ankle_angle_r",)              # subtalar_angle_r is locked
    assert got["pat_lig"] == ("knee_angle_r",)                # only pat_angle/tx/ty_r between: all follow the knee
    assert got["med_gas_r"] == ("knee_angle_r", "ankle_angle_r")
    assert got["bifemlh_r"] == ("hip_angle_r", "knee_angle_r")
    independent = ("pelvis_tx", "pelvis_ty", "pelvis_tz", "hip_angle_r", "knee_angle_r", "ankle_angle_r")
    rng = np.random.default_rng(3)
    for _ in range(3):
        base = {"hip_angle_r": rng.uniform(-1, 1), "knee_angle_r": rng.uniform(-1.8, 0), "ankle_angle_r":
                rng.uniform(-0.6, 0.6), "pelvis_tx": 0.1, "pelvis_ty": 0.9, "pelvis_tz": -0.1}
        lengths = {}
        for c in (None,) + independent:
            _assembled(m, s, base if c is None else {**base, c: base[c] + 1e-4})
            lengths[c] = {mu: m.getMuscles().get(mu).getLength(s) for mu in got}
        for mu, crossed in got.items():
            moving = {c for c in independent if abs(lengths[c][mu] - lengths[None][mu]) > 1e-10}
            assert moving == set(crossed), (mu, moving, crossed)


@_need(LEG39)
def test_samples_are_assembled_states_and_speeds_give_opensims_moment_arms():
    """A sample's length is OpenSim's at the state its assembler makes from the
    independent coordinates (dependents on their couplers); lengthening-speed
    moment arms equal Muscle.computeMomentArm and the length's finite difference."""
    m, s = _load(LEG39)
    names = ["bifemlh_r", "rect_fem_r", "vas_int_r", "med_gas_r"]
    auto = pf.sample_paths(m, names, None, None, n=8, n_test=4, seed=5, state=s)
    solver = pf.sample_paths(m, names, None, None, n=8, n_test=4, seed=5, state=s, moment_arms="solver")
    cc = osim.CoordinateCouplerConstraint.safeDownCast(m.getConstraintSet().get("knee_tx_r"))
    for a, b in zip(auto, solver):
        np.testing.assert_array_equal(a.lmt, b.lmt)
        assert np.abs(a.r - b.r).max() <= 1e-14
        for q, lmt, r in list(zip(a.q, a.lmt, a.r))[:3]:
            vals = dict(zip(a.coordinates, q))
            mu = m.getMuscles().get(a.muscle)
            _assembled(m, s, vals)
            assert lmt == pytest.approx(mu.getLength(s), abs=1e-11)
            knee = m.getCoordinateSet().get("knee_angle_r").getValue(s)
            dep = m.getCoordinateSet().get("tib_tx_r").getValue(s)
            assert knee == pytest.approx(vals["knee_angle_r"], abs=1e-10)   # the assembler's tolerance
            assert dep == pytest.approx(cc.getFunction().calcValue(osim.Vector(1, knee)), abs=1e-12)
            for j, c in enumerate(a.coordinates):
                h = 1e-5
                lp = mu.getLength(_assembled(m, s, {**vals, c: vals[c] + h}))
                lm = mu.getLength(_assembled(m, s, {**vals, c: vals[c] - h}))
                assert r[j] == pytest.approx(-(lp - lm) / (2 * h), abs=1e-6)


@_need(LEG6)
def test_fits_meet_the_targets_against_fresh_opensim_points():
    """Three leg6dof9musc muscles (conditional and moving points, 1-2 coordinates)
    over the default box: the fitted polynomial against OpenSim at random points
    the fit never saw, lmt RMS <= 0.5 mm, moment-arm RMS <= 2 mm; the held-out
    statistics agree with them."""
    m, s = _load(LEG6)
    names = ["rect_fem_r", "med_gas_r", "vas_int_r"]
    fits, samples = pf.fit_muscle_paths(m, names, state=s, seed=1)
    cs = m.getCoordinateSet()
    rng = np.random.default_rng(11)
    for f in fits:
        assert f.stats["lmt_rms"] <= 0.5e-3 and max(f.stats["r_rms"].values()) <= 2e-3, f.stats
        lo = np.array([f.box[c][0] for c in f.coordinates])
        hi = np.array([f.box[c][1] for c in f.coordinates])
        q = lo + rng.random((40, len(lo))) * (hi - lo)
        mu = m.getMuscles().get(f.muscle)
        ref_l, ref_r = [], []
        for qq in q:
            for c, v in zip(f.coordinates, qq):
                cs.get(c).setValue(s, float(v), False)
            m.realizePosition(s)
            ref_l.append(mu.getLength(s))
            ref_r.append([mu.computeMomentArm(s, cs.get(c)) for c in f.coordinates])
        el = f.lmt(q) - ref_l
        er = f.moment_arms(q) - np.array(ref_r)
        assert math.sqrt(np.mean(el ** 2)) <= 0.5e-3 and np.sqrt(np.mean(er ** 2, axis=0)).max() <= 2e-3
        assert math.sqrt(np.mean(el ** 2)) <= 3 * f.stats["lmt_rms"] + 1e-6
        # the PolynomialPath it gives evaluates the same sum of monomials
        p = f.path()
        by_hand = [sum(c * np.prod(qq ** e) for c, e in zip(p.coefficients, p.exponents)) for qq in q[:5]]
        np.testing.assert_allclose(by_hand, f.lmt(q[:5]), rtol=1e-12)
        for c in f.coordinates:
            lo_c, hi_c = cs.get(c).getRangeMin(), cs.get(c).getRangeMax()
            assert f.box[c][1] - f.box[c][0] >= pf.DEFAULT_FRACTION * (hi_c - lo_c)


@_need(LEG6)
def test_conditional_jumps_are_opensims_own():
    """psoas_r's ConditionalPathPoint switches off at hip_flexion_r = 0.785398 inside
    the default box: OpenSim's length jumps there by 0.2 mm (the length change
    across it less the moment arms' trapezoid); a switch outside the box is not
    listed."""
    m, s = _load(LEG6)
    box = pf.default_box(m, ["hip_flexion_r", "knee_angle_r"])
    [psoas] = pf.conditional_jumps(m, "psoas_r", box, n=4, state=s)
    assert psoas["coordinate"] == "hip_flexion_r" and psoas["at"] == pytest.approx(0.785398)
    cs = m.getCoordinateSet()
    hip, mu = cs.get("hip_flexion_r"), m.getMuscles().get("psoas_r")
    side = []
    for q in (0.785398 - 0.01, 0.785398 + 0.01):
        hip.setValue(s, q, False)
        m.realizePosition(s)
        side.append((mu.getLength(s), mu.computeMomentArm(s, hip)))
    (l0, r0), (l1, r1) = side
    assert psoas["jump_max"] == pytest.approx(abs(l1 - l0 + (r0 + r1) * 0.01), abs=2e-5)
    assert psoas["jump_max"] > 1e-4 and psoas["jump_rms"] == pytest.approx(psoas["jump_max"])
    assert pf.conditional_jumps(m, "psoas_r", {"hip_flexion_r": (-1.0, 0.7)}, state=s) == []


@_need(ARM26)
def test_wrapping_jumps_are_found_and_left_out():
    """arm26's BIClong jumps between r_shoulder_elev 0.3 and 0.8 (tests/test_osim_import.py):
    partners disagree by more than 1 mm there; TRIlat (elbow only) has none."""
    m, s = _load(ARM26)
    box = {"r_shoulder_elev": (0.3, 0.8), "r_elbow_flex": (0.0, 0.5)}
    big, tri = pf.sample_paths(m, ["BIClong", "TRIlat"], None, box, n=256, seed=0, state=s)
    assert big.glitches and all(g["mismatch"] > pf.GLITCH_TOL for g in big.glitches)
    assert (~big.keep).sum() + (~big.keep_test).sum() == len(big.glitches)
    assert all(0.3 <= g["between"][0] <= 0.8 for g in big.glitches if g["coordinate"] == "r_shoulder_elev")
    assert not tri.glitches and tri.keep.all()
    f = pf.fit_path(big, 4)
    assert f.stats["dropped"] == (~big.keep).sum() and f.degree == 4


@_need(IK, GAIT10)
def test_box_from_motion_converts_only_rotational_columns():
    m, _ = _load(GAIT10)
    kinds = pf.coordinate_kinds(m)
    assert kinds["pelvis_tx"] == "translational" and kinds["knee_angle_r"] == "rotational"
    box = pf.box_from_motion(IK, {c: kinds[c] for c in ("knee_angle_r", "pelvis_tx")})
    rows = [ln.split() for ln in IK.read_text().split("endheader")[1].strip().splitlines()]
    col = {name: k for k, name in enumerate(rows[0])}
    data = np.array(rows[1:], dtype=float)
    knee = np.radians(data[:, col["knee_angle_r"]])
    assert box["knee_angle_r"] == pytest.approx((knee.min() - math.radians(10), knee.max() + math.radians(10)))
    tx = data[:, col["pelvis_tx"]]
    assert box["pelvis_tx"] == pytest.approx((tx.min() - pf.MOTION_MARGIN_M, tx.max() + pf.MOTION_MARGIN_M))
    with pytest.raises(pf.PathFitError, match=r"no column for coordinate 'hip_adduction_r'"):
        pf.box_from_motion(IK, {"hip_adduction_r": "rotational"})


@_need(LEG39)
def test_default_box_and_bad_input_are_one_line_errors():
    m, s = _load(LEG39)
    box = pf.default_box(m, ["knee_angle_r", "pelvis_tx"], fraction=0.6)
    lo, hi = box["knee_angle_r"]                            # range -2.0944 to 0.17453, default 0
    assert hi == pytest.approx(0.17453293, abs=1e-8)            # the range's end: no margin past it
    assert hi - lo == pytest.approx(0.6 * (0.17453293 + 2.0943951) + pf.BOX_MARGIN, abs=1e-6)
    assert box["pelvis_tx"] == pytest.approx((-0.6 - pf.BOX_MARGIN_M, 0.6 + pf.BOX_MARGIN_M))
    cases = [
        (lambda: pf.crossed_coordinates(m, s, "nope"), r"^no muscle named 'nope' in .* \(muscles: bifemlh_r, "),
        (lambda: pf.sample_paths(m, ["soleus_r"], ["subtalar_angle_r"]),
         r"^soleus_r: 'subtalar_angle_r' is not an independent, unlocked coordinate of "),
        (lambda: pf.sample_paths(m, ["vas_int_r"], ["tib_tx_r"]), r"'tib_tx_r' is not an independent"),
        (lambda: pf.sample_paths(m, ["vas_int_r"], None, {"knee_angle_r": (1.0, 0.0)}),
         r"^box: knee_angle_r = \(1.0, 0.0\) needs finite lo < hi$"),
        (lambda: pf.default_box(m, ["knee_angle_r"], fraction=1.5), r"^fraction must be in \(0, 1\]"),
        (lambda: pf.sample_paths(m, ["vas_int_r"], moment_arms="fd"), r"^moment_arms must be 'auto' or 'solver'"),
    ]
    for call, pattern in cases:
        with pytest.raises(pf.PathFitError, match=pattern) as exc:
            call()
        assert "\n" not in str(exc.value)
    [smp] = pf.sample_paths(m, ["vas_int_r"], None, None, n=16, n_test=8, state=s)
    with pytest.raises(pf.PathFitError, match=r"^degree must be an integer 1-10, got 11$"):
        pf.fit_path(smp, 11)
    seen = []
    pf.sample_paths(m, ["vas_int_r", "soleus_r"], None, None, n=16, n_test=8, state=s,
                    progress=lambda done, total, msg: seen.append((done, total)))
    assert len(seen) == 2 and seen[-1][0] == seen[-1][1] and seen[0][0] < seen[1][0]
