"""Bijective free-boundary refinement: projected Newton inside a scaffold.

A map that starts injective (Tutte's embedding, or any flip-free map
without boundary crossings) stays injective through every iterate:

- the **scaffold** (Jiang, Schaefer and Panozzo 2017, "Simplicial complex
  augmentation framework for bijective maps") triangulates the free space
  around the map: each hole, and the ring between the outer boundary loop
  and a square around the map.  Mesh and scaffold together tile the square,
  so keeping *every* triangle of both positively oriented keeps the mesh's
  boundary from running into itself: no crossing guard has to veto steps,
  and a boundary that closes in on another is pushed back by the scaffold's
  energy instead of stopping the solver.  The scaffold is rebuilt from the
  current map at every iteration (a constrained Delaunay triangulation,
  ``shapely``/GEOS), with each triangle's current shape as its rest shape;
- the mesh's energy is the scale-free L2 stretch of Sander et al. (2001),
  in the form ``(1/σ1² + 1/σ2²)/2 + σ1σ2`` per triangle (weighted by 3D
  area), whose minimum over the map's scale is twice the map's
  ``stretch_l2``; the scaffold's is the symmetric Dirichlet energy, with a
  weight that follows the mesh's energy (1% of it);
- each step solves the projected Newton system (per-triangle Hessians
  made positive semi-definite through their analytic eigensystem, see
  :func:`hlle_uv._native.kernels.newton_terms`) of mesh and scaffold by a
  sparse Cholesky factorization (:mod:`hlle_uv.refine.newton`): the mesh's
  block pattern is analysed once per descent and merged with each new
  scaffold's, so only a rebuilt scaffold costs a symbolic analysis;
- the first iterations minimize the symmetric Dirichlet energy against
  progressive targets (Liu et al. 2018), each triangle's moved from its
  current shape toward its 3D one only as far as keeps the step well
  conditioned, so a start as distorted as Tutte's map of a thin part
  costs tens of iterations, not a collapse of the step length;
- the line search starts below the largest step at which any mesh or
  scaffold triangle would degenerate, then backtracks (Armijo); a whole
  step that lowered the energy is extended while that lowers it further.

Iterations are bounded by the caller's budget (a multiple of the vertex
count, :mod:`hlle_uv.tolerances`) and stop early once the stretch no
longer drops by a meaningful fraction.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from hlle_uv import _native as native
from hlle_uv._native import kernels
from hlle_uv.errors import SolverError
from hlle_uv.geometry.crossings import boundary_self_intersections
from hlle_uv.hlle import normalize
from hlle_uv.refine.newton import NewtonSystem
from hlle_uv.refine.reference import determinants
from hlle_uv.refine.tutte import outer_loop

log = logging.getLogger("hlle_uv")

#: Scaffold energy weight, as a fraction of the mesh's current energy.
SCAFFOLD_WEIGHT = 1e-2
#: Half side of the scaffold's square, in units of the map's half extent.
BOX_MARGIN = 1.6
#: Stop when the stretch energy drops by less than this fraction of itself
#: within ``WINDOW`` iterations, all of them whole (or longer) Newton steps.
WINDOW = 5
WINDOW_DECREASE = 1e-3
#: The first step tried, as a fraction of the largest flip-free step.
STEP_FRACTION = 0.8
ARMIJO = 1e-4
#: Iterations a scaffold is kept (unless it limits a step first).
REBUILD_EVERY = 8


@dataclass
class BijectiveReport:
    """What :func:`refine_bijective` did.

    Attributes
    ----------
    iterations : int
    stretch_l2 : float
        Of the returned map.
    scaffold_rebuilds_failed : int
        Iterations that kept the previous scaffold because a new one did
        not triangulate the free space exactly.
    seconds : float
    """

    iterations: int
    stretch_l2: float
    scaffold_rebuilds_failed: int
    seconds: float
    factorizations: int = 0


@dataclass(frozen=True)
class _Scaffold:
    """Triangles of the free space: indices into ``[map vertices, box corners]``."""

    faces: np.ndarray          # (k, 3) int64, positively oriented
    box: np.ndarray            # (4, 2) float64


def build_scaffold(uv, loops, outer):
    """Triangulate the free space of an injective map ``uv``.

    The outer loop is a hole in a square ``BOX_MARGIN`` times the map's
    half extent; each inner loop's polygon is triangulated on its own.
    Only the loops' vertices and the square's corners are used, so the
    triangulation is exact: it is returned only when it has the count of
    triangles a polygon with those holes must have and every triangle has
    positive area; otherwise ``None``.

    Parameters
    ----------
    uv : (n, 2) float64
    loops : list of (k,) int64
    outer : int
        Index in ``loops`` of the outer loop.

    Returns
    -------
    _Scaffold or None
    """
    import shapely
    from shapely.geometry import MultiPolygon, Polygon

    n = len(uv)
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    centre, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) * BOX_MARGIN
    box = centre + half * np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    inner = [lp for k, lp in enumerate(loops) if k != outer]
    polygons = [Polygon(box, holes=[uv[loops[outer]]])] + [Polygon(uv[lp]) for lp in inner]
    try:
        triangles = shapely.constrained_delaunay_triangles(MultiPolygon(polygons))
    except Exception:  # noqa: BLE001  (GEOS refuses a polygon it finds invalid)
        return None
    corners = shapely.get_coordinates(triangles).reshape(-1, 4, 2)[:, :3]
    expected = len(loops[outer]) + 4 + sum(len(lp) - 2 for lp in inner)
    if len(corners) != expected:
        return None
    ids = np.concatenate([np.concatenate(loops), n + np.arange(4)])
    points = np.vstack([uv[np.concatenate(loops)], box])
    # GEOS returns the input's coordinates exactly: match them back to
    # vertices through a sort of the (x, y) pairs.
    keys = np.ascontiguousarray(points).view(np.complex128).ravel()
    order = np.argsort(keys)
    sorted_keys = keys[order]
    wanted = np.ascontiguousarray(corners.reshape(-1, 2)).view(np.complex128).ravel()
    at = np.searchsorted(sorted_keys, wanted)
    at = np.minimum(at, len(sorted_keys) - 1)
    if not np.array_equal(sorted_keys[at], wanted):
        return None
    faces = ids[order[at]].reshape(-1, 3)
    full = np.vstack([uv, box])
    area = normalize.signed_areas(full, faces)
    faces[area < 0] = faces[area < 0][:, [0, 2, 1]]
    if not np.all(np.abs(area) > 0):
        return None
    return _Scaffold(faces=faces, box=box)


def _rest_frames(points, faces):
    """``E⁻¹`` (4, k) of each triangle's own current shape, and its area."""
    a, b, c = points[faces[:, 0]], points[faces[:, 1]], points[faces[:, 2]]
    e1, e2 = b - a, c - a
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    inverse = np.stack([e2[:, 1] / det, -e2[:, 0] / det, -e1[:, 1] / det, e1[:, 0] / det])
    return np.ascontiguousarray(inverse), 0.5 * det


