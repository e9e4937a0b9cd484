"""The Chen-Huang scan-line sweep: first hull, hull walk from p(i-1), the triangles and their
neighbours (kernels/flips.py: ``tv``, ``nb``; edges are implicit, sides of triangles).

Input: distinct points in scan-line order (x, then y). The convex hull is a doubly linked
list over point ids (``hull_next``, ``hull_prev``, CCW) with ``hull_tri[v]`` the triangle
whose side v -> hull_next[v] is the hull edge (the interior on its left); each update is O(1)
per hull vertex removed. Point p(i-1) is always on the hull (the paper's theorem 1) and at
least one of its two hull edges sees p(i) (theorem 5); the visible edges are contiguous
(theorem 2), so walking out from p(i-1) in both directions while p(i) is strictly right of the
edge finds them all. An edge
p(i) is collinear with is not visible: no zero-area triangle is made.

Status codes (the kernel never raises): 0 ok, 1 all points collinear, 2 fewer than 3 points,
3 no visible hull edge (input not in scan-line order or not distinct), 4 flip bound reached.
"""

import numpy as np

from tinbuild._jit import jit, jit_inline
from tinbuild.kernels.flips import (
    flip_loop,
    grown,
    legalize_around,
    nxt,
    set_mark,
    side_at,
    side_to,
)
from tinbuild.kernels.predicates import orient2d

OK = 0
COLLINEAR = 1
TOO_FEW = 2
NOT_SORTED = 3
FLIP_LIMIT = 4


@jit_inline
def _join(nb, t, k, u, j):
    """Triangles t (side k) and u (side j) share an edge."""
    nb[t, k] = u
    nb[u, j] = t


