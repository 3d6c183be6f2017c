"""Sparse symmetric factorizations of one pattern: symbolic analysis once, numeric per update.

Every solver of the package that factorizes (the Hessian extension, the
refinement's preconditioner, the conformal polish, the bijective
refinement's Newton steps, HLLE's shift-invert) holds one sparsity
pattern and refactorizes it with new values, often dozens of times.
:class:`SymmetricFactor` is that object.

The backend is chosen by one rule:

- **CHOLMOD's supernodal Cholesky** (SuiteSparse, through ``cvxopt``'s
  wheels, which bundle it with a single-threaded OpenBLAS) by default.
  Supernodes turn the numeric factorization into dense BLAS blocks: on a
  mesh's 2n x 2n Newton matrix (63k unknowns) it is over three times
  faster than an up-looking LDLᵀ, and its ordering pass several times
  faster; it also wins where the second thread works beside it (the
  extension's factorization during HLLE), although cvxopt holds the
  interpreter lock while it factorizes.
- **qdldl's LDLᵀ** where two factorizations run side by side, one on each
  thread (``concurrent=True``: the refinement preconditioner's u and v
  matrices): qdldl releases the interpreter lock, so the two overlap
  instead of taking turns.  qdldl is also the fallback when CHOLMOD finds
  a pivot that is not positive (a barrier Hessian that rounding left
  semi-definite) or ``cvxopt`` is not importable.  A pattern that falls
  back stays on qdldl, so a descent does not switch back and forth.
"""

from __future__ import annotations

import functools

import numpy as np
import qdldl
import scipy.sparse as sp


@functools.lru_cache(maxsize=1)
def _cholmod():
    """``(cvxopt, cvxopt.cholmod)``, or ``None`` when cvxopt is not installed."""
    try:
        import cvxopt
        from cvxopt import cholmod
    except ImportError:  # pragma: no cover - cvxopt is a dependency
        return None
    cholmod.options["supernodal"] = 2
    cholmod.options["postorder"] = True
    return cvxopt, cholmod


class SymmetricFactor:
    """A factorization of symmetric matrices that share one sparsity pattern.

    Parameters
    ----------
    upper : (n, n) scipy.sparse matrix
        The upper triangle (diagonal included) of the first matrix.  Later
        :meth:`update` calls must pass the same pattern: the same entries,
        in the same order, once converted to CSC.
    concurrent : bool
        True when another factorization runs beside this one on the other
        thread: qdldl's LDLᵀ from the start (it releases the interpreter
        lock).

    Attributes
    ----------
    backend : str
        ``"cholmod"`` or ``"qdldl"``: the factorization in use.
    """

    def __init__(self, upper, *, concurrent=False):
        upper = sp.csc_matrix(upper)
        upper.sort_indices()
        self.n = upper.shape[0]
        self._qdldl = None
        self._chol = None
        self.backend = "qdldl"
        if not concurrent and _cholmod() is not None:
            self._start_cholmod(upper)
        if self._chol is None:
            self._start_qdldl(upper)

    # CHOLMOD reads the lower triangle in CSC order, which for a symmetric
    # matrix is the upper triangle's CSR order: a fixed permutation of the
    # upper CSC values, found once.
    def _start_cholmod(self, upper):
        cvxopt, cholmod = _cholmod()
        lower = upper.T.tocsc()
        lower.sort_indices()
        order = sp.csc_matrix((np.arange(upper.nnz, dtype=np.float64) + 1.0, upper.indices,
                               upper.indptr), shape=upper.shape).T.tocsc()
        order.sort_indices()
        self._to_lower = order.data.astype(np.int64) - 1
        columns = np.repeat(np.arange(self.n, dtype=np.int64), np.diff(lower.indptr))
        self._matrix = cvxopt.spmatrix(
            cvxopt.matrix(np.ascontiguousarray(upper.data[self._to_lower])),
            cvxopt.matrix(lower.indices.astype(np.int64)), cvxopt.matrix(columns),
            (self.n, self.n))
        self._symbolic = cholmod.symbolic(self._matrix)
        if self._numeric_cholmod():
            self._chol = cholmod
            self.backend = "cholmod"

    def _numeric_cholmod(self):
        try:
            _cholmod()[1].numeric(self._matrix, self._symbolic)
        except ArithmeticError:  # a pivot that is not positive
            return False
        return True

    def _start_qdldl(self, upper):
        self._chol = None
        self.backend = "qdldl"
        self._qdldl = qdldl.Solver(upper, upper=True)

    def update(self, upper):
        """Refactorize with the values of ``upper`` (the first matrix's pattern)."""
        upper = sp.csc_matrix(upper)
        upper.sort_indices()
        if self._chol is not None:
            # ``V`` hands out a copy: the values are replaced, not written through.
            self._matrix.V = _cholmod()[0].matrix(np.ascontiguousarray(upper.data[self._to_lower]))
            if self._numeric_cholmod():
                return
            self._chol = None
        if self._qdldl is None:
            self._start_qdldl(upper)
        else:
            self._qdldl.update(upper, upper=True)

    def solve(self, rhs):
        """``A⁻¹ rhs`` for ``rhs`` (n,) or (n, k); returns float64 of the same shape."""
        rhs = np.asarray(rhs, dtype=np.float64)
        if self._chol is None:
            if rhs.ndim == 1:
                return self._qdldl.solve(rhs)
            return np.column_stack([self._qdldl.solve(np.ascontiguousarray(column))
                                    for column in rhs.T])
        cvxopt = _cholmod()[0]
        block = cvxopt.matrix(np.asfortranarray(rhs.reshape(self.n, -1)))
        self._chol.solve(self._symbolic, block)
        out = np.array(block, copy=True)
        return out.reshape(rhs.shape)
