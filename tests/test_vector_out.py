"""Vector TIN writers: every output type read back with fiona (and ogrinfo), atomicity, limits."""

import math
import os
import shutil
import subprocess

import fiona
import numpy as np
import pytest
import shapely
from pyproj import CRS

import tinbuild
from tinbuild.attributes import TABLE_COLUMNS, attribute_table
from tinbuild.crs import crs_equal
from tinbuild.errors import OutputError
from tinbuild.io.write import shapefile, vector_out
from tinbuild.io.write.vector_out import resolve_driver, write_tin

EPSG = "EPSG:32631"
A, B, C = 2.0, -3.0, 5.0  # the plane z = A x + B y + C


def _plane_tin(n=12, jitter=0.3, seed=7):
    """A TIN of a jittered grid on the plane z = A x + B y + C (coordinates of a UTM zone)."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(n), np.arange(n)), axis=-1).reshape(-1, 2) * 10.0
    xy = g + rng.uniform(-jitter, jitter, g.shape) * 10.0
    x = 500000.0 + xy[:, 0]
    y = 5600000.0 + xy[:, 1]
    z = A * (x - 500000.0) + B * (y - 5600000.0) + C
    return tinbuild.triangulate(np.column_stack([x, y, z]))


@pytest.fixture(scope="module")
def tin():
    return _plane_tin()


def _ring(geometry):
    return np.asarray(geometry["coordinates"][0], dtype=np.float64)


def _signed_area(ring):
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]))


def _read(path, layer=None):
    with fiona.open(path, layer=layer) as src:
        feats = list(src)
        return feats, src.schema, src.crs


def _expected_attributes(points, tri):
    """Independent recomputation for the plane, from the vertex coordinates."""
    p = points[tri]
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    area_2d = 0.5 * abs((x[1] - x[0]) * (y[2] - y[0]) - (x[2] - x[0]) * (y[1] - y[0]))
    lengths = [math.hypot(x[(k + 1) % 3] - x[k], y[(k + 1) % 3] - y[k]) for k in range(3)]
    grad = math.hypot(A, B)
    return {
        "z_min": z.min(),
        "z_max": z.max(),
        "z_mean": z.mean(),
        "area_2d": area_2d,
        "area_3d": area_2d * math.sqrt(1 + A * A + B * B),  # area of a plane facet over its shadow
        "slope_deg": math.degrees(math.atan(grad)),
        "slope_pct": 100 * grad,
        # the plane falls towards (-A, -B): compass angle from north, clockwise
        "aspect": math.degrees(math.atan2(-A, -B)) % 360,
        "max_edge": max(lengths),
    }


# --- drivers --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, driver",
    [
        ("t.shp", "ESRI Shapefile"),
        ("t.SHP", "ESRI Shapefile"),
        ("t.gpkg", "GPKG"),
        ("t.geojson", "GeoJSON"),
        ("t.json", "GeoJSON"),
        ("t.fgb", "FlatGeobuf"),
    ],
)
def test_driver_from_extension(name, driver):
    assert resolve_driver(name) == driver


def test_driver_override_and_unknown(tmp_path, tin):
    assert resolve_driver("t.dat", "gpkg") == "GPKG"
    with pytest.raises(OutputError, match=r"supported extensions: \.shp \.gpkg"):
        write_tin(tmp_path / "t.kml", tin)
    with pytest.raises(OutputError, match="unknown vector driver 'KML'"):
        write_tin(tmp_path / "t.shp", tin, driver="KML")
    with pytest.raises(OutputError, match=r"must be named \*\.shp"):
        write_tin(tmp_path / "t.dat", tin, driver="ESRI Shapefile")
    with pytest.raises(OutputError, match=r"must be named \*\.fgb"):  # not a folder t.gpkg
        write_tin(tmp_path / "t.gpkg", tin, driver="FlatGeobuf")
    assert not os.path.exists(tmp_path / "t.gpkg")
    with pytest.warns(RuntimeWarning, match="extension"):  # GDAL's own remark, passed on
        info = write_tin(tmp_path / "t.dat", tin, driver="GPKG")  # -f wins over the extension
    assert info["driver"] == "GPKG" and fiona.listlayers(tmp_path / "t.dat")[0] == "triangles"
    os.remove(tmp_path / "t.dat")
    assert os.listdir(tmp_path) == []


# --- shapefile ------------------------------------------------------------------------------


def test_shapefile_read_back(tmp_path, tin):
    out = tmp_path / "tin.shp"
    info = write_tin(out, tin, crs=EPSG)
    t = len(tin.triangles)
    assert info["features"] == {"triangles": t}
    assert set(info["seconds"]) >= {"attributes", "geometry", "write", "total"}
    assert sorted(os.listdir(tmp_path)) == ["tin.cpg", "tin.dbf", "tin.prj", "tin.shp", "tin.shx"]
    assert (tmp_path / "tin.cpg").read_text() == "UTF-8"
    feats, schema, crs = _read(out)
    assert len(feats) == t
    assert schema["geometry"] == "3D Polygon"
    assert list(schema["properties"]) == list(TABLE_COLUMNS)
    assert schema["properties"]["id"].startswith("int")
    assert schema["properties"]["slope_pct"].startswith("float")
    assert crs_equal(CRS.from_user_input(crs.to_wkt()), CRS.from_user_input(EPSG))
    for f in feats:
        i = f.properties["id"]
        tri = tin.triangles[i]
        ring = _ring(f.geometry)
        assert len(ring) == 4 and np.array_equal(ring[0], ring[-1])
        # clockwise, as the shapefile format requires for an outer ring: a, c, b, a
        assert _signed_area(ring) < 0
        assert np.array_equal(ring, tin.points[tri[[0, 2, 1, 0]]])
        expected = _expected_attributes(tin.points, tri)
        for name, value in expected.items():
            assert f.properties[name] == pytest.approx(value, rel=1e-9, abs=1e-9), name
        nbrs = [f.properties[f"nbr{k}"] for k in (1, 2, 3)]
        assert nbrs == [int(v) for v in tin.neighbors[i]]


def test_shapefile_ring_orientation_in_the_file_itself(tmp_path, tin):
    """Parse the .shp with numpy (no GDAL): record layout and clockwise rings."""
    out = tmp_path / "tin.shp"
    write_tin(out, tin)
    raw = (tmp_path / "tin.shp").read_bytes()
    assert int.from_bytes(raw[0:4], "big") == 9994
    assert int.from_bytes(raw[24:28], "big") * 2 == len(raw)
    assert int.from_bytes(raw[32:36], "little") == 15  # PolygonZ
    # the PolygonZ record of the ESRI Shapefile Technical Description, without measures
    record = np.dtype(
        [("number", ">i4"), ("length", ">i4"), ("type", "<i4"), ("box", "<f8", 4),
         ("nparts", "<i4"), ("npoints", "<i4"), ("part0", "<i4"), ("xy", "<f8", (4, 2)),
         ("zrange", "<f8", 2), ("z", "<f8", 4)]
    )  # fmt: skip
    rec = np.frombuffer(raw[100:], dtype=record)
    assert len(rec) == len(tin.triangles)
    assert (rec["number"] == np.arange(1, len(rec) + 1)).all()
    assert (rec["length"] == 80).all() and (rec["type"] == 15).all()
    assert (rec["nparts"] == 1).all() and (rec["npoints"] == 4).all()
    xy = rec["xy"]
    area = 0.5 * np.sum(xy[:, :-1, 0] * xy[:, 1:, 1] - xy[:, 1:, 0] * xy[:, :-1, 1], axis=1)
    assert (area < 0).all()
    assert np.array_equal(rec["z"], tin.points[tin.triangles[:, [0, 2, 1, 0]], 2])


def _gdal_reference_shapefile(path, points, triangles, columns, fields):
    """The same data written by GDAL (through fiona), with the same dBASE field widths."""
    props = {
        f.name: (f"int32:{f.width}" if f.is_integer else f"float:{f.width}.{f.decimals}")
        for f in fields
    }
    schema = {"geometry": "3D Polygon", "properties": props}
    with fiona.open(path, "w", driver="ESRI Shapefile", schema=schema, encoding="utf-8") as dst:
        for i, tri in enumerate(triangles):
            ring = [tuple(map(float, points[j])) for j in (*tri, tri[0])]  # CCW: GDAL turns it
            values = {}
            for name, col in columns.items():
                v = col[i]
                if np.issubdtype(col.dtype, np.integer):
                    values[name] = int(v)
                else:
                    values[name] = None if np.isnan(v) else float(v)
            dst.write(
                fiona.Feature(
                    geometry=fiona.Geometry(type="Polygon", coordinates=[ring]), properties=values
                )
            )


@pytest.fixture
def mine_and_gdal(tmp_path):
    rng = np.random.default_rng(3)
    pts = np.column_stack(
        [rng.uniform(3e5, 3.1e5, 300), rng.uniform(6e6, 6.01e6, 300), rng.normal(100, 30, 300)]
    )
    tin = tinbuild.triangulate(pts)
    cols = attribute_table(tin.points, tin.triangles, tin.neighbors, np.arange(len(tin.triangles)))
    # the awkward values: a null, infinities, a -0.0, printf rounding ties (1/128 at 13 decimals
    # is exact; k/2**11 values sit exactly between two 14-decimal numbers)
    cols["z_min"][0] = np.nan
    cols["slope_pct"][1] = np.inf
    cols["slope_pct"][2] = -np.inf
    cols["aspect"][3] = -0.0
    cols["area_2d"][4:12] = (2 * np.arange(8) + 1) / 2.0**11
    fields = shapefile.dbf_fields(cols)
    (tmp_path / "mine").mkdir()
    (tmp_path / "gdal").mkdir()
    mine = tmp_path / "mine" / "tin.shp"
    gdal = tmp_path / "gdal" / "tin.shp"
    paths = {".shp": mine, **{e: mine.with_suffix(e) for e in (".shx", ".dbf", ".prj", ".cpg")}}
    shapefile.write_triangle_shapefile(paths, tin.points, tin.triangles, cols, fields=fields)
    _gdal_reference_shapefile(gdal, tin.points, tin.triangles, cols, fields)
    return mine, gdal


def test_shapefile_is_byte_identical_to_gdal(mine_and_gdal):
    mine, gdal = mine_and_gdal
    for ext in (".shp", ".shx", ".dbf", ".cpg"):
        assert mine.with_suffix(ext).read_bytes() == gdal.with_suffix(ext).read_bytes(), ext


def test_shapefile_reads_like_gdal_with_fiona(mine_and_gdal):
    mine, gdal = mine_and_gdal
    a, schema_a, _ = _read(mine)
    b, schema_b, _ = _read(gdal)
    assert schema_a == schema_b
    assert len(a) == len(b)
    for fa, fb in zip(a, b, strict=True):
        assert fa.geometry["coordinates"] == fb.geometry["coordinates"]
        pa, pb = dict(fa.properties), dict(fb.properties)
        for k in pa:
            va, vb = pa[k], pb[k]
            if isinstance(va, float) and math.isnan(va):
                assert isinstance(vb, float) and math.isnan(vb)
            else:
                assert va == vb and type(va) is type(vb), k


@pytest.mark.skipif(shutil.which("ogrinfo") is None, reason="ogrinfo (gdal-bin) not installed")
def test_shapefile_reads_like_gdal_with_ogrinfo(mine_and_gdal):
    mine, gdal = mine_and_gdal
    run = [shutil.which("ogrinfo"), "-ro", "-al"]
    out_a = subprocess.run([*run, str(mine)], capture_output=True, text=True, check=True)
    out_b = subprocess.run([*run, str(gdal)], capture_output=True, text=True, check=True)
    assert out_a.stderr == "" and out_b.stderr == ""
    text_a = out_a.stdout.replace(str(mine.parent), "DIR")
    text_b = out_b.stdout.replace(str(gdal.parent), "DIR")
    assert "OGRFeature(tin):0" in text_a and "POLYGON Z" in text_a
    assert text_a == text_b


def test_shapefile_sizes_are_computed_in_advance(tmp_path, tin):
    out = tmp_path / "tin.shp"
    write_tin(out, tin)
    cols = attribute_table(tin.points, tin.triangles, tin.neighbors, np.arange(len(tin.triangles)))
    shp, shx, dbf = shapefile.shapefile_sizes(len(tin.triangles), shapefile.dbf_fields(cols))
    assert (shp, shx, dbf) == tuple(
        os.path.getsize(out.with_suffix(e)) for e in (".shp", ".shx", ".dbf")
    )


def test_shapefile_2gb_guard(tmp_path, tin, monkeypatch):
    existing = tmp_path / "tin.shp"
    write_tin(existing, tin)
    before = {p: p.read_bytes() for p in tmp_path.iterdir()}
    largest = max(os.path.getsize(existing.with_suffix(e)) for e in (".shp", ".dbf"))
    monkeypatch.setattr(shapefile, "SIZE_LIMIT", largest - 1)
    with pytest.raises(OutputError, match=r"2 GB limit; write a GeoPackage \(\.gpkg\)"):
        write_tin(tmp_path / "new.shp", tin)
    with pytest.raises(OutputError, match="2 GB limit"):
        write_tin(existing, tin, overwrite=True)
    assert {p: p.read_bytes() for p in tmp_path.iterdir()} == before
    monkeypatch.setattr(shapefile, "SIZE_LIMIT", largest)  # exactly at the limit is fine
    write_tin(tmp_path / "new.shp", tin)


def test_shapefile_without_crs_and_without_z(tmp_path):
    rng = np.random.default_rng(5)
    tin = tinbuild.triangulate(rng.uniform(0, 100, (50, 2)))
    out = tmp_path / "flat.shp"
    write_tin(out, tin)
    assert not (tmp_path / "flat.prj").exists()
    feats, schema, crs = _read(out)
    assert not crs
    assert schema["geometry"] == "Polygon"
    assert len(feats) == len(tin.triangles)
    assert all(f.properties["z_min"] is None for f in feats)  # no z: null, not a made-up 0
    assert all(f.properties["area_2d"] > 0 for f in feats)


def test_existing_output_refused(tmp_path, tin):
    out = tmp_path / "tin.shp"
    write_tin(out, tin)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    with pytest.raises(OutputError, match="exists; use --overwrite"):
        write_tin(out, tin)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


# --- trimming -------------------------------------------------------------------------------


def _trim_mask(tin):
    """Remove the triangles touching the hull: a ring of the TIN's outside."""
    on_hull = np.zeros(len(tin.points), dtype=bool)
    on_hull[tin.hull_table[:, 1]] = True
    keep = ~on_hull[tin.triangles].any(axis=1)
    assert 0 < keep.sum() < len(keep)
    return keep


