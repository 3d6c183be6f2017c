"""``hlle-uv metrics``: metrics of meshes with UVs from any tool.

The distortion fields are checked against an independent computation
(Sander et al.'s stretch from the inverse Jacobian, written here from the
paper's formulas, on files read back by the producing library), and seams
and charts against xatlas's own atlas.
"""

import json

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import REPO

from hlle_uv.cli import main
from hlle_uv.errors import EXIT_GATE, EXIT_INPUT, EXIT_OK
from hlle_uv.formats import load_mesh
from hlle_uv.metrics.uvmesh import seams_and_charts, uv_mesh_metrics, weld

SAMPLE = REPO / "sample_meshes" / "cone_3holes.obj"


@pytest.fixture()
def runner():
    return CliRunner()


def sander_stretch_l2(vertices, faces, corner_uv):
    """Normalized L2 stretch (Sander et al. 2001, eq. 2-3) and flip count.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    corner_uv : (m, 3, 2) float

    Returns
    -------
    stretch : float
    flipped : int
    """
    q = np.asarray(vertices, float)[faces]
    s, t = corner_uv[..., 0], corner_uv[..., 1]
    a_uv = 0.5 * ((s[:, 1] - s[:, 0]) * (t[:, 2] - t[:, 0]) - (s[:, 2] - s[:, 0]) * (t[:, 1] - t[:, 0]))
    ss = (q[:, 0] * (t[:, 1] - t[:, 2])[:, None] + q[:, 1] * (t[:, 2] - t[:, 0])[:, None]
          + q[:, 2] * (t[:, 0] - t[:, 1])[:, None]) / (2 * a_uv[:, None])
    st = (q[:, 0] * (s[:, 2] - s[:, 1])[:, None] + q[:, 1] * (s[:, 0] - s[:, 2])[:, None]
          + q[:, 2] * (s[:, 1] - s[:, 0])[:, None]) / (2 * a_uv[:, None])
    l2_sq = 0.5 * ((ss**2).sum(1) + (st**2).sum(1))
    a3 = 0.5 * np.linalg.norm(np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]), axis=1)
    stretch = np.sqrt((l2_sq * a3).sum() / a3.sum()) * np.sqrt(np.abs(a_uv).sum() / a3.sum())
    return float(stretch), int(np.count_nonzero(a_uv < 0))


def _metrics(runner, path, *extra):
    result = runner.invoke(main, ["metrics", str(path), *extra])
    assert result.exit_code == EXIT_OK, result.output
    return json.loads(result.stdout)


def test_own_obj_output_has_the_run_metrics(runner, tmp_path):
    out, mpath = tmp_path / "flat.obj", tmp_path / "run.json"
    result = runner.invoke(main, [str(SAMPLE), "-o", str(out), "--metrics", str(mpath), "-q"])
    assert result.exit_code == EXIT_OK, result.output
    run = json.loads(mpath.read_text())
    measured = _metrics(runner, out)
    # OBJ coordinates round-trip exactly, so every field is identical.
    for key in ("stretch_l2", "stretch_linf", "conformal", "area", "flipped", "degenerate",
                "uv_fill", "overlap", "n_vertices", "n_faces", "boundary_loops",
                "boundary_intersections"):
        assert measured[key] == run[key], key
    assert measured["seams"] == 0 and measured["charts"] == 1