def _mesh_energy(uv, ref):
    q, s = kernels.stretch_sums(uv, ref.corners, ref.inverse_edges, ref.weights, True)
    return q + s, q * s


def _sd_energy(points, faces, inverse, weights):
    gradient = np.empty_like(points)
    return kernels.symmetric_dirichlet_energy(points, faces, inverse, weights, gradient)


def _area_matched(x, ref):
    """``x`` scaled so that its area equals the surface's (the weights sum to 1)."""
    area = float(np.dot(ref.weights, determinants(native.reals(x), ref)))
    return x * (1.0 / np.sqrt(area))


#: Largest |log σ| of the map against any triangle's progressive target.
#: Each triangle's target moves from its current shape toward its 3D one
#: only this far, so every Newton step of the progressive phase models an
#: energy whose triangles are all within a factor e² of their targets.
PROGRESSIVE_BOUND = 2.0
#: The progressive phase ends, before every target is the 3D triangle,
#: once the area-weighted mean reach has not risen by this much within
#: ``WINDOW`` iterations: the rest is intrinsic distortion (a sliver, a
#: strongly curved patch) that only the stretch energy itself can trade.
PROGRESSIVE_STALL = 1e-2


#: Reference triangles thinner than this (smallest over largest singular
#: value of the edge matrix, about the height over the longest edge) are
#: thickened to it for the energy: a CAD sliver's exact shape would make
#: its map ill conditioned, let it flip under the smallest step, and leave
#: it too thin for the float32 numbers of a GLB; its area weight makes it
#: count for next to nothing in the metric either way.
SLIVER_RATIO = 0.05


