"""Quality gates: the thresholds a map must stay within, and their exit code.

The map command (one file or a batch) and the metrics command apply the
same gates, so that a CI job means the same thing by ``--max-stretch``
whichever command it runs.  Exceeding a gate never stops a run: the
output is written, and the exit code says so.
"""

from __future__ import annotations

import math

from hlle_uv.errors import EXIT_GATE, EXIT_OK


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


def gate_exit_code(failures):
    """The exit code of a result with these gate failures: 3 if any, else 0.

    Parameters
    ----------
    failures : list of str
        As :func:`gate_failures` returns.
    """
    return EXIT_GATE if failures else EXIT_OK


__all__ = ["gate_exit_code", "gate_failures"]
