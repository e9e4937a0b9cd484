"""A batch run: :func:`run_tiles` reads every input once into the tiles' bins, then runs the tiles
(here, in ``jobs`` worker processes, or on a Dask cluster), then writes the mosaic and the batch
report. A failed tile does not stop the others.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import threading
import time

from tinbuild.collection.dask import check_scheduler, run_on_dask
from tinbuild.collection.plan import TilePlan, existing_outputs
from tinbuild.collection.report import (
    Batch,
    _report_tile,
    check_batch,
    write_batch_report,
    write_mosaic,
)
from tinbuild.collection.tile import (
    _first_buffer,
    _one_line,
    _read_box,
    _reader_options,
    _summary,
    run_tile,
)
from tinbuild.errors import Cancelled, ParameterError, TinbuildError, opt, render

__all__ = ["run_tiles"]

log = logging.getLogger("tinbuild")


#: In a worker process: the batch's stop (a multiprocessing.Event the parent sets), and the
#: worker's own SIGTERM (the system stopping the whole process group).
_STOP = None
_TERMINATED = [False]
_BUSY = [False]  # a tile is running in this worker
#: Seconds a worker's tile has to reach a check point once the batch stops, before the tile is
#: abandoned (its temporaries removed) and the worker ends: the parent's own grace is 1 s.
WORKER_GRACE_S = 0.5


def _init_worker(stop=None) -> None:
    """A worker process: single-threaded kernels (N workers use N cores), no Ctrl-C of its
    own (the parent stops the batch: ``stop``), SIGTERM stops its tile as the parent's stop
    does, no log output of its own (run_tile captures it)."""
    import signal

    from tinbuild._jit import set_threads

    global _STOP
    _STOP = stop
    set_threads(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_sigterm)
    # (started from the command's run thread, which blocks them: the parent's signal guard)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, (signal.SIGINT, signal.SIGTERM))
    log.addHandler(logging.NullHandler())
    log.propagate = False


def _on_sigterm(signum, frame) -> None:
    """SIGTERM in a worker: its tile stops (:func:`_in_worker`); an idle worker ends now (it
    would wait for work forever: the other workers hold its queue open once the parent is
    gone)."""
    _TERMINATED[0] = True
    if not _BUSY[0]:
        os._exit(143)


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
        return run_abandonable(lambda: run_tile(tile, cancel=_stopping), abandon_now)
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

    Run here, every input is first read once into the tiles' bins (:func:`_binned`), removed
    afterwards; on a cluster each tile reads its own window of the inputs (the bins are local
    files, and the workers may be other machines).

    ``mosaic`` (a ``.vrt`` or ``.tif`` path) is written after the tiles when none failed
    (``Batch.mosaic``; else ``Batch.mosaic_error`` says why not); the batch's ``job.report``
    is written at the end (:func:`tinbuild.collection.report.batch_report`), also when tiles failed.
    Both are checked before any work. ``progress(label, done, total)`` is called as each tile
    finishes (label ``writing N tiles``), as :func:`tinbuild.run` reports each output."""
    if not (isinstance(jobs, int) and jobs >= 1):
        raise ParameterError("jobs", f"{opt('jobs')} must be a whole number >= 1, not {jobs!r}")
    check_scheduler(scheduler, jobs)
    mosaic_plan = check_batch(plan, mosaic)
    t0 = time.perf_counter()
    binning = _binned(plan, jobs, cancel) if scheduler is None else contextlib.nullcontext(plan)
    with binning as plan:
        return _run_tiles(plan, t0, jobs=jobs, cancel=cancel, names=names, scheduler=scheduler,
                          mosaic=mosaic, mosaic_plan=mosaic_plan, progress=progress)  # fmt: skip


def _run_tiles(plan: TilePlan, t0: float, *, jobs, cancel, names, scheduler, mosaic, mosaic_plan,
               progress) -> Batch:  # fmt: skip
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
            run_on_dask(plan.tiles, scheduler, cancel, finished, run_tile, _summary)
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
        s.update(status="skipped", certified=None, outputs=existing_outputs(tile.job)[0])
        batch.summaries.append(s)
    batch.summaries.sort(key=lambda s: s["index"])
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
    stop = context.Event()  # the running tiles stop too (_in_worker), within half a second
    with ProcessPoolExecutor(max_workers=min(jobs, len(tiles)), mp_context=context,
                             initializer=_init_worker, initargs=(stop,)) as pool:  # fmt: skip
        pending = {pool.submit(_in_worker, t): t for t in tiles}
        while pending:
            done, _ = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
            for future in done:
                tile = pending.pop(future)
                if future.cancelled():
                    continue
                try:
                    finished(future.result())
                except Exception as exc:  # the worker died (killed, out of memory, a crash)
                    if not stopped:  # (once stopped: a tile it abandoned)
                        why = f"its worker process died ({type(exc).__name__})"
                        finished(_summary(tile, why))
            if not stopped and cancel is not None and cancel():
                stopped = True
                stop.set()
                for future in pending:
                    future.cancel()
    if stopped:
        raise Cancelled("cancelled")


@contextlib.contextmanager
def _binned(plan: TilePlan, jobs: int, cancel):
    """``plan`` with every tile's bins (:func:`tinbuild.collection.bins.binned`: each input
    read once, in ``jobs`` processes), removed on leaving. A single tile reads its inputs
    itself."""
    from tinbuild.collection.bins import binned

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
