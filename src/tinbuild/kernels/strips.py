"""Many short sweeps: the points cut into vertical strips, each strip swept along y, the strips
stitched left to right.

Why (docs/benchmarks.md, "Why flips per point grow with n"): the scan-line sweep's front is a
line across the whole point set, and the hull chain along it has few vertices, so each new point
is first joined to far-away hull vertices and the flips undo long slivers; the flips a point
grow with the log of the front's length in point spacings, and at 10M points the front's
triangles are spread over the whole edge table (a cache miss per flip test). Swept along y, a
strip of width w has a front w long: fewer flips and a working set that fits in cache.

A strip is swept in its own coordinates turned by +90 degrees, (x, y) -> (-y, x), an exact
negation and swap that keeps CCW as CCW: its scan-line order is y descending, then x ascending.
``sweep.sweep_into`` fills the strip's slice of the tables (kernels/flips.py's ``tv``, ``nb``)
with local point ids; ``place`` moves the rows down behind the strips already placed, renumbers
them to global point and triangle ids, and writes the strip's hull into the global hull links;
``join`` zips it to the points on its left (kernels/merge.py's zipper) and legalises the seam.
"""

import numpy as np

from tinbuild._jit import jit
from tinbuild.kernels.merge import OK, flip_seeds, zipper
from tinbuild.kernels.sort import float_keys, radix_sort_pairs


@jit
def strip_order(xy, a, b):
    """The scan-line order of the turned strip a .. b - 1: y descending, ties in point order
    (x ascending), i.e. ``np.argsort(-xy[a:b, 1], kind="stable")``, by the stable radix sort
    of kernels/sort.py on the y keys complemented (int64, local ids)."""
    keys = float_keys(np.ascontiguousarray(xy[a:b, 1]))
    for i in range(keys.shape[0]):
        keys[i] = ~keys[i]  # complemented keys sort in descending order of y
    order = np.arange(b - a).astype(np.int64)
    radix_sort_pairs(keys, order)
    return order


@jit
def turned(xy, a, order):
    """The strip's points ``a + order[j]`` turned by +90 degrees, in its scan-line order."""
    ns = order.shape[0]
    out = np.empty((ns, 2))
    for j in range(ns):
        g = a + order[j]
        out[j, 0] = -xy[g, 1]
        out[j, 1] = xy[g, 0]
    return out


@jit
def place(tv, nb, a, order, src_t, nt_s, dst_t, hs, hn, hp, he, mark):
    """Move a strip's rows down (dst <= src: a forward copy is safe) and renumber them: local
    point j becomes global ``a + order[j]``, local triangle ids get ``+ dst_t``; move its
    side marks (``mark``, one byte a side, see kernels/flips.py) with its rows; copy its
    hull links ``hs`` (3, ns: next, prev, triangle; local) to ``hn``, ``hp``, ``he``
    (global)."""
    for i in range(nt_s):
        for k in range(3):
            tv[dst_t + i, k] = a + order[tv[src_t + i, k]]
            u = nb[src_t + i, k]
            nb[dst_t + i, k] = u + dst_t if u >= 0 else -1
            mark[3 * (dst_t + i) + k] = mark[3 * (src_t + i) + k]
    for j in range(order.shape[0]):
        g = a + order[j]
        if hs[0, j] >= 0:
            hn[g] = a + order[hs[0, j]]
            hp[g] = a + order[hs[1, j]]
            he[g] = hs[2, j] + dst_t
        else:
            hn[g] = -1
            hp[g] = -1
            he[g] = -1


@jit
def join(xy, m, tv, nb, nt, hn, hp, he, mark, counters):
    """Zip the hull of points m.. (the strip just placed) to that of points ..m-1 and legalise
    the seam; ``mark`` (3T,) holds no 1; the zipper's new triangles' marks are cleared, and
    every edge the legalisation tests is left marked 0, or 2 if it is a tie now
    (flips.flip_loop), so that with the strips' own tie flags (ties.mark_ties) the marks flag
    every edge the ties must test. Returns (status, nt)."""
    nt0 = nt
    st, nt, seam, ns = zipper(xy, m, hn, hp, he, tv, nb, nt)
    if st != OK:
        return st, nt
    for i in range(3 * nt0, 3 * nt):
        mark[i] = 0
    if flip_seeds(xy, tv[:nt], nb[:nt], he, mark, seam, ns, counters) != 0:
        return 1, nt
    return OK, nt
