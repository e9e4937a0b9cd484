"""QGIS style sidecars (--qgis-style): valid QGIS 3 .qml, the right renderer, breaks from the data.

The styles are parsed back and their structure checked against what QGIS 3 reads
(``<qgis version styleCategories>``, ``renderer-v2`` for vector layers, ``pipe/rasterrenderer``
for rasters); test_gpkg_styles.py has the styles inside a GeoPackage and opens the files in the
real QGIS where it is installed.
"""

from __future__ import annotations

import math
import os
import sqlite3
from xml.etree import ElementTree as ET

import numpy as np
import pytest
import rasterio

from tinbuild import triangulate
from tinbuild.errors import InputError
from tinbuild.grid import GridSpec
from tinbuild.io.write.qml import (
    equal_interval_breaks,
    outer_bounds,
    qml_path,
    raster_style,
    vector_style,
    write_style,
)
from tinbuild.io.write.raster_out import write_dem


def parse(path):
    text = open(path, encoding="utf-8").read()
    assert text.startswith("<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>")
    root = ET.fromstring(text)
    assert root.tag == "qgis"
    major, minor = (int(v) for v in root.get("version").split("-")[0].split(".")[:2])
    assert major == 3 and minor >= 0
    assert "Symbology" in root.get("styleCategories").split("|")
    return root


def check_pseudocolor(root, lo, hi):
    rr = root.find("pipe/rasterrenderer")
    assert rr.get("type") == "singlebandpseudocolor" and rr.get("band") == "1"
    assert float(rr.get("classificationMin")) == lo
    assert float(rr.get("classificationMax")) == hi
    shader = rr.find("rastershader/colorrampshader")
    assert shader.get("colorRampType") == "INTERPOLATED"
    assert (float(shader.get("minimumValue")), float(shader.get("maximumValue"))) == (lo, hi)
    values = [float(i.get("value")) for i in shader.findall("item")]
    assert values[0] == lo and values[-1] == hi and values == sorted(values)
    for item in shader.findall("item"):
        c = item.get("color")
        assert len(c) == 7 and c[0] == "#" and int(c[1:], 16) >= 0
    assert shader.find("colorramp").get("type") == "gradient"
    return values


def check_graduated(root, attr, values, classes):
    """A graduated fill on ``attr``: every value of the layer in a class; the classes span the
    data range, rounded outwards by at most a few thousandths of it."""
    rend = root.find("renderer-v2")
    assert rend.get("type") == "graduatedSymbol" and rend.get("attr") == attr
    ranges = rend.findall("ranges/range")
    assert len(ranges) == classes
    lowers = [float(r.get("lower")) for r in ranges]
    uppers = [float(r.get("upper")) for r in ranges]
    lo, hi = lowers[0], uppers[-1]
    vmin, vmax = float(np.min(values)), float(np.max(values))
    assert lo < vmin and hi > vmax
    assert vmin - lo <= 0.002 * (vmax - vmin) and hi - vmax <= 0.002 * (vmax - vmin)
    # QGIS draws a feature with the first range where lower <= value <= upper
    values = np.asarray(values)
    inside = np.zeros(values.shape, bool)
    for a, b in zip(lowers, uppers, strict=True):
        inside |= (a <= values) & (values <= b)
    assert inside.all()
    assert lowers[1:] == uppers[:-1]  # contiguous classes
    widths = np.diff([*lowers, hi])
    assert np.allclose(widths, (hi - lo) / classes, rtol=1e-12)  # equal intervals
    symbols = {s.get("name"): s for s in rend.findall("symbols/symbol")}
    assert sorted(symbols) == sorted(r.get("symbol") for r in ranges)
    colors = set()
    for s in symbols.values():
        assert s.get("type") == "fill"
        layer = s.find("layer")
        assert layer.get("class") == "SimpleFill"
        opts = {o.get("name"): o.get("value") for o in layer.findall("Option/Option")}
        props = {p.get("k"): p.get("v") for p in layer.findall("prop")}
        assert opts == props and opts["style"] == "solid"
        colors.add(opts["color"])
    assert len(colors) == classes  # a ramp, not one colour
    assert root.find("layerGeometryType").text == "2"  # polygons only


