"""The exact predicates against rational arithmetic, on random and degenerate inputs."""

import math

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from exact import flip_s_q, incircle_q, orient_q, sign
from tinbuild.kernels.predicates import flip_s, incircle, orient2d

# the documented domain of the kernels: no product of four differences underflows (the Python
# layer rescales uniformly tiny data by a power of two before calling them)
finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False).filter(
    lambda v: v == 0.0 or abs(v) >= 1e-30
)
point = st.tuples(finite, finite)


def _orient(a, b, c):
    return orient2d(a[0], a[1], b[0], b[1], c[0], c[1])


def _incircle(a, b, c, d):
    return incircle(a[0], a[1], b[0], b[1], c[0], c[1], d[0], d[1])


def _s(a, b, c, d):
    return flip_s(a[0], a[1], b[0], b[1], c[0], c[1], d[0], d[1])


def test_s_is_minus_the_incircle_determinant_as_polynomials(rng):
    for _ in range(200):
        p = [tuple(v) for v in rng.integers(-1000, 1000, size=(4, 2)).astype(float)]
        assert flip_s_q(*p) == -incircle_q(*p)


@settings(max_examples=300, deadline=None)
@given(point, point, point)
def test_orient2d_sign_is_exact_on_random_points(a, b, c):
    assert sign(_orient(a, b, c)) == sign(orient_q(a, b, c))


@settings(max_examples=300, deadline=None)
@given(point, point, point, point)
def test_incircle_and_s_signs_are_exact_on_random_points(a, b, c, d):
    q = incircle_q(a, b, c, d)
    assert sign(_incircle(a, b, c, d)) == sign(q)
    assert sign(_s(a, b, c, d)) == -sign(q)


@settings(max_examples=300, deadline=None)
@given(point, point, point, point, st.sampled_from([0.0, 1e5, 5e6, 1e10]))
def test_exact_fallbacks_alone_agree_with_rationals(a, b, c, d, offset):
    """The exact expansion paths, called directly (the filter would usually decide)."""
    from tinbuild.kernels.predicates import incircle_exact, orient2d_exact

    a, b, c, d = [(p[0] + offset, p[1] + offset) for p in (a, b, c, d)]
    assert sign(orient2d_exact(*a, *b, *c)) == sign(orient_q(a, b, c))
    assert sign(incircle_exact(*a, *b, *c, *d)) == sign(incircle_q(a, b, c, d))


def _nearly_collinear(rng, offset, n=300):
    """c on the line a b, then nudged by a few ulps: the float determinant is mostly noise."""
    out = []
    for _ in range(n):
        a = rng.random(2) * 10 + offset
        b = rng.random(2) * 10 + offset
        t = rng.random()
        c = a + t * (b - a)
        c = c + np.array([rng.integers(-3, 4), rng.integers(-3, 4)]) * np.spacing(c)
        out.append((tuple(a), tuple(b), tuple(c)))
    return out


def test_orient2d_sign_is_exact_on_nearly_collinear_points(rng):
    for offset in (0.0, 5e6, 1e10):
        for a, b, c in _nearly_collinear(rng, offset):
            assert sign(_orient(a, b, c)) == sign(orient_q(a, b, c))


def _nearly_cocircular(rng, offset, n=300):
    out = []
    for _ in range(n):
        cx, cy, r = rng.random() + offset, rng.random() + offset, 1 + rng.random()
        angles = np.sort(rng.random(4) * 2 * math.pi)
        pts = [(cx + r * math.cos(t), cy + r * math.sin(t)) for t in angles]
        a, b, c, d = pts[0], pts[1], pts[2], pts[3]  # a, b, c CCW on the circle
        d = (d[0] + rng.integers(-2, 3) * np.spacing(d[0]), d[1])
        out.append((a, b, c, d))
    return out


def test_incircle_and_s_signs_are_exact_on_nearly_cocircular_points(rng):
    for offset in (0.0, 1e5, 5e6, 1e10):
        for a, b, c, d in _nearly_cocircular(rng, offset):
            q = incircle_q(a, b, c, d)
            assert sign(_incircle(a, b, c, d)) == sign(q)
            assert sign(_s(a, b, c, d)) == -sign(q)


def test_exactly_cocircular_integer_points_give_zero():
    # (+-5, 0), (0, +-5), (3, 4), (4, -3): all on the circle of radius 5
    circle = [(5.0, 0.0), (3.0, 4.0), (0.0, 5.0), (-5.0, 0.0), (0.0, -5.0), (4.0, -3.0)]
    for offset in (0.0, 1e5, 5e6, 1e10):
        p = [(x + offset, y + offset) for x, y in circle]
        for i in range(len(p) - 3):
            assert _incircle(p[i], p[i + 1], p[i + 2], p[i + 3]) == 0.0
            assert _s(p[i], p[i + 1], p[i + 2], p[i + 3]) == 0.0


