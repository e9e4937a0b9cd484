"""Exact geometric predicates: a floating-point filter with a proven error bound, and exact
expansion arithmetic behind it.

Written from J. R. Shewchuk, "Adaptive Precision Floating-Point Arithmetic and Fast Robust
Geometric Predicates", Discrete & Computational Geometry 18 (1997) 305-363: the error-free
transformations Two-Sum, Two-Diff, Split and Two-Product (section 2), Grow-Expansion,
Expansion-Sum and Scale-Expansion with zero elimination (section 2.6-2.7), and the error bounds
of the orientation and in-circle filters (section 4).

Sign conventions (map coordinates: x east, y north, counter-clockwise positive):

- ``orient2d(a, b, c) > 0`` when c is on the left of the directed line a -> b (a, b, c CCW).
- ``incircle(a, b, c, d) > 0`` when d is strictly inside the circle through a, b, c, which must
  be CCW (the course's 3x3 determinant, exercise 4).
- ``flip_s(a, b, c, d)`` is the paper's S, a positive multiple of sin(angle C + angle D), for the
  triangle a, b, c (CCW) and the apex d of the other triangle on edge ab. S < 0 exactly when d
  is strictly inside the circle through a, b, c: the edge is illegal and is flipped. S = 0 on
  cocircular points: no flip.

S and the in-circle determinant are the same polynomial up to sign (S == -incircle(a, b, c, d),
checked with rational arithmetic in the tests), so the exact fallback of S is the exact
in-circle determinant, negated.

The returned value's SIGN is exact. Its magnitude is the float approximation when the filter
decides, and the (approximate) value of the exact expansion otherwise.

Assumptions: IEEE-754 binary64 with round-to-nearest, no FMA contraction and no re-association
(numba without ``fastmath`` guarantees both), no overflow and no underflow in the products
(coordinates between about 1e-60 and 1e60 in magnitude, or exactly zero).
"""

import numpy as np

from tinbuild._jit import jit, jit_external, jit_inline

EPS = 2.0**-53  # half an ulp of 1.0: |fl(a op b) - (a op b)| <= EPS |a op b|
SPLITTER = 2.0**27 + 1.0

# Shewchuk (1997), section 4.3: bounds on the error of the plain floating-point evaluation.
CCW_ERRBOUND_A = (3.0 + 16.0 * EPS) * EPS
ICC_ERRBOUND_A = (10.0 + 96.0 * EPS) * EPS
# The paper's S = P1*Q1 + P2*Q2, each P and Q a sum or difference of two products of two
# coordinate differences. Every difference carries one rounding, every product one, every
# P or Q one more: P~ = P + e with |e| <= gamma_4 P*, where P* is the sum of the absolute
# values of P's two products (Higham's gamma_n = n EPS / (1 - n EPS)). The two products P~Q~
# and the final sum add two more roundings: |S~ - S| <= gamma_10 (P1* Q1* + P2* Q2*). The
# permanent itself is evaluated in floating point with at most 7 roundings, so the test
# |S~| > 12 EPS * perm~ is safe: 12 EPS > gamma_10 / (1 - gamma_7) = 10 EPS + O(EPS^2).
FLIP_ERRBOUND_A = 12.0 * EPS


# --- error-free transformations -------------------------------------------------------------


@jit
def two_sum(a, b):
    """x + y == a + b exactly, x = fl(a + b)."""
    x = a + b
    bv = x - a
    av = x - bv
    br = b - bv
    ar = a - av
    return x, ar + br


@jit
def two_diff(a, b):
    """x + y == a - b exactly, x = fl(a - b)."""
    x = a - b
    bv = a - x
    av = x + bv
    br = bv - b
    ar = a - av
    return x, ar + br


@jit
def fast_two_sum(a, b):
    """x + y == a + b exactly; requires |a| >= |b| (or a == 0)."""
    x = a + b
    bv = x - a
    return x, b - bv


@jit_inline
def split(a):
    """a == hi + lo, each with at most 26 significant bits."""
    c = SPLITTER * a
    abig = c - a
    hi = c - abig
    return hi, a - hi


@jit
def two_product(a, b):
    """x + y == a * b exactly, x = fl(a * b) (Dekker's product with Veltkamp's split)."""
    x = a * b
    ahi, alo = split(a)
    bhi, blo = split(b)
    err1 = x - ahi * bhi
    err2 = err1 - alo * bhi
    err3 = err2 - ahi * blo
    return x, alo * blo - err3


