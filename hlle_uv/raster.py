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
rows, so a million tiny triangles and a few huge ones are both cheap; it
is one compiled loop over the triangles (:mod:`hlle_uv.kernels`), with no
temporary per triangle.
"""

from __future__ import annotations

import math

import numpy as np

from .kernels import compiled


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
    width = res + 1  # one extra column catches spans ending at the border
    diff = np.zeros(res * width, dtype=np.int32)
    _add_spans(np.ascontiguousarray(tri), res, diff)
    counts = np.cumsum(diff.reshape(res, width), axis=1, dtype=np.int32)
    return np.ascontiguousarray(counts[:, :res])


@compiled(inline="always")
def _canonical_edge(xa, ya, xb, yb):
    # Edge a-b, lower endpoint first: (x0, y0, y1, slope).  A horizontal
    # edge is never active (its half-open row range is empty); a zero slope
    # keeps it finite.
    if yb < ya:
        xa, ya, xb, yb = xb, yb, xa, ya
    dy = yb - ya
    return xa, ya, yb, (xb - xa) / dy if dy > 0 else 0.0


@compiled(inline="always")
def _cross(edge, rowf, left, right):
    # Where the centre line y = rowf crosses the edge, if it does, widens
    # the span [left, right).
    x0, y0, y1, slope = edge
    if y0 <= rowf and rowf < y1:
        xs = x0 + (rowf - y0) * slope
        return min(left, xs), max(right, xs)
    return left, right


@compiled(inline="always")
def _texel_index(x, res):
    # ceil(x) clipped to [0, res], also for x = ±inf; 0 for a NaN (from an
    # overflowing slope), which must never become an index.
    if x >= res:
        return res
    if x > 0.0:
        return int(math.ceil(x))
    return 0


@compiled()
def _add_spans(tri, res, diff):
    # Each triangle's rows, each row one span [c0, c1) added to ``diff``
    # (res rows of res + 1 columns) as +1 at c0 and -1 at c1.  One loop,
    # not numpy passes per row offset as before: those took 0.17 s on
    # Igea's 255k triangles, this about 0.03 s, with the same arithmetic.
    width = res + 1
    for t in range(tri.shape[0]):
        # Texel space: the centre of texel (i, j) sits at integer (x, y) =
        # (j, i).  Each corner is converted on its own, so corners shared
        # by adjacent triangles stay bit-identical.
        x0, y0 = tri[t, 0, 0] * res - 0.5, tri[t, 0, 1] * res - 0.5
        x1, y1 = tri[t, 1, 0] * res - 0.5, tri[t, 1, 1] * res - 0.5
        x2, y2 = tri[t, 2, 0] * res - 0.5, tri[t, 2, 1] * res - 0.5
        if not (math.isfinite(x0) and math.isfinite(y0) and math.isfinite(x1)
                and math.isfinite(y1) and math.isfinite(x2) and math.isfinite(y2)):
            continue
        # Rows whose centre line y = i satisfies ymin <= i < ymax.
        row0 = _texel_index(min(min(y0, y1), y2), res)
        row1 = _texel_index(max(max(y0, y1), y2), res)
        if row1 <= row0:
            continue
        e0 = _canonical_edge(x0, y0, x1, y1)
        e1 = _canonical_edge(x1, y1, x2, y2)
        e2 = _canonical_edge(x2, y2, x0, y0)
        for row in range(row0, row1):
            rowf = float(row)
            left, right = _cross(e0, rowf, math.inf, -math.inf)
            left, right = _cross(e1, rowf, left, right)
            left, right = _cross(e2, rowf, left, right)
            # Centre j is in when left <= j < right.
            c0 = _texel_index(left, res)
            c1 = _texel_index(right, res)
            if c1 > c0:
                diff[row * width + c0] += 1
                diff[row * width + c1] -= 1
