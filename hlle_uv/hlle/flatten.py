"""HLLE's flat map of a checked mesh, and the face-by-face layout where HLLE cannot work.

HLLE runs on a sample of the vertices (:func:`flatten_sample`); the
extension (:func:`extender`) carries the sample's flat coordinates to every
vertex by the full-resolution Hessian energy (:func:`full_hessian`), and
:func:`metric_layout` scales them to the surface's metric.  A mesh with too
few interior vertices for HLLE's fits (:func:`unfolds`) is laid flat face
by face instead (:func:`unfolded`).  Each function reads the derived arrays
it needs (normals, edges, areas, boundary) from the mesh
(:class:`hlle_uv.surface.Mesh`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from hlle_uv import tolerances
from hlle_uv.geometry import topology
from hlle_uv.hlle import estimators, hessian, neighbourhoods, normalize
from hlle_uv.hlle import extension as interpolate


def _hessian_of(points, adjacency, normals, boundary, *, degree=2, unbend=False,
                min_size=tolerances.MIN_NEIGHBOURHOOD, fill=None):
    """Hessian energy with neighbourhoods grown where a fit is unstable."""
    # The test's tangent coordinates serve the energy, unless it unbends.
    tangents = None if unbend else neighbourhoods.TangentCache(len(points))

    def poor(hoods, rows):
        return estimators.poor_fits(points, hoods, rows, tolerances.MIN_FIT_CONDITIONING,
                                 normals=normals, tangents=tangents)

    hoods = neighbourhoods.ring_neighbourhoods(adjacency, needs_growth=poor, boundary=boundary,
                                        min_size=min_size, points=points, fill=fill)
    return hessian.hessian_energy(points, hoods, normals=normals, degree=degree, unbend=unbend,
                                  tangents=tangents), hoods


def flatten_sample(mesh, sample, seed):
    """HLLE on the sample: its flat coordinates, eigenvalues and Hessian energy.

    Parameters
    ----------
    mesh : hlle_uv.surface.Mesh
        Checked, at working positions.
    sample : object
        :func:`hlle_uv.hlle.sampling.geodesic_sample` of ``mesh``, s vertices.
    seed : int
        Of the eigensolver's start vector.

    Returns
    -------
    coords : (s, 2) float64
    evals : (3,) float64
    h : (s, s) sparse
    """
    normals, boundary = mesh.vertex_normals, mesh.boundary_vertices
    if sample.n_samples == mesh.n_vertices:
        adjacency = topology.vertex_adjacency(mesh.faces, mesh.n_vertices)
        h, _ = _hessian_of(mesh.vertices, adjacency, normals, boundary)
    else:
        # The sample is coarse, so curvature between its points is large:
        # cubic fits on two-ring neighbourhoods keep the Hessian estimate
        # unbiased there, and the sample is small enough to afford them.
        # A sample is on the boundary when its cell reaches the boundary.
        coarse_boundary = np.zeros(sample.n_samples, dtype=bool)
        coarse_boundary[sample.cell[boundary]] = True
        h, _ = _hessian_of(mesh.vertices[sample.vertices], sample.adjacency,
                               normals[sample.vertices], coarse_boundary, degree=3, unbend=True,
                               min_size=tolerances.MIN_CUBIC_NEIGHBOURHOOD)
    coords, evals = hessian.flat_coordinates(h, seed=seed)
    return coords, evals, h


def full_hessian(mesh):
    """The full-resolution Hessian energy of the extension, (n, n) sparse."""
    adjacency = topology.vertex_adjacency(mesh.faces, mesh.n_vertices)
    h_full, _ = _hessian_of(mesh.vertices, adjacency, mesh.vertex_normals,
                            mesh.boundary_vertices, fill=tolerances.LOW_VALENCE_FILL)
    return h_full


def extender(h, mesh, sample, rtol=None):
    """The extension of the sample's UVs by the full-resolution Hessian ``h``.

    Parameters
    ----------
    h : (n, n) sparse
        :func:`full_hessian` of ``mesh``.
    mesh : hlle_uv.surface.Mesh
    sample : object
        The sample whose UVs are extended.
    rtol : float, optional
        The iterative solve's residual (``EXTENSION_START_CG_TOL`` where
        refinement follows: the extension is then only a start; default
        ``EXTENSION_CG_TOL``).

    Returns
    -------
    callable
        :func:`hlle_uv.hlle.extension.hessian_extender`'s ``extend``:
        (s, 2) UVs of the sample to (n, 2) of every vertex.
    """
    guess = interpolate.affine_guess(mesh.vertices, mesh.vertex_normals, sample.vertices,
                                     sample.cell, sample.adjacency)
    return interpolate.hessian_extender(h, sample.vertices, guess=guess, rtol=rtol)


def extension_setup(mesh, energy, sample, rtol):
    """The extension from ``sample`` by the full-resolution Hessian the future
    ``energy`` holds (computed before, by the same thread).

    Only the future and this call hold that Hessian, so it is freed as soon
    as the extension has taken what it needs of it (at a million vertices,
    0.2 GB while the extension is solved and refinement prepared).
    """
    return extender(energy.result(), mesh, sample, rtol)


def extension(mesh, sample):
    """The full-resolution Hessian extension from the sample."""
    return extender(full_hessian(mesh), mesh, sample)


def metric_layout(mesh, coords):
    """``coords`` (n, 2) mapped linearly to match the surface's metric,
    counter-clockwise where the faces are: (n, 2) float64."""
    linear = normalize.isometric_linear_fit(coords, mesh.vertices, mesh.edges[0], mesh.faces)
    return normalize.orient_counter_clockwise(coords @ linear, mesh.faces, mesh.face_areas)


def unfolds(mesh):
    """Whether the start is :func:`unfolded` instead of HLLE.

    HLLE estimates Hessians from quadratic fits on neighbourhoods of at
    least MIN_NEIGHBOURHOOD points.  Without interior vertices (a strip one
    quad wide, a fan, one or two triangles) every neighbourhood lies on a
    conic (two rows of points: v² = v), so the fits cannot tell a flat
    coordinate from a curved one and the null space is not the flat
    coordinates; with a few interior vertices, the few fits that can are
    outweighed.  Below HLLE_MIN_INTERIOR_VERTICES, the faces are laid out
    one by one instead, exact on a developable mesh (no Gaussian curvature
    to flatten) and a start for refinement otherwise.
    """
    interior = mesh.n_vertices - int(np.count_nonzero(mesh.boundary_vertices))
    return interior < tolerances.HLLE_MIN_INTERIOR_VERTICES


def unfolded(vertices, faces, edges):
    """Faces laid flat one by one, each beside the face it was reached from.

    A breadth-first walk of the faces across their shared edges; each face
    places its third corner, to the left of the shared edge (faces are
    consistently oriented), from its 3D edge lengths.  Where the faces
    form no cycle (no interior vertex) the layout is an exact isometry; a
    cycle's last face takes what its neighbours placed, and refinement
    evens it out.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    edges : tuple
        :func:`hlle_uv.geometry.topology.edge_counts` of ``faces``.

    Returns
    -------
    (n, 2) float64
    """
    m = len(faces)
    inverse = edges[2]
    order = np.argsort(inverse, kind="stable")
    pair = np.flatnonzero(inverse[order][1:] == inverse[order][:-1])
    dual = sp.coo_matrix((np.ones(len(pair)), (order[pair] % m, order[pair + 1] % m)),
                         shape=(m, m)).tocsr()
    reached = csgraph.breadth_first_order(dual, 0, directed=False, return_predecessors=False)
    uv = np.zeros((len(vertices), 2))
    placed = np.zeros(len(vertices), dtype=bool)
    a, b = faces[0, 0], faces[0, 1]
    uv[b] = [np.linalg.norm(vertices[b] - vertices[a]), 0.0]
    placed[[a, b]] = True
    for f in reached:
        tri = faces[f]
        for k in np.flatnonzero(~placed[tri]):
            a, b, c = tri[(k + 1) % 3], tri[(k + 2) % 3], tri[k]
            if not (placed[a] and placed[b]):
                continue
            lab = np.linalg.norm(vertices[b] - vertices[a])
            lac = np.linalg.norm(vertices[c] - vertices[a])
            lbc = np.linalg.norm(vertices[c] - vertices[b])
            d = uv[b] - uv[a]
            length = np.hypot(d[0], d[1])
            if lab == 0 or length == 0:
                uv[c] = uv[a]
            else:
                x = (lac * lac - lbc * lbc + lab * lab) / (2 * lab)
                y = np.sqrt(max(lac * lac - x * x, 0.0))
                e = d / length
                uv[c] = uv[a] + (x * e + y * np.array([-e[1], e[0]])) * (length / lab)
            placed[c] = True
    return uv
