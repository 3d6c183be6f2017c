"""Texture loading and the checker image (hlle_uv.formats.texture)."""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from hlle_uv.errors import InputError, UsageError
from hlle_uv.formats.texture import Texture, checker_texture, load_texture


def _image(width=16, height=8):
    rng = np.random.default_rng(1)
    return Image.fromarray(rng.integers(0, 255, (height, width, 3), dtype=np.uint8))


def _encoded(fmt, **kw):
    buffer = io.BytesIO()
    _image().save(buffer, format=fmt, **kw)
    return buffer.getvalue()


def test_checker_is_deterministic_png():
    a, b = checker_texture(squares=4, size=64), checker_texture(squares=4, size=64)
    assert isinstance(a, Texture)
    assert a.data == b.data
    assert (a.mime, a.suffix, a.width, a.height) == ("image/png", ".png", 64, 64)
    with Image.open(io.BytesIO(a.data)) as image:
        assert image.format == "PNG" and image.size == (64, 64)


def test_checker_pattern():
    tex = checker_texture(squares=4, size=64)
    pixels = np.asarray(Image.open(io.BytesIO(tex.data)).convert("RGB"), float)
    brightness = pixels.mean(axis=2)
    # Square centres alternate dark/light; the bottom-left (uv origin) is dark.
    centres = brightness[8::16, 8::16]
    dark = centres < 128
    assert dark[-1, 0]
    ii, jj = np.indices(dark.shape)
    np.testing.assert_array_equal(dark, (ii + jj) % 2 == (3 % 2))
    # The gradient makes orientation visible: red grows with u.
    assert pixels[8, 56, 0] > pixels[8, 8, 0] or pixels[24, 56, 0] > pixels[24, 8, 0]


def test_checker_defaults():
    tex = checker_texture()
    assert (tex.width, tex.height) == (1024, 1024)


@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        ({"squares": 0}, "squares must be at least 1"),
        ({"size": 4}, "size must be at least 8"),
        ({"squares": 2.5}, "must be an integer"),
        ({"size": True}, "must be an integer"),
        ({"squares": 64, "size": 32}, "cannot exceed"),
    ],
)
def test_checker_validation(kwargs, pattern):
    with pytest.raises(UsageError, match=pattern):
        checker_texture(**kwargs)


def test_checker_is_keyword_only():
    with pytest.raises(TypeError):
        checker_texture(4, 64)


@pytest.mark.parametrize(
    "fmt, suffix, mime", [("PNG", ".png", "image/png"), ("JPEG", ".jpg", "image/jpeg")]
)
def test_png_and_jpeg_bytes_are_kept(tmp_path, fmt, suffix, mime):
    data = _encoded(fmt)
    path = tmp_path / f"t{suffix}"
    path.write_bytes(data)
    tex = load_texture(path)
    assert tex.data == data
    assert (tex.mime, tex.suffix, tex.width, tex.height) == (mime, suffix, 16, 8)


def test_other_formats_become_png(tmp_path):
    path = tmp_path / "t.bmp"
    path.write_bytes(_encoded("BMP"))
    tex = load_texture(path)
    assert (tex.mime, tex.suffix, tex.width, tex.height) == ("image/png", ".png", 16, 8)
    with Image.open(io.BytesIO(tex.data)) as image:
        assert image.format == "PNG"
        np.testing.assert_array_equal(np.asarray(image), np.asarray(_image()))


def _bad(tmp_path, name, data):
    path = tmp_path / name
    if data is not None:
        path.write_bytes(data)
    return path


@pytest.mark.parametrize(
    "name, data, pattern",
    [
        ("missing.png", None, "texture file not found"),
        ("empty.png", b"", "empty texture file"),
        ("text.png", b"this is not an image\n", "not a readable image"),
        ("garbage.jpg", bytes(range(256)) * 4, "not a readable image"),
        ("truncated.png", "TRUNC", "not a readable image"),
    ],
)
def test_bad_textures(tmp_path, name, data, pattern):
    if data == "TRUNC":
        data = _encoded("PNG")[:60]
    path = _bad(tmp_path, name, data)
    with pytest.raises(InputError, match=pattern) as info:
        load_texture(path)
    message = str(info.value)
    assert "\n" not in message and str(tmp_path) not in message


def test_directory_texture(tmp_path):
    with pytest.raises(InputError, match="directory"):
        load_texture(tmp_path)
