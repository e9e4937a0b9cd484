"""Breaklines through the pipeline, run(Job(...)): breaklines, soft_breaklines, breakline_z,
clip rings as constraints, duplicates with lines, the edges' constraint attribute, the DEM across
a ridge. (What the command says about bad breakline files: test_cli_breaklines.py.)"""

import json
import os

import fiona
import numpy as np
import pytest
import rasterio
import shapely

from scenes import RIDGE_CRS as CRS
from scenes import make_ridge, ridge, write_csv, write_lines
from tinbuild import Job, run
from tinbuild.errors import DuplicatePointError


@pytest.fixture
def ridge_data(tmp_path):
    return make_ridge(tmp_path)


def build(points, output, **options):
    """run(Job) on one point file into one output, in the ridge's CRS unless told otherwise."""
    options.setdefault("crs", CRS)
    return run(Job(inputs=[points], outputs=[output], **options))


def hard_edges(path):
    with fiona.open(path, layer="edges") as src:
        return [
            shapely.geometry.shape(f.geometry) for f in src if f.properties["constraint"] == "hard"
        ]


def test_dem_profile_across_a_ridge_stays_on_the_line(ridge_data):
    """Cell centres at x = 50.5 lie on the ridge line: with the breakline the DEM holds the
    line's elevation there; without it the TIN cuts the ridge and the DEM sags below it."""
    d = ridge_data
    common = dict(inputs=[d / "pts.csv"], crs=CRS, res=1, bounds=(0, 0, 101, 100))
    with_lines = run(Job(outputs=[d / "with.tif"], breaklines=[d / "ridge.gpkg"], **common))
    run(Job(outputs=[d / "without.tif"], **common))
    assert with_lines.written == [str(d / "with.tif")]
    assert (with_lines.grid.width, with_lines.grid.height) == (101, 100)
    assert with_lines.tin.edge_constraint.astype(bool).sum() >= 10  # the line's 10 segments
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


def test_edges_layer_carries_the_constraint(ridge_data):
    d = ridge_data
    write_lines(d / "soft.gpkg", [[(10.0, 10.0, 9.0), (30.0, 80.0, 7.0)]])
    result = build(
        d / "pts.csv",
        d / "t.gpkg",
        breaklines=[d / "ridge.gpkg"],
        soft_breaklines=[d / "soft.gpkg"],
        report=d / "r.json",
        verify=True,
    )
    report = json.loads((d / "r.json").read_text())["breaklines"]
    assert report["segments"] == 11 and report["constrained_edges"] >= 11
    assert report["hard_files"] == [str(d / "ridge.gpkg")]
    assert result.report["breaklines"]["constrained_edges"] == report["constrained_edges"]
    assert result.written == [str(d / "t.gpkg"), str(d / "r.json")]
    with fiona.open(d / "t.gpkg", layer="edges") as src:
        kinds = [f.properties["constraint"] for f in src]
    hard = hard_edges(d / "t.gpkg")
    assert set(kinds) == {"none", "hard", "soft"}
    # the hard edges are exactly the ridge line, in pieces
    assert shapely.union_all(hard).length == pytest.approx(100.0, rel=1e-12)
    assert all(abs(x - 50.5) == 0 for g in hard for x, _y, _z in g.coords)
    assert kinds.count("soft") >= 1
    # the edges layer is the Tin's: as many hard / soft edges as it marks
    marks = result.tin.edge_constraint
    assert kinds.count("hard") == np.count_nonzero(marks == 1)
    assert kinds.count("soft") == np.count_nonzero(marks == 2)


def test_lines_without_z_take_the_points_surface(tmp_path):
    rng = np.random.default_rng(8)
    xy = rng.random((400, 2)) * 100
    xyz = np.column_stack([xy, 2.0 * xy[:, 0] + 0.5 * xy[:, 1]])
    write_csv(tmp_path / "p.csv", xyz)
    line = [(20.0, 20.0, 0.0), (60.0, 70.0, 0.0), (80.0, 30.0, 0.0)]
    write_lines(tmp_path / "flat.gpkg", [line], z=False)
    result = build(tmp_path / "p.csv", tmp_path / "t.gpkg", breaklines=[tmp_path / "flat.gpkg"])
    with fiona.open(tmp_path / "t.gpkg", layer="nodes") as src:
        nodes = [f.geometry.coordinates for f in src]
    found = {(x, y): z for x, y, z in nodes}
    for x, y, _ in line:
        assert found[(x, y)] == pytest.approx(2 * x + 0.5 * y, abs=1e-9)
    # the Tin holds the same vertices: the 400 points and the line's 3
    assert len(result.tin.points) == 403 == len(nodes)


