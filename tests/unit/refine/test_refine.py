"""The refinement stage: energies, the flip-safe step, untangling, real scans."""

import numpy as np
import pytest

import hlle_uv
from hlle_uv import formats as io
from hlle_uv import synthetic, tolerances
from hlle_uv._native import kernels
from hlle_uv.execution import Executor
from hlle_uv.geometry import crossings, topology
from hlle_uv.metrics import distortion as metrics
from hlle_uv.optim import lbfgs
from hlle_uv.refine import polish, preconditioner, reference, tutte, untangle
from hlle_uv.refine import stage as refine


def _jacobian(uv, ref):
    """Entries ``(j00, j01, j10, j11)`` of every triangle's Jacobian, as whole arrays."""
    f = ref.faces
    u1, u2 = uv[f[:, 1]] - uv[f[:, 0]], uv[f[:, 2]] - uv[f[:, 0]]
    b00, b01, b10, b11 = ref.inverse_edges
    return (u1[:, 0] * b00 + u2[:, 0] * b10, u1[:, 0] * b01 + u2[:, 0] * b11,
            u1[:, 1] * b00 + u2[:, 1] * b10, u1[:, 1] * b01 + u2[:, 1] * b11)


def _det(j00, j01, j10, j11):
    return j00 * j11 - j01 * j10


def _scatter(ref, g00, g01, g10, g11):
    """Vertex gradient (n, 2) from per-triangle dF/dJ entries, as whole arrays."""
    b00, b01, b10, b11 = ref.inverse_edges
    col0 = np.stack([g00 * b00 + g01 * b01, g10 * b00 + g11 * b01], axis=1)
    col1 = np.stack([g00 * b10 + g01 * b11, g10 * b10 + g11 * b11], axis=1)
    out = np.zeros((int(ref.faces.max()) + 1, 2))
    np.add.at(out, ref.faces[:, 1], col0)
    np.add.at(out, ref.faces[:, 2], col1)
    np.add.at(out, ref.faces[:, 0], -col0 - col1)
    return out


@pytest.fixture(scope="module")
def strip():
    return synthetic.strip(n=600)


def _finite_difference(fun, x, rng, h=1e-6):
    d = rng.normal(size=x.shape)
    _f, g = fun(x)
    numeric = (fun(x + h * d)[0] - fun(x - h * d)[0]) / (2 * h)
    return numeric, float(np.sum(g * d))


def test_energy_gradients_match_finite_differences(strip):
    vertices, faces, truth = strip
    ref = reference.reference_shapes(vertices, faces)
    rng = np.random.default_rng(0)
    x = truth * 1.1 + 0.002 * rng.normal(size=truth.shape)
    for fun in (lambda z: reference.untangle_energy(z, ref, 0.05), lambda z: reference.stretch_energy(z, ref)):
        numeric, analytic = _finite_difference(fun, x, rng)
        assert analytic == pytest.approx(numeric, rel=1e-5)
    # The foldover-free energy is finite and smooth on inverted triangles too.
    mirrored = x * [-1.0, 1.0]
    numeric, analytic = _finite_difference(lambda z: reference.untangle_energy(z, ref, 0.05), mirrored, rng)
    assert np.isfinite(numeric) and analytic == pytest.approx(numeric, rel=1e-5)
    assert reference.stretch_energy(mirrored, ref)[0] == np.inf


def test_stretch_energy_is_stretch_l2_squared(strip):
    vertices, faces, truth = strip
    ref = reference.reference_shapes(vertices, faces)
    x = truth @ np.array([[1.3, 0.2], [0.0, 0.8]])
    energy, _ = reference.stretch_energy(x, ref)
    measured = metrics.distortion_metrics(vertices, faces, x)["stretch_l2"]
    assert np.sqrt(energy) == pytest.approx(measured, rel=1e-9)
    # Scale invariant, like the metric.
    assert reference.stretch_energy(x * 7.0, ref)[0] == pytest.approx(energy, rel=1e-12)


def test_max_safe_step_stops_before_the_first_collapse(strip):
    vertices, faces, truth = strip
    ref = reference.reference_shapes(vertices, faces)
    rng = np.random.default_rng(1)
    direction = rng.normal(size=truth.shape)
    t = reference.max_safe_step(truth, direction, ref)
    assert 0 < t < np.inf

    def min_area(step):
        uv = truth + step * direction
        a, b, c = uv[faces[:, 0]], uv[faces[:, 1]], uv[faces[:, 2]]
        return np.min((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])

    assert min_area(0.999 * t) > 0
    assert min_area(1.001 * t) < 0


def test_max_safe_step_is_the_first_collapse_and_skips_zero_area_triangles(strip):
    vertices, faces, truth = strip
    rng = np.random.default_rng(1)
    direction = rng.normal(size=truth.shape)
    ref = reference.reference_shapes(vertices, faces)
    whole = reference.max_safe_step(truth, direction, ref)
    # Against the signed areas' quadratics solved with numpy's roots.
    (a, b, c), (p, q, r) = (truth[faces[:, k]] for k in range(3)), (direction[faces[:, k]] for k in range(3))
    cross = lambda x, y: x[:, 0] * y[:, 1] - x[:, 1] * y[:, 0]
    quadratic = np.stack([cross(q - p, r - p), cross(b - a, r - p) + cross(q - p, c - a),
                          cross(b - a, c - a)], axis=1)
    roots = np.concatenate([np.roots(row) for row in quadratic])
    real = roots[np.isreal(roots)].real
    assert whole == pytest.approx(real[real > 0].min(), rel=1e-9)
    # The triangle that collapses first, given no 3D area, no longer counts.
    collapse = np.argmin([reference.max_safe_step(truth, direction, reference.Reference(
        faces[[k]], ref.inverse_edges[:, [k]], ref.area[[k]])) for k in range(len(faces))])
    area = ref.area.copy()
    area[collapse] = 0.0
    later = reference.max_safe_step(truth, direction, reference.Reference(
        ref.faces, ref.inverse_edges, area))
    assert later > whole


