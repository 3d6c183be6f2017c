"""Turn the HLLE layout into an injective, low-stretch map, boundary free.

A plain HLLE embedding folds over where the surface is strongly curved.
Refinement keeps the HLLE layout as the starting point and has two steps:

1. **untangle**: minimize the foldover-free energy of Garanzha et al.
   (2021, "Foldover-free maps in 50 lines of code"), which stays finite on
   inverted triangles and whose regularization ``ε`` shrinks until every
   triangle has a positive Jacobian determinant;
2. **isometric**: from that flip-free map, minimize the area-normalized
   geometric stretch of Sander et al. (2001) itself, the ``stretch_l2``
   metric squared, with a line search that never lets a triangle reach a
   zero determinant.

Both are minimized by L-BFGS whose initial inverse Hessian is a Laplacian
solve (a Sobolev preconditioner), which makes the step count nearly
independent of mesh size.  The boundary is free throughout: no vertex is
pinned, no cut is made, and the map stays one chart with all its holes.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import tolerances, topology
from .errors import SolverError
from .metrics import boundary_self_intersections

log = logging.getLogger("hlle_uv")

REFINE_MODES = ("isometric", "untangle", "none")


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
    gather : (2, m, n) sparse
        ``gather[0] @ uv`` is ``uv[b] - uv[a]`` per face, ``gather[1]`` the
        same for ``c - a``; their transposes scatter gradients back.
    """

    faces: np.ndarray
    inverse_edges: np.ndarray
    area: np.ndarray
    gather: tuple

    @property
    def total_area(self) -> float:
        return float(self.area.sum())


def reference_shapes(vertices, faces):
    """Per-triangle reference frames, see :class:`Reference`."""
    faces = np.asarray(faces, dtype=np.int64)
    v = vertices[faces]
    e1 = v[:, 1] - v[:, 0]
    e2 = v[:, 2] - v[:, 0]
    l1 = np.linalg.norm(e1, axis=1)
    normal = np.cross(e1, e2)
    twice_area = np.linalg.norm(normal, axis=1)
    good = (l1 > 0) & (twice_area > 0)
    x = np.zeros_like(e1)
    x[good] = e1[good] / l1[good, None]
    y = np.zeros_like(e1)
    y[good] = np.cross(normal[good] / twice_area[good, None], x[good])
    # E = [[l1, e2.x], [0, e2.y]] is upper triangular: invert in closed form.
    e00, e01, e11 = l1, np.einsum("ij,ij->i", e2, x), np.einsum("ij,ij->i", e2, y)
    # Zero-area reference triangles carry no weight; give them a harmless
    # identity frame so nothing divides by zero.
    e00 = np.where(good, e00, 1.0)
    e01 = np.where(good, e01, 0.0)
    e11 = np.where(good, e11, 1.0)
    inverse = np.stack([1.0 / e00, -e01 / (e00 * e11), np.zeros_like(e00), 1.0 / e11])
    area = np.where(good, 0.5 * twice_area, 0.0)
    m, n = len(faces), len(vertices)
    rows = np.repeat(np.arange(m), 2)
    ones = np.tile([-1.0, 1.0], m)
    gather = tuple(
        sp.csr_matrix((ones, (rows, faces[:, [0, k]].ravel())), shape=(m, n))
        for k in (1, 2)
    )
    return Reference(faces=faces, inverse_edges=inverse, area=area, gather=gather)


def _jacobian(uv, ref):
    """Entries ``(j00, j01, j10, j11)`` of every triangle's Jacobian."""
    u1 = ref.gather[0] @ uv  # (m, 2): edge b - a
    u2 = ref.gather[1] @ uv  # (m, 2): edge c - a
    b00, b01, b10, b11 = ref.inverse_edges
    return (u1[:, 0] * b00 + u2[:, 0] * b10, u1[:, 0] * b01 + u2[:, 0] * b11,
            u1[:, 1] * b00 + u2[:, 1] * b10, u1[:, 1] * b01 + u2[:, 1] * b11)


def _scatter(ref, g00, g01, g10, g11):
    """Vertex gradient (n, 2) from per-triangle dF/dJ entries."""
    b00, b01, b10, b11 = ref.inverse_edges
    # dF/dU = dF/dJ Bᵀ; column 0 belongs to edge b - a, column 1 to c - a.
    col0 = np.stack([g00 * b00 + g01 * b01, g10 * b00 + g11 * b01], axis=1)
    col1 = np.stack([g00 * b10 + g01 * b11, g10 * b10 + g11 * b11], axis=1)
    return ref.gather[0].T @ col0 + ref.gather[1].T @ col1


