"""The guaranteed path: Tutte's embedding as an injective start when HLLE's map folds."""

import numpy as np
import pytest
from conftest import sphere_with_holes

import hlle_uv
from hlle_uv import synthetic
from hlle_uv.geometry import crossings, topology
from hlle_uv.hlle import normalize
from hlle_uv.refine import reference, tutte
from hlle_uv.refine import stage as refine
from hlle_uv.refine.budget import work_budget


def _assert_injective(uv, faces, loops):
    assert np.all(np.isfinite(uv))
    assert np.all(normalize.signed_areas(uv, faces) > 0)
    assert crossings.boundary_self_intersections(uv, loops) == 0


def test_folding_sphere_maps_through_tutte():
    vertices, faces = sphere_with_holes()
    result = hlle_uv.unwrap(vertices, faces)
    m = result.metrics
    # The Tutte path runs only when the refined HLLE map is not valid.
    assert m["refine"]["path"] == "tutte"
    assert m["flipped"] == 0
    assert m["boundary_intersections"] == 0
    assert m["refine"]["flip_free"]
    assert m["stretch_l2"] < 1.5
    again = hlle_uv.unwrap(vertices, faces)
    assert np.array_equal(result.uv, again.uv)


def test_valid_hlle_map_keeps_hlle_path():
    vertices, faces, _ = synthetic.bent_strip_with_holes(n=800)
    m = hlle_uv.unwrap(vertices, faces).metrics
    assert m["refine"]["path"] == "hlle"
    assert "tutte" not in m["seconds"]


def _random_sheet(seed):
    """A random genus-0 sheet with holes, jittered and bent in 3D."""
    rng = np.random.default_rng(seed)
    if seed % 2:
        vertices, faces, _ = synthetic.wave_sheet_with_holes(
            n=int(rng.integers(300, 1500)), holes=int(rng.integers(0, 10)), seed=seed,
            amplitude=float(rng.uniform(0.0, 1.5)))
    else:
        vertices, faces, _ = synthetic.bent_strip_with_holes(
            n=int(rng.integers(300, 1500)), seed=seed, jitter=float(rng.uniform(0.0, 0.4)))
    extent = np.ptp(vertices, axis=0).max()
    vertices = vertices + rng.normal(scale=0.002 * extent, size=vertices.shape)
    # A random roll about a random axis: the 3D shape changes which loop
    # is the longest and every triangle's shape, not the connectivity.
    bend = rng.uniform(0.5, 3.0) / extent
    x, y, z = vertices.T
    radius = 1.0 / bend
    vertices = np.column_stack([(radius + z) * np.sin(bend * x), y,
                                (radius + z) * np.cos(bend * x) - radius])
    return vertices, faces


@pytest.mark.parametrize("seed", range(20))
def test_tutte_start_is_injective(seed):
    vertices, faces = _random_sheet(seed)
    loops = topology.boundary_loops(faces)
    uv = tutte.tutte_embedding(vertices, faces, loops)
    _assert_injective(uv, faces, loops)


def test_tutte_start_of_sphere_with_holes_is_injective():
    vertices, faces = sphere_with_holes(n=800, opening=15.0, radius=12.0,
                                         holes=((50, 0), (80, 90), (110, 180), (140, 270),
                                                (95, 300)))
    loops = topology.boundary_loops(faces)
    assert len(loops) == 6
    uv = tutte.tutte_embedding(vertices, faces, loops)
    _assert_injective(uv, faces, loops)


def test_work_budget_bounds_refinement():
    vertices, faces = sphere_with_holes(n=600)
    loops = topology.boundary_loops(faces)
    start = tutte.tutte_embedding(vertices, faces, loops)
    with work_budget(5 * len(vertices)) as budget:
        _, report = refine.refine(vertices, faces, start, injective=True)
    assert report.iterations <= 5
    assert budget.exhausted and budget.spent == 5 * len(vertices)
    _, free = refine.refine(vertices, faces, start, injective=True)
    assert free.iterations > 5


