"""Breaklines in the engine: triangulate(points, segments=...) is the constrained Delaunay
triangulation (CDT), checked exactly, against Shewchuk's Triangle ('pc'), and by properties."""

from collections import defaultdict, deque
from fractions import Fraction

import numpy as np
import pytest
import triangle as shewchuk
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tinbuild import triangulate
from tinbuild.errors import InputError


def _orient(p, q, r):
    """Exact sign of orient2d with rationals."""
    px, py = Fraction(p[0]), Fraction(p[1])
    qx, qy = Fraction(q[0]), Fraction(q[1])
    rx, ry = Fraction(r[0]), Fraction(r[1])
    d = (qx - px) * (ry - py) - (qy - py) * (rx - px)
    return (d > 0) - (d < 0)


def _on_closed_segment(a, b, p):
    if _orient(a, b, p) != 0:
        return False
    return min(a[0], b[0]) <= p[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= p[1] <= max(a[1], b[1])


def _near_segment(a, b, p):
    """p within rounding of segment ab: a few ulps of the coordinates (a crossing point is
    rounded to doubles) plus a tiny fraction of the length (its parameter is rounded too)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    p = np.asarray(p, float)
    d = b - a
    length = np.hypot(*d)
    if length == 0.0:
        return bool(np.all(p == a))
    t = np.clip(np.dot(p - a, d) / (length * length), 0.0, 1.0)
    big = max(np.abs(a).max(), np.abs(b).max(), np.abs(p).max())
    return np.hypot(*(a + t * d - p)) <= 16 * np.spacing(big) + 1e-12 * length


def constrained_graph(tin):
    g = defaultdict(set)
    ed = tin.edge_table
    for e in np.flatnonzero(tin.edge_constraint):
        a, b = int(ed[e, 0]), int(ed[e, 1])
        g[a].add(b)
        g[b].add(a)
    return g


def assert_segments_present(tin, points, segments):
    """Every segment is a chain of constrained edges from one end to the other, through points
    exactly on it, or through crossing points (input_index -1) within rounding of it. When
    segments cross, a crossing point may round onto an existing point (counted in
    ``crossings_on_points``), and the pieces through a crossing point are walked anew: with
    crossings, the chain may pass through points within rounding too."""
    xy = tin.points[:, :2]
    g = constrained_graph(tin)
    steiner = tin.input_index < 0
    if tin.stats.crossing_points:
        # the pieces through a rounded crossing point are walked anew, and may run exactly
        # through input points that are only within rounding of the original line
        steiner = np.ones(len(xy), bool)
    for i, (ra, rb) in enumerate(segments):
        a = int(tin.point_of_input[ra])
        b = int(tin.point_of_input[rb])
        if a == b:
            continue
        pa, pb = xy[a], xy[b]

        def allowed(v, pa=pa, pb=pb):
            if steiner[v]:
                return _near_segment(pa, pb, xy[v])
            return _on_closed_segment(pa, pb, xy[v])

        seen = {a}
        queue = deque([a])
        while queue:
            v = queue.popleft()
            for w in g[v]:
                if w not in seen and allowed(w):
                    seen.add(w)
                    queue.append(w)
        assert b in seen, f"segment {i} ({ra}, {rb}) is not a chain of constrained edges"


def assert_no_stray_constraints(tin, segments):
    """Every constrained edge lies on some input segment (no constraint made up)."""
    xy = tin.points[:, :2]
    steiner = tin.input_index < 0
    if tin.stats.crossing_points:
        steiner = np.ones(len(xy), bool)
    ends = [(xy[tin.point_of_input[a]], xy[tin.point_of_input[b]]) for a, b in segments]
    for e in np.flatnonzero(tin.edge_constraint):
        u, w = tin.edge_table[e, :2]
        ok = False
        for pa, pb in ends:
            if all(
                _near_segment(pa, pb, xy[v]) if steiner[v] else _on_closed_segment(pa, pb, xy[v])
                for v in (u, w)
            ):
                ok = True
                break
        assert ok, f"constrained edge {e} lies on no segment"


def triangle_cdt(xy, segments):
    return shewchuk.triangulate(
        {"vertices": np.asarray(xy, float), "segments": np.asarray(segments, np.int32)}, "pcQ"
    )


def _crosses(p, q, r, s):
    """Segments pq and rs intersect (properly, or touching anywhere other than shared ends)."""
    o1, o2 = _orient(p, q, r), _orient(p, q, s)
    o3, o4 = _orient(r, s, p), _orient(r, s, q)
    if o1 * o2 < 0 and o3 * o4 < 0:
        return True
    shared = {tuple(p), tuple(q)} & {tuple(r), tuple(s)}
    for a, b, c in ((p, q, r), (p, q, s), (r, s, p), (r, s, q)):
        if tuple(c) in shared:
            continue
        if _on_closed_segment(a, b, c):
            return True
    return False


def random_noncrossing(xy, count, rng, max_len=None):
    """Random segments between the points that neither cross nor touch each other, nor pass
    through another point."""
    chosen = []
    n = len(xy)
    tries = 0
    while len(chosen) < count and tries < 50 * count:
        tries += 1
        i, j = (int(v) for v in rng.integers(0, n, 2))
        if i == j:
            continue
        p, q = xy[i], xy[j]
        if max_len is not None and np.hypot(*(p - q)) > max_len:
            continue
        if any(_crosses(p, q, xy[a], xy[b]) for a, b in chosen):
            continue
        box = (np.minimum(p, q), np.maximum(p, q))
        inside = np.flatnonzero(np.all((xy >= box[0]) & (xy <= box[1]), axis=1))
        if any(k not in (i, j) and _on_closed_segment(p, q, xy[k]) for k in inside):
            continue
        chosen.append((i, j))
    return np.array(chosen, dtype=np.int64).reshape(-1, 2)


def _triangle_set(tri):
    return {tuple(sorted(map(int, t))) for t in tri}


# --- against Triangle ---------------------------------------------------------------------


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_noncrossing_segments_match_triangle(seed):
    rng = np.random.default_rng(seed)
    xy = rng.random((400, 2))
    seg = random_noncrossing(xy, 40, rng)
    tin = triangulate(xy, segments=seg)
    tin.verify()
    assert_segments_present(tin, xy, seg)
    assert_no_stray_constraints(tin, seg)
    ref = triangle_cdt(xy, seg)
    assert len(ref["vertices"]) == len(xy)  # Triangle added no point either
    assert len(tin.triangles) == len(ref["triangles"])
    # random points: the CDT is unique, so the triangles themselves agree
    ours = {tuple(sorted(int(tin.input_index[v]) for v in t)) for t in tin.triangles}
    assert ours == _triangle_set(ref["triangles"])
    assert tin.stats.crossing_points == 0
    assert tin.stats.constraint_crossed_flips > 0


def test_long_segments_crossing_many_edges_match_triangle():
    rng = np.random.default_rng(7)
    xy = rng.random((3000, 2))
    corners = np.array([[-0.1, -0.1], [1.1, -0.1], [1.1, 1.1], [-0.1, 1.1]])
    xy = np.vstack([xy, corners])
    n = len(xy)
    seg = np.array([[n - 4, n - 2], [n - 3, n - 1]][:1])  # one diagonal across everything
    tin = triangulate(xy, segments=seg)
    tin.verify()
    assert_segments_present(tin, xy, seg)
    ref = triangle_cdt(xy, seg)
    ours = {tuple(sorted(int(tin.input_index[v]) for v in t)) for t in tin.triangles}
    assert ours == _triangle_set(ref["triangles"])


def test_crossing_segments_are_split_like_triangle():
    rng = np.random.default_rng(11)
    xy = rng.random((300, 2))
    seg = rng.integers(0, 300, (25, 2))
    seg = seg[seg[:, 0] != seg[:, 1]]
    tin = triangulate(xy, segments=seg)
    tin.verify()
    assert_segments_present(tin, xy, seg)
    assert_no_stray_constraints(tin, seg)
    ref = triangle_cdt(xy, seg)
    added_ref = len(ref["vertices"]) - len(xy)
    assert added_ref > 0
    assert tin.stats.crossing_points == added_ref
    assert len(tin.points) == len(ref["vertices"])
    assert len(tin.triangles) == len(ref["triangles"])
    # the crossing points are where Triangle put them (both round the exact crossing)
    ours = np.sort(tin.points[tin.input_index < 0, :2], axis=0)
    theirs = np.sort(ref["vertices"][len(xy) :], axis=0)
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-12)


def test_contour_lines_of_a_real_dem_as_breaklines():
    """volcano (R datasets, 10 m grid; tests/data/README_constraints.md): its contours traced
    by contourpy are the breaklines, a random third of the grid the points."""
    import contourpy

    from conftest import DATA

    grid = np.loadtxt(DATA / "volcano.csv", delimiter=",", skiprows=1)[:, 1:]
    ny, nx = grid.shape
    gx, gy = np.meshgrid(np.arange(nx) * 10.0, np.arange(ny) * 10.0)
    rng = np.random.default_rng(5)
    pick = rng.random(grid.size) < 0.33
    pts = np.column_stack([gx.ravel(), gy.ravel(), grid.ravel()])[pick]
    gen = contourpy.contour_generator(gx, gy, grid)
    xyz = [pts]
    seg = []
    n = len(pts)
    for level in range(100, 200, 10):
        for line in gen.lines(level):
            k = len(line)
            xyz.append(np.column_stack([line, np.full(k, float(level))]))
            seg.extend((n + i, n + i + 1) for i in range(k - 1))
            n += k
    allpts = np.vstack(xyz)
    seg = np.array(seg)
    tin = triangulate(allpts, segments=seg)
    tin.verify()
    assert_segments_present(tin, allpts, seg)
    # contour lines of different levels never cross; those of one level only touch at their
    # traced ends, so no crossing point is needed
    assert tin.stats.crossing_points == 0
    d = tin.point_of_input
    ref = triangle_cdt(tin.points[:, :2], np.column_stack([d[seg[:, 0]], d[seg[:, 1]]]))
    assert len(ref["vertices"]) == len(tin.points)
    assert len(tin.triangles) == len(ref["triangles"])


# --- the cases of the issue ----------------------------------------------------------------


def test_segment_through_existing_points_is_split_there():
    x, y = np.meshgrid(np.arange(6.0), np.arange(6.0))
    xy = np.column_stack([x.ravel(), y.ravel()])
    # row 2 from (0, 2) to (5, 2) passes through 4 grid points; the diagonal through 4 more
    seg = np.array([[12, 17], [0, 35]])
    tin = triangulate(xy, segments=seg)
    tin.verify()
    assert_segments_present(tin, xy, seg)
    assert tin.stats.segment_splits_at_points == 8
    assert tin.stats.constrained_edges == 10
    assert tin.stats.crossing_points == 0  # they cross at the grid point (2, 2)


def test_overlapping_collinear_segments_are_merged_hard_wins():
    xy = np.array([[float(i), 0.0] for i in range(5)] + [[2.0, 3.0], [2.0, -3.0]])
    seg = np.array([[0, 3], [1, 4], [1, 2]])
    tin = triangulate(xy, segments=seg, segment_kinds=["soft", "hard", "soft"])
    tin.verify()
    assert_segments_present(tin, xy, seg)
    ed = tin.edge_table
    kinds = {}
    for e in np.flatnonzero(tin.edge_constraint):
        a, b = sorted(int(tin.input_index[v]) for v in ed[e, :2])
        kinds[(a, b)] = int(tin.edge_constraint[e])
    assert kinds == {(0, 1): 2, (1, 2): 1, (2, 3): 1, (3, 4): 1}
    assert tin.stats.segment_overlaps == 3  # (1,2) twice, (2,3) once more


def test_zero_length_and_duplicate_point_segments_are_dropped_and_counted():
    xy = np.array([[0, 0, 1], [1, 0, 1], [0, 1, 1], [1, 1, 1], [1, 1, 5.0]])
    seg = np.array([[0, 0], [3, 4], [0, 3]])
    tin = triangulate(xy, segments=seg)
    tin.verify()
    assert tin.stats.segments_in == 3
    assert tin.stats.segments_zero_length == 2
    assert tin.stats.constrained_edges == 1


def test_crossing_point_z_hard_wins_and_same_kind_mean():
    xy = np.array([[0, 0, 0.0], [2, 2, 2.0], [0, 2, 10.0], [2, 0, 10.0]])
    for kinds, z in ((["hard", "soft"], 1.0), (["soft", "hard"], 10.0), (["hard", "hard"], 5.5)):
        tin = triangulate(xy, segments=[[0, 1], [2, 3]], segment_kinds=kinds)
        tin.verify()
        new = np.flatnonzero(tin.input_index < 0)
        assert len(new) == 1
        np.testing.assert_array_equal(tin.points[new[0]], [1.0, 1.0, z])
        assert tin.stats.constrained_edges == 4


def test_nearly_parallel_segments_a_few_ulps_apart():
    """Lines crossing at angles of a few ulps, all near one point: no negative area, no loop."""
    eps = 2.0**-52
    pts = [[0.0, 0.0], [1.0, 1.0]]
    seg = []
    for k in range(1, 8):
        pts += [[0.0, k * eps], [1.0, 1.0 - k * eps]]
        pts += [[0.0, -k * eps * 3], [1.0, 1.0 + k * eps * 3]]
    pts += [[0.5, -0.5], [0.5, 1.5], [-0.2, 0.5], [1.2, 0.5]]
    pts = np.array(pts)
    seg = [[i, i + 1] for i in range(0, 30, 2)]
    tin = triangulate(pts, segments=seg)
    tin.verify()  # every triangle exactly CCW with positive area, CDT property
    assert_segments_present(tin, pts, seg)
    assert tin.stats.crossing_points > 0


def test_parallel_segments_one_ulp_apart_do_not_touch():
    eps = 2.0**-52
    pts = np.array([[0.0, 0.0], [1.0, 1.0], [0.0, eps], [1.0, 1.0 + 2 * eps], [0.5, -1], [0.5, 2]])
    tin = triangulate(pts, segments=[[0, 1], [2, 3]])
    tin.verify()
    assert_segments_present(tin, pts, [[0, 1], [2, 3]])
    assert tin.stats.crossing_points == 0


@pytest.mark.parametrize("scale", [1e-9, 1e-3, 1.0, 1e3, 1e9])
@pytest.mark.parametrize("offset", [0.0, 5e5, 1e10])
def test_scaled_and_offset(scale, offset):
    if scale < 64 * np.spacing(offset):
        pytest.skip("the points would collapse onto a handful of doubles")
    rng = np.random.default_rng(3)
    xy0 = rng.random((300, 2))
    seg = np.vstack([random_noncrossing(xy0, 20, rng), rng.integers(0, 300, (6, 2))])
    seg = seg[seg[:, 0] != seg[:, 1]]
    xy = xy0 * scale + offset
    tin = triangulate(xy, segments=seg)
    tin.verify()
    assert_segments_present(tin, xy, seg)


def test_breaklines_with_two_half_sweeps_and_the_paper_order(rng):
    start = rng.random((1000, 2))
    xy = np.vstack([start, start + rng.normal(0, 0.01, (1000, 2)), rng.random((28_000, 2))])
    seg = np.column_stack([np.arange(1000), np.arange(1000, 2000)])
    results = []
    for kwargs in ({"threads": 2}, {"threads": 1}, {"legalize": "after", "threads": 1}):
        tin = triangulate(xy, segments=seg, **kwargs)
        tin.verify()
        results.append(tin)
    assert_segments_present(results[0], xy, seg)
    sets = [
        {
            tuple(sorted(int(t.input_index[v]) if v < 30_000 else -1 for v in tri))
            for tri in t.triangles
        }
        for t in results
    ]
    assert sets[0] == sets[1] == sets[2]


def test_interpolate_on_a_plane_and_outside():
    rng = np.random.default_rng(2)
    xy = rng.random((200, 2))
    z = 2 * xy[:, 0] - 3 * xy[:, 1] + 1
    tin = triangulate(np.column_stack([xy, z]))
    q = np.array([[0.5, 0.5], [0.25, 0.75], xy[7], [5.0, 5.0]])
    got = tin.interpolate(q)
    np.testing.assert_allclose(got[:3], 2 * q[:3, 0] - 3 * q[:3, 1] + 1, rtol=0, atol=1e-12)
    assert np.isnan(got[3])


def test_without_segments_nothing_is_constrained():
    tin = triangulate(np.random.default_rng(0).random((50, 2)))
    assert tin.edge_constraint.shape == (len(tin.edge_table),)
    assert not tin.edge_constraint.any()
    assert tin.stats.segments_in == 0


@pytest.mark.parametrize(
    ("segments", "kinds", "message"),
    [
        ([[0, 9]], None, "refers to point row 9"),
        ([[0, -1]], None, "refers to point row -1"),
        ([[0, 1, 2]], None, "(S, 2)"),
        ([[0.5, 1]], None, "integer"),
        ([[0, 1]], "firm", "unknown segment kind"),
        ([[0, 1]], ["hard", "soft"], "one entry per segment"),
        ([[0, 1]], [3], "1 (hard) / 2 (soft)"),
        (None, "hard", "without segments"),
    ],
)
def test_bad_segments_are_input_errors(segments, kinds, message):
    xy = [[0, 0], [1, 0], [0, 1], [1, 1]]
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        triangulate(xy, segments=segments, segment_kinds=kinds)


# --- properties -----------------------------------------------------------------------------

coord = st.integers(min_value=0, max_value=12)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    pts=st.lists(st.tuples(coord, coord), min_size=4, max_size=60, unique=True),
    data=st.data(),
)
def test_property_random_segments_always_give_a_valid_cdt(pts, data):
    """Integer grid points (collinear and cocircular galore) and segments between them that
    cross, touch, overlap and run through points."""
    xy = np.array(pts, dtype=float)
    if abs(np.linalg.matrix_rank(np.column_stack([xy, np.ones(len(xy))]))) < 3:
        return  # all collinear: no triangulation (tested elsewhere)
    n = len(xy)
    seg = data.draw(
        st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)), min_size=1, max_size=25)
    )
    kinds = data.draw(
        st.lists(st.sampled_from(["hard", "soft"]), min_size=len(seg), max_size=len(seg))
    )
    tin = triangulate(xy, segments=seg, segment_kinds=kinds)
    tin.verify()
    assert_segments_present(tin, xy, seg)
    assert_no_stray_constraints(tin, seg)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    scale=st.sampled_from([1e-6, 1.0, 1e6]),
    offset=st.sampled_from([0.0, 4e5, 1e9]),
)
def test_property_random_float_segments_crossing(seed, scale, offset):
    rng = np.random.default_rng(seed)
    xy = rng.random((80, 2)) * scale + offset
    seg = rng.integers(0, 80, (15, 2))
    tin = triangulate(xy, segments=seg)
    tin.verify()
    assert_segments_present(tin, xy, seg)


def test_freed_edge_is_legalised_when_a_crossing_rounds_onto_a_point():
    """Found by hypothesis (seed 548, 80 points spanning 1e-6 at an offset of 1e9: a few ulps):
    a crossing point rounded onto an existing point, the crossed breakline edge was released
    but never re-tested, and stayed illegal (verify: "not Delaunay")."""
    rng = np.random.default_rng(548)
    xy = rng.random((80, 2)) * 1e-6 + 1e9
    seg = rng.integers(0, 80, (15, 2))
    tin = triangulate(xy, segments=seg)
    assert tin.stats.crossings_on_points > 0
    tin.verify()
    assert_segments_present(tin, xy, seg)


def test_crossings_near_one_place_do_not_cascade():
    """tests/data/found/breakline_cascade_*.csv: lines crossing almost at one place spawned new
    crossing points a few ulps apart forever (status 1 after 7,500 points). A crossing within
    rounding of an existing vertex now snaps to it."""
    import csv

    from conftest import DATA

    with open(DATA / "found" / "breakline_cascade_points.csv", newline="") as f:
        pts = np.array([[float(v) for v in r] for r in list(csv.reader(f))[1:]])
    with open(DATA / "found" / "breakline_cascade_segments.csv", newline="") as f:
        seg = np.array([[int(v) for v in r] for r in list(csv.reader(f))[1:]])
    tin = triangulate(pts, segments=seg)
    tin.verify()
    assert_segments_present(tin, pts, seg)
    assert tin.stats.crossings_on_points > 0
    # at most one new point per pair of crossing input segments
    assert 0 < tin.stats.crossing_points <= len(seg) * (len(seg) - 1) // 2
    assert len(tin.points) - len(pts) <= tin.stats.crossing_points


# --- stars: many lines through one point ------------------------------------------------------


def star(count, centre=(0.0, 0.0), radius=1.5, cloud=2000, seed=0, nudge_ulps=0, turn=0.0):
    """A point cloud and ``count`` lines from angle t_k to t_k + pi through ``centre``, their
    ends computed with cos / sin (so rounded: the lines miss the centre by about an ulp),
    optionally each first end moved by up to ``nudge_ulps`` ulps."""
    rng = np.random.default_rng(seed)
    c = np.asarray(centre, float)
    pts = c + rng.uniform(-radius / 1.5, radius / 1.5, (cloud, 2))
    t = turn + np.pi * np.arange(count) / count
    a = np.column_stack((c[0] + radius * np.cos(t), c[1] + radius * np.sin(t)))
    b = np.column_stack((c[0] + radius * np.cos(t + np.pi), c[1] + radius * np.sin(t + np.pi)))
    if nudge_ulps:
        a = a + rng.integers(-nudge_ulps, nudge_ulps + 1, a.shape) * np.spacing(np.abs(a))
    seg = np.column_stack((cloud + np.arange(count), cloud + count + np.arange(count)))
    return np.vstack((pts, a, b)), seg


def assert_monotone_chains(tin, points, segments):
    """Every segment a -> b is a chain of constrained edges from a to b whose vertices advance
    along it and lie on it within rounding (the tolerance of :func:`_near_segment`). The same
    check as :func:`assert_segments_present`, walked instead of searched: that search is
    quadratic at a vertex that 4,000 constrained edges meet."""
    xy = tin.points[:, :2]
    g = {v: np.fromiter(ws, np.int64) for v, ws in constrained_graph(tin).items()}
    for i, (ra, rb) in enumerate(segments):
        a, b = int(tin.point_of_input[ra]), int(tin.point_of_input[rb])
        pa, d = xy[a], xy[b] - xy[a]
        length = np.hypot(*d)
        v, t = a, 0.0
        while v != b:
            w = g.get(v, np.empty(0, np.int64))
            q = xy[w] - pa
            tw = q @ d / (length * length)
            off = np.abs(q[:, 0] * d[1] - q[:, 1] * d[0]) / length
            big = np.maximum(np.abs(xy[w]).max(axis=1), np.abs([pa, xy[b]]).max())
            ok = (tw > t) & (tw <= 1 + 1e-12) & (off <= 16 * np.spacing(big) + 1e-12 * length)
            assert ok.any(), f"segment {i} ({ra}, {rb}) is not a chain of constrained edges"
            j = np.flatnonzero(ok)[np.argmin(tw[ok])]
            v, t = int(w[j]), float(tw[j])


def assert_one_star_point(tin, pts, seg, centre, radius):
    """verify() exactly, every segment a chain of constrained edges, one point added (the
    crossing, near the centre), and every line through it: two constrained edges per line."""
    tin.verify()
    assert_monotone_chains(tin, pts, seg)
    assert tin.stats.points == len(pts) + 1
    assert tin.stats.crossing_points >= 1
    (c,) = np.flatnonzero(tin.input_index < 0)
    err = np.abs(tin.points[c, :2] - centre).max()
    assert err <= 64 * np.spacing(max(np.abs(centre).max(), radius))
    assert len(constrained_graph(tin)[int(c)]) == 2 * len(seg)


def test_2000_breaklines_crossing_at_one_point_insert_it_once():
    # "inserting the breaklines failed with status 1": the crossings of nearly parallel lines
    # (whose rounded ends miss the centre by an ulp) scattered over 1e-13, each new point was
    # a few ulps off the lines through the earlier ones, and the points multiplied (2 million
    # over 50,000 points through the command) until the crossing cap stopped it
    pts, seg = star(2000, cloud=20_000)
    tin = triangulate(pts, segments=seg)
    assert_one_star_point(tin, pts, seg, (0.0, 0.0), 1.5)
    # every later line went through that point: a crossing onto it, or a split there
    assert tin.stats.crossing_points - tin.stats.crossings_on_points == 1


@pytest.mark.parametrize("count", [2, 3, 4, 7, 50, 201, 600])
@pytest.mark.parametrize(
    "centre", [(0.0, 0.0), (0.3, 0.7), (500_000.1, 4_000_000.3)], ids=["origin", "unit", "utm"]
)
def test_stars_of_odd_and_even_counts_insert_their_centre_once(count, centre):
    pts, seg = star(count, centre, turn=0.1 * count)
    rng = np.random.default_rng(count)
    seg = seg[rng.permutation(count)]  # any order, either direction
    seg[::3] = seg[::3, ::-1]
    tin = triangulate(pts, segments=seg)
    assert_one_star_point(tin, pts, seg, centre, 1.5)


@pytest.mark.parametrize("count", [3, 8, 31, 400])
def test_star_lines_whose_crossings_round_a_few_ulps_apart_share_one_point(count):
    # ends moved by an ulp: the lines miss each other's crossings by a few ulps
    for seed in range(5):
        pts, seg = star(count, (0.3, 0.7), cloud=500, seed=seed, nudge_ulps=1)
        tin = triangulate(pts, segments=seg)
        assert_one_star_point(tin, pts, seg, (0.3, 0.7), 1.5)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    count=st.integers(2, 60),
    centre=st.tuples(*[st.integers(-(10**7), 10**7).map(lambda i: i / 7)] * 2),
    radius=st.floats(1e-3, 1e3),
    turn=st.integers(0, 10**6).map(lambda i: i * 3.2e-6),
    nudge=st.integers(0, 1),
    seed=st.integers(0, 2**32 - 1),
)
def test_property_stars_insert_one_point_and_keep_every_line(
    count, centre, radius, turn, nudge, seed
):
    pts, seg = star(count, centre, radius, cloud=200, seed=seed, nudge_ulps=nudge, turn=turn)
    if len(np.unique(pts, axis=0)) < len(pts):
        return  # ends rounded onto each other: not a star of distinct lines
    if np.any((pts != 0) & (np.abs(pts) < 1e-300)):
        return  # an end at 0 nudged by an ulp is subnormal: refused by design (too small)
    seg = seg[np.random.default_rng(seed).permutation(count)]
    tin = triangulate(pts, segments=seg)
    assert_one_star_point(tin, pts, seg, centre, radius)
