"""Model files, format 2 and format 1 converted: arm3, rengifo2010 against the old
model, round trips, malformed files, plausibility warnings, fuzzing."""

from __future__ import annotations

import copy
import itertools
import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nmsim.errors import ModelFileError
from nmsim.models.loader import (BUILTIN_MODELS, builtin_text, format1_to_format2,
                                    load_model, model_from_dict, model_from_text,
                                    model_to_dict, model_to_toml)
from nmsim.models.model import ConstantPath, Model, PolynomialPath
from nmsim.models.plausibility import plausibility_warnings

ARM3_TEXT = builtin_text("arm3")
ARM3 = tomllib.loads(ARM3_TEXT)
RENGIFO_TEXT = builtin_text("rengifo2010")

#: The reaching motion the lead plans for arm3 (rad): shoulder, elbow, wrist.
MOTION_BOX = {"shoulder": (0.0, 0.6), "elbow": (0.3, 1.4), "wrist": (0.0, 0.3)}


def arm3_dict() -> dict:
    return copy.deepcopy(ARM3)


def needs_chain():
    return pytest.importorskip("nmsim.skeleton.chain",
                               reason="nmsim.skeleton.chain (the revolute-tree dynamics) is "
                                      "not written yet")


def numbers(model: Model) -> dict:
    """Every number of a model, as arrays keyed by a readable path."""
    out = {"gravity": model.gravity}
    for s in model.segments:
        out |= {f"{s.name}.mass": np.array(s.mass), f"{s.name}.com": s.com,
                f"{s.name}.inertia": s.inertia}
    for j in model.joints:
        out |= {f"{j.name}.{k}": np.asarray(getattr(j, k))
                for k in ("origin", "orientation", "axis", "q_rest", "range")}
    for m in model.muscles:
        out |= {f"{m.name}.{k}": np.array(v) for k, v in m.params.items()}
        p = m.path
        if p.type == "constant":
            out |= {f"{m.name}.r.{k}": np.array(v) for k, v in p.moment_arms.items()}
            out[f"{m.name}.lmt_rest"] = np.array(p.lmt_rest)
        else:
            out |= {f"{m.name}.exponents": p.exponents, f"{m.name}.coefficients": p.coefficients}
    return out


def assert_same_numbers(a: Model, b: Model) -> None:
    assert (a.name, a.segment_names, a.joint_names, a.muscle_names) == \
           (b.name, b.segment_names, b.joint_names, b.muscle_names)
    assert [j.parent for j in a.joints] == [j.parent for j in b.joints]
    assert [m.family for m in a.muscles] == [m.family for m in b.muscles]
    na, nb = numbers(a), numbers(b)
    assert na.keys() == nb.keys()
    for k in na:
        np.testing.assert_array_equal(na[k], nb[k], err_msg=k)   # exact, not approximate


# --------------------------------------------------------------------------- built-ins

def test_builtin_names():
    assert BUILTIN_MODELS == ("arm26", "arm3", "gait10dof18musc", "rengifo2010")


def test_builtin_text_unknown_lists_available():
    with pytest.raises(ModelFileError, match=r"'nope': no such built-in model \(available: arm26, arm3, "
                                             r"gait10dof18musc, rengifo2010\)"):
        builtin_text("nope")


def test_arm3_loads_as_format_2():
    m = load_model("arm3")
    assert isinstance(m, Model)
    assert (m.path, m.file_format, m.angle_reference, m.source) == ("builtin:arm3", 2, "", ARM3_TEXT)
    assert m.warnings == ()
    assert m.joint_names == ("shoulder", "elbow", "wrist")
    assert m.segment_names == ("upper_arm", "forearm", "hand")
    assert [j.parent for j in m.joints] == ["ground", "upper_arm", "forearm"]
    np.testing.assert_array_equal(m.gravity, [0.0, -9.81, 0.0])
    # Winter (2009) Table 4.1 for 75 kg
    np.testing.assert_allclose([s.mass for s in m.segments], [0.028 * 75, 0.016 * 75, 0.006 * 75])
    assert m.n_muscles >= 8
    assert set(m.families) == {"rengifo2010"}
    assert all(isinstance(mus.path, PolynomialPath) for mus in m.muscles)
    crossing = [len(mus.path.coordinates) for mus in m.muscles]
    assert crossing.count(2) >= 2          # bi-articular muscles


def test_arm3_dict_is_the_file():
    """The file holds exactly the numbers of the model (no hidden defaults)."""
    assert model_to_dict(load_model("arm3")) == ARM3


def test_arm3_rest_tendon_at_slack_fiber_at_optimal_length():
    m = load_model("arm3")
    lmt = m.musculotendon_lengths(m.q_rest)
    excess = lmt - (m.lo + m.ls)
    assert np.all(excess >= -1e-12) and np.all(excess <= 1e-4 + 1e-12), excess  # 0 - 0.1 mm


def test_arm3_fibers_stay_in_range_over_the_reaching_motion():
    m = load_model("arm3")
    grid = [np.linspace(*MOTION_BOX[j], 7) for j in m.joint_names]
    q = np.array(list(itertools.product(*grid)))
    lbar = (m.musculotendon_lengths(q) - m.ls) / m.lo
    assert lbar.min() >= 0.5 and lbar.max() <= 1.5, (lbar.min(), lbar.max())


def test_arm3_moment_arms_signs_and_magnitudes():
    m = load_model("arm3")
    grid = [np.linspace(*j.range, 41) for j in m.joints]
    # each joint alone over its range, the others at rest
    for j in range(m.n_joints):
        q = np.tile(m.q_rest, (41, 1))
        q[:, j] = grid[j]
        R = m.moment_arms(q)[:, j, :]                      # (41, n_muscles)
        for i, mus in enumerate(m.muscles):
            if m.joint_names[j] not in mus.path.coordinates:
                assert np.all(R[:, i] == 0.0)
                continue
            r = R[:, i]
            assert np.all(r > 0) or np.all(r < 0), (mus.name, m.joint_names[j])   # no sign change
            assert np.all(np.abs(r) >= 0.005) and np.all(np.abs(r) <= 0.05), (mus.name, r)
    R0 = m.moment_arms()
    for j in range(m.n_joints):                            # every joint can be turned both ways
        assert (R0[j] > 0).any() and (R0[j] < 0).any()


