"""Benchmark: how hlle-uv's end-to-end time grows with mesh size.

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

Families (speed that must hold on any kind of mesh): with ``--families``
the script instead runs, at every size, up to four families of meshes
(without it, the structured mode above is unchanged):

- ``structured``: the wave sheet above (every grid square split along the
  same diagonal), two holes, OBJ;
- ``mixed``: :func:`hlle_uv.synthetic.delaunay_wave_sheet_with_holes`, a
  jittered grid triangulated by Delaunay (diagonals either way) under
  ``z = 0.15 sin 3x cos 2y``, three holes, binary little-endian float32 PLY;
- ``cylinder``: :func:`hlle_uv.synthetic.cylinder_patch_with_holes`, a
  nearly developable 2 x 1 sheet rolled 90 degrees, three holes, OBJ;
- ``beetle``: the scan ``beetle_20k_11holes`` (``--beetle``) upsampled by
  midpoint subdivision ``--beetle-levels`` times (1, 2, 3: about 80k, 320k
  and 1.3M vertices; its sizes are those levels, not ``--sizes``), OBJ;
  skipped, and recorded as such, when the file is absent.

Each mesh is made (and each peer map measured) in a process of its own,
so this one stays small.  Per mesh and repeat, alternately, each its own
process under ``/usr/bin/time -v``:

- the installed ``hlle-uv`` command (``--command``; default: the one
  beside this Python) end to end: wall seconds, peak RSS, per-stage
  seconds (the metrics JSON's ``seconds``), ``stretch_l2``, ``flipped``,
  ``refine.path`` and the exit code (3: a quality gate failed);
- libigl LSCM (``peers.lscm``, reading the file with libigl): the
  process's wall seconds, as in the structured mode, and its solve seconds;
- Blender Minimum Stretch (``blender_peer.unwrap(..., "MINIMUM_STRETCH")``,
  what ``blender_peer.minimum_stretch`` runs): solve seconds only, the
  ``bpy.ops.uv.unwrap`` call.

The ratios are hlle-uv's median wall seconds over LSCM's median process
wall seconds and over Blender's median solve seconds.  A peer is skipped
(and recorded so) with ``--no-lscm`` / ``--no-blender`` or above
``--peer-max-vertices``; a peer run over ``--peer-timeout`` seconds is
killed.  The peers' stretch_l2 and flipped are measured on the last
run's map.  Results go to ``benchmarks/results/scale_families.json`` and
``.md`` (``--out``), rewritten after every mesh; ``docs/benchmarks.md``,
``scale.json`` and the plot are not touched.

    python benchmarks/scale.py --families --repeat 3                # all four, 10k, 100k, 1M
    python benchmarks/scale.py --families mixed --sizes 10000 --no-blender
    python benchmarks/scale.py --families --render                  # the .md again from the .json
"""

from __future__ import annotations

import argparse
import compileall
import json
import math
import os
import shlex
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

import report
from timing import time_v, write_ply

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
                              timeout=timeout, env=env, check=False)
    except subprocess.TimeoutExpired:
        return None
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd[0]} failed ({proc.returncode}): {proc.stderr.strip()[-500:]}")
    _, total, peak = time_v(proc.stderr)
    return total, peak, proc.stdout


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--timeout", type=float, default=900.0)
    parser.add_argument("--no-lscm", action="store_true", help="skip the libigl reference")
    parser.add_argument("--render", action="store_true",
                        help="only rewrite the docs section and plot from results/scale.json "
                             "(with --families: the .md from the families' .json)")
    families = parser.add_argument_group("families")
    families.add_argument("--families", nargs="*", choices=FAMILIES, metavar="FAMILY",
                          help=f"run these families instead (none named: all of {', '.join(FAMILIES)})")
    families.add_argument("--beetle", type=Path, default=BEETLE,
                          help="the scan the beetle family subdivides")
    families.add_argument("--beetle-levels", type=int, nargs="+", default=[1, 2, 3],
                          help="midpoint subdivisions of the beetle (its sizes)")
    families.add_argument("--no-blender", action="store_true", help="skip Blender Minimum Stretch")
    families.add_argument("--peer-timeout", type=float, default=900.0,
                          help="seconds after which a peer run is killed")
    families.add_argument("--peer-max-vertices", type=int, default=300_000,
                          help="skip the peers on larger meshes")
    families.add_argument("--command", type=Path, default=None,
                          help="the hlle-uv command (default: the one beside this Python)")
    families.add_argument("--label", default=None,
                          help="a note for the .md's heading, e.g. 'validation run'")
    families.add_argument("--out", type=Path, default=HERE / "results" / "scale_families",
                          help="results stem: writes STEM.json and STEM.md")
    args = parser.parse_args()
    if args.families is not None:
        run_families(args)
        return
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
        (f"Generated by `python benchmarks/scale.py --repeat {args.repeat}` at commit {report.git_commit()} "
        "on a 2-core virtual machine. Open wave sheets with two holes; every run is its own process under "
        "`/usr/bin/time -v`, ours and LSCM alternating. Wall seconds and peak RSS are medians "
        f"of {args.repeat} runs; stage seconds are from the last run's metrics JSON. A run over "
        f"{args.timeout:.0f} s is killed (\"timeout\")."),
        "",
        ("| V | ours s | ours peak MiB | LSCM s | LSCM peak MiB | ratio | flipped | bnd. crossings "
        "| stretch_l2 | stages (s) |"),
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
    lines += ["", (f"Growth exponent between the two largest sizes that finished: ours "
              f"α = {fmt(alpha)}, LSCM α = {fmt(alpha_lscm)}."), "",
              "![time against vertices, log-log](images/scale.png)", ""]
    report.write_section("\n".join(lines))


