"""Issue-4 benchmark: how hlle-uv's end-to-end time grows with mesh size.

For each size it generates an open wave sheet with two holes
(:func:`hlle_uv.synthetic.wave_sheet_with_holes`), writes it as OBJ, and
runs, alternately and each as its own process under ``/usr/bin/time -v``:

- the hlle-uv CLI end to end (load, map, write GLB, metrics JSON), and
- a process that loads the same OBJ and runs libigl LSCM (the reference).

It records wall time, peak RSS and the per-stage seconds from the metrics
JSON, writes ``benchmarks/results/scale.json``, a section "Scale" of
``docs/benchmarks.md`` and the log-log plot ``docs/images/scale.png``.

    python benchmarks/scale.py [--sizes 10000 100000 1000000] [--repeat 3] [--timeout 900]
    python benchmarks/scale.py --render --repeat 3   # docs and plot again from the last results

A run that exceeds ``--timeout`` seconds is killed and reported as such.
"""

from __future__ import annotations

import argparse
import compileall
import json
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

import report  # noqa: E402

# The reference loads the mesh with libigl's own reader: a peer process
# that imports nothing of hlle-uv.
LSCM_SCRIPT = """
import sys, time
sys.path.insert(0, {bench!r})
import igl
import peers
start = time.perf_counter()
vertices, faces = igl.read_triangle_mesh(sys.argv[1])
uv, seconds = peers.lscm(vertices, faces)
print(time.perf_counter() - start)
"""


def write_obj(path, vertices, faces):
    with open(path, "w") as out:
        np.savetxt(out, vertices, fmt="v %.9g %.9g %.9g")
        np.savetxt(out, faces + 1, fmt="f %d %d %d")


def timed(cmd, timeout, env):
    """Run ``cmd`` under /usr/bin/time -v; (wall s, peak RSS MiB, stdout) or None on timeout."""
    try:
        proc = subprocess.run(["/usr/bin/time", "-v", *cmd], capture_output=True, text=True,
                              timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return None
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd[0]} failed ({proc.returncode}): {proc.stderr.strip()[-500:]}")
    wall = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (?:(\d+):)?(\d+):([\d.]+)",
                     proc.stderr)
    rss = re.search(r"Maximum resident set size \(kbytes\): (\d+)", proc.stderr)
    hours, minutes, seconds = wall.groups()
    total = int(hours or 0) * 3600 + int(minutes) * 60 + float(seconds)
    return total, int(rss.group(1)) / 1024.0, proc.stdout


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--timeout", type=float, default=900.0)
    parser.add_argument("--no-lscm", action="store_true", help="skip the libigl reference")
    parser.add_argument("--render", action="store_true",
                        help="only rewrite the docs section and plot from results/scale.json")
    args = parser.parse_args()
    if args.render:
        rows = json.loads((HERE / "results" / "scale.json").read_text())
        plot(rows, REPO / "docs" / "images" / "scale.png")
        write_markdown(rows, args)
        return

    from hlle_uv import synthetic

    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    # Both processes read compiled bytecode, as after a regular pip install:
    # an editable install compiles hlle-uv's modules on first use, and a
    # shell with PYTHONDONTWRITEBYTECODE set (this workplace's) would have
    # every run compile them from source again (60-80 ms at every size).
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    compileall.compile_dir(str(REPO / "hlle_uv"), quiet=1)
    hlle = str(Path(sys.executable).with_name("hlle-uv"))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        lscm_script = tmp / "lscm_run.py"
        lscm_script.write_text(LSCM_SCRIPT.format(bench=str(HERE)))
        for size in args.sizes:
            vertices, faces, _ = synthetic.wave_sheet_with_holes(n=size, holes=2)
            mesh_path = tmp / f"wave_{size}.obj"
            write_obj(mesh_path, vertices, faces)
            ours, lscm, stages, quality = [], [], None, None
            for _ in range(args.repeat):
                out = tmp / "out.glb"
                run = timed([hlle, str(mesh_path), "-o", str(out), "--metrics", "-", "-q"],
                            args.timeout, env)
                ours.append(None if run is None else run[:2])
                if run is not None:
                    metrics = json.loads(run[2])
                    stages = metrics["seconds"]
                    quality = {k: metrics[k] for k in ("flipped", "degenerate", "stretch_l2",
                                                       "boundary_intersections")}
                if not args.no_lscm:
                    ref = timed([sys.executable, str(lscm_script), str(mesh_path)], args.timeout, env)
                    lscm.append(None if ref is None else ref[:2])
            row = {"vertices": len(vertices), "faces": len(faces), "stages": stages,
                   "quality": quality, "ours": ours, "lscm": lscm}
            rows.append(row)
            print(summary_line(row), flush=True)
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "scale.json").write_text(json.dumps(rows, indent=2) + "\n")
    plot(rows, REPO / "docs" / "images" / "scale.png")
    write_markdown(rows, args)


