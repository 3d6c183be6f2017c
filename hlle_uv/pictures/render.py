"""Software rendering: a vectorized triangle rasterizer and textured previews.

hlle-uv draws its pictures with numpy and Pillow only.  Real rendering
libraries were considered and rejected for the runtime: the ones on PyPI
that rasterize with OpenGL (moderngl, pyrender, vispy, Open3D) need a GL
driver -- EGL or OSMesa system libraries, or a display -- which a plain
``pip install`` on a headless CI machine without a GPU does not have; the
CPU path tracers (Mitsuba 3) are large, slow to warm up for a preview and
would add a heavy dependency for one picture.  The rasterizer below is
about 200 lines, needs nothing beyond numpy, and renders a million
triangles at 1024 x 1024 on the CPU (timings: docs/benchmarks.md).

Screen convention
-----------------
Pixel ``(row r, column c)`` covers ``[c, c+1) x [r, r+1)`` in screen
coordinates, x to the right and y **down**; its centre is
``(c + 0.5, r + 0.5)``.  A triangle covers a pixel when the centre lies
inside it or on its edges (shared edges are covered by both triangles and
the depth test or the draw order decides), so a tessellation leaves no
cracks however small its triangles are.
"""

from __future__ import annotations

import io as _io
import logging

import numpy as np
from PIL import Image

from hlle_uv.formats.atomic import write_bytes
from hlle_uv.errors import UsageError, shown

log = logging.getLogger("hlle_uv")

#: Candidate (triangle, pixel) pairs per block; bounds the peak memory at
#: roughly 100 bytes per candidate.
_CANDIDATES_PER_CHUNK = 1 << 21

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


# --------------------------------------------------------------- rasterizer


def rasterize(screen, depth, width, height):
    """Visible triangle per pixel, with a z-buffer.

    Parameters
    ----------
    screen : (m, 3, 2) float
        Corner positions in pixels (x right, y down; see the module
        docstring).
    depth : (m, 3) float or None
        Per-corner depth, interpolated linearly in screen space; the
        smallest wins.  ``None`` draws in order instead: where triangles
        overlap, the one with the larger index is kept (painter's order).
    width, height : int

    Returns
    -------
    face : (height, width) int64
        Index of the triangle seen at each pixel, ``-1`` where none is.
    """
    screen = np.asarray(screen, dtype=np.float64)
    m = len(screen)
    face = np.full(width * height, -1, dtype=np.int64)
    if m == 0:
        return face.reshape(height, width)
    x, y = screen[:, :, 0], screen[:, :, 1]
    # Edge functions w_k(p) = a_k px + b_k py + c_k, normalised by twice the
    # signed area so that w_k is the barycentric weight of corner k: the
    # weights of a pixel are then a few multiply-adds, whatever the
    # triangle's orientation.
    a0, b0, c0, a1, b1, c1 = _edge_coefficients(screen)
    ok = np.all(np.isfinite(screen), axis=(1, 2)) & ((a0 != 0) | (b0 != 0) | (a1 != 0) | (b1 != 0))

    # Pixel columns whose centre c + 0.5 lies in [xmin, xmax].
    col0 = np.ceil(x.min(axis=1) - 0.5)
    col1 = np.floor(x.max(axis=1) - 0.5)
    row0 = np.ceil(y.min(axis=1) - 0.5)
    row1 = np.floor(y.max(axis=1) - 0.5)
    ok &= (col1 >= 0) & (col0 <= width - 1) & (row1 >= 0) & (row0 <= height - 1)
    col0 = np.clip(col0, 0, width - 1)
    col1 = np.clip(col1, 0, width - 1)
    row0 = np.clip(row0, 0, height - 1)
    row1 = np.clip(row1, 0, height - 1)
    nx = np.where(ok, col1 - col0 + 1, 0).astype(np.int64)
    ny = np.where(ok, row1 - row0 + 1, 0).astype(np.int64)
    nx[nx < 0] = 0
    ny[ny < 0] = 0
    count = nx * ny

    if depth is not None:
        depth = np.asarray(depth, dtype=np.float64)
        d0, d1, d2 = depth[:, 0], depth[:, 1], depth[:, 2]
        # Depth is a plane in screen space too: d = w0 d0 + w1 d1 + w2 d2.
        da = a0 * (d0 - d2) + a1 * (d1 - d2)
        db = b0 * (d0 - d2) + b1 * (d1 - d2)
        dc = c0 * (d0 - d2) + c1 * (d1 - d2) + d2
        zbuf = np.full(width * height, np.inf)

    # Blocks of whole triangles with a bounded number of candidate pixels
    # (one huge triangle may form a block of its own).
    ends = np.cumsum(count)
    lo = 0
    while lo < m:
        base = ends[lo - 1] if lo else 0
        hi = int(np.searchsorted(ends, base + _CANDIDATES_PER_CHUNK, side="right"))
        hi = max(hi, lo + 1)
        ids = np.arange(lo, hi)
        lo = hi
        k = count[ids]
        ids = ids[k > 0]
        k = k[k > 0]
        if len(ids) == 0:
            continue
        tri = np.repeat(ids, k)
        local = np.arange(len(tri)) - np.repeat(np.cumsum(k) - k, k)
        cx = col0[tri] + local % nx[tri]
        cy = row0[tri] + local // nx[tri]
        px = cx + 0.5
        py = cy + 0.5
        w0 = a0[tri] * px + b0[tri] * py + c0[tri]
        w1 = a1[tri] * px + b1[tri] * py + c1[tri]
        # A little slack keeps centres exactly on a shared edge inside both.
        eps = -1e-9
        inside = (w0 >= eps) & (w1 >= eps) & (1.0 - w0 - w1 >= eps)
        tri = tri[inside]
        pix = (cy[inside] * width + cx[inside]).astype(np.int64)
        if depth is None:
            # Fancy assignment keeps the last write: larger indices win.
            face[pix] = tri
            continue
        z = da[tri] * px[inside] + db[tri] * py[inside] + dc[tri]
        np.minimum.at(zbuf, pix, z)
        # zbuf only decreases, so a candidate that ties the current minimum
        # is correct now and is overwritten if a later block comes closer.
        win = z <= zbuf[pix]
        face[pix[win]] = tri[win]
    return face.reshape(height, width)


