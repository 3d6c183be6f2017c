"""Compiled per-triangle loops of the refinement (numba).

The stretch stage evaluates its energy, its flip-free step bound and its
projected Newton blocks over every triangle at each iteration.  As numpy
passes these cost tens of whole-array temporaries each, and they hold the
interpreter lock, so the second core's speculative evaluation waited for
the main thread.  Here each is one loop over the triangles that reads the
layout in place, allocates nothing per triangle and releases the lock.
Measured on a million-vertex sheet (2M triangles), one evaluation: energy
and gradient 0.19-0.23 -> 0.05-0.06 s, step bound 0.11-0.15 -> 0.03 s.

Every loop runs over the triangles in order, one thread, so its result is
deterministic.  Compiled on first use and cached beside this file
(``cache=True``, see :func:`compiled`): all of hlle-uv's loops take about
8 s once per installation; then each process pays about 0.2 s for numba's
first call and a few milliseconds per loop it loads.

Conventions, as in :mod:`hlle_uv.refine`: ``uv`` is (n, 2) float64,
``faces`` (m, 3) int, ``inverse_edges`` (4, m) with the entries ``b00, b01,
b10, b11`` of each reference triangle's ``E⁻¹``, and ``weights`` (m,) the
triangles' areas over the total (zero for a degenerate reference triangle,
whose determinant then counts as 1 and which adds nothing).
"""

from __future__ import annotations

import logging
import math

import numpy as np
from numba import njit

log = logging.getLogger("hlle_uv")

_HALF_ROOT = np.sqrt(0.5)


def compiled(**options):
    """``njit`` without the interpreter lock, cached on disk where numba can.

    numba caches beside this file or, where that is read-only, in the user's
    cache folder; with neither writable (a read-only container) it refuses
    ``cache=True`` outright, and the loops are then compiled in every
    process instead (seconds per run) rather than failing the import.
    """
    def decorate(function):
        try:
            return njit(cache=True, nogil=True, **options)(function)
        except RuntimeError as exc:
            log.debug("numba cannot cache %s (%s): compiling it in this process",
                      function.__name__, exc)
            return njit(nogil=True, **options)(function)
    return decorate


def coordinates(points):
    """UVs (n, 2) or vertices (n, 3) as the loops take them: C-ordered
    float64 (the array itself when it is one already)."""
    return np.ascontiguousarray(points, dtype=np.float64)


def indices(array):
    """Faces (m, 3) or edges (e, 2) as the loops take them: C-ordered int64,
    viewed unsigned (:func:`unsigned`)."""
    return unsigned(np.ascontiguousarray(array, dtype=np.int64))


def vertex_indices(faces, n):
    """:func:`indices` of faces that index ``n`` vertices, checked first.

    The compiled loops do not check bounds; for the functions that take
    faces from a caller, an index out of range is the ``IndexError`` numpy
    would have raised, not a read or write outside the arrays.
    """
    faces = np.asarray(faces)
    if faces.size and (faces.min() < 0 or faces.max() >= n):
        raise IndexError(f"face index out of range for {n} vertices")
    return indices(faces)


def unsigned(indices):
    """An index array viewed as unsigned integers of its width.

    numba wraps negative indices around, a test and a branch per access
    unless the index type is unsigned: Gauss-Seidel on a million rows 20 ->
    13 ms, the stretch gradient 42 -> 33 ms.
    """
    return indices.view(np.dtype(f"u{indices.dtype.itemsize}"))


@compiled(inline="always")
def _uv_edges(uv, a, b, c):
    # Edges b - a and c - a of a triangle in the plane, (u, v) each.
    return (uv[b, 0] - uv[a, 0], uv[b, 1] - uv[a, 1],
            uv[c, 0] - uv[a, 0], uv[c, 1] - uv[a, 1])


@compiled(inline="always")
def _jacobian(uv, inverse_edges, a, b, c, t):
    p1u, p1v, p2u, p2v = _uv_edges(uv, a, b, c)
    b00, b01 = inverse_edges[0, t], inverse_edges[1, t]
    b10, b11 = inverse_edges[2, t], inverse_edges[3, t]
    return (p1u * b00 + p2u * b10, p1u * b01 + p2u * b11,
            p1v * b00 + p2v * b10, p1v * b01 + p2v * b11)


