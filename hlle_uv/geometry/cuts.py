"""Cut graphs: seams that leave every part of a surface flattenable in one piece.

hlle-uv flattens a connected, orientable surface of genus 0 with any
number of holes as one chart.  A handle (genus g > 0) has no such map;
cutting along a system of 2g loops through one point removes the handles
and keeps the surface connected, and the cut's two sides become a new
hole.  A closed surface of genus 0 needs a hole to begin with: one seam
along a shortest path between two far-apart vertices.

The loops come from the tree-cotree decomposition (Eppstein 2003): a
spanning tree ``T`` of the vertices, a spanning tree ``C`` of the faces'
dual graph through edges not in ``T`` (each hole counted as one more
face, so holes are kept, not cut), and the ``2g`` edges in neither, each
of which closes one loop with its two tree paths.  ``T`` is a shortest
path tree by 3D edge length, and ``C`` a maximum spanning tree by the
length of each edge's loop, which leaves the shortest loops over
(Erickson and Whittlesey 2005, greedy homotopy generators).

:func:`cut_open` then duplicates the vertices along the seams: each
wedge of triangles around a vertex that no seam crosses gets its own
copy, so the positions are unchanged and the mesh gains the seams as
boundary.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from hlle_uv.geometry import topology


def _edge_faces(faces, counts, inverse, n_edges):
    """The (up to) two faces of each edge: (e, 2) int64, -1 where there is none."""
    m = len(faces)
    face_of_half = np.tile(np.arange(m, dtype=np.int64), 3)
    order = np.argsort(inverse, kind="stable")
    first = np.searchsorted(inverse[order], np.arange(n_edges))
    out = np.full((n_edges, 2), -1, dtype=np.int64)
    out[:, 0] = face_of_half[order[first]]
    two = counts == 2
    out[two, 1] = face_of_half[order[first[two] + 1]]
    return out


#: Edges at a hole's rim count this many times their length in the tree.
#: A loop through two rim vertices of one hole, cut, would split the
#: surface there (the hole, a face of the filled surface, touches the cut
#: disk twice), and a seam along the rim would cut nothing.
RIM_PENALTY = 1e3


def _tree(vertices, edges, root, *, rim=None):
    """Shortest path tree by edge length: (distance (n,), parent (n,), -9999 at the root)."""
    n = len(vertices)
    length = np.maximum(np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1),
                        1e-300)
    if rim is not None:
        length = np.where(rim, RIM_PENALTY * length, length)
    graph = sp.coo_matrix((np.concatenate([length, length]),
                           (np.concatenate([edges[:, 0], edges[:, 1]]),
                            np.concatenate([edges[:, 1], edges[:, 0]]))), shape=(n, n)).tocsr()
    distance, parent = csgraph.dijkstra(graph, indices=root, return_predecessors=True)
    return distance, parent, length


def handle_loops(vertices, faces, *, root=None):
    """Edges of a cut graph that removes every handle of a connected surface.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
        One connected, orientable, edge-manifold surface, with or without
        boundary.
    root : int, optional
        The loops' common vertex (default: the vertex nearest the centroid).

    Returns
    -------
    (k, 2) int64
        Vertex pairs (low, high) of the cut's edges: the union of ``2g``
        loops through ``root``, with the tree parts no loop needs pruned;
        empty for genus 0.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    edges, counts, inverse = topology.edge_counts(faces)
    n, m, e = len(vertices), len(faces), len(edges)
    if root is None:
        used = np.unique(faces)
        root = int(used[np.argmin(np.linalg.norm(vertices[used] - vertices[used].mean(axis=0),
                                                 axis=1))])
    on_rim = np.zeros(n, dtype=bool)
    on_rim[edges[counts == 1].ravel()] = True
    distance, parent, length = _tree(vertices, edges, root,
                                     rim=on_rim[edges[:, 0]] | on_rim[edges[:, 1]])
    if not np.all(np.isfinite(distance[np.unique(faces)])):
        raise ValueError("the surface is not connected")
    # An edge is a tree edge when one end is the other's parent.
    in_tree = (parent[edges[:, 0]] == edges[:, 1]) | (parent[edges[:, 1]] == edges[:, 0])
    # Dual graph: faces, then one node per hole; boundary edges join their
    # face to their hole's node.
    sides = _edge_faces(faces, counts, inverse, e)
    loops = topology.boundary_loops(faces)
    hole_of_vertex = np.full(n, -1, dtype=np.int64)
    for k, loop in enumerate(loops):
        hole_of_vertex[loop] = m + k
    boundary = counts == 1
    sides[boundary, 1] = hole_of_vertex[edges[boundary, 0]]
    # Each non-tree edge's loop length; the cotree keeps the longest.
    loop_length = distance[edges[:, 0]] + distance[edges[:, 1]] + length
    candidates = np.flatnonzero(~in_tree)
    nodes = m + len(loops)
    weight = (loop_length.max() + 1.0) - loop_length[candidates]  # > 0: minimum = longest loops
    dual = sp.coo_matrix((weight, (sides[candidates, 0], sides[candidates, 1])),
                         shape=(nodes, nodes)).tocsr()
    cotree = csgraph.minimum_spanning_tree(dual).tocoo()
    chosen = set(zip(np.minimum(cotree.row, cotree.col).tolist(),
                     np.maximum(cotree.row, cotree.col).tolist(), strict=True))
    a, b = np.minimum(sides[candidates, 0], sides[candidates, 1]), \
        np.maximum(sides[candidates, 0], sides[candidates, 1])
    in_cotree = np.array([(int(x), int(y)) in chosen for x, y in zip(a, b, strict=True)],
                         dtype=bool)
    # Two faces joined by several dual edges: the spanning tree takes one.
    in_cotree &= _first_of_pair(a, b)
    leftover = candidates[~in_cotree]
    if not len(leftover):
        return np.zeros((0, 2), dtype=np.int64)
    return _reconnected(faces, n, _loops_through_root(edges, parent, leftover))


