"""Entry point of the ``nmsim`` command.

Exit statuses and what is printed:

- **User errors** (:class:`~nmsim.errors.NmsimError` and its subclasses: a bad
  option, a bad model file, an output path that cannot be written, a run too
  large for memory; click's usage errors): one line ``nmsim: error: ...`` on
  stderr, exit status 2, no traceback.
- **Internal errors** (any other exception): its traceback, then a line saying
  that it is a bug in nmsim, exit status 1.
- **Ctrl-C**: one line ``nmsim: interrupted``, exit status 130, no traceback
  (also while the command is still importing; see ``nmsim/__init__.py``).
- **A closed stdout** (``nmsim ... | head -1``): nothing more is printed, exit
  status 141 (128 + SIGPIPE, what the shell reports for a command that
  SIGPIPE ended); the files the command writes are complete.

Options are validated by the library functions (``make_settings``,
``load_model``...), which raise ``ValueError``/``TypeError`` for bad input; a
command wraps exactly those validation calls in :func:`user_input`, which makes
them user errors. The same exception types raised later, during the run, are
bugs and reported as such.

Subcommands live in sibling modules and register themselves on :data:`cli`;
:func:`_register` imports the modules named in :data:`COMMAND_MODULES`.
"""

from __future__ import annotations

import contextlib
import os
import sys
import traceback

import click

from nmsim import __version__
from nmsim.errors import NmsimError, OptionTypeError, OptionValueError

#: Exit status of a user error.
EXIT_USAGE = 2
#: Exit status of an internal error (a bug in nmsim).
EXIT_BUG = 1
#: Exit status after Ctrl-C (128 + SIGINT).
EXIT_INTERRUPTED = 130
#: Exit status when the reader of stdout went away (128 + SIGPIPE).
EXIT_BROKEN_PIPE = 141
#: Subcommand modules of ``nmsim.cli``, imported by :func:`_register`; one not
#: written yet is skipped. Command ``NAME`` is looked for in ``NAME_cmd`` first
#: (or the module :data:`COMMAND_HOMES` names), so that running one command
#: imports only its module; ``nmsim --help`` imports them all.
COMMAND_MODULES = ("model_cmd", "figures_cmd", "simulate_cmd", "plot_cmd", "sweep_cmd", "forward_cmd", "static_opt_cmd", "track_cmd",
                   "inverse_dynamics_cmd", "experiment_cmd", "animate_cmd")
#: Commands that live in a module not named after them.
COMMAND_HOMES = {"reproduce": "simulate_cmd", "sensitivity": "sweep_cmd", "static-opt": "static_opt_cmd",
                 "inverse-dynamics": "inverse_dynamics_cmd"}


def error_line(message: str) -> None:
    """Print one line ``nmsim: error: MESSAGE`` on stderr (whitespace collapsed)."""
    click.echo(f"nmsim: error: {' '.join(str(message).split())}", err=True)


def warning_line(message: str) -> None:
    """Print one line ``nmsim: warning: MESSAGE`` on stderr."""
    click.echo(f"nmsim: warning: {' '.join(str(message).split())}", err=True)


def report_bug(exc: BaseException) -> None:
    """Print the traceback of an internal error and say that it is a bug."""
    traceback.print_exception(type(exc), exc, exc.__traceback__, file=sys.stderr)
    click.echo(f"nmsim: internal error: {type(exc).__name__}: {' '.join(str(exc).split())}", err=True)
    click.echo(f"nmsim: this is a bug in nmsim {__version__}, not a problem with your input; please "
               "report it with the command line and the traceback above", err=True)


def cli_spelling(message: str, options=()) -> str:
    """Spell the Python argument names of a message as the CLI's options: a
    leading name (``"duration must be ..."`` -> ``"--duration must be ..."``)
    and, anywhere, names with an underscore (``control_rate`` -> ``--control-rate``).

    >>> cli_spelling("duration (0.01 s) must be whole steps of 1/control_rate", ["duration", "control_rate"])
    '--duration (0.01 s) must be whole steps of 1/--control-rate'
    """
    import re

    for name in options:
        if "_" in name:
            message = re.sub(rf"(?<![\w-]){re.escape(name)}\b", "--" + name.replace("_", "-"), message)
    for name in options:
        for sep in (" ", ":"):
            if message.startswith(name + sep):
                return "--" + name.replace("_", "-") + message[len(name):]
    return message


