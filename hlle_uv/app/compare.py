"""Compare two metrics files: the ``hlle-uv compare`` command's logic.

Either file may hold the metrics of one mesh (``--metrics`` or ``hlle-uv
metrics`` output), a batch summary (``--summary``: ``{"files": [...]}``),
a JSON list of either, or JSON lines (the stdout of a batch).  Meshes are
matched by the file name of their input; see ``docs/ci.md``.

A metric regresses when it got worse by more than
``max(atol, rtol * |baseline|)``; getting better is never a regression.
"""

from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from hlle_uv.errors import InputError, UsageError

#: Direction of each compared metric: -1 lower is better, +1 higher is
#: better, 0 any change is a change for the worse (facts of the mesh).
DIRECTIONS = {
    "stretch_l2": -1,
    "stretch_linf": -1,
    "conformal": -1,
    "area": -1,
    "flipped": -1,
    "degenerate": -1,
    "overlap": -1,
    "boundary_intersections": -1,
    "branch_vertices": -1,
    "seams": -1,
    "charts": -1,
    "uv_fill": +1,
    "n_vertices": 0,
    "n_faces": 0,
}

DEFAULT_RTOL = 1e-6
DEFAULT_ATOL = 0.0

# Fields that mark a dict as one mesh's metrics.
_METRIC_MARKERS = ("stretch_l2", "n_faces", "flipped")


@dataclass(frozen=True)
class Entry:
    """One mesh of a metrics file.

    Attributes
    ----------
    key : str
        Input file name (matching key).
    metrics : dict or None
        ``None`` when the run of that file failed.
    error : str or None
    source : str or None
        The file it was read from (named in errors found later).
    """

    key: str
    metrics: dict | None
    error: str | None = None
    source: str | None = None


@dataclass(frozen=True)
class Row:
    """One compared (mesh, metric) pair."""

    mesh: str
    metric: str
    baseline: float | None
    current: float | None
    verdict: str  # same, improved, within, regressed, missing, failed, new, fixed
    allowed: float = 0.0

    @property
    def regressed(self):
        return self.verdict in ("regressed", "missing", "failed")


def parse_tolerance(text):
    """``NAME=RTOL`` or ``NAME=RTOL,ATOL`` -> (name, rtol, atol or None).

    Raises
    ------
    UsageError
    """
    name, sep, value = text.partition("=")
    name = name.strip()
    parts = value.split(",")
    try:
        if not sep or not name or len(parts) > 2:
            raise ValueError
        rtol = float(parts[0])
        atol = float(parts[1]) if len(parts) == 2 else None
    except ValueError:
        raise UsageError(f"--tolerance expects NAME=RTOL or NAME=RTOL,ATOL, not '{text}'") from None
    if not all(v >= 0 and math.isfinite(v) for v in (rtol, 0.0 if atol is None else atol)):
        raise UsageError(f"--tolerance values must be finite and >= 0, not '{text}'")
    return name, rtol, atol


#: Largest metrics file read, in bytes, checked before reading.  A batch
#: record is 1-2 kB, so this holds a summary of 100,000 files with room to
#: spare, while a file that large in Python objects still fits in memory.
MAX_FILE_BYTES = 256 * 2**20

#: Deepest nesting of arrays and objects accepted.  Our files nest four
#: levels deep; the bound keeps anything that walks a value (``repr`` of an
#: error field) far from Python's recursion limit.
MAX_DEPTH = 64

# An integer with more digits than the largest float is not a metric; the
# bound also keeps int() below Python's int-string conversion limit.
_MAX_INT_DIGITS = len(str(int(sys.float_info.max)))


class _Refused(ValueError):
    """A JSON number or literal that is valid syntax but not a metric value."""


def _parse_int(text):
    digits = len(text.lstrip("-"))
    if digits > _MAX_INT_DIGITS or abs(value := int(text)) > sys.float_info.max:
        raise _Refused(f"integer of {digits} digits is out of range")
    return value


def _parse_float(text):
    value = float(text)
    if not math.isfinite(value):
        raise _Refused(f"number {text[:24]} is out of range")
    return value


def _parse_constant(name):
    # Python's json accepts NaN and Infinity; JSON does not, and we write null.
    raise _Refused(f"{name} is not valid JSON (metrics write null)")


