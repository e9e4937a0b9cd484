"""The QGIS plugin (qgis_plugin/tinbuild_processing): the command runner without QGIS, then the
Processing provider in a headless QGIS.

QGIS's Python bindings belong to the system's Python (/usr/bin/python3: ``apt-get install
python3-qgis qgis``), which cannot import this project's dependencies; so the QGIS tests run
``tests/qgis_headless.py`` in a subprocess of that Python, with ``QT_QPA_PLATFORM=offscreen``,
and judge the JSON it writes. They skip, saying why, where that Python has no QGIS.
"""

import csv
import json
import math
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import rasterio
import rasterio.windows

ROOT = Path(__file__).resolve().parent.parent
PLUGIN_ROOT = ROOT / "qgis_plugin"
sys.path.insert(0, str(PLUGIN_ROOT))

from tinbuild_processing import runner  # noqa: E402  (pure Python: no qgis import)

MEUSE = ROOT / "sample_data" / "meuse.csv"
EXE = str(Path(sys.executable).parent / "tinbuild")
SYSTEM_PYTHON = "/usr/bin/python3"
PROGRESS_LINE = "writing dem.tif: 0...10...20...30...40...50...60...70...80...90...100 - done.\n"


def feed_by_character(reader, text):
    events = []
    for ch in text:
        events.extend(reader.feed(ch))
    return events + reader.close()


def meuse_xy():
    with open(MEUSE, newline="") as f:
        rows = list(csv.DictReader(f))
    return [float(r["x"]) for r in rows], [float(r["y"]) for r in rows]


class Recorder:
    """runner.Callbacks that keep what they were told; ``cancel_on_progress`` presses Cancel at
    the first progress report."""

    def __init__(self, cancel_on_progress=False):
        self.progress, self.warnings, self.infos = [], [], []
        self.cancel_on_progress = cancel_on_progress

    def callbacks(self):
        return runner.Callbacks(
            progress=self.progress.append,
            warning=self.warnings.append,
            info=self.infos.append,
            is_canceled=lambda: self.cancel_on_progress and bool(self.progress),
        )


def everything_in(folder):
    return sorted(p.name for p in Path(folder).iterdir())


# --- reading the command's standard error ------------------------------------------------


def test_progress_is_read_while_the_line_is_written():
    reader = runner.StderrReader(outputs=1)
    events = feed_by_character(reader, PROGRESS_LINE)
    percents = [e.percent for e in events if e.kind == "progress"]
    assert percents[0] == 0.0 and percents[-1] == 100.0
    assert percents == sorted(set(percents))  # each step once, never backwards
    assert percents == [2.5 * k for k in range(41)]  # GDAL's 40 ticks, every one seen
    assert [e.kind for e in events] == ["progress"] * 41


def test_progress_is_overall_across_outputs():
    reader = runner.StderrReader(outputs=2)
    reader.feed(PROGRESS_LINE)
    assert reader.overall == 50.0
    reader.feed("writing tin.gpkg: 0...10...20")
    assert reader.overall == pytest.approx(50 + 20 / 2)
    reader.feed("...30...40...50...60...70...80...90...100 - done.\n")
    assert reader.overall == 100.0


def test_text_after_the_dots_is_a_line_of_its_own():
    reader = runner.StderrReader()
    events = feed_by_character(
        reader,
        "writing dem.tif: 0...10...20Warning: the z column has 3 gaps\n"
        "writing x.tif: 0...10Terminate signal: stopping (again to stop at once)\n"
        "Terminated: nothing written.\n",
    )
    assert ("warning", "the z column has 3 gaps") in [(e.kind, e.text) for e in events]
    infos = [e.text for e in events if e.kind == "info"]
    assert infos == ["Terminate signal: stopping (again to stop at once)"]
    assert reader.labels == {"writing dem.tif": 20.0, "writing x.tif": 10.0}
    assert reader.stopped == "Terminated: nothing written."


def test_usage_error_is_its_error_line_only():
    reader = runner.StderrReader()
    events = feed_by_character(
        reader,
        "Usage: tinbuild [OPTIONS] INPUT...\nTry 'tinbuild --help' for help.\n\n"
        "Error: Invalid value for '--max-edge': 'x' is neither a length nor 'auto'\n",
    )
    assert [(e.kind, e.text) for e in events] == [
        ("error", "Invalid value for '--max-edge': 'x' is neither a length nor 'auto'")
    ]


