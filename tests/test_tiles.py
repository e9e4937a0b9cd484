"""Tiles (issue 12): a Job's core and window, the certificate, and batches that equal one big run
(bit-identical DEM cells, every triangle exactly once), in this process and in workers."""

from __future__ import annotations

import logging
import shutil

import laspy
import numpy as np
import pytest

import tinbuild
from tiles_support import (
    DATA,
    assert_same_dem,
    assert_same_triangles,
    boxes,
    files_of,
    fringe_points,
    mosaic,
    split_las,
    triangles_of,
    write_las,
    written,
)
from tinbuild.collection import plan_tiles, run_tiles
from tinbuild.errors import DegenerateInputError, InputError, ParameterError
from tinbuild.grid import GridSpec, core_window
from tinbuild.io.read.readers import read_points
from tinbuild.ownership import owned_triangles

# --- a Job's core and window ---------------------------------------------------------------


@pytest.mark.parametrize(
    "fields, param, words",
    [
        ({"core": (0, 0, 1)}, "core", "four values"),
        ({"core": (0, 0, 0, 1)}, "core", "left < right"),
        ({"window": "abcd"}, "window", "not a number"),
        ({"core": (0, 0, 10, 10), "window": (1, 0, 10, 10)}, "window", "must contain"),
        ({"threads": 3}, "threads", "1, 2 or None"),
    ],
)
def test_job_core_window_threads_are_checked(fields, param, words):
    with pytest.raises(ParameterError, match=words) as err:
        tinbuild.Job(inputs=["a.csv"], outputs=["b.tif"], **fields)
    assert err.value.param == param


def test_job_normalises_core_and_window():
    job = tinbuild.Job(inputs=["a.csv"], outputs=["b.tif"], core=[0, 1, 2, 3], window=(-1, 0, 3, 4))
    assert job.core == (0.0, 1.0, 2.0, 3.0) and job.window == (-1.0, 0.0, 3.0, 4.0)


@pytest.fixture(scope="module")
def simple_parts(tmp_path_factory):
    """sample_data/simple.las (1065 real lidar points) cut into 2 x 2 LAS files."""
    return split_las(DATA / "simple.las", tmp_path_factory.mktemp("simple"), 2, 2)


def test_window_reads_the_points_inside_in_chunks(simple_parts, monkeypatch):
    from tinbuild.io.read import lidar

    full = read_points(simple_parts)
    window = (636500.0, 849500.0, 638000.0, 852000.0)
    x, y = full.xyz[:, 0], full.xyz[:, 1]
    inside = (x >= window[0]) & (x <= window[2]) & (y >= window[1]) & (y <= window[3])
    monkeypatch.setattr(lidar, "CHUNK_POINTS", 37)  # many chunks per file
    got = read_points(simple_parts, window=window)
    assert 0 < inside.sum() < len(x)
    assert np.array_equal(got.xyz, full.xyz[inside])
    # the class filter inside a window: only class 2 among the points inside
    cls = np.concatenate([np.asarray(laspy.read(p).classification) for p in simple_parts])
    ground = read_points(simple_parts, window=window, classes=[2])
    assert np.array_equal(ground.xyz, full.xyz[inside & (cls == 2)])
    assert ground.n_filtered == int((inside & (cls != 2)).sum())


def test_las_file_outside_the_window_is_not_read(tmp_path, simple_parts):
    # its points are cut short: reading them fails, but a window away from it never reads them
    broken = tmp_path / "broken.las"
    data = open(simple_parts[0], "rb").read()
    broken.write_bytes(data[: len(data) - 5000])
    with laspy.open(broken) as r:
        x0, y0, x1, y1 = r.header.mins[0], r.header.mins[1], r.header.maxs[0], r.header.maxs[1]
    away = (x1 + 10, y0, x1 + 3000, y1)
    cloud = read_points([broken, simple_parts[1]], window=away)
    assert len(cloud.xyz) > 0 and cloud.xyz[:, 0].min() > x1
    with pytest.raises(InputError, match="broken.las: truncated LAS file: the header declares"):
        read_points([broken], window=(x0, y0, x1, y1))


