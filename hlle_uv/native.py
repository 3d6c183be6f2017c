"""Loading hlle-uv's compiled loops: C in ``hlle_uv/native/``, built at install.

Each module with loops over vertices, faces or matrix rows has its C file,
``hlle_uv/native/<module>.c``, built by ``pip install`` into the library
``hlle_uv/_native_<module>`` (an extension module in name only: setuptools
builds and installs it, and ctypes loads it).  ctypes releases the
interpreter lock around every call, so the second core runs these loops in
parallel with the main thread.  The loops are compiled once, at install:
a process only loads the libraries, with nothing to compile at import or
at a loop's first call.

Developers who edit a C file rebuild in place with
``python -m hlle_uv.native [module ...]`` (all modules by default), which
compiles with the flags ``pip install`` uses (:data:`COMPILE_ARGS`, also
read by ``pyproject.toml``'s ``ext-modules``; a test checks the two agree).
"""

from __future__ import annotations

import ctypes
import importlib.machinery
from pathlib import Path

import numpy as np

#: Every library, by the module whose loops it holds.
MODULES = ("checks", "hessian", "interpolate", "io", "kernels", "metrics",
           "normalize", "raster", "sampling", "topology")

#: Beyond Python's own flags: no fused multiply-adds, so every sum is the
#: one written, in the order written, on every CPU.
COMPILE_ARGS = ("-std=c11", "-O3", "-ffp-contract=off", "-fno-math-errno")

_PACKAGE = Path(__file__).resolve().parent
_SOURCES = _PACKAGE / "native"

# Argument types: ndpointer checks dtype and C order on every call, so a
# caller's wrong array is a ctypes.ArgumentError, never a read out of bounds
# of a mislaid buffer.
REALS = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")
REALS_OUT = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS,WRITEABLE")
INDICES = np.ctypeslib.ndpointer(np.int64, flags="C_CONTIGUOUS")
INDICES_OUT = np.ctypeslib.ndpointer(np.int64, flags="C_CONTIGUOUS,WRITEABLE")
INDICES32 = np.ctypeslib.ndpointer(np.int32, flags="C_CONTIGUOUS")
INDICES32_OUT = np.ctypeslib.ndpointer(np.int32, flags="C_CONTIGUOUS,WRITEABLE")
FLAGS_OUT = np.ctypeslib.ndpointer(np.bool_, flags="C_CONTIGUOUS,WRITEABLE")
BYTES = np.ctypeslib.ndpointer(np.uint8, flags="C_CONTIGUOUS")
BYTES_OUT = np.ctypeslib.ndpointer(np.uint8, flags="C_CONTIGUOUS,WRITEABLE")
INT = ctypes.c_int64
REAL = ctypes.c_double


def reals(array):
    """``array`` as the loops take real arrays: C-ordered float64 (the array
    itself when it is one already)."""
    return np.ascontiguousarray(array, dtype=np.float64)


def indices(array):
    """``array`` as the loops take index arrays: C-ordered int64 (the array
    itself when it is one already)."""
    return np.ascontiguousarray(array, dtype=np.int64)


def vertex_indices(faces, n):
    """:func:`indices` of faces that index ``n`` vertices, checked first.

    The loops do not check bounds; for the functions that take faces from
    a caller, an index out of range is the ``IndexError`` numpy would have
    raised, not a read or write outside the arrays.
    """
    faces = np.asarray(faces)
    if faces.size and (faces.min() < 0 or faces.max() >= n):
        raise IndexError(f"face index out of range for {n} vertices")
    return indices(faces)


def library_path(module):
    """Path of ``module``'s built library, or None where it is not built."""
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        path = _PACKAGE / f"_native_{module}{suffix}"
        if path.exists():
            return path
    return None


def load(module):
    """ctypes handle of ``module``'s library.

    Raises
    ------
    ImportError
        The library is not built (a source tree that was never installed).
    """
    path = library_path(module)
    if path is None:
        raise ImportError(
            f"hlle-uv's compiled loops are not built (no {_PACKAGE}/_native_{module}.*): "
            "install with `pip install -e .`, or run `python -m hlle_uv.native`")
    return ctypes.CDLL(str(path))


def declare(library, name, restype, *argtypes):
    """``library.name`` with its result and argument types set."""
    function = getattr(library, name)
    function.restype = restype
    function.argtypes = argtypes
    return function


def build(modules=MODULES):
    """Compile ``modules``' C files in place, as ``pip install`` does.

    Each library is written beside its final name and renamed over it, so a
    process that has the old one loaded keeps it intact.
    """
    import os
    import shlex
    import subprocess
    import sysconfig

    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    compiler = shlex.split(sysconfig.get_config_var("CC"))
    flags = shlex.split(sysconfig.get_config_var("CFLAGS") or "")
    flags += shlex.split(sysconfig.get_config_var("CCSHARED") or "")
    for module in modules:
        target = _PACKAGE / f"_native_{module}{suffix}"
        partial = target.with_name(target.name + f".{os.getpid()}.partial")
        command = [*compiler, *flags, *COMPILE_ARGS, f"-I{_SOURCES}", "-shared",
                   str(_SOURCES / f"{module}.c"), "-o", str(partial), "-lm"]
        subprocess.run(command, check=True)
        os.replace(partial, target)


if __name__ == "__main__":
    import sys

    build(sys.argv[1:] or MODULES)
