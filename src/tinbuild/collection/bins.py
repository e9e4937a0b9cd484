"""Per-tile bins: each input of a batch read once, its points sorted into the tiles that need
them (issue 12, item 3: read only what a tile needs).

:func:`binned` reads every input once -- LAS/LAZ chunk by chunk (one chunk held at a time),
text and vector files whole (one file at a time) -- in ``jobs`` worker processes, with the
batch's reader options (classes, returns, columns, ...), and appends each chunk's points that
lie in a tile's *box* (its core plus the buffer its first attempts read) to that tile's bin
for that input: a raw little-endian float64 ``(n, 3)`` file in a private temporary folder
(``tempfile.mkdtemp`` next to the first output, or in the system's temporary folder), removed
when the batch is done, also on an error or a cancel. A tile then reads its bins
(:func:`load`) instead of decompressing its file and every neighbour its buffer touches. COPC
files are not binned: a tile reads them by bounds (only the octree nodes its box meets).

The bins keep each input's points in file order and the inputs in their order, so that a
tile's points are exactly those the one-TIN run reads inside its box, in the same order
(duplicates keep the first point of the inputs, as there). The inputs' CRSs are reconciled
once here (:func:`tinbuild.io.readers.reconcile`): different CRSs are an error of the batch,
before any tile runs. An input that cannot be read fails the tiles whose boxes meet its
header bounds, not the batch.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tinbuild.errors import Cancelled, InputError, TinbuildError
from tinbuild.io.atomic import current_scope, host_tag, process_gone, process_tag


@dataclass(frozen=True)
class TileBins:
    """What one tile reads instead of its inputs (picklable)."""

    box: tuple  # the points of this closed box: the bins hold all of them
    parts: tuple  # per input, in input order: ("bin", file), ("copc", input path) or None
    crs: Any  # the inputs' CRS, reconciled once
    error: str | None = None  # an input this tile needs could not be read


@dataclass
class Binned:
    """What :func:`binned` made: one :class:`TileBins` per box, the inputs' messages."""

    tiles: list
    folder: str | None
    crs: Any = None
    warnings: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    points: int = 0  # points binned (a point in two boxes counts once)
    seconds: float = 0.0


def _folder(near) -> str:
    """A private new folder next to ``near`` (an output file), else in the system's temp. Its
    name carries this host and process (``.tinbuild-bins-HOST-PID-xxxx``), so that a later
    batch can remove the folders of a batch that was killed (:func:`remove_stale_bins`)."""
    tag = f"{process_tag()}-"
    if near:
        parent = os.path.dirname(os.path.abspath(near))
        remove_stale_bins(parent)
        with contextlib.suppress(OSError):
            return tempfile.mkdtemp(prefix=".tinbuild-bins-" + tag, dir=parent)
    remove_stale_bins(tempfile.gettempdir(), prefix="tinbuild-bins-")
    return tempfile.mkdtemp(prefix="tinbuild-bins-" + tag)


def remove_stale_bins(parent: str, prefix: str = ".tinbuild-bins-") -> list[str]:
    """Remove the bins folders in ``parent`` left by a batch that was killed (SIGKILL, a
    crash, a power cut: no ``finally`` ran): folders of this user named by :func:`_folder` for
    this host whose process no longer runs. Another host's folders, another user's, and a
    running batch's are never touched. Returns what was removed; errors are ignored."""
    import re

    pattern = re.compile(re.escape(prefix) + re.escape(host_tag()) + r"-(\d+)-[A-Za-z0-9_]+")
    removed = []
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return removed
    for entry in entries:
        m = pattern.fullmatch(entry.name)
        if m is None or not entry.is_dir(follow_symlinks=False):
            continue
        try:
            st = entry.stat(follow_symlinks=False)
        except OSError:
            continue
        if hasattr(os, "getuid") and st.st_uid != os.getuid():
            continue
        if not process_gone(host_tag(), m.group(1), st.st_mtime, time.time()):
            continue
        shutil.rmtree(entry.path, ignore_errors=True)
        removed.append(entry.path)
    return removed