@contextlib.contextmanager
def user_input(prefix: str = "", options=()):
    """Within this block, ``ValueError``/``TypeError`` are the user's input
    being rejected by a validating function: re-raised as
    :class:`~nmsim.errors.OptionValueError`/:class:`~nmsim.errors.OptionTypeError`
    (user errors), the message prefixed by ``prefix`` and spelled with option
    names (:func:`cli_spelling` over ``options``)."""
    try:
        yield
    except (OptionValueError, OptionTypeError) as exc:   # nmsim's own option checks: spelled as options too
        raise _spelled(exc, prefix, options) from None
    except NmsimError:
        raise
    except ValueError as exc:
        raise OptionValueError(prefix + cli_spelling(str(exc), options)) from None
    except TypeError as exc:
        raise OptionTypeError(prefix + cli_spelling(str(exc), options)) from None


@contextlib.contextmanager
def option_errors(prefix: str = "", options=()):
    """Around a run whose own checks raise :class:`~nmsim.errors.OptionValueError`
    / :class:`~nmsim.errors.OptionTypeError` before it computes anything: those
    (user errors) get ``prefix`` and option spellings (:func:`cli_spelling`);
    every other exception, a plain ``ValueError`` included, goes through as
    what it is, a bug (unlike :func:`user_input`, which is for validation calls
    alone)."""
    try:
        yield
    except (OptionValueError, OptionTypeError) as exc:
        raise _spelled(exc, prefix, options) from None


def _spelled(exc, prefix, options):
    """``exc`` (an option error) again, its message prefixed and spelled with option names."""
    return type(exc)(prefix + cli_spelling(exc.cli_message, options))


def _import_command_module(name: str) -> None:
    try:
        __import__(f"nmsim.cli.{name}")
    except ModuleNotFoundError as exc:  # a subcommand module not written yet
        if exc.name != f"nmsim.cli.{name}":
            raise


class _Group(click.Group):
    """A click group that prints user errors as one line (exit 2) and internal
    errors as a bug report (exit 1), and imports a subcommand's module only when
    that command is asked for."""

    def get_command(self, ctx, cmd_name):
        if cmd_name not in self.commands:
            home = COMMAND_HOMES.get(cmd_name, f"{cmd_name}_cmd")
            if home in COMMAND_MODULES:
                _import_command_module(home)
            if cmd_name not in self.commands:
                _register()
        return super().get_command(ctx, cmd_name)

    def list_commands(self, ctx):
        _register()
        return super().list_commands(ctx)

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except (click.exceptions.Exit, click.exceptions.Abort):
            raise
        except click.UsageError as exc:   # unknown command, missing argument...: one line too
            error_line(exc.format_message())
            ctx.exit(EXIT_USAGE)
        except click.ClickException as exc:
            error_line(exc.format_message())
            ctx.exit(exc.exit_code)
        except NmsimError as exc:
            error_line(exc.cli_message)
            ctx.exit(EXIT_USAGE)
        except KeyboardInterrupt:
            click.echo("nmsim: interrupted", err=True)
            ctx.exit(EXIT_INTERRUPTED)
        except BrokenPipeError as exc:
            if not stdout_closed():
                report_bug(exc)
                ctx.exit(EXIT_BUG)
            ctx.exit(EXIT_BROKEN_PIPE)
        except Exception as exc:   # noqa: BLE001 - anything else is a bug: say so
            if caused_by_interrupt(exc):
                click.echo("nmsim: interrupted", err=True)
                ctx.exit(EXIT_INTERRUPTED)
            report_bug(exc)
            ctx.exit(EXIT_BUG)


