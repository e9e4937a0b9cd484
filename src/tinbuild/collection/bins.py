"""The pass that reads every point of a batch once: the store of points by block, and the index.

:func:`binned` reads every input once -- LAS/LAZ (COPC too) chunk by chunk (one chunk held at a
time), text and vector files whole (one file at a time) -- in ``jobs`` worker processes (or on
the Dask cluster's workers), with the batch's reader options (classes, returns, columns, ...).
Each chunk's points go, in file order, to the raw file of their block and input in a private
folder (:func:`_folder`: next to the first output, where a Dask worker sees it too), and are
counted into the index: per cell the number of points and their tight bounding box
(:mod:`tinbuild.collection.index`). The parent merges the inputs' cells, builds the pyramid and
the collection's hull, and yields a :class:`~tinbuild.collection.index.Store` that every tile
is handed. The folder is removed when the batch is done, also on an error or a cancel; a
folder a killed batch left is removed by the next batch in that place
(:func:`remove_stale_bins`).

The inputs' CRSs are reconciled once here (:func:`tinbuild.io.read.readers.reconcile`): different
CRSs are an error of the batch, before any tile runs, and the warnings about the inputs (their
CRS, units, degrees, what the class filter left out) are said once for the batch. An input that
cannot be read fails the tiles that need its points (those whose window or certificate meets
its header bounds; every tile when it has none), not the batch.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field

import numpy as np

from tinbuild.collection.index import CellGrid, Store, pyramid
from tinbuild.errors import Cancelled, TinbuildError
from tinbuild.io.write.atomic import current_scope, host_tag, process_gone, process_tag


@dataclass
class Binned:
    """What :func:`binned` made: the store, the inputs' messages and what could not be read."""

    store: Store
    warnings: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    points: int = 0  # points binned
    seconds: float = 0.0
    bytes: int = 0  # the folder's size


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
    """Appends an input's points to the files of their blocks, and counts them into its cells
    (a window of the grid that grows to hold them)."""

    def __init__(self, folder: str, index: int, grid: CellGrid, bounds=None):
        self.folder, self.index, self.grid = folder, index, grid
        self.written: set = set()
        self.points = 0
        self.span = None  # (i0, j0, i1, j1) of the arrays below
        self.count = self.box = None
        self.hull = np.empty((0, 2))  # the vertices of the convex hull of the points so far
        if bounds is not None:
            self._cover(*grid.span(bounds))

    def _cover(self, i0, j0, i1, j1) -> None:
        if self.span is not None:
            a = self.span
            if a[0] <= i0 and a[1] <= j0 and i1 <= a[2] and j1 <= a[3]:
                return
            i0, j0, i1, j1 = min(i0, a[0]), min(j0, a[1]), max(i1, a[2]), max(j1, a[3])
        count = np.zeros((j1 - j0 + 1, i1 - i0 + 1), np.int64)
        box = np.empty((j1 - j0 + 1, i1 - i0 + 1, 4))
        box[..., :2], box[..., 2:] = np.inf, -np.inf
        if self.span is not None:
            a = self.span
            r, c = slice(a[1] - j0, a[3] - j0 + 1), slice(a[0] - i0, a[2] - i0 + 1)
            count[r, c], box[r, c] = self.count, self.box
        self.span, self.count, self.box = (i0, j0, i1, j1), count, box

    def rows(self, xyz: np.ndarray, *extra) -> None:
        """A chunk's points (and their extra columns: the value), in file order."""
        self.add(np.column_stack([xyz, *extra]) if extra else xyz)

    def add(self, rows: np.ndarray) -> None:
        """A chunk's rows (x, y, z, then the extra columns), in file order."""
        from tinbuild.kernels.cells import add_cell_stats, block_order

        if not len(rows):
            return
        g = self.grid
        cell = g.ids(rows[:, 0], rows[:, 1])
        j, i = np.divmod(cell, g.nx)
        self._cover(int(i.min()), int(j.min()), int(i.max()), int(j.max()))
        x, y = np.ascontiguousarray(rows[:, 0]), np.ascontiguousarray(rows[:, 1])
        add_cell_stats(x, y, cell, g.nx, self.span[0], self.span[1], self.count, self.box)
        self.hull = hull_of(np.concatenate([self.hull, _hull_points(x, y)]))
        order, starts = block_order(cell, g.nx, g.side, g.nbx, g.blocks)
        rows = np.ascontiguousarray(rows, dtype="<f8")
        for b in np.flatnonzero(starts[1:] > starts[:-1]):
            part = rows[order[starts[b] : starts[b + 1]]]
            with open(os.path.join(self.folder, f"b{b:08d}.{self.index:06d}.bin"), "ab") as fh:
                fh.write(part.tobytes())
            self.written.add(int(b))
        self.points += len(rows)

    def cells(self) -> tuple:
        """``(ids, count, box)`` of the cells that hold points."""
        if self.span is None:
            return np.empty(0, np.int64), np.empty(0, np.int64), np.empty((0, 4))
        jj, ii = np.nonzero(self.count)
        ids = (jj + self.span[1]).astype(np.int64) * self.grid.nx + (ii + self.span[0])
        return ids, self.count[jj, ii], self.box[jj, ii]

    def corners(self) -> np.ndarray:
        """The corners of the points' extent (for the CRS checks), or no point."""
        ids, _, box = self.cells()
        if not len(ids):
            return np.empty((0, 3))
        return np.array([[box[:, 0].min(), box[:, 1].min(), 0.0],
                         [box[:, 2].max(), box[:, 3].max(), 0.0]])  # fmt: skip


