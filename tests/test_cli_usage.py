"""The tinbuild command without data: --help, --version, usage errors (exit 2) and the checks
done before any work (exit 1), each leaving the folder as it was."""

import os
import subprocess
import sys

import pytest

from cli_support import run_cli

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MEUSE = os.path.join(REPO, "sample_data", "meuse.csv")
HEAVY = ("numba", "fiona", "rasterio", "pyogrio", "laspy", "pyproj", "shapely", "osgeo")


def invoke(args, folder, code=None):
    """Run the command in ``folder`` (exit code ``code`` unless None); return the result and the
    folder's listings before and after, to check it left the folder unchanged."""
    before = sorted(os.listdir(folder))
    result = run_cli(*args, cwd=folder, code=code)
    return result, before, sorted(os.listdir(folder))


def test_help_imports_nothing_heavy():
    # (its 0.5 s wall-clock limit failed on a loaded machine with nothing heavy imported: what
    # --help imports is the test; how fast it starts is benchmarks/bench_startup.py's)
    code = (
        "import sys\n"
        "from tinbuild.cli.main import main\n"
        "try:\n"
        "    main(['--help'])\n"
        "except SystemExit as e:\n"
        "    assert e.code == 0, e.code\n"
        f"heavy = [m for m in {HEAVY!r} if m in sys.modules]\n"
        "print('HEAVY', ','.join(heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    lines = dict(line.split(" ", 1) for line in out.stdout.splitlines() if line[:5] == "HEAVY")
    assert lines["HEAVY"].strip() == "", f"--help imported {lines['HEAVY']}"
    assert "pixel-is-area" in out.stdout and "--concavity L peels" in out.stdout


def test_help_via_console_script_imports_no_pipeline():
    exe = os.path.join(os.path.dirname(sys.executable), "tinbuild")
    if not os.path.exists(exe):
        pytest.skip("console script not installed")
    out = subprocess.run(
        [sys.executable, "-X", "importtime", exe, "--help"], capture_output=True, text=True
    )
    assert out.returncode == 0
    imported = {line.split("|")[-1].strip().split(".")[0] for line in out.stderr.splitlines()}
    assert not imported.intersection(HEAVY), imported.intersection(HEAVY)
    # the pipeline (and what it imports) waits for a run: --help needs only click and the
    # option types (a time limit here flaked on a loaded machine; speed is in benchmarks/)
    modules = {line.split("|")[-1].strip() for line in out.stderr.splitlines()}
    assert not {"tinbuild.pipeline", "tinbuild.job", "tinbuild.outputs"} & modules


def test_version(cli):
    result = cli.run("--version")
    assert result.output.strip().startswith("tinbuild ")


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["--max-egde", "3"], "No such option"),
        (["--res", "abc", "-o", "d.tif"], "'abc' is not a number"),
        (["--res", "-1", "-o", "d.tif"], "positive"),
        (["-r", "1", "-r", "2", "-r", "3", "-o", "d.tif"], "one value"),
        (["--classes", "2,x", "-o", "t.gpkg"], "LAS class numbers"),
        (["--classes", "300", "-o", "t.gpkg"], "0 to 255"),
        (["--bounds", "10", "0", "0", "10", "-o", "d.tif"], "left < right"),
        (["--co", "COMPRESS", "-o", "d.tif"], "NAME=VALUE"),
        (["--co", "A=1", "--co", "A=2", "-o", "d.tif"], "given twice"),
        (["--nodata", "none", "-o", "d.tif"], "neither a number nor 'nan'"),
        (["--max-edge", "long", "-o", "t.gpkg"], "neither a length nor 'auto'"),
        (["--max-edge", "0", "-o", "t.gpkg"], "positive"),
        (["--concavity", "long", "-o", "t.gpkg"], "neither a length nor 'auto'"),
        (["--concavity", "-2", "-o", "t.gpkg"], "positive"),
        (["--duplicates", "median", "-o", "t.gpkg"], "median"),
        (["--tolerance", "-1", "-o", "t.gpkg"], "--tolerance"),
        (["-o", "t.xyz"], "cannot tell the output format"),
        (["-o", "t.bin", "-f", "NetCDF"], "unknown driver"),
        (["-o", "a.gpkg", "-o", "a.gpkg"], "given twice"),
        (["-o", "a.gpkg", "-o", "b.shp", "-f", "GPKG"], "single output"),
        (["--like", "missing.tif", "-o", "d.tif"], "missing.tif"),
        (["--crs", "EPSG:99999999", "-o", "t.gpkg"], "not a CRS"),
        ([], "Missing option '-o'"),
    ],
)
def test_usage_errors_exit_2(tmp_path, args, fragment):
    result, before, after = invoke([MEUSE, *args], tmp_path, code=2)
    assert fragment in result.output
    assert after == before


