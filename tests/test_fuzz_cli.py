"""Fuzz the command (issue 11): hypothesis writes hostile but realistic text inputs and draws
option values from the command's real options, runs ``tinbuild`` in-process in a fresh folder
per example and checks what must hold whatever the input:

- the exit code is 0, 1 or 2, and no Python traceback escapes (click's Result holds no exception
  but SystemExit), nor a raw numpy warning ("overflow encountered in ...");
- standard output stays empty (it is for ``--report -`` only);
- on an error, one line "Error: ..." ends standard error (for 2, click's usage block before it is
  fine), and the folder is as it was: no output, no temporary (``.NAME.tinbuild-tmp-*``);
- on success every ``-o`` file exists, no temporary is left, and standard error holds only
  "Warning: ..." lines.

The budget is bounded (``max_examples`` below, tiny inputs, numba's cache warmed once per module):
the whole file runs in well under a minute on two cores; ``TINBUILD_FUZZ_EXAMPLES=2000`` makes a
longer hunt. In CI (``CI=true``) the examples are derandomised, so a run there is reproducible;
locally each run tries new ones.
"""

from __future__ import annotations

import os
import re
import tempfile

import pytest
from hypothesis import HealthCheck, currently_in_test_context, event, given, settings
from hypothesis import strategies as st

from cli_support import run_cli

pytest.importorskip("rasterio")
pytest.importorskip("pyogrio")

FUZZ = settings(
    max_examples=int(os.environ.get("TINBUILD_FUZZ_EXAMPLES", "60")),  # more: a longer hunt
    deadline=None,
    database=None,  # nothing written outside the test's folders
    derandomize=os.environ.get("CI") == "true",
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    print_blob=True,
)

# --- the invariants ---------------------------------------------------------------------------


def _run(folder, args):
    """``tinbuild *args`` in ``folder``: click's Result and its description; no exception but
    SystemExit, exit 0, 1 or 2."""
    result = run_cli(*args, code=None, cwd=folder)
    what = f"tinbuild {' '.join(map(repr, args))}\nexit {result.exit_code}\n{result.output}"
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        import traceback

        raise AssertionError(
            what + "".join(traceback.format_exception(*result.exc_info))
        ) from result.exception
    assert result.exit_code in (0, 1, 2), what
    return result, what


def run_and_check(folder, args, outputs):
    """Run ``tinbuild *args`` in ``folder`` and assert the invariants; return click's Result."""
    before = sorted(os.listdir(folder))
    result, what = _run(folder, args)
    event(f"exit {result.exit_code}")  # (pytest --hypothesis-show-statistics)
    assert "Traceback" not in result.output, what
    assert not re.search(r"(overflow|invalid value|divide by zero) encountered", result.output), (
        "a raw numpy warning reached the user\n" + what
    )
    assert result.stdout == "", what
    after = sorted(os.listdir(folder))
    assert not [name for name in after if "tinbuild-tmp" in name], what
    if result.exit_code == 0:
        for name in outputs:
            assert os.path.isfile(os.path.join(folder, name)), f"{name} missing\n{what}"
        assert all(line.startswith("Warning: ") for line in result.stderr.splitlines()), what
        return result
    lines = result.stderr.rstrip("\n").split("\n")
    errors = [line for line in lines if line.startswith("Error:")]
    assert len(errors) == 1 and lines[-1] == errors[0], what
    assert len(errors[0]) > len("Error: "), what
    if result.exit_code == 1:  # a data error: only warnings before the error line
        assert all(line.startswith("Warning: ") for line in lines[:-1]), what
    assert after == before, f"the folder changed: {before} -> {after}\n{what}"
    return result


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A folder for the examples' folders, after one run that loads every numba kernel."""
    folder = tmp_path_factory.mktemp("fuzz")
    warm = folder / "warm"
    warm.mkdir()
    rows = "".join(f"{x},{y},{(x * 7 + y * 3) % 5}\n" for x in range(4) for y in range(4))
    (warm / "p.csv").write_text("x,y,z\n" + rows)
    args = ["p.csv", "-o", "t.gpkg", "-o", "d.tif", "-o", "m.ply", "--res", "0.5"]
    run_cli(*args, "--max-edge", "auto", "--contours", "1", "--also", "slope", code=0, cwd=warm)
    run_cli("p.csv", "-o", "s.xml", "--tolerance", "0.1", "--duplicates", "mean", code=0, cwd=warm)
    return folder


