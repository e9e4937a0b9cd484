"""The tiles of a batch on a ``dask.distributed`` cluster (:func:`run_on_dask`): the same tile
function, submitted as tasks, gathered as they complete, with cancel and lost workers handled.
"""

from __future__ import annotations

import dataclasses
import os
import secrets
import time

from tinbuild.errors import Cancelled, ParameterError, TinbuildError, opt

__all__ = ["check_scheduler", "run_on_dask"]


def check_scheduler(scheduler, jobs: int) -> None:
    """``scheduler`` excludes ``jobs`` > 1, and needs dask.distributed installed."""
    if scheduler is None:
        return
    if jobs > 1:
        raise ParameterError(
            "scheduler",
            f"{opt('scheduler')} and {opt('jobs')} > 1 exclude each other: the cluster's workers "
            "run the tiles",
        )
    _distributed()


def _distributed():
    try:
        import distributed
    except ImportError:
        raise TinbuildError(
            f"{opt('scheduler')} needs dask.distributed, which is not installed: "
            "pip install 'tinbuild[dask]' (or pip install 'dask[distributed]')",
            param="scheduler",
        ) from None
    return distributed


def _portable(tile):
    """The tile as a worker elsewhere runs it: single-threaded kernels, absolute paths."""
    job = tile.job
    absolute = {"inputs": tuple(os.path.abspath(p) for p in job.inputs),
                "outputs": tuple(os.path.abspath(p) for p in job.outputs),
                "threads": 1}  # fmt: skip
    for name in ("like", "volume_areas"):
        if getattr(job, name) is not None:
            absolute[name] = os.path.abspath(getattr(job, name))
    if isinstance(job.base, str):  # a raster (a level is a number)
        absolute["base"] = os.path.abspath(job.base)
    return dataclasses.replace(tile, job=job.replace(**absolute))


def _on_worker(fn, tile, event: str):
    """A tile on a Dask worker: not started once the batch is cancelled (None); the kernels on
    one thread (the worker's other threads run other tiles)."""
    import distributed

    from tinbuild._jit import set_threads

    if distributed.Event(event).is_set():
        return None
    set_threads(1)
    return fn(tile)


def _client(distributed, scheduler):
    if isinstance(scheduler, distributed.Client):
        return scheduler, False
    try:
        return distributed.Client(scheduler, timeout="20s", set_as_default=False), True
    except (OSError, TimeoutError, ValueError) as exc:
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise TinbuildError(f"cannot reach the Dask scheduler {scheduler}: {text}",
                            param="scheduler") from None  # fmt: skip


def run_on_dask(tiles, scheduler, cancel, finished, fn, failed) -> None:
    """Run ``fn(tile)`` for each tile on a dask.distributed cluster (``scheduler``: an address
    or a ``distributed.Client``), handing each summary to ``finished`` as it completes. A task
    that fails (its worker died) gets ``failed(tile, message)``. ``cancel`` stops the batch:
    the tasks stop at their next check point (a distributed Event), those that report within
    half a second are counted, the others are cancelled, and :class:`Cancelled` is raised (a
    task inside a long kernel stops, and removes its temporaries, when it reaches one)."""
    distributed = _distributed()
    client, own = _client(distributed, scheduler)
    token = secrets.token_hex(6)
    event = distributed.Event(f"tinbuild-cancel-{token}", client=client)
    pending: dict = {}
    stopped, stopped_at = False, 0.0
    try:
        for t in tiles:
            future = client.submit(_on_worker, fn, _portable(t), event.name, pure=False,
                                   key=f"tinbuild-tile-{token}-{t.index}")  # fmt: skip
            pending[future] = t
        completed = distributed.as_completed(list(pending), loop=client.loop)
        while pending and not (stopped and time.monotonic() > stopped_at + 0.5):
            ready = completed.next_batch(block=False)
            if not ready:
                time.sleep(0.05)
            for future in ready:
                tile = pending.pop(future)
                try:
                    summary = future.result()
                except Exception as exc:  # the worker died, the task was lost
                    text = " ".join(str(exc).split())
                    summary = failed(tile, f"its Dask task failed ({type(exc).__name__}: {text})")
                if summary is not None:
                    finished(summary)
            if not stopped and cancel is not None and cancel():
                stopped, stopped_at = True, time.monotonic()
                event.set()
    finally:
        if pending:
            client.cancel(list(pending))
        if own:
            client.close()
    if stopped:
        raise Cancelled("cancelled")
