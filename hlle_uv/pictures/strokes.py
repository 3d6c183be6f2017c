"""The strokes of a UV plot: its wireframe, and its boundaries and seams.

A line is drawn as the pixels along it, one sample per pixel of length
(:func:`_line_pixels`), thickened by a disk where it must stand out
(:func:`dilate`), straight into the plot's canvas.
"""

from __future__ import annotations

import numpy as np

EDGE_RGB = np.array([35.0, 35.0, 40.0], dtype=np.float32)
BOUNDARY_RGB = np.array([0.0, 0.0, 0.0], dtype=np.float32)

# The wireframe is drawn while the median edge is at least this many
# output pixels long; shorter edges would just grey the picture out.
_MIN_EDGE_PIXELS = 6.0


def draw_wireframe(flat, screen, ss, res, wireframe):
    """Blend every triangle's edges into the canvas, if they are long enough to tell apart.

    Parameters
    ----------
    flat : (res * res, 3) float32
        The canvas, row after row; blended in place.
    screen : (m, 3, 2) float64
        Corner positions in pixels (x right, y down).
    ss : int
        Pixels per output pixel (supersampling).
    res : int
        Pixels per side of the canvas.
    wireframe : "auto" or bool
        As for :func:`hlle_uv.pictures.uvplot.uv_plot`.
    """
    m = len(screen)
    # Wireframe: each edge once per face (shared edges twice, harmless).
    # The median of a strided subset is plenty to decide on a wireframe.
    step = max(m // 20_000, 1)
    sub = screen[::step]
    median_edge = float(np.median(np.linalg.norm(sub[:, [1, 2, 0]] - sub, axis=2))) / ss if m else 0.0
    draw_wire = (median_edge >= _MIN_EDGE_PIXELS) if wireframe == "auto" else bool(wireframe)
    if draw_wire:
        segs = np.stack([screen, screen[:, [1, 2, 0]]], axis=2).reshape(-1, 2, 2)
        pix = np.unique(_line_pixels(segs, res, res))
        # Lighter lines for denser meshes keep the fill readable.
        alpha = float(np.clip(0.25 + 0.05 * median_edge, 0.3, 0.75))
        flat[pix] = (1 - alpha) * flat[pix] + alpha * EDGE_RGB


def boundary_segments(faces, uv, tuv):
    """UV endpoints of the edges drawn thick: the boundary and, for per-corner UVs, the seams.

    Parameters
    ----------
    faces : (m, 3) int64
    uv : (n, 2) or (m, 3, 2) float
        The UVs as given.
    tuv : (m, 3, 2) float64
        The same per corner.

    Returns
    -------
    (b, 2, 2) float64
    """
    if np.asarray(uv).ndim == 3:
        return _uv_boundary(faces, tuv)
    return _boundary_from_vertex_uv(faces, np.asarray(uv, dtype=np.float64))


def draw_boundary(flat, segments, n_faces, ss, res):
    """Paint the boundary (and seam) segments thick over the canvas.

    Parameters
    ----------
    flat : (res * res, 3) float32
        The canvas, row after row; painted in place.
    segments : (b, 2, 2) float
        Endpoints in pixels.
    n_faces : int
        Triangles of the map: the lines are thinner on a large one.
    ss, res : int
        As for :func:`draw_wireframe`.
    """
    bpix = _line_pixels(segments, res, res)
    thick = 1.0 * ss if n_faces <= 20_000 else 0.6 * ss
    flat[dilate(np.unique(bpix), thick, res, res)] = BOUNDARY_RGB


def _single_edges(a, b):
    """Mask of edges ``(a[i], b[i])`` that occur once, in either direction.

    Parameters
    ----------
    a, b : (e,) int64
        Endpoint ids, all below 2**31.

    Returns
    -------
    (e,) bool
    """
    lo = np.minimum(a, b)
    hi = np.maximum(a, b)
    # One int64 per undirected edge: a 1-D sort is several times faster
    # than np.unique over rows.
    key = lo * (int(hi.max(initial=0)) + 1) + hi
    order = np.argsort(key, kind="stable")
    k = key[order]
    same_prev = np.zeros(len(k), dtype=bool)
    same_prev[1:] = k[1:] == k[:-1]
    same_next = np.zeros(len(k), dtype=bool)
    same_next[:-1] = same_prev[1:]
    single = np.empty(len(k), dtype=bool)
    single[order] = ~(same_prev | same_next)
    return single


def _uv_boundary(faces, tuv):
    """Edges to draw thick: the mesh boundary and, for cut maps, the seams.

    An edge is a seam or boundary edge when no other face has the same
    edge with the same two UVs.

    Parameters
    ----------
    faces : (m, 3) int
    tuv : (m, 3, 2) float

    Returns
    -------
    (b, 2, 2) float64
        UV endpoints.
    """
    m = len(faces)
    if m == 0:
        return np.zeros((0, 2, 2))
    # Corner ids: vertex index plus exact UV, so corners of one vertex with
    # different UVs (the two sides of a seam) are different corners.
    flat_uv = np.ascontiguousarray(tuv.reshape(-1, 2))
    bits = flat_uv.view(np.int64)
    vid = faces.reshape(-1)
    order = np.lexsort((bits[:, 1], bits[:, 0], vid))
    new = np.ones(len(order), dtype=bool)
    new[1:] = ((vid[order][1:] != vid[order][:-1])
               | np.any(bits[order][1:] != bits[order][:-1], axis=1))
    cid = np.empty(len(order), dtype=np.int64)
    cid[order] = np.cumsum(new) - 1
    cid = cid.reshape(m, 3)
    a = np.concatenate([cid[:, 0], cid[:, 1], cid[:, 2]])
    b = np.concatenate([cid[:, 1], cid[:, 2], cid[:, 0]])
    ends = np.stack([np.concatenate([tuv[:, 0], tuv[:, 1], tuv[:, 2]]),
                     np.concatenate([tuv[:, 1], tuv[:, 2], tuv[:, 0]])], axis=1)
    return ends[_single_edges(a, b)]


def _boundary_from_vertex_uv(faces, uv):
    a = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2]])
    b = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    single = _single_edges(a, b)
    return np.stack([uv[a[single]], uv[b[single]]], axis=1)