def test_breakline_z_surface_overrides_the_lines_z(tmp_path):
    rng = np.random.default_rng(9)
    xy = rng.random((300, 2)) * 100
    write_csv(tmp_path / "p.csv", np.column_stack([xy, xy[:, 0]]))
    write_lines(tmp_path / "l.gpkg", [[(30.0, 30.0, 500.0), (70.0, 60.0, 500.0)]])
    for mode, expect in (("line", 500.0), ("surface", None)):
        out = tmp_path / f"{mode}.gpkg"
        result = build(tmp_path / "p.csv", out, breaklines=[tmp_path / "l.gpkg"], breakline_z=mode)
        with fiona.open(out, layer="nodes") as src:
            z = {(x, y): zz for x, y, zz in (f.geometry.coordinates for f in src)}
        assert z[(30.0, 30.0)] == pytest.approx(expect if expect else 30.0, abs=1e-9)
        at = np.flatnonzero((result.tin.points[:, 0] == 30.0) & (result.tin.points[:, 1] == 30.0))
        assert result.tin.points[at, 2].tolist() == [z[(30.0, 30.0)]]


def test_zless_line_beyond_the_points_is_cut_with_a_warning(tmp_path):
    rng = np.random.default_rng(10)
    xy = rng.random((300, 2)) * 100
    write_csv(tmp_path / "p.csv", np.column_stack([xy, xy[:, 1]]))
    write_lines(
        tmp_path / "l.gpkg",
        [[(50.0, 50.0, 0), (250.0, 50.0, 0)], [(300, 300, 0), (400, 300, 0)]],
        z=False,
    )
    result = build(
        tmp_path / "p.csv",
        tmp_path / "t.gpkg",
        breaklines=[tmp_path / "l.gpkg"],
        verify=True,
    )
    cut = [w for w in result.warnings if "1 line(s) cut at its edge, 1 outside it dropped" in w]
    assert len(cut) == 1
    assert result.report["warnings"] == result.warnings
    xs = [x for g in hard_edges(tmp_path / "t.gpkg") for x, _, _ in g.coords]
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
    result = build(d / "utm.csv", d / "t.gpkg", breaklines=[d / "wgs.gpkg"])
    assert any("reprojected to the points'" in w for w in result.warnings)
    xs = [x for g in hard_edges(d / "t.gpkg") for x, _, _ in g.coords]
    assert min(xs) == pytest.approx(500050.5, abs=1e-6)
    assert result.cloud.crs.to_epsg() == 25832


def test_clip_boundary_is_followed_exactly(ridge_data):
    d = ridge_data
    area = shapely.Polygon([(10, 10), (90, 15), (60, 85), (20, 60)])
    schema = {"geometry": "Polygon", "properties": {}}
    with fiona.open(d / "area.gpkg", "w", driver="GPKG", schema=schema, crs=CRS) as dst:
        dst.write({"geometry": shapely.geometry.mapping(area), "properties": {}})
    result = build(d / "pts.csv", d / "c.shp", clip=d / "area.gpkg")
    with fiona.open(d / "c.shp") as src:
        kept = shapely.union_all([shapely.geometry.shape(f.geometry) for f in src])
        assert len(src) == int(result.keep.sum())
    assert kept.area == pytest.approx(area.area, rel=1e-12)
    assert area.symmetric_difference(kept).area < 1e-9 * area.area
    assert result.trim_report.removed_clip == len(result.tin.triangles) - int(result.keep.sum())


def test_duplicates_error_is_about_the_points_not_the_line_vertices(ridge_data):
    """A line vertex on an input point, and vertices shared by two lines, are not duplicate
    points: duplicates="error" refuses only duplicate input points."""
    d = ridge_data
    xyz = np.loadtxt(d / "pts.csv", delimiter=",", skiprows=1)
    on_point = tuple(xyz[3])
    write_lines(
        d / "two.gpkg", [[on_point, (60.0, 60.0, 1.0)], [(60.0, 60.0, 1.0), (70.0, 20.0, 2.0)]]
    )
    result = build(d / "pts.csv", d / "ok.gpkg", duplicates="error", breaklines=[d / "two.gpkg"])
    assert result.written == [str(d / "ok.gpkg")]
    assert not any("merged" in w for w in result.warnings)  # no point was a duplicate
    write_csv(d / "dup.csv", np.vstack([xyz, xyz[:1]]))
    before = sorted(os.listdir(d))
    with pytest.raises(DuplicatePointError, match="input rows 0 and 1504 have the same x, y") as e:
        build(d / "dup.csv", d / "no.gpkg", duplicates="error", breaklines=[d / "two.gpkg"])
    assert e.value.written == []
    assert sorted(os.listdir(d)) == before


