"""Breaklines through the command: --breaklines, --soft-breaklines, --breakline-z, --clip
rings as constraints, the edges' constraint attribute, the DEM across a ridge, bad inputs."""

import os

import fiona
import numpy as np
import pytest
import rasterio
import shapely
from click.testing import CliRunner

from tinbuild.cli.main import cli
from tinbuild.errors import InputError
from tinbuild.io.lines_in import read_lines

CRS = "EPSG:25832"


def run(args, ok=True):
    result = CliRunner().invoke(cli, [str(a) for a in args])
    if ok:
        assert result.exit_code == 0, (result.output, result.exception)
    return result


def fail(folder, args, code=1):
    before = sorted(os.listdir(folder))
    result = run(args, ok=False)
    assert result.exit_code == code, (result.output, result.exception)
    errors = [line for line in result.stderr.splitlines() if line.startswith("Error: ")]
    assert len(errors) == 1, result.stderr
    assert "Traceback" not in result.output
    assert sorted(os.listdir(folder)) == before, "the folder changed"
    return errors[0]


def write_csv(path, xyz):
    with open(path, "w") as fh:
        fh.write("x,y,z\n")
        for x, y, z in xyz:
            fh.write(f"{float(x)!r},{float(y)!r},{float(z)!r}\n")


def write_lines(path, lines, crs=CRS, z=True):
    gtype = "3D LineString" if z else "LineString"
    schema = {"geometry": gtype, "properties": {"name": "str"}}
    with fiona.open(path, "w", driver="GPKG", schema=schema, crs=crs) as dst:
        for i, line in enumerate(lines):
            geom = shapely.LineString(line if z else [p[:2] for p in line])
            dst.write({"geometry": shapely.geometry.mapping(geom), "properties": {"name": str(i)}})


def ridge(x):
    return 10.0 - 0.1 * np.abs(x - 50.5)


@pytest.fixture
def ridge_data(tmp_path):
    rng = np.random.default_rng(4)
    xy = rng.random((1500, 2)) * 100
    xy = np.vstack([xy, [[0, 0], [100, 0], [0, 100], [100, 100]]])
    xyz = np.column_stack([xy, ridge(xy[:, 0])])
    write_csv(tmp_path / "pts.csv", xyz)
    # the ridge line along x = 50.5 at z = 10, from one edge of the data to the other
    ys = np.linspace(0.0, 100.0, 11)
    write_lines(tmp_path / "ridge.gpkg", [[(50.5, y, 10.0) for y in ys]])
    return tmp_path


def test_dem_profile_across_a_ridge_stays_on_the_line(ridge_data):
    """Cell centres at x = 50.5 lie on the ridge line: with the breakline the DEM holds the
    line's elevation there; without it the TIN cuts the ridge and the DEM sags below it."""
    d = ridge_data
    common = ["--crs", CRS, "--res", "1", "--bounds", "0", "0", "101", "100"]
    run([d / "pts.csv", "-o", d / "with.tif", "--breaklines", d / "ridge.gpkg", *common])
    run([d / "pts.csv", "-o", d / "without.tif", *common])
    with rasterio.open(d / "with.tif") as src:
        col = src.index(50.5, 50.0)[1]
        assert src.xy(0, col)[0] == 50.5
        with_profile = src.read(1)[:, col]
        across = src.read(1)[50, 40:61]
    with rasterio.open(d / "without.tif") as src:
        without_profile = src.read(1)[:, col]
    np.testing.assert_allclose(with_profile, 10.0, rtol=0, atol=1e-5)  # float32 cells
    assert (10.0 - without_profile).max() > 0.01
    # across the ridge the DEM rises to the line and falls on the other side
    assert np.argmax(across) == 50 - 40
    np.testing.assert_allclose(across, ridge(np.arange(40, 61) + 0.5), rtol=0, atol=0.05)


