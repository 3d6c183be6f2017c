"""PLY, ASCII and binary: every element and list layout.

Parsed here rather than by trimesh, so that a corrupt file is refused in
our words and never sends a parser into gigabytes: the header is checked
against the file's size before anything is read
(:func:`_check_ply_header`).
"""

from __future__ import annotations

import numpy as np

from hlle_uv import _native as native
from hlle_uv.errors import InputError, count_words
from hlle_uv.formats.polygons import triangulated
from hlle_uv.formats.reading import as_numbers, check_words, list_entries, strip_bom, tokens

_native_io = native.load("io")

# A PLY header is a few hundred bytes; anything this long is not a header.
_PLY_MAX_HEADER = 1 << 20

_PLY_SIZES = {
    "char": 1, "uchar": 1, "int8": 1, "uint8": 1,
    "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
    "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4,
    "double": 8, "float64": 8,
}


def _check_ply_header(data: bytes) -> int:
    """Refuse a PLY whose header cannot be honest about its size.

    Returns
    -------
    int
        The declared vertex count.
    """
    if not data.startswith(b"ply"):
        raise InputError("not a PLY file (missing 'ply' magic)")
    end = data.find(b"end_header", 0, _PLY_MAX_HEADER)
    if end < 0:
        raise InputError("PLY header has no end_header line (truncated or corrupt)")
    newline = data.find(b"\n", end)
    body = 0 if newline < 0 else len(data) - newline - 1
    fmt = None
    elements = []  # [name, count, min bytes binary, min bytes ascii]
    for raw in data[:end].decode("ascii", errors="replace").splitlines()[1:]:
        words = raw.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        try:
            if words[0] == "format":
                fmt = words[1]
            elif words[0] == "element":
                elements.append([words[1], int(words[2]), 0, 0])
            elif words[0] == "property" and elements:
                el = elements[-1]
                if words[1] == "list":
                    # Only the count is certain: a short face list is
                    # refused by the reading, with its own message.  The
                    # item type is looked up only to refuse an unknown one.
                    _PLY_SIZES[words[3]]
                    el[2] += _PLY_SIZES[words[2]]
                    el[3] += 2
                else:
                    el[2] += _PLY_SIZES[words[1]]
                    el[3] += 2
        except (IndexError, KeyError, ValueError) as exc:
            raise InputError(f"malformed PLY header line '{raw.strip()[:60]}'") from exc
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputError(f"unsupported PLY format '{fmt}'")
    if any(el[1] < 0 for el in elements):
        raise InputError("PLY header declares a negative element count")
    column = 2 if fmt.startswith("binary") else 3
    need = sum(el[1] * el[column] for el in elements)
    if need > body:
        what = " and ".join(
            count_words(el[1], el[0], "vertices" if el[0] == "vertex" else None)
            for el in elements if el[1]
        )
        raise InputError(
            f"PLY header declares {what} but the file holds only {body:,} bytes "
            "of data (truncated or corrupt)"
        )
    if fmt == "ascii":
        stripped = data[newline + 1:].strip()
        lines = stripped.count(b"\n") + 1 if stripped else 0
        declared = sum(el[1] for el in elements)
        if lines < declared:
            raise InputError(
                f"truncated PLY: the header declares {declared:,} elements but "
                f"the file has {lines:,} data lines"
            )
    vertex = [el[1] for el in elements if el[0] == "vertex"]
    return vertex[0] if vertex else 0