@jit
def sweep_into(
    xy, incremental, join_runs, tv, nb, hull_next, hull_prev, hull_tri, comparisons, counters
):
    """Triangulate distinct points ``xy`` ((n, >= 2) float64, C order; columns 0, 1 are x, y)
    in scan-line order, into caller-provided tables.

    ``incremental``: legalise right after each insertion (True), or leave every flip to
    ``flips.flip_all`` after the whole sweep (False, the paper's order). ``join_runs``: join
    vertical runs (>= 3 points of equal x) at once (``insert_run``) instead of one point at a
    time as the paper does. ``tv``/``nb`` (>= 2n, 3) are the triangles' vertices and
    neighbours (kernels/flips.py), the hull arrays (n,) are filled with -1 (``hull_tri[v]``:
    the triangle whose side v -> hull_next[v] is the hull edge), ``comparisons[i]`` receives
    the hull-edge tests made to insert point i and ``counters`` (int64) [flip tests, flips] is
    added to.

    Returns (status, first, triangles used); ``first`` is the index of the first point off
    the line p0 p1."""
    n = xy.shape[0]
    if n < 3:
        return TOO_FEW, 0, 0
    # first point off the line p0 p1
    k = 2
    while k < n and orient2d(xy[0, 0], xy[0, 1], xy[1, 0], xy[1, 1], xy[k, 0], xy[k, 1]) == 0.0:
        k += 1
    if k == n:
        return COLLINEAR, k, 0
    stack = np.empty(max(1024, k + 8), np.int32)  # grows (flips.grown) when it must

    # --- first hull: fan p_k to the collinear chain p0 ... p(k-1) --------------------------
    nt = np.int64(0)  # not Literal[int](0): one compiled signature per callee
    left = orient2d(xy[0, 0], xy[0, 1], xy[1, 0], xy[1, 1], xy[k, 0], xy[k, 1]) > 0.0
    for j in range(k - 1):
        # side 0 is the chain edge; the spokes j -> k and j+1 -> k are shared with the
        # triangles of j - 1 and j + 1
        if left:  # (j, j+1, k) is CCW: side 1 j+1 -> k, side 2 k -> j
            tv[nt, 0] = j
            tv[nt, 1] = j + 1
            tv[nt, 2] = k
            nb[nt, 0] = -1
            nb[nt, 1] = -1
            nb[nt, 2] = nt - 1 if j > 0 else -1
        else:  # (j+1, j, k) is CCW: side 1 j -> k, side 2 k -> j+1
            tv[nt, 0] = j + 1
            tv[nt, 1] = j
            tv[nt, 2] = k
            nb[nt, 0] = -1
            nb[nt, 1] = nt - 1 if j > 0 else -1
            nb[nt, 2] = -1
        if j > 0:
            if left:
                nb[nt - 1, 1] = nt
            else:
                nb[nt - 1, 2] = nt
        nt += 1
    if left:  # CCW hull 0 -> 1 -> ... -> k-1 -> k -> 0
        for j in range(k - 1):
            hull_next[j] = j + 1
            hull_tri[j] = j
        hull_next[k - 1] = k
        hull_tri[k - 1] = k - 2
        hull_next[k] = 0
        hull_tri[k] = 0
    else:  # CCW hull 0 -> k -> k-1 -> ... -> 1 -> 0
        hull_next[0] = k
        hull_tri[0] = 0
        hull_next[k] = k - 1
        hull_tri[k] = k - 2
        for j in range(1, k):
            hull_next[j] = j - 1
            hull_tri[j] = j - 1
    for v in range(k + 1):
        hull_prev[hull_next[v]] = v
    hull_size = k + 1
    if incremental:
        # triangle t = (j, j+1, k) or (j+1, j, k): side 0 (the chain edge) is opposite p_k
        for t in range(nt):
            stack[t] = 4 * t
        stack = legalize_around(xy, tv, nb, hull_tri, k, stack, nt, counters)

    # --- the sweep --------------------------------------------------------------------------
    mark = np.zeros(0, np.uint8)  # stack marks for the seam flips of vertical runs
    i = k
    while i + 1 < n:
        i += 1
        px = xy[i, 0]
        if join_runs and px > xy[i - 1, 0] and i + 2 < n and xy[i + 2, 0] == px:
            # a vertical run of >= 3 points right of all before it: a column of a grid
            r = 3
            while i + r < n and xy[i + r, 0] == px:
                r += 1
            if mark.shape[0] == 0:
                mark = np.zeros(3 * tv.shape[0], np.uint8)
            st, nt2, hs2, stack = insert_run(
                xy,
                i,
                r,
                tv,
                nb,
                hull_next,
                hull_prev,
                hull_tri,
                nt,
                hull_size,
                comparisons,
                counters,
                incremental,
                mark,
                stack,
            )
            if st == OK:
                nt = nt2
                hull_size = hs2
                i += r - 1
                continue
        # walk forward (CCW) from p(i-1) while p_i is strictly right of w -> next(w), and
        # backward while it is strictly right of prev(u) -> u: the visible chain u ... w
        w, c_fwd = _upper_tangent(xy, hull_next, i - 1, i, hull_size)
        u, c_back = _lower_tangent(xy, hull_prev, i - 1, i, hull_size)
        comparisons[i] = c_fwd + c_back
        if u == w or (c_fwd - 1) + (c_back - 1) >= hull_size:  # each walk ends on a failed test
            return NOT_SORTED, k, nt
        # join p_i to the visible chain u -> ... -> w: triangle (a, p_i, b) for each hull
        # edge a -> b, sides a -> p_i (shared with the previous one), p_i -> b, b -> a
        first = nt
        sp = np.int64(0)  # not Literal[int](0): one compiled signature per callee
        a = u
        while a != w:
            b = hull_next[a]
            x = hull_tri[a]
            tv[nt, 0] = a
            tv[nt, 1] = i
            tv[nt, 2] = b
            nb[nt, 0] = nt - 1 if a != u else -1
            nb[nt, 1] = -1
            _join(nb, nt, 2, x, side_at(tv, x, a))
            if a != u:
                nb[nt - 1, 1] = nt
            if sp + 1 > stack.shape[0]:  # no call (and no refcount) when it fits
                stack = grown(stack, sp + 1)
            stack[sp] = 4 * nt + 2  # side 2 (b -> a, the old hull edge) is opposite p_i
            sp += 1
            nt += 1
            if a != u:
                hull_next[a] = -1
                hull_prev[a] = -1
                hull_tri[a] = -1
                hull_size -= 1
            a = b
        hull_next[u] = i
        hull_tri[u] = first
        hull_prev[i] = u
        hull_next[i] = w
        hull_tri[i] = nt - 1
        hull_prev[w] = i
        hull_size += 1
        if incremental:
            stack = legalize_around(xy, tv, nb, hull_tri, i, stack, sp, counters)

    return OK, k, nt


@jit_inline
def _lower_tangent(xy, hull_prev, v, b, limit):
    """Walk clockwise from hull vertex v while b is strictly right of the hull edge
    prev -> v: to the touching point of the lower tangent from b (the clockwise end of the
    chain b sees). Returns (vertex, orientation tests made)."""
    count = 0
    while count < limit:
        w = hull_prev[v]
        count += 1
        if orient2d(xy[v, 0], xy[v, 1], xy[b, 0], xy[b, 1], xy[w, 0], xy[w, 1]) < 0.0:
            v = w
        else:
            break
    return v, count


