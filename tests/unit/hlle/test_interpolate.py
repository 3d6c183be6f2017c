"""The extension's first guess (hlle_uv.hlle.extension.affine_guess)."""

import numpy as np

from hlle_uv import synthetic
from hlle_uv.geometry import measures
from hlle_uv.hlle import extension as interpolate
from hlle_uv.hlle import sampling


def _guess(vertices, faces, values, n_samples=300):
    sample = sampling.geodesic_sample(vertices, faces, n_samples=n_samples)
    normals = measures.vertex_normals(vertices, faces)
    guess = interpolate.affine_guess(vertices, normals, sample.vertices, sample.cell,
                                     sample.adjacency)
    return guess(values[sample.vertices]), values[sample.vertices][sample.cell]


def _median_edge(vertices, faces):
    return float(np.median(np.linalg.norm(vertices[faces[:, 1]] - vertices[faces[:, 0]], axis=1)))


def test_affine_values_on_a_plane_are_reproduced_exactly():
    _vertices, faces, truth = synthetic.strip(aspect=2.0)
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


def _masked_system(seed=3, n=400):
    rng = np.random.default_rng(seed)
    import scipy.sparse as sp

    a = sp.random(n, n, density=0.02, random_state=rng)
    h = (a @ a.T + sp.identity(n) * 0.5).tocsr()
    rows = np.sort(rng.choice(n, size=int(0.8 * n), replace=False))
    return h, rows, rng.standard_normal(len(rows)), rng.standard_normal(len(rows))


def _compiled_cg(h, rows, b, x0, rtol, max_iter):
    return interpolate._masked_conjugate_gradient(
        h.indptr, h.indices, h.data, rows, b.copy(), x0.copy(), h.diagonal()[rows],
        rtol, max_iter, np.zeros(h.shape[0]))


def test_masked_conjugate_gradient_is_scipys_cg_on_the_rows():
    """The compiled extension solve iterates as scipy's Jacobi-preconditioned
    cg on H[rows][:, rows]: the same iterate after each number of steps, and
    the same stopping step for a relative residual."""
    import scipy.sparse.linalg as spla

    h, rows, b, x0 = _masked_system()
    block = h[rows][:, rows]
    jacobi = spla.LinearOperator(block.shape, matvec=lambda v: v / block.diagonal())
    for steps in (1, 5, 30):
        ours, converged = _compiled_cg(h, rows, b, x0, 1e-14, steps)
        theirs, info = spla.cg(block, b, x0=x0, M=jacobi, rtol=1e-14, maxiter=steps)
        assert not converged and info == steps
        assert np.abs(ours - theirs).max() <= 1e-9 * np.abs(theirs).max()
    counted = []
    theirs, info = spla.cg(block, b, x0=x0, M=jacobi, rtol=1e-6, maxiter=1000,
                           callback=lambda x: counted.append(1))
    assert info == 0
    assert not _compiled_cg(h, rows, b, x0, 1e-6, len(counted) - 1)[1]
    ours, converged = _compiled_cg(h, rows, b, x0, 1e-6, len(counted))
    assert converged and np.abs(ours - theirs).max() <= 1e-8 * np.abs(theirs).max()
    # A zero right-hand side is solved by zero, whatever the start.
    zero, converged = _compiled_cg(h, rows, 0 * b, x0, 1e-6, 10)
    assert converged and not zero.any()


def test_extension_that_does_not_converge_is_a_solver_error(monkeypatch):
    import pytest

    from hlle_uv import tolerances
    from hlle_uv.errors import SolverError

    h, rows, _, _ = _masked_system()
    fixed = np.setdiff1d(np.arange(h.shape[0]), rows)
    monkeypatch.setattr(tolerances, "DIRECT_EXTENSION_LIMIT", 0)
    monkeypatch.setattr(tolerances, "EXTENSION_CG_MAX_ITER", 2)
    extend = interpolate.hessian_extender(h, fixed)
    with pytest.raises(SolverError, match="did not converge in 2 iterations"):
        extend(np.random.default_rng(0).standard_normal((len(fixed), 2)))
