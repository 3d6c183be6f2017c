"""STL, ASCII and binary.

STL stores every triangle separately: its coincident corners are merged
(:func:`merge_coincident`), the only way it has to share vertices.
"""

from __future__ import annotations

import re
import struct

import numpy as np

from hlle_uv.errors import InputError, count_words
from hlle_uv.formats.reading import MAX_WORD, as_numbers, stl_binary_size_matches, strip_bom


def _check_stl(data: bytes):
    if stl_binary_size_matches(data, len(data)):
        return
    head = strip_bom(data).lstrip()[:5].lower()
    if head != b"solid" or b"\x00" in data:
        raise InputError(
            "not an STL file (binary size does not match its triangle count, "
            "and it is not ASCII STL)"
        )


def _parse_stl(data: bytes):
    """Triangle corners of a binary or ASCII STL: (3m, 3) vertices, faces (m, 3)."""
    if stl_binary_size_matches(data, len(data)):
        (n_tri,) = struct.unpack_from("<I", data, 80)
        records = np.frombuffer(data, dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")],
                                count=n_tri, offset=84)
        vertices = records["v"].reshape(-1, 3).astype(np.float64)
    else:
        text = strip_bom(data).replace(b"\r", b"\n")
        keywords = len(re.findall(rb"(?mi)^[ \t]*vertex(?=[ \t\n])", text))
        numbers = re.findall(rb"(?mi)^[ \t]*vertex[ \t]+(\S+)[ \t]+(\S+)[ \t]+(\S+)", text)
        if keywords != len(numbers):
            raise InputError("ASCII STL vertex line with fewer than 3 numbers (truncated or corrupt?)")
        flat = [w for triple in numbers for w in triple]
        if any(len(w) > MAX_WORD for w in flat):
            raise InputError(f"a number of more than {MAX_WORD} characters in the STL vertex lines")
        if len(numbers) % 3:
            raise InputError("truncated ASCII STL: the vertex count is not a multiple of 3")
        vertices = as_numbers(np.array(flat, dtype=np.bytes_) if flat else np.zeros(0, "S1"),
                              np.float64, "STL vertex line").reshape(-1, 3)
    if not len(vertices):
        raise InputError("no faces: the file holds no triangles")
    return vertices, np.arange(len(vertices), dtype=np.int64).reshape(-1, 3)


def load_stl(path, data):
    """Triangle corners of an STL file's bytes, each triangle on its own three vertices.

    The loader :func:`hlle_uv.formats.load_mesh` calls for ``.stl``; it
    merges the corners by :func:`merge_coincident` once the bytes are freed.

    Parameters
    ----------
    path : Path
        Unused.
    data : bytes
        The file, as :func:`~hlle_uv.formats.reading.read_input` read it.

    Returns
    -------
    vertices : (3m, 3) float64
    faces : (m, 3) int64
    repairs : list of str
        Empty.
    """
    _check_stl(data)
    vertices, faces = _parse_stl(data)
    return vertices, faces, []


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


def merge_coincident(vertices, faces):
    """The vertices of an STL shared where they coincide, and the note saying so.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64

    Returns
    -------
    vertices : (k, 3) float64
        First copies, in file order.
    faces : (m, 3) int64
    repairs : list of str
        What was merged, if anything.
    """
    repairs = []
    if len(vertices):
        vertices, faces, merged = _merge_stl(vertices, faces)
        if merged:
            repairs.append(
                f"merged {count_words(merged, 'coincident STL vertex', 'coincident STL vertices')}"
            )
    return vertices, faces, repairs
