"""Benchmark of the triangulation engine against its peers, in one session, side by side.

    python benchmarks/bench_engine.py [--quick] [--out FILE.md]

Each (tool, data set) runs in a fresh subprocess so that peak memory is its own: the data are
made (or read) first, the tool is warmed up on 30,000 points, then one timed call runs while a
thread samples the resident set size every millisecond; "memory added" is the peak during the
call minus the RSS before it, on the first call. Times are wall-clock seconds of one call (best
of ``--repeat``).

Peers: Shewchuk's Triangle (``triangle``, exact), CGAL 6 (``cgal``: its
``Delaunay_triangulation_2``, exact predicates, one thread; the insert of a list of
``Point_2`` is timed, not the making of the Python point objects), scipy.spatial.Delaunay
(Qhull, default options: not exact, see docs/benchmarks.md) and startinpy (robust predicates,
snap tolerance 1 mm by default). At 10M points only tinbuild (two threads and one),
Triangle and CGAL run (the others take minutes). ``tinbuild_1thread`` is one thread (the
strips swept one after the other): what a tile of the batch modes runs. ``--strips-ablation``
adds ``tinbuild_nostrips`` and ``tinbuild_nostrips_1thread``: the same without the strips
(kernels/strips.py), i.e. the two half sweeps and the single sweep over all points, for a
before/after in one run. ``--ref SRC`` adds ``tinbuild_ref`` and ``tinbuild_ref_1thread``:
the engine of another source tree (``SRC`` on PYTHONPATH, e.g. a worktree of an earlier
commit's ``src``), for a before/after of an engine change in one run; ``--tools`` keeps only
the tools named (e.g. ``--tools tinbuild tinbuild_1thread triangle cgal``, without the
minutes of scipy and startinpy). Also: the paper's Table 1 on real terrain sets, and the numba
start-up cost with a cold and a warm cache.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from _results import Recorder, add_json_argument  # benchmarks/_results.py

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
if not SHARED.exists():
    SHARED = Path(os.environ.get("TINBUILD_SHARED_DATA", "/work/shared/data"))

PAPER_TABLE1 = [  # Chen & Huang, Table 1: points, min, max, average comparisons, seconds (2007)
    (11297, 2, 68, 3.995, 0.5),
    (22685, 2, 135, 3.998, 0.9),
    (37794, 3, 221, 3.999, 1.6),
    (56770, 3, 338, 3.999, 2.7),
    (113613, 2, 678, 3.999, 5.7),
    (227121, 2, 1359, 3.999, 11.4),
]


# --- data sets ------------------------------------------------------------------------------


def _dem_points(name):
    """Cell centres of a real DEM as x, y, z points (nodata cells left out)."""
    import rasterio

    with rasterio.open(SHARED / "dem" / name) as src:
        z = src.read(1).astype(float)
        rows, cols = (
            np.nonzero(z != src.nodata)
            if src.nodata is not None
            else np.indices(z.shape).reshape(2, -1)
        )
        xs, ys = rasterio.transform.xy(src.transform, rows, cols)
        return np.column_stack((xs, ys, z[rows, cols]))


def _lidar(name):
    import laspy

    las = laspy.read(SHARED / "lidar" / name)
    return np.column_stack((las.x, las.y, las.z))


def terrain_pool():
    """The real terrain points the Table 1 sizes are drawn from: the cell centres of two 3"
    DEMs (Jacksboro fault, Tennessee: 138,632; Fort Worth, Texas: 131,753), in degrees."""
    return np.vstack(
        (_dem_points("jacksboro_fault_dem_DERIVED.tif"), _dem_points("pysheds_dem.tif"))
    )


def dataset(name):
    r = np.random.default_rng(12345)
    if name == "uniform_100k":
        return r.random((100_000, 2))
    if name == "uniform_1M":
        return r.random((1_000_000, 2))
    if name == "uniform_10M":
        return r.random((10_000_000, 2))
    if name == "utm_10M":
        return r.random((10_000_000, 2)) * 3162.0 + [500000.0, 4000000.0]
    if name == "utm_1M":
        return r.random((1_000_000, 2)) * 1000.0 + [500000.0, 4000000.0]
    if name == "jittered_grid_1M":
        g = np.arange(1000.0)
        gx, gy = np.meshgrid(g, g)
        pts = np.column_stack((gx.ravel(), gy.ravel()))
        return pts + r.uniform(-0.25, 0.25, pts.shape)
    if name == "exact_grid_316":
        g = np.arange(316.0)
        gx, gy = np.meshgrid(g, g)
        return np.column_stack((gx.ravel(), gy.ravel()))
    if name == "autzen_lidar":
        return _lidar("autzen_trim.laz")
    if name.startswith("terrain_"):
        n = int(name.split("_")[1])
        pool = terrain_pool()
        return pool[np.sort(r.choice(len(pool), n, replace=False))]
    raise SystemExit(f"unknown data set {name}")


DATASETS = [
    "uniform_100k",
    "uniform_1M",
    "utm_1M",
    "jittered_grid_1M",
    "exact_grid_316",
    "autzen_lidar",
    "uniform_10M",
    "utm_10M",
]
QUICK_DATASETS = ["uniform_100k", "exact_grid_316", "autzen_lidar"]
TOOLS = ["tinbuild", "tinbuild_1thread", "triangle", "cgal", "scipy", "startinpy"]
BIG_TOOLS = ["tinbuild", "tinbuild_1thread", "triangle", "cgal"]  # the 10M sets


ABLATION = ["tinbuild_nostrips", "tinbuild_nostrips_1thread"]  # --strips-ablation


REF = ["tinbuild_ref", "tinbuild_ref_1thread"]  # --ref SRC


def tools_for(name, ablation=False, ref=False, only=None):
    tools = BIG_TOOLS if name.endswith("10M") else TOOLS
    extra = (ABLATION if ablation else []) + (REF if ref else [])
    tools = tools[:2] + extra + tools[2:]
    return [t for t in tools if only is None or t in only or (t in extra and "tinbuild" in only)]


# --- one measurement in this process ---------------------------------------------------------


def _rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


class PeakRSS:
    def __enter__(self):
        self.base = _rss()
        self.peak = self.base
        self._stop = False
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()
        return self

    def _run(self):
        while not self._stop:
            self.peak = max(self.peak, _rss())
            time.sleep(0.001)

    def __exit__(self, *exc):
        self._stop = True
        self._t.join()
        self.peak = max(self.peak, _rss())


def prepare(tool, pts):
    """What a tool's timed call takes, made before the clock starts (CGAL: the Point_2 list)."""
    if tool == "cgal":
        from CGAL.CGAL_Kernel import Point_2

        return [Point_2(x, y) for x, y in pts[:, :2].tolist()]
    return pts


