"""triangulate(): exact Delaunay on the robustness cases, scaled and shifted, and on
property-based inputs; the tables, the statistics and the errors."""

import warnings

import numpy as np
import pytest
import triangle as shewchuk
from hypothesis import given, settings
from hypothesis import strategies as st

import tinbuild
from conftest import load_case, load_found, robustness_cases
from exact import incircle_q, orient_q
from tinbuild.errors import DegenerateInputError, DuplicatePointError, InputError

CASES = robustness_cases()
SCALES = (1e-9, 1e-2, 1e2, 1e9)
SHIFTS = (1e5, 5e6, 1e10)


def triangle_count(xy):
    """Shewchuk's Triangle (exact) on the distinct points."""
    u = np.unique(xy, axis=0)
    return len(shewchuk.triangulate({"vertices": u})["triangles"]), len(u)


def distinct_not_collinear(xy):
    u = np.unique(xy, axis=0)
    if len(u) < 3:
        return False
    a, b = u[0], u[1]
    return any(orient_q(a, b, c) != 0 for c in u[2:])


def check_tin(tin, xy):
    tin.verify()
    n = len(np.unique(xy, axis=0))
    s = tin.stats
    assert s.points == n == tin.points.shape[0]
    assert s.triangles == 2 * n - s.hull_vertices - 2
    assert s.edges == 3 * n - s.hull_vertices - 3
    assert s.duplicates_merged == len(xy) - n
    # every input row maps to a point with its own x, y
    np.testing.assert_array_equal(tin.points[tin.point_of_input, :2], xy)
    np.testing.assert_array_equal(tin.points[:, :2], xy[tin.input_index])


@pytest.mark.parametrize("case", CASES, ids=[c["csv_file"] for c in CASES])
@pytest.mark.parametrize("mode", ["incremental", "after", "two-halves"])
def test_robustness_case_matches_triangle(case, mode):
    xy = load_case(case["csv_file"])
    if mode == "two-halves":
        tin = tinbuild.triangulate(xy, threads=2)
    else:
        tin = tinbuild.triangulate(xy, legalize=mode, threads=1)
    check_tin(tin, xy)
    assert tin.stats.triangles == int(case["triangles_Triangle_exact"])
    assert tin.stats.points == int(case["n_unique_xy"])


@pytest.mark.parametrize("case", CASES, ids=[c["csv_file"] for c in CASES])
@pytest.mark.parametrize(
    "transform",
    [("scale", s) for s in SCALES] + [("shift", s) for s in SHIFTS],
    ids=lambda t: f"{t[0]}{t[1]:g}",
)
def test_robustness_case_scaled_and_shifted(case, transform):
    xy = load_case(case["csv_file"])
    kind, v = transform
    xy = xy * v if kind == "scale" else xy + v
    if not distinct_not_collinear(xy):
        # e.g. a 1e-11 cluster shifted by 1e10 collapses onto one or two points
        with pytest.raises(DegenerateInputError):
            tinbuild.triangulate(xy)
        return
    count, _ = triangle_count(xy)
    for threads in (1, 2):
        tin = tinbuild.triangulate(xy, threads=threads)
        check_tin(tin, xy)
        assert tin.stats.triangles == count


@pytest.mark.parametrize("threads", [1, 2])
def test_unique_triangulation_equals_triangles_triangle_set(threads):
    # no cocircular interior edges in this case: the Delaunay triangulation is unique
    xy = load_case("delaunator/issue44.csv")
    tin = tinbuild.triangulate(xy, threads=threads)
    assert tin.stats.threads == threads
    ours = {tuple(sorted(tin.input_index[t])) for t in tin.triangles}
    u, first = np.unique(xy, axis=0, return_index=True)
    ref = shewchuk.triangulate({"vertices": u})["triangles"]
    theirs = {tuple(sorted(first[t])) for t in ref}
    assert ours == theirs


def test_two_halves_on_a_large_set_and_the_automatic_choice(rng):
    xy = rng.random((250_000, 2)) * 1000 + [500000, 4000000]
    auto = tinbuild.triangulate(xy)
    one = tinbuild.triangulate(xy, threads=1)
    assert one.stats.threads == 1
    assert auto.stats.threads == (2 if (__import__("os").cpu_count() or 1) >= 2 else 1)
    auto.verify()
    a = {tuple(sorted(t)) for t in auto.input_index[auto.triangles]}
    b = {tuple(sorted(t)) for t in one.input_index[one.triangles]}
    assert a == b
    # the first hull of each half has no hull walk: it must not count as -1 comparisons
    assert 2 <= auto.stats.comparisons_min and auto.stats.comparisons_avg <= 4.0


# --- property tests -------------------------------------------------------------------------

coord = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)
offsets = st.sampled_from([0.0, 1e5, 5e6, 1e10])


