"""The facts of a .prj's CRS kept on disk (tinbuild.crs_cache, tinbuild.crs.KnownCRS): a run
whose .prj was seen before answers from them without pyproj, and says and writes exactly what a
run with pyproj's CRS does; the area-of-use warning still fires; a bad cache is no error."""

from __future__ import annotations

import glob
import json
import os
import pickle

import numpy as np
import pytest
from pyproj import CRS

from tinbuild import crs_cache
from tinbuild.crs import (
    KnownCRS,
    area_of_use_warning,
    crs_equal,
    crs_facts,
    crs_label,
    crs_to_esri_wkt,
    horizontal_unit,
    looks_like_degrees,
    parse_known_crs,
)
from tinbuild.io.read.readers import read_points

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MEUSE = os.path.join(REPO, "sample_data", "meuse.csv")


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "crs-cache"
    monkeypatch.setenv("TINBUILD_CACHE_DIR", str(folder))
    return folder


def _points(folder, name: str, xy, prj: str | None):
    path = folder / f"{name}.csv"
    rows = "".join(f"{float(x)!r},{float(y)!r},{i % 7}\n" for i, (x, y) in enumerate(xy))
    path.write_text("x,y,z\n" + rows)
    if prj is not None:
        (folder / f"{name}.prj").write_text(prj)
    return path


def _meuse_xy():
    return np.loadtxt(MEUSE, delimiter=",", skiprows=1, usecols=(0, 1))


def test_a_prj_seen_before_is_read_without_pyproj_and_says_the_same(tmp_path, cache):
    prj = open(os.path.join(REPO, "sample_data", "meuse.prj")).read()
    path = _points(tmp_path, "m", _meuse_xy(), prj)
    first = read_points([path])
    assert isinstance(first.crs, KnownCRS) and first.crs._crs is not None  # pyproj found them
    assert len(glob.glob(str(cache / "crs-*.json"))) == 1
    second = read_points([path])
    assert isinstance(second.crs, KnownCRS)
    assert second.crs._crs is None  # labels, units, area of use: all from the facts
    real = CRS.from_user_input(prj)
    assert crs_label(second.crs) == crs_label(real) == "EPSG:28992 (Amersfoort / RD New)"
    assert second.warnings == first.warnings
    assert second.crs.to_wkt() == real.to_wkt() and second.crs.to_epsg() == real.to_epsg()
    assert second.crs.name == real.name and hash(second.crs) == hash(real)
    assert horizontal_unit(second.crs) == horizontal_unit(real)
    assert not looks_like_degrees(second.xyz[:, :2], second.crs)
    assert second.crs._crs is None
    # what needs more builds pyproj's CRS and answers as it does
    assert crs_equal(second.crs, CRS.from_epsg(28992))
    assert crs_to_esri_wkt(second.crs) == crs_to_esri_wkt(real)
    assert second.crs == real and str(second.crs.axis_info) == str(real.axis_info)
    again = pickle.loads(pickle.dumps(second.crs))
    assert (
        isinstance(again, KnownCRS) and again == second.crs and crs_label(again) == crs_label(real)
    )


def test_the_dem_and_report_from_the_facts_equal_those_from_pyproj(tmp_path, cache, cli):
    """The .prj's CRS from the facts (second run) and pyproj's CRS of the same text (--crs):
    the same GeoTIFF bytes, the same CRS in the report, the same messages."""
    prj = open(os.path.join(REPO, "sample_data", "meuse.prj")).read()
    with_prj = _points(tmp_path, "a", _meuse_xy(), prj)
    without = _points(tmp_path, "b", _meuse_xy(), None)
    outs = {}
    for name, args in [("first", [with_prj]), ("cached", [with_prj]),
                       ("pyproj", [without, "--crs", prj])]:  # fmt: skip
        dem, report = tmp_path / f"{name}.tif", tmp_path / f"{name}.json"
        r = cli.run(*args, "-o", dem, "--res", "40", "--report", report)
        text = r.stderr.replace(str(with_prj), "IN").replace(str(without), "IN")
        outs[name] = (dem.read_bytes(), json.loads(report.read_text())["crs"],
                      text.replace(str(dem), "OUT"))  # fmt: skip
    assert outs["first"] == outs["cached"] == outs["pyproj"]
    assert outs["cached"][1]["epsg"] == 28992


