"""The pipeline: ``run(job) -> Result``, one named step after another.

    read -> clean -> constrain -> triangulate -> trim -> grid -> contours -> volume -> write

Each step is a function of the run's state (:class:`RunState`) that can be called alone in a
test. :func:`run` works in any thread: it installs no signal handler (the caller passes
``cancel``, checked between steps and between the chunks a writer reports), never reads standard
input itself (``Job.stdin`` gives what ``-`` reads) and sets up no logging; it logs to the
``tinbuild`` logger and collects the warnings of its own thread into the :class:`Result`.
"""

from __future__ import annotations

import io
import logging
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from tinbuild.errors import Cancelled, DegenerateInputError, InputError, OutputError, opt, render
from tinbuild.job import Job, Plan

__all__ = ["STEPS", "Abandoned", "Result", "RunState", "run", "run_abandonable"]

log = logging.getLogger("tinbuild")

#: The level of a result the run was asked for (the volumes of ``base``): the command shows it
#: unless ``-q``, on standard error; it is not a warning (:data:`tinbuild._jit.NOTICE` + 1).
SUMMARY = 26


@dataclass(eq=False)
class Result:
    """What a run read, built and wrote.

    ``cloud`` (the points read: ``xyz``, ``crs``, counts, ``value``), ``tin`` and its ``keep`` mask
    (None: every triangle), ``surface`` (the TIN whose z the DEM, the contours and the
    triangles' attributes use: ``tin`` itself, or with ``value`` the same TIN with that value as
    its z), ``trim_report``, ``grid`` (the DEM grid, None without a DEM), ``contours``,
    ``outputs`` (one dict per output written: path, kind, driver, files, and what its writer
    reported), ``written`` (the files complete, in order), ``seconds`` per step, ``warnings``, and
    :attr:`report`, the document that ``--report`` writes.

    Memory: with ``Job(keep_data=False)`` (what the command runs) the run frees what it no
    longer needs, so that a large point cloud fits: ``cloud.xyz`` is None once the TIN is
    built (its memory became ``tin.points``, in scan-line order; ``cloud.n_points`` keeps the
    count), and when every
    output is a DEM (or its preview) the Tin's point maps (and its neighbours, unless the TIN
    is trimmed) are released before the DEM is computed
    (:meth:`tinbuild.Tin.release_tables`); and big freed blocks go back to the
    system (:func:`tinbuild.heap.return_big_blocks`).
    """

    job: Job
    cloud: Any = None
    tin: Any = None
    keep: Any = None
    surface: Any = None
    trim_report: Any = None
    grid: Any = None
    contours: Any = None
    outputs: list = field(default_factory=list)
    written: list = field(default_factory=list)
    seconds: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    skipped: bool = False  # skip_existing: every output was there, nothing was done
    flatten: Any = None  # tinbuild.flatten.Flattening: the water bodies, levels, points dropped
    volume: Any = None  # Volumes: cut, fill, net, area against the base (and per polygon)
    simplified: Any = None  # z_tolerance / max_points: tinbuild.simplification.Simplified

    @property
    def report(self) -> dict:
        from tinbuild.report import build_report

        return build_report(self)


class _Collector(logging.Handler):
    """The warnings the ``tinbuild`` logger passes in one thread, for the Result."""

    def __init__(self, into: list):
        super().__init__(logging.WARNING)
        self.thread = threading.get_ident()
        self.into = into

    def emit(self, record):
        if record.thread == self.thread and record.levelno == logging.WARNING:
            self.into.append(record.getMessage())


@dataclass(eq=False)
class RunState:
    """The state the steps share: the job, its plan, what was built so far."""

    job: Job
    plan: Plan | None = None
    result: Result | None = None
    names: Callable[[str], str] | None = None
    progress: Callable | None = None
    cancel: Any = None
    cloud: Any = None  # points already read (run's cloud): the read step takes them
    xyz: Any = None
    clip_area: Any = None
    line_sets: list = field(default_factory=list)
    t_start: float = 0.0
    full_grid: Any = None  # with a core: the whole grid, of which result.grid is the window
    dem_window: Any = None  # with a core: the core's window of full_grid
    dem_keep: Any = None  # with a core: the DEM's mask (the trimming; keep is what is owned)
    points_alone: Any = None  # with clip or breaklines: the TIN of the points alone, if built
    kept_rows: Any = None  # with flatten: the rows of the points read that are not in water
    water: Any = None  # with flatten: (T,) the triangles made flat (trimming keeps them)
    base: Any = None  # with base: the tinbuild.volume.Base
    volume_areas: Any = None  # with volume_areas: their PolygonSet (in the points' CRS)
    # a tile's: the box whose breakline pieces it triangulates (None: every piece), and the
    # boxes of the pieces left out (tinbuild.breaklines.pieces_in)
    line_region: Any = None
    line_also: Any = None  # a tile's, with tolerance: more pieces it takes (s,) bool
    lines_left_out: Any = None
    line_z: Any = None  # a tile's: the surface z of its lines' vertices, from the batch
    line_hull: Any = None  # a tile's: the collection's convex hull the lines are cut at,
    line_cut: Any = ()  # and the lines that leave it (breaklines.Cut.outside)
    # a tile's, with value: the value surface at the lines' points (breaklines.line_points), and
    # which of them its pieces use (breaklines.pieces_in; None: all)
    line_value: Any = None
    line_rows: Any = None
    # a tile's: the water bodies the batch made (tinbuild.flatten.Flattening: cut to the
    # collection's hull, with their levels but in a first pass), and whether the run is the
    # first pass that takes their levels (the points outside the water only, no shorelines)
    given_water: Any = None
    water_pass: bool = False
    nothing_owned: Any = None  # a tile's: what to do when the trimming leaves its core nothing

    def say(self, level: int, template: str, *args, about: str | None = None) -> None:
        """Log a message; parameters named with :func:`~tinbuild.errors.opt` as ``names`` says.
        ``about`` tags the record (``record.tinbuild_about``) with what it counts, for a batch
        that says it once for all its tiles (``"duplicates"``)."""
        if log.isEnabledFor(level):
            extra = None if about is None else {"tinbuild_about": about}
            log.log(level, "%s", render(template % args if args else template, self.names),
                    extra=extra)  # fmt: skip

    def check(self) -> None:
        """Stop here if the caller asked to (``cancel``)."""
        c = self.cancel
        if c is not None and (c.is_set() if hasattr(c, "is_set") else c()):
            raise Cancelled("cancelled")

    def progress_of(self, label: str):
        def progress(done: int, total: int) -> None:
            self.check()
            if self.progress is not None:
                self.progress(label, done, total)

        return progress

    def timed(self, name: str):
        return _Timer(self.result.seconds, name)


