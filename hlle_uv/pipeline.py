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
9. store     the numbers the output file will hold (a GLB's float32), with
             the few vertices its rounding would fold moved to ones it holds
10. metrics  distortion of the map as the file holds it

Each stage takes and returns small explicit data (the checked
:class:`~hlle_uv.surface.Mesh`, whose derived arrays every stage shares,
arrays and frozen records) and hands work to the second thread only through
the :class:`~hlle_uv.execution.Executor` it is given; timings per stage go
into the result.
"""

from __future__ import annotations

import logging
import time
from concurrent.futures import Future
from dataclasses import dataclass, field

import numpy as np

from hlle_uv import starts, tolerances
from hlle_uv._version import version as __version__
from hlle_uv.errors import SolverError, UsageError, shown
from hlle_uv.execution import Executor, Stages, default_executor, numerical, timed
from hlle_uv.geometry import checks, topology
from hlle_uv.hlle import flatten, normalize, sampling
from hlle_uv.metrics import distortion as metrics
from hlle_uv.options import RefineMode, one_chart_margin
from hlle_uv.refine import budget as refine_budget
from hlle_uv.refine import rounding
from hlle_uv.refine import stage as refinement
from hlle_uv.surface import Mesh

log = logging.getLogger("hlle_uv")

#: Every stage name of :func:`unwrap`, in the order they run (all but
#: check, place and metrics are skipped on some inputs), for progress
#: displays and the ``seconds`` of the metrics.
STAGES = ("check", "sample", "unfold", "hlle", "prepare", "extend", "normalize", "coarse_level",
          "coarse", "refine", "refine_direct", "tutte", "place", "store",
          "metrics")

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
        where the mesh was laid flat face by face instead, see hlle_uv.hlle.flatten.unfolds).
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


def _scale_free(points):
    """``points`` times the power of two that brings their largest magnitude
    into [0.5, 1): exact, for measures that do not depend on scale."""
    points = np.asarray(points, dtype=np.float64)
    largest = max(float(points.max()), -float(points.min())) if points.size else 0.0
    if largest == 0 or not np.isfinite(largest):
        return points
    return np.ldexp(points, -int(np.frexp(largest)[1]))


def _place(uv, *, margin, aspect):
    """Best box, then the unit square with a margin, texels square on the surface."""
    uv = uv @ normalize.min_area_rectangle_rotation(uv)
    return normalize.fit_unit_square(uv, margin=margin, aspect=aspect)


@dataclass(frozen=True)
class _Job:
    """What stages 2 to 7 work from.

    Attributes
    ----------
    mesh : Mesh
        The checked mesh at its working positions; the derived arrays the
        stages share (normals, edges, areas, boundary) are its properties,
        computed before any stage runs (:func:`_derive`).
    n_samples : int
        :func:`resolve_samples` of the option.
    refine : str
        A :class:`hlle_uv.options.RefineMode`.
    seed : int
    stages : Stages
    executor : hlle_uv.execution.Executor
        Where the stages hand work over to a second thread.
    progress : callable or None
        As :func:`unwrap` takes it.
    """

    mesh: Mesh
    n_samples: int
    refine: str
    seed: int
    stages: Stages
    executor: Executor
    progress: object = None

    @property
    def refining(self):
        return self.refine != RefineMode.NONE

    def detail(self, stage):
        """The callback of stage ``stage``'s detail texts (None without ``progress``)."""
        progress = self.progress
        return None if progress is None else (lambda text: progress(stage, 0.5, text))


@dataclass(frozen=True)
class _Starts:
    """What refinement (stage 7) starts from.

    Attributes
    ----------
    direct : (n, 2) float64
        The normalized HLLE map.
    coarse_uv : (n, 2) float64 or None
        The coarse warm start (:func:`hlle_uv.starts.coarse_start`), or None where none was tried.
    coarse : dict or None
        Its record for the metrics.
    sample : object
        The sample HLLE ran on (:func:`hlle_uv.hlle.sampling.geodesic_sample`).
    evals : (3,) float64
        HLLE's three smallest eigenvalues.
    prepared : object
        :func:`hlle_uv.refine.stage.prepare` of the mesh, a Future of it
        (built on the second thread), or None (``refine="none"``).
    """

    direct: np.ndarray
    coarse_uv: np.ndarray
    coarse: dict
    sample: object
    evals: np.ndarray
    prepared: object


def _derive(mesh):
    """Compute the derived arrays of ``mesh`` that the stages share, once.

    Before any stage runs: the second thread's stages read them too, and
    neither thread should compute them while the other does.  The face
    normals are dropped once the vertex normals and face areas are made of
    them (a large array no stage reads).
    """
    for name in ("vertex_normals", "edges", "face_areas"):
        getattr(mesh, name)
    mesh.forget("face_normals")
    for name in ("boundary_vertices", "boundary_loops"):
        getattr(mesh, name)


def _map(job):
    """Stages 2-7 of :func:`unwrap`.

    Returns
    -------
    uv : (n, 2) float64
    report : hlle_uv.refine.stage.RefineReport
    sample : object
    evals : (3,) float64
    coarse : dict or None
        The coarse warm start's record.
    """
    if flatten.unfolds(job.mesh):
        return _unfolded_map(job)
    return _refined(job, _warm_starts(job))


def _unfolded_map(job):
    """Stages 2-7 of a mesh with too few interior vertices for HLLE
    (:func:`hlle_uv.hlle.flatten.unfolds`)."""
    mesh, stages = job.mesh, job.stages
    sample = stages.run("sample", sampling.geodesic_sample, mesh.vertices, mesh.faces,
                        n_samples=mesh.n_vertices)
    coords = stages.run("unfold", flatten.unfolded, mesh.vertices, mesh.faces, mesh.edges)
    uv = stages.run("normalize", flatten.metric_layout, mesh, coords)
    uv, report = stages.run("refine", refinement.refine, mesh.vertices, mesh.faces, uv,
                            mode=job.refine, progress=job.detail("refine"), executor=job.executor)
    return uv, report, sample, np.full(3, np.nan), None


def _sample(job):
    """Stage 2, with the extension set up beside it on the second thread.

    The full-resolution Hessian depends on the mesh only and the
    extension's factorization on the sample only, not on the flat
    coordinates: both are built on the second thread while this one draws
    the sample and runs HLLE (each result is deterministic on its own; the
    heavy parts release the GIL).

    Returns
    -------
    sample : object
    setup : Future or None
        Of the extension (:func:`hlle_uv.hlle.flatten.extender`); None when the sample has
        every vertex.
    """
    mesh, executor = job.mesh, job.executor
    energy = None
    if job.n_samples < mesh.n_vertices:
        energy = executor.submit(flatten.full_hessian, mesh)
    sample = job.stages.run("sample", lambda: sampling.geodesic_sample(
        mesh.vertices, mesh.faces, n_samples=job.n_samples, areas=mesh.face_areas,
        graph=topology.edge_length_graph(mesh.vertices, mesh.faces, edges=mesh.edges)))
    if energy is None or sample.n_samples == mesh.n_vertices:
        return sample, None
    rtol = tolerances.EXTENSION_START_CG_TOL if job.refining else tolerances.EXTENSION_CG_TOL
    return sample, executor.submit(flatten.extension_setup, mesh, energy, sample, rtol)


def _hlle_map(job):
    """Stages 2-5: the sample's HLLE map, extended to every vertex, normalized.

    Returns
    -------
    uv : (n, 2) float64
    sample : object
    evals : (3,) float64
    h : sparse (s, s)
        The sample's Hessian energy.
    extender : callable or None
        The extension (:func:`hlle_uv.hlle.flatten.extender`) of a sample smaller than the mesh.
    prepared : object
        As :class:`_Starts` holds it.
    """
    mesh, stages, executor = job.mesh, job.stages, job.executor
    sample, setup = _sample(job)
    prepared = None
    if job.refining and setup is not None:
        # What refinement needs of the mesh alone, built on the second
        # thread as soon as it has set the extension up, while this thread
        # runs HLLE, extends its coordinates and normalizes them, rather
        # than on this thread after HLLE while the second thread idles.
        prepared = executor.submit(timed, stages.seconds, "prepare", refinement.prepare,
                                   mesh.vertices, mesh.faces, loops=mesh.boundary_loops,
                                   executor=executor)
    coords, evals, h = stages.run("hlle", flatten.flatten_sample, mesh, sample, job.seed)
    if job.refining and setup is None:
        prepared = stages.run("prepare", refinement.prepare, mesh.vertices, mesh.faces,
                              loops=mesh.boundary_loops, executor=executor)
    extender = None
    if setup is not None:
        def extend():
            prolong = setup.result()
            # Both solves on this thread while the second thread prepares.
            busy = prepared is not None and not prepared.done()
            return prolong, prolong(coords, Executor.serial() if busy else executor)
        extender, coords = stages.run("extend", extend)
    uv = stages.run("normalize", flatten.metric_layout, mesh, coords)
    return uv, sample, evals, h, extender, prepared


def _warm_level(mesh, h):
    """A sample of a full-resolution mesh and its extension by HLLE's Hessian ``h``."""
    level = sampling.geodesic_sample(mesh.vertices, mesh.faces, n_samples=DEFAULT_SAMPLES,
                                     areas=mesh.face_areas)
    return level, flatten.extender(h, mesh, level, tolerances.EXTENSION_START_CG_TOL)


def _warm_starts(job):
    """Stages 2-6: the HLLE map and, where refinement follows, its coarse warm start."""
    mesh = job.mesh
    uv, sample, evals, h, extender, prepared = _hlle_map(job)
    coarse_sample = sample
    if (job.refining and extender is None and mesh.n_vertices >= WARM_START_MIN_VERTICES
            and np.any(normalize.signed_areas(uv, mesh.faces) <= 0)):
        # A folded full-resolution map gets the same coarse warm start as a
        # sampled one: a sample of it, prolonged by the Hessian HLLE used.
        coarse_sample, extender = job.stages.run("coarse_level", _warm_level, mesh, h)
    h = None
    coarse_uv = coarse = None
    if job.refining and extender is not None:
        coarse_uv, coarse = job.stages.run("coarse", starts.coarse_start, mesh, coarse_sample, uv,
                                           extender, job.detail("coarse"), job.executor)
    # The extension (its energy, factorization or matrix slices) is the
    # largest allocation so far; the refinement that follows does not need
    # it, so it is not among the starts.
    return _Starts(direct=uv, coarse_uv=coarse_uv, coarse=coarse, sample=sample, evals=evals,
                   prepared=prepared)


def _refined(job, given):
    """Stage 7: refinement from the warm start, else from the direct one.

    Returns what :func:`_map` returns.
    """
    mesh, stages, coarse = job.mesh, job.stages, given.coarse
    prepared = given.prepared
    if isinstance(prepared, Future):
        prepared = numerical("prepare", prepared.result)
    warm = coarse is not None and coarse["used"]
    uv, report = stages.run("refine", lambda: refinement.refine(
        mesh.vertices, mesh.faces, given.coarse_uv if warm else given.direct, mode=job.refine,
        progress=job.detail("refine"), prepared=prepared))
    if warm and not report.flip_free:
        # The warm start is only a start: when refinement cannot finish from
        # it, the direct start gets its turn, so the warm start never costs
        # a flip-free result.
        log.info("refinement from the coarse warm start is not flip-free; retrying from HLLE")
        coarse.update(used=False, reason="refinement from it was not flip-free")
        uv, report = stages.run("refine_direct", refinement.refine, mesh.vertices, mesh.faces,
                                given.direct, mode=job.refine, progress=job.detail("refine"),
                                executor=job.executor)
    return uv, report, given.sample, given.evals, coarse


def _guaranteed(job, uv, report):
    """The refined HLLE map, or the Tutte-started one when HLLE's is not valid.

    Returns ``(uv, report, path)``.  A valid map (flip-free, no boundary
    crossings) from HLLE is kept as it is, so the Tutte path costs nothing
    where HLLE succeeds; otherwise the Tutte path's map replaces it when it
    is valid, or has fewer faults.
    """
    mesh = job.mesh
    if not job.refining:
        return uv, report, "hlle"
    faults = starts.faults(mesh, uv, report)
    if faults == 0:
        return uv, report, "hlle"
    log.info("the refined HLLE map has %d flipped triangles or boundary crossings; "
             "refining from Tutte's embedding", faults)
    try:
        other, other_report = job.stages.run("tutte", starts.tutte_map, mesh, job.refine,
                                             job.detail("tutte"), job.executor)
    except SolverError as error:
        log.warning("the guaranteed path failed (%s); keeping the HLLE map", error)
        return uv, report, "hlle"
    if np.all(np.isfinite(other)) and starts.faults(mesh, other, other_report) < faults:
        return other, other_report, "tutte"
    return uv, report, "hlle"


@dataclass(frozen=True)
class _Outcome:
    """How :func:`_valid_map` made its map: what the metrics report of it."""

    report: object
    path: str
    sample: object
    evals: np.ndarray
    coarse: dict


def _valid_map(job):
    """Stages 2-7, then the Tutte path where they leave the map invalid.

    Returns
    -------
    uv : (n, 2) float64
        Finite, not yet placed in the unit square.
    outcome : _Outcome
    """
    mesh = job.mesh
    updates = tolerances.HLLE_REFINE_UPDATES_PER_VERTEX * mesh.n_vertices
    with refine_budget.work_budget(updates) as budget:
        uv, report, sample, evals, coarse = _map(job)
    log.debug("refinement of the HLLE map: %d vertex updates (%.1f per vertex)",
              budget.spent, budget.spent / mesh.n_vertices)
    uv, report, path = _guaranteed(job, uv, report)
    if not np.all(np.isfinite(uv)):
        raise SolverError(f"{'refine' if job.refining else 'normalize'} stage failed "
                          "(the map has non-finite coordinates)")
    return uv, _Outcome(report, path, sample, evals, coarse)


def _measure(job, source, uv, stored, aspect):
    """The metrics of ``source`` and the placed map ``uv``, or of what ``stored`` holds.

    Of the input's own positions (or the numbers written of them), as
    `hlle-uv metrics` measures the output, scaled by a power of two: the
    same numbers to the bit (the metrics are scale-free), and no overflow
    from coordinates near 1e308.
    """
    points, coords = (source.vertices, uv) if stored is None else (stored.vertices, stored.uv)
    return metrics.distortion_metrics(
        _scale_free(points), job.mesh.faces, coords, boundary_loops=job.mesh.boundary_loops,
        aspect=aspect, executor=job.executor)


def _run_facts(job, outcome, scale, start, *, samples, margin, aspect, moved):
    """The metrics' fields that describe the run rather than the map (docs/metrics.md)."""
    report = outcome.report
    return {
        "name": job.mesh.name,
        "version": __version__,
        "n_samples": int(outcome.sample.n_samples),
        "boundary_loops": len(job.mesh.boundary_loops),
        "seams": 0,
        "charts": 1,
        "uv_scale": float(scale),
        "rounding_moved": int(moved),
        "eigenvalues": [float(e) for e in outcome.evals],
        "repairs": list(job.mesh.repairs),
        "refine": {"mode": report.mode, "flip_free": report.flip_free,
                "untangle_rounds": report.untangle_rounds, "iterations": report.iterations,
                "conformal_polish": report.conformal_polish, "coarse": outcome.coarse,
                "path": outcome.path},
        "options": {"samples": samples, "refine": job.refine.value, "margin": margin,
                 "seed": int(job.seed), "aspect": aspect},
        # (in stage order: a stage of the second thread ends out of turn)
        "seconds": dict(sorted(job.stages.seconds.items(), key=lambda item: STAGES.index(item[0])),
                     total=round(time.perf_counter() - start, 4)),
    }


def _check_options(margin, aspect, refine):
    """The refine mode as a :class:`RefineMode` and the margin as a float
    (``"auto"``: one chart's border); option values out of range are a
    UsageError."""
    margin = one_chart_margin(margin)
    if not (np.isfinite(float(aspect)) and float(aspect) > 0):
        raise UsageError(f"aspect must be a positive number, not {aspect}")
    return RefineMode.parse(refine), float(margin)


def unwrap(vertices, faces, *, samples="auto", refine="isometric",
           margin=tolerances.DEFAULT_MARGIN, seed=0, name="mesh", repairs=(), progress=None,
           aspect=1.0, store=None, executor=None):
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
    refine : {"isometric", "untangle", "none"} or hlle_uv.options.RefineMode
        ``"isometric"`` (default) untangles the HLLE map and then minimizes
        its geometric stretch; ``"untangle"`` stops once it is flip-free;
        ``"none"`` keeps the raw HLLE map (the paper's result, folds and
        all).  See :mod:`hlle_uv.refine.stage`.
    margin : float or "auto"
        Free border of the unit square per side, in ``[0, 0.5)``, or "auto" (0.02).
    seed : int
        Seeds the eigensolver's start vector: the same seed and BLAS thread
        count give the same result (the command line uses one BLAS thread).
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
        ``store(vertices, uv)``: the numbers an output file will hold (e.g.
        :func:`hlle_uv.formats.store_output` of the output path), an object
        with ``vertices``, ``uv`` and ``read_back``.  A valid map whose
        rounding there would fold is mended first (:mod:`hlle_uv.refine.rounding`),
        and the metrics describe the file as written (the result's ``stored``).
    executor : hlle_uv.execution.Executor, optional
        Where the stages hand work to a second thread (default:
        :func:`hlle_uv.execution.default_executor`); ``Executor.serial()``
        keeps every stage on the calling thread, with the same result.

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
    refine, margin = _check_options(margin, aspect, refine)
    start = time.perf_counter()
    stages = Stages(progress)
    executor = default_executor() if executor is None else executor
    given = Mesh(np.asarray(vertices), np.asarray(faces), name=name, repairs=tuple(repairs))
    # Every stage runs on the working positions (centred, about one unit
    # across); the result carries the input's own.
    source, mesh = stages.run("check", checks.checked_surface, given, executor)
    job = _Job(mesh, resolve_samples(samples, mesh.n_vertices), refine, seed, stages, executor,
               progress)
    _derive(mesh)
    uv, outcome = _valid_map(job)
    uv, scale = stages.run("place", _place, uv, margin=margin, aspect=float(aspect))
    uv, stored, moved = stages.run("store", rounding.store_valid, mesh, source.vertices, uv, store)
    measured = stages.run("metrics", _measure, job, source, uv, stored, float(aspect))
    measured.update(_run_facts(job, outcome, scale, start, samples=samples, margin=float(margin),
                               aspect=float(aspect), moved=moved))
    return UnwrapResult(mesh=source, uv=uv, metrics=measured, samples=outcome.sample.vertices,
                        eigenvalues=outcome.evals, stored=stored)
