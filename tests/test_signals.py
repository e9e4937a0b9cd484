"""Signals in the middle of each long step (issue 25): the first SIGTERM or SIGINT ends the
command within about a second whatever it is doing -- inside a numba kernel (the sweep of 2M
points, the breaklines' 90,000 crossings), a GDAL write (a 0.1 m DEM), the contours, a
GeoPackage's pages -- with exit 143 / 130, nothing left behind and the old outputs intact.

Each test runs the command in a subprocess whose named function says on a pipe when it starts;
the signal follows a moment later and the seconds to the process's exit are measured. The bound
is generous (2 s plus what starting a process that imports numba takes on this machine now: it
holds on a loaded machine); docs/benchmarks.md has the measured times (benchmarks/
bench_signals.py).
"""

from __future__ import annotations

import os
import signal
import warnings

import numpy as np
import pytest

from signal_support import start_up_seconds, stop_in_step

laspy = pytest.importorskip("laspy")
pytest.importorskip("pyogrio")


def _las(path, n, size, seed=5):
    rng = np.random.default_rng(seed)
    header = laspy.LasHeader(point_format=1, version="1.2")
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.array([500000.0, 5600000.0, 0.0])
    las = laspy.LasData(header)
    xy = rng.uniform(0, size, (n, 2))
    las.x, las.y = 500000 + xy[:, 0], 5600000 + xy[:, 1]
    las.z = 50 + 20 * np.sin(xy[:, 0] / 37.0) * np.cos(xy[:, 1] / 53.0)
    las.classification = np.full(n, 2, np.uint8)
    las.write(path)


def _grid_lines(k: int, rng):
    """k lines along x and k along y across the unit square: k * k crossings."""
    t = (np.arange(k) + 0.5) / k + rng.uniform(-0.2, 0.2, k) / k
    u = (np.arange(k) + 0.5) / k + rng.uniform(-0.2, 0.2, k) / k
    return [[(0.001, y), (0.999, y)] for y in t] + [[(x, 0.001), (x, 0.999)] for x in u]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    import pyogrio.raw
    import shapely

    folder = tmp_path_factory.mktemp("signals")
    _las(folder / "p2m.las", 2_000_000, 1000.0)
    _las(folder / "p600k.las", 600_000, 1000.0)
    _las(folder / "p20k.las", 20_000, 300.0)
    g = (np.arange(10) + 0.5) / 10
    rows = "".join(f"{x:.2f},{y:.2f},{1 + x + y:.2f}\n" for x in g for y in g)
    (folder / "grid100.csv").write_text("x,y,z\n" + rows)
    lines = [shapely.LineString([(x, y, 2.0) for x, y in ln])
             for ln in _grid_lines(300, np.random.default_rng(3))]  # fmt: skip
    with warnings.catch_warnings():  # (no CRS: like the points)
        warnings.simplefilter("ignore", UserWarning)
        pyogrio.raw.write(str(folder / "lines600.gpkg"), np.array(shapely.to_wkb(lines), object),
                          [], [], driver="GPKG", geometry_type="LineString Z")  # fmt: skip
    return folder


@pytest.fixture(scope="module")
def limit():
    """2 s, plus the seconds a process that imports numba takes to start and end now."""
    return 2.0 + start_up_seconds()


def _stop(folder, work, target, args, signals=(signal.SIGTERM,), delay=0.3, env=None):
    """Run the command in ``work``, signal it ``delay`` s after ``target`` started; (exit
    status, seconds from the first signal to the exit, standard error)."""
    for name in os.listdir(folder):
        if os.path.isfile(folder / name) and not (work / name).exists():
            os.symlink(folder / name, work / name)
    r = stop_in_step(work, target, args, signals, delay=delay, env=env)
    assert r["reached"] is not None, f"the run ended before {target}: {r['stderr']}"
    assert r["seconds"] is not None, f"the run ended before the signal: {r['stderr']}"
    return r["status"], r["seconds"], r["stderr"]


def _left(work) -> list:
    return sorted(n for n in os.listdir(work) if not os.path.islink(work / n))


def test_sigterm_in_the_sweep_of_2m_points_ends_the_run_at_once(data, tmp_path, limit):
    code, seconds, err = _stop(data, tmp_path, "tinbuild.tin:_sweep", ["p2m.las", "-o", "t.gpkg"])
    assert code == 143, err
    assert seconds < limit, (seconds, err)
    assert err.splitlines()[-1] == "Terminated: nothing written.", err
    assert "Traceback" not in err and _left(tmp_path) == []


