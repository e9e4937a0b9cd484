"""One tile: its cells loaded, its TIN certified, its core written (:func:`run_tile`).

A tile loads the points of whole index cells from the batch's store
(:class:`tinbuild.collection.index.Store`): first every cell of its *window* (the core grown by
the buffer: ``buffer="auto"``, :data:`tinbuild.collection.plan.AUTO_SPACINGS` local point
spacings), then the cells its certificate names (:mod:`tinbuild.collection.certify`). It runs
its Job with those points (:func:`tinbuild.run`, its ``cloud``), and the hook after
``triangulate`` certifies the TIN: the cells the certificate names are read and tested
exactly; when none of their points breaks it the run goes on and writes the core, otherwise
(``auto``) they are loaded and the tile is triangulated again, until it is certified. A fixed
buffer is one attempt, certified or not (its summary says why not).

``run_tile(tile) -> dict`` is a plain picklable function of a picklable
:class:`~tinbuild.collection.plan.Tile`, returning a plain dict: any executor can run it.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import math
import time

import numpy as np

from tinbuild.collection.plan import AUTO_SPACINGS, Tile, _dem_outputs, _only, kernels_of
from tinbuild.errors import Cancelled, DegenerateInputError, InputError, TinbuildError, opt
from tinbuild.job import Job

__all__ = ["run_tile"]

log = logging.getLogger("tinbuild")

#: tinbuild._jit.NOTICE ("compiling tinbuild's kernels once"; not imported: it imports numba).
_NOTICE = 25

#: A tile with at least this many points is followed by a full gc.collect() (run_tile).
GC_POINTS = 500_000

#: Below these a tile runs the parallel (DEM) kernels on one thread (_kernel_threads).
ONE_THREAD_POINTS = 20_000
ONE_THREAD_CELLS = 250_000


class _Log(list):
    """A tile's ``(level, message)`` records; ``dropped``: the texts left out."""

    dropped: set


class _Stop(Exception):
    """Raised by the tile's hook to stop a run before anything is written: "grow" (the
    certificate named points to load), "empty", "pieces" (a tile of the first pass is done)."""

    def __init__(self, why: str):
        super().__init__(why)
        self.why = why


class _Records(logging.Handler):
    """A tile's log records; those the batch says once for all its tiles (tagged
    ``tinbuild_about``: the duplicates merged, the lines cut at the hull, the notes of reading
    the line files) are left out, their texts kept in ``dropped``."""

    def __init__(self, into: list, level: int):
        super().__init__(level)
        self.into = into
        self.dropped: set = set()

    def emit(self, record):
        if getattr(record, "tinbuild_about", None) is not None:
            self.dropped.add(record.getMessage())
            return
        self.into.append((record.levelno, record.getMessage()))


@contextlib.contextmanager
def _captured(level: int):
    """The ``tinbuild`` logger's records, kept (not shown) while a tile runs."""
    saved = (log.handlers[:], log.level, log.propagate)
    records = _Log()
    level = min(level, _NOTICE)  # the compile notice too (tinbuild._jit.NOTICE)
    handler = _Records(records, level)
    records.dropped = handler.dropped
    log.handlers = [handler]
    log.setLevel(level)
    log.propagate = False
    try:
        yield records
    finally:
        log.handlers, log.level, log.propagate = saved[0], saved[1], saved[2]


def run_tile(tile: Tile, cancel=None) -> dict:
    """Run one tile; a summary dict (plain values, picklable) whatever happens.

    Keys: ``tile``, ``index``, ``core``, ``status`` ("done", "empty": nothing written, or
    "failed"), ``error``, ``buffer`` (the first window's), ``certified``, ``reason`` (why not),
    ``certificate`` (:meth:`tinbuild.collection.certify.Certificate.as_dict`), ``points``
    (loaded), ``points_in_core``, ``cells`` (index cells loaded), ``fetched`` (points of the
    cells its certificates named), ``triangles`` (written), ``outputs`` (files written),
    ``attempts`` (triangulations), ``seconds``, ``warnings`` (of the run that wrote) and ``log``
    (``(level, message)`` records).
    """
    t0 = time.perf_counter()
    s = _summary(tile)
    with _captured(tile.log_level) as records, kernels_of(tile.job):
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
            "certificate": None, "points": 0, "points_in_core": 0, "cells": 0, "fetched": 0,
            "duplicates": 0, "triangles": 0, "outputs": [], "attempts": 0, "seconds": 0.0,
            "warnings": [], "log": [], "volume": None, "flatten": None,
            "simplify": None}  # fmt: skip


