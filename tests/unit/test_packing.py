"""Raster packing: charts placed by their shapes, never on each other, orientation kept."""

import numpy as np
from scipy.ndimage import maximum_filter

from hlle_uv import packing
from hlle_uv.packing import raster_pack
from hlle_uv.pictures.raster import coverage_counts


def _fan(n, radius, rng):
    """A star-shaped polygon around the origin, fanned into triangles (CCW), box at the origin."""
    angles = 2 * np.pi * (np.arange(n) + rng.uniform(0.0, 0.5, n)) / n  # gaps below pi
    radii = radius * rng.uniform(0.3, 1.0, n)
    rim = np.column_stack([radii * np.cos(angles), radii * np.sin(angles)])
    uv = np.vstack([[0.0, 0.0], rim])
    faces = np.array([[0, 1 + k, 1 + (k + 1) % n] for k in range(n)])
    return uv - uv.min(axis=0), faces


def _rectangle(width, height, angle):
    """A ``width`` x ``height`` rectangle turned by ``angle``, two CCW triangles, box at the origin."""
    corners = np.array([[0, 0], [width, 0], [width, height], [0, height]], dtype=float)
    return packing.turned(corners, angle), np.array([[0, 1, 2], [0, 2, 3]])


def _signed(uv, faces):
    a, b, c = uv[faces[:, 0]], uv[faces[:, 1]], uv[faces[:, 2]]
    return (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]


def _edges(faces):
    return np.unique(np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)


def _points(uv, faces, rng, count=400):
    """Points spread over the triangles, their edges and corners."""
    tri = uv[faces]
    weights = rng.dirichlet([0.3, 0.3, 0.3], size=(count, len(faces)))  # many near the edges
    inside = np.einsum("kfi,fij->kfj", weights, tri).reshape(-1, 2)
    t = rng.uniform(size=(count, 1, 1, 1))
    along = (tri + t * (np.roll(tri, -1, axis=1) - tri)).reshape(-1, 2)
    return np.vstack([inside, along, uv])


def _held(mask, points):
    """Whether every point lies in a (closed) cell of ``mask``: a point on a cell's side is
    held by either cell."""
    held = np.zeros(len(points), dtype=bool)
    for row in (np.floor(points[:, 1]), np.ceil(points[:, 1]) - 1):
        for column in (np.floor(points[:, 0]), np.ceil(points[:, 0]) - 1):
            r, c = row.astype(int), column.astype(int)
            ok = (r >= 0) & (r < mask.shape[0]) & (c >= 0) & (c < mask.shape[1])
            held[ok] |= mask[r[ok], c[ok]]
    return bool(held.all())


def _apart(uvs, faces, texels, gap):
    """No chart within ``gap`` texels (in u or v) of another at ``texels`` per side, seen on a
    raster 16 times finer: each chart's fine texels grown by just under the gap meet no other's."""
    fine, k = 16 * texels, 16
    taken = np.zeros((fine, fine), dtype=bool)
    for uv, f in zip(uvs, faces, strict=True):
        cover = coverage_counts(uv[f], fine) > 0
        if np.any(cover & taken):
            return False
        taken |= maximum_filter(cover, size=2 * (gap * k - 1) + 1)
    return True


def test_charts_never_share_a_texel_and_keep_their_orientation():
    rng = np.random.default_rng(3)
    charts = [_fan(int(rng.integers(5, 12)), float(rng.uniform(0.2, 2.0)), rng) for _ in range(30)]
    placed = raster_pack(charts, 128)
    assert placed is not None and len(placed) == len(charts)
    for uv, (_, faces) in zip(placed, charts, strict=True):
        assert uv.min() >= 0.0 and uv.max() <= 1.0
        assert np.all(_signed(uv, faces) > 0)  # turned, never mirrored
    # At a finer raster than the packing grid, no texel centre lies in two charts.
    cover = np.zeros((1024, 1024), dtype=np.int32)
    for uv, (_, faces) in zip(placed, charts, strict=True):
        cover += coverage_counts(uv[faces], 1024) > 0
    assert cover.max() == 1


def test_charts_stay_the_gap_apart():
    rng = np.random.default_rng(5)
    charts = [_fan(int(rng.integers(3, 9)), float(rng.uniform(0.1, 1.5)), rng) for _ in range(25)]
    charts.append(_rectangle(6.0, 0.05, 0.3))  # a sliver that crosses cells between their centres
    for gap in (1, 3):
        placed = raster_pack(charts, 64, gap=gap)
        assert placed is not None
        assert _apart(placed, [f for _, f in charts], 64, gap)


def test_the_scale_is_one_for_all_charts():
    rng = np.random.default_rng(4)
    charts = [_fan(8, 1.0, rng), _fan(8, 3.0, rng)]
    placed = raster_pack(charts, 64)
    ratios = [np.sum(_signed(p, f)) / np.sum(_signed(uv, f))
              for p, (uv, f) in zip(placed, charts, strict=True)]
    assert abs(ratios[0] / ratios[1] - 1) < 1e-9


