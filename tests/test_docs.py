"""Every fenced example in README.md and docs/*.md runs as written (issue 17 #16).

Each block's info string says what it is, and a block without one fails:

- ``python``: executed in order, one namespace per Markdown file;
- ``toml``: a model file is loaded by :func:`nmsim.models.loader.model_from_text`, a
  sweep spec by :func:`nmsim.sweep.spec_from_text`; a fragment (a muscle's
  ``[muscles.path]``, a ``[path_box]``, one sweep parameter) is put into a
  built-in model or into the example spec and loaded the same way;
- ``bash``: each ``nmsim ...`` command (``\\`` continuations joined, comments
  dropped, ``> FILE`` written, ``&&`` chains in order) runs through the CLI and
  must exit 0; any other command, and the few ``nmsim`` commands too long for a
  test, must be in :data:`SKIP` with the reason;
- ``text``: output or a file layout, not run.

All blocks of one file run in one temporary folder, in order, as a reader who
follows the page in one folder would run them. The folder holds the files the
pages name but do not make (:func:`_fixtures`): OpenSim's arm26 example files,
and the example spec of docs/sweeps.md as ``SPEC.toml`` and ``spec.toml``. A
block that names a file this machine cannot supply is skipped, said in the
test's output. A failing example is fixed in the page, never here.
"""

from __future__ import annotations

import contextlib
import copy
import io
import os
import re
import shlex
import shutil
import time
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = ["README.md"] + sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md"))
LANGS = ("python", "toml", "bash", "text")
#: OpenSim's arm26 example (Models/Arm26 and the CMC tutorial; README.md says where
#: they come from), where this machine keeps them; NMSIM_ARM26_DIR overrides.
ARM26_DIR = Path(os.environ.get("NMSIM_ARM26_DIR", "/work/shared/opensim/arm26"))
ARM26_FILES = ("arm26.osim", "arm26_InverseKinematics.mot", "std_arm26_CMC_states.sto")
#: OpenSim's Gait10dof18musc pipeline (docs/walking.md), where this machine keeps it; NMSIM_OPENSIM_GAIT
#: overrides. The pages name its files by their bare names.
GAIT_DIR = Path(os.environ.get("NMSIM_OPENSIM_GAIT", "/work/shared/opensim/gait10dof18musc"))
GAIT_FILES = ("subject01.osim", "IK/subject01_walk_IK.mot", "ExperimentalData/subject01_walk_grf.xml",
              "ExperimentalData/subject01_walk_grf.mot", "gait10dof_Reserve_Actuators.xml",
              "RRA/subject_adjusted_Kinematics_q.sto", "../models/Gait10dof18musc/gait10dof18musc.osim",
              "../models/Gait10dof18musc/subject01_metabolics_spring.osim")

#: Commands not run, by the start of the command (after continuations are
#: joined), with the reason. Keep it short: a command that can run in a test runs.
SKIP = {
    "pip install": "installs the package (the test runs in the installed package)",
    "python -m pytest": "the whole test suite, this test among them",
    "python benchmarks/bench.py": "the benchmark: ~3 min, and its numbers are the point",
    "python benchmarks/model_library.py": "needs OpenSim and its 35-file model library; its numbers are the point",
    "python benchmarks/path_fit.py": "needs OpenSim and its model library (minutes); its numbers are the point",
    "python -m benchmarks.opensim": "runs OpenSim's CMC and SO side by side (minutes)",
    "python scripts/calibrate.py": "the reproduction's calibration sweeps (tens of minutes)",
    "python scripts/diagnose_tracking.py": "the reproduction's evidence runs (minutes)",
    "dask scheduler": "starts a scheduler that serves until killed",
    "dask worker": "needs the scheduler above",
    "nmsim sweep SPEC.toml --out RESULTS.zarr --scheduler tcp://HOST:": "HOST is a placeholder",
    "nmsim sweep SPEC.toml --out RESULTS.zarr --scheduler tcp://10.0.0.1:": "a cluster's address",
    "nmsim sensitivity --out DIR": "~4,600 5-s runs (minutes); --print-spec below runs",
    "nmsim experiment curl-field": "runs in tests/test_experiments.py, which asserts its claims",
    "nmsim experiment noise": "runs in tests/test_experiments.py (and its CLI there), which asserts its claims",
    "nmsim experiment delay": "~20 min (the loop at 50 and 100 kHz); tests/test_experiments.py asserts its claim "
                              "on one case and its CLI",
}
#: ...except these, which start like a skipped command but are run.
RUN_ANYWAY = ("nmsim sensitivity --out DIR --print-spec",)


# --------------------------------------------------------------------------- reading pages

