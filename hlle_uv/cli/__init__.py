"""The ``hlle-uv`` command: a thin layer over :func:`hlle_uv.unwrap`.

Logs and progress go to stderr, metrics JSON to a file or stdout.  Every
failure is one line on stderr and an exit code from
:mod:`hlle_uv.errors`; no traceback unless ``-vv`` asks for one.
"""

from __future__ import annotations

import json
import logging
import math
import os
import sys
import time
from pathlib import Path

# One BLAS thread unless the user says otherwise, set before numpy loads:
# the sparse solvers and small dense products of hlle-uv gain nothing from
# BLAS threads, and on a busy machine every threaded call waits for a time
# slice of every thread, which costs more than a small product itself.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import click  # noqa: E402

from hlle_uv import __version__  # noqa: E402
from hlle_uv.errors import EXIT_GATE, EXIT_INPUT, EXIT_SOLVER, EXIT_USAGE, HlleUvError, InputError, UsageError

log = logging.getLogger("hlle_uv")

OUTPUT_SUFFIXES = (".glb", ".obj")

# Spelled out rather than imported so that --help stays instant; a test
# checks they match hlle_uv.pictures.uvplot.COLOR_MEASURES and hlle_uv.pictures.render.VIEWS.
PLOT_COLORS = ("stretch", "conformal", "area")
PLOT_VIEWS = ("three-quarter", "front", "back", "left", "right", "top", "bottom")


def _configure_logging(verbose, quiet):
    level = logging.INFO + 10 * (quiet - verbose)
    level = min(max(level, logging.DEBUG), logging.CRITICAL)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("hlle-uv: %(message)s"))
    log.handlers[:] = [handler]
    log.setLevel(level)
    log.propagate = False
    # Library warnings (numpy's RuntimeWarning) are not
    # for users: with -vv they are one debug line each, otherwise silent.
    # Failures are reported by the stages themselves.
    logging.captureWarnings(True)
    warnings_log = logging.getLogger("py.warnings")
    warnings_handler = logging.StreamHandler(sys.stderr)
    warnings_handler.setFormatter(logging.Formatter("hlle-uv: debug: %(message)s"))
    warnings_log.handlers[:] = [warnings_handler]
    warnings_log.setLevel(logging.DEBUG if level <= logging.DEBUG else logging.CRITICAL + 1)
    warnings_log.propagate = False
    return level


class _Progress:
    """Stage, share of stages done and elapsed seconds on one updating stderr line.

    Only on a terminal.  The share counts stages in the order of
    ``pipeline.STAGES`` between loading and writing; stages that do not
    run on an input are passed over.
    """

    def __init__(self, enabled):
        self.enabled = enabled
        self._shown = False
        self._start = None

    def __call__(self, stage, fraction, detail=None):
        if not self.enabled:
            return
        from hlle_uv.pipeline import STAGES

        order = ("load",) + STAGES + ("write",)
        if self._start is None:
            self._start = time.perf_counter()
        position = order.index(stage) if stage in order else len(order) - 1
        percent = 100.0 * (position + min(max(fraction, 0.0), 1.0)) / len(order)
        state = " done" if fraction >= 1.0 else (f": {detail}" if detail else " ...")
        elapsed = time.perf_counter() - self._start
        click.echo(f"\r\033[Khlle-uv: [{percent:3.0f}% {elapsed:5.1f} s] {stage}{state}",
                   err=True, nl=False)
        self._shown = True

    def close(self):
        if self._shown:
            click.echo("\r\033[K", err=True, nl=False)
            self._shown = False


def jsonable(value):
    """Metrics with non-finite floats as ``null`` (JSON has no infinity)."""
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def json_text(data):
    """The JSON text hlle-uv writes: indented, sorted keys, non-finite floats as null."""
    return json.dumps(jsonable(data), indent=2, sort_keys=True) + "\n"