class _Timer:
    def __init__(self, seconds: dict, name: str):
        self.seconds, self.name = seconds, name

    def __enter__(self):
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.elapsed = time.perf_counter() - self.t0
        self.seconds[self.name] = self.seconds.get(self.name, 0.0) + self.elapsed
        return False


def run(job: Job, *, progress=None, cancel=None, names=None, after_step=None,
        cloud=None) -> Result:  # fmt: skip
    """Run ``job``: read, build, write; return the :class:`Result`.

    ``progress(label, done, total)`` is called as each output is written; ``cancel`` (a callable
    returning True, or a :class:`threading.Event`) stops the run between steps and between the
    chunks of a writer with :class:`~tinbuild.errors.Cancelled`. ``names(param)`` names the
    parameters in messages (default: their Python names; the command passes its options).
    ``after_step(name, state)`` is called after each step with the :class:`RunState` (a tile
    certifies its TIN after ``triangulate``, :mod:`tinbuild.collection.tile`); what it raises
    stops the run there. ``cloud`` (a :class:`tinbuild.io.read.readers.PointCloud`): the points,
    already read, that the read step takes instead of reading ``job.inputs`` (a tile's, from
    its batch's store); the job still describes them (its inputs, filters, ``value``).

    Errors are the typed errors of :mod:`tinbuild.errors`; each carries ``written``, the files
    that were already complete when it happened.
    """
    if not job.keep_data:
        from tinbuild.heap import return_big_blocks

        return_big_blocks()
    state = RunState(job=job, names=names, progress=progress, cancel=cancel, cloud=cloud)
    state.t_start = time.perf_counter()
    state.result = result = Result(job=job)
    collector = _Collector(state.result.warnings)
    log.addHandler(collector)
    try:
        state.plan = job.validate(warn=lambda m: state.say(logging.WARNING, m), names=names)
        if state.plan.skip:
            state.say(logging.INFO, "every output exists (%s): nothing to do, %s",
                      opt("skip_existing"), ", ".join(job.outputs))  # fmt: skip
            result.skipped = True
            return result
        for step in STEPS:
            state.check()
            with _kernels_for(state, step):
                step(state)
                if after_step is not None:
                    after_step(step.__name__, state)
        state.check()
        return state.result
    except BaseException as exc:
        try:
            exc.written = list(state.result.written)
        except (AttributeError, TypeError):  # pragma: no cover - exceptions without a __dict__
            pass
        raise
    finally:
        log.removeHandler(collector)
        if state.plan is not None:
            # plan.tell (the warn lambda) holds the state: without this the run's TIN and
            # rasters sat in a reference cycle until a full gc.collect() (tinbuild.collection)
            state.plan.tell = None


# --- a run that its caller may abandon ---------------------------------------------------------


class Abandoned(Cancelled):
    """The run was given up by its caller (:func:`run_abandonable`); ``written`` lists the
    outputs already renamed into place. Its thread may still be running (in a kernel, in
    GDAL): it can commit nothing more, and its temporary files are gone."""

    scope = None  # the run's tinbuild.io.write.atomic.Scope
    #: A batch: the tiles whose outputs are committed (its tallies, closed), else None.
    tiles = None

    def remove_temporaries(self) -> None:
        """Remove the temporaries the run's writer made since (call just before the process
        ends: the thread is still running). The process is sealed first
        (:func:`tinbuild.io.write.atomic.seal_process`): a writer thread creates no file
        after this clean-up."""
        from tinbuild.io.write.atomic import remove_temporaries, seal_process

        seal_process()
        if self.scope is not None:
            remove_temporaries(self.scope)


def run_abandonable(fn, abandon_now, poll: float = 0.05):
    """``fn()`` in a thread of its own, while this thread waits: its result, or what it
    raised. ``abandon_now()`` is asked every ``poll`` seconds; once it says yes the run is
    given up (:func:`tinbuild.io.write.atomic.abandon`: a commit in progress ends first, no other
    follows, every temporary file of the run's outputs goes) and :class:`Abandoned` is
    raised. SIGINT and SIGTERM are blocked in the run's thread (and so in the threads and
    processes it starts): a signal reaches this thread at once, whose handlers can then
    decide (Python runs them in the main thread only, and a numba kernel cannot be
    interrupted)."""
    import signal

    from tinbuild.io.write.atomic import Scope, abandon, scoped

    box: dict = {}
    scope = Scope()

    def work():
        if hasattr(signal, "pthread_sigmask"):
            signal.pthread_sigmask(signal.SIG_BLOCK, (signal.SIGINT, signal.SIGTERM))
        with scoped(scope):
            try:
                box["value"] = fn()
            except BaseException as exc:  # handed to the waiting thread
                box["error"] = exc

    thread = threading.Thread(target=work, name="tinbuild-run", daemon=True)
    thread.start()
    while thread.is_alive():
        thread.join(poll)  # (signal handlers run meanwhile)
        if thread.is_alive() and abandon_now():
            abandon(scope)
            stop = Abandoned("abandoned")
            stop.written = [str(p) for p in scope.committed]
            stop.scope = scope
            stop.tiles = scope.tallied
            raise stop
    if "error" in box:
        raise box.pop("error")
    return box.get("value")


def _kernels_for(state: RunState, step):
    """The step's kernels compiled, or as plain Python when the step is small and numba is not
    loaded yet (:func:`tinbuild._jit.python_for`): by the work the step really does -- the
    points read; for the TIN, the points and the breaklines' vertices and crossings (600
    crossing lines over 100 points make a TIN of 90,100); after it, the TIN's points, the
    contours' segments, and for the steps that fill a DEM its cells."""
    from tinbuild._jit import PYTHON_POINTS, python_for, python_kernels

    if state.job.kernels != "auto":
        return python_kernels(state.job.kernels == "python", chosen=True)
    result = state.result
    if step is read:
        cloud = state.cloud
        points = _points_estimate(state.job) if cloud is None else len(cloud.xyz)
    elif result.tin is not None:
        points = len(result.tin.points)
    else:
        cloud = result.cloud
        points = cloud.n_points if cloud is not None else 0
    if step is triangulate and points <= PYTHON_POINTS:
        points += _line_work(state, PYTHON_POINTS)
    if step is contours and points <= PYTHON_POINTS and state.job.contours is not None:
        points += _contour_work(result.surface, state.job.contours)
    cells = 0
    if step in (grid, contours, write) and result.grid is not None:
        cells = int(result.grid.n_cells)
    return python_kernels(python_for(points=points, cells=cells))