def _chi(det, eps):
    """Garanzha's regularized determinant, positive for any ``det``."""
    root = np.sqrt(eps * eps + det * det)
    # Cancellation-free form for negative determinants.
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(det >= 0, 0.5 * (det + root), 0.5 * eps * eps / (root - det))
    return out, root


def _det(j00, j01, j10, j11):
    return j00 * j11 - j01 * j10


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
    j00, j01, j10, j11 = _jacobian(uv, ref)
    det = _det(j00, j01, j10, j11)
    chi, root = _chi(det, eps)
    frob = j00 * j00 + j01 * j01 + j10 * j10 + j11 * j11
    f = ((1 - theta) * frob + theta * (det * det + 1)) / chi
    w = ref.area / ref.total_area
    a = w * (1 - theta) * 2 / chi
    # d det / dJ is the cofactor matrix [[j11, -j10], [-j01, j00]].
    c = w * (theta * 2 * det / chi - f / root)
    grad = _scatter(ref, a * j00 + c * j11, a * j01 - c * j10, a * j10 - c * j01, a * j11 + c * j00)
    return float(np.dot(w, f)), grad


def stretch_energy(uv, ref):
    """Squared area-normalized Sander L2 stretch, and its gradient.

    ``F = (Σ A det J / Σ A) · Σ A (1/σ1² + 1/σ2²) / (2 Σ A)``, which equals
    ``stretch_l2²`` of the map for a flip-free layout and is invariant under
    uniform scaling of the UVs.  ``1/σ1² + 1/σ2² = ‖J‖² / det J²``.

    Returns ``inf`` (and no gradient) if any weighted triangle is inverted
    or degenerate.

    Returns
    -------
    energy : float
    gradient : (n, 2) float64 or None
    """
    j00, j01, j10, j11 = _jacobian(uv, ref)
    det = _det(j00, j01, j10, j11)
    weighted = ref.area > 0
    if np.any(det[weighted] <= 0):
        return np.inf, None
    w = ref.area / ref.total_area
    det = np.where(weighted, det, 1.0)
    frob = j00 * j00 + j01 * j01 + j10 * j10 + j11 * j11
    inv_det2 = 1.0 / (det * det)
    q = 0.5 * float(np.dot(w, frob * inv_det2))
    s = float(np.dot(w, det))
    # dF/dJ = w [q cof(J) + s/2 (2J/det² - 2‖J‖² cof(J)/det³)]
    a = w * s * inv_det2
    c = w * (q - s * frob * inv_det2 / det)
    grad = _scatter(ref, a * j00 + c * j11, a * j01 - c * j10, a * j10 - c * j01, a * j11 + c * j00)
    return s * q, grad


def max_safe_step(uv, direction, ref):
    """Largest step along ``direction`` before any triangle's area vanishes.

    The signed UV area of a triangle is quadratic in the step ``t``; the
    smallest positive root over the triangles (with positive 3D area) is
    returned, or ``inf``.
    """
    u1, u2 = ref.gather[0] @ uv, ref.gather[1] @ uv
    d1, d2 = ref.gather[0] @ direction, ref.gather[1] @ direction
    a = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    b = u1[:, 0] * d2[:, 1] + d1[:, 0] * u2[:, 1] - u1[:, 1] * d2[:, 0] - d1[:, 1] * u2[:, 0]
    c = u1[:, 0] * u2[:, 1] - u1[:, 1] * u2[:, 0]
    use = ref.area > 0
    a, b, c = a[use], b[use], c[use]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        disc = b * b - 4 * a * c
        ok = disc >= 0
        sq = np.sqrt(np.where(ok, disc, 0.0))
        # Numerically stable pair of roots; a == 0 degrades to the linear root.
        qv = -0.5 * (b + np.copysign(sq, b))
        r1 = np.where(qv != 0, c / qv, np.inf)
        r2 = np.where(a != 0, qv / a, np.inf)
        r1 = np.where(ok & (r1 > 0), r1, np.inf)
        r2 = np.where(ok & (r2 > 0), r2, np.inf)
        roots = np.minimum(r1, r2)
    return float(roots.min()) if len(roots) else np.inf


