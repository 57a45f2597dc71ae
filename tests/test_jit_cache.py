"""The on-disk JIT cache of nmsim's functions is keyed on nmsim's sources; it is
scoped to nmsim (numba's process-wide folder is left alone), and the user's
choice wins."""

import os
import subprocess
import sys

from nmsim import _jit_cache

#: In a fresh process: numba's global CACHE_DIR, the cache folder of one of
#: nmsim's compiled functions, and that of a cache=True function of another
#: module defined after ``import nmsim``.
_PROBE = r"""
import sys, importlib.util
import nmsim
import numba.core.config as config
from numba.core.registry import CPUDispatcher
import nmsim.control.force_sharing.qp as qp
disp = next(v for v in vars(qp).values() if isinstance(v, CPUDispatcher) and v._cache is not None
            and hasattr(v._cache, "cache_path"))
spec = importlib.util.spec_from_file_location("other", sys.argv[1])
other = importlib.util.module_from_spec(spec)
spec.loader.exec_module(other)
print(repr(config.CACHE_DIR))
print(disp._cache.cache_path)
print(other.f._cache.cache_path)
"""

_OTHER = "from numba import njit\n\n@njit(cache=True)\ndef f(x):\n    return x + 1\n"


def _probe(tmp_path, env):
    other = tmp_path / "other_pkg" / "other.py"
    other.parent.mkdir(exist_ok=True)
    other.write_text(_OTHER)
    out = subprocess.run([sys.executable, "-c", _PROBE, str(other)], env=env, capture_output=True, text=True,
                         check=True, timeout=300)
    global_dir, nmsim_dir, other_dir = out.stdout.strip().splitlines()[-3:]
    return global_dir, nmsim_dir, other_dir, other


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", _jit_cache.ENV_OPT_OUT)}
    env.update(extra)
    return env


def test_cache_folder_is_named_after_the_sources_and_scoped_to_nmsim(tmp_path):
    global_dir, nmsim_dir, other_dir, other = _probe(tmp_path, _env(XDG_CACHE_HOME=str(tmp_path / "xdg")))
    assert global_dir == "''"                      # numba's process-wide setting untouched
    assert nmsim_dir.startswith(str(tmp_path / "xdg" / "nmsim" / "numba" / _jit_cache.source_fingerprint()))
    assert other_dir == str(other.parent / "__pycache__")   # another package: numba's own choice


def test_user_cache_dir_wins(tmp_path):
    mine = tmp_path / "mine"
    global_dir, nmsim_dir, other_dir, _ = _probe(tmp_path, _env(NUMBA_CACHE_DIR=str(mine)))
    assert global_dir == repr(str(mine))
    assert nmsim_dir.startswith(str(mine)) and other_dir.startswith(str(mine))


def test_opt_out_leaves_nmsim_to_numba(tmp_path):
    _, nmsim_dir, _, _ = _probe(tmp_path, _env(**{_jit_cache.ENV_OPT_OUT: "numba",
                                                   "XDG_CACHE_HOME": str(tmp_path / "xdg")}))
    assert nmsim_dir.endswith("__pycache__") and "xdg" not in nmsim_dir


def test_fingerprint_changes_with_the_source(tmp_path, monkeypatch):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "a.py").write_text("x = 1\n")
    monkeypatch.setattr(_jit_cache, "_PACKAGE", pkg)
    before = _jit_cache.source_fingerprint()
    (pkg / "a.py").write_text("x = 2\n")
    assert _jit_cache.source_fingerprint() != before
