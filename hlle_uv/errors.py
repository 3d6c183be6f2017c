"""Exceptions and the process exit codes they map to.

Exit codes (documented in ``docs/cli.md``):

====  ==========================================================
0     success
1     bad input: unreadable/unsupported mesh or texture, a mesh
      hlle-uv refuses (closed, higher genus, non-manifold, several
      components...), or an output that cannot be written
2     bad usage: unknown option, invalid option value, or outputs
      that would overwrite an input or each other
3     a quality gate was exceeded (output is still written)
4     a numerical stage failed, or an internal error
130   interrupted (Ctrl-C; a batch also on SIGTERM)
====  ==========================================================
"""

EXIT_OK = 0
EXIT_INPUT = 1
EXIT_USAGE = 2
EXIT_GATE = 3
EXIT_SOLVER = 4


class HlleUvError(Exception):
    """Base class of every error hlle-uv reports to the user."""

    exit_code = EXIT_INPUT


class InputError(HlleUvError):
    """The mesh or texture cannot be used (unreadable, or refused)."""

    exit_code = EXIT_INPUT


class TopologyError(InputError):
    """A surface one cut-free chart cannot hold: closed, with handles, of
    several parts or non-manifold (``--seams auto`` cuts it instead)."""


class UsageError(HlleUvError):
    """An option value is invalid."""

    exit_code = EXIT_USAGE


class SolverError(HlleUvError):
    """A numerical stage failed; the message says which and why."""

    exit_code = EXIT_SOLVER


def count_words(n, singular, plural=None):
    """``"1 face"`` / ``"1,113 faces"``, as the messages count things."""
    word = singular if n == 1 else (plural or singular + "s")
    return f"{n:,} {word}"


def shown(value):
    """``repr`` of a value for a message, numpy scalars as the Python values
    they hold: ``'fast'`` and ``nan``, not ``np.str_('fast')`` and
    ``np.float64(nan)`` (numpy 2's reprs)."""
    item = getattr(value, "item", None)
    if callable(item) and getattr(value, "shape", None) == ():
        value = item()
    return repr(value)
