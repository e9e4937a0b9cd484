"""Simplification benchmark: tinbuild's greedy insertion against pydelatin (hmm's Delatin).

The DEM: the shared data's jacksboro_fault_dem_DERIVED.tif (403 x 344 real SRTM-like cells,
Tennessee) resampled to N x N cells with ``gdalwarp -r cubicspline`` (float32), then given
square cells of 1 unit (``from_origin(0, N, 1, 1)``): the samples are the cell centres, which
are exact binary fractions, so both tools see the same points on the same square lattice
(pydelatin works in pixel coordinates). A resampled DEM is smoother between the real samples
than a real 4000 x 4000 DEM would be; the table says so.

For each tolerance T, side by side in one process:

- pydelatin ``Delatin(dem, max_error=T)``: vertices, its max error, seconds;
- ``tinbuild.simplify(cell centres, z_tolerance=T, blocks=the raster's lattice)``: what the
  command runs on a raster (the blocks of tinbuild.blocks, the same in tiles): vertices, max
  error, RMS, seconds (the whole call: duplicate merging, the lines' and blocks' greedy
  loops, the engine's TIN of the kept points and the check of every point against it);
- the same without blocks (one greedy order over all the points): its vertices;
- at pydelatin's vertex count: ``tinbuild.simplify(..., max_points=that count)`` and its max
  error against T (the target: at most 1.05 T).

Then the whole command on the GeoTIFF (``tinbuild dem.tif -o tin.gpkg --z-tolerance T``).

    .venv/bin/python benchmarks/bench_simplify.py                 # 4000 x 4000, T 2 1 0.5
    .venv/bin/python benchmarks/bench_simplify.py -n 1000 -t 1

Prints markdown rows for docs/benchmarks.md. A measurement, not a test.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SOURCE = Path("/work/shared/data/dem/jacksboro_fault_dem_DERIVED.tif")
if not SOURCE.exists():
    SOURCE = REPO / "tests" / "data" / "jacksboro_fault_dem_DERIVED.tif"


def make_dem(n: int, folder: str) -> str:
    import rasterio

    warped = os.path.join(folder, "warped.tif")
    subprocess.run(["gdalwarp", "-q", "-overwrite", "-ts", str(n), str(n), "-r", "cubicspline",
                    "-ot", "Float32", str(SOURCE), warped], check=True)  # fmt: skip
    with rasterio.open(warped) as src:
        data = src.read(1)
    out = os.path.join(folder, f"dem_{n}.tif")
    with rasterio.open(out, "w", driver="GTiff", width=n, height=n, count=1, dtype="float32",
                       transform=rasterio.transform.from_origin(0, n, 1, 1), tiled=True,
                       compress="deflate") as dst:  # fmt: skip
        dst.write(data, 1)
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, default=4000, help="cells a side (default 4000)")
    parser.add_argument("-t", "--tolerances", type=float, nargs="+", default=[2.0, 1.0, 0.5])
    parser.add_argument("--no-cli", action="store_true", help="skip the whole command")
    args = parser.parse_args(argv)

    import rasterio
    from pydelatin import Delatin

    import tinbuild
    from tinbuild.io.read.readers import read_points
    from tinbuild.pipeline import raster_blocks

    with tempfile.TemporaryDirectory(prefix="bench-simplify-") as folder:
        path = make_dem(args.n, folder)
        with rasterio.open(path) as ds:
            dem = ds.read(1)
        xyz = read_points(path).xyz
        lattice = raster_blocks(tinbuild.Job(inputs=[path], outputs=["t.gpkg"], z_tolerance=1))
        z = xyz[:, 2]
        print(f"DEM {args.n} x {args.n} = {xyz.shape[0]:,} cell centres, z {z.min():.1f}.."
              f"{z.max():.1f}; load {os.getloadavg()[0]:.1f}")  # fmt: skip
        tinbuild.simplify(xyz[:20000], z_tolerance=1.0)  # warm the kernels (numba cache)
        print(
            "| T | pydelatin vertices | tinbuild vertices (blocks) | ratio | one order vertices "
            "| pydelatin s | tinbuild s | time ratio | tinbuild RMS | max error at pydelatin's "
            "count (x T) |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|")
        for tol in args.tolerances:
            t0 = time.perf_counter()
            d = Delatin(dem, max_error=tol)
            td = time.perf_counter() - t0
            nd = len(d.vertices)
            t0 = time.perf_counter()
            s = tinbuild.simplify(xyz, z_tolerance=tol, blocks=lattice)
            ts = time.perf_counter() - t0
            g = tinbuild.simplify(xyz, z_tolerance=tol)
            b = tinbuild.simplify(xyz, max_points=nd)
            print(f"| {tol:g} | {nd:,} (max {d.error:.4g}) | {s.kept:,} (max "
                  f"{s.max_error:.4g}) | {s.kept / nd:.3f} | {g.kept:,} | {td:.2f} | {ts:.2f} "
                  f"({s.seconds['greedy']:.2f} greedy) | {ts / td:.2f} | {s.rms_error:.4g} | "
                  f"{b.max_error:.4g} ({b.max_error / tol:.3f}) |", flush=True)  # fmt: skip
        if args.no_cli:
            return
        exe = os.path.join(os.path.dirname(sys.executable), "tinbuild")
        for tol in args.tolerances[:1]:
            out = os.path.join(folder, "tin.gpkg")
            t0 = time.perf_counter()
            subprocess.run([exe, path, "-o", out, "--z-tolerance", str(tol), "--overwrite",
                            "-q"], check=True)  # fmt: skip
            print(f"\nwhole command, --z-tolerance {tol:g} to a GeoPackage: "
                  f"{time.perf_counter() - t0:.2f} s")  # fmt: skip


if __name__ == "__main__":
    main()