def test_frames_and_cotangents_match_the_vector_formulas():
    vertices, faces, _ = synthetic.strip(n=300)
    faces = np.vstack([faces, [[faces[0, 0], faces[0, 1], faces[0, 1]]]])  # a zero-area triangle
    v = vertices[faces]
    cot = np.stack([np.einsum("ij,ij->i", v[:, (k + 1) % 3] - v[:, k], v[:, (k + 2) % 3] - v[:, k])
                    / np.maximum(np.linalg.norm(np.cross(v[:, (k + 1) % 3] - v[:, k],
                                                         v[:, (k + 2) % 3] - v[:, k]), axis=1), 1e-300)
                    for k in range(3)], axis=1)
    np.testing.assert_allclose(preconditioner._cotangents(vertices, faces), cot, rtol=1e-12)
    ref = reference.reference_shapes(vertices, faces)
    e1, e2 = v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]
    assert ref.area[-1] == 0.0
    np.testing.assert_allclose(ref.area, 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1), rtol=1e-12)
    # B = E⁻¹ maps the 3D edges, in the frame, to the unit edges: |E b| = |e|.
    b00, b01, b10, b11 = ref.inverse_edges[:, :-1]
    det = b00 * b11 - b01 * b10
    np.testing.assert_allclose(np.hypot(b11, b10) / det, np.linalg.norm(e1[:-1], axis=1), rtol=1e-10)
    np.testing.assert_allclose(np.hypot(b01, b00) / det, np.linalg.norm(e2[:-1], axis=1), rtol=1e-10)
    assert np.array_equal(ref.inverse_edges[:, -1], [1.0, 0.0, 0.0, 1.0])


def test_stretch_energy_is_the_whole_array_formula(strip):
    vertices, faces, truth = strip
    ref = reference.reference_shapes(vertices, faces)
    rng = np.random.default_rng(2)
    x = truth * 1.1 + 0.002 * rng.normal(size=truth.shape)
    # Whole arrays, written out: the gradient by the Jacobians' chain rule.
    j00, j01, j10, j11 = _jacobian(x, ref)
    det = j00 * j11 - j01 * j10
    frob = j00 * j00 + j01 * j01 + j10 * j10 + j11 * j11
    w = ref.area / ref.total_area
    q, s = 0.5 * float(np.dot(w, frob / det ** 2)), float(np.dot(w, det))
    a, c = w * s / det ** 2, w * (q - s * frob / det ** 3)
    expected = _scatter(ref, a * j00 + c * j11, a * j01 - c * j10,
                               a * j10 - c * j01, a * j11 + c * j00)
    energy, gradient = reference.stretch_energy(x, ref)
    assert energy == pytest.approx(s * q, rel=1e-13)
    np.testing.assert_allclose(gradient, expected, rtol=1e-10, atol=1e-14 * np.abs(expected).max())
    # Deterministic: the same numbers again, also from the second thread.
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(2) as pool:
        again = list(pool.map(lambda _: reference.stretch_energy(x, ref), range(4)))
    assert all(e == energy and np.array_equal(g, gradient) for e, g in again)
    # One triangle inverted, the last one: no energy.  Zero-area
    # triangles do not count, whatever their image.
    last = len(faces) - 1
    bent = x.copy()
    bent[faces[last, 0]] = x[faces[last, 1]] + 3.0 * (x[faces[last, 1]] - x[faces[last, 0]])
    inverted = np.flatnonzero(_det(*_jacobian(bent, ref)) <= 0)
    assert len(inverted) and reference.stretch_energy(bent, ref) == (np.inf, None)
    area = ref.area.copy()
    area[inverted] = 0.0
    flat = reference.Reference(ref.faces, ref.inverse_edges, area)
    energy, gradient = reference.stretch_energy(bent, flat)
    assert np.isfinite(energy) and np.all(np.isfinite(gradient))


def _two_loop(pairs, g, h):
    """The textbook L-BFGS two-loop recursion with H0 = γ P⁻¹ (pairs oldest first)."""
    q, r, alphas = g.copy(), h.copy(), []
    for s, y, z in reversed(pairs):
        a = np.sum(s * q) / np.sum(s * y)
        alphas.append(a)
        q -= a * y
        r -= a * z
    s, y, z = pairs[-1]
    r *= np.sum(s * y) / np.sum(y * z)
    for (s, y, z), a in zip(pairs, reversed(alphas)):
        b = np.sum(y * r) / np.sum(s * y)
        r += (a - b) * s
    return -r


def test_history_direction_is_the_two_loop_recursion():
    rng = np.random.default_rng(3)
    n, memory = 50, 4
    spd = rng.normal(size=(2 * n, 2 * n))
    spd = spd @ spd.T + 2 * n * np.eye(2 * n)  # a stand-in P
    history = lbfgs.History(memory, 2 * n)
    pairs = []
    for step in range(9):  # the ring wraps at step 4, and is cleared at step 6
        s = rng.normal(size=(n, 2))
        y = s + 0.1 * rng.normal(size=(n, 2))
        z = np.linalg.solve(spd, y.ravel()).reshape(n, 2)
        history.push(s, y, z, float(np.sum(s * y)))
        pairs = (pairs + [(s, y, z)])[-memory:]
        if step == 6:
            history.clear()
            pairs = []
            continue
        g = rng.normal(size=(n, 2))
        h = np.linalg.solve(spd, g.ravel()).reshape(n, 2)
        expected = _two_loop(pairs, g, h)
        np.testing.assert_allclose(history.direction(g, h), expected, rtol=1e-10,
                                   atol=1e-12 * np.abs(expected).max())
    assert len(history) == 2
    empty = lbfgs.History(memory, 2 * n)
    assert np.array_equal(empty.direction(g, h), -h)


def _hessian_of_isotropic(jac, f_a, f_d, f_ad, f_dd):
    """The Hessian in J of f(‖J‖², det J), assembled term by term."""
    grad_a = 2.0 * jac
    grad_d = np.stack([jac[:, 3], -jac[:, 2], -jac[:, 1], jac[:, 0]], axis=1)
    det_hessian = np.zeros((4, 4))
    det_hessian[0, 3] = det_hessian[3, 0] = 1.0
    det_hessian[1, 2] = det_hessian[2, 1] = -1.0
    outer = lambda p, q: p[:, :, None] * q[:, None, :]
    return ((2 * f_a)[:, None, None] * np.eye(4) + f_d[:, None, None] * det_hessian
            + f_ad[:, None, None] * (outer(grad_a, grad_d) + outer(grad_d, grad_a))
            + f_dd[:, None, None] * outer(grad_d, grad_d))


