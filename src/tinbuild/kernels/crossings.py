"""Whether any two segments cross: the test that lets a net of lines that meet only at their
vertices skip its arrangement (:func:`tinbuild.breaklines.arrangement`).

Two segments *cross properly* when each has the other's ends strictly on its two sides (four
exact orientations, none 0): they meet at one point inside both. Lines that share a vertex,
touch (an end on the other segment), pass exactly through a vertex or overlap along a line do
not cross properly. The constrain kernel (:mod:`tinbuild.kernels.constrain`) adds a crossing
point only when the segment it walks along properly crosses a constrained edge; before the
first such point every constrained edge lies exactly on its segment, so with no proper
crossing among the segments it adds none, and the arrangement would return the lines as they
are. A road network split at its junctions, contours, parcel boundaries that share their
corners: no crossing, and no arrangement to build.

The segments are binned in a grid of about one cell a segment (a segment in every cell its
bounding box meets: two segments that cross meet in a cell, the cells being a monotone
function of the coordinates), then the pairs of each cell are tested, their boxes first.
Long segments over many cells, or a cell holding very many, would make this quadratic: past a
budget of work it answers "unknown" (-1) and the arrangement is built as before.

:func:`crossing_pairs` lists the crossing pairs (a road network with a few bridges over it, a
few survey lines across contours: only those segments need an arrangement), and
:func:`split_at_crossings` cuts each segment at its crossing points (the arrangement made
directly, when no crossing points cluster).
"""

import math

import numpy as np

from tinbuild._jit import jit, jit_inline
from tinbuild.kernels.constrain import crossing_of
from tinbuild.kernels.predicates import orient2d


@jit
def _cross(xy, a, b, c, d):
    """Do segments a b and c d (point rows) cross properly? (exact)

    Segments that share an end (the same coordinates) do not: an orientation with two equal
    points is 0. That is said first, as the filtered predicate cannot tell an exact 0 from a
    small value and would take its exact stage (the pieces of an arrangement meet four at each
    crossing point)."""
    if _same(xy, a, c) or _same(xy, a, d) or _same(xy, b, c) or _same(xy, b, d):
        return False
    o1 = orient2d(xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[c, 0], xy[c, 1])
    if o1 == 0.0:
        return False
    o2 = orient2d(xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[d, 0], xy[d, 1])
    if o2 == 0.0 or (o1 > 0.0) == (o2 > 0.0):
        return False
    o3 = orient2d(xy[c, 0], xy[c, 1], xy[d, 0], xy[d, 1], xy[a, 0], xy[a, 1])
    if o3 == 0.0:
        return False
    o4 = orient2d(xy[c, 0], xy[c, 1], xy[d, 0], xy[d, 1], xy[b, 0], xy[b, 1])
    return o4 != 0.0 and (o3 > 0.0) != (o4 > 0.0)


@jit
def _same(xy, p, q):
    return xy[p, 0] == xy[q, 0] and xy[p, 1] == xy[q, 1]


@jit
def any_crossing(xy, seg, budget):
    """1 if two of the segments ``seg`` (s, 2) (rows of ``xy`` (n, 2)) cross properly, 0 if
    none does, -1 if telling would take more than ``budget`` cell entries or pair tests."""
    return _scan(xy, seg, budget, True, 0.0)[0]


@jit
def crossing_pairs(xy, seg, budget, pad):
    """``(k, pairs, near)``: every pair (i, j), i < j, of the segments ``seg`` that cross
    properly, ``pairs`` (k, 2), and with ``pad`` > 0 every other pair that comes within
    ``pad`` of each other (touching, sharing an end, or a near miss), ``near``; k = -1 past
    the ``budget``."""
    found, pairs, nn, near = _scan(xy, seg, budget, False, pad)
    return found, pairs[: max(found, 0)], near[:nn]


