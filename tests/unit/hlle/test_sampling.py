"""Voxel counts of the sampling's spacing search (hlle_uv.hlle.sampling)."""

import numpy as np
import pytest

from hlle_uv.hlle import sampling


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


def _representatives_by_lexsort(points, candidates, spacing):
    """The voxel representatives as a sort by (x, y, z cell, closeness) picks them."""
    p = points[candidates]
    cells = np.floor(p / spacing).astype(np.int64)
    offset = p / spacing - cells - 0.5
    closeness = np.sum(offset * offset, axis=1)
    order = np.lexsort((closeness, cells[:, 2], cells[:, 1], cells[:, 0]))
    c = cells[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = np.any(c[1:] != c[:-1], axis=1)
    return candidates[order[first]]


@pytest.mark.parametrize("spacing", [0.05, 0.3, 1.0, 4.0])
def test_voxel_representatives_are_the_sorts_first_nearest_candidates(spacing):
    """One key per voxel and a stable sort pick the same candidates, in the
    same order, as the sort by cell and closeness: ties (a grid's points
    equally far from their voxels' centres) go to the earlier candidate."""
    rng = np.random.default_rng(5)
    grid = np.array([[x, y, 0.5 * z] for x in range(12) for y in range(12) for z in range(3)], float)
    cloud = rng.uniform(0, 3, size=(4000, 3))
    for points in (grid, cloud, np.vstack([grid, cloud])):
        for candidates in (np.arange(len(points)), rng.permutation(len(points))[: len(points) // 3]):
            expected = _representatives_by_lexsort(points, candidates, spacing)
            got = sampling._voxel_representatives(points, candidates, spacing)
            assert np.array_equal(got, expected)


def test_edge_length_graph_is_scipys_canonical_csr():
    """Written row by row, the graph has the arrays scipy's COO conversion gives."""
    import scipy.sparse as sp

    from hlle_uv import synthetic
    from hlle_uv.geometry import topology

    vertices, faces, _ = synthetic.cone_patch_with_holes(n=2000)
    faces = np.random.default_rng(1).permutation(faces)
    edges = topology.edge_counts(faces)
    got = topology.edge_length_graph(vertices, faces, edges=edges)
    pairs = edges[0]
    length = np.maximum(np.linalg.norm(vertices[pairs[:, 0]] - vertices[pairs[:, 1]], axis=1), 1e-300)
    expected = sp.coo_matrix((np.concatenate([length, length]),
                              (np.concatenate([pairs[:, 0], pairs[:, 1]]),
                               np.concatenate([pairs[:, 1], pairs[:, 0]]))),
                             shape=(len(vertices),) * 2).tocsr()
    assert got.indices.dtype == expected.indices.dtype
    assert np.array_equal(got.indptr, expected.indptr)
    assert np.array_equal(got.indices, expected.indices)
    assert got.data.tobytes() == expected.data.tobytes()
