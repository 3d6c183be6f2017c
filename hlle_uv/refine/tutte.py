"""Tutte's uniform-weight embeddings: injective starts and local fills.

:func:`tutte_embedding` maps the whole surface with its longest boundary
loop on a circle (the guaranteed path's start); :func:`tutte_fill` places
a region's free vertices inside its held rim (local untangling's start).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg  # noqa: F401  (sp.linalg)

from hlle_uv.geometry import topology
from hlle_uv.linalg import SymmetricFactor


def outer_loop(vertices, loops):
    """Index in ``loops`` of the longest loop by 3D length: the one
    :func:`tutte_embedding` pins on its circle, so the outer boundary of
    every map refined from it."""
    vertices = np.asarray(vertices, dtype=np.float64)
    return int(np.argmax([float(np.sum(np.linalg.norm(vertices[np.roll(lp, -1)] - vertices[lp],
                                                      axis=1))) for lp in loops]))


def tutte_embedding(vertices, faces, loops):
    """Tutte's uniform-weight embedding of the surface, its inner holes filled virtually.

    A start that is injective by construction, for maps HLLE and
    untangling leave folded: each inner boundary loop gets one virtual
    vertex joined to all of its vertices, which makes a genus-0 surface
    with holes a disk; the longest loop (by 3D length) is pinned on a
    circle, at arc lengths proportional to its 3D edge lengths, and every
    other vertex, virtual ones included, sits at the average of its
    neighbours.  By Tutte's theorem (uniform weights, a convex outer
    polygon) the real faces are then positively oriented and do not
    overlap, and each inner loop is star-shaped around its virtual vertex,
    so no boundary edges cross.  The virtual vertices are dropped.

    Uniform weights, not mean-value ones: they are positive whatever the
    triangles' shapes, so a CAD sliver or a zero-length edge cannot break
    the guarantee; the stretch stage that follows fixes the shapes.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
        Consistently oriented, one component, genus 0.
    loops : list of (k,) int64
        Boundary loops (at least one), as :func:`topology.boundary_loops`.

    Returns
    -------
    (n, 2) float64
        Counter-clockwise where the faces are.
    """
    n = len(vertices)
    faces = np.asarray(faces, dtype=np.int64)
    outer = outer_loop(vertices, loops)
    half = topology.directed_edges(faces)
    rows, cols = [half[:, 0], half[:, 1]], [half[:, 1], half[:, 0]]
    for k, loop in enumerate(l for i, l in enumerate(loops) if i != outer):
        hub = np.full(len(loop), n + k, dtype=np.int64)
        rows += [loop, hub]
        cols += [hub, loop]
    size = n + len(loops) - 1
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    adjacency = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(size, size))
    adjacency.data[:] = 1.0  # each interior edge appears in both directions
    laplacian = (sp.diags(np.asarray(adjacency.sum(axis=1)).ravel()) - adjacency).tocsr()
    loop = loops[outer]
    # Arc length, with every edge given a share of the circle so that a
    # zero-length edge cannot put two vertices on one point.
    length = np.linalg.norm(vertices[np.roll(loop, -1)] - vertices[loop], axis=1)
    length = length + 1e-3 * max(float(length.mean()), 1e-300)
    angle = 2.0 * np.pi * np.concatenate([[0.0], np.cumsum(length)[:-1]]) / float(length.sum())
    x = np.zeros((size, 2))
    x[loop] = np.column_stack([np.cos(angle), np.sin(angle)])
    pinned = np.zeros(size, dtype=bool)
    pinned[loop] = True
    free, fixed = np.flatnonzero(~pinned), np.flatnonzero(pinned)
    block = laplacian[free]
    rhs = -(block[:, fixed] @ x[fixed])
    # The free block of the uniform Laplacian is symmetric positive
    # definite (every part reaches the pinned circle): a Cholesky
    # factorization of its upper triangle, not an LU that ignores symmetry.
    if len(free):  # a small chart can have every vertex on its outer loop
        x[free] = SymmetricFactor(sp.triu(block[:, free], format="csc")).solve(rhs)
    x = x[:n]
    # The loop runs along the faces' orientation, so the circle is
    # counter-clockwise in their sense; a reflection fixes it if not.
    a, b, c = x[faces[:, 0]], x[faces[:, 1]], x[faces[:, 2]]
    signed = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
    if float(signed.sum()) < 0:
        x[:, 0] = -x[:, 0]
    return x


def tutte_fill(x, faces, pinned):
    """Free vertices at the uniform-weight average of their neighbours, the pinned ones held.

    Tutte's embedding: with a convex rim it is injective; with the rims met
    in practice it still undoes most of the deep interior folds a prolongation can leave (camelhead's
    warm start had triangles inverted to 25 times their area; a region
    holding them untangles in 120 iterations from this fill and not in 900
    from the fold).  Free vertices on the mesh boundary are averaged too,
    which pulls a boundary loop-de-loop straight; the caller
    (:mod:`hlle_uv.refine.untangle`) keeps the fill only when it lowers the
    foldover-free energy.

    Parameters
    ----------
    x : (k, 2) float
    faces : (f, 3) int
    pinned : (k,) bool

    Returns
    -------
    (k, 2) float64
    """
    n = len(x)
    free = np.flatnonzero(~pinned)
    fixed = np.flatnonzero(pinned)
    if not len(free) or not len(fixed):
        return x
    adjacency = topology.vertex_adjacency(faces, n).astype(np.float64)
    laplacian = (sp.diags(np.asarray(adjacency.sum(axis=1)).ravel()) - adjacency).tocsr()
    rows = laplacian[free]
    out = np.array(x, dtype=np.float64)
    try:
        out[free] = sp.linalg.splu(rows[:, free].tocsc()).solve(-(rows[:, fixed] @ out[fixed]))
    except RuntimeError:  # a free part without a pinned vertex: singular
        return x
    return out
