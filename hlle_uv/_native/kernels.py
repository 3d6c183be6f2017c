"""Compiled per-triangle loops of the refinement (C, ``hlle_uv/native/kernels.c``).

The stretch stage evaluates its energy, its flip-free step bound and its
projected Newton blocks over every triangle at each iteration.  As numpy
passes these would cost tens of whole-array temporaries each and hold the
interpreter lock, so the second core's speculative evaluation would wait
for the main thread.  Here each is one loop over the triangles that reads
the layout in place, allocates nothing per triangle and releases the lock.
The multigrid W-cycle's Gauss-Seidel sweeps and matrix products are loops
here too, for the same reason.

Every loop runs over the triangles (or rows) in order, one thread, so its
result is deterministic: every expression keeps the grouping and order
written (see ``hlle_uv/native/kernels.c``), so its numbers are the same,
to the bit, on every CPU.

Conventions, as in :mod:`hlle_uv.refine.reference`: ``uv`` is (n, 2) float64,
``faces`` (m, 3) int, ``inverse_edges`` (4, m) with the entries ``b00, b01,
b10, b11`` of each reference triangle's ``E⁻¹``, and ``weights`` (m,) the
triangles' areas over the total (zero for a degenerate reference triangle,
whose determinant then counts as 1 and which adds nothing).  Inputs may be
any arrays of those shapes (converted when they are not C-ordered float64
or int64); outputs must be C-ordered float64 and are written in place.
"""

from __future__ import annotations

import ctypes

import numpy as np

from hlle_uv import _native as native

_native = native.load("kernels")
_TRIANGLES = (native.REALS, native.INDICES, native.INT, native.REALS, native.REALS)
_stretch_sums = native.declare(_native, "stretch_sums", None, *_TRIANGLES, native.INT,
                               native.REALS_OUT)
_untangle_energy = native.declare(
    _native, "untangle_energy", native.REAL, native.REALS, native.INT, native.INDICES, native.INT,
    native.REALS, native.REALS, native.REAL, native.REAL, native.REALS_OUT)
_symmetric_dirichlet_energy = native.declare(
    _native, "symmetric_dirichlet_energy", native.REAL, native.REALS, native.INT, native.INDICES,
    native.INT, native.REALS, native.REALS, native.REALS_OUT)
_stretch_gradient = native.declare(
    _native, "stretch_gradient", None, native.REALS, native.INT, native.INDICES, native.INT,
    native.REALS, native.REALS, native.REAL, native.REAL, native.REALS_OUT)
_safe_step = native.declare(_native, "safe_step", native.REAL, native.REALS, native.REALS,
                            native.INDICES, native.INT, native.REALS)
_coordinate_blocks = native.declare(_native, "coordinate_blocks", None,
                                    *[native.REAL] * 9, native.REALS_OUT)
_stencils_loop = native.declare(_native, "stencils", None, *_TRIANGLES, native.INT, native.REAL,
                                native.REALS_OUT)
_reference_frames = native.declare(_native, "reference_frames", None, native.REALS,
                                   native.INDICES, native.INT, native.REALS_OUT, native.REALS_OUT)
_cotangents = native.declare(_native, "cotangents", None, native.REALS, native.INDICES,
                             native.INT, native.REALS_OUT)
_determinants = native.declare(_native, "determinants", None, native.REALS, native.INDICES,
                               native.INT, native.REALS, native.REALS_OUT)
_edge_metric_equations = native.declare(
    _native, "edge_metric_equations", None, native.REALS, native.REALS, native.INDICES,
    native.INT, native.REALS_OUT, native.REALS_OUT)
_symmetric_pattern = native.declare(
    _native, "symmetric_pattern", None, native.INDICES, native.INDICES, native.INT,
    native.INDICES_OUT, native.INDICES_OUT, native.INDICES_OUT, native.INDICES_OUT)
