"""Keeping a valid map valid through the rounding of the file that holds it.

A GLB stores texture coordinates as float32, about 6e-8 apart near 1.  A
map that is flip-free and free of boundary crossings in float64 can lose
that in the file where it has triangles thinner than that spacing (CAD
slivers, or triangles a start crushed and the refinement's budget did not
fully restore): one corner rounds across the opposite edge, or two
boundary vertices a few units of rounding apart touch.

:func:`keep_valid` repairs the rounded map locally: each vertex of a
triangle that rounding flipped, and each end of a boundary edge that
rounding made cross, moves to whichever of the representable points
within a few units of rounding around its rounded position gives its
triangles the largest smallest area, without a crossing of its boundary
edges.  Moved vertices sit exactly on representable points, so the file
holds what was checked.  A repair that does not succeed is left to the
gates, which report what the file holds.
"""

from __future__ import annotations

import logging

import numpy as np

from hlle_uv.geometry.crossings import boundary_crossings
from hlle_uv.hlle import normalize

log = logging.getLogger("hlle_uv")

#: Representable points tried each way, per coordinate, around a vertex.
REACH = 3
#: Sweeps over the suspect vertices.
PASSES = 8


def _signed_areas(points, tri):
    a, b, c = points[tri[:, 0]], points[tri[:, 1]], points[tri[:, 2]]
    return (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]


def _cross(p, q, r, s):
    """Closed segments p-q and r-s (k, 2) each intersect, touching included."""
    def orient(a, b, c):
        return np.sign((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1])
                       - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))

    d1, d2 = orient(r, s, p), orient(r, s, q)
    d3, d4 = orient(p, q, r), orient(p, q, s)
    proper = (d1 * d2 < 0) & (d3 * d4 < 0)

    def on(a, b, c, d):
        inside = ((np.minimum(a[:, 0], b[:, 0]) <= c[:, 0]) & (c[:, 0] <= np.maximum(a[:, 0], b[:, 0]))
                  & (np.minimum(a[:, 1], b[:, 1]) <= c[:, 1])
                  & (c[:, 1] <= np.maximum(a[:, 1], b[:, 1])))
        return (d == 0) & inside

    return proper | on(r, s, p, d1) | on(r, s, q, d2) | on(p, q, r, d3) | on(p, q, s, d4)


