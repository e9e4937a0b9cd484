"""Two sweeps at once: the left half swept as the paper says, the right half swept from the
right (its coordinates turned by 180 degrees, an exact negation that keeps CCW as CCW), both on
their own core, then stitched.

The stitch: the lower and upper common tangents of the two hulls (exact orientation tests,
innermost points on collinear tangents), then a zipper up the pocket between the two facing hull
chains, one triangle per step on the base edge (l, r):

    L chain   l2              r2   R chain          candidate l2 = next of l on L's hull (up)
               \\  ?        ?  /                     candidate r2 = prev of r on R's hull (up)
                l ---------- r                      base edge l -> r, the new triangle above

A candidate is taken only if the new cross edge leaves both hulls at its end points (exact
orientation tests), so the pocket is tiled without overlap; between two valid candidates the
in-circle test picks the Delaunay one. The former hull chains and the cross edges are then
legalised with the course's flip loop (stack and marks). Every kernel returns a status; a
failure sends the caller back to the single sweep.

Ids: the left half keeps its point ids 0 .. m-1; the right half's local point j is global
point n - 1 - j. The right half's triangles are moved down behind the left half's and
renumbered. The tables are kernels/flips.py's ``tv`` and ``nb``.
"""

import numpy as np

from tinbuild._jit import jit, jit_inline
from tinbuild.kernels.flips import flip_loop, set_mark, side_at
from tinbuild.kernels.predicates import orient2d
from tinbuild.kernels.sweep import incircle_float

OK = 0
NO_CANDIDATE = 1
NO_TANGENT = 2


@jit
def right_half(xy, m):
    """The right half's points, turned by 180 degrees, in its own scan-line order."""
    n = xy.shape[0]
    nr = n - m
    out = np.empty((nr, 2))
    for j in range(nr):
        out[j, 0] = -xy[n - 1 - j, 0]
        out[j, 1] = -xy[n - 1 - j, 1]
    return out


@jit
def move_and_renumber(tv, nb, n, src_t, nt_r, dst_t):
    """Move the right half's rows down (dst <= src: a forward copy is safe) and renumber
    points (j -> n - 1 - j) and triangles (+ dst_t)."""
    for i in range(nt_r):
        for k in range(3):
            tv[dst_t + i, k] = n - 1 - tv[src_t + i, k]
            u = nb[src_t + i, k]
            nb[dst_t + i, k] = u + dst_t if u >= 0 else -1


@jit_inline
def _o(xy, a, b, c):
    return orient2d(xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[c, 0], xy[c, 1])


@jit
def tangents(xy, m, hn, hp):
    """Lower (l0, r0) and upper (lu, ru) common tangents of the hulls of points ..m-1 and
    m.. (split by a vertical line; ``hn``/``hp`` the CCW hull links in global ids); status
    first."""
    n = xy.shape[0]
    limit = 4 * n + 8
    l = m - 1
    r = m
    steps = 0
    moved = True
    while moved and steps < limit:
        moved = False
        while steps < limit:
            l2 = hp[l]
            if _o(xy, l, r, l2) < 0.0:
                l = l2
                moved = True
                steps += 1
            else:
                break
        while steps < limit:
            r2 = hn[r]
            if _o(xy, l, r, r2) < 0.0:
                r = r2
                moved = True
                steps += 1
            else:
                break
    l0 = l
    r0 = r
    l = m - 1
    r = m
    moved = True
    while moved and steps < limit:
        moved = False
        while steps < limit:
            l2 = hn[l]
            if _o(xy, r, l, l2) < 0.0:
                l = l2
                moved = True
                steps += 1
            else:
                break
        while steps < limit:
            r2 = hp[r]
            if _o(xy, r, l, r2) < 0.0:
                r = r2
                moved = True
                steps += 1
            else:
                break
    if steps >= limit:
        return NO_TANGENT, l0, r0, l, r
    return OK, l0, r0, l, r


