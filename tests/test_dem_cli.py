"""DEM options through the command: bad values are usage errors (2) or data errors (1), one
line, nothing left. (What the DEM options build: test_run_dem.py.)"""

from __future__ import annotations

import os

import pytest

from scenes import make_slope_csv

rasterio = pytest.importorskip("rasterio")


@pytest.fixture
def csv(tmp_path):
    return make_slope_csv(tmp_path / "pts.csv")


def test_like_with_another_crs_is_one_error_line(csv, tmp_path, cli):
    cli.run(csv, "-o", tmp_path / "a.tif", "--res", "3", "--crs", "EPSG:32631", "-q")
    before = sorted(os.listdir(tmp_path))
    result = cli.run(
        csv, "-o", tmp_path / "c.tif", "--like", tmp_path / "a.tif", "--crs", "EPSG:4326", code=1
    )
    assert "CRS" in result.output
    errors = [line for line in result.stderr.splitlines() if line.startswith("Error: ")]
    assert errors == [result.stderr.splitlines()[-1]]
    assert errors[0].endswith("differs from the --like raster's CRS; reproject the points first")
    assert sorted(os.listdir(tmp_path)) == before


@pytest.mark.parametrize(
    "extra,code",
    [
        (["--res", "-1"], 2),
        (["--res", "0"], 2),
        (["--bounds", "10", "0", "0", "10", "--res", "1"], 2),
        (["--res", "1", "--co", "NOEQUALS"], 2),
        (["--res", "1", "--co", "FOO=BAR"], 1),
        (["--res", "1", "--co", "PREDICTOR=7"], 1),
        (["--like", "missing.tif"], 2),
    ],
)
def test_bad_dem_values_leave_nothing(csv, tmp_path, extra, code, cli):
    before = sorted(os.listdir(tmp_path))
    result = cli.run(csv, "-o", tmp_path / "d.tif", *extra, code=code)
    assert "Traceback" not in result.output
    assert sorted(os.listdir(tmp_path)) == before
