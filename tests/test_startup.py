"""Start-up: the compile notice of a cold numba cache, and what a small run imports.

SLOW: ``test_cold_cache_says_once_that_it_compiles`` compiles the quick start's kernels into an
empty private cache (NUMBA_CACHE_DIR under tmp_path): about 10-40 s, the only such test.
"""

import glob
import os
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MEUSE = os.path.join(REPO, "sample_data", "meuse.csv")
NOTICE = "compiling tinbuild's kernels once"


def _command(tmp_path, *args, cache=None, debug_cache=False, kernels="numba"):
    env = dict(os.environ, TINBUILD_KERNELS=kernels)
    env["PYTHONPATH"] = os.path.join(REPO, "src") + os.pathsep + env.get("PYTHONPATH", "")
    if cache is not None:
        env["NUMBA_CACHE_DIR"] = str(cache)
    env.pop("NUMBA_DEBUG_CACHE", None)
    if debug_cache:
        env["NUMBA_DEBUG_CACHE"] = "1"
    return subprocess.run(
        [sys.executable, "-m", "tinbuild.cli.main", *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
    )


def test_cold_cache_says_once_that_it_compiles(tmp_path):
    """SLOW (a cold compile). Cold: one notice line; warm: none and nothing recompiled; a module
    whose cache entries are gone recompiles silently with -q and with the notice without.
    (The kernels forced compiled: this small job would run them as plain Python.)"""
    cache = tmp_path / "numba-cache"
    cold = _command(tmp_path, MEUSE, "-o", "m.gpkg", cache=cache)
    assert cold.returncode == 0, cold.stderr
    notices = [line for line in cold.stderr.splitlines() if NOTICE in line]
    assert len(notices) == 1, cold.stderr
    assert "later runs load them from the cache" in notices[0]
    assert not notices[0].startswith("Warning")

    warm = _command(tmp_path, MEUSE, "-o", "m2.gpkg", cache=cache, debug_cache=True)
    assert warm.returncode == 0, warm.stderr
    assert NOTICE not in warm.stderr
    assert "data loaded" in warm.stdout + warm.stderr
    assert "data saved" not in warm.stdout + warm.stderr  # a second process does not recompile

    def forget_ties():
        gone = glob.glob(str(cache / "**" / "ties.*.nb[ic]"), recursive=True)
        assert gone, sorted(os.listdir(cache))
        for path in gone:
            os.remove(path)

    forget_ties()
    quiet = _command(tmp_path, MEUSE, "-o", "m3.gpkg", "-q", cache=cache)
    assert quiet.returncode == 0, quiet.stderr
    assert quiet.stderr == ""
    forget_ties()
    again = _command(tmp_path, MEUSE, "-o", "m4.gpkg", cache=cache)
    assert again.returncode == 0, again.stderr
    assert NOTICE in again.stderr


def test_quick_start_in_a_cold_cache_compiles_nothing(tmp_path):
    # 155 points: every kernel runs as plain Python, so a fresh environment does not compile
    cache = tmp_path / "numba-cache"
    cold = _command(tmp_path, MEUSE, "-o", "m.gpkg", cache=cache, kernels="auto")
    assert cold.returncode == 0, cold.stderr
    assert NOTICE not in cold.stderr
    assert not cache.exists() or not any(cache.rglob("*.nbi"))
    assert (tmp_path / "m.gpkg").stat().st_size > 0


def _loaded(tmp_path, args: list, mods: tuple, kernels: str = "auto") -> list:
    """Which of ``mods`` a command run with ``args`` (in this process's Python) imported."""
    code = (
        "import sys\n"
        "from tinbuild.cli.main import main\n"
        "try:\n"
        f"    main({args!r})\n"
        "except SystemExit as e:\n"
        "    assert e.code == 0, e.code\n"
        f"print('LOADED', ','.join(m for m in {mods!r} if m in sys.modules))\n"
    )
    env = dict(os.environ, TINBUILD_KERNELS=kernels)
    env["PYTHONPATH"] = os.path.join(REPO, "src") + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env
    )
    assert out.returncode == 0, out.stderr
    return [line for line in out.stdout.splitlines() if line.startswith("LOADED")]