@jit_inline
def _upper_tangent(xy, hull_next, v, t, limit):
    """Walk counter-clockwise from hull vertex v while t is strictly right of the hull edge
    v -> next: to the touching point of the upper tangent from t. Returns (vertex, tests)."""
    count = 0
    while count < limit:
        w = hull_next[v]
        count += 1
        if orient2d(xy[t, 0], xy[t, 1], xy[v, 0], xy[v, 1], xy[w, 0], xy[w, 1]) < 0.0:
            v = w
        else:
            break
    return v, count


@jit_inline
def incircle_float(xy, a, b, c, d):
    """The plain floating-point in-circle determinant (not exact: for choices only)."""
    adx = xy[a, 0] - xy[d, 0]
    ady = xy[a, 1] - xy[d, 1]
    bdx = xy[b, 0] - xy[d, 0]
    bdy = xy[b, 1] - xy[d, 1]
    cdx = xy[c, 0] - xy[d, 0]
    cdy = xy[c, 1] - xy[d, 1]
    return (
        (adx * adx + ady * ady) * (bdx * cdy - cdx * bdy)
        + (bdx * bdx + bdy * bdy) * (cdx * ady - adx * cdy)
        + (cdx * cdx + cdy * cdy) * (adx * bdy - bdx * ady)
    )


@jit
def _zip_step(xy, l, r, top, hull_next, hull_prev, cl):
    """Which triangle the zipper adds on base l -> r: 0 (advance on the hull, apex next(l)),
    1 (advance on the run, apex r + 1) or -1 (neither is valid)."""
    ok_l = False
    ok_r = False
    if cl > 0:
        l2 = hull_next[l]
        ok_l = orient2d(xy[l, 0], xy[l, 1], xy[r, 0], xy[r, 1], xy[l2, 0], xy[l2, 1]) > 0.0
    if r < top:
        r2 = r + 1
        lu = hull_next[l]
        ld = hull_prev[l]
        # r2 must be outside the hull's angle at l (the run side needs no test: it is a
        # vertical segment right of every hull point)
        ok_r = (
            orient2d(xy[l, 0], xy[l, 1], xy[lu, 0], xy[lu, 1], xy[r2, 0], xy[r2, 1]) < 0.0
            or orient2d(xy[ld, 0], xy[ld, 1], xy[l, 0], xy[l, 1], xy[r2, 0], xy[r2, 1]) < 0.0
        )
    if ok_l and ok_r:
        # the choice only saves flips (either triangle is valid): a float estimate will do
        if incircle_float(xy, l, r, hull_next[l], r + 1) > 0.0:
            return 1
        return 0
    if ok_l:
        return 0
    if ok_r:
        return 1
    return -1


