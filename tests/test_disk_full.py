"""A disk that fills up while writing: one line, nothing left behind, the old output intact.

The real thing: a 2 MB tmpfs (root only; skipped elsewhere), filled to a chosen level.
"""

import logging
import os
import shutil
import threading

import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin
from rasterio.windows import Window

import fs_support
import tinbuild
from fs_support import fill, free_bytes
from tinbuild.errors import OutputError
from tinbuild.io.gdal_errors import gdal_errors, verify_raster
from tinbuild.io.write.atomic import atomic_output
from tinbuild.io.write.vector_out import write_tin

small_disk = fs_support.small_disk  # the fixture

PROFILE = dict(
    driver="GTiff",
    width=1000,
    height=1000,
    count=1,
    dtype="float32",
    transform=from_origin(500000, 5600000, 1, 1),
    tiled=True,
)


def _write_geotiff(path, *, overwrite=False, check=True):
    """A 4 MB GeoTIFF in windows, as the DEM writer does, through the guards (or not)."""
    rng = np.random.default_rng(1)
    with atomic_output(path, overwrite=overwrite) as target:
        guard = gdal_errors(target.final) if check else _nothing()
        with guard, rasterio.open(target.tmp, "w", **PROFILE) as ds:
            for row in range(0, 1000, 100):
                z = rng.random((100, 1000)).astype("float32")
                ds.write(z, 1, window=Window(0, row, 1000, 100))
        if check:
            verify_raster(target.tmp, 1000, 1000, 1, name=target.final)


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def _listing(folder):
    return sorted(os.listdir(folder))


@pytest.mark.parametrize("overwrite", [False, True])
def test_geotiff_on_a_full_disk_is_one_line_and_keeps_the_old_file(small_disk, overwrite, capfd):
    out = small_disk / "dem.tif"
    if overwrite:
        out.write_bytes(b"the old, good DEM")
    with pytest.raises(OutputError) as info:
        _write_geotiff(out, overwrite=overwrite)
    assert str(info.value) == f"no space left on device writing {out}"
    assert _listing(small_disk) == (["dem.tif"] if overwrite else [])
    if overwrite:
        assert out.read_bytes() == b"the old, good DEM"
    # libtiff's "_tiffWriteProc: No space left on device" lines are not printed
    assert "_tiffWriteProc" not in capfd.readouterr().err


def test_geotiff_close_failure_is_not_seen_without_the_guard(small_disk):
    """Why the guard exists: rasterio closes the cut-short file without an exception."""
    out = small_disk / "dem.tif"
    _write_geotiff(out, check=False)  # no exception ...
    with pytest.raises(OutputError, match="no space left on device writing"):
        verify_raster(out, 1000, 1000, 1)  # ... but the file is incomplete


@pytest.mark.parametrize("leave_kb", [0, 64, 700])
def test_geotiff_fails_whatever_space_is_left(small_disk, leave_kb):
    fill(small_disk, leave_kb * 1024)
    out = small_disk / "dem.tif"
    with pytest.raises(OutputError) as info:
        _write_geotiff(out)
    assert str(info.value) == f"no space left on device writing {out}"
    assert _listing(small_disk) == ["filler"]


def test_guarded_writes_that_succeed_raise_nothing(tmp_path):
    out = tmp_path / "dem.tif"
    _write_geotiff(out)
    with rasterio.open(out) as ds:
        assert ds.read(1).shape == (1000, 1000)
    assert _listing(tmp_path) == ["dem.tif"]


def test_the_dem_writer_under_the_guard_reports_no_false_failure(tmp_path):
    """The real DEM writer (GeoTIFF with overviews and siblings, ESRI ASCII grid) run inside
    gdal_errors and checked with verify_raster: GDAL reports no failure on a good write."""
    from tinbuild.grid import GridSpec
    from tinbuild.io.write.raster_out import write_dem

    rng = np.random.default_rng(3)
    tin = tinbuild.triangulate(rng.random((400, 3)) * [100, 100, 10])
    grid = GridSpec.from_options(bounds=(0, 0, 100, 100), res=0.25, crs="EPSG:32631")
    for name, kw in [
        ("dem.tif", dict(overviews=True, derived=["slope", "hillshade"])),
        ("dem.asc", {}),
    ]:
        with gdal_errors(tmp_path / name) as errors:
            info = write_dem(tmp_path / name, tin, grid, **kw)
        assert not errors, errors.messages()
        verify_raster(tmp_path / name, info["width"], info["height"], 1)
    for name in ("dem_slope.tif", "dem_hillshade.tif"):
        verify_raster(tmp_path / name, info["width"], info["height"], 1)


def test_verify_raster_finds_a_cut_short_geotiff(tmp_path):
    out = tmp_path / "dem.tif"
    _write_geotiff(out)
    verify_raster(out, 1000, 1000, 1)
    with pytest.raises(OutputError, match=r"dem\.tif: it came out 1000 x 1000 x 1 instead of"):
        verify_raster(out, 1000, 999, 1)
    cut = tmp_path / "cut.tif"
    shutil.copy(out, cut)
    os.truncate(cut, os.path.getsize(cut) - 10_000)
    with pytest.raises(OutputError, match=r"cannot write .*cut\.tif: it came out incomplete"):
        verify_raster(cut, 1000, 1000, 1)


