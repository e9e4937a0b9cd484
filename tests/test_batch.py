"""Batches (issue 12, items 4 and 5): tiles on a dask.distributed cluster, --skip-existing after
a killed batch, --mosaic (VRT and COG), the batch --report, Ctrl-C during -j 2."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rasterio

from cli_support import run_cli
from tiles_support import (
    DATA,
    ORIGIN,
    assert_same_dem,
    assert_same_triangles,
    boxes,
    files_of,
    fringe_points,
    semaphores,
    split_las,
    triangles_of,
    unlink_orphaned_semaphores,
    written,
)

SRC = Path(__file__).resolve().parent.parent / "src"
GDALINFO = shutil.which("gdalinfo")
TMP_TOKEN = ".tinbuild-tmp-"


def _tiled(*args, folder, code=0):
    """The batch command over the collection in ``folder`` (dem/{tile}.tif, tin/{tile}.shp)."""
    inputs = sorted(str(p) for p in folder.glob("f*.las"))
    return run_cli(*inputs, "--tile-size", 100, "-o", "dem/{tile}.tif", "-o", "tin/{tile}.shp",
                   "--res", 0.7, "--tap", *args, code=code, cwd=folder)  # fmt: skip


def _copy(source: Path, folder: Path) -> Path:
    """``folder`` with the collection's files of ``source`` and empty dem/ and tin/."""
    for p in source.glob("f*.las"):
        shutil.copy(p, folder)
    return _fresh(folder)


def _fresh(folder: Path) -> Path:
    for name in ("dem", "tin"):
        shutil.rmtree(folder / name, ignore_errors=True)
        (folder / name).mkdir()
    return folder


@pytest.fixture(scope="module")
def collection(tmp_path_factory):
    """300 x 200 m in 6 LAS files (12 tiles of 100 m: 8 written, the last column's own no
    triangle, so they write their DEM cells only), the local -j 1 batch and the one-TIN run on
    the batch's grid (full.tif, full.shp)."""
    folder = tmp_path_factory.mktemp("collection")
    xyz = fringe_points(np.random.default_rng(12), 300, 200, 2500)
    files_of(xyz, folder, boxes([0, 100, 200, 300], [0, 100, 200]))
    _fresh(folder)
    r = _tiled("--report", "local.json", folder=folder)
    assert "tiles: 8 of 12 written" in r.stderr
    bounds = json.loads((folder / "local.json").read_text())["grid"]["bounds"]
    inputs = sorted(str(p) for p in folder.glob("f*.las"))
    run_cli(*inputs, "-o", "full.tif", "-o", "full.shp", "--res", 0.7, "--bounds", *bounds,
            cwd=folder)  # fmt: skip
    local = folder / "local"
    local.mkdir()
    for name in ("dem", "tin"):
        shutil.move(folder / name, local / name)
    return folder


def _dems(folder) -> dict:
    out = {}
    for p in written(folder / "dem" / "*.tif"):
        with rasterio.open(p) as f:
            out[os.path.basename(p)] = (f.transform, f.read(1).tobytes())
    return out


def _tins(folder) -> dict:
    return {os.path.basename(p): sorted(triangles_of(p)) for p in written(folder / "tin" / "*.shp")}


# --- Dask ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cluster():
    """Two worker processes of one thread each, started here (a few seconds), shared."""
    distributed = pytest.importorskip("distributed")
    env = {"PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")])}
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None, env=env) as c:  # fmt: skip
        yield c


def test_scheduler_equals_the_local_run(collection, cluster, tmp_path):
    work = _copy(collection, tmp_path)
    r = _tiled("--scheduler", cluster.scheduler_address, "-v", folder=work)
    assert "tile 1/12 " in r.stderr and "tile 12/12 " in r.stderr
    assert "tiles: 8 of 12 written, 4 empty (nothing written), 0 failed; 12 of 12 certified" in (
        r.stderr
    )
    local = collection / "local"
    assert _dems(work) == _dems(local) and len(_dems(work)) == 8
    assert _tins(work) == _tins(local) and len(_tins(work)) == 6
    assert_same_dem(collection / "full.tif", written(work / "dem" / "*.tif"))
    assert_same_triangles(collection / "full.shp", written(work / "tin" / "*.shp"))


