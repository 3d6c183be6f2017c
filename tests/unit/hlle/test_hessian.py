"""Null-space facts of the Hessian energy and of its neighbourhoods."""

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.spatial import Delaunay

from hlle_uv.geometry import measures, topology
from hlle_uv.hlle import estimators, hessian, neighbourhoods


def _planar_patch(n=400, seed=0):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-1, 1, (n, 2))
    faces = Delaunay(xy).simplices
    # A rotated, shifted plane in 3D: its flat coordinates are x and y.
    rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    vertices = np.c_[xy, np.zeros(n)] @ rot.T + [3.0, -1.0, 2.0]
    return vertices, faces, xy


@pytest.mark.parametrize("use_normals", [False, True])
@pytest.mark.parametrize("degree", [2, 3])
def test_null_space_contains_constant_and_linear(use_normals, degree):
    vertices, faces, xy = _planar_patch()
    adjacency = topology.vertex_adjacency(faces, len(vertices))
    hoods = neighbourhoods.ring_neighbourhoods(adjacency, min_size=12 if degree == 3 else 7)
    normals = measures.vertex_normals(vertices, faces) if use_normals else None
    h = hessian.hessian_energy(vertices, hoods, normals=normals, degree=degree)
    scale = abs(h).max()
    for f in (np.ones(len(xy)), xy[:, 0], xy[:, 1], 2 * xy[:, 0] - 3 * xy[:, 1] + 5):
        assert np.abs(h @ f).max() <= 1e-9 * scale * np.abs(f).max()
    # A quadratic function is *not* in the null space.
    q = xy[:, 0] ** 2 + xy[:, 0] * xy[:, 1]
    assert q @ h @ q > 1e-3 * scale * (q @ q) / len(q)


def test_three_smallest_eigenvectors_span_constant_and_coordinates():
    vertices, faces, xy = _planar_patch(n=900, seed=1)
    adjacency = topology.vertex_adjacency(faces, len(vertices))
    h = hessian.hessian_energy(vertices, neighbourhoods.ring_neighbourhoods(adjacency))
    coords, evals = hessian.flat_coordinates(h)
    assert np.all(np.abs(evals) < 1e-9 * abs(h).max())
    # The flat coordinates are a linear image of the embedding (and back).
    basis = np.c_[np.ones(len(xy)), coords]
    fit, *_ = np.linalg.lstsq(basis, xy, rcond=None)
    assert np.abs(basis @ fit - xy).max() < 1e-8
    assert np.allclose(coords.mean(axis=0), 0, atol=1e-10)


def test_energy_is_symmetric_psd_and_scale_free():
    vertices, faces, _ = _planar_patch(n=300, seed=2)
    vertices = vertices + 0.05 * np.sin(3 * vertices)  # curved
    adjacency = topology.vertex_adjacency(faces, len(vertices))
    hoods = neighbourhoods.ring_neighbourhoods(adjacency)
    h = hessian.hessian_energy(vertices, hoods)
    assert abs(h - h.T).max() < 1e-12
    assert np.linalg.eigvalsh(h.toarray()).min() > -1e-10
    h_scaled = hessian.hessian_energy(vertices * 1e3, hoods)
    assert abs(h - h_scaled).max() < 1e-8 * abs(h).max()


def test_neighbourhoods_contain_centre_and_grow_at_boundary():
    vertices, faces, _ = _planar_patch(n=300, seed=3)
    adjacency = topology.vertex_adjacency(faces, len(vertices))
    boundary = np.unique(topology.boundary_edges(faces))
    mask = np.zeros(len(vertices), dtype=bool)
    mask[boundary] = True
    hoods = neighbourhoods.ring_neighbourhoods(adjacency, min_size=7, boundary=mask)
    for i in range(len(vertices)):
        row = hoods.indices[hoods.indptr[i]:hoods.indptr[i + 1]]
        assert i in row
        assert len(np.unique(row)) == len(row)
        assert len(row) >= 7
    one_ring = (sp.csr_matrix(adjacency) + sp.identity(len(vertices))).tocsr()
    grown = hoods.sizes[boundary] > np.diff(one_ring.indptr)[boundary]
    assert grown.all()