def test_ctrl_c_in_the_write_of_a_10_cm_dem_keeps_the_old_dem(data, tmp_path, limit):
    (tmp_path / "d.tif").write_bytes(b"the old DEM")
    # 6000 x 6000 cells: the write lasts seconds (at 0.1 m, 9M cells, it could end within the
    # second before the signal on a quiet machine; the process then died by the signal in its
    # exit, status -2)
    code, seconds, err = _stop(data, tmp_path, "tinbuild.io.write.raster_out:write_windows",
                               ["p20k.las", "-o", "d.tif", "--res", "0.05", "--overwrite"],
                               signals=(signal.SIGINT,), delay=0.3)  # fmt: skip
    assert code == 130, err
    assert seconds < limit, (seconds, err)
    assert err.splitlines()[-1] == "Interrupted: nothing written.", err
    assert _left(tmp_path) == ["d.tif"] and (tmp_path / "d.tif").read_bytes() == b"the old DEM"


def test_sigterm_while_constraining_90000_crossings(data, tmp_path, limit):
    """As plain Python the insertion runs for tens of seconds without a check point: the run
    is abandoned after a second, its thread with it."""
    code, seconds, err = _stop(data, tmp_path, "tinbuild.tin:_constrain",
                               ["grid100.csv", "--breaklines", "lines600.gpkg", "-o", "t.gpkg"],
                               delay=0.5, env={"TINBUILD_KERNELS": "python"})  # fmt: skip
    assert code == 143, err
    assert seconds < limit, (seconds, err)
    assert err.splitlines()[-1] == "Terminated: nothing written.", err
    assert _left(tmp_path) == []


def test_sigterm_while_tracing_contours(data, tmp_path, limit):
    code, seconds, err = _stop(data, tmp_path, "tinbuild.contours:contour_lines",
                               ["p600k.las", "-o", "t.shp", "--contours", "0.02"])  # fmt: skip
    assert code == 143, err
    assert seconds < limit, (seconds, err)
    assert _left(tmp_path) == []


def test_sigterm_during_a_geopackage_write_keeps_the_old_one(data, tmp_path, limit):
    (tmp_path / "t.gpkg").write_bytes(b"the old TIN")
    code, seconds, err = _stop(data, tmp_path, "tinbuild.io.write.gpkg:_write_pages",
                               ["p600k.las", "-o", "t.gpkg", "--overwrite"])  # fmt: skip
    assert code == 143, err
    assert seconds < limit, (seconds, err)
    assert _left(tmp_path) == ["t.gpkg"] and (tmp_path / "t.gpkg").read_bytes() == b"the old TIN"


def test_sigterm_in_the_greedy_simplification(data, tmp_path, limit):
    """--z-tolerance's greedy insertion as plain Python: seconds without a check point; the
    run is abandoned after a second."""
    code, seconds, err = _stop(data, tmp_path, "tinbuild.simplification:simplify",
                               ["p20k.las", "-o", "t.gpkg", "--z-tolerance", "0.001"],
                               delay=0.5, env={"TINBUILD_KERNELS": "python"})  # fmt: skip
    assert code == 143, err
    assert seconds < limit, (seconds, err)
    assert err.splitlines()[-1] == "Terminated: nothing written.", err
    assert _left(tmp_path) == []


def test_a_second_signal_stops_at_once(data, tmp_path):
    """The second Ctrl-C, 0.1 s after the first, ends the run before the first one's grace
    second is over."""
    code, seconds, err = _stop(data, tmp_path, "tinbuild.tin:_sweep", ["p2m.las", "-o", "t.tif",
                               "--res", "1"], signals=(signal.SIGINT, signal.SIGINT))  # fmt: skip
    assert code == 130, err
    assert seconds < 0.9, (seconds, err)
    assert "Interrupt: stopping (again to stop at once)" in err
    assert err.splitlines()[-1] == "Interrupted: nothing written.", err
    assert _left(tmp_path) == []


@pytest.fixture(scope="module")
def big_raster(tmp_path_factory):
    """A 3000 x 3000 GeoTIFF (9M data cells): reading it as points takes seconds."""
    import rasterio
    from affine import Affine

    folder = tmp_path_factory.mktemp("raster")
    y, x = np.mgrid[0:3000, 0:3000].astype(np.float32)
    z = 100 + 10 * np.sin(x / 97.0) * np.cos(y / 61.0)
    profile = {"driver": "GTiff", "width": 3000, "height": 3000, "count": 1, "dtype": "float32",
               "crs": "EPSG:25832", "transform": Affine(1.0, 0.0, 5e5, 0.0, -1.0, 5.6e6),
               "tiled": True}  # fmt: skip
    with rasterio.open(folder / "dem9m.tif", "w", **profile) as ds:
        ds.write(z, 1)
    return folder


def test_sigterm_while_reading_a_raster_band_as_points(big_raster, tmp_path, limit):
    """--band of a large GeoTIFF: the read has no check point inside; the run is abandoned
    after a second."""
    code, seconds, err = _stop(big_raster, tmp_path, "tinbuild.io.read.raster_in:_read_cells",
                               ["dem9m.tif", "--band", "1", "-o", "t.gpkg"])  # fmt: skip
    assert code == 143, err
    assert seconds < limit, (seconds, err)
    assert err.splitlines()[-1] == "Terminated: nothing written.", err
    assert _left(tmp_path) == []
