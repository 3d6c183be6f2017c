"""Run a batch's tasks on an existing Dask distributed cluster (``--dask``).

Needs hlle-uv's ``dask`` extra; imported only when a batch asks for it.
"""

from __future__ import annotations

from hlle_uv.app.batch import Ordered, failed, largest_first, work
from hlle_uv.errors import InputError, UsageError

#: How long to try reaching a Dask scheduler before giving up.
DASK_CONNECT_TIMEOUT = "15s"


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
        As for :func:`hlle_uv.app.pool.run_pool`.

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
    ordered = Ordered(len(tasks), emit)
    try:
        client = Client(address, timeout=DASK_CONNECT_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"cannot connect to the Dask scheduler at {address}: {exc}") from None
    futures = {}
    try:
        for i in largest_first(tasks):
            # pure=False: a rerun must recompute, not reuse a cached result.
            futures[client.submit(work, tasks[i], pure=False, priority=tasks[i].size)] = i
        for fut in as_completed(list(futures)):
            index = futures[fut]
            try:
                record = fut.result()
            except Exception as exc:  # noqa: BLE001 - a lost worker fails its file only
                record = failed(tasks[index], f"dask: {type(exc).__name__}: {exc}")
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


__all__ = ["DASK_CONNECT_TIMEOUT", "run_dask"]
