"""glTF and GLB through trimesh: meshes, and the UV meshes trimesh must read.

This is the only module of hlle-uv that imports trimesh, and only for
glTF: silenced, after the file's JSON has been decoded and checked here
(:func:`check_gltf`) and the files it refers to have been found regular
and bounded.  UV meshes are read by :mod:`hlle_uv.formats.gltf_uv`; what
that reading leaves (compressed or sparse data, extensions) comes here
(:func:`trimesh_uv_mesh`).
"""

from __future__ import annotations

import json
import logging
import os
import stat
import struct
import warnings
from pathlib import Path

import numpy as np

from hlle_uv.errors import InputError, count_words
from hlle_uv.formats import reading
from hlle_uv.formats.reading import (
    MAX_COORDINATE,
    clean_message,
    file_kind,
    one_line,
    read_input,
    strip_bom,
)


def _glb_json(data: bytes):
    """The JSON chunk of a GLB, decoded and parsed here (never by charset guessing)."""
    if len(data) < 20:
        raise InputError("truncated GLB: no JSON chunk")
    length, kind = struct.unpack_from("<I4s", data, 12)
    if kind != b"JSON" or 20 + length > len(data):
        raise InputError("corrupt GLB: the first chunk is not a complete JSON chunk")
    try:
        return json.loads(data[20:20 + length].decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise InputError(f"cannot parse GLB file: invalid JSON chunk ({one_line(exc)})") from exc


def check_gltf(data: bytes, suffix: str):
    if suffix == ".glb":
        if len(data) < 12 or data[:4] != b"glTF":
            raise InputError("not a GLB file (missing 'glTF' magic)")
        (declared,) = struct.unpack_from("<I", data, 8)
        if declared > len(data):
            raise InputError(
                f"truncated GLB: the header declares {declared:,} bytes but the "
                f"file has {len(data):,}"
            )
        gltf = _glb_json(data)
    else:
        try:
            gltf = json.loads(strip_bom(data).decode("utf-8"))
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            raise InputError(f"not a glTF file (invalid JSON: {one_line(exc)})") from exc
    if not isinstance(gltf, dict):
        raise InputError("not a glTF file (the JSON is not an object)")
    _check_gltf_numbers(gltf)


def _check_external_files(path, data, suffix):
    """Refuse glTF buffers and images in files that are not regular files.

    trimesh reads every ``uri`` it is given, relative to the model's
    folder (or absolute), to the end: a FIFO would block it and a device
    never end, as for the model itself (see :func:`~hlle_uv.formats.reading.read_input`).
    """
    gltf = _glb_json(data) if suffix == ".glb" else json.loads(strip_bom(data).decode("utf-8"))
    folder = Path(path).parent
    for key in ("buffers", "images"):
        items = gltf.get(key, [])
        if not isinstance(items, list):
            raise InputError(f"corrupt glTF: '{key}' is not a list")
        for item in items:
            uri = item.get("uri") if isinstance(item, dict) else None
            if uri is None:
                continue
            if not isinstance(uri, str):
                raise InputError(f"corrupt glTF: a {key[:-1]} uri is not a string")
            if uri.startswith("data:"):
                continue
            shown = uri if len(uri) <= 60 else uri[:57] + "..."
            try:
                # As trimesh resolves it: no percent-decoding.
                info = os.stat(folder / uri)
            except (OSError, ValueError):
                continue  # missing: trimesh fails (buffer) or goes without (image)
            if not stat.S_ISREG(info.st_mode):
                raise InputError(f"glTF {key[:-1]} '{shown}' is a {file_kind(info.st_mode)}, "
                                 "not a regular file")
            # The module's current limit, the one read_input applies to the model.
            if info.st_size > reading.MAX_FILE_BYTES:
                raise InputError(f"glTF {key[:-1]} '{shown}' is too large: {info.st_size:,} bytes")


def _check_gltf_numbers(gltf):
    """Refuse accessor bounds beyond
    :data:`~hlle_uv.formats.reading.MAX_COORDINATE` before trimesh reads them."""
    accessors = gltf.get("accessors", [])
    if not isinstance(accessors, list):
        raise InputError("corrupt glTF: 'accessors' is not a list")
    for accessor in accessors:
        if not isinstance(accessor, dict):
            raise InputError("corrupt glTF: an accessor is not an object")
        for key in ("min", "max"):
            bound = accessor.get(key, [])
            if not isinstance(bound, list) or not all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) for x in bound):
                raise InputError(f"corrupt glTF: an accessor's '{key}' is not a list of numbers")
            if any(not abs(x) <= MAX_COORDINATE for x in bound):
                raise InputError(
                    f"glTF accessor bounds beyond ±{MAX_COORDINATE:g} (corrupt file?)")


