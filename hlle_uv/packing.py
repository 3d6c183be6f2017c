"""Packing an atlas's charts into one square, by their shapes on a grid of cells.

Boxes waste the empty corners of irregular charts (a part cut from a closed
surface fills half its box or less).  :func:`raster_pack` packs the charts'
own cells instead, the chart-level raster packing atlas tools use
(xatlas's, for one):

* each chart is first turned so that its smallest-area bounding rectangle
  is axis-aligned (rotating calipers on its convex hull, :func:`box_angle`);
  a chart too large for the square at any fill is also tried turned to its
  smallest bounding square (:func:`square_angle`);
* at a given scale each is drawn conservatively (every cell that holds a
  point of it, :func:`_cells`) and tried in the four quarter turns of that
  drawing, which turn it exactly;
* largest first, each goes where its top is lowest, then leftmost, among
  the free spots found by correlating its cells with the occupied ones
  (FFT, or for a small chart a direct correlation), the spot taken checked
  cell by cell;
* a placed chart occupies its cells grown by the gap, so that no later
  chart comes within ``gap`` cells of it;
* a packing that fails early, at one of its first large charts, is tried
  again from the largest chart's other starts (each quarter turn, in
  either lower corner: :func:`_starts`), which leave the others different
  room; the first that fits is taken;
* the scale comes down from high in small steps until every chart fits,
  then is bisected between the last fill that failed and the first that fit.

Only rotations are used, never a reflection: every chart keeps its
orientation, so a flip-free chart stays flip-free.
"""

from __future__ import annotations

import numpy as np

from hlle_uv.hlle import normalize
from hlle_uv.pictures.raster import coverage_counts

#: The scale search (:func:`_largest_fit`), in fills (chart area over the
#: grid's): its start, its first step (relative), the factor each step grows
#: by and its largest step, the packings it tries at most before giving up,
#: and its bisections once a fill that fits is known.
START_FILL = 0.8
STEP = 0.02
STEP_GROWTH = 1.05
MAX_STEP = 0.2
MAX_TRIES = 40
REFINE = 2
#: The other starts of a packing (:func:`_attempt`) place at most this many
#: times as many charts as there are (about that many full packings).
START_BUDGET = 2
#: Masks of at most this many cells are placed by direct correlation
#: (:func:`_place_direct`), larger ones through the FFT.
DIRECT_CELLS = 24
#: Slack (cells) in the conservative drawing: a floating-point rounding of a
#: coordinate never drops a cell a chart reaches.
_EPS = 1e-7


def hull(points):
    """Convex hull of ``points`` (k, 2), counter-clockwise, without collinear points
    (:func:`hlle_uv.hlle.normalize.convex_hull`); the distinct points themselves
    when they are fewer than three or all on one line."""
    corners = normalize.convex_hull(points)
    if len(corners) >= 3:
        return corners
    return np.unique(np.asarray(points, dtype=np.float64), axis=0)


def _extents(points, angles):
    """Width and height (a, 2) of ``points`` turned by each of ``angles`` (a,)."""
    c, s = np.cos(angles), np.sin(angles)
    x = points[:, :1] * c - points[:, 1:] * s
    y = points[:, :1] * s + points[:, 1:] * c
    return np.column_stack([x.max(axis=0) - x.min(axis=0), y.max(axis=0) - y.min(axis=0)])


def box_angle(uv):
    """The angle that turns ``uv``'s smallest-area bounding rectangle axis-aligned.

    That rectangle has a side on an edge of the convex hull (Freeman and
    Shapira 1975), so the hull's edge directions are the only candidates:
    the rotating calipers, evaluated for all edges at once.
    """
    points = hull(uv)
    if len(points) < 3:
        return 0.0
    edges = np.roll(points, -1, axis=0) - points
    angles = -np.arctan2(edges[:, 1], edges[:, 0])
    size = _extents(points, angles)
    return float(angles[int(np.argmin(size[:, 0] * size[:, 1]))])