def _line_work(state: RunState, limit: int) -> int:
    """The vertices and crossings the breaklines and clip rings add (up to about ``limit``)."""
    if not state.line_sets and state.clip_area is None:
        return 0
    import numpy as np

    from tinbuild.breaklines import clip_rings
    from tinbuild.tin import segment_work

    lines = [line for s in state.line_sets for line in s.lines]
    if state.clip_area is not None:
        lines += clip_rings(state.clip_area)
    segs = [np.column_stack([ln[:-1, :2], ln[1:, :2]]) for ln in lines if len(ln) >= 2]
    vertices = sum(len(ln) for ln in lines)
    return vertices + segment_work(np.vstack(segs) if segs else np.zeros((0, 4)), limit - vertices)


def _contour_work(tin, interval: float) -> int:
    """About the contour segments of a small TIN: each triangle once per level it spans."""
    import numpy as np

    if tin is None or not interval > 0:
        return 0
    z = tin.points[tin.triangles, 2]
    with np.errstate(all="ignore"):
        spans = (np.nanmax(z, axis=1) - np.nanmin(z, axis=1)) / interval
    return int(np.nansum(np.minimum(spans, 1e9)))


def _points_estimate(job: Job) -> int:
    """An upper bound of the points the job's inputs hold, without reading them."""
    from tinbuild.formats import points_upper_bound

    if job.points is not None:
        return len(job.points)
    return points_upper_bound(job.inputs, job.input_format)


def kernels_for_reading(job: Job, paths):
    """The kernels of reading the files ``paths`` outside a run (a batch's extents) as the
    job says, or as plain Python when they hold few points and numba is not loaded yet
    (:func:`tinbuild._jit.python_for`)."""
    from tinbuild._jit import python_for, python_kernels
    from tinbuild.formats import points_upper_bound

    if job.kernels != "auto":
        return python_kernels(job.kernels == "python", chosen=True)
    return python_kernels(python_for(points=points_upper_bound(paths, job.input_format)))


# --- the steps ---------------------------------------------------------------------------------


def _stdin(job: Job):
    data = job.stdin
    if callable(data):
        data = data()
    if isinstance(data, (bytes, bytearray, memoryview)):
        return io.BytesIO(bytes(data))
    if data is None:
        raise InputError(f"input - needs {opt('stdin')}: what standard input holds", param="stdin")
    return data


def read(state: RunState) -> None:
    """The points: every input file merged, or the job's array; CRS handling."""
    from tinbuild.crs import crs_label

    job, plan, result = state.job, state.plan, state.result
    with state.timed("read") as t:
        if state.cloud is not None:
            result.cloud, state.cloud = state.cloud, None
        elif job.points is not None:
            result.cloud = _array_cloud(job.points, plan.crs, plan.to_crs, job.window)
        else:
            from tinbuild.io.read.readers import read_points

            result.cloud = read_points(
                list(job.inputs),
                input_format=job.input_format,
                x=job.x,
                y=job.y,
                z=job.z,
                classes=job.classes if job.classes in (None, "all") else list(job.classes),
                skip_bad_rows=job.skip_bad_rows,
                crs=plan.crs,
                to_crs=plan.to_crs,
                stdin=_stdin(job) if "-" in job.inputs else None,
                layer=job.layer,
                returns=job.returns,
                window=job.window,
                value=job.value,
                band=job.band,
            )
    cloud = result.cloud
    for message in cloud.warnings:
        state.say(logging.WARNING, message)
    for message in getattr(cloud, "notes", ()):
        state.say(logging.INFO, message)
    state.xyz = cloud.xyz
    if job.window is not None:
        state.say(logging.INFO, "the %s %s: %d points inside", opt("window"),
                  " ".join(f"{v:.12g}" for v in job.window), len(cloud.xyz))  # fmt: skip
    state.say(
        logging.INFO,
        "read %d points from %d input(s) in %.2f s (%s)",
        len(cloud.xyz),
        len(cloud.sources),
        t.elapsed,
        crs_label(cloud.crs),
    )


def _array_cloud(points, crs, to_crs, window=None):
    import numpy as np

    from tinbuild.crs import reproject_xy
    from tinbuild.io.read.lidar import in_window
    from tinbuild.io.read.readers import PointCloud

    xyz = np.full((len(points), 3), np.nan)
    xyz[:, : points.shape[1]] = points
    if to_crs is not None and crs is not None:
        xyz[:, :2] = reproject_xy(xyz[:, :2], crs, to_crs)
        crs = to_crs
    outside = 0
    if window is not None:
        inside = in_window(xyz, window)
        xyz, outside = np.ascontiguousarray(xyz[inside]), int(len(xyz) - inside.sum())
    return PointCloud(
        n_outside_window=outside,
        xyz=xyz,
        crs=crs,
        warnings=[],
        n_bad_rows=0,
        n_filtered=0,
        sources=["<array>"],
        source_of_row=np.zeros(len(xyz), np.int32),
    )


def clean(state: RunState) -> None:
    """Checks on the points before the work: enough of them; the DEM grid that ``res`` or
    ``like`` fixes (a grid that cannot be made fails here, before triangulating)."""
    job = state.job
    if len(state.xyz) < 3:
        where = ", ".join(job.inputs) if job.points is None else "the points array"
        if job.window is not None:
            where += f" inside the {opt('window')}"
        raise DegenerateInputError(
            f"{len(state.xyz)} point(s) read from {where}: a TIN needs at least 3"
        )
    if _dems(state) and (job.res is not None or job.like is not None):
        state.result.grid = _make_grid(state, state.xyz[:, :2])


def _dems(state: RunState) -> list:
    from tinbuild.outputs import DemOutput

    return [o for o in state.plan.outputs if isinstance(o, DemOutput)]


def _make_grid(state: RunState, points_xy, triangles=None):
    from tinbuild.grid import GridSpec

    job = state.job
    like = None
    if job.like is not None:
        from tinbuild.io.write.raster_out import grid_from_raster

        like = grid_from_raster(job.like)
    g = GridSpec.from_options(
        points_xy=points_xy,
        res=job.res,
        bounds=job.bounds,
        tap=job.tap,
        like=like,
        crs=state.result.cloud.crs,
        triangles=triangles,
    )
    state.say(
        logging.INFO,
        "DEM grid: %d x %d cells of %g x %g, bounds %s",
        g.width,
        g.height,
        *g.res,
        " ".join(f"{v:.12g}" for v in g.bounds),
    )
    if job.core is not None:
        g = _core_grid(state, g)
    _check_grid_size(state, g, default_res=job.res is None and job.like is None)
    return g


def _core_grid(state: RunState, g):
    """With a core: the window of the grid whose cell centres lie in it (the tile's DEM)."""
    from tinbuild.grid import core_window

    job = state.job
    win = core_window(g, job.core, job.bounds)
    if win is None:
        raise InputError(
            f"the {opt('core')} {' '.join(f'{v:.12g}' for v in job.core)} holds no cell centre "
            "of the DEM grid",
            param="core",
        )
    state.full_grid, state.dem_window = g, win
    sub = g.window_grid(win)
    state.say(logging.INFO, "the core's DEM: %d x %d cells from row %d, column %d, bounds %s",
              win.width, win.height, win.row_off, win.col_off,
              " ".join(f"{v:.12g}" for v in sub.bounds))  # fmt: skip
    return sub


