"""What every point reader returns (:class:`FilePoints`) and the helpers they share.

The per-format readers (:mod:`tinbuild.io.read.text`, :mod:`tinbuild.io.read.vector_in`,
:mod:`tinbuild.io.read.lidar`) import this module; :mod:`tinbuild.io.read.readers` imports them and
merges
their results. Nothing here imports a reader, so the imports run one way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    import pyproj


#: The largest |x| and |y| a reader accepts: the difference of two coordinates (and the sum of
#: a few) then stays finite, where 1.7e308 - (-1.7e308) overflows to inf.
COORD_LIMIT = 1e307


@dataclass
class FilePoints:
    """What one reader returns for one input."""

    xyz: np.ndarray
    crs: pyproj.CRS | None
    crs_problem: str | None = None  # the file's CRS exists but cannot be used (empty/broken)
    warnings: list[str] = field(default_factory=list)
    n_bad_rows: int = 0
    n_filtered: int = 0
    notes: list[str] = field(default_factory=list)  # info lines (what default filters left out)
    degrees_by_name: bool = False  # x and y come from columns named lon/lat (degrees)
    value: np.ndarray | None = None  # (N,) float64: the --value of each row (None without it)
    value_field: str | None = None  # the dimension, column or attribute it came from


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message, or its class name when it has none."""
    text = str(exc)
    return text.splitlines()[0] if text else type(exc).__name__


def all_usable(xyz: np.ndarray) -> bool:
    """Whether every x and y lies within +-COORD_LIMIT and every z is finite. The usual case
    costs two reductions over the whole array (a NaN fails every comparison): much faster than
    the row masks, which are only computed when a value is out of that range."""
    if xyz.shape[0] == 0 or -COORD_LIMIT <= xyz.min() and xyz.max() <= COORD_LIMIT:
        return True
    return not beyond_limit(xyz).any() and bool(np.isfinite(xyz[:, 2]).all())


def beyond_limit(xyz: np.ndarray) -> np.ndarray:
    """(N,) bool: the rows whose x or y is larger in magnitude than :data:`COORD_LIMIT`."""
    with np.errstate(invalid="ignore"):
        return (np.abs(xyz[:, :2]) > COORD_LIMIT).any(axis=1)
