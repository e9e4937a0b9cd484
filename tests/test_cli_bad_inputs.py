"""Each bad input gives its own one-line message and exit code, and leaves the folder unchanged."""

import json
import os
import random
import signal
import struct
import subprocess
import sys
import time

import pytest

from cli_support import run_cli

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLE = os.path.join(REPO, "sample_data")
EXE = os.path.join(os.path.dirname(sys.executable), "tinbuild")

WGS84_PRJ = (
    'GEOGCS["GCS_WGS_1984",DATUM["D_WGS_1984",SPHEROID["WGS_1984",6378137.0,298.257223563]],'
    'PRIMEM["Greenwich",0.0],UNIT["Degree",0.0174532925199433]]'
)


def fail(folder, args, code=1):
    """Run in ``folder``; check exit code, one ``Error:`` line, nothing created or changed."""
    before = {name: (folder / name).read_bytes() for name in os.listdir(folder)}
    result = run_cli(*args, code=code, cwd=folder, stdout="")
    errors = [line for line in result.stderr.splitlines() if line.startswith("Error: ")]
    assert len(errors) == 1, result.stderr
    assert "Traceback" not in result.output
    after = {name: (folder / name).read_bytes() for name in os.listdir(folder)}
    assert after == before, "the folder changed"
    return errors[0]


def csv(folder, name, text):
    (folder / name).write_text(text)
    return name


def test_empty_file(tmp_path):
    msg = fail(tmp_path, [csv(tmp_path, "e.csv", ""), "-o", "t.gpkg"])
    assert msg == "Error: e.csv: the file is empty"


def test_header_only(tmp_path):
    msg = fail(tmp_path, [csv(tmp_path, "h.csv", "x,y,z\n"), "-o", "t.gpkg"])
    assert "e.csv" not in msg and "h.csv" in msg and "no data rows" in msg


def test_text_in_a_number_column(tmp_path):
    name = csv(tmp_path, "t.csv", "x,y,z\n0,0,1\n1,0,abc\n0,1,2\n")
    msg = fail(tmp_path, [name, "-o", "t.gpkg"])
    assert "t.csv, line 3" in msg and "'abc'" in msg and "--skip-bad-rows" in msg


def test_text_in_a_number_column_skipped_is_counted(tmp_path, cli):
    name = csv(tmp_path, "t.csv", "x,y,z\n0,0,1\n1,0,abc\n0,1,2\n1,1,5\n")
    result = cli.run(tmp_path / name, "--skip-bad-rows", "-o", tmp_path / "t.gpkg")
    assert "skipped 1 bad row" in result.stderr
    assert os.path.exists(tmp_path / "t.gpkg")


def test_nan(tmp_path):
    name = csv(tmp_path, "n.csv", "x,y,z\n0,0,1\n1,0,nan\n0,1,2\n")
    msg = fail(tmp_path, [name, "-o", "t.gpkg"])
    assert "n.csv, line 3" in msg and "not a finite number" in msg


def test_fewer_than_three_points(tmp_path):
    msg = fail(tmp_path, [csv(tmp_path, "two.csv", "x,y,z\n0,0,1\n1,0,2\n"), "-o", "t.gpkg"])
    assert "2 point(s)" in msg and "at least 3" in msg


def test_fewer_than_three_distinct_points(tmp_path):
    name = csv(tmp_path, "d.csv", "x,y,z\n0,0,1\n1,0,2\n0,0,3\n1,0,4\n")
    msg = fail(tmp_path, [name, "-o", "t.gpkg"])
    assert "at least 3 distinct points" in msg


def test_all_collinear(tmp_path):
    name = csv(tmp_path, "c.csv", "x,y,z\n0,0,1\n1,1,2\n2,2,3\n3,3,3\n")
    msg = fail(tmp_path, [name, "-o", "t.gpkg"])
    assert "collinear" in msg


