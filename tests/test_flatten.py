"""Hydro-flattening (--flatten, --flatten-z; tinbuild.flatten and kernels/along.py): real lidar
and survey points with water polygons drawn over them (sample_data/README.md), the
lowest ground along a shoreline against a hand-computed case and dense sampling, the water
bodies' rules, the errors."""

import json
import math
import os

import numpy as np
import pytest
import rasterio
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

import tinbuild
from scenes import write_lines
from tinbuild import Job, run
from tinbuild.errors import InputError, ParameterError
from tinbuild.flatten import points_hull, water_bodies

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data")
AHN = os.path.join(DATA, "ahn_small.laz")
AUTZEN = os.path.join(DATA, "autzen_trim.laz")
MEUSE = os.path.join(os.path.dirname(os.path.dirname(DATA)), "sample_data", "meuse.csv")
SAMPLE = os.path.join(os.path.dirname(os.path.dirname(DATA)), "sample_data")
CANAL = os.path.join(SAMPLE, "ahn_canal.geojson")
WATER = os.path.join(SAMPLE, "autzen_water.geojson")
OXBOW = os.path.join(SAMPLE, "meuse_oxbow.geojson")


def polygons(path):
    with open(path) as f:
        return [shapely.geometry.shape(feat["geometry"]) for feat in json.load(f)["features"]]


def read_points(path, classes):
    import laspy

    las = laspy.read(path)
    keep = np.isin(np.asarray(las.classification), classes)
    return np.column_stack([las.x, las.y, las.z])[keep]


def lowest_by_sampling(tin, ring, step):
    """The TIN's surface along a ring sampled every ``step`` (and at its vertices)."""
    xy = [ring[:1]]
    for a, b in zip(ring[:-1], ring[1:], strict=True):
        k = max(1, int(math.ceil(np.hypot(*(b - a)) / step)))
        xy.append(a + (b - a) * (np.arange(1, k + 1)[:, None] / k))
    z = tin.interpolate(np.vstack(xy))
    return np.nanmin(z) if np.isfinite(z).any() else np.nan


# --- the lowest ground along a segment ---------------------------------------------------------


def _low_point_tin():
    """A square with a low centre: z 10 at the corners, 0 at (5, 5)."""
    return tinbuild.triangulate([[0, 0, 10], [10, 0, 10], [10, 10, 10], [0, 10, 10], [5, 5, 0]])


def _lowest(tin, line):
    from tinbuild.flatten import WaterBody, shoreline_levels

    ring = np.asarray(line, dtype=float)
    body = WaterBody(index=0, features=(0,), shape=shapely.Polygon(ring), area=True)
    shoreline_levels(tin, [body])
    return body.level


def test_the_lowest_ground_is_where_the_shore_crosses_an_edge_not_at_its_vertices():
    """Along y = 4 from x = 1 to 9 the surface is 8 at both ends and 2 between the crossings
    of the edges (0,0)-(5,5) and (10,0)-(5,5): the vertices alone would say 8."""
    tin = _low_point_tin()
    assert _lowest(tin, [(1, 4), (9, 4), (9, 3), (1, 3), (1, 4)]) == pytest.approx(2.0, abs=1e-12)
    assert tin.interpolate([[1, 4], [9, 4]]).tolist() == pytest.approx([8.0, 8.0])


def test_a_shore_through_a_vertex_meets_it_and_one_outside_the_tin_still_counts_inside():
    tin = _low_point_tin()
    # through the low vertex (5, 5): 0 there
    assert _lowest(tin, [(1, 5), (9, 5), (9, 6), (1, 6), (1, 5)]) == pytest.approx(0.0, abs=1e-12)
    # every ring vertex outside the TIN: the segments crossing it (hull triangles) still count
    assert _lowest(tin, [(-5, 4), (15, 4), (15, 30), (-5, 30), (-5, 4)]) == pytest.approx(
        2.0, abs=1e-12
    )
    with pytest.raises(InputError, match="has no ground around it"):
        _lowest(tin, [(20, 20), (30, 20), (30, 30), (20, 20)])


