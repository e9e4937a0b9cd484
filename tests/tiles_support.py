"""Collections for the tile tests: real lidar split into files, synthetic collections, and the
checks that put tile outputs back together (DEMs into the one grid, triangles into one set)."""

from __future__ import annotations

import contextlib
import glob
import shutil
from pathlib import Path

import fiona
import laspy
import numpy as np
import rasterio

DATA = Path(__file__).parent / "data"


def split_las(src, folder: Path, nx: int, ny: int, overlap: float = 0.0) -> list[str]:
    """``src`` cut into nx x ny LAS files at quantiles of x and y (``overlap``: each file also
    takes the points that far beyond its cut lines, so that neighbours overlap)."""
    las = laspy.read(src)
    x, y = np.asarray(las.x), np.asarray(las.y)
    xs = np.quantile(x, np.linspace(0, 1, nx + 1))
    ys = np.quantile(y, np.linspace(0, 1, ny + 1))
    xs[-1] = ys[-1] = np.inf
    paths = []
    for j in range(ny):
        for i in range(nx):
            sel = (x >= xs[i] - overlap) & (x < xs[i + 1] + overlap)
            sel &= (y >= ys[j] - overlap) & (y < ys[j + 1] + overlap)
            out = laspy.LasData(las.header)
            out.points = las.points[sel]
            path = folder / f"part_{i}_{j}.las"
            out.write(path)
            paths.append(str(path))
    return paths


def cut_las(src, folder: Path, size: float) -> list[str]:
    """``src`` cut into files of ``size`` x ``size`` map units aligned at multiples of it (each
    file's extent is its points' box: the files leave gaps between them, as real ones do)."""
    las = laspy.read(src)
    x, y = np.asarray(las.x), np.asarray(las.y)
    i, j = np.floor(x / size).astype(np.int64), np.floor(y / size).astype(np.int64)
    paths = []
    for a, b in sorted(set(zip(i.tolist(), j.tolist(), strict=True))):
        out = laspy.LasData(las.header)
        out.points = las.points[(i == a) & (j == b)]
        path = folder / f"f_{a}_{b}.laz"
        out.write(path)
        paths.append(str(path))
    return paths


def write_las(path, xyz, scale=0.001) -> str:
    """A LAS 1.2 file of ``xyz`` (coordinates quantised to ``scale``)."""
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales = np.array([scale, scale, scale])
    header.offsets = np.floor(xyz.min(axis=0))
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    las.write(path)
    return str(path)


def surface(x, y):
    return 50.0 + 8.0 * np.sin(x / 37.0) * np.cos(y / 23.0) + 0.01 * x


#: Where the synthetic collections lie (map units of a projected CRS; not degrees).
ORIGIN = np.array([412_000.0, 5_612_000.0])


def fringe_points(rng, width, height, n, step=5.0, holes=()):
    """Random points in [0, width] x [0, height] (from :data:`ORIGIN`) plus points every
    ``step`` along its four sides: the collection's convex hull is its box, so tiles at its
    border can be certified. ``holes``: boxes (x0, y0, x1, y1) left without points (a lake)."""
    xy = rng.uniform([0, 0], [width, height], (n, 2))
    for x0, y0, x1, y1 in holes:
        xy = xy[~((xy[:, 0] > x0) & (xy[:, 0] < x1) & (xy[:, 1] > y0) & (xy[:, 1] < y1))]
    sx = np.arange(0.0, width + step / 2, step)
    sy = np.arange(step, height - step / 2, step)
    edge = np.concatenate([np.column_stack([sx, np.zeros_like(sx)]),
                           np.column_stack([sx, np.full_like(sx, height)]),
                           np.column_stack([np.zeros_like(sy), sy]),
                           np.column_stack([np.full_like(sy, width), sy])])  # fmt: skip
    xy = np.round(np.concatenate([xy, edge]), 3)  # as a LAS file at 1 mm holds them
    z = np.round(surface(xy[:, 0], xy[:, 1]), 3)
    return np.column_stack([xy + ORIGIN, z])


def boxes(xs, ys) -> list[tuple]:
    """The boxes of a grid of cut lines (offsets from :data:`ORIGIN`), as map coordinates."""
    return [(ORIGIN[0] + x0, ORIGIN[1] + y0, ORIGIN[0] + x1, ORIGIN[1] + y1)
            for x0, x1 in zip(xs[:-1], xs[1:], strict=True)
            for y0, y1 in zip(ys[:-1], ys[1:], strict=True)]  # fmt: skip


def files_of(xyz, folder: Path, boxes) -> list[str]:
    """One LAS file per box (x0, y0, x1, y1: closed) of the points inside it."""
    paths = []
    for k, (x0, y0, x1, y1) in enumerate(boxes):
        sel = (xyz[:, 0] >= x0) & (xyz[:, 0] <= x1) & (xyz[:, 1] >= y0) & (xyz[:, 1] <= y1)
        paths.append(write_las(folder / f"f{k}.las", xyz[sel]))
    return paths


