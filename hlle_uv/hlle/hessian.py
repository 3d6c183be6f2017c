"""The Hessian (HLLE) energy of a sampled surface, and its null space.

Donoho & Grimes (2003) estimate, for every point, a functional that maps
the values of a function on the point's neighbourhood to the Hessian of
that function in the neighbourhood's tangent coordinates.  Summing the
squared estimates over all neighbourhoods gives a sparse positive
semi-definite matrix ``H``; functions that are affine in isometric
coordinates of the surface have zero Hessian everywhere, so for a
developable surface the null space of ``H`` is spanned by the constant and
the two flat coordinates.

The neighbourhoods are those of :mod:`hlle_uv.hlle.neighbourhoods`, the
local estimators those of :mod:`hlle_uv.hlle.estimators`.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from hlle_uv import tolerances
from hlle_uv.errors import SolverError
from hlle_uv.geometry import topology
from hlle_uv.hlle.estimators import local_hessian_estimators
from hlle_uv.hlle.neighbourhoods import batches
from hlle_uv.linalg import SymmetricFactor


def hessian_energy(points, hoods, *, normals=None, degree=2, unbend=False, tangents=None):
    """Assemble the global sparse Hessian energy matrix.

    Parameters
    ----------
    points : (n, 3) float
    hoods : hlle_uv.hlle.neighbourhoods.Neighbourhoods
    normals : (n, 3) float, optional
        See :func:`hlle_uv.hlle.estimators.local_hessian_estimators`.
    degree : {2, 3}
    unbend : bool
        See :func:`hlle_uv.hlle.estimators.local_hessian_estimators`.
        Neighbourhoods too small for a cubic fit fall back to the
        quadratic one.
    tangents : TangentCache, optional
        From :func:`hlle_uv.hlle.estimators.poor_fits` on the same points
        and normals: its tangent coordinates are reused where a
        neighbourhood is unchanged.

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix
        Symmetric positive semi-definite; ``f @ H @ f`` is the summed squared
        Hessian estimate of the function ``f``.
    """
    n = len(points)
    sizes = hoods.sizes
    # One sparse row of A per Hessian component of each neighbourhood,
    # neighbourhoods by size and in order within a size: A's CSR arrays are
    # filled in place, a chunk of neighbourhoods at a time, so the stacked
    # SVD/QR temporaries stay a few megabytes (built whole, they would
    # take eight times the matrix's own memory).
    order = np.argsort(sizes, kind="stable")
    lengths = np.repeat(sizes[order], 3)
    total = int(lengths.sum())
    index = topology.index_dtype(max(n, total))
    indptr = np.zeros(len(lengths) + 1, dtype=index)
    np.cumsum(lengths, out=indptr[1:])
    vals = np.empty(total)
    cols = np.empty(total, dtype=index)
    at = 0
    for size, centres in batches(sizes):
        idx = hoods.members(centres, size)
        est = local_hessian_estimators(points, centres, idx, normals=normals,
                                       degree=degree if size >= 11 else 2, unbend=unbend,
                                       tangents=tangents)
        block = slice(at, at + est.size)
        vals[block].reshape(est.shape)[...] = est
        cols[block].reshape(est.shape)[...] = idx[:, None, :]
        at += est.size
    if tangents is not None:
        tangents.clear()  # 0.14 GB at a million vertices, not kept through the product
    # H = AᵀA: a sparse product sums the overlapping blocks in half the time
    # of deduplicating k² triplets per neighbourhood.  It is symmetric to
    # the bit: entries (i, j) and (j, i) add the same products A_ki A_kj in
    # the same order of k (Aᵀ's rows are sorted), so it needs no
    # symmetrization.
    a = sp.csr_matrix((vals, cols, indptr), shape=(len(lengths), n))
    del vals, cols
    h = a.T.tocsr() @ a
    del a
    # The product lists each row's columns in no particular order, and
    # nothing needs one: the factorizations take a triangle, which scipy
    # sorts (reordering the rows would be a costly pass of its own).
    return h


def flat_coordinates(h, *, seed=0):
    """The two non-constant null vectors of ``H``.

    The three eigenvectors of smallest eigenvalue are computed with a
    shift-invert Lanczos solve; the constant is then projected out, and the
    2-D subspace that remains is returned.

    Parameters
    ----------
    h : (n, n) sparse symmetric PSD matrix
    seed : int
        Seeds the solver's start vector (ARPACK's default is random, which
        would make two identical runs differ in the last digits).

    Returns
    -------
    coords : (n, 2) float64
        Orthonormal, zero-mean columns spanning the embedding.  Their sign
        and rotation are arbitrary; later stages fix the linear map.
    eigenvalues : (3,) float64
    """
    n = h.shape[0]
    if n < 4:
        raise SolverError("too few points for an HLLE embedding (need at least 4)")
    if not np.all(np.isfinite(h.data)):
        # LAPACK would print "DLASCL parameter number 4 had an illegal value"
        # on stdout before failing.
        raise SolverError("HLLE eigensolve failed: the Hessian energy has non-finite entries "
                          "(coincident points in a neighbourhood)")
    scale = float(abs(h).sum()) / n
    shift = -tolerances.EIGEN_SHIFT_RELATIVE * max(scale, 1e-300)
    v0 = np.random.default_rng(seed).uniform(0.5, 1.5, n)
    try:
        if n <= 600:
            evals, evecs = np.linalg.eigh(h.toarray())
            evals, evecs = evals[:3], evecs[:, :3]
        else:
            # eigsh's own shift-invert factorization is an LU with COLAMD
            # ordering; H - σI is symmetric positive definite (σ < 0), so a
            # Cholesky factorization of its upper triangle (CHOLMOD's
            # supernodal one, see hlle_uv.linalg) does the same job in a
            # fraction of the time.
            shifted = sp.triu(h - shift * sp.identity(n, format="csc"), format="csc")
            ldl = SymmetricFactor(shifted)

            def solve(b):
                return ldl.solve(np.ascontiguousarray(b, dtype=np.float64).ravel())

            inverse = spla.LinearOperator((n, n), matvec=solve, dtype=np.float64)
            evals, evecs = spla.eigsh(
                h, k=3, sigma=shift, which="LM", v0=v0, tol=tolerances.EIGEN_TOL, OPinv=inverse,
            )
    except (RuntimeError, ValueError, spla.ArpackError, spla.ArpackNoConvergence) as exc:
        raise SolverError(f"HLLE eigensolve failed: {exc}") from exc
    order = np.argsort(evals)
    evals, evecs = evals[order], evecs[:, order]
    centred = evecs - evecs.mean(axis=0, keepdims=True)
    # Of the three smallest eigenvectors, the constant is gone after
    # centring; the dominant 2-D part of what is left is the embedding.
    u, _s, _ = np.linalg.svd(centred, full_matrices=False)
    coords = u[:, :2]
    # Deterministic signs: the entry of largest magnitude is positive.
    pivot = np.argmax(np.abs(coords), axis=0)
    coords = coords * np.sign(coords[pivot, [0, 1]])
    return coords, evals
