"""Outputs in hostile places: odd names, special files, a writer killed halfway, files cut
short by GDAL without a word."""

import os
import shutil
import signal
import sqlite3
import stat
import subprocess
import sys

import numpy as np
import pyogrio
import pytest
from click.testing import CliRunner

import tinbuild
from tinbuild.cli.main import cli
from tinbuild.errors import OutputError
from tinbuild.io.write import gpkg, vector_out
from tinbuild.io.write.atomic import _TMP_NAME
from tinbuild.io.write.vector_out import write_tin

POINTS = "x,y,z\n180000,330000,1\n180100,330000,2\n180000,330100,3\n180100,330100,4\n"


@pytest.fixture(scope="module")
def tin():
    rng = np.random.default_rng(5)
    return tinbuild.triangulate(rng.random((500, 3)) * [100, 100, 10])


def _listing(folder):
    return sorted(os.listdir(folder))


def _run(folder, args):
    old = os.getcwd()
    os.chdir(folder)
    try:
        return CliRunner().invoke(cli, [str(a) for a in args])
    finally:
        os.chdir(old)


# --------------------------------------------------------------------------------------------
# a newline in the output name


@pytest.mark.parametrize("ext", [".gpkg", ".shp", ".fgb", ".geojson"])
def test_output_name_with_a_newline_is_written(tmp_path, tin, ext):
    """It was "internal error: no table triangles": GDAL drops the newline from the path it
    is given, so the temporary file it wrote was not the one looked for."""
    out = tmp_path / f"a\nb{ext}"
    info = write_tin(out, tin)
    names = [f"a\nb{e}" for e in (".cpg", ".dbf", ".shp", ".shx")] if ext == ".shp" else []
    assert _listing(tmp_path) == sorted(names or [out.name])
    plain = tmp_path / "plain"
    plain.mkdir()
    for name in names or [out.name]:  # GDAL cannot open the name: read a copy
        shutil.copy(tmp_path / name, plain / name.replace("\n", "_"))
    n = pyogrio.read_info(plain / f"a_b{ext}", layer="triangles" if ext == ".gpkg" else 0)
    assert n["features"] == info["features"]["triangles"] == len(tin.triangles)


def test_cli_output_name_with_a_newline(tmp_path):
    (tmp_path / "p.csv").write_text(POINTS)
    result = _run(tmp_path, ["p.csv", "-o", "t\nin.gpkg"])
    assert result.exit_code == 0, result.output
    assert _listing(tmp_path) == ["p.csv", "t\nin.gpkg"]
    con = sqlite3.connect(tmp_path / "t\nin.gpkg")
    assert con.execute("SELECT count(*) FROM triangles").fetchone()[0] == 2
    con.close()


# --------------------------------------------------------------------------------------------
# special files as outputs, through the command


def _char_device(path):
    if os.geteuid() != 0:
        pytest.skip("making a device node needs root")
    try:  # a node like /dev/null (1, 3), our own, under tmp_path
        os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except PermissionError:
        pytest.skip("device nodes cannot be made here (no CAP_MKNOD)")


@pytest.mark.parametrize("kind", ["FIFO (named pipe)", "character device"])
@pytest.mark.parametrize("overwrite", [[], ["--overwrite"]])
def test_cli_never_replaces_a_device_or_fifo(tmp_path, kind, overwrite):
    """`-o /dev/null --overwrite -f GPKG` as root replaced a machine's /dev/null."""
    (tmp_path / "p.csv").write_text(POINTS)
    node = tmp_path / "null"
    if kind == "character device":
        _char_device(node)
    else:
        os.mkfifo(node)
    result = _run(tmp_path, ["p.csv", "-o", "null", "-f", "GPKG", *overwrite])
    assert result.exit_code == 1, result.output
    errors = [line for line in result.stderr.splitlines() if line.startswith("Error: ")]
    assert len(errors) == 1 and "Traceback" not in result.output, result.output
    if overwrite:
        assert f"it is a {kind}, not a regular file" in errors[0]
    else:  # the command's own check comes first; either way the node stays
        assert "exists" in errors[0] or f"it is a {kind}" in errors[0]
    mode = os.lstat(node).st_mode
    assert stat.S_ISCHR(mode) if kind == "character device" else stat.S_ISFIFO(mode)
    assert _listing(tmp_path) == ["null", "p.csv"]


