"""Boundary control: --concavity peeling from the outside, --max-edge (every triangle with a long
side), the automatic length, clipping."""

import math

import fiona
import numpy as np
import pytest
import shapely
from shapely.geometry import mapping

from conftest import float_side_lengths
from tinbuild.errors import InputError
from tinbuild.io.read.lines_in import read_clip_polygons
from tinbuild.trim import (
    AUTO_EDGE_FACTOR,
    TrimReport,
    auto_max_edge,
    clip_mask,
    concavity_mask,
    max_edge_mask,
    neighbors_after_trim,
    trim,
)

# --- helpers ---------------------------------------------------------------------------------


def make_tin(xy):
    """(points, CCW triangles, neighbours) of the Delaunay TIN of xy (2D).

    tinbuild.triangulate when it exists (it reorders the points: use the returned ones),
    scipy otherwise.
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

    d = Delaunay(xy)
    tri = d.simplices.copy()
    nbr = d.neighbors.copy()
    a, b, c = (xy[tri[:, i]] for i in range(3))
    cw = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]) < 0
    tri[cw] = tri[cw][:, [0, 2, 1]]
    nbr[cw] = nbr[cw][:, [0, 2, 1]]
    return xy.copy(), tri.astype(np.int32), nbr[:, [2, 0, 1]].astype(np.int32)


def neighbors_of(triangles):
    """Neighbours by matching directed sides (independent of any triangulator)."""
    side = {}
    for t, tri in enumerate(triangles):
        for k in range(3):
            side[(int(tri[k]), int(tri[(k + 1) % 3]))] = t
    nbr = -np.ones((len(triangles), 3), dtype=np.int32)
    for t, tri in enumerate(triangles):
        for k in range(3):
            nbr[t, k] = side.get((int(tri[(k + 1) % 3]), int(tri[k])), -1)
    return nbr


def side_lengths(points, triangles):
    p = np.asarray(points)[:, :2]
    return np.stack(
        [
            np.linalg.norm(p[triangles[:, (k + 1) % 3]] - p[triangles[:, k]], axis=1)
            for k in range(3)
        ],
        axis=1,
    )


def reference_peel(points, triangles, neighbors, max_edge):
    """Fixpoint iteration of the rule, written independently of the stack kernel."""
    lengths = side_lengths(points, triangles)
    keep = np.ones(len(triangles), dtype=bool)
    while True:
        nb_gone = (neighbors < 0) | ~keep[np.where(neighbors < 0, 0, neighbors)]
        peel = keep & np.any(nb_gone & (lengths > max_edge), axis=1)
        if not peel.any():
            return keep
        keep &= ~peel


def boundary_sides(triangles, neighbors, keep):
    nb = neighbors_after_trim(neighbors, keep)
    return (nb < 0) & keep[:, None]


def grid_tin(nx, ny, spacing=1.0):
    """Regular grid of nx * ny cells, each split into two CCW triangles along one diagonal."""
    xs, ys = np.meshgrid(np.arange(nx + 1) * spacing, np.arange(ny + 1) * spacing)
    pts = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])
    tris = []
    for j in range(ny):
        for i in range(nx):
            v0 = j * (nx + 1) + i
            v1, v2, v3 = v0 + 1, v0 + nx + 2, v0 + nx + 1
            tris += [(v0, v1, v2), (v0, v2, v3)]
    tri = np.array(tris, dtype=np.int32)
    return pts, tri, neighbors_of(tri)


# The chain case, drawn (not to scale):
#
#    3 ------ 2        core: C1 = (0, 1, 2), C2 = (0, 2, 3), unit square
#    |  C2  / |
#    |   /  C1|
#    0 ------ 1        S2 = (0, 4, 1): sides 0-4 and 4-1 of 3.04, not on the hull at first
#     \  S2  /
#      \    /          S1a = (0, 5, 4), S1b = (4, 5, 1): hull sides 0-5, 5-1 of 6.02
#       \ 4/
#   S1a  \/  S1b
#        |
#        5
CHAIN_POINTS = np.array(
    [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, -3.0], [0.5, -6.0]], dtype=np.float64
)
CHAIN_TRIANGLES = np.array([[0, 1, 2], [0, 2, 3], [0, 4, 1], [0, 5, 4], [4, 5, 1]], dtype=np.int32)


# --- max-edge peeling --------------------------------------------------------------------------


def test_chain_of_peeling():
    nbr = neighbors_of(CHAIN_TRIANGLES)
    # L = 2: S1a, S1b go (hull sides 6.02), which exposes 0-4 and 4-1 (3.04): S2 goes too
    keep = concavity_mask(CHAIN_POINTS, CHAIN_TRIANGLES, nbr, 2.0)
    assert keep.tolist() == [True, True, False, False, False]
    # L = 3.5: the slivers go, the exposed sides of S2 are short enough: S2 stays
    keep = concavity_mask(CHAIN_POINTS, CHAIN_TRIANGLES, nbr, 3.5)
    assert keep.tolist() == [True, True, True, False, False]
    # L = 6.1: no hull side is longer
    keep = concavity_mask(CHAIN_POINTS, CHAIN_TRIANGLES, nbr, 6.1)
    assert keep.all()
    # L = 0.5: everything is reachable through long sides (the core's sides are >= 1)
    assert not concavity_mask(CHAIN_POINTS, CHAIN_TRIANGLES, nbr, 0.5).any()


def test_threshold_is_strictly_greater():
    nbr = neighbors_of(CHAIN_TRIANGLES)
    hull = math.sqrt(0.5**2 + 6.0**2)
    assert concavity_mask(CHAIN_POINTS, CHAIN_TRIANGLES, nbr, hull).all()
    assert not concavity_mask(CHAIN_POINTS, CHAIN_TRIANGLES, nbr, np.nextafter(hull, 0))[3]


def test_long_interior_edge_stays():
    # two triangles sharing a diagonal of length 2, all four hull sides ~1.02
    pts = np.array([[0.0, 0.0], [1.0, -0.2], [2.0, 0.0], [1.0, 0.2]])
    tri = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32)
    keep = concavity_mask(pts, tri, neighbors_of(tri), 1.5)
    assert keep.all()
    # "any side is long" would remove both; the boundary-side rule removes them only when the
    # hull sides are long
    assert not concavity_mask(pts, tri, neighbors_of(tri), 1.0).any()


def test_ring_of_points_keeps_the_long_edges_inside():
    # points along the outline of a 10 x 10 square: Delaunay fills it with long edges, the hull
    # sides are all 1 long; nothing is reachable from outside through a long side
    s = np.arange(10.0)
    ring = np.concatenate(
        [
            np.column_stack([s, np.zeros(10)]),
            np.column_stack([np.full(10, 10.0), s]),
            np.column_stack([10.0 - s, np.full(10, 10.0)]),
            np.column_stack([np.zeros(10), 10.0 - s]),
        ]
    )
    pts, tri, nbr = make_tin(ring)
    assert side_lengths(pts, tri).max() > 5.0  # there are long interior edges
    keep = concavity_mask(pts, tri, nbr, 1.5)
    assert keep.all()


def test_outlier_fan_is_peeled_but_the_square_stays():
    rng = np.random.default_rng(5)
    square = rng.random((400, 2)) * 20.0
    outlier = np.array([[10.0, 80.0]])
    pts, tri, nbr = make_tin(np.concatenate([square, outlier]))
    far = np.flatnonzero((pts == outlier).all(axis=1))[0]
    keep = concavity_mask(pts, tri, nbr, 6.0)
    uses_outlier = (tri == far).any(axis=1)
    assert uses_outlier.sum() >= 3
    assert not keep[uses_outlier].any()  # the whole fan, most of it reached through the chain
    inner = ((pts > 3.0) & (pts < 17.0)).all(axis=1)
    assert keep[inner[tri].all(axis=1)].all()
    np.testing.assert_array_equal(keep, reference_peel(pts, tri, nbr, 6.0))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_agrees_with_reference_and_boundary_is_short(seed):
    rng = np.random.default_rng(seed)
    # a C-shaped cloud (concave bay) plus a few outliers
    xy = rng.random((1500, 2)) * 30.0
    xy = xy[~((xy[:, 0] > 10.0) & (xy[:, 1] > 10.0) & (xy[:, 1] < 20.0))]
    xy = np.concatenate([xy, [[-40.0, 15.0], [60.0, 60.0], [15.0, -25.0]]])
    pts, tri, nbr = make_tin(xy)
    for limit in (1.0, 2.5, 5.0, 100.0):
        keep = concavity_mask(pts, tri, nbr, limit)
        np.testing.assert_array_equal(keep, reference_peel(pts, tri, nbr, limit))
        lengths = side_lengths(pts, tri)
        assert np.all(lengths[boundary_sides(tri, nbr, keep)] <= limit)
    # the bay is opened (triangles over the empty rectangle are gone), the body stays
    keep = concavity_mask(pts, tri, nbr, 2.5)
    centroids = pts[tri].mean(axis=1)
    in_bay = (centroids[:, 0] > 12) & (centroids[:, 1] > 12) & (centroids[:, 1] < 18)
    assert in_bay.any() and not keep[in_bay].any()
    body = (centroids[:, 0] > 2) & (centroids[:, 0] < 8) & (centroids[:, 1] > 2)
    body &= centroids[:, 1] < 28
    assert keep[body].all()


def test_idempotent():
    rng = np.random.default_rng(11)
    xy = np.concatenate([rng.random((800, 2)) * 10.0, rng.random((10, 2)) * 60.0 - 25.0])
    pts, tri, nbr = make_tin(xy)
    keep = concavity_mask(pts, tri, nbr, 1.5)
    assert 0 < keep.sum() < len(tri)
    # peel the trimmed TIN again: nothing more goes
    kept = np.flatnonzero(keep)
    remap = -np.ones(len(tri), dtype=np.int32)
    remap[kept] = np.arange(len(kept), dtype=np.int32)
    nb = neighbors_after_trim(nbr, keep)[keep]
    nb = np.where(nb >= 0, remap[np.where(nb >= 0, nb, 0)], -1).astype(np.int32)
    again = concavity_mask(pts, tri[keep], nb, 1.5)
    assert again.all()


def test_infinite_concavity_keeps_everything():
    pts, tri, nbr = make_tin(np.random.default_rng(1).random((50, 2)))
    assert concavity_mask(pts, tri, nbr, math.inf).all()


@pytest.mark.parametrize("bad", [0, 0.0, -1.0, math.nan, "3", None, True])
def test_bad_concavity(bad):
    nbr = neighbors_of(CHAIN_TRIANGLES)
    with pytest.raises(InputError, match="concavity must be a positive length"):
        concavity_mask(CHAIN_POINTS, CHAIN_TRIANGLES, nbr, bad)


def test_bad_arrays():
    nbr = neighbors_of(CHAIN_TRIANGLES)
    with pytest.raises(InputError, match="neighbors"):
        concavity_mask(CHAIN_POINTS, CHAIN_TRIANGLES, nbr[:, :2], 1.0)
    with pytest.raises(InputError, match="outside"):
        concavity_mask(CHAIN_POINTS, CHAIN_TRIANGLES, nbr + 10, 1.0)
    with pytest.raises(InputError, match="outside"):
        concavity_mask(CHAIN_POINTS[:4], CHAIN_TRIANGLES, nbr, 1.0)


def test_neighbors_after_trim():
    nbr = neighbors_of(CHAIN_TRIANGLES)
    keep = np.array([True, True, False, False, False])
    out = neighbors_after_trim(nbr, keep)
    assert nbr[0].tolist().count(2) == 1  # C1 borders S2 ...
    assert 2 not in out[0].tolist() and out[0].tolist().count(-1) == 2  # ... not any more
    assert out[0].tolist().count(1) == 1 and out[1].tolist().count(0) == 1
    np.testing.assert_array_equal(nbr, neighbors_of(CHAIN_TRIANGLES))  # input untouched
    assert np.all((out == nbr) | (out == -1))


# --- max-edge: every triangle with a long side ----------------------------------------------------


def covered(points, triangles, xy):
    """For each point of xy: whether it lies in (or on) one of the CCW triangles."""
    p = np.asarray(points)[:, :2]
    a, b, c = (p[triangles[:, k]][None, :, :] for k in range(3))
    q = np.asarray(xy, dtype=np.float64)[:, None, :]

    def left(u, v):
        return (v[..., 0] - u[..., 0]) * (q[..., 1] - u[..., 1]) - (v[..., 1] - u[..., 1]) * (
            q[..., 0] - u[..., 0]
        ) >= 0

    return (left(a, b) & left(b, c) & left(c, a)).any(axis=1)


def check_max_edge_rule(points, triangles, keep, limit):
    """Every kept triangle has all three sides <= limit, every dropped one a side > limit."""
    longest = float_side_lengths(points, triangles).max(axis=1)
    assert np.all(longest[keep] <= limit)
    assert np.all(longest[~keep] > limit)


def test_max_edge_drops_the_long_interior_edge_that_concavity_keeps():
    # two triangles sharing a diagonal of length 2, all four hull sides ~1.02
    pts = np.array([[0.0, 0.0], [1.0, -0.2], [2.0, 0.0], [1.0, 0.2]])
    tri = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32)
    assert concavity_mask(pts, tri, neighbors_of(tri), 1.5).all()
    assert not max_edge_mask(pts, tri, 1.5).any()
    assert max_edge_mask(pts, tri, 2.0).all()  # the diagonal is exactly 2: not longer


def test_max_edge_threshold_is_strictly_greater():
    # a 3-4-5 triangle: its sides are exact doubles
    pts = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]])
    tri = np.array([[0, 1, 2]], dtype=np.int32)
    assert max_edge_mask(pts, tri, 5.0).all()
    assert not max_edge_mask(pts, tri, np.nextafter(5.0, 0.0)).any()
    # a side whose length is not a double: the rule compares the rounded sqrt(2)
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    diagonal = math.sqrt(2.0)
    assert max_edge_mask(pts, tri, diagonal).all()
    assert not max_edge_mask(pts, tri, np.nextafter(diagonal, 0.0)).any()


def test_max_edge_punches_a_hole_where_concavity_does_not():
    # a jittered grid with a disc of radius 6 emptied in the middle: a lake without returns
    rng = np.random.default_rng(21)
    gx, gy = np.meshgrid(np.arange(31.0), np.arange(31.0))
    xy = np.column_stack([gx.ravel(), gy.ravel()]) + rng.uniform(-0.2, 0.2, (961, 2))
    xy = xy[np.hypot(xy[:, 0] - 15.0, xy[:, 1] - 15.0) > 6.0]
    pts, tri, nbr = make_tin(xy)
    keep = max_edge_mask(pts, tri, 2.5)
    check_max_edge_rule(pts, tri, keep, 2.5)
    # the lake is a hole: no point of it lies in a kept triangle (it did in the TIN)
    s = np.linspace(-5.5, 5.5, 23)
    lake = np.column_stack([g.ravel() for g in np.meshgrid(s, s)]) + 15.0
    lake = lake[np.hypot(lake[:, 0] - 15.0, lake[:, 1] - 15.0) < 5.5]
    assert covered(pts, tri, lake).all() and not covered(pts, tri[keep], lake).any()
    # the rest stays: away from the lake and from the hull (where a hull side may skip a point
    # jittered inwards) every edge is < 2 long
    far = np.hypot(pts[:, 0] - 15.0, pts[:, 1] - 15.0) > 6.5
    far &= ((pts > 1.0) & (pts < 29.0)).all(axis=1)
    assert far[tri].all(axis=1).sum() > 1000 and keep[far[tri].all(axis=1)].all()
    # the peel never reaches the lake from outside: it keeps the lake's triangles
    peel = concavity_mask(pts, tri, nbr, 2.5)
    assert covered(pts, tri[peel], lake).all()
    assert peel[far[tri].all(axis=1)].all() and (~peel & keep).sum() == 0


@pytest.mark.parametrize("seed", range(6))
def test_max_edge_rule_on_clustered_clouds(seed):
    from tinbuild.attributes import triangle_attributes

    rng = np.random.default_rng(300 + seed)
    centres = rng.random((6, 2)) * 100.0
    xy = np.concatenate([c + rng.normal(0.0, rng.uniform(1, 8), (60, 2)) for c in centres])
    pts, tri, _ = make_tin(xy + 4.5e5)  # projected-size coordinates
    lengths = float_side_lengths(pts, tri)
    # random limits, and limits equal to a side length (a tie: that side stays)
    for limit in [*rng.uniform(0.5, 40.0, 3), *rng.choice(lengths.ravel(), 3)]:
        keep = max_edge_mask(pts, tri, limit)
        check_max_edge_rule(pts, tri, keep, limit)
        # the written attribute max_edge compares the same way
        attrs = triangle_attributes(np.column_stack([pts, np.zeros(len(pts))]), tri)
        np.testing.assert_array_equal(keep, attrs["max_edge"] <= limit)


def test_max_edge_idempotent_and_infinite():
    rng = np.random.default_rng(12)
    xy = np.concatenate([rng.random((800, 2)) * 10.0, rng.random((10, 2)) * 60.0 - 25.0])
    pts, tri, _ = make_tin(xy)
    keep = max_edge_mask(pts, tri, 0.6)
    assert 0 < keep.sum() < len(tri)
    assert max_edge_mask(pts, tri[keep], 0.6).all()
    assert max_edge_mask(pts, tri, math.inf).all()


@pytest.mark.parametrize("bad", [0, 0.0, -1.0, math.nan, "3", None, True])
def test_bad_max_edge(bad):
    with pytest.raises(InputError, match="max_edge must be a positive length"):
        max_edge_mask(CHAIN_POINTS, CHAIN_TRIANGLES, bad)


def test_max_edge_bad_arrays():
    with pytest.raises(InputError, match="outside"):
        max_edge_mask(CHAIN_POINTS[:4], CHAIN_TRIANGLES, 1.0)
    with pytest.raises(InputError, match="triangles must have shape"):
        max_edge_mask(CHAIN_POINTS, CHAIN_TRIANGLES[:, :2], 1.0)


# --- automatic length --------------------------------------------------------------------------


def test_auto_max_edge_rule():
    pts, tri, _ = make_tin(np.random.default_rng(4).random((300, 2)) * 7.0)
    lengths = side_lengths(pts, tri).ravel()
    assert auto_max_edge(pts, tri) == pytest.approx(AUTO_EDGE_FACTOR * np.median(lengths))


def test_auto_on_dense_square_with_far_outliers():
    rng = np.random.default_rng(8)
    gx, gy = np.meshgrid(np.arange(40.0), np.arange(40.0))
    square = np.column_stack([gx.ravel(), gy.ravel()]) + rng.uniform(-0.3, 0.3, (1600, 2))
    outliers = np.array([[200.0, 20.0], [20.0, -150.0], [-120.0, -120.0], [19.0, 400.0]])
    pts, tri, nbr = make_tin(np.concatenate([square, outliers]))
    limit = auto_max_edge(pts, tri)
    assert 2.0 < limit < 10.0  # a few grid spacings, not driven by the outlier slivers
    keep = concavity_mask(pts, tri, nbr, limit)
    is_outlier = (np.abs(pts) > 100.0).any(axis=1)
    skinny = is_outlier[tri].any(axis=1)
    assert skinny.sum() > 10
    assert not keep[skinny].any()
    # the interior of the square is intact; along its sides only the few hull slivers whose
    # hull side spans several spacings go (each has a side longer than the limit)
    interior = ((pts > 1.0) & (pts < 38.0)).all(axis=1)[tri].all(axis=1)
    assert keep[interior].all()
    slivers = ~keep & ~skinny
    assert slivers.sum() < 0.01 * len(tri)
    assert np.all(side_lengths(pts, tri[slivers]).max(axis=1) > limit)


def test_auto_needs_triangles():
    with pytest.raises(InputError, match="no triangles"):
        auto_max_edge(CHAIN_POINTS, np.empty((0, 3), dtype=np.int32))


# --- clipping ----------------------------------------------------------------------------------


def brute_force_covered(points, triangles, area):
    return np.array(
        [area.covers(shapely.Polygon(np.asarray(points)[t, :2])) for t in triangles], dtype=bool
    )


def test_clip_square_aligned_with_grid():
    pts, tri, _ = grid_tin(10, 10)
    keep = clip_mask(pts, tri, shapely.box(2.0, 2.0, 8.0, 8.0))
    assert keep.sum() == 6 * 6 * 2
    keep = clip_mask(pts, tri, shapely.box(2.5, 2.5, 7.5, 7.5))
    assert keep.sum() == 4 * 4 * 2  # triangles crossing the clip edge are removed
    c = pts[tri].mean(axis=1)[:, :2]
    assert np.all((c[keep] > 3.0) & (c[keep] < 7.0))


def test_clip_polygon_with_hole_from_file(tmp_path):
    outer = [(1.0, 1.0), (9.0, 1.0), (9.0, 9.0), (1.0, 9.0), (1.0, 1.0)]
    hole = [(3.0, 3.0), (3.0, 6.0), (6.0, 6.0), (6.0, 3.0), (3.0, 3.0)]
    poly = shapely.Polygon(outer, [hole])
    path = tmp_path / "clip.gpkg"
    schema = {"geometry": "Polygon", "properties": {"name": "str"}}
    with fiona.open(path, "w", driver="GPKG", schema=schema, crs="EPSG:25832") as dst:
        dst.write({"geometry": mapping(poly), "properties": {"name": "area"}})
    area, crs = read_clip_polygons(path)
    assert crs is not None and crs.to_epsg() == 25832
    assert area.area == pytest.approx(64.0 - 9.0)

    pts, tri, _ = grid_tin(10, 10)
    keep = clip_mask(pts, tri, area)
    # 8 x 8 cells inside the outer ring, minus the 3 x 3 of the hole
    assert keep.sum() == (64 - 9) * 2
    np.testing.assert_array_equal(keep, brute_force_covered(pts, tri, area))
    c = pts[tri].mean(axis=1)
    in_hole = (c[:, 0] > 3) & (c[:, 0] < 6) & (c[:, 1] > 3) & (c[:, 1] < 6)
    assert not keep[in_hole].any()


def test_clip_hole_inside_a_single_triangle_removes_it():
    # no vertex is outside the area, only the exact test sees the tiny hole
    pts, tri, _ = grid_tin(4, 4, spacing=10.0)
    hole = shapely.box(12.0, 15.0, 13.0, 16.0).exterior.coords
    area = shapely.Polygon(shapely.box(-1.0, -1.0, 41.0, 41.0).exterior.coords, [hole])
    keep = clip_mask(pts, tri, area)
    assert keep.sum() == len(tri) - 1
    gone = np.flatnonzero(~keep)[0]
    assert shapely.Polygon(pts[tri[gone], :2]).contains(shapely.Point(12.5, 15.5))


def test_clip_matches_brute_force_on_a_random_tin():
    rng = np.random.default_rng(21)
    pts, tri, _ = make_tin(rng.random((3000, 2)) * 100.0)
    star = shapely.Polygon(
        [
            (
                50 + (40 if k % 2 else 15) * math.cos(k * math.pi / 9),
                50 + (40 if k % 2 else 15) * math.sin(k * math.pi / 9),
            )
            for k in range(18)
        ]
    )
    area = shapely.MultiPolygon([star, shapely.box(-5.0, -5.0, 12.0, 12.0)])
    area = area.difference(shapely.Point(50, 50).buffer(5.0))
    keep = clip_mask(pts, tri, area)
    assert 0 < keep.sum() < len(tri)
    np.testing.assert_array_equal(keep, brute_force_covered(pts, tri, area))


def test_clip_accepts_a_sequence_and_outside_area_keeps_nothing():
    pts, tri, _ = grid_tin(4, 4)
    both = clip_mask(pts, tri, [shapely.box(0, 0, 1, 1), shapely.box(3, 3, 4, 4)])
    assert both.sum() == 4
    assert not clip_mask(pts, tri, shapely.box(100, 100, 101, 101)).any()


def test_clip_refuses_non_polygons():
    pts, tri, _ = grid_tin(2, 2)
    with pytest.raises(InputError, match="polygons"):
        clip_mask(pts, tri, shapely.LineString([(0, 0), (1, 1)]))
    with pytest.raises(InputError, match="no polygons"):
        clip_mask(pts, tri, [])


def test_read_clip_polygons_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_clip_polygons(tmp_path / "missing.gpkg")
    points = tmp_path / "points.geojson"
    schema = {"geometry": "Point", "properties": {}}
    with fiona.open(points, "w", driver="GeoJSON", schema=schema) as dst:
        dst.write({"geometry": {"type": "Point", "coordinates": (1.0, 2.0)}, "properties": {}})
    with pytest.raises(InputError, match="must be polygons"):
        read_clip_polygons(points)
    empty = tmp_path / "empty.shp"
    schema = {"geometry": "Polygon", "properties": {"id": "int"}}
    with fiona.open(empty, "w", driver="ESRI Shapefile", schema=schema) as dst:
        pass
    with pytest.raises(InputError, match="has no polygons"):
        read_clip_polygons(empty)
    junk = tmp_path / "junk.shp"
    junk.write_bytes(b"this is not a shapefile")
    with pytest.raises(InputError, match="cannot read clip file"):
        read_clip_polygons(junk)


def test_read_clip_polygons_layers(tmp_path):
    path = tmp_path / "two.gpkg"
    schema = {"geometry": "Polygon", "properties": {}}
    for name, box in (("first", (0, 0, 1, 1)), ("second", (0, 0, 2, 2))):
        with fiona.open(path, "w", driver="GPKG", layer=name, schema=schema) as dst:
            dst.write({"geometry": mapping(shapely.box(*box)), "properties": {}})
    with pytest.warns(UserWarning, match="2 layers; using the first, 'first'"):
        area, _ = read_clip_polygons(path)
    assert area.area == pytest.approx(1.0)
    area, _ = read_clip_polygons(path, layer="second")
    assert area.area == pytest.approx(4.0)
    with pytest.raises(InputError, match="cannot read clip file"):
        read_clip_polygons(path, layer="third")


def test_read_clip_polygons_without_crs_and_multipolygon(tmp_path):
    mp = shapely.MultiPolygon([shapely.box(0, 0, 1, 1), shapely.box(2, 0, 3, 1)])
    path = tmp_path / "clip.geojson"
    schema = {"geometry": "MultiPolygon", "properties": {}}
    with fiona.open(path, "w", driver="GeoJSON", schema=schema) as dst:
        dst.write({"geometry": mapping(mp), "properties": {}})
    area, crs = read_clip_polygons(path)
    assert area.area == pytest.approx(2.0)
    # GeoJSON is always WGS 84 by the format
    assert crs is None or crs.to_epsg() == 4326


def test_read_clip_repairs_invalid_polygon_with_warning(tmp_path):
    bowtie = {"type": "Polygon", "coordinates": [[(0, 0), (2, 2), (2, 0), (0, 2), (0, 0)]]}
    path = tmp_path / "bowtie.geojson"
    schema = {"geometry": "Polygon", "properties": {}}
    with fiona.open(path, "w", driver="GeoJSON", schema=schema) as dst:
        dst.write({"geometry": bowtie, "properties": {}})
    with pytest.warns(UserWarning, match="invalid polygon"):
        area, _ = read_clip_polygons(path)
    assert area.is_valid and area.area == pytest.approx(2.0)


# --- the combined call -------------------------------------------------------------------------


def test_trim_reports_counts():
    pts, tri, nbr = grid_tin(10, 10)
    pts = np.concatenate([pts, [[5.0, 40.0, 0.0]]])
    # add the fan from an outlier above the top row to the grid (explicit, CCW)
    top = np.arange(10 * 11, 11 * 11)
    fan = np.array([[top[i + 1], len(pts) - 1, top[i]] for i in range(10)], dtype=np.int32)
    tri = np.concatenate([tri, fan])
    nbr = neighbors_of(tri)
    keep, report = trim(pts, tri, nbr, concavity=3.0, clip=shapely.box(0.0, 0.0, 10.0, 5.0))
    assert isinstance(report, TrimReport)
    assert report.removed_concavity == 10
    assert report.removed_clip == 100  # the upper half of the grid
    assert report.kept == keep.sum() == 100
    assert report.concavity == 3.0 and not report.concavity_auto
    keep, report = trim(pts, tri, nbr, concavity="auto")
    assert report.concavity_auto and report.removed_concavity == 10 and report.removed_clip == 0
    assert report.as_dict()["kept"] == 200
    assert report.max_edge is None and report.removed_max_edge == 0
    with pytest.raises(InputError, match="auto"):
        trim(pts, tri, nbr, concavity="big")


def test_trim_with_concavity_and_max_edge():
    # a C-shaped cloud with a lake in its body and far outliers
    rng = np.random.default_rng(31)
    xy = rng.random((3000, 2)) * 30.0
    xy = xy[~((xy[:, 0] > 10.0) & (xy[:, 1] > 10.0) & (xy[:, 1] < 20.0))]  # the bay
    xy = xy[np.hypot(xy[:, 0] - 5.0, xy[:, 1] - 15.0) > 3.0]  # the lake
    xy = np.concatenate([xy, [[-40.0, 15.0], [60.0, 60.0], [15.0, -25.0]]])
    pts, tri, nbr = make_tin(xy)
    for concavity, max_edge in [(1.0, 2.0), (2.0, 1.0), ("auto", "auto"), (1.0, "auto")]:
        keep, report = trim(pts, tri, nbr, concavity=concavity, max_edge=max_edge)
        peel = concavity_mask(pts, tri, nbr, report.concavity)
        short = max_edge_mask(pts, tri, report.max_edge)
        np.testing.assert_array_equal(keep, peel & short)
        assert report.removed_concavity == (~peel).sum() > 0
        assert report.removed_max_edge == (peel & ~short).sum() > 0  # the lake, at least
        assert report.removed_concavity + report.removed_max_edge + report.kept == len(tri)
        assert report.concavity_auto == (concavity == "auto")
        assert report.max_edge_auto == (max_edge == "auto")
    # both automatic: one length for both
    _, report = trim(pts, tri, nbr, concavity="auto", max_edge="auto")
    assert report.concavity == report.max_edge == auto_max_edge(pts, tri)
    # a peeling length at least the max-edge length adds nothing to max_edge alone
    keep, report = trim(pts, tri, nbr, concavity=3.0, max_edge=2.0)
    np.testing.assert_array_equal(keep, max_edge_mask(pts, tri, 2.0))
    with pytest.raises(InputError, match="max_edge must be a positive length or 'auto'"):
        trim(pts, tri, nbr, max_edge="big")
    with pytest.raises(InputError, match="concavity must be a positive length"):
        trim(pts, tri, nbr, concavity=-1.0)


# --- with the Tin, on real data ------------------------------------------------------------------

MEUSE = __import__("pathlib").Path(__file__).parent / "data" / "meuse.txt"


@pytest.mark.skipif(not MEUSE.exists(), reason="tests/data/meuse.txt not present")
def test_meuse_survey_auto_trim_and_attribute_table():
    from tinbuild.attributes import attribute_table

    try:
        from tinbuild import triangulate
    except (ImportError, AttributeError):
        pytest.skip("tinbuild.triangulate not available")
    xyz = np.genfromtxt(MEUSE, delimiter=",", skip_header=1, usecols=(0, 1, 6))
    assert xyz.shape == (155, 3)
    tin = triangulate(xyz)
    keep, report = trim(tin.points, tin.triangles, tin.neighbors, concavity="auto")
    # the survey follows a river bend: the hull over the unsurveyed side is peeled, ...
    assert 0 < report.removed_concavity < 0.2 * len(tin.triangles)
    np.testing.assert_array_equal(
        keep, reference_peel(tin.points, tin.triangles, tin.neighbors, report.concavity)
    )
    lengths = side_lengths(tin.points, tin.triangles)
    assert np.all(lengths[boundary_sides(tin.triangles, tin.neighbors, keep)] <= report.concavity)
    # ... while every survey point of this data set keeps at least one triangle
    used = np.zeros(len(tin.points), dtype=bool)
    used[tin.triangles[keep].ravel()] = True
    assert used.all()

    ids = np.flatnonzero(keep)
    table = attribute_table(
        tin.points, tin.triangles[keep], neighbors_after_trim(tin.neighbors, keep)[keep], ids
    )
    assert len(table["id"]) == report.kept
    kept_ids = set(ids.tolist())
    for row in range(len(ids)):
        t = ids[row]
        for k in range(3):
            u = table[f"nbr{k + 1}"][row]
            if u >= 0:
                # a written neighbour is kept and shares side k (reversed)
                assert u in kept_ids
                a, b = tin.triangles[t, k], tin.triangles[t, (k + 1) % 3]
                ring = list(tin.triangles[u]) * 2
                assert any(ring[j] == b and ring[j + 1] == a for j in range(3))
            else:
                assert tin.neighbors[t, k] < 0 or not keep[tin.neighbors[t, k]]


@pytest.mark.parametrize("seed", range(12))
def test_random_clouds_against_reference(seed):
    # clustered clouds with gaps of every size: the stack kernel equals the fixpoint rule
    rng = np.random.default_rng(100 + seed)
    centres = rng.random((6, 2)) * 100.0
    xy = np.concatenate([c + rng.normal(0.0, rng.uniform(1, 8), (60, 2)) for c in centres])
    pts, tri, nbr = make_tin(xy)
    for limit in rng.uniform(0.5, 40.0, 4):
        keep = concavity_mask(pts, tri, nbr, limit)
        np.testing.assert_array_equal(keep, reference_peel(pts, tri, nbr, limit))
        lengths = side_lengths(pts, tri)
        assert np.all(lengths[boundary_sides(tri, nbr, keep)] <= limit)