# --- expansions: arrays of non-overlapping components, increasing magnitude -----------------
#
# Every function writes its result into a caller-provided array and returns its length. The
# exact predicates allocate one scratch array per call and carve it into slices (views, no
# allocation), so the rare exact path costs one allocation.


@jit
def fast_expansion_sum(e, elen, f, flen, h):
    """h = e + f (Shewchuk's Fast-Expansion-Sum with zero elimination); returns len(h).

    e and f must be strongly non-overlapping (as every expansion made here is); h may not
    alias e or f."""
    ei = 0
    fi = 0
    enow = e[0]
    fnow = f[0]
    if (fnow > enow) == (fnow > -enow):  # |enow| < |fnow|: the smaller first
        q = enow
        ei += 1
    else:
        q = fnow
        fi += 1
    hlen = 0
    if ei < elen and fi < flen:
        enow = e[ei]
        fnow = f[fi]
        if (fnow > enow) == (fnow > -enow):
            q, hh = fast_two_sum(enow, q)
            ei += 1
        else:
            q, hh = fast_two_sum(fnow, q)
            fi += 1
        if hh != 0.0:
            h[hlen] = hh
            hlen += 1
        while ei < elen and fi < flen:
            enow = e[ei]
            fnow = f[fi]
            if (fnow > enow) == (fnow > -enow):
                q, hh = two_sum(q, enow)
                ei += 1
            else:
                q, hh = two_sum(q, fnow)
                fi += 1
            if hh != 0.0:
                h[hlen] = hh
                hlen += 1
    while ei < elen:
        q, hh = two_sum(q, e[ei])
        ei += 1
        if hh != 0.0:
            h[hlen] = hh
            hlen += 1
    while fi < flen:
        q, hh = two_sum(q, f[fi])
        fi += 1
        if hh != 0.0:
            h[hlen] = hh
            hlen += 1
    if q != 0.0 or hlen == 0:
        h[hlen] = q
        hlen += 1
    return hlen


@jit
def scale_expansion(e, elen, b, h):
    """h = b * e (Scale-Expansion with zero elimination); returns len(h)."""
    q, hh = two_product(e[0], b)
    hlen = 0
    if hh != 0.0:
        h[hlen] = hh
        hlen += 1
    for i in range(1, elen):
        p1, p0 = two_product(e[i], b)
        s, hh = two_sum(q, p0)
        if hh != 0.0:
            h[hlen] = hh
            hlen += 1
        q, hh = fast_two_sum(p1, s)
        if hh != 0.0:
            h[hlen] = hh
            hlen += 1
    if q != 0.0 or hlen == 0:
        h[hlen] = q
        hlen += 1
    return hlen


@jit
def expansion_product(e, elen, f, flen, h, w):
    """h = e * f, the sum of Scale-Expansion(e, f[j]) over f's components; returns len(h).

    h needs 2 * elen * flen entries, the scratch w 2 * elen * (flen + 1) + 2."""
    part = w[: 2 * elen]
    acc = w[2 * elen :]
    hlen = scale_expansion(e, elen, f[0], h)
    for j in range(1, flen):
        plen = scale_expansion(e, elen, f[j], part)
        alen = fast_expansion_sum(h, hlen, part, plen, acc)
        for i in range(alen):  # a loop: slice assignment costs seconds of compile time
            h[i] = acc[i]
        hlen = alen
    return hlen


@jit_inline
def negate(e, elen):
    for i in range(elen):
        e[i] = -e[i]


@jit_inline
def _diff_expansion(a, b, out):
    x, y = two_diff(a, b)
    if y != 0.0:
        out[0] = y
        out[1] = x
        return 2
    out[0] = x
    return 1


# --- orientation ----------------------------------------------------------------------------
#
# The exact paths behind the filters are external kernels (_jit.jit_external): compiled once,
# called by name from the kernels that use the predicates, so that their code is not linked,
# optimised and generated again inside every caller (the cold compile, issue 23).

F64_6 = "float64(float64, float64, float64, float64, float64, float64)"
F64_8 = "float64(float64, float64, float64, float64, float64, float64, float64, float64)"


