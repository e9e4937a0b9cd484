"""The bulk GeoPackage writer streams its pages in chunks: same rows, bounded memory."""

import os
import sqlite3
import tracemalloc

import numpy as np
import pytest

import tinbuild
from tinbuild.io.write import gpkg
from tinbuild.io.write.vector_out import write_tin


def _rows(path):
    """Every row of every table (but the time stamps), and SQLite's own checks."""
    con = sqlite3.connect(path)
    try:
        tables = [
            name
            for (name,) in con.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%'"
            )
        ]
        rows = {}
        for name in tables:
            got = con.execute(f'SELECT * FROM "{name}"').fetchall()
            if name == "gpkg_contents":
                got = [r[:4] + r[5:] for r in got]  # without last_change
            rows[name] = got
        checks = con.execute("PRAGMA integrity_check").fetchall()
        for layer in ("triangles", "nodes", "edges"):
            checks += con.execute(f"SELECT rtreecheck('rtree_{layer}_geom')").fetchall()
    finally:
        con.close()
    return rows, checks


@pytest.fixture(scope="module")
def tin():
    rng = np.random.default_rng(8)
    return tinbuild.triangulate(rng.random((20000, 3)) * [1000, 1000, 20])


def test_geopackage_written_in_small_chunks_has_the_same_rows(tmp_path, tin, monkeypatch):
    whole = tmp_path / "whole.gpkg"
    write_tin(whole, tin, crs="EPSG:32631")  # each table in one chunk
    monkeypatch.setattr(gpkg, "CHUNK_BYTES", 4096)  # the smallest chunks: 1024 rows
    chunked = tmp_path / "chunked.gpkg"
    write_tin(chunked, tin, crs="EPSG:32631")
    rows_whole, checks_whole = _rows(whole)
    rows_chunked, checks_chunked = _rows(chunked)
    assert checks_whole == checks_chunked == [("ok",)] * 4
    assert rows_chunked == rows_whole
    assert len(rows_chunked["triangles"]) == len(tin.triangles)


def test_triangle_attributes_are_computed_by_chunks_with_the_same_rows(tmp_path, tin, monkeypatch):
    """The triangles layer's attributes (9 float64 a triangle, plus their temporaries) were
    computed for the whole TIN before the first page: now each chunk of rows computes its own.
    The rows are those of the whole table, and so are the R-tree's, made a few nodes at a time."""
    from tinbuild import attributes

    whole = tmp_path / "whole.gpkg"
    write_tin(whole, tin)
    real = attributes.attribute_table
    sizes = []

    def counted(points, triangles, neighbors, ids):
        sizes.append(len(triangles))
        return real(points, triangles, neighbors, ids)

    monkeypatch.setattr(attributes, "attribute_table", counted)
    monkeypatch.setattr(gpkg, "CHUNK_BYTES", 4096)
    monkeypatch.setattr(gpkg, "RTREE_BLOCK_NODES", 3)
    chunked = tmp_path / "chunked.gpkg"
    write_tin(chunked, tin)
    assert 0 < max(sizes) <= 1024 < len(tin.triangles)
    assert sum(sizes) == len(tin.triangles)
    rows_whole, checks_whole = _rows(whole)
    rows_chunked, checks_chunked = _rows(chunked)
    assert checks_whole == checks_chunked == [("ok",)] * 4
    assert rows_chunked == rows_whole
    table = real(tin.points, tin.triangles, tin.neighbors, np.arange(len(tin.triangles)))
    got = np.array([r[3:6] for r in rows_chunked["triangles"]])  # z_min, z_max, z_mean
    want = np.column_stack([table["z_min"], table["z_max"], table["z_mean"]])
    assert np.array_equal(got, want)


def test_geopackage_writer_memory_does_not_grow_with_the_table(tmp_path, monkeypatch):
    """1M points peaked at 2.85 GB: every page of every table was built before the first
    write. Now the pages are made and written by chunks: with 1 MB chunks the writer's peak
    (numpy's allocations, traced) stays well under half the file it writes."""
    rng = np.random.default_rng(9)
    tin = tinbuild.triangulate(rng.random((200_000, 3)) * [1000, 1000, 20])
    monkeypatch.setattr(gpkg, "CHUNK_BYTES", 1 << 20)
    real = gpkg.append_rows
    peak = {}

    def traced(*args, **kwargs):
        tracemalloc.start()
        try:
            return real(*args, **kwargs)
        finally:
            peak["bytes"] = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()

    monkeypatch.setattr(gpkg, "append_rows", traced)
    out = tmp_path / "tin.gpkg"
    write_tin(out, tin)
    size = os.path.getsize(out)
    assert size > 200 << 20
    assert peak["bytes"] < 0.5 * size, (peak["bytes"] >> 20, size >> 20)


def test_geometry_blobs_are_the_blobs_the_writer_stores(tmp_path, tin):
    """gpkg.geometry_blobs called _write_blob without the points' bytes (a TypeError as
    Python, a typing error compiled); its blobs are those of the triangles layer."""
    path = tmp_path / "t.gpkg"
    write_tin(path, tin, crs="EPSG:32631")
    con = sqlite3.connect(path)
    try:
        (srs_id,) = con.execute(
            "SELECT srs_id FROM gpkg_geometry_columns WHERE table_name = 'triangles'"
        ).fetchone()
        stored = [bytes(g) for (g,) in con.execute("SELECT geom FROM triangles ORDER BY fid")]
    finally:
        con.close()
    points = np.ascontiguousarray(tin.points, dtype=np.float64)
    blobs = gpkg.geometry_blobs(points, tin.triangles, polygon=True, has_z=True, srs_id=srs_id)
    assert blobs.shape[0] == len(stored) == len(tin.triangles)
    assert [bytes(b) for b in blobs[:50]] == stored[:50]
    assert [bytes(b) for b in blobs[-50:]] == stored[-50:]
