"""The extension's first guess (hlle_uv.interpolate.affine_guess)."""

import numpy as np

from hlle_uv import interpolate, sampling, synthetic, topology


def _guess(vertices, faces, values, n_samples=300):
    sample = sampling.geodesic_sample(vertices, faces, n_samples=n_samples)
    normals = topology.vertex_normals(vertices, faces)
    guess = interpolate.affine_guess(vertices, normals, sample.vertices, sample.cell,
                                     sample.adjacency)
    return guess(values[sample.vertices]), values[sample.vertices][sample.cell]


def _median_edge(vertices, faces):
    return float(np.median(np.linalg.norm(vertices[faces[:, 1]] - vertices[faces[:, 0]], axis=1)))


def test_affine_values_on_a_plane_are_reproduced_exactly():
    vertices, faces, truth = synthetic.strip(aspect=2.0)
    rotation = np.array([[np.cos(0.7), -np.sin(0.7)], [np.sin(0.7), np.cos(0.7)]])
    # Any affine map of the plane's coordinates, tilted plane included.
    tilt = np.c_[truth, 0.3 * truth[:, 0] - 0.2 * truth[:, 1]]
    values = 2.5 * truth @ rotation + [3.0, -1.0]
    guess, _ = _guess(tilt, faces, values)
    assert np.abs(guess - values).max() <= 1e-9 * np.abs(values).max()


def test_guess_on_a_developable_surface_is_far_closer_than_the_cell_values():
    vertices, faces, truth = synthetic.swiss_roll_with_hole()
    guess, cell_values = _guess(vertices, faces, truth)
    edge = _median_edge(vertices, faces)
    assert np.abs(cell_values - truth).max() >= edge
    assert np.abs(guess - truth).max() <= 0.1 * edge
