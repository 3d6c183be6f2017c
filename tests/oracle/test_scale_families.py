"""benchmarks/scale.py --families: midpoint subdivision and the float32 PLY writer."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import scale

from hlle_uv import formats as io
from hlle_uv import synthetic
from hlle_uv.geometry import (
    measures,
    topology,
)


def test_midpoint_subdivide_keeps_topology_and_shape():
    v, f, uv = synthetic.cylinder_patch_with_holes(n=600, seed=1)
    edges, _, _ = topology.edge_counts(f)
    loops = len(topology.boundary_loops(f))
    sv, sf = scale.midpoint_subdivide(v, f)
    assert sv.shape == (len(v) + len(edges), 3) and sf.shape == (4 * len(f), 3)
    assert sf.dtype == np.int64
    np.testing.assert_array_equal(sv[: len(v)], v)
    _, counts, _ = topology.edge_counts(sf)
    assert counts.max() <= 2 and topology.orientation_consistent(f)
    assert topology.orientation_consistent(sf) and topology.boundary_is_manifold(sf)
    assert len(topology.boundary_loops(sf)) == loops
    assert len(sv) - len(counts) + len(sf) == len(v) - len(edges) + len(f)
    # The flat domain subdivided: same area, same orientation everywhere.
    flat = np.column_stack([uv, np.zeros(len(uv))])
    fv, ff = scale.midpoint_subdivide(flat, f)
    area = measures.face_areas(flat, f).sum()
    assert measures.face_areas(fv, ff).sum() == pytest.approx(area, rel=1e-12)
    assert np.all(measures.face_normals(fv, ff)[:, 2] > 0)


def test_float32_ply_reads_back(tmp_path):
    v, f, _ = synthetic.delaunay_wave_sheet_with_holes(n=800, seed=2)
    path = tmp_path / "sheet.ply"
    scale.write_ply(path, v, f)
    mesh = io.load_mesh(path)
    np.testing.assert_array_equal(mesh.vertices, v.astype(np.float32).astype(np.float64))
    np.testing.assert_array_equal(mesh.faces, f)
    igl = pytest.importorskip("igl")
    iv, iff = igl.read_triangle_mesh(str(path))
    np.testing.assert_allclose(iv, mesh.vertices, rtol=0, atol=0)
    np.testing.assert_array_equal(iff, f)


def test_time_v_report_is_split_from_the_command_stderr():
    stderr = ("hlle-uv: warning: something\n\tCommand being timed: \"hlle-uv x\"\n"
              "\tElapsed (wall clock) time (h:mm:ss or m:ss): 1:02.50\n"
              "\tMaximum resident set size (kbytes): 204800\n")
    own, wall, peak = scale.time_v(stderr)
    assert own == "hlle-uv: warning: something\n"
    assert wall == pytest.approx(62.5) and peak == pytest.approx(200.0)
