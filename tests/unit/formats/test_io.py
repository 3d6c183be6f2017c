"""Mesh loading, textured writing and UV reading (hlle_uv.formats)."""

from __future__ import annotations

import json
import os
import re
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, shared_mesh_files

import hlle_uv.formats as hio
from hlle_uv.errors import InputError, UsageError
from hlle_uv.formats import atomic
from hlle_uv.formats import obj as hobj
from hlle_uv.formats import off as hoff
from hlle_uv.formats import output as hout
from hlle_uv.formats import ply as hply
from hlle_uv.formats.texture import Texture, checker_texture

VALIDATOR_SCRIPT = REPO / ".ci" / "validate_gltf.mjs"
VALIDATOR_PACKAGE = REPO / ".ci" / "node" / "node_modules" / "gltf-validator"


def grid(n=5):
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    vertices = np.column_stack([x.ravel(), y.ravel(), 0.25 * np.sin(3 * x.ravel())])
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
    a = (j * n + i).ravel()
    faces = np.concatenate(
        [np.column_stack([a, a + 1, a + n + 1]), np.column_stack([a, a + n + 1, a + n])]
    )
    return vertices, faces


def grid_uv(vertices):
    rng = np.random.default_rng(3)
    return np.clip(vertices[:, :2] * 0.9 + 0.05 + rng.normal(0, 0.01, (len(vertices), 2)), 0, 1)


def write_obj(path, vertices, faces, *, header=""):
    lines = [header] if header else []
    lines += [f"v {x!r} {y!r} {z!r}" for x, y, z in vertices.tolist()]
    lines += ["f " + " ".join(str(i + 1) for i in f) for f in faces.tolist()]
    path.write_text("\n".join(lines) + "\n")
    return path


def ply_ascii(vertices, faces, *, n_vertices=None, n_faces=None):
    head = (
        "ply\nformat ascii 1.0\n"
        f"element vertex {len(vertices) if n_vertices is None else n_vertices}\n"
        "property float x\nproperty float y\nproperty float z\n"
        f"element face {len(faces) if n_faces is None else n_faces}\n"
        "property list uchar int vertex_indices\nend_header\n"
    )
    body = "".join(f"{x} {y} {z}\n" for x, y, z in vertices.tolist())
    body += "".join(f"{len(f)} " + " ".join(map(str, f)) + "\n" for f in faces.tolist())
    return (head + body).encode()


def one_line_error(path, pattern, loader=hio.load_mesh):
    with pytest.raises(InputError, match=pattern) as info:
        loader(path)
    message = str(info.value)
    assert message and "\n" not in message
    assert str(path) not in message and Path(path).name not in message
    return info.value


# ------------------------------------------------------------------ loading


def test_obj_keeps_vertex_order_and_reports_unreferenced(tmp_path):
    v, f = grid()
    # Put an unreferenced vertex in the middle of the file.
    vertices = np.concatenate([v[:7], [[9.0, 9.0, 9.0]], v[7:]])
    faces = np.where(f >= 7, f + 1, f)
    mesh = hio.load_mesh(write_obj(tmp_path / "m.obj", vertices, faces))
    np.testing.assert_array_equal(mesh.vertices, v)
    np.testing.assert_array_equal(mesh.faces, f)
    assert mesh.repairs == ("removed 1 unreferenced vertex",)
    assert mesh.name == "m.obj"
    assert mesh.vertices.dtype == np.float64 and mesh.faces.dtype == np.int64


def test_obj_polygons_relative_indices_and_extras(tmp_path):
    text = (
        "# comment\nmtllib nothing.mtl\no thing\n"
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0 1.0 0.5 0.5\n"
        "vn 0 0 1\nvt 0 0\nusemtl a\n"
        "f 1//1 2//1 3//1 4//1\n"
        "v 2 0 0\nusemtl b\nf -4 -1 -3\n"
        "l 1 2\n"
    )
    path = tmp_path / "p.obj"
    path.write_text(text)
    mesh = hio.load_mesh(path)
    assert mesh.n_vertices == 5
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3], [1, 4, 2]])


def test_obj_with_vt_is_not_split_at_seams(tmp_path):
    path = tmp_path / "seam.obj"
    path.write_text(
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt 0.5 0.5\n"
        "f 1/1 2/2 3/3\nf 1/5 3/3 4/4\n"
    )
    mesh = hio.load_mesh(path)
    assert mesh.n_vertices == 4
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3]])


def test_ply_and_off(tmp_path):
    v, f = grid()
    (tmp_path / "m.ply").write_bytes(ply_ascii(v, f))
    off = f"OFF\n# c\n{len(v)} {len(f)} 0\n"
    off += "".join(f"{x} {y} {z}\n" for x, y, z in v.tolist())
    off += "".join("3 " + " ".join(map(str, t)) + "\n" for t in f.tolist())
    (tmp_path / "m.off").write_text(off)
    for name in ("m.ply", "m.off"):
        mesh = hio.load_mesh(tmp_path / name)
        np.testing.assert_allclose(mesh.vertices, v, atol=1e-6)
        np.testing.assert_array_equal(mesh.faces, f)
        assert mesh.repairs == ()