def outside_exact_range(xy):
    a = np.abs(xy)
    return bool(((a > 0) & (a < a.max() * 2.0**-120)).any())


def run_property(xy):
    if outside_exact_range(xy):
        # hypothesis found subnormals next to 1.0, where products of differences underflow
        with pytest.raises(InputError, match="too small next to the largest coordinate"):
            tinbuild.triangulate(xy)
        return None
    if not distinct_not_collinear(xy):
        with pytest.raises(DegenerateInputError):
            tinbuild.triangulate(xy)
        return None
    count = triangle_count(xy)[0]
    for threads in (2, 1):
        tin = tinbuild.triangulate(xy, threads=threads)
        check_tin(tin, xy)
        assert tin.stats.triangles == count
    return tin


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(coord, coord), min_size=3, max_size=60), offsets)
def test_property_random_sets(pts, offset):
    run_property(np.array(pts) + offset)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 4), st.integers(0, 4)), min_size=3, max_size=80), offsets)
def test_property_heavy_duplicates_on_a_small_lattice(pts, offset):
    run_property(np.array(pts, dtype=float) + offset)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(2, 30),
    st.integers(0, 5),
    st.sampled_from([(1, 0), (0, 1), (1, 1), (3, -2)]),
    offsets,
    st.integers(0, 2**32 - 1),
)
def test_property_collinear_runs(run, extra, direction, offset, seed):
    r = np.random.default_rng(seed)
    t = np.arange(run, dtype=float)
    line = np.column_stack((t * direction[0], t * direction[1]))
    pts = np.vstack((line, r.integers(-10, 10, size=(extra, 2)).astype(float)))
    r.shuffle(pts)
    run_property(pts + offset)


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 25), st.integers(2, 25), st.booleans(), offsets, st.integers(0, 2**32 - 1))
def test_property_exact_and_jittered_grids(nx, ny, jitter, offset, seed):
    gx, gy = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float))
    pts = np.column_stack((gx.ravel(), gy.ravel()))
    if jitter:
        pts = pts + np.random.default_rng(seed).uniform(-1e-9, 1e-9, pts.shape)
    run_property(pts + offset)


@settings(max_examples=30, deadline=None)
@given(st.integers(3, 200), st.booleans(), offsets, st.integers(0, 2**32 - 1))
def test_property_points_on_a_circle(n, with_centre, offset, seed):
    t = np.random.default_rng(seed).random(n) * 2 * np.pi
    pts = np.column_stack((np.cos(t), np.sin(t))) * 100.0
    if with_centre:
        pts = np.vstack((pts, [[0.0, 0.0]]))
    run_property(pts + offset)


def test_exactly_cocircular_points_give_a_valid_triangulation():
    # 8 integer points on the circle of radius 5 plus its centre: S == 0 on every diagonal
    circle = [
        (5, 0),
        (4, 3),
        (3, 4),
        (0, 5),
        (-3, 4),
        (-4, 3),
        (-5, 0),
        (-4, -3),
        (-3, -4),
        (0, -5),
        (3, -4),
        (4, -3),
    ]
    xy = np.array(circle, dtype=float) + 5e6
    tin = tinbuild.triangulate(xy)
    check_tin(tin, xy)
    assert tin.stats.hull_vertices == 12 and tin.stats.triangles == 10
    # the ties broken by the perturbation: the same TIN from the points in any order
    for seed in range(3):
        order = np.random.default_rng(seed).permutation(len(xy))
        assert _triangle_set(tinbuild.triangulate(xy[order])) == _triangle_set(tin)


def _triangle_set(tin) -> set:
    return {tuple(sorted(map(tuple, tri))) for tri in tin.points[tin.triangles][:, :, :2].tolist()}


def test_cocircular_points_give_the_same_tin_in_every_run(rng):
    # integer points: many exactly cocircular quadruples. The sweep kept whichever diagonal it
    # made first, so the order of the points, one or two threads, the flip mode, or a subset
    # (a tile) gave other diagonals: not the same TIN, not the same DEM
    g = np.stack(np.meshgrid(np.arange(150.0), np.arange(150.0)), axis=-1).reshape(-1, 2)
    xy = g[rng.random(len(g)) < 0.4] + [3e5, 6e6]
    one = tinbuild.triangulate(xy, threads=1)
    assert one.stats.tie_flips > 0
    runs = [tinbuild.triangulate(xy[::-1].copy(), threads=2),
            tinbuild.triangulate(xy, legalize="after", join_runs=False, threads=1)]  # fmt: skip
    for tin in runs:
        tin.verify()
        assert tin.stats.threads in (1, 2) and _triangle_set(tin) == _triangle_set(one)
    # a window of the points: the triangles well inside it are the whole run's
    part = tinbuild.triangulate(xy[(xy[:, 0] >= 3e5 + 40) & (xy[:, 0] <= 3e5 + 110)])
    inside = {t for t in _triangle_set(part) if all(3e5 + 55 < v[0] < 3e5 + 95 for v in t)}
    assert len(inside) > 1000 and inside <= _triangle_set(one)


