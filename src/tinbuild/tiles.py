"""Tiles and batches: one :class:`~tinbuild.Job` per tile, each equal to one big run in its core.

:func:`plan_tiles` cuts a collection of inputs into tiles -- ``tile_size`` S: S x S cores aligned
at multiples of S over the union of the inputs' extents; ``each``: one tile per input file, its
core the file's extent -- and gives each tile its Job (the outputs' patterns filled in, the
``core`` set, the collection's DEM grid fixed). :func:`run_tile` runs one tile: it reads the
points of the core plus a buffer (``window``), triangulates them, certifies the TIN
(:func:`tinbuild.certify.certify`; with ``buffer="auto"`` the buffer grows until the tile is
certified, where a larger window can help, up to a cap:
:meth:`tinbuild.certify.Certificate.next_buffer`) and writes what the core owns.
:func:`run_tiles` runs the tiles one after another or in worker processes, and a failed tile
does not stop the others.

``run_tile(tile) -> dict`` is a plain picklable function of a picklable :class:`Tile`, returning
a plain dict: any executor (a process pool here, a Dask cluster later) can run it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import logging
import math
import os
import time
from dataclasses import dataclass, field
from typing import Any

from tinbuild import formats
from tinbuild.errors import (
    Cancelled,
    DegenerateInputError,
    InputError,
    ParameterError,
    TinbuildError,
    opt,
    render,
)
from tinbuild.job import Job, real_input_paths

__all__ = ["Batch", "Tile", "TilePlan", "plan_tiles", "run_tile", "run_tiles"]

log = logging.getLogger("tinbuild")

#: tinbuild._jit.NOTICE ("compiling tinbuild's kernels once"; not imported: it imports numba).
_NOTICE = 25

#: A tile with at least this many points is followed by a full gc.collect() (run_tile).
GC_POINTS = 500_000

#: Below these a tile runs the parallel (DEM) kernels on one thread (_kernel_threads).
ONE_THREAD_POINTS = 20_000
ONE_THREAD_CELLS = 250_000

#: The first buffer of ``buffer="auto"``, in typical point spacings of the collection.
AUTO_SPACINGS = 8.0

#: Job fields that a tile cannot honour: their effect reaches beyond any buffer (constrained
#: edges, trimming from the outside), or they are one file for the whole batch.
_REFUSED = {
    "breaklines": "breaklines are cut by no buffer: constrained edges are not certified",
    "soft_breaklines": "breaklines are cut by no buffer: constrained edges are not certified",
    "clip": "clip polygons become constrained edges, which are not certified",
    "concavity": "the concavity peel runs from the whole TIN's hull inwards, not per tile",
    "to_crs": "the tiles are cut in the inputs' CRS; reproject the inputs first",
    "preview": "there is no quick-look of a batch yet",
    "core": "the tiles set their own core",
    "window": "the tiles set their own window",
    "points": "tiles read input files",
    "value": "a tile's points reach its run as x, y, z only",
}


@dataclass(frozen=True)
class Tile:
    """One tile of a batch: its Job and what certifying it needs (picklable)."""

    job: Job  # outputs filled in, core set, the collection's DEM grid
    name: str  # {tile} ("x_y") or, with each, the input's stem
    index: int
    core: tuple  # (xmin, ymin, xmax, ymax), half-open
    extent: tuple  # the collection's extent: the union of the inputs' bounding boxes
    buffer: float | str  # "auto" or a fixed buffer in map units
    spacing: float  # the collection's typical point spacing
    cap: float  # the largest buffer "auto" tries
    log_level: int = logging.WARNING  # what the tile's log keeps
    names: Any = None  # names(param) for messages (a module-level function: picklable)
    bins: Any = None  # tinbuild.io.bins.TileBins: its points, binned once for the batch


@dataclass
class TilePlan:
    """What :func:`plan_tiles` made: the tiles to run, and those known empty without a look."""

    tiles: list
    extent: tuple
    spacing: float
    empty: list = field(default_factory=list)  # names of tiles outside the inputs' hull
    grid_bounds: tuple | None = None  # the collection's DEM grid (res and these bounds)
    warnings: list = field(default_factory=list)
    skipped: list = field(default_factory=list)  # Tiles whose outputs exist (skip_existing)
    grid: Any = None  # the collection's DEM grid (a GridSpec), None without a DEM output
    job: Any = None  # the batch's Job (its report is the batch report)
    options: dict = field(default_factory=dict)  # tile_size, each, buffer
    dems: dict = field(default_factory=dict)  # tile name -> its first DEM output (the mosaic's)
    kept: set = field(default_factory=set)  # tiles run again for their non-DEM outputs only

    @property
    def total(self) -> int:
        return len(self.tiles) + len(self.empty) + len(self.skipped)


@dataclass
class Batch:
    """What :func:`run_tiles` did: one summary per tile (see :func:`run_tile`), by index."""

    plan: TilePlan
    summaries: list = field(default_factory=list)
    seconds: float = 0.0
    settings: dict = field(default_factory=dict)  # jobs, scheduler, mosaic
    mosaic: dict | None = None  # what the mosaic is (path, driver, tiles, ...), once written
    mosaic_error: str | None = None  # why the mosaic was not written

    def named(self, status: str) -> list:
        return [s["tile"] for s in self.summaries if s["status"] == status]

    @property
    def uncertified(self) -> list:
        return [s["tile"] for s in self.summaries
                if s["status"] in ("done", "empty") and not s["certified"]]  # fmt: skip

    def line(self) -> str:
        """The one-line summary of the batch."""
        done, failed = self.named("done"), self.named("failed")
        empty = len(self.named("empty")) + len(self.plan.empty)
        unc = self.uncertified
        text = f"tiles: {len(done)} of {self.plan.total} written, {empty} empty (nothing written)"
        skipped = len(self.named("skipped"))
        text += f", {skipped} skipped (outputs exist)" if skipped else ""
        text += f", {len(failed)} failed" + (f" ({_listing(failed)})" if failed else "")
        text += f", {len(unc)} not certified" + (f" ({_listing(unc)})" if unc else "")
        return text + f"; {self.seconds:.1f} s"


def _listing(names, most=8) -> str:
    more = len(names) - most
    return ", ".join(names[:most]) + (f" and {more} more" if more > 0 else "")


# --- planning ----------------------------------------------------------------------------------


def _number(value) -> str:
    """A coordinate for a file name: an integer where it is whole, else up to 6 decimals."""
    value = float(value)
    return str(int(value)) if value.is_integer() else f"{value:.6f}".rstrip("0").rstrip(".")


def _stem(path: str) -> str:
    base = os.path.basename(path)
    stem = os.path.splitext(base)[0]
    return stem[: -len(".copc")] if stem.lower().endswith(".copc") else stem


def input_extents(job: Job) -> list:
    """``(path, (xmin, ymin, xmax, ymax), points)`` of each input: LAS/LAZ from the header,
    the others read once (one at a time)."""
    from tinbuild.io.lidar import las_extent
    from tinbuild.io.readers import detect_format, read_points
    from tinbuild.pipeline import kernels_for_reading

    out = []
    for path in job.inputs:
        if detect_format(path, job.input_format) == "las":
            x0, y0, x1, y1, n = las_extent(path)
        else:
            with kernels_for_reading(job, [path]):
                cloud = read_points([path], input_format=job.input_format, x=job.x, y=job.y,
                                    z=job.z, skip_bad_rows=job.skip_bad_rows,
                                    crs=job.crs)  # fmt: skip
            xy = cloud.xyz[:, :2]
            if len(xy) == 0:
                raise InputError(f"{path}: no point to tile")
            (x0, y0), (x1, y1), n = xy.min(axis=0), xy.max(axis=0), len(xy)
        out.append((path, (float(x0), float(y0), float(x1), float(y1)), int(n)))
    return out


def _check_job(job: Job, tile_size, each: bool, buffer) -> None:
    """The options a batch cannot take, and its own: one tiled mode, a sane buffer."""
    if (tile_size is None) == (not each):
        raise ParameterError("tile_size", f"give {opt('tile_size')} or {opt('each')}, not both")
    if tile_size is not None and not (math.isfinite(tile_size) and tile_size > 0):
        raise ParameterError("tile_size", f"{opt('tile_size')} must be a positive number")
    if buffer != "auto" and not (isinstance(buffer, (int, float)) and math.isfinite(buffer)
                                 and buffer >= 0):  # fmt: skip
        raise ParameterError(
            "buffer", f"{opt('buffer')} is a distance >= 0 or auto, not {buffer!r}"
        )
    for name, why in _REFUSED.items():
        value = getattr(job, name)
        given = len(value) > 0 if isinstance(value, (tuple, list, str)) else value is not None
        if given:
            raise ParameterError(name, f"{opt(name)} does not work with tiles yet: {why}")
    if job.max_edge == "auto":  # a fixed length is a rule of each triangle alone: it tiles
        raise ParameterError(
            "max_edge",
            f"{opt('max_edge')} auto does not work with tiles yet: its length comes from the "
            "whole TIN's edges; give a length",
        )
    if job.tolerance:
        raise ParameterError("tolerance", f"{opt('tolerance')} merges chains of points across "
                             "tiles: it does not work with tiles yet")  # fmt: skip
    if not job.inputs:
        raise ParameterError("inputs", "tiles read input files: give inputs")
    if "-" in job.inputs:
        raise ParameterError("inputs", "standard input (-) cannot be cut into tiles: give files")


def _dem_grid(job: Job, extent):
    """``(bounds, tap, grid)`` the tiles' DEMs share: the collection's grid, fixed once (grid
    None without a DEM output)."""
    if not _dem_outputs(job):
        return job.bounds, job.tap, None
    if job.res is None and job.like is None:
        raise ParameterError("res", f"tiled DEMs need {opt('res')} (or {opt('like')}): every "
                             "tile must be a window of one grid")  # fmt: skip
    from tinbuild.grid import GridSpec

    if job.like is not None:
        from tinbuild.io.raster_out import grid_from_raster

        return job.bounds, job.tap, GridSpec.from_options(like=grid_from_raster(job.like))
    bounds, tap = job.bounds, job.tap
    if bounds is None:
        x0, y0, x1, y1 = extent
        g = GridSpec.from_options(points_xy=[[x0, y0], [x1, y1]], res=job.res, tap=tap)
        bounds, tap = g.bounds, False
    # the grid as every tile computes it from these options
    return bounds, tap, GridSpec.from_options(bounds=bounds, res=job.res, tap=tap)


def _cores(extents, tile_size, each: bool) -> list:
    """``(core, fields, name)`` of every tile: fields for the output patterns."""
    if each:
        xs = sorted({e[1][0] for e in extents})
        ys = sorted({e[1][3] for e in extents}, reverse=True)
        out = []
        for path, (x0, y0, x1, y1), _ in extents:
            if not (x0 < x1 and y0 < y1):
                raise InputError(f"{path}: its points have no area (extent {x0:g} {y0:g} "
                                 f"{x1:g} {y1:g}): it cannot be a tile")  # fmt: skip
            fields_ = {"x": _number(x0), "y": _number(y0), "col": xs.index(x0),
                       "row": ys.index(y1), "stem": _stem(path)}  # fmt: skip
            out.append(((x0, y0, x1, y1), fields_, fields_["stem"]))
        return out
    S = float(tile_size)
    ex0, ey0, ex1, ey1 = _union(extents)
    i0, i1 = math.floor(ex0 / S), math.floor(ex1 / S)
    j0, j1 = math.floor(ey0 / S), math.floor(ey1 / S)
    out = []
    for j in range(j1, j0 - 1, -1):
        for i in range(i0, i1 + 1):
            core = (i * S, j * S, (i + 1) * S, (j + 1) * S)
            fields_ = {"x": _number(core[0]), "y": _number(core[1]), "col": i - i0,
                       "row": j1 - j}  # fmt: skip
            out.append((core, fields_, f"{fields_['x']}_{fields_['y']}"))
    return out


def _union(extents) -> tuple:
    boxes = [e[1] for e in extents]
    return (min(b[0] for b in boxes), min(b[1] for b in boxes),
            max(b[2] for b in boxes), max(b[3] for b in boxes))  # fmt: skip


def _outputs(job: Job, fields_: dict, each: bool) -> tuple:
    names = {"tile": f"{fields_['x']}_{fields_['y']}", **fields_}
    out = []
    for pattern in job.outputs:
        try:
            out.append(pattern.format_map(names))
        except (KeyError, IndexError, ValueError) as exc:
            known = "{tile} {x} {y} {col} {row}" + (" {stem}" if each else "")
            raise ParameterError("outputs", f"{pattern!r}: {exc} is not a tile field; use "
                                 f"{known}") from None  # fmt: skip
    return tuple(out)


def _outside_hull(extents, core, spacing) -> bool:
    """The core is outside the convex hull of the inputs' bounding boxes: no triangle of the
    collection can reach it."""
    import shapely

    from tinbuild.certify import grow

    corners = [(x, y) for _, (x0, y0, x1, y1), _ in extents for x in (x0, x1) for y in (y0, y1)]
    hull = shapely.MultiPoint(corners).convex_hull
    return not hull.intersects(shapely.box(*grow(core, 1e-6 * spacing)))


def _batch_kernels(job: Job) -> Job:
    """The batch's kernels compiled for every tile when the whole batch holds more points than
    plain Python pays for (:data:`tinbuild._jit.PYTHON_POINTS`): numba is loaded once per
    process and every tile then costs milliseconds, where each small tile run as Python would
    cost a tenth of a second (100 files of 155 points: 18 s as Python)."""
    from tinbuild._jit import PYTHON_POINTS

    if job.kernels != "auto" or job.points is not None:
        return job
    if formats.points_upper_bound(job.inputs, job.input_format) <= PYTHON_POINTS:
        return job
    return job.replace(kernels="numba")


def plan_tiles(job: Job, *, tile_size=None, each=False, buffer="auto",
               log_level=logging.WARNING) -> TilePlan:  # fmt: skip
    """The tiles of ``job`` (its outputs are patterns: ``{tile}``, ``{x}``, ``{y}``, ``{col}``,
    ``{row}``, with ``each`` ``{stem}``); every tile's Job is validated here, before any work.

    Raises :class:`ParameterError` for what a batch cannot do (breaklines, clip, concavity,
    max_edge auto, a DEM without res, two tiles writing one file), and the errors of
    :meth:`Job.validate`.
    """
    from tinbuild.grid import core_window

    _check_job(job, tile_size, each, buffer)
    job = _batch_kernels(job)
    extents = input_extents(job)
    extent = _union(extents)
    area = (extent[2] - extent[0]) * (extent[3] - extent[1])
    n = sum(e[2] for e in extents)
    if not (area > 0 and n >= 3):
        raise DegenerateInputError(f"the inputs cover no area ({n} points): nothing to tile")
    spacing = math.sqrt(area / n)
    bounds, tap, grid = _dem_grid(job, extent)
    plan = TilePlan(tiles=[], extent=extent, spacing=spacing, grid_bounds=bounds, grid=grid,
                    job=job, options={"tile_size": tile_size, "each": bool(each),
                                      "buffer": buffer})  # fmt: skip
    owner: dict[str, str] = {}
    real_inputs = None
    for core, fields_, name in _cores(extents, tile_size, each):
        outputs = all_outputs = _outputs(job, fields_, each)
        _check_unique(outputs, name, owner, each)
        if grid is not None and core_window(grid, core, bounds) is None:
            # no cell of the collection's grid has its centre in this core: no DEM here
            outputs = tuple(p for p in outputs if formats.output_kind(p, job.driver)[0] != "raster")
        if not outputs or (not each and _outside_hull(extents, core, spacing)):
            plan.empty.append(name)
            continue
        cap = float(tile_size) if not each else max(core[2] - core[0], core[3] - core[1])
        tile_job = job.replace(outputs=outputs, core=core, bounds=bounds, tap=tap, report=None)
        if outputs != all_outputs:
            tile_job = _only(tile_job)
        tile = Tile(job=tile_job, name=name, index=len(plan.tiles) + len(plan.skipped),
                    core=core, extent=extent, buffer=buffer, spacing=spacing,
                    cap=float(buffer) if buffer != "auto" else cap,
                    log_level=log_level)  # fmt: skip
        if _dem_outputs(tile_job):
            plan.dems[name] = _dem_outputs(tile_job)[0]
        if job.skip_existing:
            tile = _resume(plan, tile)
            if tile is None:
                continue
        if real_inputs is None:  # the tiles share the inputs: checked once, with the first
            tile.job.validate()
            real_inputs = real_input_paths(tile.job)
        else:
            tile.job.validate(real_inputs=real_inputs)
        plan.tiles.append(tile)
    if each:
        plan.warnings.extend(_cover_warnings([t.core for t in plan.tiles], extent))
    return plan


def _resume(plan: TilePlan, tile: Tile):
    """With ``skip_existing``: None (the tile is in ``plan.skipped``) when all its outputs
    exist; the tile without its DEM outputs when exactly those exist (a tile that owns no
    triangle writes its DEM cells only: it is run again for the rest, which it may write or
    not); the tile when none exist; an error naming them when some other part exists."""
    from tinbuild.batch import existing_outputs, partial_error

    there, missing, dem = existing_outputs(tile.job)
    if there and not missing:
        plan.skipped.append(tile)
        return None
    if there and sorted(there) == sorted(dem):
        plan.kept.add(tile.name)
        others = tuple(p for p in tile.job.outputs if p not in _dem_outputs(tile.job))
        return dataclasses.replace(tile, job=_only(tile.job.replace(outputs=others)))
    if there:
        raise partial_error(tile.name, there, missing)
    return tile


def _check_unique(outputs, name: str, owner: dict, each: bool) -> None:
    """No two tiles write the same file."""
    for path in outputs:
        real = os.path.realpath(path)
        if real in owner:
            raise ParameterError("outputs", f"tiles {owner[real]} and {name} would both write "
                                 f"{path}: put {{tile}} (or {{x}} {{y}}, {{col}} {{row}}"
                                 f"{', {stem}' if each else ''}) in every output")  # fmt: skip
        owner[real] = name


def _cover_warnings(cores, extent, most=2000) -> list:
    """With ``each``: where the files' extents overlap (written twice) or leave gaps inside
    the collection's extent (written by no tile)."""
    import numpy as np

    if len(cores) > most:
        return []
    xs = np.unique([v for c in cores for v in (c[0], c[2])] + [extent[0], extent[2]])
    ys = np.unique([v for c in cores for v in (c[1], c[3])] + [extent[1], extent[3]])
    count = np.zeros((len(ys) - 1, len(xs) - 1), dtype=np.int32)
    for x0, y0, x1, y1 in cores:
        i0, i1 = np.searchsorted(xs, [x0, x1])
        j0, j1 = np.searchsorted(ys, [y0, y1])
        count[j0:j1, i0:i1] += 1
    cell = np.outer(np.diff(ys), np.diff(xs))
    total = cell.sum()
    out = []
    for share, what in ((cell[count > 1].sum() / total, "overlap: triangles and cells there are "
                         "written by each tile that holds them"),
                        (cell[count == 0].sum() / total, "leave gaps: triangles and cells there "
                         "are written by no tile")):  # fmt: skip
        if share > 0:
            out.append(f"the input files' extents (the tiles' cores) {what} ({100 * share:.3g}% "
                       f"of the collection's extent); {opt('tile_size')} cuts cores that "
                       "cover it exactly once")  # fmt: skip
    return out


