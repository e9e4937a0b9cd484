"""Exact tests behind a tile's certificate (:mod:`tinbuild.collection.certify`).

- :func:`facing_hull_edges`: the hull edges of a tile's TIN that face the tile's core (a
  corner of the core lies strictly beyond them).

It uses the exact orientation test of :mod:`tinbuild.kernels.predicates`; it never raises.
:func:`centroids` is the ownership rule's centroid: the same floats for the same triangle in
every TIN.
"""

import numpy as np

from tinbuild._jit import jit
from tinbuild.kernels.predicates import orient2d
from tinbuild.kernels.raster import lex_less


@jit
def centroids(points, triangles):
    """(T, 2) float64: each triangle's centroid, ``((a + b) + c) / 3`` per coordinate with its
    vertices sorted in (x, y) order (a before b before c), whatever the table's order."""
    T = triangles.shape[0]
    out = np.empty((T, 2), dtype=np.float64)
    for t in range(T):
        a = triangles[t, 0]
        b = triangles[t, 1]
        c = triangles[t, 2]
        if lex_less(points, b, a):
            a, b = b, a
        if lex_less(points, c, b):
            b, c = c, b
            if lex_less(points, b, a):
                a, b = b, a
        out[t, 0] = ((points[a, 0] + points[b, 0]) + points[c, 0]) / 3.0
        out[t, 1] = ((points[a, 1] + points[b, 1]) + points[c, 1]) / 3.0
    return out


@jit
def facing_hull_edges(points, hull, core_corners):
    """(m,) int64: the rows of ``hull`` (``[edge, start, end]``, CCW, interior on the left)
    that have a corner of the core (``core_corners`` (4, 2)) strictly beyond them (exact)."""
    out = np.empty(hull.shape[0], np.int64)
    m = 0
    for h in range(hull.shape[0]):
        u = hull[h, 1]
        v = hull[h, 2]
        for k in range(core_corners.shape[0]):
            cx = core_corners[k, 0]
            cy = core_corners[k, 1]
            if orient2d(points[u, 0], points[u, 1], points[v, 0], points[v, 1], cx, cy) < 0.0:
                out[m] = h
                m += 1
                break
    return out[:m].copy()