def test_a_tile_that_fails_on_a_dask_worker_is_named(cluster, tmp_path):
    parts = split_las(DATA / "simple.las", tmp_path, 2, 2)
    broken = Path(parts[3])
    data = broken.read_bytes()
    broken.write_bytes(data[: len(data) - 3000])
    r = run_cli(*parts, "--tile-size", 1500, "--buffer", 0, "-o", "d_{tile}.tif", "--res", 10,
                "--scheduler", cluster.scheduler_address, code=1, cwd=tmp_path)  # fmt: skip
    line = next(x for x in r.stderr.splitlines() if "tile(s) failed" in x)
    names = line.split("failed (")[1].split(")")[0].split(", ")
    assert names and all(f"Error: tile {n} failed: " in r.stderr for n in names)
    assert "broken" not in line and "part_1_1.las: truncated LAS file" in r.stderr
    for n in names:
        assert not (tmp_path / f"d_{n}.tif").exists()
    done = int(r.stderr.split("tiles: ")[1].split(" of 15 written")[0])
    assert len(list(tmp_path.glob("d_*.tif"))) == done > 0


def test_breaklines_and_clip_on_dask_equal_the_single_run(collection, cluster, tmp_path):
    # soft lines without z crossing each other and the tiles' borders, and a clip: the batch's
    # first pass (the lines' surface z) and the tiles run on the Dask workers
    import tinbuild
    from tinbuild.collection import plan_tiles, run_tiles

    x0, y0 = ORIGIN
    inputs = sorted(str(p) for p in collection.glob("f*.las"))
    lines = [
        [[x0 + 10, y0 + 20], [x0 + 150, y0 + 90], [x0 + 290, y0 + 180]],
        [[x0 + 10, y0 + 180], [x0 + 290, y0 + 20]],
        [[x0 + 120, y0 + 5], [x0 + 130, y0 + 195]],
    ]
    area = [[x0 + 5, y0 + 5], [x0 + 295, y0 + 5], [x0 + 295, y0 + 195], [x0 + 150, y0 + 120],
            [x0 + 5, y0 + 195], [x0 + 5, y0 + 5]]  # fmt: skip

    def collection_of(kind, coords):
        feats = [{"type": "Feature", "properties": {}, "geometry": {"type": kind,
                  "coordinates": c}} for c in coords]  # fmt: skip
        return json.dumps({"type": "FeatureCollection", "features": feats})

    (tmp_path / "lines.geojson").write_text(collection_of("LineString", lines))
    (tmp_path / "area.geojson").write_text(collection_of("Polygon", [[area]]))
    outputs = [tmp_path / "d_{tile}.tif", tmp_path / "t_{tile}.gpkg"]
    job = tinbuild.Job(inputs=inputs, outputs=outputs, res=0.7, tap=True,
                       soft_breaklines=[tmp_path / "lines.geojson"],
                       clip=tmp_path / "area.geojson")  # fmt: skip
    plan = plan_tiles(job, tile_size=100)
    batch = run_tiles(plan, scheduler=cluster.scheduler_address)
    assert batch.named("failed") == [] and batch.uncertified == [], batch.line()
    assert len(batch.first_pass) > 0
    full = [tmp_path / "full.tif", tmp_path / "full.gpkg"]
    one = tinbuild.run(job.replace(outputs=full, bounds=plan.grid_bounds, tap=False))
    assert one.tin.stats.crossing_points >= 3 and one.trim_report.removed_clip > 0
    assert_same_dem(full[0], written(tmp_path / "d_*.tif"))
    assert_same_triangles(full[1], written(tmp_path / "t_*.gpkg"))


def test_scheduler_runs_a_simplified_raster_as_one_run(cluster, tmp_path):
    # --z-tolerance on a real DEM (pysheds_dem.tif, README_dem.md) through the Dask path: each
    # worker simplifies its tiles' blocks (tinbuild.blocks)
    import tinbuild
    from tinbuild.collection import plan_tiles, run_tiles

    dem = str(DATA / "pysheds_dem.tif")
    with rasterio.open(dem) as src:
        res = abs(src.transform.a)
    outputs = [tmp_path / "d_{tile}.tif", tmp_path / "t_{tile}.gpkg"]
    job = tinbuild.Job(inputs=[dem], outputs=outputs, z_tolerance=3.0, res=2 * res, tap=True)
    plan = plan_tiles(job, tile_size=100 * res)
    batch = run_tiles(plan, scheduler=cluster.scheduler_address)
    assert batch.named("failed") == [] and batch.uncertified == [], batch.line()
    assert len(plan.tiles) >= 9
    full = [tmp_path / "full.tif", tmp_path / "full.gpkg"]
    one = tinbuild.run(job.replace(outputs=full, bounds=plan.grid_bounds, tap=False))
    assert one.simplified.mode == "blocks"
    assert assert_same_dem(full[0], written(tmp_path / "d_*.tif")) > 30_000
    assert assert_same_triangles(full[1], written(tmp_path / "t_*.gpkg")) > 5000
    assert batch.simplify["points_kept"] == one.simplified.kept