# --------------------------------------------------------------------------------------------
# SIGKILL halfway through a GeoPackage


_KILLED_WRITER = """
import glob, os, sqlite3, sys, time
import numpy as np
import tinbuild
from tinbuild.io.write.vector_out import write_tin
folder = sys.argv[1]
tin = tinbuild.triangulate(np.random.default_rng(2).random((20000, 3)))
def progress(done, total):
    if done == 3:  # the rows are in; GDAL is about to add the hull
        (tmp,) = glob.glob(os.path.join(folder, ".tin.tinbuild-tmp-*.gpkg"))
        con = sqlite3.connect(tmp)
        con.execute("BEGIN IMMEDIATE")
        con.execute("UPDATE gpkg_contents SET description = 'busy'")  # a journal now exists
        print("ready", flush=True)
        time.sleep(60)
write_tin(os.path.join(folder, "tin.gpkg"), tin, progress=progress)
"""


def test_sigkill_during_geopackage_write_leaves_only_our_temporaries(tmp_path, tin):
    """A killed run cannot clean up; what it leaves is named as ours (the SQLite journal
    too), with its host and process, and the next run writing to the folder removes it at once
    (the process is gone)."""
    proc = subprocess.Popen(
        [sys.executable, "-c", _KILLED_WRITER, str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout.readline().strip() == "ready", proc.stderr.read()
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    left = _listing(tmp_path)
    assert len(left) == 2 and any(n.endswith(".gpkg-journal") for n in left), left
    assert all(_TMP_NAME.fullmatch(n) for n in left), left
    assert all(_TMP_NAME.fullmatch(n)["pid"] == str(proc.pid) for n in left), left
    write_tin(tmp_path / "other.gpkg", tin)  # its process is gone: they go
    assert _listing(tmp_path) == ["other.gpkg"]


# --------------------------------------------------------------------------------------------
# files GDAL cut short without saying so


def test_flatgeobuf_cut_short_is_found(tmp_path, tin):
    out = tmp_path / "t.fgb"
    write_tin(out, tin)
    n = len(tin.triangles)
    vector_out._check_flatgeobuf_complete(out, n)
    with pytest.raises(OutputError, match="came out incomplete"):
        vector_out._check_flatgeobuf_complete(out, n + 1)
    size = os.path.getsize(out)
    for cut in (1, 100, size // 2, size - 20):
        part = tmp_path / f"cut{cut}.fgb"
        shutil.copy(out, part)
        os.truncate(part, size - cut)
        with pytest.raises(OutputError, match="came out incomplete"):
            vector_out._check_flatgeobuf_complete(part, n)


def test_geojson_cut_short_is_found(tmp_path, tin):
    out = tmp_path / "t.geojson"
    write_tin(out, tin)
    vector_out._check_geojson_complete(out)
    size = os.path.getsize(out)
    for cut in (1, 3, 1000, size // 2):
        part = tmp_path / f"cut{cut}.geojson"
        shutil.copy(out, part)
        os.truncate(part, size - cut)
        with pytest.raises(OutputError, match="came out incomplete"):
            vector_out._check_geojson_complete(part)


def test_geopackage_incomplete_is_found(tmp_path, tin):
    out = tmp_path / "t.gpkg"
    info = write_tin(out, tin)
    features = info["features"]
    gpkg.check_complete(out, features)
    with pytest.raises(OutputError, match="came out incomplete"):
        gpkg.check_complete(out, dict(features, hull=features["hull"] + 1))
    with pytest.raises(OutputError, match="came out incomplete"):
        gpkg.check_complete(out, dict(features, contours=3))  # a layer that is not there
    cut = tmp_path / "cut.gpkg"
    shutil.copy(out, cut)
    os.truncate(cut, os.path.getsize(cut) - 4096)
    with pytest.raises(OutputError, match="came out incomplete"):
        gpkg.check_complete(cut, features)
    journal = tmp_path / "t.gpkg-journal"
    journal.write_bytes(b"an unfinished transaction")
    with pytest.raises(OutputError, match="came out incomplete"):
        gpkg.check_complete(out, features)
