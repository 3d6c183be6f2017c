"""The compiled loops: their build, their loading, and the checks around them."""

import ctypes
import importlib.machinery
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hlle_uv import _native as native

ROOT = Path(__file__).resolve().parents[3]


#: The Python modules that declare each C file's loops.
DECLARED_IN = {
    "checks": "geometry/checks.py", "hessian": ("hlle/neighbourhoods.py", "hlle/estimators.py"),
    "interpolate": "hlle/extension.py",
    "io": ("formats/reading.py", "formats/obj.py", "formats/ply.py"),
    "kernels": "_native/kernels.py", "metrics": "metrics/distortion.py",
    "normalize": "hlle/normalize.py", "raster": "pictures/raster.py",
    "sampling": "hlle/sampling.py", "topology": ("geometry/topology.py", "geometry/measures.py"),
}


def _meson_build():
    return (ROOT / "meson.build").read_text(encoding="utf-8")


def test_one_extension_module_holds_every_c_file():
    """meson.build compiles every C file of hlle_uv/_native/ into the one
    extension module, hlle_uv._native._loops, and module.c hands each file's
    table to Python."""
    sources = sorted(p.stem for p in (ROOT / "hlle_uv" / "_native").glob("*.c"))
    assert sources == sorted([*native.MODULES, "module"])
    build = _meson_build()
    assert build.count("py.extension_module(") == 1
    for stem in sources:
        assert f"'hlle_uv/_native/{stem}.c'" in build, stem
    module_c = (ROOT / "hlle_uv" / "_native" / "module.c").read_text(encoding="utf-8")
    files = re.search(r"#define FILES\(X\)(.*?)\n\n", module_c, re.DOTALL).group(1)
    assert re.findall(r"X\((\w+)\)", files) == list(native.MODULES)


def test_the_flags_are_written_once():
    """The loops' compile flags are in meson.build, nowhere else."""
    build = _meson_build()
    assert build.count("-ffp-contract=off") == 1
    assert "c_args: loop_args" in build
    assert "-ffp-contract" not in (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    assert "-ffp-contract" not in Path(native.__file__).read_text(encoding="utf-8")


def test_meson_installs_every_python_module():
    """A module missing from meson.build's list would be missing from the wheel."""
    build = _meson_build()
    listed = sorted(re.findall(r"'(hlle_uv/[\w/]+\.py)'", build))
    package = ROOT / "hlle_uv"
    assert listed == sorted(p.relative_to(ROOT).as_posix() for p in package.rglob("*.py"))


def test_the_extension_module_is_real_and_has_every_c_file_s_loops():
    from hlle_uv._native import _loops as _native

    assert isinstance(_native.__spec__.loader, importlib.machinery.ExtensionFileLoader)
    assert sorted(_native.loops) == sorted(native.MODULES)
    for module in native.MODULES:
        library = native.load(module)
        assert library.addresses, module
        assert all(isinstance(a, int) and a > 0 for a in library.addresses.values())


def test_every_table_entry_is_declared_by_its_python_module():
    """Each C file's table lists exactly the loops its Python module declares
    (a loop declared but not in the table fails at import; this checks that
    no table entry is left over)."""
    declared = {}
    for module in native.MODULES:
        files = DECLARED_IN[module]
        files = (files,) if isinstance(files, str) else files
        text = "".join((ROOT / "hlle_uv" / f).read_text(encoding="utf-8") for f in files)
        declared[module] = set(re.findall(r'"(\w+)"', text))
    for module in native.MODULES:
        missing = set(native.load(module).addresses) - declared[module]
        assert not missing, (module, missing)


def test_an_unknown_loop_is_an_error():
    with pytest.raises(AttributeError, match="no loop"):
        native.declare(native.load("checks"), "no_such_loop", None)
    with pytest.raises(ImportError, match="no loops"):
        native.load("no_such_file")


def test_a_missing_extension_module_says_how_to_build_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "hlle_uv._native._loops", None)
    with pytest.raises(ImportError, match="pip install"):
        native.load("checks")


def test_loops_release_the_interpreter_lock():
    """ctypes' C functions (CFUNCTYPE) release the lock around each call."""
    function = native.declare(native.load("checks"), "sorted_triple_codes", None,
                              native.INDICES, native.INT, native.INT, native.INDICES_OUT)
    assert not function._flags_ & ctypes._FUNCFLAG_PYTHONAPI


def test_the_version_is_the_metadata_s():
    import importlib.metadata

    import hlle_uv

    assert hlle_uv.__version__ == importlib.metadata.version("hlle-uv")
    assert re.search(r"version: '([^']+)'", _meson_build()).group(1) == hlle_uv.__version__


def test_the_map_needs_no_jit_compiler():
    """The compiled loops are the package's own C: a run imports no JIT compiler."""
    code = ("import sys, hlle_uv, hlle_uv.cli, hlle_uv.pipeline, hlle_uv.formats, hlle_uv.refine;"
            "print('numba' in sys.modules, 'llvmlite' in sys.modules)")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert run.stdout.split() == ["False", "False"]


def test_wrong_arrays_are_refused_before_the_loop_runs():
    """The argument types check dtype and memory order: a caller's int32 or
    strided array is an error, never a misread buffer."""
    from hlle_uv.geometry import checks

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
    from hlle_uv.geometry import measures
    from hlle_uv.metrics import distortion as metrics
    from hlle_uv.refine import reference

    vertices = np.eye(3)
    faces = np.array([[0, 1, 2], [0, 1, bad]])
    for call in (lambda: measures.face_normals(vertices, faces),
                 lambda: measures.vertex_normals(vertices, faces),
                 lambda: measures.face_areas(vertices, faces),
                 lambda: metrics.triangle_singular_values(vertices, faces, np.zeros((3, 2))),
                 lambda: reference.reference_shapes(vertices, faces)):
        with pytest.raises(IndexError):
            call()


def test_every_module_is_installed():
    """meson.build installs every Python file of the package: a module left
    out works in the source tree and is missing from the wheel."""
    build = _meson_build()
    package = ROOT / "hlle_uv"
    missing = [p.name for p in sorted(package.glob("*.py"))
               if p.name != "_version.py" and f"'hlle_uv/{p.name}'" not in build]
    assert missing == []
