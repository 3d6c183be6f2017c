"""Synthetic test surfaces, most with a known exact flattening.

Each developable generator triangulates a flat domain (jittered grid points
plus points sampled on every boundary curve, Delaunay, triangles outside the
domain or inside a hole dropped) and maps the points exactly to 3D.  So
``uv_true`` is the exact isometric flattening of the smooth surface the mesh
vertices lie on; the 3D triangles are chords of that surface.

Every generator returns ``(vertices, faces, uv_true)``:

vertices : (n, 3) float64
faces : (m, 3) int64
    Counter-clockwise in ``uv_true``; the 3D normals
    ``(v1 - v0) x (v2 - v0)`` then point to the side from which
    ``uv_true`` is seen counter-clockwise (the flattening preserves
    orientation).  For the rolled surfaces (swiss roll, strip, cone) that
    side is the outside, away from the roll/cylinder/cone axis.
uv_true : (n, 2) float64, or None for :func:`wave_sheet_with_holes` and
    :func:`delaunay_wave_sheet_with_holes` (not developable)
    Exact flattening (same units as ``vertices``).

All meshes are one connected, manifold, consistently oriented component
with one boundary loop per hole plus the outer one.  ``jitter`` is the
maximal displacement of the interior grid points as a fraction of the grid
spacing (applied in the flat domain, so ``uv_true`` stays exact).
"""

from __future__ import annotations

import numpy as np
from scipy import special
from scipy.spatial import Delaunay, cKDTree

# Interior points are kept at least this many spacings from the sampled
# boundary, so every boundary segment is a Delaunay edge and the triangles
# next to the boundary are well shaped.
_BOUNDARY_CLEARANCE = 0.75
# The largest jitter that keeps grid points from nearly coinciding.
_MAX_JITTER = 0.4


# --------------------------------------------------------------------------
# Flat-domain triangulation
# --------------------------------------------------------------------------

def _spacing(area, perimeter, n):
    """Grid spacing giving about ``n`` points.

    Boundary curves carry ``perimeter/h`` points but clear a band of
    ``_BOUNDARY_CLEARANCE * h`` of grid points: n ~ area/h^2 + 0.25 perimeter/h.
    """
    n = max(float(n), 16.0)
    perimeter = (1.0 - _BOUNDARY_CLEARANCE) * perimeter
    x = (-perimeter + np.sqrt(perimeter**2 + 4.0 * area * n)) / (2.0 * area)
    return 1.0 / x