def test_scheduler_from_python_takes_a_client(collection, cluster, tmp_path):
    import distributed

    import tinbuild
    from tinbuild.collection import plan_tiles, run_tiles

    inputs = sorted(str(p) for p in collection.glob("f*.las"))
    job = tinbuild.Job(inputs=inputs, outputs=[tmp_path / "{tile}.tif"], res=0.7, tap=True)
    plan = plan_tiles(job, tile_size=200)
    with distributed.Client(cluster.scheduler_address) as client:
        batch = run_tiles(plan, scheduler=client)
        assert client.status == "running"  # the caller's client is not closed
    assert batch.named("failed") == [] and len(batch.named("done")) == 2
    assert_same_dem(collection / "full.tif", written(tmp_path / "*.tif"))


def test_scheduler_without_dask_is_a_one_line_error(collection, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    work = _fresh(tmp_path)
    inputs = [str(p) for p in collection.glob("f*.las")]
    r = run_cli(*inputs, "--tile-size", 100, "-o", "dem/{tile}.tif", "--res", 1,
                "--scheduler", "tcp://127.0.0.1:1", code=1, cwd=work)  # fmt: skip
    assert r.stderr.strip().splitlines() == [
        "Error: --scheduler needs dask.distributed, which is not installed: pip install "
        "'tinbuild[dask]' (or pip install 'dask[distributed]')"
    ]
    assert list((work / "dem").iterdir()) == []


@pytest.mark.parametrize(
    "args, option, words",
    [
        (["--each", "--scheduler", "tcp://h:1", "-j", "2"], "--scheduler", "--jobs > 1 exclude"),
        (["--scheduler", "tcp://h:1"], "--scheduler", "--scheduler applies to tiles"),
        (["--mosaic", "m.vrt"], "--mosaic", "--mosaic applies to tiles"),
        (["--each", "--mosaic", "m.png"], "--mosaic", "is a .vrt (GDAL VRT) or a .tif"),
    ],
)
def test_batch_options_usage_errors(collection, tmp_path, args, option, words):
    inputs = [str(p) for p in collection.glob("f*.las")]
    r = run_cli(*inputs, "-o", "{stem}.tif", "--res", 1, *args, code=2, cwd=tmp_path)
    assert f"Invalid value for '{option}'" in r.stderr and words in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_unreachable_scheduler_is_a_one_line_error(collection, tmp_path):
    pytest.importorskip("distributed")
    inputs = [str(p) for p in collection.glob("f*.las")]
    r = run_cli(*inputs, "--each", "-o", "{stem}.tif", "--res", 1, "--scheduler",
                "tcp://127.0.0.1:9", code=1, cwd=tmp_path)  # fmt: skip
    lines = [x for x in r.stderr.splitlines() if x.startswith("Error:")]
    assert len(lines) == 1 and "cannot reach the Dask scheduler tcp://127.0.0.1:9" in lines[0]
    assert not list(tmp_path.glob("*.tif"))


# --- the mosaic ------------------------------------------------------------------------------


def _mosaic_cells(path):
    with rasterio.open(path) as f:
        return f.transform, f.read(1), f.nodata, f.crs


def _assert_mosaic_equals_one_run(mosaic, full):
    t, got, nodata, _ = _mosaic_cells(mosaic)
    ft, want, fnodata, _ = _mosaic_cells(full)
    assert tuple(t) == tuple(ft) and got.shape == want.shape and nodata == fnodata
    assert got.tobytes() == want.tobytes()  # every cell, nodata included
    assert (want != nodata).sum() > 50_000


def test_mosaic_vrt_equals_the_one_run(collection, tmp_path):
    work = tmp_path / "batch"
    work.mkdir()
    for p in collection.glob("f*.las"):
        shutil.copy(p, work)
    _fresh(work)
    r = _tiled("--mosaic", "all.vrt", "-v", folder=work)
    assert "mosaic all.vrt: 8 tile DEM(s), 430 x 288 cells" in r.stderr
    text = (work / "all.vrt").read_text()
    assert text.count('relativeToVRT="1">dem/') == 8 and str(work) not in text
    _assert_mosaic_equals_one_run(work / "all.vrt", collection / "full.tif")
    # relative paths: the folder moved elsewhere still opens
    moved = tmp_path / "moved"
    shutil.move(work, moved)
    _assert_mosaic_equals_one_run(moved / "all.vrt", collection / "full.tif")
    if GDALINFO:
        info = subprocess.run([GDALINFO, "-json", moved / "all.vrt"], capture_output=True,
                              text=True, check=True)  # fmt: skip
        doc = json.loads(info.stdout)
        assert doc["driverShortName"] == "VRT" and doc["size"] == [430, 288]
        assert doc["bands"][0]["noDataValue"] == -9999 and len(doc["files"]) == 9


def test_mosaic_tif_is_one_cog_equal_to_the_one_run(collection, tmp_path):
    work = _copy(collection, tmp_path)
    _tiled("--mosaic", "all.tif", folder=work)
    _assert_mosaic_equals_one_run(work / "all.tif", collection / "full.tif")
    assert not [p for p in work.iterdir() if TMP_TOKEN in p.name]
    if GDALINFO:
        info = subprocess.run([GDALINFO, work / "all.tif"], capture_output=True, text=True,
                              check=True)  # fmt: skip
        assert "LAYOUT=COG" in info.stdout and "Driver: GTiff" in info.stdout


@pytest.mark.parametrize(
    "args, code, words",
    [
        (["-o", "t_{tile}.shp", "--mosaic", "m.vrt"], 2, "covers the tiles' DEMs: give a DEM"),
        (["-o", "d_{tile}.tif", "--mosaic", "m.jpg"], 2, "is a .vrt (GDAL VRT) or a .tif"),
        (
            ["-o", "d_{tile}.tif", "--mosaic", "old.vrt"],
            1,
            "old.vrt exists; use --overwrite to replace it",
        ),
        (["-o", "d_{tile}.tif", "--mosaic", "nofolder/m.vrt"], 1, "does not exist"),
        (
            ["-o", "d_{tile}.tif", "--report", "old.vrt"],
            1,
            "old.vrt exists; use --overwrite to replace it",
        ),
    ],
)
def test_mosaic_and_report_refused_before_any_work(collection, tmp_path, args, code, words):
    (tmp_path / "old.vrt").write_text("mine")
    inputs = [str(p) for p in collection.glob("f*.las")]
    r = run_cli(*inputs, "--tile-size", 100, "--res", 1, *args, code=code, cwd=tmp_path)
    assert words in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.vrt"]
    assert (tmp_path / "old.vrt").read_text() == "mine"


def test_mosaic_not_written_when_tiles_failed_then_skip_existing_redoes_them(tmp_path):
    parts = split_las(DATA / "simple.las", tmp_path, 2, 2)
    good = Path(parts[3]).read_bytes()
    Path(parts[3]).write_bytes(good[: len(good) - 3000])
    args = [*parts, "--tile-size", 1500, "--buffer", 0, "-o", "d_{tile}.tif", "--res", 10,
            "--mosaic", "m.vrt", "--report", "r.json"]  # fmt: skip
    r = run_cli(*args, code=1, cwd=tmp_path)
    line = next(x for x in r.stderr.splitlines() if "tile(s) failed" in x)
    failed = line.split("failed (")[1].split(")")[0].split(", ")
    assert f"the mosaic m.vrt is not written because tiles {', '.join(failed)} failed" in line
    assert "rerun with --skip-existing" in line and not (tmp_path / "m.vrt").exists()
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["totals"]["failed"] == len(failed) and report["mosaic"]["error"]
    assert {t["tile"] for t in report["tiles"] if t["status"] == "failed"} == set(failed)
    assert all("truncated LAS file" in t["error"] for t in report["tiles"] if t["error"])
    before = {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("d_*.tif")}
    Path(parts[3]).write_bytes(good)  # the file fixed: the rerun redoes only the failed tiles
    r = run_cli(*args, "--skip-existing", cwd=tmp_path)
    assert f", {len(before)} skipped (outputs exist), 0 failed" in r.stderr
    assert f"tiles: {len(failed)} of 15 written" in r.stderr
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("d_*.tif") if p.name in before} == (
        before
    )
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["totals"]["skipped"] == len(before) and report["totals"]["written"] == len(failed)
    assert (
        report["mosaic"]["tiles"] == len(before) + len(failed) == len(written(tmp_path / "d_*.tif"))
    )
    full = run_cli(*parts, "-o", "full.tif", "--res", 10, "--bounds", *report["grid"]["bounds"],
                   cwd=tmp_path)  # fmt: skip
    assert full.exit_code == 0
    with rasterio.open(tmp_path / "m.vrt") as m, rasterio.open(tmp_path / "full.tif") as f:
        assert m.read(1).shape == f.read(1).shape and m.transform == f.transform
        # buffer 0: uncertified tiles may differ from the one run; the mosaic holds the tiles
        assert (m.read(1) != m.nodata).sum() > 0
    assert_same_mosaic_cells(tmp_path / "m.vrt", written(tmp_path / "d_*.tif"))


