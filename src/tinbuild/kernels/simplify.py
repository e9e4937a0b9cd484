"""Greedy insertion (Garland and Heckbert 1995): the fewest points that keep every point within
a vertical tolerance of the TIN, worst-fitting point first.

Written from M. Garland and P. S. Heckbert, "Fast Polygonal Approximation of Terrains and Height
Fields" (CMU-CS-95-181, 1995), algorithm III ("greedy insertion" with a Delaunay triangulation
updated incrementally, each triangle's worst point cached in a heap, only the triangles an
insertion changes rescanned).

The points (n, 3) are given in *strips*: strip k holds the rows ``start[k] .. start[k + 1]``,
sorted by y, whose x lie in ``[sx0[k], sx1[k]]``; the strips are disjoint and in x order. A
raster's cell centres (or any data with many points per x) use one strip per distinct x (a
column: ``sx0 == sx1``); scattered points use vertical strips of about the points' spacing.
``pid`` is each row's number in scan-line order (x, then y): the order the engine numbers the
points in, which breaks every tie here as it does there.

Triangles are CCW vertex triples (rows of the points) with their neighbours, as in the engine:
side k of t runs from ``tv[t, k]`` to ``tv[t, (k + 1) % 3]`` and ``nb[t, k]`` is the triangle
across it (-1 on the hull). An insertion splits the triangle holding the point (or the two
sharing the edge it lies on) and legalises the edges opposite it with Lawson's flips, using the
engine's in-circle test with its cocircular ties broken by the same symbolic perturbation
(:mod:`tinbuild.kernels.ties`): the TIN here is always the one the engine builds from the same
points, so the guarantee proved here holds for the TIN that is written.

Error of a point p (z_p) in a triangle a, b, c (taken from its lowest-numbered vertex a, so that
the value depends on the triangle alone): the plane's z at p is z_a + (dz_b S + dz_c T) / D with
D = orient(a, b, c), S = (p - a) x (c - a), T = (b - a) x (p - a); the kernel evaluates

    F = (z_p - z_a) D - (x_p - x_a) K1 + (y_p - y_a) K2,   K1 = dz_b v_y - dz_c u_y,
                                                            K2 = dz_b v_x - dz_c u_x

(u = b - a, v = c - a, dz = z - z_a), so |z_p - plane(p)| = |F| / D. Every operation rounds once
and the longest chain has 6 of them, so |fl(F) - F| <= gamma_6 M with M the same expression in
absolute values; a point is *within* the tolerance tol only when fl(|F|) + 16 eps M <=
tol fl(D) - 8 eps tol P_D (P_D the absolute value of D's two products): proved, not rounded.
A point that cannot be proved within (a violator, or one too close to call) keeps its triangle
above tol, so the loop ends only when every point is proved within.

Which points a triangle holds: the closed triangle, decided exactly (orient2d) for the points
near its boundary; inside the y range that the triangle certainly covers over a strip no test
is made. A point on an edge is held by both triangles (the plane is the same there).
"""

import math

import numpy as np

from tinbuild._jit import jit
from tinbuild.kernels.flips import side_to
from tinbuild.kernels.predicates import (
    _diff_expansion,
    expansion_product,
    fast_expansion_sum,
    incircle,
    negate,
    orient2d,
    scale_expansion,
)

EPS = 2.0**-53

#: status codes of :func:`greedy`
DONE = 0  # the tolerance holds (or every point is in)
BUDGET = 1  # max_points reached
BAD_INSERT = 2  # a candidate lay outside its triangle (never: a bug)


@jit
def hull_indices(pts):
    """The strict convex hull's vertices (rows of ``pts``, distinct points in scan-line order),
    CCW from the first point; Andrew's monotone chain with exact orientation tests."""
    n = pts.shape[0]
    lower = np.empty(n, np.int64)
    upper = np.empty(n, np.int64)
    nl = 0
    nu = 0
    for i in range(n):
        x = pts[i, 0]
        y = pts[i, 1]
        while (
            nl >= 2
            and orient2d(
                pts[lower[nl - 2], 0],
                pts[lower[nl - 2], 1],
                pts[lower[nl - 1], 0],
                pts[lower[nl - 1], 1],
                x,
                y,
            )
            <= 0.0
        ):
            nl -= 1
        lower[nl] = i
        nl += 1
        while (
            nu >= 2
            and orient2d(
                pts[upper[nu - 2], 0],
                pts[upper[nu - 2], 1],
                pts[upper[nu - 1], 0],
                pts[upper[nu - 1], 1],
                x,
                y,
            )
            >= 0.0
        ):
            nu -= 1
        upper[nu] = i
        nu += 1
    out = np.empty(max(nl + nu - 2, 0), np.int64)
    k = 0
    for i in range(nl - 1):
        out[k] = lower[i]
        k += 1
    for i in range(nu - 1, 0, -1):
        out[k] = upper[i]
        k += 1
    return out[:k]


# --- the exact test ----------------------------------------------------------------------