# --- the flip -------------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(coord, coord), min_size=4, max_size=4, unique=True))
def test_a_flip_never_leaves_an_illegal_edge_behind(quad):
    """Two triangles on a convex quadrilateral: after the flip test (and flip), the diagonal
    is legal, checked in rational arithmetic."""
    from tinbuild.kernels.flips import flip
    from tinbuild.kernels.predicates import flip_s

    a, b, c, d = quad
    if orient_q(a, b, c) <= 0 or orient_q(b, a, d) <= 0:
        return
    if orient_q(c, a, d) <= 0 or orient_q(d, b, c) <= 0:  # not strictly convex: no flip
        return
    x = np.array([a[0], b[0], c[0], d[0]])
    y = np.array([a[1], b[1], c[1], d[1]])
    # side 0 of both triangles is the diagonal a-b; the outer sides are hull sides
    tv = np.array([[0, 1, 2], [1, 0, 3]], np.int32)
    nb = np.array([[1, -1, -1], [0, -1, -1]], np.int32)
    hull = np.array([0, 0, 0, 1], np.int32)  # the triangle of the hull side from each vertex
    mark = np.array([1, 2, 3, 1, 4, 5], np.uint8)  # (a side's mark moves with it)
    if flip_s(x[0], y[0], x[1], y[1], x[2], y[2], x[3], y[3]) < 0:
        flip(tv, nb, hull, mark, 0, 0, 1, 0)
        # t0 = (c, a, d), t1 = (d, b, c): the diagonal d-c between them
        assert tv.tolist() == [[2, 0, 3], [3, 1, 2]] and nb.tolist() == [[-1, -1, 1], [-1, -1, 0]]
        assert hull.tolist() == [0, 1, 0, 1]  # a -> d now in t0, b -> c in t1
        assert mark.tolist() == [3, 4, 0, 5, 2, 0]
    t0, t1 = tv[0], tv[1]
    pts = [a, b, c, d]
    assert orient_q(*[pts[i] for i in t0]) > 0 and orient_q(*[pts[i] for i in t1]) > 0
    apex = [v for v in t1 if v not in t0][0]
    assert incircle_q(*[pts[i] for i in t0], pts[apex]) <= 0


# --- statistics -----------------------------------------------------------------------------


def test_average_hull_comparisons_at_most_four_on_uniform_points(rng):
    tin = tinbuild.triangulate(rng.random((50_000, 2)))
    s = tin.stats
    assert s.comparisons_avg <= 4.0
    assert s.comparisons_min >= 2
    # the points after the first hull(s) are counted (one first hull per half sweep or strip)
    assert s.points - 10 * s.strips <= s.comparisons_total / s.comparisons_avg <= s.points
    assert s.flips > 0 and s.flip_tests >= s.flips


def test_both_flip_orders_give_the_same_triangulation_on_unique_input(rng):
    xy = rng.random((3000, 2))
    a = tinbuild.triangulate(xy, legalize="incremental")
    b = tinbuild.triangulate(xy, legalize="after")
    assert {tuple(sorted(t)) for t in a.triangles} == {tuple(sorted(t)) for t in b.triangles}
    assert a.stats.seconds_flips == 0 and b.stats.legalize == "after"


def test_tables_are_consistent(rng):
    tin = tinbuild.triangulate(rng.random((500, 3)))
    et, tt, tv = tin.edge_table, tin.triangle_table, tin.triangles
    for t in range(len(tt)):
        for k in range(3):
            e = tt[t, k]
            p, q = tv[t, k], tv[t, (k + 1) % 3]
            assert (et[e, 2] == t and (et[e, 0], et[e, 1]) == (p, q)) or (
                et[e, 3] == t and (et[e, 0], et[e, 1]) == (q, p)
            )
            nb = tin.neighbors[t, k]
            assert nb == (et[e, 3] if et[e, 2] == t else et[e, 2])
    h = tin.hull_table
    assert np.all(h[:, 2] == np.roll(h[:, 1], -1))
    assert np.all(et[h[:, 0], 3] == -1)


# --- duplicates and z -----------------------------------------------------------------------


@pytest.mark.parametrize(
    "rule,expected", [("first", 1.0), ("last", 3.0), ("min", 0.5), ("max", 3.0), ("mean", 1.5)]
)
def test_duplicate_z_rules(rule, expected):
    pts = [[0, 0, 9], [5, 5, 1.0], [5, 0, 7], [5, 5, 0.5], [0, 5, 2], [5, 5, 3.0]]
    tin = tinbuild.triangulate(pts, duplicates=rule)
    assert tin.n_duplicates == 2
    j = tin.point_of_input[1]
    assert tin.points[j, 2] == expected
    assert tin.input_index[j] == 1
    assert tin.point_of_input[3] == tin.point_of_input[5] == j


