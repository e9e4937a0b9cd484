"""The DEM writer: GeoTIFF / ESRI ASCII grid, read back with rasterio; atomic, no clobbering."""

from __future__ import annotations

import os

import numpy as np
import pytest
import rasterio
from pyproj import CRS

from dem_support import scipy_tin
from tinbuild.crs import crs_equal
from tinbuild.errors import InputError, OutputError
from tinbuild.grid import GridSpec
from tinbuild.io.write.raster_out import write_dem
from tinbuild.rasterize import rasterize


@pytest.fixture(scope="module")
def tin():
    rng = np.random.default_rng(8)
    n = 1500
    pts = np.column_stack(
        [
            600_000 + rng.uniform(0, 300, n),
            5_000_000 + rng.uniform(0, 200, n),
            200 + 10 * np.sin(rng.uniform(0, 6, n)),
        ]
    )
    # the writer does not depend on the triangulator: scipy's TIN keeps these tests independent
    return scipy_tin(pts)[0]


@pytest.fixture(scope="module")
def grid(tin):
    return GridSpec.from_options(points_xy=tin.points, res=1.0, crs=CRS.from_epsg(32632))


def _listing(folder):
    return sorted(os.listdir(folder))


def test_geotiff_defaults_read_back(tmp_path, tin, grid):
    out = tmp_path / "dem.tif"
    info = write_dem(out, tin, grid)
    assert _listing(tmp_path) == ["dem.tif"]
    with rasterio.open(out) as ds:
        assert ds.driver == "GTiff"
        assert ds.crs.to_epsg() == 32632
        assert ds.nodata == -9999.0
        assert ds.dtypes == ("float32",)
        assert (ds.width, ds.height) == (grid.width, grid.height)
        assert ds.transform == grid.transform
        assert ds.profile["tiled"] is True
        structure = ds.tags(ns="IMAGE_STRUCTURE")
        assert structure["COMPRESSION"] == "DEFLATE"
        assert structure["PREDICTOR"] == "3"
        assert ds.tags()["AREA_OR_POINT"] == "Area"
        data = ds.read(1)
    assert np.array_equal(data, rasterize(tin, grid))
    assert info["cells_with_data"] == int((data != -9999.0).sum())
    assert info["cells_nodata"] == int((data == -9999.0).sum()) > 0


def test_float64_nan_and_user_creation_options(tmp_path, tin, grid):
    out = tmp_path / "dem64.tif"
    write_dem(
        out, tin, grid, dtype="float64", nodata=float("nan"),
        creation_options=["COMPRESS=LZW", "BLOCKXSIZE=128", "BLOCKYSIZE=64"],
    )  # fmt: skip
    with rasterio.open(out) as ds:
        assert ds.dtypes == ("float64",)
        assert np.isnan(ds.nodata)
        assert ds.block_shapes[0] == (64, 128)
        assert ds.tags(ns="IMAGE_STRUCTURE")["COMPRESSION"] == "LZW"
        data = ds.read(1)
    ref = rasterize(tin, grid, dtype="float64", nodata=np.nan)
    np.testing.assert_array_equal(data, ref)


def test_windowed_writing_is_identical_and_reports_progress(tmp_path, tin, grid):
    calls = []
    out = tmp_path / "small_windows.tif"
    info = write_dem(
        out, tin, grid, max_cells=5000, creation_options={"blockxsize": "32", "blockysize": "32"},
        progress=lambda done, total: calls.append((done, total)),
    )  # fmt: skip
    assert info["windows"] > 10
    h, w = info["window_shape"]
    assert h * w <= 5000 and h % 32 == 0 and w % 32 == 0
    assert calls[-1] == (grid.n_cells, grid.n_cells)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)
    with rasterio.open(out) as ds:
        assert np.array_equal(ds.read(1), rasterize(tin, grid))


def test_trimmed_triangles_are_nodata_in_the_file(tmp_path, tin, grid):
    keep = np.ones(len(tin.triangles), dtype=bool)
    keep[::3] = False
    out = tmp_path / "trimmed.tif"
    write_dem(out, tin, grid, keep=keep)
    full = rasterize(tin, grid)
    with rasterio.open(out) as ds:
        data = ds.read(1)
    assert np.array_equal(data, rasterize(tin, grid, keep=keep))
    assert (data == -9999.0).sum() > (full == -9999.0).sum()


def test_overviews(tmp_path, tin):
    g = GridSpec.from_options(points_xy=tin.points, res=0.25)
    out = tmp_path / "ovr.tif"
    info = write_dem(out, tin, g, overviews=True)
    with rasterio.open(out) as ds:
        assert ds.overviews(1) == info["overviews"] == [2, 4]
    assert _listing(tmp_path) == ["ovr.tif"]


