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
point n - 1 - j. The right half's tables are moved down behind the left half's and renumbered.
"""

import numpy as np

from tinbuild._jit import jit, jit_inline
from tinbuild.kernels.flips import flip_loop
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
def move_and_renumber(ed, te, tv, n, src_e, ne_r, dst_e, src_t, nt_r, dst_t):
    """Move the right half's rows down (dst <= src: a forward copy is safe) and renumber
    points (j -> n - 1 - j), edges (+ dst_e) and triangles (+ dst_t)."""
    for i in range(ne_r):
        a = ed[src_e + i, 0]
        b = ed[src_e + i, 1]
        lt = ed[src_e + i, 2]
        rt = ed[src_e + i, 3]
        ed[dst_e + i, 0] = n - 1 - a
        ed[dst_e + i, 1] = n - 1 - b
        ed[dst_e + i, 2] = lt + dst_t if lt >= 0 else -1
        ed[dst_e + i, 3] = rt + dst_t if rt >= 0 else -1
    for i in range(nt_r):
        for k in range(3):
            tv[dst_t + i, k] = n - 1 - tv[src_t + i, k]
            te[dst_t + i, k] = te[src_t + i, k] + dst_e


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
def zipper(xy, m, hn, hp, he, ed, te, tv, ne, nt):
    """Tile the pocket between the hulls of points ..m-1 and m.., from the lower to the upper
    tangent. ``hn``, ``hp``, ``he``: both hulls' CCW links and hull edges in global ids; on
    success they are updated to the joined hull at the four tangent points (the links of the
    vertices that left the hull are stale). Returns (status, ne, nt, seam, nseam),
    ``seam[:nseam]`` the edges to legalise."""
    n = xy.shape[0]
    st, l, r, lu, ru = tangents(xy, m, hn, hp)
    l0 = l
    r0 = r
    seam = np.empty(0, np.int32)
    if st != OK:
        return st, ne, nt, seam, 0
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
        return NO_TANGENT, ne, nt, seam, 0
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
        return NO_TANGENT, ne, nt, seam, 0
    seam = np.empty(2 * (cl + cr) + 8, np.int32)  # a chain edge and a cross edge per step
    ns = np.int64(0)  # not Literal[int](0): one compiled signature per callee
    first = ne
    base = ne  # l0 -> r0: the lower tangent, a hull edge with the first triangle on its left
    ed[ne, 0] = l
    ed[ne, 1] = r
    ed[ne, 2] = -1
    ed[ne, 3] = -1
    ne += 1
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
            return NO_CANDIDATE, ne, nt, seam, ns
        t = nt
        nt += 1
        ed[base, 2] = t
        if ok_l:
            # t = (l, r, l2): base l -> r, new base l2 -> r (t on its right), L's edge l -> l2
            h = he[l]
            ed[ne, 0] = l2
            ed[ne, 1] = r
            ed[ne, 2] = -1
            ed[ne, 3] = t
            tv[t, 0] = l
            tv[t, 1] = r
            tv[t, 2] = l2
            te[t, 0] = base
            te[t, 1] = ne
            te[t, 2] = h
            ed[h, 3] = t
            l = l2
            cl -= 1
        else:
            # t = (l, r, r2): base l -> r, R's edge r2 -> r, new base l -> r2 (t on its right)
            h = he[r2]
            ed[ne, 0] = l
            ed[ne, 1] = r2
            ed[ne, 2] = -1
            ed[ne, 3] = t
            tv[t, 0] = l
            tv[t, 1] = r
            tv[t, 2] = r2
            te[t, 0] = base
            te[t, 1] = h
            te[t, 2] = ne
            ed[h, 3] = t
            r = r2
            cr -= 1
        seam[ns] = h
        ns += 1
        if ed[base, 3] >= 0:  # the previous cross edge, now between two triangles
            seam[ns] = base
            ns += 1
        base = ne
        ne += 1
    # the last base is the upper tangent: a hull edge, turned so that its triangle is on the left
    s = ed[base, 0]
    ed[base, 0] = ed[base, 1]
    ed[base, 1] = s
    ed[base, 2] = ed[base, 3]
    ed[base, 3] = -1
    _link(hn, hp, he, l0, r0, first)  # the lower tangent l0 -> r0
    _link(hn, hp, he, ru, lu, base)  # the upper tangent ru -> lu
    return OK, ne, nt, seam, ns


@jit_inline
def _link(hn, hp, he, a, b, e):
    """Hull edge a -> b (edge id e) in the CCW hull links."""
    hn[a] = b
    hp[b] = a
    he[a] = e


@jit
def flip_from(xy, ed, te, tv, seeds, nseeds, counters):
    """The course's flip loop started from ``seeds`` only: hull edges marked, never pushed."""
    ne = ed.shape[0]
    mark = np.zeros(ne, np.uint8)
    for e in range(ne):
        if ed[e, 2] < 0 or ed[e, 3] < 0:
            mark[e] = 1
    return flip_seeds(xy, ed, te, tv, mark, seeds, nseeds, counters)


