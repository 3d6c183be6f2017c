"""What readers of hlle-uv's GLB see: exact positions far from the origin,
smooth normals, the Khronos validator's verdict, three.js's GLTFLoader, the
embedded texture, and metrics that describe the file as written."""

from __future__ import annotations

import functools
import json
import shutil
import struct
import subprocess

import numpy as np
import pytest
from conftest import REPO

import hlle_uv
import hlle_uv.formats as hio
from hlle_uv.app import compare
from hlle_uv.formats import output as hout
from hlle_uv.formats.texture import Texture, checker_texture
from hlle_uv.geometry import measures
from hlle_uv.metrics import uvmesh as uvstats

NODE_MODULES = REPO / ".ci" / "node" / "node_modules"
VALIDATOR_SCRIPT = REPO / ".ci" / "validate_gltf.mjs"
THREE_SCRIPT = REPO / "tests" / "integration" / "js" / "read_glb.mjs"
STRIP = REPO / "sample_meshes" / "strip_7holes.obj"

# Georeferenced offsets: a national grid (1e6 m) and UTM northings (5e6 m).
OFFSETS = [np.array([1e6, -1e6, 250.0]), np.array([4.5e5, 5e6, 1200.0])]


def sheet(nx=61, ny=31):
    """A gently curved open sheet, 1 m by 0.5 m, 3,600 faces."""
    x, y = np.meshgrid(np.linspace(0.0, 1.0, nx), np.linspace(0.0, 0.5, ny))
    vertices = np.column_stack([x.ravel(), y.ravel(), 0.1 * np.sin(2.0 * x.ravel())])
    i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1))
    a = (j * nx + i).ravel()
    faces = np.concatenate([np.column_stack([a, a + 1, a + nx + 1]),
                            np.column_stack([a, a + nx + 1, a + nx])])
    uv = np.column_stack([x.ravel(), 2.0 * y.ravel()]) * 0.9 + 0.05
    return vertices, faces, uv


def parse_glb(data):
    """(JSON, {attribute name: float64 array}, faces) of one of our GLBs."""
    json_len = struct.unpack_from("<I", data, 12)[0]
    gltf = json.loads(data[20:20 + json_len])
    binary = data[28 + json_len:]
    prim = gltf["meshes"][0]["primitives"][0]

    def accessor(index, dtype, width):
        acc = gltf["accessors"][index]
        view = gltf["bufferViews"][acc["bufferView"]]
        raw = binary[view["byteOffset"]:view["byteOffset"] + view["byteLength"]]
        return np.frombuffer(raw, dtype=dtype).reshape(acc["count"], width)

    widths = {"POSITION": 3, "NORMAL": 3, "TEXCOORD_0": 2}
    attributes = {name: accessor(k, "<f4", widths[name]).astype(np.float64)
                  for name, k in prim["attributes"].items()}
    faces = accessor(prim["indices"], "<u4", 1).reshape(-1, 3).astype(np.int64)
    return gltf, attributes, faces


def areas(vertices, faces):
    return measures.face_areas(np.asarray(vertices, np.float64), faces)


# ------------------------------------------------------------------ precision


@pytest.mark.parametrize("offset", OFFSETS, ids=["1e6", "5e6"])
def test_georeferenced_positions_survive_the_glb(tmp_path, offset):
    """Float32 offsets from a float64 translation: every position within
    1e-6 of the diagonal, no face collapsed, and the reader gives them back."""
    v, f, uv = sheet()
    v = v + offset
    diagonal = np.linalg.norm(v.max(axis=0) - v.min(axis=0))
    (path,) = hio.write_textured(tmp_path / "geo.glb", v, f, uv, checker_texture(squares=2, size=16))
    gltf, attributes, faces = parse_glb(path.read_bytes())
    translation = np.array(gltf["nodes"][0]["translation"], dtype=np.float64)
    written = attributes["POSITION"] + translation
    assert np.abs(written - v).max() <= 1e-6 * diagonal
    np.testing.assert_array_equal(faces, f)
    stored_areas = areas(attributes["POSITION"], faces)
    assert stored_areas.min() > 0.99 * areas(v - offset, f).min()
    # load_uv_mesh applies the translation in float64 (hlle-uv metrics, plot).
    vertices, faces_read, corner_uv = hio.load_uv_mesh(path)
    assert np.abs(vertices - v).max() <= 1e-6 * diagonal
    np.testing.assert_array_equal(faces_read, f)
    np.testing.assert_allclose(corner_uv, uv[f], atol=1e-7, rtol=0)


