"""Safety and honesty at the edges (issue 12): every CLI case out of process.

One test runs each case of :data:`CASES` as a subprocess of the ``nmsim``
command and asserts: a user error exits 2 with exactly one line
``nmsim: error: ...`` and no traceback; nothing is written and no temporary
(``.partial``) file is left; a target that is not a regular file (``/dev/null``,
a FIFO, a directory, a symbolic link to a FIFO) is untouched, ``--force`` or
not. An injected internal error exits 1 with its traceback and a line saying
it is a bug; Ctrl-C, during import or during the run, exits 130 with one line.
A read-only directory is refused before the run (the time to fail is printed,
not asserted). Every case is a row of docs/robustness.md (S1-S...).
"""

from __future__ import annotations

import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

PY = sys.executable
NMSIM = [PY, "-m", "nmsim"]
SIM = ["simulate", "--criterion", "27", "--duration", "0.01"]
TIMEOUT = 120


def _run(args, cwd, env=None, prefix=()):
    t0 = time.perf_counter()
    proc = subprocess.run([*prefix, *NMSIM, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=TIMEOUT, env=env)
    return proc, time.perf_counter() - t0


def _snapshot(root: Path) -> dict:
    """Every entry under ``root`` (not following links) with its type and size."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            st = os.lstat(p)
            out[str(p.relative_to(root))] = (stat.S_IFMT(st.st_mode), st.st_size if stat.S_ISREG(st.st_mode) else 0,
                                             p.read_bytes() if stat.S_ISREG(st.st_mode) else None)
    return out


@pytest.fixture
def tree(tmp_path):
    """A working folder with the targets people hit late at night."""
    (tmp_path / "afile").write_text("a file, not a folder")
    os.mkfifo(tmp_path / "fifo")
    os.symlink("fifo", tmp_path / "link_to_fifo")
    os.symlink("nowhere.nc", tmp_path / "dangling.nc")
    (tmp_path / "adir").mkdir()
    (tmp_path / "adir" / "keep.txt").write_text("keep")
    (tmp_path / "old.nc").write_bytes(b"an earlier result")
    (tmp_path / "figs").mkdir()
    (tmp_path / "figs" / "fig3_force_length_velocity.png").write_bytes(b"an earlier figure")
    return tmp_path


# (id, arguments, words the error line must contain)
CASES = [
    ("dev-null-force", SIM + ["--out", "/dev/null", "--force"], ["/dev/null", "character device", "--force"]),
    ("fifo-force", SIM + ["--out", "fifo", "--force"], ["fifo", "FIFO", "not a regular file"]),
    ("symlink-to-fifo-force", SIM + ["--out", "link_to_fifo", "--force"], ["link_to_fifo", "FIFO"]),
    ("dangling-symlink", SIM + ["--out", "dangling.nc", "--force"], ["dangling.nc", "does not exist"]),
    ("directory", SIM + ["--out", "adir"], ["--out", "adir", "directory"]),
    ("parent-is-a-file", SIM + ["--out", "afile/x.nc"], ["afile/x.nc", "afile", "not a directory"]),
    ("proc", SIM + ["--out", "/proc/x.nc"], ["/proc/x.nc", "cannot create files in /proc"]),
    ("exists-no-force", SIM + ["--out", "old.nc"], ["old.nc", "exists", "--force"]),
    ("huge-duration", ["simulate", "--criterion", "27", "--duration", "1e6", "--out", "big.nc"],
     ["GiB", "--save-every", "--duration"]),
    ("huge-duration-save-every", ["simulate", "--criterion", "27", "--duration", "1e6", "--save-every", "1000",
                                  "--out", "big.nc"], ["trajectory", "--duration"]),
    ("figures-exists-no-force", ["figures", "--out", "figs"], ["fig3_force_length_velocity.png", "--force"]),
    ("plot-missing-result", ["plot", "nosuch.nc", "--out", "plots"], ["nosuch.nc", "no such file"]),
    ("reproduce-parent-is-a-file", ["reproduce", "--out", "afile/repro", "--no-progress"],
     ["afile/repro", "not a directory"]),
]


def test_cli_user_errors_out_of_process(tree):
    """Every case: exit 2, one line ``nmsim: error: ...`` naming the path the
    user gave, no traceback, nothing written, no temporary file left, special
    files untouched."""
    before = _snapshot(tree)
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(lambda c: _run(c[1], tree), CASES))
    problems = []
    for (name, args, words), (proc, wall) in zip(CASES, results):
        lines = proc.stderr.strip().splitlines()
        ok = (proc.returncode == 2 and len(lines) == 1 and lines[0].startswith("nmsim: error: ")
              and "Traceback" not in proc.stderr and all(w in lines[0] for w in words))
        print(f"{name}: exit {proc.returncode} in {wall:.2f} s: {proc.stderr.strip()}")
        if not ok:
            problems.append((name, proc.returncode, proc.stderr))
    assert not problems, problems
    assert _snapshot(tree) == before                       # nothing written, nothing replaced
    assert not [p for p in tree.rglob("*") if p.name.endswith(".partial")]
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    assert stat.S_ISFIFO(os.lstat(tree / "fifo").st_mode)


def _read_only_prefix():
    """Run the command so that a read-only folder is read-only for it: as root,
    without CAP_DAC_OVERRIDE (setpriv), else as is."""
    if os.geteuid() != 0:
        return ()
    exe = shutil.which("setpriv")
    if exe is None:
        pytest.skip("running as root without setpriv: a read-only folder is writable for root")
    return (exe, "--bounding-set", "-dac_override,-dac_read_search,-fowner", "--")


def test_cli_read_only_directory_fails_before_the_run(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        proc, wall = _run(["simulate", "--criterion", "27", "--duration", "5", "--out", "ro/x.nc"], tmp_path,
                          prefix=_read_only_prefix())
    finally:
        ro.chmod(0o755)
    print(f"read-only folder refused in {wall:.2f} s (whole process): {proc.stderr.strip()}")
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "ro/x.nc" in lines[0] and "Permission denied" in lines[0]
    assert list(ro.iterdir()) == []
    assert "run status" not in proc.stdout   # refused before the (5-s) run


_INJECT = """
import sys
sys.argv[0] = "nmsim"
import nmsim.simulation.api as api
def broken(*args, **kwargs):
    raise ValueError("injected internal error")
api.simulate = broken
from nmsim.cli.main import main
sys.exit(main(sys.argv[1:]))
"""


def test_cli_internal_error_is_reported_as_a_bug(tmp_path):
    """A ValueError from inside the run is not the user's: traceback, 'bug', exit 1, nothing written."""
    proc = subprocess.run([PY, "-c", _INJECT, *SIM, "--out", "x.nc"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=TIMEOUT)
    assert proc.returncode == 1, proc.stderr
    assert "Traceback (most recent call last)" in proc.stderr
    assert "ValueError: injected internal error" in proc.stderr
    assert "this is a bug in nmsim" in proc.stderr
    assert "nmsim: error:" not in proc.stderr
    assert list(tmp_path.iterdir()) == []


_INJECT_INTO = """
import importlib, sys
sys.argv[0] = "nmsim"
module, name = sys.argv.pop(1), sys.argv.pop(1)
def broken(*args, **kwargs):
    raise ValueError("injected internal error")
setattr(importlib.import_module(module), name, broken)
from nmsim.cli.main import main
sys.exit(main(sys.argv[1:]))
"""


def _ik_motion():
    from nmsim.analysis.track import ARM26_IK

    if not Path(ARM26_IK).is_file():
        pytest.skip(f"{ARM26_IK} is not on this machine")
    return str(ARM26_IK)


@pytest.mark.parametrize("module, name, command", [
    ("nmsim.simulation.api", "simulate", ["track", "--t-start", "0.5", "--t-end", "0.52"]),
    ("nmsim.analysis.static_optimization", "so_kernel", ["static-opt", "--t-start", "0.5", "--t-end", "0.52"]),
    ("nmsim.simulation.forward", "forward_kernel", ["forward", "--excitation", "0.1", "--duration", "0.01"]),
])
def test_cli_internal_error_in_a_workflow_is_reported_as_a_bug(tmp_path, module, name, command):
    """track, static-opt and forward validate their input before the run; a
    ValueError from inside the run is a bug (exit 1, traceback), never shown
    as the user's error."""
    args = command + (["--motion", _ik_motion()] if command[0] != "forward" else []) + ["--out", "x.nc"]
    proc = subprocess.run([PY, "-c", _INJECT_INTO, module, name, *args], cwd=tmp_path, capture_output=True,
                          text=True, timeout=TIMEOUT)
    assert proc.returncode == 1, proc.stderr
    assert "ValueError: injected internal error" in proc.stderr
    assert "this is a bug in nmsim" in proc.stderr
    assert "nmsim: error:" not in proc.stderr
    assert list(tmp_path.iterdir()) == []


_CTRL_C_AT_IMPORT = """
import sys
sys.argv[0] = "nmsim"
class Interrupt:
    def find_spec(self, name, path=None, target=None):
        if name == {module!r}:
            raise KeyboardInterrupt
sys.meta_path.insert(0, Interrupt())
from nmsim.cli.main import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("module", ["numba", "xarray"], ids=["importing-nmsim", "importing-the-command"])
def test_cli_ctrl_c_during_import_prints_no_traceback(tmp_path, module):
    """Ctrl-C while ``import nmsim`` runs (numba) or while the command imports
    its modules (xarray): one line, exit 130."""
    proc = subprocess.run([PY, "-c", _CTRL_C_AT_IMPORT.format(module=module), *SIM, "--out", "x.nc"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=TIMEOUT)
    assert proc.returncode == 130, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == ["nmsim: interrupted"]
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_while_an_extension_module_initializes_is_an_interruption():
    """Ctrl-C while Python initializes a compiled extension (scipy's, imported lazily by a
    command, on a loaded machine) surfaces as ``ImportError: initialization failed`` raised
    from the KeyboardInterrupt: exit 130 and one line, not a bug report; another ImportError
    is still a bug."""
    from click.testing import CliRunner

    from nmsim.cli.main import cli

    def make(interrupted):
        def boom():
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as ki:
                if interrupted:
                    raise ImportError("initialization failed") from ki
            raise ImportError("no module named 'nope'")
        return boom

    try:
        cli.command("_boom_interrupted")(make(True))
        cli.command("_boom_bug")(make(False))
        res, bug = (CliRunner().invoke(cli, [name]) for name in ("_boom_interrupted", "_boom_bug"))
    finally:
        cli.commands.pop("_boom_interrupted", None)
        cli.commands.pop("_boom_bug", None)
    assert res.exit_code == 130 and "nmsim: interrupted" in res.output and "Traceback" not in res.output
    assert bug.exit_code == 1 and "internal error" in bug.output


def test_cli_real_sigint_prints_no_traceback(tmp_path):
    """A real SIGINT a second in (while importing or running): exit 130, no traceback, nothing written.

    The child starts with SIGINT at its default disposition, as under a terminal: a test
    run started in the background of a non-interactive shell inherits SIGINT *ignored*,
    and then (rightly) so does nmsim, which would finish the run with exit 0."""
    p = subprocess.Popen([*NMSIM, "simulate", "--criterion", "27", "--duration", "5", "--out", "x.nc"],
                         cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(1.0)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=TIMEOUT)
    assert p.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    assert not (tmp_path / "x.nc").exists()
    assert not [q for q in tmp_path.iterdir() if q.name.endswith(".partial")]


def test_cli_help_lists_complete_one_line_summaries():
    proc = subprocess.run([*NMSIM, "--help"], capture_output=True, text=True, timeout=TIMEOUT,
                          env=dict(os.environ, COLUMNS="80"))
    assert proc.returncode == 0
    body = proc.stdout.split("Commands:")[1].strip("\n").splitlines()
    for line in body:
        assert line.startswith("  ") and not line.startswith("   "), f"wrapped or truncated: {line!r}"
        name, text = line.split(None, 1)
        assert text.endswith(".") and not text.endswith(("Figs.", "et al.")), (name, text)
        assert len(text) > 25, (name, text)