@jit_external(F64_6)
def orient2d_exact(ax, ay, bx, by, cx, cy):
    """(a - c) x (b - c): the exact sign, and the value to a few ulps (:func:`estimate`)."""
    w = np.empty(96)
    acx = w[0:2]
    acy = w[2:4]
    bcx = w[4:6]
    bcy = w[6:8]
    left = w[8:16]
    right = w[16:24]
    det = w[24:40]
    scratch = w[40:96]
    lacx = _diff_expansion(ax, cx, acx)
    lacy = _diff_expansion(ay, cy, acy)
    lbcx = _diff_expansion(bx, cx, bcx)
    lbcy = _diff_expansion(by, cy, bcy)
    ll = expansion_product(acx, lacx, bcy, lbcy, left, scratch)
    lr = expansion_product(acy, lacy, bcx, lbcx, right, scratch)
    negate(right, lr)
    ld = fast_expansion_sum(left, ll, right, lr, det)
    return estimate(det, ld)


@jit
def orient2d_value(ax, ay, bx, by, cx, cy):
    """(a - c) x (b - c) to about an ulp, without the expansion arithmetic: the exact products
    of the rounded differences, exactly combined, plus the first-order terms of the
    differences' rounding errors (Shewchuk's stages B and C of the adaptive orientation). Its
    error is at most half an ulp of the value plus 11 EPS**2 of P = ``|a - c| |b - c|``: the
    neglected products of two rounding errors (EPS**2 P), the corrections' own rounding
    (3 EPS**2 P) and the sum of the small terms (7 EPS**2 P). What the breaklines' crossing
    points and their distance tests need (their signs come from the exact predicates)."""
    acx, acxt = two_diff(ax, cx)
    bcx, bcxt = two_diff(bx, cx)
    acy, acyt = two_diff(ay, cy)
    bcy, bcyt = two_diff(by, cy)
    l1, l0 = two_product(acx, bcy)
    r1, r0 = two_product(acy, bcx)
    x, xt = two_diff(l1, r1)
    y, yt = two_diff(l0, r0)
    corr = (acx * bcyt + bcy * acxt) - (acy * bcxt + bcx * acyt)
    return x + (((yt + y) + xt) + corr)


@jit_inline
def estimate(e, elen):
    """The float nearest (to a few ulps) the value of a nonoverlapping expansion: its
    components summed from the smallest up. The largest component alone has the right sign
    but can be far from the value (an expansion that is not compressed: 1 + 0.75 is two
    components), so the sum is what callers that use the magnitude need (the crossing points
    of breaklines). The sign stays exact: the smaller components add up to less than the
    lowest bit of the largest."""
    s = 0.0
    for i in range(elen):
        s += e[i]
    return s


@jit
def orient2d(ax, ay, bx, by, cx, cy):
    """Twice the signed area of triangle a, b, c: > 0 when CCW, < 0 when CW, 0 when collinear.

    The sign is exact (Shewchuk's filter, exact expansion fallback)."""
    detleft = (ax - cx) * (by - cy)
    detright = (ay - cy) * (bx - cx)
    det = detleft - detright
    if detleft > 0.0:
        if detright <= 0.0:
            return det
        detsum = detleft + detright
    elif detleft < 0.0:
        if detright >= 0.0:
            return det
        detsum = -detleft - detright
    else:
        return det
    errbound = CCW_ERRBOUND_A * detsum
    if det >= errbound or -det >= errbound:
        return det
    acx, e1 = _exact_diff(ax, cx)
    bcy, e2 = _exact_diff(by, cy)
    acy, e3 = _exact_diff(ay, cy)
    bcx, e4 = _exact_diff(bx, cx)
    if e1 and e2 and e3 and e4:
        left, f1 = _exact_product(acx, bcy)
        right, f2 = _exact_product(acy, bcx)
        d, f3 = _exact_sum(left, -right)
        if f1 and f2 and f3:
            return d  # no operation rounded (collinear grid points, for instance)
    return orient2d_exact(ax, ay, bx, by, cx, cy)


# --- in-circle ------------------------------------------------------------------------------


@jit
def _lift_times_cross(ux, lux, uy, luy, vx, lvx, vy, lvy, wx, lwx, wy, lwy, out, w):
    """out = (u.x^2 + u.y^2) * (v.x * w.y - w.x * v.y) for expansions of length <= 2 each.

    out needs 512 entries, the scratch w 1200."""
    a = w[0:8]
    b = w[8:16]
    cross = w[16:32]
    sx = w[32:40]
    sy = w[40:48]
    lift = w[48:64]
    scratch = w[64:]
    la = expansion_product(vx, lvx, wy, lwy, a, scratch)
    lb = expansion_product(wx, lwx, vy, lvy, b, scratch)
    negate(b, lb)
    lc = fast_expansion_sum(a, la, b, lb, cross)
    lsx = expansion_product(ux, lux, ux, lux, sx, scratch)
    lsy = expansion_product(uy, luy, uy, luy, sy, scratch)
    ll = fast_expansion_sum(sx, lsx, sy, lsy, lift)
    return expansion_product(lift, ll, cross, lc, out, scratch)