def test_edges_layer_carries_the_constraint(ridge_data, tmp_path):
    d = ridge_data
    write_lines(d / "soft.gpkg", [[(10.0, 10.0, 9.0), (30.0, 80.0, 7.0)]])
    run(
        [d / "pts.csv", "-o", d / "t.gpkg", "--crs", CRS]
        + ["--breaklines", d / "ridge.gpkg", "--soft-breaklines", d / "soft.gpkg"]
        + ["--report", d / "r.json", "--verify"]
    )
    import json

    report = json.loads((d / "r.json").read_text())["breaklines"]
    assert report["segments"] == 11 and report["constrained_edges"] >= 11
    assert report["hard_files"] == [str(d / "ridge.gpkg")]
    with fiona.open(d / "t.gpkg", layer="edges") as src:
        kinds = [f.properties["constraint"] for f in src]
        hard = [
            shapely.geometry.shape(f.geometry) for f in src if f.properties["constraint"] == "hard"
        ]
    assert set(kinds) == {"none", "hard", "soft"}
    # the hard edges are exactly the ridge line, in pieces
    assert shapely.union_all(hard).length == pytest.approx(100.0, rel=1e-12)
    assert all(abs(x - 50.5) == 0 for g in hard for x, _y, _z in g.coords)
    assert kinds.count("soft") >= 1


def test_lines_without_z_take_the_points_surface(tmp_path):
    rng = np.random.default_rng(8)
    xy = rng.random((400, 2)) * 100
    xyz = np.column_stack([xy, 2.0 * xy[:, 0] + 0.5 * xy[:, 1]])
    write_csv(tmp_path / "p.csv", xyz)
    line = [(20.0, 20.0, 0.0), (60.0, 70.0, 0.0), (80.0, 30.0, 0.0)]
    write_lines(tmp_path / "flat.gpkg", line and [line], z=False)
    run(
        [
            tmp_path / "p.csv",
            "-o",
            tmp_path / "t.gpkg",
            "--crs",
            CRS,
            "--breaklines",
            tmp_path / "flat.gpkg",
        ]
    )
    with fiona.open(tmp_path / "t.gpkg", layer="nodes") as src:
        nodes = [f.geometry.coordinates for f in src]
    found = {(x, y): z for x, y, z in nodes}
    for x, y, _ in line:
        assert found[(x, y)] == pytest.approx(2 * x + 0.5 * y, abs=1e-9)


def test_breakline_z_surface_overrides_the_lines_z(tmp_path):
    rng = np.random.default_rng(9)
    xy = rng.random((300, 2)) * 100
    write_csv(tmp_path / "p.csv", np.column_stack([xy, xy[:, 0]]))
    write_lines(tmp_path / "l.gpkg", [[(30.0, 30.0, 500.0), (70.0, 60.0, 500.0)]])
    for mode, expect in (("line", 500.0), ("surface", None)):
        out = tmp_path / f"{mode}.gpkg"
        run(
            [
                tmp_path / "p.csv",
                "-o",
                out,
                "--crs",
                CRS,
                "--breaklines",
                tmp_path / "l.gpkg",
                "--breakline-z",
                mode,
            ]
        )
        with fiona.open(out, layer="nodes") as src:
            z = {(x, y): zz for x, y, zz in (f.geometry.coordinates for f in src)}
        assert z[(30.0, 30.0)] == pytest.approx(expect if expect else 30.0, abs=1e-9)


def test_zless_line_beyond_the_points_is_cut_with_a_warning(tmp_path):
    rng = np.random.default_rng(10)
    xy = rng.random((300, 2)) * 100
    write_csv(tmp_path / "p.csv", np.column_stack([xy, xy[:, 1]]))
    write_lines(
        tmp_path / "l.gpkg",
        [[(50.0, 50.0, 0), (250.0, 50.0, 0)], [(300, 300, 0), (400, 300, 0)]],
        z=False,
    )
    result = run(
        [
            tmp_path / "p.csv",
            "-o",
            tmp_path / "t.gpkg",
            "--crs",
            CRS,
            "--breaklines",
            tmp_path / "l.gpkg",
            "--verify",
        ]
    )
    assert "1 line(s) cut at its edge, 1 outside it dropped" in result.stderr
    with fiona.open(tmp_path / "t.gpkg", layer="edges") as src:
        hard = [
            shapely.geometry.shape(f.geometry) for f in src if f.properties["constraint"] == "hard"
        ]
    xs = [x for g in hard for x, _, _ in g.coords]
    assert min(xs) == 50.0 and max(xs) <= 100.0