# --- one tile ----------------------------------------------------------------------------------


class _Stop(Exception):
    """Raised by the tile's hook to stop a run before anything is written: "grow" (to
    ``buffer``), "empty", "dem only" (it owns no triangle)."""

    def __init__(self, why: str, buffer=None):
        super().__init__(why)
        self.why, self.buffer = why, buffer


def _first_buffer(tile: Tile) -> float:
    if tile.buffer != "auto":
        return float(tile.buffer)
    return min(AUTO_SPACINGS * tile.spacing, tile.cap)


class _Records(logging.Handler):
    def __init__(self, into: list, level: int):
        super().__init__(level)
        self.into = into

    def emit(self, record):
        self.into.append((record.levelno, record.getMessage()))


@contextlib.contextmanager
def _captured(level: int):
    """The ``tinbuild`` logger's records, kept (not shown) while a tile runs."""
    saved = (log.handlers[:], log.level, log.propagate)
    records: list = []
    level = min(level, _NOTICE)  # the compile notice too (tinbuild._jit.NOTICE)
    log.handlers = [_Records(records, level)]
    log.setLevel(level)
    log.propagate = False
    try:
        yield records
    finally:
        log.handlers, log.level, log.propagate = saved[0], saved[1], saved[2]


def run_tile(tile: Tile, cancel=None) -> dict:
    """Run one tile; a summary dict (plain values, picklable) whatever happens.

    Keys: ``tile``, ``index``, ``core``, ``status`` ("done", "empty": nothing written, or
    "failed"), ``error``, ``buffer`` (the one used), ``certified``, ``reason`` (why not),
    ``certificate`` (:meth:`tinbuild.certify.Certificate.as_dict`), ``points`` (in the
    window), ``points_in_core``, ``triangles`` (written), ``outputs`` (files written),
    ``attempts``, ``seconds``, ``warnings`` and ``log`` (``(level, message)`` records).
    """
    t0 = time.perf_counter()
    s = _summary(tile)
    with _captured(tile.log_level) as records:
        try:
            _run_tile(tile, s, cancel, records)
        except Cancelled:
            s["error"] = "cancelled"
        except (TinbuildError, OSError, MemoryError) as exc:
            s["error"] = _one_line(exc, tile.names)
        except Exception as exc:  # a bug: the batch goes on, the tile says what happened
            log.debug("tile %s", tile.name, exc_info=True)
            s["error"] = f"{type(exc).__name__}: {_one_line(exc)}"
    # a run leaves no reference cycle (its TIN and rasters are freed by reference counting
    # before the worker's next tile: a cycle once grew a worker's memory by ~30 % of a tile's
    # with each tile). A full collection stays as a safety net after a big tile only: it costs
    # 50-100 ms among numba's objects, more than a tiny tile's whole run.
    if s["points"] >= GC_POINTS:
        gc.collect()
    s["log"] = records
    s["seconds"] = time.perf_counter() - t0
    return s