def fresh(base) -> str:
    return tempfile.mkdtemp(dir=base, prefix="ex-")


# --- (a) text inputs ------------------------------------------------------------------------------

HEADERS = [
    ("x", "y", "z"),
    ("X", "Y", "Z"),
    ("easting", "northing", "elevation"),
    ("lon", "lat", "alt"),
    ("E", "N", "H"),
    ("x", "y"),
    ("x", "y", "z", "intensity"),
    ("a", "b", "c"),
    ("x", "x", "z"),
    ("", "", ""),
    None,  # no header line
]
SEPARATORS = [",", ";", "\t", " ", "  ", ", ", "|"]
EXTREME = ["1e75", "-1e75", "1e15", "1e-300", "5e-324", "2.2250738585072014e-308", "0", "-0",
           "nan", "NaN", "inf", "-inf", "Infinity", "1e400", "-1e400", "1e154", "1e200", "1e308",
           "-1e308", "1.7976931348623157e308"]  # fmt: skip
# Values beyond about 1e154 (products of four overflow) were accepted with raw numpy overflow
# warnings and inf / nan attributes (issue 11): x and y beyond 1e150 are now refused naming the
# limit, and a huge z is computed without overflow (they are in EXTREME since).
GARBAGE = ["", "abc", "1.2.3", "1e", "--1", "+-2", "0x10", "1_000", "١٢", "\x00", "\udcff", "½",
           '"1"', "'2'", "1 e3", ".", "-"]  # fmt: skip

ordinary = st.one_of(
    st.integers(-50, 50).map(str),
    st.floats(-100, 100, allow_nan=False).map(repr),
    st.floats(-100, 100, allow_nan=False).map(lambda v: f"{v:.3f}"),
)
token = st.one_of(ordinary, ordinary, ordinary, st.sampled_from(EXTREME), st.sampled_from(GARBAGE))


@st.composite
def text_files(draw):
    """(file name, bytes): a delimited text file as found in the wild, and sometimes not.

    A third of the files are "clean" (a header the reader knows or none, a common separator, at
    least three rows of numbers, as many as the columns): these mostly build a TIN, so the
    writers are fuzzed too; a third are clean but for one extreme or garbage cell; the others
    mix extreme numbers, garbage, rows of the wrong length and headers that name nothing the
    reader knows.
    """
    mode = draw(st.sampled_from(["clean", "one odd cell", "messy"]))
    clean = mode != "messy"
    header = draw(st.sampled_from(HEADERS[:5] + [None] if clean else HEADERS))
    sep = draw(st.sampled_from(SEPARATORS[:4] if clean else SEPARATORS))
    ncols = len(header) if header else draw(st.integers(2, 4))
    if clean:  # numbers in every cell, as many as the header says
        cells, width, least = ordinary, st.just(ncols), 3
    else:
        cells, width, least = token, st.integers(max(1, ncols - 1), ncols + 1), 0
    row = width.flatmap(lambda k: st.lists(cells, min_size=k, max_size=k))
    rows = draw(st.lists(row, min_size=least, max_size=9))
    if mode == "one odd cell":  # one extreme or garbage value among good numbers
        i, j = draw(st.integers(0, len(rows) - 1)), draw(st.integers(0, ncols - 1))
        rows[i][j] = draw(token)
    decimal_comma = draw(st.booleans()) and sep in (";", "\t", " ")
    lines = [sep.join(header)] if header else []
    for cells_of_row in rows:
        if decimal_comma:
            cells_of_row = [t.replace(".", ",") for t in cells_of_row]
        lines.append(sep.join(cells_of_row) + (sep if draw(st.integers(0, 9)) == 0 else ""))
    for _ in range(draw(st.integers(0, 2))):  # blank lines anywhere
        lines.insert(draw(st.integers(0, len(lines))), draw(st.sampled_from(["", " ", "\t"])))
    newline = draw(st.sampled_from(["\n", "\r\n"]))
    text = newline.join(lines) + (newline if draw(st.booleans()) else "")
    data = text.encode("utf-8", "surrogateescape")  # "\udcff" is the byte 0xff: not UTF-8
    if draw(st.integers(0, 4)) == 0:
        data = b"\xef\xbb\xbf" + data  # a UTF-8 byte order mark
    ext = draw(st.sampled_from([".csv", ".txt", ".xyz", ".pts"]))
    return "points" + ext, data