@pytest.mark.parametrize("scale, offset", [(1.0, 1e10), (1e-9, 0.0), (1e9, 0.0), (3e-3, 4e5)])
def test_the_lowest_ground_with_coordinates_scaled_and_offset(scale, offset):
    """The hand-computed case (2.0 between two edge crossings) at 1e10 and at tiny and huge
    scales (the TIN's kernels then work on power-of-two scaled coordinates)."""
    pts = np.array([[0, 0, 10], [10, 0, 10], [10, 10, 10], [0, 10, 10], [5, 5, 0]], float)
    pts[:, :2] = pts[:, :2] * scale + offset
    tin = tinbuild.triangulate(pts)
    ring = np.array([(1, 4), (9, 4), (9, 3), (1, 3), (1, 4)], float) * scale + offset
    assert _lowest(tin, ring) == pytest.approx(2.0, abs=1e-6)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), angle=st.floats(0, 2 * math.pi))
def test_the_lowest_ground_is_at_or_below_dense_samples_and_close_to_them(seed, angle):
    rng = np.random.default_rng(seed)
    xyz = np.column_stack([rng.random((60, 2)) * 100 + [4e5, 5e6], rng.random(60) * 20])
    tin = tinbuild.triangulate(xyz)
    c = np.array([4e5 + 50, 5e6 + 50])
    ring = c + 40 * np.column_stack([np.cos(angle + np.arange(6)), np.sin(angle + np.arange(6))])
    ring = np.vstack([ring, ring[:1]])
    low = _lowest(tin, ring)
    sampled = lowest_by_sampling(tin, ring, 0.01)
    assert low <= sampled + 1e-9
    steepest = float(np.tan(np.radians(_slopes(tin))).max())
    assert sampled - low <= 0.01 * steepest + 1e-9


def _slopes(tin):
    from tinbuild.attributes import facet_normals, slope_from_normals

    nx, ny, nz = facet_normals(tin.points, tin.triangles)
    return slope_from_normals(nx, ny, nz, 1.0, 1.0)[0]


def test_long_shores_go_in_batches_with_the_same_level(monkeypatch):
    import tinbuild.flatten as fl

    rng = np.random.default_rng(8)
    tin = tinbuild.triangulate(np.column_stack([rng.random((400, 2)) * 100, rng.random(400)]))
    angle = np.linspace(0, 2 * np.pi, 301)
    ring = np.column_stack([50 + 40 * np.cos(angle), 50 + 30 * np.sin(angle)])
    ring[-1] = ring[0]
    whole = _lowest(tin, ring)
    monkeypatch.setattr(fl, "SEGMENTS_PER_CALL", 7)
    assert _lowest(tin, ring) == whole


# --- water bodies ----------------------------------------------------------------------------


def test_polygons_that_touch_are_one_water_body_and_must_share_a_level():
    a = shapely.box(0, 0, 1, 1)
    b = shapely.box(1, 0, 2, 1)  # shares a side with a
    c = shapely.box(2, 1, 3, 2)  # touches b at the point (2, 1)
    d = shapely.box(5, 5, 6, 6)
    bodies = water_bodies([a, b, c, d])
    assert [x.features for x in bodies] == [(0, 1, 2), (3,)]
    assert bodies[0].shape.area == pytest.approx(3.0)
    with pytest.raises(InputError, match=r"features 1 and 2 overlap or touch .* 2 and 3"):
        water_bodies([a, b, c], levels=[2.0, 2.0, 3.0], field="level")
    same = water_bodies([a, b, c, d], levels=[2, 2, 2, 7], field="level")
    assert [(x.level, x.source) for x in same] == [(2.0, "field"), (7.0, "field")]


def test_the_points_hull_is_the_convex_hull():
    rng = np.random.default_rng(4)
    for xy in (rng.random((5000, 2)) * [300, 100] + [1e6, 2e6],
               np.mgrid[0:40, 0:30].reshape(2, -1).T * 0.5):  # fmt: skip
        assert points_hull(xy).equals(shapely.convex_hull(shapely.multipoints(xy)))