def _summary(tile: Tile, error=None) -> dict:
    """A tile's summary before it ran (see :func:`run_tile`)."""
    return {"tile": tile.name, "index": tile.index, "core": list(tile.core), "status": "failed",
            "error": error, "buffer": None, "certified": False, "reason": "",
            "certificate": None, "points": 0, "points_in_core": 0, "triangles": 0,
            "outputs": [], "attempts": 0, "seconds": 0.0, "warnings": [], "log": []}  # fmt: skip


def _one_line(exc: BaseException, names=None) -> str:
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.strerror}: {exc.filename}"
    text = exc.render(names) if isinstance(exc, TinbuildError) else str(exc)
    return " ".join((text or type(exc).__name__).split())


def _run_tile(tile: Tile, s: dict, cancel, records: list) -> None:
    """Attempts with growing buffers until the tile is certified (or nothing more can be done:
    :meth:`tinbuild.certify.Certificate.next_buffer`); the last one is written. An attempt
    given up for a larger buffer keeps only its info records (its warnings would repeat or
    contradict the next attempt's)."""
    from tinbuild.certify import certify, grow

    job, buffer = tile.job, _first_buffer(tile)
    points = _Points(tile)
    while True:
        s["buffer"], s["attempts"] = buffer, s["attempts"] + 1
        window = grow(tile.core, buffer)
        attempt = points.job(job, window, buffer)
        start = len(records)
        try:
            with _kernel_threads(len(attempt.points), _core_cells(tile)):
                result = _attempt(tile, attempt, window, cancel, s)
        except _Stop as stop:
            if stop.why == "empty":
                s["status"] = "empty"
                return
            records[start:] = [r for r in records[start:] if r[0] < logging.WARNING]
            if stop.why == "grow":
                buffer = stop.buffer
            else:  # owns no triangle: its DEM cells only, the same buffer
                log.info("the core owns no triangle: writing its DEM cells only")
                job = _only(job.replace(outputs=_dem_outputs(job)))
            # (the given-up attempt's TIN is freed here, by reference counting: a full
            # gc.collect() cost 0.2 s a retry among numba's many objects)
            continue
        except DegenerateInputError as exc:  # < 3 points in the window, or all collinear
            cert = certify(None, tile.core, window, tile.extent)
            _certificate(s, cert)
            nxt = _next(tile, cert, buffer)
            if nxt is not None:
                records[start:] = [r for r in records[start:] if r[0] < logging.WARNING]
                buffer = nxt
                continue
            log.info("no TIN in the window: %s", _one_line(exc, tile.names))
            s["status"] = "empty"
            return
        s["status"] = "done"
        s["outputs"] = list(result.written)
        s["triangles"] = int(result.keep.sum()) if result.keep is not None else 0
        s["warnings"] = list(result.warnings)
        return