def square_angle(uv, aspect=1.0):
    """The angle that makes ``max(width, height * aspect)`` of ``uv`` smallest.

    That side is a maximum of sinusoids, not smooth at the hull's edge
    directions, so it is sampled (every 0.09 degrees) rather than solved for,
    then sampled again finer around the best sample.
    """
    points = hull(uv)
    if len(points) < 3:
        return 0.0
    weights = np.array([1.0, float(aspect)])
    angles = np.linspace(0.0, np.pi, 2048, endpoint=False)
    best = angles[int(np.argmin((_extents(points, angles) * weights).max(axis=1)))]
    fine = best + np.linspace(-np.pi / 2048, np.pi / 2048, 65)
    return float(fine[int(np.argmin((_extents(points, fine) * weights).max(axis=1)))])


def turned(uv, angle):
    """``uv`` turned counter-clockwise by ``angle`` (orientation kept), its box at the origin."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.column_stack([c * uv[:, 0] - s * uv[:, 1], s * uv[:, 0] + c * uv[:, 1]])
    return out - out.min(axis=0)


def _cells(uv, faces, edges):
    """Every cell (h, w) bool that holds a point of a triangle of ``uv`` (in cells, box at the origin).

    Conservative by construction, not by sampling: a cell that meets a
    closed triangle either has its centre inside (the coverage raster
    marks it) or meets one of the triangle's edges (the cell is convex and
    holds points in and out of the triangle).  An edge's cells are found
    column by column: within one column it spans the rows between its
    heights at the column's two sides.
    """
    w = int(np.floor(uv[:, 0].max() + _EPS)) + 1
    h = int(np.floor(uv[:, 1].max() + _EPS)) + 1
    side = max(h, w)
    mask = coverage_counts(uv[faces] / side, side)[:h, :w] > 0
    a, b = uv[edges[:, 0]], uv[edges[:, 1]]
    swap = a[:, 0] > b[:, 0]
    a[swap], b[swap] = b[swap], a[swap].copy()
    first = np.floor(a[:, 0] - _EPS).astype(np.int64)
    count = np.floor(b[:, 0] + _EPS).astype(np.int64) - first + 1
    edge = np.repeat(np.arange(len(a)), count)
    column = np.repeat(first, count) + _ramp(count)
    ax, ay, bx, by = a[edge, 0], a[edge, 1], b[edge, 0], b[edge, 1]
    run = bx - ax
    slope = (by - ay) / np.where(run > 0, run, 1.0)
    y0 = ay + slope * (np.clip(column, ax, bx) - ax)
    y1 = ay + slope * (np.clip(column + 1.0, ax, bx) - ax)
    # A vertical edge spans its own heights.
    y0 = np.where(run > 0, y0, ay)
    y1 = np.where(run > 0, y1, by)
    low = np.floor(np.minimum(y0, y1) - _EPS).astype(np.int64)
    rows = np.floor(np.maximum(y0, y1) + _EPS).astype(np.int64) - low + 1
    row = np.repeat(low, rows) + _ramp(rows)
    column = np.repeat(column, rows)
    mask[np.clip(row, 0, h - 1), np.clip(column, 0, w - 1)] = True
    return mask


def _ramp(counts):
    """``np.concatenate([np.arange(k) for k in counts])`` without the loop."""
    return np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)


def _grown(mask, steps):
    """``mask`` padded by ``steps`` and grown by ``steps`` cells in the 8 directions (a square dilation)."""
    mask = np.pad(mask, steps)
    for _ in range(steps):
        grown = mask.copy()
        grown[1:] |= mask[:-1]
        grown[:-1] |= mask[1:]
        rows = grown.copy()
        grown[:, 1:] |= rows[:, :-1]
        grown[:, :-1] |= rows[:, 1:]
        mask = grown
    return mask


def _quarter_turned(uv, turns, shape):
    """``uv`` turned as ``np.rot90(mask, turns)`` turns its mask of ``shape`` (rows, columns).

    ``np.rot90`` sends the cell in row ``r``, column ``c`` of a ``w``-column
    mask to row ``w - 1 - c``, column ``r``: the points ``(x, y) -> (y, w - x)``,
    a rotation (determinant 1), so each point stays in the turned cell.
    """
    x, y = uv[:, 0], uv[:, 1]
    height, width = shape
    for _ in range(turns):
        x, y = y, width - x
        width, height = height, width
    return np.column_stack([x, y])


def _place(occupied, size, drawings, fft, spectra=None):
    """The lowest-topped, then leftmost, free spot of a quarter turn of one of ``drawings``.

    The cells a mask would cover at every spot are one FFT correlation
    with the occupied ones.  The mask turned half a turn needs no transform
    of its own: its correlation is the unturned mask's convolution, read
    from the far corner.  A spot the rounded correlation calls free is
    checked exactly before it is taken, so that the guarantee does not rest
    on floating point.  A mask of at most ``DIRECT_CELLS`` cells is
    correlated directly instead (an OR of the occupied grid shifted by each
    of its cells: exact, and cheaper than the transforms).

    Parameters
    ----------
    spectra : dict, optional
        The masks' transforms by ``(j, odd)``, filled in as they are made:
        the packings tried at one scale share them.

    Returns
    -------
    (y, x, j, turns) or None
        The corner cell of ``np.rot90(drawings[j], turns)``.
    """
    if max(int(np.count_nonzero(d)) for d in drawings) <= DIRECT_CELLS:
        return _place_direct(occupied, size, drawings)
    shape = occupied.shape
    spectrum = fft.rfft2(occupied.astype(np.float32))
    spectra = {} if spectra is None else spectra
    best = None
    for j, drawing in enumerate(drawings):
        for odd in (0, 1):
            mask = np.rot90(drawing, odd)
            h, w = mask.shape
            if h > size or w > size or (best is not None and h >= best[0]):
                continue  # (no spot of it can have a lower top)
            forward = spectra.get((j, odd))
            if forward is None:
                forward = spectra[j, odd] = fft.rfft2(mask.astype(np.float32), s=shape)
            for half in (0, 1):
                if best is not None and h >= best[0]:
                    break
                if half:
                    cover = fft.irfft2(spectrum * forward, s=shape)[h - 1:size, w - 1:size]
                    mask = mask[::-1, ::-1]
                else:
                    cover = fft.irfft2(spectrum * np.conj(forward), s=shape)[:size - h + 1,
                                                                              :size - w + 1]
                free = cover < 0.5
                for y in np.flatnonzero(free.any(axis=1)):
                    if best is not None and y + h >= best[0]:
                        break
                    row = free[y]
                    x = int(np.argmax(row))
                    while row[x] and (occupied[y:y + h, x:x + w] & mask).any():
                        row[x] = False
                        x = int(np.argmax(row))
                    if row[x]:
                        best = (int(y) + h, int(y), x, j, odd + 2 * half)
                        break
    return None if best is None else best[1:]


def _place_direct(occupied, size, drawings):
    """:func:`_place` for small masks: each turn's blocked spots as an OR of shifted grids."""
    best = None
    for j, drawing in enumerate(drawings):
        for turns in (0, 2, 1, 3):  # (:func:`_place`'s order)
            mask = np.rot90(drawing, turns)
            h, w = mask.shape
            # Only spots whose top is lower than the best one's matter.
            rows = size - h + 1 if best is None else min(size - h + 1, best[0] - h)
            if h > size or w > size or rows <= 0:
                continue
            blocked = np.zeros((rows, size - w + 1), dtype=bool)
            for dy, dx in zip(*np.nonzero(mask), strict=True):
                blocked |= occupied[dy:dy + rows, dx:dx + size - w + 1]
            free = ~blocked
            open_rows = np.flatnonzero(free.any(axis=1))
            if len(open_rows):
                y = int(open_rows[0])
                best = (y + h, y, int(np.argmax(free[y])), j, turns)
    return None if best is None else best[1:]