def test_esri_ascii_grid(tmp_path, tin, grid):
    out = tmp_path / "dem.asc"
    write_dem(out, tin, grid)
    assert _listing(tmp_path) == ["dem.asc", "dem.prj"]
    head = out.read_text().splitlines()[:6]
    assert head[0].split() == ["ncols", str(grid.width)]
    assert head[5].split() == ["NODATA_value", "-9999"]
    with rasterio.open(out) as ds:
        assert ds.driver == "AAIGrid"
        assert ds.nodata == -9999.0
        assert crs_equal(CRS.from_wkt(ds.crs.to_wkt()), CRS.from_epsg(32632))
        data = ds.read(1)
    # 9 significant digits: every float32 value reads back bit-identical
    assert np.array_equal(data, rasterize(tin, grid))


def test_ascii_grid_limits(tmp_path, tin):
    g = GridSpec.from_options(points_xy=tin.points, res=(1.0, 2.0))
    with pytest.raises(OutputError, match="square"):
        write_dem(tmp_path / "a.asc", tin, g)
    g = GridSpec.from_options(points_xy=tin.points, res=1.0)
    with pytest.raises(OutputError, match="nan"):
        write_dem(tmp_path / "a.asc", tin, g, nodata=float("nan"))
    with pytest.raises(OutputError, match="overviews"):
        write_dem(tmp_path / "a.asc", tin, g, overviews=True)
    assert _listing(tmp_path) == []


def test_existing_output_refused_without_overwrite(tmp_path, tin, grid):
    out = tmp_path / "dem.tif"
    out.write_bytes(b"precious")
    with pytest.raises(OutputError, match="exists"):
        write_dem(out, tin, grid)
    assert out.read_bytes() == b"precious"
    assert _listing(tmp_path) == ["dem.tif"]
    write_dem(out, tin, grid, overwrite=True)
    with rasterio.open(out) as ds:
        assert ds.width == grid.width
    # an .asc refuses to clobber an existing .prj of the same name too
    (tmp_path / "b.prj").write_text("old")
    with pytest.raises(OutputError, match="exists"):
        write_dem(tmp_path / "b.asc", tin, grid)
    assert (tmp_path / "b.prj").read_text() == "old"


@pytest.mark.parametrize(
    "co,match",
    [
        (["NOEQUALS"], "NAME=VALUE"),
        ({"FOO": "BAR"}, "FOO"),
        ({"COMPRESS": "NOPE"}, "NOPE"),
        ({"PREDICTOR": "7"}, "PREDICTOR"),
        ({"BLOCKXSIZE": "100"}, "multiples of 16"),
    ],
)
def test_bad_creation_options_leave_nothing(tmp_path, tin, grid, co, match):
    out = tmp_path / "dem.tif"
    with pytest.raises(OutputError, match=match):
        write_dem(out, tin, grid, creation_options=co)
    assert _listing(tmp_path) == []


def test_bad_output_values_leave_nothing(tmp_path, tin, grid):
    with pytest.raises(OutputError, match="extension"):
        write_dem(tmp_path / "dem.png", tin, grid)
    with pytest.raises(OutputError, match="driver"):
        write_dem(tmp_path / "dem.tif", tin, grid, driver="PNG")
    with pytest.raises(OutputError, match="does not exist"):
        write_dem(tmp_path / "nope" / "dem.tif", tin, grid)
    with pytest.raises(InputError, match="keep"):
        write_dem(tmp_path / "dem.tif", tin, grid, keep=np.ones(3, dtype=bool))
    with pytest.raises(InputError, match="dtype"):
        write_dem(tmp_path / "dem.tif", tin, grid, dtype="int32")
    with pytest.raises(OutputError, match="overview"):
        write_dem(tmp_path / "dem.tif", tin, grid, overviews=[1])
    assert _listing(tmp_path) == []


def test_failure_during_writing_leaves_nothing(tmp_path, tin, grid):
    def boom(done, total):
        raise KeyboardInterrupt

    out = tmp_path / "dem.tif"
    with pytest.raises(KeyboardInterrupt):
        write_dem(out, tin, grid, progress=boom, max_cells=1000)
    assert _listing(tmp_path) == []


@pytest.mark.parametrize("max_cells, threads", [(None, 0), (5000, 1)])
def test_a_dem_of_one_window_is_written_without_a_thread(tmp_path, tin, grid, monkeypatch,
                                                         max_cells, threads):  # fmt: skip
    # the writer thread (it overlaps GDAL's write of a window with the next one's rasterising)
    # cost 2-7 ms of start and hand-offs on a DEM of one window, every tile of a batch of small
    # files: such a DEM is written inline; several windows still overlap on the thread
    import threading

    started = []
    start = threading.Thread.start
    monkeypatch.setattr(threading.Thread, "start", lambda t: started.append(t.name) or start(t))
    out = tmp_path / "dem.tif"
    kw = {} if max_cells is None else {"max_cells": max_cells}
    info = write_dem(out, tin, grid, **kw)
    assert (info["windows"] == 1) == (max_cells is None)
    assert sum(name.startswith("tinbuild-dem-write") for name in started) == threads
    with rasterio.open(out) as ds:
        assert np.array_equal(ds.read(1), rasterize(tin, grid))