def median(runs, k):
    done = [r[k] for r in runs if r is not None]
    return statistics.median(done) if len(done) == len(runs) and done else None


def summary_line(row):
    t, lt = median(row["ours"], 0), median(row["lscm"], 0)
    return (f"V={row['vertices']:8d} ours {fmt(t)} s {fmt(median(row['ours'], 1))} MiB | "
            f"LSCM {fmt(lt)} s {fmt(median(row['lscm'], 1))} MiB | stages {row['stages']} | "
            f"quality {row['quality']}")


def fmt(x, digits=2):
    return "timeout" if x is None else f"{x:.{digits}f}"


def slope(rows, key):
    """Exponent α of t ∝ n^α between the two largest sizes that finished."""
    pts = [(r["vertices"], median(r[key], 0)) for r in rows]
    pts = [p for p in pts if p[1] is not None]
    if len(pts) < 2:
        return None
    (n1, t1), (n2, t2) = pts[-2], pts[-1]
    return math.log(t2 / t1) / math.log(n2 / n1)


def plot(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4), dpi=120)
    for key, label in (("ours", "hlle-uv CLI, end to end"), ("lscm", "libigl LSCM (load + solve)")):
        pts = [(r["vertices"], median(r[key], 0)) for r in rows if r[key]]
        pts = [p for p in pts if p[1] is not None]
        if pts:
            ax.loglog(*zip(*pts), "o-", label=label)
    ns = np.array([r["vertices"] for r in rows], dtype=float)
    ax.loglog(ns, 20.0 * ns / 1e6, ":", color="grey", label="20 s at 1M, linear")
    ax.set_xlabel("vertices")
    ax.set_ylabel("wall seconds (median)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)


def write_markdown(rows, args):
    alpha, alpha_lscm = slope(rows, "ours"), slope(rows, "lscm")
    lines = [
        "## Scale: end-to-end time against mesh size",
        "",
        f"Generated by `python benchmarks/scale.py --repeat {args.repeat}` at commit {report.git_commit()} "
        "on a 2-core virtual machine. Open wave sheets with two holes; every run is its own process under "
        "`/usr/bin/time -v`, ours and LSCM alternating. Wall seconds and peak RSS are medians "
        f"of {args.repeat} runs; stage seconds are from the last run's metrics JSON. A run over "
        f"{args.timeout:.0f} s is killed (\"timeout\").",
        "",
        "| V | ours s | ours peak MiB | LSCM s | LSCM peak MiB | ratio | flipped | bnd. crossings "
        "| stretch_l2 | stages (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        t, lt = median(r["ours"], 0), median(r["lscm"], 0)
        ratio = "—" if t is None or lt is None else f"{t / lt:.2f}"
        q = r["quality"] or {}
        order = ("check", "sample", "hlle", "prepare", "extend", "normalize", "coarse", "refine",
                 "place", "metrics")
        stages = ", ".join(f"{k} {r['stages'][k]:.2f}" for k in order if k in (r["stages"] or {}))
        lines.append(f"| {r['vertices']:,} | {fmt(t)} | {fmt(median(r['ours'], 1), 0)} | {fmt(lt)} | "
                     f"{fmt(median(r['lscm'], 1), 0)} | {ratio} | {q.get('flipped', '—')} | "
                     f"{q.get('boundary_intersections', '—')} | "
                     f"{q['stretch_l2']:.4f} | {stages} |" if q else
                     f"| {r['vertices']:,} | {fmt(t)} | — | {fmt(lt)} | — | — | — | — | — | — |")
    lines += ["", f"Growth exponent between the two largest sizes that finished: ours "
              f"α = {fmt(alpha)}, LSCM α = {fmt(alpha_lscm)}.", "",
              "![time against vertices, log-log](images/scale.png)", ""]
    report.write_section("\n".join(lines))


if __name__ == "__main__":
    main()