def test_duplicates_error_rule(tmp_path):
    name = csv(tmp_path, "d.csv", "x,y,z\n0,0,1\n1,0,2\n0,1,3\n0,0,4\n")
    msg = fail(tmp_path, [name, "-o", "t.gpkg", "--duplicates", "error"])
    assert "input rows 0 and 3" in msg


def test_unknown_input_extension(tmp_path):
    name = csv(tmp_path, "p.dat", "x,y,z\n0,0,1\n1,0,2\n0,1,3\n")
    msg = fail(tmp_path, [name, "-o", "t.gpkg"])
    assert "'.dat'" in msg and "--input-format" in msg


def test_unknown_x_column(tmp_path):
    name = csv(tmp_path, "p.csv", "x,y,z\n0,0,1\n1,0,2\n0,1,3\n")
    msg = fail(tmp_path, [name, "--x", "east", "-o", "t.gpkg"])
    assert msg == "Error: p.csv: no column named 'east' for --x (columns: x, y, z)"


def test_conflicting_crs_between_inputs(tmp_path):
    csv(tmp_path, "a.csv", "x,y,z\n0,0,1\n1,0,2\n0,1,3\n")
    csv(tmp_path, "b.csv", "x,y,z\n5,5,1\n6,5,2\n5,6,3\n")
    (tmp_path / "a.prj").write_bytes(open(os.path.join(SAMPLE, "meuse.prj"), "rb").read())
    (tmp_path / "b.prj").write_text(WGS84_PRJ)
    msg = fail(tmp_path, ["a.csv", "b.csv", "-o", "t.gpkg"])
    assert "different CRSs" in msg and "EPSG:28992" in msg and "EPSG:4326" in msg


def test_crs_option_that_disagrees_with_the_file_warns(tmp_path, cli):
    pts = "x,y,z\n180000,330000,1\n180100,330000,2\n180000,330100,3\n"
    csv(tmp_path, "a.csv", pts)
    (tmp_path / "a.prj").write_bytes(open(os.path.join(SAMPLE, "meuse.prj"), "rb").read())
    result = cli.run(tmp_path / "a.csv", "--crs", "EPSG:25831", "-o", tmp_path / "t.gpkg")
    assert "overrides the file's CRS" in result.stderr


@pytest.fixture
def broken_crs_las(tmp_path):
    laspy = pytest.importorskip("laspy")
    from laspy.vlrs.known import WktCoordinateSystemVlr

    las = laspy.read(os.path.join(SAMPLE, "simple.las"))
    las.header.vlrs.append(WktCoordinateSystemVlr("PROJCS[garbage, not WKT at all"))
    las.write(str(tmp_path / "broken.las"))
    return tmp_path / "broken.las"


def test_las_with_broken_crs(tmp_path, broken_crs_las):
    msg = fail(tmp_path, [broken_crs_las.name, "-o", "t.gpkg"])
    assert "broken.las" in msg and "WKT CRS cannot be parsed" in msg and "--crs" in msg


def test_las_with_broken_crs_and_crs_option(tmp_path, broken_crs_las, cli):
    result = cli.run(broken_crs_las, "--crs", "EPSG:2994", "-o", tmp_path / "t.fgb", "-q")
    assert result.stderr == "", "-q hides warnings"
    result = cli.run(broken_crs_las, "--crs", "EPSG:2994", "-o", tmp_path / "u.fgb")
    assert "ignoring its unusable CRS" in result.stderr


def test_classes_without_las(tmp_path):
    name = csv(tmp_path, "p.csv", "x,y,z\n0,0,1\n1,0,2\n0,1,3\n")
    msg = fail(tmp_path, [name, "--classes", "2", "-o", "t.gpkg"])
    assert "--classes" in msg


@pytest.mark.parametrize("option", ["--max-edge", "--concavity"])
def test_nothing_left_after_trimming(tmp_path, option):
    name = csv(tmp_path, "p.csv", "x,y,z\n0,0,1\n10,0,2\n0,10,3\n10,10,4\n")
    msg = fail(tmp_path, [name, option, "1", "-o", "t.gpkg"])
    assert f"no triangle is left after {option}" in msg


