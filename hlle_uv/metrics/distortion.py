"""Distortion, validity and coverage metrics of a UV map.

Every field is documented in ``docs/metrics.md``.  In short: each triangle's
Jacobian from its 3D plane to its UV triangle is computed after scaling the
UVs uniformly so that the total UV area equals the total 3D area; its
singular values ``s1 >= s2`` give stretch, conformal and area distortion.
Coverage fields are measured on the UVs as given (no rescaling) on a texel
grid of the unit square (see :mod:`hlle_uv.pictures.raster`).
"""

from __future__ import annotations

import numpy as np

from hlle_uv import _native as native
from hlle_uv import execution, tolerances
from hlle_uv.geometry.crossings import boundary_self_intersections
from hlle_uv.pictures.raster import coverage_counts


def corner_uv(faces, uv):
    """UVs per corner, from per-vertex or per-corner UVs.

    Every measure of a map (and every picture of one) takes either form:
    per-vertex UVs, or per-corner UVs of a map with seams.

    Parameters
    ----------
    faces : (m, 3) int
    uv : (n, 2) float or (m, 3, 2) float

    Returns
    -------
    (m, 3, 2) float64

    Raises
    ------
    ValueError
        ``uv`` has neither shape, or per-corner UVs of another face count.
    """
    uv = np.asarray(uv, dtype=np.float64)
    if uv.ndim == 2 and uv.shape[1] == 2:
        return uv[faces]
    if uv.ndim == 3 and uv.shape[1:] == (3, 2):
        if len(uv) != len(faces):
            raise ValueError(
                f"per-corner uv has {len(uv)} faces, mesh has {len(faces)}"
            )
        return uv
    raise ValueError(f"uv must have shape (n, 2) or (m, 3, 2), got {uv.shape}")


def triangle_singular_values(vertices, faces, uv):
    """Per-triangle Jacobian singular values of the 3D -> UV map.

    UVs are used as given (no area normalisation).

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    uv : (n, 2) float or (m, 3, 2) float
        Per-vertex or per-corner UVs.

    Returns
    -------
    sigma1 : (m,) float64
        Largest singular value.
    sigma2 : (m,) float64
        Smallest singular value, ``>= 0``.
    det : (m,) float64
        Jacobian determinant, ``sigma1 * sigma2`` signed by orientation;
        ``nan`` where the 3D triangle has zero area.
    area3d : (m,) float64
        3D triangle areas.
    area_uv : (m,) float64
        Signed UV areas (positive = counter-clockwise).
    """
    faces = np.asarray(faces, dtype=np.int64)
    tuv = corner_uv(faces, uv)
    out = np.empty((5, len(faces)))
    faces = native.vertex_indices(faces, len(vertices))
    _singular_values(vertices, faces, tuv, out)
    return tuple(out)


_library = native.load("metrics")
_singular_values_loop = native.declare(
    _library, "singular_values", None,
    native.REALS, native.INDICES, native.INT, native.REALS, native.REALS_OUT)
_angle_sums_loop = native.declare(
    _library, "angle_sums", None, native.REALS, native.INDICES, native.INT, native.REALS_OUT)


def _singular_values(vertices, faces, tuv, out):
    """:func:`triangle_singular_values` of every triangle into ``out``.

    Term for term the arithmetic of the numpy whole-array formulas, in one
    pass without their temporaries, so the numbers are the same (a test
    compares them); a triangle without 3D area gives nan/inf as they do.
    The frame of each
    triangle's plane has x along its first edge and y = n × x, so the 3D
    triangle is counter-clockwise in it; the closed-form SVD of the 2×2
    Jacobian is Blinn's split into similarity and anti-similarity parts.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
        Indices below n (not checked).
    tuv : (m, 3, 2) float
        UVs per corner.
    out : (5, m) float64, C-ordered
        Written in place: sigma1, sigma2, det, 3D area, signed UV area.
    """
    faces = native.indices(faces)
    _singular_values_loop(native.reals(vertices), faces, len(faces), native.reals(tuv), out)