def _hull_points(x, y) -> np.ndarray:
    """The points of (x, y) that may be vertices of their convex hull."""
    from tinbuild.kernels.cells import hull_candidates

    keep = hull_candidates(x, y)
    return np.column_stack([x[keep], y[keep]])


def hull_of(xy: np.ndarray) -> np.ndarray:
    """(k, 2): the vertices of the convex hull of the points ``xy``, counter-clockwise from the
    lowest (x, y) (exact; a segment or a point where they are collinear): the ring a run cuts
    its lines at (:func:`tinbuild.breaklines.hull_ring`)."""
    from tinbuild.breaklines import hull_ring

    return hull_ring(xy)


#: A point's ``seq``: its input's number times this, plus its row among the input's points.
SEQ_INPUT = float(1 << 40)


class _Reprojected:
    """A visit of an input's chunks: reprojected (``reproject``: (its CRS, the batch's), or
    None) before they are binned, their extent in the input's CRS kept (for its checks); with
    ``seq`` (the input's number), each row's place in the one run's order as one more column."""

    def __init__(self, binner: _Binner, reproject, seq=None):
        self.binner, self.reproject, self.seq = binner, reproject, seq
        self.lo, self.hi = np.full(2, np.inf), np.full(2, -np.inf)
        self.rows = 0

    def __call__(self, xyz: np.ndarray, *extra) -> None:
        if self.reproject is not None and len(xyz):
            from tinbuild.crs import reproject_xy

            self.lo = np.minimum(self.lo, xyz[:, :2].min(axis=0))
            self.hi = np.maximum(self.hi, xyz[:, :2].max(axis=0))
            xyz = xyz.copy()
            xyz[:, :2] = reproject_xy(xyz[:, :2], *self.reproject)
        if self.seq is not None:
            rows = np.arange(self.rows, self.rows + len(xyz), dtype=np.float64)
            extra = (*extra, self.seq * SEQ_INPUT + rows)
        self.rows += len(xyz)
        self.binner.rows(xyz, *extra)

    def corners(self) -> np.ndarray:
        if not np.isfinite(self.lo).all():
            return np.empty((0, 3))
        return np.array([[self.lo[0], self.lo[1], 0.0], [self.hi[0], self.hi[1], 0.0]])


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.strerror}: {exc.filename}"
    # a TinbuildError's own text: its marked parameters are named when the tile says it
    text = str(exc.args[0]) if isinstance(exc, TinbuildError) and exc.args else str(exc)
    return " ".join((text or type(exc).__name__).split())


