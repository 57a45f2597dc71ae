"""The passive generalized-force elements (nmsim.skeleton.forces) against OpenSim 4.6 run
live: the laws at random states, the importer's unit conversion, a forward run whose
motion they change, and the controllers' and static optimization's share of the torque."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from nmsim.errors import ModelFileError
from nmsim.skeleton import forces as fe

osim = pytest.importorskip("opensim")

MODELS = Path(os.environ.get("NMSIM_OPENSIM_MODELS", "/work/shared/opensim/models"))
SPRING_MODEL = MODELS / "Gait10dof18musc" / "subject01_metabolics_spring.osim"
ARM26 = MODELS / "Arm26" / "arm26.osim"


def _need(path):
    if not path.is_file():
        pytest.skip(f"{path} is not on this machine")


def _arm26_with_elements(tmp_path, limit=True, spring=True) -> Path:
    """arm26 with a CoordinateLimitForce on the elbow whose lower limit (10 deg) is above
    the default pose (so it pushes from the start) and a SpringGeneralizedForce on the
    shoulder, written as a new .osim."""
    osim.Logger.setLevelString("error")
    model = osim.Model(str(ARM26))
    if limit:
        clf = osim.CoordinateLimitForce("r_elbow_flex", 120.0, 0.5, 10.0, 0.8, 0.02, 4.0, False)
        clf.setName("elbow_limit")
        model.addForce(clf)
    if spring:
        sp = osim.SpringGeneralizedForce("r_shoulder_elev")
        sp.setName("shoulder_spring")
        sp.setStiffness(6.0)
        sp.setRestLength(0.4)
        sp.setViscosity(0.3)
        model.addForce(sp)
    out = tmp_path / f"arm26_elements_{int(limit)}{int(spring)}.osim"
    model.printToXML(str(out))
    return out


def _opensim_element_force(model, state, name, coord, q, qd):
    c = model.getCoordinateSet().get(coord)
    c.setValue(state, q, False)
    c.setSpeedValue(state, qd)
    model.realizeDynamics(state)
    return model.getForceSet().get(name).getRecordValues(state).get(0)


def test_coordinate_limit_law_and_units_against_opensim():
    """The imported AnkleLimitSpringDamper of Gait10dof18musc's spring model (OpenSim's
    properties in N m/deg and deg, converted to SI) gives OpenSim's force to 1e-12 of its
    scale at 400 random states, a third of them inside each limit's transition zone."""
    from nmsim.io.osim_import import import_osim

    _need(SPRING_MODEL)
    d = import_osim(SPRING_MODEL)
    [f] = d["forces"]
    assert f["type"] == "coordinate_limit" and f["coordinate"] == "ankle_angle_r"
    assert f["upper_limit"] == pytest.approx(math.radians(5.0)) and f["upper_stiffness"] == pytest.approx(10 * 180 / math.pi)
    p = [f[k] for k in fe.FORCE_PARAMETERS["coordinate_limit"]]
    model = osim.Model(str(SPRING_MODEL))
    state = model.initSystem()
    rng = np.random.default_rng(4)
    lo, hi, t = f["lower_limit"], f["upper_limit"], f["transition"]
    qs = np.concatenate([rng.uniform(lo - 3 * t, hi + 3 * t, 134), rng.uniform(hi, hi + t, 133),
                         rng.uniform(lo - t, lo, 133)])
    worst, scale = 0.0, 0.0
    for q in qs:
        qd = rng.uniform(-5, 5)
        ref = _opensim_element_force(model, state, f["name"], "ankle_angle_r", q, qd)
        got = fe.coordinate_limit_force(q, qd, *p)
        worst, scale = max(worst, abs(got - ref)), max(scale, abs(ref))
    assert scale > 10.0                    # the states do reach into the limits
    assert worst <= 1e-12 * scale, (worst, scale)


def test_spring_law_against_opensim(tmp_path):
    """SpringGeneralizedForce: nmsim's law equals OpenSim's at 100 random states."""
    _need(ARM26)
    path = _arm26_with_elements(tmp_path, limit=False)
    model = osim.Model(str(path))
    state = model.initSystem()
    rng = np.random.default_rng(5)
    for _ in range(100):
        q, qd = rng.uniform(-1.5, 2.5), rng.uniform(-4, 4)
        ref = _opensim_element_force(model, state, "shoulder_spring", "r_shoulder_elev", q, qd)
        assert fe.spring_force(q, qd, 6.0, 0.4, 0.3) == pytest.approx(ref, rel=1e-13, abs=1e-13)


