"""Benchmark of stopping: the seconds from one SIGTERM (or SIGINT) to the command's exit, with
the signal sent in the middle of each long step.

Each case runs ``tinbuild`` in a subprocess whose named function (a step of the run, a phase
of the engine, a writer) says on a pipe when it starts; the signal is sent ``--delay`` seconds
later, and the time to the process's exit is measured (with the exit status, the last line of
standard error, and whether a temporary file or anything else was left in the folder). A run
still going after ``--timeout`` seconds is killed and counted as "> timeout".

    python benchmarks/bench_signals.py                        # every case, SIGTERM
    python benchmarks/bench_signals.py -c sweep gpkg -s INT -r 3

Cases (the inputs are made once, in a folder made for them and removed at the end):

- ``sweep``: sort and sweep of 2M random points (LAS), into a GeoPackage (signal in the sweep);
- ``dem``: a 0.1 m DEM of 500 x 500 m (25M cells) from 20,000 points (signal in the writer);
- ``constrain``: 600 breaklines in a grid (90,000 crossings) over a 10 x 10 grid of points
  (signal while the breaklines are inserted);
- ``contours``: contours every 0.05 over 1M points (signal while they are traced);
- ``gpkg``: a GeoPackage of the TIN of 2M points (signal while the pages are written);
- ``shp``: a shapefile with contours of 200,000 points (signal while the shapefile is written).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                "tests"))  # fmt: skip
from signal_support import stop_in_step  # noqa: E402  (tests/signal_support.py)


def _las(path, n, rng, size=1000.0):
    import laspy

    header = laspy.LasHeader(point_format=1, version="1.2")
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.zeros(3)
    las = laspy.LasData(header)
    xy = rng.uniform(0, size, (n, 2))
    las.x, las.y = xy[:, 0], xy[:, 1]
    las.z = 50 + 20 * np.sin(xy[:, 0] / 37.0) * np.cos(xy[:, 1] / 53.0) + rng.normal(0, 0.1, n)
    las.classification = np.full(n, 2, np.uint8)
    las.write(path)


def _csv(path, xyz):
    np.savetxt(path, xyz, fmt="%.4f", delimiter=",", header="x,y,z", comments="")


def grid_lines(k: int, rng, lo=0.001, hi=0.999):
    """k horizontal and k vertical lines across the unit square, one segment each (k * k
    crossings), a little jittered: (2 k, 2, 2) line end points."""
    t = (np.arange(k) + 0.5) / k + rng.uniform(-0.2, 0.2, k) / k
    u = (np.arange(k) + 0.5) / k + rng.uniform(-0.2, 0.2, k) / k
    rows = [[(lo, y), (hi, y)] for y in t] + [[(x, lo), (x, hi)] for x in u]
    return np.array(rows, float)


def _write_lines(path, lines, z):
    """Breaklines with Z as a GeoPackage (pyogrio's raw writer)."""
    import pyogrio.raw
    import shapely

    geoms = shapely.to_wkb(
        [shapely.LineString(np.column_stack([ln, np.full(len(ln), z)])) for ln in lines]
    )
    pyogrio.raw.write(path, np.asarray(geoms, dtype=object), [], [], driver="GPKG",
                      geometry_type="LineString Z")  # fmt: skip


def make_inputs(folder: str, cases) -> None:
    rng = np.random.default_rng(2027)
    if {"sweep", "gpkg"} & set(cases):
        _las(os.path.join(folder, "p2m.las"), 2_000_000, rng)
    if "contours" in cases:
        _las(os.path.join(folder, "p1m.las"), 1_000_000, rng)
    if "dem" in cases:
        _las(os.path.join(folder, "p20k.las"), 20_000, rng, size=500.0)
    if "shp" in cases:
        _las(os.path.join(folder, "p200k.las"), 200_000, rng)
    if "constrain" in cases:
        g = (np.arange(10) + 0.5) / 10
        pts = np.array([(x, y, 1.0 + x + y) for x in g for y in g])
        _csv(os.path.join(folder, "grid100.csv"), pts)
        _write_lines(os.path.join(folder, "lines600.gpkg"), grid_lines(300, rng), 2.0)


#: case -> (the function that says the step started, command-line arguments)
CASES = {
    "sweep": ("tinbuild.tin:_sweep", ["p2m.las", "-o", "out.gpkg"]),
    "dem": ("tinbuild.io.write.raster_out:write_windows",
            ["p20k.las", "-o", "out.tif", "--res", "0.1"]),
    "constrain": ("tinbuild.tin:_constrain",
                  ["grid100.csv", "--breaklines", "lines600.gpkg", "-o", "out.gpkg"]),
    "contours": ("tinbuild.contours:contour_lines",
                 ["p1m.las", "-o", "out.gpkg", "--contours", "0.05"]),
    "gpkg": ("tinbuild.io.write.gpkg:_write_pages", ["p2m.las", "-o", "out.gpkg"]),
    "shp": ("tinbuild.io.write.shapefile:write_triangle_shapefile",
            ["p200k.las", "-o", "out.shp", "--contours", "0.5"]),
}  # fmt: skip


def stop_once(folder: str, case: str, signum: int, delay: float, timeout: float) -> dict:
    """Run the case, signal it ``delay`` s after its step started; what happened."""
    target, args = CASES[case]
    work = tempfile.mkdtemp(prefix=f"{case}-", dir=folder)
    for name in args:
        src = os.path.join(folder, name)
        if os.path.isfile(src):
            os.symlink(src, os.path.join(work, name))
    before = set(os.listdir(work))
    r = stop_in_step(work, target, [*args, "-q"], (signum,), delay=delay, timeout=timeout)
    err = r["stderr"].strip().splitlines()
    r["last"] = err[-1] if err else ""
    if r["reached"] is None:
        r["last"] = "never reached the step: " + r["last"]
    elif r["seconds"] is None:
        r["last"] = "finished before the signal"
    r["left"] = sorted(set(os.listdir(work)) - before)
    shutil.rmtree(work, ignore_errors=True)
    return r


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-c", "--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("-s", "--signal", default="TERM", choices=["TERM", "INT"])
    parser.add_argument("-r", "--repeats", type=int, default=1)
    parser.add_argument("--delay", type=float, default=0.3, help="seconds into the step")
    parser.add_argument("--timeout", type=float, default=60.0)
    args = parser.parse_args(argv)
    signum = getattr(signal, "SIG" + args.signal)
    folder = tempfile.mkdtemp(prefix="bench-signals-")
    try:
        make_inputs(folder, args.cases)
        # one run per input first, so that numba's cache holds every kernel
        warm = tempfile.mkdtemp(prefix="warm-", dir=folder)
        g = os.path.join(warm, "g.csv")
        _csv(g, np.random.default_rng(1).random((30_000, 3)))
        subprocess.run([sys.executable, "-m", "tinbuild.cli.main", g, "-o",
                        os.path.join(warm, "w.gpkg"), "-o", os.path.join(warm, "w.tif"),
                        "-o", os.path.join(warm, "w.shp"), "--contours", "0.1", "--res",
                        "0.01", "-q"], check=True)  # fmt: skip
        print(
            f"# stopping benchmark, {datetime.date.today()}, {platform.processor() or ''}, "
            f"{os.cpu_count()} cores, SIG{args.signal} {args.delay:g} s into the step"
        )
        print()
        print("| case | step reached after s | exit status | seconds to exit | left behind | "
              "last line |")  # fmt: skip
        print("|---|---:|---:|---:|---|---|")
        for case in args.cases:
            for _ in range(args.repeats):
                r = stop_once(folder, case, signum, args.delay, args.timeout)
                secs = r["seconds"]
                shown = "-" if secs is None else (
                    f"> {args.timeout:g}" if secs == float("inf") else f"{secs:.2f}")  # fmt: skip
                reached = r.get("reached")
                print(f"| {case} | {'-' if reached is None else f'{reached:.1f}'} | "
                      f"{r['status']} | {shown} | {', '.join(r['left']) or 'nothing'} | "
                      f"{r['last'][:90]} |", flush=True)  # fmt: skip
    finally:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
