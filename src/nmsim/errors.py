"""Exceptions raised at nmsim's public boundary.

Inner loops never raise: they return status codes that the boundary turns into
these exceptions (bad input) or into flags in the result (numerical events).

Every :class:`NmsimError` is a *user error*: the input (an option, a file, an
output path, the machine's memory) is wrong, not nmsim. The ``nmsim`` command
prints it as one line ``nmsim: error: ...`` and exits with status 2; any other
exception reaching the command is a bug in nmsim and is reported as one (its
traceback, exit status 1).

Each subclass is also the built-in exception a Python caller expects
(``ValueError``, ``TypeError``, ``OSError``...), so ``except ValueError`` keeps
working. A message may come in two spellings: ``str(exc)`` names Python
arguments (``force=True``), :attr:`NmsimError.cli_message` names command-line
options (``--force``).
"""

from __future__ import annotations


class NmsimError(Exception):
    """Base class of nmsim's user-facing errors.

    ``cli_message`` (keyword-only) is the same message in command-line terms;
    it defaults to the Python one.

    >>> e = NmsimError("pass force=True to overwrite it", cli_message="pass --force to overwrite it")
    >>> str(e), e.cli_message
    ('pass force=True to overwrite it', 'pass --force to overwrite it')
    """

    def __init__(self, *args, cli_message: str | None = None):
        super().__init__(*args)
        self._cli_message = cli_message

    @property
    def cli_message(self) -> str:
        return self._cli_message if self._cli_message is not None else str(self)


class ModelFileError(NmsimError, ValueError):
    """A model file (or model text) is malformed. The message names the file and
    the field, on one line."""


class OptionValueError(NmsimError, ValueError):
    """An option has a value out of its domain (``alpha=1.5``, ``duration=0``)."""


class OptionTypeError(NmsimError, TypeError):
    """An option has the wrong type (``alpha="0.3"``, ``kp=None``)."""


class OutputPathError(NmsimError, OSError):
    """An output path cannot or may not be written: its folder is missing and
    cannot be created, is not writable, or the target is not a regular file.
    The message names the path as the user gave it."""

    def __init__(self, message: str, *, errno: int | None = None, cli_message: str | None = None):
        super().__init__(message, cli_message=cli_message)
        self.errno = errno   # OSError's attribute, kept for callers that test it

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class OutputExistsError(OutputPathError, FileExistsError):
    """The output exists and overwriting was not asked for (``force=False``)."""


class OutputTooLargeError(NmsimError, ValueError):
    """A run would need more memory than the limit of
    :func:`nmsim.io.limits.check_output_size`; refused before allocating."""


class ModelWarningError(NmsimError, ValueError):
    """A model has plausibility warnings and strict checking was asked for."""


class InputFileError(NmsimError, OSError):
    """An input file (a result to read) is missing or not in the expected format."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class InputFileNotFoundError(InputFileError, FileNotFoundError):
    """An input file does not exist."""


class MotionFileError(InputFileError):
    """An OpenSim ``.mot``/``.sto`` file or a motion CSV is malformed: a bad
    header, an unknown column, a short row or a time that does not increase.
    The message is one line ``FILE:LINE: what is wrong``; ``path`` and
    ``line`` (1-based, ``None`` for the whole file) are kept as attributes.

    >>> str(MotionFileError("walk.mot", 7, "nRows must be an integer, got 'x'"))
    "walk.mot:7: nRows must be an integer, got 'x'"
    """

    def __init__(self, path, line, message: str):
        where = f"{path}:{line}" if line is not None else f"{path}"
        super().__init__(f"{where}: {message}")
        self.path, self.line = str(path), line


class SweepError(NmsimError, RuntimeError):
    """A sweep could not run or finish (no scheduler, a chunk that kept failing,
    a store that holds another sweep); the message is one line."""
