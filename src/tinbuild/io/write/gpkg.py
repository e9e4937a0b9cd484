"""Bulk GeoPackage layers: GDAL makes the layer, numba writes its rows as SQLite pages.

Writing millions of features through GDAL (or through SQLite's own INSERT, even from C) costs
several microseconds a row; a TIN of 1M points has 2M triangles, 3M edges and 1M nodes. The
rows of a feature table are fixed-layout records keyed by ``fid`` 1..N, so the table's B-tree
can be built directly, bottom-up, in the SQLite file format (https://www.sqlite.org/fileformat2.html):

1. GDAL (pyogrio) creates the layer with no features: the table, its ``gpkg_contents`` /
   ``gpkg_geometry_columns`` / ``gpkg_ogr_contents`` / ``gpkg_extensions`` rows, the SRS, the
   R-tree virtual table ``rtree_<layer>_geom`` and its triggers, all exactly as GDAL makes
   them. The empty table is one leaf page, its root.
2. :func:`_leaf_pages` packs the records (``fid`` as the rowid, the GeoPackage geometry blob,
   the attributes) into table-leaf pages appended to the file, a chunk of rows at a time
   (:data:`CHUNK_BYTES` of pages, made ahead of the writes in a second thread), so that memory
   never holds a whole table; :func:`_interior_pages` builds the interior levels, the top one
   written over the table's root page, so the schema is unchanged. The header's page count and
   change counter are updated.
3. The R-tree is packed bottom-up (Sort-Tile-Recursive, :func:`_rtree`) in the node format of
   SQLite's rtree module (big-endian cells: rowid, then float32 minx maxx miny maxy rounded
   outwards; at most 51 cells a node, the root's first two bytes the depth); its ``_rowid``
   shadow table (2M rows) goes in as pages like the features, ``_node`` and ``_parent`` (one
   row per node, 1/50 of the features) through SQLite.
4. SQLite then sets ``gpkg_ogr_contents.feature_count``, ``sqlite_sequence`` (the table is
   AUTOINCREMENT) and the extent in ``gpkg_contents``.

Geometry blobs are those GDAL writes: ``GP``, version 0, flags (little-endian; an x/y/z
envelope for lines and polygons, none for points), the srs_id, then ISO WKB. Integers are
stored with SQLite's smallest serial type, reals as 8-byte IEEE (NaN as NULL, as GDAL does).
The tests compare every row with GDAL's own file, run ``PRAGMA integrity_check`` and
``rtreecheck()``, query the index, and let GDAL append to a layer afterwards.
"""

from __future__ import annotations

import os
import sqlite3
from collections import deque
from itertools import islice

import numpy as np

from tinbuild._jit import carry, jit, jit_inline
from tinbuild.errors import OutputError

__all__ = ["append_rows", "check_complete", "column_chunks", "geometry_blobs"]

_PAGE_LEAF = 13
_PAGE_INTERIOR = 5
_KIND_INT = 0
_KIND_REAL = 1
_KIND_TEXT4 = 2  # a 4-byte ASCII text (the edges' constraint: none / hard / soft)


# --------------------------------------------------------------------------------------------
# GeoPackage geometry blobs


@jit_inline
def _put_u32_le(row, at, v):
    for k in range(4):
        row[at + k] = (v >> (8 * k)) & 0xFF


@jit
def _put_f64(row, at, v, scratch, scratch_bytes):
    scratch[0] = v
    for k in range(8):
        row[at + k] = scratch_bytes[k]


@jit
def _write_blob(
    row, at, points, point_bytes, ids, polygon, dim, envelope, srs_id, scratch, scratch_bytes
):
    """Write the GeoPackage blob of one feature at row[at]; returns the position after it.

    points (n, 3) float64 and point_bytes (n, 24) uint8, the same memory; ids (k,) the
    feature's vertices (a polygon's ring is closed here
    by repeating the first); dim 2 or 3; envelope: write the x/y(/z) envelope (GDAL does for
    lines and polygons, not for points); scratch (1,) float64 with scratch_bytes its view.
    """
    k = ids.shape[0]
    n_coords = k + 1 if polygon else k
    base_type = 3 if polygon else (2 if k > 1 else 1)
    wkb_type = base_type + (1000 if dim == 3 else 0)
    code = 0 if not envelope else (2 if dim == 3 else 1)
    row[at] = 71  # G
    row[at + 1] = 80  # P
    row[at + 2] = 0
    row[at + 3] = 1 | (code << 1)  # bit 0: little-endian; bits 1-3: envelope contents
    _put_u32_le(row, at + 4, srs_id)
    at += 8
    if envelope:
        for d in range(dim):
            lo = np.inf
            hi = -np.inf
            for j in range(k):
                v = points[ids[j], d]
                lo = min(lo, v)
                hi = max(hi, v)
            _put_f64(row, at, lo, scratch, scratch_bytes)
            _put_f64(row, at + 8, hi, scratch, scratch_bytes)
            at += 16
    row[at] = 1  # little-endian ISO WKB
    _put_u32_le(row, at + 1, wkb_type)
    at += 5
    if polygon:
        _put_u32_le(row, at, 1)
        at += 4
    if base_type != 1:
        _put_u32_le(row, at, n_coords)
        at += 4
    for j in range(n_coords):
        p = ids[j % k]
        for b in range(8 * dim):  # the coordinates' bytes, copied as they are in memory
            row[at + b] = point_bytes[p, b]
        at += 8 * dim
    return at


