"""The derived arrays a Mesh keeps, and those the check hands over (hlle_uv.surface)."""

from __future__ import annotations

import numpy as np
import pytest

from hlle_uv import synthetic
from hlle_uv.geometry import checks, measures, topology
from hlle_uv.surface import Mesh


def _same(a, b):
    """Equal to the bit, arrays or tuples/lists of arrays alike."""
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _roll():
    vertices, faces, _ = synthetic.swiss_roll_with_hole(n=800)
    return vertices, faces


def test_derived_arrays_are_the_topology_functions_and_computed_once():
    vertices, faces = _roll()
    mesh = Mesh(vertices, faces)
    boundary = np.zeros(len(vertices), dtype=bool)
    boundary[topology.boundary_edges(faces)[:, 0]] = True
    assert _same(mesh.edges, topology.edge_counts(faces))
    assert _same(mesh.face_normals, measures.face_normals(vertices, faces))
    assert _same(mesh.face_areas, measures.face_areas(vertices, faces))
    assert _same(mesh.vertex_normals, measures.vertex_normals(vertices, faces))
    assert _same(mesh.boundary_vertices, boundary)
    assert _same(mesh.boundary_loops, topology.boundary_loops(faces))
    assert mesh.edges is mesh.edges and mesh.face_areas is mesh.face_areas


def test_forget_drops_a_kept_array_and_it_comes_back_the_same():
    mesh = Mesh(*_roll())
    normals = mesh.face_normals
    mesh.forget("face_normals")
    again = mesh.face_normals
    assert again is not normals and _same(again, normals)
    with pytest.raises(TypeError):
        mesh.forget("n_vertices")
    with pytest.raises(TypeError):
        mesh.knowing(vertices=mesh.vertices)


def test_the_check_hands_over_exactly_what_the_mesh_would_compute():
    vertices, faces = _roll()
    # Cleaning removes a zero-area face, a duplicate and an unreferenced vertex.
    vertices = np.vstack([vertices, [[9.0, 9.0, 9.0]]])
    faces = np.vstack([faces, faces[:1, ::-1], [[0, 0, 1]]])
    source, work = checks.checked_surface(Mesh(vertices, faces))
    assert len(work.repairs) == 3
    kept = {name: work.__dict__[name] for name in ("edges", "face_normals", "face_areas")}
    fresh = Mesh(work.vertices, work.faces)
    for name, value in kept.items():
        assert _same(value, getattr(fresh, name)), name
    # The input's positions carry nothing computed of the working ones.
    assert not {"edges", "face_normals", "face_areas"} & set(source.__dict__)


def test_reoriented_faces_get_their_derived_arrays_afresh():
    vertices, faces = _roll()
    bad = faces.copy()
    bad[::3] = bad[::3, ::-1]
    _, work = checks.checked_surface(Mesh(vertices, bad))
    assert any(r.startswith("re-oriented ") for r in work.repairs)
    assert not {"edges", "face_normals", "face_areas"} & set(work.__dict__)
    assert _same(work.face_areas, measures.face_areas(work.vertices, work.faces))
    assert _same(work.edges, topology.edge_counts(work.faces))
