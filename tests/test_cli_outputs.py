"""The command's side of the outputs: nothing on standard output, standard input, the report on
standard output, warning lines, progress bars on a terminal, the real console script.
(What the outputs hold: test_run_outputs.py, through run(Job).)"""

import importlib.util
import json
import os
import subprocess
import sys

import pytest

from scenes import PLANE_CRS as CRS
from scenes import REPO, X0, Y0, make_plane

fiona = pytest.importorskip("fiona")
rasterio = pytest.importorskip("rasterio")

EXE = os.path.join(os.path.dirname(sys.executable), "tinbuild")


@pytest.fixture(scope="module")
def plane(tmp_path_factory):
    return make_plane(tmp_path_factory.mktemp("plane"))


NO_MATPLOTLIB = importlib.util.find_spec("matplotlib") is None
BOUNDS = [str(v) for v in (X0, Y0, X0 + 100.0, Y0 + 100.0)]


@pytest.mark.parametrize(
    "outputs, options",
    [
        (["tin.shp"], []),
        (["tin.gpkg"], []),
        (["tin.fgb"], []),
        (["tin.geojson"], []),
        (["dem.tif"], ["--res", "2", "-t", "float64", "--bounds", *BOUNDS]),
        (["dem.asc"], ["--res", "5", "--nodata", "-1"]),
        (
            ["l.gpkg", "l.tif"],
            ["--res", "1", "--concavity", "auto", "--report", "l.json", "--verify"],
        ),
        pytest.param(
            ["d.tif"],
            ["-r", "2", "--preview", "q.png", "--report", "r.json"],
            marks=pytest.mark.skipif(NO_MATPLOTLIB, reason="matplotlib not installed"),
        ),
    ],
)
def test_nothing_on_stdout_and_every_output_written(plane, tmp_path, outputs, options, cli):
    """Standard output stays empty (it is for --report - only); the files are all there."""
    args = [plane["csv"], "--crs", CRS, *[a for o in outputs for a in ("-o", o)], *options]
    result = cli.run(*args, cwd=tmp_path, stdout="")
    assert "Error" not in result.stderr
    for name in [*outputs, *[options[i + 1] for i, a in enumerate(options) if a in (
            "--report", "--preview")]]:  # fmt: skip
        assert (tmp_path / name).is_file(), name
    assert not [f for f in os.listdir(tmp_path) if "tinbuild-tmp" in f]


def test_stdin(plane, tmp_path, cli):
    data = open(plane["csv"], "rb").read()
    cli.run("-", "-o", tmp_path / "s.fgb", "--crs", CRS, input=data)
    with fiona.open(tmp_path / "s.fgb") as src:
        assert len(src) == plane["n_triangles"]


def test_readme_main_job_from_repository_root(tmp_path):
    """`tinbuild sample_data/meuse.csv -o meuse.gpkg` as the README runs it (real subprocess)."""
    if not os.path.exists(EXE):
        pytest.skip("console script not installed")
    out = tmp_path / "meuse.gpkg"
    proc = subprocess.run(
        [EXE, "sample_data/meuse.csv", "-o", str(out)], cwd=REPO, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""
    with fiona.open(out, layer="triangles") as src:
        assert src.crs.to_epsg() == 28992
        assert len(src) > 250  # 155 survey points
    with fiona.open(out, layer="nodes") as src:
        assert len(src) == 155


@pytest.mark.parametrize("ext", ["shp", "gpkg", "geojson", "fgb", "tif", "asc"])
def test_real_subprocess_per_output_type(plane, tmp_path, ext):
    if not os.path.exists(EXE):
        pytest.skip("console script not installed")
    out = tmp_path / f"out.{ext}"
    extra = ["--res", "4"] if ext in ("tif", "asc") else []
    proc = subprocess.run(
        [EXE, plane["csv"], "-o", str(out), "--crs", CRS, *extra], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""
    if ext in ("tif", "asc"):
        with rasterio.open(out) as ds:
            dem = ds.read(1, masked=True)
            assert ds.res == (4.0, 4.0)
            assert dem.count() > 0.5 * dem.size
            if ext == "tif":
                assert ds.crs.to_epsg() == 32631
    else:
        with fiona.open(out) as src:
            assert len(src) == plane["n_triangles"]


def run_on_pty(args):
    """Run with stderr on a pseudo-terminal; return (exit code, stdout, what the pty received)."""
    import pty

    leader, follower = pty.openpty()
    proc = subprocess.run(args, stdout=subprocess.PIPE, stderr=follower)
    os.close(follower)
    chunks = []
    while True:
        try:
            data = os.read(leader, 65536)
        except OSError:  # EIO once the child's end is closed
            break
        if not data:
            break
        chunks.append(data)
    os.close(leader)
    return proc.returncode, proc.stdout, b"".join(chunks)


def test_progress_bars_only_on_a_terminal(plane, tmp_path):
    """A bar is drawn on stderr when it is a terminal (a pty here), never on a pipe or with -q."""
    if not os.path.exists(EXE) or sys.platform == "win32":
        pytest.skip("needs the console script and a pty")
    args = [EXE, plane["csv"], "--crs", CRS, "-o"]
    piped = subprocess.run(args + [str(tmp_path / "a.gpkg")], capture_output=True, text=True)
    assert piped.returncode == 0 and "writing" not in piped.stderr
    code, out, tty = run_on_pty(args + [str(tmp_path / "b.gpkg")])
    assert code == 0 and out == b""
    assert b"writing " in tty and b"100%" in tty
    code, out, tty = run_on_pty(args + [str(tmp_path / "c.gpkg"), "-q"])
    assert code == 0 and out == b"" and tty == b""


def test_library_warnings_become_warning_lines(plane, tmp_path, cli):
    """A Python warning of tinbuild (an invalid clip polygon repaired) is a "Warning:" line."""
    bowtie = [(X0, Y0), (X0 + 100, Y0 + 100), (X0 + 100, Y0), (X0, Y0 + 100), (X0, Y0)]
    schema = {"geometry": "Polygon", "properties": {}}
    with fiona.open(tmp_path / "bow.gpkg", "w", driver="GPKG", schema=schema, crs=CRS) as dst:
        dst.write({"geometry": {"type": "Polygon", "coordinates": [bowtie]}, "properties": {}})
    result = cli.run(
        *[plane["csv"], "--crs", CRS, "--clip", tmp_path / "bow.gpkg", "-o", tmp_path / "b.fgb"],
        *["--report", tmp_path / "b.json"],
        stdout="",
    )
    lines = [line for line in result.stderr.splitlines() if "invalid polygon" in line]
    assert len(lines) == 1 and lines[0].startswith("Warning: clip file ")
    report = json.loads((tmp_path / "b.json").read_text())
    assert any("invalid polygon" in w for w in report["warnings"])


def test_report_to_stdout(plane, tmp_path, cli):
    result = cli.run(plane["csv"], "--crs", CRS, "-o", tmp_path / "t.fgb", "--report", "-")
    report = json.loads(result.stdout)
    assert report["counts"]["triangles"] == plane["n_triangles"]
    assert os.listdir(tmp_path) == ["t.fgb"]
