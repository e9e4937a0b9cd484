"""A collection is one surface (issue 21): the tiles of real collections -- ragged outlines, a
building without ground returns, a river, bays -- equal one run over all their files everywhere,
at the collection's border too: every DEM cell bit for bit, every triangle exactly once, every
tile certified, about one triangulation a tile (the batch's index names what a tile needs)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

import tinbuild
from cli_support import run_cli
from tiles_support import (
    DATA,
    assert_same_dem,
    assert_same_triangles,
    cut_las,
    mosaic,
    written,
)
from tinbuild.collection import plan_tiles, run_tiles

#: file (and tile) size, DEM resolution and options of each real collection
CASES = {
    # TU Delft campus, AHN: ground and water; a building without a ground return in the middle
    "ahn_small": (10.0, 0.25, {"classes": (2, 9)}),
    # Autzen, Oregon (feet): the ground returns; the Willamette river in the north has few
    "autzen_trim": (200.0, 2.0, {"classes": (2,)}),
}


def _collection(tmp_path, name):
    size, res, options = CASES[name]
    inputs = cut_las(DATA / f"{name}.laz", tmp_path, size)
    assert len(inputs) > 10
    return inputs, size, res, options


def _one_run(folder, inputs, res, bounds, options):
    full = [folder / "full.tif", folder / "full.shp"]
    tinbuild.run(tinbuild.Job(inputs=inputs, outputs=full, res=res, bounds=bounds,
                              overwrite=True, **options))  # fmt: skip
    return full


@pytest.mark.parametrize("name", sorted(CASES))
def test_tiles_of_a_real_collection_equal_one_run_everywhere(tmp_path, name):
    # before the index (the certificate knew only the collection's bounding box): ahn_small
    # 23 of 25 tiles not certified, 134 cells and 15 triangles different; autzen_trim 18 of 24,
    # 4,694 cells and 33 triangles
    inputs, size, res, options = _collection(tmp_path, name)
    out = tmp_path / "tiles"
    out.mkdir()
    job = tinbuild.Job(inputs=inputs, outputs=[out / "dem_{tile}.tif", out / "tin_{tile}.shp"],
                       res=res, tap=True, **options)  # fmt: skip
    plan = plan_tiles(job, tile_size=size)
    batch = run_tiles(plan)
    assert batch.named("failed") == [] and batch.uncertified == []
    assert f"{plan.total} of {plan.total} certified" in batch.line()
    full = _one_run(tmp_path, inputs, res, plan.grid_bounds, options)
    cells = assert_same_dem(full[0], written(out / "dem_*.tif"))
    triangles = assert_same_triangles(full[1], written(out / "tin_*.shp"))
    assert cells > 20_000 and triangles > 30_000
    # one triangulation a tile where the index can tell (the first cells hold the far shores
    # of the empty ground and the collection's hull near the core)
    runs = [s["attempts"] for s in batch.summaries]
    assert sum(runs) <= 1.25 * len(runs), runs


def test_the_issues_command_on_real_files_with_two_workers_and_a_mosaic(tmp_path):
    # the issue's run: a real LAZ with a ragged outline cut into files, --tile-size, --buffer
    # auto, --classes 2,9, -j 2, --mosaic: the mosaic is the one run, cell for cell
    inputs, size, res, _ = _collection(tmp_path, "ahn_small")
    (tmp_path / "dem").mkdir()
    r = run_cli(*inputs, "--tile-size", size, "--buffer", "auto", "--classes", "2,9", "-j", 2,
                "-o", "dem/{tile}.tif", "--res", res, "--tap", "--mosaic", "m.vrt",
                cwd=tmp_path)  # fmt: skip
    line = next(x for x in r.stderr.splitlines() if x.startswith("tiles: "))
    total = int(line.split(" of ")[1].split()[0])
    assert f"; {total} of {total} certified;" in line and "0 failed" in line
    with __import__("rasterio").open(tmp_path / "m.vrt") as m:
        bounds = list(m.bounds)
    run_cli(*inputs, "--classes", "2,9", "-o", "full.tif", "--res", res, "--bounds", *bounds,
            cwd=tmp_path)  # fmt: skip
    big, got, count, nodata = mosaic(tmp_path / "full.tif", [tmp_path / "m.vrt"])
    assert got.astype(big.dtype).tobytes() == big.tobytes()  # nodata included: none missing
    assert (big != nodata).sum() > 20_000


def test_a_copc_survey_is_read_once_and_every_tile_is_certified(tmp_path):
    # the COPC case of the issue (24 of 25 tiles not certified, its CRS warning 47 times for
    # 25 tiles): its tiles equal the one run, and what is said of the input is said once
    copc = DATA / "simple_DERIVED.copc.laz"
    shutil.copy(copc, tmp_path / "survey.copc.laz")
    r = run_cli("survey.copc.laz", "--tile-size", 500, "-o", "d_{tile}.tif", "-o", "t_{tile}.shp",
                "--res", 10, "--tap", "--report", "r.json", cwd=tmp_path)  # fmt: skip
    assert r.stderr.count("Warning: survey.copc.laz: no CRS") == 1, r.stderr
    line = r.stderr.splitlines()[-1]
    total = int(line.split(" of ")[1].split()[0])
    assert f"; {total} of {total} certified;" in line
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["totals"]["certified"] == total and report["store"]["points"] == 1065
    bounds = report["grid"]["bounds"]
    run_cli("survey.copc.laz", "-o", "full.tif", "-o", "full.shp", "--res", 10, "--bounds",
            *bounds, cwd=tmp_path)  # fmt: skip
    assert_same_dem(tmp_path / "full.tif", written(tmp_path / "d_*.tif"))
    assert assert_same_triangles(tmp_path / "full.shp", written(tmp_path / "t_*.shp")) == 2114


def test_a_batch_says_its_inputs_warnings_once_and_counts_its_tiles(tmp_path):
    # degrees: the inputs' warning once for the batch (it came once per tile, and again per
    # attempt); the tiles' own warning (slope of a DEM in degrees) counted in the summary line
    # and listed with -v; the duplicates merged summed over the cores, said once, as one run
    rng = np.random.default_rng(2)
    xy = np.round(rng.uniform([5.0, 52.0], [5.02, 52.02], (3000, 2)), 6)
    xy = np.concatenate([xy, xy[:40]])  # 40 duplicates
    z = np.round(np.sin(xy[:, 0] * 900) + xy[:, 1], 3)
    for k in (0, 1):
        half = xy[:, 0] < 5.01 if k == 0 else xy[:, 0] >= 5.01
        np.savetxt(tmp_path / f"p{k}.csv", np.column_stack([xy[half], z[half]]), fmt="%.6f",
                   delimiter=",", header="x,y,z", comments="")  # fmt: skip
    args = ["p0.csv", "p1.csv", "--crs", "EPSG:4326", "--tile-size", 0.005, "-o", "d_{tile}.tif",
            "--res", 0.0005, "--tap", "--also", "slope"]  # fmt: skip
    r = run_cli(*args, cwd=tmp_path)
    assert r.stderr.count("the coordinates look like degrees") == 1, r.stderr
    line = r.stderr.splitlines()[-1]
    done = int(line.split("tiles: ")[1].split(" of ")[0])
    assert f"{done} warning(s) in {done} tile(s) (-v lists them)" in line
    assert "the DEM is in degrees" not in r.stderr  # counted, not said per tile
    one = run_cli("p0.csv", "p1.csv", "--crs", "EPSG:4326", "-o", "one.tif", "--res", 0.0005,
                  cwd=tmp_path)  # fmt: skip
    merged = [x for x in one.stderr.splitlines() if "merged" in x]
    assert merged == ["Warning: merged 40 duplicate point(s) (--duplicates first)"]
    assert r.stderr.count(merged[0]) == 1
    r = run_cli(*args, "--overwrite", "-v", cwd=tmp_path)
    listed = [x for x in r.stderr.splitlines() if ": warning: the DEM is in degrees" in x]
    assert len(listed) == done