def test_arm3_path_moment_arms_are_the_derivative_of_the_length():
    m = load_model("arm3")
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = np.array([rng.uniform(*j.range) for j in m.joints])
        h = 1e-6
        num = np.array([(m.musculotendon_lengths(q + h * e) - m.musculotendon_lengths(q - h * e))
                        / (2 * h) for e in np.eye(m.n_joints)])
        np.testing.assert_allclose(m.moment_arms(q), -num, atol=1e-9)


def test_arm3_gravity_against_planar_potential_energy():
    """G(q) = dV/dq with V from hand-written planar kinematics (hanging reference)."""
    needs_chain()
    m = load_model("arm3")
    lengths = [-m.joints[1].origin[1], -m.joints[2].origin[1]]
    c = [-s.com[1] for s in m.segments]
    g = -m.gravity[1]

    def V(q):
        a = np.cumsum(q)                      # absolute angles from the downward vertical
        y_joint = [0.0, -lengths[0] * math.cos(a[0])]
        y_joint.append(y_joint[1] - lengths[1] * math.cos(a[1]))
        return g * sum(s.mass * (y_joint[k] - c[k] * math.cos(a[k])) for k, s in enumerate(m.segments))

    q = np.array([0.4, 1.1, -0.3])
    h = 1e-6
    dV = [(V(q + h * e) - V(q - h * e)) / (2 * h) for e in np.eye(3)]
    np.testing.assert_allclose(m.gravity_torque(q), dV, atol=1e-7)
    M = m.mass_matrix(q)
    np.testing.assert_allclose(M, M.T, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(M) > 0)


def test_docs_example_loads():
    """The annotated example of docs/models.md is a valid, plausible model file."""
    doc = (Path(__file__).resolve().parents[1] / "docs" / "models.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```toml\n(.*?)```", doc, flags=re.S)
    example = next(b for b in blocks if b.startswith("format = 2"))
    m = model_from_text(example, origin="example.toml")
    assert (m.n_joints, m.n_muscles, m.warnings) == (1, 2, ())
    np.testing.assert_allclose(m.moment_arms(), [[0.02, -0.0228]], atol=1e-4)


# --------------------------------------------------------------------------- round trips

@pytest.mark.parametrize("name", ["arm3", "rengifo2010"])
def test_round_trip_toml_preserves_every_number(name):
    m = load_model(name)
    text = model_to_toml(m)
    m2 = model_from_text(text, origin="regenerated.toml")
    assert m2.file_format == 2
    assert_same_numbers(m, m2)
    assert model_to_toml(m2) == text
    assert model_to_dict(m2) == model_to_dict(m)


@pytest.mark.parametrize("name", ["arm3", "rengifo2010"])
def test_round_trip_dict(name):
    m = load_model(name)
    d = model_to_dict(m)
    assert d["format"] == 2
    m2 = model_from_dict(d, origin="dict")
    assert m2.path == "dict" and m2.warnings == ()
    assert_same_numbers(m, m2)
    assert_same_numbers(model_from_text(m2.source), m)     # the regenerated source round-trips
    assert d == model_to_dict(m)                           # the input is not modified


def test_model_to_dict_is_plain_data():
    def plain(x):
        if isinstance(x, dict):
            return all(isinstance(k, str) and plain(v) for k, v in x.items())
        if isinstance(x, list):
            return all(plain(v) for v in x)
        return type(x) in (str, float, int)
    for name in BUILTIN_MODELS:
        assert plain(model_to_dict(load_model(name)))
        tomli_w.dumps(model_to_dict(load_model(name)))      # any TOML writer takes it


def test_toml_writer_is_human_readable():
    text = model_to_toml(load_model("rengifo2010"))
    assert text.count("[[segments]]") == 2 and text.count("[[joints]]") == 2
    assert text.count("[[muscles]]") == 6 and text.count("[muscles.path]") == 6
    assert "moment_arms = { shoulder = 0.02, elbow = 0.03 }" in text
    assert "com = [0.0, -0.16, 0.0]" in text
    assert all(len(line) <= 100 for line in text.splitlines())


def test_toml_writer_quotes_odd_names():
    d = arm3_dict()
    d["name"] = 'arm "3"\tbis\\'
    d["joints"][1]["name"] = "elbow joint.1"
    for mus in d["muscles"]:
        mus["path"]["coordinates"] = ["elbow joint.1" if c == "elbow" else c
                                      for c in mus["path"]["coordinates"]]
    d["muscles"][2]["path"] = {"type": "constant", "moment_arms": {"elbow joint.1": 0.02},
                               "lmt_rest": 0.1393}
    m = model_from_dict(d)
    assert_same_numbers(model_from_text(model_to_toml(m)), m)
    assert model_from_text(model_to_toml(m)).name == 'arm "3"\tbis\\'


def test_model_replace_uses_the_format_2_dict():
    m = load_model("arm3")
    m2 = m.replace(Kt=30.0, fo=np.arange(1.0, 9.0), mass=[2.0, 1.0, 0.5], q_rest=0.2,
                   gravity=[0.0, -9.8, 0.0], name="arm3b")
    np.testing.assert_array_equal(m2.Kt, [30.0] * 8)
    np.testing.assert_array_equal(m2.fo, np.arange(1.0, 9.0))
    assert [s.mass for s in m2.segments] == [2.0, 1.0, 0.5]
    np.testing.assert_array_equal(m2.q_rest, [0.2, 0.2, 0.2])
    np.testing.assert_array_equal(m2.gravity, [0.0, -9.8, 0.0])
    assert m2.name == "arm3b" and "(modified)" in m2.path
    np.testing.assert_array_equal(m.Kt, [37.5] * 8)        # the original is untouched
    assert_same_numbers(model_from_text(m2.source), m2)
    with pytest.raises(ModelFileError, match=r"tau_d: must be > 0"):
        m.replace(tau_d=0.0)
    r = load_model("rengifo2010").replace(lo=0.12)
    np.testing.assert_array_equal(r.lo, [0.12] * 6)


# --------------------------------------------------------------------------- load_model

def test_load_model_returns_model_as_is():
    m = load_model("arm3")
    assert load_model(m) is m