def _one_line(exc: BaseException, names=None) -> str:
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.strerror}: {exc.filename}"
    text = exc.render(names) if isinstance(exc, TinbuildError) else str(exc)
    return " ".join((text or type(exc).__name__).split())


class _Cells:
    """The points a tile loaded: whole cells of the index, in the order they came (within a
    cell, the one run's order)."""

    def __init__(self, tile: Tile):
        self.store = store = tile.store
        self.grid = store.grid
        self.loaded = np.zeros(self.grid.cells, dtype=np.uint8)
        self.rows = np.empty((0, len(store.columns)))
        self.cell = np.empty(0, np.int64)  # the cell of each row
        self.square = None  # a box every cell meeting which is loaded
        self.line_box = None  # the box whose breakline pieces the tile triangulates
        self.line_also = None  # with tolerance: more pieces it triangulates ((s,) bool)
        self.pieces = None  # with tolerance: the batch's pieces (xy, segments, their boxes)
        self.fetched = 0

    def first(self, tile: Tile, buffer: float) -> None:
        """Load the cells the tile looks at first
        (:func:`tinbuild.collection.window.first_cells`)."""
        from tinbuild.collection.window import first_cells

        cells, self.square = first_cells(self.store, tile.core, buffer, tile.buffer == "auto")
        self.add(*self.store.points_of(cells[self.loaded[cells] == 0], grouped=False))
        self.loaded[cells] = 1

    def blocks(self, tile: Tile, lat) -> tuple:
        """With ``z_tolerance``: load the points of the blocks that meet the closed core
        (:func:`tinbuild.blocks.block_range`), and only those: the tile simplifies exactly
        those blocks, each as the one run does. Returns their index range."""
        from tinbuild.blocks import block_range
        from tinbuild.collection.window import _span_cells

        i0, j0, i1, j1 = rng = block_range(lat, tile.core)
        hx, hy = 0.5 * lat.dx, 0.5 * lat.dy
        box = (lat.x_of(i0) - hx, lat.y_of(j0) - hy, lat.x_of(i1) + hx, lat.y_of(j1) + hy)
        g = self.grid
        count2d = np.asarray(self.store.count).reshape(g.ny, g.nx)
        cells = _span_cells(g, count2d, g.span(box))
        rows, cell = self.store.points_of(cells, grouped=False)
        ij = lat.indices(rows[:, :2])
        if ij is None:
            raise InputError(f"{opt('z_tolerance')} in tiles: the inputs' cell centres are not on "
                             "the first raster's lattice")  # fmt: skip
        i, j = ij
        keep = (i >= i0) & (i <= i1) & (j >= j0) & (j <= j1)
        self.add(rows[keep], cell[keep])
        self.loaded[cells] = 1
        self.square = self.line_box = box
        return rng

    def around(self, bad: np.ndarray) -> np.ndarray:
        """``bad`` and their 8 neighbours that hold points and are not loaded."""
        g = self.grid
        j, i = np.divmod(bad, g.nx)
        out = [bad]
        for dj in (-1, 0, 1):
            for di in (-1, 0, 1):
                jj, ii = j + dj, i + di
                ok = (jj >= 0) & (jj < g.ny) & (ii >= 0) & (ii < g.nx)
                out.append(jj[ok] * g.nx + ii[ok])
        cells = np.unique(np.concatenate(out))
        cells = cells[(self.loaded[cells] == 0) & (np.asarray(self.store.count)[cells] > 0)]
        return cells

    def add(self, rows, cell) -> None:
        if len(rows):
            self.rows = np.concatenate([self.rows, rows]) if len(self.rows) else rows
            self.cell = np.concatenate([self.cell, cell])
        self.loaded[np.unique(cell)] = 1

    def close(self, tol: float) -> None:
        """Load the cells whose points lie within ``tol`` of a loaded point, until none does:
        ``tolerance`` merges chains of points in the one run's order, so a tile whose loaded
        points have no other point within ``tol`` merges them as the one run does."""
        g = self.grid
        r = math.ceil(tol / g.size) + 1
        while True:
            cand = self._candidates(self.loaded, r)
            if not len(cand):
                return
            mark = np.zeros(g.cells, np.uint8)
            mark[cand] = 1
            zone = (_dilated(mark, g, r) & (self.loaded == 1))[self.cell]
            if not self._add_near(self.rows[zone, :2], cand, tol):
                return

    def near(self, xy: np.ndarray, tol: float) -> bool:
        """Load the cells whose points lie within ``tol`` of a point of ``xy`` (k, 2); whether
        there were such."""
        if not len(xy):
            return False
        g = self.grid
        mark = np.zeros(g.cells, np.uint8)
        mark[g.ids(xy[:, 0], xy[:, 1])] = 1  # (clamped to the grid: its edge cells)
        cand = self._candidates(mark, math.ceil(tol / g.size) + 1)
        return bool(len(cand)) and self._add_near(xy, cand, tol)

    def _candidates(self, mark, r: int) -> np.ndarray:
        count = np.asarray(self.store.count)
        return np.flatnonzero(_dilated(mark, self.grid, r) & (self.loaded == 0) & (count > 0))

    def _add_near(self, a: np.ndarray, cand: np.ndarray, tol: float) -> bool:
        """Load the cells of ``cand`` that hold a point within ``tol`` of one of ``a``."""
        from tinbuild.kernels.cells import within_tolerance

        rows, cell = self.store.points_of(cand)
        hit = within_tolerance(np.ascontiguousarray(a[:, 0]), np.ascontiguousarray(a[:, 1]),
                               np.ascontiguousarray(rows[:, 0]),
                               np.ascontiguousarray(rows[:, 1]), float(tol))  # fmt: skip
        bad = np.unique(cell[hit.astype(bool)])
        if not len(bad):
            return False
        keep = np.isin(cell, bad)
        self.add(rows[keep], cell[keep])
        return True

    def cloud(self, job: Job):
        """The points as the pipeline's read step would give them (tinbuild.run's cloud)."""
        from tinbuild.io.read.readers import PointCloud

        columns, rows = self.store.columns, self.rows
        if "seq" in columns:  # the one run's order (tolerance merges in it)
            rows = rows[np.argsort(rows[:, columns.index("seq")], kind="stable")]
        xyz = np.ascontiguousarray(rows[:, :3])
        value = None
        if "value" in columns:
            value = np.ascontiguousarray(rows[:, columns.index("value")])
        return PointCloud(xyz=xyz, crs=self.store.crs, warnings=[], n_bad_rows=0, n_filtered=0,
                          sources=list(job.inputs),
                          source_of_row=np.broadcast_to(np.int32(0), (len(xyz),)), value=value,
                          value_fields=list(self.store.value_fields))  # fmt: skip


