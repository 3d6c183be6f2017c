"""The starts refinement takes where HLLE's own map is not enough.

A folded HLLE map is first refined on the coarse triangulation of its
sample and prolonged (:func:`coarse_start`); a refined map that stays
folded or crosses its boundary (:func:`faults`) is replaced by the
refinement of Tutte's embedding, which never leaves the injective maps
(:func:`tutte_map`).
"""

from __future__ import annotations

import logging

import numpy as np

from hlle_uv import tolerances
from hlle_uv.geometry import crossings, topology
from hlle_uv.hlle import normalize, sampling
from hlle_uv.options import RefineMode
from hlle_uv.refine import bijective as scaffold
from hlle_uv.refine import reference, tutte
from hlle_uv.refine import stage as refinement

log = logging.getLogger("hlle_uv")


def coarse_start(mesh, sample, uv, extender, progress, executor):
    """Refine on the sample's coarse triangulation, then prolong: a better start.

    Untangling a globally folded HLLE map costs hundreds of iterations;
    on the coarse triangulation of the sample (its geodesic Delaunay
    triangles) each is some thirty times cheaper.  The coarse map is
    untangled and then made as isometric as possible in the symmetric
    Dirichlet sense, which, unlike Sander's stretch, also penalizes
    expansion: a stretch-optimal coarse map blows its smallest triangles
    up (up to 28 times their area on face_26k) and the extension then
    folds the fine triangles around them.  The coarse map is carried to
    every vertex by the same Hessian extension as the HLLE coordinates.
    It replaces the direct start only when it is flip-free without
    boundary overlaps and the prolonged map has fewer inverted triangles
    and no more boundary crossings than the direct start.  A direct start
    without inverted triangles is kept as it is, before any coarse work.

    Parameters
    ----------
    mesh : hlle_uv.surface.Mesh
    sample : object
        The sample whose coarse triangulation is refined.
    uv : (n, 2) float64
        The direct start.
    extender : callable
        The sample's extension, ``extender(sample_uv, executor)``.
    progress : callable or None
    executor : hlle_uv.execution.Executor

    Returns
    -------
    uv : (n, 2) float64
    record : dict
        For the metrics: coarse size, whether it was used, and why not.
    """
    loops = mesh.boundary_loops
    before = int(np.count_nonzero(normalize.signed_areas(uv, mesh.faces) <= 0))
    if before == 0:
        return uv, {"vertices": int(sample.n_samples), "used": False,
                    "reason": "direct start is flip-free"}
    faces = sampling.dual_triangles(mesh.faces, sample)
    record = {"vertices": int(sample.n_samples), "faces": len(faces), "used": False}
    if not sampling.is_clean_surface(faces, sample.n_samples, len(loops)):
        record["reason"] = "coarse triangulation is not a clean surface"
        return uv, record
    # Coarse holes are a few samples across and, untangled freely, squeeze
    # into each other; sealed, a positive coarse map keeps them apart.
    coarse_loops = topology.boundary_loops(faces)
    sealed_vertices, sealed_faces, sealed = topology.seal_holes(
        mesh.vertices[sample.vertices], faces, coarse_loops)
    start = uv[sample.vertices]
    start = np.vstack([start] + [start[coarse_loops[k]].mean(axis=0)[None] for k in sealed])
    coarse_uv, report = refinement.refine(sealed_vertices, sealed_faces, start, mode=RefineMode.COARSE,
                                          progress=progress, executor=executor)
    coarse_uv = coarse_uv[:sample.n_samples]
    record.update(iterations=report.iterations, flip_free=report.flip_free,
                  sealed_holes=len(sealed))
    if not report.flip_free:
        record["reason"] = "coarse refinement is not flip-free"
        return uv, record
    if crossings.boundary_self_intersections(coarse_uv, coarse_loops):
        record["reason"] = "coarse map overlaps itself"
        return uv, record
    # Refinement rescales its start to the surface's area, so the coarse
    # map's scale does not matter.
    prolonged = extender(coarse_uv, executor)
    after = int(np.count_nonzero(normalize.signed_areas(prolonged, mesh.faces) <= 0))
    record.update(inverted_direct=before, inverted_prolonged=after)
    if after >= before:
        record["reason"] = "prolonged map is no less folded"
        return uv, record
    # Near the boundary the extension extrapolates; where that makes the
    # boundary cross itself and the direct start did not, untangling the
    # crossing would cost more than the warm start saves.
    if (crossings.boundary_self_intersections(prolonged, loops)
            > crossings.boundary_self_intersections(uv, loops)):
        record["reason"] = "prolonged map has more boundary crossings"
        return uv, record
    record["used"] = True
    return prolonged, record


def tutte_map(mesh, refine, progress, executor):
    """Tutte's embedding, refined without ever leaving the injective maps.

    The embedding is injective by construction (:func:`hlle_uv.refine.tutte.tutte_embedding`);
    ``"untangle"`` stops there (it is flip-free).  Otherwise the bijective
    refinement (:mod:`hlle_uv.refine.bijective`) lowers its stretch, every iterate
    flip-free and free of boundary crossings.
    """
    loops = mesh.boundary_loops
    start = tutte.tutte_embedding(mesh.vertices, mesh.faces, loops)
    if refine == RefineMode.UNTANGLE:
        return start, refinement.RefineReport(RefineMode.UNTANGLE.value, 0, 0, True, False)
    if mesh.n_vertices > tolerances.BIJECTIVE_MAX_VERTICES:
        # The Newton system's factorization grows faster than the mesh:
        # above this size the stretch stage's L-BFGS, whose crossing guard
        # and flip-free line search keep every iterate injective too, at a
        # cost bounded by the vertex count (multigrid preconditioner).
        prepared = refinement.prepare(mesh.vertices, mesh.faces, loops=loops, executor=executor)
        return refinement.refine(mesh.vertices, mesh.faces, start, mode=refine,
                                 progress=progress, prepared=prepared, injective=True)
    ref = reference.reference_shapes(mesh.vertices, mesh.faces)
    uv, bijective = scaffold.refine_bijective(
        mesh.vertices, mesh.faces, start, loops, ref,
        max_iterations=tolerances.BIJECTIVE_MAX_ITERATIONS, progress=progress)
    log.debug("bijective refinement: %d iterations, stretch_l2 %.4f, %.2f s",
              bijective.iterations, bijective.stretch_l2, bijective.seconds)
    flip_free = bool(np.all(normalize.signed_areas(uv, mesh.faces) > 0))
    return uv, refinement.RefineReport(refine.value, 0, bijective.iterations,
                                       flip_free, False)


def faults(mesh, uv, report):
    """Flipped triangles plus boundary crossings of a refined map (0: valid)."""
    flipped = 0 if report.flip_free else int(np.sum(normalize.signed_areas(uv, mesh.faces) <= 0)
                                             or 1)
    return flipped + crossings.boundary_self_intersections(uv, mesh.boundary_loops)
