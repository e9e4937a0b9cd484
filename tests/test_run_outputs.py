"""The pipeline end to end, run(Job(...)), every output read back and checked against an
independent recomputation (a known plane: slope, aspect, areas; scipy's convex hull) and against
the Result. (What the command prints, its streams and its real subprocess: test_cli_outputs.py.)"""

import json
import math
import os
import shutil
import struct
import subprocess

import numpy as np
import pytest

from scenes import (
    AREA_FACTOR,
    ASPECT,
    SAMPLE,
    SLOPE_DEG,
    X0,
    Y0,
    A,
    B,
    C,
    make_plane,
    write_csv,
)
from scenes import PLANE_CRS as CRS
from tinbuild import Job, run

fiona = pytest.importorskip("fiona")
rasterio = pytest.importorskip("rasterio")
spatial = pytest.importorskip("scipy.spatial")


@pytest.fixture(scope="module")
def plane(tmp_path_factory):
    return make_plane(tmp_path_factory.mktemp("plane"))


def run_plane(plane, outputs, **options):
    """run(Job) on the plane in its CRS; the Result after the checks every run must pass."""
    result = run(Job(inputs=[plane["csv"]], outputs=outputs, crs=CRS, **options))
    assert result.cloud.crs.to_epsg() == 32631
    extra = [options[k] for k in ("preview", "report") if k in options]
    assert sorted(result.written) == sorted(str(o) for o in [*outputs, *extra])
    assert [o.get("path") for o in result.outputs if o["kind"] != "preview"] == [
        p for p in result.written if p in {str(o) for o in outputs}
    ]
    return result


def vertex_set(xyz):
    return {tuple(map(float, p)) for p in xyz}


def ring_signed_area(coords):
    # differences from the first vertex keep the precision at UTM magnitudes
    x = np.array([c[0] for c in coords]) - coords[0][0]
    y = np.array([c[1] for c in coords]) - coords[0][1]
    return 0.5 * float(np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]))


def check_neighbours(features):
    """nbr1..3 are the written triangles sharing a side, recomputed from the geometry; -1 on the
    boundary (the hull, or where a neighbour was trimmed away)."""
    by_side = {}
    for f in features:
        ring = [tuple(v[:2]) for v in f["geometry"]["coordinates"][0][:3]]
        for k in range(3):
            by_side.setdefault(frozenset((ring[k], ring[(k + 1) % 3])), []).append(
                f["properties"]["id"]
            )
    for f in features:
        props = f["properties"]
        ring = [tuple(v[:2]) for v in f["geometry"]["coordinates"][0][:3]]
        expected = []
        for k in range(3):
            others = [
                t for t in by_side[frozenset((ring[k], ring[(k + 1) % 3]))] if t != props["id"]
            ]
            assert len(others) <= 1
            expected.append(others[0] if others else -1)
        assert sorted([props["nbr1"], props["nbr2"], props["nbr3"]]) == sorted(expected)


def check_triangle_features(features, plane, exact=True):
    """Geometry and attributes of TIN triangles against the plane."""
    inputs = vertex_set(plane["xyz"])
    total = 0.0
    ids = set()
    for f in features:
        props = f["properties"]
        ring = f["geometry"]["coordinates"][0]
        assert len(ring) == 4 and tuple(ring[0]) == tuple(ring[-1]), "closed triangle ring"
        for v in ring:
            assert len(v) == 3, "3D vertices"
            if exact:
                assert tuple(map(float, v)) in inputs, f"vertex {v} is not an input point"
            else:
                assert np.abs(plane["xyz"] - np.array(v)).max(axis=1).min() < 1e-6
        area = abs(ring_signed_area(ring))
        total += area
        zs = [v[2] for v in ring[:3]]
        assert props["z_min"] == pytest.approx(min(zs), abs=1e-9)
        assert props["z_max"] == pytest.approx(max(zs), abs=1e-9)
        assert props["z_mean"] == pytest.approx(sum(zs) / 3, abs=1e-9)
        assert props["area_2d"] == pytest.approx(area, rel=1e-9)
        assert props["area_3d"] == pytest.approx(area * AREA_FACTOR, rel=1e-9)
        assert props["slope_deg"] == pytest.approx(SLOPE_DEG, abs=1e-6)
        assert props["slope_pct"] == pytest.approx(100 * math.hypot(A, B), abs=1e-6)
        assert props["aspect"] == pytest.approx(ASPECT, abs=1e-6)
        sides = [math.dist(ring[k][:2], ring[k + 1][:2]) for k in range(3)]
        assert props["max_edge"] == pytest.approx(max(sides), rel=1e-9)
        ids.add(props["id"])
    assert len(ids) == len(features), "triangle ids are unique"
    check_neighbours(features)
    assert total == pytest.approx(plane["hull_area"], rel=1e-9), "triangles tile the hull"


