"""Point location in a triangulation (exact orientation tests), and linear interpolation.

Used to insert breakline crossing points and to give Z-less breakline vertices the z of the
points' surface.
"""

import math

import numpy as np

from tinbuild._jit import jit, jit_inline
from tinbuild.kernels.flips import nxt
from tinbuild.kernels.predicates import orient2d

# locate results
_IN = 0
_ON_EDGE = 1
_AT_VERTEX = 2
_OUTSIDE = 3
_FAILED = 4


@jit_inline
def _other(ed, e, t):
    return ed[e, 3] if ed[e, 2] == t else ed[e, 2]


@jit_inline
def _across(ed, te, nb, t, k):
    """The triangle across side k of t: from the neighbours ``nb`` when given (not empty),
    else from the edge tables."""
    if nb.shape[0] > 0:
        return nb[t, k]
    return _other(ed, te[t, k], t)


@jit
def locate(xy, ed, te, nb, tv, t, px, py):
    """Find p from triangle t by a visibility walk (sides tried from a rotating start, so it
    cannot cycle for long in a non-Delaunay triangulation), with a scan of every triangle as
    the fallback. Walks across the neighbours ``nb`` (T, 3) when given, else across the edge
    tables ``ed``, ``te`` (the breaklines' kernel, which flips on those). Returns (result,
    triangle, k): k is the side p lies on (_ON_EDGE) or the vertex id p equals
    (_AT_VERTEX)."""
    nt = tv.shape[0]
    # a straight walk across the TIN takes about sqrt(2 nt) steps; far more means it cycles
    # (possible in a non-Delaunay triangulation): then the scan below
    limit = 8 * int(math.sqrt(nt)) + 1000
    came = -1  # the triangle the walk came from (its side is not tried again)
    for step in range(4 * nt + 64):
        moved = False
        for j in range(3):
            k = (step + j) % 3
            t2 = _across(ed, te, nb, t, k)
            if t2 == came and t2 >= 0:
                continue
            p0 = tv[t, k]
            p1 = tv[t, nxt(k)]
            if orient2d(xy[p0, 0], xy[p0, 1], xy[p1, 0], xy[p1, 1], px, py) < 0.0:
                if t2 < 0:
                    return _OUTSIDE, t, k
                came = t
                t = t2
                moved = True
                break
        if not moved:
            return _classify(xy, tv, t, px, py)
        if step > limit:
            break
    for t in range(nt):
        r, tt, k = _classify(xy, tv, t, px, py)
        if r != _OUTSIDE:
            return r, tt, k
    return _FAILED, -1, -1


@jit
def _classify(xy, tv, t, px, py):
    zeros = 0
    zk = 0
    zk2 = 0
    for k in range(3):
        p0 = tv[t, k]
        p1 = tv[t, nxt(k)]
        o = orient2d(xy[p0, 0], xy[p0, 1], xy[p1, 0], xy[p1, 1], px, py)
        if o < 0.0:
            return _OUTSIDE, t, k
        if o == 0.0:
            if zeros == 0:
                zk = k
            else:
                zk2 = k
            zeros += 1
    if zeros == 0:
        return _IN, t, -1
    if zeros == 1:
        return _ON_EDGE, t, zk
    # on two sides: p is their common vertex
    if nxt(zk) == zk2:
        return _AT_VERTEX, t, tv[t, zk2]
    return _AT_VERTEX, t, tv[t, zk]


@jit
def interpolate(xy, z, nb, tv, qx, qy):
    """z of the linear surface at each query point (NaN outside the triangulation), walking
    from the previous query's triangle (queries along lines are close to each other).
    Also returns the triangle of each query (-1 outside)."""
    nq = qx.shape[0]
    out = np.full(nq, np.nan)
    where = np.full(nq, -1, np.int32)
    none_ed = np.empty((0, 4), np.int32)
    none_te = np.empty((0, 3), np.int32)
    t = 0
    for i in range(nq):
        res, lt, lk = locate(xy, none_ed, none_te, nb, tv, t, qx[i], qy[i])
        if res == _OUTSIDE or res == _FAILED:
            continue
        t = lt
        where[i] = lt
        if res == _AT_VERTEX:
            out[i] = z[lk]
        else:
            out[i] = plane_at(xy, z, tv, lt, qx[i], qy[i])
    return out, where


@jit_inline
def plane_at(xy, z, tv, t, qx, qy):
    """The plane of triangle t at (qx, qy): barycentric weights from the areas of the three
    sub-triangles."""
    return plane_through(xy, z, tv[t, 0], tv[t, 1], tv[t, 2], qx, qy)


@jit_inline
def plane_through(xy, z, a, b, c, qx, qy):
    """The plane of the triangle a, b, c (counter-clockwise) at (qx, qy), from corner a."""
    ax = xy[a, 0]
    ay = xy[a, 1]
    area = (xy[b, 0] - ax) * (xy[c, 1] - ay) - (xy[b, 1] - ay) * (xy[c, 0] - ax)
    wb = ((qx - ax) * (xy[c, 1] - ay) - (qy - ay) * (xy[c, 0] - ax)) / area
    wc = ((xy[b, 0] - ax) * (qy - ay) - (xy[b, 1] - ay) * (qx - ax)) / area
    return z[a] + wb * (z[b] - z[a]) + wc * (z[c] - z[a])
