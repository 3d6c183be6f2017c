"""Combinatorial facts about a triangle mesh: edges, rings, loops, components.

Everything here is vectorized numpy/scipy; nothing loops over vertices or
faces in Python.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from hlle_uv import _native as native

_library = native.load("topology")


def index_dtype(largest):
    """int32 for index arrays whose values stay below ``largest``, if it fits, else int64."""
    return np.int32 if largest < np.iinfo(np.int32).max else np.int64


def directed_edges(faces):
    """Half-edges of every triangle.

    Parameters
    ----------
    faces : (m, 3) int

    Returns
    -------
    half_edges : (3m, 2) int64
        ``(a, b)`` for each corner, in face order: edges of face ``f`` are
        rows ``f``, ``m + f`` and ``2m + f``.
    """
    faces = np.asarray(faces, dtype=np.int64)
    return np.concatenate(
        [faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], axis=0
    )


def edge_counts(faces):
    """Undirected edges and how many faces use each.

    Returns
    -------
    edges : (e, 2) int64
        Sorted vertex pairs, unique.
    counts : (e,) int64
        Number of incident faces per edge.
    inverse : (3m,) int64
        Index into ``edges`` of each half-edge of :func:`directed_edges`.
    """
    half = directed_edges(faces)
    lo = np.minimum(half[:, 0], half[:, 1])
    hi = np.maximum(half[:, 0], half[:, 1])
    if len(lo) and lo.min() < 0:
        raise IndexError("negative vertex index in faces")
    edges, inverse, counts = unique_pairs(lo, hi, int(hi.max()) + 1 if len(hi) else 0)
    return edges, counts, inverse


def unique_pairs(major, minor, n_major):
    """``np.unique(keys, return_inverse=True, return_counts=True)`` of the keys
    ``major * base + minor`` (``0 <= minor < base``), as pairs: the same
    unique pairs in the same order, inverse and counts, without the sort.

    A counting sort by ``major`` (``0 <= major < n_major``) and a sort of
    each bucket by ``minor``, in one compiled pass: mesh edges and matrix
    patterns have a handful of entries per vertex, so the buckets are tiny
    and this is linear, where an argsort of all the keys is not.

    Parameters
    ----------
    major, minor : (k,) int
    n_major : int

    Returns
    -------
    unique : (u, 2) int64
        Distinct ``(major, minor)`` pairs, ascending.
    inverse : (k,) int64
    counts : (u,) int64
    """
    inverse = np.empty(len(major), dtype=np.int64)
    unique = np.empty((len(major), 2), dtype=np.int64)
    counts = np.empty(len(major), dtype=np.int64)
    u = _bucket_pairs(major, minor, int(n_major), inverse, unique, counts)
    return unique[:u], inverse, counts[:u]


_bucket_pairs_loop = native.declare(
    _library, "bucket_pairs", native.INT,
    native.INDICES, native.INDICES, native.INT, native.INT, native.INDICES_OUT,
    native.INDICES_OUT, native.INDICES_OUT, native.INDICES_OUT, native.INDICES_OUT)


def _bucket_pairs(major, minor, n_major, inverse, unique, counts):
    """:func:`unique_pairs` into ``inverse``, ``unique`` and ``counts``.

    Parameters
    ----------
    major, minor : (k,) int
    n_major : int
    inverse : (k,) int64, written
    unique : (k, 2) int64
        Its first ``u`` rows written.
    counts : (k,) int64
        Its first ``u`` entries written.

    Returns
    -------
    u : int
        The number of distinct pairs.
    """
    major = native.indices(major)
    # Scratch for the counting sort: bucket starts, and the keys in bucket order.
    start = np.empty(n_major + 1, dtype=np.int64)
    order = np.empty(len(major), dtype=np.int64)
    return _bucket_pairs_loop(major, native.indices(minor), len(major), n_major,
                              inverse, unique, counts, start, order)


def boundary_edges(faces, *, edges=None):
    """Directed boundary half-edges (used by exactly one face).

    Parameters
    ----------
    faces : (m, 3) int
    edges : tuple, optional
        :func:`edge_counts` of ``faces``, if the caller has it already.

    Returns
    -------
    (b, 2) int64
        Half-edges in the orientation of their face.
    """
    half = directed_edges(faces)
    _, counts, inverse = edge_counts(faces) if edges is None else edges
    return half[counts[inverse] == 1]


def boundary_loops(faces, *, edges=None):
    """Boundary loops as vertex sequences.

    Assumes a manifold boundary (each boundary vertex has exactly one
    outgoing boundary half-edge); call :func:`boundary_is_manifold` first.

    Parameters
    ----------
    faces : (m, 3) int
    edges : tuple, optional
        :func:`edge_counts` of ``faces``, if the caller has it already.

    Returns
    -------
    list of (k,) int64 arrays
    """
    bedges = boundary_edges(faces, edges=edges)
    if len(bedges) == 0:
        return []
    nxt = dict(zip(bedges[:, 0].tolist(), bedges[:, 1].tolist()))
    loops = []
    seen = set()
    # Loops are few (a handful per mesh), so walking them is cheap even for
    # a million-vertex mesh: the walk is linear in the boundary length.
    for start in bedges[:, 0].tolist():
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        v = nxt[start]
        while v != start and v not in seen:
            loop.append(v)
            seen.add(v)
            v = nxt.get(v, start)
        loops.append(np.asarray(loop, dtype=np.int64))
    return loops


def outer_loop(vertices, loops):
    """Index of the longest boundary loop in 3D: the outer boundary of a surface with holes.

    Parameters
    ----------
    vertices : (n, 3) float
    loops : list of (k,) int arrays
        From :func:`boundary_loops`; at least one.

    Returns
    -------
    int
    """
    lengths = [np.linalg.norm(vertices[lp] - vertices[np.roll(lp, -1)], axis=1).sum()
               for lp in loops]
    return int(np.argmax(lengths))


def seal_holes(vertices, faces, loops, *, which=None):
    """Close boundary loops with fans of triangles: by default every loop but the outer one.

    Each sealed loop gets one new vertex at the centroid of its vertices,
    joined to every loop edge by a triangle oriented like the faces (loops
    run along their faces' half-edges, see :func:`boundary_loops`).  A map
    of the sealed surface that keeps every triangle positive cannot let a
    hole cross itself or another hole.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    loops : list of (k,) int arrays
        From :func:`boundary_loops`.
    which : sequence of int, optional
        Indices into ``loops`` of the loops to seal, in this order; default
        all but :func:`outer_loop` (none when there is a single loop).

    Returns
    -------
    vertices : (n + h, 3) float64
        The input vertices, then one centroid per sealed loop.
    faces : (m + f, 3) int64
        The input faces, then the fans.
    sealed : list of int
        Indices into ``loops`` of the sealed loops, in the order of the
        new vertices.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if which is None:
        if len(loops) < 2:
            return vertices, faces, []
        keep = outer_loop(vertices, loops)
        which = [k for k in range(len(loops)) if k != keep]
    sealed = [int(k) for k in which]
    if not sealed:
        return vertices, faces, []
    centres, fans = [], []
    for k in sealed:
        loop = loops[k]
        centre = len(vertices) + len(centres)
        centres.append(vertices[loop].mean(axis=0))
        # Loop edge a -> b is a face's half-edge, so the fan uses b -> a.
        fans.append(np.stack([np.roll(loop, -1), loop, np.full(len(loop), centre)], axis=1))
    return np.vstack([vertices, centres]), np.vstack([faces] + fans), sealed


def boundary_is_manifold(faces):
    """True when every boundary vertex has one outgoing boundary half-edge."""
    bedges = boundary_edges(faces)
    if len(bedges) == 0:
        return True
    _, out_counts = np.unique(bedges[:, 0], return_counts=True)
    _, in_counts = np.unique(bedges[:, 1], return_counts=True)
    return bool(out_counts.max() == 1 and in_counts.max() == 1)


def vertex_adjacency(faces, n_vertices):
    """Symmetric vertex-vertex adjacency of the edge graph.

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix of int8
        ``A[i, j] = 1`` when ``i`` and ``j`` share an edge.
    """
    half = directed_edges(faces)
    rows = np.concatenate([half[:, 0], half[:, 1]])
    cols = np.concatenate([half[:, 1], half[:, 0]])
    adj = sp.csr_matrix(
        (np.ones(len(rows), dtype=np.int8), (rows, cols)),
        shape=(n_vertices, n_vertices),
    )
    adj.data[:] = 1
    return adj


def edge_length_graph(vertices, faces, *, edges=None):
    """Edge graph weighted by 3D edge length, for geodesic distances.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    edges : tuple, optional
        :func:`edge_counts` of ``faces``, if the caller has it already.

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix of float64
    """
    edges, _, _ = edge_counts(faces) if edges is None else edges
    length = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
    # Coincident vertices (duplicate positions) must stay connected: a zero
    # weight would read as "no edge" in a sparse graph.
    length = np.maximum(length, 1e-300)
    n = len(vertices)
    if len(edges) and (edges[:, 0] >= edges[:, 1]).any():
        raise ValueError("edges must be pairs (low, high), as edge_counts gives them")
    # Written straight in canonical CSR order (what scipy's COO conversion
    # would give, array for array), with no COO matrix to build and convert.
    index = index_dtype(max(n, 2 * len(edges)) + 1)
    indptr = np.empty(n + 1, dtype=index)
    indices = np.empty(2 * len(edges), dtype=index)
    data = np.empty(2 * len(edges))
    symmetric_rows(edges, length, indptr, indices, data)
    return sp.csr_matrix((data, indices, indptr), shape=(n, n))


symmetric_rows_loops = {
    np.dtype(np.int64): native.declare(
        _library, "symmetric_rows", None, native.INDICES, native.REALS, native.INT, native.INT,
        native.INDICES_OUT, native.INDICES_OUT, native.REALS_OUT),
    np.dtype(np.int32): native.declare(
        _library, "symmetric_rows_int32", None, native.INDICES, native.REALS, native.INT,
        native.INT, native.INDICES32_OUT, native.INDICES32_OUT, native.REALS_OUT),
}


def symmetric_rows(pairs, weight, indptr, indices, data):
    """CSR rows of the symmetric matrix with ``weight[k]`` at ``pairs[k]`` and
    its mirror, for (low, high) pairs sorted by (low, high): each row's
    entries come out sorted, those below the diagonal (from earlier pairs)
    first.

    Parameters
    ----------
    pairs : (e, 2) int
    weight : (e,) float
    indptr : (n + 1,) int32 or int64, written
    indices : (2e,) of indptr's type, written
    data : (2e,) float64, written
    """
    pairs = native.indices(pairs)
    symmetric_rows_loops[indptr.dtype](pairs, native.reals(weight), len(pairs),
                                        len(indptr) - 1, indptr, indices, data)


_components_loop = native.declare(
    _library, "components", native.INT, native.INT, native.INDICES, native.INDICES, native.INT,
    native.INDICES_OUT, native.INDICES_OUT)


def graph_components(n, a, b):
    """Connected components of the undirected graph with edges ``(a[i], b[i])``.

    One union-find pass over the edges, with no sparse matrix to build
    first (as scipy's csgraph would need).

    Parameters
    ----------
    n : int
        Number of nodes.
    a, b : (k,) int
        Edge ends, in ``[0, n)``.

    Returns
    -------
    n_components : int
    labels : (n,) int64
        Component of each node, numbered by each component's lowest node
        (as scipy's ``connected_components`` numbers them).
    """
    a, b = native.indices(a), native.indices(b)
    if len(a) != len(b):
        raise ValueError("edge ends of different lengths")
    if len(a) and (min(a.min(), b.min()) < 0 or max(a.max(), b.max()) >= n):
        raise IndexError(f"edge end out of range for {n} nodes")
    labels = np.empty(n, dtype=np.int64)
    count = _components_loop(n, a, b, len(a), np.empty(n, dtype=np.int64), labels)
    return int(count), labels


def connected_components(faces, n_vertices):
    """Connected components of the faces (through shared vertices).

    Returns
    -------
    n_components : int
    labels : (n,) int64
        Component of each vertex (unreferenced vertices get their own),
        numbered by each component's lowest vertex.
    """
    faces = np.asarray(faces, dtype=np.int64)
    # Two edges per face (0-1, 1-2) connect its three vertices just as well
    # as the full adjacency, at a third of the graph.
    return graph_components(n_vertices, np.concatenate([faces[:, 0], faces[:, 1]]),
                            np.concatenate([faces[:, 1], faces[:, 2]]))


def orientation_consistent(faces):
    """True when every interior edge is traversed once in each direction."""
    half = directed_edges(faces)
    _, counts, inverse = edge_counts(faces)
    # A consistently oriented interior edge appears once as (a, b) with a<b
    # and once as (b, a): the number of "forward" half-edges per edge is 1.
    forward = (half[:, 0] < half[:, 1]).astype(np.int64)
    fwd_per_edge = np.bincount(inverse, weights=forward, minlength=len(counts))
    return bool(np.all(fwd_per_edge[counts == 2] == 1))


def _interior_pairs(counts, inverse):
    """The two half-edges of every edge that has exactly two faces.

    Parameters
    ----------
    counts, inverse
        From :func:`edge_counts`.

    Returns
    -------
    h1, h2 : (k,) int64
        Half-edge indices (``h1 < h2``), one pair per such edge, in edge
        order.
    """
    interior = np.flatnonzero(counts[inverse] == 2)
    order = interior[np.argsort(inverse[interior], kind="stable")]
    return order[0::2], order[1::2]


def nonmanifold_vertices(faces, n_vertices, *, edges=None):
    """Vertices whose incident faces do not form one edge-connected fan.

    A bowtie vertex (two fans touching at a point) is flagged, including a
    boundary vertex shared by two boundary fans.  Assumes every edge has at
    most two faces (check non-manifold edges first).

    Parameters
    ----------
    faces : (m, 3) int
    n_vertices : int
    edges : tuple, optional
        :func:`edge_counts` of ``faces``, if the caller has it already.

    Returns
    -------
    (k,) int64
        Indices of the non-manifold vertices, sorted.
    """
    faces = native.vertex_indices(faces, n_vertices)
    m = len(faces)
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    _, counts, inverse = edge_counts(faces) if edges is None else edges
    # One compiled pass: each interior edge links the corners of its two
    # faces that sit on the same vertex, union-find joins the links into
    # fans, and a vertex with more than one fan is a bowtie.
    out = np.empty(n_vertices, dtype=np.int64)
    count = _nonmanifold_loop(faces, m, native.indices(counts), native.indices(inverse),
                              len(counts), n_vertices, np.empty(len(counts), dtype=np.int64),
                              np.empty(3 * m, dtype=np.int64),
                              np.empty(n_vertices, dtype=np.int64), out)
    return out[:count].copy()


_nonmanifold_loop = native.declare(
    _library, "nonmanifold_vertices", native.INT, native.INDICES, native.INT, native.INDICES,
    native.INDICES, native.INT, native.INT, native.INDICES_OUT, native.INDICES_OUT,
    native.INDICES_OUT, native.INDICES_OUT)


def orientation_flips(faces, *, weights=None, edges=None):
    """Faces to flip for a consistent orientation, or None if impossible.

    Propagates orientation over the face-adjacency graph (faces sharing an
    edge) with a breadth-first tree, then resolves each face's parity
    relative to its root by pointer jumping: O(log depth) numpy steps.  In
    every edge-connected patch the orientation carrying the larger total
    weight (e.g. area) is kept.  Assumes every edge has at most two faces.

    Parameters
    ----------
    faces : (m, 3) int
    weights : (m,) float, optional
        Vote of each face for its original orientation (default: 1).
    edges : tuple, optional
        :func:`edge_counts` of ``faces``, if the caller has it already.

    Returns
    -------
    flip : (m,) bool or None
        Faces whose winding must be reversed; None when the surface is not
        orientable (a Moebius-like loop of flips).
    """
    faces = np.asarray(faces, dtype=np.int64)
    m = len(faces)
    if m == 0:
        return np.zeros(0, dtype=bool)
    weights = np.ones(m) if weights is None else np.asarray(weights, float)
    _, counts, inverse = edge_counts(faces) if edges is None else edges
    h1, h2 = _interior_pairs(counts, inverse)
    f1, f2 = h1 % m, h2 % m
    # Half-edge j*m + f starts at faces[f, j] (see directed_edges), so the
    # column-major corners give the start vertices without building them.
    start_vertex = faces.T.reshape(-1)
    # Same direction along the shared edge means the two faces disagree.
    parity = (start_vertex[h1] == start_vertex[h2]).astype(np.int8)
    if not parity.any():
        # Already consistent, as nearly every file is: nothing to propagate,
        # and the graph searches below, the costly part, are skipped.
        return np.zeros(m, dtype=bool)

    # A virtual root (node m) linked to one face of every patch makes a
    # single BFS cover all patches.
    n_patch, patch = graph_components(m, f1, f2)
    first = np.full(n_patch, m, dtype=np.int64)
    np.minimum.at(first, patch, np.arange(m))
    rows = np.concatenate([f1, f2, np.full(n_patch, m), first])
    cols = np.concatenate([f2, f1, first, np.full(n_patch, m)])
    # Store parity + 1 so a zero parity is not dropped as a sparse zero.
    vals = np.concatenate([parity, parity, np.zeros(2 * n_patch, np.int8)]) + 1
    graph = sp.csr_matrix((vals, (rows, cols)), shape=(m + 1, m + 1))
    _, pred = csgraph.breadth_first_order(
        graph, m, directed=False, return_predecessors=True
    )
    pred = pred[:m].astype(np.int64)
    up = np.asarray(graph[np.arange(m), pred]).reshape(-1).astype(np.int8) - 1
    ptr = np.append(pred, m)
    acc = np.append(up, np.int8(0))
    # Pointer jumping: after k rounds acc[f] is the parity of the path from
    # f up 2**k steps; the root is its own parent, so it converges.
    while np.any(ptr != m):
        acc = acc ^ acc[ptr]
        ptr = ptr[ptr]
    flip = acc[:m].astype(bool)
    if np.any((flip[f1] ^ flip[f2]) != parity.astype(bool)):
        return None
    flipped_weight = np.bincount(patch, weights=weights * flip, minlength=n_patch)
    total = np.bincount(patch, weights=weights, minlength=n_patch)
    invert = flipped_weight > total - flipped_weight
    return flip ^ invert[patch]