@jit
def _fill_blobs(
    points, point_bytes, vertex_ids, polygon, dim, envelope, srs_id, out, scratch, scratch_bytes
):
    """The blob of each feature (see :func:`_write_blob`) into out (N, L) uint8."""
    for i in range(vertex_ids.shape[0]):
        _write_blob(out[i], 0, points, point_bytes, vertex_ids[i], polygon, dim, envelope,
                    srs_id, scratch, scratch_bytes)  # fmt: skip


def _blob_size(k: int, polygon: bool, dim: int) -> int:
    envelope = k > 1
    n_coords = k + 1 if polygon else k
    size = 8 + (2 * dim * 8 if envelope else 0) + 5 + (4 if polygon else 0)
    return size + (4 if k > 1 else 0) + n_coords * dim * 8


def geometry_blobs(points, vertex_ids, *, polygon: bool, has_z: bool, srs_id: int):
    """(N, L) uint8 GeoPackage geometry blobs, as GDAL writes them.

    points (n, 3) float64; vertex_ids (N, k): k = 1 a point, k = 2 a line, k = 3 with
    ``polygon`` a closed triangle ring in the given (CCW) order. Lines and polygons carry an
    x/y(/z) envelope, points none (as in GDAL).
    """
    vertex_ids = np.ascontiguousarray(vertex_ids, dtype=np.int64)
    n, k = vertex_ids.shape
    dim = 3 if has_z else 2
    envelope = k > 1
    out = np.empty((n, _blob_size(k, polygon, dim)), dtype=np.uint8)
    scratch = np.zeros(1)
    points = np.ascontiguousarray(points, dtype=np.float64)
    _fill_blobs(
        points,
        points.view(np.uint8).reshape(len(points), 24),
        vertex_ids,
        polygon,
        dim,
        envelope,
        srs_id,
        out,
        scratch,
        scratch.view(np.uint8),
    )
    return out


# --------------------------------------------------------------------------------------------
# SQLite records and pages


@jit
def _varint_len(v):
    n = 1
    while n < 9 and v >= (np.int64(1) << np.int64(7 * n)):
        n += 1
    return n


@jit
def _put_varint(page, at, v):
    """SQLite varint (big-endian base 128) of v >= 0 at page[at]; returns its length."""
    n = _varint_len(v)
    if n == 9:
        page[at + 8] = v & 0xFF
        v >>= 8
        for k in range(7, -1, -1):
            page[at + k] = (v & 0x7F) | 0x80
            v >>= 7
        return 9
    for k in range(n - 1, -1, -1):
        byte = v & 0x7F
        if k != n - 1:
            byte |= 0x80
        page[at + k] = byte
        v >>= 7
    return n


@jit
def _int_serial(v):
    """SQLite's serial type for the integer v and its byte count."""
    if v == 0:
        return 8, 0
    if v == 1:
        return 9, 0
    if -128 <= v <= 127:
        return 1, 1
    if -32768 <= v <= 32767:
        return 2, 2
    if -8388608 <= v <= 8388607:
        return 3, 3
    if -2147483648 <= v <= 2147483647:
        return 4, 4
    if -140737488355328 <= v <= 140737488355327:
        return 5, 6
    return 6, 8


@jit_inline
def _put_be(page, at, v, nbytes):
    for k in range(nbytes):
        page[at + nbytes - 1 - k] = (v >> np.int64(8 * k)) & 0xFF


