"""Per-triangle attributes against hand-computed planes and independent computations."""

import math
import warnings
from fractions import Fraction

import numpy as np
import pytest
import shapely

from tinbuild.attributes import (
    ATTRIBUTE_NAMES,
    TABLE_COLUMNS,
    attribute_table,
    triangle_attributes,
)
from tinbuild.errors import InputError
from tinbuild.kernels.raster import canonical_triangles


def make_tin(xy):
    """(points as given, CCW triangles, neighbours) of the Delaunay TIN of xy.

    Uses tinbuild.triangulate when it exists (its points are reordered, so the points it
    returns are used), scipy otherwise.
    """
    xy = np.asarray(xy, dtype=np.float64)
    try:
        from tinbuild import triangulate
    except (ImportError, AttributeError):
        triangulate = None
    if triangulate is not None:
        tin = triangulate(np.column_stack([xy[:, :2], np.zeros(len(xy))]))
        return tin.points[:, :2].copy(), tin.triangles, tin.neighbors
    from scipy.spatial import Delaunay

    d = Delaunay(xy[:, :2])
    tri = d.simplices.copy()
    nbr = d.neighbors.copy()
    a, b, c = (xy[tri[:, i]] for i in range(3))
    cw = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]) < 0
    tri[cw] = tri[cw][:, [0, 2, 1]]
    nbr[cw] = nbr[cw][:, [0, 2, 1]]
    # scipy: neighbour k is opposite vertex k; ours: across side k -> k+1, opposite k+2.
    return xy[:, :2].copy(), tri.astype(np.int32), nbr[:, [2, 0, 1]].astype(np.int32)


def plane_points(a, b, c, n=200, seed=0, offset=(0.0, 0.0)):
    rng = np.random.default_rng(seed)
    xy = rng.random((n, 2)) * 100.0
    xy, tri, nbr = make_tin(xy)
    xy = xy + np.asarray(offset)
    z = a * xy[:, 0] + b * xy[:, 1] + c
    return np.column_stack([xy, z]), tri, nbr


def test_column_names_and_order():
    assert ATTRIBUTE_NAMES == (
        "z_min",
        "z_max",
        "z_mean",
        "area_2d",
        "area_3d",
        "slope_deg",
        "slope_pct",
        "aspect",
        "max_edge",
    )
    assert all(len(name) <= 10 for name in TABLE_COLUMNS)
    pts, tri, _ = plane_points(0.1, 0.2, 3.0, n=30)
    attrs = triangle_attributes(pts, tri)
    assert tuple(attrs) == ATTRIBUTE_NAMES
    for values in attrs.values():
        assert values.dtype == np.float64 and values.shape == (len(tri),)


@pytest.mark.parametrize(
    ("a", "b", "aspect"),
    [
        (-1.0, 0.0, 90.0),  # z falls towards +x: east
        (1.0, 0.0, 270.0),  # falls towards west
        (0.0, 1.0, 180.0),  # z grows northwards: falls to the south
        (0.0, -1.0, 0.0),  # falls to the north
    ],
)
def test_axis_planes_exact(a, b, aspect):
    pts, tri, _ = plane_points(a, b, 5.0)
    attrs = triangle_attributes(pts, tri)
    np.testing.assert_allclose(attrs["aspect"], aspect, rtol=0, atol=1e-9)
    # slope 1: 45 degrees, 100 %
    np.testing.assert_allclose(attrs["slope_deg"], 45.0, rtol=1e-12)
    np.testing.assert_allclose(attrs["slope_pct"], 100.0, rtol=1e-12)
    assert np.all((attrs["aspect"] >= 0.0) & (attrs["aspect"] < 360.0))


def test_single_triangle_falling_east_is_exactly_90():
    pts = np.array([[0.0, 0.0, 10.0], [2.0, 0.0, 8.0], [0.0, 2.0, 10.0]])
    attrs = triangle_attributes(pts, np.array([[0, 1, 2]]))
    assert attrs["aspect"][0] == 90.0
    assert attrs["slope_pct"][0] == 100.0
    assert attrs["slope_deg"][0] == 45.0
    assert attrs["area_2d"][0] == 2.0
    assert attrs["area_3d"][0] == pytest.approx(2.0 * math.sqrt(2.0), rel=1e-15)
    assert attrs["max_edge"][0] == pytest.approx(math.sqrt(8.0), rel=1e-15)


