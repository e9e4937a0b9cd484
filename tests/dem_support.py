"""Shared helpers of the DEM tests (test_grid, test_rasterize, test_raster_out)."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path
from types import SimpleNamespace

import numpy as np

DATA = Path(__file__).parent / "data"


def scipy_tin(points):
    """A Tin-like object on scipy's Delaunay triangulation (triangles made CCW) and the Delaunay.

    Used to compare with LinearNDInterpolator on exactly the same triangles.
    """
    from scipy.spatial import Delaunay

    pts = np.ascontiguousarray(points, dtype=np.float64)
    d = Delaunay(pts[:, :2])
    tri = d.simplices.astype(np.int32).copy()
    x, y = pts[:, 0], pts[:, 1]
    area2 = (x[tri[:, 1]] - x[tri[:, 0]]) * (y[tri[:, 2]] - y[tri[:, 0]]) - (
        y[tri[:, 1]] - y[tri[:, 0]]
    ) * (x[tri[:, 2]] - x[tri[:, 0]])
    cw = area2 < 0
    tri[cw] = tri[cw][:, [0, 2, 1]]
    return SimpleNamespace(points=pts, triangles=tri), d


def exact_orient(ax, ay, bx, by, cx, cy):
    """Exact sign of the orientation of (a, b, c), with rationals."""
    ax, ay, bx, by, cx, cy = (Fraction(float(v)) for v in (ax, ay, bx, by, cx, cy))
    det = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    return (det > 0) - (det < 0)


def closed_contains(points, tri, px, py):
    """Exact: is (px, py) in the closed CCW triangle ``tri``?"""
    a, b, c = (points[i] for i in tri)
    return (
        exact_orient(a[0], a[1], b[0], b[1], px, py) >= 0
        and exact_orient(b[0], b[1], c[0], c[1], px, py) >= 0
        and exact_orient(c[0], c[1], a[0], a[1], px, py) >= 0
    )
