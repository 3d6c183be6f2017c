"""Benchmark: hlle-uv against libigl LSCM and SLIM on the reference scans.

For every open mesh in ../shared/meshes/open it runs, in one process and
alternating: hlle-uv end to end (load, map, write GLB), libigl LSCM, and
libigl SLIM (symmetric Dirichlet, 20 iterations from LSCM).  It writes the
table to docs/benchmarks.md (section "Refinement") and the raw numbers to
benchmarks/results/refine.json.

    python benchmarks/refine_vs_peers.py [--repeat 3] [--only NAME ...] [--transforms]
                                         [--results FILE.json] [--no-docs]

Before the first mesh, every contender runs once, untimed, on a small
synthetic mesh (see ``warm_up``).

``--transforms`` also maps rigidly moved, 1e-3 / 1e3 scaled and vertex-
shuffled copies and reports their flip/overlap counts.
"""

from __future__ import annotations

import os

# As the hlle-uv command does (see hlle_uv.cli): one BLAS thread.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

import peers
import report

from hlle_uv import formats as io
from hlle_uv import unwrap
from hlle_uv.formats import texture
from hlle_uv.geometry import topology
from hlle_uv.metrics import distortion as metrics

MESHES = REPO.parent / "shared" / "meshes" / "open"
NON_DEVELOPABLE_EXEMPT = {"maze.obj", "woody.obj"}  # flat: SLIM and we are both ~1


def ours(path, out_dir):
    start = time.perf_counter()
    mesh = io.load_mesh(path)
    result = unwrap(mesh.vertices, mesh.faces, name=path.name, repairs=mesh.repairs)
    io.write_textured(out_dir / (path.stem + ".glb"), result.mesh.vertices, result.mesh.faces,
                      result.uv, texture.checker_texture())
    return result, time.perf_counter() - start


def warm_up(out_dir):
    """One untimed run of every contender on a small synthetic mesh.

    Imports are outside the timings already; this also keeps first-call
    costs (lazily loaded modules, first factorizations) out of the first
    mesh's time, which otherwise depends on the alphabetical order.
    """
    from hlle_uv import synthetic

    vertices, faces, _ = synthetic.bent_strip_with_holes(n=2000)
    result = unwrap(vertices, faces)
    io.write_textured(out_dir / "warm_up.glb", result.mesh.vertices, result.mesh.faces,
                      result.uv, texture.checker_texture())
    uv, _ = peers.lscm(result.mesh.vertices, result.mesh.faces)
    peers.slim(result.mesh.vertices, result.mesh.faces, uv)


def peer_metrics(vertices, faces, uv):
    m = metrics.distortion_metrics(vertices, faces, uv,
                                   boundary_loops=topology.boundary_loops(faces))
    return {k: m[k] for k in ("stretch_l2", "area", "conformal", "flipped", "degenerate",
                              "boundary_intersections", "overlap")}


