"""From an HLLE embedding to a metric-correct layout in the unit square.

The paper's ``W = Vᵀ R^(-1/2)`` whitens the two coordinates, so a 3:1
strip comes out square and the scale is lost.  :func:`isometric_linear_fit`
instead finds the 2×2 linear map that makes the layout as close to
isometric as possible; :func:`orient_counter_clockwise`,
:func:`min_area_rectangle_rotation` and :func:`fit_unit_square` then place
it in texture space.
"""

from __future__ import annotations

import numpy as np

from hlle_uv import _native as native
from hlle_uv import tolerances
from hlle_uv._native import kernels
from hlle_uv.errors import SolverError


def isometric_linear_fit(coords, vertices, edges, faces=None):
    """The linear map that makes edge lengths match 3D edge lengths best.

    For the layout ``coords @ A`` an edge ``d = coords[i] - coords[j]`` has
    squared length ``d M dᵀ`` with ``M = A Aᵀ``, which is linear in the three
    entries of ``M``.  They are fitted by least squares on the relative
    error ``(d M dᵀ - L²) / L²`` over all mesh edges, and ``A`` is the
    symmetric square root of ``M``.  On a developable surface whose
    embedding is exact up to a linear map, the fit is exact.

    Parameters
    ----------
    coords : (n, 2) float
        Embedding coordinates (any linear image of the flat coordinates).
    vertices : (n, 3) float
    edges : (e, 2) int
    faces : (m, 3) int, optional
        Enables the fallback for folded embeddings, where the least-squares
        metric is not positive definite: the log-Euclidean mean of the
        per-triangle metrics of the majority-oriented triangles.

    Returns
    -------
    (2, 2) float64
        ``A``; the metric-correct layout is ``coords @ A``.
    """
    # The normal equations in one compiled pass over the edges, instead of
    # building the (e, 3) design matrix and solving it by least squares,
    # which costs far more on large meshes.  Its three columns are alike in
    # scale (relative squared lengths), so squaring its condition number
    # costs nothing visible.
    gram, rhs = kernels.edge_metric_equations(coords, vertices, edges)
    m, *_ = np.linalg.lstsq(gram, rhs, rcond=None)
    metric = np.array([[m[0], m[1]], [m[1], m[2]]])
    w, q = np.linalg.eigh(metric)
    if not np.all(np.isfinite(w)) or w[0] <= 1e-12 * max(abs(w[1]), 1e-300):
        # A folded embedding can make the least-squares metric indefinite;
        # the log-Euclidean mean of the per-triangle metrics is positive
        # definite by construction and tames the huge metrics of the
        # nearly collapsed triangles in folds.
        if faces is None:
            raise SolverError("the HLLE embedding is degenerate: no linear map makes it isometric")
        metric = _log_euclidean_metric(coords, vertices, faces)
        w, q = np.linalg.eigh(metric)
    return (q * np.sqrt(w)) @ q.T


def _log_euclidean_metric(coords, vertices, faces):
    """Area-weighted log-Euclidean mean of per-triangle metric tensors.

    For a triangle with embedding edges ``D`` (2×2, rows) and 3D edges ``E``
    (2×3), the surface metric in embedding coordinates is
    ``g = D⁻¹ E Eᵀ D⁻ᵀ``; a layout ``coords @ A`` is isometric on that
    triangle exactly when ``A Aᵀ = g``.
    """
    c = coords[faces]
    x = vertices[faces]
    d = np.stack([c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]], axis=1)  # (m, 2, 2)
    e = np.stack([x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]], axis=1)  # (m, 2, 3)
    det = d[:, 0, 0] * d[:, 1, 1] - d[:, 0, 1] * d[:, 1, 0]
    area3 = 0.5 * np.linalg.norm(np.cross(e[:, 0], e[:, 1]), axis=1)
    majority = np.sign(np.sum(area3 * np.sign(det))) or 1.0
    scale = np.median(np.abs(det[det != 0])) if np.any(det != 0) else 0.0
    good = (det * majority > 1e-9 * scale) & (area3 > 0)
    if not np.any(good):
        raise SolverError("the HLLE embedding is degenerate: every triangle collapsed")
    d, e, w = d[good], e[good], area3[good]
    gram = np.einsum("mid,mjd->mij", e, e)
    dinv = np.linalg.inv(d)
    g = dinv @ gram @ np.swapaxes(dinv, 1, 2)
    lam, vec = np.linalg.eigh(g)
    lam = np.maximum(lam, 1e-300)
    logs = np.einsum("mik,mk,mjk->mij", vec, np.log(lam), vec)
    mean_log = np.einsum("m,mij->ij", w, logs) / w.sum()
    lam, vec = np.linalg.eigh(mean_log)
    return (vec * np.exp(lam)) @ vec.T