def test_a_line_that_only_looks_like_progress_is_information():
    reader = runner.StderrReader()
    events = feed_by_character(reader, "trimmed: 0 triangles\nDEM grid: 70 x 98 cells\n")
    assert [e.kind for e in events] == ["info", "info"]
    assert reader.labels == {}


# --- finding and running the command -----------------------------------------------------


def test_missing_executable_says_which_setting(tmp_path):
    with pytest.raises(runner.CommandError, match="TINBUILD_EXE") as info:
        runner.find_executable(str(tmp_path / "bin" / "tinbuild"))
    assert str(tmp_path / "bin" / "tinbuild") in info.value.message
    with pytest.raises(runner.CommandError, match="not found on PATH"):
        runner.find_executable("tinbuild-that-does-not-exist")


def test_executable_that_is_not_a_program_is_a_command_error(tmp_path):
    fake = tmp_path / "tinbuild"
    fake.write_text("not a program\n")
    fake.chmod(0o755)
    exe = runner.find_executable(str(fake))  # it exists and may be run
    with pytest.raises(runner.CommandError, match=f"cannot run {exe}: .*TINBUILD_EXE"):
        runner.run([exe, "--version"], Recorder().callbacks())


def test_child_environment_drops_qgis_python(tmp_path):
    qgis_python = tmp_path / "qgis_python"
    (qgis_python / "qgis").mkdir(parents=True)
    other = tmp_path / "other"
    other.mkdir()
    env = runner.child_environment(
        {
            "PYTHONHOME": "/opt/qgis/python",
            "PYTHONPATH": f"{qgis_python}{os.pathsep}{other}",
            "PATH": "/usr/bin",
        }
    )
    assert env == {"PYTHONPATH": str(other), "PATH": "/usr/bin"}
    assert runner.child_environment({"PYTHONPATH": str(qgis_python)}) == {}


def test_help_gives_the_command_options():
    options = runner.command_options(EXE)
    for option in ("--res", "--bounds", "--tap", "--also", "--max-edge", "--progress", "--z"):
        assert option in options
    assert "cell size" in options["--res"].lower()
    assert runner.command_options(EXE) is options  # asked once


def test_bad_column_is_the_commands_error_line(tmp_path):
    args = [EXE, str(MEUSE), "--z", "no_such_column", "-o", str(tmp_path / "dem.tif"), "-r", "40"]
    direct = subprocess.run(args, capture_output=True, text=True, env=runner.child_environment())
    assert direct.returncode == 1
    error_line = direct.stderr.strip().splitlines()[-1]
    assert error_line.startswith("Error: ") and "no_such_column" in error_line
    with pytest.raises(runner.CommandError) as info:
        runner.run([*args, "--progress"], Recorder().callbacks())
    assert info.value.message == error_line[len("Error: ") :]
    assert info.value.exit_code == 1
    assert everything_in(tmp_path) == []


def test_run_reports_warnings_and_progress(tmp_path):
    out = tmp_path / "dem.tif"
    recorder = Recorder()
    args = [EXE, str(MEUSE), "--crs", "EPSG:4326", "-o", str(out), "-r", "40", "--progress", "-v"]
    reader = runner.run(args, recorder.callbacks())
    assert recorder.progress[-1] == 100.0
    assert any("overrides the file's CRS" in w for w in recorder.warnings)
    assert any(i.startswith("read 155 points") for i in recorder.infos)
    assert reader.labels == {f"writing {out}": 100.0}
    assert out.is_file()


def test_cancel_terminates_the_command_and_leaves_nothing(tmp_path):
    recorder = Recorder(cancel_on_progress=True)
    args = [EXE, str(MEUSE), "-o", str(tmp_path / "big.tif"), "-r", "0.5", "--progress"]
    with pytest.raises(runner.CommandCancelled) as info:
        runner.run(args, recorder.callbacks())
    assert info.value.exit_code == 143
    assert info.value.message == "Terminated: nothing written."
    assert recorder.progress and recorder.progress[-1] < 100.0
    assert everything_in(tmp_path) == []  # no output, no hidden temporary file


# --- the zip QGIS installs ----------------------------------------------------------------


def build_zip(folder):
    sys.path.insert(0, str(PLUGIN_ROOT))
    import package

    return Path(package.build(str(folder / "tinbuild_processing.zip")))


