"""Start-up: the tiny job against gdal_grid, the cold first runs, and where the imports go.

    /work/venv/bin/python benchmarks/bench_startup.py [--repeat 5] [--batch 100] [--no-cold]

Every figure is the wall time of its own process (best of ``--repeat``; the cold runs once each,
in a private empty NUMBA_CACHE_DIR). The commands run the sources of this checkout
(PYTHONPATH=src) with Python's bytecode cache enabled, as after ``pip install``. gdal_grid reads
the same points through an OGR VRT over the CSV and writes the same grid (extent and size taken
from tinbuild's DEM). Prints markdown tables with the ratios; run it on a quiet machine.

The second table splits the tiny job's process (under -X importtime, the numba dispatchers'
first calls timed): numba's share (its import and registries, the kernels decorated and loaded
from the cache), what a plain path without numba would keep, of it the interpreter with
numpy, rasterio and click (what the job imports once its .prj's CRS facts are cached), and the
rest: tinbuild's own modules and work. tinbuild's cache of CRS facts (TINBUILD_CACHE_DIR) is a
folder of the benchmark's temporary folder.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MEUSE = os.path.join(REPO, "sample_data", "meuse.csv")
IMPORTS = ("numpy", "numba", "rasterio", "pyproj", "fiona", "pyogrio", "scipy.linalg")


#: tinbuild's cache of CRS facts (tinbuild.crs_cache) for the runs here: a folder of the run's
#: temporary folder (set by main), filled by the first run with a .prj as a user's would be.
CRS_CACHE: list = []


def environment(cache: str | None = None) -> dict:
    env = dict(os.environ, PYTHONPATH=os.path.join(REPO, "src"))
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # an installed package has its .pyc files
    env.pop("NUMBA_DEBUG_CACHE", None)
    if CRS_CACHE:
        env["TINBUILD_CACHE_DIR"] = CRS_CACHE[0]
    if cache is not None:
        env["NUMBA_CACHE_DIR"] = cache
    return env


class Seconds(tuple):
    """(wall, cpu) of child processes; cpu = their user + system time (steadier on a loaded
    machine than the wall time)."""

    def __add__(self, other):
        return Seconds((self[0] + other[0], self[1] + other[1]))


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed(args: list[str], env: dict | None = None, cwd: str | None = None) -> Seconds:
    t0, c0 = time.perf_counter(), _children_cpu()
    proc = subprocess.run(args, env=env or environment(), cwd=cwd, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed:\n{proc.stderr}")
    return Seconds((wall, cpu))


def fastest(runs) -> Seconds:
    runs = list(runs)
    return Seconds((min(r[0] for r in runs), min(r[1] for r in runs)))


def best(args: list[str], repeat: int, **kw) -> Seconds:
    timed(args, **kw)  # warm-up: caches, page cache
    return fastest(timed(args, **kw) for _ in range(repeat))


def tinbuild(*args: str) -> list[str]:
    return [sys.executable, "-m", "tinbuild.cli.main", *args]


def vrt(csv: str, folder: str) -> str:
    """An OGR VRT that gdal_grid reads the CSV's x, y, elev (or z) through."""
    layer = os.path.splitext(os.path.basename(csv))[0]
    z = "elev" if "elev" in open(csv).readline() else "z"
    path = os.path.join(folder, layer + ".vrt")
    with open(path, "w") as f:
        f.write(
            f'<OGRVRTDataSource><OGRVRTLayer name="{layer}"><SrcDataSource>{csv}</SrcDataSource>'
            f'<GeometryType>wkbPoint</GeometryType><GeometryField encoding="PointFromColumns" '
            f'x="x" y="y" z="{z}"/></OGRVRTLayer></OGRVRTDataSource>'
        )
    return path


def gdal_grid(csv: str, like: str, out: str, folder: str) -> list[str]:
    """gdal_grid -a linear onto the grid of the DEM ``like``."""
    import rasterio

    with rasterio.open(like) as ds:
        b, (h, w) = ds.bounds, ds.shape
    layer = os.path.splitext(os.path.basename(csv))[0]
    return ["gdal_grid", "-q", "-a", "linear", "-ot", "Float32", "-l", layer,
            "-txe", repr(b.left), repr(b.right), "-tye", repr(b.top), repr(b.bottom),
            "-outsize", str(w), str(h), vrt(csv, folder), out]  # fmt: skip