def _loads(text):
    """``json.loads`` of strict JSON with finite numbers, at most MAX_DEPTH deep.

    Raises
    ------
    json.JSONDecodeError
        Invalid syntax.
    InputError
        Valid syntax that is no metrics file.
    """
    try:
        data = json.loads(text, parse_int=_parse_int, parse_float=_parse_float,
                          parse_constant=_parse_constant)
    except _Refused as exc:
        raise InputError(str(exc)) from exc
    except RecursionError as exc:
        raise InputError(f"JSON nested deeper than {MAX_DEPTH} levels") from exc
    _check_depth(data)
    return data


def _check_depth(data):
    stack = [(data, 1)]
    while stack:
        value, depth = stack.pop()
        if isinstance(value, dict):
            value = value.values()
        elif not isinstance(value, list):
            continue
        if depth > MAX_DEPTH:
            raise InputError(f"JSON nested deeper than {MAX_DEPTH} levels")
        stack.extend((v, depth + 1) for v in value if isinstance(v, (dict, list)))


def _read_text(path):
    """The file's text: at most MAX_FILE_BYTES of UTF-8 (a BOM is allowed)."""
    try:
        with open(path, "rb") as handle:
            size = os.fstat(handle.fileno()).st_size
            # st_size says nothing about a pipe, so the read is bounded too.
            data = handle.read(MAX_FILE_BYTES + 1) if size <= MAX_FILE_BYTES else None
    except FileNotFoundError as exc:
        raise InputError("file not found") from exc
    except IsADirectoryError as exc:
        raise InputError("is a directory, not a metrics file") from exc
    except OSError as exc:
        raise InputError(f"cannot read file: {exc.strerror or exc}") from exc
    if data is None or len(data) > MAX_FILE_BYTES:
        raise InputError(f"larger than {MAX_FILE_BYTES:,} bytes (hlle_uv.app.compare.MAX_FILE_BYTES)")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
                         f"{exc.start:,})") from exc


def _parse(text):
    """Records of a file's text, each with where it is: ``[(where, value)]``.

    JSON lines when there are several lines and the first is a whole JSON
    value on its own; otherwise one JSON document.
    """
    lines = [(n, line) for n, line in enumerate(text.split("\n"), 1) if line.strip()]
    if not lines:
        raise InputError("empty file")
    if len(lines) > 1:
        try:
            json.loads(lines[0][1])
            is_lines = True
        except RecursionError:
            is_lines = True
        except ValueError as exc:
            is_lines = not isinstance(exc, json.JSONDecodeError)
        if is_lines:
            records = []
            for n, line in lines:
                where = f"line {n}"
                try:
                    records.append((where, _loads(line)))
                except json.JSONDecodeError as exc:
                    raise InputError(f"{where}: not JSON: {exc.msg} (column {exc.colno})") from exc
                except InputError as exc:
                    raise InputError(f"{where}: {exc}") from exc
            return records, False
    try:
        data = _loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"not JSON or JSON lines: {exc}") from exc
    if isinstance(data, dict) and isinstance(data.get("files"), list):
        return [(f"files[{i}]", r) for i, r in enumerate(data["files"])], False
    if isinstance(data, list):
        return [(f"item {i}", r) for i, r in enumerate(data)], False
    return [("", data)], True


def _kind(value):
    return {dict: "an object", list: "an array", str: "a string", bool: "a boolean",
            type(None): "null"}.get(type(value), "a number")


def _printable(text):
    # Names end up in a table on a terminal: no control characters from a file.
    return "".join(c if c.isprintable() else f"\\x{ord(c):02x}" for c in text)


def _key(record, fallback, where):
    name = record.get("input") or record.get("name") or fallback
    if not isinstance(name, str):
        raise InputError(f"{where}input is {_kind(name)}, not a file name")
    return _printable(Path(name).name)


def _check_metrics(metrics, where):
    for name in DIRECTIONS:
        value = metrics.get(name)
        if value is not None and (isinstance(value, bool)
                                  or not isinstance(value, (int, float))):
            raise InputError(f"{where}{name} is {_kind(value)}, not a number")


def _entry(record, fallback, where, source):
    """An Entry from a metrics dict or a batch record (``status``, ``metrics``)."""
    where = f"{where}: " if where else ""
    if not isinstance(record, dict):
        raise InputError(f"{where}expected a JSON object holding metrics, not {_kind(record)}")
    if "status" in record and "metrics" in record:
        metrics = record.get("metrics")
        ok = record.get("status") in ("ok", "gate") and isinstance(metrics, dict)
        if ok:
            _check_metrics(metrics, where)
        error = record.get("error") or record.get("status")
        return Entry(_key(record, fallback, where), metrics if ok else None,
                     None if ok else (error if isinstance(error, str) else "failed"), source)
    if any(k in record for k in _METRIC_MARKERS):
        _check_metrics(record, where)
        return Entry(_key(record, fallback, where), record, None, source)
    raise InputError(f"{where}a JSON object holds neither metrics nor a batch record")


