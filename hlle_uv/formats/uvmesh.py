"""Meshes with texture coordinates, read back as per-corner UVs.

What the ``metrics`` and ``plot`` commands read: an OBJ with ``vt``
lines, or a glTF/GLB with ``TEXCOORD_0``, and the base-colour texture it
refers to.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hlle_uv.errors import InputError
from hlle_uv.formats.gltf import check_gltf, trimesh_uv_mesh
from hlle_uv.formats.gltf_uv import NotRead, read_gltf
from hlle_uv.formats.obj import obj_texture, parse_obj
from hlle_uv.formats.reading import read_input


@dataclass(frozen=True)
class UVMesh:
    """What :func:`read_uv_mesh` reads.

    Attributes
    ----------
    vertices : (n, 3) float64
        World positions: glTF node transforms applied, in float64.
    faces : (m, 3) int64
    corner_uv : (m, 3, 2) float64
        UV of each face corner in the OBJ convention (v up).
    texture : hlle_uv.formats.texture.Texture or None
        The base-colour image the file refers to (embedded in a GLB, or an
        OBJ's ``map_Kd``), when there is one and it can be read.
    """

    vertices: np.ndarray
    faces: np.ndarray
    corner_uv: np.ndarray
    texture: object = None


def load_uv_mesh(path):
    """Read a mesh with texture coordinates, as per-corner UVs.

    Per-corner UVs sidestep the vertex splitting at UV seams that indexed
    formats need.

    Parameters
    ----------
    path : str or os.PathLike
        OBJ with ``vt`` (and ``f v/vt``), or glTF/GLB with ``TEXCOORD_0``.

    Returns
    -------
    vertices : (n, 3) float64
        glTF node transforms (translation, rotation, scale or matrix) are
        applied in float64, so a file that stores positions relative to a
        far-away origin reads back at full precision.
    faces : (m, 3) int64
    corner_uv : (m, 3, 2) float64
        UV of each face corner in the OBJ convention (v up): glTF's
        downward v is flipped back.

    Raises
    ------
    InputError
        As :func:`hlle_uv.formats.load_mesh`, or when the file has no texture
        coordinates.
    """
    read = read_uv_mesh(path, texture=False)
    return read.vertices, read.faces, read.corner_uv


def read_uv_mesh(path, *, texture=True) -> UVMesh:
    """:func:`load_uv_mesh` plus the file's base-colour texture.

    Parameters
    ----------
    path : str or os.PathLike
    texture : bool
        Also read the texture (an image that cannot be read gives None).

    Returns
    -------
    UVMesh
    """
    from hlle_uv.geometry import checks

    path, data = read_input(path)
    suffix = path.suffix.lower()
    image = None
    if suffix == ".obj":
        vertices, faces, corner_uv = parse_obj(data, want_uv=True)
        if texture:
            image = obj_texture(path, data)
    elif suffix in (".glb", ".gltf"):
        check_gltf(data, suffix)
        try:
            vertices, faces, corner_uv, image = read_gltf(path, data, suffix, texture)
        except NotRead:
            vertices, faces, corner_uv = trimesh_uv_mesh(path, suffix)
    else:
        raise InputError(
            f"no texture coordinates: {suffix} files carry none hlle-uv reads "
            "(use .obj or .glb)"
        )
    vertices, faces = checks.validate_arrays(vertices, faces)
    if not np.all(np.isfinite(corner_uv)):
        raise InputError("NaN or infinite texture coordinates")
    return UVMesh(vertices, faces, corner_uv, image)
