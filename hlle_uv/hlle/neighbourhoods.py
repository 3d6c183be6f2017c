"""Point neighbourhoods of the Hessian energy, and their tangent coordinates.

Every point of the energy has a neighbourhood: its 1-ring, grown ring by
ring where a quadratic fit on it would be unstable
(:func:`ring_neighbourhoods`).  A neighbourhood is placed in scale-free
coordinates of the tangent plane at its centre point
(:func:`tangent_coordinates`, :func:`tangent_frames`), which the fits of
:mod:`hlle_uv.hlle.estimators` start from; :class:`TangentCache` keeps
them from the conditioning test for the energy.

Neighbourhoods of one size are processed together (:func:`batches`), as
stacked arrays; there is no Python loop over points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from hlle_uv import _native as native
from hlle_uv import tolerances
from hlle_uv.geometry import topology

#: Neighbourhoods per stacked batch (:func:`batches`): large enough that
#: numpy's per-call overhead vanishes, small enough for the cache.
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

    The conditioning test (:func:`hlle_uv.hlle.estimators.poor_fits`) and the
    Hessian energy (:func:`hlle_uv.hlle.hessian.hessian_energy`) both start
    from every neighbourhood's tangent coordinates, one of the costlier
    steps of each.  Given one of these,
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
        """:func:`tangent_coordinates` of these neighbourhoods (no unbending), (g, k, 2).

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
        fresh = tangent_coordinates(points, centres[missing], idx[missing], normals)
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
        (see :func:`hlle_uv.hlle.estimators.fit_conditioning`).
        Neighbourhoods with fewer than ``min_size`` points always grow:
        boundary and low-valence points are the usual ones.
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


def batches(sizes):
    """``(size, positions)`` of equal-size neighbourhoods, at most ``_CHUNK`` at a time.

    By increasing size, and in order within a size.

    Parameters
    ----------
    sizes : (r,) int
        Neighbourhood sizes; ``positions`` index into them.
    """
    for size in np.unique(sizes):
        every = np.flatnonzero(sizes == size)
        for first in range(0, len(every), _CHUNK):
            yield int(size), every[first:first + _CHUNK]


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


_library = native.load("hessian")
_scatter_rows_loop = native.declare(
    _library, "scatter_rows", None, native.INDICES_OUT, native.INDICES, native.INDICES,
    native.INDICES, native.INDICES, native.INDICES, native.INT)
_frame_coordinates_loop = native.declare(
    _library, "frame_coordinates", None,
    native.REALS, native.INDICES, native.INDICES, native.INT, native.INT, native.REALS,
    native.REALS_OUT, native.REALS_OUT)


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


def cached_tangent_coordinates(points, centres, idx, normals, tangents=None, unbend=False):
    """:func:`tangent_coordinates`, from the cache ``tangents`` where it serves (no unbending)."""
    if tangents is not None and not unbend:
        return tangents.coordinates(points, centres, idx, normals)
    return tangent_coordinates(points, centres, idx, normals, unbend)


def tangent_coordinates(points, centres, idx, normals, unbend=False):
    """Scale-free tangent coordinates of stacked neighbourhoods, (g, k, 2).

    Measured from the centre point, in the tangent plane at the centre
    (``normals`` given) or in the least-squares plane of the neighbourhood;
    with ``unbend`` (and ``normals``), each neighbour at its arc length
    along the normal section instead of its projection (:func:`_unbend`).

    Parameters
    ----------
    points : (n, 3) float
    centres : (g,) int
        The point each neighbourhood belongs to.
    idx : (g, k) int
        Point indices of each neighbourhood.
    normals : (n, 3) float or None
    unbend : bool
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


#: numpy sums up to this many terms in one block of its pairwise summation
#: (``PW_BLOCKSIZE``): what :func:`_frame_coordinates` reproduces.
_PAIRWISE_BLOCK = 128


def _frame_coordinates(points, centres, idx, frames, out):
    """:func:`tangent_coordinates` with normals, no unbending, as one loop.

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
