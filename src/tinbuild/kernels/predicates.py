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

from tinbuild._jit import jit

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


@jit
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


@jit
def grow_expansion(e, elen, b, h):
    """h = e + b (Grow-Expansion with zero elimination); returns len(h). h may not alias e."""
    q = b
    hlen = 0
    for i in range(elen):
        q, hh = two_sum(q, e[i])
        if hh != 0.0:
            h[hlen] = hh
            hlen += 1
    if q != 0.0 or hlen == 0:
        h[hlen] = q
        hlen += 1
    return hlen


@jit
def expansion_sum(e, elen, f, flen, h, tmp):
    """h = e + f by repeated Grow-Expansion (Shewchuk's Expansion-Sum); returns len(h).

    ``tmp`` is scratch of the same size as ``h``; neither may alias e or f.
    """
    for i in range(elen):
        h[i] = e[i]
    hlen = elen
    for j in range(flen):
        tlen = grow_expansion(h, hlen, f[j], tmp)
        for i in range(tlen):
            h[i] = tmp[i]
        hlen = tlen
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
def expansion_product(e, elen, f, flen, h):
    """h = e * f, the sum of Scale-Expansion(e, f[j]) over f's components; returns len(h)."""
    n = 2 * elen * flen + 2
    part = np.empty(2 * elen + 2)
    acc = np.empty(n)
    tmp = np.empty(n)
    hlen = 1
    h[0] = 0.0
    for j in range(flen):
        plen = scale_expansion(e, elen, f[j], part)
        alen = expansion_sum(h, hlen, part, plen, acc, tmp)
        for i in range(alen):
            h[i] = acc[i]
        hlen = alen
    return hlen


@jit
def negate(e, elen):
    for i in range(elen):
        e[i] = -e[i]


@jit
def estimate(e, elen):
    """The float sum of an expansion (its sign is the sign of the last non-zero component)."""
    s = 0.0
    for i in range(elen):
        s += e[i]
    return s


@jit
def _diff_expansion(a, b, out):
    x, y = two_diff(a, b)
    if y != 0.0:
        out[0] = y
        out[1] = x
        return 2
    out[0] = x
    return 1


# --- orientation ----------------------------------------------------------------------------


@jit
def orient2d_exact(ax, ay, bx, by, cx, cy):
    """Exact value (as a float with the exact sign) of (a - c) x (b - c)."""
    acx = np.empty(2)
    acy = np.empty(2)
    bcx = np.empty(2)
    bcy = np.empty(2)
    lacx = _diff_expansion(ax, cx, acx)
    lacy = _diff_expansion(ay, cy, acy)
    lbcx = _diff_expansion(bx, cx, bcx)
    lbcy = _diff_expansion(by, cy, bcy)
    left = np.empty(16)
    right = np.empty(16)
    ll = expansion_product(acx, lacx, bcy, lbcy, left)
    lr = expansion_product(acy, lacy, bcx, lbcx, right)
    negate(right, lr)
    det = np.empty(32)
    tmp = np.empty(32)
    ld = expansion_sum(left, ll, right, lr, det, tmp)
    return det[ld - 1] if ld > 0 else 0.0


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
    return orient2d_exact(ax, ay, bx, by, cx, cy)


# --- in-circle ------------------------------------------------------------------------------


@jit
def _lift_times_cross(ux, lux, uy, luy, vx, lvx, vy, lvy, wx, lwx, wy, lwy, out):
    """out = (u.x^2 + u.y^2) * (v.x * w.y - w.x * v.y) for expansions; returns len(out)."""
    a = np.empty(16)
    b = np.empty(16)
    la = expansion_product(vx, lvx, wy, lwy, a)
    lb = expansion_product(wx, lwx, vy, lvy, b)
    negate(b, lb)
    cross = np.empty(32)
    tmp = np.empty(32)
    lc = expansion_sum(a, la, b, lb, cross, tmp)
    sx = np.empty(16)
    sy = np.empty(16)
    lsx = expansion_product(ux, lux, ux, lux, sx)
    lsy = expansion_product(uy, luy, uy, luy, sy)
    lift = np.empty(32)
    ll = expansion_sum(sx, lsx, sy, lsy, lift, tmp)
    return expansion_product(lift, ll, cross, lc, out)


@jit
def incircle_exact(ax, ay, bx, by, cx, cy, dx, dy):
    """Exact value (as a float with the exact sign) of the in-circle determinant."""
    adx = np.empty(2)
    ady = np.empty(2)
    bdx = np.empty(2)
    bdy = np.empty(2)
    cdx = np.empty(2)
    cdy = np.empty(2)
    ladx = _diff_expansion(ax, dx, adx)
    lady = _diff_expansion(ay, dy, ady)
    lbdx = _diff_expansion(bx, dx, bdx)
    lbdy = _diff_expansion(by, dy, bdy)
    lcdx = _diff_expansion(cx, dx, cdx)
    lcdy = _diff_expansion(cy, dy, cdy)
    ta = np.empty(2100)
    tb = np.empty(2100)
    tc = np.empty(2100)
    la = _lift_times_cross(adx, ladx, ady, lady, bdx, lbdx, bdy, lbdy, cdx, lcdx, cdy, lcdy, ta)
    lb = _lift_times_cross(bdx, lbdx, bdy, lbdy, cdx, lcdx, cdy, lcdy, adx, ladx, ady, lady, tb)
    lc = _lift_times_cross(cdx, lcdx, cdy, lcdy, adx, ladx, ady, lady, bdx, lbdx, bdy, lbdy, tc)
    ab = np.empty(4200)
    tmp = np.empty(6300)
    lab = expansion_sum(ta, la, tb, lb, ab, tmp)
    det = np.empty(6300)
    ld = expansion_sum(ab, lab, tc, lc, det, tmp)
    return det[ld - 1] if ld > 0 else 0.0


@jit
def incircle(ax, ay, bx, by, cx, cy, dx, dy):
    """> 0 when d is strictly inside the circle through a, b, c (CCW), < 0 outside, 0 on it.

    The sign is exact (Shewchuk's filter, exact expansion fallback)."""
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
    errbound = ICC_ERRBOUND_A * permanent
    if det > errbound or -det > errbound:
        return det
    return incircle_exact(ax, ay, bx, by, cx, cy, dx, dy)


# --- the paper's flip test ------------------------------------------------------------------


@jit
def flip_s(x1, y1, x2, y2, x3, y3, x4, y4):
    """The paper's S for triangle A(x1, y1), B(x2, y2), C(x3, y3) (CCW) and apex D(x4, y4).

    S = [(x1-x3)(y2-y3) - (x2-x3)(y1-y3)] [(x2-x4)(x1-x4) + (y2-y4)(y1-y4)]
      + [(x2-x4)(y1-y4) - (x1-x4)(y2-y4)] [(x1-x3)(x2-x3) + (y1-y3)(y2-y3)]

    a positive multiple of sin(C + D). Flip AB to CD iff S < 0; never on S == 0.
    The sign is exact."""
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
    errbound = FLIP_ERRBOUND_A * perm
    if s > errbound or -s > errbound:
        return s
    return -incircle_exact(x1, y1, x2, y2, x3, y3, x4, y4)