def _close(tile: Tile, cells: _Cells, tol: float) -> None:
    """``tolerance``: the tile's points and line vertices closed under "within ``tol``" (the
    one run merges them greedily in its order, points first, so a point or line vertex merges
    as there when the tile holds every point and line vertex within ``tol`` of it, and theirs):
    the points within ``tol`` of the loaded ones (:meth:`_Cells.close`) and of the line
    vertices of its pieces (those meeting its line box and those added), and the pieces of
    every line vertex within ``tol`` of those (with its whole chain of line vertices within
    ``tol`` of each other, which the batch numbered), until nothing is added (the batch's
    pieces: :func:`tinbuild.collection.pieces.prepare_line_pieces`)."""
    import os

    from tinbuild.breaklines import pieces_meeting
    from tinbuild.collection.pieces import LINE_PIECES
    from tinbuild.kernels.cells import within_tolerance

    cells.close(tol)
    job = tile.job
    if not (job.breaklines or job.soft_breaklines or job.clip is not None or job.flatten):
        return  # (a first pass over the points alone)
    if cells.pieces is None:
        path = os.path.join(tile.store.folder, LINE_PIECES)
        if not os.path.exists(path):
            return
        with np.load(path) as got:
            xy, seg, group = got["xy"], got["seg"], got["group"]
        a, b = xy[seg[:, 0]], xy[seg[:, 1]]
        cells.pieces = xy, seg, group, np.minimum(a, b), np.maximum(a, b)
    xy, seg, group, lo, hi = cells.pieces
    box = cells.square if cells.line_box is None else cells.line_box
    take = pieces_meeting(lo, hi, box)
    if cells.line_also is not None:
        take |= cells.line_also
    seen, points = np.zeros(len(xy), bool), 0  # the rows and points already looked around
    while True:
        chosen = np.zeros(len(xy), bool)
        chosen[seg[take].ravel()] = True
        fresh = chosen & ~seen
        ref = np.concatenate([xy[fresh], cells.rows[points:, :2]])
        seen |= chosen
        points = len(cells.rows)
        rest = np.flatnonzero(~chosen)
        hit = within_tolerance(np.ascontiguousarray(ref[:, 0]), np.ascontiguousarray(ref[:, 1]),
                               np.ascontiguousarray(xy[rest, 0]),
                               np.ascontiguousarray(xy[rest, 1]), float(tol))  # fmt: skip
        need = np.isin(group, group[rest[hit.astype(bool)]]) | np.isin(group, group[fresh])
        new = need & ~chosen
        if new.any():
            take |= new[seg].any(axis=1)
        grew = cells.near(xy[fresh | new], tol)
        if grew:
            cells.close(tol)
        if not (new.any() or grew):
            break
    cells.line_also = take


