"""Headless QGIS runs of the tinbuild Processing provider, for tests/test_qgis_provider.py.

Run by the system's Python (the one QGIS's bindings belong to), never collected by pytest:

    QT_QPA_PLATFORM=offscreen /usr/bin/python3 tests/qgis_headless.py CONFIG.json

CONFIG.json: ``plugin_dir`` (the folder holding ``tinbuild_processing/``), ``exe`` (the tinbuild
executable), ``sample_data``, ``work`` (an empty folder for every output), ``results`` (where the
JSON answer goes). Each scenario records what it saw (or the exception it got); the tests judge.
"""

import csv
import gc
import json
import os
import sys
import traceback

CONFIG = json.load(open(sys.argv[1]))
sys.path.insert(0, CONFIG["plugin_dir"])
sys.path.insert(0, "/usr/share/qgis/python/plugins")  # the Processing plugin (Debian's path)

from qgis.core import (  # noqa: E402
    QgsApplication,
    QgsFeature,
    QgsGeometry,
    QgsProcessingException,
    QgsProcessingFeatureSourceDefinition,
    QgsProcessingFeedback,
    QgsProcessingUtils,
    QgsProject,
    QgsRasterLayer,
    QgsVectorFileWriter,
    QgsVectorLayer,
)

app = QgsApplication([], False)
app.initQgis()

from processing.core.Processing import Processing  # noqa: E402

Processing.initialize()
import processing  # noqa: E402
from processing.core.ProcessingConfig import ProcessingConfig  # noqa: E402
from tinbuild_processing.provider import TinbuildProvider  # noqa: E402

WORK = CONFIG["work"]
MEUSE = os.path.join(CONFIG["sample_data"], "meuse.csv")


class Feedback(QgsProcessingFeedback):
    """Keeps what the algorithm reported."""

    def __init__(self):
        super().__init__()
        self.progress, self.warnings, self.infos = [], [], []

    def setProgress(self, value):
        self.progress.append(value)
        super().setProgress(value)

    def pushWarning(self, text):
        self.warnings.append(text)

    def pushInfo(self, text):
        self.infos.append(text)

    def pushCommandInfo(self, text):
        self.infos.append(text)


class CancelOnProgress(Feedback):
    """A user pressing Cancel as soon as the command reports its first progress."""

    def setProgress(self, value):
        super().setProgress(value)
        self.cancel()


def folder(name):
    path = os.path.join(WORK, name)
    os.makedirs(path)
    return path


def listing(path):
    return sorted(os.listdir(path))


def temp_leftovers():
    return [n for n in os.listdir(QgsProcessingUtils.tempFolder()) if n.startswith("tinbuild_")]


def raster(path):
    layer = QgsRasterLayer(path, "dem")
    e = layer.extent()
    return {
        "valid": layer.isValid(),
        "crs": layer.crs().authid(),
        "width": layer.width(),
        "height": layer.height(),
        "extent": [e.xMinimum(), e.yMinimum(), e.xMaximum(), e.yMaximum()],
    }


def vector(source):
    layer = QgsVectorLayer(source, "v", "ogr")
    e = layer.extent()
    return {
        "valid": layer.isValid(),
        "crs": layer.crs().authid(),
        "count": layer.featureCount(),
        "extent": [e.xMinimum(), e.yMinimum(), e.xMaximum(), e.yMaximum()],
        "fields": layer.fields().names(),
    }


def run(alg, params, feedback=None):
    """processing.run, the exception's message instead of a result when it fails."""
    feedback = feedback or Feedback()
    try:
        results = processing.run(alg, params, feedback=feedback)
    except QgsProcessingException as exc:
        return {"error": str(exc), "progress": feedback.progress}
    return {
        "results": results,
        "progress": feedback.progress,
        "warnings": feedback.warnings,
        "infos": feedback.infos,
    }


def scenario_provider():
    provider = QgsApplication.processingRegistry().providerById("tinbuild")
    params = {a.id(): [p.name() for p in a.parameterDefinitions()] for a in provider.algorithms()}
    return {
        "class": type(provider).__name__,
        "algorithms": sorted(params),
        "params": params,
        "outputs": {
            a.id(): [o.name() for o in a.outputDefinitions()] for a in provider.algorithms()
        },
        "setting": ProcessingConfig.getSetting("TINBUILD_EXE"),
    }