def run_tool(tool, pts):
    if tool == "cgal":
        from CGAL.CGAL_Triangulation_2 import Delaunay_triangulation_2

        dt = Delaunay_triangulation_2()
        dt.insert(pts)  # pts: the list of Point_2 made by prepare()
        return {
            "triangles": dt.number_of_faces(),
            "vertices": dt.number_of_vertices(),
            "keep": dt,
        }
    xy = np.ascontiguousarray(pts[:, :2])
    if tool.startswith("tinbuild_nostrips"):
        import tinbuild.tin

        tinbuild.tin.STRIPS_MIN_POINTS = 1 << 62  # the engine before the strips
        tool = tool.replace("_nostrips", "") or "tinbuild"
    if tool in ("tinbuild", "tinbuild_1thread", "tinbuild_paper"):
        import tinbuild

        if tool == "tinbuild_paper":  # the paper's algorithm exactly: one sweep, point by point
            tin = tinbuild.triangulate(pts, threads=1, join_runs=False)
        else:
            tin = tinbuild.triangulate(pts, threads=1 if tool == "tinbuild_1thread" else None)
        s = tin.stats
        return {
            "triangles": s.triangles,
            "vertices": s.points,
            "stats": s.as_dict(),
            "keep": tin,
        }
    if tool == "triangle":
        import triangle

        out = triangle.triangulate({"vertices": xy})
        t = out["triangles"]
        return {"triangles": len(t), "vertices": len(np.unique(t)), "keep": out}
    if tool == "scipy":
        from scipy.spatial import Delaunay

        d = Delaunay(xy)
        return {"triangles": len(d.simplices), "vertices": len(np.unique(d.simplices)), "keep": d}
    if tool == "startinpy":
        import startinpy

        dt = startinpy.DT()
        dt.insert(pts if pts.shape[1] == 3 else np.column_stack((xy, np.zeros(len(xy)))))
        tri = dt.triangles
        return {"triangles": len(tri), "vertices": dt.number_of_vertices(), "keep": dt}
    raise SystemExit(f"unknown tool {tool}")


