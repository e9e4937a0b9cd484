"""A batch run: :func:`run_tiles` reads every input once into the batch's store and index
(:mod:`tinbuild.collection.bins`), runs the tiles (here, in ``jobs`` worker processes, or on a
Dask cluster), then writes the mosaic and the batch report. A failed tile does not stop the
others.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import threading
import time

from tinbuild.collection.dask import check_scheduler, connected, run_on_dask
from tinbuild.collection.plan import TilePlan, existing_outputs, kernels_of
from tinbuild.collection.report import (
    Batch,
    check_batch,
    report_tile,
    say_totals,
    write_batch_preview,
    write_batch_report,
    write_mosaic,
)
from tinbuild.collection.tile import _one_line, _summary, run_tile
from tinbuild.errors import Cancelled, ParameterError, TinbuildError, opt, render
from tinbuild.io.write.atomic import CommitTally, current_scope, tallied

__all__ = ["run_tiles", "stored"]

log = logging.getLogger("tinbuild")


#: In a worker process: the batch's stop (a multiprocessing.Event the parent sets), and the
#: worker's own SIGTERM (the system stopping the whole process group).
_STOP = None
_TALLY = None  # the batch's tally of the tiles committed (tinbuild.io.write.atomic)
_TERMINATED = [False]
_BUSY = [False]  # a tile is running in this worker
#: Seconds a worker's tile has to reach a check point once the batch stops, before the tile is
#: abandoned (its temporaries removed) and the worker ends: the parent's own grace is 1 s.
WORKER_GRACE_S = 0.5


def _init_worker(stop=None, tally=None) -> None:
    """A worker process: single-threaded kernels (N workers use N cores), no Ctrl-C of its
    own (the parent stops the batch: ``stop``), SIGTERM stops its tile as the parent's stop
    does (and so does the parent's end: :mod:`tinbuild.collection.workers`), each tile's
    commit counted in the batch's ``tally``, no log output of its own (run_tile captures
    it)."""
    import signal

    from tinbuild._jit import set_threads

    global _STOP, _TALLY
    _STOP, _TALLY = stop, tally
    set_threads(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_sigterm)
    log.addHandler(logging.NullHandler())
    log.propagate = False


def _on_sigterm(signum, frame) -> None:
    """SIGTERM in a worker: its tile stops (:func:`_in_worker`); an idle worker ends now (it
    would wait for work forever: the other workers hold its queue open once the parent is
    gone)."""
    _TERMINATED[0] = True
    if not _BUSY[0]:
        os._exit(143)


def _parent_gone() -> None:
    """The batch's process is gone (killed): as at a SIGTERM."""
    _on_sigterm(15, None)  # (SIGTERM)


def _counted(tile, tally, cancel) -> dict:
    """:func:`run_tile`, its commits one unit of the batch's ``tally``."""
    with tallied(tally):
        return run_tile(tile, cancel=cancel)


def _stopping() -> bool:
    return _TERMINATED[0] or (_STOP is not None and _STOP.is_set())