def test_a_chart_drawn_on_the_grid_covers_every_cell_it_reaches():
    rng = np.random.default_rng(6)
    shapes = [_fan(7, 3.0, rng), _rectangle(9.0, 0.02, 0.7), _rectangle(0.3, 0.2, 1.1),
              _rectangle(5.0, 0.01, 0.0)]
    for uv, faces in shapes:
        uv = uv + rng.uniform(0.0, 1.0, 2)  # anywhere in its first cell
        cells = packing._cells(uv, faces, _edges(faces))
        points = _points(uv, faces, rng)
        assert _held(cells, points)
        # Not grown either: every cell marked is within one cell of the chart.
        index = np.floor(points).astype(int)
        near = np.zeros_like(cells)
        near[index[:, 1], index[:, 0]] = True
        assert not np.any(cells & ~maximum_filter(near, size=3))


def test_quarter_turns_of_a_drawing_hold_the_turned_chart():
    rng = np.random.default_rng(8)
    uv, faces = _fan(9, 6.0, rng)
    cells = packing._cells(uv, faces, _edges(faces))
    points = _points(uv, faces, rng, count=50)
    for turns in range(4):
        turned = packing._quarter_turned(points, turns, cells.shape)
        assert _held(np.rot90(cells, turns), turned)
        chart = packing._quarter_turned(uv, turns, cells.shape)
        assert np.all(_signed(chart, faces) > 0)


def test_box_and_square_angles():
    uv, _ = _rectangle(4.0, 1.0, 0.4)
    size = packing.turned(uv, packing.box_angle(uv)).max(axis=0)
    assert np.allclose(sorted(size), [1.0, 4.0])
    # A 3 x 1 rectangle's smallest square holds it diagonally: side 4 / sqrt(2), not 3.
    uv, _ = _rectangle(3.0, 1.0, 0.2)
    side = packing.turned(uv, packing.square_angle(uv)).max()
    assert abs(side - 4.0 / np.sqrt(2.0)) < 1e-4
    # On a texture twice as wide as tall, the widths count once and the heights twice.
    uv, _ = _rectangle(2.0, 1.0, 0.9)
    turned = packing.turned(uv, packing.square_angle(uv, aspect=2.0))
    assert abs(max(turned[:, 0].max(), 2.0 * turned[:, 1].max()) - 2.0) < 1e-4


def test_a_chart_too_large_for_its_box_turned_square_goes_in_at_its_smallest_square():
    rng = np.random.default_rng(9)
    big = _rectangle(3.0, 1.0, 0.0)
    charts = [big] + [_fan(5, 0.02, rng) for _ in range(5)]
    placed = raster_pack(charts, 128)
    area = 0.5 * np.sum(_signed(placed[0], big[1]))
    # Laid along a side it could fill at most 1/3 of the square; diagonally 3/8.
    assert area > 0.35


def _u_shape(width, height, wall):
    """A U (open at the top) of unit squares, two CCW triangles each, box at the origin."""
    cells = [(i, j) for i in range(width) for j in range(height)
             if j < wall or i < wall or i >= width - wall]
    index, uv, faces = {}, [], []
    for i, j in cells:
        corners = []
        for p in ((i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)):
            if p not in index:
                index[p] = len(uv)
                uv.append(p)
            corners.append(index[p])
        faces += [[corners[0], corners[1], corners[2]], [corners[0], corners[2], corners[3]]]
    return np.array(uv, dtype=float), np.array(faces)


def test_direct_placement_finds_the_fft_spot():
    rng = np.random.default_rng(10)
    size = 40
    for _ in range(20):
        occupied = np.zeros((size + 8, size + 8), dtype=bool)
        occupied[:size, :size] = rng.uniform(size=(size, size)) < rng.uniform(0.2, 0.7)
        drawings = [rng.uniform(size=(int(rng.integers(1, 5)), int(rng.integers(1, 6)))) < 0.7]
        drawings[0][0, 0] = True
        from scipy import fft

        spot = packing._place_direct(occupied, size, drawings)
        saved = packing.DIRECT_CELLS
        try:
            packing.DIRECT_CELLS = -1  # every mask through the FFT
            assert packing._place(occupied, size, drawings, fft) == spot
        finally:
            packing.DIRECT_CELLS = saved
        if spot is not None:
            y, x, j, turns = spot
            mask = np.rot90(drawings[j], turns)
            assert not (occupied[y:y + mask.shape[0], x:x + mask.shape[1]] & mask).any()


def test_every_start_of_a_large_concave_chart_keeps_charts_apart_and_unmirrored():
    """One U holding much of the area, and small charts: a packing from each of the U's
    starts (:func:`packing._starts`: each quarter turn in either lower corner) keeps the
    guarantees of the greedy one."""
    from scipy import fft

    rng = np.random.default_rng(13)
    charts = [_u_shape(12, 10, 3)] + [_fan(int(rng.integers(3, 9)), float(rng.uniform(0.5, 2.5)),
                                           rng) for _ in range(30)]
    prepared, order, total, _ = packing._prepared(charts)
    assert order[0] == 0  # the U goes first
    size = 64
    scale = np.sqrt(0.4 / total) * size
    grid = packing._Scale(prepared, scale, size, 1, fft)
    starts = packing._starts(grid)
    assert len(starts) == 8 and len(set(starts)) == 8
    for first in starts:
        placed = packing._try(grid, first)
        assert not isinstance(placed, float), first
        uvs = packing._placed_uvs(prepared, order, placed, scale, size)
        for uv, (_, faces) in zip(uvs, charts, strict=True):
            assert uv.min() >= 0.0 and uv.max() <= 1.0
            assert np.all(_signed(uv, faces) > 0)
        assert _apart(uvs, [f for _, f in charts], size, 1)
