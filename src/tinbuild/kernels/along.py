"""The linear surface of a TIN along polylines: the triangles each segment meets, and the
lowest value of the surface along it (``--flatten``: a water body's level is the lowest ground
along its shoreline, :mod:`tinbuild.flatten`).

The surface is linear in each triangle, so along a segment it is piecewise linear, with its
pieces ending where the segment enters or leaves a triangle (a crossing of a TIN edge, a vertex
it passes through) or at the segment's own ends. Its lowest value is therefore the lowest of the
surface at those points: :func:`lowest_along` clips the segment to every triangle it meets and
evaluates the triangle's plane at both ends of the clipped piece.

Which triangles a segment meets is decided exactly (orientation tests, the separating-axis rule
for a triangle and a segment: they are disjoint exactly when one of the triangle's sides has
both ends of the segment strictly outside it, or the segment's line has the three corners
strictly on one side); they are found by a flood from a triangle that holds one of its ends
(or, for a segment starting and ending outside the TIN, from a hull triangle it meets) across
the sides into every neighbour it meets: the triangles a closed segment meets are connected
through shared sides, also where it passes exactly through a vertex (the whole fan around it
meets the segment). The clipping and the planes are computed in floating point, the same way in
any TIN that holds the triangle (the plane from its lowest corner in (x, y), whichever corner a
TIN stores first): a tile of a batch gives the one run's bits for the triangles it owns
(``use``), and the lowest over the tiles is the one run's.
"""

import numpy as np

from tinbuild._jit import jit, jit_inline
from tinbuild.kernels.flips import nxt
from tinbuild.kernels.locate import plane_through
from tinbuild.kernels.predicates import orient2d


@jit_inline
def _meets(xy, tv, t, ax, ay, bx, by):
    """Whether triangle t (CCW) and the closed segment a-b share a point (exact)."""
    above = 0
    below = 0
    for k in range(3):
        p = tv[t, k]
        q = tv[t, nxt(k)]
        px = xy[p, 0]
        py = xy[p, 1]
        qx = xy[q, 0]
        qy = xy[q, 1]
        if orient2d(px, py, qx, qy, ax, ay) < 0.0 and orient2d(px, py, qx, qy, bx, by) < 0.0:
            return False
        o = orient2d(ax, ay, bx, by, px, py)
        if o > 0.0:
            above += 1
        elif o < 0.0:
            below += 1
    return above < 3 and below < 3


@jit_inline
def _lowest_in(xy, z, tv, t, ax, ay, bx, by):
    """The lowest of triangle t's plane over the part of segment a-b inside it: the plane at
    both ends of the clipped piece (one point where rounding leaves only a touch)."""
    u0 = 0.0
    u1 = 1.0
    for k in range(3):
        p = tv[t, k]
        q = tv[t, nxt(k)]
        fa = orient2d(xy[p, 0], xy[p, 1], xy[q, 0], xy[q, 1], ax, ay)
        fb = orient2d(xy[p, 0], xy[p, 1], xy[q, 0], xy[q, 1], bx, by)
        if fa < 0.0 and fb >= 0.0:
            u0 = max(u0, fa / (fa - fb))
        elif fb < 0.0 and fa >= 0.0:
            u1 = min(u1, fa / (fa - fb))
    if u0 > u1:
        u0 = u1 = 0.5 * (u0 + u1)
    x0 = ax if u0 == 0.0 else ax + u0 * (bx - ax)
    y0 = ay if u0 == 0.0 else ay + u0 * (by - ay)
    x1 = bx if u1 == 1.0 else ax + u1 * (bx - ax)
    y1 = by if u1 == 1.0 else ay + u1 * (by - ay)
    return min(_plane(xy, z, tv, t, x0, y0), _plane(xy, z, tv, t, x1, y1))


@jit_inline
def _plane(xy, z, tv, t, qx, qy):
    """The plane of triangle t at (qx, qy), from its lowest corner in (x, y) (then counter-
    clockwise): barycentric weights from the areas of the sub-triangles."""
    k = 0
    for j in (1, 2):
        v, w = tv[t, j], tv[t, k]
        if xy[v, 0] < xy[w, 0] or (xy[v, 0] == xy[w, 0] and xy[v, 1] < xy[w, 1]):
            k = j
    return plane_through(xy, z, tv[t, k], tv[t, nxt(k)], tv[t, nxt(nxt(k))], qx, qy)


@jit
def lowest_along(xy, z, tv, nb, hull_tri, rx, ry, starts, where, stamp, stack, seg, use):
    """The lowest value of the TIN's linear surface along each polyline over the triangles
    ``use`` (T,) uint8 names (NaN where a line meets none), the number of triangles visited and
    the last segment number used.

    ``xy`` (n, 2) and ``z`` (n,) float64 the vertices, ``tv`` (T, 3) int32 CCW triangles and
    ``nb`` (T, 3) int32 their neighbours (-1 on the hull), ``hull_tri`` (H,) int64 the
    triangles with a side on the hull; the lines are ``rx``, ``ry`` (P,) float64, line r
    holding the vertices ``starts[r]`` to ``starts[r + 1] - 1`` (a ring repeats its first
    vertex at the end); ``where`` (P,) int32 the triangle holding each vertex, -1 outside
    (:func:`tinbuild.kernels.locate.interpolate` gives it). ``stamp`` (T,) int64 (every entry
    below ``seg`` on the first call) and ``stack`` (T,) int64 are the caller's work arrays, so
    that lines can be done in batches (a signal is seen between them); ``seg`` is the last
    segment number of the previous batch (0 at first).
    """
    n_lines = starts.shape[0] - 1
    low = np.full(n_lines, np.nan)
    visited = 0
    for r in range(n_lines):
        best = np.inf
        for i in range(starts[r], starts[r + 1] - 1):
            ax = rx[i]
            ay = ry[i]
            bx = rx[i + 1]
            by = ry[i + 1]
            t0 = where[i]
            if t0 < 0:
                t0 = where[i + 1]
            if t0 < 0:
                for j in range(hull_tri.shape[0]):
                    if _meets(xy, tv, hull_tri[j], ax, ay, bx, by):
                        t0 = hull_tri[j]
                        break
            seg += 1
            if t0 < 0:
                continue
            stamp[t0] = seg
            stack[0] = t0
            top = 1
            while top > 0:
                top -= 1
                t = stack[top]
                visited += 1
                if use[t]:
                    best = min(best, _lowest_in(xy, z, tv, t, ax, ay, bx, by))
                for k in range(3):
                    u = nb[t, k]
                    if u >= 0 and stamp[u] != seg and _meets(xy, tv, u, ax, ay, bx, by):
                        stamp[u] = seg
                        stack[top] = u
                        top += 1
        if best < np.inf:
            low[r] = best
    return low, visited, seg