def _sample_segment(a, b, h):
    """Points on segment ``a -> b`` at spacing <= h, ``a`` included, ``b`` not."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    k = max(int(np.ceil(np.linalg.norm(b - a) / h)), 1)
    t = np.arange(k)[:, None] / k
    return a + t * (b - a)


def _sample_polygon(corners, h):
    """Closed polygon boundary at spacing <= h, corners included."""
    corners = np.asarray(corners, dtype=np.float64)
    return np.concatenate(
        [_sample_segment(corners[i], corners[(i + 1) % len(corners)], h)
         for i in range(len(corners))]
    )


def _sample_ellipse(cx, cy, ax, ay, h):
    # Ramanujan's perimeter approximation; spacing only needs to be close.
    perim = np.pi * (3 * (ax + ay) - np.sqrt((3 * ax + ay) * (ax + 3 * ay)))
    k = max(int(np.ceil(perim / h)), 8)
    th = 2 * np.pi * np.arange(k) / k
    return np.stack([cx + ax * np.cos(th), cy + ay * np.sin(th)], axis=1)


def _in_ellipses(p, ellipses):
    """True where p (k, 2) lies strictly inside any ellipse (cx, cy, ax, ay)."""
    inside = np.zeros(len(p), dtype=bool)
    for cx, cy, ax, ay in ellipses:
        inside |= ((p[:, 0] - cx) / ax) ** 2 + ((p[:, 1] - cy) / ay) ** 2 < 1.0
    return inside


def _triangulate(boundary, inside, lo, hi, h, jitter, rng):
    """Triangulate a flat domain.

    Parameters
    ----------
    boundary : (b, 2) float
        Points sampled (spacing <= h) on every boundary curve.
    inside : callable
        ``inside(p (k, 2)) -> (k,) bool``, strict interior of the domain.
    lo, hi : (2,) float
        Bounding box of the domain.
    h : float
        Grid spacing.
    jitter : float
        Interior jitter, fraction of ``h``.
    rng : numpy.random.Generator

    Returns
    -------
    points : (n, 2) float64
    faces : (m, 3) int64
        Counter-clockwise.
    """
    if not 0.0 <= jitter <= _MAX_JITTER:
        raise ValueError(f"jitter must be in [0, {_MAX_JITTER}], got {jitter!r}")
    xs = np.arange(lo[0], hi[0] + h, h)
    ys = np.arange(lo[1], hi[1] + h, h)
    gx, gy = np.meshgrid(xs, ys)
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
    grid += rng.uniform(-jitter, jitter, size=grid.shape) * h
    dist, _ = cKDTree(boundary).query(grid)
    grid = grid[inside(grid) & (dist >= _BOUNDARY_CLEARANCE * h)]
    points = np.concatenate([boundary, grid])

    faces = Delaunay(points).simplices.astype(np.int64)
    tri = points[faces]
    centroid = tri.mean(axis=1)
    d1 = tri[:, 1] - tri[:, 0]
    d2 = tri[:, 2] - tri[:, 0]
    signed = 0.5 * (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    # Triangles outside the domain or in a hole all have their centroid
    # there; near-zero ones can only be spurious hull slivers.
    keep = inside(centroid) & (np.abs(signed) > 1e-6 * h * h)
    faces, signed = faces[keep], signed[keep]
    faces[signed < 0] = faces[signed < 0][:, [0, 2, 1]]
    return _compact(points, faces)


def _compact(points, faces):
    """Drop unreferenced points and renumber faces."""
    used = np.zeros(len(points), dtype=bool)
    used[faces.ravel()] = True
    remap = np.cumsum(used) - 1
    return points[used], remap[faces].astype(np.int64)


def _rect_domain(length, width, n, jitter, seed, *, rect_holes=(), ellipses=()):
    """Rectangle [0, length] x [0, width] with rectangular/elliptic holes."""
    rng = np.random.default_rng(seed)
    area = length * width
    perimeter = 2 * (length + width)
    for x0, y0, x1, y1 in rect_holes:
        area -= (x1 - x0) * (y1 - y0)
        perimeter += 2 * ((x1 - x0) + (y1 - y0))
    for _, _, ax, ay in ellipses:
        area -= np.pi * ax * ay
        perimeter += 2 * np.pi * np.sqrt(0.5 * (ax * ax + ay * ay))
    h = _spacing(area, perimeter, n)

    parts = [_sample_polygon([(0, 0), (length, 0), (length, width), (0, width)], h)]
    parts += [_sample_polygon([(x0, y0), (x1, y0), (x1, y1), (x0, y1)], h)
              for x0, y0, x1, y1 in rect_holes]
    parts += [_sample_ellipse(*e, h) for e in ellipses]
    boundary = np.concatenate(parts)

    def inside(p):
        ok = (p[:, 0] > 0) & (p[:, 0] < length) & (p[:, 1] > 0) & (p[:, 1] < width)
        for x0, y0, x1, y1 in rect_holes:
            ok &= ~((p[:, 0] > x0) & (p[:, 0] < x1) & (p[:, 1] > y0) & (p[:, 1] < y1))
        return ok & ~_in_ellipses(p, ellipses)

    return _triangulate(boundary, inside, (0.0, 0.0), (length, width), h, jitter, rng)


# --------------------------------------------------------------------------
# Exact embeddings of the flat domains
# --------------------------------------------------------------------------

def _spiral_arclength(t):
    """Arc length of the Archimedean spiral r = t from 0 to t (closed form)."""
    return 0.5 * (t * np.sqrt(1.0 + t * t) + np.arcsinh(t))


def _spiral_parameter(length):
    """Inverse of :func:`_spiral_arclength`, to machine precision (Newton)."""
    length = np.asarray(length, dtype=np.float64)
    t = np.sqrt(2.0 * length) + 0.5  # S(t) ~ t^2/2 for large t
    for _ in range(60):
        step = (_spiral_arclength(t) - length) / np.sqrt(1.0 + t * t)
        t = t - step
        if np.all(np.abs(step) <= 4e-16 * np.maximum(t, 1.0)):
            break
    return t


_ROLL_T0 = 1.5 * np.pi
_ROLL_T1 = 4.5 * np.pi
_ROLL_LENGTH = float(_spiral_arclength(_ROLL_T1) - _spiral_arclength(_ROLL_T0))
# Height of the rolled sheet, as a fraction of its rolled length: small
# enough that the innermost curvature radius stays >= 10 median edge
# lengths at the default n = 3000.
_ROLL_HEIGHT = _ROLL_LENGTH / 16.0


def _roll_scale():
    """Uniform factor making the swiss roll's bounding-box diagonal 10."""
    t = np.linspace(_ROLL_T0, _ROLL_T1, 20001)
    x, z = t * np.cos(t), t * np.sin(t)
    diag = np.sqrt(np.ptp(x) ** 2 + np.ptp(z) ** 2 + _ROLL_HEIGHT**2)
    return 10.0 / diag


