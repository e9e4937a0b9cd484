"""QGIS styles inside a GeoPackage (--qgis-style with a .gpkg): one default style per layer in
its ``layer_styles`` table, no ``.qml`` sidecar; and the real QGIS, headless, opening the files
with those styles applied (skipped where /usr/bin/python3 cannot import qgis.core)."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
from xml.etree import ElementTree as ET

import numpy as np
import pyogrio
import pytest

from cli_support import run_cli
from scenes import make_ridge, ridge, write_lines
from tinbuild import triangulate
from tinbuild.errors import OutputError
from tinbuild.io.write.qml import EDGE_CLASSES
from tinbuild.io.write.vector_out import EDGE_CONSTRAINTS, write_tin

LAYERS = {  # layer -> (renderer type, QGIS geometry type of the style)
    "triangles": ("graduatedSymbol", "2"),
    "nodes": ("singleSymbol", "0"),
    "edges": ("categorizedSymbol", "1"),
    "hull": ("singleSymbol", "2"),
    "contours": ("RuleRenderer", "1"),
}
INTERVAL, BASE = (
    0.5,
    0.25,
)  # levels 5.25, 5.75, ...: index levels where (elev - 0.25) / 2.5 is whole


@pytest.fixture(scope="module")
def styled(tmp_path_factory):
    """tin.gpkg of a ridge with a hard and a soft breakline and contours, with --qgis-style;
    plain.gpkg the same without it."""
    d = make_ridge(tmp_path_factory.mktemp("styled"))
    xs = np.linspace(0.0, 100.0, 21)
    write_lines(d / "soft.gpkg", [[(x, 30.0, ridge(x)) for x in xs]])
    common = ["pts.csv", "--breaklines", "ridge.gpkg", "--soft-breaklines", "soft.gpkg"]
    common += ["--contours", INTERVAL, "--contour-base", BASE, "-q"]
    run_cli(*common, "-o", "tin.gpkg", "--qgis-style", cwd=d)
    run_cli(*common, "-o", "plain.gpkg", cwd=d)
    return d


def rows(path) -> list[dict]:
    con = sqlite3.connect(path)
    con.row_factory = sqlite3.Row
    try:
        return [dict(r) for r in con.execute("SELECT * FROM layer_styles ORDER BY id")]
    finally:
        con.close()


def query(path, sql):
    con = sqlite3.connect(path)
    try:
        return con.execute(sql).fetchall()
    finally:
        con.close()


def qml(text: str) -> ET.Element:
    assert text.startswith("<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>")
    root = ET.fromstring(text)
    assert root.tag == "qgis" and root.get("version").startswith("3.")
    return root


def test_gpkg_holds_one_default_style_per_layer(styled):
    path = styled / "tin.gpkg"
    assert not os.path.exists(styled / "tin.qml")  # the styles are inside, no sidecar
    styles = rows(path)
    assert [r["f_table_name"] for r in styles] == list(LAYERS)
    geometry_columns = dict(
        query(path, "SELECT table_name, column_name FROM gpkg_geometry_columns")
    )
    for r in styles:
        name = r["f_table_name"]
        # what QGIS's loadStoredStyle selects: schema '', the table and its geometry column
        assert r["f_table_schema"] == "" and r["f_table_catalog"] == ""
        assert r["f_geometry_column"] == geometry_columns[name] == "geom"
        assert r["useAsDefault"] == 1 and r["styleName"] == name
        root = qml(r["styleQML"])
        renderer, geometry = LAYERS[name]
        assert root.find("renderer-v2").get("type") == renderer, name
        assert root.find("layerGeometryType").text == geometry, name
    # registered as QGIS (through GDAL) registers it: an attributes table, counted
    assert query(path, "SELECT data_type FROM gpkg_contents WHERE table_name = 'layer_styles'") == [
        ("attributes",)
    ]
    assert query(path, "SELECT feature_count FROM gpkg_ogr_contents WHERE "
                 "table_name = 'layer_styles'") == [(5,)]  # fmt: skip
    assert query(path, "PRAGMA integrity_check") == [("ok",)]
    # the same layers as without styles, and the same rows
    assert pyogrio.list_layers(styled / "plain.gpkg")[:, 0].tolist() == list(LAYERS)
    assert pyogrio.list_layers(path)[:, 0].tolist() == [*LAYERS, "layer_styles"]
    assert not query(styled / "plain.gpkg", "SELECT name FROM sqlite_master WHERE name = "
                     "'layer_styles'")  # fmt: skip


def styles_of(path) -> dict[str, ET.Element]:
    return {r["f_table_name"]: qml(r["styleQML"]) for r in rows(path)}


def test_gpkg_styles_fit_the_layers_data(styled):
    path = styled / "tin.gpkg"
    styles = styles_of(path)
    # triangles: every z_mean in a class of the ramp
    z_mean = np.array(query(path, "SELECT z_mean FROM triangles"), dtype=float)
    ranges = styles["triangles"].findall("renderer-v2/ranges/range")
    assert styles["triangles"].find("renderer-v2").get("attr") == "z_mean" and len(ranges) == 10
    assert (
        float(ranges[0].get("lower")) < z_mean.min()
        and float(ranges[-1].get("upper")) > z_mean.max()
    )
    # edges: a category (and its own look) for every constraint value of the layer
    rend = styles["edges"].find("renderer-v2")
    assert rend.get("attr") == "constraint" and rend.get("symbollevels") == "1"
    values = {c.get("value"): c.get("symbol") for c in rend.findall("categories/category")}
    present = {v for (v,) in query(path, 'SELECT DISTINCT "constraint" FROM edges')}
    assert present == {"none", "hard", "soft"} == set(values) == set(EDGE_CONSTRAINTS)
    looks = {}
    for sym in rend.findall("symbols/symbol"):
        props = {p.get("k"): p.get("v") for p in sym.findall("layer/prop")}
        looks[sym.get("name")] = (props["line_color"], props["line_width"], props["line_style"])
    assert len({looks[values[v]] for v in values}) == 3  # three different lines
    width = {v: float(looks[values[v]][1]) for v in values}
    assert width["none"] < width["soft"] < width["hard"]
    # hull: an outline, no fill
    props = {p.get("k"): p.get("v") for p in styles["hull"].findall(".//symbol/layer/prop")}
    assert props["style"] == "no" and props["outline_style"] == "solid"
    # nodes: small markers
    props = {p.get("k"): p.get("v") for p in styles["nodes"].findall(".//symbol/layer/prop")}
    assert float(props["size"]) <= 1.5 and props["size_unit"] == "MM"
    # contours: two rules, the index one thicker and labelled with elev
    root = styles["contours"]
    rules = root.findall("renderer-v2/rules/rule")
    assert [r.get("filter") == "ELSE" for r in rules] == [False, True]
    widths = {
        s.get("name"): float(
            {p.get("k"): p.get("v") for p in s.findall("layer/prop")}["line_width"]
        )
        for s in root.findall("renderer-v2/symbols/symbol")
    }
    assert widths[rules[0].get("symbol")] > widths[rules[1].get("symbol")]
    assert root.get("labelsEnabled") == "1"
    label = root.find("labeling/rules/rule")
    assert label.get("filter") == rules[0].get("filter")
    assert label.find("settings/text-style").get("fieldName") == "elev"
    assert f"{INTERVAL!r}" in label.get("filter") and f"{BASE!r}" in label.get("filter")


def test_edge_classes_are_the_edge_constraints():
    assert [c[0] for c in EDGE_CLASSES] == ["none", "soft", "hard"]
    assert set(EDGE_CONSTRAINTS) == {c[0] for c in EDGE_CLASSES}


def test_gpkg_style_is_not_a_sidecar_target(tmp_path):
    """A .qml next to a .gpkg is not written any more (it was applied to every layer): one
    already there is left alone without --overwrite, and a .gpkg and a .tif of one stem no
    longer share it."""
    make_ridge(tmp_path)
    (tmp_path / "tin.qml").write_text("mine")
    run_cli("pts.csv", "-o", "tin.gpkg", "--qgis-style", "-q", cwd=tmp_path)
    assert (tmp_path / "tin.qml").read_text() == "mine"
    assert [r["f_table_name"] for r in rows(tmp_path / "tin.gpkg")] == [
        "triangles", "nodes", "edges", "hull"
    ]  # fmt: skip
    run_cli("pts.csv", "-o", "x.gpkg", "-o", "x.tif", "-r", "5", "--qgis-style", "-q", cwd=tmp_path)
    dem_style = qml((tmp_path / "x.qml").read_text())
    assert dem_style.find("pipe/rasterrenderer").get("type") == "singlebandpseudocolor"
    assert len(rows(tmp_path / "x.gpkg")) == 4


@pytest.fixture(scope="module")
def small_tin():
    rng = np.random.default_rng(3)
    xy = rng.uniform(0, 10, (60, 2))
    return triangulate(np.column_stack([xy, xy[:, 0] + xy[:, 1]]))


def test_gpkg_style_failure_leaves_no_file_and_the_old_one_intact(tmp_path, small_tin):
    """The styles are written inside the GeoPackage's atomic write: a style that cannot be
    written (here: for a layer the file does not have) leaves no file, and an old one as it was."""
    out = tmp_path / "tin.gpkg"
    with pytest.raises(OutputError, match="a style for no layer of .*: lakes"):
        write_tin(out, small_tin, styles={"triangles": "<qgis/>", "lakes": "<qgis/>"})
    assert os.listdir(tmp_path) == []
    out.write_bytes(b"old")
    with pytest.raises(OutputError, match="lakes"):
        write_tin(out, small_tin, overwrite=True, styles={"lakes": "<qgis/>"})
    assert os.listdir(tmp_path) == ["tin.gpkg"] and out.read_bytes() == b"old"
    with pytest.raises(OutputError, match="only a GeoPackage holds layer styles"):
        write_tin(tmp_path / "tin.shp", small_tin, styles={"triangles": "<qgis/>"})
    assert os.listdir(tmp_path) == ["tin.gpkg"]


# --------------------------------------------------------------------------------------------
# the real QGIS (Debian's python3-qgis), headless, in its own interpreter

QGIS_PYTHON = "/usr/bin/python3"

QGIS_SCRIPT = r"""
import json, sys
from qgis.core import (QgsApplication, QgsExpression, QgsExpressionContext, QgsRasterLayer,
                       QgsVectorLayer)
