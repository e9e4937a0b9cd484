"""DEM benchmark: tinbuild against scipy's LinearNDInterpolator and Debian's ``gdal_grid``.

Two comparisons on the same random points (a smooth surface plus noise on a 10 km square) and
the same grids (1000 x 1000 cells of 10 m, 4000 x 4000 cells of 2.5 m):

1. in-process: ``tinbuild.triangulate`` + ``rasterize`` (float64) against
   ``LinearNDInterpolator(xy, z)`` (Qhull) evaluated at the same cell centres;
2. whole command: ``tinbuild points.csv -o dem.tif --res R --bounds 0 0 10000 10000`` (a
   subprocess, after a warm-up run that fills numba's cache) against
   ``gdal_grid -a linear:radius=0`` on the same CSV (through an OGR VRT) and the same grid.
   Phase seconds of the command come from its ``--report``.

    /work/venv/bin/python benchmarks/bench_dem.py                  # everything (several minutes)
    /work/venv/bin/python benchmarks/bench_dem.py -n 100000 --grids 1000 --no-gdal

Prints markdown tables for docs/benchmarks.md. Run it when the machine is quiet: it is a
measurement, not a test.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import io
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time

# scipy computes one tiny LAPACK solve per simplex (Delaunay.transform): BLAS threads only add
# hand-offs there (measured 2.6 s with one thread vs 3.4 s with two for 100k points), so scipy
# gets its best case. tinbuild uses no BLAS.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from _results import Recorder, add_json_argument  # noqa: E402  (benchmarks/_results.py)

EXTENT = 10_000.0


def make_points(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, EXTENT, n)
    y = rng.uniform(0.0, EXTENT, n)
    z = 300.0 + 80.0 * np.sin(x / 900.0) * np.cos(y / 700.0) + rng.normal(0.0, 0.3, n)
    # the values the CSV will hold, so that both sides of every comparison see the same numbers
    return np.round(np.column_stack([x, y, z]), 3)


def write_csv(path: str, pts: np.ndarray) -> None:
    np.savetxt(path, pts, fmt="%.3f", delimiter=",", header="x,y,z", comments="")


def write_vrt(csv_path: str) -> str:
    layer = os.path.splitext(os.path.basename(csv_path))[0]
    vrt = csv_path[:-4] + ".vrt"
    with open(vrt, "w") as f:
        f.write(
            f"""<OGRVRTDataSource>
  <OGRVRTLayer name="{layer}">
    <SrcDataSource>{csv_path}</SrcDataSource>
    <GeometryType>wkbPoint</GeometryType>
    <GeometryField encoding="PointFromColumns" x="x" y="y" z="z"/>
  </OGRVRTLayer>
