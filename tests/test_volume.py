"""Volumes (--base LEVEL|RASTER, --volume-areas, --also dz; tinbuild.volume, kernels/volume.py):
hand-computed pyramids and prisms, independent integrations (a fine grid converging to the
exact figure; shapely's exact areas and centroids of the parts above and below the base), real
lidar against a coarser DEM of its own (and warped to another CRS), the errors."""

import json
import math
import os

import numpy as np
import pytest
import rasterio
import shapely
from rasterio.transform import from_origin

import tinbuild
from scenes import write_lines
from tinbuild import Job, run
from tinbuild.errors import InputError, ParameterError
from tinbuild.volume import Base, exact_parts, volume_rows, volumes

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data")
AUTZEN = os.path.join(DATA, "autzen_trim.laz")
PILES = os.path.join(os.path.dirname(DATA), "..", "sample_data", "autzen_piles.geojson")
PILES = os.path.normpath(PILES)
MEUSE = os.path.join(os.path.dirname(DATA), "..", "sample_data", "meuse.csv")
MEUSE = os.path.normpath(MEUSE)
LUXEMBOURG = os.path.join(DATA, "terra_elev_luxembourg.tif")


def pyramid(a=3.0, h=6.0):
    """A square pyramid: base 2a x 2a at z 0, apex at height h over its centre."""
    pts = np.array([[-a, -a, 0], [a, -a, 0], [a, a, 0], [-a, a, 0], [0, 0, h]], float)
    return pts, np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]], np.int32)


# --- hand-computed -------------------------------------------------------------------------


def test_a_pyramid_against_levels():
    """V = (2a)^2 h / 3. At h/2 the part above is a pyramid half as tall: V / 8; the part
    below is the box of height h/2 minus the frustum: 4a^2 h/2 - 7V/8 = 5 a^2 h / 6."""
    a, h = 3.0, 6.0
    pts, tri = pyramid(a, h)
    v = 4 * a * a * h / 3
    for level, cut, fill in ((0.0, v, 0.0), (h / 2, v / 8, 5 * a * a * h / 6),
                             (h, 0.0, 4 * a * a * h - v), (-1.0, v + 4 * a * a, 0.0)):  # fmt: skip
        row = volumes(pts, tri, Base(level=level))
        assert row.cut == pytest.approx(cut, rel=1e-14, abs=1e-12)
        assert row.fill == pytest.approx(fill, rel=1e-14, abs=1e-12)
        assert row.net == pytest.approx(cut - fill, rel=1e-14, abs=1e-12)
        assert row.area == 4 * a * a


def test_a_tilted_prism_split_along_its_zero_line():
    """z = 1 + x / 2 over [0, 4] x [0, 4], base level 2: the zero line is x = 2; cut and fill
    are the two wedges, 4 each."""
    rng = np.random.default_rng(3)
    xy = np.vstack([[[0, 0], [4, 0], [4, 4], [0, 4]], rng.random((30, 2)) * 4])
    tin = tinbuild.triangulate(np.column_stack([xy, 1 + xy[:, 0] / 2]))
    row = volumes(tin.points, tin.triangles, Base(level=2.0))
    assert (row.cut, row.fill, row.area) == pytest.approx((4.0, 4.0, 16.0), rel=1e-13)
    # the same against a raster of two cells (2 | 2): the same wedges; and (1 | 3) steps
    two = Base(values=np.array([[2.0, 2.0]]), x0=0.0, y0=4.0, dx=2.0, dy=4.0)
    assert volumes(tin.points, tin.triangles, two).cut == pytest.approx(4.0, rel=1e-13)
    steps = Base(values=np.array([[1.0, 3.0]]), x0=0.0, y0=4.0, dx=2.0, dy=4.0)
    # left cell: z - 1 = x/2 >= 0 (cut 4 * 1 = 4); right: z - 3 = x/2 - 2 <= 0 (fill 4 * 1)
    row = volumes(tin.points, tin.triangles, steps)
    assert (row.cut, row.fill) == pytest.approx((4.0, 4.0))