@jit
def _cross(p1, q1, p2, q2, r1, s1, r2, s2, out, w):
    """out = (p1 - q1)(p2 - q2) - (r1 - s1)(r2 - s2) exactly; returns its length."""
    d1 = np.empty(2)
    d2 = np.empty(2)
    left = np.empty(8)
    right = np.empty(8)
    l1 = _diff_expansion(p1, q1, d1)
    l2 = _diff_expansion(p2, q2, d2)
    ll = expansion_product(d1, l1, d2, l2, left, w)
    l1 = _diff_expansion(r1, s1, d1)
    l2 = _diff_expansion(r2, s2, d2)
    lr = expansion_product(d1, l1, d2, l2, right, w)
    negate(right, lr)
    return fast_expansion_sum(left, ll, right, lr, out)


@jit
def _times_diff(e, elen, p, q, out, w):
    """out = e * (p - q) exactly."""
    d = np.empty(2)
    ld = _diff_expansion(p, q, d)
    return expansion_product(e, elen, d, ld, out, w)


@jit
def _sign(e, elen):
    return 0.0 if elen == 0 else e[elen - 1]


@jit
def within_exact(pts, a, b, c, r, tol):
    """Is |z_r - plane(a, b, c)(x_r, y_r)| <= tol, in exact arithmetic (a, b, c CCW)?

    With D, K1, K2, F as in the module's docstring (differences from a), the test is
    tol D - F >= 0 and tol D + F >= 0, each an expansion whose largest component has the sign."""
    ax, ay, az = pts[a, 0], pts[a, 1], pts[a, 2]
    bx, by, bz = pts[b, 0], pts[b, 1], pts[b, 2]
    cx, cy, cz = pts[c, 0], pts[c, 1], pts[c, 2]
    px, py, pz = pts[r, 0], pts[r, 1], pts[r, 2]
    w = np.empty(256)
    dd = np.empty(16)
    k1 = np.empty(16)
    k2 = np.empty(16)
    ld = _cross(bx, ax, cy, ay, by, ay, cx, ax, dd, w)
    l1 = _cross(bz, az, cy, ay, cz, az, by, ay, k1, w)
    l2 = _cross(bz, az, cx, ax, cz, az, bx, ax, k2, w)
    t1 = np.empty(64)
    t2 = np.empty(64)
    t3 = np.empty(64)
    n1 = _times_diff(dd, ld, pz, az, t1, w)
    n2 = _times_diff(k1, l1, px, ax, t2, w)
    negate(t2, n2)
    n3 = _times_diff(k2, l2, py, ay, t3, w)
    s12 = np.empty(128)
    f = np.empty(192)
    n12 = fast_expansion_sum(t1, n1, t2, n2, s12)
    nf = fast_expansion_sum(s12, n12, t3, n3, f)
    td = np.empty(32)
    nt = scale_expansion(dd, ld, tol, td)
    out = np.empty(224)
    no = fast_expansion_sum(td, nt, f, nf, out)  # tol D + F
    if _sign(out, no) < 0.0:
        return False
    negate(f, nf)
    no = fast_expansion_sum(td, nt, f, nf, out)  # tol D - F
    return _sign(out, no) >= 0.0


# --- the scan of one triangle ---------------------------------------------------------------


@jit
def _first_ge(a, lo, hi, v):
    """The first index in lo .. hi - 1 with a[i] >= v (hi if none); a sorted."""
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@jit
def _first_gt_col(pts, lo, hi, v):
    """The first row in lo .. hi - 1 with pts[row, 1] > v (hi if none); rows sorted by y."""
    while lo < hi:
        mid = (lo + hi) >> 1
        if pts[mid, 1] <= v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@jit
def _first_ge_col(pts, lo, hi, v):
    """The first row in lo .. hi - 1 with pts[row, 1] >= v (hi if none)."""
    while lo < hi:
        mid = (lo + hi) >> 1
        if pts[mid, 1] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@jit
def _rows_between(pts, lo, hi, ylo, yhi):
    """(r0, r1): the rows lo .. hi - 1 (sorted by y) with ylo <= y <= yhi, found from a guess
    by linear interpolation (cell centres: exact), then by bisection."""
    n = hi - lo
    if n <= 0:
        return lo, lo
    y0 = pts[lo, 1]
    y1 = pts[hi - 1, 1]
    if ylo > y1 or yhi < y0:
        return lo, lo
    if ylo <= y0:
        r0 = lo
    else:
        g = lo + int((ylo - y0) / (y1 - y0) * (n - 1))
        g = min(max(g, lo), hi - 1)
        if pts[g, 1] >= ylo:  # the answer is at or before g
            if g == lo or pts[g - 1, 1] < ylo:
                r0 = g
            else:
                r0 = _first_ge_col(pts, lo, g, ylo)
        elif g + 1 < hi and pts[g + 1, 1] >= ylo:
            r0 = g + 1
        else:
            r0 = _first_ge_col(pts, g + 1, hi, ylo)
    if yhi >= y1:
        return r0, hi
    g = lo + int((yhi - y0) / (y1 - y0) * (n - 1))
    g = min(max(g, r0), hi - 1)
    if pts[g, 1] > yhi:
        if g == r0 or pts[g - 1, 1] <= yhi:
            return r0, g
        return r0, _first_gt_col(pts, r0, g, yhi)
    if g + 1 < hi and pts[g + 1, 1] > yhi:
        return r0, g + 1
    return r0, _first_gt_col(pts, g + 1, hi, yhi)


