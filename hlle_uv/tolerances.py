"""Every numerical tolerance of hlle-uv, in one place.

The mesh sizes from which work goes to a second thread decide speed, not
numbers: they are in hlle_uv.execution.
"""

# Read here by hlle_uv.refine until its split takes them from hlle_uv.execution.
from hlle_uv.execution import PARALLEL_SOLVE_MIN, SPECULATIVE_TRIAL_MIN_VERTICES  # noqa: F401

#: Triangles whose 3D area is below this fraction of the mean area are
#: treated as zero-area by the metrics and the UV plot.
ZERO_AREA_RELATIVE = 1e-14

#: The check removes a triangle as degenerate when its area is at most this
#: fraction of its longest edge squared (an equilateral one has 0.43): a
#: test of the triangle's own shape, so no other vertex, however far away,
#: changes which triangles are removed.  Rounding leaves a collinear
#: triangle some 1e-16 of it.
DEGENERATE_FACE_RELATIVE = 1e-14

#: A vertex whose distance from the median of the mesh's vertices exceeds
#: this many times the distance of every nearer vertex (among the farther
#: half) is an outlier, reported by the check with its distance in units of
#: the extent of the rest.
OUTLIER_GAP = 100.0
#: An outlier farther than this many extents of the rest is refused: the
#: rest would cover less than one texel of a 16,384-pixel texture, and the
#: float32 UVs of the output could not resolve it anyway.
OUTLIER_MAX_RATIO = 1e4
#: Meshes with fewer vertices have no "rest" to measure an outlier against.
OUTLIER_MIN_VERTICES = 8

#: A UV triangle whose signed area is within this fraction of the mean UV
#: area of zero counts as degenerate in the metrics.
DEGENERATE_UV_RELATIVE = 1e-12

#: Minimum number of points in a Hessian neighbourhood.  The quadratic fit
#: has 6 monomials; one more point makes it over-determined.
MIN_NEIGHBOURHOOD = 7

#: Meshes with fewer interior vertices are laid flat face by face instead
#: of by HLLE (see hlle_uv.hlle.flatten.unfolds).  HLLE's Hessian estimates
#: hold at interior vertices, whose neighbourhoods surround them; a
#: boundary vertex's is one-sided and, where the boundary is a conic (the
#: two rows of a strip, the arc of a fan), cannot tell flat from curved.
#: With one interior vertex the null space is wrong however many
#: boundary vertices surround it (a cone of 45 triangles: stretch_l2
#: 3.1 from HLLE, 1.001 unfolded); 12 is a cubic neighbourhood's size
#: (MIN_CUBIC_NEIGHBOURHOOD).
HLLE_MIN_INTERIOR_VERTICES = 12

#: A low-valence interior vertex of the full-resolution extension grows its
#: 1-ring by the nearest points of its 2-ring up to this many points (a
#: whole 2-ring is about 20; see hlle_uv.hlle.neighbourhoods.ring_neighbourhoods).
LOW_VALENCE_FILL = 9

#: The Hessian extension to the full mesh factorizes its system up to this
#: many free vertices and solves it by Jacobi-preconditioned conjugate
#: gradients above (see hlle_uv.hlle.extension.hessian_extender), to this
#: relative residual, in at most this many iterations.
DIRECT_EXTENSION_LIMIT = 50_000
#: The solve starts from hlle_uv.hlle.extension.affine_guess, already within
#: 2e-4 of the minimizer (of the extent) on a million-vertex sheet; 1e-6
#: brings that to 2e-5 (a fiftieth of an edge there) in 80 iterations per
#: coordinate, 1e-7 to 1e-5 in 170.  The refinement that follows moves
#: every vertex far more than that.
EXTENSION_CG_TOL = 1e-6
EXTENSION_CG_MAX_ITER = 20_000
#: When refinement follows, the extension is only its start, and is solved
#: to this residual: at 100k and 300k vertices the refined maps end as
#: good (stretch_l2 the same to 3e-7) in the same number of iterations as
#: from EXTENSION_CG_TOL, which needs twice the conjugate gradient
#: iterations.
EXTENSION_START_CG_TOL = 1e-4