@pytest.mark.parametrize("ext", ["shp", "gpkg"])
def test_trimmed_ids_and_neighbours(tmp_path, tin, ext):
    keep = _trim_mask(tin)
    out = tmp_path / f"tin.{ext}"
    info = write_tin(out, tin, keep=keep, crs=EPSG)
    assert info["features"]["triangles"] == keep.sum()
    feats, _, _ = _read(out, layer="triangles" if ext == "gpkg" else None)
    ids = [f.properties["id"] for f in feats]
    assert ids == list(np.flatnonzero(keep))  # the Tin's own ids
    kept = set(ids)
    n_removed_neighbours = 0
    for f in feats:
        i = f.properties["id"]
        for k in range(3):
            full = int(tin.neighbors[i, k])
            written = f.properties[f"nbr{k + 1}"]
            if full >= 0 and full in kept:
                assert written == full
            else:
                assert written == -1
                n_removed_neighbours += full >= 0
    assert n_removed_neighbours > 0  # the test did see trimmed neighbours


# --- GeoPackage -----------------------------------------------------------------------------


def test_geopackage_layers(tmp_path, tin):
    out = tmp_path / "tin.gpkg"
    info = write_tin(out, tin, crs=EPSG)
    assert fiona.listlayers(out) == ["triangles", "nodes", "edges", "hull"]
    n, t, e = len(tin.points), len(tin.triangles), len(tin.edge_table)
    assert info["features"] == {"triangles": t, "nodes": n, "edges": e, "hull": 1}
    for layer in ("triangles", "nodes", "edges", "hull"):
        _, _, crs = _read(out, layer)
        assert crs_equal(CRS.from_user_input(crs.to_wkt()), CRS.from_user_input(EPSG)), layer

    tris, schema, _ = _read(out, "triangles")
    assert schema["geometry"] == "3D Polygon"
    assert list(schema["properties"]) == list(TABLE_COLUMNS)
    for f in tris:
        i = f.properties["id"]
        ring = _ring(f.geometry)
        assert _signed_area(ring) > 0  # CCW outside the shapefile
        assert np.array_equal(ring, tin.points[tin.triangles[i][[0, 1, 2, 0]]])
        for name, value in _expected_attributes(tin.points, tin.triangles[i]).items():
            assert f.properties[name] == pytest.approx(value, rel=1e-12, abs=1e-9), name

    nodes, schema, _ = _read(out, "nodes")
    assert schema["geometry"] == "3D Point"
    assert len(nodes) == n
    for f in nodes:
        i = f.properties["id"]
        assert f.geometry["coordinates"] == tuple(tin.points[i])
        assert f.properties["input_id"] == tin.input_index[i]

    edges, schema, _ = _read(out, "edges")
    assert schema["geometry"] == "3D LineString"
    for f in edges:
        s, e_, left, right = tin.edge_table[f.properties["id"]]
        assert np.array_equal(np.asarray(f.geometry["coordinates"]), tin.points[[s, e_]])
        assert (f.properties["left"], f.properties["right"]) == (left, right)

    hull, schema, _ = _read(out, "hull")
    assert schema["geometry"] == "3D Polygon"
    poly = shapely.geometry.shape(hull[0].geometry)
    assert poly.has_z and poly.is_valid
    expected = shapely.MultiPoint(tin.points[:, :2]).convex_hull
    assert poly.area == pytest.approx(expected.area, rel=1e-12)


