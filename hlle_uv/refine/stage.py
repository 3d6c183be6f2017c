"""Turn the HLLE layout into an injective, low-stretch map, boundary free.

A plain HLLE embedding folds over where the surface is strongly curved.
Refinement keeps the HLLE layout as the starting point and has two steps:

1. **untangle**: minimize the foldover-free energy of Garanzha et al.
   (2021, "Foldover-free maps in 50 lines of code"), which stays finite on
   inverted triangles and whose regularization ``ε`` shrinks until every
   triangle has a positive Jacobian determinant;
2. **isometric**: from that flip-free map, minimize the area-normalized
   geometric stretch of Sander et al. (2001) itself, the ``stretch_l2``
   metric squared, with a line search that never lets a triangle reach a
   zero determinant.

Both are minimized by L-BFGS whose initial inverse Hessian is a sparse
solve: a stiffness-weighted Laplacian for untangling, the u-u and v-v
blocks of the projected Newton Hessian for stretch.  The boundary is free throughout: no vertex is
pinned, no cut is made, and the map stays one chart with all its holes.

Untangling works locally first, from a Tutte fill of each region when that
lowers its energy.  Boundary crossings (a locally injective map that
overlaps itself) are kept out by straightening boundary kinks after
untangling, by sealing and untangling a hole twisted into a figure eight,
and by a guard on the stretch stage's steps.  A map that ends within 1e-4 of an isometry gets a
conformal polish, exact on a developable surface.  See docs/algorithm.md §5.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import logging
from concurrent import futures
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.linalg
import scipy.sparse.linalg  # noqa: F401  (sp.linalg)
import qdldl

from hlle_uv import tolerances
from hlle_uv._native import kernels
from hlle_uv import _native as native
from hlle_uv.geometry import topology
from hlle_uv.execution import second_core
from hlle_uv.errors import SolverError
from hlle_uv.geometry.crossings import boundary_crossings, boundary_self_intersections

log = logging.getLogger("hlle_uv")

REFINE_MODES = ("isometric", "untangle", "none")
#: Internal mode for the coarse level of the pipeline: untangle, then
#: minimize the symmetric Dirichlet energy (see hlle_uv.pipeline).
COARSE_MODE = "symmetric"


@dataclass(frozen=True)
class Reference:
    """The 3D triangles in their own planes: the shapes the map aims for.

    Attributes
    ----------
    faces : (m, 3) int64
    inverse_edges : (4, m) float64
        Entries ``b00, b01, b10, b11`` of ``B = E⁻¹``, where the columns of
        ``E`` are the triangle's edges ``b - a`` and ``c - a`` in an
        orthonormal frame of its plane; the Jacobian of a UV triangle with
        edge matrix ``U`` (columns ``b - a``, ``c - a``) is ``J = U B``.
    area : (m,) float64
        3D areas, the weights of every energy.

    Every energy, gradient and step bound reads these in one compiled loop
    over the triangles (:mod:`hlle_uv._native.kernels`), so no sparse (m, n) edge
    gather matrix is built (at a million vertices one would take 96 MB).
    """

    faces: np.ndarray
    inverse_edges: np.ndarray
    area: np.ndarray

    @property
    def total_area(self) -> float:
        return float(self.area.sum())

    @functools.cached_property
    def corners(self):
        """(m, 3) int64, C-ordered: ``faces`` as the kernels take them."""
        return native.indices(self.faces)

    @functools.cached_property
    def weights(self):
        """(m,) float64: ``area / total_area``, the energies' triangle weights."""
        return np.ascontiguousarray(self.area / self.total_area, dtype=np.float64)


def reference_shapes(vertices, faces):
    """Per-triangle reference frames, see :class:`Reference`."""
    # C-ordered int64: the layout hlle_uv._native.kernels is compiled for.
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    # One compiled pass: numpy passes would hold the interpreter lock, and
    # run several times slower beside the second core's Hessian.
    m, n = len(faces), len(vertices)
    inverse, area = np.empty((4, m)), np.empty(m)
    kernels.reference_frames(vertices, native.vertex_indices(faces, n),
                             inverse, area)
    return Reference(faces=faces, inverse_edges=inverse, area=area)


def _chi(det, eps):
    """Garanzha's regularized determinant, positive for any ``det``."""
    root = np.sqrt(eps * eps + det * det)
    # Cancellation-free form for negative determinants.
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(det >= 0, 0.5 * (det + root), 0.5 * eps * eps / (root - det))
    return out, root


def _determinants(uv, ref):
    """``det J`` of every triangle, (m,): one compiled pass, without the
    Jacobians' four (m,) arrays."""
    out = np.empty(len(ref.faces))
    kernels.determinants(uv, ref.corners, ref.inverse_edges, out)
    return out


def untangle_energy(uv, ref, eps, *, theta=tolerances.UNTANGLE_AREA_WEIGHT):
    """Foldover-free energy and gradient (Garanzha et al. 2021).

    ``f = [(1-θ)‖J‖² + θ(det J² + 1)] / χ(det J, ε)``, area weighted and
    divided by the total area, finite for inverted triangles.

    Parameters
    ----------
    uv : (n, 2) float
    ref : Reference
    eps : float
    theta : float
        Weight of the area term, which fixes the scale of a free boundary.

    Returns
    -------
    energy : float
    gradient : (n, 2) float64
    """
    uv = native.reals(uv)
    gradient = np.empty_like(uv)
    energy = kernels.untangle_energy(uv, ref.corners, ref.inverse_edges, ref.weights,
                                     float(eps), float(theta), gradient)
    return float(energy), gradient


def stretch_energy(uv, ref):
    """Squared area-normalized Sander L2 stretch, and its gradient.

    ``F = (Σ A det J / Σ A) · Σ A (1/σ1² + 1/σ2²) / (2 Σ A)``, which equals
    ``stretch_l2²`` of the map for a flip-free layout and is invariant under
    uniform scaling of the UVs.  ``1/σ1² + 1/σ2² = ‖J‖² / det J²``.
    ``F ≥ 1``, with equality only for an isometry up to scale:
    ``(1/σ1² + 1/σ2²)/2 ≥ 1/det`` and, by Cauchy-Schwarz with weights that
    sum to one, ``(Σ w det)(Σ w/det) ≥ 1``.

    Returns ``inf`` (and no gradient) if any weighted triangle is inverted
    or degenerate.  One compiled loop over the triangles for the sums, one
    for the gradient (:mod:`hlle_uv._native.kernels`).

    Returns
    -------
    energy : float
    gradient : (n, 2) float64 or None
    """
    uv = native.reals(uv)
    q, s = kernels.stretch_sums(uv, ref.corners, ref.inverse_edges, ref.weights, True)
    if q == np.inf:
        return np.inf, None
    gradient = np.empty_like(uv)
    kernels.stretch_gradient(uv, ref.corners, ref.inverse_edges, ref.weights, q, s, gradient)
    return s * q, gradient


