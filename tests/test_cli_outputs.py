"""End-to-end runs of the tinbuild command, every output read back and checked against an
independent recomputation (a known plane: slope, aspect, areas; scipy's convex hull)."""

import json
import math
import os
import shutil
import struct
import subprocess
import sys

import numpy as np
import pytest

fiona = pytest.importorskip("fiona")
rasterio = pytest.importorskip("rasterio")
spatial = pytest.importorskip("scipy.spatial")

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLE = os.path.join(REPO, "sample_data")
EXE = os.path.join(os.path.dirname(sys.executable), "tinbuild")

# The plane z = A x + B y + C over random points; EPSG:32631 (UTM 31N) coordinates.
A, B, C = 0.2, -0.1, 50.0
X0, Y0 = 500_000.0, 5_700_000.0
N = 400
CRS = "EPSG:32631"
SLOPE_DEG = math.degrees(math.atan(math.hypot(A, B)))
# steepest descent is (-A, -B); aspect is degrees clockwise from north (+y)
ASPECT = math.degrees(math.atan2(-A, -B)) % 360.0
AREA_FACTOR = math.sqrt(1.0 + A * A + B * B)  # area_3d / area_2d on the plane


def plane_points(n=N, seed=7):
    rng = np.random.default_rng(seed)
    x = X0 + np.round(rng.uniform(0.0, 100.0, n), 3)
    y = Y0 + np.round(rng.uniform(0.0, 100.0, n), 3)
    z = A * (x - X0) + B * (y - Y0) + C
    return np.column_stack([x, y, z])


def write_csv(path, xyz):
    with open(path, "w") as fh:
        fh.write("x,y,z\n")
        for x, y, z in xyz:
            fh.write(f"{float(x)!r},{float(y)!r},{float(z)!r}\n")


@pytest.fixture(scope="module")
def plane(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plane")
    xyz = plane_points()
    csv = folder / "plane.csv"
    write_csv(csv, xyz)
    hull = spatial.ConvexHull(xyz[:, :2])
    return {
        "folder": folder,
        "csv": str(csv),
        "xyz": xyz,
        "hull_area": hull.volume,
        "n_hull": len(hull.vertices),
        # Euler for a triangulated convex polygon with all points used: T = 2n - 2 - h
        "n_triangles": 2 * len(xyz) - 2 - len(hull.vertices),
    }


def vertex_set(xyz):
    return {tuple(map(float, p)) for p in xyz}


def ring_signed_area(coords):
    # differences from the first vertex keep the precision at UTM magnitudes
    x = np.array([c[0] for c in coords]) - coords[0][0]
    y = np.array([c[1] for c in coords]) - coords[0][1]
    return 0.5 * float(np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]))


def check_neighbours(features):
    """nbr1..3 are the written triangles sharing a side, recomputed from the geometry; -1 on the
    boundary (the hull, or where a neighbour was trimmed away)."""
    by_side = {}
    for f in features:
        ring = [tuple(v[:2]) for v in f["geometry"]["coordinates"][0][:3]]
        for k in range(3):
            by_side.setdefault(frozenset((ring[k], ring[(k + 1) % 3])), []).append(
                f["properties"]["id"]
            )
    for f in features:
        props = f["properties"]
        ring = [tuple(v[:2]) for v in f["geometry"]["coordinates"][0][:3]]
        expected = []
        for k in range(3):
            others = [
                t for t in by_side[frozenset((ring[k], ring[(k + 1) % 3]))] if t != props["id"]
            ]
            assert len(others) <= 1
            expected.append(others[0] if others else -1)
        assert sorted([props["nbr1"], props["nbr2"], props["nbr3"]]) == sorted(expected)


