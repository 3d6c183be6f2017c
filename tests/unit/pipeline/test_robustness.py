"""Hostile inputs: far outliers, extreme magnitudes, tiny and thin meshes,
numerical failures, large textures.  Each either gives a correct map or a
one-line refusal, never an internal error."""

import warnings

import numpy as np
import pytest
from click.testing import CliRunner

import hlle_uv
from hlle_uv.cli import main
from hlle_uv.errors import EXIT_INPUT, EXIT_OK, InputError
from hlle_uv.geometry import checks
from hlle_uv.surface import Mesh


def grid(rows, cols, h=1.0):
    """A flat rows × cols grid of vertices, each quad split in two."""
    x, y = np.meshgrid(np.arange(cols) * h, np.arange(rows) * h)
    vertices = np.c_[x.ravel(), y.ravel(), np.zeros(x.size)]
    r, c = np.meshgrid(np.arange(rows - 1), np.arange(cols - 1), indexing="ij")
    a = (r * cols + c).ravel()
    faces = np.concatenate([np.c_[a, a + 1, a + cols + 1], np.c_[a, a + cols + 1, a + cols]])
    return vertices, faces


def write_obj(path, vertices, faces):
    with open(path, "w") as fh:
        fh.writelines("v {!r} {!r} {!r}\n".format(*(float(x) for x in p)) for p in vertices)
        fh.writelines("f {:d} {:d} {:d}\n".format(*(int(i) + 1 for i in t)) for t in faces)
    return path


