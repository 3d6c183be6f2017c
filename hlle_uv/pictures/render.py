"""Software rendering: textured, shaded previews of the surface.

hlle-uv draws its pictures with numpy and Pillow only.  Real rendering
libraries were considered and rejected for the runtime: the ones on PyPI
that rasterize with OpenGL (moderngl, pyrender, vispy, Open3D) need a GL
driver -- EGL or OSMesa system libraries, or a display -- which a plain
``pip install`` on a headless CI machine without a GPU does not have; the
CPU path tracers (Mitsuba 3) are large, slow to warm up for a preview and
would add a heavy dependency for one picture.  The rasterizer
(:mod:`hlle_uv.pictures.screen`, which also states the screen convention)
is about 200 lines, needs nothing beyond numpy, and renders a million
triangles at 1024 x 1024 on the CPU (timings: docs/benchmarks.md).
"""

from __future__ import annotations

import io as _io
import logging

import numpy as np
from PIL import Image

from hlle_uv.errors import UsageError, shown
from hlle_uv.formats.atomic import write_bytes
from hlle_uv.metrics.distortion import corner_uv
from hlle_uv.pictures.screen import barycentric, rasterize

log = logging.getLogger("hlle_uv")

#: Named views: (azimuth, elevation) in degrees in the view frame (see
#: :func:`view_frame`).  Azimuth turns right around "up", elevation tilts
#: the camera up.
VIEWS = {
    "three-quarter": (35.0, 25.0),
    "front": (0.0, 0.0),
    "back": (180.0, 0.0),
    "left": (-90.0, 0.0),
    "right": (90.0, 0.0),
    "top": (0.0, 90.0),
    "bottom": (0.0, -90.0),
}

#: Background of previews and plots (RGB).
BACKGROUND = (246, 246, 244)

# Vertical field of view of the preview camera: mild perspective, so depth
# reads without distorting the texture much.
_FOV_DEGREES = 30.0


# ------------------------------------------------------------------ texture


