"""The built-in arm26 (imported from OpenSim's arm26.osim) against OpenSim 4.6's own numbers.

No opensim needed: the references are the CSV files of
``shared/opensim/reference-4.6`` (its README says how each was made), and the model is
the committed ``nmsim/models/builtin/arm26.toml``.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from nmsim.cli.main import cli
from nmsim.errors import ModelFileError
from nmsim.models.loader import builtin_text, load_model, model_from_dict, model_from_text, model_to_dict, model_to_toml

REF = Path("/work/shared/opensim/reference-4.6")
ARM26 = Path("/work/shared/opensim/arm26")
MUSCLES = ("TRIlong", "TRIlat", "TRImed", "BIClong", "BICshort", "BRA")
#: m, what the README's checks and the fit give room for (lengths) and what the
#: polynomials reach over the fit box (moment arms).
LMT_TOL, R_TOL = 0.3e-3, 1.5e-3

needs_ref = pytest.mark.skipif(not REF.is_dir(), reason="shared/opensim/reference-4.6 is not on this machine")


def _csv(name):
    return np.genfromtxt(REF / name, delimiter=",", names=True)


@pytest.fixture(scope="module")
def arm26():
    return load_model("arm26")


def test_structure(arm26):
    assert arm26.joint_names == ("r_shoulder_elev", "r_elbow_flex")
    assert arm26.muscle_names == MUSCLES
    assert set(arm26.families) == {"thelen2003"}
    assert arm26.warnings == ()
    # the two axes are 6.5 degrees apart, the elbow is 12.3 mm off the shoulder's plane
    a0, a1 = (np.asarray(j.axis) for j in arm26.joints)
    assert math.degrees(math.acos(a0 @ a1)) == pytest.approx(6.5, abs=0.05)
    assert arm26.joints[1].origin[2] == pytest.approx(-0.0123)
    # every Thelen2003 property is written in the file, none left to a default
    from nmsim.muscle.families import FAMILIES
    d = tomllib.loads(builtin_text("arm26"))
    for m in d["muscles"]:
        assert set(FAMILIES["thelen2003"].parameters) <= set(m)


@needs_ref
def test_dynamics_match_opensim(arm26):
    t = _csv("arm26_dynamics.csv")
    assert len(t) == 50
    for r in t:
        q = [r["q_shoulder"], r["q_elbow"]]
        M_ref = np.array([[r["M11"], r["M12"]], [r["M12"], r["M22"]]])
        M = arm26.mass_matrix(q)
        assert np.abs(M - M_ref).max() <= 1e-9 * np.abs(M_ref).max()
        tau_ref = np.array([r["tau_shoulder"], r["tau_elbow"]])
        tau = arm26.inverse_dynamics(q, [r["qd_shoulder"], r["qd_elbow"]], [r["qdd_shoulder"], r["qdd_elbow"]])
        assert np.abs(tau - tau_ref).max() <= 1e-9 * np.abs(tau_ref).max()


@needs_ref
def test_paths_match_opensim(arm26):
    p = _csv("arm26_paths.csv")
    p = p[p["glitch"] == 0]
    assert len(p) == 225                      # the README: no glitch in this box
    Q = np.stack([p["q_shoulder"], p["q_elbow"]], axis=1)
    L, R = arm26.musculotendon_lengths(Q), arm26.moment_arms(Q)
    for k, n in enumerate(MUSCLES):
        assert np.abs(L[:, k] - p[f"{n}_lmt"]).max() <= LMT_TOL, n
        # OpenSim's sign is nmsim's: r = -d lmt/dq
        assert np.abs(R[:, 0, k] - p[f"{n}_r_shoulder"]).max() <= R_TOL, n
        assert np.abs(R[:, 1, k] - p[f"{n}_r_elbow"]).max() <= R_TOL, n


def _ik_motion():
    lines = (ARM26 / "arm26_InverseKinematics.mot").read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if line.split()[:1] == ["time"])
    a = np.array([[float(x) for x in line.split()] for line in lines[k + 1:] if line.strip()])
    assert any("inDegrees=yes" in line for line in lines[:k])
    return np.radians(a[:, 1:3])


@needs_ref
def test_path_box_covers_the_reference_motions(arm26):
    f = _csv("arm26_forward.csv")
    for Q in (_ik_motion(), np.stack([f["q_shoulder"], f["q_elbow"]], axis=1)):
        assert np.all(Q >= arm26.path_box[:, 0]) and np.all(Q <= arm26.path_box[:, 1])
    assert f["q_elbow"].max() > arm26.joints[1].range[1]        # past the nominal range, still in the box


def test_provenance_and_residuals(arm26):
    prov = arm26.provenance
    assert prov["source"] == "arm26.osim" and len(prov["source_sha256"]) == 64
    assert prov["opensim_version"].startswith("version 4.6")
    assert [f["muscle"] for f in prov["fits"]] == list(MUSCLES)
    for f in prov["fits"]:
        assert f["lmt_max"] <= 0.2e-3 and max(f["r_max"].values()) <= 1.5e-3
    if (ARM26 / "arm26.osim").is_file():
        import hashlib
        assert hashlib.sha256((ARM26 / "arm26.osim").read_bytes()).hexdigest() == prov["source_sha256"]


def test_path_box_and_provenance_round_trip(arm26):
    m2 = model_from_text(model_to_toml(arm26))
    np.testing.assert_array_equal(m2.path_box, arm26.path_box)
    assert model_to_dict(m2) == model_to_dict(arm26)
    m3 = arm26.replace(name="arm26b")
    np.testing.assert_array_equal(m3.path_box, arm26.path_box)
    assert model_to_dict(m3)["provenance"] == model_to_dict(arm26)["provenance"]
    assert not arm26.path_box.flags.writeable
    with pytest.raises(TypeError):
        arm26.provenance["source"] = "x"


def test_path_box_defaults_to_infinite():
    m = load_model("arm3")
    assert m.path_box.shape == (3, 2)
    assert np.all(m.path_box[:, 0] == -np.inf) and np.all(m.path_box[:, 1] == np.inf)
    assert "path_box" not in model_to_dict(m) and m.provenance is None


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["path_box"].update(r_elbow=[0.0, 1.0]),
     "path_box: no joint named 'r_elbow' (did you mean 'r_elbow_flex'?)"),
    (lambda d: d["path_box"].update(r_elbow_flex=[1.0, 0.5]),
     "path_box.r_elbow_flex: must be [lo, hi] with lo < hi (rad), got [1.0, 0.5]"),
    (lambda d: d["path_box"].update(r_elbow_flex=[0.0]),
     "path_box.r_elbow_flex: must have exactly 2 items, got 1"),
    (lambda d: d["provenance"].update(sorce="x"),
     "provenance: unknown field 'sorce' (did you mean 'source'?)"),
    (lambda d: d["provenance"].update(source_sha256="abc"),
     "provenance.source_sha256: must be a sha256 in 64 lower-case hex digits, got string 'abc'"),
    (lambda d: d["provenance"]["fits"][0].update(muscle="TRIlng"),
     "provenance.fits[0].muscle: no muscle named 'TRIlng' (did you mean 'TRIlong'?)"),
])
def test_schema_rejects_bad_tables(arm26, edit, message):
    d = model_to_dict(arm26)
    edit(d)
    with pytest.raises(ModelFileError) as exc:
        model_from_dict(d, origin="arm.toml")
    assert str(exc.value) == f"arm.toml: {message}"


def test_check_command_accepts_it():
    res = CliRunner().invoke(cli, ["model", "check", "--strict", "arm26"])
    assert res.exit_code == 0, res.output
    assert "model 'arm26'" in res.output and "path_box" in res.output and "thelen2003" in res.output


def test_replace_sets_and_removes_the_path_box():
    """Model.replace(path_box=...) merges joints into the box (validated like a file's), None removes it."""
    arm26 = load_model("arm26")
    wider = arm26.replace(path_box={"r_elbow_flex": (-0.1, 2.6)})
    np.testing.assert_array_equal(wider.path_box, [[-0.95, 0.5], [-0.1, 2.6]])
    assert np.all(np.isinf(arm26.replace(path_box=None).path_box))
    with pytest.raises(ModelFileError, match="path_box"):
        arm26.replace(path_box={"elbow": (0.0, 1.0)})      # no such joint
    with pytest.raises(ModelFileError, match="path_box"):
        arm26.replace(path_box={"r_elbow_flex": (1.0, 0.0)})   # lo >= hi