def test_core_window_is_half_open():
    grid = GridSpec.from_options(res=1.0, bounds=(0, 0, 10, 10))
    # centres at 0.5, 1.5, ...: a core edge on a centre takes it on the left and bottom only
    win = core_window(grid, (2.5, 3.5, 5.5, 6.5))
    assert (win.col_off, win.width) == (2, 3)  # centres 2.5 3.5 4.5
    assert (win.row_off, win.height) == (4, 3)  # centres y 5.5 4.5 3.5 (rows 4, 5, 6)
    assert core_window(grid, (2.6, 3.6, 3.4, 4.4)) is None
    assert core_window(grid, (5, 5, 20, 20), bounds=(0, 0, 8, 8)).width == 3  # 5.5 6.5 7.5


def test_cores_of_a_tiling_own_every_triangle_once(rng):
    xyz = np.column_stack([rng.uniform(0, 90, 2000), rng.uniform(0, 60, 2000), rng.random(2000)])
    tin = tinbuild.triangulate(xyz)
    count = np.zeros(len(tin.triangles), dtype=int)
    rolled = np.roll(tin.triangles, 1, axis=1)[::-1]
    for x in range(0, 90, 30):
        for y in range(0, 60, 20):
            core = (x, y, x + 30, y + 20)
            mine = owned_triangles(tin.points, tin.triangles, core)
            count += mine
            # the rule does not depend on the table's order or first vertex
            assert np.array_equal(owned_triangles(tin.points, rolled, core), mine[::-1])
    assert (count == 1).all()


def test_core_dem_is_bit_identical_to_the_whole_grid(tmp_path, rng):
    xyz = np.column_stack([rng.uniform(0, 100, 3000) + 612_000.3, rng.uniform(0, 80, 3000) + 5.7e6,
                           rng.normal(300, 20, 3000)])  # fmt: skip
    bounds = (612_000.0, 5.7e6, 612_100.0, 5.7e6 + 80)
    full = tinbuild.run(tinbuild.Job(points=xyz, outputs=[tmp_path / "full.tif"], res=0.37,
                                     bounds=bounds))  # fmt: skip
    core = (612_030.0, 5.7e6 + 20, 612_060.0, 5.7e6 + 50)
    window = (612_000.0, 5.7e6, 612_090.0, 5.7e6 + 80)
    tile = tinbuild.run(tinbuild.Job(points=xyz, outputs=[tmp_path / "tile.tif"], res=0.37,
                                     bounds=bounds, core=core, window=window))  # fmt: skip
    assert len(tile.cloud.xyz) < len(xyz) and tile.cloud.n_outside_window > 0
    big, got, count, _ = mosaic(tmp_path / "full.tif", [tmp_path / "tile.tif"])
    inside = count == 1
    assert inside.sum() == tile.grid.n_cells < full.grid.n_cells
    assert got[inside].astype(np.float32).tobytes() == big[inside].tobytes()


def test_core_with_no_cell_centre_is_an_error(tmp_path, rng):
    xyz = np.column_stack([rng.uniform(0, 10, 50), rng.uniform(0, 10, 50), rng.random(50)])
    job = tinbuild.Job(points=xyz, outputs=[tmp_path / "t.tif"], res=1, bounds=(0, 0, 10, 10),
                       core=(2.6, 2.6, 3.4, 3.4))  # fmt: skip
    with pytest.raises(InputError, match="holds no cell centre") as err:
        tinbuild.run(job)
    assert err.value.param == "core" and not (tmp_path / "t.tif").exists()


# --- batches against one run ---------------------------------------------------------------


def _one_run(folder, inputs, plan, **options):
    """The one-TIN run of the whole collection on the batch's grid."""
    outputs = [folder / "full.tif", folder / "full.shp"]
    tinbuild.run(tinbuild.Job(inputs=inputs, outputs=outputs, bounds=plan.grid_bounds,
                              overwrite=True, **options))  # fmt: skip
    return outputs


@pytest.fixture(scope="module")
def fringe(tmp_path_factory):
    """300 x 200 m: 2500 random points and points every 5 m along the sides, in 6 files."""
    folder = tmp_path_factory.mktemp("fringe")
    xyz = fringe_points(np.random.default_rng(12), 300, 200, 2500)
    return folder, files_of(xyz, folder, boxes([0, 100, 200, 300], [0, 100, 200]))


def _batch(folder, inputs, jobs=1, res=0.7, max_edge=None, **kw):
    out = folder / "tiles"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    job = tinbuild.Job(inputs=inputs, outputs=[out / "dem_{tile}.tif", out / "tin_{tile}.shp"],
                       res=res, tap=True, max_edge=max_edge)  # fmt: skip
    plan = plan_tiles(job, **kw)
    return plan, run_tiles(plan, jobs=jobs), out


