"""The on-disk JIT cache is keyed on nmsim's sources, and the user's choice wins."""

import os
import subprocess
import sys

from nmsim import _jit_cache


def _cache_dir_in_fresh_process(env):
    code = "import nmsim, numba.core.config as c; print(c.CACHE_DIR)"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return out.stdout.strip()


def test_cache_folder_is_named_after_the_sources(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    got = _cache_dir_in_fresh_process(env)
    assert got == str(tmp_path / "nmsim" / "numba" / _jit_cache.source_fingerprint())


def test_user_cache_dir_wins(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "mine"))
    assert _cache_dir_in_fresh_process(env) == str(tmp_path / "mine")


def test_fingerprint_changes_with_the_source(tmp_path, monkeypatch):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "a.py").write_text("x = 1\n")
    monkeypatch.setattr(_jit_cache, "_PACKAGE", pkg)
    before = _jit_cache.source_fingerprint()
    (pkg / "a.py").write_text("x = 2\n")
    assert _jit_cache.source_fingerprint() != before