@pytest.mark.parametrize("offset", OFFSETS, ids=["1e6", "5e6"])
def test_georeferenced_obj_keeps_every_digit(tmp_path, offset):
    v, f, uv = sheet(11, 6)
    v = v + offset
    hio.write_textured(tmp_path / "geo.obj", v, f, uv, checker_texture(squares=2, size=16))
    vertices, faces, corner_uv = hio.load_uv_mesh(tmp_path / "geo.obj")
    np.testing.assert_array_equal(vertices, v)
    np.testing.assert_array_equal(faces, f)
    np.testing.assert_array_equal(corner_uv, uv[f])


def test_position_grid_is_exact_in_float32_and_float64():
    """Offsets are float32 numbers and offset + origin is exact: the file's
    numbers and what a reader computes from them are one set."""
    rng = np.random.default_rng(2)
    for scale, shift in ((1.0, 0.0), (1.0, 5e6), (1e-3, 1e6), (300.0, -7e5), (1e-9, 3.0)):
        v = rng.normal(size=(500, 3)) * scale + shift
        origin, offsets = hout._position_grid(v)
        np.testing.assert_array_equal(offsets.astype(np.float32).astype(np.float64), offsets)
        back = offsets + origin
        np.testing.assert_array_equal(back - origin, offsets)
        extent = np.abs(v.max(axis=0) - v.min(axis=0)).max()
        assert np.abs(back - v).max() <= 1.2e-7 * extent + 4 * np.spacing(abs(shift) + extent)


def test_node_transforms_are_applied_in_float64(tmp_path):
    """A glTF with a parent scale and rotation and a child matrix reads as
    trimesh's scene graph places it, the translation added in float64."""
    import trimesh

    v, f, uv = sheet(5, 4)
    pos = v.astype("<f4")
    tex = np.column_stack([uv[:, 0], 1.0 - uv[:, 1]]).astype("<f4")
    idx = f.astype("<u4")
    blob = idx.tobytes() + pos.tobytes() + tex.tobytes()
    angle = 0.3
    child = np.eye(4)
    child[:3, 3] = [2e6, -3e6, 10.0]
    gltf = {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
        "nodes": [{"children": [1], "scale": [2.0, 2.0, 2.0],
                   "rotation": [0.0, 0.0, float(np.sin(angle / 2)), float(np.cos(angle / 2))]},
                  {"mesh": 0, "matrix": child.T.reshape(-1).tolist()}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 1, "TEXCOORD_0": 2}, "indices": 0}]}],
        "accessors": [
            {"bufferView": 0, "componentType": 5125, "count": idx.size, "type": "SCALAR"},
            {"bufferView": 1, "componentType": 5126, "count": len(v), "type": "VEC3",
             "min": pos.min(0).tolist(), "max": pos.max(0).tolist()},
            {"bufferView": 2, "componentType": 5126, "count": len(v), "type": "VEC2"},
        ],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": idx.nbytes},
            {"buffer": 0, "byteOffset": idx.nbytes, "byteLength": pos.nbytes},
            {"buffer": 0, "byteOffset": idx.nbytes + pos.nbytes, "byteLength": tex.nbytes},
        ],
        "buffers": [{"byteLength": len(blob)}],
    }
    text = json.dumps(gltf).encode()
    text += b" " * (-len(text) % 4)
    data = struct.pack("<4sII", b"glTF", 2, 28 + len(text) + len(blob))
    data += struct.pack("<I4s", len(text), b"JSON") + text + struct.pack("<I4s", len(blob), b"BIN\x00") + blob
    path = tmp_path / "tree.glb"
    path.write_bytes(data)
    vertices, faces, corner_uv = hio.load_uv_mesh(path)
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    expected = 2.0 * (pos.astype(np.float64) + child[:3, 3]) @ rotation.T
    np.testing.assert_allclose(vertices, expected, rtol=0, atol=1e-8)
    np.testing.assert_array_equal(faces, f)
    np.testing.assert_allclose(corner_uv, uv[f], atol=1e-7, rtol=0)
    scene = trimesh.load(path, process=False, force="mesh")
    np.testing.assert_allclose(np.asarray(scene.vertices), expected, rtol=0, atol=1e-3)


