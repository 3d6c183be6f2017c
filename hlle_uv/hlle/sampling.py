"""A well-spread vertex sample with neighbourhoods that follow the surface.

Euclidean nearest neighbours jump between the layers of a swiss roll, so
the sample's neighbourhoods come from geodesic (edge-graph) Voronoi cells:
two samples are neighbours when their cells touch across a mesh edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from hlle_uv import _native as native
from hlle_uv.geometry import measures, topology

_library = native.load("sampling")


@dataclass(frozen=True)
class Sample:
    """Sample vertices and their geodesic Voronoi cells.

    Attributes
    ----------
    vertices : (s,) int64
        Indices of the sample vertices in the full mesh, sorted.
    cell : (n,) int64
        For every mesh vertex, the position in ``vertices`` of its nearest
        sample along the surface.
    distance : (n,) float64
        That geodesic (edge-graph) distance.
    adjacency : (s, s) scipy.sparse.csr_matrix of bool
        Samples whose cells share a mesh edge.
    """

    vertices: np.ndarray
    cell: np.ndarray
    distance: np.ndarray
    adjacency: sp.csr_matrix

    @property
    def n_samples(self) -> int:
        return len(self.vertices)


def _voxel_representatives(points, candidates, spacing):
    """One candidate per occupied voxel: the one nearest the voxel centre."""
    p = points[candidates]
    cells = np.floor(p / spacing).astype(np.int64)
    offset = p / spacing - cells - 0.5
    closeness = np.sum(offset * offset, axis=1)
    # Sort by voxel, then by closeness; the first of each voxel wins.  The
    # voxel as one key sorts the same as its three cell indices, and one
    # key sorts several times faster than three: a stable sort by it keeps
    # each voxel's candidates in their order, so its first nearest one is
    # the one the sort by (voxel, closeness) puts first.
    key = _voxel_keys(cells)
    if key is not None:
        order = np.argsort(key, kind="stable")
        return candidates[order[_first_nearest(key[order], closeness[order])]]
    order = np.lexsort((closeness, cells[:, 2], cells[:, 1], cells[:, 0]))
    c = cells[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = np.any(c[1:] != c[:-1], axis=1)
    return candidates[order[first]]


def _voxel_keys(cells):
    """One int64 per (x, y, z) voxel cell, ordered as the cells are, or None
    where the cells' bounding box has too many for int64.

    Parameters
    ----------
    cells : (k, 3) int64

    Returns
    -------
    (k,) int64 or None
    """
    if not len(cells):
        return np.zeros(0, dtype=np.int64)
    cells = cells - cells.min(axis=0)
    extent = cells.max(axis=0) + 1
    if float(np.prod(extent.astype(np.float64))) >= 2.0 ** 62:
        return None
    return (cells[:, 0] * extent[1] + cells[:, 1]) * extent[2] + cells[:, 2]


_first_nearest_loop = native.declare(
    _library, "first_nearest", native.INT,
    native.INDICES, native.REALS, native.INT, native.INDICES_OUT)


def _first_nearest(key, closeness):
    """Positions of the first smallest ``closeness`` in each run of equal ``key``.

    Parameters
    ----------
    key : (k,) int
    closeness : (k,) float

    Returns
    -------
    (r,) int64
        One position per run, ascending.
    """
    key = native.indices(key)
    out = np.empty(len(key), dtype=np.int64)
    runs = _first_nearest_loop(key, native.reals(closeness), len(key), out)
    return out[:runs]


#: Voxel counts use an occupancy grid up to this many cells of the points'
#: bounding box (one byte each), and sort the keys beyond.
_GRID_CELLS = 1 << 26


def _voxel_count(points, spacing):
    """How many voxels of size ``spacing`` hold a point (what
    :func:`_voxel_representatives` would return, without sorting)."""
    # Marked in a grid over the bounding box in one compiled pass, instead
    # of np.unique's sort: the spacing's bisection counts eight times or so,
    # and those sorts would be much of the sample's cost.
    count = _occupied_cells(points, float(spacing), _GRID_CELLS)
    if count >= 0:
        return int(count)
    cells = np.floor(points / spacing).astype(np.int64)
    keys = _voxel_keys(cells)
    if keys is not None:
        return len(np.unique(keys))
    return len(np.unique(cells, axis=0))


_cell_bounds = native.declare(
    _library, "cell_bounds", None,
    native.REALS, native.INT, native.REAL, native.INDICES_OUT, native.INDICES_OUT)
_count_cells = native.declare(
    _library, "count_cells", native.INT,
    native.REALS, native.INT, native.REAL, native.INDICES, native.INDICES, native.BYTES_OUT)


def _occupied_cells(points, spacing, limit):
    """Distinct ``floor(points / spacing)`` cells (the same cells as numpy's
    floor of the same quotient), or -1 when the cells' bounding box has more
    than ``limit`` of them.

    Parameters
    ----------
    points : (n, 3) float
    spacing : float
    limit : int

    Returns
    -------
    int
    """
    points = native.reals(points)
    n = len(points)
    if n == 0:
        return 0
    low = np.empty(3, dtype=np.int64)
    high = np.empty(3, dtype=np.int64)
    _cell_bounds(points, n, spacing, low, high)
    extent = high - low + 1
    if float(extent[0]) * float(extent[1]) * float(extent[2]) > limit:
        return -1
    occupied = np.zeros(int(extent[0] * extent[1] * extent[2]), dtype=np.uint8)
    return _count_cells(points, n, spacing, low, extent, occupied)


def _voxel_spacing(points, guess, n_samples):
    """Voxel size whose representatives number about ``n_samples``.

    Voxel counts fall as the size grows; a few bisection steps on its log,
    from ``guess``, hit the requested count within 1% (or come as close as
    24 steps get).

    Returns
    -------
    spacing : float
    count : int
        The number of representatives at exactly that spacing.
    """
    lo, hi = guess / 4, guess * 4
    for _ in range(24):
        mid = np.sqrt(lo * hi)
        count = _voxel_count(points, mid)
        if abs(count - n_samples) <= max(1, n_samples // 100):
            break
        if count > n_samples:
            lo = mid
        else:
            hi = mid
    # The spacing that was counted, not the midpoint of the narrowed bounds:
    # when the first guess hit, that midpoint was half of it and the sample
    # twice as large (8,342 of camelhead's vertices for 4,000 asked).
    return mid, count


def geodesic_sample(vertices, faces, *, n_samples, graph=None, areas=None, max_rounds=8):
    """Pick about ``n_samples`` well-spread vertices and their Voronoi cells.

    The spacing is chosen so that voxel clustering yields the requested
    count; every vertex farther than that spacing (along the surface) from
    all samples gets a sample of its own in a further round, so layers that
    share a voxel (a tightly rolled sheet) are still covered.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    n_samples : int
        Requested sample size; the result is within a few percent of it.
    graph : (n, n) sparse, optional
        Edge-length graph (:func:`hlle_uv.geometry.topology.edge_length_graph`).
    areas : (m,) float, optional
        :func:`hlle_uv.geometry.measures.face_areas`, if the caller has them.

    Returns
    -------
    Sample
    """
    n = len(vertices)
    if graph is None:
        graph = topology.edge_length_graph(vertices, faces)
    if n_samples >= n:
        samples = np.arange(n)
        cell = np.arange(n)
        return Sample(samples, cell, np.zeros(n), _cell_adjacency(faces, cell, n))
    everything = np.arange(n)
    lo = vertices.min(axis=0)
    pts = vertices - lo
    if areas is None:
        areas = measures.face_areas(vertices, faces)
    area = float(areas.sum())
    spacing, _ = _voxel_spacing(pts, np.sqrt(area / n_samples), n_samples)
    samples = np.sort(_voxel_representatives(pts, everything, spacing))
    dist, _, source = csgraph.dijkstra(
        graph, directed=False, indices=samples, min_only=True, return_predecessors=True,
    )
    for _ in range(max_rounds):
        uncovered = np.flatnonzero(dist > spacing)
        if len(uncovered) == 0:
            break
        extra = np.setdiff1d(_voxel_representatives(pts, uncovered, spacing), samples)
        # Only what the new samples are closer to changes, and nothing
        # farther than the farthest vertex is now: a search from them alone,
        # cut off there, instead of a search from every sample again for
        # what is often a single extra one.  A vertex as close to a new
        # sample as to its own keeps its own.
        near, _, near_source = csgraph.dijkstra(
            graph, directed=False, indices=extra, min_only=True, return_predecessors=True,
            limit=float(dist.max()),
        )
        closer = near < dist
        dist[closer] = near[closer]
        source[closer] = near_source[closer]
        samples = np.union1d(samples, extra)
    position = np.full(n, -1, dtype=np.int64)
    position[samples] = np.arange(len(samples))
    cell = position[source]
    return Sample(samples.astype(np.int64), cell, dist,
                  _cell_adjacency(faces, cell, len(samples)))


def _cell_adjacency(faces, cell, n_cells):
    """Cells that share a mesh edge, as a symmetric boolean matrix.

    The distinct cell pairs, then their rows written straight in canonical
    CSR order (the arrays scipy's COO conversion would give, without its
    sort).
    """
    half = topology.directed_edges(faces)
    a, b = cell[half[:, 0]], cell[half[:, 1]]
    cross = a != b
    a, b = a[cross], b[cross]
    pairs, _, _ = topology.unique_pairs(np.minimum(a, b), np.maximum(a, b), n_cells)
    index = topology.index_dtype(max(n_cells, 2 * len(pairs)) + 1)
    indptr = np.empty(n_cells + 1, dtype=index)
    indices = np.empty(2 * len(pairs), dtype=index)
    topology.symmetric_rows(pairs, np.ones(len(pairs)), indptr, indices,
                             np.empty(2 * len(pairs)))
    return sp.csr_matrix((np.ones(len(indices), dtype=bool), indices, indptr),
                         shape=(n_cells, n_cells))


def cell_normals(vertices, faces, sample):
    """Area-weighted normal of each sample's Voronoi cell, shape (s, 3).

    A cell's normal averages over many faces, so it is a steadier tangent
    plane for the coarse neighbourhood than the sample vertex's own normal.
    """
    fn = measures.face_normals(vertices, faces)
    # Each face votes for the cell of its first corner: cells are many
    # faces wide, so the choice of corner does not matter.
    normals = np.zeros((sample.n_samples, 3))
    np.add.at(normals, sample.cell[faces[:, 0]], fn)
    length = np.linalg.norm(normals, axis=1)
    bad = length == 0
    normals[bad] = measures.vertex_normals(vertices, faces)[sample.vertices[bad]]
    length[bad] = 1.0
    return normals / length[:, None]


def dual_triangles(faces, sample):
    """The sample's coarse triangulation: one triangle per Voronoi corner.

    Every mesh face whose three corners lie in three different cells marks
    a point where those cells meet; its triple of samples, oriented like
    that face, is a coarse triangle (duplicates dropped).  For a sampling
    that resolves the surface this is the geodesic Delaunay triangulation,
    a manifold with the mesh's holes; :func:`is_clean_surface` tells.

    Parameters
    ----------
    faces : (m, 3) int
    sample : Sample

    Returns
    -------
    (k, 3) int64
        Indices into ``sample.vertices``.
    """
    corners = sample.cell[np.asarray(faces)]
    distinct = ((corners[:, 0] != corners[:, 1]) & (corners[:, 1] != corners[:, 2])
                & (corners[:, 0] != corners[:, 2]))
    triples = corners[distinct]
    _, first = np.unique(np.sort(triples, axis=1), axis=0, return_index=True)
    return triples[np.sort(first)].astype(np.int64)


def is_clean_surface(faces, n_vertices, n_loops):
    """Whether coarse faces form a consistently oriented manifold surface.

    Every vertex used, every edge in one or two faces, every vertex one
    fan, one orientation throughout, one piece, and ``n_loops`` boundary
    loops (the fine mesh's holes, none lost or added).
    """
    if len(faces) == 0 or len(np.unique(faces)) != n_vertices:
        return False
    _, counts, _ = topology.edge_counts(faces)
    if counts.max() > 2 or len(topology.nonmanifold_vertices(faces, n_vertices)):
        return False
    flips = topology.orientation_flips(faces)
    if flips is None or np.any(flips):
        return False
    if topology.connected_components(faces, n_vertices)[0] != 1:
        return False
    return len(topology.boundary_loops(faces)) == n_loops

