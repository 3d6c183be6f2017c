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

from .errors import SolverError


def hessian_extender(h, fixed):
    """Minimize ``tr(Uᵀ H U)`` over the free vertices, the fixed ones held.

    The factorization is done once; the returned function solves for any
    values of the fixed vertices (the HLLE coordinates, then the coarse
    warm start).

    Parameters
    ----------
    h : (n, n) sparse symmetric PSD
        Full-resolution Hessian energy (:func:`hlle_uv.hessian.hessian_energy`).
    fixed : (s,) int
        Vertices whose UVs are known.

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
    ldl = None
    if free.any():
        # H_ff is symmetric positive definite once the sample pins the
        # affine null space: an LDLᵀ factorization (QDLDL, approximate
        # minimum degree) of its upper triangle, 25% faster than SuperLU's
        # LU with a symmetric ordering (beetle_20k: 0.12 -> 0.09 s).
        upper = sp.triu(rows[:, free], format="csc")
        try:
            ldl = qdldl.Solver(upper, upper=True)
        except ValueError as exc:
            raise SolverError(f"UV interpolation failed: {exc}") from exc
    order = np.argsort(fixed)

    def extend(fixed_uv):
        uv = np.zeros((n, 2))
        uv[fixed] = fixed_uv
        if ldl is not None:
            # ~free lists the fixed vertices in index order.
            rhs = -(coupling @ np.asarray(fixed_uv)[order])
            uv[free] = np.column_stack([ldl.solve(np.ascontiguousarray(rhs[:, k]))
                                        for k in range(rhs.shape[1])])
        if not np.all(np.isfinite(uv)):
            raise SolverError("UV interpolation produced non-finite values")
        return uv

    return extend