@pytest.mark.parametrize(
    ("a", "b"),
    [(-0.3, -0.4), (0.25, -2.0), (3.0, 1.5), (-0.01, 0.02), (1e-4, 0.0)],
)
def test_general_plane(a, b):
    pts, tri, _ = plane_points(a, b, -12.0, offset=(500_000.0, 5_400_000.0))
    attrs = triangle_attributes(pts, tri)
    grad = math.hypot(a, b)
    # steepest descent is along (-a, -b); compass bearing: atan2(east, north)
    expected_aspect = math.degrees(math.atan2(-a, -b)) % 360.0
    np.testing.assert_allclose(attrs["aspect"], expected_aspect, rtol=0, atol=1e-6)
    np.testing.assert_allclose(attrs["slope_pct"], 100.0 * grad, rtol=1e-7)
    np.testing.assert_allclose(attrs["slope_deg"], math.degrees(math.atan(grad)), rtol=1e-7)
    # area_3d of a plane facet is area_2d * sqrt(1 + |grad|^2)
    np.testing.assert_allclose(
        attrs["area_3d"], attrs["area_2d"] * math.hypot(1.0, grad), rtol=1e-7
    )


def test_northeast_plane_hand_computed():
    # z = -x - y falls towards north-east, gradient length sqrt(2)
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, -1.0], [0.0, 1.0, -1.0]])
    attrs = triangle_attributes(pts, np.array([[0, 1, 2]]))
    assert attrs["aspect"][0] == pytest.approx(45.0, abs=1e-12)
    assert attrs["slope_pct"][0] == pytest.approx(100.0 * math.sqrt(2.0), rel=1e-15)
    assert attrs["slope_deg"][0] == pytest.approx(math.degrees(math.atan(math.sqrt(2.0))))


def test_clockwise_triangle_gives_the_same_attributes():
    pts = np.array([[0.0, 0.0, 1.0], [3.0, 0.5, 2.0], [1.0, 2.0, -1.0]])
    ccw = triangle_attributes(pts, np.array([[0, 1, 2]]))
    cw = triangle_attributes(pts, np.array([[0, 2, 1]]))
    for name in ATTRIBUTE_NAMES:
        assert cw[name][0] == pytest.approx(ccw[name][0], rel=1e-14), name


def test_flat_triangles_have_aspect_minus_one():
    pts, tri, _ = plane_points(0.0, 0.0, 42.5, n=50)
    attrs = triangle_attributes(pts, tri)
    assert np.all(attrs["aspect"] == -1.0)
    assert np.all(attrs["slope_deg"] == 0.0)
    assert np.all(attrs["slope_pct"] == 0.0)
    np.testing.assert_array_equal(attrs["area_3d"], attrs["area_2d"])
    assert np.all(attrs["z_min"] == 42.5) and np.all(attrs["z_max"] == 42.5)


def test_mixed_flat_and_sloped():
    pts = np.array(
        [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0], [1.0, 1.0, 2.0]], dtype=np.float64
    )
    attrs = triangle_attributes(pts, np.array([[0, 1, 2], [1, 3, 2]]))
    assert attrs["aspect"][0] == -1.0
    assert attrs["aspect"][1] != -1.0
    # the second triangle rises towards (1, 1): falls towards south-west
    assert attrs["aspect"][1] == pytest.approx(225.0)


