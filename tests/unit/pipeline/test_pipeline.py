"""End-to-end properties of hlle_uv.unwrap on surfaces with a known answer."""

import numpy as np
import pytest

import hlle_uv
from hlle_uv import formats as io
from hlle_uv import synthetic
from hlle_uv.errors import InputError, UsageError
from hlle_uv.geometry import measures, topology
from hlle_uv.hlle import normalize

GROUND_TRUTH = [
    synthetic.swiss_roll_with_hole,
    synthetic.bent_strip_with_holes,
    synthetic.cone_patch_with_holes,
]


def _rms_to_truth(uv, truth, vertices):
    """RMS distance after the best similarity (no mirror), over the bbox diagonal."""
    aligned = normalize.similarity_align(uv, truth)
    diag = np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0))
    return np.sqrt(np.mean(np.sum((aligned - truth) ** 2, axis=1))) / diag


@pytest.fixture(scope="module", params=GROUND_TRUTH, ids=lambda g: g.__name__)
def developable(request):
    return request.param()


@pytest.mark.parametrize("refine", ["none", "isometric"])
@pytest.mark.parametrize("samples", ["all", 1500])
def test_developable_ground_truth_recovered(developable, samples, refine):
    # refine="none" checks HLLE and the metric-correct normalization alone.
    vertices, faces, truth = developable
    result = hlle_uv.unwrap(vertices, faces, samples=samples, refine=refine)
    m = result.metrics
    # Mirror-free similarity: the texture is not mirrored either.
    assert _rms_to_truth(result.uv, truth, vertices) <= 1e-3
    assert m["flipped"] == 0
    assert m["degenerate"] == 0
    assert m["seams"] == 0 and m["charts"] == 1
    assert result.uv.shape == (len(vertices), 2)
    expected = len(vertices) if samples == "all" else samples
    assert abs(m["n_samples"] - expected) <= 0.05 * expected
    assert m["stretch_l2"] == pytest.approx(1.0, abs=1e-3)


def test_iterative_extension_matches_the_factorized_one(developable, monkeypatch):
    """Above DIRECT_EXTENSION_LIMIT the extension is solved by CG: same minimizer."""
    from hlle_uv import tolerances
    from hlle_uv.hlle import sampling

    vertices, faces, truth = developable
    sample = sampling.geodesic_sample(vertices, faces, n_samples=400)
    mesh = hlle_uv.surface.Mesh(vertices, faces)
    from hlle_uv.hlle import flatten

    direct = flatten.extension(mesh, sample)
    monkeypatch.setattr(tolerances, "DIRECT_EXTENSION_LIMIT", 0)
    iterative = flatten.extension(mesh, sample)
    known = truth[sample.vertices]
    a, b = direct(known), iterative(known)
    scale = np.abs(truth).max()
    # The default residual tolerance stops short of the minimizer by a
    # small fraction of an edge; a tight one reaches it.
    edge = np.median(np.linalg.norm(vertices[faces[:, 1]] - vertices[faces[:, 0]], axis=1))
    assert np.abs(a - b).max() <= 0.05 * edge
    monkeypatch.setattr(tolerances, "EXTENSION_CG_TOL", 1e-11)
    assert np.abs(a - iterative(known)).max() <= 1e-6 * scale
    # Both carry the exact flattening of the sample to the whole surface.
    assert _rms_to_truth(b, truth, vertices) <= 1e-3


def test_extension_is_solved_loosely_only_as_a_start(monkeypatch):
    """A refined map takes its extension as a start (EXTENSION_START_CG_TOL);
    the raw map ('none') is the extension itself, solved to EXTENSION_CG_TOL."""
    from hlle_uv import tolerances
    from hlle_uv.hlle import extension as interpolate

    vertices, faces, _ = synthetic.swiss_roll_with_hole()
    monkeypatch.setattr(tolerances, "DIRECT_EXTENSION_LIMIT", 0)
    used = []
    real = interpolate.hessian_extender

    def recording(h, fixed, *, guess=None, rtol=None):
        used.append(rtol)
        return real(h, fixed, guess=guess, rtol=rtol)

    monkeypatch.setattr(interpolate, "hessian_extender", recording)
    for refine, expected in (("none", tolerances.EXTENSION_CG_TOL),
                             ("isometric", tolerances.EXTENSION_START_CG_TOL)):
        used.clear()
        result = hlle_uv.unwrap(vertices, faces, samples=400, refine=refine)
        assert used == [expected]
        assert result.metrics["flipped"] == 0
        assert result.metrics["stretch_l2"] == pytest.approx(1.0, abs=1e-3)