def test_load_model_from_file(tmp_path):
    f = tmp_path / "arm.toml"
    f.write_text(ARM3_TEXT, encoding="utf-8")
    for source in (f, str(f)):
        m = load_model(source)
        assert m.path == str(f) and m.source == ARM3_TEXT
        assert_same_numbers(m, load_model("arm3"))


@pytest.mark.parametrize("bad", [3, None, b"arm3", ["arm3"]])
def test_load_model_wrong_type(bad):
    with pytest.raises(TypeError, match=rf"source.*{type(bad).__name__}"):
        load_model(bad)


def test_load_model_missing_file(tmp_path):
    with pytest.raises(ModelFileError, match=r"missing\.toml: no such file$"):
        load_model(tmp_path / "missing.toml")
    with pytest.raises(ModelFileError, match=r"no such file and not a built-in model "
                                             r"\(available: arm26, arm3, gait10dof18musc, rengifo2010\)"):
        load_model("arm4")


def test_segments_reordered_to_match_joints():
    d = arm3_dict()
    d["segments"] = d["segments"][::-1]
    m = model_from_dict(d)
    assert m.segment_names == ("upper_arm", "forearm", "hand")
    assert all(s.name == j.child for s, j in zip(m.segments, m.joints))
    assert_same_numbers(m, load_model("arm3"))


def test_tree_with_two_roots_is_allowed():
    d = arm3_dict()
    d["joints"][2]["parent"] = "ground"                    # the hand hangs from the ground too
    m = model_from_dict(d)
    assert [j.parent for j in m.joints] == ["ground", "upper_arm", "ground"]


def test_integers_accepted_as_floats():
    d = arm3_dict()
    d["muscles"][0]["fo"] = 2000
    d["joints"][1]["range"] = [0, 2]
    m = model_from_dict(d)
    assert m.fo[0] == 2000.0 and isinstance(model_to_dict(m)["muscles"][0]["fo"], float)
    assert model_to_dict(m)["joints"][1]["range"] == [0.0, 2.0]


def test_axis_within_tolerance_is_accepted_as_written():
    d = arm3_dict()
    d["joints"][0]["axis"] = [0.0, 0.0, 1.0 + 5e-7]
    assert load_model(model_from_dict(d)).joints[0].axis[2] == 1.0 + 5e-7


# --------------------------------------------------------------------------- format 1

def rengifo(angle_reference="hanging"):
    """The converted model and the planar closed-form oracle's parameters."""
    from oracles.two_link import planar_arm

    text = RENGIFO_TEXT.replace('angle_reference = "hanging"',
                                f'angle_reference = "{angle_reference}"')
    return model_from_text(text, origin=f"rengifo_{angle_reference}.toml"), planar_arm(text)


def test_format_1_is_converted():
    m = load_model("rengifo2010")
    assert (m.file_format, m.angle_reference, m.source) == (1, "hanging", RENGIFO_TEXT)
    assert m.warnings == ()
    np.testing.assert_array_equal(m.gravity, [0.0, -9.81, 0.0])
    sh, el = m.joints
    assert (sh.parent, sh.child, el.parent, el.child) == ("ground", "upper_arm", "upper_arm", "forearm")
    np.testing.assert_array_equal(sh.origin, [0, 0, 0])
    np.testing.assert_array_equal(el.origin, [0, -0.32, 0])
    for j in m.joints:
        np.testing.assert_array_equal(j.axis, [0, 0, 1])
        np.testing.assert_array_equal(j.orientation, [0, 0, 0])
        assert j.range[0] <= j.q_rest <= j.range[1]
    np.testing.assert_array_equal(m.segments[0].com, [0, -0.16, 0])
    np.testing.assert_array_equal(m.segments[0].inertia, [0.015] * 3 + [0] * 3)
    assert all(mus.family == "rengifo2010" and isinstance(mus.path, ConstantPath)
               for mus in m.muscles)
    assert dict(m.muscles[4].path.moment_arms) == {"shoulder": 0.02, "elbow": 0.03}
    assert dict(m.muscles[0].path.moment_arms) == {"shoulder": 0.025}   # zeros are dropped


def test_format_1_horizontal_reference():
    m, _ = rengifo("horizontal")
    assert m.angle_reference == "horizontal"
    np.testing.assert_array_equal(m.joints[1].origin, [0.32, 0, 0])
    np.testing.assert_array_equal(m.segments[1].com, [0.16, 0, 0])


def test_format_1_explicit_format_key_and_dict():
    m = model_from_text("format = 1\n" + RENGIFO_TEXT)
    assert m.file_format == 1
    d1 = tomllib.loads(RENGIFO_TEXT)
    m1 = model_from_dict(d1, origin="d1")
    assert m1.file_format == 1 and tomllib.loads(m1.source) == d1
    assert_same_numbers(m, m1)
    assert format1_to_format2(d1) == model_to_dict(m)


