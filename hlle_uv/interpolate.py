"""Extend the UVs of a vertex sample to every vertex of the mesh.

The extension minimizes the full-resolution Hessian energy with the sample
held fixed.  Functions affine in the flat coordinates of a developable
surface have zero Hessian energy, so when the sample's UVs are an exact
flattening, so is the extension: free boundary included, with no boundary
condition other than the sample itself.
"""

from __future__ import annotations

import numpy as np
import qdldl
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import tolerances
from .errors import SolverError


def hessian_extender(h, fixed, *, nearest=None):
    """Minimize ``tr(Uᵀ H U)`` over the free vertices, the fixed ones held.

    Up to ``tolerances.DIRECT_EXTENSION_LIMIT`` free vertices ``H_ff`` is
    factorized once and every call is a pair of triangular solves.  Above
    it, a factorization's fill grows faster than the mesh (Igea, 123k free
    vertices: 13.5 s), while conjugate gradients with a Jacobi
    preconditioner converge in a few hundred iterations (1.7 s there),
    because every free vertex is within a Voronoi cell of a fixed one.

    Parameters
    ----------
    h : (n, n) sparse symmetric PSD
        Full-resolution Hessian energy (:func:`hlle_uv.hessian.hessian_energy`).
    fixed : (s,) int
        Vertices whose UVs are known.
    nearest : (n,) int, optional
        For each vertex, the position in ``fixed`` of the fixed vertex
        nearest to it; the iterative solve starts from that one's value.

    Returns
    -------
    callable
        ``extend(fixed_uv)`` with ``fixed_uv`` (s, 2), returning (n, 2).
    """
    n = h.shape[0]
    free = np.ones(n, dtype=bool)
    free[fixed] = False
    h = sp.csr_matrix(h)
    rows = h[free]
    coupling = rows[:, ~free]
    h_ff = rows[:, free]
    order = np.argsort(fixed)
    solve = None  # nothing to solve when every vertex is fixed
    if free.any() and free.sum() <= tolerances.DIRECT_EXTENSION_LIMIT:
        # H_ff is symmetric positive definite once the sample pins the
        # affine null space: an LDLᵀ factorization (QDLDL, approximate
        # minimum degree) of its upper triangle, 25% faster than SuperLU's
        # LU with a symmetric ordering (beetle_20k: 0.12 -> 0.09 s).
        try:
            ldl = qdldl.Solver(sp.triu(h_ff, format="csc"), upper=True)
        except ValueError as exc:
            raise SolverError(f"UV interpolation failed: {exc}") from exc

        def solve(rhs, fixed_uv):
            return np.column_stack([ldl.solve(np.ascontiguousarray(rhs[:, k]))
                                    for k in range(rhs.shape[1])])
    elif free.any():
        diagonal = h_ff.diagonal()
        if np.any(diagonal <= 0):
            raise SolverError("UV interpolation failed: a free vertex has no Hessian energy")
        jacobi = spla.LinearOperator(h_ff.shape, matvec=lambda v: v / diagonal, dtype=np.float64)
        start_of = None if nearest is None else np.asarray(nearest)[free]

        def solve(rhs, fixed_uv):
            out = np.empty_like(rhs)
            for k in range(rhs.shape[1]):
                start = None if start_of is None else np.asarray(fixed_uv)[start_of, k]
                out[:, k], info = spla.cg(h_ff, rhs[:, k], x0=start, M=jacobi,
                                          rtol=tolerances.EXTENSION_CG_TOL,
                                          maxiter=tolerances.EXTENSION_CG_MAX_ITER)
                if info != 0:
                    raise SolverError(f"UV interpolation did not converge in {info} iterations")
            return out

    def extend(fixed_uv):
        uv = np.zeros((n, 2))
        uv[fixed] = fixed_uv
        if solve is not None:
            # ~free lists the fixed vertices in index order.
            uv[free] = solve(-(coupling @ np.asarray(fixed_uv)[order]), fixed_uv)
        if not np.all(np.isfinite(uv)):
            raise SolverError("UV interpolation produced non-finite values")
        return uv

    return extend
