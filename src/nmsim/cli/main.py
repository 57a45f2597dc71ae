"""Entry point of the ``nmsim`` command.

User errors (bad files, bad options) print one line ``nmsim: error: ...`` and
exit with status 2, never a traceback. Subcommands live in sibling modules and
register themselves on :data:`cli`.
"""

from __future__ import annotations

import sys

import click

from nmsim import __version__
from nmsim.errors import NmsimError

EXIT_USAGE = 2


class _Group(click.Group):
    """A click group that turns nmsim's user errors into one line and exit 2."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except click.UsageError as exc:   # unknown command, missing argument...: one line too
            click.echo(f"nmsim: error: {' '.join(exc.format_message().split())}", err=True)
            ctx.exit(EXIT_USAGE)
        except (NmsimError, ValueError, TypeError, OSError) as exc:
            click.echo(f"nmsim: error: {exc}", err=True)
            ctx.exit(EXIT_USAGE)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="nmsim")
def cli():
    """nmsim: closed-loop neuromusculoskeletal simulation (Rengifo et al. 2010)."""


def _register() -> None:
    # Import for side effects: each module adds its commands to ``cli``.
    from nmsim.cli import model_cmd  # noqa: F401
    for optional in ("figures_cmd", "simulate_cmd"):
        try:
            __import__(f"nmsim.cli.{optional}")
        except ModuleNotFoundError as exc:  # a subcommand module not written yet
            if exc.name != f"nmsim.cli.{optional}":
                raise


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status."""
    _register()
    try:
        cli.main(args=argv, prog_name="nmsim", standalone_mode=True)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


if __name__ == "__main__":
    # Run through the imported module, so subcommands register on the same ``cli``.
    from nmsim.cli.main import main as _main

    sys.exit(_main())