def test_geopackage_trimmed_hull_and_edges(tmp_path):
    rng = np.random.default_rng(11)
    tin = tinbuild.triangulate(rng.uniform(0, 100, (400, 3)))
    # a trimmed TIN with two pieces and a hole: remove a band and a disc
    v = tin.points[tin.triangles]
    keep = ~((v[:, :, 0].max(axis=1) > 45) & (v[:, :, 0].min(axis=1) < 55))  # two pieces
    keep &= ~(np.hypot(v[:, :, 0] - 20, v[:, :, 1] - 50) < 8).any(axis=1)  # a hole
    out = tmp_path / "trim.gpkg"
    info = write_tin(out, tin, keep=keep)
    hull, _, crs = _read(out, "hull")
    assert not crs
    polys = [shapely.geometry.shape(f.geometry) for f in hull]
    assert info["features"]["hull"] == len(polys) >= 2
    assert all(p.is_valid for p in polys)
    assert any(len(p.interiors) >= 1 for p in polys)
    kept_union = shapely.union_all(shapely.polygons(tin.points[tin.triangles[keep]][:, :, :2]))
    written = shapely.union_all(polys)
    assert written.area == pytest.approx(kept_union.area, rel=1e-9)
    assert shapely.symmetric_difference(written, kept_union).area < 1e-6 * kept_union.area

    edges, _, _ = _read(out, "edges")
    for f in edges:
        left, right = f.properties["left"], f.properties["right"]
        assert (left >= 0 and keep[left]) or (right >= 0 and keep[right])
        assert left == -1 or keep[left]
        assert right == -1 or keep[right]
    touching = keep[np.maximum(tin.edge_table[:, 2], 0)] & (tin.edge_table[:, 2] >= 0)
    touching |= keep[np.maximum(tin.edge_table[:, 3], 0)] & (tin.edge_table[:, 3] >= 0)
    assert len(edges) == touching.sum()