def blocks(page: str) -> list[tuple[int, str, str]]:
    """(line, info string, text) of every fenced block of ``page``."""
    lines = (ROOT / page).read_text(encoding="utf-8").splitlines()
    out, i = [], 0
    while i < len(lines):
        m = re.match(r"^(\s*)```(.*)$", lines[i])
        if m:
            indent, info, start, body = len(m.group(1)), m.group(2).strip(), i + 1, []
            i += 1
            while i < len(lines) and lines[i].strip() != "```":
                body.append(lines[i][indent:] if lines[i][:indent].isspace() else lines[i].lstrip())
                i += 1
            out.append((start, info, "\n".join(body) + "\n"))
        i += 1
    return out


def commands(text: str) -> list[tuple[list[str], bool]]:
    """The commands of a bash block as (tokens, whether it follows ``&&``):
    continuations joined, comments and blank lines dropped."""
    out, cur = [], ""
    for line in text.splitlines():
        if line.rstrip().endswith("\\"):
            cur += line.rstrip()[:-1] + " "
            continue
        tokens, cur, chained = shlex.split(cur + line, comments=True), "", False
        while tokens:
            k = tokens.index("&&") if "&&" in tokens else len(tokens)
            out.append((tokens[:k], chained))
            tokens, chained = tokens[k + 1:], True
    return out


def example_spec() -> str:
    """docs/sweeps.md's example spec (its first toml block with a model and parameters)."""
    for _, info, text in blocks("docs/sweeps.md"):
        if info == "toml" and "model" in (d := tomllib.loads(text)) and "parameters" in d:
            return text
    raise AssertionError("docs/sweeps.md has no example spec")


def _fixtures(folder: Path) -> set[str]:
    """Put the files the pages name into ``folder``; return the names it lacks."""
    missing = set()
    (folder / "opensim_arm26").mkdir()
    for name in ARM26_FILES:
        src = ARM26_DIR / name
        if name == "arm26_InverseKinematics.mot" and not src.is_file():
            src = ROOT / "src/nmsim/models/builtin/motions" / name      # shipped with nmsim
        if src.is_file():
            shutil.copy(src, folder / name)
            shutil.copy(src, folder / "opensim_arm26" / name)
        else:
            missing.add(name)
    try:
        import opensim  # noqa: F401
    except ImportError:
        missing.add("import-osim")
    for rel in GAIT_FILES:
        src = GAIT_DIR / rel
        if src.is_file():
            shutil.copy(src, folder / src.name)
        else:
            missing.add(src.name)
    for name in ("SPEC.toml", "spec.toml"):
        (folder / name).write_text(example_spec(), encoding="utf-8")
    return missing


# --------------------------------------------------------------------------- running blocks

def run_python(text: str, where: str, ns: dict) -> None:
    with contextlib.redirect_stdout(io.StringIO()):
        exec(compile(text, where, "exec"), ns)


def _base_model_dict(names: set[str], segments: set[str] = frozenset()) -> dict:
    """The format-2 dict of the first built-in model that has the joints ``names`` and the
    segments ``segments``."""
    from nmsim.models.loader import load_model, model_to_dict

    for ref in ("rengifo2010", "arm3", "arm26"):
        d = model_to_dict(load_model(ref))
        if names <= {j["name"] for j in d["joints"]} and segments <= {s["name"] for s in d["segments"]}:
            return d
    raise AssertionError(f"no built-in model has the joints {sorted(names)} and the segments {sorted(segments)}")


def run_toml(text: str, where: str) -> None:
    from nmsim.models.loader import model_from_dict, model_from_text
    from nmsim.sweep import load_spec, spec_from_text

    d = tomllib.loads(text)
    if "model" in d:                                        # a sweep spec
        spec_from_text(text, where)
    elif {"format", "segments", "joints"} & set(d):         # a model file
        model_from_text(text, where)
    elif set(d) == {"muscles"} and set(d["muscles"]) == {"path"}:     # one muscle's path
        path = d["muscles"]["path"]
        names = set(path.get("coordinates", ())) | set(path.get("moment_arms", {}))
        base = _base_model_dict(names)
        i = max(range(len(base["muscles"])), key=lambda k: len(names & _crossed(base["muscles"][k])))
        base["muscles"][i]["path"] = path
        model_from_dict(base, where)
    elif set(d) in ({"forces"}, {"actuators"}, {"frames"}):            # force elements, actuators, frames
        [kind] = d
        bodies = {f[k] for f in d[kind] for k in ("body", "body_b", "segment") if k in f} - {"ground"}
        base = _base_model_dict({f["coordinate"] for f in d[kind] if "coordinate" in f}, bodies)
        base[kind] = d[kind]
        model_from_dict(base, where)
    elif set(d) == {"path_box"}:
        base = _base_model_dict(set(d["path_box"]))
        base["path_box"] = d["path_box"]
        model_from_dict(base, where)
    elif len(d) == 1 and isinstance(next(iter(d.values())), dict):     # one sweep parameter
        spec = copy.deepcopy(tomllib.loads(example_spec()))
        spec["sample"] = {"method": "random", "n": 4}
        spec["parameters"] = d
        load_spec(spec)
    else:
        raise AssertionError(f"{where}: a toml block that is no model file, spec or known fragment "
                             f"(keys {sorted(d)}): teach run_toml what it is")


