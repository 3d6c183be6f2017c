"""The Hessian (HLLE) energy of a sampled surface, and its null space.

Donoho & Grimes (2003) estimate, for every point, a functional that maps
the values of a function on the point's neighbourhood to the Hessian of
that function in the neighbourhood's tangent coordinates.  Summing the
squared estimates over all neighbourhoods gives a sparse positive
semi-definite matrix ``H``; functions that are affine in isometric
coordinates of the surface have zero Hessian everywhere, so for a
developable surface the null space of ``H`` is spanned by the constant and
the two flat coordinates.

All neighbourhoods of one size are processed together (stacked
``np.linalg.svd`` and ``np.linalg.qr``, or Gram–Schmidt written out over
the stack); there is no Python loop over points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import qdldl
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from hlle_uv import tolerances
from hlle_uv import _native as native
from hlle_uv.geometry import topology
from hlle_uv.errors import SolverError

#: Neighbourhoods per stacked SVD/QR batch: large enough that numpy's
#: per-call overhead vanishes, small enough for the cache.
_CHUNK = 16_384


@dataclass(frozen=True)
class Neighbourhoods:
    """Point neighbourhoods in compressed-row form.

    Attributes
    ----------
    indptr : (n + 1,) int64
    indices : (indptr[-1],) int64
        ``indices[indptr[i]:indptr[i + 1]]`` are the points of the
        neighbourhood of point ``i``; point ``i`` itself is among them.
    """

    indptr: np.ndarray
    indices: np.ndarray

    @property
    def sizes(self) -> np.ndarray:
        return np.diff(self.indptr)

    def __len__(self) -> int:
        return len(self.indptr) - 1

    def members(self, centres, size):
        """Point indices of the neighbourhoods of ``centres``, all of ``size`` points, (g, size)."""
        return self.indices[self.indptr[centres][:, None] + np.arange(size)]


class TangentCache:
    """Tangent coordinates of neighbourhoods, kept for a later fit of the same ones.

    The conditioning test (:func:`poor_fits`) and the Hessian energy
    (:func:`hessian_energy`) both start from every neighbourhood's tangent
    coordinates, one of the costlier steps of each.  Given one of these,
    the test keeps what it computes and the energy takes it back wherever
    the neighbourhood is still the same, point for point; the rest it
    computes.  The coordinates of one neighbourhood do not depend on which
    others share its batch, so the energy is the same to the bit.

    Only for fits without ``unbend`` (the full-resolution energy); the
    energy empties it once its fits are done (a million vertices: 0.14 GB).

    Parameters
    ----------
    n : int
        Number of points.
    """

    def __init__(self, n):
        self._offset = np.full(n, -1, dtype=np.int64)
        self._size = np.zeros(n, dtype=np.int64)
        self._index = topology.index_dtype(n)
        self._members = np.empty(0, dtype=self._index)
        self._coords = np.empty((0, 2))
        self._used = 0

    def reserve(self, count):
        """Room for ``count`` neighbourhood points, allocated once: the first
        test rates every neighbourhood; what later ones rate (the few grown
        ones) is kept only while there is room, the rest the energy computes."""
        if len(self._members) == 0:
            self._members = np.empty(count, dtype=self._index)
            self._coords = np.empty((count, 2))

    def clear(self):
        """Free the kept coordinates (the cache is empty again)."""
        self._offset.fill(-1)
        self._size.fill(0)
        self._members = np.empty(0, dtype=self._index)
        self._coords = np.empty((0, 2))
        self._used = 0

    def coordinates(self, points, centres, idx, normals):
        """:func:`_tangent_coordinates` of these neighbourhoods (no unbending), (g, k, 2).

        Taken from the cache where the neighbourhood is unchanged, computed
        and kept where it is not.
        """
        g, k = idx.shape
        offset = self._offset[centres]
        known = (offset >= 0) & (self._size[centres] == k)
        at = None
        if known.any():
            at = np.where(known, offset, 0)[:, None] + np.arange(k)
            known &= np.all(self._members[at] == idx, axis=1)
        if known.all():
            return self._coords[at]
        missing = np.flatnonzero(~known)
        fresh = _tangent_coordinates(points, centres[missing], idx[missing], normals)
        self._store(centres[missing], idx[missing], fresh)
        if not known.any():
            return fresh
        t = np.empty((g, k, 2))
        t[known] = self._coords[at[known]]
        t[missing] = fresh
        return t

    def _store(self, centres, idx, t):
        g, k = idx.shape
        if self._used + g * k > len(self._members):
            # (no room: stale entries of these centres fail the membership test)
            return
        start = self._used
        self._offset[centres] = start + k * np.arange(g)
        self._size[centres] = k
        self._members[start:start + g * k] = idx.ravel()
        self._coords[start:start + g * k] = t.reshape(-1, 2)
        self._used += g * k


def ring_neighbourhoods(adjacency, *, needs_growth=None, boundary=None,
                        min_size=tolerances.MIN_NEIGHBOURHOOD, max_rings=4, points=None,
                        fill=None):
    """Each point plus its 1-ring, grown ring by ring where it is too poor.

    Parameters
    ----------
    adjacency : (n, n) sparse matrix
        Symmetric point adjacency (mesh edges, or the edges of a coarse
        sample graph).  The diagonal is ignored.
    needs_growth : callable, optional
        ``needs_growth(hoods, rows) -> (len(rows),) bool`` says which of the
        neighbourhoods ``rows`` are still too poor for a stable quadratic fit
        (see :func:`fit_conditioning`).  Neighbourhoods with fewer than
        ``min_size`` points always grow: boundary and low-valence points are
        the usual ones.
    boundary : (n,) bool, optional
        Points on the boundary always get at least their 2-ring: their
        1-ring is one-sided, so the fit there extrapolates.
    min_size : int
    max_rings : int
        Growth stops after this many rings even if still poor.
    points : (n, 3) float, optional
    fill : int, optional
        With ``points``: an interior point that grows only because its
        1-ring is too small (a low-valence vertex) gets the points of its
        next ring nearest to it, up to ``fill`` points in all, instead of
        the whole ring.  A valence-5 vertex then has 9 points instead of
        about 20, which keeps the Hessian's stencil compact on irregular
        meshes (face_26k: 44% of its vertices have valence 5).


    Returns
    -------
    Neighbourhoods
    """
    n = adjacency.shape[0]
    step = (sp.csr_matrix(adjacency, dtype=bool) + sp.identity(n, dtype=bool, format="csr")).tocsr()
    step.sort_indices()
    hood = step.copy()
    candidates = np.arange(n)
    for _ in range(max_rings - 1):
        current = Neighbourhoods(indptr=hood.indptr.astype(np.int64),
                                 indices=hood.indices.astype(np.int64))
        sizes = current.sizes
        grow = sizes[candidates] < min_size
        if boundary is not None and len(candidates) == n:
            grow |= boundary
        if needs_growth is not None:
            rest = candidates[~grow]
            if len(rest):
                grow[~grow] = needs_growth(current, rest)
        small = candidates[grow]
        if len(small) == 0:
            break
        # Grow only the rows that need it: sparse row-selection times the
        # one-ring operator gives the next ring of just those points.
        grown = (hood[small] @ step).tocsr()
        grown.sort_indices()
        if fill is not None and points is not None and len(candidates) == n:
            trim = sizes[small] < min_size
            if boundary is not None:
                trim &= ~boundary[small]
            grown = _nearest_of_ring(grown, hood[small], small, points, np.where(trim, fill, n))
        sizes = sizes.copy()
        sizes[small] = np.diff(grown.indptr)
        indptr = np.concatenate([[0], np.cumsum(sizes)])
        indices = np.empty(indptr[-1], dtype=np.int64)
        keep = np.ones(n, dtype=bool)
        keep[small] = False
        _scatter_rows(indices, indptr, np.flatnonzero(keep), hood.indptr, hood.indices)
        _scatter_rows(indices, indptr, small, grown.indptr, grown.indices,
                      src_rows=np.arange(len(small)))
        hood = sp.csr_matrix((np.ones(len(indices), dtype=bool), indices, indptr),
                             shape=(n, n))
        candidates = small
    return Neighbourhoods(indptr=hood.indptr.astype(np.int64),
                          indices=hood.indices.astype(np.int64))


def fit_conditioning(points, hoods, rows, *, normals=None):
    """How well each neighbourhood supports a quadratic fit.

    Returns the ratio of smallest to largest singular value of the
    scale-free design matrix ``[1, u, v, u², uv, v²]``.  Nearly collinear
    neighbourhoods (slivers along a boundary, a thin strip of points) give
    ratios near zero: their Hessian estimate would amplify whatever in the
    function is not quadratic.

    Parameters
    ----------
    points : (n, 3) float
    hoods : Neighbourhoods
    rows : (r,) int
        Which neighbourhoods to rate.
    normals : (n, 3) float, optional

    Returns
    -------
    (r,) float64
    """
    out = np.empty(len(rows))
    for size, sel in _batches(hoods.sizes[rows]):
        out[sel] = _conditioning(points, rows[sel], size, hoods, normals)
    return out


def poor_fits(points, hoods, rows, threshold, *, normals=None, tangents=None):
    """Which neighbourhoods have a :func:`fit_conditioning` below ``threshold``.

    The same answer as ``fit_conditioning(...) < threshold``, mostly without
    eigenvalues: the ratio is ``sqrt(λmin / λmax)`` of the 6×6 Gram matrix
    ``G = YᵀY``, and ``λmax ≤ ‖G‖_F``, so a Cholesky factorization of
    ``G - 2 threshold² ‖G‖_F I`` that succeeds proves the ratio is above
    ``threshold`` (the factor 2 leaves room for the factorization's
    rounding, far above it).  Only the neighbourhoods it cannot clear get
    ``eigvalsh``: most neighbourhoods are well conditioned, and their
    eigenvalues would be most of the test's cost.

    Parameters
    ----------
    points : (n, 3) float
    hoods : Neighbourhoods
    rows : (r,) int
    threshold : float
    normals : (n, 3) float, optional
    tangents : TangentCache, optional
        Keeps the neighbourhoods' tangent coordinates for the energy.

    Returns
    -------
    (r,) bool
    """
    out = np.empty(len(rows), dtype=bool)
    if tangents is not None:
        tangents.reserve(int(hoods.sizes[rows].sum()))
    for size, sel in _batches(hoods.sizes[rows]):
        centres = rows[sel]
        t = _coordinates(points, centres, hoods.members(centres, size), normals, tangents)
        cleared = np.empty(len(sel), dtype=bool)
        # Compiled: it rounds differently from fit_conditioning's einsum, by
        # some 1e-16 of ‖G‖, well inside the certificate's margin, so what it
        # clears has a ratio above threshold either way; what it cannot clear
        # is rated as before, from the same coordinates.
        _cleared_fits(t, float(threshold), cleared)
        poor = np.zeros(len(sel), dtype=bool)
        doubtful = np.flatnonzero(~cleared)
        if len(doubtful):
            poor[doubtful] = _ratio(_gram(_monomials(t[doubtful], 2))) < threshold
        out[sel] = poor
    return out


def _batches(sizes):
    """``(size, positions)`` of equal-size neighbourhoods, at most ``_CHUNK`` at a time.

    By increasing size, and in order within a size.
    """
    for size in np.unique(sizes):
        every = np.flatnonzero(sizes == size)
        for first in range(0, len(every), _CHUNK):
            yield int(size), every[first:first + _CHUNK]


def _conditioning(points, centres, size, hoods, normals):
    """:func:`fit_conditioning` of neighbourhoods of one size."""
    return _ratio(_gram(_fit_design(points, centres, size, hoods, normals)))


def _fit_design(points, centres, size, hoods, normals):
    """Quadratic design matrices ``Y`` of neighbourhoods of one size, (g, size, 6)."""
    idx = hoods.members(centres, size)
    return _monomials(_tangent_coordinates(points, centres, idx, normals), 2)


def _gram(y):
    """``YᵀY`` of a stack of design matrices, (g, 6, 6)."""
    return np.einsum("gki,gkj->gij", y, y)


def _ratio(gram):
    """Singular-value ratio of each Y from the eigenvalues of its Gram matrix.

    A third cheaper than stacked SVDs of the k×6 matrices, and the ratios
    of interest (down to MIN_FIT_CONDITIONING) are far above the round-off
    that squaring brings in.
    """
    ev = np.linalg.eigvalsh(gram)
    return np.sqrt(np.maximum(ev[:, 0], 0.0) / np.maximum(ev[:, -1], 1e-300))


def _nearest_of_ring(grown, previous, centres, points, target):
    """Keep each grown row's previous points plus its nearest new ones, ``target`` in all.

    Parameters
    ----------
    grown, previous : (k, n) sparse bool, CSR with sorted indices
        Neighbourhoods after and before growing by a ring.
    centres : (k,) int
        The point each row belongs to.
    points : (n, 3) float
    target : (k,) int
        Points to keep per row (at least the previous ones are kept).

    Returns
    -------
    (k, n) sparse bool CSR with sorted indices
    """
    k, n = grown.shape
    counts = np.diff(grown.indptr)
    rows = np.repeat(np.arange(k), counts)
    cols = grown.indices.astype(np.int64)
    old_keys = np.repeat(np.arange(k), np.diff(previous.indptr)) * n + previous.indices
    is_old = np.isin(rows * n + cols, old_keys)
    dist = np.linalg.norm(points[cols] - points[centres[rows]], axis=1)
    # Row-major, previous points first, then the new ones by distance.
    order = np.lexsort((np.where(is_old, -1.0, dist), rows))
    rank = np.arange(len(order)) - np.repeat(grown.indptr[:-1], counts)
    keep_count = np.maximum(target, np.diff(previous.indptr))
    keep = order[rank < keep_count[rows]]
    out = sp.csr_matrix((np.ones(len(keep), dtype=bool), (rows[keep], cols[keep])), shape=(k, n))
    out.sort_indices()
    return out


def _scatter_rows(dst, dst_indptr, dst_rows, src_indptr, src_indices, src_rows=None):
    """Copy CSR rows ``src_rows`` of a source into rows ``dst_rows`` of dst.

    One compiled pass: numpy's repeat, then a cumulative sum of steps,
    would be a noticeable part of the full-resolution energy, holding the
    interpreter lock for most of it.

    Parameters
    ----------
    dst : (nnz,) int64, written
    dst_indptr : (n + 1,) int
        Final row starts of ``dst``.
    dst_rows : (r,) int
    src_indptr, src_indices : the source's CSR arrays
    src_rows : (r,) int, optional
        Default ``dst_rows``.
    """
    if src_rows is None:
        src_rows = dst_rows
    dst_rows, src_rows = native.indices(dst_rows), native.indices(src_rows)
    if len(dst_rows) != len(src_rows):
        raise ValueError("as many source rows as destination rows are needed")
    _scatter_rows_loop(dst, native.indices(dst_indptr), dst_rows, native.indices(src_indptr),
                       native.indices(src_indices), src_rows, len(dst_rows))


def _coordinates(points, centres, idx, normals, tangents=None, unbend=False):
    """:func:`_tangent_coordinates`, from the cache ``tangents`` where it serves (no unbending)."""
    if tangents is not None and not unbend:
        return tangents.coordinates(points, centres, idx, normals)
    return _tangent_coordinates(points, centres, idx, normals, unbend)


def _tangent_coordinates(points, centres, idx, normals, unbend=False):
    """Scale-free tangent coordinates of stacked neighbourhoods, (g, k, 2).

    Measured from the centre point, in the tangent plane at the centre
    (``normals`` given) or in the least-squares plane of the neighbourhood.
    """
    if normals is not None and not unbend and idx.shape[1] <= _PAIRWISE_BLOCK:
        # One compiled pass, the same numbers (:func:`_frame_coordinates`).
        out = np.empty(idx.shape + (2,))
        _frame_coordinates(points, centres, idx, tangent_frames(normals[centres]), out)
        return out
    p = points[idx]  # (g, k, 3)
    rel = p - points[centres][:, None, :]
    if normals is None:
        mean = p.mean(axis=1, keepdims=True)
        _, _, vt = np.linalg.svd(p - mean, full_matrices=False)
        frame = vt[:, :2, :]  # (g, 2, 3)
        t = _in_frame(rel, frame)
    else:
        frame = tangent_frames(normals[centres])
        t = _in_frame(rel, frame)
        if unbend:
            t = _unbend(t, np.einsum("gkd,gd->gk", rel, normals[centres]))
    # Scale-free fit: the Hessian estimate must not depend on mesh units.
    scale = np.sqrt(np.mean(np.sum(t * t, axis=2), axis=1))
    scale[scale == 0] = 1.0
    return t / scale[:, None, None]


def _in_frame(rel, frame):
    """``einsum("gkd,gcd->gkc", rel, frame)``: (g, k, 3) offsets in (g, 2, 3) frames, (g, k, 2).

    Written out per frame axis on (g, k) slices, which runs at three times
    the speed of the einsum on these short axes.  The terms are added in
    the order the einsum adds them on the platforms tested, x and z first,
    so the numbers equal the einsum's.
    """
    x, y, z = rel[..., 0], rel[..., 1], rel[..., 2]
    t = np.empty(rel.shape[:2] + (frame.shape[1],))
    for c in range(frame.shape[1]):
        along = x * frame[:, c, 0][:, None]
        along += z * frame[:, c, 2][:, None]
        along += y * frame[:, c, 1][:, None]
        t[..., c] = along
    return t


def _unbend(t, height):
    """Stretch tangent projections to arc length along the normal section.

    A neighbour at chord ``c`` and height ``z`` above the tangent plane
    lies on the circle of curvature ``κ = 2z / c²`` through the centre,
    tangent to the plane; its arc length from the centre along that circle
    is ``2 asin(κc / 2) / κ``.  Placing the neighbour at that distance (in
    the projected direction) approximates geodesic polar coordinates, in
    which the flat coordinates of a developable surface are affine.  Plain
    projection shortens distances by ``O(κ² c³)``, and the quadratic fit
    reads that shortening as Hessian.

    Parameters
    ----------
    t : (g, k, 2) float
        Tangent-plane projections.
    height : (g, k) float
        Signed normal offsets.

    Returns
    -------
    (g, k, 2) float64
    """
    proj = np.sqrt(np.sum(t * t, axis=2))
    chord2 = proj * proj + height * height
    with np.errstate(divide="ignore", invalid="ignore"):
        half_angle_sine = np.abs(height) / np.sqrt(chord2)  # sin of half the arc angle
        arc = np.sqrt(chord2) * np.where(
            half_angle_sine > 1e-8,
            np.arcsin(np.clip(half_angle_sine, 0.0, 1.0)) / half_angle_sine,
            1.0 + half_angle_sine * half_angle_sine / 6.0,
        )
        factor = np.where(proj > 0, arc / proj, 1.0)
    return t * factor[..., None]


def _monomials(t, degree):
    """Fit basis in tangent coordinates ``t`` of shape (g, k, 2)."""
    u = t[..., 0]
    v = t[..., 1]
    cols = [np.ones_like(u), u, v, u * u, u * v, v * v]
    if degree >= 3:
        cols += [u * u * u, u * u * v, u * v * v, v * v * v]
    return np.stack(cols, axis=-1)


def local_hessian_estimators(points, centres, idx, *, normals=None, degree=2, unbend=False,
                             tangents=None):
    """Hessian estimators of a stack of equal-size neighbourhoods.

    Parameters
    ----------
    points : (n, 3) float
        All point positions.
    centres : (g,) int
        The point each neighbourhood belongs to.
    idx : (g, k) int
        Point indices of each neighbourhood.
    normals : (n, 3) float, optional
        Unit surface normals at the points.  When given, the tangent plane
        of a neighbourhood is the one at its centre point.  Without them it
        is the least-squares plane of the neighbourhood (an SVD, as in
        Donoho–Grimes); on a curved surface that plane is tilted by
        O(h / radius) wherever the neighbourhood is lopsided, which leaks the
        surface's own curvature into the Hessian of the flat coordinates.
    degree : {2, 3}
        2 is Donoho–Grimes: Gram–Schmidt of ``[1, u, v, u², uv, v²]`` and the
        last three orthonormal columns.  3 fits cubic terms too, so the
        quadratic coefficients estimate the Hessian at the centre point
        without the bias that surface curvature puts into the tangent
        projection (needs ``k >= 10``).
    unbend : bool
        With ``normals``, place neighbours at their arc length along the
        normal section instead of their projection (:func:`_unbend`).  It
        pays off on coarse samples, where neighbours are far apart compared
        to the curvature radius; on a fine 1-ring it only adds noise.
    tangents : TangentCache, optional
        Tangent coordinates the conditioning test computed (not with
        ``unbend``).

    Returns
    -------
    (g, 3, k) float64
        Row ``r`` of block ``j`` maps the values on ``idx[j]`` to one
        component of the Hessian.  Every block annihilates constants and
        functions affine in the tangent coordinates.
    """
    t = _coordinates(points, centres, idx, normals, tangents, unbend)
    if degree == 2:
        # Donoho–Grimes: the orthonormal quadratic directions.
        out = np.empty((t.shape[0], 3, t.shape[1]))
        _quadratic_directions(np.ascontiguousarray(t), out)
        return out
    y = _monomials(t, degree)
    q, r = np.linalg.qr(y)
    # Least-squares quadratic coefficients: rows 3..5 of R^-1 Q^T.
    coef = np.linalg.solve(r, np.swapaxes(q, 1, 2))[:, 3:6, :]
    # Frobenius weights of the Hessian (f_uu = 2c_uu, f_uv = c_uv, f_vv = 2c_vv),
    # normalised so each neighbourhood carries comparable weight.
    coef = coef * np.array([2.0, np.sqrt(2.0), 2.0])[None, :, None]
    norm = np.sqrt(np.sum(coef * coef, axis=(1, 2)))
    norm[norm == 0] = 1.0
    return coef / norm[:, None, None] * np.sqrt(3.0)


_library = native.load("hessian")
_scatter_rows_loop = native.declare(
    _library, "scatter_rows", None, native.INDICES_OUT, native.INDICES, native.INDICES,
    native.INDICES, native.INDICES, native.INDICES, native.INT)
_quadratic_directions_loop = native.declare(
    _library, "quadratic_directions", None,
    native.REALS, native.INT, native.INT, native.REALS_OUT, native.REALS_OUT)
_frame_coordinates_loop = native.declare(
    _library, "frame_coordinates", None,
    native.REALS, native.INDICES, native.INDICES, native.INT, native.INT, native.REALS,
    native.REALS_OUT, native.REALS_OUT)
_cleared_fits_loop = native.declare(
    _library, "cleared_fits", None,
    native.REALS, native.INT, native.INT, native.REAL, native.FLAGS_OUT)


def _quadratic_directions(t, out):
    """Last three columns of the Gram–Schmidt orthonormalization of each ``Y``.

    ``Y = [1, u, v, u², uv, v²]`` of the tangent coordinates ``t`` (as
    :func:`_monomials`).  Modified Gram–Schmidt in one compiled loop (a
    third of the time of numpy's stacked Householder QRs): each inner
    product adds its k terms in turn, so a neighbourhood's estimator does
    not depend on the others.
    Only the span of the three columns matters (``H`` sums their
    projector), and for design matrices no worse conditioned than
    MIN_FIT_CONDITIONING Gram–Schmidt stays orthogonal to near round-off.
    A column of zero length (coincident points) gives inf/nan.

    Parameters
    ----------
    t : (g, k, 2) float
    out : (g, 3, k) float64, C-ordered
        Written in place.
    """
    t = native.reals(t)
    g, k = t.shape[0], t.shape[1]
    _quadratic_directions_loop(t, g, k, out, np.empty((6, k)))


#: numpy sums up to this many terms in one block of its pairwise summation
#: (``PW_BLOCKSIZE``): what :func:`_frame_coordinates` reproduces.
_PAIRWISE_BLOCK = 128


def _frame_coordinates(points, centres, idx, frames, out):
    """:func:`_tangent_coordinates` with normals, no unbending, as one loop.

    Offsets from the centre in its frame, added as :func:`_in_frame` adds
    them (x and z first), scaled to unit root-mean-square with numpy's
    pairwise sum for the mean (for ``k <= _PAIRWISE_BLOCK``), so the numbers
    are the same to the bit (a test compares them); a scale of zero counts
    as 1.  One loop instead of numpy passes, which would hold the
    interpreter lock and take many times as long.

    Parameters
    ----------
    points : (n, 3) float
    centres : (g,) int
    idx : (g, k) int
    frames : (g, 2, 3) float
        Tangent frames at the centres (:func:`tangent_frames`).
    out : (g, k, 2) float64, C-ordered
        Written in place.
    """
    idx = native.indices(idx)
    g, k = idx.shape
    _frame_coordinates_loop(native.reals(points), native.indices(centres), idx, g, k,
                            native.reals(frames), out, np.empty(k))


def _cleared_fits(t, threshold, cleared):
    """The certificate of :func:`poor_fits` for each neighbourhood.

    Whether the Cholesky factorization of ``G - 2 threshold² ‖G‖_F I``
    succeeds, ``G = YᵀY`` the Gram matrix of the quadratic design ``Y`` of
    the tangent coordinates (its upper triangle, the neighbours added in
    turn).

    Parameters
    ----------
    t : (g, k, 2) float
    threshold : float
    cleared : (g,) bool, C-ordered
        Written in place.
    """
    t = native.reals(t)
    _cleared_fits_loop(t, t.shape[0], t.shape[1], threshold, cleared)


def tangent_frames(normals):
    """Two unit tangent vectors per normal, shape (g, 2, 3).

    The Hessian norm is invariant under rotations of the tangent basis, so
    any orthonormal pair will do; this one is smooth in the normal except
    near a fixed axis, and deterministic.
    """
    nrm = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    helper = np.zeros_like(nrm)
    least = np.argmin(np.abs(nrm), axis=1)
    helper[np.arange(len(nrm)), least] = 1.0
    e1 = np.cross(nrm, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(nrm, e1)
    return np.stack([e1, e2], axis=1)


def hessian_energy(points, hoods, *, normals=None, degree=2, unbend=False, tangents=None):
    """Assemble the global sparse Hessian energy matrix.

    Parameters
    ----------
    points : (n, 3) float
    hoods : Neighbourhoods
    normals : (n, 3) float, optional
        See :func:`local_hessian_estimators`.
    degree : {2, 3}
    unbend : bool
        See :func:`local_hessian_estimators`.  Neighbourhoods too small for
        a cubic fit fall back to the quadratic one.
    tangents : TangentCache, optional
        From :func:`poor_fits` on the same points and normals: its tangent
        coordinates are reused where a neighbourhood is unchanged.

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
    for size, centres in _batches(sizes):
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
            # ordering; H - σI is symmetric positive definite (σ < 0), and an
            # LDLᵀ factorization with approximate minimum degree (QDLDL)
            # takes a fraction of that (4,000 samples of beetle_20k: some
            # two thirds of SuperLU's time with a symmetric ordering, a
            # fifth of eigsh's own).
            shifted = sp.triu(h - shift * sp.identity(n, format="csc"), format="csc")
            ldl = qdldl.Solver(shifted, upper=True)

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
    u, s, _ = np.linalg.svd(centred, full_matrices=False)
    coords = u[:, :2]
    # Deterministic signs: the entry of largest magnitude is positive.
    pivot = np.argmax(np.abs(coords), axis=0)
    coords = coords * np.sign(coords[pivot, [0, 1]])
    return coords, evals