_PLY_DTYPES = {
    "char": "i1", "uchar": "u1", "int8": "i1", "uint8": "u1",
    "short": "i2", "ushort": "u2", "int16": "i2", "uint16": "u2",
    "int": "i4", "uint": "u4", "int32": "i4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def _parse_ply_binary_triangles(data: bytes):
    """Vertices and faces of a binary PLY of vertices and triangles, or None.

    The common export of a scan (Igea's): one vertex element whose scalar
    properties include x, y and z, then one face element with a single
    index list of three entries per face.  Read as two record arrays,
    without trimesh's import and per-element parse.  The arrays are trimesh's: float64
    vertices from the file's type, int64 faces, file order.  Any other
    layout (ASCII, other elements, polygons, extra face properties) returns
    None for trimesh.  Call after :func:`_check_ply_header`.
    """
    end = data.find(b"end_header")
    newline = data.find(b"\n", end)
    header = data[:end].decode("ascii", errors="replace").splitlines()[1:]
    order = None
    elements = []  # [name, count, [(property, dtype or (count dtype, index dtype))]]
    for raw in header:
        words = raw.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(words[1])
        elif words[0] == "element":
            elements.append([words[1], int(words[2]), []])
        elif words[0] == "property" and elements:
            if words[1] == "list":
                elements[-1][2].append((words[4], (_PLY_DTYPES.get(words[2]), _PLY_DTYPES.get(words[3]))))
            else:
                elements[-1][2].append((words[2], _PLY_DTYPES.get(words[1])))
        else:
            return None
    if order is None or len(elements) != 2 or [e[0] for e in elements] != ["vertex", "face"]:
        return None
    (_, n_vertices, vertex_props), (_, n_faces, face_props) = elements
    names = [name for name, _ in vertex_props]
    if (len(set(names)) != len(names) or not {"x", "y", "z"} <= set(names)
            or any(not isinstance(kind, str) for _, kind in vertex_props)):
        return None
    if len(face_props) != 1 or face_props[0][0] not in ("vertex_indices", "vertex_index"):
        return None
    count_type, index_type = face_props[0][1]
    if count_type is None or index_type is None or count_type[0] == "f" or index_type[0] == "f":
        return None
    vertex_type = np.dtype([(name, order + kind) for name, kind in vertex_props])
    face_type = np.dtype([("count", order + count_type), ("index", order + index_type, 3)])
    start = newline + 1
    stop = start + n_vertices * vertex_type.itemsize
    if stop + n_faces * face_type.itemsize != len(data):
        return None  # not all triangles (or trailing bytes): trimesh decides
    records = np.frombuffer(data, dtype=vertex_type, count=n_vertices, offset=start)
    faces = np.frombuffer(data, dtype=face_type, count=n_faces, offset=stop)
    if n_faces == 0 or not np.all(faces["count"] == 3):
        return None
    vertices = np.stack([records[axis].astype(np.float64) for axis in "xyz"], axis=1)
    return vertices, faces["index"].astype(np.int64)


_ply_walk = native.declare(
    _native_io, "ply_walk", native.INT, native.BYTES, native.INT, native.INT, native.INT,
    native.INT, native.INDICES, native.INDICES, native.INDICES, native.INT, native.INT,
    native.INT, native.INDICES_OUT, native.INDICES_OUT, native.INDICES_OUT)

_PLY_FACE_LISTS = ("vertex_indices", "vertex_index")


def _ply_layout(data: bytes):
    """Format, elements and data offset of a PLY whose header passed :func:`_check_ply_header`.

    Returns
    -------
    fmt : str
    elements : list of (name, count, properties)
        ``properties``: (name, item type, count type or None for a scalar).
    start : int
        Offset of the first data byte.
    """
    end = data.find(b"end_header")
    newline = data.find(b"\n", end)
    start = len(data) if newline < 0 else newline + 1
    fmt, elements = None, []
    for raw in data[:end].decode("ascii", errors="replace").splitlines()[1:]:
        words = raw.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            if words[1] == "list":
                elements[-1][2].append((words[4], words[3], words[2]))
            else:
                elements[-1][2].append((words[2], words[1], None))
    return fmt, elements, start


def _ply_face_property(props):
    """Position of the vertex index list among a face element's properties."""
    for k, (name, kind, count_type) in enumerate(props):
        if name in _PLY_FACE_LISTS and count_type is not None:
            if _PLY_DTYPES[kind][0] == "f" or _PLY_DTYPES[count_type][0] == "f":
                raise InputError("PLY face indices or counts are not of an integer type")
            return k
    raise InputError("PLY face element has no vertex_indices list")


def _parse_ply(data: bytes):
    """Vertices and triangulated faces of any PLY (ASCII or binary).

    Reads the ``vertex`` element's x, y, z and the ``face`` element's
    vertex index lists; every other element and property (colours,
    normals, per-face texcoord lists, comments naming texture files) is
    skipped.  Call after :func:`_check_ply_header`.
    """
    fmt, elements, start = _ply_layout(data)
    names = [name for name, _, _ in elements]
    if "vertex" not in names:
        raise InputError("no vertex element in the PLY header")
    if "face" not in names:
        raise InputError("no faces: the file holds only points")
    for name, _, props in elements:
        if name == "vertex":
            for axis in "xyz":
                if not any(p[0] == axis and p[2] is None for p in props):
                    raise InputError(f"PLY vertex element has no '{axis}' property")
        if name == "face":
            _ply_face_property(props)
    if fmt == "ascii":
        vertices, indices, counts = _ply_ascii(data, elements, start)
    else:
        vertices, indices, counts = _ply_binary(data, elements, start, "<" if fmt.endswith("little_endian") else ">")
    short = counts < 3
    if short.any():
        raise InputError(
            f"{count_words(int(short.sum()), 'face')} with fewer than 3 vertices "
            "(truncated or corrupt file?)"
        )
    return triangulated(vertices, indices, counts)


def load_ply(path, data):
    """Vertices and triangulated faces of a PLY file's bytes.

    The loader :func:`hlle_uv.formats.load_mesh` calls for ``.ply``: the
    record arrays of a binary file of vertices and triangles, else
    :func:`_parse_ply`.

    Parameters
    ----------
    path : Path
        Unused.
    data : bytes
        The file, as :func:`~hlle_uv.formats.reading.read_input` read it.

    Returns
    -------
    vertices : (n, 3) float64
        In file order.
    faces : (m, 3) int64
    repairs : list of str
        Empty.
    """
    data = strip_bom(data)
    declared_vertices = _check_ply_header(data)
    vertices, faces = _parse_ply_binary_triangles(data) or _parse_ply(data)
    if len(vertices) != declared_vertices:
        raise InputError(
            f"truncated PLY: the header declares {declared_vertices:,} "
            f"vertices but {len(vertices):,} were read"
        )
    return vertices, faces, []


def _ply_binary(data, elements, start, order):
    """Vertices (n, 3), flat face indices and face sizes of a binary PLY."""
    buffer = np.frombuffer(data, dtype=np.uint8)
    at = start
    vertices = indices = counts = None
    for name, count, props in elements:
        lists = [p for p in props if p[2] is not None]
        if not lists:
            dtype = np.dtype([(f"p{k}", order + _PLY_DTYPES[kind]) for k, (_, kind, _) in enumerate(props)])
            if at + count * dtype.itemsize > len(data):
                raise InputError(f"truncated PLY: the {name} element runs past the end of the file")
            if name == "vertex" and vertices is None:
                records = np.frombuffer(data, dtype=dtype, count=count, offset=at)
                field = {p[0]: f"p{k}" for k, p in enumerate(props)}
                vertices = np.stack([records[field[a]].astype(np.float64) for a in "xyz"], axis=1)
            at += count * dtype.itemsize
            continue
        if name == "vertex":
            raise InputError("PLY vertex element with list properties is not supported")
        want = _ply_face_property(props) if name == "face" and counts is None else -1
        sizes = np.array([_PLY_SIZES[kind] for _, kind, _ in props], dtype=np.int64)
        count_sizes = np.array([_PLY_SIZES[c] if c else 0 for _, _, c in props], dtype=np.int64)
        signed = np.array([1 if c and _PLY_DTYPES[c][0] == "i" else 0 for _, _, c in props],
                          dtype=np.int64)
        # calloc'd: the walk touches only the pages it fills, and stops
        # filling at a face of fewer than 3 indices.
        offsets = np.zeros(count if want >= 0 else 0, dtype=np.int64)
        sizes_out = np.zeros_like(offsets)
        short = np.zeros(1, dtype=np.int64)
        stop = _ply_walk(buffer, len(data), at, count, len(props), sizes, count_sizes, signed,
                         int(order == ">"), want, 3, offsets, sizes_out, short)
        if stop < 0:
            raise InputError(f"truncated PLY: the {name} element runs past the end of the file "
                             "(or a list count is negative)")
        if short[0]:
            raise InputError(
                f"{count_words(int(short[0]), 'face')} with fewer than 3 vertices "
                "(truncated or corrupt file?)"
            )
        if want >= 0:
            kind = np.dtype(order + _PLY_DTYPES[props[want][1]])
            counts = sizes_out
            indices = _gather_lists(buffer, offsets, counts, kind)
        at = stop
    return vertices, indices, counts


def _gather_lists(buffer, offsets, counts, kind):
    """Items of variable-length lists at byte ``offsets`` of ``buffer``, flattened, as int64."""
    n = len(counts)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    c = int(counts[0])
    stride = int(offsets[1] - offsets[0]) if n > 1 else 0
    if np.all(counts == c) and (n == 1 or np.all(np.diff(offsets) == stride)) and c:
        # Equal lists at a constant stride (all triangles): a strided view.
        view = np.ndarray((n, c), dtype=kind, buffer=buffer, offset=int(offsets[0]),
                          strides=(stride, kind.itemsize))
        return view.astype(np.int64).reshape(-1)
    total = int(counts.sum())
    first = np.repeat(offsets, counts) + (
        np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)) * kind.itemsize
    raw = buffer[first[:, None] + np.arange(kind.itemsize)]
    return raw.reshape(-1).view(kind).astype(np.int64)


