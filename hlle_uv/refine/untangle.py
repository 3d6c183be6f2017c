"""Untangling a folded map, and repairing what untangling leaves.

:func:`untangle` is Garanzha et al.'s ε-continuation of the foldover-free
energy (2021, "Foldover-free maps in 50 lines of code"), run on the whole
map or, by :func:`untangle_locally`, on a few rings around the folds with
their rim held.  A locally injective map can still overlap itself; the
repairs straighten boundary kinks (:func:`remove_kinks`), untwist holes
twisted into a figure eight and turn inside-out holes back
(:func:`restore_inverted_holes`) by sealing them with fans, and the
stretch stage's steps are guarded against new boundary crossings
(:func:`crossing_guard`).  See docs/algorithm.md §5.
"""

from __future__ import annotations

import logging

import numpy as np

from hlle_uv import tolerances
from hlle_uv.geometry import topology
from hlle_uv.geometry.crossings import boundary_crossings, boundary_self_intersections
from hlle_uv.optim import lbfgs
from hlle_uv.refine import tutte
from hlle_uv.refine.budget import current_budget
from hlle_uv.refine.preconditioner import Preconditioner, stretch_stencils
from hlle_uv.refine.reference import (
    determinants,
    flip_free,
    max_safe_step,
    min_determinant,
    reference_shapes,
    regularized_determinant,
    stretch_energy,
    untangle_energy,
)

log = logging.getLogger("hlle_uv")


def _clamped(h, ref):
    """Stiffness relative to its area-weighted median, clamped for stability."""
    good = ref.area > 0
    order = np.argsort(h[good])
    cum = np.cumsum(ref.area[good][order])
    median = h[good][order][np.searchsorted(cum, 0.5 * cum[-1])]
    return np.clip(h / max(median, 1e-300), 1.0, tolerances.REFINE_MAX_STIFFNESS)


def _untangle_stiffness(uv, ref, eps):
    """Curvature scale of the foldover-free energy: about ``1/χ``."""
    chi, _ = regularized_determinant(determinants(uv, ref), eps)
    return _clamped(1.0 / np.maximum(chi, 1e-300), ref)


def _better_start(current, candidate, ref):
    """The start with the lower foldover-free energy at the first ε of :func:`untangle`."""
    eps = 0.2 * tolerances.UNTANGLE_AREA_WEIGHT
    if untangle_energy(candidate, ref, eps)[0] < untangle_energy(current, ref, eps)[0]:
        return candidate
    return current


def _submesh(faces, region):
    """The faces touching a vertex region, reindexed.

    Returns
    -------
    used : (k,) int64
        Mesh vertices of those faces; sub-mesh vertex ``i`` is ``used[i]``.
    sub_faces : (f, 3) int64
    pinned : (k,) bool
        Vertices outside the region (the rim, held in place).
    """
    touching = np.any(region[faces], axis=1)
    used = np.unique(faces[touching])
    index = np.full(len(region), -1, dtype=np.int64)
    index[used] = np.arange(len(used))
    return used, index[faces[touching]], ~region[used]


def crossing_guard(x, loops, *, used=None):
    """A step guard for :func:`hlle_uv.optim.lbfgs.minimize` against new boundary crossings.

    A free boundary may run into itself: a locally injective map that
    overlaps globally.  Steps that add crossings to those of ``x`` are
    vetoed, naming the vertices of the offending edges, and the allowance
    ratchets down as crossings disappear, so a crossing once resolved never
    comes back.  With ``used``, the minimization moves only those vertices
    of ``x`` (a sub-mesh); the guard puts them into ``x`` to count, and
    names offending vertices by their sub-mesh index.
    """
    state = {"allowed": boundary_self_intersections(x, loops)}
    if used is not None:
        base = x.copy()
        index = np.full(len(x), -1, dtype=np.int64)
        index[used] = np.arange(len(used))

    def guard(z):
        if used is not None:
            full = base.copy()
            full[used] = z
            z = full
        pairs, edges = boundary_crossings(z, loops)
        if len(pairs) <= state["allowed"]:
            state["allowed"] = len(pairs)
            return None
        at_fault = np.unique(edges[pairs.ravel()])
        if used is None:
            return at_fault
        at_fault = index[at_fault]
        return at_fault[at_fault >= 0]

    return guard