def test_no_input_is_a_usage_error(tmp_path):
    result, before, after = invoke(["-o", "t.gpkg"], tmp_path, code=2)
    assert "Missing argument 'INPUT...'" in result.output
    assert after == before


def test_existing_output_refused_before_any_work(tmp_path):
    (tmp_path / "tin.gpkg").write_bytes(b"precious")
    result, before, after = invoke([MEUSE, "-o", "tin.gpkg"], tmp_path, code=1)
    assert result.output.strip() == "Error: tin.gpkg already exists; use --overwrite to replace it"
    assert after == before
    assert (tmp_path / "tin.gpkg").read_bytes() == b"precious"


def test_existing_shapefile_sidecar_refused(tmp_path):
    (tmp_path / "tin.dbf").write_bytes(b"other dataset")
    result, before, after = invoke([MEUSE, "-o", "tin.shp"], tmp_path, code=1)
    assert "tin.dbf already exists" in result.output
    assert after == before


def test_existing_report_refused(tmp_path):
    (tmp_path / "run.json").write_text("{}")
    result, before, after = invoke(
        [MEUSE, "-o", "tin.gpkg", "--report", "run.json"], tmp_path, code=1
    )
    assert "run.json already exists" in result.output
    assert after == before


def test_missing_input(tmp_path):
    result, before, after = invoke(["nothere.csv", "-o", "tin.gpkg"], tmp_path, code=1)
    assert result.output.strip() == "Error: input file not found: nothere.csv"
    assert after == before


def test_input_is_a_folder(tmp_path):
    (tmp_path / "sub").mkdir()
    result, before, after = invoke(["sub", "-o", "tin.gpkg"], tmp_path, code=1)
    assert "input is a folder" in result.output
    assert after == before


def test_output_folder_missing(tmp_path):
    result, before, after = invoke([MEUSE, "-o", "nowhere/tin.gpkg"], tmp_path, code=1)
    assert "the folder" in result.output and "does not exist" in result.output
    assert after == before


def test_output_folder_unwritable(tmp_path):
    if os.geteuid() == 0:
        # root ignores permission bits; sysfs refuses new files even to root
        folder = "/sys"
        if not os.path.isdir(folder):
            pytest.skip("no read-only folder available for root")
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        folder = str(ro)
    target = os.path.join(folder, "tin.gpkg")
    listing = sorted(os.listdir(folder))
    result, before, after = invoke([MEUSE, "-o", target], tmp_path, code=1)
    assert result.output.startswith("Error: cannot write ")
    assert len(result.output.strip().splitlines()) == 1
    assert sorted(os.listdir(folder)) == listing
    assert after == before


def test_output_is_an_input(tmp_path):
    src = tmp_path / "pts.gpkg"
    src.write_bytes(b"points")
    result, before, after = invoke(["pts.gpkg", "-o", "pts.gpkg", "--overwrite"], tmp_path, code=1)
    assert "is also an input" in result.output
    assert src.read_bytes() == b"points"
    assert after == before


def test_output_kind_table():
    from tinbuild.errors import ParameterError
    from tinbuild.formats import output_kind

    assert output_kind("a.SHP", None) == ("vector", "ESRI Shapefile")
    assert output_kind("a.gpkg", None) == ("vector", "GPKG")
    assert output_kind("a.fgb", None) == ("vector", "FlatGeobuf")
    assert output_kind("a.geojson", None) == ("vector", "GeoJSON")
    assert output_kind("a.tif", None) == ("raster", "GTiff")
    assert output_kind("a.asc", None) == ("raster", "AAIGrid")
    assert output_kind("a.dat", "gtiff") == ("raster", "GTiff")
    assert output_kind("a.dat", "gpkg") == ("vector", "GPKG")
    assert output_kind("a.shp", "esri shapefile") == ("vector", "ESRI Shapefile")
    with pytest.raises(ParameterError, match=r"must be named \*\.shp") as err:
        output_kind("a.dat", "ESRI Shapefile")
    assert err.value.param == "outputs"


