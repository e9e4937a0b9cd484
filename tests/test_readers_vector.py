"""Vector points via fiona: PointZ shapefile, 2D GeoPackage with a z attribute, error cases."""

from __future__ import annotations

import csv
from pathlib import Path

import fiona
import numpy as np
import pytest

from tinbuild.errors import CRSError, InputError
from tinbuild.io.read.readers import read_points

DATA = Path(__file__).parent / "data"


def meuse_expected() -> np.ndarray:
    with open(DATA / "meuse.txt", newline="") as fh:
        return np.array(
            [[float(r["x"]), float(r["y"]), float(r["elev"])] for r in csv.DictReader(fh)]
        )


def test_shapefile_pointz():
    pc = read_points([DATA / "MASS_topo_DERIVED.shp"])
    with open(DATA / "MASS_topo.csv", newline="") as fh:
        expected = np.array(
            [[float(r["x"]), float(r["y"]), float(r["z"])] for r in csv.DictReader(fh)]
        )
    assert pc.xyz.shape == (52, 3)
    np.testing.assert_array_equal(pc.xyz, expected)
    assert pc.crs is None and any("no CRS" in w for w in pc.warnings)


def test_gpkg_z_from_attribute():
    pc = read_points([DATA / "meuse_elev_DERIVED.gpkg"], z="ELEV")
    assert pc.xyz.shape == (155, 3)
    np.testing.assert_array_equal(pc.xyz, meuse_expected())
    assert pc.crs.to_epsg() == 28992
    assert not any("no CRS" in w or "degrees" in w for w in pc.warnings)


def test_gpkg_2d_without_z_says_so():
    with pytest.raises(InputError) as err:
        read_points([DATA / "meuse_elev_DERIVED.gpkg"])
    msg = str(err.value)
    assert "meuse_elev_DERIVED.gpkg" in msg and "2D" in msg and "--z FIELD" in msg
    assert "elev, zinc, landuse" in msg


def test_unknown_z_attribute():
    with pytest.raises(InputError, match=r"no attribute named 'height' for --z") as err:
        read_points([DATA / "meuse_elev_DERIVED.gpkg"], z="height")
    assert err.value.param == "z"


def test_text_attribute_as_z_is_a_bad_row():
    with pytest.raises(
        InputError, match=r"feature 1: attribute 'landuse' = 'Ah' is not a finite"
    ) as err:
        read_points([DATA / "meuse_elev_DERIVED.gpkg"], z="landuse")
    assert err.value.param == "skip_bad_rows"


def test_gpkg_and_text_with_same_crs_merge():
    pc = read_points([DATA / "meuse_elev_DERIVED.gpkg", DATA / "meuse.txt"], z="elev")
    assert pc.xyz.shape == (310, 3)
    np.testing.assert_array_equal(pc.xyz[:155], pc.xyz[155:])
    assert pc.crs.to_epsg() == 28992
    assert any("meuse.txt: no CRS; assuming EPSG:28992" in w for w in pc.warnings)


def test_gpkg_crs_override_disagreeing_warns():
    pc = read_points([DATA / "meuse_elev_DERIVED.gpkg"], z="elev", crs="EPSG:28991")
    assert pc.crs.to_epsg() == 28991
    assert any("overrides the file's CRS EPSG:28992" in w for w in pc.warnings)


def test_gpkg_crs_override_agreeing_is_quiet():
    pc = read_points([DATA / "meuse_elev_DERIVED.gpkg"], z="elev", crs="EPSG:28992")
    assert not any("overrides" in w for w in pc.warnings)


def test_gpkg_and_other_crs_conflict():
    with pytest.raises(CRSError, match="different CRSs"):
        read_points([DATA / "meuse_elev_DERIVED.gpkg", DATA / "mvk-thin.las"], z="elev")


def write_layer(path: Path, geometry: str, features: list, props=None, crs="EPSG:32631"):
    schema = {"geometry": geometry, "properties": props or {}}
    driver = {
        ".gpkg": "GPKG",
        ".geojson": "GeoJSON",
        ".fgb": "FlatGeobuf",
        ".shp": "ESRI Shapefile",
    }
    # FlatGeobuf's spatial index reorders the features; keep the written order for the test.
    options = {"SPATIAL_INDEX": "NO"} if path.suffix == ".fgb" else {}
    with fiona.open(
        path, "w", driver=driver[path.suffix], schema=schema, crs=crs, **options
    ) as dst:
        for geom, attrs in features:
            dst.write({"geometry": geom, "properties": attrs})