class _Preconditioner:
    """Solve with a weighted, clamped cotangent Laplacian of the 3D mesh.

    Near the isometric map the distortion energies' Hessian looks like the
    Dirichlet energy's, which is this Laplacian.  Triangles that are nearly
    collapsed in UV are far stiffer than that, so :meth:`reweight` scales
    each triangle's stencil by its current stiffness (as SLIM's proxy
    matrices do) and refactorizes.  A small diagonal shift stands in for
    the translation the free boundary leaves undetermined.
    """

    def __init__(self, vertices, faces, ref, pinned=None):
        self.n = len(vertices)
        self.faces = faces
        self.pinned = pinned
        v = vertices[faces]
        cot = np.empty((len(faces), 3))
        for k in range(3):
            a = v[:, (k + 1) % 3] - v[:, k]
            b = v[:, (k + 2) % 3] - v[:, k]
            cross = np.linalg.norm(np.cross(a, b), axis=1)
            cot[:, k] = np.einsum("ij,ij->i", a, b) / np.maximum(cross, 1e-300)
        # Obtuse and needle triangles give negative or huge weights; clamp
        # so the matrix stays an M-matrix and well conditioned.
        self.cot = np.clip(cot, 1e-2, 1e2)
        # Factorized on first use: every minimization starts by reweighting
        # to the current stiffness, so an unweighted factorization here
        # would be thrown away.
        self._lu = None

    def reweight(self, stiffness):
        """Refactorize with per-triangle stiffness factors, shape (m,)."""
        faces, n = self.faces, self.n
        w = 0.5 * self.cot * stiffness[:, None]
        rows = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 2], faces[:, 0], faces[:, 0], faces[:, 1]])
        cols = np.concatenate([faces[:, 2], faces[:, 1], faces[:, 0], faces[:, 2], faces[:, 1], faces[:, 0]])
        vals = -np.concatenate([w[:, 0], w[:, 0], w[:, 1], w[:, 1], w[:, 2], w[:, 2]])
        lap = sp.coo_matrix((vals, (rows, cols)), shape=(n, n)).tocsr()
        lap = lap - sp.diags(np.asarray(lap.sum(axis=1)).ravel())
        shift = 1e-6 * float(lap.diagonal().mean())
        matrix = lap + shift * sp.identity(n)
        if self.pinned is not None:
            # Pinned vertices do not move: identity rows and columns keep the
            # solve's result zero there for a gradient that is zero there.
            free = sp.diags((~self.pinned).astype(float))
            matrix = free @ matrix @ free + sp.diags(self.pinned.astype(float))
        self.matrix = matrix.tocsc()
        self._lu = spla.splu(self.matrix, permc_spec="MMD_AT_PLUS_A",
                             options={"SymmetricMode": True})

    def solve(self, g):
        if self._lu is None:
            self.reweight(np.ones(len(self.faces)))
        # SuperLU returns Fortran order; the L-BFGS dot products on mixed
        # layouts are a hundred times slower than on C-ordered arrays.
        return np.ascontiguousarray(self._lu.solve(g))

    def apply(self, x):
        if self._lu is None:
            self.reweight(np.ones(len(self.faces)))
        return self.matrix @ x


