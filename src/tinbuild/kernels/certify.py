"""Exact tests behind a tile's certificate (:mod:`tinbuild.collection.certify`).

- :func:`open_hull_edges`: hull edges of a tile's TIN that face the tile's core (a corner of
  the core lies strictly beyond them) and behind which a point of the collection could still
  hide outside the loaded window (a corner of the unloaded region lies strictly beyond them).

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
def open_hull_edges(points, hull, core_corners, strip_corners, window, extent):
    """``(facing, open, inward)``: hull edges (rows ``[edge, start, end]``, CCW, interior on
    the left) with a corner of the core strictly beyond them; of those, the ones with a corner
    of the unloaded strips (``strip_corners`` (m, 2)) strictly beyond them too; and of those,
    the ones that face a side where the ``window`` (x0, y0, x1, y1) does not yet reach the
    collection's ``extent`` (a larger window may close them; one that faces the collection's
    border can only be closed by reaching along that border, far away)."""
    facing = 0
    opened = 0
    inward = 0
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
                nx = vy - uy  # the outer normal (the interior is on the left)
                ny = ux - vx
                if abs(nx) >= abs(ny):
                    reached = window[2] >= extent[2] if nx > 0 else window[0] <= extent[0]
                else:
                    reached = window[3] >= extent[3] if ny > 0 else window[1] <= extent[1]
                if not reached:
                    inward += 1
                break
    return facing, opened, inward
