"""Atlas benchmark: hlle-uv's cut-and-pack path against xatlas, alternating.

How to run it (from the repository, with the venv's ``bench`` extra)::

    .venv/bin/python benchmarks/atlas.py --repeat 3

For each mesh one cut-free chart cannot hold (``../shared/meshes/closed``,
``messy/truck_50_components``, ``hard/copyroom_planeopt`` and the bundled
``sample_meshes/closed/triple_torus.obj``) it runs, alternating, the installed
``hlle-uv MESH -o OUT.glb --metrics M.json`` as a subprocess (whole
process: load, cut, map, pack, write), xatlas 0.0.x end to end as a
subprocess too (``benchmarks/xatlas_e2e.py``: Python's start, trimesh's
load, ``xatlas.parametrize``, a GLB with those UVs and a checker written
by trimesh), and xatlas's ``xatlas.parametrize`` alone on the same arrays
in this process (charts and packing: the solve).  The table gives both
time ratios: hlle-uv's whole process over xatlas's whole process (end to
end, like for like) and over its solve.  Both maps are measured the same
way: seam edges and charts by :func:`hlle_uv.metrics.uvmesh.seams_and_charts`
on the welded mesh, distortion and texel coverage by
:func:`hlle_uv.metrics.distortion.distortion_metrics` (``overlap`` is the
share of covered texels covered twice at 1024², ``uv_fill`` the covered
share of the square).  Times are medians of ``--repeat`` runs.  Results go
to ``benchmarks/results/atlas.json`` and ``atlas.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("HLLE_UV_SHARED_MESHES", REPO.parent / "shared" / "meshes"))
MESHES = [SHARED / "closed" / "spot.obj", SHARED / "closed" / "maxplanck_closed.obj",
          SHARED / "messy" / "truck_50_components.obj", SHARED / "hard" / "copyroom_planeopt.ply",
          REPO / "sample_meshes" / "closed" / "triple_torus.obj"]


def _measure(vertices, faces, corner_uv):
    from hlle_uv.metrics import distortion, uvmesh

    welded_vertices, welded_faces = uvmesh.weld(vertices, faces)
    seams, charts, _ = uvmesh.seams_and_charts(welded_faces, corner_uv)
    m = distortion.distortion_metrics(welded_vertices, welded_faces, corner_uv)
    return {"seams": seams, "charts": charts, **{k: m[k] for k in (
        "stretch_l2", "flipped", "degenerate", "overlap", "uv_fill")}}


def _xatlas(vertices, faces):
    import xatlas

    start = time.perf_counter()
    _, indices, uvs = xatlas.parametrize(np.asarray(vertices, np.float32),
                                         np.asarray(faces, np.uint32))
    seconds = time.perf_counter() - start
    return seconds, _measure(vertices, faces, uvs[indices].astype(np.float64))


def _hlle_uv(command, path, folder):
    out, metrics = Path(folder) / "out.glb", Path(folder) / "m.json"
    start = time.perf_counter()
    run = subprocess.run([command, str(path), "-o", str(out), "--metrics", str(metrics), "-q"],
                         capture_output=True, text=True, check=False)
    seconds = time.perf_counter() - start
    if run.returncode not in (0, 3):
        return seconds, {"exit": run.returncode, "error": run.stderr.strip()}
    from hlle_uv.formats import load_uv_mesh

    vertices, faces, corner_uv = load_uv_mesh(out)
    measured = _measure(vertices, faces, corner_uv)
    measured["exit"] = run.returncode
    measured["run_metrics"] = {k: json.loads(metrics.read_text()).get(k)
                               for k in ("seams", "charts", "stretch_l2", "cuts")}
    return seconds, measured


def _xatlas_process(path, folder):
    """Seconds of one whole ``benchmarks/xatlas_e2e.py MESH OUT.glb`` process."""
    out = Path(folder) / "xatlas.glb"
    start = time.perf_counter()
    run = subprocess.run([sys.executable, str(Path(__file__).with_name("xatlas_e2e.py")),
                          str(path), str(out)], capture_output=True, text=True, check=False)
    seconds = time.perf_counter() - start
    if run.returncode != 0 or not out.exists():
        raise RuntimeError(f"xatlas_e2e.py {path}: {run.stderr.strip()}")
    return seconds


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--hlle-uv", default=str(Path(sys.executable).with_name("hlle-uv")))
    args = parser.parse_args(argv)
    from hlle_uv.formats import load_mesh

    rows = []
    for path in MESHES:
        if not path.exists():
            print(f"skip {path} (missing)")
            continue
        mesh = load_mesh(path)
        ours, theirs, whole = [], [], []
        with tempfile.TemporaryDirectory() as folder:
            for _ in range(args.repeat):
                seconds, hlle = _hlle_uv(args.hlle_uv, path, folder)
                ours.append(seconds)
                whole.append(_xatlas_process(path, folder))
                seconds, xat = _xatlas(mesh.vertices, mesh.faces)
                theirs.append(seconds)
        row = {"mesh": str(path.relative_to(path.parents[1])), "vertices": len(mesh.vertices),
               "hlle_uv": {**hlle, "seconds": statistics.median(ours), "runs": ours},
               "xatlas": {**xat, "seconds": statistics.median(theirs), "runs": theirs,
                          "process_seconds": statistics.median(whole), "process_runs": whole}}
        rows.append(row)
        print(json.dumps(row))
    results = REPO / "benchmarks" / "results"
    commit = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True, check=False).stdout.strip()
    import xatlas

    meta = {"date": datetime.now(UTC).isoformat(timespec="seconds"), "commit": commit,
            "repeat": args.repeat, "xatlas": getattr(xatlas, "__version__", "?")}
    (results / "atlas.json").write_text(json.dumps({**meta, "rows": rows}, indent=1) + "\n")
    title = (f"# Atlas: hlle-uv against xatlas ({meta['date']}, commit {commit}, "
             f"medians of {args.repeat})")
    header = ("| mesh | V | hlle-uv s (process) | seams | charts | stretch_l2 | overlap | "
              "uv_fill | xatlas s (process) | xatlas s (solve) | seams | charts | stretch_l2 | "
              "overlap | uv_fill | seams ratio | time ratio, process / process | "
              "time ratio, process / solve |")
    lines = [title, "", header, "|---|---:|" + "---:|" * 16]
    for r in rows:
        h, x = r["hlle_uv"], r["xatlas"]
        if "seams" not in h:
            lines.append(f"| {r['mesh']} | {r['vertices']:,} | exit {h['exit']} | | | | | | "
                         f"{x['process_seconds']:.2f} | {x['seconds']:.2f} | {x['seams']} | "
                         f"{x['charts']} | | | | | | |")
            continue
        lines.append(
            f"| {r['mesh']} | {r['vertices']:,} | {h['seconds']:.2f} | {h['seams']} | {h['charts']} | "
            f"{h['stretch_l2']:.4f} | {h['overlap']:.2g} | {h['uv_fill']:.3f} | "
            f"{x['process_seconds']:.2f} | {x['seconds']:.2f} | "
            f"{x['seams']} | {x['charts']} | {x['stretch_l2']:.4f} | {x['overlap']:.2g} | "
            f"{x['uv_fill']:.3f} | {h['seams'] / max(x['seams'], 1):.3f} | "
            f"{h['seconds'] / x['process_seconds']:.1f} | {h['seconds'] / x['seconds']:.1f} |")
    lines += ["", ("hlle-uv s and xatlas s (process): one whole process each (Python's start, "
                   "load, solve, write a GLB), alternating; xatlas s (solve): its "
                   "`xatlas.parametrize` call alone. The first time ratio compares like with like "
                   "(item 7 of issue #26); the second is hlle-uv's process over xatlas's solve.")]
    (results / "atlas.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
