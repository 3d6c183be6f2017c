"""The mesh readers against hostile and unusual inputs.

Each test holds a property an attack on the readers broke: special files,
size and token bombs, byte-order marks, short and non-convex polygons,
valid files that were refused, out-of-range numbers and trimesh's own
output.  Every refusal is one line, an InputError (exit code 1).
"""

import json
import logging
import os
import struct
import time
import tracemalloc

import numpy as np
import pytest
from click.testing import CliRunner

import hlle_uv.formats as hio
from hlle_uv.cli import main
from hlle_uv.errors import InputError
from hlle_uv.formats import obj as hobj
from hlle_uv.formats import reading as hreading


def sheet(n=6):
    """An n x n grid sheet: vertices (n*n, 3), triangles, and the quads of its cells."""
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    vertices = np.column_stack([x.ravel(), y.ravel(), 0.1 * np.sin(3 * x.ravel())])
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
    a = (j * n + i).ravel()
    quads = np.column_stack([a, a + 1, a + n + 1, a + n])
    faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    return vertices, faces, quads


def obj_bytes(vertices, polygons):
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(vertices).tolist()]
    lines += ["f " + " ".join(str(i + 1) for i in p) for p in polygons]
    return ("\n".join(lines) + "\n").encode()


def off_bytes(vertices, polygons):
    lines = ["OFF", f"{len(vertices)} {len(polygons)} 0"]
    lines += [f"{x!r} {y!r} {z!r}" for x, y, z in np.asarray(vertices).tolist()]
    lines += [f"{len(p)} " + " ".join(map(str, p)) for p in polygons]
    return ("\n".join(lines) + "\n").encode()


def ply_ascii_bytes(vertices, polygons, *, face_props="property list uchar int vertex_indices",
                    face_line=None, comments=()):
    head = ["ply", "format ascii 1.0", *[f"comment {c}" for c in comments],
            f"element vertex {len(vertices)}", "property float x", "property float y",
            "property float z", f"element face {len(polygons)}", face_props, "end_header"]
    lines = [f"{x!r} {y!r} {z!r}" for x, y, z in np.asarray(vertices, np.float32).astype(float).tolist()]
    for k, p in enumerate(polygons):
        lines.append(face_line(k, p) if face_line else f"{len(p)} " + " ".join(map(str, p)))
    return ("\n".join(head + lines) + "\n").encode()


def one_line_error(path, pattern=None):
    with pytest.raises(InputError) as info:
        hio.load_mesh(path)
    message = str(info.value)
    assert message and "\n" not in message, message
    if pattern is not None:
        import re
        assert re.search(pattern, message), message
    return info.value


def cli(path, out):
    result = CliRunner().invoke(main, [str(path), "-o", str(out), "-q"])
    return result


def areas(vertices, faces):
    v = np.asarray(vertices)
    return 0.5 * np.linalg.norm(np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]]), axis=1)


# ------------------------------------------------------------ 1. special files


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_fifo_is_refused_without_opening_it(tmp_path):
    fifo = tmp_path / "pipe.obj"
    os.mkfifo(fifo)
    start = time.monotonic()
    one_line_error(fifo, "named pipe.*not a regular file")
    assert time.monotonic() - start < 1.0


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero")
@pytest.mark.parametrize("target", ["/dev/zero", "/dev/null"])
def test_symlink_to_a_device_is_refused(tmp_path, target):
    link = tmp_path / "m.obj"
    link.symlink_to(target)
    start = time.monotonic()
    one_line_error(link, "^is a character device, not a regular file$")
    assert time.monotonic() - start < 1.0


def test_symlink_to_a_regular_file_is_read(tmp_path):
    v, f, _ = sheet()
    (tmp_path / "real.obj").write_bytes(obj_bytes(v, f.tolist()))
    (tmp_path / "link.obj").symlink_to(tmp_path / "real.obj")
    assert hio.load_mesh(tmp_path / "link.obj").n_faces == len(f)


def test_directory_is_refused(tmp_path):
    (tmp_path / "d.ply").mkdir()
    one_line_error(tmp_path / "d.ply", "is a directory")


def test_fifo_through_the_command_is_exit_1(tmp_path):
    fifo = tmp_path / "pipe.obj"
    os.mkfifo(fifo)
    start = time.monotonic()
    result = cli(fifo, tmp_path / "o.glb")
    assert time.monotonic() - start < 5.0
    assert result.exit_code == 1
    assert result.stderr.startswith("hlle-uv: error:") and result.stderr.count("\n") == 1


