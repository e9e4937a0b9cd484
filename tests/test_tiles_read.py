"""Tiles read only what they need (issue 12, item 3): each input read once into per-tile bins
in a private temporary folder that is gone afterwards; COPC read by bounds."""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import tracemalloc

import fiona
import laspy
import numpy as np
import pytest

import tinbuild
from tiles_support import (
    DATA,
    ORIGIN,
    assert_same_dem,
    assert_same_triangles,
    boxes,
    fringe_points,
    split_las,
    write_las,
    written,
)
from tinbuild.collection import plan_tiles, run_tiles
from tinbuild.collection.bins import binned
from tinbuild.errors import Cancelled, CRSError
from tinbuild.io.read.lidar import is_copc, read_las

COPC = DATA / "simple_DERIVED.copc.laz"


def _inside(xyz, box):
    x0, y0, x1, y1 = box
    return (xyz[:, 0] >= x0) & (xyz[:, 0] <= x1) & (xyz[:, 1] >= y0) & (xyz[:, 1] <= y1)


def _bins_left(folder) -> list:
    return sorted(p.name for p in folder.glob("*tinbuild-bins-*"))


def _tiles(folder, inputs, jobs=1, guard=contextlib.nullcontext, **kw):
    """A batch of DEM + TIN tiles in folder/tiles; also the one-run outputs' names."""
    out = folder / "tiles"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    options = {"res": kw.pop("res", 0.7), "tap": True}
    for name in ("classes", "returns", "crs"):
        if name in kw:
            options[name] = kw.pop(name)
    job = tinbuild.Job(inputs=inputs, outputs=[out / "dem_{tile}.tif", out / "tin_{tile}.shp"],
                       **options)  # fmt: skip
    plan = plan_tiles(job, log_level=logging.INFO, **kw)
    with guard():
        batch = run_tiles(plan, jobs=jobs)
    full = [folder / "full.tif", folder / "full.shp"]
    tinbuild.run(job.replace(outputs=full, bounds=plan.grid_bounds, tap=False, overwrite=True)
                 if plan.grid_bounds else job.replace(outputs=full, overwrite=True))  # fmt: skip
    return plan, batch, out, full


def _write_csv(path, xyz):
    with open(path, "w") as fh:
        fh.write("x,y,z\n")
        np.savetxt(fh, xyz, fmt="%.3f", delimiter=",")
    return str(path)


def _write_gpkg(path, xyz):
    schema = {"geometry": "3D Point", "properties": {}}
    with fiona.open(path, "w", driver="GPKG", schema=schema, crs="EPSG:32632") as dst:
        dst.writerecords({"geometry": {"type": "Point", "coordinates": tuple(p)},
                          "properties": {}} for p in xyz.tolist())  # fmt: skip
    return str(path)


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    """300 x 200 m of random points with a fringe: two CSV files and a GeoPackage of points."""
    folder = tmp_path_factory.mktemp("mixed")
    xyz = fringe_points(np.random.default_rng(21), 300, 200, 2500)
    parts = [xyz[_inside(xyz, b)] for b in boxes([0, 100, 200, 300], [0, 200])]
    inputs = [_write_csv(folder / "a.csv", parts[0]), _write_csv(folder / "b.csv", parts[1]),
              _write_gpkg(folder / "c.gpkg", parts[2])]  # fmt: skip
    return folder, inputs