def test_lines_in_another_crs_are_reprojected(ridge_data):
    d = ridge_data
    from pyproj import Transformer

    to_wgs = Transformer.from_crs(CRS, "EPSG:4326", always_xy=True)
    lon, lat = to_wgs.transform([50.5 + 500000, 50.5 + 500000], [5700010.0, 5700090.0])
    rng = np.random.default_rng(4)
    xy = rng.random((500, 2)) * 100 + [500000, 5700000]
    write_csv(d / "utm.csv", np.column_stack([xy, xy[:, 0] * 0]))
    write_lines(d / "wgs.gpkg", [[(lon[0], lat[0], 1.0), (lon[1], lat[1], 1.0)]], crs="EPSG:4326")
    result = run([d / "utm.csv", "-o", d / "t.gpkg", "--crs", CRS, "--breaklines", d / "wgs.gpkg"])
    assert "reprojected to the points'" in result.stderr
    with fiona.open(d / "t.gpkg", layer="edges") as src:
        hard = [
            shapely.geometry.shape(f.geometry) for f in src if f.properties["constraint"] == "hard"
        ]
    xs = [x for g in hard for x, _, _ in g.coords]
    assert min(xs) == pytest.approx(500050.5, abs=1e-6)


def test_clip_boundary_is_followed_exactly(ridge_data):
    d = ridge_data
    area = shapely.Polygon([(10, 10), (90, 15), (60, 85), (20, 60)])
    schema = {"geometry": "Polygon", "properties": {}}
    with fiona.open(d / "area.gpkg", "w", driver="GPKG", schema=schema, crs=CRS) as dst:
        dst.write({"geometry": shapely.geometry.mapping(area), "properties": {}})
    run([d / "pts.csv", "-o", d / "c.shp", "--crs", CRS, "--clip", d / "area.gpkg"])
    with fiona.open(d / "c.shp") as src:
        kept = shapely.union_all([shapely.geometry.shape(f.geometry) for f in src])
    assert kept.area == pytest.approx(area.area, rel=1e-12)
    assert area.symmetric_difference(kept).area < 1e-9 * area.area


# --- bad input: one line, exit 1, nothing written ------------------------------------------


def test_breakline_file_of_polygons_is_refused(ridge_data):
    d = ridge_data
    schema = {"geometry": "Polygon", "properties": {}}
    with fiona.open(d / "poly.gpkg", "w", driver="GPKG", schema=schema, crs=CRS) as dst:
        dst.write({"geometry": shapely.geometry.mapping(shapely.box(1, 1, 5, 5)), "properties": {}})
    msg = fail(
        d, [d / "pts.csv", "-o", d / "t.gpkg", "--crs", CRS, "--breaklines", d / "poly.gpkg"]
    )
    assert "breaklines must be lines" in msg and "--clip" in msg
    for kind, param in (("hard", "breaklines"), ("soft", "soft_breaklines")):
        with pytest.raises(InputError, match="breaklines must be lines") as err:
            read_lines(d / "poly.gpkg", kind)
        assert err.value.param == param


def test_empty_breakline_file_is_refused(ridge_data):
    d = ridge_data
    write_lines(d / "empty.gpkg", [])
    msg = fail(
        d, [d / "pts.csv", "-o", d / "t.gpkg", "--crs", CRS, "--breaklines", d / "empty.gpkg"]
    )
    assert "has no lines" in msg


def test_breaklines_entirely_outside_the_points_are_refused(ridge_data):
    d = ridge_data
    write_lines(d / "far.gpkg", [[(5000.0, 5000.0, 1.0), (5100.0, 5000.0, 1.0)]])
    msg = fail(d, [d / "pts.csv", "-o", d / "t.gpkg", "--crs", CRS, "--breaklines", d / "far.gpkg"])
    assert "every line lies outside the points" in msg
    write_lines(d / "far2d.gpkg", [[(5000.0, 5000.0, 1.0), (5100.0, 5000.0, 1.0)]], z=False)
    msg = fail(
        d, [d / "pts.csv", "-o", d / "t.gpkg", "--crs", CRS, "--soft-breaklines", d / "far2d.gpkg"]
    )
    assert "every line lies outside the points' TIN" in msg


def test_missing_breakline_file(ridge_data):
    d = ridge_data
    msg = fail(d, [d / "pts.csv", "-o", d / "t.gpkg", "--breaklines", d / "nope.gpkg"])
    assert "--breaklines file not found" in msg


def test_breakline_file_cannot_be_an_output(ridge_data):
    d = ridge_data
    msg = fail(
        d, [d / "pts.csv", "-o", d / "ridge.gpkg", "--overwrite", "--breaklines", d / "ridge.gpkg"]
    )
    assert "also an input" in msg