def assert_same_mosaic_cells(mosaic, tiles):
    """The mosaic's cells are the tiles' cells, each at its place."""
    with rasterio.open(mosaic) as m:
        whole, mt = m.read(1), m.transform
    for p in tiles:
        with rasterio.open(p) as t:
            part, tt = t.read(1), t.transform
        r, c = round((tt.f - mt.f) / mt.e), round((tt.c - mt.c) / mt.a)
        assert whole[r : r + part.shape[0], c : c + part.shape[1]].tobytes() == part.tobytes()


# --- --skip-existing -------------------------------------------------------------------------


def test_skip_existing_partial_tile_is_an_error_naming_it(collection, tmp_path):
    work = _copy(collection, tmp_path)
    shutil.copytree(collection / "local" / "dem", work / "dem", dirs_exist_ok=True)
    shutil.copytree(collection / "local" / "tin", work / "tin", dirs_exist_ok=True)
    (work / "dem" / "412100_5612000.tif").unlink()  # its TIN is there, its DEM not
    before = {p: p.stat().st_mtime_ns for p in work.rglob("*") if p.is_file()}
    r = _tiled("--skip-existing", code=1, folder=work)
    assert "Error: tile 412100_5612000: tin/412100_5612000.shp already exist(s) but " in r.stderr
    assert "dem/412100_5612000.tif not: --skip-existing skips a tile only when all its" in r.stderr
    assert {p: p.stat().st_mtime_ns for p in work.rglob("*") if p.is_file()} == before


