"""Tests of hlle_uv.synthetic: exact flattenings, topology, orientation."""

from __future__ import annotations

import numpy as np
import pytest

from hlle_uv import synthetic
from hlle_uv.geometry import measures, topology
from hlle_uv.metrics.distortion import distortion_metrics

# name -> (generator, number of holes)
DEVELOPABLE = {
    "swiss_roll": (synthetic.swiss_roll_with_hole, 1),
    "bent_strip": (synthetic.bent_strip_with_holes, 7),
    "cone": (synthetic.cone_patch_with_holes, 3),
    "strip": (synthetic.strip, 0),
    "cylinder_patch": (synthetic.cylinder_patch_with_holes, 3),
}

CYLINDER_PATCH_RADIUS = synthetic._PATCH_LENGTH / synthetic._PATCH_TURN


@pytest.fixture(scope="module", params=sorted(DEVELOPABLE))
def surface(request):
    gen, holes = DEVELOPABLE[request.param]
    v, f, uv = gen(n=3000, seed=11)
    return request.param, holes, v, f, uv


def check_topology(v, f, holes):
    assert v.dtype == np.float64 and v.shape[1] == 3
    assert f.dtype == np.int64 and f.shape[1] == 3
    n_comp, _ = topology.connected_components(f, len(v))
    assert n_comp == 1
    assert np.array_equal(np.unique(f), np.arange(len(v)))  # none unreferenced
    _, counts, _ = topology.edge_counts(f)
    assert counts.max() <= 2
    assert topology.boundary_is_manifold(f)
    assert topology.orientation_consistent(f)
    assert len(topology.boundary_loops(f)) == holes + 1
    # Euler characteristic of a disc with `holes` holes.
    n_edges = len(counts)
    assert len(v) - n_edges + len(f) == 1 - holes


def min_angle_deg(p, f):
    t = p[f]
    ang = []
    for i in range(3):
        a = t[:, (i + 1) % 3] - t[:, i]
        b = t[:, (i + 2) % 3] - t[:, i]
        cos = np.einsum("ij,ij->i", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
        ang.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    return float(np.min(ang))


def test_topology_and_quality(surface):
    _name, holes, v, f, uv = surface
    check_topology(v, f, holes)
    assert uv.shape == (len(v), 2) and uv.dtype == np.float64
    assert 0.8 * 3000 < len(v) < 1.2 * 3000
    # No slivers in the flat domain (and hence none in 3D).
    assert min_angle_deg(uv, f) > 15.0


def test_uv_true_is_ccw_and_metrics_isometric(surface):
    _name, _holes, v, f, uv = surface
    d1 = uv[f[:, 1]] - uv[f[:, 0]]
    d2 = uv[f[:, 2]] - uv[f[:, 0]]
    assert np.all(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0] > 0)
    m = distortion_metrics(v, f, uv / (1.05 * np.ptp(uv, axis=0).max()))
    # 3D triangles are chords of the surface, so only approximately 1.
    assert m["stretch_l2"] == pytest.approx(1.0, abs=1e-3)
    assert m["conformal"] == pytest.approx(1.0, abs=1e-3)
    assert m["area"] < 1e-3
    assert m["flipped"] == 0 and m["degenerate"] == 0
    assert m["overlap"] == 0.0


def test_edge_lengths_match_up_to_chord_error(surface):
    _name, _holes, v, f, uv = surface
    edges, _, _ = topology.edge_counts(f)
    l3 = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)
    l2 = np.linalg.norm(uv[edges[:, 0]] - uv[edges[:, 1]], axis=1)
    # A chord is never longer than the geodesic it spans.
    assert np.all(l3 <= l2 * (1 + 1e-12))
    assert np.max(1 - l3 / l2) < 1e-3


def outward(name, points):
    """Unit direction away from the roll / cylinder / cone axis."""
    if name == "swiss_roll":
        r = points * [1, 0, 1]
    elif name == "strip":
        radius = 3.0 / (2 * np.pi / 3)
        r = (points - [0, 0, radius]) * [1, 0, 1]
    elif name == "cylinder_patch":
        r = (points - [0, 0, CYLINDER_PATCH_RADIUS]) * [1, 0, 1]
    else:  # cone, apex at the origin, axis z
        r = points * [1, 1, 0]
    return r / np.linalg.norm(r, axis=1, keepdims=True)


