"""Derived rasters benchmark: the DEM plus slope, aspect and hillshade in one pass (--also)
against the DEM alone followed by ``gdaldem slope``, ``gdaldem aspect`` and ``gdaldem
hillshade`` on it.

Same points as benchmarks/bench_dem.py (a smooth surface plus noise on a 10 km square), one
triangulation, then for each grid (1000 x 1000, 4000 x 4000 cells):

- ``write_dem(dem.tif)`` alone (the DEM, tinbuild's default GeoTIFF options);
- ``write_dem(dem.tif, derived=(slope, aspect, hillshade))`` (the DEM and the three siblings);
- ``gdaldem`` x 3 on that DEM, once with gdaldem's defaults (an uncompressed GeoTIFF) and once
  with tinbuild's creation options (tiled, DEFLATE level 1, predictor 3 -- 2 for the Byte
  hillshade --, all CPUs), each a subprocess (its start-up, about 0.05 s, included).

Best of ``--repeat`` (default 2) wall-clock seconds for each.

    /work/venv/bin/python benchmarks/bench_derived.py
    /work/venv/bin/python benchmarks/bench_derived.py -n 100000 --grids 1000

Prints a markdown table for docs/benchmarks.md. A measurement, not a test.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_dem import EXTENT, make_points  # noqa: E402

NAMES = ("slope", "aspect", "hillshade")
TINBUILD_CO = ["TILED=YES", "COMPRESS=DEFLATE", "ZLEVEL=1", "NUM_THREADS=ALL_CPUS"]


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def gdaldem_all(dem: str, folder: str, same_options: bool) -> None:
    for name in NAMES:
        out = os.path.join(folder, f"g_{name}.tif")
        args = ["gdaldem", name, "-q", dem, out]
        if same_options:
            predictor = "2" if name == "hillshade" else "3"
            for co in [*TINBUILD_CO, f"PREDICTOR={predictor}"]:
                args += ["-co", co]
        subprocess.run(args, check=True)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=1_000_000)
    ap.add_argument("--grids", type=int, nargs="+", default=[1000, 4000])
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    if shutil.which("gdaldem") is None:
        sys.exit("gdaldem (gdal-bin) is not installed")

    from tinbuild import triangulate
    from tinbuild.grid import GridSpec
    from tinbuild.io.write.raster_out import write_dem

    pts = make_points(args.n)
    tin = triangulate(pts)
    rows = []
    with tempfile.TemporaryDirectory(prefix="tinbuild-bench-derived-") as folder:
        dem = os.path.join(folder, "dem.tif")
        for side in args.grids:
            grid = GridSpec.from_options(
                points_xy=pts[:, :2],
                res=(EXTENT / side, EXTENT / side),
                bounds=(0.0, 0.0, EXTENT, EXTENT),
                crs="EPSG:32632",
            )
            # warm-up: numba's cache, GDAL's drivers
            write_dem(dem, tin, grid, derived=NAMES, overwrite=True)
            t_dem = best(lambda g=grid: write_dem(dem, tin, g, overwrite=True), args.repeat)
            t_all = best(
                lambda g=grid: write_dem(dem, tin, g, derived=NAMES, overwrite=True),
                args.repeat,
            )
            write_dem(dem, tin, grid, overwrite=True)
            t_gd = best(lambda: gdaldem_all(dem, folder, False), args.repeat)
            t_gd_co = best(lambda: gdaldem_all(dem, folder, True), args.repeat)
            rows.append((side, t_dem, t_all, t_gd, t_gd_co))
            print(f"{side}: dem {t_dem:.2f} all {t_all:.2f} gdaldem {t_gd:.2f} / {t_gd_co:.2f}",
                  file=sys.stderr)  # fmt: skip

    print(
        "| case | DEM alone s | **DEM + 3 siblings s** | siblings' extra s "
        "| gdaldem ×3 (its defaults) s | gdaldem ×3 (tinbuild's options) s "
        "| **DEM + gdaldem ×3 (same options) s** | **speed-up** |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for side, t_dem, t_all, t_gd, t_gd_co in rows:
        print(
            f"| {args.n:,} pts → {side}×{side} | {t_dem:.2f} | **{t_all:.2f}** | "
            f"{t_all - t_dem:.2f} | {t_gd:.2f} | {t_gd_co:.2f} | **{t_dem + t_gd_co:.2f}** | "
            f"**{(t_dem + t_gd_co) / t_all:.1f}×** |"
        )
    print(
        f"\nLoad average after: {os.getloadavg()[0]:.2f} ({os.cpu_count()} cores, shared machine)."
    )


if __name__ == "__main__":
    main()
