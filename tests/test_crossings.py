"""kernels/crossings.any_crossing against every pair tested in rationals, and the arrangement
it lets a net without crossings skip (issue 25: 80,000 contour segments spent 0.17 s building
an arrangement that added nothing)."""

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from exact import orient_q, sign
from tinbuild import _jit
from tinbuild.breaklines import Assembled, arrangement
from tinbuild.kernels.crossings import any_crossing


def _brute(xy, seg) -> int:
    pts = [tuple(p) for p in xy]
    for (a, b), (c, d) in itertools.combinations(seg.tolist(), 2):
        p, q, r, t = pts[a], pts[b], pts[c], pts[d]
        s = [sign(orient_q(p, q, r)), sign(orient_q(p, q, t)), sign(orient_q(r, t, p)),
             sign(orient_q(r, t, q))]  # fmt: skip
        if 0 not in s and s[0] != s[1] and s[2] != s[3]:
            return 1
    return 0


# small integer coordinates: shared vertices, touching ends, collinear overlaps are common
coord = st.integers(-6, 6).map(float)
segments = st.lists(st.tuples(coord, coord, coord, coord), min_size=2, max_size=9)


@settings(max_examples=400, deadline=None)
@given(segments, st.sampled_from([1.0, 0.1, 1e10, 2.0**-70]), st.booleans())
def test_any_crossing_is_exact_on_touching_shared_and_overlapping_segments(segs, scale, py):
    xy = np.array([v for s in segs for v in ((s[0], s[1]), (s[2], s[3]))]) * scale
    seg = np.arange(len(xy)).reshape(-1, 2)
    # the lines share vertices through equal coordinates (points repeated as rows)
    with _jit.python_kernels(py, chosen=True):
        got = any_crossing(xy, seg, np.int64(10**6))
    assert got == _brute(xy, seg)


@settings(max_examples=150, deadline=None)
@given(segments)
def test_segments_without_a_proper_crossing_make_no_crossing_point_in_the_kernel(segs):
    """The claim the skip rests on: the constrain kernel adds a crossing point only where two
    segments cross properly (touching, shared and overlapping segments add none)."""
    from tinbuild import breaklines

    xy = np.array([v for s in segs for v in ((s[0], s[1]), (s[2], s[3]))])
    seg = np.arange(len(xy)).reshape(-1, 2)
    if _brute(xy, seg):
        return
    corners = np.array([[-7.0, -7.0], [7.0, -7.0], [7.0, 7.0], [-7.0, 7.0]])
    pts = np.column_stack([corners, np.zeros(4)])
    asm = Assembled(points=np.vstack([pts, np.column_stack([xy, np.zeros(len(xy))])]),
                    segments=seg + 4, kinds=np.full(len(seg), "hard"), warnings=[])  # fmt: skip
    real = breaklines._may_cross
    try:
        breaklines._may_cross = lambda xy, s: True
        out, stats = arrangement(asm, 4, duplicates="first")
    finally:
        breaklines._may_cross = real
    assert stats is None and out is asm


def test_a_crossing_in_a_grid_of_thousands_is_found_and_a_budget_gives_up(rng):
    # 2,000 short segments that share ends only (a polyline's zigzag), one crossing added
    t = np.linspace(0.0, 1000.0, 2001)
    xy = np.column_stack([t, rng.random(len(t))])
    seg = np.column_stack([np.arange(2000), np.arange(1, 2001)])
    assert any_crossing(xy, seg, np.int64(10**6)) == _brute(xy[:60], seg[:59]) == 0
    xy2 = np.vstack([xy, [[500.25, -5.0], [500.25, 5.0]]])  # a vertical segment across it
    seg2 = np.vstack([seg, [[2001, 2002]]])
    assert any_crossing(xy2, seg2, np.int64(10**6)) == 1
    assert any_crossing(xy2, seg2, np.int64(10)) == -1


def test_a_net_without_crossings_skips_the_arrangement_with_the_same_lines(rng):
    """Contour-like rings (one feature a segment): no proper crossing, so no arrangement is
    built; building it anyway (the kernel told "unknown") adds nothing either."""
    from tinbuild import breaklines

    pts = np.column_stack([rng.random((500, 2)) * 100, np.zeros(500)])
    rings = []
    for r in (10.0, 20.0, 30.0):
        t = np.linspace(0, 2 * np.pi, 60)[:-1]
        rings.append(np.column_stack([50 + r * np.cos(t), 50 + r * np.sin(t), np.full(59, r)]))
    lines = np.vstack(rings)
    seg = np.vstack([np.column_stack([np.arange(59), (np.arange(59) + 1) % 59]) + 59 * k
                     for k in range(3)]) + len(pts)  # fmt: skip
    asm = Assembled(points=np.vstack([pts, lines]), segments=seg,
                    kinds=np.full(len(seg), "hard"), warnings=[])  # fmt: skip
    out, stats = arrangement(asm, len(pts), duplicates="first")
    assert out is asm and stats is None
    real = breaklines._may_cross
    try:
        breaklines._may_cross = lambda xy, s: True
        built, stats2 = arrangement(asm, len(pts), duplicates="first")
    finally:
        breaklines._may_cross = real
    assert built is asm and stats2 is None  # (it found no crossing point either)