def test_package_is_a_zip_qgis_installs(tmp_path):
    path = build_zip(tmp_path)
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
        metadata = zf.read("tinbuild_processing/metadata.txt").decode()
    assert all(n.startswith("tinbuild_processing/") for n in names)
    assert [n for n in names if n.endswith("metadata.txt")] == ["tinbuild_processing/metadata.txt"]
    for module in ("__init__", "plugin", "provider", "base", "runner", "tin", "dem"):
        assert f"tinbuild_processing/{module}.py" in names
    assert "tinbuild_processing/icon.svg" in names
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]
    fields = dict(line.split("=", 1) for line in metadata.splitlines() if "=" in line)
    assert fields["qgisMinimumVersion"] == "3.22"
    assert fields["hasProcessingProvider"] == "yes"
    assert fields["icon"] == "icon.svg"
    assert everything_in(tmp_path) == ["tinbuild_processing.zip"]  # no .part left


# --- the provider in a headless QGIS ------------------------------------------------------


def _system_qgis() -> str | None:
    """Why the QGIS tests cannot run here, or None."""
    if not os.path.exists(SYSTEM_PYTHON):
        return f"{SYSTEM_PYTHON} does not exist"
    probe = subprocess.run(
        [SYSTEM_PYTHON, "-c", "import qgis.core"],
        capture_output=True,
        text=True,
        env={**runner.child_environment(), "QT_QPA_PLATFORM": "offscreen"},
    )
    if probe.returncode != 0:
        return (
            f"{SYSTEM_PYTHON} cannot import qgis.core (apt-get install python3-qgis qgis): "
            + (probe.stderr.strip().splitlines() or ["?"])[-1]
        )
    return None


WHY_NO_QGIS = _system_qgis()
needs_qgis = pytest.mark.skipif(WHY_NO_QGIS is not None, reason=str(WHY_NO_QGIS))
RD_BOX = (179000.0, 330000.0, 180500.0, 332500.0)  # EPSG:28992


def wgs84_box():
    """RD_BOX in WGS 84 (lon/lat), and that box transformed back to EPSG:28992 (pyproj)."""
    from pyproj import Transformer

    to_wgs = Transformer.from_crs("EPSG:28992", "EPSG:4326", always_xy=True)
    wgs = to_wgs.transform_bounds(*RD_BOX, densify_pts=21)
    back = Transformer.from_crs("EPSG:4326", "EPSG:28992", always_xy=True)
    return wgs, back.transform_bounds(*wgs, densify_pts=21)


@pytest.fixture(scope="module")
def qgis(tmp_path_factory):
    """Every scenario of tests/qgis_headless.py, run once in a headless QGIS with the plugin
    installed from the zip ``package.py`` writes."""
    if WHY_NO_QGIS is not None:
        pytest.skip(WHY_NO_QGIS)
    base = tmp_path_factory.mktemp("qgis")
    plugins = base / "plugins"
    with zipfile.ZipFile(build_zip(base)) as zf:
        zf.extractall(plugins)
    for name in ("home", "tmp", "run", "work"):
        (base / name).mkdir(mode=0o700)
    wgs, _ = wgs84_box()
    config = {
        "plugin_dir": str(plugins),
        "exe": EXE,
        "sample_data": str(ROOT / "sample_data"),
        "work": str(base / "work"),
        "results": str(base / "results.json"),
        "extent_wgs84": f"{wgs[0]},{wgs[2]},{wgs[1]},{wgs[3]} [EPSG:4326]",
        "tiles": _tile_folder(base / "tiles"),
    }
    (base / "config.json").write_text(json.dumps(config))
    env = runner.child_environment()  # QGIS's settings, caches and temporary files in tmp
    env.update(
        QT_QPA_PLATFORM="offscreen",
        HOME=str(base / "home"),
        TMPDIR=str(base / "tmp"),
        XDG_RUNTIME_DIR=str(base / "run"),
        XDG_CONFIG_HOME=str(base / "home" / ".config"),
        XDG_CACHE_HOME=str(base / "home" / ".cache"),
    )
    done = subprocess.run(
        [SYSTEM_PYTHON, str(ROOT / "tests" / "qgis_headless.py"), str(base / "config.json")],
        capture_output=True,
        text=True,
        env=env,
        cwd=str(ROOT),
        timeout=1200,
    )
    assert done.returncode == 0, done.stderr[-4000:]
    answers = json.loads((base / "results.json").read_text())
    answers["_tmp"] = str(base / "tmp")
    return answers


