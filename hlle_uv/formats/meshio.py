"""Reading meshes and writing textured results.

This is the only module of hlle-uv that imports trimesh.  OBJ is parsed
here directly rather than by trimesh because trimesh's OBJ loader drops
unreferenced vertices silently, splits vertices at UV seams and material
boundaries (which cuts the surface), maps index 0 to the last vertex and
skips faces with fewer than three indices; hlle-uv needs the file's exact
vertex order and topology.  PLY, OFF and STL are parsed here too (every
PLY element and list layout, OFF polygons of mixed sizes, ASCII and
binary STL), so that a corrupt file is refused in our words and never
sends trimesh into gigabytes, tracebacks or text-encoding guesses; only
glTF goes through trimesh, silenced, after its JSON has been decoded and
checked here.

Before any format is parsed, :func:`_read_input` refuses what is not a
regular file, a file larger than :data:`MAX_FILE_BYTES`, and a file whose
first bytes are not of its format.  Text readers ignore a UTF-8
byte-order mark and refuse words longer than :data:`_MAX_WORD`; polygons
are triangulated by :func:`_polygon_triangles` (convex ones fanned,
others ear-clipped); coordinates beyond :data:`MAX_COORDINATE` are
refused.

Every failure is an :class:`~hlle_uv.errors.InputError` with a one-line
message; messages about an input file do not name it (the CLI prefixes
``PATH: ``).
"""

from __future__ import annotations

import json
import logging
import os
import re
import stat
import struct
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hlle_uv import _native as native
from hlle_uv.formats.atomic import write_all
from hlle_uv.errors import InputError, UsageError, count_words
from hlle_uv.app.files import MAX_INPUT_BYTES
from hlle_uv.surface import Mesh

_native_io = native.load("io")

#: Suffixes :func:`load_mesh` accepts.
MESH_SUFFIXES = (".obj", ".ply", ".off", ".stl", ".glb", ".gltf")

#: Suffixes :func:`write_textured` accepts.
OUTPUT_SUFFIXES = (".glb", ".obj")

# A PLY header is a few hundred bytes; anything this long is not a header.
_PLY_MAX_HEADER = 1 << 20

_PLY_SIZES = {
    "char": 1, "uchar": 1, "int8": 1, "uint8": 1,
    "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
    "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4,
    "double": 8, "float64": 8,
}


def _one_line(exc: BaseException, limit: int = 160) -> str:
    """First line of an exception message, shortened, never empty."""
    text = str(exc).strip().splitlines()
    text = text[0] if text else type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _clean_message(text: str) -> str:
    """A parser's message without numpy scalar reprs (``np.str_('1,5')``)."""
    return re.sub(r"np\.(?:str_|float\d*|int\d*|uint\d*|bool_?)\(([^()]*)\)", r"\1", text)


#: The largest mesh file read, in bytes (:data:`hlle_uv.app.files.MAX_INPUT_BYTES`,
#: the bound of every input): a bigger file is refused before anything is
#: allocated.
MAX_FILE_BYTES = MAX_INPUT_BYTES

# How much of a file is read to recognise its format before the rest.
_SNIFF_BYTES = 1 << 16

#: The longest number the text readers take, in characters: room for any
#: float64 written in fixed point with decimals (``%.25f`` of 1e300 has 327
#: characters; the shortest round trip needs at most 24).  A longer word is
#: refused before any array is sized by it.
_MAX_WORD = 400

# The longest face word (``v/vt/vn`` of three 19-digit indices and signs).
_MAX_FACE_WORD = 64

#: Coordinates beyond this are refused: squared distances and cross
#: products of coordinates up to 1e150 stay below 1e301, inside float64's
#: range (1.8e308), so no later arithmetic overflows to inf.
MAX_COORDINATE = 1e150

_BOM = b"\xef\xbb\xbf"

_longest_word = native.declare(_native_io, "longest_word", native.INT, native.BYTES, native.INT)


def _strip_bom(data: bytes) -> bytes:
    """``data`` without a leading UTF-8 byte-order mark (editors add one)."""
    return data[3:] if data.startswith(_BOM) else data


def _check_words(data: bytes, what: str, limit: int = _MAX_WORD) -> int:
    """Refuse a word longer than ``limit`` characters in ``data``; the longest one's length."""
    longest = _longest_word(np.frombuffer(data, dtype=np.uint8), len(data)) if data else 0
    if longest > limit:
        raise InputError(
            f"a word of more than {limit} characters in the {what} (corrupt file?)"
        )
    return longest


def _file_kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "directory"), (stat.S_ISFIFO, "named pipe (FIFO)"),
                       (stat.S_ISCHR, "character device"),
                       (stat.S_ISBLK, "block device"), (stat.S_ISSOCK, "socket")):
        if test(mode):
            return name
    return "special file"


def _sniff(head: bytes, suffix: str, size: int):
    """Refuse a file whose first bytes are not of its format, before reading it all."""
    text = _strip_bom(head)
    if suffix in (".obj", ".off") and b"\x00" in text:
        raise InputError(f"binary data where an {suffix[1:].upper()} text file was expected")
    if suffix == ".ply" and not text.startswith(b"ply") and not text.isspace():
        raise InputError("not a PLY file (missing 'ply' magic)")
    if suffix == ".stl" and not _stl_binary_size_matches(head, size):
        if text.lstrip()[:5].lower() != b"solid" and not text.isspace():
            raise InputError(
                "not an STL file (binary size does not match its triangle count, "
                "and it is not ASCII STL)"
            )
    if suffix == ".glb":
        if len(head) < 12 or head[:4] != b"glTF":
            raise InputError("not a GLB file (missing 'glTF' magic)")
        (declared,) = struct.unpack_from("<I", head, 8)
        if declared > size:
            raise InputError(
                f"truncated GLB: the header declares {declared:,} bytes but the "
                f"file has {size:,}"
            )