def _coordinate_blocks(jac, derivatives, w):
    """kernels.coordinate_blocks triangle by triangle: uu, vv, (3, m) each."""
    uu, vv = np.zeros((3, len(w))), np.zeros((3, len(w)))
    for t in range(len(w)):
        kernels.coordinate_blocks(*jac[t], *derivatives[:, t], w[t], uu[:, t], vv[:, t])
    return uu, vv


def test_closed_form_projected_blocks_match_eigh():
    rng = np.random.default_rng(3)
    jac = rng.normal(size=(500, 4))
    # Pure similarities, pure reflections and zero: the degenerate bases.
    jac[0], jac[1], jac[2] = [1.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, -1.0], 0.0
    derivs = rng.normal(size=(4, 500))
    w = rng.uniform(0.1, 1.0, 500)
    lam, vec = np.linalg.eigh(_hessian_of_isotropic(jac, *derivs))
    clipped = np.einsum("mij,mj,mkj->mik", vec, np.maximum(lam, 0.0) * w[:, None], vec)
    uu, vv = _coordinate_blocks(jac, derivs, w)
    scale = np.abs(clipped).max()
    for block, rows in ((uu, (0, 1)), (vv, (2, 3))):
        expected = (clipped[:, rows[0], rows[0]], clipped[:, rows[0], rows[1]],
                    clipped[:, rows[1], rows[1]])
        for got, want in zip(block, expected):
            assert np.abs(got - want).max() < 1e-10 * scale


def _blocks(stencils):
    """(2, m, 3, 3) corner blocks from (2, 6, m) stencils: entries (1, 2),
    (2, 0), (0, 1), then the diagonal."""
    blocks = np.empty((2, stencils.shape[2], 3, 3))
    for k, (i, j) in enumerate(((1, 2), (2, 0), (0, 1))):
        blocks[:, :, i, j] = blocks[:, :, j, i] = stencils[:, k]
        blocks[:, :, k, k] = stencils[:, 3 + k]
    return blocks


def test_stretch_blocks_are_the_projected_newton_hessian(strip):
    """Against a dense assembly: per-triangle Hessian of q + μ s by eigh, clipped."""
    vertices, faces, truth = strip
    ref = reference.reference_shapes(vertices, faces)
    rng = np.random.default_rng(4)
    x = truth @ np.array([[1.2, 0.3], [-0.1, 0.9]]) + 0.003 * rng.normal(size=truth.shape)
    stencils = preconditioner.stretch_stencils(x, ref)
    blocks = _blocks(stencils)
    j = np.stack(_jacobian(x, ref), axis=1)
    a, d = np.einsum("mi,mi->m", j, j), j[:, 0] * j[:, 3] - j[:, 1] * j[:, 2]
    w = ref.area / ref.total_area
    mu = 0.5 * np.dot(w, a / d**2) / np.dot(w, d)
    hess = _hessian_of_isotropic(j, 0.5 / d**2, mu - a / d**3, -1.0 / d**3, 3.0 * a / d**4)
    lam, vec = np.linalg.eigh(hess)
    hess = np.einsum("mij,mj,mkj->mik", vec, np.maximum(lam, 0) * w[:, None], vec)
    b00, b01, b10, b11 = ref.inverse_edges
    grad = np.stack([np.stack([-b00 - b10, b00, b10], 1), np.stack([-b01 - b11, b01, b11], 1)], 1)
    for k, rows in enumerate((slice(0, 2), slice(2, 4))):
        expected = np.einsum("mai,mab,mbj->mij", grad, hess[:, rows, rows], grad)
        np.testing.assert_allclose(blocks[k], expected, rtol=1e-9, atol=1e-12 * np.abs(expected).max())
    # The preconditioner built from them solves with their assembled matrices.
    pre = preconditioner.Preconditioner(vertices, faces, ref)
    pre.reweight_stencils(stencils)
    g = rng.normal(size=x.shape)
    out = pre.solve(g)
    n = len(vertices)
    for k in (0, 1):
        dense = np.zeros((n, n))
        for corner_i in range(3):
            for corner_j in range(3):
                np.add.at(dense, (faces[:, corner_i], faces[:, corner_j]), blocks[k][:, corner_i, corner_j])
        dense += 1e-6 * np.diag(dense).mean() * np.eye(n)
        np.testing.assert_allclose(dense @ out[:, k], g[:, k], rtol=1e-6, atol=1e-8 * np.abs(g).max())


def test_symmetric_dirichlet_energy_and_blocks(strip):
    vertices, faces, truth = strip
    ref = reference.reference_shapes(vertices, faces)
    assert reference.symmetric_dirichlet_energy(truth, ref)[0] == pytest.approx(4.0, rel=1e-7)
    rng = np.random.default_rng(6)
    x = truth @ np.array([[1.2, 0.3], [-0.1, 0.9]]) + 0.003 * rng.normal(size=truth.shape)
    numeric, analytic = _finite_difference(lambda z: reference.symmetric_dirichlet_energy(z, ref), x, rng)
    assert analytic == pytest.approx(numeric, rel=1e-5)
    assert reference.symmetric_dirichlet_energy(x * [-1.0, 1.0], ref)[0] == np.inf
    # Blocks: per-triangle Hessian of ‖J‖² + ‖J‖²/det², eigenvalues clipped.
    j = np.stack(_jacobian(x, ref), axis=1)
    a, d = np.einsum("mi,mi->m", j, j), j[:, 0] * j[:, 3] - j[:, 1] * j[:, 2]
    hess = _hessian_of_isotropic(j, 1 + 1 / d**2, -2 * a / d**3, -2 / d**3, 6 * a / d**4)
    lam, vec = np.linalg.eigh(hess)
    w = ref.area / ref.total_area
    hess = np.einsum("mij,mj,mkj->mik", vec, np.maximum(lam, 0) * w[:, None], vec)
    b00, b01, b10, b11 = ref.inverse_edges
    grad = np.stack([np.stack([-b00 - b10, b00, b10], 1), np.stack([-b01 - b11, b01, b11], 1)], 1)
    blocks = _blocks(preconditioner.symmetric_stencils(x, ref))
    for k, rows in enumerate((slice(0, 2), slice(2, 4))):
        expected = np.einsum("mai,mab,mbj->mij", grad, hess[:, rows, rows], grad)
        np.testing.assert_allclose(blocks[k], expected, rtol=1e-9, atol=1e-12 * np.abs(expected).max())