# --- real data ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def canal_run(tmp_path_factory):
    """ahn_small (ground and water) flattened by the canal along its south-west side."""
    out = tmp_path_factory.mktemp("canal")
    common = dict(inputs=[AHN], classes=[2, 9], res=0.5, tap=True)
    flat = run(Job(outputs=[out / "flat.tif", out / "flat.gpkg"], flatten=CANAL, verify=True,
                   max_edge=1.5, report=out / "r.json", **common))  # fmt: skip
    plain = run(Job(outputs=[out / "plain.tif"], **common))
    return out, flat, plain


def test_the_canal_drops_its_points_and_is_flat_at_the_lowest_shore_ground(canal_run):
    out, flat, plain = canal_run
    xyz = read_points(AHN, [2, 9])
    (canal,) = polygons(CANAL)
    hull = shapely.convex_hull(shapely.multipoints(xyz[:, :2]))
    # the water: the canal cut to the points' hull, its crossings with the hull's sides moved
    # onto or just outside them (so that the TIN's hull passes through them)
    water = flat.flatten.bodies[0].area
    given = {tuple(c) for c in shapely.get_coordinates([hull, canal]).tolist()}
    crossings = [c for c in shapely.get_coordinates(water).tolist() if tuple(c) not in given]
    assert len(crossings) == 2  # where the north shore enters and leaves the hull
    for c in crossings:
        assert not shapely.contains_xy(hull, *c) and hull.exterior.distance(shapely.Point(c)) < 1e-9
    cut = shapely.intersection(canal, hull)
    assert shapely.symmetric_difference(cut, water).area < 1e-6
    inside = shapely.intersects_xy(water, xyz[:, 0], xyz[:, 1])
    report = json.loads((out / "r.json").read_text())["flatten"]
    (body,) = report["water_bodies"]
    assert body["points_dropped"] == report["points_dropped"] == int(inside.sum()) > 500
    assert body["level_from"] == "shoreline" and body["area"] == pytest.approx(water.area)
    # the level: the lowest of the TIN of the points left, along the canal's whole ring
    left = tinbuild.triangulate(xyz[~inside])
    ring = shapely.get_coordinates(canal.exterior)
    assert body["level"] <= lowest_by_sampling(left, ring, 0.005) + 1e-9
    assert lowest_by_sampling(left, ring, 0.005) - body["level"] < 0.005
    tin = flat.tin
    # no TIN vertex strictly inside the water; every triangle inside is flat at the level
    assert not shapely.contains_xy(water, tin.points[:, 0], tin.points[:, 1]).any()
    c = tin.points[tin.triangles][:, :, :2].mean(axis=1)
    wet = shapely.contains_xy(water, c[:, 0], c[:, 1])
    assert wet.sum() == body["triangles"] > 0
    assert (tin.points[tin.triangles[wet], 2] == body["level"]).all()
    # --max-edge 1.5 keeps them (they span the canal), and drops long triangles elsewhere
    assert flat.keep[wet].all() and not flat.keep.all()
    with rasterio.open(out / "flat.tif") as f, rasterio.open(out / "plain.tif") as p:
        assert f.transform == p.transform and f.shape == p.shape  # the same extent
        a, b = f.read(1), p.read(1)
        rows, cols = np.indices(a.shape)
        x, y = f.xy(rows.ravel(), cols.ravel())
        cells = shapely.contains_xy(water, np.asarray(x), np.asarray(y)).reshape(a.shape)
    assert (a[cells] == np.float32(body["level"])).all() and cells.sum() > 150
    assert (b[cells] != a[cells]).mean() > 0.9  # the ground inside was not flat
    # far from the canal the DEM did not change
    far = ~shapely.dwithin(water, shapely.points(np.asarray(x), np.asarray(y)), 3.0)
    far = far.reshape(a.shape) & (b != -9999) & (a != -9999)
    assert far.sum() > 2000 and np.array_equal(a[far], b[far])