def relax_moved(vertices, faces, before, after, loops, *, executor=None):
    """:func:`_relax_locally` on the vertices a local step moved, plus a few rings.

    Returns ``(x, iterations)``; ``after`` as it is when the step moved more
    than half the mesh (the global stage is then no dearer).
    """
    moved = np.any(after != before, axis=1)
    adjacency = topology.vertex_adjacency(faces, len(after)).astype(bool)
    for _ in range(tolerances.LOCAL_RELAX_RINGS):
        moved |= adjacency @ moved
    if not moved.any() or moved.mean() > 0.5:
        return after, 0
    return _relax_locally(vertices, faces, after, moved, loops,
                          max_iter=tolerances.LOCAL_UNTANGLE_MAX_ITER, executor=executor)


def _relax_locally(vertices, faces, x, region, loops, *, max_iter, executor=None):
    """Reduce stretch in a vertex region only, its rim held, crossings guarded.

    A local untangle stops as soon as its triangles are positive, so it
    leaves some nearly flat; their stretch (``1/det²``) would otherwise
    dominate the first iterations of the global stage, each costing the
    whole mesh.

    Returns
    -------
    x : (n, 2) float64
    iterations : int
    """
    used, sub_faces, pinned = _submesh(faces, region)
    if pinned.all():
        return x, 0
    sub_ref = reference_shapes(vertices[used], sub_faces)
    pre = Preconditioner(vertices[used], sub_faces, sub_ref, pinned=pinned, executor=executor)
    free = (~pinned).astype(float)[:, None]

    def fun(z):
        energy, grad = stretch_energy(z, sub_ref)
        return energy, (None if grad is None else grad * free)

    options = lbfgs.LbfgsOptions(
        max_iter=max_iter, safe_step=lambda z, d: max_safe_step(z, d, sub_ref),
        reweight=lambda z: pre.reweight_stencils(stretch_stencils(z, sub_ref)),
        guard=crossing_guard(x, loops, used=used), lower_bound=1.0,
        tol=tolerances.LOCAL_RELAX_WINDOW_DECREASE)
    sub_x, _, its = lbfgs.minimize(fun, x[used], pre, options, budget=current_budget(),
                                   executor=pre.executor)
    out = x.copy()
    out[used] = sub_x
    log.debug("local stretch relaxation: %d free vertices, %d iterations", int((~pinned).sum()), its)
    return out, its


def untangle_locally(vertices, faces, x, ref, *, max_iter, held=None, executor=None):
    """Untangle only around the inverted triangles, the rest held in place.

    Folds in a fine scan are usually local (a nostril, an eyelid); solving
    on a few rings around them costs a fraction of the whole mesh.  The
    region grows while folds remain; if they cover too much of the mesh the
    caller untangles globally.  ``held`` (n,) bool marks vertices that stay
    where they are even inside the region.

    Returns
    -------
    x : (n, 2) float64
    rounds, iterations : int
    """
    n = len(vertices)
    det = determinants(x, ref)
    bad = (det <= tolerances.FLIP_FREE_MIN_DET) & (ref.area > 0)
    if bad.mean() > tolerances.LOCAL_UNTANGLE_MAX_FRACTION:
        return x, 0, 0
    adjacency = topology.vertex_adjacency(faces, n).astype(bool)
    rounds = iterations = 0
    region = np.zeros(n, dtype=bool)
    done_rings = 0
    for rings in tolerances.LOCAL_UNTANGLE_RINGS:
        # A region that could not untangle its folds grows as a whole: what
        # blocks them is often its rim, not the folds' own neighbourhood.
        region[faces[bad].ravel()] = True
        for _ in range(rings - done_rings):
            region |= (adjacency @ region)
        done_rings = rings
        if region.mean() > 0.5:
            break
        used, sub_faces, pinned = _submesh(faces, region)
        if held is not None:
            pinned |= held[used]
        sub_ref = reference_shapes(vertices[used], sub_faces)
        start = _better_start(x[used], tutte.tutte_fill(x[used], sub_faces, pinned), sub_ref)
        pre = Preconditioner(vertices[used], sub_faces, sub_ref, pinned=pinned, executor=executor)
        # A region too small for its folds cannot become positive with its
        # rim held: bounded rounds give up on it quickly, for a wider one.
        sub_x, r, its = untangle(start, sub_ref, pre, pinned=pinned,
                                  max_iter=min(max_iter, tolerances.LOCAL_UNTANGLE_MAX_ITER),
                                  max_rounds=tolerances.LOCAL_UNTANGLE_MAX_ROUNDS)
        rounds += r
        iterations += its
        x = x.copy()
        x[used] = sub_x
        det = determinants(x, ref)
        bad = (det <= tolerances.FLIP_FREE_MIN_DET) & (ref.area > 0)
        log.debug("local untangle, %d rings, %d free vertices: %d triangles left inverted",
                  rings, int(region.sum()), int(bad.sum()))
        if not bad.any():
            break
    return x, rounds, iterations