def _crossed(muscle: dict) -> set[str]:
    p = muscle["path"]
    return set(p.get("coordinates", ())) | set(p.get("moment_arms", {}))


def skip_reason(cmd: list[str]) -> str | None:
    line = " ".join(cmd)
    if line.startswith(RUN_ANYWAY):
        return None
    return next((why for start, why in SKIP.items() if line.startswith(start)), None)


def run_nmsim(cmd: list[str], where: str) -> None:
    from click.testing import CliRunner

    from nmsim.cli.main import cli

    args, target = cmd[1:], None
    if ">" in args:
        k = args.index(">")
        assert k == len(args) - 2, f"{where}: only '> FILE' at the end is supported: {shlex.join(cmd)}"
        args, target = args[:k], args[k + 1]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, (f"`{shlex.join(cmd)}` exited {res.exit_code}:\n{res.output[-3000:]}"
                                + (f"\n{res.exception!r}" if res.exception and res.exit_code == 1 else ""))
    if target:
        Path(target).write_text(res.stdout, encoding="utf-8")


# --------------------------------------------------------------------------- the tests

def test_every_block_says_what_it_is():
    bad = [f"{page}:{line}: ```{info}" for page in PAGES for line, info, _ in blocks(page) if info not in LANGS]
    assert not bad, "tag these blocks python, toml, bash or text:\n" + "\n".join(bad)


def test_there_are_examples():
    kinds = [info for page in PAGES for _, info, _ in blocks(page)]
    assert kinds.count("python") >= 8 and kinds.count("bash") >= 10 and kinds.count("toml") >= 5


def test_skip_list_is_used():
    """Every entry of SKIP names a command that is in some page (no stale entries)."""
    cmds = [" ".join(c) for page in PAGES for _, info, text in blocks(page) if info == "bash"
            for c, _ in commands(text)]
    unused = [s for s in SKIP if not any(c.startswith(s) for c in cmds)]
    assert not unused, f"SKIP entries that match no command: {unused}"


@pytest.mark.parametrize("page", PAGES)
def test_page_examples_run(page, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    missing = _fixtures(tmp_path)
    ns = {"__name__": "__docs__"}
    failures, skipped, timings, ran = [], [], [], 0
    for line, info, text in blocks(page):
        where = f"{page}:{line}"
        if info == "text":
            continue
        try:
            t0 = time.perf_counter()
            if info == "python":
                lacks = sorted(m for m in missing if m in text)
                if lacks:
                    skipped.append(f"{where}: this machine lacks {lacks}")
                    continue
                run_python(text, where, ns)
                ran += 1
                timings.append(f"{where}: python {time.perf_counter() - t0:.1f} s")
            elif info == "toml":
                run_toml(text, where)
                ran += 1
            elif info == "bash":
                skipped_last = False
                for cmd, chained in commands(text):
                    why = skip_reason(cmd) or (f"this machine lacks {sorted(missing & set(cmd))}"
                                               if missing & set(cmd) else None)
                    why = why or ("follows a skipped command with &&" if chained and skipped_last else None)
                    skipped_last = bool(why)
                    if why:
                        skipped.append(f"{where}: `{shlex.join(cmd)}`: {why}")
                        continue
                    assert cmd[0] == "nmsim", (f"`{shlex.join(cmd)}` is no nmsim command: add it to "
                                               f"SKIP with the reason, or change the page")
                    t0 = time.perf_counter()
                    run_nmsim(cmd, where)
                    ran += 1
                    timings.append(f"{where}: `{shlex.join(cmd)}` {time.perf_counter() - t0:.1f} s")
        except Exception as exc:                     # every failing example of the page, not only the first
            failures.append(f"{where} ({info}): {type(exc).__name__}: {str(exc)[:2000]}")
    with capsys.disabled():
        for s in skipped:
            print(f"\n  skipped {s}", end="")
        for s in timings:
            print(f"\n  ran {s}", end="")
    assert not failures, f"{len(failures)} example(s) of {page} fail:\n\n" + "\n\n".join(failures)
    assert ran or skipped or not [b for b in blocks(page) if b[1] != "text"]


def test_version_is_the_changelogs():
    """nmsim.__version__, pyproject.toml and CHANGELOG.md's newest entry agree (issue 17 #12)."""
    import nmsim

    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    newest = re.search(r"^## (\S+)", (ROOT / "CHANGELOG.md").read_text(encoding="utf-8"), re.M).group(1)
    assert nmsim.__version__ == project["version"] == newest