def test_the_shoreline_is_hard_edges_at_the_level_in_the_geopackage(canal_run):
    import fiona

    out, flat, _ = canal_run
    level = flat.report["flatten"]["water_bodies"][0]["level"]
    with fiona.open(out / "flat.gpkg", layer="edges") as src:
        hard = [f for f in src if f.properties["constraint"] == "hard"]
    assert len(hard) >= 10
    z = np.array([c[2] for f in hard for c in f.geometry.coordinates])
    assert (z == level).all()
    with fiona.open(out / "flat.gpkg", layer="nodes") as src:
        nodes = [(f.properties["input_id"], f.geometry.coordinates) for f in src]
    # the nodes' input ids are rows of the points read (the water's rows are not among them)
    xyz = read_points(AHN, [2, 9])
    water = flat.flatten.bodies[0].area
    ids = np.array([i for i, _ in nodes])
    at = np.array([c for _, c in nodes])
    rows = ids >= 0
    assert rows.sum() >= len(xyz) - flat.report["flatten"]["points_dropped"] - 1  # 1 duplicate
    assert np.array_equal(xyz[ids[rows]], at[rows])
    assert not shapely.intersects_xy(water, xyz[ids[rows], 0], xyz[ids[rows], 1]).any()


def test_autzen_river_with_an_island_and_a_pond_levels_from_the_field(tmp_path, cli):
    """The command: two water bodies with their --flatten-z levels; the island keeps its
    ground; contours never cross the water."""
    r = cli.run(AUTZEN, "--classes", "2", "-o", "tin.gpkg", "-o", "dem.tif", "--res", "3",
                "--flatten", WATER, "--flatten-z", "level", "--contours", "1", "--report",
                "r.json", cwd=tmp_path)  # fmt: skip
    assert "Error" not in r.output
    rep = json.loads((tmp_path / "r.json").read_text())["flatten"]
    assert [(b["features"], b["level"], b["level_from"]) for b in rep["water_bodies"]] == [
        ([0], 408.0, "field"),
        ([1], 410.5, "field"),
    ]
    river, pond = polygons(WATER)
    island = shapely.Polygon(river.interiors[0])
    xyz = read_points(AUTZEN, [2])
    on_island = shapely.contains_xy(island, xyz[:, 0], xyz[:, 1])
    assert on_island.sum() > 10
    import fiona

    with fiona.open(tmp_path / "tin.gpkg", layer="nodes") as src:
        nodes = {tuple(f.geometry.coordinates) for f in src}
    assert all(tuple(p) in nodes for p in xyz[on_island])  # with their own z
    with rasterio.open(tmp_path / "dem.tif") as ds:
        dem = ds.read(1)
        rows, cols = np.indices(dem.shape)
        x, y = (np.asarray(v).reshape(dem.shape) for v in ds.xy(rows.ravel(), cols.ravel()))
    in_river = shapely.contains_xy(river, x, y) & (dem != -9999)
    in_pond = shapely.contains_xy(pond, x, y)
    assert (dem[in_river] == 408.0).all() and (dem[in_pond] == np.float32(410.5)).all()
    # the island's cells keep the ground: its points' surface, not the water's level
    island_cells = shapely.contains_xy(island.buffer(-3), x, y)
    assert island_cells.sum() > 10 and (dem[island_cells] > 408.05).all()
    with fiona.open(tmp_path / "tin.gpkg", layer="contours") as src:
        lines = [shapely.geometry.shape(f.geometry) for f in src]
    assert lines
    wet = shapely.union_all([river, pond]).buffer(-0.01)
    assert not any(shapely.intersects(wet, line) for line in lines)


