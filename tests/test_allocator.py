"""The command-line process keeps freed memory for reuse (glibc only)."""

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
