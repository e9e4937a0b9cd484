"""Typed errors of tinbuild. No click here: the CLI turns them into one-line messages."""


class TinbuildError(ValueError):
    """Base class of every error that tinbuild raises on bad data or bad options.

    ``param`` names the Python parameter at fault (``skip_bad_rows``, ``x_col``, ``crs``, ...)
    when the error is about one, so that a front end can say it in its own words.
    """

    def __init__(self, *args, param: str | None = None):
        super().__init__(*args)
        self.param = param


class InputError(TinbuildError):
    """The input points (or a file of them) cannot be used: NaN, too few points, parse errors."""


class DegenerateInputError(InputError):
    """The points admit no triangulation: fewer than 3 distinct points, or all collinear."""


class DuplicatePointError(InputError):
    """Duplicate points were found and the duplicate rule is ``error``."""


class CRSError(TinbuildError):
    """A coordinate reference system is missing, broken or conflicting."""


class OutputError(TinbuildError):
    """An output cannot be written (exists, unwritable folder, format limit)."""


class VerificationError(TinbuildError):
    """``Tin.verify()`` found the triangulation invalid or not Delaunay."""
