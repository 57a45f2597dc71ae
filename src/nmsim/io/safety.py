"""Safe output targets: checked before any work, written atomically, and never
anything but a regular file (or, for a Zarr store, a directory) replaced.

Every writer of nmsim (NetCDF, figures, ``summary.json``, ``.sto``, Zarr) goes
through :func:`atomic_write`, and every command checks its targets with
:func:`check_output_target` before it starts computing, so a bad ``--out`` fails
at once, in one line naming the path the user gave.

Rules, whatever ``force`` says:

1. A target that exists and is not a regular file (a character or block device
   such as ``/dev/null``, a FIFO, a socket, a directory) is refused. For
   ``kind="directory"`` (a Zarr store) an existing directory is allowed only if
   it is empty or a Zarr store.
2. A symbolic link is written *through*: the regular file it names is replaced
   and the link is kept. A link to anything else, or to nothing, is refused.
3. The folder of the target must exist or be creatable, and must accept new
   files: this is probed by creating (and at once removing) an empty temporary
   file in the nearest existing folder, which also catches read-only file
   systems and ``/proc``, where permission bits say nothing.
4. An existing regular file (or non-empty store) is replaced only with
   ``force=True`` (CLI: ``--force``).

>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> check_output_target(d / "new" / "run.nc").name
'run.nc'
>>> _ = atomic_write(d / "a.txt", lambda tmp: pathlib.Path(tmp).write_text("one"))
>>> atomic_write(d / "a.txt", lambda tmp: None)
Traceback (most recent call last):
...
nmsim.errors.OutputExistsError: .../a.txt exists; pass force=True to overwrite it
>>> sorted(p.name for p in d.iterdir())   # no temporary file left, no folder made
['a.txt']
"""

from __future__ import annotations

import os
import shutil
import stat
import tempfile
from pathlib import Path

from nmsim.errors import OutputExistsError, OutputPathError

__all__ = ["KINDS", "atomic_write", "check_output_folder", "check_output_target", "describe_file_type",
           "is_zarr_store"]

#: What a target may be: a regular file, or a directory (a Zarr store).
KINDS = ("file", "directory")
#: Files that mark a directory as a Zarr store (v2 group/array metadata, v3 metadata).
ZARR_MARKERS = (".zgroup", ".zarray", "zarr.json")
#: Suffix of the temporary files and folders written next to a target.
PARTIAL_SUFFIX = ".partial"


