"""One file's job: read a mesh, flatten it, write the textured result.

The map command runs it on its one input, the batch workers on each file
of a batch (:func:`hlle_uv.app.batch.work`), with the same options, so a
file's outputs are the same byte for byte either way.  It reports through
exceptions (:mod:`hlle_uv.errors`) and the ``hlle_uv`` logger and prints
nothing itself, but for the metrics JSON when it goes to stdout.
"""

from __future__ import annotations

import logging
from pathlib import Path

from hlle_uv.app.files import MESH_SUFFIXES
from hlle_uv.app.jsonio import json_text, write_json
from hlle_uv.app.outcomes import about
from hlle_uv.app.progress import StageProgress
from hlle_uv.errors import TopologyError, UsageError

log = logging.getLogger("hlle_uv")

def output_path(input_path, output):
    """The output mesh path: ``output``, or ``<input stem>.glb`` in the working folder.

    Raises
    ------
    UsageError
        ``output`` has a suffix other than ``.glb`` or ``.obj``.
    """
    if output is None:
        return Path.cwd() / (Path(input_path).stem + ".glb")
    out = Path(output)
    if out.suffix.lower() not in MESH_SUFFIXES:
        raise UsageError(f"unknown output format '{out.suffix}' (expected .glb or .obj)")
    return out


def map_file(input_path, output, *, texture_path, checker, texture_size, samples, seed, margin,
             refine="isometric", seams="never", seam_stretch=None, metrics_path=None, progress=None,
             pictures=None):
    """Flatten one file and write its outputs (checked before the mesh is read).

    Parameters
    ----------
    input_path : str or Path
    output : str or Path or None
        Output mesh (``.glb`` or ``.obj``); see :func:`output_path`.
    texture_path : str or None
        Image to attach; ``None``: a checker of ``checker`` squares per
        side, ``texture_size`` pixels.
    checker, texture_size : int
    samples, seed, margin, refine
        As :func:`hlle_uv.unwrap_atlas` takes them (margin ``"auto"``: 0.02 for one chart).
    seams : {"never", "auto"}
        ``"auto"``: a mesh one chart cannot hold is cut into an atlas
        (:func:`hlle_uv.atlas.unwrap_atlas`).
    seam_stretch : float, optional
        ``--max-stretch`` with ``seams="auto"``: the stretch charts are slit
        down to (default 1.1), and that an open surface's one chart may have.
    metrics_path : str, optional
        Also write the metrics JSON there (``"-"``: stdout, last).
    progress : callable, optional
        ``progress(stage, fraction, detail=None)`` with a ``close()``, such
        as :class:`hlle_uv.app.progress.StageProgress`; closed before
        anything goes to stdout.
    pictures : dict, optional
        Keyword arguments of :func:`hlle_uv.pictures.uvplot.picture_files`
        (``uv_plot_path``, ``color``, ``preview_path``, ``view``).

    Returns
    -------
    dict
        The metrics, with ``input``, ``output`` and ``texture`` added.
    """
    from hlle_uv import formats
    from hlle_uv.formats import texture

    progress = progress if progress is not None else StageProgress(enabled=False)
    pictures = pictures or {}
    out = output_path(input_path, output)
    image = _given_texture(texture_path, checker, texture_size)
    _check_files(input_path, out, texture_path=texture_path, image=image, pictures=pictures,
                 metrics_path=metrics_path)
    progress("load", 0.0)
    # Read before the checker and the pipeline's imports, so that a file
    # that cannot be read costs nothing more.  Cleaned once, by unwrap's
    # check, which words the same repair notes.
    mesh = formats.load_mesh(input_path, clean=False)
    if image is None:
        image = texture.checker_texture(squares=checker, size=texture_size)
    result = _flatten(mesh, input_path, out, image, progress=progress, seams=seams,
                      seam_stretch=seam_stretch, samples=samples, refine=refine, margin=margin,
                      seed=seed)
    # Reported only once the mesh is accepted, so a refusal stays one line.
    for note in result.mesh.repairs:
        log.warning("%s: %s", input_path, note)
    progress("write", 0.0)
    # Every file of the run is placed at once, all or none: an unwritable
    # picture or metrics file must not leave a mesh behind (or replace an
    # earlier one).
    outputs = _mesh_and_pictures(input_path, out, result, image, pictures)
    m = result.metrics
    m["input"] = str(input_path)
    m["output"] = str(out)
    m["texture"] = str(texture_path) if texture_path else f"checker {checker}x{checker} @ {texture_size}px"
    if metrics_path is not None and metrics_path != "-":
        outputs[Path(metrics_path)] = json_text(m).encode("utf-8")
    from hlle_uv.formats.atomic import write_all

    written = write_all(outputs)
    progress.close()
    if metrics_path == "-":
        write_json("-", m)
    log.info("wrote %s: %d vertices, %d samples, stretch_l2 %.4g, flipped %d, %.2f s",
             ", ".join(str(p) for p in written), m["n_vertices"], m["n_samples"],
             m["stretch_l2"], m["flipped"], m["seconds"]["total"])
    return m


