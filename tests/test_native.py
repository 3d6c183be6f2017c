"""The compiled loops: their build, their loading, and the checks around them."""

import ctypes
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hlle_uv import native

ROOT = Path(__file__).resolve().parents[1]


def _ext_modules():
    with open(ROOT / "pyproject.toml", "rb") as f:
        return tomllib.load(f)["tool"]["setuptools"]["ext-modules"]


def test_pyproject_builds_every_module_with_the_documented_flags():
    """``pip install`` (pyproject's ext-modules) and ``python -m hlle_uv.native``
    build the same libraries from the same files with the same flags."""
    extensions = {e["name"]: e for e in _ext_modules()}
    assert sorted(extensions) == sorted(f"hlle_uv._native_{m}" for m in native.MODULES)
    sources = sorted(p.stem for p in (ROOT / "hlle_uv" / "native").glob("*.c"))
    assert sources == sorted(native.MODULES)
    for module in native.MODULES:
        extension = extensions[f"hlle_uv._native_{module}"]
        assert extension["sources"] == [f"hlle_uv/native/{module}.c"]
        assert tuple(extension["extra-compile-args"]) == native.COMPILE_ARGS
        assert "hlle_uv/native/common.h" in extension["depends"]


def test_every_library_is_built_and_loads():
    for module in native.MODULES:
        assert native.library_path(module) is not None, module
        native.load(module)


def test_a_missing_library_says_how_to_build_it(monkeypatch):
    monkeypatch.setattr(native, "library_path", lambda module: None)
    with pytest.raises(ImportError, match="pip install -e"):
        native.load("checks")


def test_the_map_needs_no_jit_compiler():
    """The compiled loops are the package's own C: a run imports no JIT compiler."""
    code = ("import sys, hlle_uv, hlle_uv.cli, hlle_uv.pipeline, hlle_uv.io, hlle_uv.refine;"
            "print('numba' in sys.modules, 'llvmlite' in sys.modules)")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert run.stdout.split() == ["False", "False"]


def test_wrong_arrays_are_refused_before_the_loop_runs():
    """The argument types check dtype and memory order: a caller's int32 or
    strided array is an error, never a misread buffer."""
    from hlle_uv import checks

    faces = np.zeros((2, 3), dtype=np.int64)
    code = np.empty(2, dtype=np.int64)
    with pytest.raises(ctypes.ArgumentError):
        checks._sorted_triple_codes_loop(faces.astype(np.int32), 2, 3, code)
    with pytest.raises(ctypes.ArgumentError):
        checks._sorted_triple_codes_loop(faces, 2, 3, np.empty(4, dtype=np.int64)[::2])
    read_only = np.empty(2, dtype=np.int64)
    read_only.flags.writeable = False
    with pytest.raises(ctypes.ArgumentError):
        checks._sorted_triple_codes_loop(faces, 2, 3, read_only)


@pytest.mark.parametrize("bad", [-1, 3])
def test_compiled_loops_given_faces_refuse_out_of_range_indices(bad):
    """The loops do not check bounds: the functions that take a caller's faces
    raise numpy's IndexError instead of reading or writing past the arrays."""
    from hlle_uv import metrics, refine, topology

    vertices = np.eye(3)
    faces = np.array([[0, 1, 2], [0, 1, bad]])
    for call in (lambda: topology.face_normals(vertices, faces),
                 lambda: topology.vertex_normals(vertices, faces),
                 lambda: topology.face_areas(vertices, faces),
                 lambda: metrics.triangle_singular_values(vertices, faces, np.zeros((3, 2))),
                 lambda: refine.reference_shapes(vertices, faces)):
        with pytest.raises(IndexError):
            call()