def isometry_error(vertices, faces, uv):
    """Largest relative deviation of UV edge lengths from the 3D ones after the
    best uniform scale (zero for a similarity)."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    d3 = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
    d2 = np.linalg.norm(uv[edges[:, 0]] - uv[edges[:, 1]], axis=1)
    scale = np.sum(d2 * d3) / np.sum(d3 * d3)
    return float(np.max(np.abs(d2 - scale * d3) / (scale * d3)))


def run_cli(args):
    result = CliRunner().invoke(main, [str(a) for a in args])
    return result.exit_code, result.stderr.strip()


@pytest.fixture()
def sheet():
    return grid(20, 33)


# -- 1. cleanup relative to each face, outliers, extreme magnitudes ---------


def test_a_far_outlier_deletes_no_face(sheet):
    vertices, faces = sheet
    vertices = vertices.copy()
    vertices[5] = [1e18, 0.0, 0.0]
    # Only the faces of the outlier itself may be judged degenerate (their
    # height is 1e-18 of their length); a threshold relative to the mean area
    # or the bounding box removed nearly all the others.
    degenerate = checks.degenerate_faces(vertices, faces)
    assert not degenerate[~np.any(faces == 5, axis=1)].any()
    cleaned = checks.clean(Mesh(vertices, faces))
    assert cleaned.n_faces >= len(faces) - np.count_nonzero(np.any(faces == 5, axis=1))


def test_a_far_outlier_is_refused_in_one_line_naming_it(sheet, tmp_path):
    vertices, faces = sheet
    vertices = vertices.copy()
    vertices[5] = [1e18, 0.0, 0.0]
    # Refused before any cleanup: nothing is deleted, the user is told which
    # vertex it is.
    with pytest.raises(InputError, match="vertex 5 lies") as refusal:
        hlle_uv.unwrap(vertices, faces)
    assert "\n" not in str(refusal.value)
    code, err = run_cli([write_obj(tmp_path / "far.obj", vertices, faces), "-o",
                         tmp_path / "far.glb", "-q"])
    assert code == EXIT_INPUT
    assert len(err.splitlines()) == 1 and "vertex 5 lies" in err


def test_a_moderate_outlier_is_reported_and_mapped_without_deleting_faces(sheet):
    vertices, faces = sheet
    vertices = vertices.copy()
    vertices[0] = [-3e4, -1e4, 5.0]
    result = hlle_uv.unwrap(vertices, faces)
    assert result.mesh.n_faces == len(faces)
    assert np.array_equal(result.mesh.vertices, vertices)
    notes = [n for n in result.mesh.repairs if n.startswith("vertex 0 lies")]
    assert len(notes) == 1 and "times the extent of the rest" in notes[0]
    assert result.metrics["flipped"] == 0


@pytest.mark.parametrize("scale", [1e-300, 1e300])
def test_extreme_magnitudes_map_as_the_unit_mesh(sheet, scale):
    vertices, faces = sheet
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = hlle_uv.unwrap(vertices * scale, faces)
    assert result.mesh.n_faces == len(faces)
    assert isometry_error(vertices, faces, result.uv) < 1e-6


@pytest.mark.parametrize("scale", [1e140, 1.7e308])
def test_huge_coordinates_through_the_cli_end_in_a_map_or_one_line(sheet, tmp_path, scale):
    vertices, faces = sheet
    path = write_obj(tmp_path / "huge.obj", vertices * (scale / vertices.max()), faces)
    for out in ("huge_flat.obj", "huge_flat.glb"):
        code, err = run_cli([path, "-o", tmp_path / out, "-q"])
        # OBJ holds float64: a map (the readers refuse beyond 1e150); a GLB
        # holds float32: refused in one line.
        assert code == (EXIT_OK if out.endswith(".obj") and scale < 1e150 else EXIT_INPUT), err
        assert code == EXIT_OK or len(err.splitlines()) == 1
        assert "internal error" not in err and "Warning" not in err


def test_mixed_magnitudes_are_refused_without_overflow(sheet):
    vertices, faces = sheet
    vertices = vertices * 1e-3
    vertices[7] = [1e39, -1e39, 1e39]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(InputError, match="vertex 7 lies"):
            hlle_uv.unwrap(vertices, faces)


def test_degenerate_faces_are_judged_by_their_own_size():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1e-9, 0], [0.5, 1e-20, 0],
                         [1e12, 0, 0], [1e12, 1e12, 0]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 1, 3], [1, 4, 5]])
    assert checks.degenerate_faces(vertices, faces).tolist() == [False, True, False]
    assert checks.degenerate_faces(vertices * 1e-50, faces).tolist() == [False, True, False]


# -- 2. tiny and thin meshes ------------------------------------------------


def fan(n):
    """A half disc of n - 1 triangles around its centre (all on the boundary)."""
    t = np.linspace(0, np.pi, n)
    return np.r_[[[0.0, 0, 0]], np.c_[np.cos(t), np.sin(t), np.zeros(n)]], \
        np.array([[0, i, i + 1] for i in range(1, n)])


def rolled(vertices, radius=1.0):
    """``vertices`` of the plane z = 0 rolled onto a cylinder (an isometry)."""
    x, y = vertices[:, 0], vertices[:, 1]
    return np.c_[radius * np.sin(x / radius), y, radius * (1 - np.cos(x / radius))]


TINY_AND_THIN = {
    "one triangle": (np.array([[0.0, 0, 0], [1, 0, 0], [0.2, 0.7, 0.1]]), np.array([[0, 1, 2]])),
    "two triangles": (np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.3]]),
                      np.array([[0, 1, 2], [0, 2, 3]])),
    "2x200 strip": grid(2, 200),
    "3x200 strip": grid(3, 200),
    "2x200 strip, rolled": (rolled(grid(2, 200, 0.05)[0]), grid(2, 200)[1]),
    "fan of 49 triangles": fan(50),
}


@pytest.mark.parametrize("name", list(TINY_AND_THIN))
def test_tiny_and_thin_developable_meshes_map_isometrically(name):
    vertices, faces = TINY_AND_THIN[name]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = hlle_uv.unwrap(vertices, faces)
    assert result.mesh.n_faces == len(faces)
    assert result.metrics["flipped"] == 0
    assert isometry_error(vertices, faces, result.uv) < 1e-6
    assert result.uv.min() >= 0 and result.uv.max() <= 1


@pytest.mark.parametrize("name", ["one triangle", "two triangles", "2x200 strip",
                                  "fan of 49 triangles"])
@pytest.mark.parametrize("refine", ["isometric", "none"])
def test_tiny_and_thin_meshes_through_the_cli(name, refine, tmp_path):
    vertices, faces = TINY_AND_THIN[name]
    path = write_obj(tmp_path / "tiny.obj", vertices, faces)
    code, err = run_cli([path, "-o", tmp_path / "tiny.glb", "--refine", refine, "-q"])
    assert code == EXIT_OK, err
    assert (tmp_path / "tiny.glb").stat().st_size > 0


def cone_fan(k, height):
    """k triangles around one interior vertex raised by ``height``."""
    t = np.linspace(0, 2 * np.pi, k, endpoint=False)
    vertices = np.r_[[[0.0, 0, height]], np.c_[np.cos(t), np.sin(t), np.zeros(k)]]
    return vertices, np.array([[0, 1 + i, 1 + (i + 1) % k] for i in range(k)])


@pytest.mark.parametrize("k", [6, 30])
def test_a_fan_around_one_interior_vertex_is_nearly_isometric(k):
    # Its boundary points lie on a circle (a conic): HLLE's fits there are
    # rank-deficient, and its map of the 30-triangle cone had stretch_l2 4.3.
    vertices, faces = cone_fan(k, 0.0)
    flat = hlle_uv.unwrap(vertices, faces)
    assert isometry_error(vertices, faces, flat.uv) < 1e-6
    cone = hlle_uv.unwrap(*cone_fan(k, 0.4))
    assert cone.metrics["flipped"] == 0 and cone.metrics["stretch_l2"] < 1.01


def test_a_long_strip_is_unfolded_on_the_main_thread_alone():
    # Above FULL_RESOLUTION_LIMIT vertices the extension is set up on the
    # second core; an unfolded mesh must not leave it waiting for a sample.
    vertices, faces = grid(2, 4000)
    result = hlle_uv.unwrap(vertices, faces)
    assert isometry_error(vertices, faces, result.uv) < 1e-6


# -- 4. pixel budget of textures and pictures --------------------------------


def _png_header_only(width, height):
    """A PNG that claims ``width`` x ``height`` pixels but holds almost none:
    the shape of a decompression bomb, cheap to make."""
    import struct
    import zlib

    def chunk(kind, body):
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
            + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b""))


@pytest.mark.parametrize("width, height", [(30_000, 30_000), (16_385, 1)])
def test_textures_above_the_budget_are_refused_in_one_line(tmp_path, width, height):
    from hlle_uv.formats import texture

    path = tmp_path / "bomb.png"
    path.write_bytes(_png_header_only(width, height))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(InputError, match="above hlle-uv's budget") as refusal:
            texture.load_texture(path)
    assert "\n" not in str(refusal.value)
    code, err = run_cli([TINY_OBJ(tmp_path), "--texture", path, "-o", tmp_path / "t.glb", "-q"])
    assert code == EXIT_INPUT and len(err.splitlines()) == 1 and "budget" in err


def TINY_OBJ(tmp_path):
    return write_obj(tmp_path / "sheet.obj", *grid(4, 5))


def test_pictures_decode_textures_within_budget_whatever_pillows_limit(monkeypatch, tmp_path):
    # The picture of a --texture-size 16384 run failed with Pillow's
    # DecompressionBombError (268M pixels > twice its 89M limit) after the
    # GLB was written; the same with a limit below a 256-pixel checker.
    from PIL import Image

    from hlle_uv.formats import texture
    from hlle_uv.pictures import uvplot as plot

    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 10_000)
    vertices, faces = grid(4, 5)
    result = hlle_uv.unwrap(vertices, faces)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        written = plot.save_pictures(vertices, faces, result.uv,
                                     texture=texture.checker_texture(squares=4, size=256),
                                     uv_plot_path=tmp_path / "u.png",
                                     preview_path=tmp_path / "p.png", size=64)
    assert [p.name for p in written] == ["u.png", "p.png"]
    assert Image.MAX_IMAGE_PIXELS == 10_000


def test_pictures_sample_a_large_texture_at_their_own_resolution():
    from PIL import Image

    from hlle_uv.formats import texture
    from hlle_uv.pictures import render

    big = Image.new("RGB", (3000, 1500), (10, 200, 30))
    buffer = __import__("io").BytesIO()
    big.save(buffer, format="PNG")
    tex = texture.Texture(buffer.getvalue(), "image/png", ".png", 3000, 1500)
    arr = render.texture_array(tex, max_side=1024)
    assert max(arr.shape[:2]) <= 1024 and arr.shape[1] == 2 * arr.shape[0]
    assert np.all(arr == np.array([10, 200, 30], dtype=np.float32))
    assert render.texture_array(tex).shape == (1500, 3000, 3)


def test_the_checker_is_refused_above_the_budget():
    from hlle_uv.errors import UsageError
    from hlle_uv.formats import texture

    with pytest.raises(UsageError, match="at most 16384"):
        texture.checker_options(squares=8, size=16385)


# -- 3. numerical failures become one-line SolverErrors ----------------------


def _arpack_failure(*args, **kwargs):
    import scipy.sparse.linalg as spla

    raise spla.ArpackNoConvergence("ARPACK error -1: No convergence (301 iterations)", [], [])


def _assertion_failure(*args, **kwargs):
    raise AssertionError("internal consistency\nsecond line")


def _linalg_failure(*args, **kwargs):
    raise np.linalg.LinAlgError("Singular matrix")


@pytest.mark.parametrize("failure", [_arpack_failure, _assertion_failure, _linalg_failure])
def test_numerical_failures_are_chained_one_line_solver_errors(monkeypatch, tmp_path, failure):
    from hlle_uv.errors import EXIT_SOLVER, SolverError
    from hlle_uv.hlle import hessian

    monkeypatch.setattr(hessian, "flat_coordinates", failure)
    vertices, faces = grid(6, 7)
    with pytest.raises(SolverError, match=r"^hlle stage failed \(") as caught:
        hlle_uv.unwrap(vertices, faces)
    assert "\n" not in str(caught.value)
    assert caught.value.__cause__ is not None
    code, err = run_cli([write_obj(tmp_path / "m.obj", vertices, faces), "-o",
                         tmp_path / "m.glb", "-q"])
    assert code == EXIT_SOLVER
    assert err.startswith("hlle-uv: error:") and "hlle stage failed" in err
    assert len(err.splitlines()) == 1


def test_floating_point_warnings_do_not_reach_stderr(monkeypatch, capfd):
    from hlle_uv.hlle import normalize

    real = normalize.orient_counter_clockwise

    def noisy(*args, **kwargs):
        np.float64(1e308) * np.float64(10.0)  # an overflow warning, handled or not
        return real(*args, **kwargs)

    monkeypatch.setattr(normalize, "orient_counter_clockwise", noisy)
    vertices, faces = grid(6, 7)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        hlle_uv.unwrap(vertices, faces)
    assert "RuntimeWarning" not in capfd.readouterr().err


def test_a_non_finite_map_is_a_solver_error(monkeypatch):
    from hlle_uv.errors import SolverError
    from hlle_uv.refine import stage as refine

    real = refine.refine

    def broken(*args, **kwargs):
        uv, report = real(*args, **kwargs)
        uv = uv.copy()
        uv[3] = np.nan
        return uv, report

    monkeypatch.setattr(refine, "refine", broken)
    vertices, faces = grid(6, 7)
    with pytest.raises(SolverError, match="non-finite"):
        hlle_uv.unwrap(vertices, faces)


def test_nan_in_the_hessian_is_refused_before_lapack(capfd):
    import scipy.sparse as sp

    from hlle_uv.errors import SolverError
    from hlle_uv.hlle import hessian

    h = sp.csr_matrix(np.array([[1.0, np.nan, 0, 0], [np.nan, 1, 0, 0], [0, 0, 1, 0],
                                [0, 0, 0, 1]]))
    with pytest.raises(SolverError, match="non-finite"):
        hessian.flat_coordinates(h)
    assert "DLASCL" not in capfd.readouterr().out


# -- 5. numpy scalars in messages ---------------------------------------------


def _calls_with_numpy_values():
    from hlle_uv.formats import texture
    from hlle_uv.pictures import render
    from hlle_uv.pictures import uvplot as plot

    triangle = (np.eye(3), np.array([[0, 1, 2]]))
    return [
        lambda: hlle_uv.unwrap(*triangle, refine=np.str_("fast")),
        lambda: hlle_uv.unwrap(*triangle, samples=np.str_("12x")),
        lambda: render.parse_view(np.str_("sideways")),
        lambda: texture.checker_options(squares=np.float64(2.5), size=64),
        lambda: plot.face_distortion(*triangle, np.zeros((3, 2)), np.str_("bogus")),
    ]


@pytest.mark.parametrize("call", range(5))
def test_messages_show_numpy_values_as_python_ones(call):
    from hlle_uv.errors import UsageError

    with pytest.raises(UsageError) as caught:
        _calls_with_numpy_values()[call]()
    assert "np." not in str(caught.value)


def test_a_large_jpeg_is_decoded_at_the_picture_resolution():
    import io as _io

    from PIL import Image

    from hlle_uv.formats import texture
    from hlle_uv.pictures import render

    buffer = _io.BytesIO()
    Image.new("RGB", (4000, 3000), (200, 100, 50)).save(buffer, format="JPEG", quality=90)
    tex = texture.Texture(buffer.getvalue(), "image/jpeg", ".jpg", 4000, 3000)
    arr = render.texture_array(tex, max_side=600)
    assert max(arr.shape[:2]) <= 600 and abs(arr.shape[1] / arr.shape[0] - 4 / 3) < 0.02
    assert np.abs(arr.mean(axis=(0, 1)) - [200, 100, 50]).max() < 3


@pytest.mark.parametrize("scale", [1e-300, 1e300])
def test_pictures_of_extreme_magnitudes_draw_without_overflow(tmp_path, scale):
    from PIL import Image

    from hlle_uv.pictures import uvplot as plot

    vertices, faces = grid(6, 9)
    result = hlle_uv.unwrap(vertices * scale, faces)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plot.save_pictures(vertices * scale, faces, result.uv, uv_plot_path=tmp_path / "u.png",
                           preview_path=tmp_path / "p.png", size=128)
    preview = np.asarray(Image.open(tmp_path / "p.png"))
    # The sheet is drawn: many pixels differ from the background.
    assert np.count_nonzero(np.any(preview != preview[0, 0], axis=2)) > 0.1 * 128 * 128
