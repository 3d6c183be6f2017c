"""Per-face and per-vertex measures of a triangle mesh: corner coordinates,
edge vectors, normals and areas (the topology is in :mod:`hlle_uv.geometry.topology`)."""

from __future__ import annotations

import numpy as np

from hlle_uv import _native as native

_library = native.load("topology")


def corner_coordinates(points, faces):
    """``[x, y, z]`` of each corner of every face: three lists of (m,) arrays.

    Elementwise work on these contiguous columns runs faster than the same
    on the strided columns of (m, 3) rows.
    """
    columns = np.ascontiguousarray(np.asarray(points, dtype=np.float64).T)
    return [[column[faces[:, k]] for column in columns] for k in range(3)]


def edge_vectors(points, faces):
    """Edges ``b - a`` and ``c - a`` of every face, one (m,) array per coordinate.

    The same numbers as from :func:`corner_coordinates`, with six (m,)
    arrays alive at the end instead of nine plus six: a lower peak of
    memory on a big mesh.

    Parameters
    ----------
    points : (n, d) float
        3D vertices or 2D UVs.
    faces : (m, 3) int

    Returns
    -------
    first, second : list of d (m,) float64
        ``[x, y, z]`` (or ``[u, v]``) of ``b - a`` and of ``c - a``.
    """
    columns = np.ascontiguousarray(np.asarray(points, dtype=np.float64).T)
    first, second = [], []
    for column in columns:
        a = column[faces[:, 0]]
        first.append(column[faces[:, 1]] - a)
        second.append(np.subtract(column[faces[:, 2]], a, out=a))
    return first, second


def face_normals(vertices, faces):
    """Unnormalized face normals (length = twice the area).

    Returns
    -------
    (m, 3) float64
    """
    normal = np.empty((len(faces), 3))
    _face_normals(vertices, native.vertex_indices(faces, len(vertices)), normal)
    return normal


def face_areas(vertices, faces, *, normals=None):
    """Area of each triangle, shape (m,); ``normals``: :func:`face_normals`,
    if the caller has them."""
    normals = face_normals(vertices, faces) if normals is None else normals
    area = np.empty(len(normals))
    _half_lengths(normals, area)
    return area


_face_normals_loop = native.declare(
    _library, "face_normals", None, native.REALS, native.INDICES, native.INT, native.REALS_OUT)
_half_lengths_loop = native.declare(
    _library, "half_lengths", None, native.REALS, native.INT, native.REALS_OUT)
_accumulate_normals_loop = native.declare(
    _library, "accumulate_normals", None, native.REALS, native.INDICES, native.INT, native.INT,
    native.REALS_OUT)


def _face_normals(vertices, faces, out):
    """np.cross of the edges b - a and c - a of each face, term for term
    (the same numbers), in one pass without numpy's temporaries.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
        Checked to index ``vertices`` (:func:`hlle_uv._native.vertex_indices`).
    out : (m, 3) float64, written
    """
    faces = native.indices(faces)
    _face_normals_loop(native.reals(vertices), faces, len(faces), out)


def _half_lengths(vectors, out):
    """0.5 * np.linalg.norm(vectors, axis=1), summed as it sums.

    Parameters
    ----------
    vectors : (m, 3) float
    out : (m,) float64, written
    """
    vectors = native.reals(vectors)
    _half_lengths_loop(vectors, len(vectors), out)



def vertex_normals(vertices, faces, *, normals=None):
    """Area-weighted unit vertex normals, shape (n, 3).

    Vertices whose incident normals cancel get an arbitrary unit vector
    rather than NaN.  ``normals``: :func:`face_normals` of the faces, if
    the caller has them.
    """
    fn = face_normals(vertices, faces) if normals is None else normals
    out = np.zeros((len(vertices), 3))
    _accumulate_normals(fn, native.vertex_indices(faces, len(vertices)), out)
    return out


def _accumulate_normals(face_normals, faces, out):
    """Unit sums of the normals of each vertex's faces, into ``out``; (0, 0, 1)
    where they sum to zero.

    Corner by corner in column order (every face's first corner, then its
    second, its third), the order np.add.at sums in; lengths summed as
    np.linalg.norm sums them: the numbers of those numpy formulas, in one
    compiled pass.

    Parameters
    ----------
    face_normals : (m, 3) float
    faces : (m, 3) int
        Checked to index ``out``'s rows (:func:`hlle_uv._native.vertex_indices`).
    out : (n, 3) float64
        Zeros; written.
    """
    faces = native.indices(faces)
    _accumulate_normals_loop(native.reals(face_normals), faces, len(faces), len(out), out)
