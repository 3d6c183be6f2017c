"""The rounding repair: a map valid in float64 stays valid as a GLB holds it."""

import numpy as np

from hlle_uv.formats.output import read_back_uv
from hlle_uv.geometry.crossings import boundary_self_intersections
from hlle_uv.geometry.topology import boundary_loops
from hlle_uv.hlle.normalize import signed_areas
from hlle_uv.refine.rounding import keep_valid


def _glb(points):
    return read_back_uv(".glb", points)


def _square_with_a_sliver(offset):
    # P sits ``offset`` above the bottom edge A-B: the triangle A, B, P is
    # positive in float64 and thinner than float32's spacing near 0.3.
    uv = np.array([[0.3, 0.3], [0.7, 0.3], [0.7, 0.7], [0.3, 0.7], [0.5, 0.3 + offset]])
    faces = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
    return uv, faces, boundary_loops(faces)


def test_a_sliver_that_float32_flips_is_moved_to_a_representable_point():
    uv, faces, loops = _square_with_a_sliver(1e-9)
    assert np.all(signed_areas(uv, faces) > 0)
    assert np.any(signed_areas(_glb(uv), faces) <= 0)  # the failure being repaired
    repaired, moved = keep_valid(uv, faces, loops, _glb)
    back = _glb(repaired)
    assert np.all(signed_areas(back, faces) > 0)
    assert boundary_self_intersections(back, loops) == 0
    changed = np.flatnonzero(np.any(repaired != uv, axis=1))
    assert moved == len(changed) == 1  # one move fixes the one sliver
    # The file holds what was checked, by a few float32 units.
    np.testing.assert_array_equal(back[changed], repaired[changed])
    assert np.max(np.abs(repaired - uv)) < 1e-6


def test_a_map_that_rounds_cleanly_is_returned_as_it_is():
    uv, faces, loops = _square_with_a_sliver(1e-3)
    repaired, moved = keep_valid(uv, faces, loops, _glb)
    assert moved == 0
    assert repaired is uv


def test_obj_needs_no_repair():
    uv, faces, loops = _square_with_a_sliver(1e-9)
    _repaired, moved = keep_valid(uv, faces, loops, lambda p: read_back_uv(".obj", p))
    assert moved == 0


def test_boundary_vertices_that_round_onto_each_other_are_separated():
    # Two boundary loops (a square frame) whose inner and outer boundary
    # vertices are closer than float32 resolves: rounding makes them touch.
    gap = 1e-9
    outer = np.array([[0.2, 0.2], [0.8, 0.2], [0.8, 0.8], [0.2, 0.8]])
    inner = np.array([[0.5, 0.2 + gap], [0.6, 0.5], [0.5, 0.6], [0.4, 0.5]])
    uv = np.vstack([outer, inner])
    faces = np.array([[0, 1, 4], [1, 5, 4], [1, 2, 5], [2, 6, 5], [2, 3, 6], [3, 7, 6],
                      [3, 0, 7], [0, 4, 7]])
    loops = boundary_loops(faces)
    assert np.all(signed_areas(uv, faces) > 0)
    assert boundary_self_intersections(uv, loops) == 0
    back = _glb(uv)
    assert np.any(signed_areas(back, faces) <= 0) or boundary_self_intersections(back, loops)
    repaired, moved = keep_valid(uv, faces, loops, _glb)
    back = _glb(repaired)
    assert moved >= 1
    assert np.all(signed_areas(back, faces) > 0)
    assert boundary_self_intersections(back, loops) == 0