def test_duplicates_error_is_about_the_points_not_the_line_vertices(ridge_data):
    """A line vertex on an input point, and vertices shared by two lines, are not duplicate
    points: --duplicates error refuses only duplicate input points."""
    d = ridge_data
    xyz = np.loadtxt(d / "pts.csv", delimiter=",", skiprows=1)
    on_point = tuple(xyz[3])
    write_lines(
        d / "two.gpkg", [[on_point, (60.0, 60.0, 1.0)], [(60.0, 60.0, 1.0), (70.0, 20.0, 2.0)]]
    )
    run(
        [
            d / "pts.csv",
            "-o",
            d / "ok.gpkg",
            "--duplicates",
            "error",
            "--breaklines",
            d / "two.gpkg",
        ]
    )
    write_csv(d / "dup.csv", np.vstack([xyz, xyz[:1]]))
    msg = fail(
        d,
        [
            d / "dup.csv",
            "-o",
            d / "no.gpkg",
            "--duplicates",
            "error",
            "--breaklines",
            d / "two.gpkg",
        ],
    )
    assert "input rows 0 and 1504 have the same x, y" in msg


def test_breakline_file_without_geometries_says_so(ridge_data):
    """A CSV of points given as breaklines has features but no geometry: not 'empty'."""
    d = ridge_data
    msg = fail(d, [d / "pts.csv", "-o", d / "t.gpkg", "--crs", CRS, "--breaklines", d / "pts.csv"])
    assert "none of its 1504 features has a geometry" in msg


def test_lines_without_crs_are_in_the_crs_given_with_crs(tmp_path):
    """--crs A --to-crs B: points and CRS-less lines are both in A, and both end up in B."""
    rng = np.random.default_rng(12)
    xy = rng.random((400, 2)) * 1000 + [500000.0, 5700000.0]
    write_csv(tmp_path / "p.csv", np.column_stack([xy, np.zeros(400)]))
    line = [(500200.0, 5700300.0, 5.0), (500700.0, 5700600.0, 5.0)]
    write_lines(tmp_path / "l.gpkg", [line], crs=None)
    result = run(
        [tmp_path / "p.csv", "-o", tmp_path / "t.gpkg", "--crs", "EPSG:25832"]
        + ["--to-crs", "EPSG:25833", "--breaklines", tmp_path / "l.gpkg", "--verify"]
    )
    assert "assuming the same coordinates" not in result.stderr
    from pyproj import Transformer

    tr = Transformer.from_crs("EPSG:25832", "EPSG:25833", always_xy=True)
    want = {tuple(np.round(tr.transform(x, y), 6)) for x, y, _ in line}
    with fiona.open(tmp_path / "t.gpkg", layer="edges") as src:
        hard = [
            shapely.geometry.shape(f.geometry) for f in src if f.properties["constraint"] == "hard"
        ]
    got = {(round(x, 6), round(y, 6)) for g in hard for x, y, _ in g.coords}
    assert want <= got


def test_gpkg_text4_codes_are_the_four_bytes():
    """The edges' constraint field goes into the GeoPackage pages as 4-byte TEXT; the codes
    are built from the array's memory (np.char per element cost a second at 3M edges)."""
    from tinbuild.io.gpkg import _text4_codes

    words = np.array(["none", "hard", "soft", "Zz09"])
    codes = _text4_codes(words)
    assert [int(c).to_bytes(4, "big").decode() for c in codes] == list(words)
    np.testing.assert_array_equal(_text4_codes(words.astype("S4")), codes)
    for bad in (np.array(["abc"]), np.array(["abcde"]), np.array(["héhé"])):
        with pytest.raises(ValueError, match="exactly 4 ASCII"):
            _text4_codes(bad)


def test_nodes_input_id_is_minus_one_for_breakline_vertices(ridge_data):
    """input_id joins back to the input points: breakline vertices are not input rows."""
    d = ridge_data
    run([d / "pts.csv", "-o", d / "n.gpkg", "--crs", CRS, "--breaklines", d / "ridge.gpkg"])
    xyz = np.loadtxt(d / "pts.csv", delimiter=",", skiprows=1)
    with fiona.open(d / "n.gpkg", layer="nodes") as src:
        rows = [(f.properties["input_id"], f.geometry.coordinates) for f in src]
    ridge_nodes = [c for i, c in rows if i == -1]
    assert len(ridge_nodes) == 11 and all(c[0] == 50.5 and c[2] == 10.0 for c in ridge_nodes)
    for i, c in rows:
        if i >= 0:
            assert tuple(xyz[i]) == tuple(c)
    assert sum(1 for i, _ in rows if i >= 0) == len(xyz)
