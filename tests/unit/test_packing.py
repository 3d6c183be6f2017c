"""Raster packing: charts placed by their shapes, never on each other, orientation kept."""

import numpy as np

from hlle_uv.packing import raster_pack
from hlle_uv.pictures.raster import coverage_counts


def _fan(n, radius, rng):
    """A star-shaped polygon around the origin, fanned into triangles (CCW), box at the origin."""
    angles = 2 * np.pi * (np.arange(n) + rng.uniform(0.0, 0.5, n)) / n  # gaps below pi
    radii = radius * rng.uniform(0.3, 1.0, n)
    rim = np.column_stack([radii * np.cos(angles), radii * np.sin(angles)])
    uv = np.vstack([[0.0, 0.0], rim])
    faces = np.array([[0, 1 + k, 1 + (k + 1) % n] for k in range(n)])
    return uv - uv.min(axis=0), faces


def _signed(uv, faces):
    a, b, c = uv[faces[:, 0]], uv[faces[:, 1]], uv[faces[:, 2]]
    return (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]


def test_charts_never_share_a_texel_and_keep_their_orientation():
    rng = np.random.default_rng(3)
    charts = [_fan(int(rng.integers(5, 12)), float(rng.uniform(0.2, 2.0)), rng) for _ in range(30)]
    placed = raster_pack(charts, 128)
    assert placed is not None and len(placed) == len(charts)
    for uv, (_, faces) in zip(placed, charts, strict=True):
        assert uv.min() >= 0.0 and uv.max() <= 1.0
        assert np.all(_signed(uv, faces) > 0)  # turned, never mirrored
    # At a finer raster than the packing grid, no texel centre lies in two charts.
    cover = np.zeros((1024, 1024), dtype=np.int32)
    for uv, (_, faces) in zip(placed, charts, strict=True):
        cover += coverage_counts(uv[faces], 1024) > 0
    assert cover.max() == 1


def test_the_scale_is_one_for_all_charts():
    rng = np.random.default_rng(4)
    charts = [_fan(8, 1.0, rng), _fan(8, 3.0, rng)]
    placed = raster_pack(charts, 64)
    ratios = [np.sum(_signed(p, f)) / np.sum(_signed(uv, f))
              for p, (uv, f) in zip(placed, charts, strict=True)]
    assert abs(ratios[0] / ratios[1] - 1) < 1e-9
