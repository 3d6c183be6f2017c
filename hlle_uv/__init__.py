"""hlle-uv: cut-free UV parameterization of open triangle meshes.

The public API is :func:`unwrap`; the command line (``hlle-uv``) is a thin
layer over it.
"""

# Written by the build from meson.build's project version, the one place
# the version is set (the package metadata has it from there too).
from hlle_uv._version import version as __version__
from hlle_uv.errors import HlleUvError, InputError, SolverError, UsageError

__all__ = [
    "HlleUvError",
    "InputError",
    "SolverError",
    "UnwrapResult",
    "UsageError",
    "__version__",
    "unwrap",
]


def __getattr__(name):
    # Lazy, so that importing the command line does not load numpy before
    # it has chosen the BLAS thread count (see hlle_uv.cli).
    if name in ("unwrap", "UnwrapResult"):
        from hlle_uv import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module 'hlle_uv' has no attribute {name!r}")