#: Relative shift used for the shift-invert eigensolve of H (H is PSD and
#: singular, so the shift sits just below zero).
EIGEN_SHIFT_RELATIVE = 1e-9

#: Convergence tolerance handed to the sparse eigensolver.
EIGEN_TOL = 1e-10

#: Default margin (fraction of the unit square) left around the layout.
DEFAULT_MARGIN = 0.02

#: Neighbourhoods whose quadratic design matrix has a singular-value ratio
#: below this are grown by a ring: nearly collinear point sets (boundary
#: slivers) would otherwise amplify noise into the Hessian estimate.
MIN_FIT_CONDITIONING = 0.003

#: Minimum neighbourhood of the coarse (sampled) level, fitted with cubic
#: terms: 10 monomials, so two rings (about 19 points) in practice.
MIN_CUBIC_NEIGHBOURHOOD = 12

#: Weight of the area term in the foldover-free (untangling) energy.
UNTANGLE_AREA_WEIGHT = 0.5

#: Most ε-rounds of untangling.
UNTANGLE_MAX_ROUNDS = 30

#: L-BFGS iteration cap of each refinement stage.
REFINE_MAX_ITER = 1000

#: A refined triangle counts as positively oriented when the determinant of
#: its (area-normalized) Jacobian exceeds this.
FLIP_FREE_MIN_DET = 1e-8

#: Refinement stops when its energy fell by less than this fraction over
#: the last REFINE_WINDOW iterations.
REFINE_WINDOW = 20
REFINE_WINDOW_DECREASE = 3e-3
UNTANGLE_WINDOW_DECREASE = 1e-5
#: The stretch stage measures its progress against what is left above its
#: lower bound: it stops when its last STRETCH_WINDOW iterations removed
#: less than STRETCH_WINDOW_DECREASE of ``stretch_l2² - 1`` (0.5% per
#: iteration).  On the scans, a lower rate (0.05 over 20 iterations) runs
#: camelhead's stage 86 iterations to stretch_l2 1.250, against about 45
#: to 1.27-1.32 at this rate over 20 (SLIM: 1.398).  A window of 12 rather
#: than 20 at this rate stops the scans' stages 1-9 iterations sooner,
#: 15-36% of the stage's time, at a stretch_l2 at most 0.8% higher, still
#: below SLIM's on every scan.
STRETCH_WINDOW = 12
STRETCH_WINDOW_DECREASE = 0.06
#: The local stretch relaxation's stall test: this fraction of the excess
#: over REFINE_WINDOW iterations.
LOCAL_RELAX_WINDOW_DECREASE = 0.1

#: Within this of its bound (stretch_l2² - 1, stretch_l2 below about 1.005)
#: the stretch stage also applies its stall test, at the same rate per
#: iteration, to the last NEAR_ISOMETRY_WINDOW iterations.
NEAR_ISOMETRY_EXCESS = 0.01
NEAR_ISOMETRY_WINDOW = 4
#: What those NEAR_ISOMETRY_WINDOW iterations must remove of the excess
#: for the stretch stage to go on, more than STRETCH_WINDOW_DECREASE's
#: rate per iteration (0.02 over four): the wave sheets of 10k, 100k and
#: 300k vertices remove 44% of their excess in their first four
#: iterations and only 1-2% in the last four that 0.02 would allow, so
#: 0.06 stops the 100k and 300k ones 2 iterations sooner, at a stretch_l2
#: higher by under 1e-6.  The maze scaled by 1e3 and by 0.01 crawls
#: towards its isometry (112 and 81 iterations at 0.02, 54 and 41 at 0.06)
#: and must still end within CONFORMAL_POLISH_BELOW for the polish: its
#: plateau at 1.06e-4 loses 9.4% over four iterations, so 0.1 would stop
#: it there.
NEAR_ISOMETRY_WINDOW_DECREASE = 0.06

#: The stretch stage also stops once stretch_l2² is within this fraction of
#: its lower bound 1 (an isometry): an exact flattening has nothing left to
#: gain (stretch_l2 within 5e-6 of 1).  1e-3 would be too loose: it leaves
#: the flat maze's raw area distortion at 0.006, where LSCM reaches 0.000.
STRETCH_ISOMETRY_GAP = 1e-5

