"""The Chen-Huang scan-line sweep: first hull, hull walk from p(i-1), the three tables.

Input: distinct points in scan-line order (x, then y). The convex hull is a doubly linked
list over point ids (``hull_next``, ``hull_prev``, CCW) with ``hull_edge[v]`` the directed edge
v -> hull_next[v], whose left triangle is the interior; each update is O(1) per hull vertex
removed. Point p(i-1) is always on the hull (the paper's theorem 1) and at least one of its two
hull edges sees p(i) (theorem 5); the visible edges are contiguous (theorem 2), so walking out
from p(i-1) in both directions while p(i) is strictly right of the edge finds them all. An edge
p(i) is collinear with is not visible: no zero-area triangle is made.

Status codes (the kernel never raises): 0 ok, 1 all points collinear, 2 fewer than 3 points,
3 no visible hull edge (input not in scan-line order or not distinct), 4 flip bound reached.
"""

import numpy as np

from tinbuild._jit import jit
from tinbuild.kernels.flips import legalize_around
from tinbuild.kernels.predicates import orient2d

OK = 0
COLLINEAR = 1
TOO_FEW = 2
NOT_SORTED = 3
FLIP_LIMIT = 4


@jit
def _new_edge(es, ee, el, er, ne, s, t):
    es[ne] = s
    ee[ne] = t
    el[ne] = -1
    er[ne] = -1
    return ne + 1


@jit
def _reverse_edge(es, ee, el, er, e):
    s = es[e]
    es[e] = ee[e]
    ee[e] = s
    t = el[e]
    el[e] = er[e]
    er[e] = t


@jit
def _empty_result(n):
    z1 = np.zeros(0, np.int32)
    z2 = np.zeros((0, 3), np.int32)
    zc = np.zeros(n, np.int32)
    return z1, z1, z1, z1, z2, z2, z1, z1, zc