@pytest.mark.parametrize("kernels, expected", [("auto", "rasterio"), ("numba", "rasterio,numba")])
def test_csv_without_crs_to_dem_imports_no_crs_or_vector_bindings(tmp_path, kernels, expected):
    """A CSV without CRS -> DEM needs rasterio (and numba with compiled kernels; this small one
    runs them as plain Python), not pyproj, fiona, pyogrio, shapely or scipy.linalg (which
    numba's registries would import)."""
    csv = tmp_path / "pts.csv"
    csv.write_text("x,y,z\n0,0,1\n10,0,2\n0,10,3\n10,10,4\n5,5,2\n")
    mods = ("pyproj", "fiona", "pyogrio", "shapely", "scipy.linalg", "rasterio", "numba")
    loaded = _loaded(tmp_path, [str(csv), "-o", "dem.tif", "--res", "1", "-q"], mods, kernels)
    assert loaded == [f"LOADED {expected}"], loaded
    assert (tmp_path / "dem.tif").exists()


def test_compile_estimate_counts_the_engine_not_only_what_is_imported(tmp_path):
    # the quick start said "about 5 s" and compiled for 47 s: at the first compile only the text
    # reader's module was imported, so the estimate left out the engine it was about to compile
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "empty-cache"))
    env["PYTHONPATH"] = os.path.join(REPO, "src") + os.pathsep + env.get("PYTHONPATH", "")
    code = "import tinbuild.io.read.text, tinbuild._jit as j; print(j.compile_estimate())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         check=True)  # fmt: skip
    from tinbuild import _jit

    engine = sum(_jit.COMPILE_SECONDS[m] for m in _jit.ENGINE_MODULES)
    assert float(out.stdout) == engine + _jit.COMPILE_SECONDS["tinbuild.io.read.text"]
    assert float(out.stdout) >= 30


def test_tiny_dem_run_imports_no_module_of_steps_it_skips(tmp_path, monkeypatch):
    """meuse.csv (155 points, a .prj) -> DEM: no trimming, contours or derived rasters asked,
    so their modules (and decimal, which contours needs) are not imported; nor pyproj once the
    .prj's facts are in the cache (tinbuild.crs_cache): the first run with it finds them; nor
    the LAS reader and lazrs (a text input), nor the vector reader, nor secrets (hashlib,
    hmac), nor concurrent.futures (a DEM of one window is written without a thread), nor
    tinbuild.ownership (no --core and --window to compare)."""
    monkeypatch.setenv("TINBUILD_CACHE_DIR", str(tmp_path / "crs-cache"))
    mods = ("tinbuild.trim", "tinbuild.contours", "tinbuild.derived", "tinbuild.attributes",
            "decimal", "tinbuild.rasterize", "pyproj", "tinbuild.io.read.lidar", "lazrs", "laspy",
            "tinbuild.io.read.vector_in", "secrets", "concurrent.futures",
            "tinbuild.ownership")  # fmt: skip
    args = [MEUSE, "-o", "dem.tif", "--res", "40", "-q", "--overwrite"]
    assert _loaded(tmp_path, args, mods) == ["LOADED tinbuild.rasterize,pyproj"]
    first = (tmp_path / "dem.tif").read_bytes()
    assert _loaded(tmp_path, args, mods) == ["LOADED tinbuild.rasterize"]
    assert (tmp_path / "dem.tif").read_bytes() == first


def test_a_crs_option_seen_before_needs_no_pyproj(tmp_path, monkeypatch):
    """--crs EPSG:28992 on a CSV without .prj: the first run asks pyproj and keeps the facts
    (tinbuild.crs_cache); the second writes the same DEM without importing pyproj."""
    monkeypatch.setenv("TINBUILD_CACHE_DIR", str(tmp_path / "crs-cache"))
    import shutil

    csv = tmp_path / "pts.csv"
    shutil.copy(MEUSE, csv)  # (not its .prj)
    args = [str(csv), "--crs", "EPSG:28992", "-o", "dem.tif", "--res", "40", "-q", "--overwrite"]
    assert _loaded(tmp_path, args, ("pyproj",)) == ["LOADED pyproj"]
    first = (tmp_path / "dem.tif").read_bytes()
    assert _loaded(tmp_path, args, ("pyproj",)) == ["LOADED "]
    assert (tmp_path / "dem.tif").read_bytes() == first
    import rasterio

    with rasterio.open(tmp_path / "dem.tif") as ds:
        assert ds.crs.to_epsg() == 28992