# what to build from a fuzzed file: DEMs always on a bounded grid (see BOUNDED below)
TEXT_RUNS = [
    ["-o", "t.gpkg"],
    ["-o", "t.shp", "--max-edge", "auto"],
    ["-o", "t.fgb", "--contours", "1"],
    ["-o", "d.tif", "--res", "1", "--bounds", "-50", "-50", "50", "50"],
    ["-o", "s.xml", "-o", "m.ply", "--duplicates", "mean"],
    ["-o", "t.geojson", "--skip-bad-rows", "--tolerance", "0.5"],
    ["-o", "m.2dm", "--duplicates", "error"],
]


@FUZZ
@given(file=text_files(), run=st.sampled_from(TEXT_RUNS))
def test_fuzzed_text_inputs(base, file, run):
    folder = fresh(base)
    name, data = file
    with open(os.path.join(folder, name), "wb") as f:
        f.write(data)
    outputs = [run[i + 1] for i, a in enumerate(run) if a == "-o"]
    run_and_check(folder, [name, *run], outputs)


# --- (b) option values -------------------------------------------------------------------------

POINTS = "x,y,z\n" + "".join(
    f"{x},{y},{z}\n"
    for x, y, z in [
        (0, 0, 1),
        (10, 0, 2),
        (10, 10, 3),
        (0, 10, 2),
        (5, 5, 8),
        (2, 7, 4),
        (8, 3, 5),
        (5, 5, 9),
        (60, 5, 1),
    ]  # fmt: skip
)

NUMBERS = ["1", "2.5", "0.5", "10", "100", "0", "-1", "1e-9", "1e9", "nan", "inf", "-inf", "abc",
           "", "1,5", "1e400", "5e-324"]  # fmt: skip
VECTOR_EXTS = ["gpkg", "shp", "geojson", "fgb"]
RASTER_EXTS = ["tif", "asc"]
OTHER_EXTS = ["xml", "ply", "obj", "2dm", "txt", "dat", ""]
DRIVERS = ["GPKG", "GeoJSON", "ESRI Shapefile", "FlatGeobuf", "GTiff", "AAIGrid", "LandXML",
           "PLY", "OBJ", "2DM", "gtiff", "XYZ", ""]  # fmt: skip
CREATION = ["COMPRESS=LZW", "COMPRESS=DEFLATE", "TILED=YES", "BLOCKXSIZE=7", "FOO=BAR",
            "COMPRESS=NOPE", "NOEQUALS", "=1", "PREDICTOR=2", "compress=zstd"]  # fmt: skip

# BOUNDED: a DEM grid beyond --max-grid-cells (2^32 cells) is refused before the work, but a
# legal grid of a billion cells still takes minutes: to keep the budget, every fuzzed DEM gets a
# --bounds box of at most 200 x 200 and a --res of at least 0.5 (400 x 400 cells at most) -- or
# a value that is refused before the work. (The refusals themselves: tests/test_cli_faults.py.)
BOUNDS = [["0", "0", "10", "10"], ["-100", "-100", "100", "100"], ["5", "5", "5.5", "5.5"],
          ["10", "0", "0", "10"], ["0", "0", "nan", "1"], ["0", "0", "1"],
          ["a", "b", "c", "d"]]  # fmt: skip
DEM_RES = ["0.5", "1", "2.5", "10", "1000", "0", "-1", "nan", "inf", "abc", "1e-300"]


def option(name, values):
    return st.sampled_from(values).map(lambda v: [name, v])


def flags(name):
    return st.just([name])


@st.composite
def command_lines(draw):
    """(arguments after the input, the -o names)."""
    exts = draw(st.lists(st.sampled_from(VECTOR_EXTS + RASTER_EXTS + OTHER_EXTS), min_size=1,
                         max_size=3))  # fmt: skip
    outputs = [f"out{i}.{ext}" if ext else f"out{i}" for i, ext in enumerate(exts)]
    args = [a for o in outputs for a in ("-o", o)]
    if any(ext in RASTER_EXTS for ext in exts) or draw(st.integers(0, 5)) == 0:
        args += [
            "--bounds",
            *draw(st.sampled_from(BOUNDS)),
            "--res",
            draw(st.sampled_from(DEM_RES)),
        ]
    extra = st.one_of(
        option("--tolerance", NUMBERS),
        option("--max-edge", [*NUMBERS, "auto", "AUTO", "Auto "]),
        option("--nodata", [*NUMBERS, "-9999", "255", "NaN"]),
        option("--classes", ["2", "2,9", "256", "-1", "a", "", "2,,3"]),
        option("--co", CREATION),
        option("--duplicates", ["first", "last", "min", "max", "mean", "error", "median", ""]),
        option("--contours", NUMBERS),
        option("--contour-base", NUMBERS),
        option("-f", DRIVERS),
        option("-t", ["float32", "float64", "int16"]),
        flags("--tap"),
        flags("--overwrite"),
        flags("--skip-bad-rows"),
    )
    for more in draw(st.lists(extra, max_size=4)):
        args += more
    return args, outputs


