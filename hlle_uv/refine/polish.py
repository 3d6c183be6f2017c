"""The conformal polish of a nearly isometric map.

L-BFGS on the stretch energy gets within about 1e-5 of an isometry and
crawls after that; on a developable surface one sparse solve of the
least-squares conformal energy, pinned where the map is, lands on the
isometry itself (see :func:`conformal_polish`).
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp

from hlle_uv.geometry import topology
from hlle_uv.geometry.crossings import boundary_self_intersections
from hlle_uv.linalg import SymmetricFactor
from hlle_uv.refine.reference import flip_free, stretch_energy

log = logging.getLogger("hlle_uv")


def conformal_polish(x, ref, precondition, loops, energy):
    """The least-squares conformal map pinned at two far boundary vertices of ``x``.

    For a map already within ``CONFORMAL_POLISH_BELOW`` of an isometry.
    L-BFGS gets within 1e-5 of an isometry quickly but crawls after that:
    on the developable maze it leaves area errors of 1.6e-4 (and on the
    ARAP energy still 1e-5 after 100 iterations).  The
    conformal energy is quadratic, and on a developable surface its
    minimizer with two vertices held where the nearly isometric map has
    them is that isometry, exact up to the pins' rounding: one sparse
    solve.  The result is kept only if it is flip-free with lower stretch
    and no more boundary crossings, so on a surface that is not developable
    the refined map stays.

    Parameters
    ----------
    x : (n, 2) float64
        Flip-free and nearly isometric.
    ref : hlle_uv.refine.reference.Reference
    precondition : hlle_uv.refine.preconditioner.Preconditioner
        Of the same mesh: its unclamped cotangent Laplacian is the
        Dirichlet energy's.
    loops : list of (k,) int64
        Boundary loops (at least one).
    energy : float
        ``stretch_energy(x, ref)``, which the polish must beat.

    Returns
    -------
    x : (n, 2) float64
    used : bool
    """
    n = len(x)
    loop = max(loops, key=len)
    # Two boundary vertices far apart: the farthest from the first, and back.
    a = loop[int(np.argmax(np.linalg.norm(x[loop] - x[loop[0]], axis=1)))]
    b = loop[int(np.argmax(np.linalg.norm(x[loop] - x[a], axis=1)))]
    faces = ref.faces
    # Conformal energy = Dirichlet(u) + Dirichlet(v) - signed UV area; the
    # area is a sum over boundary edges, ½(u_i v_j - u_j v_i) per edge i -> j.
    lap = precondition.exact_laplacian()
    edges = topology.boundary_edges(faces)
    area = sp.coo_matrix((np.full(len(edges), 0.5), (edges[:, 0], edges[:, 1])), shape=(n, n))
    coupling = (area - area.T).tocsr()
    # ½ Dirichlet = ½ uᵀLu + ½ vᵀLv and area = uᵀCv with C antisymmetric,
    # so the energy is ½ [u; v]ᵀ [L, -C; -Cᵀ, L] [u; v], and -Cᵀ = C.
    system = sp.bmat([[lap, -coupling], [coupling, lap]], format="csr")
    fixed = np.array([a, b, a + n, b + n])
    free = np.ones(2 * n, dtype=bool)
    free[fixed] = False
    values = np.concatenate([x[:, 0], x[:, 1]])
    rhs = -(system[free][:, fixed] @ values[fixed])
    try:
        solver = SymmetricFactor(sp.triu(system[free][:, free]).tocsc())
        values[free] = solver.solve(rhs)
    except ValueError:
        return x, False
    y = values.reshape(2, n).T
    polished, _ = stretch_energy(y, ref)
    ok = (np.isfinite(polished) and polished < energy and flip_free(y, faces, ref)
          and boundary_self_intersections(y, loops) <= boundary_self_intersections(x, loops))
    log.debug("conformal polish: stretch_l2 %.10f -> %.10f, %s", np.sqrt(energy),
              np.sqrt(polished), "kept" if ok else "not kept")
    return (y, True) if ok else (x, False)
