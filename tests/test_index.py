"""The index of a collection (issue 21): its exact hull, the cells a disc or half-plane may
reach, the exact tests of the points fetched from them, and -- on random collections with holes
and clusters -- tiles that equal one run everywhere."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import tinbuild
from tiles_support import ORIGIN, assert_same_dem, assert_same_triangles, write_las, written
from tinbuild.collection import plan_tiles, run_tiles
from tinbuild.collection.bins import hull_of
from tinbuild.collection.index import CellGrid, pyramid
from tinbuild.kernels.cells import cells_reached, disc_conflicts, edge_conflicts, hull_candidates
from tinbuild.kernels.predicates import orient2d


def _is_hull(xy, hull) -> bool:
    """``hull`` (CCW) holds every point of ``xy`` on its closed inner side, its vertices are
    points of ``xy`` and no three in a row are collinear (exact tests)."""
    k = len(hull)
    if k < 3:
        return False
    points = {tuple(p) for p in xy.tolist()}
    if not all(tuple(v) in points for v in hull.tolist()):
        return False
    for a, b, c in zip(hull, np.roll(hull, -1, 0), np.roll(hull, -2, 0), strict=True):
        if orient2d(*a, *b, *c) <= 0.0:
            return False
    return all(orient2d(*a, *b, *p) >= 0.0
               for a, b in zip(hull, np.roll(hull, -1, 0), strict=True) for p in xy)  # fmt: skip


coordinates = st.lists(st.tuples(st.integers(-50, 50), st.integers(-50, 50)), min_size=12,
                       max_size=120)  # fmt: skip


@settings(max_examples=60, deadline=None)
@given(coordinates, st.sampled_from([1.0, 1e-9, 1e6 + 0.5]))
def test_the_hull_is_exact_with_collinear_and_duplicate_points(xy, scale):
    # integer lattices: many points on the hull's lines, duplicates, runs along an axis
    xy = np.asarray(xy, dtype=np.float64) * scale + (ORIGIN if scale > 1 else 0.0)
    if abs(np.linalg.matrix_rank(xy - xy[0])) < 2:
        return
    keep = hull_candidates(xy[:, 0].copy(), xy[:, 1].copy())
    assert _is_hull(xy, hull_of(xy[keep])) and _is_hull(xy, hull_of(xy))


def test_disc_and_edge_tests_are_exact_on_the_circle_and_on_the_line():
    # the triangle (0,0) (2,0) (0,2): (2,2) lies exactly on its circle -- a point the tile did
    # not load there breaks the certificate (its tie could go either way in another run)
    tx, ty = np.array([[0.0, 2.0, 0.0]]), np.array([[0.0, 0.0, 2.0]])
    px = np.array([2.0, np.nextafter(2.0, 3.0), 1.0, 3.0])
    py = np.array([2.0, 2.0, 1.0, 3.0])
    pairs = np.array([[0, 7]], dtype=np.int64)
    for k, want in enumerate([1, 0, 1, 0]):
        got = disc_conflicts(tx, ty, np.zeros((1, 3), np.uint8), pairs,
                             np.array([k, k + 1], np.int64), np.array([7], np.int64), px,
                             py)  # fmt: skip
        assert got.tolist() == [want], k
    # a breakline along the side (2,0) -> (0,2): the points beyond it (all but (1, 1), on it)
    # are hidden from the triangle
    walls = np.array([[0, 1, 0]], np.uint8)
    for k, want in enumerate([0, 0, 1, 0]):
        got = disc_conflicts(tx, ty, walls, pairs, np.array([k, k + 1], np.int64),
                             np.array([7], np.int64), px, py)  # fmt: skip
        assert got.tolist() == [want], k
    # the hull edge (0,0) -> (1,0) (its interior above): a point on its line is not beyond it,
    # one a hair below is
    ex, ey = np.array([[0.0, 1.0]]), np.array([[0.0, 0.0]])
    px = np.array([5.0, 5.0, 0.5])
    py = np.array([0.0, -1e-300, 1.0])
    for k, want in enumerate([0, 1, 0]):
        got = edge_conflicts(ex, ey, pairs, np.array([k, k + 1], np.int64),
                             np.array([7], np.int64), px, py)  # fmt: skip
        assert got.tolist() == [want], k


def test_the_pyramid_names_every_cell_a_disc_or_half_plane_may_reach():
    rng = np.random.default_rng(4)
    xy = rng.uniform(0, 100, (4000, 2))
    xy = xy[np.hypot(xy[:, 0] - 50, xy[:, 1] - 50) > 20]  # a lake
    grid = CellGrid.of((0.0, 0.0, 100.0, 100.0), len(xy))
    cell = grid.ids(xy[:, 0], xy[:, 1])
    box = np.empty((grid.cells, 4))
    box[:, :2], box[:, 2:] = np.inf, -np.inf
    np.minimum.at(box[:, 0], cell, xy[:, 0])
    np.minimum.at(box[:, 1], cell, xy[:, 1])
    np.maximum.at(box[:, 2], cell, xy[:, 0])
    np.maximum.at(box[:, 3], cell, xy[:, 1])
    loaded = np.zeros(grid.cells, np.uint8)
    loaded[: grid.cells // 3] = 1
    full = box[:, 0] <= box[:, 2]
    queries = np.array([[50.0, 50.0, 20.0, np.nan], [10.0, 90.0, 7.5, np.nan],
                        [30.0, 0.0, 70.0, 100.0], [0.0, 40.0, 100.0, 40.0]])  # fmt: skip
    got = cells_reached(*pyramid(box, grid.nx, grid.ny), loaded, queries)
    for q, row in enumerate(queries):
        named = set(got[got[:, 0] == q, 1].tolist())
        if np.isnan(row[3]):  # a disc: every box it meets (distance from its centre <= r)
            dx = np.maximum(np.maximum(box[:, 0] - row[0], 0), row[0] - box[:, 2])
            dy = np.maximum(np.maximum(box[:, 1] - row[1], 0), row[1] - box[:, 3])
            want = np.hypot(dx, dy) <= row[2]
        else:  # a half-plane: every box with a corner strictly right of the line
            a, b = row[:2], row[2:]
            corners = [(box[:, i], box[:, j]) for i in (0, 2) for j in (1, 3)]
            want = np.zeros(grid.cells, bool)
            with np.errstate(invalid="ignore"):  # (the empty cells' infinite boxes)
                for cx, cy in corners:
                    want |= (b[0] - a[0]) * (cy - a[1]) - (b[1] - a[1]) * (cx - a[0]) < 0
        want = set(np.flatnonzero(want & full & (loaded == 0)).tolist())
        assert want <= named and len(named - want) <= 2, q  # (a margin for rounding only)
        assert want, q


@settings(
    max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.integers(0, 10_000))
def test_random_collections_with_holes_and_clusters_tile_as_one_run(tmp_path_factory, seed):
    # points at 1 mm, a lake and a cluster, an outline cut by a random bay: every tile of the
    # batch certified, every cell and every triangle the one run's
    rng = np.random.default_rng(seed)
    n = int(rng.integers(600, 1500))
    xy = rng.uniform(0, 120, (n, 2))
    cx, cy, r = rng.uniform(30, 90, 3) * (1, 1, 0.25)
    xy = xy[np.hypot(xy[:, 0] - cx, xy[:, 1] - cy) > r]  # a lake
    bay = rng.uniform(0, 120)
    xy = xy[~((xy[:, 1] > 80) & (np.abs(xy[:, 0] - bay) < 25))]  # a bay in the outline
    xy = np.concatenate([xy, rng.normal((cx + r + 10, cy), 2.0, (200, 2))])  # a cluster
    xy = np.round(xy, 3) + ORIGIN
    xyz = np.column_stack([xy, np.round(np.sin(xy[:, 0] / 9) * 5 + xy[:, 1] * 0.01, 3)])
    folder = tmp_path_factory.mktemp("random")
    inputs = [write_las(folder / "a.las", xyz[xyz[:, 0] < ORIGIN[0] + 60]),
              write_las(folder / "b.las", xyz[xyz[:, 0] >= ORIGIN[0] + 60])]  # fmt: skip
    job = tinbuild.Job(inputs=inputs, outputs=[folder / "d_{tile}.tif", folder / "t_{tile}.shp"],
                       res=0.9, tap=True)  # fmt: skip
    plan = plan_tiles(job, tile_size=30)
    batch = run_tiles(plan)
    assert batch.uncertified == [] and batch.named("failed") == []
    tinbuild.run(job.replace(outputs=[folder / "full.tif", folder / "full.shp"],
                             bounds=plan.grid_bounds, tap=False))  # fmt: skip
    assert_same_dem(folder / "full.tif", written(folder / "d_*.tif"))
    assert_same_triangles(folder / "full.shp", written(folder / "t_*.shp"))


@pytest.mark.parametrize("points, cells", [(1000, 31), (10**6, 31250), (10**9, 1 << 22)])
def test_the_grid_holds_about_32_points_a_cell(points, cells):
    grid = CellGrid.of((500_000.0, 5_000_000.0, 501_000.0, 5_001_000.0), points)
    assert 0.8 * cells <= grid.cells <= 1.25 * cells + 64
    # every point has a cell: beyond the grid, the one at its border
    ids = grid.ids(np.array([0.0, 500_000.0, 600_000.0]), np.array([0.0, 5e6, 6e6]))
    assert ids.tolist() == [0, 0, grid.cells - 1]