def _line_pixels(segments, width, height):
    """Pixels along segments, one sample per pixel of length (DDA).

    Parameters
    ----------
    segments : (e, 2, 2) float
        Endpoints in pixel coordinates (x right, y down).

    Returns
    -------
    (k,) int64
        Flat pixel indices ``row * width + col`` inside the image.
    """
    if len(segments) == 0:
        return np.zeros(0, dtype=np.int64)
    d = segments[:, 1] - segments[:, 0]
    n = np.ceil(np.abs(d).max(axis=1)).astype(np.int64) + 1
    seg = np.repeat(np.arange(len(segments)), n)
    t = (np.arange(len(seg)) - np.repeat(np.cumsum(n) - n, n)) / np.maximum(n[seg] - 1, 1)
    p = segments[seg, 0] + t[:, None] * d[seg]
    col = np.floor(p[:, 0]).astype(np.int64)
    row = np.floor(p[:, 1]).astype(np.int64)
    ok = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    return row[ok] * width + col[ok]


def dilate(pixels, radius, width, height):
    """Flat pixel indices grown by a disk of ``radius`` pixels."""
    if radius <= 0 or len(pixels) == 0:
        return pixels
    r = int(np.ceil(radius))
    dy, dx = np.mgrid[-r:r + 1, -r:r + 1]
    disk = (dx * dx + dy * dy) <= radius * radius + 0.25
    dx, dy = dx[disk], dy[disk]
    row = pixels // width
    col = pixels % width
    rr = (row[:, None] + dy[None, :]).reshape(-1)
    cc = (col[:, None] + dx[None, :]).reshape(-1)
    ok = (rr >= 0) & (rr < height) & (cc >= 0) & (cc < width)
    return np.unique(rr[ok] * width + cc[ok])