def _core_cells(tile: Tile) -> float:
    """About how many DEM cells the tile's core holds (0 without a DEM output)."""
    res = tile.job.res
    if res is None or not _dem_outputs(tile.job):
        return 0.0
    x0, y0, x1, y1 = tile.core
    return (x1 - x0) / res[0] * (y1 - y0) / res[1]


@contextlib.contextmanager
def _kernel_threads(points: int, cells: float):
    """A small tile (few points, few DEM cells) runs the parallel kernels on this thread
    alone: starting their threads costs more than its work (100 files of 155 points with
    ``--each``: 5.2-6.4 s of CPU with two threads, 2.9-3.4 s with one, loaded machine, when
    they were numba's parallel kernels; tiles this small now mostly run as plain Python)."""
    from tinbuild._jit import set_threads, threads

    if points >= ONE_THREAD_POINTS or cells >= ONE_THREAD_CELLS:
        yield
        return
    before = threads()
    set_threads(1)
    try:
        yield
    finally:
        set_threads(before)


class _Points:
    """A tile's points, read once for a window that its first buffers fit in (twice the
    first: :func:`_read_box`), and again only for a larger one. They come from the tile's
    bins (:mod:`tinbuild.io.bins`: each input decompressed once for the batch), or from the
    inputs for a window beyond the bins (a LAZ file decompresses whole)."""

    def __init__(self, tile: Tile):
        self.tile, self.box, self.cloud = tile, None, None

    def job(self, job: Job, window, buffer: float) -> Job:
        """``job`` reading this ``window``'s points from the memory copy."""
        from tinbuild.certify import inside
        from tinbuild.io.lidar import in_window

        if self.box is None or not inside(window, self.box):
            self.box = _read_box(self.tile, buffer)
            self.cloud = _read(self.tile, self.box)
        xyz = self.cloud.xyz
        return job.replace(inputs=(), points=xyz[in_window(xyz, window)], crs=self.cloud.crs,
                           input_format=None, x=None, y=None, z=None, classes=None,
                           returns="all", layer=None, skip_bad_rows=False,
                           window=window)  # fmt: skip


