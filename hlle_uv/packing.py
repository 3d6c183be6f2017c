"""Packing an atlas's charts into one square, by their shapes on a texel grid.

Boxes waste the empty corners of irregular charts (a part cut from a closed
surface fills half its box or less).  :func:`raster_pack` packs the
charts' own texels instead: each chart is drawn conservatively on a grid
(every texel a triangle touches, grown by the gap), and placed, largest
first, in whichever of two orientations (0 or 90 degrees: a rotation
keeps the map's orientation) puts its top lowest, at the lowest, then
leftmost, free position found by correlating its mask with the grid
(FFT, numpy's).  The scale starts where the charts would fill 80% of the square and
shrinks by 7% until every chart fits.  This is the chart-level raster
packing atlas tools use (xatlas's, for one), written compactly: one grid,
two orientations, no search over positions beyond the first fit.
"""

from __future__ import annotations

import numpy as np

from hlle_uv.hlle import normalize
from hlle_uv.pictures.raster import coverage_counts

#: Starting fill of the square, and the scale step when the charts do not fit.
START_FILL = 0.8
SHRINK = 0.93
MAX_TRIES = 40


def _mask(uv, faces, gap):
    """Texels (h, w) bool any triangle of ``uv`` (in texels, box at the origin) touches, grown by ``gap``."""
    size = np.ceil(uv.max(axis=0)).astype(int) + 1
    h, w = int(size[1]), int(size[0])
    side = max(h, w)
    inside = coverage_counts(uv[faces] / side, side)[:h, :w] > 0
    # Edges sampled every half texel mark the texels thin triangles cross
    # without covering a texel centre.
    a, b = uv[faces], np.roll(uv[faces], -1, axis=1)
    a, b = a.reshape(-1, 2), b.reshape(-1, 2)
    steps = np.ceil(2.0 * np.linalg.norm(b - a, axis=1)).astype(int) + 1
    t = _fractions(steps)
    start = np.repeat(a, steps, axis=0)
    end = np.repeat(b, steps, axis=0)
    points = np.floor(start + t[:, None] * (end - start)).astype(int)
    points = np.clip(points, 0, [w - 1, h - 1])
    inside[points[:, 1], points[:, 0]] = True
    if gap:
        inside = _grown(np.pad(inside, gap), gap)
    return inside


def _grown(mask, steps):
    """``mask`` grown by ``steps`` texels in the 8 directions (a square dilation)."""
    for _ in range(steps):
        grown = mask.copy()
        grown[1:] |= mask[:-1]
        grown[:-1] |= mask[1:]
        rows = grown.copy()
        grown[:, 1:] |= rows[:, :-1]
        grown[:, :-1] |= rows[:, 1:]
        mask = grown
    return mask


def _overlaps(grid_spectrum, shape, mask):
    """Covered texels under ``mask`` at every placement that keeps it inside the grid.

    A circular cross-correlation by FFT (numpy's, so that packing does not
    load scipy.signal, whose import costs more than a packing): entries
    whose window does not wrap around are the linear ones.
    """
    h, w = mask.shape
    padded = np.zeros(shape)
    padded[:h, :w] = mask
    full = np.fft.irfft2(grid_spectrum * np.conj(np.fft.rfft2(padded)), s=shape)
    return full[:shape[0] - h + 1, :shape[1] - w + 1]


def _fractions(steps):
    """``np.concatenate([np.linspace(0, 1, k) for k in steps])`` without the loop."""
    offsets = np.repeat(np.cumsum(steps) - steps, steps)
    index = np.arange(int(steps.sum())) - offsets
    denominator = np.repeat(np.maximum(steps - 1, 1), steps)
    return index / denominator


def _rotated(uv):
    """``uv`` turned by 90 degrees (orientation kept), box at the origin."""
    turned = np.column_stack([-uv[:, 1], uv[:, 0]])
    return turned - turned.min(axis=0)


def _place(grid, masks):
    """The lowest-topped first fit of one of ``masks`` in ``grid``: ``(y, x, k)`` or None."""
    best = None
    spectrum = np.fft.rfft2(grid)
    for k, mask in enumerate(masks):
        h, w = mask.shape
        if h > grid.shape[0] or w > grid.shape[1]:
            continue
        overlap = _overlaps(spectrum, grid.shape, mask)
        free = np.argwhere(overlap < 0.5)
        if not len(free):
            continue
        y, x = free[0]
        if best is None or (y + h, x) < (best[0] + masks[best[2]].shape[0], best[1]):
            best = (int(y), int(x), k)
    return best


def _try(charts, scale, resolution, gap):
    """Placements ``[(dx, dy, turned)]`` (texels) of every chart at ``scale``, or None."""
    grid = np.zeros((resolution, resolution))
    areas = [float(np.prod(uv.max(axis=0))) for uv, _ in charts]
    placed = [None] * len(charts)
    for i in np.argsort(areas, kind="stable")[::-1]:
        uv, faces = charts[i]
        shapes = [uv * scale, _rotated(uv) * scale]
        masks = [_mask(shape, faces, gap) for shape in shapes]
        spot = _place(grid, masks)
        if spot is None:
            return None
        y, x, k = spot
        mask = masks[k]
        grid[y:y + mask.shape[0], x:x + mask.shape[1]] += mask
        placed[i] = (x + gap, y + gap, k == 1)
    return placed


def raster_pack(charts, resolution, gap=1):
    """Pack ``charts`` into a ``resolution``-texel square by their shapes.

    Parameters
    ----------
    charts : list of ((k, 2) float, (f, 3) int)
        Each chart's UVs in surface units (one texel density for all), box
        at the origin, and its triangles.
    resolution : int
        Texels per side of the packing grid.
    gap : int
        Free texels around every chart.

    Returns
    -------
    list of (k, 2) float64 or None
        Each chart's UVs in ``[0, 1]²``, in the order given; None when no
        scale in ``MAX_TRIES`` steps fits them (the caller packs boxes).
    """
    total = sum(float(np.sum(np.abs(normalize.signed_areas(uv, faces)))) for uv, faces in charts)
    if not total > 0:
        return None
    scale = np.sqrt(START_FILL * resolution * resolution / total)
    for _ in range(MAX_TRIES):
        placed = _try(charts, scale, resolution, gap)
        if placed is not None:
            out = []
            for (uv, _), (x, y, turned) in zip(charts, placed, strict=True):
                shape = (_rotated(uv) if turned else uv) * scale
                out.append((shape + [x, y]) / resolution)
            return out
        scale *= SHRINK
    return None
