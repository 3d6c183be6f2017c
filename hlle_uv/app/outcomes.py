"""How a file's run ends: its record, its exit code, and what went wrong.

Every command words a failure from the same :class:`Failure`, so that the
one-line message on stderr (:mod:`hlle_uv.cli.runner`) and the ``error`` of
a batch or metrics record say the same thing with the same exit code.

A record (one per file, one JSON line of a batch, an entry of a summary)
holds ``input``, ``output`` (``None`` when nothing was written), ``status``
(``"ok"``, ``"gate"`` or ``"error"``), ``exit_code``, ``error`` (one line
or ``None``), ``metrics`` (dict or ``None``) and ``seconds``.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

from hlle_uv.app.gates import gate_exit_code
from hlle_uv.errors import EXIT_OK, EXIT_SOLVER, HlleUvError

#: Exit code of a run stopped by Ctrl-C (128 + SIGINT; a batch also on SIGTERM).
EXIT_INTERRUPTED = 130


@dataclass(frozen=True)
class Failure:
    """An exception as the user is told of it.

    Attributes
    ----------
    kind : str
        ``"error"`` (hlle-uv refused the input or the usage: the message
        says why), ``"resources"`` (memory or recursion ran out) or
        ``"internal"`` (anything else: a bug).
    message : str
        One line, without the file it is about.
    exit_code : int
    path : str or None
        The file the error is about when it is not the input the run is
        named by (a texture), else ``None``.
    """

    kind: str
    message: str
    exit_code: int
    path: str | None = None


def describe(exc):
    """The :class:`Failure` an exception is reported as."""
    if isinstance(exc, HlleUvError):
        return Failure("error", str(exc), exc.exit_code, getattr(exc, "path", None))
    if isinstance(exc, (MemoryError, RecursionError)):
        return Failure("resources", f"out of resources ({type(exc).__name__})", EXIT_SOLVER)
    return Failure("internal", f"{type(exc).__name__}: {exc}", EXIT_SOLVER)


@contextlib.contextmanager
def about(path):
    """Name ``path`` in the hlle-uv errors raised inside.

    For the files a run reads besides the one it is named by (a texture, a
    baseline), whose errors would otherwise be reported under the wrong
    name.  The error's ``path`` attribute carries it (see :func:`describe`).
    """
    try:
        yield
    except HlleUvError as exc:
        exc.path = path
        raise


def new_record(input_path):
    """The record of a file that has not run yet: an internal error until it has."""
    return {"input": input_path, "output": None, "status": "error", "exit_code": EXIT_SOLVER,
            "error": None, "metrics": None}


def error_fields(exc):
    """The ``exit_code`` and ``error`` of a record whose file raised ``exc``."""
    failure = describe(exc)
    if failure.kind == "error":
        error = f"{failure.path}: {failure.message}" if failure.path else failure.message
    elif failure.kind == "internal":
        error = f"internal error: {failure.message}"
    else:
        error = failure.message
    return {"exit_code": failure.exit_code, "error": error}


def gate_fields(failures):
    """The ``status``, ``exit_code`` and ``error`` of a result with these gate failures.

    Parameters
    ----------
    failures : list of str
        As :func:`hlle_uv.app.gates.gate_failures` returns.
    """
    return {"status": "gate" if failures else "ok", "exit_code": gate_exit_code(failures),
            "error": "; ".join(failures) or None}


def failed_record(input_path, message, code=EXIT_SOLVER):
    """The record of a file that failed outside its own run (its worker died)."""
    return {"input": input_path, "output": None, "status": "error", "exit_code": code,
            "error": message, "metrics": None, "seconds": 0.0}


def worst_exit_code(records):
    """Exit code of a batch: the largest of its files' codes.

    So 4 (a solver failed) > 3 (a gate was exceeded) > 1 (a bad input) > 0.
    """
    return max((int(r["exit_code"]) for r in records), default=EXIT_OK)


def summary(records, *, version):
    """The ``--summary`` document (``hlle-uv compare`` reads it).

    Returns
    -------
    dict
    """
    counts = {s: sum(r["status"] == s for r in records) for s in ("ok", "gate", "error")}
    return {"version": version, "exit_code": worst_exit_code(records),
            "n_files": len(records), "counts": counts, "files": list(records)}


__all__ = [
    "EXIT_INTERRUPTED",
    "Failure",
    "about",
    "describe",
    "error_fields",
    "failed_record",
    "gate_fields",
    "new_record",
    "summary",
    "worst_exit_code",
]