app = QgsApplication([], False)
app.initQgis()
out = {}
for source, name in json.loads(sys.argv[1]):
    if name == "raster":
        layer = QgsRasterLayer(source, "dem")
        out[source] = {"valid": layer.isValid(), "renderer": layer.renderer().type()}
        continue
    layer = QgsVectorLayer(source if name is None else f"{source}|layername={name}", "x", "ogr")
    r = layer.renderer()
    info = {"valid": layer.isValid(), "renderer": r.type(), "labels": layer.labelsEnabled()}
    if r.type() == "graduatedSymbol":
        info["attr"] = r.classAttribute()
        info["ranges"] = len(r.ranges())
    if r.type() == "categorizedSymbol":
        info["attr"] = r.classAttribute()
        categories = r.categories()  # copies: keep them alive while their symbols are read
        info["categories"] = {c.value(): c.symbol().clone().width() for c in categories}
    if r.type() == "singleSymbol":
        symbol = r.symbol()
        info["symbol"] = symbol.type()  # 0 marker, 1 line, 2 fill
        if symbol.type() == 0:
            info["size"] = symbol.size()
        if symbol.type() == 2:
            info["brush"] = int(symbol.symbolLayer(0).brushStyle())  # 0: Qt.NoBrush
    if r.type() == "RuleRenderer":
        rules = r.rootRule().children()
        info["widths"] = [rule.symbol().clone().width() for rule in rules]
        labeling = layer.labeling()
        label = labeling.rootRule().children()[0]
        info["label_field"] = label.settings().fieldName
        index = QgsExpression(label.filterExpression())
        context = QgsExpressionContext()
        info["index_levels"] = []
        for feature in layer.getFeatures():
            context.setFeature(feature)
            if index.evaluate(context):
                info["index_levels"].append(feature["elev"])
        info["levels"] = [f["elev"] for f in layer.getFeatures()]
    out[f"{source}|{name}"] = info