def _in_worker(tile) -> dict:
    """:func:`run_tile` in a worker process, in a thread of its own: once the batch stops the
    tile stops at its next check point, or is abandoned :data:`WORKER_GRACE_S` later (in a
    kernel, in GDAL: its temporary files go) and the worker ends (exit 143)."""
    from tinbuild.pipeline import Abandoned, run_abandonable

    since = []

    def abandon_now() -> bool:
        if not _stopping():
            return False
        since.append(time.monotonic())
        return since[-1] - since[0] >= WORKER_GRACE_S

    _BUSY[0] = True
    try:
        return run_abandonable(lambda: _counted(tile, _TALLY, _stopping), abandon_now)
    except Abandoned as stop:
        stop.remove_temporaries()
        os._exit(143)
    finally:
        _BUSY[0] = False
        if _TERMINATED[0]:  # the tile's summary is sent, then the worker ends
            threading.Timer(1.0, os._exit, (143,)).start()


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

    Every input is first read once into the batch's store (:func:`stored`: the points by
    block and the index, in a folder next to the first output, removed afterwards), by the
    same workers that run the tiles; a cluster's workers must see that folder at the same path
    (they see the inputs and outputs so already).

    ``mosaic`` (a ``.vrt`` or ``.tif`` path) is written after the tiles when none failed
    (``Batch.mosaic``; else ``Batch.mosaic_error`` says why not); the batch's ``job.report``
    is written at the end (:func:`tinbuild.collection.report.batch_report`), also when tiles
    failed. Both are checked before any work. ``progress(label, done, total)`` is called as
    each tile finishes (label ``writing N tiles``), as :func:`tinbuild.run` reports each
    output."""
    if not (isinstance(jobs, int) and jobs >= 1):
        raise ParameterError("jobs", f"{opt('jobs')} must be a whole number >= 1, not {jobs!r}")
    check_scheduler(scheduler, jobs)
    mosaic_plan = check_batch(plan, mosaic)
    t0 = time.perf_counter()
    where = scheduler if scheduler is None or isinstance(scheduler, str) else "a Client"
    settings = {"jobs": jobs, "scheduler": where, "mosaic": mosaic and os.fspath(mosaic)}
    batch = Batch(plan=plan, settings=settings)
    cluster = connected(scheduler) if scheduler is not None else contextlib.nullcontext()
    # the tiles committed, counted as they commit, here and in the worker processes (the
    # command's abandon closes the tally); a cluster's tasks are not counted (they commit on
    # their workers): its stopped batch counts the tiles whose results came back
    scope, tally = current_scope(), CommitTally()
    if scheduler is None:
        scope.tallies.append(tally)
    try:
        with (
            _said_once(),
            cluster as client,
            _workers(jobs, client, tally) as workers,
            _stored(batch, jobs, cancel, client, names, workers),
        ):
            _run_tiles(batch, jobs=jobs, cancel=cancel, names=names, client=client,
                       progress=progress, workers=workers, tally=tally)  # fmt: skip
    except Cancelled as exc:
        batch.seconds = time.perf_counter() - t0
        batch.committed = tally.close() if scheduler is None else None
        exc.batch = batch
        raise
    finally:
        if tally in scope.tallies:
            scope.tallies.remove(tally)
    return _finish(batch, t0, mosaic_plan, names)


class _Once(logging.Filter):
    """The notes of reading the line files (tagged ``pipeline.LINE_FILES``), each said once:
    more than one of the batch's passes reads them (the tiles leave them out)."""

    def __init__(self):
        super().__init__()
        self.said: set = set()

    def filter(self, record) -> bool:
        from tinbuild.pipeline import LINE_FILES

        if getattr(record, "tinbuild_about", None) != LINE_FILES:
            return True
        text = record.getMessage()
        if text in self.said:
            return False
        self.said.add(text)
        return True


@contextlib.contextmanager
def _said_once():
    once = _Once()
    log.addFilter(once)
    try:
        yield
    finally:
        log.removeFilter(once)