def _read_box(tile: Tile, buffer: float) -> tuple:
    """The box a tile reads for an attempt with ``buffer``: with ``auto`` at least twice the
    first buffer (its first growths fit in it), at most the cap."""
    from tinbuild.certify import grow

    far = buffer if tile.buffer != "auto" else min(max(buffer, 2.0 * _first_buffer(tile)),
                                                   tile.cap)  # fmt: skip
    return grow(tile.core, far)


def _reader_options(job: Job, las_only: bool = False) -> dict:
    """The job's options for the point readers (``las_only``: those of :func:`read_las`)."""
    classes = job.classes if job.classes in (None, "all") else list(job.classes)
    options = {"classes": classes, "returns": job.returns, "skip_bad_rows": job.skip_bad_rows}
    if not las_only:
        options.update(input_format=job.input_format, x=job.x, y=job.y, z=job.z,
                       layer=job.layer)  # fmt: skip
    return options


def _read(tile: Tile, window):
    """The inputs' points inside ``window``: from the tile's bins where they hold it, else
    the pipeline's read."""
    from tinbuild.certify import inside
    from tinbuild.io.readers import read_points

    job, bins, where = tile.job, tile.bins, " ".join(f"{v:.12g}" for v in window)
    if bins is not None and inside(window, bins.box):
        from types import SimpleNamespace

        from tinbuild.io.bins import load

        xyz = load(bins, window, _reader_options(job, las_only=True))
        log.info("read %d points inside %s from the tile's bins", len(xyz), where)
        return SimpleNamespace(xyz=xyz, crs=bins.crs)
    if bins is not None:
        log.info("the window %s reaches beyond the tile's bins: reading the inputs", where)
    cloud = read_points(list(job.inputs), crs=job.crs, window=window, **_reader_options(job))
    for message in cloud.warnings:
        log.warning("%s", message)
    log.info("read %d points inside %s", len(cloud.xyz), where)
    return cloud