@compiled()
def stretch_sums(uv, faces, inverse_edges, weights, positive):
    """``(q, s)``: the weighted means of ``‖J‖²/2det²`` and of ``det J``.

    With ``positive``, ``q`` is ``inf`` as soon as a weighted triangle is
    inverted or degenerate.
    """
    q = 0.0
    s = 0.0
    for t in range(faces.shape[0]):
        j00, j01, j10, j11 = _jacobian(uv, inverse_edges, faces[t, 0], faces[t, 1], faces[t, 2], t)
        det = j00 * j11 - j01 * j10
        w = weights[t]
        if w > 0.0:
            if positive and not det > 0.0:
                return np.inf, 0.0
        else:
            det = 1.0
        q += w * (j00 * j00 + j01 * j01 + j10 * j10 + j11 * j11) / (det * det)
        s += w * det
    return 0.5 * q, s


@compiled(inline="always")
def _scatter_gradient(gradient, inverse_edges, ia, ib, ic, t, g00, g01, g10, g11):
    # dF/dU = dF/dJ Bᵀ, whose columns belong to the edges b - a and c - a.
    b00, b01 = inverse_edges[0, t], inverse_edges[1, t]
    b10, b11 = inverse_edges[2, t], inverse_edges[3, t]
    e1u, e1v = g00 * b00 + g01 * b01, g10 * b00 + g11 * b01
    e2u, e2v = g00 * b10 + g01 * b11, g10 * b10 + g11 * b11
    gradient[ib, 0] += e1u
    gradient[ib, 1] += e1v
    gradient[ic, 0] += e2u
    gradient[ic, 1] += e2v
    gradient[ia, 0] -= e1u + e2u
    gradient[ia, 1] -= e1v + e2v


@compiled()
def untangle_energy(uv, faces, inverse_edges, weights, eps, theta, gradient):
    """Garanzha's foldover-free energy (see :func:`hlle_uv.refine.untangle_energy`)
    and its gradient into ``gradient``, (n, 2), in one pass.

    Per triangle ``f = [(1-θ)‖J‖² + θ(det² + 1)] / χ(det, ε)`` with
    ``χ = (det + √(ε² + det²))/2``, written ``ε²/2(√(ε² + det²) - det)`` for
    a negative determinant (no cancellation); ``dF/dJ = a J + c cof(J)``.
    """
    gradient[:] = 0.0
    energy = 0.0
    for t in range(faces.shape[0]):
        ia, ib, ic = faces[t, 0], faces[t, 1], faces[t, 2]
        j00, j01, j10, j11 = _jacobian(uv, inverse_edges, ia, ib, ic, t)
        det = j00 * j11 - j01 * j10
        root = math.sqrt(eps * eps + det * det)
        chi = 0.5 * (det + root) if det >= 0.0 else 0.5 * eps * eps / (root - det)
        frob = j00 * j00 + j01 * j01 + j10 * j10 + j11 * j11
        f = ((1.0 - theta) * frob + theta * (det * det + 1.0)) / chi
        w = weights[t]
        energy += w * f
        a = w * (1.0 - theta) * 2.0 / chi
        c = w * (theta * 2.0 * det / chi - f / root)
        _scatter_gradient(gradient, inverse_edges, ia, ib, ic, t,
                          a * j00 + c * j11, a * j01 - c * j10, a * j10 - c * j01, a * j11 + c * j00)
    return energy