# --------------------------------------------------------------------------- families

FAMILIES = ("structured", "mixed", "cylinder", "beetle")
BEETLE = REPO.parent / "shared" / "meshes" / "open" / "beetle_20k_11holes.off"
#: Stage order of the tables; stages not listed follow in the JSON's order.
STAGE_ORDER = ("check", "sample", "hlle", "prepare", "extend", "normalize", "coarse", "refine",
               "refine_direct", "tutte", "place", "metrics")
PEERS = ("lscm", "blender_ms")
PEER_LABELS = {"lscm": "libigl LSCM", "blender_ms": "Blender Minimum Stretch"}

# One peer run in a process of its own (so that it can be timed out and
# measured by /usr/bin/time): read the file with libigl, solve, save the
# map for measure_peer and the solve's numbers as JSON.
PEER_SCRIPT = """
import json, sys, time
sys.path.insert(0, {bench!r})
import numpy as np
import igl
name, mesh, uv_path, json_path = sys.argv[1:5]
start = time.perf_counter()
vertices, faces = igl.read_triangle_mesh(mesh)
record = {{"load_s": time.perf_counter() - start}}
if name == "lscm":
    import peers
    uv, record["solve_s"] = peers.lscm(vertices, faces)
else:
    import blender_peer
    try:
        uv, record["solve_s"], info = blender_peer.unwrap(vertices, faces, "MINIMUM_STRETCH")
    except blender_peer.BlenderSplitError as exc:
        uv, record["error"] = None, str(exc)
    else:
        record.update(failed=info["failed"], islands=info["islands"], reports=info["reports"][-5:])
if uv is not None:
    np.save(uv_path, np.asarray(uv, dtype=np.float64))
with open(json_path, "w") as out:
    json.dump(record, out)
"""