def test_skip_existing_tiles_that_wrote_their_dem_only_are_not_redone(collection, tmp_path):
    # the last column's tiles own no triangle: DEM cells only, no TIN; a rerun keeps them
    work = _copy(collection, tmp_path)
    for name in ("dem", "tin"):
        shutil.copytree(collection / "local" / name, work / name, dirs_exist_ok=True)
    assert (work / "dem" / "412300_5612000.tif").exists()
    assert not (work / "tin" / "412300_5612000.shp").exists()
    # a tile that owns triangles, its TIN removed: it is run again for its TIN only
    for p in (work / "tin").glob("412100_5612000.*"):
        p.unlink()
    before = {p: p.stat().st_mtime_ns for p in work.rglob("*") if p.is_file()}
    r = _tiled("--skip-existing", "--mosaic", "m.vrt", folder=work)
    assert "tiles: 1 of 12 written, 6 empty (nothing written), 5 skipped (outputs exist)" in (
        r.stderr
    )
    assert {p: p.stat().st_mtime_ns for p in before} == before
    assert _tins(work) == _tins(collection / "local")
    _assert_mosaic_equals_one_run(work / "m.vrt", collection / "full.tif")


def _big_collection(folder: Path, n=40_000) -> list[str]:
    xyz = fringe_points(np.random.default_rng(3), 400, 200, n)
    return files_of(xyz, folder, boxes([0, 200, 400], [0, 200]))


def _start(folder: Path, *args):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")]))
    inputs = sorted(str(p) for p in folder.glob("f*.las"))
    cmd = [sys.executable, "-m", "tinbuild.cli.main", *inputs, "--tile-size", "100", "-o",
           "dem/{tile}.tif", "-o", "tin/{tile}.shp", "--res", "0.5", "--tap", *args]  # fmt: skip
    return subprocess.Popen(cmd, cwd=folder, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)  # fmt: skip


