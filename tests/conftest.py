"""Shared fixtures: where the reference meshes live, and skipping without them."""

from __future__ import annotations

import os
from pathlib import Path

# The command line runs with one BLAS thread (see hlle_uv.cli); so do the
# tests, which call the API in-process.  Set before numpy is imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import pytest

REPO = Path(__file__).resolve().parents[1]


def _shared_meshes() -> Path:
    env = os.environ.get("HLLE_UV_SHARED_MESHES")
    if env:
        return Path(env)
    return REPO.parent / "shared" / "meshes"


SHARED_MESHES = _shared_meshes()


@pytest.fixture(scope="session")
def shared_meshes() -> Path:
    """The ``../shared/meshes`` folder; the test is skipped where it is absent."""
    if not SHARED_MESHES.is_dir():
        pytest.skip(f"reference meshes not found at {SHARED_MESHES}")
    return SHARED_MESHES


def shared_mesh_files(kind: str):
    """Reference meshes of one kind (``open``, ``closed``, ``messy``), sorted."""
    folder = SHARED_MESHES / kind
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in {".obj", ".off", ".ply", ".stl", ".glb"})


def pytest_collection_modifyitems(items):
    """Tests against peer tools (tests/oracle/: libigl, Blender) are marked
    ``slow``: ``pytest -m "not slow"`` leaves them out of a quick run, the
    README's test command runs them."""
    for item in items:
        if "/tests/oracle/" in item.path.as_posix():
            item.add_marker(pytest.mark.slow)