def _reconnected(faces, n, pairs):
    """``pairs`` without the seams that would cut the surface in pieces.

    A loop that runs through two rim vertices of one hole separates the
    surface between them (on the filled surface the hole is a face the cut
    disk meets twice).  Re-joining two pieces along one seam edge glues two
    surfaces of genus 0 along an arc, which keeps genus 0: the first seam
    edge found between each pair of pieces (union-find over the pieces) is
    left uncut.
    """
    new_faces, _ = cut_open(faces, n, pairs)
    count, piece = topology.connected_components(new_faces, int(new_faces.max()) + 1)
    if count == 1:
        return pairs
    face_piece = piece[new_faces[:, 0]]
    edges, counts, inverse = topology.edge_counts(faces)
    sides = _edge_faces(faces, counts, inverse, len(edges))
    at = np.searchsorted(edges[:, 0] * n + edges[:, 1], pairs[:, 0] * n + pairs[:, 1])
    root = list(range(len(face_piece)))

    def find(i):
        while root[i] != i:
            root[i] = root[root[i]]
            i = root[i]
        return i

    keep = np.ones(len(pairs), dtype=bool)
    for k, edge in enumerate(at):
        f1, f2 = sides[edge]
        if f2 < 0:
            continue
        a, b = find(int(face_piece[f1])), find(int(face_piece[f2]))
        if a != b:
            root[a] = b
            keep[k] = False
    return pairs[keep]


def _first_of_pair(a, b):
    """True for the first occurrence of each (a, b) pair."""
    key = a * (int(max(a.max(initial=0), b.max(initial=0))) + 1) + b
    _, first = np.unique(key, return_index=True)
    out = np.zeros(len(a), dtype=bool)
    out[first] = True
    return out


def _loops_through_root(edges, parent, leftover):
    """The leftover edges with their tree paths to the root, dangling strands pruned."""
    cut = {tuple(edges[k]) for k in leftover}
    for k in leftover:
        for v in edges[k]:
            v = int(v)
            while parent[v] >= 0:
                p = int(parent[v])
                pair = (min(v, p), max(v, p))
                if pair in cut:
                    break
                cut.add(pair)
                v = p
    pairs = np.array(sorted(cut), dtype=np.int64)
    # Prune vertices of degree 1 (the strand from the loops' meeting point
    # to the root, when the root is not on every loop).
    while len(pairs):
        degree = np.bincount(pairs.ravel())
        leaf = degree == 1
        keep = ~(leaf[pairs[:, 0]] | leaf[pairs[:, 1]])
        if keep.all():
            break
        pairs = pairs[keep]
    return pairs