@pytest.mark.parametrize("offset", OFFSETS, ids=["1e6", "5e6"])
def test_pipeline_loses_nothing_far_from_the_origin(offset):
    """Every stage works on differences of positions: the map of a mesh
    far from the origin is the map of the same (rounded) mesh moved to it."""
    mesh = hio.load_mesh(STRIP)
    far = mesh.vertices + offset
    near = far - offset  # exact: the same numbers, at the origin
    a = hlle_uv.unwrap(far, mesh.faces)
    b = hlle_uv.unwrap(near, mesh.faces)
    assert np.abs(a.uv - b.uv).max() <= 1e-9
    for name in ("stretch_l2", "stretch_linf", "conformal", "area", "uv_fill"):
        assert a.metrics[name] == pytest.approx(b.metrics[name], rel=1e-9, abs=1e-12), name


# ------------------------------------------------------------------ normals


def test_glb_normals_are_smooth_unit_and_outward(tmp_path):
    v, f, uv = sheet()
    (path,) = hio.write_textured(tmp_path / "n.glb", v + OFFSETS[1], f, uv,
                                 checker_texture(squares=2, size=16))
    _, attributes, _faces = parse_glb(path.read_bytes())
    normals = attributes["NORMAL"]
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-6)
    # Area-weighted averages of the faces around each vertex: the sheet's
    # analytic normal (-0.2 cos 2x, 0, 1) normalized, to the grid's accuracy.
    x = v[:, 0]
    exact = np.column_stack([-0.2 * np.cos(2.0 * x), np.zeros_like(x), np.ones_like(x)])
    exact /= np.linalg.norm(exact, axis=1)[:, None]
    assert np.min(np.sum(normals * exact, axis=1)) > 0.9999


