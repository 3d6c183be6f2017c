"""``hlle-uv plot MESH_WITH_UVS``: pictures of a map that already exists, from any tool."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import click

from hlle_uv.app.outcomes import about
from hlle_uv.cli.options import CONTEXT_SETTINGS, logging_options, picture_options, texture_options
from hlle_uv.cli.runner import Guard
from hlle_uv.errors import EXIT_OK

log = logging.getLogger("hlle_uv")


@click.command("plot", context_settings=CONTEXT_SETTINGS)
@click.argument("mesh", metavar="MESH_WITH_UVS", type=str)
@picture_options(
    uv_plot_help="UV layout picture (default: <mesh stem>.uv.png here, unless --preview alone).",
    color_help="Colour the triangles by this distortion measure.",
    preview_help="Textured rendering (default: <mesh stem>.preview.png here, unless --uv-plot "
                 "alone).")
@texture_options(
    texture_help="PNG or JPEG to show (default: the file's own texture, else a checker).")
@click.option("--size", type=click.IntRange(min=64, max=8192), default=1024, show_default=True,
              help="Pixel size of the plot area and of the preview.")
@logging_options(verbose=False)
def plot_command(mesh, uv_plot_path, uv_plot_color, preview_path, view, texture, checker, size):
    """Pictures of a mesh that already has UVs, from hlle-uv or any other tool.

    MESH_WITH_UVS is an OBJ with vt (seams allowed) or a GLB/glTF with
    TEXCOORD_0.  Writes the UV plot and the preview (both by default).
    Exit codes: 0 success, 1 bad input or unwritable file, 2 bad usage,
    4 internal failure.
    """
    from hlle_uv import formats
    from hlle_uv.formats import texture as textures
    from hlle_uv.metrics import uvmesh as uvstats
    from hlle_uv.pictures.uvplot import save_pictures

    if uv_plot_path is None and preview_path is None:
        stem = Path(mesh).stem
        uv_plot_path, preview_path = f"{stem}.uv.png", f"{stem}.preview.png"
    with Guard(mesh):
        from hlle_uv.app import files

        plan = files.Plan().read(mesh, "mesh").read(texture, "texture")
        plan.write(uv_plot_path, "UV plot").write(preview_path, "preview")
        files.check_plan(plan)
        if texture is not None:
            with about(texture):
                image = textures.load_texture(texture)
        read = formats.read_uv_mesh(mesh)
        if texture is None:
            # The file's own image (a GLB's, an OBJ's map_Kd), else a checker.
            image = read.texture or textures.checker_texture(squares=checker, size=1024)
        vertices, faces, corner_uv = read.vertices, read.faces, read.corner_uv
        # Other tools split vertices at seams; welding restores the surface,
        # so normals are smooth across seams and seams show as UV cuts only.
        vertices, faces = uvstats.weld(vertices, faces)
        metrics = uvstats.uv_mesh_metrics(vertices, faces, corner_uv, name=Path(mesh).name,
                                          coverage_resolution=256, aspect=image.aspect)
        written = save_pictures(vertices, faces, corner_uv, uv_plot_path=uv_plot_path,
                                preview_path=preview_path, texture=image, color=uv_plot_color,
                                view=view, name=Path(mesh).name, metrics=metrics, size=size)
    log.info("wrote %s", ", ".join(str(p) for p in written))
    sys.exit(EXIT_OK)


__all__ = ["plot_command"]
