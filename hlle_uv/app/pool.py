"""Run a batch's tasks on worker processes of this machine.

A worker process that dies (the OOM killer's SIGKILL, a crash in native
code) fails only the file it was running; see :func:`run_pool`.  Ctrl-C or
SIGTERM stops the workers, which remove their temporary files on the way
out; files already complete stay.
"""

from __future__ import annotations

import collections
import glob
import multiprocessing
import os
import signal
import threading
import time
from multiprocessing import connection
from pathlib import Path

from hlle_uv.app.batch import Ordered, failed, largest_first, work
from hlle_uv.app.outcomes import EXIT_INTERRUPTED

#: Environment variables that pin BLAS / OpenMP to one thread in workers.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")

# Set in a worker process while it runs a task, and once it has been told
# to stop (see _interrupted).
_IN_TASK = False
_STOPPING = False


# ------------------------------------------------------------------ in a worker


def _work(task):
    """:func:`hlle_uv.app.batch.work` in a pool worker, which SIGTERM ends."""
    global _IN_TASK
    _IN_TASK = True
    try:
        return work(task)
    except KeyboardInterrupt:
        # Terminated (see _interrupted): the writers have cleaned up,
        # nothing is left to report.
        os._exit(EXIT_INTERRUPTED)
    finally:
        _IN_TASK = False


def _interrupted(signum, frame):
    # Inside a task: unwind like Ctrl-C, so the atomic writers remove their
    # temporary files on the way out; _work() then ends the process.  Idle,
    # there is nothing to clean up.
    global _STOPPING
    _STOPPING = True
    if _IN_TASK:
        raise KeyboardInterrupt
    os._exit(EXIT_INTERRUPTED)


def _init_worker():
    # The parent coordinates Ctrl-C (the terminal sends it to the whole
    # process group); a worker stops when the parent terminates it.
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
            record = _work(task)
        except Exception as exc:  # noqa: BLE001 - work() itself failed (an import?)
            record = failed(task, f"internal error: {type(exc).__name__}: {exc}")
        if _STOPPING:
            # Told to stop, but the interrupt was dropped (see _stop).
            os._exit(EXIT_INTERRUPTED)
        try:
            conn.send(("done", index, record))
        except OSError:
            return


# ------------------------------------------------------------------ running


def _output_names(task):
    """Names of the files a task writes (see ``io.write_textured``)."""
    target = Path(task.target)
    if target.suffix.lower() == ".obj":
        return [target.name, target.stem + ".mtl", target.stem + ".png", target.stem + ".jpg"]
    return [target.name]


def remove_temporaries(tasks):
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
    ordered = Ordered(len(tasks), emit)
    queue = collections.deque(largest_first(tasks))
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
                    remove_temporaries([task])
                    finish(worker.index, failed(task, f"worker died ({_how_it_ended(exitcode)})"))
                elif worker.index is not None:
                    # Died before taking the task up: not the task's doing.
                    queue.appendleft(worker.index)
                    if not worker.ever_started:
                        start_failures += 1
                if start_failures >= MAX_START_FAILURES:
                    message = f"no worker process could start ({_how_it_ended(exitcode)})"
                    while queue:
                        index = queue.popleft()
                        finish(index, failed(tasks[index], message))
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
        remove_temporaries(running)


__all__ = [
    "MAX_START_FAILURES",
    "STOP_GRACE",
    "TEST_KILL_VARIABLE",
    "THREAD_VARIABLES",
    "remove_temporaries",
    "run_pool",
]