def write_json(target, data):
    """Write JSON to a path atomically, or to stdout for ``-``."""
    text = json_text(data)
    if target == "-":
        try:
            sys.stdout.write(text)
            sys.stdout.flush()
        except OSError as exc:
            sys.stdout = open(os.devnull, "w")  # see run(): stdout is gone
            raise InputError(f"cannot write to standard output: {exc.strerror or exc}") from exc
        return
    from hlle_uv.formats.atomic import write_bytes

    write_bytes(target, text.encode("utf-8"))


def _parse_samples(ctx, param, value):
    if value is None or value in ("all", "auto"):
        return value or "auto"
    try:
        count = int(value)
    except ValueError:
        raise click.BadParameter("expected a whole number, 'all' or 'auto'") from None
    if count < 50:
        raise click.BadParameter("must be at least 50")
    return count


def _png_path(ctx, param, value):
    # Checked at parse time: a typo should not cost a whole unwrap first.
    if value is not None and Path(value).suffix.lower() != ".png":
        raise click.BadParameter(f"'{value}' must end in .png")
    return value


def _output_path(input_path, output):
    if output is None:
        return Path.cwd() / (Path(input_path).stem + ".glb")
    out = Path(output)
    if out.suffix.lower() not in OUTPUT_SUFFIXES:
        raise UsageError(f"unknown output format '{out.suffix}' (expected .glb or .obj)")
    return out


def gate_options(*, valid_map_required):
    """The quality gates shared by the map and metrics commands.

    Exceeding one gives exit code 3; any output is still written.  With
    ``valid_map_required`` (the map command) a map with a flipped triangle
    or a boundary crossing is not a valid texture map, so those two gates
    default to 0; ``metrics`` inspects other tools' maps and gates nothing
    unless asked.
    """
    zero = 0 if valid_map_required else None
    shown = {"show_default": True} if valid_map_required else {}

    def decorate(command):
        for option in reversed([
            click.option("--max-flipped", type=click.IntRange(min=0), default=zero, **shown,
                         help="Gate: exit 3 when more triangles are flipped (output still "
                              "written)."),
            click.option("--max-crossings", type=click.IntRange(min=0), default=zero, **shown,
                         help="Gate: exit 3 when more pairs of boundary edges cross (output "
                              "still written)."),
            click.option("--max-stretch", type=click.FloatRange(min=1.0), default=None,
                         help="Gate: exit 3 when stretch_l2 is larger (output still written)."),
            click.option("--max-overlap", type=click.FloatRange(min=0.0, max=1.0), default=None,
                         help="Gate: exit 3 when overlap is larger (output still written)."),
        ]):
            command = option(command)
        return command

    return decorate


@click.command(name="hlle-uv", context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("inputs", metavar="INPUT...", nargs=-1, required=True,
                type=click.Path(path_type=str))
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
              help="Output .glb or .obj (default: <input stem>.glb here).")
@click.option("--texture", default=None, metavar="FILE",
              help="PNG or JPEG to attach (default: a generated checker).")
@click.option("--checker", type=click.IntRange(min=1), default=8, show_default=True,
              help="Squares per side of the generated checker.")
@click.option("--texture-size", type=click.IntRange(min=8, max=16384), default=1024,
              show_default=True, help="Pixel size of the generated checker.")
@click.option("--samples", callback=_parse_samples, default="auto", show_default=True,
              help="Vertices HLLE runs on (N, 'all' or 'auto'); the rest are interpolated.")
@click.option("--refine", type=click.Choice(["isometric", "untangle", "none"]),
              default="isometric", show_default=True,
              help="Post-process: untangle folds, then minimize stretch ('isometric'); "
                   "only untangle; or keep the raw HLLE map ('none').")
@click.option("--metrics", "metrics_path", default=None, metavar="FILE",
              help="Write the metrics as JSON to FILE ('-' for stdout).")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of the eigensolver's start vector.")