def test_flatgeobuf_output_not_named_fgb_is_refused_not_written_as_a_folder(tmp_path, cli):
    """-o t.gpkg -f FlatGeobuf exited 0 and left a FOLDER t.gpkg (GDAL's FlatGeobuf driver makes
    one, holding triangles.fgb, for a name without .fgb): now a usage error, nothing written."""
    from tinbuild.errors import ParameterError
    from tinbuild.formats import output_kind

    assert output_kind("t.FGB", "flatgeobuf") == ("vector", "FlatGeobuf")
    with pytest.raises(ParameterError, match=r"must be named \*\.fgb") as err:
        output_kind("t.gpkg", "FlatGeobuf")
    assert err.value.param == "outputs"
    pts = tmp_path / "p.csv"
    pts.write_text("x,y,z\n0,0,1\n1,0,2\n0,1,3\n1,1,4\n")
    for name in ("t.gpkg", "t"):
        r = cli.run(pts, "-o", tmp_path / name, "-f", "FlatGeobuf", "--crs", "EPSG:25832", code=2)
        assert r.stderr.splitlines()[-1] == (
            f"Error: Invalid value for '-o' / '--output': a FlatGeobuf file must be named *.fgb, "
            f"not '{tmp_path / name}'"
        )
        assert os.listdir(tmp_path) == ["p.csv"]


def test_help_states_the_auto_rules_of_the_library(cli):
    from tinbuild import trim

    text = cli.run("--help", code=None).output
    factor = f"{trim.AUTO_EDGE_FACTOR:g}"
    assert f"auto, for either, is L = {factor} x the median" in " ".join(text.split())
    assert "rounded down to 1, 2 or 5 x 10^k" in " ".join(text.split())


def test_messages_go_to_stderr_and_follow_q_and_v(tmp_path, cli):
    pts = tmp_path / "p.csv"
    pts.write_text("x,y,z\n0,0,1\n1,0,2\n0,1,3\n1,1,4\n")  # no CRS: two warnings
    base = [pts, "--report", tmp_path / "r.json", "--overwrite"]
    normal = cli.run(*base, "-o", tmp_path / "a.gpkg", stdout="")
    quiet = cli.run(*base, "-o", tmp_path / "b.gpkg", "-q", stdout="")
    verbose = cli.run(*base, "-o", tmp_path / "c.gpkg", "-v", stdout="")
    assert "Warning: " in normal.stderr and "no CRS" in normal.stderr
    assert "triangulated" not in normal.stderr
    assert quiet.stderr == ""
    assert (
        "Warning: " in verbose.stderr and "triangulated 4 points into 2 triangles" in verbose.stderr
    )
    import json

    report = json.loads((tmp_path / "r.json").read_text())  # from the -v run
    assert any("no CRS" in w for w in report["warnings"])


def test_quiet_run_still_records_warnings_in_the_report(tmp_path, cli):
    import json

    pts = tmp_path / "p.csv"
    pts.write_text("x,y,z\n0,0,1\n1,0,2\n0,1,3\n1,1,4\n")
    r = cli.run(pts, "-o", tmp_path / "b.gpkg", "-q", "--report", tmp_path / "r.json")
    assert r.stderr == ""
    report = json.loads((tmp_path / "r.json").read_text())
    assert any("degrees" in w for w in report["warnings"])


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["--nodata", "nan"], "cannot use nodata nan"),
        (["-r", "1", "-r", "2"], "square cells"),
        (["-r", "1", "--overviews"], "cannot hold overviews"),
    ],
)
def test_ascii_grid_limits_are_usage_errors(tmp_path, args, fragment):
    result, before, after = invoke([MEUSE, "-o", "d.asc", *args], tmp_path, code=2)
    assert fragment in result.output
    assert after == before


def test_preview_needs_a_dem_and_a_png(tmp_path):
    result, before, after = invoke([MEUSE, "-o", "t.gpkg", "--preview", "q.png"], tmp_path, code=2)
    assert "add a raster output" in result.output
    result, before, after = invoke([MEUSE, "-o", "d.tif", "--preview", "q.jpg"], tmp_path, code=2)
    assert ".png" in result.output
    assert after == before


def test_existing_ascii_grid_prj_refused_before_any_work(tmp_path):
    (tmp_path / "dem.prj").write_text("someone's CRS")
    result, before, after = invoke([MEUSE, "-o", "dem.asc", "-r", "10"], tmp_path, code=1)
    assert "dem.prj already exists" in result.output
    assert after == before


def test_the_command_restores_the_logging_configuration(tmp_path):
    import logging

    logger = logging.getLogger("tinbuild")
    state = (logger.level, logger.propagate, list(logger.handlers))
    invoke([MEUSE, "-o", "t.gpkg", "-v", "--res", "1"], tmp_path)  # a run that warns
    invoke(["missing.csv", "-o", "t.gpkg"], tmp_path)  # a run that fails
    assert (logger.level, logger.propagate, list(logger.handlers)) == state
