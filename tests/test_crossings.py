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
from tinbuild.kernels.crossings import any_crossing, crossing_segments


def _brute(xy, seg) -> int:
    pts = [tuple(p) for p in xy]
    for (a, b), (c, d) in itertools.combinations(seg.tolist(), 2):
        p, q, r, t = pts[a], pts[b], pts[c], pts[d]
        s = [sign(orient_q(p, q, r)), sign(orient_q(p, q, t)), sign(orient_q(r, t, p)),
             sign(orient_q(r, t, q))]  # fmt: skip
        if 0 not in s and s[0] != s[1] and s[2] != s[3]:
            return 1
    return 0


def _crossing_ones(xy, seg) -> list:
    """Which segments cross another (brute force)."""
    return [any(_brute(xy, seg[[i, j]]) for j in range(len(seg)) if j != i)
            for i in range(len(seg))]  # fmt: skip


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
        mark = np.zeros(len(seg), np.uint8)
        pairs = crossing_segments(xy, seg, np.int64(10**6), mark, np.int64(len(seg)))
    assert got == _brute(xy, seg) == (pairs > 0)
    assert mark.astype(bool).tolist() == _crossing_ones(xy, seg)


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
    out, stats = breaklines._arranged(asm, 4, "first", None)  # the kernel, whatever the test says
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
    # most of a net crossing: the marking stops past the given count of segments
    mark = np.zeros(len(seg2), np.uint8)
    assert crossing_segments(xy2, seg2, np.int64(10**6), mark, np.int64(1)) == -2
    mark = np.zeros(len(seg2), np.uint8)
    assert crossing_segments(xy2, seg2, np.int64(10**6), mark, np.int64(2)) == 1
    assert mark.sum() == 2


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
    built, stats2 = breaklines._arranged(asm, len(pts), "first", None)  # built anyway
    assert built is asm and stats2 is None  # (it found no crossing point either)


def test_a_few_crossings_over_many_lines_arrange_those_alone_and_make_the_same_tin(rng):
    """Contour rings (one feature a segment) with two lines across them: only the segments
    that cross go into the arrangement; the constrained TIN is the one the arrangement of every
    segment gives, triangle for triangle, and no two segments of the result cross."""
    from tinbuild import breaklines
    from tinbuild.tin import triangulate

    pts = np.column_stack([rng.random((400, 2)) * 100, rng.random(400)])
    rings = []
    for r in (10.0, 20.0, 30.0, 40.0):
        t = np.linspace(0, 2 * np.pi, 80)[:-1] + rng.random()
        rings.append(np.column_stack([50 + r * np.cos(t), 50 + r * np.sin(t), np.full(79, r)]))
    across = np.array([[5.0, 7.0, 1.0], [93.0, 91.0, 2.0], [8.0, 90.0, 3.0], [94.0, 12.0, 4.0]])
    lines = np.vstack([*rings, across])
    seg = [np.column_stack([np.arange(79), (np.arange(79) + 1) % 79]) + 79 * k for k in range(4)]
    seg = np.vstack([*seg, [[316, 317], [318, 319]]]) + len(pts)
    asm = Assembled(points=np.vstack([pts, lines]), segments=seg,
                    kinds=np.array(["hard"] * 316 + ["soft", "hard"]), warnings=[])  # fmt: skip
    few, stats = arrangement(asm, len(pts), duplicates="first")
    whole, stats_all = breaklines._arranged(asm, len(pts), "first", None)
    assert stats.crossing_points == stats_all.crossing_points == 17  # 2 x 8 rings + 1
    assert len(few.points) == len(whole.points)
    mark = breaklines._crossing_segments(lines, seg - len(pts))
    assert mark.sum() == 2 + 16  # the two lines and the 16 ring segments they cross
    assert any_crossing(few.points[:, :2], few.segments, np.int64(10**7)) == 0

    def tin_of(a):
        tin = triangulate(a.points, duplicates="first", segments=a.segments,
                          segment_kinds=a.kinds)  # fmt: skip
        tri = tin.points[tin.triangles][:, :, :2]
        return {tuple(sorted(map(tuple, t))) for t in tri.tolist()}, tin

    (t1, a), (t2, b) = tin_of(few), tin_of(whole)
    assert t1 == t2
    np.testing.assert_array_equal(np.sort(a.points, axis=0), np.sort(b.points, axis=0))
    assert np.count_nonzero(a.edge_constraint == 2) == np.count_nonzero(b.edge_constraint == 2)