# ------------------------------------------------------------ 2. size bounds


@pytest.mark.parametrize("suffix", [".obj", ".off", ".ply", ".stl", ".glb"])
def test_large_zero_file_is_refused_from_its_first_bytes(tmp_path, suffix):
    """A 600 MB all-zero file (sparse: no disk used) is refused without reading it."""
    path = tmp_path / f"zeros{suffix}"
    with open(path, "wb") as stream:
        stream.truncate(600 << 20)
    tracemalloc.start()
    start = time.monotonic()
    try:
        one_line_error(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert time.monotonic() - start < 1.0
    assert peak < 16 << 20, peak


def test_file_size_limit(tmp_path, monkeypatch):
    v, f, _ = sheet()
    path = tmp_path / "m.obj"
    path.write_bytes(obj_bytes(v, f.tolist()))
    monkeypatch.setattr(hreading, "MAX_FILE_BYTES", path.stat().st_size - 1)
    one_line_error(path, r"^file too large: [\d,]+ bytes \(hlle-uv reads mesh files of up to")


# ------------------------------------------------------------ 3. long tokens


def _peak_of(function):
    try:  # once untraced, so that first-call imports and caches do not count
        function()
    except InputError:
        pass
    tracemalloc.start()
    try:
        function()
    except InputError:
        pass
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        snap = tracemalloc.take_snapshot()
        tracemalloc.stop()
    if peak > 5e6:
        for st in snap.statistics("traceback")[:2]:
            print(st, "\n".join(st.traceback.format()))
    return peak


@pytest.mark.parametrize("where", ["vertex", "face", "general vertex", "off", "ply", "stl"])
def test_a_huge_number_is_one_line_and_bounded_memory(tmp_path, where):
    digits = "1" * 300_000
    v, f, _ = sheet(3)
    if where == "vertex":
        name, data = "m.obj", obj_bytes(v, f.tolist()).replace(b"v 0.0 0.0 0.0", f"v {digits} 0 0".encode(), 1)
    elif where == "face":
        name, data = "m.obj", obj_bytes(v, f.tolist()) + f"f 1 2 {digits}\n".encode()
    elif where == "general vertex":  # a vt line sends it past the compiled scan
        name, data = "m.obj", b"vt 0 0\n" + obj_bytes(v, f.tolist()).replace(
            b"v 0.0 0.0 0.0", f"v {digits} 0 0".encode(), 1)
    elif where == "off":
        name, data = "m.off", off_bytes(v, f.tolist()).replace(b"\n0.0 0.0 0.0", f"\n{digits} 0 0".encode(), 1)
    elif where == "ply":
        name, data = "m.ply", ply_ascii_bytes(v, f.tolist()).replace(b"\n0.0 0.0 0.0", f"\n0 {digits} 0".encode(), 1)
    else:
        tri = "".join(f"facet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 {d} 0\n"
                      "endloop\nendfacet\n" for d in (digits, "1"))
        name, data = "m.stl", f"solid x\n{tri}endsolid x\n".encode()
    path = tmp_path / name
    path.write_bytes(data)
    assert data.count(digits.encode()) == 1
    one_line_error(path, "more than (400|64) characters|NaN or infinite")
    peak = _peak_of(lambda: hio.load_mesh(path))
    assert peak < 4 * len(data) + (8 << 20), peak


def test_one_long_number_among_many_short_ones_does_not_widen_every_token(tmp_path):
    """300 characters are accepted (fixed-point writers), and cost only themselves."""
    n = 20_000
    rng = np.random.default_rng(0)
    v = rng.random((n, 3))
    f = rng.integers(0, n, (n, 3))
    data = b"vt 0 0\n" + obj_bytes(v, f.tolist())
    data = data.replace(b"\nv ", b"\nv " + b"0." + b"0" * 298 + b"1 ", 1)
    path = tmp_path / "m.obj"
    path.write_bytes(data)
    peak = _peak_of(lambda: hobj.parse_obj(path.read_bytes()))
    assert peak < 12 * len(data), (peak, len(data))


# ------------------------------------------------------------ 4. byte-order mark


@pytest.mark.parametrize("fmt", ["obj", "off", "ply", "obj-polygons"])
def test_utf8_bom_is_ignored(tmp_path, fmt):
    v, f, quads = sheet()
    if fmt == "obj":
        data = obj_bytes(v, f.tolist())
    elif fmt == "obj-polygons":
        data = b"vt 0 0\n" + obj_bytes(v, quads.tolist())
    elif fmt == "off":
        data = off_bytes(v, f.tolist())
    else:
        data = ply_ascii_bytes(v, f.tolist())
    suffix = fmt.split("-")[0]
    plain, marked = tmp_path / f"a.{suffix}", tmp_path / f"b.{suffix}"
    plain.write_bytes(data)
    marked.write_bytes(b"\xef\xbb\xbf" + data)
    a, b = hio.load_mesh(plain), hio.load_mesh(marked)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)
    assert b.n_vertices == len(v)