@click.option("--margin", type=click.FloatRange(min=0.0, max=0.5, max_open=True),
              default=0.02, show_default=True, help="Free border of the unit square per side.")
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
@click.option("--uv-plot", "uv_plot_path", type=click.Path(dir_okay=False), default=None,
              metavar="FILE.png", callback=_png_path, help="Also draw the UV layout over the texture (PNG).")
@click.option("--uv-plot-color", type=click.Choice(PLOT_COLORS), default=None,
              help="Colour the UV plot's triangles by this distortion measure.")
@click.option("--preview", "preview_path", type=click.Path(dir_okay=False), default=None,
              metavar="FILE.png", callback=_png_path, help="Also render the textured surface (PNG, 1024x1024).")
@click.option("--view", type=click.Choice(PLOT_VIEWS), default="three-quarter",
              show_default=True, help="Camera of --preview.")
@click.option("-v", "--verbose", count=True, help="More log output (-vv: debug).")
@click.option("-q", "--quiet", count=True, help="Less log output (-q: warnings only).")
@click.version_option(__version__, "--version", prog_name="hlle-uv")
def map_command(inputs, output, texture, checker, texture_size, samples, refine, metrics_path,
                seed, margin, max_flipped, max_crossings, max_stretch, max_overlap, out_dir,
                out_format, jobs, summary_path, dask_address, uv_plot_path, uv_plot_color, preview_path,
                view, verbose, quiet):
    """Flatten the open triangle mesh INPUT into one cut-free UV chart.

    Writes OUTPUT (.glb, or .obj + .mtl + image) with texture coordinates
    and the texture attached.  Several inputs, a folder or --out-dir run a
    batch: one JSON line per file on stdout (see docs/ci.md).  Exit codes:
    0 success, 1 bad input, 2 bad usage, 3 gate exceeded (by default a
    flipped triangle or crossing boundary edges; the output is still
    written), 4 solver failure (a batch exits with the largest code of its
    files; see docs/cli.md).
    """
    level = _configure_logging(verbose, quiet)
    gates = dict(max_flipped=max_flipped, max_crossings=max_crossings, max_stretch=max_stretch,
                 max_overlap=max_overlap)
    # The per-file options of _run: a batch forwards exactly these to every
    # file, so a new per-file option only needs adding here.
    options = dict(texture_path=texture, checker=checker, texture_size=texture_size,
                   samples=samples, refine=refine, seed=seed, margin=margin)
    pictures = dict(uv_plot_path=uv_plot_path, color=uv_plot_color, preview_path=preview_path,
                    view=view)
    if out_dir is not None or len(inputs) > 1 or os.path.isdir(inputs[0]):
        if uv_plot_path is not None or preview_path is not None:
            click.echo("hlle-uv: error: --uv-plot and --preview take one input "
                       "(use 'hlle-uv plot' on the batch's outputs)", err=True)
            sys.exit(EXIT_USAGE)
        sys.exit(_run_batch(inputs, out_dir, output=output, metrics_path=metrics_path,
                            out_format=out_format, jobs=jobs, summary_path=summary_path,
                            dask_address=dask_address, options=options, gates=gates,
                            level=level, verbose=verbose))
    input_path = inputs[0]
    if summary_path is not None or dask_address is not None:
        click.echo("hlle-uv: error: --summary and --dask need a batch (--out-dir)", err=True)
        sys.exit(EXIT_USAGE)
    progress = _Progress(enabled=sys.stderr.isatty() and level <= logging.INFO)
    try:
        metrics = _run(input_path, output, metrics_path=metrics_path, progress=progress,
                       pictures=pictures, **options)
        code = _gate_code(input_path, metrics, gates)
    except HlleUvError as exc:
        progress.close()
        where = getattr(exc, "path", None) or input_path
        click.echo(f"hlle-uv: error: {where}: {exc}", err=True)
        sys.exit(exc.exit_code)
    except (MemoryError, RecursionError) as exc:
        progress.close()
        click.echo(f"hlle-uv: error: {input_path}: out of resources ({type(exc).__name__})", err=True)
        sys.exit(EXIT_SOLVER)
    except KeyboardInterrupt:
        progress.close()
        click.echo("hlle-uv: interrupted", err=True)
        sys.exit(130)
    except Exception as exc:  # noqa: BLE001 - the user never sees a traceback
        progress.close()
        if level <= logging.DEBUG:
            raise
        click.echo(f"hlle-uv: internal error: {input_path}: {type(exc).__name__}: {exc} "
                   "(run with -vv for details)", err=True)
        sys.exit(EXIT_SOLVER)
    progress.close()
    sys.exit(code)