# DEMs only with a bounded grid (BOUNDED above): the driver -f could make any output a DEM
def bounded(line) -> bool:
    args, outputs = line
    return "--bounds" in args or not any(
        a == "-f" and args[i + 1].lower() in ("gtiff", "aaigrid") for i, a in enumerate(args)
    )


@FUZZ
@given(line=command_lines().filter(bounded))
def test_fuzzed_option_values(base, line):
    folder = fresh(base)
    with open(os.path.join(folder, "p.csv"), "w") as f:
        f.write(POINTS)
    args, outputs = line
    run_and_check(folder, ["p.csv", *args], outputs)


@FUZZ
@given(file=text_files(), line=command_lines().filter(bounded))
def test_fuzzed_files_with_fuzzed_options(base, file, line):
    folder = fresh(base)
    name, data = file
    with open(os.path.join(folder, name), "wb") as f:
        f.write(data)
    args, outputs = line
    run_and_check(folder, [name, *args], outputs)


# --- (c) tiles and batches (issue 25) ------------------------------------------------------------

TILE_SIZES = ["10", "25", "7.5", "100", "0", "-5", "nan", "inf", "1e-9", "1e12", "abc", "", "1,5"]
BUFFERS = ["auto", "AUTO", "0", "2", "1e3", "-1", "nan", "inf", "x", ""]
JOBS = ["1", "1", "1", "2", "0", "-1", "a", "1.5"]
PATTERNS = ["dem/{tile}.tif", "tin/{tile}.gpkg", "t_{stem}.shp", "{x}_{y}.tif", "{col}-{row}.fgb",
            "{nope}.tif", "same.tif", "dem/{tile}.asc", "m/{tile}.xml"]  # fmt: skip
MOSAICS = ["m.vrt", "m.tif", "m.txt", "dem/{tile}.tif", "same.tif"]
#: a file among the good ones that is not what its name says
CORRUPT = {"bad.csv": b"x,y,z\n1,2\n3,abc,4\n", "bad.las": b"LASF" + b"\x00" * 300,
           "empty.csv": b"", "bad.xyz": b"\xff\xfe\x00garbage\x00" * 40}  # fmt: skip


def _collection(folder) -> list[str]:
    """Three small CSV files side by side (a 3 x 1 row of 30 m squares, 36 points each), and
    the vector files the options of a batch may name: lines across the files (one leaving the
    data), an area, water (a pond with an island, and a lake leaving the data)."""
    names = []
    for i in range(3):
        rows = "".join(f"{30 * i + x * 5 + (y % 2)},{y * 5 + (x % 3) * 0.5},{(x * 7 + y * 3) % 5}\n"
                       for x in range(6) for y in range(6))  # fmt: skip
        names.append(f"f{i}.csv")
        with open(os.path.join(folder, names[-1]), "w") as f:
            f.write("x,y,z\n" + rows)
    for name, geometries in VECTORS.items():
        features = ",".join('{"type": "Feature", "properties": {"level": 1.5}, "geometry": '
                            f"{g}}}" for g in geometries)  # fmt: skip
        with open(os.path.join(folder, name), "w") as f:
            f.write(f'{{"type": "FeatureCollection", "features": [{features}]}}')
    return names


VECTORS = {
    "lines.geojson": [
        '{"type": "LineString", "coordinates": [[1, 1], [88, 24]]}',
        '{"type": "LineString", "coordinates": [[2, 24], [60, -10]]}',
        '{"type": "LineString", "coordinates": [[40, 2, 3], [41, 20, 3]]}',
    ],
    "area.geojson": [
        '{"type": "Polygon", "coordinates": [[[3, 3], [80, 2], [70, 22], [5, 20], [3, 3]]]}'
    ],
    "water.geojson": [
        '{"type": "Polygon", "coordinates": [[[8, 8], [22, 8], [22, 18], [8, 18], '
        "[8, 8]], [[12, 11], [16, 11], [16, 15], [12, 11]]]}",
        '{"type": "Polygon", "coordinates": [[[50, 10], [99, 10], [99, 40], [50, 40], [50, 10]]]}',
    ],
}


