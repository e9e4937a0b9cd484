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
of the triangles at once) and flags the sides it cannot decide, a superset of the exactly
cocircular ones; :func:`break_ties` then takes only the flagged sides in side order (3 t + k).
Every edge ends perturbed-legal: an edge not flagged is strictly legal and untouched, a flagged
one is tested, and one whose quadrilateral a flip changed (or that a flip moved to another
side) is pushed and re-tested from the stack. So the result is the perturbation's unique
triangulation, whatever the order of the tests. With the strips (kernels/strips.py) each
strip is scanned by the thread that swept it, on its own tables while they are in cache; the
edges whose quadrilaterals change after that are those the joins' flip loops test, and the
loops flag those that are ties then (flips.flip_loop).
"""

import numpy as np

from tinbuild._jit import jit
from tinbuild.kernels.flips import flip, grown, nxt, prv, side_to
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
def mark_ties(xy, tv, nb, lo, hi, cand):
    """``cand[3 t + k]`` = 2 for the sides k of the triangles t in lo .. hi - 1 whose edge's
    in-circle test the floating-point filter cannot decide (every exactly cocircular one), else
    0; each interior edge is tested once, from the lower-numbered of its two triangles (the
    other side gets 0). 2 is "tested" for flips.flip_loop, so the flags can live in the
    strips' mark array. Reads the tables only."""
    for t in range(lo, hi):
        for k in range(3):
            cand[3 * t + k] = 0
            u = nb[t, k]
            if u <= t:
                continue  # a hull side, or the edge is tested from u
            a = tv[t, k]
            b = tv[t, nxt(k)]
            c = tv[t, prv(k)]
            d = tv[u, prv(side_to(nb, u, t))]
            det, bound = incircle_filter(
                xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[c, 0], xy[c, 1], xy[d, 0], xy[d, 1]
            )
            if not (det > bound or -det > bound):
                cand[3 * t + k] = 2


@jit
def break_ties(xy, tv, nb, cand):
    """Flip the exactly cocircular edges of a Delaunay TIN to the perturbation's diagonals
    (in place); returns the number of flips. The sides flagged (non-zero) in ``cand`` (by
    :func:`mark_ties`, or found cocircular by a flip loop since; a flip moves the flags with
    the sides) are tested in side order, and the four outer sides of each flipped
    quadrilateral again (from a small stack that grows only with the flips)."""
    nside = 3 * tv.shape[0]
    stack = np.empty(64, np.int32)
    sp = np.int64(0)  # not Literal[int](0): one compiled signature per callee
    flips = 0
    pos = np.int64(0)
    none = np.empty(0, np.int32)
    while True:
        if sp > 0:
            sp -= 1
            t = np.int32(stack[sp] >> 2)
            k = stack[sp] & 3
        else:
            while pos < nside and cand[pos] == 0:
                pos += 1  # strictly legal (or a hull side), and unchanged since the scan
            if pos == nside:
                break
            t = np.int32(pos // 3)
            k = pos - 3 * t
            pos += 1
        u = nb[t, k]
        if u < 0:
            continue  # a hull edge
        j = side_to(nb, u, t)
        a = tv[t, k]
        b = tv[t, nxt(k)]
        c = tv[t, prv(k)]
        d = tv[u, prv(j)]
        if not perturbed_inside(xy, a, b, c, d):
            continue
        flip(tv, nb, none, cand, t, k, u, j)
        flips += 1
        if sp + 4 > stack.shape[0]:
            stack = grown(stack, sp + 4)
        for q in range(4):  # the quadrilateral's sides, wherever the flip put them
            stack[sp] = 4 * (t if q < 2 else u) + (q & 1)
            sp += 1
    return flips