_CSR = (native.INDICES32, native.INDICES32, native.REALS, native.INT)
_gauss_seidel = native.declare(_native, "gauss_seidel_int32", None, *_CSR, native.REALS_OUT,
                               native.REALS, native.INT)
_multiply_add = native.declare(_native, "multiply_add_int32", None, *_CSR, native.REALS,
                               native.REALS_OUT, native.REAL)


def _into_gradient(loop, uv, faces, inverse_edges, weights, gradient, *scalars):
    # The loops that write a gradient take (uv, n, faces, m, inverse_edges,
    # weights, scalars..., gradient).
    faces = native.indices(faces)
    return loop(native.reals(uv), len(gradient), faces, len(faces), native.reals(inverse_edges),
                native.reals(weights), *scalars, gradient)


def stretch_sums(uv, faces, inverse_edges, weights, positive):
    """``(q, s)``: the weighted means of ``‖J‖²/2det²`` and of ``det J``.

    With ``positive``, ``q`` is ``inf`` (and ``s`` 0) as soon as a weighted
    triangle is inverted or degenerate.  Without it, a weighted triangle's
    zero determinant makes ``q`` inf or NaN.

    Parameters
    ----------
    uv, faces, inverse_edges, weights
        As in the module's conventions.
    positive : bool

    Returns
    -------
    q, s : float
    """
    faces = native.indices(faces)
    sums = np.empty(2)
    _stretch_sums(native.reals(uv), faces, len(faces), native.reals(inverse_edges),
                  native.reals(weights), positive, sums)
    return float(sums[0]), float(sums[1])


def untangle_energy(uv, faces, inverse_edges, weights, eps, theta, gradient):
    """Garanzha's foldover-free energy (see :func:`hlle_uv.refine.reference.untangle_energy`)
    and its gradient into ``gradient``, in one pass.

    Per triangle ``f = [(1-θ)‖J‖² + θ(det² + 1)] / χ(det, ε)`` with
    ``χ = (det + √(ε² + det²))/2``, written ``ε²/2(√(ε² + det²) - det)`` for
    a negative determinant (no cancellation); ``dF/dJ = a J + c cof(J)``.

    Parameters
    ----------
    uv, faces, inverse_edges, weights
        As in the module's conventions.
    eps, theta : float
    gradient : (n, 2) float64, C-ordered
        Output.

    Returns
    -------
    float
    """
    return _into_gradient(_untangle_energy, uv, faces, inverse_edges, weights, gradient,
                          eps, theta)


def symmetric_dirichlet_energy(uv, faces, inverse_edges, weights, gradient):
    """Area-weighted mean of ``‖J‖² + ‖J⁻¹‖²`` and its gradient into
    ``gradient``; ``inf`` (the gradient unfinished) as soon as a weighted
    triangle is not positive.  A triangle of zero weight counts with
    ``det = 1``.

    Parameters
    ----------
    uv, faces, inverse_edges, weights
        As in the module's conventions.
    gradient : (n, 2) float64, C-ordered
        Output.

    Returns
    -------
    float
    """
    return _into_gradient(_symmetric_dirichlet_energy, uv, faces, inverse_edges, weights,
                          gradient)


def stretch_gradient(uv, faces, inverse_edges, weights, q, s, gradient):
    """Gradient of ``s·q`` (see :func:`stretch_sums`) into ``gradient``.

    Per triangle ``dF/dJ = a J + c cof(J)`` with ``a = w s/det²`` and
    ``c = w (q - s‖J‖²/det³)``; ``dF/dU = dF/dJ Bᵀ``, whose columns belong to
    the edges ``b - a`` and ``c - a``.

    Parameters
    ----------
    uv, faces, inverse_edges, weights
        As in the module's conventions.
    q, s : float
    gradient : (n, 2) float64, C-ordered
        Output.
    """
    _into_gradient(_stretch_gradient, uv, faces, inverse_edges, weights, gradient, q, s)