def tiny(tmp: str, repeat: int) -> list[tuple]:
    """The tiny job warm (its .prj's CRS facts cached by the warm-up run: no pyproj), and its
    first run with a .prj never seen (an empty CRS cache before each run: pyproj answers)."""
    dem = os.path.join(tmp, "tiny.tif")
    command = tinbuild(MEUSE, "-o", dem, "--res", "40", "--overwrite")
    ours = best(command, repeat)
    peer = best(gdal_grid(MEUSE, dem, os.path.join(tmp, "gg.tif"), tmp), repeat)
    first = []
    for _ in range(repeat):
        shutil.rmtree(CRS_CACHE[0], ignore_errors=True)
        first.append(timed(command))
    return [("tiny job: meuse.csv (155 points) -> 40 m DEM, warm, best of "
             f"{repeat}", ours, "gdal_grid -a linear", peer),
            ("the same, its .prj not in the CRS cache (pyproj)", fastest(first),
             "gdal_grid -a linear", peer)]  # fmt: skip


#: The tiny job in a child process under -X importtime, with numba's Dispatcher._compile_for_args
#: (a kernel's first call: its load from the cache) timed; prints the seconds spent there.
_SPLIT = """
import importlib.machinery, sys, time
spent = [0.0, 0]
class Hook:
    def find_spec(self, name, path=None, target=None):
        if name != "numba.core.dispatcher":
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        run = spec.loader.exec_module
        def exec_module(module):
            run(module)
            first = module.Dispatcher._compile_for_args
            def timed(self, *args, **kw):
                spent[1] += 1
                t = time.perf_counter()
                try:
                    return first(self, *args, **kw)
                finally:
                    spent[1] -= 1
                    if spent[1] == 0:
                        spent[0] += time.perf_counter() - t
            module.Dispatcher._compile_for_args = timed
        spec.loader.exec_module = exec_module
        return spec
sys.meta_path.insert(0, Hook())
from tinbuild.cli.main import main
try:
    main(sys.argv[1:])
except SystemExit as e:
    assert not e.code, e.code
print("DISPATCH", spent[0])
"""


def numba_seconds(importtime: str) -> float:
    """Seconds of numba's share in an -X importtime listing: every numba/llvmlite import not
    nested in another one (cumulative), and the bodies of tinbuild._jit and tinbuild.kernels.*
    (the registries, the decorations)."""
    rows = []
    for line in importtime.splitlines():
        if line.startswith("import time:") and "self [us]" not in line:
            own, cumulative, name = line[len("import time:") :].split("|")
            depth = (len(name) - len(name.lstrip())) // 2 - 1
            rows.append((depth, name.strip(), int(own), int(cumulative)))
    numba = ("numba", "llvmlite")
    total = 0
    # importtime lists children before their parent: an entry's parent is the next shallower one
    for i, (depth, name, own, cumulative) in enumerate(rows):
        if name.startswith(("tinbuild._jit", "tinbuild.kernels")):
            total += own
        if not name.startswith(numba):
            continue
        nested, d = False, depth
        for depth2, name2, _, _ in rows[i + 1 :]:
            if depth2 < d:
                nested, d = nested or name2.startswith(numba), depth2
        if not nested:
            total += cumulative
    return total / 1e6


