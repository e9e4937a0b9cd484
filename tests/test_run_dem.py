"""DEM options end to end through the pipeline, run(Job(...)): tap, like, overviews.
(Bad DEM option values through the command: test_dem_cli.py.)"""

from __future__ import annotations

import os

import numpy as np
import pytest

from scenes import make_slope_csv
from tinbuild import Job, run
from tinbuild.errors import CRSError

rasterio = pytest.importorskip("rasterio")


@pytest.fixture
def csv(tmp_path):
    return make_slope_csv(tmp_path / "pts.csv")


def test_tap_snaps_to_multiples_of_res(csv, tmp_path):
    from rasterio.warp import aligned_target

    run(Job(inputs=[csv], outputs=[tmp_path / "plain.tif"], res=4, crs="EPSG:32631"))
    result = run(Job(inputs=[csv], outputs=[tmp_path / "tap.tif"], res=4, tap=True,
                     crs="EPSG:32631"))  # fmt: skip
    with rasterio.open(tmp_path / "plain.tif") as a, rasterio.open(tmp_path / "tap.tif") as b:
        assert (b.transform, b.width, b.height) == aligned_target(
            a.transform, a.width, a.height, (4.0, 4.0)
        )
        assert b.transform.c % 4 == 0 and b.transform.f % 4 == 0
        assert b.crs.to_epsg() == 32631
        assert (result.grid.width, result.grid.height) == (b.width, b.height)
        assert result.grid.bounds == tuple(b.bounds)


def test_like_copies_the_grid_and_refuses_another_crs(csv, tmp_path):
    a = run(Job(inputs=[csv], outputs=[tmp_path / "a.tif"], res=3, crs="EPSG:32631"))
    b = run(Job(inputs=[csv], outputs=[tmp_path / "b.tif"], like=tmp_path / "a.tif",
                crs="EPSG:32631"))  # fmt: skip
    assert (a.grid.bounds, a.grid.res, a.grid.width) == (b.grid.bounds, b.grid.res, b.grid.width)
    with rasterio.open(tmp_path / "a.tif") as fa, rasterio.open(tmp_path / "b.tif") as fb:
        assert (fa.transform, fa.shape, fa.crs) == (fb.transform, fb.shape, fb.crs)
        assert np.array_equal(fa.read(1), fb.read(1))
    before = sorted(os.listdir(tmp_path))
    with pytest.raises(CRSError, match="CRS") as err:
        run(Job(inputs=[csv], outputs=[tmp_path / "c.tif"], like=tmp_path / "a.tif",
                crs="EPSG:4326"))  # fmt: skip
    assert err.value.written == []
    assert sorted(os.listdir(tmp_path)) == before


def test_overviews_option(csv, tmp_path):
    result = run(Job(inputs=[csv], outputs=[tmp_path / "o.tif"], res=0.1, overviews=True))
    with rasterio.open(tmp_path / "o.tif") as ds:
        assert ds.overviews(1) == [2]
        assert (ds.width, ds.height) == (result.grid.width, result.grid.height)
