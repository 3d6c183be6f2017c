"""libigl peers for benchmarks: LSCM and SLIM, measured the same way for every benchmark.

Benchmark-only (the ``bench`` extra); never imported by the package.

| peer | where | what |
|---|---|---|
| libigl LSCM | :func:`lscm` here | least-squares conformal, two boundary vertices pinned |
| libigl SLIM | :func:`slim` here | symmetric Dirichlet, free boundary, from LSCM |
| Blender Minimum Stretch | ``blender_peer.minimum_stretch`` | ``bpy.ops.uv.unwrap`` (SLIM in Blender) |
| Blender Angle Based | ``blender_peer.angle_based`` | ``bpy.ops.uv.unwrap`` (ABF++) |

The Blender peers (``benchmarks/blender_peer.py``) need ``bpy``, Blender
as a Python module, which the ``bench`` extra installs on Python 3.11.
"""

from __future__ import annotations

import time

import numpy as np


def lscm(vertices, faces):
    """libigl LSCM with two boundary vertices pinned far apart.

    Returns
    -------
    uv : (n, 2) float64
    seconds : float
    """
    import igl

    start = time.perf_counter()
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    loop = igl.boundary_loop(f)
    # The two pinned vertices: the boundary vertex pair farthest apart
    # along the longest loop (approximated by the first and middle ones).
    b = np.array([loop[0], loop[len(loop) // 2]], dtype=np.int64)
    bc = np.array([[0.0, 0.0], [1.0, 0.0]])
    uv, _ = igl.lscm(v, f, b, bc)
    return np.asarray(uv), time.perf_counter() - start


def slim(vertices, faces, uv_init, *, iterations=20):
    """libigl SLIM (symmetric Dirichlet), free boundary, from ``uv_init``.

    Returns
    -------
    uv : (n, 2) float64
    seconds : float
    """
    import igl

    start = time.perf_counter()
    v = np.asfortranarray(vertices, dtype=np.float64)
    f = np.asfortranarray(faces, dtype=np.int32)
    data = igl.slim_precompute(v, f, np.asfortranarray(uv_init, dtype=np.float64),
                               igl.MappingEnergyType.SYMMETRIC_DIRICHLET,
                               np.zeros(0, dtype=np.int32), np.zeros((0, 2), order="F"), 0.0)
    uv = igl.slim_solve(data, iterations)
    return np.asarray(uv)[:, :2], time.perf_counter() - start