@jit
def _edge(ux, uy, vx, vy):
    """(kind, slope) of a CCW triangle's edge u -> v: 1 a lower edge (the inside above it),
    -1 an upper one, 0 vertical; the slope dy / dx."""
    if vx > ux:
        return 1, (vy - uy) / (vx - ux)
    if vx < ux:
        return -1, (vy - uy) / (vx - ux)
    return 0, 0.0


@jit
def _bound(kind, ux, uy, vx, slope, x, low, high):
    """low / high updated with the edge's y at x, if the edge spans x."""
    if kind > 0:
        if ux <= x <= vx:
            low = max(low, uy + (x - ux) * slope)
    elif kind < 0:
        if vx <= x <= ux:
            high = min(high, uy + (x - ux) * slope)
    return low, high


@jit
def _holds(ax, ay, bx, by, cx, cy, px, py):
    """Is p in the closed CCW triangle (exact)?"""
    return (
        orient2d(ax, ay, bx, by, px, py) >= 0.0
        and orient2d(bx, by, cx, cy, px, py) >= 0.0
        and orient2d(cx, cy, ax, ay, px, py) >= 0.0
    )


@jit
def _canonical(pid, a, b, c):
    """The CCW triple a, b, c rotated to start at its lowest-numbered (pid) vertex."""
    if pid[b] < pid[a] and pid[b] < pid[c]:
        return b, c, a
    if pid[c] < pid[a] and pid[c] < pid[b]:
        return c, a, b
    return a, b, c


