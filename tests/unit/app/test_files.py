"""Outputs are planned before any work: a collision with an input or with
another output is exit 2 with one line, and nothing is read, computed or
written; inputs that are not regular files are exit 1."""

import os
import shutil
import stat

import pytest
from click.testing import CliRunner
from conftest import REPO

from hlle_uv.app import files
from hlle_uv.cli import main
from hlle_uv.errors import EXIT_INPUT, EXIT_OK, EXIT_USAGE, InputError, UsageError

SAMPLE = REPO / "sample_meshes" / "strip_7holes.obj"


def _png(path, size=(16, 8)):
    from PIL import Image

    Image.new("RGB", size, (200, 30, 30)).save(path)
    return path


@pytest.fixture()
def folder(tmp_path, monkeypatch):
    """An empty working folder with the sample mesh and a texture in it."""
    shutil.copy(SAMPLE, tmp_path / "strip.obj")
    _png(tmp_path / "tex.png")
    (tmp_path / "old.glb").write_bytes(b"an earlier result")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _snapshot(folder):
    def content(p):
        if p.is_symlink():
            return ("link", os.readlink(p))
        return ("folder", _snapshot(p)) if p.is_dir() else p.read_bytes()

    return {p.name: content(p) for p in sorted(folder.iterdir())}


def _invoke(args):
    result = CliRunner().invoke(main, [str(a) for a in args])
    return result.exit_code, result.stderr


COLLISIONS = {
    "-o is the input": ["strip.obj", "-o", "strip.obj"],
    "--metrics is -o": ["strip.obj", "-o", "old.glb", "--metrics", "old.glb"],
    "--metrics is the input": ["strip.obj", "-o", "new.glb", "--metrics", "strip.obj"],
    "--uv-plot is the texture": ["strip.obj", "--texture", "tex.png", "-o", "new.glb",
                                 "--uv-plot", "tex.png"],
    "--uv-plot is the OBJ's image": ["strip.obj", "-o", "out.obj", "--uv-plot", "out.png"],
    "--preview is --uv-plot": ["strip.obj", "-o", "new.glb", "--uv-plot", "p.png",
                               "--preview", "p.png"],
    "the OBJ's image is the texture": ["strip.obj", "--texture", "tex.png", "-o", "tex.obj"],
    "-o through a symlink to the input": ["strip.obj", "-o", "link.obj"],
    "-o is a hard link of the input": ["strip.obj", "-o", "hard.obj"],
    "the same file spelled twice": ["strip.obj", "-o", "new.glb", "--metrics", "./sub/../new.glb"],
}


@pytest.mark.parametrize("case", sorted(COLLISIONS))
def test_a_collision_is_exit_2_and_touches_nothing(folder, case):
    (folder / "link.obj").symlink_to(folder / "strip.obj")
    os.link(folder / "strip.obj", folder / "hard.obj")
    (folder / "sub").mkdir()
    before = _snapshot(folder)
    code, err = _invoke(COLLISIONS[case])
    assert code == EXIT_USAGE, err
    assert err.count("\n") == 1 and err.startswith("hlle-uv: error: ")
    assert "would overwrite" in err
    assert _snapshot(folder) == before


def test_the_default_output_may_not_be_the_input(folder):
    import numpy as np

    from hlle_uv.formats import write_textured
    from hlle_uv.formats.texture import checker_texture

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    f = np.array([[0, 1, 2], [1, 3, 2]])
    write_textured(folder / "sheet.glb", v, f, v[:, :2], checker_texture(size=8, squares=2))
    before = _snapshot(folder)
    code, err = _invoke(["sheet.glb"])
    assert code == EXIT_USAGE and "would overwrite the input mesh" in err
    assert _snapshot(folder) == before


def test_metrics_and_plot_commands_plan_too(folder):
    before = _snapshot(folder)
    code, err = _invoke(["metrics", "old.glb", "-o", "old.glb"])
    assert code == EXIT_USAGE and "would overwrite" in err
    code, err = _invoke(["plot", "old.glb", "--uv-plot", "tex.png", "--texture", "tex.png"])
    assert code == EXIT_USAGE and "would overwrite" in err
    assert _snapshot(folder) == before


def test_an_unwritable_folder_is_found_before_the_work(folder, monkeypatch):
    from hlle_uv import pipeline

    def no_work(*args, **kwargs):
        raise AssertionError("unwrap ran although an output cannot be written")

    monkeypatch.setattr(pipeline, "unwrap", no_work)
    code, err = _invoke(["strip.obj", "-o", "new.glb", "--metrics", "missing/m.json"])
    assert code == EXIT_INPUT and "folder missing does not exist" in err
    assert err.count("\n") == 1 and not (folder / "new.glb").exists()


def test_a_symlinked_output_is_written_through(folder):
    real = folder / "results" / "strip.glb"
    real.parent.mkdir()
    (folder / "out.glb").symlink_to(real)
    code, err = _invoke(["strip.obj", "-o", "out.glb", "-q"])
    assert code == EXIT_OK, err
    assert (folder / "out.glb").is_symlink() and real.stat().st_size > 1000


def test_metrics_to_a_character_device(folder):
    code, err = _invoke(["strip.obj", "-o", "new.glb", "--metrics", "/dev/null", "-q"])
    assert code == EXIT_OK, err
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