def _regularized(ref):
    """``ref`` with every sliver's frame thickened to ``SLIVER_RATIO``, areas kept.

    In closed form on ``B = E⁻¹`` (the inverse edge matrix), split into its
    similarity part ``C`` and reflection part ``A``: ``|C| ± |A|`` are its
    singular values, and scaling the two parts apart changes them while
    keeping the singular vectors.  A sliver's edge matrix ``E`` has a small
    σ2 against σ1, so ``B`` a large β1 = 1/σ2 against β2 = 1/σ1; β1 is
    lowered to β2 / ``SLIVER_RATIO``.
    """
    b0, b1, b2, b3 = ref.inverse_edges
    e, f = 0.5 * (b0 + b3), 0.5 * (b0 - b3)
    g, h = 0.5 * (b2 + b1), 0.5 * (b2 - b1)
    q, r = np.hypot(e, h), np.hypot(f, g)
    with np.errstate(invalid="ignore"):
        # det B = q² - r² > 0 for every triangle with an area.
        thin = (ref.weights > 0) & np.isfinite(q) & (q > r) & (q - r < SLIVER_RATIO * (q + r))
    if not np.any(thin):
        return ref
    small = q[thin] - r[thin]                     # β2, kept
    large = small / SLIVER_RATIO                  # the new β1
    c_scale = 0.5 * (large + small) / q[thin]
    a_scale = 0.5 * (large - small) / r[thin]
    ct, at = (e[thin] * c_scale, h[thin] * c_scale), (f[thin] * a_scale, g[thin] * a_scale)
    frames = ref.inverse_edges.copy()
    frames[0, thin], frames[3, thin] = ct[0] + at[0], ct[0] - at[0]
    frames[1, thin], frames[2, thin] = at[1] - ct[1], at[1] + ct[1]
    return type(ref)(faces=ref.faces, inverse_edges=np.ascontiguousarray(frames),
                     area=ref.area)


#: Triangle weights of the progressive phase are at least this multiple
#: of the mean weight.
PROGRESSIVE_WEIGHT_FLOOR = 1.0


def _progressive_weights(weights):
    """The progressive phase's triangle weights: 3D area, floored at the mean.

    Weighted by 3D area alone, a triangle a thousand times smaller than
    its neighbours (CAD meshes span nine orders of magnitude) is nearly
    free in the model each Newton step minimizes, so steps driven by the
    large triangles crush it, and the flip barrier then cuts every step
    short, for every vertex.  The intermediate targets only need every
    triangle to move toward its shape; a floor gives each a say, and the
    final phase minimizes the area-weighted energy itself.
    """
    floored = np.maximum(weights, PROGRESSIVE_WEIGHT_FLOOR * float(weights.mean()))
    floored[weights <= 0] = 0.0
    return np.ascontiguousarray(floored / floored.sum())


def _rotations(j00, j01, j10, j11):
    """Singular values ``σ1 ≥ σ2 > 0`` and the angle's ``(cos θ, sin θ)`` of
    ``Vᵀ = R(θ)``, with ``J = U Σ Vᵀ``, of positive-determinant 2x2 matrices
    given by their entries (k,), in closed form: ``J = R(φ) Σ R(θ)``."""
    e, f = 0.5 * (j00 + j11), 0.5 * (j00 - j11)
    g, h = 0.5 * (j10 + j01), 0.5 * (j10 - j01)
    q, r = np.hypot(e, h), np.hypot(f, g)
    s1 = q + r
    s2 = np.where(q - r > 0, q - r, (j00 * j11 - j01 * j10) / s1)
    theta = 0.5 * (np.arctan2(h, e) - np.arctan2(g, f))
    return s1, s2, np.cos(theta), np.sin(theta)


def _singular(jac):
    """Singular values (k, 2), σ1 ≥ σ2 > 0, and rotations ``Vᵀ`` (k, 2, 2)
    with ``J = U Σ Vᵀ`` of positive-determinant 2x2 matrices (k, 2, 2)."""
    s1, s2, c, s = _rotations(jac[:, 0, 0], jac[:, 0, 1], jac[:, 1, 0], jac[:, 1, 1])
    vt = np.empty_like(jac)
    vt[:, 0, 0], vt[:, 0, 1], vt[:, 1, 0], vt[:, 1, 1] = c, -s, s, c
    return np.column_stack([s1, s2]), vt