def test_forward_run_with_elements_against_opensim(tmp_path):
    """arm26 with an elbow limit force and a shoulder spring, imported, in a 0.2-s forward run
    at excitation 0.05. What the elements change (the run with them less the run without)
    is OpenSim's Manager's to 5 % + 0.5 mrad on each coordinate, and it is large (> 20 mrad);
    the run with them ends within the issue's 0.01 rad of OpenSim's (the rest is arm26's
    path fits, common to both runs)."""
    import nmsim
    from nmsim.io.osim_import import import_osim
    from nmsim.models.loader import model_from_dict
    from oracles.opensim_forward import opensim_forward

    _need(ARM26)
    path = _arm26_with_elements(tmp_path)
    d = import_osim(path)
    assert [f["name"] for f in d["forces"]] == ["elbow_limit", "shoulder_spring"]
    m = model_from_dict(d)
    names = m.coordinate_names
    ref_with, _, _ = opensim_forward(path, 0.05, 0.2)
    ref_bare, _, _ = opensim_forward(ARM26, 0.05, 0.2)
    end = nmsim.forward(m, excitation=0.05, duration=0.2).q.isel(time=-1).values
    bare = nmsim.forward(m.replace(forces=None), excitation=0.05, duration=0.2).q.isel(time=-1).values
    for k, n in enumerate(names):
        change, ref_change = float(end[k] - bare[k]), ref_with[n] - ref_bare[n]
        assert abs(change - ref_change) <= 0.05 * abs(ref_change) + 5e-4, (n, change, ref_change)
        assert abs(float(end[k]) - ref_with[n]) <= 0.01, n
    assert max(abs(ref_with[n] - ref_bare[n]) for n in names) > 20e-3


def test_static_optimization_gives_the_muscles_the_torque_less_the_elements(tmp_path):
    """SO's torque_des is inverse dynamics less the elements' generalized forces at each
    frame (nmsim's ID and the laws computed apart in Python), and its muscles meet it."""
    import nmsim
    from nmsim.io.osim_import import import_osim
    from nmsim.models.loader import model_from_dict

    _need(ARM26)
    m = model_from_dict(import_osim(_arm26_with_elements(tmp_path)))
    t = np.linspace(0.0, 1.0, 101)
    q = np.stack([0.3 + 0.2 * np.sin(2 * t), 0.12 + 0.5 * t ** 2], axis=1)   # the elbow starts in its limit
    motion = tmp_path / "motion.csv"
    np.savetxt(motion, np.column_stack([t, q]), delimiter=",", comments="",
               header="time," + ",".join(m.coordinate_names))
    ds = nmsim.static_optimization(m, motion, cutoff_hz=None)
    qv, qdv = ds.q.values, ds.qdot.values
    ref = np.array([m.inverse_dynamics(a, b, c) - m.generalized_forces(a, b)
                    for a, b, c in zip(qv, qdv, ds.qddot.values)])
    elements = np.array([m.generalized_forces(a, b) for a, b in zip(qv, qdv)])
    assert np.abs(elements[:, 1]).max() > 0.05          # the elbow limit acts in these frames
    np.testing.assert_allclose(ds.torque_des.values, ref, rtol=1e-9, atol=1e-9)
    ok = ds.qp_status.values == 0
    assert ok.mean() > 0.9
    np.testing.assert_allclose(ds.torque.values[ok], ref[ok], rtol=1e-6, atol=1e-6)


def test_model_file_checks():
    """A force on a coupled, locked or unknown coordinate, an unknown type or a bad
    transition is one line naming it."""
    import nmsim
    from nmsim.models.loader import model_from_dict, model_to_dict

    d = model_to_dict(nmsim.load_model("arm26"))
    good = {"name": "s", "type": "spring", "coordinate": "r_elbow_flex", "stiffness": 1.0, "rest_value": 0.0,
            "viscosity": 0.0}
    from nmsim.models.schema import _FORCE_TYPES

    assert _FORCE_TYPES == fe.FORCE_TYPES + fe.PATH_FORCE_TYPES     # the schema's types are the laws'
    m = model_from_dict({**d, "forces": [good]})
    assert m.generalized_forces([0.0, 0.5], [0.0, 0.0]) == pytest.approx([0.0, -0.5])
    for bad, words in (({"coordinate": "elbow"}, "no coordinate named 'elbow'"),
                       ({"type": "damper"}, r"forces\[0\].type: must be one of 'coordinate_limit', 'spring'"),
                       ({"stiffness": float("nan")}, "stiffness")):
        with pytest.raises(ModelFileError, match=words):
            model_from_dict({**d, "forces": [{**good, **bad}]})
    lim = {"name": "l", "type": "coordinate_limit", "coordinate": "r_elbow_flex", "upper_stiffness": 1.0,
           "upper_limit": 1.0, "lower_stiffness": 1.0, "lower_limit": 0.0, "damping": 0.0, "transition": 0.0}
    with pytest.raises(ModelFileError, match="transition"):
        model_from_dict({**d, "forces": [lim]})
    with pytest.raises(ModelFileError, match="above upper_limit"):
        model_from_dict({**d, "forces": [{**lim, "transition": 0.1, "lower_limit": 2.0}]})
