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

from dataclasses import dataclass, replace

import numpy as np

from hlle_uv import tolerances
from hlle_uv import _native as native
from hlle_uv.geometry import topology
from hlle_uv.errors import InputError, count_words
from hlle_uv.surface import Mesh
from hlle_uv.execution import on_second_core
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
        :func:`hlle_uv.geometry.topology.face_areas`, if the caller has them.

    Returns
    -------
    (m,) bool
    """
    if area is None:
        area = topology.face_areas(vertices, faces)
    # No edge is longer than the bounding box's diagonal, so only faces
    # below the threshold for that length need their own edges (gathering
    # every face's would be one of the check's costliest passes).
    if len(vertices):
        lo, hi = _bounds(vertices)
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


#: See :func:`frame_of`: a mesh whose centre is within 2^(_CENTRE_STEP - 1)
#: extents of the origin is not moved.
_CENTRE_STEP = 20


@dataclass(frozen=True)
class Frame:
    """Where and how large the mesh is: working positions are
    ``ldexp(ldexp(x, -exponent) - centre, -scale_exponent)``.

    Powers of two scale exactly, and the centre is a coarse multiple of the
    extent (zero unless the mesh lies far from the origin), so the rest of
    the mesh (without its outliers) spans about one unit, within a million
    units of the origin, whatever the input's units (1e-300 or 1e308: no
    stage can overflow).

    Attributes
    ----------
    exponent : int
        Of the largest coordinate magnitude (``ldexp(x, -exponent)`` is
        below 1 in magnitude).
    centre : (3,) float64
        In those units.
    scale_exponent : int
    outliers : tuple of (int, float)
        Vertex index and distance from the rest in extents of the rest.
    """

    exponent: int
    centre: np.ndarray
    scale_exponent: int
    outliers: tuple = ()

    def apply(self, vertices):
        """Working positions of ``vertices`` (n, 3)."""
        q = _times_power_of_two(vertices, -self.exponent)
        q -= self.centre
        return _times_power_of_two(q, -self.scale_exponent, out=q)


def _times_power_of_two(x, exponent, out=None):
    """``np.ldexp(x, exponent)``: a product by 2^exponent where that is a
    normal float (as exact, ten times faster on a million points)."""
    if -1000 < exponent < 1000:
        return np.multiply(x, 2.0 ** exponent, out=out)
    return np.ldexp(x, exponent, out=out)


def _bounds(points):
    """Per-coordinate minimum and maximum of (k, 3) points (column by
    column: numpy's axis-0 reduction of a C-ordered (k, 3) array is several
    times slower)."""
    lo = np.array([points[:, j].min() for j in range(points.shape[1])])
    hi = np.array([points[:, j].max() for j in range(points.shape[1])])
    return lo, hi


def frame_of(vertices, faces, *, refuse=True):
    """The :class:`Frame` of checked arrays: centre, scale and far outliers.

    An outlier is a vertex more than OUTLIER_GAP times farther from the
    vertices' median than every nearer vertex, among the farther half of
    them; its distance is reported in extents (bounding-box diagonals) of
    the rest, which sets the centre and scale.

    Parameters
    ----------
    vertices : (n, 3) float64, finite
    faces : (m, 3) int64
    refuse : bool
        Raise for an outlier too far away (else only report it).

    Returns
    -------
    Frame

    Raises
    ------
    InputError
        With ``refuse``, an outlier farther than OUTLIER_MAX_RATIO extents
        of the rest.
    """
    used = np.zeros(len(vertices), dtype=bool)
    used[faces.reshape(-1)] = True
    index = np.flatnonzero(used)
    referenced = vertices if len(index) == len(vertices) else vertices[index]
    largest = max(float(referenced.max()), -float(referenced.min())) if len(index) else 0.0
    exponent = int(np.frexp(largest)[1]) if largest > 0 else 0
    q = _times_power_of_two(referenced, -exponent)
    rest = np.ones(len(index), dtype=bool)
    outliers = ()
    if len(index) >= tolerances.OUTLIER_MIN_VERTICES:
        far = _far_vertices(q)
        if far is not None:
            rest[far] = False
            lo, hi = _bounds(q[rest])
            extent = float(np.linalg.norm(hi - lo))
            mid = 0.5 * lo + 0.5 * hi
            ratio = np.linalg.norm(q[far] - mid, axis=1) / max(extent, 1e-300)
            outliers = tuple((int(index[i]), float(r)) for i, r in zip(far, ratio))
            worst = int(np.argmax(ratio))
            if refuse and ratio[worst] > tolerances.OUTLIER_MAX_RATIO:
                raise InputError(
                    f"vertex {outliers[worst][0]} lies {ratio[worst]:.3g} times the extent of "
                    f"the rest of the mesh away from it (more than "
                    f"{tolerances.OUTLIER_MAX_RATIO:g}: no texture map resolves both)"
                )
    every = _bounds(q)
    lo, hi = every if rest.all() else _bounds(q[rest])
    extent = float(np.linalg.norm(hi - lo))
    scale_exponent = int(np.frexp(extent)[1]) if extent > 0 else 0
    # Rounded to a multiple of 2^CENTRE_STEP extents: a mesh near the
    # origin is then only scaled, by a power of two, which is exact (the
    # stages see the same numbers at any scale of 2^k, and the map is that
    # of the input to the bit), while one far from it is brought near.
    step = scale_exponent + _CENTRE_STEP
    centre = np.ldexp(np.round(np.ldexp(0.5 * lo + 0.5 * hi, -step)), step)
    # An outlier that is only reported (refuse=False) stays below 2^500
    # working units, so that squares of its coordinates are finite.
    reach = float(max(np.abs(every[0] - centre).max(), np.abs(every[1] - centre).max()))
    if reach > 0:
        scale_exponent = max(scale_exponent, int(np.frexp(reach)[1]) - 500)
    return Frame(exponent=exponent, centre=centre, scale_exponent=scale_exponent,
                 outliers=outliers)


def _far_vertices(q):
    """Positions in ``q`` (k, 3) of the outliers :func:`frame_of` describes, or None.

    Linear time unless some vertex is OUTLIER_GAP median distances away:
    only those candidates are sorted.  The median and the median distance
    are those of a strided subset of a few thousand vertices: outliers are
    few, so they are as robust, and far cheaper than a median of every
    vertex.
    """
    sub = q[::max(1, len(q) // 4096)]
    centre = np.median(sub, axis=0)
    half = float(np.median(np.linalg.norm(sub - centre, axis=1)))
    if half <= 0:
        return None
    offset = q - centre
    # Squared distances: the gaps compare the same, without the roots.
    d = np.einsum("ij,ij->i", offset, offset)
    gap = tolerances.OUTLIER_GAP ** 2
    candidate = np.flatnonzero(d > gap * half * half)
    if len(candidate) == 0:
        return None
    inner = np.ones(len(d), dtype=bool)
    inner[candidate] = False
    previous = float(d[inner].max())
    order = candidate[np.argsort(d[candidate], kind="stable")]
    for k, i in enumerate(order):
        if d[i] > gap * previous:
            return np.sort(order[k:])
        previous = float(d[i])
    return None


def outlier_notes(frame):
    """Repair notes naming each outlier of ``frame`` (kept, not removed)."""
    return tuple(
        f"vertex {i} lies {ratio:.3g} times the extent of the rest of the mesh away from it"
        " (kept: the map may be distorted)"
        for i, ratio in frame.outliers
    )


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
        :func:`hlle_uv.geometry.topology.face_areas` of the kept faces (removing
        vertices does not move the others, so it need not be recomputed).
    normals : (m', 3) float64
        :func:`hlle_uv.geometry.topology.face_normals` of the kept faces.
    kept : (n',) int64 or None
        Which vertices were kept (None: all of them).
    """
    vertices, faces = mesh.vertices, mesh.faces
    notes = list(mesh.repairs)

    normals = topology.face_normals(vertices, faces)
    area = topology.face_areas(vertices, faces, normals=normals)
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

    See :func:`checked_surface`, which also returns the edges, face areas
    and face normals it found.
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