@compiled()
def symmetric_dirichlet_energy(uv, faces, inverse_edges, weights, gradient):
    """Area-weighted mean of ``‖J‖² + ‖J⁻¹‖²`` and its gradient into
    ``gradient``, (n, 2); ``inf`` (the gradient unfinished) as soon as a
    weighted triangle is not positive.  A triangle of zero weight counts
    with ``det = 1``."""
    gradient[:] = 0.0
    energy = 0.0
    for t in range(faces.shape[0]):
        ia, ib, ic = faces[t, 0], faces[t, 1], faces[t, 2]
        j00, j01, j10, j11 = _jacobian(uv, inverse_edges, ia, ib, ic, t)
        w = weights[t]
        det = j00 * j11 - j01 * j10
        if w > 0.0:
            if not det > 0.0:
                return np.inf
        else:
            det = 1.0
        frob = j00 * j00 + j01 * j01 + j10 * j10 + j11 * j11
        inv_d2 = 1.0 / (det * det)
        energy += w * frob * (1.0 + inv_d2)
        a = w * 2.0 * (1.0 + inv_d2)
        c = w * (-2.0 * frob * inv_d2 / det)
        _scatter_gradient(gradient, inverse_edges, ia, ib, ic, t,
                          a * j00 + c * j11, a * j01 - c * j10, a * j10 - c * j01, a * j11 + c * j00)
    return energy


@compiled()
def stretch_gradient(uv, faces, inverse_edges, weights, q, s, gradient):
    """Gradient of ``s·q`` (see :func:`stretch_sums`) into ``gradient``, (n, 2).

    Per triangle ``dF/dJ = a J + c cof(J)`` with ``a = w s/det²`` and
    ``c = w (q - s‖J‖²/det³)``; ``dF/dU = dF/dJ Bᵀ``, whose columns belong to
    the edges ``b - a`` and ``c - a``.
    """
    gradient[:] = 0.0
    for t in range(faces.shape[0]):
        ia, ib, ic = faces[t, 0], faces[t, 1], faces[t, 2]
        j00, j01, j10, j11 = _jacobian(uv, inverse_edges, ia, ib, ic, t)
        w = weights[t]
        det = j00 * j11 - j01 * j10 if w > 0.0 else 1.0
        frob = j00 * j00 + j01 * j01 + j10 * j10 + j11 * j11
        inv_det2 = 1.0 / (det * det)
        a = w * s * inv_det2
        c = w * (q - s * frob * inv_det2 / det)
        _scatter_gradient(gradient, inverse_edges, ia, ib, ic, t,
                          a * j00 + c * j11, a * j01 - c * j10, a * j10 - c * j01, a * j11 + c * j00)


@compiled()
def safe_step(uv, direction, faces, weights):
    """Smallest positive root over the weighted triangles of their signed
    area along ``uv + t·direction`` (a quadratic in ``t``), or ``inf``."""
    best = np.inf
    for t in range(faces.shape[0]):
        if not weights[t] > 0.0:
            continue
        ia, ib, ic = faces[t, 0], faces[t, 1], faces[t, 2]
        p1u, p1v, p2u, p2v = _uv_edges(uv, ia, ib, ic)
        q1u, q1v, q2u, q2v = _uv_edges(direction, ia, ib, ic)
        a = q1u * q2v - q1v * q2u
        b = p1u * q2v + q1u * p2v - p1v * q2u - q1v * p2u
        c = p1u * p2v - p1v * p2u
        disc = b * b - 4.0 * a * c
        if not disc >= 0.0:
            continue
        root = np.sqrt(disc)
        # Numerically stable pair of roots; a == 0 leaves the linear root.
        half = -0.5 * (b + (root if b >= 0.0 else -root))
        if half != 0.0:
            r = c / half
            if r > 0.0 and r < best:
                best = r
        if a != 0.0:
            r = half / a
            if r > 0.0 and r < best:
                best = r
    return best


@compiled(inline="always")
def _unit(x, y):
    norm = np.hypot(x, y)
    if norm > 0.0:
        return norm, x / norm, y / norm
    return norm, 1.0, 0.0


@compiled(inline="always")
def _add_outer(lam, x, y, h):
    h[0] += lam * x * x
    h[1] += lam * x * y
    h[2] += lam * y * y


