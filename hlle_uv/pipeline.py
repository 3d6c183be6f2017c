"""The stages of hlle-uv, in order, behind one function: :func:`unwrap`.

1. check     refuse what cannot be flattened, repair what can
2. sample    a well-spread vertex subset with geodesic neighbourhoods
3. hlle      Hessian energy of the sample and its null space
4. extend    the sample's UVs carried to every vertex by the full Hessian
             (its energy and factorization are built during stages 2 and 3,
             on a second thread; the stage's time is what is left after HLLE)
5. normalize metric-correct linear map and orientation
6. coarse    (folded starts) refine the sample's coarse triangulation, its
             holes sealed, and prolong it: a warm start for the next stage
             (a folded full-resolution map of WARM_START_MIN_VERTICES or
             more first takes a sample of its own: coarse_level)
7. refine    untangle, then minimize stretch (hlle_uv.refine; its reference
             shapes and preconditioner pattern, stage "prepare", are built
             on the second thread once it has set the extension up, while
             this one runs stages 3 to 6; at full resolution, after stage 3)
8. place     best box, unit square with a margin
9. metrics   distortion of the final map

Each stage takes and returns small explicit data (arrays and frozen
records); timings per stage go into the result.
"""

from __future__ import annotations

import logging
import time
import queue
import warnings
from concurrent.futures import Future
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from hlle_uv import __version__, tolerances
from hlle_uv.geometry import checks
from hlle_uv.hlle import hessian
from hlle_uv.hlle import extension as interpolate
from hlle_uv.metrics import distortion as metrics
from hlle_uv.hlle import normalize
from hlle_uv.hlle import sampling
from hlle_uv.geometry import topology
from hlle_uv.refine import stage as refinement
from hlle_uv.refine import bijective as scaffold
from hlle_uv.errors import HlleUvError, InputError, SolverError, UsageError, shown
from hlle_uv.surface import Mesh
from hlle_uv.execution import second_core

log = logging.getLogger("hlle_uv")

#: Every stage name of :func:`unwrap`, in the order they run (all but
#: check, place and metrics are skipped on some inputs), for progress
#: displays and the ``seconds`` of the metrics.
STAGES = ("check", "sample", "unfold", "hlle", "prepare", "extend", "normalize", "coarse_level",
          "coarse", "refine", "refine_direct", "tutte", "place", "metrics")

#: Meshes up to this many vertices are flattened at full resolution by
#: default; larger ones through a sample of DEFAULT_SAMPLES vertices.
#: Above it, a sample is the cheaper way to the same map: when the full
#: resolution HLLE map folds, it is replaced by a sampled warm start anyway
#: (camelhead, 11k vertices, is quicker sampled than at full resolution), and
#: on a developable surface the extension is as exact as HLLE itself.
FULL_RESOLUTION_LIMIT = 6_000
DEFAULT_SAMPLES = 4_000
#: Above 64 × DEFAULT_SAMPLES vertices the automatic sample grows with the
#: mesh, one sample per this many vertices: the extension's conjugate
#: gradients slow down with the size of the Voronoi cells (a million-vertex
#: sheet's extension takes four times as long from 4,000 samples, cells of
#: 250 vertices, as from 16,000).
VERTICES_PER_SAMPLE = 64
#: A folded full-resolution map of at least this many vertices is
#: refined from a coarse warm start of DEFAULT_SAMPLES vertices.
WARM_START_MIN_VERTICES = 3 * DEFAULT_SAMPLES // 2


@dataclass(frozen=True)
class UnwrapResult:
    """What :func:`unwrap` returns.

    Attributes
    ----------
    mesh : Mesh
        The mesh that was flattened, after cleaning and repair (vertex
        indices refer to it; ``mesh.repairs`` says what changed).
    uv : (n, 2) float64
        One texture coordinate per vertex of ``mesh``, inside the unit
        square, counter-clockwise where the faces are.
    metrics : dict
        Distortion metrics and run facts (see ``docs/metrics.md``).
    samples : (s,) int64
        The vertices HLLE ran on.
    eigenvalues : (3,) float64
        The three smallest eigenvalues of the sample's Hessian energy (nan
        where the mesh was laid flat face by face instead, see _unfolds).
    stored : object or None
        What ``unwrap``'s ``store`` made of ``mesh.vertices`` and ``uv``
        (the numbers the metrics describe), or None without ``store``.
    """

    mesh: Mesh
    uv: np.ndarray
    metrics: dict
    samples: np.ndarray
    eigenvalues: np.ndarray = field(repr=False)
    stored: object = field(default=None, repr=False)