def _progressive_frames(x, ref):
    """Each triangle's target ``B V Σ^-γ``, with the smallest ``γ`` (its own)
    that keeps the map's |log σ| against it within ``PROGRESSIVE_BOUND``.

    Per triangle, not one ``γ`` for all: a few slivers or intrinsically
    distorted triangles then hold back only their own targets, and every
    other triangle is pulled toward its 3D shape as soon as the map is
    within the bound of it.

    Returns
    -------
    frames : (4, m) float64
        ``ref.inverse_edges`` itself once every target is the 3D triangle.
    reach : float
        Area-weighted mean of ``1 - γ`` (1: the 3D triangles themselves).
    """
    b0, b1, b2, b3 = ref.inverse_edges
    a = x[ref.corners[:, 0]]
    p1, p2 = x[ref.corners[:, 1]] - a, x[ref.corners[:, 2]] - a
    s1, s2, c, s = _rotations(p1[:, 0] * b0 + p2[:, 0] * b2, p1[:, 0] * b1 + p2[:, 0] * b3,
                              p1[:, 1] * b0 + p2[:, 1] * b2, p1[:, 1] * b1 + p2[:, 1] * b3)
    log1, log2 = np.log(s1), np.log(s2)
    worst = np.maximum(np.abs(log1), np.abs(log2))
    reach = np.minimum(1.0, PROGRESSIVE_BOUND / np.maximum(worst, 1e-300))
    reach[ref.weights <= 0] = 1.0
    if np.all(reach >= 1.0):
        return ref.inverse_edges, 1.0
    # V Σ^-γ with V = R(θ)ᵀ, then B times it.
    k1, k2 = np.exp(-(1.0 - reach) * log1), np.exp(-(1.0 - reach) * log2)
    m00, m01, m10, m11 = c * k1, s * k2, -s * k1, c * k2
    frames = np.stack([b0 * m00 + b1 * m10, b0 * m01 + b1 * m11,
                       b2 * m00 + b3 * m10, b2 * m01 + b3 * m11])
    return frames, float(np.dot(ref.weights, reach))


def refine_bijective(vertices, faces, uv, loops, ref, *, max_iterations, progress=None,
                     budget=None):
    """Lower the stretch of an injective map, keeping it injective.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    uv : (n, 2) float
        Flip-free (every triangle positively oriented) and without boundary
        crossings: Tutte's embedding, for example.
    loops : list of (k,) int64
        Boundary loops.
    ref : hlle_uv.refine.reference.Reference
        The 3D triangles' frames and area weights.
    max_iterations : int
    progress : callable, optional
        ``progress(text)`` every few iterations.
    budget : hlle_uv.refine.budget.WorkBudget, optional
        Each iteration spends ``n`` vertex updates; the loop ends when it
        is exhausted.

    Returns
    -------
    uv : (n, 2) float64
        Injective: every triangle positive, no boundary crossings.
    report : BijectiveReport
    """
    start = time.perf_counter()
    descent = _Descent(vertices, faces, uv, loops, ref)
    x, iterations = descent.run(max_iterations, progress, budget)
    squared = _mesh_energy(x, ref)[1]
    return x, BijectiveReport(iterations=iterations, stretch_l2=float(np.sqrt(squared)),
                              scaffold_rebuilds_failed=descent.failed,
                              factorizations=descent.system.factorizations,
                              seconds=time.perf_counter() - start)


@dataclass
class _Terms:
    """What one iteration's line search needs of its Newton system."""

    points: np.ndarray  # (n + 4, 2): the map and the scaffold's box
    s_inverse: np.ndarray  # scaffold rest frames
    s_weights: np.ndarray  # scaffold triangle weights
    total: float  # mesh plus scaffold energy at the iterate
    measure: object  # the mesh energy the step must lower, of (n, 2)