def _roll_embed(uv, scale):
    """Swiss roll: flat (arc length, height) -> 3D, both in scaled units."""
    s = uv[:, 0] / scale
    v = uv[:, 1] / scale
    t = _spiral_parameter(_spiral_arclength(_ROLL_T0) + s)
    # y = H - v (not v) makes the normals point away from the roll axis.
    return scale * np.stack([t * np.cos(t), _ROLL_HEIGHT - v, t * np.sin(t)], axis=1)


def _clothoid_embed(uv, *, length, width, turn):
    """Strip extruded along an Euler spiral (S-curve), exact arc length.

    The profile is ``gamma(s) = A (C(s'/A), S(s'/A))`` with Fresnel
    integrals and ``s' = s - length/2``: unit speed, curvature ``pi s'/A^2``
    changing sign in the middle; ``turn`` is the tangent angle at each end.
    """
    a = np.sqrt(np.pi * length**2 / (8.0 * turn))
    sp = (uv[:, 0] - 0.5 * length) / a
    fs, fc = special.fresnel(sp)
    return np.stack([a * fc, width - uv[:, 1], a * fs], axis=1)


def _cylinder_embed(uv, *, radius, width):
    """Strip bent around a cylinder of the given radius (axis along y)."""
    th = uv[:, 0] / radius
    return np.stack(
        [radius * np.sin(th), width - uv[:, 1], radius * (1.0 - np.cos(th))], axis=1
    )


def _cone_embed(uv, *, half_angle):
    """Unrolled cone sector (polar rho, psi) -> cone with apex at the origin.

    The azimuth is ``phi = psi / sin(half_angle)``; the cone opens towards
    -z so that the normals point away from the axis.
    """
    rho = np.hypot(uv[:, 0], uv[:, 1])
    phi = np.arctan2(uv[:, 1], uv[:, 0]) / np.sin(half_angle)
    sa, ca = np.sin(half_angle), np.cos(half_angle)
    return np.stack([rho * sa * np.cos(phi), rho * sa * np.sin(phi), -rho * ca], axis=1)


# --------------------------------------------------------------------------
# Public generators
# --------------------------------------------------------------------------

def swiss_roll_with_hole(*, n=3000, seed=0, jitter=0.2):
    """Swiss roll with one rectangular hole (Donoho & Grimes style).

    The flat domain is ``(s, y)`` with ``s`` the arc length of the spiral
    ``x = t cos t, z = t sin t`` for ``t`` in ``[3 pi/2, 9 pi/2]`` (closed
    form arc length, inverted by Newton to machine precision) and ``y`` the
    height; a square hole of half the height sits in the middle.  Everything
    is scaled so the bounding-box diagonal is 10.

    Parameters
    ----------
    n : int
        Approximate number of vertices.
    seed : int
        Seed of the jitter.
    jitter : float
        Interior-point jitter, fraction of the spacing (``<= 0.4``).

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    uv_true : (n, 2) float64
    """
    scale = _roll_scale()
    length, height = _ROLL_LENGTH * scale, _ROLL_HEIGHT * scale
    hole = 0.5 * height
    x0 = 0.5 * (length - hole)
    uv, faces = _rect_domain(
        length, height, n, jitter, seed,
        rect_holes=[(x0, 0.25 * height, x0 + hole, 0.75 * height)],
    )
    return _roll_embed(uv, scale), faces, uv


