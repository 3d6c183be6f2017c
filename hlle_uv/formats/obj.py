"""Wavefront OBJ: vertices, polygons and texture coordinates.

OBJ is parsed here rather than by trimesh because trimesh's OBJ loader
drops unreferenced vertices silently, splits vertices at UV seams and
material boundaries (which cuts the surface), maps index 0 to the last
vertex and skips faces with fewer than three indices; hlle-uv needs the
file's exact vertex order and topology.  Files of nothing but ``v`` and
``f`` lines, the common export of a scan, take a compiled path
(:func:`_parse_obj_plain`).
"""

from __future__ import annotations

import re
import warnings

import numpy as np

from hlle_uv import _native as native
from hlle_uv.errors import InputError, count_words
from hlle_uv.formats.polygons import polygon_triangles
from hlle_uv.formats.reading import (
    MAX_WORD,
    as_numbers,
    leading_floats,
    longest_word,
    read_side_file,
    strip_bom,
    tokens,
)

_native_io = native.load("io")

# The longest face word (``v/vt/vn`` of three 19-digit indices and signs).
_MAX_FACE_WORD = 64


def _obj_text(data: bytes) -> bytes:
    """An OBJ's bytes without BOM, comments and line continuations, ``\\n`` line ends.

    Kept as bytes: comments and names may be in any encoding, and only the
    ASCII numeric lines matter.
    """
    data = strip_bom(data)
    if b"\x00" in data:
        raise InputError("binary data where an OBJ text file was expected")
    text = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n").replace(b"\\\n", b" ")
    return re.sub(rb"#[^\n]*", b"", text)


def _statements(text: bytes, keyword: str) -> list[bytes]:
    """Bodies of every ``keyword`` line, in file order."""
    # A bare keyword (a file cut right after it) yields an empty body.
    key = keyword.encode()
    return re.findall(rb"^[ \t]*" + key + rb"(?:[ \t]([^\n]*))?$", text, flags=re.MULTILINE)


def _resolve_obj_index(raw, line, before, total, what):
    """OBJ 1-based / negative-relative indices to 0-based, checked.

    ``before[l]`` is the number of ``what`` records defined before face line
    ``l`` (negative indices count back from there).
    """
    idx = np.where(raw > 0, raw - 1, raw)
    neg = raw < 0
    if neg.any():
        idx = np.where(neg, before[line] + raw, idx)
    bad = (raw == 0) | (idx < 0) | (idx >= total)
    if bad.any():
        n_bad = len(np.unique(line[bad]))
        raise InputError(
            f"{count_words(n_bad, 'face')} with {what} indices out of range "
            f"(the file has {count_words(total, what, what + 's' if what != 'vertex' else 'vertices')})"
        )
    return idx


# The bytes of a plain OBJ: the two keywords, the characters of decimal
# numbers and the whitespace bytes.split() splits on.  Every whitespace byte
# is below b"!" and every other one above it; b"v" and b"f" are the only
# ones above b"e".
_PLAIN_BYTES = b"vf0123456789+-.eE \t\n\r\x0b\x0c"
# What float() and int() accept beyond that (1_000, nan, inf, Infinity in
# any case): a file with any other byte is not plain.
_PLAIN_WORD_EXTRA = b"_nNaAiIFtTyY"


def _parse_obj_plain(data: bytes):
    """Vertices and faces of an OBJ made only of ``v x y z`` and ``f a b c`` lines, or None.

    The common export of a scan, read without a Python object per number:
    by two compiled passes (:func:`_scan_obj_plain`), or where those are
    unsure, by numpy's byte scans and strtod.  Anything
    else (normals, texture coordinates, polygons, groups, relative or
    out-of-range indices, vertices after faces) returns None for
    :func:`parse_obj`, which also words the errors.

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        0-based.
    """
    data = strip_bom(data)
    if b"/" in data or b"\\" in data:
        return None
    vertices, faces, status = _scan_obj_plain(np.frombuffer(data, dtype=np.uint8))
    if status == _SCAN_READ:
        return vertices, faces
    if status == _SCAN_NOT_PLAIN:
        return None
    if longest_word(np.frombuffer(data, dtype=np.uint8), len(data)) > MAX_WORD:
        return None  # a huge number (or a long comment word): the general reading decides
    if b"#" in data:
        data = re.sub(rb"(?m)^[ \t]*#[^\n]*", b"", data)
    other = data.translate(None, _PLAIN_BYTES)
    if other:
        if other.translate(None, _PLAIN_WORD_EXTRA):
            return None  # e.g. o, g, s, usemtl, vn: words no number can hold
        return _parse_obj_plain_words(data)
    return _parse_obj_plain_bytes(data)


# What :func:`_scan_obj_plain` found.
_SCAN_READ, _SCAN_NOT_PLAIN, _SCAN_UNSURE = 0, 1, 2

_scan_obj_plain_count = native.declare(
    _native_io, "scan_obj_plain_count", native.INT, native.BYTES, native.INT, native.INDICES_OUT)