@jit
def insert_run(
    xy,
    b,
    r,
    tv,
    nb,
    hull_next,
    hull_prev,
    hull_tri,
    nt,
    hull_size,
    comparisons,
    counters,
    incremental,
    mark,
    stack,
):
    """Join a vertical run b .. b + r - 1 (equal x, right of every point before it) at once.

    Joined one point at a time, the run's first point would see the whole previous column and
    fan to it, and every later point of the run would undo that fan with flips: O(r) flips a
    point, O(n^1.5) on an exact grid. Instead: the lower tangent from b and the upper tangent
    from the run's top t (walks from p(b-1) as in the sweep), then a zipper up the pocket
    between the hull's facing chain and the run, as in kernels/merge.py, then the seam's flips.
    The zipper is run dry first; if it cannot finish (status 1) nothing has been changed and
    the caller joins the points one by one. Returns (status, nt, hull_size, stack)."""
    t = b + r - 1
    v = b - 1
    l0, c0 = _lower_tangent(xy, hull_prev, v, b, hull_size)
    lu, c1 = _upper_tangent(xy, hull_next, v, t, hull_size)
    if l0 == lu:
        return 1, nt, hull_size, stack
    cl = 0
    w = l0
    while w != lu and cl <= hull_size:
        w = hull_next[w]
        cl += 1
    if cl > hull_size:
        return 1, nt, hull_size, stack
    # dry run
    l = l0
    rr = b
    c = cl
    while c > 0 or rr < t:
        step = _zip_step(xy, l, rr, t, hull_next, hull_prev, c)
        if step < 0:
            return 1, nt, hull_size, stack
        if step == 0:
            l = hull_next[l]
            c -= 1
        else:
            rr += 1
    for j in range(b, t + 1):
        comparisons[j] = -1  # joined with the run: counted in counters[4], not per point
    counters[2] += 1
    counters[3] += r
    counters[4] += c0 + c1
    # each zipper triangle has the base l -> rr as side 0 (shared with the one before, the
    # first one's is the lower tangent l0 -> b, a hull edge) and the next base as side ``up``
    seeds = np.empty(2 * (cl + r) + 8, np.int32)
    ns = np.int64(0)  # not Literal[int](0): one compiled signature per callee
    l = l0
    rr = b
    c = cl
    removed = 0
    first = nt
    up = 0
    while c > 0 or rr < t:
        step = _zip_step(xy, l, rr, t, hull_next, hull_prev, c)
        tri = nt
        nt += 1
        tv[tri, 0] = l
        tv[tri, 1] = rr
        nb[tri, 0] = -1
        nb[tri, 1] = -1
        nb[tri, 2] = -1
        if tri != first:
            _join(nb, tri, 0, tri - 1, up)
        if step == 0:
            # (l, rr, l2): side 1 rr -> l2 the new base, side 2 l2 -> l the hull edge l -> l2
            l2 = hull_next[l]
            x = hull_tri[l]
            tv[tri, 2] = l2
            _join(nb, tri, 2, x, side_at(tv, x, l))
            seeds[ns] = 4 * tri + 2
            ns += 1
            up = 1
            if l != l0:
                hull_next[l] = -1
                hull_prev[l] = -1
                hull_tri[l] = -1
                removed += 1
            l = l2
            c -= 1
        else:
            # (l, rr, rr + 1): side 1 the run edge rr -> rr + 1 (a hull edge), side 2 the new
            # base rr + 1 -> l
            tv[tri, 2] = rr + 1
            hull_tri[rr] = tri
            up = 2
            rr += 1
        if tri != first:  # the previous base, now between two triangles
            seeds[ns] = 4 * tri
            ns += 1
    # the last base, side ``up`` of the last triangle, is the upper tangent t -> lu
    hull_next[l0] = b
    hull_prev[b] = l0
    hull_tri[l0] = first
    for j in range(b, t):
        hull_next[j] = j + 1
        hull_prev[j + 1] = j
    hull_next[t] = lu
    hull_prev[lu] = t
    hull_tri[t] = nt - 1
    hull_size += r - removed
    if incremental:
        sp = np.int64(0)  # not Literal[int](0): one compiled signature per callee
        for q in range(ns):
            e = seeds[q]
            if mark[3 * (e >> 2) + (e & 3)] != 1:  # (2: tested before, see flips.flip_loop)
                if sp + 1 > stack.shape[0]:  # no call (and no refcount) when it fits
                    stack = grown(stack, sp + 1)
                set_mark(nb, mark, e >> 2, e & 3, 1)
                stack[sp] = e
                sp += 1
        if flip_loop(xy, tv, nb, hull_tri, mark, stack, sp, counters, np.int64(1) << 62) != 0:
            return 2, nt, hull_size, stack
    return 0, nt, hull_size, stack


@jit
def hull_walk(tv, nb):
    """The hull, CCW from its lowest-numbered vertex: rows (triangle, side k) of its sides
    (side k of the triangle runs from a hull vertex to the next). Walks around each hull
    vertex through the neighbours, so nothing of size n is made."""
    nt = tv.shape[0]
    t0 = -1
    k0 = -1
    for t in range(nt):
        for k in range(3):
            if nb[t, k] < 0 and (t0 < 0 or tv[t, k] < tv[t0, k0]):
                t0 = t
                k0 = k
    h = 0
    t = t0
    k = k0
    cap = 64
    out = np.empty((cap, 2), np.int64)
    while True:
        if h == cap:
            bigger = np.empty((2 * cap, 2), np.int64)
            bigger[:h] = out
            out = bigger
            cap *= 2
        out[h, 0] = t
        out[h, 1] = k
        h += 1
        # the next hull side starts at v, the end of this one: turn around v
        j = nxt(k)
        steps = 0
        while nb[t, j] >= 0 and steps <= nt:
            u = nb[t, j]
            j = nxt(side_to(nb, u, t))
            t = u
            steps += 1
        k = j
        if (t == t0 and k == k0) or h > nt + 2:
            break
    return out[:h].copy()