@jit
def sweep(x, y, incremental):
    """Triangulate distinct points x, y (float64, scan-line order).

    ``incremental``: legalise right after each insertion (True), or leave every flip to
    ``flips.flip_all`` after the whole sweep (False, the paper's order).

    Returns (status, first, counters, es, ee, el, er, te, tv, hull_next, hull_edge, comparisons)
    where ``first`` is the index of the first point off the line p0 p1, ``counters`` int64
    [flip tests, flips] and ``comparisons[i]`` the hull-edge tests made to insert point i.
    """
    n = x.shape[0]
    counters = np.zeros(2, np.int64)
    if n < 3:
        r = _empty_result(n)
        return TOO_FEW, 0, counters, r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]
    # first point off the line p0 p1
    k = 2
    while k < n and orient2d(x[0], y[0], x[1], y[1], x[k], y[k]) == 0.0:
        k += 1
    if k == n:
        r = _empty_result(n)
        return COLLINEAR, k, counters, r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]

    max_e = 3 * n
    max_t = 2 * n
    es = np.empty(max_e, np.int32)
    ee = np.empty(max_e, np.int32)
    el = np.empty(max_e, np.int32)
    er = np.empty(max_e, np.int32)
    te = np.empty((max_t, 3), np.int32)
    tv = np.empty((max_t, 3), np.int32)
    hull_next = np.full(n, -1, np.int32)
    hull_prev = np.full(n, -1, np.int32)
    hull_edge = np.full(n, -1, np.int32)
    comparisons = np.zeros(n, np.int32)
    stack = np.empty(max_e, np.int32)

    # --- first hull: fan p_k to the collinear chain p0 ... p(k-1) --------------------------
    ne = 0
    nt = 0
    for j in range(k - 1):  # chain edges j -> j+1 get ids 0 .. k-2
        ne = _new_edge(es, ee, el, er, ne, j, j + 1)
    for j in range(k):  # spokes j -> k get ids k-1 .. 2k-2
        ne = _new_edge(es, ee, el, er, ne, j, k)
    left = orient2d(x[0], y[0], x[1], y[1], x[k], y[k]) > 0.0
    for j in range(k - 1):
        c = j
        sa = k - 1 + j
        sb = k + j
        if left:  # (j, j+1, k) is CCW
            tv[nt, 0] = j
            tv[nt, 1] = j + 1
            tv[nt, 2] = k
            te[nt, 0] = c
            te[nt, 1] = sb
            te[nt, 2] = sa
            el[c] = nt
            el[sb] = nt
            er[sa] = nt
        else:  # (j+1, j, k) is CCW
            tv[nt, 0] = j + 1
            tv[nt, 1] = j
            tv[nt, 2] = k
            te[nt, 0] = c
            te[nt, 1] = sa
            te[nt, 2] = sb
            er[c] = nt
            el[sa] = nt
            er[sb] = nt
        nt += 1
    if left:  # CCW hull 0 -> 1 -> ... -> k-1 -> k -> 0
        for j in range(k - 1):
            hull_next[j] = j + 1
            hull_edge[j] = j
        hull_next[k - 1] = k
        hull_edge[k - 1] = 2 * k - 2
        hull_next[k] = 0
        hull_edge[k] = k - 1
        _reverse_edge(es, ee, el, er, k - 1)  # spoke 0 -> k becomes k -> 0
    else:  # CCW hull 0 -> k -> k-1 -> ... -> 1 -> 0
        hull_next[0] = k
        hull_edge[0] = k - 1
        hull_next[k] = k - 1
        hull_edge[k] = 2 * k - 2
        _reverse_edge(es, ee, el, er, 2 * k - 2)  # spoke k-1 -> k becomes k -> k-1
        for j in range(1, k):
            hull_next[j] = j - 1
            hull_edge[j] = j - 1
            _reverse_edge(es, ee, el, er, j - 1)  # chain j-1 -> j becomes j -> j-1
    for v in range(k + 1):
        hull_prev[hull_next[v]] = v
    hull_size = k + 1
    if incremental:
        sp = 0
        for e in range(k - 1, 2 * k - 1):
            if el[e] >= 0 and er[e] >= 0:
                stack[sp] = e
                sp += 1
        legalize_around(x, y, es, ee, el, er, te, tv, k, stack, sp, counters)

    # --- the sweep --------------------------------------------------------------------------
    for i in range(k + 1, n):
        px = x[i]
        py = y[i]
        v = i - 1
        count = 0
        w = v  # walk forward (CCW) while p_i is strictly right of w -> next(w)
        steps = 0
        while steps < hull_size:
            nw = hull_next[w]
            count += 1
            if orient2d(x[w], y[w], x[nw], y[nw], px, py) < 0.0:
                w = nw
                steps += 1
            else:
                break
        u = v  # walk backward while p_i is strictly right of prev(u) -> u
        while steps < hull_size:
            pu = hull_prev[u]
            count += 1
            if orient2d(x[pu], y[pu], x[u], y[u], px, py) < 0.0:
                u = pu
                steps += 1
            else:
                break
        comparisons[i] = count
        if u == w or steps >= hull_size:
            return (
                NOT_SORTED,
                k,
                counters,
                es[:ne],
                ee[:ne],
                el[:ne],
                er[:ne],
                te[:nt],
                tv[:nt],
                hull_next,
                hull_edge,
                comparisons,
            )
        # join p_i to the visible chain u -> ... -> w
        spoke_a = ne
        ne = _new_edge(es, ee, el, er, ne, u, i)  # u -> p_i, a new hull edge
        spoke_u = spoke_a
        sp = 0
        a = u
        while a != w:
            b = hull_next[a]
            h = hull_edge[a]
            if b == w:
                spoke_b = ne
                ne = _new_edge(es, ee, el, er, ne, i, w)  # p_i -> w, a new hull edge
                el[spoke_b] = nt
            else:
                spoke_b = ne
                ne = _new_edge(es, ee, el, er, ne, b, i)
                er[spoke_b] = nt
            # triangle (a, p_i, b): sides a -> p_i (spoke_a, forward), p_i -> b, b -> a (h)
            tv[nt, 0] = a
            tv[nt, 1] = i
            tv[nt, 2] = b
            te[nt, 0] = spoke_a
            te[nt, 1] = spoke_b
            te[nt, 2] = h
            el[spoke_a] = nt
            er[h] = nt
            stack[sp] = h
            sp += 1
            nt += 1
            if a != u:
                hull_next[a] = -1
                hull_prev[a] = -1
                hull_edge[a] = -1
                hull_size -= 1
            a = b
            spoke_a = spoke_b
        hull_next[u] = i
        hull_edge[u] = spoke_u
        hull_prev[i] = u
        hull_next[i] = w
        hull_edge[i] = spoke_a
        hull_prev[w] = i
        hull_size += 1
        if incremental:
            legalize_around(x, y, es, ee, el, er, te, tv, i, stack, sp, counters)

    return (
        OK,
        k,
        counters,
        es[:ne],
        ee[:ne],
        el[:ne],
        er[:ne],
        te[:nt],
        tv[:nt],
        hull_next,
        hull_edge,
        comparisons,
    )


@jit
def hull_loop(hull_next, hull_edge, start):
    """The hull table, CCW from ``start``: rows (edge id, start point, end point)."""
    h = 1
    v = hull_next[start]
    while v != start and h <= hull_next.shape[0]:
        h += 1
        v = hull_next[v]
    out = np.empty((h, 3), np.int32)
    v = start
    for i in range(h):
        out[i, 0] = hull_edge[v]
        out[i, 1] = v
        out[i, 2] = hull_next[v]
        v = hull_next[v]
    return out
