"""Delimited text points: real survey files and synthetic delimiter / comment / bad-row cases."""

from __future__ import annotations

import csv
import io
import json
import random
from pathlib import Path

import numpy as np
import pytest

from tinbuild.errors import CRSError, InputError
from tinbuild.formats import INPUT_FORMATS
from tinbuild.io.read.readers import read_points
from tinbuild.io.read.text import detect_delimiter, parse_text_bytes

DATA = Path(__file__).parent / "data"
SHARED = Path("/work/shared/data")


def write(tmp_path: Path, name: str, text: str | bytes) -> str:
    path = tmp_path / name
    if isinstance(text, str):
        path.write_text(text, encoding="utf-8")
    else:
        path.write_bytes(text)
    return str(path)


def expected_from_csv(path: Path, cols: tuple[str, str, str]) -> np.ndarray:
    """Independent reading with the csv module (handles the quoted header)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return np.array([[float(r[c]) for c in cols] for r in rows])


# --- real files ---------------------------------------------------------------------------------


def test_mass_topo_skips_rownames_column():
    pc = read_points([DATA / "MASS_topo.csv"])
    expected = expected_from_csv(DATA / "MASS_topo.csv", ("x", "y", "z"))
    assert pc.xyz.shape == (52, 3)
    assert pc.xyz.dtype == np.float64
    np.testing.assert_array_equal(pc.xyz, expected)
    assert pc.xyz[0].tolist() == [0.3, 6.1, 870.0]
    assert pc.crs is None
    assert pc.sources == [str(DATA / "MASS_topo.csv")]
    assert pc.source_of_row.dtype == np.int32 and (pc.source_of_row == 0).all()
    assert any("no CRS" in w for w in pc.warnings)
    # x in 0..6.3, y in 0..6.2 and no CRS: they look like degrees.
    assert any("look like degrees" in w and "--to-crs" in w for w in pc.warnings)


def test_meuse_quoted_header_elev_is_z():
    pc = read_points([DATA / "meuse.txt"])
    expected = expected_from_csv(DATA / "meuse.txt", ("x", "y", "elev"))
    assert pc.xyz.shape == (155, 3)
    np.testing.assert_array_equal(pc.xyz, expected)
    assert pc.xyz[:, 2].min() == pytest.approx(5.18) and pc.xyz[:, 2].max() == pytest.approx(10.52)
    assert not any("degrees" in w for w in pc.warnings)


def test_meuse_z_by_name_and_index():
    by_name = read_points([DATA / "meuse.txt"], z="ZINC")
    by_index = read_points([DATA / "meuse.txt"], z=6)
    by_index_str = read_points([DATA / "meuse.txt"], z="6")
    expected = expected_from_csv(DATA / "meuse.txt", ("x", "y", "zinc"))
    for pc in (by_name, by_index, by_index_str):
        np.testing.assert_array_equal(pc.xyz, expected)


def test_hagtest_space_separated():
    pc = read_points([DATA / "hagtest.txt"])
    rows = [
        [float(v) for v in line.split()[:3]]
        for line in (DATA / "hagtest.txt").read_text().splitlines()[1:]
        if line.strip()
    ]
    assert pc.xyz.shape == (10, 3)
    np.testing.assert_array_equal(pc.xyz, np.array(rows))


ROBUSTNESS_CASES = sorted(
    p for p in (SHARED / "robustness").glob("*/*.json") if p.with_suffix(".csv").exists()
)


@pytest.mark.skipif(not ROBUSTNESS_CASES, reason="shared robustness data not present")
@pytest.mark.parametrize("case", ROBUSTNESS_CASES, ids=lambda p: p.stem)
def test_robustness_csv_bit_identical_to_json(case):
    csv_path = case.with_suffix(".csv")
    data = json.loads(case.read_text())
    if isinstance(data, dict):  # matplotlib's case keeps the points under a key
        data = data["tri_points"]
    xy = np.array(data, dtype=np.float64)
    pc = read_points([str(csv_path)])
    assert pc.xyz.shape == (xy.shape[0], 3)
    assert np.array_equal(pc.xyz[:, :2].view(np.int64), xy.view(np.int64))


# --- parser exactness --------------------------------------------------------------------------


def test_tokens_bit_identical_to_python_float():
    rnd = random.Random(7)
    tokens = []
    for _ in range(6000):
        kind = rnd.randrange(6)
        if kind == 0:
            tokens.append(f"{rnd.uniform(-1e7, 1e7):.{rnd.randint(0, 9)}f}")
        elif kind == 1:
            tokens.append(repr(rnd.uniform(-1e3, 1e3) * 10.0 ** rnd.randint(-30, 30)))
        elif kind == 2:
            tokens.append(str(rnd.randint(-(10**19), 10**19)))
        elif kind == 3:
            tokens.append(f"{rnd.randint(0, 999999)}e{rnd.randint(-30, 30)}")
        elif kind == 4:
            tokens.append(f"{rnd.choice('+-')}.{rnd.randint(0, 10**12)}")
        else:
            tokens.append(f"-0.{rnd.randint(0, 10**8):08d}E+{rnd.randint(0, 25)}")
    # Hard cases: halfway between doubles (2**53 + 1), subnormals, the extremes, underflow to 0,
    # and 17-digit repr values over the whole exponent range (the Eisel-Lemire tier).
    tokens += [
        "9007199254740993",
        "9007199254740995",
        "4503599627370497.5",
        "1.00000000000000011102230246251565404236316680908203125",
        "2.2250738585072011e-308",
        "2.2250738585072014e-308",
        "4.9e-324",
        "1e-400",
        "123456789012345678",
        "0.000000000000000000000000000001234567890123456789",
    ]
    tokens += [repr(rnd.uniform(-1, 1) * 10.0 ** rnd.randint(-320, 307)) for _ in range(3000)]
    tokens += [f"{rnd.randint(1, 10**18)}e{rnd.randint(-345, 280)}" for _ in range(3000)]
    tokens += ["0"] * (-len(tokens) % 3)
    rows = [tokens[i : i + 3] for i in range(0, len(tokens), 3)]
    rows.append(["0", "1", "1.7976931348623157e308"])  # the largest double: z only (x, y <= 1e307)
    expected = np.array([[float(t) for t in r] for r in rows])
    assert np.isfinite(expected).all()
    xyz, _, _ = parse_text_bytes(("\n".join(",".join(r) for r in rows)).encode(), "t")
    assert np.array_equal(xyz.view(np.int64), expected.view(np.int64))
    comma = "\n".join(";".join(t.replace(".", ",") for t in r) for r in rows).encode()
    xyz2, _, _ = parse_text_bytes(comma, "t")
    assert np.array_equal(xyz2.view(np.int64), expected.view(np.int64))


# --- delimiters, comments, headers ------------------------------------------------------------


@pytest.mark.parametrize(
    "text",
    [
        "x,y,z\n1.5,2,3\n4,5.25,6\n",
        "x;y;z\n1,5;2;3\n4;5,25;6\n",
        "x\ty\tz\n1.5\t2\t3\n4\t5.25\t6\n",
        "x   y  z\n  1.5   2 3\n4\t 5.25    6   \n",
        "# a comment\nx, y, z   # trailing\n\n1.5 , 2 , 3\n# another\n\n4,5.25,6 # c\n",
        "1.5,2,3\r\n4,5.25,6\r\n",
        "E;N;H\n1,5;2;3\n4;5,25;6",
        "Easting,Northing,Elevation\n1.5,2,3\n4,5.25,6\n",
        "LON,LAT,ALT\n1.5,2,3\n4,5.25,6\n",
        '"id","x","y","height"\n"a",1.5,2,3\n"b",4,5.25,6\n',
        "\ufeffX,Y,Z\n1.5,2,3\n4,5.25,6\n",
        "x\ty\tz\n1,5\t2\t3\n4\t5,25\t6\n",
        "1,5 2 3\n4 5,25 6\n",
        "1.5, 2, 3\n4, 5.25, 6\n",
    ],
    ids=[
        "comma",
        "semicolon-decimal-comma",
        "tab",
        "spaces",
        "comments",
        "crlf-noheader",
        "ENH",
        "easting",
        "lonlat",
        "quoted-id",
        "bom",
        "tab-decimal-comma",
        "blanks-decimal-comma",
        "comma-space",
    ],
)
def test_delimiters_and_headers(tmp_path, text):
    path = write(tmp_path, "p.csv", text)
    pc = read_points([path])
    np.testing.assert_array_equal(pc.xyz, [[1.5, 2.0, 3.0], [4.0, 5.25, 6.0]])
    assert pc.n_bad_rows == 0


def test_german_latin1_header(tmp_path):
    path = write(
        tmp_path, "p.csv", "Punkt;Rechtswert;Hochwert;Höhe\n1;3500,5;5800;12,25\n".encode("latin-1")
    )
    pc = read_points([path])
    np.testing.assert_array_equal(pc.xyz, [[3500.5, 5800.0, 12.25]])


def test_detect_delimiter_prefers_semicolon_over_decimal_comma():
    assert detect_delimiter(["x;y;z", "1,5;2,25;3", "4;5;6,5"]) == ";"
    assert detect_delimiter(["1,2,3", "4,5,6"]) == ","
    assert detect_delimiter(["1 2 3", "4\t5 6"]) is None
    assert detect_delimiter(["x\ty\tz", "1,5\t2,5\t3", "4\t5\t6,5"]) == "\t"


def test_comma_decimal_not_guessed_when_dots_present(tmp_path):
    # Blank-separated with dots: a stray comma is an error, not a decimal separator.
    path = write(tmp_path, "p.txt", "1.5 2 3\n4 5,25 6\n")
    with pytest.raises(InputError, match=r"line 2: '5,25' in column 2 \(y\) is not a number"):
        read_points([path])


def test_input_formats_constant():
    assert INPUT_FORMATS == ("csv", "vector", "las", "raster")


def test_xyz_extension_and_input_format_override(tmp_path):
    a = write(tmp_path, "p.xyz", "1 2 3\n4 5 6\n7 8 9\n")
    b = write(tmp_path, "p.data", "1 2 3\n4 5 6\n7 8 9\n")
    assert read_points([a]).xyz.shape == (3, 3)
    np.testing.assert_array_equal(read_points([b], input_format="csv").xyz, read_points([a]).xyz)


def test_stdin(tmp_path):
    stream = io.BytesIO(b"x,y,z\n1,2,3\n4,5,6\n")
    pc = read_points(["-"], stdin=stream)
    assert pc.sources == ["-"]
    np.testing.assert_array_equal(pc.xyz, [[1, 2, 3], [4, 5, 6]])


def test_merge_keeps_order_and_sources(tmp_path):
    a = write(tmp_path, "a.csv", "x,y,z\n1,2,3\n4,5,6\n")
    b = write(tmp_path, "b.txt", "7 8 9\n")
    pc = read_points([a, b])
    np.testing.assert_array_equal(pc.xyz, [[1, 2, 3], [4, 5, 6], [7, 8, 9]])
    assert pc.sources == [a, b]
    assert pc.source_of_row.tolist() == [0, 0, 1]


# --- columns ------------------------------------------------------------------------------------


def test_no_z_column_names_file_and_columns(tmp_path):
    # (one unrecognised numeric column would be taken as z: two are ambiguous)
    path = write(tmp_path, "p.csv", "x,y,depth_code,quality\n1,2,3,4\n")
    with pytest.raises(InputError) as err:
        read_points([path])
    msg = str(err.value)
    assert path in msg and "no z column" in msg and "x, y, depth_code, quality" in msg
    assert "--z" in msg


def test_two_columns_without_header(tmp_path):
    path = write(tmp_path, "p.csv", "1,2\n3,4\n")
    with pytest.raises(InputError, match=r"no z column.*2 column"):
        read_points([path])


def test_unknown_named_column(tmp_path):
    path = write(tmp_path, "p.csv", "x,y,z\n1,2,3\n")
    with pytest.raises(InputError, match=r"no column named 'elev' for --z \(columns: x, y, z\)"):
        read_points([path], z="elev")


def test_column_index_out_of_range_and_zero(tmp_path):
    path = write(tmp_path, "p.csv", "x,y,z\n1,2,3\n")
    with pytest.raises(InputError, match=r"--z 7: the file has only 3 columns"):
        read_points([path], z=7)
    with pytest.raises(InputError, match="1-based"):
        read_points([path], x="0")


def test_name_without_header(tmp_path):
    path = write(tmp_path, "p.csv", "1,2,3\n")
    with pytest.raises(InputError, match="no header line"):
        read_points([path], z="elev")


def test_index_columns_select_and_reorder(tmp_path):
    path = write(tmp_path, "p.csv", "9,1,2,3\n9,4,5,6\n")
    pc = read_points([path], x=4, y="3", z=2)
    np.testing.assert_array_equal(pc.xyz, [[3, 2, 1], [6, 5, 4]])


# --- bad rows ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "body, line, fragment",
    [
        ("1,2,3\n4,abc,6\n", 3, "'abc' in column 2 'y' (y) is not a number"),
        ("1,2,3\n4,5,nan\n", 3, "'nan' in column 3 'z' (z) is not a finite number"),
        ("1,2,3\n4,5,inf\n", 3, "'inf' in column 3 'z' (z) is not a finite number"),
        ("1,2,3\n4,5,1e999\n", 3, "is not a finite number"),
        ("1,2,3\n\n# c\n4,5\n", 5, "2 fields where 3 were expected"),
        ("1,2,3\n4,,6\n", 3, "column 2 'y' (y) is empty"),
        ("1,2,3\n4,5,6,7\n", 3, "4 fields where 3 were expected"),
        ("1,2,3\n4,5.5.5,6\n", 3, "'5.5.5'"),
    ],
)
def test_bad_row_error_names_file_line_value(tmp_path, body, line, fragment):
    path = write(tmp_path, "p.csv", "x,y,z\n" + body)
    with pytest.raises(InputError) as err:
        read_points([path])
    msg = str(err.value)
    assert msg.startswith(f"{path}, line {line}: ")
    assert fragment in msg
    assert "--skip-bad-rows" in msg


def test_skip_bad_rows_counts_and_warns(tmp_path):
    path = write(tmp_path, "p.csv", "x,y,z\n1,2,3\n4,abc,6\n7,8,9\n1,2\n10,11,nan\n12,13,14\n")
    pc = read_points([path], skip_bad_rows=True)
    np.testing.assert_array_equal(pc.xyz, [[1, 2, 3], [7, 8, 9], [12, 13, 14]])
    assert pc.n_bad_rows == 3
    skipped = [w for w in pc.warnings if "skipped 3 bad row" in w]
    assert len(skipped) == 1 and "line 3" in skipped[0] and "line 5" in skipped[0]


def test_bad_row_count_in_message(tmp_path):
    path = write(tmp_path, "p.csv", "x,y,z\n1,a,3\n4,b,6\n")
    with pytest.raises(InputError, match=r"line 2: 'a'.*\(and 1 more bad rows\)"):
        read_points([path])


def test_all_rows_bad_with_skip(tmp_path):
    path = write(tmp_path, "p.csv", "x,y,z\n1,a,3\n4,b,6\n")
    with pytest.raises(InputError, match="no valid rows"):
        read_points([path], skip_bad_rows=True)


def test_first_line_with_text_is_data_not_header(tmp_path):
    # A row mixing numbers and text is a bad data row, not a header.
    path = write(tmp_path, "p.csv", "1,abc,3\n4,5,6\n")
    with pytest.raises(InputError, match=r"line 1: 'abc'"):
        read_points([path])


# --- empty, header-only, missing, unknown -----------------------------------------------------


def test_empty_file(tmp_path):
    path = write(tmp_path, "p.csv", "")
    with pytest.raises(InputError, match="the file is empty"):
        read_points([path])
    blank = write(tmp_path, "q.csv", "\n \n")
    with pytest.raises(InputError, match="the file is empty"):
        read_points([blank])


def test_comments_only(tmp_path):
    path = write(tmp_path, "p.csv", "# nothing\n# here\n")
    with pytest.raises(InputError, match="only comments"):
        read_points([path])


def test_header_only(tmp_path):
    path = write(tmp_path, "p.csv", "x,y,z\n")
    with pytest.raises(InputError, match=r"header \(x, y, z\) but no data rows"):
        read_points([path])


def test_binary_as_text(tmp_path):
    with pytest.raises(InputError, match="binary"):
        read_points([str(DATA / "simple.las")], input_format="csv")


def test_missing_file(tmp_path):
    path = str(tmp_path / "nope.csv")
    with pytest.raises(InputError, match=f"{path}: no such file"):
        read_points([path])


def test_directory_is_not_a_file(tmp_path):
    d = tmp_path / "dir.csv"
    d.mkdir()
    with pytest.raises(InputError, match="is a directory"):
        read_points([str(d)])


def test_unknown_extension(tmp_path):
    path = write(tmp_path, "p.foo", "1 2 3\n")
    with pytest.raises(InputError) as err:
        read_points([path])
    assert path in str(err.value) and "--input-format" in str(err.value)


def test_json_is_not_guessed(tmp_path):
    path = write(tmp_path, "pts.json", "[[0, 0], [1, 1]]")
    with pytest.raises(InputError, match=r"cannot tell the format from the extension '\.json'"):
        read_points([path])


def test_unknown_input_format(tmp_path):
    path = write(tmp_path, "p.csv", "1 2 3\n")
    with pytest.raises(InputError, match="unknown input format 'xls'"):
        read_points([path], input_format="xls")


def test_unreadable_file_message(tmp_path, monkeypatch):
    # Runs as root too: the permission check is what reports it, before any reader opens it.
    import os

    path = write(tmp_path, "p.csv", "1 2 3\n")
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if p == path else real_access(p, mode))
    with pytest.raises(InputError, match=r"p\.csv: cannot read the file \(permission denied\)"):
        read_points([path])


def test_unreadable_file(tmp_path):
    import os

    if os.geteuid() == 0:
        pytest.skip("root can read files without permission bits")
    path = write(tmp_path, "p.csv", "1 2 3\n")
    os.chmod(path, 0)
    with pytest.raises(InputError, match="permission denied"):
        read_points([path])


# --- .prj sidecar -------------------------------------------------------------------------------


def test_prj_sidecar_is_read(tmp_path):
    from pyproj import CRS

    from tinbuild.crs import crs_to_esri_wkt

    path = write(tmp_path, "p.csv", "x,y,z\n181072,333611,7.9\n181025,333558,6.9\n")
    (tmp_path / "p.prj").write_text(crs_to_esri_wkt(CRS.from_epsg(28992)))
    pc = read_points([path])
    assert pc.crs is not None and pc.crs.to_epsg() == 28992
    assert not any("no CRS" in w for w in pc.warnings)


def test_broken_prj_needs_crs(tmp_path):
    path = write(tmp_path, "p.csv", "x,y,z\n181072,333611,7.9\n")
    (tmp_path / "p.prj").write_text("GARBAGE")
    with pytest.raises(CRSError, match=r"p\.prj.*--crs"):
        read_points([path])
    pc = read_points([path], crs="EPSG:28992")
    assert pc.crs.to_epsg() == 28992
    assert any("unusable CRS" in w for w in pc.warnings)


# --- errors name the Python parameter (issue 10) ------------------------------------------------


@pytest.mark.parametrize(
    "body, kwargs, param, flag",
    [
        ("x,y,z\n0,0,1\n1,0,abc\n", {}, "skip_bad_rows", "--skip-bad-rows"),
        ("x,y,z\n0,0,1\n1,0,2\n", {"x": 9}, "x", "--x 9"),
        ("x,y,z\n0,0,1\n1,0,2\n", {"y": "north"}, "y", "--y"),
        ("1 2\n3 4\n", {}, "z", "pass --z"),
        ("x,y,z\n0,0,1\n1,0,2\n", {"classes": [2]}, "classes", "--classes"),
        ("x,y,z\n0,0,1\n1,0,2\n", {"classes": [300]}, "classes", "--classes"),
        ("x,y,z\n0,0,1\n1,0,2\n", {"crs": "EPSG:99999999"}, "crs", "--crs"),
        ("x,y,z\n0,0,1\n1,0,2\n", {"to_crs": "EPSG:25832"}, "to_crs", "--to-crs"),
    ],
)
def test_errors_that_name_a_flag_carry_the_parameter(tmp_path, body, kwargs, param, flag):
    path = write(tmp_path, "p.csv", body)
    with pytest.raises((InputError, CRSError)) as err:
        read_points([path], **kwargs)
    assert err.value.param == param
    assert flag in str(err.value)  # the message itself is unchanged


def test_unknown_extension_error_carries_input_format(tmp_path):
    path = write(tmp_path, "p.dat", "x,y,z\n0,0,1\n")
    with pytest.raises(InputError) as err:
        read_points([path])
    assert err.value.param == "input_format" and "--input-format" in str(err.value)


def test_errors_without_a_parameter_have_param_none(tmp_path):
    path = write(tmp_path, "e.csv", "")
    with pytest.raises(InputError) as err:
        read_points([path])
    assert err.value.param is None


def test_lon_lat_columns_in_0_360_warn_as_degrees(tmp_path):
    """Ship soundings use 0..360 longitudes: |x| > 180 escaped the degree warning."""
    path = write(tmp_path, "sea.csv", "lon,lat,depth\n350.5,10,1\n351,10.5,2\n352,11,3\n")
    cloud = read_points([path])
    assert any(
        "look like degrees (there is no CRS and the columns of" in w and "named lon/lat" in w
        for w in cloud.warnings
    )
    # the same numbers under projected-looking names: no degree warning
    plain = write(tmp_path, "plain.csv", "x,y,z\n350.5,10,1\n351,10.5,2\n352,11,3\n")
    assert not any("degrees" in w for w in read_points([plain]).warnings)


def test_the_one_unrecognised_numeric_column_is_z(tmp_path):
    path = write(tmp_path, "p.csv", "easting,northing,depth,name\n0,0,5,a\n1,0,6,b\n0,1,7,c\n")
    cloud = read_points([path])
    assert cloud.xyz[:, 2].tolist() == [5.0, 6.0, 7.0]
    assert cloud.notes == [f"{path}: no z column named; taking the one other numeric column, "
                           "'depth', as z"]  # fmt: skip
    two = write(tmp_path, "two.csv", "x,y,a,b\n0,0,5,1\n1,0,6,2\n0,1,7,3\n")
    with pytest.raises(InputError, match="no z column found in the header"):
        read_points([two])


def test_header_shorter_than_its_rows_is_one_line_error(tmp_path, cli):
    # found by test_fuzz_cli: the rows' third field has no header name, and naming it in the
    # "taking the one other numeric column" note raised IndexError (a traceback)
    path = tmp_path / "short_header.csv"
    path.write_text("x,y\n1,2,3\n4,5,6\n7,8,9\n")
    result = cli.run(str(path), "-o", str(tmp_path / "t.gpkg"), code=1)
    assert result.output.strip().splitlines()[-1] == (
        f"Error: {path}: no z column found in the header (columns: x, y); pass --z NAME or a "
        "1-based column number"
    )
    assert not (tmp_path / "t.gpkg").exists()