# ------------------------------------------------------------ 5. short faces


@pytest.mark.parametrize("fmt", ["ply-ascii", "ply-binary", "off", "obj"])
@pytest.mark.parametrize("size", [0, 1, 2])
def test_faces_of_fewer_than_three_indices_are_refused(tmp_path, fmt, size):
    v, f, _ = sheet(3)
    polygons = f.tolist() + [list(range(size))]
    if fmt == "ply-ascii":
        path, data = tmp_path / "m.ply", ply_ascii_bytes(v, polygons)
    elif fmt == "ply-binary":
        head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\nproperty float x\n"
                f"property float y\nproperty float z\nelement face {len(polygons)}\n"
                "property list uchar int vertex_indices\nend_header\n").encode()
        body = v.astype("<f4").tobytes() + b"".join(
            struct.pack(f"<B{len(p)}i", len(p), *p) for p in polygons)
        path, data = tmp_path / "m.ply", head + body
    elif fmt == "off":
        path, data = tmp_path / "m.off", off_bytes(v, polygons)
    else:
        path, data = tmp_path / "m.obj", obj_bytes(v, polygons)
    path.write_bytes(data)
    one_line_error(path, r"^1 face( line)? with fewer than 3 vertices \(truncated or corrupt file\?\)$")


# ------------------------------------------------------------ 6. non-convex polygons

L_HEXAGON = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [1, 1, 0], [1, 2, 0], [0, 2, 0]], float)


def _inside_l(points):
    """Whether points lie in the closed L-shaped hexagon (area 3)."""
    x, y = points[..., 0], points[..., 1]
    eps = 1e-12
    return (x >= -eps) & (y >= -eps) & (((x <= 2 + eps) & (y <= 1 + eps)) | ((x <= 1 + eps) & (y <= 2 + eps)))


@pytest.mark.parametrize("fmt", ["obj", "off", "ply", "ply-binary"])
@pytest.mark.parametrize("rotate", range(6))
def test_l_hexagon_is_triangulated_inside(tmp_path, fmt, rotate):
    polygon = np.roll(np.arange(6), -rotate).tolist()
    if fmt == "obj":
        path, data = tmp_path / "l.obj", obj_bytes(L_HEXAGON, [polygon])
    elif fmt == "off":
        path, data = tmp_path / "l.off", off_bytes(L_HEXAGON, [polygon])
    elif fmt == "ply":
        path, data = tmp_path / "l.ply", ply_ascii_bytes(L_HEXAGON, [polygon])
    else:
        head = (b"ply\nformat binary_big_endian 1.0\nelement vertex 6\nproperty double x\n"
                b"property double y\nproperty double z\nelement face 1\n"
                b"property list uchar uint vertex_indices\nend_header\n")
        path = tmp_path / "l.ply"
        data = head + L_HEXAGON.astype(">f8").tobytes() + struct.pack(">B6I", 6, *polygon)
    path.write_bytes(data)
    mesh = hio.load_mesh(path, clean=False)
    assert mesh.n_faces == 4
    tri_areas = areas(mesh.vertices, mesh.faces)
    assert tri_areas.sum() == pytest.approx(3.0, abs=1e-12)
    assert (tri_areas > 0).all()
    # Every triangle inside: its corners and its centroid (a triangle across
    # the notch has its centroid outside).
    corners = mesh.vertices[mesh.faces]
    assert _inside_l(corners.mean(axis=1)).all()
    for a, b in [(0, 1), (1, 2), (0, 2)]:
        assert _inside_l(0.5 * (corners[:, a] + corners[:, b])).all()
    # Orientation kept: every triangle's normal is the polygon's (+z).
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    assert (normals[:, 2] > 0).all()