def _occupy(occupied, size, mask, y, x, gap):
    """Mark ``mask``'s cells at ``(y, x)``, grown by ``gap``, as occupied (inside the grid)."""
    grown = _grown(mask, gap)
    y0, x0 = y - gap, x - gap
    rows = slice(max(y0, 0), min(y0 + grown.shape[0], size))
    columns = slice(max(x0, 0), min(x0 + grown.shape[1], size))
    occupied[rows, columns] |= grown[rows.start - y0:rows.stop - y0,
                                     columns.start - x0:columns.stop - x0]


class _Scale:
    """The charts drawn at one scale, for the packings tried there (:func:`_try`).

    Drawings and their transforms are made once a packing needs them and
    kept for the next packing at the same scale (another start,
    :func:`_starts`).
    """

    def __init__(self, charts, scale, size, gap, fft):
        self.charts, self.scale, self.size, self.gap, self.fft = charts, scale, size, gap, fft
        self.drawings = [None] * len(charts)
        self.spectra = [{} for _ in charts]
        #: Charts placed by the packings tried so far (their work), and the
        #: index of the chart the last one stopped at.
        self.placements = 0
        self.failed_at = None

    def drawing(self, i):
        if self.drawings[i] is None:
            faces, edges, shapes, _ = self.charts[i]
            self.drawings[i] = [_cells(uv * self.scale, faces, edges) for _, uv in shapes]
        return self.drawings[i]


