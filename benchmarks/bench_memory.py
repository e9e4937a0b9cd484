"""Peak memory of the whole command, LAS (or CSV) -> 1 m DEM (or TIN GeoPackage), at 1M, 10M
and 50M points.

    python benchmarks/bench_memory.py [--sizes 1e6 1e7 5e7] [--format las csv]
                                      [--output dem gpkg] [--dir DIR]

The point files are generated (uniform x, y over a square of about one point per m^2 at UTM
offsets, a smooth z; LAS: scale 1 mm, class 2) into ``--dir`` (default: a temporary folder,
removed afterwards; a 50M-point LAS is 1.4 GB) and are never committed. Each run is the command
in its own process (``python -m tinbuild.cli.main FILE -o dem.tif --res 1``, or with
``--output gpkg`` ``FILE -o tin.gpkg``, this checkout's sources first on the path); its peak
resident set size is the child's ``ru_maxrss`` (``os.wait4``). Prints a markdown table: input,
output, points, seconds, peak RSS and bytes per point.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BLOCK = 5_000_000
OUTPUTS = {"dem": "1 m DEM", "gpkg": "TIN GeoPackage"}


def _blocks(n):
    r = np.random.default_rng(1)
    side = float(np.sqrt(n))
    for a in range(0, n, BLOCK):
        k = min(BLOCK, n - a)
        x = 500000.0 + r.random(k) * side
        y = 5600000.0 + r.random(k) * side
        z = 100.0 + 10.0 * np.sin(x / 50.0) + 5.0 * np.cos(y / 70.0) + r.random(k)
        yield x, y, z


def make_las(path: Path, n: int) -> None:
    import laspy

    header = laspy.LasHeader(point_format=1, version="1.2")
    header.scales = [0.001, 0.001, 0.001]
    header.offsets = [500000.0, 5600000.0, 0.0]
    with laspy.open(path, mode="w", header=header) as w:
        for x, y, z in _blocks(n):
            p = laspy.ScaleAwarePointRecord.zeros(len(x), header=header)
            p.x, p.y, p.z = x, y, z
            p.classification = np.full(len(x), 2, np.uint8)
            w.write_points(p)


def make_csv(path: Path, n: int) -> None:
    with open(path, "w") as f:
        f.write("x,y,z\n")
        for x, y, z in _blocks(n):
            np.savetxt(f, np.column_stack((x, y, z)), fmt="%.3f", delimiter=",")


def run_command(src: Path, out: Path) -> tuple[float, int, int]:
    """(seconds, peak RSS in bytes, exit code) of the command on ``src`` into ``out`` (a .tif:
    a 1 m DEM; a .gpkg: the TIN)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    cmd = [sys.executable, "-m", "tinbuild.cli.main", str(src), "-o", str(out)]
    if out.suffix == ".tif":
        cmd += ["--res", "1"]
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(p.pid, 0)
    seconds = time.perf_counter() - t0
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode:
        sys.stderr.write(p.stderr.read().decode()[-500:])
    p.stderr.close()
    return seconds, usage.ru_maxrss * 1024, p.returncode


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", nargs="+", type=float, default=[1e6, 1e7, 5e7])
    ap.add_argument("--format", nargs="+", choices=("las", "csv"), default=["las"])
    ap.add_argument("--output", nargs="+", choices=("dem", "gpkg"), default=["dem"],
                    help="dem: a 1 m DEM (.tif); gpkg: the TIN GeoPackage")  # fmt: skip
    ap.add_argument("--dir", help="where the point files go (kept); default a temporary folder")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        where = Path(a.dir) if a.dir else Path(tmp)
        where.mkdir(parents=True, exist_ok=True)
        rows = []
        for fmt in a.format:
            for size in a.sizes:
                n = int(size)
                src = where / f"points_{n}.{fmt}"
                if not src.exists():
                    (make_las if fmt == "las" else make_csv)(src, n)
                for output in a.output:
                    ext = "tif" if output == "dem" else "gpkg"
                    dst = where / f"{output}_{n}_{fmt}.{ext}"
                    dst.unlink(missing_ok=True)
                    sec, peak, code = run_command(src, dst)
                    dst.unlink(missing_ok=True)
                    rows.append((fmt, OUTPUTS[output], n, sec, peak, code))
                    print(fmt, output, n, f"{sec:.1f} s", f"{peak / 2**20:.0f} MB", file=sys.stderr)
    load = os.getloadavg()[0]
    print(
        f"Command peak memory, {platform.machine()}, {os.cpu_count()} cores, load average "
        f"after {load:.2f}: `tinbuild FILE -o dem.tif --res 1` (DEM) or `tinbuild FILE -o "
        "tin.gpkg` (TIN), each run in its own process.\n"
    )
    print("| input | output | points | seconds | peak RSS (MB) | bytes / point |")
    print("|---|---|---:|---:|---:|---:|")
    for fmt, output, n, sec, peak, code in rows:
        head = f"| {fmt.upper()} | {output} | {n:,} |"
        if code:
            print(f"{head} failed (exit {code}) | | |")
        else:
            print(f"{head} {sec:.1f} | {peak / 2**20:,.0f} | {peak / n:.0f} |")


if __name__ == "__main__":
    main()