def test_tiles_equal_one_run_on_a_synthetic_collection(fringe):
    folder, inputs = fringe
    plan, batch, out = _batch(folder, inputs, tile_size=50)
    # x 0..300 and y 0..200 in 50 m tiles: a last column and row hold the far sides' points
    assert plan.total == 7 * 5 and len(plan.tiles) + len(plan.empty) == 35
    assert batch.named("failed") == [] and batch.uncertified == []
    full = _one_run(folder, inputs, plan, res=0.7)
    cells = assert_same_dem(full[0], written(out / "dem_*.tif"))
    triangles = assert_same_triangles(full[1], written(out / "tin_*.shp"))
    assert cells > 100_000 and triangles > 5000
    # the tiles of the far sides own few cells and no triangle: those write their DEM only;
    # a tile that owns nothing writes nothing
    done, empty = batch.named("done"), batch.named("empty") + plan.empty
    assert len(done) + len(empty) == 35 and empty
    assert set(written(out / "dem_*.tif")) == {str(out / f"dem_{t}.tif") for t in done}
    assert not any((out / f"tin_{t}.shp").exists() or (out / f"dem_{t}.tif").exists()
                   for t in empty)  # fmt: skip
    assert batch.line().startswith(f"tiles: {len(done)} of 35 written, {len(empty)} empty")


def test_max_edge_tiles_equal_one_run(fringe):
    """--max-edge L drops each long-edged triangle on its own: tiles give the one run's holes."""
    folder, inputs = fringe
    plan, batch, out = _batch(folder, inputs, tile_size=100, max_edge=6.0)
    assert batch.named("failed") == [] and batch.uncertified == []
    full = _one_run(folder, inputs, plan, res=0.7, max_edge=6.0)
    cells = assert_same_dem(full[0], written(out / "dem_*.tif"))
    triangles = assert_same_triangles(full[1], written(out / "tin_*.shp"))
    assert cells > 10_000 and triangles > 1000
    check = tinbuild.run(tinbuild.Job(inputs=inputs, outputs=[folder / "check.gpkg"],
                                      max_edge=6.0, overwrite=True))  # fmt: skip
    assert check.trim_report.removed_max_edge > 100  # the rule did drop triangles


@pytest.fixture(scope="module")
def lake(tmp_path_factory):
    """250 x 150 m around a lake of 70 x 70 m, 1500 points and a fringe, in 2 files."""
    folder = tmp_path_factory.mktemp("lake")
    xyz = fringe_points(np.random.default_rng(5), 250, 150, 1500, holes=[(90, 40, 160, 110)])
    return folder, files_of(xyz, folder, boxes([0, 125, 250], [0, 150]))


def test_buffer_zero_is_reported_not_hidden(tmp_path, caplog):
    # a fixed buffer is one triangulation: across a lake of 120 m, the cells a buffer of 0
    # loads cannot hold the far shore, and the certificate says so
    xyz = fringe_points(np.random.default_rng(7), 200, 200, 5000, holes=[(40, 40, 160, 160)])
    folder, inputs = tmp_path, files_of(xyz, tmp_path, boxes([0, 200], [0, 200]))
    with caplog.at_level(logging.WARNING, logger="tinbuild"):
        plan, batch, out = _batch(folder, inputs, tile_size=40, buffer=0)
    full = _one_run(folder, inputs, plan, res=0.7)
    unc = set(batch.uncertified)
    assert unc and f"({len(unc)} not: " in batch.line()
    assert any("is not certified with a buffer of 0" in r.getMessage() for r in caplog.records)
    # each tile that differs from the one run in its core is among the uncertified ones
    everything = triangles_of(full[1])
    differ = set()
    for s in batch.summaries:
        x0, y0, x1, y1 = s["core"]
        own = {t for t in everything if x0 <= (t[0][0] + t[1][0] + t[2][0]) / 3 < x1
               and y0 <= (t[0][1] + t[1][1] + t[2][1]) / 3 < y1}  # fmt: skip
        tin = out / f"tin_{s['tile']}.shp"
        if set(triangles_of(tin) if tin.exists() else []) != own:
            differ.add(s["tile"])
    assert differ and differ <= unc