@jit
def scan(pts, pid, sx0, sx1, start, a, b, c, vert, tol, zspan, check, seen, viol, acc):
    """One triangle's points: the worst one (row, or -1) and its key (its error, or a number
    above ``tol`` when some point is not proved within ``tol``).

    ``vert[r]``: row r is a vertex of the TIN (left out: its error is 0). With ``check`` the
    scan also accounts every point once (``seen``): ``acc`` gets [points, sum of squared errors,
    largest error, violators] and ``viol`` the rows not proved within ``tol`` (from acc[3])."""
    a, b, c = _canonical(pid, a, b, c)
    ax, ay, az = pts[a, 0], pts[a, 1], pts[a, 2]
    bx, by = pts[b, 0], pts[b, 1]
    cx, cy = pts[c, 0], pts[c, 1]
    ux, uy, vx, vy = bx - ax, by - ay, cx - ax, cy - ay
    dzb = pts[b, 2] - az
    dzc = pts[c, 2] - az
    d = ux * vy - uy * vx
    pd = abs(ux * vy) + abs(uy * vx)
    k1 = dzb * vy - dzc * uy
    k2 = dzb * vx - dzc * ux
    pk1 = abs(dzb * vy) + abs(dzc * uy)
    pk2 = abs(dzb * vx) + abs(dzc * ux)
    xmin = min(ax, min(bx, cx))
    xmax = max(ax, max(bx, cx))
    ymin = min(ay, min(by, cy))
    ymax = max(ay, max(by, cy))
    sliver = not d > 64.0 * EPS * pd
    wxm = max(abs(xmax - ax), abs(xmin - ax))
    wym = max(abs(ymax - ay), abs(ymin - ay))
    if tol == math.inf:
        td = math.inf
        thr = math.inf
        td_hi = math.inf
    else:
        td = tol * d - 8.0 * EPS * tol * pd
        mmax = (zspan * pd + wxm * pk1 + wym * pk2) * 1.0000001
        thr = td - 16.0 * EPS * mmax
        td_hi = td + 32.0 * EPS * (mmax + tol * pd)  # above: surely a violator
    if sliver:
        thr = -1.0  # no point is proved within: all are candidates above tol
    mrg = 1e-14 * (abs(ymin) + abs(ymax)) + 1e-300
    k0, s0 = _edge(ax, ay, bx, by)
    k1e, s1 = _edge(bx, by, cx, cy)
    k2e, s2 = _edge(cx, cy, ax, ay)
    best = -1
    best_f = -1.0
    unproved = -1
    unproved_f = -1.0
    ns = sx0.shape[0]
    k = _first_ge(sx1, 0, ns, xmin)
    while k < ns and sx0[k] <= xmax:
        x0 = max(sx0[k], xmin)
        x1 = min(sx1[k], xmax)
        lo0, hi0 = _bound(k0, ax, ay, bx, s0, x0, -math.inf, math.inf)
        lo0, hi0 = _bound(k1e, bx, by, cx, s1, x0, lo0, hi0)
        lo0, hi0 = _bound(k2e, cx, cy, ax, s2, x0, lo0, hi0)
        if x1 == x0:  # a column: at a vertex's x its y is one of the bounds already
            outer_lo, outer_hi = lo0, hi0
            inner_lo = lo0 + mrg
            inner_hi = hi0 - mrg
        else:
            lo1, hi1 = _bound(k0, ax, ay, bx, s0, x1, -math.inf, math.inf)
            lo1, hi1 = _bound(k1e, bx, by, cx, s1, x1, lo1, hi1)
            lo1, hi1 = _bound(k2e, cx, cy, ax, s2, x1, lo1, hi1)
            outer_lo = min(lo0, lo1)
            outer_hi = max(hi0, hi1)
            inner_lo = max(lo0, lo1) + mrg
            inner_hi = min(hi0, hi1) - mrg
            # a vertex inside the strip's x range: the lowest / highest y of the convex chains
            if x0 <= ax <= x1:
                outer_lo, outer_hi = min(outer_lo, ay), max(outer_hi, ay)
            if x0 <= bx <= x1:
                outer_lo, outer_hi = min(outer_lo, by), max(outer_hi, by)
            if x0 <= cx <= x1:
                outer_lo, outer_hi = min(outer_lo, cy), max(outer_hi, cy)
        outer_lo = max(outer_lo, ymin) - mrg
        outer_hi = min(outer_hi, ymax) + mrg
        r0, r1 = _rows_between(pts, start[k], start[k + 1], outer_lo, outer_hi)
        i0 = i1 = r1
        if not check and not sliver and x0 <= sx0[k] and sx1[k] <= x1 and inner_lo < inner_hi:
            # the rows certainly inside: no test, and the hot loop of the greedy scans
            i0, i1 = _rows_between(pts, r0, r1, inner_lo, inner_hi)
            for r in range(i0, i1):
                wx = pts[r, 0] - ax
                wy = pts[r, 1] - ay
                dz = pts[r, 2] - az
                f = abs(dz * d - wx * k1 + wy * k2)
                if f >= best_f:
                    if not vert[r] and (f > best_f or pid[r] < pid[best]):
                        best = r
                        best_f = f
                if thr < f <= td_hi:
                    m = abs(dz) * pd + abs(wx) * pk1 + abs(wy) * pk2
                    if not f + 16.0 * EPS * m <= td:
                        if not within_exact(pts, a, b, c, r, tol) and not vert[r]:
                            if f > unproved_f or (f == unproved_f and pid[r] < pid[unproved]):
                                unproved = r
                                unproved_f = f
        for part in range(2):  # the rows near the boundary (all of them in check mode)
            lo_r, hi_r = (r0, i0) if part == 0 else (i1, r1)
            for r in range(lo_r, hi_r):
                px = pts[r, 0]
                py = pts[r, 1]
                if not (inner_lo < py < inner_hi and x0 <= px <= x1):
                    if not _holds(ax, ay, bx, by, cx, cy, px, py):
                        continue
                if check:
                    if seen[r]:
                        if vert[r] or seen[r] == 2:
                            continue
                    elif vert[r]:
                        seen[r] = 1
                        acc[0] += 1.0
                        continue
                wx = px - ax
                wy = py - ay
                dz = pts[r, 2] - az
                f = abs(dz * d - wx * k1 + wy * k2)
                if f <= thr:
                    if check:
                        e = f / d
                        if not seen[r]:
                            seen[r] = 1
                            acc[0] += 1.0
                            acc[1] += e * e
                        acc[2] = max(acc[2], e)
                    elif f >= best_f and not vert[r]:
                        if f > best_f or pid[r] < pid[best]:
                            best = r
                            best_f = f
                    continue
                m = abs(dz) * pd + abs(wx) * pk1 + abs(wy) * pk2
                proved = (not sliver) and f + 16.0 * EPS * m <= td
                if not proved and (sliver or f - 16.0 * EPS * m <= td + 16.0 * EPS * tol * pd):
                    proved = within_exact(pts, a, b, c, r, tol)  # too close to call: exactly
                if sliver and proved:
                    f = 0.0  # (no float estimate of a sliver's plane is worth more)
                if check:
                    e = f / d if not sliver else (0.0 if proved else math.inf)
                    if not seen[r]:
                        seen[r] = 1
                        acc[0] += 1.0
                        acc[1] += e * e
                    acc[2] = max(acc[2], e)
                    if not proved:
                        seen[r] = 2
                        viol[int(acc[3])] = r
                        acc[3] += 1.0
                    continue
                if vert[r]:
                    continue
                if f > best_f or (f == best_f and pid[r] < pid[best]):
                    best = r
                    best_f = f
                if not proved and (f > unproved_f or (f == unproved_f and pid[r] < pid[unproved])):
                    unproved = r
                    unproved_f = f
        k += 1
    if best < 0:
        return -1, -1.0
    key = best_f / d if not sliver else (math.inf if unproved >= 0 else 0.0)
    if unproved >= 0 and not key > tol:
        return unproved, np.nextafter(tol, math.inf)
    return best, key