class _Binner:
    """Appends the points of one input to the bins of the boxes they fall in."""

    def __init__(self, folder: str, index: int, boxes: np.ndarray, ids: np.ndarray):
        self.folder, self.index, self.boxes, self.ids = folder, index, boxes, ids
        self.written: set = set()
        self.lo, self.hi = np.full(2, np.inf), np.full(2, -np.inf)
        self.points = 0

    def path(self, tile: int) -> str:
        return os.path.join(self.folder, f"{tile:06d}.{self.index:06d}.xyz")

    def add(self, xyz: np.ndarray) -> None:
        if not len(xyz):
            return
        x, y = xyz[:, 0], xyz[:, 1]
        lo = np.array([x.min(), y.min()])
        hi = np.array([x.max(), y.max()])
        self.lo, self.hi = np.minimum(self.lo, lo), np.maximum(self.hi, hi)
        b = self.boxes
        meet = (b[:, 0] <= hi[0]) & (b[:, 2] >= lo[0]) & (b[:, 1] <= hi[1]) & (b[:, 3] >= lo[1])
        order = xs = None
        for k in np.flatnonzero(meet):
            x0, y0, x1, y1 = b[k]
            if x0 <= lo[0] and hi[0] <= x1 and y0 <= lo[1] and hi[1] <= y1:
                part = xyz  # the whole chunk lies in this box
            else:
                if order is None:  # x sorted once a chunk: each box takes its strip
                    order = np.argsort(x, kind="stable")
                    xs = x[order]
                strip = order[np.searchsorted(xs, x0, "left") : np.searchsorted(xs, x1, "right")]
                strip = strip[(y[strip] >= y0) & (y[strip] <= y1)]
                if not len(strip):
                    continue
                part = xyz[np.sort(strip)]  # back in file order
            tile = int(self.ids[k])
            with open(self.path(tile), "ab") as fh:
                fh.write(np.ascontiguousarray(part, dtype="<f8").tobytes())
            self.written.add(tile)
        self.points += len(xyz)

    def corners(self) -> np.ndarray:
        """The corners of the points' extent (for the CRS checks), or no point."""
        if not self.points:
            return np.empty((0, 3))
        return np.array([[self.lo[0], self.lo[1], 0.0], [self.hi[0], self.hi[1], 0.0]])


def _meets(boxes: np.ndarray, bounds) -> np.ndarray:
    x0, y0, x1, y1 = bounds
    return (boxes[:, 0] <= x1) & (boxes[:, 2] >= x0) & (boxes[:, 1] <= y1) & (boxes[:, 3] >= y0)


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.strerror}: {exc.filename}"
    # a TinbuildError's own text: its marked parameters are named when the tile says it
    text = str(exc.args[0]) if isinstance(exc, TinbuildError) and exc.args else str(exc)
    return " ".join((text or type(exc).__name__).split())


def _bin_input(task: dict) -> dict:
    """One input binned (in a worker): its bins written, what the reconciling needs."""
    from tinbuild._jit import python_for, python_kernels
    from tinbuild.formats import points_upper_bound
    from tinbuild.io.lidar import is_copc, las_extent, las_info, scan_las
    from tinbuild.io.readers import detect_format, read_input

    path, options, boxes = task["path"], task["options"], task["boxes"]
    out = {"index": task["index"], "error": None, "meta": None, "written": [], "copc": False,
           "bounds": None, "points": 0}  # fmt: skip
    try:
        las = detect_format(path, options.get("input_format")) == "las"
        if las:
            out["bounds"] = las_extent(path)[:4]
        ids = np.flatnonzero(_meets(boxes, out["bounds"])) if las else np.arange(len(boxes))
        binner = _Binner(task["folder"], task["index"], boxes[ids], ids)
        if las and is_copc(path):
            out["copc"], out["meta"] = True, las_info(path)
            return out
        if las:
            meta = scan_las(path, binner.add, classes=options.get("classes"),
                            skip_bad_rows=options.get("skip_bad_rows", False),
                            returns=options.get("returns", "all"))  # fmt: skip
        else:
            small = python_for(points=points_upper_bound([path], options.get("input_format")))
            with python_kernels(small):
                meta = read_input(path, **options)
            binner.add(meta.xyz)
        meta.xyz = binner.corners()
        out["meta"], out["written"], out["points"] = meta, sorted(binner.written), binner.points
    except (TinbuildError, OSError, MemoryError) as exc:
        out["error"] = _one_line(exc)
    return out


def _init_worker() -> None:
    """A pre-pass worker: no Ctrl-C of its own (the parent stops the batch)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # (started from the command's run thread, which blocks them: the parent's signal guard)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, (signal.SIGINT, signal.SIGTERM))


def _executor(workers: int):
    """A pool of fresh worker processes (forkserver, else spawn: no forked threads)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
    return ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_worker)


def _result(future, task: dict) -> dict:
    try:
        return future.result()
    except Exception as exc:  # the worker died (killed, out of memory, a crash)
        return {"index": task["index"], "bounds": None, "meta": None,
                "error": f"{task['path']}: its worker process died while reading it "
                f"({type(exc).__name__})"}  # fmt: skip


