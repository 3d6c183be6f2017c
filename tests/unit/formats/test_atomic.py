"""All-or-nothing writes: nothing half-written, nothing left by a killed run,
links written through, devices written in place."""

import os
import stat
import subprocess
import sys
import textwrap

import pytest

from hlle_uv.errors import InputError
from hlle_uv.formats import atomic

# A child that starts writing a 4 MB file and is SIGKILLed half way.
_KILLED_WRITER = textwrap.dedent("""
    import os, signal, sys
    from hlle_uv.formats import atomic
    if sys.argv[2] == "named":
        del os.O_TMPFILE  # as on a file system without anonymous files
    real = atomic._write_all
    def half_then_die(fd, blob):
        real(fd, blob[: len(blob) // 2])
        os.kill(os.getpid(), signal.SIGKILL)
    atomic._write_all = half_then_die
    atomic.write_bytes(sys.argv[1], b"x" * (4 << 20))
""")


def _killed_write(path, how):
    proc = subprocess.run([sys.executable, "-c", _KILLED_WRITER, str(path), how],
                          capture_output=True, timeout=60, check=False)
    assert proc.returncode == -9, proc.stderr


def test_a_killed_run_leaves_no_file(tmp_path):
    _killed_write(tmp_path / "out.glb", "anonymous")
    assert list(tmp_path.iterdir()) == []


def test_a_killed_runs_named_temporary_is_removed_by_the_next_write(tmp_path):
    _killed_write(tmp_path / "out.glb", "named")
    left = [p.name for p in tmp_path.iterdir()]
    assert len(left) == 1 and left[0].endswith(".hlle-uv.tmp")
    atomic.write_bytes(tmp_path / "other.json", b"{}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["other.json"]


def test_a_live_processes_temporary_is_kept(tmp_path):
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        name = f".out.glb.{sleeper.pid}.hlle-uv.tmp"
        (tmp_path / name).write_bytes(b"in progress")
        atomic.write_bytes(tmp_path / "other.json", b"{}")
        assert (tmp_path / name).exists()
    finally:
        sleeper.kill()
        sleeper.wait()


def test_new_files_get_the_usual_permissions(tmp_path):
    mask = os.umask(0o022)
    os.umask(mask)
    atomic.write_bytes(tmp_path / "a.json", b"{}")
    assert stat.S_IMODE(os.stat(tmp_path / "a.json").st_mode) == 0o666 & ~mask


def test_a_symlink_is_written_through(tmp_path):
    target = tmp_path / "real" / "metrics.json"
    target.parent.mkdir()
    target.write_bytes(b"old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    atomic.write_bytes(link, b"new")
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert target.read_bytes() == b"new"


def test_a_dangling_symlink_creates_its_target(tmp_path):
    link = tmp_path / "link.json"
    link.symlink_to(tmp_path / "made.json")
    atomic.write_bytes(link, b"{}")
    assert link.is_symlink() and (tmp_path / "made.json").read_bytes() == b"{}"


def test_a_character_device_is_written_in_place():
    atomic.write_bytes("/dev/null", b"anything")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_dev_stdout_reaches_the_pipe():
    code = "from hlle_uv.formats import atomic; atomic.write_bytes('/dev/stdout', b'through the pipe')"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=60,
                          check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == b"through the pipe"


def test_a_folder_is_refused(tmp_path):
    with pytest.raises(InputError, match="is a folder"):
        atomic.write_bytes(tmp_path, b"{}")


def test_a_missing_folder_is_one_clear_error(tmp_path):
    with pytest.raises(InputError, match="^cannot write .*No such file or directory$"):
        atomic.write_bytes(tmp_path / "missing" / "a.json", b"{}")
    assert list(tmp_path.iterdir()) == []


def test_a_failed_write_restores_the_files_it_replaced(tmp_path, monkeypatch):
    (tmp_path / "a.obj").write_bytes(b"old a")
    (tmp_path / "a.mtl").write_bytes(b"old mtl")
    real_replace = os.replace
    calls = {"n": 0}

    def flaky(src, dst):
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError(28, "No space left on device")
        return real_replace(src, dst)

    monkeypatch.setattr(atomic.os, "replace", flaky)
    with pytest.raises(InputError, match="No space left on device"):
        atomic.write_files(tmp_path, {"a.obj": b"new a", "a.mtl": b"new mtl", "a.png": b"png"})
    monkeypatch.undo()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mtl", "a.obj"]
    assert (tmp_path / "a.obj").read_bytes() == b"old a"
    assert (tmp_path / "a.mtl").read_bytes() == b"old mtl"


def test_files_in_several_folders_are_written_together(tmp_path):
    (tmp_path / "x").mkdir()
    written = atomic.write_all({tmp_path / "m.glb": b"mesh", tmp_path / "x" / "m.json": b"{}"})
    assert written == [tmp_path / "m.glb", tmp_path / "x" / "m.json"]
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["m.glb", "m.json", "x"]
