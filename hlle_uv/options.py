"""Option values shared by the command line, the library and the stages."""

from __future__ import annotations

import enum

from hlle_uv.errors import UsageError, shown


class RefineMode(str, enum.Enum):
    """What refinement does after HLLE (``--refine``, ``unwrap(refine=...)``).

    A ``str`` enum: members compare equal to their values.  Anything
    written (metrics, messages) takes ``.value``, the plain string, since
    ``format()`` of a member gives its name.
    """

    #: Untangle folds, then minimize the geometric stretch.
    ISOMETRIC = "isometric"
    #: Stop once the map is flip-free.
    UNTANGLE = "untangle"
    #: Keep the raw HLLE map.
    NONE = "none"
    #: Not offered to users: the coarse level of the pipeline untangles,
    #: then minimizes the symmetric Dirichlet energy (see hlle_uv.pipeline).
    COARSE = "symmetric"

    @classmethod
    def choices(cls):
        """The values users may give, in the order the help lists them: a tuple of str."""
        return tuple(mode.value for mode in cls if mode is not cls.COARSE)

    @classmethod
    def parse(cls, value, *, internal=False):
        """The member of a user's (or, with ``internal``, a stage's) mode value.

        Raises
        ------
        UsageError
            ``value`` is not one of :meth:`choices` (nor, with ``internal``,
            the coarse mode).
        """
        allowed = cls.choices() + ((cls.COARSE.value,) if internal else ())
        if value not in allowed:
            raise UsageError(f"refine must be one of {', '.join(cls.choices())}, "
                             f"not {shown(value)}")
        return cls(value)


#: ``--margin``'s default: the border that suits the layout (see :func:`parse_margin`).
AUTO_MARGIN = "auto"


def parse_margin(value):
    """A margin as the stages take it: ``"auto"``, or a float in ``[0, 0.5)``.

    ``"auto"`` is the border that suits the layout: 2% of the square per
    side around one chart (``hlle_uv.tolerances.DEFAULT_MARGIN``), half the
    gap between charts around a packed atlas (``hlle_uv.atlas``).  A number
    is the free border per side, as a fraction of the square, for either.
    This is the one check of a margin the command line and
    :func:`hlle_uv.unwrap_atlas` make.

    Raises
    ------
    UsageError
        ``value`` is neither ``"auto"`` nor a number in ``[0, 0.5)``.
    """
    if isinstance(value, str):
        if value.strip().lower() == AUTO_MARGIN:
            return AUTO_MARGIN
        try:
            number = float(value)
        except ValueError:
            number = None
    elif isinstance(value, bool):
        number = None
    else:
        try:
            number = float(value)
        except (TypeError, ValueError):
            number = None
    if number is None or not (0.0 <= number < 0.5):  # (nan fails both)
        raise UsageError(f"margin must be 'auto' or a number in [0, 0.5), not {shown(value)}")
    return number


def one_chart_margin(margin):
    """The border per side of one chart, a float: :func:`parse_margin`'s value,
    with ``"auto"`` the one-chart default ``tolerances.DEFAULT_MARGIN``."""
    from hlle_uv import tolerances

    margin = parse_margin(margin)
    return tolerances.DEFAULT_MARGIN if margin == AUTO_MARGIN else margin