def test_non_convex_polygon_in_a_tilted_plane_and_many_corners(tmp_path):
    """A comb of 15 teeth (64 corners), rotated out of every coordinate plane."""
    teeth = 15
    outline = [(0.0, 0.0), (2.0 * teeth, 0.0), (2.0 * teeth, 1.0)]
    for i in range(teeth - 1, -1, -1):
        outline += [(2 * i + 1.5, 1.0), (2 * i + 1.5, 3.0), (2 * i + 0.5, 3.0), (2 * i + 0.5, 1.0)]
    outline.append((0.0, 1.0))
    points = np.array([[x, y, 0.0] for x, y in outline])
    rotation = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))[0]
    tilted = points @ rotation.T + [5.0, -2.0, 7.0]
    path = _write(tmp_path / "comb.obj", obj_bytes(tilted, [list(range(len(points)))]))
    mesh = hio.load_mesh(path, clean=False)
    assert mesh.n_faces == len(points) - 2
    assert areas(mesh.vertices, mesh.faces).sum() == pytest.approx(4.0 * teeth, rel=1e-9)
    # Each triangle positive about the polygon's normal, and the areas add up
    # to the polygon's: no overlaps, nothing outside.
    normal = rotation[:, 2]
    corners = mesh.vertices[mesh.faces]
    assert (np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]) @ normal > 0).all()


def test_convex_quads_are_fanned_like_before(tmp_path):
    v, _, quads = sheet()
    mesh = hio.load_mesh(_write(tmp_path / "q.obj", obj_bytes(v, quads.tolist())), clean=False)
    expected = np.stack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=1).reshape(-1, 3)
    np.testing.assert_array_equal(mesh.faces, expected)


def _write(path, data):
    path.write_bytes(data)
    return path


@pytest.mark.parametrize("polygon, pattern", [
    ([0, 2, 1, 3], "self-intersecting"),           # a bowtie: its area cancels
    ([0, 1, 2, 3, 4, 5, 6], "self-intersecting"),  # a star that crosses itself
])
def test_self_intersecting_polygon_is_refused(tmp_path, polygon, pattern):
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    star = np.array([[np.cos(a), np.sin(a), 0] for a in np.arange(7) * 4 * np.pi / 7])
    star[0] *= 0.5  # not a regular star: not convex in any reading
    vertices = square if len(polygon) == 4 else star
    one_line_error(_write(tmp_path / "x.obj", obj_bytes(vertices, [polygon])), pattern)


def test_flat_degenerate_polygon_is_left_to_the_mesh_check(tmp_path):
    """All corners on one line: no area to lose; the zero-area triangles are cleaned."""
    v, f, _ = sheet(3)
    line = np.array([[0, 0, 5], [1, 0, 5], [2, 0, 5], [3, 0, 5]], float)
    vertices = np.concatenate([v, line])
    mesh = hio.load_mesh(_write(tmp_path / "d.obj", obj_bytes(vertices, f.tolist() + [[9, 10, 11, 12]])))
    assert mesh.n_faces == len(f)


# ------------------------------------------------------------ 7. valid inputs


def test_off_mixing_a_pentagon_with_triangles(tmp_path):
    v = np.array([[0, 0, 0], [1, 0, 0], [1.5, 1, 0], [0.5, 1.7, 0], [-0.5, 1, 0], [0.5, -1, 0]], float)
    path = _write(tmp_path / "p.off", off_bytes(v, [[0, 1, 2, 3, 4], [0, 5, 1]]))
    mesh = hio.load_mesh(path, clean=False)
    assert mesh.n_faces == 4
    pentagon = 0.5 * abs(np.cross(v[1] - v[0], v[2] - v[0])[2] + np.cross(v[2] - v[0], v[3] - v[0])[2]
                         + np.cross(v[3] - v[0], v[4] - v[0])[2])
    assert areas(mesh.vertices, mesh.faces).sum() == pytest.approx(pentagon + 0.5)


def test_coff_with_colours_after_vertices_and_faces(tmp_path):
    v, f, _ = sheet(3)
    lines = ["COFF", f"{len(v)} {len(f)} 0"] + [f"{x} {y} {z} 255 0 0 255" for x, y, z in v.tolist()]
    lines += [f"3 {a} {b} {c} 0.5 0.5 0.5" for a, b, c in f.tolist()]
    mesh = hio.load_mesh(_write(tmp_path / "c.off", ("\n".join(lines) + "\n").encode()), clean=False)
    np.testing.assert_array_equal(mesh.faces, f)
    np.testing.assert_allclose(mesh.vertices, v)


