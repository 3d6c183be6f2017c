"""hlle-uv: cut-free UV parameterization of open triangle meshes, and atlases of the rest.

The public API is :func:`unwrap` (one cut-free chart of an open surface)
and :func:`unwrap_atlas` (charts of any other mesh, packed in one square;
:class:`TopologyError` from :func:`unwrap` says which one a mesh needs);
the command line (``hlle-uv``) is a thin layer over them.
"""

# Written by the build from meson.build's project version, the one place
# the version is set (the package metadata has it from there too).
from hlle_uv._version import version as __version__
from hlle_uv.errors import HlleUvError, InputError, SolverError, TopologyError, UsageError

__all__ = [
    "HlleUvError",
    "InputError",
    "SolverError",
    "TopologyError",
    "UnwrapResult",
    "UsageError",
    "__version__",
    "unwrap",
    "unwrap_atlas",
]


def __getattr__(name):
    # Lazy, so that importing the command line does not load numpy before
    # it has chosen the BLAS thread count (see hlle_uv.cli).
    if name in ("unwrap", "UnwrapResult"):
        from hlle_uv import pipeline

        return getattr(pipeline, name)
    if name == "unwrap_atlas":
        from hlle_uv import atlas

        return atlas.unwrap_atlas
    raise AttributeError(f"module 'hlle_uv' has no attribute {name!r}")
