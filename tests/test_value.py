"""--value NAME: the surface (DEM, --also rasters, contours, triangle attributes) of another
value per point (a LAS dimension, a text column, a vector attribute); the TIN keeps z."""

import json
import sqlite3
from pathlib import Path

import fiona
import laspy
import numpy as np
import pytest
import rasterio

import tinbuild
from cli_support import run_cli
from tinbuild.errors import ParameterError
from tinbuild.io.read.lidar import read_las
from tinbuild.io.read.readers import read_points

DATA = Path(__file__).parent / "data"
SAMPLE = Path(__file__).parent.parent / "sample_data"

AUTZEN = DATA / "autzen_trim.laz"
SIMPLE = SAMPLE / "simple.las"
MEUSE = SAMPLE / "meuse.csv"
MEUSE_GPKG = DATA / "meuse_elev_DERIVED.gpkg"


def _raster(path):
    with rasterio.open(path) as src:
        return src.read(1), src.transform, src.tags(), src.descriptions


def _reference_dem(tmp_path, xy, values, crs, name="ref.tif", **options):
    """The DEM of the same points with z replaced by the value, through the Python API."""
    points = np.column_stack([xy, values])
    result = tinbuild.run(
        tinbuild.Job(points=points, crs=crs, outputs=[tmp_path / name], **options)
    )
    return result


def test_dem_of_las_intensity_equals_dem_of_points_with_z_replaced(tmp_path):
    out = tmp_path / "intensity.tif"
    result = tinbuild.run(
        tinbuild.Job(inputs=[SIMPLE], outputs=[out], value="intensity", res=10, also="slope")
    )
    fp = read_las(str(SIMPLE), value="intensity")  # the same points: the default class filter
    ref = _reference_dem(tmp_path, fp.xyz[:, :2], fp.value, result.cloud.crs, res=10, also="slope")
    got, transform, _, _ = _raster(out)
    want, ref_transform, _, _ = _raster(tmp_path / "ref.tif")
    assert transform == ref_transform
    assert np.array_equal(got, want)  # bit-identical, nodata cells included
    assert np.isfinite(got).all() and got.max() > 100  # intensities, not elevations (~ 800)
    slope, _, _, _ = _raster(tmp_path / "intensity_slope.tif")
    ref_slope, _, _, _ = _raster(tmp_path / "ref_slope.tif")
    assert np.array_equal(slope, ref_slope)
    # the TIN's geometry keeps z
    plain = tinbuild.triangulate(fp.xyz)
    assert np.array_equal(result.tin.points, plain.points)
    assert np.array_equal(result.tin.triangles, plain.triangles)
    assert np.array_equal(result.surface.points[:, 2], ref.tin.points[:, 2])


def test_text_column_as_value_and_headerless_column_number(tmp_path):
    run_cli(MEUSE, "--value", "zinc", "-o", tmp_path / "zinc.tif", "--res", 40)
    fp_xyz = read_points([MEUSE], value="zinc")
    _reference_dem(tmp_path, fp_xyz.xyz[:, :2], fp_xyz.value, fp_xyz.crs, res=40)
    got, _, tags, _ = _raster(tmp_path / "zinc.tif")
    want, _, _, _ = _raster(tmp_path / "ref.tif")
    assert np.array_equal(got, want)
    assert tags["TINBUILD_VALUE"] == "zinc"
    # a headerless copy: the value by its 1-based column number, as --x/--y/--z take
    rows = np.column_stack([fp_xyz.xyz, fp_xyz.value])
    bare = tmp_path / "bare.csv"
    np.savetxt(bare, rows, delimiter=",", fmt="%.17g")
    run_cli(bare, "--value", 4, "--crs", "EPSG:28992", "-o", tmp_path / "bare.tif", "--res", 40)
    assert np.array_equal(_raster(tmp_path / "bare.tif")[0], got)
    named = run_cli(bare, "--value", "zinc", "-o", tmp_path / "no.tif", code=1)
    assert "--value 'zinc' names a column, but the file has no header line" in named.stderr
    assert not (tmp_path / "no.tif").exists()


