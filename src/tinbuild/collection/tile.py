"""One tile: its points read, its TIN certified, its core written (:func:`run_tile`).

:func:`run_tile` reads the points of the core plus a buffer (``window``), triangulates them,
certifies the TIN (:func:`tinbuild.collection.certify.certify`; with ``buffer="auto"`` the buffer
grows until the tile is certified, where a larger window can help, up to a cap:
:meth:`tinbuild.collection.certify.Certificate.next_buffer`) and writes what the core owns.
``run_tile(tile) -> dict`` is a plain picklable function of a picklable
:class:`~tinbuild.collection.plan.Tile`, returning a plain dict: any executor can run it.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import time

from tinbuild.collection.plan import AUTO_SPACINGS, Tile, _dem_outputs, _only
from tinbuild.errors import Cancelled, DegenerateInputError, TinbuildError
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
    ``certificate`` (:meth:`tinbuild.collection.certify.Certificate.as_dict`), ``points`` (in the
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
    :meth:`tinbuild.collection.certify.Certificate.next_buffer`); the last one is written. An
    attempt given up for a larger buffer keeps only its info records (its warnings would repeat
    or contradict the next attempt's)."""
    from tinbuild.collection.certify import certify
    from tinbuild.ownership import grow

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
    bins (:mod:`tinbuild.collection.bins`: each input decompressed once for the batch), or from the
    inputs for a window beyond the bins (a LAZ file decompresses whole)."""

    def __init__(self, tile: Tile):
        self.tile, self.box, self.cloud = tile, None, None

    def job(self, job: Job, window, buffer: float) -> Job:
        """``job`` reading this ``window``'s points from the memory copy."""
        from tinbuild.io.lidar import in_window
        from tinbuild.ownership import inside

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
    from tinbuild.ownership import grow

    far = buffer if tile.buffer != "auto" else min(max(buffer, 2.0 * _first_buffer(tile)),
                                                   tile.cap)  # fmt: skip
    return grow(tile.core, far)


def _reader_options(job: Job, las_only: bool = False) -> dict:
    """The job's options for the point readers (``las_only``: those of :func:`read_las`)."""
    classes = job.classes if job.classes in (None, "all") else list(job.classes)
    options = {"classes": classes, "returns": job.returns, "skip_bad_rows": job.skip_bad_rows}
    if not las_only:
        options.update(input_format=job.input_format, x=job.x, y=job.y, z=job.z,
                       layer=job.layer, band=job.band)  # fmt: skip
    return options


def _read(tile: Tile, window):
    """The inputs' points inside ``window``: from the tile's bins where they hold it, else
    the pipeline's read."""
    from tinbuild.io.readers import read_points
    from tinbuild.ownership import inside

    job, bins, where = tile.job, tile.bins, " ".join(f"{v:.12g}" for v in window)
    if bins is not None and inside(window, bins.box):
        from types import SimpleNamespace

        from tinbuild.collection.bins import load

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


def _next(tile: Tile, cert, buffer: float):
    """The next buffer of an ``auto`` tile, or None (a fixed buffer is tried once)."""
    if tile.buffer != "auto":
        return None
    return cert.next_buffer(buffer, tile.cap, _first_buffer(tile))


def _certificate(s: dict, cert) -> None:
    s["certified"], s["reason"], s["certificate"] = cert.certified, cert.reason(), cert.as_dict()


def _attempt(tile: Tile, job: Job, window, cancel, s: dict):
    """One run of the tile's job with this window; its hook certifies the TIN before the
    work goes on, and stops the run (:class:`_Stop`) when a larger buffer is needed, the tile
    is empty, or it owns no triangle but has DEM cells."""
    import numpy as np

    from tinbuild.collection.certify import certify
    from tinbuild.ownership import owned_triangles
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
