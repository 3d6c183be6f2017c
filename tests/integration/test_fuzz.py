"""Seeded mutations of small valid meshes through the whole command.

Every mutated file (byte flips, truncations, inserted junk, duplicated or
deleted lines, huge numbers, NaN/inf, index shuffles, header edits) of an
OBJ, ASCII and binary PLY, ASCII and binary STL, OFF and GLB seed is run
in-process through ``hlle-uv IN -o OUT -q``, which must either write a
valid map (exit 0, only the documented output in the folder) or refuse
in exactly one ``hlle-uv: error:`` line (exit 1, nothing written): never
a traceback, an internal error or an escaping exception.

The cases are fixed (seed = case number), so a failure names the case to
rerun: ``pytest tests/integration/test_fuzz.py -k 'case_0123'`` or
:func:`mutated` (format, case) for the bytes.
"""

from __future__ import annotations

import json
import re
import struct

import numpy as np
import pytest
from click.testing import CliRunner

from hlle_uv.cli import main
from hlle_uv.formats import load_uv_mesh

FORMATS = ("obj", "ply", "ply-binary", "stl", "stl-binary", "off", "glb")
CASES_PER_FORMAT = 150  # 1,050 cases
# Every so many cases run the default refinement instead of --refine none.
DEFAULT_REFINE_EVERY = 20


def _sheet(n=6):
    """The seed surface: an n x n grid sheet, gently curved (open, one component)."""
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    vertices = np.column_stack([x.ravel(), y.ravel(), 0.15 * np.sin(3 * x.ravel()) * y.ravel()])
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
    a = (j * n + i).ravel()
    quads = np.column_stack([a, a + 1, a + n + 1, a + n])
    faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    return vertices, faces, quads


def _seed(fmt: str) -> bytes:
    v, f, quads = _sheet()
    if fmt == "obj":
        # Quads and triangles, with texture coordinates and a comment.
        lines = ["# fuzz seed", *(f"v {x!r} {y!r} {z!r}" for x, y, z in v.tolist()),
                 *(f"vt {x!r} {y!r}" for x, y, _ in v.tolist())]
        lines += [f"f {a + 1}/{a + 1} {b + 1}/{b + 1} {c + 1}/{c + 1} {d + 1}/{d + 1}"
                  for a, b, c, d in quads[:12].tolist()]
        lines += ["f " + " ".join(str(i + 1) for i in t) for t in f[np.r_[12:25, 37:50]].tolist()]
        return ("\n".join(lines) + "\n").encode()
    if fmt == "off":
        lines = ["OFF", f"{len(v)} {len(quads[:12]) + 26} 0", *(f"{x!r} {y!r} {z!r}" for x, y, z in v.tolist())]
        lines += ["4 " + " ".join(map(str, q)) for q in quads[:12].tolist()]
        lines += ["3 " + " ".join(map(str, t)) for t in f[np.r_[12:25, 37:50]].tolist()]
        return ("\n".join(lines) + "\n").encode()
    if fmt == "ply":
        head = ["ply", "format ascii 1.0", "comment fuzz seed", f"element vertex {len(v)}",
                "property float x", "property float y", "property float z",
                f"element face {len(f)}", "property list uchar int vertex_indices", "end_header"]
        body = [f"{x:.6f} {y:.6f} {z:.6f}" for x, y, z in v.tolist()]
        body += ["3 " + " ".join(map(str, t)) for t in f.tolist()]
        return ("\n".join(head + body) + "\n").encode()
    if fmt == "ply-binary":
        head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\nproperty float x\n"
                f"property float y\nproperty float z\nelement face {len(f)}\n"
                "property list uchar int vertex_indices\nend_header\n").encode()
        faces = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", 3)])
        faces["n"], faces["i"] = 3, f
        return head + v.astype("<f4").tobytes() + faces.tobytes()
    if fmt == "stl":
        lines = ["solid seed"]
        for t in f.tolist():
            lines += ["facet normal 0 0 1", "outer loop", *(f"vertex {x!r} {y!r} {z!r}" for x, y, z in v[t].tolist()),
                      "endloop", "endfacet"]
        return ("\n".join(lines + ["endsolid seed"]) + "\n").encode()
    if fmt == "stl-binary":
        records = np.zeros(len(f), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
        records["v"] = v[f]
        return b"seed".ljust(80, b" ") + struct.pack("<I", len(f)) + records.tobytes()
    if fmt == "glb":
        # Two primitives (left and right halves) sharing the middle column.
        blob, views, accessors, meshes = b"", [], [], []
        centre = v[f].mean(axis=1)[:, 0]
        for half in (f[centre < 0.5], f[centre >= 0.5]):
            used, local = np.unique(half, return_inverse=True)
            pos, idx = v[used].astype("<f4"), local.reshape(-1, 3).astype("<u2")
            for array, target in ((idx, 34963), (pos, 34962)):
                views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": array.nbytes, "target": target})
                blob += array.tobytes()
                blob += b"\0" * (-len(blob) % 4)
            accessors.append({"bufferView": len(views) - 2, "componentType": 5123, "count": idx.size,
                              "type": "SCALAR"})
            accessors.append({"bufferView": len(views) - 1, "componentType": 5126, "count": len(pos),
                              "type": "VEC3", "min": pos.min(0).tolist(), "max": pos.max(0).tolist()})
            meshes.append({"primitives": [{"attributes": {"POSITION": len(accessors) - 1},
                                           "indices": len(accessors) - 2, "mode": 4}]})
        gltf = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0, 1]}],
                "nodes": [{"mesh": 0}, {"mesh": 1, "translation": [0, 0, 0]}], "meshes": meshes,
                "accessors": accessors, "bufferViews": views, "buffers": [{"byteLength": len(blob)}]}
        text = json.dumps(gltf).encode()
        text += b" " * (-len(text) % 4)
        total = 12 + 8 + len(text) + 8 + len(blob)
        return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(text), b"JSON")
                + text + struct.pack("<I4s", len(blob), b"BIN\0") + blob)
    raise ValueError(fmt)


