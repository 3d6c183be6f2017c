"""Sparse solves shaped like the distortion energies' Hessian, for L-BFGS.

:class:`Preconditioner` is the initial inverse Hessian of every
refinement minimization (:func:`hlle_uv.optim.lbfgs.minimize`): an LDLᵀ
factorization, or on large meshes one multigrid W-cycle (:class:`_WCycle`),
of a stiffness-weighted cotangent Laplacian or of the projected Newton
stencils (:func:`stretch_stencils`, :func:`symmetric_stencils`).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from hlle_uv import tolerances
from hlle_uv._native import kernels
from hlle_uv.errors import SolverError
from hlle_uv.execution import default_executor
from hlle_uv.geometry import topology
from hlle_uv.linalg import SymmetricFactor


class Preconditioner:
    """Sparse SPD solves shaped like the distortion energies' Hessian.

    Two kinds of matrix share one sparsity pattern (the mesh's edges):

    - :meth:`reweight`: a cotangent Laplacian of the 3D mesh, each
      triangle's stencil scaled by its current stiffness (as SLIM's proxy
      matrices do); one matrix for both UV coordinates.  Near the isometric
      map the energies' Hessian looks like the Dirichlet energy's, which is
      this Laplacian.
    - :meth:`reweight_stencils`: the u-u and v-v blocks of the energy's
      projected Newton Hessian (per-triangle Hessians with their negative
      eigenvalues clipped), one matrix per coordinate.  They follow each
      triangle's anisotropy, which the Laplacian cannot.

    A small diagonal shift stands in for the translation the free
    boundary leaves undetermined.  The pattern never changes, so each
    LDLᵀ factorization (QDLDL, approximate minimum degree ordering) is
    analysed once and a reweighting only recomputes its numbers.

    From ``tolerances.MULTIGRID_MIN_VERTICES`` vertices (free ones, no
    pinned vertex) a factorization's fill outgrows the mesh, and a solve is
    one W-cycle of smoothed aggregation multigrid instead (a hierarchy from
    pyamg's steps, cycled by :class:`_WCycle`): a fixed symmetric positive
    definite operator, which is all L-BFGS asks of its initial Hessian.  The aggregates and prolongators come from the
    clamped cotangent Laplacian (:meth:`plan_multigrid`) and serve every
    later matrix (both coordinates, each refresh), so a reweighting costs
    two sparse triple products per level.
    """

    def __init__(self, vertices, faces, ref, pinned=None, *, executor=None):
        self.n = n = len(vertices)
        # Where the u and v systems' second factorization and solve run.
        self.executor = default_executor() if executor is None else executor
        self.faces = faces
        self._vertices = vertices
        # Obtuse and needle triangles give negative or huge weights; clamp
        # so the matrix stays an M-matrix and well conditioned.
        self.cot = np.clip(_cotangents(vertices, faces), 1e-2, 1e2)
        # Entry k of a face's off-diagonal triple joins corners k+1 and k+2
        # (the edge opposite corner k); the keys are upper-triangle (row <
        # column), then the diagonal.  The index arrays are kept as int32
        # where that holds them (a million vertices: 0.2 GB less).
        index = topology.index_dtype(3 * len(faces) + n)
        i = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
        j = np.concatenate([faces[:, 2], faces[:, 0], faces[:, 1]])
        lo, hi = np.minimum(i, j), np.maximum(i, j)
        del i, j
        # Column-major pairs (column = the larger index) sort straight into
        # the CSC order of the upper triangle: by column, then row.
        diagonal = np.arange(n, dtype=np.int64)
        unique, slot, _ = topology.unique_pairs(np.concatenate([hi, diagonal]),
                                                np.concatenate([lo, diagonal]), n)
        self._edge_lo, self._edge_hi = lo.astype(index), hi.astype(index)
        del lo, hi, diagonal
        cols, rows = unique[:, 0], unique[:, 1]
        del unique
        self._indices = rows.astype(index)
        self._indptr = np.searchsorted(cols, np.arange(n + 1)).astype(index)
        self.pinned = pinned
        if pinned is not None:
            # Entries touching a pinned vertex: zero off the diagonal, one on
            # it, so a solve leaves pinned vertices where they are.
            self._off_pinned = pinned[rows] | pinned[cols]
        del cols, rows
        self._edge_slot = slot[:3 * len(faces)].astype(index)
        self._diag_slot = slot[3 * len(faces):].astype(index)
        del slot
        # Factorized on first use: every minimization starts by reweighting
        # to its own energy, so a factorization here would be thrown away.
        self._solvers = [None, None]
        self._per_coordinate = False
        self._multigrid = pinned is None and n >= tolerances.MULTIGRID_MIN_VERTICES
        if self._multigrid:
            # The full symmetric matrix in canonical CSR, entry by entry from
            # the upper triangle's data, in one compiled pass (the arrays
            # scipy's conversions would give, without their sorts).
            source, indices, indptr = kernels.symmetric_pattern(self._indptr, self._indices, n)
            self._full_source = source.astype(index)
            self._full_indices = indices.astype(np.int32)
            self._full_indptr = indptr.astype(np.int32)
            self._prolongators = self._restrictions = None

    def exact_laplacian(self):
        """The unclamped cotangent Laplacian, (n, n) CSR: Dirichlet energy = ½ uᵀLu."""
        # Unclamped, the Laplacian is exactly the Dirichlet energy's Hessian
        # (still positive semi-definite), which the conformal polish needs.
        w = 0.5 * _cotangents(self._vertices, self.faces).T.ravel()  # edge-major, as the keys
        lo, hi = self._edge_lo, self._edge_hi
        return sp.coo_matrix((np.concatenate([-w, -w, w, w]),
                              (np.concatenate([lo, hi, lo, hi]), np.concatenate([hi, lo, lo, hi]))),
                             shape=(self.n, self.n)).tocsr()

    def reweight(self, stiffness):
        """Refactorize the Laplacian with per-triangle stiffness factors, (m,)."""
        w = (0.5 * self.cot * stiffness[:, None]).T.ravel()  # edge-major, as the keys
        degree = np.bincount(self._edge_lo, weights=w, minlength=self.n)
        degree += np.bincount(self._edge_hi, weights=w, minlength=self.n)
        self._factorize(0, -w, degree)
        self._per_coordinate = False

    def reweight_stencils(self, stencils):
        """Refactorize with per-triangle 3×3 blocks, one set per coordinate.

        Parameters
        ----------
        stencils : (2, 6, m) float
            Symmetric positive semi-definite blocks for u and for v, rows and
            columns in the order of the face's corners, as their entries
            (1, 2), (2, 0), (0, 1), (0, 0), (1, 1), (2, 2) (see
            :func:`stretch_stencils`).
        """
        corners = self.faces.T.ravel()

        def factorize(k):
            # Rows 0-2 in C order are the edge-major keys' order.
            diag = np.bincount(corners, weights=stencils[k, 3:].ravel(), minlength=self.n)
            self._factorize(k, stencils[k, :3].ravel(), diag)

        if self._multigrid and self._prolongators is None:
            # The first matrix plans the hierarchy both share.
            factorize(0)
            factorize(1)
        else:
            # The two factorizations are independent, and QDLDL, scipy's
            # sparse products and the compiled cycle release the interpreter
            # lock: the v one is built on the second thread (each is deterministic).
            other = self.executor.submit(factorize, 1)
            factorize(0)
            other.result()
        self._per_coordinate = True

    def _upper_data(self, off, diag):
        """Values of the upper triangle (the pattern's order) from edge and diagonal terms."""
        data = np.bincount(self._edge_slot, weights=off, minlength=len(self._indices))
        data[self._diag_slot] += diag + 1e-6 * max(float(diag.mean()), 1e-300)
        if self.pinned is not None:
            data[self._off_pinned] = 0.0
            data[self._diag_slot[self.pinned]] = 1.0
        return data

    def plan_multigrid(self):
        """Multigrid aggregates from the mesh alone, before any reweighting.

        The prolongators of every later cycle come from the clamped
        cotangent Laplacian (the energies' Hessian near an isometry), so
        the costly part of the multigrid setup can run before the start
        layout exists.  Does nothing below ``MULTIGRID_MIN_VERTICES``.
        """
        if not self._multigrid or self._prolongators is not None:
            return
        w = 0.5 * self.cot.T.ravel()  # edge-major, as the keys
        degree = np.bincount(self._edge_lo, weights=w, minlength=self.n)
        degree += np.bincount(self._edge_hi, weights=w, minlength=self.n)
        self._plan(self._full_matrix(self._upper_data(-w, degree)))

    def _plan(self, matrix):
        self._prolongators = self._aggregate(matrix)
        # Transposed once for both coordinates and every refresh, not at
        # each use.
        self._restrictions = [p.T.tocsr() for p in self._prolongators]

    def _full_matrix(self, upper_data):
        return sp.csr_array((upper_data[self._full_source], self._full_indices,
                             self._full_indptr), shape=(self.n, self.n))

    def _aggregate(self, matrix):
        """Smoothed-aggregation prolongators (CSR, finest first) for ``matrix``.

        The hierarchy of pyamg's ``smoothed_aggregation_solver`` (symmetric
        strength, standard aggregation, candidates improved by four
        symmetric block Gauss-Seidel sweeps, Jacobi-smoothed prolongators,
        'local' weighting: the default estimates a spectral radius from an
        unseeded random vector, and runs would differ), built from pyamg's
        own steps, bit for bit the same, because only the prolongators are
        kept and one step is slow there: on a coarse (BSR) level, the
        smoother's ``abs`` deduplicates the entries in a Python loop (scipy's
        BSR ``sum_duplicates``), most of the whole setup's time.  Each
        level's matrix is put in canonical order just before the smoother,
        where that loop would have sorted it, so it has nothing left to do.
        """
        from pyamg.aggregation.aggregate import standard_aggregation
        from pyamg.aggregation.smooth import jacobi_prolongation_smoother
        from pyamg.aggregation.tentative import fit_candidates
        from pyamg.relaxation.utils import relaxation_as_linear_operator
        from pyamg.strength import symmetric_strength_of_connection

        level = sp.csr_array(matrix, dtype=np.float64)
        candidates = np.ones((level.shape[0], 1))
        prolongators = []
        try:
            while (level.shape[0] > tolerances.MULTIGRID_MAX_COARSE
                   and len(prolongators) < tolerances.MULTIGRID_MAX_LEVELS - 1):
                strength = symmetric_strength_of_connection(level)
                aggregates, _ = standard_aggregation(strength)
                if not prolongators:
                    candidates = relaxation_as_linear_operator(
                        ("block_gauss_seidel", {"sweep": "symmetric", "iterations": 4}), level,
                        np.zeros((level.shape[0], 1))) @ candidates
                tentative, candidates = fit_candidates(aggregates, candidates)
                _mark_canonical(level)
                p = jacobi_prolongation_smoother(level, tentative, strength, candidates,
                                                 omega=4.0 / 3.0, weighting="local")
                prolongators.append(sp.csr_array(p))
                level = p.T @ level @ p
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise SolverError(f"refinement preconditioner setup failed: {exc}") from exc
        return prolongators

    def _factorize(self, k, off, diag):
        data = self._upper_data(off, diag)
        if self._multigrid:
            self._solvers[k] = self._multigrid_cycle(data)
            return
        upper = sp.csc_matrix((data, self._indices, self._indptr), shape=(self.n, self.n))
        try:
            if self._solvers[k] is None:
                self._solvers[k] = SymmetricFactor(upper, concurrent=True)
            else:
                self._solvers[k].update(upper)
        except ValueError as exc:
            raise SolverError(f"refinement preconditioner factorization failed: {exc}") from exc

    def _multigrid_cycle(self, upper_data):
        """One smoothed-aggregation W-cycle for the matrix with this upper triangle.

        Galerkin coarse levels through the planned prolongators (see
        :meth:`plan_multigrid`; planned here on the first matrix if not yet).
        """
        matrix = self._full_matrix(upper_data)
        if self._prolongators is None:
            self._plan(matrix)
        try:
            matrices = [matrix]
            for prolongator, restriction in zip(self._prolongators, self._restrictions):
                matrices.append(sp.csr_array(restriction @ matrices[-1] @ prolongator))
            return _WCycle(matrices, self._prolongators, self._restrictions)
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise SolverError(f"refinement preconditioner setup failed: {exc}") from exc

    def solve(self, g):
        if self._solvers[0] is None:
            self.reweight(np.ones(len(self.faces)))
        out = np.empty_like(g, dtype=np.float64)

        def solve(k):
            solver = self._solvers[k if self._per_coordinate else 0]
            out[:, k] = solver.solve(np.ascontiguousarray(g[:, k]))

        if g.shape[1] == 2 and self.n >= tolerances.PARALLEL_SOLVE_MIN:
            other = self.executor.submit(solve, 1)
            solve(0)
            other.result()
        else:
            for k in range(g.shape[1]):
                solve(k)
        return out


def _mark_canonical(matrix):
    """Sort a CSR or BSR matrix's indices in place, and flag it canonical if no
    row repeats an index (what its ``sum_duplicates`` would find)."""
    matrix.sort_indices()
    indices, indptr = matrix.indices, matrix.indptr
    if len(indices) < 2:
        matrix.has_canonical_format = True
        return
    same_row = np.ones(len(indices) - 1, dtype=bool)
    starts = indptr[1:-1]
    same_row[starts[(starts > 0) & (starts < len(indices))] - 1] = False
    matrix.has_canonical_format = not np.any((indices[1:] == indices[:-1]) & same_row)


def _cotangents(vertices, faces):
    """Cotangent of every face's angle at each corner, (m, 3).

    One compiled pass (:func:`hlle_uv._native.kernels.cotangents`): numpy passes
    would hold the interpreter lock, and run several times slower beside
    the second core's Hessian.
    """
    cot = np.empty((len(faces), 3))
    kernels.cotangents(vertices, faces, cot)
    return cot


class _WCycle:
    """One W-cycle of a multigrid hierarchy, with the ``solve(b)`` of a factorization.

    The cycle of pyamg's ``MultilevelSolver`` with one symmetric Gauss-Seidel
    sweep before and after each coarse correction and a pseudo-inverse on
    the coarsest level, as its preconditioner (``aspreconditioner``) runs
    it from a zero start, but without the two residual norms on the finest
    level that only its stopping test reads (two matrix products of four
    per level), and as one compiled call that releases the interpreter lock
    (:class:`hlle_uv._native.kernels.WCycle`), so that the two coordinates' solves
    run on both cores.

    Parameters
    ----------
    matrices : list of (n_l, n_l) CSR
        The levels' matrices, finest first.
    prolongators, restrictions : lists of CSR
        From each level to the next coarser one and back, one fewer.
    """

    def __init__(self, matrices, prolongators, restrictions):
        # int32 indices, as the loops take them: the finest level is built
        # so, and scipy's products and transposes keep them.
        csr = lambda a: (np.ascontiguousarray(a.indptr, dtype=np.int32),
                         np.ascontiguousarray(a.indices, dtype=np.int32),
                         np.ascontiguousarray(a.data, dtype=np.float64))
        self._levels = [csr(a) for a in matrices[:-1]]
        self._up = [csr(p) for p in prolongators]
        self._down = [csr(r) for r in restrictions]
        coarsest = matrices[-1]
        self._coarse = (scipy.linalg.pinv(coarsest.toarray()) if coarsest.nnz
                        else np.zeros(coarsest.shape))
        self._cycle = kernels.WCycle(self._levels, self._down, self._up, self._coarse)

    def solve(self, b):
        b = np.ascontiguousarray(b, dtype=np.float64)
        if not self._levels:
            return self._coarse @ b
        return self._cycle.solve(b)


def symmetric_stencils(uv, ref):
    """Projected Newton stencils of the symmetric Dirichlet energy, see :func:`stretch_stencils`."""
    out = np.empty((2, 6, len(ref.faces)))
    kernels.symmetric_stencils(uv, ref.corners, ref.inverse_edges, ref.weights, out)
    return out


def stretch_stencils(uv, ref):
    """Projected Newton stencils of the stretch energy, see :meth:`Preconditioner.reweight_stencils`.

    ``stretch_energy`` is ``s·q`` with ``s`` the UV area and ``q`` the mean
    of ``‖J‖²/2det²``; at the current scale it has the same minimizers as
    the sum of per-triangle terms ``q + μ s`` with ``μ = q/s``.  Each term is
    a function of ``a = ‖J‖²`` and ``d = det J``; its Hessian in ``J`` has
    its negative eigenvalues clipped, and the u-u and v-v parts are mapped
    to the triangle's corners: a symmetric 3×3 block per triangle and
    coordinate, of which a stencil keeps the six distinct entries.

    Returns
    -------
    (2, 6, m) float64
        Per coordinate (u, v) and triangle: the block's entries (1, 2),
        (2, 0) and (0, 1), each joining the two corners other than the
        row's index, then its diagonal (0, 0), (1, 1), (2, 2).
    """
    out = np.empty((2, 6, len(ref.faces)))
    kernels.stretch_stencils(uv, ref.corners, ref.inverse_edges, ref.weights, out)
    return out
