"""Many meshes in one run: worker processes, or a Dask cluster.

Each file is one task: :func:`work` loads, flattens and writes it exactly as
the single-file command does (through ``cli._run``) and returns a record;
it never raises for a bad file, so one failure does not stop the others.

Determinism: a file's result depends only on the file and the options.
Worker processes are started with one BLAS/OpenMP thread each (also for
``-j 1``, which runs in one worker process too), so results are
byte-identical for every ``-j``.  On Dask the workers' environment is the
cluster's; ``docs/ci.md`` says what they need.

A worker process that dies (the OOM killer's SIGKILL, a crash in native
code) fails only the file it was running; see :func:`run_pool`.
"""

from __future__ import annotations

import collections
import glob
import logging
import math
import multiprocessing
import os
import signal
import stat
import sys
import threading
import time
from multiprocessing import connection
from dataclasses import dataclass, field
from pathlib import Path

from hlle_uv.errors import EXIT_GATE, EXIT_INPUT, EXIT_OK, EXIT_SOLVER, HlleUvError, InputError, UsageError

log = logging.getLogger("hlle_uv")

#: Environment variables that pin BLAS / OpenMP to one thread in workers.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")

#: How long to try reaching a Dask scheduler before giving up.
DASK_CONNECT_TIMEOUT = "15s"

#: Exit code of a run stopped by Ctrl-C (128 + SIGINT).
EXIT_INTERRUPTED = 130

# Set in pool worker processes, while one runs a task, and once it has
# been told to stop (see _interrupted).
_POOL_WORKER = False
_IN_TASK = False
_STOPPING = False


# ------------------------------------------------------------------ gates