# --- the indexed heap of triangles, worst first -----------------------------------------------
# Entry i: key hk[i], tie ht[i] (the candidate's scan-line number: the lower first), triangle
# hid[i]; hpos[t] is triangle t's entry (-1: none). The keys live in the heap's own arrays, so
# a comparison reads no table at random.


@jit
def _above(hk, ht, i, j):
    if hk[i] != hk[j]:
        return hk[i] > hk[j]
    return ht[i] < ht[j]


@jit
def _swap(hk, ht, hid, hpos, i, j):
    hk[i], hk[j] = hk[j], hk[i]
    ht[i], ht[j] = ht[j], ht[i]
    ti = hid[j]
    tj = hid[i]
    hid[i] = ti
    hid[j] = tj
    hpos[ti] = i
    hpos[tj] = j


@jit
def _sift(hk, ht, hid, hpos, i, size):
    """Restore the heap order around entry i (up, then down)."""
    while i > 0:
        parent = (i - 1) >> 1
        if not _above(hk, ht, i, parent):
            break
        _swap(hk, ht, hid, hpos, i, parent)
        i = parent
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and _above(hk, ht, child + 1, child):
            child += 1
        if not _above(hk, ht, child, i):
            break
        _swap(hk, ht, hid, hpos, i, child)
        i = child


@jit
def _heap_set(hk, ht, hid, hpos, t, key, tie, size):
    """Triangle t's entry set to (key, tie), added if new; returns the heap's size."""
    i = hpos[t]
    if i < 0:
        i = size
        size += 1
        hid[i] = t
        hpos[t] = i
    hk[i] = key
    ht[i] = tie
    _sift(hk, ht, hid, hpos, i, size)
    return size


@jit
def _heap_drop(hk, ht, hid, hpos, t, size):
    """Triangle t out of the heap (if it is in); returns the new size."""
    i = hpos[t]
    if i < 0:
        return size
    size -= 1
    if i != size:
        _swap(hk, ht, hid, hpos, i, size)
        hpos[t] = -1
        _sift(hk, ht, hid, hpos, i, size)
    else:
        hpos[t] = -1
    return size


# --- insertion and Lawson's flips ------------------------------------------------------------


@jit
def _relink(nb, u, old, new):
    """The neighbour u (if any) now sees triangle ``new`` where it saw ``old``."""
    if u >= 0:
        nb[u, side_to(nb, u, old)] = new


@jit
def _perturbed_inside(pts, pid, a, b, c, d):
    """Is d inside the circle through a, b, c (CCW), cocircular ties broken by the symbolic
    perturbation of :func:`tinbuild.kernels.ties.perturbed_inside` on the points' scan-line
    numbers ``pid``?"""
    s = incircle(
        pts[a, 0], pts[a, 1], pts[b, 0], pts[b, 1], pts[c, 0], pts[c, 1], pts[d, 0], pts[d, 1]
    )
    if s != 0.0:
        return s > 0.0
    low = min(min(pid[a], pid[b]), min(pid[c], pid[d]))
    if low == pid[a]:
        o = orient2d(pts[b, 0], pts[b, 1], pts[c, 0], pts[c, 1], pts[d, 0], pts[d, 1])
    elif low == pid[b]:
        o = -orient2d(pts[a, 0], pts[a, 1], pts[c, 0], pts[c, 1], pts[d, 0], pts[d, 1])
    elif low == pid[c]:
        o = orient2d(pts[a, 0], pts[a, 1], pts[b, 0], pts[b, 1], pts[d, 0], pts[d, 1])
    else:
        o = -orient2d(pts[a, 0], pts[a, 1], pts[b, 0], pts[b, 1], pts[c, 0], pts[c, 1])
    return o > 0.0


@jit
def _split(tv, nb, t, p, ntri, stack):
    """Insert p strictly inside t: t and two new triangles (ntri, ntri + 1), p their third
    vertex, side 0 opposite it; their sides 0 go on ``stack``. Returns the stack's size."""
    v0, v1, v2 = tv[t, 0], tv[t, 1], tv[t, 2]
    n1, n2 = nb[t, 1], nb[t, 2]
    t1 = ntri
    t2 = ntri + 1
    tv[t, 2] = p
    nb[t, 1] = t1
    nb[t, 2] = t2
    tv[t1, 0], tv[t1, 1], tv[t1, 2] = v1, v2, p
    nb[t1, 0], nb[t1, 1], nb[t1, 2] = n1, t2, t
    tv[t2, 0], tv[t2, 1], tv[t2, 2] = v2, v0, p
    nb[t2, 0], nb[t2, 1], nb[t2, 2] = n2, t, t1
    _relink(nb, n1, t, t1)
    _relink(nb, n2, t, t2)
    stack[0], stack[1], stack[2] = t, t1, t2
    return 3