def signed_areas(uv, faces):
    """Signed UV area of each triangle (positive = counter-clockwise).

    Parameters
    ----------
    uv : (n, 2) float
    faces : (m, 3) int

    Returns
    -------
    (m,) float64
    """
    # One compiled pass over the faces, the numbers 0.5 (u1 v2 - v1 u2)
    # would give over edge arrays, without building those arrays.
    uv = native.reals(uv)
    faces = native.vertex_indices(faces, len(uv))
    out = np.empty(len(faces))
    _signed_areas_loop(uv, faces, len(faces), out)
    return out


def orient_counter_clockwise(uv, faces, weights):
    """Mirror the layout if most of it (by weight) runs clockwise.

    With faces oriented consistently, counter-clockwise UV triangles mean
    the texture is seen unmirrored from the side the normals point to.

    Parameters
    ----------
    uv : (n, 2) float
    faces : (m, 3) int
    weights : (m,) float
        Usually the 3D triangle areas.

    Returns
    -------
    (n, 2) float64
    """
    if np.sum(weights * np.sign(signed_areas(uv, faces))) < 0:
        uv = uv * np.array([-1.0, 1.0])
    return uv


def convex_hull(points):
    """The corners of the convex hull of 2D points, counter-clockwise.

    Andrew's monotone chain, after the points strictly inside the octagon
    of the extremes in eight directions are dropped (Akl and Toussaint):
    on a layout of a million vertices a few thousand remain to be sorted.
    Points on a hull edge between two corners are not corners.  Written
    here rather than taken from ``scipy.spatial`` (Qhull), whose import
    alone is a noticeable part of a small mesh's run.

    Parameters
    ----------
    points : (n, 2) float

    Returns
    -------
    (h, 2) float64
        Fewer than 3 rows when the points are collinear, coincide or are
        not all finite.
    """
    points = native.reals(points)
    if len(points) < 3 or not np.isfinite(points).all():
        return points[:0]
    outside = points[_outside_octagon(points)]
    outside = outside[np.lexsort((outside[:, 1], outside[:, 0]))]
    return outside[_monotone_chain(outside)]


_native = native.load("normalize")
_signed_areas_loop = native.declare(_native, "signed_areas", None, native.REALS, native.INDICES,
                                    native.INT, native.REALS_OUT)
_outside_octagon_loop = native.declare(
    _native, "outside_octagon", None, native.REALS, native.INT, native.FLAGS_OUT)
_monotone_chain_loop = native.declare(
    _native, "monotone_chain", native.INT, native.REALS, native.INT, native.REAL,
    native.INDICES_OUT)


def _outside_octagon(points):
    """Mask of the points not strictly inside the octagon of the extremes.

    The octagon's corners are the first points reaching furthest in the
    eight directions at multiples of 45 degrees (x, x + y, y, y - x, ...,
    counter-clockwise); a point is inside when it is strictly left of each
    of the octagon's sides (sides between two directions that share an
    extreme are skipped).

    Parameters
    ----------
    points : (n, 2) float
        Finite.

    Returns
    -------
    keep : (n,) bool
    """
    points = native.reals(points)
    keep = np.empty(len(points), dtype=np.bool_)
    _outside_octagon_loop(points, len(points), keep)
    return keep


def _monotone_chain(points):
    """Hull corners of points sorted by (x, y), counter-clockwise from the first.

    Andrew's two sweeps (lower hull forward, upper hull backward), each
    popping the chain's last point while the turn to the new one is not to
    the left by more than ``tolerances.HULL_TURN_TOL`` times the product of
    the two edges' lengths: a turn within rounding of a straight line is
    none, as for Qhull, so the points of a turned grid's side are no
    corners.  The last point of each sweep starts the next.

    Parameters
    ----------
    points : (n, 2) float
        Sorted by x, then y.

    Returns
    -------
    (h,) int64
        Row indices of the corners, h <= 2n.
    """
    points = native.reals(points)
    chain = np.empty(2 * len(points), dtype=np.int64)
    size = _monotone_chain_loop(points, len(points), tolerances.HULL_TURN_TOL, chain)
    return chain[:size]