@jit_external(F64_8)
def incircle_exact(ax, ay, bx, by, cx, cy, dx, dy):
    """Exact value (as a float with the exact sign) of the in-circle determinant."""
    wk = np.empty(4200)
    adx = wk[0:2]
    ady = wk[2:4]
    bdx = wk[4:6]
    bdy = wk[6:8]
    cdx = wk[8:10]
    cdy = wk[10:12]
    ta = wk[16:528]
    tb = wk[528:1040]
    tc = wk[1040:1552]
    ab = wk[1552:2576]
    det = wk[2576:4200]
    scratch = wk[2576:4200]  # used by the three products, before det is written
    ladx = _diff_expansion(ax, dx, adx)
    lady = _diff_expansion(ay, dy, ady)
    lbdx = _diff_expansion(bx, dx, bdx)
    lbdy = _diff_expansion(by, dy, bdy)
    lcdx = _diff_expansion(cx, dx, cdx)
    lcdy = _diff_expansion(cy, dy, cdy)
    la = _lift_times_cross(
        adx, ladx, ady, lady, bdx, lbdx, bdy, lbdy, cdx, lcdx, cdy, lcdy, ta, scratch
    )
    lb = _lift_times_cross(
        bdx, lbdx, bdy, lbdy, cdx, lcdx, cdy, lcdy, adx, ladx, ady, lady, tb, scratch
    )
    lc = _lift_times_cross(
        cdx, lcdx, cdy, lcdy, adx, ladx, ady, lady, bdx, lbdx, bdy, lbdy, tc, scratch
    )
    lab = fast_expansion_sum(ta, la, tb, lb, ab)
    ld = fast_expansion_sum(ab, lab, tc, lc, det)
    return det[ld - 1]


@jit
def _product_difference(a, b, c, d, w, out):
    """out = a * b - c * d exactly (up to 4 components; scratch w: 4); returns its length."""
    p1, p0 = two_product(a, b)
    q1, q0 = two_product(c, d)
    w[0] = p0
    w[1] = p1
    w[2] = -q0
    w[3] = -q1
    lp = _compress2(w, 0)
    lq = _compress2(w, 2)
    return fast_expansion_sum(w[0:], lp, w[2:], lq, out)


@jit_inline
def _compress2(w, at):
    """The two components w[at], w[at + 1] (small, large) as an expansion in place: 1 when the
    small one is 0 (then w[at] holds the large one)."""
    if w[at] == 0.0:
        w[at] = w[at + 1]
        return 1
    return 2


@jit
def _lifted_term(ux, uy, e, elen, w, out):
    """out = (ux^2 + uy^2) * e, e an expansion of up to 4 components; returns its length.
    Scratch w: 48 entries."""
    t1 = w[0:8]
    t2 = w[8:24]
    u1 = w[24:32]
    u2 = w[32:48]
    l1 = scale_expansion(e, elen, ux, t1)
    l2 = scale_expansion(t1, l1, ux, t2)
    m1 = scale_expansion(e, elen, uy, u1)
    m2 = scale_expansion(u1, m1, uy, u2)
    return fast_expansion_sum(t2, l2, u2, m2, out)


@jit_external(F64_6)
def incircle_of_differences(adx, ady, bdx, bdy, cdx, cdy):
    """The exact in-circle determinant (as a float with the exact sign) from the six
    differences to d, when they are exact (their tails 0: points in one binade, most data):
    Shewchuk's second stage, the lifts times the cross products as short expansions (about
    half of :func:`incircle_exact`'s time, which multiplies general expansions)."""
    w = np.empty(320)
    bc = w[0:4]
    ca = w[4:8]
    ab = w[8:12]
    scratch = w[12:60]
    ta = w[60:92]
    tb = w[92:124]
    tc = w[124:156]
    tab = w[156:220]
    det = w[220:316]
    pair = w[316:320]
    lbc = _product_difference(bdx, cdy, cdx, bdy, pair, bc)
    lca = _product_difference(cdx, ady, adx, cdy, pair, ca)
    lab = _product_difference(adx, bdy, bdx, ady, pair, ab)
    la = _lifted_term(adx, ady, bc, lbc, scratch, ta)
    lb = _lifted_term(bdx, bdy, ca, lca, scratch, tb)
    lc = _lifted_term(cdx, cdy, ab, lab, scratch, tc)
    l1 = fast_expansion_sum(ta, la, tb, lb, tab)
    ld = fast_expansion_sum(tab, l1, tc, lc, det)
    return det[ld - 1]