def _dilated(mask: np.ndarray, grid, r: int) -> np.ndarray:
    """(cells,) bool: the cells within ``r`` cells (in x and in y) of a cell of ``mask``."""
    m = mask.reshape(grid.ny, grid.nx).astype(np.int64)
    c = np.zeros((grid.ny + 1, grid.nx + 1), np.int64)
    c[1:, 1:] = m.cumsum(axis=0).cumsum(axis=1)
    j0 = np.clip(np.arange(grid.ny) - r, 0, grid.ny)
    j1 = np.clip(np.arange(grid.ny) + r + 1, 0, grid.ny)
    i0 = np.clip(np.arange(grid.nx) - r, 0, grid.nx)
    i1 = np.clip(np.arange(grid.nx) + r + 1, 0, grid.nx)
    total = c[j1][:, i1] - c[j0][:, i1] - c[j1][:, i0] + c[j0][:, i0]
    return (total > 0).ravel()


def _local_spacing(tile: Tile) -> float:
    """The typical point spacing around the core, from the index's counts (the cells around
    the core that hold points), or the collection's."""
    g, store = tile.store.grid, tile.store
    i0, j0, i1, j1 = g.span(tile.core)
    counts = np.asarray(store.count).reshape(g.ny, g.nx)[j0 : j1 + 1, i0 : i1 + 1]
    full = np.count_nonzero(counts)
    if not full:
        return store.spacing
    return math.sqrt(full * g.size * g.size / float(counts.sum()))


def _first_buffer(tile: Tile) -> float:
    if tile.buffer != "auto":
        return float(tile.buffer)
    return AUTO_SPACINGS * _local_spacing(tile)


def _run_tile(tile: Tile, s: dict, cancel, records: list) -> None:
    """Attempts until the tile is certified (``auto``; a fixed buffer is tried once); the last
    one writes. An attempt given up for more points keeps only its info records (its warnings
    would repeat or contradict the next attempt's)."""
    if tile.store is None:
        raise TinbuildError("a tile reads the batch's store: run it with run_tiles, or inside "
                            "tinbuild.collection.stored(plan)")  # fmt: skip
    if tile.job.flatten is not None and tile.water is None:
        raise TinbuildError("a tile with flatten takes the batch's water bodies (cut to the "
                            "collection's hull, with their levels): run it with "
                            "run_tiles")  # fmt: skip
    job, buffer = tile.job, _first_buffer(tile)
    cells = _Cells(tile)
    s["buffer"] = buffer
    blocks = None
    if job.z_tolerance is not None:  # the blocks meeting the core, no buffer, no certificate
        from tinbuild.pipeline import raster_blocks

        lat = raster_blocks(job)
        blocks = (lat, cells.blocks(tile, lat))
        s["buffer"] = 0.0
    else:
        cells.first(tile, buffer)
    while True:
        if job.tolerance:
            _close(tile, cells, job.tolerance)
        s["attempts"] += 1
        start = len(records)
        try:
            with _kernel_threads(len(cells.rows), _core_cells(tile)):
                result = _attempt(tile, job, cells, cancel, s, buffer, blocks)
        except _Stop as stop:
            if stop.why in ("empty", "pieces"):
                s["status"] = "empty" if stop.why == "empty" else "done"
                return
            records[start:] = [r for r in records[start:] if r[0] < logging.WARNING]
            # (the given-up attempt's TIN is freed here, by reference counting: a full
            # gc.collect() cost 0.2 s a retry among numba's many objects)
            continue
        except DegenerateInputError as exc:  # < 3 points loaded, or all collinear
            if blocks is None and _no_tin(tile, cells, s, buffer):
                records[start:] = [r for r in records[start:] if r[0] < logging.WARNING]
                buffer *= 2.0
                cells.first(tile, buffer)
                continue
            log.info("no TIN: %s", _one_line(exc, tile.names))
            s["status"] = "empty"
            if blocks is not None:  # (its blocks hold no TIN: nor does the one run there)
                s["certified"], s["reason"] = True, "its blocks hold no TIN"
            return
        s["status"] = "done"
        s["outputs"] = list(result.written)
        s["triangles"] = int(result.keep.sum()) if result.keep is not None else 0
        s["warnings"] = [w for w in result.warnings if w not in records.dropped]
        if result.volume is not None:  # its exact parts: the batch adds them up
            s["volume"] = result.volume.tile_parts()
        return


