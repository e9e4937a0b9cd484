"""Tiles against one big run (issue 12, item 7): a synthetic lidar collection in LAZ files, the
merged one-TIN command and the tiled ``--each -j 2`` command on the same files, each in its own
process: wall time, peak RSS of the largest process, and every DEM cell compared.

    /work/venv/bin/python benchmarks/bench_tiles.py                    # 20M points, 16 files
    /work/venv/bin/python benchmarks/bench_tiles.py --points 100e6 --files 64 --no-merged
    /work/venv/bin/python benchmarks/bench_tiles.py --data /big/disk/coll --keep
    /work/venv/bin/python benchmarks/bench_tiles.py --points 4e6 --dask     # + a users' cluster
    # half a billion points (issue 22 item 4; ~13 GB of bins, ~3 GB of LAZ; not in CI):
    /work/venv/bin/python benchmarks/bench_tiles.py --points 500e6 --files 400 --no-merged \
        --mosaic --data /work/bench/c500m --keep --json benchmarks/results/tiles_500m.json

The collection (deterministic, not committed) is generated into ``--data`` (default: a new
temporary folder, removed afterwards unless ``--keep``; an existing collection of the same size
there is reused): ``--files`` square LAZ files (a square number of them) of uniformly random
points on a terrain of summed sines with centimetre noise, quantised to 1 cm, with points
every metre along the collection's outer border (its convex hull is its box, as a survey's
clipped tiles have it). The DEM is 1 m, ``--tap``.

Each command runs as a subprocess (``python -m tinbuild.cli.main``, the sources this script
imports); its peak RSS is the largest resident set of any single process of its tree
(psutil, polled every 50 ms), the wall time is the subprocess's. The tiled DEMs are read back
into the merged DEM's grid: every cell equal (bit for bit, float32) and the nodata pattern
equal. Prints a markdown table with the ratios tiled / merged, and each run's throughput:
points per second of wall time per core of the machine (``points / wall / cores``).

``--dask`` also runs the tiled command on a Dask cluster started as users start it: ``dask
scheduler`` and two ``dask worker`` commands of one thread each (their memory sampled with the
command's); its DEMs must equal the local run's bit for bit. ``--mosaic`` adds ``--mosaic
mosaic.vrt`` to the tiled command.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from _results import Recorder, add_json_argument  # benchmarks/_results.py

ORIGIN = (500_000.0, 5_200_000.0)
DENSITY = 5.0  # points per m²
SCALE = 0.01  # the LAS scale: 1 cm


def terrain(x, y):
    """Hills, valleys and a ridge (metres), from summed sines of the offsets from ORIGIN."""
    u, v = x - ORIGIN[0], y - ORIGIN[1]
    return (
        200.0
        + 40.0 * np.sin(u / 730.0) * np.cos(v / 510.0)
        + 12.0 * np.sin(u / 97.0 + 0.3 * np.sin(v / 61.0))
        + 4.0 * np.cos((u + v) / 23.0)
        + 0.7 * np.sin(u / 3.1) * np.sin(v / 4.3)
    )


def _layout(points: float, files: int) -> tuple[int, float]:
    """(files per side, side of one file in m) for ``points`` at DENSITY."""
    k = math.isqrt(files)
    if k * k != files:
        raise SystemExit(f"--files must be a square number, not {files}")
    side = math.sqrt(points / files / DENSITY)
    return k, float(math.ceil(side))


def generate(folder: str, points: float, files: int, seed: int = 2024) -> list[str]:
    """The collection's LAZ files in ``folder`` (reused when already there with this size)."""
    import laspy

    k, side = _layout(points, files)
    total = k * side
    paths = [os.path.join(folder, f"tile_{i:02d}_{j:02d}.laz") for j in range(k) for i in range(k)]
    stamp = os.path.join(folder, "collection.txt")
    want = f"{points:.0f} {files} {seed}\n"
    if os.path.exists(stamp) and open(stamp).read() == want and all(map(os.path.exists, paths)):
        return paths
    os.makedirs(folder, exist_ok=True)
    per_file = int(round(points / files))
    border = np.arange(0.0, total + 0.5, 1.0)
    for n, path in enumerate(paths):
        i, j = n % k, n // k
        rng = np.random.default_rng([seed, i, j])
        x0, y0 = i * side, j * side
        xy = rng.uniform([x0, y0], [x0 + side, y0 + side], (per_file, 2))
        ring = []  # points every metre along the collection's outer border, in this file
        bx = border[(border >= x0) & (border <= x0 + side)]
        by = border[(border >= y0) & (border <= y0 + side)]
        if j == 0:
            ring.append(np.column_stack([bx, np.full_like(bx, 0.0)]))
        if j == k - 1:
            ring.append(np.column_stack([bx, np.full_like(bx, total)]))
        if i == 0:
            ring.append(np.column_stack([np.full_like(by, 0.0), by]))
        if i == k - 1:
            ring.append(np.column_stack([np.full_like(by, total), by]))
        xy = np.concatenate([xy, *ring]) + ORIGIN
        z = terrain(xy[:, 0], xy[:, 1]) + rng.normal(0.0, 0.03, len(xy))
        header = laspy.LasHeader(point_format=6, version="1.4")
        header.scales = np.array([SCALE, SCALE, SCALE])
        header.offsets = np.array([ORIGIN[0], ORIGIN[1], 0.0])
        header.add_crs(_crs())
        las = laspy.LasData(header)
        las.x, las.y, las.z = xy[:, 0], xy[:, 1], z
        las.classification = np.full(len(xy), 2, np.uint8)
        las.write(path)
    with open(stamp, "w") as fh:
        fh.write(want)
    return paths