def check_triangle_features(features, plane, exact=True):
    """Geometry and attributes of TIN triangles against the plane."""
    inputs = vertex_set(plane["xyz"])
    total = 0.0
    ids = set()
    for f in features:
        props = f["properties"]
        ring = f["geometry"]["coordinates"][0]
        assert len(ring) == 4 and tuple(ring[0]) == tuple(ring[-1]), "closed triangle ring"
        for v in ring:
            assert len(v) == 3, "3D vertices"
            if exact:
                assert tuple(map(float, v)) in inputs, f"vertex {v} is not an input point"
            else:
                assert np.abs(plane["xyz"] - np.array(v)).max(axis=1).min() < 1e-6
        area = abs(ring_signed_area(ring))
        total += area
        zs = [v[2] for v in ring[:3]]
        assert props["z_min"] == pytest.approx(min(zs), abs=1e-9)
        assert props["z_max"] == pytest.approx(max(zs), abs=1e-9)
        assert props["z_mean"] == pytest.approx(sum(zs) / 3, abs=1e-9)
        assert props["area_2d"] == pytest.approx(area, rel=1e-9)
        assert props["area_3d"] == pytest.approx(area * AREA_FACTOR, rel=1e-9)
        assert props["slope_deg"] == pytest.approx(SLOPE_DEG, abs=1e-6)
        assert props["slope_pct"] == pytest.approx(100 * math.hypot(A, B), abs=1e-6)
        assert props["aspect"] == pytest.approx(ASPECT, abs=1e-6)
        sides = [math.dist(ring[k][:2], ring[k + 1][:2]) for k in range(3)]
        assert props["max_edge"] == pytest.approx(max(sides), rel=1e-9)
        ids.add(props["id"])
    assert len(ids) == len(features), "triangle ids are unique"
    check_neighbours(features)
    assert total == pytest.approx(plane["hull_area"], rel=1e-9), "triangles tile the hull"


def read_shp_polygon_rings(path):
    """Parse the .shp records (PolygonZ) ourselves: ring point order as stored on disk."""
    data = open(path, "rb").read()
    assert struct.unpack(">i", data[:4])[0] == 9994
    assert struct.unpack("<i", data[32:36])[0] == 15, "shape type PolygonZ"
    pos, rings = 100, []
    while pos < len(data):
        _, length = struct.unpack(">ii", data[pos : pos + 8])
        rec = data[pos + 8 : pos + 8 + 2 * length]
        assert struct.unpack("<i", rec[:4])[0] == 15
        nparts, npoints = struct.unpack("<ii", rec[36:44])
        assert nparts == 1
        xy_at = 44 + 4 * nparts
        xy = struct.unpack(f"<{2 * npoints}d", rec[xy_at : xy_at + 16 * npoints])
        rings.append(list(zip(xy[0::2], xy[1::2], strict=True)))
        pos += 8 + 2 * length
    return rings


def test_shapefile(plane, cli):
    folder = plane["folder"] / "shp"
    folder.mkdir()
    cli.run(plane["csv"], "-o", folder / "tin.shp", "--crs", CRS, stdout="")
    assert sorted(os.listdir(folder)) == ["tin.cpg", "tin.dbf", "tin.prj", "tin.shp", "tin.shx"]
    with fiona.open(folder / "tin.shp") as src:
        assert src.schema["geometry"] in ("3D Polygon", "Polygon")
        assert src.crs.to_epsg() == 32631
        features = list(src)
        fields = list(src.schema["properties"])
    assert fields == [
        "id", "z_min", "z_max", "z_mean", "area_2d", "area_3d", "slope_deg", "slope_pct",
        "aspect", "max_edge", "nbr1", "nbr2", "nbr3",
    ]  # fmt: skip
    assert len(features) == plane["n_triangles"]
    check_triangle_features(features, plane)
    # The shapefile format wants outer rings clockwise (negative signed area), as stored.
    rings = read_shp_polygon_rings(folder / "tin.shp")
    assert len(rings) == plane["n_triangles"]
    assert all(ring_signed_area(r) < 0 for r in rings)
    assert (folder / "tin.cpg").read_text().strip().upper() in ("UTF-8", "UTF8")


