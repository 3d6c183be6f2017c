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

For a large mesh the command also touches, on the idle second core while
it imports its libraries, reads and checks the mesh, about as much heap as
the run will grow to, and frees it for the stages' arrays to reuse
(:func:`prefault_for`): on the 1M sheet 10.74 -> 10.16 s, median of four
alternating pairs.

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


def _libc_function(name):
    """The C library's function ``name`` through ctypes, or None where there is none."""
    try:
        return getattr(ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6"), name)
    except (OSError, AttributeError):
        return None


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
    mallopt = _libc_function("mallopt")
    if mallopt is None:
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


_KEEPS_FREED_MEMORY = False
#: Pages are touched, and handed to the process's arrays, this much at a time.
_PREFAULT_BLOCK = 64 << 20
#: A run's heap growth per byte of input file, by format: about 1.8 kB
#: per vertex (the 1M sheet grows to 1.8-1.9 GB), over the file's bytes
#: per vertex (OBJ and OFF text about 82, binary PLY 38, STL about 100,
#: GLB about 36).
_GROWTH_PER_FILE_BYTE = {".obj": 22, ".off": 22, ".ply": 47, ".stl": 18, ".glb": 50, ".gltf": 22}
#: Below this expected growth the run is too short for touching pages on
#: the side to pay: both cores are busy from the start (Igea, 127k
#: vertices: 2.84 -> 2.93 s with it; the 100k sheet the same within noise;
#: the 1M sheet 10.74 -> 10.16 s, its check 0.96-1.96 -> 0.73-0.78 s).
PREFAULT_MIN_BYTES = 256 << 20
#: At most this much is touched, and at most this share of the memory
#: available.
PREFAULT_MAX_BYTES = 1536 << 20
PREFAULT_MAX_AVAILABLE = 0.25


def tune_process():
    """Both settings, for a process of hlle-uv's own (the command, a batch worker)."""
    global _KEEPS_FREED_MEMORY
    _KEEPS_FREED_MEMORY = keep_freed_memory() or _KEEPS_FREED_MEMORY
    avoid_huge_page_stalls()


def expected_growth(path):
    """Bytes a run on the mesh file ``path`` is expected to add to the heap (0 if unknown)."""
    try:
        size = os.stat(path).st_size
    except OSError:
        return 0
    return int(size * _GROWTH_PER_FILE_BYTE.get(os.path.splitext(str(path))[1].lower(), 0))


def _available_memory():
    try:
        with open("/proc/meminfo") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 0


def prefault_for(path):
    """:func:`prefault_heap` sized for a run on the mesh file ``path``, if it is large.

    Returns
    -------
    threading.Thread or None
    """
    nbytes = expected_growth(path)
    if nbytes < PREFAULT_MIN_BYTES:
        return None
    nbytes = min(nbytes, PREFAULT_MAX_BYTES, int(PREFAULT_MAX_AVAILABLE * _available_memory()))
    return prefault_heap(nbytes)


def prefault_heap(nbytes):
    """Fault ``nbytes`` of heap in on a background thread, then free them for reuse.

    Memory the process touches for the first time costs 1.6 ms per MB on
    this machine (1 GB: 1.75 s the first time, 0.13 s again), and a run's
    arrays grow its heap to its peak that way, on whichever thread touches
    them.  While the command imports its libraries and reads the mesh the
    second core is idle: there the pages of one large block are touched
    (ctypes' memset releases the interpreter lock) and the block is freed,
    and since freed memory stays in the process (:func:`keep_freed_memory`)
    the stages' arrays are then carved from pages already in place.  Does
    nothing unless :func:`tune_process` kept freed memory (glibc), and for
    blocks too small to matter.

    Returns
    -------
    threading.Thread or None
        The thread (a daemon), already started.
    """
    if not _KEEPS_FREED_MEMORY or nbytes < _PREFAULT_BLOCK:
        return None
    import threading

    malloc, free = _libc_function("malloc"), _libc_function("free")
    if malloc is None or free is None:
        return None
    malloc.argtypes, malloc.restype = [ctypes.c_size_t], ctypes.c_void_p
    free.argtypes, free.restype = [ctypes.c_void_p], None

    def touch():
        # All blocks are reserved first, so a block freed early (and taken
        # by the stages' next arrays) is not the one touched next.
        blocks = [malloc(_PREFAULT_BLOCK) for _ in range(max(1, nbytes // _PREFAULT_BLOCK))]
        for block in blocks:
            if block:
                ctypes.memset(block, 0, _PREFAULT_BLOCK)
                free(block)

    thread = threading.Thread(target=touch, name="hlle_uv-prefault", daemon=True)
    thread.start()
    return thread
