"""``hlle-uv INPUT...``: flatten one mesh, or a batch of them.

One input runs here, in this process (:func:`hlle_uv.app.job.map_file`);
several inputs, a folder or --out-dir run a batch on worker processes or
a Dask cluster (:mod:`hlle_uv.app.batch`), one JSON line per file on
stdout.
"""

from __future__ import annotations

import logging
import os
import sys

import click

from hlle_uv._version import version as __version__
from hlle_uv.app import batch
from hlle_uv.app.gates import gate_exit_code, gate_failures
from hlle_uv.app.job import map_file
from hlle_uv.app.jsonio import json_line, write_json
from hlle_uv.app.outcomes import summary, worst_exit_code
from hlle_uv.app.progress import BatchProgress
from hlle_uv.cli.options import (
    CONTEXT_SETTINGS,
    gate_limits,
    gate_options,
    logging_options,
    parse_margin,
    parse_samples,
    picture_options,
    texture_options,
)
from hlle_uv.cli.runner import Guard, report, report_record, stage_progress
from hlle_uv.errors import HlleUvError, UsageError
from hlle_uv.options import RefineMode

log = logging.getLogger("hlle_uv")


@click.command(name="hlle-uv", context_settings=CONTEXT_SETTINGS)
@click.argument("inputs", metavar="INPUT...", nargs=-1, required=True,
                type=click.Path(path_type=str))
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
              help="Output .glb or .obj (default: <input stem>.glb here).")
@texture_options(texture_help="PNG or JPEG to attach (default: a generated checker).")
@click.option("--texture-size", type=click.IntRange(min=8, max=16384), default=1024,
              show_default=True, help="Pixel size of the generated checker.")
@click.option("--samples", callback=parse_samples, default="auto", show_default=True,
              help="Vertices HLLE runs on (N, 'all' or 'auto'); the rest are interpolated.")
@click.option("--refine", type=click.Choice(RefineMode.choices()),
              default="isometric", show_default=True,
              help="Post-process: untangle folds, then minimize stretch ('isometric'); "
                   "only untangle; or keep the raw HLLE map ('none').")
@click.option("--metrics", "metrics_path", default=None, metavar="FILE",
              help="Write the metrics as JSON to FILE ('-' for stdout).")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of the eigensolver's start vector.")
@click.option("--margin", callback=parse_margin, default="auto", show_default=True,
              metavar="F|auto",
              help="Free border of the unit square per side, a fraction F in [0, 0.5) or "
                   "'auto': 0.02 around one chart, 2 texels (half the 4-texel gap between "
                   "charts) around an atlas.")
@click.option("--seams", type=click.Choice(["auto", "never"]), default="auto", show_default=True,
              help="'auto': cut a closed, handled, multi-part or non-manifold mesh into "
                   "charts packed in one atlas (a note on stderr), slit further where "
                   "stretch stays above 1.1 or --max-stretch, and slit an open surface "
                   "whose one chart exceeds --max-stretch; 'never': refuse, never cut.")
@gate_options(valid_map_required=True)
@click.option("--out-dir", type=click.Path(file_okay=False), default=None,
              help="Batch: write OUT_DIR/<stem>.<format> per input (several inputs or a folder).")
@click.option("--format", "out_format", type=click.Choice(["glb", "obj"]), default="glb",
              show_default=True, help="Batch: output format.")
@click.option("-j", "--jobs", type=click.IntRange(min=1), default=1, show_default=True,
              help="Batch: worker processes.")
@click.option("--summary", "summary_path", default=None, metavar="FILE",
              help="Batch: also write a JSON summary to FILE (input of 'hlle-uv compare').")
@click.option("--dask", "dask_address", default=None, metavar="ADDRESS",
              help="Batch: run on the Dask cluster at ADDRESS (extra hlle-uv[dask]).")
@picture_options(uv_plot_help="Also draw the UV layout over the texture (PNG).",
                 color_help="Colour the UV plot's triangles by this distortion measure.",
                 preview_help="Also render the textured surface (PNG, 1024x1024).")
