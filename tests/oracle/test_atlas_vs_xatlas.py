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


def test_the_truck_fills_more_of_the_square_than_xatlas_with_no_texel_twice(shared_meshes):
    """Issue #26, item 3: the 50-part truck in one atlas at the default margin, no texel
    covered twice at 1024², and more of the square covered than xatlas's charts cover."""
    from hlle_uv.metrics import distortion

    path = shared_meshes / "messy" / "truck_50_components.obj"
    if not path.exists():
        pytest.skip(f"{path} not found")
    mesh = load_mesh(path, clean=False)
    result = atlas.unwrap_atlas(mesh.vertices, mesh.faces, texels=1024)
    cleaned = load_mesh(path)
    _, indices, uvs = xatlas.parametrize(np.asarray(cleaned.vertices, np.float32),
                                         np.asarray(cleaned.faces, np.uint32))
    theirs = distortion.distortion_metrics(cleaned.vertices, np.asarray(cleaned.faces),
                                           uvs[indices].astype(np.float64))
    assert result.metrics["charts"] > 50
    assert result.metrics["overlap"] == 0 and result.metrics["flipped"] == 0
    assert result.metrics["uv_fill"] >= theirs["uv_fill"] + 0.01
