"""Benchmark of the LandXML and mesh exports (tinbuild.io.write.landxml, tinbuild.io.write.mesh).

Triangulates N uniformly random points (tinbuild.triangulate), then writes the TIN as LandXML,
PLY, OBJ and 2DM and prints a markdown table: seconds per writer, the ratio to the
triangulation time, file size and throughput. Two point sets: full random doubles (17
significant digits, the worst case of the number formatting) and the same rounded to the
millimetre (what survey and lidar data look like).

    python benchmarks/bench_export.py              # 1M points
    python benchmarks/bench_export.py -n 200000 --repeat 3

Writes into a temporary folder and removes it at the end.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import shutil
import tempfile
import time

import numpy as np

WRITERS = ("xml", "ply", "obj", "2dm")


def _write(path, tin, ext):
    from tinbuild.io.write.landxml import write_landxml
    from tinbuild.io.write.mesh import write_mesh

    if ext == "xml":
        return write_landxml(path, tin, crs="EPSG:32631", overwrite=True)
    return write_mesh(path, tin, crs="EPSG:32631", overwrite=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, default=1_000_000, help="number of points")
    parser.add_argument("--repeat", type=int, default=1, help="runs per writer (best is shown)")
    args = parser.parse_args(argv)

    import tinbuild

    rng = np.random.default_rng(20261213)
    n = args.n
    raw = np.column_stack(
        [rng.uniform(500000, 510000, n), rng.uniform(5.6e6, 5.61e6, n), rng.uniform(0, 300, n)]
    )
    cases = [("random doubles", raw), ("rounded to mm", np.round(raw, 3))]

    # warm the numba caches (kernels loaded once) outside the timings
    folder = tempfile.mkdtemp(prefix="tinbuild-bench-export-")
    small = tinbuild.triangulate(raw[:200])
    for ext in WRITERS:
        _write(os.path.join(folder, f"warm.{ext}"), small, ext)
    tinbuild.triangulate(raw[:5000])

    rows = []
    try:
        for label, pts in cases:
            t_tri = None
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                tin = tinbuild.triangulate(pts)
                t = time.perf_counter() - t0
                t_tri = t if t_tri is None else min(t_tri, t)
            n_tri = len(tin.triangles)
            rows.append((label, "triangulate", t_tri, 1.0, float("nan"), n_tri))
            for ext in WRITERS:
                out = os.path.join(folder, f"tin.{ext}")
                best = None
                for _ in range(args.repeat):
                    t0 = time.perf_counter()
                    _write(out, tin, ext)
                    wall = time.perf_counter() - t0
                    best = wall if best is None else min(best, wall)
                size = os.path.getsize(out)
                name = {"xml": "write_landxml `.xml`"}.get(ext, f"write_mesh `.{ext}`")
                rows.append((label, name, best, best / t_tri, size / 1e6, n_tri))
                os.remove(out)
            del tin
    finally:
        shutil.rmtree(folder, ignore_errors=True)

    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    print(
        f"Export benchmark run {datetime.datetime.now():%Y-%m-%d %H:%M} (best of {args.repeat}); "
        f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}; "
        f"load average after: {load:.2f}\n"
    )
    print(f"{n:,} uniform random points (UTM-like: x 500000..510000, y 5.6e6..5.61e6, z 0..300)\n")
    print("| points | step | s | × triangulate | MB | MB/s |")
    print("|---|---|---:|---:|---:|---:|")
    for label, name, s, ratio, mb, _ in rows:
        mbs = "" if mb != mb else f"{mb / s:,.0f}"
        mbt = "" if mb != mb else f"{mb:,.0f}"
        print(f"| {label} | {name} | {s:.2f} | {ratio:.2f} | {mbt} | {mbs} |")


if __name__ == "__main__":
    main()
