"""Content of UV plots: flips in red where they lie, boundaries, colours, title."""

import numpy as np
import pytest

from hlle_uv.errors import UsageError
from hlle_uv.metrics.distortion import distortion_metrics
from hlle_uv.pictures import uvplot as plot


def _grid(k=8):
    g = np.linspace(0.1, 0.9, k + 1)
    x, y = np.meshgrid(g, g)
    v = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    idx = np.arange(v.shape[0]).reshape(k + 1, k + 1)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return v, f


def _is_red(arr):
    return (arr[..., 0] > 180) & (arr[..., 1] < 70) & (arr[..., 2] < 70)


def _pixel(uv, size):
    # The default plot domain is the unit square padded by 2 % per side.
    span = 1.04
    col = int((uv[0] + 0.02) / span * size)
    row = int(size - (uv[1] + 0.02) / span * size)
    return row, col


@pytest.mark.parametrize("per_corner", [False, True])
def test_flipped_triangle_is_red_where_it_lies(per_corner):
    v, f = _grid()
    tuv = v[:, :2][f].copy()
    bad = 37
    # Same footprint, reversed orientation: exactly one flipped triangle.
    tuv[bad] = tuv[bad][[0, 2, 1]]
    assert distortion_metrics(v, f, tuv)["flipped"] == 1
    uv = tuv
    if not per_corner:
        # Per-vertex version: fold one interior vertex across its neighbour.
        uv = v[:, :2].copy()
        uv[40] = uv[40] + np.array([0.13, 0.0])
        assert distortion_metrics(v, f, uv)["flipped"] > 0
    size = 400
    img = plot.uv_plot(v, f, uv, title="", size=size)
    arr = np.asarray(img, dtype=int)
    assert arr.shape[:2] == (size, size)
    red = _is_red(arr)
    assert red.any()
    tri = uv[f] if not per_corner else uv
    d1 = tri[:, 1] - tri[:, 0]
    d2 = tri[:, 2] - tri[:, 0]
    flipped = np.nonzero(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0] < 0)[0]
    # Red at each flipped triangle's centroid...
    for k in flipped:
        r, c = _pixel(tri[k].mean(axis=0), size)
        assert red[r - 1:r + 2, c - 1:c + 2].any()
    # ...and nowhere far from them.
    rows, cols = np.nonzero(red)
    centres = np.array([_pixel(tri[k].mean(axis=0), size) for k in flipped])
    dist = np.min(np.hypot(rows[:, None] - centres[None, :, 0], cols[:, None] - centres[None, :, 1]), axis=1)
    assert dist.max() < 0.12 * size


def test_no_red_without_flips_and_boundary_is_dark():
    v, f = _grid()
    size = 400
    arr = np.asarray(plot.uv_plot(v, f, v[:, :2], title="", size=size), dtype=int)
    assert not _is_red(arr).any()
    # The outer boundary (u = 0.1) is drawn dark and thick (>= 2 px).
    r, c = _pixel((0.1, 0.5), size)
    band = arr[r, c - 3:c + 4].sum(axis=1)
    assert np.count_nonzero(band < 60) >= 2


def test_seams_of_per_corner_maps_are_drawn_like_boundaries():
    v, f = _grid()
    tuv = v[:, :2][f].copy()
    # Cut the map in two charts: move the right half (u > 0.5) away.
    right = tuv[:, :, 0].mean(axis=1) > 0.5
    tuv[right, :, 0] += 0.05
    size = 400
    arr = np.asarray(plot.uv_plot(v, f, tuv, title="", size=size), dtype=int)
    # Both sides of the cut (u = 0.5 and u = 0.55) are dark lines.
    for u in (0.5, 0.55):
        r, c = _pixel((u, 0.5), size)
        assert arr[r, c - 2:c + 3].sum(axis=1).min() < 60


