"""What every point reader returns (:class:`FilePoints`) and the helpers they share.

The per-format readers (:mod:`tinbuild.io.text`, :mod:`tinbuild.io.vector_in`,
:mod:`tinbuild.io.lidar`) import this module; :mod:`tinbuild.io.readers` imports them and merges
their results. Nothing here imports a reader, so the imports run one way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    import pyproj


@dataclass
class FilePoints:
    """What one reader returns for one input."""

    xyz: np.ndarray
    crs: pyproj.CRS | None
    crs_problem: str | None = None  # the file's CRS exists but cannot be used (empty/broken)
    warnings: list[str] = field(default_factory=list)
    n_bad_rows: int = 0
    n_filtered: int = 0


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message, or its class name when it has none."""
    text = str(exc)
    return text.splitlines()[0] if text else type(exc).__name__