def _lbfgs(fun, x, precondition, *, max_iter, safe_step=None, memory=8,
           window=tolerances.REFINE_WINDOW, tol=tolerances.REFINE_WINDOW_DECREASE,
           done=None, stiffness=None, refresh=tolerances.REFINE_REFRESH, guard=None,
           tick=None):
    """Preconditioned L-BFGS with backtracking; returns (x, f, iterations).

    ``safe_step(x, d)`` bounds the step so the iterate stays feasible (no
    triangle inverts).  Stops when the energy fell by less than the
    fraction ``tol`` over the last ``window`` iterations, when ``done(x)``
    (checked every few iterations) says so, or after ``max_iter``.
    ``guard(x_new)`` may veto a step that passed the sufficient-decrease
    test (the boundary-crossing check); a vetoed step is halved like a
    rejected one.  ``tick(iteration, f)`` is called after every step
    (progress reports).
    """
    trail = []
    x = np.ascontiguousarray(x, dtype=np.float64)
    f, g = fun(x)
    if not np.isfinite(f):
        raise SolverError("refinement started from an infeasible map")
    s_hist, y_hist = [], []
    it = 0
    for it in range(1, max_iter + 1):
        if stiffness is not None and it % refresh == 1:
            precondition.reweight(stiffness(x))
        # Two-loop recursion with the preconditioner as initial inverse Hessian.
        q = g.copy()
        alphas = []
        for s, y in zip(reversed(s_hist), reversed(y_hist)):
            rho = 1.0 / _dot(y, s)
            a = rho * _dot(s, q)
            alphas.append((a, rho, s, y))
            q -= a * y
        r = precondition.solve(q)
        if s_hist:
            # Scale H0 = γ P⁻¹ with γ = sᵀy / yᵀP⁻¹y, the secant fit in the
            # preconditioner's norm; the longer sᵀPs / sᵀy step is rejected by
            # the barrier far more often, which costs more than this solve.
            s, y = s_hist[-1], y_hist[-1]
            r *= _dot(s, y) / _dot(y, precondition.solve(y))
        for a, rho, s, y in reversed(alphas):
            b = rho * _dot(y, r)
            r += (a - b) * s
        d = -r
        slope = _dot(g, d)
        if slope >= 0:  # not a descent direction: restart from the preconditioner
            s_hist, y_hist = [], []
            d = -precondition.solve(g)
            slope = _dot(g, d)
        step = 1.0 if s_hist else min(1.0, 1.0 / max(np.abs(d).max(), 1e-300) * 1e-2 * _extent(x))
        if safe_step is not None:
            step = min(step, 0.8 * safe_step(x, d))
        accepted = False
        for _ in range(40):
            x_new = x + step * d
            f_new, g_new = fun(x_new)
            if np.isfinite(f_new) and f_new <= f + 1e-4 * step * slope and (
                    guard is None or guard(x_new)):
                accepted = True
                break
            step *= 0.5
        if not accepted:
            break
        s_vec, y_vec = x_new - x, g_new - g
        if _dot(s_vec, y_vec) > 1e-12 * _dot(s_vec, s_vec) ** 0.5 * _dot(y_vec, y_vec) ** 0.5:
            s_hist.append(s_vec)
            y_hist.append(y_vec)
            if len(s_hist) > memory:
                s_hist.pop(0)
                y_hist.pop(0)
        x, f, g = x_new, f_new, g_new
        trail.append(f)
        if tick is not None:
            tick(it, f)
        if len(trail) > window and trail[-window - 1] - f <= tol * abs(f):
            break
        if done is not None and it % 5 == 0 and done(x):
            break
    return x, f, it


def _dot(a, b):
    """Inner product of two C-ordered (n, 2) arrays.

    einsum rather than BLAS: a threaded BLAS dot waits for a second core,
    which on a shared machine costs milliseconds per call.
    """
    return float(np.einsum("i,i->", a.ravel(), b.ravel()))


def _extent(x):
    return float(np.max(x.max(axis=0) - x.min(axis=0)))


@dataclass(frozen=True)
class RefineReport:
    """What refinement did, for the metrics.

    Attributes
    ----------
    mode : str
    untangle_rounds : int
        ε-rounds of the foldover-free stage (0 when the start was flip-free).
    iterations : int
        L-BFGS iterations over both stages.
    flip_free : bool
        Whether the final map has no inverted or degenerate triangle.
    """

    mode: str
    untangle_rounds: int
    iterations: int
    flip_free: bool


