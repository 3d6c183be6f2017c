"""Mesh and texture files: readers by format, the writers, atomic writes.

:func:`load_mesh` reads a mesh through the loader of its suffix
(:mod:`~hlle_uv.formats.registry`: OBJ, PLY, OFF, STL, glTF/GLB, each in
its own module); :func:`read_uv_mesh` reads one back with its texture
coordinates (:mod:`~hlle_uv.formats.uvmesh`, glTF's by
:mod:`~hlle_uv.formats.gltf_uv`); :func:`store_output` and
:func:`write_textured` write the results (:mod:`~hlle_uv.formats.output`).
Input bytes, sniffing and size limits are in
:mod:`~hlle_uv.formats.reading`, polygon triangulation in
:mod:`~hlle_uv.formats.polygons`.
"""

from hlle_uv.formats.output import (
    OUTPUT_SUFFIXES,
    StoredOutput,
    store_output,
    stored_files,
    write_stored,
    write_textured,
)
from hlle_uv.formats.reading import MESH_SUFFIXES
from hlle_uv.formats.registry import load_mesh
from hlle_uv.formats.uvmesh import UVMesh, load_uv_mesh, read_uv_mesh

__all__ = [
    "MESH_SUFFIXES",
    "OUTPUT_SUFFIXES",
    "StoredOutput",
    "UVMesh",
    "load_mesh",
    "load_uv_mesh",
    "read_uv_mesh",
    "store_output",
    "stored_files",
    "write_stored",
    "write_textured",
]