def test_breaks():
    b = equal_interval_breaks(10.0, 20.0, 4)
    assert b.tolist() == [10.0, 12.5, 15.0, 17.5, 20.0]
    b = equal_interval_breaks(0.1, 0.7, 3)
    assert b[0] == 0.1 and b[-1] == 0.7 and len(b) == 4
    assert equal_interval_breaks(5.0, 5.0, 2).tolist() == [4.5, 5.0, 5.5]
    with pytest.raises(InputError):
        equal_interval_breaks(math.nan, 1.0)
    with pytest.raises(InputError):
        equal_interval_breaks(2.0, 1.0)


def test_style_texts_parse(tmp_path):
    for kind in ("dem", "slope", "aspect"):
        p = tmp_path / f"{kind}.qml"
        write_style(p, raster_style(3.0, 70.0, kind))
        root = parse(p)
        lo, hi = {"dem": (3.0, 70.0), "slope": (0.0, 70.0), "aspect": (0.0, 360.0)}[kind]
        check_pseudocolor(root, lo, hi)
    p = tmp_path / "hs.qml"
    write_style(p, raster_style(0, 0, "hillshade"))
    rr = parse(p).find("pipe/rasterrenderer")
    assert rr.get("type") == "singlebandgray" and rr.get("gradient") == "BlackToWhite"
    assert rr.find("contrastEnhancement/minValue").text == "1"
    p = tmp_path / "tin.qml"
    write_style(p, vector_style(-3.5, 12.25, classes=7))
    check_graduated(parse(p), "z_mean", [-3.5, 0.0, 12.25], 7)
    assert outer_bounds(-3.5, 12.25) == (-3.51, 12.26)
    assert outer_bounds(120.02129147212702, 149.5) == (120.01, 149.51)
    with pytest.raises(Exception, match="exists"):
        write_style(p, "x")
    assert qml_path("a/b.c/tin.gpkg") == os.path.join("a/b.c", "tin.qml")


@pytest.fixture(scope="module")
def hill():
    rng = np.random.default_rng(12)
    xy = rng.uniform(0, 100, (1500, 2))
    z = 120 + 30 * np.exp(-((xy[:, 0] - 50) ** 2 + (xy[:, 1] - 40) ** 2) / 800)
    return triangulate(np.column_stack([xy, z]))


def test_dem_style_has_the_data_range(tmp_path, hill):
    grid = GridSpec.from_options(points_xy=hill.points[:, :2], res=(1.0, 1.0), crs="EPSG:32633")
    info = write_dem(tmp_path / "dem.tif", hill, grid, derived=("slope", "aspect", "hillshade"),
                     qgis_style=True)  # fmt: skip
    assert sorted(os.listdir(tmp_path)) == sorted(
        f"dem{s}{e}" for s in ("", "_slope", "_aspect", "_hillshade") for e in (".tif", ".qml")
    )
    with rasterio.open(tmp_path / "dem.tif") as ds:
        dem = ds.read(1, masked=True)
    lo, hi = float(dem.min()), float(dem.max())
    assert info["data_range"] == (lo, hi)
    check_pseudocolor(parse(tmp_path / "dem.qml"), lo, hi)
    with rasterio.open(tmp_path / "dem_slope.tif") as ds:
        smax = float(ds.read(1, masked=True).max())
    check_pseudocolor(parse(tmp_path / "dem_slope.qml"), 0.0, smax)
    check_pseudocolor(parse(tmp_path / "dem_aspect.qml"), 0.0, 360.0)
    gray = parse(tmp_path / "dem_hillshade.qml").find("pipe/rasterrenderer")
    assert gray.get("type") == "singlebandgray"