def _ply_ascii(data, elements, start):
    """Vertices (n, 3), flat face indices and face sizes of an ASCII PLY (one record a line)."""
    body = data[start:]
    if b"\x00" in body:
        raise InputError("binary data in an ASCII PLY file")
    check_words(body, "PLY data")
    lines = [line for line in body.split(b"\n") if not line.isspace() and line]
    at = 0
    vertices = indices = counts = None
    for name, count, props in elements:
        if at + count > len(lines):
            raise InputError(
                f"truncated PLY: the header declares {count:,} {name} records but the file "
                f"has {max(len(lines) - at, 0):,} more data lines"
            )
        block = lines[at:at + count]
        at += count
        if name == "vertex" and vertices is None:
            tok, _, n_tok = tokens(block, "PLY vertex lines")
            column = _ply_columns(tok, n_tok, props, [next(k for k, p in enumerate(props) if p[0] == a)
                                                      for a in "xyz"])
            vertices = as_numbers(tok[column], np.float64, "PLY vertex line")
            # Rounded to the declared types, as a binary file of them holds.
            kinds = [next(p[1] for p in props if p[0] == a) for a in "xyz"]
            with np.errstate(all="ignore"):
                for k, kind in enumerate(kinds):
                    if _PLY_DTYPES[kind] != "f8":
                        vertices[:, k] = vertices[:, k].astype(_PLY_DTYPES[kind]).astype(np.float64)
        elif name == "face" and counts is None:
            tok, _, n_tok = tokens(block, "PLY face lines")
            want = _ply_face_property(props)
            column = _ply_columns(tok, n_tok, props, [want])[:, 0]
            counts = as_numbers(tok[column], np.int64, "PLY face line")
            if (counts < 0).any():
                raise InputError("a negative vertex count in a PLY face line")
            line_start = np.cumsum(n_tok) - n_tok
            if np.any(column - line_start + 1 + counts > n_tok):
                raise InputError("PLY face line with fewer indices than its count "
                                 "(truncated or corrupt file?)")
            indices = list_entries(tok, column + 1, counts, "PLY face line")
    return vertices, indices, counts