def _check_grid_size(state: RunState, g, default_res: bool) -> None:
    """Refuse, before any cell is computed, a grid beyond ``max_grid_cells`` or an
    uncompressed DEM (ESRI ASCII grid, GeoTIFF with COMPRESS=NONE) bigger than the free space."""
    import shutil

    job = state.job
    cells = g.width * g.height
    if cells > job.max_grid_cells:
        why = " (the default cell size, from the points' spacing)" if default_res else ""
        raise InputError(
            f"the DEM grid would be {g.width} x {g.height} = {cells:,} cells of "
            f"{g.res[0]:g} x {g.res[1]:g}{why}, more than {opt('max_grid_cells')} "
            f"{job.max_grid_cells:,}; give a coarser {opt('res')} (or raise "
            f"{opt('max_grid_cells')})",
            param="res",
        )
    for o in _dems(state):
        need = o.uncompressed_bytes(cells)
        if need is None:
            continue
        free = shutil.disk_usage(os.path.dirname(os.path.abspath(o.path))).free
        if need > free:
            raise OutputError(
                f"{o.path} needs about {need / 1e9:.3g} GB ({cells:,} cells, uncompressed) and "
                f"{free / 1e9:.3g} GB are free; give a coarser {opt('res')}",
                param="res",
            )


def constrain(state: RunState) -> None:
    """The ``clip`` area and the breakline files, in the points' CRS; the ``flatten`` water
    (its points dropped, its shorelines breaklines at their levels); the volumes' ``base`` and
    ``volume_areas``."""
    if state.job.clip is not None:
        state.clip_area = _read_clip(state)
    state.line_sets = _read_breaklines(state)
    if state.job.flatten is not None:
        _flatten(state)
    if state.job.base is not None:
        _read_base(state)


def _crs_note(state, what: str, path: str, crs, points_crs, later=None, about=None) -> bool:
    """Warn about a CRS mismatch; True when ``crs`` must be reprojected to the points'.
    ``later``: a list the warning is put in instead (said once the file proved usable);
    ``about``: the record's tag (:meth:`RunState.say`)."""
    from tinbuild.crs import crs_equal, crs_label

    message = None
    reproject = crs is not None and points_crs is not None and not crs_equal(crs, points_crs)
    if reproject:
        message = f"{what} {path} is in {crs_label(crs)}; reprojected to the points' " \
                  f"{crs_label(points_crs)}"  # fmt: skip
    elif (crs is None) != (points_crs is None):
        message = f"{what} {path} is in {crs_label(crs)} and the points in " \
                  f"{crs_label(points_crs)}: assuming the same coordinates"  # fmt: skip
    if message is not None:
        if later is not None:
            later.append(message)
        else:
            state.say(logging.WARNING, "%s", message, about=about)
    return reproject


def _read_clip(state: RunState):
    from tinbuild.crs import reproject_xy
    from tinbuild.io.read.lines_in import read_clip_polygons

    path, crs = state.job.clip, state.result.cloud.crs
    area, clip_crs = read_clip_polygons(path)
    if _crs_note(state, opt("clip"), path, clip_crs, crs, about=LINE_FILES):
        import shapely

        area = shapely.transform(area, lambda xy: reproject_xy(xy, clip_crs, crs))
    return area


def _read_polygons(state: RunState, param: str, **kw):
    """A polygon file of ``param`` (:func:`tinbuild.io.read.lines_in.read_polygons`) in the points'
    CRS: without a CRS of its own it is in the points' input CRS (``crs``). Its warnings (the
    CRS's among them) are in ``warnings``, for the caller to say."""
    from tinbuild.crs import reproject_xy
    from tinbuild.io.read.lines_in import read_polygons

    path, crs = getattr(state.job, param), state.result.cloud.crs
    polys = read_polygons(path, param, **kw)
    if polys.crs is None and state.plan.crs is not None:
        polys.crs = state.plan.crs
    if _crs_note(state, opt(param), path, polys.crs, crs, later=polys.warnings):
        import shapely

        polys.geoms = shapely.transform(polys.geoms, lambda xy: reproject_xy(xy, polys.crs, crs))
    return polys


def _flatten(state: RunState) -> None:
    """The water bodies of ``flatten`` (:mod:`tinbuild.flatten`): cut to the points' extent,
    the points inside dropped, their levels (given, or from the ground along the shoreline:
    the TIN of the points left), their shorelines added as hard breaklines. A tile takes the
    bodies from its batch (``given_water``: cut to the collection's hull, with their levels)."""
    import numpy as np

    from tinbuild import flatten as fl

    job, cloud = state.job, state.result.cloud
    if not np.isfinite(state.xyz[:, 2]).any():
        raise InputError(f"{opt('flatten')} flattens elevations, and the points have no z",
                         param="flatten")  # fmt: skip
    xy = state.xyz[:, :2]
    if state.given_water is not None:
        found = state.given_water
    else:
        found, warnings = _water(state, fl.points_hull(xy))
        for message in warnings:
            state.say(logging.WARNING, message)
    bodies = found.bodies
    covered = fl.covered_points(xy, bodies, check=state.check, margin=job.tolerance)
    if covered.any():
        state.kept_rows = np.flatnonzero(~covered)
        state.xyz = np.ascontiguousarray(state.xyz[state.kept_rows])
        if not job.keep_data:
            cloud.xyz = None  # (its rows are the kept ones' and the water's: no longer needed)
    if len(state.xyz) < 3:
        raise DegenerateInputError(
            f"{len(state.xyz)} point(s) left outside the water of "
            f"{opt('flatten')} {job.flatten}: a TIN needs at least 3"
        )
    state.result.flatten = found
    if state.water_pass:  # (a batch's pass for the levels: the points outside the water)
        return
    if any(b.level is None and b.area is not None for b in bodies):
        state.points_alone = _points_alone(state)
        fl.shoreline_levels(state.points_alone, bodies, check=state.check)
    state.line_sets.append(fl.shore_lines(bodies, job.flatten))
    used = [b for b in bodies if b.area is not None]
    state.say(logging.INFO, "%s: %d water body(ies) from %d polygon(s) (%d outside the points' "
              "hull), %d point(s) inside dropped; levels %s", opt("flatten"), len(used),
              found.polygons, found.outside, int(covered.sum()),
              ", ".join(f"{b.level:.6g} ({b.source})" for b in used[:10])
              + (", ..." if len(used) > 10 else ""))  # fmt: skip