def test_plain_obj_fast_path_matches_the_general_parser():
    v, f = grid()
    text = "# a comment\n" + "".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in v.tolist())
    text += "".join("f " + " ".join(str(i + 1) for i in t) + "\n" for t in f.tolist())
    fast = hobj._parse_obj_plain(text.encode())
    general = hobj.parse_obj(text.encode())
    np.testing.assert_array_equal(fast[0], general[0])
    np.testing.assert_array_equal(fast[1], general[1])
    # Anything beyond plain v / f lines goes to the general parser.
    for other in (text.replace("f 1 ", "f -25 "), "o sheet\n" + text, text.replace("\nf ", "\nf 1/1 ", 1),
                  text + "v 0 0 0\n", text.replace("f 1 2", "f 1 99")):
        assert hobj._parse_obj_plain(other.encode()) is None


# Plain-looking OBJ text the byte-level reading must treat exactly like
# bytes.split() + float() / int(): odd spellings, odd whitespace and word
# structures that only look like v / f lines.
PLAIN_OBJ_VARIANTS = [
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3",  # no final newline
    b"\n\n  v\t0 0 0\r\nv 1\x0b0 0\r\nv 0 1\x0c0\r\n\tf 1 2 3\r\n\n",
    b"v +1 -0 .5\nv 5. 1e-3 1E+2\nv -.25e1 1e400 1e-400\nf 1 2 3\nf +3 2 01\n",
    b"v 0 0 0 v 1 0 0\nv 0 1 0 f 1 2 3\n",  # words in fours across lines
    b"v 1_0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    b"v nan 0 0\nv inf 0 -Infinity\nv 0 1 0\nf 1 2 3\n",
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1_0 2 3\n",
    b"v 0 0\nv 1 0 0 0\nv 0 1 0\nf 1 2 3\n",  # misaligned, right word count
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\nf 1 2 3 1\n",
    b"v1 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    b"v 0 0 0v\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    b"vf 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3.0\n",
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3e0\n",
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999\n",
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -3\n",
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n",
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nv 0 0 1\n",
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\n",
    b"f 1 2 3\n",
    b"v 1.2.3 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    b"v 1-2 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    b"v - 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    b"v e 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    b"v 0 0 0 # inline\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    b"# head\n  # indented\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n#",
    b"o sheet\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\x1c\n",
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\x00\n",
    b" \n\t",
    b"# exporter \xc3\xa9\nv 0 0 0\nv 1 0\n  # between two numbers\n0\nv 0 1 0\nf 1 2 3\n",
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\n\t # vertex count 3\nf 1 2 3\n# end",
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\r\n\r# not at a line start\nf 1 2 3\n",
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\n\x0b# not at a line start\nf 1 2 3\n",
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3#\n",
    b"v\n# c\n0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
]


def _plain_by_words(data):
    """The reference reading of :func:`hobj._parse_obj_plain`, word by word."""
    if b"/" in data or b"\\" in data:
        return None
    return hobj._parse_obj_plain_words(re.sub(rb"(?m)^[ \t]*#[^\n]*", b"", data))


def _same_result(a, b):
    if a is None or b is None:
        return a is None and b is None
    return all(x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
               for x, y in zip(a, b))


@pytest.mark.parametrize("data", PLAIN_OBJ_VARIANTS)
def test_plain_obj_bytes_match_the_word_reading(data):
    assert _same_result(hobj._parse_obj_plain(data), _plain_by_words(data))


def test_plain_obj_mutations_match_the_word_reading():
    """Random edits of a plain file: same arrays (bit for bit) or both None."""
    rng = np.random.default_rng(7)
    v, f = grid(4)
    base = "".join(f"v {x!r} {y:.4g} {z!r}\n" for x, y, z in (v - 0.5).tolist())
    base += "".join("f " + " ".join(str(i + 1) for i in t) + "\n" for t in f.tolist())
    base = base.encode()
    pieces = [b" ", b"\t", b"\n", b"\r\n", b"v", b"f", b"0", b"1", b"-", b"+", b".", b"e",
              b"E", b"_", b"nan", b"inf", b"#", b"\x0b", b"99999999999999999999", b"16",
              b"1.5", b"x", b"v 1 2 3\n", b"f 1 2 3\n", b"f 1 2\n", b"1e400"]
    accepted = 0
    for _ in range(1500):
        data = bytearray(base)
        for _ in range(rng.integers(1, 4)):
            i = int(rng.integers(len(data) + 1))
            if rng.random() < 0.5:
                data[i:i] = pieces[rng.integers(len(pieces))]
            else:
                data[i:i + int(rng.integers(1, 4))] = b""
        data = bytes(data)
        fast = hobj._parse_obj_plain(data)
        assert _same_result(fast, _plain_by_words(data)), data
        accepted += fast is not None
    assert accepted > 100


@pytest.mark.parametrize("fmt", ["%.9g", "%.17g", "%.6f", "%e", "%.3e", "%+.8f", "%.15g", "%.16g",
                                 "%g", "%.25f", "%.0f", "%.40g"])
