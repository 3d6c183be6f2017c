"""Time the pictures: UV plot and preview from 500 to 1M triangles.

The targets are <= 3 s for a UV plot and <= 5 s for a preview at
one million triangles; the numbers measured here go into docs/cli.md /
docs/gallery.md by hand, never into test assertions.  Each size is timed
as the best of ``--repeat`` runs (default 3) on an idle machine::

    .venv/bin/python benchmarks/picture_timings.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hlle_uv import synthetic
from hlle_uv.formats.texture import checker_texture
from hlle_uv.pictures.render import preview
from hlle_uv.pictures.uvplot import uv_plot


def best(fn, repeat):
    """Wall time of the first call, best wall time and best CPU time.

    The CPU time (this process only) is what to compare between runs when
    other work shares the machine; wall time is what a user waits.
    """
    wall, cpu = [], []
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return f"{wall[0]:.2f} / {min(wall):.2f} / {min(cpu):.2f}"


def main(repeat=3):
    texture = checker_texture()
    print("seconds: first call / best wall / best CPU, of", repeat, "runs")
    print("| triangles | uv_plot texture | uv_plot --uv-plot-color stretch | preview 1024^2 |")
    print("|---:|---:|---:|---:|")
    for n in (300, 5_000, 50_000, 250_000, 500_000):
        v, f, _ = synthetic.wave_sheet_with_holes(n=n, holes=3)
        uv = (v[:, :2] - v[:, :2].min(0)) / np.ptp(v[:, :2]) * 0.96 + 0.02
        a = best(lambda v=v, f=f, uv=uv: uv_plot(v, f, uv, texture=texture, name="wave"), repeat)
        b = best(lambda v=v, f=f, uv=uv: uv_plot(v, f, uv, texture=texture, color="stretch",
                                                 name="wave"), repeat)
        c = best(lambda v=v, f=f, uv=uv: preview(v, f, uv, texture), repeat)
        print(f"| {len(f):,} | {a} | {b} | {c} |", flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