def worker(tool, name, repeat):
    pts = prepare(tool, dataset(name))
    # import and warm up: 30,000 points, so that tinbuild runs (and loads) its compiled
    # kernels, the strips' among them, before the measured call (below about a thousand
    # points it runs them as plain Python and never imports numba, see tinbuild._jit)
    run_tool(tool, prepare(tool, np.random.default_rng(0).random((30_000, 2))))
    best = None
    first_mb = None
    for _ in range(repeat):
        with PeakRSS() as mem:
            t0 = time.perf_counter()
            res = run_tool(tool, pts)
            dt = time.perf_counter() - t0
        res.pop("keep")
        res["seconds"] = dt
        if first_mb is None:  # later calls reuse the pages the first one freed
            first_mb = (mem.peak - mem.base) / 2**20
        if best is None or dt < best["seconds"]:
            best = res
        del res
    best["added_mb"] = first_mb
    best["points_in"] = len(pts)
    del pts
    print(json.dumps(best))


def measure(tool, name, repeat, ref=None):
    env = None
    if tool.startswith("tinbuild_ref"):  # the same worker, another tree's tinbuild first
        env = {
            **os.environ,
            "PYTHONPATH": os.pathsep.join(filter(None, [ref, os.environ.get("PYTHONPATH")])),
        }
        tool = tool.replace("_ref", "")
    cmd = [sys.executable, __file__, "--worker", tool, name, "--repeat", str(repeat)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=1800, env=env)
    if p.returncode != 0:
        return {"error": (p.stderr.strip().splitlines() or ["failed"])[-1][:120]}
    return json.loads(p.stdout.strip().splitlines()[-1])


def startup():
    """Seconds for the first triangulate() in a fresh process: cold and warm numba cache."""
    code = (
        "import time; t0 = time.perf_counter(); import numpy as np, tinbuild; "
        "tinbuild.triangulate(np.random.default_rng(0).random((20, 2))).verify(); "
        "print(time.perf_counter() - t0)"
    )
    base = (
        "import time; t0 = time.perf_counter(); import numpy as np; "
        "np.random.default_rng(0).random((20, 2)); print(time.perf_counter() - t0)"
    )
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        run = lambda c: float(  # noqa: E731
            subprocess.run(
                [sys.executable, "-c", c], capture_output=True, text=True, env=env, check=True
            ).stdout.split()[-1]
        )
        out["numpy_import"] = run(base)
        out["cold"] = run(code)
        out["warm"] = min(run(code) for _ in range(3))
    return out


# --- report ---------------------------------------------------------------------------------