def _ended(proc, timeout: float) -> tuple[str, str]:
    """(stdout, stderr) of ``proc`` once it ended; after ``timeout`` seconds its whole group is
    killed and the test fails (no wait of these tests can hang)."""
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        _, err = proc.communicate(timeout=30)
        raise AssertionError(f"the command did not end in {timeout} s: {err[-2000:]}") from None


def _wait_for_a_tile(proc, folder: Path, timeout=120.0, started=False) -> None:
    """Until a tile's DEM is written (``started``: until its temporary file is there too)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if [p for p in (folder / "dem").glob("*.tif") if started or TMP_TOKEN not in p.name]:
            return
        assert proc.poll() is None, _ended(proc, 30)
        time.sleep(0.02)
    raise AssertionError("no tile written in time")


@pytest.fixture(scope="module")
def big(tmp_path_factory):
    """400 x 200 m, 40,000 points in 4 files; its clean batch (dem/, tin/) in clean/."""
    folder = tmp_path_factory.mktemp("big")
    _big_collection(folder)
    clean = folder / "clean"
    clean.mkdir()
    for p in folder.glob("f*.las"):
        shutil.copy(p, clean)
    _fresh(clean)
    proc = _start(clean, "-j", "2")
    out, err = _ended(proc, 900)  # (compiles the kernels if their cache is cold)
    assert proc.returncode == 0, err
    (folder / "warm").mkdir()
    warm = _copy(folder, folder / "warm")  # the seconds of a batch whose kernels are compiled
    t0 = time.monotonic()
    proc = _start(warm, "-j", "2")
    out, err = _ended(proc, 300)
    assert proc.returncode == 0, err
    (clean / "seconds").write_text(str(time.monotonic() - t0))  # (outside dem/ and tin/)
    shutil.rmtree(warm)
    return folder


def _leftovers(folder: Path) -> list:
    return [p for p in folder.rglob("*") if TMP_TOKEN in p.name]


def test_skip_existing_after_killing_a_batch(big, tmp_path):
    work = _copy(big, tmp_path)
    proc = _start(work, "-j", "1")
    _wait_for_a_tile(proc, work)
    os.killpg(proc.pid, signal.SIGKILL)
    _ended(proc, 60)
    done = {
        p: p.stat().st_mtime_ns for p in (work / "dem").glob("*.tif") if TMP_TOKEN not in p.name
    }
    total = len(list((big / "clean" / "dem").glob("*.tif")))
    assert 0 < len(done) < total
    proc = _start(work, "--skip-existing")
    out, err = _ended(proc, 300)
    assert proc.returncode == 0, err
    assert f"{len(done)} skipped (outputs exist)" in err
    assert {p: p.stat().st_mtime_ns for p in done} == done  # not redone
    for name in ("dem", "tin"):
        got = sorted(p.name for p in (work / name).iterdir() if TMP_TOKEN not in p.name)
        assert got == sorted(p.name for p in (big / "clean" / name).iterdir())
    assert _dems(work) == _dems(big / "clean") and _tins(work) == _tins(big / "clean")


@pytest.mark.parametrize("jobs, signum", [("2", signal.SIGINT), ("1", signal.SIGTERM)])
def test_a_stopped_batch_said_nothing_written_although_tiles_were_written(
    big, tmp_path, jobs, signum
):
    """Ctrl-C (-j 2) or SIGTERM (-j 1) as the first tile is being written (a tile's file,
    temporary or not, is there: since the collection's index the later tiles take a fraction
    of a second each, so waiting for a finished tile could find the batch done): exit 130 /
    143, the last line counts exactly the tiles on disk (it said "nothing written" when the
    run was abandoned after tiles were committed), the tiles written are whole, no temporary
    file is left."""
    work = _copy(big, tmp_path)
    proc = _start(work, "-j", jobs)
    _wait_for_a_tile(proc, work, started=True)
    os.killpg(proc.pid, signum)  # as a terminal's Ctrl-C or ``timeout``: the whole group
    out, err = _ended(proc, 120)
    word = "Interrupted" if signum == signal.SIGINT else "Terminated"
    assert proc.returncode == 128 + signum, err
    last = err.splitlines()[-1]
    dems = _dems(work)
    if last.startswith(f"{word}: no tile written;"):
        n = 0
    else:
        assert last.startswith(f"{word}: stopped after writing the outputs of "), err
        n = int(last.split("the outputs of ")[1].split(" ")[0])
    assert last.endswith("; rerun with --skip-existing to finish the batch."), last
    assert n == len(dems), (n, sorted(dems), err)
    assert out == ""
    assert _leftovers(work) == []
    total = len(list((big / "clean" / "dem").glob("*.tif")))
    assert n < total
    clean = _dems(big / "clean")
    assert all(dems[k] == clean[k] for k in dems)  # each file written whole
    for shp in (work / "tin").glob("*.shp"):  # a TIN is there with all its parts
        assert all(shp.with_suffix(ext).exists() for ext in (".shx", ".dbf"))
        assert sorted(triangles_of(shp)) == sorted(triangles_of(big / "clean" / "tin" / shp.name))
    tins = sorted(p.stem for p in (work / "tin").glob("*.shp"))
    assert tins == sorted(Path(k).stem for k in dems)  # every tile on disk has both outputs


def _blocked(pid: int) -> set:
    """The signals blocked in process ``pid``'s main thread (/proc/PID/status SigBlk)."""
    with open(f"/proc/{pid}/status") as f:
        mask = int(next(ln for ln in f if ln.startswith("SigBlk:")).split()[1], 16)
    return {sig for sig in range(1, 65) if mask >> (sig - 1) & 1}


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="Linux /proc")
def test_the_workers_of_a_killed_batch_lived_on_with_the_signals_blocked(big, tmp_path):
    """A -j 2 batch's processes (the forkserver, the resource tracker, the workers) were
    started from the run's thread, which blocks SIGINT and SIGTERM, and a worker lived on for
    hours after its parent was killed (it waits for work on a queue the others hold open).
    Now none blocks them, and when the parent is SIGKILLed alone every one of them ends."""
    psutil = pytest.importorskip("psutil")
    work = _copy(big, tmp_path)
    proc = _start(work, "-j", "2")
    parent = psutil.Process(proc.pid)
    kids: list = []
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 120 and proc.poll() is None:
            kids = parent.children(recursive=True)
            workers = [k for k in kids if k.ppid() != proc.pid]  # (the forkserver's children)
            if len(workers) >= 2:
                break
            time.sleep(0.05)
        assert len(workers) >= 2, _ended(proc, 60)
        for k in kids:
            assert not _blocked(k.pid) & {signal.SIGINT, signal.SIGTERM}, k.cmdline()
        os.kill(proc.pid, signal.SIGKILL)  # the parent only
        _ended(proc, 60)
        gone, alive = psutil.wait_procs(kids, timeout=10)
        assert not alive, [k.cmdline()[-1][:80] for k in alive]
    finally:
        for k in kids:
            with contextlib.suppress(psutil.Error):
                k.kill()