</OGRVRTDataSource>
"""
        )
    return vrt


def tinbuild_exe() -> list[str]:
    exe = shutil.which("tinbuild") or os.path.join(os.path.dirname(sys.executable), "tinbuild")
    return [exe] if os.path.exists(exe) else [sys.executable, "-m", "tinbuild.cli.main"]


def timed_run(cmd: list[str], env=None) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr}")
    return wall


def bench_in_process(pts: np.ndarray, cells: int, scipy_max_cells: int) -> dict:
    """tinbuild (triangulate + rasterize) and scipy (Qhull + evaluation) on the same grid.

    scipy's evaluation of more than ``scipy_max_cells`` cells is timed on whole rows evenly
    spread over the grid (``scipy_max_cells`` cells in all) and scaled to the grid; the result
    says so (``evaluate_fraction`` < 1). Evenly spread rows keep the mix of cells near and far
    from the hull representative.
    """
    from scipy.interpolate import LinearNDInterpolator

    import tinbuild
    from tinbuild.grid import GridSpec, cell_centers
    from tinbuild.rasterize import rasterize

    res = EXTENT / cells
    grid = GridSpec.from_options(res=res, bounds=(0.0, 0.0, EXTENT, EXTENT))
    t0 = time.perf_counter()
    tin = tinbuild.triangulate(pts)
    t1 = time.perf_counter()
    ours = rasterize(tin, grid, dtype="float64", nodata=np.nan)
    t2 = time.perf_counter()
    del tin
    gc.collect()
    x, y = cell_centers(grid)
    band = min(grid.height, max(1, scipy_max_cells // grid.width))
    rows = np.unique(np.linspace(0, grid.height - 1, band).round().astype(np.int64))
    y = y[rows]
    fraction = rows.size / grid.height
    t3 = time.perf_counter()
    interp = LinearNDInterpolator(pts[:, :2], pts[:, 2])
    interp.tri.transform  # noqa: B018  (computed lazily on first use: part of the set-up)
    t4 = time.perf_counter()
    X, Y = np.meshgrid(x, y)
    ref = interp(X, Y)
    t5 = time.perf_counter()
    mine = ours[rows]
    both = ~np.isnan(mine) & ~np.isnan(ref)
    maxdiff = float(np.abs(mine[both] - ref[both]).max())
    del ref, X, Y, interp, ours, mine
    gc.collect()
    evaluate = (t5 - t4) / fraction
    return {
        "triangulate": t1 - t0,
        "rasterize": t2 - t1,
        "ours": t2 - t0,
        "qhull": t4 - t3,
        "evaluate": evaluate,
        "evaluate_fraction": fraction,
        "scipy": (t4 - t3) + evaluate,
        "maxdiff": maxdiff,
    }


def ref_env(ref: str) -> dict:
    """The environment that runs another tree's tinbuild (``--ref``: its src or an installed
    site-packages) with this interpreter."""
    path = os.pathsep.join(filter(None, [ref, os.environ.get("PYTHONPATH")]))
    return {**os.environ, "PYTHONPATH": path}


def bench_cli(csv: str, vrt: str, cells: int, tmp: str, gdal: bool, ref=None) -> dict:
    res = EXTENT / cells
    dem = os.path.join(tmp, "dem.tif")
    report = os.path.join(tmp, "report.json")
    args = [csv, "-o", dem, "--res", repr(res), "--bounds", "0", "0", repr(EXTENT), repr(EXTENT),
            "--overwrite", "-q", "--report", report]  # fmt: skip
    wall = timed_run(tinbuild_exe() + args)
    with open(report) as f:
        seconds = json.load(f)["seconds"]
    out = {"cli": wall, "phases": seconds}
    if ref:
        # the same command from the other tree, right after (the same load)
        out["ref"] = timed_run([sys.executable, "-m", "tinbuild.cli.main", *args], ref_env(ref))
    if gdal:
        gdem = os.path.join(tmp, "gdal_grid.tif")
        layer = os.path.splitext(os.path.basename(csv))[0]
        gcmd = [
            "gdal_grid", "-q", "-a", "linear:radius=0", "-zfield", "z", "-l", layer,
            "-txe", "0", repr(EXTENT), "-tye", "0", repr(EXTENT),
            "-outsize", str(cells), str(cells), "-ot", "Float32", "-of", "GTiff", vrt, gdem,
        ]  # fmt: skip
        if os.path.exists(gdem):
            os.unlink(gdem)
        out["gdal_grid"] = timed_run(gcmd)
    return out


def gdal_version() -> str:
    try:
        out = subprocess.run(["gdal_grid", "--version"], capture_output=True, text=True).stdout
    except OSError:
        return "not installed"
    return out.split(",")[0].replace("GDAL ", "").strip() or "unknown"


def best_of(k: int, key: str, fn, *args) -> dict:
    """Run ``fn(*args)`` k times; keep the run with the smallest ``key``, other timings at
    their minimum."""
    runs = [fn(*args) for _ in range(max(1, k))]
    best = dict(min(runs, key=lambda r: r[key]))
    for name in ("scipy", "qhull", "evaluate", "gdal_grid", "ref"):
        if name in best:
            best[name] = min(r[name] for r in runs)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, nargs="+", default=[100_000, 1_000_000])
    parser.add_argument("--grids", type=int, nargs="+", default=[1000, 4000], help="cells a side")
    parser.add_argument("--no-gdal", action="store_true", help="skip gdal_grid")
    parser.add_argument("--no-scipy", action="store_true", help="skip the in-process comparison")
    parser.add_argument("--no-cli", action="store_true", help="skip the command comparison")
    parser.add_argument(
        "--scipy-max-cells",
        type=int,
        default=1_000_000,
        help="time scipy's evaluation on a band of this many cells and scale it (it is slow)",
    )
    parser.add_argument(
        "--repeat", type=int, default=1, help="runs per measurement; the fastest is kept"
    )
    parser.add_argument("--ref", help="also time the command of this tree (its src, or an "
                        "installed site-packages: shipped against native kernels)")  # fmt: skip
    parser.add_argument("--output", help="also write the markdown to this file")
    add_json_argument(parser)
    args = parser.parse_args()
    buffer = io.StringIO()
    recorder = Recorder("dem")
    with contextlib.redirect_stdout(buffer):
        rows_ip, rows_cli = run_all(args)
    if args.json is not None:
        record(recorder, rows_ip, rows_cli, args)
    text = buffer.getvalue()
    sys.stdout.write(text)
    if args.output:
        with open(args.output, "w") as f:
            f.write(text)


def run_all(args) -> tuple[list, list]:
    gdal = not args.no_gdal and shutil.which("gdal_grid") is not None

    import numba

    print(f"# DEM benchmark, {time.strftime('%Y-%m-%d %H:%M')} (best of {args.repeat})")
    print(
        f"\n{platform.node()}: {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} CPUs, numba {numba.__version__} ({numba.get_num_threads()} threads), "
        f"Python {platform.python_version()}, GDAL {gdal_version()} (gdal_grid); "
        f"load average before: {os.getloadavg()[0]:.2f}\n"
    )
    rows_ip, rows_cli = [], []
    with tempfile.TemporaryDirectory(prefix="bench_dem_") as tmp:
        # warm-up: numba's cache, in this process and for the command
        warm = make_points(2000, seed=9)
        warm_csv = os.path.join(tmp, "warm.csv")
        write_csv(warm_csv, warm)
        if not args.no_scipy:
            bench_in_process(warm, 100, args.scipy_max_cells)
        if not args.no_cli:
            bench_cli(warm_csv, write_vrt(warm_csv), 100, tmp, gdal=False, ref=args.ref)
        for n in args.n:
            pts = make_points(n)
            csv = os.path.join(tmp, f"points_{n}.csv")
            write_csv(csv, pts)
            vrt = write_vrt(csv)
            for cells in args.grids:
                label = f"{n:,} pts → {cells}×{cells}"
                if not args.no_scipy:
                    r = best_of(
                        args.repeat, "ours", bench_in_process, pts, cells, args.scipy_max_cells
                    )
                    rows_ip.append((label, r))
                    print(f"in-process {label}: {r}", file=sys.stderr)
                if not args.no_cli:
                    r = best_of(args.repeat, "cli", bench_cli, csv, vrt, cells, tmp, gdal,
                                args.ref)  # fmt: skip
                    rows_cli.append((label, r))
                    print(f"command {label}: {r}", file=sys.stderr)

    if rows_ip:
        print("## In-process: triangulate + rasterize vs LinearNDInterpolator\n")
        print(
            "| case | tinbuild triangulate s | rasterize s | **tinbuild total s** | "
            "scipy Qhull + transform s | scipy evaluate s | **scipy total s** | **speed-up** | "
            "rasterize vs evaluate | max abs diff |"
        )
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        for label, r in rows_ip:
            approx = "≈" if r["evaluate_fraction"] < 1 else ""
            print(
                f"| {label} | {r['triangulate']:.2f} | {r['rasterize']:.2f} | **{r['ours']:.2f}** "
                f"| {r['qhull']:.2f} | {approx}{r['evaluate']:.2f} | "
                f"**{approx}{r['scipy']:.2f}** | "
                f"**{r['scipy'] / r['ours']:.1f}×** | {r['evaluate'] / r['rasterize']:.0f}× | "
                f"{r['maxdiff']:.1e} |"
            )
        if any(r["evaluate_fraction"] < 1 for _, r in rows_ip):
            print(
                "\n≈: scipy's evaluation timed on whole rows evenly spread over the grid "
                f"({args.scipy_max_cells:,} cells) and scaled to the whole grid; its max abs diff "
                "is over those rows."
            )
    if rows_cli:
        print("\n## Whole command: `tinbuild points.csv -o dem.tif`", end="")
        print(" vs `gdal_grid -a linear:radius=0`")
        print()
        print(
            "| case | **tinbuild s** | read s | sort+sweep+flips s | rasterize s | write s | "
            "other s | **gdal_grid s** | **speed-up** |"
            + (" --ref s | this / --ref |" if args.ref else "")
        )
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|" + ("---:|---:|" if args.ref else ""))
        for label, r in rows_cli:
            p = r["phases"]
            tri = p.get("sort", 0) + p.get("sweep", 0) + p.get("flips", 0)
            # the report's phases: "rasterize" is the DEM kernel, "write" the rest of the DEM
            # writer (triangle tables, GDAL compression and I/O not overlapped by the kernel)
            ras = p.get("rasterize", 0.0)
            write = p.get("write", 0.0)
            phases = p.get("read", 0) + tri + p.get("trim", 0) + ras + write
            other = r["cli"] - phases
            g = r.get("gdal_grid")
            gtxt = f"**{g:.2f}**" if g else "–"
            sp = f"**{g / r['cli']:.1f}×**" if g else "–"
            read = p.get("read", 0.0)
            rtxt = f" {r['ref']:.2f} | {r['cli'] / r['ref']:.3f} |" if r.get("ref") else ""
            print(
                f"| {label} | **{r['cli']:.2f}** | {read:.2f} | {tri:.2f} | {ras:.2f} | "
                f"{write:.2f} | {other:.2f} | {gtxt} | {sp} |{rtxt}"
            )
        print(
            "\n`sort+sweep+flips` is the triangulation (the lead's engine); `rasterize` the DEM "
            "kernel (it runs while GDAL compresses the previous window in another thread, so the "
            "two share the 2 cores); `write` the rest of the DEM writer (triangle tables, GDAL "
            "compression and I/O not hidden behind the kernel). `other` is the command's wall "
            "time outside its phases: interpreter start, imports (numba, GDAL), loading numba's "
            "cache, duplicate handling, the grid."
        )
    print(f"\nLoad average after: {os.getloadavg()[0]:.2f} (2 cores, shared machine).")
    return rows_ip, rows_cli


def record(recorder, rows_ip, rows_cli, args) -> None:
    """The two tables as data (benchmarks/_results.py)."""
    for label, r in rows_cli:
        p = r["phases"]
        tri = p.get("sort", 0) + p.get("sweep", 0) + p.get("flips", 0)
        recorder.add("command", label, "tinbuild", r["cli"], ref="gdal_grid",
                     read_s=p.get("read"), triangulate_s=tri,
                     rasterize_s=p.get("rasterize"), write_s=p.get("write"))  # fmt: skip
        if r.get("gdal_grid"):
            recorder.add("command", label, "gdal_grid", r["gdal_grid"], ref="gdal_grid")
        if r.get("ref"):
            recorder.add("command", label, "tinbuild_ref", r["ref"], ref="gdal_grid",
                         tree=args.ref)  # fmt: skip
    for label, r in rows_ip:
        recorder.add("in-process", label, "tinbuild", r["ours"], ref="scipy",
                     triangulate_s=r["triangulate"], rasterize_s=r["rasterize"],
                     max_abs_diff=r["maxdiff"])  # fmt: skip
        recorder.add("in-process", label, "scipy", r["scipy"], ref="scipy",
                     scaled_from_part=r["evaluate_fraction"] < 1)  # fmt: skip
    recorder.save(args.json or None, note=f"Best of {args.repeat}.")


if __name__ == "__main__":
    main()