def _read_input(path) -> tuple[Path, bytes]:
    """Bytes of a mesh file after the checks common to every format.

    Only regular files are read (a symlink to one is fine): a FIFO would
    block the open, a device would never end.  The file's type is checked
    on the path before opening and again on the open descriptor (opened
    non-blocking, so a FIFO swapped in between cannot hang it); the size is
    bounded by :data:`MAX_FILE_BYTES` and the first bytes must look like
    the format before the rest is read.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise InputError("file not found") from None
    except OSError as exc:
        raise InputError(f"cannot read file: {exc.strerror or _one_line(exc)}") from exc
    if stat.S_ISDIR(info.st_mode):
        raise InputError("is a directory, not a mesh file")
    if suffix not in MESH_SUFFIXES:
        shown = suffix or "(none)"
        raise InputError(
            f"unknown mesh format '{shown}' (expected {', '.join(MESH_SUFFIXES)})"
        )
    if not stat.S_ISREG(info.st_mode):
        raise InputError(f"is a {_file_kind(info.st_mode)}, not a regular file")
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except OSError as exc:
        raise InputError(f"cannot read file: {exc.strerror or _one_line(exc)}") from exc
    with open(fd, "rb", buffering=0) as stream:
        try:
            info = os.fstat(fd)
            if not stat.S_ISREG(info.st_mode):
                raise InputError(f"is a {_file_kind(info.st_mode)}, not a regular file")
            size = info.st_size
            if size > MAX_FILE_BYTES:
                raise InputError(
                    f"file too large: {size:,} bytes (hlle-uv reads mesh files of up to "
                    f"{MAX_FILE_BYTES:,} bytes)"
                )
            head = stream.read(min(size, _SNIFF_BYTES))
            if not head or (len(head) == size and head.isspace()):
                raise InputError("empty file")
            _sniff(head, suffix, size)
            # Read to the size stat reported, allocated once; a file that
            # grows meanwhile is read as it was.
            stream.seek(0)
            data = stream.read(size)
        except OSError as exc:
            raise InputError(f"cannot read file: {exc.strerror or _one_line(exc)}") from exc
    # isspace() stops at the first other byte, strip() would copy the file;
    # both know the same six whitespace bytes.
    if not data or data.isspace() or _strip_bom(data).isspace():
        raise InputError("empty file")
    return path, data


# --------------------------------------------------------------------- OBJ


def _obj_text(data: bytes) -> bytes:
    """An OBJ's bytes without BOM, comments and line continuations, ``\\n`` line ends.

    Kept as bytes: comments and names may be in any encoding, and only the
    ASCII numeric lines matter.
    """
    data = _strip_bom(data)
    if b"\x00" in data:
        raise InputError("binary data where an OBJ text file was expected")
    text = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n").replace(b"\\\n", b" ")
    return re.sub(rb"#[^\n]*", b"", text)


def _statements(text: bytes, keyword: str) -> list[bytes]:
    """Bodies of every ``keyword`` line, in file order."""
    # A bare keyword (a file cut right after it) yields an empty body.
    key = keyword.encode()
    return re.findall(rb"^[ \t]*" + key + rb"(?:[ \t]([^\n]*))?$", text, flags=re.M)


def _tokens(bodies: list[bytes], what: str = "file", limit: int = _MAX_WORD):
    """Whitespace tokens of many lines plus the line of each token.

    Returns
    -------
    tokens : (t,) bytes_ or object
        Fixed-width bytes where that costs at most about twice the text;
        where one long word would widen every token (a 300-character
        number among a million short ones), an object array of the words
        instead, which numpy converts one by one.
    line : (t,) int64
        Index into ``bodies`` of each token.
    counts : (len(bodies),) int64
        Tokens per line.
    """
    # NUL was rejected earlier, so it is a safe line separator; one split of
    # one string keeps the work in C.
    joined = b" \x00 ".join(bodies)
    longest = _check_words(joined, what, limit)
    words = joined.split()
    if longest * len(words) <= 2 * len(joined) + (1 << 20):
        tok = np.array(words, dtype=np.bytes_) if words else np.zeros(0, dtype="S1")
    else:
        tok = np.empty(len(words), dtype=object)
        tok[:] = words
    del words
    sep = tok == b"\x00"
    line = np.cumsum(sep)[~sep]
    tok = tok[~sep]
    counts = np.bincount(line, minlength=len(bodies))
    return tok, line, counts


def _word(token) -> str:
    """A token as the messages quote it: ASCII, short."""
    text = bytes(token).decode("ascii", errors="backslashreplace")
    return repr(text if len(text) <= 30 else text[:27] + "...")


def _list_entries(tok, first, counts, what):
    """The integers of ragged lists in a flat token array: list ``k`` is
    ``counts[k]`` tokens from ``first[k]`` on (a face's indices after its count)."""
    total = int(counts.sum())
    flat = np.repeat(first, counts) + (
        np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts))
    return _as_numbers(tok[flat], np.int64, what)


def _as_numbers(tok, dtype, what):
    """``tok`` (bytes_ array) as ``dtype``; a word that is no number is an InputError."""
    try:
        return tok.astype(dtype)
    except (ValueError, OverflowError) as exc:
        convert = float if np.dtype(dtype).kind == "f" else int
        bad = None
        for word in tok.reshape(-1):
            try:
                value = convert(word)
                if convert is int and not -(1 << 63) <= value < (1 << 63):
                    raise OverflowError
            except OverflowError:
                raise InputError(f"number out of range ({what}): {_word(word)}") from exc
            except ValueError:
                bad = word
                break
        shown = f": {_word(bad)}" if bad is not None else ""
        raise InputError(f"malformed {what}{shown}") from exc


def _obj_floats(bodies, what, need):
    """First ``need`` numbers of each line, as (len(bodies), need) float64."""
    tok, _, counts = _tokens(bodies, what + " lines")
    short = counts < need
    if short.any():
        raise InputError(
            f"{count_words(int(short.sum()), what + ' line')} with fewer than {need} "
            "numbers (truncated or corrupt file?)"
        )
    starts = np.cumsum(counts) - counts
    return _as_numbers(tok[starts[:, None] + np.arange(need)], np.float64, what + " line")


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
    :func:`_parse_obj`, which also words the errors.

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        0-based.
    """
    data = _strip_bom(data)
    if b"/" in data or b"\\" in data:
        return None
    vertices, faces, status = _scan_obj_plain(np.frombuffer(data, dtype=np.uint8))
    if status == _SCAN_READ:
        return vertices, faces
    if status == _SCAN_NOT_PLAIN:
        return None
    if _longest_word(np.frombuffer(data, dtype=np.uint8), len(data)) > _MAX_WORD:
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


def _parse_obj(data: bytes, *, want_uv: bool = False):
    """Vertices, triangulated faces and (optionally) per-corner UVs of an OBJ.

    Returns
    -------
    vertices : (n, 3) float64
        Every ``v`` line, in file order.
    faces : (m, 3) int64
        Polygons triangulated by :func:`_polygon_triangles`.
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
    vertices = _obj_floats(v_bodies, "vertex", 3) if v_bodies else np.zeros((0, 3))
    if not f_bodies:
        raise InputError("no faces: the file holds only points")

    tok, line, counts = _tokens(f_bodies, "face lines", _MAX_FACE_WORD)
    short = counts < 3
    if short.any():
        raise InputError(
            f"{count_words(int(short.sum()), 'face line')} with fewer than 3 vertices "
            "(truncated or corrupt file?)"
        )
    head = np.char.partition(tok, b"/")
    vt_part = np.char.partition(head[:, 2], b"/")[:, 0]
    raw_v = _as_numbers(head[:, 0], np.int64, "face line")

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
        raw_vt = _as_numbers(vt_part, np.int64, "face line")
        need_order |= bool((raw_vt < 0).any())
    before_v = before_vt = None
    if need_order:
        kinds = np.array(re.findall(rb"^[ \t]*(vt|v|f)(?:[ \t]|$)", text, flags=re.M))
        is_f = kinds == b"f"
        before_v = np.cumsum(kinds == b"v")[is_f]
        before_vt = np.cumsum(kinds == b"vt")[is_f]
    v_idx = _resolve_obj_index(raw_v, line, before_v, len(vertices), "vertex")
    corners = _polygon_triangles(vertices, v_idx, counts)
    faces = v_idx[corners]

    corner_uv = None
    if want_uv:
        vt_bodies = _statements(text, "vt")
        if not vt_bodies:
            raise InputError("no texture coordinates (no vt lines)")
        vt = _obj_floats(vt_bodies, "vt", 2)
        vt_idx = _resolve_obj_index(raw_vt, line, before_vt, len(vt), "texture coordinate")
        corner_uv = vt[vt_idx[corners]]
    return vertices, faces, corner_uv


