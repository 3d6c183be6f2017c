"""The atlas: charts cut to genus 0, each flat and flip-free, packed without overlap."""

import numpy as np
import trimesh

from hlle_uv import atlas
from hlle_uv.geometry import topology
from hlle_uv.hlle.normalize import signed_areas


def _torus(nu=24, nv=12):
    u, v = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a, b = 2 * np.pi * u.ravel() / nu, 2 * np.pi * v.ravel() / nv
    vertices = np.column_stack([(2 + 0.7 * np.cos(b)) * np.cos(a),
                                (2 + 0.7 * np.cos(b)) * np.sin(a), 0.7 * np.sin(b)])
    faces = []
    for i in range(nu):
        for j in range(nv):
            p, q = i * nv + j, ((i + 1) % nu) * nv + j
            r, s = ((i + 1) % nu) * nv + (j + 1) % nv, i * nv + (j + 1) % nv
            faces += [[p, q, r], [p, r, s]]
    return vertices, np.array(faces)


def _sphere(shift=(0.0, 0.0, 0.0), radius=1.0):
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=radius)
    return np.asarray(mesh.vertices) + shift, np.asarray(mesh.faces)


def test_topology_decides():
    vertices, faces = _torus()
    assert atlas.topology_cuts(vertices, faces) == "genus 1"
    assert atlas.topology_cuts(*_sphere()) == "closed"
    a, b = _sphere(), _sphere(shift=(3, 0, 0))
    two = np.vstack([a[0], b[0]]), np.vstack([a[1], b[1] + len(a[0])])
    assert atlas.topology_cuts(*two) == "2 components"
    open_faces = faces[2:]  # a torus with a hole is still genus 1
    assert atlas.topology_cuts(vertices, open_faces) == "genus 1"


def _check(result, n_input_vertices):
    uv, faces = result.uv, result.mesh.faces
    assert np.all(signed_areas(uv, faces) > 0)
    assert uv.min() >= 0.0 and uv.max() <= 1.0
    # Positions are the input's; seam vertices only repeat them.
    assert len(result.mesh.vertices) >= n_input_vertices
    assert result.metrics["boundary_intersections"] == 0
    assert result.metrics["overlap"] == 0


def test_a_torus_is_cut_once_and_mapped_flip_free():
    vertices, faces = _torus()
    result = atlas.unwrap_atlas(vertices, faces, margin=0.02)
    _check(result, len(vertices))
    assert result.metrics["charts"] == 1 and result.metrics["seams"] > 0
    # The cut mesh is one disk: genus 0, one boundary loop.
    cut = result.mesh.faces
    edges, _, _ = topology.edge_counts(cut)
    assert len(result.mesh.vertices) - len(edges) + len(cut) == 1
    assert len(topology.boundary_loops(cut)) == 1


def test_two_spheres_pack_into_one_square_at_one_texel_density():
    a, b = _sphere(), _sphere(shift=(5, 0, 0), radius=2.0)
    vertices = np.vstack([a[0], b[0]])
    faces = np.vstack([a[1], b[1] + len(a[0])])
    result = atlas.unwrap_atlas(vertices, faces, margin=0.02)
    _check(result, len(vertices))
    assert result.metrics["charts"] == 2
    # Same texel density: UV area over 3D area is the same for both charts.
    uv, f, v = result.uv, result.mesh.faces, result.mesh.vertices
    uv_area = 0.5 * signed_areas(uv, f)
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    first = np.arange(len(f)) < len(a[1])
    ratio = uv_area[first].sum() / area[first].sum(), uv_area[~first].sum() / area[~first].sum()
    assert abs(ratio[0] / ratio[1] - 1) < 0.2


def test_the_smallest_closed_surface_is_opened_by_a_two_edge_slit():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    result = atlas.unwrap_atlas(vertices, faces, margin=0.02)
    _check(result, len(vertices))
    assert result.metrics["seams"] >= 2  # the opening slit, and any for stretch


def test_random_closed_and_multi_part_meshes_give_valid_atlases():
    rng = np.random.default_rng(7)
    for trial in range(4):
        parts = []
        for k in range(int(rng.integers(1, 4))):
            sphere = trimesh.creation.icosphere(subdivisions=int(rng.integers(1, 3)))
            v = np.asarray(sphere.vertices) * rng.uniform(0.5, 2.0, size=3)  # an ellipsoid
            v = v + rng.normal(scale=0.03, size=v.shape) + [4.0 * k, 0, 0]
            parts.append((v, np.asarray(sphere.faces)))
        offsets = np.cumsum([0] + [len(v) for v, _ in parts])
        vertices = np.vstack([v for v, _ in parts])
        faces = np.vstack([f + offsets[i] for i, (_, f) in enumerate(parts)])
        result = atlas.unwrap_atlas(vertices, faces, margin=0.02)
        _check(result, len(vertices))
        assert result.metrics["charts"] == len(parts), trial