def _ply_columns(tok, n_tok, props, wanted):
    """Token positions (lines, len(wanted)) of the properties ``wanted`` in each line."""
    line_start = np.cumsum(n_tok) - n_tok
    last = max(wanted)
    if all(props[k][2] is None for k in range(last)):
        # Only scalars before them: fixed columns.
        if np.any(n_tok < last + 1):
            raise InputError("PLY data line with fewer values than its properties "
                             "(truncated or corrupt file?)")
        return line_start[:, None] + np.array(wanted)
    # A list before them: walk each line (unusual layouts only).
    out = np.empty((len(n_tok), len(wanted)), dtype=np.int64)
    for row, (s, n) in enumerate(zip(line_start.tolist(), n_tok.tolist())):
        at, where = 0, {}
        for k, (_, _, count_type) in enumerate(props[:last + 1]):
            where[k] = at
            if count_type is None:
                at += 1
            elif k < last:
                if at >= n:
                    break
                length = as_numbers(tok[s + at:s + at + 1], np.int64, "PLY data line")[0]
                if length < 0:
                    raise InputError("a negative list count in a PLY data line")
                at += 1 + int(length)
        if where.get(last, n) >= n:
            raise InputError("PLY data line with fewer values than its properties "
                             "(truncated or corrupt file?)")
        out[row] = [s + where[k] for k in wanted]
    return out