def _tile_folder(folder) -> str:
    """sample_data/simple.las cut into 2 x 2 LAS files: tinbuild:tiles reads a folder."""
    from tiles_support import split_las

    folder.mkdir()
    split_las(ROOT / "sample_data" / "simple.las", folder, 2, 2)
    return str(folder)


def answer(qgis, name):
    result = qgis[name]
    assert "crashed" not in result, result["crashed"]
    return result


@needs_qgis
def test_provider_registered_without_a_reference_keeps_its_algorithms(qgis):
    provider = answer(qgis, "provider")
    assert provider["class"] == "TinbuildProvider"  # not a bare QgsProcessingProvider
    assert provider["algorithms"] == ["tinbuild:dem", "tinbuild:tiles", "tinbuild:tin"]


@needs_qgis
def test_dem_max_edge_drops_long_triangles_and_concavity_peels_in_the_dem_algorithm(qgis):
    # the MAX_EDGE parameter kept the old peel's name and help after --max-edge changed meaning,
    # and the DEM algorithm had no CONCAVITY
    got = answer(qgis, "dem_trims")
    plain, max_edge, concavity = got["plain"], got["max_edge"], got["concavity"]
    for one in (plain, max_edge, concavity):
        assert "results" in one, one
    assert "--max-edge 150" in max_edge["command"][0]
    assert "--concavity auto" in concavity["command"][0]
    assert "--max-edge" not in plain["command"][0] and "--concavity" not in plain["command"][0]
    assert 0 < max_edge["data_cells"] < plain["data_cells"]
    assert 0 < concavity["data_cells"] < plain["data_cells"]


@needs_qgis
def test_dem_flatten_makes_the_water_flat_at_its_level(qgis):
    got = answer(qgis, "dem_flatten")
    assert "results" in got, got
    (command,) = got["command"]
    assert "--flatten" in command and "meuse_oxbow.geojson" in command
    assert "--flatten-z level" in command
    import shapely

    water = json.loads((ROOT / "sample_data" / "meuse_oxbow.geojson").read_text())
    oxbow = shapely.geometry.shape(water["features"][0]["geometry"])
    with rasterio.open(got["out"]) as ds:
        dem = ds.read(1)
        rows, cols = np.indices(dem.shape)
        x, y = (np.asarray(v) for v in ds.xy(rows.ravel(), cols.ravel()))
    inside = shapely.contains_xy(oxbow, x, y).reshape(dem.shape)
    assert inside.sum() > 20 and (dem[inside] == np.float32(5.5)).all()