@pytest.mark.parametrize("count_type", ["uchar", "int", "ushort"])
def test_ply_with_per_face_texcoords_at_seams(tmp_path, count_type):
    """Per-face texcoord lists (6 numbers a triangle, differing across seams) are skipped."""
    v, f, _ = sheet()
    rng = np.random.default_rng(0)
    uv = rng.random((len(f), 6))
    data = ply_ascii_bytes(
        v, f.tolist(),
        face_props=f"property list uchar int vertex_indices\nproperty list {count_type} float texcoord",
        face_line=lambda k, p: f"3 {p[0]} {p[1]} {p[2]} 6 " + " ".join(f"{t:.6f}" for t in uv[k]))
    mesh = hio.load_mesh(_write(tmp_path / "t.ply", data), clean=False)
    np.testing.assert_array_equal(mesh.faces, f)
    # The same in binary, with the texcoords' count type and a scalar between.
    fmt = {"uchar": "B", "int": "i", "ushort": "H"}[count_type]
    head = (f"ply\nformat binary_little_endian 1.0\ncomment TextureFile missing.png\n"
            f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
            f"element face {len(f)}\nproperty list uchar int vertex_indices\nproperty uchar flags\n"
            f"property list {count_type} float texcoord\nend_header\n").encode()
    body = v.astype("<f4").tobytes() + b"".join(
        struct.pack("<B3iB", 3, *p, 7) + struct.pack(f"<{fmt}6f", 6, *uv[k]) for k, p in enumerate(f.tolist()))
    mesh = hio.load_mesh(_write(tmp_path / "b.ply", head + body), clean=False)
    np.testing.assert_array_equal(mesh.faces, f)
    np.testing.assert_array_equal(mesh.vertices, v.astype(np.float32).astype(np.float64))


def test_ply_other_elements_and_mixed_polygons(tmp_path):
    v, f, quads = sheet()
    head = (f"ply\nformat binary_little_endian 1.0\nelement material 2\nproperty list uchar uchar name\n"
            f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
            f"property list uchar float extra\n"
            f"element face {len(quads) + 1}\nproperty list uchar int vertex_indices\nend_header\n").encode()
    # A vertex list property is refused (x y z are at no fixed place).
    materials = struct.pack("<B3B", 3, 1, 2, 3) + struct.pack("<B", 0)
    body = materials + b"".join(struct.pack("<3fB", *p, 0) for p in v.astype("<f4").tolist())
    body += b"".join(struct.pack("<B4i", 4, *q) for q in quads.tolist()) + struct.pack("<B3i", 3, *f[0])
    one_line_error(_write(tmp_path / "x.ply", head + body), "vertex element with list properties")
    head = head.replace(b"property list uchar float extra\n", b"")
    body = materials + v.astype("<f4").tobytes()
    body += b"".join(struct.pack("<B4i", 4, *q) for q in quads.tolist()) + struct.pack("<B3i", 3, *f[0])
    mesh = hio.load_mesh(_write(tmp_path / "m.ply", head + body), clean=False)
    assert mesh.n_faces == 2 * len(quads) + 1


def _glb(primitives):
    """A GLB with one mesh per (vertices, faces) pair, each on its own node."""
    blob, views, accessors, meshes = b"", [], [], []
    for vertices, faces in primitives:
        pos = np.asarray(vertices, "<f4")
        idx = np.asarray(faces, "<u4")
        for array, target in ((idx, 34963), (pos, 34962)):
            views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": array.nbytes, "target": target})
            blob += array.tobytes()
        accessors.append({"bufferView": len(views) - 2, "componentType": 5125, "count": idx.size,
                          "type": "SCALAR"})
        accessors.append({"bufferView": len(views) - 1, "componentType": 5126, "count": len(pos),
                          "type": "VEC3", "min": pos.min(0).tolist(), "max": pos.max(0).tolist()})
        meshes.append({"primitives": [{"attributes": {"POSITION": len(accessors) - 1},
                                       "indices": len(accessors) - 2, "mode": 4}]})
    gltf = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": list(range(len(meshes)))}],
            "nodes": [{"mesh": k} for k in range(len(meshes))], "meshes": meshes,
            "accessors": accessors, "bufferViews": views, "buffers": [{"byteLength": len(blob)}]}
    text = json.dumps(gltf).encode()
    text += b" " * (-len(text) % 4)
    blob += b"\0" * (-len(blob) % 4)
    total = 12 + 8 + len(text) + 8 + len(blob)
    return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(text), b"JSON") + text
            + struct.pack("<I4s", len(blob), b"BIN\0") + blob)