@contextlib.contextmanager
def stored(plan: TilePlan, *, jobs: int = 1, cancel=None, client=None, names=None,
           workers=None):  # fmt: skip
    """``plan`` with the store its tiles read (every input read once by
    :func:`tinbuild.collection.bins.binned`: in ``jobs`` processes, or by the workers of a
    Dask ``client``), yielded as ``(plan, info)``: the tiles carry the store, those whose core
    the collection's hull misses are moved to the empty ones (nothing of the one run is
    there), the plan's warnings hold the inputs' (said once, here), ``info`` what the pass
    did (points, cells, cell_size, blocks, bytes, seconds). The store's folder is removed on
    leaving. Any executor can then run :func:`~tinbuild.collection.tile.run_tile` on each
    tile inside the block. ``workers``: the batch's :class:`Workers` (else the pass starts
    ``jobs`` processes of its own)."""
    from tinbuild.collection.bins import binned, reader_options
    from tinbuild.collection.certify import _margin
    from tinbuild.collection.plan import check_lines_inside
    from tinbuild.ownership import grow

    if names is not None:
        plan = dataclasses.replace(plan, tiles=[dataclasses.replace(t, names=names)
                                                for t in plan.tiles])  # fmt: skip
    for message in plan.warnings:
        log.warning("%s", render(message, names))
    if not plan.tiles:
        yield plan, None
        return
    job = plan.tiles[0].job
    with kernels_of(job), binned(job.inputs, plan.cells, reader_options(job), crs=job.crs,
                                 jobs=jobs, cancel=cancel, near=job.outputs[0], client=client,
                                 kernels=job.kernels, to_crs=job.to_crs,
                                 sources=plan.sources,
                                 seq=bool(job.tolerance), workers=workers) as done:  # fmt: skip
        for message in done.warnings:
            log.warning("%s", render(message, names))
        for message in done.notes:
            log.info("%s", render(message, names))
        store, g = done.store, done.store.grid
        _check_cover(plan, store)
        check_lines_inside(job, store, names)
        log.info("read %d points of %d input(s) once, into %d cells of %.6g (%d blocks, "
                 "%.1f MB) in %.2f s", done.points, len(job.inputs), g.cells, g.size,
                 g.blocks, done.bytes / 1e6, done.seconds)  # fmt: skip
        info = {"points": done.points, "cells": g.cells, "cell_size": g.size,
                "blocks": g.blocks, "bytes": done.bytes, "seconds": done.seconds}  # fmt: skip
        tiles, empty = [], list(plan.empty)
        for t in plan.tiles:
            if store.hull and not store.meets_hull(grow(t.core, _margin(t.core))):
                empty.append(t.name)
            else:
                tiles.append(dataclasses.replace(t, store=store))
        if len(empty) > len(plan.empty):
            log.info("%d tile(s) outside the collection's hull: empty, not run",
                     len(empty) - len(plan.empty))  # fmt: skip
        yield (
            dataclasses.replace(
                plan, tiles=tiles, empty=empty, warnings=[*plan.warnings, *done.warnings]
            ),
            info,
        )


def _check_cover(plan: TilePlan, store) -> None:
    """Every point lies in a core (the inputs' extents reprojected with ``to_crs`` are
    estimates: a point beyond them would be written by no tile)."""
    import numpy as np

    from tinbuild.errors import InputError

    if plan.cover is None or not store.hull:
        return
    hull = np.asarray(store.hull)
    (x0, y0), (x1, y1) = hull.min(axis=0), hull.max(axis=0)
    c = plan.cover
    if not (c[0] <= x0 and c[1] <= y0 and x1 < c[2] and y1 < c[3]):
        raise InputError(f"the points reach {x0:.12g} {y0:.12g} {x1:.12g} {y1:.12g}, beyond the "
                         f"tiles cut over the inputs' extents ({' '.join(f'{v:.12g}' for v in c)}"
                         "): the extents their headers give are wrong")  # fmt: skip


@contextlib.contextmanager
def _stored(batch: Batch, jobs: int, cancel, client, names, workers):
    """The batch's plan with its store (:func:`stored`), kept in ``batch``."""
    with stored(batch.plan, jobs=jobs, cancel=cancel, client=client, names=names,
                workers=workers) as (plan, info):  # fmt: skip
        batch.plan, batch.store = plan, info
        yield


def _run_tiles(batch: Batch, *, jobs, cancel, names, client, progress, workers, tally) -> None:
    _global_pieces(batch, jobs, cancel, client, names, workers)
    plan = batch.plan
    if plan.skipped:
        log.info("%d tile(s) skipped: their outputs exist", len(plan.skipped))
    said: set = set()

    def finished(summary):
        batch.summaries.append(summary)
        report_tile(summary, len(batch.summaries), len(plan.tiles), said)
        if progress is not None:
            progress(f"writing {len(plan.tiles)} tiles", len(batch.summaries), len(plan.tiles))

    _execute(plan.tiles, workers, cancel, client, finished, tally)


