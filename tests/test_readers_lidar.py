"""LAS/LAZ points: the four real files and their CRS traps, class filter, broken WKT records."""

from __future__ import annotations

import io
from pathlib import Path

import laspy
import numpy as np
import pytest
from laspy.vlrs.known import WktCoordinateSystemVlr

from tinbuild.errors import CRSError, InputError
from tinbuild.io.read.readers import read_points

DATA = Path(__file__).parent / "data"


def independent_xyz(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Scaled coordinates recomputed from the raw integers and the header scale/offset."""
    las = laspy.read(path)
    h = las.header
    xyz = np.column_stack(
        [
            np.asarray(las.X, dtype=np.float64) * h.scales[0] + h.offsets[0],
            np.asarray(las.Y, dtype=np.float64) * h.scales[1] + h.offsets[1],
            np.asarray(las.Z, dtype=np.float64) * h.scales[2] + h.offsets[2],
        ]
    )
    return xyz, np.asarray(las.classification)


def test_simple_las_no_crs_warning():
    pc = read_points([DATA / "simple.las"])
    xyz, _ = independent_xyz(DATA / "simple.las")
    assert pc.xyz.shape == (1065, 3)
    np.testing.assert_allclose(pc.xyz, xyz, rtol=0, atol=1e-9)
    assert pc.xyz[:, 2].min() == pytest.approx(406.59)
    assert pc.xyz[:, 2].max() == pytest.approx(586.38)
    assert pc.crs is None
    assert sum("no CRS" in w for w in pc.warnings) == 1
    assert pc.n_filtered == 0


def test_class_filter_counts_removed_points():
    pc = read_points([DATA / "simple.las"], classes=[2])
    xyz, cls = independent_xyz(DATA / "simple.las")
    assert pc.xyz.shape == (276, 3)
    assert pc.n_filtered == 789
    np.testing.assert_allclose(pc.xyz, xyz[cls == 2], rtol=0, atol=1e-9)


def test_class_filter_empty_lists_classes_present():
    with pytest.raises(InputError) as err:
        read_points([DATA / "mvk-thin.las"], classes=[7, 8])
    msg = str(err.value)
    assert "mvk-thin.las" in msg and "no point has class 7,8" in msg
    for part in ("1 (129 points)", "2 (1693 points)", "12 (3702 points)"):
        assert part in msg


def test_column_options_ignored_for_las():
    pc = read_points([DATA / "simple.las"], z="elev")
    assert pc.xyz.shape == (1065, 3)
    assert any("--x/--y/--z are ignored for LAS/LAZ" in w for w in pc.warnings)


def test_class_out_of_range():
    with pytest.raises(InputError, match=r"--classes: LAS classes are 0\.\.255"):
        read_points([DATA / "simple.las"], classes=[2, 300])


def test_classes_without_las_input(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("x,y,z\n1,2,3\n")
    with pytest.raises(InputError, match="--classes"):
        read_points([path], classes=[2])


def test_mvk_wrong_units_warning():
    pc = read_points([DATA / "mvk-thin.las"])
    assert pc.xyz.shape == (6280, 3)
    assert pc.crs.to_epsg() == 26995
    trap = [w for w in pc.warnings if "area of use" in w]
    assert len(trap) == 1
    assert "EPSG:26995" in trap[0] and "--crs" in trap[0]
    assert "US survey feet" in trap[0] and "(-91.15, 32.99)" in trap[0]


def test_mvk_with_crs_override_is_quiet_about_area():
    pc = read_points([DATA / "mvk-thin.las"], crs="EPSG:2255")
    assert pc.crs.to_epsg() == 2255
    assert any("overrides the file's CRS EPSG:26995" in w for w in pc.warnings)
    assert not any("area of use" in w for w in pc.warnings)
    assert any("US survey foot" in w for w in pc.warnings)


def test_autzen_feet_crs_note():
    pc = read_points([DATA / "autzen_trim.laz"], classes=[2])
    assert pc.xyz.shape == (26107, 3)
    assert pc.n_filtered == 83893
    assert pc.xyz[:, 2].min() == pytest.approx(406.26)
    assert pc.xyz[:, 2].max() == pytest.approx(434.06)
    assert pc.crs is not None and pc.crs.to_epsg() is None
    assert pc.crs.axis_info[0].unit_name == "foot"
    assert any("in foot" in w for w in pc.warnings)
    assert not any("area of use" in w or "no CRS" in w for w in pc.warnings)


def test_ahn_compound_crs_las14():
    pc = read_points([DATA / "ahn_small.laz"])
    xyz, _ = independent_xyz(DATA / "ahn_small.laz")
    assert pc.xyz.shape == (39233, 3)
    np.testing.assert_allclose(pc.xyz, xyz, rtol=0, atol=1e-9)
    assert pc.crs.to_epsg() == 7415
    assert pc.warnings == []


def test_ahn_reprojected_to_wgs84():
    from pyproj import Transformer

    pc = read_points([DATA / "ahn_small.laz"], classes=[2], to_crs="EPSG:4326")
    xyz, cls = independent_xyz(DATA / "ahn_small.laz")
    lon, lat = Transformer.from_crs(28992, 4326, always_xy=True).transform(
        xyz[cls == 2, 0], xyz[cls == 2, 1]
    )
    np.testing.assert_allclose(pc.xyz[:, 0], lon, atol=1e-9)
    np.testing.assert_allclose(pc.xyz[:, 1], lat, atol=1e-9)
    np.testing.assert_array_equal(pc.xyz[:, 2], xyz[cls == 2, 2])
    assert 4.3 < pc.xyz[0, 0] < 4.4 and 51.9 < pc.xyz[0, 1] < 52.1  # TU Delft campus
    assert pc.crs.to_epsg() == 4326
    assert any("look like degrees" in w for w in pc.warnings)


def with_wkt(tmp_path: Path, wkt: str) -> Path:
    las = laspy.read(DATA / "simple.las")
    las.header.vlrs.append(WktCoordinateSystemVlr(wkt))
    out = tmp_path / "broken.las"
    las.write(out)
    return out


@pytest.mark.parametrize(
    "wkt, fragment", [("", "WKT CRS record is empty"), ("GARBAGE[]", "cannot be parsed")]
)
def test_broken_wkt_needs_crs(tmp_path, wkt, fragment):
    path = with_wkt(tmp_path, wkt)
    with pytest.raises(CRSError) as err:
        read_points([path])
    msg = str(err.value)
    assert str(path) in msg and fragment in msg and "--crs" in msg
    pc = read_points([path], crs="EPSG:2994")
    assert pc.crs.to_epsg() == 2994
    assert pc.xyz.shape == (1065, 3)
    assert any("unusable CRS" in w and fragment in w for w in pc.warnings)


def test_merge_las_files_with_different_crs_is_an_error():
    with pytest.raises(CRSError) as err:
        read_points([DATA / "ahn_small.laz", DATA / "mvk-thin.las"])
    msg = str(err.value)
    assert "different CRSs" in msg and "EPSG:7415" in msg and "EPSG:26995" in msg
    assert "--to-crs" in msg


def test_merge_las_files_with_crs_override():
    pc = read_points([DATA / "simple.las", DATA / "autzen_trim.laz"], crs="EPSG:2994")
    assert pc.xyz.shape == (111065, 3)
    assert pc.source_of_row.tolist().count(0) == 1065
    assert pc.crs.to_epsg() == 2994


def test_las_without_crs_takes_the_other_inputs_crs():
    pc = read_points([DATA / "simple.las", DATA / "autzen_trim.laz"])
    assert pc.crs.name == "NAD_1983_HARN_Lambert_Conformal_Conic"
    assert any("simple.las: no CRS; assuming" in w for w in pc.warnings)


def test_merge_las_files_with_to_crs():
    from pyproj import Transformer

    pc = read_points([DATA / "ahn_small.laz", DATA / "mvk-thin.las"], to_crs="EPSG:3857")
    assert pc.xyz.shape == (39233 + 6280, 3)
    assert pc.crs.to_epsg() == 3857
    mvk, _ = independent_xyz(DATA / "mvk-thin.las")
    x, y = Transformer.from_crs(26995, 3857, always_xy=True).transform(mvk[:, 0], mvk[:, 1])
    rows = pc.source_of_row == 1
    np.testing.assert_allclose(pc.xyz[rows, 0], x, rtol=1e-12)
    np.testing.assert_allclose(pc.xyz[rows, 1], y, rtol=1e-12)
    # The mvk trap is still reported (it is about the source file, not the target).
    assert any("mvk-thin.las" in w and "area of use" in w for w in pc.warnings)


def test_las_from_stdin():
    stream = io.BytesIO((DATA / "simple.las").read_bytes())
    pc = read_points(["-"], input_format="las", stdin=stream, classes=[1])
    assert pc.xyz.shape == (789, 3)
    assert pc.n_filtered == 276


def test_not_a_las_file(tmp_path):
    path = tmp_path / "fake.las"
    path.write_text("x,y,z\n1,2,3\n")
    with pytest.raises(InputError, match=r"fake\.las: not a readable LAS/LAZ file"):
        read_points([path])


def test_truncated_las_file(tmp_path):
    path = tmp_path / "cut.las"
    path.write_bytes((DATA / "simple.las").read_bytes()[:5000])  # 140 records and a part
    with pytest.raises(InputError) as err:
        read_points([path])
    assert str(err.value) == (
        f"{path}: truncated LAS file: the header declares 1,065 points but the file holds "
        f"140; use --skip-bad-rows to read the 140 that are there"
    )


def test_empty_wkt_next_to_good_geotiff_keys(tmp_path):
    las = laspy.read(DATA / "mvk-thin.las")
    las.header.vlrs.append(WktCoordinateSystemVlr(""))
    path = tmp_path / "mvk_emptywkt.las"
    las.write(path)
    pc = read_points([path])
    assert pc.crs.to_epsg() == 26995
    assert any("WKT CRS record is empty; using its GeoTIFF CRS keys" in w for w in pc.warnings)


def test_truncated_las_from_stdin_names_both_counts():
    data = (DATA / "simple.las").read_bytes()[: 227 + 300 * 34]
    with pytest.raises(InputError, match=r"^-: truncated LAS file: the header declares 1,065 "):
        read_points(["-"], input_format="las", stdin=io.BytesIO(data))
    pc = read_points(["-"], input_format="las", stdin=io.BytesIO(data), skip_bad_rows=True)
    full, _ = independent_xyz(DATA / "simple.las")
    np.testing.assert_array_equal(pc.xyz, full[:300])
    assert "-: truncated LAS file: the header declares 1,065 points but the file holds 300" in (
        "; ".join(pc.warnings)
    )


@pytest.mark.parametrize("name", ["simple.las", "mvk-thin.las", "ahn_small.laz", "autzen_trim.laz"])
def test_real_files_pass_the_header_checks_and_read_in_full(name):
    from tinbuild.io.read.lidar import check_layout, points_in_file

    path = DATA / name
    with open(path, "rb") as fh:
        lay = check_layout(fh, path.stat().st_size, str(path))
    header = laspy.read(path).header
    assert lay.point_count == header.point_count
    if not lay.compressed:
        assert points_in_file(lay) == header.point_count
    pc = read_points([path], crs="EPSG:2994")
    xyz, _ = independent_xyz(path)
    np.testing.assert_array_equal(pc.xyz, xyz)


def _with_noise(tmp_path):
    """tests/data/autzen_trim.laz (real lidar) with some of its points marked as noise (classes 7
    and 18) and withheld, as a noisy survey would come: the default filters must drop them."""
    import laspy

    las = laspy.read(str(DATA / "autzen_trim.laz"))
    rng = np.random.default_rng(5)
    n = len(las.points)
    idx = rng.permutation(n)
    cls = np.asarray(las.classification).copy()
    cls[idx[:300]] = 7
    cls[idx[300:500]] = 18
    las.classification = cls
    withheld = np.zeros(n, dtype=np.uint8)
    withheld[idx[450:700]] = 1  # 50 of them noise too: counted once, as noise
    las.withheld = withheld
    path = tmp_path / "noisy.las"
    las.write(str(path))
    return path, n


def test_noise_and_withheld_points_are_left_out_by_default(tmp_path):
    path, n = _with_noise(tmp_path)
    cloud = read_points([path])
    assert len(cloud.xyz) == n - 700 and cloud.n_filtered == 700
    assert cloud.notes == [
        f"{path}: left out 500 noise (class 7/18), 200 withheld point(s) by default "
        "(--classes all keeps them)"
    ]
    every = read_points([path], classes="all")
    assert len(every.xyz) == n and every.notes == []
    ground = read_points([path], classes=[2])
    import laspy

    cls = np.asarray(laspy.read(str(path)).classification)
    assert len(ground.xyz) == int((cls == 2).sum())


def test_returns_first_and_last(tmp_path):
    import laspy

    las = laspy.read(str(DATA / "autzen_trim.laz"))
    rn, nr = np.asarray(las.return_number), np.asarray(las.number_of_returns)
    assert len(read_points([str(DATA / "autzen_trim.laz")], returns="first").xyz) == int(
        (rn <= 1).sum()
    )
    last = read_points([str(DATA / "autzen_trim.laz")], returns="last")
    assert len(last.xyz) == int((rn >= nr).sum()) < len(rn)
