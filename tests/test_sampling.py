"""Voxel counts of the sampling's spacing search (hlle_uv.sampling)."""

import numpy as np
import pytest

from hlle_uv import sampling


def _distinct_cells(points, spacing):
    return len(np.unique(np.floor(points / spacing).astype(np.int64), axis=0))


@pytest.mark.parametrize("grid_cells", [sampling._GRID_CELLS, 10])
def test_voxel_count_is_the_number_of_distinct_cells(monkeypatch, grid_cells):
    """By the occupancy grid, and by sorting where the bounding box has more
    cells than the grid may hold; points on cell faces count once."""
    monkeypatch.setattr(sampling, "_GRID_CELLS", grid_cells)
    rng = np.random.default_rng(4)
    sheet = rng.random((20_000, 3)) * [3.0, 1.0, 0.01]
    snapped = np.round(rng.random((5_000, 3)) * 8) / 8  # exactly on cell faces
    for points in (sheet, snapped, sheet[:1]):
        for spacing in (0.004, 0.05, 0.125, 0.7, 10.0):
            assert sampling._voxel_count(points, spacing) == _distinct_cells(points, spacing)
