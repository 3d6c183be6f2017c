"""Local Hessian estimators of neighbourhoods, and whether their fits are stable.

Donoho & Grimes (2003) estimate, for every point, a functional that maps
the values of a function on the point's neighbourhood to the Hessian of
that function in the neighbourhood's tangent coordinates
(:func:`local_hessian_estimators`): a least-squares quadratic (or cubic)
fit in the coordinates of :mod:`hlle_uv.hlle.neighbourhoods`.  On a
nearly collinear neighbourhood that fit would amplify whatever in the
function is not quadratic: :func:`fit_conditioning` and :func:`poor_fits`
rate the neighbourhoods, and the poor ones grow.

All neighbourhoods of one size are processed together (stacked
``np.linalg.qr``, or Gram–Schmidt written out over the stack); there is
no Python loop over points.
"""

from __future__ import annotations

import numpy as np

from hlle_uv import _native as native
from hlle_uv.hlle.neighbourhoods import batches, cached_tangent_coordinates, tangent_coordinates


def fit_conditioning(points, hoods, rows, *, normals=None):
    """How well each neighbourhood supports a quadratic fit.

    Returns the ratio of smallest to largest singular value of the
    scale-free design matrix ``[1, u, v, u², uv, v²]``.  Nearly collinear
    neighbourhoods (slivers along a boundary, a thin strip of points) give
    ratios near zero: their Hessian estimate would amplify whatever in the
    function is not quadratic.

    Parameters
    ----------
    points : (n, 3) float
    hoods : Neighbourhoods
    rows : (r,) int
        Which neighbourhoods to rate.
    normals : (n, 3) float, optional

    Returns
    -------
    (r,) float64
    """
    out = np.empty(len(rows))
    for size, sel in batches(hoods.sizes[rows]):
        out[sel] = _conditioning(points, rows[sel], size, hoods, normals)
    return out


def poor_fits(points, hoods, rows, threshold, *, normals=None, tangents=None):
    """Which neighbourhoods have a :func:`fit_conditioning` below ``threshold``.

    The same answer as ``fit_conditioning(...) < threshold``, mostly without
    eigenvalues: the ratio is ``sqrt(λmin / λmax)`` of the 6×6 Gram matrix
    ``G = YᵀY``, and ``λmax ≤ ‖G‖_F``, so a Cholesky factorization of
    ``G - 2 threshold² ‖G‖_F I`` that succeeds proves the ratio is above
    ``threshold`` (the factor 2 leaves room for the factorization's
    rounding, far above it).  Only the neighbourhoods it cannot clear get
    ``eigvalsh``: most neighbourhoods are well conditioned, and their
    eigenvalues would be most of the test's cost.

    Parameters
    ----------
    points : (n, 3) float
    hoods : Neighbourhoods
    rows : (r,) int
    threshold : float
    normals : (n, 3) float, optional
    tangents : TangentCache, optional
        Keeps the neighbourhoods' tangent coordinates for the energy.

    Returns
    -------
    (r,) bool
    """
    out = np.empty(len(rows), dtype=bool)
    if tangents is not None:
        tangents.reserve(int(hoods.sizes[rows].sum()))
    for size, sel in batches(hoods.sizes[rows]):
        centres = rows[sel]
        t = cached_tangent_coordinates(points, centres, hoods.members(centres, size), normals,
                                       tangents)
        cleared = np.empty(len(sel), dtype=bool)
        # Compiled: it rounds differently from fit_conditioning's einsum, by
        # some 1e-16 of ‖G‖, well inside the certificate's margin, so what it
        # clears has a ratio above threshold either way; what it cannot clear
        # is rated as before, from the same coordinates.
        _cleared_fits(t, float(threshold), cleared)
        poor = np.zeros(len(sel), dtype=bool)
        doubtful = np.flatnonzero(~cleared)
        if len(doubtful):
            poor[doubtful] = _ratio(_gram(_monomials(t[doubtful], 2))) < threshold
        out[sel] = poor
    return out


def _conditioning(points, centres, size, hoods, normals):
    """:func:`fit_conditioning` of neighbourhoods of one size."""
    return _ratio(_gram(_fit_design(points, centres, size, hoods, normals)))


def _fit_design(points, centres, size, hoods, normals):
    """Quadratic design matrices ``Y`` of neighbourhoods of one size, (g, size, 6)."""
    idx = hoods.members(centres, size)
    return _monomials(tangent_coordinates(points, centres, idx, normals), 2)


def _gram(y):
    """``YᵀY`` of a stack of design matrices, (g, 6, 6)."""
    return np.einsum("gki,gkj->gij", y, y)


def _ratio(gram):
    """Singular-value ratio of each Y from the eigenvalues of its Gram matrix.

    A third cheaper than stacked SVDs of the k×6 matrices, and the ratios
    of interest (down to MIN_FIT_CONDITIONING) are far above the round-off
    that squaring brings in.
    """
    ev = np.linalg.eigvalsh(gram)
    return np.sqrt(np.maximum(ev[:, 0], 0.0) / np.maximum(ev[:, -1], 1e-300))