def _flatten(mesh, input_path, out, image, *, progress, seams, seam_stretch, **options):
    """The map of ``mesh``: one chart, or (``seams="auto"``) an atlas where one cannot hold it
    or, given ``seam_stretch``, where one chart's stretch exceeds it."""
    from hlle_uv import formats, pipeline

    # Texels square on the surface; the metrics are measured on the
    # numbers the output file stores.
    arguments = {**options, "name": Path(input_path).name, "repairs": mesh.repairs,
                 "progress": progress, "aspect": image.aspect,
                 "store": lambda vertices, uv: formats.store_output(out, vertices, uv)}
    # The margin ("auto" or a fraction) means one chart's border to
    # pipeline.unwrap, and an atlas sizes its own border from it.
    try:
        result = pipeline.unwrap(mesh.vertices, mesh.faces, **arguments)
    except TopologyError:
        # The check stage decides: what one chart cannot hold is cut into
        # an atlas, unless --seams never keeps the refusal.
        if seams != "auto":
            raise
        from hlle_uv import atlas

        target = atlas.STRETCH_TARGET if seam_stretch is None else seam_stretch
        return atlas.unwrap_atlas(mesh.vertices, mesh.faces, stretch_target=target,
                                  required=seam_stretch is not None, texels=image.width,
                                  **arguments)
    if seams != "auto" or seam_stretch is None or result.metrics["stretch_l2"] <= seam_stretch:
        return result
    from hlle_uv import atlas

    # Seams are worth it only if they bring the map within the target; else
    # the cut-free map stands (and its gate reports the stretch).
    slit = atlas.unwrap_atlas(mesh.vertices, mesh.faces, stretch_target=seam_stretch,
                              required=True, announce=False, texels=image.width, **arguments)
    if not slit.metrics["stretch_l2"] <= seam_stretch:
        return result
    log.warning("%s: stretch_l2 %.4g above --max-stretch %g in one chart: slit into %d seam "
                "edges for %.4g", input_path, result.metrics["stretch_l2"], seam_stretch,
                slit.metrics["seams"], slit.metrics["stretch_l2"])
    return slit


def _given_texture(texture_path, checker, texture_size):
    """The texture the user gave, loaded; ``None`` for the checker, whose options are checked.

    The checker is drawn once the files are checked: a mistake should cost
    nothing.
    """
    from hlle_uv.formats import texture

    if texture_path is not None:
        with about(texture_path):
            return texture.load_texture(texture_path)
    texture.checker_options(squares=checker, size=texture_size)
    return None


def _check_files(input_path, out, *, texture_path, image, pictures, metrics_path):
    """Check every file the run reads and writes (see :mod:`hlle_uv.app.files`)."""
    from hlle_uv.app import files

    plan = (files.Plan().read(input_path, "mesh").read(texture_path, "texture"))
    suffix = image.suffix if image is not None else ".png"  # the checker's
    for path, role in zip(files.textured_mesh_files(out, suffix),
                          ("output mesh", "material file", "texture image")):
        plan.write(path, role)
    plan.write(pictures.get("uv_plot_path"), "UV plot")
    plan.write(pictures.get("preview_path"), "preview")
    plan.write(metrics_path, "metrics file")
    files.check_plan(plan)


def _mesh_and_pictures(input_path, out, result, image, pictures):
    """The bytes of the output mesh, its sidecars and the pictures, by path."""
    from hlle_uv import formats

    outputs = formats.stored_files(out, result.stored, result.mesh.faces, image)
    if pictures.get("uv_plot_path") or pictures.get("preview_path"):
        from hlle_uv.pictures.uvplot import picture_files

        outputs.update(picture_files(result.mesh.vertices, result.mesh.faces, result.uv,
                                     texture=image, name=Path(input_path).name,
                                     metrics=result.metrics, **pictures))
    return outputs


__all__ = ["map_file", "output_path"]
