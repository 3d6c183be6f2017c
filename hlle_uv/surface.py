"""The small, explicit mesh record passed between stages."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh as plain arrays.

    Attributes
    ----------
    vertices : (n, 3) float64
        Vertex positions.
    faces : (m, 3) int64
        Vertex indices of each triangle.
    name : str
        Name used in messages and metrics (usually the file name).
    repairs : tuple of str
        Human-readable notes of what loading removed or fixed.
    """

    vertices: np.ndarray
    faces: np.ndarray
    name: str = "mesh"
    repairs: tuple[str, ...] = field(default=())

    @property
    def n_vertices(self) -> int:
        return int(len(self.vertices))

    @property
    def n_faces(self) -> int:
        return int(len(self.faces))
