"""Tests of hlle_uv.metrics.distortion, hlle_uv.geometry.crossings and hlle_uv.pictures.raster."""

from __future__ import annotations

import numpy as np
import pytest

from hlle_uv import synthetic
from hlle_uv.geometry import crossings, measures, topology
from hlle_uv.geometry.crossings import boundary_self_intersections
from hlle_uv.metrics import distortion as metrics
from hlle_uv.metrics.distortion import (
    distortion_metrics,
    triangle_singular_values,
)
from hlle_uv.pictures.raster import coverage_counts

DISTORTION = ("stretch_l2", "stretch_linf", "conformal", "area")
ALL_FIELDS = DISTORTION + ("flipped", "degenerate", "uv_fill", "overlap",
                           "n_vertices", "n_faces")


def grid(nx=12, ny=9, *, jitter=0.2, seed=0):
    """A jittered planar grid: points (n, 2) and CCW faces (m, 3)."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.linspace(0, 1, nx), np.linspace(0, 0.8, ny))
    p = np.stack([x.ravel(), y.ravel()], axis=1)
    interior = (x.ravel() > 0) & (x.ravel() < 1) & (y.ravel() > 0) & (y.ravel() < 0.8)
    p[interior] += rng.uniform(-jitter, jitter, (interior.sum(), 2)) / nx
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return p, faces


def curved_mesh(seed=0):
    """A non-developable 3D mesh and a distorted but flip-free UV map."""
    p, faces = grid(seed=seed)
    v = np.stack([p[:, 0], p[:, 1], 0.3 * np.sin(3 * p[:, 0]) * np.cos(2 * p[:, 1])], axis=1)
    uv = np.stack([0.1 + 0.7 * p[:, 0] + 0.05 * p[:, 1] ** 2,
                   0.2 + 0.6 * p[:, 1] + 0.05 * np.sin(4 * p[:, 0])], axis=1)
    return v, faces, uv


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def assert_same(m1, m2, fields, rtol=1e-9):
    for key in fields:
        assert m1[key] == pytest.approx(m2[key], rel=rtol, abs=1e-12), key


# ---------------------------------------------------------------- invariance

def test_rigid_motion_and_scaling_of_3d():
    rng = np.random.default_rng(1)
    v, f, uv = curved_mesh()
    base = distortion_metrics(v, f, uv, coverage_resolution=128)
    moved = v @ random_rotation(rng).T + rng.normal(size=3) * 10
    assert_same(base, distortion_metrics(moved, f, uv, coverage_resolution=128), ALL_FIELDS)
    assert_same(base, distortion_metrics(3.7 * v, f, uv, coverage_resolution=128), ALL_FIELDS)


def test_uv_similarity_invariance():
    v, f, uv = curved_mesh()
    base = distortion_metrics(v, f, uv, coverage_resolution=128)
    th = 0.7
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    for uv2 in (uv * 0.01, uv * 250.0, uv @ rot.T + [3.0, -2.0]):
        m = distortion_metrics(v, f, uv2, coverage_resolution=128)
        # Coverage is measured on the raw UVs, so only distortion is invariant.
        assert_same(base, m, DISTORTION + ("flipped", "degenerate"))


def test_vertex_and_face_reordering():
    rng = np.random.default_rng(2)
    v, f, uv = curved_mesh()
    base = distortion_metrics(v, f, uv, coverage_resolution=128)
    perm = rng.permutation(len(v))
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(perm))
    m = distortion_metrics(v[perm], inv[f], uv[perm], coverage_resolution=128)
    assert_same(base, m, ALL_FIELDS)
    fperm = rng.permutation(len(f))
    # Cyclic rotation of corners keeps the orientation.
    f2 = np.roll(f[fperm], 1, axis=1)
    assert_same(base, distortion_metrics(v, f2, uv, coverage_resolution=128), ALL_FIELDS)


def test_per_corner_uv_equals_per_vertex():
    v, f, uv = curved_mesh()
    a = distortion_metrics(v, f, uv, coverage_resolution=128)
    b = distortion_metrics(v, f, uv[f], coverage_resolution=128)
    assert a == b


# ------------------------------------------------------------- exact values

def test_isometry():
    rng = np.random.default_rng(3)
    p, f = grid()
    v = np.c_[p, np.zeros(len(p))] @ random_rotation(rng).T
    m = distortion_metrics(v, f, 0.5 * p + 0.1)
    assert m["stretch_l2"] == pytest.approx(1.0, abs=1e-12)
    assert m["stretch_linf"] == pytest.approx(1.0, abs=1e-12)
    assert m["conformal"] == pytest.approx(1.0, abs=1e-12)
    assert m["area"] == pytest.approx(0.0, abs=1e-12)
    assert m["flipped"] == 0 and m["degenerate"] == 0
    assert m["n_vertices"] == len(p) and m["n_faces"] == len(f)
    assert isinstance(m["flipped"], int) and isinstance(m["stretch_l2"], float)


def test_affine_map_known_singular_values():
    p, f = grid()
    v = np.c_[p, np.zeros(len(p))]
    a, b = 3.0, 0.75

    def rot(t):
        return np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])

    jac = rot(0.4) @ np.diag([a, b]) @ rot(-1.1)
    m = distortion_metrics(v, f, p @ jac.T)
    # After area normalisation the singular values are sqrt(a/b), sqrt(b/a).
    s1, s2 = np.sqrt(a / b), np.sqrt(b / a)
    assert m["stretch_l2"] == pytest.approx(np.sqrt((1 / s1**2 + 1 / s2**2) / 2), rel=1e-12)
    assert m["stretch_linf"] == pytest.approx(1 / s2, rel=1e-12)
    assert m["conformal"] == pytest.approx(a / b, rel=1e-12)
    assert m["area"] == pytest.approx(0.0, abs=1e-12)

    s1, s2, det, _, _ = triangle_singular_values(v, f, p @ jac.T)
    np.testing.assert_allclose(s1, a, rtol=1e-12)
    np.testing.assert_allclose(s2, b, rtol=1e-12)
    np.testing.assert_allclose(det, a * b, rtol=1e-12)


def test_one_flipped_triangle():
    # Two separate triangles; the second is mirrored in UV.
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0],
                  [2, 0, 0], [3, 0, 0], [2, 1, 0]], float)
    f = np.array([[0, 1, 2], [3, 4, 5]])
    uv = v[:, :2].copy()
    uv[3:, 0] = 5.0 - uv[3:, 0]
    m = distortion_metrics(v, f, uv)
    assert m["flipped"] == 1
    assert m["degenerate"] == 0
    # A mirror is still an isometry: distortion is unsigned.
    assert m["stretch_l2"] == pytest.approx(1.0)


def test_collapsed_triangle():
    v, f, uv = curved_mesh()
    tuv = uv[f].copy()
    tuv[5, 2] = 0.5 * (tuv[5, 0] + tuv[5, 1])  # collinear corners
    tuv[7, 1] = tuv[7, 0]  # two coincident corners, also mirrored below
    tuv[7, 2] = tuv[7, 0]
    m = distortion_metrics(v, f, tuv)
    assert m["degenerate"] == 2
    assert m["flipped"] == 0
    for key in DISTORTION:
        assert m[key] == float("inf")


def test_all_collapsed():
    v, f, uv = curved_mesh()
    m = distortion_metrics(v, f, np.zeros_like(uv))
    assert m["degenerate"] == len(f)
    assert m["stretch_l2"] == float("inf")
    assert m["uv_fill"] == 0.0 and m["overlap"] == 0.0


def test_non_finite_uv_rejected():
    v, f, uv = curved_mesh()
    uv[3] = np.nan
    with pytest.raises(ValueError):
        distortion_metrics(v, f, uv)


def naive_metrics(vertices, faces, uv):
    """Deliberately naive reference: loop over triangles, explicit SVD.

    Works with the UV -> 3D Jacobian (3x2), whose singular values are those
    of the inverse map, i.e. Sander's stretch definition directly.
    """
    areas3d, areas_uv, gammas, signs = [], [], [], []
    for tri in faces:
        p = vertices[tri]
        q = uv[tri]
        e3 = np.column_stack([p[1] - p[0], p[2] - p[0]])  # 3x2
        e2 = np.column_stack([q[1] - q[0], q[2] - q[0]])  # 2x2
        areas3d.append(0.5 * np.linalg.norm(np.cross(p[1] - p[0], p[2] - p[0])))
        areas_uv.append(0.5 * abs(np.linalg.det(e2)))
        signs.append(np.sign(np.linalg.det(e2)))
        gammas.append((e3, e2))
    areas3d = np.array(areas3d)
    scale = np.sqrt(areas3d.sum() / np.sum(areas_uv))
    l2 = linf = conf = area = 0.0
    for (e3, e2), w in zip(gammas, areas3d):
        jac = e3 @ np.linalg.inv(scale * e2)  # UV -> 3D, 3x2
        big, small = np.linalg.svd(jac, compute_uv=False)
        l2 += w * (big**2 + small**2) / 2
        linf = max(linf, big)
        conf += w * big / small
        area += w * abs(np.log(big * small))
    total = areas3d.sum()
    return {"stretch_l2": np.sqrt(l2 / total), "stretch_linf": linf,
            "conformal": conf / total, "area": area / total,
            "flipped": int(np.sum(np.array(signs) < 0))}


def test_agrees_with_naive_reference():
    rng = np.random.default_rng(4)
    v, f, uv = curved_mesh(seed=4)
    uv = uv + rng.normal(scale=0.004, size=uv.shape)  # random local shears
    uv[[10, 30]] += [0.2, -0.1]  # and a few flipped triangles
    m = distortion_metrics(v, f, uv)
    ref = naive_metrics(v, f, uv)
    assert ref["flipped"] > 0
    assert m["flipped"] == ref["flipped"]
    for key in DISTORTION:
        assert m[key] == pytest.approx(ref[key], rel=1e-9), key


# ----------------------------------------------------------------- coverage

def test_half_square_triangle():
    res = 256
    m = distortion_metrics(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float),
                           np.array([[0, 1, 2]]), np.array([[0, 0], [1, 0], [0, 1]], float),
                           coverage_resolution=res)
    assert abs(m["uv_fill"] - 0.5) <= 1.0 / res
    assert m["overlap"] == 0.0


def square(x0, y0, size):
    return np.array([[[x0, y0], [x0 + size, y0], [x0 + size, y0 + size]],
                     [[x0, y0], [x0 + size, y0 + size], [x0, y0 + size]]])


def test_two_overlapping_squares():
    tri = np.concatenate([square(0, 0, 0.5), square(0.25, 0.25, 0.5)])
    v = np.c_[tri.reshape(-1, 2), np.zeros(len(tri) * 3)]
    f = np.arange(len(v)).reshape(-1, 3)
    m = distortion_metrics(v, f, tri, coverage_resolution=256)
    # Square edges fall between texel centres and the shared diagonals are
    # split by the fill rule, so the counts are exact.
    assert m["uv_fill"] == pytest.approx(0.4375, abs=1e-15)
    assert m["overlap"] == pytest.approx(0.0625 / 0.4375, abs=1e-15)


def test_tessellation_covers_each_texel_once():
    p, f = grid(23, 17, jitter=0.3, seed=5)
    p = p / p.max(axis=0)  # exactly the unit square
    counts = coverage_counts(p[f], 97)
    assert counts.dtype == np.int32 and counts.shape == (97, 97)
    assert np.all(counts == 1)
    # Orientation does not matter.
    assert np.all(coverage_counts(p[f][:, ::-1], 97) == 1)


def test_texel_convention():
    res = 8
    # A small triangle around the centre of the texel at u in [0.75, 0.875),
    # v in [0, 0.125): row 0 (bottom), column 6.
    c = np.array([6.5, 0.5]) / res
    tri = (c + np.array([[-0.2, -0.2], [0.2, -0.2], [0, 0.2]]) / res)[None]
    counts = coverage_counts(tri, res)
    assert counts[0, 6] == 1 and counts.sum() == 1


def test_huge_and_outside_triangles():
    tri = np.array([[[-5, -5], [20, -5], [-5, 20]],      # covers everything
                    [[2, 2], [3, 2], [2, 3]],            # entirely outside
                    [[0.1, 0.1], [0.1, 0.1], [0.1, 0.1]]],  # a point
                   float)
    counts = coverage_counts(tri, 64)
    assert np.all(counts == 1)


def test_raster_extreme_coordinates():
    """Non-finite corners are ignored, and corners so far apart that an
    edge's slope overflows (inf, then NaN where the centre line meets its
    end) never become an index outside the grid."""
    good = np.array([[[0.1, 0.1], [0.9, 0.1], [0.1, 0.9]]])
    wild = np.array([[[0.2, 0.2], [np.nan, 0.3], [0.3, 0.8]],
                     [[0.5, 0.5], [np.inf, 0.2], [0.1, 0.1]],
                     [[-1e305, 0.3], [1e305, 0.3 + 1e-12], [0.5, 0.9]],
                     [[1e300, 1e300], [-1e300, 1e300], [0.0, -1e300]]])
    base = coverage_counts(good, 64)
    counts = coverage_counts(np.concatenate([good, wild]), 64)
    assert counts.shape == (64, 64) and counts.min() >= 0
    # The two overflowing triangles add at most one each, anywhere.
    assert np.all(counts - base >= 0) and np.all(counts - base <= 2)
    assert np.array_equal(coverage_counts(wild[:2], 64), np.zeros((64, 64), np.int32))


def test_raster_many_tiny_triangles():
    # Triangles smaller than a texel, most covering no texel centre: the
    # raster counts exactly the centres inside them (speed is measured by
    # the benchmarks; a 3 s bound that stood here is no test of it).
    rng = np.random.default_rng(6)
    m = 200_000
    tri = rng.random((m, 1, 2)) + rng.normal(scale=5e-4, size=(m, 3, 2))
    counts = coverage_counts(tri, 1024)
    some = tri[:3000]
    lo = np.floor(some.min(axis=1) * 1024 - 0.5).astype(int)
    expected = 0
    for t, (i0, j0) in zip(some, lo):
        cu, cv = np.meshgrid((np.arange(i0, i0 + 4) + 0.5) / 1024, (np.arange(j0, j0 + 4) + 0.5) / 1024)
        inside = (cu >= 0) & (cu < 1) & (cv >= 0) & (cv < 1)
        a, b, c = t
        d = [(q[0] - p[0]) * (cv - p[1]) - (q[1] - p[1]) * (cu - p[0]) for p, q in ((a, b), (b, c), (c, a))]
        inside &= ((d[0] > 0) & (d[1] > 0) & (d[2] > 0)) | ((d[0] < 0) & (d[1] < 0) & (d[2] < 0))
        expected += int(inside.sum())
    assert expected > 0
    assert coverage_counts(some, 1024).sum() == expected
    assert counts.sum() >= expected


# ------------------------------------------------- boundary self-intersections

def naive_intersections(uv, loops):
    edges = [(lp[i], lp[(i + 1) % len(lp)]) for lp in loops for i in range(len(lp))]

    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    count = 0
    for i in range(len(edges)):
        for j in range(i + 1, len(edges)):
            a, b = edges[i]
            c, d = edges[j]
            if len({a, b, c, d}) < 4:
                continue
            pa, pb, pc, pd = uv[a], uv[b], uv[c], uv[d]
            if (max(pa[0], pb[0]) < min(pc[0], pd[0]) or max(pc[0], pd[0]) < min(pa[0], pb[0])
                    or max(pa[1], pb[1]) < min(pc[1], pd[1]) or max(pc[1], pd[1]) < min(pa[1], pb[1])):
                continue
            if (np.sign(orient(pa, pb, pc)) * np.sign(orient(pa, pb, pd)) <= 0
                    and np.sign(orient(pc, pd, pa)) * np.sign(orient(pc, pd, pb)) <= 0):
                count += 1
    return count


def test_clean_grid_boundary_has_no_intersections():
    p, f = grid()
    loops = topology.boundary_loops(f)
    assert boundary_self_intersections(p, loops) == 0
    m = distortion_metrics(np.c_[p, np.zeros(len(p))], f, p, boundary_loops=loops)
    assert m["boundary_intersections"] == 0


def test_folded_strip_intersects():
    p, f = grid(31, 6, jitter=0.0)
    x = 3 * p[:, 0]
    y = p[:, 1]
    fold = x > 2
    # Fold the last third back over the strip, tilted upwards.
    uv = np.stack([np.where(fold, 4 - x, x), np.where(fold, y + 0.5 * (x - 2), y)], axis=1)
    loops = topology.boundary_loops(f)
    n = boundary_self_intersections(uv, loops)
    assert n > 0
    assert n == naive_intersections(uv, loops)


def test_random_loops_match_naive():
    rng = np.random.default_rng(7)
    loops = [np.arange(0, 40), np.arange(40, 65), np.arange(65, 68)]
    uv = rng.random((68, 2))
    uv[:40] *= [1.0, 0.2]  # mixed edge lengths
    assert boundary_self_intersections(uv, loops) == naive_intersections(uv, loops)


def test_many_boundary_edges():
    # 200,000 boundary edges: an all-pairs test would not finish (speed
    # itself is measured by the benchmarks, not asserted here; a 5 s bound
    # that stood here failed on a busy machine).
    k = 100_000
    th = 2 * np.pi * np.arange(k) / k
    r = 1 + 0.1 * np.sin(7 * th)
    uv = np.stack([r * np.cos(th), r * np.sin(th)], axis=1)
    inner = 0.5 * uv
    uv = np.concatenate([uv, inner])
    loops = [np.arange(k), np.arange(k, 2 * k)]
    assert boundary_self_intersections(uv, loops) == 0
    # Shift the inner loop so it crosses the outer one: an even, positive count.
    uv[k:] += [0.8, 0.0]
    n = boundary_self_intersections(uv, loops)
    assert n > 0 and n % 2 == 0


def test_boundary_crossings_names_the_crossing_edges():
    # A bow-tie: edges 0-1 and 2-3 cross, the other pairs share vertices.
    uv = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    pairs, edges = crossings.boundary_crossings(uv, [np.arange(4)])
    assert edges.tolist() == [[0, 1], [1, 2], [2, 3], [3, 0]]
    assert pairs.tolist() == [[0, 2]]
    assert crossings.boundary_self_intersections(uv, [np.arange(4)]) == 1
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert crossings.boundary_crossings(square, [np.arange(4)])[0].shape == (0, 2)


def _fan(k=8, wrap=1):
    """A centre vertex and a ring of k, the ring's UVs going ``wrap`` times around it."""
    angles = 2 * np.pi * np.arange(k) / k
    vertices = np.vstack([[0.0, 0.0, 0.0], np.column_stack([np.cos(angles), np.sin(angles), np.zeros(k)])])
    faces = np.array([[0, 1 + j, 1 + (j + 1) % k] for j in range(k)])
    uv = np.vstack([[0.0, 0.0], np.column_stack([np.cos(wrap * angles), np.sin(wrap * angles)])])
    return vertices, faces, uv


