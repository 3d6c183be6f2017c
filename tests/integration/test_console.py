"""The installed ``hlle-uv`` console script, run as users and scripts run it:
as a process, several at once on busy cores, on unusual input."""

import json
import multiprocessing
import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from conftest import REPO

from hlle_uv.errors import EXIT_INPUT, EXIT_OK, EXIT_USAGE

SAMPLE = REPO / "sample_meshes" / "strip_7holes.obj"


def _script():
    beside = Path(sys.executable).with_name("hlle-uv")
    return str(beside) if beside.exists() else shutil.which("hlle-uv")


SCRIPT = _script()
pytestmark = pytest.mark.skipif(SCRIPT is None, reason="the hlle-uv console script is not installed")


def _hlle_uv(*args, cwd=None, timeout=300, **kwargs):
    return subprocess.run([SCRIPT, *map(str, args)], capture_output=True, text=True, cwd=cwd,
                          timeout=timeout, check=False, **kwargs)


def _spin():
    while True:
        pass


def test_the_script_maps_the_sample(tmp_path):
    proc = _hlle_uv(SAMPLE, "-o", tmp_path / "s.glb", "--metrics", "-", "-q")
    assert proc.returncode == EXIT_OK, proc.stderr
    metrics = json.loads(proc.stdout)
    assert metrics["flipped"] == 0 and metrics["output"] == str(tmp_path / "s.glb")
    assert proc.stderr == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.glb"]


def test_parallel_runs_on_busy_cores_all_succeed(tmp_path):
    """Twelve processes, four at a time, beside two that spin on the CPU."""
    spinners = [multiprocessing.Process(target=_spin, daemon=True) for _ in range(2)]
    for spinner in spinners:
        spinner.start()
    try:
        with ThreadPoolExecutor(4) as pool:
            procs = list(pool.map(
                lambda i: _hlle_uv(SAMPLE, "-o", tmp_path / f"s{i}.glb", "-q", timeout=600),
                range(12)))
    finally:
        for spinner in spinners:
            spinner.terminate()
    failed = [(p.returncode, p.stderr) for p in procs if p.returncode != 0 or p.stderr]
    assert failed == []
    sizes = {(tmp_path / f"s{i}.glb").stat().st_size for i in range(12)}
    assert len(sizes) == 1  # the same map every time


@pytest.mark.parametrize("case", ["missing", "folder", "fifo", "dev-zero", "usage", "collision"])
def test_bad_input_exit_codes_and_one_line(tmp_path, case):
    if case == "fifo":
        os.mkfifo(tmp_path / "pipe.obj")
    args = {"missing": [tmp_path / "none.obj"],
            "folder": [tmp_path, "-o", tmp_path / "x.glb"],
            "fifo": [tmp_path / "pipe.obj", "-o", tmp_path / "x.glb"],
            "dev-zero": ["/dev/zero", "-o", tmp_path / "x.glb"],
            "usage": [SAMPLE, "--margin", "0.7"],
            "collision": [SAMPLE, "-o", tmp_path / "x.glb", "--metrics", tmp_path / "x.glb"]}[case]
    # A FIFO or /dev/zero must be refused at once; the timeout only keeps a
    # regression from hanging the suite.
    proc = _hlle_uv(*args, cwd=tmp_path, timeout=60)
    expected = EXIT_USAGE if case in ("usage", "collision") else EXIT_INPUT
    # A folder of meshes is a batch: it says so in one line, with exit 2.
    if case == "folder":
        expected = EXIT_USAGE
    assert proc.returncode == expected, proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("hlle-uv: error: ")
    assert "Traceback" not in proc.stderr and proc.stdout == ""
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == (["pipe.obj"] if case == "fifo" else [])


def test_a_full_disk_on_stdout_is_one_line_and_exit_1(tmp_path):
    with open("/dev/full", "w") as full:
        proc = subprocess.run([SCRIPT, str(SAMPLE), "-o", str(tmp_path / "s.glb"), "--metrics",
                               "-", "-q"], stdout=full, stderr=subprocess.PIPE, text=True,
                              timeout=300, check=False)
    assert proc.returncode == EXIT_INPUT
    assert proc.stderr.count("\n") == 1
    assert "cannot write to standard output: No space left on device" in proc.stderr


def test_version_and_help(tmp_path):
    proc = _hlle_uv("--version")
    assert proc.returncode == 0 and proc.stdout.startswith("hlle-uv, version ")
    proc = _hlle_uv("--help")
    assert proc.returncode == 0 and "Usage: hlle-uv" in proc.stdout