@pytest.mark.parametrize("jobs, size", [(1, 50), (2, 100)])
def test_tiles_of_text_and_vector_inputs_read_the_store_and_equal_the_one_run(
    mixed, jobs, size, monkeypatch
):
    folder, inputs = mixed

    def no_read(*args, **kwargs):
        raise AssertionError("a tile read its inputs")

    def guard():  # the tiles read the store only (with -j 2 they run in other processes)
        patch = monkeypatch.context()
        with patch as m:
            if jobs == 1:
                m.setattr("tinbuild.io.read.readers.read_points", no_read)
            yield

    plan, batch, out, full = _tiles(folder, inputs, jobs=jobs, tile_size=size, crs="EPSG:32632",
                                    guard=contextlib.contextmanager(guard))  # fmt: skip
    assert batch.named("failed") == [] and batch.uncertified == []
    assert_same_dem(full[0], written(out / "dem_*.tif"))
    assert assert_same_triangles(full[1], written(out / "tin_*.shp")) > 5000
    # every input was read once, into the store; its folder is gone
    assert batch.store["points"] == sum(
        len(np.loadtxt(p, delimiter=",", skiprows=1)) for p in inputs[:2]
    ) + len(fiona.open(inputs[2]))
    assert len(plan.tiles) > 5 and _bins_left(out) == []


def test_the_bins_folder_is_gone_after_a_failed_tile(tmp_path):
    parts = split_las(DATA / "simple.las", tmp_path, 2, 2)
    broken = tmp_path / "broken.las"
    data = open(parts[3], "rb").read()
    broken.write_bytes(data[: len(data) - 3000])
    job = tinbuild.Job(inputs=[*parts[:3], broken], outputs=[tmp_path / "d_{tile}.tif"], res=10)
    plan = plan_tiles(job, tile_size=1500, buffer=0)
    batch = run_tiles(plan)
    failed = batch.named("failed")
    assert 0 < len(failed) < len(plan.tiles)
    assert all("broken.las: truncated LAS file" in s["error"]
               for s in batch.summaries if s["status"] == "failed")  # fmt: skip
    assert all((tmp_path / f"d_{t}.tif").exists() for t in batch.named("done"))
    assert _bins_left(tmp_path) == []


def _with_crs(src, path, epsg):
    las = laspy.read(src)
    las.header.add_crs(__import__("pyproj").CRS.from_epsg(epsg))
    las.write(path)
    return str(path)


def test_an_error_in_the_pre_pass_stops_the_batch_and_removes_the_bins(tmp_path):
    # two files in different CRSs: one error for the batch, before any tile runs
    parts = split_las(DATA / "simple.las", tmp_path, 2, 1)
    inputs = [_with_crs(parts[0], tmp_path / "a.las", 32631),
              _with_crs(parts[1], tmp_path / "b.las", 32632)]  # fmt: skip
    job = tinbuild.Job(inputs=inputs, outputs=[tmp_path / "d_{tile}.tif"], res=10)
    plan = plan_tiles(job, tile_size=1500)
    with pytest.raises(CRSError, match="the inputs have different CRSs"):
        run_tiles(plan)
    assert _bins_left(tmp_path) == [] and list(tmp_path.glob("d_*.tif")) == []
    # a batch cancelled in the pre-pass: nothing written, no bins left
    plan = plan_tiles(job.replace(inputs=parts), tile_size=1500)
    with pytest.raises(Cancelled):
        run_tiles(plan, cancel=lambda: True)
    assert _bins_left(tmp_path) == [] and list(tmp_path.glob("d_*.tif")) == []