@st.composite
def tiled_lines(draw):
    """(arguments after the inputs, the -o patterns, a corrupt file to add or None)."""
    args = (
        ["--each"]
        if draw(st.integers(0, 3)) == 0
        else ["--tile-size", draw(st.sampled_from(TILE_SIZES))]
    )
    outputs = draw(st.lists(st.sampled_from(PATTERNS), min_size=1, max_size=2, unique=True))
    for o in outputs:
        args += ["-o", o]
    args += ["--res", draw(st.sampled_from(["1", "2.5", "0", "nan", "5"]))]
    extra = st.one_of(
        option("--buffer", BUFFERS),
        option("-j", JOBS),
        option("--mosaic", MOSAICS),
        option("--max-edge", ["auto", "10", "-1"]),
        option("--contours", ["1", "0", "nan"]),
        option("--breaklines", ["lines.geojson", "area.geojson", "missing.geojson"]),
        option("--soft-breaklines", ["lines.geojson"]),
        option("--clip", ["area.geojson", "lines.geojson"]),
        option("--flatten", ["water.geojson", "lines.geojson"]),
        option("--flatten-z", ["level", "nope"]),
        option("--concavity", ["auto", "3", "-2"]),
        option("--tolerance", ["0.1", "-1"]),
        option("--z-tolerance", ["0.5", "-1"]),
        flags("--tap"),
        flags("--skip-existing"),
        flags("--overwrite"),
    )
    for more in draw(st.lists(extra, max_size=3)):
        args += more
    corrupt = draw(st.sampled_from([None, None, *CORRUPT]))
    return args, outputs, corrupt


def check_batch(folder, args):
    """The invariants of a batch: exit 0, 1 or 2, no traceback, nothing on stdout, no
    temporary file or bins folder left, one Error line on a failure; a usage error changes
    nothing; a data error either changes nothing or (some tiles failed: said so) leaves only
    whole outputs."""
    before = {p for p in _all_files(folder)}
    result, what = _run(folder, args)
    if currently_in_test_context():
        event(f"batch exit {result.exit_code}")
    assert "Traceback" not in result.output and result.stdout == "", what
    after = _all_files(folder)
    assert not [p for p in after if "tinbuild-tmp" in p or ".tinbuild-bins-" in p], what
    if result.exit_code == 0:
        return result
    lines = result.stderr.rstrip("\n").split("\n")
    errors = [line for line in lines if line.startswith("Error:")]
    assert len(errors) == 1 and lines[-1] == errors[0] and len(errors[0]) > 8, what
    new = sorted(set(after) - before)
    if result.exit_code == 2 or "tile(s) failed" not in errors[0]:
        assert not new, f"the folder changed: {new}\n{what}"
    for path in new:  # the tiles written whole
        _assert_whole(os.path.join(folder, path), what)
    return result


def _all_files(folder) -> list[str]:
    out = []
    for root, dirs, files in os.walk(folder):
        out += [os.path.relpath(os.path.join(root, n), folder) for n in files + dirs]
    return sorted(out)


def _assert_whole(path, what) -> None:
    if os.path.isdir(path):
        return
    ext = os.path.splitext(path)[1].lower()
    if ext in (".tif", ".gpkg", ".shp", ".fgb", ".vrt"):
        import pyogrio
        import rasterio

        if ext in (".tif", ".vrt"):
            with rasterio.open(path) as src:
                src.read(1)
        else:
            assert pyogrio.read_info(path)["features"] >= 0, what
            if ext == ".shp":
                for side in (".shx", ".dbf"):
                    assert os.path.exists(os.path.splitext(path)[0] + side), f"{path}\n{what}"


BATCH_FUZZ = settings(FUZZ, max_examples=int(os.environ.get("TINBUILD_FUZZ_EXAMPLES", "30")))