def _blocks_certified(tile: Tile, cells: _Cells, s: dict, blocks) -> None:
    """With ``z_tolerance``: every block meeting the core is closed -- each of its four
    sides (cut to the collection's lattice extent) holds all its cells -- so that its
    triangles depend on its points alone (:mod:`tinbuild.blocks`); else the tile fails, with
    the block named (nodata on a block line would let the one run's triangles reach across)."""
    from tinbuild.blocks import open_blocks

    lat, rng = blocks
    ij = lat.indices(cells.rows[:, :2])
    hull = np.asarray(tile.store.hull, dtype=np.float64).reshape(-1, 2)
    ext = lat.indices(np.asarray([hull.min(axis=0), hull.max(axis=0)]))
    bad = open_blocks(ij[0], ij[1], lat, rng, ext)
    if bad is not None:
        raise InputError(f"{opt('z_tolerance')} in tiles: the block of cells {bad} has nodata on "
                         "its lines, so the tiled TIN could differ from one run there: run the "
                         "raster in one piece (or fill its nodata)")  # fmt: skip
    s["certified"], s["reason"] = True, "the simplification's blocks meeting the core are closed"


def _simplify_figures(tile: Tile, cells: _Cells, tin, simplified) -> dict:
    """The tile's share of the simplification's figures: its core's distinct points (merged
    as the one run merges them), the TIN's vertices in the core, the sum of squares of the
    core points' errors (the TIN's interpolation), and the largest error of every point of the
    tile's blocks (the kernel's proved bound: the one run's over the same triangles, so the
    largest over the tiles is the one run's). A core side on the collection's last column or
    row holds it (with ``each`` no core would)."""
    from tinbuild.simplification import _merged

    hull = np.asarray(tile.store.hull, dtype=np.float64).reshape(-1, 2)
    top = hull.max(axis=0)

    def in_core(xy):
        x0, y0, x1, y1 = tile.core
        x, y = xy[:, 0], xy[:, 1]
        right = (x < x1) | ((x == x1) & (x1 >= top[0]))
        up = (y < y1) | ((y == y1) & (y1 >= top[1]))
        return (x >= x0) & right & (y >= y0) & up

    xyz = cells.cloud(tile.job).xyz
    xyz = xyz[in_core(xyz)]
    pts = xyz if len(xyz) < 3 else _merged(xyz, tile.job.duplicates, 0.0)[2]
    err = np.abs(tin.interpolate(pts[:, :2]) - pts[:, 2]) if len(pts) else np.zeros(0)
    kept = int(np.count_nonzero(in_core(tin.points)))
    return {
        "points_in": int(len(pts)),
        "points_kept": kept,
        "sum_squares": float(np.sum(err * err)),
        "max_error": float(simplified.max_error),
    }


def _no_tin(tile: Tile, cells: _Cells, s: dict, buffer: float) -> bool:
    """No TIN in the loaded points: True when more points may give one that reaches the core
    (the collection's hull meets it and some cell is not loaded yet), else the tile is
    certified empty (False)."""
    from tinbuild.collection.certify import Certificate, _margin
    from tinbuild.ownership import grow

    store = tile.store
    near = store.meets_hull(grow(tile.core, _margin(tile.core)))
    more = bool(np.any((np.asarray(store.count) > 0) & (cells.loaded == 0)))
    cert = Certificate(no_tin=near and more)
    _certificate(s, cert)
    return near and more and tile.buffer == "auto"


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


def _certificate(s: dict, cert) -> None:
    s["certified"], s["reason"], s["certificate"] = cert.certified, cert.reason(), cert.as_dict()


def _certify(tile: Tile, tin, cells: _Cells, s: dict, buffer: float, wet=None):
    """The tile's certificate: the cells it names read and checked, nearest first, in bands
    of distance from the core (up to ``buffer``, then each twice as far); with ``auto`` the
    first band's cells that hold points breaking it are loaded (:class:`_Stop` "grow":
    triangulate again)."""
    from tinbuild.collection.certify import certify

    extra, sides = _reach(tile, tin, wet)
    cert = certify(tin, tile.core, tile.store, cells.loaded, cells.square, extra, sides)
    for ring in cert.rings(max(buffer, tile.store.grid.size)):
        rows, cell = tile.store.points_of(ring)
        s["fetched"] += len(rows)
        bad = cert.check(rows, cell)
        if len(bad):
            _certificate(s, cert)
            if tile.buffer != "auto":
                break
            more = cells.around(bad)
            keep = np.isin(cell, more)
            cells.add(rows[keep], cell[keep])
            rows, cell = tile.store.points_of(np.setdiff1d(more, cell[keep]))
            cells.add(rows, cell)
            log.info("attempt %d: %s; loading the %d cell(s) around them", s["attempts"],
                     cert.reason(), len(more))  # fmt: skip
            raise _Stop("grow")
    _certificate(s, cert)
    log.info("attempt %d: %s", s["attempts"], "certified" if cert.certified else cert.reason())
    return cert


