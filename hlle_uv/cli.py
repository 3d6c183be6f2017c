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
import tempfile
from pathlib import Path

import click

from . import __version__
from .errors import EXIT_INPUT, EXIT_SOLVER, EXIT_USAGE, HlleUvError, InputError, UsageError

log = logging.getLogger("hlle_uv")

OUTPUT_SUFFIXES = (".glb", ".obj")


def _configure_logging(verbose, quiet):
    level = logging.INFO + 10 * (quiet - verbose)
    level = min(max(level, logging.DEBUG), logging.CRITICAL)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("hlle-uv: %(message)s"))
    log.handlers[:] = [handler]
    log.setLevel(level)
    log.propagate = False
    return level


class _Progress:
    """Stage names on one updating stderr line, only on a terminal."""

    def __init__(self, enabled):
        self.enabled = enabled
        self._shown = False

    def __call__(self, stage, fraction):
        if not self.enabled:
            return
        state = "done" if fraction >= 1.0 else "..."
        click.echo(f"\r\033[Khlle-uv: {stage} {state}", err=True, nl=False)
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


def write_json(target, data):
    """Write JSON to a path atomically, or to stdout for ``-``."""
    text = json.dumps(jsonable(data), indent=2, sort_keys=True) + "\n"
    if target == "-":
        click.echo(text, nl=False)
        return
    path = Path(target)
    folder = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise InputError(f"cannot write {path}: {exc.strerror or exc}") from exc
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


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


def _output_path(input_path, output):
    if output is None:
        return Path.cwd() / (Path(input_path).stem + ".glb")
    out = Path(output)
    if out.suffix.lower() not in OUTPUT_SUFFIXES:
        raise UsageError(f"unknown output format '{out.suffix}' (expected .glb or .obj)")
    return out


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("input_path", metavar="INPUT", type=click.Path(dir_okay=False, path_type=str))
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
              help="Output .glb or .obj (default: <input stem>.glb here).")
@click.option("--texture", type=click.Path(dir_okay=False), default=None,
              help="PNG or JPEG to attach (default: a generated checker).")
@click.option("--checker", type=click.IntRange(min=1), default=8, show_default=True,
              help="Squares per side of the generated checker.")
@click.option("--texture-size", type=click.IntRange(min=8, max=16384), default=1024,
              show_default=True, help="Pixel size of the generated checker.")
@click.option("--samples", callback=_parse_samples, default="auto", show_default=True,
              help="Vertices HLLE runs on (N, 'all' or 'auto'); the rest are interpolated.")
@click.option("--metrics", "metrics_path", default=None,
              help="Write the metrics as JSON to FILE ('-' for stdout).")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of the eigensolver's start vector.")
@click.option("--margin", type=click.FloatRange(min=0.0, max=0.5, max_open=True),
              default=0.02, show_default=True, help="Free border of the unit square per side.")
@click.option("-v", "--verbose", count=True, help="More log output (-vv: debug).")
@click.option("-q", "--quiet", count=True, help="Less log output (-q: warnings only).")
@click.version_option(__version__, "--version", prog_name="hlle-uv")
def main(input_path, output, texture, checker, texture_size, samples, metrics_path,
         seed, margin, verbose, quiet):
    """Flatten the open triangle mesh INPUT into one cut-free UV chart.

    Writes OUTPUT (.glb, or .obj + .mtl + image) with texture coordinates
    and the texture attached.  Exit codes: 0 success, 1 bad input,
    2 bad usage, 4 solver failure (see docs/cli.md).
    """
    level = _configure_logging(verbose, quiet)
    progress = _Progress(enabled=sys.stderr.isatty() and level <= logging.INFO)
    try:
        code = _run(input_path, output, texture, checker, texture_size, samples,
                    metrics_path, seed, margin, progress)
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


def _run(input_path, output, texture_path, checker, texture_size, samples,
         metrics_path, seed, margin, progress):
    # Imported here so that --help and --version stay instant.
    from . import io, texture
    from .pipeline import unwrap

    out = _output_path(input_path, output)
    if texture_path is not None:
        try:
            image = texture.load_texture(texture_path)
        except HlleUvError as exc:
            exc.path = texture_path
            raise
    else:
        image = texture.checker_texture(squares=checker, size=texture_size)
    mesh = io.load_mesh(input_path)
    result = unwrap(mesh.vertices, mesh.faces, samples=samples, margin=margin, seed=seed,
                    name=Path(input_path).name, repairs=mesh.repairs, progress=progress)
    # Reported only once the mesh is accepted, so a refusal stays one line.
    for note in result.mesh.repairs:
        log.warning("%s: %s", input_path, note)
    written = io.write_textured(out, result.mesh.vertices, result.mesh.faces, result.uv, image)
    m = result.metrics
    m["input"] = str(input_path)
    m["output"] = str(out)
    m["texture"] = str(texture_path) if texture_path else f"checker {checker}x{checker} @ {texture_size}px"
    progress.close()
    log.info("wrote %s: %d vertices, %d samples, stretch_l2 %.4g, flipped %d, %.2f s",
             ", ".join(str(p) for p in written), m["n_vertices"], m["n_samples"],
             m["stretch_l2"], m["flipped"], m["seconds"]["total"])
    if metrics_path is not None:
        write_json(metrics_path, m)
    return 0


__all__ = ["main", "write_json", "jsonable", "EXIT_USAGE", "EXIT_INPUT"]
