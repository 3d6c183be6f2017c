"""Options more than one command takes, written once so that they stay alike.

Each helper is a decorator adding its options to a click command, in the
order ``--help`` lists them.  Where two commands word an option's help
differently (what the option means there), the command passes its words.
"""

from __future__ import annotations

import functools
from pathlib import Path

import click

from hlle_uv.cli.runner import configure_logging

#: ``-h`` beside ``--help`` for every command.
CONTEXT_SETTINGS = {"help_option_names": ["-h", "--help"]}

# Spelled out rather than imported so that --help stays instant; a test
# checks they match hlle_uv.pictures.uvplot.COLOR_MEASURES and hlle_uv.pictures.render.VIEWS.
PLOT_COLORS = ("stretch", "conformal", "area")
PLOT_VIEWS = ("three-quarter", "front", "back", "left", "right", "top", "bottom")


def parse_samples(ctx, param, value):
    """--samples: a whole number of at least 50, ``all`` or ``auto``."""
    if value is None or value in ("all", "auto"):
        return value or "auto"
    try:
        count = int(value)
    except ValueError:
        raise click.BadParameter("expected a whole number, 'all' or 'auto'") from None
    if count < 50:
        raise click.BadParameter("must be at least 50")
    return count


def parse_margin(ctx, param, value):
    """--margin: ``auto`` or a fraction of the square in [0, 0.5) (:func:`hlle_uv.options.parse_margin`)."""
    from hlle_uv.errors import UsageError
    from hlle_uv.options import parse_margin as parsed

    try:
        return parsed(value)
    except UsageError:
        raise click.BadParameter(f"expected 'auto' or a number in [0, 0.5), not {value!r}") from None


def png_path(ctx, param, value):
    """A picture's path, which must end in .png."""
    # Checked at parse time: a typo should not cost a whole unwrap first.
    if value is not None and Path(value).suffix.lower() != ".png":
        raise click.BadParameter(f"'{value}' must end in .png")
    return value


def _add(command, options):
    for option in reversed(options):
        command = option(command)
    return command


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
    return functools.partial(_add, options=[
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
    ])


def gate_limits(max_flipped, max_crossings, max_stretch, max_overlap):
    """The values of :func:`gate_options`, as :func:`hlle_uv.app.gates.gate_failures` takes them."""
    return {"max_flipped": max_flipped, "max_crossings": max_crossings, "max_stretch": max_stretch,
                "max_overlap": max_overlap}


def texture_options(*, texture_help):
    """--texture and --checker: the image shown on the map, or the checker drawn instead."""
    return functools.partial(_add, options=[
        click.option("--texture", default=None, metavar="FILE", help=texture_help),
        click.option("--checker", type=click.IntRange(min=1), default=8, show_default=True,
                     help="Squares per side of the generated checker."),
    ])


def picture_options(*, uv_plot_help, color_help, preview_help):
    """--uv-plot, --uv-plot-color, --preview and --view: the PNG pictures of a map."""
    return functools.partial(_add, options=[
        click.option("--uv-plot", "uv_plot_path", type=click.Path(dir_okay=False), default=None,
                     metavar="FILE.png", callback=png_path, help=uv_plot_help),
        click.option("--uv-plot-color", type=click.Choice(PLOT_COLORS), default=None,
                     help=color_help),
        click.option("--preview", "preview_path", type=click.Path(dir_okay=False), default=None,
                     metavar="FILE.png", callback=png_path, help=preview_help),
        click.option("--view", type=click.Choice(PLOT_VIEWS), default="three-quarter",
                     show_default=True, help="Camera of --preview."),
    ])


def logging_options(*, verbose):
    """-q (and, with ``verbose``, -v), and the log configured from them.

    The log is configured here, once, before the command's body runs.  A
    command with -v then receives ``level`` (the log level, which decides
    progress lines and tracebacks) and ``verbose`` (the count of -v)
    instead of the counts; a command with -q alone receives neither.
    """
    quiet_help = "Less log output (-q: warnings only)." if verbose else "Less log output."

    def decorate(command):
        @functools.wraps(command)
        def configured(*args, quiet, **kwargs):
            if not verbose:
                configure_logging(0, quiet)
                return command(*args, **kwargs)
            level = configure_logging(kwargs["verbose"], quiet)
            return command(*args, level=level, **kwargs)

        options = [click.option("-q", "--quiet", count=True, help=quiet_help)]
        if verbose:
            options.insert(0, click.option("-v", "--verbose", count=True,
                                           help="More log output (-vv: debug)."))
        return _add(configured, options)

    return decorate


__all__ = [
    "CONTEXT_SETTINGS",
    "PLOT_COLORS",
    "PLOT_VIEWS",
    "gate_limits",
    "gate_options",
    "logging_options",
    "parse_samples",
    "picture_options",
    "png_path",
    "texture_options",
]