SEEDS = {fmt: _seed(fmt) for fmt in FORMATS}
SUFFIX = {fmt: "." + fmt.split("-")[0] for fmt in FORMATS}
TEXT = {"obj", "ply", "stl", "off"}

_NUMBER = re.compile(rb"(?<![\w.+-])[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?(?![\w.])")
HUGE = [b"1e400", b"-1e400", b"1e308", b"-1e200", b"1e151", b"9" * 500, b"1" * 5000,
        b"18446744073709551616", b"9223372036854775808", b"-9223372036854775809",
        b"0." + b"0" * 390 + b"1", b"1e-400"]
SPECIAL = [b"nan", b"NaN", b"inf", b"-inf", b"Infinity", b"1e", b"--1", b"0x10", b"1,5", b"1_0", b"."]
JUNK = [b"\x00", b"\xff\xfe", b"\xef\xbb\xbf", b"\r", b"\\\n", b"#", b"f", b"f 1 2", b"f 1 2 3 4 5 6 7",
        b"v", b"vt 0 0", b"element face 3\n", b"property list uchar int vertex_indices\n",
        b"end_header\n", b"solid", b"endloop", b"vertex 1 2 3\n", b"\x1b[2J", "é€".encode()]


def _mutate_numbers(data: bytes, rng, replace) -> bytes:
    numbers = list(_NUMBER.finditer(data))
    if not numbers:
        return data
    for _ in range(int(rng.integers(1, 4))):
        m = numbers[int(rng.integers(len(numbers)))]
        data = data[:m.start()] + replace(m.group()) + data[m.end():]
        numbers = list(_NUMBER.finditer(data))
        if not numbers:
            break
    return data


def _lines(data: bytes, rng, kind: str) -> bytes:
    lines = data.split(b"\n")
    if len(lines) < 2:
        return data
    k = int(rng.integers(len(lines)))
    if kind == "duplicate":
        lines.insert(int(rng.integers(len(lines))), lines[k])
    elif kind == "delete":
        del lines[k]
    else:  # swap two lines
        j = int(rng.integers(len(lines)))
        lines[k], lines[j] = lines[j], lines[k]
    return b"\n".join(lines)


