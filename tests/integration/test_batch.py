"""Batch mode of the main command: JSON lines, exit codes, -j, Ctrl-C, Dask."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import REPO

from hlle_uv.cli import main
from hlle_uv.errors import EXIT_GATE, EXIT_INPUT, EXIT_OK, EXIT_SOLVER, EXIT_USAGE
from hlle_uv.formats import load_uv_mesh

SAMPLES = sorted((REPO / "sample_meshes").glob("*.obj"))


@pytest.fixture()
def runner():
    return CliRunner()


@pytest.fixture()
def inputs(tmp_path):
    """The bundled samples plus one broken file, in a folder of their own."""
    folder = tmp_path / "in"
    folder.mkdir()
    for path in SAMPLES:
        shutil.copy(path, folder / path.name)
    (folder / "broken.off").write_text("OFF\n3 1 0\n0 0 0\n")
    return folder


def _batch(runner, args):
    result = runner.invoke(main, [str(a) for a in args])
    lines = [json.loads(line) for line in result.stdout.splitlines()]
    return result, lines


def _outputs(folder):
    return {p.name: p.read_bytes() for p in sorted(Path(folder).iterdir())}


def test_batch_lines_exit_code_and_identical_outputs_for_any_j(runner, inputs, tmp_path):
    files = sorted(inputs.iterdir())
    r1, lines1 = _batch(runner, [*files, "--out-dir", tmp_path / "j1", "-j", "1", "-q"])
    r2, lines2 = _batch(runner, [*files, "--out-dir", tmp_path / "j2", "-j", "2",
                                 "--summary", tmp_path / "summary.json", "-q"])
    for result, lines in ((r1, lines1), (r2, lines2)):
        # A bad input is exit code 1, and it does not stop the others.
        assert result.exit_code == EXIT_INPUT, result.output
        assert [line["input"] for line in lines] == [str(f) for f in files]
        broken = [line for line in lines if line["status"] == "error"]
        assert len(broken) == 1 and broken[0]["input"].endswith("broken.off")
        assert broken[0]["exit_code"] == EXIT_INPUT and "truncated" in broken[0]["error"]
        assert broken[0]["output"] is None and broken[0]["metrics"] is None
        for line in lines:
            assert set(line) == {"input", "output", "status", "exit_code", "error",
                                 "metrics", "seconds"}
        assert "broken.off" in result.stderr
    ok = [line for line in lines2 if line["status"] == "ok"]
    assert len(ok) == len(SAMPLES)
    assert all(line["metrics"]["flipped"] == 0 and line["metrics"]["seams"] == 0 for line in ok)
    assert all(line["output"].endswith(".glb") for line in ok)
    assert _outputs(tmp_path / "j1") == _outputs(tmp_path / "j2")
    assert sorted(_outputs(tmp_path / "j1")) == sorted(p.stem + ".glb" for p in SAMPLES)

    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["exit_code"] == EXIT_INPUT and summary["counts"] == {
        "ok": len(SAMPLES), "gate": 0, "error": 1}
    # The summary is a baseline for compare, against itself or the lines.
    (tmp_path / "lines.jsonl").write_text(r1.stdout)
    result = runner.invoke(main, ["compare", str(tmp_path / "summary.json"),
                                  str(tmp_path / "lines.jsonl")])
    assert result.exit_code == EXIT_OK, result.output


def test_folder_input_obj_format_and_gates(runner, inputs, tmp_path):
    out = tmp_path / "out"
    result, lines = _batch(runner, [inputs, "--out-dir", out, "--format", "obj",
                                    "--max-stretch", "1", "-q"])
    # No real map is an exact isometry: every readable file exceeds the gate.
    statuses = {Path(line["input"]).name: line["status"] for line in lines}
    assert statuses == {**{p.name: "gate" for p in SAMPLES}, "broken.off": "error"}
    gated = [line for line in lines if line["status"] == "gate"]
    assert all(line["exit_code"] == EXIT_GATE for line in gated)
    assert all("stretch_l2" in line["error"] for line in gated)
    # Gated outputs are still written; the worst code wins (3 over 1).
    for line in gated:
        assert Path(line["output"]).exists()
    assert result.exit_code == EXIT_GATE
    assert {p.suffix for p in out.iterdir()} == {".obj", ".mtl", ".png"}


def test_single_input_gates(runner, tmp_path):
    out = tmp_path / "o.glb"
    result = runner.invoke(main, [str(SAMPLES[0]), "-o", str(out), "--max-flipped", "0",
                                  "--max-overlap", "0", "-q"])
    assert result.exit_code == EXIT_OK
    result = runner.invoke(main, [str(SAMPLES[0]), "-o", str(out), "--max-stretch", "1", "-q"])
    assert result.exit_code == EXIT_GATE and out.exists()
    assert result.stderr.strip().startswith("hlle-uv: gate: ") and "stretch_l2" in result.stderr


@pytest.mark.parametrize("extra", [["-o", "x.glb", "--out-dir", "d"], ["--metrics", "m.json", "--out-dir", "d"],
                                   [], ["--out-dir", "d", "-j", "0"]],
                         ids=["output", "metrics", "no-out-dir", "jobs-0"])
def test_batch_usage_errors(runner, tmp_path, monkeypatch, extra):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(main, [str(SAMPLES[0]), str(SAMPLES[1]), *extra])
    assert result.exit_code == EXIT_USAGE
    assert list(tmp_path.iterdir()) == []


def test_same_stem_twice_is_usage(runner, tmp_path):
    other = tmp_path / "a" / SAMPLES[0].name
    other.parent.mkdir()
    shutil.copy(SAMPLES[0], other)
    result = runner.invoke(main, [str(SAMPLES[0]), str(other), "--out-dir", str(tmp_path / "o")])
    assert result.exit_code == EXIT_USAGE and "both write" in result.stderr
    result = runner.invoke(main, [str(SAMPLES[0]), "--summary", "s.json"])
    assert result.exit_code == EXIT_USAGE


def test_ctrl_c_stops_cleanly(tmp_path):
    """Ctrl-C stops a batch with exit 130, no traceback, no partial file."""
    env = dict(os.environ)
    folder = tmp_path / "in"
    folder.mkdir()
    for i in range(30):
        shutil.copy(SAMPLES[i % len(SAMPLES)], folder / f"m{i:02d}.obj")
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-c", "from hlle_uv.cli import main; main()", str(folder),
         "--out-dir", str(out), "-j", "2", "--summary", str(tmp_path / "s.json")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True, text=True, env=env,
        # As from a terminal: a run started in the background of a script
        # inherits an ignored SIGINT, which Python (rightly) keeps ignoring.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # noqa: PLW1509 (restores SIGINT)
    # Wait until the first file is done, then Ctrl-C the whole process group
    # as a terminal does.
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (out.is_dir() and any(out.glob("*.glb"))):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    leftovers = sorted(p.name for p in out.iterdir())
    assert not [n for n in leftovers if n.endswith(".tmp") or n.startswith(".")]
    assert len(leftovers) < 30
    for name in leftovers:  # every file there is complete
        load_uv_mesh(out / name)
    for line in stdout.splitlines():
        json.loads(line)
    assert not (tmp_path / "s.json").exists()


def test_dask_local_cluster_matches_j1(runner, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    files = SAMPLES
    r1, _ = _batch(runner, [*files, "--out-dir", tmp_path / "j1", "-q"])
    assert r1.exit_code == EXIT_OK
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        result, lines = _batch(runner, [*files, "--out-dir", tmp_path / "dask",
                                        "--dask", cluster.scheduler_address, "-q"])
    assert result.exit_code == EXIT_OK, result.output
    assert [line["status"] for line in lines] == ["ok"] * len(files)
    assert _outputs(tmp_path / "j1") == _outputs(tmp_path / "dask")


def test_dask_unreachable_scheduler(runner, tmp_path, monkeypatch):
    pytest.importorskip("dask.distributed")
    monkeypatch.setattr("hlle_uv.app.dask.DASK_CONNECT_TIMEOUT", "1s")
    result = runner.invoke(main, [str(SAMPLES[0]), "--out-dir", str(tmp_path / "o"),
                                  "--dask", "tcp://127.0.0.1:1", "-q"])
    assert result.exit_code == EXIT_INPUT
    assert len(result.stderr.strip().splitlines()) == 1 and "Dask scheduler" in result.stderr


def test_dask_missing_says_how_to_install_it(runner, tmp_path, monkeypatch):
    """The hint is a command that installs Dask into any environment (hlle-uv
    is on no package index, so 'hlle-uv[dask]' alone would name nothing)."""
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    result = runner.invoke(main, [str(SAMPLES[0]), "--out-dir", str(tmp_path / "o"),
                                  "--dask", "tcp://127.0.0.1:1", "-q"])
    assert result.exit_code == EXIT_USAGE
    with open(REPO / "pyproject.toml", "rb") as f:
        (extra,) = tomllib.load(f)["project"]["optional-dependencies"]["dask"]
    assert f"pip install '{extra}'" in result.stderr
    assert "'hlle-uv[dask]'" not in result.stderr


def _copies(folder, n):
    folder.mkdir()
    for i in range(n):
        shutil.copy(SAMPLES[i % len(SAMPLES)], folder / f"m{i}.obj")
    return sorted(folder.iterdir())


@pytest.mark.parametrize("jobs", [1, 2])
def test_killed_worker_fails_only_its_file(runner, tmp_path, monkeypatch, jobs):
    """A worker SIGKILLed (as by the OOM killer) fails its own file; the rest run."""
    files = _copies(tmp_path / "in", 6)
    out = tmp_path / "out"
    out.mkdir()
    # A half-written output of the dead task, and a stray temporary of
    # another file that the clean-up must not touch.
    (out / ".m2.glb.dead0001.tmp").write_bytes(b"partial")
    (out / ".m5.glb.keep0001.tmp").write_bytes(b"not ours")
    monkeypatch.setenv("HLLE_UV_TEST_KILL", "m2")
    result, lines = _batch(runner, [*files, "--out-dir", out, "-j", jobs, "-q",
                                    "--summary", tmp_path / "s.json"])
    assert result.exit_code == EXIT_SOLVER, result.output
    assert [line["input"] for line in lines] == [str(f) for f in files]
    status = {Path(line["input"]).stem: line["status"] for line in lines}
    assert status == {"m0": "ok", "m1": "ok", "m2": "error", "m3": "ok", "m4": "ok", "m5": "ok"}
    dead = lines[2]
    assert dead["exit_code"] == EXIT_SOLVER and dead["output"] is None
    assert "worker died (killed by signal 9" in dead["error"]
    assert "m2.obj" in result.stderr and "worker died" in result.stderr
    for line in lines:
        if line["status"] == "ok":
            load_uv_mesh(line["output"])
    assert sorted(p.name for p in out.iterdir()) == [
        ".m5.glb.keep0001.tmp", "m0.glb", "m1.glb", "m3.glb", "m4.glb", "m5.glb"]
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["exit_code"] == EXIT_SOLVER and summary["n_files"] == 6
    assert summary["counts"] == {"ok": 5, "gate": 0, "error": 1}


def test_workers_that_cannot_start_fail_the_files_and_end(runner, tmp_path, monkeypatch):
    """Workers dying before taking a task up (a broken Python) do not respawn for ever."""
    files = _copies(tmp_path / "in", 4)
    # A Python that cannot find its standard library exits at once.
    monkeypatch.setenv("PYTHONHOME", str(tmp_path / "nowhere"))
    result, lines = _batch(runner, [*files, "--out-dir", tmp_path / "out", "-j", "2", "-q"])
    assert result.exit_code == EXIT_SOLVER
    assert [line["input"] for line in lines] == [str(f) for f in files]
    assert all(line["status"] == "error" for line in lines)
    assert all(line["error"].startswith("no worker process could start (exit code")
               for line in lines)


def test_folder_scan_skips_hidden_files_and_reports_odd_entries(runner, tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    shutil.copy(SAMPLES[0], folder / "m0.obj")
    shutil.copy(SAMPLES[0], folder / "._m0.obj")   # a macOS resource fork
    (folder / "notes.txt").write_text("not a mesh")
    (folder / "sub.obj").mkdir()
    (folder / "gone.ply").symlink_to(tmp_path / "nowhere.ply")
    os.mkfifo(folder / "pipe.off")
    result, lines = _batch(runner, [folder, "--out-dir", tmp_path / "out", "-q"])
    assert result.exit_code == EXIT_INPUT, result.output
    found = {Path(line["input"]).name: line for line in lines}
    assert sorted(found) == ["gone.ply", "m0.obj", "pipe.off"]
    assert found["m0.obj"]["status"] == "ok"
    assert found["gone.ply"]["error"].startswith("broken symbolic link")
    assert found["pipe.off"]["error"] == "not a regular file (a FIFO)"
    assert all(found[n]["exit_code"] == EXIT_INPUT for n in ("gone.ply", "pipe.off"))


def test_fifo_given_as_input_fails_instead_of_blocking(runner, tmp_path):
    os.mkfifo(tmp_path / "pipe.obj")
    result, lines = _batch(runner, [tmp_path / "pipe.obj", SAMPLES[0], "--out-dir",
                                    tmp_path / "out", "-q"])
    assert result.exit_code == EXIT_INPUT
    assert [line["status"] for line in lines] == ["error", "ok"]


def test_unlistable_folder_is_one_line(runner, tmp_path, monkeypatch):
    (tmp_path / "in").mkdir()

    def refuse(self):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(Path, "iterdir", refuse)
    result = runner.invoke(main, [str(tmp_path / "in"), "--out-dir", str(tmp_path / "out")])
    assert result.exit_code == EXIT_INPUT and isinstance(result.exception, SystemExit)
    listed = tmp_path / "in"
    assert result.stderr.strip() == f"hlle-uv: error: cannot list {listed}: Permission denied"


def test_outputs_that_collide_or_overwrite_an_input_are_usage(runner, tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    shutil.copy(SAMPLES[0], tmp_path / "a" / "x.obj")
    shutil.copy(SAMPLES[0], tmp_path / "b" / "x.ply")
    shutil.copy(SAMPLES[1], tmp_path / "b" / "X.obj")
    out = tmp_path / "out"
    for pair, word in (((tmp_path / "a" / "x.obj", tmp_path / "b" / "x.ply"), "both write"),
                       # Same name but for case: one file on macOS and Windows.
                       ((tmp_path / "a" / "x.obj", tmp_path / "b" / "X.obj"), "both write")):
        result = runner.invoke(main, [*map(str, pair), "--out-dir", str(out)])
        assert result.exit_code == EXIT_USAGE, result.output
        assert word in result.stderr and len(result.stderr.strip().splitlines()) == 1
        assert not out.exists()
    # A folder batch into itself would replace its own .glb inputs.
    shutil.copy(SAMPLES[0], tmp_path / "b" / "y.glb")
    (tmp_path / "b" / "x.ply").unlink()
    (tmp_path / "b" / "X.obj").unlink()
    before = (tmp_path / "b" / "y.glb").read_bytes()
    result = runner.invoke(main, [str(tmp_path / "b"), "--out-dir", str(tmp_path / "b")])
    assert result.exit_code == EXIT_USAGE and "would overwrite" in result.stderr
    assert (tmp_path / "b" / "y.glb").read_bytes() == before


def test_temporaries_are_matched_by_exact_name(tmp_path):
    from hlle_uv.app.batch import plan
    from hlle_uv.app.pool import remove_temporaries

    tasks = plan(["in/scan[1].obj", "in/*.obj"], tmp_path, fmt="obj", options={},
                 gates={}, log_level=0)
    names = [".scan[1].obj.a1.tmp", ".scan[1].png.b2.tmp", ".*.mtl.c3.tmp",
             ".scan1.obj.d4.tmp", ".other.obj.e5.tmp", ".scan[1].obj.extra.glb"]
    for name in names:
        (tmp_path / name).write_bytes(b"")
    remove_temporaries(tasks[:1])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [".*.mtl.c3.tmp", ".scan1.obj.d4.tmp", ".other.obj.e5.tmp", ".scan[1].obj.extra.glb"])
    remove_temporaries(tasks[1:])
    assert ".*.mtl.c3.tmp" not in {p.name for p in tmp_path.iterdir()}
    assert ".other.obj.e5.tmp" in {p.name for p in tmp_path.iterdir()}


def test_failing_emit_stops_the_workers(tmp_path):
    """An exception in the parent (stdout a closed pipe) leaves no worker running."""
    import multiprocessing

    from hlle_uv.app.batch import plan
    from hlle_uv.app.pool import run_pool

    files = _copies(tmp_path / "in", 4)
    tasks = plan([str(f) for f in files], tmp_path / "out", fmt="glb", options={}, gates={},
                 log_level=0)
    (tmp_path / "out").mkdir()

    def emit(record):
        raise BrokenPipeError(32, "Broken pipe")

    with pytest.raises(BrokenPipeError):
        run_pool(tasks, jobs=2, emit=emit)
    assert multiprocessing.active_children() == []


def test_out_dir_that_is_a_file(runner, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("keep")
    result = runner.invoke(main, [str(SAMPLES[0]), "--out-dir", str(afile)])
    assert result.exit_code == EXIT_USAGE and "is a file" in result.stderr
    result = runner.invoke(main, [str(SAMPLES[0]), "--out-dir", str(afile / "sub")])
    assert result.exit_code == EXIT_INPUT and isinstance(result.exception, SystemExit)
    below = afile / "sub"
    assert result.stderr.strip() == f"hlle-uv: error: cannot create {below}: Not a directory"
    assert afile.read_text() == "keep"


def _workers(pid):
    """PIDs of the batch worker processes of PID (Linux /proc)."""
    try:
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        pytest.skip("no /proc/PID/task/PID/children here")
    # Not multiprocessing's resource tracker, which ends on its own.
    return [int(c) for c in children
            if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes()]


def test_sigterm_to_the_parent_stops_the_workers(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    for i in range(30):
        shutil.copy(SAMPLES[i % len(SAMPLES)], folder / f"m{i:02d}.obj")
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-c", "from hlle_uv.cli import main; main()", str(folder),
         "--out-dir", str(out), "-j", "2"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (out.is_dir() and any(out.glob("*.glb"))):
        time.sleep(0.05)
    workers = _workers(proc.pid)
    assert workers
    proc.terminate()  # the parent only, not its process group
    _stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in stderr and "Traceback" not in stderr
    assert not any(Path(f"/proc/{pid}").exists() for pid in workers)
    leftovers = sorted(p.name for p in out.iterdir())
    assert not [n for n in leftovers if n.startswith(".")] and len(leftovers) < 30
    for name in leftovers:
        load_uv_mesh(out / name)


def test_a_folding_map_is_exit_3_by_default(runner, tmp_path):
    """A written map with flipped triangles or crossing boundary edges is no
    valid texture map: exit 3 by default, output written; the gates relax."""
    from test_fuzz import mutated

    _, data = mutated("glb", 8)  # a fuzzed sheet whose raw HLLE map folds
    path = tmp_path / "folds.glb"
    path.write_bytes(data)
    out = tmp_path / "o.glb"
    result = runner.invoke(main, [str(path), "-o", str(out), "--refine", "none", "-q"])
    assert result.exit_code == EXIT_GATE and out.exists()
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith("hlle-uv: gate: ") and "flipped" in last
    result = runner.invoke(main, [str(path), "-o", str(out), "--refine", "none", "-q",
                                  "--max-flipped", "1000", "--max-crossings", "1000"])
    assert result.exit_code == EXIT_OK, result.stderr


def test_gate_failures_counts_crossings():
    from hlle_uv.app.gates import gate_failures

    assert gate_failures({"flipped": 0, "boundary_intersections": 2}, max_crossings=0) == [
        "boundary_intersections 2 > 0"]
    assert gate_failures({"flipped": 0}, max_crossings=0) == []
    assert gate_failures({"flipped": 3}, max_flipped=3) == []