def bin_input(task: dict) -> dict:
    """One input binned (in a worker, here or on a Dask worker): its block files written, its
    cells counted; what the reconciling needs (its CRS, warnings, notes, extent)."""
    from tinbuild._jit import python_for, python_kernels
    from tinbuild.formats import input_format_of, points_upper_bound
    from tinbuild.io.read.lidar import las_extent, scan_las
    from tinbuild.io.read.readers import read_input

    path, options, grid = task["path"], task["options"], task["grid"]
    out = {"index": task["index"], "error": None, "meta": None, "written": [], "bounds": None,
           "points": 0, "cells": None}  # fmt: skip
    try:
        if not os.path.isdir(task["folder"]):
            raise TinbuildError(f"the batch's folder {task['folder']} is not there on this "
                                "worker: the outputs must be on a file system every worker "
                                "sees at the same path")  # fmt: skip
        las = input_format_of(path, options.get("input_format")) == "las"
        if las:
            out["bounds"] = las_extent(path)[:4]
        binner = _Binner(task["folder"], task["index"], grid, out["bounds"])
        kernels = task.get("kernels", "auto")
        if kernels != "auto":
            mode = python_kernels(kernels == "python", chosen=True)
        else:
            bound = points_upper_bound([path], options.get("input_format"))
            mode = python_kernels(python_for(points=bound))
        with mode:
            value = options.get("value")
            visit = _Reprojected(binner, task.get("reproject"),
                                 task["index"] if task.get("seq") else None)  # fmt: skip
            if las:
                meta = scan_las(path, visit, classes=options.get("classes"),
                                skip_bad_rows=options.get("skip_bad_rows", False),
                                returns=options.get("returns", "all"), value=value)  # fmt: skip
            else:
                meta = read_input(path, **options)
                visit(meta.xyz, *(() if value is None else (meta.value,)))
                meta.value = None
            out["cells"] = binner.cells()
        out["corners"] = binner.corners()
        meta.xyz = visit.corners() if visit.reproject else out["corners"]
        out["meta"], out["written"], out["points"] = meta, sorted(binner.written), binner.points
        out["hull"] = binner.hull
    except (TinbuildError, OSError, MemoryError) as exc:
        out["error"] = _one_line(exc)
    return out


def _failed(task: dict, exc_text: str) -> dict:
    return {"index": task["index"], "bounds": None, "meta": None, "error": exc_text,
            "written": [], "points": 0, "cells": None}  # fmt: skip