def _run(tasks: list, jobs: int, cancel) -> list:
    """The tasks' results, here (``jobs`` 1) or in worker processes; ``cancel`` stops them."""
    if jobs <= 1 or len(tasks) <= 1:
        out = []
        for task in tasks:
            if cancel is not None and cancel():
                raise Cancelled("cancelled")
            out.append(_bin_input(task))
        return out
    from concurrent.futures import FIRST_COMPLETED, wait

    results = []
    with _executor(min(jobs, len(tasks))) as pool:
        pending = {pool.submit(_bin_input, t): t for t in tasks}
        while pending:
            done, _ = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
            results.extend(_result(future, pending.pop(future)) for future in done)
            if pending and cancel is not None and cancel():
                for future in pending:
                    future.cancel()
                raise Cancelled("cancelled")
    return sorted(results, key=lambda r: r["index"])


def _tile_bins(results: list, boxes: np.ndarray, folder: str, crs) -> list:
    """One :class:`TileBins` per box from the inputs' results."""
    written = [set(r.get("written", ())) for r in results]
    out = []
    for k, box in enumerate(boxes):
        parts, error = [], None
        for r, mine in zip(results, written, strict=True):
            if r["error"] is not None:
                if error is None and (r["bounds"] is None or _meets(box[None, :], r["bounds"])[0]):
                    error = r["error"]
                parts.append(None)
            elif r["copc"]:
                parts.append(("copc", r["path"]))
            elif k in mine:
                parts.append(("bin", os.path.join(folder, f"{k:06d}.{r['index']:06d}.xyz")))
            else:
                parts.append(None)
        out.append(TileBins(box=tuple(float(v) for v in box), parts=tuple(parts), crs=crs,
                            error=error))  # fmt: skip
    return out


@contextlib.contextmanager
def binned(inputs, boxes, options: dict, *, crs=None, jobs: int = 1, cancel=None, near=None):
    """Bin ``inputs`` (paths) into one bin per box of ``boxes`` (xmin, ymin, xmax, ymax;
    closed); yields a :class:`Binned`. ``options``: the readers' (``input_format``, ``x``,
    ``y``, ``z``, ``classes``, ``returns``, ``skip_bad_rows``, ``layer``); ``crs`` overrides
    the files'. The folder (next to ``near``) is removed on leaving, whatever happens."""
    from tinbuild.io.readers import reconcile

    t0 = time.perf_counter()
    folder = _folder(near)
    scope = current_scope()
    scope.folders.add(folder)  # (a run abandoned after a signal removes it too)
    try:
        boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
        tasks = [{"index": i, "path": os.fspath(p), "options": options, "boxes": boxes,
                  "folder": folder} for i, p in enumerate(inputs)]  # fmt: skip
        results = _run(tasks, jobs, cancel)
        for r, task in zip(results, tasks, strict=True):
            r["path"] = task["path"]
        good = [r for r in results if r["error"] is None]
        final_crs, warnings = reconcile([r["path"] for r in good], [r["meta"] for r in good],
                                        crs=crs)  # fmt: skip
        warnings = [w for r in good for w in r["meta"].warnings] + warnings
        yield Binned(tiles=_tile_bins(results, boxes, folder, final_crs), folder=folder,
                     crs=final_crs, warnings=warnings,
                     notes=[n for r in good for n in r["meta"].notes],
                     points=sum(r.get("points", 0) for r in good),
                     seconds=time.perf_counter() - t0)  # fmt: skip
    finally:
        shutil.rmtree(folder, ignore_errors=True)
        scope.folders.discard(folder)


def load(bins: TileBins, window, options: dict) -> np.ndarray:
    """A tile's points inside ``window`` (within ``bins.box``), in input order: its bins, and
    its COPC inputs read by bounds with the LAS ``options`` (classes, returns,
    skip_bad_rows)."""
    from tinbuild.io.lidar import in_window, read_las

    if bins.error is not None:
        raise InputError(bins.error)
    parts = []
    for part in bins.parts:
        if part is None:
            continue
        kind, path = part
        if kind == "bin":
            parts.append(np.fromfile(path, dtype="<f8").reshape(-1, 3))
        else:
            parts.append(read_las(path, window=window, **options).xyz)
    xyz = np.concatenate(parts) if parts else np.empty((0, 3))
    return np.ascontiguousarray(xyz[in_window(xyz, window)])
