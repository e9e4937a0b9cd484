"""What a batch did, and the files it writes after its tiles: :class:`Batch` (its summary
line, per tile the summaries of :func:`tinbuild.collection.tile.run_tile`), the mosaic of the
tile DEMs (:mod:`tinbuild.io.write.mosaic` writes it) and the batch report.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import time
from dataclasses import dataclass, field
from typing import Any

from tinbuild.collection.plan import TilePlan
from tinbuild.errors import OutputError, ParameterError, opt

__all__ = [
    "Batch",
    "batch_report",
    "check_batch",
    "report_tile",
    "say_totals",
    "write_batch_report",
    "write_mosaic",
]

log = logging.getLogger("tinbuild")

#: tinbuild._jit.NOTICE ("compiling tinbuild's kernels once"; not imported: it imports numba).
_NOTICE = 25

#: Bumped when a key of the batch report changes meaning or disappears.
BATCH_REPORT_VERSION = 2

MOSAIC_EXTENSIONS = {".vrt": "VRT", ".tif": "COG", ".tiff": "COG"}


@dataclass
class Batch:
    """What :func:`~tinbuild.collection.run.run_tiles` did: one summary per tile (see
    :func:`~tinbuild.collection.tile.run_tile`), by index."""

    plan: TilePlan
    summaries: list = field(default_factory=list)
    seconds: float = 0.0
    settings: dict = field(default_factory=dict)  # jobs, scheduler, mosaic
    mosaic: dict | None = None  # what the mosaic is (path, driver, tiles, ...), once written
    mosaic_error: str | None = None  # why the mosaic was not written
    preview: dict | None = None  # the quick-look of the whole collection, once written
    preview_error: str | None = None  # why it was not written
    store: dict | None = None  # the pre-pass: points, cells, cell_size, blocks, bytes, seconds
    pieces: dict = field(default_factory=dict)  # the values of the whole collection, by piece
    first_pass: list = field(default_factory=list)  # the summaries of the pieces' first pass
    flatten: Any = None  # with flatten: the batch's water bodies (tinbuild.flatten.Flattening)
    committed: int | None = None  # a stopped batch: the tiles whose outputs are on disk

    def named(self, status: str) -> list:
        return [s["tile"] for s in self.summaries if s["status"] == status]

    @property
    def uncertified(self) -> list:
        return [s["tile"] for s in self.summaries
                if s["status"] in ("done", "empty") and not s["certified"]]  # fmt: skip

    @property
    def volume(self) -> dict | None:
        """With ``base``: the volumes of the whole collection, each the correctly rounded sum
        of every tile's owned triangles (their exact parts joined: the one run's bits), and per
        ``volume_areas`` polygon; ``complete`` is False when a tile failed (its part is
        missing). None without ``base``."""
        from tinbuild.volume import VolumeRow, joined

        job = self.plan.job
        if job is None or job.base is None:
            return None
        parts = [s["volume"] for s in self.summaries if s.get("volume") is not None]
        total = VolumeRow.of_parts(joined(*(p["total"] for p in parts)))
        n_areas = max((len(p["areas"] or ()) for p in parts), default=0)
        areas = [VolumeRow.of_parts(joined(*(p["areas"][k] for p in parts)))
                 for k in range(n_areas)]  # fmt: skip
        base = {"level": job.base} if isinstance(job.base, float) else {"raster": job.base}
        unit = next((p["unit"] for p in parts if p.get("unit")), None)
        return {"base": base, **total.as_dict(), "unit": unit, "areas_file": job.volume_areas,
                "areas": [a.as_dict() for a in areas] if job.volume_areas else None,
                "complete": not self.named("failed"), "tiles": len(parts)}  # fmt: skip

    def volume_line(self) -> str | None:
        """``volume against the level 7 (all tiles): cut ..., fill ...`` (None without base)."""
        v = self.volume
        if v is None:
            return None
        from tinbuild.volume import VolumeRow, summary

        what = f"level {v['base']['level']:.12g}" if "level" in v["base"] else \
            f"raster {v['base']['raster']}"  # fmt: skip
        row = VolumeRow(v["cut"], v["fill"], v["area"])
        of = "all tiles" if v["complete"] else "the tiles written: failed tiles are missing"
        return f"volume against the {what} ({of}): {summary(row, v['unit'])}"

    @property
    def simplify(self) -> dict | None:
        """With ``z_tolerance``: the one run's ``simplify`` figures over every tile's core
        (points in, kept, the largest and the RMS error of the points; ``complete`` False when
        a tile failed or was skipped: its part is not counted)."""
        job = self.plan.job
        if job is None or job.z_tolerance is None:
            return None
        from tinbuild.blocks import BLOCK_CELLS

        parts = [s["simplify"] for s in self.summaries if s.get("simplify")]
        n = sum(p["points_in"] for p in parts)
        kept = sum(p["points_kept"] for p in parts)
        sq = math.fsum(p["sum_squares"] for p in parts)
        return {"points_in": n, "points_kept": kept, "kept_fraction": kept / n if n else 0.0,
                "max_error": max((p["max_error"] for p in parts), default=0.0),
                "rms_error": math.sqrt(sq / n) if n else 0.0, "z_tolerance": job.z_tolerance,
                "max_points": None, "layout": "blocks", "block_cells": BLOCK_CELLS,
                "complete": not self.plan.skipped
                and not any(s["status"] == "failed" for s in self.summaries)}  # fmt: skip

    @property
    def certified(self) -> int:
        """Tiles proven equal to the one run: those run and certified, and those outside the
        collection's hull (empty without a run)."""
        run = sum(1 for s in self.summaries if s["status"] in ("done", "empty") and s["certified"])
        return run + len(self.plan.empty)

    @property
    def warnings(self) -> list:
        """``(tile, message)`` of the tiles' own warnings (their inputs' are the batch's)."""
        return [(s["tile"], w) for s in self.summaries for w in s.get("warnings", ())]

    def line(self) -> str:
        """The one-line summary of the batch."""
        done, failed = self.named("done"), self.named("failed")
        stopped = [s["tile"] for s in self.summaries if s["error"] == "cancelled"]
        failed = [t for t in failed if t not in stopped]
        empty = len(self.named("empty")) + len(self.plan.empty)
        unc = self.uncertified
        skipped = len(self.named("skipped"))
        text = f"tiles: {len(done)} of {self.plan.total} written, {empty} empty (nothing written)"
        text += f", {skipped} skipped (outputs exist)" if skipped else ""
        text += f", {len(failed)} failed" + (f" ({_listing(failed)})" if failed else "")
        text += f", {len(stopped)} stopped" if stopped else ""
        text += f"; {self.certified} of {self.plan.total - skipped} certified"
        text += f" ({len(unc)} not: {_listing(unc)})" if unc else ""
        warned = self.warnings
        if warned:
            tiles = len({t for t, _ in warned})
            text += f"; {len(warned)} warning(s) in {tiles} tile(s) (-v lists them)"
        return text + f"; {self.seconds:.1f} s"