def scenario_dem():
    out = os.path.join(folder("dem"), "dem.tif")
    answer = run(
        "tinbuild:dem", {"INPUT": MEUSE, "Z_FIELD": "elev", "RESOLUTION": 40, "OUTPUT": out}
    )
    answer["layer"] = raster(out)
    answer["files"] = listing(os.path.dirname(out))
    return answer


def scenario_dem_trims():
    """MAX_EDGE (every long triangle) and CONCAVITY (the peel) reach the command, in the DEM
    algorithm too: each removes cells the untrimmed DEM has."""
    import numpy as np
    from osgeo import gdal

    base = folder("dem_trims")
    answer = {}
    for key, params in (
        ("plain", {}),
        ("max_edge", {"MAX_EDGE": "150"}),
        ("concavity", {"CONCAVITY": "auto"}),
    ):
        out = os.path.join(base, f"{key}.tif")
        got = run(
            "tinbuild:dem",
            {"INPUT": MEUSE, "Z_FIELD": "elev", "RESOLUTION": 40, "OUTPUT": out, **params},
        )
        ds = gdal.Open(out) if "results" in got else None
        if ds is not None:
            band = ds.GetRasterBand(1)
            got["data_cells"] = int(np.count_nonzero(band.ReadAsArray() != band.GetNoDataValue()))
        got["command"] = [i for i in got.get("infos", []) if "--overwrite" in i]
        answer[key] = got
    return answer


def scenario_simplified():
    """Z_TOLERANCE reaches the command (TIN and DEM algorithms): fewer points, within it."""
    base = folder("simplified")
    answer = {}
    for key, params in (("plain", {}), ("simplified", {"Z_TOLERANCE": 0.5})):
        out = os.path.join(base, f"{key}.gpkg")
        got = run("tinbuild:tin", {"INPUT": MEUSE, "Z_FIELD": "elev", "OUTPUT": out, **params})
        if "NODES" in got.get("results", {}):
            got["nodes"] = vector(got["results"]["NODES"])["count"]
        got["command"] = [i for i in got.get("infos", []) if "--overwrite" in i]
        answer[key] = got
    out = os.path.join(base, "dem.tif")
    got = run("tinbuild:dem", {"INPUT": MEUSE, "Z_FIELD": "elev", "RESOLUTION": 40,
                               "Z_TOLERANCE": 0.5, "OUTPUT": out})  # fmt: skip
    got["command"] = [i for i in got.get("infos", []) if "--overwrite" in i]
    answer["dem"] = got
    return answer


def scenario_tiles():
    base = folder("tiles_out")
    mosaic = os.path.join(base, "mosaic.vrt")
    out = os.path.join(base, "dem")
    answer = run(
        "tinbuild:tiles",
        {"FOLDER": CONFIG["tiles"], "PATTERN": "*.las", "RESOLUTION": 10, "TAP": True,
         "JOBS": 2, "OUTPUT_FOLDER": out, "MOSAIC": mosaic},
    )  # fmt: skip
    answer["tile_files"] = sorted(n for n in os.listdir(out) if n.endswith(".tif"))
    answer["mosaic"] = {**raster(mosaic), "path": mosaic}
    return answer


def scenario_tiles_flatten():
    """FLATTEN reaches the batch: sample_data/tiles (the AHN canal's lidar) in 20 m tiles."""
    base = folder("tiles_flatten")
    mosaic = os.path.join(base, "flat.vrt")
    canal = os.path.join(CONFIG["sample_data"], "ahn_canal.geojson")
    answer = run(
        "tinbuild:tiles",
        {"FOLDER": os.path.join(CONFIG["sample_data"], "tiles"), "PATTERN": "*.laz",
         "CLASSES": "2,9", "MODE": 1, "TILE_SIZE": 20.0, "RESOLUTION": 0.5, "TAP": True,
         "FLATTEN": QgsVectorLayer(canal, "canal", "ogr"), "OUTPUT_FOLDER": base,
         "MOSAIC": mosaic},
    )  # fmt: skip
    answer["command"] = [i for i in answer.get("infos", []) if "--mosaic" in i]
    answer["mosaic"] = mosaic
    return answer


def scenario_tiles_no_files():
    return run(
        "tinbuild:tiles",
        {"FOLDER": CONFIG["tiles"], "PATTERN": "*.nothing", "RESOLUTION": 10,
         "OUTPUT_FOLDER": folder("tiles_none"),
         "MOSAIC": os.path.join(WORK, "never.vrt")},
    )  # fmt: skip


