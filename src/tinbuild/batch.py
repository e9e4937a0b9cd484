"""The batch conveniences around :func:`tinbuild.tiles.run_tiles`: tiles whose outputs exist
(``skip_existing``), the mosaic of the tile DEMs, the batch report, and the tiles run on a
``dask.distributed`` cluster.

Nothing here imports :mod:`tinbuild.tiles` (which calls these): the tile function and the
summary of a failed tile are handed in.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import secrets
import time

from tinbuild.errors import Cancelled, OutputError, ParameterError, TinbuildError, opt

__all__ = ["batch_report", "check_batch", "existing_outputs", "run_on_dask", "write_mosaic"]

log = logging.getLogger("tinbuild")

#: Bumped when a key of the batch report changes meaning or disappears.
BATCH_REPORT_VERSION = 1

MOSAIC_EXTENSIONS = {".vrt": "VRT", ".tif": "COG", ".tiff": "COG"}


# --- outputs that exist ------------------------------------------------------------------------


def existing_outputs(job) -> tuple[list, list, list]:
    """``(there, missing, dem)``: the products of ``job``'s outputs that exist and those that do
    not, and the products of its DEM outputs (the DEM and its ``also`` siblings)."""
    from tinbuild.outputs import DemOutput, plan_outputs

    outputs = plan_outputs(job, lambda message: None)
    products = [p for o in outputs for p in o.products()]
    there = [p for p in products if os.path.lexists(p)]
    dem = [p for o in outputs if isinstance(o, DemOutput) for p in o.products()]
    return there, [p for p in products if p not in there], dem


def partial_error(name: str, there: list, missing: list) -> OutputError:
    """The single-run rule of ``skip_existing``, per tile."""
    return OutputError(
        f"tile {name}: {', '.join(there)} already exist(s) but {', '.join(missing)} not: "
        f"{opt('skip_existing')} skips a tile only when all its outputs are there (a tile's "
        "outputs are renamed into place together); remove them to redo the tile"
    )


# --- before any work ---------------------------------------------------------------------------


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


def check_batch(plan, mosaic) -> dict | None:
    """The batch's own files, checked before any work: the mosaic (``.vrt`` or ``.tif``, a
    DEM to cover, not there without ``overwrite``; with ``skip_existing`` an existing mosaic
    is kept when every tile is skipped) and the report (not an output). Returns the mosaic's
    plan: ``path, driver, skip``, or None."""
    from tinbuild.io.atomic import check_output_path

    job = plan.job
    outputs = {os.path.realpath(p) for t in (*plan.tiles, *plan.skipped) for p in t.job.outputs}
    report = job.report if job is not None else None
    if report is not None and report != "-":
        if os.path.realpath(report) in outputs:
            raise ParameterError("report", "the report cannot be an output")
        check_output_path(report, overwrite=job.overwrite or job.skip_existing)
    if mosaic is None:
        return None
    path = os.fspath(mosaic)
    driver = MOSAIC_EXTENSIONS.get(os.path.splitext(path)[1].lower())
    if driver is None:
        raise ParameterError("mosaic", f"{opt('mosaic')} is a .vrt (GDAL VRT) or a .tif "
                             f"(Cloud-Optimized GeoTIFF), not {path!r}")  # fmt: skip
    if plan.grid is None:
        raise ParameterError("mosaic", f"{opt('mosaic')} covers the tiles' DEMs: give a DEM "
                             "output (-o dem/{tile}.tif)")  # fmt: skip
    if os.path.realpath(path) in outputs | ({os.path.realpath(report)} if report else set()):
        raise ParameterError("mosaic", f"{opt('mosaic')} cannot be an output or the report")
    skip = bool(job.skip_existing and os.path.lexists(path))
    if skip and plan.tiles:
        names = ", ".join(t.name for t in plan.tiles[:8])
        raise OutputError(f"{path} already exists but tiles {names} are not written yet: "
                          f"remove it to make the mosaic again after them")  # fmt: skip
    if not skip:
        check_output_path(path, overwrite=job.overwrite)
    return {"path": path, "driver": driver, "skip": skip}


# --- the mosaic --------------------------------------------------------------------------------


def write_mosaic(batch, mosaic: dict) -> None:
    """The mosaic of the batch's tile DEMs (the first DEM output of each tile), when no tile
    failed: ``batch.mosaic`` says what was written, ``batch.mosaic_error`` why not."""
    plan = batch.plan
    failed = batch.named("failed")
    if failed:
        batch.mosaic_error = (f"the mosaic {mosaic['path']} is not written because tiles "
                              f"{', '.join(failed)} failed")  # fmt: skip
        return
    if mosaic["skip"]:
        log.info("the mosaic %s exists: kept (%s)", mosaic["path"], opt("skip_existing"))
        batch.mosaic = {"path": mosaic["path"], "driver": mosaic["driver"], "skipped": True}
        return
    paths = []
    for s in batch.summaries:
        dem = plan.dems.get(s["tile"])
        if dem is None:
            continue
        written = {os.path.abspath(p) for p in s["outputs"]}  # a Dask worker's are absolute
        if (
            s["status"] == "skipped"
            or os.path.abspath(dem) in written
            or (s["tile"] in plan.kept and os.path.exists(dem))
        ):
            paths.append(dem)
    from tinbuild.io.mosaic import write_cog, write_vrt

    t0 = time.perf_counter()
    write = write_vrt if mosaic["driver"] == "VRT" else write_cog
    info = write(mosaic["path"], plan.grid, paths, overwrite=plan.job.overwrite)
    batch.mosaic = {"path": mosaic["path"], "driver": mosaic["driver"], "tiles": len(paths),
                    "width": info["width"], "height": info["height"],
                    "seconds": time.perf_counter() - t0}  # fmt: skip
    log.info("mosaic %s: %d tile DEM(s), %d x %d cells", mosaic["path"], len(paths),
             info["width"], info["height"])  # fmt: skip


# --- the report --------------------------------------------------------------------------------

_TILE_KEYS = ("tile", "index", "core", "status", "error", "buffer", "certified", "reason",
              "points", "points_in_core", "triangles", "seconds", "outputs", "attempts",
              "warnings", "certificate")  # fmt: skip


def _options(job) -> dict:
    """The job's fields that differ from their defaults (the command's options)."""
    out = {}
    for f in dataclasses.fields(job):
        if f.name in ("points", "stdin", "core", "window", "threads"):
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        value = getattr(job, f.name)
        if value != default:
            out[f.name] = value
    return out


def batch_report(batch) -> dict:
    """The batch report (the README lists its keys): per tile what it did, the totals, the
    options."""
    from tinbuild import __version__

    plan = batch.plan
    tiles = [{k: s.get(k) for k in _TILE_KEYS} for s in batch.summaries]
    tiles += [dict(dict.fromkeys(_TILE_KEYS), tile=name, status="empty", outputs=[],
                   reason="outside the inputs' hull: not run") for name in plan.empty]  # fmt: skip
    count = {k: sum(1 for t in tiles if t["status"] == k) for k in ("done", "empty", "failed",
                                                                   "skipped")}  # fmt: skip
    totals = {
        "tiles": plan.total,
        "written": count["done"],
        "empty": count["empty"],
        "failed": count["failed"],
        "skipped": count["skipped"],
        "uncertified": len(batch.uncertified),
        "points": sum(t["points_in_core"] or 0 for t in tiles),
        "points_read": sum(t["points"] or 0 for t in tiles),
        "triangles": sum(t["triangles"] or 0 for t in tiles),
        "seconds": batch.seconds,
        "tile_seconds": sum(t["seconds"] or 0.0 for t in tiles),
    }
    grid = plan.grid
    return {
        "report_version": BATCH_REPORT_VERSION,
        "kind": "batch",
        "tinbuild_version": __version__,
        "options": _options(plan.job) if plan.job is not None else {},
        "batch": dict(plan.options, **batch.settings),
        "extent": list(plan.extent),
        "spacing": plan.spacing,
        "grid": None
        if grid is None
        else {
            "bounds": list(grid.bounds),
            "res": list(grid.res),
            "width": grid.width,
            "height": grid.height,
        },
        "totals": totals,
        "mosaic": batch.mosaic
        if batch.mosaic is not None
        else ({"error": batch.mosaic_error} if batch.mosaic_error else None),  # fmt: skip
        "warnings": list(plan.warnings),
        "tiles": tiles,
    }


def write_batch_report(batch) -> None:
    from tinbuild.report import report_text, write_report

    path = batch.plan.job.report
    report = batch_report(batch)
    if path == "-":
        print(report_text(report), end="")
        return
    write_report(path, report, overwrite=True)  # checked before any work (check_batch)
    log.info("batch report %s", path)


# --- Dask --------------------------------------------------------------------------------------


def _portable(tile):
    """The tile as a worker elsewhere runs it: single-threaded kernels, absolute paths."""
    job = tile.job
    absolute = {"inputs": tuple(os.path.abspath(p) for p in job.inputs),
                "outputs": tuple(os.path.abspath(p) for p in job.outputs),
                "threads": 1}  # fmt: skip
    if job.like is not None:
        absolute["like"] = os.path.abspath(job.like)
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
    that fails (its worker died) gets ``failed(tile, message)``. ``cancel`` stops starting new
    tiles; the running ones finish; then :class:`Cancelled` is raised."""
    distributed = _distributed()
    client, own = _client(distributed, scheduler)
    token = secrets.token_hex(6)
    event = distributed.Event(f"tinbuild-cancel-{token}", client=client)
    pending: dict = {}
    stopped = False
    try:
        for t in tiles:
            future = client.submit(_on_worker, fn, _portable(t), event.name, pure=False,
                                   key=f"tinbuild-tile-{token}-{t.index}")  # fmt: skip
            pending[future] = t
        completed = distributed.as_completed(list(pending), loop=client.loop)
        while pending:
            ready = completed.next_batch(block=False)
            if not ready:
                time.sleep(0.1)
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
                stopped = True
                event.set()
    finally:
        if pending:
            client.cancel(list(pending))
        if own:
            client.close()
    if stopped:
        raise Cancelled("cancelled")
