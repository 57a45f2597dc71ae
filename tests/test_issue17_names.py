"""Issue 17, items 11 (part), 17 and 22 (part): names, not positions.

- a summary names its joints and reports every joint; no joint is taken for an
  "elbow" or a "shoulder" by its index (a one-joint model reported its only
  joint twice, once as the shoulder);
- only the paper's model gets the paper's motion (16) by default;
- a criterion without an equation number (activation-squared, a
  UserCriterion) is recorded by its name, in every result;
- ``alpha`` is recorded only for the criterion that has one, (21).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import xarray as xr

import nmsim
from nmsim.analysis.summary import batch_member, summarize, summary_lines
from nmsim.control import trajectory as trj
from nmsim.models.loader import model_from_text, model_to_toml

D = 0.02


# --------------------------------------------------------------- summary: joints by name
def _one_run(joints, errors_rad) -> xr.Dataset:
    """A 5-tick, one-muscle result whose joint ``j`` has the peak error ``errors_rad[j]``."""
    n, nj = 5, len(joints)
    t = np.arange(n) * 0.01
    q = np.zeros((n, nj))
    q_des = np.zeros((n, nj))
    for j, e in enumerate(errors_rad):
        q_des[1 + j % (n - 1), j] = -e if j % 2 else e
    tm = ("time", "muscle")
    ones = np.ones((n, 1))
    data = {"q": (("time", "joint"), q), "q_des": (("time", "joint"), q_des),
            "force_des": (tm, 5 * ones), "force_min": (tm, 0 * ones), "force_max": (tm, 10 * ones),
            "activation": (tm, 0.5 * ones), "qp_status": (("time",), np.zeros(n, dtype=np.int8))}
    return xr.Dataset(data, coords={"time": t, "joint": list(joints), "muscle": ["m1"]},
                      attrs={"criterion": "27", "run_status": "completed",
                             "model": '[[muscles]]\nname = "m1"\nfo = 100.0\n'})


def test_one_joint_model_has_no_shoulder_error():
    """Item 22: the only joint of a one-joint model is its elbow, not also its shoulder."""
    s = summarize(_one_run(["elbow"], [0.1]))
    assert s["peak_error_deg"] == {"elbow": pytest.approx(math.degrees(0.1))}
    assert s["peak_elbow_error_deg"] == pytest.approx(math.degrees(0.1))
    assert "peak_shoulder_error_deg" not in s
    # a one-joint model whose joint is not called elbow has neither key
    s = summarize(_one_run(["knee"], [0.1]))
    assert s["peak_error_deg"] == {"knee": pytest.approx(math.degrees(0.1))}
    assert not {"peak_elbow_error_deg", "peak_shoulder_error_deg"} & set(s)


def test_every_joint_is_reported_by_name():
    errors = [0.01, 0.3, 0.02]
    s = summarize(_one_run(["hip", "knee", "ankle"], errors))
    assert list(s["peak_error_deg"]) == ["hip", "knee", "ankle"]
    assert s["peak_error_deg"] == {j: pytest.approx(math.degrees(e)) for j, e in zip(["hip", "knee", "ankle"], errors)}
    assert not {"peak_elbow_error_deg", "peak_shoulder_error_deg"} & set(s)
    json.dumps(s)
    # the table names the worst joint instead of calling joint 1 an elbow
    header, line = summary_lines({"27": s})
    assert "peak err (deg)" in header and "elbow" not in header
    assert f"{math.degrees(0.3):.2f} knee" in line


def test_batch_table_has_a_column_per_joint():
    one = _one_run(["hip", "knee"], [0.05, 0.2])
    one.attrs = {}
    ds = xr.concat([one, one], dim="run").assign_coords(
        run=np.arange(2), criterion=("run", ["27", "activation-squared"]),
        run_status=("run", ["completed", "completed"]))
    ds.attrs["model"] = '[[muscles]]\nname = "m1"\nfo = 100.0\n'
    table = summarize(ds)
    assert table.loc[0, "peak_hip_error_deg"] == pytest.approx(math.degrees(0.05))
    assert table.loc[1, "peak_knee_error_deg"] == pytest.approx(math.degrees(0.2))
    assert "peak_elbow_error_deg" not in table.columns
    assert table["criterion"].tolist() == [27, "activation-squared"]


def test_arm3_summary_reports_its_three_joints():
    ds = nmsim.simulate("arm3", criterion=27, duration=0.05, kf=40.0)
    s = summarize(ds)
    want = np.degrees(np.abs(ds.q_des.values - ds.q.values).max(axis=0))
    assert list(s["peak_error_deg"]) == ["shoulder", "elbow", "wrist"]
    np.testing.assert_allclose(list(s["peak_error_deg"].values()), want, rtol=1e-12)
    assert s["peak_elbow_error_deg"] == s["peak_error_deg"]["elbow"]
    assert s["peak_shoulder_error_deg"] == s["peak_error_deg"]["shoulder"]


# --------------------------------------------------------------- the default motion
def _renamed_paper_model(name="my_arm"):
    base = nmsim.load_model("rengifo2010")
    return model_from_text(model_to_toml(base).replace('name = "rengifo2010"', f'name = "{name}"', 1),
                           origin=f"rengifo2010 renamed {name}")


def test_only_the_papers_model_gets_the_papers_motion():
    paper = trj.default_trajectory(nmsim.load_model("rengifo2010"))
    assert isinstance(paper, trj.PaperTrajectory) and paper.tm == 3.0
    assert trj.default_trajectory(nmsim.load_model("arm3")) is trj.BUILTIN_MOTIONS["arm3"]
    for model in (nmsim.load_model("arm26"), _renamed_paper_model()):
        assert model.n_joints == 2 and model.name != "rengifo2010"
        with pytest.raises(ValueError, match=rf"model '{model.name}' has no default motion.*give a trajectory"):
            trj.default_trajectory(model)
        # asking for (16) by its tm is asking for a motion: it is given
        assert trj.default_trajectory(model, tm=2.0) == trj.PaperTrajectory(tm=2.0)
    with pytest.raises(ValueError, match="tm sets the paper's two-joint motion"):
        trj.default_trajectory(nmsim.load_model("arm3"), tm=2.0)


def test_simulate_without_a_motion_is_refused_before_any_run():
    from nmsim.simulation.batch import simulate_batch

    with pytest.raises(ValueError, match="'arm26' has no default motion"):
        nmsim.simulate("arm26", criterion=27, duration=D)
    with pytest.raises(ValueError, match="'arm26' has no default motion"):
        simulate_batch([{"criterion": 27}], model="arm26", duration=D)


# --------------------------------------------------------------- the criterion's name
def _user_criterion():
    from nmsim.control.force_sharing import criteria as cr

    @cr.criterion_terms
    def unit_weights(params, state, w, c, lb, ub):
        for i in range(w.shape[0]):
            w[i] = 1.0
            c[i] = 0.0
            lb[i] = 0.0
            ub[i] = np.inf

    return cr.UserCriterion("unit-weights", unit_weights)


def test_unnumbered_criteria_are_recorded_by_name():
    from nmsim.plots.closed_loop import _default_labels

    for crit, name in (("activation-squared", "activation-squared"), (_user_criterion(), "unit-weights")):
        ds = nmsim.simulate(criterion=crit, duration=D)
        assert ds.attrs["criterion"] == name and ds.attrs["criterion_name"] == name
        assert ds.attrs["title"] == f"nmsim closed-loop run, criterion {name}, model rengifo2010"
        assert summarize(ds)["criterion"] == name
        assert _default_labels([ds]) == [f"criterion {name}"]
    ds = nmsim.simulate(criterion=27, duration=D)
    assert ds.attrs["title"] == "nmsim closed-loop run, criterion (27), model rengifo2010"
    assert _default_labels([ds]) == ["criterion (27)"]


def test_batch_and_track_record_the_name():
    from nmsim.simulation.batch import simulate_batch

    batch = simulate_batch([{"criterion": "activation-squared"}, {"criterion": 27}], duration=D)
    assert batch.criterion.values.tolist() == ["activation-squared", "27"]
    assert batch_member(batch, 0).attrs["criterion"] == "activation-squared"
    assert summarize(batch)["criterion"].tolist() == ["activation-squared", 27]

    t = np.linspace(0.0, 0.1, 21)
    motion = nmsim.SampledTrajectory(t, np.stack([0 * t, 0.2 + 0.5 * t], -1))
    ds = nmsim.track("rengifo2010", motion, t_end=D)   # track's default criterion: activation-squared
    assert ds.attrs["criterion"] == "activation-squared"
    assert summarize(ds)["criterion"] == "activation-squared"


def test_static_optimization_records_the_name():
    t = np.linspace(0.0, 0.1, 21)
    motion = nmsim.SampledTrajectory(t, np.stack([0 * t, 0.2 + 0.5 * t], -1))
    ds = nmsim.static_optimization("rengifo2010", motion, t_end=D)
    assert ds.attrs["criterion"] == "activation-squared" == ds.attrs["criterion_name"]


# --------------------------------------------------------------- alpha only where it applies
@pytest.mark.parametrize("criterion", [20, 25, 27, "activation-squared"])
def test_alpha_is_not_recorded_for_criteria_without_one(criterion):
    from nmsim.simulation.settings import make_settings

    settings = json.loads(make_settings(2, criterion=criterion, duration=D).to_json())
    assert "alpha" not in settings
    assert "alpha" not in settings["criterion"]


def test_alpha_is_recorded_for_criterion_21():
    from nmsim.simulation.settings import make_settings

    settings = json.loads(make_settings(2, criterion=21, alpha=0.2, duration=D).to_json())
    assert settings["alpha"] == 0.2 and settings["criterion"]["alpha"] == 0.2
    ds = nmsim.simulate(criterion=27, duration=D)
    assert "alpha" not in json.loads(ds.attrs["settings"])