def test_z_and_value_both_given(tmp_path):
    """--z picks the geometry's z, --value the surface."""
    out = tmp_path / "tin.gpkg"
    result = tinbuild.run(tinbuild.Job(inputs=[MEUSE], outputs=[out], z="cadmium", value="copper"))
    cloud = read_points([MEUSE], z="cadmium", value="copper")
    assert np.array_equal(result.cloud.xyz, cloud.xyz)
    tin = result.tin
    assert set(tin.points[:, 2]) <= set(cloud.xyz[:, 2])  # cadmium
    with fiona.open(out, layer="triangles") as src:
        first = next(iter(src))
    corners = np.asarray(first.geometry.coordinates[0][:3])
    assert set(corners[:, 2]) <= set(cloud.xyz[:, 2])  # the geometry: cadmium
    ids = [int(np.flatnonzero((tin.points[:, :2] == c[:2]).all(axis=1))[0]) for c in corners]
    copper = result.surface.points[ids, 2]
    assert first.properties["z_mean"] == pytest.approx(copper.mean())
    assert set(copper) <= set(cloud.value)


def test_geopackage_attribute_as_value(tmp_path):
    out = tmp_path / "tin.gpkg"
    dem = tmp_path / "zinc.tif"
    run_cli(MEUSE_GPKG, "--z", "elev", "--value", "ZINC", "-o", out, "-o", dem, "--res", 40,
            "--contours", 250)  # fmt: skip
    with fiona.open(MEUSE_GPKG) as src:
        feats = list(src)
    xy = np.array([f.geometry.coordinates[:2] for f in feats])
    zinc = np.array([f.properties["zinc"] for f in feats])
    elev = np.array([f.properties["elev"] for f in feats])
    _reference_dem(tmp_path, xy, zinc, "EPSG:28992", res=40)
    assert np.array_equal(_raster(dem)[0], _raster(tmp_path / "ref.tif")[0])
    with fiona.open(out, layer="triangles") as src:
        tri = list(src)
    z_geom = {c[2] for f in tri for c in f.geometry.coordinates[0]}
    assert z_geom <= set(elev)  # the geometry keeps z
    assert max(f.properties["z_max"] for f in tri) == zinc.max()  # the attributes: zinc
    with fiona.open(out, layer="contours") as src:
        levels = {f.properties["elev"] for f in src}
    assert levels and max(levels) > 1000  # zinc levels (the elevations stay below 11)
    with sqlite3.connect(out) as con:
        (description,) = con.execute(
            "SELECT description FROM gpkg_contents WHERE table_name = 'triangles'"
        ).fetchone()
    assert "'ZINC' (--value)" in description


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        (SIMPLE, "no dimension named 'Reflect' for --value (dimensions: x, y, z, intensity, "),
        (MEUSE, "no column named 'Reflect' for --value (columns: x, y, cadmium, "),
        (MEUSE_GPKG, "no attribute named 'Reflect' for --value (attributes: elev, zinc, "),
    ],
)
def test_missing_value_name_is_one_line_error(tmp_path, source, expected):
    out = tmp_path / "dem.tif"
    args = ["--z", "elev"] if source == MEUSE_GPKG else []
    result = run_cli(source, *args, "--value", "Reflect", "-o", out, "--res", 50, code=1)
    lines = [line for line in result.stderr.splitlines() if line.startswith("Error:")]
    assert len(lines) == 1 and expected in lines[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("rule", ["first", "last", "min", "max", "mean"])
def test_duplicates_merge_the_value_by_the_same_rule(tmp_path, rule):
    result = tinbuild.run(
        tinbuild.Job(
            inputs=[AUTZEN],
            outputs=[tmp_path / "i.tif"],
            value="intensity",
            res=20,
            duplicates=rule,
        )  # fmt: skip
    )
    fp = read_las(str(AUTZEN), value="intensity")
    tin, values = result.tin, fp.value
    groups = np.bincount(tin.point_of_input)
    merged = np.flatnonzero(groups > 1)
    assert len(merged) == 7  # autzen_trim has 7 pairs of points on one x, y
    pick = {"first": lambda v: v[0], "last": lambda v: v[-1], "min": np.min, "max": np.max,
            "mean": lambda v: v.sum() / len(v)}[rule]  # fmt: skip
    for vertex in merged:
        rows = np.flatnonzero(tin.point_of_input == vertex)  # increasing input order
        assert np.ptp(values[rows]) > 0  # the pair's intensities differ: the rule matters
        assert result.surface.points[vertex, 2] == pick(values[rows])
    _reference_dem(tmp_path, fp.xyz[:, :2], values, result.cloud.crs, res=20, duplicates=rule)
    assert np.array_equal(_raster(tmp_path / "i.tif")[0], _raster(tmp_path / "ref.tif")[0])


def test_report_and_geotiff_metadata_name_the_value(tmp_path):
    out, report = tmp_path / "intensity.tif", tmp_path / "run.json"
    run_cli(SIMPLE, "--value", "Intensity", "-o", out, "--res", 10, "--also", "hillshade",
            "--report", report)  # fmt: skip
    doc = json.loads(report.read_text())
    fp = read_las(str(SIMPLE), value="intensity")
    assert doc["options"]["value"] == "Intensity"
    assert doc["value"] == {"name": "Intensity", "fields": ["intensity"],
                            "min": fp.value.min(), "max": fp.value.max()}  # fmt: skip
    _, _, tags, descriptions = _raster(out)
    assert tags["TINBUILD_VALUE"] == "Intensity" and descriptions == ("Intensity",)
    _, _, tags, descriptions = _raster(tmp_path / "intensity_hillshade.tif")
    assert tags["TINBUILD_VALUE"] == "Intensity"
    assert descriptions == ("hillshade of Intensity",)
    plain = tmp_path / "plain.tif"
    run_cli(SIMPLE, "-o", plain, "--res", 10, "--report", tmp_path / "plain.json")
    assert "TINBUILD_VALUE" not in _raster(plain)[2]
    assert json.loads((tmp_path / "plain.json").read_text())["value"] is None


def test_cog_carries_the_value_tag(tmp_path):
    out = tmp_path / "i.tif"
    run_cli(SIMPLE, "--value", "gps_time", "-o", out, "-f", "COG", "--res", 10)
    with rasterio.open(out) as src:
        assert src.tags()["TINBUILD_VALUE"] == "gps_time"
        assert src.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG"
        assert np.nanmax(src.read(1)) > 1e5  # GPS seconds, not elevations


def test_value_with_breaklines_is_a_usage_error(tmp_path):
    lines = tmp_path / "lines.geojson"
    lines.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {},
         "geometry": {"type": "LineString", "coordinates": [[0, 0, 1], [1, 1, 2]]}}]}))  # fmt: skip
    result = run_cli(SIMPLE, "--value", "intensity", "--breaklines", lines,
                     "-o", tmp_path / "d.tif", code=2)  # fmt: skip
    assert "--value cannot be combined with --breaklines" in result.stderr
    assert not (tmp_path / "d.tif").exists()