@jit
def _differences_to_d(ax, ay, bx, by, cx, cy, dx, dy):
    """(adx, ady, bdx, bdy, cdx, cdy, whether all six are exact)."""
    adx, e1 = _exact_diff(ax, dx)
    ady, e2 = _exact_diff(ay, dy)
    bdx, e3 = _exact_diff(bx, dx)
    bdy, e4 = _exact_diff(by, dy)
    cdx, e5 = _exact_diff(cx, dx)
    cdy, e6 = _exact_diff(cy, dy)
    return adx, ady, bdx, bdy, cdx, cdy, e1 and e2 and e3 and e4 and e5 and e6


@jit
def _incircle_staged(ax, ay, bx, by, cx, cy, dx, dy):
    """The exact in-circle determinant: from the exact differences when they are, else by
    :func:`incircle_exact`."""
    adx, ady, bdx, bdy, cdx, cdy, exact = _differences_to_d(ax, ay, bx, by, cx, cy, dx, dy)
    if exact:
        return incircle_of_differences(adx, ady, bdx, bdy, cdx, cdy)
    return incircle_exact(ax, ay, bx, by, cx, cy, dx, dy)


@jit_inline
def incircle_filter(ax, ay, bx, by, cx, cy, dx, dy):
    """(det, errbound): the floating-point in-circle determinant and Shewchuk's bound on its
    error. Its sign is exact when ``|det| > errbound``; an exact 0 always has ``|det| <=
    errbound``."""
    adx = ax - dx
    bdx = bx - dx
    cdx = cx - dx
    ady = ay - dy
    bdy = by - dy
    cdy = cy - dy
    bdxcdy = bdx * cdy
    cdxbdy = cdx * bdy
    alift = adx * adx + ady * ady
    cdxady = cdx * ady
    adxcdy = adx * cdy
    blift = bdx * bdx + bdy * bdy
    adxbdy = adx * bdy
    bdxady = bdx * ady
    clift = cdx * cdx + cdy * cdy
    det = alift * (bdxcdy - cdxbdy) + blift * (cdxady - adxcdy) + clift * (adxbdy - bdxady)
    permanent = (
        (abs(bdxcdy) + abs(cdxbdy)) * alift
        + (abs(cdxady) + abs(adxcdy)) * blift
        + (abs(adxbdy) + abs(bdxady)) * clift
    )
    return det, ICC_ERRBOUND_A * permanent


@jit
def incircle(ax, ay, bx, by, cx, cy, dx, dy):
    """> 0 when d is strictly inside the circle through a, b, c (CCW), < 0 outside, 0 on it.

    The sign is exact (Shewchuk's filter, exact expansion fallback)."""
    det, errbound = incircle_filter(ax, ay, bx, by, cx, cy, dx, dy)
    if det > errbound or -det > errbound:
        return det
    return _incircle_beyond_filter(ax, ay, bx, by, cx, cy, dx, dy)


@jit_external(F64_8)
def _incircle_beyond_filter(ax, ay, bx, by, cx, cy, dx, dy):
    """:func:`incircle` where its filter cannot decide: 0 when the x and the y of the four
    points each pair up (:func:`_paired`), the rounding-free evaluation when it applies, else
    the exact one."""
    if _paired(ax, bx, cx, dx) and _paired(ay, by, cy, dy):
        return 0.0
    exact, v = _incircle_if_exact(ax, ay, bx, by, cx, cy, dx, dy)
    if exact:
        return v
    return _incircle_staged(ax, ay, bx, by, cx, cy, dx, dy)


# --- the paper's flip test ------------------------------------------------------------------