def _bijective(vertices, faces, *, max_iterations):
    """Tutte's embedding and its bijective refinement, checked injective:
    ``(start, ref, uv, report)``."""
    from hlle_uv.refine import bijective as scaffold

    loops = topology.boundary_loops(faces)
    start = tutte.tutte_embedding(vertices, faces, loops)
    ref = reference.reference_shapes(vertices, faces)
    uv, report = scaffold.refine_bijective(vertices, faces, start, loops, ref,
                                           max_iterations=max_iterations)
    _assert_injective(uv, faces, loops)
    return start, ref, uv, report


@pytest.mark.parametrize("seed", range(12))
def test_bijective_refinement_is_injective(seed):
    """Every random genus-0 sheet with holes: Tutte, then the bijective
    refinement, ends injective and less stretched than the start."""
    vertices, faces = _random_sheet(seed)
    start, ref, uv, report = _bijective(vertices, faces, max_iterations=60)
    before = np.sqrt(reference.stretch_energy(start, ref)[0])
    after = np.sqrt(reference.stretch_energy(uv, ref)[0])
    assert after < before
    assert report.stretch_l2 == pytest.approx(after)


def test_bijective_refinement_of_folding_sphere_is_low_stretch():
    vertices, faces = sphere_with_holes(n=800, opening=15.0, radius=12.0,
                                         holes=((50, 0), (80, 90), (110, 180), (140, 270),
                                                (95, 300)))
    _, _, _, report = _bijective(vertices, faces, max_iterations=200)
    assert report.stretch_l2 < 1.5


def test_scaffold_tiles_the_square():
    """Mesh and scaffold triangles cover the box exactly once: their
    positive areas add up to the box's, and the scaffold has the count a
    polygon with those holes must have."""
    from hlle_uv.refine import bijective as scaffold

    vertices, faces = _random_sheet(3)
    loops = topology.boundary_loops(faces)
    uv = tutte.tutte_embedding(vertices, faces, loops)
    outer = tutte.outer_loop(vertices, loops)
    built = scaffold.build_scaffold(uv, loops, outer)
    assert built is not None
    points = np.vstack([uv, built.box])
    s_area = normalize.signed_areas(points, built.faces)
    m_area = normalize.signed_areas(uv, faces)
    assert np.all(s_area > 0) and np.all(m_area > 0)
    box = np.ptp(built.box, axis=0).prod()
    assert s_area.sum() + m_area.sum() == pytest.approx(box, rel=1e-9)
    inner = sum(len(lp) - 2 for k, lp in enumerate(loops) if k != outer)
    assert len(built.faces) == len(loops[outer]) + 4 + inner


@pytest.mark.parametrize("kind, mu", [(0, 1.0), (0, 0.5), (1, 0.0)])
def test_newton_terms_gradient_and_projection(kind, mu):
    """The compiled terms' gradient is the energy's (finite differences),
    and each triangle's block is symmetric positive semi-definite and equals
    the J-space Hessian projected through its eigensystem."""
    from hlle_uv._native import kernels

    rng = np.random.default_rng(7)
    rest = rng.normal(size=(3, 2))
    if np.cross(rest[1] - rest[0], rest[2] - rest[0]) < 0:
        rest = rest[[0, 2, 1]]
    e = np.column_stack([rest[1] - rest[0], rest[2] - rest[0]])
    b = np.linalg.inv(e)
    inverse = np.array([[b[0, 0]], [b[0, 1]], [b[1, 0]], [b[1, 1]]])
    faces = np.array([[0, 1, 2]])
    weight = np.array([0.7])
    uv = rest + 0.3 * rng.normal(size=(3, 2))
    assert np.cross(uv[1] - uv[0], uv[2] - uv[0]) > 0

    def energy(z):
        g, h = np.zeros((3, 2)), np.zeros((1, 36))
        return kernels.newton_terms(z, faces, inverse, weight, kind, mu, g, h), g, h

    _value, gradient, blocks = energy(uv)
    step = 1e-6
    numeric = np.zeros((3, 2))
    for i in range(3):
        for c in range(2):
            up, down = uv.copy(), uv.copy()
            up[i, c] += step
            down[i, c] -= step
            numeric[i, c] = (energy(up)[0] - energy(down)[0]) / (2 * step)
    assert np.allclose(gradient, numeric, rtol=1e-6, atol=1e-8)
    block = blocks[0].reshape(6, 6)
    assert np.allclose(block, block.T)
    assert np.linalg.eigvalsh(block).min() > -1e-10 * np.abs(block).max()

    # The J-space Hessian by finite differences of f(J), projected.
    def f_of(jac):
        s1, s2 = np.linalg.svd(jac.reshape(2, 2), compute_uv=False)
        if kind == 0:
            return 0.5 * (s1 ** -2 + s2 ** -2) + mu * s1 * s2
        return s1 ** 2 + s2 ** 2 + s1 ** -2 + s2 ** -2

    d = np.array([[-(b[0, 0] + b[1, 0]), b[0, 0], b[1, 0]],
                  [-(b[0, 1] + b[1, 1]), b[0, 1], b[1, 1]]])
    g_map = np.zeros((4, 6))
    g_map[0:2, 0::2] = d
    g_map[2:4, 1::2] = d
    jac = g_map @ uv.ravel()
    h = 1e-4
    hess = np.zeros((4, 4))
    for p in range(4):
        for q in range(4):
            def shifted(dp, dq, p=p, q=q):
                z = jac.copy()
                z[p] += dp
                z[q] += dq
                return f_of(z)
            hess[p, q] = (shifted(h, h) - shifted(h, -h) - shifted(-h, h)
                          + shifted(-h, -h)) / (4 * h * h)
    lam, vec = np.linalg.eigh(0.5 * (hess + hess.T))
    projected = weight[0] * g_map.T @ ((vec * np.maximum(lam, 0)) @ vec.T) @ g_map
    assert np.allclose(block, projected, rtol=1e-4, atol=1e-5 * np.abs(projected).max())