def test_duplicates_error_names_the_rows():
    with pytest.raises(DuplicatePointError, match=r"rows 1 and 3 have the same x, y \(1.0, 1.0\)"):
        tinbuild.triangulate([[0, 0], [1, 1], [1, 0], [1, 1]], duplicates="error")


def test_tolerance_merges_close_points_into_the_earliest():
    pts = np.array(
        [[0, 0, 1], [10, 0, 2], [0, 10, 3], [10.0005, 0, 4], [10, 10, 5], [10.0009, 0.0003, 6]]
    )
    tin = tinbuild.triangulate(pts, tolerance=0.001, duplicates="max")
    assert tin.stats.points == 4 and tin.n_duplicates == 2
    j = tin.point_of_input[1]
    assert tin.point_of_input[3] == tin.point_of_input[5] == j
    np.testing.assert_array_equal(tin.points[j], [10, 0, 6])
    tin.verify()


def test_tolerance_merge_on_large_coordinates(rng):
    xy = rng.random((2000, 2)) * 1000 + [500000, 4000000]
    near = xy[:200] + rng.uniform(-1e-4, 1e-4, (200, 2))
    tin = tinbuild.triangulate(np.vstack((xy, near)), tolerance=1e-3)
    assert tin.stats.points == 2000
    tin.verify()


def test_tiny_tolerance_no_longer_puts_every_point_in_one_cell(rng):
    # (x - x0) / 1e-300 overflowed to inf, every point got the same cell and the merge
    # compared every pair: 400,000 points took 280 s. Cells are now at least 2**-52 of the
    # extent, and a tolerance that small merges exact duplicates only.
    from tinbuild.kernels.sort import tolerance_cells

    xy = rng.random((5000, 2)) * 1000 + [500000, 4000000]
    cx, cy = tolerance_cells(xy[:, 0], xy[:, 1], 1e-300)
    assert len(set(zip(cx.tolist(), cy.tolist(), strict=True))) == 5000
    pts = np.vstack((xy, xy[:100]))
    tin = tinbuild.triangulate(pts, tolerance=1e-300)
    assert tin.stats.points == 5000 and tin.n_duplicates == 100
    np.testing.assert_array_equal(tin.point_of_input[5000:], tin.point_of_input[:100])


def test_tolerance_whose_square_underflows_does_not_merge_farther_points():
    # 1e-170 squared underflows to 0, and so did the squared distance 1.5e-170 of the first two
    # points (in neighbouring cells): 0 <= 0 merged them although they are 1.5 times as far apart
    pts = np.array(
        [[0, 0], [1.5e-170, 0], [0, 1e-160], [1e-160, 1e-160], [1e-160, 1e-160 + 5e-171]]
    )
    tin = tinbuild.triangulate(pts, tolerance=1e-170)
    assert tin.stats.points == 4 and tin.n_duplicates == 1
    assert tin.point_of_input[4] == tin.point_of_input[3]  # 5e-171 apart: merged
    assert tin.point_of_input[1] != tin.point_of_input[0]
    tin.verify()


def test_z_is_carried_and_nan_without_z():
    tin = tinbuild.triangulate([[0, 0, 1.5], [1, 0, 2.5], [0, 1, 3.5]])
    assert tin.has_z and sorted(tin.points[:, 2]) == [1.5, 2.5, 3.5]
    tin2 = tinbuild.triangulate([[0, 0], [1, 0], [0, 1]])
    assert not tin2.has_z and np.isnan(tin2.points[:, 2]).all()


def test_negative_zero_is_the_same_coordinate_as_zero():
    tin = tinbuild.triangulate([[-0.0, 5.0], [0.0, 3.0], [1.0, 4.0], [0.0, 5.0]])
    assert tin.stats.points == 3 and tin.n_duplicates == 1
    tin.verify()


# --- bad input ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "points,error,message",
    [
        ([[0, 0], [1, 1]], DegenerateInputError, "at least 3 points"),
        (
            [[0, 0], [1, 1], [0, 0], [1, 1]],
            DegenerateInputError,
            "3 distinct points to triangulate, got 2",
        ),
        ([[0, 0], [1, 1], [2, 2], [3, 3]], DegenerateInputError, "collinear"),
        ([[0, 0], [1, np.nan], [2, 0]], InputError, "y of point 1 is nan"),
        ([[0, 0], [np.inf, 1], [2, 0]], InputError, "x of point 1 is inf"),
        ([[0, 0, 1], [1, 1, np.nan], [2, 0, 1]], InputError, "z of point 1"),
        ([0, 1, 2], InputError, "shape"),
        ([[0, 0, 0, 0]] * 3, InputError, "shape"),
        ([["a", "b"]] * 3, InputError, "array of numbers"),
    ],
)
def test_bad_input_raises_a_typed_error(points, error, message):
    with pytest.raises(error, match=message):
        tinbuild.triangulate(points)


