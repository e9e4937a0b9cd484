"""Simplification in blocks, and so in tiles (--z-tolerance with --tile-size, --each).

The blocks (tinbuild.blocks): block lines through the cell centres of every 64th column and
row, each line simplified alone, then each block alone; a tile simplifies the blocks meeting
its core and gets the one run's triangles there. Checked on a real DEM (pysheds_dem.tif, SRTM
int16, README_dem.md) and on the gully ASCII grid (nodata around the gully): the tiles against
the one run triangle for triangle and cell for cell, the guarantee exactly (rational
arithmetic) against every input point, and the refusals.
"""

import dataclasses
import json
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.windows import Window

import tinbuild
from test_simplify import exact_errors
from tiles_support import assert_same_triangles, mosaic, tiled_and_single, written
from tinbuild.blocks import BLOCK_CELLS, Lattice, block_range
from tinbuild.collection import plan_tiles, run_tiles
from tinbuild.collection.report import batch_report
from tinbuild.io.read.readers import read_points
from tinbuild.ownership import owned_triangles
from tinbuild.pipeline import raster_blocks
from tinbuild.simplification import simplify

DATA = Path(__file__).resolve().parent / "data"
PYSHEDS = str(DATA / "pysheds_dem.tif")
GULLY = str(DATA / "west_bijou_gully.asc")


def _crop(path: Path, col: int, row: int, width: int, height: int) -> str:
    with rasterio.open(PYSHEDS) as src:
        w = Window(col, row, width, height)
        data = src.read(1, window=w)
        profile = dict(src.profile, width=width, height=height, transform=src.window_transform(w))
    with rasterio.open(path, "w", **profile) as dst:
        dst.write(data, 1)
    return str(path)


@pytest.fixture(scope="module")
def crop(tmp_path_factory):
    """pysheds' 150 x 120 cells from (40, 60): 18,000 real SRTM cells, no nodata."""
    return _crop(tmp_path_factory.mktemp("crop") / "crop.tif", 40, 60, 150, 120)


def _cell(path):
    with rasterio.open(path) as src:
        return abs(src.transform.a)


def test_a_tiled_simplification_equals_the_one_run(crop, tmp_path):
    # tiles of 36 cells (not a multiple of the blocks'); DEM cells on the input's lattice,
    # so that cell centres lie on the block lines' edges
    res = _cell(crop)
    plan, batch, one, cells, triangles = tiled_and_single(
        tmp_path, [crop], {"z_tolerance": 2.0, "res": res}, 36 * res
    )
    assert len(plan.tiles) >= 9 and cells >= 17_000 and triangles > 1000
    s = one.simplified
    assert s.mode == "blocks" and s.rounds == 0 and s.kept < s.points_in // 3
    got = batch.simplify
    assert (got["points_in"], got["points_kept"]) == (s.points_in, s.kept)
    assert got["rms_error"] == pytest.approx(s.rms_error, rel=1e-9)
    assert got["max_error"] == s.max_error <= 2.0  # (the largest of the tiles' proved bounds)
    assert batch_report(batch)["simplify"]["points_kept"] == s.kept


def test_max_edge_auto_in_tiles_equals_the_one_run(crop, tmp_path):
    # the batch's first pass gives max_edge auto from the owned triangles of every tile
    res = _cell(crop)
    plan, batch, one, cells, triangles = tiled_and_single(
        tmp_path, [crop], {"z_tolerance": 2.0, "res": res, "max_edge": "auto"}, 36 * res
    )
    assert len(batch.first_pass) == len(plan.tiles)
    assert one.trim_report.max_edge_auto and one.trim_report.removed_max_edge > 0
    assert triangles == one.trim_report.kept