def test_exactly_collinear_points_give_zero():
    for offset in (0.0, 1e10):
        a, b, c = (offset, offset), (offset + 1.0, offset + 2.0), (offset + 3.0, offset + 6.0)
        assert _orient(a, b, c) == 0.0


def test_s_sign_convention_d_inside_means_negative():
    # D inside the circle through A, B, C: the edge AB is illegal and S < 0 (the paper's
    # sentence read literally would say the opposite; the empty-circle rule decides)
    a, b, c = (0.0, 0.0), (2.0, 0.0), (1.0, 1.0)
    assert _s(a, b, c, (1.0, -0.5)) < 0
    assert _s(a, b, c, (1.0, -2.0)) > 0
    assert _s(a, b, c, (1.0, -1.0)) == 0  # on the circle: centre (1, 0), radius 1


dyadic = st.integers(-(2**20), 2**20).map(lambda v: v / 8.0)
dyadic_point = st.tuples(dyadic, dyadic)


@settings(max_examples=400, deadline=None)
@given(dyadic_point, dyadic_point, dyadic_point, dyadic_point, st.sampled_from([0.0, 5e6, 1e10]))
def test_rounding_free_stage_on_short_dyadic_coordinates(a, b, c, d, offset):
    """Grid-like data: the stage that certifies a rounding-free float evaluation (and falls
    through to the expansions when something rounds) agrees with rational arithmetic."""
    a, b, c, d = [(p[0] + offset, p[1] + offset) for p in (a, b, c, d)]
    q = incircle_q(a, b, c, d)
    assert sign(_orient(a, b, c)) == sign(orient_q(a, b, c))
    assert sign(_incircle(a, b, c, d)) == sign(q)
    assert sign(_s(a, b, c, d)) == -sign(q)


def test_cocircular_grid_squares_take_the_rounding_free_stage():
    from tinbuild.kernels.predicates import _flip_s_if_exact, _incircle_if_exact

    for offset in (0.0, 500000.5, 4e6):
        sq = [
            (offset, offset),
            (offset + 1, offset),
            (offset + 1, offset + 1),
            (offset, offset + 1),
        ]
        flat = [v for p in sq for v in p]
        assert _flip_s_if_exact(*flat) == (True, 0.0)
        assert _incircle_if_exact(*flat) == (True, 0.0)
    # a difference that rounds: the stage declines and the expansions decide
    assert _flip_s_if_exact(0.1, 0.0, 1.0, 0.3, 0.7, 1.0, 0.0, 1.0 / 3.0)[0] is False


# --- the stages that dense nets of crossing breaklines need (issue 25) ------------------------


def test_axis_parallel_rectangles_of_any_doubles_are_ties_at_once(rng):
    """The cells of crossing lines along x and y (and of a grid): S is exactly 0, which the
    float evaluation (it rounds) cannot show; equal coordinates show it without the
    expansions (100,000 of them in the 600-line benchmark net, issue 25)."""
    from tinbuild.kernels.predicates import _axis_rectangle

    for offset in (0.0, 0.3, 4e5, 1e10):
        for _ in range(200):
            x1, x2 = sorted(offset + rng.random(2))
            y1, y2 = sorted(offset + rng.random(2))
            a, b, c, d = (x1, y1), (x2, y2), (x2, y1), (x1, y2)  # triangle a b c, d across a b
            assert flip_s_q(a, b, c, d) == 0
            assert _axis_rectangle(*a, *d, *b, *c)
            assert _s(a, b, c, d) == 0.0
            nudged = (x1, y2 + np.spacing(y2))  # an ulp off: no longer a tie
            assert not _axis_rectangle(*a, *nudged, *b, *c)
            assert sign(_s(a, b, c, nudged)) == sign(flip_s_q(a, b, c, nudged)) != 0


@settings(max_examples=300, deadline=None)
@given(st.lists(finite, min_size=2, max_size=2), st.lists(finite, min_size=2, max_size=2),
       st.permutations(range(4)), st.sampled_from([0.0, 0.3, 4e5, 1e10]))  # fmt: skip
