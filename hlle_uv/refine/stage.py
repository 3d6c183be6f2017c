"""Turn the HLLE layout into an injective, low-stretch map, boundary free.

A plain HLLE embedding folds over where the surface is strongly curved.
Refinement keeps the HLLE layout as the starting point and has two steps:

1. **untangle**: minimize the foldover-free energy of Garanzha et al.
   (2021, "Foldover-free maps in 50 lines of code"), which stays finite on
   inverted triangles and whose regularization ``ε`` shrinks until every
   triangle has a positive Jacobian determinant;
2. **isometric**: from that flip-free map, minimize the area-normalized
   geometric stretch of Sander et al. (2001) itself, the ``stretch_l2``
   metric squared, with a line search that never lets a triangle reach a
   zero determinant.

Both are minimized by L-BFGS whose initial inverse Hessian is a sparse
solve: a stiffness-weighted Laplacian for untangling, the u-u and v-v
blocks of the projected Newton Hessian for stretch.  The boundary is free throughout: no vertex is
pinned, no cut is made, and the map stays one chart with all its holes.

Untangling works locally first, from a Tutte fill of each region when that
lowers its energy.  Boundary crossings (a locally injective map that
overlaps itself) are kept out by straightening boundary kinks after
untangling, by sealing and untangling a hole twisted into a figure eight,
and by a guard on the stretch stage's steps.  A map that ends within 1e-4 of an isometry gets a
conformal polish, exact on a developable surface.  See docs/algorithm.md §5.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from hlle_uv import tolerances
from hlle_uv.geometry import topology
from hlle_uv.geometry.crossings import boundary_self_intersections
from hlle_uv.optim import lbfgs
from hlle_uv.options import RefineMode
from hlle_uv.refine.budget import current_budget
from hlle_uv.refine.polish import conformal_polish
from hlle_uv.refine.preconditioner import (
    Preconditioner,
    stretch_stencils,
    symmetric_stencils,
)
from hlle_uv.refine.reference import (
    Reference,
    determinants,
    flip_free,
    max_safe_step,
    min_determinant,
    reference_shapes,
    stretch_energy,
    symmetric_dirichlet_energy,
)
from hlle_uv.refine.untangle import (
    crossing_guard,
    relax_moved,
    remove_kinks,
    restore_inverted_holes,
    untangle,
    untangle_locally,
)

log = logging.getLogger("hlle_uv")


@dataclass(frozen=True)
class RefineReport:
    """What refinement did, for the metrics.

    Attributes
    ----------
    mode : str
    untangle_rounds : int
        ε-rounds of the foldover-free stage (0 when the start was flip-free).
    iterations : int
        L-BFGS iterations over both stages.
    flip_free : bool
        Whether the final map has no inverted or degenerate triangle.
    conformal_polish : bool
        Whether the nearly isometric map was replaced by its conformal
        polish (see :func:`hlle_uv.refine.polish.conformal_polish`).
    """

    mode: str
    untangle_rounds: int
    iterations: int
    flip_free: bool
    conformal_polish: bool = False


@dataclass(frozen=True)
class Prepared:
    """What refinement needs of the mesh alone, so it can be built ahead.

    Attributes
    ----------
    ref : Reference
    precondition : Preconditioner
        Analysed (multigrid aggregates planned), not yet factorized.
    loops : list of (k,) int64
        Boundary loops.
    """

    ref: Reference
    precondition: Preconditioner
    loops: list


def prepare(vertices, faces, *, loops=None, executor=None):
    """The reference shapes, preconditioner pattern and boundary loops of a mesh.

    They depend on the mesh only, not on the start layout, so the pipeline
    builds them while its second core is busy with the extension's energy.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    loops : list of (k,) int64, optional
        ``topology.boundary_loops(faces)``, if the caller has them already.
    executor : hlle_uv.execution.Executor, optional
        Where the refinement hands work over (default: the process's
        two-thread executor); the preconditioner keeps it.

    Returns
    -------
    Prepared
    """
    ref = reference_shapes(vertices, faces)
    if loops is None:
        loops = topology.boundary_loops(faces)
    precondition = Preconditioner(vertices, faces, ref, executor=executor)
    precondition.plan_multigrid()
    return Prepared(ref, precondition, loops)



def refine(vertices, faces, uv, *, mode="isometric", max_iter=tolerances.REFINE_MAX_ITER,
           progress=None, prepared=None, injective=False, executor=None):
    """Refine a layout into a flip-free (and, by default, low-stretch) map.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
        Consistently oriented.
    uv : (n, 2) float
        Start layout, counter-clockwise where the faces are and at about
        the surface's scale (the metric-correct HLLE layout).
    mode : {"none", "untangle", "isometric"} or RefineMode
        :class:`hlle_uv.options.RefineMode`, its hidden coarse mode too.
    max_iter : int
        L-BFGS iteration cap per stage.
    progress : callable, optional
        ``progress(text)`` is called every few iterations with a short
        description of where refinement is (for a progress line).
    prepared : Prepared, optional
        :func:`prepare` of this mesh, unused by any other refinement (the
        preconditioner keeps its factorizations); built here if not given.
    injective : bool
        The start is injective by construction
        (:func:`hlle_uv.refine.tutte.tutte_embedding`): any positive
        determinant counts as flip-free, so the stretch stage starts from it
        directly.  A Tutte map's deep triangles can be smaller than
        ``FLIP_FREE_MIN_DET``, and untangling them would run without the
        crossing guard.
    executor : hlle_uv.execution.Executor, optional
        Where work is handed over when ``prepared`` is built here; a given
        ``prepared`` brings its own.

    Returns
    -------
    uv : (n, 2) float64
    report : RefineReport
        Its ``mode`` is the plain string.

    Raises
    ------
    UsageError
        ``mode`` is none of the modes.
    """
    mode = RefineMode.parse(mode, internal=True)
    if mode == RefineMode.NONE:
        return uv, RefineReport(mode.value, 0, 0, flip_free(uv, faces, None))
    if prepared is None:
        prepared = prepare(vertices, faces, executor=executor)
    ref, precondition, loops = prepared.ref, prepared.precondition, prepared.loops
    x = _surface_scaled(uv, ref)
    x, rounds, iterations, is_flip_free = _flip_free_start(
        vertices, faces, x, prepared, mode=mode, max_iter=max_iter, progress=progress,
        injective=injective)
    if is_flip_free and mode != RefineMode.COARSE:
        x, its = restore_inverted_holes(vertices, faces, x, ref, loops, max_iter=max_iter, executor=precondition.executor)
        iterations += its
    polished = False
    if mode == RefineMode.COARSE and is_flip_free:
        x, its = _symmetric_stage(x, ref, precondition, loops, max_iter=max_iter,
                                  injective=injective)
        iterations += its
        is_flip_free = flip_free(x, faces, ref)
    if mode == RefineMode.ISOMETRIC and is_flip_free:
        x, energy, its = _stretch_stage(x, ref, precondition, loops, max_iter=max_iter,
                                        progress=progress)
        iterations += its
        is_flip_free = flip_free(x, faces, ref)
        if (is_flip_free and loops and energy - 1.0 <= tolerances.CONFORMAL_POLISH_BELOW
                and len(x) <= tolerances.CONFORMAL_POLISH_MAX_VERTICES):
            x, polished = conformal_polish(x, ref, precondition, loops, energy)
    return x, RefineReport(mode.value, rounds, iterations, is_flip_free, polished)


def _surface_scaled(uv, ref):
    """``uv`` centred and scaled to the 3D area, (n, 2): the energies compare
    UV triangles with 3D ones."""
    uv_area = float(np.dot(ref.area, np.abs(determinants(uv, ref))))
    return (uv - uv.mean(axis=0)) * np.sqrt(ref.total_area / max(uv_area, 1e-300))


def _flip_free_start(vertices, faces, x, prepared, *, mode, max_iter, progress, injective):
    """The start untangled and its boundary straightened, as far as that succeeds.

    Returns
    -------
    x : (n, 2) float64
        ``x`` itself when there was nothing to do.
    rounds, iterations : int
    flip_free : bool
    """
    ref, loops = prepared.ref, prepared.loops
    rounds = iterations = 0
    start = x
    start_flip_free = flip_free(x, faces, ref) or (injective and min_determinant(x, ref) > 0)
    if not start_flip_free:
        x, rounds, iterations = _untangled(vertices, faces, x, prepared, mode=mode,
                                           max_iter=max_iter, progress=progress)
    elif boundary_self_intersections(x, loops):
        # A flip-free start can still overlap itself: a prolonged warm start
        # whose coarse map was simple.
        straight, its = remove_kinks(vertices, faces, x, ref, loops, max_iter=max_iter, executor=prepared.precondition.executor)
        iterations += its
        if mode == RefineMode.ISOMETRIC and straight is not x:
            straight, its = relax_moved(vertices, faces, x, straight, loops, executor=prepared.precondition.executor)
            iterations += its
        x = straight
    # (an unchanged start needs no second test)
    return x, rounds, iterations, start_flip_free if x is start else flip_free(x, faces, ref)


def _untangled(vertices, faces, x, prepared, *, mode, max_iter, progress):
    """A folded start untangled, locally where that suffices: ``(x, rounds, iterations)``."""
    ref, precondition, loops = prepared.ref, prepared.precondition, prepared.loops
    # No crossing guard here: unfolding a fold moves boundary across
    # boundary on the way, so the guard would freeze it.  The local
    # result is kept only when it is flip-free and, after kink removal,
    # without boundary crossings: held vertices cannot move out of the
    # way of other crossings, which a global untangle usually resolves.
    local, rounds, iterations = untangle_locally(vertices, faces, x, ref, max_iter=max_iter, executor=precondition.executor)
    if flip_free(local, faces, ref):
        local, its = remove_kinks(vertices, faces, local, ref, loops, max_iter=max_iter, executor=precondition.executor)
        iterations += its
    if flip_free(local, faces, ref) and boundary_self_intersections(local, loops) == 0:
        if mode == RefineMode.ISOMETRIC:
            local, its = relax_moved(vertices, faces, x, local, loops, executor=precondition.executor)
            iterations += its
        return local, rounds, iterations
    x, more_rounds, its = untangle(x, ref, precondition, max_iter=max_iter, progress=progress)
    rounds += more_rounds
    iterations += its
    if flip_free(x, faces, ref):
        x, its = remove_kinks(vertices, faces, x, ref, loops, max_iter=max_iter, executor=precondition.executor)
        iterations += its
    return x, rounds, iterations


def _symmetric_stage(x, ref, precondition, loops, *, max_iter, injective):
    """The coarse mode's minimization of the symmetric Dirichlet energy: ``(x, iterations)``."""
    # An injective start must stay crossing-free; the coarse level's
    # warm start only needs to be flip-free (its map is a start).
    options = lbfgs.LbfgsOptions(
        max_iter=max_iter, safe_step=lambda z, d: max_safe_step(z, d, ref),
        reweight=lambda z: precondition.reweight_stencils(symmetric_stencils(z, ref)),
        guard=crossing_guard(x, loops) if injective else None)
    x, _, its = lbfgs.minimize(lambda z: symmetric_dirichlet_energy(z, ref), x, precondition,
                               options, budget=current_budget(),
                               executor=precondition.executor)
    return x, its


