"""Benchmark of the guaranteed flip-free path: every genus-0 reference mesh.

How to run it (from the repository, with the venv's ``bench`` extra,
which brings ``bpy`` on Python 3.11)::

    .venv/bin/python benchmarks/genus0.py --peers-only          # Blender + LSCM targets only
    .venv/bin/python benchmarks/genus0.py                       # the full benchmark, 1.5-2 hours
    .venv/bin/python benchmarks/genus0.py --hlle-uv /other/checkout/.venv/bin/hlle-uv \\
        --repeat 3 --only beetle --no-transforms --timeout 900

It takes every mesh of ``../shared/meshes/open`` and ``../shared/meshes/hard``
(or ``$HLLE_UV_SHARED_MESHES``) and, for each one of genus 0, four
transformed copies written as binary PLY into a temporary folder: a rigid
motion (random rotation, translation by 10x the bounding-box diagonal),
uniform scales 1e-3 and 1e3, and a shuffle of the vertex order (faces
re-indexed) and of the face order.  For the original and each copy it runs,
alternating, the installed ``hlle-uv`` command (``--hlle-uv``, default the
console script beside this Python) as a subprocess under ``/usr/bin/time -v``
(``hlle-uv MESH -o OUT.obj --metrics M.json``: exit code, wall seconds,
peak RSS, the last stderr line, and the metrics JSON), then Blender's
Minimum Stretch and Angle Based unwraps (``benchmarks/blender_peer.py``)
and libigl's LSCM (``benchmarks/peers.py``) on the same arrays, in this
process.  The peers' maps are measured with the function hlle-uv's own
metrics use, :func:`hlle_uv.metrics.distortion.distortion_metrics` with the boundary
loops, after a uniform fit into the unit square (``overlap`` is measured
there) and, for a map mirrored as a whole (negative total UV area), a
mirror back.  Meshes of genus above 0 are run through ``hlle-uv`` once and
are expected to be refused (exit 1, nothing written).

Peer times are the solve only: the ``bpy.ops.uv.unwrap`` call (which also
averages and packs the island) and ``igl.lscm`` with its boundary loop.
hlle-uv's time is its whole process (load, map, write OBJ + texture).

Acceptance items, per mesh and copy:

- (a) exit 0 and ``flipped == degenerate == boundary_intersections == 0``,
  ``overlap == 0``;
- (b) ``stretch_l2`` <= Blender Minimum Stretch's, and ``area`` (area
  distortion) <= LSCM's (within ``TIE`` = 1e-9);
- (c) time: from 10k vertices, at most 0.5x Blender Minimum Stretch's
  solve time and at most 60 s per 100k vertices; below 10k, at most 5 s.

It writes ``benchmarks/results/genus0.json`` (every raw number) and
``genus0.md``; with ``--peers-only`` (only the untransformed meshes, no
hlle-uv) ``genus0_peers.json`` and ``genus0_peers.md``.  Times are medians of
``--repeat`` runs; a hlle-uv run over ``--timeout`` seconds is killed
(its process group) and recorded as a timeout.  A run that fails with an
import error (the command's installation was being changed: an editable
install of a checkout someone works in) is retried after a minute, at most
five times, and each run records the checkout's commit before and after.
``--resume`` measures only the rows missing from the results file;
``--render`` writes the tables again from it.
"""

from __future__ import annotations

import os

# As the hlle-uv command does (see hlle_uv.cli): one BLAS thread.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import datetime
import importlib.metadata
import json
import math
import re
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

import blender_peer
import peers
import report
from timing import time_v, write_ply

from hlle_uv import formats as io
from hlle_uv.errors import InputError
from hlle_uv.geometry import (
    checks,
    topology,
)
from hlle_uv.metrics import distortion as metrics

SHARED = Path(os.environ.get("HLLE_UV_SHARED_MESHES") or REPO.parent / "shared" / "meshes")
KINDS = ("open", "hard")
SUFFIXES = {".obj", ".off", ".ply", ".stl", ".glb", ".gltf"}
COPIES = ("original", "rigid", "scale 1e-3", "scale 1e3", "shuffled")
METRIC_KEYS = ("stretch_l2", "stretch_linf", "area", "conformal", "flipped", "degenerate",
               "boundary_intersections", "branch_vertices", "overlap", "uv_fill")