# --- GeoJSON and FlatGeobuf -----------------------------------------------------------------


@pytest.mark.parametrize("ext", ["geojson", "fgb"])
def test_triangle_layer_formats(tmp_path, tin, ext):
    out = tmp_path / f"tin.{ext}"
    info = write_tin(out, tin, crs=EPSG)
    assert info["features"] == {"triangles": len(tin.triangles)}
    feats, schema, crs = _read(out)
    assert len(feats) == len(tin.triangles)
    assert crs_equal(CRS.from_user_input(crs.to_wkt()), CRS.from_user_input(EPSG))
    for f in feats:
        i = f.properties["id"]
        ring = _ring(f.geometry)
        assert _signed_area(ring) > 0
        assert np.allclose(ring, tin.points[tin.triangles[i][[0, 1, 2, 0]]], rtol=0, atol=1e-6)
        assert f.properties["slope_pct"] == pytest.approx(100 * math.hypot(A, B), rel=1e-9)


# --- atomicity ------------------------------------------------------------------------------


class Injected(RuntimeError):
    pass


def test_error_while_writing_shapefile_leaves_nothing(tmp_path, tin, monkeypatch):
    out = tmp_path / "tin.shp"
    write_tin(out, tin, crs=EPSG)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    def broken(path, columns, fields):
        with open(path, "wb") as f:
            f.write(b"half")
        raise Injected("disk gone")

    monkeypatch.setattr(shapefile, "_write_dbf", broken)
    with pytest.raises(Injected):
        write_tin(out, tin, overwrite=True)
    with pytest.raises(Injected):
        write_tin(tmp_path / "other.shp", tin)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_error_while_writing_geopackage_leaves_nothing(tmp_path, tin, monkeypatch):
    out = tmp_path / "tin.gpkg"
    write_tin(out, tin)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    real = vector_out._pyogrio_write

    def broken(path, layer, *args, **kwargs):
        if layer == "edges":  # two layers are already in the temporary file
            raise KeyboardInterrupt
        return real(path, layer, *args, **kwargs)

    monkeypatch.setattr(vector_out, "_pyogrio_write", broken)
    with pytest.raises(KeyboardInterrupt):
        write_tin(out, tin, overwrite=True)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_unwritable_folder(tmp_path, tin, monkeypatch):
    monkeypatch.setattr(os, "access", lambda p, mode: False)
    with pytest.raises(OutputError, match="not writable"):
        write_tin(tmp_path / "tin.gpkg", tin)
    with pytest.raises(OutputError, match="does not exist"):
        write_tin(tmp_path / "missing" / "tin.shp", tin)