def caused_by_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` comes from a Ctrl-C: a ``KeyboardInterrupt`` in its chain of causes
    and contexts. Ctrl-C while Python initializes a compiled extension module (scipy's,
    imported lazily by a command) surfaces as ``ImportError: initialization failed`` raised
    from the ``KeyboardInterrupt``: an interruption, not a bug."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


class OneLineCommand(click.Command):
    """A command whose option errors (click's usage errors) become one line
    ``nmsim: error: NAME: ...``, exit 2."""

    def make_context(self, info_name, args, parent=None, **extra):
        try:
            return super().make_context(info_name, args, parent=parent, **extra)
        except click.UsageError as exc:
            raise OptionValueError(f"{info_name}: {' '.join(exc.format_message().split())}") from None


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="nmsim")
def cli():
    """nmsim: closed-loop neuromusculoskeletal simulation (Rengifo et al. 2010)."""


def _restore_sigint() -> None:
    """Ctrl-C raises ``KeyboardInterrupt`` again (handled by the commands) once
    the command runs; during import ``nmsim`` exits on it at once."""
    import signal

    import nmsim

    try:
        if signal.getsignal(signal.SIGINT) is getattr(nmsim, "_exit_interrupted", None):
            signal.signal(signal.SIGINT, _interrupt)
    except ValueError:   # not the main thread
        pass


def _interrupt(signum, frame):
    """Python's Ctrl-C (``KeyboardInterrupt``), except inside llvmlite's ctypes
    callbacks (numba finishing a compilation), where ctypes would swallow the
    exception and the run would go on: there the signal is sent again 50 ms
    later, once the callback has returned."""
    if frame is not None and "llvmlite" in frame.f_code.co_filename:
        import signal
        import threading

        threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGINT)).start()
        return
    raise KeyboardInterrupt


def _register() -> None:
    # Import for side effects: each module adds its commands to ``cli``.
    for name in COMMAND_MODULES:
        _import_command_module(name)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status. Subcommand modules are imported
    when their command is invoked (all of them for ``--help``)."""
    _restore_sigint()
    try:
        cli.main(args=argv, prog_name="nmsim", standalone_mode=True)
    except SystemExit as exc:
        if type(sys.stdout).__name__.lstrip("_") == "PacifyFlushWrapper":   # click's EPIPE exit (--help | head)
            return EXIT_BROKEN_PIPE
        return _leave(int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_BUG)
    except KeyboardInterrupt:
        click.echo("nmsim: interrupted", err=True)
        return _leave(EXIT_INTERRUPTED)
    except BrokenPipeError as exc:   # e.g. nmsim --help | head -1
        if stdout_closed():
            return EXIT_BROKEN_PIPE
        report_bug(exc)
        return EXIT_BUG
    except Exception as exc:   # noqa: BLE001 - e.g. a subcommand module that fails to import
        if caused_by_interrupt(exc):
            click.echo("nmsim: interrupted", err=True)
            return _leave(EXIT_INTERRUPTED)
        report_bug(exc)
        return EXIT_BUG
    return 0


def stdout_closed() -> bool:
    """Whether stdout is a pipe whose reader has gone (``| head``); if so,
    stdout is pointed at the null device, so that nothing more written to it
    (the interpreter's last flush included) fails again."""
    try:
        import select

        fd = sys.stdout.fileno()
        poll = select.poll()
        poll.register(fd, select.POLLOUT)
        if not any(ev & select.POLLERR for _, ev in poll.poll(0)):
            return False
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, fd)
        os.close(devnull)
    except (OSError, ValueError, AttributeError):   # no file descriptor (captured), or no poll
        return False
    return True


def _leave(status: int) -> int:
    """``status``; after Ctrl-C in the ``nmsim`` process itself, exit at once
    (``os._exit``, streams flushed): an interrupt in the middle of numba's
    LLVM work leaves objects whose finalizers would print tracebacks during
    interpreter shutdown. Cleanup (partial output files) has already run while
    the interrupt unwound. In-process callers (tests) just get the status."""
    import nmsim

    if status == EXIT_INTERRUPTED and nmsim._running_as_command():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    return status


if __name__ == "__main__":
    # Run through the imported module, so subcommands register on the same ``cli``.
    from nmsim.cli.main import main as _main

    sys.exit(_main())