@jit_inline
def flip_s_fast(x1, y1, x2, y2, x3, y3, x4, y4):
    """:func:`flip_s`, its floating-point filter inlined into the caller (the flip loops' hot
    path): the exact evaluation is called only when the filter cannot decide."""
    s, errbound = flip_s_filter(x1, y1, x2, y2, x3, y3, x4, y4)
    if s > errbound or -s > errbound:
        return s
    return flip_s(x1, y1, x2, y2, x3, y3, x4, y4)


@jit_inline
def flip_s_filter(x1, y1, x2, y2, x3, y3, x4, y4):
    """(S, errbound): the paper's S in floating point and the bound on its error (its sign is
    exact when ``|S| > errbound``)."""
    acx = x1 - x3
    acy = y1 - y3
    bcx = x2 - x3
    bcy = y2 - y3
    adx = x1 - x4
    ady = y1 - y4
    bdx = x2 - x4
    bdy = y2 - y4
    t1 = acx * bcy
    t2 = bcx * acy
    u1 = bdx * adx
    u2 = bdy * ady
    v1 = bdx * ady
    v2 = adx * bdy
    w1 = acx * bcx
    w2 = acy * bcy
    s = (t1 - t2) * (u1 + u2) + (v1 - v2) * (w1 + w2)
    perm = (abs(t1) + abs(t2)) * (abs(u1) + abs(u2)) + (abs(v1) + abs(v2)) * (abs(w1) + abs(w2))
    return s, FLIP_ERRBOUND_A * perm


@jit
def flip_s(x1, y1, x2, y2, x3, y3, x4, y4):
    """The paper's S for triangle A(x1, y1), B(x2, y2), C(x3, y3) (CCW) and apex D(x4, y4).

    S = [(x1-x3)(y2-y3) - (x2-x3)(y1-y3)] [(x2-x4)(x1-x4) + (y2-y4)(y1-y4)]
      + [(x2-x4)(y1-y4) - (x1-x4)(y2-y4)] [(x1-x3)(x2-x3) + (y1-y3)(y2-y3)]

    a positive multiple of sin(C + D). Flip AB to CD iff S < 0; never on S == 0.
    The sign is exact."""
    s, errbound = flip_s_filter(x1, y1, x2, y2, x3, y3, x4, y4)
    if s > errbound or -s > errbound:
        return s
    return _flip_s_beyond_filter(x1, y1, x2, y2, x3, y3, x4, y4)


@jit_external(F64_8)
def _flip_s_beyond_filter(x1, y1, x2, y2, x3, y3, x4, y4):
    """:func:`flip_s` where its filter cannot decide: 0 for an axis-parallel rectangle, the
    rounding-free evaluation when it applies, else the exact in-circle determinant, negated."""
    if _axis_rectangle(x1, y1, x4, y4, x2, y2, x3, y3):
        return 0.0
    exact, v = _flip_s_if_exact(x1, y1, x2, y2, x3, y3, x4, y4)
    if exact:
        return v
    return -_incircle_staged(x1, y1, x2, y2, x3, y3, x4, y4)


@jit_inline
def _paired(a, b, c, d):
    """Whether the four values are two equal pairs (in any pairing; all four equal too).

    When the x and the y of four points both pair up, the in-circle determinant is exactly 0,
    in whatever order the points come: either they are the corners of a rectangle with sides
    parallel to the axes (cocircular), or all four share an x or a y (their lifts lie in one
    plane), or two points are equal twice (two equal rows). The cells of a grid, of a raster's
    cell centres and of crossing breaklines along x and y are such rectangles, by the
    thousand: their coordinates are arbitrary doubles, so only the expansions would show the 0,
    at about a microsecond each."""
    if a == b:
        return c == d
    if a == c:
        return b == d
    return a == d and b == c


@jit_inline
def _axis_rectangle(x1, y1, x2, y2, x3, y3, x4, y4):
    """Whether the four (distinct) points, in this cyclic order, are the corners of a rectangle
    with sides parallel to the axes: exactly cocircular (S == 0), whatever their coordinates.

    The cells of a grid and of crossing breaklines along x and y: their coordinates are
    arbitrary doubles (0.1 apart, the rounded crossings), so the float evaluation rounds and
    only the expansions would show the 0; equal coordinates show it at once."""
    if x1 == x2 and y2 == y3 and x3 == x4 and y4 == y1:
        return True
    return y1 == y2 and x2 == x3 and y3 == y4 and x4 == x1


@jit
def _exact_diff(a, b):
    x, y = two_diff(a, b)
    return x, y == 0.0