def test_lines_without_crs_are_in_the_crs_given_with_crs(tmp_path):
    """crs A, to_crs B: points and CRS-less lines are both in A, and both end up in B."""
    rng = np.random.default_rng(12)
    xy = rng.random((400, 2)) * 1000 + [500000.0, 5700000.0]
    write_csv(tmp_path / "p.csv", np.column_stack([xy, np.zeros(400)]))
    line = [(500200.0, 5700300.0, 5.0), (500700.0, 5700600.0, 5.0)]
    write_lines(tmp_path / "l.gpkg", [line], crs=None)
    result = build(
        tmp_path / "p.csv",
        tmp_path / "t.gpkg",
        crs="EPSG:25832",
        to_crs="EPSG:25833",
        breaklines=[tmp_path / "l.gpkg"],
        verify=True,
    )
    assert not any("assuming the same coordinates" in w for w in result.warnings)
    assert result.cloud.crs.to_epsg() == 25833
    from pyproj import Transformer

    tr = Transformer.from_crs("EPSG:25832", "EPSG:25833", always_xy=True)
    want = {tuple(np.round(tr.transform(x, y), 6)) for x, y, _ in line}
    got = {
        (round(x, 6), round(y, 6)) for g in hard_edges(tmp_path / "t.gpkg") for x, y, _ in g.coords
    }
    assert want <= got


def test_gpkg_text4_codes_are_the_four_bytes():
    """The edges' constraint field goes into the GeoPackage pages as 4-byte TEXT; the codes
    are built from the array's memory (np.char per element cost a second at 3M edges)."""
    from tinbuild.io.write.gpkg import _text4_codes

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
    result = build(d / "pts.csv", d / "n.gpkg", breaklines=[d / "ridge.gpkg"])
    xyz = np.loadtxt(d / "pts.csv", delimiter=",", skiprows=1)
    with fiona.open(d / "n.gpkg", layer="nodes") as src:
        rows = [(f.properties["input_id"], f.geometry.coordinates) for f in src]
    ridge_nodes = [c for i, c in rows if i == -1]
    assert len(ridge_nodes) == 11 and all(c[0] == 50.5 and c[2] == 10.0 for c in ridge_nodes)
    for i, c in rows:
        if i >= 0:
            assert tuple(xyz[i]) == tuple(c)
    assert sum(1 for i, _ in rows if i >= 0) == len(xyz)
    # the Tin's own input_index says the same
    assert np.count_nonzero(result.tin.input_index == -1) == 11


# --- the kernels' mode follows the work (issue 25) ----------------------------------------------

_NUMBA_AFTER = r"""
import sys
import numpy as np
import tinbuild
from tinbuild import Job, run
k = int(sys.argv[2])
t = (np.arange(k) + 0.37) / k
lines = [[(0.0, y), (1.0, y)] for y in t] + [[(x, 0.0), (x, 1.0)] for x in t]
g = (np.arange(10) + 0.5) / 10
pts = np.array([(x, y, x + y) for x in g for y in g] + [(0, 0, 0), (1, 0, 1), (0, 1, 1), (1, 1, 2)])
if sys.argv[1] == "api":
    xy = np.vstack([pts[:, :2]] + [np.array(ln) for ln in lines])
    seg = np.arange(len(pts), len(xy)).reshape(-1, 2)
    tin = tinbuild.triangulate(xy, segments=seg)
else:
    import fiona, shapely
    with fiona.open(sys.argv[3], "w", driver="GPKG", schema={"geometry": "3D LineString",
                    "properties": {}}) as dst:
        for ln in lines:
            dst.write({"geometry": shapely.geometry.mapping(shapely.LineString(
                [(x, y, 1.0) for x, y in ln])), "properties": {}})
    tin = run(Job(points=pts, outputs=[sys.argv[4]], breaklines=[sys.argv[3]])).tin
print(len(tin.points), tinbuild._jit.numba_loaded())
"""


@pytest.mark.parametrize("how", ["api", "run"])
def test_a_dense_net_of_lines_over_few_points_runs_compiled(tmp_path, how):
    """104 points and 60 crossing lines (900 crossings) made a TIN of 1,000 points that ran
    as plain Python (the mode went by the 104 points: 100 points and 600 lines took 71 s to
    constrain and 91 s to write); the crossings count now. A few lines over the same points
    stay plain Python (numba is not even imported)."""
    import subprocess
    import sys

    env = dict(os.environ, TINBUILD_KERNELS="auto")
    for k, compiled in ((30, True), (3, False)):
        r = subprocess.run([sys.executable, "-c", _NUMBA_AFTER, how, str(k),
                            str(tmp_path / f"l{k}.gpkg"), str(tmp_path / f"t{k}.gpkg")],
                           capture_output=True, text=True, env=env, timeout=600)  # fmt: skip
        assert r.returncode == 0, r.stderr
        points, loaded = r.stdout.split()
        assert int(points) == 104 + 4 * k + k * k
        assert loaded == str(compiled), (k, r.stdout)
