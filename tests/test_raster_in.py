"""Rasters as inputs (tinbuild.io.read.raster_in): every data cell's centre is a point.

Real DEMs from tests/data (README_dem.md): pysheds_dem.tif (GeoTIFF int16, EPSG:4326, no nodata
cell), west_bijou_gully.asc (ESRI ASCII grid, NODATA_value 0 over an irregular mask, no CRS),
terra_elev_luxembourg.tif (nodata outside the border), jacksboro_fault_dem_DERIVED.tif. The
reference values are rasterio's reads of the same files, and gdalinfo's statistics.
"""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
import rasterio

from tinbuild import formats
from tinbuild.errors import InputError
from tinbuild.io.read import raster_in
from tinbuild.io.read.readers import read_points
from tinbuild.job import Job
from tinbuild.pipeline import run

DATA = Path(__file__).resolve().parent / "data"
PYSHEDS = str(DATA / "pysheds_dem.tif")
GULLY = str(DATA / "west_bijou_gully.asc")
LUX = str(DATA / "terra_elev_luxembourg.tif")
JACKSBORO = str(DATA / "jacksboro_fault_dem_DERIVED.tif")


def _reference(path, band=1):
    """(x, y, z) of the data cells by rasterio (masked read), in raster order."""
    with rasterio.open(path) as ds:
        data = ds.read(band, masked=True)
        t = ds.transform
        rows, cols = np.nonzero(~np.ma.getmaskarray(data))
        z = data.data[rows, cols].astype(np.float64)
        rx, ry = rasterio.transform.xy(t, rows, cols, offset="center")
    # the centres as the DEM writer computes them, and rasterio's own to rounding
    x, y = t.a * (cols + 0.5) + t.c, t.e * (rows + 0.5) + t.f
    scale = abs(t.c) + abs(t.f) + 1.0
    assert np.allclose(x, rx, rtol=0, atol=1e-12 * scale)
    assert np.allclose(y, ry, rtol=0, atol=1e-12 * scale)
    return x, y, z


@pytest.mark.parametrize("path", [PYSHEDS, GULLY, LUX, JACKSBORO])
def test_every_data_cell_centre_is_a_point_with_its_value(path):
    cloud = read_points(path)
    x, y, z = _reference(path)
    assert cloud.xyz.shape == (len(z), 3)
    # in scan-line order: x, then y, ascending (the engine's own order)
    order = np.lexsort((y, x))
    assert np.array_equal(cloud.xyz[:, 0], x[order])
    assert np.array_equal(cloud.xyz[:, 1], y[order])
    assert np.array_equal(cloud.xyz[:, 2], z[order])


def test_counts_and_range_agree_with_gdalinfo():
    for path, cells in ((PYSHEDS, 367 * 359), (GULLY, 3827 - 2739), (LUX, 95 * 90 - 3942)):
        env = {**os.environ, "GDAL_PAM_ENABLED": "NO"}  # (no .aux.xml next to the test data)
        done = subprocess.run(["gdalinfo", "-json", "-stats", "-nomd", path],
                              capture_output=True, text=True, check=True, env=env)  # fmt: skip
        info = json.loads(done.stdout)
        band = info["bands"][0]
        z = read_points(path).xyz[:, 2]
        assert len(z) == cells
        # (gdalinfo -json rounds its statistics to 3 decimals)
        for got, key in ((z.min(), "minimum"), (z.max(), "maximum")):
            assert abs(got - band[key]) <= 5e-4, key


def test_ascii_grid_nodata_mask_and_no_crs():
    cloud = read_points(GULLY)
    assert cloud.crs is None
    assert any("no CRS" in w for w in cloud.warnings)
    assert len(cloud.xyz) == 1088 and (cloud.xyz[:, 2] != 0).all()  # NODATA_value 0 left out


def test_crs_comes_from_the_raster():
    assert read_points(PYSHEDS).crs.to_epsg() == 4326