def _trimesh_load(path: Path, suffix: str, data: bytes | None = None):
    """Load through trimesh; any failure becomes an InputError.

    trimesh logs (and may print) its own warnings and tracebacks, e.g. for
    a texture file a model names but lacks; hlle-uv reads no textures
    from its inputs, so its logger and warnings are silenced for the load.
    A GLB is parsed from ``data`` (the bytes already read and checked).
    """
    import io as _io

    fmt = suffix.lstrip(".").upper()
    if data is None:
        _, data = read_input(path)
    _check_external_files(path, data, suffix)
    # The level, not ``disabled``: trimesh's modules log to child loggers
    # ("trimesh.exchange.gltf"), whose records reach the root's handlers
    # whatever the parent's flag; the level they inherit stops them.
    logger = logging.getLogger("trimesh")
    level = logger.level
    logger.setLevel(logging.CRITICAL + 1)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with np.errstate(all="ignore"):
                import trimesh  # its import logs too

                if data is not None and suffix == ".glb":
                    loaded = trimesh.load(_io.BytesIO(data), file_type="glb", process=False)
                else:
                    loaded = trimesh.load(str(path), file_type=suffix.lstrip("."), process=False)
    except MemoryError as exc:
        raise InputError(f"{fmt} file too large to load") from exc
    except RecursionError as exc:
        raise InputError(f"cannot parse {fmt} file: nested too deeply") from exc
    except Exception as exc:
        reason = clean_message(one_line(exc))
        if reason == type(exc).__name__:  # a bare assert or an empty message says nothing
            reason = f"corrupt or unsupported data ({reason})"
        raise InputError(f"cannot parse {fmt} file: {reason}") from exc
    finally:
        logger.setLevel(level)
    return loaded


def _trimesh_parts(loaded):
    """Triangle meshes of a trimesh result (scenes flattened with transforms).

    Returns
    -------
    list of trimesh.Trimesh
        Non-empty; trimesh hands back an empty Scene, a PointCloud or a Path
        instead of raising when a file has no faces.
    """
    import trimesh

    if isinstance(loaded, trimesh.Scene):
        parts = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
    elif isinstance(loaded, trimesh.Trimesh):
        parts = [loaded]
    else:
        parts = []
    parts = [p for p in parts if len(p.faces)]
    if not parts:
        points = isinstance(loaded, trimesh.PointCloud) or (
            isinstance(loaded, trimesh.Scene) and len(loaded.geometry)
        )
        if points:
            raise InputError("no faces: the file holds only points or lines")
        raise InputError("no faces: the file holds no triangle geometry")
    return parts


def _concatenate(parts):
    """Stack vertices and faces of several trimesh parts, no merging."""
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    vertices = np.concatenate([np.asarray(p.vertices, np.float64) for p in parts])
    faces = np.concatenate(
        [np.asarray(p.faces, np.int64) + o for p, o in zip(parts, offsets)]
    )
    return vertices, faces


def _check_part_indices(parts):
    """Refuse a glTF primitive whose indices leave its own vertices.

    Checked per primitive: once concatenated, an index past one
    primitive's vertices would silently land in the next one's.
    """
    for part in parts:
        faces, n = np.asarray(part.faces), len(part.vertices)
        out = (faces < 0) | (faces >= n)
        if out.any():
            raise InputError(
                f"{count_words(int(out.any(axis=1).sum()), 'face')} with vertex indices outside "
                f"0..{n - 1} (a glTF primitive has {count_words(n, 'vertex', 'vertices')})"
            )