@contextlib.contextmanager
def _binned(plan: TilePlan, jobs: int, cancel):
    """``plan`` with every tile's bins (:func:`tinbuild.io.bins.binned`: each input read once,
    in ``jobs`` processes), removed on leaving. A single tile reads its inputs itself."""
    from tinbuild.io.bins import binned

    if len(plan.tiles) < 2:
        yield plan
        return
    job = plan.tiles[0].job
    boxes = [_read_box(t, _first_buffer(t)) for t in plan.tiles]
    with binned(job.inputs, boxes, _reader_options(job), crs=job.crs, jobs=jobs, cancel=cancel,
                near=job.outputs[0]) as done:  # fmt: skip
        for message in done.warnings:
            log.warning("%s", message)
        for message in done.notes:
            log.info("%s", message)
        log.info("read %d points of %d input(s) into the bins of %d tiles in %.2f s",
                 done.points, len(job.inputs), len(plan.tiles), done.seconds)  # fmt: skip
        tiles = [dataclasses.replace(t, bins=b) for t, b in zip(plan.tiles, done.tiles,
                                                                strict=True)]  # fmt: skip
        yield dataclasses.replace(plan, tiles=tiles)


def _next(tile: Tile, cert, buffer: float):
    """The next buffer of an ``auto`` tile, or None (a fixed buffer is tried once)."""
    if tile.buffer != "auto":
        return None
    return cert.next_buffer(buffer, tile.cap, _first_buffer(tile))