PEERS = ("blender_ms", "blender_ab", "lscm")
#: (b) counts values within this of the peer's as ties, no wider: the
#: acceptance item is "at most LSCM's", and a tolerance chosen so that a
#: known failure passes would hide it (maze shuffled: 3.9e-8 against
#: LSCM's 3.2e-8, both rounding noise, is reported as a failure).
TIE = 1e-9


# --------------------------------------------------------------------------- meshes

def discover(only):
    """Every reference mesh: (kind, path, mesh or None, genus, loops, error)."""
    found = []
    for kind in KINDS:
        folder = SHARED / kind
        if not folder.is_dir():
            continue
        for path in sorted(folder.iterdir()):
            if path.suffix.lower() not in SUFFIXES:
                continue
            if only and not any(o in path.name for o in only):
                continue
            mesh = io.load_mesh(path)
            edges = topology.edge_counts(mesh.faces)
            genus, loops = checks.surface_genus(mesh.faces, len(mesh.vertices), edges)
            entry = {"kind": kind, "path": path, "genus": int(genus), "loops": int(loops),
                     "mesh": None, "error": None}
            if genus == 0:
                try:
                    entry["mesh"] = checks.checked_surface(mesh)[0]
                except InputError as exc:
                    entry["error"] = str(exc)
            found.append(entry)
    return found


def transformed_copies(vertices, faces, seed=0):
    """(label, vertices, faces) for the four copies; the original is not included."""
    rng = np.random.default_rng(seed)
    rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(rot) < 0:
        rot[:, 0] *= -1
    diagonal = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    direction = rng.normal(size=3)
    shift = 10.0 * diagonal * direction / np.linalg.norm(direction)
    yield "rigid", vertices @ rot.T + shift, faces
    yield "scale 1e-3", vertices * 1e-3, faces
    yield "scale 1e3", vertices * 1e3, faces
    perm = rng.permutation(len(vertices))  # new vertex i is old perm[i]
    inverse = np.argsort(perm)
    yield "shuffled", vertices[perm], inverse[faces][rng.permutation(len(faces))]


# --------------------------------------------------------------------------- hlle-uv

#: A run that fails like this did not get to judge the mesh: the command's
#: installation was being changed (an editable install rebuilt by a
#: colleague).  It is retried after RETRY_SECONDS, at most RETRIES times.
BROKEN_INSTALL = re.compile(r"ModuleNotFoundError|ImportError|cannot import name|"
                            r"No such file or directory: .*\.venv")
RETRIES, RETRY_SECONDS = 5, 60.0


def checkout_state(command):
    """(short commit, dirty) of the git checkout the command is installed from, or (None, None)."""
    here = Path(command).resolve().parent
    for folder in (here, *here.parents):
        if (folder / ".git").exists():
            def git(*a, folder=folder):
                return subprocess.run(["git", "-C", str(folder), *a], capture_output=True,
                                      text=True, check=False).stdout.strip()
            return (git("rev-parse", "--short", "HEAD") or None,
                    bool(git("status", "--porcelain", "--untracked-files=no")))
    return None, None


def run_hlle_uv(command, mesh_path, out_dir, timeout):
    """:func:`run_once`, retried while the command's installation is broken."""
    attempts = []
    while True:
        before = checkout_state(command)
        started = datetime.datetime.now().isoformat(timespec="seconds")
        record = run_once(command, mesh_path, out_dir, timeout)
        after = checkout_state(command)
        record.update(started=started, commit=before[0], dirty=before[1],
                      commit_after=after[0], dirty_after=after[1])
        broken = (record["exit"] not in (0, 3) and not record["timeout"]
                  and BROKEN_INSTALL.search(record["stderr_all"]))
        if not broken or len(attempts) >= RETRIES:
            record["broken_install_attempts"] = attempts
            return record
        attempts.append({k: record[k] for k in ("started", "commit", "exit", "stderr_last")})
        print(f"  hlle-uv broken installation (exit {record['exit']}: {record['stderr_last']}); "
              f"retrying in {RETRY_SECONDS:.0f} s", flush=True)
        time.sleep(RETRY_SECONDS)