def _group_gone(pgid: int, timeout: float) -> bool:
    """Whether every process of the group has ended within ``timeout`` seconds."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.02)
    return False


def test_sigterm_to_a_jobs_2_batch_ends_every_process_at_once(big, tmp_path):
    """As ``timeout`` does (SIGTERM to the whole process group) while two worker processes are
    inside their tiles: the workers stop (or abandon) their tiles, removing their temporaries,
    and the command exits 143 within 2 s plus a start-up (it waited for the running tiles to
    finish)."""
    from signal_support import start_up_seconds

    limit = 2.0 + start_up_seconds()
    work = _copy(big, tmp_path)
    proc = _start(work, "-j", "2")
    _wait_for_a_tile(proc, work)
    t1 = time.monotonic()
    os.killpg(proc.pid, signal.SIGTERM)
    out, err = _ended(proc, 120)
    seconds = time.monotonic() - t1
    assert proc.returncode == 143, err
    assert seconds < limit, (seconds, err)
    # cancelling the tiles not started while the pool broke killed the pool's thread with
    # InvalidStateError (a traceback on stderr in ~1 stop in 5 under load)
    assert "Traceback" not in err and "InvalidStateError" not in err, err
    # (the workers end as their tiles are abandoned, half a second after the signal, or as
    # they see the parent's pipe close; 2 s was once too short in a loaded CI emulation)
    assert _group_gone(proc.pid, 5.0), "a worker outlived the batch"
    assert _leftovers(work) == []
    clean = _dems(big / "clean")
    assert all(v == clean[k] for k, v in _dems(work).items())  # whatever is there is whole


def test_sigterm_to_a_dask_batch_exits_143_at_once_and_its_tasks_leave_nothing(
    big, cluster, tmp_path
):
    """SIGTERM to a batch on a Dask cluster (two worker processes) in the middle of its tiles:
    the command exits 143 within 2 s plus a start-up (the tasks are told through a
    distributed Event; it no longer waits for the running ones), and once the workers are
    idle no temporary file of theirs is left and every file written is whole."""
    import distributed

    from signal_support import start_up_seconds

    limit = 2.0 + start_up_seconds()
    work = _copy(big, tmp_path)
    proc = _start(work, "--scheduler", cluster.scheduler_address)
    _wait_for_a_tile(proc, work)
    t1 = time.monotonic()
    os.killpg(proc.pid, signal.SIGTERM)
    out, err = _ended(proc, 120)
    seconds = time.monotonic() - t1
    assert proc.returncode == 143, err
    assert seconds < limit, (seconds, err)
    with distributed.Client(cluster) as client:  # the cancelled tasks end on the workers
        t0 = time.monotonic()
        while any(client.processing().values()) and time.monotonic() - t0 < 300:
            time.sleep(0.1)
        assert not any(client.processing().values())
    time.sleep(0.5)  # (a task's last removals)
    assert _leftovers(work) == []
    clean = _dems(big / "clean")
    dems = _dems(work)
    assert 0 < len(dems) < len(clean) and all(v == clean[k] for k, v in dems.items())


def test_a_batch_sigkilled_at_random_moments_resumes_to_the_clean_result(big, tmp_path):
    """SIGKILL (the whole group: the workers too) at a random moment of a -j 2 batch -- while
    binning, inside a tile, in a commit --, then a rerun with --skip-existing: the result is
    the clean batch's, file for file, and no temporary file is left (the killed processes'
    are removed by the rerun, their half-done commits undone). The moment is drawn over the
    seconds of a batch whose kernels are compiled (it was drawn over the first batch's, which
    compiled them when their cache was cold: minutes, and most trials ran to the end), once
    in its first half and once in its second; every wait has a timeout."""
    rng = np.random.default_rng()
    clean = (_dems(big / "clean"), _tins(big / "clean"))
    names = {n: sorted(p.name for p in (big / "clean" / n).iterdir()) for n in ("dem", "tin")}
    t_clean = float((big / "clean" / "seconds").read_text())
    for trial, (lo, hi) in enumerate([(0.05, 0.45), (0.45, 0.9)]):  # early, late
        (tmp_path / f"t{trial}").mkdir()
        work = _copy(big, tmp_path / f"t{trial}")
        before = semaphores()
        proc = _start(work, "-j", "2")
        wait = rng.uniform(lo, hi) * t_clean
        try:
            proc.wait(wait)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
        _ended(proc, 60)
        assert _group_gone(proc.pid, 10.0)
        unlink_orphaned_semaphores(before)
        proc = _start(work, "-j", "2", "--skip-existing")
        out, err = _ended(proc, 300)
        assert proc.returncode == 0, (trial, wait, err)
        for n in ("dem", "tin"):
            assert sorted(p.name for p in (work / n).iterdir()) == names[n], (trial, wait)
        assert (_dems(work), _tins(work)) == clean, (trial, wait)
        assert _leftovers(work) == [], (trial, wait)
        assert not [p for p in work.rglob(".tinbuild-*")], (trial, wait)  # bins, journals


def test_batch_progress_is_gdal_style_and_survives_interleaved_messages(collection, tmp_path):
    # --progress printed nothing in a batch: no output of a tile reports to the command
    folder = _copy(collection, tmp_path)
    r = _tiled("--progress", "-v", folder=folder)
    lines = [line for line in r.stderr.splitlines() if line.startswith("writing 12 tiles: ")]
    assert lines, r.stderr
    # every line is a whole GDAL progress line (the tiles' messages come between them, each on
    # its own line), the dots only grow, and the last one is done
    dots = "0...10...20...30...40...50...60...70...80...90...100"
    bodies = [line[len("writing 12 tiles: ") :] for line in lines]
    assert all(dots.startswith(b) for b in bodies[:-1]), bodies
    assert bodies[-1] == dots + " - done."
    assert [len(b) for b in bodies] == sorted(len(b) for b in bodies)
    assert len(lines) > 1  # the -v tile lines broke it
    assert any(line.startswith("tile 12/12 ") for line in r.stderr.splitlines())
