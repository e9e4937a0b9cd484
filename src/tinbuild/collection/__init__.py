"""Collections: many input files (or one too large for one TIN) as one surface, cut into tiles
that each equal one run over the whole collection in their core.

A batch flows through the modules of this package in their order:

    plan     plan_tiles(job, tile_size | each) -> TilePlan: one Job per tile, all checked first
    bins     every input read once, into the tiles' bins (a private folder, removed after)
    tile     run_tile(tile) -> dict: read, triangulate, certify (certify), write the core
    run      run_tiles(plan, jobs | scheduler) -> Batch: the pre-pass, the tiles (here, in
             worker processes, or on Dask: dask), then the mosaic and the report (report)

It sits above the pipeline: a tile is a :class:`~tinbuild.Job` run by
:func:`tinbuild.run`, like any caller's.
"""

from tinbuild.collection.plan import Tile, TilePlan, plan_tiles
from tinbuild.collection.report import Batch, batch_report
from tinbuild.collection.run import run_tiles, stored
from tinbuild.collection.tile import run_tile

__all__ = [
    "Batch",
    "Tile",
    "TilePlan",
    "batch_report",
    "plan_tiles",
    "run_tile",
    "run_tiles",
    "stored",
]