def texture_array(texture, *, max_side=None):
    """A texture as an RGB float image, at most ``max_side`` pixels a side.

    Parameters
    ----------
    texture : hlle_uv.formats.texture.Texture, PIL.Image.Image, (h, w, 3|4) array or None
        ``None`` gives the default 8 x 8 checker at 1024 px.
    max_side : int, optional
        A larger texture is reduced (box filter, aspect kept) to the
        resolution the picture can show: a picture of ``s`` pixels never
        needs a float copy of 16,384² texels (3 GB), and JPEGs decode at
        that resolution directly.

    Returns
    -------
    (h, w, 3) float32
        Values in ``[0, 255]``; row 0 is the top of the image (v = 1).

    Raises
    ------
    UsageError
        An array of the wrong shape or an unsupported type.
    InputError
        Encoded bytes above hlle_uv.formats.texture.MAX_TEXTURE_PIXELS.
    """
    if texture is None:
        from hlle_uv.formats.texture import checker_texture

        texture = checker_texture()
    if isinstance(texture, np.ndarray):
        arr = np.asarray(texture)
        if arr.ndim == 2:
            arr = np.repeat(arr[:, :, None], 3, axis=2)
        if arr.ndim != 3 or arr.shape[2] not in (3, 4):
            raise UsageError(f"texture array must have shape (h, w, 3) or (h, w, 4), got {arr.shape}")
        if max_side is not None and max(arr.shape[:2]) > max_side:
            step = -(-max(arr.shape[:2]) // int(max_side))
            arr = arr[::step, ::step]
        return arr[:, :, :3].astype(np.float32)
    if not isinstance(texture, Image.Image):
        data = getattr(texture, "data", None)
        if data is None:
            raise UsageError(f"unsupported texture type {type(texture).__name__}")
        from hlle_uv.formats.texture import open_image

        texture = open_image(data)
    if max_side is not None and max(texture.size) > max_side:
        factor = -(-max(texture.size) // int(max_side))
        if texture.format == "JPEG":
            # Decoded at 1/2, 1/4 or 1/8 scale by the JPEG decoder itself.
            texture.draft("RGB", (texture.width // factor, texture.height // factor))
            factor = -(-max(texture.size) // int(max_side))
        if factor > 1:
            if texture.mode not in ("RGB", "RGBA", "L", "LA"):
                texture = texture.convert("RGB")
            # reduce() in the image's own mode: convert() of a decoded RGB
            # image would first copy all of it.
            texture = texture.reduce(factor)
        log.debug("texture sampled at %d x %d pixels for a picture of %d", *texture.size, max_side)
    return np.asarray(texture.convert("RGB"), dtype=np.float32)


def sample_bilinear(image, uv):
    """Bilinear texture lookup with repeat wrapping (the OBJ/GL default).

    Parameters
    ----------
    image : (h, w, 3) float
        Row 0 at v = 1, as :func:`texture_array` returns.
    uv : (k, 2) float

    Returns
    -------
    (k, 3) float32
    """
    h, w = image.shape[:2]
    # Texel (i, j) has its centre at u = (j + 0.5)/w, v = 1 - (i + 0.5)/h.
    x = np.asarray(uv[:, 0], dtype=np.float64) * w - 0.5
    y = (1.0 - np.asarray(uv[:, 1], dtype=np.float64)) * h - 0.5
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = (x - x0).astype(np.float32)[:, None]
    fy = (y - y0).astype(np.float32)[:, None]
    x0 = x0.astype(np.int64)
    y0 = y0.astype(np.int64)
    xa, xb = x0 % w, (x0 + 1) % w
    ya, yb = y0 % h, (y0 + 1) % h
    top = image[ya, xa] * (1 - fx) + image[ya, xb] * fx
    bottom = image[yb, xa] * (1 - fx) + image[yb, xb] * fx
    return top * (1 - fy) + bottom * fy


# ------------------------------------------------------------------- camera


def view_frame(vertices, faces, *, frame="auto"):
    """Right, up and front directions the named views are taken in.

    Scans come in any orientation, so by default the frame follows the
    surface: "front" looks at the side the area-weighted mean normal points
    to, and "up" is the model's +y axis made perpendicular to it (+z when
    +y is within 30 degrees of the front direction).  A surface whose
    normals cancel (a roll, a nearly closed shape) falls back to the model
    frame.  ``frame="model"`` always uses the model frame: front = +z,
    up = +y.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    frame : {"auto", "model"}

    Returns
    -------
    (3, 3) float64
        Rows: right, up, front (unit, right-handed).
    """
    if frame not in ("auto", "model"):
        raise UsageError(f"frame must be 'auto' or 'model', not {shown(frame)}")
    front = np.array([0.0, 0.0, 1.0])
    if frame == "auto" and len(faces):
        p = np.asarray(vertices, dtype=np.float64)[faces]
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        total = n.sum(axis=0)
        # |sum of area vectors| / sum of areas: 1 for a flat sheet.
        if np.linalg.norm(total) > 0.25 * np.linalg.norm(n, axis=1).sum():
            front = total / np.linalg.norm(total)
    up = np.array([0.0, 1.0, 0.0])
    if abs(up @ front) > np.cos(np.deg2rad(30.0)):
        up = np.array([0.0, 0.0, 1.0]) if front[1] < 0 else np.array([0.0, 0.0, -1.0])
    up = up - (up @ front) * front
    up /= np.linalg.norm(up)
    right = np.cross(up, front)
    return np.stack([right, up, front])


def parse_view(view):
    """``(azimuth, elevation)`` in degrees of a view name, ``"AZ,EL"`` or pair.

    Raises
    ------
    UsageError
        A string that is neither a name of :data:`VIEWS` nor two numbers.
    """
    if isinstance(view, str):
        if view in VIEWS:
            return VIEWS[view]
        try:
            az, el = (float(s) for s in view.split(","))
        except ValueError:
            raise UsageError(
                f"unknown view {shown(view)} (expected {', '.join(VIEWS)} or 'AZIMUTH,ELEVATION')"
            ) from None
        return az, el
    az, el = view
    return float(az), float(el)


def camera(vertices, faces, *, view="three-quarter", frame="auto"):
    """World-to-camera rotation and camera position framing the mesh.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    view : str or (azimuth, elevation)
        A name of :data:`VIEWS` or degrees in the view frame.
    frame : {"auto", "model"}
        See :func:`view_frame`.

    Returns
    -------
    rotation : (3, 3) float64
        Rows: camera right, up, and forward (the viewing direction).
    eye : (3,) float64
    focal : float
        Focal length in units of the half image height.
    """
    az, el = np.deg2rad(parse_view(view))
    right, up, front = view_frame(vertices, faces, frame=frame)
    # Direction from the target to the eye.
    back = np.cos(el) * (np.cos(az) * front + np.sin(az) * right) + np.sin(el) * up
    forward = -back
    # Looking straight down or up: "up" on screen becomes the front axis.
    ref = up if abs(np.sin(el)) < 0.999 else (-front if el > 0 else front)
    cam_right = np.cross(forward, ref)
    cam_right /= np.linalg.norm(cam_right)
    cam_up = np.cross(cam_right, forward)
    # A mask, not np.unique: no sort of every corner's index.
    used = np.zeros(len(vertices), dtype=bool)
    used[np.asarray(faces).reshape(-1)] = True
    if not used.any():
        used[:] = True
    pts = np.asarray(vertices, dtype=np.float64)[used]
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    radius = max(float(np.linalg.norm(pts - centre, axis=1).max()), 1e-12)
    half = np.deg2rad(_FOV_DEGREES) / 2.0
    rotation = np.stack([cam_right, cam_up, forward])
    # Fit the projected extent, not the bounding sphere, so the mesh fills
    # the picture: distance for the sphere first, then zoom to the extent.
    dist = radius / np.sin(half)
    eye = centre - forward * dist
    cam = (pts - eye) @ rotation.T
    extent = np.max(np.abs(cam[:, :2]) / cam[:, 2:3])
    focal = 0.92 / max(float(extent), 1e-12)
    return rotation, eye, focal


# ------------------------------------------------------------------ preview


def moderate_scale(vertices):
    """``vertices`` times a power of two when their magnitude would make
    squares and cross products overflow or underflow (beyond 1e±150), so a
    picture of a mesh in any units is drawn; as they are otherwise.  The
    pictures do not depend on the mesh's scale."""
    if len(vertices) == 0:
        return vertices
    largest = max(float(vertices.max()), -float(vertices.min()))
    if 1e-150 < largest < 1e150 or largest == 0 or not np.isfinite(largest):
        return vertices
    return np.ldexp(vertices, -int(np.frexp(largest)[1]))


def preview(vertices, faces, uv, texture=None, *, view="three-quarter", size=1024,
            frame="auto", supersample="auto", background=BACKGROUND):
    """Shaded rendering of the textured surface.

    A perspective camera (30 degree field of view) frames the mesh from
    ``view``; a z-buffer resolves visibility; two-sided Lambert shading of
    interpolated vertex normals under one light from the upper left plus
    ambient; the texture is sampled bilinearly with perspective-correct
    UVs.  Back faces (open surfaces show both sides) are textured too, a
    little darker.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    uv : (n, 2) float or (m, 3, 2) float
        Per-vertex or per-corner UVs.
    texture : Texture, PIL.Image.Image, (h, w, 3) array or None
        ``None``: the default checker.
    view : str or (azimuth, elevation)
        ``"three-quarter"`` (default), ``"front"``, ``"back"``, ``"left"``,
        ``"right"``, ``"top"``, ``"bottom"`` or ``"AZ,EL"`` in degrees.
    size : int
        Width and height in pixels.
    frame : {"auto", "model"}
        How the view names are oriented (:func:`view_frame`).
    supersample : int or "auto"
        Render at this many times the size and downsample (anti-aliasing);
        ``"auto"`` is 2 for pictures up to 600 x 600 pixels and 1 above
        (per-pixel work dominates, and at 1024 px aliasing is slight).
    background : (3,) int

    Returns
    -------
    PIL.Image.Image
        RGB, ``size x size``.
    """
    vertices = moderate_scale(np.asarray(vertices, dtype=np.float64))
    faces = np.asarray(faces, dtype=np.int64)
    size = int(size)
    if size < 16:
        raise UsageError(f"preview size must be at least 16, not {size}")
    tuv = corner_uv(faces, uv)
    ss = (2 if size <= 600 else 1) if supersample == "auto" else int(supersample)
    res = size * max(ss, 1)
    # The surface fills at most the picture; texels twice as fine as its
    # pixels leave bilinear sampling nothing to miss.
    image_tex = texture_array(texture, max_side=2 * res)

    rotation, eye, screen, inv_z = _projection(vertices, faces, view, frame, res)
    # 1/z is affine in screen space; the nearest surface has the largest.
    face_at = rasterize(screen, -inv_z[faces], res, res)

    out = np.empty((res, res, 3), dtype=np.float32)
    out[:] = np.asarray(background, dtype=np.float32)
    rows, cols = np.nonzero(face_at >= 0)
    if len(rows):
        _shade(out, rows, cols, face_at, screen, inv_z, vertices, faces, tuv, image_tex, eye,
               rotation)
    np.rint(out, out=out)
    np.clip(out, 0, 255, out=out)
    pixels = out.astype(np.uint8)
    del out
    img = Image.fromarray(pixels, mode="RGB")
    if ss > 1:
        img = img.reduce(ss)
    return img


def _projection(vertices, faces, view, frame, res):
    """The perspective camera of :func:`preview` and the mesh on its screen.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    view, frame
        As for :func:`camera`.
    res : int
        Side of the screen in pixels.

    Returns
    -------
    rotation : (3, 3) float64
    eye : (3,) float64
        As :func:`camera` returns them.
    screen : (m, 3, 2) float64
        Corner positions in pixels (:mod:`hlle_uv.pictures.screen`).
    inv_z : (n,) float64
        One over each vertex's depth in front of the camera.
    """
    rotation, eye, focal = camera(vertices, faces, view=view, frame=frame)
    cam = (vertices - eye) @ rotation.T
    z = np.maximum(cam[:, 2], 1e-9)
    f = focal * res / 2.0
    sx = res / 2.0 + f * cam[:, 0] / z
    sy = res / 2.0 - f * cam[:, 1] / z
    screen = np.stack([sx, sy], axis=1)[faces]
    inv_z = 1.0 / z
    return rotation, eye, screen, inv_z


def _shade(out, rows, cols, face_at, screen, inv_z, vertices, faces, tuv, image_tex, eye,
           rotation):
    """Write the colours of the covered pixels ``rows, cols`` of :func:`preview` into ``out``.

    Parameters
    ----------
    out : (res, res, 3) float32
        Written in place at the covered pixels.
    rows, cols : (k,) int
    face_at : (res, res) int64
        :func:`hlle_uv.pictures.screen.rasterize` of the mesh.
    screen, inv_z, rotation, eye
        As :func:`_projection` returns them.
    vertices, faces, tuv, image_tex
        The mesh, its corner UVs and the texture (:func:`texture_array`).
    """
    p = vertices[faces]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    vn = np.zeros_like(vertices)
    for corner in range(3):
        np.add.at(vn, faces[:, corner], fn)
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
    light = np.array([-0.45, 0.55, -1.0])  # camera space, from upper left
    light /= np.linalg.norm(light)
    # Covered pixels a block at a time: each carries some 200 bytes of
    # weights, normals and colours, gigabytes for a large picture.
    for first in range(0, len(rows), _PIXELS_PER_BLOCK):
        r = rows[first:first + _PIXELS_PER_BLOCK]
        c = cols[first:first + _PIXELS_PER_BLOCK]
        out[r, c] = _shaded_pixels(r, c, face_at[r, c], screen, inv_z, faces, tuv,
                                   image_tex, p, fn, vn, eye, rotation, light)


#: Covered pixels shaded per block by :func:`preview`.
_PIXELS_PER_BLOCK = 1 << 20


def _shaded_pixels(rows, cols, fpix, screen, inv_z, faces, tuv, image_tex, p, fn, vn, eye,
                   rotation, light):
    """Colours of the pixels ``rows, cols`` showing faces ``fpix`` in :func:`preview`."""
    w = barycentric(screen, fpix, rows, cols)
    # Perspective-correct weights: screen weights times 1/z, renormalised.
    w = w * inv_z[faces[fpix]]
    w /= w.sum(axis=1, keepdims=True)
    uvp = np.einsum("kc,kcd->kd", w, tuv[fpix])
    color = sample_bilinear(image_tex, uvp)
    normal = np.einsum("kc,kcd->kd", w, vn[faces[fpix]]) @ rotation.T
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    # Two-sided: a face whose normal points away from the eye is seen
    # from behind; shade it with the flipped normal.
    centroid = p[fpix].mean(axis=1)
    toward = np.einsum("kd,kd->k", eye - centroid, fn[fpix])
    back = toward < 0
    normal[back] *= -1.0
    lambert = np.clip(normal @ light, 0.0, 1.0)
    shade = 0.28 + 0.72 * lambert
    shade[back] *= 0.8
    return color * shade[:, None].astype(np.float32)


# ------------------------------------------------------------------ writing


def save_png(image, path):
    """Write a PIL image as PNG atomically (temp file + ``os.replace``).

    Parameters
    ----------
    image : PIL.Image.Image
    path : str or os.PathLike

    Raises
    ------
    InputError
        The file cannot be written (the message names the path).
    """
    return write_bytes(path, png_bytes(image))


def png_bytes(image):
    """A PIL image encoded as PNG, with fixed settings (the same pixels give the same bytes)."""
    buffer = _io.BytesIO()
    image.save(buffer, format="PNG", optimize=False, compress_level=6)
    return buffer.getvalue()
