"""A batch on a ``dask.distributed`` cluster (:func:`run_on_dask`): the pass that reads the
inputs into the store and the tiles, as tasks of the same functions that run here, gathered as
they complete, with cancel and lost workers handled. The workers read and write the batch's
folder (next to the first output: a file system they share with this process, as the inputs
and outputs are).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import secrets
import time

from tinbuild.errors import Cancelled, ParameterError, TinbuildError, opt

__all__ = ["check_scheduler", "connected", "run_on_dask"]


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


def _on_worker(fn, item, event: str, stoppable: bool = False):
    """A task on a Dask worker: not started once the batch is cancelled (None); the kernels on
    one thread (the worker's other threads run other tasks). ``stoppable`` (a tile): the
    batch's cancel also stops it at its next check point (``fn(item, cancel=...)``: the Event
    asked at most every quarter second)."""
    import distributed

    from tinbuild._jit import set_threads

    stop = distributed.Event(event)
    if stop.is_set():
        return None
    set_threads(1)
    if not stoppable:
        return fn(item)
    asked = [time.monotonic(), False]

    def cancel() -> bool:
        if not asked[1] and time.monotonic() - asked[0] >= 0.25:
            asked[:] = [time.monotonic(), stop.is_set()]
        return asked[1]

    return fn(item, cancel=cancel)


def _client(distributed, scheduler):
    if isinstance(scheduler, distributed.Client):
        return scheduler, False
    try:
        return distributed.Client(scheduler, timeout="20s", set_as_default=False), True
    except (OSError, TimeoutError, ValueError) as exc:
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise TinbuildError(f"cannot reach the Dask scheduler {scheduler}: {text}",
                            param="scheduler") from None  # fmt: skip


@contextlib.contextmanager
def connected(scheduler):
    """A ``distributed.Client`` of ``scheduler`` (an address, or a Client: kept open), closed
    on leaving when made here."""
    client, own = _client(_distributed(), scheduler)
    try:
        yield client
    finally:
        if own:
            client.close()


def run_on_dask(items, client, cancel, finished, fn, failed, label: str = "tile") -> None:
    """Run ``fn(item)`` for each item on a dask.distributed cluster (``client``), handing each
    result to ``finished`` as it completes. A task that fails (its worker died) gets
    ``failed(item, message)``. ``cancel`` stops the batch: the tasks stop at their next check
    point (a distributed Event), those that report within half a second are counted, the others
    are cancelled, and :class:`Cancelled` is raised (a task inside a long kernel stops, and
    removes its temporaries, when it reaches one). Tiles (``label`` "tile") go with absolute
    paths."""
    distributed = _distributed()
    token = secrets.token_hex(6)
    event = distributed.Event(f"tinbuild-cancel-{token}", client=client)
    pending: dict = {}
    stopped, stopped_at = False, 0.0
    try:
        for k, item in enumerate(items):
            future = client.submit(_on_worker, fn, _portable(item) if label == "tile" else item,
                                   event.name, label == "tile", pure=False,
                                   key=f"tinbuild-{label}-{token}-{k}")  # fmt: skip
            pending[future] = item
        completed = distributed.as_completed(list(pending), loop=client.loop)
        while pending and not (stopped and time.monotonic() > stopped_at + 0.5):
            ready = completed.next_batch(block=False)
            if not ready:
                time.sleep(0.05)
            for future in ready:
                item = pending.pop(future)
                try:
                    result = future.result()
                except Exception as exc:  # the worker died, the task was lost
                    text = " ".join(str(exc).split())
                    result = failed(item, f"its Dask task failed ({type(exc).__name__}: {text})")
                if result is not None:
                    finished(result)
            if not stopped and cancel is not None and cancel():
                stopped, stopped_at = True, time.monotonic()
                event.set()
    finally:
        if pending:
            client.cancel(list(pending))
    if stopped:
        raise Cancelled("cancelled")
