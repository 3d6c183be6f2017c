"""glTF and GLB read here: UV meshes, their node transforms and textures.

The document is walked directly (:func:`read_gltf`) rather than through
trimesh, so that node transforms are applied in float64 and a GLB of
ours reads back bit for bit as :func:`hlle_uv.formats.store_output`
predicts; what this leaves (compressed or sparse data, extensions) raises
:class:`NotRead` for :func:`hlle_uv.formats.gltf.trimesh_uv_mesh`.
"""

from __future__ import annotations

import json
import struct

import numpy as np

from hlle_uv.errors import InputError
from hlle_uv.formats.reading import one_line, read_side_file


class NotRead(Exception):
    """A glTF feature :func:`read_gltf` leaves to trimesh."""


# componentType -> numpy dtype, and the divisor of normalized integers.
_GLTF_COMPONENTS = {5120: ("i1", 127.0), 5121: ("u1", 255.0), 5122: ("<i2", 32767.0),
                    5123: ("<u2", 65535.0), 5125: ("<u4", None), 5126: ("<f4", None)}
_GLTF_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def _gltf_document(path, data, suffix):
    """(JSON document, GLB binary chunk or None) of a glTF or GLB file."""
    if suffix == ".gltf":
        try:
            return json.loads(data), None
        except (UnicodeDecodeError, ValueError) as exc:
            raise InputError(f"not a glTF file (invalid JSON: {one_line(exc)})") from exc
    total = struct.unpack_from("<I", data, 8)[0]
    offset, document, binary = 12, None, None
    while offset + 8 <= total:
        length, kind = struct.unpack_from("<I4s", data, offset)
        chunk = data[offset + 8:offset + 8 + length]
        if len(chunk) != length:
            raise InputError("truncated GLB: a chunk runs past the end of the file")
        if kind == b"JSON" and document is None:
            try:
                document = json.loads(chunk)
            except (UnicodeDecodeError, ValueError) as exc:
                raise InputError(f"corrupt GLB: invalid JSON chunk ({one_line(exc)})") from exc
        elif kind == b"BIN\x00" and binary is None:
            binary = chunk
        offset += 8 + length + (-length) % 4
    if not isinstance(document, dict):
        raise InputError("corrupt GLB: no JSON chunk")
    return document, binary


def _uri_bytes(path, uri):
    """Bytes of a glTF ``uri``: a data URI or a file beside the glTF."""
    import base64
    from urllib.parse import unquote

    if uri.startswith("data:"):
        head, _, body = uri.partition(",")
        if not head.endswith(";base64"):
            raise NotRead
        return base64.b64decode(body)
    return read_side_file(path.parent / unquote(uri), f"glTF resource '{uri}'")


class _Resources:
    """The bytes behind a glTF document's accessors, each buffer read once.

    Parameters
    ----------
    path : Path
        The model (data URIs aside, buffers are files beside it).
    doc : dict
        Its JSON document.
    binary : bytes or None
        A GLB's binary chunk: buffer 0 where that has no ``uri``.
    """

    def __init__(self, path, doc, binary):
        self.path, self.doc, self.binary = path, doc, binary
        self.buffers = {}

    def buffer(self, index):
        """The bytes of buffer ``index``."""
        if index not in self.buffers:
            spec = self.doc["buffers"][index]
            if "uri" in spec:
                self.buffers[index] = _uri_bytes(self.path, spec["uri"])
            elif self.binary is not None and index == 0:
                self.buffers[index] = self.binary
            else:
                raise InputError("corrupt GLB: a buffer has no data")
        return self.buffers[index]

    def view_bytes(self, index):
        """The bytes of buffer view ``index`` and its ``byteStride`` (or None)."""
        view = self.doc["bufferViews"][index]
        start = int(view.get("byteOffset", 0))
        raw = self.buffer(view["buffer"])[start:start + int(view["byteLength"])]
        if len(raw) != int(view["byteLength"]):
            raise InputError("corrupt glTF: a buffer view runs past its buffer")
        return raw, view.get("byteStride")

    def accessor(self, index):
        """Accessor ``index`` as (count, width): floats as float64, integers as stored."""
        acc = self.doc["accessors"][index]
        if "sparse" in acc or "bufferView" not in acc:
            raise NotRead
        dtype, divisor = _GLTF_COMPONENTS[acc["componentType"]]
        width = _GLTF_WIDTH[acc["type"]]
        count = int(acc["count"])
        raw, stride = self.view_bytes(acc["bufferView"])
        item = np.dtype(dtype).itemsize * width
        stride = int(stride or item)
        start = int(acc.get("byteOffset", 0))
        if count and start + stride * (count - 1) + item > len(raw):
            raise InputError("corrupt glTF: an accessor runs past its buffer view")
        rows = np.ndarray((count, width), dtype=dtype, buffer=raw, offset=start,
                          strides=(stride, np.dtype(dtype).itemsize))
        if acc.get("normalized") and divisor is not None:
            return np.maximum(rows / divisor, -1.0)
        # float32 widens exactly; integers (indices) stay integers.
        return rows.astype(np.float64) if rows.dtype.kind == "f" else rows.copy()


def _scene_roots(doc, nodes):
    """The root nodes of the default scene (or of the node forest, without scenes)."""
    scenes = doc.get("scenes") or []
    if scenes:
        return scenes[int(doc.get("scene", 0))].get("nodes", [])
    children = {c for n in nodes for c in n.get("children", [])}
    return [k for k in range(len(nodes)) if k not in children]