def test_plain_obj_scan_reads_numbers_as_float_does(fmt):
    """The compiled scan reads every spelling of these formats to float()'s double."""
    rng = np.random.default_rng(len(fmt))
    for exponent in (-320, -40, -23, -5, 0, 5, 22, 30, 300):
        v = rng.normal(size=(40, 3)) * 10.0 ** exponent
        v[0] = [0.0, -0.0, 5e-324]
        lines = [b"v " + b" ".join((fmt % x).encode() for x in row) for row in v]
        lines += [b"f 1 2 3", b"f 40 +39 038"]
        data = b"\n".join(lines)
        vertices, faces, status = hobj._scan_obj_plain(np.frombuffer(data, dtype=np.uint8))
        assert status == hobj._SCAN_READ
        words = data.split()
        expected = np.array([float(w) for i, w in enumerate(words[:160]) if i % 4]).reshape(-1, 3)
        assert vertices.tobytes() == expected.tobytes()
        assert faces.tolist() == [[0, 1, 2], [39, 38, 37]]


def test_plain_obj_scan_leaves_to_the_word_reading_only_what_it_cannot_read():
    scan = lambda data: hobj._scan_obj_plain(np.frombuffer(data, dtype=np.uint8))[2]
    head = b"v 0 0 0\nv 1 0 0\nv 0 1 0\n"
    assert scan(head + b"f 1 2 3\n") == hobj._SCAN_READ
    # An exporter's comment lines, as the common file has them.
    assert scan(b"# made by a scanner\n" + head + b"  # faces\nf 1 2 3\n#") == hobj._SCAN_READ
    for unsure in (b"f 1 2 3.0", b"f 1 2 1e0", b"f 1 2 99999999999999999999", b"v nan 0 0\nf 1 2 3",
                   b"v 1_0 0 0\nf 1 2 3", b"v 1e 0 0\nf 1 2 3", b"v -- 0 0\nf 1 2 3"):
        assert scan(head + unsure) == hobj._SCAN_UNSURE, unsure
    for other in (b"f 1 2 4", b"f 0 1 2", b"f -1 -2 -3", b"vt 0 0\nf 1 2 3", b"f 1 2 3\nv 0 0 1",
                  b"f 1 2 3 \x1c", b"f 1 2 3 \xc3\xa9", b"f 1 2", b"o x\nf 1 2 3",
                  b"f 1 2 3 # inline"):
        assert scan(head + other) == hobj._SCAN_NOT_PLAIN, other


def test_off_fast_path_matches_trimesh(tmp_path, monkeypatch):
    """Plain triangle OFF is read by numpy; anything else still goes to trimesh."""
    v, f = grid()
    body = "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in v.tolist())
    tris = "".join("3 " + " ".join(map(str, t)) + "\n" for t in f.tolist())
    (tmp_path / "t.off").write_text(f"OFF\n{len(v)} {len(f)} 0\n" + body + tris)
    fast = hio.load_mesh(tmp_path / "t.off")
    with monkeypatch.context() as patch:
        patch.setattr(hoff, "_parse_off_triangles", lambda words: None)
        slow = hio.load_mesh(tmp_path / "t.off")
    np.testing.assert_array_equal(fast.vertices, slow.vertices)
    np.testing.assert_array_equal(fast.faces, slow.faces)
    # A quad (and with it the whole file) goes to the polygon reader, which
    # splits it.  Cell 0's two triangles are f[0] and f[16] (grid(5)).
    rest = [t for k, t in enumerate(f.tolist()) if k not in (0, 16)]
    quads = "4 0 1 6 5\n" + "".join("3 " + " ".join(map(str, t)) + "\n" for t in rest)
    (tmp_path / "q.off").write_text(f"OFF\n{len(v)} {len(f) - 1} 0\n" + body + quads)
    assert hoff._parse_off_triangles(hoff._check_off_header((tmp_path / "q.off").read_bytes())) is None
    assert len(hio.load_mesh(tmp_path / "q.off").faces) == len(f)


