"""How every command runs: its logging, and its failures as one line and an exit code.

Every failure is one line on stderr, ``hlle-uv: error: ...`` or
``hlle-uv: internal error: ...``, and an exit code from
:mod:`hlle_uv.errors`; no traceback unless ``-vv`` asks for one.  The
words come from :func:`hlle_uv.app.outcomes.describe`, which a batch's
records use too.
"""

from __future__ import annotations

import logging
import sys

import click

from hlle_uv.app.outcomes import EXIT_INTERRUPTED, describe
from hlle_uv.app.progress import StageProgress

log = logging.getLogger("hlle_uv")


def configure_logging(verbose, quiet):
    """Send the ``hlle_uv`` log to stderr at the level -v and -q ask for.

    Returns
    -------
    int
        The level: info, one step down per -v, one up per -q.
    """
    level = logging.INFO + 10 * (quiet - verbose)
    level = min(max(level, logging.DEBUG), logging.CRITICAL)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("hlle-uv: %(message)s"))
    log.handlers[:] = [handler]
    log.setLevel(level)
    log.propagate = False
    # Library warnings (numpy's RuntimeWarning) are not
    # for users: with -vv they are one debug line each, otherwise silent.
    # Failures are reported by the stages themselves.
    logging.captureWarnings(True)
    warnings_log = logging.getLogger("py.warnings")
    warnings_handler = logging.StreamHandler(sys.stderr)
    warnings_handler.setFormatter(logging.Formatter("hlle-uv: debug: %(message)s"))
    warnings_log.handlers[:] = [warnings_handler]
    warnings_log.setLevel(logging.DEBUG if level <= logging.DEBUG else logging.CRITICAL + 1)
    warnings_log.propagate = False
    return level


def _write_stderr(text):
    click.echo(text, err=True, nl=False)


def stage_progress(level):
    """The progress line of a one-file run: on a terminal, unless -q."""
    return StageProgress(enabled=sys.stderr.isatty() and level <= logging.INFO,
                         write=_write_stderr)


def report(exc, where=None):
    """Print the one line of an hlle-uv error; its exit code.

    For the errors a command reports and then goes on (a summary that
    cannot be written after the files were); :class:`Guard` ends the
    command on the others.

    Parameters
    ----------
    exc : HlleUvError
    where : str, optional
        The file the command works on, named unless the error names its own.
    """
    failure = describe(exc)
    place = failure.path or where
    click.echo(f"hlle-uv: error: {place}: {failure.message}" if place
               else f"hlle-uv: error: {failure.message}", err=True)
    return failure.exit_code


def report_record(record):
    """The stderr line of a batch or metrics record that is not ``ok``."""
    if record["status"] != "ok":
        kind = "gate" if record["status"] == "gate" else "error"
        click.echo(f"hlle-uv: {kind}: {record['input']}: {record['error']}", err=True)


class Guard:
    """``with Guard(...):`` ends a command on any exception with one line and an exit code.

    hlle-uv's own errors exit with their code (:mod:`hlle_uv.errors`);
    memory or recursion running out on a file, and anything else (a bug),
    with 4.

    Parameters
    ----------
    where : str, optional
        The one file the command works on, named in every message (an
        error about another file, a texture, names that one instead).
    scope : str, optional
        What an internal error of a command over many files is about
        (``"batch"``); its own errors name their files.  There memory
        running out is an internal error too: each file's own failures are
        in its record, so what is left is the command's.
    level : int, optional
        The command's log level, for a command with -v: at -vv an internal
        error is raised with its traceback, otherwise the message says so.
    cleanup : callable, optional
        Clears a progress line before any message (settable later, as
        ``cleanup``, once the line exists).  Then Ctrl-C is reported here
        too, after the line is cleared; without one click reports it, after
        ending the terminal's ``^C`` line.
    """

    def __init__(self, where=None, *, scope=None, level=None, cleanup=None):
        self.where = where
        self.scope = scope if scope is not None else where
        self.level = level
        self.cleanup = cleanup

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, traceback):
        if exc is None or not isinstance(exc, (Exception, KeyboardInterrupt)):
            return False  # success, or sys.exit: the command's own exit code
        if isinstance(exc, KeyboardInterrupt) and self.cleanup is None:
            return False
        if self.cleanup is not None:
            self.cleanup()
        if isinstance(exc, KeyboardInterrupt):
            click.echo("hlle-uv: interrupted", err=True)
            sys.exit(EXIT_INTERRUPTED)
        failure = describe(exc)
        if failure.kind == "error":
            sys.exit(report(exc, self.where))
        if failure.kind == "resources" and self.where is not None:
            click.echo(f"hlle-uv: error: {self.where}: {failure.message}", err=True)
            sys.exit(failure.exit_code)
        if self.level is not None and self.level <= logging.DEBUG:
            return False
        subject = f"{self.scope}: " if self.scope is not None else ""
        hint = " (run with -vv for details)" if self.level is not None else ""
        click.echo(f"hlle-uv: internal error: {subject}{type(exc).__name__}: {exc}{hint}",
                   err=True)
        sys.exit(failure.exit_code)


__all__ = ["Guard", "configure_logging", "report", "report_record", "stage_progress"]