def symmetric_dirichlet_energy(uv, ref):
    """Area-weighted mean of ``‖J‖² + ‖J⁻¹‖²`` (4 at an isometry), and its gradient."""
    uv = native.reals(uv)
    gradient = np.empty_like(uv)
    energy = kernels.symmetric_dirichlet_energy(uv, ref.corners, ref.inverse_edges, ref.weights,
                                                gradient)
    if energy == np.inf:
        return np.inf, None
    return float(energy), gradient


def max_safe_step(uv, direction, ref):
    """Largest step along ``direction`` before any triangle's area vanishes.

    The signed UV area of a triangle is quadratic in the step ``t``; the
    smallest positive root over the triangles (with positive 3D area) is
    returned, or ``inf`` (one compiled loop, :func:`hlle_uv._native.kernels.safe_step`).
    """
    return kernels.safe_step(uv, direction, ref.corners, ref.weights)


class _Preconditioner:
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

    def __init__(self, vertices, faces, ref, pinned=None):
        self.n = n = len(vertices)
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
            :func:`_stretch_stencils`).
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
            # lock: the v one is built on a second core (each is deterministic).
            other = second_core().submit(factorize, 1)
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
                self._solvers[k] = qdldl.Solver(upper, upper=True)
            else:
                self._solvers[k].update(upper, upper=True)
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
            other = second_core().submit(solve, 1)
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
        csr = lambda a: (np.ascontiguousarray(a.indptr, dtype=np.int32),  # noqa: E731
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


def _symmetric_stencils(uv, ref):
    """Projected Newton stencils of :func:`symmetric_dirichlet_energy`, see :func:`_stretch_stencils`."""
    out = np.empty((2, 6, len(ref.faces)))
    kernels.symmetric_stencils(uv, ref.corners, ref.inverse_edges, ref.weights, out)
    return out


def _stretch_stencils(uv, ref):
    """Projected Newton stencils of the stretch energy, see :meth:`_Preconditioner.reweight_stencils`.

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
    """Every :func:`_lbfgs` of this thread within the block shares ``updates`` vertex updates.

    Yields the :class:`WorkBudget`; ``None`` (no budget) is allowed.
    """
    budget = None if updates is None else WorkBudget(updates)
    token = _BUDGET.set(budget)
    try:
        yield budget
    finally:
        _BUDGET.reset(token)


def _lbfgs(fun, x, precondition, *, max_iter, safe_step=None, memory=8,
           window=tolerances.REFINE_WINDOW, tol=tolerances.REFINE_WINDOW_DECREASE,
           done=None, reweight=None, refresh=tolerances.REFINE_REFRESH, guard=None,
           tick=None, lower_bound=None, bound_gap=0.0, near_tol=None, speculate=False):
    """Preconditioned L-BFGS with backtracking; returns (x, f, iterations).

    ``safe_step(x, d)`` bounds the step so the iterate stays feasible (no
    triangle inverts).  Stops when the energy fell by less than the
    fraction ``tol`` over the last ``window`` iterations, when ``done(x)``
    (checked every few iterations) says so, or after ``max_iter``.
    ``guard(x_new)`` may veto a step that passed the sufficient-decrease
    test (the boundary-crossing check) by returning the vertices at fault
    instead of None: they are held still for this step, up to
    ``GUARD_HOLDS`` times, and then (or if none are named) the step is
    halved like a rejected one.  ``reweight(x)`` refactorizes the preconditioner for
    the iterate ``x`` every ``refresh`` iterations (or every ``refresh(f0)``,
    given the start's energy ``f0``).  ``tick(iteration, f)``
    is called after every step (progress reports).  ``lower_bound`` is a
    value the energy cannot go below: once the energy is within the
    fraction ``bound_gap`` of it, the loop stops, before the first
    iteration if need be.  Within ``NEAR_ISOMETRY_EXCESS`` of the bound
    the loop also stops when its last ``NEAR_ISOMETRY_WINDOW`` iterations
    removed less than the fraction ``near_tol`` of what is left (default:
    ``tol`` at the same rate per iteration).  With ``speculate`` (``fun`` must then be safe
    to call from another thread) the first trial of each line search is
    evaluated on the second core while ``safe_step`` bounds the step (unless
    the bound shortened the previous line search's first step), and used
    whenever the bound does not shorten it, and the start's energy
    is evaluated there while the first reweighting runs: the same numbers,
    sooner.
    """
    speculate = (speculate and safe_step is not None
                 and len(x) >= tolerances.SPECULATIVE_TRIAL_MIN_VERTICES)
    trail = []
    x = np.ascontiguousarray(x, dtype=np.float64)
    reweighted = speculate and reweight is not None
    if reweighted:
        # The first iteration's reweighting needs only x: it runs while the
        # second core evaluates the start.
        start = second_core().submit(fun, x)
        try:
            reweight(x)
        finally:
            futures.wait([start])  # not left running if the reweighting fails
        f, g = start.result()
    else:
        f, g = fun(x)
    if not np.isfinite(f):
        raise SolverError("refinement started from an infeasible map")

    def near_bound(value):
        return lower_bound is not None and value - lower_bound <= bound_gap * abs(value)

    if near_bound(f):
        return x, f, 0
    if callable(refresh):
        refresh = refresh(f)

    # Whether the flip-free cap shortened the last line search's first step.
    # Then it most likely does again (Igea: 20 of 26 line searches), and a
    # trial on the second core would only compete with the main thread's
    # evaluation of the shortened step.
    capped = [False]

    def line_search(x, f, g, d, slope, step):
        """Backtracking from ``step`` (None: 1% of the layout's extent)."""
        if step is None:
            step = min(1.0, 1.0 / max(np.abs(d).max(), 1e-300) * 1e-2 * _extent(x))
        trial, first = None, step
        if speculate and not capped[0]:
            # The step bound and the first trial are independent and each
            # costs a pass over every triangle: both at once.
            def first_trial(t=step):
                x_t = x + t * d
                return (x_t,) + tuple(fun(x_t))

            trial, trial_step = second_core().submit(first_trial), step
        if safe_step is not None:
            step = min(step, 0.8 * safe_step(x, d))
        capped[0] = step < first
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
                if len(offending) and holds < tolerances.GUARD_HOLDS:
                    # Two stretches of boundary pressed together: shrinking
                    # the step only moves the contact closer, so the
                    # vertices of the offending edges sit this step out
                    # (unless what is left of the step is not downhill).
                    held = d.copy()
                    held[offending] = 0.0
                    if not _dot(g, held) < 0:
                        # What the preconditioned step does elsewhere may be
                        # uphill on its own: steepest descent is not.
                        held = -g * (np.abs(d).max() / max(np.abs(g).max(), 1e-300))
                        held[offending] = 0.0
                    held_slope = _dot(g, held)
                    if held_slope < 0:
                        holds += 1
                        d, slope = held, held_slope
                        # The shortened direction has a flip-free bound of its own.
                        if safe_step is not None:
                            step = min(step, 0.8 * safe_step(x, d))
                        continue
            if np.isfinite(f_new) and f_new > f:
                # Backtrack to the minimizer of the quadratic through f, the
                # slope and f_new (kept within a tenth and a half of the
                # step): fewer trials than halving where the barrier bends
                # the energy up sharply.
                fit = -slope * step * step / (2.0 * (f_new - f - slope * step))
                step = min(max(fit, 0.1 * step), 0.5 * step)
            else:
                step *= 0.5
        return False, None, None, None

    # One preconditioner solve per iteration: h = P⁻¹g is kept for the
    # current iterate and P⁻¹y = h_new - h for every stored pair, so the
    # two-loop recursion gets P⁻¹q by linearity instead of a second solve.
    # After a refresh the stored P⁻¹y belong to the previous matrix; that
    # only changes the initial Hessian guess, and a direction that is not
    # downhill falls back to -P⁻¹g.
    history = _History(memory, x.size)
    h = None
    it = 0
    budget = _BUDGET.get()
    for it in range(1, max_iter + 1):
        if budget is not None:
            if budget.exhausted:
                it -= 1
                break
            budget.spend(len(x))
        if reweight is not None and it % refresh == 1 and not (it == 1 and reweighted):
            reweight(x)
            h = None
        if h is None:
            h = precondition.solve(g)
        d = history.direction(g, h)
        slope = _dot(g, d)
        if not slope < 0:  # not a descent direction: restart from the preconditioner
            history.clear()
            d = -h
            slope = _dot(g, d)
        accepted, x_new, f_new, g_new = line_search(x, f, g, d, slope, 1.0 if len(history) else None)
        if not accepted and len(history):
            # The quasi-Newton direction found no acceptable step (most often
            # the crossing guard vetoing it): once more along -P⁻¹g.
            history.clear()
            d = -h
            accepted, x_new, f_new, g_new = line_search(x, f, g, d, _dot(g, d), None)
        if not accepted:
            log.debug("refinement line search failed at iteration %d", it)
            break
        h_new = precondition.solve(g_new)
        s_vec, y_vec = x_new - x, g_new - g
        sy = _dot(s_vec, y_vec)
        if sy > 1e-12 * _dot(s_vec, s_vec) ** 0.5 * _dot(y_vec, y_vec) ** 0.5:
            history.push(s_vec, y_vec, h_new - h, sy)
        h = h_new
        x, f, g = x_new, f_new, g_new
        trail.append(f)
        if tick is not None:
            tick(it, f)
        # With a known lower bound the stall test measures progress against
        # what is left to gain, f - bound, so it means the same near an
        # isometry (f - 1 small) as far from one.
        scale = abs(f) if lower_bound is None else f - lower_bound
        if len(trail) > window and trail[-window - 1] - f <= tol * scale:
            break
        # Near the bound, the same rate over a short window: a stage that
        # has converged there (a near-isometric start: the 300k wave sheet
        # removes 60% of its excess in 6 iterations and 2% in the next 10)
        # stops without waiting out a window of nothing.  Farther from it,
        # plateaus of a few iterations are common (camelhead) and only the
        # whole window decides.
        short = tolerances.NEAR_ISOMETRY_WINDOW
        rate = tol * short / window if near_tol is None else near_tol
        if (lower_bound is not None and scale <= tolerances.NEAR_ISOMETRY_EXCESS
                and len(trail) > short and trail[-short - 1] - f <= rate * scale):
            break
        if near_bound(f):
            break
        if done is not None and it % 5 == 0 and done(x):
            break
    return x, f, it


class _History:
    """The last ``memory`` L-BFGS pairs and the products the direction needs.

    Every pair ``(s, y, z = P⁻¹y)`` is a row of a preallocated matrix, and
    the inner products ``sᵢ·yⱼ`` and ``yᵢ·zⱼ`` are kept as pairs arrive, so
    the two-loop recursion runs on scalars: a direction is two
    matrix-vector products for ``sᵢ·g`` and ``yᵢ·P⁻¹g`` and one combination
    of the rows, instead of two dozen passes over (n, 2) arrays, one per
    pair.  The recursion is the textbook one; its sums are rounded in
    another order.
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


def _dot(a, b):
    """Inner product of two C-ordered (n, 2) arrays.

    einsum rather than BLAS: a threaded BLAS dot waits for a second core,
    which on a busy machine costs far more than the product itself.
    """
    return float(np.einsum("i,i->", a.ravel(), b.ravel()))


def _extent(x):
    return float(np.max(x.max(axis=0) - x.min(axis=0)))


@dataclass(frozen=True)
class RefineReport:
    """What refinement did, for the metrics.

    Attributes
    ----------
    mode : str
    untangle_rounds : int
        ε-rounds of the foldover-free stage (0 when the start was flip-free).
    iterations : int
        L-BFGS iterations over both stages.
    flip_free : bool
        Whether the final map has no inverted or degenerate triangle.
    conformal_polish : bool
        Whether the nearly isometric map was replaced by its conformal
        polish (see :func:`_conformal_polish`).
    """

    mode: str
    untangle_rounds: int
    iterations: int
    flip_free: bool
    conformal_polish: bool = False


@dataclass(frozen=True)
class Prepared:
    """What refinement needs of the mesh alone, so it can be built ahead.

    Attributes
    ----------
    ref : Reference
    precondition : _Preconditioner
        Analysed (multigrid aggregates planned), not yet factorized.
    loops : list of (k,) int64
        Boundary loops.
    """

    ref: Reference
    precondition: "_Preconditioner"
    loops: list


def prepare(vertices, faces, *, loops=None):
    """The reference shapes, preconditioner pattern and boundary loops of a mesh.

    They depend on the mesh only, not on the start layout, so the pipeline
    builds them while its second core is busy with the extension's energy.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    loops : list of (k,) int64, optional
        ``topology.boundary_loops(faces)``, if the caller has them already.

    Returns
    -------
    Prepared
    """
    ref = reference_shapes(vertices, faces)
    if loops is None:
        loops = topology.boundary_loops(faces)
    precondition = _Preconditioner(vertices, faces, ref)
    precondition.plan_multigrid()
    return Prepared(ref, precondition, loops)


def refine(vertices, faces, uv, *, mode="isometric", max_iter=tolerances.REFINE_MAX_ITER,
           progress=None, prepared=None, injective=False):
    """Refine a layout into a flip-free (and, by default, low-stretch) map.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
        Consistently oriented.
    uv : (n, 2) float
        Start layout, counter-clockwise where the faces are and at about
        the surface's scale (the metric-correct HLLE layout).
    mode : {"none", "untangle", "isometric"}
    max_iter : int
        L-BFGS iteration cap per stage.
    progress : callable, optional
        ``progress(text)`` is called every few iterations with a short
        description of where refinement is (for a progress line).
    prepared : Prepared, optional
        :func:`prepare` of this mesh, unused by any other refinement (the
        preconditioner keeps its factorizations); built here if not given.
    injective : bool
        The start is injective by construction (:func:`tutte_embedding`):
        any positive determinant counts as flip-free, so the stretch stage
        starts from it directly.  A Tutte map's deep triangles can be
        smaller than ``FLIP_FREE_MIN_DET``, and untangling them would run
        without the crossing guard.

    Returns
    -------
    uv : (n, 2) float64
    report : RefineReport
    """
    if mode not in REFINE_MODES + (COARSE_MODE,):
        raise ValueError(f"unknown refine mode {mode!r}")
    if mode == "none":
        return uv, RefineReport(mode, 0, 0, _flip_free(uv, faces, None))
    if prepared is None:
        prepared = prepare(vertices, faces)
    ref, precondition, loops = prepared.ref, prepared.precondition, prepared.loops
    # The energies compare UV triangles with 3D ones: match total areas.
    uv_area = float(np.dot(ref.area, np.abs(_determinants(uv, ref))))
    x = (uv - uv.mean(axis=0)) * np.sqrt(ref.total_area / max(uv_area, 1e-300))
    iterations = 0
    rounds = 0

    start = x
    start_flip_free = _flip_free(x, faces, ref) or (injective and _min_det(x, ref) > 0)
    if not start_flip_free:
        # No crossing guard here: unfolding a fold moves boundary across
        # boundary on the way, so the guard would freeze it.  The local
        # result is kept only when it is flip-free and, after kink removal,
        # without boundary crossings: held vertices cannot move out of the
        # way of other crossings, which a global untangle usually resolves.
        local, rounds, its = _untangle_locally(vertices, faces, x, ref, max_iter=max_iter)
        iterations += its
        if _flip_free(local, faces, ref):
            local, its = _remove_kinks(vertices, faces, local, ref, loops, max_iter=max_iter)
            iterations += its
        if _flip_free(local, faces, ref) and boundary_self_intersections(local, loops) == 0:
            if mode == "isometric":
                local, its = _relax_moved(vertices, faces, x, local, loops)
                iterations += its
            x = local
        else:
            x, more_rounds, its = _untangle(x, ref, precondition, max_iter=max_iter,
                                            progress=progress)
            rounds += more_rounds
            iterations += its
            if _flip_free(x, faces, ref):
                x, its = _remove_kinks(vertices, faces, x, ref, loops, max_iter=max_iter)
                iterations += its
    elif boundary_self_intersections(x, loops):
        # A flip-free start can still overlap itself: a prolonged warm start
        # whose coarse map was simple.
        straight, its = _remove_kinks(vertices, faces, x, ref, loops, max_iter=max_iter)
        iterations += its
        if mode == "isometric" and straight is not x:
            straight, its = _relax_moved(vertices, faces, x, straight, loops)
            iterations += its
        x = straight
    # (an unchanged start needs no second test)
    flip_free = start_flip_free if x is start else _flip_free(x, faces, ref)
    if flip_free and mode != COARSE_MODE:
        x, its = _restore_inverted_holes(vertices, faces, x, ref, loops, max_iter=max_iter)
        iterations += its
    polished = False
    if mode == "symmetric" and flip_free:
        # An injective start must stay crossing-free; the coarse level's
        # warm start only needs to be flip-free (its map is a start).
        x, _, its = _lbfgs(lambda z: symmetric_dirichlet_energy(z, ref), x, precondition,
                           max_iter=max_iter, safe_step=lambda z, d: max_safe_step(z, d, ref),
                           reweight=lambda z: precondition.reweight_stencils(_symmetric_stencils(z, ref)),
                           guard=_crossing_guard(x, loops) if injective else None)
        iterations += its
        flip_free = _flip_free(x, faces, ref)
    if mode == "isometric" and flip_free:
        fun = lambda z: stretch_energy(z, ref)  # noqa: E731
        safe = lambda z, d: max_safe_step(z, d, ref)  # noqa: E731
        def tick(it, f):
            if progress is not None and it % 10 == 0:
                progress(f"reducing stretch, iteration {it}, stretch_l2 {np.sqrt(f):.4f}")

        def refresh(f0):
            # Near an isometry the map, and with it the projected Newton
            # Hessian, barely changes over the stage: fewer refreshes (each
            # is two factorizations or hierarchies, costly on large
            # meshes).
            near = f0 - 1.0 <= tolerances.NEAR_ISOMETRY_EXCESS
            return (3 if near else 1) * tolerances.REFINE_REFRESH

        x, energy, its = _lbfgs(fun, x, precondition, max_iter=max_iter, safe_step=safe,
                           reweight=lambda z: precondition.reweight_stencils(_stretch_stencils(z, ref)),
                           refresh=refresh,
                           guard=_crossing_guard(x, loops),
                           tick=tick, lower_bound=1.0, window=tolerances.STRETCH_WINDOW,
                           tol=tolerances.STRETCH_WINDOW_DECREASE,
                           bound_gap=tolerances.STRETCH_ISOMETRY_GAP,
                           near_tol=tolerances.NEAR_ISOMETRY_WINDOW_DECREASE, speculate=True)
        iterations += its
        flip_free = _flip_free(x, faces, ref)
        log.debug("stretch stage: %d iterations, stretch_l2 %.4f", its, np.sqrt(energy))
        if (flip_free and loops and energy - 1.0 <= tolerances.CONFORMAL_POLISH_BELOW
                and len(x) <= tolerances.CONFORMAL_POLISH_MAX_VERTICES):
            x, polished = _conformal_polish(x, ref, precondition, loops, energy)
    return x, RefineReport(mode, rounds, iterations, flip_free, polished)


def _conformal_polish(x, ref, precondition, loops, energy):
    """The least-squares conformal map pinned at two far boundary vertices of ``x``.

    For a map already within ``CONFORMAL_POLISH_BELOW`` of an isometry.
    L-BFGS gets within 1e-5 of an isometry quickly but crawls after that:
    on the developable maze it leaves area errors of 1.6e-4 (and on the
    ARAP energy still 1e-5 after 100 iterations).  The
    conformal energy is quadratic, and on a developable surface its
    minimizer with two vertices held where the nearly isometric map has
    them is that isometry, exact up to the pins' rounding: one sparse
    solve.  The result is kept only if it is flip-free with lower stretch
    and no more boundary crossings, so on a surface that is not developable
    the refined map stays.

    Returns
    -------
    x : (n, 2) float64
    used : bool
    """
    n = len(x)
    loop = max(loops, key=len)
    # Two boundary vertices far apart: the farthest from the first, and back.
    a = loop[int(np.argmax(np.linalg.norm(x[loop] - x[loop[0]], axis=1)))]
    b = loop[int(np.argmax(np.linalg.norm(x[loop] - x[a], axis=1)))]
    faces = ref.faces
    # Conformal energy = Dirichlet(u) + Dirichlet(v) - signed UV area; the
    # area is a sum over boundary edges, ½(u_i v_j - u_j v_i) per edge i -> j.
    lap = precondition.exact_laplacian()
    edges = topology.boundary_edges(faces)
    area = sp.coo_matrix((np.full(len(edges), 0.5), (edges[:, 0], edges[:, 1])), shape=(n, n))
    coupling = (area - area.T).tocsr()
    # ½ Dirichlet = ½ uᵀLu + ½ vᵀLv and area = uᵀCv with C antisymmetric,
    # so the energy is ½ [u; v]ᵀ [L, -C; -Cᵀ, L] [u; v], and -Cᵀ = C.
    system = sp.bmat([[lap, -coupling], [coupling, lap]], format="csr")
    fixed = np.array([a, b, a + n, b + n])
    free = np.ones(2 * n, dtype=bool)
    free[fixed] = False
    values = np.concatenate([x[:, 0], x[:, 1]])
    rhs = -(system[free][:, fixed] @ values[fixed])
    try:
        solver = qdldl.Solver(sp.triu(system[free][:, free]).tocsc(), upper=True)
        values[free] = solver.solve(rhs)
    except ValueError:
        return x, False
    y = values.reshape(2, n).T
    polished, _ = stretch_energy(y, ref)
    ok = (np.isfinite(polished) and polished < energy and _flip_free(y, faces, ref)
          and boundary_self_intersections(y, loops) <= boundary_self_intersections(x, loops))
    log.debug("conformal polish: stretch_l2 %.10f -> %.10f, %s", np.sqrt(energy),
              np.sqrt(polished), "kept" if ok else "not kept")
    return (y, True) if ok else (x, False)


def _clamped(h, ref):
    """Stiffness relative to its area-weighted median, clamped for stability."""
    good = ref.area > 0
    order = np.argsort(h[good])
    cum = np.cumsum(ref.area[good][order])
    median = h[good][order][np.searchsorted(cum, 0.5 * cum[-1])]
    return np.clip(h / max(median, 1e-300), 1.0, tolerances.REFINE_MAX_STIFFNESS)


def _untangle_stiffness(uv, ref, eps):
    """Curvature scale of the foldover-free energy: about ``1/χ``."""
    chi, _ = _chi(_determinants(uv, ref), eps)
    return _clamped(1.0 / np.maximum(chi, 1e-300), ref)


def _flip_free(uv, faces, ref):
    if ref is None:
        a, b, c = uv[faces[:, 0]], uv[faces[:, 1]], uv[faces[:, 2]]
        area = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
        return bool(np.all(area > 0))
    return _min_det(uv, ref) > tolerances.FLIP_FREE_MIN_DET


def _min_det(uv, ref):
    return float(_determinants(uv, ref)[ref.area > 0].min())


def _tutte_fill(x, faces, pinned):
    """Free vertices at the uniform-weight average of their neighbours, the pinned ones held.

    Tutte's embedding: with a convex rim it is injective; with the rims met
    in practice it still undoes most of the deep interior folds a prolongation can leave (camelhead's
    warm start had triangles inverted to 25 times their area; a region
    holding them untangles in 120 iterations from this fill and not in 900
    from the fold).  Free vertices on the mesh boundary are averaged too,
    which pulls a boundary loop-de-loop straight; the caller keeps the fill
    only when it lowers the foldover-free energy (:func:`_better_start`).

    Parameters
    ----------
    x : (k, 2) float
    faces : (f, 3) int
    pinned : (k,) bool

    Returns
    -------
    (k, 2) float64
    """
    n = len(x)
    free = np.flatnonzero(~pinned)
    fixed = np.flatnonzero(pinned)
    if not len(free) or not len(fixed):
        return x
    adjacency = topology.vertex_adjacency(faces, n).astype(np.float64)
    laplacian = (sp.diags(np.asarray(adjacency.sum(axis=1)).ravel()) - adjacency).tocsr()
    rows = laplacian[free]
    out = np.array(x, dtype=np.float64)
    try:
        out[free] = sp.linalg.splu(rows[:, free].tocsc()).solve(-(rows[:, fixed] @ out[fixed]))
    except RuntimeError:  # a free part without a pinned vertex: singular
        return x
    return out


def _better_start(current, candidate, ref):
    """The start with the lower foldover-free energy at the first ε of :func:`_untangle`."""
    eps = 0.2 * tolerances.UNTANGLE_AREA_WEIGHT
    if untangle_energy(candidate, ref, eps)[0] < untangle_energy(current, ref, eps)[0]:
        return candidate
    return current


def _submesh(faces, region):
    """The faces touching a vertex region, reindexed.

    Returns
    -------
    used : (k,) int64
        Mesh vertices of those faces; sub-mesh vertex ``i`` is ``used[i]``.
    sub_faces : (f, 3) int64
    pinned : (k,) bool
        Vertices outside the region (the rim, held in place).
    """
    touching = np.any(region[faces], axis=1)
    used = np.unique(faces[touching])
    index = np.full(len(region), -1, dtype=np.int64)
    index[used] = np.arange(len(used))
    return used, index[faces[touching]], ~region[used]


def _crossing_guard(x, loops, *, used=None):
    """A step guard for :func:`_lbfgs` against new boundary crossings.

    A free boundary may run into itself: a locally injective map that
    overlaps globally.  Steps that add crossings to those of ``x`` are
    vetoed, naming the vertices of the offending edges, and the allowance
    ratchets down as crossings disappear, so a crossing once resolved never
    comes back.  With ``used``, the minimization moves only those vertices
    of ``x`` (a sub-mesh); the guard puts them into ``x`` to count, and
    names offending vertices by their sub-mesh index.
    """
    state = {"allowed": boundary_self_intersections(x, loops)}
    if used is not None:
        base = x.copy()
        index = np.full(len(x), -1, dtype=np.int64)
        index[used] = np.arange(len(used))

    def guard(z):
        if used is not None:
            full = base.copy()
            full[used] = z
            z = full
        pairs, edges = boundary_crossings(z, loops)
        if len(pairs) <= state["allowed"]:
            state["allowed"] = len(pairs)
            return None
        at_fault = np.unique(edges[pairs.ravel()])
        if used is None:
            return at_fault
        at_fault = index[at_fault]
        return at_fault[at_fault >= 0]

    return guard


def _relax_moved(vertices, faces, before, after, loops):
    """:func:`_relax_locally` on the vertices a local step moved, plus a few rings.

    Returns ``(x, iterations)``; ``after`` as it is when the step moved more
    than half the mesh (the global stage is then no dearer).
    """
    moved = np.any(after != before, axis=1)
    adjacency = topology.vertex_adjacency(faces, len(after)).astype(bool)
    for _ in range(tolerances.LOCAL_RELAX_RINGS):
        moved |= adjacency @ moved
    if not moved.any() or moved.mean() > 0.5:
        return after, 0
    return _relax_locally(vertices, faces, after, moved, loops,
                          max_iter=tolerances.LOCAL_UNTANGLE_MAX_ITER)


def _relax_locally(vertices, faces, x, region, loops, *, max_iter):
    """Reduce stretch in a vertex region only, its rim held, crossings guarded.

    A local untangle stops as soon as its triangles are positive, so it
    leaves some nearly flat; their stretch (``1/det²``) would otherwise
    dominate the first iterations of the global stage, each costing the
    whole mesh.

    Returns
    -------
    x : (n, 2) float64
    iterations : int
    """
    used, sub_faces, pinned = _submesh(faces, region)
    if pinned.all():
        return x, 0
    sub_ref = reference_shapes(vertices[used], sub_faces)
    pre = _Preconditioner(vertices[used], sub_faces, sub_ref, pinned=pinned)
    free = (~pinned).astype(float)[:, None]

    def fun(z):
        energy, grad = stretch_energy(z, sub_ref)
        return energy, (None if grad is None else grad * free)

    sub_x, _, its = _lbfgs(fun, x[used], pre, max_iter=max_iter,
                           safe_step=lambda z, d: max_safe_step(z, d, sub_ref),
                           reweight=lambda z: pre.reweight_stencils(_stretch_stencils(z, sub_ref)),
                           guard=_crossing_guard(x, loops, used=used), lower_bound=1.0,
                           tol=tolerances.LOCAL_RELAX_WINDOW_DECREASE)
    out = x.copy()
    out[used] = sub_x
    log.debug("local stretch relaxation: %d free vertices, %d iterations", int((~pinned).sum()), its)
    return out, its


def _untangle_locally(vertices, faces, x, ref, *, max_iter, held=None):
    """Untangle only around the inverted triangles, the rest held in place.

    Folds in a fine scan are usually local (a nostril, an eyelid); solving
    on a few rings around them costs a fraction of the whole mesh.  The
    region grows while folds remain; if they cover too much of the mesh the
    caller untangles globally.  ``held`` (n,) bool marks vertices that stay
    where they are even inside the region.

    Returns
    -------
    x : (n, 2) float64
    rounds, iterations : int
    """
    n = len(vertices)
    det = _determinants(x, ref)
    bad = (det <= tolerances.FLIP_FREE_MIN_DET) & (ref.area > 0)
    if bad.mean() > tolerances.LOCAL_UNTANGLE_MAX_FRACTION:
        return x, 0, 0
    adjacency = topology.vertex_adjacency(faces, n).astype(bool)
    rounds = iterations = 0
    region = np.zeros(n, dtype=bool)
    done_rings = 0
    for rings in tolerances.LOCAL_UNTANGLE_RINGS:
        # A region that could not untangle its folds grows as a whole: what
        # blocks them is often its rim, not the folds' own neighbourhood.
        region[faces[bad].ravel()] = True
        for _ in range(rings - done_rings):
            region |= (adjacency @ region)
        done_rings = rings
        if region.mean() > 0.5:
            break
        used, sub_faces, pinned = _submesh(faces, region)
        if held is not None:
            pinned |= held[used]
        sub_ref = reference_shapes(vertices[used], sub_faces)
        start = _better_start(x[used], _tutte_fill(x[used], sub_faces, pinned), sub_ref)
        pre = _Preconditioner(vertices[used], sub_faces, sub_ref, pinned=pinned)
        # A region too small for its folds cannot become positive with its
        # rim held: bounded rounds give up on it quickly, for a wider one.
        sub_x, r, its = _untangle(start, sub_ref, pre, pinned=pinned,
                                  max_iter=min(max_iter, tolerances.LOCAL_UNTANGLE_MAX_ITER),
                                  max_rounds=tolerances.LOCAL_UNTANGLE_MAX_ROUNDS)
        rounds += r
        iterations += its
        x = x.copy()
        x[used] = sub_x
        det = _determinants(x, ref)
        bad = (det <= tolerances.FLIP_FREE_MIN_DET) & (ref.area > 0)
        log.debug("local untangle, %d rings, %d free vertices: %d triangles left inverted",
                  rings, int(region.sum()), int(bad.sum()))
        if not bad.any():
            break
    return x, rounds, iterations


def _kinks(x, loops):
    """Boundary vertices on short detours that cross their own loop.

    A free boundary that was folded often comes out of untangling with a
    kink: a few boundary edges loop out and back across the loop, every
    triangle positive but the loop no longer simple.  For each crossing of
    two edges of one loop, the shorter of the two chains between them is
    the detour, if it is at most ``KINK_MAX_FRACTION`` of the loop.

    Returns
    -------
    list of (k,) int64 arrays
        Runs of consecutive loop vertices (the detours, merged where they
        overlap), each with its two neighbours on the loop at the ends:
        ``run[0]`` and ``run[-1]`` stay, the vertices between are the kink.
    """
    pairs, edges = boundary_crossings(x, loops)
    if not len(pairs):
        return []
    # Loop and position of every boundary vertex (a boundary vertex is on
    # one loop, once).
    n = int(max(int(loop.max()) for loop in loops)) + 1
    loop_of = np.full(n, -1, dtype=np.int64)
    position = np.full(n, -1, dtype=np.int64)
    for k, loop in enumerate(loops):
        loop_of[loop] = k
        position[loop] = np.arange(len(loop))
    starts = edges[pairs, 0]  # (c, 2): first vertex of each crossing edge
    same = loop_of[starts[:, 0]] == loop_of[starts[:, 1]]
    marked = [np.zeros(len(loop), dtype=bool) for loop in loops]
    for (va, vb) in starts[same].tolist():
        la, i, j = int(loop_of[va]), int(position[va]), int(position[vb])
        m = len(loops[la])
        i, j = min(i, j), max(i, j)
        # Edges i and j cross: vertices i+1..j go one way round, j+1..i+m the other.
        first, count = (i + 1, j - i) if j - i <= m - (j - i) else (j + 1, m - (j - i))
        if count <= tolerances.KINK_MAX_FRACTION * m:
            marked[la][np.arange(first, first + count) % m] = True
    runs = []
    for loop, mark in zip(loops, marked):
        if not mark.any() or mark.all():
            continue
        # Rotate so the loop starts outside every run, then split into runs.
        shift = int(np.argmin(mark))
        mark, loop = np.roll(mark, -shift), np.roll(loop, -shift)
        edges_of_runs = np.flatnonzero(np.diff(np.r_[mark, False].astype(np.int8)))
        for start, stop in zip(edges_of_runs[::2], edges_of_runs[1::2]):
            runs.append(loop[np.arange(start, stop + 2) % len(loop)])
    return runs


def _remove_kinks(vertices, faces, x, ref, loops, *, max_iter):
    """Straighten boundary kinks (see :func:`_kinks`) and untangle around them.

    Each kink's vertices are put on the segment between its two ends,
    spaced by their 3D edge lengths, and held there while the triangles
    that straightening inverted are untangled locally.  A round is kept
    only when it leaves the map flip-free with fewer boundary crossings.

    Returns
    -------
    x : (n, 2) float64
    iterations : int
    """
    iterations = 0
    crossings = boundary_self_intersections(x, loops)
    for _ in range(tolerances.KINK_ROUNDS):
        runs = _kinks(x, loops) if crossings else []
        if not runs:
            break
        y = x.copy()
        held = np.zeros(len(x), dtype=bool)
        on_segment = np.zeros(len(x), dtype=bool)
        for run in runs:
            steps = np.linalg.norm(np.diff(vertices[run], axis=0), axis=1)
            t = np.cumsum(steps)[:-1] / max(float(steps.sum()), 1e-300)
            y[run[1:-1]] = y[run[0]] + t[:, None] * (y[run[-1]] - y[run[0]])
            held[run[1:-1]] = True
            on_segment[run] = True
        # A triangle with all three corners on one segment is degenerate and
        # would stay so if they were all held: its held corners go free.
        flat = np.all(on_segment[faces], axis=1)
        held[faces[flat].ravel()] = False
        if not _flip_free(y, faces, ref):
            y, _, its = _untangle_locally(vertices, faces, y, ref, max_iter=max_iter, held=held)
            iterations += its
        after = boundary_self_intersections(y, loops)
        log.debug("kink removal: %d kinks, %d -> %d boundary crossings", len(runs), crossings, after)
        if not (_flip_free(y, faces, ref) and after < crossings):
            # A hole twisted into a figure eight has no detour to straighten:
            # sealed with a fan, it must untwist for the fan to be positive.
            holes = _twisted_holes(vertices, x, loops)
            if not holes:
                break
            y, its = _untangle_sealed(vertices, faces, x, loops, holes, max_iter=max_iter)
            iterations += its
            after = boundary_self_intersections(y, loops)
            log.debug("sealed untangle: %d holes, %d -> %d boundary crossings", len(holes),
                      crossings, after)
            if not (_flip_free(y, faces, ref) and after < crossings):
                break
        x, crossings = y, after
    return x, iterations


def _twisted_holes(vertices, x, loops):
    """Loops that cross themselves in UV, the longest loop in 3D (the outer one) excepted."""
    if len(loops) < 2:
        return []
    pairs, edges = boundary_crossings(x, loops)
    if not len(pairs):
        return []
    loop_of_edge = np.concatenate([np.full(len(loop), k) for k, loop in enumerate(loops)])
    if len(loop_of_edge) != len(edges):  # two-vertex loops: no twist to undo
        return []
    a, b = loop_of_edge[pairs[:, 0]], loop_of_edge[pairs[:, 1]]
    return sorted({int(k) for k in a[a == b]} - {topology.outer_loop(vertices, loops)})


def _inverted_holes(vertices, x, loops):
    """Holes whose UV loop turns the way the outer boundary does.

    Boundary loops follow the faces' orientation, so on a map with
    counter-clockwise triangles the outer loop is counter-clockwise and
    every hole clockwise.  A hole turned inside out keeps its triangles
    positive and its loop simple, but the surface around it then covers
    the area inside the loop twice (the bunny's overlap of 0.27%).
    """
    if len(loops) < 2:
        return []
    outer = topology.outer_loop(vertices, loops)
    inverted = []
    for k, loop in enumerate(loops):
        if k == outer or len(loop) < 3:
            continue
        p = x[loop]
        area = 0.5 * float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))
        if area > 0:
            inverted.append(k)
    return inverted


def _restore_inverted_holes(vertices, faces, x, ref, loops, *, max_iter):
    """Turn inside-out holes (see :func:`_inverted_holes`) back, where that succeeds.

    Each is sealed with a fan, whose triangles are inverted while the hole
    is, and the region around it untangled (:func:`_untangle_sealed`).  The
    result is kept only if it is flip-free, without boundary crossings and
    without inverted holes; otherwise the map is returned as it was.

    Returns
    -------
    x : (n, 2) float64
    iterations : int
    """
    holes = _inverted_holes(vertices, x, loops)
    if not holes:
        return x, 0
    y, its = _untangle_sealed(vertices, faces, x, loops, holes, max_iter=max_iter)
    fixed = (_flip_free(y, faces, ref) and boundary_self_intersections(y, loops) == 0
             and not _inverted_holes(vertices, y, loops))
    log.debug("inverted holes %s: %s after %d iterations", holes,
              "restored" if fixed else "not restored", its)
    return (y if fixed else x), its


def _untangle_sealed(vertices, faces, x, loops, holes, *, max_iter):
    """Untangle locally with the given holes sealed by fans (see topology.seal_holes).

    Each fan's centre starts at its loop's UV centroid; a twisted loop then
    leaves fan triangles inverted, and untangling them untwists the loop.

    Returns
    -------
    x : (n, 2) float64
    iterations : int
    """
    n = len(vertices)
    sealed_vertices, sealed_faces, _ = topology.seal_holes(vertices, faces, loops, which=holes)
    starts = [x[loops[k]].mean(axis=0) for k in holes]
    sealed_ref = reference_shapes(sealed_vertices, sealed_faces)
    y, _, its = _untangle_locally(sealed_vertices, sealed_faces, np.vstack([x, starts]), sealed_ref,
                                  max_iter=max_iter)
    return y[:n], its


def _untangle(x, ref, precondition, *, max_iter, progress=None, guard=None, pinned=None,
              max_rounds=tolerances.UNTANGLE_MAX_ROUNDS):
    """Garanzha's ε-continuation until every triangle is positive."""
    detmin = _min_det(x, ref)
    # With a free boundary a large ε would make collapsing the whole map
    # cheaper than keeping it (the energy of J = 0 is 2θ/ε); ε below the
    # area weight θ rules that out.
    eps = min(max(np.sqrt(1e-8 + 0.04 * detmin * detmin), 1e-3), 0.2 * tolerances.UNTANGLE_AREA_WEIGHT)
    total_its = 0
    rounds = 0
    energy_prev = untangle_energy(x, ref, eps)[0]

    def positive(z):
        return _min_det(z, ref) > tolerances.FLIP_FREE_MIN_DET

    free = None if pinned is None else (~pinned).astype(float)[:, None]
    for rounds in range(1, max_rounds + 1):
        def fun(z, eps=eps):
            energy, grad = untangle_energy(z, ref, eps)
            return energy, (grad if free is None else grad * free)

        # Untangling only has to reach a flip-free map; the stretch stage
        # does the rest, so each round stops as soon as nothing is inverted.
        # Each ε-round must converge for the ε update to make sense, so its
        # stall test is much tighter than the stretch stage's.
        def tick(it, f, rounds=rounds):
            if progress is not None and it % 10 == 0:
                progress(f"untangling folds, round {rounds}, iteration {it}")

        x, energy, its = _lbfgs(fun, x, precondition, max_iter=max_iter, done=positive,
                                tol=tolerances.UNTANGLE_WINDOW_DECREASE, guard=guard,
                                reweight=lambda z: precondition.reweight(_untangle_stiffness(z, ref, eps)),
                                tick=tick)
        total_its += its
        detmin = _min_det(x, ref)
        log.debug("untangle round %d: eps %.3g, min det %.3g, %d iterations",
                  rounds, eps, detmin, its)
        if detmin > tolerances.FLIP_FREE_MIN_DET:
            break
        budget = _BUDGET.get()
        if budget is not None and budget.exhausted:
            break
        sigma = max(1.0 - energy / max(energy_prev, 1e-300), 0.1)
        chi_min = float(_chi(np.array([detmin]), eps)[0][0])
        mu = (1 - sigma) * chi_min
        eps = 2.0 * np.sqrt(mu * (mu - detmin)) if detmin < mu else 1e-10
        energy_prev = untangle_energy(x, ref, eps)[0]
    return x, rounds, total_its


def outer_loop(vertices, loops):
    """Index in ``loops`` of the longest loop by 3D length: the one
    :func:`tutte_embedding` pins on its circle, so the outer boundary of
    every map refined from it."""
    vertices = np.asarray(vertices, dtype=np.float64)
    return int(np.argmax([float(np.sum(np.linalg.norm(vertices[np.roll(lp, -1)] - vertices[lp],
                                                      axis=1))) for lp in loops]))


def tutte_embedding(vertices, faces, loops):
    """Tutte's uniform-weight embedding of the surface, its inner holes filled virtually.

    A start that is injective by construction, for maps HLLE and
    untangling leave folded: each inner boundary loop gets one virtual
    vertex joined to all of its vertices, which makes a genus-0 surface
    with holes a disk; the longest loop (by 3D length) is pinned on a
    circle, at arc lengths proportional to its 3D edge lengths, and every
    other vertex, virtual ones included, sits at the average of its
    neighbours.  By Tutte's theorem (uniform weights, a convex outer
    polygon) the real faces are then positively oriented and do not
    overlap, and each inner loop is star-shaped around its virtual vertex,
    so no boundary edges cross.  The virtual vertices are dropped.

    Uniform weights, not mean-value ones: they are positive whatever the
    triangles' shapes, so a CAD sliver or a zero-length edge cannot break
    the guarantee; the stretch stage that follows fixes the shapes.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
        Consistently oriented, one component, genus 0.
    loops : list of (k,) int64
        Boundary loops (at least one), as :func:`topology.boundary_loops`.

    Returns
    -------
    (n, 2) float64
        Counter-clockwise where the faces are.
    """
    n = len(vertices)
    faces = np.asarray(faces, dtype=np.int64)
    outer = outer_loop(vertices, loops)
    half = topology.directed_edges(faces)
    rows, cols = [half[:, 0], half[:, 1]], [half[:, 1], half[:, 0]]
    for k, loop in enumerate(l for i, l in enumerate(loops) if i != outer):
        hub = np.full(len(loop), n + k, dtype=np.int64)
        rows += [loop, hub]
        cols += [hub, loop]
    size = n + len(loops) - 1
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    adjacency = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(size, size))
    adjacency.data[:] = 1.0  # each interior edge appears in both directions
    laplacian = (sp.diags(np.asarray(adjacency.sum(axis=1)).ravel()) - adjacency).tocsr()
    loop = loops[outer]
    # Arc length, with every edge given a share of the circle so that a
    # zero-length edge cannot put two vertices on one point.
    length = np.linalg.norm(vertices[np.roll(loop, -1)] - vertices[loop], axis=1)
    length = length + 1e-3 * max(float(length.mean()), 1e-300)
    angle = 2.0 * np.pi * np.concatenate([[0.0], np.cumsum(length)[:-1]]) / float(length.sum())
    x = np.zeros((size, 2))
    x[loop] = np.column_stack([np.cos(angle), np.sin(angle)])
    pinned = np.zeros(size, dtype=bool)
    pinned[loop] = True
    free, fixed = np.flatnonzero(~pinned), np.flatnonzero(pinned)
    block = laplacian[free]
    rhs = -(block[:, fixed] @ x[fixed])
    x[free] = sp.linalg.splu(block[:, free].tocsc()).solve(rhs)
    x = x[:n]
    # The loop runs along the faces' orientation, so the circle is
    # counter-clockwise in their sense; a reflection fixes it if not.
    a, b, c = x[faces[:, 0]], x[faces[:, 1]], x[faces[:, 2]]
    signed = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
    if float(signed.sum()) < 0:
        x[:, 0] = -x[:, 0]
    return x
