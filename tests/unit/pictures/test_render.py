"""Content of rendered previews: the checker, visibility, the rasterizer."""

import numpy as np
import pytest
from PIL import Image
from scipy import ndimage

from hlle_uv.errors import UsageError
from hlle_uv.formats.texture import checker_texture
from hlle_uv.pictures import render
from hlle_uv.pictures.screen import rasterize


def _grid(k=10, z=0.0, size=1.0):
    """A flat k x k square grid in the plane z, counter-clockwise seen from +z."""
    g = np.linspace(0.0, size, k + 1)
    x, y = np.meshgrid(g, g)
    v = np.stack([x.ravel(), y.ravel(), np.full(x.size, z)], axis=1)
    idx = np.arange(v.shape[0]).reshape(k + 1, k + 1)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return v, f


def _solid(rgb):
    return np.full((8, 8, 3), rgb, dtype=np.uint8)


@pytest.mark.parametrize("squares", [4, 8])
def test_front_view_of_flat_square_shows_every_checker_square(squares):
    v, f = _grid()
    img = render.preview(v, f, v[:, :2] / v[:, :2].max(), checker_texture(squares=squares),
                         view="front", size=384)
    lum = np.asarray(img.convert("L"), dtype=float)
    bg = np.asarray(render.BACKGROUND).mean()
    surface = np.abs(lum - bg) > 3
    # Strict thresholds: anti-aliased pixels where four squares meet are
    # in between and must not bridge two squares of one colour.
    dark = surface & (lum < 80)
    light = surface & (lum > 150)
    # Eroding first cuts the one-pixel bridges anti-aliasing leaves where
    # two squares of one colour touch at a corner.
    n_dark = ndimage.label(ndimage.binary_erosion(dark, iterations=2))[1]
    n_light = ndimage.label(ndimage.binary_erosion(light, iterations=2))[1]
    assert n_dark == squares * squares // 2
    assert n_light == squares * squares // 2
    # The square fills most of the picture, seen head-on (not a sliver).
    assert surface.mean() > 0.6


def test_front_view_keeps_texture_orientation():
    # The checker's origin square (u = 0, v = 0) is dark and sits bottom-left
    # when the square is seen from the front with y up.
    v, f = _grid()
    img = np.asarray(render.preview(v, f, v[:, :2], checker_texture(squares=2), view="front",
                                    size=200, frame="model").convert("L"), dtype=float)
    assert img[150, 50] < img[150, 150]  # bottom-left dark, bottom-right light
    assert img[50, 150] < img[50, 50]  # top-right dark, top-left light


@pytest.mark.parametrize("front_first", [True, False])
def test_surface_behind_another_is_hidden(front_first):
    near_v, near_f = _grid(z=0.5)
    far_v, far_f = _grid(z=0.0)
    parts = [(near_v, near_f, 0.25), (far_v, far_f, 0.75)]
    if not front_first:
        parts = parts[::-1]
    vertices = np.concatenate([p[0] for p in parts])
    faces = np.concatenate([parts[0][1], parts[1][1] + len(parts[0][0])])
    # Left half of the texture red (the near square's u), right half green.
    tex = np.zeros((8, 8, 3), dtype=np.uint8)
    tex[:, :4] = (255, 0, 0)
    tex[:, 4:] = (0, 255, 0)
    uv = np.concatenate([np.column_stack([np.full(len(p[0]), p[2]), np.full(len(p[0]), 0.5)])
                         for p in parts])
    img = np.asarray(render.preview(vertices, faces, uv, tex, view="front", size=128,
                                    frame="model"), dtype=int)
    centre = img[54:74, 54:74].reshape(-1, 3)
    # The near square is red; no green (the far square) shows through.
    assert np.all(centre[:, 0] > 100) and np.all(centre[:, 1] < 20)
    # From the back the far square is in front.
    img = np.asarray(render.preview(vertices, faces, uv, tex, view="back", size=128,
                                    frame="model"), dtype=int)
    centre = img[54:74, 54:74].reshape(-1, 3)
    assert np.all(centre[:, 1] > 100) and np.all(centre[:, 0] < 20)


def test_rasterize_tessellation_has_no_cracks_and_no_gaps():
    rng = np.random.default_rng(1)
    v, f = _grid(k=40)
    v[:, :2] += rng.uniform(-0.008, 0.008, size=(len(v), 2)) * (v[:, :2] > 0) * (v[:, :2] < 1)
    screen = v[:, :2][f] * 100.0  # 100 x 100 pixels exactly covered
    face = rasterize(screen, np.zeros((len(f), 3)), 100, 100)
    assert np.all(face >= 0)
    face = rasterize(screen, None, 100, 100)
    assert np.all(face >= 0)


def test_rasterize_depth_picks_nearest():
    tri = np.array([[[0, 0], [10, 0], [0, 10]]], dtype=float)
    screen = np.concatenate([tri, tri])
    face = rasterize(screen, np.array([[2.0, 2, 2], [1.0, 1, 1]]), 10, 10)
    assert face[1, 1] == 1
    face = rasterize(screen, np.array([[1.0, 1, 1], [2.0, 2, 2]]), 10, 10)
    assert face[1, 1] == 0
    assert face[9, 9] == -1


def test_bilinear_sampling_interpolates_and_wraps():
    img = np.zeros((2, 2, 3), dtype=np.float32)
    img[:, 1] = 100.0  # right column
    out = render.sample_bilinear(img, np.array([[0.5, 0.5], [0.25, 0.5], [0.75, 0.5], [1.25, 0.5]]))
    assert out[0, 0] == pytest.approx(50.0)
    assert out[1, 0] == pytest.approx(0.0)
    assert out[2, 0] == pytest.approx(100.0)
    assert out[3, 0] == pytest.approx(0.0)  # repeat wrap


def test_views_and_frames():
    v, f = _grid()
    for name in render.VIEWS:
        img = render.preview(v, f, v[:, :2], None, view=name, size=64)
        assert img.size == (64, 64)
    assert render.preview(v, f, v[:, :2], None, view="20,10", size=32).size == (32, 32)
    with pytest.raises(UsageError):
        render.preview(v, f, v[:, :2], None, view="sideways", size=32)
    # A sheet facing -z: the automatic frame looks at its normal side.
    frame = render.view_frame(v, f[:, [0, 2, 1]])
    assert frame[2] == pytest.approx([0, 0, -1])


def test_per_corner_uv_preview_matches_per_vertex():
    v, f = _grid(k=4)
    a = np.asarray(render.preview(v, f, v[:, :2], None, size=64))
    b = np.asarray(render.preview(v, f, v[:, :2][f], None, size=64))
    assert np.array_equal(a, b)


def test_save_png_is_atomic_and_reports_bad_folder(tmp_path):
    from hlle_uv.errors import InputError

    img = Image.new("RGB", (4, 4))
    render.save_png(img, tmp_path / "a.png")
    assert Image.open(tmp_path / "a.png").size == (4, 4)
    assert [p.name for p in tmp_path.iterdir()] == ["a.png"]
    with pytest.raises(InputError):
        render.save_png(img, tmp_path / "missing" / "a.png")