def _crs():
    from pyproj import CRS

    return CRS.from_epsg(32632)


class Tree:
    """A process tree, polled: the largest RSS of any one of its processes, and the CPU time
    of all of them (each process's last reading)."""

    def __init__(self, proc):
        import psutil

        self.root, self.peak, self.cpu = psutil.Process(proc.pid), 0, {}

    def poll(self) -> None:
        import psutil

        try:
            tree = [self.root, *self.root.children(recursive=True)]
        except psutil.Error:
            return
        for p in tree:
            try:
                with p.oneshot():
                    self.peak = max(self.peak, p.memory_info().rss)
                    t = p.cpu_times()
                    self.cpu[p.pid] = t.user + t.system
            except psutil.Error:
                pass


SRC = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src")


def measure(args: list[str], cwd: str, src: str = SRC,
            also=()) -> tuple[float, float, int, str]:  # fmt: skip
    """(wall s, CPU s, peak RSS in bytes of its largest process, stderr) of one command, run
    with the tinbuild of ``src`` (``also``: more processes whose trees count with it, a Dask
    cluster's workers: their CPU from the command's start)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.path.abspath(src) + os.pathsep + env.get("PYTHONPATH", "")
    cmd = [sys.executable, "-m", "tinbuild.cli.main", *args]
    err = tempfile.TemporaryFile()
    t0 = time.perf_counter()
    others = [Tree(p) for p in also]
    for t in others:
        t.poll()
    before = sum(sum(t.cpu.values()) for t in others)
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=err)
    tree = Tree(proc)
    while proc.poll() is None:
        for t in (tree, *others):
            t.poll()
        time.sleep(0.05)
    wall = time.perf_counter() - t0
    for t in others:
        t.poll()
    tree.peak = max([tree.peak, *(t.peak for t in others)])
    extra_cpu = sum(sum(t.cpu.values()) for t in others) - before
    err.seek(0)
    text = err.read().decode(errors="replace")
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{text}")
    return wall, sum(tree.cpu.values()) + (extra_cpu if also else 0.0), tree.peak, text


class UsersCluster:
    """``dask scheduler`` and two ``dask worker`` commands (one thread each), as users start
    them, each in a process group of its own; stopped on leaving."""

    def __init__(self, folder: str, src: str = SRC):
        import socket

        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            port = sock.getsockname()[1]
        self.address = f"tcp://127.0.0.1:{port}"
        self.env = dict(os.environ)
        self.env["PYTHONPATH"] = os.path.abspath(src) + os.pathsep + self.env.get("PYTHONPATH", "")
        self.folder, self.port, self.procs = folder, port, []

    def _start(self, *args):
        dask = os.path.join(os.path.dirname(sys.executable), "dask")
        log = open(os.path.join(self.folder, f"dask_{len(self.procs)}.log"), "wb")
        self.procs.append(subprocess.Popen([dask, *args], stdout=log, stderr=subprocess.STDOUT,
                                           env=self.env, start_new_session=True))  # fmt: skip

    def __enter__(self):
        import distributed

        self._start("scheduler", "--host", "127.0.0.1", "--port", str(self.port),
                    "--no-dashboard")  # fmt: skip
        for k in range(2):
            self._start("worker", self.address, "--nthreads", "1", "--nworkers", "1",
                        "--no-dashboard", "--local-directory",
                        os.path.join(self.folder, f"dask_worker_{k}"))  # fmt: skip
        with distributed.Client(self.address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=120)
        return self

    def __exit__(self, *exc):
        import signal

        for p in self.procs:
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        for p in self.procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def _dem_bytes(folder: str) -> dict:
    import rasterio

    out = {}
    for name in sorted(os.listdir(folder)):
        if name.endswith(".tif"):
            with rasterio.open(os.path.join(folder, name)) as f:
                out[name] = (tuple(f.transform), f.read(1).tobytes())
    return out


def compare(merged: str, tiles: list[str]) -> tuple[int, int, int]:
    """(cells compared, cells that differ, cells of the merged DEM in no tile or in two): each
    tile DEM against its window of the merged DEM, values and nodata pattern."""
    import rasterio
    from rasterio.windows import from_bounds

    with rasterio.open(merged) as big:
        full, nodata, transform = big.read(1), big.nodata, big.transform
        count = np.zeros(full.shape, np.int32)
        compared = differ = 0
        for path in tiles:
            with rasterio.open(path) as t:
                part, tn = t.read(1), t.nodata
                win = from_bounds(*t.bounds, transform=transform).round_offsets().round_lengths()
            r, c = int(win.row_off), int(win.col_off)
            mine = full[r : r + part.shape[0], c : c + part.shape[1]]
            assert mine.shape == part.shape, (path, mine.shape, part.shape)
            count[r : r + part.shape[0], c : c + part.shape[1]] += 1
            same_nodata = (mine == nodata) == (part == tn)
            same = same_nodata & ((mine == nodata) | (mine.view(np.uint32) == part.view(np.uint32)))
            compared += part.size
            differ += int(part.size - same.sum())
    bad_cover = int(((count == 0) & (full != nodata)).sum() + (count > 1).sum())
    return compared, differ, bad_cover


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--points", type=float, default=20e6)
    parser.add_argument("--files", type=int, default=16)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--data", help="the collection's folder (default: a temporary one)")
    parser.add_argument("--keep", action="store_true", help="keep the collection and DEMs")
    parser.add_argument(
        "--no-merged", action="store_true", help="the tiled run only (too large for one TIN)"
    )
    parser.add_argument(
        "--src", action="append", default=[],
        help="also run the tiled command with the tinbuild of this src folder (another "
        "checkout: before / after, side by side in one run); repeatable",
    )  # fmt: skip
    parser.add_argument(
        "--dask",
        action="store_true",
        help="also run the tiled command on dask scheduler + 2 dask worker",
    )
    parser.add_argument(
        "--mosaic", action="store_true", help="the tiled command also writes --mosaic mosaic.vrt"
    )
    add_json_argument(parser)
    args = parser.parse_args()
    args.recorder = Recorder("tiles_big" if args.no_merged else "tiles")  # (its own section)
    temp = args.data is None
    folder = tempfile.mkdtemp(prefix="bench_tiles_") if temp else args.data
    try:
        run(args, folder)
    finally:
        if temp and not args.keep:
            shutil.rmtree(folder, ignore_errors=True)


def run(args, folder: str) -> None:
    t0 = time.perf_counter()
    paths = generate(folder, args.points, args.files)
    n = sum(_count(p) for p in paths)
    mb = sum(os.path.getsize(p) for p in paths) / 1e6
    print(f"collection: {n:,} points in {len(paths)} LAZ files ({mb:.0f} MB), "
          f"ready in {time.perf_counter() - t0:.1f} s", file=sys.stderr)  # fmt: skip
    out = os.path.join(folder, "out")
    shutil.rmtree(out, ignore_errors=True)
    os.makedirs(os.path.join(out, "tiles"))
    names = [os.path.relpath(p, out) for p in paths]
    common = ["--res", "1", "--tap", "--overwrite"]
    rows = []
    if not args.no_merged:
        wall, cpu, rss, _ = measure([*names, "-o", "merged.tif", *common], out)
        rows.append(("merged (one TIN)", wall, cpu, rss))
    tiled = [*names, "--each", "-o", "tiles/{stem}.tif", "-j", str(args.jobs), *common, "-v",
             "--report", "report.json"]  # fmt: skip
    if args.mosaic:
        tiled += ["--mosaic", "mosaic.vrt"]
    summary = []
    for src in [*args.src, SRC]:
        wall, cpu, rss, log = measure(tiled, out, src)
        label = f"tiled --each -j {args.jobs}" + (f" ({src})" if src != SRC else "")
        rows.append((label, wall, cpu, rss))
        summary += [
            f"{label}: {x}"
            for x in log.splitlines()
            if x.startswith("tiles: ") or "into the bins" in x or "once, into" in x
        ]
        summary += [f"{label}: {_totals(os.path.join(out, 'report.json'))}"]
        with open(os.path.join(out, "report.json")) as fh:
            report = json.load(fh)
        totals, store = report["totals"], report.get("store") or {}
    local_label = rows[-1][0]
    dask_same = None
    if args.dask:
        local = _dem_bytes(os.path.join(out, "tiles"))
        shutil.rmtree(os.path.join(out, "tiles"))
        os.makedirs(os.path.join(out, "tiles"))
        k = tiled.index("-j")
        on_dask = [*tiled[:k], *tiled[k + 2 :]]  # (no -j: the cluster's workers)
        on_dask[on_dask.index("--report") + 1] = "report_dask.json"
        with UsersCluster(out) as cluster:
            wall, cpu, rss, log = measure([*on_dask, "--scheduler", cluster.address], out,
                                          also=cluster.procs)  # fmt: skip
        rows.append(("tiled --each on dask (2 workers)", wall, cpu, rss))
        dask_same = _dem_bytes(os.path.join(out, "tiles")) == local
        local_wall = next(r[1] for r in rows if r[0] == local_label)
        summary.append(f"dask: DEMs {'bit-identical to' if dask_same else 'DIFFERENT from'} "
                       f"the local run's ({len(local)} files); wall {wall / local_wall:.2f}x "
                       "local")  # fmt: skip
    cores = os.cpu_count() or 1
    print(f"| {n / 1e6:.0f}M points, {len(paths)} LAZ -> 1 m DEM | wall s | CPU s | peak RSS MB "
          "(largest process) | wall / merged | RSS / merged | points/s/core |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for label, wall, cpu, rss in rows:
        ratio = "- | -"
        if not args.no_merged:
            ratio = f"{wall / rows[0][1]:.2f} | {rss / rows[0][3]:.2f}"
        print(f"| {label} | {wall:.1f} | {cpu:.1f} | {rss / 2**20:.0f} | {ratio} | "
              f"{n / wall / cores:,.0f} |")  # fmt: skip
    for line in summary:
        print(f"\n{line}")
    if not args.no_merged:
        tiles = sorted(
            os.path.join(out, "tiles", f) for f in os.listdir(os.path.join(out, "tiles"))
        )
        compared, differ, cover = compare(os.path.join(out, "merged.tif"), tiles)
        verdict = "identical" if differ == 0 and cover == 0 else "DIFFERENT"
        print(f"cells: {compared:,} compared, {differ:,} differ, {cover:,} covered by no tile "
              f"or by two: {verdict}")  # fmt: skip
    if args.json is not None:
        case = f"{n / 1e6:.0f}M points, {len(paths)} LAZ -> 1 m DEM"
        ref = rows[0][0] if not args.no_merged else local_label
        for label, wall, cpu, rss in rows:
            extra = {"cpu_s": cpu, "bytes_a_point": rss / n,
                     "points_per_s_per_core": round(n / wall / cores)}  # fmt: skip
            if "dask" in label:
                extra["same_as_local"] = bool(dask_same)
            if label.startswith("tiled") and "(" not in label:
                extra |= {"tiles": totals["tiles"], "uncertified": totals["uncertified"],
                          "triangulations": sum(x.get("attempts") or 0 for x in report["tiles"]),
                          "store_bytes_a_point": (store.get("bytes") or 0) / n}  # fmt: skip
                if not args.no_merged:
                    extra["cells_differ"] = differ + cover
            args.recorder.add("LAZ to DEM", case, label, wall,
                              ref=local_label if "dask" in label else ref,
                              memory_mb=rss / 2**20, **extra)  # fmt: skip
        args.recorder.save(args.json or None, note="Memory: the largest process of the tree.")
    if not args.keep:
        shutil.rmtree(out, ignore_errors=True)


def _totals(path: str) -> str:
    """What the batch report says of the attempts and the store (older reports: less)."""
    import json

    with open(path) as fh:
        report = json.load(fh)
    t, store = report["totals"], report.get("store") or {}
    runs = sum(x.get("attempts") or 0 for x in report["tiles"])
    text = f"{runs} triangulations for {t['tiles']} tiles, {t['uncertified']} not certified"
    if store:
        text += (
            f"; store: {store['bytes'] / 1e6:.0f} MB ({store['bytes'] / store['points']:.1f}"
            f" bytes a point), {store['cells']:,} cells, {store['seconds']:.1f} s"
        )
    return text


def _count(path: str) -> int:
    import laspy

    with laspy.open(path) as r:
        return int(r.header.point_count)


if __name__ == "__main__":
    main()
