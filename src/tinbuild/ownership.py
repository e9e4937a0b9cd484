"""What a tile's core owns, so that every cell and every triangle of a collection is written by
exactly one tile (a :class:`~tinbuild.Job` with ``core``).

A *core* is a half-open box ``[xmin, xmax) x [ymin, ymax)``: the cores of a tiling cover the
plane without overlap. A DEM cell belongs to the core that holds its centre
(:func:`tinbuild.grid.core_window`); a triangle to the core that holds its centroid, computed
from its three vertices sorted in (x, y) order as ``((a + b) + c) / 3`` per coordinate
(:func:`owned_triangles`): the same triangle gives the same floats in every TIN, whatever its
numbering or first vertex.
"""

from __future__ import annotations

import numpy as np

__all__ = ["grow", "inside", "owned_triangles"]


def grow(box, d: float) -> tuple:
    """``box`` (xmin, ymin, xmax, ymax) grown by ``d`` on every side."""
    x0, y0, x1, y1 = box
    return (x0 - d, y0 - d, x1 + d, y1 + d)


def inside(inner, outer) -> bool:
    """Box ``inner`` lies in box ``outer`` (both (xmin, ymin, xmax, ymax), closed)."""
    return (outer[0] <= inner[0] and outer[1] <= inner[1]
            and inner[2] <= outer[2] and inner[3] <= outer[3])  # fmt: skip


def owned_triangles(points, triangles, core) -> np.ndarray:
    """(T,) bool: the triangles whose centroid (vertices in (x, y) order) lies in the half-open
    ``core`` [xmin, xmax) x [ymin, ymax)."""
    from tinbuild.kernels.certify import centroids

    points = np.ascontiguousarray(points, dtype=np.float64)
    triangles = np.ascontiguousarray(triangles, dtype=np.int32)
    if len(triangles) == 0:
        return np.zeros(0, dtype=np.bool_)
    c = centroids(points, triangles)
    x0, y0, x1, y1 = core
    return (c[:, 0] >= x0) & (c[:, 0] < x1) & (c[:, 1] >= y0) & (c[:, 1] < y1)