#: Holes of :func:`bent_strip_with_holes` in a unit-width domain of length
#: 3: (centre s, centre y, semi-axis s, semi-axis y), staggered.
_STRIP_HOLES = tuple(
    ((k + 0.5) * 3.0 / 7.0, 0.36 if k % 2 == 0 else 0.64, 0.12, 0.09 + 0.01 * (k % 3))
    for k in range(7)
)


def bent_strip_with_holes(*, n=3000, seed=0, jitter=0.2):
    """A 3 x 1 strip with 7 elliptic holes, bent along an S-shaped curve.

    The 3D surface is ``(gamma(s), y)`` with ``gamma`` an Euler spiral
    (Fresnel integrals, exact unit speed, curvature varying linearly and
    changing sign), so ``uv_true = (s, y)`` is exact.  The tangent turns by
    100 degrees at each end; the smallest curvature radius is 3/7.

    Parameters
    ----------
    n, seed, jitter
        See :func:`swiss_roll_with_hole`.

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    uv_true : (n, 2) float64
    """
    uv, faces = _rect_domain(3.0, 1.0, n, jitter, seed, ellipses=_STRIP_HOLES)
    return _clothoid_embed(uv, length=3.0, width=1.0, turn=np.deg2rad(100.0)), faces, uv


def strip(*, n=3000, seed=0, jitter=0.2, aspect=3.0):
    """A hole-free ``aspect`` x 1 strip bent around a 120-degree cylinder arc.

    Parameters
    ----------
    n, seed, jitter
        See :func:`swiss_roll_with_hole`.
    aspect : float
        Length / width of the flat strip.

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    uv_true : (n, 2) float64
    """
    length = float(aspect)
    if not length > 0:
        raise ValueError(f"aspect must be positive, got {aspect!r}")
    uv, faces = _rect_domain(length, 1.0, n, jitter, seed)
    radius = length / (2.0 * np.pi / 3.0)
    return _cylinder_embed(uv, radius=radius, width=1.0), faces, uv


_CONE_HALF_ANGLE = np.deg2rad(40.0)
_CONE_RHO = (1.0, 3.0)
_CONE_SWEEP = 1.25 * np.pi  # azimuth covered on the cone (< 2 pi: no overlap)
_CONE_HOLE_RADIUS = 0.3


def cone_patch_with_holes(*, n=3000, seed=0, jitter=0.2):
    """A patch of a circular cone (half-angle 40 deg) with 3 round holes.

    The flat domain is the annular sector ``1 <= rho <= 3``,
    ``0 <= psi <= Psi`` with ``Psi = 225 deg * sin(40 deg)`` (the apex is
    excluded); holes of radius 0.3 sit at ``rho = 2``.  The cone is the
    exact rolling of the sector: ``phi = psi / sin(half_angle)``.

    Parameters
    ----------
    n, seed, jitter
        See :func:`swiss_roll_with_hole`.

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    uv_true : (n, 2) float64
    """
    rng = np.random.default_rng(seed)
    r0, r1 = _CONE_RHO
    sweep = _CONE_SWEEP * np.sin(_CONE_HALF_ANGLE)
    hr = _CONE_HOLE_RADIUS
    angles = sweep * np.array([0.2, 0.5, 0.8])
    centres = np.stack([2.0 * np.cos(angles), 2.0 * np.sin(angles)], axis=1)
    holes = [(cx, cy, hr, hr) for cx, cy in centres]

    area = 0.5 * sweep * (r1**2 - r0**2) - 3 * np.pi * hr**2
    perimeter = sweep * (r0 + r1) + 2 * (r1 - r0) + 3 * 2 * np.pi * hr
    h = _spacing(area, perimeter, n)

    def arc(r):
        k = max(int(np.ceil(r * sweep / h)), 2)
        psi = sweep * np.arange(k + 1) / k
        return np.stack([r * np.cos(psi), r * np.sin(psi)], axis=1)

    outer = arc(r1)
    inner = arc(r0)
    ray0 = _sample_segment((r0, 0.0), (r1, 0.0), h)[1:]
    end = np.array([np.cos(sweep), np.sin(sweep)])
    ray1 = _sample_segment(r0 * end, r1 * end, h)[1:]
    boundary = np.concatenate([outer, inner, ray0, ray1] + [_sample_ellipse(*e, h) for e in holes])

    def inside(p):
        rho = np.hypot(p[:, 0], p[:, 1])
        psi = np.mod(np.arctan2(p[:, 1], p[:, 0]), 2 * np.pi)
        ok = (rho > r0) & (rho < r1) & (psi > 0) & (psi < sweep)
        return ok & ~_in_ellipses(p, holes)

    lo = np.array([min(r1 * np.cos(sweep), r0 * np.cos(sweep), 0.0), 0.0])
    hi = np.array([r1, r1])
    uv, faces = _triangulate(boundary, inside, lo, hi, h, jitter, rng)
    return _cone_embed(uv, half_angle=_CONE_HALF_ANGLE), faces, uv