print(json.dumps(out))
"""


def _qgis_env(tmp_path) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    home = tmp_path / "qgis_home"
    runtime, temp = home / "run", home / "tmp"
    for folder in (runtime, temp):
        folder.mkdir(parents=True, exist_ok=True)
        folder.chmod(0o700)
    # QGIS and Qt write their settings, caches and temporary files under these: all in tmp_path
    env.update(QT_QPA_PLATFORM="offscreen", HOME=str(home), XDG_RUNTIME_DIR=str(runtime),
               XDG_CONFIG_HOME=str(home / "config"), XDG_DATA_HOME=str(home / "data"),
               XDG_CACHE_HOME=str(home / "cache"), TMPDIR=str(temp))  # fmt: skip
    return env


@pytest.fixture(scope="module")
def qgis(tmp_path_factory):
    """A function running :data:`QGIS_SCRIPT` on ``[(source, layer name)]`` in QGIS."""
    tmp = tmp_path_factory.mktemp("qgis")
    env = _qgis_env(tmp)
    if not os.path.exists(QGIS_PYTHON):
        pytest.skip(f"no {QGIS_PYTHON}: QGIS (Debian's python3-qgis) cannot be run here")
    probe = subprocess.run([QGIS_PYTHON, "-c", "import qgis.core"], env=env,
                           capture_output=True, text=True, timeout=120)  # fmt: skip
    if probe.returncode != 0:
        pytest.skip(
            f"{QGIS_PYTHON} cannot import qgis.core (apt-get install python3-qgis qgis): "
            + (probe.stderr.strip().splitlines() or ["no message"])[-1]
        )
    script = tmp / "open_in_qgis.py"
    script.write_text(QGIS_SCRIPT)

    def run(layers):
        done = subprocess.run([QGIS_PYTHON, str(script), json.dumps(layers)], env=env, cwd=tmp,
                              capture_output=True, text=True, timeout=300)  # fmt: skip
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout.strip().splitlines()[-1])

    return run


def test_qgis_opens_the_gpkg_with_each_layers_style(styled, qgis):
    path = str(styled / "tin.gpkg")
    plain = str(styled / "plain.gpkg")
    got = qgis([[path, name] for name in LAYERS] + [[plain, "triangles"], [plain, "hull"]])
    for name, (renderer, _) in LAYERS.items():
        assert got[f"{path}|{name}"]["valid"] and got[f"{path}|{name}"]["renderer"] == renderer
    tri = got[f"{path}|triangles"]
    assert tri["attr"] == "z_mean" and tri["ranges"] == 10
    edges = got[f"{path}|edges"]
    assert edges["attr"] == "constraint"
    assert edges["categories"]["none"] < edges["categories"]["soft"] < edges["categories"]["hard"]
    assert got[f"{path}|hull"]["brush"] == 0  # outline only
    nodes = got[f"{path}|nodes"]
    assert nodes["symbol"] == 0 and nodes["size"] == 1.0  # QGIS's own default is 2
    contours = got[f"{path}|contours"]
    assert contours["labels"] and contours["label_field"] == "elev"
    assert contours["widths"][0] > contours["widths"][1]
    # QGIS evaluates the index rule on every line: true exactly on every fifth level
    levels = np.array(contours["levels"])
    k = (levels - BASE) / INTERVAL
    assert np.allclose(k, np.round(k))
    expected = sorted(levels[np.round(k).astype(int) % 5 == 0].tolist())
    assert sorted(contours["index_levels"]) == expected and len(set(expected)) >= 2
    # without --qgis-style QGIS draws its default: what the styles change is seen
    assert got[f"{plain}|triangles"]["renderer"] == "singleSymbol"
    assert got[f"{plain}|hull"]["brush"] != 0


def test_qgis_applies_the_sidecars_of_a_dem_and_a_shapefile(tmp_path, qgis):
    make_ridge(tmp_path)
    run_cli("pts.csv", "-o", "tin.shp", "-o", "dem.tif", "-r", "2", "--also", "hillshade",
            "--qgis-style", "-q", cwd=tmp_path)  # fmt: skip
    got = qgis([[str(tmp_path / "tin.shp"), None], [str(tmp_path / "dem.tif"), "raster"],
                [str(tmp_path / "dem_hillshade.tif"), "raster"]])  # fmt: skip
    assert got[f"{tmp_path / 'tin.shp'}|None"]["renderer"] == "graduatedSymbol"
    assert got[str(tmp_path / "dem.tif")]["renderer"] == "singlebandpseudocolor"
    assert got[str(tmp_path / "dem_hillshade.tif")]["renderer"] == "singlebandgray"