def min_area_rectangle_rotation(uv):
    """Rotation that aligns the layout with its minimum-area bounding box.

    Rotating calipers over the convex hull, vectorized over hull edges.  Of
    the equivalent rotations, the one that puts the longer side along ``u``
    and turns the layout least is chosen, so the result is deterministic.

    Parameters
    ----------
    uv : (n, 2) float

    Returns
    -------
    (2, 2) float64
        ``R`` such that ``uv @ R`` is axis-aligned to its best box.
    """
    hull = convex_hull(uv)
    if len(hull) < 3:
        return np.eye(2)
    edge = np.roll(hull, -1, axis=0) - hull
    angle = np.mod(np.arctan2(edge[:, 1], edge[:, 0]), np.pi / 2)
    angle = np.unique(np.round(angle, 12))
    cos, sin = np.cos(angle), np.sin(angle)
    # Hull points rotated by -angle, for every candidate at once.
    x = hull[:, 0][None, :] * cos[:, None] + hull[:, 1][None, :] * sin[:, None]
    y = -hull[:, 0][None, :] * sin[:, None] + hull[:, 1][None, :] * cos[:, None]
    width = x.max(axis=1) - x.min(axis=1)
    height = y.max(axis=1) - y.min(axis=1)
    area = width * height
    # Prefer the smallest rotation among (numerically) equal areas.
    best_area = area.min()
    tied = np.flatnonzero(area <= best_area * (1 + 1e-9))
    turn = np.minimum(angle[tied], np.pi / 2 - angle[tied])
    k = tied[np.argmin(turn)]
    theta = angle[k]
    if theta > np.pi / 4:
        theta -= np.pi / 2
        width_k, height_k = height[k], width[k]
    else:
        width_k, height_k = width[k], height[k]
    if height_k > width_k * (1 + 1e-9):
        theta += np.pi / 2
    c, s = np.cos(theta), np.sin(theta)
    # uv @ R rotates points by -theta.
    return np.array([[c, -s], [s, c]])


def fit_unit_square(uv, *, margin=tolerances.DEFAULT_MARGIN, aspect=1.0):
    """Scale and centre the layout inside ``[margin, 1 - margin]²`` of an image.

    The texture square stands for an image ``aspect`` times as wide as it
    is tall, so one texel is ``1/aspect`` as tall in ``v`` as it is wide in
    ``u``: ``v`` is scaled ``aspect`` times as much as ``u``, and each
    texel covers a square of the surface (Blender's "correct aspect").  A
    layout with its long side along ``u`` is turned a quarter when that
    lets it fill the image better (an image taller than wide).

    Parameters
    ----------
    uv : (n, 2) float
        Metric-correct layout (layout units are surface lengths).
    margin : float
        Fraction of the square left free on each side, ``0 <= margin < 0.5``.
    aspect : float
        Image width over height, > 0.

    Returns
    -------
    uv : (n, 2) float64
    scale : float
        ``u`` units per layout unit (the layout being metric-correct, this
        is ``u`` units per unit of surface length; ``v`` has ``aspect``
        times as many).
    """
    aspect = float(aspect)
    if not (np.isfinite(aspect) and aspect > 0):
        raise ValueError(f"aspect must be a positive number, got {aspect!r}")
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    extent = hi - lo
    if aspect != 1.0 and (max(extent[1], aspect * extent[0])
                          < max(extent[0], aspect * extent[1])):
        # A quarter turn counter-clockwise keeps the orientation.
        uv = uv @ np.array([[0.0, 1.0], [-1.0, 0.0]])
        lo, hi = uv.min(axis=0), uv.max(axis=0)
        extent = hi - lo
    size = float(max(extent[0], aspect * extent[1]))
    if not np.isfinite(size) or size <= 0:
        raise SolverError("the layout collapsed to a point")
    scale = (1.0 - 2.0 * margin) / size
    centre = 0.5 * (lo + hi)
    if aspect == 1.0:
        return (uv - centre) * scale + 0.5, scale
    return (uv - centre) * np.array([scale, scale * aspect]) + 0.5, scale


def similarity_align(uv, target, *, allow_reflection=False):
    """Best similarity transform of ``uv`` onto ``target`` (Procrustes).

    Parameters
    ----------
    uv, target : (n, 2) float
    allow_reflection : bool
        Permit a mirror image (used to measure shape error regardless of
        orientation).

    Returns
    -------
    (n, 2) float64
        ``uv`` rotated, uniformly scaled and translated onto ``target``.
    """
    mu, mt = uv.mean(axis=0), target.mean(axis=0)
    a, b = uv - mu, target - mt
    u, s, vt = np.linalg.svd(a.T @ b)
    d = np.ones(2)
    if not allow_reflection and np.linalg.det(u @ vt) < 0:
        d[-1] = -1.0
    rot = (u * d) @ vt
    scale = float(np.sum(s * d) / np.sum(a * a))
    return a @ rot * scale + mt