def test_laplacian_preconditioner_keeps_pinned_vertices(strip):
    vertices, faces, _ = strip
    ref = reference.reference_shapes(vertices, faces)
    pinned = np.zeros(len(vertices), dtype=bool)
    pinned[::7] = True
    pre = preconditioner.Preconditioner(vertices, faces, ref, pinned=pinned)
    pre.reweight(np.linspace(1.0, 3.0, len(faces)))
    g = np.random.default_rng(5).normal(size=(len(vertices), 2))
    g[pinned] = 0.0
    out = pre.solve(g)
    assert np.all(out[pinned] == 0.0) and np.abs(out[~pinned]).max() > 0


def _force_multigrid(monkeypatch):
    """The multigrid preconditioner on a small mesh (a few coarse levels)."""
    monkeypatch.setattr(tolerances, "MULTIGRID_MIN_VERTICES", 0)
    monkeypatch.setattr(tolerances, "MULTIGRID_MAX_COARSE", 50)


def _warped_strip():
    """A smooth, flip-free warp of a developable strip's exact flattening: stretch to remove."""
    vertices, faces, truth = synthetic.bent_strip_with_holes(n=1500)
    extent = truth.max(axis=0) - truth.min(axis=0)
    return vertices, faces, truth + 0.08 * extent * np.sin(np.pi * truth[:, ::-1] / extent)


def test_multigrid_preconditioner_is_symmetric_and_follows_the_blocks(strip, monkeypatch):
    """Above MULTIGRID_MIN_VERTICES a solve is one W-cycle: SPD, like the factorization."""
    vertices, faces, truth = strip
    ref = reference.reference_shapes(vertices, faces)
    rng = np.random.default_rng(3)
    x = truth + 0.01 * rng.normal(size=truth.shape)
    blocks = preconditioner.stretch_stencils(x, ref)
    exact = preconditioner.Preconditioner(vertices, faces, ref)
    exact.reweight_stencils(blocks)
    _force_multigrid(monkeypatch)
    cycle = preconditioner.Preconditioner(vertices, faces, ref)
    assert cycle._multigrid
    cycle.reweight_stencils(blocks)
    a, b = rng.normal(size=(2, len(vertices), 2))
    pa, pb = cycle.solve(a), cycle.solve(b)
    assert np.sum(a * pb) == pytest.approx(np.sum(b * pa), rel=1e-9)
    assert np.sum(a * pa) > 0
    # An approximate inverse of the same matrix: close to the exact solve
    # in its own norm, and much closer than no preconditioner at all.
    qa = exact.solve(a)
    cosine = np.sum(pa * qa, axis=0) / np.linalg.norm(pa, axis=0) / np.linalg.norm(qa, axis=0)
    plain = np.sum(a * qa, axis=0) / np.linalg.norm(a, axis=0) / np.linalg.norm(qa, axis=0)
    assert np.all(cosine > 0.9) and np.all(cosine > plain + 0.2)
    # Deterministic: a second hierarchy of the same matrix solves bit for bit alike.
    again = preconditioner.Preconditioner(vertices, faces, ref)
    again.reweight_stencils(blocks)
    assert np.array_equal(again.solve(a), pa)
    # A refresh reuses the first hierarchy's aggregates: same shapes, new numbers.
    coarse = [p.shape for p in cycle._prolongators]
    cycle.reweight_stencils(preconditioner.stretch_stencils(truth, ref))
    assert [p.shape for p in cycle._prolongators] == coarse
    assert not np.allclose(cycle.solve(a), pa)


def test_multigrid_hierarchy_is_pyamgs_bit_for_bit():
    """Built level by level (to skip scipy's slow BSR deduplication), the
    prolongators are those of pyamg's smoothed_aggregation_solver."""
    import pyamg
    import scipy.sparse as sp

    vertices, faces, _ = synthetic.bent_strip_with_holes(n=6000)
    ref = reference.reference_shapes(vertices, faces)
    laplacian = preconditioner.Preconditioner(vertices, faces, ref).exact_laplacian()
    matrix = sp.csr_array(laplacian + 1e-6 * sp.identity(len(vertices), format="csr"))
    ours = preconditioner.Preconditioner._aggregate(None, matrix.copy())
    hierarchy = pyamg.smoothed_aggregation_solver(
        matrix.copy(), symmetry="symmetric", max_coarse=tolerances.MULTIGRID_MAX_COARSE,
        smooth=("jacobi", {"omega": 4.0 / 3.0, "weighting": "local"}))
    theirs = [sp.csr_array(level.P) for level in hierarchy.levels[:-1]]
    assert len(ours) == len(theirs) >= 2  # a coarse level is BSR in pyamg
    for a, b in zip(ours, theirs):
        assert a.shape == b.shape
        for name in ("indptr", "indices", "data"):
            assert np.array_equal(getattr(a, name), getattr(b, name))


def _strip_hierarchy():
    """A smoothed-aggregation hierarchy of a 6k-vertex strip's shifted
    Laplacian: its levels' matrices (finest first), prolongators and
    restrictions."""
    import scipy.sparse as sp

    vertices, faces, _ = synthetic.bent_strip_with_holes(n=6000)
    ref = reference.reference_shapes(vertices, faces)
    laplacian = preconditioner.Preconditioner(vertices, faces, ref).exact_laplacian()
    matrix = sp.csr_array(laplacian + 1e-3 * sp.identity(len(vertices), format="csr"))
    prolongators = preconditioner.Preconditioner._aggregate(None, matrix.copy())
    restrictions = [p.T.tocsr() for p in prolongators]
    matrices = [matrix]
    for p, r in zip(prolongators, restrictions):
        matrices.append(sp.csr_array(r @ matrices[-1] @ p))
    return matrices, prolongators, restrictions