def opening_cut(vertices, faces):
    """One seam that opens a closed genus-0 surface: a shortest path between far vertices.

    The two ends are found by two sweeps of the shortest path tree (a
    farthest vertex from an arbitrary one, then the farthest from that).

    Returns
    -------
    (k, 2) int64
        Vertex pairs (low, high) of the path's edges.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    edges, _, _ = topology.edge_counts(faces)
    start = int(faces[0, 0])
    distance, _, _ = _tree(vertices, edges, start)
    distance[~np.isfinite(distance)] = -1
    far = int(np.argmax(distance))
    distance, parent, _ = _tree(vertices, edges, far)
    distance[~np.isfinite(distance)] = -1
    other = int(np.argmax(distance))
    path = []
    v = other
    while parent[v] >= 0:
        p = int(parent[v])
        path.append((min(v, p), max(v, p)))
        v = p
    if len(path) == 1:
        # A one-edge slit opens nothing (its two ends stay single vertices
        # and its two sides one edge): go on by an edge of a face at it.
        a, b = path[0]
        face = faces[np.flatnonzero(np.any(faces == a, axis=1) & np.any(faces == b, axis=1))[0]]
        c = int(face[(face != a) & (face != b)][0])
        path.append((min(b, c), max(b, c)))
    return np.array(path, dtype=np.int64).reshape(-1, 2)


def cut_open(faces, n_vertices, cut_edges):
    """Duplicate vertices along ``cut_edges`` so that the seams become boundary.

    Parameters
    ----------
    faces : (m, 3) int
        Edges of three or more faces, and edges whose two faces disagree on
        orientation, are split as if cut; a vertex where fans of triangles
        meet only at a point (a bowtie) gets one copy per fan.
    n_vertices : int
    cut_edges : (k, 2) int
        Vertex pairs of interior edges to cut.

    Returns
    -------
    faces : (m, 3) int64
        The same triangles on the new vertices.
    source : (n', ) int64
        The original vertex of each new vertex (positions are
        ``vertices[source]``); vertices off the seams keep one copy each.
    """
    faces = np.asarray(faces, dtype=np.int64)
    m = len(faces)
    edges, counts, inverse = topology.edge_counts(faces)
    cut = np.zeros(len(edges), dtype=bool)
    if len(cut_edges):
        cut_edges = np.sort(np.asarray(cut_edges, dtype=np.int64), axis=1)
        base = int(n_vertices)
        keys = edges[:, 0] * base + edges[:, 1]
        wanted = cut_edges[:, 0] * base + cut_edges[:, 1]
        at = np.searchsorted(keys, wanted)
        if np.any(at >= len(keys)) or not np.array_equal(keys[np.minimum(at, len(keys) - 1)],
                                                         wanted):
            raise ValueError("a cut edge is not an edge of the mesh")
        cut[at] = True
    # Corners c = 3 f + j.  Half-edge h (rows f, m + f, 2m + f of
    # directed_edges) runs from corner j to corner j + 1 of face f.
    half_face = np.tile(np.arange(m, dtype=np.int64), 3)
    half_slot = np.repeat(np.arange(3, dtype=np.int64), m)
    start_corner = 3 * half_face + half_slot
    end_corner = 3 * half_face + (half_slot + 1) % 3
    # Pair the two half-edges of each interior, uncut edge: the corners at
    # the same vertex on either side belong to one wedge.
    order = np.argsort(inverse, kind="stable")
    first = np.searchsorted(inverse[order], np.arange(len(edges)))
    joined = np.flatnonzero((counts == 2) & ~cut)
    h1, h2 = order[first[joined]], order[first[joined] + 1]
    # Only edges whose two faces agree on orientation join their wedges;
    # an edge of three or more faces joins none (it is split apart).
    half = topology.directed_edges(faces)
    agree = half[h1, 0] == half[h2, 1]
    h1, h2 = h1[agree], h2[agree]
    # Opposite orientation: start of one is the end of the other.
    a = np.concatenate([start_corner[h1], end_corner[h1]])
    b = np.concatenate([end_corner[h2], start_corner[h2]])
    n_corners = 3 * m
    count, wedge = csgraph.connected_components(
        sp.coo_matrix((np.ones(len(a)), (a, b)), shape=(n_corners, n_corners)), directed=False)
    corner_vertex = faces.ravel()
    source = np.zeros(count, dtype=np.int64)
    source[wedge] = corner_vertex
    return wedge.reshape(m, 3).astype(np.int64), source