def _wrong_prj_case(tmp_path, prj_crs):
    xy = [(181000.0 + 10 * i, 333600.0 + 7 * (i % 5)) for i in range(12)]
    return _points(tmp_path, "pts", xy, crs_to_esri_wkt(prj_crs))


@pytest.mark.parametrize("code", [26995, 2255, 4326, 4258])
def test_the_area_of_use_warning_fires_from_the_facts_as_from_pyproj(tmp_path, cache, code):
    """A .prj naming the wrong CRS: Mississippi (the feet hint), its feet twin, and geographic
    ones (the meuse coordinates are no degrees at all): the cached run warns word for word as
    pyproj's CRS does."""
    real = CRS.from_epsg(code)
    path = _wrong_prj_case(tmp_path, real)
    first, second = read_points([path]), read_points([path])
    assert second.crs._crs is not None  # the warning's words need pyproj: it was built
    expected = area_of_use_warning(first.xyz[:, :2], real, str(path))
    assert expected is not None
    assert [w for w in first.warnings if "area of use" in w] == [expected]
    assert [w for w in second.warnings if "area of use" in w] == [expected]


def test_points_inside_the_facts_box_are_inside_the_area_of_use():
    """The box of a projected CRS's coordinates that the facts call surely inside: every point of
    it is inside by pyproj's reckoning (random points, its corners and edges)."""
    rng = np.random.default_rng(5)
    boxes = 0
    for code in (28992, 32631, 26995, 2255, 3857, 3413, 3031, 2193, 27700, 5070, 2154, 3035):
        real = CRS.from_epsg(code)
        facts = crs_facts(real)
        box = facts["box"]
        if box is None:
            continue
        boxes += 1
        x = np.concatenate(
            [
                rng.uniform(box[0], box[2], 300),
                [box[0], box[2]] * 2,
                np.linspace(box[0], box[2], 50),
                np.linspace(box[0], box[2], 50),
            ]
        )
        y = np.concatenate([rng.uniform(box[1], box[3], 300), [box[1], box[1], box[3], box[3]],
                            np.full(50, box[1]), np.full(50, box[3])])  # fmt: skip
        known = KnownCRS(real.srs, facts)
        for px, py in zip(x, y, strict=True):
            assert known.inside(px, py)
            assert area_of_use_warning(np.array([[px, py]]), real, "p") is None, (code, px, py)
    assert boxes >= 10


def test_a_compound_prj_stays_pyproj_s_crs(tmp_path, cache):
    crs = parse_known_crs(CRS.from_epsg(7415).to_wkt())
    assert isinstance(crs, CRS) and crs.is_compound
    assert not glob.glob(str(cache / "crs-*.json"))