def test_multi_hole_surface_stays_one_chart():
    vertices, faces, _ = synthetic.bent_strip_with_holes()
    result = hlle_uv.unwrap(vertices, faces)
    assert result.metrics["boundary_loops"] == 8
    assert result.metrics["boundary_intersections"] == 0


def test_aspect_ratio_of_three_to_one_strip_is_kept():
    vertices, faces, truth = synthetic.strip(aspect=3.0)
    uv = hlle_uv.unwrap(vertices, faces).uv
    design = np.c_[truth, np.ones(len(truth))]
    fit, *_ = np.linalg.lstsq(design, uv, rcond=None)
    s = np.linalg.svd(fit[:2], compute_uv=False)
    assert s[0] / s[1] == pytest.approx(1.0, abs=0.01)
    # The layout is landscape and fills the square's width.
    extent = uv.max(axis=0) - uv.min(axis=0)
    assert extent[0] == pytest.approx(1 - 2 * 0.02, rel=1e-9)
    assert extent[0] / extent[1] == pytest.approx(3.0, rel=0.02)


def test_uv_in_unit_square_with_margin():
    vertices, faces, _ = synthetic.cone_patch_with_holes()
    uv = hlle_uv.unwrap(vertices, faces, margin=0.1).uv
    assert uv.min() >= 0.1 - 1e-12 and uv.max() <= 0.9 + 1e-12


def test_counter_clockwise_for_either_face_orientation():
    vertices, faces, truth = synthetic.cone_patch_with_holes()
    flipped_faces = faces[:, ::-1]
    result = hlle_uv.unwrap(vertices, flipped_faces)
    # Seen from the other side, the flattening is the mirror image.
    mirrored = truth * [-1.0, 1.0]
    assert _rms_to_truth(result.uv, mirrored, vertices) <= 1e-3
    assert result.metrics["flipped"] == 0


def test_invariant_under_rigid_motion_scale_and_vertex_order():
    vertices, faces, _ = synthetic.swiss_roll_with_hole()
    base = hlle_uv.unwrap(vertices, faces).metrics
    rng = np.random.default_rng(5)
    rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(rot) < 0:
        rot[:, 0] *= -1
    moved = (vertices @ rot.T + [10.0, -3.0, 7.0]) * 1e-3
    perm = rng.permutation(len(vertices))
    inverse = np.argsort(perm)
    shuffled_faces = inverse[faces][rng.permutation(len(faces))]
    other = hlle_uv.unwrap(moved[perm], shuffled_faces).metrics
    for key in ("stretch_l2", "conformal", "area"):
        assert other[key] == pytest.approx(base[key], rel=1e-4, abs=1e-6)
    assert other["flipped"] == base["flipped"] == 0


def test_deterministic():
    vertices, faces, _ = synthetic.bent_strip_with_holes(n=2000)
    a = hlle_uv.unwrap(vertices, faces, samples=800).uv
    b = hlle_uv.unwrap(vertices, faces, samples=800).uv
    assert np.array_equal(a, b)


def test_refuses_closed_surface():
    # A tetrahedron: closed.
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    with pytest.raises(InputError, match="no boundary"):
        hlle_uv.unwrap(v, f)


@pytest.mark.parametrize("kwargs", [{"samples": 3}, {"samples": "many"}, {"margin": 0.5}])
def test_bad_options(kwargs):
    vertices, faces, _ = synthetic.strip(n=500)
    with pytest.raises(UsageError):
        hlle_uv.unwrap(vertices, faces, **kwargs)


def test_stage_timings_reported():
    vertices, faces, _ = synthetic.strip(n=3000)
    m = hlle_uv.unwrap(vertices, faces, samples=1000).metrics
    assert {"check", "sample", "hlle", "extend", "normalize", "metrics", "total"} <= set(m["seconds"])


def test_sample_cells_follow_the_surface():
    """Geodesic cells never join the layers of the roll."""
    from hlle_uv.hlle import sampling

    vertices, faces, truth = synthetic.swiss_roll_with_hole()
    sample = sampling.geodesic_sample(vertices, faces, n_samples=500)
    rows, cols = sample.adjacency.nonzero()
    flat = np.linalg.norm(truth[sample.vertices[rows]] - truth[sample.vertices[cols]], axis=1)
    space = np.linalg.norm(vertices[sample.vertices[rows]] - vertices[sample.vertices[cols]], axis=1)
    # Neighbours are as close in the flat domain as in space: no shortcuts.
    assert np.all(flat <= space * 1.05 + 1e-12)
    assert topology.connected_components(faces, len(vertices))[0] == 1