def gate_failures(metrics, *, max_flipped=None, max_crossings=None, max_stretch=None,
                  max_overlap=None):
    """Quality gates a result exceeds.

    Parameters
    ----------
    metrics : dict
        ``flipped``, ``boundary_intersections``, ``stretch_l2`` and
        ``overlap`` are read; ``None`` or a
        missing value (infinite stretch of a degenerate map) exceeds any
        threshold.
    max_flipped, max_crossings : int, optional
    max_stretch, max_overlap : float, optional

    Returns
    -------
    list of str
        One ``"name value > limit"`` per exceeded gate; empty when all pass.
    """
    failures = []
    for name, limit in (("flipped", max_flipped), ("boundary_intersections", max_crossings),
                        ("stretch_l2", max_stretch), ("overlap", max_overlap)):
        if limit is None:
            continue
        value = metrics.get(name)
        if name == "boundary_intersections" and name not in metrics:
            continue  # measured only where the map has boundary loops
        if value is None or not math.isfinite(value) or value > limit:
            shown = "inf" if value is None or math.isinf(value) else f"{value:.6g}"
            failures.append(f"{name} {shown} > {limit:g}")
    return failures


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
        Keyword options of ``cli._run`` other than paths and progress.
    gates : dict
        Keyword arguments of :func:`gate_failures`.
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
        The batch record: ``input``, ``output`` (``None`` when nothing was
        written), ``status`` (``"ok"``, ``"gate"`` or ``"error"``),
        ``exit_code``, ``error`` (one line or ``None``), ``metrics`` (dict
        or ``None``), ``seconds``.
    """
    global _IN_TASK
    from hlle_uv import cli

    _configure_worker_logging(task.log_level)
    _IN_TASK = True
    start = time.perf_counter()
    record = {"input": task.input, "output": None, "status": "error",
              "exit_code": EXIT_SOLVER, "error": None, "metrics": None}
    try:
        _check_source(task.source)
        metrics = cli._run(task.source, task.target, metrics_path=None,
                           progress=cli._Progress(enabled=False), **task.options)
        # Paths as the user wrote them, not the workers' absolute ones.
        metrics["input"], metrics["output"] = task.input, task.output
        failures = gate_failures(metrics, **task.gates)
        record.update(output=task.output, metrics=cli.jsonable(metrics),
                      status="gate" if failures else "ok",
                      exit_code=EXIT_GATE if failures else EXIT_OK,
                      error="; ".join(failures) or None)
    except KeyboardInterrupt:
        # A terminated pool worker (see _interrupted): the writers have
        # cleaned up, nothing is left to report.  Elsewhere (Dask, tests)
        # Ctrl-C is the caller's.
        if _POOL_WORKER:
            os._exit(EXIT_INTERRUPTED)
        raise
    except HlleUvError as exc:
        where = getattr(exc, "path", None)
        record.update(exit_code=exc.exit_code, error=f"{where}: {exc}" if where else str(exc))
    except (MemoryError, RecursionError) as exc:
        record.update(error=f"out of resources ({type(exc).__name__})")
    except Exception as exc:  # noqa: BLE001 - one bad file must not stop the batch
        record.update(error=f"internal error: {type(exc).__name__}: {exc}")
    finally:
        _IN_TASK = False
    record["seconds"] = round(time.perf_counter() - start, 4)
    return record


def _interrupted(signum, frame):
    # Inside a task: unwind like Ctrl-C, so the atomic writers remove their
    # temporary files on the way out; work() then ends the process.  Idle,
    # there is nothing to clean up.
    global _STOPPING
    _STOPPING = True
    if _IN_TASK:
        raise KeyboardInterrupt
    os._exit(EXIT_INTERRUPTED)


def _init_worker():
    # The parent coordinates Ctrl-C (the terminal sends it to the whole
    # process group); a worker stops when the parent terminates it.
    global _POOL_WORKER
    _POOL_WORKER = True
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _interrupted)


#: Test-only: a worker given a file of this stem SIGKILLs itself once it
#: has acknowledged the task, as the kernel's OOM killer would kill it.
#: Read in the worker only; the test suite is its one user.
TEST_KILL_VARIABLE = "HLLE_UV_TEST_KILL"


def _worker_main(conn):
    """A worker's loop: ``(index, task)`` in, ``("start", index)`` then
    ``("done", index, record)`` out; ``None`` or a closed pipe ends it."""
    _init_worker()
    kill_stem = os.environ.get(TEST_KILL_VARIABLE)
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return  # the parent is gone
        if message is None:
            return
        index, task = message
        try:
            conn.send(("start", index))
        except OSError:
            return
        if kill_stem is not None and Path(task.input).stem == kill_stem:
            os.kill(os.getpid(), signal.SIGKILL)
        try:
            record = work(task)
        except Exception as exc:  # noqa: BLE001 - work() itself failed (an import?)
            record = _failed(task, f"internal error: {type(exc).__name__}: {exc}")
        if _STOPPING:
            # Told to stop, but the interrupt was dropped (see _stop).
            os._exit(EXIT_INTERRUPTED)
        try:
            conn.send(("done", index, record))
        except OSError:
            return


# ------------------------------------------------------------------ running


def _failed(task, message, code=EXIT_SOLVER):
    return {"input": task.input, "output": None, "status": "error", "exit_code": code,
            "error": message, "metrics": None, "seconds": 0.0}


def _output_names(task):
    """Names of the files a task writes (see ``io.write_textured``)."""
    target = Path(task.target)
    if target.suffix.lower() == ".obj":
        return [target.name, target.stem + ".mtl", target.stem + ".png", target.stem + ".jpg"]
    return [target.name]


def _remove_temporaries(tasks):
    """Temporary files of these tasks that a stopped worker may have left.

    ``atomic.write_files`` names them ``.<name>.<random>.tmp``; matching the
    exact output names (escaped: a stem may hold ``[`` or ``*``) leaves the
    temporaries of other files alone.
    """
    for task in tasks:
        folder = Path(task.target).parent
        for name in _output_names(task):
            for tmp in folder.glob(glob.escape(f".{name}.") + "*.tmp"):
                tmp.unlink(missing_ok=True)


def _how_it_ended(exitcode):
    """``killed by signal 9, SIGKILL, out of memory?`` or ``exit code 1``."""
    if exitcode is not None and exitcode < 0:
        number = -exitcode
        try:
            name = signal.Signals(number).name
        except ValueError:
            name = "unknown signal"
        # The kernel's OOM killer is what sends SIGKILL to a busy worker.
        hint = ", out of memory?" if number == signal.SIGKILL else ""
        return f"killed by signal {number}, {name}{hint}"
    return f"exit code {exitcode}"


class _Ordered:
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


def _largest_first(tasks):
    return sorted(range(len(tasks)), key=lambda i: (-tasks[i].size, i))


class _Worker:
    """One worker process and the parent's end of its pipe.

    The parent hands each worker one task at a time, so it always knows
    which file a worker runs: a worker that dies fails exactly that file.
    """

    def __init__(self, context):
        parent, child = context.Pipe(duplex=True)
        self.conn = parent
        self.process = context.Process(target=_worker_main, args=(child,),
                                       name="hlle-uv worker")
        saved = {k: os.environ.get(k) for k in THREAD_VARIABLES}
        # Children inherit the environment at spawn, before they import
        # numpy; an ignored SIGINT is inherited too, closing the window
        # before _init_worker runs.
        os.environ.update({k: "1" for k in THREAD_VARIABLES})
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            self.process.start()
        finally:
            signal.signal(signal.SIGINT, previous)
            for key, value in saved.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value
            child.close()
        self.index = None       # the task handed over, if any
        self.started = False    # the worker has acknowledged it
        self.ever_started = False
        self.closed = False     # the pipe reached end of file

    def give(self, index, task):
        self.index, self.started = index, False
        try:
            self.conn.send((index, task))
        except OSError:
            pass  # dead already: its sentinel says so, and the task goes back

    def receive(self):
        """Messages waiting in the pipe: the ``(index, record)`` of a done task."""
        done = []
        try:
            while self.conn.poll():
                message = self.conn.recv()
                if message[0] == "start":
                    self.started = self.ever_started = True
                else:
                    done.append(message[1:])
                    self.index, self.started = None, False
        except (EOFError, OSError):
            self.closed = True
        return done

    def alive(self):
        return not self.closed and self.process.is_alive()

    def bury(self):
        """Reap a dead worker; its exit code (negative: killed by that signal)."""
        self.process.join()
        self.conn.close()
        return self.process.exitcode

    def close(self):
        """Let an idle worker exit, and reap it."""
        try:
            self.conn.send(None)
        except OSError:
            pass
        self.process.join()
        self.conn.close()


#: A worker that dies before acknowledging its first task is a worker that
#: cannot start (a broken installation); after this many in a row the
#: remaining files fail instead of spawning workers for ever.
MAX_START_FAILURES = 3


def run_pool(tasks, *, jobs, emit, on_done=None):
    """Run tasks on ``jobs`` spawned worker processes.

    A worker that dies (the OOM killer's SIGKILL, a crash in native code)
    fails only the file it was running, with exit code 4; a new worker
    takes its place and the other files run as usual.

    Parameters
    ----------
    tasks : list of Task
    jobs : int
    emit : callable
        ``emit(record)``, called in task order.
    on_done : callable, optional
        ``on_done(record)``, called in completion order (progress).

    Returns
    -------
    list of dict
        The records, in task order.

    Raises
    ------
    KeyboardInterrupt
        On Ctrl-C or SIGTERM, after stopping the workers and removing
        temporary files; any exception of ``emit`` or ``on_done`` is raised
        after the same.
    """
    # Why not concurrent.futures: a worker's death breaks a
    # ProcessPoolExecutor as a whole (BrokenProcessPool for every pending
    # future) and does not say which of the tasks in flight killed it.  Why
    # not one process per file: a process spends longer importing numpy,
    # scipy and trimesh than the whole unwrap of a 3,000-vertex mesh takes,
    # so a batch of small meshes runs about three times as fast on two
    # long-lived workers as with one process each.  So: long-lived workers,
    # one pipe each, one task at a time; the worker acknowledges a task
    # before starting it, which makes a death's attribution exact (a death
    # before the acknowledgement puts the task back in the queue).
    # SIGTERM (a CI job cancelled, kill PID) stops the batch like Ctrl-C:
    # otherwise the workers, orphaned, would each finish a file first.
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _parent_terminated)
    try:
        return _run_workers(tasks, jobs=jobs, emit=emit, on_done=on_done)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _parent_terminated(signum, frame):
    raise KeyboardInterrupt


def _run_workers(tasks, *, jobs, emit, on_done):
    context = multiprocessing.get_context("spawn")
    ordered = _Ordered(len(tasks), emit)
    queue = collections.deque(_largest_first(tasks))
    limit = min(jobs, len(tasks))
    workers = []
    start_failures = 0

    def finish(index, record):
        if on_done is not None:
            on_done(record)
        ordered.add(index, record)

    def hand_out(worker):
        index = queue.popleft()
        worker.give(index, tasks[index])

    try:
        while queue and len(workers) < limit:
            workers.append(_Worker(context))
            hand_out(workers[-1])
        while workers:
            ready = set(connection.wait([w.conn for w in workers]
                                        + [w.process.sentinel for w in workers]))
            for worker in [w for w in workers
                           if w.conn in ready or w.process.sentinel in ready]:
                for index, record in worker.receive():
                    finish(index, record)
                if worker.ever_started:
                    start_failures = 0
                if worker.alive():
                    if worker.index is None:
                        if queue:
                            hand_out(worker)
                        else:
                            worker.close()
                            workers.remove(worker)
                    continue
                # Dead, whatever it was doing: nothing else ends a worker
                # that is still in the list.
                workers.remove(worker)
                exitcode = worker.bury()
                if worker.index is not None and worker.started:
                    task = tasks[worker.index]
                    _remove_temporaries([task])
                    finish(worker.index, _failed(task, f"worker died ({_how_it_ended(exitcode)})"))
                elif worker.index is not None:
                    # Died before taking the task up: not the task's doing.
                    queue.appendleft(worker.index)
                    if not worker.ever_started:
                        start_failures += 1
                if start_failures >= MAX_START_FAILURES:
                    message = f"no worker process could start ({_how_it_ended(exitcode)})"
                    while queue:
                        index = queue.popleft()
                        finish(index, _failed(tasks[index], message))
                if queue and len(workers) < limit:
                    workers.append(_Worker(context))
                    hand_out(workers[-1])
    except BaseException:
        # Ctrl-C, or emit failing (stdout a closed pipe): no worker may go
        # on writing files nobody will hear of.
        _stop(workers, tasks)
        raise
    return ordered.records


#: Seconds a stopped worker gets to unwind (its writers remove their
#: temporary files) before it is killed; the parent removes them then.
STOP_GRACE = 10.0

# Between two SIGTERMs to a worker that has not ended yet (see _stop).
_STOP_REPEAT = 0.25


def _stop(workers, tasks):
    """Stop the workers, wait for them, remove their temporaries.

    Each worker's pipe is closed first: an idle worker, blocked reading
    it, sees the end of the file and leaves, with no need for a signal to
    reach the right one of its threads; a busy one leaves at its next
    message.  SIGTERM makes a busy one unwind now, and is repeated until it
    does: the KeyboardInterrupt it raises can be dropped (raised in a
    finalizer or a ctypes callback, Python prints it and goes on).  After
    :data:`STOP_GRACE` seconds, or a second Ctrl-C, SIGKILL.
    """
    running = [tasks[w.index] for w in workers if w.index is not None]
    for worker in workers:
        worker.conn.close()
    try:
        deadline = time.monotonic() + STOP_GRACE
        while time.monotonic() < deadline:
            alive = [w for w in workers if w.process.is_alive()]
            if not alive:
                break
            for worker in alive:
                worker.process.terminate()  # SIGTERM: see _interrupted
            connection.wait([w.process.sentinel for w in alive], timeout=_STOP_REPEAT)
    except KeyboardInterrupt:
        pass  # a second Ctrl-C: no more waiting for writers to clean up
    finally:
        for worker in workers:
            if worker.process.is_alive():
                worker.process.kill()
            worker.process.join()
        _remove_temporaries(running)


def run_dask(tasks, *, address, emit, on_done=None):
    """Run tasks on an existing Dask distributed cluster.

    Files travel by path: the workers must see ``Task.source`` and
    ``Task.target`` (absolute) on a shared filesystem, and have the same
    hlle-uv installed.

    Parameters
    ----------
    tasks : list of Task
    address : str
        Scheduler address, e.g. ``tcp://10.0.0.5:8786``.
    emit, on_done : callable
        As for :func:`run_pool`.

    Returns
    -------
    list of dict

    Raises
    ------
    UsageError
        Dask is not installed (the ``dask`` extra).
    InputError
        The scheduler cannot be reached.
    """
    try:
        from dask.distributed import Client, as_completed
    except ImportError:
        raise UsageError("--dask needs Dask distributed, which hlle-uv's dask extra adds: "
                         "pip install 'dask[distributed]>=2024.1'") from None
    ordered = _Ordered(len(tasks), emit)
    try:
        client = Client(address, timeout=DASK_CONNECT_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"cannot connect to the Dask scheduler at {address}: {exc}") from None
    futures = {}
    try:
        for i in _largest_first(tasks):
            # pure=False: a rerun must recompute, not reuse a cached result.
            futures[client.submit(work, tasks[i], pure=False, priority=tasks[i].size)] = i
        for fut in as_completed(list(futures)):
            index = futures[fut]
            try:
                record = fut.result()
            except Exception as exc:  # noqa: BLE001 - a lost worker fails its file only
                record = _failed(tasks[index], f"dask: {type(exc).__name__}: {exc}")
            if on_done is not None:
                on_done(record)
            ordered.add(index, record)
    except KeyboardInterrupt:
        # Tasks already running finish on their workers (their writes are
        # atomic); nothing new starts.
        client.cancel(list(futures))
        raise
    finally:
        client.close()
    return ordered.records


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


class Progress:
    """A one-line batch progress bar on stderr (terminals only)."""

    def __init__(self, total, *, enabled, width=30):
        self.total = total
        self.enabled = enabled and total > 0
        self.width = width
        self.done = 0
        self.failed = 0
        self.start = time.perf_counter()
        self.draw()

    def draw(self):
        if not self.enabled:
            return
        filled = self.width * self.done // self.total
        bar = "#" * filled + "." * (self.width - filled)
        extra = f", {self.failed} failed" if self.failed else ""
        elapsed = time.perf_counter() - self.start
        sys.stderr.write(f"\r\033[Khlle-uv: [{bar}] {self.done}/{self.total} files{extra}, "
                         f"{elapsed:.0f} s")
        sys.stderr.flush()

    def clear(self):
        if self.enabled:
            sys.stderr.write("\r\033[K")
            sys.stderr.flush()

    def __call__(self, record):
        self.done += 1
        self.failed += record["status"] != "ok"
        self.draw()


__all__ = ["Task", "work", "plan", "expand_inputs", "gate_failures", "run_pool", "run_dask",
           "worst_exit_code", "summary", "Progress", "EXIT_INTERRUPTED", "EXIT_INPUT"]