@BATCH_FUZZ
@given(line=tiled_lines())
def test_fuzzed_tiles_and_batches(base, line):
    folder = fresh(base)
    inputs = _collection(folder)
    args, _outputs, corrupt = line
    if corrupt is not None:
        with open(os.path.join(folder, corrupt), "wb") as f:
            f.write(CORRUPT[corrupt])
        inputs.insert(1, corrupt)
    check_batch(folder, [*inputs, "-q", *args])


def test_a_tile_size_far_too_small_is_refused_at_once(tmp_path):
    """--tile-size 1e-9 over 90 m cut 10^21 tiles: the planning never ended (found by the fuzz
    above). Now one line, before any work."""
    inputs = _collection(tmp_path)
    r = check_batch(tmp_path, [*inputs, "--tile-size", "1e-9", "-o", "d/{tile}.tif", "--res", "1"])
    assert r.exit_code == 2 and "--tile-size" in r.stderr and "tiles; at most" in r.stderr, r.output


def _no_data_raster(path) -> None:
    """A 4 x 3 GeoTIFF whose every cell is nodata."""
    import numpy as np
    import rasterio
    from affine import Affine

    profile = {"driver": "GTiff", "width": 4, "height": 3, "count": 1, "dtype": "float32",
               "nodata": -9999.0, "transform": Affine(10, 0, 0, 0, -10, 30)}  # fmt: skip
    with rasterio.open(path, "w", **profile) as dst:
        dst.write(np.full((1, 3, 4), -9999.0, dtype=np.float32))


def test_a_raster_with_no_data_among_the_inputs_of_a_batch_is_one_line(tmp_path):
    inputs = _collection(tmp_path)
    _no_data_raster(tmp_path / "empty.tif")
    r = check_batch(tmp_path, [*inputs, "empty.tif", "--tile-size", "30", "-o", "d/{tile}.tif",
                               "--res", "1"])  # fmt: skip
    assert r.exit_code == 1 and "empty.tif: band 1 holds no data" in r.stderr, r.output
    assert not (tmp_path / "d").exists()


def test_polygons_that_are_lines_are_one_line(tmp_path):
    """A --clip file of lines (a road centre line given as the area): one line, nothing written
    (and the same in a batch, which reads it once before any tile)."""
    inputs = _collection(tmp_path)
    (tmp_path / "road.geojson").write_text(
        '{"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {}, '
        '"geometry": {"type": "LineString", "coordinates": [[0, 0], [90, 30]]}}]}'
    )
    r, _ = _run(tmp_path, [inputs[0], "-o", "t.gpkg", "--clip", "road.geojson"])
    assert r.exit_code == 1 and r.stderr.splitlines()[-1] == (
        "Error: clip file road.geojson: feature 0 is a LineString, the clip area must be polygons"
    ), r.output
    r = check_batch(tmp_path, [*inputs, "--tile-size", "30", "-o", "{tile}.gpkg", "--clip",
                               "road.geojson"])  # fmt: skip
    assert r.exit_code == 1 and r.stderr.splitlines()[-1] == (
        "Error: clip file road.geojson: feature 0 is a LineString, the clip area must be polygons"
    ), r.output
    assert sorted(os.listdir(tmp_path)) == sorted([*inputs, *VECTORS, "road.geojson"])


@pytest.mark.parametrize("lines", [["--breaklines", "lines.geojson"], ["--clip", "area.geojson"],
                                   ["--breaklines", "lines.geojson", "-j", "2"]])  # fmt: skip
def test_a_line_files_crs_note_is_said_once_for_a_batch(tmp_path, lines):
    """A line file in another CRS than the points (GeoJSON: WGS 84; the CSVs: none): the note
    was said by two of the batch's passes and by every tile (3 "warnings in 3 tiles" for 3
    tiles). Now once, as a single run says it, and no tile counts it."""
    inputs = _collection(tmp_path)
    os.mkdir(tmp_path / "d")
    r = check_batch(tmp_path, [*inputs, "--tile-size", "30", "-o", "d/{tile}.tif", "--res", "1",
                               *lines])  # fmt: skip
    assert r.exit_code == 0, r.output
    notes = [line for line in r.stderr.splitlines() if "and the points in no CRS" in line]
    assert len(notes) == 1, r.stderr
    assert "warning(s) in" not in r.stderr, r.stderr
    single, _ = _run(tmp_path, [inputs[0], "-o", "one.tif", "--res", "1", *lines[:2]])
    assert [line for line in single.stderr.splitlines() if "and the points in no CRS" in line] \
        == notes  # fmt: skip
