"""Memory per point: the engine reusing the points' memory, the run freeing what it no longer
needs (Job(keep_data=False), what the command runs), the LAS reader filling its arrays once."""

from pathlib import Path

import numpy as np
import pytest
import rasterio

import tinbuild
from tinbuild import Job, run
from tinbuild.errors import InputError
from tinbuild.io.read.lidar import compact_rows, read_las

DATA = Path(__file__).parent / "data"


def _triangle_set(tin):
    return sorted(map(tuple, np.sort(tin.input_index[tin.triangles], axis=1).tolist()))


@pytest.mark.parametrize("threads", [1, 2])
def test_overwrite_points_builds_the_same_tin_in_the_input_memory(threads):
    r = np.random.default_rng(3)
    pts = np.round(r.random((30_000, 3)) * [100, 100, 10], 1)  # many exact duplicates
    pts[:50, 0] = -0.0  # -0.0 and +0.0 are one x
    pts[50:100, 0] = 0.0
    ref = tinbuild.triangulate(pts.copy(), threads=threads, duplicates="max")
    own = pts.copy()
    tin = tinbuild.triangulate(own, threads=threads, duplicates="max", overwrite_points=True)
    assert np.shares_memory(tin.points, own)
    assert tin.stats.duplicates_merged == ref.stats.duplicates_merged > 0
    np.testing.assert_array_equal(tin.points, ref.points)
    assert not np.signbit(tin.points[:, 0]).any()
    np.testing.assert_array_equal(tin.input_index, ref.input_index)
    np.testing.assert_array_equal(tin.point_of_input, ref.point_of_input)
    assert _triangle_set(tin) == _triangle_set(ref)
    assert tin.stats.comparisons_total == ref.stats.comparisons_total
    tin.verify()


def test_overwrite_points_leaves_an_array_it_cannot_use_alone():
    pts = np.random.default_rng(4).random((2000, 3)).astype(np.float32)
    before = pts.copy()
    tin = tinbuild.triangulate(pts, overwrite_points=True)
    assert not np.shares_memory(tin.points, pts)
    np.testing.assert_array_equal(pts, before)


def _dem_run(tmp_path, name, keep_data):
    out = tmp_path / name
    result = run(
        Job(inputs=[DATA / "autzen_trim.laz"], outputs=[out], res=5.0, keep_data=keep_data)
    )
    with rasterio.open(out) as src:
        return result, src.read(1)


def test_run_without_keep_data_frees_the_cloud_and_the_tables_and_writes_the_same_dem(tmp_path):
    kept, dem_kept = _dem_run(tmp_path, "kept.tif", True)
    lean, dem_lean = _dem_run(tmp_path, "lean.tif", False)
    np.testing.assert_array_equal(dem_lean, dem_kept)
    assert kept.cloud.xyz is not None and not kept.tin.released
    kept.tin.verify()
    assert lean.cloud.xyz is None and lean.cloud.n_points == kept.cloud.n_points > 100_000
    assert lean.tin.released and lean.tin.edge_table is None
    assert lean.tin.neighbors is None  # a DEM of the whole TIN needs its hull only
    np.testing.assert_array_equal(lean.tin.hull_table, kept.tin.hull_table)
    np.testing.assert_array_equal(lean.tin.triangles, kept.tin.triangles)
    with pytest.raises(InputError, match="released to save memory"):
        lean.tin.verify()
    assert lean.report["counts"]["points_read"] == kept.report["counts"]["points_read"]


def test_run_without_keep_data_keeps_the_neighbours_a_trimmed_dem_needs(tmp_path):
    runs = []
    for keep_data in (True, False):
        out = tmp_path / f"trimmed_{keep_data}.tif"
        job = Job(inputs=[DATA / "autzen_trim.laz"], outputs=[out], res=5.0, max_edge=8.0,
                  keep_data=keep_data)  # fmt: skip
        result = run(job)
        with rasterio.open(out) as src:
            runs.append((result, src.read(1)))
    (kept, dem_kept), (lean, dem_lean) = runs
    assert not kept.keep.all() and lean.tin.released
    assert lean.tin.neighbors is not None
    np.testing.assert_array_equal(dem_lean, dem_kept)


def test_run_without_keep_data_keeps_the_tables_a_vector_output_needs(tmp_path):
    result = run(
        Job(
            inputs=[DATA / "autzen_trim.laz"],
            outputs=[tmp_path / "dem.tif", tmp_path / "tin.shp"],
            res=5.0,
            keep_data=False,
        )
    )
    assert result.cloud.xyz is None and not result.tin.released
    result.tin.verify()


def test_compact_rows_keeps_the_rows_in_order_in_place():
    xyz = np.arange(3 * 10_000, dtype=np.float64).reshape(-1, 3)
    keep = np.random.default_rng(5).random(10_000) < 0.4
    want = xyz[keep].copy()
    got = compact_rows(xyz, keep)
    np.testing.assert_array_equal(got, want)


def test_las_reader_one_file_has_no_per_row_source_array():
    from tinbuild.io.read.readers import read_points

    cloud = read_points([DATA / "simple.las"], classes="all")
    fp = read_las(str(DATA / "simple.las"), classes="all")
    np.testing.assert_array_equal(cloud.xyz, fp.xyz)
    assert cloud.source_of_row.shape == (len(fp.xyz),) and not cloud.source_of_row.any()
    assert cloud.n_points == len(fp.xyz)


@pytest.mark.parametrize("trimmed", [False, True])
def test_rasterizer_holds_no_gradients_and_no_ids_when_untrimmed(trimmed):
    """The DEM's prepared tables were 37 bytes a triangle (gradient 16, cell box 16, id 4,
    rotation 1), the command's peak at 10M points: now the cell box and the rotation, plus the
    kept ids only when some triangle is trimmed. Counted with tracemalloc (numpy reports its
    arrays), after a first Rasterizer has loaded the kernels; the DEM is the same either way."""
    import tracemalloc

    from tinbuild.grid import GridSpec
    from tinbuild.rasterize import Rasterizer

    rng = np.random.default_rng(8)
    pts = np.column_stack([rng.random(100_000) * 300, rng.random(100_000) * 300,
                           rng.random(100_000)])  # fmt: skip
    tin = tinbuild.triangulate(pts)
    T = len(tin.triangles)
    # trimmed: a block cut away (few boundary edges, whose tables are not per triangle)
    keep = (tin.points[tin.triangles[:, 0], 0] > 30) if trimmed else None
    grid = GridSpec.from_options(points_xy=pts[:, :2], res=1.0)
    first = Rasterizer(tin, grid, keep=keep)
    want = first.render(None)[0]
    del first
    tracemalloc.start()
    try:
        r = Rasterizer(tin, grid, keep=keep)
        held, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    kept = T if keep is None else int(keep.sum())
    assert (r.tri_ids is None) == (not trimmed)
    assert held / kept < (23 if trimmed else 19)  # was 37
    np.testing.assert_array_equal(r.render(None)[0], want)
