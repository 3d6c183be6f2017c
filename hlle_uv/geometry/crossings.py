"""Crossings of a UV map's boundary edges with each other.

A map without flipped triangles is locally injective; it is injective only
if, in addition, no two boundary edges cross in UV.  The metrics report the
count (``boundary_intersections``), and the refinement keeps it from
growing and names the crossing edges to repair.
"""

from __future__ import annotations

import numpy as np

#: Candidate pairs of boundary edges tested per chunk; bounds memory.
_PAIRS_PER_CHUNK = 1 << 22


def _orient(ax, ay, bx, by, cx, cy):
    """Twice the signed area of (a, b, c), elementwise."""
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


def _segments_intersect(p, q, r, s):
    """Closed segments pq and rs share a point, elementwise.

    Parameters
    ----------
    p, q, r, s : (k, 2) float

    Returns
    -------
    (k,) bool
    """
    o1 = _orient(p[:, 0], p[:, 1], q[:, 0], q[:, 1], r[:, 0], r[:, 1])
    o2 = _orient(p[:, 0], p[:, 1], q[:, 0], q[:, 1], s[:, 0], s[:, 1])
    o3 = _orient(r[:, 0], r[:, 1], s[:, 0], s[:, 1], p[:, 0], p[:, 1])
    o4 = _orient(r[:, 0], r[:, 1], s[:, 0], s[:, 1], q[:, 0], q[:, 1])
    # When all four orientations vanish the segments are collinear and the
    # test below says True: correct only because the caller already required
    # overlapping bounding boxes, which for collinear segments is exactly
    # "they share a point".
    return (np.sign(o1) * np.sign(o2) <= 0) & (np.sign(o3) * np.sign(o4) <= 0)


def boundary_self_intersections(uv, boundary_loops):
    """Number of pairs of boundary edges that intersect in UV.

    Boundary edges join consecutive vertices of each loop, closing the loop.
    Pairs of edges sharing a vertex index are not tested (they always touch).
    Touching counts as intersecting (closed segments).

    Parameters
    ----------
    uv : (n, 2) float
        Per-vertex UVs.
    boundary_loops : list of (k,) int arrays
        Vertex indices of each loop in order.

    Returns
    -------
    int
    """
    return len(boundary_crossings(uv, boundary_loops)[0])


def boundary_crossings(uv, boundary_loops):
    """The pairs of boundary edges that intersect in UV.

    A uniform grid of cells about one typical edge long is the broad phase;
    each candidate pair is tested once, in the cell holding the lower-left
    corner of the overlap of the two bounding boxes.

    Parameters
    ----------
    uv : (n, 2) float
    boundary_loops : list of (k,) int arrays

    Returns
    -------
    pairs : (c, 2) int64
        Rows of ``edges`` that cross, lower row first.
    edges : (e, 2) int64
        The boundary edges as vertex pairs, loop after loop, each loop's
        edge ``k`` joining its vertices ``k`` and ``k + 1``.
    """
    uv = np.asarray(uv, dtype=np.float64)
    none = np.zeros((0, 2), dtype=np.int64)
    ends = _loop_edges(boundary_loops)
    if ends is None:
        return none, none
    ea, eb = ends
    edges = np.stack([ea, eb], axis=1)
    n_edges = len(ea)
    if n_edges < 2:
        return none, edges

    pa, pb = uv[ea], uv[eb]
    lo = np.minimum(pa, pb)
    hi = np.maximum(pa, pb)
    origin, cell, c_lo, c_hi = _edge_grid(lo, hi, n_edges)
    ncx = int(c_hi[:, 0].max()) + 1
    key, eid = _cell_entries(c_lo, c_hi, ncx)
    found = []
    for ii, jj in _pairs_in_cells(key):
        cell_key = key[ii]
        i, j = eid[ii], eid[jj]
        # Bounding boxes overlap, tested in the cell of their overlap's
        # lower-left corner only (so each pair counts once).
        olo = np.maximum(lo[i], lo[j])
        ohi = np.minimum(hi[i], hi[j])
        ok = np.all(olo <= ohi, axis=1)
        oc = np.floor((olo - origin) / cell).astype(np.int64)
        ok &= (oc[:, 1] * ncx + oc[:, 0]) == cell_key
        ok &= (ea[i] != ea[j]) & (ea[i] != eb[j]) & (eb[i] != ea[j]) & (eb[i] != eb[j])
        i, j = i[ok], j[ok]
        if len(i):
            hit = _segments_intersect(pa[i], pb[i], pa[j], pb[j])
            found.append(np.stack([np.minimum(i[hit], j[hit]), np.maximum(i[hit], j[hit])], axis=1))
    pairs = np.concatenate(found).astype(np.int64) if found else none
    return pairs, edges