def test_w_cycle_is_pyamgs_preconditioner_bit_for_bit():
    """The compiled W-cycle gives the numbers of pyamg's MultilevelSolver
    preconditioner on the same levels (symmetric Gauss-Seidel, pinv)."""
    import scipy.sparse as sp
    from pyamg.multilevel import MultilevelSolver
    from pyamg.relaxation.smoothing import change_smoothers

    matrices, prolongators, restrictions = _strip_hierarchy()
    levels = []
    for a, p, r in zip(matrices, prolongators, restrictions):
        level = MultilevelSolver.Level()
        level.A, level.P, level.R = a, p, r
        levels.append(level)
    levels.append(MultilevelSolver.Level())
    levels[-1].A = matrices[-1]
    hierarchy = MultilevelSolver(levels, coarse_solver="pinv")
    smoother = ("gauss_seidel", {"sweep": "symmetric", "iterations": 1})
    change_smoothers(hierarchy, smoother, smoother)
    theirs = hierarchy.aspreconditioner(cycle="W")
    ours = preconditioner._WCycle(matrices, prolongators, restrictions)
    assert len(matrices) >= 3  # a W-cycle visits the middle level twice
    b = np.random.default_rng(8).normal(size=matrices[0].shape[0])
    assert np.array_equal(ours.solve(b), theirs.matvec(b))
    # One level only: the pseudo-inverse solve.
    small = sp.csr_array(matrices[-1])
    alone = preconditioner._WCycle([small], [], [])
    c = b[:small.shape[0]]
    np.testing.assert_allclose(small @ alone.solve(c), c, rtol=1e-8, atol=1e-10 * np.abs(c).max())