def test_each_input_file_as_a_tile_equals_the_one_run(tmp_path):
    # two files on one lattice sharing one column (no block line; its cells merged as
    # duplicates), so that their extents -- the cores -- meet: cores [x0, xs) and [xs, x1)
    halves = [
        _crop(tmp_path / "a.tif", 40, 60, 71, 100),
        _crop(tmp_path / "b.tif", 110, 60, 60, 100),
    ]
    out = tmp_path / "tiles"
    out.mkdir()
    job = tinbuild.Job(inputs=halves, outputs=[out / "d_{stem}.tif", out / "t_{stem}.gpkg"],
                       z_tolerance=1.0, res=1.7 * _cell(halves[0]), tap=True)  # fmt: skip
    plan = plan_tiles(job, each=True)
    batch = run_tiles(plan)
    assert batch.named("failed") == [] and batch.uncertified == [], batch.line()
    full = [tmp_path / "full.tif", tmp_path / "full.gpkg"]
    one = tinbuild.run(job.replace(outputs=full, bounds=plan.grid_bounds, tap=False))
    assert one.simplified.mode == "blocks" and one.simplified.duplicates_merged == 100
    assert assert_same_triangles(full[1], written(out / "t_*.gpkg")) > 500
    got = batch.simplify
    assert (got["points_in"], got["points_kept"]) == (one.simplified.points_in, one.simplified.kept)
    whole, got, count, nodata = mosaic(full[0], written(out / "d_*.tif"))
    covered = count == 1
    assert count.max() == 1 and covered.sum() > 4000
    assert got[covered].astype(whole.dtype).tobytes() == whole[covered].tobytes()
    # (the cells whose centres lie beyond the last column or row of centres: in no core)
    assert ((whole != nodata) & ~covered).sum() <= whole.shape[0] + whole.shape[1]


def test_blocks_meeting_a_box_are_computed_alone(crop):
    # the simplification of the points of the blocks meeting a box alone has the whole run's
    # triangles there (what a tile relies on), with a block size that makes many blocks
    xyz = read_points(crop).xyz
    job = tinbuild.Job(inputs=[crop], outputs=["t.gpkg"], z_tolerance=1.0)
    lat = dataclasses.replace(raster_blocks(job), size=16)
    whole = simplify(xyz, z_tolerance=1.0, blocks=lat)
    x0, y0 = xyz[:, :2].min(axis=0) + 37.3 * lat.dx
    box = (x0, y0, x0 + 40 * lat.dx, y0 + 30 * lat.dx)
    i0, j0, i1, j1 = block_range(lat, box)
    i, j = lat.indices(xyz)
    part = xyz[(i >= i0) & (i <= i1) & (j >= j0) & (j <= j1)]
    assert len(part) < len(xyz) // 2
    alone = simplify(part, z_tolerance=1.0, blocks=lat)
    one_thread = simplify(xyz, z_tolerance=1.0, blocks=lat, threads=1)  # (the blocks in order)
    assert np.array_equal(one_thread.tin.triangles, whole.tin.triangles)
    assert np.array_equal(one_thread.order, whole.order)

    def owned(tin):
        t = tin.triangles[owned_triangles(tin.points, tin.triangles, box)]
        return {tuple(sorted(map(tuple, tin.points[v].tolist()))) for v in t}

    assert len(owned(whole.tin)) > 50 and owned(whole.tin) == owned(alone.tin)


def test_the_guarantee_holds_exactly_with_blocks_and_nodata():
    gully = read_points(GULLY).xyz  # (nodata around the gully: blocks cut by it)
    with rasterio.open(GULLY) as src:
        t = src.transform
    for tol, size in ((0.25, 8), (1.0, BLOCK_CELLS)):
        s = simplify(gully, z_tolerance=tol, blocks=Lattice(t.c + 0.5 * t.a, t.f + 0.5 * t.e,
                                                            t.a, -t.e, size))  # fmt: skip
        assert s.mode == "blocks" and 3 < s.kept < len(gully) // 2
        assert max(exact_errors(s.tin, gully)) <= Fraction(tol)
        assert s.max_error <= tol
        s.tin.verify()
        if size == 8:  # many block lines: soft edges of the TIN
            assert np.count_nonzero(s.tin.edge_constraint == 2) > 10