def test_all_trimmed_is_an_error(tmp_path, tin):
    with pytest.raises(OutputError, match="no triangle to write"):
        write_tin(tmp_path / "t.shp", tin, keep=np.zeros(len(tin.triangles), dtype=bool))
    assert os.listdir(tmp_path) == []


def test_trimmed_hull_with_pinch_vertices(tmp_path):
    """Kept triangles that touch only at a vertex: one simple ring each, not a figure eight."""
    rng = np.random.default_rng(2)
    tin = tinbuild.triangulate(rng.uniform(0, 100, (60, 3)))
    tri = tin.triangles
    # a set of triangles around one inner vertex, every second one: they touch only there
    inner = np.setdiff1d(np.arange(len(tin.points)), tin.hull_table[:, 1])
    v = next(int(p) for p in inner if (tri == p).any(axis=1).sum() >= 6)
    fan = np.flatnonzero((tri == v).any(axis=1))
    # keep triangles of the fan that share no side with each other
    keep = np.zeros(len(tri), dtype=bool)
    chosen = []
    for t in fan:
        if all(len(set(tri[t]) & set(tri[u])) == 1 for u in chosen):
            chosen.append(t)
    keep[chosen] = True
    assert len(chosen) >= 2
    out = tmp_path / "pinch.gpkg"
    info = write_tin(out, tin, keep=keep)
    hull, _, _ = _read(out, "hull")
    polys = [shapely.geometry.shape(f.geometry) for f in hull]
    assert info["features"]["hull"] == len(chosen) == len(polys)
    assert all(p.is_valid and len(p.exterior.coords) == 4 for p in polys)
    expected = sum(shapely.Polygon(tin.points[tri[t], :2]).area for t in chosen)
    assert sum(p.area for p in polys) == pytest.approx(expected, rel=1e-12)