def _dem_values(paths) -> dict:
    import rasterio

    out = {}
    for p in paths:
        with rasterio.open(p) as f:
            out[p] = f.read(1).tobytes()
    return out


def test_jobs_2_equal_jobs_1(fringe):
    folder, inputs = fringe
    plan, one, out = _batch(folder, inputs, tile_size=100)
    dems = _dem_values(written(out / "dem_*.tif"))
    tins = {p: sorted(triangles_of(p)) for p in written(out / "tin_*.shp")}
    plan, two, out = _batch(folder, inputs, tile_size=100, jobs=2)
    assert [(s["tile"], s["status"], s["buffer"], s["certified"]) for s in two.summaries] == [
        (s["tile"], s["status"], s["buffer"], s["certified"]) for s in one.summaries
    ]
    assert len(dems) == len(one.named("done")) > 4
    assert _dem_values(written(out / "dem_*.tif")) == dems
    assert {p: sorted(triangles_of(p)) for p in written(out / "tin_*.shp")} == tins


def _certified_tiles_match(batch, full_dem, out):
    """Each certified tile's DEM equals the one run's cells in its core (uncertified tiles may
    differ: they are named in the summary)."""
    checked = 0
    for s in batch.summaries:
        if s["status"] == "done" and s["certified"]:
            dem = next(p for p in s["outputs"] if p.endswith(".tif"))
            big, got, count, _ = mosaic(full_dem, [dem])
            mine = count == 1
            assert got[mine].astype(big.dtype).tobytes() == big[mine].tobytes(), s["tile"]
            checked += 1
    return checked


def test_real_lidar_split_into_files(simple_parts, tmp_path):
    # a buffer that reaches the whole collection: every tile certified, all equal
    plan, batch, out = _batch(tmp_path, simple_parts, res=10, tile_size=1500, buffer=5000)
    assert plan.total == 3 * 5 and batch.uncertified == [] and batch.named("failed") == []
    full = _one_run(tmp_path, simple_parts, plan, res=10)
    assert_same_dem(full[0], written(out / "dem_*.tif"))
    assert assert_same_triangles(full[1], written(out / "tin_*.shp")) == 2114
    # buffer auto: sparse points (120 m apart) and long hull edges along a ragged outline.
    # The index names the points the border tiles' circles and hull edges need (they were
    # uncertified with a buffer capped at the tile size): every tile is certified and equal
    plan, batch, out = _batch(tmp_path, simple_parts, res=10, tile_size=1500)
    assert batch.uncertified == [] and f"{batch.certified} of 15 certified" in batch.line()
    assert_same_dem(full[0], written(out / "dem_*.tif"))
    assert assert_same_triangles(full[1], written(out / "tin_*.shp")) == 2114
    assert min(s["buffer"] for s in batch.summaries) > 0


def test_a_tile_whose_points_are_all_in_its_buffer(lake):
    # a lake: the tile 412100_5612050 has no point in its core, the TIN spans it
    folder, inputs = lake
    plan, batch, out = _batch(folder, inputs, tile_size=50)
    lake_tile = next(s for s in batch.summaries if s["tile"] == "412100_5612050")
    assert lake_tile["points_in_core"] == 0 and lake_tile["points"] > 0
    assert lake_tile["status"] == "done" and lake_tile["certified"]
    full = _one_run(folder, inputs, plan, res=0.7)
    # its neighbours have triangles across the lake, whose circles reached beyond a buffer of
    # the tile size: the index tells them the far shore; every tile is certified and equal
    assert batch.uncertified == []
    assert_same_dem(full[0], written(out / "dem_*.tif"))
    assert_same_triangles(full[1], written(out / "tin_*.shp"))
    # one triangulation a tile: the first cells hold the lake's shores
    assert max(s["attempts"] for s in batch.summaries) == 1