@pytest.mark.skipif(shutil.which("ogrinfo") is None, reason="ogrinfo (gdal-bin) not installed")
def test_shapefile_with_ogrinfo(plane, cli):
    folder = plane["folder"] / "ogr"
    folder.mkdir()
    cli.run(plane["csv"], "-o", folder / "tin.shp", "--crs", CRS, stdout="")
    out = subprocess.run(
        ["ogrinfo", "-ro", "-so", "-al", str(folder / "tin.shp")],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert f"Feature Count: {plane['n_triangles']}" in out
    assert "3D Polygon" in out
    assert "UTM zone 31N" in out
    for field in ("slope_deg: Real", "nbr1: Integer", "aspect: Real"):
        assert field in out


def test_geopackage_layers(plane, cli):
    folder = plane["folder"] / "gpkg"
    folder.mkdir()
    cli.run(plane["csv"], "-o", folder / "tin.gpkg", "--crs", CRS, stdout="")
    assert os.listdir(folder) == ["tin.gpkg"]
    layers = fiona.listlayers(folder / "tin.gpkg")
    assert set(layers) >= {"triangles", "nodes", "edges", "hull"}
    with fiona.open(folder / "tin.gpkg", layer="triangles") as src:
        assert src.crs.to_epsg() == 32631
        features = list(src)
    assert len(features) == plane["n_triangles"]
    check_triangle_features(features, plane)
    with fiona.open(folder / "tin.gpkg", layer="nodes") as src:
        nodes = list(src)
    assert len(nodes) == len(plane["xyz"])
    assert vertex_set(n["geometry"]["coordinates"] for n in nodes) == vertex_set(plane["xyz"])
    for node in nodes:  # input_id is the input row of the node
        row = plane["xyz"][node["properties"]["input_id"]]
        assert tuple(map(float, row)) == tuple(node["geometry"]["coordinates"])
    with fiona.open(folder / "tin.gpkg", layer="edges") as src:
        edges = list(src)
    # Euler: V - E + F = 1 for a triangulated disc
    assert len(edges) == len(plane["xyz"]) + plane["n_triangles"] - 1
    # left / right: the triangles on either side of the edge (-1 outside), as in the geometry
    corners = {
        f["properties"]["id"]: {tuple(v[:2]) for v in f["geometry"]["coordinates"][0]}
        for f in features
    }
    for e in edges:
        a, b = (tuple(v[:2]) for v in e["geometry"]["coordinates"])
        left, right = e["properties"]["left"], e["properties"]["right"]
        sides = [t for t in (left, right) if t != -1]
        assert sides and all({a, b} <= corners[t] for t in sides)
        third = next(iter(corners[left] - {a, b})) if left != -1 else None
        if third is not None:  # the left triangle lies to the left of a -> b
            cross = (b[0] - a[0]) * (third[1] - a[1]) - (b[1] - a[1]) * (third[0] - a[0])
            assert cross > 0
    with fiona.open(folder / "tin.gpkg", layer="hull") as src:
        hull = list(src)
    assert len(hull) == 1
    ring = hull[0]["geometry"]["coordinates"][0]
    assert abs(ring_signed_area(ring)) == pytest.approx(plane["hull_area"], rel=1e-9)


@pytest.mark.parametrize("ext, exact", [("fgb", True), ("geojson", False)])
def test_other_vector_formats(plane, ext, exact, cli):
    folder = plane["folder"] / ext
    folder.mkdir()
    cli.run(plane["csv"], "-o", folder / f"tin.{ext}", "--crs", CRS, stdout="")
    assert os.listdir(folder) == [f"tin.{ext}"]
    with fiona.open(folder / f"tin.{ext}") as src:
        features = list(src)
        if ext == "fgb":
            assert src.crs.to_epsg() == 32631
    assert len(features) == plane["n_triangles"]
    check_triangle_features(features, plane, exact=exact)


def test_dem_plane_at_cell_centres(plane, cli):
    folder = plane["folder"] / "dem"
    folder.mkdir()
    bounds = (X0, Y0, X0 + 100.0, Y0 + 100.0)
    cli.run(
        *[plane["csv"], "-o", folder / "dem.tif", "--crs", CRS, "--res", "2", "-t", "float64"],
        *["--bounds", *bounds],
        stdout="",
    )
    with rasterio.open(folder / "dem.tif") as ds:
        assert ds.crs.to_epsg() == 32631
        assert ds.res == (2.0, 2.0)
        assert tuple(ds.bounds) == bounds
        assert ds.dtypes[0] == "float64"
        assert ds.nodata == -9999.0
        dem = ds.read(1)
        transform = ds.transform
    rows, cols = np.mgrid[0 : dem.shape[0], 0 : dem.shape[1]]
    # pixel-is-area: the value of cell (r, c) is the plane at the cell centre
    cx = transform.c + (cols + 0.5) * transform.a
    cy = transform.f + (rows + 0.5) * transform.e
    assert (cx[0, 0], cy[0, 0]) == (X0 + 1.0, Y0 + 99.0)
    expected = A * (cx - X0) + B * (cy - Y0) + C
    hull = spatial.Delaunay(plane["xyz"][:, :2])
    inside = hull.find_simplex(np.column_stack([cx.ravel(), cy.ravel()])) >= 0
    inside = inside.reshape(dem.shape)
    valid = dem != -9999.0
    # nodata exactly outside the hull (cells whose centre is on the hull boundary may go either
    # way in scipy's float test; the random points keep them away from cell centres)
    assert np.array_equal(valid, inside)
    np.testing.assert_allclose(dem[valid], expected[valid], rtol=0, atol=1e-9)


def test_dem_ascii_grid_default_float32(plane, cli):
    folder = plane["folder"] / "asc"
    folder.mkdir()
    cli.run(
        *[plane["csv"], "-o", folder / "dem.asc", "--crs", CRS, "--res", "5", "--nodata", "-1"],
        stdout="",
    )
    assert "dem.asc" in os.listdir(folder)
    assert not [f for f in os.listdir(folder) if "tmp" in f]
    with rasterio.open(folder / "dem.asc") as ds:
        assert ds.driver == "AAIGrid"
        assert ds.res == (5.0, 5.0)
        dem = ds.read(1)
        t = ds.transform
    rows, cols = np.mgrid[0 : dem.shape[0], 0 : dem.shape[1]]
    cx = t.c + (cols + 0.5) * t.a
    cy = t.f + (rows + 0.5) * t.e
    ok = dem != -1
    assert ok.sum() > 0.5 * dem.size
    np.testing.assert_allclose(dem[ok], (A * (cx - X0) + B * (cy - Y0) + C)[ok], atol=1e-3)


def test_vector_and_dem_from_one_trimmed_tin_with_report(plane, tmp_path, cli):
    # A concave cloud: an L shape, so --max-edge peels the hull triangles over the notch.
    xyz = plane["xyz"]
    lshape = xyz[~((xyz[:, 0] > X0 + 50) & (xyz[:, 1] > Y0 + 50))]
    csv = tmp_path / "l.csv"
    write_csv(csv, lshape)
    cli.run(
        *[csv, "-o", tmp_path / "l.gpkg", "-o", tmp_path / "l.tif", "--res", "1", "--crs", CRS],
        *["--max-edge", "auto", "--report", tmp_path / "l.json", "--verify"],
        stdout="",
    )
    report = json.loads((tmp_path / "l.json").read_text())
    counts = report["counts"]
    assert counts["points"] == len(lshape)
    assert counts["input_rows"] == len(lshape)
    assert counts["duplicates_merged"] == 0
    hull = spatial.ConvexHull(lshape[:, :2])
    assert counts["hull_vertices"] == len(hull.vertices)
    assert counts["triangles"] == 2 * len(lshape) - 2 - len(hull.vertices)
    assert counts["trimmed_max_edge"] > 0
    assert counts["trimmed_clip"] == 0
    kept = counts["triangles"] - counts["trimmed_max_edge"]
    assert counts["triangles_written"] == kept
    with fiona.open(tmp_path / "l.gpkg", layer="triangles") as src:
        kept_features = list(src)
    assert len(kept_features) == kept
    kept_area = sum(f["properties"]["area_2d"] for f in kept_features)
    check_neighbours(kept_features)
    assert kept_area < hull.volume
    for phase in ("read", "sort", "sweep", "flips", "trim", "attributes", "write", "total"):
        assert report["seconds"][phase] >= 0.0
    assert report["seconds"]["total"] >= report["seconds"]["read"]
    cpp = report["comparisons_per_point"]
    assert 0 <= cpp["min"] <= cpp["avg"] <= cpp["max"]
    assert report["flips"] >= 0 and report["flip_tests"] >= report["flips"]
    assert report["max_edge"]["auto"] is True and report["max_edge"]["value"] > 0
    assert report["crs"]["epsg"] == 32631
    assert {o["path"] for o in report["outputs"]} == {
        str(tmp_path / "l.gpkg"),
        str(tmp_path / "l.tif"),
    }
    listed = sorted(f for o in report["outputs"] for f in o["files"])
    on_disk = sorted(str(tmp_path / f) for f in os.listdir(tmp_path) if f.startswith("l."))
    assert listed == [f for f in on_disk if not f.endswith((".json", ".csv"))]
    # the DEM has nodata in the notch that the peeling removed
    with rasterio.open(tmp_path / "l.tif") as ds:
        dem = ds.read(1)
        row, col = ds.index(X0 + 80.0, Y0 + 80.0)
        assert dem[row, col] == ds.nodata
        row, col = ds.index(X0 + 20.0, Y0 + 20.0)
        cx, cy = ds.xy(row, col)  # the cell centre
        assert dem[row, col] == pytest.approx(A * (cx - X0) + B * (cy - Y0) + C, abs=1e-4)


def test_several_inputs_merge_into_one_tin(plane, tmp_path, cli):
    xyz = plane["xyz"]
    write_csv(tmp_path / "a.csv", xyz[:150])
    write_csv(tmp_path / "b.csv", xyz[150:])
    cli.run(
        tmp_path / "a.csv", tmp_path / "b.csv", "-o", tmp_path / "ab.gpkg", "--crs", CRS, stdout=""
    )
    with fiona.open(tmp_path / "ab.gpkg", layer="triangles") as src:
        assert len(src) == plane["n_triangles"]
    with fiona.open(tmp_path / "ab.gpkg", layer="nodes") as src:
        assert vertex_set(f["geometry"]["coordinates"] for f in src) == vertex_set(xyz)


def test_duplicates_are_merged_and_reported(plane, tmp_path, cli):
    xyz = plane["xyz"][:50]
    write_csv(tmp_path / "a.csv", xyz)
    shifted = xyz.copy()
    shifted[:, 2] += 10.0
    write_csv(tmp_path / "b.csv", shifted)
    result = cli.run(
        *[tmp_path / "a.csv", tmp_path / "b.csv", "-o", tmp_path / "d.gpkg", "--crs", CRS],
        *["--duplicates", "max", "--report", tmp_path / "d.json"],
        stdout="",
    )
    assert "merged 50 duplicate point(s)" in result.stderr
    report = json.loads((tmp_path / "d.json").read_text())
    assert report["counts"]["duplicates_merged"] == 50
    assert report["counts"]["input_rows"] == 100 and report["counts"]["points"] == 50
    with fiona.open(tmp_path / "d.gpkg", layer="nodes") as src:
        zs = sorted(f["geometry"]["coordinates"][2] for f in src)
    assert zs == sorted(shifted[:, 2])


def test_stdin(plane, tmp_path, cli):
    data = open(plane["csv"], "rb").read()
    cli.run("-", "-o", tmp_path / "s.fgb", "--crs", CRS, input=data)
    with fiona.open(tmp_path / "s.fgb") as src:
        assert len(src) == plane["n_triangles"]


def test_las_classes(tmp_path, cli):
    laspy = pytest.importorskip("laspy")
    las = laspy.read(os.path.join(SAMPLE, "simple.las"))
    ground = las.classification == 2
    cli.run(
        *[os.path.join(SAMPLE, "simple.las"), "--classes", "2", "--crs", "EPSG:2994"],
        *["-o", tmp_path / "g.gpkg", "--report", tmp_path / "g.json"],
        stdout="",
    )
    report = json.loads((tmp_path / "g.json").read_text())
    assert report["counts"]["class_filtered"] == int((~ground).sum())
    with fiona.open(tmp_path / "g.gpkg", layer="nodes") as src:
        got = vertex_set(f["geometry"]["coordinates"] for f in src)
    expected = vertex_set(np.column_stack([las.x, las.y, las.z])[ground])
    # duplicates (if any) are merged, so the nodes are a subset of the same size as distinct xy
    assert got <= expected
    assert len(got) == report["counts"]["points"]


def test_readme_main_job_from_repository_root(tmp_path):
    """`tinbuild sample_data/meuse.csv -o meuse.gpkg` as the README runs it (real subprocess)."""
    if not os.path.exists(EXE):
        pytest.skip("console script not installed")
    out = tmp_path / "meuse.gpkg"
    proc = subprocess.run(
        [EXE, "sample_data/meuse.csv", "-o", str(out)], cwd=REPO, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""
    with fiona.open(out, layer="triangles") as src:
        assert src.crs.to_epsg() == 28992
        assert len(src) > 250  # 155 survey points
    with fiona.open(out, layer="nodes") as src:
        assert len(src) == 155


@pytest.mark.parametrize("ext", ["shp", "gpkg", "geojson", "fgb", "tif", "asc"])
def test_real_subprocess_per_output_type(plane, tmp_path, ext):
    if not os.path.exists(EXE):
        pytest.skip("console script not installed")
    out = tmp_path / f"out.{ext}"
    extra = ["--res", "4"] if ext in ("tif", "asc") else []
    proc = subprocess.run(
        [EXE, plane["csv"], "-o", str(out), "--crs", CRS, *extra], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""
    if ext in ("tif", "asc"):
        with rasterio.open(out) as ds:
            dem = ds.read(1, masked=True)
            assert ds.res == (4.0, 4.0)
            assert dem.count() > 0.5 * dem.size
            if ext == "tif":
                assert ds.crs.to_epsg() == 32631
    else:
        with fiona.open(out) as src:
            assert len(src) == plane["n_triangles"]


def test_preview_png_of_the_dem(plane, tmp_path, cli):
    pytest.importorskip("matplotlib")
    import matplotlib.image

    cli.run(
        *[plane["csv"], "--crs", CRS, "-o", tmp_path / "d.tif", "-r", "2"],
        *["--preview", tmp_path / "q.png", "--report", tmp_path / "r.json"],
        stdout="",
    )
    assert (tmp_path / "q.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rgba = matplotlib.image.imread(tmp_path / "q.png")
    with rasterio.open(tmp_path / "d.tif") as ds:
        valid = ds.read_masks(1) > 0
    assert rgba.shape[:2] == valid.shape
    # nodata outside the hull is transparent, data is opaque
    assert np.array_equal(rgba[..., 3] > 0, valid)
    report = json.loads((tmp_path / "r.json").read_text())
    assert [o["kind"] for o in report["outputs"]] == ["raster", "preview"]


def run_on_pty(args):
    """Run with stderr on a pseudo-terminal; return (exit code, stdout, what the pty received)."""
    import pty

    leader, follower = pty.openpty()
    proc = subprocess.run(args, stdout=subprocess.PIPE, stderr=follower)
    os.close(follower)
    chunks = []
    while True:
        try:
            data = os.read(leader, 65536)
        except OSError:  # EIO once the child's end is closed
            break
        if not data:
            break
        chunks.append(data)
    os.close(leader)
    return proc.returncode, proc.stdout, b"".join(chunks)


def test_progress_bars_only_on_a_terminal(plane, tmp_path):
    """A bar is drawn on stderr when it is a terminal (a pty here), never on a pipe or with -q."""
    if not os.path.exists(EXE) or sys.platform == "win32":
        pytest.skip("needs the console script and a pty")
    args = [EXE, plane["csv"], "--crs", CRS, "-o"]
    piped = subprocess.run(args + [str(tmp_path / "a.gpkg")], capture_output=True, text=True)
    assert piped.returncode == 0 and "writing" not in piped.stderr
    code, out, tty = run_on_pty(args + [str(tmp_path / "b.gpkg")])
    assert code == 0 and out == b""
    assert b"writing " in tty and b"100%" in tty
    code, out, tty = run_on_pty(args + [str(tmp_path / "c.gpkg"), "-q"])
    assert code == 0 and out == b"" and tty == b""


def test_vector_point_inputs_3d_and_z_field(plane, tmp_path, cli):
    xyz = plane["xyz"]
    schema3 = {"geometry": "3D Point", "properties": {}}
    with fiona.open(tmp_path / "p3.gpkg", "w", driver="GPKG", schema=schema3, crs=CRS) as dst:
        dst.writerecords(
            {"geometry": {"type": "Point", "coordinates": tuple(p)}, "properties": {}} for p in xyz
        )
    schema2 = {"geometry": "Point", "properties": {"elev": "float"}}
    with fiona.open(
        tmp_path / "p2.shp", "w", driver="ESRI Shapefile", schema=schema2, crs=CRS
    ) as dst:
        dst.writerecords(
            {
                "geometry": {"type": "Point", "coordinates": (p[0], p[1])},
                "properties": {"elev": p[2]},
            }
            for p in xyz
        )
    cli.run(tmp_path / "p3.gpkg", "-o", tmp_path / "a.gpkg", stdout="")
    cli.run(tmp_path / "p2.shp", "--z", "elev", "-o", tmp_path / "b.gpkg", stdout="")
    for name in ("a.gpkg", "b.gpkg"):
        with fiona.open(tmp_path / name, layer="triangles") as src:
            assert src.crs.to_epsg() == 32631  # from the input files
            features = list(src)
        assert len(features) == plane["n_triangles"]
        check_triangle_features(features, plane)


def test_to_crs_reprojects_before_triangulating(tmp_path, cli):
    pyproj = pytest.importorskip("pyproj")
    meuse = os.path.join(SAMPLE, "meuse.csv")
    cli.run(meuse, "--to-crs", "EPSG:32631", "-o", tmp_path / "m.gpkg", stdout="")
    raw = np.genfromtxt(meuse, delimiter=",", names=True)
    t = pyproj.Transformer.from_crs("EPSG:28992", "EPSG:32631", always_xy=True)
    ex, ey = t.transform(raw["x"], raw["y"])
    with fiona.open(tmp_path / "m.gpkg", layer="nodes") as src:
        assert src.crs.to_epsg() == 32631
        got = np.array(sorted(f["geometry"]["coordinates"] for f in src))
    expected = np.array(sorted(zip(ex, ey, raw["elev"], strict=True)))
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)


def test_tap_and_like_give_the_same_grid(plane, tmp_path, cli):
    cli.run(plane["csv"], "--crs", CRS, "-o", tmp_path / "a.tif", "-r", "7", "--tap", stdout="")
    cli.run(
        *[plane["csv"], "--crs", CRS, "-o", tmp_path / "b.tif", "--like", tmp_path / "a.tif"],
        stdout="",
    )
    with rasterio.open(tmp_path / "a.tif") as a, rasterio.open(tmp_path / "b.tif") as b:
        assert a.transform == b.transform and a.shape == b.shape and a.crs == b.crs
        # --tap: the outer edges are multiples of the resolution, and cover the data
        left, bottom, right, top = a.bounds
        for edge in (left, bottom, right, top):
            assert edge / 7.0 == pytest.approx(round(edge / 7.0), abs=1e-9)
        xyz = plane["xyz"]
        assert left <= xyz[:, 0].min() and right >= xyz[:, 0].max()
        assert bottom <= xyz[:, 1].min() and top >= xyz[:, 1].max()
        np.testing.assert_array_equal(a.read(1), b.read(1))


def test_clip_keeps_only_triangles_inside_the_area(plane, tmp_path, cli):
    """The clip polygon's boundary is inserted as (soft) breaklines, so the kept triangles
    tile the polygon exactly instead of stopping at a jagged line of whole triangles."""
    shapely = pytest.importorskip("shapely")
    box = shapely.box(X0 + 20, Y0 + 20, X0 + 70, Y0 + 60)
    schema = {"geometry": "Polygon", "properties": {}}
    with fiona.open(tmp_path / "area.gpkg", "w", driver="GPKG", schema=schema, crs=CRS) as dst:
        dst.write({"geometry": shapely.geometry.mapping(box), "properties": {}})
    cli.run(
        *[plane["csv"], "--crs", CRS, "--clip", tmp_path / "area.gpkg", "-o", tmp_path / "c.shp"],
        *["--report", tmp_path / "c.json"],
        stdout="",
    )
    with fiona.open(tmp_path / "c.shp") as src:
        rings = [shapely.geometry.shape(f["geometry"]) for f in src]
    assert rings and all(box.covers(r) for r in rings)
    report = json.loads((tmp_path / "c.json").read_text())
    assert report["counts"]["trimmed_clip"] == report["counts"]["triangles"] - len(rings)
    # the kept triangles cover the box exactly (the plane's points surround it)
    kept = shapely.union_all(rings)
    assert kept.area == pytest.approx(box.area, rel=1e-12)
    assert box.symmetric_difference(kept).area < 1e-9 * box.area
    # the clip corners are TIN points with the surface z of the plane (z = f(x, y) exactly
    # linear in the fixture, so interpolation is exact up to rounding)
    corners = {(round(x, 6), round(y, 6)) for r in rings for x, y, _ in r.exterior.coords}
    for c in shapely.get_coordinates(box)[:4]:
        assert (round(c[0], 6), round(c[1], 6)) in corners


def test_library_warnings_become_warning_lines(plane, tmp_path, cli):
    """A Python warning of tinbuild (an invalid clip polygon repaired) is a "Warning:" line."""
    bowtie = [(X0, Y0), (X0 + 100, Y0 + 100), (X0 + 100, Y0), (X0, Y0 + 100), (X0, Y0)]
    schema = {"geometry": "Polygon", "properties": {}}
    with fiona.open(tmp_path / "bow.gpkg", "w", driver="GPKG", schema=schema, crs=CRS) as dst:
        dst.write({"geometry": {"type": "Polygon", "coordinates": [bowtie]}, "properties": {}})
    result = cli.run(
        *[plane["csv"], "--crs", CRS, "--clip", tmp_path / "bow.gpkg", "-o", tmp_path / "b.fgb"],
        *["--report", tmp_path / "b.json"],
        stdout="",
    )
    lines = [line for line in result.stderr.splitlines() if "invalid polygon" in line]
    assert len(lines) == 1 and lines[0].startswith("Warning: clip file ")
    report = json.loads((tmp_path / "b.json").read_text())
    assert any("invalid polygon" in w for w in report["warnings"])


def test_report_to_stdout(plane, tmp_path, cli):
    result = cli.run(plane["csv"], "--crs", CRS, "-o", tmp_path / "t.fgb", "--report", "-")
    report = json.loads(result.stdout)
    assert report["counts"]["triangles"] == plane["n_triangles"]
    assert os.listdir(tmp_path) == ["t.fgb"]