def test_the_pre_pass_holds_one_chunk_at_a_time(tmp_path, monkeypatch):
    from tinbuild.collection.index import CellGrid
    from tinbuild.io.read import lidar

    rng = np.random.default_rng(3)
    n = 300_000
    xyz = np.round(np.column_stack([rng.uniform(0, 1000, n) + ORIGIN[0],
                                    rng.uniform(0, 1000, n) + ORIGIN[1],
                                    rng.uniform(0, 50, n)]), 3)  # fmt: skip
    path = write_las(tmp_path / "big.laz", xyz)
    xyz = read_las(path, classes="all").xyz  # as the file holds them
    grid = CellGrid.of((*ORIGIN, *(ORIGIN + 1000)), n)
    monkeypatch.setattr(lidar, "CHUNK_POINTS", 10_000)
    tracemalloc.start()
    try:
        with binned([path], grid, {"classes": "all"}, near=tmp_path / "x.tif") as done:
            peak = tracemalloc.get_traced_memory()[1]
            store = done.store
            # each block's file holds its points in file order; each cell its count and box
            cell = grid.ids(xyz[:, 0], xyz[:, 1])
            block = grid.block_of(cell)
            for b in np.unique(block):
                got = np.fromfile(store.part_path(b, 0), dtype="<f8").reshape(-1, 3)
                assert np.array_equal(got, xyz[block == b])
            assert np.array_equal(store.count, np.bincount(cell, minlength=grid.cells))
            for c in cell[:: n // 50]:
                mine = xyz[cell == c]
                assert np.array_equal(store.boxes[c], [*mine[:, :2].min(0), *mine[:, :2].max(0)])
            folder = store.folder
    finally:
        tracemalloc.stop()
    assert done.points == n and grid.cells > 5000
    # the whole file's points would be 7.2 MB of coordinates alone; a chunk is 10,000 points,
    # the index 40 bytes a cell (and its pyramid a third of that)
    assert peak < 2 * 10_000 * 24 * 3 + 60 * grid.cells, peak
    assert not os.path.exists(folder)


def test_tiles_keep_the_returns_and_classes_all_options(tmp_path):
    # the tiles' reads left out --returns (every return was triangulated) and took
    # --classes all for a list of the letters a, l, l
    parts = split_las(DATA / "simple.las", tmp_path, 2, 2)
    las = laspy.read(DATA / "simple.las")
    first = int((np.asarray(las.return_number) == 1).sum())
    assert 0 < first < len(las.points)
    for options in ({"returns": "first"}, {"classes": "all", "returns": "last"}):
        plan, batch, out, full = _tiles(tmp_path, parts, res=10, tile_size=1500, buffer=5000,
                                        **options)  # fmt: skip
        if options["returns"] == "first":
            assert sum(s["points_in_core"] for s in batch.summaries) == first
        assert batch.named("failed") == [] and batch.uncertified == []
        assert_same_dem(full[0], written(out / "dem_*.tif"))
        assert_same_triangles(full[1], written(out / "tin_*.shp"))


def test_copc_read_by_bounds_equals_the_las_points():
    assert is_copc(COPC) and not is_copc(DATA / "simple.las")
    window = (636500.0, 849500.0, 638000.0, 852000.0)
    for classes in ("all", [2], None):
        copc = read_las(str(COPC), window=window, classes=classes)
        las = read_las(str(DATA / "simple.las"), window=window, classes=classes)
        assert 0 < len(copc.xyz) < 1065
        # the same points (the COPC file stores them in octree order)
        assert np.array_equal(np.unique(copc.xyz, axis=0), np.unique(las.xyz, axis=0))
        assert copc.n_filtered == las.n_filtered
    # a window that meets no octree node's points: none decompressed, none returned
    assert len(read_las(str(COPC), window=(0.0, 0.0, 1.0, 1.0)).xyz) == 0


def test_tiles_of_a_copc_file_equal_the_one_run(tmp_path):
    plan, batch, out, full = _tiles(tmp_path, [str(COPC)], res=10, tile_size=1500, buffer=5000)
    assert batch.named("failed") == [] and batch.uncertified == [] and len(plan.tiles) > 4
    assert_same_dem(full[0], written(out / "dem_*.tif"))
    assert assert_same_triangles(full[1], written(out / "tin_*.shp")) == 2114
    # the COPC file is read once into the store, like any LAZ file, in its file order
    assert batch.store["points"] == 1065 and _bins_left(out) == []


def test_a_tile_leaves_no_garbage_cycles_to_the_next(tmp_path):
    # a tile's TIN and rasters sat in reference cycles after run_tile: a worker's memory grew
    # with each tile until the cyclic collector ran (2.3 GB for tiles of 1.1 GB)
    import gc

    from tinbuild.collection import run_tile, stored

    xyz = fringe_points(np.random.default_rng(4), 200, 100, 3000)
    inputs = [write_las(tmp_path / "a.las", xyz)]
    job = tinbuild.Job(inputs=inputs, outputs=[tmp_path / "d_{tile}.tif"], res=0.5,
                       overwrite=True)  # fmt: skip
    with stored(plan_tiles(job, tile_size=100)) as (plan, _):
        run_tile(plan.tiles[0])  # the first run's imports and kernel loads leave garbage once
        gc.collect()
        gc.disable()
        try:
            s = run_tile(plan.tiles[0])
            left = gc.collect()
        finally:
            gc.enable()
    assert s["status"] == "done" and s["triangles"] > 1000
    assert left < 100, f"{left} objects in cycles left by the tile"


def test_small_tiles_leave_no_cycles_without_a_full_collection(tmp_path, monkeypatch):
    # run_tile's full gc.collect() cost 72 ms a tile among numba's objects (7 of the 13 s of 100
    # tiny files with --each) to free one cycle: the run's plan held the warn lambda, which held
    # the run's state. The cycle is gone; small tiles (a retry with a larger buffer included) are
    # freed by reference counting, and no full collection runs after them.
    import gc

    from tinbuild.collection import stored
    from tinbuild.collection import tile as tiles

    rng = np.random.default_rng(7)
    inputs = []
    for i in range(4):  # four files side by side, 155 points each (bench_startup's batch)
        x, y = 1000.0 * i + rng.uniform(0, 1000, 155), rng.uniform(0, 1000, 155)
        inputs.append(tmp_path / f"t{i}.csv")
        np.savetxt(inputs[-1], np.column_stack([x, y, np.sin(x / 90) * np.cos(y / 70)]),
                   delimiter=",", header="x,y,z", comments="")  # fmt: skip
    job = tinbuild.Job(inputs=inputs, outputs=[tmp_path / "d_{stem}.tif",
                       tmp_path / "t_{stem}.shp"], res=40, overwrite=True)  # fmt: skip
    monkeypatch.setattr(tiles, "AUTO_SPACINGS", 0.01)  # a first window too small: retries
    with stored(plan_tiles(job, each=True)) as (plan, _):
        tiles.run_tile(plan.tiles[0])  # the first run's imports and kernel loads: garbage once
        calls = []
        collect = gc.collect
        monkeypatch.setattr(gc, "collect", lambda *a: calls.append(a) or collect(*a))
        collect()
        gc.disable()
        try:
            summaries = [tiles.run_tile(t) for t in plan.tiles]
            left = collect()
        finally:
            gc.enable()
    assert [s["status"] for s in summaries] == ["done"] * 4
    assert max(s["attempts"] for s in summaries) >= 2 and all(s["triangles"] for s in summaries)
    assert max(s["points"] for s in summaries) < tiles.GC_POINTS
    assert calls == []
    assert left == 0, f"{left} objects in cycles left by {len(summaries)} tiles"


def test_a_killed_batch_leaves_no_bins_behind_the_next_batch(tmp_path):
    # SIGKILL runs no finally: the bins folder of a killed batch stayed next to the outputs
    import subprocess
    import sys

    from tinbuild.collection import bins

    host = bins.host_tag()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    stale = tmp_path / f".tinbuild-bins-{host}-{int(dead.stdout)}-abc123"
    mine = tmp_path / f".tinbuild-bins-{host}-{os.getpid()}-def456"
    other_host = tmp_path / f".tinbuild-bins-{host}x-{int(dead.stdout)}-ghi789"
    for folder in (stale, mine, other_host):
        folder.mkdir()
        (folder / "000000.000000.xyz").write_bytes(b"\0" * 24)
    made = bins._folder(str(tmp_path / "dem.tif"))
    assert not stale.exists()
    assert mine.exists() and other_host.exists()  # a running batch's, another host's
    assert os.path.basename(made).startswith(f".tinbuild-bins-{host}-{os.getpid()}-")