def refine(vertices, faces, uv, *, mode="isometric", max_iter=tolerances.REFINE_MAX_ITER,
           progress=None):
    """Refine a layout into a flip-free (and, by default, low-stretch) map.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
        Consistently oriented.
    uv : (n, 2) float
        Start layout, counter-clockwise where the faces are and at about
        the surface's scale (the metric-correct HLLE layout).
    mode : {"none", "untangle", "isometric"}
    max_iter : int
        L-BFGS iteration cap per stage.
    progress : callable, optional
        ``progress(text)`` is called every few iterations with a short
        description of where refinement is (for a progress line).

    Returns
    -------
    uv : (n, 2) float64
    report : RefineReport
    """
    if mode not in REFINE_MODES:
        raise ValueError(f"unknown refine mode {mode!r}")
    if mode == "none":
        return uv, RefineReport(mode, 0, 0, _flip_free(uv, faces, None))
    ref = reference_shapes(vertices, faces)
    # The energies compare UV triangles with 3D ones: match total areas.
    jac = _jacobian(uv, ref)
    uv_area = float(np.dot(ref.area, np.abs(_det(*jac))))
    x = (uv - uv.mean(axis=0)) * np.sqrt(ref.total_area / max(uv_area, 1e-300))
    precondition = _Preconditioner(vertices, faces, ref)
    loops = topology.boundary_loops(faces)
    iterations = 0
    rounds = 0

    def no_new_crossings(allowed):
        # A free boundary may run into itself: a locally injective map that
        # overlaps globally.  Steps that add boundary crossings are vetoed,
        # and the allowance ratchets down as crossings disappear, so a
        # crossing once resolved never comes back.
        state = {"allowed": allowed}

        def guard(z):
            count = boundary_self_intersections(z, loops)
            if count > state["allowed"]:
                return False
            state["allowed"] = count
            return True

        return guard
    if not _flip_free(x, faces, ref):
        # No crossing guard here: unfolding a fold moves boundary across
        # boundary on the way, so the guard would freeze it.
        # The local result is kept only when it is flip-free without boundary
        # crossings: held vertices cannot move out of the way of a crossing,
        # which a global untangle usually resolves.  A start that already
        # has crossings therefore goes global at once.
        local = None
        if boundary_self_intersections(x, loops) == 0:
            local, rounds, its = _untangle_locally(vertices, faces, x, ref, max_iter=max_iter)
            iterations += its
        if (local is not None and _flip_free(local, faces, ref)
                and boundary_self_intersections(local, loops) == 0):
            x = local
        else:
            x, more_rounds, its = _untangle(x, ref, precondition, max_iter=max_iter,
                                            progress=progress)
            rounds += more_rounds
            iterations += its
    flip_free = _flip_free(x, faces, ref)
    if mode == "isometric" and flip_free:
        fun = lambda z: stretch_energy(z, ref)  # noqa: E731
        safe = lambda z, d: max_safe_step(z, d, ref)  # noqa: E731
        def tick(it, f):
            if progress is not None and it % 10 == 0:
                progress(f"reducing stretch, iteration {it}, stretch_l2 {np.sqrt(f):.4f}")

        x, _, its = _lbfgs(fun, x, precondition, max_iter=max_iter, safe_step=safe,
                           stiffness=lambda z: _stretch_stiffness(z, ref),
                           guard=no_new_crossings(boundary_self_intersections(x, loops)),
                           tick=tick)
        iterations += its
        flip_free = _flip_free(x, faces, ref)
    return x, RefineReport(mode, rounds, iterations, flip_free)


def _clamped(h, ref):
    """Stiffness relative to its area-weighted median, clamped for stability."""
    good = ref.area > 0
    order = np.argsort(h[good])
    cum = np.cumsum(ref.area[good][order])
    median = h[good][order][np.searchsorted(cum, 0.5 * cum[-1])]
    return np.clip(h / max(median, 1e-300), 1.0, tolerances.REFINE_MAX_STIFFNESS)


def _stretch_stiffness(uv, ref):
    """Curvature scale of ``‖J‖²/det²`` per triangle: about ``1/det²``."""
    det = _det(*_jacobian(uv, ref))
    return _clamped(1.0 / np.maximum(det, 1e-300) ** 2, ref)


def _untangle_stiffness(uv, ref, eps):
    """Curvature scale of the foldover-free energy: about ``1/χ``."""
    chi, _ = _chi(_det(*_jacobian(uv, ref)), eps)
    return _clamped(1.0 / np.maximum(chi, 1e-300), ref)


def _flip_free(uv, faces, ref):
    if ref is None:
        a, b, c = uv[faces[:, 0]], uv[faces[:, 1]], uv[faces[:, 2]]
        area = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
        return bool(np.all(area > 0))
    return _min_det(uv, ref) > tolerances.FLIP_FREE_MIN_DET


def _min_det(uv, ref):
    return float(_det(*_jacobian(uv, ref))[ref.area > 0].min())


