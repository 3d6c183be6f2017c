"""Texture-space placement: the convex hull under the best box."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from hlle_uv.hlle import normalize


@pytest.mark.parametrize("kind", ["gaussian", "square", "disk", "grid"])
def test_convex_hull_corners_are_the_extreme_points_counter_clockwise(kind):
    rng = np.random.default_rng(3)
    if kind == "gaussian":
        points = rng.normal(size=(5_000, 2)) * [3.0, 0.5]
    elif kind == "square":
        points = rng.uniform(-1, 1, size=(5_000, 2))
    elif kind == "disk":
        angle = rng.uniform(0, 2 * np.pi, 400)
        points = np.vstack([np.c_[np.cos(angle), np.sin(angle)],
                            rng.uniform(-0.5, 0.5, size=(3_000, 2))])
    else:
        # Many points on the hull's edges, which are not corners.
        u, v = np.meshgrid(np.arange(30.0), np.arange(20.0))
        points = np.c_[u.ravel(), v.ravel()]
    hull = normalize.convex_hull(points)
    edges = np.roll(hull, -1, axis=0) - hull
    turns = edges[:, 0] * np.roll(edges[:, 1], -1) - edges[:, 1] * np.roll(edges[:, 0], -1)
    assert np.all(turns > 0), "corners must turn left, strictly"
    # Every point lies on the inner side of every hull edge.
    side = (edges[:, None, 0] * (points[None, :, 1] - hull[:, None, 1])
            - edges[:, None, 1] * (points[None, :, 0] - hull[:, None, 0]))
    assert side.min() >= -1e-12
    if kind == "grid":
        assert sorted(map(tuple, hull)) == [(0, 0), (0, 19), (29, 0), (29, 19)]
    else:
        # Qhull, which the placement used before, as the reference.
        expected = points[ConvexHull(points).vertices]
        assert sorted(map(tuple, hull)) == sorted(map(tuple, expected))


@pytest.mark.parametrize("points", [np.zeros((5, 2)), np.c_[np.arange(6.0), 2 * np.arange(6.0)],
                                    np.array([[0.0, 0.0], [1.0, 0.0]]),
                                    np.array([[0.0, 0.0], [1.0, np.nan], [0.0, 1.0]])])
def test_degenerate_points_have_no_box_to_turn_to(points):
    assert len(normalize.convex_hull(points)) < 3
    assert np.array_equal(normalize.min_area_rectangle_rotation(points), np.eye(2))


def test_best_box_rotation_aligns_a_turned_rectangle_with_its_long_side_along_u():
    rng = np.random.default_rng(0)
    rectangle = rng.uniform([0, 0], [4, 1], size=(2_000, 2))
    rectangle[:4] = [[0, 0], [4, 0], [4, 1], [0, 1]]
    theta = 0.3
    turn = np.array([[np.cos(theta), np.sin(theta)], [-np.sin(theta), np.cos(theta)]])
    aligned = (rectangle @ turn) @ normalize.min_area_rectangle_rotation(rectangle @ turn)
    extent = aligned.max(axis=0) - aligned.min(axis=0)
    assert np.allclose(extent, [4, 1])