def test_like_is_not_a_raster(tmp_path):
    name = csv(tmp_path, "p.csv", "x,y,z\n0,0,1\n10,0,2\n0,10,3\n10,10,4\n")
    msg = fail(tmp_path, [name, "--like", name, "-o", "d.tif"])
    assert "p.csv" in msg


def test_like_with_res_is_a_usage_error(tmp_path):
    name = csv(tmp_path, "p.csv", "x,y,z\n0,0,1\n10,0,2\n0,10,3\n10,10,4\n")
    msg = fail(tmp_path, [name, "--like", name, "--res", "1", "-o", "d.tif"], code=2)
    assert "--like" in msg and "--res" in msg


def test_bad_creation_option_value(tmp_path):
    name = csv(tmp_path, "p.csv", "x,y,z\n0,0,1\n10,0,2\n0,10,3\n10,10,4\n")
    msg = fail(tmp_path, [name, "--res", "1", "--co", "COMPRESS=NOPE", "-o", "d.tif"])
    assert "COMPRESS" in msg or "NOPE" in msg


def test_existing_output_untouched_when_the_run_fails_later(tmp_path):
    """With --overwrite an existing output survives a run that fails on its data."""
    (tmp_path / "t.gpkg").write_bytes(b"old result")
    name = csv(tmp_path, "c.csv", "x,y,z\n0,0,1\n1,1,2\n2,2,3\n")
    fail(tmp_path, [name, "-o", "t.gpkg", "--overwrite"])
    assert (tmp_path / "t.gpkg").read_bytes() == b"old result"