def _header_edit(fmt: str, data: bytes, rng) -> bytes:
    """Change a declared count or size to a nearby, zero, huge or negative value."""
    choices = [0, 1, 2, -1, 3, 65535, 2 ** 31, 2 ** 32 + 3, 4_000_000_000, 10 ** 20]

    def shifted(value):
        pick = choices + [value + int(rng.integers(-3, 4)), value * 2]
        return pick[int(rng.integers(len(pick)))]

    if fmt in ("ply", "ply-binary"):
        counts = list(re.finditer(rb"element (\w+) (\d+)", data))
        m = counts[int(rng.integers(len(counts)))]
        edit = rng.integers(4)
        if edit == 0:
            return data[:m.start(2)] + str(shifted(int(m.group(2)))).encode() + data[m.end(2):]
        if edit == 1:
            types = [b"char", b"uchar", b"short", b"int", b"uint", b"float", b"double", b"int64", b"list"]
            props = list(re.finditer(rb"property (?:list )?(\w+)", data))
            p = props[int(rng.integers(len(props)))]
            return data[:p.start(1)] + types[int(rng.integers(len(types)))] + data[p.end(1):]
        if edit == 2:
            formats = [b"ascii", b"binary_little_endian", b"binary_big_endian", b"binary"]
            return re.sub(rb"format \w+", b"format " + formats[int(rng.integers(len(formats)))], data, count=1)
        return data.replace(b"vertex_indices", [b"vertex_index", b"texcoord", b"x"][int(rng.integers(3))], 1)
    if fmt == "off":
        m = re.search(rb"\n(\d+) (\d+) (\d+)", data)
        g = int(rng.integers(1, 4))
        head = [b"OFF", b"COFF", b"NOFF", b"4OFF", b"nOFF", b"OFF BINARY", b"STOFF", b"off"]
        if rng.random() < 0.3:
            return head[int(rng.integers(len(head)))] + data[3:]
        return data[:m.start(g)] + str(shifted(int(m.group(g)))).encode() + data[m.end(g):]
    if fmt == "stl-binary":
        (n,) = struct.unpack_from("<I", data, 80)
        return data[:80] + struct.pack("<I", shifted(n) % 2 ** 32) + data[84:]
    if fmt == "stl":
        return data.replace(b"solid", [b"solid ", b"SOLID", b"soli", b"solidity"][int(rng.integers(4))], 1)
    if fmt == "obj":
        return _mutate_numbers(data, rng, lambda w: str(shifted(int(float(w)))).encode())
    # GLB: edit a number in the JSON chunk (counts, offsets, lengths, types), keep it parseable.
    try:
        (length,) = struct.unpack_from("<I", data, 12)
        gltf = json.loads(data[20:20 + length])
        gltf["accessors"][0], gltf["bufferViews"][0], gltf["nodes"][1]
        gltf["meshes"][0]["primitives"][0]
    except Exception:  # noqa: BLE001 -- an earlier mutation broke it: flip a byte instead
        return _apply("flip", fmt, data, rng)
    accessor = gltf["accessors"][int(rng.integers(len(gltf["accessors"])))]
    view = gltf["bufferViews"][int(rng.integers(len(gltf["bufferViews"])))]
    edit = int(rng.integers(9))
    if edit == 0:
        accessor["count"] = shifted(accessor["count"])
    elif edit == 1:
        accessor["componentType"] = [5120, 5121, 5122, 5123, 5125, 5126, 0, 99999][int(rng.integers(8))]
    elif edit == 2:
        accessor["type"] = ["SCALAR", "VEC2", "VEC3", "VEC4", "MAT4", "bogus"][int(rng.integers(6))]
    elif edit == 3:
        view["byteOffset"] = shifted(view.get("byteOffset", 0))
    elif edit == 4:
        view["byteLength"] = shifted(view["byteLength"])
    elif edit == 5:
        accessor["min"] = [1e39, -1e39, 0.0] if rng.random() < 0.5 else [float("1e308")] * 3
    elif edit == 6:
        gltf["meshes"][0]["primitives"][0]["mode"] = int(rng.integers(0, 8))
    elif edit == 7:
        gltf["nodes"][1]["translation"] = [1e30, float(rng.normal()), 0.0]
    else:
        view["byteStride"] = shifted(12)
    text = json.dumps(gltf).encode()
    text += b" " * (-len(text) % 4)
    rest = data[20 + length:]
    return (struct.pack("<4sII", b"glTF", 2, 20 + len(text) + len(rest))
            + struct.pack("<I4s", len(text), b"JSON") + text + rest)


