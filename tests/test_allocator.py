"""The command-line process keeps freed memory for reuse (glibc only) and
asks for no transparent huge pages."""

import os
import platform
import subprocess
import sys

import pytest

from hlle_uv import allocator

glibc = pytest.mark.skipif(not sys.platform.startswith("linux") or platform.libc_ver()[0] != "glibc",
                           reason="mallopt settings are glibc's")

PROBE = """
import sys
import numpy as np
from hlle_uv import allocator

def rss_mb():
    return int(open('/proc/self/statm').read().split()[1]) * 4096 / 2**20

applied = allocator.keep_freed_memory()
base = rss_mb()
block = np.ones(25_000_000)  # 200 MB, touched
del block
print(applied, round(rss_mb() - base))
"""


def _probe(**env):
    clean = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    out = subprocess.run([sys.executable, "-c", PROBE], env=dict(clean, **env),
                         capture_output=True, text=True, check=True).stdout.split()
    return out[0] == "True", int(out[1])


@glibc
def test_freed_memory_stays_in_the_process():
    applied, kept_mb = _probe()
    assert applied
    assert kept_mb >= 150


@glibc
def test_a_malloc_variable_leaves_the_allocator_alone():
    applied, kept_mb = _probe(MALLOC_ARENA_TEST="8")
    assert not applied
    assert kept_mb < 50  # glibc unmapped the block as usual


def test_does_nothing_when_the_user_tuned_malloc(monkeypatch):
    monkeypatch.setenv("MALLOC_ARENA_MAX", "2")
    assert allocator.keep_freed_memory() is False


HUGE_PAGE_PROBE = """
import sys
from hlle_uv import allocator

applied = allocator.avoid_huge_page_stalls() if sys.argv[1] == "off" else None
import numpy as np

block = np.ones(64_000_000)  # 512 MB, touched: numpy asks for huge pages on it
kb = 0
for line in open("/proc/self/smaps_rollup"):
    if line.startswith("AnonHugePages:"):
        kb = int(line.split()[1])
print(applied, kb)
"""


def _huge_page_probe(mode, **env):
    clean = {k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}
    out = subprocess.run([sys.executable, "-c", HUGE_PAGE_PROBE, mode], env=dict(clean, **env),
                         capture_output=True, text=True, check=True).stdout.split()
    return out[0], int(out[1])


def _numpy_gets_huge_pages():
    try:
        setting = open("/sys/kernel/mm/transparent_hugepage/enabled").read()
    except OSError:
        return False
    return "[never]" not in setting and os.path.exists("/proc/self/smaps_rollup")


@pytest.mark.skipif(not _numpy_gets_huge_pages(), reason="no transparent huge pages here")
def test_numpy_stops_asking_for_huge_pages():
    _, default_kb = _huge_page_probe("default")
    if default_kb == 0:
        pytest.skip("the kernel gave numpy no huge pages even when asked")
    applied, kb = _huge_page_probe("off")
    assert applied == "True"
    assert kb < default_kb // 8


def test_the_users_huge_page_choice_stands(monkeypatch):
    monkeypatch.setenv("NUMPY_MADVISE_HUGEPAGE", "1")
    assert allocator.avoid_huge_page_stalls() is False


PREFAULT_PROBE = """
import numpy as np
from hlle_uv import allocator

def rss_mb():
    return int(open('/proc/self/statm').read().split()[1]) * 4096 / 2**20

allocator.tune_process()
base = rss_mb()
thread = allocator.prefault_heap(256 << 20)
thread.join()
touched = rss_mb() - base
arrays = [np.ones(4_000_000) for _ in range(6)]  # 192 MB in 32 MB arrays, touched
print(round(touched), round(rss_mb() - base - touched))
"""


@glibc
def test_prefaulted_pages_serve_the_next_arrays():
    """The touched block stays in the process, and arrays carved from it
    fault in (almost) nothing new."""
    clean = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    out = subprocess.run([sys.executable, "-c", PREFAULT_PROBE], env=clean,
                         capture_output=True, text=True, check=True).stdout.split()
    touched, more = int(out[0]), int(out[1])
    assert touched >= 240
    assert more < 40


def test_prefault_is_sized_by_the_file_and_skipped_for_small_ones(tmp_path, monkeypatch):
    small = tmp_path / "small.obj"
    small.write_bytes(b"v 0 0 0\n" * 1000)
    assert allocator.expected_growth(small) == 22 * 8000
    assert allocator.expected_growth(tmp_path / "missing.obj") == 0
    assert allocator.expected_growth(tmp_path / "small.xyz") == 0
    assert allocator.prefault_for(small) is None
    # Without freed memory kept (a library's process), nothing is touched.
    monkeypatch.setattr(allocator, "_KEEPS_FREED_MEMORY", False)
    assert allocator.prefault_heap(1 << 30) is None
