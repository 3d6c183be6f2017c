"""Texture images: loading a user's image, or drawing a checker.

Pillow only.  A :class:`Texture` carries encoded bytes ready to embed in a
GLB or to write beside an OBJ.
"""

from __future__ import annotations

import io
import threading
import warnings
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from hlle_uv.errors import InputError, UsageError, shown

#: The largest texture hlle-uv embeds or draws, per side and in all: what
#: glTF viewers commonly support.  Pillow's own decompression-bomb limit
#: (89M pixels, an error above twice that) would refuse a 16,384-pixel
#: checker and warn on stderr for a 12,000-pixel photograph; this budget
#: replaces it, checked from the file's header before anything is decoded.
#: Pictures (UV plot, preview) sample the texture at their own resolution,
#: never from a full-size copy (see hlle_uv.pictures.render.texture_array).
MAX_TEXTURE_SIDE = 16_384
MAX_TEXTURE_PIXELS = MAX_TEXTURE_SIDE * MAX_TEXTURE_SIDE

_PILLOW_LIMIT = threading.Lock()

# glTF 2.0 core only allows these two; anything else is converted to PNG.
_KEEP = {"PNG": ("image/png", ".png"), "JPEG": ("image/jpeg", ".jpg")}


@dataclass(frozen=True)
class Texture:
    """An encoded image.

    Attributes
    ----------
    data : bytes
        The encoded file (PNG or JPEG).
    mime : str
        ``'image/png'`` or ``'image/jpeg'``.
    suffix : str
        ``'.png'`` or ``'.jpg'``.
    width, height : int
        Size in pixels.
    """

    data: bytes
    mime: str
    suffix: str
    width: int
    height: int

    @property
    def aspect(self) -> float:
        """Width over height: what :func:`hlle_uv.unwrap`'s ``aspect`` takes
        for texels that are square on the surface."""
        return self.width / self.height


