"""Benchmark of contour tracing on the TIN (tinbuild.contours.contour_lines) and its writers.

Builds a TIN of N uniformly random points on a synthetic terrain (hills of sines, a tilt, and
a little noise; z as float64, and rounded to whole units to exercise the vertex-at-level
rules), traces contours at about L levels, and writes them to .gpkg, .shp and .fgb. Prints a
markdown table: levels, lines, vertices, seconds of contour_lines (best of --repeat, after one
warm-up call that compiles the kernels) and of each writer.

    python benchmarks/bench_contours.py              # 1M points, ~100 levels
    python benchmarks/bench_contours.py -n 200000 -l 500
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


def terrain(n, seed=1):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, 1000, (n, 2))
    z = (
        50 * np.sin(xy[:, 0] / 80) * np.cos(xy[:, 1] / 60)
        + 0.05 * xy[:, 0]
        + rng.normal(0, 0.05, n)
    )
    return np.c_[xy, z]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, default=1_000_000, help="number of points")
    parser.add_argument("-l", "--levels", type=int, default=100, help="about this many levels")
    parser.add_argument("--repeat", type=int, default=3, help="runs (best is shown)")
    args = parser.parse_args(argv)

    import tinbuild
    from tinbuild.contours import contour_lines
    from tinbuild.io.write.contours_out import write_contours

    xyz = terrain(args.n)
    rows = []
    folder = tempfile.mkdtemp(prefix="tinbuild-bench-contours-")
    try:
        for label, z in (("float z", xyz[:, 2]), ("integer z", np.round(xyz[:, 2]))):
            t0 = time.perf_counter()
            tin = tinbuild.triangulate(np.c_[xyz[:, :2], z])
            t_tri = time.perf_counter() - t0
            interval = float(np.ptp(z) / args.levels)
            if label == "integer z":
                interval = max(1.0, round(interval))
            contour_lines(tin, interval * 10)  # compile / load the kernels
            best = np.inf
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                c = contour_lines(tin, interval)
                best = min(best, time.perf_counter() - t0)
            writes = {}
            for ext in (".gpkg", ".shp", ".fgb"):
                t0 = time.perf_counter()
                write_contours(os.path.join(folder, label[0] + ext), c, overwrite=True)
                writes[ext] = time.perf_counter() - t0
            rows.append((label, interval, c, t_tri, best, writes))
    finally:
        shutil.rmtree(folder, ignore_errors=True)

    print(
        f"{datetime.date.today()}, {platform.machine()}, {os.cpu_count()} cores, "
        f"N = {args.n:,} points"
    )
    print()
    print(
        "| z | interval | levels | lines (closed) | vertices | triangulate s | contour_lines s "
        "| .gpkg s | .shp s | .fgb s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for label, interval, c, t_tri, best, w in rows:
        print(
            f"| {label} | {interval:g} | {len(c.levels)} | {len(c):,} ({int(c.closed.sum()):,}) "
            f"| {len(c.xy):,} | {t_tri:.2f} | {best:.2f} | {w['.gpkg']:.2f} | {w['.shp']:.2f} "
            f"| {w['.fgb']:.2f} |"
        )


if __name__ == "__main__":
    main()