def safe_step(uv, direction, faces, weights):
    """Smallest positive root over the weighted triangles of their signed
    area along ``uv + t·direction`` (a quadratic in ``t``), or ``inf``.

    Parameters
    ----------
    uv, direction : (n, 2) float
    faces : (m, 3) int
    weights : (m,) float

    Returns
    -------
    float
    """
    faces = native.indices(faces)
    return _safe_step(native.reals(uv), native.reals(direction), faces, len(faces),
                      native.reals(weights))


def coordinate_blocks(j00, j01, j10, j11, f_a, f_d, f_ad, f_dd, w, uu, vv):
    """u-u and v-v parts ``(h00, h01, h11)`` of the clipped Hessian in ``J``
    of ``f(a = ‖J‖², d = det J)``, added into ``uu`` and ``vv``, (3,) each
    (any layout: they are read and written back).

    Closed form (docs/algorithm.md §5): split ``J`` into its similarity part
    ``C`` and reflection part ``A``; the rank-two terms live in their plane,
    where they form a 2×2 matrix, and the two directions orthogonal to it
    have eigenvalues ``2 f_a ± f_d``.  Negative eigenvalues are clipped.
    Each eigenvector's u part and v part is a multiple of a unit vector at
    the angle of ``C`` or ``A`` (or at right angles to it).  The loop of
    :func:`stretch_stencils` runs it per triangle; this call serves tests.
    """
    blocks = np.array([uu, vv], dtype=np.float64)
    _coordinate_blocks(j00, j01, j10, j11, f_a, f_d, f_ad, f_dd, w, blocks)
    uu[...], vv[...] = blocks


def _stencils(uv, faces, inverse_edges, weights, kind, mu, out):
    """Projected Newton stencils of every triangle into ``out``, (2, 6, m)
    float64, C-ordered (see :func:`hlle_uv.refine.preconditioner.stretch_stencils`).

    ``kind`` 0: the stretch terms ``a/2d² + μ d``; 1: the symmetric
    Dirichlet terms ``a + a/d²``, each with the clipped Hessian of
    :func:`coordinate_blocks` mapped to the corners.  A weighted triangle's
    zero determinant gives inf or NaN entries.
    """
    faces = native.indices(faces)
    _stencils_loop(native.reals(uv), faces, len(faces), native.reals(inverse_edges),
                   native.reals(weights), kind, mu, out)


def stretch_stencils(uv, faces, inverse_edges, weights, out):
    """Projected Newton stencils of the stretch energy's terms ``q + μ s``, see :func:`_stencils`."""
    q, s = stretch_sums(uv, faces, inverse_edges, weights, False)
    _stencils(uv, faces, inverse_edges, weights, 0, q / max(s, 1e-300), out)


def symmetric_stencils(uv, faces, inverse_edges, weights, out):
    """Projected Newton stencils of the symmetric Dirichlet energy's terms."""
    _stencils(uv, faces, inverse_edges, weights, 1, 0.0, out)


def reference_frames(vertices, faces, inverse_edges, area):
    """Each triangle's ``E⁻¹`` and 3D area, see :class:`hlle_uv.refine.reference.Reference`.

    ``E = [[l1, e2·x], [0, e2·y]]`` in the frame ``x`` along the first edge,
    ``y = n × x``; a triangle with a zero edge or area gets the identity and
    no area.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
        Indices below n (not checked).
    inverse_edges : (4, m) float64, C-ordered
        Output: the entries ``b00, b01, b10, b11``.
    area : (m,) float64
        Output.
    """
    faces = native.indices(faces)
    _reference_frames(native.reals(vertices), faces, len(faces), inverse_edges, area)


def cotangents(vertices, faces, out):
    """Cotangent of every face's angle at each corner into ``out``.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    out : (m, 3) float64, C-ordered
        Output.
    """
    faces = native.indices(faces)
    _cotangents(native.reals(vertices), faces, len(faces), out)


