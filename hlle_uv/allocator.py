"""How the ``hlle-uv`` process hands freed memory back to the system: it does not.

By default glibc serves each large numpy temporary by a fresh ``mmap`` and
unmaps it when it is freed, and gives each thread its own arena; every new
temporary is then faulted in and zeroed by the kernel page by page again.
A million-vertex run allocates and frees tens of gigabytes that way.  On
the virtual machine this project is measured on, memory the process has
not touched yet costs several milliseconds per MB (the host reclaims freed
guest pages), and the 1M sheet spent 31 s of its 55 s in the kernel.

With one arena for both threads, no ``mmap`` for large blocks and no
trimming, freed memory stays in the process and the next temporary reuses
it.  Measured alternately on the 1M sheet: 48.3 / 43.8 s -> 40.0 / 33.0 s
end to end, 21-27 s -> 9-19 s in the kernel, and peak RSS 2.32 -> 2.17 GB
(one arena instead of a heap per thread).  At 100k vertices the time is
the same within noise and the peak 350 -> 310 MB.

numpy also asks the kernel for transparent huge pages (``madvise``) on
every array of 4 MB or more.  Where the kernel then compacts memory to
find a free 2 MB page on the fault (``defrag`` set to ``madvise``, this
machine's default), fresh memory costs more, not less: 1.2 GB of new
arrays took 8-10 s with huge pages and 0.5-2 s without them, and the 1M
sheet spent 13-15 s in the kernel against 9-10 s (34.9 / 33.8 s against
37.0 / 39.8 s end to end, alternating).  :func:`avoid_huge_page_stalls`
turns numpy's request off.

Only the console entry point (and the batch workers, processes of
hlle-uv's own) call these: a library should not change the allocator of
the program that imports it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import sys

log = logging.getLogger("hlle_uv")

# glibc's mallopt parameters (malloc.h).
_M_TRIM_THRESHOLD = -1
_M_TOP_PAD = -2
_M_MMAP_MAX = -4
_M_ARENA_MAX = -8

#: Heap growth per request, so a run grows its heap in few steps.
_TOP_PAD = 64 << 20


def keep_freed_memory():
    """Keep freed memory in the process for reuse instead of returning it.

    glibc only: one arena for every thread, large blocks from the heap
    instead of ``mmap``, and the heap's free top kept (up to 2 GB).  Must
    run before the process starts threads.  Does nothing on other systems,
    or when any ``MALLOC_*`` environment variable is set (the user has
    tuned the allocator already; ``MALLOC_ARENA_MAX=8`` restores glibc's
    behaviour but for the arena count).

    Returns
    -------
    bool
        Whether the settings were applied.
    """
    if not sys.platform.startswith("linux") or any(k.startswith("MALLOC_") for k in os.environ):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    # mallopt returns 1 on success and 0 where a setting is unknown (musl
    # has no mallopt settings at all).
    done = all(mallopt(param, value) == 1 for param, value in (
        (_M_ARENA_MAX, 1), (_M_MMAP_MAX, 0), (_M_TRIM_THRESHOLD, 2**31 - 1),
        (_M_TOP_PAD, _TOP_PAD)))
    log.debug("allocator keeps freed memory: %s", done)
    return done


def avoid_huge_page_stalls():
    """Stop numpy from asking for transparent huge pages on large arrays.

    Does nothing when ``NUMPY_MADVISE_HUGEPAGE`` is set (the user chose),
    or where numpy has no such setting.

    Returns
    -------
    bool
        Whether numpy's request was turned off.
    """
    if "NUMPY_MADVISE_HUGEPAGE" in os.environ:
        return False
    import numpy as np

    # numpy 2 moved its internals from numpy.core to numpy._core.
    internals = getattr(np, "_core", None) or getattr(np, "core", None)
    setter = getattr(getattr(internals, "multiarray", None), "_set_madvise_hugepage", None)
    if setter is None:
        return False
    setter(False)
    log.debug("numpy's huge-page requests are off")
    return True


def tune_process():
    """Both settings, for a process of hlle-uv's own (the command, a batch worker)."""
    keep_freed_memory()
    avoid_huge_page_stalls()