def _shuffle_indices(fmt: str, data: bytes, rng) -> bytes:
    """Change or permute face indices (out of range, negative, repeated)."""
    _v, _f, _ = _sheet()
    if fmt in ("ply-binary", "stl-binary", "glb"):
        # Overwrite a few aligned 4-byte or 2-byte words in the data with index-like values.
        out = bytearray(data)
        start = data.find(b"end_header\n") + 11 if fmt == "ply-binary" else (84 if fmt == "stl-binary" else 20)
        for _ in range(int(rng.integers(1, 4))):
            at = int(rng.integers(start, max(start + 1, len(out) - 4)))
            value = [0, 1, 35, 36, 255, 65535, 2 ** 31 - 1, 2 ** 32 - 1][int(rng.integers(8))]
            out[at:at + 4] = struct.pack("<I", value)
        return bytes(out)
    lines = data.split(b"\n")
    face_rows = [k for k, line in enumerate(lines)
                 if line.startswith(b"f ") or (fmt in ("off", "ply") and re.match(rb"^[34] \d", line))]
    if not face_rows:
        return data
    for _ in range(int(rng.integers(1, 4))):
        k = face_rows[int(rng.integers(len(face_rows)))]
        words = lines[k].split()
        choice = rng.integers(4)
        if choice == 0:
            words[1:] = [words[i] for i in rng.permutation(range(1, len(words)))]
        elif choice == 1:
            words[int(rng.integers(1, len(words)))] = str(int(rng.choice([0, -1, -40, 36, 37, 10 ** 6]))).encode()
        elif choice == 2:
            words[int(rng.integers(1, len(words)))] = words[1]
        else:
            words.append(str(int(rng.integers(0, 36))).encode())
            if fmt in ("off", "ply"):
                words[0] = str(len(words) - 1).encode()
        lines[k] = b" ".join(words)
    return b"\n".join(lines)


MUTATIONS = ("flip", "truncate", "insert", "duplicate", "delete", "swap", "huge", "special",
             "indices", "header", "combo")


def mutated(fmt: str, case: int) -> tuple[str, bytes]:
    """The mutation and the bytes of fuzz case ``case`` of format ``fmt``."""
    rng = np.random.default_rng([case, FORMATS.index(fmt)])
    data = SEEDS[fmt]
    kind = MUTATIONS[case % len(MUTATIONS)]
    kinds = [MUTATIONS[int(rng.integers(len(MUTATIONS) - 1))] for _ in range(3)] if kind == "combo" else [kind]
    for kind_now in kinds:
        data = _apply(kind_now, fmt, data, rng)
    return "+".join(kinds), data


def _apply(kind: str, fmt: str, data: bytes, rng) -> bytes:
    if not data:
        return data
    if kind == "flip":
        out = bytearray(data)
        for _ in range(int(rng.integers(1, 6))):
            at = int(rng.integers(len(out)))
            out[at] ^= int(rng.integers(1, 256))
        return bytes(out)
    if kind == "truncate":
        return data[:int(rng.integers(len(data)))]
    if kind == "insert":
        junk = JUNK[int(rng.integers(len(JUNK)))] if rng.random() < 0.7 else rng.bytes(int(rng.integers(1, 40)))
        at = int(rng.integers(len(data) + 1))
        return data[:at] + junk + data[at:]
    if kind in ("duplicate", "delete", "swap"):
        if fmt in TEXT or fmt == "ply-binary":
            return _lines(data, rng, kind)
        # Binary: the same on a 50- or 4-byte block.
        size = 50 if fmt == "stl-binary" else 4
        at = int(rng.integers(0, max(1, len(data) - size)))
        block = data[at:at + size]
        return data[:at] + block + data[at:] if kind == "duplicate" else data[:at] + data[at + size:]
    if kind == "huge":
        if fmt in TEXT:
            return _mutate_numbers(data, rng, lambda w: HUGE[int(rng.integers(len(HUGE)))])
        return _float_words(fmt, data, rng, [3.0e38, -3.4e38, 1e30, 1e-45, 65504.0])
    if kind == "special":
        if fmt in TEXT:
            return _mutate_numbers(data, rng, lambda w: SPECIAL[int(rng.integers(len(SPECIAL)))])
        return _float_words(fmt, data, rng, [float("nan"), float("inf"), float("-inf")])
    if kind == "indices":
        return _shuffle_indices(fmt, data, rng)
    return _header_edit(fmt, data, rng)


