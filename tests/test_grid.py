"""Output-grid arithmetic against rasterio's own (rio rasterize, aligned_target, transform.xy)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import rasterio
from affine import Affine
from click.testing import CliRunner
from rasterio.rio.main import main_group
from rasterio.transform import xy as rio_xy
from rasterio.warp import aligned_target

from tinbuild.errors import CRSError, InputError, ParameterError
from tinbuild.grid import GridSpec, cell_centers, default_resolution, iter_windows
from tinbuild.io.write.raster_out import grid_from_raster


def _rio_rasterize_grid(tmp_path, bounds, res):
    """The grid that ``rio rasterize --bounds ... --res ...`` makes, read back from its output."""
    src = tmp_path / "feature.geojson"
    left, bottom, right, top = bounds
    ring = [[left, bottom], [right, bottom], [right, top], [left, top], [left, bottom]]
    src.write_text(
        json.dumps(
            {
                "type": "FeatureCollection",
                "features": [
                    {
                        "type": "Feature",
                        "properties": {},
                        "geometry": {"type": "Polygon", "coordinates": [ring]},
                    }
                ],
            }
        )
    )
    out = tmp_path / "rio.tif"
    args = [
        "rasterize",
        str(src),
        str(out),
        "--bounds",
        " ".join(map(repr, bounds)),
        "--src-crs",
        "EPSG:3857",
    ]
    for r in res:
        args += ["--res", repr(r)]
    result = CliRunner().invoke(main_group, args)
    assert result.exit_code == 0, result.output
    with rasterio.open(out) as ds:
        return ds.transform, ds.width, ds.height


@pytest.mark.parametrize(
    "bounds,res",
    [
        ((0.0, 0.0, 100.0, 50.0), (1.0,)),
        ((0.3, -7.1, 99.7, 43.3), (2.5,)),
        ((512000.25, 4200000.75, 513999.5, 4201234.0), (3.0, 1.5)),
        ((-1.0, -1.0, 1.0, 1.0), (0.3,)),
    ],
)
def test_res_and_bounds_match_rio_rasterize(tmp_path, bounds, res):
    transform, width, height = _rio_rasterize_grid(tmp_path, bounds, res)
    g = GridSpec.from_options(res=res if len(res) == 2 else res[0], bounds=bounds)
    assert (g.width, g.height) == (width, height)
    assert g.transform.almost_equals(transform, precision=1e-12)
    assert tuple(g.transform) == tuple(transform)


def test_tap_matches_aligned_target():
    rng = np.random.default_rng(4)
    for _ in range(200):
        left = rng.uniform(-1e6, 1e6)
        bottom = rng.uniform(-1e6, 1e6)
        right = left + rng.uniform(1, 5000)
        top = bottom + rng.uniform(1, 5000)
        res = (float(rng.choice([0.5, 1.0, 2.0, 25.0, 0.3])), float(rng.choice([0.5, 1.0, 10.0])))
        g0 = GridSpec.from_options(res=res, bounds=(left, bottom, right, top))
        g = GridSpec.from_options(res=res, bounds=(left, bottom, right, top), tap=True)
        t, w, h = aligned_target(g0.transform, g0.width, g0.height, res)
        assert (g.transform, g.width, g.height) == (t, w, h)
        # snapped: the corners are whole multiples of the resolution, the data extent is covered
        assert g.bounds[0] <= left and g.bounds[2] >= right
        assert g.bounds[1] <= bottom and g.bounds[3] >= top
        assert math.isclose(g.transform.c / res[0], round(g.transform.c / res[0]), abs_tol=1e-6)


def test_tap_tiles_from_separate_runs_line_up():
    a = GridSpec.from_options(res=2.0, bounds=(0.7, 0.3, 51.1, 40.9), tap=True)
    b = GridSpec.from_options(res=2.0, bounds=(33.3, 21.9, 90.1, 77.7), tap=True)
    # the column offset between the two origins is a whole number of cells
    shift = (b.transform.c - a.transform.c) / 2.0
    assert shift == int(shift)
    assert ((b.transform.f - a.transform.f) / 2.0) % 1 == 0


def test_default_bounds_are_the_point_extent():
    pts = np.array([[1.5, 2.0], [11.0, 3.0], [4.0, 9.25]])
    g = GridSpec.from_options(points_xy=pts, res=1.0)
    assert g.transform == Affine(1.0, 0.0, 1.5, 0.0, -1.0, 9.25)
    assert (g.width, g.height) == (math.ceil(9.5), math.ceil(7.25))


def test_pixel_is_area_centres_match_rasterio_xy():
    g = GridSpec.from_options(res=(2.0, 0.5), bounds=(100.0, 20.0, 120.0, 30.0))
    x, y = cell_centers(g)
    rows = np.arange(g.height)
    cols = np.arange(g.width)
    rx, _ = rio_xy(g.transform, np.zeros_like(cols), cols, offset="center")
    _, ry = rio_xy(g.transform, rows, np.zeros_like(rows), offset="center")
    np.testing.assert_array_equal(x, np.asarray(rx))
    np.testing.assert_array_equal(y, np.asarray(ry))
    assert (x[0], y[0]) == (101.0, 29.75)
    assert g.bounds == (100.0, 20.0, 120.0, 30.0)


def test_like_copies_transform_size_and_crs(tmp_path):
    path = tmp_path / "template.tif"
    t = Affine(0.5, 0, 1000.0, 0, -0.5, 2000.0)
    with rasterio.open(
        path, "w", driver="GTiff", width=33, height=21, count=1, dtype="uint8", transform=t,
        crs="EPSG:32631",
    ) as ds:  # fmt: skip
        ds.write(np.zeros((1, 21, 33), dtype=np.uint8))
    like = grid_from_raster(path)
    g = GridSpec.from_options(like=like, points_xy=np.zeros((3, 2)))
    assert (g.transform, g.width, g.height) == (t, 33, 21)
    assert g.crs.to_epsg() == 32631
    # same CRS written differently is fine, a different one is not
    from pyproj import CRS

    assert GridSpec.from_options(like=like, crs=CRS.from_epsg(32631)).width == 33
    with pytest.raises(CRSError):
        GridSpec.from_options(like=like, crs=CRS.from_epsg(4326))
    with pytest.raises(ParameterError, match="like copies the whole grid") as err:
        GridSpec.from_options(like=like, res=1.0)
    assert err.value.param == "like"
    # the grid module reads no file itself (only io/ touches GDAL)
    with pytest.raises(InputError, match="must be a GridSpec"):
        GridSpec.from_options(like=path)


def test_bad_like_values(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        grid_from_raster(tmp_path / "missing.tif")
    text = tmp_path / "not_a_raster.tif"
    text.write_text("hello")
    with pytest.raises(InputError, match="cannot open as a raster"):
        grid_from_raster(text)
    rotated = tmp_path / "rotated.tif"
    with rasterio.open(
        rotated, "w", driver="GTiff", width=4, height=4, count=1, dtype="uint8",
        transform=Affine(1, 0.2, 0, 0.1, -1, 10),
    ) as ds:  # fmt: skip
        ds.write(np.zeros((1, 4, 4), dtype=np.uint8))
    with pytest.raises(InputError, match="rotated"):
        grid_from_raster(rotated)


@pytest.mark.parametrize(
    "res,match",
    [(0, "positive"), (-1.0, "positive"), (float("nan"), "positive"), ((1, 2, 3), "one value"),
     ("abc", "not a number"), (float("inf"), "positive")],
)  # fmt: skip
def test_bad_res(res, match):
    with pytest.raises(InputError, match=match):
        GridSpec.from_options(res=res, bounds=(0, 0, 10, 10))


@pytest.mark.parametrize(
    "bounds,match",
    [((0, 0, 10), "four values"), ((10, 0, 0, 10), "left"), ((0, 10, 10, 0), "bottom"),
     ((0, 0, float("nan"), 10), "finite"), ((0, 0, 5, 5, 5), "four values")],
)  # fmt: skip
def test_bad_bounds(bounds, match):
    with pytest.raises(InputError, match=match):
        GridSpec.from_options(res=1.0, bounds=bounds)


def test_too_large_grid_is_refused():
    with pytest.raises(InputError, match="limit"):
        GridSpec.from_options(res=1e-6, bounds=(0, 0, 1e4, 1))


def test_default_resolution_rule():
    rng = np.random.default_rng(0)
    for density in (0.013, 0.7, 2.0, 9.0, 350.0):
        n = 4000
        side = math.sqrt(n / density)
        pts = rng.uniform(0, side, (n, 2))
        from scipy.spatial import Delaunay

        tri = Delaunay(pts).simplices
        r = default_resolution(pts, tri)
        x, y = pts[:, 0], pts[:, 1]
        a = tri
        area = (
            0.5
            * np.abs(
                (x[a[:, 1]] - x[a[:, 0]]) * (y[a[:, 2]] - y[a[:, 0]])
                - (y[a[:, 1]] - y[a[:, 0]]) * (x[a[:, 2]] - x[a[:, 0]])
            ).sum()
        )
        s = math.sqrt(area / n)
        # rounded down to 1, 2 or 5 x 10^k: never coarser than s, never below s / 2.5
        assert s / 2.5 < r <= s
        mantissa = r / 10 ** math.floor(math.log10(r))
        assert min(abs(mantissa - m) for m in (1, 2, 5)) < 1e-9
    # a lidar-like density of 2 points per unit area: 0.707 -> 0.5
    g = np.stack(np.meshgrid(np.arange(0, 100, 0.5), np.arange(0, 100, 1.0)), -1).reshape(-1, 2)
    assert default_resolution(g, Delaunay(g).simplices) == 0.5
    # from_options uses it when no res is given
    assert GridSpec.from_options(points_xy=g, triangles=Delaunay(g).simplices).res == (0.5, 0.5)


def test_iter_windows_cover_the_grid_once():
    g = GridSpec.from_options(res=1.0, bounds=(0, 0, 1000, 700))
    for max_cells, align in ((70_000, (256, 256)), (5_000, (16, 16)), (1_000_000, (256, 256))):
        seen = np.zeros(g.shape, dtype=np.int32)
        for w in iter_windows(g, max_cells=max_cells, align=align):
            assert w.width * w.height <= max_cells
            seen[w.toslices()] += 1
            if w.row_off + w.height < g.height:
                assert w.height % align[0] == 0 or w.height < align[0]
        assert (seen == 1).all()
