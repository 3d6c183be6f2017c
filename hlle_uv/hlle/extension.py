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

from hlle_uv import _native as native
from hlle_uv import tolerances
from hlle_uv.errors import SolverError
from hlle_uv.execution import default_executor
from hlle_uv.linalg import SymmetricFactor


def affine_guess(vertices, normals, fixed, cell, adjacency):
    """A cheap first guess of the extension: each cell follows its sample's affine fit.

    Every fixed vertex gets the affine map, in its tangent plane, that best
    fits the UV differences to its neighbours; each vertex then takes the
    value of that map of its cell's fixed vertex.  On a developable surface
    this is exact to second order in the cell size, where the cell value
    alone is off by the cell size itself, so the extension's conjugate
    gradients need several times fewer iterations from it than from the
    cell values.

    Parameters
    ----------
    vertices : (n, 3) float
    normals : (n, 3) float
        Unit vertex normals.
    fixed : (s,) int
        The fixed vertices.
    cell : (n,) int
        For every vertex, the position in ``fixed`` of its fixed vertex.
    adjacency : (s, s) sparse
        Neighbouring fixed vertices (cells that touch).

    Returns
    -------
    callable
        ``guess(fixed_uv)`` with ``fixed_uv`` (s, 2), returning (n, 2).
    """
    fixed = np.asarray(fixed)
    cell = np.asarray(cell)
    at = vertices[fixed]
    normal = normals[fixed]
    # Any unit vector off the normal spans the tangent plane with it.
    helper = np.where(np.abs(normal[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    tangent = np.cross(normal, helper)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1), 1e-300)[:, None]
    frame = np.stack([tangent, np.cross(normal, tangent)], axis=1)  # (s, 2, 3)
    rows, cols = sp.coo_matrix(adjacency).nonzero()
    keep = rows != cols
    rows, cols = rows[keep], cols[keep]
    # Tangent coordinates of each neighbour, and of each vertex in its cell.
    offsets = np.einsum("kij,kj->ki", frame[rows], at[cols] - at[rows])
    local = np.einsum("nij,nj->ni", frame[cell], vertices - at[cell])
    s = len(fixed)
    gram = np.zeros((s, 2, 2))
    np.add.at(gram, rows, offsets[:, :, None] * offsets[:, None, :])
    # A sample with fewer than two independent neighbours gets no slope.
    size = np.trace(gram, axis1=1, axis2=2)
    determinant = np.linalg.det(gram)
    usable = determinant > 1e-6 * np.maximum(size, 1e-300) ** 2
    gram[~usable] = np.eye(2)
    inverse = np.linalg.inv(gram)

    def guess(fixed_uv):
        fixed_uv = np.asarray(fixed_uv, dtype=np.float64)
        moments = np.zeros((s, 2, 2))
        np.add.at(moments, rows, offsets[:, :, None] * (fixed_uv[cols] - fixed_uv[rows])[:, None, :])
        slope = np.einsum("sij,sjk->sik", inverse, moments)
        slope[~usable] = 0.0
        return fixed_uv[cell] + np.einsum("ni,nij->nj", local, slope[cell])

    return guess


def hessian_extender(h, fixed, *, guess=None, rtol=None):
    """Minimize ``tr(Uᵀ H U)`` over the free vertices, the fixed ones held.

    Up to ``tolerances.DIRECT_EXTENSION_LIMIT`` free vertices ``H_ff`` is
    factorized once and every call is a pair of triangular solves.  Above
    it, a factorization's fill grows faster than the mesh, while conjugate
    gradients with a Jacobi preconditioner converge in a few hundred
    iterations, because every free vertex is within a Voronoi cell of a
    fixed one.

    Parameters
    ----------
    h : (n, n) sparse symmetric PSD
        Full-resolution Hessian energy (:func:`hlle_uv.hlle.hessian.hessian_energy`).
    fixed : (s,) int
        Vertices whose UVs are known.
    guess : callable, optional
        ``guess(fixed_uv)`` returns (n, 2) values the iterative solve starts
        from (:func:`affine_guess`); without it, from zero.
    rtol : float, optional
        Relative residual the iterative solve stops at (default:
        ``tolerances.EXTENSION_CG_TOL``, read at each solve).

    Returns
    -------
    callable
        ``extend(fixed_uv, executor=None)`` with ``fixed_uv`` (s, 2),
        returning (n, 2); the iterative solve of the second coordinate is
        submitted to ``executor`` (default:
        :func:`hlle_uv.execution.default_executor`), while the calling
        thread solves the first (a serial executor keeps both here, e.g.
        while the second thread is busy elsewhere; the result is the same).
    """
    n = h.shape[0]
    free = np.ones(n, dtype=bool)
    free[fixed] = False
    h = sp.csr_matrix(h)
    solve = couple = None  # nothing to solve when every vertex is fixed
    if free.any() and free.sum() <= tolerances.DIRECT_EXTENSION_LIMIT:
        couple, solve = _direct_solver(h, free, fixed)
    elif free.any():
        couple, solve = _iterative_solver(h, free, fixed, guess, rtol)

    def extend(fixed_uv, executor=None):
        executor = default_executor() if executor is None else executor
        fixed_uv = np.asarray(fixed_uv, dtype=np.float64)
        uv = np.zeros((n, 2))
        uv[fixed] = fixed_uv
        if solve is not None:
            uv[free] = solve(-couple(fixed_uv), fixed_uv, executor)
        if not np.all(np.isfinite(uv)):
            raise SolverError("UV interpolation produced non-finite values")
        return uv

    return extend


def _direct_solver(h, free, fixed):
    """``couple`` and ``solve`` of :func:`hessian_extender` by one factorization of ``H_ff``.

    Parameters
    ----------
    h : (n, n) scipy.sparse.csr_matrix
    free : (n,) bool
        The vertices to solve for.
    fixed : (s,) int
        The others, in the order of ``fixed_uv``.

    Returns
    -------
    couple : callable
        ``couple(fixed_uv)``: ``H_fs`` times the fixed UVs, (f, 2).
    solve : callable
        ``solve(rhs, fixed_uv, executor)``: ``H_ff⁻¹ rhs``, (f, 2).
    """
    order = np.argsort(fixed)
    rows = h[free]
    coupling = rows[:, ~free]
    h_ff = rows[:, free]
    del rows  # a copy of nearly all of h: not kept while the solves run
    # H_ff is symmetric positive definite once the sample pins the
    # affine null space: a Cholesky factorization of its upper triangle
    # (hlle_uv.linalg), which uses the symmetry that an LU (SuperLU's,
    # even with a symmetric ordering) ignores.
    try:
        ldl = SymmetricFactor(sp.triu(h_ff, format="csc"))
    except ValueError as exc:
        raise SolverError(f"UV interpolation failed: {exc}") from exc

    def couple(fixed_uv):
        # ~free lists the fixed vertices in index order.
        return coupling @ fixed_uv[order]

    def solve(rhs, fixed_uv, executor):
        return ldl.solve(rhs)

    return couple, solve


def _iterative_solver(h, free, fixed, guess, rtol):
    """``couple`` and ``solve`` of :func:`hessian_extender` by conjugate gradients.

    The iterative solve works on H itself, with the fixed entries of every
    vector held at zero, instead of on slices of it: slicing out H_ff would
    copy nearly all of H, on the critical path (see
    :func:`_masked_conjugate_gradient`).  The products add the same terms
    in the same order as the slices', plus exact zeros.

    Parameters
    ----------
    h : (n, n) scipy.sparse.csr_matrix
    free : (n,) bool
    fixed : (s,) int
    guess, rtol
        As for :func:`hessian_extender`.

    Returns
    -------
    couple, solve : callable
        As :func:`_direct_solver`'s.
    """
    n = h.shape[0]
    inside = np.flatnonzero(free)
    diagonal = h.diagonal()[inside]
    if np.any(diagonal <= 0):
        raise SolverError("UV interpolation failed: a free vertex has no Hessian energy")
    # The loop's index types, converted once for every solve.
    matrix = (native.indices(h.indptr), h.indices.astype(np.int32, copy=False),
              native.reals(h.data))
    rows = native.indices(inside)

    def couple(fixed_uv):
        held = np.zeros((n, fixed_uv.shape[1]))
        held[fixed] = fixed_uv
        return (h @ held)[inside]

    def solve_one(b, x0):
        x, converged = _masked_conjugate_gradient(
            *matrix, rows, np.ascontiguousarray(b), np.ascontiguousarray(x0), diagonal,
            tolerances.EXTENSION_CG_TOL if rtol is None else rtol,
            tolerances.EXTENSION_CG_MAX_ITER, np.zeros(n))
        if not converged:
            raise SolverError("UV interpolation did not converge in "
                              f"{tolerances.EXTENSION_CG_MAX_ITER} iterations")
        return x

    def solve(rhs, fixed_uv, executor):
        start = guess(fixed_uv)[free] if guess is not None else np.zeros_like(rhs)
        if executor.is_serial:
            return np.column_stack([solve_one(rhs[:, k].copy(), start[:, k].copy())
                                    for k in range(rhs.shape[1])])
        # The coordinates are independent solves, each one compiled
        # call without the GIL: the second runs on the other thread.
        others = [executor.submit(solve_one, rhs[:, k].copy(), start[:, k].copy())
                  for k in range(1, rhs.shape[1])]
        first = solve_one(rhs[:, 0].copy(), start[:, 0].copy())
        return np.column_stack([first] + [other.result() for other in others])

    return couple, solve


_masked_conjugate_gradient_loop = native.declare(
    native.load("interpolate"), "masked_conjugate_gradient", native.INT,
    native.INDICES, native.INDICES32, native.REALS, native.INDICES, native.INT, native.REALS,
    native.REALS_OUT, native.REALS, native.REAL, native.INT, native.REALS_OUT, native.REALS_OUT)


def _masked_conjugate_gradient(indptr, indices, data, rows, b, x, diagonal, rtol,
                               max_iter, work):
    """Jacobi-preconditioned conjugate gradients on ``H[rows][:, rows]``.

    The product reads the rows of the whole CSR matrix ``H`` with the
    vector scattered into ``work`` (length n, zero at the other entries),
    each row summed in column order as scipy's product sums it, rather than
    a slice of ``H``, which would copy nearly all of it.  The iteration is
    scipy's ``cg`` (its residual test, ``rtol`` relative to ``|b|``; the
    residual after the last step is tested too), as one compiled loop that
    releases the interpreter lock, so the two coordinates' solves run on
    both cores at once.  A zero ``b`` is solved by zero.

    Parameters
    ----------
    indptr : (n + 1,) int
    indices : (nnz,) int
        Column indices; int32 are read in place, others converted.
    data : (nnz,) float
    rows : (r,) int
        The free rows.
    b : (r,) float
    x : (r,) float64, C-ordered
        The start, updated in place.
    diagonal : (r,) float
        ``H``'s diagonal at ``rows`` (positive).
    rtol : float
    max_iter : int
    work : (n,) float64, C-ordered
        Zero at the entries not in ``rows``; overwritten at ``rows``.

    Returns
    -------
    x : (r,) float64
    converged : bool
    """
    rows = native.indices(rows)
    converged = _masked_conjugate_gradient_loop(
        native.indices(indptr), np.ascontiguousarray(indices, dtype=np.int32),
        native.reals(data), rows, len(rows), native.reals(b), x, native.reals(diagonal), rtol,
        max_iter, work, np.empty((4, len(rows))))
    return x, bool(converged)