# ---------------------------------------------------------------- polygons

#: The most corners of a non-convex polygon that is triangulated (ear
#: clipping and its self-intersection test take time quadratic in it:
#: about a second at this size); convex polygons of any size are fanned.
MAX_POLYGON_CORNERS = 2000


def _polygon_triangles(vertices, corner_vertex, counts):
    """Triangles of polygons, as positions into their corner arrays.

    Polygon ``i`` has the corners ``start[i] .. start[i] + counts[i] - 1``
    (``start`` the running sum of ``counts``), whose vertices are
    ``corner_vertex``.  Triangles keep the polygons' order and orientation.
    A convex polygon (in the plane of its Newell normal) is fanned from its
    first corner, decided for all polygons of one size at once; any other
    is ear-clipped, so no triangle crosses a notch.

    Returns
    -------
    (sum(counts - 2), 3) int64

    Raises
    ------
    InputError
        A self-intersecting polygon, or a non-convex one of more than
        :data:`MAX_POLYGON_CORNERS` corners.
    """
    counts = np.asarray(counts, dtype=np.int64)
    start = np.cumsum(counts) - counts
    if not len(counts) or (counts == 3).all():
        return start[:, None] + np.arange(3)
    n_tri = counts - 2
    tri_start = np.cumsum(n_tri) - n_tri
    result = np.empty((int(n_tri.sum()), 3), dtype=np.int64)
    for k in np.unique(counts).tolist():
        chosen = np.flatnonzero(counts == k)
        corner = start[chosen][:, None] + np.arange(k)
        local = np.empty((len(chosen), k - 2, 3), dtype=np.int64)
        j = np.arange(k - 2)
        local[:] = np.stack([np.zeros_like(j), j + 1, j + 2], axis=1)
        if k > 3:
            points = vertices[corner_vertex[corner]]
            for i in np.flatnonzero(~_convex(points)).tolist():
                local[i] = _triangulate_polygon(points[i])
        rows = tri_start[chosen][:, None] + np.arange(k - 2)
        result[rows] = np.take_along_axis(corner, local.reshape(len(chosen), -1), axis=1
                                          ).reshape(len(chosen), k - 2, 3)
    return result


def _newell(points):
    """Newell normals (twice the vector area) of polygons (p, k, 3), from the first corner."""
    q = points - points[:, :1]
    return np.cross(q, np.roll(q, -1, axis=1)).sum(axis=1)


def _convex(points):
    """Which polygons (p, k, 3) are convex, so that their first-corner fan covers them exactly.

    Every turn is to the left of the Newell normal and every fan triangle
    is positive: together these exclude notches and polygons that wind
    around twice (a pentagram turns left everywhere).
    """
    with np.errstate(all="ignore"):
        normal = _newell(points)
        q = points - points[:, :1]
        edge = np.roll(q, -1, axis=1) - q
        turn = np.einsum("pkj,pj->pk", np.cross(np.roll(edge, 1, axis=1), edge), normal)
        fan = np.einsum("pkj,pj->pk", np.cross(q[:, 1:-1], q[:, 2:]), normal)
        # Turning once around (2 pi), not twice: a star polygon seen from a
        # first corner near its middle turns left and fans positively too.
        length = np.linalg.norm(normal, axis=1)[:, None]
        cosine = np.einsum("pkj,pkj->pk", np.roll(edge, 1, axis=1), edge)
        total = np.arctan2(turn / np.where(length > 0, length, 1.0), cosine).sum(axis=1)
        once = np.abs(total - 2 * np.pi) < 1e-6
        return (turn >= 0).all(axis=1) & (fan > 0).all(axis=1) & once


def _triangulate_polygon(points):
    """Triangles (k - 2, 3) of local corner numbers of one polygon (k, 3) that is not convex."""
    k = len(points)
    with np.errstate(all="ignore"):
        normal = _newell(points[None])[0]
        q = points - points[0]
        scale = float(np.abs(q).max()) if k else 0.0
        area = float(np.linalg.norm(normal))
        j = np.arange(k - 2)
        fan = np.stack([np.zeros_like(j), j + 1, j + 2], axis=1)
        if not np.isfinite(area) or area <= 1e-12 * scale * scale:
            # No area at all (every corner on one line or point): the fan's
            # triangles have none either, and the mesh check removes them.
            fan_area = np.linalg.norm(np.cross(q[fan[:, 1]], q[fan[:, 2]]), axis=1).sum()
            if not np.isfinite(fan_area) or fan_area <= 1e-9 * scale * scale:
                return fan
            raise InputError(f"a self-intersecting polygon of {k} corners (its area cancels out)")
        if k > MAX_POLYGON_CORNERS:
            raise InputError(
                f"a non-convex polygon of {k:,} corners (hlle-uv triangulates non-convex "
                f"polygons of up to {MAX_POLYGON_CORNERS:,})"
            )
        # In-plane coordinates, counter-clockwise around the normal.
        n = normal / area
        u = np.cross(n, np.eye(3)[int(np.argmin(np.abs(n)))])
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        xy = np.stack([q @ u, q @ v], axis=1) / (scale or 1.0)
    if _self_intersecting(xy):
        raise InputError(f"a self-intersecting polygon of {k} corners")
    triangles = _ear_clip(xy)
    if triangles is None:
        raise InputError(f"a polygon of {k} corners that cannot be triangulated (self-intersecting?)")
    return triangles


