"""The one background thread of hlle-uv's stages: the second core.

On big meshes the check runs its independent tests in pairs, one here, and
the metrics their coverage raster (:func:`on_second_core`); the pipeline
builds the extension's energy and factorization here while the main thread
samples and runs HLLE; the extension runs its two conjugate-gradient
solves, one on the calling thread and one here; refinement factorizes and
solves its u and v systems, and evaluates each line search's first trial
here while the main thread bounds the step.  Each result is computed by
one thread alone, so it does not depend on timing.  Work submitted here must
not itself wait on this thread (the extension's setup waits only for the
sample, which the main thread hands over before it waits on anything here).
"""

from __future__ import annotations

import os
from concurrent.futures import Future, ThreadPoolExecutor

_WORKER = None


def second_core():
    """The one-thread executor (re-created in a forked child, which inherits it without its thread)."""
    global _WORKER
    if _WORKER is None or _WORKER[0] != os.getpid():
        _WORKER = (os.getpid(), ThreadPoolExecutor(max_workers=1, thread_name_prefix="hlle_uv"))
    return _WORKER[1]


def on_second_core(parallel, fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` on the second core if ``parallel``, else right here.

    Either way a future: its ``result()`` gives the value or raises what
    ``fn`` raised.  Small inputs stay on the calling thread, because handing
    work over and waking the second core costs more than a small mesh's
    work saves, the more so on a busy machine.
    """
    if parallel:
        return second_core().submit(fn, *args, **kwargs)
    done = Future()
    try:
        done.set_result(fn(*args, **kwargs))
    except Exception as exc:  # delivered by result(), as from the thread
        done.set_exception(exc)
    return done
