"""Sparse linear algebra shared by the solvers: :class:`cholesky.SymmetricFactor`."""

from hlle_uv.linalg.cholesky import SymmetricFactor

__all__ = ["SymmetricFactor"]
