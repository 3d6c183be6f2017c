"""Scanline rasterization of UV triangles onto a texel grid.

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
a shared edge never shows up as a spurious overlap.  (The pictures'
rasterizer, :func:`hlle_uv.pictures.screen.rasterize`, keeps one triangle
per pixel, so it takes edges as closed instead: there a centre covered
twice is harmless, and one covered by neither triangle would be a crack.)

The rasterizer works per (triangle, texel row) pair, not per texel: a row of
a triangle is one span ``[c0, c1)``, added to a difference array and
integrated with a cumulative sum.  Cost is linear in the number of covered
rows, so a million tiny triangles and a few huge ones are both cheap; it
is one compiled loop over the triangles (``hlle_uv/native/raster.c``), with
no temporary per triangle.
"""

from __future__ import annotations

import numpy as np

from hlle_uv import _native as native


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
    _add_spans(tri, res, diff)
    counts = np.cumsum(diff.reshape(res, width), axis=1, dtype=np.int32)
    return np.ascontiguousarray(counts[:, :res])


_add_spans_loop = native.declare(
    native.load("raster"), "add_spans", None,
    native.REALS, native.INT, native.INT, native.INDICES32_OUT)


def _add_spans(tri, res, diff):
    """Add each triangle's rows to ``diff``, each row one span [c0, c1) as
    +1 at c0 and -1 at c1.

    In texel space, where the centre of texel (i, j) sits at integer
    (x, y) = (j, i), a row i is one of a triangle's when ymin <= i < ymax,
    and its span holds the centres j with left <= j < right, left and right
    the least and greatest of the row's crossings with the triangle's
    edges.  An edge's crossing is computed from its endpoints in canonical
    order (lower first), so triangles sharing an edge find the same
    intercepts; Python's min and max keep a NaN crossing (from an
    overflowing slope) out of a span.  Triangles with a non-finite corner
    add nothing.

    Parameters
    ----------
    tri : (m, 3, 2) float64
        UV corners.
    res : int
        Texels per side.
    diff : (res * (res + 1),) int32
        Written in place: ``res`` rows of ``res + 1`` columns.
    """
    _add_spans_loop(native.reals(tri), len(tri), res, diff)
