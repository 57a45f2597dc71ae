"""Where numba keeps nmsim's compiled code: a folder named after the source it
was compiled from, for nmsim's own functions only.

numba's ``cache=True`` checks only the file that defines each function, so
after an edit of, say, the QP solver the cached closed-loop kernel (which
inlines it) would silently run the old code. Keying nmsim's cache folder on a
fingerprint of nmsim's sources makes any edit start a fresh cache.

The folder is ``$XDG_CACHE_HOME/nmsim/numba/<fingerprint>`` (``~/.cache`` by
default). It is applied through a numba *cache locator* that answers only for
functions defined in nmsim's own source files: numba's process-wide setting
``numba.config.CACHE_DIR`` is left alone, so the ``cache=True`` functions of
other packages in the same process are cached where numba would cache them
anyway. Opting out:

- ``NUMBA_CACHE_DIR`` (or ``numba.config.CACHE_DIR``) set by the user wins, for
  nmsim's functions too;
- ``NMSIM_NUMBA_CACHE=numba`` leaves nmsim's functions to numba's own locators
  (next to the sources, in ``__pycache__``), with the stale-code risk above.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
#: Environment variable: ``numba`` turns nmsim's cache locator off.
ENV_OPT_OUT = "NMSIM_NUMBA_CACHE"

_fingerprint: str | None = None


def source_fingerprint() -> str:
    """First 16 hex digits of the SHA-1 of every ``.py`` file of the package."""
    h = hashlib.sha1()
    for path in sorted(_PACKAGE.rglob("*.py")):
        h.update(path.relative_to(_PACKAGE).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """The folder nmsim's compiled functions are cached in."""
    global _fingerprint
    if _fingerprint is None:
        _fingerprint = source_fingerprint()
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "nmsim" / "numba" / _fingerprint


def _in_package(py_file: str) -> bool:
    try:
        Path(py_file).resolve().relative_to(_PACKAGE)
    except (ValueError, OSError):
        return False
    return True


def _make_locator():
    from numba.core import caching, config

    base = getattr(caching, "UserProvidedCacheLocator", None) or caching._UserProvidedCacheLocator

    class NmsimCacheLocator(base):
        """numba cache locator for functions in nmsim's sources: :func:`cache_dir`."""

        def __init__(self, py_func, py_file):
            super().__init__(py_func, py_file)
            rel = Path(py_file).resolve().parent.relative_to(_PACKAGE).as_posix()
            self._cache_path = os.path.join(cache_dir(), rel.replace("/", "_") or "nmsim")

        @classmethod
        def from_function(cls, py_func, py_file):
            if config.CACHE_DIR or os.environ.get(ENV_OPT_OUT) == "numba" or not _in_package(py_file):
                return None   # the user's folder, or not nmsim's function: numba decides
            self = cls(py_func, py_file)
            try:
                self.ensure_cache_path()
            except OSError:
                return None
            return self

    return NmsimCacheLocator


def is_cached(module: str, function: str) -> bool | None:
    """Whether nmsim's cache folder holds the compiled ``function`` of
    ``module`` (a path below the package, e.g. ``"simulation/kernel"``), so
    that its first call loads it instead of compiling it: True or False; None
    when nmsim's locator is not the one in charge (``NUMBA_CACHE_DIR`` or
    ``NMSIM_NUMBA_CACHE=numba``: numba decides where, and nmsim does not know)."""
    from numba.core import config

    if config.CACHE_DIR or os.environ.get(ENV_OPT_OUT) == "numba":
        return None
    folder, _, name = module.rpartition("/")
    path = cache_dir() / (folder.replace("/", "_") or "nmsim")
    return any(path.glob(f"{name}.{function}-*.nbi"))


def locator_installed() -> bool:
    """True if nmsim's locator is first in numba's list of cache locators."""
    from numba.core import caching

    impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl
    return bool(impl._locator_classes) and impl._locator_classes[0].__name__ == "NmsimCacheLocator"


def configure() -> None:
    """Put nmsim's cache locator first in numba's list of locators (once). Must
    run before the first ``@njit(cache=True)`` function of nmsim is defined;
    ``import nmsim`` does it. numba's global ``CACHE_DIR`` is not changed."""
    from numba.core import caching

    if locator_installed():
        return
    impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl
    impl._locator_classes.insert(0, _make_locator())
