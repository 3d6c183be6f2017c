"""``hlle-uv compare BASELINE CURRENT``: regressions between two metrics files."""

from __future__ import annotations

import sys

import click

from hlle_uv.app.outcomes import about
from hlle_uv.cli.options import CONTEXT_SETTINGS
from hlle_uv.cli.runner import Guard
from hlle_uv.errors import EXIT_GATE, EXIT_OK


@click.command("compare", context_settings=CONTEXT_SETTINGS)
@click.argument("baseline", type=click.Path(path_type=str))
@click.argument("current", type=click.Path(path_type=str))
@click.option("--rtol", type=click.FloatRange(min=0.0), default=None,
              help="Relative tolerance of every metric  [default: 1e-06].")
@click.option("--atol", type=click.FloatRange(min=0.0), default=None,
              help="Absolute tolerance of every metric  [default: 0].")
@click.option("--tolerance", "tolerance_specs", multiple=True, metavar="NAME=RTOL[,ATOL]",
              help="Tolerance of one metric, e.g. stretch_l2=0.01 or flipped=0,2 (repeatable).")
@click.option("--ignore", multiple=True, metavar="NAME", help="Do not compare NAME (repeatable).")
@click.option("--all", "show_all", is_flag=True, help="List unchanged values too.")
def compare_command(baseline, current, rtol, atol, tolerance_specs, ignore, show_all):
    """Compare CURRENT metrics with BASELINE metrics.

    Either file holds one mesh's metrics (--metrics, 'hlle-uv metrics') or
    many (--summary, batch JSON lines); meshes are matched by input file
    name.  A metric regresses when it got worse by more than
    max(atol, rtol * |baseline|); improvements never regress.  Prints a
    table of what changed.  Exit codes: 0 within tolerance, 3 regression,
    1 unreadable input, 2 bad usage, 4 internal error (see docs/ci.md).
    """
    from hlle_uv.app import compare

    with Guard():
        specs = [compare.parse_tolerance(t) for t in tolerance_specs]
        rtol = compare.DEFAULT_RTOL if rtol is None else rtol
        atol = compare.DEFAULT_ATOL if atol is None else atol
        loaded = []
        for path in (baseline, current):
            with about(path):
                loaded.append(compare.load_entries(path))
        (base, base_single), (cur, cur_single) = loaded
        rows = compare.compare(base, cur, rtol=rtol, atol=atol,
                               tolerances={n: (r, a) for n, r, a in specs}, ignore=ignore,
                               single=base_single and cur_single)
    click.echo(compare.format_table(rows, show_all=show_all), nl=False)
    sys.exit(EXIT_GATE if any(r.regressed for r in rows) else EXIT_OK)


__all__ = ["compare_command"]
