"""Exact exit codes and file behaviour of the hlle-uv command."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import REPO, shared_mesh_files, sphere_with_holes

from hlle_uv.cli import main
from hlle_uv.errors import EXIT_INPUT, EXIT_OK, EXIT_USAGE
from hlle_uv.formats import load_uv_mesh

SAMPLE = REPO / "sample_meshes" / "strip_7holes.obj"


@pytest.fixture()
def runner():
    return CliRunner()


def _run(runner, args, cwd, monkeypatch):
    monkeypatch.chdir(cwd)
    result = runner.invoke(main, [str(a) for a in args], catch_exceptions=False)
    return result, sorted(p.name for p in Path(cwd).iterdir())


def test_success_writes_glb_and_metrics_to_stdout(runner, tmp_path):
    out = tmp_path / "out.glb"
    result = runner.invoke(main, [str(SAMPLE), "-o", str(out), "--metrics", "-", "-q"])
    assert result.exit_code == EXIT_OK, result.output
    metrics = json.loads(result.stdout)
    assert metrics["flipped"] == 0 and metrics["n_vertices"] > 0
    assert metrics["output"] == str(out)
    assert out.stat().st_size > 1000


def test_default_output_is_input_stem_glb_in_cwd(runner, tmp_path, monkeypatch):
    result, files = _run(runner, [SAMPLE, "-q"], tmp_path, monkeypatch)
    assert result.exit_code == EXIT_OK
    assert files == ["strip_7holes.glb"]


def test_obj_output_round_trips(runner, tmp_path):
    out = tmp_path / "flat.obj"
    metrics = tmp_path / "m.json"
    result = runner.invoke(main, [str(SAMPLE), "-o", str(out), "--metrics", str(metrics), "-q"])
    assert result.exit_code == EXIT_OK
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flat.mtl", "flat.obj", "flat.png", "m.json"]
    _, faces, corner_uv = load_uv_mesh(out)
    assert corner_uv.min() >= 0 and corner_uv.max() <= 1
    assert json.loads(metrics.read_text())["n_faces"] == len(faces)


def test_identical_runs_are_byte_identical(runner, tmp_path):
    a, b = tmp_path / "a.glb", tmp_path / "b.glb"
    for out in (a, b):
        assert runner.invoke(main, [str(SAMPLE), "-o", str(out), "-q"]).exit_code == EXIT_OK
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.parametrize(
    "content, suffix",
    [
        (b"", ".obj"),
        (b"\x00\xff\x13garbage" * 40, ".obj"),
        (b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", ".obj"),  # points only
        (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", ".obj"),  # bad index
        (b"v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", ".obj"),
        ((b"ply\nformat ascii 1.0\nelement vertex 4000000000\nproperty float x\n"
         b"property float y\nproperty float z\nend_header\n0 0 0\n"), ".ply"),
        (b"solid\n", ".xyz"),
    ],
    ids=["empty", "garbage", "points-only", "bad-index", "nan", "huge-ply", "unknown-ext"],
)
def test_bad_input_exit_1_one_line_no_output(runner, tmp_path, content, suffix):
    bad = tmp_path / f"bad{suffix}"
    bad.write_bytes(content)
    out = tmp_path / "out.glb"
    result = runner.invoke(main, [str(bad), "-o", str(out)])
    assert result.exit_code == EXIT_INPUT
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hlle-uv: error: ") and str(bad) in lines[0]
    assert "Traceback" not in result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == [bad.name]


def test_missing_file_and_bad_texture(runner, tmp_path):
    result = runner.invoke(main, [str(tmp_path / "nope.obj"), "-o", str(tmp_path / "o.glb")])
    assert result.exit_code == EXIT_INPUT and "not found" in result.stderr
    texture = tmp_path / "t.png"
    texture.write_text("not an image")
    result = runner.invoke(main, [str(SAMPLE), "--texture", str(texture), "-o", str(tmp_path / "o.glb")])
    assert result.exit_code == EXIT_INPUT and str(texture) in result.stderr
    assert not (tmp_path / "o.glb").exists()


@pytest.mark.parametrize(
    "args",
    [["--samples", "lots"], ["--samples", "10"], ["--margin", "0.5"], ["--margin", "-0.01"],
     ["--margin", "nan"], ["--margin", "inf"], ["--margin", "wide"], ["--margin", ""],
     ["-o", "x.ply"], ["--checker", "0"], ["--bogus"]],
)
def test_bad_usage_exit_2(runner, tmp_path, monkeypatch, args):
    result, files = _run(runner, [SAMPLE, *args], tmp_path, monkeypatch)
    assert result.exit_code == EXIT_USAGE
    assert files == []
    assert "Traceback" not in result.output


def test_version_and_help(runner):
    assert runner.invoke(main, ["--version"]).exit_code == EXIT_OK
    result = runner.invoke(main, ["--help"])
    assert result.exit_code == EXIT_OK and "--samples" in result.output


def test_repairs_are_reported(runner, tmp_path):
    mesh = tmp_path / "extra.obj"
    text = SAMPLE.read_text() + "v 100 100 100\n"
    mesh.write_text(text)
    result = runner.invoke(main, [str(mesh), "-o", str(tmp_path / "o.glb")])
    assert result.exit_code == EXIT_OK
    assert "unreferenced" in result.stderr


@pytest.mark.parametrize("path", shared_mesh_files("closed") + shared_mesh_files("messy"),
                         ids=lambda p: p.name)
def test_reference_defective_meshes_are_refused_without_seams(runner, tmp_path, path):
    out = tmp_path / "out.glb"
    result = runner.invoke(main, [str(path), "-o", str(out), "--metrics", "-", "-q",
                                  "--seams", "never"])
    if path.name == "inconsistent_orientation.obj":
        # Repaired, then a valid map; its flips are the next stage's work,
        # but orientation repair must not create mirror images.
        assert result.exit_code == EXIT_OK
        assert out.exists()
    else:
        assert result.exit_code == EXIT_INPUT
        assert len(result.stderr.strip().splitlines()) == 1
        assert not out.exists()


@pytest.mark.parametrize("path", shared_mesh_files("closed") + shared_mesh_files("messy"),
                         ids=lambda p: p.name)
def test_reference_defective_meshes_are_cut_into_an_atlas(runner, tmp_path, path):
    out = tmp_path / "out.glb"
    result = runner.invoke(main, [str(path), "-o", str(out), "--metrics", str(tmp_path / "m.json"),
                                  "-q"])
    assert result.exit_code == EXIT_OK, result.stderr
    run = json.loads((tmp_path / "m.json").read_text())
    assert run["flipped"] == 0 and run["boundary_intersections"] == 0 and run["overlap"] == 0
    measured = runner.invoke(main, ["metrics", str(out)])
    assert measured.exit_code == EXIT_OK
    read = json.loads(measured.stdout)
    # The written file says what the run said: seams, charts, validity.
    for key in ("charts", "seams", "flipped", "overlap"):
        assert read[key] == run[key], key
    assert abs(read["stretch_l2"] - run["stretch_l2"]) <= 1e-9 * run["stretch_l2"]


def test_max_stretch_slits_an_open_surface_within_it(runner, tmp_path):
    """A nearly closed open surface (a sphere with a small opening and a
    hole) has no cut-free map within stretch 1.05; with --max-stretch 1.05
    the command slits its one chart until it is, writes a valid map, and
    the written file measures what the run reported."""
    import trimesh

    vertices, faces = sphere_with_holes(opening=12.0, holes=((100, 240),))
    mesh = tmp_path / "cap.obj"
    trimesh.Trimesh(vertices, faces, process=False).export(mesh)
    out = tmp_path / "cap.glb"
    plain = runner.invoke(main, [str(mesh), "-o", str(tmp_path / "plain.glb"), "--metrics",
                                 str(tmp_path / "plain.json"), "-q"])
    assert plain.exit_code == EXIT_OK, plain.stderr
    assert json.loads((tmp_path / "plain.json").read_text())["stretch_l2"] > 1.05
    result = runner.invoke(main, [str(mesh), "-o", str(out), "--max-stretch", "1.05",
                                  "--metrics", str(tmp_path / "m.json"), "-q"])
    assert result.exit_code == EXIT_OK, result.stderr
    run = json.loads((tmp_path / "m.json").read_text())
    assert run["stretch_l2"] <= 1.05 and run["seams"] > 0 and run["charts"] == 1
    assert run["flipped"] == 0 and run["boundary_intersections"] == 0 and run["overlap"] == 0
    read = json.loads(runner.invoke(main, ["metrics", str(out)]).stdout)
    for key in ("charts", "seams", "flipped", "overlap"):
        assert read[key] == run[key], key
    assert abs(read["stretch_l2"] - run["stretch_l2"]) <= 1e-9 * run["stretch_l2"]


def test_progress_line_names_the_stage_with_a_rising_share(capsys, tmp_path):
    """On a terminal: stage, share of stages done and elapsed seconds, one line."""
    from hlle_uv import pipeline
    from hlle_uv.app.progress import StageProgress

    progress = StageProgress(enabled=True)
    shares = []
    for stage in ("load",) + pipeline.STAGES + ("write",):
        progress(stage, 0.0)
        progress(stage, 0.5, "working")
        progress(stage, 1.0)
    progress.close()
    err = capsys.readouterr().err
    for update in err.split("\r")[1:-1]:
        text = update.removeprefix("\033[K")
        assert text.startswith("hlle-uv: [") and "%" in text and " s] " in text
        shares.append(float(text[len("hlle-uv: ["):text.index("%")]))
    assert shares == sorted(shares) and shares[0] == 0 and shares[-1] == 100
    assert "refine: working" in err
    # Off the terminal (or under -q) nothing is written.
    quiet = StageProgress(enabled=False)
    quiet("refine", 0.5, "working")
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("case", ["ok", "bad input", "usage", "verbose"])
def test_console_script_exit_code_and_streams(tmp_path, case):
    """The console script's exit code and streams, as scripts see them."""

    out = tmp_path / "out.glb"
    args = {"ok": [SAMPLE, "-o", out, "--metrics", "-"],
            "bad input": [tmp_path / "missing.obj", "-o", out],
            "usage": [SAMPLE, "-o", tmp_path / "out.txt"],
            "verbose": [SAMPLE, "-o", out, "--metrics", "-", "-vv"]}[case]
    proc = subprocess.run([sys.executable, "-c", "from hlle_uv.cli import run; run()",
                           *map(str, args)], capture_output=True, text=True, timeout=300,
                          check=False)
    if case == "bad input":
        assert proc.returncode == EXIT_INPUT and proc.stdout == ""
        assert proc.stderr.count("\n") == 1 and "missing.obj" in proc.stderr
        assert not out.exists()
        return
    if case == "usage":
        assert proc.returncode == EXIT_USAGE and proc.stderr.count("\n") == 1
        assert "'.txt'" in proc.stderr
        return
    assert proc.returncode == EXIT_OK, proc.stderr
    metrics = json.loads(proc.stdout)
    assert metrics["output"] == str(out) and out.stat().st_size > 1000
    # The log's last line is the last thing the command writes.
    last = proc.stderr.rstrip().splitlines()[-1]
    assert last.startswith("hlle-uv: wrote ") and last.endswith(" s")
    if case == "verbose":
        assert "hlle-uv: refine: " in proc.stderr




def test_one_chart_output_is_unchanged_by_the_auto_margin(runner, tmp_path):
    """Under the default ``auto`` margin one cut-free chart gets the 2% border:
    the same file as ``--margin 0.02``, byte for byte."""
    outputs = {}
    for margin in (None, "auto", "0.02"):
        out = tmp_path / f"{margin}.glb"
        extra = [] if margin is None else ["--margin", margin]
        result = runner.invoke(main, [str(SAMPLE), "-o", str(out), "-q", *extra])
        assert result.exit_code == EXIT_OK, result.output
        outputs[margin] = out.read_bytes()
    assert outputs[None] == outputs["auto"] == outputs["0.02"]
