"""The 3D shapes a map aims for, and the distortion energies measured against them.

:class:`Reference` holds every triangle's frame in its own plane; the
energies (Garanzha's foldover-free energy, Sander's stretch, the
symmetric Dirichlet energy), the determinants and the flip-free step bound
read it in one compiled loop over the triangles each
(:mod:`hlle_uv._native.kernels`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from hlle_uv import _native as native
from hlle_uv import tolerances
from hlle_uv._native import kernels


@dataclass(frozen=True)
class Reference:
    """The 3D triangles in their own planes: the shapes the map aims for.

    Attributes
    ----------
    faces : (m, 3) int64
    inverse_edges : (4, m) float64
        Entries ``b00, b01, b10, b11`` of ``B = E⁻¹``, where the columns of
        ``E`` are the triangle's edges ``b - a`` and ``c - a`` in an
        orthonormal frame of its plane; the Jacobian of a UV triangle with
        edge matrix ``U`` (columns ``b - a``, ``c - a``) is ``J = U B``.
    area : (m,) float64
        3D areas, the weights of every energy.

    Every energy, gradient and step bound reads these in one compiled loop
    over the triangles (:mod:`hlle_uv._native.kernels`), so no sparse (m, n) edge
    gather matrix is built (at a million vertices one would take 96 MB).
    """

    faces: np.ndarray
    inverse_edges: np.ndarray
    area: np.ndarray

    @property
    def total_area(self) -> float:
        return float(self.area.sum())

    @functools.cached_property
    def corners(self):
        """(m, 3) int64, C-ordered: ``faces`` as the kernels take them."""
        return native.indices(self.faces)

    @functools.cached_property
    def weights(self):
        """(m,) float64: ``area / total_area``, the energies' triangle weights."""
        return np.ascontiguousarray(self.area / self.total_area, dtype=np.float64)


def reference_shapes(vertices, faces):
    """Per-triangle reference frames, see :class:`Reference`."""
    # C-ordered int64: the layout hlle_uv._native.kernels is compiled for.
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    # One compiled pass: numpy passes would hold the interpreter lock, and
    # run several times slower beside the second core's Hessian.
    m, n = len(faces), len(vertices)
    inverse, area = np.empty((4, m)), np.empty(m)
    kernels.reference_frames(vertices, native.vertex_indices(faces, n),
                             inverse, area)
    return Reference(faces=faces, inverse_edges=inverse, area=area)


def regularized_determinant(det, eps):
    """Garanzha's regularized determinant ``χ(det, ε)``, positive for any ``det``.

    Parameters
    ----------
    det : (m,) float
    eps : float

    Returns
    -------
    chi : (m,) float64
    root : (m,) float64
        ``sqrt(ε² + det²)``, which the energy's gradient reuses.
    """
    root = np.sqrt(eps * eps + det * det)
    # Cancellation-free form for negative determinants.
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(det >= 0, 0.5 * (det + root), 0.5 * eps * eps / (root - det))
    return out, root


def determinants(uv, ref):
    """``det J`` of every triangle, (m,): one compiled pass, without the
    Jacobians' four (m,) arrays."""
    out = np.empty(len(ref.faces))
    kernels.determinants(uv, ref.corners, ref.inverse_edges, out)
    return out


def untangle_energy(uv, ref, eps, *, theta=tolerances.UNTANGLE_AREA_WEIGHT):
    """Foldover-free energy and gradient (Garanzha et al. 2021).

    ``f = [(1-θ)‖J‖² + θ(det J² + 1)] / χ(det J, ε)``, area weighted and
    divided by the total area, finite for inverted triangles.

    Parameters
    ----------
    uv : (n, 2) float
    ref : Reference
    eps : float
    theta : float
        Weight of the area term, which fixes the scale of a free boundary.

    Returns
    -------
    energy : float
    gradient : (n, 2) float64
    """
    uv = native.reals(uv)
    gradient = np.empty_like(uv)
    energy = kernels.untangle_energy(uv, ref.corners, ref.inverse_edges, ref.weights,
                                     float(eps), float(theta), gradient)
    return float(energy), gradient


def stretch_energy(uv, ref):
    """Squared area-normalized Sander L2 stretch, and its gradient.

    ``F = (Σ A det J / Σ A) · Σ A (1/σ1² + 1/σ2²) / (2 Σ A)``, which equals
    ``stretch_l2²`` of the map for a flip-free layout and is invariant under
    uniform scaling of the UVs.  ``1/σ1² + 1/σ2² = ‖J‖² / det J²``.
    ``F ≥ 1``, with equality only for an isometry up to scale:
    ``(1/σ1² + 1/σ2²)/2 ≥ 1/det`` and, by Cauchy-Schwarz with weights that
    sum to one, ``(Σ w det)(Σ w/det) ≥ 1``.

    Returns ``inf`` (and no gradient) if any weighted triangle is inverted
    or degenerate.  One compiled loop over the triangles for the sums, one
    for the gradient (:mod:`hlle_uv._native.kernels`).

    Returns
    -------
    energy : float
    gradient : (n, 2) float64 or None
    """
    uv = native.reals(uv)
    q, s = kernels.stretch_sums(uv, ref.corners, ref.inverse_edges, ref.weights, True)
    if q == np.inf:
        return np.inf, None
    gradient = np.empty_like(uv)
    kernels.stretch_gradient(uv, ref.corners, ref.inverse_edges, ref.weights, q, s, gradient)
    return s * q, gradient


def symmetric_dirichlet_energy(uv, ref):
    """Area-weighted mean of ``‖J‖² + ‖J⁻¹‖²`` (4 at an isometry), and its gradient."""
    uv = native.reals(uv)
    gradient = np.empty_like(uv)
    energy = kernels.symmetric_dirichlet_energy(uv, ref.corners, ref.inverse_edges, ref.weights,
                                                gradient)
    if energy == np.inf:
        return np.inf, None
    return float(energy), gradient


def max_safe_step(uv, direction, ref):
    """Largest step along ``direction`` before any triangle's area vanishes.

    The signed UV area of a triangle is quadratic in the step ``t``; the
    smallest positive root over the triangles (with positive 3D area) is
    returned, or ``inf`` (one compiled loop, :func:`hlle_uv._native.kernels.safe_step`).
    """
    return kernels.safe_step(uv, direction, ref.corners, ref.weights)


def flip_free(uv, faces, ref):
    """Whether every triangle of ``uv`` (n, 2) is positively oriented.

    With ``ref`` (a :class:`Reference` of ``faces``): every triangle of
    positive 3D area has ``det J`` above ``FLIP_FREE_MIN_DET``.  Without
    (``None``): every signed UV area is positive.
    """
    if ref is None:
        a, b, c = uv[faces[:, 0]], uv[faces[:, 1]], uv[faces[:, 2]]
        area = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
        return bool(np.all(area > 0))
    return min_determinant(uv, ref) > tolerances.FLIP_FREE_MIN_DET


def min_determinant(uv, ref):
    """The smallest ``det J`` over the triangles of positive 3D area, a float."""
    return float(determinants(uv, ref)[ref.area > 0].min())