def test_verify_raster_of_a_geotiff_without_its_georeferencing_warns_nothing(tmp_path):
    """verify_raster opens a TIFF without its georeferencing (no CRS built from the GeoKeys):
    rasterio's 'no geotransform' warning of that open stays inside; the checks still run, and
    an ESRI ASCII grid (no such open option) is verified as before."""
    import warnings

    from tinbuild.grid import GridSpec
    from tinbuild.io.write.raster_out import write_dem

    tin = tinbuild.triangulate(np.random.default_rng(5).random((50, 3)) * [100, 100, 10])
    grid = GridSpec.from_options(bounds=(0, 0, 100, 100), res=2.0, crs="EPSG:32631")
    for name in ("dem.tif", "dem.asc"):
        info = write_dem(tmp_path / name, tin, grid)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            verify_raster(tmp_path / name, info["width"], info["height"], 1)
        with pytest.raises(OutputError, match="it came out 50 x 50 x 1 instead of 50 x 49 x 1"):
            verify_raster(tmp_path / name, 50, 49, 1)
    with rasterio.open(tmp_path / "dem.tif") as ds:  # the file itself keeps its georeferencing
        assert ds.crs.to_epsg() == 32631 and ds.transform.a == 2.0


def test_gdal_errors_collects_its_own_thread_only():
    logger = logging.getLogger("rasterio._env")
    msg = "GDAL signalled an error: err_no=%r, msg=%r"

    def elsewhere():
        logger.info(msg, 1, "another thread's failure")

    with pytest.raises(OutputError, match=r"cannot write x\.tif: TIFFWrite: failed"):
        with gdal_errors("x.tif", folder=os.getcwd()) as errors:
            t = threading.Thread(target=elsewhere)
            t.start()
            t.join()
            assert not errors
            logger.info(msg, 1, "TIFFWrite: failed")
            assert errors.messages() == ["TIFFWrite: failed"]
    assert logger.level == logging.NOTSET  # the level is put back


# --------------------------------------------------------------------------------------------
# vector TINs


@pytest.fixture(scope="module")
def tin():
    rng = np.random.default_rng(11)
    return tinbuild.triangulate(rng.random((1000, 3)) * [1000, 1000, 50])


@pytest.fixture(scope="module")
def small_tin():
    rng = np.random.default_rng(1)
    return tinbuild.triangulate(rng.random((300, 3)))


VECTOR = ["t.gpkg", "t.shp", "t.fgb", "t.geojson"]
SHP_FILES = ["t.cpg", "t.dbf", "t.shp", "t.shx"]


def _old_dataset(folder, name):
    """Small 'old output' files in place of ``name`` (with its sidecars for a shapefile)."""
    names = SHP_FILES if name.endswith(".shp") else [name]
    for n in names:
        (folder / n).write_bytes(b"old " + n.encode())
    return names


@pytest.mark.parametrize("name", VECTOR)
@pytest.mark.parametrize("leave_kb", [0, 12, 100, 400])
@pytest.mark.parametrize("overwrite", [False, True])
def test_vector_tin_on_a_full_disk_is_one_line(small_disk, tin, name, leave_kb, overwrite):
    old = _old_dataset(small_disk, name) if overwrite else []
    fill(small_disk, leave_kb * 1024)
    out = small_disk / name
    with pytest.raises(OutputError) as info:
        write_tin(out, tin, overwrite=overwrite)
    assert str(info.value) == f"no space left on device writing {out}"
    assert _listing(small_disk) == sorted(["filler", *old])
    for n in old:
        assert (small_disk / n).read_bytes() == b"old " + n.encode()


@pytest.mark.parametrize("name", ["t.gpkg", "t.fgb", "t.geojson"])
def test_vector_tin_cut_short_at_close_is_caught(small_disk, small_tin, tmp_path, name):
    """Space for all but the last few kB: GDAL fails when it closes the file, and says
    nothing; the writer's own check of the file's end catches it."""
    import pyogrio

    good = tmp_path / name
    write_tin(good, small_tin)
    size = os.path.getsize(good)
    out = small_disk / name
    outcomes = set()
    for short_kb in (4, 8, 12, 24):
        for f in os.listdir(small_disk):
            os.unlink(small_disk / f)
        fill(small_disk, max(0, size - short_kb * 1024))
        try:
            write_tin(out, small_tin)
        except OutputError as exc:
            assert str(exc) == f"no space left on device writing {out}"
            assert _listing(small_disk) == ["filler"]
            outcomes.add("refused")
        else:  # it fitted after all (the free space is counted in pages): then it is whole
            n = pyogrio.read_info(out)["features"]
            assert n == len(small_tin.triangles)
            outcomes.add("whole")
    assert "refused" in outcomes


def test_free_space_helper_sees_the_small_disk(small_disk):
    assert 0 < free_bytes(small_disk) <= 2 * 1024 * 1024


MEUSE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "sample_data",
                     "meuse.csv")  # fmt: skip


@pytest.mark.parametrize("overwrite", [False, True])
def test_dem_on_a_full_disk_exits_1_and_keeps_the_old_dem(small_disk, overwrite, cli):
    """The command wrote an unreadable DEM and exited 0 on a full disk (issue 11); with
    --overwrite the good DEM and its --also siblings were lost."""
    out = small_disk / "dem.tif"
    args = [MEUSE, "-o", out, "--res", "2", "--also", "slope,hillshade"]
    old = {}
    if overwrite:
        cli.run(*args, "--res", "40")  # a small good DEM first
        old = {n: (small_disk / n).read_bytes() for n in os.listdir(small_disk)}
    fill(small_disk, leave=600_000)
    before = sorted(n for n in os.listdir(small_disk) if n != "filler")
    r = cli.run(*args, *(["--overwrite"] if overwrite else []), code=1)
    lines = r.output.strip().splitlines()
    assert lines[-1].startswith("Error: no space left on device writing ")
    assert "_tiffWriteProc" not in r.output and len(lines[-1]) < 300
    assert sorted(n for n in os.listdir(small_disk) if n != "filler") == before
    for name, data in old.items():
        assert (small_disk / name).read_bytes() == data
