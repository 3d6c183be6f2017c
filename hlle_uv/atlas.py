"""Surfaces the one-chart path refuses: cut into charts, each flattened, packed in one square.

:func:`topology_cuts` says why a mesh needs seams: a closed surface, one
with handles, several components or non-manifold edges and vertices
cannot be flattened as one cut-free chart.  :func:`unwrap_atlas` then

1. splits non-manifold edges and bowtie vertices apart, orients every
   part consistently, and takes each connected component as a chart;
2. cuts each one to genus 0 with at least one boundary loop
   (:mod:`hlle_uv.geometry.cuts`: tree-cotree loops for the handles, a
   shortest path between far vertices to open a closed sphere);
3. flattens each chart with the one-chart pipeline
   (:func:`hlle_uv.pipeline.unwrap`: HLLE, then the guaranteed flip-free
   path), slitting it toward its boundary while its stretch stays above
   the target and a slit helps (:func:`_flattened`);
4. scales each chart so that its UV area is its 3D area (one texel
   density) and packs the charts by their shapes on a texel grid, a few
   texels apart and inside a border of half that (``--margin auto``),
   turned but never mirrored (:mod:`hlle_uv.packing`; boxes in rows on a
   texture that is not square).

The result has one UV per vertex of the cut mesh: seam vertices are split
(their positions repeated), which a GLB stores as they are.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from hlle_uv.errors import InputError, count_words
from hlle_uv.geometry import checks, cuts, measures, topology
from hlle_uv.hlle import normalize
from hlle_uv.refine import rounding
from hlle_uv.surface import Mesh

log = logging.getLogger("hlle_uv")


@dataclass(frozen=True)
class Chart:
    """One piece of the cut mesh.

    Attributes
    ----------
    faces : (f,) int64
        Indices into the cleaned input's faces.
    vertices : (k,) int64
        The cleaned input's vertex of each chart vertex (seam vertices repeat).
    chart_faces : (f, 3) int64
        The chart's triangles on its own vertices.
    reason : str
        Why it was cut (``"genus 2"``, ``"closed"``) or ``""``.
    seam_edges : int
    """

    faces: np.ndarray
    vertices: np.ndarray
    chart_faces: np.ndarray
    reason: str
    seam_edges: int


def topology_cuts(vertices, faces):
    """Why a mesh needs seams: ``""`` for one open genus-0 piece, else a short reason."""
    faces = np.asarray(faces, dtype=np.int64)
    n = len(vertices)
    _, label = topology.connected_components(faces, n)
    count = len(np.unique(label[faces.ravel()]))  # unreferenced vertices are not parts
    if count > 1:
        return f"{count} components"
    edges = topology.edge_counts(faces)
    if np.any(edges[1] > 2):
        return "non-manifold edges"
    if len(topology.nonmanifold_vertices(faces, n, edges=edges)):
        return "non-manifold vertices"
    genus, loops = checks.surface_genus(faces, n, edges)
    if genus > 0:
        return f"genus {genus}"
    if loops == 0:
        return "closed"
    return ""


def _manifold(mesh):
    """``mesh`` with non-manifold edges and bowtie vertices split apart (a repair note each)."""
    faces = mesh.faces
    edges, counts, _ = topology.edge_counts(faces)
    many = int(np.count_nonzero(counts > 2))
    # (The vertex test assumes manifold edges; splitting those splits
    # the vertices on them too.)
    bowties = [] if many else topology.nonmanifold_vertices(faces, len(mesh.vertices),
                                                            edges=(edges, counts, _))
    if not many and not len(bowties):
        return mesh
    new_faces, source = cuts.cut_open(faces, len(mesh.vertices), np.zeros((0, 2), np.int64))
    notes = []
    if many:
        notes.append(f"split {count_words(many, 'non-manifold edge')} apart")
    if len(bowties):
        notes.append(f"split {count_words(len(bowties), 'non-manifold vertex', 'non-manifold vertices')} apart")
    return Mesh(mesh.vertices[source], new_faces, name=mesh.name,
                repairs=tuple(mesh.repairs) + tuple(notes))


def _oriented(mesh):
    """``mesh`` with every part's faces wound one way (the one of larger area), or refused.

    Cutting keeps only edges whose two faces agree on orientation, so a
    part wound inconsistently would fall apart along its disagreements.
    """
    flip = topology.orientation_flips(mesh.faces,
                                      weights=measures.face_areas(mesh.vertices, mesh.faces))
    if flip is None:
        raise InputError("the surface is not orientable (like a Moebius strip); "
                         "hlle-uv needs an orientable surface")
    return checks.reoriented(mesh, flip)


def _component_charts(vertices, faces):
    """:class:`Chart` of every component, each cut to genus 0 with a boundary."""
    n = len(vertices)
    _, label = topology.connected_components(faces, n)
    face_label = label[faces[:, 0]]
    charts = []
    for k in np.unique(face_label):
        ids = np.flatnonzero(face_label == k)
        used, local = np.unique(faces[ids], return_inverse=True)
        local = local.reshape(-1, 3)
        positions = vertices[used]
        edges = topology.edge_counts(local)
        genus, n_loops = checks.surface_genus(local, len(used), edges)
        if genus > 0:
            pairs, reason = cuts.handle_loops(positions, local), f"genus {genus}"
        elif n_loops == 0:
            pairs, reason = cuts.opening_cut(positions, local), "closed"
        else:
            pairs, reason = np.zeros((0, 2), dtype=np.int64), ""
        chart_faces, source = cuts.cut_open(local, len(used), pairs)
        charts.append(Chart(faces=ids, vertices=used[source], chart_faces=chart_faces,
                            reason=reason, seam_edges=len(pairs)))
    return charts


#: Charts are slit further while their stretch_l2 is above this (unless
#: --max-stretch says otherwise): the stretch of a good atlas chart.
STRETCH_TARGET = 1.1
#: At most this many rounds of slits per chart, each one more flattening of it.
MAX_SLITS = 6
#: Rings over which a slit's start looks for compression.
SMOOTHING_RINGS = 5


def _flattened(vertices, chart, name, stretch_target, options, required=False):
    """Flatten ``chart``; slit it while its stretch stays above the target and slits help.

    Each slit runs from an interior vertex whose triangles are most
    compressed (the largest per-triangle L2 stretch, Sander et al.) along
    a shortest path to the chart's boundary, as the cut augmentation of
    geometry images (Gu, Gortler and Hoppe 2002): the map can then open
    there, the way a cone singularity relieves a closed surface's
    curvature.  A round of slits is kept only when it lowers the chart's
    stretch.

    Toward the default target (a soft one) each round adds one slit: the
    fewest seams.  When the target is ``required`` (``--max-stretch``)
    each round doubles the slits of the last, each from its own
    compressed region (:func:`_slits`): a stretch that one slit per
    flattening would need dozens of rounds to bring down then takes a
    handful.  A required round that does not lower the stretch is not
    kept, but the next one still tries twice as many regions: a few slits
    can leave a chart's stretch where it was (the bunny's first four
    rounds) while more relieve it.

    Returns
    -------
    chart : Chart
        With the slits' vertices split.
    faces : (f, 3) int64
        Its triangles as the one-chart pipeline checked them.
    uv : (k, 2) float64
        In surface units (UV area equal to 3D area), its box at the origin.
    """
    faces, uv, stretch = _chart_map(vertices[chart.vertices], chart.chart_faces, name, options)
    count = 1
    for _ in range(MAX_SLITS if stretch_target is not None else 0):
        if not stretch > stretch_target:
            break
        slit = _slits(vertices[chart.vertices], faces, uv, count, stretch_target)
        if slit is None:
            break
        chart_faces, source = cuts.cut_open(faces, len(chart.vertices), slit)
        trial = _chart_map(vertices[chart.vertices[source]], chart_faces, name, options)
        log.debug("%s: %d slit%s, %d edges: stretch_l2 %.4g -> %.4g", name, count,
                  "" if count == 1 else "s", len(slit), stretch, trial[2])
        if not trial[2] < stretch:
            if required:
                # A required target is not given up on because a few slits
                # did not pay: the next round tries twice as many regions.
                count *= 2
                continue
            break
        chart = Chart(faces=chart.faces, vertices=chart.vertices[source], chart_faces=chart_faces,
                      reason=chart.reason or "stretch", seam_edges=chart.seam_edges + len(slit))
        faces, uv, stretch = trial
        if required:
            count *= 2
    # Surface units: the chart's UV area made its 3D area, so that every
    # chart gets the same texels per unit of surface on average.
    uv = uv * np.sqrt(float(measures.face_areas(vertices[chart.vertices], faces).sum())
                      / max(float(np.sum(np.abs(normalize.signed_areas(uv, faces)))), 1e-300))
    return chart, faces, uv - uv.min(axis=0)


def _chart_map(vertices, faces, name, options):
    """One chart's flip-free map: ``(faces (f, 3), uv (k, 2), stretch_l2)``.

    A chart is a disk (with holes) whose cut boundary HLLE's local fits
    handle badly, so the one-chart pipeline mostly ends on its guaranteed
    path after spending its HLLE attempt: the chart goes there directly,
    Tutte's embedding refined without leaving the injective maps
    (:mod:`hlle_uv.refine.bijective`).  Above that refinement's size
    limit, or when ``--refine`` asks for less than ``isometric``, the
    one-chart pipeline runs instead.
    """
    from hlle_uv import pipeline, tolerances
    from hlle_uv.options import RefineMode
    from hlle_uv.refine import bijective, reference, tutte

    refine = RefineMode.parse(options.get("refine", RefineMode.ISOMETRIC))
    if refine == RefineMode.ISOMETRIC and len(vertices) <= tolerances.BIJECTIVE_MAX_VERTICES:
        loops = topology.boundary_loops(faces)
        start = tutte.tutte_embedding(vertices, faces, loops)
        uv, report = bijective.refine_bijective(
            vertices, faces, start, loops, reference.reference_shapes(vertices, faces),
            max_iterations=tolerances.BIJECTIVE_MAX_ITERATIONS)
        if np.all(normalize.signed_areas(uv, faces) > 0) and np.isfinite(report.stretch_l2):
            return faces, uv, float(report.stretch_l2)
    result = pipeline.unwrap(vertices, faces, margin=0.0, name=name, **options)
    if len(result.mesh.faces) != len(faces):
        raise InputError(f"{name} lost triangles in its check")
    return result.mesh.faces, result.uv, float(result.metrics["stretch_l2"])


def _compression(vertices, faces, uv):
    """Per vertex (n,): the 3D-area-weighted mean L2 stretch of its triangles,
    smoothed over ``SMOOTHING_RINGS`` rings (a compressed region, not one sliver)."""
    from hlle_uv.metrics import distortion

    s1, s2, _, area3d, area_uv = distortion.triangle_singular_values(vertices, faces, uv)
    scale = np.sqrt(area3d.sum() / max(float(np.abs(area_uv).sum()), 1e-300))
    low = np.maximum(s2 * scale, 1e-12)
    stretch = 0.5 * (1.0 / np.maximum(s1 * scale, 1e-12) ** 2 + 1.0 / low ** 2)
    n = len(vertices)
    weight = np.bincount(faces.ravel(), weights=np.repeat(area3d, 3), minlength=n)
    worst = np.bincount(faces.ravel(), weights=np.repeat(area3d * stretch, 3),
                        minlength=n) / np.maximum(weight, 1e-300)
    adjacency = topology.vertex_adjacency(faces, n).astype(np.float64)
    degree = np.maximum(np.asarray(adjacency.sum(axis=1)).ravel(), 1.0)
    for _ in range(SMOOTHING_RINGS):
        worst = 0.5 * worst + 0.5 * (adjacency @ worst) / degree
    return worst


def _slits(vertices, faces, uv, count, target):
    """Edges (k, 2) of up to ``count`` slits, or None when no interior vertex is left.

    The first slit starts at the most compressed interior vertex
    (:func:`_compression`); each further one at the most compressed vertex
    still above ``target`` squared that lies outside every earlier start's
    geodesic ball, of radius that start's distance to the boundary (the
    region a slit there relieves).  Each runs along a shortest path to the
    boundary or to an earlier slit, so the slits form trees that each
    touch the boundary once: the chart stays one connected disk with the
    same holes.
    """
    from scipy.sparse import csgraph

    worst = _compression(vertices, faces, uv)
    edges, counts, _ = topology.edge_counts(faces)
    reached = np.zeros(len(vertices), dtype=bool)
    reached[np.unique(edges[counts == 1])] = True
    graph = topology.edge_length_graph(vertices, faces, edges=(edges, counts, None))
    open_ = ~reached
    path = []
    for k in range(count):
        candidates = np.flatnonzero(open_ if k == 0 else open_ & (worst > target * target))
        if not len(candidates):
            break
        start = int(candidates[np.argmax(worst[candidates])])
        distance, parent, _ = csgraph.dijkstra(graph, indices=np.flatnonzero(reached),
                                               min_only=True, return_predecessors=True)
        v, slit = start, []
        while parent[v] >= 0:
            p = int(parent[v])
            slit.append((min(v, p), max(v, p)))
            v = p
        # (A slit reaching the boundary opens however short: its boundary
        # end splits in two.)
        path.extend(slit)
        reached[np.unique(np.array(slit, dtype=np.int64).ravel()) if slit else start] = True
        ball = csgraph.dijkstra(graph, indices=start, limit=float(distance[start]))
        open_ &= ~np.isfinite(ball) & ~reached
    return np.array(path, dtype=np.int64) if path else None


#: Texels between packed charts: bilinear filtering and a mip level or two
#: then do not mix one chart's texels into another's.
GAP_TEXELS = 4
#: Texels per cell of the packing grid, the gap's: one cell of gap keeps
#: charts apart.  Halving it costs four times the packing's time for about 1%
#: more of the square on the 50-part truck.
CELL_TEXELS = 4
#: Cells per side of the packing grid, at least and at most (its FFTs' cost).
MIN_CELLS, MAX_CELLS = 32, 512
#: The free border (texels per side) around several packed charts under
#: ``--margin auto``: half the gap, so that a repeated (tiled) texture keeps
#: charts ``GAP_TEXELS`` apart across its edges too, and clamped sampling
#: reads no other chart.  One chart keeps the one-chart border (2% of the
#: square, ``tolerances.DEFAULT_MARGIN``), as :func:`hlle_uv.unwrap` has it.
BORDER_TEXELS = GAP_TEXELS // 2


def atlas_margin(margin, charts, aspect=1.0, texels=1024):
    """The free border per side (a fraction of the square) of an atlas of ``charts`` charts.

    ``"auto"``: ``tolerances.DEFAULT_MARGIN`` for one chart, else
    ``BORDER_TEXELS`` texels of the texture's shorter side (``texels`` wide,
    ``texels / aspect`` tall); a number is the border as given.
    """
    from hlle_uv.options import AUTO_MARGIN, one_chart_margin, parse_margin

    if charts == 1 or parse_margin(margin) != AUTO_MARGIN:
        return one_chart_margin(margin)
    return BORDER_TEXELS / (float(texels) * min(1.0, 1.0 / float(aspect)))


def _packed(maps, sizes, margin, aspect, texels):
    """Every chart's UVs, packed into the square inside ``margin``: (k, 2) stacked.

    ``margin`` is a fraction of the square or ``"auto"`` (:func:`atlas_margin`).

    One chart is turned to its smallest bounding rectangle of the texture's
    shape and scaled into it.  Several are packed by their shapes on a grid
    of ``CELL_TEXELS``-texel cells (:func:`hlle_uv.packing.raster_pack`) for
    a square texture, at least ``GAP_TEXELS`` texels apart on it; else (or
    should that not fit) their boxes in rows.
    """
    from hlle_uv import packing

    margin = atlas_margin(margin, len(maps), aspect, texels)
    inner = 1.0 - 2.0 * float(margin)
    if len(maps) == 1:
        # A rotation: the chart keeps its orientation.
        uv = packing.turned(maps[0][1], packing.square_angle(maps[0][1], aspect))
        maps, sizes = [(maps[0][0], uv)], uv.max(axis=0)[None]
    elif aspect == 1.0:
        resolution = int(np.clip(texels * inner / CELL_TEXELS, MIN_CELLS, MAX_CELLS))
        # A cell spans texels * inner / resolution texels of the texture (not
        # quite CELL_TEXELS once clipped): enough cells for GAP_TEXELS.
        gap = max(1, int(np.ceil(GAP_TEXELS * resolution / (texels * inner) - 1e-9)))
        placed = packing.raster_pack([(uv, faces) for faces, uv in maps], resolution, gap)
        if placed is not None:
            return float(margin) + inner * np.vstack(placed)
    corners = _pack(sizes, GAP_TEXELS / float(texels), inner, aspect)
    uv = np.vstack([m[1] + corners[k] for k, m in enumerate(maps)])
    extent = float(max(uv[:, 0].max(), uv[:, 1].max() * aspect))
    return float(margin) + uv * (inner / extent) * np.array([1.0, aspect])


def _pack(sizes, gap_uv, inner, aspect):
    """:func:`_shelf_pack` with a gap of ``gap_uv`` texture units after the packing is
    scaled into ``inner`` (the gap in surface units depends on that scale)."""
    gap = 0.0
    for _ in range(3):
        corners = _shelf_pack(sizes, gap)
        extent = max(float(np.max(corners[:, 0] + sizes[:, 0])),
                     float(np.max(corners[:, 1] + sizes[:, 1])) * aspect)
        gap = gap_uv * extent / inner
    return _shelf_pack(sizes, gap)


def _shelf_pack(sizes, gap):
    """Lower-left corners (c, 2) of boxes ``sizes`` (c, 2) packed in rows, tallest first.

    The row width is the larger of the widest box and the square root of
    the boxes' total area (gaps included), so the packing is about square.
    """
    padded = sizes + gap
    width = max(float(padded[:, 0].max()), float(np.sqrt(np.sum(padded[:, 0] * padded[:, 1]))))
    order = np.argsort(-sizes[:, 1], kind="stable")
    corners = np.zeros_like(sizes)
    x = y = row = 0.0
    for k in order:
        if x > 0 and x + padded[k, 0] > width:
            x, y, row = 0.0, y + row, 0.0
        corners[k] = (x, y)
        x += padded[k, 0]
        row = max(row, padded[k, 1])
    return corners


def unwrap_atlas(vertices, faces, *, margin="auto", name="mesh", repairs=(), aspect=1.0, store=None,
                 stretch_target=STRETCH_TARGET, required=False, announce=True, texels=1024,
                 **options):
    """Cut, flatten chart by chart, and pack: one atlas in the unit square.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    margin : float or "auto"
        Free border of the square per side, a fraction in ``[0, 0.5)``;
        ``"auto"`` (default): 0.02 around one chart (as :func:`hlle_uv.unwrap`
        has it), ``BORDER_TEXELS`` texels (half the gap) around several.
        Charts are ``GAP_TEXELS`` apart either way.
    name, repairs, aspect, store
        As :func:`hlle_uv.pipeline.unwrap` takes them; ``store`` receives the
        cut mesh's vertices.
    stretch_target : float or None
        A chart whose ``stretch_l2`` stays above it is slit further
        (:func:`_flattened`); None: topological cuts only.
    required : bool
        ``stretch_target`` is the user's bound (``--max-stretch``), not the
        default goal: each round of slits doubles the last.
    announce : bool
        Log the one warning line that says why and how the mesh was cut.
    texels : int
        Width of the texture in texels: charts are packed ``GAP_TEXELS``
        texels apart.
    **options
        ``samples``, ``refine``, ``seed``, ``progress``: passed to each
        chart's :func:`hlle_uv.pipeline.unwrap`.

    Returns
    -------
    hlle_uv.pipeline.UnwrapResult
        ``mesh`` is the cut mesh (seam vertices split), ``uv`` one UV per
        its vertex; the metrics add ``charts``, ``seams`` and ``cuts``.
    """
    from hlle_uv import pipeline
    from hlle_uv.metrics import distortion, uvmesh

    start = time.perf_counter()
    atlas_margin(margin, 1)  # a bad value is refused before any work
    given = checks.clean(Mesh(np.asarray(vertices, dtype=np.float64),
                              np.asarray(faces, dtype=np.int64), name=name,
                              repairs=tuple(repairs)))
    reasons = topology_cuts(given.vertices, given.faces)
    given = _oriented(_manifold(given))
    charts = _component_charts(given.vertices, given.faces)
    maps, sizes = [], []
    for k, chart in enumerate(charts):
        chart, chart_faces, uv = _flattened(given.vertices, chart, f"{name} chart {k + 1}",
                                            stretch_target, options, required)
        charts[k] = chart
        maps.append((chart_faces, uv))
        sizes.append(uv.max(axis=0))
    offsets = np.cumsum([0] + [len(c.vertices) for c in charts])
    cut_faces = np.vstack([m[0] + offsets[k] for k, m in enumerate(maps)])
    source = np.concatenate([c.vertices for c in charts])
    uv = _packed(maps, np.array(sizes), margin, aspect, texels)
    mesh = Mesh(given.vertices[source], cut_faces, name=name, repairs=given.repairs)
    # The file's rounding must not fold the packed map either.
    uv, stored, _ = rounding.store_valid(mesh, mesh.vertices, uv, store)
    points, coords = (mesh.vertices, uv) if stored is None else (stored.vertices, stored.uv)
    loops = topology.boundary_loops(cut_faces)
    measured = distortion.distortion_metrics(points, cut_faces, coords, boundary_loops=loops,
                                             aspect=aspect)
    seams, n_charts, _ = uvmesh.seams_and_charts(
        *uvmesh.weld(points, cut_faces)[1:], distortion.corner_uv(cut_faces, coords))
    measured.update(
        name=name, n_vertices=len(given.vertices), n_faces=len(given.faces), charts=n_charts,
        seams=seams, cuts=[c.reason for c in charts if c.reason], boundary_loops=len(loops),
        repairs=list(given.repairs), n_samples=0,
        seconds={"total": round(time.perf_counter() - start, 4)})
    if announce:
        log.warning("%s: %s: cut into %d chart%s with %d seam edges (--seams never refuses it)",
                    name, reasons, n_charts, "" if n_charts == 1 else "s", seams)
    return pipeline.UnwrapResult(mesh=mesh, uv=uv, metrics=measured, samples=np.zeros(0, int),
                                 eigenvalues=np.full(3, np.nan), stored=stored)