@pytest.mark.parametrize(
    "points,message",
    [
        # differences overflow: 1e308 - (-1e308) is inf
        ([[1e308, 0], [-1e308, 0], [0, 1e308], [1, 1]], r"x of point 0 = 1e\+308 is beyond"),
        # the differences are finite, their products (the areas) are not
        ([[0, 0], [1e200, 0], [0, 1e200]], r"x of point 1 = 1e\+200 is beyond"),
        ([[0, 0, 1], [1, 0, 2], [0, -1.5e150, 3]], r"y of point 2 = -1.5e\+150 is beyond"),
    ],
)
def test_coordinates_near_1e308_are_refused_naming_the_limit(points, message):
    # they were accepted: the kernels scale by a power of two and triangulate them, but the
    # areas, edge lengths and slopes of the result were inf, with numpy's overflow warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(InputError, match=message + r".*largest coordinate tinbuild accepts, "
                           r"1e\+150 in absolute value"):  # fmt: skip
            tinbuild.triangulate(points)


def test_coordinates_at_the_limit_give_finite_attributes():
    from tinbuild.attributes import triangle_attributes

    m = tinbuild.tin.MAX_COORDINATE
    xy = np.array([[-m, -m, 0.0], [m, -m, 1.0], [m, m, 2.0], [-m, m, 3.0], [0.0, 0.0, 4.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tin = tinbuild.triangulate(xy)
        tin.verify()
        attrs = triangle_attributes(tin.points, tin.triangles)
    assert all(np.isfinite(v).all() for v in attrs.values())
    assert attrs["area_2d"].sum() == 4 * m * m


def test_bad_options_raise():
    pts = [[0, 0], [1, 0], [0, 1]]
    with pytest.raises(InputError, match="duplicate rule"):
        tinbuild.triangulate(pts, duplicates="median")
    with pytest.raises(InputError, match="tolerance"):
        tinbuild.triangulate(pts, tolerance=-1)
    with pytest.raises(InputError, match="legalize"):
        tinbuild.triangulate(pts, legalize="never")
    with pytest.raises(InputError, match="threads"):
        tinbuild.triangulate(pts, threads=3)


def test_uniformly_tiny_coordinates_are_exact():
    # hypothesis found orient2d underflowing on points 3.9e-163 apart; the Python layer scales
    # such data by an exact power of two before the kernels
    xy = load_found("uniformly_tiny_1e-163.csv")
    tin = tinbuild.triangulate(xy)
    check_tin(tin, xy)
    assert tin.stats.triangles == 2


def test_subnormal_next_to_one_is_refused_not_triangulated_wrongly():
    # hypothesis found these: the products of differences underflow, and an unchecked sweep
    # returned a non-convex hull or failed
    xy = load_found("subnormal_next_to_one.csv")
    with pytest.raises(InputError, match="x of point 2 = 2.22507385852[0-9]*e-313 is too small"):
        tinbuild.triangulate(xy)


def assert_exactly_delaunay(tin):
    """Independent of the kernels: every triangle CCW, every internal edge locally Delaunay
    and every point on the left of (or on) every hull edge, in rational arithmetic."""
    xy = tin.points[:, :2]
    for t in tin.triangles:
        assert orient_q(*xy[t]) > 0
    nb = tin.neighbors
    for t, tri in enumerate(tin.triangles):
        for k in range(3):
            o = nb[t, k]
            if o < 0:
                continue
            apex = [v for v in tin.triangles[o] if v not in (tri[k], tri[(k + 1) % 3])][0]
            assert incircle_q(*xy[tri], xy[apex]) <= 0
    for _, a, b in tin.hull_table:
        assert all(orient_q(xy[a], xy[b], p) >= 0 for p in xy)


def test_all_subnormal_coordinates_no_longer_fail_the_sweep_with_status_3():
    # hypothesis found these: the largest |coordinate| is itself subnormal, the power of two
    # that scales the data (2**1046 here) overflowed to inf, and the sweep ran on inf - inf
    # (status 3, "please report"). Now the scale is capped at 2**1022 and they are exact.
    xy = load_found("subnormal_largest_coordinate.csv")
    tin = tinbuild.triangulate(xy)
    check_tin(tin, xy)
    assert_exactly_delaunay(tin)
    assert tin.stats.triangles == triangle_count(np.ldexp(xy, 1040))[0]  # scaled exactly
    # the linear surface is defined there too, and a query far outside is NaN, not inf
    ztin = tinbuild.triangulate(np.column_stack((xy, [1.0, 2.0, 3.0, 4.0])))
    assert ztin.interpolate(xy).tolist() == [1.0, 2.0, 3.0, 4.0]
    assert np.isnan(ztin.interpolate([[1.0, 1.0], [-1e300, 0.0]])).all()


subnormal = st.integers(-(2**20), 2**20).map(lambda i: float(np.ldexp(float(i), -1074)))
mixed_coord = st.one_of(
    subnormal,
    st.just(0.0),
    st.floats(min_value=-1e-290, max_value=1e-290, allow_subnormal=True),
    st.floats(min_value=-1e3, max_value=1e3, allow_subnormal=True),
)


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.tuples(subnormal, subnormal), min_size=3, max_size=25),
    st.lists(st.tuples(mixed_coord, mixed_coord), max_size=4),
)
def test_property_subnormals_mixed_with_ordinary_values_are_exact_or_refused(base, extra):
    xy = np.array(base + extra, dtype=float).reshape(-1, 2)
    if outside_exact_range(xy):
        with pytest.raises(InputError, match="too small next to the largest coordinate"):
            tinbuild.triangulate(xy)
        return
    if not distinct_not_collinear(xy):
        with pytest.raises(DegenerateInputError):
            tinbuild.triangulate(xy)
        return
    # Triangle on the same points scaled (exactly, by a power of two) into the normal range
    e = np.frexp(np.abs(xy).max())[1]
    count = triangle_count(np.ldexp(xy, -e))[0]
    for threads in (1, 2):
        tin = tinbuild.triangulate(xy, threads=threads)
        check_tin(tin, xy)
        assert_exactly_delaunay(tin)
        assert tin.stats.triangles == count


def test_errors_are_value_errors():
    assert issubclass(DegenerateInputError, ValueError)


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 3000), st.integers(1, 50), st.integers(0, 2**32 - 1))
def test_scanline_order_is_x_then_y_then_input_order(n, levels, seed):
    from tinbuild.kernels.sort import scanline_order

    r = np.random.default_rng(seed)
    x = r.integers(-levels, levels, n).astype(float) * 0.5 + 0.0  # many ties in x
    y = r.integers(-levels, levels, n).astype(float)
    np.testing.assert_array_equal(scanline_order(x, y), np.lexsort((np.arange(n), y, x)))