def read_shp_polygon_rings(path):
    """Parse the .shp records (PolygonZ) ourselves: ring point order as stored on disk."""
    data = open(path, "rb").read()
    assert struct.unpack(">i", data[:4])[0] == 9994
    assert struct.unpack("<i", data[32:36])[0] == 15, "shape type PolygonZ"
    pos, rings = 100, []
    while pos < len(data):
        _, length = struct.unpack(">ii", data[pos : pos + 8])
        rec = data[pos + 8 : pos + 8 + 2 * length]
        assert struct.unpack("<i", rec[:4])[0] == 15
        nparts, npoints = struct.unpack("<ii", rec[36:44])
        assert nparts == 1
        xy_at = 44 + 4 * nparts
        xy = struct.unpack(f"<{2 * npoints}d", rec[xy_at : xy_at + 16 * npoints])
        rings.append(list(zip(xy[0::2], xy[1::2], strict=True)))
        pos += 8 + 2 * length
    return rings


def test_shapefile(plane):
    folder = plane["folder"] / "shp"
    folder.mkdir()
    result = run_plane(plane, [folder / "tin.shp"])
    assert sorted(os.listdir(folder)) == ["tin.cpg", "tin.dbf", "tin.prj", "tin.shp", "tin.shx"]
    assert sorted(result.outputs[0]["files"]) == sorted(str(folder / f) for f in os.listdir(folder))
    assert result.outputs[0]["driver"] == "ESRI Shapefile" and result.keep is None
    with fiona.open(folder / "tin.shp") as src:
        assert src.schema["geometry"] in ("3D Polygon", "Polygon")
        assert src.crs.to_epsg() == 32631
        features = list(src)
        fields = list(src.schema["properties"])
    assert fields == [
        "id", "z_min", "z_max", "z_mean", "area_2d", "area_3d", "slope_deg", "slope_pct",
        "aspect", "max_edge", "nbr1", "nbr2", "nbr3",
    ]  # fmt: skip
    assert len(features) == plane["n_triangles"] == len(result.tin.triangles)
    check_triangle_features(features, plane)
    # The shapefile format wants outer rings clockwise (negative signed area), as stored.
    rings = read_shp_polygon_rings(folder / "tin.shp")
    assert len(rings) == plane["n_triangles"]
    assert all(ring_signed_area(r) < 0 for r in rings)
    assert (folder / "tin.cpg").read_text().strip().upper() in ("UTF-8", "UTF8")