def determinants(uv, faces, inverse_edges, out):
    """``det J`` of every triangle into ``out``: ``j00 j11 - j01 j10``,
    the numbers of the whole-array Jacobians (a test compares them).

    Parameters
    ----------
    uv : (n, 2) float
    faces : (m, 3) int
    inverse_edges : (4, m) float
    out : (m,) float64
        Output.
    """
    faces = native.indices(faces)
    _determinants(native.reals(uv), faces, len(faces), native.reals(inverse_edges), out)


def edge_metric_equations(coords, vertices, edges):
    """Normal equations of the isometric metric fit, see
    :func:`hlle_uv.hlle.normalize.isometric_linear_fit`.

    Each edge of nonzero 3D length ``L`` contributes the row
    ``(dx², 2 dx dy, dy²) / L²`` of the layout's edge ``d``, with right-hand
    side 1.

    Parameters
    ----------
    coords : (n, 2) float
    vertices : (n, 3) float
    edges : (e, 2) int

    Returns
    -------
    gram : (3, 3) float64
        The Gram matrix of the rows.
    rhs : (3,) float64
        The sum of the rows.
    """
    edges = native.indices(edges)
    gram, rhs = np.zeros((3, 3)), np.zeros(3)
    _edge_metric_equations(native.reals(coords), native.reals(vertices), edges, len(edges),
                           gram, rhs)
    return gram, rhs


def gauss_seidel(indptr, indices, data, x, b, forward):
    """One Gauss-Seidel sweep of the CSR matrix over ``x`` in place, rows
    ascending (``forward``) or descending: pyamg's ``amg_core.gauss_seidel``,
    the same arithmetic in the same order.

    Parameters
    ----------
    indptr : (n + 1,) int32
    indices : (nnz,) int32
    data : (nnz,) float64
    x : (n,) float64
        Updated in place.
    b : (n,) float64
    forward : bool
    """
    _gauss_seidel(indptr, indices, data, len(x), x, b, forward)


def multiply_add(indptr, indices, data, x, out, sign):
    """``out += sign · A x`` for the CSR matrix ``A`` and ``sign`` ±1.

    Each row's product is summed from zero first, as scipy's ``A @ x`` is,
    so ``out = b; multiply_add(..., -1.0)`` gives ``b - A @ x`` to the bit.

    Parameters
    ----------
    indptr : (n + 1,) int32
    indices : (nnz,) int32
    data : (nnz,) float64
    x : (k,) float64
    out : (n,) float64
        Updated in place.
    sign : float
    """
    _multiply_add(indptr, indices, data, len(out), x, out, sign)


def symmetric_pattern(upper_indptr, upper_rows, n):
    """The full symmetric matrix's canonical CSR pattern from its upper triangle.

    Parameters
    ----------
    upper_indptr : (n + 1,) int
    upper_rows : (nnz,) int
        The upper triangle (diagonal included, no duplicates) in CSC:
        column by column, rows ascending.
    n : int

    Returns
    -------
    source : (2 nnz - n,) int64
        For each entry of the full matrix, its position in the upper
        triangle's data.
    indices : (2 nnz - n,) int64
        Columns, ascending within each row.
    indptr : (n + 1,) int64
    """
    upper_indptr, upper_rows = native.indices(upper_indptr), native.indices(upper_rows)
    size = 2 * len(upper_rows) - n
    source, indices = np.empty(size, dtype=np.int64), np.empty(size, dtype=np.int64)
    indptr = np.empty(n + 1, dtype=np.int64)
    _symmetric_pattern(upper_indptr, upper_rows, n, indptr, indices, source,
                       np.empty(n, dtype=np.int64))
    return source, indices, indptr


class _Matrix(ctypes.Structure):
    # One level's CSR matrix, as native/kernels.c's csr_matrix.
    _fields_ = [("indptr", ctypes.c_void_p), ("indices", ctypes.c_void_p),
                ("data", ctypes.c_void_p), ("rows", ctypes.c_int64)]