@jit
def flip_seeds(xy, ed, te, tv, mark, seeds, nseeds, counters):
    """The course's flip loop started from the ``seeds`` (interior edges) not on a stack
    (``mark`` != 1) only; it leaves 0 or 2 on every edge it tests (2: a tie, see
    flips.flip_loop). Status 1 if the flip bound is reached."""
    ne = ed.shape[0]
    stack = np.empty(2 * nseeds + 1024, np.int32)  # grows when it must
    sp = np.int64(0)  # not Literal[int](0): one compiled signature per callee
    for i in range(nseeds):
        e = seeds[i]
        if mark[e] != 1:
            mark[e] = 1
            stack[sp] = e
            sp += 1
    return flip_loop(xy, ed, te, tv, mark, stack, sp, counters, np.int64(ne) * np.int64(ne) + 16)


@jit
def hull_from_edges(ed, n):
    """hull_next / hull_edge from the edges with no right triangle (the interior on the left)."""
    hull_next = np.full(n, -1, np.int32)
    hull_edge = np.full(n, -1, np.int32)
    for e in range(ed.shape[0]):
        if ed[e, 3] < 0:
            hull_next[ed[e, 0]] = ed[e, 1]
            hull_edge[ed[e, 0]] = e
    return hull_next, hull_edge


@jit
def stitch(
    xy,
    m,
    ed,
    te,
    tv,
    ne_l,
    nt_l,
    src_e,
    ne_r,
    src_t,
    nt_r,
    hl_next,
    hl_prev,
    hl_edge,
    hr_next,
    hr_prev,
    hr_edge,
    counters,
):
    """Everything after the two half sweeps, in one kernel (one compiled module): move and
    renumber the right half, zip the pocket, legalise the seam. The caller rebuilds the hull
    links (:func:`hull_from_edges` of ``ed[:ne]``) once it has freed the halves' own.

    Returns (status, edges used, triangles used)."""
    n = xy.shape[0]
    move_and_renumber(ed, te, tv, n, src_e, ne_r, ne_l, src_t, nt_r, nt_l)
    hn = np.empty(n, np.int32)
    hp = np.empty(n, np.int32)
    he = np.empty(n, np.int32)
    for j in range(m):
        hn[j] = hl_next[j]
        hp[j] = hl_prev[j]
        he[j] = hl_edge[j]
    for j in range(n - m):  # the right half's local point j is global point n - 1 - j
        g = n - 1 - j
        hn[g] = n - 1 - hr_next[j] if hr_next[j] >= 0 else -1
        hp[g] = n - 1 - hr_prev[j] if hr_prev[j] >= 0 else -1
        he[g] = hr_edge[j] + ne_l if hr_edge[j] >= 0 else -1
    st, ne, nt, seam, ns = zipper(xy, m, hn, hp, he, ed, te, tv, ne_l + ne_r, nt_l + nt_r)
    if st != OK:
        return st, ne, nt
    if flip_from(xy, ed[:ne], te[:nt], tv[:nt], seam, ns, counters) != 0:
        return NO_CANDIDATE, ne, nt
    return OK, ne, nt