def load_entries(path):
    """The meshes of a metrics file, in file order.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    entries : list of Entry
    single : bool
        True when the file holds one mesh's metrics (not a summary).

    Raises
    ------
    InputError
        Missing or unreadable file, larger than :data:`MAX_FILE_BYTES`, not
        UTF-8, invalid JSON (also NaN, Infinity, numbers beyond the float
        range, nesting deeper than :data:`MAX_DEPTH`), no metrics, a value
        of a compared metric that is not a number, or the same input name
        twice.  The message does not name the file; it names the line (JSON
        lines) or the record where it can.
    """
    path = Path(path)
    try:
        records, single = _parse(_read_text(path))
    except MemoryError as exc:
        raise InputError("out of memory reading the file") from exc
    if not records:
        raise InputError("no metrics in the file")
    entries = [_entry(r, path.name, where, str(path)) for where, r in records]
    if single and entries[0].metrics is None:
        single = False
    seen = set()
    for e in entries:
        if e.key in seen:
            raise InputError(f"the input name '{e.key}' occurs twice")
        seen.add(e.key)
    return entries, single


def match(baseline, current, *, single=False):
    """Pair baseline and current entries.

    By file name first, then by stem among the rest (so ``face.obj``
    matches ``face.glb``) when the stem is unique on both sides.  Two
    single-mesh files are paired whatever their names.

    Returns
    -------
    pairs : list of (Entry, Entry)
    missing : list of Entry
        Baseline meshes with no current result.
    new : list of Entry
        Current meshes absent from the baseline.
    """
    if single and len(baseline) == 1 and len(current) == 1:
        return [(baseline[0], current[0])], [], []
    by_name = {e.key: e for e in current}
    pairs, rest_b = [], []
    for b in baseline:
        c = by_name.pop(b.key, None)
        if c is None:
            rest_b.append(b)
        else:
            pairs.append((b, c))

    def stems(entries):
        out = {}
        for e in entries:
            out.setdefault(Path(e.key).stem, []).append(e)
        return {s: es[0] for s, es in out.items() if len(es) == 1}

    stem_c = stems(by_name.values())
    stem_b = stems(rest_b)
    missing = []
    for b in rest_b:
        stem = Path(b.key).stem
        c = stem_c.get(stem) if stem in stem_b else None
        if c is None:
            missing.append(b)
        else:
            pairs.append((b, c))
            by_name.pop(c.key)
    return pairs, missing, list(by_name.values())


def _number(value):
    """A metric value as float; JSON ``null`` is infinity (docs/metrics.md)."""
    if value is None:
        return math.inf
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"is {_kind(value)}, not a number")
    try:
        return float(value)
    except OverflowError as exc:
        raise InputError("is out of range") from exc


def compare_metric(mesh, name, baseline, current, *, rtol, atol, direction):
    """Verdict on one metric of one mesh.

    Parameters
    ----------
    mesh, name : str
    baseline, current : int, float or None
        ``None`` (JSON null) is infinity.
    rtol, atol : float
    direction : {-1, 1, 0, None}
        Lower better, higher better, any change is worse, or unknown (a
        change beyond tolerance either way is worse).

    Returns
    -------
    Row
    """
    b, c = _number(baseline), _number(current)
    finite_b = math.isfinite(b)
    allowed = max(atol, rtol * abs(b)) if finite_b else 0.0
    if b == c:
        return Row(mesh, name, b, c, "same", allowed)
    if direction == 0:
        return Row(mesh, name, b, c, "regressed", allowed)
    # Metrics of unknown direction count any change as a change for the worse.
    worse = abs(c - b) if direction is None else (c - b) * (-direction)
    if math.isnan(worse):
        # inf - inf cannot happen here (b != c), so this is a NaN input.
        return Row(mesh, name, b, c, "regressed", allowed)
    if worse < 0:
        return Row(mesh, name, b, c, "improved", allowed)
    return Row(mesh, name, b, c, "within" if worse <= allowed else "regressed", allowed)


def _value(entry, name):
    """A metric of an entry as a float, or InputError naming its file and mesh."""
    try:
        return _number(entry.metrics[name])
    except InputError as exc:
        where = f"{entry.source}: " if entry.source else ""
        raise InputError(f"{where}{entry.key}: {name} {exc}") from exc