def describe_file_type(mode: int) -> str:
    """``"a FIFO"``, ``"a character device"``... for an ``st_mode``.

    >>> import stat
    >>> describe_file_type(stat.S_IFIFO), describe_file_type(stat.S_IFCHR)
    ('a FIFO (named pipe)', 'a character device')
    """
    for test, name in ((stat.S_ISREG, "a regular file"), (stat.S_ISDIR, "a directory"),
                       (stat.S_ISLNK, "a symbolic link"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def is_zarr_store(path) -> bool:
    """True if ``path`` is a directory holding Zarr metadata (:data:`ZARR_MARKERS`)."""
    p = Path(path)
    return p.is_dir() and any((p / m).is_file() for m in ZARR_MARKERS)


def _force_hint(what: str) -> tuple[str, str]:
    return (f"{what}; pass force=True to overwrite it", f"{what}; pass --force to overwrite it")


def _fail(message: str, cli: str | None = None, errno: int | None = None):
    raise OutputPathError(message, errno=errno, cli_message=cli)


def _check_existing(shown: str, target: Path, st: os.stat_result, *, force: bool, kind: str,
                    via: str = "") -> None:
    """Rules 1 and 4 for a target that exists (``st`` from ``os.stat``)."""
    mode = st.st_mode
    if kind == "directory":
        if stat.S_ISDIR(mode):
            if is_zarr_store(target):
                if not force:
                    api, cli = _force_hint(f"{shown} exists (a Zarr store)")
                    raise OutputExistsError(api, errno=17, cli_message=cli)
                return
            if not any(target.iterdir()):
                return
            _fail(f"{shown}{via} is a directory that is neither empty nor a Zarr store; "
                  "refusing to replace it")
        _fail(f"{shown}{via} is {describe_file_type(mode)}, not a directory; refusing to replace it "
              "(even with force=True)",
              f"{shown}{via} is {describe_file_type(mode)}, not a directory; refusing to replace it "
              "(even with --force)")
    if not stat.S_ISREG(mode):
        _fail(f"{shown}{via} is {describe_file_type(mode)}, not a regular file; refusing to replace it "
              "(even with force=True)",
              f"{shown}{via} is {describe_file_type(mode)}, not a regular file; refusing to replace it "
              "(even with --force)")
    if not force:
        api, cli = _force_hint(f"{shown} exists")
        raise OutputExistsError(api, errno=17, cli_message=cli)


def _check_folder(shown: str, folder: Path) -> None:
    """Rule 3: ``folder`` exists (or can be made below its nearest existing
    ancestor) and accepts new files."""
    probe_dir = folder
    while True:
        try:
            st = os.stat(probe_dir)
            break
        except FileNotFoundError:
            if probe_dir.parent == probe_dir:
                _fail(f"cannot write {shown}: no existing folder above it")
            probe_dir = probe_dir.parent
        except NotADirectoryError:
            # some component of probe_dir is a file: find it
            probe_dir = probe_dir.parent
        except OSError as exc:
            _fail(f"cannot write {shown}: {probe_dir}: {exc.strerror or exc}", errno=exc.errno)
    if not stat.S_ISDIR(st.st_mode):
        _fail(f"cannot write {shown}: {probe_dir} is {describe_file_type(st.st_mode)}, not a directory",
              errno=20)
    try:
        fd, probe = tempfile.mkstemp(prefix=".nmsim-probe-", suffix=PARTIAL_SUFFIX, dir=probe_dir)
    except OSError as exc:
        what = (f"cannot create files in {probe_dir}" if probe_dir == folder
                else f"{folder} does not exist and cannot be created in {probe_dir}")
        _fail(f"cannot write {shown}: {what}: {exc.strerror or exc}", errno=exc.errno)
    os.close(fd)
    os.unlink(probe)


def check_output_target(path, *, force: bool = False, kind: str = "file") -> Path:
    """Check, before any work, that ``path`` may be written; return the path to
    write (for a symbolic link: the regular file it names).

    ``kind`` is ``"file"`` (NetCDF, PNG, JSON, ``.sto``) or ``"directory"`` (a
    Zarr store). Raises :class:`~nmsim.errors.OutputExistsError` (also a
    ``FileExistsError``) if the target exists and ``force`` is false, and
    :class:`~nmsim.errors.OutputPathError` (an ``OSError``) for a target that
    may never be replaced or a folder that cannot take it. Messages are one line
    and name ``path`` as given. Nothing is created.

    >>> check_output_target("/dev/null", force=True)
    Traceback (most recent call last):
    ...
    nmsim.errors.OutputPathError: /dev/null is a character device, not a regular file; refusing to replace it (even with force=True)
    """
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__} {path!r}")
    if not isinstance(force, bool):
        raise TypeError(f"force must be True or False, got {force!r}")
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    shown = os.fspath(path)
    if not shown:
        _fail("the output path is empty")
    target = Path(path)
    try:
        lst = os.lstat(target)
    except FileNotFoundError:
        lst = None
    except NotADirectoryError:
        lst = None   # a parent component is a file: reported by _check_folder
    except OSError as exc:
        _fail(f"cannot write {shown}: {exc.strerror or exc}", errno=exc.errno)
    via = ""
    if lst is not None and stat.S_ISLNK(lst.st_mode):
        real = Path(os.path.realpath(target))
        try:
            st = os.stat(real)
        except OSError:
            _fail(f"{shown} is a symbolic link to {real}, which does not exist; refusing to write through it")
        _check_existing(shown, real, st, force=force, kind=kind, via=f" (a symbolic link to {real})")
        target = real
    elif lst is not None:
        _check_existing(shown, target, lst, force=force, kind=kind)
    _check_folder(shown, target.parent)
    return target


def check_output_folder(path) -> Path:
    """Check, before any work, that ``path`` is a folder to write files into:
    an existing directory (or a link to one) that accepts new files, or a
    missing one that can be created. Existing files in it are not looked at
    (check each target with :func:`check_output_target`). Nothing is created.

    >>> check_output_folder("/proc/nmsim-out")
    Traceback (most recent call last):
    ...
    nmsim.errors.OutputPathError: cannot write /proc/nmsim-out: /proc/nmsim-out does not exist and cannot be created in /proc: No such file or directory
    """
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__} {path!r}")
    shown = os.fspath(path)
    if not shown:
        _fail("the output folder is empty")
    _check_folder(shown, Path(path))
    return Path(path)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path, write, *, force: bool = False, kind: str = "file") -> Path:
    """Write ``path`` atomically: ``write(tmp)`` fills a temporary file (or, for
    ``kind="directory"``, a temporary folder) next to the target, which is then
    renamed onto it (``write`` gets the temporary's path as a ``str``; for a
    folder it exists and is empty). The target is checked by :func:`check_output_target` before
    and again just before the rename (it may have appeared during a long
    write). On any failure, Ctrl-C included, the temporary is removed and an
    existing target is left as it was; an ``OSError`` of the write becomes an
    :class:`~nmsim.errors.OutputPathError` naming ``path`` (never the
    temporary). Returns the path written (the file a symbolic link names)."""
    target = check_output_target(path, force=force, kind=kind)
    shown = os.fspath(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        if kind == "file":
            fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=PARTIAL_SUFFIX, dir=target.parent)
            os.close(fd)
        else:
            tmp = tempfile.mkdtemp(prefix=f".{target.name}.", suffix=PARTIAL_SUFFIX, dir=target.parent)
    except OSError as exc:
        raise OutputPathError(f"cannot write {shown}: {exc.strerror or exc}", errno=exc.errno) from None
    old = None
    try:
        if kind == "file":
            write(tmp)
            os.chmod(tmp, 0o666 & ~_umask())   # mkstemp makes 0600; give the file the usual mode
            check_output_target(path, force=force, kind=kind)
            os.replace(tmp, target)
        else:
            write(tmp)   # fills the empty temporary folder
            os.chmod(tmp, 0o777 & ~_umask())
            check_output_target(path, force=force, kind=kind)
            if target.exists():  # an empty folder or a store, allowed by the check: move it aside
                old = tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".old", dir=target.parent)
                os.rmdir(old)
                os.replace(target, old)
            os.replace(tmp, target)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
                old = None
    except BaseException as exc:
        if old is not None and not target.exists():
            os.replace(old, target)   # put the earlier store back
        if os.path.isdir(tmp) and not os.path.islink(tmp):
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError) and not isinstance(exc, OutputPathError):
            reason = f"[Errno {exc.errno}] {exc.strerror}" if exc.errno and exc.strerror else str(exc)
            raise OutputPathError(f"cannot write {shown}: {reason}", errno=exc.errno) from None
        raise
    return target