def _cross2(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _self_intersecting(xy) -> bool:
    """Whether two non-adjacent edges of the closed polygon ``xy`` properly cross."""
    k = len(xy)
    a, b = xy, np.roll(xy, -1, axis=0)
    d = b - a
    # In blocks of edges, so the pair arrays stay small.
    for s in range(0, k, 512):
        i = np.arange(s, min(s + 512, k))[:, None]
        jj = np.arange(k)[None, :]
        adjacent = (jj == i) | (jj == (i + 1) % k) | ((jj + 1) % k == i)
        ai, di = a[i[:, 0]][:, None], d[i[:, 0]][:, None]
        o1 = _cross2(di, a[None] - ai)
        o2 = _cross2(di, b[None] - ai)
        o3 = _cross2(d[None], ai - a[None])
        o4 = _cross2(d[None], ai + di - a[None])
        crossing = (o1 * o2 < 0) & (o3 * o4 < 0) & ~adjacent
        if crossing.any():
            return True
    return False


def _ear_clip(xy):
    """Ear clipping of the simple counter-clockwise polygon ``xy`` (k, 2), or None.

    An ear is a strictly convex corner whose triangle holds no other
    corner (closed: a corner on its edge blocks it; corners at the
    triangle's own positions do not).  Each pass finds every ear at once
    and cuts those of them that are not neighbours (their diagonals do not
    cross, so they can all go): a few dozen passes instead of one per
    corner.  Where no ear is left, a
    corner on a straight line with its neighbours (a zero-area ear) is cut.
    """
    ring = np.arange(len(xy))
    triangles = []
    tol = 1e-14
    while len(ring) > 3:
        m = len(ring)
        p = xy[ring]
        prev, nxt = np.roll(p, 1, axis=0), np.roll(p, -1, axis=0)
        turn = _cross2(p - prev, nxt - p)
        candidates = np.flatnonzero(turn > tol)
        reflex = np.flatnonzero(turn <= tol)
        ears = candidates
        if len(reflex) and len(candidates):
            r = p[reflex]
            blocked = np.zeros(len(candidates), dtype=bool)
            step = max(1, (1 << 22) // len(reflex))
            for s in range(0, len(candidates), step):
                c = candidates[s:s + step]
                a, b, e = prev[c][:, None], p[c][:, None], nxt[c][:, None]
                inside = ((_cross2(b - a, r[None] - a) >= 0) & (_cross2(e - b, r[None] - b) >= 0)
                          & (_cross2(a - e, r[None] - e) >= 0))
                # A triangle's own corners, or corners at their positions, do not block it.
                same = ((r[None] == a).all(-1) | (r[None] == b).all(-1) | (r[None] == e).all(-1))
                own = ((reflex[None] == ((c - 1) % m)[:, None]) | (reflex[None] == ((c + 1) % m)[:, None]))
                blocked[s:s + step] = (inside & ~same & ~own).any(axis=1)
            ears = candidates[~blocked]
        # Ears beside a straight corner are cut one at a time, first in
        # order (cutting one gives the straight corner a real turn): cut
        # together with others, the straight corners could be left to
        # zero-area ears only.
        flat_corner = np.abs(turn) <= tol
        if len(ears) and flat_corner.any():
            apart = ears[~(flat_corner[(ears - 1) % m] | flat_corner[(ears + 1) % m])]
            ears = apart if len(apart) else ears[:1]
        if not len(ears):
            flat = np.flatnonzero(np.abs(turn) <= tol)
            if not len(flat):
                return None
            ears = flat[:1]
        # Not neighbours, and never the whole ring down to fewer than 3.
        chosen, last = [], -2
        for i in ears.tolist():
            if i - last > 1 and not (chosen and i == m - 1 and chosen[0] == 0):
                chosen.append(i)
                last = i
        chosen = np.array(chosen[:m - 3], dtype=np.int64)
        triangles.append(np.stack([ring[(chosen - 1) % m], ring[chosen], ring[(chosen + 1) % m]], axis=1))
        ring = np.delete(ring, chosen)
    triangles.append(ring[None])
    return np.concatenate(triangles).astype(np.int64)


# --------------------------------------------------------------- PLY / OFF / STL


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
                    _PLY_SIZES[words[3]]  # noqa: B018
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


def _check_off_header(data: bytes):
    """Check an OFF file's header and size; returns its words (comments removed)."""
    if b"\x00" in data:
        raise InputError("binary data where an OFF text file was expected")
    text = re.sub(rb"#[^\n]*", b"", data)
    _check_words(text, "OFF data")
    words = text.split()
    if not words or not words[0].upper().endswith(b"OFF"):
        raise InputError("not an OFF file (missing OFF header)")
    try:
        n_v, n_f = int(words[1]), int(words[2])
    except (IndexError, ValueError) as exc:
        raise InputError("malformed OFF header (expected vertex and face counts)") from exc
    if n_v < 0 or n_f < 0:
        raise InputError("OFF header declares a negative count")
    # Each face has at least its count (a short face is refused by the
    # reading, with its own message).
    if len(words) - 4 < 3 * n_v + n_f:
        raise InputError(
            f"truncated OFF: the header declares {n_v:,} vertices and {n_f:,} "
            f"faces but the file holds only {len(words) - 4:,} numbers"
        )
    return words


def _parse_off_triangles(words):
    """Vertices and faces of a plain all-triangle OFF file, or None.

    The common case (a scan saved as OFF) read with numpy, without a
    line-by-line parser.  Anything else (colours, polygons, COFF/NOFF
    variants, extra numbers) returns None for trimesh to handle.
    """
    if words[0] != b"OFF":
        return None
    n_v, n_f = int(words[1]), int(words[2])
    if len(words) != 4 + 3 * n_v + 4 * n_f:
        return None
    try:
        vertices = np.array(words[4:4 + 3 * n_v], dtype=np.float64).reshape(n_v, 3)
        faces = np.array(words[4 + 3 * n_v:], dtype=np.int64).reshape(n_f, 4)
    except ValueError:
        return None
    if not np.all(faces[:, 0] == 3):
        return None
    return vertices, faces[:, 1:]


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
    return _triangulated(vertices, indices, counts)


def _triangulated(vertices, indices, counts):
    """Vertices and triangles of polygons given as flat ``indices`` and ``counts``.

    Indices and coordinates are checked first (with the wording of
    :func:`hlle_uv.geometry.checks.validate_arrays`), as triangulating needs both.
    """
    n = len(vertices)
    bad = (indices < 0) | (indices >= n)
    if bad.any():
        polygon = np.repeat(np.arange(len(counts)), counts)
        raise InputError(
            f"{count_words(len(np.unique(polygon[bad])), 'face')} with vertex indices outside "
            f"0..{n - 1} (the mesh has {count_words(n, 'vertex', 'vertices')})"
        )
    bad_coord = ~np.isfinite(vertices).all(axis=1)
    if bad_coord.any():
        raise InputError(
            f"{count_words(int(bad_coord.sum()), 'vertex', 'vertices')} with NaN or "
            "infinite coordinates"
        )
    _check_coordinates(vertices)
    return vertices, indices[_polygon_triangles(vertices, indices, counts)]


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
    _check_words(body, "PLY data")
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
            tok, _, n_tok = _tokens(block, "PLY vertex lines")
            column = _ply_columns(tok, n_tok, props, [next(k for k, p in enumerate(props) if p[0] == a)
                                                      for a in "xyz"])
            vertices = _as_numbers(tok[column], np.float64, "PLY vertex line")
            # Rounded to the declared types, as a binary file of them holds.
            kinds = [next(p[1] for p in props if p[0] == a) for a in "xyz"]
            with np.errstate(all="ignore"):
                for k, kind in enumerate(kinds):
                    if _PLY_DTYPES[kind] != "f8":
                        vertices[:, k] = vertices[:, k].astype(_PLY_DTYPES[kind]).astype(np.float64)
        elif name == "face" and counts is None:
            tok, _, n_tok = _tokens(block, "PLY face lines")
            want = _ply_face_property(props)
            column = _ply_columns(tok, n_tok, props, [want])[:, 0]
            counts = _as_numbers(tok[column], np.int64, "PLY face line")
            if (counts < 0).any():
                raise InputError("a negative vertex count in a PLY face line")
            line_start = np.cumsum(n_tok) - n_tok
            if np.any(column - line_start + 1 + counts > n_tok):
                raise InputError("PLY face line with fewer indices than its count "
                                 "(truncated or corrupt file?)")
            indices = _list_entries(tok, column + 1, counts, "PLY face line")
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
                length = _as_numbers(tok[s + at:s + at + 1], np.int64, "PLY data line")[0]
                if length < 0:
                    raise InputError("a negative list count in a PLY data line")
                at += 1 + int(length)
        if where.get(last, n) >= n:
            raise InputError("PLY data line with fewer values than its properties "
                             "(truncated or corrupt file?)")
        out[row] = [s + where[k] for k in wanted]
    return out


def _parse_off(data: bytes):
    """Vertices and triangulated faces of an OFF of any polygons (one record a line).

    Reads the variants whose vertex lines start with x y z (OFF, COFF,
    NOFF, CNOFF, STOFF...) and ignores the values after them and after a
    face's indices (colours).  Call after :func:`_check_off_header`.
    """
    text = re.sub(rb"#[^\n]*", b"", data.replace(b"\r", b"\n"))
    lines = [line for line in text.split(b"\n") if line and not line.isspace()]
    first = lines[0].split()
    # Prefixes ST, C and N add values after x y z; 4 and n change the
    # dimension, which is not a surface in 3D.
    if b"4" in first[0] or first[0].startswith(b"n"):
        raise InputError(f"unsupported OFF variant '{first[0].decode('ascii', 'replace')}' "
                         "(only 3D OFF is read)")
    if len(first) > 1 and first[1].upper() == b"BINARY":
        raise InputError("binary OFF is not supported")
    rest = lines[1:]
    counts_words = first[1:]
    if len(counts_words) < 2:
        counts_words = rest[0].split() if rest else []
        rest = rest[1:]
    try:
        n_v, n_f = int(counts_words[0]), int(counts_words[1])
    except (IndexError, ValueError) as exc:
        raise InputError("malformed OFF header (expected vertex and face counts)") from exc
    if len(rest) < n_v + n_f:
        raise InputError(
            f"truncated OFF: the header declares {n_v:,} vertices and {n_f:,} faces "
            f"but the file has {len(rest):,} data lines"
        )
    if n_f == 0:
        raise InputError("no faces: the file holds only points")
    _check_words(b"\n".join(rest[:n_v + n_f]), "OFF data")
    vertices = _obj_floats(rest[:n_v], "OFF vertex", 3)
    tok, _, n_tok = _tokens(rest[n_v:n_v + n_f], "OFF face lines")
    line_start = np.cumsum(n_tok) - n_tok
    if np.any(n_tok == 0):
        raise InputError("an empty OFF face line")
    counts = _as_numbers(tok[line_start], np.int64, "OFF face line")
    short = counts < 3
    if short.any():
        raise InputError(
            f"{count_words(int(short.sum()), 'face')} with fewer than 3 vertices "
            "(truncated or corrupt file?)"
        )
    if np.any(1 + counts > n_tok):
        raise InputError("OFF face line with fewer indices than its count "
                         "(truncated or corrupt file?)")
    indices = _list_entries(tok, line_start + 1, counts, "OFF face line")
    return _triangulated(vertices, indices, counts)


def _stl_binary_size_matches(head: bytes, size: int) -> bool:
    if len(head) < 84:
        return False
    (n_tri,) = struct.unpack_from("<I", head, 80)
    return size == 84 + 50 * n_tri


def _check_stl(data: bytes):
    if _stl_binary_size_matches(data, len(data)):
        return
    head = _strip_bom(data).lstrip()[:5].lower()
    if head != b"solid" or b"\x00" in data:
        raise InputError(
            "not an STL file (binary size does not match its triangle count, "
            "and it is not ASCII STL)"
        )


def _parse_stl(data: bytes):
    """Triangle corners of a binary or ASCII STL: (3m, 3) vertices, faces (m, 3)."""
    if _stl_binary_size_matches(data, len(data)):
        (n_tri,) = struct.unpack_from("<I", data, 80)
        records = np.frombuffer(data, dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")],
                                count=n_tri, offset=84)
        vertices = records["v"].reshape(-1, 3).astype(np.float64)
    else:
        text = _strip_bom(data).replace(b"\r", b"\n")
        keywords = len(re.findall(rb"(?mi)^[ \t]*vertex(?=[ \t\n])", text))
        numbers = re.findall(rb"(?mi)^[ \t]*vertex[ \t]+(\S+)[ \t]+(\S+)[ \t]+(\S+)", text)
        if keywords != len(numbers):
            raise InputError("ASCII STL vertex line with fewer than 3 numbers (truncated or corrupt?)")
        flat = [w for triple in numbers for w in triple]
        if any(len(w) > _MAX_WORD for w in flat):
            raise InputError(f"a number of more than {_MAX_WORD} characters in the STL vertex lines")
        if len(numbers) % 3:
            raise InputError("truncated ASCII STL: the vertex count is not a multiple of 3")
        vertices = _as_numbers(np.array(flat, dtype=np.bytes_) if flat else np.zeros(0, "S1"),
                               np.float64, "STL vertex line").reshape(-1, 3)
    if not len(vertices):
        raise InputError("no faces: the file holds no triangles")
    return vertices, np.arange(len(vertices), dtype=np.int64).reshape(-1, 3)


def _glb_json(data: bytes):
    """The JSON chunk of a GLB, decoded and parsed here (never by charset guessing)."""
    if len(data) < 20:
        raise InputError("truncated GLB: no JSON chunk")
    length, kind = struct.unpack_from("<I4s", data, 12)
    if kind != b"JSON" or 20 + length > len(data):
        raise InputError("corrupt GLB: the first chunk is not a complete JSON chunk")
    try:
        return json.loads(data[20:20 + length].decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise InputError(f"cannot parse GLB file: invalid JSON chunk ({_one_line(exc)})") from exc


def _check_gltf(data: bytes, suffix: str):
    if suffix == ".glb":
        if len(data) < 12 or data[:4] != b"glTF":
            raise InputError("not a GLB file (missing 'glTF' magic)")
        (declared,) = struct.unpack_from("<I", data, 8)
        if declared > len(data):
            raise InputError(
                f"truncated GLB: the header declares {declared:,} bytes but the "
                f"file has {len(data):,}"
            )
        gltf = _glb_json(data)
    else:
        try:
            gltf = json.loads(_strip_bom(data).decode("utf-8"))
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            raise InputError(f"not a glTF file (invalid JSON: {_one_line(exc)})") from exc
    if not isinstance(gltf, dict):
        raise InputError("not a glTF file (the JSON is not an object)")
    _check_gltf_numbers(gltf)


def _check_external_files(path, data, suffix):
    """Refuse glTF buffers and images in files that are not regular files.

    trimesh reads every ``uri`` it is given, relative to the model's
    folder (or absolute), to the end: a FIFO would block it and a device
    never end, as for the model itself (see :func:`_read_input`).
    """
    gltf = _glb_json(data) if suffix == ".glb" else json.loads(_strip_bom(data).decode("utf-8"))
    folder = Path(path).parent
    for key in ("buffers", "images"):
        items = gltf.get(key, [])
        if not isinstance(items, list):
            raise InputError(f"corrupt glTF: '{key}' is not a list")
        for item in items:
            uri = item.get("uri") if isinstance(item, dict) else None
            if uri is None:
                continue
            if not isinstance(uri, str):
                raise InputError(f"corrupt glTF: a {key[:-1]} uri is not a string")
            if uri.startswith("data:"):
                continue
            shown = uri if len(uri) <= 60 else uri[:57] + "..."
            try:
                # As trimesh resolves it: no percent-decoding.
                info = os.stat(folder / uri)
            except (OSError, ValueError):
                continue  # missing: trimesh fails (buffer) or goes without (image)
            if not stat.S_ISREG(info.st_mode):
                raise InputError(f"glTF {key[:-1]} '{shown}' is a {_file_kind(info.st_mode)}, "
                                 "not a regular file")
            if info.st_size > MAX_FILE_BYTES:
                raise InputError(f"glTF {key[:-1]} '{shown}' is too large: {info.st_size:,} bytes")


def _check_gltf_numbers(gltf):
    """Refuse accessor bounds beyond :data:`MAX_COORDINATE` before trimesh reads them."""
    accessors = gltf.get("accessors", [])
    if not isinstance(accessors, list):
        raise InputError("corrupt glTF: 'accessors' is not a list")
    for accessor in accessors:
        if not isinstance(accessor, dict):
            raise InputError("corrupt glTF: an accessor is not an object")
        for key in ("min", "max"):
            bound = accessor.get(key, [])
            if not isinstance(bound, list) or not all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) for x in bound):
                raise InputError(f"corrupt glTF: an accessor's '{key}' is not a list of numbers")
            if any(not abs(x) <= MAX_COORDINATE for x in bound):
                raise InputError(
                    f"glTF accessor bounds beyond ±{MAX_COORDINATE:g} (corrupt file?)")


def _trimesh_load(path: Path, suffix: str, data: bytes | None = None):
    """Load through trimesh; any failure becomes an InputError.

    trimesh logs (and may print) its own warnings and tracebacks, e.g. for
    a texture file a model names but lacks; hlle-uv reads no textures
    from its inputs, so its logger and warnings are silenced for the load.
    A GLB is parsed from ``data`` (the bytes already read and checked).
    """
    import io as _io

    fmt = suffix.lstrip(".").upper()
    if data is None:
        _, data = _read_input(path)
    _check_external_files(path, data, suffix)
    # The level, not ``disabled``: trimesh's modules log to child loggers
    # ("trimesh.exchange.gltf"), whose records reach the root's handlers
    # whatever the parent's flag; the level they inherit stops them.
    logger = logging.getLogger("trimesh")
    level = logger.level
    logger.setLevel(logging.CRITICAL + 1)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with np.errstate(all="ignore"):
                import trimesh  # its import logs too

                if data is not None and suffix == ".glb":
                    loaded = trimesh.load(_io.BytesIO(data), file_type="glb", process=False)
                else:
                    loaded = trimesh.load(str(path), file_type=suffix.lstrip("."), process=False)
    except MemoryError as exc:
        raise InputError(f"{fmt} file too large to load") from exc
    except RecursionError as exc:
        raise InputError(f"cannot parse {fmt} file: nested too deeply") from exc
    except Exception as exc:  # noqa: BLE001 -- parsers raise anything
        reason = _clean_message(_one_line(exc))
        if reason == type(exc).__name__:  # a bare assert or an empty message says nothing
            reason = f"corrupt or unsupported data ({reason})"
        raise InputError(f"cannot parse {fmt} file: {reason}") from exc
    finally:
        logger.setLevel(level)
    return loaded


def _trimesh_parts(loaded):
    """Triangle meshes of a trimesh result (scenes flattened with transforms).

    Returns
    -------
    list of trimesh.Trimesh
        Non-empty; trimesh hands back an empty Scene, a PointCloud or a Path
        instead of raising when a file has no faces.
    """
    import trimesh

    if isinstance(loaded, trimesh.Scene):
        parts = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
    elif isinstance(loaded, trimesh.Trimesh):
        parts = [loaded]
    else:
        parts = []
    parts = [p for p in parts if len(p.faces)]
    if not parts:
        points = isinstance(loaded, trimesh.PointCloud) or (
            isinstance(loaded, trimesh.Scene) and len(loaded.geometry)
        )
        if points:
            raise InputError("no faces: the file holds only points or lines")
        raise InputError("no faces: the file holds no triangle geometry")
    return parts


def _concatenate(parts):
    """Stack vertices and faces of several trimesh parts, no merging."""
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    vertices = np.concatenate([np.asarray(p.vertices, np.float64) for p in parts])
    faces = np.concatenate(
        [np.asarray(p.faces, np.int64) + o for p, o in zip(parts, offsets)]
    )
    return vertices, faces


# ------------------------------------------------------------------ loading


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
        it anyway (with the same notes), so the command skips it: a million
        vertices, 0.45 s.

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
        indices; numbers longer than _MAX_WORD characters.
        The message is one line and does not contain the path.
    """
    path, data = _read_input(path)
    suffix = path.suffix.lower()
    repairs = []
    if suffix in (".obj", ".off", ".ply"):
        data = _strip_bom(data)
    if suffix == ".obj":
        vertices, faces = _parse_obj_plain(data) or _parse_obj(data)[:2]
    elif suffix == ".off":
        words = _check_off_header(data)
        try:
            fast = _parse_off_triangles(words)
        except OverflowError:
            fast = None  # an index beyond int64: the general reading words it
        del words
        vertices, faces = fast if fast is not None else _parse_off(data)
    elif suffix == ".ply":
        declared_vertices = _check_ply_header(data)
        vertices, faces = _parse_ply_binary_triangles(data) or _parse_ply(data)
        if len(vertices) != declared_vertices:
            raise InputError(
                f"truncated PLY: the header declares {declared_vertices:,} "
                f"vertices but {len(vertices):,} were read"
            )
    elif suffix == ".stl":
        _check_stl(data)
        vertices, faces = _parse_stl(data)
    else:
        _check_gltf(data, suffix)
        parts = _trimesh_parts(_trimesh_load(path, suffix, data))
        _check_part_indices(parts)
        vertices, faces = _concatenate(parts)
        if len(parts) > 1:
            vertices, faces, welded = _weld_parts(vertices, faces, [len(p.vertices) for p in parts])
            if welded:
                repairs.append(
                    f"welded {count_words(len(parts), 'primitive')} at "
                    f"{count_words(welded, 'shared position')}"
                )
    del data
    if suffix == ".stl" and len(vertices):
        vertices, faces, merged = _merge_stl(vertices, faces)
        if merged:
            repairs.append(
                f"merged {count_words(merged, 'coincident STL vertex', 'coincident STL vertices')}"
            )
    # Imported only now (it brings scipy): the command imports the pipeline
    # on the second core while this thread reads the file.
    from hlle_uv.geometry import checks

    vertices, faces = checks.validate_arrays(vertices, faces)
    _check_coordinates(vertices)
    mesh = Mesh(vertices=vertices, faces=faces, name=path.name, repairs=tuple(repairs))
    return checks.clean(mesh) if clean else mesh


def _check_part_indices(parts):
    """Refuse a glTF primitive whose indices leave its own vertices.

    Checked per primitive: once concatenated, an index past one
    primitive's vertices would silently land in the next one's.
    """
    for part in parts:
        faces, n = np.asarray(part.faces), len(part.vertices)
        out = (faces < 0) | (faces >= n)
        if out.any():
            raise InputError(
                f"{count_words(int(out.any(axis=1).sum()), 'face')} with vertex indices outside "
                f"0..{n - 1} (a glTF primitive has {count_words(n, 'vertex', 'vertices')})"
            )


def _check_coordinates(vertices):
    """Refuse coordinates beyond ±:data:`MAX_COORDINATE` (see there why)."""
    if len(vertices) and np.abs(vertices).max() > MAX_COORDINATE:
        raise InputError(
            f"vertex coordinates beyond ±{MAX_COORDINATE:g} (corrupt file, or rescale the mesh)"
        )


def _merge_stl(vertices, faces):
    """Merge exactly coincident positions (STL has no vertex sharing)."""
    unique, first, inverse = np.unique(
        vertices, axis=0, return_index=True, return_inverse=True
    )
    # Number the merged vertices by first appearance to keep file order.
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return unique[order], rank[inverse.reshape(-1)][faces], len(vertices) - len(unique)


def _weld_parts(vertices, faces, sizes):
    """Merge vertices of different glTF primitives at the same position.

    An exporter that splits one surface into several primitives (one per
    material, or per 65,536 vertices) repeats the vertices along the
    split; without welding the surface falls apart into components.
    Positions are compared after rounding to 1e-9 of the bounding box
    diagonal, so node transforms' rounding does not keep copies apart, but
    to no more than 1e-6 of the median edge: one far-off vertex must not
    widen the step until distinct vertices merge.
    Vertices of one primitive are never merged with each other (an
    exporter's seams inside one primitive are the file's own topology).

    Returns
    -------
    vertices, faces, welded : the merged arrays (first copies kept, file
        order) and the number of positions shared by several primitives.
    """
    part = np.repeat(np.arange(len(sizes)), sizes)
    if len(faces) == 0 or faces.min() < 0 or faces.max() >= len(vertices):
        return vertices, faces, 0  # refused by the checks that follow
    if not np.isfinite(vertices).all():
        return vertices, faces, 0  # refused by the checks that follow
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    with np.errstate(all="ignore"):
        edges = np.linalg.norm(vertices[faces] - vertices[np.roll(faces, 1, axis=1)], axis=2)
        step = min(1e-9 * float(np.linalg.norm(high - low)), 1e-6 * float(np.median(edges)))
        key = np.round((vertices - low) / step) if np.isfinite(step) and step > 0 else vertices
    if not np.isfinite(key).all():
        key = vertices  # no usable step (every edge zero): exact positions only
    _, group = np.unique(key, axis=0, return_inverse=True)
    group = group.reshape(-1)
    # Sorted by group, then primitive, then index: each (group, primitive)
    # is a run of copies.  A group is welded where it has several runs.
    order = np.lexsort((part, group))
    g, pt = group[order], part[order]
    first_of_group = np.r_[True, g[1:] != g[:-1]]
    new_run = np.r_[True, (g[1:] != g[:-1]) | (pt[1:] != pt[:-1])]
    shared = np.bincount(g[new_run], minlength=group.max() + 1) > 1
    if not shared.any():
        return vertices, faces, 0
    # The k-th copy in a later primitive's run becomes the k-th copy of the
    # group's first run (its last, where that run is shorter), so copies
    # within one primitive stay as many as they were.
    position = np.arange(len(g))
    run_start = np.maximum.accumulate(np.where(new_run, position, 0))
    group_start = np.maximum.accumulate(np.where(first_of_group, position, 0))
    run_length = np.diff(np.r_[np.flatnonzero(new_run), len(g)])
    first_run = (np.cumsum(new_run) - 1)[group_start]
    pick = group_start + np.minimum(position - run_start, run_length[first_run] - 1)
    weld = shared[g]
    target = np.arange(len(vertices))
    target[order[weld]] = order[pick[weld]]
    keep = target == np.arange(len(vertices))
    renumber = np.cumsum(keep) - 1
    new_faces = renumber[target[faces]]
    return vertices[keep], new_faces, int(shared.sum())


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
        As :func:`load_mesh`, or when the file has no texture coordinates.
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

    path, data = _read_input(path)
    suffix = path.suffix.lower()
    image = None
    if suffix == ".obj":
        vertices, faces, corner_uv = _parse_obj(data, want_uv=True)
        if texture:
            image = _obj_texture(path, data)
    elif suffix in (".glb", ".gltf"):
        _check_gltf(data, suffix)
        try:
            vertices, faces, corner_uv, image = _read_gltf(path, data, suffix, texture)
        except _NotRead:
            vertices, faces, corner_uv = _trimesh_uv_mesh(path, suffix)
    else:
        raise InputError(
            f"no texture coordinates: {suffix} files carry none hlle-uv reads "
            "(use .obj or .glb)"
        )
    vertices, faces = checks.validate_arrays(vertices, faces)
    if not np.all(np.isfinite(corner_uv)):
        raise InputError("NaN or infinite texture coordinates")
    return UVMesh(vertices, faces, corner_uv, image)


def _trimesh_uv_mesh(path, suffix):
    """Vertices, faces and per-corner UVs of a glTF through trimesh (what
    :func:`_read_gltf` leaves to it: compressed or sparse data, extensions)."""
    from hlle_uv.geometry import checks

    parts = _trimesh_parts(_trimesh_load(path, suffix))
    uvs = [getattr(p.visual, "uv", None) for p in parts]
    if any(uv is None or len(uv) != len(p.vertices) for uv, p in zip(uvs, parts)):
        raise InputError("no texture coordinates (TEXCOORD_0) in the file")
    vertices, faces = _concatenate(parts)
    vertices, faces = checks.validate_arrays(vertices, faces)
    # trimesh already flips glTF's v to the OBJ convention on load.
    uv = np.concatenate([np.asarray(u, np.float64)[:, :2] for u in uvs])
    return vertices, faces, uv[faces]


def _obj_texture(path, data):
    """The first ``map_Kd`` image of an OBJ's first material library, or None."""
    from hlle_uv.formats.texture import texture_from_bytes

    found = re.search(rb"(?m)^[ \t]*mtllib[ \t]+([^\r\n#]+?)[ \t]*$", data)
    if found is None:
        return None
    try:
        mtl = _read_side_file(path.parent / found.group(1).decode("utf-8"), "MTL file")
        image = re.search(rb"(?m)^[ \t]*map_Kd[ \t]+(?:-\S+[ \t]+\S+[ \t]+)*([^\r\n#]+?)[ \t]*$", mtl)
        if image is None:
            return None
        return texture_from_bytes(_read_side_file(path.parent / image.group(1).decode("utf-8"),
                                                  "OBJ's texture image"))
    except (OSError, UnicodeDecodeError, InputError):
        return None


# ------------------------------------------------------------------ glTF


class _NotRead(Exception):
    """A glTF feature :func:`_read_gltf` leaves to trimesh."""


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
            raise InputError(f"not a glTF file (invalid JSON: {_one_line(exc)})") from exc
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
                raise InputError(f"corrupt GLB: invalid JSON chunk ({_one_line(exc)})") from exc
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
            raise _NotRead
        return base64.b64decode(body)
    return _read_side_file(path.parent / unquote(uri), f"glTF resource '{uri}'")


def _read_side_file(path, what):
    """Bytes of a file a model refers to (a glTF buffer, an MTL, an image):
    a regular file of bounded size, as the model itself."""
    from hlle_uv.app.files import read_input_file

    return read_input_file(path, what, max_bytes=MAX_FILE_BYTES)


def _read_gltf(path, data, suffix, want_texture):
    """Vertices, faces, per-corner UVs and base-colour texture of a glTF.

    Node transforms are composed and applied in float64.  Triangle
    primitives of every mesh node of the default scene are concatenated in
    scene order; a primitive without TEXCOORD_0 is an error.

    Raises
    ------
    _NotRead
        Compressed, sparse or otherwise unusual data, for trimesh.
    """
    doc, binary = _gltf_document(path, data, suffix)
    if doc.get("extensionsRequired"):
        raise _NotRead
    buffers = {}

    def buffer(index):
        if index not in buffers:
            spec = doc["buffers"][index]
            if "uri" in spec:
                buffers[index] = _uri_bytes(path, spec["uri"])
            elif binary is not None and index == 0:
                buffers[index] = binary
            else:
                raise InputError("corrupt GLB: a buffer has no data")
        return buffers[index]

    def view_bytes(index):
        view = doc["bufferViews"][index]
        start = int(view.get("byteOffset", 0))
        raw = buffer(view["buffer"])[start:start + int(view["byteLength"])]
        if len(raw) != int(view["byteLength"]):
            raise InputError("corrupt glTF: a buffer view runs past its buffer")
        return raw, view.get("byteStride")

    def accessor(index):
        acc = doc["accessors"][index]
        if "sparse" in acc or "bufferView" not in acc:
            raise _NotRead
        dtype, divisor = _GLTF_COMPONENTS[acc["componentType"]]
        width = _GLTF_WIDTH[acc["type"]]
        count = int(acc["count"])
        raw, stride = view_bytes(acc["bufferView"])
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

    try:
        scenes = doc.get("scenes") or []
        nodes = doc.get("nodes") or []
        if scenes:
            roots = scenes[int(doc.get("scene", 0))].get("nodes", [])
        else:
            children = {c for n in nodes for c in n.get("children", [])}
            roots = [k for k in range(len(nodes)) if k not in children]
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
                    if prim.get("mode", 4) != 4 or prim.get("extensions"):
                        raise _NotRead
                    attributes = prim["attributes"]
                    if "TEXCOORD_0" not in attributes:
                        raise InputError("no texture coordinates (TEXCOORD_0) in the file")
                    points = accessor(attributes["POSITION"])
                    uv = accessor(attributes["TEXCOORD_0"])[:, :2].astype(np.float64)
                    if "indices" in prim:
                        faces = accessor(prim["indices"]).astype(np.int64).reshape(-1, 3)
                    else:
                        faces = np.arange(len(points) - len(points) % 3).reshape(-1, 3)
                    if len(uv) != len(points) or (len(faces) and faces.max() >= len(points)):
                        raise InputError("corrupt glTF: attribute counts or indices disagree")
                    parts.append((_transformed(points, world), faces, uv))
                    materials.append(prim.get("material"))
            for child in reversed(node.get("children", [])):
                stack.append((int(child), world))
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise InputError(f"corrupt glTF: {type(exc).__name__} {_one_line(exc)}") from exc
    if not parts:
        raise InputError("no faces: the file holds no triangle geometry")
    offsets = np.cumsum([0] + [len(p[0]) for p in parts[:-1]])
    vertices = np.concatenate([p[0] for p in parts])
    faces = np.concatenate([p[1] + o for p, o in zip(parts, offsets)])
    uv = np.concatenate([p[2] for p in parts])
    # glTF's v points down; 1 - v in float64 is what the writer inverts.
    uv[:, 1] = 1.0 - uv[:, 1]
    image = _gltf_texture(doc, materials, view_bytes, path) if want_texture else None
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


def _transformed(points, matrix):
    """``points`` (float64) under a 4×4 affine ``matrix``.

    A pure translation is one float64 addition per coordinate, the sum
    :func:`store_output` predicts, so a GLB of ours reads back bit for bit
    as the run measured it.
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
    except (KeyError, IndexError, TypeError, InputError, _NotRead):
        return None
    return None


# ------------------------------------------------------------------ writing


@dataclass(frozen=True)
class StoredOutput:
    """The numbers an output file holds, and what reading it back gives.

    Made by :func:`store_output`; :func:`write_stored` writes exactly these
    numbers, and :func:`load_uv_mesh` of the file gives back ``vertices``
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
    texcoords = np.empty_like(uv)
    texcoords[:, 0] = uv[:, 0].astype(np.float32)
    # glTF puts the texture origin top-left: v points down.  1 - v in
    # float64, rounded once to float32; the reader's 1 - v undoes it.
    texcoords[:, 1] = (1.0 - uv[:, 1]).astype(np.float32)
    back = texcoords.copy()
    back[:, 1] = 1.0 - texcoords[:, 1]
    return StoredOutput(suffix, _transformed(offsets, _translation(origin)), back, origin,
                        offsets, texcoords)


def _translation(origin):
    matrix = np.eye(4)
    matrix[:3, 3] = origin
    return matrix


def _normals(offsets, faces):
    """Area-weighted unit vertex normals; (0, 0, 1) where a vertex's faces
    have no area or cancel (every vector is a unit vector, as glTF requires)."""
    from hlle_uv.geometry import topology

    return topology.vertex_normals(offsets, faces)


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
    views, starts, offset = [], [], 0
    targets = [34963, 34962, 34962, 34962, None]  # ELEMENT_ARRAY_BUFFER, ARRAY_BUFFER
    for size, target in zip(sizes, targets):
        view = {"buffer": 0, "byteOffset": offset, "byteLength": size}
        if target is not None:
            view["target"] = target
        views.append(view)
        starts.append(offset)
        offset += size + (-size) % 4
    binary_length = offset

    node = {"mesh": 0}
    if stored.origin.any():
        # float64 in the JSON (repr is exact), the offsets float32.
        node["translation"] = [float(x) for x in stored.origin]
    gltf = {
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
        "images": [{"bufferView": 4, "mimeType": texture.mime}],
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
