"""Faults found by the hostile-input review (issue 11) in the command's own part: each test is
named after what broke, and checks the message, the exit code and that nothing was left."""

import os
import subprocess
import sys

import pytest

import fs_support

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MEUSE = os.path.join(REPO, "sample_data", "meuse.csv")
small_disk = fs_support.small_disk  # the fixture (a 2 MB tmpfs, root only)


def _command(args, **kw):
    code = "import sys; from tinbuild.cli.main import main; sys.exit(main())"
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True,
                          text=True, timeout=600, **kw)  # fmt: skip


def test_tolerance_nan_is_a_usage_error(tmp_path, cli):
    r = cli.run(MEUSE, "-o", tmp_path / "t.gpkg", "--tolerance", "nan", code=2)
    assert "Invalid value for '--tolerance': --tolerance must be a finite number" in r.output
    assert os.listdir(tmp_path) == []


def test_closed_stdin_is_a_one_line_error(tmp_path):
    r = _command(["-", "-o", tmp_path / "t.gpkg"], stdin=subprocess.DEVNULL, close_fds=True,
                 preexec_fn=lambda: os.close(0))  # fmt: skip
    assert r.returncode == 1, r.stderr
    assert r.stderr.strip().splitlines() == [
        "Error: standard input is closed: nothing to read for input -"
    ]
    assert os.listdir(tmp_path) == []


def test_report_to_closed_stdout_is_an_error(tmp_path):
    r = _command([MEUSE, "-o", tmp_path / "t.gpkg", "--report", "-"],
                 preexec_fn=lambda: os.close(1))  # fmt: skip
    assert r.returncode == 1
    assert "standard output is closed: the report (--report -) cannot be written" in r.stderr
    assert os.listdir(tmp_path) == []