@compiled()
def coordinate_blocks(j00, j01, j10, j11, f_a, f_d, f_ad, f_dd, w, uu, vv):
    """u-u and v-v parts ``(h00, h01, h11)`` of the clipped Hessian in ``J``
    of ``f(a = ‖J‖², d = det J)``, added into ``uu`` and ``vv``, (3,) each.

    Closed form (docs/algorithm.md §5): split ``J`` into its similarity part
    ``C`` and reflection part ``A``; the rank-two terms live in their plane,
    where they form a 2×2 matrix, and the two directions orthogonal to it
    have eigenvalues ``2 f_a ± f_d``.  Negative eigenvalues are clipped.
    Each eigenvector's u part and v part is a multiple of a unit vector at
    the angle of ``C`` or ``A`` (or at right angles to it).
    """
    # Coordinates in the orthonormal basis of 2×2 matrices: two similarities
    # (eigenvalue +1 of the Hessian of det J), two reflections (-1).
    c, cos_c, sin_c = _unit(_HALF_ROOT * (j00 + j11), _HALF_ROOT * (j01 - j10))
    r, cos_a, sin_a = _unit(_HALF_ROOT * (j00 - j11), _HALF_ROOT * (j01 + j10))
    m11 = 2.0 * f_a + f_d + (4.0 * f_ad + f_dd) * c * c
    m22 = 2.0 * f_a - f_d + (f_dd - 4.0 * f_ad) * r * r
    m12 = -f_dd * c * r
    mean, half_gap = 0.5 * (m11 + m22), 0.5 * (m11 - m22)
    radius = np.hypot(half_gap, m12)
    # The eigenvectors' angle θ = atan2(m12, half_gap) / 2, from the half-angle
    # formulas without trigonometric calls, each in the form that does not
    # cancel: cos θ ≥ 0, and sin θ takes the sign of m12.
    if radius > 0.0:
        cos_2t, sin_2t = half_gap / radius, m12 / radius
        if cos_2t >= 0.0:
            cos_t = np.sqrt(0.5 * (1.0 + cos_2t))
            sin_t = 0.5 * sin_2t / cos_t
        else:
            sin_t = np.sqrt(0.5 * (1.0 - cos_2t))
            if math.copysign(1.0, m12) < 0.0:  # -0.0 too, as atan2 reads it
                sin_t = -sin_t
            cos_t = 0.5 * sin_2t / sin_t
    else:
        cos_t, sin_t = 1.0, 0.0
    # Clipped, weighted, and halved: every u or v part has length 1/√2.
    lam1 = 0.5 * w * max(mean + radius, 0.0)
    lam2 = 0.5 * w * max(mean - radius, 0.0)
    lam3 = 0.5 * w * max(2.0 * f_a + f_d, 0.0)
    lam4 = 0.5 * w * max(2.0 * f_a - f_d, 0.0)
    # u parts: e(C) and e(A) for the similarity and reflection directions,
    # their right-angle turns for the perpendicular ones.
    _add_outer(lam1, cos_t * cos_c + sin_t * cos_a, cos_t * sin_c + sin_t * sin_a, uu)
    _add_outer(lam2, cos_t * cos_a - sin_t * cos_c, cos_t * sin_a - sin_t * sin_c, uu)
    _add_outer(lam3, -sin_c, cos_c, uu)
    _add_outer(lam4, -sin_a, cos_a, uu)
    # v parts: e(C) turned left for the similarity direction, e(A) turned
    # right for the reflection one.
    _add_outer(lam1, sin_t * sin_a - cos_t * sin_c, cos_t * cos_c - sin_t * cos_a, vv)
    _add_outer(lam2, cos_t * sin_a + sin_t * sin_c, -cos_t * cos_a - sin_t * cos_c, vv)
    _add_outer(lam3, -cos_c, -sin_c, vv)
    _add_outer(lam4, cos_a, sin_a, vv)


@compiled(inline="always")
def _stencil(h, g00, g01, g02, g10, g11, g12, out, k, t):
    # The corner block Gᵀ H G, where G = d(row of J)/d(corner values) =
    # [[g00, g01, g02], [g10, g11, g12]]: (Gᵀ H G)_ij = g0i (h00 g0j + h01 g1j)
    # + g1i (h01 g0j + h11 g1j).  Stored as its three off-diagonal entries,
    # each at the position of the corner opposite its edge, then its diagonal.
    a0, a1, a2 = h[0] * g00 + h[1] * g10, h[0] * g01 + h[1] * g11, h[0] * g02 + h[1] * g12
    c0, c1, c2 = h[1] * g00 + h[2] * g10, h[1] * g01 + h[2] * g11, h[1] * g02 + h[2] * g12
    out[k, 0, t] = g01 * a2 + g11 * c2
    out[k, 1, t] = g02 * a0 + g12 * c0
    out[k, 2, t] = g00 * a1 + g10 * c1
    out[k, 3, t] = g00 * a0 + g10 * c0
    out[k, 4, t] = g01 * a1 + g11 * c1
    out[k, 5, t] = g02 * a2 + g12 * c2