def test_normals_of_degenerate_and_cancelling_vertices_are_unit():
    """A vertex whose only face has no area still gets a unit normal."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 2, 2], [2, 2, 2], [2, 2, 2]], float)
    f = np.array([[0, 1, 2], [3, 4, 5]])
    normals = hout._normals(v, f)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    np.testing.assert_allclose(normals[:3], [[0, 0, 1]] * 3)


def test_obj_normals(tmp_path):
    v, f, uv = sheet(7, 5)
    hio.write_textured(tmp_path / "n.obj", v, f, uv, checker_texture(squares=2, size=16))
    lines = (tmp_path / "n.obj").read_text().splitlines()
    vn = np.array([[float(t) for t in line.split()[1:]] for line in lines if line.startswith("vn ")])
    assert len(vn) == len(v)
    np.testing.assert_allclose(np.linalg.norm(vn, axis=1), 1.0, atol=1e-8)
    assert all(line.count("/") == 6 for line in lines if line.startswith("f "))


# ------------------------------------------------------------------ clients


def _node_package(name):
    return shutil.which("node") is not None and (NODE_MODULES / name).is_dir()


def _validate(path):
    run = subprocess.run(["node", str(VALIDATOR_SCRIPT), str(path)],
                         capture_output=True, text=True, timeout=120, check=False)
    return json.loads(run.stdout)


@pytest.mark.skipif(not _node_package("gltf-validator"), reason="node or gltf-validator not installed")
@pytest.mark.parametrize("offset", [np.zeros(3)] + OFFSETS, ids=["origin", "1e6", "5e6"])
def test_khronos_validator_reports_nothing(tmp_path, offset):
    """No error, warning, info or hint: exact bounds, unit normals, no
    degenerate triangle, even far from the origin."""
    v, f, uv = sheet()
    (path,) = hio.write_textured(tmp_path / "m.glb", v + offset, f, uv,
                                 checker_texture(squares=4, size=64))
    issues = _validate(path)["issues"]
    counts = {k: issues[k] for k in ("numErrors", "numWarnings", "numInfos", "numHints")}
    assert counts == {"numErrors": 0, "numWarnings": 0, "numInfos": 0, "numHints": 0}, \
        issues["messages"]


@pytest.mark.skipif(not _node_package("gltf-validator"), reason="node or gltf-validator not installed")
def test_an_atlas_glb_passes_the_khronos_validator(tmp_path):
    """Seams as split vertices: still no error, warning, info or hint."""
    import trimesh

    from hlle_uv.atlas import unwrap_atlas

    torus = trimesh.creation.torus(major_radius=2.0, minor_radius=0.7, major_sections=24,
                                   minor_sections=12)
    result = unwrap_atlas(np.asarray(torus.vertices), np.asarray(torus.faces), margin=0.02)
    assert result.metrics["seams"] > 0
    (path,) = hio.write_textured(tmp_path / "atlas.glb", result.mesh.vertices, result.mesh.faces,
                                 result.uv, checker_texture(squares=4, size=64))
    issues = _validate(path)["issues"]
    counts = {k: issues[k] for k in ("numErrors", "numWarnings", "numInfos", "numHints")}
    assert counts == {"numErrors": 0, "numWarnings": 0, "numInfos": 0, "numHints": 0}, \
        issues["messages"]


def _three(path):
    run = subprocess.run(["node", str(THREE_SCRIPT), str(NODE_MODULES / "three"), str(path)],
                         capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout)


@pytest.mark.skipif(not _node_package("three"), reason="node or three not installed")
def test_three_gltf_loader_reads_positions_normals_and_uvs(tmp_path):
    """three.js's GLTFLoader finds every attribute (with NORMAL it keeps
    smooth shading), the texture, and the georeferenced translation."""
    v, f, uv = sheet()
    offset = OFFSETS[1]
    (path,) = hio.write_textured(tmp_path / "m.glb", v + offset, f, uv,
                                 checker_texture(squares=4, size=64))
    seen = _three(path)
    translation = json.loads(path.read_bytes()[20:20 + struct.unpack_from("<I", path.read_bytes(), 12)[0]])[
        "nodes"][0]["translation"]
    assert seen["attributes"] == {"position": {"count": len(v), "itemSize": 3},
                                  "normal": {"count": len(v), "itemSize": 3},
                                  "uv": {"count": len(v), "itemSize": 2}}
    assert seen["index"] == 3 * len(f)
    assert seen["flatShading"] is False
    assert seen["map"] is True
    # three.js holds matrices in float32: the translation is there to its precision.
    np.testing.assert_allclose(seen["worldTranslation"], translation, rtol=1e-7)


@pytest.mark.skipif(not _node_package("three"), reason="node or three not installed")
def test_three_gltf_loader_reads_an_atlas(tmp_path):
    """Seams as split vertices: three.js reads one UV per split vertex, and the texture."""
    import trimesh

    from hlle_uv.atlas import unwrap_atlas

    torus = trimesh.creation.torus(major_radius=2.0, minor_radius=0.7, major_sections=24,
                                   minor_sections=12)
    result = unwrap_atlas(np.asarray(torus.vertices), np.asarray(torus.faces), margin=0.02)
    (path,) = hio.write_textured(tmp_path / "atlas.glb", result.mesh.vertices, result.mesh.faces,
                                 result.uv, checker_texture(squares=4, size=64))
    seen = _three(path)
    n = len(result.mesh.vertices)
    assert n > len(torus.vertices)  # seam vertices are split
    assert seen["attributes"]["uv"] == {"count": n, "itemSize": 2}
    assert seen["attributes"]["position"] == {"count": n, "itemSize": 3}
    assert seen["index"] == 3 * len(result.mesh.faces)
    assert seen["map"] is True


# ------------------------------------------------------------------ texture


@pytest.mark.parametrize("suffix", [".glb", ".obj"])
def test_read_uv_mesh_returns_the_embedded_texture(tmp_path, suffix):
    import io

    from PIL import Image

    buffer = io.BytesIO()
    Image.new("RGB", (48, 32), (200, 100, 50)).save(buffer, format="JPEG")
    texture = Texture(buffer.getvalue(), "image/jpeg", ".jpg", 48, 32)
    v, f, uv = sheet(7, 5)
    hio.write_textured(tmp_path / f"t{suffix}", v, f, uv, texture)
    read = hio.read_uv_mesh(tmp_path / f"t{suffix}")
    assert read.texture is not None
    assert read.texture.data == texture.data
    assert (read.texture.width, read.texture.height, read.texture.mime) == (48, 32, "image/jpeg")
    assert read.texture.aspect == 1.5
    np.testing.assert_array_equal(read.faces, f)


def test_read_uv_mesh_without_texture(tmp_path):
    v, f, uv = sheet(5, 4)
    path = tmp_path / "bare.obj"
    lines = [f"v {a!r} {b!r} {c!r}" for a, b, c in v.tolist()]
    lines += [f"vt {a!r} {b!r}" for a, b in uv.tolist()]
    lines += ["f " + " ".join(f"{i + 1}/{i + 1}" for i in face) for face in f.tolist()]
    path.write_text("\n".join(lines) + "\n")
    assert hio.read_uv_mesh(path).texture is None


# ------------------------------------------------------------------ metrics


def _stored_run(tmp_path, suffix, *, offset=np.zeros(3), aspect=1.0):  # noqa: B008 (read only)
    mesh = hio.load_mesh(STRIP)
    out = tmp_path / f"strip{suffix}"
    result = hlle_uv.unwrap(mesh.vertices + offset, mesh.faces, name=STRIP.name, aspect=aspect,
                            store=functools.partial(hio.store_output, out))
    hio.write_stored(out, result.stored, result.mesh.faces, checker_texture(squares=2, size=16))
    return result, out


@pytest.mark.parametrize("suffix, offset", [(".glb", np.zeros(3)), (".glb", OFFSETS[1]),
                                            (".obj", OFFSETS[0])], ids=["glb", "glb-5e6", "obj-1e6"])
def test_run_metrics_describe_the_written_file(tmp_path, suffix, offset):
    """The run's metrics, measured on the numbers the file stores, equal
    `hlle-uv metrics` of the file: compare finds no regression at its
    default tolerances."""
    result, out = _stored_run(tmp_path, suffix, offset=offset)
    read = hio.read_uv_mesh(out)
    np.testing.assert_array_equal(read.vertices, result.stored.vertices)
    np.testing.assert_array_equal(read.corner_uv, result.stored.uv[read.faces])
    measured = uvstats.uv_mesh_metrics(read.vertices, read.faces, read.corner_uv,
                                       name=STRIP.name, aspect=read.texture.aspect)
    for name in compare.DIRECTIONS:
        assert measured[name] == result.metrics[name], name
    base = [compare.Entry(STRIP.name, result.metrics)]
    rows = compare.compare(base, [compare.Entry(STRIP.name, measured)],
                           rtol=compare.DEFAULT_RTOL, atol=compare.DEFAULT_ATOL, single=True)
    assert not any(r.regressed for r in rows)
    # The stored numbers stay close to the run's own float64 map.
    diagonal = np.linalg.norm(np.ptp(result.mesh.vertices, axis=0))
    assert np.abs(result.stored.vertices - result.mesh.vertices).max() <= 1e-6 * diagonal
    assert np.abs(result.stored.uv - result.uv).max() <= 1e-7


def test_store_output_is_what_write_stored_writes(tmp_path):
    v, f, uv = sheet()
    stored = hio.store_output("x.glb", v + OFFSETS[0], uv)
    hio.write_stored(tmp_path / "x.glb", stored, f, checker_texture(squares=2, size=16))
    _, attributes, _ = parse_glb((tmp_path / "x.glb").read_bytes())
    np.testing.assert_array_equal(attributes["POSITION"], stored.offsets)
    np.testing.assert_array_equal(attributes["TEXCOORD_0"], stored.texcoords)
    # The read-back numbers store as themselves: writing them again changes nothing.
    again = hio.store_output("x.glb", stored.vertices, stored.uv)
    np.testing.assert_array_equal(again.vertices, stored.vertices)
    np.testing.assert_array_equal(again.uv, stored.uv)


# ------------------------------------------------------------------ texel aspect


def texel_side_ratio(vertices, faces, uv, width, height):
    """Area-weighted mean over faces of |surface length of a texel's u side| /
    |surface length of its v side|, from each face's Jacobian in pixels."""
    pixels = uv * np.array([width, height], dtype=np.float64)
    p = pixels[faces]
    x = vertices[faces]
    jac = np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]], axis=1)   # (m, 2, 2) pixel edges
    edges = np.stack([x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]], axis=1)  # (m, 2, 3) surface edges
    # A pixel step d is d @ inv(jac) in edge coordinates, d @ inv(jac) @ edges on the surface.
    sides = np.linalg.inv(jac) @ edges
    ratio = np.linalg.norm(sides[:, 0], axis=1) / np.linalg.norm(sides[:, 1], axis=1)
    weights = areas(vertices, faces)
    return float(np.sum(weights * ratio) / weights.sum())