def test_preview_without_matplotlib_fails_before_the_work(tmp_path, cli, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    r = cli.run(MEUSE, "-o", tmp_path / "d.tif", "--res", "50", "--preview", tmp_path / "p.png",
                code=1)  # fmt: skip
    assert "Error: --preview needs matplotlib, which is not installed" in r.output
    assert os.listdir(tmp_path) == []  # the DEM was not written either


def test_second_signal_inside_a_kernel_exits_130_not_1(tmp_path, cli, monkeypatch):
    """numba hands a KeyboardInterrupt raised inside a kernel back as a SystemError whose
    cause is the interrupt (CPython's "returned a result with an exception set")."""
    import tinbuild.tin

    def interrupted_kernel(*args, **kwargs):
        message = "CPUDispatcher(prepare) returned a result with an exception set"
        raise SystemError(message) from KeyboardInterrupt()

    monkeypatch.setattr(tinbuild.tin, "triangulate", interrupted_kernel)
    r = cli.run(MEUSE, "-o", tmp_path / "t.gpkg", code=130)
    assert r.output.strip().splitlines()[-1] == "Interrupted: nothing written."
    assert os.listdir(tmp_path) == []


@pytest.mark.skipif(not hasattr(os, "getpgid"), reason="POSIX signals")
def test_signal_after_the_run_does_not_kill_the_process(tmp_path):
    """The handlers stay until the process exits: a SIGTERM during the last moments is recorded
    (exit 143 after the outputs were committed, or 0 once done), never a death by the signal."""
    code = (
        "import os, signal, sys\n"
        "from tinbuild.cli import main as m\n"
        "import tinbuild.pipeline as p\n"
        "real = p.run\n"
        "def run(job, **kw):\n"
        "    result = real(job, **kw)\n"
        "    os.kill(os.getpid(), signal.SIGTERM)  # arrives as the outputs are complete\n"
        "    return result\n"
        "p.run = run\n"
        "sys.exit(m.main())\n"
    )
    r = subprocess.run([sys.executable, "-c", code, MEUSE, "-o", str(tmp_path / "t.gpkg")],
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 143, (r.returncode, r.stderr)
    assert "Terminated: stopped after writing" in r.stderr and "t.gpkg" in r.stderr
    assert os.listdir(tmp_path) == ["t.gpkg"]


#: The command, then a SIGINT to itself during the interpreter's exit: in an exit handler
#: (``atexit``), or as a module's globals are torn down (``teardown``: after Python restored
#: the default handlers).
_LATE_SIGNAL = """
import atexit, os, signal, sys, time
class Late:
    def __del__(self):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.3)
if sys.argv.pop(1) == "teardown":
    late = Late()
from tinbuild.cli.main import main
atexit.register(Late().__del__)
sys.exit(main())
"""


@pytest.mark.skipif(not hasattr(os, "getpgid"), reason="POSIX signals")
@pytest.mark.parametrize("when", ["atexit", "teardown"])
def test_a_signal_during_the_interpreter_exit_killed_the_process(tmp_path, when):
    """After the outputs were committed, a SIGINT in the interpreter's exit killed the process
    by the signal (status -2): the run succeeded, the status is 0 (docs/guide/robustness.md)."""
    r = subprocess.run([sys.executable, "-c", _LATE_SIGNAL, when, MEUSE, "-o",
                        str(tmp_path / "t.gpkg")], capture_output=True, text=True,
                       timeout=600)  # fmt: skip
    assert r.returncode == 0, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr and "Interrupt" not in r.stderr, r.stderr
    assert os.listdir(tmp_path) == ["t.gpkg"]


@pytest.mark.parametrize("option", ["--report", "--preview", "-o"])
def test_a_folder_as_any_output_exits_1_like_other_unwritable_outputs(tmp_path, cli, option):
    """--report DIR exited 2 (click's dir_okay=False) where other unwritable outputs exit 1."""
    folder = tmp_path / ("out.png" if option == "--preview" else "out.json")
    if option == "-o":
        folder = tmp_path / "out.gpkg"
    folder.mkdir()
    args = [MEUSE, "-o", tmp_path / "d.tif", "--res", "50"]
    if option == "-o":
        args = [MEUSE, "-o", folder, "--overwrite"]
    else:
        args += [option, folder]
    r = cli.run(*args, code=1)
    assert r.output.strip().splitlines() == [f"Error: {folder} is a folder, not an output file"]
    assert os.listdir(tmp_path) == [folder.name]


def test_default_cell_size_on_a_near_degenerate_extent_is_refused_at_once(tmp_path, cli):
    """Three points, one pair 1 mm apart 1,000 km away: the default cell size planned a
    100,000 x 100,001 grid and ran past 120 s; now refused before any cell is computed."""
    pts = tmp_path / "p.csv"
    pts.write_text("x,y,z\n0,0,1\n1000000,1000000,2\n1000000,1000000.001,3\n")
    r = cli.run(pts, "-o", tmp_path / "d.tif", code=1)
    last = r.output.strip().splitlines()[-1]
    assert last.startswith("Error: the DEM grid would be 100000 x 100001 = 10,000,100,000 cells")
    assert "(the default cell size, from the points' spacing)" in last
    assert "--max-grid-cells" in last
    assert sorted(os.listdir(tmp_path)) == ["p.csv"]


def test_a_centimetre_grid_over_a_kilometre_into_asc_is_refused_at_once(tmp_path, cli):
    r = cli.run(MEUSE, "-o", tmp_path / "d.asc", "--res", "0.01", code=1)
    assert "more than --max-grid-cells 4,294,967,296; give a coarser --res" in r.output
    assert os.listdir(tmp_path) == []


def test_max_grid_cells_is_the_limit(tmp_path, cli):
    cli.run(MEUSE, "-o", tmp_path / "a.tif", "--res", "50", "--max-grid-cells", "100", code=1)
    cli.run(MEUSE, "-o", tmp_path / "b.tif", "--res", "50", "--max-grid-cells", "4368")
    assert os.listdir(tmp_path) == ["b.tif"]  # 56 x 78 = 4368 cells


def test_an_uncompressed_dem_bigger_than_the_free_space_is_refused_before_the_work(small_disk, cli):
    """A 10^10-cell .asc wrote a 20 GB temporary GeoTIFF before failing; an uncompressed DEM
    that cannot fit is now refused before the work (here: 2.7 million cells on a 2 MB disk)."""
    out = small_disk / "d.asc"
    r = cli.run(MEUSE, "-o", out, "--res", "2", code=1)
    last = r.output.strip().splitlines()[-1]
    assert last.startswith(f"Error: {out} needs about 0.0")
    assert "cells, uncompressed) and 0.00" in last and "GB are free; give a coarser --res" in last
    assert os.listdir(small_disk) == []
