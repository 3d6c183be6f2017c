"""How the stages run: on which thread, timed, their numerical failures reported.

An :class:`Executor` is passed to every stage that can hand work over.  On
big meshes the check runs its independent tests in pairs, one on the second
thread, and the metrics their coverage raster (:meth:`Executor.maybe`); the
pipeline builds the extension's energy and factorization there while the
calling thread samples and runs HLLE; the extension runs its two
conjugate-gradient solves, one on the calling thread and one there;
refinement factorizes and solves its u and v systems, and evaluates each
line search's first trial there while the calling thread bounds the step.
Each result is computed by one thread alone, so it does not depend on
timing, and :meth:`Executor.serial` gives the same numbers on one thread.
Work submitted to the second thread must not wait for work queued behind
it there (the extension's factorization, submitted once the sample is
drawn, takes the energy that thread built before it).

:class:`Stages` times the stages and reports their progress, and
:func:`numerical` turns a stage's numerical failure into a one-line
:class:`~hlle_uv.errors.SolverError`.
"""

from __future__ import annotations

import logging
import os
import time
import warnings
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from hlle_uv.errors import HlleUvError, SolverError

log = logging.getLogger("hlle_uv")

#: From this many faces the check runs its independent tests in pairs, and
#: the metrics their coverage raster, on the two threads.
PARALLEL_CHECK_MIN_FACES = 100_000
#: From this many vertices the refinement's two coordinates are solved
#: concurrently (below it the thread hand-off costs more than it saves).
PARALLEL_SOLVE_MIN = 5000
#: From this many vertices the stretch stage evaluates each line search's
#: first trial on the second thread while the flip-free step bound is found.
SPECULATIVE_TRIAL_MIN_VERTICES = 20_000


class Executor:
    """The calling thread, plus at most one second thread for handed-over work.

    Make one with :meth:`serial` or :meth:`two_threads`; the second thread
    is started at the first hand-off.
    """

    def __init__(self, *, second_thread):
        self._second_thread = bool(second_thread)
        self._worker = None  # (pid, ThreadPoolExecutor)

    @classmethod
    def serial(cls) -> Executor:
        """Everything on the calling thread: ``submit`` runs its work at once."""
        return cls(second_thread=False)

    @classmethod
    def two_threads(cls) -> Executor:
        """Work handed over by ``submit`` runs on one second thread, in turn."""
        return cls(second_thread=True)

    @property
    def is_serial(self) -> bool:
        """True when ``submit`` runs its work on the calling thread before returning."""
        return not self._second_thread

    def _pool(self):
        """The one-thread pool (re-created in a forked child, which inherits
        it without its thread)."""
        if self._worker is None or self._worker[0] != os.getpid():
            self._worker = (os.getpid(),
                            ThreadPoolExecutor(max_workers=1, thread_name_prefix="hlle_uv"))
        return self._worker[1]

    def submit(self, fn, *args, **kwargs) -> Future:
        """``fn(*args, **kwargs)`` on the second thread, or at once when serial.

        Either way a future: its ``result()`` gives the value or raises what
        ``fn`` raised.
        """
        if self._second_thread:
            return self._pool().submit(fn, *args, **kwargs)
        return _done(fn, *args, **kwargs)

    def maybe(self, parallel, fn, *args, **kwargs) -> Future:
        """:meth:`submit` if ``parallel``, else ``fn`` at once on the calling thread.

        Small inputs stay on the calling thread, because handing work over
        and waking the second thread costs more than a small mesh's work
        saves, the more so on a busy machine.
        """
        if parallel:
            return self.submit(fn, *args, **kwargs)
        return _done(fn, *args, **kwargs)


def _done(fn, *args, **kwargs):
    """A future already holding ``fn(*args, **kwargs)`` or what it raised."""
    done = Future()
    try:
        done.set_result(fn(*args, **kwargs))
    except Exception as exc:  # noqa: BLE001 (delivered by result(), as from the thread)
        done.set_exception(exc)
    return done


_DEFAULT = Executor.two_threads()


def default_executor() -> Executor:
    """The process's own two-thread executor, which the stages use unless
    given another: every run in a process shares its one second thread."""
    return _DEFAULT


class Stages:
    """Stage timer that also reports progress.

    ``seconds`` maps each stage's name to its wall time; ``progress``
    (callable or None) is called as ``progress(name, 0.0)`` when a stage
    starts and ``progress(name, 1.0)`` when it ends.
    """

    def __init__(self, progress):
        self.seconds = {}
        self._progress = progress

    def run(self, name, fn, *args, **kwargs):
        """``fn(*args, **kwargs)`` as stage ``name`` (:func:`numerical`), timed."""
        if self._progress is not None:
            self._progress(name, 0.0)
        start = time.perf_counter()
        out = numerical(name, fn, *args, **kwargs)
        self.seconds[name] = round(time.perf_counter() - start, 4)
        log.debug("%s: %.3f s", name, self.seconds[name])
        if self._progress is not None:
            self._progress(name, 1.0)
        return out


#: What a numerical stage raises when its numbers fail it, as opposed to a
#: programming error: LinAlgError (a singular factorization), ARPACK's
#: errors (RuntimeError), FloatingPointError and the other arithmetic
#: errors, ValueError (scipy's "array must not contain infs or NaNs") and
#: AssertionError (from a library's internal checks); not RecursionError,
#: which the command line reports as the resource failure it is.
_NUMERICAL_ERRORS = (np.linalg.LinAlgError, ArithmeticError, RuntimeError, ValueError,
                     AssertionError)


def numerical(name, fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` as stage ``name``: its numerical failures raised
    as one-line SolverErrors (chained), its floating-point warnings logged.

    numpy's RuntimeWarnings would otherwise reach stderr with a source line;
    an operation that makes inf or nan on purpose says so with np.errstate,
    and one that does not is caught by the finiteness checks of the stages'
    results (:func:`hlle_uv.pipeline.unwrap`), not by the warning.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        try:
            out = fn(*args, **kwargs)
        except (HlleUvError, RecursionError):
            raise
        except _NUMERICAL_ERRORS as exc:
            text = str(exc).strip().splitlines()
            reason = f"{type(exc).__name__}: {text[0][:160]}" if text else type(exc).__name__
            raise SolverError(f"{name} stage failed ({reason})") from exc
    for warning in caught:
        log.debug("%s: %s: %s", name, warning.category.__name__, warning.message)
    return out


def timed(seconds, name, fn, *args, **kwargs):
    """``fn(*args, **kwargs)``, its wall time stored as ``seconds[name]`` (a stage run
    on the second thread, without progress reports)."""
    start = time.perf_counter()
    out = fn(*args, **kwargs)
    seconds[name] = round(time.perf_counter() - start, 4)
    log.debug("%s (second thread): %.3f s", name, seconds[name])
    return out