# --- the bulk GeoPackage writer against GDAL's own -------------------------------------------


def _gdal_reference_gpkg(path, tin, crs):
    """The same four layers written feature by feature by GDAL (pyogrio.raw.write)."""
    import pyogrio.raw

    has_z = tin.has_z
    z = " Z" if has_z else ""
    n_tri = len(tin.triangles)
    columns = attribute_table(
        tin.points, tin.triangles, tin.neighbors, np.arange(n_tri, dtype=np.int32)
    )
    segments, edge_columns = vector_out._edge_layer(tin, None)
    edge_columns = edge_columns(0, len(segments))  # the rows' columns, made chunk by chunk
    node_rows, node_columns = vector_out._node_layer(tin, tin.triangles)
    dim = 3 if has_z else 2
    ccw = tin.points[tin.triangles[:, [0, 1, 2, 0]], :dim]
    layers = [
        ("triangles", shapely.to_wkb(shapely.polygons(ccw)), columns, "Polygon" + z),
        ("nodes", shapely.to_wkb(shapely.points(tin.points[node_rows, :dim])), node_columns,
         "Point" + z),
        ("edges", shapely.to_wkb(shapely.linestrings(tin.points[segments, :dim])), edge_columns,
         "LineString" + z),
        ("hull", shapely.to_wkb(vector_out._hull_polygons(tin, None, has_z)),
         {"id": np.zeros(1, dtype=np.int32)}, "Polygon" + z),
    ]  # fmt: skip
    for i, (name, geometry, cols, gtype) in enumerate(layers):
        pyogrio.raw.write(
            path, np.asarray(geometry, dtype=object), list(cols.values()), list(cols.keys()),
            layer=name, driver="GPKG", geometry_type=gtype, crs=crs, append=i > 0,
            dataset_options=None if i else {"VERSION": "1.3"},
        )  # fmt: skip


@pytest.fixture(params=["xyz", "xy"])
def gpkg_mine_and_gdal(request, tmp_path):
    rng = np.random.default_rng(8)
    cols = 3 if request.param == "xyz" else 2
    pts = rng.uniform(0, 1000, (300, cols)) + np.array([4e5, 5e6, 0][:cols])
    tin = tinbuild.triangulate(pts)
    (tmp_path / "mine").mkdir()
    (tmp_path / "gdal").mkdir()
    mine = tmp_path / "mine" / "tin.gpkg"
    gdal = tmp_path / "gdal" / "tin.gpkg"
    write_tin(mine, tin, crs=EPSG)
    _gdal_reference_gpkg(str(gdal), tin, CRS.from_user_input(EPSG).to_wkt())
    return mine, gdal


def test_geopackage_reads_like_gdal_with_fiona(gpkg_mine_and_gdal):
    mine, gdal = gpkg_mine_and_gdal
    assert fiona.listlayers(mine) == fiona.listlayers(gdal)
    for layer in fiona.listlayers(gdal):
        a, schema_a, crs_a = _read(mine, layer)
        b, schema_b, crs_b = _read(gdal, layer)
        assert schema_a == schema_b, layer
        assert crs_a == crs_b, layer
        assert len(a) == len(b) > 0, layer
        for fa, fb in zip(a, b, strict=True):
            assert fa.id == fb.id
            assert fa.geometry["type"] == fb.geometry["type"]
            assert fa.geometry["coordinates"] == fb.geometry["coordinates"]
            assert dict(fa.properties) == dict(fb.properties)


