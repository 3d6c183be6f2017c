"""Preconditioned L-BFGS with a feasibility bound on every step.

The refinement's energies are barriers: infinite (or undefined) once a
triangle inverts.  :func:`minimize` is L-BFGS whose line search never
leaves the feasible set (``safe_step``), may be vetoed by a guard (the
boundary-crossing check), and whose initial inverse Hessian is a sparse
solve (``precondition.solve``), refactorized for the current iterate every
few iterations.  The settings are :class:`LbfgsOptions`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from concurrent import futures
from dataclasses import dataclass
from typing import Any

import numpy as np

from hlle_uv import tolerances
from hlle_uv.errors import SolverError
from hlle_uv.execution import default_executor

log = logging.getLogger("hlle_uv")


@dataclass(frozen=True)
class LbfgsOptions:
    """The settings of one :func:`minimize` run.

    Attributes
    ----------
    max_iter : int
        Iteration cap.
    safe_step : callable, optional
        ``safe_step(x, d)`` bounds the step along ``d`` so the iterate stays
        feasible (no triangle inverts); each trial step is at most 0.8 of it.
    memory : int
        Stored L-BFGS pairs.
    window, tol : int, float
        Stop when the energy fell by less than the fraction ``tol`` over the
        last ``window`` iterations.
    done : callable, optional
        ``done(x)``, checked every 5 iterations, stops the loop when true.
    reweight : callable, optional
        ``reweight(x)`` refactorizes the preconditioner for the iterate
        ``x`` every ``refresh`` iterations.
    refresh : int or callable
        The reweighting period, or ``refresh(f0)`` giving it from the
        start's energy ``f0``.
    guard : callable, optional
        ``guard(x_new)`` may veto a step that passed the sufficient-decrease
        test (the boundary-crossing check) by returning the vertices at
        fault instead of None: they are held still for this step, up to
        ``GUARD_HOLDS`` times, and then (or if none are named) the step is
        halved like a rejected one.
    tick : callable, optional
        ``tick(iteration, f)`` after every step (progress reports).
    lower_bound : float, optional
        A value the energy cannot go below: once the energy is within the
        fraction ``bound_gap`` of it, the loop stops, before the first
        iteration if need be.
    bound_gap : float
    near_tol : float, optional
        Within ``NEAR_ISOMETRY_EXCESS`` of ``lower_bound`` the loop also
        stops when its last ``NEAR_ISOMETRY_WINDOW`` iterations removed less
        than this fraction of what is left (default: ``tol`` at the same
        rate per iteration).
    speculate : bool
        ``fun`` is safe to call from another thread: the first trial of
        each line search is evaluated on the second core while
        ``safe_step`` bounds the step (unless the bound shortened the
        previous line search's first step), and used whenever the bound
        does not shorten it, and the start's energy is evaluated there
        while the first reweighting runs: the same numbers, sooner.
    """

    max_iter: int
    safe_step: Callable[[np.ndarray, np.ndarray], float] | None = None
    memory: int = 8
    window: int = tolerances.REFINE_WINDOW
    tol: float = tolerances.REFINE_WINDOW_DECREASE
    done: Callable[[np.ndarray], bool] | None = None
    reweight: Callable[[np.ndarray], Any] | None = None
    refresh: int | Callable[[float], int] = tolerances.REFINE_REFRESH
    guard: Callable[[np.ndarray], np.ndarray | None] | None = None
    tick: Callable[[int, float], Any] | None = None
    lower_bound: float | None = None
    bound_gap: float = 0.0
    near_tol: float | None = None
    speculate: bool = False


def minimize(fun, x, precondition, options, *, budget=None, executor=None):
    """Minimize ``fun`` from ``x`` by preconditioned L-BFGS with backtracking.

    Parameters
    ----------
    fun : callable
        ``fun(x)`` returns ``(f, gradient)``, the gradient (n, 2) float64, or
        a non-finite ``f`` where ``x`` is infeasible.
    x : (n, 2) float
        Feasible start.
    precondition : object
        ``precondition.solve(g)`` applies the initial inverse Hessian to an
        (n, 2) array (a fixed symmetric positive definite operator between
        reweightings).
    options : LbfgsOptions
    budget : object, optional
        A shared vertex-update allowance with ``exhausted`` and
        ``spend(updates)`` (``hlle_uv.refine.budget.WorkBudget``): every
        iteration spends ``n``, and none starts once it is exhausted.
    executor : hlle_uv.execution.Executor, optional
        Where a line search's first trial and a reweighting's energy are
        evaluated while this thread works on (default: the process's
        two-thread executor).

    Returns
    -------
    x : (n, 2) float64
    f : float
    iterations : int

    Raises
    ------
    SolverError
        ``fun`` is not finite at the start.
    """
    executor = default_executor() if executor is None else executor
    return _Run(fun, x, precondition, options, budget, executor).minimize(x)


class _Run:
    """The state of one :func:`minimize` call."""

    def __init__(self, fun, x, precondition, options, budget, executor):
        self.fun, self.precondition, self.options, self.budget = fun, precondition, options, budget
        self.executor = executor
        self.speculate = (options.speculate and options.safe_step is not None
                          and len(x) >= tolerances.SPECULATIVE_TRIAL_MIN_VERTICES)
        # Whether the flip-free cap shortened the last line search's first
        # step.  Then it most likely does again (Igea: 20 of 26 line
        # searches), and a trial on the second core would only compete with
        # the main thread's evaluation of the shortened step.
        self.capped = False

    def minimize(self, x):
        # One preconditioner solve per iteration: h = P⁻¹g is kept for the
        # current iterate and P⁻¹y = h_new - h for every stored pair, so the
        # two-loop recursion gets P⁻¹q by linearity instead of a second
        # solve.  After a refresh the stored P⁻¹y belong to the previous
        # matrix; that only changes the initial Hessian guess, and a
        # direction that is not downhill falls back to -P⁻¹g.
        options, budget = self.options, self.budget
        trail = []
        x = np.ascontiguousarray(x, dtype=np.float64)
        f, g, reweighted = self._start(x)
        if self._near_bound(f):
            return x, f, 0
        refresh = options.refresh(f) if callable(options.refresh) else options.refresh
        history = History(options.memory, x.size)
        h = None
        it = 0
        for it in range(1, options.max_iter + 1):
            if budget is not None:
                if budget.exhausted:
                    it -= 1
                    break
                budget.spend(len(x))
            if (options.reweight is not None and it % refresh == 1
                    and not (it == 1 and reweighted)):
                options.reweight(x)
                h = None
            if h is None:
                h = self.precondition.solve(g)
            accepted, x_new, f_new, g_new = self._step(x, f, g, h, history)
            if not accepted:
                log.debug("refinement line search failed at iteration %d", it)
                break
            h_new = self.precondition.solve(g_new)
            _remember(history, x_new - x, g_new - g, h_new, h)
            h = h_new
            x, f, g = x_new, f_new, g_new
            trail.append(f)
            if options.tick is not None:
                options.tick(it, f)
            if self._stop(trail, f, x, it):
                break
        return x, f, it

    def _start(self, x):
        """The start's ``(f, g)``, and whether the first reweighting is done."""
        reweight = self.options.reweight
        reweighted = self.speculate and reweight is not None
        if reweighted:
            # The first iteration's reweighting needs only x: it runs while
            # the second core evaluates the start.
            start = self.executor.submit(self.fun, x)
            try:
                reweight(x)
            finally:
                futures.wait([start])  # not left running if the reweighting fails
            f, g = start.result()
        else:
            f, g = self.fun(x)
        if not np.isfinite(f):
            raise SolverError("refinement started from an infeasible map")
        return f, g, reweighted

    def _near_bound(self, value):
        lower_bound = self.options.lower_bound
        return lower_bound is not None and value - lower_bound <= self.options.bound_gap * abs(value)

    def _step(self, x, f, g, h, history):
        """One iteration's line search: ``(accepted, x_new, f_new, g_new)``."""
        d = history.direction(g, h)
        slope = dot(g, d)
        if not slope < 0:  # not a descent direction: restart from the preconditioner
            history.clear()
            d = -h
            slope = dot(g, d)
        accepted, x_new, f_new, g_new = self._line_search(x, f, g, d, slope,
                                                          1.0 if len(history) else None)
        if not accepted and len(history):
            # The quasi-Newton direction found no acceptable step (most often
            # the crossing guard vetoing it): once more along -P⁻¹g.
            history.clear()
            d = -h
            accepted, x_new, f_new, g_new = self._line_search(x, f, g, d, dot(g, d), None)
        return accepted, x_new, f_new, g_new

    def _line_search(self, x, f, g, d, slope, step):
        """Backtracking from ``step`` (None: 1% of the layout's extent)."""
        fun, safe_step, guard = self.fun, self.options.safe_step, self.options.guard
        if step is None:
            step = min(1.0, 1.0 / max(np.abs(d).max(), 1e-300) * 1e-2 * extent(x))
        trial, first = None, step
        if self.speculate and not self.capped:
            # The step bound and the first trial are independent and each
            # costs a pass over every triangle: both at once.
            trial, trial_step = self._first_trial(x, d, step), step
        if safe_step is not None:
            step = min(step, 0.8 * safe_step(x, d))
        self.capped = step < first
        holds = 0
        for _ in range(40):
            if trial is not None and step == trial_step:
                # (a shortened step leaves the trial to finish unread)
                x_new, f_new, g_new = trial.result()
            else:
                x_new = x + step * d
                f_new, g_new = fun(x_new)
            trial = None
            if np.isfinite(f_new) and f_new <= f + 1e-4 * step * slope:
                offending = None if guard is None else guard(x_new)
                if offending is None:
                    return True, x_new, f_new, g_new
                held = None
                if len(offending) and holds < tolerances.GUARD_HOLDS:
                    held = _held_direction(g, d, offending)
                if held is not None:
                    holds += 1
                    d, slope = held
                    # The shortened direction has a flip-free bound of its own.
                    if safe_step is not None:
                        step = min(step, 0.8 * safe_step(x, d))
                    continue
            step = _backtrack(f, slope, step, f_new)
        return False, None, None, None

    def _first_trial(self, x, d, step):
        """The future ``(x_t, f_t, g_t)`` of the step ``step`` along ``d``, on the second core."""
        fun = self.fun

        def first_trial(t=step):
            x_t = x + t * d
            return (x_t,) + tuple(fun(x_t))

        return self.executor.submit(first_trial)

    def _stop(self, trail, f, x, it):
        """Whether the loop stops after the step to ``x`` (energy ``f``)."""
        options = self.options
        window, tol, lower_bound = options.window, options.tol, options.lower_bound
        # With a known lower bound the stall test measures progress against
        # what is left to gain, f - bound, so it means the same near an
        # isometry (f - 1 small) as far from one.
        scale = abs(f) if lower_bound is None else f - lower_bound
        if len(trail) > window and trail[-window - 1] - f <= tol * scale:
            return True
        # Near the bound, the same rate over a short window: a stage that
        # has converged there (a near-isometric start: the 300k wave sheet
        # removes 60% of its excess in 6 iterations and 2% in the next 10)
        # stops without waiting out a window of nothing.  Farther from it,
        # plateaus of a few iterations are common (camelhead) and only the
        # whole window decides.
        short = tolerances.NEAR_ISOMETRY_WINDOW
        rate = tol * short / window if options.near_tol is None else options.near_tol
        if (lower_bound is not None and scale <= tolerances.NEAR_ISOMETRY_EXCESS
                and len(trail) > short and trail[-short - 1] - f <= rate * scale):
            return True
        if self._near_bound(f):
            return True
        return bool(options.done is not None and it % 5 == 0 and options.done(x))


def _held_direction(g, d, offending):
    """``d`` with the ``offending`` vertices held still, and its slope; None if not downhill.

    Two stretches of boundary pressed together: shrinking the step only
    moves the contact closer, so the vertices of the offending edges sit
    this step out (unless what is left of the step is not downhill).
    """
    held = d.copy()
    held[offending] = 0.0
    if not dot(g, held) < 0:
        # What the preconditioned step does elsewhere may be uphill on its
        # own: steepest descent is not.
        held = -g * (np.abs(d).max() / max(np.abs(g).max(), 1e-300))
        held[offending] = 0.0
    held_slope = dot(g, held)
    if held_slope < 0:
        return held, held_slope
    return None


def _backtrack(f, slope, step, f_new):
    """The next, shorter trial step after ``step`` was rejected with energy ``f_new``."""
    if np.isfinite(f_new) and f_new > f:
        # Backtrack to the minimizer of the quadratic through f, the slope
        # and f_new (kept within a tenth and a half of the step): fewer
        # trials than halving where the barrier bends the energy up sharply.
        fit = -slope * step * step / (2.0 * (f_new - f - slope * step))
        return min(max(fit, 0.1 * step), 0.5 * step)
    return step * 0.5


def _remember(history, s_vec, y_vec, h_new, h):
    """Store the step's pair ``(s, y, P⁻¹y = h_new - h)`` if its curvature is positive."""
    sy = dot(s_vec, y_vec)
    if sy > 1e-12 * dot(s_vec, s_vec) ** 0.5 * dot(y_vec, y_vec) ** 0.5:
        history.push(s_vec, y_vec, h_new - h, sy)


class History:
    """The last ``memory`` L-BFGS pairs and the products the direction needs.

    Every pair ``(s, y, z = P⁻¹y)`` is a row of a preallocated matrix, and
    the inner products ``sᵢ·yⱼ`` and ``yᵢ·zⱼ`` are kept as pairs arrive, so
    the two-loop recursion runs on scalars: a direction is two
    matrix-vector products for ``sᵢ·g`` and ``yᵢ·P⁻¹g`` and one combination
    of the rows, instead of two dozen passes over (n, 2) arrays, one per
    pair.  The recursion is the textbook one; its sums are rounded in
    another order.

    Parameters
    ----------
    memory : int
        Pairs kept.
    size : int
        Entries of an iterate (``2 n`` for (n, 2) layouts).
    """

    def __init__(self, memory, size):
        self.memory = memory
        # Zeros, not garbage: unused rows join the products with zero weight.
        self.s, self.y, self.z = (np.zeros((memory, size)) for _ in range(3))
        self.sy = np.zeros((memory, memory))  # sy[i, j] = s_i · y_j
        self.yz = np.zeros((memory, memory))  # yz[i, j] = y_i · z_j
        self.rows = []  # oldest pair first

    def __len__(self):
        return len(self.rows)

    def clear(self):
        self.rows = []

    def push(self, s, y, z, sy):
        """Store a pair (each (n, 2)) with ``sy = s·y``, dropping the oldest if full."""
        if len(self.rows) == self.memory:
            row = self.rows.pop(0)
        else:
            row = min(set(range(self.memory)) - set(self.rows))
        self.s[row], self.y[row], self.z[row] = s.ravel(), y.ravel(), z.ravel()
        y_new, z_new = self.y[row], self.z[row]
        self.sy[:, row] = self.s @ y_new
        self.sy[row, row] = sy
        self.yz[:, row] = self.y @ z_new
        self.yz[row, :] = self.z @ y_new
        self.rows.append(row)

    def direction(self, g, h):
        """``-H g`` for the L-BFGS inverse Hessian with ``H0 = γ P⁻¹`` (``h = P⁻¹g``), (n, 2)."""
        rows = self.rows
        k = len(rows)
        if k == 0:
            return -h
        sg = (self.s @ g.ravel())[rows]
        yh = (self.y @ h.ravel())[rows]
        sy = self.sy[np.ix_(rows, rows)]
        yz = self.yz[np.ix_(rows, rows)]
        rho = 1.0 / np.diag(sy)
        # First loop, newest pair first: q = g - Σ_{j>i} α_j y_j when pair i
        # is reached, so s_i·q = s_i·g - Σ_{j>i} α_j s_i·y_j.
        alpha = np.zeros(k)
        for i in range(k - 1, -1, -1):
            alpha[i] = rho[i] * (sg[i] - np.dot(alpha[i + 1:], sy[i, i + 1:]))
        # Scale H0 = γ P⁻¹ with γ = sᵀy / yᵀP⁻¹y of the newest pair, the
        # secant fit in the preconditioner's norm; the longer sᵀPs / sᵀy
        # step is rejected by the barrier far more often.
        gamma = sy[-1, -1] / max(yz[-1, -1], 1e-300)
        # Second loop, oldest first: r = γ(h - Σ α_j z_j) + Σ_{l<i} (α_l - β_l) s_l.
        base = gamma * (yh - yz @ alpha)
        beta = np.zeros(k)
        for i in range(k):
            beta[i] = rho[i] * (base[i] + np.dot(alpha[:i] - beta[:i], sy[:i, i]))
        z_weight, s_weight = np.zeros(self.memory), np.zeros(self.memory)
        z_weight[rows] = gamma * alpha
        s_weight[rows] = alpha - beta
        d = z_weight @ self.z
        d -= s_weight @ self.s
        d = d.reshape(h.shape)
        d -= gamma * h
        return d


def dot(a, b):
    """Inner product of two C-ordered (n, 2) arrays, a float.

    einsum rather than BLAS: a threaded BLAS dot waits for a second core,
    which on a busy machine costs far more than the product itself.
    """
    return float(np.einsum("i,i->", a.ravel(), b.ravel()))


def extent(x):
    """The larger side of the bounding box of an (n, 2) layout, a float."""
    return float(np.max(x.max(axis=0) - x.min(axis=0)))
