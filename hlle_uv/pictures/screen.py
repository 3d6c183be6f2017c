"""Triangles on a pixel screen: the one each pixel shows, and where in it.

The rasterizer of the pictures (:mod:`hlle_uv.pictures.render`,
:mod:`hlle_uv.pictures.uvplot`): vectorized numpy, blocks of whole
triangles at a time, a z-buffer or painter's order.

Screen convention
-----------------
Pixel ``(row r, column c)`` covers ``[c, c+1) x [r, r+1)`` in screen
coordinates, x to the right and y **down**; its centre is
``(c + 0.5, r + 0.5)``.  A triangle covers a pixel when the centre lies
inside it or on its edges (shared edges are covered by both triangles and
the depth test or the draw order decides), so a tessellation leaves no
cracks however small its triangles are.  (The coverage raster of the
metrics, :mod:`hlle_uv.pictures.raster`, counts every triangle over a
texel instead, so it takes a half-open rule: a shared edge must not count
twice.)
"""

from __future__ import annotations

import numpy as np

#: Candidate (triangle, pixel) pairs per block; bounds the peak memory at
#: roughly 100 bytes per candidate.
_CANDIDATES_PER_CHUNK = 1 << 21


def rasterize(screen, depth, width, height):
    """Visible triangle per pixel, with a z-buffer.

    Parameters
    ----------
    screen : (m, 3, 2) float
        Corner positions in pixels (x right, y down; see the module
        docstring).
    depth : (m, 3) float or None
        Per-corner depth, interpolated linearly in screen space; the
        smallest wins.  ``None`` draws in order instead: where triangles
        overlap, the one with the larger index is kept (painter's order).
    width, height : int

    Returns
    -------
    face : (height, width) int64
        Index of the triangle seen at each pixel, ``-1`` where none is.
    """
    screen = np.asarray(screen, dtype=np.float64)
    m = len(screen)
    face = np.full(width * height, -1, dtype=np.int64)
    if m == 0:
        return face.reshape(height, width)
    # Edge functions w_k(p) = a_k px + b_k py + c_k, normalised by twice the
    # signed area so that w_k is the barycentric weight of corner k: the
    # weights of a pixel are then a few multiply-adds, whatever the
    # triangle's orientation.
    coef = _edge_coefficients(screen)
    a0, b0, c0, a1, b1, c1 = coef
    ok = np.all(np.isfinite(screen), axis=(1, 2)) & ((a0 != 0) | (b0 != 0) | (a1 != 0) | (b1 != 0))
    col0, row0, nx, ny = _pixel_boxes(screen, ok, width, height)

    if depth is not None:
        da, db, dc = _depth_planes(np.asarray(depth, dtype=np.float64), coef)
        zbuf = np.full(width * height, np.inf)

    for tri, cx, cy in _candidates(col0, row0, nx, ny):
        px = cx + 0.5
        py = cy + 0.5
        w0 = a0[tri] * px + b0[tri] * py + c0[tri]
        w1 = a1[tri] * px + b1[tri] * py + c1[tri]
        # A little slack keeps centres exactly on a shared edge inside both.
        eps = -1e-9
        inside = (w0 >= eps) & (w1 >= eps) & (1.0 - w0 - w1 >= eps)
        tri = tri[inside]
        pix = (cy[inside] * width + cx[inside]).astype(np.int64)
        if depth is None:
            # Fancy assignment keeps the last write: larger indices win.
            face[pix] = tri
            continue
        z = da[tri] * px[inside] + db[tri] * py[inside] + dc[tri]
        np.minimum.at(zbuf, pix, z)
        # zbuf only decreases, so a candidate that ties the current minimum
        # is correct now and is overwritten if a later block comes closer.
        win = z <= zbuf[pix]
        face[pix[win]] = tri[win]
    return face.reshape(height, width)


def _pixel_boxes(screen, ok, width, height):
    """The pixels whose centres each triangle's bounding box holds, clipped to the image.

    Parameters
    ----------
    screen : (m, 3, 2) float64
    ok : (m,) bool
        Triangles to draw; the others get no pixels.
    width, height : int

    Returns
    -------
    col0, row0 : (m,) float64
        First column and row.
    nx, ny : (m,) int64
        Columns and rows (0 for a triangle off the image or not ``ok``).
    """
    x, y = screen[:, :, 0], screen[:, :, 1]
    # Pixel columns whose centre c + 0.5 lies in [xmin, xmax].
    col0 = np.ceil(x.min(axis=1) - 0.5)
    col1 = np.floor(x.max(axis=1) - 0.5)
    row0 = np.ceil(y.min(axis=1) - 0.5)
    row1 = np.floor(y.max(axis=1) - 0.5)
    ok = ok & (col1 >= 0) & (col0 <= width - 1) & (row1 >= 0) & (row0 <= height - 1)
    col0 = np.clip(col0, 0, width - 1)
    col1 = np.clip(col1, 0, width - 1)
    row0 = np.clip(row0, 0, height - 1)
    row1 = np.clip(row1, 0, height - 1)
    nx = np.where(ok, col1 - col0 + 1, 0).astype(np.int64)
    ny = np.where(ok, row1 - row0 + 1, 0).astype(np.int64)
    nx[nx < 0] = 0
    ny[ny < 0] = 0
    return col0, row0, nx, ny


