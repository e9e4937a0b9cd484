"""Exact tests behind a tile's certificate (:mod:`tinbuild.certify`).

- :func:`cocircular_triangles`: triangles whose circumcircle passes through the apex of a
  neighbour (exact in-circle test == 0): there the Delaunay TIN is not unique, and two runs may
  choose different diagonals.
- :func:`open_hull_edges`: hull edges of a tile's TIN that face the tile's core (a corner of
  the core lies strictly beyond them) and behind which a point of the collection could still
  hide outside the loaded window (a corner of the unloaded region lies strictly beyond them).

Both use the exact predicates of :mod:`tinbuild.kernels.predicates`; they never raise.
:func:`centroids` is the ownership rule's centroid: the same floats for the same triangle in
every TIN.
"""

import numpy as np

from tinbuild._jit import jit
from tinbuild.kernels.predicates import incircle, orient2d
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
def cocircular_triangles(points, triangles, neighbors, tri_ids):
    """How many of the triangles ``tri_ids`` have a neighbour whose apex is on their circle."""
    count = 0
    for j in range(tri_ids.shape[0]):
        t = tri_ids[j]
        a = triangles[t, 0]
        b = triangles[t, 1]
        c = triangles[t, 2]
        for k in range(3):
            n = neighbors[t, k]
            if n < 0:
                continue
            d = -1
            for m in range(3):
                v = triangles[n, m]
                if v != a and v != b and v != c:
                    d = v
            if d < 0:
                continue
            s = incircle(points[a, 0], points[a, 1], points[b, 0], points[b, 1],
                         points[c, 0], points[c, 1], points[d, 0], points[d, 1])  # fmt: skip
            if s == 0.0:
                count += 1
                break
    return count


@jit
def open_hull_edges(points, hull, core_corners, strip_corners):
    """``(facing, open)``: hull edges (rows ``[edge, start, end]``, CCW, interior on the left)
    with a corner of the core strictly beyond them, and of those, the ones with a corner of
    the unloaded strips (``strip_corners`` (m, 2)) strictly beyond them too."""
    facing = 0
    opened = 0
    for h in range(hull.shape[0]):
        u = hull[h, 1]
        v = hull[h, 2]
        ux = points[u, 0]
        uy = points[u, 1]
        vx = points[v, 0]
        vy = points[v, 1]
        faces = False
        for k in range(core_corners.shape[0]):
            if orient2d(ux, uy, vx, vy, core_corners[k, 0], core_corners[k, 1]) < 0.0:
                faces = True
                break
        if not faces:
            continue
        facing += 1
        for k in range(strip_corners.shape[0]):
            if orient2d(ux, uy, vx, vy, strip_corners[k, 0], strip_corners[k, 1]) < 0.0:
                opened += 1
                break
    return facing, opened