def _kinks(x, loops):
    """Boundary vertices on short detours that cross their own loop.

    A free boundary that was folded often comes out of untangling with a
    kink: a few boundary edges loop out and back across the loop, every
    triangle positive but the loop no longer simple.  For each crossing of
    two edges of one loop, the shorter of the two chains between them is
    the detour, if it is at most ``KINK_MAX_FRACTION`` of the loop.

    Returns
    -------
    list of (k,) int64 arrays
        Runs of consecutive loop vertices (the detours, merged where they
        overlap), each with its two neighbours on the loop at the ends:
        ``run[0]`` and ``run[-1]`` stay, the vertices between are the kink.
    """
    pairs, edges = boundary_crossings(x, loops)
    if not len(pairs):
        return []
    # Loop and position of every boundary vertex (a boundary vertex is on
    # one loop, once).
    n = int(max(int(loop.max()) for loop in loops)) + 1
    loop_of = np.full(n, -1, dtype=np.int64)
    position = np.full(n, -1, dtype=np.int64)
    for k, loop in enumerate(loops):
        loop_of[loop] = k
        position[loop] = np.arange(len(loop))
    starts = edges[pairs, 0]  # (c, 2): first vertex of each crossing edge
    same = loop_of[starts[:, 0]] == loop_of[starts[:, 1]]
    marked = [np.zeros(len(loop), dtype=bool) for loop in loops]
    for (va, vb) in starts[same].tolist():
        la, i, j = int(loop_of[va]), int(position[va]), int(position[vb])
        m = len(loops[la])
        i, j = min(i, j), max(i, j)
        # Edges i and j cross: vertices i+1..j go one way round, j+1..i+m the other.
        first, count = (i + 1, j - i) if j - i <= m - (j - i) else (j + 1, m - (j - i))
        if count <= tolerances.KINK_MAX_FRACTION * m:
            marked[la][np.arange(first, first + count) % m] = True
    runs = []
    for loop, mark in zip(loops, marked):
        if not mark.any() or mark.all():
            continue
        # Rotate so the loop starts outside every run, then split into runs.
        shift = int(np.argmin(mark))
        mark, loop = np.roll(mark, -shift), np.roll(loop, -shift)
        edges_of_runs = np.flatnonzero(np.diff(np.r_[mark, False].astype(np.int8)))
        for start, stop in zip(edges_of_runs[::2], edges_of_runs[1::2]):
            runs.append(loop[np.arange(start, stop + 2) % len(loop)])
    return runs


