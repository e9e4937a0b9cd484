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
"""

import numpy as np

from tinbuild._jit import jit
from tinbuild.kernels.flips import flip, grown, quad
from tinbuild.kernels.predicates import incircle, orient2d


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
def break_ties(xy, ed, te, tv):
    """Flip the exactly cocircular edges of a Delaunay TIN to the perturbation's diagonals
    (in place); returns the number of flips. Every interior edge is tested once, in edge
    order, and the four outer sides of each flipped quadrilateral again (from a small stack
    that grows only with the flips: no array the size of the edge table is made)."""
    ne = ed.shape[0]
    stack = np.empty(64, np.int32)
    sp = np.int64(0)  # not Literal[int](0): one compiled signature per callee
    flips = 0
    nxt_edge = np.int64(0)
    while sp > 0 or nxt_edge < ne:
        if sp > 0:
            sp -= 1
            e = np.int64(stack[sp])
        else:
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
