"""The mesh formats hlle-uv reads, by suffix, and :func:`load_mesh` reading through them.

Each format's loader takes the file's path and its bytes (read and
sniffed by :func:`~hlle_uv.formats.reading.read_input`) and returns
vertices (n, 3) float64, faces (m, 3) int64 and a list of repair notes;
what every format shares (validation, the coordinate bound, the cleaning)
is done here once.
"""

from __future__ import annotations

from hlle_uv.formats import gltf, obj, off, ply, stl
from hlle_uv.formats.output import OUTPUT_SUFFIXES
from hlle_uv.formats.reading import MESH_SUFFIXES, check_coordinates, read_input
from hlle_uv.surface import Mesh

__all__ = ["AFTER_READING", "LOADERS", "MESH_SUFFIXES", "OUTPUT_SUFFIXES", "load_mesh"]

#: Suffix -> loader(path, data) -> (vertices, faces, repairs), for every
#: suffix of :data:`~hlle_uv.formats.reading.MESH_SUFFIXES`.
LOADERS = {
    ".obj": obj.load_obj,
    ".ply": ply.load_ply,
    ".off": off.load_off,
    ".stl": stl.load_stl,
    ".glb": gltf.load_gltf,
    ".gltf": gltf.load_gltf,
}

#: Suffix -> step(vertices, faces) -> (vertices, faces, repairs), run once
#: the file's bytes are freed: merging STL's corners is the memory peak of
#: its reading.
AFTER_READING = {".stl": stl.merge_coincident}


def load_mesh(path, *, clean=True) -> Mesh:
    """Read a triangle mesh, keeping the file's vertex order.

    Polygons are triangulated (convex ones fanned from their first corner,
    others ear-clipped); glTF scenes are flattened (node transforms
    applied) and concatenated, several primitives welded where they share
    positions.  Unreferenced vertices, duplicate faces and
    zero-area faces are removed and reported in ``repairs``.  Vertices with
    equal positions are not merged, except in STL, which stores every
    triangle separately and has no other way to express shared vertices.

    Parameters
    ----------
    path : str or os.PathLike
        ``.obj``, ``.ply``, ``.off``, ``.stl``, ``.glb`` or ``.gltf``.
    clean : bool
        Remove those faces and vertices here.  :func:`hlle_uv.unwrap` does
        it anyway (with the same notes), so the command skips it rather
        than do the work twice.

    Returns
    -------
    Mesh
        vertices (n, 3) float64, faces (m, 3) int64, name = file name.

    Raises
    ------
    InputError
        Missing, empty, unreadable, truncated or corrupt file; not a
        regular file; larger than MAX_FILE_BYTES; unknown format; no faces;
        faces of fewer than 3 vertices; self-intersecting polygons; NaN/inf
        coordinates or coordinates beyond MAX_COORDINATE; out-of-range face
        indices; numbers longer than MAX_WORD characters.
        The message is one line and does not contain the path.
    """
    path, data = read_input(path)
    suffix = path.suffix.lower()
    vertices, faces, repairs = LOADERS[suffix](path, data)
    del data
    after = AFTER_READING.get(suffix)
    if after is not None:
        vertices, faces, notes = after(vertices, faces)
        repairs = repairs + notes
    # Imported only now (it brings scipy): the command imports the pipeline
    # on the second core while this thread reads the file.
    from hlle_uv.geometry import checks

    vertices, faces = checks.validate_arrays(vertices, faces)
    check_coordinates(vertices)
    mesh = Mesh(vertices=vertices, faces=faces, name=path.name, repairs=tuple(repairs))
    return checks.clean(mesh) if clean else mesh
