"""The refinement stage: energies, the flip-safe step, untangling, real scans."""

import numpy as np
import pytest

import hlle_uv
from hlle_uv import io, metrics, refine, synthetic, topology



@pytest.fixture(scope="module")
def strip():
    return synthetic.strip(n=600)


def _finite_difference(fun, x, rng, h=1e-6):
    d = rng.normal(size=x.shape)
    f, g = fun(x)
    numeric = (fun(x + h * d)[0] - fun(x - h * d)[0]) / (2 * h)
    return numeric, float(np.sum(g * d))


def test_energy_gradients_match_finite_differences(strip):
    vertices, faces, truth = strip
    ref = refine.reference_shapes(vertices, faces)
    rng = np.random.default_rng(0)
    x = truth * 1.1 + 0.002 * rng.normal(size=truth.shape)
    for fun in (lambda z: refine.untangle_energy(z, ref, 0.05), lambda z: refine.stretch_energy(z, ref)):
        numeric, analytic = _finite_difference(fun, x, rng)
        assert analytic == pytest.approx(numeric, rel=1e-5)
    # The foldover-free energy is finite and smooth on inverted triangles too.
    mirrored = x * [-1.0, 1.0]
    numeric, analytic = _finite_difference(lambda z: refine.untangle_energy(z, ref, 0.05), mirrored, rng)
    assert np.isfinite(numeric) and analytic == pytest.approx(numeric, rel=1e-5)
    assert refine.stretch_energy(mirrored, ref)[0] == np.inf


def test_stretch_energy_is_stretch_l2_squared(strip):
    vertices, faces, truth = strip
    ref = refine.reference_shapes(vertices, faces)
    x = truth @ np.array([[1.3, 0.2], [0.0, 0.8]])
    energy, _ = refine.stretch_energy(x, ref)
    measured = metrics.distortion_metrics(vertices, faces, x)["stretch_l2"]
    assert np.sqrt(energy) == pytest.approx(measured, rel=1e-9)
    # Scale invariant, like the metric.
    assert refine.stretch_energy(x * 7.0, ref)[0] == pytest.approx(energy, rel=1e-12)


def test_max_safe_step_stops_before_the_first_collapse(strip):
    vertices, faces, truth = strip
    ref = refine.reference_shapes(vertices, faces)
    rng = np.random.default_rng(1)
    direction = rng.normal(size=truth.shape)
    t = refine.max_safe_step(truth, direction, ref)
    assert 0 < t < np.inf

    def min_area(step):
        uv = truth + step * direction
        a, b, c = uv[faces[:, 0]], uv[faces[:, 1]], uv[faces[:, 2]]
        return np.min((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])

    assert min_area(0.999 * t) > 0
    assert min_area(1.001 * t) < 0


def test_untangles_a_folded_map_with_free_boundary():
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
                                     "iterations": 0}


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
    assert m["overlap"] == 0.0