def test_the_triple_torus_sample_is_cut_at_its_handles():
    from pathlib import Path

    from hlle_uv.formats import load_mesh

    mesh = load_mesh(Path(__file__).parents[2] / "sample_meshes" / "closed" / "triple_torus.obj")
    result = atlas.unwrap_atlas(mesh.vertices, mesh.faces, margin=0.02)
    _check(result, len(mesh.vertices))
    assert result.metrics["cuts"] == ["genus 3"]
    assert result.metrics["stretch_l2"] <= atlas.STRETCH_TARGET


def test_a_closed_surface_wound_inconsistently_is_reoriented_then_cut():
    vertices, faces = _sphere()
    faces = faces.copy()
    faces[::7] = faces[::7][:, ::-1]
    result = atlas.unwrap_atlas(vertices, faces, margin=0.02)
    _check(result, len(vertices))
    assert result.metrics["charts"] == 1
    assert any("re-oriented" in note for note in result.mesh.repairs)


def test_a_moebius_strip_is_refused():
    import pytest

    from hlle_uv.errors import InputError

    n = 24
    t = np.arange(n) * 2 * np.pi / n
    rim = []
    for w in (-0.3, 0.3):
        rim.append(np.column_stack([(1 + w * np.cos(t / 2)) * np.cos(t),
                                    (1 + w * np.cos(t / 2)) * np.sin(t), w * np.sin(t / 2)]))
    vertices = np.vstack(rim)
    faces = []
    for i in range(n - 1):
        faces += [[i, i + 1, n + i + 1], [i, n + i + 1, n + i]]
    # The last band joins each side to the other: a half twist.
    faces += [[n - 1, n, 0], [n - 1, 0, 2 * n - 1]]
    with pytest.raises(InputError, match="not orientable"):
        atlas.unwrap_atlas(vertices, np.array(faces), margin=0.02)


def test_several_slits_keep_the_chart_one_disk_with_its_holes():
    """Slits from several compressed regions, some ending on earlier ones,
    cut trees into the chart: it stays connected, of genus 0, with as many
    boundary loops as before, and every slit edge becomes boundary."""
    from hlle_uv import synthetic
    from hlle_uv.geometry import cuts
    from hlle_uv.refine import tutte

    vertices, faces, _ = synthetic.wave_sheet_with_holes(n=900, holes=2, amplitude=1.5)
    loops = topology.boundary_loops(faces)
    uv = tutte.tutte_embedding(vertices, faces, loops)
    slit = atlas._slits(vertices, faces, uv, 8, 1.0)
    assert slit is not None and len(slit) >= 4
    cut_faces, source = cuts.cut_open(faces, len(vertices), slit)
    edges, counts, _ = topology.edge_counts(cut_faces)
    n = len(source)
    euler = n - len(edges) + len(cut_faces)
    assert euler == 2 - len(loops)                       # genus 0, same number of holes
    assert len(topology.boundary_loops(cut_faces)) == len(loops)
    assert topology.connected_components(cut_faces, n)[0] == 1
    rim = {tuple(e) for e in np.sort(source[edges[counts == 1]], axis=1)}
    assert all(tuple(e) in rim for e in np.sort(slit, axis=1))


def _charts(rng, count):
    """Star-shaped charts (CCW fans, box at the origin) as the packing takes them: (faces, uv)."""
    charts = []
    for _ in range(count):
        n = int(rng.integers(4, 10))
        angles = 2 * np.pi * (np.arange(n) + rng.uniform(0.0, 0.5, n)) / n
        radii = rng.uniform(0.1, 1.5) * rng.uniform(0.3, 1.0, n)
        uv = np.vstack([[0.0, 0.0], np.column_stack([radii * np.cos(angles),
                                                     radii * np.sin(angles)])])
        charts.append((np.array([[0, 1 + k, 1 + (k + 1) % n] for k in range(n)]),
                       uv - uv.min(axis=0)))
    return charts


def test_packed_charts_are_the_gap_apart_on_the_texture_inside_the_margin():
    from scipy.ndimage import maximum_filter

    from hlle_uv.pictures.raster import coverage_counts

    rng = np.random.default_rng(11)
    maps = _charts(rng, 20)
    sizes = np.array([uv.max(axis=0) for _, uv in maps])
    offsets = np.cumsum([0] + [len(uv) for _, uv in maps])
    # 1024 texels: 4-texel cells, one apart; 64: the grid's least 32 cells, three apart.
    for texels in (1024, 64):
        uv = atlas._packed(maps, sizes, 0.02, 1.0, texels)
        assert uv.min() >= 0.02 and uv.max() <= 0.98
        fine = 2048
        grow = atlas.GAP_TEXELS * fine // texels - 1  # fine texels just under the gap
        taken = np.zeros((fine, fine), dtype=bool)
        for k, (faces, _) in enumerate(maps):
            chart = uv[offsets[k]:offsets[k + 1]]
            assert np.all(signed_areas(chart, faces) > 0)
            cover = coverage_counts(chart[faces], fine) > 0
            assert not np.any(cover & taken), (texels, k)
            taken |= maximum_filter(cover, size=2 * grow + 1)


