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
import time

from tinbuild.collection.dask import check_scheduler, connected, run_on_dask
from tinbuild.collection.plan import TilePlan, existing_outputs, kernels_of
from tinbuild.collection.report import (
    Batch,
    check_batch,
    report_tile,
    say_totals,
    write_batch_report,
    write_mosaic,
)
from tinbuild.collection.tile import _one_line, _summary, run_tile
from tinbuild.errors import Cancelled, ParameterError, TinbuildError, opt, render

__all__ = ["run_tiles", "stored"]

log = logging.getLogger("tinbuild")


def _init_worker() -> None:
    """A worker process: single-threaded kernels (N workers use N cores), no Ctrl-C of its
    own (the parent stops the batch), no log output of its own (run_tile captures it)."""
    import signal

    from tinbuild._jit import set_threads

    set_threads(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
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
    try:
        with cluster as client, _stored(batch, jobs, cancel, client, names):
            _run_tiles(batch, jobs=jobs, cancel=cancel, names=names, client=client,
                       progress=progress)  # fmt: skip
    except Cancelled as exc:
        batch.seconds = time.perf_counter() - t0
        exc.batch = batch
        raise
    return _finish(batch, t0, mosaic_plan, names)


@contextlib.contextmanager
def stored(plan: TilePlan, *, jobs: int = 1, cancel=None, client=None, names=None):
    """``plan`` with the store its tiles read (every input read once by
    :func:`tinbuild.collection.bins.binned`: in ``jobs`` processes, or by the workers of a
    Dask ``client``), yielded as ``(plan, info)``: the tiles carry the store, those whose core
    the collection's hull misses are moved to the empty ones (nothing of the one run is
    there), the plan's warnings hold the inputs' (said once, here), ``info`` what the pass
    did (points, cells, cell_size, blocks, bytes, seconds). The store's folder is removed on
    leaving. Any executor can then run :func:`~tinbuild.collection.tile.run_tile` on each
    tile inside the block."""
    from tinbuild.collection.bins import binned, reader_options
    from tinbuild.collection.certify import _margin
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
                                 kernels=job.kernels) as done:  # fmt: skip
        for message in done.warnings:
            log.warning("%s", render(message, names))
        for message in done.notes:
            log.info("%s", render(message, names))
        store, g = done.store, done.store.grid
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


@contextlib.contextmanager
def _stored(batch: Batch, jobs: int, cancel, client, names):
    """The batch's plan with its store (:func:`stored`), kept in ``batch``."""
    with stored(batch.plan, jobs=jobs, cancel=cancel, client=client, names=names) as (plan, info):
        batch.plan, batch.store = plan, info
        yield


def _run_tiles(batch: Batch, *, jobs, cancel, names, client, progress) -> None:
    plan = batch.plan
    if plan.skipped:
        log.info("%d tile(s) skipped: their outputs exist", len(plan.skipped))
    said: set = set()

    def finished(summary):
        batch.summaries.append(summary)
        report_tile(summary, len(batch.summaries), len(plan.tiles), said)
        if progress is not None:
            progress(f"writing {len(plan.tiles)} tiles", len(batch.summaries), len(plan.tiles))

    if client is not None and plan.tiles:
        run_on_dask(plan.tiles, client, cancel, finished, run_tile, _summary)
    elif jobs == 1 or len(plan.tiles) <= 1:
        for tile in plan.tiles:
            if cancel is not None and cancel():
                raise Cancelled("cancelled")
            finished(run_tile(tile, cancel=cancel))
    else:
        _pool(plan, jobs, cancel, finished)


def _finish(batch: Batch, t0: float, mosaic_plan, names) -> Batch:
    """The skipped tiles' summaries, the totals said once, the mosaic, the report."""
    plan = batch.plan
    for tile in plan.skipped:
        s = _summary(tile)
        s.update(status="skipped", certified=None, outputs=existing_outputs(tile.job)[0])
        batch.summaries.append(s)
    batch.summaries.sort(key=lambda s: s["index"])
    say_totals(batch, names)
    error = None
    if mosaic_plan is not None:
        try:
            write_mosaic(batch, mosaic_plan)
        except (TinbuildError, OSError) as exc:  # the report still says what the tiles did
            batch.mosaic_error, error = _one_line(exc, names), exc
    batch.seconds = time.perf_counter() - t0
    if plan.job is not None and plan.job.report is not None:
        write_batch_report(batch)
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
