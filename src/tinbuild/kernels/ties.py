"""Cocircular ties broken the same way in every run: the TIN is unique.

Four points on one circle admit two Delaunay diagonals; the sweep keeps whichever it made first
(no flip on S == 0), so two runs over different point sets that share the four points (a tile
and the whole collection) could choose differently. :func:`break_ties` flips every interior edge
whose quadrilateral is exactly cocircular to the diagonal chosen by a symbolic perturbation
(Edelsbrunner and Mucke's simulation of simplicity): the lifted coordinate of point i becomes
``x**2 + y**2 + eps**(i + 1)`` for an infinitesimal ``eps``, the points being numbered in
scan-line order (x, then y). The perturbed in-circle determinant is the exact one plus
``sum_i eps**(i + 1) * C_i`` (C_i the cofactors), so where the exact one is 0 its sign is that
of the cofactor of the lowest-numbered of the four points: an orientation test of the other
three, never 0 since three distinct cocircular points are not collinear. That is the regular
triangulation of the perturbed lifted points: unique, and the same for any two point sets in
the quadrilateral's neighbourhood (the numbering only matters by its order, which is the
coordinates' order). Only exactly cocircular edges are ever flipped; the exact test decides all
others, so the TIN stays exactly Delaunay.

Finding the ties is one in-circle test per interior edge, most of the work: :func:`mark_ties`
does it with the floating-point filter alone (read only, so two threads can scan the two halves
of the edge table at once) and flags the edges it cannot decide, a superset of the exactly
cocircular ones; :func:`break_ties` then takes only the flagged edges in edge order. That is the
same sequence of flips as testing every edge in order: an edge not flagged is strictly legal,
and one whose quadrilateral a flip changed has been re-tested from the stack (and made legal)
before the scan reaches it. With the strips (kernels/strips.py) each strip is scanned by the
thread that swept it, on its own tables while they are in cache; the edges whose
quadrilaterals change after that are those the joins' flip loops test, and the loops flag
those that are ties then (flips.flip_loop).
"""

import numpy as np

from tinbuild._jit import jit
from tinbuild.kernels.flips import flip, grown, quad
from tinbuild.kernels.predicates import incircle, incircle_filter, orient2d


@jit
def perturbed_inside(xy, a, b, c, d):
    """Is d inside the circle through a, b, c (CCW), with ties broken by the perturbation?"""
    s = incircle(xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[c, 0], xy[c, 1], xy[d, 0], xy[d, 1])
    if s != 0.0:
        return s > 0.0
    low = min(min(a, b), min(c, d))
    if low == a:
        o = orient2d(xy[b, 0], xy[b, 1], xy[c, 0], xy[c, 1], xy[d, 0], xy[d, 1])
    elif low == b:
        o = -orient2d(xy[a, 0], xy[a, 1], xy[c, 0], xy[c, 1], xy[d, 0], xy[d, 1])
    elif low == c:
        o = orient2d(xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[d, 0], xy[d, 1])
    else:
        o = -orient2d(xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[c, 0], xy[c, 1])
    return o > 0.0


@jit
def mark_ties(xy, ed, te, tv, lo, hi, cand):
    """``cand[e]`` = 2 for the interior edges e in lo .. hi - 1 whose in-circle test the
    floating-point filter cannot decide (every exactly cocircular one among them), else 0
    (2 is "tested" for flips.flip_loop, so the flags can live in the strips' mark array).
    Reads the tables only."""
    for e in range(lo, hi):
        cand[e] = 0
        if ed[e, 2] < 0 or ed[e, 3] < 0:
            continue  # a hull edge
        t1, k1, t2, k2, a, b, c, d = quad(ed, te, tv, e)
        det, bound = incircle_filter(
            xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[c, 0], xy[c, 1], xy[d, 0], xy[d, 1]
        )
        if not (det > bound or -det > bound):
            cand[e] = 2


@jit
def break_ties(xy, ed, te, tv, cand):
    """Flip the exactly cocircular edges of a Delaunay TIN to the perturbation's diagonals
    (in place); returns the number of flips. The edges flagged (non-zero) in ``cand`` (by
    :func:`mark_ties`, or found cocircular by a flip loop since) are tested in edge order,
    and the four outer sides of each flipped quadrilateral again (from a small stack that
    grows only with the flips)."""
    ne = ed.shape[0]
    stack = np.empty(64, np.int32)
    sp = np.int64(0)  # not Literal[int](0): one compiled signature per callee
    flips = 0
    nxt_edge = np.int64(0)
    while True:
        if sp > 0:
            sp -= 1
            e = np.int64(stack[sp])
        else:
            while nxt_edge < ne and cand[nxt_edge] == 0:
                nxt_edge += 1  # strictly legal (or a hull edge), and unchanged since the scan
            if nxt_edge == ne:
                break
            e = nxt_edge
            nxt_edge += 1
        if ed[e, 2] < 0 or ed[e, 3] < 0:
            continue  # a hull edge
        t1, k1, t2, k2, a, b, c, d = quad(ed, te, tv, e)
        if not perturbed_inside(xy, a, b, c, d):
            continue
        flip(ed, te, tv, e, t1, k1, t2, k2)
        flips += 1
        if sp + 4 > stack.shape[0]:
            stack = grown(stack, sp + 4)
        for q in (te[t1, 0], te[t1, 1], te[t2, 0], te[t2, 1]):  # the quadrilateral's sides
            stack[sp] = q
            sp += 1
    return flips