class _Descent:
    """The state of one :func:`refine_bijective`: the iterate, its scaffold and targets."""

    def __init__(self, vertices, faces, uv, loops, ref):
        self.ref = ref = _regularized(ref)
        self.progressive_weights = _progressive_weights(ref.weights)
        self.n = n = len(uv)
        x = np.array(uv, dtype=np.float64)
        # The energy's minimum over scale sits where mean det = stretch: start
        # at the 3D area so the first steps shape the map instead of sizing it.
        area = float(np.dot(ref.weights, np.abs(determinants(native.reals(x), ref))))
        x = (x - x.mean(axis=0)) * np.sqrt(1.0 / max(area, 1e-300))
        energy, _ = _mesh_energy(x, ref)
        if not np.isfinite(energy):
            raise SolverError("the bijective refinement needs a flip-free start")
        if boundary_self_intersections(x, loops):
            raise SolverError("the bijective refinement needs a start without boundary crossings")
        self.x, self.loops = x, loops
        self.outer = outer_loop(np.asarray(vertices, dtype=np.float64), loops)
        self.system = NewtonSystem(np.asarray(faces, dtype=np.int64), n)
        self.corners = ref.corners
        self.mesh_blocks = np.empty((len(self.corners), 36))
        self.protect = np.ones(len(self.corners))
        self.scaffold = None
        self.failed = 0
        self.history = [energy]
        self.progressive = True
        self.inverse = self.reach = None
        self.reaches = []
        self.scaffold_limited = False
        self.built_at = 0
        self.full_steps = 0

    def run(self, max_iterations, progress, budget):
        """Iterate until converged, stuck or out of budget: ``(x, iterations)``."""
        iterations = 0
        for iterations in range(1, max_iterations + 1):
            if budget is not None:
                if budget.exhausted:
                    break
                budget.spend(self.n)
            if self._iterate(iterations, progress):
                break
        return self.x, iterations

    def _iterate(self, iterations, progress):
        """One Newton step and its line search; True when the descent stops."""
        if self.progressive:
            self._move_targets()
        rebuild = self._rebuild_scaffold(iterations)
        step, slope, terms = self._newton_step(rebuild)
        if not slope < 0:
            return self._leave_progressive()
        found = self._line_search(step, slope, terms)
        if found is None:
            return self._leave_progressive()
        t, self.x, limit = found
        energy, squared = _mesh_energy(self.x, self.ref)
        if progress is not None and iterations % 5 == 0:
            progress(f"bijective refinement, iteration {iterations}, "
                     f"stretch_l2 {np.sqrt(squared):.4f}")
        log.debug("bijective %d: %s t %.3g, limit %.3g, stretch_l2 %.5g", iterations,
                  f"progressive, reach {self.reach:.3g}," if self.progressive else "stretch,", t,
                  limit, np.sqrt(squared))
        if self.progressive:
            self._end_stalled_progression()
            return False
        self.history.append(energy)
        self.full_steps = self.full_steps + 1 if t >= 1.0 else 0
        # Converged only when the last steps were whole (or longer) steps: steps
        # cut short by the flip barrier (slivers) also drop the energy
        # little, while the descent still has far to go.
        return (len(self.history) > WINDOW and self.full_steps >= WINDOW
                and self.history[-1 - WINDOW] - energy <= WINDOW_DECREASE * energy)

    def _leave_progressive(self):
        """After a failed step: the progressive targets end, or (without them) the descent."""
        if self.progressive:
            self.progressive = False
            return False
        return True

    def _end_stalled_progression(self):
        """Leave the progressive phase once its targets stopped moving toward the 3D shapes."""
        self.reaches.append(self.reach)
        if (len(self.reaches) > WINDOW and max(self.reaches[-WINDOW:])
                <= max(self.reaches[:-WINDOW]) + PROGRESSIVE_STALL):
            self._start_stretch_phase()

    def _start_stretch_phase(self):
        """The targets end and the stretch energy takes over, its convergence window from here."""
        self.progressive = False
        self.history = [_mesh_energy(self.x, self.ref)[0]]

    def _move_targets(self):
        # Progressive references (Liu et al. 2018): each triangle's target
        # is moved from the current shape toward its 3D one only as far as
        # keeps the current map's distortion against it bounded, so every
        # Newton step is well conditioned however distorted the start; the
        # targets reach the 3D triangles once the map is within the bound.
        self.x = _area_matched(self.x, self.ref)
        self.inverse, self.reach = _progressive_frames(self.x, self.ref)
        if self.reach >= 1.0:
            self._start_stretch_phase()

    def _rebuild_scaffold(self, iterations):
        """A fresh scaffold when due (or the last one limited a step); True if rebuilt."""
        rebuild = (self.scaffold is None or self.scaffold_limited
                   or iterations - self.built_at >= REBUILD_EVERY)
        if rebuild:
            rebuilt = build_scaffold(self.x, self.loops, self.outer)
            if rebuilt is None:
                self.failed += 1
                if self.scaffold is None:
                    raise SolverError("the free space around the start could not be "
                                      "triangulated")
                rebuild = False
            else:
                self.scaffold, self.built_at = rebuilt, iterations
        return rebuild

    def _newton_step(self, rebuilt):
        """The projected Newton step of mesh and scaffold: ``(step (n, 2), slope, _Terms)``."""
        x, ref, n, corners, scaffold = self.x, self.ref, self.n, self.corners, self.scaffold
        mesh_blocks = self.mesh_blocks
        points = np.vstack([x, scaffold.box])
        # Each scaffold triangle's rest shape is its current one, so the
        # scaffold resists only this iteration's squeezing, not what
        # earlier steps did (a fresh triangulation is needed only when a
        # step is limited by it).
        s_inverse, _ = _rest_frames(points, scaffold.faces)
        gradient = np.zeros((n + 4, 2))
        if self.progressive:
            inverse, weights = self.inverse, self.progressive_weights
            energy = kernels.newton_terms(x, corners, inverse, weights, 1, 0.0,
                                          gradient[:n], mesh_blocks)
            measure = lambda z: _sd_energy(z, corners, inverse, weights)
        else:
            energy = kernels.newton_terms(x, corners, ref.inverse_edges, ref.weights, 0, 1.0,
                                          gradient[:n], mesh_blocks)
            measure = lambda z: _mesh_energy(z, ref)[0]
        s_weights = np.full(len(scaffold.faces), SCAFFOLD_WEIGHT * energy / len(scaffold.faces))
        s_blocks = np.empty((len(scaffold.faces), 36))
        s_energy = kernels.newton_terms(points, scaffold.faces, s_inverse, s_weights, 1, 0.0,
                                        gradient, s_blocks)
        g = gradient[:n].ravel()
        shift = 1e-10 * float(np.mean(mesh_blocks[:, 0] + mesh_blocks[:, 7])) + 1e-300
        step = -self.system.step(mesh_blocks, s_blocks, scaffold.faces, g, shift,
                                 rebuilt=rebuilt).reshape(n, 2)
        slope = float(g @ step.ravel())
        return step, slope, _Terms(points, s_inverse, s_weights, energy + s_energy, measure)

    def _line_search(self, step, slope, terms):
        """Armijo backtracking below the flip-free bound: ``(t, x_new, limit)`` or None."""
        x, scaffold = self.x, self.scaffold
        full_step = np.vstack([step, np.zeros((4, 2))])
        mesh_limit = kernels.safe_step(x, step, self.corners, self.protect)
        scaffold_limit = kernels.safe_step(terms.points, full_step, scaffold.faces,
                                           terms.s_weights)
        limit = min(mesh_limit, scaffold_limit)
        self.scaffold_limited = scaffold_limit < min(mesh_limit, 1.0 / STEP_FRACTION)
        t = min(1.0, STEP_FRACTION * limit)
        while t > 1e-16:
            trial = x + t * step
            value = self._total(trial, terms)
            if value <= terms.total + ARMIJO * t * slope:
                return self._extrapolated(t, trial, value, step, terms, limit)
            t *= 0.5
        return None

    def _total(self, trial, terms):
        """Mesh plus scaffold energy at ``trial`` (inf where a mesh triangle flips)."""
        trial_energy = terms.measure(trial)
        if not np.isfinite(trial_energy):
            return np.inf
        return trial_energy + _sd_energy(np.vstack([trial, self.scaffold.box]),
                                         self.scaffold.faces, terms.s_inverse, terms.s_weights)

    def _extrapolated(self, t, trial, value, step, terms, limit):
        """A whole step that lowered the energy, doubled while it lowers it further.

        Where the map is far from its targets, the energy is dominated by
        terms like 1/σ², on which a Newton step only grows σ by a third: the
        minimum along the step lies several steps out.  Doubling (the last time
        to the flip-free bound) finds it with a few cheap energy evaluations instead
        of as many Newton iterations.
        """
        if t < 1.0:
            return t, trial, limit
        while (longer := min(2.0 * t, STEP_FRACTION * limit)) > t:
            further = self.x + longer * step
            further_value = self._total(further, terms)
            if not further_value < value:
                break
            t, trial, value = longer, further, further_value
        return t, trial, limit