_COARSE_SOLVE = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)
_w_cycle = native.declare(_native, "w_cycle", None, native.INT, ctypes.c_void_p, ctypes.c_void_p,
                          ctypes.c_void_p, native.REALS_OUT, native.REALS, native.REALS_OUT,
                          _COARSE_SOLVE)


class WCycle:
    """A multigrid W-cycle run as one compiled call (see :class:`hlle_uv.refine.preconditioner._WCycle`).

    Each level's two symmetric Gauss-Seidel sweeps, residual, restriction
    and prolongation are :func:`gauss_seidel` and :func:`multiply_add`, in
    the order of pyamg's cycle; only the coarsest level's product with its
    pseudo-inverse comes back to Python, where numpy computes it as
    :class:`hlle_uv.refine.preconditioner._WCycle` does when there is no level to smooth.
    The two coordinates' cycles then run on both cores without handing the
    interpreter lock back and forth at every sweep and product.

    Parameters
    ----------
    matrices, down, up : lists of L (indptr int32, indices int32, data float64)
        Each smoothed level's matrix, its restriction to the next level and
        the prolongation back, as C-ordered CSR arrays (kept referenced).
    coarse : (k, k) float64
        Pseudo-inverse of the last level's restriction target.
    """

    def __init__(self, matrices, down, up, coarse):
        self._arrays = (matrices, down, up, coarse)

        def table(levels):
            rows = (_Matrix * len(levels))()
            for row, (indptr, indices, data) in zip(rows, levels):
                row.indptr, row.indices = indptr.ctypes.data, indices.ctypes.data
                row.data, row.rows = data.ctypes.data, len(indptr) - 1
            return rows

        self._tables = (table(matrices), table(down), table(up))
        self._scratch = sum(len(a[0]) - 1 + 2 * (len(r[0]) - 1) for a, r in zip(matrices, down))
        size = coarse.shape[0]

        def coarse_solve(b_address, x_address):
            # b copied into an array of numpy's own, not a view of the C
            # scratch, so the product's operand is like any other numpy array.
            b = np.array(np.frombuffer((ctypes.c_double * size).from_address(b_address)))
            np.frombuffer((ctypes.c_double * size).from_address(x_address))[:] = coarse @ b

        self._coarse_solve = _COARSE_SOLVE(coarse_solve)  # alive as long as the cycle

    def solve(self, b):
        """One cycle from zero for ``b``, (n,) float64; returns x, (n,)."""
        x = np.zeros_like(b)
        _w_cycle(len(self._tables[0]), *(ctypes.addressof(t) for t in self._tables), x, b,
                 np.empty(self._scratch), self._coarse_solve)
        return x


_newton_terms = native.declare(_native, "newton_terms", native.REAL, *_TRIANGLES, native.INT,
                               native.REAL, native.REALS_OUT, native.REALS_OUT)


def newton_terms(uv, faces, inverse_edges, weights, kind, mu, gradient, hessians):
    """Energy, gradient and projected Newton blocks of an isotropic energy.

    ``kind`` 0: the stretch energy ``(1/σ1² + 1/σ2²)/2 + μ σ1σ2``; 1: the
    symmetric Dirichlet energy ``σ1² + σ2² + 1/σ1² + 1/σ2²``, each weighted
    by ``weights`` and summed.  The gradient is added into ``gradient``
    (n, 2); ``hessians`` (m, 36) receives each triangle's 6x6 block over
    ``(u_a, v_a, u_b, v_b, u_c, v_c)``, projected to be positive
    semi-definite.  Returns ``inf`` if a weighted triangle is not
    positively oriented.
    """
    faces = native.indices(faces)
    return _newton_terms(native.reals(uv), faces, len(faces), native.reals(inverse_edges),
                         native.reals(weights), int(kind), float(mu), gradient, hessians)
