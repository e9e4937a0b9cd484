"""Every option of a single run works with tiles, and the tiles equal the single run (issue 21,
item 2): on real lidar cut into files, DEM cells bit for bit and TIN triangles exactly once."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

import tinbuild
from tiles_support import DATA, assert_same_dem, assert_same_triangles, cut_las, written
from tiles_support import triangle_attributes as attributes
from tinbuild.collection import plan_tiles, run_tiles


@pytest.fixture(scope="module")
def ahn(tmp_path_factory):
    """ahn_small.laz (TU Delft campus, EPSG:7415) cut into 20 m files."""
    folder = tmp_path_factory.mktemp("ahn")
    return folder, cut_las(DATA / "ahn_small.laz", folder, 20.0)


def _tiled_and_single(folder, inputs, options, tile_size=20.0, res=0.5, tin=".gpkg"):
    """The batch (DEM + TIN tiles) and the single run on its grid; the batch and the paths."""
    options = {"classes": (2,), **options}
    out = folder / "tiles"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    job = tinbuild.Job(inputs=inputs, outputs=[out / "d_{tile}.tif", out / f"t_{{tile}}{tin}"],
                       res=res, tap=True, **options)  # fmt: skip
    plan = plan_tiles(job, tile_size=tile_size)
    batch = run_tiles(plan)
    assert batch.named("failed") == [] and batch.uncertified == [], batch.line()
    full = [folder / "full.tif", folder / f"full{tin}"]
    one = tinbuild.run(job.replace(outputs=full, bounds=plan.grid_bounds, tap=False,
                                   overwrite=True))  # fmt: skip
    assert_same_dem(full[0], written(out / "d_*.tif"))
    assert_same_triangles(full[1], written(out / f"t_*{tin}"))
    return batch, one, full, out


def test_value_tiles_equal_the_single_run(ahn):
    # the intensity surface: the DEM's cells and the triangles' attributes are the value's
    folder, inputs = ahn
    batch, one, full, out = _tiled_and_single(folder, inputs, {"value": "intensity"})
    tiles = attributes(written(out / "t_*.gpkg"), "z_mean")
    assert tiles == attributes([full[1]], "z_mean")
    import rasterio

    with rasterio.open(written(out / "d_*.tif")[0]) as f:
        assert f.tags()["TINBUILD_VALUE"] == "intensity"
    assert batch.plan.tiles[0].store.columns == ("x", "y", "z", "value")


def test_to_crs_tiles_are_cut_in_the_target_crs_and_equal_the_single_run(ahn):
    # RD New + NAP to UTM 31N: the tiles' cores are multiples of 20 m of UTM
    folder, inputs = ahn
    batch, one, full, out = _tiled_and_single(folder, inputs, {"to_crs": "EPSG:32631"})
    assert one.cloud.crs.to_epsg() == 32631
    x0, y0, *_ = batch.plan.tiles[0].core
    assert x0 % 20 == 0 and y0 % 20 == 0 and 5e5 < x0 < 1e6  # UTM metres, not RD
    assert batch.plan.cover[0] <= one.tin.points[:, 0].min()


TRIMMING = [{"max_edge": "auto"}, {"concavity": "auto"}, {"concavity": 0.8},
            {"concavity": 3.0, "max_edge": 2.0}]  # fmt: skip


@pytest.mark.parametrize("options", TRIMMING)
def test_trimming_of_the_whole_collection_tiles_as_the_single_run(ahn, options):
    # auto: 5 x the median side of the one run's whole TIN, found by a first pass over the
    # collection; the concavity peel runs from the collection's hull inwards across tiles
    folder, inputs = ahn
    batch, one, full, out = _tiled_and_single(folder, inputs, options)
    report = one.trim_report
    removed = report.removed_concavity + report.removed_max_edge
    assert removed > 50  # the options did trim
    if "auto" in options.values():
        assert batch.pieces["auto_length"] == (report.max_edge or report.concavity)
        assert len(batch.first_pass) >= len(batch.plan.tiles)
    else:
        assert batch.first_pass == []


def test_preview_is_one_quick_look_of_the_whole_collection(ahn, tmp_path):
    folder, inputs = ahn
    out = tmp_path / "tiles"
    out.mkdir()
    job = tinbuild.Job(inputs=inputs, outputs=[out / "d_{tile}.tif"], res=0.5, tap=True,
                       classes=(2,), preview=tmp_path / "all.png")  # fmt: skip
    plan = plan_tiles(job, tile_size=20)
    batch = run_tiles(plan)
    assert batch.preview["path"] == str(tmp_path / "all.png")
    tinbuild.run(job.replace(outputs=[tmp_path / "one.tif"], bounds=plan.grid_bounds, tap=False,
                             preview=tmp_path / "one.png"))  # fmt: skip
    assert (tmp_path / "all.png").read_bytes() == (tmp_path / "one.png").read_bytes()
    assert not list(out.glob("*.png"))  # not one a tile


@pytest.mark.parametrize("duplicates", ["first", "mean"])
def test_tolerance_tiles_merge_as_the_single_run(tmp_path, duplicates):
    # points within 5 cm merge in the one run's order (the earliest kept point within the
    # tolerance leads), in chains that cross the tiles' cores: the tiles load whole chains and
    # keep the one run's order; every cell, triangle and count as the single run's
    import laspy

    from tiles_support import write_las

    las = laspy.read(DATA / "ahn_small.laz")
    g = np.asarray(las.classification) == 2
    xyz = np.column_stack([np.asarray(las.x)[g], np.asarray(las.y)[g], np.asarray(las.z)[g]])
    rng = np.random.default_rng(1)
    near = xyz[rng.random(len(xyz)) < 0.3] + np.append(rng.uniform(-0.03, 0.03, 2), 0.0)
    chain = xyz[rng.random(len(xyz)) < 0.1] + (0.04, 0.0, 0.0)
    points = np.concatenate([xyz, near, chain, chain + (0.04, 0.0, 0.0)])
    rng.shuffle(points)
    # a line of points 4 cm apart across every tile, in the order of x: each merges into the
    # one before it if that one is kept, so whether a point is kept depends on the parity of
    # its place from the line's start, however far (a tile that loaded only its window would
    # start the line at its window's edge and keep every other point of the wrong half)
    (x0, y0), (x1, y1) = xyz[:, :2].min(axis=0), xyz[:, :2].max(axis=0)
    xs = np.arange(np.ceil(x0), np.floor(x1), 0.04)
    line = np.column_stack([xs, np.full(len(xs), np.round((y0 + y1) / 2, 3)),
                            np.full(len(xs), np.median(xyz[:, 2]))])  # fmt: skip
    half = len(points) // 2
    inputs = [write_las(tmp_path / "a.las", points[:half]),
              write_las(tmp_path / "b.las", np.concatenate([points[half:], line]))]  # fmt: skip
    options = {"tolerance": 0.05, "duplicates": duplicates, "classes": None}
    batch, one, full, out = _tiled_and_single(tmp_path, inputs, options, tile_size=10,
                                              res=0.25, tin=".shp")  # fmt: skip
    assert one.tin.n_duplicates > 1000
    assert sum(s["duplicates"] for s in batch.summaries) == one.tin.n_duplicates
