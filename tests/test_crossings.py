"""kernels/crossings.any_crossing against every pair tested in rationals, and the arrangement
it lets a net without crossings skip (issue 25: 80,000 contour segments spent 0.17 s building
an arrangement that added nothing)."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from exact import orient_q, sign
from tinbuild import _jit
from tinbuild.breaklines import Assembled, arrangement
from tinbuild.kernels.crossings import any_crossing, crossing_pairs


def _brute(xy, seg) -> int:
    pts = [tuple(p) for p in xy]
    for (a, b), (c, d) in itertools.combinations(seg.tolist(), 2):
        p, q, r, t = pts[a], pts[b], pts[c], pts[d]
        s = [sign(orient_q(p, q, r)), sign(orient_q(p, q, t)), sign(orient_q(r, t, p)),
             sign(orient_q(r, t, q))]  # fmt: skip
        if 0 not in s and s[0] != s[1] and s[2] != s[3]:
            return 1
    return 0


def _crossing_pairs(xy, seg) -> list:
    """The pairs (i, j), i < j, that cross properly (brute force)."""
    return sorted((i, j) for i, j in itertools.combinations(range(len(seg)), 2)
                  if _brute(xy, seg[[i, j]]))  # fmt: skip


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
        found, pairs, _near = crossing_pairs(xy, seg, np.int64(10**6), 0.0)
    assert got == _brute(xy, seg) == (found > 0)
    assert sorted(map(tuple, pairs[:found].tolist())) == _crossing_pairs(xy, seg)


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
    found, pairs, near = crossing_pairs(xy2, seg2, np.int64(10**6), 0.0)
    assert found == 1 and pairs.tolist() == [[1000, 2000]]  # (x = 500.25: the 1000th step)
    assert len(near) == 0  # (none asked)
    assert crossing_pairs(xy2, seg2, np.int64(10), 0.0)[0] == -1
    # with a pad: the pairs that touch (the zigzag's steps share their ends) are near
    found, pairs, near = crossing_pairs(xy2, seg2, np.int64(10**6), 1e-9)
    assert found == 1 and sorted(map(tuple, near.tolist())) == [(k, k + 1) for k in range(1999)]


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


def _rings_and_two_lines(rng):
    """Contour rings (one feature a segment) with two lines across them."""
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
    return pts, lines, seg, asm


def _tin_of(a):
    from tinbuild.tin import triangulate

    tin = triangulate(a.points, duplicates="first", segments=a.segments, segment_kinds=a.kinds)
    tri = tin.points[tin.triangles][:, :, :2]
    return {tuple(sorted(map(tuple, t))) for t in tri.tolist()}, tin


def test_a_few_crossings_over_many_lines_arrange_those_alone_and_make_the_same_tin(rng):
    """Only the segments that cross go into the kernel's arrangement: the constrained TIN is
    the one the arrangement of every segment gives, triangle for triangle, and no two segments
    of the result cross."""
    from tinbuild import breaklines

    pts, lines, seg, asm = _rings_and_two_lines(rng)
    pairs, near, _pad = breaklines._crossing_pairs(lines, seg - len(pts))
    assert len(np.unique(pairs)) == 2 + 16  # the two lines and the 16 ring segments they cross
    assert len(near) == 4 * 79  # (each ring's segments touch their neighbours)
    crossing = np.zeros(len(seg), bool)
    crossing[pairs.ravel()] = True
    few, stats = breaklines._arranged_in_part(asm, crossing, "first", None)
    whole, stats_all = breaklines._arranged(asm, len(pts), "first", None)
    assert stats.crossing_points == stats_all.crossing_points == 17  # 2 x 8 rings + 1
    assert len(few.points) == len(whole.points)
    assert any_crossing(few.points[:, :2], few.segments, np.int64(10**7)) == 0
    (t1, a), (t2, b) = _tin_of(few), _tin_of(whole)
    assert t1 == t2
    np.testing.assert_array_equal(np.sort(a.points, axis=0), np.sort(b.points, axis=0))
    assert np.count_nonzero(a.edge_constraint == 2) == np.count_nonzero(b.edge_constraint == 2)


@pytest.mark.parametrize("py", [False, True])
def test_crossings_made_directly_are_the_kernels_to_a_few_ulps_with_the_same_tin(rng, py):
    """The arrangement made directly (each segment cut at its crossing points, computed from
    the two segments' own ends) against the constrain kernel's (computed from the pieces as it
    meets them): the same crossing points to a few ulps, the same constrained TIN once the
    points are matched, the same hard and soft edges, no two pieces crossing. The z is each
    line's own, interpolated from its vertices (the kernel interpolates along the pieces, whose
    ends took the mean at earlier crossings): a hard line's over a soft one's, else the mean."""
    from tinbuild import breaklines

    pts, lines, seg, asm = _rings_and_two_lines(rng)
    with _jit.python_kernels(py, chosen=True):
        direct, stats = breaklines.arrangement(asm, len(pts), duplicates="first")
    assert isinstance(stats, breaklines.ArrangedStats)  # (made directly, not by the kernel)
    kernel, stats_k = breaklines._arranged(asm, len(pts), "first", None)
    assert stats.crossing_points == stats_k.crossing_points == 17
    n = len(asm.points)
    new_d, new_k = direct.points[n:], kernel.points[n:]
    near = np.argmin(np.hypot(*(new_d[:, None, :2] - new_k[None, :, :2]).T), axis=0)
    assert sorted(near.tolist()) == list(range(17))  # one to one
    np.testing.assert_allclose(new_d[near, :2], new_k[:, :2], rtol=0, atol=1e-12)
    across = lines[316:]
    for x, y, z in new_d:
        r = np.hypot(x - 50.0, y - 50.0)
        ring = 10.0 * np.round(r / 10.0) if abs(r - 10.0 * np.round(r / 10.0)) < 1.0 else None
        on = [abs((b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]))
              / np.hypot(*(b[:2] - a[:2])) < 1e-9 for a, b in (across[:2], across[2:])]  # fmt: skip
        if on == [True, True]:  # the two lines: soft and hard, the hard one's z
            a, b = across[2:]
        else:
            a, b = across[:2] if on[0] else across[2:]
        t = np.hypot(x - a[0], y - a[1]) / np.hypot(*(b[:2] - a[:2]))
        line_z = a[2] + t * (b[2] - a[2])
        if on == [True, True]:
            assert z == pytest.approx(line_z, abs=1e-9)
        elif on[0]:  # the soft line across a hard ring: the ring's
            assert ring is not None and z == ring
        else:  # the hard line across a hard ring: the mean
            assert ring is not None and z == pytest.approx(0.5 * (ring + line_z), abs=1e-9)
    assert any_crossing(direct.points[:, :2], direct.segments, np.int64(10**7)) == 0
    (_, a), (_, b) = _tin_of(direct), _tin_of(kernel)
    # the TINs by point identity: each point row of one is a row of the other (matched)
    key_a = {tuple(p): i for i, p in enumerate(np.round(a.points[:, :2], 9).tolist())}
    to_b = np.array([key_a[tuple(p)] for p in np.round(b.points[:, :2], 9).tolist()])
    tri_a = {tuple(sorted(t)) for t in a.triangles.tolist()}
    tri_b = {tuple(sorted(t)) for t in to_b[b.triangles].tolist()}
    assert tri_a == tri_b
    for kind in (1, 2):
        ea = {tuple(sorted(e)) for e in a.edge_table[a.edge_constraint == kind, :2].tolist()}
        eb = {tuple(sorted(e)) for e in to_b[b.edge_table[b.edge_constraint == kind, :2]].tolist()}
        assert ea == eb


def test_lines_through_one_place_are_left_to_the_kernel_which_makes_one_vertex_of_them():
    """A star of lines whose ends were rounded: their crossing points would be a cluster a
    few ulps apart, so the arrangement is not made directly; the kernel makes one vertex."""
    from tinbuild import breaklines

    ang = np.linspace(0.0, np.pi, 7)[:-1] + 0.1
    ends = np.column_stack([np.cos(ang), np.sin(ang)]) * 10.0 / 3.0  # (rounded)
    lines = np.vstack([ends, -ends])
    lines = np.column_stack([lines, np.zeros(len(lines))])
    seg = np.column_stack([np.arange(6), np.arange(6) + 6])
    corners = np.array([[-5.0, -5.0, 0], [5.0, -5.0, 0], [5.0, 5.0, 0], [-5.0, 5.0, 0]])
    asm = Assembled(points=np.vstack([corners, lines]), segments=seg + 4,
                    kinds=np.full(6, "hard"), warnings=[])  # fmt: skip
    pairs, near, pad = breaklines._crossing_pairs(lines, seg)
    assert len(pairs) == 15
    assert breaklines._split_directly(asm, 4, pairs, near, pad, "first") is None
    out, stats = breaklines.arrangement(asm, 4, duplicates="first")
    assert not isinstance(stats, breaklines.ArrangedStats)
    assert len(out.points) - len(asm.points) == stats.crossing_points
    assert stats.crossing_points <= 3  # (one vertex, or a handful: never 15)


@pytest.mark.parametrize("py", [False, True])
def test_a_rounded_crossing_point_that_puts_a_piece_across_a_touching_line_goes_to_the_kernel(py):
    """A line that ends exactly on another (a T-junction at (1.5, 0.5) on (0, 0)-(3, 1)), and a
    third line across the second a nanometre away: the rounded crossing point moves the piece
    after it an ulp off its line, to one side of the junction or the other. When it passes
    below, the piece crosses the touching line: the arrangement is then the kernel's, and the
    result never holds two crossing pieces."""
    from tinbuild import breaklines
    from tinbuild.kernels.crossings import CROSSED, split_at_crossings

    made = {"direct": 0, "kernel": 0}
    for k in range(40):
        e = k * 1e-13
        xy = np.array([[0.0, 0.0], [3.0, 1.0], [1.5, 0.5], [1.6, 0.2],
                       [1.5 - 1e-9 + e, -1.0], [1.5 - 1e-9 + 0.7 * e, 2.0]])  # fmt: skip
        seg = np.array([[0, 1], [2, 3], [4, 5]], np.int64)
        corners = np.array([[-1.0, -2.0, 0], [4.0, -2.0, 0], [4.0, 3.0, 0], [-1.0, 3.0, 0]])
        asm = Assembled(points=np.vstack([corners, np.column_stack([xy, np.zeros(6)])]),
                        segments=seg + 4, kinds=np.full(3, "hard"), warnings=[])  # fmt: skip
        with _jit.python_kernels(py, chosen=True):
            pairs, near, pad = breaklines._crossing_pairs(xy, seg)
            status = split_at_crossings(xy, np.zeros(6), np.ones(3, np.uint8), seg, pairs, near,
                                        pad)[0]  # fmt: skip
            out, stats = breaklines.arrangement(asm, 4, duplicates="first")
        assert [tuple(p) for p in pairs.tolist()] == [(0, 2)]
        assert (1, 2) not in map(tuple, near.tolist()) and (0, 1) in map(tuple, near.tolist())
        direct = isinstance(stats, breaklines.ArrangedStats)
        assert direct == (status == 0) and (status == 0 or status == CROSSED)
        made["direct" if direct else "kernel"] += 1
        assert any_crossing(out.points[:, :2], out.segments, np.int64(10**6)) == 0
    assert made["direct"] > 0 and made["kernel"] > 0  # (both cases met)


floats = st.integers(-6000, 6000).map(lambda v: v / 997.0)  # (most not representable ratios)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(floats, floats, floats, floats), min_size=2, max_size=12),
       st.lists(st.tuples(coord, coord, coord, coord), max_size=6),
       st.sampled_from([1.0, 1e10, 2.0**-40]))  # fmt: skip
def test_the_arrangement_never_leaves_two_pieces_crossing(free, grid, scale):
    """Whatever way it is made (directly, or by the kernel when crossing points cluster or a
    rounded one puts a piece across another): no two pieces cross properly, and each piece
    lies along a segment it came from (within rounding)."""
    from tinbuild import breaklines

    segs = [s for s in free + grid if (s[0], s[1]) != (s[2], s[3])]
    if len(segs) < 2:
        return
    xy = np.array([v for s in segs for v in ((s[0], s[1]), (s[2], s[3]))]) * scale
    seg = np.arange(len(xy)).reshape(-1, 2) + 4
    corners = np.array([[-7.0, -7.0], [7.0, -7.0], [7.0, 7.0], [-7.0, 7.0]]) * scale
    pts = np.vstack([corners, xy])
    asm = Assembled(points=np.column_stack([pts, np.zeros(len(pts))]), segments=seg,
                    kinds=np.full(len(seg), "hard"), warnings=[])  # fmt: skip
    out, _stats = breaklines.arrangement(asm, 4, duplicates="first")
    assert any_crossing(out.points[:, :2], out.segments, np.int64(10**7)) == 0
    # every piece's ends lie on one of the original segments (to rounding)
    a, b = pts[seg[:, 0]], pts[seg[:, 1]]
    for p, q in out.points[out.segments][:, :, :2]:
        mid = 0.5 * (p + q)
        d = np.abs((b[:, 0] - a[:, 0]) * (mid[1] - a[:, 1])
                   - (b[:, 1] - a[:, 1]) * (mid[0] - a[:, 0])) / np.hypot(*(b - a).T)  # fmt: skip
        assert d.min() <= 1e-9 * scale
