"""The O(n) check of a triangulation (course, section VII) with exact predicates.

What is checked, and why it is enough:

1. counts: T = 2n - h - 2 and E = 3n - h - 3 (h hull vertices, collinear ones included);
2. every triangle is CCW with positive area (exact orient2d), its three sides are its edges,
   traversed start -> end where it is the edge's left triangle and end -> start where it is the
   right one; every edge has a triangle and is referenced back by each triangle it names;
3. every point is a vertex of some triangle (no point dropped);
4. the hull table is one closed loop of distinct vertices, its edges are exactly the edges with
   one triangle (on their left), each turn is a left turn or straight (exact orient2d), and the
   loop winds once;
5. every internal edge is legal: the apex of the right triangle is not strictly inside the
   circle of the left one (exact in-circle test, independent of the S test used to build);
   with breaklines, every internal edge that is not a breakline edge (``cons`` 0) is legal.

With 2-4, the triangles form a disk (Euler characteristic 1, one boundary loop) mapped to the
plane with every triangle positively oriented and the boundary onto a convex polygon winding
once: by a degree argument every point of the polygon is covered exactly once, so the triangles
tile the convex hull. With 5 the tiling is Delaunay (a triangulation without illegal edges is
Delaunay).

Returns (code, index): code 0 when valid, else the first failed check and the offending item.
"""

import math

import numpy as np

from tinbuild._jit import jit
from tinbuild.kernels.predicates import incircle, orient2d

VALID = 0
BAD_COUNT = 1
BAD_TRIANGLE_ORIENTATION = 2
BAD_EDGE_LINK = 3
UNUSED_POINT = 4
BAD_HULL = 5
NOT_CONVEX = 6
NOT_DELAUNAY = 7
BAD_INDEX = 8
BAD_CONSTRAINT = 9


@jit
def verify_tables(xy, ed, te, tv, hull, cons):
    x = xy[:, 0]
    y = xy[:, 1]
    es = ed[:, 0]
    ee = ed[:, 1]
    el = ed[:, 2]
    er = ed[:, 3]
    n = x.shape[0]
    ne = es.shape[0]
    nt = te.shape[0]
    h = hull.shape[0]
    if nt != 2 * n - h - 2 or ne != 3 * n - h - 3 or h < 3:
        return BAD_COUNT, -1
    used = np.zeros(n, np.uint8)
    for t in range(nt):
        for k in range(3):
            v = tv[t, k]
            e = te[t, k]
            if v < 0 or v >= n or e < 0 or e >= ne:
                return BAD_INDEX, t
            used[v] = 1
        a = tv[t, 0]
        b = tv[t, 1]
        c = tv[t, 2]
        if orient2d(x[a], y[a], x[b], y[b], x[c], y[c]) <= 0.0:
            return BAD_TRIANGLE_ORIENTATION, t
        for k in range(3):
            e = te[t, k]
            p = tv[t, k]
            q = tv[t, (k + 1) % 3]
            if el[e] == t:
                if es[e] != p or ee[e] != q:
                    return BAD_EDGE_LINK, e
            elif er[e] == t:
                if es[e] != q or ee[e] != p:
                    return BAD_EDGE_LINK, e
            else:
                return BAD_EDGE_LINK, e
    boundary = 0
    for e in range(ne):
        if es[e] == ee[e] or es[e] < 0 or es[e] >= n or ee[e] < 0 or ee[e] >= n:
            return BAD_EDGE_LINK, e
        for t in (el[e], er[e]):
            if t >= nt:
                return BAD_EDGE_LINK, e
            if t >= 0 and te[t, 0] != e and te[t, 1] != e and te[t, 2] != e:
                return BAD_EDGE_LINK, e
        if el[e] < 0 and er[e] < 0:
            return BAD_EDGE_LINK, e
        if el[e] < 0 or er[e] < 0:
            boundary += 1
    for v in range(n):
        if used[v] == 0:
            return UNUSED_POINT, v
    # the hull loop
    if boundary != h:
        return BAD_HULL, -1
    seen = np.zeros(n, np.uint8)
    for i in range(h):
        e = hull[i, 0]
        s = hull[i, 1]
        t = hull[i, 2]
        if e < 0 or e >= ne or s < 0 or s >= n or t < 0 or t >= n:
            return BAD_HULL, i
        if es[e] != s or ee[e] != t or el[e] < 0 or er[e] >= 0:
            return BAD_HULL, i
        if hull[(i + 1) % h, 1] != t:
            return BAD_HULL, i
        if seen[s]:
            return BAD_HULL, i
        seen[s] = 1
    turning = 0.0
    for i in range(h):
        a = hull[i, 1]
        b = hull[i, 2]
        c = hull[(i + 1) % h, 2]
        o = orient2d(x[a], y[a], x[b], y[b], x[c], y[c])
        ux = x[b] - x[a]
        uy = y[b] - y[a]
        vx = x[c] - x[b]
        vy = y[c] - y[b]
        dot = ux * vx + uy * vy
        if o < 0.0 or (o == 0.0 and dot <= 0.0):
            return NOT_CONVEX, i
        turning += math.atan2(ux * vy - uy * vx, dot)
    if abs(turning - 2.0 * math.pi) > 1.0:
        return NOT_CONVEX, -1
    # Delaunay: one in-circle test per internal edge that is not a breakline edge
    if cons.shape[0] != ne:
        return BAD_CONSTRAINT, -1
    for e in range(ne):
        if cons[e] > 2:
            return BAD_CONSTRAINT, e
        t1 = el[e]
        t2 = er[e]
        if t1 < 0 or t2 < 0 or cons[e] != 0:
            continue
        a = es[e]
        b = ee[e]
        c = -1
        for k in range(3):
            if te[t1, k] == e:
                c = tv[t1, (k + 2) % 3]
        d = -1
        for k in range(3):
            if te[t2, k] == e:
                d = tv[t2, (k + 2) % 3]
        if incircle(x[a], y[a], x[b], y[b], x[c], y[c], x[d], y[d]) > 0.0:
            return NOT_DELAUNAY, e
    return VALID, -1