#: Refinement refactorizes its preconditioner with current per-triangle
#: stiffness every REFINE_REFRESH iterations, clamped to this ratio.
REFINE_REFRESH = 10
REFINE_MAX_STIFFNESS = 1e4
#: From this many vertices the refinement's preconditioner is a multigrid
#: cycle, not a factorization (see hlle_uv.refine.preconditioner.Preconditioner), whose
#: coarsest level has at most this many unknowns, of at most
#: MULTIGRID_MAX_LEVELS levels (pyamg's default).
MULTIGRID_MIN_VERTICES = 100_000
MULTIGRID_MAX_COARSE = 500
MULTIGRID_MAX_LEVELS = 10
#: Times per step the crossing guard may hold the vertices of offending
#: boundary edges still before the step is shortened instead.
GUARD_HOLDS = 5

#: Untangling first works on a few rings around the inverted triangles
#: (these ring counts, in turn) when they are at most this fraction of all.
LOCAL_UNTANGLE_MAX_FRACTION = 0.2
LOCAL_UNTANGLE_RINGS = (2, 4, 8)
#: Iterations per ε-round and rounds of one local attempt.
LOCAL_UNTANGLE_MAX_ITER = 300
LOCAL_UNTANGLE_MAX_ROUNDS = 3
#: After a local untangle, stretch is first reduced on the vertices it
#: moved plus this many rings (see hlle_uv.refine.untangle._relax_locally).
LOCAL_RELAX_RINGS = 2

#: A boundary detour that crosses its own loop is straightened when it is
#: at most this fraction of the loop (longer ones are not kinks); at most
#: KINK_ROUNDS rounds of straightening per refinement.
KINK_MAX_FRACTION = 0.5
KINK_ROUNDS = 3

#: A stretch stage that ends with stretch_l2² within this of 1 (a nearly
#: developable surface) is polished by one conformal solve, see
#: hlle_uv.refine.polish.conformal_polish.
CONFORMAL_POLISH_BELOW = 1e-4
#: ... and has at most this many vertices.  The polish is one sparse LDLᵀ
#: of the 2n x 2n conformal system, whose fill, time and memory grow
#: faster than the mesh (docs/benchmarks.md has the figures), and its
#: result is kept only when it lowers the stretch: above this size it
#: would cost more than the rest of the run for a map that is already
#: within 1e-4 of an isometry.
CONFORMAL_POLISH_MAX_VERTICES = 30_000

#: The best box's convex hull counts a turn as one when its sine exceeds
#: this: points within rounding of a straight side are not corners.
HULL_TURN_TOL = 1e-12

#: The refinement of HLLE's map (untangling, kink removal, stretch, on
#: every level) may spend this many L-BFGS vertex updates (one iteration
#: over k vertices is k) per mesh vertex, a count rather than a clock so
#: results stay deterministic.  When that is not enough, its map goes on
#: to the Tutte path (hlle_uv.pipeline._guaranteed), which is injective
#: whatever this budget, so the budget only decides how much a map that
#: will not come out valid may cost before that path starts.  The open
#: meshes spend at most 112 per vertex (spothead; camelhead 79, igea 17);
#: a map that stays folded or crossing spends all of it (300 would be a
#: fifth of the dragon range scan's run).
HLLE_REFINE_UPDATES_PER_VERTEX = 150

#: The bijective refinement from Tutte's embedding (hlle_uv.refine.bijective):
#: at most this many projected Newton iterations, each one pass over the
#: mesh plus one sparse factorization, so its cost is bounded by a known
#: multiple of the mesh's.  A chart cut open along a room scan's 27
#: handles needs 187 of them to come within 7% of an isometry.
BIJECTIVE_MAX_ITERATIONS = 200

#: Above this many vertices the Tutte path refines by the stretch stage's
#: L-BFGS (multigrid preconditioner, crossing guard) instead of the
#: bijective Newton refinement, whose sparse factorization of the 2n x 2n
#: system grows faster than the mesh (each iteration's factorization
#: costs about ten times more per ten times the vertices).  Both keep
#: every iterate injective; the Newton refinement reaches lower stretch.
BIJECTIVE_MAX_VERTICES = 150_000
