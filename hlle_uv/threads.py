"""The one background thread of hlle-uv's stages: the second core.

The check runs its independent tests in pairs, one here, and the metrics
their coverage raster; the pipeline
builds the extension's energy and factorization here while the main thread
samples and runs HLLE; refinement factorizes and solves its u
and v systems, and the extension runs its two conjugate-gradient solves,
one on the calling thread and one here.  Each result is computed by one
thread alone, so it does not depend on timing.  Work submitted here must
not itself wait on this thread (the extension's setup waits only for the
sample, which the main thread hands over before it waits on anything here).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

_WORKER = None


def second_core():
    """The one-thread executor (re-created in a forked child, which inherits it without its thread)."""
    global _WORKER
    if _WORKER is None or _WORKER[0] != os.getpid():
        _WORKER = (os.getpid(), ThreadPoolExecutor(max_workers=1, thread_name_prefix="hlle_uv"))
    return _WORKER[1]
