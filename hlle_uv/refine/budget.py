"""The vertex-update allowance every minimization of one refinement shares.

A refinement runs many L-BFGS minimizations (local untangles, ε-rounds,
the stretch stage, retries from another start); one :class:`WorkBudget`
caps their total, set for a block of code by :func:`work_budget` and read
by each minimization through :func:`current_budget`.
"""

from __future__ import annotations

import contextlib
import contextvars


class WorkBudget:
    """Vertex updates a refinement may still spend, shared by all its stages.

    An L-BFGS iteration over ``k`` vertices spends ``k``: a count, not a
    clock, so the same input stops at the same iterate on any machine.
    """

    def __init__(self, updates):
        self.left = int(updates)
        self.spent = 0

    @property
    def exhausted(self):
        return self.left <= 0

    def spend(self, updates):
        self.left -= updates
        self.spent += updates


_BUDGET = contextvars.ContextVar("hlle_uv_refine_budget", default=None)


@contextlib.contextmanager
def work_budget(updates):
    """Every refinement minimization of this thread within the block shares ``updates`` vertex updates.

    Yields the :class:`WorkBudget`; ``None`` (no budget) is allowed.
    """
    budget = None if updates is None else WorkBudget(updates)
    token = _BUDGET.set(budget)
    try:
        yield budget
    finally:
        _BUDGET.reset(token)


def current_budget():
    """The :class:`WorkBudget` of the enclosing :func:`work_budget` block of this thread, or None."""
    return _BUDGET.get()