@jit
def _scan(xy, seg, budget, first, pad):
    """The grid and its pairs: with ``first``, 1 at the first crossing; else every crossing
    pair counted and stored (the lower segment first), and with ``pad`` > 0 the pairs that do
    not cross but come within ``pad`` (boxes grown by ``pad``). Returns ``(found, pairs,
    near count, near)``, found -1 past the ``budget``. A pair whose boxes meet is tested in
    one cell, that of their common box's lower corner (the cell of the larger of their lower
    cell indices, in x and in y: both segments are in it)."""
    pairs = np.empty((0 if first else seg.shape[0] + 64, 2), np.int64)
    near = np.empty((0 if pad <= 0.0 else seg.shape[0] + 64, 2), np.int64)
    nn = 0
    s = seg.shape[0]
    if s < 2:
        return 0, pairs, nn, near
    lo = np.empty((s, 2))
    hi = np.empty((s, 2))
    for i in range(s):
        for k in range(2):
            p = xy[seg[i, 0], k]
            q = xy[seg[i, 1], k]
            lo[i, k] = min(p, q) - pad
            hi[i, k] = max(p, q) + pad
    x0 = lo[:, 0].min()
    y0 = lo[:, 1].min()
    span = max(hi[:, 0].max() - x0, hi[:, 1].max() - y0)
    m = max(1, int(np.sqrt(s)))
    h = span / m if span > 0.0 else 1.0
    cx = np.empty((s, 2), np.int64)
    cy = np.empty((s, 2), np.int64)
    total = np.int64(0)
    for i in range(s):
        cx[i, 0] = min(m - 1, int((lo[i, 0] - x0) / h))
        cx[i, 1] = min(m - 1, int((hi[i, 0] - x0) / h))
        cy[i, 0] = min(m - 1, int((lo[i, 1] - y0) / h))
        cy[i, 1] = min(m - 1, int((hi[i, 1] - y0) / h))
        total += (cx[i, 1] - cx[i, 0] + 1) * (cy[i, 1] - cy[i, 0] + 1)
        if total > budget:
            return -1, pairs, nn, near
    start = np.zeros(m * m + 1, np.int64)
    for i in range(s):
        for gx in range(cx[i, 0], cx[i, 1] + 1):
            for gy in range(cy[i, 0], cy[i, 1] + 1):
                start[gx * m + gy + 1] += 1
    for c in range(m * m):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    cell = np.empty(total, np.int64)
    for i in range(s):
        for gx in range(cx[i, 0], cx[i, 1] + 1):
            for gy in range(cy[i, 0], cy[i, 1] + 1):
                c = gx * m + gy
                cell[fill[c]] = i
                fill[c] += 1
    tests = np.int64(0)
    found = 0
    for c in range(m * m):
        for p in range(start[c], start[c + 1]):
            i = cell[p]
            for q in range(p + 1, start[c + 1]):
                j = cell[q]
                tests += 1
                if tests > budget:
                    return -1, pairs, nn, near
                if lo[i, 0] > hi[j, 0] or lo[j, 0] > hi[i, 0]:
                    continue
                if lo[i, 1] > hi[j, 1] or lo[j, 1] > hi[i, 1]:
                    continue
                # the pair once: in the cell of its boxes' common corner (x0, y0) only
                if max(cx[i, 0], cx[j, 0]) * m + max(cy[i, 0], cy[j, 0]) != c:
                    continue
                if _cross(xy, seg[i, 0], seg[i, 1], seg[j, 0], seg[j, 1]):
                    if first:
                        return 1, pairs, nn, near
                    pairs = _put(pairs, found, min(i, j), max(i, j))
                    found += 1
                elif pad > 0.0 and _near(xy, seg[i, 0], seg[i, 1], seg[j, 0], seg[j, 1], pad):
                    near = _put(near, nn, min(i, j), max(i, j))
                    nn += 1
    return found, pairs, nn, near


@jit
def _put(rows, k, i, j):
    """rows[k] = (i, j), ``rows`` grown (doubled) when full; returns ``rows``."""
    if k == rows.shape[0]:
        more = np.empty((2 * k + 64, 2), np.int64)
        more[:k] = rows
        rows = more
    rows[k, 0] = i
    rows[k, 1] = j
    return rows


@jit
def _near(xy, a, b, c, d, pad):
    """Whether segments a b and c d, which do not cross properly, come within ``pad``: the
    nearest places of two such segments include an end of one (rounded arithmetic: ``pad``
    is far above its error). Segments that share an end do, at once."""
    if _same(xy, a, c) or _same(xy, a, d) or _same(xy, b, c) or _same(xy, b, d):
        return True
    pad2 = pad * pad
    return (_to_segment2(xy, a, c, d) <= pad2 or _to_segment2(xy, b, c, d) <= pad2
            or _to_segment2(xy, c, a, b) <= pad2 or _to_segment2(xy, d, a, b) <= pad2)  # fmt: skip