def test_w_cycle_on_two_threads_at_once_gives_each_its_own_numbers():
    """One hierarchy solved from two threads at once (the refinement's two
    coordinates before the first per-coordinate factorization): each call
    has its own scratch, and the coarsest level's callback its own arrays."""
    import threading

    matrices, prolongators, restrictions = _strip_hierarchy()
    cycle = preconditioner._WCycle(matrices, prolongators, restrictions)
    rng = np.random.default_rng(3)
    rhs = [rng.normal(size=matrices[0].shape[0]) for _ in range(2)]
    alone = [cycle.solve(b) for b in rhs]
    for _ in range(5):
        together = [None, None]

        def solve(k, together=together):
            for _ in range(20):
                together[k] = cycle.solve(rhs[k])

        threads = [threading.Thread(target=solve, args=(k,)) for k in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert all(np.array_equal(a, t) for a, t in zip(alone, together))


def test_canonical_flag_only_without_duplicates():
    import scipy.sparse as sp

    clean = sp.csr_array((np.ones(3), np.array([2, 0, 1]), np.array([0, 2, 3])), shape=(2, 3))
    preconditioner._mark_canonical(clean)
    assert clean.has_canonical_format and list(clean.indices) == [0, 2, 1]
    repeated = sp.csr_array((np.ones(3), np.array([1, 1, 0]), np.array([0, 2, 3])), shape=(2, 3))
    preconditioner._mark_canonical(repeated)
    assert not repeated.has_canonical_format
    repeated.sum_duplicates()
    assert repeated.nnz == 2


def test_refinement_with_the_multigrid_preconditioner_reaches_the_same_map(monkeypatch):
    vertices, faces, start = _warped_strip()
    loops = topology.boundary_loops(faces)
    assert metrics.distortion_metrics(vertices, faces, start, boundary_loops=loops)["stretch_l2"] > 1.01
    direct, _ = refine.refine(vertices, faces, start)
    _force_multigrid(monkeypatch)
    cycled, report = refine.refine(vertices, faces, start)
    a = metrics.distortion_metrics(vertices, faces, direct, boundary_loops=loops)
    b = metrics.distortion_metrics(vertices, faces, cycled, boundary_loops=loops)
    assert report.iterations > 0
    assert report.flip_free and b["flipped"] == 0 and b["boundary_intersections"] == 0
    assert b["stretch_l2"] == pytest.approx(a["stretch_l2"], abs=1e-4)
    assert b["stretch_l2"] == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize("multigrid", [False, True])
def test_prepared_refinement_is_the_same_as_a_fresh_one(monkeypatch, multigrid):
    """The pipeline builds refine.prepare ahead; the map must not depend on that."""
    if multigrid:
        _force_multigrid(monkeypatch)
    vertices, faces, start = _warped_strip()
    fresh, fresh_report = refine.refine(vertices, faces, start)
    prepared = refine.prepare(vertices, faces, loops=topology.boundary_loops(faces))
    assert prepared.precondition._multigrid == multigrid
    ahead, ahead_report = refine.refine(vertices, faces, start, prepared=prepared)
    assert fresh_report == ahead_report and fresh_report.iterations > 0
    assert np.array_equal(fresh, ahead)


def test_speculative_first_trials_change_no_bit(monkeypatch):
    """The stretch stage's first trials on the second core give the serial map.

    From a noisy start the flip-free bound often shortens the first trial,
    which must then be left unread (using it anyway changes this map).
    """
    vertices, faces, truth = synthetic.bent_strip_with_holes(n=1500)
    edge = np.median(np.linalg.norm(truth[faces[:, 0]] - truth[faces[:, 1]], axis=1))
    start = truth + 0.2 * edge * np.random.default_rng(1).normal(size=truth.shape)
    monkeypatch.setattr(tolerances, "SPECULATIVE_TRIAL_MIN_VERTICES", 10**12)
    serial, serial_report = refine.refine(vertices, faces, start)
    submitted = []
    two_threads = Executor.two_threads()

    class Counting(Executor):
        # Counts every hand-over: the trials, and the factorizations and solves.
        def submit(self, fn, *args):
            submitted.append(fn)
            return two_threads.submit(fn, *args)

    monkeypatch.setattr(tolerances, "SPECULATIVE_TRIAL_MIN_VERTICES", 1)
    speculative, report = refine.refine(vertices, faces, start,
                                        executor=Counting(second_thread=True))
    # The start's energy and first trials, but not one per iteration: after
    # a line search the bound shortened, the next one evaluates serially.
    assert 2 <= len(submitted) < serial_report.iterations
    assert report == serial_report
    assert np.array_equal(speculative, serial)


@pytest.mark.parametrize("multigrid", [False, True])
def test_untangles_a_folded_map_with_free_boundary(monkeypatch, multigrid):
    if multigrid:
        _force_multigrid(monkeypatch)
    vertices, faces, truth = synthetic.bent_strip_with_holes(n=1500)
    # Fold a patch of the exact flattening, touching the outer boundary,
    # over onto its neighbours: mirror it across a line through its centre.
    x = truth.copy()
    lo, hi = x.min(axis=0), x.max(axis=0)
    centre = np.array([lo[0] + 0.3 * (hi[0] - lo[0]), lo[1]])
    patch = np.linalg.norm(x - centre, axis=1) < 0.35 * (hi[1] - lo[1])
    x[patch, 0] = 2 * centre[0] - x[patch, 0] + 0.3 * (x[patch, 0] - centre[0])
    before = metrics.distortion_metrics(vertices, faces, x, boundary_loops=topology.boundary_loops(faces))
    assert before["flipped"] > 20 and before["boundary_intersections"] > 0
    for mode in ("untangle", "isometric"):
        uv, report = refine.refine(vertices, faces, x, mode=mode)
        after = metrics.distortion_metrics(vertices, faces, uv, boundary_loops=topology.boundary_loops(faces))
        assert report.flip_free and report.untangle_rounds >= 1
        assert after["flipped"] == 0 and after["degenerate"] == 0
        assert after["boundary_intersections"] == 0
    # The isometric stage recovers the developable strip's isometry.
    assert after["stretch_l2"] == pytest.approx(1.0, abs=1e-3)


def test_refine_none_keeps_the_hlle_map(strip):
    vertices, faces, _ = strip
    raw = hlle_uv.unwrap(vertices, faces, refine="none")
    assert raw.metrics["refine"] == {"mode": "none", "flip_free": True, "untangle_rounds": 0,
                                     "iterations": 0, "conformal_polish": False, "coarse": None,
                                     "path": "hlle"}


SCANS = ["woody.obj", "maxplanck_2k.obj", "spothead.obj"]


@pytest.mark.parametrize("name", SCANS)
def test_real_scans_come_out_flip_free(shared_meshes, name):
    mesh = io.load_mesh(shared_meshes / "open" / name)
    raw = hlle_uv.unwrap(mesh.vertices, mesh.faces, refine="none")
    result = hlle_uv.unwrap(mesh.vertices, mesh.faces)
    m = result.metrics
    assert m["flipped"] == 0 and m["degenerate"] == 0 and m["boundary_intersections"] == 0
    assert m["refine"]["flip_free"]
    # Refinement never makes the map more stretched than HLLE left it.
    assert m["stretch_l2"] <= raw.metrics["stretch_l2"] * (1 + 1e-9)
    assert m["overlap"] == 0.0 and m["branch_vertices"] == 0


def test_stretch_stage_stops_at_an_isometry(strip):
    """stretch_l2 ≥ 1, so an exact flattening has nothing left to reduce."""
    vertices, faces, truth = strip
    uv, report = refine.refine(vertices, faces, truth @ [[0.0, -2.0], [2.0, 0.0]], mode="isometric")
    assert report.iterations == 0 and report.flip_free
    # A map stretched 10% along one axis is refined back to an isometry.
    uv, report = refine.refine(vertices, faces, truth * [1.1, 1.0], mode="isometric")
    assert report.iterations > 0
    assert metrics.distortion_metrics(vertices, faces, uv)["stretch_l2"] < 1.0 + 5e-4


def _kinked_strip():
    """The exact flattening of a strip with a bow-tie kink in its bottom edge."""
    vertices, faces, truth = synthetic.strip(n=600)
    loop = topology.boundary_loops(faces)[0]
    x = truth.copy()
    ymin = x[:, 1].min()
    bottom = [i for i, v in enumerate(loop) if abs(x[v, 1] - ymin) < 1e-9]
    k = bottom[len(bottom) // 2]
    a, b, c, d = loop[k:k + 4]
    h = np.linalg.norm(x[d] - x[a])
    # b and c swap sides below the edge: edges a-b and c-d cross.
    x[b] = [x[d, 0] + 0.2 * h, ymin - 0.5 * h]
    x[c] = [x[a, 0] - 0.2 * h, ymin - 0.5 * h]
    return vertices, faces, x, (a, b, c, d)


def test_kinks_are_found_and_straightened(monkeypatch):
    vertices, faces, x, chain = _kinked_strip()
    loops = topology.boundary_loops(faces)
    assert crossings.boundary_self_intersections(x, loops) == 1
    runs = untangle._kinks(x, loops)
    assert len(runs) == 1 and list(runs[0]) == list(chain)
    uv, report = refine.refine(vertices, faces, x, mode="isometric")
    m = metrics.distortion_metrics(vertices, faces, uv, boundary_loops=loops)
    assert report.flip_free and m["boundary_intersections"] == 0 and m["flipped"] == 0
    assert m["stretch_l2"] == pytest.approx(1.0, abs=1e-3)
    # Untangling alone leaves the kink: the straightening is what removes it.
    # (The Tutte fill of a local untangle averages the two boundary vertices
    # back as well, so it is off here.)
    with monkeypatch.context() as patch:
        patch.setattr(refine.tolerances, "KINK_ROUNDS", 0)
        patch.setattr(tutte, "tutte_fill", lambda x, faces, pinned: x)
        kinked, report = refine.refine(vertices, faces, x, mode="untangle")
    assert report.flip_free and crossings.boundary_self_intersections(kinked, loops) == 1
    # A start that is flip-free but kinked (a prolonged warm start can be)
    # has its kink removed too, though nothing needs untangling.
    uv, report = refine.refine(vertices, faces, kinked, mode="isometric")
    assert report.untangle_rounds == 0 and report.flip_free
    assert crossings.boundary_self_intersections(uv, loops) == 0


def _interior_fold():
    """A strip's exact flattening with an interior patch mirrored and doubled in size."""
    vertices, faces, truth = synthetic.strip(n=600)
    centre = truth.mean(axis=0)
    distance = np.linalg.norm(truth - centre, axis=1)
    patch = distance < np.sort(distance)[25]
    x = truth.copy()
    x[patch] = centre + 2.0 * (truth[patch] - centre) * [1.0, -1.0]
    return vertices, faces, truth, x, patch


def test_tutte_fill_undoes_an_interior_fold():
    vertices, faces, _truth, x, patch = _interior_fold()
    ref = reference.reference_shapes(vertices, faces)
    assert np.count_nonzero(_det(*_jacobian(x, ref)) <= 0) > 10
    adjacency = topology.vertex_adjacency(faces, len(x)).astype(bool)
    region = patch | (adjacency @ patch)
    used, sub_faces, pinned = untangle._submesh(faces, region)
    sub_ref = reference.reference_shapes(vertices[used], sub_faces)
    filled = tutte.tutte_fill(x[used], sub_faces, pinned)
    # The rim (held) is where it was; the fill keeps it and lies inside it.
    np.testing.assert_array_equal(filled[pinned], x[used][pinned])
    # The rim is a convex-ish ring of the exact flattening: Tutte's theorem
    # makes the fill an embedding.
    assert np.all(_det(*_jacobian(filled, sub_ref)) > 0)
    # The lower-energy start is chosen, in either argument order.
    assert untangle._better_start(x[used], filled, sub_ref) is filled
    assert untangle._better_start(filled, x[used], sub_ref) is filled
    # And the whole refinement comes out flip-free and isometric.
    uv, report = refine.refine(vertices, faces, x, mode="isometric")
    m = metrics.distortion_metrics(vertices, faces, uv)
    assert report.flip_free and m["flipped"] == 0
    assert m["stretch_l2"] == pytest.approx(1.0, abs=1e-3)


def _twisted_hole(seed=0):
    """A flat strip with holes, half of one hole's loop turned 180° about its centre."""
    vertices, faces, truth = synthetic.bent_strip_with_holes(n=1500, seed=seed)
    loops = topology.boundary_loops(faces)
    lengths = [np.linalg.norm(vertices[lp] - vertices[np.roll(lp, -1)], axis=1).sum()
               for lp in loops]
    outer = int(np.argmax(lengths))
    hole = next(k for k in range(len(loops)) if k != outer)
    x = truth.copy()
    half = loops[hole][: len(loops[hole]) // 2]
    centre = x[loops[hole]].mean(axis=0)
    x[half] = centre - (x[half] - centre)
    return vertices, faces, truth, x, loops, hole, outer


def test_twisted_holes_are_found_but_not_the_outer_loop():
    vertices, _faces, truth, x, loops, hole, outer = _twisted_hole()
    assert untangle._twisted_holes(vertices, truth, loops) == []
    assert untangle._twisted_holes(vertices, x, loops) == [hole]
    # The outer loop crossing itself is not a hole to seal.
    y = truth.copy()
    half = loops[outer][: len(loops[outer]) // 2]
    centre = y[loops[outer]].mean(axis=0)
    y[half] = centre - (y[half] - centre)
    assert crossings.boundary_self_intersections(y, loops) > 0
    assert outer not in untangle._twisted_holes(vertices, y, loops)


def test_sealed_untangle_untwists_a_hole():
    vertices, faces, _truth, x, loops, hole, _outer = _twisted_hole()
    ref = reference.reference_shapes(vertices, faces)
    assert crossings.boundary_self_intersections(x, loops) > 0
    y, iterations = untangle._untangle_sealed(vertices, faces, x, loops, [hole], max_iter=1000)
    assert y.shape == x.shape and iterations > 0
    assert reference.flip_free(y, faces, ref)
    assert crossings.boundary_self_intersections(y, loops) == 0


def test_inverted_holes_are_found_and_turned_back():
    vertices, faces, truth, _, loops, hole, outer = _twisted_hole()
    ref = reference.reference_shapes(vertices, faces)
    assert untangle._inverted_holes(vertices, truth, loops) == []
    # Mirrored, every loop turns the other way: each hole counts, the outer one does not.
    mirrored = truth * [-1.0, 1.0]
    assert untangle._inverted_holes(vertices, mirrored, loops) == [k for k in range(len(loops)) if k != outer]
    # One hole's loop mirrored across a line through its centre: turned inside out.
    x = truth.copy()
    centre = x[loops[hole]].mean(axis=0)
    x[loops[hole], 0] = 2 * centre[0] - x[loops[hole], 0]
    assert untangle._inverted_holes(vertices, x, loops) == [hole]
    y, iterations = untangle.restore_inverted_holes(vertices, faces, x, ref, loops, max_iter=1000)
    assert iterations > 0 and untangle._inverted_holes(vertices, y, loops) == []
    assert reference.flip_free(y, faces, ref) and crossings.boundary_self_intersections(y, loops) == 0
    # Nothing to restore: the same map back, no work.
    same, none = untangle.restore_inverted_holes(vertices, faces, truth, ref, loops, max_iter=1000)
    assert same is truth and none == 0


def test_bunny_comes_out_injective(shared_meshes):
    """Nearly closed, five small holes: the hardest single-chart case here."""
    mesh = io.load_mesh(shared_meshes / "open" / "bunny_5holes.obj")
    m = hlle_uv.unwrap(mesh.vertices, mesh.faces).metrics
    assert m["flipped"] == 0 and m["degenerate"] == 0 and m["boundary_intersections"] == 0
    assert m["refine"]["flip_free"]
    # No hole turned inside out either (that covered 0.27% of the map twice,
    # with two branch vertices).
    assert m["overlap"] == 0.0 and m["branch_vertices"] == 0


def test_crossing_guard_holds_the_vertices_at_fault():
    """A step that would push boundary through boundary is taken without them."""
    x0 = np.array([[0.0, 0.5], [0.5, 0.5], [1.0, 0.5], [3.0, 0.5]])
    target = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])

    def fun(z):
        return float(np.sum((z - target) ** 2)), 2 * (z - target)

    class Identity:
        def solve(self, g):
            return g.copy()

    def guard(z):
        # Vertex 3 may not move at all (it would cross something).
        return np.array([3]) if np.any(z[3] != x0[3]) else None

    x, _f, _its = lbfgs.minimize(fun, x0, Identity(), lbfgs.LbfgsOptions(max_iter=50, guard=guard))
    assert np.allclose(x[:3], target[:3], atol=1e-4) and np.array_equal(x[3], x0[3])
    # Without naming the vertex the guard can only shorten steps: no progress.
    x, _f, _its = lbfgs.minimize(fun, x0, Identity(), lbfgs.LbfgsOptions(
        max_iter=50, guard=lambda z: np.zeros(0, dtype=int) if np.any(z[3] != x0[3]) else None))
    assert np.array_equal(x, x0)


def test_conformal_polish_makes_a_developable_map_exact():
    """Nearly isometric on a developable surface: one conformal solve finishes it."""
    _, faces, truth = synthetic.bent_strip_with_holes(n=1500)
    # A tilted plane: exactly developable (the bent strip is only up to its chords).
    rot, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))
    vertices = np.c_[truth, np.zeros(len(truth))] @ rot.T
    # The exact flattening with small smooth noise: within 1e-4 of an isometry.
    start = truth + 2e-3 * np.sin(3 * truth[:, ::-1]) * truth.std()
    loops = topology.boundary_loops(faces)
    before = metrics.distortion_metrics(vertices, faces, start, boundary_loops=loops)
    assert 1 + 1e-7 < before["stretch_l2"] ** 2 < 1 + tolerances.CONFORMAL_POLISH_BELOW
    uv, report = refine.refine(vertices, faces, start)
    after = metrics.distortion_metrics(vertices, faces, uv, boundary_loops=loops)
    assert report.conformal_polish and report.flip_free
    assert after["stretch_l2"] - 1 < 1e-12 and after["area"] < 1e-7 < before["area"]
    assert after["boundary_intersections"] == 0