@pytest.mark.parametrize("name", ["swiss_roll", "strip", "cone", "cylinder_patch"])
def test_normals_point_outward(name):
    gen, _ = DEVELOPABLE[name]
    v, f, _ = gen(n=1500, seed=2)
    normals = measures.face_normals(v, f)
    assert np.all(np.einsum("ij,ij->i", normals, outward(name, v[f].mean(axis=1))) > 0)


def curvature_radius_min(name):
    if name == "swiss_roll":
        t = synthetic._ROLL_T0
        kappa = (t * t + 2) / (t * t + 1) ** 1.5  # Archimedean spiral r = t
        return synthetic._roll_scale() / kappa
    if name == "bent_strip":
        return 3.0 / (4 * np.deg2rad(100.0))
    if name == "cone":
        return synthetic._CONE_RHO[0] * np.tan(synthetic._CONE_HALF_ANGLE)
    if name == "cylinder_patch":
        return CYLINDER_PATCH_RADIUS
    return 3.0 / (2 * np.pi / 3)


def test_curvature_resolved(surface):
    name, _holes, v, f, _uv = surface
    edges, _, _ = topology.edge_counts(f)
    median_edge = np.median(np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1))
    assert curvature_radius_min(name) / median_edge >= 10


# ------------------------------------------------------- exact isometries

def embedding(name):
    if name == "swiss_roll":
        return lambda uv: synthetic._roll_embed(uv, synthetic._roll_scale())
    if name == "bent_strip":
        return lambda uv: synthetic._clothoid_embed(uv, length=3.0, width=1.0, turn=np.deg2rad(100.0))
    if name == "cone":
        return lambda uv: synthetic._cone_embed(uv, half_angle=synthetic._CONE_HALF_ANGLE)
    if name == "cylinder_patch":
        return lambda uv: synthetic._cylinder_embed(uv, radius=CYLINDER_PATCH_RADIUS, width=1.0)
    return lambda uv: synthetic._cylinder_embed(uv, radius=3.0 / (2 * np.pi / 3), width=1.0)


def test_vertices_lie_on_the_analytic_surface(surface):
    name, _holes, v, _f, uv = surface
    np.testing.assert_allclose(embedding(name)(uv), v, rtol=0, atol=1e-12)


def test_analytic_map_is_an_isometry(surface):
    """Central-difference Jacobian of the map satisfies J^T J = I densely."""
    name, _holes, _v, f, uv = surface
    rng = np.random.default_rng(0)
    # Dense sample inside the domain: random points of random triangles.
    tri = rng.integers(len(f), size=5000)
    w = rng.dirichlet([1, 1, 1], size=len(tri))
    p = np.einsum("ij,ijk->ik", w, uv[f[tri]])
    embed = embedding(name)
    eps = 1e-5 * np.ptp(uv, axis=0).max()
    ju = (embed(p + [eps, 0]) - embed(p - [eps, 0])) / (2 * eps)
    jv = (embed(p + [0, eps]) - embed(p - [0, eps])) / (2 * eps)
    g = np.stack([np.einsum("ij,ij->i", ju, ju), np.einsum("ij,ij->i", ju, jv),
                  np.einsum("ij,ij->i", jv, jv)], axis=1)
    np.testing.assert_allclose(g, np.tile([1.0, 0.0, 1.0], (len(p), 1)), atol=1e-8)
    # Orientation preserving: (J_u x J_v) is the 3D normal side.
    assert np.all(np.linalg.norm(np.cross(ju, jv), axis=1) > 0.99)


def test_swiss_roll_arc_length_exact():
    v, _f, uv = synthetic.swiss_roll_with_hole(n=2000, seed=3)
    scale = synthetic._roll_scale()
    t = np.hypot(v[:, 0], v[:, 2]) / scale
    s = synthetic._spiral_arclength(t) - synthetic._spiral_arclength(synthetic._ROLL_T0)
    np.testing.assert_allclose(s * scale, uv[:, 0], rtol=0, atol=1e-11)
    assert np.linalg.norm(np.ptp(v, axis=0)) == pytest.approx(10.0, rel=0.01)


