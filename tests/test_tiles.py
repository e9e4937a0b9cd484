"""Tiles (issue 12): a Job's core and window, the ownership rule, the certificate."""

from __future__ import annotations

import laspy
import numpy as np
import pytest

import tinbuild
from tiles_support import (
    DATA,
    mosaic,
    split_las,
)
from tinbuild.certify import certify, owned_triangles
from tinbuild.errors import InputError, ParameterError
from tinbuild.grid import GridSpec, core_window
from tinbuild.io.readers import read_points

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
    from tinbuild.io import lidar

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
    with pytest.raises(InputError, match="broken.las: not a readable LAS/LAZ file"):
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
    assert certify(tile.tin, core, window, bounds).certified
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
