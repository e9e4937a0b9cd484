"""Breaklines with tiles (issue 21, item 2): hard and soft breaklines crossing the tiles' borders
many times and each other, tiled against the single run on real lidar -- DEM cells bit for bit
and the TIN's triangles exactly once, every tile certified -- and what is still refused."""

from __future__ import annotations

import copy
import json

import laspy
import numpy as np
import pytest
import shapely

import tinbuild
from tiles_support import (
    DATA,
    assert_same_dem,
    assert_same_triangles,
    cut_las,
    tiled_and_single,
    written,
)
from tiles_support import triangle_attributes as attributes
from tinbuild.collection import plan_tiles, run_tiles
from tinbuild.errors import InputError, ParameterError

CRS = {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::7415"}}


@pytest.fixture(scope="module")
def ahn(tmp_path_factory):
    """ahn_small.laz (TU Delft campus, EPSG:7415) cut into 20 m files, and the convex hull of
    its ground points (class 2) shrunk by half a metre: where the test lines may go."""
    folder = tmp_path_factory.mktemp("ahn_lines")
    las = laspy.read(DATA / "ahn_small.laz")
    ground = np.asarray(las.classification) == 2
    hull = shapely.MultiPoint(np.column_stack([las.x, las.y])[ground]).convex_hull
    return folder, cut_las(DATA / "ahn_small.laz", folder, 20.0), hull.buffer(-0.5)


def _lines(path, hull, lines) -> str:
    """A GeoJSON of 3D lines (each (k, 3)), cut to ``hull`` (the cut vertices' z along them)."""
    feats = []
    for line in lines:
        part = shapely.intersection(shapely.LineString(line), hull)
        for p in shapely.get_parts(part):
            if p.geom_type == "LineString":
                geometry = {"type": "LineString", "coordinates": [list(q) for q in p.coords]}
                feats.append({"type": "Feature", "properties": {}, "geometry": geometry})
    path.write_text(json.dumps({"type": "FeatureCollection", "crs": CRS, "features": feats}))
    return str(path)


def _grid(hull, n: int, wobble: float = 0.35) -> list:
    """``n`` wavy lines along y and ``n`` along x over the hull's box, z rising along each:
    every line crosses every line of the other direction, and the tiles' borders."""
    x0, y0, x1, y1 = hull.bounds
    s9, s7 = np.linspace(0, 1, 9), np.linspace(0, 1, 7)
    out = []
    for k in range(n):
        t = (k + 0.5) / n
        xa, ya = x0 + t * (x1 - x0), y0 + t * (y1 - y0)
        out.append(np.column_stack([xa + wobble * np.sin(7 * s9 + k), y0 + s9 * (y1 - y0),
                                    1.0 + 0.1 * k + 0.5 * s9]))  # fmt: skip
        out.append(np.column_stack([x0 + s7 * (x1 - x0), ya + wobble * np.cos(5 * s7 + k),
                                    2.0 - 0.1 * k + 0.3 * s7]))  # fmt: skip
    return out


def _tiled_and_single(folder, inputs, options, tile_size=20.0, jobs=1):
    """The batch (DEM + TIN tiles) against the single run on its grid, every tile certified."""
    options = {"classes": (2,), "res": 0.5, **options}
    _, batch, one, cells, triangles = tiled_and_single(folder, inputs, options, tile_size, jobs)
    return batch, one, cells, triangles


def test_a_grid_of_hard_breaklines_tiles_as_the_single_run(ahn):
    # 12 lines, 36 crossings among them, across the borders of 20 m tiles, in two workers
    folder, inputs, hull = ahn
    lines = _lines(folder / "grid.geojson", hull, _grid(hull, 6))
    batch, one, cells, triangles = _tiled_and_single(folder, inputs, {"breaklines": [lines]},
                                                     jobs=2)  # fmt: skip
    assert one.tin.stats.crossing_points >= 20 and cells > 4000 and triangles > 30000
    assert len(batch.named("done")) >= 8
    # the breaklines are in the tiles' TINs: each constrained edge of the single run is an edge
    # of the triangles written
    tin = one.tin
    e = tin.edge_table[np.asarray(tin.edge_constraint) > 0]
    written_edges = set()
    for path in written(folder / "tiles" / "t_*.gpkg"):
        import fiona

        with fiona.open(path, layer="triangles") as src:
            for f in src:
                ring = [tuple(q[:2]) for q in f.geometry["coordinates"][0][:3]]
                written_edges |= {frozenset((ring[i], ring[(i + 1) % 3])) for i in range(3)}
    xy = tin.points[:, :2]
    constrained = {frozenset((tuple(xy[a]), tuple(xy[b]))) for a, b in e[:, :2]}
    assert constrained <= written_edges


def _flat(path, hull, lines) -> str:
    """:func:`_lines` without z: the lines take the points' surface."""
    _lines(path, hull, lines)
    data = json.loads(path.read_text())
    for f in data["features"]:
        f["geometry"]["coordinates"] = [c[:2] for c in f["geometry"]["coordinates"]]
    path.write_text(json.dumps(data))
    return str(path)


def _area(path, hull, inset: float) -> str:
    """A clip polygon: the hull shrunk by ``inset``, simplified to a few vertices."""
    poly = shapely.Polygon(shapely.get_coordinates(hull.buffer(-inset).simplify(2.0)))
    feature = {"type": "Feature", "properties": {}, "geometry": shapely.geometry.mapping(poly)}
    path.write_text(json.dumps({"type": "FeatureCollection", "crs": CRS, "features": [feature]}))
    return str(path)


def _diagonals(hull) -> list:
    x0, y0, x1, y1 = hull.bounds
    s = np.linspace(0, 1, 5)[:, None]
    return [
        np.column_stack([np.array([x0, y0]) + s * [x1 - x0, y1 - y0], 1.5 + s[:, 0]]),
        np.column_stack([np.array([x0, y1]) + s * [x1 - x0, y0 - y1], 0.5 + s[:, 0]]),
    ]


def test_lines_on_the_surface_and_a_clip_tile_as_the_single_run(ahn):
    # every vertex takes the points' surface z (soft lines without z, hard lines with
    # breakline_z surface, the clip ring): the batch's first pass certifies their triangles
    folder, inputs, hull = ahn
    options = {"breaklines": [_lines(folder / "hard.geojson", hull, _grid(hull, 3))],
               "breakline_z": "surface",
               "soft_breaklines": [_flat(folder / "soft.geojson", hull, _diagonals(hull))],
               "clip": _area(folder / "area.geojson", hull, 3.0)}  # fmt: skip
    batch, one, cells, triangles = _tiled_and_single(folder, inputs, options)
    kinds = np.asarray(one.tin.edge_constraint)
    assert (kinds == 1).any() and (kinds == 2).any() and one.tin.stats.crossing_points > 0
    assert one.trim_report.removed_clip > 0 and len(batch.first_pass) > 0
    # the z of a vertex came from the surface, not the file
    tin = one.tin
    hard = json.loads((folder / "hard.geojson").read_text())["features"][0]
    x, y, z = hard["geometry"]["coordinates"][1]
    at = np.flatnonzero((tin.points[:, 0] == x) & (tin.points[:, 1] == y))
    assert len(at) == 1 and tin.points[at[0], 2] != z


def test_command_soft_breaklines_and_clip_in_tiles(cli, ahn, tmp_path):
    # the command, in two workers: the tiles load what their certificates name
    folder, inputs, hull = ahn
    args = ["--classes", "2", "--res", "0.5", "--tap",
            "--soft-breaklines", _flat(tmp_path / "road.geojson", hull, _grid(hull, 2)),
            "--clip", _area(tmp_path / "area.geojson", hull, 4.0)]  # fmt: skip
    (tmp_path / "d").mkdir()
    r = cli.run(*inputs, "-o", "d/{tile}.tif", "-o", "d/{tile}.gpkg", "--tile-size", 20,
                "--buffer", "auto", "-j", 2, *args, cwd=tmp_path)  # fmt: skip
    assert "0 failed; 16 of 16 certified" in r.stderr
    cli.run(*inputs, "-o", "one.tif", "-o", "one.gpkg", *args, cwd=tmp_path)
    assert_same_dem(tmp_path / "one.tif", written(tmp_path / "d" / "*.tif"))
    assert_same_triangles(tmp_path / "one.gpkg", written(tmp_path / "d" / "*.gpkg"))


def _beyond(path, hull, lines) -> str:
    """A GeoJSON of 2D lines as they are given (not cut): they take the points' surface."""
    feats = [{"type": "Feature", "properties": {},
              "geometry": {"type": "LineString", "coordinates": line[:, :2].tolist()}}
             for line in lines]  # fmt: skip
    path.write_text(json.dumps({"type": "FeatureCollection", "crs": CRS, "features": feats}))
    return str(path)


def test_lines_and_a_clip_beyond_the_points_are_cut_at_their_hull_as_the_single_run(ahn, caplog):
    # a project boundary larger than the data, a road without z and a hard line whose z is
    # the surface's running past it, and a line wholly outside: cut at the points' convex hull
    # in the tiles as in the single run (the same ring, the same GEOS cut, the same z)
    folder, inputs, hull = ahn
    x0, y0, x1, y1 = hull.bounds
    wide = shapely.box(x0 - 30, y0 - 30, x1 + 30, y1 + 30)
    notch = shapely.box(x1 - 9, y1 - 9, x1 + 40, y1 + 40)
    area = folder / "project.geojson"
    feature = {"type": "Feature", "properties": {},
               "geometry": shapely.geometry.mapping(wide.difference(notch))}  # fmt: skip
    area.write_text(json.dumps({"type": "FeatureCollection", "crs": CRS, "features": [feature]}))
    mid = (0.5 * (x0 + x1), 0.5 * (y0 + y1) + 1.3)
    road = [np.array([[x0 - 25, y0 + 3], mid, [x1 + 25, y1 - 7]]),
            np.array([[x0 - 40, y1 + 5], [x1 + 40, y1 + 9]])]  # (outside: dropped)  # fmt: skip
    hard = [np.array([[0.5 * (x0 + x1) + 0.7, y0 - 20], [0.5 * (x0 + x1) - 2.1, y1 + 20]])]
    options = {"soft_breaklines": [_beyond(folder / "road.geojson", hull, road)],
               "breaklines": [_beyond(folder / "hard_beyond.geojson", hull, hard)],
               "breakline_z": "surface", "clip": str(area)}  # fmt: skip
    with caplog.at_level("WARNING", logger="tinbuild"):
        batch, one, cells, triangles = _tiled_and_single(folder, inputs, options)
    cut = [r.getMessage() for r in caplog.records if "cut at its edge" in r.getMessage()]
    # the batch says it once, the single run once: 2 of 3 lines and the clip ring cut, 1 dropped
    assert cut == ["breaklines without z have no surface beyond the points' TIN: 3 line(s) cut "
                   "at its edge, 1 outside it dropped"] * 2, cut  # fmt: skip
    assert all(not s["warnings"] for s in batch.summaries)
    assert cells > 4000 and triangles > 30000 and one.tin.stats.crossing_points > 0
    assert one.trim_report.removed_clip > 0  # (the notch of the clip area)
    # the cut ends are TIN vertices on the points' hull, in the tiles as in the single run
    tin = one.tin
    ring = shapely.MultiPoint(tin.points[tin.input_index >= 0][:, :2]).convex_hull.exterior
    off = tin.points[tin.input_index < 0][:, :2]
    on_hull = shapely.distance(shapely.points(off), ring) < 1e-6
    assert on_hull.sum() >= 4


@pytest.mark.parametrize("auto", ["max_edge", "concavity"])
def test_auto_lengths_with_lines_on_the_surface_tile_as_the_single_run(ahn, auto):
    # the lines' surface z from a first pass over the points alone, then the median side of
    # the TIN with the lines from a second pass: the one run's length, to the bit
    folder, inputs, hull = ahn
    options = {"soft_breaklines": [_flat(folder / "auto.geojson", hull, _grid(hull, 3))],
               "clip": _area(folder / "auto_area.geojson", hull, 2.0), auto: "auto"}  # fmt: skip
    batch, one, cells, triangles = _tiled_and_single(folder, inputs, options)
    length = getattr(one.trim_report, auto)
    assert batch.pieces["auto_length"] == length and length > 0
    # (the points alone give another median: the pass must be the one over the lines' TIN)
    alone = tinbuild.Job(inputs=inputs, classes=(2,), outputs=[folder / "alone.gpkg"])
    alone = tinbuild.run(alone.replace(max_edge="auto", overwrite=True))
    assert alone.trim_report.max_edge != length
    assert len(batch.first_pass) > len(batch.summaries)  # two passes over the collection
    removed = one.trim_report.removed_max_edge + one.trim_report.removed_concavity
    assert cells > 1000 and triangles > 20000  # (a short length: the DEM keeps the open ground)
    assert removed > 0


@pytest.mark.parametrize("beyond", [False, True])
def test_value_with_a_clip_tiles_as_the_single_run(ahn, beyond):
    # the intensity surface clipped to an area inside the data, and to one past it (its ring
    # cut at the points' hull): every point the ring adds (its vertices, the cut ends) takes
    # the value surface of the points alone, from the batch's first pass
    folder, inputs, hull = ahn
    x0, y0, x1, y1 = hull.bounds
    if beyond:
        area = folder / "v_area.geojson"
        inside = shapely.box(x0 - 30, y0 - 30, x1 + 30, y1 + 30).difference(
            shapely.Polygon([(x0 - 40, y1 + 40), (0.5 * (x0 + x1), 0.5 * (y0 + y1)),
                             (x1 + 40, y1 + 40)]))  # fmt: skip
        feature = {"type": "Feature", "properties": {},
                   "geometry": shapely.geometry.mapping(inside)}  # fmt: skip
        area.write_text(json.dumps({"type": "FeatureCollection", "crs": CRS,
                                    "features": [feature]}))  # fmt: skip
    else:
        area = _area(folder / "v_area.geojson", hull, 2.5)
    options = {"value": "intensity", "clip": str(area)}
    batch, one, cells, triangles = _tiled_and_single(folder, inputs, options)
    assert cells > 3000 and triangles > 20000 and one.trim_report.removed_clip > 0
    tiles = attributes(written(folder / "tiles" / "t_*.gpkg"), "z_mean")
    assert tiles == attributes([folder / "full.gpkg"], "z_mean")
    # the ring's points hold intensities (the value surface), not z
    tin, surface = one.tin, one.surface
    added = np.flatnonzero(tin.input_index < 0)
    assert len(added) >= 3 and np.isfinite(surface.points[added, 2]).all()
    assert not np.allclose(surface.points[added, 2], tin.points[added, 2])


def test_a_breakline_file_outside_the_points_is_refused_by_the_batch(ahn, tmp_path):
    folder, inputs, hull = ahn
    x0, y0, x1, y1 = hull.bounds
    far = _beyond(tmp_path / "far.geojson", hull, [np.array([[x0 - 90, y0], [x0 - 80, y1]])])
    job = tinbuild.Job(inputs=inputs, outputs=[tmp_path / "d_{tile}.tif"], res=0.5,
                       classes=(2,), soft_breaklines=[far])  # fmt: skip
    with pytest.raises(InputError, match="every line lies outside the points' TIN"):
        tinbuild.run(job.replace(outputs=[tmp_path / "one.tif"]))
    with pytest.raises(InputError, match="every line lies outside the points' TIN"):
        run_tiles(plan_tiles(job, tile_size=20))
    assert not list(tmp_path.glob("d_*")) and not list(tmp_path.glob("one*"))


def test_tolerance_with_lines_tiles_as_the_single_run(ahn, tmp_path):
    # --tolerance 5 cm and a hard line across the tiles with vertices 4 cm apart: each vertex
    # merges into the one before it if that one is kept (or into a point within 5 cm of it),
    # so whether it is kept depends on the parity of its place from where such a chain
    # starts, however far (a tile holding only the pieces near its window starts the chain
    # there); z averaged (duplicates mean); with a clip ring taking the surface z of the
    # merged points
    from tiles_support import write_las

    folder, inputs, hull = ahn
    xyz = _ground(inputs)
    (x0, y0), (x1, y1) = xyz[:, :2].min(axis=0), xyz[:, :2].max(axis=0)
    xs = np.arange(np.ceil(x0) + 2, np.floor(x1) - 2, 0.04)
    y = np.round(0.5 * (y0 + y1), 3) + 0.013
    dense = np.column_stack([xs, np.full(len(xs), y), 1.0 + 0.001 * np.arange(len(xs))])
    inner = shapely.box(x0 + 2, y0 + 2, x1 - 2, y1 - 2)
    options = {"breaklines": [_lines(tmp_path / "dense.geojson", hull, [dense])],
               "clip": _area(tmp_path / "area.geojson", inner, 1.0),
               "tolerance": 0.05, "duplicates": "mean", "classes": None,
               "crs": "EPSG:7415"}  # fmt: skip
    inputs = [write_las(tmp_path / "ground.las", xyz)]
    batch, one, cells, triangles = _tiled_and_single(tmp_path, inputs, options, tile_size=10.0)
    tin, n = one.tin, one.cloud.n_points
    on = tin.point_of_input[n : n + len(xs)]  # the line's vertices: fewer than one in two kept
    assert 0.2 * len(xs) < len(np.unique(on)) < 0.6 * len(xs) and tin.n_duplicates > 100
    assert cells > 4000 and triangles > 10000 and len(batch.named("done")) >= 20


def _ground(inputs) -> np.ndarray:
    """The class 2 points of the inputs."""
    out = []
    for path in inputs:
        las = laspy.read(path)
        out.append(np.column_stack([las.x, las.y, las.z])[np.asarray(las.classification) == 2])
    return np.concatenate(out)


def test_what_lines_in_tiles_cannot_do_yet_is_refused(ahn, tmp_path):
    folder, inputs, hull = ahn
    base = {"inputs": inputs, "outputs": [tmp_path / "d_{tile}.tif"], "res": 0.5}
    # --tolerance with lines taking the surface z, where a point lies within it of a hull
    # vertex (the one run's TIN of the merged points may have another hull): refused before
    # any tile, nothing written
    soft = _flat(tmp_path / "soft.geojson", hull, _diagonals(hull))
    plan = plan_tiles(tinbuild.Job(**base, classes=(2,), soft_breaklines=[soft], tolerance=0.5),
                      tile_size=20)  # fmt: skip
    with pytest.raises(ParameterError, match="within it of a vertex of the collection's") as err:
        run_tiles(plan)
    assert err.value.param == "tolerance" and not list(tmp_path.glob("d_*"))
    # a line beyond the points' hull: refused once the store knows the hull, nothing written
    x0, y0, x1, y1 = hull.bounds
    beyond = _lines(tmp_path / "beyond.geojson", shapely.box(x0 - 50, y0 - 50, x1 + 50, y1 + 50),
                    [np.array([[x0 - 10, y0, 1.0], [x1, y1, 2.0]])])  # fmt: skip
    plan = plan_tiles(tinbuild.Job(**base, classes=(2,), breaklines=[beyond]), tile_size=20)
    with pytest.raises(InputError, match="beyond the points' convex hull"):
        run_tiles(plan)
    assert not list(tmp_path.glob("d_*"))


def test_the_surface_z_of_a_vertex_is_the_same_in_any_tin_holding_its_triangle():
    # a tile's TIN holds the one run's triangle, stored from another corner (or the other
    # triangle of an edge): breaklines.surface_at gives the same bits (Tin.interpolate need not)
    from tinbuild import triangulate
    from tinbuild.breaklines import surface_at

    rng = np.random.default_rng(3)
    grid = np.array([[x, y] for x in range(12) for y in range(12)], np.float64)
    pts = np.column_stack([grid + rng.uniform(-0.2, 0.2, grid.shape) * (grid % 3 == 0),
                           rng.uniform(0, 5, len(grid))])  # fmt: skip
    far = np.column_stack([rng.uniform(-80, 90, (40, 2)), rng.uniform(0, 5, 40)])
    far = far[np.hypot(far[:, 0] - 5.5, far[:, 1] - 5.5) > 60]
    one, tile = triangulate(np.vstack([pts, far])), copy.copy(triangulate(pts[::-1].copy()))
    # the tile's triangles stored from their next corner (sides and neighbours turned alike)
    tile.triangles = np.ascontiguousarray(np.roll(tile.triangles, 1, axis=1))
    tile.neighbors = np.ascontiguousarray(np.roll(tile.neighbors, 1, axis=1))
    tile._surface = None
    inner = one.triangles[np.all(np.isin(one.triangles, np.arange(len(pts))), axis=1)]
    a, b = one.points[inner[:, 0], :2], one.points[inner[:, 1], :2]
    q = np.vstack([rng.uniform(3, 8, (300, 2)), 0.5 * (a + b)[::7], one.points[:20, :2]])
    near = np.all((q > 2.5) & (q < 8.5), axis=1)
    z1, z2 = surface_at(one, q[near]), surface_at(tile, q[near])
    assert np.isfinite(z1).all() and z1.tobytes() == z2.tobytes()
    plain = one.interpolate(q[near]), tile.interpolate(q[near])
    assert np.allclose(z1, plain[0], rtol=0, atol=1e-9)
    assert plain[0].tobytes() != plain[1].tobytes()  # (what the plain walk would have given)


def test_a_tiles_assembly_from_the_batchs_cut_and_z_is_the_single_runs():
    # breaklines.assemble in a tile: the lines cut at the store's hull ring and the z the batch
    # gave in surface_xy's order (whole lines and cut pieces interleaved), against the one run's
    # own cut and surface: the same points and segments, bit for bit
    from tinbuild import breaklines as bl
    from tinbuild import triangulate

    rng = np.random.default_rng(5)
    xy = np.vstack([[[0, 0], [10, 0], [10, 10], [0, 10], [0, 5]], rng.random((80, 2)) * 10])
    pts = np.column_stack([xy, np.sin(xy[:, 0]) + xy[:, 1]])
    nan = np.nan
    lines = [[[1, 1, nan], [4, 2, nan], [6, 6, nan]], [[5, 5, nan], [15, 5, nan], [15, 7, nan],
             [5, 7.5, nan]], [[20, 20, nan], [30, 30, nan]], [[2, 8, 1.0], [8, 8.5, 2.0]],
             [[-3, 3, nan], [13, 3.3, nan]], [[3, 3, nan], [3, 7, nan]]]  # fmt: skip
    sets = [bl.LineSet(path="a", kind="hard", lines=[np.array(v, float) for v in lines[:3]],
                       has_z=np.zeros(3, bool)),
            bl.LineSet(path="b", kind="soft", lines=[np.array(v, float) for v in lines[3:]],
                       has_z=np.array([True, False, False]))]  # fmt: skip
    tin = triangulate(pts)
    one = bl.assemble(pts, sets, surface=lambda: tin)
    jobs = bl.line_jobs(sets)
    ring = bl.hull_ring(pts[:, :2])  # (the store's: all the points, not the TIN's hull vertices)
    cut = bl.cut_lines(jobs, ring)
    assert cut.outside == [1, 2, 4] and (cut.cut, cut.dropped) == (2, 1)
    z = bl.surface_at(tin, bl.surface_xy(jobs, cut))
    tile = bl.assemble(pts, sets, surface_z=z, hull=ring, cut=cut.outside, near=False)
    assert one.points.tobytes() == tile.points.tobytes()
    assert one.segments.tobytes() == tile.segments.tobytes()
    assert list(one.kinds) == list(tile.kinds) and one.warnings == tile.warnings
    assert np.isfinite(one.points[:, 2]).all() and one.lines_cut == 2
