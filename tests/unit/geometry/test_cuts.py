"""Cut graphs: tree-cotree loops remove every handle, and cutting keeps positions."""

import os
from pathlib import Path

import numpy as np
import pytest

from hlle_uv.geometry import cuts, topology


def _genus_and_loops(faces):
    n = int(faces.max()) + 1
    edges, _, _ = topology.edge_counts(faces)
    loops = topology.boundary_loops(faces)
    euler = n - len(edges) + len(faces)
    return (2 - len(loops) - euler) // 2, len(loops)


def _torus(nu=24, nv=12, r_major=2.0, r_minor=0.7, holes=()):
    """A triangulated torus (genus 1), ``holes`` grid cells removed."""
    u, v = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a, b = 2 * np.pi * u.ravel() / nu, 2 * np.pi * v.ravel() / nv
    vertices = np.column_stack([(r_major + r_minor * np.cos(b)) * np.cos(a),
                                (r_major + r_minor * np.cos(b)) * np.sin(a), r_minor * np.sin(b)])
    def index(i, j):
        return (i % nu) * nv + (j % nv)

    faces = []
    for i in range(nu):
        for j in range(nv):
            if (i, j) in holes:
                continue
            p, q, r, s = index(i, j), index(i + 1, j), index(i + 1, j + 1), index(i, j + 1)
            faces += [[p, q, r], [p, r, s]]
    return vertices, np.array(faces, dtype=np.int64)


def _cut(vertices, faces, pairs):
    new_faces, source = cuts.cut_open(faces, len(vertices), pairs)
    return vertices[source], new_faces, source


def test_a_torus_cut_along_its_loops_is_a_disk():
    vertices, faces = _torus()
    assert _genus_and_loops(faces) == (1, 0)
    pairs = cuts.handle_loops(vertices, faces)
    assert len(pairs) > 0
    cut_vertices, cut_faces, source = _cut(vertices, faces, pairs)
    assert _genus_and_loops(cut_faces) == (0, 1)
    # Positions are the original ones; only seam vertices are duplicated.
    np.testing.assert_array_equal(cut_vertices, vertices[source])
    assert set(np.unique(source)) == set(range(len(vertices)))
    assert len(cut_vertices) - len(vertices) <= 2 * len(pairs)
    assert topology.orientation_consistent(cut_faces)


def test_holes_are_kept_and_only_the_handle_is_cut():
    vertices, faces = _torus(holes={(3, 2), (10, 7), (17, 4)})
    assert _genus_and_loops(faces) == (1, 3)
    pairs = cuts.handle_loops(vertices, faces)
    _, cut_faces, _ = _cut(vertices, faces, pairs)
    genus, n_loops = _genus_and_loops(cut_faces)
    assert genus == 0
    assert n_loops == 4  # the three holes and the seam's two sides
    assert topology.connected_components(cut_faces, int(cut_faces.max()) + 1)[0] == 1


def test_a_genus_zero_surface_needs_no_handle_cut():
    vertices, faces = _torus(holes={(0, 0)})
    # Cutting the torus's handle loops leaves genus 0; doing it again finds none.
    pairs = cuts.handle_loops(vertices, faces)
    cut_vertices, cut_faces, _ = _cut(vertices, faces, pairs)
    assert len(cuts.handle_loops(cut_vertices, cut_faces)) == 0


def test_an_opening_cut_makes_a_closed_sphere_a_disk():
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=3)
    vertices, faces = np.asarray(sphere.vertices), np.asarray(sphere.faces, dtype=np.int64)
    assert _genus_and_loops(faces) == (0, 0)
    pairs = cuts.opening_cut(vertices, faces)
    # A shortest path between nearly antipodal vertices: about half a great circle.
    length = np.linalg.norm(vertices[pairs[:, 0]] - vertices[pairs[:, 1]], axis=1).sum()
    assert 0.9 * np.pi < length < 1.3 * np.pi
    _, cut_faces, _ = _cut(vertices, faces, pairs)
    assert _genus_and_loops(cut_faces) == (0, 1)


def test_a_cut_edge_that_is_not_an_edge_is_refused():
    vertices, faces = _torus()
    with pytest.raises(ValueError, match="not an edge"):
        cuts.cut_open(faces, len(vertices), np.array([[0, 100]]))


MESHES = Path(os.environ.get("HLLE_UV_SHARED_MESHES", Path(__file__).parents[4] / "shared" / "meshes"))


@pytest.mark.skipif(not (MESHES / "hard" / "copyroom_planeopt.ply").exists(),
                    reason="needs ../shared/meshes")
def test_the_room_scan_with_27_handles_becomes_genus_zero():
    from hlle_uv.formats import load_mesh

    mesh = load_mesh(MESHES / "hard" / "copyroom_planeopt.ply")
    vertices, faces = np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype=np.int64)
    assert _genus_and_loops(faces)[0] == 27
    pairs = cuts.handle_loops(vertices, faces)
    _, cut_faces, source = _cut(vertices, faces, pairs)
    # One piece of genus 0 (seams that meet a hole's rim merge with it, so
    # the loops are not simply one more).
    assert topology.connected_components(cut_faces, len(source))[0] == 1
    assert _genus_and_loops(cut_faces)[0] == 0