@compiled()
def _stencils(uv, faces, inverse_edges, weights, kind, mu, out):
    """Projected Newton stencils of every triangle into ``out``, (2, 6, m).

    ``kind`` 0: the stretch terms ``a/2d² + μ d``; 1: the symmetric
    Dirichlet terms ``a + a/d²``.
    """
    h_u, h_v = np.empty(3), np.empty(3)
    for t in range(faces.shape[0]):
        j00, j01, j10, j11 = _jacobian(uv, inverse_edges, faces[t, 0], faces[t, 1], faces[t, 2], t)
        w = weights[t]
        a = j00 * j00 + j01 * j01 + j10 * j10 + j11 * j11
        d = j00 * j11 - j01 * j10 if w > 0.0 else 1.0
        inv_d = 1.0 / d
        inv_d2 = inv_d * inv_d
        if kind == 0:
            f_a, f_d = 0.5 * inv_d2, mu - a * inv_d2 * inv_d
            f_ad, f_dd = -inv_d2 * inv_d, 3.0 * a * inv_d2 * inv_d2
        else:
            f_a, f_d = 1.0 + inv_d2, -2.0 * a * inv_d2 * inv_d
            f_ad, f_dd = -2.0 * inv_d2 * inv_d, 6.0 * a * inv_d2 * inv_d2
        h_u[:] = 0.0
        h_v[:] = 0.0
        coordinate_blocks(j00, j01, j10, j11, f_a, f_d, f_ad, f_dd, w, h_u, h_v)
        b00, b01 = inverse_edges[0, t], inverse_edges[1, t]
        b10, b11 = inverse_edges[2, t], inverse_edges[3, t]
        _stencil(h_u, -b00 - b10, b00, b10, -b01 - b11, b01, b11, out, 0, t)
        _stencil(h_v, -b00 - b10, b00, b10, -b01 - b11, b01, b11, out, 1, t)


def stretch_stencils(uv, faces, inverse_edges, weights, out):
    """Projected Newton stencils of the stretch energy's terms ``q + μ s``, see :func:`_stencils`."""
    q, s = stretch_sums(uv, faces, inverse_edges, weights, False)
    _stencils(uv, faces, inverse_edges, weights, 0, q / max(s, 1e-300), out)


def symmetric_stencils(uv, faces, inverse_edges, weights, out):
    """Projected Newton stencils of the symmetric Dirichlet energy's terms."""
    _stencils(uv, faces, inverse_edges, weights, 1, 0.0, out)


@compiled(inline="always")
def edge(points, origin, to):
    # points[to] - points[origin] of (n, 3) points, as an (x, y, z) tuple;
    # edge, cross, norm and dot serve every compiled loop over 3D triangles.
    return (points[to, 0] - points[origin, 0], points[to, 1] - points[origin, 1],
            points[to, 2] - points[origin, 2])


@compiled(inline="always")
def cross(a, b):
    # np.cross's terms.
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


@compiled(inline="always")
def norm(a):
    # Summed as np.linalg.norm(axis=1) sums.
    return np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@compiled(inline="always")
def dot(a, b):
    # (x + z) + y: the order of the einsum the numpy frames used.
    return a[0] * b[0] + a[2] * b[2] + a[1] * b[1]