def _starts(grid):
    """The spots of the first (largest) chart a packing may start from: ``(y, x, j, turns)``.

    On the empty grid :func:`_place` puts it in the lower left corner in its
    lowest quarter turn; each other quarter turn (and angle), in the lower
    left or lower right corner, leaves the other charts a different room,
    which matters when one chart holds much of the area.  The first is
    :func:`_place`'s own choice.
    """
    size = grid.size
    drawings = grid.drawing(0)
    shapes = sorted((np.rot90(d, t).shape[0], j, t) for j, d in enumerate(drawings)
                    for t in range(4))
    starts = []
    for _, j, t in shapes:
        h, w = np.rot90(drawings[j], t).shape
        if h <= size and w <= size:
            starts += [(0, 0, j, t)] + ([(0, size - w, j, t)] if w < size else [])
    return starts


def _try(grid, first=None):
    """Placements of every chart on ``grid`` (a :class:`_Scale`), or how densely they went in
    until one did not fit.

    Parameters
    ----------
    first : (y, x, j, turns), optional
        Where the first chart goes (one of :func:`_starts`); by default
        where :func:`_place` puts it.

    Returns
    -------
    list of (x, y, angle, turns, cells) or float
        Per chart, the cell of its turned mask's corner, the index of its
        angle, its quarter turns and the shape of its unturned mask; or,
        when a chart does not fit, the placed charts' area over the cells
        they occupy, gaps included (0 with none placed): about the largest
        fill a packing can reach.
    """
    charts, scale, size, gap, fft = grid.charts, grid.scale, grid.size, grid.gap, grid.fft
    # Padded to a size the FFT likes; the spots read never reach the padding,
    # so the circular correlation does not wrap there.
    shape = (fft.next_fast_len(size, real=True),) * 2
    occupied = np.zeros(shape, dtype=bool)
    placed = [None] * len(charts)
    # Each chart's cells cover at least its area, and no two charts share a
    # cell: a packing whose free cells are fewer than the area still to
    # place is given up at once.
    remaining = scale * scale * np.cumsum([c[3] for c in charts][::-1])[::-1]
    for i in range(len(charts)):
        used = np.count_nonzero(occupied[:size, :size])
        density = float(remaining[0] - remaining[i]) / max(used, 1)
        grid.failed_at = i
        if remaining[i] > size * size - used:
            return density
        drawings = grid.drawing(i)
        spot = first if i == 0 and first is not None else _place(
            occupied, size, drawings, fft, grid.spectra[i])
        if spot is None:
            return density
        y, x, angle, turns = spot
        # Its cells grown by the gap, inside the grid (the gap may reach
        # past the grid's sides, where no chart goes).
        _occupy(occupied, size, np.rot90(drawings[angle], turns), y, x, gap)
        placed[i] = (x, y, angle, turns, drawings[angle].shape)
        grid.placements += 1
    return placed