def _run(input_path, output, *, texture_path, checker, texture_size, samples,
         metrics_path, seed, margin, progress, refine="isometric", pictures=None):
    """Flatten one file and write its outputs.

    ``pictures`` (single-file runs only) holds the keyword arguments of
    :func:`hlle_uv.pictures.uvplot.save_pictures` from --uv-plot, --uv-plot-color,
    --preview and --view.

    Returns
    -------
    dict
        The metrics (also written to ``metrics_path`` when given).
    """
    # Imported here so that --help and --version stay instant.
    from hlle_uv.app import files
    from hlle_uv import formats as io
    from hlle_uv.formats import texture

    out = _output_path(input_path, output)
    if texture_path is not None:
        try:
            image = texture.load_texture(texture_path)
        except HlleUvError as exc:
            exc.path = texture_path
            raise
    else:
        texture.checker_options(squares=checker, size=texture_size)
        image = None  # drawn once the plan holds: a mistake should cost nothing
    pictures = pictures or {}
    plan = (files.Plan().read(input_path, "mesh").read(texture_path, "texture"))
    suffix = image.suffix if image is not None else ".png"  # the checker's
    for path, role in zip(files.textured_mesh_files(out, suffix),
                          ("output mesh", "material file", "texture image")):
        plan.write(path, role)
    plan.write(pictures.get("uv_plot_path"), "UV plot")
    plan.write(pictures.get("preview_path"), "preview")
    plan.write(metrics_path, "metrics file")
    files.check_plan(plan)
    progress("load", 0.0)
    # Read before the checker and the pipeline's imports, so that a file
    # that cannot be read costs nothing more.  Cleaned once, by unwrap's
    # check, which words the same repair notes.
    mesh = io.load_mesh(input_path, clean=False)
    if image is None:
        image = texture.checker_texture(squares=checker, size=texture_size)
    from hlle_uv import pipeline

    # Texels square on the surface; the metrics are measured on the
    # numbers the output file stores.
    result = pipeline.unwrap(
        mesh.vertices, mesh.faces, samples=samples, refine=refine, margin=margin, seed=seed,
        name=Path(input_path).name, repairs=mesh.repairs, progress=progress,
        aspect=image.aspect, store=lambda vertices, uv: io.store_output(out, vertices, uv))
    # Reported only once the mesh is accepted, so a refusal stays one line.
    for note in result.mesh.repairs:
        log.warning("%s: %s", input_path, note)
    progress("write", 0.0)
    # Every file of the run is placed at once, all or none: an unwritable
    # picture or metrics file must not leave a mesh behind (or replace an
    # earlier one).
    outputs = io.stored_files(out, result.stored, result.mesh.faces, image)
    m = result.metrics
    if pictures.get("uv_plot_path") or pictures.get("preview_path"):
        from hlle_uv.pictures.uvplot import picture_files

        outputs.update(picture_files(result.mesh.vertices, result.mesh.faces, result.uv,
                                     texture=image, name=Path(input_path).name, metrics=m,
                                     **pictures))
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



def _gate_code(input_path, metrics, gates):
    """EXIT_GATE (after one stderr line) when a quality gate is exceeded."""
    from hlle_uv.app.batch import gate_failures

    failures = gate_failures(metrics, **gates)
    if not failures:
        return 0
    click.echo(f"hlle-uv: gate: {input_path}: {'; '.join(failures)}", err=True)
    return EXIT_GATE


