"""Combinatorial facts about a triangle mesh: edges, rings, loops, components.

Everything here is vectorized numpy/scipy; nothing loops over vertices or
faces in Python.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph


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
    key = np.sort(half, axis=1)
    edges, inverse, counts = np.unique(
        key, axis=0, return_inverse=True, return_counts=True
    )
    return edges, counts, inverse.reshape(-1)


def boundary_edges(faces):
    """Directed boundary half-edges (used by exactly one face).

    Returns
    -------
    (b, 2) int64
        Half-edges in the orientation of their face.
    """
    half = directed_edges(faces)
    _, counts, inverse = edge_counts(faces)
    return half[counts[inverse] == 1]


def boundary_loops(faces):
    """Boundary loops as vertex sequences.

    Assumes a manifold boundary (each boundary vertex has exactly one
    outgoing boundary half-edge); call :func:`boundary_is_manifold` first.

    Returns
    -------
    list of (k,) int64 arrays
    """
    bedges = boundary_edges(faces)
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


def edge_length_graph(vertices, faces):
    """Edge graph weighted by 3D edge length, for geodesic distances.

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix of float64
    """
    edges, _, _ = edge_counts(faces)
    length = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
    # Coincident vertices (duplicate positions) must stay connected: a zero
    # weight would read as "no edge" in a sparse graph.
    length = np.maximum(length, 1e-300)
    n = len(vertices)
    g = sp.coo_matrix(
        (np.concatenate([length, length]),
         (np.concatenate([edges[:, 0], edges[:, 1]]),
          np.concatenate([edges[:, 1], edges[:, 0]]))),
        shape=(n, n),
    )
    return g.tocsr()


def connected_components(faces, n_vertices):
    """Connected components of the faces (through shared vertices).

    Returns
    -------
    n_components : int
    labels : (n,) int
        Component of each vertex (unreferenced vertices get their own).
    """
    return csgraph.connected_components(
        vertex_adjacency(faces, n_vertices), directed=False
    )


def orientation_consistent(faces):
    """True when every interior edge is traversed once in each direction."""
    half = directed_edges(faces)
    _, counts, inverse = edge_counts(faces)
    # A consistently oriented interior edge appears once as (a, b) with a<b
    # and once as (b, a): the number of "forward" half-edges per edge is 1.
    forward = (half[:, 0] < half[:, 1]).astype(np.int64)
    fwd_per_edge = np.bincount(inverse, weights=forward, minlength=len(counts))
    return bool(np.all(fwd_per_edge[counts == 2] == 1))


def face_normals(vertices, faces):
    """Unnormalized face normals (length = twice the area).

    Returns
    -------
    (m, 3) float64
    """
    v = vertices[faces]
    return np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])


def face_areas(vertices, faces):
    """Area of each triangle, shape (m,)."""
    return 0.5 * np.linalg.norm(face_normals(vertices, faces), axis=1)
