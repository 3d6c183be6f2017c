"""``hlle-uv metrics MESH...``: the metrics of maps that already exist, from any tool."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click

from hlle_uv._version import version as __version__
from hlle_uv.app.gates import gate_failures
from hlle_uv.app.jsonio import write_json
from hlle_uv.app.outcomes import error_fields, gate_fields, new_record, summary, worst_exit_code
from hlle_uv.cli.options import CONTEXT_SETTINGS, gate_limits, gate_options, logging_options
from hlle_uv.cli.runner import Guard, report, report_record
from hlle_uv.errors import HlleUvError


@click.command("metrics", context_settings=CONTEXT_SETTINGS)
@click.argument("meshes", metavar="MESH...", nargs=-1, required=True, type=click.Path(path_type=str))
@click.option("-o", "--output", default="-", show_default=True,
              help="Write the JSON to FILE ('-' for stdout).")
@click.option("--coverage-resolution", type=click.IntRange(min=16, max=16384), default=1024,
              show_default=True, help="Texels per side of the uv_fill / overlap grid.")
@gate_options(valid_map_required=False)
@logging_options(verbose=False)
def metrics_command(meshes, output, coverage_resolution, max_flipped, max_crossings,
                    max_stretch, max_overlap):
    """Metrics of meshes that already have UVs, from any tool.

    MESH is an OBJ with vt (seams allowed) or a GLB/glTF with TEXCOORD_0.
    Writes the --metrics JSON schema plus seams and charts; for several
    meshes a summary that 'hlle-uv compare' reads.  Exit codes: 0, 1 bad
    input, 3 gate exceeded, 4 internal failure (the largest over meshes).
    """
    from hlle_uv.app import files

    limits = gate_limits(max_flipped, max_crossings, max_stretch, max_overlap)
    with Guard():
        plan = files.Plan().write(output, "metrics file")
        for path in meshes:
            plan.read(path, "mesh")
        files.check_plan(plan)
        records = [_measure(path, coverage_resolution=coverage_resolution, gates=limits)
                   for path in meshes]
        code = worst_exit_code(records)
        if len(records) == 1:
            data = records[0]["metrics"]
        else:
            data = summary(records, version=__version__)
        if data is not None:
            try:
                write_json(output, data)
            except HlleUvError as exc:
                code = max(code, report(exc))
    sys.exit(code)


def _measure(path, *, coverage_resolution, gates):
    """One mesh's record; its stderr line when it is not ``ok``."""
    from hlle_uv import formats
    from hlle_uv.metrics import uvmesh as uvstats

    record = new_record(path)
    start = time.perf_counter()
    try:
        read = formats.read_uv_mesh(path)
        m = uvstats.uv_mesh_metrics(read.vertices, read.faces, read.corner_uv,
                                    name=Path(path).name,
                                    coverage_resolution=coverage_resolution,
                                    aspect=read.texture.aspect if read.texture else 1.0)
        m["input"] = str(path)
        record.update(metrics=m, **gate_fields(gate_failures(m, **gates)))
    except Exception as exc:  # noqa: BLE001 - one bad mesh must not stop the others
        record.update(error_fields(exc))
    record["seconds"] = round(time.perf_counter() - start, 4)
    report_record(record)
    return record


__all__ = ["metrics_command"]