def _json_line(record):
    return json.dumps(jsonable(record), sort_keys=True, allow_nan=False)


def _check_batch_files(tasks, *, texture_path, summary_path):
    """A batch's outputs against its inputs, the texture and the summary.

    batch.plan has refused outputs that collide by name; this adds the
    texture (which an OBJ's image would replace) and the summary.  Folders
    are checked after --out-dir is made, by the writers.
    """
    from hlle_uv.app import files
    from hlle_uv.formats import texture

    suffix = ".png"  # the checker's
    if texture_path is not None:
        try:
            suffix = texture.load_texture(texture_path).suffix
        except HlleUvError as exc:
            raise type(exc)(f"{texture_path}: {exc}") from exc
    plan = files.Plan().read(texture_path, "texture")
    for task in tasks:
        plan.read(task.input, "mesh")
    for task in tasks:
        for path in files.textured_mesh_files(task.output, suffix)[1:]:
            plan.write(path, f"sidecar of {task.output}")
    for task in tasks:
        plan.write(task.output, "output")
    plan.write(summary_path, "summary")
    files.check_plan(plan, folders=False)  # --out-dir may not exist yet


def _run_batch(inputs, out_dir, *, output, metrics_path, out_format, jobs, summary_path,
               dask_address, options, gates, level, verbose):
    """The batch mode of the main command; returns the exit code."""
    from hlle_uv.app import batch
    from hlle_uv import formats as io

    def fail(exc):
        click.echo(f"hlle-uv: error: {exc}", err=True)
        return exc.exit_code

    if output is not None or metrics_path is not None:
        return fail(UsageError("-o and --metrics take one input; a batch writes to --out-dir "
                               "and --summary"))
    if out_dir is None:
        return fail(UsageError("several inputs (or a folder) need --out-dir"))
    # Workers log warnings (repairs) only: their per-file info lines would
    # garble the progress bar; -v brings them back.
    worker_level = level if verbose else max(level, logging.WARNING)
    try:
        files = batch.expand_inputs(inputs, suffixes=io.MESH_SUFFIXES)
        tasks = batch.plan(files, out_dir, fmt=out_format, options=options, gates=gates,
                           log_level=worker_level)
        _check_batch_files(tasks, texture_path=options.get("texture_path"),
                           summary_path=summary_path)
        try:
            Path(out_dir).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"cannot create {out_dir}: {exc.strerror or exc}") from None
        from hlle_uv.app import files

        files.check_plan(files.Plan().write(summary_path, "summary"))
    except HlleUvError as exc:
        return fail(exc)

    progress = batch.Progress(len(tasks), enabled=sys.stderr.isatty() and level <= logging.INFO)

    def emit(record):
        progress.clear()
        if record["status"] != "ok":
            kind = "gate" if record["status"] == "gate" else "error"
            click.echo(f"hlle-uv: {kind}: {record['input']}: {record['error']}", err=True)
        click.echo(_json_line(record))
        progress.draw()

    try:
        if dask_address is not None:
            records = batch.run_dask(tasks, address=dask_address, emit=emit, on_done=progress)
        else:
            records = batch.run_pool(tasks, jobs=jobs, emit=emit, on_done=progress)
    except HlleUvError as exc:
        progress.clear()
        return fail(exc)
    except KeyboardInterrupt:
        # Workers are stopped and their temporary files removed; files
        # already complete stay, no summary is written.
        progress.clear()
        click.echo("hlle-uv: interrupted", err=True)
        return batch.EXIT_INTERRUPTED
    except Exception as exc:  # noqa: BLE001 - the user never sees a traceback
        progress.clear()
        if level <= logging.DEBUG:
            raise
        click.echo(f"hlle-uv: internal error: batch: {type(exc).__name__}: {exc} "
                   "(run with -vv for details)", err=True)
        return EXIT_SOLVER
    progress.clear()
    code = batch.worst_exit_code(records)
    if summary_path is not None:
        try:
            write_json(summary_path, batch.summary(records, version=__version__))
        except HlleUvError as exc:
            fail(exc)
            code = max(code, exc.exit_code)
    counts = batch.summary(records, version=__version__)["counts"]
    log.info("batch: %d files, %d ok, %d over a gate, %d failed; exit code %d",
             len(records), counts["ok"], counts["gate"], counts["error"], code)
    return code