def resolve_samples(samples, n_vertices):
    """The sample size for a ``samples`` option value.

    Parameters
    ----------
    samples : int, "all" or "auto"
    n_vertices : int

    Returns
    -------
    int
    """
    if samples in (None, "auto"):
        if n_vertices <= FULL_RESOLUTION_LIMIT:
            return n_vertices
        return max(DEFAULT_SAMPLES, n_vertices // VERTICES_PER_SAMPLE)
    if samples == "all":
        return n_vertices
    try:
        count = int(samples)
    except (TypeError, ValueError):
        raise UsageError(
            f"samples must be a whole number, 'all' or 'auto', not {shown(samples)}") from None
    if count < 50:
        raise UsageError(f"samples must be at least 50, not {count}")
    return min(count, n_vertices)


class _Stages:
    """Stage timer that also reports progress."""

    def __init__(self, progress):
        self.seconds = {}
        self._progress = progress

    def run(self, name, fn, *args, **kwargs):
        if self._progress is not None:
            self._progress(name, 0.0)
        start = time.perf_counter()
        out = numerical(name, fn, *args, **kwargs)
        self.seconds[name] = round(time.perf_counter() - start, 4)
        log.debug("%s: %.3f s", name, self.seconds[name])
        if self._progress is not None:
            self._progress(name, 1.0)
        return out


#: What a numerical stage raises when its numbers fail it, as opposed to a
#: programming error: LinAlgError (a singular factorization), ARPACK's
#: errors (RuntimeError), FloatingPointError and the other arithmetic
#: errors, ValueError (scipy's "array must not contain infs or NaNs") and
#: AssertionError (from a library's internal checks); not RecursionError,
#: which the command line reports as the resource failure it is.
_NUMERICAL_ERRORS = (np.linalg.LinAlgError, ArithmeticError, RuntimeError, ValueError,
                     AssertionError)


def numerical(name, fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` as stage ``name``: its numerical failures raised
    as one-line SolverErrors (chained), its floating-point warnings logged.

    numpy's RuntimeWarnings would otherwise reach stderr with a source line;
    an operation that makes inf or nan on purpose says so with np.errstate,
    and one that does not is caught by the finiteness checks of the stages'
    results (:func:`unwrap`), not by the warning.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        try:
            out = fn(*args, **kwargs)
        except (HlleUvError, RecursionError):
            raise
        except _NUMERICAL_ERRORS as exc:
            text = str(exc).strip().splitlines()
            reason = f"{type(exc).__name__}: {text[0][:160]}" if text else type(exc).__name__
            raise SolverError(f"{name} stage failed ({reason})") from exc
    for warning in caught:
        log.debug("%s: %s: %s", name, warning.category.__name__, warning.message)
    return out


def _scale_free(points):
    """``points`` times the power of two that brings their largest magnitude
    into [0.5, 1): exact, for measures that do not depend on scale."""
    points = np.asarray(points, dtype=np.float64)
    largest = max(float(points.max()), -float(points.min())) if points.size else 0.0
    if largest == 0 or not np.isfinite(largest):
        return points
    return np.ldexp(points, -int(np.frexp(largest)[1]))


def _timed(seconds, name, fn, *args, **kwargs):
    """``fn(*args, **kwargs)``, its wall time stored as ``seconds[name]`` (a stage run
    on the second core, without progress reports)."""
    start = time.perf_counter()
    out = fn(*args, **kwargs)
    seconds[name] = round(time.perf_counter() - start, 4)
    log.debug("%s (second core): %.3f s", name, seconds[name])
    return out


def _hessian_of(points, adjacency, normals, boundary, *, degree=2, unbend=False,
                min_size=tolerances.MIN_NEIGHBOURHOOD, fill=None):
    """Hessian energy with neighbourhoods grown where a fit is unstable."""
    # The test's tangent coordinates serve the energy, unless it unbends.
    tangents = None if unbend else hessian.TangentCache(len(points))

    def poor(hoods, rows):
        return hessian.poor_fits(points, hoods, rows, tolerances.MIN_FIT_CONDITIONING,
                                 normals=normals, tangents=tangents)

    hoods = hessian.ring_neighbourhoods(adjacency, needs_growth=poor, boundary=boundary,
                                        min_size=min_size, points=points, fill=fill)
    return hessian.hessian_energy(points, hoods, normals=normals, degree=degree, unbend=unbend,
                                  tangents=tangents), hoods


def _flatten_sample(mesh, sample, normals, boundary, seed):
    """HLLE on the sample: its flat coordinates, eigenvalues and Hessian energy."""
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


def _full_hessian(mesh, normals, boundary):
    """The full-resolution Hessian energy of the extension."""
    adjacency = topology.vertex_adjacency(mesh.faces, mesh.n_vertices)
    h_full, _ = _hessian_of(mesh.vertices, adjacency, normals, boundary,
                            fill=tolerances.LOW_VALENCE_FILL)
    return h_full


def _extender(h, mesh, sample, normals, rtol=None):
    """The extension of the sample's UVs by the full-resolution Hessian ``h``.

    ``rtol``: its iterative solve's residual (``EXTENSION_START_CG_TOL``
    where refinement follows: the extension is then only a start; default
    ``EXTENSION_CG_TOL``).
    """
    guess = interpolate.affine_guess(mesh.vertices, normals, sample.vertices, sample.cell,
                                     sample.adjacency)
    return interpolate.hessian_extender(h, sample.vertices, guess=guess, rtol=rtol)


def _extension_setup(mesh, normals, boundary, sampled, rtol):
    """The extension, built as soon as the mesh allows: its energy first, then,
    once the queue ``sampled`` hands over the sample, its factorization.

    The full-resolution Hessian is a local here, so it is freed as soon as
    the extension has taken what it needs of it (at a million vertices,
    0.2 GB while the extension is solved and refinement prepared).
    Returns None when the sample has every vertex or sampling failed (None
    in the queue).
    """
    h = _full_hessian(mesh, normals, boundary)
    sample = sampled.get()
    if sample is None or sample.n_samples == mesh.n_vertices:
        return None
    return _extender(h, mesh, sample, normals, rtol)


def _extension(mesh, sample, normals, boundary):
    """The full-resolution Hessian extension from the sample."""
    return _extender(_full_hessian(mesh, normals, boundary), mesh, sample, normals)


def _metric_layout(mesh, coords, edges, areas):
    """Metric-correct linear map, counter-clockwise where the faces are."""
    linear = normalize.isometric_linear_fit(coords, mesh.vertices, edges, mesh.faces)
    return normalize.orient_counter_clockwise(coords @ linear, mesh.faces, areas)


def _coarse_start(mesh, sample, uv, extender, loops, progress):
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

    Returns
    -------
    uv : (n, 2) float64
    record : dict
        For the metrics: coarse size, whether it was used, and why not.
    """
    before = int(np.count_nonzero(normalize.signed_areas(uv, mesh.faces) <= 0))
    if before == 0:
        return uv, {"vertices": int(sample.n_samples), "used": False,
                    "reason": "direct start is flip-free"}
    faces = sampling.dual_triangles(mesh.faces, sample)
    record = {"vertices": int(sample.n_samples), "faces": int(len(faces)), "used": False}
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
    coarse_uv, report = refinement.refine(sealed_vertices, sealed_faces, start,
                                          mode=refinement.COARSE_MODE, progress=progress)
    coarse_uv = coarse_uv[:sample.n_samples]
    record.update(iterations=report.iterations, flip_free=report.flip_free,
                  sealed_holes=len(sealed))
    if not report.flip_free:
        record["reason"] = "coarse refinement is not flip-free"
        return uv, record
    if metrics.boundary_self_intersections(coarse_uv, coarse_loops):
        record["reason"] = "coarse map overlaps itself"
        return uv, record
    # Refinement rescales its start to the surface's area, so the coarse
    # map's scale does not matter.
    prolonged = extender(coarse_uv)
    after = int(np.count_nonzero(normalize.signed_areas(prolonged, mesh.faces) <= 0))
    record.update(inverted_direct=before, inverted_prolonged=after)
    if after >= before:
        record["reason"] = "prolonged map is no less folded"
        return uv, record
    # Near the boundary the extension extrapolates; where that makes the
    # boundary cross itself and the direct start did not, untangling the
    # crossing would cost more than the warm start saves.
    if (metrics.boundary_self_intersections(prolonged, loops)
            > metrics.boundary_self_intersections(uv, loops)):
        record["reason"] = "prolonged map has more boundary crossings"
        return uv, record
    record["used"] = True
    return prolonged, record


def _unfolds(mesh, boundary):
    """Whether the start is :func:`_unfolded` instead of HLLE.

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
    interior = mesh.n_vertices - int(np.count_nonzero(boundary))
    return interior < tolerances.HLLE_MIN_INTERIOR_VERTICES


def _unfolded(vertices, faces, edges):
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


def _place(uv, *, margin, aspect):
    """Best box, then the unit square with a margin, texels square on the surface."""
    uv = uv @ normalize.min_area_rectangle_rotation(uv)
    return normalize.fit_unit_square(uv, margin=margin, aspect=aspect)


def _map(mesh, stages, n_samples, normals, boundary, edges, areas, loops, refine, seed, progress):
    """Stages 2-7 of :func:`unwrap`."""
    if _unfolds(mesh, boundary):
        sample = stages.run("sample", sampling.geodesic_sample, mesh.vertices, mesh.faces,
                            n_samples=mesh.n_vertices)
        coords = stages.run("unfold", _unfolded, mesh.vertices, mesh.faces, edges)
        uv = stages.run("normalize", _metric_layout, mesh, coords, edges[0], areas)
        uv, report = stages.run("refine", refinement.refine, mesh.vertices, mesh.faces, uv,
                                mode=refine, progress=None if progress is None else (
                                    lambda text: progress("refine", 0.5, text)))
        return uv, report, sample, np.full(3, np.nan), None
    extender = None
    # The full-resolution Hessian depends on the mesh only and its
    # factorization on the sample only, not on the flat coordinates:
    # both are built on the second core while the sample and HLLE are
    # computed (each result is deterministic on its own; the heavy parts
    # release the GIL).
    setup = prepared = None
    if n_samples < mesh.n_vertices:
        sampled = queue.SimpleQueue()
        rtol = (tolerances.EXTENSION_CG_TOL if refine == "none"
                else tolerances.EXTENSION_START_CG_TOL)
        setup = second_core().submit(_extension_setup, mesh, normals, boundary, sampled, rtol)
    sample = None
    try:
        sample = stages.run("sample", lambda: sampling.geodesic_sample(
            mesh.vertices, mesh.faces, n_samples=n_samples, areas=areas,
            graph=topology.edge_length_graph(mesh.vertices, mesh.faces, edges=edges)))
    finally:
        if setup is not None:
            sampled.put(sample)  # None if sampling failed: the second core stops waiting
    extending = setup is not None and sample.n_samples < mesh.n_vertices
    if refine != "none" and extending:
        # What refinement needs of the mesh alone, built on the second core
        # as soon as it has set the extension up, while this thread runs
        # HLLE, extends its coordinates and normalizes them, rather than on
        # this thread after HLLE while the second core idles.
        prepared = second_core().submit(_timed, stages.seconds, "prepare", refinement.prepare,
                                        mesh.vertices, mesh.faces, loops=loops)
    coords, evals, h = stages.run("hlle", _flatten_sample, mesh, sample, normals, boundary, seed)
    if refine != "none" and not extending:
        prepared = stages.run("prepare", refinement.prepare, mesh.vertices, mesh.faces,
                              loops=loops)
    if extending:
        def extend():
            prolong = setup.result()
            # Both solves on this thread while the second core prepares.
            return prolong, prolong(coords, parallel=prepared is None or prepared.done())
        extender, coords = stages.run("extend", extend)
    coarse_sample = sample
    uv = stages.run("normalize", _metric_layout, mesh, coords, edges[0], areas)
    if (refine != "none" and extender is None and mesh.n_vertices >= WARM_START_MIN_VERTICES
            and np.any(normalize.signed_areas(uv, mesh.faces) <= 0)):
        # A folded full-resolution map gets the same coarse warm start as a
        # sampled one: a sample of it, prolonged by the Hessian HLLE used.
        def warm_level():
            level = sampling.geodesic_sample(mesh.vertices, mesh.faces, n_samples=DEFAULT_SAMPLES,
                                             areas=areas)
            return level, _extender(h, mesh, level, normals, tolerances.EXTENSION_START_CG_TOL)
        coarse_sample, extender = stages.run("coarse_level", warm_level)
    h = None
    coarse = None
    if refine != "none" and extender is not None:
        coarse_detail = None if progress is None else (
            lambda text: progress("coarse", 0.5, text))
        coarse_uv, coarse = stages.run("coarse", _coarse_start, mesh, coarse_sample, uv,
                                       extender, loops, coarse_detail)
    # The extension (its energy, factorization or matrix slices) is the
    # largest allocation so far; the refinement that follows does not need
    # it, and the futures would keep it alive.
    extender = setup = None
    if isinstance(prepared, Future):
        prepared = numerical("prepare", prepared.result)
    detail = None if progress is None else (lambda text: progress("refine", 0.5, text))
    direct = uv
    if coarse is not None and coarse["used"]:
        uv = coarse_uv
    uv, report = stages.run("refine", lambda: refinement.refine(
        mesh.vertices, mesh.faces, uv, mode=refine, progress=detail,
        prepared=prepared))
    if coarse is not None and coarse["used"] and not report.flip_free:
        # The warm start is only a start: when refinement cannot finish from
        # it, the direct start gets its turn, so the warm start never costs
        # a flip-free result.
        log.info("refinement from the coarse warm start is not flip-free; retrying from HLLE")
        coarse.update(used=False, reason="refinement from it was not flip-free")
        uv, report = stages.run("refine_direct", refinement.refine, mesh.vertices, mesh.faces,
                                direct, mode=refine, progress=detail)
    return uv, report, sample, evals, coarse


def _faults(mesh, uv, report, loops):
    """Flipped triangles plus boundary crossings of a refined map (0: valid)."""
    flipped = 0 if report.flip_free else int(np.sum(normalize.signed_areas(uv, mesh.faces) <= 0)
                                             or 1)
    return flipped + metrics.boundary_self_intersections(uv, loops)


def _tutte_map(mesh, loops, refine, progress):
    """Tutte's embedding, refined without ever leaving the injective maps.

    The embedding is injective by construction (:func:`hlle_uv.refine.stage.tutte_embedding`);
    ``"untangle"`` stops there (it is flip-free).  Otherwise the bijective
    refinement (:mod:`hlle_uv.refine.bijective`) lowers its stretch, every iterate
    flip-free and free of boundary crossings.
    """
    start = refinement.tutte_embedding(mesh.vertices, mesh.faces, loops)
    if refine == "untangle":
        return start, refinement.RefineReport("untangle", 0, 0, True, False)
    if mesh.n_vertices > tolerances.BIJECTIVE_MAX_VERTICES:
        # The Newton system's factorization grows faster than the mesh:
        # above this size the stretch stage's L-BFGS, whose crossing guard
        # and flip-free line search keep every iterate injective too, at a
        # cost bounded by the vertex count (multigrid preconditioner).
        prepared = refinement.prepare(mesh.vertices, mesh.faces, loops=loops)
        return refinement.refine(mesh.vertices, mesh.faces, start, mode=refine,
                                 progress=progress, prepared=prepared, injective=True)
    ref = refinement.reference_shapes(mesh.vertices, mesh.faces)
    uv, bijective = scaffold.refine_bijective(
        mesh.vertices, mesh.faces, start, loops, ref,
        max_iterations=tolerances.BIJECTIVE_MAX_ITERATIONS, progress=progress)
    log.debug("bijective refinement: %d iterations, stretch_l2 %.4f, %.2f s",
              bijective.iterations, bijective.stretch_l2, bijective.seconds)
    flip_free = bool(np.all(normalize.signed_areas(uv, mesh.faces) > 0))
    return uv, refinement.RefineReport(refine, 0, bijective.iterations, flip_free, False)


def _guaranteed(mesh, stages, uv, report, loops, refine, progress):
    """The refined HLLE map, or the Tutte-started one when HLLE's is not valid.

    Returns ``(uv, report, path)``.  A valid map (flip-free, no boundary
    crossings) from HLLE is kept as it is, so the Tutte path costs nothing
    where HLLE succeeds; otherwise the Tutte path's map replaces it when it
    is valid, or has fewer faults.
    """
    if refine == "none":
        return uv, report, "hlle"
    faults = _faults(mesh, uv, report, loops)
    if faults == 0:
        return uv, report, "hlle"
    log.info("the refined HLLE map has %d flipped triangles or boundary crossings; "
             "refining from Tutte's embedding", faults)
    detail = None if progress is None else (lambda text: progress("tutte", 0.5, text))
    try:
        other, other_report = stages.run("tutte", _tutte_map, mesh, loops, refine, detail)
    except SolverError as error:
        log.warning("the guaranteed path failed (%s); keeping the HLLE map", error)
        return uv, report, "hlle"
    if np.all(np.isfinite(other)) and _faults(mesh, other, other_report, loops) < faults:
        return other, other_report, "tutte"
    return uv, report, "hlle"


def unwrap(vertices, faces, *, samples="auto", refine="isometric",
           margin=tolerances.DEFAULT_MARGIN, seed=0, name="mesh", repairs=(), progress=None,
           aspect=1.0, store=None):
    """Flatten an open triangle mesh into the unit texture square.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    samples : int, "all" or "auto"
        How many vertices HLLE runs on; the others are interpolated.
        ``"auto"`` uses every vertex up to ``FULL_RESOLUTION_LIMIT``, then
        ``DEFAULT_SAMPLES``, and one in ``VERTICES_PER_SAMPLE`` beyond
        256,000 vertices.
    refine : {"isometric", "untangle", "none"}
        ``"isometric"`` (default) untangles the HLLE map and then minimizes
        its geometric stretch; ``"untangle"`` stops once it is flip-free;
        ``"none"`` keeps the raw HLLE map (the paper's result, folds and
        all).  See :mod:`hlle_uv.refine.stage`.
    margin : float
        Free border of the unit square on each side, in ``[0, 0.5)``.
    seed : int
        Seeds the eigensolver's start vector; results are deterministic
        for a given seed and BLAS thread count (the command line uses one
        BLAS thread; see README).
    name : str
        Used in messages and metrics.
    repairs : sequence of str
        Notes from loading, carried into the result.
    progress : callable, optional
        ``progress(stage, fraction, detail=None)`` is called as stages start
        (fraction 0) and end (1), and in between with a short ``detail``
        text during long stages (refinement).
    aspect : float
        Width over height of the texture image: the layout fills the
        texture square so that every texel covers a square of the surface
        (``v`` scaled ``aspect`` times as much as ``u``), and the metrics
        measure distortion in texel space (``texture_aspect``).
    store : callable, optional
        ``store(vertices, uv)`` returns the numbers an output file will hold
        (e.g. :func:`hlle_uv.formats.store_output` of the output path): an
        object with ``vertices`` and ``uv`` as a reader gets them back.
        The metrics are then measured on those, so they describe the file
        as written; the object is the result's ``stored``.

    Returns
    -------
    UnwrapResult

    Raises
    ------
    InputError
        The mesh is refused (closed, non-manifold, several components...).
    UsageError
        An option is out of range.
    SolverError
        A numerical stage failed.
    """
    if not (0.0 <= float(margin) < 0.5):
        raise UsageError(f"margin must be in [0, 0.5), not {margin}")
    if not (np.isfinite(float(aspect)) and float(aspect) > 0):
        raise UsageError(f"aspect must be a positive number, not {aspect}")
    if refine not in refinement.REFINE_MODES:
        raise UsageError(
            f"refine must be one of {', '.join(refinement.REFINE_MODES)}, not {shown(refine)}")
    start = time.perf_counter()
    stages = _Stages(progress)
    given = Mesh(np.asarray(vertices), np.asarray(faces), name=name, repairs=tuple(repairs))
    # Every stage runs on the working positions (centred, about one unit
    # across); the result carries the input's own.
    source, mesh, edges, areas, face_normals = stages.run("check", checks.checked_surface, given)
    n_samples = resolve_samples(samples, mesh.n_vertices)

    normals = topology.vertex_normals(mesh.vertices, mesh.faces, normals=face_normals)
    del face_normals
    # Edges, face areas and boundary once for every stage, not again in
    # each (the edges alone are one of the costlier passes); the check's
    # own, as the face normals above, unless it re-oriented faces.
    if edges is None:
        edges = topology.edge_counts(mesh.faces)
    if areas is None:
        areas = topology.face_areas(mesh.vertices, mesh.faces)
    boundary = np.zeros(mesh.n_vertices, dtype=bool)
    boundary[topology.boundary_edges(mesh.faces, edges=edges)[:, 0]] = True
    loops = topology.boundary_loops(mesh.faces, edges=edges)
    with refinement.work_budget(tolerances.HLLE_REFINE_UPDATES_PER_VERTEX * mesh.n_vertices) as budget:
        uv, report, sample, evals, coarse = _map(
            mesh, stages, n_samples, normals, boundary, edges, areas, loops, refine, seed,
            progress)
    log.debug("refinement of the HLLE map: %d vertex updates (%.1f per vertex)",
              budget.spent, budget.spent / mesh.n_vertices)
    uv, report, path = _guaranteed(mesh, stages, uv, report, loops, refine, progress)
    if not np.all(np.isfinite(uv)):
        raise SolverError(f"{'refine' if refine != 'none' else 'normalize'} stage failed "
                          "(the map has non-finite coordinates)")
    uv, scale = stages.run("place", _place, uv, margin=margin, aspect=float(aspect))

    def measure():
        # Of the input's own positions (or the numbers written of them), as
        # `hlle-uv metrics` measures the output, scaled by a power of two:
        # the same numbers to the bit (the metrics are scale-free), and no
        # overflow from coordinates near 1e308.
        stored = None if store is None else store(source.vertices, uv)
        points, coords = (source.vertices, uv) if stored is None else (stored.vertices, stored.uv)
        return stored, metrics.distortion_metrics(_scale_free(points), mesh.faces, coords,
                                                  boundary_loops=loops, aspect=float(aspect))

    stored, measured = stages.run("metrics", measure)
    measured.update(
        name=name,
        version=__version__,
        n_samples=int(sample.n_samples),
        boundary_loops=len(loops),
        seams=0,
        charts=1,
        uv_scale=float(scale),
        eigenvalues=[float(e) for e in evals],
        repairs=list(mesh.repairs),
        refine={"mode": report.mode, "flip_free": report.flip_free,
                "untangle_rounds": report.untangle_rounds, "iterations": report.iterations,
                "conformal_polish": report.conformal_polish, "coarse": coarse, "path": path},
        options={"samples": samples, "refine": refine, "margin": float(margin), "seed": int(seed),
                 "aspect": float(aspect)},
        # (in stage order: a stage of the second core ends out of turn)
        seconds=dict(sorted(stages.seconds.items(), key=lambda item: STAGES.index(item[0])),
                     total=round(time.perf_counter() - start, 4)),
    )
    return UnwrapResult(mesh=source, uv=uv, metrics=measured,
                        samples=sample.vertices, eigenvalues=evals, stored=stored)