@jit
def _exact_product(a, b):
    x, y = two_product(a, b)
    return x, y == 0.0


@jit
def _exact_sum(a, b):
    x, y = two_sum(a, b)
    return x, y == 0.0


@jit
def _flip_s_if_exact(x1, y1, x2, y2, x3, y3, x4, y4):
    """(True, S) when evaluating S in floating point rounds nowhere, else (False, 0).

    Error-free transformations certify every operation; on grids and other data whose
    coordinate differences are short dyadic numbers (cocircular quadruples, S == 0) this
    settles the sign in a few dozen operations instead of the expansion arithmetic."""
    acx, e1 = _exact_diff(x1, x3)
    acy, e2 = _exact_diff(y1, y3)
    bcx, e3 = _exact_diff(x2, x3)
    bcy, e4 = _exact_diff(y2, y3)
    adx, e5 = _exact_diff(x1, x4)
    ady, e6 = _exact_diff(y1, y4)
    bdx, e7 = _exact_diff(x2, x4)
    bdy, e8 = _exact_diff(y2, y4)
    if not (e1 and e2 and e3 and e4 and e5 and e6 and e7 and e8):
        return False, 0.0
    t1, f1 = _exact_product(acx, bcy)
    t2, f2 = _exact_product(bcx, acy)
    u1, f3 = _exact_product(bdx, adx)
    u2, f4 = _exact_product(bdy, ady)
    v1, f5 = _exact_product(bdx, ady)
    v2, f6 = _exact_product(adx, bdy)
    w1, f7 = _exact_product(acx, bcx)
    w2, f8 = _exact_product(acy, bcy)
    if not (f1 and f2 and f3 and f4 and f5 and f6 and f7 and f8):
        return False, 0.0
    p1, g1 = _exact_sum(t1, -t2)
    q1, g2 = _exact_sum(u1, u2)
    p2, g3 = _exact_sum(v1, -v2)
    q2, g4 = _exact_sum(w1, w2)
    if not (g1 and g2 and g3 and g4):
        return False, 0.0
    m1, h1 = _exact_product(p1, q1)
    m2, h2 = _exact_product(p2, q2)
    r, h3 = _exact_sum(m1, m2)
    if not (h1 and h2 and h3):
        return False, 0.0
    return True, r


@jit
def _incircle_if_exact(ax, ay, bx, by, cx, cy, dx, dy):
    """(True, det) when the floating-point in-circle determinant rounds nowhere."""
    adx, ady, bdx, bdy, cdx, cdy, exact = _differences_to_d(ax, ay, bx, by, cx, cy, dx, dy)
    if not exact:
        return False, 0.0
    ok = True
    p1, f = _exact_product(bdx, cdy)
    ok = ok and f
    p2, f = _exact_product(cdx, bdy)
    ok = ok and f
    p3, f = _exact_product(cdx, ady)
    ok = ok and f
    p4, f = _exact_product(adx, cdy)
    ok = ok and f
    p5, f = _exact_product(adx, bdy)
    ok = ok and f
    p6, f = _exact_product(bdx, ady)
    ok = ok and f
    a2, f = _exact_product(adx, adx)
    ok = ok and f
    a3, f = _exact_product(ady, ady)
    ok = ok and f
    b2, f = _exact_product(bdx, bdx)
    ok = ok and f
    b3, f = _exact_product(bdy, bdy)
    ok = ok and f
    c2, f = _exact_product(cdx, cdx)
    ok = ok and f
    c3, f = _exact_product(cdy, cdy)
    ok = ok and f
    if not ok:
        return False, 0.0
    ca, f = _exact_sum(p1, -p2)
    ok = ok and f
    cb, f = _exact_sum(p3, -p4)
    ok = ok and f
    cc, f = _exact_sum(p5, -p6)
    ok = ok and f
    la, f = _exact_sum(a2, a3)
    ok = ok and f
    lb, f = _exact_sum(b2, b3)
    ok = ok and f
    lc, f = _exact_sum(c2, c3)
    ok = ok and f
    ta, f = _exact_product(la, ca)
    ok = ok and f
    tb, f = _exact_product(lb, cb)
    ok = ok and f
    tc, f = _exact_product(lc, cc)
    ok = ok and f
    sab, f = _exact_sum(ta, tb)
    ok = ok and f
    r, f = _exact_sum(sab, tc)
    ok = ok and f
    if not ok:
        return False, 0.0
    return True, r
