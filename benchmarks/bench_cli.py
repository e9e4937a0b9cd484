"""End-to-end benchmark of the tinbuild command: ``tinbuild points.csv -o tin.shp`` / ``tin.gpkg``.

Writes a CSV of N random points (default 1,000,000) on a smooth surface, runs the real command in
a subprocess for each output (after one small warm-up run that fills numba's cache), reads the
seconds per phase from ``--report`` and prints a markdown table for docs/benchmarks.md.

    /work/venv/bin/python benchmarks/bench_cli.py            # 1M points, .shp and .gpkg
    /work/venv/bin/python benchmarks/bench_cli.py -n 100000 --outputs shp gpkg tif

Run it when the machine is quiet: it is a measurement, not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

PHASES = ("read", "sort", "sweep", "flips", "trim", "attributes", "write", "total")


def tinbuild_exe() -> list[str]:
    exe = shutil.which("tinbuild") or os.path.join(os.path.dirname(sys.executable), "tinbuild")
    if os.path.exists(exe):
        return [exe]
    return [sys.executable, "-m", "tinbuild.cli.main"]


def write_points(path: str, n: int, seed: int = 1) -> None:
    rng = np.random.default_rng(seed)
    x = rng.uniform(500_000.0, 501_000.0, n)
    y = rng.uniform(5_700_000.0, 5_701_000.0, n)
    z = 100.0 + 10.0 * np.sin((x - 500_000.0) / 90.0) * np.cos((y - 5_700_000.0) / 70.0)
    np.savetxt(
        path, np.column_stack([x, y, z]), fmt="%.3f", delimiter=",", header="x,y,z", comments=""
    )


def run(args: list[str]) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(tinbuild_exe() + args, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"tinbuild {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")
    return wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, default=1_000_000, help="number of points")
    parser.add_argument("--outputs", nargs="+", default=["shp", "gpkg"], help="output extensions")
    parser.add_argument("--res", type=float, default=1.0, help="DEM cell size for tif outputs")
    parser.add_argument("--repeat", type=int, default=3, help="runs per output; the best is shown")
    ns = parser.parse_args()

    with tempfile.TemporaryDirectory(prefix="bench_cli_") as tmp:
        small = os.path.join(tmp, "warm.csv")
        write_points(small, 1000)
        for ext in ns.outputs:
            extra = ["--res", "10"] if ext in ("tif", "asc") else []
            run([small, "-o", os.path.join(tmp, f"warm.{ext}"), "--crs", "EPSG:32631", *extra])

        csv = os.path.join(tmp, "points.csv")
        t0 = time.perf_counter()
        write_points(csv, ns.n)
        print(
            f"wrote {ns.n:,} points ({os.path.getsize(csv) / 1e6:.0f} MB) in "
            f"{time.perf_counter() - t0:.1f} s",
            file=sys.stderr,
        )

        rows = []
        for ext in ns.outputs:
            out = os.path.join(tmp, f"tin.{ext}")
            report = os.path.join(tmp, f"report_{ext}.json")
            extra = ["--res", str(ns.res)] if ext in ("tif", "asc") else []
            best = None
            for _ in range(ns.repeat):  # best of --repeat runs: the machine is shared
                wall = run([csv, "-o", out, "--crs", "EPSG:32631", "--report", report, *extra])
                with open(report, encoding="utf-8") as fh:
                    rep = json.load(fh)
                size = sum(
                    os.path.getsize(os.path.join(tmp, f))
                    for f in os.listdir(tmp)
                    if f.startswith("tin.")
                )
                for f in os.listdir(tmp):
                    if f.startswith("tin.") or f.startswith("report_"):
                        os.unlink(os.path.join(tmp, f))
                row = (ext, rep["counts"]["triangles"], wall, rep["seconds"], size)
                if best is None or row[3]["total"] < best[3]["total"]:
                    best = row
            rows.append(best)

    print(
        f"\n`tinbuild points.csv -o tin.<ext>`, {ns.n:,} random points, best of {ns.repeat}, "
        f"{time.strftime('%Y-%m-%d')}, {platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}\n"
    )
    head = ["output", "triangles", "wall (s)", "read", "triangulate", "trim", "attributes",
            "rasterize", "write", "other", "total (report)", "size (MB)"]  # fmt: skip
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for ext, tri, wall, sec, size in rows:
        triangulate = sum(sec.get(k) or 0.0 for k in ("sort", "sweep", "flips"))
        parts = [sec.get(k) or 0.0 for k in ("read", "trim", "attributes", "rasterize", "write")]
        other = sec["total"] - triangulate - sum(parts)
        cells = [
            f".{ext}", f"{tri:,}", f"{wall:.2f}", f"{parts[0]:.2f}", f"{triangulate:.2f}",
            f"{parts[1]:.2f}", f"{parts[2]:.2f}", f"{parts[3]:.2f}", f"{parts[4]:.2f}",
            f"{other:.2f}", f"{sec['total']:.2f}", f"{size / 1e6:.0f}",
        ]  # fmt: skip
        print("| " + " | ".join(cells) + " |")
    print(
        "\nwall = the whole subprocess (interpreter start, imports, numba cache load); "
        "triangulate = sort + sweep + flips; other = total - the phases (imports of the "
        "readers, engine and writers, numba cache loads, checks, the DEM grid). Phases from "
        "`--report`."
    )


if __name__ == "__main__":
    main()