def _write(path, arrays, *, nodata=None, dtype="float32", scale=None, offset=None):
    with rasterio.open(PYSHEDS) as src:
        profile = {"driver": "GTiff", "width": src.width, "height": src.height,
                   "count": len(arrays), "dtype": dtype, "crs": src.crs,
                   "transform": src.transform, "nodata": nodata}  # fmt: skip
    with rasterio.open(path, "w", **profile) as ds:
        for i, a in enumerate(arrays, 1):
            ds.write(a.astype(dtype), i)
        if scale is not None:
            ds.scales = [scale] * len(arrays)
            ds.offsets = [offset] * len(arrays)
    return str(path)


def _pysheds():
    with rasterio.open(PYSHEDS) as ds:
        return ds.read(1)


def test_nan_cells_are_skipped_without_a_nodata_value(tmp_path):
    a = _pysheds().astype(np.float32)
    a[10:20, 30:60] = np.nan
    a[0, 0] = np.inf
    cloud = read_points(_write(tmp_path / "nan.tif", [a]))
    assert len(cloud.xyz) == a.size - 301
    assert np.isfinite(cloud.xyz).all()


def test_band_selects_the_band_and_a_missing_band_is_an_error(tmp_path):
    a = _pysheds()
    path = _write(tmp_path / "two.tif", [a, 2 * a + 1])
    one = read_points(path)
    two = read_points(path, band=2)
    assert np.array_equal(two.xyz[:, 2], 2 * one.xyz[:, 2] + 1)
    assert np.array_equal(two.xyz[:, :2], one.xyz[:, :2])
    assert any("band 1 of 2" in n for n in one.notes)
    with pytest.raises(InputError, match=r"band 3 does not exist: the raster has 2 band"):
        read_points(path, band=3)
    with pytest.raises(InputError, match="no input is a raster"):
        read_points(str(DATA / "meuse.txt"), band=1)


def test_scale_and_offset_are_applied(tmp_path):
    raw = (_pysheds() - 100).astype(np.int16)
    path = _write(tmp_path / "scaled.tif", [raw], dtype="int16", scale=0.5, offset=10.0)
    z = read_points(path).xyz[:, 2]
    assert np.array_equal(np.sort(z), np.sort(raw.ravel() * 0.5 + 10.0))
    assert np.array_equal(z, raw[::-1].T.ravel() * 0.5 + 10.0)  # column by column, y up


def test_a_raster_with_no_data_cell_is_an_error(tmp_path, cli):
    a = np.full((20, 30), -1.0, np.float32)
    with rasterio.open(tmp_path / "empty.tif", "w", driver="GTiff", width=30, height=20,
                       count=1, dtype="float32", nodata=-1.0,
                       transform=rasterio.transform.from_origin(0, 20, 1, 1)) as ds:  # fmt: skip
        ds.write(a, 1)
    with pytest.raises(InputError, match="holds no data: all 30 x 20 cells are nodata"):
        read_points(str(tmp_path / "empty.tif"))
    result = cli.run(tmp_path / "empty.tif", "-o", tmp_path / "out.gpkg", code=1)
    assert result.output.count("\n") == 1 and "holds no data" in result.output
    assert not (tmp_path / "out.gpkg").exists()


def test_small_windows_read_the_same_points(monkeypatch):
    whole = read_points(LUX).xyz
    monkeypatch.setattr(raster_in, "WINDOW_CELLS", 100)  # windows of one block row
    assert np.array_equal(read_points(LUX).xyz, whole)


def test_window_reads_only_the_cells_inside():
    whole = read_points(PYSHEDS).xyz
    box = (-97.4, 32.6, -97.3, 32.7)
    part = read_points(PYSHEDS, window=box).xyz
    inside = whole[(whole[:, 0] >= box[0]) & (whole[:, 0] <= box[2]) & (whole[:, 1] >= box[1])
                   & (whole[:, 1] <= box[3])]  # fmt: skip
    assert len(part) > 1000 and np.array_equal(part, inside)


