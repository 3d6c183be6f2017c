"""Many runs of the installed ``hlle-uv`` at once, with the cores busy.

Runs the console script (as users and shell scripts do) ``--runs`` times
over the given meshes, ``--parallel`` at a time, while ``--busy`` processes
spin on the CPU beside them, and counts the runs that did not exit 0 or
whose GLB does not read back.  Writes ``benchmarks/results/load_runs.json``.

    python benchmarks/load_runs.py [--runs 200] [--parallel 4] [--busy 2] [MESH ...]

Without meshes: beetle_30k_11holes and bunny_5holes from ../shared/meshes/open.
"""

from __future__ import annotations

import argparse
import collections
import json
import multiprocessing
import os
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
DEFAULT_MESHES = [REPO.parent / "shared" / "meshes" / "open" / name
                  for name in ("beetle_30k_11holes.obj", "bunny_5holes.obj")]


def _spin():
    while True:
        pass


def _script():
    beside = Path(sys.executable).with_name("hlle-uv")
    return str(beside) if beside.exists() else shutil.which("hlle-uv")


def _one(script, mesh, folder, index):
    out = Path(folder) / f"run{index:04d}.glb"
    start = time.perf_counter()
    proc = subprocess.run([script, str(mesh), "-o", str(out), "-q"], capture_output=True,
                          text=True, check=False)
    wall = time.perf_counter() - start
    readable = False
    if proc.returncode == 0:
        import trimesh

        try:
            scene = trimesh.load(out, force="scene")
            readable = sum(len(g.faces) for g in scene.geometry.values()) > 0
        except Exception:  # noqa: BLE001 - counted as a failure below
            readable = False
    out.unlink(missing_ok=True)
    return {"mesh": Path(mesh).name, "exit_code": proc.returncode, "seconds": round(wall, 3),
            "readable": readable, "stderr": proc.stderr.strip()[-300:]}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("meshes", nargs="*", type=Path)
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--parallel", type=int, default=4)
    parser.add_argument("--busy", type=int, default=2)
    parser.add_argument("--out", type=Path, default=HERE / "results" / "load_runs.json")
    args = parser.parse_args(argv)
    meshes = args.meshes or [m for m in DEFAULT_MESHES if m.exists()]
    if not meshes:
        sys.exit("load_runs: no meshes (../shared/meshes/open is absent)")
    script = _script()
    if script is None:
        sys.exit("load_runs: the hlle-uv console script is not installed")
    spinners = [multiprocessing.Process(target=_spin, daemon=True) for _ in range(args.busy)]
    for spinner in spinners:
        spinner.start()
    start = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory() as folder, \
                ThreadPoolExecutor(args.parallel) as pool:
            records = list(pool.map(lambda i: _one(script, meshes[i % len(meshes)], folder, i),
                                    range(args.runs)))
    finally:
        for spinner in spinners:
            spinner.terminate()
    failures = [r for r in records if r["exit_code"] != 0 or not r["readable"]]
    by_mesh = collections.defaultdict(list)
    for record in records:
        by_mesh[record["mesh"]].append(record["seconds"])
    result = {
        "runs": len(records), "parallel": args.parallel, "busy": args.busy,
        "failures": len(failures), "wall_seconds": round(time.perf_counter() - start, 1),
        "median_seconds": {m: sorted(s)[len(s) // 2] for m, s in by_mesh.items()},
        "failed_runs": failures[:20], "cpus": os.cpu_count(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "failed_runs"}))
    for failure in failures[:5]:
        print(failure, file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