@jit
def _split_edge(tv, nb, t, k, p, ntri, stack):
    """Insert p on side k of t (and of its neighbour across it): two (hull) or four
    triangles, p the third vertex of each, side 0 opposite it, on ``stack``. Returns
    (the stack's size, triangles added)."""
    a = tv[t, k]
    b = tv[t, (k + 1) % 3]
    c = tv[t, (k + 2) % 3]
    u = nb[t, k]
    nbc = nb[t, (k + 1) % 3]
    nca = nb[t, (k + 2) % 3]
    t1 = ntri
    tv[t, 0], tv[t, 1], tv[t, 2] = c, a, p
    tv[t1, 0], tv[t1, 1], tv[t1, 2] = b, c, p
    nb[t, 0], nb[t, 2] = nca, t1
    nb[t1, 0], nb[t1, 1] = nbc, t
    _relink(nb, nbc, t, t1)
    if u < 0:
        nb[t, 1] = -1
        nb[t1, 2] = -1
        stack[0], stack[1] = t, t1
        return 2, 1
    j = side_to(nb, u, t)
    d = tv[u, (j + 2) % 3]
    nad = nb[u, (j + 1) % 3]
    ndb = nb[u, (j + 2) % 3]
    u1 = ntri + 1
    tv[u, 0], tv[u, 1], tv[u, 2] = a, d, p
    tv[u1, 0], tv[u1, 1], tv[u1, 2] = d, b, p
    nb[u, 0], nb[u, 1], nb[u, 2] = nad, u1, t
    nb[u1, 0], nb[u1, 1], nb[u1, 2] = ndb, t1, u
    nb[t, 1] = u
    nb[t1, 2] = u1
    _relink(nb, ndb, u, u1)
    stack[0], stack[1], stack[2], stack[3] = t, t1, u, u1
    return 4, 2


@jit
def _legalize(pts, pid, tv, nb, stack, sp, touched, nt, stamp, mark):
    """Lawson's flips around the new point: each stacked triangle (x, y, p) has p at 2 and
    side 0 opposite; flip while the apex across is inside (perturbed). Every triangle changed
    is added once to ``touched`` (``stamp`` == ``mark``); returns its new length."""
    while sp > 0:
        sp -= 1
        t = stack[sp]
        if stamp[t] != mark:
            stamp[t] = mark
            touched[nt] = t
            nt += 1
        u = nb[t, 0]
        if u < 0:
            continue
        x, y, p = tv[t, 0], tv[t, 1], tv[t, 2]
        j = side_to(nb, u, t)
        d = tv[u, (j + 2) % 3]
        if not _perturbed_inside(pts, pid, x, y, p, d):
            continue
        nty = nb[t, 1]
        ntx = nb[t, 2]
        nxd = nb[u, (j + 1) % 3]
        ndy = nb[u, (j + 2) % 3]
        tv[t, 0], tv[t, 1], tv[t, 2] = x, d, p
        nb[t, 0], nb[t, 1], nb[t, 2] = nxd, u, ntx
        tv[u, 0], tv[u, 1], tv[u, 2] = d, y, p
        nb[u, 0], nb[u, 1], nb[u, 2] = ndy, nty, t
        _relink(nb, nty, t, u)
        _relink(nb, nxd, u, t)
        if stamp[u] != mark:
            stamp[u] = mark
            touched[nt] = u
            nt += 1
        stack[sp] = t
        stack[sp + 1] = u
        sp += 2
    return nt


@jit
def _insert(pts, pid, tv, nb, t, p, ntri, stack, touched, stamp, mark):
    """Insert row p, held by triangle t; returns (triangles now, touched count), or
    (-1, 0) when p is not in t."""
    a, b, c = tv[t, 0], tv[t, 1], tv[t, 2]
    px, py = pts[p, 0], pts[p, 1]
    o0 = orient2d(pts[a, 0], pts[a, 1], pts[b, 0], pts[b, 1], px, py)
    o1 = orient2d(pts[b, 0], pts[b, 1], pts[c, 0], pts[c, 1], px, py)
    o2 = orient2d(pts[c, 0], pts[c, 1], pts[a, 0], pts[a, 1], px, py)
    if o0 < 0.0 or o1 < 0.0 or o2 < 0.0:
        return -1, 0
    if o0 > 0.0 and o1 > 0.0 and o2 > 0.0:
        sp = _split(tv, nb, t, p, ntri, stack)
        added = 2
    else:
        k = 0 if o0 == 0.0 else (1 if o1 == 0.0 else 2)
        sp, added = _split_edge(tv, nb, t, k, p, ntri, stack)
    nt = _legalize(pts, pid, tv, nb, stack, sp, touched, 0, stamp, mark)
    return ntri + added, nt


# --- growable tables ------------------------------------------------------------------------


@jit
def _grown2(a, n):
    out = np.full((n, a.shape[1]), -1, a.dtype)
    out[: a.shape[0]] = a
    return out


@jit
def _grown1(a, n, fill):
    out = np.full(n, fill, a.dtype)
    out[: a.shape[0]] = a
    return out