def _water(state: RunState, hull) -> tuple:
    """``(Flattening, warnings)``: the water bodies of ``flatten``'s polygons (in the points'
    CRS) cut to the points' convex ``hull``; an error when none meets it. The warnings (the
    file's CRS) are for the caller to say, once the file proved usable."""
    from tinbuild import flatten as fl

    job = state.job
    polys = _read_polygons(state, "flatten", field=job.flatten_z)
    bodies = fl.water_bodies(polys.geoms, polys.levels, features=polys.features,
                             path=job.flatten, field=job.flatten_z)  # fmt: skip
    found = fl.Flattening(path=job.flatten, field=job.flatten_z, polygons=len(polys.geoms),
                          bodies=bodies, outside=fl.cut_to(bodies, hull))  # fmt: skip
    if found.outside == len(bodies):
        box = " ".join(f"{v:.12g}" for v in hull.bounds)
        raise InputError(f"{opt('flatten')} {job.flatten}: none of its {len(polys.geoms)} "
                         f"polygon(s) overlaps the points (their extent {box}): a different "
                         "CRS?", param="flatten")  # fmt: skip
    return found, polys.warnings


def water_of(job: Job, crs, given_crs, hull) -> tuple:
    """``(Flattening, warnings)``: the water bodies of ``job``'s ``flatten`` as its run makes
    them over points in ``crs`` whose convex hull is ``hull`` (a shapely geometry:
    :func:`tinbuild.flatten.points_hull`): a batch makes them once for its tiles
    (:mod:`tinbuild.collection.pieces`)."""
    from types import SimpleNamespace

    state = RunState(job=job, plan=SimpleNamespace(crs=given_crs),
                     result=SimpleNamespace(cloud=SimpleNamespace(crs=crs)))  # fmt: skip
    return _water(state, hull)


def _read_base(state: RunState) -> None:
    """The volumes' base (a level, or the raster over the points and lines: whole cells,
    warped when in another CRS) and the ``volume_areas`` polygons."""
    import numpy as np

    from tinbuild.volume import Base

    job = state.job
    if isinstance(job.base, str):
        from tinbuild.io.read.base_raster import raster_crs, read_base

        xy = [state.xyz[:, :2]] + [line[:, :2] for s in state.line_sets for line in s.lines]
        lo = np.min([a.min(axis=0) for a in xy if len(a)], axis=0)
        hi = np.max([a.max(axis=0) for a in xy if len(a)], axis=0)
        from tinbuild.crs import crs_equal

        crs, own = state.result.cloud.crs, raster_crs(job.base)
        warp = own is not None and crs is not None and not crs_equal(own, crs)
        state.base = read_base(job.base, (*lo.tolist(), *hi.tolist()), crs, own if warp else None)
        _crs_note(state, opt("base"), job.base, own, crs)  # (once it is read: no warning first)
    else:
        state.base = Base(level=job.base)
    if job.volume_areas is not None:
        state.volume_areas = _read_polygons(state, "volume_areas", attributes=True)
        for message in state.volume_areas.warnings:
            state.say(logging.WARNING, message)


#: The tag (:meth:`RunState.say`'s ``about``) of what reading the line files says (their CRS,
#: their own warnings): a batch's tiles leave it out, its parent says each once
#: (:mod:`tinbuild.collection.run`).
LINE_FILES = "line_files"


def lines_of(job: Job, crs, given_crs=None, names=None) -> tuple[list, Any]:
    """``(line sets, clip area)`` of ``job`` as its run reads them over points in ``crs``
    (``given_crs``: the job's parsed ``crs``, which lines without one take): a batch computes
    what its tiles' lines need from these (:mod:`tinbuild.collection.pieces`). ``names``
    names the parameters in what it says (:meth:`RunState.say`)."""
    from types import SimpleNamespace

    state = RunState(job=job, plan=SimpleNamespace(crs=given_crs), names=names,
                     result=SimpleNamespace(cloud=SimpleNamespace(crs=crs)))  # fmt: skip
    area = _read_clip(state) if job.clip is not None else None
    return _read_breaklines(state), area


def _read_breaklines(state: RunState) -> list:
    if not (state.job.breaklines or state.job.soft_breaklines):
        return []  # the line readers import fiona, pyogrio, shapely: not for a run without lines
    from tinbuild.crs import crs_label, reproject_xy
    from tinbuild.io.read.lines_in import read_lines

    job, crs = state.job, state.result.cloud.crs
    sets = []
    for name, kind in (("breaklines", "hard"), ("soft_breaklines", "soft")):
        for path in getattr(job, name):
            s = read_lines(path, kind)
            for message in s.warnings:  # (tagged: a batch says the line files' notes once)
                state.say(logging.WARNING, message, about=LINE_FILES)
            if s.crs is None and state.plan.crs is not None:
                # lines without a CRS of their own are in the points' input CRS (crs)
                s.crs = state.plan.crs
                state.say(
                    logging.INFO,
                    "%s %s has no CRS: taking %s %s",
                    opt(name),
                    path,
                    opt("crs"),
                    crs_label(s.crs),
                    about=LINE_FILES,
                )
            if _crs_note(state, opt(name), path, s.crs, crs, about=LINE_FILES):
                for line in s.lines:
                    line[:, :2] = reproject_xy(line[:, :2], s.crs, crs)
            sets.append(s)
    return sets


def triangulate(state: RunState) -> None:
    """The (constrained) Delaunay TIN of the points, breaklines and clip rings."""
    from tinbuild.tin import triangulate as build

    job, result = state.job, state.result
    xyz = state.xyz
    t0 = time.perf_counter()  # (the report takes sort, sweep, flips from tin.stats)
    if state.line_sets or state.clip_area is not None:
        n_points = len(xyz)  # (the simplification lets go of state.xyz)
        tin, point_dups = _constrained(state)
        if result.flatten is not None:
            _flat_water(state, tin, n_points)
    elif _simplifying(job):
        tin, point_dups = _simplified(state, xyz)
    else:
        lend = not job.keep_data  # (an array job's cloud is a copy of the array, also ours)
        if lend:  # the points' memory becomes tin.points: no second copy of the cloud
            state.xyz = result.cloud.xyz = None
        tin = build(xyz, duplicates=job.duplicates, tolerance=job.tolerance, threads=job.threads,
                    overwrite_points=lend)  # fmt: skip
        del xyz
        point_dups = tin.n_duplicates
    elapsed = time.perf_counter() - t0
    if point_dups:
        tol = f", {opt('tolerance')} {job.tolerance:g}" if job.tolerance else ""
        state.say(
            logging.WARNING,
            "merged %d duplicate point(s) (%s %s%s)",
            point_dups,
            opt("duplicates"),
            job.duplicates,
            tol,
            about="duplicates",
        )
    result.tin = tin
    result.surface = tin if job.value is None else _value_surface(state, tin)
    log.debug("triangulation statistics: %s", tin.stats.as_dict())
    state.say(
        logging.INFO,
        "triangulated %d points into %d triangles in %.2f s",
        len(tin.points),
        len(tin.triangles),
        elapsed,
    )
    if job.verify:
        state.check()
        with state.timed("verify") as v:
            tin.verify()
        state.say(logging.INFO, "verified: the TIN is valid and Delaunay (%.2f s)", v.elapsed)


