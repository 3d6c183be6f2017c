"""The bijective refinement's Newton systems: block patterns and their factorizations.

The projected Newton matrix of a map is a sum of per-triangle 6x6 blocks
(the mesh's, then the scaffold's).  :class:`Pattern` fixes where each
block entry lands in the upper-triangular CSC matrix once, so assembling
a new matrix is one ``bincount``; :class:`NewtonSystem` keeps the mesh's
pattern for the whole descent, extends it by each new scaffold, and
refactorizes it numerically (:class:`hlle_uv.linalg.SymmetricFactor`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from hlle_uv.linalg import SymmetricFactor


class Pattern:
    """A fixed upper-triangular CSC pattern of per-triangle blocks, filled by one bincount.

    ``local`` (m, k) are each triangle's unknowns in the matrix; the block
    entries ``(i, j)`` with ``i, j < k`` come from columns ``take[i, j]`` of
    the caller's (m, 36) blocks.  :meth:`extended` adds more triangles'
    blocks (the scaffold's) to a pattern without sorting its entries again:
    the mesh's part, most of the matrix, is analysed once per descent.
    """

    def __init__(self, local, size, take):
        self.size = size
        self._count = len(local)
        self._block_take = np.asarray(take, dtype=np.int64).ravel()
        self._take, keys = self._entries(local, 0)
        diag = np.arange(size, dtype=np.int64)
        self._keys, slot = np.unique(np.concatenate([keys, diag * size + diag]),
                                     return_inverse=True)
        self._slot, self._slot_diag = slot[:len(keys)], slot[len(keys):]
        self._finish()

    def _entries(self, local, first):
        """Block columns and matrix keys (col * size + row) of the upper entries of ``local``."""
        k = local.shape[1]
        rows = np.repeat(local, k, axis=1).ravel()
        cols = np.tile(local, (1, k)).ravel()
        columns = np.tile(self._block_take, len(local))
        columns += np.repeat((first + np.arange(len(local), dtype=np.int64)) * 36, k * k)
        upper = rows <= cols
        return columns[upper], cols[upper].astype(np.int64) * self.size + rows[upper]

    def _finish(self):
        self.nnz = len(self._keys)
        col, row = np.divmod(self._keys, self.size)
        self._indices = row.astype(np.int32)
        self._indptr = np.searchsorted(col, np.arange(self.size + 1)).astype(np.int32)

    def extended(self, local):
        """This pattern with the blocks of more triangles ``local`` after its own."""
        out = object.__new__(Pattern)
        out.size, out._block_take = self.size, self._block_take
        out._count = self._count + len(local)
        take, keys = self._entries(local, self._count)
        extra, extra_slot = np.unique(keys, return_inverse=True)
        at = np.minimum(np.searchsorted(self._keys, extra), len(self._keys) - 1)
        new = extra[self._keys[at] != extra]
        # Every old entry moves up by the new keys sorted before it.
        moved = np.arange(len(self._keys)) + np.searchsorted(new, self._keys)
        out._keys = np.insert(self._keys, np.searchsorted(self._keys, new), new)
        out._take = np.concatenate([self._take, take])
        out._slot = np.concatenate([moved[self._slot],
                                    np.searchsorted(out._keys, extra)[extra_slot]])
        out._slot_diag = moved[self._slot_diag]
        out._finish()
        return out

    def matrix(self, blocks, diagonal):
        """Upper CSC matrix of the blocks plus ``diagonal`` (size,)."""
        data = np.bincount(self._slot, weights=blocks.ravel()[self._take], minlength=self.nnz)
        data += np.bincount(self._slot_diag, weights=diagonal, minlength=self.nnz)
        return sp.csc_matrix((data, self._indices, self._indptr), shape=(self.size,) * 2)


class _Factor:
    """The Newton matrices of one pattern: the symbolic analysis once, numeric updates after."""

    def __init__(self):
        self._solver = None

    def update(self, matrix):
        if self._solver is None:
            self._solver = SymmetricFactor(matrix)
        else:
            self._solver.update(matrix)

    def solve(self, rhs):
        return self._solver.solve(rhs)


class NewtonSystem:
    """Projected Newton steps by sparse LDLᵀ of the Hessian.

    Unknowns are interleaved, ``2 i + c`` for vertex ``i``'s coordinate
    ``c``, the layout of an (n, 2) array.  The pattern is the mesh's plus
    the current scaffold's: its symbolic analysis is redone only when the
    scaffold is rebuilt, every other iteration refactorizes numerically.
    The solve is exact: the Hessian of a barrier energy changes too much
    from one iteration to the next for an older factorization to
    precondition it well, and inexact steps slow a descent that the flip
    barrier already limits.
    """

    def __init__(self, faces, n):
        self.n = n
        self._mesh_local = self._local(faces)
        self._mesh_pattern = None
        self._pattern = None
        self._factor = None
        self.factorizations = 0

    @staticmethod
    def _local(faces):
        return (np.repeat(faces, 2, axis=1) * 2 + np.tile([0, 1], 3)).astype(np.int64)

    def step(self, mesh_blocks, scaffold_blocks, scaffold_faces, rhs, shift, *, rebuilt):
        """Solve ``(H + shift I) d = rhs`` for ``d`` (2n,)."""
        n = self.n
        if rebuilt or self._pattern is None:
            # Scaffold corners on the box (fixed) point at a dummy row 2n,
            # which is dropped.
            local = self._local(np.minimum(scaffold_faces, n))
            local[local >= 2 * n] = 2 * n
            if self._mesh_pattern is None:
                self._mesh_pattern = Pattern(self._mesh_local, 2 * n + 1,
                                              np.arange(36).reshape(6, 6))
            self._pattern = self._mesh_pattern.extended(local)
            self._factor = _Factor()
        blocks = np.vstack([mesh_blocks, scaffold_blocks])
        diagonal = np.full(2 * n + 1, shift)
        diagonal[2 * n] = 1.0
        self._factor.update(self._pattern.matrix(blocks, diagonal))
        self.factorizations += 1
        return self._factor.solve(np.append(rhs, 0.0))[:2 * n]