def scenario_dem_flatten():
    """FLATTEN (a polygon layer of a file) and FLATTEN_Z reach the command: the water's cells
    are flat at the level."""
    out = os.path.join(folder("dem_flatten"), "dem.tif")
    oxbow = os.path.join(CONFIG["sample_data"], "meuse_oxbow.geojson")
    water = QgsVectorLayer(oxbow, "oxbow", "ogr")
    answer = run(
        "tinbuild:dem",
        {"INPUT": MEUSE, "Z_FIELD": "elev", "RESOLUTION": 20, "FLATTEN": water,
         "FLATTEN_Z": "level", "OUTPUT": out},
    )  # fmt: skip
    answer["command"] = [i for i in answer.get("infos", []) if "--overwrite" in i]
    answer["out"] = out
    return answer


def scenario_dem_extent_tap():
    out = os.path.join(folder("dem_tap"), "dem.tif")
    # the extent in another CRS (WGS 84): the algorithm transforms it to the points' CRS
    answer = run(
        "tinbuild:dem",
        {
            "INPUT": MEUSE,
            "Z_FIELD": "elev",
            "RESOLUTION": 100,
            "EXTENT": CONFIG["extent_wgs84"],
            "TAP": True,
            "OUTPUT": out,
        },
    )
    answer["layer"] = raster(out)
    return answer


def scenario_tin():
    rows = list(csv.DictReader(open(MEUSE)))
    a, b = rows[10], rows[100]
    lines = QgsVectorLayer("LineString?crs=EPSG:28992", "ridge", "memory")
    feature = QgsFeature()
    feature.setGeometry(QgsGeometry.fromWkt(f"LineString ({a['x']} {a['y']}, {b['x']} {b['y']})"))
    lines.dataProvider().addFeatures([feature])
    out = os.path.join(folder("tin"), "tin.gpkg")
    answer = run(
        "tinbuild:tin",
        {
            "INPUT": MEUSE,
            "Z_FIELD": "elev",
            "BREAKLINES": [lines],
            "CONTOUR_INTERVAL": 1,
            "OUTPUT": out,
        },
    )
    results = answer.get("results", {})
    for name in ("TRIANGLES", "NODES", "EDGES", "HULL", "CONTOURS"):
        if name in results:
            answer[name] = vector(results[name])
    if "EDGES" in results:
        edges = QgsVectorLayer(results["EDGES"], "edges", "ogr")
        answer["hard_edges"] = sum(1 for f in edges.getFeatures() if f["constraint"] == "hard")
    answer["files"] = listing(os.path.dirname(out))
    answer["temp_leftovers"] = temp_leftovers()
    return answer


def scenario_soft_breakline_file():
    """A line layer read from a GeoPackage: passed to the command by its file, not exported."""
    rows = list(csv.DictReader(open(MEUSE)))
    a, b = rows[20], rows[120]
    memory = QgsVectorLayer("LineString?crs=EPSG:28992", "road", "memory")
    feature = QgsFeature()
    feature.setGeometry(QgsGeometry.fromWkt(f"LineString ({a['x']} {a['y']}, {b['x']} {b['y']})"))
    memory.dataProvider().addFeatures([feature])
    lines_path = os.path.join(folder("soft_lines"), "road.gpkg")
    options = QgsVectorFileWriter.SaveVectorOptions()
    options.driverName = "GPKG"
    QgsVectorFileWriter.writeAsVectorFormatV3(
        memory, lines_path, QgsProject.instance().transformContext(), options
    )
    lines = QgsVectorLayer(lines_path, "road", "ogr")
    out = os.path.join(folder("soft"), "tin.gpkg")
    answer = run(
        "tinbuild:tin",
        {"INPUT": MEUSE, "Z_FIELD": "elev", "SOFT_BREAKLINES": [lines], "OUTPUT": out},
    )
    answer["lines_path"] = lines_path
    if "results" in answer:
        edges = QgsVectorLayer(answer["results"]["EDGES"], "edges", "ogr")
        answer["soft_edges"] = sum(1 for f in edges.getFeatures() if f["constraint"] == "soft")
    return answer


