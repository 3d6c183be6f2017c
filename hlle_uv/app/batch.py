"""A batch: many meshes, each one task of the one-file job.

This module plans a batch (:func:`prepare`: files from folders, outputs
that must not collide) and runs one of its files (:func:`work`); the
worker-process pool (:mod:`hlle_uv.app.pool`) and a Dask cluster
(:mod:`hlle_uv.app.dask`) run the tasks.  :func:`work` loads, flattens and
writes a file exactly as the single-file command does (through
:func:`hlle_uv.app.job.map_file`) and returns a record
(:mod:`hlle_uv.app.outcomes`); it never raises for a bad file, so one
failure does not stop the others.

Determinism: a file's result depends only on the file and the options.
Worker processes are started with one BLAS/OpenMP thread each (also for
``-j 1``, which runs in one worker process too), so results are
byte-identical for every ``-j``.  On Dask the workers' environment is the
cluster's; ``docs/ci.md`` says what they need.
"""

from __future__ import annotations

import logging
import os
import stat
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from hlle_uv.app.gates import gate_failures
from hlle_uv.app.job import map_file
from hlle_uv.app.jsonio import jsonable
from hlle_uv.app.outcomes import error_fields, failed_record, gate_fields, new_record
from hlle_uv.errors import EXIT_SOLVER, HlleUvError, InputError, UsageError

log = logging.getLogger("hlle_uv")


# ------------------------------------------------------------------ planning


@dataclass(frozen=True)
class Task:
    """One file of a batch, everything a worker needs (picklable).

    Attributes
    ----------
    input : str
        The path as the user gave it (reported back).
    output : str
        Output path, ``out_dir/<stem>.<format>``.
    source, target : str
        The same, absolute (workers may run elsewhere, on a shared
        filesystem).
    options : dict
        Keyword options of :func:`hlle_uv.app.job.map_file` other than paths
        and progress.
    gates : dict
        Keyword arguments of :func:`hlle_uv.app.gates.gate_failures`.
    log_level : int
        Level of the ``hlle_uv`` logger in the worker.
    size : int
        Input bytes; large files are started first.
    """

    input: str
    output: str
    source: str
    target: str
    options: dict = field(default_factory=dict)
    gates: dict = field(default_factory=dict)
    log_level: int = logging.WARNING
    size: int = 0


def expand_inputs(inputs, *, suffixes):
    """Files of a batch: files as given, folders as their mesh files.

    Parameters
    ----------
    inputs : sequence of str
    suffixes : sequence of str
        Lower-case suffixes taken from a folder (not recursive).

    Returns
    -------
    list of str
        Paths in the given order, each folder's files sorted by name.
        Missing files are kept: they fail as files, not as usage.  In a
        folder, hidden names (``.*``: editors' and macOS's ``._`` files)
        and folders are passed over; broken links and FIFOs with a mesh
        suffix are kept, to fail as files rather than vanish unsaid.

    Raises
    ------
    InputError
        A folder cannot be listed.
    """
    files = []
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            try:
                entries = sorted(path.iterdir())
            except OSError as exc:
                raise InputError(f"cannot list {item}: {exc.strerror or exc}") from exc
            files.extend(str(p) for p in entries
                         if not p.name.startswith(".") and p.suffix.lower() in suffixes
                         and not p.is_dir())
        else:
            files.append(str(item))
    return files


def plan(files, out_dir, *, fmt, options, gates, log_level):
    """Tasks for files, refusing outputs that would collide or replace an input.

    Returns
    -------
    list of Task

    Raises
    ------
    UsageError
        No input; two inputs whose outputs have the same name, also
        differing only in case (one file on macOS and Windows, and the out
        dir may be copied there); or an output that is one of the inputs
        (a folder batch into itself would replace its .glb inputs).
    """
    if not files:
        raise UsageError("no input meshes (a folder holds no .obj/.ply/.off/.stl/.glb/.gltf)")
    out_dir = Path(out_dir)
    tasks, seen = [], {}
    sources = {os.path.realpath(item): item for item in files}
    for item in files:
        output = out_dir / f"{Path(item).stem}.{fmt}"
        key = output.name.casefold()
        if key in seen:
            case = Path(seen[key]).stem != Path(item).stem
            raise UsageError(f"{seen[key]} and {item} would both write {output}"
                             + (" (names that differ only in case are one file on macOS "
                                "and Windows)" if case else ""))
        seen[key] = item
        replaced = sources.get(os.path.realpath(output))
        if replaced is not None:
            raise UsageError(f"the output of {item} would overwrite the input {replaced} "
                             "(choose another --out-dir)")
        try:
            size = os.path.getsize(item)
        except OSError:
            size = 0
        tasks.append(Task(input=str(item), output=str(output),
                          source=os.path.abspath(item), target=os.path.abspath(output),
                          options=dict(options), gates=dict(gates),
                          log_level=log_level, size=size))
    return tasks