def _listing(names, most=8) -> str:
    more = len(names) - most
    return ", ".join(names[:most]) + (f" and {more} more" if more > 0 else "")


def report_tile(s: dict, done: int, total: int, said: set) -> None:
    """A finished tile in the log: its records (its warnings at info level: counted in the
    summary line, listed with -v; the compile notice of each worker once a batch), a progress
    line, its failure or lack of certificate."""
    for level, message in s["log"]:
        if level >= logging.WARNING:
            log.info("tile %s: warning: %s", s["tile"], message)
            continue
        if level == _NOTICE:
            if message in said:
                continue
            said.add(message)
        log.log(level, "tile %s: %s", s["tile"], message)
    what = {"done": f"{len(s['outputs'])} file(s)", "empty": "empty, nothing written",
            "failed": "failed"}[s["status"]]  # fmt: skip
    cert = ""
    if s["buffer"] is not None:
        cert = f", buffer {s['buffer']:g}, {s['attempts']} attempt(s), {s['cells']} cells" + (
            ", certified" if s["certified"] else ", NOT certified")  # fmt: skip
    log.info("tile %d/%d %s: %s%s (%.2f s)", done, total, s["tile"], what, cert, s["seconds"])
    if s["status"] == "failed":
        log.error("tile %s failed: %s", s["tile"], s["error"])
    elif not s["certified"]:
        log.warning("tile %s is not certified with a buffer of %g (%s): its core may differ "
                    "from one run over the whole collection", s["tile"], s["buffer"] or 0,
                    s["reason"] or "no certificate")  # fmt: skip