def test_a_breakline_across_the_water_and_points_merged_at_the_shore_leave_it_flat(tmp_path):
    """A breakline with its own z across the canal, and --tolerance (points within it of a
    shore vertex merged with it, the point's z kept: sloped triangles were left in the water;
    now such points are dropped with the water's): every triangle inside the water has the
    level at its corners; the breakline keeps its z on land."""
    (canal,) = polygons(CANAL)
    across = [(85712.0, 447220.0, 3.0), (85704.0, 447196.0, -2.0)]  # crosses the canal
    write_lines(tmp_path / "road.gpkg", [across], "EPSG:7415")
    for extra in ({"breaklines": [tmp_path / "road.gpkg"]}, {"tolerance": 0.2}):
        r = run(Job(inputs=[AHN], classes=[2, 9], outputs=[tmp_path / "t.gpkg"], flatten=CANAL,
                    overwrite=True, verify=True, **extra))  # fmt: skip
        water = r.flatten.bodies[0].area
        tin = r.tin
        c = tin.points[tin.triangles][:, :, :2].mean(axis=1)
        wet = shapely.contains_xy(water, c[:, 0], c[:, 1])
        assert wet.sum() > 4
        assert (tin.points[tin.triangles[wet], 2] == r.flatten.bodies[0].level).all(), extra
        if "breaklines" in extra:
            on_land = np.flatnonzero((tin.points[:, :2] == across[0][:2]).all(axis=1))
            assert len(on_land) == 1 and tin.points[on_land[0], 2] == 3.0


def test_meuse_oxbow_survey_points_plain_python_and_compiled_alike(tmp_path):
    """155 survey points (the kernels run as plain Python) and the same job compiled: the same
    level and the same TIN bit for bit."""
    runs = [run(Job(inputs=[MEUSE], outputs=[tmp_path / f"{k}.gpkg"], flatten=OXBOW,
                    kernels=k)) for k in ("python", "numba")]  # fmt: skip
    a, b = (r.report["flatten"]["water_bodies"][0] for r in runs)
    assert a == b and a["points_dropped"] >= 3 and a["level_from"] == "shoreline"
    assert np.array_equal(runs[0].tin.points, runs[1].tin.points)
    assert np.array_equal(runs[0].tin.triangles, runs[1].tin.triangles)
    # the level: the lowest of the TIN of the points left along the oxbow's shore
    (oxbow,) = polygons(OXBOW)
    xyz = np.loadtxt(MEUSE, delimiter=",", skiprows=1, usecols=(0, 1, 6))
    left = tinbuild.triangulate(xyz[~shapely.intersects_xy(oxbow, xyz[:, 0], xyz[:, 1])])
    ring = shapely.get_coordinates(oxbow.exterior)
    assert 0 <= lowest_by_sampling(left, ring, 0.01) - a["level"] < 1e-3


# --- errors ----------------------------------------------------------------------------------


def _one_error_line(result):
    """The one error line (a data error prints nothing else; a usage error adds click's usage
    lines)."""
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("Error: ")]
    assert len(errors) == 1 and "Traceback" not in result.output, result.output
    if result.exit_code == 1:
        assert lines == errors, result.output
    return errors[0]


@pytest.mark.parametrize(
    "extra, code, message",
    [
        (["--flatten", "lines.gpkg"], 1, "feature 0 is a linestring, not a polygon"),
        (["--flatten", CANAL, "--flatten-z", "depth"], 1,
         "has no attribute 'depth' (its attributes: name, level)"),
        (["--flatten", CANAL, "--flatten-z", "name"], 1, "has name = 'canal', not a number"),
        (["--flatten-z", "level"], 2, "names an attribute of the --flatten polygons"),
        (["--flatten", "far.geojson"], 1, "none of its 1 polygon(s) overlaps the points"),
        (["--flatten", "all.geojson"], 1, "point(s) left outside the water"),
        (["--flatten", "missing.gpkg"], 1, "--flatten file not found: missing.gpkg"),
        (["--flatten", CANAL, "--value", "intensity"], 2, "cannot be combined with --value"),
    ],
)  # fmt: skip
def test_bad_flatten_input_is_one_line_and_nothing_written(tmp_path, cli, extra, code, message):
    write_lines(tmp_path / "lines.gpkg", [[(85700, 447200), (85720, 447220)]], "EPSG:7415", False)
    for name, box in (("far", (5.0, 52.0, 5.1, 52.1)), ("all", (85600, 447100, 85800, 447300))):
        crs = "EPSG:4326" if name == "far" else "EPSG:7415"
        geo = {
            "type": "FeatureCollection",
            "crs": {"type": "name", "properties": {"name": crs}},
            "features": [
                {
                    "type": "Feature",
                    "properties": {},
                    "geometry": shapely.geometry.mapping(shapely.box(*box)),
                }
            ],
        }
        (tmp_path / f"{name}.geojson").write_text(json.dumps(geo))  # fmt: skip
    before = sorted(os.listdir(tmp_path))
    r = cli.run(AHN, "--classes", "2", "-o", "dem.tif", "-o", "tin.gpkg", "--res", "1", *extra,
                cwd=tmp_path, code=code)  # fmt: skip
    assert message in _one_error_line(r)
    assert sorted(os.listdir(tmp_path)) == before