@jit
def zipper(xy, m, hn, hp, he, tv, nb, nt):
    """Tile the pocket between the hulls of points ..m-1 and m.., from the lower to the upper
    tangent. ``hn``, ``hp``, ``he``: both hulls' CCW links and hull triangles (``he[v]``: the
    triangle whose side v -> hn[v] is the hull edge) in global ids; on success they are
    updated to the joined hull at the four tangent points (the links of the vertices that left
    the hull are stale). Returns (status, nt, seam, nseam), ``seam[:nseam]`` the sides
    (``4 t + k``) to legalise."""
    n = xy.shape[0]
    st, l, r, lu, ru = tangents(xy, m, hn, hp)
    l0 = l
    r0 = r
    seam = np.empty(0, np.int32)
    if st != OK:
        return st, nt, seam, 0
    # the facing chains: L from l0 up (next) to lu, R from r0 up (prev) to ru. When both
    # tangents touch a hull at one vertex, the whole of that hull faces the other one.
    cl = 1
    v = hn[l]
    while v != lu and cl <= n:
        v = hn[v]
        cl += 1
    if l == lu:
        cl = 0
        v = l
        while True:
            v = hn[v]
            cl += 1
            if v == l or cl > n:
                break
    elif cl > n:
        return NO_TANGENT, nt, seam, 0
    cr = 1
    v = hp[r]
    while v != ru and cr <= n:
        v = hp[v]
        cr += 1
    if r == ru:
        cr = 0
        v = r
        while True:
            v = hp[v]
            cr += 1
            if v == r or cr > n:
                break
    elif cr > n:
        return NO_TANGENT, nt, seam, 0
    seam = np.empty(2 * (cl + cr) + 8, np.int32)  # a chain edge and a cross edge per step
    ns = np.int64(0)  # not Literal[int](0): one compiled signature per callee
    # each triangle has the base l -> r as side 0 (shared with the one before; the first one's
    # is the lower tangent l0 -> r0, a hull edge) and the next base as side ``up``
    first = nt
    up = 0
    while cl > 0 or cr > 0:
        ok_l = False
        ok_r = False
        l2 = -1
        r2 = -1
        if cl > 0:
            l2 = hn[l]
            # r strictly outside L's edge l -> l2, and l2 outside R's angle at r
            if _o(xy, l, r, l2) > 0.0:
                ru2 = hp[r]
                rd2 = hn[r]
                ok_l = _o(xy, ru2, r, l2) < 0.0 or _o(xy, r, rd2, l2) < 0.0
        if cr > 0:
            r2 = hp[r]
            if _o(xy, l, r, r2) > 0.0:
                lu2 = hn[l]
                ld2 = hp[l]
                ok_r = _o(xy, l, lu2, r2) < 0.0 or _o(xy, ld2, l, r2) < 0.0
        if ok_l and ok_r:
            # the choice only saves flips (either triangle is valid): a float estimate will do
            if incircle_float(xy, l, r, l2, r2) > 0.0:
                ok_l = False
            else:
                ok_r = False
        if not ok_l and not ok_r:
            return NO_CANDIDATE, nt, seam, ns
        t = nt
        nt += 1
        tv[t, 0] = l
        tv[t, 1] = r
        nb[t, 0] = -1
        if t != first:
            nb[t, 0] = t - 1
            nb[t - 1, up] = t
        if ok_l:
            # t = (l, r, l2): side 1 r -> l2 the new base, side 2 l2 -> l L's edge l -> l2
            x = he[l]
            tv[t, 2] = l2
            nb[t, 1] = -1
            nb[t, 2] = x
            nb[x, side_at(tv, x, l)] = t
            seam[ns] = 4 * t + 2
            up = 1
            l = l2
            cl -= 1
        else:
            # t = (l, r, r2): side 1 r -> r2 R's edge r2 -> r, side 2 r2 -> l the new base
            x = he[r2]
            tv[t, 2] = r2
            nb[t, 1] = x
            nb[t, 2] = -1
            nb[x, side_at(tv, x, r2)] = t
            seam[ns] = 4 * t + 1
            up = 2
            r = r2
            cr -= 1
        ns += 1
        if t != first:  # the previous cross edge, now between two triangles
            seam[ns] = 4 * t
            ns += 1
    # the last base, side ``up`` of the last triangle, is the upper tangent ru -> lu
    _link(hn, hp, he, l0, r0, first)  # the lower tangent l0 -> r0
    _link(hn, hp, he, ru, lu, nt - 1)  # the upper tangent ru -> lu
    return OK, nt, seam, ns


@jit_inline
def _link(hn, hp, he, a, b, t):
    """Hull edge a -> b (a side of triangle t) in the CCW hull links."""
    hn[a] = b
    hp[b] = a
    he[a] = t


@jit
def flip_from(xy, tv, nb, hl, seeds, nseeds, counters):
    """The course's flip loop started from ``seeds`` only (hull sides are never pushed)."""
    mark = np.zeros(3 * tv.shape[0], np.uint8)
    return flip_seeds(xy, tv, nb, hl, mark, seeds, nseeds, counters)


@jit
def flip_seeds(xy, tv, nb, hl, mark, seeds, nseeds, counters):
    """The course's flip loop started from the ``seeds`` (interior sides, ``4 t + k``) not on
    a stack (``mark`` != 1) only; it leaves 0 or 2 on every edge it tests (2: a tie, see
    flips.flip_loop). Status 1 if the flip bound is reached."""
    nt = tv.shape[0]
    stack = np.empty(2 * nseeds + 1024, np.int32)  # grows when it must
    sp = np.int64(0)  # not Literal[int](0): one compiled signature per callee
    for i in range(nseeds):
        e = seeds[i]
        t = e >> 2
        k = e & 3
        if mark[3 * t + k] != 1:
            set_mark(nb, mark, t, k, 1)
            stack[sp] = e
            sp += 1
    limit = np.int64(nt) * np.int64(nt) + 16
    return flip_loop(xy, tv, nb, hl, mark, stack, sp, counters, limit)


@jit
def stitch(
    xy,
    m,
    tv,
    nb,
    nt_l,
    src_t,
    nt_r,
    hl_next,
    hl_prev,
    hl_tri,
    hr_next,
    hr_prev,
    hr_tri,
    counters,
):
    """Everything after the two half sweeps, in one kernel (one compiled module): move and
    renumber the right half, zip the pocket, legalise the seam.

    Returns (status, triangles used)."""
    n = xy.shape[0]
    move_and_renumber(tv, nb, n, src_t, nt_r, nt_l)
    hn = np.empty(n, np.int32)
    hp = np.empty(n, np.int32)
    he = np.empty(n, np.int32)
    for j in range(m):
        hn[j] = hl_next[j]
        hp[j] = hl_prev[j]
        he[j] = hl_tri[j]
    for j in range(n - m):  # the right half's local point j is global point n - 1 - j
        g = n - 1 - j
        hn[g] = n - 1 - hr_next[j] if hr_next[j] >= 0 else -1
        hp[g] = n - 1 - hr_prev[j] if hr_prev[j] >= 0 else -1
        he[g] = hr_tri[j] + nt_l if hr_tri[j] >= 0 else -1
    st, nt, seam, ns = zipper(xy, m, hn, hp, he, tv, nb, nt_l + nt_r)
    if st != OK:
        return st, nt
    if flip_from(xy, tv[:nt], nb[:nt], he, seam, ns, counters) != 0:
        return NO_CANDIDATE, nt
    return OK, nt