def test_the_cache_answers_and_a_stale_or_corrupt_entry_is_not_used(tmp_path, cache):
    text = CRS.from_epsg(32631).to_wkt()
    assert crs_label(parse_known_crs(text)) == "EPSG:32631 (WGS 84 / UTM zone 31N)"
    (entry,) = glob.glob(str(cache / "crs-*.json"))
    data = json.load(open(entry))
    data["facts"]["label"] = "CACHED"
    json.dump(data, open(entry, "w"))
    assert crs_label(parse_known_crs(text)) == "CACHED"  # what the run reads is the cache
    data["stamp"] += "x"  # computed by another pyproj or tinbuild: not used, replaced
    json.dump(data, open(entry, "w"))
    assert crs_label(parse_known_crs(text)) == "EPSG:32631 (WGS 84 / UTM zone 31N)"
    assert json.load(open(entry))["stamp"] == crs_cache.stamp()
    wrong = dict(data, stamp=crs_cache.stamp(), facts=dict(data["facts"], box="x"))
    json.dump(wrong, open(entry, "w"))  # facts of the wrong shape: not used either
    assert crs_label(parse_known_crs(text)) == "EPSG:32631 (WGS 84 / UTM zone 31N)"
    for bad in ("{not json", '{"text": 1}', "[]", ""):
        with open(entry, "w") as fh:
            fh.write(bad)
        assert crs_label(parse_known_crs(text)) == "EPSG:32631 (WGS 84 / UTM zone 31N)"
    assert json.load(open(entry))["facts"]["epsg"] == 32631


def test_an_unwritable_cache_folder_is_no_error(tmp_path, monkeypatch, cli):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("TINBUILD_CACHE_DIR", str(blocker / "cache"))
    prj = open(os.path.join(REPO, "sample_data", "meuse.prj")).read()
    path = _points(tmp_path, "m", _meuse_xy(), prj)
    r = cli.run(path, "-o", tmp_path / "d.tif", "--res", "40")
    assert "Error" not in r.output and (tmp_path / "d.tif").stat().st_size > 0
    assert sorted(os.listdir(tmp_path)) == ["a-file", "d.tif", "m.csv", "m.prj"]
    monkeypatch.setenv("TINBUILD_CACHE_DIR", "")  # off
    assert crs_cache.folder() is None and isinstance(parse_known_crs(prj), KnownCRS)


def test_the_dem_s_crs_string_is_gdal_s_and_kept_on_disk(cache):
    from rasterio.crs import CRS as RioCRS

    from tinbuild.io.write import raster_out

    rio = RioCRS.from_wkt(CRS.from_epsg(32631).to_wkt())
    raster_out._CRS_STRINGS.clear()
    assert raster_out._crs_string(rio) == rio.to_string() == "EPSG:32631"
    (entry,) = glob.glob(str(cache / "gdal-*.json"))
    data = json.load(open(entry))
    data["facts"]["string"] = "KEPT"
    json.dump(data, open(entry, "w"))
    raster_out._CRS_STRINGS.clear()
    assert raster_out._crs_string(rio) == "KEPT"  # a later process reads it from the disk
    data["stamp"] += "|another GDAL"
    json.dump(data, open(entry, "w"))
    raster_out._CRS_STRINGS.clear()
    assert raster_out._crs_string(rio) == "EPSG:32631"
    raster_out._CRS_STRINGS.clear()


def test_a_geographic_prj_inside_its_area_is_read_from_the_facts(tmp_path, cache):
    """Degrees in ETRS89 (EPSG:4258) inside Europe: the cached run decides the area of use
    itself, warns about degrees with the same words, and never builds pyproj's CRS."""
    rng = np.random.default_rng(3)
    xy = np.column_stack([rng.uniform(5.0, 6.0, 30), rng.uniform(51.0, 52.0, 30)])
    path = _points(tmp_path, "g", xy, crs_to_esri_wkt(CRS.from_epsg(4258)))
    first, second = read_points([path]), read_points([path])
    assert second.crs._crs is None
    assert second.warnings == first.warnings
    assert [w for w in second.warnings if "look like degrees" in w] != []
    assert not [w for w in second.warnings if "area of use" in w]


def test_without_a_home_the_cache_is_off_not_a_tilde_folder(monkeypatch):
    monkeypatch.delenv("TINBUILD_CACHE_DIR", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setattr(os.path, "expanduser", lambda p: p)  # as with no HOME and no passwd
    assert crs_cache.folder() is None
    monkeypatch.setenv("XDG_CACHE_HOME", "/somewhere")
    assert crs_cache.folder() == os.path.join("/somewhere", "tinbuild")