def remove_kinks(vertices, faces, x, ref, loops, *, max_iter, executor=None):
    """Straighten boundary kinks (see :func:`_kinks`) and untangle around them.

    Each kink's vertices are put on the segment between its two ends,
    spaced by their 3D edge lengths, and held there while the triangles
    that straightening inverted are untangled locally.  A round is kept
    only when it leaves the map flip-free with fewer boundary crossings.

    Returns
    -------
    x : (n, 2) float64
    iterations : int
    """
    iterations = 0
    crossings = boundary_self_intersections(x, loops)
    for _ in range(tolerances.KINK_ROUNDS):
        runs = _kinks(x, loops) if crossings else []
        if not runs:
            break
        y = x.copy()
        held = np.zeros(len(x), dtype=bool)
        on_segment = np.zeros(len(x), dtype=bool)
        for run in runs:
            steps = np.linalg.norm(np.diff(vertices[run], axis=0), axis=1)
            t = np.cumsum(steps)[:-1] / max(float(steps.sum()), 1e-300)
            y[run[1:-1]] = y[run[0]] + t[:, None] * (y[run[-1]] - y[run[0]])
            held[run[1:-1]] = True
            on_segment[run] = True
        # A triangle with all three corners on one segment is degenerate and
        # would stay so if they were all held: its held corners go free.
        flat = np.all(on_segment[faces], axis=1)
        held[faces[flat].ravel()] = False
        if not flip_free(y, faces, ref):
            y, _, its = untangle_locally(vertices, faces, y, ref, max_iter=max_iter, held=held, executor=executor)
            iterations += its
        after = boundary_self_intersections(y, loops)
        log.debug("kink removal: %d kinks, %d -> %d boundary crossings", len(runs), crossings, after)
        if not (flip_free(y, faces, ref) and after < crossings):
            # A hole twisted into a figure eight has no detour to straighten:
            # sealed with a fan, it must untwist for the fan to be positive.
            holes = _twisted_holes(vertices, x, loops)
            if not holes:
                break
            y, its = _untangle_sealed(vertices, faces, x, loops, holes, max_iter=max_iter, executor=executor)
            iterations += its
            after = boundary_self_intersections(y, loops)
            log.debug("sealed untangle: %d holes, %d -> %d boundary crossings", len(holes),
                      crossings, after)
            if not (flip_free(y, faces, ref) and after < crossings):
                break
        x, crossings = y, after
    return x, iterations


def _twisted_holes(vertices, x, loops):
    """Loops that cross themselves in UV, the longest loop in 3D (the outer one) excepted."""
    if len(loops) < 2:
        return []
    pairs, edges = boundary_crossings(x, loops)
    if not len(pairs):
        return []
    loop_of_edge = np.concatenate([np.full(len(loop), k) for k, loop in enumerate(loops)])
    if len(loop_of_edge) != len(edges):  # two-vertex loops: no twist to undo
        return []
    a, b = loop_of_edge[pairs[:, 0]], loop_of_edge[pairs[:, 1]]
    return sorted({int(k) for k in a[a == b]} - {topology.outer_loop(vertices, loops)})


def _inverted_holes(vertices, x, loops):
    """Holes whose UV loop turns the way the outer boundary does.

    Boundary loops follow the faces' orientation, so on a map with
    counter-clockwise triangles the outer loop is counter-clockwise and
    every hole clockwise.  A hole turned inside out keeps its triangles
    positive and its loop simple, but the surface around it then covers
    the area inside the loop twice (the bunny's overlap of 0.27%).
    """
    if len(loops) < 2:
        return []
    outer = topology.outer_loop(vertices, loops)
    inverted = []
    for k, loop in enumerate(loops):
        if k == outer or len(loop) < 3:
            continue
        p = x[loop]
        area = 0.5 * float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))
        if area > 0:
            inverted.append(k)
    return inverted


def restore_inverted_holes(vertices, faces, x, ref, loops, *, max_iter, executor=None):
    """Turn inside-out holes (see :func:`_inverted_holes`) back, where that succeeds.

    Each is sealed with a fan, whose triangles are inverted while the hole
    is, and the region around it untangled (:func:`_untangle_sealed`).  The
    result is kept only if it is flip-free, without boundary crossings and
    without inverted holes; otherwise the map is returned as it was.

    Returns
    -------
    x : (n, 2) float64
    iterations : int
    """
    holes = _inverted_holes(vertices, x, loops)
    if not holes:
        return x, 0
    y, its = _untangle_sealed(vertices, faces, x, loops, holes, max_iter=max_iter, executor=executor)
    fixed = (flip_free(y, faces, ref) and boundary_self_intersections(y, loops) == 0
             and not _inverted_holes(vertices, y, loops))
    log.debug("inverted holes %s: %s after %d iterations", holes,
              "restored" if fixed else "not restored", its)
    return (y if fixed else x), its


