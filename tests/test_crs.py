"""tinbuild.crs: parsing, comparison, ESRI WKT, degree detection, area of use, reprojection."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from pyproj import CRS, Transformer

from tinbuild.crs import (
    area_of_use_warning,
    crs_equal,
    crs_label,
    crs_to_esri_wkt,
    horizontal_crs,
    horizontal_unit,
    looks_like_degrees,
    parse_crs,
    reproject_xy,
)
from tinbuild.errors import CRSError
from tinbuild.io.read.readers import read_points

DATA = Path(__file__).parent / "data"


@pytest.mark.parametrize("value", ["EPSG:28992", "epsg:28992", 28992, "+init=epsg:28992"])
def test_parse_crs_accepts_user_input(value):
    if isinstance(value, str) and value.startswith("+init"):
        value = CRS.from_epsg(28992).to_wkt()  # a WKT string, as from a .prj
    assert parse_crs(value).to_epsg() == 28992


@pytest.mark.parametrize("value", ["EPSG:99999", "not a crs", ""])
def test_parse_crs_bad_quotes_value(value):
    with pytest.raises(CRSError) as err:
        parse_crs(value, "--crs")
    msg = str(err.value)
    assert msg.startswith("--crs: ")
    if value:
        assert repr(value) in msg


def test_bad_crs_argument_in_read_points():
    with pytest.raises(CRSError, match=r"--crs: cannot understand CRS 'EPSG:0'"):
        read_points([DATA / "meuse.txt"], crs="EPSG:0")
    with pytest.raises(CRSError, match=r"--to-crs: cannot understand CRS 'bogus'"):
        read_points([DATA / "meuse.txt"], crs="EPSG:28992", to_crs="bogus")


def test_crs_equal_esri_vs_epsg():
    epsg = CRS.from_epsg(28992)
    esri = CRS.from_wkt(crs_to_esri_wkt(epsg))
    assert crs_equal(epsg, esri)
    assert not crs_equal(epsg, CRS.from_epsg(28991))
    assert crs_equal(None, None) and not crs_equal(epsg, None)
    assert crs_equal(CRS.from_epsg(4326), CRS.from_user_input("OGC:CRS84"))


def test_esri_wkt_for_prj():
    wkt = crs_to_esri_wkt(CRS.from_epsg(2994))
    assert wkt.startswith("PROJCS[") and 'UNIT["foot",0.3048]' in wkt
    # Compound CRSs get a .prj of their horizontal part (or pyproj's own ESRI form).
    wkt7415 = crs_to_esri_wkt(CRS.from_epsg(7415))
    assert CRS.from_wkt(wkt7415).is_projected or CRS.from_wkt(wkt7415).is_compound
    assert crs_equal(horizontal_crs(CRS.from_wkt(wkt7415)), CRS.from_epsg(28992))


def test_label_and_units():
    assert crs_label(CRS.from_epsg(26995)) == "EPSG:26995 (NAD83 / Mississippi West)"
    assert crs_label(None) == "no CRS"
    assert horizontal_unit(CRS.from_epsg(2255))[0] == "US survey foot"
    assert horizontal_unit(CRS.from_epsg(7415)) == ("metre", 1.0)


def test_looks_like_degrees():
    small = np.array([[0.3, 6.1], [-179.0, 89.0]])
    big = np.array([[181072.0, 333611.0]])
    assert looks_like_degrees(small, None)
    assert not looks_like_degrees(big, None)
    assert not looks_like_degrees(np.array([[10.0, 95.0]]), None)
    assert looks_like_degrees(big, CRS.from_epsg(4326))  # the CRS decides when there is one
    assert not looks_like_degrees(small, CRS.from_epsg(28992))
    assert looks_like_degrees(small, CRS.from_epsg(4979))


def test_degrees_warning_from_geographic_text(tmp_path):
    path = tmp_path / "lonlat.csv"
    path.write_text("lon,lat,alt\n5.1,52.0,3\n5.2,52.1,4\n5.3,52.0,5\n")
    pc = read_points([path], crs="EPSG:4326")
    assert any("look like degrees" in w and "--to-crs" in w for w in pc.warnings)
    pc2 = read_points([path], crs="EPSG:4326", to_crs="EPSG:28992")
    assert not any("degrees" in w for w in pc2.warnings)
    x, y = Transformer.from_crs(4326, 28992, always_xy=True).transform([5.1, 5.2], [52.0, 52.1])
    np.testing.assert_allclose(pc2.xyz[:2, 0], x, rtol=1e-12)
    np.testing.assert_allclose(pc2.xyz[:2, 1], y, rtol=1e-12)
    np.testing.assert_array_equal(pc2.xyz[:, 2], [3, 4, 5])
    assert pc2.crs.to_epsg() == 28992


def test_to_crs_without_source_crs(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("x,y,z\n1,2,3\n")
    with pytest.raises(CRSError, match="--to-crs needs the CRS of the input"):
        read_points([path], to_crs="EPSG:3857")


def test_area_of_use_warning_real_trap_and_clean_cases():
    import laspy

    las = laspy.read(DATA / "mvk-thin.las")
    xy = np.column_stack([las.x, las.y])
    msg = area_of_use_warning(xy, CRS.from_epsg(26995), "mvk")
    assert msg is not None and "US survey feet" in msg
    assert area_of_use_warning(xy, CRS.from_epsg(2255), "mvk") is None
    meuse = np.array([[181072.0, 333611.0], [178605.0, 329714.0]])
    assert area_of_use_warning(meuse, CRS.from_epsg(28992), "meuse") is None
    # The reverse mix-up: the same points converted to metres but declared in feet (EPSG:2255).
    metres = xy * (1200.0 / 3937.0)
    reverse = area_of_use_warning(metres, CRS.from_epsg(2255), "m")
    assert reverse is not None and "read as metres" in reverse
    assert area_of_use_warning(metres, CRS.from_epsg(26995), "m") is None


def test_reproject_xy_matches_pyproj_and_rejects_impossible():
    xy = np.array([[181072.0, 333611.0], [178605.0, 329714.0]])
    out = reproject_xy(xy, CRS.from_epsg(28992), CRS.from_epsg(4326))
    lon, lat = Transformer.from_crs(28992, 4326, always_xy=True).transform(xy[:, 0], xy[:, 1])
    np.testing.assert_allclose(out[:, 0], lon, rtol=1e-13)
    np.testing.assert_allclose(out[:, 1], lat, rtol=1e-13)
    with pytest.raises(CRSError, match="cannot be reprojected"):
        reproject_xy(np.array([[0.0, 95.0]]), CRS.from_epsg(4326), CRS.from_epsg(3857))


def test_points_at_the_pole_do_not_reproject_to_mercator(tmp_path, cli):
    """--to-crs EPSG:3857 on points at the pole wrote coordinates of 2.4e8 (PROJ's finite
    answer at a singularity): now an error naming how many points do not reproject."""
    from tinbuild.crs import parse_crs, reproject_xy

    lonlat = np.array([[10.0, 90.0], [11.0, 89.0], [12.0, 88.0], [13.0, -90.0]])
    with pytest.raises(CRSError, match=r"2 point\(s\) do not reproject .* EPSG:3857"):
        reproject_xy(lonlat, parse_crs("EPSG:4326"), parse_crs("EPSG:3857"))
    # a zone or two beside a UTM zone is still fine, and so is Mercator short of the pole
    utm = reproject_xy(np.array([[13.0, 49.0]]), parse_crs("EPSG:4326"), parse_crs("EPSG:32631"))
    assert np.isfinite(utm).all()
    near = reproject_xy(lonlat[1:3], parse_crs("EPSG:4326"), parse_crs("EPSG:3857"))
    assert np.isfinite(near).all()
    pts = tmp_path / "pole.csv"
    pts.write_text("lon,lat,z\n10,90,1\n11,89,2\n12,88,3\n13,89.5,4\n")
    r = cli.run(pts, "--crs", "EPSG:4326", "--to-crs", "EPSG:3857", "-o", tmp_path / "t.gpkg",
                code=1)  # fmt: skip
    assert "1 point(s) do not reproject" in r.output.strip().splitlines()[-1]
    assert sorted(os.listdir(tmp_path)) == ["pole.csv"]


def test_area_of_use_check_of_an_esri_wkt_builds_one_transformer(monkeypatch):
    # an ESRI WKT (a .prj) names no authority: each Transformer.from_crs searched PROJ's database
    # (0.06-0.08 s), three times a check with the unit hints, on every file and tile. It is now
    # built once per CRS, from the equivalent EPSG definition, and says the same.
    import laspy

    from tinbuild import crs as crsmod

    las = laspy.read(DATA / "mvk-thin.las")
    xy = np.column_stack([las.x, las.y])
    esri = parse_crs(crs_to_esri_wkt(CRS.from_epsg(26995)))
    assert esri.to_authority(min_confidence=100) is not None and not esri.srs.startswith("EPSG")
    built = []
    from_crs = Transformer.from_crs
    monkeypatch.setattr(
        Transformer, "from_crs", lambda *a, **k: built.append(a) or from_crs(*a, **k)
    )
    crsmod._TO_LONLAT.clear()
    first = area_of_use_warning(xy, esri, "mvk")
    assert first is not None and "read as US survey feet they would fall inside" in first
    assert "EPSG:26995" in first and len(built) == 1
    assert area_of_use_warning(xy, esri, "mvk") == first and len(built) == 1
    crsmod._TO_LONLAT.clear()
    assert first == area_of_use_warning(xy, CRS.from_epsg(26995), "mvk")


def test_csv_whose_prj_names_the_wrong_crs_warns_once(tmp_path):
    from click.testing import CliRunner

    from tinbuild.cli.main import cli

    csv = tmp_path / "pts.csv"
    csv.write_text("x,y,z\n" + "".join(f"{181000 + 10 * i},{333600 + 7 * (i % 5)},{i % 3}\n"
                                       for i in range(12)))  # fmt: skip
    (tmp_path / "pts.prj").write_text(crs_to_esri_wkt(CRS.from_epsg(26995)))  # Mississippi
    result = CliRunner().invoke(cli, [str(csv), "-o", str(tmp_path / "d.tif"), "--res", "5"])
    assert result.exit_code == 0, result.output
    lines = [line for line in result.output.splitlines() if "area of use" in line]
    assert len(lines) == 1 and lines[0].startswith("Warning: ")
    assert "pts.csv" in lines[0] and "EPSG:26995" in lines[0]
    import rasterio

    with rasterio.open(tmp_path / "d.tif") as ds:
        assert CRS.from_wkt(ds.crs.to_wkt()).to_epsg() == 26995  # the .prj's CRS is written