@pytest.mark.parametrize("width, height", [(1024, 512), (384, 512)])
def test_texels_are_square_on_the_surface(width, height):
    """A 2:1 (or 3:4) texture: v is scaled by the aspect, so a texel covers
    a square of the strip; distortion is measured in texel space."""
    mesh = hio.load_mesh(STRIP)
    aspect = width / height
    result = hlle_uv.unwrap(mesh.vertices, mesh.faces, aspect=aspect)
    ratio = texel_side_ratio(result.mesh.vertices, result.mesh.faces, result.uv, width, height)
    assert abs(ratio - 1.0) < 0.01
    square = hlle_uv.unwrap(mesh.vertices, mesh.faces)
    # Unaware of the aspect, a texel's u side is 1/aspect of its v side.
    squeezed = texel_side_ratio(square.mesh.vertices, square.mesh.faces, square.uv, width, height)
    assert abs(squeezed * aspect - 1.0) < 0.01
    m = result.metrics
    assert m["texture_aspect"] == aspect
    assert m["stretch_l2"] == pytest.approx(square.metrics["stretch_l2"], rel=1e-6)
    assert m["flipped"] == 0
    # hlle-uv metrics of the map, told the file's aspect, measures the same.
    measured = uvstats.uv_mesh_metrics(result.mesh.vertices, result.mesh.faces,
                                       result.uv[result.mesh.faces], aspect=aspect)
    assert measured["stretch_l2"] == m["stretch_l2"]
    assert result.uv.min() >= 0.02 - 1e-12 and result.uv.max() <= 0.98 + 1e-12
    # The long side of the strip lies along the image's long side.
    extent = np.ptp(result.uv, axis=0) * np.array([width, height])
    assert (extent[0] > extent[1]) == (width > height)