def test_conformal_polish_is_not_kept_where_it_stretches_more():
    vertices, faces, _ = synthetic.wave_sheet_with_holes(n=1500)
    uv, _report = refine.refine(vertices, faces, hlle_uv.unwrap(vertices, faces, refine="none").uv)
    ref = reference.reference_shapes(vertices, faces)
    energy, _ = reference.stretch_energy(uv, ref)
    pre = preconditioner.Preconditioner(vertices, faces, ref)
    out, used = polish.conformal_polish(uv, ref, pre, topology.boundary_loops(faces), energy)
    assert not used and out is uv


@pytest.mark.parametrize("scale", [1.0, 1e3])
def test_developable_maze_is_flattened_to_an_isometry_at_any_scale(shared_meshes, scale):
    # The stretch stage's short stall test near the bound must not stop a
    # developable map on a plateau just short of the conformal polish: with
    # a 3-iteration window the 1e3 copy ended at stretch_l2 1.00005.
    mesh = io.load_mesh(shared_meshes / "open" / "maze.obj")
    result = hlle_uv.unwrap(mesh.vertices * scale, mesh.faces)
    assert result.metrics["flipped"] == 0
    assert result.metrics["refine"]["conformal_polish"]
    assert result.metrics["stretch_l2"] < 1.0 + 1e-9


