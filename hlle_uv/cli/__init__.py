"""The ``hlle-uv`` command: a thin layer over the application (:mod:`hlle_uv.app`).

The group dispatches to one module per command: :mod:`~hlle_uv.cli.map`
(the default, no subcommand word), :mod:`~hlle_uv.cli.metrics`,
:mod:`~hlle_uv.cli.compare` and :mod:`~hlle_uv.cli.plot`; their shared
options are in :mod:`~hlle_uv.cli.options`.  Logs and progress go to
stderr, metrics JSON to a file or stdout.  Every failure is one line on
stderr and an exit code from :mod:`hlle_uv.errors`
(:mod:`~hlle_uv.cli.runner`); no traceback unless ``-vv`` asks for one.
"""

from __future__ import annotations

import os
import sys

# One BLAS thread unless the user says otherwise, set before numpy loads:
# the sparse solvers and small dense products of hlle-uv gain nothing from
# BLAS threads, and on a busy machine every threaded call waits for a time
# slice of every thread, which costs more than a small product itself.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import click

from hlle_uv.app.outcomes import EXIT_INTERRUPTED
from hlle_uv.cli.compare import compare_command
from hlle_uv.cli.map import map_command
from hlle_uv.cli.metrics import metrics_command
from hlle_uv.cli.options import CONTEXT_SETTINGS
from hlle_uv.cli.plot import plot_command
from hlle_uv.errors import EXIT_INPUT


class _Cli(click.Group):
    """``hlle-uv``: a subcommand by name, otherwise the map command.

    ``hlle-uv INPUT... [OPTIONS]`` keeps working without a subcommand word;
    a mesh file named like a subcommand needs a path (``./metrics``).
    """

    def __init__(self, *, default, **kwargs):
        super().__init__(**kwargs)
        self.default_command = default

    def main(self, args=None, prog_name=None, standalone_mode=True, **extra):
        """Dispatch, and report click's own errors in one line, like ours.

        Returns the exit code where ``standalone_mode`` is false; otherwise
        exits with it.
        """
        argv = list(sys.argv[1:] if args is None else args)
        prog_name = prog_name or self.name
        if argv and argv[0] in self.commands:
            command, call = self, super().main
        else:
            # --help and --version go to the map command too, whose help
            # lists the subcommands.
            names = ", ".join(f"'hlle-uv {n}'" for n in self.list_commands(None))
            self.default_command.epilog = f"Other commands: {names} (each has --help)."
            command, call = self.default_command, self.default_command.main
        try:
            code = call(argv, prog_name=prog_name, standalone_mode=False, **extra)
        except click.exceptions.UsageError as exc:
            hint = " (see 'hlle-uv --help')" if exc.ctx is None or exc.ctx.command is command \
                else f" (see 'hlle-uv {exc.ctx.command.name} --help')"
            click.echo(f"hlle-uv: error: {exc.format_message().rstrip('.')}{hint}", err=True)
            code = exc.exit_code
        except click.ClickException as exc:
            click.echo(f"hlle-uv: error: {exc.format_message()}", err=True)
            code = exc.exit_code
        except click.exceptions.Abort:
            click.echo("hlle-uv: interrupted", err=True)
            code = EXIT_INTERRUPTED
        code = code if isinstance(code, int) else 0
        if standalone_mode:
            sys.exit(code)
        return code


#: The command group (``main(args)``; :class:`click.testing.CliRunner` takes it).
main = _Cli(name="hlle-uv", default=map_command, context_settings=CONTEXT_SETTINGS)
main.add_command(metrics_command)
main.add_command(compare_command)
main.add_command(plot_command)


def run():
    """The console script (pyproject ``hlle-uv = "hlle_uv.cli:run"``).

    :data:`main`, then the standard streams flushed here, so that a full
    disk or a closed pipe on stdout is one line and exit code 1 rather than
    Python's "Exception ignored" at shutdown.
    """
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    try:
        sys.stdout.flush()
    except OSError as exc:
        # Nothing more can go to stdout; Python's own flush at exit must not try again.
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (stays open as sys.stdout)
        click.echo(f"hlle-uv: error: cannot write to standard output: {exc.strerror or exc}",
                   err=True)
        code = max(code, EXIT_INPUT)
    sys.exit(code)


__all__ = ["main", "map_command", "run"]