# ------------------------------------------------------------------ welding


def test_weld_merges_seam_copies_but_not_pinches():
    """Copies of a vertex split at a UV seam share edges once merged and are
    welded; distinct vertices that only touch stay distinct (beetle_20k has
    two such pairs, and hlle-uv metrics of its map counted 2 vertices fewer
    and no boundary)."""
    v, f, _ = sheet(4, 3)  # 12 vertices, rows of 4
    # Split along the column x = 1/3: faces right of it use copies.
    column = np.flatnonzero(np.isclose(v[:, 0], 1.0 / 3.0))
    copies = {int(c): len(v) + k for k, c in enumerate(column)}
    right = v[f].mean(axis=1)[:, 0] > 1.0 / 3.0
    split = f.copy()
    for old, new in copies.items():
        split[right] = np.where(split[right] == old, new, split[right])
    vertices = np.concatenate([v, v[column]])
    wv, wf = uvstats.weld(vertices, split)
    np.testing.assert_array_equal(wv, v)
    np.testing.assert_array_equal(wf, f)
    # Two triangles touching at one point through two vertices: kept apart.
    pinch = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 0], [-1, 0, 0], [0, -1, 0]], float)
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    wv, wf = uvstats.weld(pinch, faces)
    np.testing.assert_array_equal(wv, pinch)
    np.testing.assert_array_equal(wf, faces)