def test_geopackage_is_a_sound_sqlite_database(gpkg_mine_and_gdal):
    import sqlite3

    mine, gdal = gpkg_mine_and_gdal
    con = sqlite3.connect(mine)
    try:
        assert con.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        assert con.execute("PRAGMA application_id").fetchone()[0] == 0x47504B47  # "GPKG"
        counts = dict(con.execute("SELECT table_name, feature_count FROM gpkg_ogr_contents"))
        for name, n in counts.items():
            assert con.execute(f'SELECT count(*), max(fid) FROM "{name}"').fetchone() == (n, n)
            assert con.execute(
                "SELECT seq FROM sqlite_sequence WHERE name = ?", (name,)
            ).fetchone() == (n,)
        ref = sqlite3.connect(gdal)
        # the extents GDAL would record
        q = "SELECT table_name, min_x, min_y, max_x, max_y, srs_id FROM gpkg_contents"
        assert sorted(con.execute(q)) == sorted(ref.execute(q))
        # every row, geometry blob included, is the one GDAL writes
        for name in counts:
            q = f'SELECT * FROM "{name}" ORDER BY fid'
            assert con.execute(q).fetchall() == ref.execute(q).fetchall(), name
        ref.close()
    finally:
        con.close()


def test_geopackage_can_be_extended_by_gdal(gpkg_mine_and_gdal):
    """GDAL appends to a layer of ours: fid, feature count and R-tree (its triggers) follow."""
    import sqlite3

    import pyogrio.raw

    mine, _ = gpkg_mine_and_gdal
    with sqlite3.connect(mine) as con:
        n = con.execute("SELECT feature_count FROM gpkg_ogr_contents WHERE table_name = 'nodes'")
        n = n.fetchone()[0]
    z = [9.0] if fiona.open(mine, layer="nodes").schema["geometry"] == "3D Point" else []
    geom = shapely.to_wkb(shapely.Point(400500.0, 5000500.0, *z))
    cols = {"id": np.array([-7], dtype=np.int32), "input_id": np.array([-7], dtype=np.int64)}
    pyogrio.raw.write(str(mine), np.array([geom], dtype=object), list(cols.values()), list(cols),
                      layer="nodes", driver="GPKG", append=True,
                      geometry_type="Point Z" if z else "Point", crs=EPSG)  # fmt: skip
    con = sqlite3.connect(mine)
    try:
        assert con.execute("SELECT max(fid), count(*) FROM nodes").fetchone() == (n + 1, n + 1)
        assert con.execute("SELECT id FROM nodes WHERE fid = ?", (n + 1,)).fetchone() == (-7,)
        assert con.execute("SELECT count(*) FROM rtree_nodes_geom").fetchone() == (n + 1,)
        assert con.execute("SELECT rtreecheck('rtree_nodes_geom')").fetchone() == ("ok",)
        assert con.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
    finally:
        con.close()
    assert len(_read(mine, "nodes")[0]) == n + 1


@pytest.mark.skipif(shutil.which("ogrinfo") is None, reason="ogrinfo (gdal-bin) not installed")
def test_geopackage_reads_like_gdal_with_ogrinfo(gpkg_mine_and_gdal):
    mine, gdal = gpkg_mine_and_gdal
    run = [shutil.which("ogrinfo"), "-ro", "-al"]
    out_a = subprocess.run([*run, str(mine)], capture_output=True, text=True, check=True)
    out_b = subprocess.run([*run, str(gdal)], capture_output=True, text=True, check=True)
    assert out_a.stderr == ""  # no warning at all
    text_a = out_a.stdout.replace(str(mine.parent), "DIR")
    text_b = out_b.stdout.replace(str(gdal.parent), "DIR")
    assert "OGRFeature(triangles):1" in text_a and "OGRFeature(hull):1" in text_a
    assert text_a == text_b


def test_geopackage_btree_with_several_levels(tmp_path):
    """Enough rows for interior pages over interior pages; SQLite must search and check it."""
    import sqlite3

    rng = np.random.default_rng(4)
    tin = tinbuild.triangulate(rng.uniform(0, 1000, (6000, 3)))
    out = tmp_path / "deep.gpkg"
    write_tin(out, tin)
    con = sqlite3.connect(out)
    try:
        assert con.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        page_size = con.execute("PRAGMA page_size").fetchone()[0]
        root = con.execute("SELECT rootpage FROM sqlite_master WHERE name = 'edges'").fetchone()
        raw = out.read_bytes()

        def page(number):
            return raw[(number - 1) * page_size : number * page_size]

        top = page(root[0])
        assert top[0] == 5  # an interior table page ...
        first_child = int.from_bytes(top[8:12], "big")  # (its right-most child)
        assert page(first_child)[0] == 5  # ... over interior pages
        n_edges = len(tin.edge_table)
        for fid in rng.integers(1, n_edges + 1, 50):
            row = con.execute('SELECT id, "left", "right" FROM edges WHERE fid = ?', (int(fid),))
            assert row.fetchone() == tuple(int(v) for v in (fid - 1, *tin.edge_table[fid - 1, 2:]))
        assert con.execute("SELECT count(*) FROM edges").fetchone()[0] == n_edges
    finally:
        con.close()