@compiled()
def reference_frames(vertices, faces, inverse_edges, area):
    """Each triangle's ``E⁻¹`` (4, m) and 3D area (m,), see :class:`hlle_uv.refine.Reference`.

    ``E = [[l1, e2·x], [0, e2·y]]`` in the frame ``x`` along the first edge,
    ``y = n × x``; a triangle with a zero edge or area gets the identity and
    no area.  ``vertices`` is (n, 3) float64.
    """
    for t in range(faces.shape[0]):
        a = faces[t, 0]
        e1 = edge(vertices, a, faces[t, 1])
        e2 = edge(vertices, a, faces[t, 2])
        l1 = norm(e1)
        normal = cross(e1, e2)
        twice_area = norm(normal)
        if l1 > 0.0 and twice_area > 0.0:
            x = (e1[0] / l1, e1[1] / l1, e1[2] / l1)
            y = cross((normal[0] / twice_area, normal[1] / twice_area, normal[2] / twice_area), x)
            e00, e01, e11 = l1, dot(e2, x), dot(e2, y)
            area[t] = 0.5 * twice_area
        else:
            e00, e01, e11 = 1.0, 0.0, 1.0
            area[t] = 0.0
        inverse_edges[0, t] = 1.0 / e00
        inverse_edges[1, t] = -e01 / (e00 * e11)
        inverse_edges[2, t] = 0.0
        inverse_edges[3, t] = 1.0 / e11


@compiled()
def cotangents(vertices, faces, out):
    """Cotangent of every face's angle at each corner into ``out``, (m, 3)."""
    for t in range(faces.shape[0]):
        for k in range(3):
            o = faces[t, k]
            a = edge(vertices, o, faces[t, (k + 1) % 3])
            b = edge(vertices, o, faces[t, (k + 2) % 3])
            out[t, k] = dot(a, b) / max(norm(cross(a, b)), 1e-300)


@compiled()
def determinants(uv, faces, inverse_edges, out):
    """``det J`` of every triangle into ``out``, (m,): ``j00 j11 - j01 j10``,
    the numbers of the whole-array Jacobians (a test compares them)."""
    for t in range(faces.shape[0]):
        j00, j01, j10, j11 = _jacobian(uv, inverse_edges, faces[t, 0], faces[t, 1], faces[t, 2], t)
        out[t] = j00 * j11 - j01 * j10


@compiled()
def edge_metric_equations(coords, vertices, edges):
    """Normal equations of the isometric metric fit, see
    :func:`hlle_uv.normalize.isometric_linear_fit`.

    Each edge of nonzero 3D length ``L`` contributes the row
    ``(dx², 2 dx dy, dy²) / L²`` of the layout's edge ``d``, with right-hand
    side 1.  Returns the (3, 3) Gram matrix and the (3,) sum of the rows.
    """
    gram = np.zeros((3, 3))
    rhs = np.zeros(3)
    row = np.empty(3)
    for e in range(edges.shape[0]):
        a, b = edges[e, 0], edges[e, 1]
        length2 = 0.0
        for k in range(3):
            diff = vertices[a, k] - vertices[b, k]
            length2 += diff * diff
        if not length2 > 0.0:
            continue
        dx, dy = coords[a, 0] - coords[b, 0], coords[a, 1] - coords[b, 1]
        row[0], row[1], row[2] = dx * dx / length2, 2.0 * dx * dy / length2, dy * dy / length2
        for i in range(3):
            rhs[i] += row[i]
            for j in range(3):
                gram[i, j] += row[i] * row[j]
    return gram, rhs


@compiled()
def gauss_seidel(indptr, indices, data, x, b, forward):
    """One Gauss-Seidel sweep of the CSR matrix over ``x`` in place, rows
    ascending (``forward``) or descending: pyamg's ``amg_core.gauss_seidel``,
    the same arithmetic in the same order, without the interpreter lock."""
    n = x.shape[0]
    start, stop, step = (0, n, 1) if forward else (n - 1, -1, -1)
    for i in range(start, stop, step):
        rest = 0.0
        diag = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            if j == i:
                diag = data[k]
            else:
                rest += data[k] * x[j]
        if diag != 0.0:
            x[i] = (b[i] - rest) / diag


@compiled()
def multiply_add(indptr, indices, data, x, out, sign):
    """``out += sign · A x`` for the CSR matrix ``A`` and ``sign`` ±1.

    Each row's product is summed from zero first, as scipy's ``A @ x`` is,
    so ``out = b; multiply_add(..., -1.0)`` gives ``b - A @ x`` to the bit.
    """
    for i in range(out.shape[0]):
        total = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            total += data[k] * x[indices[k]]
        out[i] += sign * total