def test_later_sampling_rounds_search_only_from_the_new_samples(monkeypatch):
    """Covering rounds update the cells from the added samples alone; the
    distances are those of a search from every sample."""
    from scipy.sparse import csgraph

    from hlle_uv.hlle import sampling

    vertices, faces, _ = synthetic.swiss_roll_with_hole()
    searches = []
    dijkstra = csgraph.dijkstra

    def counted(graph, **kwargs):
        searches.append(len(kwargs["indices"]))
        return dijkstra(graph, **kwargs)

    monkeypatch.setattr(csgraph, "dijkstra", counted)
    sample = sampling.geodesic_sample(vertices, faces, n_samples=1000)
    monkeypatch.undo()
    assert len(searches) >= 2 and max(searches[1:]) < searches[0]  # rounds ran, from few
    dist, _, source = csgraph.dijkstra(topology.edge_length_graph(vertices, faces), directed=False,
                                       indices=sample.vertices, min_only=True,
                                       return_predecessors=True)
    assert np.array_equal(sample.distance, dist)
    # Cells agree but where two samples are exactly as far.
    assert np.mean(sample.vertices[sample.cell] == source) > 0.99


def test_coarse_triangulation_is_the_surface_with_its_holes():
    from hlle_uv.hlle import sampling

    vertices, faces, _ = synthetic.bent_strip_with_holes(n=3000)
    sample = sampling.geodesic_sample(vertices, faces, n_samples=600)
    coarse = sampling.dual_triangles(faces, sample)
    loops = topology.boundary_loops(faces)
    assert sampling.is_clean_surface(coarse, sample.n_samples, len(loops))
    # Same topology: 7 holes plus the outer loop, Euler characteristic 2 - 8.
    edges, _, _ = topology.edge_counts(coarse)
    assert sample.n_samples - len(edges) + len(coarse) == 1 - 7
    # Oriented like the mesh: the coarse normals agree with the fine ones.
    fine = measures.vertex_normals(vertices, faces)[sample.vertices]
    p = vertices[sample.vertices][coarse]
    normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert np.all(np.einsum("ij,ij->i", normal, fine[coarse[:, 0]]) > 0)
    # A mesh with one coarse face missing is not clean (a hole appears).
    assert not sampling.is_clean_surface(coarse[1:], sample.n_samples, len(loops))


def test_coarse_warm_start_is_reported():
    vertices, faces, _ = synthetic.bent_strip_with_holes(n=3000)
    result = hlle_uv.unwrap(vertices, faces, samples=600)
    coarse = result.metrics["refine"]["coarse"]
    assert coarse["vertices"] == result.metrics["n_samples"]
    assert isinstance(coarse["used"], bool) and (coarse["used"] or coarse["reason"])
    assert hlle_uv.unwrap(vertices, faces, samples=600, refine="none").metrics["refine"]["coarse"] is None


def test_sealed_holes_leave_only_the_outer_loop():
    vertices, faces, _ = synthetic.bent_strip_with_holes(n=3000)
    loops = topology.boundary_loops(faces)
    sealed_vertices, sealed_faces, sealed = topology.seal_holes(vertices, faces, loops)
    assert len(sealed) == len(loops) - 1 == 7
    assert len(sealed_vertices) == len(vertices) + 7
    assert np.array_equal(sealed_faces[:len(faces)], faces)
    remaining = topology.boundary_loops(sealed_faces)
    assert len(remaining) == 1
    # The longest loop (the strip's outline) is the one left open.
    outline = max(loops, key=lambda lp: np.linalg.norm(
        vertices[lp] - vertices[np.roll(lp, -1)], axis=1).sum())
    assert sorted(remaining[0].tolist()) == sorted(outline.tolist())
    # Oriented like the faces, one piece, a disk: χ = 1.
    assert topology.orientation_consistent(sealed_faces)
    edges, _, _ = topology.edge_counts(sealed_faces)
    assert len(sealed_vertices) - len(edges) + len(sealed_faces) == 1


def test_full_resolution_folded_scan_gets_a_warm_start(shared_meshes):
    mesh = io.load_mesh(shared_meshes / "open" / "lion_relief.off")
    result = hlle_uv.unwrap(mesh.vertices, mesh.faces, samples="all")
    m = result.metrics
    assert m["n_samples"] == m["n_vertices"]
    coarse = m["refine"]["coarse"]
    assert coarse["vertices"] < m["n_vertices"] and coarse["used"]
    assert m["flipped"] == 0 and m["boundary_intersections"] == 0