def _init_worker() -> None:
    """A pre-pass worker: no Ctrl-C of its own (the parent stops the batch); it ends with its
    parent (:mod:`tinbuild.collection.workers`)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _executor(workers: int):
    """A pool of fresh worker processes (:func:`tinbuild.collection.workers.worker_pool`)."""
    from tinbuild.collection.workers import worker_pool

    return worker_pool(workers, _init_worker)


def _run(tasks: list, jobs: int, cancel, client=None, workers=None) -> list:
    """The tasks' results, here (``jobs`` 1), in worker processes (``workers``: the batch's,
    :class:`tinbuild.collection.run.Workers`, else a pool of this pass's own) or on a Dask
    cluster (``client``); ``cancel`` stops them."""
    if client is not None:
        from tinbuild.collection.dask import run_on_dask

        results: list = []
        run_on_dask(tasks, client, cancel, results.append, bin_input,
                    lambda t, why: _failed(t, f"{t['path']}: {why}"), label="bins")  # fmt: skip
        return sorted(results, key=lambda r: r["index"])
    if jobs <= 1 or len(tasks) <= 1:
        out = []
        for task in tasks:
            if cancel is not None and cancel():
                raise Cancelled("cancelled")
            out.append(bin_input(task))
        return out
    with contextlib.nullcontext(workers) if workers else _executor(min(jobs, len(tasks))) as pool:
        return _collect(tasks, pool, cancel)


def _collect(tasks: list, pool, cancel) -> list:
    """The results of ``tasks`` run by ``pool`` (anything with ``submit``)."""
    from concurrent.futures import FIRST_COMPLETED, wait

    results = []
    pending = {pool.submit(bin_input, t): t for t in tasks}
    while pending:
        done, _ = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
        for future in done:
            task = pending.pop(future)
            try:
                results.append(future.result())
            except Exception as exc:  # the worker died (killed, out of memory, a crash)
                results.append(
                    _failed(
                        task,
                        f"{task['path']}: its worker process died "
                        f"while reading it ({type(exc).__name__})",
                    )
                )
        if pending and cancel is not None and cancel():
            if hasattr(pool, "cancel_pending"):  # (the batch's Workers)
                pool.cancel_pending()
            else:  # the pool's own thread cancels them (see Workers.cancel_pending)
                pool.shutdown(wait=False, cancel_futures=True)
            raise Cancelled("cancelled")
    return sorted(results, key=lambda r: r["index"])


def _index(results: list, grid: CellGrid) -> tuple:
    """``(count, box, failed)``: the inputs' cells merged (an input that failed: its header
    bounds count as cells that may hold points, named with its error in ``failed``)."""
    count = np.zeros(grid.cells, np.int64)
    box = np.empty((grid.cells, 4))
    box[:, :2], box[:, 2:] = np.inf, -np.inf
    failed = []
    for r in results:
        if r["error"] is not None:
            failed.append((r["bounds"], r["error"]))
            if r["bounds"] is not None:
                _mark(grid, r["bounds"], count, box)
            continue
        ids, c, b = r["cells"]
        count[ids] += c
        box[ids, :2] = np.minimum(box[ids, :2], b[:, :2])
        box[ids, 2:] = np.maximum(box[ids, 2:], b[:, 2:])
    return count, box, tuple(failed)


def _mark(grid: CellGrid, bounds, count, box) -> None:
    """The cells of ``bounds`` (an input that could not be read) as holding points there."""
    i0, j0, i1, j1 = grid.span(bounds)
    jj, ii = np.mgrid[j0 : j1 + 1, i0 : i1 + 1]
    ids = (jj * grid.nx + ii).ravel()
    count[ids] += 1
    box[ids, :2] = np.minimum(box[ids, :2], bounds[:2])
    box[ids, 2:] = np.maximum(box[ids, 2:], bounds[2:])


def _hull(results: list) -> tuple:
    """The convex hull of every point of the collection (and of the header bounds of the inputs
    that could not be read): ``(x, y)`` vertices, counter-clockwise."""
    parts = [r["hull"] for r in results if r["error"] is None]
    for r in results:
        if r["error"] is not None and r["bounds"] is not None:
            x0, y0, x1, y1 = r["bounds"]
            parts.append(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64))
    if not parts:
        return ()
    return tuple(map(tuple, hull_of(np.concatenate(parts)).tolist()))


@contextlib.contextmanager
def binned(inputs, grid: CellGrid, options: dict, *, crs=None, jobs: int = 1, cancel=None,
           near=None, client=None, kernels="auto", to_crs=None, sources=None,
           seq=False, workers=None):  # fmt: skip
    """Read ``inputs`` (paths) once into a :class:`~tinbuild.collection.index.Store` on
    ``grid``; yields a :class:`Binned`. ``options``: the readers' (``input_format``, ``x``,
    ``y``, ``z``, ``classes``, ``returns``, ``skip_bad_rows``, ``layer``); ``crs`` overrides the
    files'; ``client``: a Dask client whose workers read them; ``kernels``: the job's choice
    (the caller runs this under it, :func:`tinbuild.collection.plan.kernels_of`). The folder
    (next to ``near``) is removed on leaving, whatever happens. ``to_crs``: the points are
    reprojected to it as they are read, from each input's CRS (``sources``:
    :func:`tinbuild.collection.plan.input_extents`). ``seq``: each point also keeps its place
    in the one run's order (``--tolerance`` merges in that order). ``workers``: the batch's
    worker processes (:class:`tinbuild.collection.run.Workers`), else ``jobs`` of its own."""
    from tinbuild.io.read.readers import reconcile

    t0 = time.perf_counter()
    folder = _folder(near)
    scope = current_scope()
    scope.folders.add(folder)  # (a run abandoned after a signal removes it too)
    try:
        moves = _moves(inputs, to_crs, sources)
        tasks = [{"index": i, "path": os.path.abspath(os.fspath(p)), "options": options,
                  "grid": grid, "folder": folder, "kernels": kernels, "reproject": moves[i],
                  "seq": seq} for i, p in enumerate(inputs)]  # fmt: skip
        results = _run(tasks, jobs, cancel, client, workers)
        for r, task in zip(results, tasks, strict=True):
            r["path"] = os.fspath(inputs[task["index"]])
        good = [r for r in results if r["error"] is None]
        final_crs, warnings = reconcile([r["path"] for r in good], [r["meta"] for r in good],
                                        crs=crs, to_crs=to_crs,
                                        reprojected=[r["corners"] for r in good])  # fmt: skip
        warnings = [w for r in good for w in r["meta"].warnings] + warnings
        count, box, failed = _index(results, grid)
        boxes, offs, widths, heights = pyramid(box, grid.nx, grid.ny)
        np.save(os.path.join(folder, "count.npy"), count)
        np.save(os.path.join(folder, "boxes.npy"), boxes)
        parts = sorted((b, r["index"]) for r in good for b in r["written"])
        np.save(os.path.join(folder, "parts.npy"), np.asarray(parts, np.int64).reshape(-1, 2))
        points = sum(r["points"] for r in good)
        full = int(np.count_nonzero(count))
        columns = ("x", "y", "z") + (("value",) if options.get("value") is not None else ())
        columns += ("seq",) if seq else ()
        store = Store(folder=folder, grid=grid, crs=final_crs, points=points, columns=columns,
                      value_fields=tuple(getattr(r["meta"], "value_field", None) for r in good),
                      offs=tuple(offs.tolist()), widths=tuple(widths.tolist()),
                      heights=tuple(heights.tolist()),
                      hull=_hull(results), failed=failed,
                      spacing=float(np.sqrt(full * grid.size**2 / max(points, 1))))  # fmt: skip
        size = sum(e.stat().st_size for e in os.scandir(folder) if e.is_file())
        yield Binned(store=store, warnings=warnings,
                     notes=[n for r in good for n in r["meta"].notes], points=points,
                     seconds=time.perf_counter() - t0, bytes=size)  # fmt: skip
    finally:
        shutil.rmtree(folder, ignore_errors=True)
        scope.folders.discard(folder)


def _moves(inputs, to_crs, sources) -> list:
    """Per input, ``(its CRS, the target)`` to reproject it, or None."""
    if to_crs is None:
        return [None] * len(inputs)
    from tinbuild.crs import crs_equal, parse_crs

    target = parse_crs(to_crs, "--to-crs")
    return [None if src is None or crs_equal(src, target) else (src, target) for src in sources]


def reader_options(job) -> dict:
    """The job's options for the point readers."""
    classes = job.classes if job.classes in (None, "all") else list(job.classes)
    return {"classes": classes, "returns": job.returns, "skip_bad_rows": job.skip_bad_rows,
            "input_format": job.input_format, "x": job.x, "y": job.y, "z": job.z,
            "layer": job.layer, "value": job.value, "band": job.band}  # fmt: skip