def _split_sheet(n=6):
    v, f, _ = sheet(n)
    left = f[v[f].mean(axis=1)[:, 0] < 0.5]
    right = f[v[f].mean(axis=1)[:, 0] >= 0.5]
    parts = []
    for half in (left, right):
        used, local = np.unique(half, return_inverse=True)
        parts.append((v[used], local.reshape(-1, 3)))
    return v, f, parts


def test_one_surface_in_two_glb_primitives_is_welded(tmp_path):
    v, f, parts = _split_sheet()
    path = _write(tmp_path / "two.glb", _glb(parts))
    mesh = hio.load_mesh(path)
    assert mesh.n_vertices == len(v) and mesh.n_faces == len(f)
    assert any(r.startswith("welded 2 primitives at ") for r in mesh.repairs), mesh.repairs
    result = cli(path, tmp_path / "out.glb")
    assert result.exit_code == 0, result.output


def test_copies_inside_one_glb_primitive_are_not_welded(tmp_path):
    v, f, _ = sheet()
    # Cut the sheet along x = 0.4 inside one primitive: the seam's copies stay apart.
    dup = np.concatenate([v, v])
    faces = f.copy()
    right = v[f].mean(axis=1)[:, 0] > 0.4
    faces[right] += len(v)
    used = np.unique(faces)
    remap = np.full(len(dup), -1)
    remap[used] = np.arange(len(used))
    mesh = hio.load_mesh(_write(tmp_path / "one.glb", _glb([(dup[used], remap[faces])])), clean=False)
    assert mesh.n_vertices == len(used)


# ------------------------------------------------------------ 8. numbers out of range


@pytest.mark.parametrize("index", [2 ** 63, 2 ** 64 + 5, -(2 ** 63) - 1, -1, 10 ** 30])
def test_huge_or_negative_off_index(tmp_path, index):
    data = f"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 {index}\n".encode()
    error = one_line_error(_write(tmp_path / "h.off", data))
    result = cli(tmp_path / "h.off", tmp_path / "o.glb")
    assert result.exit_code == 1 and "internal error" not in result.output
    assert error.__cause__ is not None or "outside" in str(error) or "range" in str(error)


def _glb_with_bound(vertices, faces, value):
    data = _glb([(vertices, faces)])
    text = data[20:20 + struct.unpack_from("<I", data, 12)[0]]
    gltf = json.loads(text)
    gltf["accessors"][1]["max"][0] = value
    new = json.dumps(gltf).encode()
    new += b" " * (-len(new) % 4)
    rest = data[20 + len(text):]
    return (struct.pack("<4sII", b"glTF", 2, 20 + len(new) + len(rest))
            + struct.pack("<I4s", len(new), b"JSON") + new + rest)


@pytest.mark.parametrize("value", ["1e308", "-1e308", "1e151", "1.7976931348623157e308"])
@pytest.mark.parametrize("fmt", ["obj", "off", "ply", "stl", "glb"])
def test_coordinates_too_large_are_refused(tmp_path, value, fmt):
    v, f, _ = sheet(3)
    if fmt == "glb":
        path = _write(tmp_path / "m.glb", _glb_with_bound(v, f, float(value)))
    elif fmt == "stl":
        tri = f"facet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex {value} 0 0\nvertex 0 1 0\nendloop\nendfacet\n"
        path = _write(tmp_path / "m.stl", f"solid s\n{tri}endsolid s\n".encode())
    else:
        writer = {"obj": obj_bytes, "off": off_bytes, "ply": ply_ascii_bytes}[fmt]
        data = writer(v, f.tolist())
        if fmt == "ply":
            head, body = data.split(b"end_header\n")
            data = head.replace(b"float", b"double") + b"end_header\n" + body.replace(b"1.0 0.0", value.encode() + b" 0.0", 1)
        else:
            data = data.replace(b"1.0 0.0", value.encode() + b" 0.0", 1)
        path = _write(tmp_path / f"m.{fmt}", data)
    one_line_error(path, r"beyond ±1e\+150")
    result = cli(path, tmp_path / "o.glb")
    assert result.exit_code == 1, result.output
    assert result.stderr.count("\n") == 1 and "internal error" not in result.stderr