class _Cli(click.Group):
    """``hlle-uv``: a subcommand by name, otherwise the map command.

    ``hlle-uv INPUT... [OPTIONS]`` keeps working without a subcommand word;
    a mesh file named like a subcommand needs a path (``./metrics``).
    """

    def __init__(self, *, default, **kwargs):
        super().__init__(**kwargs)
        self.default_command = default

    def main(self, args=None, prog_name=None, standalone_mode=True, **extra):
        """Dispatch, and report click's own errors in one line, like ours.

        Returns the exit code where ``standalone_mode`` is false; otherwise
        exits with it.
        """
        argv = list(sys.argv[1:] if args is None else args)
        prog_name = prog_name or self.name
        if argv and argv[0] in self.commands:
            command, call = self, super().main
        else:
            # --help and --version go to the map command too, whose help
            # lists the subcommands.
            names = ", ".join(f"'hlle-uv {n}'" for n in self.list_commands(None))
            self.default_command.epilog = f"Other commands: {names} (each has --help)."
            command, call = self.default_command, self.default_command.main
        try:
            code = call(argv, prog_name=prog_name, standalone_mode=False, **extra)
        except click.exceptions.UsageError as exc:
            hint = " (see 'hlle-uv --help')" if exc.ctx is None or exc.ctx.command is command \
                else f" (see 'hlle-uv {exc.ctx.command.name} --help')"
            click.echo(f"hlle-uv: error: {exc.format_message().rstrip('.')}{hint}", err=True)
            code = exc.exit_code
        except click.ClickException as exc:
            click.echo(f"hlle-uv: error: {exc.format_message()}", err=True)
            code = exc.exit_code
        except click.exceptions.Abort:
            click.echo("hlle-uv: interrupted", err=True)
            code = 130
        code = code if isinstance(code, int) else 0
        if standalone_mode:
            sys.exit(code)
        return code


_SETTINGS = {"help_option_names": ["-h", "--help"]}


@click.command("metrics", context_settings=_SETTINGS)
@click.argument("meshes", metavar="MESH...", nargs=-1, required=True, type=click.Path(path_type=str))
@click.option("-o", "--output", default="-", show_default=True,
              help="Write the JSON to FILE ('-' for stdout).")
@click.option("--coverage-resolution", type=click.IntRange(min=16, max=16384), default=1024,
              show_default=True, help="Texels per side of the uv_fill / overlap grid.")