def transformed_copies(vertices, faces, seed=0):
    rng = np.random.default_rng(seed)
    rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(rot) < 0:
        rot[:, 0] *= -1
    centre = vertices.mean(axis=0)
    perm = rng.permutation(len(vertices))
    inverse = np.argsort(perm)
    yield "rigid", (vertices - centre) @ rot.T + [5.0, -2.0, 1.0], faces
    yield "scale 1e-3", vertices * 1e-3, faces
    yield "scale 1e3", vertices * 1e3, faces
    yield "shuffled", vertices[perm], inverse[faces][rng.permutation(len(faces))]


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--only", nargs="*", default=None)
    parser.add_argument("--transforms", action="store_true")
    parser.add_argument("--results", default="refine.json",
                        help="file name under benchmarks/results/ for the raw numbers")
    parser.add_argument("--no-docs", action="store_true",
                        help="leave docs/benchmarks.md alone (a partial or extra run)")
    args = parser.parse_args()
    paths = sorted(p for p in MESHES.iterdir() if p.suffix in {".obj", ".off", ".ply"})
    if args.only:
        paths = [p for p in paths if p.stem in args.only or p.name in args.only]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        warm_up(Path(tmp))
        for path in paths:
            ours_t, lscm_t, slim_t = [], [], []
            for _ in range(args.repeat):
                result, t = ours(path, Path(tmp))
                ours_t.append(t)
                v, f = result.mesh.vertices, result.mesh.faces
                uv_lscm, t = peers.lscm(v, f)
                lscm_t.append(t)
                uv_slim, t = peers.slim(v, f, uv_lscm)
                slim_t.append(t + lscm_t[-1])
            m = result.metrics
            row = {
                "mesh": path.name, "vertices": m["n_vertices"], "samples": m["n_samples"],
                "ours": {k: m[k] for k in ("stretch_l2", "area", "conformal", "flipped", "degenerate",
                                           "boundary_intersections", "branch_vertices", "overlap")},
                "ours_refine": m["refine"],
                "ours_stages": m["seconds"],
                "lscm": peer_metrics(v, f, uv_lscm), "slim": peer_metrics(v, f, uv_slim),
                "seconds": {"ours": statistics.median(ours_t), "lscm": statistics.median(lscm_t),
                            "slim": statistics.median(slim_t)},
            }
            if args.transforms:
                row["transforms"] = {}
                for label, tv, tf in transformed_copies(v, f):
                    r = unwrap(tv, tf)
                    row["transforms"][label] = {k: r.metrics[k] for k in
                                                ("flipped", "degenerate", "boundary_intersections",
                                                 "branch_vertices", "overlap", "stretch_l2")}
            rows.append(row)
            s = row["seconds"]
            print(f"{path.name:28s} V={row['vertices']:7d} ours {s['ours']:6.2f}s stretch "
                  f"{row['ours']['stretch_l2']:.4f} area {row['ours']['area']:.3f} flips "
                  f"{row['ours']['flipped']} bx {row['ours']['boundary_intersections']} | LSCM "
                  f"{s['lscm']:.2f}s {row['lscm']['stretch_l2']:.3f} area {row['lscm']['area']:.3f} | "
                  f"SLIM {s['slim']:.2f}s {row['slim']['stretch_l2']:.3f} | ratio "
                  f"{s['ours'] / s['slim']:.2f}", flush=True)
    out = HERE / "results"
    out.mkdir(exist_ok=True)
    (out / args.results).write_text(json.dumps(rows, indent=2, default=float) + "\n")
    if not args.no_docs:
        write_markdown(rows, args)


def _small(value):
    """Three decimals, or two significant digits below 0.001 (0.000 hides which is lower)."""
    return f"{value:.3f}" if value >= 1e-3 else f"{value:.1e}"


def write_markdown(rows, args):
    lines = [
        "## Refinement: hlle-uv against libigl LSCM and SLIM",
        "",
        "Generated by `python benchmarks/refine_vs_peers.py"
        + (f" --repeat {args.repeat}" if args.repeat > 1 else "") + f"` at commit {report.git_commit()} on a "
        "2-core virtual machine; all three run in the same process, alternating per mesh. Times are "
        "end to end for hlle-uv (load, map, write GLB) and LSCM+SLIM (SLIM starts from LSCM, "
        "20 iterations of symmetric Dirichlet, free boundary)"
        + (f", medians of {args.repeat} runs" if args.repeat > 1 else "") + ". stretch_l2 is "
        "Sander's L2 stretch after area normalization (1 = isometric); area is the "
        "area-weighted mean |log σ1σ2|.",
        "",
        "| mesh | V | ours s | SLIM s | ratio | ours stretch | SLIM stretch | LSCM stretch | ours area | LSCM area | ours flips | bnd. crossings | overlap |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        s = r["seconds"]
        lines.append(
            f"| {r['mesh']} | {r['vertices']:,} | {s['ours']:.2f} | {s['slim']:.2f} | "
            f"{s['ours'] / s['slim']:.2f} | {r['ours']['stretch_l2']:.4f} | "
            f"{r['slim']['stretch_l2']:.4f} | {r['lscm']['stretch_l2']:.3f} | "
            f"{_small(r['ours']['area'])} | {_small(r['lscm']['area'])} | {r['ours']['flipped']} | "
            f"{r['ours']['boundary_intersections']} | {r['ours']['overlap']:.2e} |")
    if any("transforms" in r for r in rows):
        lines += ["", "Transformed copies (flipped / degenerate / boundary crossings / overlap):",
                  "", "| mesh | rigid | scale 1e-3 | scale 1e3 | shuffled |", "|---|---|---|---|---|"]
        for r in rows:
            t = r.get("transforms", {})
            cells = [f"{t[k]['flipped']}/{t[k]['degenerate']}/{t[k]['boundary_intersections']}"
                     f"/{_small(t[k]['overlap']) if 'overlap' in t[k] else '—'}"
                     for k in ("rigid", "scale 1e-3", "scale 1e3", "shuffled") if k in t]
            lines.append(f"| {r['mesh']} | " + " | ".join(cells) + " |")
    section = "\n".join(lines) + "\n"
    report.write_section(section)


if __name__ == "__main__":
    main()