def say_totals(batch: Batch, names=None) -> None:
    """What the batch says once for all its tiles: the duplicates merged in their cores."""
    from tinbuild.errors import render

    job = batch.plan.job
    simplified = batch.simplify
    if simplified is not None and simplified["points_in"]:
        log.info("simplified: %d of %d points kept (%.3g%%), max error %.6g, RMS %.6g (all "
                 "tiles)", simplified["points_kept"], simplified["points_in"],
                 100.0 * simplified["kept_fraction"], simplified["max_error"],
                 simplified["rms_error"])  # fmt: skip
    merged = sum(s.get("duplicates", 0) for s in batch.summaries)
    if merged and job is not None:
        tol = f", {opt('tolerance')} {job.tolerance:g}" if job.tolerance else ""
        log.warning("%s", render(f"merged {merged} duplicate point(s) ({opt('duplicates')} "
                                 f"{job.duplicates}{tol})", names))  # fmt: skip


# --- before any work ---------------------------------------------------------------------------


def check_batch(plan, mosaic) -> dict | None:
    """The batch's own files, checked before any work: the mosaic (``.vrt`` or ``.tif``, a
    DEM to cover, not there without ``overwrite``; with ``skip_existing`` an existing mosaic
    is kept when every tile is skipped) and the report (not an output). Returns the mosaic's
    plan: ``path, driver, skip``, or None."""
    from tinbuild.io.write.atomic import check_output_path

    job = plan.job
    outputs = {os.path.realpath(p) for t in (*plan.tiles, *plan.skipped) for p in t.job.outputs}
    report = job.report if job is not None else None
    if report is not None and report != "-":
        if os.path.realpath(report) in outputs:
            raise ParameterError("report", "the report cannot be an output")
        check_output_path(report, overwrite=job.overwrite or job.skip_existing)
    _check_preview(plan, outputs | ({os.path.realpath(report)} if report else set()))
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


def _check_preview(plan, taken: set) -> None:
    """The batch's ``preview`` (one quick-look of the whole collection): a .png of a DEM
    output, not one of the batch's files, not there without ``overwrite``."""
    from tinbuild.io.write.atomic import check_output_path
    from tinbuild.outputs import PreviewOutput

    job = plan.job
    if job is None or job.preview is None:
        return
    if plan.grid is None:
        raise ParameterError("preview", f"{opt('preview')} draws a DEM; add a raster output "
                             f"({opt('outputs')} dem/{{tile}}.tif)")  # fmt: skip
    if os.path.splitext(job.preview)[1].lower() != ".png":
        raise ParameterError("preview", f"{job.preview!r}: the quick-look is a .png file")
    if os.path.realpath(job.preview) in taken:
        raise ParameterError("preview", f"{opt('preview')} cannot be an output or the report")
    PreviewOutput(job.preview, job, None).check()  # matplotlib is there
    if not (job.skip_existing and os.path.lexists(job.preview) and not plan.tiles):
        check_output_path(job.preview, overwrite=job.overwrite)