@gate_options(valid_map_required=False)
@click.option("-q", "--quiet", count=True, help="Less log output.")
def metrics_command(meshes, output, coverage_resolution, max_flipped, max_crossings,
                    max_stretch, max_overlap, quiet):
    """Metrics of meshes that already have UVs, from any tool.

    MESH is an OBJ with vt (seams allowed) or a GLB/glTF with TEXCOORD_0.
    Writes the --metrics JSON schema plus seams and charts; for several
    meshes a summary that 'hlle-uv compare' reads.  Exit codes: 0, 1 bad
    input, 3 gate exceeded, 4 internal failure (the largest over meshes).
    """
    from hlle_uv.app import batch
    from hlle_uv.app import files
    from hlle_uv import formats as io
    from hlle_uv.metrics import uvmesh as uvstats

    _configure_logging(0, quiet)
    gates = dict(max_flipped=max_flipped, max_crossings=max_crossings, max_stretch=max_stretch,
                 max_overlap=max_overlap)
    plan = files.Plan().write(output, "metrics file")
    for path in meshes:
        plan.read(path, "mesh")
    try:
        files.check_plan(plan)
    except HlleUvError as exc:
        click.echo(f"hlle-uv: error: {exc}", err=True)
        sys.exit(exc.exit_code)
    records = []
    for path in meshes:
        record = {"input": path, "output": None, "status": "error", "error": None,
                  "metrics": None, "exit_code": EXIT_SOLVER}
        start = time.perf_counter()
        try:
            read = io.read_uv_mesh(path)
            m = uvstats.uv_mesh_metrics(read.vertices, read.faces, read.corner_uv,
                                        name=Path(path).name,
                                        coverage_resolution=coverage_resolution,
                                        aspect=read.texture.aspect if read.texture else 1.0)
            m["input"] = str(path)
            failures = batch.gate_failures(m, **gates)
            record.update(metrics=m, status="gate" if failures else "ok",
                          exit_code=EXIT_GATE if failures else 0,
                          error="; ".join(failures) or None)
        except HlleUvError as exc:
            record.update(exit_code=exc.exit_code, error=str(exc))
        except (MemoryError, RecursionError) as exc:
            record.update(error=f"out of resources ({type(exc).__name__})")
        except Exception as exc:  # noqa: BLE001 - the user never sees a traceback
            record.update(error=f"internal error: {type(exc).__name__}: {exc}")
        record["seconds"] = round(time.perf_counter() - start, 4)
        if record["status"] != "ok":
            kind = "gate" if record["status"] == "gate" else "error"
            click.echo(f"hlle-uv: {kind}: {path}: {record['error']}", err=True)
        records.append(record)
    code = batch.worst_exit_code(records)
    if len(records) == 1:
        data = records[0]["metrics"]
    else:
        data = batch.summary(records, version=__version__)
    if data is not None:
        try:
            write_json(output, data)
        except HlleUvError as exc:
            click.echo(f"hlle-uv: error: {exc}", err=True)
            code = max(code, exc.exit_code)
    sys.exit(code)