def test_vrt_and_input_format(tmp_path):
    vrt = tmp_path / "dem.vrt"
    subprocess.run(["gdalbuildvrt", "-q", str(vrt), PYSHEDS], check=True)
    assert np.array_equal(read_points(str(vrt)).xyz, read_points(PYSHEDS).xyz)
    other = tmp_path / "dem.data"
    other.write_bytes(Path(GULLY).read_bytes())
    assert len(read_points(str(other), input_format="raster").xyz) == 1088


def test_cell_counts_from_the_headers(tmp_path):
    vrt = tmp_path / "dem.vrt"
    subprocess.run(["gdalbuildvrt", "-q", str(vrt), PYSHEDS], check=True)
    assert formats.points_upper_bound([PYSHEDS]) == 367 * 359
    assert formats.points_upper_bound([GULLY]) == 43 * 89
    assert formats.points_upper_bound([str(vrt)]) == 367 * 359


@pytest.mark.parametrize("path", [PYSHEDS, GULLY])
def test_dem_to_tin_to_dem_on_the_same_grid_gives_back_every_data_cell(path, tmp_path):
    out = tmp_path / "back.tif"
    run(Job(inputs=[path], outputs=[str(out)], like=path, crs="EPSG:26913" if path == GULLY
            else None))  # fmt: skip
    with rasterio.open(path) as src, rasterio.open(out) as back:
        a = src.read(1, masked=True)
        b = back.read(1)
        assert back.transform == src.transform and back.shape == src.shape
    data = ~np.ma.getmaskarray(a)
    # a vertex at every data cell's centre: the TIN gives the cell's value back exactly
    assert np.array_equal(b[data], a.data[data].astype(np.float32))


def test_rasters_in_tiles_equal_one_run(tmp_path, cli):
    halves = []
    for name, window in (("a", "0 0 200 359"), ("b", "200 0 167 359")):
        halves.append(tmp_path / f"{name}.tif")
        subprocess.run(["gdal_translate", "-q", "-srcwin", *window.split(), PYSHEDS,
                        str(halves[-1])], check=True)  # fmt: skip
    cli.run(*halves, "-o", tmp_path / "one.tif", "--like", PYSHEDS, "-q")
    (tmp_path / "t").mkdir()
    cli.run(*halves, "--tile-size", "0.1", "-o", tmp_path / "t" / "{tile}.tif", "--like",
            PYSHEDS, "--mosaic", tmp_path / "all.vrt", "-q")  # fmt: skip
    with rasterio.open(tmp_path / "one.tif") as one, rasterio.open(tmp_path / "all.vrt") as m:
        assert np.array_equal(one.read(1), m.read(1))
        assert (one.read(1) != one.nodata).sum() > 100_000


def test_a_band_in_tiles_equals_one_run(tmp_path, cli):
    a = _pysheds()
    path = _write(tmp_path / "two.tif", [a, 3 * a - 100])
    cli.run(path, "--band", "2", "-o", tmp_path / "one.tif", "--like", PYSHEDS, "-q")
    (tmp_path / "t").mkdir()
    cli.run(path, "--band", "2", "--tile-size", "0.1", "-o", tmp_path / "t" / "{tile}.tif",
            "--like", PYSHEDS, "--mosaic", tmp_path / "all.vrt", "-q")  # fmt: skip
    with rasterio.open(tmp_path / "one.tif") as one, rasterio.open(tmp_path / "all.vrt") as m:
        assert np.array_equal(one.read(1), m.read(1))
        assert np.array_equal(one.read(1), (3 * a - 100).astype(np.float32))
    las = DATA / "simple.las"
    result = cli.run(las, "--band", "2", "--tile-size", "500", "-o", tmp_path / "{tile}.tif",
                     "-r", "10", code=2)  # fmt: skip
    assert "no input is a raster" in result.output