def _lines_certified(tile: Tile, tin, cells: _Cells, left_out, s: dict, buffer: float,
                     wet=None) -> None:  # fmt: skip
    """With breaklines: no piece the tile left out (:func:`tinbuild.breaklines.pieces_in`)
    comes near a triangle at the core -- its box misses the box of every circumdisc of the
    triangles touching the core (float, grown by a margin far above its rounding: it errs
    towards "near") -- else the pieces there are added (:class:`_Stop` "grow"). Then every
    constrained edge and every line vertex in those discs is the tile's, and the certificate
    of the points (:func:`tinbuild.collection.certify.certify`, plain emptiness of each disc:
    stricter than the constrained one, which ignores points hidden behind a breakline) proves
    the triangles at the core are the one run's constrained Delaunay triangles."""
    if left_out is None or not len(left_out):
        return
    from tinbuild.collection.certify import _margin
    from tinbuild.kernels.cells import touching
    from tinbuild.ownership import grow

    px, py = np.ascontiguousarray(tin.points[:, 0]), np.ascontiguousarray(tin.points[:, 1])
    triangles = np.ascontiguousarray(tin.triangles, dtype=np.int32)
    mask = touching(px, py, triangles, np.asarray(grow(tile.core, _margin(tile.core)),
                                                  np.float64)).astype(bool)  # fmt: skip
    extra, _ = _reach(tile, tin, wet)
    if extra is not None:
        mask |= extra.astype(bool)
    if not mask.any():
        return
    t = triangles[mask]
    ax, ay = px[t[:, 0]], py[t[:, 0]]
    bx, by = px[t[:, 1]] - ax, py[t[:, 1]] - ay
    cx, cy = px[t[:, 2]] - ax, py[t[:, 2]] - ay
    d = 2.0 * (bx * cy - by * cx)
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (cy * (bx * bx + by * by) - by * (cx * cx + cy * cy)) / d
        uy = (bx * (cx * cx + cy * cy) - cx * (bx * bx + by * by)) / d
    r = np.hypot(ux, uy)
    scale = max(float(np.abs(tin.points[:, :2]).max()), 1.0)
    r = r * (1.0 + 1e-6) + 1e-9 * scale
    if not np.all(np.isfinite(r)):
        box = (-np.inf, -np.inf, np.inf, np.inf)  # (a flat triangle: every piece)
    else:
        box = (float((ax + ux - r).min()), float((ay + uy - r).min()),
               float((ax + ux + r).max()), float((ay + uy + r).max()))  # fmt: skip
    x0, y0, x1, y1 = box
    near = ((left_out[:, 0] <= x1) & (left_out[:, 2] >= x0) & (left_out[:, 1] <= y1)
            & (left_out[:, 3] >= y0))  # fmt: skip
    if not near.any():
        return
    b = cells.line_box
    cells.line_box = (min(b[0], x0), min(b[1], y0), max(b[2], x1), max(b[3], y1))
    # the points around the pieces come with them (else the pieces' far ends would make long
    # triangles over ground the tile has not loaded, whose circles ask for more)
    g, count = tile.store.grid, np.asarray(tile.store.count)
    pad = max(buffer, g.size)
    span = [np.arange(j0, j1 + 1)[:, None] * g.nx + np.arange(i0, i1 + 1)[None, :]
            for i0, j0, i1, j1 in (g.span((p[0] - pad, p[1] - pad, p[2] + pad, p[3] + pad))
                                   for p in left_out[near])]  # fmt: skip
    more = np.unique(np.concatenate([a.ravel() for a in span]))
    more = more[(cells.loaded[more] == 0) & (count[more] > 0)]
    if len(more):
        cells.add(*tile.store.points_of(more))
    log.info("attempt %d: %d breakline piece(s) the tile left out come near the circles of its "
             "triangles at the core; adding them and the %d cell(s) around them", s["attempts"],
             int(near.sum()), len(more))  # fmt: skip
    raise _Stop("grow")