def test_areas_against_shapely_and_heron():
    rng = np.random.default_rng(7)
    xy = rng.random((300, 2)) * 50.0 + [300_000.0, 6_000_000.0]
    xy, tri, _ = make_tin(xy)
    z = rng.normal(100.0, 5.0, len(xy))
    pts = np.column_stack([xy, z])
    attrs = triangle_attributes(pts, tri)

    rings = pts[tri][:, :, :2] - [300_000.0, 6_000_000.0]
    polys = shapely.polygons(np.concatenate([rings, rings[:, :1]], axis=1))
    np.testing.assert_allclose(attrs["area_2d"], shapely.area(polys), rtol=1e-9)

    p = pts[tri]
    la = np.linalg.norm(p[:, 1] - p[:, 0], axis=1)
    lb = np.linalg.norm(p[:, 2] - p[:, 1], axis=1)
    lc = np.linalg.norm(p[:, 0] - p[:, 2], axis=1)
    # Heron, in the numerically stable ordering (Kahan)
    s = np.sort(np.stack([la, lb, lc], axis=1), axis=1)[:, ::-1]
    a, b, c = s[:, 0], s[:, 1], s[:, 2]
    heron = 0.25 * np.sqrt((a + (b + c)) * (c - (a - b)) * (c + (a - b)) * (a + (b - c)))
    np.testing.assert_allclose(attrs["area_3d"], heron, rtol=1e-8)
    assert np.all(attrs["area_3d"] >= attrs["area_2d"])

    edges2d = np.stack(
        [np.linalg.norm(p[:, (k + 1) % 3, :2] - p[:, k, :2], axis=1) for k in range(3)], axis=1
    )
    np.testing.assert_allclose(attrs["max_edge"], edges2d.max(axis=1), rtol=1e-12)


def test_z_statistics():
    rng = np.random.default_rng(3)
    xy, tri, _ = make_tin(rng.random((100, 2)))
    z = rng.normal(0.0, 100.0, len(xy))
    attrs = triangle_attributes(np.column_stack([xy, z]), tri)
    zt = z[tri]
    for t in range(len(tri)):
        assert attrs["z_min"][t] == min(zt[t])
        assert attrs["z_max"][t] == max(zt[t])
        assert attrs["z_mean"][t] == pytest.approx(sum(zt[t]) / 3.0, rel=1e-14, abs=1e-12)


def test_no_z_gives_nan_for_z_attributes_only():
    xy = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 3.0]])
    attrs = triangle_attributes(xy, np.array([[0, 1, 2]]))
    assert attrs["area_2d"][0] == 6.0
    assert attrs["max_edge"][0] == 5.0
    for name in ("z_min", "z_max", "z_mean", "area_3d", "slope_deg", "slope_pct", "aspect"):
        assert np.isnan(attrs[name][0]), name


def test_vertical_facet_is_documented_limit():
    # collinear in 2D (never in a Delaunay TIN): slope 90 degrees, slope_pct inf
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 1.0], [2.0, 0.0, 0.0]])
    attrs = triangle_attributes(pts, np.array([[0, 1, 2]]))
    assert attrs["slope_deg"][0] == 90.0
    assert attrs["slope_pct"][0] == math.inf
    assert attrs["area_2d"][0] == 0.0


def test_attribute_table_columns_and_types():
    pts, tri, nbr = plane_points(-1.0, 0.0, 0.0, n=40)
    keep = np.ones(len(tri), dtype=bool)
    keep[::3] = False
    ids = np.flatnonzero(keep)
    nb = np.where(np.isin(nbr, ids), nbr, -1)[keep]
    table = attribute_table(pts, tri[keep], nb, ids)
    assert tuple(table) == TABLE_COLUMNS
    assert table["id"].dtype == np.int32
    np.testing.assert_array_equal(table["id"], ids)
    for k in range(3):
        assert table[f"nbr{k + 1}"].dtype == np.int32
        np.testing.assert_array_equal(table[f"nbr{k + 1}"], nb[:, k])
    np.testing.assert_allclose(table["aspect"], 90.0, atol=1e-9)
    assert all(len(v) == keep.sum() for v in table.values())