def _float_words(fmt: str, data: bytes, rng, values) -> bytes:
    """Overwrite float32 words of a binary file's coordinates with ``values``."""
    out = bytearray(data)
    if fmt == "ply-binary":
        start = data.find(b"end_header\n") + 11
        slots = [start + 4 * k for k in range(36 * 3)]
    elif fmt == "stl-binary":
        slots = [84 + 50 * t + 12 + 4 * k for t in range(50) for k in range(9)]
    else:
        try:
            (length,) = struct.unpack_from("<I", data, 12)
            gltf = json.loads(data[20:20 + length])
        except Exception:  # noqa: BLE001 -- an earlier mutation broke it: flip a byte instead
            return _apply("flip", fmt, data, rng)
        base = 20 + length + 8
        slots = []
        for accessor in gltf["accessors"]:
            if accessor["componentType"] == 5126:
                view = gltf["bufferViews"][accessor["bufferView"]]
                slots += [base + view["byteOffset"] + 4 * k for k in range(3 * accessor["count"])]
    for _ in range(int(rng.integers(1, 4))):
        at = slots[int(rng.integers(len(slots)))]
        out[at:at + 4] = struct.pack("<f", values[int(rng.integers(len(values)))])
    return bytes(out)


CASES = [(fmt, case) for fmt in FORMATS for case in range(CASES_PER_FORMAT)]


@pytest.fixture(scope="module")
def runner():
    return CliRunner()


def _check_case(runner, tmp_path, fmt, case):
    kind, data = mutated(fmt, case)
    source = tmp_path / "in"
    source.mkdir()
    path = source / f"case{SUFFIX[fmt]}"
    path.write_bytes(data)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    out = out_dir / "map.glb"
    args = [str(path), "-o", str(out), "-q", "--texture-size", "16"]
    if case % DEFAULT_REFINE_EVERY:
        args += ["--refine", "none"]
    where = f"fuzz case {fmt} {case} ({kind}; reproduce: tests/integration/test_fuzz.py mutated({fmt!r}, {case}))"
    result = runner.invoke(main, args)
    assert result.exception is None or isinstance(result.exception, SystemExit), (
        f"{where}: exception escaped: {result.exception!r}")
    stderr = result.stderr
    assert "Traceback" not in stderr + result.stdout, f"{where}: traceback:\n{stderr}"
    assert "internal error" not in stderr, f"{where}: {stderr.strip()}"
    written = sorted(p.name for p in out_dir.iterdir())
    if result.exit_code in (0, 3):
        # 3: a map that folds (flipped triangles, crossing boundary) is
        # written and reported as over the default gates, in one line.
        assert written == ["map.glb"], f"{where}: wrote {written}"
        vertices, faces, corner_uv = load_uv_mesh(out)
        assert len(faces) and np.isfinite(vertices).all() and np.isfinite(corner_uv).all(), where
        if result.exit_code == 3:
            # Repair notes (warnings, shown under -q) may come first.
            lines = stderr.splitlines()
            assert lines and lines[-1].startswith("hlle-uv: gate:"), f"{where}: {stderr!r}"
            assert all(line.startswith("hlle-uv: ") and ": error:" not in line
                       for line in lines), f"{where}: {stderr!r}"
    else:
        assert result.exit_code == 1, f"{where}: exit {result.exit_code}: {stderr.strip()}"
        lines = stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith("hlle-uv: error:"), f"{where}: stderr {stderr!r}"
        assert written == [], f"{where}: left {written}"
    assert not [p for p in source.iterdir() if p.name != path.name], where


@pytest.mark.parametrize("fmt, case", CASES, ids=[f"{fmt}-case_{case:04d}" for fmt, case in CASES])
def test_fuzz_case(runner, tmp_path, fmt, case):
    _check_case(runner, tmp_path, fmt, case)


def test_seeds_are_valid_maps(runner, tmp_path):
    """Every seed itself maps (so the mutations start from a good file)."""
    for fmt in FORMATS:
        folder = tmp_path / fmt
        folder.mkdir()
        path = folder / f"seed{SUFFIX[fmt]}"
        path.write_bytes(SEEDS[fmt])
        result = runner.invoke(main, [str(path), "-o", str(folder / "map.glb"), "-q", "--refine", "none"])
        assert result.exit_code == 0, (fmt, result.stderr)


def test_cases_are_reproducible():
    assert mutated("obj", 7) == mutated("obj", 7)
    assert mutated("glb", 3) != mutated("glb", 4)