def test_value_with_points_array_is_refused(tmp_path):
    job = tinbuild.Job(points=np.eye(3), outputs=[tmp_path / "d.tif"], value="intensity")
    with pytest.raises(ParameterError, match="put the value in their z"):
        tinbuild.run(job)


def test_value_with_tiles_writes_the_value_surface(tmp_path):
    # it was refused: a tile's points reached its run as x, y, z only (the batch's store now
    # keeps each point's value; tests/test_tile_options.py compares the tiles with one run)
    run_cli(SIMPLE, "--value", "intensity", "--tile-size", 1000, "-o", tmp_path / "t_{x}_{y}.tif",
            "--res", 10)  # fmt: skip
    tiles = sorted(tmp_path.glob("t_*.tif"))
    assert len(tiles) > 4
    import rasterio

    for path in tiles:
        with rasterio.open(path) as f:
            assert f.tags()["TINBUILD_VALUE"] == "intensity" and f.descriptions == ("intensity",)


def test_landxml_keeps_z_with_a_warning(tmp_path):
    xml = tmp_path / "tin.xml"
    result = run_cli(SIMPLE, "--value", "intensity", "-o", xml, "-o", tmp_path / "i.tif",
                     "--res", 10)  # fmt: skip
    assert "LandXML, mesh and DXF outputs hold the TIN's z, not --value intensity" in result.stderr
    plain = tmp_path / "plain" / "tin.xml"  # the same surface name
    plain.parent.mkdir()
    run_cli(SIMPLE, "-o", plain)

    def body(path):  # the points and faces: after the header with its time stamps
        text = path.read_text()
        return text[text.index("<Surface ") :]

    assert "<Pnts>" in body(xml) and body(xml) == body(plain)


