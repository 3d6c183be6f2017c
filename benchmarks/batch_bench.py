"""Batch speed-up and determinism on the reference meshes.

Runs ``hlle-uv <every mesh in ../shared/meshes/open> broken.obj --out-dir``
with ``-j 1`` and ``-j 2`` (and optionally on a Dask LocalCluster), checks
one JSON line per input, the exit code, byte-identical outputs, and writes
the wall times to ``benchmarks/batch_results.md``.

    python benchmarks/batch_bench.py [--meshes DIR] [--dask] [--repeat N] [-- OPTION...]

Options after ``--`` go to every hlle-uv run (e.g. ``-- --refine none``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
SUFFIXES = {".obj", ".off", ".ply", ".stl", ".glb"}


def run(files, out, extra):
    cmd = [sys.executable, "-c", "from hlle_uv.cli import main; main()", *map(str, files),
           "--out-dir", str(out), "-q", *extra]
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    lines = [json.loads(line) for line in proc.stdout.splitlines()]
    return proc.returncode, lines, wall, proc.stderr


def outputs(folder):
    return {p.name: p.read_bytes() for p in sorted(Path(folder).iterdir())}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshes", type=Path, default=REPO.parent / "shared" / "meshes" / "open")
    parser.add_argument("--dask", action="store_true", help="also run on a LocalCluster(2 workers)")
    parser.add_argument("--results", type=Path, default=HERE / "batch_results.md")
    parser.add_argument("--repeat", type=int, default=1,
                        help="alternate -j 1 / -j 2 runs this often (the machine may be shared)")
    parser.add_argument("extra", nargs="*", help="options for every hlle-uv run (after --)")
    args = parser.parse_args()
    meshes = sorted(p for p in args.meshes.iterdir() if p.suffix.lower() in SUFFIXES)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        broken = tmp / "broken.obj"
        broken.write_text("v 0 0 0\nv 1 0 0\nf 1 2 9\n")
        files = [*meshes, broken]
        runs, folders, walls = {}, {}, {"-j 1": [], "-j 2": []}
        loads = []
        for rep in range(args.repeat):
            for k, (name, extra) in enumerate((("-j 1", ["-j", "1"]), ("-j 2", ["-j", "2"]))):
                folders[name] = tmp / f"j{k + 1}_{rep}"
                loads.append(os.getloadavg()[0])
                runs[name] = run(files, folders[name], [*extra, *args.extra])
                walls[name].append(runs[name][2])
                print(f"{name}: exit {runs[name][0]}, {len(runs[name][1])} lines, "
                      f"{runs[name][2]:.1f} s, load before {loads[-1]:.1f}", flush=True)
        if args.dask:
            from dask.distributed import LocalCluster

            with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                              dashboard_address=None) as cluster:
                name = "--dask (LocalCluster, 2 workers)"
                folders[name] = tmp / "dask"
                runs[name] = run(files, folders[name],
                                 ["--dask", cluster.scheduler_address, *args.extra])
        base_out = outputs(folders["-j 1"])
        rows = []
        for name, (code, lines, wall, stderr) in runs.items():
            identical = outputs(folders[name]) == base_out
            errors = [f"{Path(r['input']).name}: {r['error']}" for r in lines if r["status"] == "error"]
            rows.append((name, code, len(lines), wall, wall / runs["-j 1"][2], identical, errors))
        per_file = {Path(r["input"]).name: r["seconds"] for r in runs["-j 1"][1]}

    text = [
        "# Batch benchmark",
        "",
        (f"`python benchmarks/batch_bench.py{' --dask' if args.dask else ''}"
        f" --repeat {args.repeat}{' -- ' + ' '.join(args.extra) if args.extra else ''}`: every mesh of "
        f"`{args.meshes.name}/` ({len(meshes)} files) plus one broken OBJ; "
        f"{os.cpu_count()} CPUs, {platform.processor() or platform.machine()}, "
        f"Python {platform.python_version()}."),
        "",
        "| run | exit code | JSON lines | wall s | vs -j 1 | outputs identical to -j 1 |",
        "|---|---|---|---|---|---|",
    ]
    for name, code, n, wall, ratio, identical, _ in rows:
        text.append(f"| `{name}` | {code} | {n} | {wall:.1f} | {ratio:.2f} | {'yes' if identical else 'NO'} |")
    ratios = [b / a for a, b in zip(walls["-j 1"], walls["-j 2"])]
    text += ["", ("Alternating runs (wall s; other jobs may share the machine, the load "
             "average before each run is recorded):"), "",
             "| -j 1 | -j 2 | ratio |", "|---|---|---|"]
    text += [f"| {a:.1f} | {b:.1f} | {r:.2f} |" for a, b, r in zip(walls["-j 1"], walls["-j 2"], ratios)]
    text += ["", (f"Best ratio {min(ratios):.2f}, median {sorted(ratios)[len(ratios) // 2]:.2f}; "
             f"load averages before the runs: {', '.join(f'{x:.1f}' for x in loads)}.")]
    # What -j 2 can reach on two idle cores: largest-first greedy placement
    # of the measured -j 1 per-file times (a model, not a measurement).
    loads2 = [0.0, 0.0]
    for sec in sorted(per_file.values(), reverse=True):
        loads2[loads2.index(min(loads2))] += sec
    text += ["", (f"Model for two idle cores: largest-first placement of the `-j 1` per-file "
             f"times gives a -j 2 makespan of {max(loads2):.1f} s of {sum(per_file.values()):.1f} s "
             f"worker time, i.e. a ratio of about {max(loads2) / sum(per_file.values()):.2f} plus "
             "worker start-up (about 1 s); the largest file bounds it.")]
    text += ["", f"Failed files (expected: the broken one): {'; '.join(rows[0][6])}", "",
             "Seconds per file at `-j 1` (in the worker):", "",
             "| file | s |", "|---|---|"]
    text += [f"| {name} | {sec:.2f} |" for name, sec in per_file.items()]
    args.results.write_text("\n".join(text) + "\n")
    print("\n".join(text))


if __name__ == "__main__":
    main()