def test_bad_inputs():
    pts = np.zeros((3, 3))
    with pytest.raises(InputError, match="shape"):
        triangle_attributes(pts, np.array([0, 1, 2]))
    with pytest.raises(InputError, match="outside"):
        triangle_attributes(pts, np.array([[0, 1, 3]]))
    with pytest.raises(InputError, match="integer"):
        triangle_attributes(pts, np.array([[0.0, 1.0, 2.0]]))
    with pytest.raises(InputError, match="neighbors"):
        attribute_table(pts, np.array([[0, 1, 2]]), np.array([[-1, -1]]), np.array([0]))
    with pytest.raises(InputError, match="ids"):
        attribute_table(pts, np.array([[0, 1, 2]]), -np.ones((1, 3), int), np.array([0, 1]))


@pytest.mark.parametrize("a,b", [(3e288, -2e288), (-1e287, 4e288)])
def test_huge_z_attributes_without_numpy_overflow_warnings(a, b):
    # z ~ 1e300 on facets 1e10 wide: the products in the normal overflowed; numpy's raw
    # warnings reached the user and slope, aspect and area_3d were NaN
    rng = np.random.default_rng(4)
    xy, tri, _ = make_tin(rng.random((300, 2)) * 1e11)
    pts = np.column_stack([xy, a * xy[:, 0] + b * xy[:, 1]])
    assert np.abs(pts[:, 2]).max() > 1e299
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        attrs = triangle_attributes(pts, tri)
    for name in ("z_min", "z_max", "z_mean", "area_2d", "slope_deg", "slope_pct", "aspect"):
        assert np.isfinite(attrs[name]).all(), name
    g = math.hypot(a, b)
    np.testing.assert_allclose(attrs["slope_pct"], 100 * g, rtol=1e-9)
    np.testing.assert_allclose(attrs["slope_deg"], 90.0)
    np.testing.assert_allclose(attrs["aspect"], math.degrees(math.atan2(-a, -b)) % 360, atol=1e-9)
    # area_3d is area_2d * |grad z| ~ 1e308 here: inf exactly where that is beyond a double
    fits = attrs["area_2d"] < np.finfo(float).max / g
    assert fits.any() and (~fits).any()
    np.testing.assert_allclose(attrs["area_3d"][fits], attrs["area_2d"][fits] * g, rtol=1e-9)
    assert (attrs["area_3d"][~fits] == np.inf).all()
    # the mean sums the vertices in their canonical order (kernels.raster.canonical_vertices)
    z = pts[:, 2][canonical_triangles(pts, tri.astype(np.int32))]
    np.testing.assert_array_equal(attrs["z_mean"], (z[:, 0] + z[:, 1] + z[:, 2]) / 3.0)


def test_z_near_1e308_attributes_are_finite_or_inf_never_nan():
    # the differences z1 - z0 and the sum z0 + z1 + z2 overflow: the normals, slopes, aspects
    # and means were inf or NaN, with numpy's warnings
    rng = np.random.default_rng(8)
    xy, tri, _ = make_tin(rng.uniform(0, 100, (200, 2)))
    z = np.where(rng.random(len(xy)) < 0.5, -1.7e308, 1.7e308)
    z[::7] = 1.75e308
    pts = np.column_stack([xy, z])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        attrs = triangle_attributes(pts, tri)
    for name in ("z_min", "z_max", "z_mean", "area_2d", "slope_deg", "aspect", "max_edge"):
        assert np.isfinite(attrs[name]).all(), name
    zt = z[tri]
    exact = [float(sum(Fraction(v) for v in row) / 3) for row in zt]
    np.testing.assert_allclose(attrs["z_mean"], exact, rtol=1e-15)
    steep = zt.max(axis=1) != zt.min(axis=1)
    assert steep.any() and (~steep).any()
    np.testing.assert_allclose(attrs["slope_deg"][steep], 90.0)
    assert (attrs["slope_deg"][~steep] == 0).all() and (attrs["aspect"][~steep] == -1).all()
    # beyond the largest double, as documented: inf (the true values are above 1e308)
    for name in ("slope_pct", "area_3d"):
        v = attrs[name][steep]
        assert not np.isnan(v).any() and ((v == np.inf) | (v > 1e306)).all(), name
    np.testing.assert_array_equal(attrs["area_3d"][~steep], attrs["area_2d"][~steep])