@pytest.mark.parametrize("what", ["folder", "fifo", "device", "missing"])
def test_a_texture_that_is_not_a_regular_file_is_exit_1(folder, what):
    path = {"folder": folder / "sub", "fifo": folder / "pipe.png", "device": "/dev/zero",
            "missing": folder / "none.png"}[what]
    if what == "folder":
        path.mkdir()
    elif what == "fifo":
        os.mkfifo(path)
    code, err = _invoke(["strip.obj", "-o", "new.glb", "--texture", path])
    assert code == EXIT_INPUT, err
    assert err.count("\n") == 1 and err.startswith(f"hlle-uv: error: {path}: ")
    assert not (folder / "new.glb").exists()


def test_usage_errors_are_one_line(folder):
    for args in (["strip.obj", "--samples", "3"], ["strip.obj", "--no-such-option"],
                 ["metrics"], ["compare", "a.json"], ["strip.obj", "--refine", "bogus"]):
        code, err = _invoke(args)
        assert code == EXIT_USAGE, (args, err)
        assert err.count("\n") == 1 and err.startswith("hlle-uv: error: "), (args, err)


def test_check_plan_directly(tmp_path):
    plan = files.Plan().read(tmp_path / "in.obj", "mesh").write(tmp_path / "in.obj", "output")
    with pytest.raises(UsageError, match="would overwrite the input mesh"):
        files.check_plan(plan)
    # Several outputs may go to one device; '-' is stdout, not a file.
    plan = files.Plan().write("/dev/null", "metrics").write("/dev/null", "UV plot").write("-", "x")
    files.check_plan(plan)
    with pytest.raises(UsageError, match="is a folder"):
        files.check_plan(files.Plan().write(tmp_path, "output mesh"))


def test_planned_mesh_files_are_the_written_ones(tmp_path):
    import numpy as np

    from hlle_uv.formats import write_textured
    from hlle_uv.formats.texture import checker_texture

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    f = np.array([[0, 1, 2]])
    tex = checker_texture(size=8, squares=2)
    for name in ("a.glb", "b.obj"):
        written = write_textured(tmp_path / name, v, f, v[:, :2], tex)
        assert sorted(written) == sorted(files.textured_mesh_files(tmp_path / name, tex.suffix))


def test_check_input_file(tmp_path):
    (tmp_path / "ok.obj").write_text("v 0 0 0\n")
    files.check_input_file(tmp_path / "ok.obj")
    os.mkfifo(tmp_path / "fifo")
    for path, text in ((tmp_path, "is a directory"), (tmp_path / "fifo", "named pipe"),
                       ("/dev/zero", "a device"), (tmp_path / "none", "file not found")):
        with pytest.raises(InputError, match=text):
            files.check_input_file(path, "mesh")


def test_a_batch_may_not_replace_its_texture_or_summary_an_input(folder):
    shutil.copy(folder / "strip.obj", folder / "other.obj")
    (folder / "out").mkdir()
    _png(folder / "out" / "strip.png")
    before = _snapshot(folder)
    code, err = _invoke(["strip.obj", "other.obj", "--out-dir", "out", "--format", "obj",
                         "--texture", "out/strip.png"])
    assert code == EXIT_USAGE and "would overwrite the input texture" in err, err
    code, err = _invoke(["strip.obj", "other.obj", "--out-dir", "out", "--summary", "strip.obj"])
    assert code == EXIT_USAGE and "would overwrite the input mesh" in err, err
    code, err = _invoke(["strip.obj", "other.obj", "--out-dir", "out", "--summary",
                         "out/strip.glb"])
    assert code == EXIT_USAGE and "would overwrite" in err, err
    assert _snapshot(folder) == before


def test_a_failed_picture_write_leaves_the_earlier_result(folder, monkeypatch):
    """The mesh, pictures and metrics are placed together: when one cannot
    be written, none is, and the files they would replace stay."""
    from hlle_uv.formats import atomic

    real_replace = os.replace
    calls = {"n": 0}

    def full_disk_on_the_second(src, dst):
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError(28, "No space left on device")
        return real_replace(src, dst)

    before = _snapshot(folder)
    monkeypatch.setattr(atomic.os, "replace", full_disk_on_the_second)
    code, err = _invoke(["strip.obj", "-o", "old.glb", "--uv-plot", "uv.png", "--metrics",
                         "m.json", "-q"])
    monkeypatch.undo()
    assert code == EXIT_INPUT and "No space left on device" in err and err.count("\n") == 1
    assert _snapshot(folder) == before


def test_a_batch_summary_may_go_into_the_new_out_dir(folder):
    shutil.copy(folder / "strip.obj", folder / "other.obj")
    code, err = _invoke(["strip.obj", "other.obj", "--out-dir", "new/sub", "--summary",
                         "new/sub/summary.json", "-q", "--refine", "none"])
    assert code == EXIT_OK, err
    assert (folder / "new" / "sub" / "summary.json").exists()


def test_a_batch_summary_in_a_missing_folder_is_exit_1_before_work(folder):
    shutil.copy(folder / "strip.obj", folder / "other.obj")
    code, err = _invoke(["strip.obj", "other.obj", "--out-dir", "out", "--summary",
                         "missing/summary.json"])
    assert code == EXIT_INPUT and "folder missing does not exist" in err
    assert not list((folder / "out").glob("*.glb"))
