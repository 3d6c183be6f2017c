"""hlle-uv: cut-free UV parameterization of open triangle meshes.

The public API is :func:`unwrap`; the command line (``hlle-uv``) is a thin
layer over it.
"""

__version__ = "0.1.0"

from .errors import HlleUvError, InputError, SolverError, UsageError  # noqa: E402
from .pipeline import UnwrapResult, unwrap  # noqa: E402

__all__ = [
    "__version__",
    "unwrap",
    "UnwrapResult",
    "HlleUvError",
    "InputError",
    "UsageError",
    "SolverError",
]