def check_files(tasks, *, texture_path, summary_path):
    """A batch's outputs against its inputs, the texture and the summary.

    :func:`plan` has refused outputs that collide by name; this adds the
    texture (which an OBJ's image would replace) and the summary.  Folders
    are checked after --out-dir is made, by the writers.

    Raises
    ------
    HlleUvError
        As :func:`hlle_uv.app.files.check_plan`, or the texture cannot be read.
    """
    from hlle_uv.app import files
    from hlle_uv.formats import texture

    suffix = ".png"  # the checker's
    if texture_path is not None:
        try:
            suffix = texture.load_texture(texture_path).suffix
        except HlleUvError as exc:
            raise type(exc)(f"{texture_path}: {exc}") from exc
    plan = files.Plan().read(texture_path, "texture")
    for task in tasks:
        plan.read(task.input, "mesh")
    for task in tasks:
        for path in files.textured_mesh_files(task.output, suffix)[1:]:
            plan.write(path, f"sidecar of {task.output}")
    for task in tasks:
        plan.write(task.output, "output")
    plan.write(summary_path, "summary")
    files.check_plan(plan, folders=False)  # --out-dir may not exist yet


def prepare(inputs, out_dir, *, fmt, options, gates, log_level, summary_path=None):
    """The tasks of a batch, its files checked and ``out_dir`` made.

    Parameters
    ----------
    inputs : sequence of str
        Files and folders, as :func:`expand_inputs` takes them.
    out_dir : str
    fmt, options, gates, log_level
        As :func:`plan` takes them.
    summary_path : str, optional
        The summary file, checked with the outputs.

    Returns
    -------
    list of Task

    Raises
    ------
    HlleUvError
        Anything wrong with the files, before any of them runs.
    """
    from hlle_uv import formats
    from hlle_uv.app import files

    found = expand_inputs(inputs, suffixes=formats.MESH_SUFFIXES)
    tasks = plan(found, out_dir, fmt=fmt, options=options, gates=gates, log_level=log_level)
    check_files(tasks, texture_path=options.get("texture_path"), summary_path=summary_path)
    try:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create {out_dir}: {exc.strerror or exc}") from None
    files.check_plan(files.Plan().write(summary_path, "summary"))
    return tasks


# ------------------------------------------------------------------ one file


def _configure_worker_logging(level):
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("hlle-uv: %(message)s"))
    log.handlers[:] = [handler]
    log.setLevel(level)
    log.propagate = False


_FILE_KINDS = ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
               (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"))


def _check_source(path):
    """Refuse what reading would block on or cannot read, in words of its own.

    A FIFO would hang the worker until something writes to it; a broken
    link would read as a plain "file not found".  Other problems are the
    loader's to report.
    """
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        if os.path.islink(path):
            raise InputError(f"broken symbolic link (to {os.readlink(path)})") from None
        return
    except OSError:
        return
    for test, kind in _FILE_KINDS:
        if test(mode):
            raise InputError(f"not a regular file ({kind})")


def work(task):
    """Flatten one file of a batch; never raises for a bad file.

    Parameters
    ----------
    task : Task

    Returns
    -------
    dict
        The batch record (see :mod:`hlle_uv.app.outcomes`).

    Raises
    ------
    KeyboardInterrupt
        Ctrl-C (or, in a pool worker, SIGTERM) while the file runs: the
        atomic writers have removed their temporary files.
    """
    _configure_worker_logging(task.log_level)
    start = time.perf_counter()
    record = new_record(task.input)
    try:
        _check_source(task.source)
        metrics = map_file(task.source, task.target, **task.options)
        # Paths as the user wrote them, not the workers' absolute ones.
        metrics["input"], metrics["output"] = task.input, task.output
        failures = gate_failures(metrics, **task.gates)
        record.update(output=task.output, metrics=jsonable(metrics), **gate_fields(failures))
    except Exception as exc:  # noqa: BLE001 - one bad file must not stop the batch
        record.update(error_fields(exc))
    record["seconds"] = round(time.perf_counter() - start, 4)
    return record


# ------------------------------------------------------------------ running


def failed(task, message, code=EXIT_SOLVER):
    """The record of a task that failed outside :func:`work` (its worker died)."""
    return failed_record(task.input, message, code)


class Ordered:
    """Hands records to ``emit`` in task order as they complete."""

    def __init__(self, n, emit):
        self.records = [None] * n
        self._next = 0
        self._emit = emit

    def add(self, index, record):
        self.records[index] = record
        while self._next < len(self.records) and self.records[self._next] is not None:
            self._emit(self.records[self._next])
            self._next += 1


def largest_first(tasks):
    """Task indices, largest input first (the long files start early), ties in order."""
    return sorted(range(len(tasks)), key=lambda i: (-tasks[i].size, i))


__all__ = [
    "Ordered",
    "Task",
    "check_files",
    "expand_inputs",
    "failed",
    "largest_first",
    "plan",
    "prepare",
    "work",
]