@pytest.mark.parametrize("case", ["bound 1e39", "data 3e38", "data 1e30"])
def test_glb_extreme_float32_values_map_or_refuse_in_one_line(tmp_path, case):
    v, f, _ = sheet(4)
    if case == "bound 1e39":
        data = _glb_with_bound(v, f, 1e39)
    else:
        big = v.copy()
        big[0, 0] = float(case.split()[1])
        data = _glb([(big, f)])
    result = cli(_write(tmp_path / "m.glb", data), tmp_path / "o.glb")
    assert result.exit_code in (0, 1), result.output
    if result.exit_code == 1:
        assert result.stderr.startswith("hlle-uv: error:") and result.stderr.count("\n") == 1
    else:
        # A valid map (the mesh check may drop faces that the spike makes
        # zero-area at float precision).
        _, faces, corner_uv = hio.load_uv_mesh(tmp_path / "o.glb")
        assert len(faces) > 0 and np.isfinite(corner_uv).all()


def test_large_but_bounded_coordinates_make_a_map(tmp_path):
    v, f, _ = sheet(6)
    path = _write(tmp_path / "big.obj", obj_bytes(v * 1e140, f.tolist()))
    result = cli(path, tmp_path / "o.glb")
    assert result.exit_code in (0, 1), result.output
    assert "internal error" not in result.output


def test_glb_float_data_beyond_float32_is_refused(tmp_path):
    v, f, _ = sheet(3)
    data = bytearray(_glb([(v, f)]))
    # The position block follows the indices in the binary chunk.
    inf = np.float32(np.inf).tobytes()
    start = data.index(np.asarray(v, "<f4").tobytes())
    data[start:start + 4] = inf
    one_line_error(_write(tmp_path / "m.glb", bytes(data)), "NaN or infinite")


# ------------------------------------------------------------ 9. trimesh's own output


def test_missing_texture_file_in_ply_comment_is_silent(tmp_path, capfd):
    v, f, _ = sheet()
    data = ply_ascii_bytes(v, f.tolist(), comments=["TextureFile nowhere/missing.png"])
    path = _write(tmp_path / "t.ply", data)
    result = cli(path, tmp_path / "o.glb")
    assert result.exit_code == 0, result.output
    assert result.output == "" and result.stderr == ""
    captured = capfd.readouterr()
    assert "Traceback" not in captured.err + captured.out
    assert "missing.png" not in captured.err + captured.out


def test_glb_json_in_another_encoding_is_one_clear_line(tmp_path):
    v, f, _ = sheet(3)
    data = bytearray(_glb([(v, f)]))
    at = data.index(b'"asset"')
    data[at + 1] = 0xE9  # a latin-1 byte: not UTF-8
    error = one_line_error(_write(tmp_path / "e.glb", bytes(data)), "invalid JSON chunk")
    assert "charset_normalizer" not in str(error) and "No module" not in str(error)


def test_parser_messages_carry_no_numpy_reprs():
    assert hreading.clean_message("bad value np.str_('1,5') and np.float64(2.0)") == "bad value '1,5' and 2.0"


@pytest.mark.parametrize("data", [
    b"glTF" + struct.pack("<II", 2, 28) + struct.pack("<I4s", 8, b"JSON") + b'[1,2]   ',
    b"glTF" + struct.pack("<II", 2, 40) + struct.pack("<I4s", 20, b"JSON") + b'{"accessors": 5}     ',
])
def test_glb_json_of_the_wrong_shape(tmp_path, data):
    one_line_error(_write(tmp_path / "w.glb", data))


def test_no_file_is_read_beyond_the_size_stat_reports(tmp_path):
    """The read is sized once: a file of exactly the limit is read, one byte more is not."""
    v, f, _ = sheet(3)
    path = _write(tmp_path / "m.obj", obj_bytes(v, f.tolist()))
    size = path.stat().st_size
    original = hreading.MAX_FILE_BYTES
    try:
        hreading.MAX_FILE_BYTES = size
        assert hio.load_mesh(path).n_faces == len(f)
        hreading.MAX_FILE_BYTES = size - 1
        one_line_error(path, "file too large")
    finally:
        hreading.MAX_FILE_BYTES = original