def mosaic(full_path, tile_paths):
    """The one-run DEM, the tiles' cells put into its grid (NaN where none) and how many tiles
    gave each cell, and the nodata value."""
    with rasterio.open(full_path) as f:
        full, ft, nodata = f.read(1), f.transform, f.nodata
    got = np.full(full.shape, np.nan, dtype=np.float64)
    count = np.zeros(full.shape, dtype=np.int32)
    for path in tile_paths:
        with rasterio.open(path) as t:
            part, tt = t.read(1), t.transform
        assert (tt.a, tt.e) == (ft.a, ft.e)
        col, row = (tt.c - ft.c) / ft.a, (tt.f - ft.f) / ft.e
        assert abs(col - round(col)) < 1e-6 and abs(row - round(row)) < 1e-6
        r, c = round(row), round(col)
        assert 0 <= r and r + part.shape[0] <= full.shape[0]
        assert 0 <= c and c + part.shape[1] <= full.shape[1]
        got[r : r + part.shape[0], c : c + part.shape[1]] = part
        count[r : r + part.shape[0], c : c + part.shape[1]] += 1
    return full, got, count, nodata


def assert_same_dem(full_path, tile_paths):
    """Every cell of the one-run grid comes from exactly one tile (or is nodata in the one run
    and outside every tile), bit for bit."""
    full, got, count, nodata = mosaic(full_path, tile_paths)
    assert count.max() <= 1, f"{int((count > 1).sum())} cells written by two tiles"
    data = full != nodata
    assert data.sum() > 0
    gaps = data & (count == 0)
    assert not gaps.any(), f"{int(gaps.sum())} cells with data in no tile"
    covered = count == 1
    equal = got[covered].astype(full.dtype).tobytes() == full[covered].tobytes()
    assert equal, f"{int((got[covered] != full[covered]).sum())} cells differ"
    return int(data.sum())


def triangles_of(path) -> list[tuple]:
    """The triangles of a vector TIN, each as its sorted vertex coordinate triples."""
    layer = "triangles" if str(path).endswith(".gpkg") else None
    out = []
    with fiona.open(path, layer=layer) as src:
        for f in src:
            ring = np.asarray(f.geometry["coordinates"][0], dtype=np.float64)[:3]
            out.append(tuple(sorted(map(tuple, ring.tolist()))))
    return out


def triangle_attributes(paths, name) -> dict:
    """Each triangle's (sorted vertices) attribute ``name`` in the TIN files ``paths``."""
    out = {}
    for path in paths:
        with fiona.open(path, layer="triangles") as src:
            for f in src:
                ring = np.asarray(f.geometry["coordinates"][0], dtype=np.float64)[:3]
                out[tuple(sorted(map(tuple, ring.tolist())))] = f.properties[name]
    return out


def assert_same_triangles(full_path, tile_paths):
    """The tiles' triangles together are the one run's, each written by exactly one tile."""
    full = triangles_of(full_path)
    tiles = [t for p in tile_paths for t in triangles_of(p)]
    assert len(tiles) == len(set(tiles)), f"{len(tiles) - len(set(tiles))} triangles written twice"
    assert set(tiles) == set(full), (
        f"{len(set(full) - set(tiles))} missing, {len(set(tiles) - set(full))} not in the one run"
    )
    return len(full)


def written(pattern) -> list[str]:
    return sorted(glob.glob(str(pattern)))


def tiled_and_single(folder: Path, inputs, options: dict, tile_size: float, jobs=1,
                     scheduler=None):  # fmt: skip
    """A batch of DEM and TIN tiles (``folder/tiles``) of ``tinbuild.Job(inputs, **options)``
    against the single run on its grid (``folder/full.*``), every tile certified: ``(plan,
    batch, one run's Result, DEM cells with data, triangles)``."""
    import tinbuild
    from tinbuild.collection import plan_tiles, run_tiles

    out = folder / "tiles"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    job = tinbuild.Job(inputs=inputs, outputs=[out / "d_{tile}.tif", out / "t_{tile}.gpkg"],
                       tap=True, **options)  # fmt: skip
    plan = plan_tiles(job, tile_size=tile_size)
    batch = run_tiles(plan, jobs=jobs, scheduler=scheduler)
    assert batch.named("failed") == [] and batch.uncertified == [], batch.line()
    full = [folder / "full.tif", folder / "full.gpkg"]
    one = tinbuild.run(job.replace(outputs=full, bounds=plan.grid_bounds, tap=False,
                                   overwrite=True))  # fmt: skip
    cells = assert_same_dem(full[0], written(out / "d_*.tif"))
    triangles = assert_same_triangles(full[1], written(out / "t_*.gpkg"))
    return plan, batch, one, cells, triangles


SHM = Path("/dev/shm")


def semaphores() -> set:
    """The named POSIX semaphores of multiprocessing on this machine (Linux: /dev/shm)."""
    return {p.name for p in SHM.glob("sem.mp-*")} if SHM.is_dir() else set()


def unlink_orphaned_semaphores(before: set) -> int:
    """Unlink the semaphores that appeared since ``before`` and that no live process maps.

    A batch's worker pool (and a Dask nanny's worker) is spawned, so its queues' semaphores
    stay named until the multiprocessing resource tracker unlinks them; a SIGKILL of the whole
    group kills the tracker too, and they stay in /dev/shm for good (22 for a killed -j 2
    batch, 12 for a user-started Dask cluster torn down by SIGKILL). The test that did the
    killing removes them (a system folder: tests leave nothing there); one that a live process
    still maps is not touched."""
    new = semaphores() - before
    if not new:
        return 0
    mapped = set()
    for maps in Path("/proc").glob("[0-9]*/maps"):
        with contextlib.suppress(OSError):
            mapped |= {name for name in new if name in maps.read_text()}
    gone = 0
    for name in new - mapped:
        with contextlib.suppress(FileNotFoundError):
            (SHM / name).unlink()
            gone += 1
    return gone
