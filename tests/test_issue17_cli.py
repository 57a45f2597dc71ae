"""Issue 17, the command-line items: what a new user met (motions in degrees, NaN
in a motion, a closed pipe, misleading messages, time spans, CMC's controls
file) and the package data the built-in models need."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import nmsim

PY = sys.executable
ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "nmsim"


def _cli(capsys, *args):
    """Run ``nmsim ARGS`` in this process: (exit status, stdout, stderr)."""
    from nmsim.cli.main import main

    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def _one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("nmsim: error: ")]
    assert len(errors) == 1 and "Traceback" not in err, err
    return errors[0]


# ------------------------------------------------------------------ item 10: package data
def test_arm26_motions_ship_with_the_package():
    """The motions the built-in arm26 needs are nmsim's package data, and no
    library source names the shared folder."""
    from nmsim.analysis.static_optimization import ARM26_MOTION
    from nmsim.analysis.track import ARM26_IK

    for path in (ARM26_IK, ARM26_MOTION):
        p = Path(path).resolve()
        assert p.is_file() and p.is_relative_to(Path(nmsim.__file__).resolve().parent), p
    assert "/work/shared" not in "".join(p.read_text() for p in SRC.rglob("*.py")
                                         if p.name not in ("opensim_files.py",))   # a +SKIP doctest there
    text = (ROOT / "pyproject.toml").read_text()
    assert '"motions/*.mot"' in text


# ------------------------------------------------------------------ item 15: a closed pipe
@pytest.mark.parametrize("args", [["model", "show", "rengifo2010"], ["--help"], ["simulate", "--list-criteria"]])
def test_closed_stdout_exits_quietly(tmp_path, args):
    """``nmsim ... | head -1``: a stdout whose reader has gone is no bug: no
    traceback, no message, exit 141 (128 + SIGPIPE)."""
    import os

    r, w = os.pipe()
    os.close(r)                                   # the reader is gone before nmsim writes
    try:
        proc = subprocess.run([PY, "-m", "nmsim", *args], stdout=w, stderr=subprocess.PIPE, text=True,
                              cwd=tmp_path, timeout=120)
    finally:
        os.close(w)
    assert proc.returncode == 141, proc.stderr
    assert proc.stderr == ""