def _stretch_stage(x, ref, precondition, loops, *, max_iter, progress):
    """The stretch minimization of a flip-free map, crossings guarded: ``(x, energy, iterations)``."""
    def tick(it, f):
        if progress is not None and it % 10 == 0:
            progress(f"reducing stretch, iteration {it}, stretch_l2 {np.sqrt(f):.4f}")

    def refresh(f0):
        # Near an isometry the map, and with it the projected Newton
        # Hessian, barely changes over the stage: fewer refreshes (each
        # is two factorizations or hierarchies, costly on large
        # meshes).
        near = f0 - 1.0 <= tolerances.NEAR_ISOMETRY_EXCESS
        return (3 if near else 1) * tolerances.REFINE_REFRESH

    options = lbfgs.LbfgsOptions(
        max_iter=max_iter, safe_step=lambda z, d: max_safe_step(z, d, ref),
        reweight=lambda z: precondition.reweight_stencils(stretch_stencils(z, ref)),
        refresh=refresh, guard=crossing_guard(x, loops), tick=tick, lower_bound=1.0,
        window=tolerances.STRETCH_WINDOW, tol=tolerances.STRETCH_WINDOW_DECREASE,
        bound_gap=tolerances.STRETCH_ISOMETRY_GAP,
        near_tol=tolerances.NEAR_ISOMETRY_WINDOW_DECREASE, speculate=True)
    x, energy, its = lbfgs.minimize(lambda z: stretch_energy(z, ref), x, precondition, options,
                                    budget=current_budget(), executor=precondition.executor)
    log.debug("stretch stage: %d iterations, stretch_l2 %.4f", its, np.sqrt(energy))
    return x, energy, its
