"""Topology first: a surface with handles has no flat map without cuts, so
it is refused with one line that names its genus and boundary loops."""

import itertools

import numpy as np
import pytest
import trimesh

from hlle_uv.errors import InputError
from hlle_uv.geometry import checks, topology
from hlle_uv.surface import Mesh


def _sheet_with_square_holes(n, holes):
    """An n x n vertex grid with 2x2-cell square holes whose lower-left
    corners are ``holes``; returns vertices, faces and each hole's loop."""
    xs, ys = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float))
    vertices = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(n * n)])
    index = np.arange(n * n).reshape(n, n)  # [row = y, column = x]
    removed = {(x + dx, y + dy) for x, y in holes for dx in (0, 1) for dy in (0, 1)}
    faces = []
    for y in range(n - 1):
        for x in range(n - 1):
            if (x, y) in removed:
                continue
            a, b, c, d = index[y, x], index[y, x + 1], index[y + 1, x + 1], index[y + 1, x]
            faces += [[a, b, c], [a, c, d]]
    loops = []
    for x, y in holes:
        ring = [(x, y), (x + 1, y), (x + 2, y), (x + 2, y + 1), (x + 2, y + 2), (x + 1, y + 2),
                (x, y + 2), (x, y + 1)]
        loops.append([index[j, i] for i, j in ring])
    return vertices, np.array(faces), loops


def _with_handles(n_handles):
    """A sheet with 2 * n_handles square holes, each pair joined by a tube
    that arches above the sheet: genus n_handles, one boundary loop."""
    n = 6 * n_handles + 2
    holes = [(2 + 6 * k, 2) for k in range(n_handles)] + [(2 + 6 * k, 7) for k in range(n_handles)]
    vertices, faces, loops = _sheet_with_square_holes(max(n, 12), holes)
    vertices, faces = list(vertices), [list(f) for f in faces]

    rng = np.random.default_rng(0)

    def lifted(loop):
        # Jittered, so that no triangle of the tube's top band is flat.
        start = len(vertices)
        vertices.extend(np.asarray(vertices[v]) + [0.0, 0.0, 1.0] + rng.uniform(-0.1, 0.1, 3)
                        for v in loop)
        return list(range(start, start + len(loop)))

    for k in range(n_handles):
        low = loops[k]
        # Walked the other way round: the sheet gives both holes the same
        # boundary orientation, and a cylinder's two ends opposite ones,
        # so one end is reversed for the handle to keep the surface orientable.
        high = [loops[n_handles + k][0]] + loops[n_handles + k][:0:-1]
        rings = [low, lifted(low), lifted(high), high]
        for r0, r1 in itertools.pairwise(rings):
            for i in range(8):
                j = (i + 1) % 8
                faces += [[r0[i], r0[j], r1[j]], [r0[i], r1[j], r1[i]]]
    return np.array(vertices, float), np.array(faces)


@pytest.mark.parametrize("handles", [1, 2])
def test_a_surface_with_handles_is_refused_naming_its_genus(handles):
    vertices, faces = _with_handles(handles)
    with pytest.raises(InputError, match=rf"^the surface has genus {handles} \(.*\) and "
                                         r"1 boundary loop: "):
        checks.checked_surface(Mesh(vertices, faces))


def test_a_torus_with_a_hole_is_refused():
    torus = trimesh.creation.torus(1.0, 0.3)
    with pytest.raises(InputError, match="genus 1 .* 1 boundary loop"):
        checks.checked_surface(Mesh(torus.vertices, torus.faces[2:]))


@pytest.mark.parametrize("holes", [[(2, 2)], [(2, 2), (6, 2), (2, 6)]])
def test_a_disk_with_holes_has_genus_0(holes):
    vertices, faces, _ = _sheet_with_square_holes(10, holes)
    mesh, *_ = checks.checked_surface(Mesh(vertices, faces))
    edges = topology.edge_counts(mesh.faces)
    assert checks.surface_genus(mesh.faces, len(mesh.vertices), edges) == (0, 1 + len(holes))


def test_the_refusal_comes_before_any_work():
    from click.testing import CliRunner

    from hlle_uv.cli import main

    vertices, faces = _with_handles(2)
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "pretzel.obj"
        trimesh.Trimesh(vertices, faces, process=False).export(path)
        result = CliRunner().invoke(main, [str(path), "-o", str(Path(folder) / "p.glb"),
                                           "--seams", "never"])
        assert result.exit_code == 1
        assert result.stderr.count("\n") == 1 and "genus 2" in result.stderr
        assert sorted(p.name for p in Path(folder).iterdir()) == ["pretzel.obj"]
        # By default the handles are cut instead: a valid atlas, and a note why.
        metrics = Path(folder) / "m.json"
        result = CliRunner().invoke(main, [str(path), "-o", str(Path(folder) / "p.glb"),
                                           "--metrics", str(metrics), "-q"])
        assert result.exit_code == 0, result.stderr
        assert "genus 2" in result.stderr and "--seams never" in result.stderr
        import json

        run = json.loads(metrics.read_text())
        assert run["flipped"] == 0 and run["boundary_intersections"] == 0
        assert run["seams"] > 0 and run["cuts"] == ["genus 2"]
