"""benchmarks/blender_peer.py: per-loop UVs to per-vertex UVs, and one tiny unwrap.

The conversion is plain numpy; the unwrap needs ``bpy`` (the ``bench``
extra on Python 3.11) and is skipped without it.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import blender_peer

# A square of two triangles: 4 vertices, 6 loops.
FACES = np.array([[0, 1, 2], [0, 2, 3]])
UV = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


def test_per_vertex_uv_of_agreeing_loops():
    loop_vertex = FACES.reshape(-1)
    uv, spread, split = blender_peer.per_vertex_uv(loop_vertex, UV[loop_vertex], 4)
    assert np.array_equal(uv, UV)
    assert spread == 0.0 and split == 0


def test_per_vertex_uv_reports_a_split_vertex():
    loop_vertex = FACES.reshape(-1)
    loop_uv = UV[loop_vertex].copy()
    loop_uv[3] = [0.25, 0.0]  # vertex 0's loop in the second face
    uv, spread, split = blender_peer.per_vertex_uv(loop_vertex, loop_uv, 5)
    assert split == 1 and spread == 0.25
    assert np.array_equal(uv[0], UV[0])  # the first loop's UV
    assert np.isnan(uv[4]).all()  # no loop


@pytest.mark.parametrize("method", ["MINIMUM_STRETCH", "ANGLE_BASED"])
def test_unwrap_keeps_vertex_order_and_one_island(method):
    try:
        import bpy  # noqa: F401
    except ImportError as exc:  # absent, or built for another Python or numpy
        pytest.skip(f"bpy not importable: {exc}")
    # A flat 4x4 grid with one square hole: developable, so the map is a
    # similarity of the grid, which fixes every vertex's place.
    xs, ys = np.meshgrid(np.arange(5.0), np.arange(5.0))
    vertices = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(25)])
    faces = []
    for i in range(4):
        for j in range(4):
            if (i, j) == (1, 1):
                continue
            a, b, c, d = 5 * i + j, 5 * i + j + 1, 5 * i + j + 6, 5 * i + j + 5
            faces += [[a, b, c], [a, c, d]]
    faces = np.array(faces)
    uv, seconds, info = blender_peer.unwrap(vertices, faces, method)
    assert uv.shape == (25, 2) and seconds >= 0
    assert info["split"] == 0 and info["islands"] == 1
    # Pairwise UV distances proportional to the 3D ones: vertex i is vertex i.
    d3 = np.linalg.norm(vertices[:, None, :2] - vertices[None, :, :2], axis=-1)
    d2 = np.linalg.norm(uv[:, None] - uv[None, :], axis=-1)
    scale = d2[0, 24] / d3[0, 24]
    assert np.allclose(d2, scale * d3, atol=1e-3 * scale * d3.max())