def _execute(tiles: list, workers, cancel, client, finished, tally=None) -> None:
    """Run ``tiles``: on the Dask ``client``, in the batch's worker processes, or here; each
    tile's commits a unit of ``tally`` (the workers': the one they were started with)."""
    if client is not None and tiles:
        run_on_dask(tiles, client, cancel, finished, run_tile, _summary)
    elif workers is None or len(tiles) <= 1:
        for tile in tiles:
            if cancel is not None and cancel():
                raise Cancelled("cancelled")
            with tallied(tally):
                summary = run_tile(tile, cancel=cancel)
            finished(summary)
    else:
        _pool(tiles, workers, cancel, finished)


def _global_pieces(batch: Batch, jobs: int, cancel, client, names, workers) -> None:
    """The values of the whole collection the options need (:mod:`tinbuild.collection.pieces`):
    a first pass over a square tiling of the collection, every tile certified and nothing
    written, then each value given to every tile's Job (or Tile). With ``flatten`` the water
    bodies are made once first, for every tile. The surface z of the lines (``line_z``) and the
    water's levels (``water_level``) come first, from a pass over the points alone (outside
    the water); the other pieces then from a pass over the TIN with the lines, as the one
    run's (a second pass when both are wanted)."""
    from tinbuild.collection.pieces import load_water, prepare_line_pieces, prepare_water, wanted

    plan = batch.plan
    if not (plan.job is not None and (plan.tiles or plan.skipped)):
        return
    store = (plan.tiles or plan.skipped)[0].store
    if plan.job.flatten is not None:
        water = prepare_water(plan.job, store)
        batch.plan = plan = _tiles_with(plan, water=water)
        batch.flatten = load_water(water)
    job = plan.job
    lines = job.breaklines or job.soft_breaklines or job.clip is not None
    if job.tolerance and (lines or job.flatten is not None):
        prepare_line_pieces(job, store, names)
    pieces = wanted(plan.job)
    if not pieces:
        return
    alone = ("line_z", "water_level")
    jobs_of, fields = {}, {}
    for stage in ([p for p in pieces if p.name in alone],
                  [p for p in pieces if p.name not in alone]):  # fmt: skip
        if not stage:
            continue
        for piece in stage:
            if hasattr(piece, "prepare"):
                piece.prepare(plan, store)
        parts = _pass_parts(batch, _first_pass(plan, tuple(p.name for p in stage), fields),
                            cancel, client, workers)  # fmt: skip
        for piece in stage:
            got = [p.get(piece.name) for p in parts]
            value = piece.merge_in(got, store.folder) if hasattr(piece, "merge_in") else \
                piece.merge(got)  # fmt: skip
            log.info("%s", render(piece.said(value), names))
            batch.pieces[piece.name] = value
            if piece.tile_field is not None:
                fields[piece.tile_field] = value
            if piece.tile_field == "water":
                batch.flatten = load_water(value)
            jobs_of = {t.name: piece.apply(jobs_of.get(t.name, t.job), value)
                       for t in (*plan.tiles, *plan.skipped)}  # fmt: skip
    batch.plan = dataclasses.replace(
        plan, tiles=[dataclasses.replace(t, job=jobs_of[t.name], **fields) for t in plan.tiles]
    )


def _tiles_with(plan: TilePlan, **fields) -> TilePlan:
    """The plan, its tiles (and those skipped) with ``fields`` set."""
    return dataclasses.replace(
        plan,
        tiles=[dataclasses.replace(t, **fields) for t in plan.tiles],
        skipped=[dataclasses.replace(t, **fields) for t in plan.skipped],
    )