def test_voxel_spacing_is_the_counted_one():
    """The sampler keeps the spacing it counted (it once returned the midpoint
    of the narrowed bisection bounds: half of it when the first guess hit)."""
    from hlle_uv.hlle import sampling

    vertices, faces, _ = synthetic.bent_strip_with_holes(n=6000)
    area = measures.face_areas(vertices, faces).sum()
    pts = vertices - vertices.min(axis=0)
    for wanted in (300, 1000, 2500):
        spacing, count = sampling._voxel_spacing(pts, np.sqrt(area / wanted), wanted)
        assert count == len(sampling._voxel_representatives(pts, np.arange(len(pts)), spacing))
        # Voxel counts move in steps (26 at 300 here), so 1% is not always reachable.
        assert abs(count - wanted) <= 0.1 * wanted
    # A first guess that hits is kept as it is.
    exact = float(np.sqrt(area / 1000))
    count = len(sampling._voxel_representatives(pts, np.arange(len(pts)), exact))
    assert sampling._voxel_spacing(pts, exact, count) == (exact, count)


def test_stage_seconds_follow_the_declared_stage_order():
    from hlle_uv import pipeline

    vertices, faces, _ = synthetic.bent_strip_with_holes(n=1500)
    for samples in ("all", 400):
        seconds = hlle_uv.unwrap(vertices, faces, samples=samples).metrics["seconds"]
        names = [k for k in seconds if k != "total"]
        assert set(names) <= set(pipeline.STAGES)
        assert names == sorted(names, key=pipeline.STAGES.index)
        assert {"check", "hlle", "prepare", "refine", "place", "metrics"} <= set(names)


def test_isometric_linear_fit_undoes_a_linear_map_and_is_the_least_squares_fit():
    """On a flat mesh's exact layout seen through a linear map,
    the fit gives the map back (up to a rotation); on a noisy layout it is
    the least-squares metric of the edges' relative squared lengths."""
    _, faces, truth = synthetic.swiss_roll_with_hole(n=1500)
    # Its flattening placed in a tilted plane: a mesh exactly isometric to it.
    rotation, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))
    vertices = np.column_stack([truth, np.zeros(len(truth))]) @ rotation
    edges = np.unique(np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]),
                              axis=1), axis=0)
    warp = np.array([[0.3, 0.1], [-0.05, 2.0]])
    coords = truth @ np.linalg.inv(warp)
    a = normalize.isometric_linear_fit(coords, vertices, edges)
    flat = coords @ a
    for k in range(3):
        i, j = faces[:, k], faces[:, (k + 1) % 3]
        np.testing.assert_allclose(np.linalg.norm(flat[i] - flat[j], axis=1),
                                   np.linalg.norm(truth[i] - truth[j], axis=1), rtol=1e-8)
    noisy = coords + 0.01 * np.random.default_rng(0).normal(size=coords.shape) * coords.std()
    d = noisy[edges[:, 0]] - noisy[edges[:, 1]]
    length2 = np.sum((vertices[edges[:, 0]] - vertices[edges[:, 1]]) ** 2, axis=1)
    design = np.stack([d[:, 0] ** 2, 2 * d[:, 0] * d[:, 1], d[:, 1] ** 2], axis=1) / length2[:, None]
    m = np.linalg.lstsq(design, np.ones(len(design)), rcond=None)[0]
    a = normalize.isometric_linear_fit(noisy, vertices, edges)
    np.testing.assert_allclose(a @ a.T, [[m[0], m[1]], [m[1], m[2]]], rtol=1e-9)


def test_unwrap_takes_the_auto_margin_and_refuses_a_bad_one():
    """``margin="auto"`` is the one-chart default to the bit; a margin that is
    neither "auto" nor in [0, 0.5) is a UsageError, as on the command line."""
    import pytest

    import hlle_uv
    from hlle_uv import synthetic
    from hlle_uv.errors import UsageError

    vertices, faces, _ = synthetic.wave_sheet_with_holes(n=300, holes=1)
    assert np.array_equal(hlle_uv.unwrap(vertices, faces, margin="auto").uv,
                          hlle_uv.unwrap(vertices, faces).uv)
    for margin in (0.5, -0.1, float("nan"), "wide", None):
        with pytest.raises(UsageError, match="margin must be"):
            hlle_uv.unwrap(vertices, faces, margin=margin)