def test_trimesh_logs_nothing_even_at_debug_level(tmp_path, caplog):
    """A GLB naming a missing image: trimesh logs a traceback at DEBUG; not for our loads."""
    v, f, _ = sheet(3)
    data = _glb([(v, f)])
    length = struct.unpack_from("<I", data, 12)[0]
    gltf = json.loads(data[20:20 + length])
    gltf["images"] = [{"uri": "missing.png"}]
    gltf["textures"] = [{"source": 0}]
    gltf["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
    gltf["meshes"][0]["primitives"][0]["material"] = 0
    text = json.dumps(gltf).encode()
    text += b" " * (-len(text) % 4)
    rest = data[20 + length:]
    data = (struct.pack("<4sII", b"glTF", 2, 20 + len(text) + len(rest))
            + struct.pack("<I4s", len(text), b"JSON") + text + rest)
    caplog.set_level(logging.DEBUG)
    mesh = hio.load_mesh(_write(tmp_path / "m.glb", data))
    assert mesh.n_faces == len(f)
    assert not [r for r in caplog.records if r.name.startswith("trimesh")]
    assert logging.getLogger("trimesh").level == logging.NOTSET


@pytest.mark.parametrize("target", ["fifo", "/dev/zero", "folder"])
@pytest.mark.parametrize("key", ["buffers", "images"])
def test_gltf_external_files_must_be_regular(tmp_path, target, key):
    """A .gltf whose buffer or image is a FIFO, a device or a folder: refused, not read."""
    v, f, _ = sheet(3)
    data = _glb([(v, f)])
    length = struct.unpack_from("<I", data, 12)[0]
    gltf = json.loads(data[20:20 + length])
    blob = data[20 + length + 8:]
    (tmp_path / "mesh.bin").write_bytes(blob)
    gltf["buffers"] = [{"uri": "mesh.bin", "byteLength": len(blob)}]
    if target == "fifo":
        os.mkfifo(tmp_path / "odd")
    elif target == "folder":
        (tmp_path / "odd").mkdir()
    else:
        (tmp_path / "odd").symlink_to(target)
    if key == "buffers":
        gltf["buffers"].append({"uri": "odd", "byteLength": 4})
    else:
        gltf["images"] = [{"uri": "odd"}]
    path = _write(tmp_path / "m.gltf", json.dumps(gltf).encode())
    start = time.monotonic()
    one_line_error(path, f"glTF {key[:-1]} 'odd' is a .*, not a regular file")
    assert time.monotonic() - start < 2.0


def test_gltf_with_an_external_buffer_loads(tmp_path):
    v, f, _ = sheet(3)
    data = _glb([(v, f)])
    length = struct.unpack_from("<I", data, 12)[0]
    gltf = json.loads(data[20:20 + length])
    blob = data[20 + length + 8:]
    (tmp_path / "mesh.bin").write_bytes(blob)
    gltf["buffers"] = [{"uri": "mesh.bin", "byteLength": len(blob)}]
    mesh = hio.load_mesh(_write(tmp_path / "m.gltf", json.dumps(gltf).encode()))
    assert mesh.n_faces == len(f)


@pytest.mark.parametrize("seed", range(12))
def test_random_simple_polygons_are_covered_exactly(tmp_path, seed):
    """Star-shaped polygons of random radii (simple, mostly non-convex), tilted."""
    rng = np.random.default_rng(seed)
    k = int(rng.integers(5, 300))
    angles = np.sort(rng.uniform(0, 2 * np.pi, k))
    radii = rng.uniform(0.2, 1.0, k)
    flat = np.column_stack([radii * np.cos(angles), radii * np.sin(angles), np.zeros(k)])
    area = 0.5 * np.sum(flat[:, 0] * np.roll(flat[:, 1], -1) - np.roll(flat[:, 0], -1) * flat[:, 1])
    rotation = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    mesh = hio.load_mesh(_write(tmp_path / "p.obj", obj_bytes(flat @ rotation.T, [list(range(k))])),
                         clean=False)
    assert mesh.n_faces == k - 2
    corners = mesh.vertices[mesh.faces]
    signed = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]) @ rotation[:, 2] / 2
    assert (signed > 0).all()
    assert signed.sum() == pytest.approx(area, rel=1e-9)