def _simplifying(job: Job) -> bool:
    return job.z_tolerance is not None or job.max_points is not None


def _simplified(state: RunState, points, forced=None, segments=None, kinds=None,
                duplicates=None):  # fmt: skip
    """``z_tolerance`` / ``max_points``: the simplified TIN of ``points``
    (:func:`tinbuild.simplification.simplify`); ``(tin, duplicates merged)``."""
    from tinbuild.simplification import simplify

    job = state.job
    with state.timed("simplify") as t:
        s = simplify(points, z_tolerance=job.z_tolerance, max_points=job.max_points,
                     duplicates=duplicates or job.duplicates, tolerance=job.tolerance,
                     forced=forced, segments=segments, segment_kinds=kinds,
                     threads=job.threads, blocks=raster_blocks(job))  # fmt: skip
    state.result.simplified = s
    if s.stopped == "max_points" and job.z_tolerance is not None:
        state.say(logging.WARNING, "%s %d reached before %s %g: the largest error is %.6g",
                  opt("max_points"), job.max_points, opt("z_tolerance"), job.z_tolerance,
                  s.max_error)  # fmt: skip
    state.say(logging.INFO, "simplified: %d of %d points kept (%.3g%%), max error %.6g, RMS "
              "%.6g, in %.2f s", s.kept, s.points_in, 100.0 * s.kept / max(s.points_in, 1),
              s.max_error, s.rms_error, t.elapsed)  # fmt: skip
    if state.xyz is not None and not job.keep_data:
        state.xyz = state.result.cloud.xyz = None
    return s.tin, s.duplicates_merged


def raster_blocks(job: Job):
    """The blocks of the simplification (:class:`tinbuild.blocks.Lattice`): the first input's
    lattice when every input is a north-up raster and ``max_points`` is not given (a budget
    over all the points: one greedy order), else None."""
    if job.max_points is not None or not job.inputs or "-" in job.inputs:
        return None
    from tinbuild.formats import input_format_of

    if any(input_format_of(p, job.input_format) != "raster" for p in job.inputs):
        return None
    from tinbuild.blocks import Lattice
    from tinbuild.io.read.raster_in import raster_lattice

    got = raster_lattice(job.inputs[0])
    return None if got is None else Lattice(*got)


def _value_surface(state: RunState, tin):
    """The TIN with ``value`` as its z: the input rows' values merged by the duplicate rule as
    z was; the rows after the points (the lines' vertices and crossings, the clip rings') take
    the value surface of the points alone (a tile's: from the batch, ``line_value``)."""
    import numpy as np

    from tinbuild.breaklines import surface_at
    from tinbuild.tin import merge_values

    job, values = state.job, state.result.cloud.value
    rule = "first" if job.duplicates == "error" else job.duplicates
    n = len(values)
    if len(tin.point_of_input) > n and state.line_value is not None:  # a tile's, from the batch
        rows = state.line_rows
        line = state.line_value if rows is None else state.line_value[rows]
        merged = merge_values(tin, np.concatenate([values, line]), rule)
    elif len(tin.point_of_input) > n:  # line vertices and crossings after the points
        if state.points_alone is None:
            state.points_alone = _points_alone(state)
        alone = state.points_alone
        surface = alone.with_z(merge_values(alone, values, rule))
        # (surface_at: the same bits in any TIN holding the triangle, as a tile's must be)
        line_xy = tin.points[tin.point_of_input[n:], :2]
        values = np.concatenate([values, surface_at(surface, line_xy)])
        merged = merge_values(tin, values, rule)
        added = np.flatnonzero(np.isnan(merged))  # no input row (none: crossings are rows)
        merged[added] = surface_at(surface, tin.points[added, :2])
    else:
        merged = merge_values(tin, values, rule)
    v = merged[np.isfinite(merged)]
    if v.size:
        state.say(logging.INFO, "the surface: %s %s (from %s), %.6g to %.6g", opt("value"),
                  job.value, ", ".join(sorted(set(state.result.cloud.value_fields))),
                  float(v.min()), float(v.max()))  # fmt: skip
    return tin.with_z(merged)


def _flat_water(state: RunState, tin, n: int) -> None:
    """The triangles inside the water get its level (:func:`tinbuild.flatten.flat_triangles`;
    ``n``: the points triangulated, before the line vertices); the Tin's input maps go back to
    the rows read (the water's points: -1)."""
    import numpy as np

    from tinbuild.flatten import flat_triangles

    state.water = flat_triangles(tin, state.result.flatten.bodies, n)
    rows = state.kept_rows
    if rows is None:
        return
    index = tin.input_index
    tin.input_index = np.where(index >= 0, rows[np.maximum(index, 0)], -1).astype(np.int32)
    poi = np.full(state.result.cloud.n_points + len(tin.point_of_input) - n, -1, np.int32)
    poi[rows] = tin.point_of_input[:n]
    poi[state.result.cloud.n_points :] = tin.point_of_input[n:]
    tin.point_of_input = poi


def _points_alone(state: RunState):
    from tinbuild.tin import triangulate as build

    job = state.job
    return build(state.xyz, duplicates=job.duplicates, tolerance=job.tolerance, threads=job.threads)


