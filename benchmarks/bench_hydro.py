"""Benchmark of hydro-flattening, volumes and the DXF export (issue 24 items 3-5).

N points on a synthetic terrain with a lake (a depression holding a flat water surface where
noisy water returns lie) and a mound; a lake polygon with an island and a mound polygon. Each
case is one tinbuild.run(Job(...)) writing a TIN GeoPackage (or the export named), best of
--repeat after a warm-up that loads the kernels; the table gives seconds and the ratio to the
plain run of the same points in the same process (the overhead of the option), and the steps
the option adds (their own seconds from Result.seconds).

    python benchmarks/bench_hydro.py              # 1M points
    python benchmarks/bench_hydro.py -n 200000 --repeat 3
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

CRS = "EPSG:32631"
X0, Y0 = 500_000.0, 5_600_000.0


def terrain(n, seed=7):
    """Points over 1000 x 1000 m: rolling ground, a lake around (300, 600) whose returns are
    noisy water at 20 m, a mound around (700, 300)."""
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(0, 1000, n), rng.uniform(0, 1000, n)
    z = 30 + 5 * np.sin(x / 90) * np.cos(y / 70) + 0.01 * x
    lake = np.hypot((x - 300) / 180, (y - 600) / 120)
    z = np.where(lake < 1, 20 + rng.normal(0, 0.3, n), z + 8 * np.exp(-(lake**2)))
    mound = np.hypot(x - 700, y - 300)
    z = z + np.clip(15 - mound / 8, 0, None)
    return np.column_stack([np.round(x + X0, 3), np.round(y + Y0, 3), np.round(z, 3)])


def polygons(folder):
    import fiona
    import shapely
    from shapely.geometry import mapping

    t = np.linspace(0, 2 * np.pi, 240, endpoint=False)
    shore = np.column_stack([X0 + 300 + 175 * np.cos(t), Y0 + 600 + 117 * np.sin(t)])
    island = np.column_stack([X0 + 320 + 30 * np.cos(t), Y0 + 610 + 20 * np.sin(t)])
    lake = shapely.Polygon(shore, [island])
    mound = shapely.Point(X0 + 700, Y0 + 300).buffer(130, 32)
    paths = {}
    for name, geom, props in (("water", lake, {"level": 21.0}), ("piles", mound, {"level": 0.0})):
        path = os.path.join(folder, f"{name}.gpkg")
        schema = {"geometry": "Polygon", "properties": {"level": "float"}}
        with fiona.open(path, "w", driver="GPKG", schema=schema, crs=CRS) as f:
            f.write({"geometry": mapping(geom), "properties": props})
        paths[name] = path
    return paths


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, default=1_000_000, help="number of points")
    parser.add_argument("--repeat", type=int, default=1, help="runs per case (best is shown)")
    args = parser.parse_args(argv)

    from tinbuild import Job, run

    folder = tempfile.mkdtemp(prefix="tinbuild-bench-hydro-")
    try:
        xyz = terrain(args.n)
        paths = polygons(folder)
        base_tif = os.path.join(folder, "base.tif")
        run(Job(points=xyz, crs=CRS, outputs=[base_tif], res=5))
        gpkg = os.path.join(folder, "t.gpkg")
        cases = [
            ("plain: -o t.gpkg", dict(outputs=[gpkg])),
            ("--flatten (level from the shore)", dict(outputs=[gpkg], flatten=paths["water"])),
            ("--flatten --flatten-z level", dict(outputs=[gpkg], flatten=paths["water"],
                                                 flatten_z="level")),
            ("--base 25", dict(outputs=[gpkg], base=25.0)),
            ("--base base.tif (5 m cells)", dict(outputs=[gpkg], base=base_tif)),
            ("--base 25 --volume-areas (1 mound)", dict(outputs=[gpkg], base=25.0,
                                                       volume_areas=paths["piles"])),
            ("-o t.dxf (instead of t.gpkg)", dict(outputs=[os.path.join(folder, "t.dxf")])),
            ("-o t.obj (instead of t.gpkg)", dict(outputs=[os.path.join(folder, "t.obj")])),
        ]  # fmt: skip
        small = xyz[:: max(1, len(xyz) // 2000)]
        for _, spec in cases:  # warm-up: every kernel compiled or loaded from the cache
            run(Job(points=small, crs=CRS, overwrite=True, kernels="numba", **spec))
        rows = []
        for label, spec in cases:
            best, result = None, None
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                result = run(Job(points=xyz, crs=CRS, overwrite=True, **spec))
                wall = time.perf_counter() - t0
                best = wall if best is None else min(best, wall)
            extra = {k: v for k, v in result.seconds.items() if k in ("volume",)}
            note = ""
            if result.flatten is not None:
                f = result.flatten.as_dict()
                level = f["water_bodies"][0]["level"]
                note = f"{f['points_dropped']} points dropped, level {level:.3f}"
            if result.volume is not None:
                note = f"cut {result.volume.total.cut:.0f}, fill {result.volume.total.fill:.0f}"
            rows.append((label, best, extra, note))
        plain = rows[0][1]
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
        print(f"Hydro benchmark run {datetime.datetime.now():%Y-%m-%d %H:%M} (best of "
              f"{args.repeat}); {platform.machine()}, {os.cpu_count()} CPUs, Python "
              f"{platform.python_version()}; load average after: {load:.2f}\n")  # fmt: skip
        print(f"{args.n:,} points (a lake of noisy water returns, a mound), {CRS}\n")
        print("| case | s | × plain | its own step | |")
        print("|---|---:|---:|---|---|")
        for label, wall, extra, note in rows:
            own = ", ".join(f"{k} {v:.2f} s" for k, v in extra.items())
            print(f"| {label} | {wall:.2f} | {wall / plain:.2f} | {own} | {note} |")
    finally:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
