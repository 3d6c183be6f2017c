"""Metrics of a mesh that already has UVs (``hlle-uv metrics``).

The UVs may come from any tool, so they are per-corner and may have seams:
xatlas, Blender and glTF exporters split a 3D vertex into one vertex per UV.
The mesh is welded back by exact 3D position first (where the copies belong to
one surface: :func:`weld`), so that seams and charts are counted on the
surface itself, and the distortion fields are those of
:func:`hlle_uv.metrics.distortion.distortion_metrics` on the welded mesh with the file's
per-corner UVs (welding changes no triangle, so it changes no distortion
field; it only makes ``n_vertices`` the surface's vertex count).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from hlle_uv._version import version as __version__
from hlle_uv.geometry import crossings, topology
from hlle_uv.metrics import distortion as metrics


def weld(vertices, faces):
    """Merge vertices with bit-identical 3D positions that one surface shares.

    Exporters split a vertex at every UV seam; its copies have the same
    position and their faces meet along edges at it, so merged they form
    one fan.  Two vertices that only touch (a pinch: separate fans, such as
    two boundary points of a scan that coincide) are the surface's own and
    stay apart, so a file of hlle-uv's keeps the run's vertex count and
    boundary.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int

    Returns
    -------
    vertices : (k, 3) float64
        Numbered by the first vertex of each merged group (so a mesh
        without duplicates keeps its vertex order).
    faces : (m, 3) int64
        ``faces`` re-indexed into the welded vertices.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    n, m = len(vertices), len(faces)
    if n == 0:
        return vertices.reshape(0, 3), faces.reshape(-1, 3)
    # +0.0 turns -0.0 into 0.0, which compare equal but differ in bits.
    _, first_at, position = np.unique(vertices + 0.0, axis=0, return_index=True,
                                      return_inverse=True)
    position = position.reshape(-1)
    if len(first_at) == n:
        return vertices, faces
    # Graph on the n vertices and the 3m corners (node n + 3f + k): each
    # corner joins its vertex, and two corners at one position join when
    # their faces share the edge from it to one other position.
    shared = position[faces]
    corner = n + np.arange(3 * m).reshape(m, 3)
    at = np.concatenate([shared.reshape(-1)] * 2)
    other = np.concatenate([shared[:, [1, 2, 0]].reshape(-1), shared[:, [2, 0, 1]].reshape(-1)])
    node = np.concatenate([corner.reshape(-1)] * 2)
    order = np.lexsort((other, at))
    at, other, node = at[order], other[order], node[order]
    same = (at[1:] == at[:-1]) & (other[1:] == other[:-1])
    # A vertex no face uses joins the first vertex at its position.
    unused = np.ones(n, dtype=bool)
    unused[faces.reshape(-1)] = False
    loose = np.flatnonzero(unused)
    a = np.concatenate([corner.reshape(-1), node[:-1][same], loose])
    b = np.concatenate([faces.reshape(-1), node[1:][same], first_at[position[loose]]])
    graph = coo_matrix((np.ones(len(a)), (a, b)), shape=(n + 3 * m, n + 3 * m))
    _, labels = connected_components(graph, directed=False)
    group = labels[:n]
    # Each group is numbered by its first vertex, in vertex order.
    _, first, inverse = np.unique(group, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return vertices[np.sort(first)], rank[inverse.reshape(-1)][faces]


def seams_and_charts(faces, corner_uv):
    """Seam edges and UV charts of a welded mesh with per-corner UVs.

    An edge is a seam when its incident faces disagree on the UV of one of
    its endpoints (exact comparison: tools copy a split vertex's UV, they do
    not recompute it).  Charts are the components of faces joined through
    non-seam edges.

    Parameters
    ----------
    faces : (m, 3) int
        Welded faces (shared 3D vertices share an index).
    corner_uv : (m, 3, 2) float

    Returns
    -------
    seams : int
        Edges with two or more incident faces, of which some disagree.
    charts : int
    face_chart : (m,) int64
        Chart label of each face.
    """
    faces = np.asarray(faces, dtype=np.int64)
    corner_uv = np.asarray(corner_uv, dtype=np.float64)
    m = len(faces)
    if m == 0:
        return 0, 0, np.zeros(0, dtype=np.int64)
    # Half-edge h of face f runs from corner c to corner c+1 (rows f, m+f,
    # 2m+f as in topology.directed_edges).
    half = topology.directed_edges(faces)
    corner = np.repeat(np.arange(3), m)
    face = np.tile(np.arange(m), 3)
    uv_a = corner_uv[face, corner]
    uv_b = corner_uv[face, (corner + 1) % 3]
    # Orient every half-edge from its smaller to its larger vertex so that
    # the two faces of an edge store their UVs in the same order.
    swap = half[:, 0] > half[:, 1]
    uv_lo = np.where(swap[:, None], uv_b, uv_a)
    uv_hi = np.where(swap[:, None], uv_a, uv_b)
    _, counts, inverse = topology.edge_counts(faces)

    # The first half-edge of each edge is its reference: the others agree
    # (share the edge's UVs) or not.
    _, first = np.unique(inverse, return_index=True)
    ref = first[inverse]
    agree = np.all(uv_lo == uv_lo[ref], axis=1) & np.all(uv_hi == uv_hi[ref], axis=1)
    disagree = np.bincount(inverse, weights=~agree, minlength=len(counts)) > 0
    seams = int(np.count_nonzero(disagree & (counts >= 2)))

    # Faces joined through agreeing half-edges; an edge where only some
    # faces agree still joins those.
    joined = agree & (ref != np.arange(len(half)))
    a, b = face[joined], face[ref[joined]]
    graph = coo_matrix((np.ones(len(a)), (a, b)), shape=(m, m))
    charts, labels = connected_components(graph, directed=False)
    return seams, int(charts), labels.astype(np.int64)


def per_vertex_uv(faces, corner_uv, n_vertices):
    """One UV per vertex, when every corner of each vertex agrees.

    Parameters
    ----------
    faces : (m, 3) int
    corner_uv : (m, 3, 2) float
    n_vertices : int

    Returns
    -------
    (n_vertices, 2) float64 or None
        ``None`` when some vertex has two different UVs.  Unreferenced
        vertices get 0.
    """
    uv = np.zeros((n_vertices, 2))
    flat = faces.reshape(-1)
    corners = corner_uv.reshape(-1, 2)
    uv[flat] = corners
    return uv if np.array_equal(uv[flat], corners) else None


def uv_mesh_metrics(vertices, faces, corner_uv, *, name="mesh", coverage_resolution=1024,
                    aspect=1.0):
    """The ``--metrics`` fields of a mesh with arbitrary per-corner UVs.

    Parameters
    ----------
    vertices : (n, 3) float
        As read: seam vertices may be split.
    faces : (m, 3) int
    corner_uv : (m, 3, 2) float
    name : str
        File name, reported as ``name``.
    coverage_resolution : int
    aspect : float
        Width over height of the file's texture: distortion is measured in
        texel space, as the run that made the map measures it
        (``texture_aspect``; see :func:`hlle_uv.metrics.distortion.distortion_metrics`).

    Returns
    -------
    dict
        Every field of :func:`hlle_uv.metrics.distortion.distortion_metrics` on the
        welded mesh, plus ``seams``, ``charts``, ``name``, ``version`` and,
        when the map has one UV per welded vertex and a manifold boundary,
        ``boundary_loops``, ``boundary_intersections`` and
        ``branch_vertices``.
    """
    wv, wf = weld(vertices, faces)
    corner_uv = np.asarray(corner_uv, dtype=np.float64)
    out = metrics.distortion_metrics(wv, wf, corner_uv, coverage_resolution=coverage_resolution,
                                     aspect=aspect)
    seams, charts, _ = seams_and_charts(wf, corner_uv)
    out.update(seams=seams, charts=charts, name=str(name), version=__version__)
    uv = per_vertex_uv(wf, corner_uv, len(wv)) if seams == 0 else None
    # Boundary crossings are defined for one UV per vertex only (a seam
    # is a boundary in UV but not in 3D).
    if uv is not None and topology.boundary_is_manifold(wf):
        loops = topology.boundary_loops(wf)
        out["boundary_loops"] = len(loops)
        out["boundary_intersections"] = crossings.boundary_self_intersections(uv, loops)
        out["branch_vertices"] = metrics.branch_vertices(uv, wf, loops)
    return out