def test_stl_vertices_are_merged(tmp_path):
    v, f = grid()
    tri = v[f].astype("<f4")
    normals = np.zeros((len(f), 3), "<f4")
    records = np.zeros(len(f), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    records["n"], records["v"] = normals, tri
    data = b"\0" * 80 + struct.pack("<I", len(f)) + records.tobytes()
    (tmp_path / "m.stl").write_bytes(data)
    mesh = hio.load_mesh(tmp_path / "m.stl")
    assert mesh.n_vertices == len(v) and mesh.n_faces == len(f)
    np.testing.assert_allclose(mesh.vertices[mesh.faces], tri, atol=1e-7)
    assert mesh.repairs == (f"merged {3 * len(f) - len(v)} coincident STL vertices",)


def test_repairs_are_reported(tmp_path):
    v, f = grid()
    faces = np.concatenate([f, f[[3]][:, [1, 0, 2]], [[0, 0, 1]]])
    mesh = hio.load_mesh(write_obj(tmp_path / "r.obj", v, faces))
    assert mesh.repairs == ("removed 1 zero-area face", "removed 1 duplicate face")
    np.testing.assert_array_equal(mesh.faces, f)


GRID_V, GRID_F = grid(3)


def _obj_text(vertices=GRID_V, faces=GRID_F):
    return "".join(f"v {x} {y} {z}\n" for x, y, z in vertices.tolist()) + "".join(
        "f " + " ".join(str(i + 1) for i in t) + "\n" for t in faces.tolist()
    )


def _huge_binary_ply():
    head = (
        b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\n"
        b"property float x\nproperty float y\nproperty float z\n"
        b"element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    )
    return head + np.eye(3, dtype="<f4").tobytes() + struct.pack("<B3i", 3, 0, 1, 2)


BAD_INPUTS = {
    # name: (file name, bytes or None for "do not create", message pattern)
    "missing": ("missing.obj", None, "^file not found$"),
    "unknown-ext": ("m.xyz", b"1 2 3\n", r"^unknown mesh format '\.xyz' \(expected \.obj, \.ply"),
    "no-ext": ("noext", b"1 2 3\n", r"^unknown mesh format '\(none\)'"),
    "empty-obj": ("e.obj", b"", "^empty file$"),
    "blank-ply": ("e.ply", b"  \n\n", "^empty file$"),
    "blank-obj": ("e.obj", b" \t\r\n\x0b\x0c", "^empty file$"),
    "garbage-obj": ("g.obj", bytes(range(256)) * 3, "binary data"),
    "garbage-ply": ("g.ply", bytes(range(256)) * 3, "not a PLY file"),
    "garbage-off": ("g.off", b"hello world\n1 2 3\n", "not an OFF file"),
    "garbage-stl": ("g.stl", bytes(range(256)) * 3, "not an STL file"),
    "garbage-glb": ("g.glb", bytes(range(256)) * 3, "not a GLB file"),
    "garbage-gltf": ("g.gltf", b"{not json", "not a glTF file"),
    "text-obj": ("t.obj", b"hello\nworld\n", "no vertex or face data"),
    "points-only-obj": ("p.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "^no faces: the file holds only points$"),
    "points-only-ply": (
        "p.ply",
        (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        b"property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n"),
        "^no faces",
    ),
    "truncated-obj-face": ("t.obj", _obj_text().encode()[:-4], "fewer than 3 vertices"),
    "truncated-obj-vertex": ("t.obj", _obj_text().encode()[:20], "fewer than 3 numbers"),
    "truncated-ply": ("t.ply", ply_ascii(GRID_V, GRID_F)[:-20], "truncated"),
    "truncated-binary-ply": ("t.ply", _huge_binary_ply().replace(b"4000000000", b"3")[:-3], "truncated"),
    "truncated-off": ("t.off", b"OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n", "^truncated OFF"),
    "huge-ply-header": ("h.ply", _huge_binary_ply(), "declares 4,000,000,000 vertices"),
    "huge-ascii-ply-header": ("h.ply", ply_ascii(GRID_V, GRID_F, n_faces=4_000_000_000), "4,000,000,000 faces"),
    "huge-off-header": ("h.off", b"OFF\n4000000000 1 0\n0 0 0\n", "declares 4,000,000,000 vertices"),
    "nan-obj": ("n.obj", _obj_text().replace("v 0.0 0.0 0.0", "v nan 0 0", 1).encode(), "NaN or infinite"),
    "inf-ply": ("n.ply", ply_ascii(GRID_V, GRID_F).replace(b"\n1.0 0.0 0.0", b"\ninf 0.0 0.0", 1), "NaN or infinite"),
    "bad-index-obj": ("b.obj", _obj_text().replace("f 1 2 5", "f 1 2 50").encode(), "^1 face with vertex indices out of range"),
    "zero-index-obj": ("b.obj", _obj_text().replace("f 1 2 5", "f 0 2 5").encode(), "out of range"),
    "negative-index-obj": ("b.obj", _obj_text().replace("f 1 2 5", "f -20 2 5").encode(), "out of range"),
    "bad-index-ply": ("b.ply", ply_ascii(GRID_V, np.where(GRID_F == 4, 40, GRID_F)), "vertex indices outside 0..8"),
    "negative-index-ply": ("b.ply", ply_ascii(GRID_V, np.where(GRID_F == 4, -1, GRID_F)), "vertex indices outside"),
    "bad-index-off": ("b.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "outside 0..2"),
    "malformed-obj": ("m.obj", b"v 0 0 zero\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "malformed vertex line"),
    "malformed-face-obj": ("m.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n", "malformed face line"),
    "truncated-glb": ("t.glb", b"glTF" + struct.pack("<II", 2, 10_000) + b"\0" * 20, "truncated GLB"),
    "corrupt-glb": ("c.glb", b"glTF" + struct.pack("<II", 2, 28) + struct.pack("<I4s", 8, b"JSON") + b"{oops}  ", "cannot parse GLB"),
    "empty-gltf": ("e.gltf", b'{"asset": {"version": "2.0"}}', "no faces"),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_inputs(tmp_path, case):
    name, data, pattern = BAD_INPUTS[case]
    path = tmp_path / name
    if data is not None:
        path.write_bytes(data)
    one_line_error(path, pattern)


def test_directory_is_refused(tmp_path):
    folder = tmp_path / "d.obj"
    folder.mkdir()
    one_line_error(folder, "is a directory")


def test_parser_exceptions_are_chained(tmp_path):
    name, data, pattern = BAD_INPUTS["corrupt-glb"]
    path = tmp_path / name
    path.write_bytes(data)
    error = one_line_error(path, pattern)
    assert error.__cause__ is not None


# ------------------------------------------------------------------ writing


@pytest.fixture(scope="module")
def small_texture():
    return checker_texture(squares=2, size=16)


@pytest.mark.parametrize("suffix", [".glb", ".obj"])
def test_round_trip(tmp_path, small_texture, suffix):
    v, f = grid()
    uv = grid_uv(v)
    written = hio.write_textured(tmp_path / f"out{suffix}", v, f, uv, small_texture)
    expected = ["out.glb"] if suffix == ".glb" else ["out.obj", "out.mtl", "out.png"]
    assert [p.name for p in written] == expected
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(expected)
    vertices, faces, corner_uv = hio.load_uv_mesh(tmp_path / f"out{suffix}")
    np.testing.assert_allclose(vertices, v, atol=1e-6, rtol=0)
    np.testing.assert_array_equal(faces, f)
    assert corner_uv.shape == (len(f), 3, 2)
    np.testing.assert_allclose(corner_uv, uv[f], atol=1e-6, rtol=0)
    # load_mesh sees the same mesh (and for OBJ the same vertex order).
    mesh = hio.load_mesh(tmp_path / f"out{suffix}")
    np.testing.assert_allclose(mesh.vertices, v, atol=1e-6, rtol=0)
    np.testing.assert_array_equal(mesh.faces, f)


@pytest.mark.parametrize("suffix", [".glb", ".obj"])
def test_double_write_is_byte_identical(tmp_path, small_texture, suffix):
    v, f = grid()
    uv = grid_uv(v)
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    first = hio.write_textured(tmp_path / "a" / f"m{suffix}", v, f, uv, small_texture)
    second = hio.write_textured(tmp_path / "b" / f"m{suffix}", v, f, uv, small_texture)
    assert [p.name for p in first] == [p.name for p in second]
    for a, b in zip(first, second):
        assert a.read_bytes() == b.read_bytes()
    # Overwriting in place gives the same bytes again.
    again = hio.write_textured(tmp_path / "a" / f"m{suffix}", v, f, uv, small_texture)
    for a, b in zip(again, second):
        assert a.read_bytes() == b.read_bytes()


def _parse_glb(data):
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert (magic, version, length) == (b"glTF", 2, len(data))
    json_len, json_type = struct.unpack_from("<I4s", data, 12)
    assert json_type == b"JSON" and json_len % 4 == 0
    gltf = json.loads(data[20:20 + json_len])
    bin_len, bin_type = struct.unpack_from("<I4s", data, 20 + json_len)
    assert bin_type == b"BIN\x00" and bin_len % 4 == 0
    binary = data[28 + json_len:28 + json_len + bin_len]
    assert 28 + json_len + bin_len == len(data)
    return gltf, binary


def test_glb_layout(tmp_path, small_texture):
    v, f = grid()
    uv = grid_uv(v)
    (path,) = hio.write_textured(tmp_path / "m.glb", v, f, uv, small_texture)
    gltf, binary = _parse_glb(path.read_bytes())
    assert gltf["asset"]["version"] == "2.0"
    assert all(view["byteOffset"] % 4 == 0 for view in gltf["bufferViews"])
    prim = gltf["meshes"][0]["primitives"][0]
    assert set(prim["attributes"]) == {"POSITION", "NORMAL", "TEXCOORD_0"}

    def accessor(i, dtype, width):
        acc = gltf["accessors"][i]
        view = gltf["bufferViews"][acc["bufferView"]]
        raw = binary[view["byteOffset"]:view["byteOffset"] + view["byteLength"]]
        return acc, np.frombuffer(raw, dtype=dtype).reshape(acc["count"], width)

    acc, pos = accessor(prim["attributes"]["POSITION"], "<f4", 3)
    np.testing.assert_array_equal(acc["min"], pos.min(axis=0))
    np.testing.assert_array_equal(acc["max"], pos.max(axis=0))
    # Positions are relative to the node's translation (the box's centre).
    shift = np.array(gltf["nodes"][0].get("translation", [0.0, 0.0, 0.0]))
    np.testing.assert_allclose(pos + shift, v, atol=1e-6, rtol=0)
    _, normals = accessor(prim["attributes"]["NORMAL"], "<f4", 3)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-6)
    _, tex = accessor(prim["attributes"]["TEXCOORD_0"], "<f4", 2)
    # glTF's v axis points down.
    np.testing.assert_allclose(tex[:, 0], uv[:, 0], atol=1e-7)
    np.testing.assert_allclose(tex[:, 1], 1.0 - uv[:, 1], atol=1e-7)
    _, idx = accessor(prim["indices"], "<u4", 1)
    np.testing.assert_array_equal(idx.reshape(-1, 3), f)
    material = gltf["materials"][prim["material"]]
    tex_index = material["pbrMetallicRoughness"]["baseColorTexture"]["index"]
    image = gltf["images"][gltf["textures"][tex_index]["source"]]
    assert image["mimeType"] == "image/png"
    view = gltf["bufferViews"][image["bufferView"]]
    assert binary[view["byteOffset"]:view["byteOffset"] + view["byteLength"]] == small_texture.data


def test_glb_bounds_keep_the_sign_of_zero(small_texture):
    """POSITION min/max are those of the float32 data, -0.0 included."""
    rng = np.random.default_rng(5)
    cases = [rng.normal(size=(1000, 3)), np.abs(rng.normal(size=(50, 3))),
             np.array([[0.0, -0.0, 1.0], [-0.0, 0.0, -1.0], [1.0, 0.0, -0.0]] * 40),
             np.array([[-0.0, -0.0, 0.0]] * 7), np.array([[1e-50, -1e-50, 2.0]] * 3)]
    for points in cases:
        faces = np.zeros((1, 3), dtype=np.int64)
        stored = hio.store_output("m.glb", points, np.zeros((len(points), 2)))
        data = bytes(hout._glb_bytes(stored, faces, small_texture))
        length = struct.unpack_from("<I", data, 12)[0]
        accessor = json.loads(data[20:20 + length])["accessors"][1]
        points = stored.offsets.astype("<f4")
        for got, want in ((accessor["min"], points.min(axis=0)), (accessor["max"], points.max(axis=0))):
            assert np.array(got, dtype="<f4").tobytes() == want.tobytes()


def test_obj_layout(tmp_path):
    v, f = grid(3)
    uv = grid_uv(v)
    jpeg = Texture(data=b"\xff\xd8fake", mime="image/jpeg", suffix=".jpg", width=1, height=1)
    written = hio.write_textured(tmp_path / "x.obj", v, f, uv, jpeg)
    assert [p.name for p in written] == ["x.obj", "x.mtl", "x.jpg"]
    lines = (tmp_path / "x.obj").read_text().splitlines()
    assert "mtllib x.mtl" in lines and "usemtl hlle_uv" in lines
    assert sum(line.startswith("v ") for line in lines) == len(v)
    assert sum(line.startswith("vt ") for line in lines) == len(v)
    faces = [line for line in lines if line.startswith("f ")]
    a, b, c = f[0] + 1
    assert faces[0] == f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}"
    assert sum(line.startswith("vn ") for line in lines) == len(v)
    assert "map_Kd x.jpg" in (tmp_path / "x.mtl").read_text().splitlines()
    assert (tmp_path / "x.jpg").read_bytes() == jpeg.data


def test_write_bad_suffix_and_folder(tmp_path, small_texture):
    v, f = grid(3)
    uv = grid_uv(v)
    with pytest.raises(UsageError, match=r"unknown output format '\.ply'"):
        hio.write_textured(tmp_path / "m.ply", v, f, uv, small_texture)
    with pytest.raises(InputError, match="^cannot write .*does not exist"):
        hio.write_textured(tmp_path / "nope" / "m.glb", v, f, uv, small_texture)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("fail_at", [1, 2, 3])
def test_failed_replace_leaves_nothing(tmp_path, monkeypatch, small_texture, fail_at):
    v, f = grid(3)
    uv = grid_uv(v)
    calls = {"n": 0}
    real_replace = os.replace

    def flaky_replace(src, dst):
        calls["n"] += 1
        if calls["n"] == fail_at:
            raise OSError(28, "No space left on device")
        return real_replace(src, dst)

    monkeypatch.setattr(atomic.os, "replace", flaky_replace)
    with pytest.raises(InputError, match="^cannot write .*No space left on device$"):
        hio.write_textured(tmp_path / "m.obj", v, f, uv, small_texture)
    assert list(tmp_path.iterdir()) == []


def test_failed_write_leaves_nothing(tmp_path, monkeypatch, small_texture):
    v, f = grid(3)
    uv = grid_uv(v)
    real_write_all = atomic._write_all
    calls = {"n": 0}

    def write_all(fd, blob):
        calls["n"] += 1
        if calls["n"] == 2:
            real_write_all(fd, blob[: len(blob) // 2])
            raise OSError(5, "Input/output error")
        real_write_all(fd, blob)

    monkeypatch.setattr(atomic, "_write_all", write_all)
    with pytest.raises(InputError, match="Input/output error"):
        hio.write_textured(tmp_path / "m.obj", v, f, uv, small_texture)
    assert list(tmp_path.iterdir()) == []


def test_interrupt_leaves_nothing(tmp_path, monkeypatch, small_texture):
    v, f = grid(3)
    uv = grid_uv(v)

    def interrupted(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(atomic.os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        hio.write_textured(tmp_path / "m.glb", v, f, uv, small_texture)
    assert list(tmp_path.iterdir()) == []


def _validator_available():
    return shutil.which("node") is not None and VALIDATOR_PACKAGE.is_dir()


@pytest.mark.skipif(not _validator_available(), reason="node or gltf-validator not installed")
@pytest.mark.parametrize("image", ["png", "jpeg"])
def test_khronos_validator_reports_no_errors(tmp_path, image):
    import io

    from PIL import Image

    v, f = grid()
    uv = grid_uv(v)
    if image == "png":
        texture = checker_texture(squares=4, size=64)
    else:
        buffer = io.BytesIO()
        Image.new("RGB", (48, 32), (200, 100, 50)).save(buffer, format="JPEG")
        texture = Texture(buffer.getvalue(), "image/jpeg", ".jpg", 48, 32)
    (path,) = hio.write_textured(tmp_path / "m.glb", v, f, uv, texture)
    run = subprocess.run(
        ["node", str(VALIDATOR_SCRIPT), str(path)],
        capture_output=True, text=True, timeout=60, check=False,
    )
    report = json.loads(run.stdout)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    assert report["issues"]["numWarnings"] == 0, report["issues"]["messages"]
    # Infos and hints too; the JPEG's 48x32 is not a power of two (the
    # user's image, kept as it is), which the validator notes as an info.
    notes = [m["code"] for m in report["issues"]["messages"] if m["severity"] >= 2]
    assert notes == ([] if image == "png" else ["IMAGE_NPOT_DIMENSIONS"])
    assert run.returncode == 0


# ----------------------------------------------------------- reading UVs


def test_load_uv_mesh_polygons_and_relative_vt(tmp_path):
    path = tmp_path / "q.obj"
    path.write_text(
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
        "f 1/-4/1 2/-3/1 3/-2/1 4/-1/1\n"
    )
    vertices, faces, corner_uv = hio.load_uv_mesh(path)
    np.testing.assert_array_equal(faces, [[0, 1, 2], [0, 2, 3]])
    np.testing.assert_array_equal(corner_uv, vertices[faces][:, :, :2])


@pytest.mark.parametrize(
    "name, text, pattern",
    [
        ("novt.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "no texture coordinates"),
        ("nolines.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1 2/1 3/1\n", "no texture coordinates"),
        ("badvt.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/9\n",
         "texture coordinate indices out of range"),
        ("m.ply", None, "no texture coordinates"),
    ],
)
def test_load_uv_mesh_refuses(tmp_path, name, text, pattern):
    path = tmp_path / name
    if text is None:
        path.write_bytes(ply_ascii(GRID_V, GRID_F))
    else:
        path.write_text(text)
    one_line_error(path, pattern, loader=hio.load_uv_mesh)


def test_load_uv_mesh_glb_without_uv(tmp_path):
    # A minimal valid GLB with positions and indices but no TEXCOORD_0.
    v, f = grid(3)
    pos = v.astype("<f4").tobytes()
    idx = f.astype("<u4").tobytes()
    gltf = {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 1}, "indices": 0}]}],
        "accessors": [
            {"bufferView": 0, "componentType": 5125, "count": f.size, "type": "SCALAR"},
            {"bufferView": 1, "componentType": 5126, "count": len(v), "type": "VEC3",
             "min": v.min(0).tolist(), "max": v.max(0).tolist()},
        ],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(idx)},
            {"buffer": 0, "byteOffset": len(idx), "byteLength": len(pos)},
        ],
        "buffers": [{"byteLength": len(idx) + len(pos)}],
    }
    text = json.dumps(gltf).encode()
    text += b" " * (-len(text) % 4)
    binary = idx + pos
    data = struct.pack("<4sII", b"glTF", 2, 28 + len(text) + len(binary))
    data += struct.pack("<I4s", len(text), b"JSON") + text
    data += struct.pack("<I4s", len(binary), b"BIN\x00") + binary
    path = tmp_path / "nouv.glb"
    path.write_bytes(data)
    mesh = hio.load_mesh(path)
    np.testing.assert_array_equal(mesh.faces, f)
    one_line_error(path, "no texture coordinates", loader=hio.load_uv_mesh)


# ------------------------------------------------------- shared meshes


def _shared(kind, name):
    paths = [p for p in shared_mesh_files(kind) if p.name == name]
    if not paths:
        pytest.skip(f"shared mesh {kind}/{name} not available")
    return paths[0]


def test_shared_bunny_unreferenced_vertices():
    mesh = hio.load_mesh(_shared("open", "bunny_5holes.obj"))
    assert mesh.repairs == ("removed 1,113 unreferenced vertices",)
    assert mesh.n_vertices == 35947 - 1113


def test_shared_beetle_duplicate_positions_not_merged():
    mesh = hio.load_mesh(_shared("open", "beetle_20k_11holes.off"))
    assert mesh.n_vertices == 19887
    assert len(np.unique(mesh.vertices, axis=0)) == 19887 - 2


def test_shared_spot_vt_seams_not_split():
    # trimesh would split spot at its UV seams into 13 pieces.
    from hlle_uv.geometry.checks import check_open_surface

    mesh = hio.load_mesh(_shared("closed", "spot.obj"))
    assert mesh.n_vertices == 2930
    with pytest.raises(InputError, match="no boundary"):
        check_open_surface(mesh)


def test_obj_cut_after_keyword(tmp_path):
    path = tmp_path / "cut.obj"
    path.write_bytes(_obj_text().encode()[:15])
    one_line_error(path, "fewer than 3 numbers")


@pytest.mark.parametrize("suffix", [".obj", ".glb"])
def test_written_files_reload_in_trimesh_with_the_same_uvs(tmp_path, suffix):
    """An independent reader (trimesh) sees our UVs, v up, and the image."""
    import trimesh
    from scipy.spatial import cKDTree

    import hlle_uv
    from hlle_uv import synthetic
    from hlle_uv.formats import write_textured
    from hlle_uv.formats.texture import checker_texture

    vertices, faces, _ = synthetic.cone_patch_with_holes(n=800)
    uv = hlle_uv.unwrap(vertices, faces).uv
    out = tmp_path / f"cone{suffix}"
    write_textured(out, vertices, faces, uv, checker_texture(squares=4, size=64))
    loaded = trimesh.load(out, process=False, force="mesh")
    # Match loaded vertices to ours by position (readers may reorder).
    dist, index = cKDTree(vertices).query(np.asarray(loaded.vertices))
    assert dist.max() < 1e-5
    assert len(np.unique(index)) == len(vertices)
    assert np.abs(np.asarray(loaded.visual.uv) - uv[index]).max() < 1e-6
    image = loaded.visual.material.image if suffix == ".obj" else \
        loaded.visual.material.baseColorTexture
    assert image is not None and image.size == (64, 64)


def _binary_ply(vertices, faces, *, order="<", vertex_props=("float x", "float y", "float z"),
                extra=None, index="int", count=None):
    """A binary PLY; ``extra`` (n, k) float32 columns after x y z."""
    kinds = {"float": "f4", "double": "f8", "uchar": "u1", "int": "i4", "uint": "u4"}
    props = list(vertex_props) + [f"float e{k}" for k in range(0 if extra is None else extra.shape[1])]
    header = ["ply", f"format binary_{'little' if order == '<' else 'big'}_endian 1.0",
              f"element vertex {len(vertices)}"] + [f"property {p}" for p in props] + [
              f"element face {len(faces)}", f"property list uchar {index} vertex_indices",
              "end_header"]
    vdtype = np.dtype([(p.split()[1], order + kinds[p.split()[0]]) for p in props])
    records = np.zeros(len(vertices), dtype=vdtype)
    for k, name in enumerate("xyz"):
        records[name] = vertices[:, k]
    for k in range(0 if extra is None else extra.shape[1]):
        records[f"e{k}"] = extra[:, k]
    fdtype = np.dtype([("n", "u1"), ("i", order + kinds[index], faces.shape[1])])
    frecords = np.zeros(len(faces), dtype=fdtype)
    frecords["n"] = faces.shape[1] if count is None else count
    frecords["i"] = faces
    return ("\n".join(header) + "\n").encode() + records.tobytes() + frecords.tobytes()


@pytest.mark.parametrize("layout", ["float", "double big-endian", "extra properties uint",
                                    "quads (trimesh)", "normals first"])
def test_binary_ply_reads_as_trimesh_does(tmp_path, layout):
    """The binary triangle PLY reader gives trimesh's arrays; what it does
    not read (here quads) goes to trimesh."""
    import trimesh

    rng = np.random.default_rng(1)
    v = rng.normal(size=(30, 3)).astype(np.float32).astype(np.float64)
    f = rng.integers(0, 30, (40, 3))
    kwargs = {}
    if layout == "double big-endian":
        v = rng.normal(size=(30, 3))
        kwargs = {"order": ">", "vertex_props": ("double x", "double y", "double z")}
    elif layout == "extra properties uint":
        kwargs = {"extra": rng.normal(size=(30, 2)), "index": "uint"}
    elif layout == "quads (trimesh)":
        # Convex quads (grid cells): fanned from their first corner, as trimesh does.
        v, _ = grid(6)
        v = v.astype(np.float32).astype(np.float64)
        a = (np.arange(5)[:, None] * 6 + np.arange(5)).ravel()
        f = np.c_[a, a + 1, a + 7, a + 6]
    elif layout == "normals first":
        kwargs = {"vertex_props": ("float nx", "float x", "float y", "float z")}
    path = tmp_path / "m.ply"
    path.write_bytes(_binary_ply(v, f, **kwargs))
    fast = hply._parse_ply_binary_triangles(path.read_bytes())
    assert (fast is None) == (layout == "quads (trimesh)")
    mesh = hio.load_mesh(path, clean=False)
    reference = trimesh.load(str(path), process=False)
    assert np.array_equal(mesh.vertices, np.asarray(reference.vertices, dtype=np.float64))
    if fast is None:
        # Each quad in two triangles of its own corners, in file order
        # (trimesh orders and splits them otherwise), covering the same area.
        assert len(mesh.faces) == 2 * len(f)
        assert all(set(t) <= set(q) for t, q in zip(mesh.faces.tolist(), np.repeat(f, 2, axis=0).tolist()))
        np.testing.assert_allclose(reference.area, trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).area)
    else:
        assert np.array_equal(mesh.faces, np.asarray(reference.faces, dtype=np.int64))
    if fast is not None:
        assert np.array_equal(mesh.vertices, v) and np.array_equal(mesh.faces, f)
