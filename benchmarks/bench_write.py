"""Benchmark of the vector TIN writers (tinbuild.io.write.vector_out.write_tin).

Builds a TIN of N uniformly random points (tinbuild.triangulate), then writes it to each
format and prints a markdown table with the seconds per phase as write_tin reports them
(attributes, geometry, write, total) and the triangles per second of the whole call. For
comparison it also times pyogrio's vectorised raw writer (GDAL) on the same shapefile data.

    python benchmarks/bench_write.py                 # 1M points, .shp and .gpkg
    python benchmarks/bench_write.py -n 200000 -f shp gpkg fgb geojson --gdal-shp

Writes into a temporary folder next to the system's temp dir and removes it at the end.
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


def _gdal_shapefile(path, tin, columns):
    """The same triangles and attributes written by pyogrio.raw.write (one GDAL feature each)."""
    import pyogrio.raw

    from tinbuild.io.write.vector_out import _polygon_wkb

    geometry = _polygon_wkb(tin.points, tin.triangles, True)
    t0 = time.perf_counter()
    pyogrio.raw.write(
        path,
        geometry,
        list(columns.values()),
        list(columns.keys()),
        driver="ESRI Shapefile",
        geometry_type="Polygon Z",
        crs="EPSG:32631",
    )
    return time.perf_counter() - t0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, default=1_000_000, help="number of points")
    parser.add_argument(
        "-f", "--formats", nargs="+", default=["shp", "gpkg"], help="extensions to write"
    )
    parser.add_argument("--gdal-shp", action="store_true", help="also time pyogrio on .shp")
    parser.add_argument("--repeat", type=int, default=1, help="runs per format (best is shown)")
    args = parser.parse_args(argv)

    import tinbuild
    from tinbuild.attributes import attribute_table
    from tinbuild.io.write.vector_out import write_tin

    rng = np.random.default_rng(20261213)
    n = args.n
    pts = np.column_stack(
        [rng.uniform(500000, 510000, n), rng.uniform(5.6e6, 5.61e6, n), rng.uniform(0, 300, n)]
    )
    t0 = time.perf_counter()
    tin = tinbuild.triangulate(pts)
    t_tri = time.perf_counter() - t0
    n_tri = len(tin.triangles)

    # warm the numba caches (first import of the kernels) outside the timings
    small = tinbuild.triangulate(pts[:200])
    folder = tempfile.mkdtemp(prefix="tinbuild-bench-write-")
    try:
        for ext in args.formats:
            write_tin(os.path.join(folder, f"warm.{ext}"), small, crs="EPSG:32631")

        rows = []
        for ext in args.formats:
            best = None
            for r in range(args.repeat):
                out = os.path.join(folder, f"tin.{ext}")
                t0 = time.perf_counter()
                info = write_tin(out, tin, crs="EPSG:32631", overwrite=True)
                wall = time.perf_counter() - t0
                if best is None or wall < best[0]:
                    best = (wall, info)
                del r
            wall, info = best
            s = info["seconds"]
            size = sum(
                os.path.getsize(os.path.join(folder, f))
                for f in os.listdir(folder)
                if f.startswith("tin.")
            )
            layers = ", ".join(f"{k} {v:,}" for k, v in info["features"].items())
            rows.append(
                (f"`.{ext}` (tinbuild)", layers, s["attributes"], s["geometry"], s["write"], wall,
                 n_tri / wall, size / 1e6)
            )  # fmt: skip
            for f in os.listdir(folder):
                if f.startswith("tin."):
                    os.remove(os.path.join(folder, f))
        if args.gdal_shp:
            columns = attribute_table(
                tin.points, tin.triangles, tin.neighbors, np.arange(n_tri, dtype=np.int32)
            )
            out = os.path.join(folder, "gdal.shp")
            wall = _gdal_shapefile(out, tin, columns)
            rows.append(
                ("`.shp` (pyogrio.raw.write)", f"triangles {n_tri:,}", float("nan"),
                 float("nan"), wall, wall, n_tri / wall, float("nan"))
            )  # fmt: skip
    finally:
        shutil.rmtree(folder, ignore_errors=True)

    print(
        f"## Vector TIN writers ({datetime.date.today()}, {platform.machine()}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()})\n"
    )
    print(f"{n:,} random points -> {n_tri:,} triangles (triangulate: {t_tri:.2f} s)\n")
    print(
        "| output | features | attributes s | geometry s | write s | total s | triangles/s | MB |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for name, layers, a, g, w, total, rate, mb in rows:
        print(
            f"| {name} | {layers} | {a:.2f} | {g:.2f} | {w:.2f} | {total:.2f} "
            f"| {rate:,.0f} | {mb:,.0f} |"
        )
    print(
        "\nFor `.shp` the geometry (.shp/.shx records) is built in a second thread while the "
        ".dbf is formatted, so `geometry` overlaps `write`; `write` is the wall time of both."
    )


if __name__ == "__main__":
    main()