def _untangle_locally(vertices, faces, x, ref, *, max_iter):
    """Untangle only around the inverted triangles, the rest held in place.

    Folds in a fine scan are usually local (a nostril, an eyelid); solving
    on a few rings around them costs a fraction of the whole mesh.  The
    region grows while folds remain; if they cover too much of the mesh the
    caller untangles globally.

    Returns
    -------
    x : (n, 2) float64
    rounds, iterations : int
    """
    n = len(vertices)
    det = _det(*_jacobian(x, ref))
    bad = (det <= tolerances.FLIP_FREE_MIN_DET) & (ref.area > 0)
    if bad.mean() > tolerances.LOCAL_UNTANGLE_MAX_FRACTION:
        return x, 0, 0
    adjacency = topology.vertex_adjacency(faces, n).astype(bool)
    rounds = iterations = 0
    for rings in tolerances.LOCAL_UNTANGLE_RINGS:
        region = np.zeros(n, dtype=bool)
        region[faces[bad].ravel()] = True
        for _ in range(rings):
            region |= (adjacency @ region)
        if region.mean() > 0.5:
            break
        # Faces touching the region; their outside corners are pinned.
        touching = np.any(region[faces], axis=1)
        used = np.unique(faces[touching])
        index = np.full(n, -1, dtype=np.int64)
        index[used] = np.arange(len(used))
        sub_faces = index[faces[touching]]
        pinned = ~region[used]
        sub_ref = reference_shapes(vertices[used], sub_faces)
        pre = _Preconditioner(vertices[used], sub_faces, sub_ref, pinned=pinned)
        sub_x, r, its = _untangle(x[used], sub_ref, pre, max_iter=max_iter, pinned=pinned)
        rounds += r
        iterations += its
        x = x.copy()
        x[used] = sub_x
        det = _det(*_jacobian(x, ref))
        bad = (det <= tolerances.FLIP_FREE_MIN_DET) & (ref.area > 0)
        log.debug("local untangle, %d rings, %d free vertices: %d triangles left inverted",
                  rings, int(region.sum()), int(bad.sum()))
        if not bad.any():
            break
    return x, rounds, iterations


def _untangle(x, ref, precondition, *, max_iter, progress=None, guard=None, pinned=None,
              max_rounds=tolerances.UNTANGLE_MAX_ROUNDS):
    """Garanzha's ε-continuation until every triangle is positive."""
    detmin = _min_det(x, ref)
    # With a free boundary a large ε would make collapsing the whole map
    # cheaper than keeping it (the energy of J = 0 is 2θ/ε); ε below the
    # area weight θ rules that out.
    eps = min(max(np.sqrt(1e-8 + 0.04 * detmin * detmin), 1e-3), 0.2 * tolerances.UNTANGLE_AREA_WEIGHT)
    total_its = 0
    rounds = 0
    energy_prev = untangle_energy(x, ref, eps)[0]

    def positive(z):
        return _min_det(z, ref) > tolerances.FLIP_FREE_MIN_DET

    free = None if pinned is None else (~pinned).astype(float)[:, None]
    for rounds in range(1, max_rounds + 1):
        def fun(z, eps=eps):
            energy, grad = untangle_energy(z, ref, eps)
            return energy, (grad if free is None else grad * free)

        # Untangling only has to reach a flip-free map; the stretch stage
        # does the rest, so each round stops as soon as nothing is inverted.
        # Each ε-round must converge for the ε update to make sense, so its
        # stall test is much tighter than the stretch stage's.
        def tick(it, f, rounds=rounds):
            if progress is not None and it % 10 == 0:
                progress(f"untangling folds, round {rounds}, iteration {it}")

        x, energy, its = _lbfgs(fun, x, precondition, max_iter=max_iter, done=positive,
                                tol=tolerances.UNTANGLE_WINDOW_DECREASE, guard=guard,
                                stiffness=lambda z: _untangle_stiffness(z, ref, eps), tick=tick)
        total_its += its
        detmin = _min_det(x, ref)
        log.debug("untangle round %d: eps %.3g, min det %.3g, %d iterations",
                  rounds, eps, detmin, its)
        if detmin > tolerances.FLIP_FREE_MIN_DET:
            break
        sigma = max(1.0 - energy / max(energy_prev, 1e-300), 0.1)
        chi_min = float(_chi(np.array([detmin]), eps)[0][0])
        mu = (1 - sigma) * chi_min
        eps = 2.0 * np.sqrt(mu * (mu - detmin)) if detmin < mu else 1e-10
        energy_prev = untangle_energy(x, ref, eps)[0]
    return x, rounds, total_its
