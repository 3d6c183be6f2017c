"""The compiled loops: loading where numba cannot cache them, index checks."""

import os
import subprocess
import sys

import numpy as np
import pytest

REFUSES = """
from numba import njit
def f(x):
    return x
try:
    njit(cache=True)(f)
except RuntimeError:
    print("refused")
"""

RUNS = """
import numpy as np
from hlle_uv import kernels
out = np.empty(1)
kernels.determinants(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]),
                     kernels.unsigned(np.array([[0, 1, 2]])), np.array([[1.0], [0.0], [0.0], [1.0]]), out)
print(out[0])
"""


def test_kernels_compile_without_a_writable_cache():
    """With no cache location numba raises on ``cache=True`` (a read-only
    install and home); the loops are then compiled in the process instead."""
    # Only the IPython locator: it serves no regular file, as none serves a
    # read-only package in a read-only home.
    env = dict(os.environ, NUMBA_CACHE_LOCATOR_CLASSES="_IPythonCacheLocator")
    refused = subprocess.run([sys.executable, "-c", REFUSES], env=env, capture_output=True, text=True)
    if "refused" not in refused.stdout:
        pytest.skip("this numba does not read NUMBA_CACHE_LOCATOR_CLASSES")
    run = subprocess.run([sys.executable, "-c", RUNS], env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert float(run.stdout) == 1.0


@pytest.mark.parametrize("bad", [-1, 3])
def test_compiled_loops_given_faces_refuse_out_of_range_indices(bad):
    """The loops do not check bounds: the functions that take a caller's faces
    raise numpy's IndexError instead of reading or writing past the arrays."""
    from hlle_uv import metrics, refine, topology

    vertices = np.eye(3)
    faces = np.array([[0, 1, 2], [0, 1, bad]])
    for call in (lambda: topology.face_normals(vertices, faces),
                 lambda: topology.vertex_normals(vertices, faces),
                 lambda: topology.face_areas(vertices, faces),
                 lambda: metrics.triangle_singular_values(vertices, faces, np.zeros((3, 2))),
                 lambda: refine.reference_shapes(vertices, faces)):
        with pytest.raises(IndexError):
            call()