def _monomials(t, degree):
    """Fit basis in tangent coordinates ``t`` of shape (g, k, 2)."""
    u = t[..., 0]
    v = t[..., 1]
    cols = [np.ones_like(u), u, v, u * u, u * v, v * v]
    if degree >= 3:
        cols += [u * u * u, u * u * v, u * v * v, v * v * v]
    return np.stack(cols, axis=-1)


def local_hessian_estimators(points, centres, idx, *, normals=None, degree=2, unbend=False,
                             tangents=None):
    """Hessian estimators of a stack of equal-size neighbourhoods.

    Parameters
    ----------
    points : (n, 3) float
        All point positions.
    centres : (g,) int
        The point each neighbourhood belongs to.
    idx : (g, k) int
        Point indices of each neighbourhood.
    normals : (n, 3) float, optional
        Unit surface normals at the points.  When given, the tangent plane
        of a neighbourhood is the one at its centre point.  Without them it
        is the least-squares plane of the neighbourhood (an SVD, as in
        Donoho–Grimes); on a curved surface that plane is tilted by
        O(h / radius) wherever the neighbourhood is lopsided, which leaks the
        surface's own curvature into the Hessian of the flat coordinates.
    degree : {2, 3}
        2 is Donoho–Grimes: Gram–Schmidt of ``[1, u, v, u², uv, v²]`` and the
        last three orthonormal columns.  3 fits cubic terms too, so the
        quadratic coefficients estimate the Hessian at the centre point
        without the bias that surface curvature puts into the tangent
        projection (needs ``k >= 10``).
    unbend : bool
        With ``normals``, place neighbours at their arc length along the
        normal section instead of their projection
        (:func:`hlle_uv.hlle.neighbourhoods.tangent_coordinates`).  It
        pays off on coarse samples, where neighbours are far apart compared
        to the curvature radius; on a fine 1-ring it only adds noise.
    tangents : TangentCache, optional
        Tangent coordinates the conditioning test computed (not with
        ``unbend``).

    Returns
    -------
    (g, 3, k) float64
        Row ``r`` of block ``j`` maps the values on ``idx[j]`` to one
        component of the Hessian.  Every block annihilates constants and
        functions affine in the tangent coordinates.
    """
    t = cached_tangent_coordinates(points, centres, idx, normals, tangents, unbend)
    if degree == 2:
        # Donoho–Grimes: the orthonormal quadratic directions.
        out = np.empty((t.shape[0], 3, t.shape[1]))
        _quadratic_directions(np.ascontiguousarray(t), out)
        return out
    y = _monomials(t, degree)
    q, r = np.linalg.qr(y)
    # Least-squares quadratic coefficients: rows 3..5 of R^-1 Q^T.
    coef = np.linalg.solve(r, np.swapaxes(q, 1, 2))[:, 3:6, :]
    # Frobenius weights of the Hessian (f_uu = 2c_uu, f_uv = c_uv, f_vv = 2c_vv),
    # normalised so each neighbourhood carries comparable weight.
    coef = coef * np.array([2.0, np.sqrt(2.0), 2.0])[None, :, None]
    norm = np.sqrt(np.sum(coef * coef, axis=(1, 2)))
    norm[norm == 0] = 1.0
    return coef / norm[:, None, None] * np.sqrt(3.0)


_library = native.load("hessian")
_quadratic_directions_loop = native.declare(
    _library, "quadratic_directions", None,
    native.REALS, native.INT, native.INT, native.REALS_OUT, native.REALS_OUT)
_cleared_fits_loop = native.declare(
    _library, "cleared_fits", None,
    native.REALS, native.INT, native.INT, native.REAL, native.FLAGS_OUT)


def _quadratic_directions(t, out):
    """Last three columns of the Gram–Schmidt orthonormalization of each ``Y``.

    ``Y = [1, u, v, u², uv, v²]`` of the tangent coordinates ``t`` (as
    :func:`_monomials`).  Modified Gram–Schmidt in one compiled loop (a
    third of the time of numpy's stacked Householder QRs): each inner
    product adds its k terms in turn, so a neighbourhood's estimator does
    not depend on the others.
    Only the span of the three columns matters (``H`` sums their
    projector), and for design matrices no worse conditioned than
    MIN_FIT_CONDITIONING Gram–Schmidt stays orthogonal to near round-off.
    A column of zero length (coincident points) gives inf/nan.

    Parameters
    ----------
    t : (g, k, 2) float
    out : (g, 3, k) float64, C-ordered
        Written in place.
    """
    t = native.reals(t)
    g, k = t.shape[0], t.shape[1]
    _quadratic_directions_loop(t, g, k, out, np.empty((6, k)))


def _cleared_fits(t, threshold, cleared):
    """The certificate of :func:`poor_fits` for each neighbourhood.

    Whether the Cholesky factorization of ``G - 2 threshold² ‖G‖_F I``
    succeeds, ``G = YᵀY`` the Gram matrix of the quadratic design ``Y`` of
    the tangent coordinates (its upper triangle, the neighbours added in
    turn).

    Parameters
    ----------
    t : (g, k, 2) float
    threshold : float
    cleared : (g,) bool, C-ordered
        Written in place.
    """
    t = native.reals(t)
    _cleared_fits_loop(t, t.shape[0], t.shape[1], threshold, cleared)