def _edge_coefficients(screen):
    """Per-triangle barycentric planes: w_k(x, y) = a_k x + b_k y + c_k.

    Parameters
    ----------
    screen : (m, 3, 2) float

    Returns
    -------
    (6, m) float64
        ``a0, b0, c0, a1, b1, c1`` (``w2 = 1 - w0 - w1``); zero for
        degenerate triangles.
    """
    x, y = screen[:, :, 0], screen[:, :, 1]
    x0, x1, x2 = x[:, 0], x[:, 1], x[:, 2]
    y0, y1, y2 = y[:, 0], y[:, 1], y[:, 2]
    area2 = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    ok = np.isfinite(area2) & (np.abs(area2) > 1e-12)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(ok, 1.0 / area2, 0.0)
    return np.stack([(y1 - y2) * inv, (x2 - x1) * inv, (x1 * y2 - x2 * y1) * inv,
                     (y2 - y0) * inv, (x0 - x2) * inv, (x2 * y0 - x0 * y2) * inv])


def barycentric(screen, face, rows, cols):
    """Screen-space barycentric weights of pixel centres in their triangle.

    Parameters
    ----------
    screen : (m, 3, 2) float
        As for :func:`rasterize`.
    face : (k,) int
        Triangle of each pixel.
    rows, cols : (k,) int
        The pixels.

    Returns
    -------
    (k, 3) float64
        Weights summing to one (clipped to ``[0, 1]``: a centre on a shared
        edge may lie a rounding error outside).
    """
    coef = _edge_coefficients(np.asarray(screen, dtype=np.float64))[:, face]
    px = cols + 0.5
    py = rows + 0.5
    w = np.empty((len(face), 3))
    w[:, 0] = coef[0] * px + coef[1] * py + coef[2]
    w[:, 1] = coef[3] * px + coef[4] * py + coef[5]
    np.clip(w[:, :2], 0.0, 1.0, out=w[:, :2])
    w[:, 2] = np.maximum(1.0 - w[:, 0] - w[:, 1], 0.0)
    w /= w.sum(axis=1, keepdims=True)
    return w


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


def _parse_view(view):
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
    az, el = np.deg2rad(_parse_view(view))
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


def _corner_uv(faces, uv):
    from hlle_uv.metrics.distortion import _corner_uv as corner

    return corner(faces, uv)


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
    tuv = _corner_uv(faces, uv)
    ss = (2 if size <= 600 else 1) if supersample == "auto" else int(supersample)
    res = size * max(ss, 1)
    # The surface fills at most the picture; texels twice as fine as its
    # pixels leave bilinear sampling nothing to miss.
    image_tex = texture_array(texture, max_side=2 * res)

    rotation, eye, focal = camera(vertices, faces, view=view, frame=frame)
    cam = (vertices - eye) @ rotation.T
    z = np.maximum(cam[:, 2], 1e-9)
    f = focal * res / 2.0
    sx = res / 2.0 + f * cam[:, 0] / z
    sy = res / 2.0 - f * cam[:, 1] / z
    screen = np.stack([sx, sy], axis=1)[faces]
    inv_z = 1.0 / z
    # 1/z is affine in screen space; the nearest surface has the largest.
    face_at = rasterize(screen, -inv_z[faces], res, res)

    out = np.empty((res, res, 3), dtype=np.float32)
    out[:] = np.asarray(background, dtype=np.float32)
    rows, cols = np.nonzero(face_at >= 0)
    if len(rows):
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
    np.rint(out, out=out)
    np.clip(out, 0, 255, out=out)
    pixels = out.astype(np.uint8)
    del out
    img = Image.fromarray(pixels, mode="RGB")
    if ss > 1:
        img = img.reduce(ss)
    return img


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