def _constrained(state: RunState):
    """Breaklines and clip rings: the points and line vertices assembled, then the CDT."""
    import numpy as np

    from tinbuild.breaklines import arrangement, assemble, clip_rings, pieces_in
    from tinbuild.tin import triangulate as build

    job, xyz = state.job, state.xyz
    points_only = []

    def surface():
        """The TIN of the points alone (built once): the surface z of Z-less lines."""
        if not points_only:
            if state.points_alone is None:
                log.info("triangulating the points alone (the surface of lines without Z)")
                state.points_alone = build(
                    xyz, duplicates=job.duplicates, tolerance=job.tolerance, threads=job.threads
                )
            points_only.append(state.points_alone)
        return points_only[0]

    duplicates = job.duplicates
    if duplicates == "error":
        # the rule is about the points: line vertices on points or shared by lines merge
        surface()
        duplicates = "first"
    extra = clip_rings(state.clip_area) if state.clip_area is not None else ()
    asm = assemble(xyz, state.line_sets, z_mode=job.breakline_z, surface=surface, extra_soft=extra,
                   near=job.core is None, surface_z=state.line_z, hull=state.line_hull,
                   cut=state.line_cut)  # fmt: skip
    for message in asm.warnings:  # (the lines cut at the points' hull: a batch says it once)
        state.say(logging.WARNING, message, about="lines_cut")
    state.check()
    n_segments = len(asm.segments)
    asm, among_lines = arrangement(asm, len(xyz), duplicates=duplicates, threads=job.threads)
    if state.line_region is not None:
        asm, state.lines_left_out = pieces_in(asm, len(xyz), state.line_region, state.line_also)
        state.line_rows = asm.line_rows
    state.check()
    if _simplifying(job):
        # every line vertex stays: the breaklines and clip rings are kept whole
        tin, _ = _simplified(state, asm.points, forced=np.arange(len(xyz), len(asm.points)),
                             segments=asm.segments, kinds=asm.kinds,
                             duplicates=duplicates)  # fmt: skip
    else:
        tin = build(
            asm.points,
            duplicates=duplicates,
            tolerance=job.tolerance,
            segments=asm.segments,
            segment_kinds=asm.kinds,
            threads=job.threads,
        )
    st = tin.stats = _line_stats(tin.stats, among_lines, n_segments)
    state.say(
        logging.INFO,
        "breaklines: %d line(s), %d vertices, %d segments -> %d constrained "
        "edges (%d split at points, %d overlaps, %d crossing points, %d zero-length "
        "dropped) in %.2f s",
        asm.lines_in,
        asm.vertices,
        st.segments_in,
        st.constrained_edges,
        st.segment_splits_at_points,
        st.segment_overlaps,
        st.crossing_points,
        st.segments_zero_length,
        st.seconds_constrain,
    )
    n = len(xyz)
    mapped = tin.point_of_input[:n]
    point_dups = n - len(np.unique(mapped[mapped >= 0])) - int(np.count_nonzero(mapped < 0))
    if _simplifying(job):
        point_dups = state.result.simplified.duplicates_merged
    # the nodes' input_id names input points only: breakline vertices (rows after the points)
    # are -1 like the crossing points
    tin.input_index = np.where(tin.input_index >= n, -1, tin.input_index).astype(np.int32)
    return tin, point_dups


def _line_stats(stats, among_lines, n_segments):
    """The TIN's breakline counts with those of the crossings made among the lines alone
    (:func:`tinbuild.breaklines.arrangement`; None: none were)."""
    import dataclasses

    if among_lines is None:
        return stats
    summed = ("segment_splits_at_points", "segment_overlaps", "crossing_points",
              "crossings_on_points", "constraint_crossed_flips", "seconds_constrain")  # fmt: skip
    change = {f: getattr(stats, f) + getattr(among_lines, f) for f in summed if hasattr(stats, f)}
    return dataclasses.replace(
        stats,
        segments_in=n_segments,
        segments_zero_length=among_lines.segments_zero_length,
        **change,
    )


def trim(state: RunState) -> None:
    """Boundary control: the ``keep`` mask of the ``concavity`` peel, ``max_edge`` and ``clip``;
    with a ``core``, ``keep`` is then what the tile owns (the DEM keeps the trimming's mask)."""
    _trim(state)
    if state.job.core is not None:
        _own(state)


def _own(state: RunState) -> None:
    import numpy as np

    from tinbuild.ownership import owned_triangles

    result = state.result
    tin = result.tin
    state.dem_keep = result.keep
    owned = owned_triangles(tin.points, tin.triangles, state.job.core)
    result.keep = owned if result.keep is None else result.keep & owned
    others = [o.path for o in state.plan.outputs if o.kind not in ("raster", "preview")]
    if others and not result.keep.any() and state.nothing_owned is not None:
        state.nothing_owned(state)  # a tile's (its DEM cells only, or nothing)
    elif others and not result.keep.any():
        raise InputError(
            f"the {opt('core')} owns no triangle (none has its centroid in it): nothing to "
            f"write to {', '.join(others)}",
            param="core",
        )
    state.say(logging.INFO, "the %s owns %d of the %d triangles (by centroid)", opt("core"),
              int(np.count_nonzero(result.keep)), len(tin.triangles))  # fmt: skip


def _trim(state: RunState) -> None:
    job, result = state.job, state.result
    given = [n for n in ("concavity", "max_edge") if getattr(job, n) is not None]
    if state.clip_area is not None:
        given.append("clip")
    with state.timed("trim"):
        if not given:
            return
        from tinbuild.trim import trim as trim_mask

        tin = result.tin
        result.keep, rep = trim_mask(
            tin.points,
            tin.triangles,
            tin.neighbors,
            max_edge=job.max_edge,
            concavity=job.concavity,
            clip=state.clip_area,
            clip_constrained=state.clip_area is not None,
            protect=state.water,
        )
        result.trim_report = rep
    removed = {
        "concavity": rep.removed_concavity,
        "max_edge": rep.removed_max_edge,
        "clip": rep.removed_clip,
    }
    for name in ("concavity", "max_edge"):
        if getattr(rep, name + "_auto"):
            state.say(logging.INFO, "%s auto: %g", opt(name), getattr(rep, name))
    state.say(
        logging.INFO,
        "trimmed %s; %d kept",
        ", ".join(f"{removed[n]} triangle(s) by {opt(n)}" for n in given),
        rep.kept,
    )
    if rep.kept == 0:
        raise InputError(f"no triangle is left after {' / '.join(opt(n) for n in given)}")


def grid(state: RunState) -> None:
    """The DEM grid (the default cell size needs the triangles) and the window source."""
    result = state.result
    if not _dems(state):
        return
    if result.grid is None:
        tin = result.tin
        result.grid = _make_grid(state, tin.points[:, :2], tin.triangles)


def contours(state: RunState) -> None:
    """Contour lines on the (trimmed) TIN, before any output: a bad interval writes nothing."""
    job, result = state.job, state.result
    if job.contours is None:
        return
    import numpy as np

    from tinbuild.contours import contour_lines

    base = job.contour_base if job.contour_base is not None else 0.0
    with state.timed("contours") as t:
        result.contours = contour_lines(result.surface, job.contours, base=base, keep=result.keep)
    c = result.contours
    state.say(
        logging.INFO,
        "traced %d contour line(s) (%d closed) at %d level(s) in %.2f s",
        len(c),
        int(np.count_nonzero(c.closed)),
        len(c.levels),
        t.elapsed,
    )