def compare(baseline, current, *, rtol=DEFAULT_RTOL, atol=DEFAULT_ATOL, tolerances=None,
            ignore=(), single=False):
    """Compare two lists of entries.

    Parameters
    ----------
    baseline, current : list of Entry
    rtol, atol : float
        Default tolerances.
    tolerances : dict, optional
        ``name -> (rtol, atol or None)`` per metric; names not in
        :data:`DIRECTIONS` are compared too (any change beyond tolerance
        counts as worse).
    ignore : iterable of str
        Metrics not compared.
    single : bool
        Both files hold one mesh each.

    Returns
    -------
    list of Row
        Every compared pair, in baseline order, then missing and new meshes.
    """
    tolerances = dict(tolerances or {})
    for value in (rtol, atol):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise UsageError(f"tolerances must be finite and >= 0, not {value!r}")
    names = [n for n in list(DIRECTIONS) + [t for t in tolerances if t not in DIRECTIONS]
             if n not in set(ignore)]
    pairs, missing, new = match(baseline, current, single=single)
    rows = []
    for b, c in pairs:
        if b.metrics is None:
            # Failing before and failing now is not a regression; working
            # now is, for every metric, an improvement we cannot measure.
            verdict = "same" if c.metrics is None else "fixed"
            rows.append(Row(b.key, "(run)", None, None, verdict))
            continue
        if c.metrics is None:
            rows.append(Row(b.key, "(run)", None, None, "failed"))
            continue
        for name in names:
            if name not in b.metrics:
                continue
            before = _value(b, name)
            if name not in c.metrics:
                rows.append(Row(b.key, name, before, None, "missing"))
                continue
            after = _value(c, name)
            r, a = tolerances.get(name, (rtol, None))
            rows.append(compare_metric(b.key, name, before, after,
                                       rtol=r, atol=atol if a is None else a,
                                       direction=DIRECTIONS.get(name)))
    rows.extend(Row(e.key, "(mesh)", None, None, "missing") for e in missing)
    rows.extend(Row(e.key, "(mesh)", None, None, "new") for e in new)
    return rows


def _fmt(value):
    if value is None:
        return "-"
    if math.isinf(value):
        return "inf"
    if float(value).is_integer() and abs(value) < 1e15:
        return str(int(value))
    return f"{value:.10g}"


def _change(row):
    if row.baseline is None or row.current is None:
        return ""
    b, c = row.baseline, row.current
    if not (math.isfinite(b) and math.isfinite(c)):
        return ""
    if b != 0:
        return f"{100.0 * (c - b) / abs(b):+.2f}%"
    return f"{c - b:+.3g}"


_VERDICT_TEXT = {
    "regressed": "REGRESSED",
    "missing": "MISSING",
    "failed": "FAILED",
    "improved": "improved",
    "within": "within tolerance",
    "new": "new",
    "fixed": "fixed",
    "same": "same",
}


def format_table(rows, *, show_all=False):
    """A plain-text table of the rows that changed (all with ``show_all``).

    Returns
    -------
    str
        Ends with a newline; the last line is a one-line verdict.
    """
    shown = [r for r in rows if show_all or r.verdict != "same"]
    header = ("mesh", "metric", "baseline", "current", "change", "allowed", "verdict")
    cells = [header] + [
        (r.mesh, r.metric, _fmt(r.baseline), _fmt(r.current), _change(r),
         _fmt(r.allowed) if r.baseline is not None and r.verdict != "missing" else "",
         _VERDICT_TEXT[r.verdict])
        for r in shown
    ]
    widths = [max(len(row[i]) for row in cells) for i in range(len(header))]
    lines = []
    if shown:
        lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in cells]
    meshes = len({r.mesh for r in rows})
    bad = [r for r in rows if r.regressed]
    if bad:
        which = ", ".join(f"{r.mesh}: {r.metric}" for r in bad[:5])
        more = f" and {len(bad) - 5} more" if len(bad) > 5 else ""
        lines.append(f"compare: {len(bad)} regression{'s' if len(bad) != 1 else ''} "
                     f"in {len({r.mesh for r in bad})} of {meshes} meshes ({which}{more})")
    else:
        changed = sum(r.verdict != "same" for r in rows)
        lines.append(f"compare: no regression in {meshes} mesh{'es' if meshes != 1 else ''}"
                     f" ({changed} value{'s' if changed != 1 else ''} changed)")
    return "\n".join(lines) + "\n"