@jit
def greedy(pts, pid, sx0, sx1, start, tv0, nb0, vert, tol, stop, max_points, zspan, order):
    """Greedy insertion from the TIN ``tv0``, ``nb0`` (rows of ``pts``; its vertices flagged in
    ``vert``) while the worst key is above ``stop`` (``tol``, or -1 to go on to the budget)
    and the TIN has fewer than ``max_points`` vertices; ``order`` (n,) receives the inserted
    rows in their order. ``tol`` is the tolerance points are proved within (inf: none).

    Returns (status, inserted, tv, nb, ntri): :data:`DONE`, :data:`BUDGET` or
    :data:`BAD_INSERT`; the rows inserted (``order[:inserted]``); the final tables."""
    ntri = tv0.shape[0]
    cap = max(16, 2 * ntri + 64)
    tv = _grown2(tv0, cap)
    nb = _grown2(nb0, cap)
    cand = np.full(cap, -1, np.int64)
    hpos = np.full(cap, -1, np.int64)
    hk = np.empty(cap)
    ht = np.empty(cap, np.int64)
    hid = np.empty(cap, np.int64)
    stamp = np.zeros(cap, np.int64)
    stack = np.empty(cap, np.int32)  # (an insertion touches fewer than all triangles)
    touched = np.empty(cap, np.int32)
    none8 = np.empty(0, np.uint8)
    none64 = np.empty(0, np.int64)
    acc = np.zeros(4)
    size = 0
    nvert = 0
    for r in range(vert.shape[0]):
        if vert[r]:
            nvert += 1
    for t in range(ntri):
        q, kv = scan(pts, pid, sx0, sx1, start, tv[t, 0], tv[t, 1], tv[t, 2], vert, tol, zspan,
                     False, none8, none64, acc)  # fmt: skip
        cand[t] = q
        if q >= 0:
            size = _heap_set(hk, ht, hid, hpos, t, kv, pid[q], size)
    inserted = 0
    mark = np.int64(0)
    status = DONE
    while size > 0:
        if not hk[0] > stop:
            break
        if nvert >= max_points:
            status = BUDGET
            break
        t = hid[0]
        if ntri + 2 > cap:
            cap = 2 * cap
            tv = _grown2(tv, cap)
            nb = _grown2(nb, cap)
            cand = _grown1(cand, cap, -1)
            hpos = _grown1(hpos, cap, -1)
            hk = _grown1(hk, cap, 0.0)
            ht = _grown1(ht, cap, 0)
            hid = _grown1(hid, cap, 0)
            stamp = _grown1(stamp, cap, 0)
            stack = np.empty(cap, np.int32)
            touched = np.empty(cap, np.int32)
        p = cand[t]
        mark += 1
        ntri_new, nt = _insert(pts, pid, tv, nb, t, np.int32(p), ntri, stack, touched, stamp,
                               mark)  # fmt: skip
        if ntri_new < 0:
            status = BAD_INSERT
            break
        ntri = ntri_new
        vert[p] = 1
        nvert += 1
        order[inserted] = p
        inserted += 1
        for i in range(nt):
            s = touched[i]
            q, kv = scan(pts, pid, sx0, sx1, start, tv[s, 0], tv[s, 1], tv[s, 2], vert, tol,
                         zspan, False, none8, none64, acc)  # fmt: skip
            cand[s] = q
            if q >= 0:
                size = _heap_set(hk, ht, hid, hpos, s, kv, pid[q], size)
            else:
                size = _heap_drop(hk, ht, hid, hpos, s, size)
    return status, inserted, tv[:ntri], nb[:ntri], ntri


@jit
def check(pts, pid, sx0, sx1, start, tv, vert, tol, zspan, seen, viol):
    """Every point against the TIN ``tv`` (rows of ``pts``; vertices flagged in ``vert``):
    [points seen, sum of squared errors, largest error, rows not proved within ``tol``], the
    latter listed in ``viol``. ``seen`` (n,) uint8 zeros."""
    acc = np.zeros(4)
    for t in range(tv.shape[0]):
        scan(
            pts,
            pid,
            sx0,
            sx1,
            start,
            tv[t, 0],
            tv[t, 1],
            tv[t, 2],
            vert,
            tol,
            zspan,
            True,
            seen,
            viol,
            acc,
        )
    return acc


@jit
def line_pieces(a, b, size):
    """The pieces of the block lines (tinbuild.blocks): ``a`` (m,) the line each point lies on
    and ``b`` (m,) its lattice index along it, sorted by (a, b). A piece is a run of
    consecutive indices on one line, cut at every index that is a multiple of ``size`` (a
    block's corner: it ends one piece and starts the next). Returns (members, start): the
    points of piece k are ``members[start[k]:start[k + 1]]`` (a corner is in both of its
    pieces)."""
    m = a.shape[0]
    members = np.empty(2 * m + 1, np.int64)
    start = np.empty(m + 2, np.int64)
    nm = 0
    npc = 0
    for k in range(m):
        new = k == 0 or a[k] != a[k - 1] or b[k] != b[k - 1] + 1
        if new:
            start[npc] = nm
            npc += 1
        elif b[k] % size == 0:  # a corner inside a run: it ends this piece, starts the next
            members[nm] = k
            nm += 1
            start[npc] = nm
            npc += 1
        members[nm] = k
        nm += 1
    start[npc] = nm
    return members[:nm], start[: npc + 1]