def _dem_outputs(job: Job) -> tuple:
    return tuple(p for p in job.outputs if formats.output_kind(p, job.driver)[0] == "raster")


#: The options of DEM outputs, and of the other outputs, and their values when unused.
_DEM_OPTIONS = {"also": (), "res": None, "bounds": None, "tap": False, "like": None, "co": {},
                "overviews": False, "z_factor": None, "azimuth": None, "altitude": None,
                "slope_percent": False, "zero_for_flat": False}  # fmt: skip
_TIN_OPTIONS = {"contours": None, "contour_base": None}


def _only(job: Job) -> Job:
    """The job without the options of the output kinds it no longer has (a tile whose core
    holds no cell of the grid, or owns no triangle): they would be errors or warnings there."""
    dems = _dem_outputs(job)
    if not dems:
        return job.replace(**_DEM_OPTIONS)
    if len(dems) == len(job.outputs):
        return job.replace(**_TIN_OPTIONS)
    return job


def _certificate(s: dict, cert) -> None:
    s["certified"], s["reason"], s["certificate"] = cert.certified, cert.reason(), cert.as_dict()


def _attempt(tile: Tile, job: Job, window, cancel, s: dict):
    """One run of the tile's job with this window; its hook certifies the TIN before the
    work goes on, and stops the run (:class:`_Stop`) when a larger buffer is needed, the tile
    is empty, or it owns no triangle but has DEM cells."""
    import numpy as np

    from tinbuild.certify import certify, owned_triangles
    from tinbuild.pipeline import run

    def after(name, state):
        if name == "read":
            xyz = state.xyz
            x0, y0, x1, y1 = tile.core
            s["points"] = len(xyz)
            s["points_in_core"] = int(
                np.count_nonzero(
                    (xyz[:, 0] >= x0) & (xyz[:, 0] < x1) & (xyz[:, 1] >= y0) & (xyz[:, 1] < y1)
                )
            )
        if name != "triangulate":
            return
        cert = certify(state.result.tin, tile.core, window, tile.extent)
        _certificate(s, cert)
        log.info("buffer %g: %s", s["buffer"], "certified" if cert.certified else cert.reason())
        nxt = _next(tile, cert, s["buffer"])
        if nxt is not None:
            raise _Stop("grow", nxt)
        if cert.empty:
            raise _Stop("empty")
        tin = state.result.tin
        if (
            _dem_outputs(job) != job.outputs
            and not owned_triangles(tin.points, tin.triangles, tile.core).any()
        ):
            if not _dem_outputs(job):
                raise _Stop("empty")
            raise _Stop("dem only")

    return run(job, after_step=after, cancel=cancel, names=tile.names)


# --- a batch -----------------------------------------------------------------------------------