def split(tmp: str, repeat: int) -> list[tuple]:
    """The tiny job's process in three parts: numba (import, registries, kernels decorated and
    loaded from the cache), the interpreter with numpy, rasterio, pyproj and click, and the
    rest (tinbuild's modules and its work)."""
    dem = os.path.join(tmp, "split.tif")
    args = [sys.executable, "-X", "importtime", "-c", _SPLIT, MEUSE, "-o", dem, "--res", "40",
            "--overwrite", "-q"]  # fmt: skip
    runs = []
    for _ in range(repeat + 1):
        t0 = time.perf_counter()
        proc = subprocess.run(args, env=environment(), capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise SystemExit(f"the split run failed:\n{proc.stderr}")
        line = [ln for ln in proc.stdout.splitlines() if ln.startswith("DISPATCH")][-1]
        runs.append((wall, numba_seconds(proc.stderr) + float(line.split()[1])))
    wall, numba = min(runs[1:])
    libs = best([sys.executable, "-c", "import numpy, rasterio, rasterio.crs, click"],
                repeat)[0]  # fmt: skip
    return [("tiny job (under -X importtime)", wall), ("numba's share: import, registries, "
            "kernels loaded", numba), ("without numba's share", wall - numba),
            ("python + numpy, rasterio, click", libs),
            ("tinbuild's own modules and work", wall - numba - libs)]  # fmt: skip


def batch(tmp: str, n: int, repeat: int) -> list[tuple]:
    folder = os.path.join(tmp, "batch")
    os.makedirs(os.path.join(folder, "dem"))
    rng = np.random.default_rng(7)
    files = []
    for i in range(n):
        x, y = 1000.0 * i + rng.uniform(0, 1000, 155), rng.uniform(0, 1000, 155)
        path = os.path.join(folder, f"t{i:03d}.csv")
        np.savetxt(path, np.column_stack([x, y, 10 + np.sin(x / 90) * np.cos(y / 70)]),
                   fmt="%.3f", delimiter=",", header="x,y,z", comments="")  # fmt: skip
        files.append(path)
    ours = best(tinbuild(*files, "--each", "-o", os.path.join(folder, "dem", "{stem}.tif"),
                         "--res", "40", "--overwrite"), repeat)  # fmt: skip
    calls = [gdal_grid(p, os.path.join(folder, "dem", os.path.basename(p)[:-4] + ".tif"),
                       os.path.join(folder, os.path.basename(p)[:-4] + "_gg.tif"), folder)
             for p in files]  # fmt: skip

    def all_calls() -> Seconds:
        total = Seconds((0.0, 0.0))
        for c in calls:
            total = total + timed(c)
        return total

    all_calls()
    peer = fastest(all_calls() for _ in range(max(1, repeat // 2)))
    return [(f"{n} tiny CSVs -> DEMs, one --each call", ours, f"{n} gdal_grid calls", peer)]


def cold(tmp: str) -> list[tuple]:
    """The quick start and its first DEM with an empty numba cache (155 points: the kernels run
    as plain Python, nothing compiles); then the same for a job big enough to run them
    compiled (20,000 points), which compiles them."""
    cache = os.path.join(tmp, "numba-cache")
    env = environment(cache)
    first = timed(tinbuild(MEUSE, "-o", os.path.join(tmp, "q.gpkg")), env=env)
    dem = timed(tinbuild(MEUSE, "-o", os.path.join(tmp, "q.tif"), "--res", "40"), env=env)
    warm = timed(tinbuild(MEUSE, "-o", os.path.join(tmp, "q2.gpkg")), env=env)
    shutil.rmtree(cache, ignore_errors=True)
    rng = np.random.default_rng(11)
    big = os.path.join(tmp, "p20k.csv")
    x, y = rng.uniform(0, 2000, 20_000), rng.uniform(0, 2000, 20_000)
    np.savetxt(big, np.column_stack([x, y, 10 + np.sin(x / 90) * np.cos(y / 70)]),
               fmt="%.3f", delimiter=",", header="x,y,z", comments="")  # fmt: skip
    big_tin = timed(tinbuild(big, "-o", os.path.join(tmp, "b.gpkg")), env=env)
    big_dem = timed(tinbuild(big, "-o", os.path.join(tmp, "b.tif"), "--res", "2"), env=env)
    big_warm = timed(tinbuild(big, "-o", os.path.join(tmp, "b2.gpkg")), env=env)
    shutil.rmtree(cache, ignore_errors=True)
    target = Seconds((10.0, 10.0))
    return [
        ("quick start meuse.csv -> TIN .gpkg, empty numba cache", first, "the same, warm", warm),
        ("then its first DEM (40 m), empty cache for the DEM", dem, "target", target),
        ("20,000-point CSV -> TIN .gpkg, empty cache (compiles)", big_tin, "the same, warm",
         big_warm),
        ("then its first 2 m DEM (the DEM kernels compile)", big_dem, "target", target),
    ]  # fmt: skip


def imports(repeat: int) -> list[tuple]:
    bare = best([sys.executable, "-c", "pass"], repeat)
    rows = [("python -c pass", bare, "", None)]
    for name in IMPORTS:
        wall = best([sys.executable, "-c", f"import {name}"], repeat)
        rows.append((f"import {name} (incl. interpreter)", wall, "", None))
    rows.append(("tinbuild --help", best(tinbuild("--help"), repeat), "", None))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--batch", type=int, default=100, help="files in the batch row (0: none)")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold-cache rows")
    opts = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as tmp:
        CRS_CACHE[:] = [os.path.join(tmp, "crs-cache")]
        parts = split(tmp, opts.repeat)
        rows = tiny(tmp, opts.repeat)
        if opts.batch:
            rows += batch(tmp, opts.batch, opts.repeat)
        if not opts.no_cold:
            rows += cold(tmp)
        print("| work | tinbuild s (CPU s) | peer | peer s (CPU s) | ratio (CPU) |")
        print("|---|---:|---|---:|---:|")
        for name, ours, peer, theirs in rows:
            ratio = f"{ours[0] / theirs[0]:.1f}× ({ours[1] / theirs[1]:.1f}×)"
            print(f"| {name} | {ours[0]:.2f} ({ours[1]:.2f}) | {peer} | {theirs[0]:.2f} "
                  f"({theirs[1]:.2f}) | {ratio} |")  # fmt: skip
        print()
        peer = rows[0][3][0]
        print("| the tiny job's process, best of the runs | s | × gdal_grid |")
        print("|---|---:|---:|")
        for name, seconds in parts:
            print(f"| {name} | {seconds:.3f} | {seconds / peer:.1f}× |")
        print()
        print("| import (own process) | s (CPU s) |")
        print("|---|---:|")
        for name, s, _, _ in imports(opts.repeat):
            print(f"| {name} | {s[0]:.2f} ({s[1]:.2f}) |")


if __name__ == "__main__":
    main()