def test_non_numeric_value_rows_follow_skip_bad_rows(tmp_path):
    """meuse's ``om`` is NA in two rows: an error naming the row, or skipped and counted."""
    out = tmp_path / "om.tif"
    bad = run_cli(MEUSE, "--value", "om", "-o", out, "--res", 40, code=1)
    assert "line 43: 'NA' in column 9 'om' (value) is not a number" in bad.stderr
    assert "--skip-bad-rows" in bad.stderr and not out.exists()
    report = tmp_path / "r.json"
    run_cli(MEUSE, "--value", "om", "-o", out, "--res", 40, "--skip-bad-rows",
            "--report", report)  # fmt: skip
    doc = json.loads(report.read_text())
    assert doc["counts"]["bad_rows_skipped"] == 2 and doc["counts"]["points_read"] == 153


def test_las_extra_bytes_dimension_nan_is_a_bad_row(tmp_path):
    las = laspy.read(SIMPLE)
    las.add_extra_dim(laspy.ExtraBytesParams(name="Reflectance", type=np.float64))
    reflectance = np.linspace(-5.0, 5.0, len(las.points))
    reflectance[[10, 20]] = np.nan
    las.Reflectance = reflectance
    path = tmp_path / "extra.las"
    las.write(path)
    out = tmp_path / "r.tif"
    bad = run_cli(path, "--value", "reflectance", "-o", out, "--res", 10, code=1)
    assert "2 point(s) have a Reflectance that is not a finite number" in bad.stderr
    assert not out.exists()
    run_cli(path, "--value", "reflectance", "-o", out, "--res", 10, "--skip-bad-rows")
    fp = read_las(str(path), value="REFLECTANCE", skip_bad_rows=True)
    assert fp.n_bad_rows == 2 and fp.value_field == "Reflectance"
    _reference_dem(tmp_path, fp.xyz[:, :2], fp.value, None, res=10)
    assert np.array_equal(_raster(out)[0], _raster(tmp_path / "ref.tif")[0])


def test_value_with_clip_equals_the_reference(tmp_path):
    """The clip ring's vertices take the value surface, as their z takes the points'."""
    clip = tmp_path / "clip.geojson"
    rd_new = {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::28992"}}
    clip.write_text(json.dumps({"type": "FeatureCollection", "crs": rd_new, "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [
            [[179500, 330500], [180500, 330400], [180800, 332000], [179700, 332500],
             [179500, 330500]]]}}]}))  # fmt: skip
    run_cli(MEUSE, "--value", "zinc", "--clip", clip, "-o", tmp_path / "zinc.tif", "--res", 40)
    cloud = read_points([MEUSE], value="zinc")
    _reference_dem(tmp_path, cloud.xyz[:, :2], cloud.value, cloud.crs, res=40, clip=clip)
    got = _raster(tmp_path / "zinc.tif")[0]
    assert np.array_equal(got, _raster(tmp_path / "ref.tif")[0])
    assert (got == -9999).any() and (got > 100).any()  # clipped, and zinc values


def test_help_lists_value():
    result = run_cli("--help")
    assert "--value NAME" in result.stdout


@pytest.mark.parametrize("ext", ["fgb", "geojson"])
def test_single_layer_vector_tin_describes_the_value(tmp_path, ext):
    import pyogrio

    out = tmp_path / f"tin.{ext}"
    run_cli(MEUSE, "--value", "zinc", "-o", out)
    description = pyogrio.read_info(out)["layer_metadata"]["DESCRIPTION"]
    assert "the value 'zinc' (--value)" in description
    plain = tmp_path / f"plain.{ext}"
    run_cli(MEUSE, "-o", plain)
    assert "DESCRIPTION" not in (pyogrio.read_info(plain)["layer_metadata"] or {})