def _init_worker() -> None:
    """A worker process: single-threaded kernels (N workers use N cores), no Ctrl-C of its
    own (the parent stops the batch), no log output of its own (run_tile captures it)."""
    import signal

    from tinbuild._jit import set_threads

    set_threads(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # (started from the command's run thread, which blocks them: the parent's signal guard)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, (signal.SIGINT, signal.SIGTERM))
    log.addHandler(logging.NullHandler())
    log.propagate = False


def run_tiles(plan: TilePlan, *, jobs: int = 1, cancel=None, names=None, scheduler=None,
              mosaic=None, progress=None) -> Batch:  # fmt: skip
    """Run the tiles of ``plan``: in this process (``jobs`` 1), in ``jobs`` worker processes
    (spawned fresh, single-threaded kernels) or on a dask.distributed cluster (``scheduler``:
    its address, ``tcp://host:8786``, or a ``distributed.Client``; not with ``jobs`` > 1).
    Each finished tile is logged ("tile 17/240 ...", info) with its own log records; a failed
    tile does not stop the others. ``cancel`` (a callable) stops starting new tiles:
    :class:`~tinbuild.errors.Cancelled` is raised once the running ones finished, with the
    :class:`Batch` so far as its ``batch``. ``names(param)`` names the parameters in messages
    (a module-level function, for the workers).

    Run here, every input is first read once into the tiles' bins (:func:`_binned`), removed
    afterwards; on a cluster each tile reads its own window of the inputs (the bins are local
    files, and the workers may be other machines).

    ``mosaic`` (a ``.vrt`` or ``.tif`` path) is written after the tiles when none failed
    (``Batch.mosaic``; else ``Batch.mosaic_error`` says why not); the batch's ``job.report``
    is written at the end (:func:`tinbuild.batch.batch_report`), also when tiles failed.
    Both are checked before any work. ``progress(label, done, total)`` is called as each tile
    finishes (label ``writing N tiles``), as :func:`tinbuild.run` reports each output."""
    from tinbuild import batch as batches

    if not (isinstance(jobs, int) and jobs >= 1):
        raise ParameterError("jobs", f"{opt('jobs')} must be a whole number >= 1, not {jobs!r}")
    batches.check_scheduler(scheduler, jobs)
    mosaic_plan = batches.check_batch(plan, mosaic)
    t0 = time.perf_counter()
    binning = _binned(plan, jobs, cancel) if scheduler is None else contextlib.nullcontext(plan)
    with binning as plan:
        return _run_tiles(plan, t0, jobs=jobs, cancel=cancel, names=names, scheduler=scheduler,
                          mosaic=mosaic, mosaic_plan=mosaic_plan, progress=progress)  # fmt: skip


def _run_tiles(plan: TilePlan, t0: float, *, jobs, cancel, names, scheduler, mosaic, mosaic_plan,
               progress) -> Batch:  # fmt: skip
    from tinbuild import batch as batches

    where = scheduler if scheduler is None or isinstance(scheduler, str) else "a Client"
    settings = {"jobs": jobs, "scheduler": where, "mosaic": mosaic and os.fspath(mosaic)}
    batch = Batch(plan=plan, settings=settings)
    if names is not None:
        plan = dataclasses.replace(plan, tiles=[dataclasses.replace(t, names=names)
                                                for t in plan.tiles])  # fmt: skip
        batch.plan = plan
    for message in plan.warnings:
        log.warning("%s", render(message, names))
    if plan.empty:
        log.info("%d tile(s) outside the inputs' hull: empty, not run", len(plan.empty))
    if plan.skipped:
        log.info("%d tile(s) skipped: their outputs exist", len(plan.skipped))
    seen: set = set()

    def finished(summary):
        batch.summaries.append(summary)
        _report_tile(summary, len(batch.summaries), len(plan.tiles), seen)
        if progress is not None:
            progress(f"writing {len(plan.tiles)} tiles", len(batch.summaries), len(plan.tiles))

    try:
        if scheduler is not None and plan.tiles:
            batches.run_on_dask(plan.tiles, scheduler, cancel, finished, run_tile, _summary)
        elif jobs == 1 or len(plan.tiles) <= 1:
            for tile in plan.tiles:
                if cancel is not None and cancel():
                    raise Cancelled("cancelled")
                finished(run_tile(tile, cancel=cancel))
        else:
            _pool(plan, jobs, cancel, finished)
    except Cancelled as exc:
        batch.seconds = time.perf_counter() - t0
        exc.batch = batch
        raise
    for tile in plan.skipped:
        s = _summary(tile)
        s.update(status="skipped", certified=None, outputs=batches.existing_outputs(tile.job)[0])
        batch.summaries.append(s)
    batch.summaries.sort(key=lambda s: s["index"])
    error = None
    if mosaic_plan is not None:
        try:
            batches.write_mosaic(batch, mosaic_plan)
        except (TinbuildError, OSError) as exc:  # the report still says what the tiles did
            batch.mosaic_error, error = _one_line(exc, names), exc
    batch.seconds = time.perf_counter() - t0
    if plan.job is not None and plan.job.report is not None:
        batches.write_batch_report(batch)
    if error is not None:
        error.batch = batch
        raise error
    return batch


def _pool(plan: TilePlan, jobs: int, cancel, finished) -> None:
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
    tiles = [dataclasses.replace(t, job=t.job.replace(threads=1)) for t in plan.tiles]
    stopped = False
    with ProcessPoolExecutor(max_workers=min(jobs, len(tiles)), mp_context=context,
                             initializer=_init_worker) as pool:  # fmt: skip
        pending = {pool.submit(run_tile, t): t for t in tiles}
        while pending:
            done, _ = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
            for future in done:
                tile = pending.pop(future)
                if future.cancelled():
                    continue
                try:
                    finished(future.result())
                except Exception as exc:  # the worker died (killed, out of memory, a crash)
                    finished(_summary(tile, f"its worker process died ({type(exc).__name__})"))
            if not stopped and cancel is not None and cancel():
                stopped = True
                for future in pending:
                    future.cancel()
    if stopped:
        raise Cancelled("cancelled")


def _report_tile(s: dict, done: int, total: int, seen: set) -> None:
    """A finished tile in the log: its records (each warning once per batch), a progress line,
    its failure or lack of certificate."""
    for level, message in s["log"]:
        if level >= _NOTICE:  # warnings, and the compile notice of each worker, once a batch
            if message in seen:
                continue
            seen.add(message)
        log.log(level, "tile %s: %s", s["tile"], message)
    what = {"done": f"{len(s['outputs'])} file(s)", "empty": "empty, nothing written",
            "failed": "failed"}[s["status"]]  # fmt: skip
    cert = (
        ""
        if s["buffer"] is None
        else (
            f", buffer {s['buffer']:g}" + (", certified" if s["certified"] else ", NOT certified")
        )
    )
    log.info("tile %d/%d %s: %s%s (%.2f s)", done, total, s["tile"], what, cert, s["seconds"])
    if s["status"] == "failed":
        log.error("tile %s failed: %s", s["tile"], s["error"])
    elif not s["certified"]:
        log.warning("tile %s is not certified with a buffer of %g (%s): its core may differ "
                    "from one run over the whole collection", s["tile"], s["buffer"] or 0,
                    s["reason"] or "no certificate")  # fmt: skip