def _pass_parts(batch: Batch, tiles: list, cancel, client, workers) -> list:
    """The tiles of a first pass run: each one's parts (``{piece name: part}``)."""
    parts: list = []

    def finished(s):
        if s["status"] == "failed":
            raise TinbuildError(f"tile {s['tile']} of the pass over the collection failed: "
                                f"{s['error']}")  # fmt: skip
        parts.append(s.get("pieces") or {})
        batch.first_pass.append(s)

    _execute(tiles, workers, cancel, client, finished)
    return parts


def _first_pass(plan: TilePlan, pieces: tuple, fields=None) -> list:
    """The tiles of the first pass: S x S cores (the batch's tile size; with ``each``, the
    largest file's side) over the collection, those that meet its hull; Jobs that write
    nothing (a vector output in the batch's folder, never written). ``fields``: the Tile
    fields an earlier pass gave (``line_z``, ``water``)."""
    from tinbuild.collection.certify import _margin
    from tinbuild.collection.plan import _only, cover_of
    from tinbuild.ownership import grow

    base = (plan.tiles or plan.skipped)[0]
    store = base.store
    S = plan.options["tile_size"] or max(max(t.core[2] - t.core[0], t.core[3] - t.core[1])
                                         for t in (*plan.tiles, *plan.skipped))  # fmt: skip
    x0, y0, x1, y1 = cover_of(plan.extent, S)
    tiles = []
    for j in range(round((y1 - y0) / S)):
        for i in range(round((x1 - x0) / S)):
            core = (x0 + i * S, y0 + j * S, x0 + (i + 1) * S, y0 + (j + 1) * S)
            if not store.meets_hull(grow(core, _margin(core))):
                continue
            k = len(tiles)
            job = base.job
            if "line_z" in pieces or "water_level" in pieces:  # (the points alone: the
                # surface the lines take z from; the ground the water takes its level from)
                job = job.replace(breaklines=(), soft_breaklines=(), clip=None)
            job = _only(
                job.replace(
                    outputs=(os.path.join(store.folder, f"pass_{k}.gpkg"),),
                    core=core,
                    skip_existing=False,
                    contours=None,
                )
            )
            tiles.append(
                dataclasses.replace(
                    base,
                    job=job,
                    name=f"pass {i},{j}",
                    index=k,
                    core=core,
                    task="pieces",
                    pieces=pieces,
                    **(fields or {}),
                )
            )
    return tiles


def _recover_outputs(plan: TilePlan) -> None:
    """What tiles killed on their worker left in the outputs' folders is put right once the
    batch is done (:func:`tinbuild.io.write.atomic.recover_folder`): a worker SIGKILLed in a
    commit (a lost Dask worker, one of the pool's killed) leaves its temporaries, which the
    tile's rerun on another worker does not name; they go once their process is gone."""
    from tinbuild.io.write.atomic import recover_folder

    folders = {os.path.dirname(os.path.abspath(os.fspath(p)))
               for t in plan.tiles for p in t.job.outputs}  # fmt: skip
    for folder in sorted(folders):
        recover_folder(folder, again=True)


def _finish(batch: Batch, t0: float, mosaic_plan, names) -> Batch:
    """The skipped tiles' summaries, the totals said once, the mosaic, the report."""
    plan = batch.plan
    for tile in plan.skipped:
        s = _summary(tile)
        s.update(status="skipped", certified=None, outputs=existing_outputs(tile.job)[0])
        batch.summaries.append(s)
    batch.summaries.sort(key=lambda s: s["index"])
    _recover_outputs(plan)
    say_totals(batch, names)
    error = None
    if mosaic_plan is not None:
        try:
            write_mosaic(batch, mosaic_plan)
        except (TinbuildError, OSError) as exc:  # the report still says what the tiles did
            batch.mosaic_error, error = _one_line(exc, names), exc
    if plan.job is not None and plan.job.preview is not None:
        try:
            write_batch_preview(batch)
        except (TinbuildError, OSError) as exc:
            batch.preview_error, error = _one_line(exc, names), error or exc
    batch.seconds = time.perf_counter() - t0
    if plan.job is not None and plan.job.report is not None:
        write_batch_report(batch)
    if error is not None:
        error.batch = batch
        raise error
    return batch