def test_low_valence_vertices_take_their_nearest_second_ring():
    vertices, faces, xy = _planar_patch(n=400, seed=4)
    n = len(vertices)
    adjacency = topology.vertex_adjacency(faces, n)
    mask = np.zeros(n, dtype=bool)
    mask[np.unique(topology.boundary_edges(faces))] = True
    full = neighbourhoods.ring_neighbourhoods(adjacency, min_size=7, boundary=mask)
    filled = neighbourhoods.ring_neighbourhoods(adjacency, min_size=7, boundary=mask,
                                                points=vertices, fill=9)
    one_ring = (sp.csr_matrix(adjacency, dtype=bool) + sp.identity(n, dtype=bool)).tocsr()
    ring_sizes = np.diff(one_ring.indptr)
    low = (ring_sizes < 7) & ~mask
    assert low.sum() > 10
    for i in np.flatnonzero(low):
        row = filled.indices[filled.indptr[i]:filled.indptr[i + 1]]
        ring = one_ring.indices[one_ring.indptr[i]:one_ring.indptr[i + 1]]
        second = full.indices[full.indptr[i]:full.indptr[i + 1]]
        assert len(row) == 9 and set(ring) <= set(row) and set(row) <= set(second)
        # The added points are the second ring's nearest to the centre.
        added = np.setdiff1d(row, ring)
        rest = np.setdiff1d(second, row)
        d = np.linalg.norm(vertices - vertices[i], axis=1)
        assert d[added].max() <= d[rest].min()
    # Boundary vertices and regular ones are as without fill.
    other = ~low
    assert np.array_equal(filled.sizes[other], full.sizes[other])
    # Still an exact null space for affine functions.
    h = hessian.hessian_energy(vertices, filled)
    for f in (np.ones(n), xy[:, 0], 2 * xy[:, 0] - 3 * xy[:, 1] + 5):
        assert np.abs(h @ f).max() <= 1e-9 * abs(h).max() * np.abs(f).max()


@pytest.mark.parametrize("degree", [2, 3])
def test_energy_is_symmetric_to_the_bit_and_independent_of_chunking(monkeypatch, degree):
    # H = AᵀA needs no symmetrization only because the product adds the
    # same terms in the same order for (i, j) and (j, i); and the stacked
    # fits must not depend on how the neighbourhoods are batched.
    vertices, faces, _ = _planar_patch(n=600, seed=3)
    vertices = vertices + 0.05 * np.sin(3 * vertices[:, [1, 2, 0]])  # curved, irregular
    adjacency = topology.vertex_adjacency(faces, len(vertices))
    normals = measures.vertex_normals(vertices, faces)
    hoods = neighbourhoods.ring_neighbourhoods(adjacency, min_size=12 if degree == 3 else 7)
    h = hessian.hessian_energy(vertices, hoods, normals=normals, degree=degree)
    assert (h != h.T).nnz == 0
    monkeypatch.setattr(neighbourhoods, "_CHUNK", 5)
    small = hessian.hessian_energy(vertices, hoods, normals=normals, degree=degree)
    for name in ("indptr", "indices", "data"):
        assert np.array_equal(getattr(h, name), getattr(small, name))
    monkeypatch.undo()
    rows = np.arange(len(vertices))
    full = estimators.fit_conditioning(vertices, hoods, rows, normals=normals)
    monkeypatch.setattr(neighbourhoods, "_CHUNK", 5)
    assert np.array_equal(full, estimators.fit_conditioning(vertices, hoods, rows, normals=normals))


