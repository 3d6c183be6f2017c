"""SymmetricFactor: the same solutions from either backend, and the fallback."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from hlle_uv.linalg import SymmetricFactor


def _grid_laplacian(side, shift):
    """A 2D grid Laplacian plus ``shift`` I: sparse, symmetric, definite for shift > 0."""
    one = sp.diags([-np.ones(side - 1), 2 * np.ones(side), -np.ones(side - 1)], [-1, 0, 1])
    eye = sp.identity(side)
    return (sp.kron(one, eye) + sp.kron(eye, one) + shift * sp.identity(side * side)).tocsc()


@pytest.mark.parametrize("concurrent", [False, True])
def test_solves_match_a_direct_solve(concurrent):
    a = _grid_laplacian(30, 0.1)
    rng = np.random.default_rng(1)
    b = rng.normal(size=(a.shape[0], 2))
    factor = SymmetricFactor(sp.triu(a), concurrent=concurrent)
    assert factor.backend == ("qdldl" if concurrent else "cholmod")
    expected = spla.spsolve(a, b)
    np.testing.assert_allclose(factor.solve(b), expected, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(factor.solve(b[:, 0]), expected[:, 0], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("concurrent", [False, True])
def test_update_refactorizes_with_the_new_values(concurrent):
    a = _grid_laplacian(20, 0.5)
    b = np.arange(a.shape[0], dtype=np.float64)
    factor = SymmetricFactor(sp.triu(a), concurrent=concurrent)
    first = factor.solve(b)
    changed = a.copy()
    changed.data *= 4.0
    factor.update(sp.triu(changed))
    np.testing.assert_allclose(factor.solve(b), first / 4.0, rtol=1e-9)


def test_an_indefinite_matrix_falls_back_to_ldlt_and_stays_there():
    a = _grid_laplacian(12, -1.3)  # eigenvalues of both signs, none zero
    b = np.ones(a.shape[0])
    factor = SymmetricFactor(sp.triu(a))
    assert factor.backend == "qdldl"
    np.testing.assert_allclose(a @ factor.solve(b), b, atol=1e-8)
    definite = _grid_laplacian(12, 0.5)
    factor.update(sp.triu(definite))
    assert factor.backend == "qdldl"
    np.testing.assert_allclose(definite @ factor.solve(b), b, atol=1e-10)


def test_a_definite_pattern_that_turns_indefinite_falls_back():
    b = np.ones(144)
    factor = SymmetricFactor(sp.triu(_grid_laplacian(12, 0.5)))
    assert factor.backend == "cholmod"
    indefinite = _grid_laplacian(12, -1.3)
    factor.update(sp.triu(indefinite))
    assert factor.backend == "qdldl"
    np.testing.assert_allclose(indefinite @ factor.solve(b), b, atol=1e-8)
