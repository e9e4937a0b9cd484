"""What the command says about bad breakline files: one line, exit 1, nothing written.
(What breaklines build: test_run_breaklines.py.)"""

import os

import fiona
import pytest
import shapely

from cli_support import run_cli
from scenes import RIDGE_CRS as CRS
from scenes import make_ridge, write_lines
from tinbuild.errors import InputError
from tinbuild.io.read.lines_in import read_lines


def fail(folder, args, code=1):
    before = sorted(os.listdir(folder))
    result = run_cli(*args, code=code)
    errors = [line for line in result.stderr.splitlines() if line.startswith("Error: ")]
    assert len(errors) == 1, result.stderr
    assert "Traceback" not in result.output
    assert sorted(os.listdir(folder)) == before, "the folder changed"
    return errors[0]


@pytest.fixture
def ridge_data(tmp_path):
    return make_ridge(tmp_path)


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


def test_duplicate_points_with_breaklines_is_one_error_line(ridge_data):
    """duplicates error with breaklines (what it builds: test_run_breaklines.py): exit 1, one
    line naming the two input rows."""
    d = ridge_data
    with open(d / "pts.csv") as f:
        first = f.read().splitlines()[1]
    with open(d / "pts.csv", "a") as f:
        f.write(first + "\n")
    write_lines(d / "one.gpkg", [[(60.0, 60.0, 1.0), (70.0, 20.0, 2.0)]])
    args = [d / "pts.csv", "-o", d / "no.gpkg", "--duplicates", "error"]
    msg = fail(d, [*args, "--breaklines", d / "one.gpkg"])
    assert msg.startswith("Error: ") and "input rows 0 and 1504 have the same x, y" in msg


def test_breakline_file_without_geometries_says_so(ridge_data):
    """A CSV of points given as breaklines has features but no geometry: not 'empty'."""
    d = ridge_data
    msg = fail(d, [d / "pts.csv", "-o", d / "t.gpkg", "--crs", CRS, "--breaklines", d / "pts.csv"])
    assert "none of its 1504 features has a geometry" in msg