def test_determinants_are_the_jacobians(strip):
    """The compiled determinants give the gathered Jacobians' numbers, signed
    zeros of degenerate UV triangles too."""
    vertices, faces, truth = strip
    ref = reference.reference_shapes(vertices, faces)
    x = truth @ np.array([[1.1, 0.2], [-0.3, 0.8]])
    x[faces[0, 1]] = x[faces[0, 0]]  # a collapsed edge
    x[faces[1]] = -0.0
    expected = _det(*_jacobian(x, ref))
    got = reference.determinants(x, ref)
    assert np.array_equal(got, expected) and np.array_equal(np.signbit(got), np.signbit(expected))
    assert reference.min_determinant(x * [-1.0, 1.0], ref) < 0 < reference.min_determinant(truth, ref)


def test_untangle_and_symmetric_energies_are_the_whole_array_formulas(strip):
    """The compiled loops against the formulas as whole arrays: Garanzha's
    energy on a map with inverted triangles, the symmetric Dirichlet energy
    on a positive one (and none once a triangle inverts)."""
    vertices, faces, truth = strip
    ref = reference.reference_shapes(vertices, faces)
    rng = np.random.default_rng(5)
    w = ref.area / ref.total_area
    x = truth * 1.1 + 0.002 * rng.normal(size=truth.shape)
    folded = x.copy()
    folded[faces[:20, 0]] = x[faces[:20, 1]] + 2.0 * (x[faces[:20, 1]] - x[faces[:20, 0]])
    eps, theta = 0.05, tolerances.UNTANGLE_AREA_WEIGHT
    j00, j01, j10, j11 = _jacobian(folded, ref)
    det = j00 * j11 - j01 * j10
    assert np.any(det <= 0)
    chi, root = reference.regularized_determinant(det, eps)
    frob = j00 ** 2 + j01 ** 2 + j10 ** 2 + j11 ** 2
    f = ((1 - theta) * frob + theta * (det * det + 1)) / chi
    a, c = w * (1 - theta) * 2 / chi, w * (theta * 2 * det / chi - f / root)
    energy, gradient = reference.untangle_energy(folded, ref, eps)
    expected = _scatter(ref, a * j00 + c * j11, a * j01 - c * j10, a * j10 - c * j01, a * j11 + c * j00)
    assert energy == pytest.approx(float(np.dot(w, f)), rel=1e-13)
    np.testing.assert_allclose(gradient, expected, rtol=1e-10, atol=1e-14 * np.abs(expected).max())

    j00, j01, j10, j11 = _jacobian(x, ref)
    det = j00 * j11 - j01 * j10
    frob = j00 ** 2 + j01 ** 2 + j10 ** 2 + j11 ** 2
    a, c = w * 2 * (1 + 1 / det ** 2), w * (-2 * frob / det ** 3)
    energy, gradient = reference.symmetric_dirichlet_energy(x, ref)
    expected = _scatter(ref, a * j00 + c * j11, a * j01 - c * j10, a * j10 - c * j01, a * j11 + c * j00)
    assert energy == pytest.approx(float(np.dot(w, frob * (1 + 1 / det ** 2))), rel=1e-13)
    np.testing.assert_allclose(gradient, expected, rtol=1e-10, atol=1e-14 * np.abs(expected).max())
    assert reference.symmetric_dirichlet_energy(folded, ref) == (np.inf, None)
