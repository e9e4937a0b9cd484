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

:func:`crossing_segments` marks every segment that crosses another: a road network with a few
bridges over it, a few survey lines across contours, build the arrangement of those alone.
"""

import numpy as np

from tinbuild._jit import jit
from tinbuild.kernels.predicates import orient2d


@jit
def _cross(xy, a, b, c, d):
    """Do segments a b and c d (point rows) cross properly? (exact)"""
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
def any_crossing(xy, seg, budget):
    """1 if two of the segments ``seg`` (s, 2) (rows of ``xy`` (n, 2)) cross properly, 0 if
    none does, -1 if telling would take more than ``budget`` cell entries or pair tests."""
    mark = np.zeros(0, np.uint8)
    return _scan(xy, seg, budget, mark, True, np.int64(0))


@jit
def crossing_segments(xy, seg, budget, mark, most):
    """``mark[i]`` = 1 for every segment that crosses another properly (``mark`` (s,) zeros
    on entry); returns the number of crossing pairs, -1 past the ``budget``, or -2 as soon as
    more than ``most`` segments are marked (the caller then takes them all)."""
    return _scan(xy, seg, budget, mark, False, most)


@jit
def _scan(xy, seg, budget, mark, first, most):
    """The grid and its pairs: with ``first``, 1 at the first crossing (``mark`` unused);
    else every crossing pair marked and counted (-2 past ``most`` marked segments). A pair
    whose boxes meet is tested in one cell, that of their common box's lower corner (the cell
    of the larger of their lower cell indices, in x and in y: both segments are in it)."""
    s = seg.shape[0]
    if s < 2:
        return 0
    lo = np.empty((s, 2))
    hi = np.empty((s, 2))
    for i in range(s):
        for k in range(2):
            p = xy[seg[i, 0], k]
            q = xy[seg[i, 1], k]
            lo[i, k] = min(p, q)
            hi[i, k] = max(p, q)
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
            return -1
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
    marked = np.int64(0)
    for c in range(m * m):
        for p in range(start[c], start[c + 1]):
            i = cell[p]
            for q in range(p + 1, start[c + 1]):
                j = cell[q]
                tests += 1
                if tests > budget:
                    return -1
                if lo[i, 0] > hi[j, 0] or lo[j, 0] > hi[i, 0]:
                    continue
                if lo[i, 1] > hi[j, 1] or lo[j, 1] > hi[i, 1]:
                    continue
                # the pair once: in the cell of its boxes' common corner (x0, y0) only
                if max(cx[i, 0], cx[j, 0]) * m + max(cy[i, 0], cy[j, 0]) != c:
                    continue
                if _cross(xy, seg[i, 0], seg[i, 1], seg[j, 0], seg[j, 1]):
                    if first:
                        return 1
                    marked += (1 - mark[i]) + (1 - mark[j])
                    mark[i] = 1
                    mark[j] = 1
                    found += 1
                    if marked > most:
                        return -2
    return found