def wave_sheet_with_holes(*, n=3000, holes=2, seed=0, amplitude=0.5):
    """A non-developable heightfield ``z = a sin(x) cos(y)`` with round holes.

    A structured grid over ``[0, 2 pi]^2`` (no Delaunay, so even a million
    vertices are quick to make), each square split along the same
    diagonal; triangles whose centroid falls in a hole are dropped, then
    unreferenced vertices.  Hole ``k`` sits in its own cell of a
    ``ceil(sqrt(holes))``-square layout (cells picked and centres offset by
    ``seed``), radius a quarter of the cell, so holes never touch each other
    or the border.

    Parameters
    ----------
    n : int
        Approximate number of vertices.
    holes : int
        Number of holes.
    seed : int
        Seed of the hole placement.
    amplitude : float
        ``a``.

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        Counter-clockwise seen from +z.
    uv_true : None
        The surface is not developable.
    """
    rng = np.random.default_rng(seed)
    holes = int(holes)
    if holes < 0:
        raise ValueError(f"holes must be >= 0, got {holes!r}")
    side = 2.0 * np.pi
    cells = int(np.ceil(np.sqrt(holes))) if holes else 1
    # Grid a bit denser to make up for the vertices the holes remove.
    kept = 1.0 - holes * np.pi / (16.0 * cells * cells)
    k = max(round(np.sqrt(n / kept)), 4)
    g = np.linspace(0.0, side, k)
    gx, gy = np.meshgrid(g, g)
    xy = np.stack([gx.ravel(), gy.ravel()], axis=1)

    idx = np.arange(k * k, dtype=np.int64).reshape(k, k)  # [row=y, col=x]
    a = idx[:-1, :-1].ravel()
    b = idx[:-1, 1:].ravel()
    c = idx[1:, 1:].ravel()
    d = idx[1:, :-1].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])

    if holes:
        cell = side / cells
        pick = rng.permutation(cells * cells)[:holes]
        centre = (np.stack([pick % cells, pick // cells], axis=1) + 0.5) * cell
        centre += rng.uniform(-0.1, 0.1, size=centre.shape) * cell
        radius = 0.25 * cell
        cent = xy[faces].mean(axis=1)
        d2 = ((cent[:, None, :] - centre[None, :, :]) ** 2).sum(axis=2)
        faces = faces[np.all(d2 >= radius**2, axis=1)]

    z = amplitude * np.sin(xy[:, 0]) * np.cos(xy[:, 1])
    vertices = np.concatenate([xy, z[:, None]], axis=1)
    vertices, faces = _compact(vertices, faces)
    return vertices, faces, None


def _cell_holes(holes, length, width, rng):
    """Round holes in their own cells of a grid over ``[0, length] x [0, width]``.

    The grid has ``cols = ceil(sqrt(holes * length / width))`` columns and
    ``ceil(holes / cols)`` rows; ``holes`` cells are picked by ``rng``, each
    hole's centre offset from its cell's by up to a tenth of the cell, radius
    a quarter of the cell's shorter side.  Holes never touch each other or
    the border.

    Returns
    -------
    ellipses : list of (cx, cy, r, r)
    """
    holes = int(holes)
    if holes < 0:
        raise ValueError(f"holes must be >= 0, got {holes!r}")
    if holes == 0:
        return []
    cols = int(np.ceil(np.sqrt(holes * length / width)))
    rows = int(np.ceil(holes / cols))
    cell = np.array([length / cols, width / rows])
    pick = rng.permutation(cols * rows)[:holes]
    centre = (np.stack([pick % cols, pick // cols], axis=1) + 0.5) * cell
    centre += rng.uniform(-0.1, 0.1, size=centre.shape) * cell
    radius = 0.25 * float(cell.min())
    return [(float(cx), float(cy), radius, radius) for cx, cy in centre]


def delaunay_wave_sheet_with_holes(*, n=3000, holes=3, seed=0, jitter=0.3, amplitude=0.15):
    """A heightfield ``z = a sin(3x) cos(2y)`` on the unit square, Delaunay, round holes.

    Not developable.  The counterpart of :func:`wave_sheet_with_holes`
    without its structure: the interior grid points are jittered and the 2D
    points triangulated by :class:`scipy.spatial.Delaunay`, so the diagonals
    of the grid squares go either way, at random.  Every boundary curve (the square and each
    hole's circle) is sampled at the grid spacing; the holes are placed as
    in :func:`_cell_holes` (cells and offsets from ``seed``).

    Parameters
    ----------
    n : int
        Approximate number of vertices.
    holes : int
        Number of holes.
    seed : int
        Seed of the jitter and of the hole placement.
    jitter : float
        Interior-point jitter, fraction of the spacing (``<= 0.4``).
    amplitude : float
        ``a``.

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        Counter-clockwise seen from +z.
    uv_true : None
        The surface is not developable.
    """
    rng = np.random.default_rng(seed)
    ellipses = _cell_holes(holes, 1.0, 1.0, rng)
    # _rect_domain's default_rng(rng) is rng itself: one stream for both.
    xy, faces = _rect_domain(1.0, 1.0, n, jitter, rng, ellipses=ellipses)
    z = amplitude * np.sin(3.0 * xy[:, 0]) * np.cos(2.0 * xy[:, 1])
    return np.concatenate([xy, z[:, None]], axis=1), faces, None


#: :func:`cylinder_patch_with_holes`: the flat domain is ``_PATCH_LENGTH``
#: x 1, rolled by ``_PATCH_TURN`` (90 degrees) about an axis along y.
_PATCH_LENGTH = 2.0
_PATCH_TURN = 0.5 * np.pi


def cylinder_patch_with_holes(*, n=3000, holes=3, seed=0, jitter=0.2):
    """A 2 x 1 sheet with round holes, gently rolled by 90 degrees around a cylinder.

    Developable (so ``uv_true`` is exact) and only gently curved: the
    radius is the length over the turn, ``2 / (pi / 2) ~ 1.27``, so a
    stretch-minimizing map can come close to an isometry.  A jittered grid triangulated by
    Delaunay, every boundary curve sampled at the grid spacing; the holes
    are placed as in :func:`_cell_holes` (cells and offsets from ``seed``).

    Parameters
    ----------
    n : int
        Approximate number of vertices.
    holes : int
        Number of holes.
    seed : int
        Seed of the jitter and of the hole placement.
    jitter : float
        Interior-point jitter, fraction of the spacing (``<= 0.4``).

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        Counter-clockwise in ``uv_true``; the normals point away from the
        cylinder's axis.
    uv_true : (n, 2) float64
    """
    rng = np.random.default_rng(seed)
    ellipses = _cell_holes(holes, _PATCH_LENGTH, 1.0, rng)
    uv, faces = _rect_domain(_PATCH_LENGTH, 1.0, n, jitter, rng, ellipses=ellipses)
    radius = _PATCH_LENGTH / _PATCH_TURN
    return _cylinder_embed(uv, radius=radius, width=1.0), faces, uv