def checked_surface(mesh: Mesh):
    """Refuse what hlle-uv cannot flatten; repair face orientation.

    Every test runs on working positions (:class:`Frame`), so coordinates
    of any finite magnitude are checked alike.

    Checks run cheap-first: array sanity, distinct vertices, cleaning,
    connected components, non-manifold edges, non-manifold (bowtie)
    vertices, boundary, orientability.

    Parameters
    ----------
    mesh : Mesh
        Possibly raw arrays from the API (``hlle_uv.unwrap(vertices, faces)``).

    Returns
    -------
    mesh : Mesh
        A new, clean, consistently oriented mesh: vertices (n, 3) float64
        (the input's own positions), faces (m, 3) int64, ``repairs``
        extended with what was changed and with any outlier vertex.
    work : Mesh
        The same mesh at its working positions (:meth:`Frame.apply`).
    edges : tuple or None
        :func:`hlle_uv.geometry.topology.edge_counts` of the returned faces, or None
        when faces were re-oriented (its half-edge index would be stale).
    areas : (m,) float64 or None
        :func:`hlle_uv.geometry.topology.face_areas` of the returned faces, or None
        when faces were re-oriented (a reversed triangle's cross product
        rounds differently).
    normals : (m, 3) float64 or None
        :func:`hlle_uv.geometry.topology.face_normals` of the returned faces, or
        None when faces were re-oriented.

    Raises
    ------
    InputError
        No faces; NaN/inf coordinates; out-of-range indices; fewer than 3
        distinct vertices; a vertex too far from the rest; several connected
        components; non-manifold edges or vertices; no boundary (closed
        surface); non-orientable surface; genus above 0 (a surface with
        handles).
    """
    vertices, faces = validate_arrays(mesh.vertices, mesh.faces)
    if _fewer_than_three_referenced(vertices, faces):
        raise InputError("the mesh has fewer than 3 distinct vertices")
    frame = frame_of(vertices, faces)
    original = vertices
    mesh, area, normals, kept = _clean(replace(
        mesh, vertices=frame.apply(vertices), faces=faces,
        repairs=tuple(mesh.repairs) + outlier_notes(frame)))
    vertices, faces = mesh.vertices, mesh.faces
    if len(faces) == 0:
        raise InputError("the mesh has no faces left after removing zero-area faces")
    n = len(vertices)

    # Pairs of independent checks run on both cores, so that the bowtie
    # and orientation tests overlap; the errors still come in the order
    # above.
    parallel = len(faces) >= tolerances.PARALLEL_CHECK_MIN_FACES
    components = on_second_core(parallel, topology.connected_components, faces, n)
    edges = topology.edge_counts(faces)
    n_comp, _ = components.result()
    if n_comp > 1:
        raise InputError(
            f"the mesh has {n_comp:,} connected components; "
            "hlle-uv needs one connected surface"
        )

    counts = edges[1]
    n_nonmanifold = int((counts > 2).sum())
    if n_nonmanifold:
        raise InputError(
            f"{count_words(n_nonmanifold, 'non-manifold edge')} "
            "(shared by more than two faces)"
        )

    bowties = on_second_core(parallel, topology.nonmanifold_vertices, faces, n, edges=edges)
    try:
        flip, failure = topology.orientation_flips(faces, weights=area, edges=edges), None
    except Exception as exc:  # raised only if no earlier check refuses the mesh
        flip, failure = None, exc
    bowties = bowties.result()
    if len(bowties):
        raise InputError(
            f"{count_words(len(bowties), 'non-manifold vertex', 'non-manifold vertices')}"
            " (where separate fans of faces touch at a single point)"
        )

    if not np.any(counts == 1):
        raise InputError("no boundary: hlle-uv flattens open surfaces")

    if failure is not None:
        raise failure
    if flip is None:
        raise InputError(
            "the surface is not orientable (like a Moebius strip); "
            "hlle-uv needs an orientable surface"
        )
    genus, n_loops = surface_genus(faces, n, edges)
    if genus:
        raise InputError(
            f"the surface has genus {genus} ({count_words(genus, 'handle')}) and "
            f"{count_words(n_loops, 'boundary loop')}: only a surface of genus 0 "
            "(a disk with holes) flattens without cuts"
        )
    n_flip = int(flip.sum())
    if n_flip:
        faces = faces.copy()
        faces[flip] = faces[flip][:, ::-1]
        mesh = replace(
            mesh,
            faces=faces,
            repairs=mesh.repairs
            + (f"re-oriented {count_words(n_flip, 'face')} for consistent orientation",),
        )
        edges = area = normals = None
    source = replace(mesh, vertices=original if kept is None else
                     np.ascontiguousarray(original[kept]))
    return source, mesh, edges, area, normals