@click.command("compare", context_settings=_SETTINGS)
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
    1 unreadable input, 2 bad usage (see docs/ci.md).
    """
    from hlle_uv.app import compare

    try:
        specs = [compare.parse_tolerance(t) for t in tolerance_specs]
    except HlleUvError as exc:
        click.echo(f"hlle-uv: error: {exc}", err=True)
        sys.exit(exc.exit_code)
    rtol = compare.DEFAULT_RTOL if rtol is None else rtol
    atol = compare.DEFAULT_ATOL if atol is None else atol
    loaded = []
    for path in (baseline, current):
        try:
            loaded.append(compare.load_entries(path))
        except HlleUvError as exc:
            click.echo(f"hlle-uv: error: {path}: {exc}", err=True)
            sys.exit(exc.exit_code)
    (base, base_single), (cur, cur_single) = loaded
    try:
        rows = compare.compare(base, cur, rtol=rtol, atol=atol,
                               tolerances={n: (r, a) for n, r, a in specs}, ignore=ignore,
                               single=base_single and cur_single)
    except HlleUvError as exc:
        click.echo(f"hlle-uv: error: {exc}", err=True)
        sys.exit(exc.exit_code)
    click.echo(compare.format_table(rows, show_all=show_all), nl=False)
    sys.exit(EXIT_GATE if any(r.regressed for r in rows) else 0)


@click.command("plot", context_settings=_SETTINGS)
@click.argument("mesh", metavar="MESH_WITH_UVS", type=str)
@click.option("--uv-plot", "uv_plot_path", type=click.Path(dir_okay=False), default=None,
              metavar="FILE.png", callback=_png_path,
              help="UV layout picture (default: <mesh stem>.uv.png here, unless --preview alone).")
@click.option("--uv-plot-color", type=click.Choice(PLOT_COLORS), default=None,
              help="Colour the triangles by this distortion measure.")
@click.option("--preview", "preview_path", type=click.Path(dir_okay=False), default=None,
              metavar="FILE.png", callback=_png_path,
              help="Textured rendering (default: <mesh stem>.preview.png here, unless --uv-plot alone).")
@click.option("--view", type=click.Choice(PLOT_VIEWS), default="three-quarter",
              show_default=True, help="Camera of --preview.")
@click.option("--texture", default=None, metavar="FILE",
              help="PNG or JPEG to show (default: the file's own texture, else a checker).")
@click.option("--checker", type=click.IntRange(min=1), default=8, show_default=True,
              help="Squares per side of the generated checker.")
@click.option("--size", type=click.IntRange(min=64, max=8192), default=1024, show_default=True,
              help="Pixel size of the plot area and of the preview.")
@click.option("-q", "--quiet", count=True, help="Less log output.")
def plot_command(mesh, uv_plot_path, uv_plot_color, preview_path, view, texture, checker, size,
                 quiet):
    """Pictures of a mesh that already has UVs, from hlle-uv or any other tool.

    MESH_WITH_UVS is an OBJ with vt (seams allowed) or a GLB/glTF with
    TEXCOORD_0.  Writes the UV plot and the preview (both by default).
    Exit codes: 0 success, 1 bad input or unwritable file, 2 bad usage,
    4 internal failure.
    """
    from hlle_uv import formats as io
    from hlle_uv.metrics import uvmesh as uvstats
    from hlle_uv.formats import texture as textures
    from hlle_uv.pictures.uvplot import save_pictures

    _configure_logging(0, quiet)
    if uv_plot_path is None and preview_path is None:
        stem = Path(mesh).stem
        uv_plot_path, preview_path = f"{stem}.uv.png", f"{stem}.preview.png"
    where = mesh
    try:
        from hlle_uv.app import files

        plan = files.Plan().read(mesh, "mesh").read(texture, "texture")
        plan.write(uv_plot_path, "UV plot").write(preview_path, "preview")
        files.check_plan(plan)
        if texture is not None:
            where = texture
            image = textures.load_texture(texture)
        where = mesh
        read = io.read_uv_mesh(mesh)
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
    except HlleUvError as exc:
        click.echo(f"hlle-uv: error: {getattr(exc, 'path', None) or where}: {exc}", err=True)
        sys.exit(exc.exit_code)
    except (MemoryError, RecursionError) as exc:
        click.echo(f"hlle-uv: error: {mesh}: out of resources ({type(exc).__name__})", err=True)
        sys.exit(EXIT_SOLVER)
    except Exception as exc:  # noqa: BLE001 - the user never sees a traceback
        click.echo(f"hlle-uv: internal error: {mesh}: {type(exc).__name__}: {exc}", err=True)
        sys.exit(EXIT_SOLVER)
    log.info("wrote %s", ", ".join(str(p) for p in written))
    sys.exit(0)


#: The command group (``main(args)``; :class:`click.testing.CliRunner` takes it).
main = _Cli(name="hlle-uv", default=map_command, context_settings=_SETTINGS)
main.add_command(metrics_command)
main.add_command(compare_command)
main.add_command(plot_command)


def run():
    """The console script (pyproject ``hlle-uv = "hlle_uv.cli:run"``).

    :data:`main`, then the standard streams flushed here, so that a full
    disk or a closed pipe on stdout is one line and exit code 1 rather than
    Python's "Exception ignored" at shutdown.
    """
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    try:
        sys.stdout.flush()
    except OSError as exc:
        # Nothing more can go to stdout; Python's own flush at exit must not try again.
        sys.stdout = open(os.devnull, "w")
        click.echo(f"hlle-uv: error: cannot write to standard output: {exc.strerror or exc}",
                   err=True)
        code = max(code, EXIT_INPUT)
    sys.exit(code)


__all__ = ["main", "run", "map_command", "write_json", "jsonable", "EXIT_USAGE", "EXIT_INPUT"]