def _loop_edges(boundary_loops):
    """First and second vertex of every boundary edge, loop after loop.

    Returns
    -------
    (ea, eb) : two (e,) int64, or None when no loop has two vertices
    """
    loops = [np.asarray(lp, dtype=np.int64).reshape(-1) for lp in boundary_loops]
    loops = [lp for lp in loops if len(lp) >= 2]
    if not loops:
        return None
    ea = np.concatenate(loops)
    eb = np.concatenate([np.roll(lp, -1) for lp in loops])
    # A two-vertex "loop" would give the same edge twice.
    two = np.concatenate([np.full(len(lp), len(lp) == 2) for lp in loops])
    first = np.concatenate([np.arange(len(lp)) == 0 for lp in loops])
    keep = ~two | first
    return ea[keep], eb[keep]


def _edge_grid(lo, hi, n_edges):
    """The broad phase's grid, and the cells each edge's bounding box covers.

    Parameters
    ----------
    lo, hi : (e, 2) float64
        Bounding boxes of the edges.
    n_edges : int

    Returns
    -------
    origin : (2,) float64
    cell : float
        Side of a cell.
    c_lo, c_hi : (e, 2) int64
        First and last cell each box covers, per axis.
    """
    extent = hi - lo
    span = np.maximum(hi.max(axis=0) - lo.min(axis=0), 1e-300)
    # Cell about one median edge long, but no more than ~4 cells per edge on
    # average per axis, and a grid of at most 4096^2 cells.
    cell = max(float(np.median(extent.max(axis=1))),
               float(span.max()) / 4096.0,
               float(span.max()) / (4.0 * np.sqrt(n_edges)))
    if cell <= 0:
        cell = 1.0
    origin = lo.min(axis=0)
    # Long edges cover many cells; coarsen until the expansion stays linear
    # in the number of edges (a few doublings at most).
    while True:
        c_lo = np.floor((lo - origin) / cell).astype(np.int64)
        c_hi = np.floor((hi - origin) / cell).astype(np.int64)
        n_cells = np.prod(c_hi - c_lo + 1, axis=1).sum()
        if n_cells <= max(16 * n_edges, 1 << 20):
            break
        cell *= 2.0
    return origin, cell, c_lo, c_hi


def _cell_entries(c_lo, c_hi, ncx):
    """Every edge in every cell its bounding box covers, by cell.

    Parameters
    ----------
    c_lo, c_hi : (e, 2) int64
        As :func:`_edge_grid` returns.
    ncx : int
        Cells per grid row.

    Returns
    -------
    key : (c,) int64
        Cell of each entry (``row * ncx + column``), sorted.
    eid : (c,) int64
        Edge of each entry.
    """
    nx = c_hi[:, 0] - c_lo[:, 0] + 1
    ny = c_hi[:, 1] - c_lo[:, 1] + 1
    ncell = nx * ny
    eid = np.repeat(np.arange(len(c_lo)), ncell)
    local = np.arange(len(eid)) - np.repeat(np.cumsum(ncell) - ncell, ncell)
    cx = c_lo[eid, 0] + local % nx[eid]
    cy = c_lo[eid, 1] + local // nx[eid]
    key = cy * ncx + cx
    order = np.argsort(key, kind="stable")
    return key[order], eid[order]


def _pairs_in_cells(key):
    """Positions ``(ii, jj)`` of every two entries in one cell, a chunk at a time.

    Within a cell of k entries, the entry at position p pairs with p+1..end;
    a chunk holds about ``_PAIRS_PER_CHUNK`` pairs (at least one entry's).

    Parameters
    ----------
    key : (c,) int64, sorted
        Cell of each entry.

    Yields
    ------
    ii, jj : (q,) int64
        Positions in ``key``, ``ii < jj``; empty chunks are left out.
    """
    _, start, size = np.unique(key, return_index=True, return_counts=True)
    group_end = np.repeat(start + size, size)
    after = group_end - np.arange(len(key)) - 1
    cum = np.cumsum(after)
    pos = 0
    while pos < len(key):
        base = cum[pos - 1] if pos else 0
        stop = int(np.searchsorted(cum, base + _PAIRS_PER_CHUNK, side="right"))
        stop = max(stop, pos + 1)
        n_after = after[pos:stop]
        ii = np.repeat(np.arange(pos, stop), n_after)
        jj = ii + 1 + (np.arange(len(ii)) - np.repeat(np.cumsum(n_after) - n_after, n_after))
        pos = stop
        if len(ii):
            yield ii, jj