def test_tiles_with_no_points_write_nothing(tmp_path):
    # an L: two files, no point in the top right. Tiles beyond the collection's hull are
    # empty without a run; the one run has long triangles across the notch, whose tiles load
    # the far side of the notch that the index names: every tile certified and equal
    xyz = fringe_points(np.random.default_rng(6), 200, 200, 2000)
    inputs = files_of(xyz, tmp_path, boxes([0, 200], [0, 100]) + boxes([0, 100], [100, 200]))
    plan, batch, out = _batch(tmp_path, inputs, tile_size=40)
    assert "412160_5612160" in batch.plan.empty and not (out / "dem_412160_5612160.tif").exists()
    notch = next(s for s in batch.summaries if s["tile"] == "412120_5612160")
    assert notch["points"] > 0 and notch["points_in_core"] == 0  # its points: elsewhere
    assert notch["certified"] and notch["status"] == "done"  # the triangles across the notch
    assert batch.uncertified == []
    full = _one_run(tmp_path, inputs, plan, res=0.7)
    assert_same_dem(full[0], written(out / "dem_*.tif"))
    assert_same_triangles(full[1], written(out / "tin_*.shp"))
    # tiles wholly outside the collection's hull write nothing and are not run
    assert not any((out / f"dem_{t}.tif").exists() for t in batch.plan.empty)
    assert not {s["tile"] for s in batch.summaries} & set(batch.plan.empty)


def test_overlapping_files(tmp_path, simple_parts):
    # files that overlap by 300 m: each point is in one or two files (merged as duplicates)
    parts = split_las(DATA / "simple.las", tmp_path, 2, 2, overlap=300)
    assert sum(len(laspy.read(p).points) for p in parts) > 1065
    plan, batch, out = _batch(tmp_path, parts, res=10, tile_size=1500, buffer=5000)
    full = _one_run(tmp_path, parts, plan, res=10)
    assert_same_dem(full[0], written(out / "dem_*.tif"))
    assert assert_same_triangles(full[1], written(out / "tin_*.shp")) == 2114
    # one tile per file: the cores overlap, said before the work; the tiles are still right
    plan, batch, out = _batch(tmp_path, parts, res=10, each=True, buffer=5000)
    assert any("extents (the tiles' cores) overlap" in w for w in plan.warnings)
    assert [s["tile"] for s in batch.summaries] == ["part_0_0", "part_1_0", "part_0_1", "part_1_1"]
    assert _certified_tiles_match(batch, full[0], out) == 4


def test_a_collection_whose_tiles_hold_3_points(tmp_path):
    # 3 points a tile: most tiles own no triangle (writing their DEM cells only) or nothing
    rng = np.random.default_rng(8)
    xyz = np.concatenate([rng.uniform([x, y], [x + 20, y + 20], (3, 2)) + [412_000, 5_612_000]
                          for x in range(0, 80, 20) for y in range(0, 60, 20)])  # fmt: skip
    xyz = np.column_stack([np.round(xyz, 3), np.round(rng.uniform(0, 5, len(xyz)), 3)])
    inputs = [write_las(tmp_path / "sparse.las", xyz)]
    plan, batch, out = _batch(tmp_path, inputs, res=0.5, tile_size=20, buffer=200)
    assert batch.named("failed") == [] and batch.uncertified == []
    full = _one_run(tmp_path, inputs, plan, res=0.5)
    assert_same_dem(full[0], written(out / "dem_*.tif"))
    assert_same_triangles(full[1], written(out / "tin_*.shp"))
    assert max(s["points_in_core"] for s in batch.summaries) <= 3


def test_a_failed_tile_does_not_lose_the_others(tmp_path, simple_parts):
    # a file whose points are cut short: the tiles that read it fail, the others are written
    broken = tmp_path / "broken.las"
    data = open(simple_parts[3], "rb").read()
    broken.write_bytes(data[: len(data) - 3000])
    inputs = [*simple_parts[:3], str(broken)]
    plan, batch, out = _batch(tmp_path, inputs, res=10, tile_size=1500, buffer=0)
    failed = batch.named("failed")
    assert 0 < len(failed) < len(plan.tiles)
    for s in batch.summaries:
        dem = out / f"dem_{s['tile']}.tif"
        assert dem.exists() == (s["status"] == "done")
        if s["status"] == "failed":
            assert "broken.las: truncated LAS file" in s["error"]
    assert f"{len(failed)} failed ({failed[0]}" in batch.line()


@pytest.mark.parametrize(
    "options, param, words",
    [
        ({"inputs": ["-"]}, "inputs", "standard input .-. cannot be cut into tiles"),
        ({"res": None}, "res", "tiled DEMs need"),
    ],
)
def test_what_tiles_cannot_do_is_refused_before_any_work(simple_parts, tmp_path, options,
                                                         param, words):  # fmt: skip
    values = {"inputs": simple_parts, "outputs": [tmp_path / "d_{tile}.tif"], "res": 10, **options}
    with pytest.raises(ParameterError, match=words) as err:
        plan_tiles(tinbuild.Job(**values), tile_size=1000)
    assert err.value.param == param and list(tmp_path.iterdir()) == []