def test_color_field_and_colour_bar():
    v, f = _grid()
    uv = v[:, :2].copy()
    uv[:, 0] = 0.1 + (uv[:, 0] - 0.1) ** 1.5 / 0.8**0.5  # stretched towards u = 0.9
    size = 300
    img = plot.uv_plot(v, f, uv, color="area", title="", size=size)
    arr = np.asarray(img, dtype=int)
    assert arr.shape[0] > arr.shape[1]  # colour bar below
    _values, lo, hi, label = plot.face_distortion(v, f, uv, "area")
    assert lo == -hi and "area" in label
    # Triangles near u = 0.1 shrink in UV (purple), near 0.9 grow (green).
    r, c = _pixel((0.12, 0.47), size)
    small = arr[r, c]
    r, c = _pixel((0.85, 0.47), size)
    large = arr[r, c]
    assert small[0] > small[1] and large[1] > large[0]
    with pytest.raises(UsageError):
        plot.uv_plot(v, f, uv, color="bogus")


def test_title_names_mesh_and_metrics():
    v, f = _grid()
    m = distortion_metrics(v, f, v[:, :2])
    text = plot.plot_title("grid.obj", m)
    assert "grid.obj" in text and "128 triangles" in text and "flipped 0" in text
    img = plot.uv_plot(v, f, v[:, :2], name="grid.obj", size=300)
    assert img.height > img.width


def test_large_meshes_draw_the_colour_field_not_the_wireframe():
    from hlle_uv import synthetic

    v, f, _ = synthetic.wave_sheet_with_holes(n=40_000, holes=1)
    uv = (v[:, :2] - v[:, :2].min(0)) / np.ptp(v[:, :2]) * 0.96 + 0.02
    arr = np.asarray(plot.uv_plot(v, f, uv, color="conformal", title="", size=256), dtype=float)
    # No wireframe: neighbouring pixels inside the map vary smoothly.
    inner = arr[40:80, 150:200]
    assert np.abs(np.diff(inner, axis=1)).mean() < 6


# ------------------------------------------------------------------ the CLI


from click.testing import CliRunner
from conftest import REPO
from PIL import Image

from hlle_uv.cli import main
from hlle_uv.cli.options import PLOT_COLORS, PLOT_VIEWS
from hlle_uv.errors import EXIT_INPUT, EXIT_OK, EXIT_USAGE
from hlle_uv.pictures import render

SAMPLE = REPO / "sample_meshes" / "strip_7holes.obj"


def test_cli_choices_match_the_library():
    assert PLOT_COLORS == plot.COLOR_MEASURES
    assert set(PLOT_VIEWS) == set(render.VIEWS)


def test_map_command_writes_uv_plot_and_preview(tmp_path):
    out = tmp_path / "s.glb"
    result = CliRunner().invoke(main, [str(SAMPLE), "-o", str(out), "-q",
                                       "--uv-plot", str(tmp_path / "uv.png"),
                                       "--uv-plot-color", "stretch",
                                       "--preview", str(tmp_path / "pv.png"), "--view", "front"])
    assert result.exit_code == EXIT_OK, result.output
    uv = np.asarray(Image.open(tmp_path / "uv.png"))
    pv = np.asarray(Image.open(tmp_path / "pv.png"))
    assert pv.shape == (1024, 1024, 3)
    assert uv.shape[1] == 1024 and uv.shape[0] > 1024  # title and colour bar
    assert not _is_red(uv[60:1024]).any()  # the sample is flip-free
    # The preview shows the surface, not just background.
    assert (np.abs(pv.astype(int) - np.array(render.BACKGROUND)).sum(axis=2) > 30).mean() > 0.1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pv.png", "s.glb", "uv.png"]


def test_map_command_picture_usage_errors(tmp_path):
    runner = CliRunner()
    result = runner.invoke(main, [str(SAMPLE), "-o", str(tmp_path / "s.glb"),
                                  "--uv-plot", str(tmp_path / "uv.jpg")])
    assert result.exit_code == EXIT_USAGE
    result = runner.invoke(main, [str(SAMPLE), "--preview", str(tmp_path / "p.png"),
                                  "--view", "sideways"])
    assert result.exit_code == EXIT_USAGE
    result = runner.invoke(main, [str(SAMPLE), str(SAMPLE), "--out-dir", str(tmp_path / "o"),
                                  "--preview", str(tmp_path / "p.png")])
    assert result.exit_code == EXIT_USAGE
    assert not (tmp_path / "p.png").exists()