def test_the_command_simplifies_rasters_in_blocks_and_scattered_points_in_one_order(tmp_path):
    raster = tinbuild.run(tinbuild.Job(inputs=[GULLY], outputs=[str(tmp_path / "a.gpkg")],
                                       z_tolerance=0.5, crs="EPSG:26913"))  # fmt: skip
    assert raster.report["simplify"]["layout"] == "blocks"
    budget = tinbuild.run(tinbuild.Job(inputs=[GULLY], outputs=[str(tmp_path / "b.gpkg")],
                                       max_points=80, crs="EPSG:26913"))  # fmt: skip
    assert budget.report["simplify"]["layout"] == "columns" and budget.simplified.kept == 80


@pytest.mark.parametrize("extra, message", [
    (["--max-points", "50"], "--max-points does not work with tiles yet: it is a budget"),
    (["--z-tolerance", "1", "--breaklines", "LINES"], "--breaklines does not work with "
     "--z-tolerance in tiles yet"),
    (["--z-tolerance", "1"], "the block of cells"),
    (["--z-tolerance", "1", "--concavity", "20"], "--concavity does not work with --z-tolerance "
     "in tiles yet"),
])  # fmt: skip
def test_refusals_in_tiles(extra, message, tmp_path, cli):
    line = tmp_path / "l.geojson"
    line.write_text(json.dumps({"type": "FeatureCollection", "features": [{
        "type": "Feature", "properties": {}, "geometry": {"type": "LineString", "coordinates": [
            [559750, 4380300], [559800, 4380350]]}}]}))  # fmt: skip
    extra = [str(line) if e == "LINES" else e for e in extra]
    out = tmp_path / "out"
    out.mkdir()
    result = cli.run(GULLY, "--crs", "EPSG:26913", "-o", out / "t_{tile}.gpkg", "--tile-size",
                     "50", *extra, code=None)  # fmt: skip
    assert result.exit_code in (1, 2), result.output
    assert message in result.output, result.output
    assert list(out.iterdir()) == []


def test_scattered_points_are_refused_in_tiles(tmp_path, cli):
    result = cli.run(DATA / "volcano.csv", "-o", tmp_path / "t_{tile}.gpkg", "--tile-size",
                     "20", "--z-tolerance", "1", code=2)  # fmt: skip
    assert "works in tiles with raster inputs only" in result.output
    assert list(tmp_path.iterdir()) == []


def test_blocks_python_and_compiled_kernels_give_the_same_bits():
    from tinbuild import _jit

    gully = read_points(GULLY).xyz
    with rasterio.open(GULLY) as src:
        t = src.transform
    lat = Lattice(t.c + 0.5 * t.a, t.f + 0.5 * t.e, t.a, -t.e, 8)
    with _jit.python_kernels(True, chosen=True):
        py = simplify(gully, z_tolerance=0.3, blocks=lat)
    with _jit.python_kernels(False, chosen=True):
        nb = simplify(gully, z_tolerance=0.3, blocks=lat)
    assert py.mode == nb.mode == "blocks"
    assert np.array_equal(py.order, nb.order) and np.array_equal(py.tin.triangles, nb.tin.triangles)
    assert (py.max_error, py.rms_error) == (nb.max_error, nb.rms_error)


def test_a_block_is_open_only_with_nodata_on_its_sides():
    from tinbuild.blocks import open_blocks

    lat = Lattice(0.5, 0.5, 1.0, 1.0, 8)  # cells 0..20 x 0..12: blocks of 8 cells
    i, j = (a.ravel() for a in np.meshgrid(np.arange(21), np.arange(13), indexing="ij"))
    ext, rng = ((0, 20), (0, 12)), (0, 0, 24, 16)
    assert open_blocks(i, j, lat, rng, ext) is None
    hole = ~((i == 3) & (j == 5))  # inside a block: its triangles stay its own
    assert open_blocks(i[hole], j[hole], lat, rng, ext) is None
    for gap in ((8, 5), (3, 8), (20, 3), (4, 12)):  # on a line, on the border
        keep = ~((i == gap[0]) & (j == gap[1]))
        assert open_blocks(i[keep], j[keep], lat, rng, ext) is not None, gap
