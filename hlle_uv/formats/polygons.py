"""Polygons of mesh files as triangles.

Convex polygons are fanned from their first corner, others ear-clipped,
so no triangle crosses a notch; a self-intersecting polygon is refused.
"""

from __future__ import annotations

import numpy as np

from hlle_uv.errors import InputError, count_words
from hlle_uv.formats.reading import check_coordinates

#: The most corners of a non-convex polygon that is triangulated (ear
#: clipping and its self-intersection test take time quadratic in it:
#: about a second at this size); convex polygons of any size are fanned.
MAX_POLYGON_CORNERS = 2000


def polygon_triangles(vertices, corner_vertex, counts):
    """Triangles of polygons, as positions into their corner arrays.

    Polygon ``i`` has the corners ``start[i] .. start[i] + counts[i] - 1``
    (``start`` the running sum of ``counts``), whose vertices are
    ``corner_vertex``.  Triangles keep the polygons' order and orientation.
    A convex polygon (in the plane of its Newell normal) is fanned from its
    first corner, decided for all polygons of one size at once; any other
    is ear-clipped, so no triangle crosses a notch.

    Returns
    -------
    (sum(counts - 2), 3) int64

    Raises
    ------
    InputError
        A self-intersecting polygon, or a non-convex one of more than
        :data:`MAX_POLYGON_CORNERS` corners.
    """
    counts = np.asarray(counts, dtype=np.int64)
    start = np.cumsum(counts) - counts
    if not len(counts) or (counts == 3).all():
        return start[:, None] + np.arange(3)
    n_tri = counts - 2
    tri_start = np.cumsum(n_tri) - n_tri
    result = np.empty((int(n_tri.sum()), 3), dtype=np.int64)
    for k in np.unique(counts).tolist():
        chosen = np.flatnonzero(counts == k)
        corner = start[chosen][:, None] + np.arange(k)
        local = np.empty((len(chosen), k - 2, 3), dtype=np.int64)
        j = np.arange(k - 2)
        local[:] = np.stack([np.zeros_like(j), j + 1, j + 2], axis=1)
        if k > 3:
            points = vertices[corner_vertex[corner]]
            for i in np.flatnonzero(~_convex(points)).tolist():
                local[i] = _triangulate_polygon(points[i])
        rows = tri_start[chosen][:, None] + np.arange(k - 2)
        result[rows] = np.take_along_axis(corner, local.reshape(len(chosen), -1), axis=1
                                          ).reshape(len(chosen), k - 2, 3)
    return result


def _newell(points):
    """Newell normals (twice the vector area) of polygons (p, k, 3), from the first corner."""
    q = points - points[:, :1]
    return np.cross(q, np.roll(q, -1, axis=1)).sum(axis=1)


def _convex(points):
    """Which polygons (p, k, 3) are convex, so that their first-corner fan covers them exactly.

    Every turn is to the left of the Newell normal and every fan triangle
    is positive: together these exclude notches and polygons that wind
    around twice (a pentagram turns left everywhere).
    """
    with np.errstate(all="ignore"):
        normal = _newell(points)
        q = points - points[:, :1]
        edge = np.roll(q, -1, axis=1) - q
        turn = np.einsum("pkj,pj->pk", np.cross(np.roll(edge, 1, axis=1), edge), normal)
        fan = np.einsum("pkj,pj->pk", np.cross(q[:, 1:-1], q[:, 2:]), normal)
        # Turning once around (2 pi), not twice: a star polygon seen from a
        # first corner near its middle turns left and fans positively too.
        length = np.linalg.norm(normal, axis=1)[:, None]
        cosine = np.einsum("pkj,pkj->pk", np.roll(edge, 1, axis=1), edge)
        total = np.arctan2(turn / np.where(length > 0, length, 1.0), cosine).sum(axis=1)
        once = np.abs(total - 2 * np.pi) < 1e-6
        return (turn >= 0).all(axis=1) & (fan > 0).all(axis=1) & once


def _triangulate_polygon(points):
    """Triangles (k - 2, 3) of local corner numbers of one polygon (k, 3) that is not convex."""
    k = len(points)
    with np.errstate(all="ignore"):
        normal = _newell(points[None])[0]
        q = points - points[0]
        scale = float(np.abs(q).max()) if k else 0.0
        area = float(np.linalg.norm(normal))
        j = np.arange(k - 2)
        fan = np.stack([np.zeros_like(j), j + 1, j + 2], axis=1)
        if not np.isfinite(area) or area <= 1e-12 * scale * scale:
            # No area at all (every corner on one line or point): the fan's
            # triangles have none either, and the mesh check removes them.
            fan_area = np.linalg.norm(np.cross(q[fan[:, 1]], q[fan[:, 2]]), axis=1).sum()
            if not np.isfinite(fan_area) or fan_area <= 1e-9 * scale * scale:
                return fan
            raise InputError(f"a self-intersecting polygon of {k} corners (its area cancels out)")
        if k > MAX_POLYGON_CORNERS:
            raise InputError(
                f"a non-convex polygon of {k:,} corners (hlle-uv triangulates non-convex "
                f"polygons of up to {MAX_POLYGON_CORNERS:,})"
            )
        # In-plane coordinates, counter-clockwise around the normal.
        n = normal / area
        u = np.cross(n, np.eye(3)[int(np.argmin(np.abs(n)))])
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        xy = np.stack([q @ u, q @ v], axis=1) / (scale or 1.0)
    if _self_intersecting(xy):
        raise InputError(f"a self-intersecting polygon of {k} corners")
    triangles = _ear_clip(xy)
    if triangles is None:
        raise InputError(f"a polygon of {k} corners that cannot be triangulated (self-intersecting?)")
    return triangles