def _write_seamed_obj(path):
    """Two charts: the right half of a grid moved away in UV (a seam)."""
    v, f = _grid(4)
    tuv = v[:, :2][f].copy()
    right = tuv[:, :, 0].mean(axis=1) > 0.5
    tuv[right, :, 0] += 0.05
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in v.tolist()]
    lines += [f"vt {u!r} {w!r}" for u, w in tuv.reshape(-1, 2).tolist()]
    lines += [f"f {a + 1}/{3 * k + 1} {b + 1}/{3 * k + 2} {c + 1}/{3 * k + 3}"
              for k, (a, b, c) in enumerate(f.tolist())]
    path.write_text("\n".join(lines) + "\n")


def test_plot_command_on_other_tools_output(tmp_path, monkeypatch):
    mesh = tmp_path / "seamed.obj"
    _write_seamed_obj(mesh)
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(main, ["plot", str(mesh), "--size", "256"])
    assert result.exit_code == EXIT_OK, result.output
    assert (tmp_path / "seamed.uv.png").exists() and (tmp_path / "seamed.preview.png").exists()
    img = Image.open(tmp_path / "seamed.uv.png")
    assert img.width == 256


def test_plot_command_on_our_glb(tmp_path):
    out = tmp_path / "s.glb"
    runner = CliRunner()
    assert runner.invoke(main, [str(SAMPLE), "-o", str(out), "-q"]).exit_code == EXIT_OK
    result = runner.invoke(main, ["plot", str(out), "--uv-plot", str(tmp_path / "u.png"),
                                  "--size", "256", "--uv-plot-color", "conformal"])
    assert result.exit_code == EXIT_OK, result.output
    assert not (tmp_path / "s.preview.png").exists()
    assert Image.open(tmp_path / "u.png").width == 256


def test_plot_command_errors(tmp_path):
    runner = CliRunner()
    result = runner.invoke(main, ["plot", str(tmp_path / "missing.obj")])
    assert result.exit_code == EXIT_INPUT
    assert result.output.count("\n") == 1 and "missing.obj" in result.output
    mesh = tmp_path / "m.obj"
    _write_seamed_obj(mesh)
    result = runner.invoke(main, ["plot", str(mesh), "--preview", str(tmp_path / "no" / "p.png")])
    assert result.exit_code == EXIT_INPUT
    result = runner.invoke(main, ["plot", str(mesh), "--uv-plot-color", "bogus"])
    assert result.exit_code == EXIT_USAGE


def test_title_numbers_match_the_metrics_module():
    from hlle_uv import synthetic
    from hlle_uv.metrics.distortion import triangle_singular_values

    v, f, _ = synthetic.cone_patch_with_holes(n=600)
    rng = np.random.default_rng(0)
    uv = v[:, :2] + rng.normal(scale=0.02, size=(len(v), 2))  # a few flips
    ref = distortion_metrics(v, f, uv)
    got = plot.summary_metrics(triangle_singular_values(v, f, uv), len(v))
    assert ref["flipped"] > 0
    for key, value in got.items():
        assert value == pytest.approx(ref[key], rel=1e-12), key


def test_folded_map_blends_red_over_the_layout():
    v, f = _grid()
    uv = v[:, :2].copy()
    uv[:, 0] = np.where(uv[:, 0] > 0.5, 1.0 - uv[:, 0], uv[:, 0])  # fold at u = 0.5
    arr = np.asarray(plot.uv_plot(v, f, uv, title="", size=300), dtype=int)
    reddish = (arr[..., 0] > arr[..., 1] + 40) & (arr[..., 0] > arr[..., 2] + 40)
    assert reddish.mean() > 0.1  # the folded half shows...
    assert not _is_red(arr).all()  # ...but is not painted over opaquely
    r, c = _pixel((0.3, 0.5), 300)
    assert arr[r, c, 1] > 60  # the texture shows through the red