@pytest.mark.parametrize("reference", ["hanging", "horizontal"])
def test_format_1_dynamics_are_the_papers_13(reference):
    from oracles import two_link
    m, old = rengifo(reference)
    rng = np.random.default_rng(13)
    for _ in range(20):
        q, qd, qdd = rng.uniform(-3, 3, (3, 2))
        np.testing.assert_allclose(m.mass_matrix(q), two_link.mass_matrix(old, q), rtol=0, atol=1e-14)
        np.testing.assert_allclose(m.gravity_torque(q), two_link.gravity_torque(old, q),
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(m.bias_forces(q, qd),
                                   two_link.coriolis(old, q, qd) + two_link.gravity_torque(old, q),
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(m.inverse_dynamics(q, qd, qdd),
                                   two_link.inverse_dynamics(old, q, qd, qdd), rtol=0, atol=1e-12)


def test_format_1_paths_are_14_and_15():
    """(14)-(15) written out with Table 2 and the file's R: lmt = lmt_rest - R^T (q - q_rest)."""
    m, _ = rengifo()
    R = np.array(tomllib.loads(RENGIFO_TEXT)["moment_arms"])
    lmt_rest = np.array([mu["lmt_rest"] for mu in tomllib.loads(RENGIFO_TEXT)["muscles"]])
    q_rest = np.array([-np.pi / 4, np.pi / 4])
    rng = np.random.default_rng(15)
    q = rng.uniform(-3, 3, (50, 2))
    np.testing.assert_allclose(m.musculotendon_lengths(q), lmt_rest - (q - q_rest) @ R, rtol=0, atol=1e-15)
    np.testing.assert_allclose(m.musculotendon_lengths(q_rest), lmt_rest, rtol=0, atol=1e-15)
    for row in q[:5]:
        np.testing.assert_array_equal(m.moment_arms(row), R)
    np.testing.assert_array_equal(m.fo, [2000.0, 2000.0, 900.0, 900.0, 600.0, 600.0])
    np.testing.assert_array_equal(m.tau_d, [0.07] * 6)


FORMAT1_MALFORMED = [
    ("fo_negative", ("fo = 900.0", "fo = -3.0")),
    ("Kt_misspelled", ("\nKt = 37.5", "\nkt = 37.5")),
    ("three_segments", ('[[segments]]\nname = "forearm"',
                        '[[segments]]\nname = "hand"\nmass = 0.5\nlength = 0.1\ncom = 0.05\n'
                        'inertia = 0.001\n\n[[segments]]\nname = "forearm"')),
    ("moment_arms_short_row", ("0.03, -0.03]", "0.03]")),
    ("angle_reference_bad", ('"hanging"', '"vertical"')),
    ("gravity_negative", ("gravity = 9.81", "gravity = -9.81")),
]


#: The messages nmsim 0.1's loader gave for these files (recorded from commit 8e72616).
FORMAT1_MESSAGES = {
    "fo_negative": "arm.toml: muscles[2](m3_elbow_flexor).fo: must be > 0, got -3.0",
    "Kt_misspelled": "arm.toml: muscles[0]: unknown field 'kt' (did you mean 'Kt'?) (and 1 more problem)",
    "three_segments": ("arm.toml: segments: the skeleton is a planar two-link chain, so exactly 2 segments "
                       "are needed, got 3"),
    "moment_arms_short_row": ("arm.toml: moment_arms: must have shape n_joints x n_muscles = 2 x 6 (one row per "
                              "joint, one column per muscle), got 2 rows of lengths [6, 5]"),
    "angle_reference_bad": "arm.toml: angle_reference: must be one of 'horizontal' or 'hanging', got string 'vertical'",
    "gravity_negative": "arm.toml: gravity: must be >= 0, got -9.81",
}


@pytest.mark.parametrize("name, old, new", [(c[0],) + c[1] for c in FORMAT1_MALFORMED],
                         ids=[c[0] for c in FORMAT1_MALFORMED])
def test_format_1_rules_and_messages_are_the_old_ones(tmp_path, name, old, new):
    text = RENGIFO_TEXT.replace(old, new, 1)
    assert text != RENGIFO_TEXT
    with pytest.raises(ModelFileError) as got:
        model_from_text(text, origin="arm.toml")
    assert str(got.value) == FORMAT1_MESSAGES[name]


def test_format_2_file_without_format_key_gets_a_hint():
    d = arm3_dict()
    del d["format"]
    with pytest.raises(ModelFileError, match=r"^arm\.toml: .*read as format 1; write format = 2 "
                                             r"at the top of a format-2 file\)$"):
        model_from_dict(d, origin="arm.toml")


# --------------------------------------------------------------------------- malformed files

def set_(path, value):
    def edit(d):
        obj = d
        for k in path[:-1]:
            obj = obj[k]
        obj[path[-1]] = value
    return edit


def del_(path):
    def edit(d):
        obj = d
        for k in path[:-1]:
            obj = obj[k]
        del obj[path[-1]]
    return edit


def then(*edits):
    def edit(d):
        for e in edits:
            e(d)
    return edit


def swap_joints(d):
    d["joints"][1], d["joints"][2] = d["joints"][2], d["joints"][1]


def add_segment(d):
    d["segments"].append({"name": "finger", "mass": 0.05, "com": [0.0, -0.02, 0.0],
                          "inertia": [1e-6, 1e-6, 1e-6, 0.0, 0.0, 0.0]})


def fo_into_path(d):
    d["muscles"][0]["path"]["fo"] = d["muscles"][0].pop("fo")


def drop_muscle(i):
    def edit(d):
        del d["muscles"][i]
    return edit


CONST = {"type": "constant", "moment_arms": {"elbow": 0.02}, "lmt_rest": 0.1393}
M0, M2, M5 = ("muscles", 0), ("muscles", 2), ("muscles", 5)
P0, P2 = M0 + ("path",), M2 + ("path",)
S0, J0, J1, J2 = ("segments", 0), ("joints", 0), ("joints", 1), ("joints", 2)
m1, m3, m6 = "muscles[0](m1_shoulder_flexor)", "muscles[2](m3_elbow_flexor)", "muscles[5](m6_wrist_extensor)"
SH, EL, WR = "joints[0](shoulder)", "joints[1](elbow)", "joints[2](wrist)"

# (id, edit of the arm3 dict, the message after "<file>: "), one case per rule
MALFORMED = [
    # top level
    ("format_3", set_(("format",), 3),
     "format: must be 1 or 2 (the model-file format; a file without it is format 1), got 3"),
    ("format_string", set_(("format",), "2"),
     "format: must be 1 or 2 (the model-file format; a file without it is format 1), got string '2'"),
    ("format_bool", set_(("format",), True),
     "format: must be 1 or 2 (the model-file format; a file without it is format 1), got boolean true"),
    ("name_empty", set_(("name",), " "), "name: must not be empty"),
    ("name_missing", del_(("name",)), "name: missing required field"),
    ("top_unknown_key", set_(("gravty",), [0.0, -9.81, 0.0]),
     "top level: unknown field 'gravty' (did you mean 'gravity'?)"),
    ("gravity_two_items", set_(("gravity",), [0.0, -9.81]), "gravity: must have exactly 3 items, got 2"),
    ("gravity_scalar", set_(("gravity",), 9.81), "gravity: must be an array, got 9.81"),
    ("gravity_string_item", set_(("gravity", 1), "g"), "gravity[1]: must be a number, got string 'g'"),
    ("gravity_nan", set_(("gravity", 1), math.nan), "gravity[1]: must be a finite number, got nan"),
    ("no_segments", set_(("segments",), []), "segments: at least one segment is needed, got none"),
    ("no_joints", set_(("joints",), []), "joints: at least one joint is needed, got none"),
    ("muscles_missing", del_(("muscles",)), "muscles: missing required field"),   # [] is allowed: actuators alone
    ("muscles_not_array", set_(("muscles",), 3), "muscles: must be an array, got 3"),
    # segments
    ("segment_mass_zero", set_(S0 + ("mass",), 0.0), "segments[0](upper_arm).mass: must be > 0, got 0.0"),
    ("segment_mass_bool", set_(S0 + ("mass",), True),
     "segments[0](upper_arm).mass: must be a number, got boolean true"),
    ("segment_com_inf", set_(("segments", 1, "com", 1), math.inf),
     "segments[1](forearm).com[1]: must be a finite number, got inf"),
    ("segment_inertia_five", set_(S0 + ("inertia",), [0.02, 0.006, 0.02, 0.0, 0.0]),
     "segments[0](upper_arm).inertia: must have exactly 6 items, got 5"),
    ("segment_inertia_not_positive_definite", set_(S0 + ("inertia",), [0.02, 0.02, -0.001, 0, 0, 0]),
     "segments[0](upper_arm).inertia: must be positive semi-definite, got principal moments "
     "[-0.001, 0.02, 0.02] kg m^2"),
    ("segment_inertia_products_not_positive_definite",
     set_(S0 + ("inertia",), [0.02, 0.02, 0.02, 0.03, 0.0, 0.0]),
     "segments[0](upper_arm).inertia: must be positive semi-definite, got principal moments "
     "[-0.01, 0.02, 0.05] kg m^2"),
    ("segment_named_ground", then(set_(S0 + ("name",), "ground"), set_(J0 + ("child",), "ground"),
                                  set_(J1 + ("parent",), "ground")),
     "segments[0].name: 'ground' is the fixed frame's name; choose another segment name"),
    ("segment_unknown_field", set_(S0 + ("colour",), "red"),
     "segments[0](upper_arm): unknown field 'colour' (expected one of name, mass, com, inertia)"),
    ("segment_misspelled_field", set_(S0 + ("Mass",), 2.1),
     "segments[0](upper_arm): unknown field 'Mass' (did you mean 'mass'?)"),
    ("segment_duplicate_name", set_(("segments", 2, "name"), "forearm"),
     "segments[2].name: duplicate name 'forearm' (also segments[1])"),
    ("segment_moved_by_no_joint", add_segment,
     "segments[3](finger): is not the child of any joint (each segment is moved by exactly one joint)"),
    # joints
    ("joint_duplicate_name", set_(J2 + ("name",), "elbow"),
     "joints[2].name: duplicate name 'elbow' (also joints[1])"),
    ("joint_child_unknown", set_(J1 + ("child",), "forarm"),
     "joints[1](elbow).child: must be a segment, got 'forarm' (did you mean 'forearm'?)"),
    ("joint_child_twice", set_(J2 + ("child",), "forearm"),
     "joints[2](wrist).child: segment 'forearm' is already the child of joints[1](elbow); "
     "each segment is moved by exactly one joint"),
    ("joint_parent_unknown", set_(J1 + ("parent",), "torso"),
     "joints[1](elbow).parent: must be 'ground' or a segment, got 'torso' "
     "(segments: 'ground', 'upper_arm', 'forearm', 'hand')"),
    ("joint_parent_misspelled", set_(J1 + ("parent",), "uper_arm"),
     "joints[1](elbow).parent: must be 'ground' or a segment, got 'uper_arm' (did you mean 'upper_arm'?)"),
    ("joints_not_root_outwards", swap_joints,
     "joints[1](wrist).parent: segment 'forearm' must be 'ground' or the child of an earlier joint, "
     "but it is the child of joints[2](elbow), which is not listed before this joint: "
     "list the joints from the root outwards"),
    ("joint_cycle", set_(J0 + ("parent",), "hand"),
     "joints[0](shoulder).parent: segment 'hand' must be 'ground' or the child of an earlier joint, "
     "but it is the child of joints[2](wrist), which is not listed before this joint: "
     "list the joints from the root outwards"),
    ("joint_parent_is_own_child", set_(J1 + ("parent",), "forearm"),
     "joints[1](elbow).parent: segment 'forearm' must be 'ground' or the child of an earlier joint, "
     "but it is this joint's own child: list the joints from the root outwards"),
    ("joint_axis_not_unit", set_(J0 + ("axis",), [0.0, 0.0, 2.0]),
     "joints[0](shoulder).axis: must be a unit vector (|axis| within 1e-06 of 1), got norm 2.0"),
    ("joint_axis_zero", set_(J0 + ("axis",), [0.0, 0.0, 0.0]),
     "joints[0](shoulder).axis: must be a unit vector (|axis| within 1e-06 of 1), got norm 0.0"),
    ("joint_axis_missing", del_(J0 + ("axis",)), "joints[0](shoulder).axis: missing required field"),
    ("joint_orientation_string", set_(J0 + ("orientation",), "xyz"),
     "joints[0](shoulder).orientation: must be an array, got string 'xyz'"),
    ("joint_range_reversed", set_(J1 + ("range",), [2.4, 0.0]),
     "joints[1](elbow).range: must be [lo, hi] with lo < hi (rad), got [2.4, 0.0]"),
    ("joint_range_three", set_(J1 + ("range",), [0.0, 1.0, 2.4]),
     "joints[1](elbow).range: must have exactly 2 items, got 3"),
    ("joint_q_rest_outside_range", set_(J1 + ("q_rest",), 3.0),
     "joints[1](elbow).q_rest: must be within range [0.0, 2.4] rad, got 3.0"),
    ("joint_q_rest_string", set_(J1 + ("q_rest",), "pi/4"),
     "joints[1](elbow).q_rest: must be a number, got string 'pi/4'"),
    ("joint_unknown_field", set_(J1 + ("limits",), [0.0, 2.4]),
     "joints[1](elbow): unknown field 'limits' (expected one of name, type, parent, child, origin, "
     "orientation, child_origin, child_orientation, axis, q_rest, range, axes, transform, coordinates)"),
    # muscles
    ("muscle_not_table", set_(M0, 3), "muscles[0]: must be a table, got 3"),
    ("muscle_duplicate_name", set_(("muscles", 7, "name"), "m7_biceps_long"),
     "muscles[7].name: duplicate name 'm7_biceps_long' (also muscles[6])"),
    ("muscle_family_unknown", set_(M0 + ("family",), "hill1938"),
     f"{m1}.family: must be one of 'rengifo2010', 'thelen2003', 'millard2012' (the muscle families of "
     "nmsim.muscle.families), "
     "got string 'hill1938'"),
    ("muscle_family_missing", del_(M0 + ("family",)),
     f"{m1}.family: missing required field (one of 'rengifo2010', 'thelen2003', 'millard2012')"),
    ("muscle_parameter_missing", del_(M2 + ("fo",)), f"{m3}.fo: missing required field"),
    ("muscle_parameter_misspelled", then(set_(M5 + ("kt",), 37.5), del_(M5 + ("Kt",))),
     f"{m6}: unknown field 'kt' (did you mean 'Kt'?) (and 1 more problem)"),
    ("muscle_fo_negative", set_(M2 + ("fo",), -3.0), f"{m3}.fo: must be > 0, got -3.0"),
    ("muscle_tau_a_zero", set_(M0 + ("tau_a",), 0), f"{m1}.tau_a: must be > 0, got 0"),
    ("muscle_lo_string", set_(M0 + ("lo",), "11 cm"), f"{m1}.lo: must be a number, got string '11 cm'"),
    ("muscle_key_after_path_header", fo_into_path,
     f"{m1}.path: unknown field 'fo' (it follows a [muscles.path] header, so TOML puts it in the path: "
     "move the muscle's keys above its [muscles.path] header) (and 1 more problem)"),
    ("top_level_key_after_header", set_(("muscles", 7, "gravity"), [0.0, -9.81, 0.0]),
     "muscles[7](m8_triceps_long): unknown field 'gravity' (it follows a [[muscles]] header, so TOML "
     "puts it in that table: move top-level keys above the first [[...]] header)"),
    # paths
    ("path_missing", del_(P0), f"{m1}.path: missing required field"),
    ("path_type_unknown", set_(P0 + ("type",), "spline"),
     f"{m1}.path.type: must be one of 'constant', 'polynomial' (the path types), got string 'spline'"),
    ("path_type_missing", del_(P0 + ("type",)),
     f"{m1}.path.type: missing required field (one of 'constant', 'polynomial')"),
    ("path_not_table", set_(P0, "constant"), f"{m1}.path: must be a table, got string 'constant'"),
    ("constant_path_unknown_joint", set_(P2, {**CONST, "moment_arms": {"elbw": 0.02}}),
     f"{m3}.path.moment_arms: no joint named 'elbw' (did you mean 'elbow'?)"),
    ("constant_path_moment_arm_string", set_(P2, {**CONST, "moment_arms": {"elbow": "2 cm"}}),
     f"{m3}.path.moment_arms.elbow: must be a number, got string '2 cm'"),
    ("constant_path_lmt_rest_zero", set_(P2, {**CONST, "lmt_rest": 0.0}),
     f"{m3}.path.lmt_rest: must be > 0, got 0.0"),
    ("constant_path_lmt_rest_missing", set_(P2, {"type": "constant", "moment_arms": {"elbow": 0.02}}),
     f"{m3}.path.lmt_rest: missing required field"),
    ("constant_path_polynomial_key", set_(P2, {**CONST, "coefficients": [0.1]}),
     f"{m3}.path: unknown field 'coefficients' (expected one of type, moment_arms, lmt_rest)"),
    ("polynomial_unknown_joint", set_(P2 + ("coordinates",), ["elbw"]),
     f"{m3}.path.coordinates[0]: no joint named 'elbw' (did you mean 'elbow'?)"),
    ("polynomial_duplicate_coordinate", set_(P2 + ("coordinates",), ["elbow", "elbow"]),
     f"{m3}.path.coordinates[1]: duplicate coordinate 'elbow' (also coordinates[0])"),
    ("polynomial_row_length", set_(P2 + ("exponents", 1), [1, 0]),
     f"{m3}.path.exponents[1]: must have one exponent per coordinate (1: 'elbow'), got 2"),
    ("polynomial_no_terms", then(set_(P2 + ("exponents",), []), set_(P2 + ("coefficients",), [])),
     f"{m3}.path.exponents: at least one term is needed, got none"),
    ("polynomial_coefficient_count", set_(P2 + ("coefficients",), [0.1543, -0.012, -0.008]),
     f"{m3}.path.coefficients: must have one coefficient per row of exponents (4), got 3"),
    ("polynomial_exponent_negative", set_(P2 + ("exponents", 1, 0), -1),
     f"{m3}.path.exponents[1][0]: must be >= 0, got -1"),
    ("polynomial_exponent_float", set_(P2 + ("exponents", 1, 0), 1.0),
     f"{m3}.path.exponents[1][0]: must be an integer, got 1.0"),
    ("polynomial_exponent_too_large", set_(P2 + ("exponents", 1, 0), 11),
     f"{m3}.path.exponents[1][0]: must be <= 10, got 11"),
    ("polynomial_coefficient_nan", set_(P2 + ("coefficients", 0), math.nan),
     f"{m3}.path.coefficients[0]: must be a finite number, got nan"),
    ("polynomial_length_at_rest_not_positive", set_(P2 + ("coefficients",), [-0.1, 0.0, 0.0, 0.0]),
     f"{m3}.path: the musculotendon length at q_rest must be > 0 m, got -0.1 (check the coefficients)"),
]


@pytest.mark.parametrize("edit, expected", [c[1:] for c in MALFORMED], ids=[c[0] for c in MALFORMED])
def test_malformed_file(tmp_path, edit, expected):
    d = arm3_dict()
    edit(d)
    assert tomli_w.dumps(d) != tomli_w.dumps(ARM3)
    f = tmp_path / "arm.toml"
    f.write_text(tomli_w.dumps(d), encoding="utf-8")
    with pytest.raises(ModelFileError) as info:
        load_model(f)
    assert str(info.value) == f"{f}: {expected}"
    with pytest.raises(ModelFileError) as info:              # the dict gives the same message
        model_from_dict(d, origin="arm.toml")
    assert str(info.value) == f"arm.toml: {expected}"


def test_malformed_cases_are_distinct():
    assert len({c[0] for c in MALFORMED}) == len(MALFORMED) >= 60


def test_not_toml_and_not_utf8(tmp_path):
    with pytest.raises(ModelFileError, match=r"^arm\.toml: not valid TOML: "):
        model_from_text(ARM3_TEXT + "\nthis is not toml\n", origin="arm.toml")
    f = tmp_path / "arm.toml"
    f.write_bytes(ARM3_TEXT.encode().replace(b"upper_arm", b"upper_\xe9arm"))
    with pytest.raises(ModelFileError, match=r"arm\.toml: not UTF-8 text \(byte 0xe9"):
        load_model(f)


def test_more_problems_are_counted():
    d = arm3_dict()
    for mus in d["muscles"][:3]:
        mus["fo"] = -1.0
    with pytest.raises(ModelFileError, match=r"fo: must be > 0, got -1\.0 \(and 2 more problems\)$"):
        model_from_dict(d, origin="three.toml")


# --------------------------------------------------------------------------- plausibility

def warnings_of(edit, base=None, origin="arm.toml"):
    d = copy.deepcopy(base) if base is not None else arm3_dict()
    edit(d)
    m = model_from_dict(d, origin=origin)
    assert m.warnings == plausibility_warnings(m)
    return m.warnings


def test_builtins_are_plausible():
    """No warning, but the walking model's true one: no muscle crosses its pelvis and lumbar
    coordinates (their forces come from actuators or external loads, as in OpenSim)."""
    for name in BUILTIN_MODELS:
        w = load_model(name).warnings
        if name == "gait10dof18musc":
            assert w == ("builtin:gait10dof18musc: no muscle crosses pelvis_tilt, pelvis_tx, pelvis_ty, "
                         "lumbar_extension: their generalized forces must come from actuators or external loads",), w
        else:
            assert w == ()


def test_warning_time_constant_in_ms():
    w = warnings_of(set_(M0 + ("tau_a",), 40))
    assert w == (f"arm.toml: {m1}.tau_a = 40 s is outside the plausible range 5-200 ms "
                 "(did you give ms?)",)
    assert warnings_of(set_(M0 + ("tau_d",), 0.001)) == (
        f"arm.toml: {m1}.tau_d = 0.001 s is outside the plausible range 5-200 ms",)


def test_warning_inertia_breaking_the_triangle_inequality():
    """Loaded (OpenSim's library has such bodies), with one warning naming the segment."""
    w = warnings_of(set_(S0 + ("inertia",), [0.001, 0.002, 0.01, 0, 0, 0]))
    assert w == ("arm.toml: segments[0](upper_arm).inertia: principal moments [0.001, 0.002, 0.01] kg m^2 "
                 "break the triangle inequality I1 + I2 >= I3 (no rigid body has them; the dynamics use "
                 "them as given)",)


def test_warning_angle_in_degrees():
    text = RENGIFO_TEXT.replace("q_rest = 0.7853981633974483", "q_rest = 45.0", 1)
    assert model_from_text(text, origin="r.toml").warnings == (
        "r.toml: joints[1](elbow).q_rest = 45 rad is outside the plausible range |q| <= 2 pi rad "
        "(did you give degrees?)",
        "r.toml: joints[1](elbow).range[1] = 45 rad is outside the plausible range |q| <= 2 pi rad "
        "(did you give degrees?)")       # format 1's range [-pi, pi] widened to hold q_rest
    w = warnings_of(set_(J2 + ("range",), [-60.0, 60.0]))
    assert w[:2] == (
        f"arm.toml: {WR}.range[0] = -60 rad is outside the plausible range |q| <= 2 pi rad "
        "(did you give degrees?)",
        f"arm.toml: {WR}.range[1] = 60 rad is outside the plausible range |q| <= 2 pi rad "
        "(did you give degrees?)")


def test_warning_length_in_cm_or_mm():
    w = warnings_of(set_(M2 + ("lo",), 11))
    assert w == (f"arm.toml: {m3}.lo = 11 m is outside the plausible range 5 mm-0.5 m "
                 "(did you give cm or mm?)",)
    w = warnings_of(set_(M2 + ("ls",), 53.5))
    assert w == (f"arm.toml: {m3}.ls = 53.5 m is outside the plausible range 5 mm-0.5 m "
                 "(did you give mm?)",)


def test_warning_constant_moment_arm_in_mm():
    w = warnings_of(set_(P2, {**CONST, "moment_arms": {"elbow": 25}}))
    assert w == (f"arm.toml: {m3}.path.moment_arms.elbow = 25 m is outside the plausible range "
                 "|r| <= 0.15 m (did you give mm?)",)
    # format 1: the field is the file's R of (14)
    text = RENGIFO_TEXT.replace("[0.025, -0.025, 0.0,", "[25, -0.025, 0.0,", 1)
    assert model_from_text(text, origin="r.toml").warnings == (
        "r.toml: moment_arms[0][0] = 25 m is outside the plausible range |r| <= 0.15 m "
        "(did you give mm?)",)


def test_warning_polynomial_moment_arm_in_mm():
    def to_mm(d):
        c = d["muscles"][2]["path"]["coefficients"]
        c[1:] = [1000 * x for x in c[1:]]
        c[0] = 0.1393 - sum(x * 0.85 ** (k + 1) for k, x in enumerate(c[1:]))
    w = warnings_of(to_mm)
    assert w[0] == (f"arm.toml: {m3}.path: the moment arm about 'elbow' reaches 22.75 m at "
                    "q = (elbow = 2.4) (checked at q_rest and the range corners), outside the "
                    "plausible range |r| <= 0.15 m (did you give mm?)")
    assert len(w) == 2 and w[1].startswith(f"arm.toml: {m3}.path: the musculotendon length is ")


def test_warning_huge_force():
    assert warnings_of(set_(M0 + ("fo",), 1e30)) == (
        f"arm.toml: {m1}.fo = 1e+30 N is outside the plausible range fo <= 10000 N",)


def test_warning_joint_turned_one_way_only():
    w = warnings_of(drop_muscle(5))            # no wrist extensor left
    assert w == (f"arm.toml: {WR}: no muscle can turn it in the negative direction at q_rest "
                 "(no negative moment arm)",)


def test_warning_muscle_crossing_no_joint():
    w = warnings_of(set_(P0, {"type": "constant", "moment_arms": {}, "lmt_rest": 0.13}))
    assert w == (f"arm.toml: {m1}: crosses no joint (all its moment arms are zero), so it produces "
                 "no torque",)
    w = warnings_of(then(set_(P0 + ("exponents",), [[0]]), set_(P0 + ("coefficients",), [0.13])))
    assert w == (f"arm.toml: {m1}: crosses no joint (all its moment arms are zero), so it produces "
                 "no torque",)
    none = then(set_(P0 + ("coordinates",), []), set_(P0 + ("exponents",), [[]]),
                set_(P0 + ("coefficients",), [0.13]))      # a polynomial over no coordinate
    assert warnings_of(none) == w
    d = arm3_dict()
    none(d)
    m = model_from_dict(d)
    assert m.muscles[0].path.exponents.shape == (1, 0)
    assert_same_numbers(model_from_text(model_to_toml(m)), m)


def test_warning_polynomial_length_not_positive_at_a_corner():
    w = warnings_of(set_(P2 + ("coefficients", 1), -0.1))  # lmt falls 0.1 m per rad of elbow
    assert w == (f"arm.toml: {m3}.path: the musculotendon length is -0.1097 m at q = (elbow = 2.4), "
                 "not a positive length (check the coefficients and the joint ranges)",)


# --------------------------------------------------------------------------- fuzzing

def _leaves(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaves(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _leaves(v, prefix + (i,))


PATHS = list(_leaves(ARM3))[1:]
VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-10**30, max_value=10**30),
    st.sampled_from([0, -1, 1, 2, 3, 10, 11, 0.0, -0.0, 1e308, -1e308, 5e-324, 10**400, True,
                     False, "", " ", "ground", "elbow", "forearm", "hand", "constant",
                     "polynomial", "rengifo2010", [], [[]], [[], []], {}, [0.0, 0.0, 1.0],
                     [0.0, 1.0], [[0], [1]], {"elbow": 0.02}, None]),
    st.text(max_size=8),
    st.lists(st.floats(-1e3, 1e3), max_size=7),
    st.lists(st.lists(st.integers(-1, 12), max_size=3), max_size=4),
)


def _parent(d, path):
    obj = d
    for k in path[:-1]:
        obj = obj[k]
    return obj


NAMES = st.sampled_from(["ground", "upper_arm", "forearm", "hand", "shoulder", "elbow", "wrist",
                         "nope"])
PATH_DICTS = st.one_of(
    st.fixed_dictionaries({
        "type": st.just("polynomial"),
        "coordinates": st.lists(st.sampled_from(["shoulder", "elbow", "wrist", "nope"]), max_size=3),
        "exponents": st.lists(st.lists(st.integers(0, 10), max_size=3), max_size=4),
        "coefficients": st.lists(st.floats(-1.0, 1.0), max_size=4)}),
    st.fixed_dictionaries({
        "type": st.just("constant"),
        "moment_arms": st.dictionaries(st.sampled_from(["shoulder", "elbow", "wrist", "nope"]),
                                       st.floats(-1.0, 1.0), max_size=3),
        "lmt_rest": st.floats(-1.0, 1.0)}))


@st.composite
def mutated_dicts(draw):
    d = arm3_dict()
    for _ in range(draw(st.integers(0, 2))):              # structured edits: paths and the tree
        if draw(st.booleans()):
            d["muscles"][draw(st.integers(0, 7))]["path"] = draw(PATH_DICTS)
        else:
            d["joints"][draw(st.integers(0, 2))][draw(st.sampled_from(["parent", "child"]))] = draw(NAMES)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(PATHS))
        try:
            parent = _parent(d, path)
            parent[path[-1]]
        except (KeyError, IndexError, TypeError):
            continue                            # an earlier mutation removed it
        if not isinstance(parent, (dict, list)):
            continue                            # an earlier mutation made it a string ("abc"[0] reads, cannot be set)
        op = draw(st.sampled_from(["set", "set", "set", "delete", "add", "duplicate"]))
        key = path[-1]
        if op == "set":
            parent[key] = draw(VALUES)
        elif op == "delete":
            del parent[key]
        elif op == "add" and isinstance(parent, dict):
            parent[draw(st.sampled_from(["extra", "Fo", "axis", "type", "range", "path"]))] = draw(VALUES)
        elif op == "duplicate" and isinstance(parent, list):
            parent.insert(int(key), copy.deepcopy(parent[key]))
    return d


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_dicts())
def test_fuzz_dict_mutations_load_or_raise_model_file_error(d):
    try:
        m = model_from_dict(d, origin="fuzz.toml")
    except ModelFileError as exc:
        msg = str(exc)
        assert msg.startswith("fuzz.toml: ") and "\n" not in msg
        return
    assert isinstance(m, Model)
    assert all(isinstance(w, str) and "\n" not in w for w in m.warnings)
    assert_same_numbers(model_from_text(model_to_toml(m)), m)   # whatever loads round-trips