_scan_obj_plain_read = native.declare(
    _native_io, "scan_obj_plain_read", native.INT, native.BYTES, native.INT, native.INT,
    native.INT, native.REALS_OUT, native.INDICES_OUT)


def _scan_obj_plain(data):
    """Two compiled passes over a plain OBJ: (vertices, faces, status).

    ``status`` is _SCAN_READ with the arrays of :func:`_parse_obj_plain`
    (faces 0-based), _SCAN_NOT_PLAIN where that returns None for certain
    (another keyword, a byte outside ``_PLAIN_BYTES``, words not four to a
    keyword, vertices after faces, an index out of range), and
    _SCAN_UNSURE where a word is not a number this reads (``1e``, ``--1``,
    ``nan``, ``1_0``, an index with a point): the numpy reading then
    decides, and words the errors.  A float is read as ``m × 10^e`` or ``m
    / 10^-e`` where ``m < 2^53`` and ``|e| <= 22``, which IEEE arithmetic
    rounds once, to the nearest double as strtod; others by the C
    library's correctly rounded strtod itself (6.123234e-17,
    0.12345678901234567), which reads them to the nearest double like
    Python's float().  An index is read as an integer.  Comment lines (a
    '#' after nothing but spaces and tabs) are skipped as the numpy reading
    removes them; a '#' anywhere else is not plain.  Compiled, because the
    numpy reading takes ten passes over the file and two strtod sweeps
    that hold the interpreter lock.

    Parameters
    ----------
    data : (b,) uint8
        The file's bytes.

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        Both empty unless ``status`` is _SCAN_READ.
    status : int
    """
    counts = np.zeros(2, dtype=np.int64)
    status = _scan_obj_plain_count(data, len(data), counts)
    n_v, n_f = (int(c) for c in counts)
    vertices = np.empty((n_v, 3), dtype=np.float64)
    faces = np.empty((n_f, 3), dtype=np.int64)
    if status == _SCAN_READ:
        status = _scan_obj_plain_read(data, len(data), n_v, n_f, vertices, faces)
    if status != _SCAN_READ:
        return vertices[:0], faces[:0], status
    return vertices, faces, status


def _parse_obj_plain_bytes(data: bytes):
    """:func:`_parse_obj_plain` of comment-free ``data`` made of ``_PLAIN_BYTES``.

    The word structure is checked on the byte array and the numbers are
    converted by ``np.fromstring``, whose strtod/strtoll give the same
    values as float()/int() for the words that pass here; whatever it
    cannot read completely goes to :func:`_parse_obj_plain_words`.
    """
    arr = np.frombuffer(data, dtype=np.uint8)
    in_word = arr > 32
    first = in_word.copy()
    first[1:] &= ~in_word[:-1]
    tags = np.flatnonzero(arr > ord("e"))
    n_tags = len(tags)
    if not n_tags or np.count_nonzero(first) != 4 * n_tags:
        return None
    # Each keyword is a one-byte word followed by exactly three others, and
    # the words add up, so every fourth word is a keyword, as the split
    # reading requires.
    after = tags + 1
    if not first[tags].all() or (after[-1] < len(arr) and in_word[after[-1]]):
        return None
    if in_word[after[:-1]].any():
        return None
    # Four words per keyword: every fourth word starts at a keyword (a
    # strided comparison, where a segmented count would be many times slower).
    if not np.array_equal(np.flatnonzero(first)[0::4], tags):
        return None
    n_v = int(np.count_nonzero(arr[tags] == ord("v")))
    if n_v == 0 or n_v == n_tags or not np.all(arr[tags[:n_v]] == ord("v")):
        return None
    split = int(tags[n_v])
    blank = bytes.maketrans(b"vf", b"  ")
    try:
        # numpy < 2.3 only warns when it stops at a word it cannot read.
        with warnings.catch_warnings():
            warnings.simplefilter("error", DeprecationWarning)
            vertices = np.fromstring(data[:split].translate(blank), dtype=np.float64, sep=" ")
            faces = np.fromstring(data[split:].translate(blank), dtype=np.int64, sep=" ")
    except (ValueError, DeprecationWarning):
        return _parse_obj_plain_words(data)
    if len(vertices) != 3 * n_v or len(faces) != 3 * (n_tags - n_v):
        return _parse_obj_plain_words(data)
    vertices = vertices.reshape(n_v, 3)
    faces = faces.reshape(-1, 3)
    # strtoll saturates where int() overflows: both end up out of range.
    if faces.min() < 1 or faces.max() > n_v:
        return None
    return vertices, faces - 1


