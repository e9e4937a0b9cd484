"""Hydro-flattening with tiles (issue 24, item 3; issue 21, item 2): ``--flatten`` with the level
from the shorelines and with ``--flatten-z``, in tiles of ``--tile-size``, ``--each`` and on a
Dask cluster, against the single run on real lidar -- DEM cells bit for bit and the TIN's
triangles exactly once, every tile certified -- with water across tile borders, over a corner
of the tiling and beyond the collection's hull, with ``--concavity`` and ``--max-edge auto``,
other breaklines and ``--clip``, ``--tolerance``, ``--to-crs``, ``--skip-existing`` and contours;
and what is refused."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import shapely

import tinbuild
from tiles_support import (
    DATA,
    assert_same_dem,
    assert_same_triangles,
    cut_las,
    mosaic,
    tiled_and_single,
    triangles_of,
    written,
)
from tinbuild.collection import batch_report, plan_tiles, run_tile, run_tiles, stored
from tinbuild.errors import InputError

SAMPLE = Path(__file__).resolve().parent.parent / "sample_data"
CANAL = str(SAMPLE / "ahn_canal.geojson")  # one polygon, a level field; crosses the hull
WATER = str(SAMPLE / "autzen_water.geojson")  # a river with an island, and a pond
SRC = Path(__file__).resolve().parent.parent / "src"


@pytest.fixture(scope="module")
def ahn(tmp_path_factory):
    """ahn_small.laz (TU Delft campus, EPSG:7415) cut into 20 m files."""
    folder = tmp_path_factory.mktemp("ahn_flat")
    return folder, cut_las(DATA / "ahn_small.laz", folder, 20.0)


def _flat_in_tiles(folder, body) -> dict:
    """How many of the tiles' triangles lie flat at the body's level, by tile file."""
    out = {}
    for path in written(folder / "tiles" / "t_*.gpkg"):
        n = sum(all(v[2] == body.level for v in t) for t in triangles_of(path))
        if n:
            out[os.path.basename(path)] = n
    return out


@pytest.mark.parametrize("level", ["shoreline", "field"])
def test_the_canal_across_tile_borders_tiles_as_the_single_run(ahn, level):
    # the canal crosses the border x = 85720 of the 20 m tiling and runs out of the
    # collection's hull (its crossings with the hull's sides are vertices of the water's area)
    folder, inputs = ahn
    # with the trimming: the peel (--concavity) and the automatic length (from a first pass
    # over the TIN with its shores at their levels) leave the water's triangles
    options = {"classes": (2, 9), "res": 0.5, "flatten": CANAL, "concavity": 3.0}
    if level == "field":
        options.update(flatten_z="level", concavity=None, max_edge="auto")
    jobs = 2 if level == "field" else 1
    plan, batch, one, cells, triangles = tiled_and_single(folder, inputs, options, 20.0, jobs)
    (body,) = one.flatten.bodies
    assert body.source == level and body.points_dropped > 500 and body.triangles >= 8
    assert cells > 3000 and triangles > 30000
    x0, _, x1, _ = body.area.bounds
    assert x0 < 85720.0 < x1 and body.area.area < 0.1 * body.shape.area
    # the water's flat triangles are in the tiles on both sides, each written once
    flat = _flat_in_tiles(folder, body)
    assert len(flat) >= 2 and sum(flat.values()) == body.triangles, flat
    # the shoreline level is the batch's piece (a first pass); flatten_z needs none
    assert ("water_level" in batch.pieces) == (level == "shoreline")
    assert ("auto_length" in batch.pieces) == (level == "field")
    assert batch.first_pass and not one.keep.all() and one.keep[body.flat].all()
    # the batch report's flatten section is the one run's: levels, areas, points dropped and
    # triangles made flat summed over the cores
    assert batch_report(batch)["flatten"] == one.report["flatten"]


def test_autzen_river_with_an_island_and_a_pond_tiles_as_the_single_run(tmp_path):
    # two water bodies, their levels from their whole shorelines (the river's runs out of the
    # collection's hull; its island's shore counts too), 24 tiles of 200 ft in two workers
    options = {"classes": (2,), "res": 3.0, "flatten": WATER}
    plan, batch, one, cells, triangles = tiled_and_single(
        tmp_path, [str(DATA / "autzen_trim.laz")], options, 200.0, jobs=2
    )
    river, pond = one.flatten.bodies
    assert [b.source for b in (river, pond)] == ["shoreline", "shoreline"]
    assert len(river.area.interiors) == 1 and river.triangles > 0 and pond.triangles > 0
    # the river covers two corners of the 200 ft tiling and runs out of the collection's hull
    assert river.area.contains(shapely.multipoints([(636200, 849400), (636400, 849400)]))
    assert river.shape.bounds[0] < river.area.bounds[0]
    assert len(_flat_in_tiles(tmp_path, river)) >= 6
    assert batch_report(batch)["flatten"] == one.report["flatten"]
    assert cells > 50000 and triangles > 40000


def test_command_each_and_the_level_once_for_the_batch(cli, ahn, tmp_path):
    # --each: one tile per file (their extents leave gaps: the cells and triangles there are
    # written by no tile); what the tiles write is the one run's, once
    folder, inputs = ahn
    args = ["--classes", "2,9", "--res", "0.5", "--tap", "--flatten", CANAL]
    (tmp_path / "d").mkdir()
    r = cli.run(*inputs, "-o", "d/{stem}.tif", "-o", "d/{stem}.gpkg", "--each", "-v", *args,
                cwd=tmp_path)  # fmt: skip
    assert "0 failed; " in r.stderr and "certified" in r.stderr
    said = [ln for ln in r.stderr.splitlines() if "levels of 1 water body(ies)" in ln]
    assert len(said) == 1
    cli.run(*inputs, "-o", "one.tif", "-o", "one.gpkg", "--report", "r.json", *args,
            cwd=tmp_path)  # fmt: skip
    level = json.loads((tmp_path / "r.json").read_text())["flatten"]["water_bodies"][0]["level"]
    assert f"{level:.12g}" in said[0]
    full, got, count, nodata = mosaic(tmp_path / "one.tif", written(tmp_path / "d" / "*.tif"))
    assert count.max() <= 1
    covered = count == 1
    assert covered.sum() > 3000
    assert got[covered].astype(full.dtype).tobytes() == full[covered].tobytes()
    assert (full[covered] == np.float32(level)).sum() > 100  # the water's cells among them
    tiles = [t for p in written(tmp_path / "d" / "*.gpkg") for t in triangles_of(p)]
    assert len(tiles) == len(set(tiles)) and set(tiles) <= set(triangles_of(tmp_path / "one.gpkg"))
    assert sum(all(v[2] == level for v in t) for t in tiles) >= 8


def test_on_a_dask_cluster_as_the_single_run(ahn, tmp_path):
    # the water and the first pass for the level run on the cluster's workers too
    distributed = pytest.importorskip("distributed")
    folder, inputs = ahn
    env = {"PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")])}
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None, env=env) as cluster:  # fmt: skip
        options = {"classes": (2, 9), "res": 0.5, "flatten": CANAL}
        _, batch, one, _, _ = tiled_and_single(tmp_path, inputs, options, 20.0,
                                                scheduler=cluster.scheduler_address)  # fmt: skip
    assert batch.first_pass and one.flatten.bodies[0].triangles >= 8


def _geojson(path, geometries) -> str:
    crs = {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::7415"}}
    features = [{"type": "Feature", "properties": {}, "geometry": g} for g in geometries]
    path.write_text(json.dumps({"type": "FeatureCollection", "crs": crs, "features": features}))
    return str(path)


@pytest.mark.parametrize("level", ["shoreline", "field"])
def test_breaklines_and_a_clip_through_the_water_tile_as_the_single_run(ahn, tmp_path, level):
    # a road with z with two vertices in the canal (where it meets the collection's hull), a
    # path without z across it, and (shoreline levels) a clip edge through it, (flatten_z)
    # --tolerance: the line
    # vertices in the water and the lines' crossings with the shore take the level through the
    # flat triangles, in the tiles as in the single run; the lines without z are cut at the
    # hull of the points outside the water (the surface they take z from), which the canal
    # notches
    folder, inputs = ahn
    road = [[85709, 447230, 1.0], [85714, 447207.0, 0.2], [85724, 447200.9, 0.3],
            [85736, 447215, 1.2]]  # fmt: skip
    path = [[85703, 447222], [85718, 447204.6], [85732, 447230]]
    lines = [{"type": "LineString", "coordinates": c} for c in (road, path)]
    options = {"classes": (2,), "res": 0.5, "flatten": CANAL,
               "breaklines": [_geojson(tmp_path / "road.geojson", lines[:1])],
               "soft_breaklines": [_geojson(tmp_path / "path.geojson", lines[1:])]}  # fmt: skip
    if level == "shoreline":  # (and the automatic length of the TIN with the lines and shores)
        box = shapely.geometry.mapping(shapely.box(85695, 447190, 85727, 447250))
        options.update(clip=_geojson(tmp_path / "clip.geojson", [box]), concavity="auto")
    else:  # (and the points and line vertices merged within 5 cm, in chains across tiles)
        options.update(flatten_z="level", tolerance=0.05, duplicates="mean")
    _, batch, one, cells, triangles = tiled_and_single(tmp_path, inputs, options, 20.0)
    (body,) = one.flatten.bodies
    tin = one.tin
    wet = tin.points[shapely.contains_xy(body.area, tin.points[:, 0], tin.points[:, 1])]
    assert (wet[:, 2] == body.level).all()
    xy = {tuple(p) for p in wet[:, :2].tolist()}
    assert {(85714.0, 447207.0), (85724.0, 447200.9)} <= xy  # the road's, not at their z
    # the crossings with the water's edge (two 4 cm apart merge within 5 cm)
    assert len(xy) >= (8 if level == "shoreline" else 5)
    assert one.tin.stats.crossing_points > 0 and batch.first_pass
    clipped = one.trim_report is not None and one.trim_report.removed_clip > 0
    assert clipped == (level == "shoreline")
    assert (tin.n_duplicates > 500) == (level == "field")
    if level == "shoreline":  # the levels and the lines' z first, then the length over them
        assert list(batch.pieces) == ["line_z", "water_level", "auto_length"]
        assert one.trim_report.removed_concavity > 0 and one.trim_report.concavity_auto
    assert batch_report(batch)["flatten"] == one.report["flatten"]
    assert cells > 3000 and triangles > 20000


def _segments(paths) -> list:
    """The contour segments of GeoPackage TINs (each its two (x, y, z) ends, unordered)."""
    import fiona

    out = []
    for path in paths:
        with fiona.open(path, layer="contours") as src:
            for f in src:
                c = [tuple(q) for q in f.geometry["coordinates"]]
                out.extend(frozenset(pair) for pair in zip(c[:-1], c[1:], strict=True))
    return out


def test_contours_around_the_water_at_a_level_tile_as_the_single_run(ahn, tmp_path):
    # contours every 15 cm and the canal at -0.45, a level: the flat water is a plateau at a
    # contour level, outlined where it meets lower ground; the tiles' contour segments are the
    # single run's, each written once
    folder, inputs = ahn
    options = {"classes": (2,), "res": 0.5, "flatten": CANAL, "flatten_z": "level",
               "contours": 0.15}  # fmt: skip
    _, batch, one, cells, triangles = tiled_and_single(tmp_path, inputs, options, 20.0)
    tiles = _segments(written(tmp_path / "tiles" / "t_*.gpkg"))
    full = _segments([tmp_path / "full.gpkg"])
    assert len(tiles) == len(set(tiles)) and set(tiles) == set(full) and len(full) > 1000
    # the lowest contour runs between the shore at -0.45 and the ground around it
    (body,) = one.flatten.bodies
    low = [
        shapely.LineString([q[:2] for q in seg]) for seg in full if min(q[2] for q in seg) < -0.2
    ]
    assert low and max(shapely.distance(body.area, g) for g in low) < 1.0


def test_to_crs_with_flatten_tiles_as_the_single_run(ahn, tmp_path):
    # RD New + NAP to UTM 31N: the water polygons (in RD) are reprojected to the target CRS
    # once for the batch, the tiles cut in UTM; the shoreline level from the first pass
    folder, inputs = ahn
    options = {"classes": (2,), "res": 0.5, "flatten": CANAL, "to_crs": "EPSG:32631"}
    plan, batch, one, cells, triangles = tiled_and_single(tmp_path, inputs, options, 20.0)
    (body,) = one.flatten.bodies
    assert one.cloud.crs.to_epsg() == 32631 and 5e5 < plan.tiles[0].core[0] < 1e6
    assert body.source == "shoreline" and body.triangles >= 8 and "water_level" in batch.pieces
    assert batch_report(batch)["flatten"] == one.report["flatten"]


def test_skip_existing_with_flatten_redoes_the_missing_tiles_as_the_single_run(ahn, tmp_path):
    # a tile's outputs removed: the batch again with skip_existing takes the levels again (a
    # first pass over the whole collection) and writes that tile as the single run's
    folder, inputs = ahn
    options = {"classes": (2,), "res": 0.5, "flatten": CANAL}
    plan, batch, one, *_ = tiled_and_single(tmp_path, inputs, options, 20.0)
    flat = _flat_in_tiles(tmp_path, one.flatten.bodies[0])
    name = max(flat, key=flat.get)[len("t_") : -len(".gpkg")]  # the tile with the most water
    tiles = tmp_path / "tiles"
    before = {p: Path(p).stat().st_mtime_ns for p in written(tiles / "*")}
    for ext in (".tif", ".gpkg"):
        os.unlink(tiles / f"{'d' if ext == '.tif' else 't'}_{name}{ext}")
    again = run_tiles(plan_tiles(plan.job.replace(skip_existing=True), tile_size=20))
    # (and a tile whose core owns no triangle wrote its DEM only: it is run for its TIN again)
    assert again.named("done") == [name] and again.uncertified == []
    assert len(again.named("skipped")) + len(again.plan.kept) == len(batch.named("done")) - 1
    assert "water_level" in again.pieces
    for p, t in before.items():  # the others untouched
        if name not in p:
            assert Path(p).stat().st_mtime_ns == t
    assert_same_dem(tmp_path / "full.tif", written(tiles / "d_*.tif"))
    assert_same_triangles(tmp_path / "full.gpkg", written(tiles / "t_*.gpkg"))


def test_what_flatten_in_tiles_cannot_do_is_refused(ahn, tmp_path):
    folder, inputs = ahn
    crs = {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::7415"}}
    base = {"inputs": inputs, "outputs": [tmp_path / "d_{tile}.tif"], "res": 0.5, "flatten": CANAL}
    # water that misses the collection: the one run's error, once the store knows the hull;
    # nothing written
    far = tmp_path / "far.geojson"
    box = shapely.geometry.mapping(shapely.box(85000, 446000, 85010, 446010))
    far.write_text(json.dumps({"type": "FeatureCollection", "crs": crs, "features": [
        {"type": "Feature", "properties": {}, "geometry": box}]}))  # fmt: skip
    plan = plan_tiles(tinbuild.Job(**{**base, "flatten": str(far)}, classes=(2,)), tile_size=20)
    with pytest.raises(InputError, match="none of its 1 polygon.s. overlaps the points"):
        run_tiles(plan)
    assert not list(tmp_path.glob("d_*"))
    # a tile run on its own (stored, run_tile) has no water of the batch: an error, not the
    # tile's own water (cut to its points, its own levels)
    plan = plan_tiles(tinbuild.Job(**base, classes=(2,)), tile_size=20)
    with stored(plan) as (plan, _):
        s = run_tile(plan.tiles[0])
    assert s["status"] == "failed" and "run it with run_tiles" in s["error"]
    assert not list(tmp_path.glob("d_*"))


def test_the_shore_level_is_the_same_bits_whichever_corner_a_tin_stores_first():
    # a tile's TIN holds the one run's triangles, stored from another corner: the lowest along
    # a shore over them is the same bits (the plane from the triangle's lowest corner), and
    # over a part of the triangles, the lowest of the parts is the whole's
    import copy

    from tinbuild.flatten import WaterBody, lowest_along_shores

    rng = np.random.default_rng(11)
    xyz = np.column_stack([rng.random((300, 2)) * 100 + [4e5, 5e6], rng.random(300) * 7])
    one = tinbuild.triangulate(xyz)
    turned = copy.copy(one)
    turned.triangles = np.ascontiguousarray(np.roll(one.triangles, 1, axis=1))
    turned.neighbors = np.ascontiguousarray(np.roll(one.neighbors, 1, axis=1))
    angle = np.linspace(0, 2 * np.pi, 41)
    ring = np.column_stack([4e5 + 50 + 37 * np.cos(angle), 5e6 + 50 + 29 * np.sin(angle)])
    ring[-1] = ring[0]
    body = WaterBody(index=0, features=(0,), shape=shapely.Polygon(ring), area=True)
    whole = lowest_along_shores(one, [body])
    assert np.isfinite(whole).all()
    assert lowest_along_shores(turned, [body]).tobytes() == whole.tobytes()
    centroid = one.points[one.triangles][:, :, 0].mean(axis=1)
    west = centroid < 4e5 + 50
    parts = [lowest_along_shores(t, [body], use=m) for t, m in ((one, west), (turned, ~west))]
    assert np.fmin(*parts).tobytes() == whole.tobytes() and np.isfinite(parts).all()