def test_poor_fits_agrees_with_the_conditioning_at_any_threshold(monkeypatch):
    """The Cholesky certificate only skips eigenvalues, never changes an answer."""
    from hlle_uv import synthetic, tolerances

    vertices, faces, _ = synthetic.bent_strip_with_holes(n=1500)
    normals = measures.vertex_normals(vertices, faces)
    hoods = neighbourhoods.ring_neighbourhoods(topology.vertex_adjacency(faces, len(vertices)))
    rows = np.arange(len(vertices))
    ratio = estimators.fit_conditioning(vertices, hoods, rows, normals=normals)
    exact_rows = []
    original = estimators._ratio

    def counted(gram):
        exact_rows.append(len(gram))
        return original(gram)

    monkeypatch.setattr(estimators, "_ratio", counted)
    # The tolerance itself, then thresholds in the thick of the ratios,
    # some equal to a neighbourhood's own ratio (not below it: not poor).
    for threshold in [tolerances.MIN_FIT_CONDITIONING, *np.quantile(ratio, [0.01, 0.3, 0.5, 0.9]),
                      *np.sort(ratio)[[5, len(ratio) // 2]]]:
        exact_rows.clear()
        poor = estimators.poor_fits(vertices, hoods, rows, threshold, normals=normals)
        assert np.array_equal(poor, ratio < threshold)
        if threshold == tolerances.MIN_FIT_CONDITIONING:
            assert sum(exact_rows) < 0.2 * len(rows)  # the certificate clears most
        else:
            assert sum(exact_rows) > 0  # and leaves the close calls to eigvalsh


def test_tangent_cache_gives_the_same_energy_and_recomputes_changed_neighbourhoods(monkeypatch):
    """The conditioning test's tangent coordinates serve the energy bit for
    bit, computed again only where a neighbourhood grew or changed."""
    from hlle_uv import synthetic, tolerances

    vertices, faces, _ = synthetic.bent_strip_with_holes(n=3000)
    normals = measures.vertex_normals(vertices, faces)
    adjacency = topology.vertex_adjacency(faces, len(vertices))
    boundary = np.zeros(len(vertices), dtype=bool)
    boundary[topology.boundary_edges(faces)[:, 0]] = True
    computed = []
    original = neighbourhoods.tangent_coordinates

    def counted(points, centres, idx, normals, unbend=False):
        computed.append(len(centres))
        return original(points, centres, idx, normals, unbend)

    monkeypatch.setattr(neighbourhoods, "tangent_coordinates", counted)

    def energy(tangents):
        def poor(hoods, rows):
            return estimators.poor_fits(vertices, hoods, rows, tolerances.MIN_FIT_CONDITIONING,
                                        normals=normals, tangents=tangents)
        hoods = neighbourhoods.ring_neighbourhoods(adjacency, needs_growth=poor, boundary=boundary,
                                                   points=vertices,
                                                   fill=tolerances.LOW_VALENCE_FILL)
        computed.clear()
        return hessian.hessian_energy(vertices, hoods, normals=normals, tangents=tangents), hoods

    plain, hoods = energy(None)
    assert sum(computed) == len(vertices)
    cached, same_hoods = energy(neighbourhoods.TangentCache(len(vertices)))
    assert np.array_equal(hoods.indices, same_hoods.indices)
    for name in ("indptr", "indices", "data"):
        assert np.array_equal(getattr(plain, name), getattr(cached, name))
    # Only the grown neighbourhoods (the boundary at least) were computed again.
    assert 0 < np.count_nonzero(boundary) <= sum(computed) < len(vertices) // 2

    # Same size, other members: computed afresh, not taken from the cache.
    cache = neighbourhoods.TangentCache(len(vertices))
    centres = np.flatnonzero(hoods.sizes == 7)[:50]
    idx = hoods.members(centres, 7)
    cache.reserve(idx.size)
    first = cache.coordinates(vertices, centres, idx, normals)
    moved = idx.copy()
    moved[::2, -1] = moved[::2, 0]  # every other neighbourhood loses a point
    computed.clear()
    again = cache.coordinates(vertices, centres, moved, normals)
    assert sum(computed) == 25
    assert np.array_equal(again[1::2], first[1::2])
    assert np.array_equal(again, original(vertices, centres, moved, normals))


@pytest.mark.parametrize("shape", [(1, 7), (300, 7), (41, 12)])
def test_offsets_in_frame_are_the_einsum(shape):
    rng = np.random.default_rng(3)
    rel = rng.normal(size=shape + (3,))
    frame = rng.normal(size=(shape[0], 2, 3))
    ours = neighbourhoods._in_frame(rel, frame)
    assert ours.shape == shape + (2,)
    # The einsum's own rounding (bit for bit where this was measured).
    np.testing.assert_allclose(ours, np.einsum("gkd,gcd->gkc", rel, frame), rtol=1e-14, atol=1e-15)


def test_row_scatter_copies_rows_with_empty_ones_and_any_order():
    rng = np.random.default_rng(5)
    for trial in range(100):
        n = int(rng.integers(1, 40))
        lengths = rng.integers(0, 5, n)
        lengths[rng.random(n) < 0.3] = 0
        src_indptr = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        src_indices = rng.integers(0, 1000, src_indptr[-1])
        src_rows = rng.choice(n, int(rng.integers(1, n + 1)), replace=False)
        dst_rows = rng.permutation(len(src_rows))
        dst_lengths = np.zeros(len(src_rows), dtype=np.int64)
        dst_lengths[dst_rows] = lengths[src_rows]
        dst_indptr = np.concatenate([[0], np.cumsum(dst_lengths)]).astype(np.int64)
        dst = np.full(dst_indptr[-1], -1)
        neighbourhoods._scatter_rows(dst, dst_indptr, dst_rows, src_indptr, src_indices, src_rows)
        for d, s in zip(dst_rows, src_rows):
            assert np.array_equal(dst[dst_indptr[d]:dst_indptr[d + 1]],
                                  src_indices[src_indptr[s]:src_indptr[s + 1]])
        assert not np.any(dst == -1)


def _numpy_frame_coordinates(points, centres, idx, normals):
    # A numpy reference of the compiled loop.
    rel = points[idx] - points[centres][:, None, :]
    t = neighbourhoods._in_frame(rel, neighbourhoods.tangent_frames(normals[centres]))
    scale = np.sqrt(np.mean(np.sum(t * t, axis=2), axis=1))
    scale[scale == 0] = 1.0
    return t / scale[:, None, None]


@pytest.mark.parametrize("k", [3, 6, 7, 8, 9, 15, 16, 17, 31, 64, 127, 128, 129])
def test_compiled_tangent_coordinates_are_numpys_to_the_bit(k):
    """Also the mean's pairwise summation (numpy's blocks of 8), which decides
    the last bit of the scale; a neighbourhood of coincident points keeps
    scale 1."""
    rng = np.random.default_rng(k)
    n, g = 3000, 200
    points = rng.normal(size=(n, 3)) * rng.uniform(0.01, 100, size=(n, 1))
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    centres = rng.integers(0, n, g)
    idx = rng.integers(0, n, (g, k))
    idx[:, 0] = centres
    idx[0] = centres[0]
    ours = neighbourhoods.tangent_coordinates(points, centres, idx, normals)
    assert np.array_equal(ours, _numpy_frame_coordinates(points, centres, idx, normals))
    assert not ours[0].any()


def _numpy_quadratic_directions(t):
    # A numpy reference: modified Gram-Schmidt over (k, g) columns.
    u, v = np.ascontiguousarray(t[..., 0].T), np.ascontiguousarray(t[..., 1].T)
    basis = []
    for col in (np.ones_like(u), u.copy(), v.copy(), u * u, u * v, v * v):
        for q in basis:
            dot = q[0] * col[0]
            for i in range(1, len(q)):
                dot += q[i] * col[i]
            col -= dot * q
        dot = col[0] * col[0]
        for i in range(1, len(col)):
            dot += col[i] * col[i]
        col /= np.sqrt(dot)
        basis.append(col)
    return np.stack(basis[3:]).transpose(2, 0, 1)


@pytest.mark.parametrize("k", [6, 7, 12, 30])
def test_compiled_gram_schmidt_is_the_numpy_one_to_the_bit(k):
    rng = np.random.default_rng(k)
    t = rng.normal(size=(500, k, 2))
    out = np.empty((500, 3, k))
    estimators._quadratic_directions(t, out)
    assert np.array_equal(out, _numpy_quadratic_directions(t))
    # Orthonormal rows, orthogonal to the affine functions 1, u, v.
    gram = np.einsum("gik,gjk->gij", out, out)
    assert np.abs(gram - np.eye(3)).max() < 1e-10
    affine = np.concatenate([np.ones((500, k, 1)), t], axis=2)
    assert np.abs(np.einsum("gik,gkj->gij", out, affine)).max() < 1e-10


def test_vertex_normals_add_the_face_normals_corner_by_corner():
    """np.add.at's order, to the bit; a vertex whose normals cancel or that
    no face uses gets the unit z axis."""
    rng = np.random.default_rng(8)
    vertices = rng.normal(size=(400, 3))
    faces = rng.integers(0, 399, (1500, 3))  # vertex 399 is in no face
    faces = np.r_[faces, [[10, 11, 12], [10, 12, 11]]]  # opposite twins...
    faces = faces[~np.isin(faces, [10, 11, 12]).any(axis=1) | (np.arange(len(faces)) >= 1500)]
    fn = measures.face_normals(vertices, faces)
    total = np.zeros((len(vertices), 3))
    for k in range(3):
        np.add.at(total, faces[:, k], fn)
    length = np.linalg.norm(total, axis=1)
    expected = total / np.where(length == 0, 1.0, length)[:, None]
    expected[length == 0] = (0.0, 0.0, 1.0)
    ours = measures.vertex_normals(vertices, faces)
    assert np.array_equal(ours, expected)
    # ...whose normals cancel at 10, 11 and 12.
    assert np.array_equal(ours[[10, 11, 12, 399]], np.tile([0.0, 0.0, 1.0], (4, 1)))