def test_branch_vertices_count_interior_vertices_wound_around_twice():
    vertices, faces, uv = _fan()
    loop = [np.arange(1, 9)]
    assert metrics.branch_vertices(uv, faces, loop) == 0
    # The ring wound twice around the centre: every triangle positive, the
    # centre's angles add up to 4π.
    vertices, faces, uv = _fan(k=12, wrap=2)
    m = metrics.distortion_metrics(vertices, faces, uv, boundary_loops=[np.arange(1, 13)])
    assert m["flipped"] == 0 and m["branch_vertices"] == 1
    # A boundary vertex is not counted, whatever its angles.
    assert metrics.branch_vertices(uv, faces, [np.arange(0, 13)]) == 0


def _numpy_singular_values(vertices, faces, tuv):
    # A numpy reference of the compiled loop, term for term.
    e1, e2 = (vertices[faces[:, k]] - vertices[faces[:, 0]] for k in (1, 2))
    n = np.cross(e1, e2)
    nlen = np.sqrt((n[:, 0] * n[:, 0] + n[:, 1] * n[:, 1]) + n[:, 2] * n[:, 2])
    l1 = np.sqrt((e1[:, 0] * e1[:, 0] + e1[:, 1] * e1[:, 1]) + e1[:, 2] * e1[:, 2])
    d1u, d1v = (tuv[:, 1, k] - tuv[:, 0, k] for k in range(2))
    d2u, d2v = (tuv[:, 2, k] - tuv[:, 0, k] for k in range(2))
    with np.errstate(all="ignore"):
        a = ((e1[:, 0] * e2[:, 0] + e1[:, 2] * e2[:, 2]) + e1[:, 1] * e2[:, 1]) / l1
        b = nlen / l1
        j00, j10 = d1u / l1, d1v / l1
        j01, j11 = (d2u - a * j00) / b, (d2v - a * j10) / b
        q = np.hypot(0.5 * (j00 + j11), 0.5 * (j10 - j01))
        r = np.hypot(0.5 * (j00 - j11), 0.5 * (j10 + j01))
        return (q + r, np.abs(q - r), j00 * j11 - j01 * j10, 0.5 * nlen,
                0.5 * (d1u * d2v - d1v * d2u))