def test_geopackage_spatial_index(tmp_path):
    """Each layer has the R-tree GDAL would give it; SQLite checks it, queries find the right
    triangles, and GDAL's spatial filter (which uses it) agrees with a brute-force test."""
    import sqlite3

    rng = np.random.default_rng(9)
    tin = tinbuild.triangulate(rng.uniform(0, 1000, (5000, 3)))
    out = tmp_path / "tin.gpkg"
    info = write_tin(out, tin)
    box = (200.0, 300.0, 450.0, 520.0)  # minx miny maxx maxy
    con = sqlite3.connect(out)
    try:
        ext = dict(con.execute("SELECT table_name, extension_name FROM gpkg_extensions"))
        assert ext == {name: "gpkg_rtree_index" for name in info["features"]}
        for name, n in info["features"].items():
            assert con.execute(f"SELECT rtreecheck('rtree_{name}_geom')").fetchone() == ("ok",)
            assert con.execute(f"SELECT count(*) FROM rtree_{name}_geom").fetchone() == (n,)
        hits = {
            fid - 1
            for (fid,) in con.execute(
                "SELECT id FROM rtree_triangles_geom WHERE maxx >= ? AND minx <= ? AND "
                "maxy >= ? AND miny <= ?",
                (box[0], box[2], box[1], box[3]),
            )
        }
    finally:
        con.close()
    v = tin.points[tin.triangles]
    exact = set(
        np.flatnonzero(
            (v[:, :, 0].max(1) >= box[0])
            & (v[:, :, 0].min(1) <= box[2])
            & (v[:, :, 1].max(1) >= box[1])
            & (v[:, :, 1].min(1) <= box[3])
        )
    )
    assert exact and exact <= hits  # float32 boxes are rounded outwards: never a miss
    assert len(hits - exact) <= 0.01 * len(exact)
    with fiona.open(out, layer="triangles") as src:
        found = {f.properties["id"] for f in src.filter(bbox=box)}
    expected = {i for i in exact if shapely.Polygon(v[i, :, :2]).intersects(shapely.box(*box))}
    assert found == expected


def test_rtree_boxes_are_rounded_outwards():
    from tinbuild.io.write.gpkg import _outward_float32

    rng = np.random.default_rng(12)
    boxes = rng.uniform(-1e7, 1e7, (20000, 4))
    boxes[0] = [0.1, 0.1, -0.1, -0.1]  # not representable in float32
    boxes[1] = [0.5, 0.5, 2.0, 2.0]  # representable: kept as they are
    f = _outward_float32(boxes).astype(np.float64)
    assert (f[:, [0, 2]] <= boxes[:, [0, 2]]).all() and (f[:, [1, 3]] >= boxes[:, [1, 3]]).all()
    assert (np.abs(f - boxes) <= np.abs(boxes) * 2.0**-23).all()  # one float32 step at most
    assert f[0, 0] < 0.1 < f[0, 1] and np.array_equal(f[1], boxes[1])


def test_error_inside_the_bulk_geopackage_writer_leaves_nothing(tmp_path, tin, monkeypatch):
    from tinbuild.io.write import gpkg

    out = tmp_path / "tin.gpkg"
    write_tin(out, tin)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    real = gpkg._write_table_pages
    calls = []

    def broken(*args):
        calls.append(1)
        if len(calls) == 3:  # pages of two tables are in the temporary file already
            raise OSError(28, "No space left on device")
        return real(*args)

    monkeypatch.setattr(gpkg, "_write_table_pages", broken)
    with pytest.raises(OutputError, match=r"no space left on device writing .*tin\.gpkg$"):
        write_tin(out, tin, overwrite=True)
    assert len(calls) == 3
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_a_sliver_kept_alone_at_map_coordinates_is_a_shell_of_the_hull_layer():
    # a tile's core can own a lone sliver (its neighbours owned by other tiles): its ring's
    # area from absolute coordinates (~1e5 x 4e5) cancelled to 0 and made it a "hole in no
    # shell", an internal error for the tile (seen with a clip and a dense breakline in tiles)
    import tinbuild
    from tinbuild.io.write.vector_out import _hull_polygons

    base = np.array([85702.5, 447221.25])
    xy = base + np.array([[0.0, 0.0], [0.04, 0.0], [0.02, 1e-7]])
    tin = tinbuild.triangulate(np.column_stack([xy, np.zeros(len(xy))]))
    (poly,) = _hull_polygons(tin, np.ones(1, bool), has_z=False)
    assert len(poly.interiors) == 0 and 0 < poly.area < 1e-8