@pytest.mark.parametrize("offset", [4e5, 1e10])
def test_far_from_the_origin_the_same_volumes(offset):
    """Coordinates relative to each triangle's first corner: the prism at UTM-sized and 1e10
    offsets gives the same cut and fill, against a level and against a raster."""
    rng = np.random.default_rng(3)
    xy = np.vstack([[[0, 0], [4, 0], [4, 4], [0, 4]], np.round(rng.random((30, 2)) * 4, 3)])
    pts = np.column_stack([xy + offset, 1 + xy[:, 0] / 2])
    tin = tinbuild.triangulate(pts)
    row = volumes(tin.points, tin.triangles, Base(level=2.0))
    assert (row.cut, row.fill) == pytest.approx((4.0, 4.0), rel=1e-6)
    steps = Base(values=np.array([[1.0, 3.0]]), x0=offset, y0=offset + 4, dx=2.0, dy=4.0)
    row = volumes(tin.points, tin.triangles, steps)
    assert (row.cut, row.fill, row.area) == pytest.approx((4.0, 4.0, 16.0), rel=1e-6)


def test_nodata_cells_and_the_outside_of_the_raster_are_no_base():
    pts, tri = pyramid(3.0, 6.0)  # over [-3, 3]^2
    values = np.array([[np.nan, 0.0], [0.0, 0.0]])  # 3 x 3 cells of [-3, 3] x [-3, 3]
    base = Base(values=values, x0=-3.0, y0=3.0, dx=3.0, dy=3.0)  # covers [-3, 3]^2
    row = volumes(pts, tri, base)
    assert row.area == pytest.approx(27.0)  # the top-left cell has no data
    assert row.cut == pytest.approx(72.0 * 3 / 4)  # symmetric: the other three quarters
    small = Base(values=np.zeros((1, 1)), x0=0.0, y0=3.0, dx=3.0, dy=3.0)  # the top-right cell
    assert volumes(pts, tri, small).area == pytest.approx(9.0)


def test_a_window_of_the_raster_gives_the_whole_rasters_bits():
    """A tile reads a window of the base raster: its cells' sides were computed from the
    window's corner (x0 + c dx with another x0 and c), a few ulps off the whole raster's, and
    the triangles' volumes differed in the last bits; now from the raster's origin."""
    from tinbuild.volume import _per_triangle

    rng = np.random.default_rng(1)
    tin = tinbuild.triangulate(rng.random((3000, 3)) * [200, 100, 6] + [412000, 5612000, 48])
    values = rng.random((40, 70)) * 6 + 48
    x0, y0, dx = 412000 - 5.37, 5612000 + 107.13, 3.3
    whole = Base(values=values, x0=x0, y0=y0, dx=dx, dy=dx)
    window = Base(values=values[5:, 13:], x0=x0, y0=y0, dx=dx, dy=dx, col0=13, row0=5)
    p = tin.points[tin.triangles]
    inside = (p[:, :, 0].min(axis=1) > x0 + 13 * dx) & (p[:, :, 1].max(axis=1) < y0 - 5 * dx)
    assert inside.sum() > 1000
    pairs = zip(_per_triangle(tin.points, tin.triangles, whole),
                _per_triangle(tin.points, tin.triangles, window), strict=True)  # fmt: skip
    for a, b in pairs:
        assert np.array_equal(a[inside], b[inside])


def test_each_triangle_gives_the_same_bits_in_any_vertex_order():
    rng = np.random.default_rng(8)
    tin = tinbuild.triangulate(rng.random((400, 3)) * [100, 100, 10] + [4e5, 5e6, 0])
    base = Base(values=rng.random((12, 12)) * 10, x0=4e5 - 5, y0=5e6 + 105, dx=9.5, dy=9.5)
    rolled = np.roll(tin.triangles, 1, axis=1)
    shuffled = rolled[rng.permutation(len(rolled))]
    for b in (base, Base(level=4.5)):
        one, two = volumes(tin.points, tin.triangles, b), volumes(tin.points, shuffled, b)
        assert (one.cut, one.fill, one.area) == (two.cut, two.fill, two.area)