@pytest.mark.parametrize(
    "signum, code, word", [(signal.SIGINT, 130, "Interrupted"), (signal.SIGTERM, 143, "Terminated")]
)
def test_ctrl_c_leaves_nothing_and_exits_130(tmp_path, signum, code, word):
    """A real SIGINT (or SIGTERM) to a running subprocess: exit 130 (143), nothing left."""
    if not os.path.exists(EXE):
        pytest.skip("console script not installed")
    # Enough points that the run lasts a while (reading + triangulating + writing): 400,000
    # were written in under 2 s on a quiet machine, so the signal came after the commit
    import numpy as np

    rng = np.random.default_rng(3)
    xyz = rng.uniform(0, 1000, (1_200_000, 3))
    np.savetxt(tmp_path / "big.csv", xyz, fmt="%.4f", delimiter=",", header="x,y,z", comments="")
    before = sorted(os.listdir(tmp_path))
    proc = subprocess.Popen(
        [EXE, "big.csv", "-o", "big.shp", "--crs", "EPSG:32631", "--report", "r.json"],
        cwd=tmp_path,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(2.0)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.skip("the run finished before the interrupt")
    assert proc.returncode == code, err
    assert "Traceback" not in err
    if f"{word}: stopped after writing" in err:
        # the signal came after the outputs were committed (a fast machine): they are whole,
        # what the message names, and nothing else (no temporary) is left
        import pyogrio

        added = sorted(set(os.listdir(tmp_path)) - set(before))
        assert "big.shp, r.json" in err, err
        assert {"big.shp", "big.shx", "big.dbf", "r.json"} <= set(added), added
        assert all(n.startswith("big.") or n == "r.json" for n in added), added
        report = json.loads((tmp_path / "r.json").read_text())
        features = pyogrio.read_info(tmp_path / "big.shp")["features"]
        assert features == report["counts"]["triangles_written"] > 0
        return
    assert f"{word}: nothing written." in err
    assert sorted(os.listdir(tmp_path)) == before


def test_ctrl_c_while_writing_removes_the_temporary_files(tmp_path, monkeypatch, cli):
    """SIGINT arrives while the shapefile writer has half-written its temporary files."""
    from tinbuild.io.write import shapefile

    real = shapefile.write_triangle_shapefile

    def interrupted(paths, *args, **kwargs):
        real(paths, *args, **kwargs)  # temporary files complete on disk
        assert any(os.path.exists(p) for p in paths.values())
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C now
        # (the handler runs in the main thread, which the run's thread must let have the GIL:
        # without this pause a loaded machine could reach the commit first)
        time.sleep(0.2)

    monkeypatch.setattr(shapefile, "write_triangle_shapefile", interrupted)
    name = csv(tmp_path, "p.csv", "x,y,z\n0,0,1\n10,0,2\n0,10,3\n10,10,4\n")
    (tmp_path / "r.json").write_text("old report")
    before = sorted(os.listdir(tmp_path))
    result = cli.run(
        *[tmp_path / name, "-o", tmp_path / "t.shp", "--report", tmp_path / "r.json"],
        *["--overwrite"],
        code=130,
    )
    assert "Interrupted: nothing written." in result.stderr
    assert sorted(os.listdir(tmp_path)) == before
    assert (tmp_path / "r.json").read_text() == "old report"


POINTS = "x,y,z\n180000,330000,1\n180100,330000,2\n180000,330100,3\n180100,330100,4\n"


def test_output_appearing_during_the_run_is_not_clobbered(tmp_path, monkeypatch, cli):
    """The existence check runs again at write time (another process may have written it)."""
    import tinbuild.tin

    real = tinbuild.tin.triangulate

    def and_meanwhile(*args, **kwargs):
        tin = real(*args, **kwargs)
        (tmp_path / "t.gpkg").write_bytes(b"written by someone else")
        return tin

    monkeypatch.setattr(tinbuild.tin, "triangulate", and_meanwhile)
    name = csv(tmp_path, "p.csv", POINTS)
    result = cli.run(tmp_path / name, "-o", tmp_path / "t.gpkg", code=1)
    assert "exists" in result.stderr and "--overwrite" in result.stderr
    assert (tmp_path / "t.gpkg").read_bytes() == b"written by someone else"
    assert sorted(os.listdir(tmp_path)) == ["p.csv", "t.gpkg"]


def test_verify_failure_exits_1_and_writes_nothing(tmp_path, monkeypatch):
    import tinbuild.tin
    from tinbuild.errors import VerificationError

    def broken(self):
        raise VerificationError("verification failed: edge 3 is illegal: not Delaunay")

    monkeypatch.setattr(tinbuild.tin.Tin, "verify", broken)
    name = csv(tmp_path, "p.csv", POINTS)
    msg = fail(tmp_path, [name, "--verify", "-o", "t.gpkg", "--report", "r.json"])
    assert msg == "Error: verification failed: edge 3 is illegal: not Delaunay"


def test_bad_creation_option_leaves_no_vector_output_of_the_same_run(tmp_path):
    name = csv(tmp_path, "p.csv", POINTS)
    msg = fail(tmp_path, [name, "-o", "t.gpkg", "-o", "d.tif", "-r", "10", "--co", "COMPRESS=NOPE"])
    assert "already written" not in msg


def test_out_of_memory_is_one_line(tmp_path, monkeypatch):
    import tinbuild.tin

    def no_memory(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr(tinbuild.tin, "triangulate", no_memory)
    name = csv(tmp_path, "p.csv", POINTS)
    msg = fail(tmp_path, [name, "-o", "t.gpkg"])
    assert msg.startswith("Error: out of memory")


# --- hostile inputs on the read side (issue 11) -----------------------------------------------

DATA = os.path.join(REPO, "tests", "data")


def derived(folder, source, name, edit):
    """A copy of the real file ``source`` (tests/data) in ``folder``, changed by ``edit``
    (a function of a bytearray that changes it in place or returns new bytes)."""
    with open(os.path.join(DATA, source), "rb") as fh:
        data = bytearray(fh.read())
    data = edit(data) or data
    (folder / name).write_bytes(bytes(data))
    return name


def put(fmt, at, value):
    def edit(data):
        struct.pack_into(fmt, data, at, value)

    return edit


def evlrs_at(offset):
    """LAS 1.4: three extended VLRs at ``offset`` (start u64 at byte 235, count u32 at 243)."""

    def edit(data):
        struct.pack_into("<QI", data, 235, offset, 3)

    return edit


@pytest.mark.parametrize(
    "source, cut, reason",
    [
        ("autzen_trim.laz", 2_144, "the header puts the compressed points at byte 2,144, but "),
        ("autzen_trim.laz", 10_000, "its chunk table should be at byte 603,333, but "),
        ("autzen_trim.laz", 300_000, "its chunk table should be at byte 603,333, but "),
        ("ahn_small.laz", 10_000, "its chunk table should be at byte 226,799, but "),
        ("ahn_small.laz", 226_812, "its chunk table cannot be read (IoError: failed to fill "),
    ],
)
def test_truncated_laz_is_one_line_error(tmp_path, source, cut, reason):
    # was: lazrs.LazrsError: IoError: failed to fill whole buffer (a traceback)
    name = derived(tmp_path, source, "cut.laz", lambda d: d[:cut])
    msg = fail(tmp_path, [name, "-o", "t.gpkg"])
    assert msg.startswith("Error: cut.laz: truncated or damaged LAZ file: " + reason)
    if reason.endswith("but "):
        assert msg.endswith(f"the file has {cut:,} bytes")


def test_laz_with_a_damaged_chunk_is_one_line_error(tmp_path):
    def damage(data):
        data[50_000:50_064] = bytes(64)  # inside the first of autzen's three chunks

    name = derived(tmp_path, "autzen_trim.laz", "bad.laz", damage)
    msg = fail(tmp_path, [name, "-o", "t.gpkg"])
    assert msg == (
        "Error: bad.laz: truncated or damaged LAZ file: the header declares 110,000 points but "
        "the compressed data cannot be read (IoError: failed to fill whole buffer)"
    )


def test_laz_whose_chunk_table_moved_is_refused_before_lazrs_aborts(tmp_path):
    # 3,000 bytes inserted in the points: the chunk table offset then points into the data, and
    # lazrs tried to allocate 39 GB for the "chunks" it read there and aborted the process
    name = derived(
        tmp_path, "ahn_small.laz", "bad.laz", lambda d: d[:150_000] + bytes(3000) + d[150_000:]
    )
    msg = fail(tmp_path, [name, "-o", "t.gpkg"])
    assert msg.startswith("Error: bad.laz: truncated or damaged LAZ file: its chunk table ")


def test_laz_header_declaring_more_points_than_its_chunk_table(tmp_path):
    # LAS 1.4: the 64-bit point count at byte 247; was an "out of memory"
    name = derived(tmp_path, "ahn_small.laz", "many.laz", put("<Q", 247, 2**40))
    msg = fail(tmp_path, [name, "-o", "t.gpkg"])
    assert msg == (
        "Error: many.laz: truncated or damaged LAZ file: the header declares "
        "1,099,511,627,776 points but its chunk table 50,000 (in 1 chunks)"
    )


@pytest.mark.parametrize(
    "cut, there", [(227 + 500 * 34, 500), (227 + 500 * 34 + 7, 500)], ids=["record", "mid"]
)
def test_truncated_las_fails_naming_both_counts(tmp_path, cut, there):
    # cut at a record boundary: was read silently (500 of 1,065 points)
    name = derived(tmp_path, "simple.las", "cut.las", lambda d: d[:cut])
    msg = fail(tmp_path, [name, "-o", "t.gpkg"])
    assert msg == (
        f"Error: cut.las: truncated LAS file: the header declares 1,065 points but the file "
        f"holds {there}; use --skip-bad-rows to read the {there} that are there"
    )


def test_truncated_las_with_skip_bad_rows_reads_what_is_there(tmp_path, cli):
    name = derived(tmp_path, "simple.las", "cut.las", lambda d: d[: 227 + 500 * 34])
    result = cli.run(
        tmp_path / name,
        "--skip-bad-rows",
        "--report",
        tmp_path / "r.json",
        "-o",
        tmp_path / "t.gpkg",
    )
    assert (
        "Warning: " + str(tmp_path / name) + ": truncated LAS file: the header declares 1,065 "
        "points but the file holds 500; read those 500"
    ) in result.stderr.splitlines()
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["counts"]["input_rows"] == 500


def test_las_header_declaring_more_points_than_the_file_holds(tmp_path):
    name = derived(tmp_path, "simple.las", "more.las", put("<I", 107, 1_165))
    msg = fail(tmp_path, [name, "-o", "t.gpkg"])
    assert "the header declares 1,165 points but the file holds 1,065" in msg


@pytest.mark.parametrize(
    "source, edit, fragment",
    [
        # 4,294,967,295 VLRs: was 11 GB of memory and more than 130 s before being killed
        ("simple.las", put("<I", 100, 0xFFFFFFFF), "the header declares 4,294,967,295 VLRs"),
        ("simple.las", put("<I", 100, 1_000), "the header declares 1,000 VLRs"),  # was silent
        ("simple.las", put("<I", 96, 0xFFFFFF00), "puts the point data at byte 4,294,967,040"),
        ("simple.las", put("<H", 94, 60_000), "declares a header of 60,000 bytes"),
        ("ahn_small.laz", evlrs_at(2**62), "puts the extended VLRs at byte"),
    ],
    ids=["vlr-count", "vlr-count-small", "point-offset", "header-size", "evlr-offset"],
)
def test_las_header_sizes_beyond_the_file_are_refused_at_once(tmp_path, source, edit, fragment):
    name = derived(tmp_path, source, "bad" + os.path.splitext(source)[1], edit)
    t0 = time.perf_counter()
    msg = fail(tmp_path, [name, "-o", "t.gpkg"])
    assert time.perf_counter() - t0 < 30
    assert msg.startswith(f"Error: {name}: truncated or damaged LA")
    assert fragment in msg and "but the file has" in msg


@pytest.mark.parametrize(
    "at, value, fragment",
    [
        (131, 1e305, "1,065 points have coordinates out of range (the first: inf, "),
        (155, 1.5e308, "1,065 points have coordinates out of range (the first: 1.5e+308, "),
    ],
    ids=["x-scale", "x-offset"],
)
def test_las_scale_or_offset_that_overflows_names_the_limit(tmp_path, at, value, fragment):
    # was: numpy's "overflow encountered" warning and infinite coordinates written
    name = derived(tmp_path, "simple.las", "big.las", put("<d", at, value))
    msg = fail(tmp_path, [name, "-o", "t.gpkg"])
    assert fragment in msg and "x and y must lie within +-1e+307, z must be finite" in msg


def test_las_scale_that_is_nan_is_refused(tmp_path):
    name = derived(tmp_path, "simple.las", "nan.las", put("<d", 139, float("nan")))
    msg = fail(tmp_path, [name, "-o", "t.gpkg"])
    assert msg == (
        "Error: nan.las: the LAS header's scale/offset holds nan: the coordinates cannot be "
        "computed"
    )


def garbage(n=20_000, seed=3):
    return bytes(random.Random(seed).randrange(256) for _ in range(n))


def test_binary_file_read_as_vector_is_one_line_error(tmp_path):
    # GDAL's CSV driver opens any .csv; fiona then fails to decode the "field names" of the
    # first line: was a UnicodeDecodeError traceback
    (tmp_path / "garbage.csv").write_bytes((bytes(range(128, 256)) + b"\n") * 100)
    msg = fail(tmp_path, ["garbage.csv", "--input-format", "vector", "-o", "t.gpkg"])
    assert msg == (
        "Error: cannot read garbage.csv as vector points: its text is not UTF-8 (a binary "
        "file, or another encoding)"
    )


@pytest.mark.parametrize("name", ["garbage.geojson", "garbage.gpkg", "garbage.bin"])
def test_binary_file_named_as_vector_is_one_line_error(tmp_path, name):
    (tmp_path / name).write_bytes(garbage())
    extra = ["--input-format", "vector"] if name.endswith(".bin") else []
    msg = fail(tmp_path, [name, *extra, "-o", "t.gpkg"])
    assert msg.startswith(f"Error: {name}: not a readable vector file (")


def test_single_line_csv_is_refused_at_once(tmp_path):
    # a 100 MB file without a line break took 88 s to be rejected; the limit is 1 MiB
    (tmp_path / "one.csv").write_text(",".join(["1.5"] * 800_000))  # 3.2 MB
    t0 = time.perf_counter()
    msg = fail(tmp_path, ["one.csv", "-o", "t.gpkg"])
    assert time.perf_counter() - t0 < 30
    assert msg == (
        "Error: one.csv, line 1: more than 1,048,576 bytes (1 MiB) without a line break: not "
        "delimited point text"
    )


def test_overlong_line_after_the_header_is_refused(tmp_path):
    text = "x,y,z\n0,0,1\n1,0,2\n" + "7" * 1_200_000 + "\n0,1,3\n"
    msg = fail(tmp_path, [csv(tmp_path, "p.csv", text), "-o", "t.gpkg"])
    assert msg.startswith("Error: p.csv, line 4: more than 1,048,576 bytes (1 MiB)")


def test_coordinates_near_1e308_are_refused_naming_the_limit(tmp_path):
    # were accepted with numpy's overflow warnings and written as infinite values
    text = "x,y,z\n0,0,1\n1.7e308,0,2\n0,1e308,3\n-1.7e308,-1e308,4\n1,1,5\n"
    msg = fail(tmp_path, [csv(tmp_path, "big.csv", text), "-o", "t.gpkg"])
    assert msg == (
        "Error: big.csv, line 3: 1.7e+308 in column 1 'x' (x) lies beyond +-1e+307 "
        "(differences of such coordinates overflow) (and 2 more bad rows); use "
        "--skip-bad-rows to skip such rows"
    )


def test_coordinates_near_1e308_skipped_with_skip_bad_rows(tmp_path, cli):
    text = "x,y,z\n0,0,1\n1.7e308,0,2\n2,0,2\n0,1,3\n1,1,5\n"
    csv(tmp_path, "big.csv", text)
    result = cli.run(tmp_path / "big.csv", "--skip-bad-rows", "-o", tmp_path / "t.gpkg")
    assert "skipped 1 bad row(s): line 3: 1.7e+308 in column 1 'x' (x) lies beyond" in result.stderr
    assert "overflow encountered" not in result.stderr
    assert (tmp_path / "t.gpkg").exists()


@pytest.mark.parametrize("token", ["inf", "-inf", "nan", "1e999"])
def test_non_finite_coordinates_stay_a_clean_error(tmp_path, token):
    text = f"x,y,z\n0,0,1\n{token},0,2\n0,1,3\n1,1,4\n"
    msg = fail(tmp_path, [csv(tmp_path, "n.csv", text), "-o", "t.gpkg"])
    assert msg.startswith("Error: n.csv, line 3: ") and "is not a finite number" in msg


def test_long_bad_token_is_shortened_in_the_message(tmp_path):
    text = "x,y,z\n0,0,1\n1,0," + "a" * 5000 + "\n0,1,3\n"
    msg = fail(tmp_path, [csv(tmp_path, "t.csv", text), "-o", "t.gpkg"])
    assert "'" + "a" * 37 + "...' in column 3 'z' (z) is not a number" in msg
    assert len(msg) < 200