def _cross2(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _self_intersecting(xy) -> bool:
    """Whether two non-adjacent edges of the closed polygon ``xy`` properly cross."""
    k = len(xy)
    a, b = xy, np.roll(xy, -1, axis=0)
    d = b - a
    # In blocks of edges, so the pair arrays stay small.
    for s in range(0, k, 512):
        i = np.arange(s, min(s + 512, k))[:, None]
        jj = np.arange(k)[None, :]
        adjacent = (jj == i) | (jj == (i + 1) % k) | ((jj + 1) % k == i)
        ai, di = a[i[:, 0]][:, None], d[i[:, 0]][:, None]
        o1 = _cross2(di, a[None] - ai)
        o2 = _cross2(di, b[None] - ai)
        o3 = _cross2(d[None], ai - a[None])
        o4 = _cross2(d[None], ai + di - a[None])
        crossing = (o1 * o2 < 0) & (o3 * o4 < 0) & ~adjacent
        if crossing.any():
            return True
    return False


def _ear_clip(xy):
    """Ear clipping of the simple counter-clockwise polygon ``xy`` (k, 2), or None.

    An ear is a strictly convex corner whose triangle holds no other
    corner (closed: a corner on its edge blocks it; corners at the
    triangle's own positions do not).  Each pass finds every ear at once
    and cuts those of them that are not neighbours (their diagonals do not
    cross, so they can all go): a few dozen passes instead of one per
    corner.  Where no ear is left, a
    corner on a straight line with its neighbours (a zero-area ear) is cut.
    """
    ring = np.arange(len(xy))
    triangles = []
    tol = 1e-14
    while len(ring) > 3:
        m = len(ring)
        p = xy[ring]
        prev, nxt = np.roll(p, 1, axis=0), np.roll(p, -1, axis=0)
        turn = _cross2(p - prev, nxt - p)
        candidates = np.flatnonzero(turn > tol)
        reflex = np.flatnonzero(turn <= tol)
        ears = candidates
        if len(reflex) and len(candidates):
            r = p[reflex]
            blocked = np.zeros(len(candidates), dtype=bool)
            step = max(1, (1 << 22) // len(reflex))
            for s in range(0, len(candidates), step):
                c = candidates[s:s + step]
                a, b, e = prev[c][:, None], p[c][:, None], nxt[c][:, None]
                inside = ((_cross2(b - a, r[None] - a) >= 0) & (_cross2(e - b, r[None] - b) >= 0)
                          & (_cross2(a - e, r[None] - e) >= 0))
                # A triangle's own corners, or corners at their positions, do not block it.
                same = ((r[None] == a).all(-1) | (r[None] == b).all(-1) | (r[None] == e).all(-1))
                own = ((reflex[None] == ((c - 1) % m)[:, None]) | (reflex[None] == ((c + 1) % m)[:, None]))
                blocked[s:s + step] = (inside & ~same & ~own).any(axis=1)
            ears = candidates[~blocked]
        # Ears beside a straight corner are cut one at a time, first in
        # order (cutting one gives the straight corner a real turn): cut
        # together with others, the straight corners could be left to
        # zero-area ears only.
        flat_corner = np.abs(turn) <= tol
        if len(ears) and flat_corner.any():
            apart = ears[~(flat_corner[(ears - 1) % m] | flat_corner[(ears + 1) % m])]
            ears = apart if len(apart) else ears[:1]
        if not len(ears):
            flat = np.flatnonzero(np.abs(turn) <= tol)
            if not len(flat):
                return None
            ears = flat[:1]
        # Not neighbours, and never the whole ring down to fewer than 3.
        chosen, last = [], -2
        for i in ears.tolist():
            if i - last > 1 and not (chosen and i == m - 1 and chosen[0] == 0):
                chosen.append(i)
                last = i
        chosen = np.array(chosen[:m - 3], dtype=np.int64)
        triangles.append(np.stack([ring[(chosen - 1) % m], ring[chosen], ring[(chosen + 1) % m]], axis=1))
        ring = np.delete(ring, chosen)
    triangles.append(ring[None])
    return np.concatenate(triangles).astype(np.int64)


def triangulated(vertices, indices, counts):
    """Vertices and triangles of polygons given as flat ``indices`` and ``counts``.

    Indices and coordinates are checked first (with the wording of
    :func:`hlle_uv.geometry.checks.validate_arrays`), as triangulating needs both.
    """
    n = len(vertices)
    bad = (indices < 0) | (indices >= n)
    if bad.any():
        polygon = np.repeat(np.arange(len(counts)), counts)
        raise InputError(
            f"{count_words(len(np.unique(polygon[bad])), 'face')} with vertex indices outside "
            f"0..{n - 1} (the mesh has {count_words(n, 'vertex', 'vertices')})"
        )
    bad_coord = ~np.isfinite(vertices).all(axis=1)
    if bad_coord.any():
        raise InputError(
            f"{count_words(int(bad_coord.sum()), 'vertex', 'vertices')} with NaN or "
            "infinite coordinates"
        )
    check_coordinates(vertices)
    return vertices, indices[polygon_triangles(vertices, indices, counts)]
