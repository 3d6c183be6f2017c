"""The atlas against xatlas on the genus-3 sample: far fewer seams, low stretch."""

from pathlib import Path

import numpy as np
import pytest

from hlle_uv import atlas
from hlle_uv.formats import load_mesh
from hlle_uv.metrics import uvmesh

xatlas = pytest.importorskip("xatlas")

SAMPLE = Path(__file__).parents[2] / "sample_meshes" / "closed" / "triple_torus.obj"


def test_fewer_than_a_third_of_xatlas_seams_on_the_genus_3_sample():
    mesh = load_mesh(SAMPLE)
    _, indices, uvs = xatlas.parametrize(np.asarray(mesh.vertices, np.float32),
                                         np.asarray(mesh.faces, np.uint32))
    theirs, _, _ = uvmesh.seams_and_charts(np.asarray(mesh.faces), uvs[indices])
    result = atlas.unwrap_atlas(mesh.vertices, mesh.faces, margin=0.02)
    assert result.metrics["seams"] * 3 <= theirs
    assert result.metrics["stretch_l2"] <= 1.25
    assert result.metrics["flipped"] == 0 and result.metrics["overlap"] == 0