def test_water_in_another_crs_is_reprojected_to_the_points_with_a_warning(tmp_path, cli):
    """The canal in WGS 84 (degrees): reprojected to the points' RD New, the same water."""
    import pyproj

    (canal,) = polygons(CANAL)
    to_wgs84 = pyproj.Transformer.from_crs("EPSG:28992", "EPSG:4326", always_xy=True)
    lonlat = shapely.transform(canal, lambda xy: np.column_stack(to_wgs84.transform(*xy.T)))
    wgs84 = {"type": "name", "properties": {"name": "EPSG:4326"}}
    geo = {"type": "FeatureCollection", "crs": wgs84,
           "features": [{"type": "Feature", "properties": {},
                         "geometry": shapely.geometry.mapping(lonlat)}]}  # fmt: skip
    (tmp_path / "canal_wgs84.geojson").write_text(json.dumps(geo))
    r = cli.run(AHN, "--classes", "2,9", "-o", "t.gpkg", "--flatten", "canal_wgs84.geojson",
                "--report", "r.json", cwd=tmp_path)  # fmt: skip
    assert "--flatten canal_wgs84.geojson is in EPSG:4326 (WGS 84); reprojected" in r.stderr
    moved = json.loads((tmp_path / "r.json").read_text())["flatten"]["water_bodies"][0]
    r = cli.run(AHN, "--classes", "2,9", "-o", "u.gpkg", "--flatten", CANAL, "--report",
                "s.json", cwd=tmp_path)  # fmt: skip
    same = json.loads((tmp_path / "s.json").read_text())["flatten"]["water_bodies"][0]
    # (RD New to WGS 84 and back is not the identity: the datum shift's two ways differ by cm)
    assert moved["area"] == pytest.approx(same["area"], rel=2e-3)
    assert abs(moved["points_dropped"] - same["points_dropped"]) <= 0.02 * same["points_dropped"]
    assert moved["level"] == pytest.approx(same["level"], abs=0.02)


def test_touching_water_with_two_levels_is_refused(tmp_path):
    (canal,) = polygons(CANAL)
    other = shapely.box(*canal.bounds).difference(canal).geoms[0]  # shares the canal's sides
    crs = {"type": "name", "properties": {"name": "EPSG:7415"}}
    geo = {"type": "FeatureCollection", "crs": crs,
           "features": [{"type": "Feature", "properties": {"level": lv},
                         "geometry": shapely.geometry.mapping(g)}
                        for g, lv in ((canal, -0.4), (other, 0.1))]}  # fmt: skip
    (tmp_path / "two.geojson").write_text(json.dumps(geo))
    with pytest.raises(InputError, match="overlap or touch but flatten_z level gives them the "
                                         "levels -0.4 and 0.1"):  # fmt: skip
        run(Job(inputs=[AHN], classes=[2], outputs=[tmp_path / "t.gpkg"],
                flatten=tmp_path / "two.geojson", flatten_z="level"))  # fmt: skip
    assert os.listdir(tmp_path) == ["two.geojson"]


def test_the_job_checks_its_flatten_fields():
    with pytest.raises(ParameterError, match="flatten_z names an attribute"):
        Job(inputs=[AHN], outputs=["x.tif"], flatten_z="level").validate()
    with pytest.raises(ParameterError, match="names an attribute, not ' '"):
        Job(inputs=[AHN], outputs=["x.tif"], flatten=CANAL, flatten_z=" ")
