"""Model files: the built-in arm, round trips, Model.replace, malformed files, CLI."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import nmsim.cli.model_cmd  # noqa: F401  (registers ``nmsim model``)
from nmsim import ModelFileError, load_model
from nmsim.cli.main import cli
from nmsim.models import BUILTIN_MODELS, Model, builtin_text
from nmsim.models.loader import (model_from_dict, model_from_text, model_to_dict,
                                 model_to_toml)

BUILTIN = builtin_text("rengifo2010")

# Run the CLI in a fresh interpreter the way the installed ``nmsim`` script does.
NMSIM = [sys.executable, "-c", "import sys; from nmsim.cli.main import main; "
                               "sys.exit(main(sys.argv[1:]))"]

ARRAYS = ("mass", "length", "com", "inertia", "q_rest", "fo", "lo", "ls", "Kt", "tau_a",
          "tau_d", "lmt_rest", "moment_arms")


def assert_same_model(a: Model, b: Model) -> None:
    assert (a.name, a.gravity, a.angle_reference) == (b.name, b.gravity, b.angle_reference)
    assert a.segment_names == b.segment_names
    assert a.joint_names == b.joint_names
    assert a.muscle_names == b.muscle_names
    for key in ARRAYS:
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)


# --------------------------------------------------------------------------- built-in

def test_builtin_names():
    assert BUILTIN_MODELS == ("rengifo2010",)


def test_builtin_has_table_1_and_2_values():
    m = load_model("rengifo2010")
    assert m.path == "builtin:rengifo2010"
    assert m.source == BUILTIN
    assert m.name == "rengifo2010" and m.gravity == 9.81 and m.angle_reference == "hanging"
    # Table 1
    assert m.segment_names == ("upper_arm", "forearm")
    np.testing.assert_array_equal(m.mass, [1.8, 1.6])
    np.testing.assert_array_equal(m.length, [0.32, 0.32])
    np.testing.assert_array_equal(m.com, [0.16, 0.16])
    np.testing.assert_array_equal(m.inertia, [0.015, 0.013])
    # Section 3.4
    assert m.joint_names == ("shoulder", "elbow")
    np.testing.assert_allclose(m.q_rest, [-math.pi / 4, math.pi / 4], rtol=0, atol=1e-15)
    # Table 2
    assert m.n_muscles == 6 and m.n_joints == 2
    np.testing.assert_array_equal(m.fo, [2000, 2000, 900, 900, 600, 600])
    np.testing.assert_array_equal(m.lo, [0.11] * 4 + [0.17] * 2)
    np.testing.assert_array_equal(m.ls, [0.02] * 4 + [0.04] * 2)
    np.testing.assert_array_equal(m.tau_a, [0.04] * 6)
    np.testing.assert_array_equal(m.tau_d, [0.07] * 6)
    # settled open choices (docs/reproduction.md)
    np.testing.assert_array_equal(m.Kt, [37.5] * 6)
    np.testing.assert_allclose(m.lmt_rest, m.lo + m.ls, rtol=1e-15)
    ra, rb, rc = 0.025, 0.02, 0.03
    np.testing.assert_array_equal(m.moment_arms, [[ra, -ra, 0, 0, rb, -rb],
                                                  [0, 0, ra, -ra, rc, -rc]])
    assert m.moment_arms.shape == (m.n_joints, m.n_muscles)


def test_arrays_are_read_only():
    m = load_model("rengifo2010")
    for key in ARRAYS:
        assert getattr(m, key).dtype == float
        with pytest.raises(ValueError):
            getattr(m, key)[0] = 1.0


def test_builtin_text_unknown_name_lists_available():
    with pytest.raises(ModelFileError, match="rengifo2010"):
        builtin_text("nope")


# --------------------------------------------------------------------------- load_model

def test_load_model_returns_model_as_is():
    m = load_model("rengifo2010")
    assert load_model(m) is m


def test_load_model_from_str_and_path(tmp_path):
    f = tmp_path / "arm.toml"
    f.write_text(BUILTIN, encoding="utf-8")
    for source in (f, str(f)):
        m = load_model(source)
        assert m.path == str(f) and m.source == BUILTIN
        assert_same_model(m, load_model("rengifo2010"))


def test_existing_file_takes_precedence_over_builtin(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("rengifo2010").write_text(BUILTIN.replace('name = "rengifo2010"', 'name = "mine"'),
                                   encoding="utf-8")
    assert load_model("rengifo2010").name == "mine"


@pytest.mark.parametrize("bad", [3, 1.5, None, b"rengifo2010", ["rengifo2010"]])
def test_load_model_wrong_type(bad):
    with pytest.raises(TypeError, match=rf"source.*{type(bad).__name__}"):
        load_model(bad)


def test_load_model_missing_file(tmp_path):
    f = tmp_path / "missing.toml"
    with pytest.raises(ModelFileError, match=r"missing\.toml: no such file"):
        load_model(f)
    with pytest.raises(ModelFileError, match="no such file.*rengifo2010"):
        load_model("rengifo2011")


def test_load_model_directory(tmp_path):
    with pytest.raises(ModelFileError, match="is a directory"):
        load_model(tmp_path)


def test_tendon_below_slack_at_rest_is_allowed(tmp_path):
    # Fault-injection models put a tendon below slack at rest: physically allowed.
    text = BUILTIN.replace("lmt_rest = 0.13 ", "lmt_rest = 0.015", 1)
    m = model_from_text(text, origin="slack.toml")
    assert m.lmt_rest[0] == 0.015 < m.ls[0]


def test_integers_accepted_as_floats():
    m = model_from_text(BUILTIN.replace("fo = 2000.0", "fo = 2000", 1))
    assert m.fo[0] == 2000.0 and m.fo.dtype == float
    assert model_to_dict(m)["muscles"][0]["fo"] == 2000.0


# --------------------------------------------------------------------------- round trips

def test_round_trip_toml():
    m = load_model("rengifo2010")
    text = model_to_toml(m)
    m2 = model_from_text(text, origin="regenerated.toml")
    assert_same_model(m, m2)
    assert model_to_toml(m2) == text


def test_round_trip_dict():
    m = load_model("rengifo2010")
    d = model_to_dict(m)
    m2 = model_from_dict(d, origin="dict")
    assert_same_model(m, m2)
    assert m2.path == "dict"
    assert model_to_dict(m2) == d
    assert_same_model(model_from_text(m2.source), m)  # regenerated source round-trips


def test_model_from_dict_errors_name_origin():
    d = model_to_dict(load_model("rengifo2010"))
    d["muscles"][1]["tau_a"] = -0.04
    with pytest.raises(ModelFileError, match=r"^edited: muscles\[1\].*tau_a: must be > 0"):
        model_from_dict(d, origin="edited")


def test_cli_show_equals_builtin_text(tmp_path):
    r = CliRunner().invoke(cli, ["model", "show", "rengifo2010"])
    assert r.exit_code == 0, r.output
    assert r.output == BUILTIN


# --------------------------------------------------------------------------- Model.replace

def test_replace_scalar_and_array():
    m = load_model("rengifo2010")
    m2 = m.replace(Kt=30.0, fo=[1, 2, 3, 4, 5, 6], gravity=0.0, mass=2.0)
    np.testing.assert_array_equal(m2.Kt, [30.0] * 6)
    np.testing.assert_array_equal(m2.fo, [1, 2, 3, 4, 5, 6])
    np.testing.assert_array_equal(m2.mass, [2.0, 2.0])
    assert m2.gravity == 0.0
    np.testing.assert_array_equal(m2.lo, m.lo)
    np.testing.assert_array_equal(m.Kt, [37.5] * 6)  # the original is untouched
    assert "(modified)" in m2.path
    assert_same_model(model_from_text(m2.source), m2)


def test_replace_moment_arms_and_q_rest():
    m = load_model("rengifo2010")
    R = np.array(m.moment_arms) * 2
    m2 = m.replace(moment_arms=R, q_rest=[0.0, 0.5])
    np.testing.assert_array_equal(m2.moment_arms, R)
    np.testing.assert_array_equal(m2.q_rest, [0.0, 0.5])


def test_replace_is_validated():
    m = load_model("rengifo2010")
    with pytest.raises(ModelFileError, match=r"tau_d: must be > 0"):
        m.replace(tau_d=0.0)
    with pytest.raises(ModelFileError, match=r"moment_arms: must have shape"):
        m.replace(moment_arms=np.zeros((2, 5)))
    with pytest.raises(TypeError, match="bogus"):
        m.replace(bogus=1.0)


# --------------------------------------------------------------------------- malformed files

def sub(old, new, n=0):
    """Replace the n-th (0-based) occurrence of ``old``."""
    def edit(text):
        starts = [m.start() for m in re.finditer(re.escape(old), text)]
        assert len(starts) > n, f"{old!r} occurs {len(starts)} times"
        i = starts[n]
        return text[:i] + new + text[i + len(old):]
    return edit


def resub(pattern, repl):
    def edit(text):
        out, k = re.subn(pattern, repl, text, count=1, flags=re.S | re.M)
        assert k == 1, pattern
        return out
    return edit


def drop_muscles(text):
    """All [[muscles]] blocks removed, ``muscles = []`` at the top level."""
    text = re.sub(r"^\[\[muscles\]\]\n(?:[^\n]+\n)*", "", text, flags=re.M)
    return text.replace('angle_reference = "hanging"', 'angle_reference = "hanging"\nmuscles = []')


SEGMENT2 = '[[segments]]\nname = "forearm"'
JOINT2 = '[[joints]]\nname = "elbow"\nq_rest = 0.7853981633974483     # rad, pi/4, Section 3.4 (qr2)\n'
MOMENT_ARMS = r"^moment_arms = \[.*?^\]\n"

# (id, edit of the built-in text, substrings the one-line message must contain)
MALFORMED = [
    ("name_missing", sub('name = "rengifo2010"\n', ""), ["name", "missing"]),
    ("name_empty", sub('name = "rengifo2010"', 'name = ""'), ["name", "empty"]),
    ("name_blank", sub('name = "rengifo2010"', 'name = "   "'), ["name", "empty"]),
    ("name_int", sub('name = "rengifo2010"', "name = 2010"), ["name", "string"]),
    ("top_unknown_key", sub("gravity = 9.81", "gravty = 9.81\ngravity = 9.81"),
     ["gravty", "unknown field"]),
    ("gravity_negative", sub("gravity = 9.81", "gravity = -9.81"), ["gravity", ">= 0"]),
    ("gravity_string", sub("gravity = 9.81", 'gravity = "9.81"'), ["gravity", "number"]),
    ("gravity_bool", sub("gravity = 9.81", "gravity = true"), ["gravity", "number"]),
    ("gravity_nan", sub("gravity = 9.81", "gravity = nan"), ["gravity", "finite"]),
    ("gravity_missing", sub("gravity = 9.81", "# gravity"), ["gravity", "missing"]),
    ("angle_reference_bad", sub('"hanging"', '"vertical"'), ["angle_reference", "horizontal"]),
    ("segment_mass_zero", sub("mass = 1.8", "mass = 0.0"), ["segments[0]", "mass", "> 0"]),
    ("segment_mass_string", sub("mass = 1.6", 'mass = "1.6 kg"'), ["segments[1]", "mass"]),
    ("segment_length_negative", sub("length = 0.32", "length = -0.32"), ["length", "> 0"]),
    ("segment_com_beyond_length", sub("com = 0.16", "com = 0.5"), ["com", "<= length"]),
    ("segment_com_negative", sub("com = 0.16", "com = -0.01", 1), ["segments[1]", "com"]),
    ("segment_inertia_inf", sub("inertia = 0.015", "inertia = inf"), ["inertia", "finite"]),
    ("segment_inertia_missing", resub(r"^inertia = 0\.013[^\n]*\n", ""),
     ["segments[1]", "inertia", "missing"]),
    ("segment_unknown_field", sub(SEGMENT2, SEGMENT2 + '\ncolour = "red"'),
     ["segments[1]", "colour", "unknown field"]),
    ("three_segments", sub(SEGMENT2, '[[segments]]\nname = "hand"\nmass = 0.5\nlength = 0.1\n'
                                     'com = 0.05\ninertia = 0.001\n\n' + SEGMENT2),
     ["segments", "two-link", "exactly 2", "got 3"]),
    ("segment_duplicate_name", sub('name = "forearm"', 'name = "upper_arm"'),
     ["segments[1].name", "duplicate", "upper_arm"]),
    ("one_joint", sub(JOINT2, ""), ["joints", "two-link", "exactly 2", "got 1"]),
    ("joint_q_rest_string", sub("q_rest = 0.785", 'q_rest = "pi/4" # 0.785'),
     ["joints[1]", "q_rest", "number"]),
    ("joint_q_rest_nan", sub("q_rest = -0.7853981633974483", "q_rest = nan"),
     ["joints[0]", "q_rest", "finite"]),
    ("joint_duplicate_name", sub('name = "elbow"', 'name = "shoulder"'),
     ["joints[1].name", "duplicate"]),
    ("joint_unknown_field", sub('name = "elbow"', 'name = "elbow"\naxis = "z"'),
     ["joints[1]", "axis", "unknown field"]),
    ("muscle_fo_negative", sub("fo = 900.0", "fo = -3.0"),
     ["muscles[2]", "fo", "must be > 0, got -3.0"]),
    ("muscle_fo_zero", sub("fo = 2000.0", "fo = 0"), ["muscles[0]", "fo", "> 0"]),
    ("muscle_lo_zero", sub("lo = 0.17", "lo = 0.0"), ["muscles[4]", "lo", "> 0"]),
    ("muscle_ls_negative", sub("ls = 0.02", "ls = -0.02", 3), ["muscles[3]", "ls", "> 0"]),
    ("muscle_Kt_string", sub("\nKt = 37.5", '\nKt = "stiff"', 1), ["muscles[1]", "Kt", "number"]),
    ("muscle_Kt_misspelled", sub("\nKt = 37.5", "\nkt = 37.5", 5),
     ["muscles[5]", "unknown field 'kt' (did you mean 'Kt'?)", "(and 1 more problem)"]),
    ("muscle_tau_a_zero", sub("tau_a = 0.04", "tau_a = 0.0", 2), ["muscles[2]", "tau_a"]),
    ("muscle_tau_d_neg_inf", sub("tau_d = 0.07", "tau_d = -inf"), ["muscles[0]", "tau_d",
                                                                   "finite"]),
    ("muscle_lmt_rest_zero", sub("lmt_rest = 0.21", "lmt_rest = 0.0"),
     ["muscles[4]", "lmt_rest", "> 0"]),
    ("muscle_fo_missing", resub(r"^fo = 600\.0[^\n]*\n", ""), ["muscles[4]", "fo", "missing"]),
    ("muscle_unknown_field", sub("fo = 2000.0", "fooo = 2000.0\nfo = 2000.0", 1),
     ["muscles[1]", "unknown field 'fooo'"]),
    ("muscle_name_bool", sub('name = "m4_elbow_extensor"', "name = false"),
     ["muscles[3].name", "string"]),
    ("muscle_duplicate_name", sub('"m6_biarticular_extensor"', '"m5_biarticular_flexor"'),
     ["muscles[5].name", "duplicate", "m5_biarticular_flexor"]),
    ("no_muscles", drop_muscles, ["muscles", "at least one muscle"]),
    ("moment_arms_short_row", sub("0.03, -0.03]", "0.03]"),
     ["moment_arms", "2 x 6", "lengths [6, 5]"]),
    ("moment_arms_extra_row", sub("0.03, -0.03],", "0.03, -0.03], [0, 0, 0, 0, 0, 0],"),
     ["moment_arms", "2 x 6", "got 3 x 6"]),
    ("moment_arms_string", sub("0.02, -0.02]", '"0.02", -0.02]'), ["moment_arms[0][4]",
                                                                    "number"]),
    ("moment_arms_nan", sub("0.025, -0.025, 0.0", "0.025, nan, 0.0"),
     ["moment_arms[0][1]", "finite"]),
    ("moment_arms_missing", resub(MOMENT_ARMS, ""), ["moment_arms", "missing"]),
    ("moment_arms_scalar", resub(MOMENT_ARMS, "moment_arms = 0.025\n"),
     ["moment_arms", "array"]),
    ("not_toml", lambda t: t + "\nthis is not toml\n", ["not valid TOML"]),
    ("toml_duplicate_key", sub("mass = 1.8", "mass = 1.8\nmass = 2.0"), ["not valid TOML"]),
    ("moment_arms_flat", resub(MOMENT_ARMS, "moment_arms = [0.025, -0.025]\n"),
     ["moment_arms[0]", "must be an array, got 0.025"]),
]


def write_case(tmp_path, edit) -> Path:
    f = tmp_path / "arm.toml"
    text = edit(BUILTIN)
    assert text != BUILTIN
    f.write_text(text, encoding="utf-8")
    return f


@pytest.mark.parametrize("edit, expected", [c[1:] for c in MALFORMED],
                         ids=[c[0] for c in MALFORMED])
def test_malformed_file(tmp_path, edit, expected):
    f = write_case(tmp_path, edit)
    with pytest.raises(ModelFileError) as info:
        load_model(f)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{f}: "), msg
    for piece in expected:
        assert piece in msg, f"{piece!r} not in {msg!r}"
    assert "pydantic" not in msg and "Input should" not in msg


def test_malformed_cases_are_distinct():
    assert len({c[0] for c in MALFORMED}) == len(MALFORMED) >= 30
    assert len({c[1](BUILTIN) for c in MALFORMED}) == len(MALFORMED)


def test_not_utf8(tmp_path):
    f = tmp_path / "arm.toml"
    f.write_bytes(BUILTIN.encode().replace(b"upper_arm", b"upper_\xe9arm"))
    with pytest.raises(ModelFileError, match=r"arm\.toml: not UTF-8 text \(byte 0xe9"):
        load_model(f)


def test_more_problems_are_counted(tmp_path):
    text = BUILTIN.replace("fo = 900.0", "fo = -1.0")  # two muscles wrong
    with pytest.raises(ModelFileError, match=r"\(and 1 more problem\)$"):
        model_from_text(text, origin="two.toml")


def test_top_level_key_after_table_header_hint():
    text = BUILTIN + "\nangle_reference = 'hanging'\n"  # lands in the last [[muscles]]
    with pytest.raises(ModelFileError, match=r"muscles\[5\].*unknown field 'angle_reference'"
                                             r".*move top-level keys above"):
        model_from_text(text, origin="late.toml")


# --------------------------------------------------------------------------- fuzzing

TOKEN = re.compile(r'"[^"\n]*"|-?\d+(?:\.\d+)?(?:e-?\d+)?|\btrue\b|\bfalse\b')
TOKENS = [m.span() for m in TOKEN.finditer(BUILTIN)]
LINES = BUILTIN.splitlines(keepends=True)


@st.composite
def mutated(draw):
    if draw(st.booleans()):
        i, j = draw(st.sampled_from(TOKENS))
        new = draw(st.one_of(st.text(max_size=12), st.sampled_from(
            ["nan", "inf", "-inf", "0", "-1", "true", '""', "[]", "{}", "1e400", "'x'"])))
        return BUILTIN[:i] + new + BUILTIN[j:]
    k = draw(st.integers(0, len(LINES) - 1))
    return "".join(LINES[:k] + LINES[k + 1:])


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_fuzz_mutations_load_or_raise_model_file_error(text):
    try:
        m = model_from_text(text, origin="fuzz.toml")
    except ModelFileError as exc:
        msg = str(exc)
        assert msg.startswith("fuzz.toml: ") and "\n" not in msg
    else:
        assert isinstance(m, Model)


# --------------------------------------------------------------------------- CLI

def run(*args, cwd=None):
    return subprocess.run(NMSIM + list(args), capture_output=True, text=True, cwd=cwd,
                          timeout=60)


def test_cli_show_check_round_trip(tmp_path):
    shown = run("model", "show", "rengifo2010")
    assert shown.returncode == 0 and shown.stdout == BUILTIN
    (tmp_path / "arm.toml").write_text(shown.stdout, encoding="utf-8")
    checked = run("model", "check", "arm.toml", cwd=tmp_path)
    assert checked.returncode == 0, checked.stderr
    out = checked.stdout
    for piece in ("rengifo2010", "9.81", "hanging", "upper_arm", "forearm", "-45.00", "45.00",
                  "m3_elbow_flexor", "2000", "37.5", "+25.0", "-30.0", "lbar_rest", "1.000",
                  "at slack"):
        assert piece in out, piece
    assert len(out.splitlines()) < 50  # one screen


@pytest.mark.parametrize("content, expected", [
    (sub("fo = 900.0", "fo = -3.0")(BUILTIN), "muscles[2]"),
    ("this is not toml\n", "not valid TOML"),
    (None, "no such file"),
])
def test_cli_check_malformed_exit_2(tmp_path, content, expected):
    if content is not None:
        (tmp_path / "arm.toml").write_text(content, encoding="utf-8")
    r = run("model", "check", "arm.toml", cwd=tmp_path)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("nmsim: error: arm.toml: ")
    assert expected in lines[0]
    assert r.stdout == ""


def test_cli_show_unknown_exit_2():
    r = CliRunner().invoke(cli, ["model", "show", "nope"])
    assert r.exit_code == 2
    assert "nmsim: error:" in r.output and "rengifo2010" in r.output


def test_cli_check_tendon_below_slack(tmp_path):
    f = tmp_path / "slack.toml"
    f.write_text(BUILTIN.replace("lmt_rest = 0.13 ", "lmt_rest = 0.1  ", 1), encoding="utf-8")
    r = CliRunner().invoke(cli, ["model", "check", str(f)])
    assert r.exit_code == 0, r.output
    assert "slack by 30 mm" in r.output