@contextmanager
def _budgeted():
    """Pillow without its decompression-bomb check and warnings: the budget
    above is checked instead (:func:`open_image`)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", Image.DecompressionBombWarning)
        yield


def open_image(data) -> Image.Image:
    """``Image.open`` of encoded bytes, refused above MAX_TEXTURE_PIXELS.

    Only the header is read; the pixels are decoded on first use.

    Raises
    ------
    InputError
        The image is larger than the budget, or not an image Pillow opens.
    """
    with _PILLOW_LIMIT, _budgeted():
        # Pillow reads its limit at open time from a module global.
        limit, Image.MAX_IMAGE_PIXELS = Image.MAX_IMAGE_PIXELS, None
        try:
            image = Image.open(io.BytesIO(data))
        finally:
            Image.MAX_IMAGE_PIXELS = limit
    width, height = image.size
    if max(width, height) > MAX_TEXTURE_SIDE or width * height > MAX_TEXTURE_PIXELS:
        image.close()
        raise InputError(f"texture is {width:,} x {height:,} pixels, above hlle-uv's budget of "
                         f"{MAX_TEXTURE_SIDE:,} x {MAX_TEXTURE_SIDE:,}")
    return image


def _png(image: Image.Image) -> bytes:
    buffer = io.BytesIO()
    # Fixed settings and no metadata: identical pixels give identical bytes.
    image.save(buffer, format="PNG", optimize=False, compress_level=6)
    return buffer.getvalue()


def load_texture(path) -> Texture:
    """Read an image for texturing.

    PNG and JPEG files are kept byte for byte; any other format Pillow reads
    is converted to PNG.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    Texture

    Raises
    ------
    InputError
        Missing, not a regular file, unreadable, truncated or non-image
        file, or one above
        MAX_TEXTURE_PIXELS (one line, no path).
    """
    from hlle_uv.app.files import read_input_file

    # A FIFO would block the read and a device never end; the size is
    # bounded before anything is read.
    data = read_input_file(Path(path), "texture")
    if not data:
        raise InputError("empty texture file")
    return texture_from_bytes(data)


def texture_from_bytes(data) -> Texture:
    """An encoded image (a file's bytes, or an image embedded in a GLB) as a Texture.

    PNG and JPEG are kept byte for byte; any other format Pillow reads is
    converted to PNG.

    Raises
    ------
    InputError
        Not a readable image (one line).
    """
    data = bytes(data)
    if not data:
        raise InputError("empty texture file")
    try:
        with open_image(data) as probe:
            fmt = probe.format
            probe.verify()
        # verify() checks structure only; decoding catches truncated data.
        with open_image(data) as image, _budgeted():
            image.load()
            width, height = image.size
            if fmt not in _KEEP:
                mode = "RGBA" if ("A" in image.getbands() or "transparency" in image.info) else "RGB"
                data = _png(image.convert(mode))
    except InputError:
        raise
    except Exception as exc:
        if isinstance(exc, Image.UnidentifiedImageError):
            reason = "unknown image format; PNG or JPEG expected"
        else:
            text = str(exc).strip().splitlines()
            reason = text[0][:120] if text else type(exc).__name__
        raise InputError(f"not a readable image ({reason})") from exc
    mime, suffix = _KEEP.get(fmt, _KEEP["PNG"])
    return Texture(data=data, mime=mime, suffix=suffix, width=width, height=height)


def checker_options(*, squares, size):
    """The checker's options, checked: ``(squares, size)`` as ints.

    Raises
    ------
    UsageError
        As :func:`checker_texture`.
    """
    for name, value, low in (("squares", squares, 1), ("size", size, 8)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise UsageError(f"{name} must be an integer, got {shown(value)}")
        if value < low:
            raise UsageError(f"{name} must be at least {low}, got {value}")
    if size > MAX_TEXTURE_SIDE:
        raise UsageError(f"size must be at most {MAX_TEXTURE_SIDE}, got {size}")
    if squares > size:
        raise UsageError(f"squares ({squares}) cannot exceed size ({size})")
    return int(squares), int(size)


def checker_texture(*, squares: int = 8, size: int = 1024) -> Texture:
    """A two-colour checker with a faint colour gradient, as PNG.

    Light grey and dark blue squares; red grows along u and green along v,
    so a mirrored or rotated layout is visible.  The square at the texture
    origin (u = 0, v = 0, bottom-left) is dark.

    Parameters
    ----------
    squares : int
        Squares per side, at least 1.
    size : int
        Image width and height in pixels, at least 8.

    Returns
    -------
    Texture
        Deterministic PNG bytes.

    Raises
    ------
    UsageError
        ``squares`` < 1, ``size`` < 8 or above MAX_TEXTURE_SIDE, or more
        squares than pixels.
    """
    squares, size = checker_options(squares=squares, size=size)
    # Row 0 is the top of the image, i.e. v = 1.
    u = (np.arange(size) + 0.5) / size
    v = 1.0 - u
    cell_u = np.minimum((u * squares).astype(int), squares - 1)
    cell_v = np.minimum((v * squares).astype(int), squares - 1)
    even_u = (cell_u % 2 == 0)[None, :]
    even_v = (cell_v % 2 == 0)[:, None]
    light_rgb = np.array([225.0, 225.0, 220.0])
    dark_rgb = np.array([40.0, 62.0, 120.0])
    # Red varies along u only and green along v only: each channel is one of
    # two precomputed rows (or columns), picked by the square's colour,
    # with no float images of 24 MB.
    def channel(shade):
        return np.clip(np.rint(shade), 0, 255).astype(np.uint8)

    red = (channel(dark_rgb[0] + 30.0 * (u - 0.5))[None, :],
           channel(light_rgb[0] + 30.0 * (u - 0.5))[None, :])
    green = (channel(dark_rgb[1] + 30.0 * (v - 0.5))[:, None],
             channel(light_rgb[1] + 30.0 * (v - 0.5))[:, None])
    blue = (channel(dark_rgb[2]), channel(light_rgb[2]))
    # Drawn in bands of rows into the image Pillow encodes: a whole-size
    # pixel array beside Pillow's own copy would double the 1 GB of a
    # 16,384-pixel checker.
    image = Image.new("RGB", (size, size))
    band = max(1, (1 << 22) // size)
    for top in range(0, size, band):
        rows = slice(top, min(top + band, size))
        # Dark where the square's row and column have the same parity.
        dark = even_v[rows] == even_u
        pixels = np.empty(dark.shape + (3,), dtype=np.uint8)
        pixels[..., 0] = np.where(dark, *red)
        pixels[..., 1] = np.where(dark, green[0][rows], green[1][rows])
        pixels[..., 2] = np.where(dark, *blue)
        image.paste(Image.fromarray(pixels, mode="RGB"), (0, top))
    data = _png(image)
    return Texture(data=data, mime="image/png", suffix=".png", width=size, height=size)