def distortion_metrics(vertices, faces, uv, *, coverage_resolution=1024,
                       boundary_loops=None, aspect=1.0, executor=None):
    """Distortion, flip, degeneracy and coverage metrics of a UV map.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
        Triangles; their vertex order defines the 3D orientation.
    uv : (n, 2) float or (m, 3, 2) float
        Per-vertex UVs, or per-corner UVs (maps with seams).
    coverage_resolution : int
        Texels per side of the grid ``uv_fill`` and ``overlap`` are
        measured on.
    boundary_loops : list of (k,) int arrays, optional
        When given (per-vertex ``uv`` only), the number of crossing pairs of
        boundary edges is reported as ``boundary_intersections``, and the
        number of interior vertices the UV triangles wind around twice or
        more as ``branch_vertices``.
    aspect : float
        Width over height of the image the UVs address.  The distortion
        fields are measured in texel space (``v`` divided by ``aspect``),
        where a texel is square: on a non-square image, UVs whose texels
        cover squares of the surface are distortion-free.  The coverage
        fields count the texels of the image covered, whatever its shape.
    executor : hlle_uv.execution.Executor, optional
        Computes the coverage raster and the branch vertices beside the
        rest on big meshes (default:
        :func:`hlle_uv.execution.default_executor`).

    Returns
    -------
    dict
        ``stretch_l2``, ``stretch_linf``, ``conformal``, ``area``,
        ``uv_fill``, ``overlap`` (Python floats; the four distortion values
        are ``float('inf')`` when any triangle is degenerate in UV),
        ``flipped``, ``degenerate``, ``n_vertices``, ``n_faces`` (ints) and
        optionally ``boundary_intersections`` and ``branch_vertices`` (ints).  See
        ``docs/metrics.md``.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    tuv = corner_uv(faces, uv)
    if not np.all(np.isfinite(tuv)):
        raise ValueError("uv contains non-finite values")
    # The coverage raster and the branch vertices are independent of the
    # rest: on the second thread, while the calling one computes the rest.
    executor = execution.default_executor() if executor is None else executor
    parallel = len(faces) >= execution.PARALLEL_CHECK_MIN_FACES
    coverage = executor.maybe(parallel, coverage_counts, tuv, coverage_resolution)
    if boundary_loops is not None:
        uvv = np.asarray(uv, dtype=np.float64)
        if uvv.ndim != 2:
            raise ValueError("boundary_loops needs per-vertex uv of shape (n, 2)")
        branches = executor.maybe(parallel, branch_vertices, uvv, faces, boundary_loops)
    texel_uv = tuv if aspect == 1.0 else tuv * np.array([1.0, 1.0 / float(aspect)])
    s1, s2, _det, area3d, area_uv = triangle_singular_values(vertices, faces, texel_uv)
    out = _distortion_fields(s1, s2, area3d, area_uv)
    out.update(_coverage_fields(coverage.result()))
    out.update(n_vertices=len(vertices), n_faces=len(faces), texture_aspect=float(aspect))
    if boundary_loops is not None:
        out["boundary_intersections"] = boundary_self_intersections(uvv, boundary_loops)
        out["branch_vertices"] = branches.result()
    return out


def _distortion_fields(s1, s2, area3d, area_uv):
    """The distortion, flip and degeneracy fields of :func:`distortion_metrics`.

    Parameters
    ----------
    s1, s2, area3d, area_uv : (m,) float64
        As :func:`triangle_singular_values` returns them.

    Returns
    -------
    dict
        ``stretch_l2``, ``stretch_linf``, ``conformal``, ``area``,
        ``flipped``, ``degenerate``, in that order.
    """
    n_faces = len(s1)
    abs_uv = np.abs(area_uv)
    mean_uv = abs_uv.mean() if n_faces else 0.0
    degenerate = abs_uv <= tolerances.DEGENERATE_UV_RELATIVE * mean_uv
    # A 3D triangle without area has no plane to measure from: it carries
    # no weight and is neither flipped nor degenerate.
    valid3d = area3d > tolerances.ZERO_AREA_RELATIVE * (area3d.mean() if n_faces else 0.0)
    degenerate &= valid3d
    good = valid3d & ~degenerate

    total3d = area3d[valid3d].sum()
    total_uv = abs_uv[valid3d].sum()
    # Uniform UV scale making total |UV area| equal to the 3D area; the
    # Jacobian scales linearly with it.
    scale = np.sqrt(total3d / total_uv) if total_uv > 0 else 0.0
    s1 = s1 * scale
    s2 = s2 * scale

    inf = float("inf")
    if degenerate.any() or not good.any():
        stretch_l2 = stretch_linf = conformal = area = inf
    else:
        w = area3d[good]
        a, b = s1[good], s2[good]
        wsum = w.sum()
        stretch_l2 = float(np.sqrt(np.sum(w * 0.5 * (1.0 / a**2 + 1.0 / b**2)) / wsum))
        stretch_linf = float(np.max(1.0 / b))
        conformal = float(np.sum(w * (a / b)) / wsum)
        area = float(np.sum(w * np.abs(np.log(a * b))) / wsum)

    flipped = int(np.count_nonzero(good & (area_uv < 0)))
    return {
        "stretch_l2": stretch_l2,
        "stretch_linf": stretch_linf,
        "conformal": conformal,
        "area": area,
        "flipped": flipped,
        "degenerate": int(np.count_nonzero(degenerate)),
    }


def _coverage_fields(counts):
    """``uv_fill`` and ``overlap`` of :func:`distortion_metrics` from the coverage raster.

    Parameters
    ----------
    counts : (res, res) int
        :func:`hlle_uv.pictures.raster.coverage_counts` of the map.

    Returns
    -------
    dict
    """
    covered = int(np.count_nonzero(counts))
    uv_fill = covered / counts.size
    overlap = int(np.count_nonzero(counts > 1)) / covered if covered else 0.0
    return {"uv_fill": float(uv_fill), "overlap": float(overlap)}


def branch_vertices(uv, faces, boundary_loops):
    """Interior vertices that the UV triangles around them wind around twice or more.

    Such a vertex has every triangle positive and still covers its
    neighbourhood twice (its UV angles add up to 4π or more): a fold that
    no triangle's sign shows.  It comes with a boundary loop turning the
    wrong way (a hole turned inside out; Gauss–Bonnet), which is what
    ``overlap`` sees at its raster's resolution.

    Parameters
    ----------
    uv : (n, 2) float
    faces : (m, 3) int
    boundary_loops : list of (k,) int arrays
        The boundary vertices; the others are interior.

    Returns
    -------
    int
    """
    faces = np.asarray(faces, dtype=np.int64)
    n = len(uv)
    total = np.zeros(n)
    _angle_sums(uv, native.vertex_indices(faces, n), total)
    interior = np.ones(n, dtype=bool)
    for loop in boundary_loops:
        interior[np.asarray(loop)] = False
    interior &= np.bincount(faces.ravel(), minlength=n) > 0
    winding = np.rint(total[interior] / (2.0 * np.pi))
    return int(np.count_nonzero(winding >= 2))


def _angle_sums(uv, faces, total):
    """Add every triangle's UV angle at each corner to its vertex's ``total``.

    Corner 0 of every face first, then corner 1, then 2 (the order of a
    bincount over the corner columns, the whole-array formula a test
    compares with; libm's atan2 may differ from numpy's in the last bit).

    Parameters
    ----------
    uv : (n, 2) float
    faces : (m, 3) int
        Indices below n (not checked).
    total : (n,) float64, C-ordered
        Added to in place.
    """
    faces = native.indices(faces)
    _angle_sums_loop(native.reals(uv), faces, len(faces), total)
