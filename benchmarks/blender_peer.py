"""Blender's UV unwrap as a benchmark peer: Minimum Stretch and Angle Based.

Benchmark-only (``bpy``, Blender as a Python module, is in the ``bench``
extra on Python 3.11); never imported by the package ``hlle_uv``.

Each call builds a fresh mesh object from the arrays, selects every face
in edit mode and runs ``bpy.ops.uv.unwrap`` once; only that call is timed.
No seam is marked, so Blender makes one island per connected component:
one chart for the connected meshes of the benchmarks.  The operator's
arguments are Blender 5.0's defaults except ``method`` and ``margin=0``;
they are passed explicitly so that the tool settings a previous call
remembered (the operator syncs unset arguments with the scene's) cannot
change them:

- ``MINIMUM_STRETCH`` is SLIM (symmetric Dirichlet) with ``iterations=10``
  and ``no_flip=False``; Blender fills holes virtually for it whatever
  ``fill_holes`` says.
- ``ANGLE_BASED`` is ABF++ followed by LSCM, ``fill_holes=False`` (the
  operator's default).

The operator then averages the island's scale and packs it into the unit
square (rotated, uniformly scaled); that is inside the timed call.  The
measured metrics are invariant to both.

Minimum Stretch is not scale-invariant: on the reference meshes scaled
by 1e-3 it mostly gives up (``Unwrap failed to solve 1 of 1 island(s)``,
every UV left at 0), which the result's ``failed`` reports.

Blender stores positions and UVs as float32.  The per-loop UVs are read
back and turned into per-vertex UVs; :func:`per_vertex_uv` checks that
every vertex's loops agree (Blender did not split the map) and the result
says how far they disagree at most.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import time

import numpy as np

#: Blender 5.0's defaults for ``bpy.ops.uv.unwrap``, except ``margin``.
UNWRAP_ARGS = {
    "fill_holes": False,
    "correct_aspect": True,
    "use_subsurf_data": False,
    "margin_method": "SCALED",
    "margin": 0.0,
    "no_flip": False,
    "iterations": 10,
    "use_weights": False,
}


class BlenderSplitError(RuntimeError):
    """Blender gave one vertex several UVs (a seam, or several islands)."""


def per_vertex_uv(loop_vertex, loop_uv, n_vertices):
    """Per-vertex UVs from per-loop (per-corner) UVs.

    Parameters
    ----------
    loop_vertex : (k,) int
        The vertex of each loop.
    loop_uv : (k, 2) float
        The UV of each loop.
    n_vertices : int

    Returns
    -------
    uv : (n_vertices, 2) float64
        The UV of the vertex's first loop (NaN for a vertex without loops).
    spread : float
        The largest difference, over vertices and both coordinates, between
        two UVs of one vertex's loops (0 when no vertex is split).
    split : int
        How many vertices have loops whose UVs differ.
    """
    loop_vertex = np.asarray(loop_vertex, dtype=np.int64)
    loop_uv = np.asarray(loop_uv, dtype=np.float64).reshape(-1, 2)
    lo = np.full((n_vertices, 2), np.inf)
    hi = np.full((n_vertices, 2), -np.inf)
    np.minimum.at(lo, loop_vertex, loop_uv)
    np.maximum.at(hi, loop_vertex, loop_uv)
    uv = np.full((n_vertices, 2), np.nan)
    # The first loop of each vertex: assign in reverse so the first wins.
    uv[loop_vertex[::-1]] = loop_uv[::-1]
    used = np.isfinite(lo[:, 0])
    diff = (hi - lo)[used]
    spread = float(diff.max()) if len(diff) else 0.0
    split = int((diff.max(axis=1) > 0).sum()) if len(diff) else 0
    return uv, spread, split


def _reset():
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    # read_factory_settings frees the scene's objects and meshes; purge
    # anything left without users as well.
    for mesh in list(bpy.data.meshes):
        bpy.data.meshes.remove(mesh)


def _build(vertices, faces):
    import bpy

    v = np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1)
    f = np.ascontiguousarray(faces, dtype=np.int32).reshape(-1)
    m = len(faces)
    mesh = bpy.data.meshes.new("peer")
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", v)
    mesh.loops.add(3 * m)
    mesh.loops.foreach_set("vertex_index", f)
    mesh.polygons.add(m)
    mesh.polygons.foreach_set("loop_start", np.arange(0, 3 * m, 3, dtype=np.int32))
    mesh.update(calc_edges=True)
    obj = bpy.data.objects.new("peer", mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    return obj, mesh


def unwrap(vertices, faces, method):
    """Blender's ``bpy.ops.uv.unwrap(method=method)`` of one mesh.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    method : str
        ``"MINIMUM_STRETCH"``, ``"ANGLE_BASED"`` or ``"CONFORMAL"``.

    Returns
    -------
    uv : (n, 2) float64
        Per vertex, in the input's vertex order.
    seconds : float
        Wall seconds of the ``bpy.ops.uv.unwrap`` call alone.
    info : dict
        ``spread`` and ``split`` of :func:`per_vertex_uv`, ``islands``
        (connected components of the faces through edges whose two loops'
        UVs agree), ``result`` (the operator's return set), ``reports``
        (the lines Blender printed during the call) and ``failed``: Blender
        reported that it could not solve the island (its UVs are then all
        0).

    Raises
    ------
    BlenderSplitError
        Some vertex got several UVs; the message says how many and how far.
    """
    import bpy

    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    _reset()
    try:
        obj, mesh = _build(vertices, faces)
        bpy.ops.object.mode_set(mode="EDIT")
        bpy.ops.mesh.select_mode(type="FACE")
        bpy.ops.mesh.select_all(action="SELECT")
        with _stdout_lines() as reports:
            start = time.perf_counter()
            result = bpy.ops.uv.unwrap(method=method, **UNWRAP_ARGS)
            seconds = time.perf_counter() - start
        bpy.ops.object.mode_set(mode="OBJECT")
        mesh = obj.data
        n_loops = len(mesh.loops)
        if n_loops != 3 * len(faces) or len(mesh.vertices) != len(vertices):
            raise RuntimeError(f"Blender changed the mesh: {len(mesh.vertices)} vertices, "
                               f"{n_loops} loops for {len(vertices)} and {3 * len(faces)}")
        loop_vertex = np.empty(n_loops, dtype=np.int32)
        mesh.loops.foreach_get("vertex_index", loop_vertex)
        if not np.array_equal(loop_vertex, faces.reshape(-1)):
            raise RuntimeError("Blender reordered the mesh's faces or corners")
        loop_uv = np.empty(2 * n_loops, dtype=np.float32)
        mesh.uv_layers.active.data.foreach_get("uv", loop_uv)
    finally:
        _reset()
    loop_uv = loop_uv.reshape(-1, 2)
    uv, spread, split = per_vertex_uv(loop_vertex, loop_uv, len(vertices))
    # A failed island is left at UV (0, 0) with a warning report.
    failed = any("failed to solve" in line or "could not solve" in line for line in reports) \
        or bool(np.ptp(loop_uv, axis=0).max() == 0)
    info = {"spread": spread, "split": split, "islands": _islands(faces, loop_uv),
            "result": sorted(result), "reports": reports, "failed": failed}
    if split:
        raise BlenderSplitError(f"Blender {method}: {split} vertices have loops with different "
                                f"UVs (up to {spread:.3g} apart), {info['islands']} islands")
    return uv, seconds, info


@contextlib.contextmanager
def _stdout_lines():
    """Collect what Blender writes to file descriptor 1 (its operator reports) meanwhile."""
    lines = []
    sys.stdout.flush()
    saved = os.dup(1)
    with tempfile.TemporaryFile(mode="w+b") as sink:
        os.dup2(sink.fileno(), 1)
        try:
            yield lines
        finally:
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)
            sink.seek(0)
            text = sink.read().decode("utf-8", errors="replace")
            lines.extend(line.strip() for line in text.splitlines() if line.strip())


def _islands(faces, loop_uv):
    """Faces joined through edges whose two sides have the same UVs."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    m = len(faces)
    corner_uv = loop_uv.reshape(m, 3, 2)
    half = []
    for k in range(3):
        a, b = faces[:, k], faces[:, (k + 1) % 3]
        half.append(np.column_stack([a, b, np.arange(m), corner_uv[:, k], corner_uv[:, (k + 1) % 3]]))
    half = np.concatenate(half)
    # Key each directed edge by (a, b); its twin is (b, a).
    n = int(faces.max()) + 1
    key = half[:, 0].astype(np.int64) * n + half[:, 1].astype(np.int64)
    twin = half[:, 1].astype(np.int64) * n + half[:, 0].astype(np.int64)
    order = np.argsort(key)
    pos = np.searchsorted(key[order], twin)
    pos = np.minimum(pos, len(key) - 1)
    found = key[order][pos] == twin
    i = np.flatnonzero(found)
    j = order[pos[found]]
    # Same UVs at both ends: uv(a) on this side == uv(a) on the twin's (its second end).
    same = (np.all(half[i, 3:5] == half[j, 5:7], axis=1)
            & np.all(half[i, 5:7] == half[j, 3:5], axis=1))
    i, j = i[same], j[same]
    fi, fj = half[i, 2].astype(np.int64), half[j, 2].astype(np.int64)
    graph = sp.coo_matrix((np.ones(len(fi)), (fi, fj)), shape=(m, m))
    return int(connected_components(graph, directed=False)[0])


def minimum_stretch(vertices, faces):
    """Blender Minimum Stretch (SLIM, 10 iterations): ``(uv (n, 2) float64, solve seconds)``."""
    uv, seconds, _ = unwrap(vertices, faces, "MINIMUM_STRETCH")
    return uv, seconds


def angle_based(vertices, faces):
    """Blender Angle Based (ABF++): ``(uv (n, 2) float64, solve seconds)``."""
    uv, seconds, _ = unwrap(vertices, faces, "ANGLE_BASED")
    return uv, seconds