def _depth_planes(depth, coef):
    """Depth as a plane in screen space, ``d = da x + db y + dc``, per triangle.

    Parameters
    ----------
    depth : (m, 3) float64
        Per-corner depth.
    coef : (6, m) float64
        :func:`_edge_coefficients` of the triangles.

    Returns
    -------
    da, db, dc : (m,) float64
    """
    a0, b0, c0, a1, b1, c1 = coef
    d0, d1, d2 = depth[:, 0], depth[:, 1], depth[:, 2]
    # d = w0 d0 + w1 d1 + w2 d2, with w2 = 1 - w0 - w1.
    da = a0 * (d0 - d2) + a1 * (d1 - d2)
    db = b0 * (d0 - d2) + b1 * (d1 - d2)
    dc = c0 * (d0 - d2) + c1 * (d1 - d2) + d2
    return da, db, dc


def _candidates(col0, row0, nx, ny):
    """Every (triangle, pixel) pair of the triangles' boxes, a block at a time.

    Blocks of whole triangles with a bounded number of candidate pixels
    (one huge triangle may form a block of its own), in triangle order.

    Parameters
    ----------
    col0, row0, nx, ny : (m,)
        As :func:`_pixel_boxes` returns them.

    Yields
    ------
    tri : (k,) int64
        Triangle of each candidate.
    cx, cy : (k,) float64
        Its pixel's column and row.
    """
    m = len(nx)
    count = nx * ny
    ends = np.cumsum(count)
    lo = 0
    while lo < m:
        base = ends[lo - 1] if lo else 0
        hi = int(np.searchsorted(ends, base + _CANDIDATES_PER_CHUNK, side="right"))
        hi = max(hi, lo + 1)
        ids = np.arange(lo, hi)
        lo = hi
        k = count[ids]
        ids = ids[k > 0]
        k = k[k > 0]
        if len(ids) == 0:
            continue
        tri = np.repeat(ids, k)
        local = np.arange(len(tri)) - np.repeat(np.cumsum(k) - k, k)
        yield tri, col0[tri] + local % nx[tri], row0[tri] + local // nx[tri]


def _edge_coefficients(screen):
    """Per-triangle barycentric planes: w_k(x, y) = a_k x + b_k y + c_k.

    Parameters
    ----------
    screen : (m, 3, 2) float

    Returns
    -------
    (6, m) float64
        ``a0, b0, c0, a1, b1, c1`` (``w2 = 1 - w0 - w1``); zero for
        degenerate triangles.
    """
    x, y = screen[:, :, 0], screen[:, :, 1]
    x0, x1, x2 = x[:, 0], x[:, 1], x[:, 2]
    y0, y1, y2 = y[:, 0], y[:, 1], y[:, 2]
    area2 = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    ok = np.isfinite(area2) & (np.abs(area2) > 1e-12)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(ok, 1.0 / area2, 0.0)
    return np.stack([(y1 - y2) * inv, (x2 - x1) * inv, (x1 * y2 - x2 * y1) * inv,
                     (y2 - y0) * inv, (x0 - x2) * inv, (x2 * y0 - x0 * y2) * inv])


def barycentric(screen, face, rows, cols):
    """Screen-space barycentric weights of pixel centres in their triangle.

    Parameters
    ----------
    screen : (m, 3, 2) float
        As for :func:`rasterize`.
    face : (k,) int
        Triangle of each pixel.
    rows, cols : (k,) int
        The pixels.

    Returns
    -------
    (k, 3) float64
        Weights summing to one (clipped to ``[0, 1]``: a centre on a shared
        edge may lie a rounding error outside).
    """
    coef = _edge_coefficients(np.asarray(screen, dtype=np.float64))[:, face]
    px = cols + 0.5
    py = rows + 0.5
    w = np.empty((len(face), 3))
    w[:, 0] = coef[0] * px + coef[1] * py + coef[2]
    w[:, 1] = coef[3] * px + coef[4] * py + coef[5]
    np.clip(w[:, :2], 0.0, 1.0, out=w[:, :2])
    w[:, 2] = np.maximum(1.0 - w[:, 0] - w[:, 1], 0.0)
    w /= w.sum(axis=1, keepdims=True)
    return w