@pytest.mark.skipif(shutil.which("ogrinfo") is None, reason="ogrinfo (gdal-bin) not installed")
def test_shapefile_with_ogrinfo(plane):
    folder = plane["folder"] / "ogr"
    folder.mkdir()
    run_plane(plane, [folder / "tin.shp"])
    out = subprocess.run(
        ["ogrinfo", "-ro", "-so", "-al", str(folder / "tin.shp")],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert f"Feature Count: {plane['n_triangles']}" in out
    assert "3D Polygon" in out
    assert "UTM zone 31N" in out
    for field in ("slope_deg: Real", "nbr1: Integer", "aspect: Real"):
        assert field in out


def test_geopackage_layers(plane):
    folder = plane["folder"] / "gpkg"
    folder.mkdir()
    result = run_plane(plane, [folder / "tin.gpkg"])
    assert os.listdir(folder) == ["tin.gpkg"]
    layers = fiona.listlayers(folder / "tin.gpkg")
    assert set(layers) >= {"triangles", "nodes", "edges", "hull"}
    with fiona.open(folder / "tin.gpkg", layer="triangles") as src:
        assert src.crs.to_epsg() == 32631
        features = list(src)
    assert len(features) == plane["n_triangles"]
    check_triangle_features(features, plane)
    with fiona.open(folder / "tin.gpkg", layer="nodes") as src:
        nodes = list(src)
    assert len(nodes) == len(plane["xyz"]) == len(result.tin.points)
    assert vertex_set(n["geometry"]["coordinates"] for n in nodes) == vertex_set(plane["xyz"])
    for node in nodes:  # input_id is the input row of the node
        row = plane["xyz"][node["properties"]["input_id"]]
        assert tuple(map(float, row)) == tuple(node["geometry"]["coordinates"])
    with fiona.open(folder / "tin.gpkg", layer="edges") as src:
        edges = list(src)
    # Euler: V - E + F = 1 for a triangulated disc
    assert len(edges) == len(plane["xyz"]) + plane["n_triangles"] - 1 == len(result.tin.edge_table)
    # left / right: the triangles on either side of the edge (-1 outside), as in the geometry
    corners = {
        f["properties"]["id"]: {tuple(v[:2]) for v in f["geometry"]["coordinates"][0]}
        for f in features
    }
    for e in edges:
        a, b = (tuple(v[:2]) for v in e["geometry"]["coordinates"])
        left, right = e["properties"]["left"], e["properties"]["right"]
        sides = [t for t in (left, right) if t != -1]
        assert sides and all({a, b} <= corners[t] for t in sides)
        third = next(iter(corners[left] - {a, b})) if left != -1 else None
        if third is not None:  # the left triangle lies to the left of a -> b
            cross = (b[0] - a[0]) * (third[1] - a[1]) - (b[1] - a[1]) * (third[0] - a[0])
            assert cross > 0
    with fiona.open(folder / "tin.gpkg", layer="hull") as src:
        hull = list(src)
    assert len(hull) == 1
    ring = hull[0]["geometry"]["coordinates"][0]
    assert abs(ring_signed_area(ring)) == pytest.approx(plane["hull_area"], rel=1e-9)
    assert len(ring) - 1 == plane["n_hull"] == len(result.tin.hull_table)


@pytest.mark.parametrize("ext, exact", [("fgb", True), ("geojson", False)])
def test_other_vector_formats(plane, ext, exact):
    folder = plane["folder"] / ext
    folder.mkdir()
    result = run_plane(plane, [folder / f"tin.{ext}"])
    assert os.listdir(folder) == [f"tin.{ext}"]
    assert result.outputs[0]["kind"] == "vector"
    with fiona.open(folder / f"tin.{ext}") as src:
        features = list(src)
        if ext == "fgb":
            assert src.crs.to_epsg() == 32631
    assert len(features) == plane["n_triangles"]
    check_triangle_features(features, plane, exact=exact)


def test_dem_plane_at_cell_centres(plane):
    folder = plane["folder"] / "dem"
    folder.mkdir()
    bounds = (X0, Y0, X0 + 100.0, Y0 + 100.0)
    result = run_plane(plane, [folder / "dem.tif"], res=2, dtype="float64", bounds=bounds)
    assert (result.grid.width, result.grid.height, result.grid.res) == (50, 50, (2.0, 2.0))
    with rasterio.open(folder / "dem.tif") as ds:
        assert ds.crs.to_epsg() == 32631
        assert ds.res == (2.0, 2.0)
        assert tuple(ds.bounds) == bounds
        assert ds.dtypes[0] == "float64"
        assert ds.nodata == -9999.0
        dem = ds.read(1)
        transform = ds.transform
    rows, cols = np.mgrid[0 : dem.shape[0], 0 : dem.shape[1]]
    # pixel-is-area: the value of cell (r, c) is the plane at the cell centre
    cx = transform.c + (cols + 0.5) * transform.a
    cy = transform.f + (rows + 0.5) * transform.e
    assert (cx[0, 0], cy[0, 0]) == (X0 + 1.0, Y0 + 99.0)
    expected = A * (cx - X0) + B * (cy - Y0) + C
    hull = spatial.Delaunay(plane["xyz"][:, :2])
    inside = hull.find_simplex(np.column_stack([cx.ravel(), cy.ravel()])) >= 0
    inside = inside.reshape(dem.shape)
    valid = dem != -9999.0
    # nodata exactly outside the hull (cells whose centre is on the hull boundary may go either
    # way in scipy's float test; the random points keep them away from cell centres)
    assert np.array_equal(valid, inside)
    np.testing.assert_allclose(dem[valid], expected[valid], rtol=0, atol=1e-9)
    # and the DEM is the Tin's own surface at the cell centres (up to the last bits: the
    # rasteriser and Tin.interpolate evaluate the plane of a triangle differently)
    z = result.tin.interpolate(np.column_stack([cx.ravel(), cy.ravel()])).reshape(dem.shape)
    assert np.array_equal(np.isnan(z), ~valid)
    np.testing.assert_allclose(dem[valid], z[valid], rtol=1e-14, atol=0)


def test_dem_ascii_grid_default_float32(plane):
    folder = plane["folder"] / "asc"
    folder.mkdir()
    result = run_plane(plane, [folder / "dem.asc"], res=5, nodata=-1)
    assert result.outputs[0]["driver"] == "AAIGrid"
    assert "dem.asc" in os.listdir(folder)
    assert not [f for f in os.listdir(folder) if "tmp" in f]
    with rasterio.open(folder / "dem.asc") as ds:
        assert ds.driver == "AAIGrid"
        assert ds.res == (5.0, 5.0)
        assert ds.dtypes[0] == "float32"
        dem = ds.read(1)
        t = ds.transform
    assert dem.shape == (result.grid.height, result.grid.width)
    rows, cols = np.mgrid[0 : dem.shape[0], 0 : dem.shape[1]]
    cx = t.c + (cols + 0.5) * t.a
    cy = t.f + (rows + 0.5) * t.e
    ok = dem != -1
    assert ok.sum() > 0.5 * dem.size
    np.testing.assert_allclose(dem[ok], (A * (cx - X0) + B * (cy - Y0) + C)[ok], atol=1e-3)


def test_vector_and_dem_from_one_trimmed_tin_with_report(plane, tmp_path):
    # A concave cloud: an L shape, so concavity peels the hull triangles over the notch.
    xyz = plane["xyz"]
    lshape = xyz[~((xyz[:, 0] > X0 + 50) & (xyz[:, 1] > Y0 + 50))]
    csv = tmp_path / "l.csv"
    write_csv(csv, lshape)
    result = run(
        Job(
            inputs=[csv],
            outputs=[tmp_path / "l.gpkg", tmp_path / "l.tif"],
            res=1,
            crs=CRS,
            concavity="auto",
            report=tmp_path / "l.json",
            verify=True,
        )
    )
    report = json.loads((tmp_path / "l.json").read_text())
    counts = report["counts"]
    assert counts["points"] == len(lshape)
    assert counts["input_rows"] == len(lshape)
    assert counts["duplicates_merged"] == 0
    hull = spatial.ConvexHull(lshape[:, :2])
    assert counts["hull_vertices"] == len(hull.vertices)
    assert counts["triangles"] == 2 * len(lshape) - 2 - len(hull.vertices)
    assert counts["trimmed_concavity"] > 0 and counts["trimmed_max_edge"] == 0
    assert counts["trimmed_clip"] == 0
    kept = counts["triangles"] - counts["trimmed_concavity"]
    assert counts["triangles_written"] == kept == int(result.keep.sum())
    assert result.report["counts"] == counts
    with fiona.open(tmp_path / "l.gpkg", layer="triangles") as src:
        kept_features = list(src)
    assert len(kept_features) == kept
    kept_area = sum(f["properties"]["area_2d"] for f in kept_features)
    check_neighbours(kept_features)
    assert kept_area < hull.volume
    for phase in ("read", "sort", "sweep", "flips", "trim", "attributes", "write", "total"):
        assert report["seconds"][phase] >= 0.0
    assert report["seconds"]["total"] >= report["seconds"]["read"]
    cpp = report["comparisons_per_point"]
    assert 0 <= cpp["min"] <= cpp["avg"] <= cpp["max"]
    assert report["flips"] >= 0 and report["flip_tests"] >= report["flips"]
    assert report["concavity"]["auto"] is True and report["concavity"]["value"] > 0
    assert report["concavity"]["value"] == result.trim_report.concavity
    assert report["max_edge"] is None
    assert report["crs"]["epsg"] == 32631
    assert {o["path"] for o in report["outputs"]} == {
        str(tmp_path / "l.gpkg"),
        str(tmp_path / "l.tif"),
    }
    listed = sorted(f for o in report["outputs"] for f in o["files"])
    on_disk = sorted(str(tmp_path / f) for f in os.listdir(tmp_path) if f.startswith("l."))
    assert listed == [f for f in on_disk if not f.endswith((".json", ".csv"))]
    assert result.written == [str(tmp_path / n) for n in ("l.tif", "l.gpkg", "l.json")]
    # the DEM has nodata in the notch that the peeling removed
    with rasterio.open(tmp_path / "l.tif") as ds:
        dem = ds.read(1)
        row, col = ds.index(X0 + 80.0, Y0 + 80.0)
        assert dem[row, col] == ds.nodata
        row, col = ds.index(X0 + 20.0, Y0 + 20.0)
        cx, cy = ds.xy(row, col)  # the cell centre
        assert dem[row, col] == pytest.approx(A * (cx - X0) + B * (cy - Y0) + C, abs=1e-4)


def test_several_inputs_merge_into_one_tin(plane, tmp_path):
    xyz = plane["xyz"]
    write_csv(tmp_path / "a.csv", xyz[:150])
    write_csv(tmp_path / "b.csv", xyz[150:])
    result = run(
        Job(
            inputs=[tmp_path / "a.csv", tmp_path / "b.csv"], outputs=[tmp_path / "ab.gpkg"], crs=CRS
        )  # fmt: skip
    )
    assert result.cloud.sources == [str(tmp_path / "a.csv"), str(tmp_path / "b.csv")]
    assert np.bincount(result.cloud.source_of_row).tolist() == [150, 250]
    with fiona.open(tmp_path / "ab.gpkg", layer="triangles") as src:
        assert len(src) == plane["n_triangles"]
    with fiona.open(tmp_path / "ab.gpkg", layer="nodes") as src:
        assert vertex_set(f["geometry"]["coordinates"] for f in src) == vertex_set(xyz)


def test_duplicates_are_merged_and_reported(plane, tmp_path):
    xyz = plane["xyz"][:50]
    write_csv(tmp_path / "a.csv", xyz)
    shifted = xyz.copy()
    shifted[:, 2] += 10.0
    write_csv(tmp_path / "b.csv", shifted)
    result = run(
        Job(
            inputs=[tmp_path / "a.csv", tmp_path / "b.csv"],
            outputs=[tmp_path / "d.gpkg"],
            crs=CRS,
            duplicates="max",
            report=tmp_path / "d.json",
        )
    )
    assert [w for w in result.warnings if "merged" in w] == [
        "merged 50 duplicate point(s) (duplicates max)"
    ]
    report = json.loads((tmp_path / "d.json").read_text())
    assert report["counts"]["duplicates_merged"] == 50 == result.tin.n_duplicates
    assert report["counts"]["input_rows"] == 100 and report["counts"]["points"] == 50
    with fiona.open(tmp_path / "d.gpkg", layer="nodes") as src:
        zs = sorted(f["geometry"]["coordinates"][2] for f in src)
    assert zs == sorted(shifted[:, 2]) == sorted(result.tin.points[:, 2])


def test_las_classes(tmp_path):
    laspy = pytest.importorskip("laspy")
    las = laspy.read(os.path.join(SAMPLE, "simple.las"))
    ground = las.classification == 2
    result = run(
        Job(
            inputs=[os.path.join(SAMPLE, "simple.las")],
            classes="2",
            crs="EPSG:2994",
            outputs=[tmp_path / "g.gpkg"],
            report=tmp_path / "g.json",
        )
    )
    report = json.loads((tmp_path / "g.json").read_text())
    assert report["counts"]["class_filtered"] == int((~ground).sum()) == result.cloud.n_filtered
    with fiona.open(tmp_path / "g.gpkg", layer="nodes") as src:
        got = vertex_set(f["geometry"]["coordinates"] for f in src)
    expected = vertex_set(np.column_stack([las.x, las.y, las.z])[ground])
    # duplicates (if any) are merged, so the nodes are a subset of the same size as distinct xy
    assert got <= expected
    assert len(got) == report["counts"]["points"]


def test_preview_png_of_the_dem(plane, tmp_path):
    pytest.importorskip("matplotlib")
    import matplotlib.image

    result = run_plane(
        plane, [tmp_path / "d.tif"], res=2, preview=tmp_path / "q.png", report=tmp_path / "r.json"
    )
    assert (tmp_path / "q.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rgba = matplotlib.image.imread(tmp_path / "q.png")
    with rasterio.open(tmp_path / "d.tif") as ds:
        valid = ds.read_masks(1) > 0
    assert rgba.shape[:2] == valid.shape == (result.grid.height, result.grid.width)
    # nodata outside the hull is transparent, data is opaque
    assert np.array_equal(rgba[..., 3] > 0, valid)
    report = json.loads((tmp_path / "r.json").read_text())
    assert [o["kind"] for o in report["outputs"]] == ["raster", "preview"]
    assert [o["kind"] for o in result.outputs] == ["raster", "preview"]


def test_vector_point_inputs_3d_and_z_field(plane, tmp_path):
    xyz = plane["xyz"]
    schema3 = {"geometry": "3D Point", "properties": {}}
    with fiona.open(tmp_path / "p3.gpkg", "w", driver="GPKG", schema=schema3, crs=CRS) as dst:
        dst.writerecords(
            {"geometry": {"type": "Point", "coordinates": tuple(p)}, "properties": {}} for p in xyz
        )
    schema2 = {"geometry": "Point", "properties": {"elev": "float"}}
    with fiona.open(
        tmp_path / "p2.shp", "w", driver="ESRI Shapefile", schema=schema2, crs=CRS
    ) as dst:
        dst.writerecords(
            {
                "geometry": {"type": "Point", "coordinates": (p[0], p[1])},
                "properties": {"elev": p[2]},
            }
            for p in xyz
        )
    a = run(Job(inputs=[tmp_path / "p3.gpkg"], outputs=[tmp_path / "a.gpkg"]))
    b = run(Job(inputs=[tmp_path / "p2.shp"], z="elev", outputs=[tmp_path / "b.gpkg"]))
    for result in (a, b):
        assert result.cloud.crs.to_epsg() == 32631
        np.testing.assert_array_equal(result.cloud.xyz, xyz)
    for name in ("a.gpkg", "b.gpkg"):
        with fiona.open(tmp_path / name, layer="triangles") as src:
            assert src.crs.to_epsg() == 32631  # from the input files
            features = list(src)
        assert len(features) == plane["n_triangles"]
        check_triangle_features(features, plane)


def test_to_crs_reprojects_before_triangulating(tmp_path):
    pyproj = pytest.importorskip("pyproj")
    meuse = os.path.join(SAMPLE, "meuse.csv")
    result = run(Job(inputs=[meuse], to_crs="EPSG:32631", outputs=[tmp_path / "m.gpkg"]))
    assert result.cloud.crs.to_epsg() == 32631
    raw = np.genfromtxt(meuse, delimiter=",", names=True)
    t = pyproj.Transformer.from_crs("EPSG:28992", "EPSG:32631", always_xy=True)
    ex, ey = t.transform(raw["x"], raw["y"])
    with fiona.open(tmp_path / "m.gpkg", layer="nodes") as src:
        assert src.crs.to_epsg() == 32631
        got = np.array(sorted(f["geometry"]["coordinates"] for f in src))
    expected = np.array(sorted(zip(ex, ey, raw["elev"], strict=True)))
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(np.array(sorted(map(tuple, result.tin.points))), got)


def test_tap_and_like_give_the_same_grid(plane, tmp_path):
    a = run_plane(plane, [tmp_path / "a.tif"], res=7, tap=True)
    b = run_plane(plane, [tmp_path / "b.tif"], like=tmp_path / "a.tif")
    assert (a.grid.bounds, a.grid.width, a.grid.height) == (
        b.grid.bounds, b.grid.width, b.grid.height)  # fmt: skip
    with rasterio.open(tmp_path / "a.tif") as a, rasterio.open(tmp_path / "b.tif") as b:
        assert a.transform == b.transform and a.shape == b.shape and a.crs == b.crs
        # tap: the outer edges are multiples of the resolution, and cover the data
        left, bottom, right, top = a.bounds
        for edge in (left, bottom, right, top):
            assert edge / 7.0 == pytest.approx(round(edge / 7.0), abs=1e-9)
        xyz = plane["xyz"]
        assert left <= xyz[:, 0].min() and right >= xyz[:, 0].max()
        assert bottom <= xyz[:, 1].min() and top >= xyz[:, 1].max()
        np.testing.assert_array_equal(a.read(1), b.read(1))


def test_clip_keeps_only_triangles_inside_the_area(plane, tmp_path):
    """The clip polygon's boundary is inserted as (soft) breaklines, so the kept triangles
    tile the polygon exactly instead of stopping at a jagged line of whole triangles."""
    shapely = pytest.importorskip("shapely")
    box = shapely.box(X0 + 20, Y0 + 20, X0 + 70, Y0 + 60)
    schema = {"geometry": "Polygon", "properties": {}}
    with fiona.open(tmp_path / "area.gpkg", "w", driver="GPKG", schema=schema, crs=CRS) as dst:
        dst.write({"geometry": shapely.geometry.mapping(box), "properties": {}})
    result = run_plane(
        plane, [tmp_path / "c.shp"], clip=tmp_path / "area.gpkg", report=tmp_path / "c.json"
    )
    with fiona.open(tmp_path / "c.shp") as src:
        rings = [shapely.geometry.shape(f["geometry"]) for f in src]
    assert rings and all(box.covers(r) for r in rings)
    assert len(rings) == int(result.keep.sum())
    report = json.loads((tmp_path / "c.json").read_text())
    assert report["counts"]["trimmed_clip"] == report["counts"]["triangles"] - len(rings)
    assert result.trim_report.removed_clip == report["counts"]["trimmed_clip"]
    # the kept triangles cover the box exactly (the plane's points surround it)
    kept = shapely.union_all(rings)
    assert kept.area == pytest.approx(box.area, rel=1e-12)
    assert box.symmetric_difference(kept).area < 1e-9 * box.area
    # the clip corners are TIN points with the surface z of the plane (z = f(x, y) exactly
    # linear in the fixture, so interpolation is exact up to rounding)
    corners = {(round(x, 6), round(y, 6)) for r in rings for x, y, _ in r.exterior.coords}
    for c in shapely.get_coordinates(box)[:4]:
        assert (round(c[0], 6), round(c[1], 6)) in corners
