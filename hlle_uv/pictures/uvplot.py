"""UV layout pictures: the map over its texture, flips, boundaries, distortion.

:func:`uv_plot` draws, in this order: the texture (faded outside the map,
full strength where triangles cover it) or, with ``color=``, each triangle
filled by a distortion measure; flipped triangles filled red; the
wireframe; boundary loops (and, for per-corner UVs, seams) thicker; a title
line with the mesh name and its key metrics; a colour bar for ``color=``.

It stays readable from a few hundred to a million triangles: the wireframe
is drawn only while edges are long enough on screen to be told apart
(otherwise the picture is the colour field alone), and flipped triangles
too small to see get a red dot as well.  Everything is vectorized numpy +
Pillow (see :mod:`hlle_uv.pictures.screen` for the rasterizer).
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from hlle_uv.errors import UsageError, shown
from hlle_uv.metrics.distortion import corner_uv, triangle_singular_values
from hlle_uv.pictures import render, strokes
from hlle_uv.pictures.screen import rasterize

#: Distortion measures ``color=`` accepts.
COLOR_MEASURES = ("stretch", "conformal", "area")

FLIP_RGB = np.array([225.0, 25.0, 25.0], dtype=np.float32)
_EMPTY_RGB = (232, 232, 228)  # the part of the canvas outside the unit square

# Colour maps as control points, linearly interpolated.  Sequential
# (viridis-like) for measures >= their ideal, diverging purple-white-green
# for log area; neither uses red, which is reserved for flips.
_SEQUENTIAL = np.array([
    [68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=np.float32)
_DIVERGING = np.array([
    [118, 42, 131], [175, 141, 195], [247, 247, 247], [127, 191, 123], [27, 120, 55]],
    dtype=np.float32)

# Plots up to 600 px with up to this many triangles are drawn at twice the
# resolution and downsampled, which anti-aliases the wireframe.
_SUPERSAMPLE_LIMIT = 200_000
# Above this share of flipped triangles, flips are blended, not opaque.
_MANY_FLIPS = 0.02


def colormap(values, *, diverging=False):
    """RGB colours of values in ``[0, 1]``.

    Parameters
    ----------
    values : (k,) float
    diverging : bool

    Returns
    -------
    (k, 3) float32
    """
    lut = _DIVERGING if diverging else _SEQUENTIAL
    t = np.clip(np.nan_to_num(np.asarray(values, dtype=np.float64), nan=0.0), 0.0, 1.0)
    x = t * (len(lut) - 1)
    i = np.minimum(x.astype(np.int64), len(lut) - 2)
    f = (x - i).astype(np.float32)[:, None]
    return lut[i] * (1 - f) + lut[i + 1] * f


def summary_metrics(singular, n_vertices):
    """The distortion fields of :func:`hlle_uv.metrics.distortion.distortion_metrics`
    from precomputed singular values, without the coverage fields.

    The UV plot needs the singular values for its colours anyway; computing
    the title's numbers from them saves a second pass over a million
    triangles.  The formulas and tolerances are those of
    :mod:`hlle_uv.metrics.distortion` (a test checks that both agree).

    Parameters
    ----------
    singular : tuple
        What :func:`hlle_uv.metrics.distortion.triangle_singular_values` returns.
    n_vertices : int

    Returns
    -------
    dict
        ``stretch_l2``, ``stretch_linf``, ``conformal``, ``area``,
        ``flipped``, ``degenerate``, ``n_vertices``, ``n_faces``.
    """
    from hlle_uv import tolerances

    s1, s2, _, area3d, area_uv = singular
    n_faces = len(s1)
    abs_uv = np.abs(area_uv)
    degenerate = abs_uv <= tolerances.DEGENERATE_UV_RELATIVE * (abs_uv.mean() if n_faces else 0.0)
    valid3d = area3d > tolerances.ZERO_AREA_RELATIVE * (area3d.mean() if n_faces else 0.0)
    degenerate &= valid3d
    good = valid3d & ~degenerate
    total_uv = abs_uv[valid3d].sum()
    scale = np.sqrt(area3d[valid3d].sum() / total_uv) if total_uv > 0 else 0.0
    out = {"stretch_l2": float("inf"), "stretch_linf": float("inf"), "conformal": float("inf"),
               "area": float("inf")}
    if not degenerate.any() and good.any():
        w = area3d[good]
        a, b = s1[good] * scale, s2[good] * scale
        out.update(stretch_l2=float(np.sqrt(np.sum(w * 0.5 * (1.0 / a**2 + 1.0 / b**2)) / w.sum())),
                   stretch_linf=float(np.max(1.0 / b)),
                   conformal=float(np.sum(w * (a / b)) / w.sum()),
                   area=float(np.sum(w * np.abs(np.log(a * b))) / w.sum()))
    out.update(flipped=int(np.count_nonzero(good & (area_uv < 0))),
               degenerate=int(np.count_nonzero(degenerate)), n_vertices=int(n_vertices),
               n_faces=int(n_faces))
    return out


def face_distortion(vertices, faces, uv, measure, *, singular=None):
    """Per-triangle distortion and the value range to colour it with.

    The UVs are scaled uniformly so that their total area equals the 3D
    area (as in :mod:`hlle_uv.metrics.distortion`).

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    uv : (n, 2) or (m, 3, 2) float
    singular : tuple, optional
        :func:`hlle_uv.metrics.distortion.triangle_singular_values` of the map, when
        already computed.
    measure : {"stretch", "conformal", "area"}
        ``stretch``: L2 stretch ``sqrt((1/s1^2 + 1/s2^2) / 2)``;
        ``conformal``: ``s1 / s2``; ``area``: ``log2(s1 s2)`` (0 is
        area-preserving, +1 twice the texture area).

    Returns
    -------
    values : (m,) float64
        ``nan`` where the measure is undefined (degenerate triangles).
    low, high : float
        Colour bar range (robust percentiles, symmetric for ``area``).
    label : str
    """
    if measure not in COLOR_MEASURES:
        raise UsageError(
            f"unknown colour measure {shown(measure)} (expected {', '.join(COLOR_MEASURES)})")
    if singular is None:
        singular = triangle_singular_values(vertices, faces, uv)
    s1, s2, _, area3d, area_uv = singular
    total_uv = np.abs(area_uv).sum()
    scale = np.sqrt(area3d.sum() / total_uv) if total_uv > 0 else 1.0
    s1, s2 = s1 * scale, s2 * scale
    with np.errstate(divide="ignore", invalid="ignore"):
        if measure == "stretch":
            values = np.sqrt(0.5 * (1.0 / s1**2 + 1.0 / s2**2))
            label = "L2 stretch"
        elif measure == "conformal":
            values = s1 / s2
            label = "conformal distortion s1/s2"
        else:
            values = np.log2(s1 * s2)
            label = "log2 area ratio (UV / 3D)"
    values = np.where(np.isfinite(values), values, np.nan)
    finite = values[np.isfinite(values)]
    if len(finite) == 0:
        return values, 0.0, 1.0, label
    if measure == "area":
        high = max(float(np.percentile(np.abs(finite), 98)), 0.05)
        return values, -high, high, label
    low = 1.0 if measure == "conformal" else float(np.percentile(finite, 2))
    high = max(float(np.percentile(finite, 98)), low + 0.05)
    return values, low, high, label


def _font(size):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow without FreeType: fixed bitmap font
        return ImageFont.load_default()


def plot_title(name, metrics):
    """The title line: mesh name and key metrics.

    Parameters
    ----------
    name : str
    metrics : dict
        As :func:`hlle_uv.metrics.distortion.distortion_metrics` returns.

    Returns
    -------
    str
    """
    n_faces = int(metrics.get("n_faces", 0))
    flipped = int(metrics.get("flipped", 0))
    share = 100.0 * flipped / n_faces if n_faces else 0.0

    def num(key):
        value = metrics.get(key)
        if value is None:
            return "n/a"
        value = float(value)
        return "inf" if not np.isfinite(value) else f"{value:.3f}"

    parts = [name, f"{n_faces:,} triangles", f"stretch L2 {num('stretch_l2')}",
             f"conformal {num('conformal')}", f"area {num('area')}",
             f"flipped {flipped:,} ({share:.2f}%)"]
    if "charts" in metrics:
        parts.insert(2, f"{int(metrics['charts'])} chart" + ("s" if int(metrics["charts"]) != 1 else ""))
    return "  \u00b7  ".join(parts)


def uv_plot(vertices, faces, uv, *, texture=None, color=None, title=None, name="mesh",
            metrics=None, size=1024, wireframe="auto"):
    """The UV layout over the texture, with flips, boundaries and distortion.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    uv : (n, 2) float or (m, 3, 2) float
        Per-vertex UVs, or per-corner UVs (maps with seams, other tools'
        output); seams are drawn like boundaries.
    texture : Texture, PIL.Image.Image, (h, w, 3) array or None
        Drawn under the layout in the unit square; ``None``: the default
        checker.
    color : {"stretch", "conformal", "area"} or None
        Fill triangles by this distortion measure (:func:`face_distortion`)
        instead of showing the texture, and add a colour bar.
    title : str or None
        The title line; ``None`` builds one from ``name`` and the metrics
        (:func:`plot_title`); ``""`` leaves the title out.
    name : str
        Mesh name for the default title.
    metrics : dict or None
        Metrics for the title (e.g. ``UnwrapResult.metrics``); computed
        when ``None`` and a default title is wanted.
    size : int
        Side of the square plot area in pixels (the title and colour bar
        add a few rows).
    wireframe : "auto", bool
        ``"auto"`` draws triangle edges only while the median edge is at
        least 6 pixels long (shorter edges would grey the picture out).

    Returns
    -------
    PIL.Image.Image
        RGB.
    """
    vertices = render.moderate_scale(np.asarray(vertices, dtype=np.float64))
    faces = np.asarray(faces, dtype=np.int64)
    size = int(size)
    if size < 64:
        raise UsageError(f"plot size must be at least 64, not {size}")
    tuv = corner_uv(faces, uv)
    if not np.all(np.isfinite(tuv)):
        raise UsageError("uv contains NaN or infinite values")
    m = len(faces)
    ss, res, lo, scale = _plot_domain(tuv, size)
    screen = _to_pixels(tuv, lo, scale, res)
    # One pass of singular values serves the colours and the title.
    need_sv = color is not None or (title is None and metrics is None)
    singular = triangle_singular_values(vertices, faces, tuv) if need_sv else None
    flipped = _flipped(tuv, singular)
    fid, covered = _painted_faces(screen, flipped, res)

    canvas, tex, tex_img, box = _texture_canvas(texture, res, lo, scale)
    rows, cols = np.nonzero(covered)
    fpix = fid[rows, cols]
    colorbar = None
    if color is not None:
        colorbar = _fill_measure(canvas, rows, cols, fpix, vertices, faces, tuv, color, singular)
    elif len(rows):
        _fill_texture(canvas, rows, cols, covered, tex, tex_img, box, lo, scale, res)
    many_flips = _paint_flips(canvas, rows, cols, fpix, flipped)
    flat = canvas.reshape(-1, 3)
    strokes.draw_wireframe(flat, screen, ss, res, wireframe)
    # Boundary loops (and seams) thicker, on top of everything.
    bseg = strokes.boundary_segments(faces, uv, tuv)
    strokes.draw_boundary(flat, _to_pixels(bseg, lo, scale, res), m, ss, res)
    _draw_flip_dots(flat, screen, flipped, many_flips, ss, res)
    np.rint(canvas, out=canvas)
    np.clip(canvas, 0, 255, out=canvas)
    img = Image.fromarray(canvas.astype(np.uint8), mode="RGB")
    del canvas, flat
    if ss > 1:
        img = img.reduce(ss)
    if title is None:
        title = plot_title(name, metrics if metrics is not None
                           else summary_metrics(singular, len(vertices)))
    return _decorate(img, title, colorbar)


def _plot_domain(tuv, size):
    """Supersampling, resolution and the square of UV space a plot shows.

    The unit square, grown to the map's bounding box when the map leaves
    it (other tools' maps need not be normalised), square, with a margin.

    Parameters
    ----------
    tuv : (m, 3, 2) float64
    size : int
        Side of the plot area in output pixels.

    Returns
    -------
    ss : int
        Pixels drawn per output pixel.
    res : int
        Pixels per side of the drawing, ``size * ss``.
    lo : (2,) float64
        UV at the lower-left corner of the drawing.
    scale : float
        Pixels per UV unit.
    """
    m = len(tuv)
    # Per-pixel work dominates small meshes: supersampling 1024 px would
    # cost four times as much for little gain, so only small plots get it.
    ss = 2 if (m <= _SUPERSAMPLE_LIMIT and size <= 600) else 1
    res = size * ss
    lo = np.minimum(tuv.reshape(-1, 2).min(axis=0) if m else 0.0, 0.0)
    hi = np.maximum(tuv.reshape(-1, 2).max(axis=0) if m else 1.0, 1.0)
    span = float((hi - lo).max())
    pad = 0.02 * span
    centre = 0.5 * (lo + hi)
    lo = centre - 0.5 * span - pad
    scale = res / (span + 2 * pad)
    return ss, res, lo, scale


def _to_pixels(p, lo, scale, res):
    """UV points ``p`` (..., 2) in pixels of the drawing (x right, y down), (..., 2)."""
    return np.stack([(p[..., 0] - lo[0]) * scale, res - (p[..., 1] - lo[1]) * scale], axis=-1)


def _flipped(tuv, singular):
    """Which triangles are flipped in UV, (m,) bool, from the singular values when given."""
    if singular is not None:
        area_uv = singular[4]
    else:
        d1 = tuv[:, 1] - tuv[:, 0]
        d2 = tuv[:, 2] - tuv[:, 0]
        area_uv = 0.5 * (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    # Same sign convention as the metrics: clockwise in UV is flipped.
    return area_uv < 0


def _painted_faces(screen, flipped, res):
    """The triangle drawn at each pixel, ``-1`` where none is, and where one is.

    Returns
    -------
    fid : (res, res) int64
    covered : (res, res) bool
    """
    # Painter's order: flipped triangles last, so they stay visible where
    # they fold under their neighbours.
    order = np.argsort(flipped, kind="stable")
    # Mapped back in place: at --size 8192 each pixel-sized int64 temporary
    # is 0.5 GB.
    fid = rasterize(screen[order], None, res, res)
    covered = fid >= 0
    fid[covered] = order[fid[covered]]
    return fid, covered


def _texture_canvas(texture, res, lo, scale):
    """The empty drawing: the texture in the unit square, faded.

    Returns
    -------
    canvas : (res, res, 3) float32
    tex : (h, w, 3) float32
        :func:`hlle_uv.pictures.render.texture_array` of ``texture``.
    tex_img : (r1 - r0, c1 - c0, 3) uint8
        The texture resized to the unit square's pixels.
    box : (r0, r1, c0, c1)
        The unit square's pixel rows and columns.
    """
    # The texture is shown at the plot's resolution (below it, for maps
    # inside the unit square): a larger copy only costs memory.
    tex = render.texture_array(texture, max_side=res)
    canvas = np.empty((res, res, 3), dtype=np.float32)
    canvas[:] = np.asarray(_EMPTY_RGB, dtype=np.float32)
    # Unit square: the texture, faded so that the covered part stands out.
    q0 = _to_pixels(np.array([0.0, 1.0]), lo, scale, res)
    q1 = _to_pixels(np.array([1.0, 0.0]), lo, scale, res)
    c0, r0 = np.floor(q0 + 0.5).astype(int)
    c1, r1 = np.floor(q1 + 0.5).astype(int)
    # Kept as bytes (a float copy is 0.8 GB at --size 8192); the products
    # are float32 all the same.
    tex_img = np.asarray(Image.fromarray(np.clip(tex, 0, 255).astype(np.uint8)).resize(
        (max(c1 - c0, 1), max(r1 - r0, 1)), Image.BILINEAR))
    square = canvas[r0:r1, c0:c1]
    np.multiply(tex_img, np.float32(0.35), out=square)
    square += 0.65 * 255.0
    return canvas, tex, tex_img, (r0, r1, c0, c1)


def _fill_measure(canvas, rows, cols, fpix, vertices, faces, tuv, color, singular):
    """Fill the covered pixels ``rows, cols`` (showing ``fpix``) by the measure ``color``.

    Returns
    -------
    tuple
        The colour bar of :func:`_decorate`: low, high, label, diverging.
    """
    values, vlo, vhi, label = face_distortion(vertices, faces, tuv, color, singular=singular)
    t = (values - vlo) / (vhi - vlo)
    face_rgb = colormap(t, diverging=(color == "area"))
    face_rgb[~np.isfinite(values)] = 128.0
    canvas[rows, cols] = face_rgb[fpix]
    return (vlo, vhi, label, color == "area")


def _fill_texture(canvas, rows, cols, covered, tex, tex_img, box, lo, scale, res):
    """Show the texture at full strength on the covered pixels ``rows, cols``.

    ``tex``, ``tex_img`` and ``box`` are what :func:`_texture_canvas` returns.
    """
    r0, r1, c0, c1 = box
    # A pixel's UV is its position, so covered pixels inside the unit
    # square take the resized texture as is (no per-pixel lookup); the
    # few outside it (maps leaving the square) sample with wrapping.
    np.copyto(canvas[r0:r1, c0:c1], tex_img, where=covered[r0:r1, c0:c1, None])
    inside = (rows >= r0) & (rows < r1) & (cols >= c0) & (cols < c1)
    out_r, out_c = rows[~inside], cols[~inside]
    if len(out_r):
        uvp = np.stack([(out_c + 0.5) / scale + lo[0], (res - out_r - 0.5) / scale + lo[1]], axis=1)
        canvas[out_r, out_c] = render.sample_bilinear(tex, uvp)


def _paint_flips(canvas, rows, cols, fpix, flipped):
    """Paint the covered pixels of flipped triangles red; whether there are many flips."""
    m = len(flipped)
    flip_pix = flipped[fpix]
    # A map folded over itself flips a large share of its triangles; opaque
    # red would then hide the layout, so the red is blended in instead.
    many_flips = m > 0 and np.count_nonzero(flipped) > _MANY_FLIPS * m
    alpha = 0.55 if many_flips else 1.0
    fr, fc = rows[flip_pix], cols[flip_pix]
    canvas[fr, fc] = (1 - alpha) * canvas[fr, fc] + alpha * FLIP_RGB
    return many_flips


def _draw_flip_dots(flat, screen, flipped, many_flips, ss, res):
    """A red dot on every flipped triangle too small to see (unless there are many)."""
    # Flips too small to see as triangles get a dot, over the boundary:
    # flips are what the picture must not hide.
    flip_ids = np.nonzero(flipped)[0]
    tiny = flip_ids[np.ptp(screen[flip_ids], axis=1).max(axis=1) / ss < 6.0]
    if many_flips:
        # Dots for thousands of flips would merge into one red blob.
        tiny = tiny[:0]
    if len(tiny):
        centres = np.floor(screen[tiny].mean(axis=1)).astype(np.int64)
        inside = (centres[:, 0] >= 0) & (centres[:, 0] < res) & (centres[:, 1] >= 0) & (centres[:, 1] < res)
        dots = centres[inside, 1] * res + centres[inside, 0]
        flat[strokes.dilate(dots, 3.0 * ss, res, res)] = FLIP_RGB


def _decorate(img, title, colorbar):
    """Add the title line above and the colour bar below a plot."""
    width = img.width
    font_size = max(11, width // 56)
    font = _font(font_size)
    title_h = int(font_size * 1.9) if title else 0
    bar_h = int(font_size * 3.6) if colorbar else 0
    out = Image.new("RGB", (width, img.height + title_h + bar_h), (255, 255, 255))
    out.paste(img, (0, title_h))
    draw = ImageDraw.Draw(out)
    if title:
        # Shrink the font until the title fits on one line.
        fs = font_size
        while fs > 8 and draw.textlength(title, font=font) > width - 16:
            fs -= 1
            font = _font(fs)
        draw.text((8, title_h // 2), title, fill=(20, 20, 20), font=font, anchor="lm")
        font = _font(font_size)
    if colorbar:
        vlo, vhi, label, diverging = colorbar
        y0 = img.height + title_h + int(font_size * 0.5)
        bar_w = width - 2 * 60
        ramp = colormap(np.linspace(0.0, 1.0, bar_w), diverging=diverging)
        strip = np.repeat(ramp[None, :, :], int(font_size * 1.1), axis=0)
        out.paste(Image.fromarray(strip.astype(np.uint8)), (60, y0))
        ty = y0 + int(font_size * 1.1) + 2
        draw.text((60, ty), f"{vlo:+.3g}" if diverging else f"{vlo:.3g}", fill=(20, 20, 20), font=font, anchor="lt")
        draw.text((60 + bar_w, ty), f"{vhi:.3g}+" if not diverging else f"{vhi:+.3g}",
                  fill=(20, 20, 20), font=font, anchor="rt")
        draw.text((width // 2, ty), label + "   (flipped: red)", fill=(20, 20, 20), font=font,
                  anchor="mt")
    return out


def save_pictures(vertices, faces, uv, *, uv_plot_path=None, preview_path=None, texture=None,
                  color=None, view="three-quarter", name="mesh", metrics=None, size=1024):
    """Write the UV plot and/or the preview of a map as PNG files (atomically).

    This is what ``--uv-plot``, ``--preview`` and ``hlle-uv plot`` call.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    uv : (n, 2) or (m, 3, 2) float
    uv_plot_path, preview_path : str or os.PathLike or None
        Where to write each picture; ``None`` skips it.
    texture, color, name, metrics
        As for :func:`uv_plot` (``texture`` is used by the preview too).
    view : str
        As for :func:`hlle_uv.pictures.render.preview`.
    size : int
        Plot area / preview side in pixels.

    Returns
    -------
    list of pathlib.Path
        The files written.

    Raises
    ------
    UsageError
        Unknown ``color`` or ``view``, or a path not ending in ``.png``.
    InputError
        A file cannot be written.
    """
    from hlle_uv.formats.atomic import write_all

    files = picture_files(vertices, faces, uv, uv_plot_path=uv_plot_path,
                          preview_path=preview_path, texture=texture, color=color, view=view,
                          name=name, metrics=metrics, size=size)
    return write_all(files)


def picture_files(vertices, faces, uv, *, uv_plot_path=None, preview_path=None, texture=None,
                  color=None, view="three-quarter", name="mesh", metrics=None, size=1024):
    """The PNG files of :func:`save_pictures`, by path, drawn but not written.

    For a caller that writes them together with other outputs
    (:func:`hlle_uv.formats.atomic.write_all`).  Parameters and errors as
    :func:`save_pictures`.

    Returns
    -------
    dict of pathlib.Path to bytes
    """
    from pathlib import Path

    files = {}
    for path in (uv_plot_path, preview_path):
        if path is not None and Path(path).suffix.lower() != ".png":
            raise UsageError(f"pictures are written as PNG: '{path}' does not end in .png")
    if color is not None and color not in COLOR_MEASURES:
        raise UsageError(
            f"unknown colour measure {shown(color)} (expected {', '.join(COLOR_MEASURES)})")
    if preview_path is not None:
        # Checked before the (slower) plot, so a bad view fails fast.
        render.parse_view(view)
    if uv_plot_path is not None:
        img = uv_plot(vertices, faces, uv, texture=texture, color=color, name=name,
                      metrics=metrics, size=size)
        files[Path(uv_plot_path)] = render.png_bytes(img)
        del img
    if preview_path is not None:
        img = render.preview(vertices, faces, uv, texture, view=view, size=size)
        files[Path(preview_path)] = render.png_bytes(img)
    return files
