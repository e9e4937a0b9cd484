"""Tiles: a CRS without an authority code (an ESRI WKT, as in autzen_trim.laz) is identified by a
search of PROJ's database, 0.2-0.35 s a time. A batch of tiles paid it five times per tile (the
area-of-use check, the unit note, the log's label, the DEM's CRS string): 24 tiles of a 600 kB
file took 47 s. It is now identified once per process and definition."""

from __future__ import annotations

from pathlib import Path

import pyproj

from tinbuild.collection import plan_tiles, run_tile, stored
from tinbuild.job import Job

DATA = Path(__file__).parent / "data"


def _counting(monkeypatch, cls, name, calls):
    original = getattr(cls, name)

    def counted(self, *args, **kwargs):
        calls.append(name)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(cls, name, counted)


def test_tiles_identify_an_esri_crs_once_per_process_not_per_tile(tmp_path, monkeypatch):
    from tinbuild import crs as crsmod
    from tinbuild.io.write import raster_out

    calls: list = []

    class Counted(dict):  # each new entry is one call of GDAL's CRS to_string
        def __setitem__(self, key, value):
            calls.append("to_string")
            super().__setitem__(key, value)

    crsmod._AUTHORITY.clear()
    crsmod.wkt_crs.cache_clear()
    monkeypatch.setattr(raster_out, "_CRS_STRINGS", Counted())
    job = Job(inputs=(str(DATA / "autzen_trim.laz"),), outputs=(str(tmp_path / "{tile}.tif"),),
              res=5.0, tap=True)  # fmt: skip
    _counting(monkeypatch, pyproj.CRS, "list_authority", calls)
    with stored(plan_tiles(job, tile_size=400)) as (plan, _):
        assert len(plan.tiles) >= 3
        first = run_tile(plan.tiles[0])
        assert first["status"] == "done", first
        after_one = len(calls)
        # the batch's pass over the inputs or the first tile identifies it
        assert "list_authority" in calls and "to_string" in calls
        for tile in plan.tiles[1:3]:
            assert run_tile(tile)["status"] == "done"
    assert len(calls) == after_one, calls[after_one:]  # the next tiles never again


def test_a_tile_keeps_the_compile_notice_at_the_default_level(monkeypatch):
    # a tile kept warnings only, so a batch on a cold cache compiled in silence
    import logging

    from tinbuild import _jit
    from tinbuild.collection import tile as tiles

    monkeypatch.setattr(logging.getLogger("tinbuild"), "filters", [])  # (conftest hides it)

    with tiles._captured(logging.WARNING) as records:
        logging.getLogger("tinbuild").log(_jit.NOTICE, "compiling tinbuild's kernels once")
        logging.getLogger("tinbuild").info("an info line")
    assert records == [(_jit.NOTICE, "compiling tinbuild's kernels once")]
    assert tiles._NOTICE == _jit.NOTICE