def _weld_parts(vertices, faces, sizes):
    """Merge vertices of different glTF primitives at the same position.

    An exporter that splits one surface into several primitives (one per
    material, or per 65,536 vertices) repeats the vertices along the
    split; without welding the surface falls apart into components.
    Positions are compared after rounding to 1e-9 of the bounding box
    diagonal, so node transforms' rounding does not keep copies apart, but
    to no more than 1e-6 of the median edge: one far-off vertex must not
    widen the step until distinct vertices merge.
    Vertices of one primitive are never merged with each other (an
    exporter's seams inside one primitive are the file's own topology).

    Returns
    -------
    vertices, faces, welded : the merged arrays (first copies kept, file
        order) and the number of positions shared by several primitives.
    """
    part = np.repeat(np.arange(len(sizes)), sizes)
    if len(faces) == 0 or faces.min() < 0 or faces.max() >= len(vertices):
        return vertices, faces, 0  # refused by the checks that follow
    if not np.isfinite(vertices).all():
        return vertices, faces, 0  # refused by the checks that follow
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    with np.errstate(all="ignore"):
        edges = np.linalg.norm(vertices[faces] - vertices[np.roll(faces, 1, axis=1)], axis=2)
        step = min(1e-9 * float(np.linalg.norm(high - low)), 1e-6 * float(np.median(edges)))
        key = np.round((vertices - low) / step) if np.isfinite(step) and step > 0 else vertices
    if not np.isfinite(key).all():
        key = vertices  # no usable step (every edge zero): exact positions only
    _, group = np.unique(key, axis=0, return_inverse=True)
    group = group.reshape(-1)
    # Sorted by group, then primitive, then index: each (group, primitive)
    # is a run of copies.  A group is welded where it has several runs.
    order = np.lexsort((part, group))
    g, pt = group[order], part[order]
    first_of_group = np.r_[True, g[1:] != g[:-1]]
    new_run = np.r_[True, (g[1:] != g[:-1]) | (pt[1:] != pt[:-1])]
    shared = np.bincount(g[new_run], minlength=group.max() + 1) > 1
    if not shared.any():
        return vertices, faces, 0
    # The k-th copy in a later primitive's run becomes the k-th copy of the
    # group's first run (its last, where that run is shorter), so copies
    # within one primitive stay as many as they were.
    position = np.arange(len(g))
    run_start = np.maximum.accumulate(np.where(new_run, position, 0))
    group_start = np.maximum.accumulate(np.where(first_of_group, position, 0))
    run_length = np.diff(np.r_[np.flatnonzero(new_run), len(g)])
    first_run = (np.cumsum(new_run) - 1)[group_start]
    pick = group_start + np.minimum(position - run_start, run_length[first_run] - 1)
    weld = shared[g]
    target = np.arange(len(vertices))
    target[order[weld]] = order[pick[weld]]
    keep = target == np.arange(len(vertices))
    renumber = np.cumsum(keep) - 1
    new_faces = renumber[target[faces]]
    return vertices[keep], new_faces, int(shared.sum())


def load_gltf(path, data):
    """Vertices and faces of a glTF or GLB file, through trimesh.

    The loader :func:`hlle_uv.formats.load_mesh` calls for ``.glb`` and
    ``.gltf``: scenes are flattened (node transforms applied) and their
    primitives concatenated, welded where they share positions
    (:func:`_weld_parts`).

    Parameters
    ----------
    path : Path
        The model; a ``.gltf``'s buffers are beside it.
    data : bytes
        The file, as :func:`~hlle_uv.formats.reading.read_input` read it.

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    repairs : list of str
        The welding, if any.
    """
    suffix = path.suffix.lower()
    check_gltf(data, suffix)
    parts = _trimesh_parts(_trimesh_load(path, suffix, data))
    _check_part_indices(parts)
    vertices, faces = _concatenate(parts)
    repairs = []
    if len(parts) > 1:
        vertices, faces, welded = _weld_parts(vertices, faces, [len(p.vertices) for p in parts])
        if welded:
            repairs.append(
                f"welded {count_words(len(parts), 'primitive')} at "
                f"{count_words(welded, 'shared position')}"
            )
    return vertices, faces, repairs


def trimesh_uv_mesh(path, suffix):
    """Vertices, faces and per-corner UVs of a glTF through trimesh (what
    :func:`~hlle_uv.formats.gltf_uv.read_gltf` leaves to it: compressed or sparse data, extensions)."""
    from hlle_uv.geometry import checks

    parts = _trimesh_parts(_trimesh_load(path, suffix))
    uvs = [getattr(p.visual, "uv", None) for p in parts]
    if any(uv is None or len(uv) != len(p.vertices) for uv, p in zip(uvs, parts)):
        raise InputError("no texture coordinates (TEXCOORD_0) in the file")
    vertices, faces = _concatenate(parts)
    vertices, faces = checks.validate_arrays(vertices, faces)
    # trimesh already flips glTF's v to the OBJ convention on load.
    uv = np.concatenate([np.asarray(u, np.float64)[:, :2] for u in uvs])
    return vertices, faces, uv[faces]