def _untangle_sealed(vertices, faces, x, loops, holes, *, max_iter, executor=None):
    """Untangle locally with the given holes sealed by fans (see topology.seal_holes).

    Each fan's centre starts at its loop's UV centroid; a twisted loop then
    leaves fan triangles inverted, and untangling them untwists the loop.

    Returns
    -------
    x : (n, 2) float64
    iterations : int
    """
    n = len(vertices)
    sealed_vertices, sealed_faces, _ = topology.seal_holes(vertices, faces, loops, which=holes)
    starts = [x[loops[k]].mean(axis=0) for k in holes]
    sealed_ref = reference_shapes(sealed_vertices, sealed_faces)
    y, _, its = untangle_locally(sealed_vertices, sealed_faces, np.vstack([x, starts]), sealed_ref,
                                  max_iter=max_iter, executor=executor)
    return y[:n], its


def untangle(x, ref, precondition, *, max_iter, progress=None, guard=None, pinned=None,
             max_rounds=tolerances.UNTANGLE_MAX_ROUNDS):
    """Garanzha's ε-continuation until every triangle is positive.

    Parameters
    ----------
    x : (n, 2) float64
        Start, folded.
    ref : hlle_uv.refine.reference.Reference
    precondition : hlle_uv.refine.preconditioner.Preconditioner
        Of the same mesh, reweighted by each round's stiffness.
    max_iter : int
        L-BFGS iteration cap per ε-round.
    progress : callable, optional
        ``progress(text)`` every few iterations.
    guard : callable, optional
        A step guard (:func:`crossing_guard`).
    pinned : (n,) bool, optional
        Vertices that stay where they are.
    max_rounds : int

    Returns
    -------
    x : (n, 2) float64
    rounds, iterations : int
    """
    detmin = min_determinant(x, ref)
    # With a free boundary a large ε would make collapsing the whole map
    # cheaper than keeping it (the energy of J = 0 is 2θ/ε); ε below the
    # area weight θ rules that out.
    eps = min(max(np.sqrt(1e-8 + 0.04 * detmin * detmin), 1e-3), 0.2 * tolerances.UNTANGLE_AREA_WEIGHT)
    total_its = 0
    rounds = 0
    energy_prev = untangle_energy(x, ref, eps)[0]

    def positive(z):
        return min_determinant(z, ref) > tolerances.FLIP_FREE_MIN_DET

    free = None if pinned is None else (~pinned).astype(float)[:, None]
    for rounds in range(1, max_rounds + 1):
        def fun(z, eps=eps):
            energy, grad = untangle_energy(z, ref, eps)
            return energy, (grad if free is None else grad * free)

        # Untangling only has to reach a flip-free map; the stretch stage
        # does the rest, so each round stops as soon as nothing is inverted.
        # Each ε-round must converge for the ε update to make sense, so its
        # stall test is much tighter than the stretch stage's.
        def tick(it, f, rounds=rounds):
            if progress is not None and it % 10 == 0:
                progress(f"untangling folds, round {rounds}, iteration {it}")

        options = lbfgs.LbfgsOptions(
            max_iter=max_iter, done=positive, tol=tolerances.UNTANGLE_WINDOW_DECREASE,
            guard=guard, tick=tick,
            reweight=lambda z, eps=eps: precondition.reweight(_untangle_stiffness(z, ref, eps)))
        x, energy, its = lbfgs.minimize(fun, x, precondition, options, budget=current_budget(),
                                        executor=precondition.executor)
        total_its += its
        detmin = min_determinant(x, ref)
        log.debug("untangle round %d: eps %.3g, min det %.3g, %d iterations",
                  rounds, eps, detmin, its)
        if detmin > tolerances.FLIP_FREE_MIN_DET:
            break
        budget = current_budget()
        if budget is not None and budget.exhausted:
            break
        sigma = max(1.0 - energy / max(energy_prev, 1e-300), 0.1)
        chi_min = float(regularized_determinant(np.array([detmin]), eps)[0][0])
        mu = (1 - sigma) * chi_min
        eps = 2.0 * np.sqrt(mu * (mu - detmin)) if detmin < mu else 1e-10
        energy_prev = untangle_energy(x, ref, eps)[0]
    return x, rounds, total_its