def test_corrupt_gltf_is_one_line(tmp_path):
    """A node cycle and an accessor past its buffer are input errors."""
    from hlle_uv.errors import InputError

    v, f, uv = sheet(4, 3)
    (path,) = hio.write_textured(tmp_path / "ok.glb", v, f, uv, checker_texture(squares=2, size=16))
    data = path.read_bytes()
    json_len = struct.unpack_from("<I", data, 12)[0]
    gltf = json.loads(data[20:20 + json_len])

    def rewrite(name, change):
        doc = json.loads(json.dumps(gltf))
        change(doc)
        text = json.dumps(doc, separators=(",", ":")).encode()
        text += b" " * (-len(text) % 4)
        binary = data[20 + json_len:]
        out = struct.pack("<4sII", b"glTF", 2, 20 + len(text) + len(binary))
        out += struct.pack("<I4s", len(text), b"JSON") + text + binary
        (tmp_path / name).write_bytes(out)
        return tmp_path / name

    cycle = rewrite("cycle.glb", lambda d: d["nodes"][0].update(children=[0]))
    past = rewrite("past.glb", lambda d: d["accessors"][1].update(count=10 ** 6))
    for bad, pattern in ((cycle, "not a tree"), (past, "runs past")):
        with pytest.raises(InputError, match=pattern) as info:
            hio.load_uv_mesh(bad)
        assert "\n" not in str(info.value)


@pytest.mark.parametrize("texture", [None, (512, 384)], ids=["checker", "512x384"])
def test_cli_run_metrics_match_hlle_uv_metrics_of_the_glb(tmp_path, texture):
    from click.testing import CliRunner
    from PIL import Image

    from hlle_uv.cli import main

    mesh = hio.load_mesh(STRIP)
    source = tmp_path / "geo.obj"
    far = mesh.vertices + OFFSETS[1]
    source.write_text("".join(f"v {a!r} {b!r} {c!r}\n" for a, b, c in far.tolist())
                      + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in mesh.faces.tolist()))
    args = [str(source), "-o", str(tmp_path / "geo.glb"), "--metrics", str(tmp_path / "run.json"),
            "-q"]
    if texture is not None:
        Image.new("RGB", texture, (90, 160, 60)).save(tmp_path / "tex.png")
        args += ["--texture", str(tmp_path / "tex.png")]
    runner = CliRunner()
    assert runner.invoke(main, args).exit_code == 0
    assert runner.invoke(main, ["metrics", str(tmp_path / "geo.glb"), "-o",
                                str(tmp_path / "m.json")]).exit_code == 0
    compared = runner.invoke(main, ["compare", str(tmp_path / "run.json"), str(tmp_path / "m.json")])
    assert compared.exit_code == 0, compared.output
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["texture_aspect"] == (1.0 if texture is None else 512 / 384)
    assert runner.invoke(main, ["plot", str(tmp_path / "geo.glb"), "--uv-plot",
                                str(tmp_path / "uv.png"), "-q"]).exit_code == 0
    if texture is not None:
        with Image.open(tmp_path / "uv.png") as picture:
            assert (90, 160, 60) in {c for _, c in picture.convert("RGB").getcolors(1 << 20)}
