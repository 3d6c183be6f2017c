"""Where and how large a mesh is: the working frame every check and stage uses.

A mesh's working positions (:meth:`Frame.apply`) span about one unit near
the origin whatever the input's units, by exact powers of two, so that no
stage overflows or underflows; a vertex far from all the others (an
outlier) is measured against the rest and reported, or refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hlle_uv import tolerances
from hlle_uv.errors import InputError

#: See :func:`frame_of`: a mesh whose centre is within 2^(_CENTRE_STEP - 1)
#: extents of the origin is not moved.
_CENTRE_STEP = 20


@dataclass(frozen=True)
class Frame:
    """Where and how large the mesh is: working positions are
    ``ldexp(ldexp(x, -exponent) - centre, -scale_exponent)``.

    Powers of two scale exactly, and the centre is a coarse multiple of the
    extent (zero unless the mesh lies far from the origin), so the rest of
    the mesh (without its outliers) spans about one unit, within a million
    units of the origin, whatever the input's units (1e-300 or 1e308: no
    stage can overflow).

    Attributes
    ----------
    exponent : int
        Of the largest coordinate magnitude (``ldexp(x, -exponent)`` is
        below 1 in magnitude).
    centre : (3,) float64
        In those units.
    scale_exponent : int
    outliers : tuple of (int, float)
        Vertex index and distance from the rest in extents of the rest.
    """

    exponent: int
    centre: np.ndarray
    scale_exponent: int
    outliers: tuple = ()

    def apply(self, vertices):
        """Working positions of ``vertices`` (n, 3)."""
        q = _times_power_of_two(vertices, -self.exponent)
        q -= self.centre
        return _times_power_of_two(q, -self.scale_exponent, out=q)


def _times_power_of_two(x, exponent, out=None):
    """``np.ldexp(x, exponent)``: a product by 2^exponent where that is a
    normal float (as exact, ten times faster on a million points)."""
    if -1000 < exponent < 1000:
        return np.multiply(x, 2.0 ** exponent, out=out)
    return np.ldexp(x, exponent, out=out)


def bounds(points):
    """Per-coordinate minimum and maximum of (k, 3) points, two (3,) arrays
    (column by column: numpy's axis-0 reduction of a C-ordered (k, 3)
    array is several times slower)."""
    lo = np.array([points[:, j].min() for j in range(points.shape[1])])
    hi = np.array([points[:, j].max() for j in range(points.shape[1])])
    return lo, hi


def frame_of(vertices, faces, *, refuse=True):
    """The :class:`Frame` of checked arrays: centre, scale and far outliers.

    An outlier is a vertex more than OUTLIER_GAP times farther from the
    vertices' median than every nearer vertex, among the farther half of
    them; its distance is reported in extents (bounding-box diagonals) of
    the rest, which sets the centre and scale.

    Parameters
    ----------
    vertices : (n, 3) float64, finite
    faces : (m, 3) int64
    refuse : bool
        Raise for an outlier too far away (else only report it).

    Returns
    -------
    Frame

    Raises
    ------
    InputError
        With ``refuse``, an outlier farther than OUTLIER_MAX_RATIO extents
        of the rest.
    """
    used = np.zeros(len(vertices), dtype=bool)
    used[faces.reshape(-1)] = True
    index = np.flatnonzero(used)
    referenced = vertices if len(index) == len(vertices) else vertices[index]
    largest = max(float(referenced.max()), -float(referenced.min())) if len(index) else 0.0
    exponent = int(np.frexp(largest)[1]) if largest > 0 else 0
    q = _times_power_of_two(referenced, -exponent)
    rest = np.ones(len(index), dtype=bool)
    outliers = ()
    if len(index) >= tolerances.OUTLIER_MIN_VERTICES:
        far = _far_vertices(q)
        if far is not None:
            rest[far] = False
            lo, hi = bounds(q[rest])
            extent = float(np.linalg.norm(hi - lo))
            mid = 0.5 * lo + 0.5 * hi
            ratio = np.linalg.norm(q[far] - mid, axis=1) / max(extent, 1e-300)
            outliers = tuple((int(index[i]), float(r)) for i, r in zip(far, ratio))
            worst = int(np.argmax(ratio))
            if refuse and ratio[worst] > tolerances.OUTLIER_MAX_RATIO:
                raise InputError(
                    f"vertex {outliers[worst][0]} lies {ratio[worst]:.3g} times the extent of "
                    f"the rest of the mesh away from it (more than "
                    f"{tolerances.OUTLIER_MAX_RATIO:g}: no texture map resolves both)"
                )
    every = bounds(q)
    lo, hi = every if rest.all() else bounds(q[rest])
    extent = float(np.linalg.norm(hi - lo))
    scale_exponent = int(np.frexp(extent)[1]) if extent > 0 else 0
    # Rounded to a multiple of 2^CENTRE_STEP extents: a mesh near the
    # origin is then only scaled, by a power of two, which is exact (the
    # stages see the same numbers at any scale of 2^k, and the map is that
    # of the input to the bit), while one far from it is brought near.
    step = scale_exponent + _CENTRE_STEP
    centre = np.ldexp(np.round(np.ldexp(0.5 * lo + 0.5 * hi, -step)), step)
    # An outlier that is only reported (refuse=False) stays below 2^500
    # working units, so that squares of its coordinates are finite.
    reach = float(max(np.abs(every[0] - centre).max(), np.abs(every[1] - centre).max()))
    if reach > 0:
        scale_exponent = max(scale_exponent, int(np.frexp(reach)[1]) - 500)
    return Frame(exponent=exponent, centre=centre, scale_exponent=scale_exponent,
                 outliers=outliers)


def _far_vertices(q):
    """Positions in ``q`` (k, 3) of the outliers :func:`frame_of` describes, or None.

    Linear time unless some vertex is OUTLIER_GAP median distances away:
    only those candidates are sorted.  The median and the median distance
    are those of a strided subset of a few thousand vertices: outliers are
    few, so they are as robust, and far cheaper than a median of every
    vertex.
    """
    sub = q[::max(1, len(q) // 4096)]
    centre = np.median(sub, axis=0)
    half = float(np.median(np.linalg.norm(sub - centre, axis=1)))
    if half <= 0:
        return None
    offset = q - centre
    # Squared distances: the gaps compare the same, without the roots.
    d = np.einsum("ij,ij->i", offset, offset)
    gap = tolerances.OUTLIER_GAP ** 2
    candidate = np.flatnonzero(d > gap * half * half)
    if len(candidate) == 0:
        return None
    inner = np.ones(len(d), dtype=bool)
    inner[candidate] = False
    previous = float(d[inner].max())
    order = candidate[np.argsort(d[candidate], kind="stable")]
    for k, i in enumerate(order):
        if d[i] > gap * previous:
            return np.sort(order[k:])
        previous = float(d[i])
    return None


def outlier_notes(frame):
    """Repair notes naming each outlier of ``frame`` (kept, not removed)."""
    return tuple(
        f"vertex {i} lies {ratio:.3g} times the extent of the rest of the mesh away from it"
        " (kept: the map may be distorted)"
        for i, ratio in frame.outliers
    )
