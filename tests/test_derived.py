"""Slope, aspect and hillshade rasters of the TIN's facets (--also): values, grid, coverage.

Each derived cell is the value of the triangle that claims the DEM cell (the same owner), so
the tests check (1) the per-triangle values against planes and a cone computed by hand, (2)
that the data cells are exactly the DEM's, (3) agreement with gdaldem on a smooth surface, and
(4) the command: file names, same grid, no clobbering, nothing left after an error.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import warnings

import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin

from tinbuild import Job, run, triangulate
from tinbuild.attributes import triangle_attributes
from tinbuild.derived import (
    DERIVED_NAMES,
    DerivedOptions,
    facet_values,
    float_nodata,
    parse_names,
    sibling_path,
)
from tinbuild.errors import InputError, OutputError
from tinbuild.grid import GridSpec
from tinbuild.io.write.raster_out import write_dem

ALL = ("slope", "aspect", "hillshade")  # the rasters of the facets; dz needs a base


def read(path):
    with rasterio.open(path) as ds:
        return ds.read(1), ds.profile


def f32_close(actual, expected, ulps=4):
    """|actual - expected| within a few float32 ulps of expected (float32 rounding only)."""
    expected = np.asarray(expected, dtype=np.float64)
    tol = ulps * np.spacing(np.abs(expected).astype(np.float32)).astype(np.float64)
    return np.abs(np.asarray(actual, dtype=np.float64) - expected) <= tol


def write_all(tmp_path, tin, grid, name="dem.tif", **kw):
    out = tmp_path / name
    info = write_dem(out, tin, grid, derived=ALL, **kw)
    dem, prof = read(out)
    sib = {n: read(sibling_path(out, n)) for n in ALL}
    return info, dem, prof, sib


def plane_tin(a, b, c=50.0, n=800, seed=1, size=(200.0, 120.0), x0=500_000.0, y0=4_000_000.0):
    rng = np.random.default_rng(seed)
    x = x0 + rng.uniform(0, size[0], n)
    y = y0 + rng.uniform(0, size[1], n)
    z = a * (x - x0) + b * (y - y0) + c
    return triangulate(np.column_stack([x, y, z]))


def grid_for(tin, res, crs="EPSG:32633"):
    return GridSpec.from_options(points_xy=tin.points[:, :2], res=(res, res), crs=crs)


def expected_hillshade(a, b, z_factor, azimuth, altitude):
    """gdaldem's shade for the plane z = a x + b y, written from its documented formula:
    255-scaled cosine of the angle between the surface normal and the sun, as 1 + 254 * cos
    (0 is nodata), with slope and aspect angles (zenith = 90 - altitude)."""
    p, q = z_factor * a, z_factor * b
    slope = math.atan(math.hypot(p, q))
    zenith = math.radians(90.0 - altitude)
    if p == 0 and q == 0:
        cos_i = math.cos(zenith)
    else:
        # aspect as a compass angle of the downslope direction (-p, -q)
        aspect = math.atan2(-p, -q)
        cos_i = math.cos(zenith) * math.cos(slope) + math.sin(zenith) * math.sin(slope) * math.cos(
            math.radians(azimuth) - aspect
        )
    return int(round(1 + 254 * max(cos_i, 0.0)))


# --- names, options, per-triangle values --------------------------------------------------


def test_names_and_options():
    assert DERIVED_NAMES == (*ALL, "dz")
    assert parse_names("hillshade, slope") == ("slope", "hillshade")
    with pytest.raises(InputError, match="unknown derived raster 'slop'"):
        parse_names("slop")
    assert sibling_path("out/dem.tif", "slope") == os.path.join("out", "dem_slope.tif")
    assert sibling_path("a.b/dem.asc", "hillshade") == os.path.join("a.b", "dem_hillshade.asc")
    for bad in ({"z_factor": 0}, {"z_factor": -1}, {"altitude": 91}, {"azimuth": math.nan}):
        with pytest.raises(InputError):
            DerivedOptions(**bad)
    assert float_nodata(-9999.0) == -9999.0
    assert math.isnan(float_nodata(math.nan))
    assert float_nodata(0.0) == -9999.0  # 0 is a real slope / aspect
    assert float_nodata(-0.1) == -9999.0  # not exact in float32


def test_slope_and_aspect_agree_with_the_vector_attributes():
    rng = np.random.default_rng(5)
    pts = np.column_stack([rng.uniform(0, 50, 300), rng.uniform(0, 50, 300), rng.normal(0, 3, 300)])
    tin = triangulate(pts)
    attrs = triangle_attributes(tin.points, tin.triangles)
    opt = DerivedOptions()
    slope = facet_values(tin.points, tin.triangles, "slope", opt)
    aspect = facet_values(tin.points, tin.triangles, "aspect", opt)
    assert slope.dtype == aspect.dtype == np.float32
    assert np.array_equal(slope, attrs["slope_deg"].astype(np.float32))
    pct = facet_values(tin.points, tin.triangles, "slope", DerivedOptions(percent=True))
    assert np.array_equal(pct, attrs["slope_pct"].astype(np.float32))
    vector = attrs["aspect"].astype(np.float32)
    vector[vector == 360] = 0  # float32 rounding of 359.99999...; the raster keeps [0, 360)
    assert (attrs["aspect"] >= 0).all()  # no flat facet here
    assert np.array_equal(aspect, vector)


def test_z_factor_scales_the_gradient():
    tin = plane_tin(0.3, -0.4, n=200)
    s2 = facet_values(tin.points, tin.triangles, "slope", DerivedOptions(z_factor=2.0))
    assert f32_close(s2, math.degrees(math.atan(2 * 0.5))).all()
    a2 = facet_values(tin.points, tin.triangles, "aspect", DerivedOptions(z_factor=2.0))
    a1 = facet_values(tin.points, tin.triangles, "aspect", DerivedOptions())
    assert np.array_equal(a1, a2)  # aspect does not depend on a positive z factor


# --- planes: exact values everywhere the DEM has data -------------------------------------


@pytest.mark.parametrize("a,b", [(0.3, -0.2), (-1.7, 0.45), (0.02, 0.9)])
def test_plane_values_everywhere_inside_the_hull(tmp_path, a, b):
    tin = plane_tin(a, b)
    grid = grid_for(tin, 1.0)
    info, dem, prof, sib = write_all(tmp_path, tin, grid)
    data = dem != prof["nodata"]
    assert data.sum() > 0.9 * data.size  # a plane on a random point set fills its hull
    slope, sprof = sib["slope"]
    aspect, aprof = sib["aspect"]
    shade, hprof = sib["hillshade"]
    # no lost edge pixel: the data cells of every sibling are exactly the DEM's
    assert np.array_equal(slope != sprof["nodata"], data)
    assert np.array_equal(aspect != aprof["nodata"], data)
    assert np.array_equal(shade != hprof["nodata"], data)
    exp_slope = math.degrees(math.atan(math.hypot(a, b)))
    exp_aspect = math.degrees(math.atan2(-a, -b)) % 360.0
    assert f32_close(slope[data], exp_slope).all()
    assert f32_close(aspect[data], exp_aspect).all()
    assert (shade[data] == expected_hillshade(a, b, 1.0, 315.0, 45.0)).all()
    assert info["cells_with_data"] == int(data.sum())


@pytest.mark.parametrize(
    "a,b,aspect",
    [(0.0, -0.5, 0.0), (-0.5, 0.0, 90.0), (0.0, 0.5, 180.0), (0.5, 0.0, 270.0)],
    ids=["north", "east", "south", "west"],
)
def test_aspect_of_planes_facing_n_e_s_w(a, b, aspect):
    tin = plane_tin(a, b, n=300, seed=7)
    got = facet_values(tin.points, tin.triangles, "aspect", DerivedOptions())
    assert (got == np.float32(aspect)).all(), np.unique(got)


def test_flat_plane(tmp_path):
    tin = plane_tin(0.0, 0.0, n=200, seed=3)
    grid = grid_for(tin, 2.0)
    _, dem, prof, sib = write_all(tmp_path, tin, grid)
    data = dem != prof["nodata"]
    assert (sib["slope"][0][data] == 0).all()
    # a flat facet has no aspect: gdaldem's default, the nodata value
    assert (sib["aspect"][0] == sib["aspect"][1]["nodata"]).all()
    assert (sib["hillshade"][0][data] == round(1 + 254 * math.sin(math.radians(45)))).all()
    out = tmp_path / "z" / "dem.tif"
    out.parent.mkdir()
    write_dem(out, tin, grid, derived=("aspect",),
              derived_options=DerivedOptions(zero_for_flat=True))  # fmt: skip
    asp, ap = read(sibling_path(out, "aspect"))
    assert (asp[data] == 0).all() and (asp[~data] == ap["nodata"]).all()


@pytest.mark.parametrize(
    "a,b,zf,az,alt",
    [(0.3, -0.2, 1, 315, 45), (0.05, 0.7, 2.5, 100, 30), (-0.9, 0.1, 1, 10, 70),
     (1.7, 1.1, 0.5, 225, 20), (0.0, -0.4, 3, 0, 89)],
)  # fmt: skip
def test_hillshade_of_a_plane_against_the_formula(a, b, zf, az, alt):
    tin = plane_tin(a, b, n=200, seed=11)
    opt = DerivedOptions(z_factor=zf, azimuth=az, altitude=alt)
    got = facet_values(tin.points, tin.triangles, "hillshade", opt)
    assert got.dtype == np.uint8
    assert (got == expected_hillshade(a, b, zf, az, alt)).all(), np.unique(got)


def test_trimmed_triangles_are_nodata_in_every_sibling(tmp_path):
    tin = plane_tin(0.2, 0.1, n=400, seed=2)
    centroid_x = tin.points[tin.triangles, 0].mean(axis=1)
    keep = centroid_x < np.median(centroid_x)
    grid = grid_for(tin, 1.0)
    _, dem, prof, sib = write_all(tmp_path, tin, grid, keep=keep)
    data = dem != prof["nodata"]
    assert 0.3 * data.size < data.sum() < 0.7 * data.size
    for name in ALL:
        values, p = sib[name]
        assert np.array_equal(values != p["nodata"], data), name


# --- a cone: constant slope away from the apex ----------------------------------------------


@pytest.mark.parametrize("sign", [1.0, -1.0], ids=["z=r", "z=-r"])
def test_cone_slope_is_constant(tmp_path, sign):
    # Rings of radius 1..60 with 720 points on the same rays. Every facet joins a chord of one
    # ring to a point of the next ring on one of the chord's rays (or to the apex), so its
    # slope is atan(1 / cos(d / 2)), d = 0.5 degrees: 45.00109 degrees, exactly the same for
    # every facet (45 degrees is the smooth cone's, which no chord plane has).
    k = 720
    theta = np.arange(k) * (2 * np.pi / k)
    rings = [np.zeros((1, 3))]
    for r in range(1, 61):
        rings.append(np.column_stack([r * np.cos(theta), r * np.sin(theta), np.full(k, sign * r)]))
    pts = np.concatenate(rings)
    tin = triangulate(pts)
    grid = GridSpec(transform=from_origin(-60, 60, 0.5, 0.5), width=240, height=240,
                    crs="EPSG:32633")  # fmt: skip
    _, dem, prof, sib = write_all(tmp_path, tin, grid)
    slope, sprof = sib["slope"]
    data = dem != prof["nodata"]
    assert np.array_equal(slope != sprof["nodata"], data)
    rows, cols = np.indices(dem.shape)
    xc, yc = -60 + (cols + 0.5) * 0.5, 60 - (rows + 0.5) * 0.5
    r = np.hypot(xc, yc)
    away = data & (r > 2)
    expected = math.degrees(math.atan(1 / math.cos(math.radians(0.25))))
    assert f32_close(slope[away], expected).all()
    assert abs(expected - 45) < 0.0011
    # the aspect points down the cone: outwards for z = -r, inwards for z = r
    aspect = sib["aspect"][0].astype(np.float64)
    outward = np.degrees(np.arctan2(xc, yc)) % 360
    expected_aspect = outward if sign < 0 else (outward + 180) % 360
    diff = np.abs(aspect - expected_aspect)[away]
    assert (np.minimum(diff, 360 - diff) <= 0.25 + 1e-3).all()  # within half a ray spacing


# --- against gdaldem ----------------------------------------------------------------------


@pytest.mark.skipif(shutil.which("gdaldem") is None, reason="gdaldem (gdal-bin) not installed")
def test_close_to_gdaldem_on_a_smooth_surface(tmp_path):
    """gdaldem differentiates the DEM over a 3 x 3 window (Horn); we take each facet's own
    plane. Both estimate the gradient of the same smooth surface, with errors of a different
    kind: a facet's gradient is off by about (point spacing) x (curvature) -- here spacing
    about 1.7 and second derivatives up to 0.015, so up to about 1.5 degrees of slope -- and
    Horn's window smooths over 2 cells. So the two agree closely, not exactly: measured on
    this surface median 0.14 degrees of slope (99th percentile 0.8), 0.4 degrees of aspect
    (95th percentile 2.4, where slope > 2 degrees), hillshade median 0 and 99th percentile 2
    (of 255). The limits below are about 1.5 times those."""
    rng = np.random.default_rng(1)
    xy = rng.uniform(0, 1, (40000, 2)) * [400, 300]
    z = 20 * np.sin(xy[:, 0] / 40) * np.cos(xy[:, 1] / 50) + 0.001 * xy[:, 0] ** 2
    tin = triangulate(np.column_stack([xy, z]))
    grid = GridSpec(transform=from_origin(0, 300, 2, 2), width=200, height=150,
                    crs="EPSG:32631")  # fmt: skip
    out = tmp_path / "d.tif"
    write_dem(out, tin, grid, derived=ALL)
    dem, prof = read(out)
    data = dem != prof["nodata"]
    # away from the edges: three cells in from any nodata or border cell
    inner = data.copy()
    for _ in range(3):
        shrunk = inner.copy()
        shrunk[1:, :] &= inner[:-1, :]
        shrunk[:-1, :] &= inner[1:, :]
        shrunk[:, 1:] &= inner[:, :-1]
        shrunk[:, :-1] &= inner[:, 1:]
        shrunk[[0, -1], :] = False
        shrunk[:, [0, -1]] = False
        inner = shrunk
    assert inner.sum() > 0.8 * inner.size
    ours, theirs = {}, {}
    for name in ALL:
        g = tmp_path / f"g_{name}.tif"
        subprocess.run(["gdaldem", name, "-q", str(out), str(g)], check=True)
        theirs[name] = read(g)[0].astype(np.float64)[inner]
        ours[name] = read(sibling_path(out, name))[0].astype(np.float64)[inner]
    ds = np.abs(ours["slope"] - theirs["slope"])
    assert np.median(ds) < 0.25 and np.percentile(ds, 99) < 1.2 and ds.max() < 2.5
    steep = ours["slope"] > 2
    da = np.abs(ours["aspect"] - theirs["aspect"])[steep]
    da = np.minimum(da, 360 - da)
    assert np.median(da) < 0.6 and np.percentile(da, 95) < 3.6
    dh = np.abs(ours["hillshade"] - theirs["hillshade"])
    assert np.median(dh) <= 1 and np.percentile(dh, 99) <= 3 and dh.max() <= 8


@pytest.mark.skipif(shutil.which("gdaldem") is None, reason="gdaldem (gdal-bin) not installed")
@pytest.mark.parametrize("a,b", [(0.3, -0.2), (-0.9, 0.1), (1.7, 1.1)])
def test_equal_to_gdaldem_on_a_plane_and_no_lost_edge_pixel(tmp_path, a, b):
    """On a plane gdaldem's 3 x 3 window is exact too: its hillshade equals ours byte for byte
    wherever it has data (a float64 DEM, so that gdaldem sees the plane unrounded); slope and
    aspect agree to 1e-3 degrees (measured at most 4e-4: gdaldem computes in float32). And
    gdaldem loses the cells next to nodata, which we keep."""
    tin = plane_tin(a, b, n=1500, seed=21, size=(100.0, 80.0))
    grid = grid_for(tin, 1.0)
    out = tmp_path / "d.tif"
    write_dem(out, tin, grid, derived=ALL, dtype="float64")
    for name, tol in (("slope", 1e-3), ("aspect", 1e-3), ("hillshade", 0)):
        g = tmp_path / f"g_{name}.tif"
        subprocess.run(["gdaldem", name, "-q", str(out), str(g)], check=True)
        theirs, tp = read(g)
        ours, op = read(sibling_path(out, name))
        t_data, o_data = theirs != tp["nodata"], ours != op["nodata"]
        assert (o_data | ~t_data).all()  # every gdaldem data cell is one of ours
        assert o_data.sum() > t_data.sum() + 100  # and we keep the edge cells it loses
        diff = np.abs(theirs.astype(np.float64) - ours.astype(np.float64))[t_data]
        assert diff.max() <= tol, (name, diff.max())


# --- the writer: formats, grid, atomicity ---------------------------------------------------


@pytest.fixture(scope="module")
def small_tin():
    return plane_tin(0.25, -0.1, n=300, seed=4)


def test_same_grid_types_and_creation_options(tmp_path, small_tin):
    grid = grid_for(small_tin, 2.0)
    write_dem(tmp_path / "dem.tif", small_tin, grid, derived=ALL, overviews=True,
              creation_options={"COMPRESS": "LZW"})  # fmt: skip
    assert sorted(os.listdir(tmp_path)) == sorted(
        ["dem.tif", "dem_slope.tif", "dem_aspect.tif", "dem_hillshade.tif"]
    )
    with rasterio.open(tmp_path / "dem.tif") as d:
        ref = (d.transform, d.width, d.height, d.crs)
    expect = {"slope": ("float32", -9999.0), "aspect": ("float32", -9999.0),
              "hillshade": ("uint8", 0.0)}  # fmt: skip
    for name in ALL:
        with rasterio.open(tmp_path / f"dem_{name}.tif") as ds:
            assert (ds.transform, ds.width, ds.height, ds.crs) == ref
            assert (ds.dtypes[0], ds.nodata) == expect[name]
            assert ds.tags(ns="IMAGE_STRUCTURE")["COMPRESSION"] == "LZW"
            assert ds.overviews(1), name
            if name == "hillshade":
                assert ds.tags(ns="IMAGE_STRUCTURE").get("PREDICTOR") == "2"


def test_ascii_grid_siblings(tmp_path, small_tin):
    grid = grid_for(small_tin, 2.0)
    write_dem(tmp_path / "dem.asc", small_tin, grid, derived=ALL)
    names = sorted(os.listdir(tmp_path))
    assert names == sorted(
        f"dem{s}{e}" for s in ("", "_slope", "_aspect", "_hillshade") for e in (".asc", ".prj")
    )
    tif = tmp_path / "t" / "dem.tif"
    tif.parent.mkdir()
    write_dem(tif, small_tin, grid, derived=ALL)
    for name in ALL:
        a, pa = read(tmp_path / f"dem_{name}.asc")
        t, pt = read(sibling_path(tif, name))
        assert pa["transform"] == pt["transform"] and pa["nodata"] == pt["nodata"]
        assert np.array_equal(a, t), name


def test_nan_nodata_and_a_nodata_that_could_be_a_slope(tmp_path, small_tin):
    grid = grid_for(small_tin, 2.0)
    write_dem(tmp_path / "n.tif", small_tin, grid, derived=("slope",), nodata=math.nan)
    _, p = read(tmp_path / "n_slope.tif")
    assert math.isnan(p["nodata"])
    write_dem(tmp_path / "z.tif", small_tin, grid, derived=("slope",), nodata=0.0)
    s, p = read(tmp_path / "z_slope.tif")
    dem, dp = read(tmp_path / "z.tif")
    assert p["nodata"] == -9999.0 and np.array_equal(s == -9999.0, dem == 0.0)


def test_float64_dem_gets_float32_siblings(tmp_path, small_tin):
    grid = grid_for(small_tin, 2.0)
    write_dem(tmp_path / "d.tif", small_tin, grid, derived=ALL, dtype="float64", nodata=-32768)
    dem, dp = read(tmp_path / "d.tif")
    assert dp["dtype"] == "float64"
    for name, dtype, nodata in (("slope", "float32", -32768), ("aspect", "float32", -32768),
                                ("hillshade", "uint8", 0)):  # fmt: skip
        values, p = read(tmp_path / f"d_{name}.tif")
        assert (p["dtype"], p["nodata"]) == (dtype, nodata)
        assert np.array_equal(values != nodata, dem != -32768)


def test_existing_sibling_is_refused_and_nothing_written(tmp_path, small_tin):
    grid = grid_for(small_tin, 2.0)
    (tmp_path / "dem_aspect.tif").write_bytes(b"keep me")
    with pytest.raises(OutputError, match="dem_aspect.tif"):
        write_dem(tmp_path / "dem.tif", small_tin, grid, derived=ALL)
    assert os.listdir(tmp_path) == ["dem_aspect.tif"]
    assert (tmp_path / "dem_aspect.tif").read_bytes() == b"keep me"
    write_dem(tmp_path / "dem.tif", small_tin, grid, derived=ALL, overwrite=True)
    assert read(tmp_path / "dem_aspect.tif")[1]["dtype"] == "float32"


def test_error_while_writing_leaves_nothing(tmp_path, small_tin):
    grid = grid_for(small_tin, 2.0)
    calls = []

    def progress(done, total):
        calls.append(done)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_dem(tmp_path / "dem.tif", small_tin, grid, derived=ALL, progress=progress,
                  qgis_style=True)  # fmt: skip
    assert calls and os.listdir(tmp_path) == []
    with pytest.raises(OutputError, match="creation option"):
        write_dem(tmp_path / "dem.tif", small_tin, grid, derived=ALL,
                  creation_options={"COMPRESS": "NOPE"})  # fmt: skip
    assert os.listdir(tmp_path) == []


# --- the command ----------------------------------------------------------------------------


@pytest.fixture
def csv(tmp_path):
    rng = np.random.default_rng(9)
    n = 400
    x = 400_000 + np.round(rng.uniform(0, 80, n), 3)
    y = 6_000_000 + np.round(rng.uniform(0, 50, n), 3)
    z = 0.4 * (x - 400_000) + 0.1 * (y - 6_000_000) + 12
    path = tmp_path / "pts.csv"
    np.savetxt(path, np.column_stack([x, y, z]), fmt="%.4f", delimiter=",", header="x,y,z",
               comments="")  # fmt: skip
    return path


def test_run_writes_the_siblings_on_the_dem_grid(tmp_path, csv):
    result = run(Job(inputs=[csv], outputs=[tmp_path / "dem.tif"], res=2, crs="EPSG:32632",
                     also="slope,hillshade", z_factor=2, azimuth=270, altitude=30))  # fmt: skip
    assert sorted(os.listdir(tmp_path)) == ["dem.tif", "dem_hillshade.tif", "dem_slope.tif",
                                            "pts.csv"]  # fmt: skip
    derived = result.outputs[0]["derived"]
    assert sorted(derived) == ["hillshade", "slope"]
    assert derived["slope"]["path"] == str(tmp_path / "dem_slope.tif")
    assert not result.warnings
    dem, dp = read(tmp_path / "dem.tif")
    slope, sp = read(tmp_path / "dem_slope.tif")
    shade, hp = read(tmp_path / "dem_hillshade.tif")
    for p in (sp, hp):
        assert (p["transform"], p["width"], p["height"], p["crs"]) == (
            dp["transform"], dp["width"], dp["height"], dp["crs"])  # fmt: skip
    assert (dp["width"], dp["height"]) == (result.grid.width, result.grid.height)
    data = dem != dp["nodata"]
    assert np.array_equal(slope != sp["nodata"], data)
    assert f32_close(slope[data], math.degrees(math.atan(2 * math.hypot(0.4, 0.1)))).all()
    assert (shade[data] == expected_hillshade(0.4, 0.1, 2.0, 270.0, 30.0)).all()
    run(Job(inputs=[csv], outputs=[tmp_path / "dem.tif"], res=2, also="slope",
            slope_percent=True, overwrite=True))  # fmt: skip
    slope, _ = read(tmp_path / "dem_slope.tif")
    assert f32_close(slope[data], 100 * math.hypot(0.4, 0.1)).all()


def test_run_refuses_existing_siblings_before_any_work(tmp_path, csv):
    (tmp_path / "dem_hillshade.tif").write_bytes(b"old")
    job = Job(inputs=[csv], outputs=[tmp_path / "dem.tif"], res=2, also="hillshade")
    with pytest.raises(OutputError, match="dem_hillshade.tif already exists; use overwrite") as e:
        run(job)
    assert e.value.written == []
    assert sorted(os.listdir(tmp_path)) == ["dem_hillshade.tif", "pts.csv"]
    assert (tmp_path / "dem_hillshade.tif").read_bytes() == b"old"
    result = run(job.replace(overwrite=True))
    assert read(tmp_path / "dem_hillshade.tif")[1]["dtype"] == "uint8"
    assert result.written == [str(tmp_path / "dem.tif")]


def test_run_leaves_nothing_after_an_error(tmp_path, csv):
    with pytest.raises(OutputError, match="creation option") as err:
        run(Job(inputs=[csv], outputs=[tmp_path / "dem.tif"], res=2,
                also="slope,aspect,hillshade", co=["COMPRESS=NOPE"]))  # fmt: skip
    assert err.value.written == []
    assert os.listdir(tmp_path) == ["pts.csv"]


def test_cli_bad_creation_option_is_one_error_line(tmp_path, csv, cli):
    r = cli.run(csv, "-o", "dem.tif", "-r", "2", "--also", "slope,aspect,hillshade",
                "--co", "COMPRESS=NOPE", cwd=tmp_path, code=1)  # fmt: skip
    errors = [line for line in r.stderr.splitlines() if line.startswith("Error: ")]
    assert errors == [r.stderr.splitlines()[-1]] and "bad creation option" in errors[0]
    assert os.listdir(tmp_path) == ["pts.csv"]


def test_cli_usage_errors(tmp_path, csv, cli):
    r = cli.run(csv, "-o", "dem.tif", "--also", "slope,aspekt", cwd=tmp_path, code=2)
    assert "unknown derived raster 'aspekt'" in r.output
    r = cli.run(csv, "-o", "tin.gpkg", "--also", "slope", cwd=tmp_path, code=2)
    assert "add a raster output" in r.output
    r = cli.run(
        csv, "-o", "dem.tif", "-o", "dem_slope.tif", "--also", "slope", cwd=tmp_path, code=2
    )
    assert "dem_slope.tif would be written for both" in r.output
    r = cli.run(csv, "-o", "dem.tif", "--also", "slope", "--altitude", "95", cwd=tmp_path, code=2)
    r = cli.run(csv, "-o", "dem.tif", "--also", "slope", "--z-factor", "0", cwd=tmp_path, code=2)
    r = cli.run(
        csv, "-o", "dem.tif", "--also", "hillshade", "--azimuth", "inf", cwd=tmp_path, code=2
    )
    assert "must be a finite number" in r.output
    assert os.listdir(tmp_path) == ["pts.csv"]


def test_cli_warns_about_unused_sun_options_and_degrees(tmp_path, csv, cli):
    r = cli.run(csv, "-o", "dem.tif", "-r", "2", "--also", "slope", "--azimuth", "10", cwd=tmp_path)
    assert "--azimuth only applies to --also hillshade; ignored" in r.output
    lonlat = tmp_path / "ll.csv"
    rng = np.random.default_rng(2)
    xy = np.column_stack([6 + rng.uniform(0, 0.01, 200), 50 + rng.uniform(0, 0.01, 200)])
    np.savetxt(lonlat, np.column_stack([xy, 100 + 1000 * xy[:, 0]]), delimiter=",",
               header="lon,lat,z", comments="", fmt="%.6f")  # fmt: skip
    r = cli.run(lonlat, "--crs", "EPSG:4326", "-o", "ll.tif", "-r", "0.0005",
                "--also", "hillshade", cwd=tmp_path)  # fmt: skip
    assert "the DEM is in degrees" in r.output and "--z-factor" in r.output


@pytest.mark.parametrize("a,b", [(3e297, -2e297), (-1e296, 4e297)])
def test_huge_z_derived_rasters_without_numpy_overflow_warnings(a, b):
    # z ~ 1e300: the squares in the hillshade's normalisation overflowed ("overflow
    # encountered in multiply" reached the user) and every facet got the shade of a NaN
    tin = plane_tin(a, b, n=300, seed=5)
    assert np.abs(tin.points[:, 2]).max() > 1e299
    opts = [DerivedOptions(), DerivedOptions(azimuth=100, altitude=30, percent=True)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for opt in opts:
            shade = facet_values(tin.points, tin.triangles, "hillshade", opt)
            assert (shade == expected_hillshade(a, b, 1.0, opt.azimuth, opt.altitude)).all()
            slope = facet_values(tin.points, tin.triangles, "slope", opt)
            if opt.percent:  # 3.6e299 % does not fit float32: inf, as documented
                assert np.isinf(slope).all() and (slope > 0).all()
            else:
                np.testing.assert_allclose(slope, 90.0)
            aspect = facet_values(tin.points, tin.triangles, "aspect", opt)
            want = math.degrees(math.atan2(-a, -b)) % 360
            np.testing.assert_allclose(aspect, want, atol=1e-4)


def test_z_near_1e308_derived_rasters_are_finite_without_warnings():
    # z differences of 3.4e308 overflow: the normals were inf / NaN
    rng = np.random.default_rng(8)
    xy = rng.uniform(0, 100, (200, 2))
    z = np.where(rng.random(200) < 0.5, -1.7e308, 1.7e308)
    tin = triangulate(np.column_stack([xy, z]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        values = {n: facet_values(tin.points, tin.triangles, n, DerivedOptions()) for n in ALL}
    assert np.isfinite(values["slope"]).all() and (values["slope"] <= 90).all()
    aspect = values["aspect"]
    flat = triangle_attributes(tin.points, tin.triangles)["aspect"] == -1
    assert ((aspect[~flat] >= 0) & (aspect[~flat] < 360)).all()
    # the facets are (numerically) vertical: cos i = cos(altitude) cos(azimuth - aspect)
    asp = np.radians(triangle_attributes(tin.points, tin.triangles)["aspect"][~flat])
    cos_i = math.cos(math.radians(45)) * np.cos(math.radians(315) - asp)
    want = np.rint(1 + 254 * np.clip(cos_i, 0, 1))
    assert np.abs(values["hillshade"][~flat].astype(int) - want).max() <= 1


def test_hillshade_of_tiny_facets_no_longer_flat_black():
    # coordinates and z ~ 1e-99: the squares of the normal's components underflowed to 0 and
    # 0 / 0 gave half of the facets the shade 1; the same surface scaled up is the reference
    rng = np.random.default_rng(11)
    xyz = np.column_stack([rng.random((500, 2)) * 100, rng.normal(0, 10, 500)])
    big = triangulate(xyz)
    tiny = triangulate(xyz * 2.0**-330)
    assert (big.triangles == tiny.triangles).all()
    opt = DerivedOptions(z_factor=3, azimuth=10, altitude=80)
    want = facet_values(big.points, big.triangles, "hillshade", opt)
    got = facet_values(tiny.points, tiny.triangles, "hillshade", opt)
    assert (got == want).all()