def _reach(tile: Tile, tin, wet=None) -> tuple:
    """``(triangles, hull sides)`` beyond those at the core that the options' outcome there
    depends on: with ``concavity`` L, the triangles the peel reaches the core's through (sides
    longer than L) and the long hull sides it comes in by (each must be the collection's);
    with ``flatten`` and other lines (``wet``: :func:`tinbuild.flatten.line_vertices`), the
    triangles and hull sides around each line vertex at the core (a line vertex takes the
    level from any flat triangle around it: the tile must hold all the one run's there, and
    no other)."""
    from tinbuild.collection.certify import _margin
    from tinbuild.kernels.cells import long_reach, touching
    from tinbuild.ownership import grow

    limit = tile.job.concavity
    if (limit is None or isinstance(limit, str)) and wet is None:
        return None, None
    px, py = np.ascontiguousarray(tin.points[:, 0]), np.ascontiguousarray(tin.points[:, 1])
    triangles = np.ascontiguousarray(tin.triangles, dtype=np.int32)
    box = np.asarray(grow(tile.core, _margin(tile.core)), np.float64)
    start = touching(px, py, triangles, box)
    reached, uv = np.zeros(len(triangles), np.uint8), np.empty((0, 2), np.int64)
    if limit is not None and not isinstance(limit, str):
        reached, sides = long_reach(px, py, triangles, np.ascontiguousarray(tin.neighbors,
                                                                            dtype=np.int32),
                                    float(limit), start)  # fmt: skip
        k = sides[:, 1]
        uv = np.column_stack([triangles[sides[:, 0], k], triangles[sides[:, 0], (k + 1) % 3]])
    if wet is not None:  # the stars of the line vertices at the core, and their hull sides
        mark = np.zeros(len(tin.points), bool)
        corners = np.unique(triangles[start.astype(bool)].ravel())
        mark[corners[wet[corners]]] = True
        reached = reached | mark[triangles].any(axis=1).astype(np.uint8)
        hull = np.asarray(tin.hull_table, dtype=np.int64)
        at = hull[mark[hull[:, 1]] | mark[hull[:, 2]]]
        uv = np.concatenate([uv, at[:, 1:3]]).astype(np.int64)
    return reached, uv


def _in_core(xyz, core) -> int:
    x0, y0, x1, y1 = core
    x, y = xyz[:, 0], xyz[:, 1]
    return int(np.count_nonzero((x >= x0) & (x < x1) & (y >= y0) & (y < y1)))


def _core_xy(xyz, core) -> np.ndarray:
    x0, y0, x1, y1 = core
    x, y = xyz[:, 0], xyz[:, 1]
    return np.ascontiguousarray(xyz[(x >= x0) & (x < x1) & (y >= y0) & (y < y1), :2])


def _water_in_core(tile: Tile, result, core_xy) -> list:
    """With ``flatten``: ``[points dropped, triangles made flat]`` in the tile's core for each
    water body the batch made (over every tile, the one run's counts)."""
    import shapely

    from tinbuild.ownership import owned_triangles

    tin = result.tin
    owned = owned_triangles(tin.points, tin.triangles, tile.core)
    out = []
    margin = tile.job.tolerance  # (the points nearer a shore than it are dropped too)
    for body in (b for b in result.flatten.bodies if b.area is not None):
        area = shapely.buffer(body.area, margin) if margin > 0 else body.area
        dropped = int(np.count_nonzero(shapely.intersects_xy(area, core_xy[:, 0],
                                                             core_xy[:, 1])))  # fmt: skip
        flat = 0 if body.flat is None else int(np.count_nonzero(owned[body.flat]))
        out.append([dropped, flat])
    return out


def _pieces(tile: Tile, tin, s: dict, surface) -> None:
    """A tile of the first pass: what each global piece needs of its certified TIN (and its
    ``value`` surface: the LineSurface's), then stop (nothing written)."""
    from tinbuild.collection.pieces import PIECES, LineSurface
    from tinbuild.ownership import owned_triangles

    owned = owned_triangles(tin.points, tin.triangles, tile.core)
    folder = tile.store.folder
    s["pieces"] = {p.name: p.of_tile(tin, owned, tile, folder, surface=surface)
                   if isinstance(p, LineSurface) else p.of_tile(tin, owned, tile, folder)
                   for p in PIECES if p.name in tile.pieces}  # fmt: skip
    raise _Stop("pieces")