def test_output_patterns(simple_parts, tmp_path):
    job = tinbuild.Job(inputs=simple_parts, outputs=[tmp_path / "a.tif"], res=10)
    with pytest.raises(ParameterError, match="would both write .*a.tif: put {tile}") as err:
        plan_tiles(job, tile_size=2000)
    assert err.value.param == "outputs"
    job = job.replace(outputs=[tmp_path / "{nope}.tif"])
    with pytest.raises(ParameterError, match="'nope' is not a tile field"):
        plan_tiles(job, tile_size=2000)
    job = job.replace(outputs=[tmp_path / "r{row}c{col}_{x}_{y}.tif", tmp_path / "{stem}.shp"])
    plan = plan_tiles(job, each=True)
    names = [[p.rsplit("/", 1)[1] for p in t.job.outputs] for t in plan.tiles]
    # {col} and {row} with each: the ranks of the files' left edges from the west, top edges
    # from the north
    headers = [laspy.open(p).header for p in simple_parts]
    lefts = sorted({h.mins[0] for h in headers})
    tops = sorted({h.maxs[1] for h in headers}, reverse=True)
    for h, n in zip(headers, names, strict=True):
        row, col = tops.index(h.maxs[1]), lefts.index(h.mins[0])
        x, y = (f"{v:.6f}".rstrip("0").rstrip(".") for v in h.mins[:2])  # 6 decimals at most
        assert n[0] == f"r{row}c{col}_{x}_{y}.tif"
    assert [n[1] for n in names] == ["part_0_0.shp", "part_1_0.shp", "part_0_1.shp", "part_1_1.shp"]
    with pytest.raises(ParameterError, match="not both"):
        plan_tiles(job, each=True, tile_size=100)
    line = write_las(tmp_path / "line.las", np.array([[0.0, 5, 0], [1, 5, 1], [2, 5, 2]]))
    with pytest.raises(DegenerateInputError, match="the inputs cover no area"):
        plan_tiles(job.replace(inputs=[line], outputs=[tmp_path / "{tile}.tif"]), tile_size=1)


# --- the command ---------------------------------------------------------------------------


def test_command_tile_size_equals_the_one_run(cli, simple_parts, tmp_path):
    (tmp_path / "dem").mkdir()
    r = cli.run(*simple_parts, "--tile-size", 1500, "--buffer", 5000, "-o", "dem/{tile}.tif",
                "-o", "tin_{col}_{row}.shp", "--res", 10, "--tap", "-v", cwd=tmp_path)  # fmt: skip
    assert r.stdout == ""
    assert "tile 1/14 " in r.stderr and "tile 14/14 " in r.stderr
    # one tile lies outside the collection's hull (the index knows it): empty, not run
    assert "1 tile(s) outside the collection's hull: empty, not run" in r.stderr
    assert "tiles: 14 of 15 written, 1 empty (nothing written), 0 failed; 15 of 15 certified" in (
        r.stderr
    )
    cli.run(*simple_parts, "-o", "full.tif", "-o", "full.shp", "--res", 10, "--tap", cwd=tmp_path)
    assert_same_dem(tmp_path / "full.tif", written(tmp_path / "dem" / "*.tif"))
    assert_same_triangles(tmp_path / "full.shp", written(tmp_path / "tin_*_*.shp"))
    assert (tmp_path / "dem" / "634500_847500.tif").exists()
    tins = {p.name for p in tmp_path.glob("tin_*_*.shp")}
    assert tins and tins <= {f"tin_{c}_{r}.shp" for c in range(3) for r in range(5)}


def test_command_each_in_two_workers(cli, simple_parts, tmp_path):
    r = cli.run(*simple_parts, "--each", "-j", 2, "-o", "{stem}.tif", "--res", 10, "--tap",
                cwd=tmp_path)  # fmt: skip
    assert sorted(p.name for p in tmp_path.glob("*.tif")) == [
        "part_0_0.tif", "part_0_1.tif", "part_1_0.tif", "part_1_1.tif"]  # fmt: skip
    assert "Warning: the input files' extents (the tiles' cores) leave gaps" in r.stderr
    assert "--tile-size cuts cores that cover it exactly once" in r.stderr
    assert "tiles: 4 of 4 written" in r.stderr