def test_slivers_are_thickened_for_the_energy_only():
    """A reference sliver's frame is thickened to SLIVER_RATIO, a fat one's
    is left as it is, and the area weights (the metric's) do not change."""
    from hlle_uv.refine import bijective as scaffold

    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0.5, 1e-6, 0], [0.5, 1.0, 0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    ref = reference.reference_shapes(vertices, faces)
    thick = scaffold._regularized(ref)
    assert np.array_equal(thick.area, ref.area)
    for t in range(2):
        b = ref.inverse_edges[:, t].reshape(2, 2)
        b_thick = thick.inverse_edges[:, t].reshape(2, 2)
        s = np.linalg.svd(np.linalg.inv(b), compute_uv=False)
        s_thick = np.linalg.svd(np.linalg.inv(b_thick), compute_uv=False)
        if s[1] < scaffold.SLIVER_RATIO * s[0]:
            assert s_thick[0] == pytest.approx(s[0])
            assert s_thick[1] == pytest.approx(scaffold.SLIVER_RATIO * s[0])
        else:
            assert np.allclose(b_thick, b)


def test_progressive_targets_are_bounded_per_triangle():
    """Each triangle's progressive target is its 3D shape when the map is
    within the bound of it, and otherwise lies exactly the bound away from
    the map (|log σ| of the map against it): one distorted triangle holds
    back only its own target."""
    from hlle_uv.refine import bijective as scaffold

    rng = np.random.default_rng(3)
    vertices, faces, _ = synthetic.wave_sheet_with_holes(n=400, holes=0)
    ref = reference.reference_shapes(vertices, faces)
    uv = vertices[:, :2] * 1.0
    # Squash a patch of vertices a hundredfold: its triangles are far from
    # their 3D shapes, the rest within the bound.
    squash = np.linalg.norm(uv - uv.mean(axis=0), axis=1) < 0.15 * np.ptp(uv[:, 0])
    uv[squash] = uv[squash].mean(axis=0) + 1e-2 * (uv[squash] - uv[squash].mean(axis=0))
    uv += 1e-4 * rng.standard_normal(uv.shape)
    assert np.all(normalize.signed_areas(uv, faces) > 0)
    frames, reach = scaffold._progressive_frames(uv, ref)
    against_3d = scaffold._singular(_jacobians(uv, ref.corners, ref.inverse_edges))[0]
    against_target = scaffold._singular(_jacobians(uv, ref.corners, frames))[0]
    far = np.abs(np.log(against_3d)).max(axis=1) > scaffold.PROGRESSIVE_BOUND
    assert far.any() and (~far).any()
    # A near triangle's target is its 3D shape (turned within its plane,
    # which no energy of the singular values sees).
    assert np.allclose(against_target[~far], against_3d[~far])
    assert np.allclose(_shape(frames[:, ~far]), _shape(ref.inverse_edges[:, ~far]))
    assert np.allclose(np.abs(np.log(against_target[far])).max(axis=1),
                       scaffold.PROGRESSIVE_BOUND)
    assert 0 < reach < 1


def _shape(frames):
    """Singular values (k, 2) of the edge matrices the frames (4, k) invert."""
    return np.linalg.svd(np.linalg.inv(frames.T.reshape(-1, 2, 2)), compute_uv=False)


def _jacobians(uv, corners, frames):
    """(m, 2, 2) Jacobians of ``uv`` against the frames (4, m)."""
    a, b, c = uv[corners[:, 0]], uv[corners[:, 1]], uv[corners[:, 2]]
    e = np.stack([b - a, c - a], axis=2)                 # (m, 2, 2): columns e1, e2
    inv = frames.T.reshape(-1, 2, 2)
    return e @ inv


def test_tutte_path_above_the_newton_size_stays_injective(monkeypatch):
    """Above BIJECTIVE_MAX_VERTICES the Tutte path refines by L-BFGS with
    the crossing guard: still injective, and no Newton iteration runs."""
    from hlle_uv import tolerances
    from hlle_uv.refine import bijective as scaffold

    monkeypatch.setattr(tolerances, "BIJECTIVE_MAX_VERTICES", 100)

    def no_newton(*args, **kwargs):
        raise AssertionError("the Newton refinement ran above its size")

    monkeypatch.setattr(scaffold, "refine_bijective", no_newton)
    vertices, faces = sphere_with_holes(n=600)
    result = hlle_uv.unwrap(vertices, faces)
    assert result.metrics["refine"]["path"] == "tutte"
    loops = topology.boundary_loops(faces)
    _assert_injective(result.uv, faces, loops)


def test_line_search_extends_a_whole_step_only_while_it_pays():
    """From a map squashed far from its targets, the whole Newton step
    undershoots (the 1/σ² terms), so the line search doubles it, but only
    while each doubling lowers the energy and stays below the flip-free
    bound."""
    from hlle_uv.refine import bijective as scaffold

    vertices, faces, _ = synthetic.wave_sheet_with_holes(n=400, holes=0)
    loops = topology.boundary_loops(faces)
    uv = vertices[:, :2] * 1.0
    # A patch squashed a hundredfold toward its centre.
    squash = np.linalg.norm(uv - uv.mean(axis=0), axis=1) < 0.15 * np.ptp(uv[:, 0])
    uv[squash] = uv[squash].mean(axis=0) + 1e-2 * (uv[squash] - uv[squash].mean(axis=0))
    _assert_injective(uv, faces, loops)
    descent = scaffold._Descent(vertices, faces, uv, loops,
                                reference.reference_shapes(vertices, faces))
    descent._move_targets()
    step, slope, terms = descent._newton_step(descent._rebuild_scaffold(1))
    t, moved, limit = descent._line_search(step, slope, terms)
    assert t > 1.0
    assert t <= scaffold.STEP_FRACTION * limit
    assert np.array_equal(moved, descent.x + t * step)
    assert descent._total(moved, terms) < descent._total(descent.x + 0.5 * t * step, terms)
    longer = min(2.0 * t, scaffold.STEP_FRACTION * limit)
    assert (longer == t
            or not descent._total(descent.x + longer * step, terms) < descent._total(moved, terms))
    _assert_injective(moved, faces, loops)


def test_tutte_embedding_of_a_chart_without_interior_vertices():
    """Every vertex on the outer loop (a small chart of an atlas): nothing to
    solve, and the circle alone is the injective map."""
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.3]], dtype=float)
    faces = np.array([[0, 1, 2], [1, 3, 2]])
    loops = topology.boundary_loops(faces)
    _assert_injective(tutte.tutte_embedding(vertices, faces, loops), faces, loops)