@jit
def _leaf_pages(
    points,
    point_bytes,
    vertex_ids,
    polygon,
    dim,
    srs_id,
    blob_len,
    kinds,
    slots,
    ints,
    reals,
    real_bits,
    page_size,
    scratch,
    scratch_bytes,
    first_rowid,
):
    """Pack N rows, rowids ``first_rowid`` .. ``first_rowid + N - 1``, into SQLite table-leaf
    pages.

    points (and point_bytes), vertex_ids (N, k), polygon, dim, srs_id: the geometry, written
    in place as the GeoPackage blob of :func:`_write_blob` (blob_len bytes); kinds (C,)
    int64: 0 integer / 1 real / 2 four-byte text per attribute
    column, slots (C,) its row in ints (I, N) int64 or reals (R, N) float64 (real_bits: the
    same memory viewed as int64). Record columns:
    fid (NULL: it is the rowid), geom, the attributes. Returns (pages (P, page_size) uint8,
    last rowid of each page (P,) int64).
    """
    n = vertex_ids.shape[0]
    envelope = vertex_ids.shape[1] > 1
    has_geom = vertex_ids.shape[1] > 0  # (N, 0): a table without geometry
    n_cols = kinds.shape[0]
    blob_serial = 2 * blob_len + 12
    geom_header = _varint_len(blob_serial) if has_geom else 0
    # an upper bound on the pages: every row at its largest size
    header_max = 1 + 1 + geom_header + n_cols
    body_max = blob_len + 8 * n_cols
    cell_max = 9 + 9 + header_max + body_max
    per_page = max(1, (page_size - 8) // (cell_max + 2))
    pages = np.zeros((n // per_page + 2, page_size), dtype=np.uint8)
    last = np.zeros(n // per_page + 2, dtype=np.int64)
    serials = np.empty(n_cols, dtype=np.int64)
    sizes = np.empty(n_cols, dtype=np.int64)
    p = 0
    n_cells = 0
    content = page_size  # the cell content area grows down from the end of the page
    for i in range(n):
        rowid = np.int64(first_rowid + i)
        header = 1 + 1 + geom_header  # size byte, fid NULL, geom
        body = blob_len if has_geom else 0
        for c in range(n_cols):
            if kinds[c] == 0:
                st, sz = _int_serial(ints[slots[c], i])
            elif kinds[c] == 2:
                st, sz = 21, 4  # TEXT of 4 bytes: serial type 13 + 2 * 4
            else:
                x = reals[slots[c], i]
                if x != x:
                    st, sz = 0, 0
                else:
                    st, sz = 7, 8
            serials[c] = st
            sizes[c] = sz
            header += 1
            body += sz
        payload = header + body
        cell = _varint_len(payload) + _varint_len(rowid) + payload
        if 8 + 2 * (n_cells + 1) > content - cell:  # page full: close it
            page = pages[p]
            page[0] = _PAGE_LEAF
            _put_be(page, 3, n_cells, 2)
            _put_be(page, 5, content, 2)
            p += 1
            n_cells = 0
            content = page_size
        page = pages[p]
        content -= cell
        _put_be(page, 8 + 2 * n_cells, content, 2)
        at = content
        at += _put_varint(page, at, payload)
        at += _put_varint(page, at, rowid)
        page[at] = header  # < 128, one byte
        at += 1
        page[at] = 0  # fid: NULL (alias of the rowid)
        at += 1
        if has_geom:
            at += _put_varint(page, at, blob_serial)
        for c in range(n_cols):
            page[at] = serials[c]
            at += 1
        if has_geom:
            at = _write_blob(
                page,
                at,
                points,
                point_bytes,
                vertex_ids[i],
                polygon,
                dim,
                envelope,
                srs_id,
                scratch,
                scratch_bytes,
            )
        for c in range(n_cols):
            if sizes[c] == 0:
                continue
            if kinds[c] == 0 or kinds[c] == 2:
                _put_be(page, at, ints[slots[c], i], sizes[c])
            else:
                _put_be(page, at, real_bits[slots[c], i], 8)
            at += sizes[c]
        n_cells += 1
        last[p] = rowid
    page = pages[p]
    page[0] = _PAGE_LEAF
    _put_be(page, 3, n_cells, 2)
    _put_be(page, 5, content % 65536, 2)
    return pages[: p + 1], last[: p + 1]


@jit
def _interior_pages(children, keys, page_size):
    """One interior level over child pages (page numbers ``children``, largest rowid ``keys``).

    Each interior page holds cells (child, key) and its last child as the right-most pointer;
    no page is left with a single child. Returns (pages, largest key of each page, the
    number of children of each page).
    """
    n = children.shape[0]
    # group the children: as many as fit, never a last group of one
    group_end = np.empty(n, dtype=np.int64)
    g = 0
    i = 0
    while i < n:
        used = 12
        j = i
        while j < n:
            need = 2 + 4 + _varint_len(keys[j])
            if j > i and used + need > page_size:
                break
            used += need
            j += 1
        group_end[g] = j
        g += 1
        i = j
    if g > 1 and group_end[g - 1] - group_end[g - 2] == 1:
        group_end[g - 2] -= 1  # hand one child of the previous page to the last one
    pages = np.zeros((g, page_size), dtype=np.uint8)
    top = np.empty(g, dtype=np.int64)
    counts = np.empty(g, dtype=np.int64)
    start = 0
    for q in range(g):
        end = group_end[q]
        page = pages[q]
        page[0] = _PAGE_INTERIOR
        content = page_size
        n_cells = end - 1 - start
        for c in range(n_cells):
            child = children[start + c]
            key = keys[start + c]
            size = 4 + _varint_len(key)
            content -= size
            _put_be(page, 12 + 2 * c, content, 2)
            _put_be(page, content, child, 4)
            _put_varint(page, content + 4, key)
        _put_be(page, 3, n_cells, 2)
        _put_be(page, 5, content % 65536, 2)
        _put_be(page, 8, children[end - 1], 4)
        top[q] = keys[end - 1]
        counts[q] = end - start
        start = end
    return pages, top, counts


# --------------------------------------------------------------------------------------------
# the R-tree spatial index (SQLite's rtree module, as the GeoPackage extension uses it)

# SQLite's rtree.c: a node holds at most RTREE_MAXCELLS = 51 cells, so a node blob is
# 4 + 51 * 24 bytes for 2 dimensions (the size SQLite gives the empty root node GDAL makes).
_RTREE_CELL = 8 + 4 * 4


@jit
def _boxes(points, vertex_ids):
    """(N, 4) float64 [minx maxx miny maxy] of each feature's vertices."""
    n, k = vertex_ids.shape
    out = np.empty((n, 4))
    for i in range(n):
        p = vertex_ids[i, 0]
        x0 = x1 = points[p, 0]
        y0 = y1 = points[p, 1]
        for j in range(1, k):
            p = vertex_ids[i, j]
            x0 = min(x0, points[p, 0])
            x1 = max(x1, points[p, 0])
            y0 = min(y0, points[p, 1])
            y1 = max(y1, points[p, 1])
        out[i, 0] = x0
        out[i, 1] = x1
        out[i, 2] = y0
        out[i, 3] = y1
    return out


@jit
def _outward_float32(boxes):
    """The (N, 4) boxes [minx maxx miny maxy] as float32, min rounded down and max rounded up
    (the rtree module's rule: a stored box always contains the exact one)."""
    out = np.empty(boxes.shape, dtype=np.float32)
    down = np.float32(-np.inf)
    up = np.float32(np.inf)
    for i in range(boxes.shape[0]):
        for c in range(4):
            v = boxes[i, c]
            f = np.float32(v)
            if c % 2 == 0 and f > v:
                f = np.nextafter(f, down)
            elif c % 2 == 1 and f < v:
                f = np.nextafter(f, up)
            out[i, c] = f
    return out


def _str_groups(boxes: np.ndarray, m: int) -> np.ndarray:
    """Sort-Tile-Recursive order of the boxes for groups of m: vertical slices by x centre,
    each sorted by y centre. Returns the permutation."""
    n = len(boxes)
    n_groups = -(-n // m)
    n_slices = max(1, int(np.ceil(np.sqrt(n_groups))))
    per_slice = n_slices * m
    by_x = np.argsort(boxes[:, 0] + boxes[:, 1])
    cy = (boxes[:, 2] + boxes[:, 3])[by_x]
    for start in range(0, n, per_slice):
        part = slice(start, start + per_slice)
        by_x[part] = by_x[part][np.argsort(cy[part])]
    return by_x


def _rtree(points, vertex_ids, node_size: int):
    """The R-tree of the features (rowid = fid = row + 1), packed bottom-up (STR).

    Returns (blobs (M, node_size) uint8, row q the node q + 1; parent (M - 1, 2) int64
    [nodeno, parent] of every node but the root; leaf_of (N,) int64 the leaf node of each
    row). Node 1 is the root; its first two bytes are the depth. The node counts of every
    level are known first, so each level goes into the blobs as soon as it is ordered, a few
    nodes at a time (:func:`_put_level`): one level's boxes are held, never a sorted copy.
    """
    m = (node_size - 4) // _RTREE_CELL
    boxes = _boxes(np.ascontiguousarray(points, dtype=np.float64),
                   np.ascontiguousarray(vertex_ids, dtype=np.int64))  # fmt: skip
    n = len(boxes)
    nodes_per_level = [-(-n // m)]  # bottom-up
    while nodes_per_level[-1] > 1:
        nodes_per_level.append(-(-nodes_per_level[-1] // m))
    depth = len(nodes_per_level) - 1
    # the nodes are numbered top-down: root 1, then each level below
    first = {}
    next_no = 1
    for level in range(depth, -1, -1):
        first[level] = next_no
        next_no += nodes_per_level[level]
    n_nodes = next_no - 1
    blobs = np.zeros((n_nodes, node_size), dtype=np.uint8)  # row q is node q + 1
    parent = np.zeros(n_nodes, dtype=np.int64)  # 0 for the root
    leaf_of = np.empty(n, dtype=np.int64)
    for level in range(depth + 1):
        order = _str_groups(boxes, m)
        # the cells: fids on the leaves, above them the node numbers of the level below
        cell_ids = order + (1 if level == 0 else first[level - 1])
        owner, boxes = _put_level(blobs, first[level] - 1, cell_ids, boxes, order, m,
                                  level < depth)  # fmt: skip
        del order
        (parent if level else leaf_of)[cell_ids - 1] = owner
        del cell_ids, owner
    blobs[0, 0] = depth >> 8
    blobs[0, 1] = depth & 0xFF
    parent_rows = np.column_stack([np.arange(2, n_nodes + 1), parent[1:]])
    return blobs, parent_rows, leaf_of


RTREE_BLOCK_NODES = 4096
"""The R-tree's nodes are made this many at a time (their boxes, big-endian cells)."""


def _put_level(blobs, first_row, cell_ids, boxes, order, m, upper: bool):
    """The cells of one level into blobs from row ``first_row`` on: cell q is ``cell_ids[q]``
    with the box ``boxes[order[q]]`` ([minx maxx miny maxy] float64), a node every m cells,
    :data:`RTREE_BLOCK_NODES` nodes at a time. Returns (the node number of each cell, the
    boxes of the nodes if ``upper`` (a level above follows), else None)."""
    n_cells = len(cell_ids)
    n_nodes = -(-n_cells // m)
    above = np.empty((n_nodes, 4)) if upper else None
    for a in range(0, n_nodes, RTREE_BLOCK_NODES):
        b = min(a + RTREE_BLOCK_NODES, n_nodes)
        c0, c1 = a * m, min(b * m, n_cells)
        part = boxes[order[c0:c1]]
        cells = np.empty(c1 - c0, dtype=[("id", ">i8"), ("box", ">f4", 4)])
        cells["id"] = cell_ids[c0:c1]
        cells["box"] = _outward_float32(part)
        raw = cells.view(np.uint8).reshape(len(cells), _RTREE_CELL)
        rows = first_row + np.arange(a, b)
        # every node but the level's last is full (m cells): place them in one go
        full = (b - a) if b < n_nodes else (b - a - 1)
        if full:
            blobs[rows[:full], 4 : 4 + m * _RTREE_CELL] = raw[: full * m].reshape(full, -1)
        if full < b - a:
            last = raw[full * m :].reshape(-1)
            blobs[rows[-1], 4 : 4 + len(last)] = last
        if upper:
            starts = np.arange(0, c1 - c0, m)
            lo = np.minimum.reduceat(part[:, [0, 2]], starts, axis=0)
            hi = np.maximum.reduceat(part[:, [1, 3]], starts, axis=0)
            above[a:b] = np.column_stack([lo[:, 0], hi[:, 0], lo[:, 1], hi[:, 1]])
        del part, cells, raw
    counts = np.full(n_nodes, m, dtype=np.int64)
    counts[-1] = n_cells - (n_nodes - 1) * m
    rows = first_row + np.arange(n_nodes)
    blobs[rows, 2] = counts >> 8
    blobs[rows, 3] = counts & 0xFF
    return np.repeat(rows + 1, counts), above


def _interior_levels(fh, root_page: int, next_free: int, page_size: int, numbers, keys):
    """Append the interior levels over the leaf pages ``numbers`` (largest rowid ``keys``),
    the top one written over the table's root page; returns the next free page number."""
    while True:
        pages, keys, _ = _interior_pages(numbers, keys, page_size)
        if len(pages) == 1:
            fh.seek((root_page - 1) * page_size)
            fh.write(pages[0].tobytes())
            return next_free
        numbers = np.arange(next_free, next_free + len(pages), dtype=np.int64)
        fh.seek((next_free - 1) * page_size)
        pages.tofile(fh)
        next_free += len(pages)


def _in_order(pool, fn, items, ahead: int = 2):
    """``fn(*item)`` of each item, computed in ``pool`` at most ``ahead`` items in advance,
    yielded in order (so that at most ``ahead + 1`` results are held at a time)."""
    items = iter(items)
    fn = carry(fn)
    futures = deque(pool.submit(fn, *item) for item in islice(items, ahead))
    while futures:
        done = futures.popleft()
        item = next(items, None)
        if item is not None:
            futures.append(pool.submit(fn, *item))
        yield done.result()


def _write_table_pages(fh, pool, root_page: int, first_free: int, page_size: int, n_rows, make):
    """Write the B-tree of one table with rows 1..``n_rows``; returns the next free page.

    The leaf pages are made in chunks of rows by ``make(first_row, stop_row)`` -> (pages,
    largest rowid of each page), computed in ``pool`` ahead of the writes and appended to the
    file from page ``first_free`` on, so that memory holds a few chunks, never the table.
    Each chunk starts a new page (its last one may be partly full: a valid B-tree all the same).
    A table that fits one page is written over its root page.
    """
    chunk = _chunk_rows(make)
    bounds = [(a, min(a + chunk, n_rows + 1)) for a in range(1, n_rows + 1, chunk)] or [(1, 1)]
    numbers, keys = [], []
    next_free = first_free
    for pages, last in _in_order(pool, make, bounds):
        if len(bounds) == 1 and len(pages) == 1:
            fh.seek((root_page - 1) * page_size)
            fh.write(pages[0].tobytes())
            return first_free
        fh.seek((next_free - 1) * page_size)
        pages.tofile(fh)
        numbers.append(np.arange(next_free, next_free + len(pages), dtype=np.int64))
        keys.append(last)
        next_free += len(pages)
        del pages, last
    return _interior_levels(
        fh, root_page, next_free, page_size, np.concatenate(numbers), np.concatenate(keys)
    )


CHUNK_BYTES = 32 << 20
"""About how many bytes of leaf pages one chunk of rows makes (the writer holds a few)."""


def _chunk_rows(make) -> int:
    return max(1024, CHUNK_BYTES // max(1, getattr(make, "row_bytes", 64)))


class _IntTable:
    """Leaf pages of a table (rowid INTEGER PRIMARY KEY, one integer column), by chunks."""

    row_bytes = 24

    def __init__(self, values: np.ndarray, page_size: int):
        self.values = values
        self.page_size = page_size

    def __call__(self, start: int, stop: int):
        values = np.ascontiguousarray(self.values[start - 1 : stop - 1], dtype=np.int64)
        n = len(values)
        scratch = np.zeros(1)
        empty_points = np.zeros((1, 3))
        return _leaf_pages(
            empty_points,
            empty_points.view(np.uint8).reshape(1, 24),
            np.zeros((n, 0), dtype=np.int64),
            False,
            2,
            0,
            0,
            np.array([_KIND_INT], dtype=np.int64),
            np.array([0], dtype=np.int64),
            values[None, :],
            np.zeros((0, n)),
            np.zeros((0, n), dtype=np.int64),
            self.page_size,
            scratch,
            scratch.view(np.uint8),
            start,
        )


def _text4_codes(values: np.ndarray) -> np.ndarray:
    """Texts of exactly 4 ASCII characters as the int64 whose 4 big-endian bytes they are
    (what :func:`_put_be` writes back as those bytes). Vectorised on the array's memory: a
    str array holds 4-byte code points (numpy's UCS-4), a bytes array the bytes."""
    values = np.ascontiguousarray(values)
    if values.dtype.kind == "U":
        if values.dtype.itemsize != 16:
            raise ValueError("text columns of the bulk writer hold exactly 4 ASCII characters")
        code = values.view(np.uint32).reshape(-1, 4).astype(np.int64)
    else:
        if values.dtype.itemsize != 4:
            raise ValueError("text columns of the bulk writer hold exactly 4 ASCII characters")
        code = values.view(np.uint8).reshape(-1, 4).astype(np.int64)
    if code.size and ((code <= 0) | (code > 127)).any():
        raise ValueError("text columns of the bulk writer hold exactly 4 ASCII characters")
    return (code[:, 0] << 24) | (code[:, 1] << 16) | (code[:, 2] << 8) | code[:, 3]


class _FeatureTable:
    """Leaf pages of one feature table (see :func:`_leaf_pages`), by chunks of rows: the
    geometry blobs and the attributes of a chunk are made from the table's arrays only then.

    ``t["columns"]`` is a dict of (N,) arrays, or a function ``columns(i0, i1)`` -> that dict
    of rows ``i0:i1`` only (the attributes are then computed chunk by chunk, never whole)."""

    def __init__(self, t: dict, points: np.ndarray, has_z: bool, srs_id: int, page_size: int):
        self.vertex_ids = np.asarray(t["vertex_ids"])
        self.polygon = bool(t["polygon"])
        self.points = points
        self.dim = 3 if has_z else 2
        self.srs_id = srs_id
        self.page_size = page_size
        self.blob_len = _blob_size(self.vertex_ids.shape[1], self.polygon, self.dim)
        self.columns = column_chunks(t["columns"])
        kinds, slots, self.converts, self.int_names, self.real_names = [], [], [], [], []
        for name, values in self.columns(0, 0).items():
            values = np.asarray(values)
            if values.dtype.kind in "US":
                kinds.append(_KIND_TEXT4)
                slots.append(len(self.int_names))
                self.int_names.append(name)
                self.converts.append(_text4_codes)
            elif np.issubdtype(values.dtype, np.integer):
                kinds.append(_KIND_INT)
                slots.append(len(self.int_names))
                self.int_names.append(name)
                self.converts.append(None)
            else:
                kinds.append(_KIND_REAL)
                slots.append(len(self.real_names))
                self.real_names.append(name)
        self.kinds = np.array(kinds, dtype=np.int64)
        self.slots = np.array(slots, dtype=np.int64)
        self.row_bytes = 32 + self.blob_len + 8 * len(kinds)

    def __call__(self, start: int, stop: int):
        i0, i1 = start - 1, stop - 1
        n = i1 - i0
        chunk = self.columns(i0, i1)
        ints = np.empty((len(self.int_names), n), dtype=np.int64)
        for k, (name, convert) in enumerate(zip(self.int_names, self.converts, strict=True)):
            values = np.asarray(chunk[name])
            ints[k] = values if convert is None else convert(values)
        reals = np.empty((len(self.real_names), n), dtype=np.float64)
        for k, name in enumerate(self.real_names):
            reals[k] = chunk[name]
        del chunk
        scratch = np.zeros(1)
        return _leaf_pages(
            self.points,
            self.points.view(np.uint8).reshape(len(self.points), 24),
            np.ascontiguousarray(self.vertex_ids[i0:i1], dtype=np.int64),
            self.polygon,
            self.dim,
            self.srs_id,
            self.blob_len,
            self.kinds,
            self.slots,
            ints,
            reals,
            reals.view(np.int64),
            self.page_size,
            scratch,
            scratch.view(np.uint8),
            start,
        )


def column_chunks(columns):
    """``columns`` as a function ``(i0, i1)`` -> dict of the rows ``i0:i1`` of each column."""
    if callable(columns):
        return columns
    return lambda i0, i1: {k: np.asarray(v)[i0:i1] for k, v in columns.items()}


def append_rows(path, points, tables: list[dict], *, has_z: bool = True) -> None:
    """Fill empty GDAL-made feature tables with rows, in the file format.

    ``points`` (n, 3) float64; ``tables``: dicts with ``name``, ``vertex_ids`` (N, k) and
    ``polygon`` (the geometry, see :func:`geometry_blobs`), ``columns`` (the attribute arrays
    in the table's column order, or a function ``(i0, i1)`` -> those of rows ``i0:i1``, see
    :func:`column_chunks`) and ``extent`` (minx, miny, maxx, maxy).
    """
    path = os.fspath(path)
    page_size, roots, rtrees, srs, n_pages = _inspect(path, tables)
    indexes = _write_pages(path, points, tables, has_z, page_size, roots, rtrees, srs, n_pages)
    _finish_tables(path, tables, rtrees, indexes)


def _inspect(path, tables):
    """The empty tables GDAL made: page size, root pages, their R-trees, SRS ids, page count."""
    con = sqlite3.connect(path)
    try:
        page_size = con.execute("PRAGMA page_size").fetchone()[0]
        if con.execute("PRAGMA auto_vacuum").fetchone()[0] != 0:
            raise OutputError("internal error: GeoPackage with auto_vacuum")
        if con.execute("PRAGMA freelist_count").fetchone()[0] != 0:
            raise OutputError("internal error: GeoPackage with free pages")
        roots = {}
        rtrees = {}
        for t in tables:
            row = con.execute(
                "SELECT rootpage FROM sqlite_master WHERE type = 'table' AND name = ?",
                (t["name"],),
            ).fetchone()
            if row is None:
                raise OutputError(f"internal error: no table {t['name']} in {path}")
            if con.execute(f'SELECT count(*) FROM "{t["name"]}"').fetchone()[0] != 0:
                raise OutputError(f"internal error: table {t['name']} is not empty")
            roots[t["name"]] = row[0]
            # the R-tree GDAL made for the layer: empty, its root node alone
            rtree = f"rtree_{t['name']}_geom"
            row = con.execute(
                "SELECT rootpage FROM sqlite_master WHERE type = 'table' AND name = ?",
                (rtree + "_rowid",),
            ).fetchone()
            if row is not None:
                nodes = con.execute(f'SELECT nodeno, length(data) FROM "{rtree}_node"').fetchall()
                if len(nodes) != 1 or nodes[0][0] != 1:
                    raise OutputError(f"internal error: R-tree {rtree} is not empty")
                if con.execute(f'SELECT count(*) FROM "{rtree}_rowid"').fetchone()[0]:
                    raise OutputError(f"internal error: R-tree {rtree} is not empty")
                rtrees[t["name"]] = (rtree, row[0], nodes[0][1])
        srs = {
            t["name"]: con.execute(
                "SELECT srs_id FROM gpkg_geometry_columns WHERE lower(table_name) = lower(?)",
                (t["name"],),
            ).fetchone()[0]
            for t in tables
        }
        n_pages = con.execute("PRAGMA page_count").fetchone()[0]
    finally:
        con.close()
    return page_size, roots, rtrees, srs, n_pages


def _write_pages(path, points, tables, has_z, page_size, roots, rtrees, srs, n_pages):
    """The tables' pages appended to the file; returns each table's R-tree nodes (or None)."""
    # Table by table, the leaf pages are made in chunks (the kernels release the GIL) ahead
    # of their writes, while the table's R-tree is packed in the other thread.
    from concurrent.futures import ThreadPoolExecutor

    points = np.ascontiguousarray(points, dtype=np.float64)
    indexes = []
    with ThreadPoolExecutor(2) as pool, open(path, "r+b") as fh:
        header = bytearray(fh.read(100))
        if header[:16] != b"SQLite format 3\x00":
            raise OutputError(f"internal error: {path} is not an SQLite database")
        next_free = n_pages + 1
        for t in tables:
            name = t["name"]
            rtree = rtrees.get(name)
            index = None
            if rtree is not None:
                index = pool.submit(carry(_rtree), points, t["vertex_ids"], rtree[2])
            rows = _FeatureTable(t, points, has_z, srs[name], page_size)
            n = len(t["vertex_ids"])
            next_free = _write_table_pages(fh, pool, roots[name], next_free, page_size, n, rows)
            del rows
            if index is None:
                indexes.append(None)
                continue
            blobs, parents, leaf_of = index.result()
            next_free = _write_table_pages(
                fh, pool, rtree[1], next_free, page_size, n, _IntTable(leaf_of, page_size)
            )
            indexes.append((blobs, parents))
            del leaf_of
        counter = int.from_bytes(header[24:28], "big") + 1
        header[24:28] = counter.to_bytes(4, "big")
        header[28:32] = (next_free - 1).to_bytes(4, "big")
        header[92:96] = counter.to_bytes(4, "big")
        fh.seek(0)
        fh.write(bytes(header))
        fh.truncate((next_free - 1) * page_size)
    return indexes


def _finish_tables(path, tables, rtrees, indexes) -> None:
    """Counts, sequences, extents and the R-tree nodes, through SQLite itself."""
    con = sqlite3.connect(path)
    try:
        # no fsync: like every other writer here, the file is complete once renamed
        con.execute("PRAGMA synchronous = OFF")
        with con:
            for t in tables:
                name, n = t["name"], len(t["vertex_ids"])
                con.execute(
                    "UPDATE gpkg_ogr_contents SET feature_count = ? WHERE lower(table_name) = "
                    "lower(?)",
                    (n, name),
                )
                con.execute("DELETE FROM sqlite_sequence WHERE name = ?", (name,))
                con.execute("INSERT INTO sqlite_sequence (name, seq) VALUES (?, ?)", (name, n))
                minx, miny, maxx, maxy = (float(v) for v in t["extent"])
                con.execute(
                    "UPDATE gpkg_contents SET min_x = ?, min_y = ?, max_x = ?, max_y = ?, "
                    "last_change = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') "
                    "WHERE lower(table_name) = lower(?)",
                    (minx, miny, maxx, maxy, name),
                )
            for t, index in zip(tables, indexes, strict=True):
                if index is None:
                    continue
                rtree = rtrees[t["name"]][0]
                blobs, parents = index
                con.execute(
                    f'UPDATE "{rtree}_node" SET data = ? WHERE nodeno = 1', (blobs[0].tobytes(),)
                )
                con.executemany(
                    f'INSERT INTO "{rtree}_node" (nodeno, data) VALUES (?, ?)',
                    ((q + 1, blobs[q].tobytes()) for q in range(1, len(blobs))),
                )
                con.executemany(
                    f'INSERT INTO "{rtree}_parent" (nodeno, parentnode) VALUES (?, ?)',
                    parents.tolist(),
                )
    finally:
        con.close()


def check_complete(path, features: dict[str, int]) -> None:
    """Raise :class:`OutputError` unless the GeoPackage at ``path`` is whole.

    GDAL can fail to write a layer without telling (a full disk while it creates or fills a
    table): so every layer of ``features`` (name -> feature count) must be there with its
    count, no SQLite journal may be left (an unfinished transaction), and the file must be as
    long as its header says.
    """
    path = os.fspath(path)
    incomplete = OutputError(f"cannot write {path}: the file came out incomplete")
    if any(os.path.exists(path + s) for s in ("-journal", "-wal")):
        raise incomplete
    with open(path, "rb") as fh:
        header = fh.read(100)
    if len(header) < 100 or header[:16] != b"SQLite format 3\x00":
        raise incomplete
    page_size = int.from_bytes(header[16:18], "big")
    page_size = 65536 if page_size == 1 else page_size
    n_pages = int.from_bytes(header[28:32], "big")
    # the page count in the header is valid when its "version-valid-for" is the change counter
    if header[92:96] == header[24:28] and os.path.getsize(path) != n_pages * page_size:
        raise incomplete
    from urllib.parse import quote

    con = sqlite3.connect(f"file:{quote(path)}?mode=ro", uri=True)
    try:
        for name, n in features.items():
            row = con.execute(
                "SELECT feature_count FROM gpkg_ogr_contents WHERE lower(table_name) = lower(?)",
                (name,),
            ).fetchone()
            if row is None or row[0] != n:
                raise incomplete
            if n < 100_000 and con.execute(f'SELECT count(*) FROM "{name}"').fetchone()[0] != n:
                raise incomplete
    except sqlite3.DatabaseError:
        raise incomplete from None
    finally:
        con.close()
