"""The worker processes of a batch (the pre-pass that reads the inputs, the tiles): fresh
processes (forkserver, else spawn: no forked threads) that obey SIGINT / SIGTERM and end when
the process that started them is gone.

The command runs a batch in a thread that blocks SIGINT and SIGTERM (its main thread obeys
them: :func:`tinbuild.pipeline.run_abandonable`), and a process inherits the mask of the thread
that starts it. So the forkserver is started here with the signals unblocked, and each worker
unblocks them again first thing (under spawn it is started from that thread). A worker of a
pool waits for work on a queue that the other workers hold open: when its parent is killed
(SIGKILL, out of memory) nothing would ever end it. Each worker therefore holds the reading end
of a pipe whose only writing end is the parent's, and a thread of its own that waits on it: the
end of the file is the parent's end, and the worker then ends too (a tile it is running stops
as at a SIGTERM).
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Callable, Iterator

__all__ = ["executor", "parent_pipe", "pool_context", "worker_pool"]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def _unblocked() -> Iterator[None]:
    """SIGINT and SIGTERM unblocked in this thread while the block runs (a process started
    inside inherits no block)."""
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - not POSIX
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def pool_context():
    """The multiprocessing context of the pools: forkserver, else spawn."""
    import multiprocessing

    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def parent_pipe(context):
    """``(reader, writer)``: a pipe whose reading end the workers of ``context`` are given
    (:func:`executor`) and whose writing end only this process holds (close both when the
    workers are done). Starts the forkserver first, with the signals unblocked."""
    if context.get_start_method() == "forkserver":
        from multiprocessing import forkserver

        with _unblocked():
            forkserver.ensure_running()
    return context.Pipe(duplex=False)


def executor(workers: int, context, reader, initializer: Callable, initargs: tuple = (),
             on_parent_gone: Callable | None = None):  # fmt: skip
    """A ``ProcessPoolExecutor`` of ``workers`` processes of ``context`` whose workers run
    ``initializer(*initargs)`` first and end when the writing end of ``reader``'s pipe
    (:func:`parent_pipe`) is closed: ``on_parent_gone()`` in the worker, else at once."""
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=workers, mp_context=context,
                               initializer=_start_worker,
                               initargs=(reader, on_parent_gone, initializer,
                                         initargs))  # fmt: skip


@contextlib.contextmanager
def worker_pool(workers: int, initializer: Callable, initargs: tuple = (),
                on_parent_gone: Callable | None = None, context=None):  # fmt: skip
    """:func:`executor` in a block (its pipe closed on leaving); ``context``: the
    multiprocessing context (default: :func:`pool_context`)."""
    context = context or pool_context()
    reader, writer = parent_pipe(context)
    try:
        with executor(workers, context, reader, initializer, initargs, on_parent_gone) as pool:
            yield pool
    finally:
        writer.close()
        reader.close()


def _start_worker(reader, on_parent_gone, initializer, initargs) -> None:
    """In a new worker: the signals unblocked, the watch on the parent, then the pool's own
    initializer."""
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGNALS)
    watch = threading.Thread(target=_watch_parent, args=(reader, on_parent_gone),
                             name="tinbuild-parent-watch", daemon=True)  # fmt: skip
    watch.start()
    initializer(*initargs)


def _watch_parent(reader, on_parent_gone) -> None:
    """Wait until the parent's (writing) end of the pipe is closed (it exited, or was killed); then
    ``on_parent_gone()``, or end the worker."""
    if hasattr(signal, "pthread_sigmask"):  # the signals go to the worker's main thread
        signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
    try:
        while True:
            reader.recv_bytes()  # (nothing is ever sent)
    except (EOFError, OSError):
        pass
    if on_parent_gone is not None:
        on_parent_gone()
    else:
        os._exit(1)