@pytest.fixture
def csv(tmp_path, hill):
    path = tmp_path / "pts.csv"
    np.savetxt(path, hill.points, delimiter=",", header="x,y,z", comments="", fmt="%.17g")
    return path


@pytest.mark.parametrize("ext", [".shp", ".gpkg", ".fgb"])
def test_tin_style_breaks_from_z_mean(tmp_path, csv, ext, cli):
    import pyogrio

    cli.run(csv, "-o", f"tin{ext}", "--qgis-style", "--concavity", "auto", "-q", cwd=tmp_path)
    layer = "triangles" if ext == ".gpkg" else None
    _, table = pyogrio.raw.read(tmp_path / f"tin{ext}", layer=layer, read_geometry=False)[2:4]
    fields = list(pyogrio.read_info(tmp_path / f"tin{ext}", layer=layer)["fields"])
    z_mean = np.asarray(table[fields.index("z_mean")], dtype=np.float64)
    style = tmp_path / "tin.qml"
    if ext == ".gpkg":  # the style is inside the GeoPackage, no sidecar
        assert not os.path.exists(style)
        con = sqlite3.connect(tmp_path / "tin.gpkg")
        (text,) = con.execute(
            "SELECT styleQML FROM layer_styles WHERE f_table_name = 'triangles'"
        ).fetchone()
        con.close()
        style.write_text(text, encoding="utf-8")
    check_graduated(parse(style), "z_mean", z_mean, 10)


def test_cli_styles_refused_without_overwrite(tmp_path, csv, cli):
    (tmp_path / "tin.qml").write_text("mine")
    r = cli.run(csv, "-o", "tin.shp", "--qgis-style", cwd=tmp_path, code=1)
    assert "tin.qml already exists" in r.output
    assert sorted(os.listdir(tmp_path)) == ["pts.csv", "tin.qml"]
    assert (tmp_path / "tin.qml").read_text() == "mine"
    cli.run(csv, "-o", "tin.shp", "--qgis-style", "--overwrite", "-q", cwd=tmp_path)
    parse(tmp_path / "tin.qml")
    # without --qgis-style an unrelated .qml is not a target: left alone
    (tmp_path / "dem.qml").write_text("mine")
    cli.run(csv, "-o", "dem.tif", "-r", "2", "-q", cwd=tmp_path)
    assert (tmp_path / "dem.qml").read_text() == "mine"


def test_cli_style_clash_is_a_usage_error(tmp_path, csv, cli):
    r = cli.run(csv, "-o", "x.shp", "-o", "x.tif", "--qgis-style", cwd=tmp_path, code=2)
    assert "x.qml would be written for both x.shp and x.tif" in r.output
    assert os.listdir(tmp_path) == ["pts.csv"]


def test_cli_dem_and_siblings_styles(tmp_path, csv, cli):
    cli.run(
        csv, "-o", "dem.asc", "-r", "2", "--also", "hillshade", "--qgis-style", "-q", cwd=tmp_path
    )
    assert sorted(os.listdir(tmp_path)) == sorted(
        ["pts.csv", "dem.asc", "dem.qml", "dem_hillshade.asc", "dem_hillshade.qml"]
    )
    with rasterio.open(tmp_path / "dem.asc") as ds:
        dem = ds.read(1, masked=True)
    check_pseudocolor(parse(tmp_path / "dem.qml"), float(dem.min()), float(dem.max()))


def test_cli_style_target_that_is_a_folder_is_refused_before_the_work(tmp_path, csv, cli):
    """A folder in the style's place passed --overwrite's checks and failed after the TIN was
    written; now every target is checked first (never replace anything but a regular file)."""
    (tmp_path / "tin.qml").mkdir()
    r = cli.run(csv, "-o", "tin.shp", "--qgis-style", "--overwrite", cwd=tmp_path, code=1)
    assert r.output.strip().splitlines() == ["Error: tin.qml is a folder, not an output file"]
    assert sorted(os.listdir(tmp_path)) == sorted(["pts.csv", "tin.qml"])