@needs_qgis
def test_tiles_flatten_reaches_the_batch_and_its_mosaic_is_the_one_run(qgis, tmp_path):
    got = answer(qgis, "tiles_flatten")
    assert "results" in got, got
    (command,) = got["command"]
    assert "--flatten" in command and "ahn_canal.geojson" in command and "--tile-size" in command
    parts = sorted(str(p) for p in (ROOT / "sample_data" / "tiles").glob("*.laz"))
    canal = str(ROOT / "sample_data" / "ahn_canal.geojson")
    with rasterio.open(got["mosaic"]) as m:
        whole, bounds = m.read(1), m.bounds
    done = subprocess.run([EXE, *parts, "--classes", "2,9", "-o", str(tmp_path / "one.tif"),
                           "--res", "0.5", "--bounds", *map(repr, bounds), "--flatten", canal],
                          capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 0, done.stderr
    with rasterio.open(tmp_path / "one.tif") as one:
        assert one.bounds == bounds
        assert whole.tobytes() == one.read(1).tobytes()


@needs_qgis
def test_z_tolerance_parameter_simplifies_the_tin_and_the_dem(qgis):
    got = answer(qgis, "simplified")
    plain, simplified, dem = got["plain"], got["simplified"], got["dem"]
    for one in (plain, simplified, dem):
        assert "results" in one, one
    assert "--z-tolerance 0.5" in simplified["command"][0]
    assert "--z-tolerance 0.5" in dem["command"][0]
    assert "--z-tolerance" not in plain["command"][0]
    assert 3 <= simplified["nodes"] < plain["nodes"] == 155


@needs_qgis
def test_tiles_algorithm_writes_tile_dems_and_a_mosaic_equal_to_one_run(qgis, tmp_path):
    got = answer(qgis, "tiles")
    assert "results" in got, got
    assert got["tile_files"] == ["part_0_0.tif", "part_0_1.tif", "part_1_0.tif", "part_1_1.tif"]
    assert got["mosaic"]["valid"] and got["mosaic"]["path"].endswith("mosaic.vrt")
    assert got["progress"] and max(got["progress"]) == 100
    assert any("--each" in i and "--mosaic" in i for i in got["infos"])
    # the mosaic QGIS loaded holds every tile DEM cell for cell (whether the tiles equal one
    # TIN over the whole collection is the command's business: tests/test_batch.py)
    with rasterio.open(Path(got["mosaic"]["path"])) as m:
        whole = m.read(1)
        for name in got["tile_files"]:
            with rasterio.open(Path(got["mosaic"]["path"]).parent / "dem" / name) as t:
                w = rasterio.windows.from_bounds(*t.bounds, transform=m.transform)
                w = w.round_offsets().round_lengths()
                part = whole[w.row_off : w.row_off + w.height, w.col_off : w.col_off + w.width]
                tile = t.read(1)
                assert part.shape == tile.shape
                data = tile != t.nodata
                assert data.any()
                assert np.array_equal(part[data], tile[data])
    bad = answer(qgis, "tiles_no_files")
    assert "no file in" in bad["error"] and "[parameter FOLDER, PATTERN]" in bad["error"]


@needs_qgis
def test_provider_registers_the_fixed_algorithm_ids(qgis):
    provider = answer(qgis, "provider")
    assert provider["algorithms"] == ["tinbuild:dem", "tinbuild:tiles", "tinbuild:tin"]
    assert provider["setting"] == EXE
    tin, dem = provider["params"]["tinbuild:tin"], provider["params"]["tinbuild:dem"]
    for name in (
        "INPUT",
        "Z_FIELD",
        "BREAKLINES",
        "SOFT_BREAKLINES",
        "MAX_EDGE",
        "Z_TOLERANCE",
        "CONTOUR_INTERVAL",
        "OUTPUT",
    ):
        assert name in tin
    # FLATTEN and FLATTEN_Z, in both, exactly when the command has --flatten
    has_flatten = "--flatten" in runner.command_options(EXE)
    assert has_flatten and {"FLATTEN", "FLATTEN_Z"} <= set(tin) and {"FLATTEN"} <= set(dem)
    for name in (
        "INPUT",
        "Z_FIELD",
        "RESOLUTION",
        "EXTENT",
        "TAP",
        "NODATA",
        "MAX_EDGE",
        "DERIVED",
        "OUTPUT",
    ):
        assert name in dem
    # CONCAVITY, in both, exactly when the command has --concavity
    assert ("CONCAVITY" in tin) == ("--concavity" in runner.command_options(EXE))
    assert ("CONCAVITY" in dem) == ("--concavity" in runner.command_options(EXE))
    assert {"TRIANGLES", "CONTOURS"} <= set(provider["outputs"]["tinbuild:tin"])
    assert {"SLOPE", "ASPECT", "HILLSHADE"} <= set(provider["outputs"]["tinbuild:dem"])


@needs_qgis
def test_dem_from_meuse_csv_is_a_valid_layer_with_its_crs_and_extent(qgis):
    dem = answer(qgis, "dem")
    assert "error" not in dem, dem["error"]
    layer = dem["layer"]
    assert layer["valid"] and layer["crs"] == "EPSG:28992"
    xs, ys = meuse_xy()
    width = math.ceil((max(xs) - min(xs)) / 40)
    height = math.ceil((max(ys) - min(ys)) / 40)
    assert (layer["width"], layer["height"]) == (width, height)
    assert layer["extent"] == pytest.approx(
        [min(xs), max(ys) - 40 * height, min(xs) + 40 * width, max(ys)], abs=1e-6
    )
    assert dem["files"] == ["dem.qml", "dem.tif"]  # with its style
    assert dem["progress"][-1] == 100.0


@needs_qgis
def test_dem_extent_in_another_crs_is_transformed_and_snapped_with_tap(qgis):
    dem = answer(qgis, "dem_extent_tap")
    assert "error" not in dem, dem["error"]
    _, back = wgs84_box()
    snapped = [
        math.floor(back[0] / 100) * 100,
        math.floor(back[1] / 100) * 100,
        math.ceil(back[2] / 100) * 100,
        math.ceil(back[3] / 100) * 100,
    ]
    assert dem["layer"]["crs"] == "EPSG:28992"
    assert dem["layer"]["extent"] == pytest.approx(snapped, abs=1e-6)
    left, bottom, right, top = dem["layer"]["extent"]
    assert left <= RD_BOX[0] and bottom <= RD_BOX[1] and right >= RD_BOX[2] and top >= RD_BOX[3]


@needs_qgis
def test_tin_with_a_memory_breakline_and_contours(qgis):
    tin = answer(qgis, "tin")
    assert "error" not in tin, tin["error"]
    xs, ys = meuse_xy()
    triangles = tin["TRIANGLES"]
    assert triangles["valid"] and triangles["crs"] == "EPSG:28992"
    assert triangles["extent"] == pytest.approx([min(xs), min(ys), max(xs), max(ys)], abs=1e-6)
    assert {"z_mean", "slope_deg", "aspect"} <= set(triangles["fields"])
    assert tin["NODES"]["count"] >= 155
    assert tin["hard_edges"] >= 1  # the memory layer's line, exported and honoured
    assert tin["CONTOURS"]["valid"] and tin["CONTOURS"]["count"] > 0
    assert tin["files"] == ["tin.gpkg"]  # its layers' styles are inside (layer_styles)
    assert tin["temp_leftovers"] == []  # the exported breakline file is removed


@needs_qgis
def test_a_geopackage_line_layer_is_passed_by_its_file(qgis):
    soft = answer(qgis, "soft_breakline_file")
    assert "error" not in soft, soft["error"]
    command = [i for i in soft["infos"] if " --soft-breaklines " in i]
    assert len(command) == 1 and f"--soft-breaklines {soft['lines_path']} " in command[0]
    assert not [i for i in soft["infos"] if "for the command" in i]  # nothing exported
    assert soft["soft_edges"] >= 1


@needs_qgis
def test_tin_of_a_selection_reads_only_the_selected_points(qgis):
    selection = answer(qgis, "selection")
    assert "error" not in selection, selection["error"]
    assert selection["selected"] == 40
    assert selection["NODES"]["count"] == 40
    assert selection["temp_leftovers"] == []


@needs_qgis
def test_results_are_loaded_with_their_styles(qgis):
    layers = answer(qgis, "styles")["layers"]
    renderers = {name: layer["renderer"] for name, layer in layers.items()}
    assert renderers == {
        "DEM": "singlebandpseudocolor",  # the .qml's elevation ramp, not QGIS's grey default
        "DEM slope": "singlebandpseudocolor",
        "DEM aspect": "singlebandpseudocolor",
        "DEM hillshade": "singlebandgray",
        "TIN triangles": "graduatedSymbol",  # graduated on z_mean
        "TIN contours": "RuleRenderer",  # every fifth level thicker and labelled
    }
    assert layers["TIN triangles"]["source"].endswith("tin.gpkg|layername=triangles")


@needs_qgis
def test_cancel_terminates_the_run_and_leaves_nothing(qgis):
    cancel = answer(qgis, "cancel")
    assert cancel["error"] == "Terminated: nothing written."
    assert cancel["progress"] and cancel["progress"][0] < 100.0
    assert cancel["files"] == []
    assert cancel["temp_leftovers"] == []
    assert [n for n in os.listdir(qgis["_tmp"]) if "tinbuild-tmp" in n] == []


@needs_qgis
def test_missing_column_is_a_processing_exception_with_the_commands_message(qgis, tmp_path):
    bad = answer(qgis, "bad_column")
    direct = subprocess.run(
        [EXE, str(MEUSE), "--z", "no_such_column", "-o", str(tmp_path / "dem.tif"), "-r", "40"],
        capture_output=True,
        text=True,
        env=runner.child_environment(),
    )
    message = direct.stderr.strip().splitlines()[-1][len("Error: ") :]
    assert bad["error"] == f"{message} [parameter Z_FIELD]"
    assert bad["files"] == []


@needs_qgis
def test_usage_error_names_the_parameter(qgis):
    bad = answer(qgis, "bad_option")
    assert bad["error"].startswith("Invalid value for '--max-edge'")
    assert bad["error"].endswith("[parameter MAX_EDGE]")


@needs_qgis
def test_missing_executable_is_a_processing_exception_naming_the_setting(qgis):
    bad = answer(qgis, "missing_exe")
    assert "TINBUILD_EXE" in bad["error"] and "does not exist" in bad["error"]