def _parse_obj_plain_words(data: bytes):
    """:func:`_parse_obj_plain` of comment-free ``data`` by ``bytes.split``.

    Reads the spellings ``np.fromstring`` does not take (``1_000``,
    ``nan``, ``inf``) exactly as float() and int() do.
    """
    words = data.split()
    if not words or len(words) % 4:
        return None
    tags = words[0::4]
    n_v = tags.count(b"v")
    if n_v == 0 or n_v + tags.count(b"f") != len(tags) or tags[:n_v].count(b"v") != n_v:
        return None
    del words[0::4]
    try:
        vertices = np.array(words[:3 * n_v], dtype=np.float64).reshape(n_v, 3)
        faces = np.array(words[3 * n_v:], dtype=np.int64).reshape(-1, 3)
    except (ValueError, OverflowError):
        return None
    if not len(faces) or faces.min() < 1 or faces.max() > n_v:
        return None
    return vertices, faces - 1


def parse_obj(data: bytes, *, want_uv: bool = False):
    """Vertices, triangulated faces and (optionally) per-corner UVs of an OBJ.

    Returns
    -------
    vertices : (n, 3) float64
        Every ``v`` line, in file order.
    faces : (m, 3) int64
        Polygons triangulated by :func:`~hlle_uv.formats.polygons.polygon_triangles`.
    corner_uv : (m, 3, 2) float64 or None
        Only with ``want_uv``.
    """
    text = _obj_text(data)
    v_bodies = _statements(text, "v")
    f_bodies = _statements(text, "f")
    if not v_bodies and not f_bodies:
        raise InputError("no vertex or face data found (not an OBJ file?)")
    # Vertices first: a file cut inside its vertex block should say so, not
    # just "no faces".
    vertices = leading_floats(v_bodies, "vertex", 3) if v_bodies else np.zeros((0, 3))
    if not f_bodies:
        raise InputError("no faces: the file holds only points")

    tok, line, counts = tokens(f_bodies, "face lines", _MAX_FACE_WORD)
    short = counts < 3
    if short.any():
        raise InputError(
            f"{count_words(int(short.sum()), 'face line')} with fewer than 3 vertices "
            "(truncated or corrupt file?)"
        )
    head = np.char.partition(tok, b"/")
    vt_part = np.char.partition(head[:, 2], b"/")[:, 0]
    raw_v = as_numbers(head[:, 0], np.int64, "face line")

    # Relative (negative) indices count back from the face line, so they
    # need the number of records defined before each face line.
    need_order = bool((raw_v < 0).any())
    raw_vt = None
    if want_uv:
        missing = vt_part == b""
        if missing.all():
            raise InputError("no texture coordinates (faces have no v/vt indices)")
        if missing.any():
            raise InputError(
                f"{count_words(len(np.unique(line[missing])), 'face')} without texture "
                "coordinates (f v/vt ...)"
            )
        raw_vt = as_numbers(vt_part, np.int64, "face line")
        need_order |= bool((raw_vt < 0).any())
    before_v = before_vt = None
    if need_order:
        kinds = np.array(re.findall(rb"^[ \t]*(vt|v|f)(?:[ \t]|$)", text, flags=re.MULTILINE))
        is_f = kinds == b"f"
        before_v = np.cumsum(kinds == b"v")[is_f]
        before_vt = np.cumsum(kinds == b"vt")[is_f]
    v_idx = _resolve_obj_index(raw_v, line, before_v, len(vertices), "vertex")
    corners = polygon_triangles(vertices, v_idx, counts)
    faces = v_idx[corners]

    corner_uv = None
    if want_uv:
        vt_bodies = _statements(text, "vt")
        if not vt_bodies:
            raise InputError("no texture coordinates (no vt lines)")
        vt = leading_floats(vt_bodies, "vt", 2)
        vt_idx = _resolve_obj_index(raw_vt, line, before_vt, len(vt), "texture coordinate")
        corner_uv = vt[vt_idx[corners]]
    return vertices, faces, corner_uv


def load_obj(path, data):
    """Vertices and triangulated faces of an OBJ file's bytes.

    The loader :func:`hlle_uv.formats.load_mesh` calls for ``.obj``: the
    compiled reading of a plain file, else :func:`parse_obj`.

    Parameters
    ----------
    path : Path
        Unused: an OBJ is read without its material files.
    data : bytes
        The file, as :func:`~hlle_uv.formats.reading.read_input` read it.

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    repairs : list of str
        Empty.
    """
    data = strip_bom(data)
    vertices, faces = _parse_obj_plain(data) or parse_obj(data)[:2]
    return vertices, faces, []


def obj_texture(path, data):
    """The first ``map_Kd`` image of an OBJ's first material library, or None."""
    from hlle_uv.formats.texture import texture_from_bytes

    found = re.search(rb"(?m)^[ \t]*mtllib[ \t]+([^\r\n#]+?)[ \t]*$", data)
    if found is None:
        return None
    try:
        mtl = read_side_file(path.parent / found.group(1).decode("utf-8"), "MTL file")
        image = re.search(rb"(?m)^[ \t]*map_Kd[ \t]+(?:-\S+[ \t]+\S+[ \t]+)*([^\r\n#]+?)[ \t]*$", mtl)
        if image is None:
            return None
        return texture_from_bytes(read_side_file(path.parent / image.group(1).decode("utf-8"),
                                                 "OBJ's texture image"))
    except (OSError, UnicodeDecodeError, InputError):
        return None