@pytest.mark.parametrize(
    "args, option, words",
    [
        (["--buffer", "3"], "--buffer", "--buffer applies to tiles"),
        (["-j", "2"], "'-j' / '--jobs'", "--jobs applies to tiles"),
        (["--tile-size", "100", "--each"], "--tile-size", "not both"),
        (["--each", "--buffer", "-1"], "--buffer", "must be >= 0"),
        (["--each", "-o", "more.tif"], "'-o' / '--output'", "would both write"),
    ],
)
def test_command_tile_options_usage_errors(cli, simple_parts, tmp_path, args, option, words):
    r = cli.run(*simple_parts, "-o", "d.tif", "--res", 10, *args, code=2, cwd=tmp_path)
    assert f"Invalid value for {option}" in r.stderr or f"'{option}'" in r.stderr
    assert words in r.stderr and list(tmp_path.iterdir()) == []


def test_command_failed_tiles_exit_1_and_are_named(cli, simple_parts, tmp_path):
    broken = tmp_path / "broken.las"
    data = open(simple_parts[3], "rb").read()
    broken.write_bytes(data[: len(data) - 3000])
    r = cli.run(*simple_parts[:3], broken, "--tile-size", 1500, "--buffer", 0,
                "-o", "d_{tile}.tif", "--res", 10, code=1, cwd=tmp_path)  # fmt: skip
    line = next(x for x in r.stderr.splitlines() if "tile(s) failed" in x)
    names = line.split("failed (")[1].split(")")[0].split(", ")
    assert line.startswith(f"Error: {len(names)} of 15 tile(s) failed") and names
    assert "the other tiles are written" in line
    for name in names:
        assert f"Error: tile {name} failed: " in r.stderr and "broken.las" in r.stderr
        assert not (tmp_path / f"d_{name}.tif").exists()
    done = int(r.stderr.split("tiles: ")[1].split(" of 15 written")[0])
    assert len(list(tmp_path.glob("d_*.tif"))) == done > 0


def test_command_buffer_0_is_a_buffer_of_0_not_auto(cli, simple_parts, tmp_path):
    # --buffer 0 was taken for "not given": the tiles grew their buffers as with auto
    r = cli.run(*simple_parts, "--tile-size", 1500, "--buffer", 0, "-o", "d_{tile}.tif",
                "--res", 10, "-v", cwd=tmp_path)  # fmt: skip
    assert "not certified with a buffer of 0 (" in r.stderr
    assert "buffer 1500" not in r.stderr and "written" in r.stderr
    assert (
        max(
            int(x.split(" attempt")[0].rsplit(" ", 1)[1])
            for x in r.stderr.splitlines()
            if " attempt(s)" in x
        )
        == 1
    )  # a fixed buffer: one triangulation a tile


def test_cocircular_points_do_not_keep_tiles_from_equalling_one_run(tmp_path):
    # points of a 1 m lattice: thousands of exactly cocircular quadruples, whose diagonals a
    # tile and the one run (two half sweeps from 20,000 points on) took differently
    rng = np.random.default_rng(9)
    g = np.stack(np.meshgrid(np.arange(201.0), np.arange(151.0)), axis=-1).reshape(-1, 2)
    border = (g[:, 0] % 200 == 0) | (g[:, 1] % 150 == 0)
    xy = g[border | (rng.random(len(g)) < 0.8)] + [412_000, 5_612_000]
    xyz = np.column_stack([xy, np.round(rng.uniform(0, 5, len(xy)), 3)])
    inputs = [write_las(tmp_path / "lattice.las", xyz)]
    plan, batch, out = _batch(tmp_path, inputs, tile_size=50)
    assert batch.uncertified == [] and batch.named("failed") == []
    full = _one_run(tmp_path, inputs, plan, res=0.7)
    assert_same_dem(full[0], written(out / "dem_*.tif"))
    assert_same_triangles(full[1], written(out / "tin_*.shp"))
    assert tinbuild.triangulate(xyz).stats.tie_flips > 0