def run_once(command, mesh_path, out_dir, timeout):
    """One run of the command in an empty folder; every number it gives."""
    out_dir.mkdir(parents=True, exist_ok=True)
    for old in out_dir.iterdir():
        old.unlink()
    out, mjson = out_dir / "out.obj", out_dir / "m.json"
    cmd = ["/usr/bin/time", "-v", str(command), str(mesh_path), "-o", str(out),
           "--metrics", str(mjson)]
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        _stdout, stderr = proc.communicate(timeout=timeout)
        timed_out = False
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # our own session: time and hlle-uv
        _stdout, stderr = proc.communicate()
        timed_out = True
    elapsed = time.perf_counter() - start
    own, wall, rss = time_v(stderr)
    lines = [line for line in own.splitlines() if line.strip()]
    record = {
        "exit": None if timed_out else proc.returncode,
        "timeout": timed_out,
        "seconds": wall if wall is not None else elapsed,
        "peak_mib": rss,
        "stderr_last": lines[-1] if lines else "",
        "stderr_lines": len(lines),
        "stderr_all": own[-4000:],
        "written": sorted(p.name for p in out_dir.iterdir()),
        "metrics": None,
    }
    if mjson.exists():
        m = json.loads(mjson.read_text())
        record["metrics"] = {k: m.get(k) for k in METRIC_KEYS + ("n_vertices", "n_faces",
                                                                 "n_samples", "seams", "charts")}
        record["metrics"]["refine"] = m.get("refine")
        record["metrics"]["stage_seconds"] = m.get("seconds")
    return record


# --------------------------------------------------------------------------- peers