def test_scanline_order_by_buckets_is_x_then_y_then_input_order(rng):
    """From BUCKET_MIN points the sort deals x into buckets first: the same order as lexsort on
    uniform, rounded (ties), tiny, huge-range, skewed (one bucket holds most points) and
    constant x."""
    from tinbuild.kernels.sort import BUCKET_MIN, scanline_order

    n = BUCKET_MIN + 1000
    xs = (
        rng.random(n),
        np.round(rng.random(n) * 50),
        rng.normal(size=n) * 1e-300,
        np.concatenate([np.zeros(n // 2), rng.random(n // 2 - 1) * 1e-10, [1e150]]),
        rng.lognormal(size=n, sigma=5) - 2,
        np.full(n, 3.0),
    )
    for x in xs:
        x = x + 0.0
        y = np.round(rng.random(n) * 100) + 0.0
        np.testing.assert_array_equal(scanline_order(x, y), np.lexsort((np.arange(n), y, x)))


def test_two_halves_when_both_tangents_touch_one_hull_at_a_single_vertex():
    # spade fuzz_05 split after x = 0: both common tangents touch the left hull at (-20, 10),
    # so the whole left hull faces the right one; the first zipper stopped at once there
    xy = load_case("spade/bulk_load_fuzz_05.csv")
    tin = tinbuild.triangulate(xy, threads=2)
    assert tin.stats.threads == 2
    check_tin(tin, xy)
    assert tin.stats.triangles == 12


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("offset", [0.0, 5e6, 1e10])
def test_vertical_runs_of_an_exact_grid_are_joined_at_once(threads, offset):
    """Each grid column after the first two is one vertical run, zipped to the hull: a few
    flips a point instead of O(column length) (156 a point on a 316 x 316 grid before)."""
    gx, gy = np.meshgrid(np.arange(40.0), np.arange(30.0))
    xy = np.column_stack((gx.ravel(), gy.ravel())) + offset
    tin = tinbuild.triangulate(xy, threads=threads)
    check_tin(tin, xy)
    assert tin.stats.triangles == triangle_count(xy)[0]
    s = tin.stats
    assert s.vertical_runs >= 36 and s.run_points == 30 * s.vertical_runs
    assert s.flips / s.points < 2.0
    assert s.comparisons_min >= 2  # run points are left out of the per-point statistics


@settings(max_examples=40, deadline=None)
@given(st.integers(3, 12), st.integers(3, 15), st.integers(0, 40), st.integers(0, 2**32 - 1))
def test_property_columns_mixed_with_scattered_points(ncols, nrows, extra, seed):
    """Vertical runs of uneven length, with scattered points between and beside them."""
    r = np.random.default_rng(seed)
    cols = []
    for c in range(ncols):
        ys = np.unique(r.integers(0, 3 * nrows, size=nrows)).astype(float)
        cols.append(np.column_stack((np.full(len(ys), float(c)), ys)))
    pts = np.vstack(cols + [r.uniform(-1, ncols, size=(extra, 2)) * [1, 3 * nrows / ncols]])
    run_property(pts)


def test_public_api_names_resolve_lazily():
    import subprocess
    import sys

    code = (
        "import sys, tinbuild; assert 'numba' not in sys.modules; "
        "[getattr(tinbuild, n) for n in tinbuild.__all__]; print('ok')"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.stdout.strip() == "ok", out.stderr


def test_join_runs_false_is_the_papers_point_by_point_sweep():
    gx, gy = np.meshgrid(np.arange(25.0), np.arange(20.0))
    xy = np.column_stack((gx.ravel(), gy.ravel()))
    paper = tinbuild.triangulate(xy, threads=1, join_runs=False)
    runs = tinbuild.triangulate(xy, threads=1)
    check_tin(paper, xy)
    assert paper.stats.vertical_runs == 0 and runs.stats.vertical_runs > 0
    assert paper.stats.flips > 5 * runs.stats.flips  # the fans undone flip by flip
    assert paper.stats.triangles == runs.stats.triangles == triangle_count(xy)[0]
    # every point after the first hull is joined on its own and counted
    assert paper.stats.comparisons_total / paper.stats.comparisons_avg == pytest.approx(
        paper.stats.points - 21, abs=1
    )


# --- strips (kernels/strips.py) ------------------------------------------------------------


def strips_everywhere(mp):
    """Strips on small inputs too: about one strip per 1.5 point spacings of front."""
    import tinbuild.tin as tt

    mp.setattr(tt, "STRIPS_MIN_POINTS", 3)
    mp.setattr(tt, "STRIP_FRONT", 1.5)
    mp.setattr(tt, "STRIP_MIN_SIZE", 3)


def triangle_set(tin):
    return {tuple(sorted(t)) for t in tin.input_index[tin.triangles].tolist()}


@pytest.mark.parametrize("case", CASES, ids=[c["csv_file"] for c in CASES])
def test_strips_on_the_robustness_cases_match_triangle(case, monkeypatch):
    strips_everywhere(monkeypatch)
    for shift in (0.0, 5e6):
        xy = load_case(case["csv_file"]) + shift
        if not distinct_not_collinear(xy):
            continue  # the shift collapsed the case (test_robustness_case_scaled_and_shifted)
        count = triangle_count(xy)[0]
        for threads in (1, 2):
            tin = tinbuild.triangulate(xy, threads=threads)
            check_tin(tin, xy)
            assert tin.stats.triangles == count


@pytest.mark.parametrize("kind", ["unit", "utm", "scaled1e10"])
def test_strips_give_the_triangle_set_of_the_papers_sweep_and_of_triangle(kind, rng):
    """Points in general position have one Delaunay triangulation: the strips (the default
    from 20,000 points) must give exactly the triangles of the single point-by-point sweep
    and of Shewchuk's Triangle."""
    xy = rng.random((60_000, 2))
    xy = {"unit": xy, "utm": xy * 1000 + [500000, 4000000], "scaled1e10": xy * 1e10}[kind]
    ref = tinbuild.triangulate(xy, threads=1, join_runs=False)
    assert ref.stats.strips == 1
    theirs = {tuple(sorted(t)) for t in shewchuk.triangulate({"vertices": xy})["triangles"]}
    assert triangle_set(ref) == theirs
    for threads in (1, 2):
        tin = tinbuild.triangulate(xy, threads=threads)
        assert tin.stats.strips >= 20 and tin.stats.threads == threads
        check_tin(tin, xy)
        assert triangle_set(tin) == theirs
        assert tin.stats.flips < 0.5 * ref.stats.flips  # why the strips exist


def test_strips_follow_the_bounding_box_of_long_narrow_sets(rng):
    """A strip is about 10 point spacings wide whatever the set's shape: a north-south
    corridor gets few strips (their seams are long), an east-west one many."""
    xy = rng.random((40_000, 2))
    for scale, strips in (([100.0, 10_000.0], 2), ([10_000.0, 100.0], 200)):
        tin = tinbuild.triangulate(xy * scale, threads=1)
        assert tin.stats.strips == strips
        theirs = shewchuk.triangulate({"vertices": xy * scale})["triangles"]
        assert triangle_set(tin) == {tuple(sorted(t)) for t in theirs}


def test_strips_on_exact_and_jittered_grids_match_the_single_sweep(rng):
    gx, gy = np.meshgrid(np.arange(180.0), np.arange(150.0))
    grid = np.column_stack((gx.ravel(), gy.ravel()))
    for xy in (grid, grid + rng.uniform(-0.3, 0.3, grid.shape), grid * 1e-3 + 5e6):
        one = tinbuild.triangulate(xy, threads=1, join_runs=False)
        for threads in (1, 2):
            tin = tinbuild.triangulate(xy, threads=threads)
            assert tin.stats.strips > 1
            check_tin(tin, xy)
            assert triangle_set(tin) == triangle_set(one)  # ties broken the same way


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(coord, coord), min_size=3, max_size=150),
    offsets,
    st.integers(0, 3),
)
def test_property_strips_on_random_and_rounded_sets(pts, offset, digits):
    xy = np.round(np.array(pts, dtype=float), digits) + offset
    with pytest.MonkeyPatch.context() as mp:
        strips_everywhere(mp)
        run_property(xy)


def test_strip_order_is_the_stable_order_of_y_descending(rng):
    """kernels.strips.strip_order replaces np.argsort(-y, kind="stable"): the same order, ties
    of y (rounded data, a line of equal y) in point order."""
    from tinbuild.kernels.strips import strip_order

    sets = (
        rng.random((3000, 3)),
        np.round(rng.normal(size=(3000, 2)) * 5),
        np.column_stack((rng.random(500), np.zeros(500))),
    )
    for xy in sets:
        xy = np.ascontiguousarray(xy + 0.0)
        for a, b in ((0, len(xy)), (7, 400)):
            expected = np.argsort(-xy[a:b, 1], kind="stable")
            np.testing.assert_array_equal(strip_order(xy, a, b), expected)


def test_mark_ties_flags_every_exactly_cocircular_edge():
    """break_ties tests only the edges mark_ties flags: every interior edge whose quadrilateral
    is exactly cocircular must be among them (checked with rational arithmetic)."""
    from tinbuild.kernels.ties import mark_ties

    gx, gy = np.meshgrid(np.arange(12.0), np.arange(9.0))
    grid = np.column_stack((gx.ravel(), gy.ravel()))
    for xy in (grid, grid * 0.1 + [500000.0, 4000000.0]):
        tin = tinbuild.triangulate(xy, threads=1)
        tv, nb = tin.triangles, tin.neighbors
        cand = np.full(3 * tv.shape[0], 7, np.uint8)
        mark_ties(tin.points, tv, nb, 0, tv.shape[0], cand)
        cand = cand.reshape(-1, 3)
        p = tin.points[:, :2].tolist()
        cocircular = 0
        for t in range(tv.shape[0]):
            for k in range(3):
                u = nb[t, k]
                if u < t:
                    assert cand[t, k] == 0  # hull sides, and edges flagged from u
                    continue
                j = list(nb[u]).index(t)
                a, b, c, d = tv[t, k], tv[t, (k + 1) % 3], tv[t, (k + 2) % 3], tv[u, (j + 2) % 3]
                if incircle_q(p[a], p[b], p[c], p[d]) == 0:
                    cocircular += 1
                    assert cand[t, k] == 2
        assert cocircular > 50  # every square of the grid is cocircular
        assert set(np.unique(cand).tolist()) <= {0, 2}


def test_ties_broken_the_same_with_two_threads_scanning(rng):
    """The tie scan runs on two threads from 60,000 edges: the same tables as with one."""
    gx, gy = np.meshgrid(np.arange(160.0), np.arange(150.0))
    grid = np.column_stack((gx.ravel(), gy.ravel()))
    one = tinbuild.triangulate(grid, threads=1)
    two = tinbuild.triangulate(grid, threads=2)
    assert one.stats.tie_flips > 1000
    check_tin(two, grid)
    assert triangle_set(one) == triangle_set(two)


@pytest.mark.parametrize("threads", [1, 2])
def test_strip_tie_flags_give_the_tables_of_a_full_scan(threads, monkeypatch, rng):
    """With the strips the tie candidates come from each strip's own scan and the joins' flip
    marks; the tables must be those of a full scan of the finished TIN, edge for edge."""
    import tinbuild.tin as tin_module

    gx, gy = np.meshgrid(np.arange(200.0), np.arange(130.0))
    grid = np.column_stack((gx.ravel(), gy.ravel()))
    rounded = np.round(rng.random((60_000, 2)) * 400) / 3  # many cocircular quadrilaterals
    full = tin_module._break_ties
    for xy in (grid, grid * 0.25 + [500000.0, 4000000.0], rounded):
        tin = tinbuild.triangulate(xy, threads=threads)
        assert tin.stats.strips > 1 and tin.stats.tie_flips > 100
        with monkeypatch.context() as mp:
            mp.setattr(tin_module, "_break_ties", lambda *a: full(*a[:4]))  # no flags given
            ref = tinbuild.triangulate(xy, threads=threads)
        assert ref.stats.tie_flips == tin.stats.tie_flips
        for name in ("edge_table", "triangle_table", "triangles", "hull_table"):
            np.testing.assert_array_equal(getattr(tin, name), getattr(ref, name))
