"""The bytes of an input mesh file, and the words and numbers in them.

Before any format is parsed, :func:`read_input` refuses what is not a
regular file, a file larger than :data:`MAX_FILE_BYTES`, and a file whose
first bytes are not of its format.  The text readers ignore a UTF-8
byte-order mark and refuse words longer than :data:`MAX_WORD`, so that no
array is sized by a corrupt file; coordinates beyond
:data:`MAX_COORDINATE` are refused.

Every failure is an :class:`~hlle_uv.errors.InputError` with a one-line
message; messages about an input file do not name it (the CLI prefixes
``PATH: ``).
"""

from __future__ import annotations

import os
import re
import stat
import struct
from pathlib import Path

import numpy as np

from hlle_uv import _native as native
from hlle_uv.app.files import MAX_INPUT_BYTES
from hlle_uv.errors import InputError, count_words

_native_io = native.load("io")

#: Suffixes :func:`hlle_uv.formats.load_mesh` accepts (and
#: :func:`read_input` reads).
MESH_SUFFIXES = (".obj", ".ply", ".off", ".stl", ".glb", ".gltf")


def one_line(exc: BaseException, limit: int = 160) -> str:
    """First line of an exception message, shortened, never empty."""
    text = str(exc).strip().splitlines()
    text = text[0] if text else type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def clean_message(text: str) -> str:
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
MAX_WORD = 400

#: Coordinates beyond this are refused: squared distances and cross
#: products of coordinates up to 1e150 stay below 1e301, inside float64's
#: range (1.8e308), so no later arithmetic overflows to inf.
MAX_COORDINATE = 1e150

_BOM = b"\xef\xbb\xbf"

longest_word = native.declare(_native_io, "longest_word", native.INT, native.BYTES, native.INT)


def strip_bom(data: bytes) -> bytes:
    """``data`` without a leading UTF-8 byte-order mark (editors add one)."""
    return data[3:] if data.startswith(_BOM) else data


def check_words(data: bytes, what: str, limit: int = MAX_WORD) -> int:
    """Refuse a word longer than ``limit`` characters in ``data``; the longest one's length."""
    longest = longest_word(np.frombuffer(data, dtype=np.uint8), len(data)) if data else 0
    if longest > limit:
        raise InputError(
            f"a word of more than {limit} characters in the {what} (corrupt file?)"
        )
    return longest


def file_kind(mode: int) -> str:
    """What a file of ``st_mode`` ``mode`` that is not a regular file is, for a message."""
    for test, name in ((stat.S_ISDIR, "directory"), (stat.S_ISFIFO, "named pipe (FIFO)"),
                       (stat.S_ISCHR, "character device"),
                       (stat.S_ISBLK, "block device"), (stat.S_ISSOCK, "socket")):
        if test(mode):
            return name
    return "special file"


def stl_binary_size_matches(head: bytes, size: int) -> bool:
    """Whether a file of ``size`` bytes starting with ``head`` is a binary STL:
    its size is that of the triangle count it declares."""
    if len(head) < 84:
        return False
    (n_tri,) = struct.unpack_from("<I", head, 80)
    return size == 84 + 50 * n_tri


def _sniff(head: bytes, suffix: str, size: int):
    """Refuse a file whose first bytes are not of its format, before reading it all."""
    text = strip_bom(head)
    if suffix in (".obj", ".off") and b"\x00" in text:
        raise InputError(f"binary data where an {suffix[1:].upper()} text file was expected")
    if suffix == ".ply" and not text.startswith(b"ply") and not text.isspace():
        raise InputError("not a PLY file (missing 'ply' magic)")
    if (suffix == ".stl" and not stl_binary_size_matches(head, size)
            and text.lstrip()[:5].lower() != b"solid" and not text.isspace()):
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


def read_input(path) -> tuple[Path, bytes]:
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
        raise InputError(f"cannot read file: {exc.strerror or one_line(exc)}") from exc
    if stat.S_ISDIR(info.st_mode):
        raise InputError("is a directory, not a mesh file")
    if suffix not in MESH_SUFFIXES:
        shown = suffix or "(none)"
        raise InputError(
            f"unknown mesh format '{shown}' (expected {', '.join(MESH_SUFFIXES)})"
        )
    if not stat.S_ISREG(info.st_mode):
        raise InputError(f"is a {file_kind(info.st_mode)}, not a regular file")
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except OSError as exc:
        raise InputError(f"cannot read file: {exc.strerror or one_line(exc)}") from exc
    with open(fd, "rb", buffering=0) as stream:
        try:
            info = os.fstat(fd)
            if not stat.S_ISREG(info.st_mode):
                raise InputError(f"is a {file_kind(info.st_mode)}, not a regular file")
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
            raise InputError(f"cannot read file: {exc.strerror or one_line(exc)}") from exc
    # isspace() stops at the first other byte, strip() would copy the file;
    # both know the same six whitespace bytes.
    if not data or data.isspace() or strip_bom(data).isspace():
        raise InputError("empty file")
    return path, data


# ------------------------------------------------------- words and numbers


def tokens(bodies: list[bytes], what: str = "file", limit: int = MAX_WORD):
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
    longest = check_words(joined, what, limit)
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


def list_entries(tok, first, counts, what):
    """The integers of ragged lists in a flat token array: list ``k`` is
    ``counts[k]`` tokens from ``first[k]`` on (a face's indices after its count)."""
    total = int(counts.sum())
    flat = np.repeat(first, counts) + (
        np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts))
    return as_numbers(tok[flat], np.int64, what)


def as_numbers(tok, dtype, what):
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


def leading_floats(bodies, what, need):
    """First ``need`` numbers of each line, as (len(bodies), need) float64."""
    tok, _, counts = tokens(bodies, what + " lines")
    short = counts < need
    if short.any():
        raise InputError(
            f"{count_words(int(short.sum()), what + ' line')} with fewer than {need} "
            "numbers (truncated or corrupt file?)"
        )
    starts = np.cumsum(counts) - counts
    return as_numbers(tok[starts[:, None] + np.arange(need)], np.float64, what + " line")


def check_coordinates(vertices):
    """Refuse coordinates beyond ±:data:`MAX_COORDINATE` (see there why)."""
    if len(vertices) and np.abs(vertices).max() > MAX_COORDINATE:
        raise InputError(
            f"vertex coordinates beyond ±{MAX_COORDINATE:g} (corrupt file, or rescale the mesh)"
        )


def read_side_file(path, what):
    """Bytes of a file a model refers to (a glTF buffer, an MTL, an image):
    a regular file of bounded size, as the model itself."""
    from hlle_uv.app.files import read_input_file

    return read_input_file(path, what, max_bytes=MAX_FILE_BYTES)
