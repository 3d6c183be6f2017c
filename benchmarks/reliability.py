"""Hostile and unusual inputs, run through the installed ``hlle-uv`` as users run it.

Each case builds its files in an empty folder, runs one command under
``/usr/bin/time -v`` and records the exit code, the stderr lines, the wall
time, the peak RSS and whether every file that was there before is
byte-identical afterwards (and nothing else but the documented outputs
appeared).  Writes ``benchmarks/results/reliability.json`` and prints a
Markdown table.

    python benchmarks/reliability.py [--only NAME ...]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
STRIP = REPO / "sample_meshes" / "strip_7holes.obj"


def _script():
    beside = Path(sys.executable).with_name("hlle-uv")
    return str(beside) if beside.exists() else shutil.which("hlle-uv")


def _obj(path, vertices, faces, prefix=b""):
    text = "".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in np.asarray(vertices).tolist())
    text += "".join("f " + " ".join(str(i + 1) for i in f) + "\n" for f in faces)
    path.write_bytes(prefix + text.encode())
    return path


def _grid(nx, ny):
    xs, ys = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float))
    v = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(nx * ny)])
    f = []
    for j in range(ny - 1):
        for i in range(nx - 1):
            a = j * nx + i
            f += [[a, a + 1, a + nx + 1], [a, a + nx + 1, a + nx]]
    return v, np.array(f)


def _strip_mesh():
    from hlle_uv import formats as io

    mesh = io.load_mesh(STRIP)
    return mesh.vertices, mesh.faces


# ----------------------------------------------------------------- the cases
# Each returns (args, expected exit codes, files the command may add).

def case_fifo(d):
    os.mkfifo(d / "pipe.obj")
    return ["pipe.obj", "-o", "o.glb"], {1}, set()


def case_dev_zero_link(d):
    (d / "zero.obj").symlink_to("/dev/zero")
    return ["zero.obj", "-o", "o.glb"], {1}, set()


def case_directory_input(d):
    # A folder is a batch's input: with -o (one file's option) a usage error.
    (d / "dir.obj").mkdir()
    return ["dir.obj", "-o", "o.glb"], {2}, set()


def case_directory_plot_mesh(d):
    (d / "dir.glb").mkdir()
    return ["plot", "dir.glb"], {1}, set()


def case_directory_texture(d):
    shutil.copy(STRIP, d / "s.obj")
    (d / "tex").mkdir()
    return ["s.obj", "--texture", "tex", "-o", "o.glb"], {1}, set()


def case_zero_file_600mb(d):
    with open(d / "zeros.obj", "wb") as f:
        f.truncate(600 << 20)
    return ["zeros.obj", "-o", "o.glb"], {1}, set()


def case_token_bomb(d):
    v, f = _grid(4, 4)
    text = _obj(d / "t.obj", v, f).read_text()
    (d / "t.obj").write_text(text.replace("v 0.0 0.0 0.0", "v " + "9" * 300_000 + " 0 0", 1))
    return ["t.obj", "-o", "o.glb"], {1}, set()


def case_texture_bomb(d):
    from PIL import Image

    shutil.copy(STRIP, d / "s.obj")
    Image.new("RGB", (12000, 12000), (120, 130, 140)).save(d / "big.png")
    return (["s.obj", "--texture", "big.png", "--uv-plot", "u.png", "--preview", "p.png",
             "-o", "o.glb"], {0}, {"o.glb", "u.png", "p.png"})


def case_collision_metrics_is_output(d):
    shutil.copy(STRIP, d / "s.obj")
    (d / "o.glb").write_bytes(b"earlier result")
    return ["s.obj", "-o", "o.glb", "--metrics", "o.glb"], {2}, set()


def case_collision_output_is_input(d):
    shutil.copy(STRIP, d / "s.obj")
    return ["s.obj", "-o", "s.obj"], {2}, set()


def case_collision_uvplot_is_texture(d):
    from PIL import Image

    shutil.copy(STRIP, d / "s.obj")
    Image.new("RGB", (64, 64), (1, 2, 3)).save(d / "t.png")
    return ["s.obj", "--texture", "t.png", "--uv-plot", "t.png", "-o", "o.glb"], {2}, set()


def case_collision_obj_sidecar(d):
    shutil.copy(STRIP, d / "s.obj")
    return ["s.obj", "-o", "out.obj", "--uv-plot", "out.png"], {2}, set()


def case_metrics_unwritable(d):
    shutil.copy(STRIP, d / "s.obj")
    return ["s.obj", "-o", "o.glb", "--metrics", "missing/m.json"], {1}, set()


def case_metrics_dev_stdout(d):
    shutil.copy(STRIP, d / "s.obj")
    return ["s.obj", "-o", "o.glb", "--metrics", "/dev/stdout", "-q"], {0}, {"o.glb"}


def case_symlinked_output(d):
    shutil.copy(STRIP, d / "s.obj")
    (d / "real").mkdir()
    (d / "link.glb").symlink_to(d / "real" / "o.glb")
    return ["s.obj", "-o", "link.glb", "-q"], {0}, {"real/o.glb"}


def _georef(d, offset):
    v, f = _strip_mesh()
    _obj(d / "geo.obj", v / np.ptp(v, axis=0).max() + offset, f)
    return ["geo.obj", "-o", "geo.glb", "--metrics", "run.json", "-q"], {0}, {"geo.glb",
                                                                          "run.json"}


def case_georeferenced_1e6(d):
    return _georef(d, np.array([1e6, -1e6, 250.0]))


def case_georeferenced_5e6(d):
    return _georef(d, np.array([4.5e5, 5e6, 1200.0]))


def case_outlier_1e18(d):
    v, f = _grid(30, 23)
    v[0] = [1e18, 0, 0]
    _obj(d / "out.obj", v, f)
    return ["out.obj", "-o", "o.glb", "-q"], {0, 1}, {"o.glb"}


def case_outlier_850x(d):
    v, f = _grid(30, 23)
    v[0] = [850 * 30, 0, 0]
    _obj(d / "out.obj", v, f)
    return ["out.obj", "-o", "o.glb", "-q"], {0}, {"o.glb"}


def case_bom(d):
    v, f = _strip_mesh()
    _obj(d / "bom.obj", v, f, prefix=b"\xef\xbb\xbf")
    return ["bom.obj", "-o", "o.glb", "-q"], {0}, {"o.glb"}


def case_nonconvex_polygon(d):
    (d / "l.obj").write_text("v 0 0 0\nv 2 0 0\nv 2 1 0\nv 1 1 0\nv 1 2 0\nv 0 2 0\n"
                             "f 1 2 3 4 5 6\n")
    return ["l.obj", "-o", "o.glb", "-q"], {0}, {"o.glb"}


def case_off_pentagon_and_triangles(d):
    (d / "p.off").write_text("OFF\n7 3 0\n0 0 0\n2 0 0\n3 1 0\n1 2 0\n-1 1 0\n0 -2 0\n"
                             "3 -1 0\n5 0 1 2 3 4\n3 0 5 1\n3 1 6 2\n")
    return ["p.off", "-o", "o.glb", "-q"], {0}, {"o.glb"}


def case_ply_face_texcoords(d):
    v, f = _grid(6, 6)
    head = (f"ply\nformat ascii 1.0\nelement vertex {len(v)}\nproperty float x\n"
            f"property float y\nproperty float z\nelement face {len(f)}\n"
            "property list uchar int vertex_indices\nproperty list uchar float texcoord\n"
            "end_header\n")
    body = "".join(f"{x} {y} {z}\n" for x, y, z in v.tolist())
    body += "".join(f"3 {a} {b} {c} 6 0 0 1 0 {k % 2} 1\n" for k, (a, b, c) in enumerate(f))
    (d / "t.ply").write_text(head + body)
    return ["t.ply", "-o", "o.glb", "-q"], {0}, {"o.glb"}


def case_glb_two_primitives(d):
    import trimesh

    v, f = _grid(8, 6)
    half = len(f) // 2
    scene = trimesh.Scene()
    for part in (f[:half], f[half:]):
        used = np.unique(part)
        remap = np.full(len(v), -1)
        remap[used] = np.arange(len(used))
        scene.add_geometry(trimesh.Trimesh(v[used], remap[part], process=False))
    scene.export(d / "two.glb")
    return ["two.glb", "-o", "o.glb", "-q"], {0}, {"o.glb"}


def case_off_index_2_63(d):
    (d / "i.off").write_text(f"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 {2**63}\n")
    return ["i.off", "-o", "o.glb"], {1}, set()


def case_coordinates_1e308(d):
    v, f = _grid(5, 5)
    v[3] = [1e308, 0, 0]
    _obj(d / "c.obj", v, f)
    return ["c.obj", "-o", "o.glb"], {1}, set()


def case_glb_min_max_1e39(d):
    import trimesh

    v, f = _grid(6, 6)
    trimesh.Trimesh(v, f, process=False).export(d / "m.glb")
    data = bytearray((d / "m.glb").read_bytes())
    length = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + length])
    for accessor in doc["accessors"]:
        if "max" in accessor and len(accessor["max"]) == 3:
            accessor["max"] = [1e39, 1e39, 1e39]
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    rest = bytes(data[20 + length:])
    out = struct.pack("<4sII", b"glTF", 2, 20 + len(text) + len(rest))
    out += struct.pack("<I4s", len(text), b"JSON") + text + rest
    (d / "m.glb").write_bytes(out)
    return ["m.glb", "-o", "o.glb", "-q"], {0, 1}, {"o.glb"}


def case_strip_2x200(d):
    v, f = _grid(200, 2)
    _obj(d / "s.obj", v, f)
    return ["s.obj", "-o", "o.glb", "-q"], {0}, {"o.glb"}


def case_one_triangle(d):
    _obj(d / "t.obj", [[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    return ["t.obj", "-o", "o.glb", "-q"], {0}, {"o.glb"}


def case_two_triangles(d):
    _obj(d / "t.obj", [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]])
    return ["t.obj", "-o", "o.glb", "-q"], {0}, {"o.glb"}


def case_texture_size_16384_uv_plot(d):
    shutil.copy(STRIP, d / "s.obj")
    return ["s.obj", "--texture-size", "16384", "--uv-plot", "u.png", "-o", "o.glb", "-q"], \
        {0}, {"o.glb", "u.png"}


def case_compare_deep_json(d):
    (d / "a.json").write_text("[" * 100000 + "]" * 100000)
    shutil.copy(d / "a.json", d / "b.json")
    return ["compare", "a.json", "b.json"], {1}, set()


def case_compare_400_digits(d):
    (d / "a.json").write_text('{"stretch_l2": ' + "9" * 400 + ', "n_faces": 1, "flipped": 0}')
    shutil.copy(d / "a.json", d / "b.json")
    return ["compare", "a.json", "b.json"], {1}, set()


def case_ply_missing_texturefile(d):
    v, f = _grid(6, 6)
    head = (f"ply\nformat ascii 1.0\ncomment TextureFile missing.png\nelement vertex {len(v)}\n"
            "property float x\nproperty float y\nproperty float z\n"
            f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    body = "".join(f"{x} {y} {z}\n" for x, y, z in v.tolist())
    body += "".join(f"3 {a} {b} {c}\n" for a, b, c in f)
    (d / "t.ply").write_text(head + body)
    return ["t.ply", "-o", "o.glb", "-q"], {0}, {"o.glb"}


def case_stdout_full(d):
    shutil.copy(STRIP, d / "s.obj")
    return ["s.obj", "-o", "o.glb", "--metrics", "-", "-q"], {1}, {"o.glb"}


CASES = {name[5:]: fn for name, fn in sorted(globals().items()) if name.startswith("case_")}


def _snapshot(folder):
    found = {}
    for path in sorted(folder.rglob("*")):
        rel = str(path.relative_to(folder))
        if path.is_symlink():
            found[rel] = ("link", os.readlink(path))
        elif path.is_file():
            found[rel] = (path.read_bytes() if path.stat().st_size < (64 << 20)
                          else (path.stat().st_size, path.stat().st_mtime_ns))
        elif path.is_dir():
            found[rel] = "folder"
        else:
            found[rel] = "special"
    return found


def run_case(name, script):
    with tempfile.TemporaryDirectory() as folder:
        d = Path(folder)
        args, expected, allowed_new = CASES[name](d)
        before = _snapshot(d)
        stdout = open("/dev/full", "w") if name == "stdout_full" else subprocess.PIPE  # noqa: SIM115 (closed after the run)
        start = time.perf_counter()
        proc = subprocess.run(["/usr/bin/time", "-v", script, *args], cwd=d, stdout=stdout,
                              stderr=subprocess.PIPE, text=True, timeout=600, check=False)
        wall = time.perf_counter() - start
        if stdout is not subprocess.PIPE:
            stdout.close()
        err = proc.stderr
        peak = re.search(r"Maximum resident set size \(kbytes\): (\d+)", err)
        ours = err[:err.find("\tCommand being timed")] if "\tCommand being timed" in err else err
        # time -v's own line about the exit status is not the command's.
        ours = "".join(line for line in ours.splitlines(keepends=True)
                       if not line.startswith("Command exited with non-zero status"))
        after = _snapshot(d)
        kept = all(after.get(k) == v for k, v in before.items())
        added = set(after) - set(before)
        record = {"case": name, "args": args, "exit_code": proc.returncode,
                  "expected": sorted(expected), "stderr_lines": ours.count("\n"),
                  "stderr": ours.strip()[:300], "traceback": "Traceback" in ours,
                  "seconds": round(wall, 2),
                  "peak_mib": round(int(peak.group(1)) / 1024, 1) if peak else None,
                  "inputs_unchanged": kept, "added": sorted(added),
                  "only_documented_outputs": added <= allowed_new}
        record["ok"] = (proc.returncode in expected and not record["traceback"] and kept
                        and record["only_documented_outputs"]
                        and (proc.returncode == 0 or record["stderr_lines"] == 1))
        if name.startswith("georeferenced") and proc.returncode == 0:
            record.update(_georef_check(d, script))
        return record


def _georef_check(d, script):
    """Written positions against the input, and the file's metrics against the run's."""
    from hlle_uv import formats as io

    source = io.load_mesh(d / "geo.obj", clean=False).vertices
    written = io.read_uv_mesh(d / "geo.glb").vertices
    diagonal = float(np.linalg.norm(np.ptp(source, axis=0)))
    error = float(np.abs(written - source).max()) / diagonal
    proc = subprocess.run([script, "metrics", "geo.glb", "-o", "file.json"], cwd=d,
                          capture_output=True, text=True, check=False)
    compared = subprocess.run([script, "compare", "run.json", "file.json"], cwd=d,
                              capture_output=True, text=True, check=False)
    run = json.loads((d / "run.json").read_text())
    mine = json.loads((d / "file.json").read_text())
    fields = ("stretch_l2", "stretch_linf", "area_distortion", "angle_distortion", "flipped")
    worst = max(abs((mine[k] or 0) - (run[k] or 0)) / max(1.0, abs(run[k] or 0))
                for k in fields if k in run)
    return {"position_error_per_diagonal": error, "metrics_exit": proc.returncode,
            "metrics_max_rel_diff": worst, "compare_exit": compared.returncode}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=None)
    parser.add_argument("--out", type=Path, default=HERE / "results" / "reliability.json")
    args = parser.parse_args(argv)
    script = _script()
    if script is None:
        sys.exit("reliability: the hlle-uv console script is not installed")
    names = args.only or list(CASES)
    records = [run_case(name, script) for name in names]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(records, indent=2) + "\n")
    print("| case | exit (expected) | stderr lines | s | peak MiB | inputs kept | ok |")
    print("|---|---|---|---|---|---|---|")
    for r in records:
        print(f"| {r['case']} | {r['exit_code']} ({','.join(map(str, r['expected']))}) | "
              f"{r['stderr_lines']} | {r['seconds']} | {r['peak_mib']} | "
              f"{'yes' if r['inputs_unchanged'] else 'NO'} | {'yes' if r['ok'] else 'NO'} |")
    for r in records:
        if "position_error_per_diagonal" in r:
            print(f"{r['case']}: position error {r['position_error_per_diagonal']:.2e} of the "
                  f"diagonal; metrics of the file vs the run: {r['metrics_max_rel_diff']:.1e}; "
                  f"compare exit {r['compare_exit']}")
    return 0 if all(r["ok"] for r in records) else 1


if __name__ == "__main__":
    sys.exit(main())