def scenario_selection():
    uri = f"file://{MEUSE}?type=csv&xField=x&yField=y&crs=EPSG:28992"
    layer = QgsVectorLayer(uri, "meuse", "delimitedtext")
    QgsProject.instance().addMapLayer(layer)
    ids = [f.id() for f in layer.getFeatures()][:40]
    layer.selectByIds(ids)
    out = os.path.join(folder("selection"), "sel.gpkg")
    source = QgsProcessingFeatureSourceDefinition(layer.id(), True)
    answer = run("tinbuild:tin", {"INPUT": source, "Z_FIELD": "elev", "OUTPUT": out})
    answer["selected"] = layer.selectedFeatureCount()
    if "results" in answer:
        answer["NODES"] = vector(answer["results"]["NODES"])
    answer["temp_leftovers"] = temp_leftovers()
    return answer


def scenario_styles():
    """runAndLoadResults, as the toolbox does: the layers loaded, with their styles."""
    base = folder("styles")
    processing.runAndLoadResults(
        "tinbuild:dem",
        {
            "INPUT": MEUSE,
            "Z_FIELD": "elev",
            "RESOLUTION": 40,
            "DERIVED": [0, 1, 2],
            "OUTPUT": os.path.join(base, "dem.tif"),
        },
        feedback=Feedback(),
    )
    processing.runAndLoadResults(
        "tinbuild:tin",
        {
            "INPUT": MEUSE,
            "Z_FIELD": "elev",
            "CONTOUR_INTERVAL": 1,
            "OUTPUT": os.path.join(base, "tin.gpkg"),
        },
        feedback=Feedback(),
    )
    layers = {}
    for layer in QgsProject.instance().mapLayers().values():
        if layer.source().startswith(base):
            layers[layer.name()] = {"source": layer.source(), "renderer": layer.renderer().type()}
    return {"layers": layers}


def scenario_cancel():
    out_dir = folder("cancel")
    feedback = CancelOnProgress()
    answer = run(
        "tinbuild:dem",
        {
            "INPUT": MEUSE,
            "Z_FIELD": "elev",
            "RESOLUTION": 0.5,
            "OUTPUT": os.path.join(out_dir, "big.tif"),
        },
        feedback,
    )
    answer["files"] = listing(out_dir)
    answer["temp_leftovers"] = temp_leftovers()
    return answer


def scenario_bad_column():
    out_dir = folder("bad_column")
    answer = run(
        "tinbuild:dem",
        {
            "INPUT": MEUSE,
            "Z_FIELD": "no_such_column",
            "RESOLUTION": 40,
            "OUTPUT": os.path.join(out_dir, "dem.tif"),
        },
    )
    answer["files"] = listing(out_dir)
    return answer


def scenario_bad_option():
    return run(
        "tinbuild:tin",
        {
            "INPUT": MEUSE,
            "Z_FIELD": "elev",
            "MAX_EDGE": "long",
            "OUTPUT": os.path.join(folder("bad_option"), "t.gpkg"),
        },
    )


def scenario_missing_exe():
    not_a_program = os.path.join(WORK, "tinbuild.txt")  # the setting accepts existing files only
    with open(not_a_program, "w") as f:
        f.write("not a program\n")
    ProcessingConfig.setSettingValue("TINBUILD_EXE", not_a_program)
    try:
        return run(
            "tinbuild:dem",
            {
                "INPUT": MEUSE,
                "Z_FIELD": "elev",
                "RESOLUTION": 40,
                "OUTPUT": os.path.join(WORK, "never.tif"),
            },
        )
    finally:
        ProcessingConfig.setSettingValue("TINBUILD_EXE", CONFIG["exe"])


def main():
    # as the issue promises a script: no reference kept, then a garbage collection
    assert QgsApplication.processingRegistry().addProvider(TinbuildProvider())
    gc.collect()
    ProcessingConfig.setSettingValue("TINBUILD_EXE", CONFIG["exe"])
    provider = QgsApplication.processingRegistry().providerById("tinbuild")
    provider.refreshAlgorithms()  # as the options dialog does after a change: asks --help again
    answers = {}
    for name, function in sorted(globals().items()):
        if name.startswith("scenario_"):
            try:
                answers[name[len("scenario_") :]] = function()
            except Exception:
                answers[name[len("scenario_") :]] = {"crashed": traceback.format_exc()}
    with open(CONFIG["results"], "w") as f:
        json.dump(answers, f, indent=1)


main()
app.exitQgis()