def midpoint_subdivide(vertices, faces):
    """Split every triangle into four at its edge midpoints (no smoothing).

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int

    Returns
    -------
    vertices : (n + e, 3) float64
        The input's vertices first, unchanged, then one per edge (``e``
        edges), its midpoint.
    faces : (4 m, 3) int64
        Oriented as the triangles they split: the corner triangles of all
        faces, then the middle ones.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    n, m = len(vertices), len(faces)
    # Edge k of face j (k = 01, 12, 20) is row k * m + j.
    a = faces.T.reshape(-1)
    b = faces[:, [1, 2, 0]].T.reshape(-1)
    key = np.minimum(a, b) * n + np.maximum(a, b)
    unique, inverse = np.unique(key, return_inverse=True)
    mid = n + inverse.reshape(3, m)
    lo, hi = unique // n, unique % n
    new_vertices = np.concatenate([vertices, 0.5 * (vertices[lo] + vertices[hi])])
    v0, v1, v2 = faces.T
    m01, m12, m20 = mid
    new_faces = np.concatenate([np.stack(t, axis=1) for t in
                                ((v0, m01, m20), (v1, m12, m01), (v2, m20, m12), (m01, m12, m20))])
    return new_vertices, new_faces


def make_family_mesh(family, size, path, beetle=None):
    """Write one family's mesh to ``path``; its facts.  Runs in a process of its own.

    ``size`` is the vertex count asked for, or for ``beetle`` the number of
    subdivisions.
    """
    from hlle_uv import synthetic
    from hlle_uv.geometry import topology

    start = time.perf_counter()
    facts = {}
    if family == "structured":
        vertices, faces, _ = synthetic.wave_sheet_with_holes(n=size, holes=2)
    elif family == "mixed":
        vertices, faces, _ = synthetic.delaunay_wave_sheet_with_holes(n=size, holes=3, seed=0)
    elif family == "cylinder":
        vertices, faces, _ = synthetic.cylinder_patch_with_holes(n=size, holes=3, seed=0)
    elif family == "beetle":
        from hlle_uv import formats as io

        mesh = io.load_mesh(beetle)
        vertices, faces = mesh.vertices, mesh.faces
        facts.update(source=str(beetle), source_vertices=len(vertices), repairs=list(mesh.repairs))
        for _ in range(size):
            vertices, faces = midpoint_subdivide(vertices, faces)
    else:
        raise ValueError(f"unknown family {family!r}")
    facts["generate_s"] = round(time.perf_counter() - start, 3)
    if Path(path).suffix == ".ply":
        write_ply(path, vertices, faces)
    else:
        write_obj(path, vertices, faces)
    facts.update(vertices=len(vertices), faces=len(faces),
                 boundary_loops=len(topology.boundary_loops(faces)),
                 file_mib=round(Path(path).stat().st_size / 2**20, 1))
    return facts


def measure_peer(mesh_path, uv_path):
    """stretch_l2, flipped, ... of a peer's per-vertex map.  Runs in a process of its own.

    The map is mirrored first when its UV triangles turn clockwise overall
    (a peer's orientation is arbitrary) and moved into the unit square.
    """
    from hlle_uv import formats as io
    from hlle_uv.geometry import topology
    from hlle_uv.metrics import distortion as metrics

    mesh = io.load_mesh(mesh_path)
    uv = np.load(uv_path)
    if uv.shape != (mesh.n_vertices, 2):
        return {"error": f"map of shape {uv.shape} for {mesh.n_vertices} vertices"}
    if not np.isfinite(uv).all():
        return {"finite": False}
    f = mesh.faces
    e1, e2 = uv[f[:, 1]] - uv[f[:, 0]], uv[f[:, 2]] - uv[f[:, 0]]
    mirrored = bool((e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum() < 0)
    if mirrored:
        uv[:, 0] = -uv[:, 0]
    lo, span = uv.min(axis=0), float(np.ptp(uv, axis=0).max())
    if span > 0:
        uv = (uv - lo) / span
    m = metrics.distortion_metrics(mesh.vertices, f, uv,
                                   boundary_loops=topology.boundary_loops(f))
    out = {k: m.get(k) for k in ("stretch_l2", "area", "flipped", "degenerate",
                                 "boundary_intersections", "overlap")}
    out.update(finite=True, mirrored=mirrored)
    return out


def in_own_process(function, *args):
    """``function(*args)`` in a fresh spawned process: its memory goes back when it returns."""
    import concurrent.futures
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(1, mp_context=context) as pool:
        return pool.submit(function, *args).result()


def run_process(cmd, timeout, env):
    """``cmd`` under ``/usr/bin/time -v`` in its own session; killed after ``timeout`` s.

    Returns a dict: ``exit`` (None on timeout), ``timeout``, ``wall``
    (time's, or our clock's on timeout), ``peak_mib``, ``stderr_last``.
    """
    start = time.perf_counter()
    proc = subprocess.Popen(["/usr/bin/time", "-v", *map(str, cmd)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    try:
        _, stderr = proc.communicate(timeout=timeout)
        timed_out = False
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # its own session: time and the command
        _, stderr = proc.communicate()
        timed_out = True
    elapsed = time.perf_counter() - start
    own, wall, rss = time_v(stderr)
    lines = [line for line in own.splitlines() if line.strip()]
    return {"exit": None if timed_out else proc.returncode, "timeout": timed_out,
            "wall": round(wall if wall is not None and not timed_out else elapsed, 3),
            "peak_mib": None if rss is None else round(rss, 1),
            "stderr_last": lines[-1][-300:] if lines else ""}


def run_hlle_uv(command, mesh_path, work, timeout, env):
    """One run of the command, end to end, with what its metrics JSON says."""
    out, mjson = work / "out.glb", work / "metrics.json"
    mjson.unlink(missing_ok=True)
    record = run_process([command, mesh_path, "-o", out, "--metrics", mjson, "-q"], timeout, env)
    if mjson.exists():
        m = json.loads(mjson.read_text())
        record.update(seconds=m.get("seconds"), path=(m.get("refine") or {}).get("path"),
                      n_samples=m.get("n_samples"),
                      **{k: m.get(k) for k in ("stretch_l2", "area", "flipped", "degenerate",
                                               "boundary_intersections", "overlap")})
    return record


def run_peer(name, script, mesh_path, work, timeout, env):
    """One peer run: process wall and peak RSS, load and solve seconds; the map saved."""
    uv_path, out_json = work / f"{name}.npy", work / f"{name}.json"
    for old in (uv_path, out_json):
        old.unlink(missing_ok=True)
    record = run_process([sys.executable, script, name, mesh_path, uv_path, out_json], timeout, env)
    if out_json.exists():
        record.update(json.loads(out_json.read_text()))
    return record


def _median(values):
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def _ok(run):
    return run is not None and not run["timeout"] and run["exit"] in (0, 3) and "error" not in run


def summarize_ours(runs):
    done = [r for r in runs if _ok(r) and r.get("seconds")]
    stages = {}
    for r in done:
        for k, v in r["seconds"].items():
            stages.setdefault(k, []).append(v)
    last = done[-1] if done else {}
    return {"wall": _median([r["wall"] for r in done]), "peak_mib": _median([r["peak_mib"] for r in done]),
            "stages": {k: round(statistics.median(v), 4) for k, v in stages.items()},
            "finished": len(done), "timeouts": sum(r["timeout"] for r in runs),
            **{k: last.get(k) for k in ("stretch_l2", "flipped", "boundary_intersections", "path",
                                        "n_samples")},
            "exits": sorted({r["exit"] for r in runs if r["exit"] is not None})}


def summarize_peer(runs):
    """Medians of the runs that solved: a failed Blender solve gives up early, no time to beat."""
    done = [r for r in runs if _ok(r) and r.get("solve_s") is not None and not r.get("failed")]
    return {"wall": _median([r["wall"] for r in done]), "solve": _median([r["solve_s"] for r in done]),
            "peak_mib": _median([r["peak_mib"] for r in done]), "finished": len(done),
            "timeouts": sum(r["timeout"] for r in runs),
            "failed": sum(bool(r.get("failed")) for r in runs)}


def _versions():
    from importlib import metadata

    out = {}
    for dist in ("hlle-uv", "libigl", "bpy", "numpy", "scipy"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def _checkout():
    def git(*a):
        return subprocess.run(["git", *a], capture_output=True, text=True, cwd=REPO,
                              check=False).stdout.strip()
    return {"commit": report.git_commit(),
            "dirty": bool(git("status", "--porcelain", "--untracked-files=no"))}


def family_meshes(args):
    """(family, size, file suffix) for every mesh of the run, in order."""
    for family in args.families or FAMILIES:
        sizes = args.beetle_levels if family == "beetle" else args.sizes
        if family == "beetle" and not args.beetle.exists():
            sizes = sizes[:1]  # one row says it is skipped
        for size in sizes:
            yield family, size, ".ply" if family == "mixed" else ".obj"


def run_families(args):
    stem = args.out
    if args.render:
        doc = json.loads(stem.with_suffix(".json").read_text())
        stem.with_suffix(".md").write_text(families_markdown(doc))
        return
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # see main()
    compileall.compile_dir(str(REPO / "hlle_uv"), quiet=1)
    command = args.command or Path(sys.executable).with_name("hlle-uv")
    peers_on = [p for p in PEERS if not (p == "lscm" and args.no_lscm)
                and not (p == "blender_ms" and args.no_blender)]
    doc = {"date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), **_checkout(), "label": args.label,
           "argv": sys.argv[1:],
           "command": str(command), "versions": _versions(), "cpus": os.cpu_count(),
           "loadavg_start": [round(x, 2) for x in os.getloadavg()],
           "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
           "rows": []}
    stem.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        script = tmp / "peer_run.py"
        script.write_text(PEER_SCRIPT.format(bench=str(HERE)))
        work = tmp / "work"
        work.mkdir()
        # Untimed: every command once on a small mesh (shared libraries read, caches warm).
        warm = tmp / "warm.obj"
        in_own_process(make_family_mesh, "cylinder", 2000, warm)
        run_hlle_uv(command, warm, work, 300, env)
        for name in peers_on:
            run_peer(name, script, warm, work, 300, env)
        for family, size, suffix in family_meshes(args):
            row = {"family": family, "size": size}
            if family == "beetle":
                row["level"] = size
                if not args.beetle.exists():
                    row["skipped"] = f"{args.beetle} is absent"
                    print(f"{family}: skipped ({row['skipped']})", flush=True)
                    doc["rows"].append(row)
                    continue
            mesh_path = tmp / f"{family}_{size}{suffix}"
            row.update(in_own_process(make_family_mesh, family, size, mesh_path, args.beetle))
            row["format"] = "binary little-endian float32 PLY" if suffix == ".ply" else "OBJ"
            runs = {"hlle_uv": [], **{p: [] for p in peers_on}}
            skip = {}
            for p in PEERS:
                if p not in peers_on:
                    skip[p] = "--no-lscm" if p == "lscm" else "--no-blender"
                elif row["vertices"] > args.peer_max_vertices:
                    skip[p] = f"{row['vertices']:,} vertices > --peer-max-vertices {args.peer_max_vertices:,}"
            for _ in range(args.repeat):
                runs["hlle_uv"].append(run_hlle_uv(command, mesh_path, work, args.timeout, env))
                for p in peers_on:
                    if p not in skip:
                        runs[p].append(run_peer(p, script, mesh_path, work, args.peer_timeout, env))
            row["hlle_uv"] = {"runs": runs["hlle_uv"], **summarize_ours(runs["hlle_uv"])}
            for p in PEERS:
                if p in skip:
                    row[p] = {"skipped": skip[p]}
                    continue
                row[p] = {"runs": runs[p], **summarize_peer(runs[p])}
                uv_path = work / f"{p}.npy"
                if runs[p] and _ok(runs[p][-1]) and uv_path.exists():
                    row[p]["quality"] = in_own_process(measure_peer, mesh_path, uv_path)
                uv_path.unlink(missing_ok=True)
            doc["rows"].append(row)
            print(families_line(row), flush=True)
            # Written after every mesh: a long sweep that dies keeps what it measured.
            doc["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
            stem.with_suffix(".json").write_text(json.dumps(doc, indent=2) + "\n")
            stem.with_suffix(".md").write_text(families_markdown(doc))
    doc["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
    stem.with_suffix(".json").write_text(json.dumps(doc, indent=2) + "\n")
    stem.with_suffix(".md").write_text(families_markdown(doc))
    print(families_markdown(doc))


def _cell(x, digits=2):
    return "—" if x is None else f"{x:.{digits}f}"


def _wall_cell(summary):
    """Median wall seconds, or why there is none."""
    if summary.get("skipped"):
        return "skipped"
    if summary["wall"] is None:
        return "timeout" if summary["timeouts"] else "failed"
    note = f" ({summary['timeouts']} timeout)" if summary["timeouts"] else ""
    return f"{summary['wall']:.2f}{note}"


def _text(x):
    return "—" if x is None else str(x)


def _solve_cell(summary):
    """Median solve seconds, or why there is none."""
    if summary.get("skipped"):
        return "skipped"
    if summary["solve"] is None:
        return "timeout" if summary["timeouts"] else "failed"
    note = "".join(f" ({summary[k]} {k[:-1] if k == 'timeouts' else k})"
                   for k in ("timeouts", "failed") if summary.get(k))
    return f"{summary['solve']:.2f}{note}"


def _ratio(ours, peer, key):
    if ours.get("wall") is None or peer.get(key) is None or not peer[key]:
        return "—"
    return f"{ours['wall'] / peer[key]:.2f}"


def _stages(stages):
    keys = [k for k in STAGE_ORDER if k in stages] + \
        [k for k in stages if k not in STAGE_ORDER and k != "total"]
    return ", ".join(f"{k} {stages[k]:.2f}" for k in keys)


def families_line(row):
    o = row["hlle_uv"]
    peers_text = "; ".join(
        f"{p} " + ("skipped" if row[p].get("skipped") else
                   f"wall {_cell(row[p]['wall'])} s solve {_cell(row[p]['solve'])} s")
        for p in PEERS)
    return (f"{row['family']:10s} V={row['vertices']:8d} ours {_cell(o['wall'])} s "
            f"{_cell(o['peak_mib'], 0)} MiB path {o['path']} stretch {_cell(o['stretch_l2'], 4)} "
            f"flipped {o['flipped']} | {peers_text}")


def families_markdown(doc):
    a = doc["args"]
    title = "# Scale families: hlle-uv against libigl LSCM and Blender Minimum Stretch"
    if doc.get("label"):
        title += f" ({doc['label']})"
    v = doc["versions"]
    lines = [
        title, "",
        (f"Generated by `python benchmarks/scale.py {shlex.join(doc['argv'])}` at commit {doc['commit']}"
        f"{' (dirty)' if doc['dirty'] else ''} on {doc['date']}, {doc['cpus']} cores, load average "
        f"{doc['loadavg_start'][0]} at the start and {doc.get('loadavg_end', ['?'])[0]} at the end "
        f"(hlle-uv {v['hlle-uv']}, libigl {v['libigl']}, bpy {v['bpy']}). The families and how "
        "they are run: the docstring of `benchmarks/scale.py`."), "",
        (f"Every run is its own process under `/usr/bin/time -v`, hlle-uv and the peers alternating, "
        f"{a['repeat']} of each per mesh; medians. \"ours s\" is the installed command end to end "
        "(load, map, write GLB, metrics); \"LSCM s\" is the LSCM process's wall time (Python "
        "start, libigl read, solve), \"MS solve s\" Blender's `bpy.ops.uv.unwrap` call alone. "
        "×LSCM and ×MS: ours over the peer's. Stages: the medians of the metrics JSON's "
        f"`seconds`. Peers are skipped above {a['peer_max_vertices']:,} vertices; a run over "
        f"{a['timeout']:.0f} s (peers: {a['peer_timeout']:.0f} s) is killed."), "",
        ("| family | V | F | ours s | peak MiB | stretch_l2 | flipped | path | LSCM s | ×LSCM "
        "| MS solve s | ×MS | stages (s) |"),
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    quality = []
    for r in doc["rows"]:
        name = r["family"] + (f" ×{r['level']}" if "level" in r else "")
        if r.get("skipped"):
            lines.append(f"| {name} | — | — | skipped: {r['skipped']} |" + " |" * 9)
            continue
        o, ls, ms = r["hlle_uv"], r["lscm"], r["blender_ms"]
        exits = "" if set(o["exits"]) <= {0} else f" (exit {', '.join(map(str, o['exits']))})"
        lines.append(
            f"| {name} | {r['vertices']:,} | {r['faces']:,} | {_wall_cell(o)}{exits} | "
            f"{_cell(o['peak_mib'], 0)} | {_cell(o['stretch_l2'], 4)} | {_text(o['flipped'])} | "
            f"{_text(o['path'])} | "
            f"{_wall_cell(ls)} | {_ratio(o, ls, 'wall')} | "
            f"{_solve_cell(ms)} | "
            f"{_ratio(o, ms, 'solve')} | {_stages(o['stages'])} |")
        q = []
        for p in PEERS:
            pq = r[p].get("quality") or {}
            q.append(f"{_cell(pq.get('stretch_l2'), 4)} | {pq.get('flipped', '—')}")
        quality.append(f"| {name} | {r['vertices']:,} | {_cell(o['stretch_l2'], 4)} | {_text(o['flipped'])} | "
                       + " | ".join(q) + " |")
    skipped = sorted({f"{PEER_LABELS[p]}: {r[p]['skipped']}" for r in doc["rows"] if not r.get("skipped")
                      for p in PEERS if r[p].get("skipped")})
    if skipped:
        lines += ["", "Skipped peers: " + "; ".join(skipped) + "."]
    lines += ["", ("Maps (peers measured on their last run's map, mirrored if clockwise; "
              "stretch_l2 is Sander's L2 stretch after area normalization, 1 = isometric):"), "",
              ("| family | V | ours stretch_l2 | ours flipped | LSCM stretch_l2 | LSCM flipped "
              "| MS stretch_l2 | MS flipped |"), "|---|---|---|---|---|---|---|---|", *quality, ""]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