@pytest.mark.parametrize("ext", [".geojson", ".fgb", ".gpkg"])
def test_multipoint_z_formats(tmp_path, ext):
    path = tmp_path / f"pts{ext}"
    feats = [
        ({"type": "MultiPoint", "coordinates": [(500000, 1, 10), (500001, 2, 11)]}, {}),
        ({"type": "MultiPoint", "coordinates": [(500002, 3, 12)]}, {}),
    ]
    write_layer(path, "3D MultiPoint", feats)
    pc = read_points([path])
    np.testing.assert_array_equal(pc.xyz, [[500000, 1, 10], [500001, 2, 11], [500002, 3, 12]])
    assert pc.crs.to_epsg() == 32631


def test_non_point_layer(tmp_path):
    path = tmp_path / "lines.gpkg"
    write_layer(path, "LineString", [({"type": "LineString", "coordinates": [(0, 0), (1, 1)]}, {})])
    with pytest.raises(InputError, match=r"lines\.gpkg: the layer holds LineString geometries"):
        read_points([path])


def test_null_geometry_bad_row_and_skip(tmp_path):
    path = tmp_path / "p.gpkg"
    feats = [
        ({"type": "Point", "coordinates": (500000, 1)}, {"h": 5.0}),
        (None, {"h": 6.0}),
        ({"type": "Point", "coordinates": (500002, 3)}, {"h": None}),
        ({"type": "Point", "coordinates": (500003, 4)}, {"h": 7.0}),
    ]
    write_layer(path, "Point", feats, props={"h": "float"})
    with pytest.raises(InputError, match=r"feature 2: no geometry \(and 1 more\)"):
        read_points([path], z="h")
    pc = read_points([path], z="h", skip_bad_rows=True)
    np.testing.assert_array_equal(pc.xyz, [[500000, 1, 5], [500003, 4, 7]])
    assert pc.n_bad_rows == 2
    assert any("skipped 2 bad feature" in w for w in pc.warnings)


def test_not_a_vector_file(tmp_path):
    path = tmp_path / "junk.gpkg"
    path.write_bytes(b"not a geopackage at all")
    with pytest.raises(InputError, match=r"junk\.gpkg: not a readable vector file"):
        read_points([path])


def test_vector_from_stdin_refused():
    import io

    with pytest.raises(InputError, match="cannot be read from stdin"):
        read_points(["-"], input_format="vector", stdin=io.BytesIO(b""))


@pytest.mark.parametrize(
    "name, z", [("MASS_topo_DERIVED.shp", None), ("meuse_elev_DERIVED.gpkg", "elev")]
)
def test_fast_path_equals_fiona_loop(monkeypatch, name, z):
    from tinbuild.io.read import vector_in

    fast = read_points([DATA / name], z=z)
    assert vector_in._read_fast(str(DATA / name), None, z and z.lower()) is not None
    monkeypatch.setattr(vector_in, "_read_fast", lambda *a: None)
    slow = read_points([DATA / name], z=z)
    np.testing.assert_array_equal(fast.xyz, slow.xyz)
    assert fast.warnings == slow.warnings


def test_empty_layer(tmp_path):
    path = tmp_path / "empty.gpkg"
    write_layer(path, "3D Point", [])
    with pytest.raises(InputError, match=r"empty\.gpkg: the layer holds no usable points"):
        read_points([path])


@pytest.mark.parametrize("ext", [".geojson", ".gpkg"])
def test_point_beyond_the_coordinate_limit_is_a_bad_feature(tmp_path, ext):
    # was read as it is: differences of such coordinates overflow to inf downstream
    path = tmp_path / f"p{ext}"
    feats = [
        ({"type": "Point", "coordinates": (500000, 1, 5)}, {}),
        ({"type": "Point", "coordinates": (1.7e308, 2, 6)}, {}),
        ({"type": "Point", "coordinates": (500002, 3, 7)}, {}),
        ({"type": "Point", "coordinates": (500003, -1.5e307, 8)}, {}),
    ]
    write_layer(path, "3D Point", feats)
    with pytest.raises(InputError) as err:
        read_points([path])
    assert str(err.value) == (
        f"{path}, feature 2: coordinates (1.7e+308, 2.0) lie beyond +-1e+307 (their "
        f"differences would overflow) (and 1 more); use --skip-bad-rows to skip such features"
    )
    pc = read_points([path], skip_bad_rows=True)
    np.testing.assert_array_equal(pc.xyz, [[500000, 1, 5], [500002, 3, 7]])
    assert pc.n_bad_rows == 2