@jit
def _to_segment2(xy, v, a, b):
    """The squared distance from point v to the closed segment a b."""
    ax = xy[a, 0]
    ay = xy[a, 1]
    dx = xy[b, 0] - ax
    dy = xy[b, 1] - ay
    vx = xy[v, 0] - ax
    vy = xy[v, 1] - ay
    length2 = dx * dx + dy * dy
    t = (vx * dx + vy * dy) / length2 if length2 > 0.0 else 0.0
    t = min(max(t, 0.0), 1.0)
    ex = vx - t * dx
    ey = vy - t * dy
    return ex * ex + ey * ey


CLUSTER = 1  # :func:`split_at_crossings`: two crossing points (or one and an end) too close
CROSSED = 2  # :func:`split_at_crossings`: a rounded crossing point put a piece across another


@jit
def split_at_crossings(xy, z, kind, seg, pairs, near, pad):
    """The arrangement made directly: each segment cut at its crossing points.

    ``pairs`` (k, 2): every properly crossing pair (i, j), i < j (:func:`crossing_pairs`);
    ``kind`` (s,) HARD / SOFT (:mod:`tinbuild.kernels.constrain`). The crossing point of a
    pair is :func:`tinbuild.kernels.constrain.crossing_of` of its two segments, the lower
    first, from their own ends: a function of the two segments alone. Returns
    ``(status, points, pieces)``: ``points`` (k, 3) the crossing points (row ``len(xy) + p``
    in ``pieces``), ``pieces`` (m, 2) every segment's pieces from its first end to its last,
    through its crossing points in their order along it, segment after segment.

    ``status`` is CLUSTER (and the rest empty) when, along a segment, two crossing points, or
    a crossing point and an end, lie within what the rounding allows (16 times a few ulps of
    the coordinates and 2**-48 of the length, over the sine of the crossing's angle for a
    crossing point). Lines through (almost) one place then need the constrain kernel's rules,
    which make one vertex of them.

    ``status`` is CROSSED when a piece crosses another properly (exact), tested for the pieces
    of the ``near`` pairs (:func:`crossing_pairs`: segments that do not cross but come within
    the rounding of the crossing points, as a piece lies that close to its segment). A
    computed crossing point lies within a few ulps of the exact one (t is accurate to a few
    ulps, the point taken on the shorter segment). So two segments that cross properly cannot
    cross again: their pieces through their crossing point share it, and along each segment
    the next crossing points lie farther than the rounding over the sine of their angle (the
    cluster test), where the other pieces are farther from the other line than the rounding.
    Else the pieces meet only at their ends, where the segments met."""
    s = seg.shape[0]
    k = pairs.shape[0]
    npt = xy.shape[0]
    points = np.empty((k, 3))
    unc = np.empty(k)
    count = np.zeros(s + 1, np.int64)
    for p in range(k):
        count[pairs[p, 0] + 1] += 1
        count[pairs[p, 1] + 1] += 1
    for i in range(s):
        count[i + 1] += count[i]
    fill = count[:-1].copy()
    which = np.empty(2 * k, np.int64)
    along = np.empty(2 * k)
    for p in range(k):
        i = pairs[p, 0]
        j = pairs[p, 1]
        a = seg[i, 0]
        b = seg[i, 1]
        u = seg[j, 0]
        w = seg[j, 1]
        px, py, pz, t, r = crossing_of(xy, z, a, b, kind[i], u, w, kind[j])
        points[p, 0] = px
        points[p, 1] = py
        points[p, 2] = pz
        abx = xy[b, 0] - xy[a, 0]
        aby = xy[b, 1] - xy[a, 1]
        uwx = xy[w, 0] - xy[u, 0]
        uwy = xy[w, 1] - xy[u, 1]
        lab = math.hypot(abx, aby)
        luw = math.hypot(uwx, uwy)
        sine = abs(abx * uwy - aby * uwx) / (lab * luw)
        if not sine > 2.0**-30:
            return CLUSTER, np.empty((0, 3)), np.empty((0, 2), np.int64)
        unc[p] = _rounding(px, py, max(lab, luw)) / sine
        which[fill[i]] = p
        along[fill[i]] = t
        fill[i] += 1
        which[fill[j]] = p
        along[fill[j]] = r
        fill[j] += 1
    pieces = np.empty((s + 2 * k, 2), np.int64)
    m = 0
    for i in range(s):
        a = seg[i, 0]
        b = seg[i, 1]
        lo = count[i]
        hi = count[i + 1]
        if hi == lo:
            pieces[m, 0] = a
            pieces[m, 1] = b
            m += 1
            continue
        order = np.argsort(along[lo:hi], kind="mergesort")
        length = math.hypot(xy[b, 0] - xy[a, 0], xy[b, 1] - xy[a, 1])
        prev = a
        prev_x = xy[a, 0]
        prev_y = xy[a, 1]
        prev_unc = _rounding(prev_x, prev_y, length)
        for q in range(hi - lo + 1):
            if q < hi - lo:
                p = which[lo + order[q]]
                cur = npt + p
                cx = points[p, 0]
                cy = points[p, 1]
                cu = unc[p]
            else:
                cur = b
                cx = xy[b, 0]
                cy = xy[b, 1]
                cu = _rounding(cx, cy, length)
            if math.hypot(cx - prev_x, cy - prev_y) <= prev_unc + cu:
                return CLUSTER, np.empty((0, 3)), np.empty((0, 2), np.int64)
            pieces[m, 0] = prev
            pieces[m, 1] = cur
            m += 1
            prev = cur
            prev_x = cx
            prev_y = cy
            prev_unc = cu
    pieces = pieces[:m]
    every = np.empty((npt + k, 2))
    every[:npt] = xy
    every[npt:] = points[:, :2]
    box = np.empty(4)
    for q in range(near.shape[0]):
        i = near[q, 0]
        j = near[q, 1]
        # only pieces meeting the common part of the two segments' boxes can cross
        ia, ib, ja, jb = seg[i, 0], seg[i, 1], seg[j, 0], seg[j, 1]
        box[0] = max(min(xy[ia, 0], xy[ib, 0]), min(xy[ja, 0], xy[jb, 0]))
        box[1] = min(max(xy[ia, 0], xy[ib, 0]), max(xy[ja, 0], xy[jb, 0]))
        box[2] = max(min(xy[ia, 1], xy[ib, 1]), min(xy[ja, 1], xy[jb, 1]))
        box[3] = min(max(xy[ia, 1], xy[ib, 1]), max(xy[ja, 1], xy[jb, 1]))
        for pi in range(count[i] + i, count[i + 1] + i + 1):
            a = pieces[pi, 0]
            b = pieces[pi, 1]
            if not _meets(every, a, b, box, pad):
                continue
            for pj in range(count[j] + j, count[j + 1] + j + 1):
                c = pieces[pj, 0]
                d = pieces[pj, 1]
                if _meets(every, c, d, box, pad) and _cross(every, a, b, c, d):
                    return CROSSED, np.empty((0, 3)), np.empty((0, 2), np.int64)
    return 0, points, pieces


@jit_inline
def _meets(xy, a, b, box, pad):
    """Whether the box of segment a b meets ``box`` (x0, x1, y0, y1) grown by ``pad``."""
    if max(xy[a, 0], xy[b, 0]) < box[0] - pad or min(xy[a, 0], xy[b, 0]) > box[1] + pad:
        return False
    return not (max(xy[a, 1], xy[b, 1]) < box[2] - pad or min(xy[a, 1], xy[b, 1]) > box[3] + pad)


@jit
def _rounding(x, y, length):
    """16 times the rounding a place at (x, y) on a segment of that length may carry: 8 ulps
    of the coordinates plus 2**-48 of the length (as the constrain kernel's tolerances)."""
    big = max(abs(x), abs(y))
    ulp = math.ldexp(1.0, math.frexp(big)[1] - 53) if big > 0.0 else 0.0
    return 16.0 * (8.0 * ulp + math.ldexp(length, -48))