def _prepared(charts):
    """The charts as :func:`_try` takes them, and how to read its answer.

    Returns
    -------
    prepared : list of ((f, 3) int, (e, 2) int, list of (float, (k, 2) float), float)
        Per chart, largest box first: its triangles, its edges, its UVs turned
        to each angle it is tried at (box at the origin), and its area.
    order : (c,) int
        The given index of each prepared chart.
    total : float
        The charts' area.
    side : float
        The largest of the charts' smallest bounding squares' sides.
    """
    areas = np.array([float(np.sum(np.abs(normalize.signed_areas(uv, faces))))
                      for uv, faces in charts])
    total = float(areas.sum())
    prepared, rims = [], []
    for (uv, faces), area in zip(charts, areas, strict=True):
        # (The rows of np.unique(axis=0), in its order, through one integer key each.)
        pairs = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1).astype(np.int64)
        n = int(pairs.max(initial=0)) + 1
        keys, uses = np.unique(pairs[:, 0] * n + pairs[:, 1], return_counts=True)
        edges = np.column_stack([keys // n, keys % n])
        # (A flip-free chart's hull is its boundary's.)
        rims.append(hull(uv[np.unique(edges[uses == 1])] if np.any(uses == 1) else uv))
        angle = box_angle(rims[-1])
        prepared.append((faces, edges, [(angle, turned(uv, angle))], area))
    # A chart's smallest bounding square is at most its box's longer side
    # (1% spares the sampled angle's error): only the charts whose box could
    # hold the largest square, or could not fill the grid, need the search.
    side = 0.0
    uppers = [1.01 * float(p[2][0][1].max()) for p in prepared]
    for k in np.argsort(uppers, kind="stable")[::-1]:
        if uppers[k] < side and uppers[k] ** 2 <= total:
            break
        (uv, faces), (_, _, shapes, _) = charts[k], prepared[k]
        square = square_angle(rims[k])
        sides = float(turned(uv, square).max())
        side = max(side, sides)
        if sides ** 2 > total:
            # Its smallest bounding square alone cannot fill the grid: that
            # square may be what limits the scale (one chart that holds
            # most of the area), so it is tried too.
            shapes.append((square, turned(uv, square)))
    # Largest box first: the hard charts go in while there is room.
    order = np.argsort([-float(np.prod(p[2][0][1].max(axis=0))) for p in prepared], kind="stable")
    return [prepared[i] for i in order], order, total, side


def _largest_fit(attempt, bound):
    """The packing at the largest fill found to fit: ``(fill, placements)`` or None.

    Down from ``min(START_FILL, bound)`` in steps of ``STEP``, growing by
    ``STEP_GROWTH`` (up, should the start fit), until one packing fits and
    another does not; then ``REFINE`` bisections between the two.  Going
    down is cheap: a packing that does not fit mostly fails at its first,
    largest charts, in a fraction of a full packing's time.  One that went
    in less densely than the next step needs goes down to that density
    (at most ``MAX_STEP``) instead.  (Whether a greedy packing fits is not
    monotone in the scale: the bracket is a local one, not a guarantee that
    nothing larger fits.)

    Parameters
    ----------
    attempt : callable
        The placements at a fill (chart area over the grid's), or the
        density the charts went in at until one did not fit (a float).
    bound : float
        The largest fill tried (one above which a chart cannot fit).

    Returns
    -------
    (float, list) or None
        The fill and ``attempt``'s placements there; None when nothing
        tried fits.
    """
    fit, step = min(START_FILL, bound), STEP
    best = low = high = None
    for _ in range(MAX_TRIES):
        placed = attempt(fit)
        if not isinstance(placed, float):
            best, low = (fit, placed), fit
        else:
            high = fit
        if low is not None and (high is not None or fit >= bound):
            break
        if low is None:
            # Charts that went in at a low density say the fill that fits
            # is far below (many charts of one size): a longer step.
            ratio = placed / fit if placed > 0 else 1.0
            fit *= max(min(1.0 - step, ratio), 1.0 - MAX_STEP)
        else:
            fit = min(fit * (1.0 + step), bound)
        step = min(step * STEP_GROWTH, MAX_STEP)
    for _ in range(REFINE if low is not None and high is not None else 0):
        fit = np.sqrt(low * high)
        placed = attempt(fit)
        if not isinstance(placed, float):
            best, low = (fit, placed), fit
        else:
            high = fit
    return best


def _attempt(grid, memory):
    """The placements at ``grid``'s scale, or the density reached (a float): :func:`_try`,
    then, where it fails at a chart after the first and in the first quarter, from the
    other :func:`_starts`.

    A packing that fails early fails for where its large charts went, and
    the first (largest) chart's start is what changes that most; one that
    fails late fails for its small charts, whatever the start.  The starts
    that fail mostly do so within a few charts, at little cost; they are
    given up once one of them fails past the first quarter, or once they have
    placed ``START_BUDGET`` times the charts.  ``memory["lead"]``, the
    last start that fitted, goes first: at a nearby fill it mostly fits
    again.
    """
    placed = _try(grid)
    n = len(grid.charts)
    if not isinstance(placed, float) or not 1 <= grid.failed_at <= n // 4:
        return placed
    density = placed
    starts = _starts(grid)
    lead = memory.get("lead")
    for k in sorted(range(1, len(starts)), key=lambda k: starts[k] != lead):
        placed = _try(grid, starts[k])
        if not isinstance(placed, float):
            memory["lead"] = starts[k]
            return placed
        density = max(density, placed)
        if grid.failed_at > n // 4 or grid.placements > START_BUDGET * n:
            break
    return density


def raster_pack(charts, resolution, gap=1):
    """Pack ``charts`` into a ``resolution``-cell square by their shapes.

    Parameters
    ----------
    charts : list of ((k, 2) float, (f, 3) int)
        Each chart's UVs in surface units (one texel density for all) and
        its triangles, counter-clockwise.
    resolution : int
        Cells per side of the packing grid.
    gap : int
        Cells kept free between charts: a point of one chart is at least
        ``gap`` cells from every point of another, in ``u`` or in ``v``.

    Returns
    -------
    list of (k, 2) float64 or None
        Each chart's UVs in ``[0, 1]²``, in the order given, turned (never
        mirrored) and moved, all by one scale; None when no scale in
        ``MAX_TRIES`` packings fits them (the caller packs boxes).
    """
    from scipy import fft  # float32 transforms: three times numpy's speed at these sizes

    prepared, order, total, side = _prepared(charts)
    if not total > 0:
        return None
    # No chart fits beyond the fill at which its smallest bounding square
    # spans the grid (less half a cell: its cells must fit, too).
    bound = min(1.0, total / side ** 2 * (1.0 - 0.5 / resolution) ** 2)

    def grid(fit):
        return _Scale(prepared, np.sqrt(fit / total) * resolution, resolution, gap, fft)

    memory = {}
    best = _largest_fit(lambda fit: _attempt(grid(fit), memory), bound)
    if best is None:
        return None
    fit, placed = best
    return _placed_uvs(prepared, order, placed, np.sqrt(fit / total) * resolution, resolution)


def _placed_uvs(prepared, order, placed, scale, resolution):
    """The charts' UVs in ``[0, 1]²`` (in the given order) from :func:`_try`'s placements."""
    out = [None] * len(prepared)
    for i, (_, _, shapes, _), (x, y, angle, turns, cells) in zip(order, prepared, placed,
                                                                 strict=True):
        uv = shapes[angle][1] * scale
        out[i] = (_quarter_turned(uv, turns, cells) + [x, y]) / resolution
    return out
