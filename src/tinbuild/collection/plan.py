"""The plan of a batch: one :class:`~tinbuild.Job` per tile, every one checked before any work.

:func:`plan_tiles` cuts a collection of inputs into tiles -- ``tile_size`` S: S x S cores aligned
at multiples of S over the union of the inputs' extents; ``each``: one tile per input file, its
core the file's extent -- and gives each tile its Job (the outputs' patterns filled in, the
``core`` set, the collection's DEM grid fixed). A :class:`Tile` is picklable: any executor (a
process pool, a Dask cluster) can run it (:func:`tinbuild.collection.tile.run_tile`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
from dataclasses import dataclass, field
from typing import Any

from tinbuild import formats
from tinbuild.collection.index import CellGrid
from tinbuild.errors import DegenerateInputError, InputError, OutputError, ParameterError, opt
from tinbuild.job import Job, real_input_paths

__all__ = ["Tile", "TilePlan", "existing_outputs", "input_extents", "plan_tiles"]

#: The first buffer of ``buffer="auto"``, in typical point spacings of the collection.
AUTO_SPACINGS = 8.0

#: Job fields that a tile cannot honour (yet), or that the tiles set themselves.
_REFUSED = {
    "core": "the tiles set their own core",
    "window": "the tiles set their own window",
    "points": "tiles read input files",
    "max_points": "it is a budget over the whole collection (one greedy order that no tile can "
    "take alone): give --z-tolerance, or run in one piece",
}


@dataclass(frozen=True)
class Tile:
    """One tile of a batch: its Job and what certifying it needs (picklable)."""

    job: Job  # outputs filled in, core set, the collection's DEM grid
    name: str  # {tile} ("x_y") or, with each, the input's stem
    index: int
    core: tuple  # (xmin, ymin, xmax, ymax), half-open
    buffer: float | str  # "auto" or a fixed buffer in map units: the first window's
    spacing: float  # the collection's typical point spacing
    log_level: int = logging.WARNING  # what the tile's log keeps
    names: Any = None  # names(param) for messages (a module-level function: picklable)
    store: Any = None  # tinbuild.collection.index.Store: the batch's points and index
    task: str = "write"  # or "pieces": certify, give what the global pieces need, write nothing
    pieces: tuple = ()  # with task "pieces": the names of the pieces (tinbuild.collection.pieces)
    line_z: str | None = None  # the lines' surface z (and value) from the batch: an .npz
    # (pieces.LineSurface)
    water: str | None = None  # with flatten: the batch's water bodies (pieces.prepare_water)


@dataclass
class TilePlan:
    """What :func:`plan_tiles` made: the tiles to run, and those known empty without a look."""

    tiles: list
    extent: tuple
    spacing: float
    empty: list = field(default_factory=list)  # names of tiles outside the inputs' hull
    grid_bounds: tuple | None = None  # the collection's DEM grid (res and these bounds)
    warnings: list = field(default_factory=list)
    skipped: list = field(default_factory=list)  # Tiles whose outputs exist (skip_existing)
    grid: Any = None  # the collection's DEM grid (a GridSpec), None without a DEM output
    job: Any = None  # the batch's Job (its report is the batch report)
    options: dict = field(default_factory=dict)  # tile_size, each, buffer
    dems: dict = field(default_factory=dict)  # tile name -> its first DEM output (the mosaic's)
    kept: set = field(default_factory=set)  # tiles run again for their non-DEM outputs only
    cells: Any = None  # the index grid (tinbuild.collection.index.CellGrid)
    points: int = 0  # points in the inputs (LAS/LAZ: their headers' counts)
    sources: list = field(default_factory=list)  # with to_crs: each input's CRS (else None)
    cover: tuple | None = None  # with tile_size: the union of the cores (every point is in it)

    @property
    def total(self) -> int:
        return len(self.tiles) + len(self.empty) + len(self.skipped)


# --- planning ----------------------------------------------------------------------------------


def _number(value) -> str:
    """A coordinate for a file name: an integer where it is whole, else up to 6 decimals."""
    value = float(value)
    return str(int(value)) if value.is_integer() else f"{value:.6f}".rstrip("0").rstrip(".")


def _stem(path: str) -> str:
    base = os.path.basename(path)
    stem = os.path.splitext(base)[0]
    return stem[: -len(".copc")] if stem.lower().endswith(".copc") else stem


def input_extents(job: Job) -> list:
    """``(path, (xmin, ymin, xmax, ymax), points, src)`` of each input: LAS/LAZ from the
    header, the others read once (one at a time); with ``to_crs``, the extent in that CRS (its
    boundary reprojected, :func:`_reprojected_box`) and ``src`` the input's own CRS (the
    points are reprojected from it as they are read), else ``src`` None."""
    from tinbuild.io.read.lidar import las_extent, las_info
    from tinbuild.io.read.readers import read_input
    from tinbuild.pipeline import kernels_for_reading

    out, metas = [], []
    for path in job.inputs:
        if formats.input_format_of(path, job.input_format) == "las":
            x0, y0, x1, y1, n = las_extent(path)
            if job.to_crs is not None:
                metas.append(las_info(path))
        else:
            raster = formats.input_format_of(path, job.input_format) == "raster"
            with kernels_for_reading(job, [path]):
                fp = read_input(path, input_format=job.input_format, x=job.x, y=job.y, z=job.z,
                                skip_bad_rows=job.skip_bad_rows, layer=job.layer,
                                band=job.band if raster else None)  # fmt: skip
            xy = fp.xyz[:, :2]
            if len(xy) == 0:
                raise InputError(f"{path}: no point to tile")
            (x0, y0), (x1, y1), n = xy.min(axis=0), xy.max(axis=0), len(xy)
            metas.append(fp)
        out.append((path, (float(x0), float(y0), float(x1), float(y1)), int(n), None))
    if job.to_crs is None:
        return out
    from tinbuild.crs import crs_equal
    from tinbuild.io.read.readers import source_crss

    src, target = source_crss(list(job.inputs), metas, crs=job.crs, to_crs=job.to_crs)
    return [(path, box if crs_equal(c, target) else _reprojected_box(box, c, target), n, c)
            for (path, box, n, _), c in zip(out, src, strict=True)]  # fmt: skip


def _reprojected_box(box, src, dst) -> tuple:
    """The box of ``box``'s image from ``src`` to ``dst``: its boundary reprojected at 256
    points a side, grown by a thousandth of its size (the image's extremes between them)."""
    import numpy as np

    from tinbuild.crs import reproject_xy

    x0, y0, x1, y1 = box
    t = np.linspace(0.0, 1.0, 257)
    xs = np.concatenate([x0 + t * (x1 - x0), np.full(257, x1), x1 - t * (x1 - x0),
                         np.full(257, x0)])  # fmt: skip
    ys = np.concatenate([np.full(257, y0), y0 + t * (y1 - y0), np.full(257, y1),
                         y1 - t * (y1 - y0)])  # fmt: skip
    xy = reproject_xy(np.column_stack([xs, ys]), src, dst)
    (a, b), (c, d) = xy.min(axis=0), xy.max(axis=0)
    pad = 1e-3 * max(c - a, d - b, 1e-9 * max(abs(a), abs(b), abs(c), abs(d), 1.0))
    return (float(a - pad), float(b - pad), float(c + pad), float(d + pad))


def _check_job(job: Job, tile_size, each: bool, buffer) -> None:
    """The options a batch cannot take, and its own: one tiled mode, a sane buffer."""
    if job.band is not None and not any(
        formats.input_format_of(p, job.input_format) == "raster" for p in job.inputs if p != "-"
    ):
        raise ParameterError("band", f"{opt('band')} selects a band of raster inputs, but no "
                             "input is a raster")  # fmt: skip
    if (tile_size is None) == (not each):
        raise ParameterError("tile_size", f"give {opt('tile_size')} or {opt('each')}, not both")
    if tile_size is not None and not (math.isfinite(tile_size) and tile_size > 0):
        raise ParameterError("tile_size", f"{opt('tile_size')} must be a positive number")
    if buffer != "auto" and not (isinstance(buffer, (int, float)) and math.isfinite(buffer)
                                 and buffer >= 0):  # fmt: skip
        raise ParameterError(
            "buffer", f"{opt('buffer')} is a distance >= 0 or auto, not {buffer!r}"
        )
    for name, why in _REFUSED.items():
        value = getattr(job, name)
        given = len(value) > 0 if isinstance(value, (tuple, list, str)) else value is not None
        if given:
            raise ParameterError(name, f"{opt(name)} does not work with tiles yet: {why}")
    if job.base is not None and job.skip_existing:
        raise ParameterError("skip_existing", f"{opt('skip_existing')} cannot be combined with "
                             f"{opt('base')} in tiles: the volume is the sum over every tile, "
                             "and a skipped tile's is not computed again")  # fmt: skip
    if not job.inputs:
        raise ParameterError("inputs", "tiles read input files: give inputs")
    if "-" in job.inputs:
        raise ParameterError("inputs", "standard input (-) cannot be cut into tiles: give files")


def _check_simplify(job: Job) -> None:
    """``z_tolerance`` in tiles: the blocked simplification (:mod:`tinbuild.blocks`) of north-up
    raster inputs on one lattice, without lines, water or a clustering tolerance (each would
    move or join points across the blocks)."""
    if job.z_tolerance is None:
        return
    zt = opt("z_tolerance")
    if any(formats.input_format_of(p, job.input_format) != "raster" for p in job.inputs):
        raise ParameterError("z_tolerance", f"{zt} works in tiles with raster inputs only: "
                             "scattered points have no lattice to cut into blocks that a tile "
                             "simplifies alone (run them in one piece)")  # fmt: skip
    for name in ("breaklines", "soft_breaklines", "clip", "flatten", "to_crs"):
        value = getattr(job, name)
        if value not in (None, (), []):
            raise ParameterError(name, f"{opt(name)} does not work with {zt} in tiles yet: "
                                 "the simplification's blocks would not be closed by their lines "
                                 "alone")  # fmt: skip
    if job.concavity is not None:
        raise ParameterError("concavity", f"{opt('concavity')} does not work with {zt} in tiles "
                             "yet: its peel reaches the core from the collection's hull, through "
                             "blocks a tile does not simplify (--max-edge does)")  # fmt: skip
    if job.tolerance:
        raise ParameterError("tolerance", f"{opt('tolerance')} does not work with {zt} in tiles: "
                             "the clustering moves points off the raster's lattice")  # fmt: skip
    from tinbuild.io.read.raster_in import raster_lattice

    first = None
    for path in job.inputs:
        got = raster_lattice(path)
        if got is None:
            raise InputError(f"{path}: {zt} in tiles needs north-up rasters (this one is "
                             "rotated)")  # fmt: skip
        first = first or got
        x0, y0, dx, dy = first
        u, v = (got[0] - x0) / dx, (got[1] - y0) / dy
        if (abs(got[2] - dx) > 1e-9 * dx or abs(got[3] - dy) > 1e-9 * dy
                or abs(u - round(u)) > 1e-6 or abs(v - round(v)) > 1e-6):  # fmt: skip
            raise InputError(f"{path}: {zt} in tiles needs every raster on the first one's "
                             f"lattice (cells of {dx:g} x {dy:g}, aligned)")  # fmt: skip


def _check_blocks_closed(job: Job) -> None:
    """``z_tolerance`` in tiles: every cell of the block lines and of the border of the
    collection's extent holds data (so every block is closed, :func:`tinbuild.blocks.
    open_blocks`, as the tiles check again), else an error before any work."""
    import numpy as np

    from tinbuild.blocks import open_blocks
    from tinbuild.io.read.readers import read_input
    from tinbuild.pipeline import kernels_for_reading, raster_blocks

    lat = raster_blocks(job)
    b = lat.size
    keys, lo, hi = [], None, None
    for path in job.inputs:
        with kernels_for_reading(job, [path]):
            fp = read_input(path, input_format=job.input_format, band=job.band)
        i, j = lat.indices(fp.xyz[:, :2])
        lo = (i.min(), j.min()) if lo is None else (min(lo[0], i.min()), min(lo[1], j.min()))
        hi = (i.max(), j.max()) if hi is None else (max(hi[0], i.max()), max(hi[1], j.max()))
        on = (i % b == 0) | (j % b == 0)
        keys.append(np.column_stack([i[on], j[on]]))
        keys.append(np.column_stack([i, j])[_border(i, j)])
    ij = np.unique(np.concatenate(keys), axis=0)
    (i0, j0), (i1, j1) = lo, hi
    rng = ((i0 // b) * b, (j0 // b) * b, (i1 // b + 1) * b, (j1 // b + 1) * b)
    bad = open_blocks(ij[:, 0], ij[:, 1], lat, rng, ((i0, i1), (j0, j1)))
    if bad is not None:
        raise InputError(f"{opt('z_tolerance')} in tiles: the block of cells {bad} has nodata "
                         "on its lines, so a tiled TIN could differ from one run there: run the "
                         "raster in one piece (or fill its nodata)")  # fmt: skip


def _border(i, j):
    """The points on the border rows and columns of their own box (the collection's border is
    made of some of them)."""
    return (i == i.min()) | (i == i.max()) | (j == j.min()) | (j == j.max())


def check_lines_inside(job: Job, store, names=None) -> None:
    """(Breaklines and clip rings in tiles: a tile computes the crossing points among every
    line, :func:`tinbuild.breaklines.arrangement`, the same in every tile, takes the surface z
    of the vertices that need it from the batch, :class:`tinbuild.collection.pieces.LineSurface`,
    and certifies the pieces near its core, :mod:`tinbuild.collection.tile`; with ``value``
    the value surface at every point the lines add; with ``tolerance`` the points and line
    pieces within the tolerance of its own, as chains: :func:`tinbuild.collection.tile._close`.)

    Every vertex of the lines that keep their own z lies in the collection's convex hull
    (exact; in the points' CRS, read as a run reads them): a run keeps such lines whole, and
    beyond the points' hull they extend its TIN where the tiles' cover and certificates do not
    reach. (Lines that take the points' surface z, and the clip rings, are cut at the hull
    as the one run cuts them: :meth:`tinbuild.collection.pieces.LineSurface.prepare`.)"""
    if not (job.breaklines or job.soft_breaklines) or not store.hull:
        return
    import numpy as np

    from tinbuild.breaklines import in_hull, line_jobs
    from tinbuild.crs import parse_crs
    from tinbuild.pipeline import lines_of

    sets, _ = lines_of(job, store.crs, parse_crs(job.crs) if job.crs is not None else None,
                       names)  # fmt: skip
    jobs = line_jobs(sets, job.breakline_z)
    for si, s in enumerate(sets):
        own = [line[:, :2] for line, _, surface, k in jobs if k == si and not surface]
        if not own:
            continue
        out = ~in_hull(store.hull, np.vstack(own))
        if out.any():
            what = opt("breaklines" if s.kind == "hard" else "soft_breaklines") + " " + s.path
            raise InputError(f"{what}: {int(out.sum())} vertex(es) of lines with z lie beyond "
                             "the points' convex hull, where they would extend the TIN: with "
                             "tiles such lines must lie inside it (lines without z, and "
                             f"{opt('breakline_z')} surface, are cut at the hull)")  # fmt: skip


def _dem_grid(job: Job, extent):
    """``(bounds, tap, grid)`` the tiles' DEMs share: the collection's grid, fixed once (grid
    None without a DEM output)."""
    if not _dem_outputs(job):
        return job.bounds, job.tap, None
    if job.res is None and job.like is None:
        raise ParameterError("res", f"tiled DEMs need {opt('res')} (or {opt('like')}): every "
                             "tile must be a window of one grid")  # fmt: skip
    from tinbuild.grid import GridSpec

    if job.like is not None:
        from tinbuild.io.write.raster_out import grid_from_raster

        return job.bounds, job.tap, GridSpec.from_options(like=grid_from_raster(job.like))
    bounds, tap = job.bounds, job.tap
    if bounds is None:
        x0, y0, x1, y1 = extent
        g = GridSpec.from_options(points_xy=[[x0, y0], [x1, y1]], res=job.res, tap=tap)
        bounds, tap = g.bounds, False
    # the grid as every tile computes it from these options
    return bounds, tap, GridSpec.from_options(bounds=bounds, res=job.res, tap=tap)


#: The most tiles a batch cuts (a 1 cm tile size over 10 km would be 10^12).
MAX_TILES = 1_000_000


def _cores(extents, tile_size, each: bool) -> list:
    """``(core, fields, name)`` of every tile: fields for the output patterns."""
    if each:
        xs = sorted({e[1][0] for e in extents})
        ys = sorted({e[1][3] for e in extents}, reverse=True)
        out = []
        for path, (x0, y0, x1, y1), *_ in extents:
            if not (x0 < x1 and y0 < y1):
                raise InputError(f"{path}: its points have no area (extent {x0:g} {y0:g} "
                                 f"{x1:g} {y1:g}): it cannot be a tile")  # fmt: skip
            fields_ = {"x": _number(x0), "y": _number(y0), "col": xs.index(x0),
                       "row": ys.index(y1), "stem": _stem(path)}  # fmt: skip
            out.append(((x0, y0, x1, y1), fields_, fields_["stem"]))
        return out
    S = float(tile_size)
    ex0, ey0, ex1, ey1 = _union(extents)
    count = ((ex1 - ex0) / S + 1) * ((ey1 - ey0) / S + 1)  # (about: a float, may be inf)
    if not count <= MAX_TILES:  # (a tile size in the wrong unit: planning would never end)
        raise ParameterError("tile_size", f"{opt('tile_size')} {S:g} cuts the inputs' extent "
                             f"({ex1 - ex0:g} x {ey1 - ey0:g}) into about {count:.3g} tiles; "
                             f"at most {MAX_TILES:,}")  # fmt: skip
    i0, i1 = math.floor(ex0 / S), math.floor(ex1 / S)
    j0, j1 = math.floor(ey0 / S), math.floor(ey1 / S)
    out = []
    for j in range(j1, j0 - 1, -1):
        for i in range(i0, i1 + 1):
            core = (i * S, j * S, (i + 1) * S, (j + 1) * S)
            fields_ = {"x": _number(core[0]), "y": _number(core[1]), "col": i - i0,
                       "row": j1 - j}  # fmt: skip
            out.append((core, fields_, f"{fields_['x']}_{fields_['y']}"))
    return out


def cover_of(extent, tile_size) -> tuple:
    """The union of the S x S cores over ``extent``."""
    S = float(tile_size)
    return (math.floor(extent[0] / S) * S, math.floor(extent[1] / S) * S,
            (math.floor(extent[2] / S) + 1) * S, (math.floor(extent[3] / S) + 1) * S)  # fmt: skip


def _union(extents) -> tuple:
    boxes = [e[1] for e in extents]
    return (min(b[0] for b in boxes), min(b[1] for b in boxes),
            max(b[2] for b in boxes), max(b[3] for b in boxes))  # fmt: skip


def _outputs(job: Job, fields_: dict, each: bool) -> tuple:
    names = {"tile": f"{fields_['x']}_{fields_['y']}", **fields_}
    out = []
    for pattern in job.outputs:
        try:
            out.append(pattern.format_map(names))
        except (KeyError, IndexError, ValueError) as exc:
            known = "{tile} {x} {y} {col} {row}" + (" {stem}" if each else "")
            raise ParameterError("outputs", f"{pattern!r}: {exc} is not a tile field; use "
                                 f"{known}") from None  # fmt: skip
    return tuple(out)


def _outside_hull(extents, core, spacing) -> bool:
    """The core is outside the convex hull of the inputs' bounding boxes: no triangle of the
    collection can reach it."""
    import shapely

    from tinbuild.ownership import grow

    corners = [(x, y) for _, (x0, y0, x1, y1), *_ in extents for x in (x0, x1) for y in (y0, y1)]
    hull = shapely.MultiPoint(corners).convex_hull
    return not hull.intersects(shapely.box(*grow(core, 1e-6 * spacing)))


def _batch_kernels(job: Job) -> Job:
    """The batch's kernels compiled for every tile when the whole batch holds more points than
    plain Python pays for (:data:`tinbuild._jit.PYTHON_POINTS`): numba is loaded once per
    process and every tile then costs milliseconds, where each small tile run as Python would
    cost a tenth of a second (100 files of 155 points: 18 s as Python)."""
    from tinbuild._jit import PYTHON_POINTS

    if job.kernels != "auto" or job.points is not None:
        return job
    if formats.points_upper_bound(job.inputs, job.input_format) <= PYTHON_POINTS:
        return job
    return job.replace(kernels="numba")


def kernels_of(job: Job):
    """The kernels of the batch's own work (its store, index and certificates) as its tiles run
    theirs: the job's choice, or as plain Python when the whole batch is small and numba is not
    loaded (:func:`tinbuild._jit.python_for`)."""
    from tinbuild._jit import python_for, python_kernels

    if job.kernels != "auto":
        return python_kernels(job.kernels == "python", chosen=True)
    bound = formats.points_upper_bound(job.inputs, job.input_format)
    return python_kernels(python_for(points=bound))


def plan_tiles(job: Job, *, tile_size=None, each=False, buffer="auto",
               log_level=logging.WARNING) -> TilePlan:  # fmt: skip
    """The tiles of ``job`` (its outputs are patterns: ``{tile}``, ``{x}``, ``{y}``, ``{col}``,
    ``{row}``, with ``each`` ``{stem}``); every tile's Job is validated here, before any work.

    Raises :class:`ParameterError` for what a batch cannot do (breaklines, clip, standard
    input, a DEM without res, two tiles writing one file), and the errors of
    :meth:`Job.validate`.
    """
    from tinbuild.grid import core_window

    _check_job(job, tile_size, each, buffer)
    _check_simplify(job)
    job = _batch_kernels(job)
    extents = input_extents(job)
    if job.z_tolerance is not None:
        _check_blocks_closed(job)
    extent = _union(extents)
    area = (extent[2] - extent[0]) * (extent[3] - extent[1])
    n = sum(e[2] for e in extents)
    if not (area > 0 and n >= 3):
        raise DegenerateInputError(f"the inputs cover no area ({n} points): nothing to tile")
    spacing = math.sqrt(area / n)
    bounds, tap, grid = _dem_grid(job, extent)
    plan = TilePlan(tiles=[], extent=extent, spacing=spacing, grid_bounds=bounds, grid=grid,
                    job=job, options={"tile_size": tile_size, "each": bool(each),
                                      "buffer": buffer},
                    cells=CellGrid.of(extent, n), points=n,
                    sources=[e[3] for e in extents],
                    cover=None if each else cover_of(extent, tile_size))  # fmt: skip
    owner: dict[str, str] = {}
    real_inputs = None
    for core, fields_, name in _cores(extents, tile_size, each):
        outputs = all_outputs = _outputs(job, fields_, each)
        _check_unique(outputs, name, owner, each)
        if grid is not None and core_window(grid, core, bounds) is None:
            # no cell of the collection's grid has its centre in this core: no DEM here
            outputs = tuple(p for p in outputs if formats.output_kind(p, job.driver)[0] != "raster")
        if not outputs or (not each and _outside_hull(extents, core, spacing)):
            plan.empty.append(name)
            continue
        tile_job = job.replace(outputs=outputs, core=core, bounds=bounds, tap=tap, report=None,
                               preview=None)  # fmt: skip
        if outputs != all_outputs:
            tile_job = _only(tile_job)
        tile = Tile(job=tile_job, name=name, index=len(plan.tiles) + len(plan.skipped),
                    core=core, buffer=buffer, spacing=spacing,
                    log_level=log_level)  # fmt: skip
        if _dem_outputs(tile_job):
            plan.dems[name] = _dem_outputs(tile_job)[0]
        if job.skip_existing:
            tile = _resume(plan, tile)
            if tile is None:
                continue
        if real_inputs is None:  # the tiles share the inputs: checked once, with the first
            tile.job.validate()
            real_inputs = real_input_paths(tile.job)
        else:
            tile.job.validate(real_inputs=real_inputs)
        plan.tiles.append(tile)
    if each:
        plan.warnings.extend(_cover_warnings([t.core for t in plan.tiles], extent))
    return plan


def _resume(plan: TilePlan, tile: Tile):
    """With ``skip_existing``: None (the tile is in ``plan.skipped``) when all its outputs
    exist; the tile without its DEM outputs when exactly those exist (a tile that owns no
    triangle writes its DEM cells only: it is run again for the rest, which it may write or
    not); the tile when none exist; an error naming them when some other part exists."""
    there, missing, dem = existing_outputs(tile.job)
    if there and not missing:
        plan.skipped.append(tile)
        return None
    if there and sorted(there) == sorted(dem):
        plan.kept.add(tile.name)
        others = tuple(p for p in tile.job.outputs if p not in _dem_outputs(tile.job))
        return dataclasses.replace(tile, job=_only(tile.job.replace(outputs=others)))
    if there:
        raise partial_error(tile.name, there, missing)
    return tile


def _check_unique(outputs, name: str, owner: dict, each: bool) -> None:
    """No two tiles write the same file."""
    for path in outputs:
        real = os.path.realpath(path)
        if real in owner:
            raise ParameterError("outputs", f"tiles {owner[real]} and {name} would both write "
                                 f"{path}: put {{tile}} (or {{x}} {{y}}, {{col}} {{row}}"
                                 f"{', {stem}' if each else ''}) in every output")  # fmt: skip
        owner[real] = name


def _cover_warnings(cores, extent, most=2000) -> list:
    """With ``each``: where the files' extents overlap (written twice) or leave gaps inside
    the collection's extent (written by no tile)."""
    import numpy as np

    if len(cores) > most:
        return []
    xs = np.unique([v for c in cores for v in (c[0], c[2])] + [extent[0], extent[2]])
    ys = np.unique([v for c in cores for v in (c[1], c[3])] + [extent[1], extent[3]])
    count = np.zeros((len(ys) - 1, len(xs) - 1), dtype=np.int32)
    for x0, y0, x1, y1 in cores:
        i0, i1 = np.searchsorted(xs, [x0, x1])
        j0, j1 = np.searchsorted(ys, [y0, y1])
        count[j0:j1, i0:i1] += 1
    cell = np.outer(np.diff(ys), np.diff(xs))
    total = cell.sum()
    out = []
    for share, what in ((cell[count > 1].sum() / total, "overlap: triangles and cells there are "
                         "written by each tile that holds them"),
                        (cell[count == 0].sum() / total, "leave gaps: triangles and cells there "
                         "are written by no tile")):  # fmt: skip
        if share > 0:
            out.append(f"the input files' extents (the tiles' cores) {what} ({100 * share:.3g}% "
                       f"of the collection's extent); {opt('tile_size')} cuts cores that "
                       "cover it exactly once")  # fmt: skip
    return out


def _dem_outputs(job: Job) -> tuple:
    return tuple(p for p in job.outputs if formats.output_kind(p, job.driver)[0] == "raster")


#: The options of DEM outputs, and of the other outputs, and their values when unused.
_DEM_OPTIONS = {"also": (), "res": None, "bounds": None, "tap": False, "like": None, "co": {},
                "overviews": False, "z_factor": None, "azimuth": None, "altitude": None,
                "slope_percent": False, "zero_for_flat": False}  # fmt: skip
_TIN_OPTIONS = {"contours": None, "contour_base": None}


def _only(job: Job) -> Job:
    """The job without the options of the output kinds it no longer has (a tile whose core
    holds no cell of the grid, or owns no triangle): they would be errors or warnings there."""
    dems = _dem_outputs(job)
    if not dems:
        return job.replace(**_DEM_OPTIONS)
    if len(dems) == len(job.outputs):
        return job.replace(**_TIN_OPTIONS)
    return job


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