@jit
def line_keep(t, z, members, start, tol, keep):
    """1-D greedy insertion along each piece of ``line_pieces`` (the profile: ``t`` the
    position along the line, ``z``): both ends kept, then the worst point of each span until
    every point is within ``tol`` of the straight line between the span's kept ends (in one
    dimension the spans are independent, so worst-first over a span is the whole greedy). A
    point counts as within only by a margin far above the rounding (1e-9 relative, and 1e-12
    of the span's |z|): the TIN's check then proves it within from either side's triangle.
    ``keep`` (m,) uint8 receives 1 for the kept points."""
    stack = np.empty(2 * members.shape[0] + 2, np.int64)
    for p in range(start.shape[0] - 1):
        lo = start[p]
        hi = start[p + 1] - 1
        keep[members[lo]] = 1
        keep[members[hi]] = 1
        sp = 0
        stack[0] = lo
        stack[1] = hi
        sp = 2
        while sp > 0:
            e = stack[sp - 1]
            s = stack[sp - 2]
            sp -= 2
            if e - s < 2:
                continue
            ia = members[s]
            ib = members[e]
            dt = t[ib] - t[ia]
            dz = z[ib] - z[ia]
            big = max(abs(z[ia]), abs(z[ib]))
            worst = -1.0
            w = -1
            for q in range(s + 1, e):
                i = members[q]
                f = abs((z[i] - z[ia]) * dt - dz * (t[i] - t[ia]))
                big = max(big, abs(z[i]))
                if f > worst:
                    worst = f
                    w = q
            if worst <= tol * dt * (1.0 - 1e-9) - 1e-12 * big * dt:
                continue
            keep[members[w]] = 1
            stack[sp] = s
            stack[sp + 1] = w
            stack[sp + 2] = w
            stack[sp + 3] = e
            sp += 4
    return keep


@jit
def legalize_constrained(pts, tv, nb, cons):
    """Lawson flips of every side that is not constrained (``cons[t, k]`` 0) until each is
    locally Delaunay under the in-circle test with the symbolic perturbation of the greedy
    loop (:func:`_perturbed_inside`, the points' numbers their rows: scan-line order). The
    perturbed constrained Delaunay TIN is unique, so every run that holds the same points
    and constraints gets the same triangles, whatever the engine's insertion left at
    cocircular ties. ``cons`` (T, 3) uint8 keeps each side's constraint kind through the
    flips. Returns the number of flips."""
    ntri = tv.shape[0]
    pid = np.arange(pts.shape[0])
    stack = np.empty(3 * ntri + 8, np.int64)
    sp = 0
    for t in range(ntri):
        for k in range(3):
            if nb[t, k] > t:
                stack[sp] = 3 * t + k
                sp += 1
    flips = 0
    while sp > 0:
        sp -= 1
        t = stack[sp] // 3
        k = stack[sp] % 3
        u = nb[t, k]
        if u < 0 or cons[t, k] != 0:
            continue
        a = tv[t, k]
        b = tv[t, (k + 1) % 3]
        c = tv[t, (k + 2) % 3]
        m = side_to(nb, u, t)
        d = tv[u, (m + 2) % 3]
        if not _perturbed_inside(pts, pid, a, b, c, d):
            continue
        nt1, nt2 = nb[t, (k + 1) % 3], nb[t, (k + 2) % 3]
        nu1, nu2 = nb[u, (m + 1) % 3], nb[u, (m + 2) % 3]
        ct1, ct2 = cons[t, (k + 1) % 3], cons[t, (k + 2) % 3]
        cu1, cu2 = cons[u, (m + 1) % 3], cons[u, (m + 2) % 3]
        tv[t, 0], tv[t, 1], tv[t, 2] = c, a, d
        nb[t, 0], nb[t, 1], nb[t, 2] = nt2, nu1, u
        cons[t, 0], cons[t, 1], cons[t, 2] = ct2, cu1, 0
        tv[u, 0], tv[u, 1], tv[u, 2] = d, b, c
        nb[u, 0], nb[u, 1], nb[u, 2] = nu2, nt1, t
        cons[u, 0], cons[u, 1], cons[u, 2] = cu2, ct1, 0
        _relink(nb, nu1, u, t)
        _relink(nb, nt1, t, u)
        flips += 1
        if sp + 4 > stack.shape[0]:
            bigger = np.empty(2 * stack.shape[0], np.int64)
            bigger[:sp] = stack[:sp]
            stack = bigger
        stack[sp] = 3 * t
        stack[sp + 1] = 3 * t + 1
        stack[sp + 2] = 3 * u
        stack[sp + 3] = 3 * u + 1
        sp += 4
    return flips