LINES = ARM3_TEXT.splitlines(keepends=True)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, len(LINES) - 1), st.sampled_from(["", "x = 1\n", "[[joints]]\n",
                                                         "[muscles.path]\n", "format = 1\n"]))
def test_fuzz_text_line_edits_load_or_raise_model_file_error(k, new):
    text = "".join(LINES[:k] + [new] + LINES[k + 1:])
    try:
        m = model_from_text(text, origin="fuzz.toml")
    except ModelFileError as exc:
        assert str(exc).startswith("fuzz.toml: ") and "\n" not in str(exc)
    else:
        assert isinstance(m, Model)


def test_replace_q_rest_of_multi_coordinate_joints():
    """Model.replace(q_rest=...) on the built-in walking model, whose pelvis is one joint
    of three coordinates: by name, or one value per independent coordinate; an unknown
    name is refused, naming the coordinates."""
    m = load_model("gait10dof18musc")
    names = list(m.coordinate_names)
    a = m.replace(q_rest={"pelvis_tilt": 0.1, "knee_angle_r": -0.5})
    q = dict(zip(names, a.q_rest))
    assert q["pelvis_tilt"] == 0.1 and q["knee_angle_r"] == -0.5
    assert all(q[n] == v for n, v in zip(names, m.q_rest) if n not in ("pelvis_tilt", "knee_angle_r"))
    vals = np.array(m.q_rest) + 0.01
    np.testing.assert_array_equal(m.replace(q_rest=vals).q_rest, vals)
    with pytest.raises(TypeError, match="no independent coordinate named 'pelvis_tlt'"):
        m.replace(q_rest={"pelvis_tlt": 0.0})