def test_libigl_lscm_obj(runner, tmp_path):
    igl = pytest.importorskip("igl")
    mesh = load_mesh(SAMPLE)
    v, f = mesh.vertices, mesh.faces
    loop = max(igl.boundary_loop_all(f), key=len)
    b = np.array([loop[0], loop[len(loop) // 2]], dtype=np.int64)
    uv, _ = igl.lscm(v, f, b, np.array([[0.0, 0.0], [1.0, 0.0]]))
    # Reverse the corner order of some UV triangles: exactly those flip.
    ftc = f.copy()
    reversed_faces = np.arange(0, len(f), 97)
    ftc[reversed_faces] = ftc[reversed_faces][:, [0, 2, 1]]
    path = tmp_path / "lscm.obj"
    igl.writeOBJ(str(path), v, f, TC=uv, FTC=ftc)

    v2, tc2, _, f2, ftc2, _ = igl.readOBJ(str(path))
    expected_stretch, expected_flipped = sander_stretch_l2(v2, f2, tc2[ftc2])
    measured = _metrics(runner, path)
    assert expected_flipped >= len(reversed_faces)
    assert measured["flipped"] == expected_flipped
    assert abs(measured["stretch_l2"] / expected_stretch - 1) < 0.01
    assert measured["n_vertices"] == len(v) and measured["n_faces"] == len(f)


def _xatlas_glb(tmp_path):
    xatlas = pytest.importorskip("xatlas")
    trimesh = pytest.importorskip("trimesh")
    mesh = load_mesh(REPO / "sample_meshes" / "swiss_roll_hole.obj")
    atlas = xatlas.Atlas()
    atlas.add_mesh(mesh.vertices.astype(np.float32), mesh.faces.astype(np.uint32))
    atlas.generate()
    vmapping, indices, uvs = atlas.get_mesh(0)
    split = trimesh.Trimesh(vertices=mesh.vertices[vmapping], faces=indices.astype(np.int64),
                            visual=trimesh.visual.TextureVisuals(uv=uvs), process=False)
    path = tmp_path / "xatlas.glb"
    split.export(str(path))
    return mesh, atlas, vmapping.astype(np.int64), indices.astype(np.int64), path


def test_xatlas_glb_seams_charts_and_distortion(runner, tmp_path):
    trimesh = pytest.importorskip("trimesh")
    mesh, atlas, vmapping, indices, path = _xatlas_glb(tmp_path)
    assert np.array_equal(vmapping[indices], mesh.faces)  # face order kept

    # Seams from xatlas's vertex splitting: an interior edge of the input
    # mesh is cut where its two faces use different split vertices.
    corner_of = {}
    for fi, (face, out_face) in enumerate(zip(mesh.faces, indices)):
        for k in range(3):
            a, b = face[k], face[(k + 1) % 3]
            ends = {a: out_face[k], b: out_face[(k + 1) % 3]}
            corner_of.setdefault((min(a, b), max(a, b)), []).append(ends)
    expected_seams = sum(1 for ends in corner_of.values() if len(ends) == 2 and ends[0] != ends[1])

    loaded = trimesh.load(str(path), force="mesh", process=False)
    corner_uv = np.asarray(loaded.visual.uv, float)[np.asarray(loaded.faces)]
    expected_stretch, expected_flipped = sander_stretch_l2(loaded.vertices, loaded.faces, corner_uv)

    measured = _metrics(runner, path)
    assert measured["charts"] == atlas.chart_count > 1
    assert measured["seams"] == expected_seams > 0
    assert measured["flipped"] == expected_flipped
    assert abs(measured["stretch_l2"] / expected_stretch - 1) < 0.01
    # Welding restores the input surface.
    assert measured["n_vertices"] == len(mesh.vertices) < len(vmapping)
    assert "boundary_intersections" not in measured  # undefined with seams


def test_seams_and_charts_of_a_split_square():
    # Two triangles of a unit square; the second one's UVs are moved away.
    vertices = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                         [1, 0, 0], [1, 1, 0]], float)  # 4, 5 duplicate 1, 2
    faces = np.array([[0, 1, 2], [0, 5, 3]])
    wv, wf = weld(vertices, faces)
    assert len(wv) == 4 and wf.tolist() == [[0, 1, 2], [0, 2, 3]]
    uv = wv[:, :2][wf]
    assert seams_and_charts(wf, uv)[:2] == (0, 1)
    moved = uv.copy()
    moved[1] += [2.0, 0.0]
    assert seams_and_charts(wf, moved)[:2] == (1, 2)
    # Only one endpoint differing is a seam too.
    moved = uv.copy()
    moved[1, 1] += 0.5
    assert seams_and_charts(wf, moved)[:2] == (1, 2)
    m = uv_mesh_metrics(vertices, faces, uv)
    assert m["seams"] == 0 and m["charts"] == 1 and m["boundary_loops"] == 1


def test_errors_and_several_meshes(runner, tmp_path):
    no_uv = tmp_path / "plain.obj"
    no_uv.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    ply = tmp_path / "x.ply"
    ply.write_text("ply\n")
    for path in (no_uv, ply, tmp_path / "missing.glb"):
        result = runner.invoke(main, ["metrics", str(path)])
        assert result.exit_code == EXIT_INPUT
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and str(path) in lines[0] and "Traceback" not in result.output
        assert result.stdout == ""

    good = tmp_path / "good.obj"
    good.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n")
    out = tmp_path / "summary.json"
    result = runner.invoke(main, ["metrics", str(good), str(no_uv), "-o", str(out)])
    assert result.exit_code == EXIT_INPUT
    summary = json.loads(out.read_text())
    assert [f["status"] for f in summary["files"]] == ["ok", "error"]
    assert summary["files"][0]["metrics"]["stretch_l2"] == pytest.approx(1.0)


def test_metrics_gates(runner, tmp_path):
    path = tmp_path / "flip.obj"
    # The second triangle's last corner is mirrored across the diagonal:
    # one flip.
    path.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
                    "vt 0 0\nvt 1 0\nvt 1 1\n"
                    "f 1/1 2/2 3/3\nf 1/1 3/3 4/2\n")
    assert runner.invoke(main, ["metrics", str(path), "--max-flipped", "1"]).exit_code == EXIT_OK
    result = runner.invoke(main, ["metrics", str(path), "--max-flipped", "0"])
    assert result.exit_code == EXIT_GATE and "flipped 1 > 0" in result.stderr
    assert json.loads(result.stdout)["flipped"] == 1
