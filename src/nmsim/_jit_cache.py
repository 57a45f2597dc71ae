"""Where numba keeps nmsim's compiled code: a folder named after the source it
was compiled from.

numba's ``cache=True`` checks only the file that defines each function, so
after an edit of, say, the QP solver the cached closed-loop kernel (which
inlines it) would silently run the old code. Keying the whole cache folder on a
fingerprint of nmsim's sources makes any edit start a fresh cache.

A ``NUMBA_CACHE_DIR`` set by the user wins. Otherwise the folder is
``$XDG_CACHE_HOME/nmsim/numba/<fingerprint>`` (``~/.cache`` by default); this
sets numba's process-wide cache folder, so other ``cache=True`` functions of
the same process are cached there too.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def source_fingerprint() -> str:
    """First 16 hex digits of the SHA-1 of every ``.py`` file of the package."""
    h = hashlib.sha1()
    for path in sorted(_PACKAGE.rglob("*.py")):
        h.update(path.relative_to(_PACKAGE).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """The folder nmsim asks numba to cache compiled code in."""
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "nmsim" / "numba" / source_fingerprint()


def configure() -> None:
    """Point numba's cache at :func:`cache_dir` unless the user chose a folder.
    Must run before the first ``@njit(cache=True)`` function is defined."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    import numba.core.config as config

    if config.CACHE_DIR:
        return
    config.CACHE_DIR = str(cache_dir())
