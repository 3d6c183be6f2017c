"""The small, explicit mesh record passed between stages, and what follows from it."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from hlle_uv.geometry import measures, topology


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh as plain arrays, with the derived arrays the stages share.

    The derived arrays (``edges``, ``face_normals``, ``face_areas``,
    ``vertex_normals``, ``boundary_vertices``, ``boundary_loops``) are
    computed on first use and kept, so that every stage asks the mesh
    rather than computing them again (the edges alone are one of the
    costlier passes over a big mesh).  They describe the arrays the mesh
    was made with: a changed mesh is a new one (``dataclasses.replace``),
    with nothing computed yet; the arrays must not be modified in place.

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
        return len(self.vertices)

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    @cached_property
    def edges(self):
        """:func:`hlle_uv.geometry.topology.edge_counts` of the faces: unique
        edges (e, 2), their face counts (e,) and each half-edge's edge (3m,)."""
        return topology.edge_counts(self.faces)

    @cached_property
    def face_normals(self):
        """(m, 3) float64: unnormalized face normals, of length twice the area."""
        return measures.face_normals(self.vertices, self.faces)

    @cached_property
    def face_areas(self):
        """(m,) float64: the area of each face (half its normal's length)."""
        return measures.face_areas(self.vertices, self.faces, normals=self.face_normals)

    @cached_property
    def vertex_normals(self):
        """(n, 3) float64: area-weighted unit vertex normals."""
        return measures.vertex_normals(self.vertices, self.faces, normals=self.face_normals)

    @cached_property
    def boundary_vertices(self):
        """(n,) bool: True at the start of each boundary half-edge."""
        boundary = np.zeros(self.n_vertices, dtype=bool)
        boundary[topology.boundary_edges(self.faces, edges=self.edges)[:, 0]] = True
        return boundary

    @cached_property
    def boundary_loops(self):
        """list of (k,) int64: :func:`hlle_uv.geometry.topology.boundary_loops`
        (the boundary must be manifold)."""
        return topology.boundary_loops(self.faces, edges=self.edges)

    def knowing(self, **derived) -> Mesh:
        """This mesh, its derived arrays ``derived`` (by property name) taken
        as given instead of computed on first use.

        For a caller that has computed them already on the way (the check
        has the edges, face normals and face areas), so each value must be
        what its property computes, to the bit.
        """
        for name, value in derived.items():
            if not isinstance(getattr(type(self), name, None), cached_property):
                raise TypeError(f"{name} is not a derived array of a Mesh")
            self.__dict__[name] = value
        return self

    def forget(self, *names) -> None:
        """Drop the kept derived arrays ``names`` (computed again if asked for
        again): frees a large one no stage needs any more."""
        for name in names:
            if not isinstance(getattr(type(self), name, None), cached_property):
                raise TypeError(f"{name} is not a derived array of a Mesh")
            self.__dict__.pop(name, None)
