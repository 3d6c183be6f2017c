"""Validation and light repair of a mesh before any numerical work.

:func:`clean` removes what is safe to remove (unreferenced vertices,
duplicate faces, zero-area faces) and is shared by :func:`hlle_uv.formats.load_mesh`
and the API path.  :func:`check_open_surface` refuses what hlle-uv cannot
flatten (closed, non-manifold, several pieces, non-orientable) and repairs an
inconsistent face orientation.

Every error is an :class:`~hlle_uv.errors.InputError` with a one-line message
that does not name the file (the CLI adds ``PATH: ``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from hlle_uv import _native as native
from hlle_uv import execution
from hlle_uv.errors import InputError, TopologyError, count_words
from hlle_uv.geometry import measures, topology
from hlle_uv.geometry.frame import bounds, frame_of, outlier_notes
from hlle_uv.surface import Mesh
from hlle_uv.tolerances import DEGENERATE_FACE_RELATIVE


def _fewer_than_three_positions(points):
    """True when ``points`` (k, 3) hold at most two distinct positions."""
    differs = np.any(points != points[0], axis=1)
    if not differs.any():
        return True
    second = points[np.argmax(differs)]
    return not np.any(differs & np.any(points != second, axis=1))


def _fewer_than_three_referenced(vertices, faces):
    """True when the vertices used by ``faces`` hold at most two positions.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    """
    corners = faces.reshape(-1)
    # Three distinct positions among the first corners settle it for the
    # whole mesh, which spares gathering 3m points in the usual case.
    head = corners[:3 * 1024]
    if len(head) < len(corners) and not _fewer_than_three_positions(vertices[head]):
        return False
    return _fewer_than_three_positions(vertices[corners])


def _duplicate_faces(faces, n_vertices):
    """Faces with the same vertex set as an earlier face.

    Parameters
    ----------
    faces : (m, 3) int64
    n_vertices : int
        Bound on the indices (all < ``n_vertices``).

    Returns
    -------
    (m,) bool
        True for every copy but the first (lowest index) of each vertex set.
    """
    if n_vertices < 2**21:
        code = _sorted_triple_codes(faces, n_vertices)
    else:
        key = np.sort(faces, axis=1)
        # The packed key below would overflow int64.  A lexsort plus a
        # neighbour comparison is much faster than np.unique(axis=0); the
        # stable sort keeps the first occurrence.
        order = np.lexsort(key.T[::-1])
        same = np.all(key[order[1:]] == key[order[:-1]], axis=1)
        dup = np.zeros(len(faces), dtype=bool)
        dup[order[1:][same]] = True
        return dup
    # One int64 per sorted triple, ordered like the triples: a single
    # quicksort is several times faster than a three-key lexsort.  It is not
    # stable, so the first copy is found as the lowest index of each run.
    order = np.argsort(code)
    sorted_code = code[order]
    same = sorted_code[1:] == sorted_code[:-1]
    dup = np.zeros(len(faces), dtype=bool)
    if same.any():
        starts = np.flatnonzero(np.concatenate([[True], ~same]))
        dup[:] = True
        dup[np.minimum.reduceat(order, starts)] = False
    return dup


_sorted_triple_codes_loop = native.declare(
    native.load("checks"), "sorted_triple_codes", None,
    native.INDICES, native.INT, native.INT, native.INDICES_OUT)


def _sorted_triple_codes(faces, n):
    """``(a * n + b) * n + c`` of each face's indices sorted, a <= b <= c
    (one compiled pass: np.sort along the rows would be half the cost of
    the whole duplicate test).

    Parameters
    ----------
    faces : (m, 3) int
    n : int
        Number of vertices.

    Returns
    -------
    code : (m,) int64
    """
    faces = native.indices(faces)
    code = np.empty(len(faces), dtype=np.int64)
    _sorted_triple_codes_loop(faces, len(faces), n, code)
    return code


def validate_arrays(vertices, faces):
    """Check shapes, finiteness and index range of raw arrays.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64

    Raises
    ------
    InputError
        Wrong shapes, no faces, NaN/inf coordinates, non-integer or
        out-of-range indices.
    """
    try:
        vertices = np.asarray(vertices, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"vertices are not numeric: {exc}") from exc
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise InputError(
            f"vertices must have shape (n, 3), got {tuple(vertices.shape)}"
        )
    if faces.size == 0:
        raise InputError("the mesh has no faces")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(f"faces must have shape (m, 3), got {tuple(faces.shape)}")
    if faces.dtype.kind == "f":
        # Float indices from a careless caller are fine if they are integral.
        if not np.all(np.isfinite(faces)) or np.any(faces != np.round(faces)):
            raise InputError("face indices must be integers")
    elif faces.dtype.kind not in "iu":
        raise InputError(f"face indices must be integers, got dtype {faces.dtype}")
    bad_coord = ~np.isfinite(vertices).all(axis=1)
    if bad_coord.any():
        raise InputError(
            f"{count_words(int(bad_coord.sum()), 'vertex', 'vertices')} with NaN or "
            "infinite coordinates"
        )
    n = len(vertices)
    # Compare before casting so huge uint64 values cannot wrap around.
    out = (faces < 0) | (faces >= n)
    if out.any():
        bad_faces = int(out.any(axis=1).sum())
        raise InputError(
            f"{count_words(bad_faces, 'face')} with vertex indices outside 0..{n - 1}"
            f" (the mesh has {count_words(n, 'vertex', 'vertices')})"
        )
    return vertices, faces.astype(np.int64)


def degenerate_faces(vertices, faces, area=None):
    """Faces whose area is negligible against their own longest edge.

    ``area <= DEGENERATE_FACE_RELATIVE * longest_edge²``: scale-free and
    local, so a far vertex elsewhere in the mesh changes nothing here (with
    a threshold relative to the mesh's mean area or bounding box, one vertex
    at 1e18 would remove nearly every face).

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    area : (m,) float64, optional
        :func:`hlle_uv.geometry.measures.face_areas`, if the caller has them.

    Returns
    -------
    (m,) bool
    """
    if area is None:
        area = measures.face_areas(vertices, faces)
    # No edge is longer than the bounding box's diagonal, so only faces
    # below the threshold for that length need their own edges (gathering
    # every face's would be one of the check's costliest passes).
    if len(vertices):
        lo, hi = bounds(vertices)
        diagonal2 = float(np.sum((hi - lo) ** 2))
    else:
        diagonal2 = 0.0
    degenerate = np.zeros(len(faces), dtype=bool)
    doubtful = np.flatnonzero(area <= DEGENERATE_FACE_RELATIVE * diagonal2)
    if len(doubtful):
        corners = faces[doubtful]
        longest = np.zeros(len(doubtful))
        for a, b in ((0, 1), (1, 2), (2, 0)):
            edge = vertices[corners[:, b]] - vertices[corners[:, a]]
            np.maximum(longest, np.einsum("ij,ij->i", edge, edge), out=longest)
        # A zero-length longest edge (three coincident corners) counts too.
        degenerate[doubtful] = area[doubtful] <= DEGENERATE_FACE_RELATIVE * longest
    return degenerate


def clean(mesh: Mesh) -> Mesh:
    """Remove zero-area faces, duplicate faces and unreferenced vertices.

    Duplicate faces are faces with the same vertex set, whatever their
    winding; the first one is kept.  Vertices with equal positions are NOT
    merged (that would change the topology).  Each removal appends a note to
    ``repairs``.  The relative order of the kept vertices and faces is
    preserved.

    Parameters
    ----------
    mesh : Mesh
        Arrays already checked by :func:`validate_arrays`.

    Returns
    -------
    Mesh
        A new mesh (the input is returned as is when nothing changed).
    """
    vertices = mesh.vertices
    given = replace(mesh, vertices=frame_of(vertices, mesh.faces, refuse=False).apply(vertices))
    work, _, _, kept = _clean(given)
    if work is given:
        return mesh
    positions = vertices if kept is None else np.ascontiguousarray(vertices[kept])
    return replace(work, vertices=positions)


def _clean(mesh: Mesh):
    """:func:`clean`, also returning the area and normal of each kept face.

    Returns
    -------
    mesh : Mesh
        As :func:`clean`.
    area : (m',) float64
        :func:`hlle_uv.geometry.measures.face_areas` of the kept faces (removing
        vertices does not move the others, so it need not be recomputed).
    normals : (m', 3) float64
        :func:`hlle_uv.geometry.measures.face_normals` of the kept faces.
    kept : (n',) int64 or None
        Which vertices were kept (None: all of them).
    """
    vertices, faces = mesh.vertices, mesh.faces
    notes = list(mesh.repairs)

    normals = measures.face_normals(vertices, faces)
    area = measures.face_areas(vertices, faces, normals=normals)
    # Repeated indices give exactly zero area, so this also removes them.
    zero = degenerate_faces(vertices, faces, area)
    if zero.any():
        faces, area, normals = faces[~zero], area[~zero], normals[~zero]
        notes.append(f"removed {count_words(int(zero.sum()), 'zero-area face')}")

    if len(faces):
        dup = _duplicate_faces(faces, len(vertices))
        n_dup = int(dup.sum())
        if n_dup:
            faces, area, normals = faces[~dup], area[~dup], normals[~dup]
            notes.append(f"removed {count_words(n_dup, 'duplicate face')}")

    used = np.zeros(len(vertices), dtype=bool)
    used[faces.reshape(-1)] = True
    n_unused = int((~used).sum())
    kept = None
    if n_unused:
        remap = np.cumsum(used) - 1
        kept = np.flatnonzero(used)
        vertices = vertices[used]
        faces = remap[faces]
        notes.append(
            f"removed {count_words(n_unused, 'unreferenced vertex', 'unreferenced vertices')}"
        )

    if len(notes) == len(mesh.repairs):
        return mesh, area, normals, kept
    return replace(
        mesh,
        vertices=np.ascontiguousarray(vertices, dtype=np.float64),
        faces=np.ascontiguousarray(faces, dtype=np.int64),
        repairs=tuple(notes),
    ), area, normals, kept


def check_open_surface(mesh: Mesh) -> Mesh:
    """Refuse what hlle-uv cannot flatten; repair face orientation.

    See :func:`checked_surface`, which also returns the mesh at its working
    positions.
    """
    return checked_surface(mesh)[0]


def surface_genus(faces, n_vertices, edges):
    """Genus and boundary loops of a connected, orientable, manifold surface.

    Euler's formula for a surface of genus g with b boundary loops:
    V - E + F = 2 - 2g - b.  Without non-manifold vertices each boundary
    vertex has two boundary edges, so the loops are the components of the
    boundary edges' graph.

    Parameters
    ----------
    faces : (m, 3) int
        Every one of the ``n_vertices`` vertices referenced.
    n_vertices : int
    edges : tuple
        :func:`hlle_uv.geometry.topology.edge_counts` of ``faces``.

    Returns
    -------
    genus : int
    n_loops : int
    """
    unique, counts = edges[0], edges[1]
    boundary = unique[counts == 1]
    ends = np.unique(boundary)
    if len(ends):
        relabel = np.searchsorted(ends, boundary)
        n_loops, _ = topology.graph_components(len(ends), relabel[:, 0], relabel[:, 1])
    else:
        n_loops = 0
    euler = n_vertices - len(unique) + len(faces)
    return max(0, (2 - n_loops - euler) // 2), int(n_loops)


def checked_surface(mesh: Mesh, executor=None):
    """Refuse what hlle-uv cannot flatten; repair face orientation.

    Every test runs on working positions (:class:`hlle_uv.geometry.frame.Frame`), so coordinates
    of any finite magnitude are checked alike.

    Checks run cheap-first: array sanity, distinct vertices, cleaning,
    connected components, non-manifold edges, non-manifold (bowtie)
    vertices, boundary, orientability, genus.

    Parameters
    ----------
    mesh : Mesh
        Possibly raw arrays from the API (``hlle_uv.unwrap(vertices, faces)``).
    executor : hlle_uv.execution.Executor, optional
        Runs pairs of independent tests at once on big meshes (default:
        :func:`hlle_uv.execution.default_executor`).

    Returns
    -------
    mesh : Mesh
        A new, clean, consistently oriented mesh: vertices (n, 3) float64
        (the input's own positions), faces (m, 3) int64, ``repairs``
        extended with what was changed and with any outlier vertex.
    work : Mesh
        The same mesh at its working positions (:meth:`hlle_uv.geometry.frame.Frame.apply`), its
        ``edges``, ``face_areas`` and ``face_normals`` those the check
        found, unless it re-oriented faces.

    Raises
    ------
    InputError
        No faces; NaN/inf coordinates; out-of-range indices; fewer than 3
        distinct vertices; a vertex too far from the rest; several connected
        components; non-manifold edges or vertices; no boundary (closed
        surface); non-orientable surface; genus above 0 (a surface with
        handles).
    """
    executor = execution.default_executor() if executor is None else executor
    vertices, faces = validate_arrays(mesh.vertices, mesh.faces)
    if _fewer_than_three_referenced(vertices, faces):
        raise InputError("the mesh has fewer than 3 distinct vertices")
    frame = frame_of(vertices, faces)
    work, area, normals, kept = _clean(replace(
        mesh, vertices=frame.apply(vertices), faces=faces,
        repairs=tuple(mesh.repairs) + outlier_notes(frame)))
    if len(work.faces) == 0:
        raise InputError("the mesh has no faces left after removing zero-area faces")
    # The cleaning computed each kept face's normal and area as the mesh's
    # own properties compute them.
    work = work.knowing(face_normals=normals, face_areas=area)
    # Pairs of independent checks run on both threads, so that the bowtie
    # and orientation tests overlap; the errors still come in the order
    # above.
    parallel = work.n_faces >= execution.PARALLEL_CHECK_MIN_FACES
    _refuse_pieces(work, executor, parallel)
    flip = _orientation_flips(work, executor, parallel)
    _refuse_handles(work)
    work = reoriented(work, flip)
    source = replace(work, vertices=vertices if kept is None else
                     np.ascontiguousarray(vertices[kept]))
    return source, work


def _refuse_pieces(work, executor, parallel):
    """Refuse several connected components or non-manifold edges of ``work``
    (a Mesh), finding its ``edges`` meanwhile."""
    components = executor.maybe(parallel, topology.connected_components, work.faces,
                                work.n_vertices)
    counts = work.edges[1]
    n_comp, _ = components.result()
    if n_comp > 1:
        raise TopologyError(
            f"the mesh has {n_comp:,} connected components; "
            "hlle-uv needs one connected surface"
        )
    n_nonmanifold = int((counts > 2).sum())
    if n_nonmanifold:
        raise TopologyError(
            f"{count_words(n_nonmanifold, 'non-manifold edge')} "
            "(shared by more than two faces)"
        )


def _orientation_flips(work, executor, parallel):
    """The faces of ``work`` (a Mesh) to reverse for a consistent orientation.

    Refuses non-manifold vertices, a surface without boundary and a
    non-orientable one, in that order.

    Returns
    -------
    (m,) bool
    """
    faces, edges = work.faces, work.edges
    bowties = executor.maybe(parallel, topology.nonmanifold_vertices, faces, work.n_vertices,
                             edges=edges)
    try:
        flip, failure = topology.orientation_flips(faces, weights=work.face_areas,
                                                   edges=edges), None
    except Exception as exc:  # noqa: BLE001 (raised only if no earlier check refuses the mesh)
        flip, failure = None, exc
    bowties = bowties.result()
    if len(bowties):
        raise TopologyError(
            f"{count_words(len(bowties), 'non-manifold vertex', 'non-manifold vertices')}"
            " (where separate fans of faces touch at a single point)"
        )
    if not np.any(edges[1] == 1):
        raise TopologyError("no boundary: hlle-uv flattens open surfaces")
    if failure is not None:
        raise failure
    if flip is None:
        raise InputError(
            "the surface is not orientable (like a Moebius strip); "
            "hlle-uv needs an orientable surface"
        )
    return flip


def _refuse_handles(work):
    """Refuse a surface ``work`` (a Mesh) of genus above 0."""
    genus, n_loops = surface_genus(work.faces, work.n_vertices, work.edges)
    if genus:
        raise TopologyError(
            f"the surface has genus {genus} ({count_words(genus, 'handle')}) and "
            f"{count_words(n_loops, 'boundary loop')}: only a surface of genus 0 "
            "(a disk with holes) flattens without cuts"
        )


def reoriented(work, flip):
    """``work`` (a Mesh) with the faces ``flip`` (m,) bool reversed, noted in
    its repairs: a new Mesh, whose derived arrays are computed afresh (a
    reversed triangle's cross product rounds differently)."""
    n_flip = int(flip.sum())
    if not n_flip:
        return work
    faces = work.faces.copy()
    faces[flip] = faces[flip][:, ::-1]
    return replace(
        work,
        faces=faces,
        repairs=work.repairs
        + (f"re-oriented {count_words(n_flip, 'face')} for consistent orientation",),
    )