@example(xs=[0.0, 1.0], ys=[0.0, 0.5], order=[0, 2, 3, 1], offset=0.0)  # (the nudge of a 0)
def test_incircle_is_zero_at_once_when_the_xs_and_ys_pair_up(xs, ys, order, offset):
    """The in-circle test of the cells of crossing lines along x and y (and of a raster's
    cell centres): the x and the y of the four points pair up, in any order of the points
    (a rectangle, or points sharing an x, or equal twice), and the determinant is exactly 0
    (checked in rationals); the shortcut answers it without the expansions, which took
    0.3 of the 0.5 s of the 600-line net's tie-breaking (issue 25)."""
    from tinbuild.kernels.predicates import _incircle_beyond_filter, _paired

    x1, x2 = xs[0] + offset, xs[1] + offset
    y1, y2 = ys[0] + offset, ys[1] + offset
    corners = [(x1, y1), (x2, y1), (x2, y2), (x1, y2)]
    a, b, c, d = (corners[i] for i in order)
    assert _paired(a[0], b[0], c[0], d[0]) and _paired(a[1], b[1], c[1], d[1])
    assert incircle_q(a, b, c, d) == 0
    assert _incircle_beyond_filter(*a, *b, *c, *d) == 0.0
    assert _incircle(a, b, c, d) == 0.0
    twice = [corners[0], corners[0], corners[2], corners[2]]  # the same pairs of x and of y
    assert incircle_q(*twice) == 0 and _incircle(*twice) == 0.0
    if x1 != x2 and y1 != y2:  # an ulp off a corner: the values no longer pair up
        # (an ulp of the largest coordinate: an ulp of 0 would be a subnormal, outside the
        # predicates' domain, which the engine refuses; hypothesis found y = 5e-324 there)
        m = max(abs(v) for p in (a, b, c, d) for v in p)
        nudged = (d[0], d[1] + np.spacing(m))
        if not (_paired(a[0], b[0], c[0], nudged[0]) and _paired(a[1], b[1], c[1], nudged[1])):
            assert sign(_incircle(a, b, c, nudged)) == sign(incircle_q(a, b, c, nudged)) != 0


@settings(max_examples=400, deadline=None)
@given(st.lists(st.floats(min_value=256.0, max_value=511.0), min_size=8, max_size=8),
       st.sampled_from([1.0, 2.0**20, 2.0**-30]))  # fmt: skip
def test_incircle_from_exact_differences_agrees_with_rationals(v, scale):
    """The second stage (coordinates in one binade: every difference exact) against rational
    arithmetic, on random and on nearly cocircular points (a square turned and rounded)."""
    from tinbuild.kernels.predicates import _incircle_staged, incircle_of_differences

    a, b, c, d = [(v[2 * i] * scale, v[2 * i + 1] * scale) for i in range(4)]
    diffs = (a[0] - d[0], a[1] - d[1], b[0] - d[0], b[1] - d[1], c[0] - d[0], c[1] - d[1])
    q = incircle_q(a, b, c, d)
    assert sign(incircle_of_differences(*diffs)) == sign(q)
    assert sign(_incircle_staged(*a, *b, *c, *d)) == sign(q)
    # nearly cocircular: a square of side ~1 turned by the first value, rounded to doubles
    t = v[0] / 100.0
    cx, cy = v[1] * scale, v[2] * scale
    sq = [(cx + scale * np.cos(t + k * np.pi / 2), cy + scale * np.sin(t + k * np.pi / 2))
          for k in range(4)]  # fmt: skip
    assert sign(_incircle_staged(*sq[0], *sq[1], *sq[2], *sq[3])) == sign(incircle_q(*sq))


def test_orient2d_value_is_within_an_ulp_and_eps_squared(rng):
    """What the crossing points of breaklines use: the value to half an ulp plus 11 EPS**2 of
    |a - c| |b - c|, also on nearly collinear points (where the float value is noise)."""
    from fractions import Fraction

    from tinbuild.kernels.predicates import orient2d_value

    cases = []
    for offset in (0.0, 5e6, 1e10):
        cases += _nearly_collinear(rng, offset, n=200)
        cases += [tuple(tuple(rng.random(2) * 10 + offset) for _ in range(3)) for _ in range(200)]
    for a, b, c in cases:
        exact = orient_q(a, b, c)
        v = orient2d_value(*a, *b, *c)
        scale = math.hypot(a[0] - c[0], a[1] - c[1]) * math.hypot(b[0] - c[0], b[1] - c[1])
        bound = abs(float(exact)) * 2.0**-53 * (1 + 1e-9) + 11 * 2.0**-106 * scale * (1 + 1e-9)
        assert abs(Fraction(v) - exact) <= Fraction(bound), (a, b, c)