class _Local:
    """The triangles around each vertex and the boundary edges at it."""

    def __init__(self, faces, n, edges):
        corners = faces.ravel()
        order = np.argsort(corners, kind="stable")
        self.ring_faces = np.split(order // 3, np.searchsorted(corners[order], np.arange(1, n)))
        self.edges = edges
        ends = edges.ravel()
        order = np.argsort(ends, kind="stable")
        self.vertex_edges = np.split(order // 2, np.searchsorted(ends[order], np.arange(1, n)))

    def crossings_at(self, points, v):
        """Crossings of ``v``'s boundary edges with the other boundary edges."""
        mine = self.vertex_edges[v]
        if not len(mine):
            return 0
        e = self.edges
        count = 0
        for k in mine:
            a, b = e[k]
            other = (e[:, 0] != a) & (e[:, 0] != b) & (e[:, 1] != a) & (e[:, 1] != b)
            rows = e[other]
            k_rows = np.broadcast_to(points[[a, b]], (len(rows), 2, 2))
            count += int(np.count_nonzero(_cross(k_rows[:, 0], k_rows[:, 1],
                                                 points[rows[:, 0]], points[rows[:, 1]])))
        return count


def _lattice(point, read_back):
    """Representable points within ``REACH`` units of rounding of ``point`` (k, 2)."""
    steps = np.arange(-REACH, REACH + 1, dtype=np.float64)
    # float32 spacing at the coordinate (v's at 1 - v, where a GLB rounds
    # it); candidates are rounded again, so a coarser guess only repeats.
    du = float(np.spacing(np.float32(abs(point[0]))))
    dv = float(np.spacing(np.float32(abs(1.0 - point[1]))))
    grid = point + np.stack(np.meshgrid(steps * du, steps * dv, indexing="ij"), -1).reshape(-1, 2)
    return np.unique(read_back(grid), axis=0)


def keep_valid(uv, faces, loops, read_back):
    """``uv`` with the vertices that rounding breaks moved to representable points.

    Parameters
    ----------
    uv : (n, 2) float64
        A map without flipped triangles or boundary crossings.
    faces : (m, 3) int
    loops : list of (k,) int64
        Boundary loops.
    read_back : callable
        ``read_back(points)`` (k, 2) -> (k, 2): what the file gives back
        for texture coordinates ``points``
        (:meth:`hlle_uv.formats.output.StoredOutput.read_back`).

    Returns
    -------
    uv : (n, 2) float64
        Equal to the input except at moved vertices, which are
        representable (``read_back`` returns them unchanged).
    moved : int
        Vertices moved; 0 when rounding broke nothing.
    """
    faces = np.asarray(faces, dtype=np.int64)
    back = read_back(uv)
    flipped = _signed_areas(back, faces) <= 0
    pairs, edges = boundary_crossings(back, loops)
    if not np.any(flipped) and not len(pairs):
        return uv, 0
    suspects = np.union1d(faces[flipped].ravel(), edges[pairs.ravel()].ravel()) if len(pairs) \
        else np.unique(faces[flipped].ravel())
    local = _Local(faces, len(uv), edges)
    out = np.array(uv, dtype=np.float64)
    moved = set()
    for _ in range(PASSES):
        changed = False
        for v in suspects:
            ring = faces[local.ring_faces[v]]
            here = back[v].copy()
            best = (-local.crossings_at(back, v), float(_signed_areas(back, ring).min()))
            if best[0] == 0 and best[1] > 0:
                continue  # already valid around v (an earlier move fixed it)
            choice = None
            for candidate in _lattice(here, read_back):
                back[v] = candidate
                score = (-local.crossings_at(back, v), float(_signed_areas(back, ring).min()))
                if score > best:
                    best, choice = score, candidate.copy()
            back[v] = here if choice is None else choice
            if choice is not None:
                out[v] = choice
                moved.add(int(v))
                changed = True
        faults = (np.count_nonzero(normalize.signed_areas(back, faces) <= 0)
                  + len(boundary_crossings(back, loops)[0]))
        if faults == 0 or not changed:
            break
    log.debug("rounding repair: %d vertices moved, %d faults left", len(moved), faults)
    return out, len(moved)


def store_valid(mesh, vertices, uv, store):
    """What ``store`` makes of ``vertices`` and the placed map ``uv``: ``(uv, stored, moved)``.

    Where the file's rounding would flip a triangle or make boundary edges
    cross in a map that is valid in float64, the vertices involved first
    move to nearby representable points (:func:`keep_valid`).

    Parameters
    ----------
    mesh : hlle_uv.surface.Mesh
    vertices : (n, 3) float64
        The positions to store (the input's own).
    uv : (n, 2) float64
    store : callable or None
        ``store(vertices, uv)``, as :func:`hlle_uv.pipeline.unwrap` takes it.

    Returns
    -------
    uv : (n, 2) float64
    stored : object or None
        ``store``'s result for the returned ``uv``.
    moved : int
    """
    if store is None:
        return uv, None, 0
    stored = store(vertices, uv)
    valid = (np.all(normalize.signed_areas(uv, mesh.faces) > 0)
             and not len(boundary_crossings(uv, mesh.boundary_loops)[0]))
    if not valid:
        return uv, stored, 0
    uv, moved = keep_valid(uv, mesh.faces, mesh.boundary_loops, stored.read_back)
    if moved:
        log.info("moved %d vertices by a few float32 units so that the file's rounding "
                 "keeps the map valid", moved)
        stored = store(vertices, uv)
    return uv, stored, moved
