"""The Newton system's pattern: extending the mesh's by the scaffold's blocks
gives the matrix a pattern of all the blocks at once gives."""

import numpy as np

from hlle_uv.refine.newton import NewtonSystem, Pattern


def test_an_extended_pattern_assembles_the_same_matrix():
    rng = np.random.default_rng(0)
    n = 400
    size = 2 * n + 1
    mesh = NewtonSystem._local(rng.integers(0, n, size=(900, 3)))
    scaffold = NewtonSystem._local(rng.integers(0, n + 1, size=(120, 3)))
    scaffold[scaffold >= 2 * n] = 2 * n
    take = np.arange(36).reshape(6, 6)
    whole = Pattern(np.vstack([mesh, scaffold]), size, take)
    base = Pattern(mesh, size, take)
    extended = base.extended(scaffold)
    blocks = rng.normal(size=(len(mesh) + len(scaffold), 36))
    diagonal = rng.normal(size=size)
    a = whole.matrix(blocks, diagonal)
    b = extended.matrix(blocks, diagonal)
    assert whole.nnz == extended.nnz > base.nnz
    np.testing.assert_array_equal(a.indptr, b.indptr)
    np.testing.assert_array_equal(a.indices, b.indices)
    np.testing.assert_allclose(a.data, b.data, rtol=1e-15, atol=1e-15)
    # A second extension starts from the mesh's pattern again.
    again = base.extended(scaffold[:10])
    c = again.matrix(blocks[:len(mesh) + 10], diagonal)
    d = Pattern(np.vstack([mesh, scaffold[:10]]), size, take).matrix(
        blocks[:len(mesh) + 10], diagonal)
    np.testing.assert_allclose(c.toarray(), d.toarray(), rtol=1e-15, atol=1e-15)