def test_each_tile_still_refuses_to_overwrite_an_input(tmp_path):
    # the inputs are checked once for all the tiles (each tile re-checked every input: 10,000
    # paths for 100 files); a later tile whose output is one of the inputs is still refused
    from tinbuild.errors import OutputError

    rng = np.random.default_rng(3)
    inputs = []
    for i, name in enumerate(("a.xyz", "b.tif", "c.xyz")):  # b.tif holds x y z text
        xyz = np.column_stack([1000.0 * i + rng.uniform(0, 1000, 40), rng.uniform(0, 1000, 40),
                               rng.uniform(0, 9, 40)])  # fmt: skip
        np.savetxt(tmp_path / name, xyz, header="x y z", comments="")
        inputs.append(tmp_path / name)
    job = tinbuild.Job(inputs=inputs, outputs=[tmp_path / "{stem}.tif"], res=50,
                       input_format="csv")  # fmt: skip
    with pytest.raises(OutputError, match=r"b\.tif is also an input"):
        plan_tiles(job, each=True)
    assert (tmp_path / "b.tif").read_text().startswith("x y z")
    plan = plan_tiles(job.replace(outputs=[tmp_path / "dem_{stem}.tif"]), each=True)
    assert [t.name for t in plan.tiles] == ["a", "b", "c"]


def test_small_tiles_run_the_parallel_kernels_on_one_thread(tmp_path):
    # numba's parallel DEM kernels started their threads for every tile: 100 tiles of 155
    # points took 5.2-6.4 s of CPU with two threads, 2.9-3.4 with one
    from tinbuild import _jit
    from tinbuild.collection import tile as tiles

    rng = np.random.default_rng(5)
    xyz = np.column_stack([rng.uniform(0, 1000, 300), rng.uniform(0, 1000, 300),
                           rng.uniform(0, 9, 300)])  # fmt: skip
    np.savetxt(tmp_path / "a.csv", xyz, delimiter=",", header="x,y,z", comments="")
    job = tinbuild.Job(inputs=[tmp_path / "a.csv"], outputs=[tmp_path / "{tile}.tif"], res=10)
    plan = plan_tiles(job, tile_size=500)
    cells = tiles._core_cells(plan.tiles[0])
    assert cells == pytest.approx(2500)
    assert tiles._core_cells(_tin_only(plan.tiles[0], tmp_path)) == 0
    before = _jit.threads()
    with tiles._kernel_threads(300, cells):
        assert _jit.threads() == 1
    assert _jit.threads() == before
    with tiles._kernel_threads(tiles.ONE_THREAD_POINTS, cells):
        assert _jit.threads() == before
    with tiles._kernel_threads(300, tiles.ONE_THREAD_CELLS):
        assert _jit.threads() == before
    with pytest.raises(InputError), tiles._kernel_threads(300, cells):
        raise InputError("a tile that fails")
    assert _jit.threads() == before
    batch = run_tiles(plan)
    assert batch.named("done") and _jit.threads() == before


def _tin_only(tile, folder):
    """The tile writing a TIN only (no DEM cells to rasterise)."""
    import dataclasses

    return dataclasses.replace(tile, job=tile.job.replace(outputs=(str(folder / "t.shp"),),
                                                          res=None))  # fmt: skip


def test_corner_tiles_are_certified_in_one_attempt(tmp_path):
    """A collection whose sides hold points every metre: a corner tile loads the strips along
    both sides with its window, an L of points whose concave side the triangulation bridges
    with long slivers. Their bounding boxes spanned the core, so the certificate took them for
    the core's triangles and their huge circles made the tile load ~4x more cells with each of
    7 attempts (bench_tiles: 40 triangulations for 16 tiles, 4x the tile-seconds). A triangle
    now touches the core only if it meets it."""
    xyz = fringe_points(np.random.default_rng(3), 180, 180, 60_000, step=1.0)
    inputs = files_of(xyz, tmp_path, boxes([0, 90, 180], [0, 90, 180]))
    plan, batch, out = _batch(tmp_path, inputs, tile_size=60, res=1.0)
    assert batch.named("failed") == [] and batch.uncertified == []
    assert len(batch.summaries) >= 9 and {s["attempts"] for s in batch.summaries} == {1}
    full = _one_run(tmp_path, inputs, plan, res=1.0)
    assert assert_same_dem(full[0], written(out / "dem_*.tif")) > 30_000
    assert assert_same_triangles(full[1], written(out / "tin_*.shp")) > 100_000