def _dem_only(state) -> None:
    """The run goes on writing its DEM outputs only: the core owns no triangle (it holds DEM
    cells of triangles that other tiles own)."""
    log.info("the core owns no triangle: writing its DEM cells only")
    dems = _dem_outputs(state.job)
    state.job = _only(state.job.replace(outputs=dems))
    state.plan.outputs = [o for o in state.plan.outputs if o.path in dems]


def _nothing_owned(state) -> None:
    """The trimming (``clip``, ``max_edge``) left the core none of its triangles: the run goes
    on with its DEM outputs only (their cells are nodata there), or the tile is empty."""
    if not _dem_outputs(state.job):
        raise _Stop("empty")
    _dem_only(state)


def _owns_none(tile: Tile, state, tin) -> None:
    """A core that owns no triangle: the tile is empty, or writes its DEM cells only."""
    from tinbuild.ownership import owned_triangles

    job = tile.job
    if _dem_outputs(job) != job.outputs and not owned_triangles(tin.points, tin.triangles,
                                                                tile.core).any():  # fmt: skip
        if not _dem_outputs(job):
            raise _Stop("empty")
        _dem_only(state)


def _attempt(tile: Tile, job: Job, cells: _Cells, cancel, s: dict, buffer: float, blocks=None):
    """One run of the tile's job on the loaded points; its hook certifies the TIN before the
    work goes on, and stops the run (:class:`_Stop`) when more points are needed or the tile is
    empty; a core that owns no triangle but holds DEM cells writes those only."""
    from tinbuild.pipeline import run

    wet = [0, None]  # with flatten: the points loaded in the core in the water, and all

    def after(name, state):
        if name == "read":
            xyz = state.xyz
            x0, y0, x1, y1 = tile.core
            s["points"], s["cells"] = len(xyz), int(cells.loaded.sum())
            s["points_in_core"] = _in_core(xyz, tile.core)
            b, q = cells.line_box, cells.square
            cells.line_box = q if b is None else (min(b[0], q[0]), min(b[1], q[1]),
                                                  max(b[2], q[2]), max(b[3], q[3]))  # fmt: skip
            state.line_region, state.line_also = cells.line_box, cells.line_also
            if tile.line_z is not None:
                with np.load(tile.line_z) as got:
                    state.line_z = got["z"] if "z" in got else np.empty(0)
                    state.line_value = got["value"] if "value" in got else None
                    state.line_cut = got["cut"] if "cut" in got else ()
                    hull = got["hull"] if "hull" in got else tile.store.hull
                state.line_hull = np.asarray(hull, dtype=np.float64)
            if tile.water is not None:
                from tinbuild.collection.pieces import load_water

                state.given_water = load_water(tile.water)
                state.water_pass = bool({"water_level", "line_z"} & set(tile.pieces))
            state.nothing_owned = _nothing_owned
        if name == "constrain":  # (the points in the water are dropped, not merged)
            wet[0] = s["points_in_core"] - _in_core(state.xyz, tile.core)
        if name == "trim" and state.result.flatten is not None:
            s["flatten"] = _water_in_core(tile, state.result, wet[1])
        if name == "read" and tile.water is not None:
            wet[1] = _core_xy(state.xyz, tile.core)
        if name != "triangulate":
            return
        tin = state.result.tin
        if blocks is not None:
            _blocks_certified(tile, cells, s, blocks)
            if tile.task == "pieces":  # (the batch's max_edge auto: over the owned triangles)
                _pieces(tile, tin, s, state.result.surface)
            s["simplify"] = _simplify_figures(tile, cells, tin, state.result.simplified)
            _owns_none(tile, state, tin)
            return
        lines = job.breaklines or job.soft_breaklines or job.clip is not None
        shore = None  # with flatten and lines: which vertices are line vertices
        if lines and state.water is not None:  # (flatten, not its pass for the levels)
            from tinbuild.flatten import line_vertices

            shore = line_vertices(tin, state.result.cloud.n_points)
        _lines_certified(tile, tin, cells, state.lines_left_out, s, buffer, shore)
        # (the input points only: breakline vertices and their crossings are no input rows)
        lines = lines or (job.flatten is not None and not state.water_pass)
        kept = tin.points[tin.input_index >= 0] if lines else tin.points
        s["duplicates"] = s["points_in_core"] - wet[0] - _in_core(kept, tile.core)
        cert = _certify(tile, tin, cells, s, buffer, shore)
        if cert.empty:
            raise _Stop("empty")
        if tile.task == "pieces":
            _pieces(tile, tin, s, state.result.surface)
        _owns_none(tile, state, tin)

    return run(job, after_step=after, cancel=cancel, names=tile.names, cloud=cells.cloud(job))
