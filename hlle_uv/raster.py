"""Vectorized scanline rasterization of UV triangles onto a texel grid.

Texel convention
----------------
The unit square ``[0, 1]^2`` is divided into ``res x res`` texels.  Texel
``[i, j]`` (row ``i``, column ``j``) is the square
``[j/res, (j+1)/res) x [i/res, (i+1)/res)`` in ``(u, v)``; its centre is
``((j + 0.5)/res, (i + 0.5)/res)``.  So ``counts[0, 0]`` is the
**bottom-left** texel at uv ``(0, 0)``, rows grow with ``v`` and columns
with ``u``.  Image files store the top row first: use ``np.flipud(counts)``
to draw a picture.

A texel is covered by a triangle when its centre lies inside the triangle,
with the usual half-open fill rule (a centre on a left or bottom edge is in,
on a right or top edge is out).  Edge intercepts are computed from the edge's
endpoints in a canonical order, so two triangles sharing an edge give
bit-identical intercepts: a tessellation covers each texel exactly once and
a shared edge never shows up as a spurious overlap.

The rasterizer works per (triangle, texel row) pair, not per texel: a row of
a triangle is one span ``[c0, c1)``, added to a difference array and
integrated with a cumulative sum.  Cost is linear in the number of covered
rows, so a million tiny triangles and a few huge ones are both cheap;
triangles are processed in blocks to bound memory.
"""

from __future__ import annotations

import numpy as np

#: Triangles processed per block; bounds the peak memory at roughly
#: 200 bytes per triangle of the block.
_TRIANGLES_PER_CHUNK = 1 << 20

# The three edges of a triangle as corner index pairs.
_EDGES = ((0, 1), (1, 2), (2, 0))


def coverage_counts(tri_uv, resolution):
    """Count, per texel, how many triangles cover its centre.

    Parameters
    ----------
    tri_uv : (m, 3, 2) float
        UV coordinates of the corners of each triangle.  Orientation does
        not matter (clockwise triangles are counted too).  Triangles with a
        non-finite coordinate are ignored; parts outside the unit square are
        clipped.
    resolution : int
        Texels per side, ``res``.

    Returns
    -------
    counts : (res, res) int32
        ``counts[i, j]`` is the number of triangles covering the centre of
        the texel in row ``i`` (``v``) and column ``j`` (``u``); ``[0, 0]``
        is the bottom-left texel (see the module docstring).
    """
    res = int(resolution)
    if res <= 0:
        raise ValueError(f"resolution must be positive, got {resolution!r}")
    tri = np.asarray(tri_uv, dtype=np.float64)
    if tri.ndim != 3 or tri.shape[1:] != (3, 2):
        raise ValueError(f"tri_uv must have shape (m, 3, 2), got {tri.shape}")
    tri = tri[np.all(np.isfinite(tri), axis=(1, 2))]

    # Texel space: the centre of texel (i, j) sits at integer (x, y) = (j, i).
    # Both coordinates are derived once per corner, so shared corners of
    # adjacent triangles stay bit-identical.  Each corner's coordinates are
    # a contiguous (m,) array: elementwise work and three-way minima run at
    # several times their speed on (m, 3) rows (a million triangles).
    pts = tri * res - 0.5
    x = [np.ascontiguousarray(pts[:, k, 0]) for k in range(3)]
    y = [np.ascontiguousarray(pts[:, k, 1]) for k in range(3)]
    del pts

    # Rows whose centre line y = i satisfies ymin <= i < ymax; triangles
    # that cover no row centre (most, on a fine mesh) go before any edge
    # is set up.
    row0 = np.clip(np.ceil(np.minimum(np.minimum(y[0], y[1]), y[2])), 0, res).astype(np.int64)
    row1 = np.clip(np.ceil(np.maximum(np.maximum(y[0], y[1]), y[2])), 0, res).astype(np.int64)
    nrows = np.maximum(row1 - row0, 0)
    keep = np.flatnonzero(nrows > 0)
    x, y = [c[keep] for c in x], [c[keep] for c in y]
    row0, nrows = row0[keep], nrows[keep]

    # Sorting by row count (descending) makes the triangles that still have
    # a row at offset r a prefix, so each row offset is one vectorized pass
    # over a slice: no per-span gathers, and the number of passes is the
    # tallest triangle's height (at most res).
    order = np.argsort(-nrows, kind="stable")
    x, y = [c[order] for c in x], [c[order] for c in y]
    row0, nrows = row0[order], nrows[order]
    neg_rows = -nrows

    # Canonical edges: lower endpoint first.  A horizontal edge is never
    # active (its half-open row range is empty).
    edges = []
    for a, b in _EDGES:
        swap = y[b] < y[a]
        ex0 = np.where(swap, x[b], x[a])
        ey0 = np.where(swap, y[b], y[a])
        ex1 = np.where(swap, x[a], x[b])
        ey1 = np.where(swap, y[a], y[b])
        dy = ey1 - ey0
        # Horizontal edges are never active; a zero slope keeps them finite.
        slope = np.divide(ex1 - ex0, dy, out=np.zeros_like(dy), where=dy > 0)
        edges.append((ex0, ey0, ey1, slope))
    del x, y

    width = res + 1  # one extra column catches spans ending at the border
    diff = np.zeros(res * width, dtype=np.int32)
    for lo in range(0, len(nrows), _TRIANGLES_PER_CHUNK):
        hi = min(lo + _TRIANGLES_PER_CHUNK, len(nrows))
        for r in range(int(nrows[lo])):
            # Triangles lo..m-1 have more than r rows.
            m = lo + int(np.searchsorted(neg_rows[lo:hi], -r, side="left"))
            row = row0[lo:m] + r
            rowf = row.astype(np.float64)
            left = right = None
            for ex0, ey0, ey1, slope in edges:
                a0 = ey0[lo:m]
                active = (a0 <= rowf) & (rowf < ey1[lo:m])
                xs = ex0[lo:m] + (rowf - a0) * slope[lo:m]
                lower = np.where(active, xs, np.inf)
                upper = np.where(active, xs, -np.inf)
                left = lower if left is None else np.minimum(left, lower)
                right = upper if right is None else np.maximum(right, upper)
            # Centre j is in when left <= j < right.
            c0 = np.clip(np.ceil(left), 0, res).astype(np.int64)
            c1 = np.clip(np.ceil(right), 0, res).astype(np.int64)
            ok = c1 > c0
            base = row[ok] * width
            # np.add.at rather than bincount: no dense res^2 temporary.
            np.add.at(diff, base + c0[ok], 1)
            np.add.at(diff, base + c1[ok], -1)
    counts = np.cumsum(diff.reshape(res, width), axis=1, dtype=np.int32)
    return np.ascontiguousarray(counts[:, :res])