def measure(vertices, faces, uv, loops):
    """distortion_metrics of a peer's per-vertex map, mirrored back if needed, in [0,1]^2."""
    uv = np.array(uv, dtype=np.float64)
    e1 = uv[faces[:, 1]] - uv[faces[:, 0]]
    e2 = uv[faces[:, 2]] - uv[faces[:, 0]]
    signed = float((e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum())
    mirrored = signed < 0
    if mirrored:
        uv[:, 0] = -uv[:, 0]
    finite = np.isfinite(uv).all()
    if finite:
        lo, hi = uv.min(axis=0), uv.max(axis=0)
        span = float((hi - lo).max())
        if span > 0:
            uv = (uv - lo) / span
    if not finite:
        return {"finite": False, "mirrored": mirrored}
    m = metrics.distortion_metrics(vertices, faces, uv, boundary_loops=loops)
    out = {k: m[k] for k in METRIC_KEYS}
    out.update(finite=True, mirrored=mirrored)
    return out


def run_peer(name, vertices, faces, loops):
    """One peer on one mesh: its metrics, solve seconds and notes."""
    record = {"seconds": None, "error": None}
    try:
        if name == "lscm":
            uv, seconds = peers.lscm(vertices, faces)
            info = {}
        else:
            method = "MINIMUM_STRETCH" if name == "blender_ms" else "ANGLE_BASED"
            uv, seconds, info = blender_peer.unwrap(vertices, faces, method)
    except blender_peer.BlenderSplitError as exc:
        record["error"] = str(exc)
        return record
    record["seconds"] = seconds
    record["blender"] = info or None
    record.update(measure(vertices, faces, uv, loops))
    return record


def warm_up(command, tmp):
    """Untimed: each peer on a small synthetic mesh, the command on a bundled sample."""
    from hlle_uv import synthetic

    vertices, faces, _ = synthetic.bent_strip_with_holes(n=2000)
    loops = topology.boundary_loops(faces)
    for name in PEERS:
        run_peer(name, vertices, faces, loops)
    if command is not None:
        run_hlle_uv(command, REPO / "sample_meshes" / "strip_7holes.obj", tmp / "warm", 120)


# --------------------------------------------------------------------------- acceptance

def _zero(value):
    return value is not None and value == 0


def peer_failed(peer, n_faces):
    """Blender reported that it could not solve the island, or every UV triangle collapsed."""
    if not peer or peer.get("error"):
        return False
    if (peer.get("blender") or {}).get("failed"):
        return True
    return peer.get("degenerate") is not None and peer["degenerate"] == n_faces


def acceptance(row):
    """Pass/fail of items (a), (b), (c) for one mesh and copy (None: not measurable)."""
    h = row.get("hlle_uv")
    if h is None:
        return {}
    m = h["metrics"] or {}
    ok_a = (h["exit"] == 0 and all(_zero(m.get(k)) for k in
                                   ("flipped", "degenerate", "boundary_intersections"))
            and _zero(m.get("overlap")))
    ms, lscm = row["peers"].get("blender_ms", {}), row["peers"].get("lscm", {})
    ok_b = None
    if m.get("stretch_l2") is not None and m.get("area") is not None:
        ms_s = ms.get("stretch_l2")
        ls_a = lscm.get("area")
        ms_s = math.inf if ms_s is None or (ms and ms.get("degenerate")) else ms_s
        ls_a = math.inf if ls_a is None else ls_a
        ok_b = bool(m["stretch_l2"] <= ms_s + TIE and m["area"] <= ls_a + TIE)
    else:
        ok_b = False
    v = row["vertices"]
    t = None if h["timeout"] else h["seconds"]
    limits = {}
    ms_failed = peer_failed(ms, row["faces"])
    if v < 10_000:
        limits["abs"] = 5.0
    else:
        # A failed solve's time (Blender gives up early) is no time to beat.
        if ms.get("seconds") is not None and not ms_failed:
            limits["vs_ms"] = 0.5 * ms["seconds"]
        limits["per_100k"] = 60.0 * v / 100_000
    ok_c = t is not None and all(t <= lim for lim in limits.values())
    return {"a": ok_a, "b": ok_b, "c": ok_c, "c_limits": limits, "ms_failed": ms_failed}


# --------------------------------------------------------------------------- reports

def _f(value, digits=4):
    if value is None:
        return "–"
    if isinstance(value, float) and not math.isfinite(value):
        return "inf"
    return f"{value:.{digits}f}"


def _sci(value):
    if value is None:
        return "–"
    return "0" if value == 0 else f"{value:.1e}"


def _g(value):
    """Small positive numbers with two significant digits, others with three decimals."""
    if value is None:
        return "–"
    if isinstance(value, float) and not math.isfinite(value):
        return "inf"
    return f"{value:.3f}" if abs(value) >= 1e-3 else f"{value:.1e}"


def _at(h):
    """The command's checkout commit during the run (* dirty; a → b when it moved)."""
    if not h.get("commit"):
        return "–"
    cell = h["commit"] + ("*" if h.get("dirty") else "")
    after = (h.get("commit_after") or "") + ("*" if h.get("dirty_after") else "")
    return cell if after in ("", cell) else f"{cell} → {after}"


def _ms_seconds(ms, n_faces):
    cell = _peer_cell(ms, "seconds", lambda x: _f(x, 2))
    return f"failed ({cell})" if peer_failed(ms, n_faces) else cell


def _pf(value):
    return "–" if value is None else ("pass" if value else "**fail**")


def _peer_cell(peer, key, fmt):
    if not peer:
        return "–"
    if peer.get("error"):
        return "split"
    if key in ("stretch_l2", "area") and peer.get("degenerate"):
        return f"inf ({peer['degenerate']} degenerate)"
    return fmt(peer.get(key))


def peers_markdown(doc):
    lines = [
        "# genus-0 meshes: Blender and libigl LSCM targets",
        "",
        f"`python benchmarks/genus0.py --peers-only` at commit {doc['commit']} "
        f"({doc['date']}, Blender {doc['bpy']}, libigl {doc['igl']}), on a 2-core virtual "
        "machine shared with other work. Solve seconds only (the `bpy.ops.uv.unwrap` call; "
        "`igl.lscm`)" + (f", medians of {doc['repeat']} runs" if doc["repeat"] > 1 else "")
        + ". Metrics from `hlle_uv.metrics.distortion.distortion_metrics` (boundary loops given) after a "
        "uniform fit into the unit square; a map mirrored as a whole is mirrored back first "
        f"({_mirrored(doc)}). Crossings: pairs of boundary edges that cross in UV; overlap: the "
        "fraction of covered texels (1024²) covered twice. A map with degenerate (zero-area, "
        "in Blender's float32 UVs) triangles has infinite stretch and area distortion. stretch_l2 is Sander's L2 stretch after area normalization "
        "(1 = isometric), area distortion the area-weighted mean |log σ1σ2|.",
        "",
        ("| mesh | V | Blender MS s | MS stretch_l2 | MS flipped | MS crossings | MS overlap | "
        "AB s | AB stretch_l2 | AB flipped | LSCM s | LSCM area distortion | LSCM stretch_l2 |"),
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in doc["rows"]:
        if row.get("copy") != "original" or not row.get("peers"):
            continue
        p = row["peers"]
        ms, ab, ls = p.get("blender_ms", {}), p.get("blender_ab", {}), p.get("lscm", {})
        lines.append(
            f"| {row['mesh']} | {row['vertices']:,} | {_ms_seconds(ms, row['faces'])} | "
            f"{_peer_cell(ms, 'stretch_l2', _f)} | {_peer_cell(ms, 'flipped', str)} | "
            f"{_peer_cell(ms, 'boundary_intersections', str)} | {_peer_cell(ms, 'overlap', _sci)} | "
            f"{_peer_cell(ab, 'seconds', lambda x: _f(x, 2))} | {_peer_cell(ab, 'stretch_l2', _f)} | "
            f"{_peer_cell(ab, 'flipped', str)} | {_peer_cell(ls, 'seconds', lambda x: _f(x, 2))} | "
            f"{_peer_cell(ls, 'area', _g)} | {_peer_cell(ls, 'stretch_l2', _f)} |")
    skipped = [f"{r['mesh']} (genus {r['genus']}, {r['loops']} loops)"
               for r in doc["rows"] if "copy" not in r]
    if skipped:
        lines += ["", "Not genus 0, left out: " + ", ".join(skipped) + "."]
    lines += _notes(doc)
    return "\n".join(lines) + "\n"


def full_markdown(doc):
    lines = [
        "# genus-0 acceptance benchmark: hlle-uv against Blender and libigl LSCM",
        "",
        f"`python benchmarks/genus0.py{doc['argv']}` at commit {doc['commit']} of this "
        f"script, hlle-uv command `{doc['hlle_uv']['command']}` (version "
        f"{doc['hlle_uv']['version']}, checkout commit {doc['hlle_uv']['commit']}"
        + (f" at the start, {doc['hlle_uv']['commit_after']} at the end"
           if doc["hlle_uv"].get("commit_after") not in (None, doc["hlle_uv"]["commit"]) else "")
        + "), "
        f"{doc['date']}, Blender {doc['bpy']}, libigl {doc['igl']}, on a 2-core virtual machine "
        "shared with other work. hlle-uv: its whole process under `/usr/bin/time -v` "
        "(load, map, write OBJ + checker), metrics from its `--metrics` JSON. Peers: solve "
        "seconds only, maps measured with the same `distortion_metrics` after a uniform fit "
        "into the unit square (a map mirrored as a whole mirrored back first)"
        + (f"; medians of {doc['repeat']} runs" if doc["repeat"] > 1 else "") + ".",
        "",
        ("\"at\": the commit of the command's checkout when it ran (* uncommitted changes in "
        "tracked files; an editable install runs that checkout's files as they are)."),
        "",
        ("Acceptance: (a) exit 0, flipped = degenerate = crossings = 0 and overlap = 0; "
        "(b) stretch_l2 ≤ Blender MS's and area distortion ≤ LSCM's (within 1e-9); "
        "(c) from 10k vertices "
        "≤ 0.5× Blender MS's solve time and ≤ 60 s per 100k vertices, below 10k ≤ 5 s."),
        "",
        ("| mesh | copy | V | at | exit | path | s | flipped | crossings | overlap | stretch_l2 | "
        "area distortion | Blender MS s | MS stretch_l2 | MS flipped | AB stretch_l2 | "
        "LSCM area distortion | (a) | (b) | (c) |"),
        "|---|---|---:|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|---|",
    ]
    for row in doc["rows"]:
        if "hlle_uv" not in row:
            continue
        h = row["hlle_uv"]
        m = h["metrics"] or {}
        p = row.get("peers", {})
        ms, ab, ls = p.get("blender_ms", {}), p.get("blender_ab", {}), p.get("lscm", {})
        acc = row.get("acceptance", {})
        exit_cell = "timeout" if h["timeout"] else str(h["exit"])
        path = (m.get("refine") or {}).get("path", "–") if m else "–"
        lines.append(
            f"| {row['mesh']} | {row['copy']} | {row['vertices']:,} | {_at(h)} | {exit_cell} | {path} | "
            f"{_f(h['seconds'], 1)} | {m.get('flipped', '–')} | "
            f"{m.get('boundary_intersections', '–')} | {_sci(m.get('overlap'))} | "
            f"{_f(m.get('stretch_l2'))} | {_g(m.get('area'))} | "
            f"{_ms_seconds(ms, row['faces'])} | {_peer_cell(ms, 'stretch_l2', _f)} | "
            f"{_peer_cell(ms, 'flipped', str)} | {_peer_cell(ab, 'stretch_l2', _f)} | "
            f"{_peer_cell(ls, 'area', _g)} | {_pf(acc.get('a'))} | {_pf(acc.get('b'))} | "
            f"{_pf(acc.get('c'))}{'†' if acc.get('ms_failed') and row['vertices'] >= 10_000 else ''} |")
    if any(r.get("acceptance", {}).get("ms_failed") for r in doc["rows"]):
        lines += ["", ("Blender MS \"failed\": Blender reported \"Unwrap failed to solve 1 of 1 "
                  "island(s)\" and left every UV at (0, 0) (its time is that of giving up); † (c) "
                  "is then judged by the 60 s per 100k vertices bound alone, and (b) holds against "
                  "its infinite stretch.")]
    refused = [r for r in doc["rows"] if "refused" in r]
    if refused:
        lines += ["", "Meshes of genus above 0, expected to be refused (exit 1, nothing written):",
                  "", "| mesh | genus | loops | exit | s | written | stderr |", "|---|---:|---:|---:|---:|---|---|"]
        for r in refused:
            h = r["refused"]
            lines.append(f"| {r['mesh']} | {r['genus']} | {r['loops']} | "
                         f"{'timeout' if h['timeout'] else h['exit']} | {_f(h['seconds'], 1)} | "
                         f"{', '.join(h['written']) or 'nothing'} | `{h['stderr_last']}` |")
    summary = doc.get("summary")
    if summary:
        lines += ["", "Summary (rows passing / rows):", ""]
        for item in ("a", "b", "c"):
            s = summary[item]
            lines.append(f"- ({item}) {s['pass']} / {s['rows']}"
                         + (f"; failing: {', '.join(s['failing'])}" if s["failing"] else ""))
    lines += _notes(doc)
    return "\n".join(lines) + "\n"


def _mirrored(doc):
    which = [f"{r['mesh']} {name}" for r in doc["rows"] if r.get("copy") == "original"
             for name, p in (r.get("peers") or {}).items() if p.get("mirrored")]
    return "mirrored: " + ", ".join(which) if which else "none was"


def _load(path):
    """A results file, with the JSON's null distortions read back as infinity."""
    doc = json.loads(path.read_text())
    for row in doc["rows"]:
        records = list((row.get("peers") or {}).values())
        for key in ("hlle_uv", "refused"):
            if row.get(key) and row[key].get("metrics"):
                records.append(row[key]["metrics"])
        for rec in records:
            if "stretch_l2" in rec or rec.get("finite"):
                for k in ("stretch_l2", "stretch_linf", "area", "conformal"):
                    if k in rec and rec[k] is None:
                        rec[k] = math.inf
    return doc


def _notes(doc):
    notes = [f"- Resumed (`--resume`) on {r['date']} at commit {r['commit']}."
             for r in doc.get("resumed", [])]
    for row in doc["rows"]:
        for key in ("hlle_uv", "refused"):
            for a in (row.get(key) or {}).get("broken_install_attempts") or []:
                notes.append(f"- {row['mesh']} ({row.get('copy', 'original')}): hlle-uv run at "
                             f"{a['started']} ({a['commit']}) retried, its installation was "
                             f"broken: exit {a['exit']}, `{a['stderr_last']}`")
    for row in doc["rows"]:
        for name, p in (row.get("peers") or {}).items():
            if p.get("error"):
                notes.append(f"- {row['mesh']} ({row['copy']}), {name}: {p['error']}")
            elif p.get("blender") and p["blender"].get("islands", 1) != 1:
                notes.append(f"- {row['mesh']} ({row['copy']}), {name}: "
                             f"{p['blender']['islands']} islands")
    return (["", "Notes:", ""] + notes) if notes else []


def summarize(rows):
    out = {}
    for item in ("a", "b", "c"):
        judged = [r for r in rows if r.get("acceptance", {}).get(item) is not None]
        failing = [f"{r['mesh']} ({r['copy']})" for r in judged if not r["acceptance"][item]]
        out[item] = {"rows": len(judged), "pass": len(judged) - len(failing), "failing": failing}
    return out


# --------------------------------------------------------------------------- main

def _command_facts(command):
    facts = {"command": str(command), "version": None, "commit": None, "dirty": None}
    try:
        facts["version"] = subprocess.run([str(command), "--version"], capture_output=True,
                                          text=True, timeout=60, check=False).stdout.strip() or None
    except (OSError, subprocess.TimeoutExpired):
        pass
    # The checkout the command is installed from: the folder holding its venv.
    facts["commit"], facts["dirty"] = checkout_state(command)
    return facts


def median_or_none(values):
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=1, help="median of N runs (default 1)")
    parser.add_argument("--only", nargs="*", default=None,
                        help="only meshes whose file name contains one of these substrings")
    parser.add_argument("--no-transforms", action="store_true", help="only the original meshes")
    parser.add_argument("--peers-only", action="store_true",
                        help="only Blender MS / AB and LSCM on the untransformed meshes")
    parser.add_argument("--hlle-uv", default=str(Path(sys.executable).parent / "hlle-uv"),
                        help="the hlle-uv command to run (default: this venv's)")
    parser.add_argument("--timeout", type=float, default=900.0,
                        help="seconds per hlle-uv run before it is killed (default 900)")
    parser.add_argument("--render", action="store_true",
                        help="only write the .md again from the results file")
    parser.add_argument("--resume", action="store_true",
                        help="keep the rows of the results file already there and measure "
                             "only the missing ones (a run stopped half-way)")
    parser.add_argument("--results", default=None,
                        help="file stem under benchmarks/results/ (default genus0, "
                             "genus0_peers with --peers-only)")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be at least 1")
    import bpy

    command = None if args.peers_only else Path(args.hlle_uv)
    copies = ("original",) if (args.no_transforms or args.peers_only) else COPIES
    stem = args.results or ("genus0_peers" if args.peers_only else "genus0")
    out_dir = HERE / "results"
    out_dir.mkdir(exist_ok=True)
    doc = {
        "commit": report.git_commit(), "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "argv": "".join(" " + a for a in (argv if argv is not None else sys.argv[1:])),
        "bpy": bpy.app.version_string, "igl": importlib.metadata.version("libigl"),
        "repeat": args.repeat, "timeout": args.timeout, "peers_only": args.peers_only,
        "blender_unwrap_args": blender_peer.UNWRAP_ARGS,
        "hlle_uv": _command_facts(command) if command else None,
        "rows": [],
    }
    done = set()
    previous = out_dir / f"{stem}.json"
    if args.render:
        doc = _load(previous)
        command = None if doc["peers_only"] else doc["hlle_uv"]["command"]
        if command is not None:
            for row in doc["rows"]:
                if "hlle_uv" in row:
                    row["acceptance"] = acceptance(row)
            doc["summary"] = summarize(doc["rows"])
        _write(doc, out_dir, stem, command)
        return
    if args.resume and previous.exists():
        old = _load(previous)
        doc["rows"] = old["rows"]
        doc["resumed"] = old.get("resumed", []) + [{"date": doc["date"], "commit": doc["commit"]}]
        doc["date"], doc["commit"], doc["argv"] = old["date"], old["commit"], old["argv"]
        done = {(r["mesh"], r.get("copy")) for r in doc["rows"]}
    meshes = discover(args.only)
    with tempfile.TemporaryDirectory(prefix="genus0_") as tmp_name:
        tmp = Path(tmp_name)
        warm_up(command, tmp)
        for entry in meshes:
            path = entry["path"]
            name = f"{entry['kind']}/{path.name}"
            if (name, None) in done:
                continue
            if entry["mesh"] is None:
                row = {"mesh": name, "genus": entry["genus"], "loops": entry["loops"],
                       "error": entry["error"]}
                if command is not None:
                    row["refused"] = run_hlle_uv(command, path, tmp / "out", args.timeout)
                    h = row["refused"]
                    print(f"{name:40s} genus {entry['genus']}: exit {h['exit']} "
                          f"{h['seconds']:.1f}s written {h['written']} | {h['stderr_last']}",
                          flush=True)
                doc["rows"].append(row)
                continue
            mesh = entry["mesh"]
            variants = [("original", mesh.vertices, mesh.faces)]
            if len(copies) > 1:
                variants += list(transformed_copies(mesh.vertices, mesh.faces))
            for label, vertices, faces in variants:
                if (name, label) in done:
                    continue
                vertices = np.ascontiguousarray(vertices, dtype=np.float64)
                faces = np.ascontiguousarray(faces, dtype=np.int64)
                mesh_path = path
                if label != "original":
                    mesh_path = tmp / f"{path.stem}.{label.replace(' ', '_')}.ply"
                    write_ply(mesh_path, vertices, faces, dtype="<f8")
                loops = topology.boundary_loops(faces)
                row = {"mesh": name, "copy": label, "vertices": len(vertices),
                       "faces": len(faces), "boundary_loops": len(loops), "genus": 0,
                       "input": str(mesh_path) if label == "original" else mesh_path.name}
                runs = {"hlle_uv": [], **{p: [] for p in PEERS}}
                for _ in range(args.repeat):
                    if command is not None:
                        runs["hlle_uv"].append(run_hlle_uv(command, mesh_path, tmp / "out",
                                                           args.timeout))
                    for peer in PEERS:
                        runs[peer].append(run_peer(peer, vertices, faces, loops))
                row["peers"] = {}
                for peer in PEERS:
                    rec = dict(runs[peer][-1])
                    rec["seconds_runs"] = [r["seconds"] for r in runs[peer]]
                    rec["seconds"] = median_or_none(rec["seconds_runs"])
                    row["peers"][peer] = rec
                if command is not None:
                    rec = dict(runs["hlle_uv"][-1])
                    rec["seconds_runs"] = [r["seconds"] for r in runs["hlle_uv"]]
                    rec["peak_mib_runs"] = [r["peak_mib"] for r in runs["hlle_uv"]]
                    rec["exit_runs"] = [r["exit"] for r in runs["hlle_uv"]]
                    rec["seconds"] = median_or_none(rec["seconds_runs"])
                    rec["peak_mib"] = median_or_none(rec["peak_mib_runs"])
                    rec["timeout"] = any(r["timeout"] for r in runs["hlle_uv"])
                    row["hlle_uv"] = rec
                    row["acceptance"] = acceptance(row)
                doc["rows"].append(row)
                if label != "original":
                    mesh_path.unlink()
                _print_row(row)
                _write(doc, out_dir, stem, command)
    if command is not None:
        doc["summary"] = summarize(doc["rows"])
        doc["hlle_uv"]["commit_after"] = _command_facts(command)["commit"]
    _write(doc, out_dir, stem, command)


def _write(doc, out_dir, stem, command):
    """Both files, after every row: a run stopped half-way keeps what it measured."""
    def encode(value):
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, dict):
            return {k: encode(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [encode(v) for v in value]
        if isinstance(value, np.generic):
            return encode(value.item())
        if isinstance(value, Path):
            return str(value)
        return value

    (out_dir / f"{stem}.json").write_text(json.dumps(encode(doc), indent=1) + "\n")
    text = full_markdown(doc) if command is not None else peers_markdown(doc)
    (out_dir / f"{stem}.md").write_text(text)


def _print_row(row):
    p = row["peers"]
    ms, ab, ls = p["blender_ms"], p["blender_ab"], p["lscm"]
    parts = [f"{row['mesh']:40s} {row['copy']:10s} V={row['vertices']:7d}"]
    if "hlle_uv" in row:
        h, m = row["hlle_uv"], row["hlle_uv"]["metrics"] or {}
        parts.append(f"hlle-uv exit {h['exit']} {h['seconds']:.1f}s "
                     f"{(m.get('refine') or {}).get('path')} flips {m.get('flipped')} "
                     f"bx {m.get('boundary_intersections')} stretch {_f(m.get('stretch_l2'))} "
                     f"area {_g(m.get('area'))} {row['acceptance']}")
    for label, rec in (("MS", ms), ("AB", ab), ("LSCM", ls)):
        if rec.get("error"):
            parts.append(f"{label} ERROR {rec['error']}")
        else:
            parts.append(f"{label} {_f(rec['seconds'], 2)}s stretch {_f(rec.get('stretch_l2'))} "
                         f"area {_g(rec.get('area'))} flips {rec.get('flipped')}"
                         + (" mirrored" if rec.get("mirrored") else ""))
    print(" | ".join(parts), flush=True)


if __name__ == "__main__":
    main()