@logging_options(verbose=True)
@click.version_option(__version__, "--version", prog_name="hlle-uv")
def map_command(inputs, output, texture, checker, texture_size, samples, refine, metrics_path,
                seed, margin, seams, max_flipped, max_crossings, max_stretch, max_overlap, out_dir,
                out_format, jobs, summary_path, dask_address, uv_plot_path, uv_plot_color, preview_path,
                view, verbose, level):
    """Flatten the triangle mesh INPUT: one cut-free UV chart, or an atlas.

    An open surface of genus 0 becomes one chart without cuts; a closed,
    handled, multi-part or non-manifold mesh is cut into charts packed in
    one texture (--seams never refuses it instead).

    Writes OUTPUT (.glb, or .obj + .mtl + image) with texture coordinates
    and the texture attached.  Several inputs, a folder or --out-dir run a
    batch: one JSON line per file on stdout (see docs/ci.md).  Exit codes:
    0 success, 1 bad input, 2 bad usage, 3 gate exceeded (by default a
    flipped triangle or crossing boundary edges; the output is still
    written), 4 solver failure (a batch exits with the largest code of its
    files; see docs/cli.md).
    """
    limits = gate_limits(max_flipped, max_crossings, max_stretch, max_overlap)
    # The per-file options of map_file: a batch forwards exactly these to
    # every file, so a new per-file option only needs adding here.
    options = {"texture_path": texture, "checker": checker, "texture_size": texture_size,
                   "samples": samples, "refine": refine, "seed": seed, "margin": margin,
                   "seams": seams, "seam_stretch": max_stretch}
    pictures = {"uv_plot_path": uv_plot_path, "color": uv_plot_color, "preview_path": preview_path,
                    "view": view}
    if out_dir is not None or len(inputs) > 1 or os.path.isdir(inputs[0]):
        if uv_plot_path is not None or preview_path is not None:
            sys.exit(report(UsageError("--uv-plot and --preview take one input "
                                       "(use 'hlle-uv plot' on the batch's outputs)")))
        sys.exit(_run_batch(inputs, out_dir, output=output, metrics_path=metrics_path,
                            out_format=out_format, jobs=jobs, summary_path=summary_path,
                            dask_address=dask_address, options=options, gates=limits,
                            level=level, verbose=verbose))
    if summary_path is not None or dask_address is not None:
        sys.exit(report(UsageError("--summary and --dask need a batch (--out-dir)")))
    sys.exit(_run_one(inputs[0], output, metrics_path=metrics_path, options=options,
                      pictures=pictures, gates=limits, level=level))


def _run_one(input_path, output, *, metrics_path, options, pictures, gates, level):
    """The single-file mode of the map command; returns the exit code."""
    progress = stage_progress(level)
    with Guard(input_path, level=level, cleanup=progress.close):
        metrics = map_file(input_path, output, metrics_path=metrics_path, progress=progress,
                           pictures=pictures, **options)
        failures = gate_failures(metrics, **gates)
        if failures:
            click.echo(f"hlle-uv: gate: {input_path}: {'; '.join(failures)}", err=True)
    progress.close()
    return gate_exit_code(failures)


def _run_batch(inputs, out_dir, *, output, metrics_path, out_format, jobs, summary_path,
               dask_address, options, gates, level, verbose):
    """The batch mode of the map command; returns the exit code."""
    with Guard(scope="batch", level=level) as guard:
        if output is not None or metrics_path is not None:
            raise UsageError("-o and --metrics take one input; a batch writes to --out-dir "
                             "and --summary")
        if out_dir is None:
            raise UsageError("several inputs (or a folder) need --out-dir")
        # Workers log warnings (repairs) only: their per-file info lines
        # would garble the progress bar; -v brings them back.
        worker_level = level if verbose else max(level, logging.WARNING)
        tasks = batch.prepare(inputs, out_dir, fmt=out_format, options=options, gates=gates,
                              log_level=worker_level, summary_path=summary_path)
        progress = BatchProgress(len(tasks),
                                 enabled=sys.stderr.isatty() and level <= logging.INFO)
        # From here Ctrl-C is reported once the bar is cleared: the workers
        # are stopped and their temporary files removed; files already
        # complete stay, no summary is written.
        guard.cleanup = progress.clear
        records = _run_tasks(tasks, jobs=jobs, dask_address=dask_address, progress=progress)
        progress.clear()
        guard.cleanup = None
        code = worst_exit_code(records)
        if summary_path is not None:
            try:
                write_json(summary_path, summary(records, version=__version__))
            except HlleUvError as exc:
                code = max(code, report(exc))
        counts = summary(records, version=__version__)["counts"]
        log.info("batch: %d files, %d ok, %d over a gate, %d failed; exit code %d",
                 len(records), counts["ok"], counts["gate"], counts["error"], code)
    return code


def _run_tasks(tasks, *, jobs, dask_address, progress):
    """Run a batch's tasks, each record on stdout in task order; the records."""

    def emit(record):
        progress.clear()
        report_record(record)
        click.echo(json_line(record))
        progress.draw()

    if dask_address is not None:
        from hlle_uv.app.dask import run_dask

        return run_dask(tasks, address=dask_address, emit=emit, on_done=progress)
    from hlle_uv.app.pool import run_pool

    return run_pool(tasks, jobs=jobs, emit=emit, on_done=progress)


__all__ = ["map_command"]
