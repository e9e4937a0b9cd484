"""Independent exact predicates in rational arithmetic (fractions), for the tests."""

from fractions import Fraction


def _f(v):
    return Fraction(float(v))


def orient_q(a, b, c):
    ax, ay, bx, by, cx, cy = map(_f, (*a[:2], *b[:2], *c[:2]))
    return (ax - cx) * (by - cy) - (ay - cy) * (bx - cx)


def incircle_q(a, b, c, d):
    ax, ay, bx, by, cx, cy, dx, dy = map(_f, (*a[:2], *b[:2], *c[:2], *d[:2]))
    adx, ady, bdx, bdy, cdx, cdy = ax - dx, ay - dy, bx - dx, by - dy, cx - dx, cy - dy
    return (
        (adx * adx + ady * ady) * (bdx * cdy - cdx * bdy)
        + (bdx * bdx + bdy * bdy) * (cdx * ady - adx * cdy)
        + (cdx * cdx + cdy * cdy) * (adx * bdy - bdx * ady)
    )


def flip_s_q(a, b, c, d):
    x1, y1, x2, y2, x3, y3, x4, y4 = map(_f, (*a[:2], *b[:2], *c[:2], *d[:2]))
    return ((x1 - x3) * (y2 - y3) - (x2 - x3) * (y1 - y3)) * (
        (x2 - x4) * (x1 - x4) + (y2 - y4) * (y1 - y4)
    ) + ((x2 - x4) * (y1 - y4) - (x1 - x4) * (y2 - y4)) * (
        (x1 - x3) * (x2 - x3) + (y1 - y3) * (y2 - y3)
    )


def sign(v):
    return (v > 0) - (v < 0)