def test_parts_of_a_sum_add_up_to_the_whole_sums_bits():
    """What tiles need: each part's exact_parts, summed with fsum, is the one run's fsum."""
    rng = np.random.default_rng(2)
    values = rng.standard_normal(10_000) * 10.0 ** rng.integers(-8, 8, 10_000)
    whole = math.fsum(values.tolist())
    cuts = np.sort(rng.choice(len(values), 7, replace=False))
    parts = [p for chunk in np.split(values, cuts) for p in exact_parts(chunk)]
    assert math.fsum(parts) == whole


def test_in_chunks_the_same_bits_and_a_signal_is_seen_between_them(monkeypatch):
    import tinbuild.volume as vol

    rng = np.random.default_rng(6)
    tin = tinbuild.triangulate(rng.random((3000, 3)) * [100, 100, 10])
    base = Base(values=rng.random((10, 10)) * 10, x0=0.0, y0=100.0, dx=10.0, dy=10.0)
    whole = volumes(tin.points, tin.triangles, base)
    monkeypatch.setattr(vol, "TRIANGLES_PER_CALL", 700)
    calls = []
    chunked = volumes(tin.points, tin.triangles, base, check=lambda: calls.append(1))
    assert (chunked.cut, chunked.fill, chunked.area) == (whole.cut, whole.fill, whole.area)
    assert len(calls) == -(-len(tin.triangles) // 700)

    def stop():
        raise tinbuild.Cancelled("cancelled")

    with pytest.raises(tinbuild.Cancelled):
        volumes(tin.points, tin.triangles, base, check=stop)


# --- independent integrations --------------------------------------------------------------


def _grid_integral(tin, base_at, step, box):
    """cut, fill, area by the midpoint rule on a grid of ``step``: the TIN interpolated by
    matplotlib's triangulation (not tinbuild's), the base by ``base_at``."""
    from matplotlib.tri import LinearTriInterpolator, Triangulation

    x0, y0, x1, y1 = box
    xs = np.arange(x0 + step / 2, x1, step)
    ys = np.arange(y0 + step / 2, y1, step)
    gx, gy = np.meshgrid(xs, ys)
    tri = Triangulation(tin.points[:, 0] - x0, tin.points[:, 1] - y0, tin.triangles)
    z = LinearTriInterpolator(tri, tin.points[:, 2])(gx - x0, gy - y0).filled(np.nan)
    dz = z - base_at(gx, gy)
    ok = np.isfinite(dz)
    cell = step * step
    return (np.clip(dz[ok], 0, None).sum() * cell, np.clip(-dz[ok], 0, None).sum() * cell,
            ok.sum() * cell)  # fmt: skip


def test_against_a_raster_the_fine_grid_converges_to_the_exact_figure():
    rng = np.random.default_rng(11)
    tin = tinbuild.triangulate(rng.random((300, 3)) * [50, 40, 6])
    values = rng.random((9, 11)) * 6
    values[2, 3] = values[7, 8] = np.nan
    base = Base(values=values, x0=-2.0, y0=43.0, dx=5.0, dy=5.0)
    exact = volumes(tin.points, tin.triangles, base)
    errors = []
    for step in (0.4, 0.2, 0.1, 0.05):
        cut, fill, area = _grid_integral(tin, base.sample, step, (0, 0, 50, 40))
        errors.append(max(abs(cut - exact.cut), abs(fill - exact.fill)))
        assert area == pytest.approx(exact.area, rel=0.02)
    assert errors[-1] < 2e-3 * exact.cut and errors[-1] < errors[0] / 4
    assert all(b <= a * 1.2 for a, b in zip(errors, errors[1:], strict=False))  # it converges


def _shapely_volume(points, triangles, level, polygon):
    """Cut and fill inside ``polygon``, exactly, by shapely: each triangle cut to the polygon and
    to the half-planes above and below the level; dz is linear, so the integral over a part is
    its area times dz at its centroid."""
    cut = fill = 0.0
    for t in triangles:
        p = points[t]
        piece = shapely.Polygon(p[:, :2]).intersection(polygon)
        if piece.is_empty or piece.area == 0:
            continue
        # the plane dz = a + b x + c y through the three corners
        m = np.column_stack([np.ones(3), p[:, 0], p[:, 1]])
        a, b, c = np.linalg.solve(m, p[:, 2] - level)
        far = 1e7
        for sign in (1, -1):
            # the half-plane sign * (a + b x + c y) >= 0, clipped to a big box around the piece
            if abs(b) + abs(c) == 0:
                half = shapely.box(-far, -far, far, far) if sign * a >= 0 else shapely.Polygon()
            else:
                x0, y0 = piece.centroid.x, piece.centroid.y
                d = np.array([b, c]) / np.hypot(b, c)
                s0 = (a + b * x0 + c * y0) / np.hypot(b, c)  # signed distance of the centroid
                o = np.array([x0, y0]) - s0 * d  # a point on the zero line
                n = np.array([-d[1], d[0]])
                corners = [o + far * n, o - far * n, o - far * n + sign * far * d,
                           o + far * n + sign * far * d]  # fmt: skip
                half = shapely.Polygon(corners)
            part = piece.intersection(half)
            if part.is_empty or part.area == 0:
                continue
            value = part.area * (a + b * part.centroid.x + c * part.centroid.y)
            if sign > 0:
                cut += max(value, 0.0)
            else:
                fill += max(-value, 0.0)
    return cut, fill


def test_volume_areas_equal_an_exact_shapely_integration():
    rng = np.random.default_rng(5)
    tin = tinbuild.triangulate(rng.random((150, 3)) * [100, 100, 8] + [5e5, 5e6, 0])
    circle = shapely.Point(5e5 + 45, 5e6 + 55).buffer(30, 16)
    square_with_hole = shapely.box(5e5 + 10, 5e6 + 10, 5e5 + 60, 5e6 + 50).difference(
        shapely.box(5e5 + 20, 5e6 + 20, 5e5 + 30, 5e6 + 30)
    )
    rows = volume_rows(tin.points, tin.triangles, Base(level=4.0), [circle, square_with_hole])
    for row, polygon in zip(rows, (circle, square_with_hole), strict=True):
        cut, fill = _shapely_volume(tin.points, tin.triangles, 4.0, polygon)
        assert row.cut == pytest.approx(cut, rel=1e-9) and row.fill == pytest.approx(fill, rel=1e-9)
        assert row.area == pytest.approx(polygon.intersection(_hull(tin)).area, rel=1e-9)


def _hull(tin):
    return shapely.convex_hull(shapely.multipoints(tin.points[:, :2]))


# --- real data through the pipeline and the command -----------------------------------------


@pytest.fixture(scope="module")
def autzen_base(tmp_path_factory):
    """autzen's ground as a 10 ft DEM (the 'before' surface) and warped to EPSG:4326."""
    folder = tmp_path_factory.mktemp("base")
    run(Job(inputs=[AUTZEN], classes=[2], outputs=[folder / "base10.tif"], res=10))
    import subprocess

    warped = folder / "base_4326.tif"
    done = subprocess.run(["gdalwarp", "-q", "-t_srs", "EPSG:4326", str(folder / "base10.tif"),
                           str(warped)], capture_output=True, text=True)  # fmt: skip
    return folder / "base10.tif", (warped if done.returncode == 0 else None)


def test_autzen_against_its_10_ft_dem_with_stockpiles_and_dz(tmp_path, cli, autzen_base):
    base10, _ = autzen_base
    r = cli.run(AUTZEN, "--classes", "2", "-o", "dem.tif", "--res", "5", "--base", base10,
                "--volume-areas", PILES, "--also", "dz", "--report", "r.json",
                cwd=tmp_path)  # fmt: skip
    # one line of the summary (stderr), the report's section
    line = [ln for ln in r.stderr.splitlines() if ln.startswith("volume against the raster")]
    assert len(line) == 1 and "ft³" in line[0] and "ft²" in line[0], r.stderr
    vol = json.loads((tmp_path / "r.json").read_text())["volume"]
    assert vol["unit"] == "foot" and vol["base"]["raster"] == str(base10)
    assert vol["net"] == vol["cut"] - vol["fill"] and vol["cut"] > 0 and vol["fill"] > 0
    assert [a["attributes"]["name"] for a in vol["areas"]] == ["stadium", "parking lot"]
    # against a grid integration (the TIN of the run, the base's cells)
    result = run(Job(inputs=[AUTZEN], classes=[2], outputs=[tmp_path / "t.gpkg"], base=base10))
    with rasterio.open(base10) as ds:
        values = ds.read(1, masked=True).filled(np.nan).astype(float)
        t = ds.transform
    base = Base(values=values, x0=t.c, y0=t.f, dx=t.a, dy=-t.e)
    tin = result.tin
    box = (*tin.points[:, :2].min(axis=0), *tin.points[:, :2].max(axis=0))
    cut, fill, area = _grid_integral(tin, base.sample, 1.0, box)
    assert vol["cut"] == pytest.approx(cut, rel=0.02) and vol["fill"] == pytest.approx(
        fill, rel=0.02
    )
    assert vol["area"] == pytest.approx(area, rel=0.002)
    # dz.tif is the DEM minus the base cell under each centre
    with rasterio.open(tmp_path / "dem.tif") as d, rasterio.open(tmp_path / "dem_dz.tif") as z:
        dem, dz = d.read(1).astype(float), z.read(1).astype(float)
        rows, cols = np.indices(dem.shape)
        x, y = (np.asarray(v).reshape(dem.shape) for v in d.xy(rows.ravel(), cols.ravel()))
    under = base.sample(x, y)
    ok = (dem != -9999) & np.isfinite(under)
    assert ok.sum() > 10_000 and ((dz == -9999) == ~ok).all()
    np.testing.assert_allclose(dz[ok], dem[ok] - under[ok], atol=1e-3)  # (float32 cells)


def test_a_base_in_another_crs_is_warped_with_a_warning(tmp_path, cli, autzen_base):
    base10, warped = autzen_base
    if warped is None:
        pytest.skip("gdalwarp is not installed")
    r = cli.run(AUTZEN, "--classes", "2", "-o", "t.gpkg", "--base", warped, "--report", "r.json",
                cwd=tmp_path)  # fmt: skip
    assert f"--base {warped} is in EPSG:4326 (WGS 84); reprojected" in r.stderr
    vol = json.loads((tmp_path / "r.json").read_text())["volume"]
    assert vol["base"]["warped"].startswith("warped from EPSG:4326")
    same = json.loads(
        cli.run(
            AUTZEN,
            "--classes",
            "2",
            "-o",
            "u.gpkg",
            "--base",
            base10,
            "--report",
            "-",
            cwd=tmp_path,
        ).stdout  # fmt: skip
    )["volume"]
    # the warped base is the same ground resampled: the volumes are of the same size
    assert vol["area"] == pytest.approx(same["area"], rel=0.02)
    assert abs(vol["net"] - same["net"]) < 0.05 * (same["cut"] + same["fill"])


def test_a_level_base_on_survey_points_through_python(tmp_path):
    result = run(Job(inputs=[MEUSE], outputs=[tmp_path / "m.tif"], res=20, base=7.0,
                     also="dz", dtype="float64"))  # fmt: skip
    v = result.volume
    tin = result.tin
    exact = volumes(tin.points, tin.triangles, Base(level=7.0))
    assert (v.total.cut, v.total.fill, v.total.area) == (exact.cut, exact.fill, exact.area)
    assert result.report["volume"]["base"] == {"level": 7.0}
    with rasterio.open(tmp_path / "m.tif") as d, rasterio.open(tmp_path / "m_dz.tif") as z:
        dem, dz = d.read(1), z.read(1)
    ok = dem != -9999
    assert ok.sum() > 5000 and (dz[ok] == dem[ok] - 7.0).all() and (dz[~ok] == -9999).all()


# --- errors ----------------------------------------------------------------------------------


def _error_line(result):
    errors = [ln for ln in result.output.splitlines() if ln.startswith("Error: ")]
    assert len(errors) == 1 and "Traceback" not in result.output, result.output
    return errors[0]


@pytest.mark.parametrize(
    "extra, code, message",
    [
        (["--base", "abc"], 2, "'abc' is neither a number (a level) nor a raster file"),
        (["--base", "nan"], 2, "the level must be a finite number"),
        (["--base", "inf"], 2, "the level must be a finite number"),
        (["--base", LUXEMBOURG], 1, "does not overlap the TIN"),
        (["--volume-areas", PILES], 2, "--volume-areas gives the volume of each polygon"),
        (["--also", "dz"], 2, "--also dz is the DEM minus --base"),
        (["--base", "1", "--volume-areas", "lines.gpkg"], 1, "is a linestring, not a polygon"),
    ],
)
def test_bad_volume_input_is_one_line_and_nothing_written(tmp_path, cli, extra, code, message):
    write_lines(
        tmp_path / "lines.gpkg", [[(179000, 330000), (180000, 331000)]], "EPSG:28992", False
    )
    before = sorted(os.listdir(tmp_path))
    r = cli.run(MEUSE, "-o", "dem.tif", "-o", "t.gpkg", "--res", "50", *extra, cwd=tmp_path,
                code=code)  # fmt: skip
    line = _error_line(r)
    assert message in line, line
    if code == 1:
        assert r.output.strip() == line
    assert sorted(os.listdir(tmp_path)) == before


def test_the_job_reads_a_base_as_a_level_or_a_path():
    assert Job(inputs=[MEUSE], outputs=["x.tif"], base="12.5").base == 12.5
    assert Job(inputs=[MEUSE], outputs=["x.tif"], base=3).base == 3.0
    assert Job(inputs=[MEUSE], outputs=["x.tif"], base=LUXEMBOURG).base == LUXEMBOURG
    for bad in (float("nan"), "inf", True, ""):
        with pytest.raises(ParameterError):
            Job(inputs=[MEUSE], outputs=["x.tif"], base=bad)
    with pytest.raises(ParameterError, match="neither a number"):
        Job(inputs=[MEUSE], outputs=["x.tif"], base="no-such.tif").validate()


def test_a_raster_without_data_under_the_tin_is_refused(tmp_path):
    with rasterio.open(tmp_path / "empty.tif", "w", driver="GTiff", width=10, height=10,
                       count=1, dtype="float32", nodata=-1, crs="EPSG:28992",
                       transform=from_origin(178000, 334000, 500, 500)) as ds:  # fmt: skip
        ds.write(np.full((1, 10, 10), -1, np.float32))
    with pytest.raises(InputError, match="has no data cell under the TIN"):
        run(Job(inputs=[MEUSE], outputs=[tmp_path / "t.gpkg"], base=tmp_path / "empty.tif"))
    assert sorted(os.listdir(tmp_path)) == ["empty.tif"]


# --- tiles ---------------------------------------------------------------------------------


def test_tiled_volumes_equal_the_one_runs_bit_for_bit(tmp_path):
    """Each tile's volume is of the triangles it owns, handed to the batch as exact parts: the
    batch's cut, fill, area and each area's row are the one run's to the bit, against a level
    and against a raster whose windows differ from tile to tile."""
    import fiona
    from shapely.geometry import mapping

    from tiles_support import ORIGIN, boxes, files_of, fringe_points
    from tinbuild.collection import batch_report, plan_tiles, run_tiles

    xyz = fringe_points(np.random.default_rng(21), 200, 100, 1200)
    inputs = files_of(xyz, tmp_path, boxes([0, 100, 200], [0, 50, 100]))
    cells = np.random.default_rng(3).random((36, 66)) * 6 + 48
    cells[4, 7] = np.nan
    # cell sides that do not fall on round numbers: each tile reads another window of them
    profile = dict(
        driver="GTiff",
        width=66,
        height=36,
        count=1,
        dtype="float64",
        nodata=np.nan,
        transform=from_origin(ORIGIN[0] - 5.37, ORIGIN[1] + 107.13, 3.3, 3.3),
    )
    with rasterio.open(tmp_path / "base.tif", "w", **profile) as ds:
        ds.write(cells, 1)
    schema = {"geometry": "Polygon", "properties": {"name": "str"}}
    with fiona.open(tmp_path / "piles.gpkg", "w", driver="GPKG", schema=schema) as f:
        for name, (x, y, r) in {"a": (60, 40, 25), "b": (130, 70, 18)}.items():
            ring = shapely.Point(ORIGIN[0] + x, ORIGIN[1] + y).buffer(r, 12)
            f.write({"geometry": mapping(ring), "properties": {"name": name}})
    for base in (50.0, str(tmp_path / "base.tif")):
        options = dict(base=base, volume_areas=str(tmp_path / "piles.gpkg"))
        out = tmp_path / "tiles"
        out.mkdir(exist_ok=True)
        job = Job(inputs=inputs, outputs=[out / "t_{tile}.gpkg"], overwrite=True, **options)
        batch = run_tiles(plan_tiles(job, tile_size=40))
        assert batch.named("failed") == [] and batch.uncertified == []
        one = run(Job(inputs=inputs, outputs=[tmp_path / "one.gpkg"], overwrite=True, **options))
        tiled, single = batch_report(batch)["volume"], one.report["volume"]
        assert tiled["tiles"] > 10 and tiled["complete"]
        for key in ("cut", "fill", "net", "area"):
            assert tiled[key] == single[key], (base, key)
        assert [{k: a[k] for k in ("cut", "fill", "net", "area")} for a in single["areas"]] == (
            tiled["areas"]
        )
        assert batch.volume_line().startswith("volume against the ")


def test_tiles_refuse_base_with_skip_existing(tmp_path, cli):
    r = cli.run(MEUSE, "-o", "t_{tile}.gpkg", "--tile-size", "1000", "--base", "7",
                "--skip-existing", cwd=tmp_path, code=2)  # fmt: skip
    assert "--skip-existing cannot be combined with --base in tiles" in r.output


def test_tiled_dz_equals_the_one_runs_cell_for_cell(tmp_path):
    """--also dz in tiles: each tile's dz raster holds the cells of the one run's dz, against a
    level and against a raster base."""
    from tiles_support import ORIGIN, assert_same_dem, boxes, files_of, fringe_points, written
    from tinbuild.collection import plan_tiles, run_tiles

    xyz = fringe_points(np.random.default_rng(8), 120, 80, 500)
    inputs = files_of(xyz, tmp_path, boxes([0, 60, 120], [0, 80]))
    profile = dict(driver="GTiff", width=30, height=20, count=1, dtype="float64", nodata=np.nan,
                   transform=from_origin(ORIGIN[0] - 3.1, ORIGIN[1] + 83.7, 4.4, 4.4))  # fmt: skip
    with rasterio.open(tmp_path / "base.tif", "w", **profile) as ds:
        ds.write(np.random.default_rng(4).random((20, 30)) * 4 + 48, 1)
    for k, base in enumerate((50.0, str(tmp_path / "base.tif"))):
        out = tmp_path / f"tiles{k}"
        out.mkdir()
        grid = dict(res=0.9, tap=True, base=base, also="dz", dtype="float64")
        job = Job(inputs=inputs, outputs=[out / "d_{tile}.tif"], **grid)
        batch = run_tiles(plan_tiles(job, tile_size=30))
        assert batch.named("failed") == [] and batch.uncertified == []
        assert len(batch.named("done")) > 4
        run(Job(inputs=inputs, outputs=[tmp_path / f"one{k}.tif"], **grid))
        assert assert_same_dem(tmp_path / f"one{k}_dz.tif", written(out / "d_*_dz.tif")) > 5000