def write_batch_preview(batch) -> None:
    """The quick-look PNG of the whole collection (the tile DEMs read through a VRT), when no
    tile failed: ``batch.preview``, or ``batch.preview_error`` why not."""
    from tinbuild.io.write.mosaic import write_preview_of

    plan, path = batch.plan, batch.plan.job.preview
    failed = batch.named("failed")
    if failed:
        batch.preview_error = (f"the quick-look {path} is not written because tiles "
                               f"{', '.join(failed)} failed")  # fmt: skip
        return
    if plan.job.skip_existing and os.path.lexists(path) and not batch.named("done"):
        batch.preview = {"path": path, "skipped": True}
        return
    info = write_preview_of(path, plan.grid, _mosaic_paths(batch), overwrite=True)
    batch.preview = info
    log.info("quick-look %s of the collection: %d x %d pixels", path, info["width"],
             info["height"])  # fmt: skip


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
    paths = _mosaic_paths(batch)
    from tinbuild.io.write.mosaic import write_cog, write_vrt

    t0 = time.perf_counter()
    write = write_vrt if mosaic["driver"] == "VRT" else write_cog
    info = write(mosaic["path"], plan.grid, paths, overwrite=plan.job.overwrite)
    batch.mosaic = {"path": mosaic["path"], "driver": mosaic["driver"], "tiles": len(paths),
                    "width": info["width"], "height": info["height"],
                    "seconds": time.perf_counter() - t0}  # fmt: skip
    log.info("mosaic %s: %d tile DEM(s), %d x %d cells", mosaic["path"], len(paths),
             info["width"], info["height"])  # fmt: skip


def _mosaic_paths(batch) -> list:
    """The tile DEMs of the mosaic: the first DEM output of each tile that wrote it (or has it,
    skipped)."""
    plan, paths = batch.plan, []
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
    return paths


# --- the report --------------------------------------------------------------------------------

_TILE_KEYS = ("tile", "index", "core", "status", "error", "buffer", "certified", "reason",
              "points", "points_in_core", "cells", "fetched", "duplicates", "triangles",
              "seconds", "outputs", "attempts", "warnings", "certificate",
              "simplify")  # fmt: skip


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
                   certified=True, reason="outside the collection's hull: not run")
              for name in plan.empty]  # fmt: skip
    count = {k: sum(1 for t in tiles if t["status"] == k) for k in ("done", "empty", "failed",
                                                                   "skipped")}  # fmt: skip
    totals = {
        "tiles": plan.total,
        "written": count["done"],
        "empty": count["empty"],
        "failed": count["failed"],
        "skipped": count["skipped"],
        "certified": batch.certified,
        "uncertified": len(batch.uncertified),
        "attempts": sum(t["attempts"] or 0 for t in tiles),
        "duplicates": sum(t["duplicates"] or 0 for t in tiles),
        "warnings": len(batch.warnings),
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
        "volume": batch.volume,
        "simplify": batch.simplify,
        "store": batch.store,
        "pieces": dict(batch.pieces),
        "flatten": _flatten_report(batch),
        "first_pass": {
            "tiles": len(batch.first_pass),
            "attempts": sum(s["attempts"] for s in batch.first_pass),
            "seconds": sum(s["seconds"] for s in batch.first_pass),
        },  # fmt: skip
        "preview": batch.preview
        if batch.preview is not None
        else ({"error": batch.preview_error} if batch.preview_error else None),  # fmt: skip
        "warnings": list(plan.warnings),
        "tiles": tiles,
    }


def _flatten_report(batch):
    """The one run's ``flatten`` section: the batch's water bodies, their points dropped and
    triangles made flat summed over the tiles' cores."""
    if batch.flatten is None:
        return None
    import copy

    found = copy.deepcopy(batch.flatten)
    bodies = [b for b in found.bodies if b.area is not None]
    for b in bodies:
        b.points_dropped = b.triangles = 0
    for s in batch.summaries:
        for b, (dropped, flat) in zip(bodies, s.get("flatten") or (), strict=True):
            b.points_dropped += dropped
            b.triangles += flat
    return found.as_dict()


def write_batch_report(batch) -> None:
    from tinbuild.report import report_text, write_report

    path = batch.plan.job.report
    report = batch_report(batch)
    if path == "-":
        print(report_text(report), end="")
        return
    write_report(path, report, overwrite=True)  # checked before any work (check_batch)
    log.info("batch report %s", path)
