"""The JSON hlle-uv writes: metrics files, batch lines and summaries.

One spelling for all of them, so that ``hlle-uv compare`` and scripts read
every file the same way: sorted keys, non-finite floats as ``null``.
"""

from __future__ import annotations

import json
import math
import os
import sys

from hlle_uv.errors import InputError


def jsonable(value):
    """Metrics with non-finite floats as ``None`` (JSON has no infinity)."""
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def json_text(data):
    """The JSON text hlle-uv writes: indented, sorted keys, non-finite floats as null."""
    return json.dumps(jsonable(data), indent=2, sort_keys=True) + "\n"


def json_line(record):
    """One batch record as one line of JSON (JSON lines: no indentation)."""
    return json.dumps(jsonable(record), sort_keys=True, allow_nan=False)


def write_json(target, data):
    """Write JSON to a path atomically, or to stdout for ``-``.

    Raises
    ------
    InputError
        The file or standard output cannot be written.
    """
    text = json_text(data)
    if target == "-":
        try:
            sys.stdout.write(text)
            sys.stdout.flush()
        except OSError as exc:
            # stdout is gone; Python's own flush at exit must not try again
            # (see hlle_uv.cli.run).
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (stays open as sys.stdout)
            raise InputError(f"cannot write to standard output: {exc.strerror or exc}") from exc
        return
    from hlle_uv.formats.atomic import write_bytes

    write_bytes(target, text.encode("utf-8"))


__all__ = ["json_line", "json_text", "jsonable", "write_json"]
