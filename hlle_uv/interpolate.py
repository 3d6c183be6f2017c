"""Extend the UVs of a vertex sample to every vertex of the mesh.

The extension minimizes the full-resolution Hessian energy with the sample
held fixed.  Functions affine in the flat coordinates of a developable
surface have zero Hessian energy, so when the sample's UVs are an exact
flattening, so is the extension: free boundary included, with no boundary
condition other than the sample itself.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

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
    coupling = h[free][:, ~free]
    lu = None
    if free.any():
        h_ff = h[free][:, free].tocsc()
        try:
            # H_ff is symmetric positive definite once the sample pins the
            # affine null space; SuperLU with a symmetric ordering keeps the
            # fill of this 2-ring stencil moderate.
            lu = spla.splu(h_ff, permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})
        except RuntimeError as exc:
            raise SolverError(f"UV interpolation failed: {exc}") from exc
    order = np.argsort(fixed)

    def extend(fixed_uv):
        uv = np.zeros((n, 2))
        uv[fixed] = fixed_uv
        if lu is not None:
            # ~free lists the fixed vertices in index order.
            uv[free] = lu.solve(-(coupling @ np.asarray(fixed_uv)[order]))
        if not np.all(np.isfinite(uv)):
            raise SolverError("UV interpolation produced non-finite values")
        return uv

    return extend