def table1(rows):
    lines = [
        "| points | min | max | average | seconds | flips / point | paper: min | max | average "
        "| seconds (2007) |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for (n, pmin, pmax, pavg, psec), r in zip(PAPER_TABLE1, rows, strict=True):
        s = r["stats"]
        lines.append(
            f"| {n:,} | {s['comparisons_min']} | {s['comparisons_max']:,} | "
            f"{s['comparisons_avg']:.3f} | {r['seconds']:.3f} | {s['flips'] / s['points']:.1f} | "
            f"{pmin} | {pmax:,} | {pavg} | {psec} |"
        )
    return "\n".join(lines)


def peers_table(results, datasets):
    lines = [
        "| data | points | tool | seconds | × Triangle | × CGAL | memory added (MB) | triangles | "
        "vertices used |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name in datasets:
        ref = results.get((name, "triangle"), {}).get("seconds")
        cg = results.get((name, "cgal"), {}).get("seconds")
        for tool in [t for d, t in results if d == name]:
            r = results[(name, tool)]
            if "error" in r:
                lines.append(f"| {name} | | {tool} | failed: {r['error']} | | | | | |")
                continue
            ratio = f"{r['seconds'] / ref:.2f}" if ref else ""
            ratio += f" | {r['seconds'] / cg:.2f}" if cg else " | "
            lines.append(
                f"| {name} | {r['points_in']:,} | {tool} | {r['seconds']:.3f} | {ratio} | "
                f"{r['added_mb']:.0f} | {r['triangles']:,} | {r['vertices']:,} |"
            )
    return "\n".join(lines)


def stats_table(results, datasets):
    lines = [
        "| data | duplicates merged | hull vertices | comparisons min / max / avg | flips / point "
        "| flip tests / point | sort s | sweep + flips s |",
        "|---|---:|---:|---|---:|---:|---:|---:|",
    ]
    for name in datasets:
        r = results.get((name, "tinbuild"), {"error": "not run"})
        if "error" in r:
            continue
        s = r["stats"]
        n = s["points"]
        lines.append(
            f"| {name} | {s['duplicates_merged']:,} | {s['hull_vertices']:,} | "
            f"{s['comparisons_min']} / {s['comparisons_max']:,} / {s['comparisons_avg']:.3f} | "
            f"{s['flips'] / n:.2f} | {s['flip_tests'] / n:.2f} | {s['seconds_sort']:.3f} | "
            f"{s['seconds_sweep'] + s['seconds_flips']:.3f} |"
        )
    return "\n".join(lines)


def record(recorder, results, a) -> None:
    """The peers' table as data (benchmarks/_results.py): each tool against Triangle."""
    for (name, tool), r in results.items():
        recorder.add("triangulation", name, tool, r.get("seconds"), ref="triangle",
                     memory_mb=r.get("added_mb"), points=r.get("points_in"),
                     triangles=r.get("triangles"),
                     **({"error": r["error"]} if "error" in r else {}))  # fmt: skip
    recorder.save(a.json or None, note=f"Best of {a.repeat} for tinbuild (slow peers: one call).")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--worker", nargs=2)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out")
    ap.add_argument("--data", nargs="+", help="only these data sets (e.g. uniform_10M utm_10M)")
    ap.add_argument("--no-extras", action="store_true", help="skip Table 1 and the start-up")
    ap.add_argument(
        "--strips-ablation", action="store_true", help="also tinbuild without the strips"
    )
    ap.add_argument("--ref", help="also tinbuild_ref*: the tinbuild of this source tree (its src)")
    ap.add_argument("--tools", nargs="+", help="only these tools (e.g. tinbuild triangle cgal)")
    add_json_argument(ap)
    a = ap.parse_args()
    recorder = Recorder("engine")
    if a.worker:
        worker(*a.worker, a.repeat)
        return
    datasets = a.data or (QUICK_DATASETS if a.quick else DATASETS)
    results = {}
    for name in datasets:
        for tool in tools_for(name, a.strips_ablation, bool(a.ref), a.tools):
            # the slow peers once: they are 5 to 60 times slower, one call is precise enough
            reps = a.repeat if tool in BIG_TOOLS + ABLATION + REF else 1
            results[(name, tool)] = measure(tool, name, reps, a.ref)
            print(name, tool, results[(name, tool)].get("seconds"), file=sys.stderr)
    if a.json is not None:
        record(recorder, results, a)
    if a.no_extras:
        load = os.getloadavg()[0]
        text = (
            f"Run {datetime.date.today()} on {platform.machine()}, {os.cpu_count()} cores, "
            f"load average after {load:.2f}; best of {a.repeat}, each tool in its own process.\n\n"
            f"{peers_table(results, datasets)}\n\n{stats_table(results, datasets)}\n"
        )
        print(text)
        if a.out:
            Path(a.out).write_text(text)
        return
    sizes = [n for n, *_ in PAPER_TABLE1]
    t1 = [measure("tinbuild_paper", f"terrain_{n}", a.repeat) for n in sizes]
    t1_default = [measure("tinbuild", f"terrain_{n}", a.repeat) for n in sizes]
    st = startup()
    load = os.getloadavg()
    doc = [
        f"Run {datetime.date.today()} on {platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, load average before the run {load[0]:.2f}.",
        "",
        f"### Against the peers (one call, best of {a.repeat}; each tool in its own process)",
        "",
        peers_table(results, datasets),
        "",
        "### tinbuild's statistics on the same data",
        "",
        stats_table(results, datasets),
        "",
        "### The paper's Table 1 on real terrain",
        "",
        'Random subsets (without replacement) of the cell centres of two real 3" DEMs '
        "(`dem/jacksboro_fault_dem_DERIVED.tif`, 138,632 cells, and `dem/pysheds_dem.tif`, "
        "131,753 cells, in degrees), at the paper's six sizes; comparisons are hull-edge "
        "orientation tests per inserted point. Run as the paper does: one sweep, every point "
        "joined on its own (`threads=1, join_runs=False`).",
        "",
        table1(t1),
        "",
        "The same sets with tinbuild's defaults (two half sweeps; grid columns joined as vertical "
        "runs, whose points are left out of the per-point comparisons):",
        "",
        "| points | seconds | flips / point | vertical runs | points in runs |",
        "|---:|---:|---:|---:|---:|",
        *[
            f"| {r['stats']['points']:,} | {r['seconds']:.3f} | "
            f"{r['stats']['flips'] / r['stats']['points']:.1f} | "
            f"{r['stats']['vertical_runs']:,} | {r['stats']['run_points']:,} |"
            for r in t1_default
        ],
        "",
        "### Start-up (first `triangulate` + `verify` in a fresh process)",
        "",
        "| numpy import alone | cold numba cache (compile) | warm cache |",
        "|---:|---:|---:|",
        f"| {st['numpy_import']:.2f} s | {st['cold']:.2f} s | {st['warm']:.2f} s |",
    ]
    text = "\n".join(doc) + "\n"
    print(text)
    if a.out:
        Path(a.out).write_text(text)


if __name__ == "__main__":
    main()
