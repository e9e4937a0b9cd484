"""DEM options end to end through the command: --tap, --like, --overviews, bad values."""

from __future__ import annotations

import os

import numpy as np
import pytest

rasterio = pytest.importorskip("rasterio")


@pytest.fixture
def csv(tmp_path):
    rng = np.random.default_rng(3)
    n = 300
    x = 500_000 + np.round(rng.uniform(0, 90, n), 3)
    y = 5_700_000 + np.round(rng.uniform(0, 60, n), 3)
    z = 0.3 * (x - 500_000) - 0.2 * (y - 5_700_000) + 40
    path = tmp_path / "pts.csv"
    np.savetxt(path, np.column_stack([x, y, z]), fmt="%.3f", delimiter=",", header="x,y,z",
               comments="")  # fmt: skip
    return path


def test_tap_snaps_to_multiples_of_res(csv, tmp_path, cli):
    from rasterio.warp import aligned_target

    cli.run(csv, "-o", tmp_path / "plain.tif", "--res", "4", "--crs", "EPSG:32631", "-q")
    cli.run(csv, "-o", tmp_path / "tap.tif", "--res", "4", "--tap", "--crs", "EPSG:32631", "-q")
    with rasterio.open(tmp_path / "plain.tif") as a, rasterio.open(tmp_path / "tap.tif") as b:
        assert (b.transform, b.width, b.height) == aligned_target(
            a.transform, a.width, a.height, (4.0, 4.0)
        )
        assert b.transform.c % 4 == 0 and b.transform.f % 4 == 0
        assert b.crs.to_epsg() == 32631


def test_like_copies_the_grid_and_refuses_another_crs(csv, tmp_path, cli):
    cli.run(csv, "-o", tmp_path / "a.tif", "--res", "3", "--crs", "EPSG:32631", "-q")
    cli.run(
        csv, "-o", tmp_path / "b.tif", "--like", tmp_path / "a.tif", "--crs", "EPSG:32631", "-q"
    )
    with rasterio.open(tmp_path / "a.tif") as a, rasterio.open(tmp_path / "b.tif") as b:
        assert (a.transform, a.shape, a.crs) == (b.transform, b.shape, b.crs)
        assert np.array_equal(a.read(1), b.read(1))
    before = sorted(os.listdir(tmp_path))
    result = cli.run(
        csv, "-o", tmp_path / "c.tif", "--like", tmp_path / "a.tif", "--crs", "EPSG:4326", code=1
    )
    assert "CRS" in result.output
    assert sorted(os.listdir(tmp_path)) == before


def test_overviews_option(csv, tmp_path, cli):
    cli.run(csv, "-o", tmp_path / "o.tif", "--res", "0.1", "--overviews", "-q")
    with rasterio.open(tmp_path / "o.tif") as ds:
        assert ds.overviews(1) == [2]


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
