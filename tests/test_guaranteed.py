"""The guaranteed path: Tutte's embedding as an injective start when HLLE's map folds."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull

import hlle_uv
from hlle_uv import metrics, normalize, refine, synthetic, topology


def _sphere_with_holes(n=1500, opening=25.0, holes=((60, 0), (90, 120), (100, 240), (130, 60)),
                       radius=18.0):
    """A unit sphere open at the north pole (``opening`` degrees) with round holes.

    Nearly closed and curved the same way everywhere: HLLE's map of it
    folds over, and refinement from that map does not reach a valid one.
    """
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = np.pi * (1 + 5 ** 0.5) * k
    r = np.sqrt(1 - z * z)
    p = np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
    f = ConvexHull(p).simplices.astype(np.int64)
    a, b, c = p[f[:, 0]], p[f[:, 1]], p[f[:, 2]]
    inward = np.einsum("ij,ij->i", np.cross(b - a, c - a), a + b + c) < 0
    f[inward] = f[inward][:, ::-1]
    # Vertices, not faces, are removed, so no two fans touch at one vertex.
    keep = p[:, 2] < np.cos(np.deg2rad(opening))
    for theta, phi in holes:
        t, q = np.deg2rad(theta), np.deg2rad(phi)
        centre = np.array([np.sin(t) * np.cos(q), np.sin(t) * np.sin(q), np.cos(t)])
        keep &= p @ centre < np.cos(np.deg2rad(radius))
    f = f[np.all(keep[f], axis=1)]
    used = np.unique(f)
    index = np.full(n, -1)
    index[used] = np.arange(len(used))
    return p[used], index[f]


def _assert_injective(uv, faces, loops):
    assert np.all(np.isfinite(uv))
    assert np.all(normalize.signed_areas(uv, faces) > 0)
    assert metrics.boundary_self_intersections(uv, loops) == 0


def test_folding_sphere_maps_through_tutte():
    vertices, faces = _sphere_with_holes()
    result = hlle_uv.unwrap(vertices, faces)
    m = result.metrics
    # The Tutte path runs only when the refined HLLE map is not valid.
    assert m["refine"]["path"] == "tutte"
    assert m["flipped"] == 0
    assert m["boundary_intersections"] == 0
    assert m["refine"]["flip_free"]
    assert m["stretch_l2"] < 1.5
    again = hlle_uv.unwrap(vertices, faces)
    assert np.array_equal(result.uv, again.uv)


def test_valid_hlle_map_keeps_hlle_path():
    vertices, faces, _ = synthetic.bent_strip_with_holes(n=800)
    m = hlle_uv.unwrap(vertices, faces).metrics
    assert m["refine"]["path"] == "hlle"
    assert "tutte" not in m["seconds"]


def _random_sheet(seed):
    """A random genus-0 sheet with holes, jittered and bent in 3D."""
    rng = np.random.default_rng(seed)
    if seed % 2:
        vertices, faces, _ = synthetic.wave_sheet_with_holes(
            n=int(rng.integers(300, 1500)), holes=int(rng.integers(0, 10)), seed=seed,
            amplitude=float(rng.uniform(0.0, 1.5)))
    else:
        vertices, faces, _ = synthetic.bent_strip_with_holes(
            n=int(rng.integers(300, 1500)), seed=seed, jitter=float(rng.uniform(0.0, 0.4)))
    extent = np.ptp(vertices, axis=0).max()
    vertices = vertices + rng.normal(scale=0.002 * extent, size=vertices.shape)
    # A random roll about a random axis: the 3D shape changes which loop
    # is the longest and every triangle's shape, not the connectivity.
    bend = rng.uniform(0.5, 3.0) / extent
    x, y, z = vertices.T
    radius = 1.0 / bend
    vertices = np.column_stack([(radius + z) * np.sin(bend * x), y,
                                (radius + z) * np.cos(bend * x) - radius])
    return vertices, faces


@pytest.mark.parametrize("seed", range(20))
def test_tutte_start_is_injective(seed):
    vertices, faces = _random_sheet(seed)
    loops = topology.boundary_loops(faces)
    uv = refine.tutte_embedding(vertices, faces, loops)
    _assert_injective(uv, faces, loops)


def test_tutte_start_of_sphere_with_holes_is_injective():
    vertices, faces = _sphere_with_holes(n=800, opening=15.0, radius=12.0,
                                         holes=((50, 0), (80, 90), (110, 180), (140, 270),
                                                (95, 300)))
    loops = topology.boundary_loops(faces)
    assert len(loops) == 6
    uv = refine.tutte_embedding(vertices, faces, loops)
    _assert_injective(uv, faces, loops)


def test_work_budget_bounds_refinement():
    vertices, faces = _sphere_with_holes(n=600)
    loops = topology.boundary_loops(faces)
    start = refine.tutte_embedding(vertices, faces, loops)
    with refine.work_budget(5 * len(vertices)) as budget:
        _, report = refine.refine(vertices, faces, start, injective=True)
    assert report.iterations <= 5
    assert budget.exhausted and budget.spent == 5 * len(vertices)
    _, free = refine.refine(vertices, faces, start, injective=True)
    assert free.iterations > 5
