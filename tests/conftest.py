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


def sphere_with_holes(n=1500, opening=25.0, holes=((60, 0), (90, 120), (100, 240), (130, 60)),
                       radius=18.0):
    """A unit sphere open at the north pole (``opening`` degrees) with round holes.

    Nearly closed and curved the same way everywhere: HLLE's map of it
    folds over, and refinement from that map does not reach a valid one.
    """
    import numpy as np
    from scipy.spatial import ConvexHull

    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = np.pi * (1 + 5 ** 0.5) * k
    r = np.sqrt(1 - z * z)
    p = np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
    f = ConvexHull(p).simplices.astype(np.int64)
    a, b, c = p[f[:, 0]], p[f[:, 1]], p[f[:, 2]]
    inward = np.einsum("ij,ij->i", np.cross(b - a, c - a), a + b + c) < 0
    f[inward] = f[inward][:, ::-1]
    # Vertices, not faces, are removed, so no two fans touch at one vertex.
    keep = p[:, 2] < np.cos(np.deg2rad(opening))
    for theta, phi in holes:
        t, q = np.deg2rad(theta), np.deg2rad(phi)
        centre = np.array([np.sin(t) * np.cos(q), np.sin(t) * np.sin(q), np.cos(t)])
        keep &= p @ centre < np.cos(np.deg2rad(radius))
    f = f[np.all(keep[f], axis=1)]
    used = np.unique(f)
    index = np.full(n, -1)
    index[used] = np.arange(len(used))
    return p[used], index[f]