def test_cone_distances_from_apex_exact():
    v, _f, uv = synthetic.cone_patch_with_holes(n=2000, seed=3)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), np.linalg.norm(uv, axis=1), rtol=1e-14)
    # Angles between apex rays: on the cone vs in the flat sector (they are
    # equal for rays whose angle is below pi in the flat domain... the
    # geodesic angle is psi difference, so compare psi with the azimuth).
    phi = np.unwrap(np.arctan2(v[:, 1], v[:, 0])[np.argsort(np.arctan2(uv[:, 1], uv[:, 0]))])
    psi = np.sort(np.arctan2(uv[:, 1], uv[:, 0]))
    np.testing.assert_allclose(np.diff(phi) * np.sin(synthetic._CONE_HALF_ANGLE), np.diff(psi), atol=1e-12)


# ----------------------------------------------------------- determinism

def test_seed_and_jitter():
    a = synthetic.bent_strip_with_holes(n=1500, seed=1)
    b = synthetic.bent_strip_with_holes(n=1500, seed=1)
    c = synthetic.bent_strip_with_holes(n=1500, seed=2)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[2], c[2][: len(a[2])]) or len(a[2]) != len(c[2])
    v, f, uv = synthetic.strip(n=1500, seed=0, jitter=0.0, aspect=5.0)
    check_topology(v, f, 0)
    assert np.ptp(uv[:, 0]) / np.ptp(uv[:, 1]) == pytest.approx(5.0)
    with pytest.raises(ValueError):
        synthetic.strip(n=1000, jitter=0.6)


@pytest.mark.parametrize("gen,holes", list(DEVELOPABLE.values()))
def test_small_and_large_n(gen, holes):
    for n in (400, 12000):
        v, f, _uv = gen(n=n, seed=5, jitter=0.3)
        check_topology(v, f, holes)
        assert 0.7 * n < len(v) < 1.3 * n


# ------------------------------------------------------------ wave sheet

@pytest.mark.parametrize("holes", [0, 2, 5])
def test_wave_sheet(holes):
    v, f, uv = synthetic.wave_sheet_with_holes(n=20000, holes=holes, seed=holes)
    assert uv is None
    check_topology(v, f, holes)
    assert 0.9 * 20000 < len(v) < 1.1 * 20000
    normals = measures.face_normals(v, f)
    assert np.all(normals[:, 2] > 0)
    np.testing.assert_allclose(v[:, 2], 0.5 * np.sin(v[:, 0]) * np.cos(v[:, 1]))


# ------------------------------------------- scale families

@pytest.mark.parametrize("holes", [0, 3])
def test_delaunay_wave_sheet(holes):
    v, f, uv = synthetic.delaunay_wave_sheet_with_holes(n=5000, holes=holes, seed=holes)
    assert uv is None
    check_topology(v, f, holes)
    assert 0.9 * 5000 < len(v) < 1.1 * 5000
    assert np.all(measures.face_normals(v, f)[:, 2] > 0)
    np.testing.assert_allclose(v[:, 2], 0.15 * np.sin(3 * v[:, 0]) * np.cos(2 * v[:, 1]))
    assert v[:, :2].min() == 0.0 and v[:, :2].max() == 1.0
    # Mixed diagonals: about as many edges near 45 degrees as near 135.
    edges, _, _ = topology.edge_counts(f)
    d = v[edges[:, 1], :2] - v[edges[:, 0], :2]
    angle = np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 180
    up, down = np.sum(np.abs(angle - 45) < 22.5), np.sum(np.abs(angle - 135) < 22.5)
    assert 0.8 < up / down < 1.25


@pytest.mark.parametrize("gen", [synthetic.delaunay_wave_sheet_with_holes,
                                 synthetic.cylinder_patch_with_holes])
def test_scale_families_deterministic_by_seed(gen):
    a, b, c = gen(n=2000, seed=4), gen(n=2000, seed=4), gen(n=2000, seed=5)
    assert all(x is y is None or np.array_equal(x, y) for x, y in zip(a, b))
    assert len(a[0]) != len(c[0]) or not np.array_equal(a[0], c[0])
    with pytest.raises(ValueError):
        gen(n=2000, holes=-1)