class Workers:
    """The batch's worker processes (``jobs`` > 1, no cluster): one pool for the pass that reads
    every input, the first pass and the tiles. Each process costs its start: its imports and its
    kernels' first calls (1-2 s of CPU, more on a loaded machine), which two pools paid twice.
    A pool that a dead worker broke (killed, out of memory) is replaced for the next task. The
    workers obey the signals and end with this process (:mod:`tinbuild.collection.workers`),
    and count their tiles' commits in ``tally`` (shared with them)."""

    def __init__(self, jobs: int, tally: CommitTally | None = None):
        from tinbuild.collection.workers import parent_pipe, pool_context

        self.context = pool_context()
        self.jobs = jobs
        self.stop = self.context.Event()  # the running tasks stop too (_in_worker)
        self.tally = tally.shared(self.context) if tally is not None else None
        self._pipe = parent_pipe(self.context)
        self._pool = None

    def _fresh(self):
        from tinbuild.collection.workers import executor

        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
        self._pool = executor(self.jobs, self.context, self._pipe[0], _init_worker,
                              (self.stop, self.tally), _parent_gone)  # fmt: skip
        return self._pool

    def submit(self, fn, *args):
        from concurrent.futures.process import BrokenProcessPool

        pool = self._pool or self._fresh()
        try:
            return pool.submit(fn, *args)
        except BrokenProcessPool:
            return self._fresh().submit(fn, *args)

    def cancel_pending(self) -> None:
        """Cancel the tasks not started yet, through the pool's own thread: a future cancelled
        here while a SIGTERM to the process group breaks the pool raced with that thread
        marking it failed, which then died with InvalidStateError (its traceback printed, the
        pool left half torn down: the stop waited for its 1 s grace; CPython gh-107219, fixed
        after 3.11)."""
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        for end in self._pipe:  # (the workers are gone)
            end.close()


@contextlib.contextmanager
def _workers(jobs: int, client, tally=None):
    """:class:`Workers` for a batch on ``jobs`` local processes, else None; closed on leaving."""
    if client is not None or jobs <= 1:
        yield None
        return
    workers = Workers(jobs, tally)
    try:
        yield workers
    finally:
        workers.close()


def _pool(tiles: list, workers: Workers, cancel, finished) -> None:
    from concurrent.futures import FIRST_COMPLETED, wait

    tiles = [dataclasses.replace(t, job=t.job.replace(threads=1)) for t in tiles]
    stopped = False
    pending = {workers.submit(_in_worker, t): t for t in tiles}
    while pending:
        done, _ = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
        signalled = None
        for future in done:
            tile = pending.pop(future)
            if future.cancelled():
                continue
            try:
                finished(future.result())
            except Exception as exc:  # the worker died (killed, out of memory, a crash)
                if signalled is None:  # (once stopped: a tile it abandoned)
                    signalled = stopped or _told_to_stop(cancel)
                if not signalled:
                    why = f"its worker process died ({type(exc).__name__})"
                    finished(_summary(tile, why))
        if not stopped and cancel is not None and cancel():
            stopped = True
            workers.stop.set()
            workers.cancel_pending()
        if stopped:  # (the tiles that never started: cancelled by the pool's own thread)
            for future in [f for f in pending if f.cancelled()]:
                pending.pop(future)
    if stopped:
        raise Cancelled("cancelled")


def _told_to_stop(cancel, wait_s: float = 0.5) -> bool:
    """Whether the batch is being stopped, ``wait_s`` seconds at most: a SIGTERM to the whole
    process group (``timeout``, a scheduler) ends an idle worker at once, and the pool breaks
    before this process's handler has run (its tiles did not fail: the batch stops)."""
    t0 = time.monotonic()
    while cancel is not None and not cancel():
        if time.monotonic() - t0 >= wait_s:
            return False
        time.sleep(0.02)
    return cancel is not None