def test_one_chart_is_turned_to_its_smallest_square():
    # A 3 x 1 strip fits a square of side 3 along a side, 4 / sqrt(2) diagonally.
    strip = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 1.0], [0.0, 1.0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    uv = atlas._packed([(faces, strip)], strip.max(axis=0)[None], 0.02, 1.0, 1024)
    assert np.all(signed_areas(uv, faces) > 0)
    assert uv.min() >= 0.02 - 1e-12 and uv.max() <= 0.98 + 1e-12
    share = np.sum(signed_areas(uv, faces)) / 0.96 ** 2
    assert abs(share - 3.0 / 8.0) < 1e-3


def test_auto_margin_is_the_one_chart_border_for_one_chart_and_half_the_gap_for_several():
    from hlle_uv import tolerances

    assert atlas.atlas_margin("auto", 1) == tolerances.DEFAULT_MARGIN
    assert atlas.atlas_margin("auto", 5, texels=1024) == atlas.GAP_TEXELS / 2 / 1024
    # On a texture twice as wide as tall, the shorter side has the texels.
    assert atlas.atlas_margin("auto", 5, aspect=2.0, texels=1024) == atlas.GAP_TEXELS / 2 / 512
    assert atlas.atlas_margin(0.1, 5) == atlas.atlas_margin("0.1", 1) == 0.1


def test_a_bad_margin_is_refused_before_any_work():
    import pytest

    from hlle_uv.errors import UsageError

    vertices, faces = _torus()
    for margin in (0.5, -0.1, float("nan"), "wide", None):
        with pytest.raises(UsageError, match="margin must be"):
            atlas.unwrap_atlas(vertices, faces, margin=margin)


def test_auto_border_keeps_charts_the_gap_apart_on_a_tiled_texture():
    """Under --margin auto the packing reaches to within a cell of the 2-texel border, never
    into it, and a 2 x 2 tiling of the texture keeps every chart copy GAP_TEXELS apart."""
    from scipy.ndimage import maximum_filter

    from hlle_uv.pictures.raster import coverage_counts

    rng = np.random.default_rng(12)
    maps = _charts(rng, 20)
    sizes = np.array([uv.max(axis=0) for _, uv in maps])
    offsets = np.cumsum([0] + [len(uv) for _, uv in maps])
    texels = 256
    uv = atlas._packed(maps, sizes, "auto", 1.0, texels)
    border = atlas.BORDER_TEXELS / texels
    assert uv.min() >= border and uv.max() <= 1.0 - border
    # The border is what auto leaves, not more: the packing touches a cell from it.
    cell = atlas.CELL_TEXELS / texels
    assert uv.min(axis=0).min() < border + cell and uv.max(axis=0).max() > 1 - border - cell
    fine = 8 * texels
    grow = atlas.GAP_TEXELS * fine // texels - 1
    taken = np.zeros((2 * fine, 2 * fine), dtype=bool)
    for k, (faces, _) in enumerate(maps):
        chart = uv[offsets[k]:offsets[k + 1]]
        for du in (0.0, 1.0):
            for dv in (0.0, 1.0):
                cover = coverage_counts((chart + [du, dv])[faces] / 2.0, 2 * fine) > 0
                assert not np.any(cover & taken), (k, du, dv)
                taken |= maximum_filter(cover, size=2 * grow + 1)


def test_a_required_target_keeps_doubling_slits_past_a_round_that_did_not_pay(monkeypatch):
    """Under --max-stretch a round of slits that leaves the stretch higher is
    dropped, yet the next round still tries twice as many regions; toward a
    soft target such a round ends the slitting."""
    from hlle_uv import synthetic

    vertices, faces, _ = synthetic.wave_sheet_with_holes(n=300, holes=0)
    chart = atlas.Chart(faces=np.arange(len(faces)), vertices=np.arange(len(vertices)),
                        chart_faces=faces, reason="", seam_edges=0)
    # Stretch by the number of slits cut so far: one slit makes it worse,
    # two (the next round) better.
    stretch_after = {0: 1.5, 1: 1.6, 2: 1.3}
    asked = []

    def chart_map(v, f, name, options):
        cut = (len(v) - len(vertices))
        return f, v[:, :2].copy(), stretch_after.get(cut, 1.3)

    def slits(v, f, uv, count, target):
        asked.append(count)
        return list(range(count))

    def cut_open(f, n, slit):
        # Each slit adds one vertex (a copy of vertex 0), enough for chart_map to count.
        return f, np.concatenate([np.arange(n), np.zeros(len(slit), dtype=np.int64)])

    monkeypatch.setattr(atlas, "_chart_map", chart_map)
    monkeypatch.setattr(atlas, "_slits", slits)
    monkeypatch.setattr(atlas.cuts, "cut_open", cut_open)
    kept, _, _ = atlas._flattened(vertices, chart, "sheet", 1.2, {}, required=True)
    assert asked[:2] == [1, 2]
    assert kept.seam_edges == 2
    asked.clear()
    kept, _, _ = atlas._flattened(vertices, chart, "sheet", 1.2, {}, required=False)
    assert asked == [1] and kept.seam_edges == 0