def _primitive_part(prim, world, resources):
    """(world positions (p, 3), faces (f, 3), uv (p, 2)) of one triangle primitive."""
    if prim.get("mode", 4) != 4 or prim.get("extensions"):
        raise NotRead
    attributes = prim["attributes"]
    if "TEXCOORD_0" not in attributes:
        raise InputError("no texture coordinates (TEXCOORD_0) in the file")
    points = resources.accessor(attributes["POSITION"])
    uv = resources.accessor(attributes["TEXCOORD_0"])[:, :2].astype(np.float64)
    if "indices" in prim:
        faces = resources.accessor(prim["indices"]).astype(np.int64).reshape(-1, 3)
    else:
        faces = np.arange(len(points) - len(points) % 3).reshape(-1, 3)
    if len(uv) != len(points) or (len(faces) and faces.max() >= len(points)):
        raise InputError("corrupt glTF: attribute counts or indices disagree")
    return transformed(points, world), faces, uv


def _scene_parts(doc, resources):
    """The primitives of every mesh node of the default scene, in scene order.

    Returns
    -------
    parts : list of (positions, faces, uv)
        As :func:`_primitive_part`, node transforms composed and applied.
    materials : list of int or None
        Each part's material.
    """
    nodes = doc.get("nodes") or []
    roots = _scene_roots(doc, nodes)
    parts, materials = [], []
    stack = [(int(k), np.eye(4)) for k in reversed(roots)]
    visits = 0
    while stack:
        k, parent = stack.pop()
        # glTF nodes form trees: more visits than nodes means a cycle
        # (or a shared child), which would never end.
        visits += 1
        if visits > len(nodes):
            raise InputError("corrupt glTF: the node hierarchy is not a tree")
        node = nodes[k]
        world = parent @ _node_matrix(node)
        if "mesh" in node:
            for prim in doc["meshes"][node["mesh"]]["primitives"]:
                parts.append(_primitive_part(prim, world, resources))
                materials.append(prim.get("material"))
        for child in reversed(node.get("children", [])):
            stack.append((int(child), world))
    return parts, materials


def read_gltf(path, data, suffix, want_texture):
    """Vertices, faces, per-corner UVs and base-colour texture of a glTF.

    Node transforms are composed and applied in float64.  Triangle
    primitives of every mesh node of the default scene are concatenated in
    scene order; a primitive without TEXCOORD_0 is an error.

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    corner_uv : (m, 3, 2) float64
        OBJ convention (v up).
    image : hlle_uv.formats.texture.Texture or None
        Only with ``want_texture``.

    Raises
    ------
    NotRead
        Compressed, sparse or otherwise unusual data, for trimesh.
    """
    doc, binary = _gltf_document(path, data, suffix)
    if doc.get("extensionsRequired"):
        raise NotRead
    resources = _Resources(path, doc, binary)
    try:
        parts, materials = _scene_parts(doc, resources)
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise InputError(f"corrupt glTF: {type(exc).__name__} {one_line(exc)}") from exc
    if not parts:
        raise InputError("no faces: the file holds no triangle geometry")
    offsets = np.cumsum([0] + [len(p[0]) for p in parts[:-1]])
    vertices = np.concatenate([p[0] for p in parts])
    faces = np.concatenate([p[1] + o for p, o in zip(parts, offsets)])
    uv = np.concatenate([p[2] for p in parts])
    # glTF's v points down; 1 - v in float64 is what the writer inverts.
    uv[:, 1] = 1.0 - uv[:, 1]
    image = _gltf_texture(doc, materials, resources.view_bytes, path) if want_texture else None
    return vertices, faces, uv[faces], image


def _node_matrix(node):
    """A glTF node's local transform (column-major ``matrix`` or T R S), float64."""
    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T
    matrix = np.eye(4)
    x, y, z, w = (float(c) for c in node.get("rotation", (0.0, 0.0, 0.0, 1.0)))
    if (x, y, z, w) != (0.0, 0.0, 0.0, 1.0):
        matrix[:3, :3] = [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    matrix[:3, :3] *= np.asarray(node.get("scale", (1.0, 1.0, 1.0)), dtype=np.float64)
    matrix[:3, 3] = np.asarray(node.get("translation", (0.0, 0.0, 0.0)), dtype=np.float64)
    return matrix


def transformed(points, matrix):
    """``points`` (float64) under a 4×4 affine ``matrix``.

    A pure translation is one float64 addition per coordinate, the sum
    :func:`hlle_uv.formats.store_output` predicts, so a GLB of ours reads
    back bit for bit as the run measured it.
    """
    linear, shift = matrix[:3, :3], matrix[:3, 3]
    if np.array_equal(linear, np.eye(3)):
        return points + shift if shift.any() else points.copy()
    return points @ linear.T + shift


def _gltf_texture(doc, materials, view_bytes, path):
    """The base-colour image of the first textured material used, or None."""
    from hlle_uv.formats.texture import texture_from_bytes

    try:
        for index in materials:
            if index is None:
                continue
            pbr = doc["materials"][index].get("pbrMetallicRoughness", {})
            if "baseColorTexture" not in pbr:
                continue
            source = doc["textures"][pbr["baseColorTexture"]["index"]].get("source")
            if source is None:
                continue
            image = doc["images"][source]
            raw = (view_bytes(image["bufferView"])[0] if "bufferView" in image
                   else _uri_bytes(path, image["uri"]))
            return texture_from_bytes(raw)
    except (KeyError, IndexError, TypeError, InputError, NotRead):
        return None
    return None