def test_compiled_singular_values_are_the_numpy_ones_to_the_bit():
    """Degenerate 3D triangles (a repeated corner, coincident points) give
    the same nan and inf as the numpy passes did, without warnings."""
    import warnings

    rng = np.random.default_rng(11)
    v = rng.normal(size=(300, 3)) * rng.uniform(1e-3, 1e3, size=(300, 1))
    v[5] = v[6]
    f = rng.integers(0, 300, (3000, 3))
    f[:40, 1] = f[:40, 0]
    uv = rng.normal(size=(300, 2))
    for given in (uv, rng.normal(size=(3000, 3, 2))):
        tuv = given[f] if given.ndim == 2 else given
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            ours = triangle_singular_values(v, f, given)
        for mine, theirs in zip(ours, _numpy_singular_values(v, f, tuv)):
            assert np.array_equal(mine, theirs, equal_nan=True)
    assert np.isnan(ours[2][:40]).all() and (ours[3][:40] == 0).all()


def test_corner_angle_sums_are_the_whole_array_formula():
    """The compiled angle sums against arctan2 over whole arrays, summed by
    bincount in the same order (atan2 may differ in the last bit)."""
    rng = np.random.default_rng(2)
    vertices, faces, _ = synthetic.strip(n=800)
    for uv in (vertices[:, :2], rng.normal(size=(len(vertices), 2))):
        corners = measures.corner_coordinates(uv, faces)
        angles = np.empty((3, len(faces)))
        for k in range(3):
            (u, v), (ui, vi), (uj, vj) = corners[k], corners[(k + 1) % 3], corners[(k + 2) % 3]
            au, av, bu, bv = ui - u, vi - v, uj - u, vj - v
            angles[k] = np.arctan2(au * bv - av * bu, au * bu + av * bv)
        expected = np.bincount(faces.T.ravel(), weights=angles.ravel(), minlength=len(uv))
        got = np.zeros(len(uv))
        metrics._angle_sums(np.ascontiguousarray(uv), faces, got)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
