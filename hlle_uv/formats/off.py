"""OFF (Object File Format): polygons of mixed sizes, and its 3D variants.

Parsed here rather than by trimesh, so that a corrupt file is refused in
our words; the header's counts are checked against the file before any
array is sized by them.
"""

from __future__ import annotations

import re

import numpy as np

from hlle_uv.errors import InputError, count_words
from hlle_uv.formats.polygons import triangulated
from hlle_uv.formats.reading import (
    as_numbers,
    check_words,
    leading_floats,
    list_entries,
    strip_bom,
    tokens,
)


def _check_off_header(data: bytes):
    """Check an OFF file's header and size; returns its words (comments removed)."""
    if b"\x00" in data:
        raise InputError("binary data where an OFF text file was expected")
    text = re.sub(rb"#[^\n]*", b"", data)
    check_words(text, "OFF data")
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
    check_words(b"\n".join(rest[:n_v + n_f]), "OFF data")
    vertices = leading_floats(rest[:n_v], "OFF vertex", 3)
    tok, _, n_tok = tokens(rest[n_v:n_v + n_f], "OFF face lines")
    line_start = np.cumsum(n_tok) - n_tok
    if np.any(n_tok == 0):
        raise InputError("an empty OFF face line")
    counts = as_numbers(tok[line_start], np.int64, "OFF face line")
    short = counts < 3
    if short.any():
        raise InputError(
            f"{count_words(int(short.sum()), 'face')} with fewer than 3 vertices "
            "(truncated or corrupt file?)"
        )
    if np.any(1 + counts > n_tok):
        raise InputError("OFF face line with fewer indices than its count "
                         "(truncated or corrupt file?)")
    indices = list_entries(tok, line_start + 1, counts, "OFF face line")
    return triangulated(vertices, indices, counts)


def load_off(path, data):
    """Vertices and triangulated faces of an OFF file's bytes.

    The loader :func:`hlle_uv.formats.load_mesh` calls for ``.off``:
    numpy's reading of a plain all-triangle file, else :func:`_parse_off`.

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
    words = _check_off_header(data)
    try:
        fast = _parse_off_triangles(words)
    except OverflowError:
        fast = None  # an index beyond int64: the general reading words it
    del words
    vertices, faces = fast if fast is not None else _parse_off(data)
    return vertices, faces, []
