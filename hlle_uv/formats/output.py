"""Writing textured results: GLB, or OBJ + MTL + image.

:func:`store_output` decides the numbers a file will hold (GLB's float32
positions relative to a float64 origin, OBJ's shortest float64 text) and
what reading the file back gives, so that metrics measured on them are
the file's; :func:`write_stored` writes exactly those numbers,
atomically (:mod:`hlle_uv.formats.atomic`).  The bytes are deterministic.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hlle_uv.errors import InputError, UsageError
from hlle_uv.formats.atomic import write_all
from hlle_uv.formats.gltf_uv import transformed

#: Suffixes :func:`write_textured` accepts.
OUTPUT_SUFFIXES = (".glb", ".obj")


@dataclass(frozen=True)
class StoredOutput:
    """The numbers an output file holds, and what reading it back gives.

    Made by :func:`store_output`; :func:`write_stored` writes exactly these
    numbers, and :func:`hlle_uv.formats.load_uv_mesh` of the file gives back ``vertices``
    and ``uv`` bit for bit, so metrics measured on them are the file's.

    Attributes
    ----------
    suffix : str
        ``".glb"`` or ``".obj"``.
    vertices : (n, 3) float64
        Positions as read back: ``offsets + origin``, exactly.
    uv : (n, 2) float64
        Texture coordinates as read back (OBJ convention, v up).
    origin : (3,) float64
        The GLB node's translation; zeros for OBJ.
    offsets : (n, 3) float64
        Positions relative to ``origin``; for GLB float32 values (its
        POSITION data).
    texcoords : (n, 2) float64
        The file's texture coordinates: for GLB float32 values, v down.
    """

    suffix: str
    vertices: np.ndarray
    uv: np.ndarray
    origin: np.ndarray
    offsets: np.ndarray
    texcoords: np.ndarray

    def read_back(self, uv):
        """What this file format gives back for texture coordinates ``uv`` (k, 2).

        The rounding :func:`store_output` applies, point by point: for GLB
        each coordinate rounded once to float32 (v through ``1 - v``), for
        OBJ the numbers themselves.  Points already read back map to
        themselves.
        """
        return read_back_uv(self.suffix, uv)


def read_back_uv(suffix, uv):
    """Texture coordinates ``uv`` (k, 2) float64 as a ``suffix`` file reads them back."""
    uv = np.asarray(uv, dtype=np.float64)
    if suffix == ".obj":
        return uv.copy()
    back = np.empty_like(uv)
    back[..., 0] = uv[..., 0].astype(np.float32)
    # glTF puts the texture origin top-left: v points down.  1 - v in
    # float64, rounded once to float32; the reader's 1 - v undoes it (for
    # a float32 w in [0, 1], 1 - w is exact in float64).
    back[..., 1] = 1.0 - (1.0 - uv[..., 1]).astype(np.float32)
    return back


def _suffix_of(path):
    suffix = Path(path).suffix.lower()
    if suffix not in OUTPUT_SUFFIXES:
        raise UsageError(
            f"unknown output format '{suffix or '(none)'}' (expected .glb or .obj)"
        )
    return suffix


def _position_grid(vertices):
    """Origin and positions of a GLB: float32 offsets from a float64 origin.

    Absolute float32 positions lose a georeferenced scan (1e6 m from the
    origin: steps of 6 cm).  Per axis the offsets are put on a grid of a
    power of two ``step`` no finer than float32 resolves at the farthest
    vertex from the bounding box's centre, nor finer than float64 resolves
    at the origin, and the origin is a multiple of ``step``: then every
    offset is a float32 number (at most 2^23 + 1 steps), and ``offset +
    origin`` is exact in float64, so the file's positions and what a
    reader computes from them are one set of numbers.  The error is at
    most half a step: about 6e-8 of the extent.

    Returns
    -------
    origin : (3,) float64
    offsets : (n, 3) float64
    """
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    centre = 0.5 * lo + 0.5 * hi
    reach = np.maximum(hi - centre, centre - lo)
    exponent = np.maximum(np.frexp(reach)[1] - 23, np.frexp(np.abs(centre))[1] - 52)
    # Below float32's normal range its numbers lose bits.
    step = np.ldexp(1.0, np.maximum(exponent, -126))
    origin = np.rint(centre / step) * step
    offsets = np.rint((vertices - origin) / step) * step
    if not np.all(np.isfinite(offsets.astype(np.float32))):
        raise InputError("positions beyond float32's range (±3.4e38): a GLB cannot hold "
                         "them; write OBJ or rescale the mesh")
    return origin, offsets


def store_output(path, vertices, uv) -> StoredOutput:
    """The numbers ``path`` (.glb or .obj) will hold for these vertices and UVs.

    GLB stores float32: positions relative to an origin
    (:func:`_position_grid`), UVs with v flipped; OBJ stores float64 text
    that reads back exactly.

    Parameters
    ----------
    path : str or os.PathLike
        Only its suffix matters.
    vertices : (n, 3) float
    uv : (n, 2) float
        OBJ convention (v up).

    Returns
    -------
    StoredOutput

    Raises
    ------
    UsageError
        The suffix is neither ``.glb`` nor ``.obj``.
    """
    suffix = _suffix_of(path)
    vertices = np.asarray(vertices, dtype=np.float64)
    uv = np.asarray(uv, dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        raise ValueError(f"vertices must have shape (n, 3), n > 0, got {vertices.shape}")
    if uv.shape != (len(vertices), 2):
        raise ValueError(f"uv must have shape ({len(vertices)}, 2), got {uv.shape}")
    if suffix == ".obj":
        return StoredOutput(suffix, vertices, uv, np.zeros(3), vertices, uv)
    origin, offsets = _position_grid(vertices)
    back = read_back_uv(suffix, uv)
    texcoords = back.copy()
    texcoords[:, 1] = 1.0 - back[:, 1]
    return StoredOutput(suffix, transformed(offsets, _translation(origin)), back, origin,
                        offsets, texcoords)


def _translation(origin):
    matrix = np.eye(4)
    matrix[:3, 3] = origin
    return matrix


def _normals(offsets, faces):
    """Area-weighted unit vertex normals; (0, 0, 1) where a vertex's faces
    have no area or cancel (every vector is a unit vector, as glTF requires)."""
    from hlle_uv.geometry import measures

    return measures.vertex_normals(offsets, faces)


def _glb_views(sizes):
    """Buffer views of the GLB's five arrays, in one buffer, each 4-byte aligned.

    Parameters
    ----------
    sizes : list of int
        Bytes of the indices, positions, normals, texture coordinates and
        image, in that order.

    Returns
    -------
    views : list of dict
        The ``bufferViews`` of the document.
    starts : list of int
        Each view's offset in the binary chunk.
    binary_length : int
        The binary chunk's length, padding included.
    """
    views, starts, offset = [], [], 0
    targets = [34963, 34962, 34962, 34962, None]  # ELEMENT_ARRAY_BUFFER, ARRAY_BUFFER
    for size, target in zip(sizes, targets):
        view = {"buffer": 0, "byteOffset": offset, "byteLength": size}
        if target is not None:
            view["target"] = target
        views.append(view)
        starts.append(offset)
        offset += size + (-size) % 4
    return views, starts, offset


def _glb_document(stored, faces, pos, mime, views, binary_length) -> dict:
    """The JSON document of a GLB (its key order is the file's).

    Parameters
    ----------
    stored : StoredOutput
    faces : (m, 3) int64
    pos : (n, 3) float32
        The POSITION data, whose bounds the document states.
    mime : str
        The image's MIME type.
    views : list of dict
    binary_length : int
        As :func:`_glb_views`.
    """
    n, m = len(stored.offsets), len(faces)
    node = {"mesh": 0}
    if stored.origin.any():
        # float64 in the JSON (repr is exact), the offsets float32.
        node["translation"] = [float(x) for x in stored.origin]
    return {
        "asset": {"version": "2.0", "generator": "hlle-uv"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [node],
        "meshes": [{
            "primitives": [{
                "attributes": {"POSITION": 1, "NORMAL": 2, "TEXCOORD_0": 3},
                "indices": 0,
                "material": 0,
                "mode": 4,
            }],
        }],
        "materials": [{
            "pbrMetallicRoughness": {
                "baseColorTexture": {"index": 0},
                "metallicFactor": 0.0,
                "roughnessFactor": 1.0,
            },
            # Open surfaces are seen from both sides.
            "doubleSided": True,
        }],
        "textures": [{"sampler": 0, "source": 0}],
        "images": [{"bufferView": 4, "mimeType": mime}],
        "samplers": [{
            "magFilter": 9729, "minFilter": 9729,  # LINEAR
            "wrapS": 33071, "wrapT": 33071,  # CLAMP_TO_EDGE
        }],
        "accessors": [
            # faces are in 0..n-1, so their bounds are those of the uint32 data.
            {"bufferView": 0, "componentType": 5125, "count": 3 * m,
             "type": "SCALAR",
             "min": [int(faces.min())], "max": [int(faces.max())]},
            {"bufferView": 1, "componentType": 5126, "count": int(n),
             "type": "VEC3",
             # The spec requires POSITION bounds; float32 values are exact
             # in JSON's float64 repr, so they match the data bit for bit.
             "min": [float(x) for x in pos.min(axis=0)],
             "max": [float(x) for x in pos.max(axis=0)]},
            {"bufferView": 2, "componentType": 5126, "count": int(n),
             "type": "VEC3"},
            {"bufferView": 3, "componentType": 5126, "count": int(n),
             "type": "VEC2"},
        ],
        "bufferViews": views,
        "buffers": [{"byteLength": binary_length}],
    }


def _glb_bytes(stored, faces, texture) -> bytearray:
    """A complete binary glTF 2.0 file (deterministic bytes).

    Parameters
    ----------
    stored : StoredOutput
        Of a ``.glb`` path.
    faces : (m, 3) int64
        Indices in 0..n-1.
    texture : hlle_uv.formats.texture.Texture

    Returns
    -------
    bytearray
        The file.  Its layout is known before any array is converted, so
        each array is cast straight into its place in the file: one copy
        instead of four (astype, tobytes, padding, two joins).
    """
    n, m = len(stored.offsets), len(faces)
    image = bytes(texture.data)
    # The offsets are float32 numbers: the cast is exact, and the bounds
    # are those of the data (-0.0 included).
    pos = stored.offsets.astype("<f4")
    normals = _normals(stored.offsets, faces)
    sizes = [4 * 3 * m, 4 * 3 * n, 4 * 3 * n, 4 * 2 * n, len(image)]
    views, starts, binary_length = _glb_views(sizes)
    gltf = _glb_document(stored, faces, pos, texture.mime, views, binary_length)
    text = json.dumps(gltf, separators=(",", ":"), allow_nan=False).encode("utf-8")
    text += b" " * ((-len(text)) % 4)
    head = 12 + 8 + len(text) + 8
    # Zero-filled, so the padding needs no writing.
    out = bytearray(head + binary_length)
    struct.pack_into("<4sII", out, 0, b"glTF", 2, len(out))
    struct.pack_into("<I4s", out, 12, len(text), b"JSON")
    out[20:20 + len(text)] = text
    struct.pack_into("<I4s", out, head - 8, binary_length, b"BIN\x00")
    binary = np.frombuffer(out, dtype=np.uint8)[head:]

    def place(k, dtype, shape):
        return binary[starts[k]:starts[k] + sizes[k]].view(dtype).reshape(shape)

    place(0, "<u4", (m, 3))[...] = faces
    place(1, "<f4", (n, 3))[...] = pos
    place(2, "<f4", (n, 3))[...] = normals
    place(3, "<f4", (n, 2))[...] = stored.texcoords
    place(4, np.uint8, sizes[4])[...] = np.frombuffer(image, dtype=np.uint8)
    return out


def _obj_files(stem: str, stored, faces, texture) -> dict[str, bytes]:
    """File name -> bytes of an OBJ + MTL + image triple."""
    image_name = stem + texture.suffix
    vertices, uv = stored.vertices, stored.uv
    n, m = len(vertices), len(faces)
    # %r gives the shortest text that reads back to the same float64, so
    # coordinates survive a round trip exactly (georeferenced offsets
    # included) and bytes are deterministic.
    v_text = ("v %r %r %r\n" * n) % tuple(vertices.reshape(-1).tolist())
    vt_text = ("vt %r %r\n" * n) % tuple(uv.reshape(-1).tolist())
    # Normals from positions relative to the centre: differences of
    # georeferenced coordinates are exact there.  Nine digits hold a float32.
    centre = 0.5 * vertices.min(axis=0) + 0.5 * vertices.max(axis=0)
    normals = _normals(vertices - centre, faces)
    vn_text = ("vn %.9g %.9g %.9g\n" * n) % tuple(normals.reshape(-1).tolist())
    one = np.repeat(np.asarray(faces, np.int64) + 1, 3, axis=1)
    f_text = ("f %d/%d/%d %d/%d/%d %d/%d/%d\n" * m) % tuple(one.reshape(-1).tolist())
    obj = "".join([
        "# written by hlle-uv\n",
        f"mtllib {stem}.mtl\n",
        v_text, vt_text, vn_text,
        "usemtl hlle_uv\n",
        f_text,
    ])
    mtl = (
        "# written by hlle-uv\n"
        "newmtl hlle_uv\n"
        "Ka 1 1 1\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\n"
        f"map_Kd {image_name}\n"
    )
    return {
        f"{stem}.obj": obj.encode("utf-8"),
        f"{stem}.mtl": mtl.encode("utf-8"),
        image_name: bytes(texture.data),
    }


def write_textured(path, vertices, faces, uv, texture) -> list[Path]:
    """Write a textured mesh as GLB or OBJ+MTL+image, atomically.

    :func:`write_stored` of :func:`store_output`.

    Parameters
    ----------
    path : str or os.PathLike
        Output file; the suffix picks the format: ``.glb`` (one file, image
        embedded) or ``.obj`` (also writes ``stem.mtl`` and ``stem.png`` or
        ``stem.jpg`` beside it).
    vertices : (n, 3) float
    faces : (m, 3) int
    uv : (n, 2) float
        One texture coordinate per vertex, OBJ convention (v up).
    texture : hlle_uv.formats.texture.Texture

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    UsageError
        The suffix is neither ``.glb`` nor ``.obj``.
    InputError
        The output cannot be written (missing folder, permissions, disk
        full...): exit code 1 like every other environment problem.  This
        message names the path, since it is not an input file.  Nothing
        is left behind on failure.
    """
    _suffix_of(path)
    vertices = np.asarray(vertices, dtype=np.float64)
    uv = np.asarray(uv, dtype=np.float64)
    # Bad arrays here are a programming error, not bad user input.
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f"vertices must have shape (n, 3), got {vertices.shape}")
    if uv.shape != (len(vertices), 2):
        raise ValueError(f"uv must have shape ({len(vertices)}, 2), got {uv.shape}")
    return write_stored(path, store_output(path, vertices, uv), faces, texture)


def write_stored(path, stored, faces, texture) -> list[Path]:
    """Write the numbers of :func:`store_output` as a textured mesh, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        With the suffix ``stored`` was made for.
    stored : StoredOutput
    faces : (m, 3) int
    texture : hlle_uv.formats.texture.Texture

    Returns
    -------
    list of Path

    Raises
    ------
    As :func:`write_textured`.
    """
    path = Path(path)
    suffix = _suffix_of(path)
    if suffix != stored.suffix:
        raise ValueError(f"numbers stored for {stored.suffix}, written to {suffix}")
    faces = np.asarray(faces, dtype=np.int64)
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise ValueError(f"faces must have shape (m, 3), m > 0, got {faces.shape}")
    if faces.min() < 0 or faces.max() >= len(stored.vertices):
        raise ValueError("face indices out of range")
    folder = path.parent
    if not folder.is_dir():
        raise InputError(f"cannot write {path}: folder {folder} does not exist")
    return write_all(stored_files(path, stored, faces, texture))


def stored_files(path, stored, faces, texture) -> dict[Path, bytes]:
    """The files :func:`write_stored` writes, by path, without writing them.

    For a caller that places them together with other outputs
    (:func:`hlle_uv.formats.atomic.write_all`).  Arguments as :func:`write_stored`,
    already checked.

    Returns
    -------
    dict of Path to bytes
    """
    path = Path(path)
    if _suffix_of(path) == ".glb":
        files = {path.name: _glb_bytes(stored, np.asarray(faces, dtype=np.int64), texture)}
    else:
        files = _obj_files(path.stem, stored, np.asarray(faces, dtype=np.int64), texture)
    return {path.parent / name: blob for name, blob in files.items()}