def volume(state: RunState) -> None:
    """Cut, fill, net and area of the kept TIN against the ``base`` (:mod:`tinbuild.volume`),
    and of its parts in each ``volume_areas`` polygon; one line of the summary."""
    job, result = state.job, state.result
    if job.base is None:
        return
    from tinbuild.volume import VolumeRow, Volumes, area_parts, summary, volume_parts

    tin = result.surface
    tri = tin.triangles if result.keep is None else tin.triangles[result.keep]
    unit = None
    if result.cloud.crs is not None:
        from tinbuild.crs import horizontal_unit

        unit = horizontal_unit(result.cloud.crs)[0]
    with state.timed("volume") as t:
        parts = volume_parts(tin.points, tri, state.base, check=state.check)
        found = Volumes(base=state.base, total=VolumeRow.of_parts(parts), unit=unit, parts=parts)
        areas = state.volume_areas
        if areas is not None:
            found.row_parts = area_parts(tin.points, tri, state.base, areas.geoms, state.check)
            found.rows = [VolumeRow.of_parts(p) for p in found.row_parts]
            found.areas_path, found.features = job.volume_areas, areas.features.tolist()
            found.attributes = areas.attributes
    result.volume = found
    # (a tile's volume is a part of its batch's, which says the total)
    level = SUMMARY if job.core is None else logging.INFO
    state.say(level, "volume against the %s: %s", state.base.label(), summary(found.total, unit))
    for f, row in zip(found.features or (), found.rows or (), strict=True):
        state.say(logging.INFO, "  %s feature %d: %s", opt("volume_areas"), f, summary(row, unit))
    state.say(logging.INFO, "volumes in %.2f s", t.elapsed)


def write(state: RunState) -> None:
    """Every output, committed as one step: DEMs first (their writer refuses bad creation
    options before writing anything), then the others, each into its temporary files; then all
    renamed into place together (:func:`tinbuild.io.write.atomic.commit_group`: all or none), then
    the
    preview (it reads the DEM) and the report."""
    from tinbuild.io.write.atomic import commit_group
    from tinbuild.outputs import Built, DemOutput, LandXMLOutput, PreviewOutput

    result = state.result
    outputs = state.plan.outputs
    if any(isinstance(o, LandXMLOutput) for o in outputs):
        # A CRS that LandXML cannot describe (degrees) fails before any output is written.
        from tinbuild.io.write.landxml import landxml_units

        landxml_units(result.cloud.crs)
    if any(o.kind == "dxf" for o in outputs):
        from tinbuild.io.write.dxf import check_crs

        check_crs(result.cloud.crs)  # (degrees: before any output is written, too)
    built = Built(tin=result.tin, keep=result.keep, crs=result.cloud.crs, grid=result.grid,
                  contours=result.contours, surface=result.surface, value=state.job.value,
                  contours_seconds=result.seconds.get("contours", 0.0))  # fmt: skip
    if _dems(state):
        if not state.job.keep_data and all(o.kind in ("raster", "preview") for o in outputs):
            # a DEM needs the points and triangles only (and the neighbours if trimmed)
            result.tin.release_tables(neighbors=result.keep is not None)
        built.dem = _dem_source(state)
    for key in ("attributes", "rasterize", "write"):
        result.seconds[key] = 0.0
    main = sorted((o for o in outputs if not isinstance(o, PreviewOutput)),
                  key=lambda o: not isinstance(o, DemOutput))  # fmt: skip
    with commit_group() as group:
        done = [_write_one(state, o, built) for o in main]
        state.check()
        t0 = time.perf_counter()
        group.commit()  # (SIGINT / SIGTERM are held back for these few renames)
        result.seconds["write"] += time.perf_counter() - t0
    for o, entry in zip(main, done, strict=True):
        entry["files"] = [os.path.abspath(t) for t in o.targets() if os.path.exists(t)]
        result.written.extend(o.written())
    for o in outputs:
        if isinstance(o, PreviewOutput):
            state.check()
            _write_one(state, o, built)
            result.written.append(o.path)
    _finish(state)


def _dem_source(state: RunState):
    from tinbuild.rasterize import DemSource

    job, result = state.job, state.result
    options = None
    if job.also:
        from tinbuild.derived import DerivedOptions

        options = DerivedOptions(
            z_factor=1.0 if job.z_factor is None else job.z_factor,
            azimuth=315.0 if job.azimuth is None else job.azimuth,
            altitude=45.0 if job.altitude is None else job.altitude,
            percent=job.slope_percent,
            zero_for_flat=job.zero_for_flat,
        )
        g = result.grid
        if (
            g.crs is not None
            and g.crs.is_geographic
            and job.z_factor is None
            and ({"slope", "hillshade"} & set(job.also))
        ):
            state.say(
                logging.WARNING,
                "the DEM is in degrees: slope and hillshade take the "
                "elevations in degrees too; give %s (about 0.000009 for elevations in "
                "metres, 1/111120)",
                opt("z_factor"),
            )
    windowed = state.dem_window is not None
    return DemSource(
        result.surface,
        state.full_grid if windowed else result.grid,
        window=state.dem_window,
        keep=state.dem_keep if windowed else result.keep,
        nodata=job.nodata,
        dtype=job.dtype,
        derived=job.also,
        derived_options=options,
        value=job.value,
        base=state.base,
    )


def _write_one(state: RunState, o, built) -> dict:
    """One writer; its entry in ``Result.outputs`` (``files`` filled in once committed)."""
    result = state.result
    t0 = time.perf_counter()
    info = dict(o.write(built, state.progress_of(f"writing {o.path}")) or {})
    elapsed = time.perf_counter() - t0
    inner = info.get("seconds") or {}
    a_s = float(inner.get("attributes", 0.0))
    r_s = float(inner.get("rasterize", 0.0))
    result.seconds["attributes"] += a_s
    result.seconds["rasterize"] += r_s
    result.seconds["write"] += elapsed - a_s - r_s
    if o.kind == "preview":
        entry = {"kind": "preview", "driver": "PNG", **info}
        state.say(logging.INFO, "wrote the quick-look %s of %s", o.path, o.dem.path)
    else:
        entry = {"path": o.path, "kind": o.kind, "driver": o.driver, "files": [], **info}
        state.say(logging.INFO, "wrote %s in %.2f s", o.path, elapsed)
        log.debug("%s: %s", o.path, info)
    result.outputs.append(entry)
    return entry


def _finish(state: RunState) -> None:
    """The report file (``report``; ``-`` is left to the caller) and the closing line."""
    import numpy as np

    job, result = state.job, state.result
    state.check()
    result.seconds["total"] = time.perf_counter() - state.t_start
    if job.report is not None and job.report != "-":
        from tinbuild.report import write_report

        write_report(job.report, result.report, overwrite=job.overwrite)
        result.written.append(job.report)
    tin = result.tin
    kept = len(tin.triangles) if result.keep is None else int(np.count_nonzero(result.keep))
    state.say(
        logging.INFO,
        "done: %d points, %d triangles written to %s in %.2f s",
        len(tin.points),
        kept,
        ", ".join(job.outputs),
        result.seconds["total"],
    )


#: The steps of :func:`run`, in order.
STEPS = (read, clean, constrain, triangulate, trim, grid, contours, volume, write)
