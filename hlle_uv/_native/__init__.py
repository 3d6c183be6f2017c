"""hlle-uv's compiled loops: C in ``hlle_uv/native/``, one extension module.

Each module with loops over vertices, faces or matrix rows has its C file,
``hlle_uv/native/<module>.c``.  ``meson.build`` compiles them all, with the
flags written there once, into one extension module, ``hlle_uv._native``
(``hlle_uv/native/module.c``), built when the package is built: a wheel
holds it compiled, ``pip install`` of the source distribution compiles it,
and an editable install rebuilds it when a C file has changed, at the first
import in a process.  Nothing is compiled at a loop's first call.

Importing ``hlle_uv._native`` loads the loops; its ``loops`` attribute maps
each C file to ``{loop name: address}``.  :func:`declare` makes a ctypes
function of an address with the loop's argument types: ctypes checks every
array's dtype and memory order before the call and releases the interpreter
lock around it, so the second core runs these loops in parallel with the
main thread.
"""

from __future__ import annotations

import ctypes
import importlib

import numpy as np

#: Every C file of the loops, by the module whose loops it holds.
MODULES = ("checks", "hessian", "interpolate", "io", "kernels", "metrics",
           "normalize", "raster", "sampling", "topology")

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


class Library:
    """The loops of one C file: their addresses in ``hlle_uv._native``."""

    def __init__(self, module, addresses):
        self.module = module
        self.addresses = dict(addresses)

    def __repr__(self):
        return f"<hlle_uv._native loops of {self.module}.c: {len(self.addresses)}>"


def _extension():
    try:
        _native = importlib.import_module(f"{__package__}._loops")
    except ImportError as error:
        raise ImportError(
            f"hlle-uv's compiled loops (the extension module hlle_uv._native._loops) are not "
            f"built: {error}. Install hlle-uv (`pip install` of a wheel, the repository "
            "or a source distribution), or for development "
            "`pip install --no-build-isolation -e .` after `pip install meson-python meson ninja`"
        ) from error
    return _native


def load(module):
    """The loops of ``module``'s C file (``hlle_uv/native/<module>.c``).

    Raises
    ------
    ImportError
        The extension module is not built (a source tree that was never
        installed), or has no loops of that file.
    """
    loops = _extension().loops
    if module not in loops:
        raise ImportError(f"hlle_uv._native has no loops of {module}.c")
    return Library(module, loops[module])


def declare(library, name, restype, *argtypes):
    """The loop ``name`` of ``library`` as a ctypes function with its result
    and argument types: a C function (the interpreter lock is released
    around each call) whose arguments are checked by ``argtypes``."""
    try:
        address = library.addresses[name]
    except KeyError:
        raise AttributeError(f"{library.module}.c has no loop {name!r} in its table") from None
    function = ctypes.CFUNCTYPE(restype, *argtypes)(address)
    # Kept for the error messages and tests that name the loop.
    function.__name__ = name
    return function
