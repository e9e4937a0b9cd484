"""Typed errors of tinbuild. No click here: the CLI turns them into one-line messages.

A message may name a parameter of :class:`tinbuild.Job` through :func:`opt`: the error prints it
with its Python name (``max_edge``), and the command renders the same error with its option
(``--max-edge``) through :meth:`TinbuildError.render`. ``param`` names the parameter the error is
about, when there is one.
"""

from __future__ import annotations

import re
from collections.abc import Callable

_MARK = "\x1f"
_MARKED = re.compile(_MARK + r"([A-Za-z_][A-Za-z0-9_]*)" + _MARK)


def opt(name: str) -> str:
    """A reference to the parameter ``name`` inside an error message."""
    return f"{_MARK}{name}{_MARK}"


def render(message: str, namer: Callable[[str], str] | None = None) -> str:
    """``message`` with its parameter references named by ``namer`` (default: Python names)."""
    if _MARK not in message:
        return message
    return _MARKED.sub(lambda m: (namer or str)(m.group(1)), message)


class TinbuildError(ValueError):
    """Base class of every error that tinbuild raises on bad data or bad options.

    ``param`` names the Python parameter at fault (``skip_bad_rows``, ``x``, ``crs``, ...)
    when the error is about one, so that a front end can say it in its own words.
    """

    def __init__(self, *args, param: str | None = None):
        super().__init__(*args)
        self.param = param

    def __str__(self) -> str:
        return render(super().__str__())

    def __reduce__(self):  # pickled whole (a worker process sends it back): param included
        return _rebuild, (type(self), self.args, self.param)

    def render(self, namer: Callable[[str], str]) -> str:
        """The message, each parameter named by ``namer`` (the command: its option)."""
        return render(super().__str__(), namer)


def _rebuild(cls, args, param):
    err = TinbuildError.__new__(cls)
    TinbuildError.__init__(err, *args, param=param)
    return err


class ParameterError(TinbuildError):
    """A parameter of the run has a bad value or conflicts with another (a usage error).

    ``param`` names the parameter (a field of :class:`tinbuild.Job`).
    """

    def __init__(self, param: str, message: str):
        super().__init__(message, param=param)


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


class Cancelled(Exception):
    """The run was stopped by its ``cancel`` callback; what was not complete was not written.

    Not a :class:`TinbuildError`: nothing was wrong with the data or the options.
    """
