"""Blocks of a lattice: the simplification's fixed partition, so that tiles compute it alone.

A raster's cell centres lie on a lattice (:class:`Lattice`: a centre, the cell sizes). Its
*block lines* are the columns and rows of centres whose index, counted in cells from x = 0
(y = 0), is a multiple of the block size B (:data:`BLOCK_CELLS`); a *block* is the closed
rectangle between two consecutive block lines each way. :func:`blocked_greedy` simplifies
each piece of a block line alone (1-D greedy insertion along its profile, between the
block's corners: :func:`tinbuild.kernels.simplify.line_keep`), then each block alone (2-D
greedy insertion, Garland and Heckbert, from the block's hull and its lines' kept points;
the lines' other points are left to the 1-D step). The TIN is the constrained Delaunay TIN
of the kept points with the kept line points joined along the lines
(:mod:`tinbuild.simplification`). Each block's outcome depends on the block's points alone,
so a tile that computes the blocks meeting its core has the very triangles of the one run
there (:mod:`tinbuild.collection.tile`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tinbuild._jit import carry, in_parallel
from tinbuild.errors import DegenerateInputError, InputError

__all__ = ["BLOCK_CELLS", "Lattice", "block_range", "blocked_greedy", "open_blocks"]

#: The block size B, in cells (1-D lines and 2-D blocks; measured in docs/architecture.md).
BLOCK_CELLS = 64

#: Blocks handed to the threads at a time (their rows alive together; the results, in block
#: order, are the same on any number of threads).
BATCH = 64


@dataclass(frozen=True)
class Lattice:
    """A north-up lattice of cell centres: the centre ``(x0, y0)`` of one cell (the first
    raster's first), the cell sizes ``dx``, ``dy`` (> 0), and the block size in cells."""

    x0: float
    y0: float
    dx: float
    dy: float
    size: int = BLOCK_CELLS

    def _offset(self, c: float, d: float) -> int:
        # (a cell's index counted from 0: robust for centres at k + 0.5 cells and at k cells)
        return int(math.floor(c / d + 0.25))

    def indices(self, xy) -> tuple | None:
        """``(i, j)`` int64: each point's column and row, counted from x = 0 and y = 0 in
        cells; None if a point is not on the lattice (a millionth of a cell off)."""
        u = (xy[:, 0] - self.x0) / self.dx
        v = (xy[:, 1] - self.y0) / self.dy
        i, j = np.rint(u), np.rint(v)
        if len(u) and max(float(np.abs(u - i).max()), float(np.abs(v - j).max())) > 1e-6:
            return None
        return (i.astype(np.int64) + self._offset(self.x0, self.dx),
                j.astype(np.int64) + self._offset(self.y0, self.dy))  # fmt: skip

    def x_of(self, i) -> float:
        return self.x0 + (i - self._offset(self.x0, self.dx)) * self.dx

    def y_of(self, j) -> float:
        return self.y0 + (j - self._offset(self.y0, self.dy)) * self.dy


def block_range(lat: Lattice, core) -> tuple:
    """``(i0, j0, i1, j1)``: the lattice indices (closed) of the blocks whose closed rectangle
    meets the closed box ``core`` (a block more where a block line is within a millionth of a
    cell of the box: harmless, the block is whole)."""
    b = lat.size
    off_x, off_y = lat._offset(lat.x0, lat.dx), lat._offset(lat.y0, lat.dy)
    u0 = (core[0] - lat.x0) / lat.dx + off_x
    u1 = (core[2] - lat.x0) / lat.dx + off_x
    v0 = (core[1] - lat.y0) / lat.dy + off_y
    v1 = (core[3] - lat.y0) / lat.dy + off_y
    kx0, kx1 = math.ceil((u0 - 1e-6) / b) - 1, math.floor((u1 + 1e-6) / b)
    ky0, ky1 = math.ceil((v0 - 1e-6) / b) - 1, math.floor((v1 + 1e-6) / b)
    return kx0 * b, ky0 * b, (kx1 + 1) * b, (ky1 + 1) * b


def open_blocks(i, j, lat: Lattice, rng, ext) -> str | None:
    """The first block of ``rng`` (line indices i0, j0, i1, j1, :func:`block_range`) that is
    not closed, as a text, or None: a block is closed when every cell of its four sides, cut
    to ``ext`` (the collection's extent as lattice indices ``((i0, i1), (j0, j1))``),
    holds a point (``i``, ``j``: the loaded points' indices). The sides are then the lines'
    constrained edges or the collection's hull, and the block's triangles its own."""
    b = lat.size
    i0, j0, i1, j1 = rng
    (gi0, gi1), (gj0, gj1) = (int(ext[0][0]), int(ext[0][1])), (int(ext[1][0]), int(ext[1][1]))
    have = np.zeros((i1 - i0 + 1, j1 - j0 + 1), bool)
    inside = (i >= i0) & (i <= i1) & (j >= j0) & (j <= j1)
    have[i[inside] - i0, j[inside] - j0] = True
    for kx in range(i0 // b, i1 // b):
        for ky in range(j0 // b, j1 // b):
            ia, ib = max(kx * b, gi0), min((kx + 1) * b, gi1)
            ja, jb = max(ky * b, gj0), min((ky + 1) * b, gj1)
            if ia >= ib or ja >= jb:
                continue  # (outside the collection, or a single line of it)
            sides = (
                have[ia - i0, ja - j0 : jb - j0 + 1],
                have[ib - i0, ja - j0 : jb - j0 + 1],
                have[ia - i0 : ib - i0 + 1, ja - j0],
                have[ia - i0 : ib - i0 + 1, jb - j0],
            )
            if not all(side.all() for side in sides):
                return f"[{ia}, {ib}] x [{ja}, {jb}]"
    return None


def _lines(pts, i, j, size: int, tol: float):
    """The block lines' 1-D greedy: (kept (n,) uint8, segments (S, 2) of point rows joining
    consecutive kept points along each piece)."""
    from tinbuild.kernels import simplify as ks

    n = len(pts)
    keep = np.zeros(n, np.uint8)
    segs = []
    col = np.flatnonzero(i % size == 0)  # rows sorted by (x, y): by (i, j) already
    row = np.flatnonzero(j % size == 0)
    row = row[np.lexsort((i[row], j[row]))]
    for rows, a, b, t in ((col, i, j, 1), (row, j, i, 0)):
        if not len(rows):
            continue
        members, start = ks.line_pieces(a[rows], b[rows], size)
        sub = np.zeros(len(rows), np.uint8)
        ks.line_keep(np.ascontiguousarray(pts[rows, t]), np.ascontiguousarray(pts[rows, 2]),
                     members, start, float(tol), sub)  # fmt: skip
        keep[rows[sub == 1]] = 1
        piece = np.repeat(np.arange(len(start) - 1), np.diff(start))
        on = sub[members] == 1
        m, p = members[on], piece[on]
        same = p[1:] == p[:-1]
        segs.append(np.column_stack([rows[m[:-1][same]], rows[m[1:][same]]]))
    seg = np.concatenate(segs) if segs else np.empty((0, 2), np.int64)
    return keep, seg.astype(np.int64)


def _block_rows(key, i_all, span: int, i0: int, i1: int, j0: int, j1: int, jmin: int):
    """The rows (sorted) of the points with i in [i0, i1] and j in [j0, j1]: ``key`` is the
    sorted (i - imin) * span + (j - jmin) of every point, ``i_all`` the present columns."""
    cols = i_all[(i_all >= i0) & (i_all <= i1)]
    if not len(cols):
        return np.empty(0, np.int64)
    j0, j1 = max(j0, jmin), min(j1, jmin + span - 1)  # (else the range runs into a column)
    if j0 > j1:
        return np.empty(0, np.int64)
    base = (cols - i_all[0]) * span - jmin
    lo = np.searchsorted(key, base + j0, side="left")
    hi = np.searchsorted(key, base + j1, side="right")
    counts = hi - lo
    shift = np.repeat(lo - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
    return shift + np.arange(int(counts.sum()), dtype=np.int64)


def blocked_greedy(pts, scale: float, lat: Lattice, forced, tol: float, threads, steps):
    """The kept points of the blocked simplification of ``pts`` (distinct, scan-line order)
    within ``tol``: ``(ranked rows, line segments)`` (the lines' kept points and ``forced``
    first, then each block's insertions, block by block), or None if the points are not on
    the lattice. ``steps``: (initial, layout) of :mod:`tinbuild.simplification`; ``threads``:
    the blocks on up to this many threads (None: :func:`tinbuild._jit.threads`; the greedy
    kernel releases the GIL), the same result on any number."""
    from tinbuild.kernels import simplify as ks

    _initial, _layout = steps
    ij = lat.indices(pts)
    if ij is None:
        return None
    i, j = ij
    b = lat.size
    keep, seg = _lines(pts, i, j, b, tol)
    online = (i % b == 0) | (j % b == 0)
    forced_mask = keep.astype(bool)
    forced_mask[forced] = True
    jmin, span = int(j.min()), int(j.max() - j.min()) + 1
    i_all = np.unique(i)
    key = (i - i_all[0]) * span + (j - jmin)
    out = [np.flatnonzero(forced_mask)]

    def one(rows):
        return _block(pts[rows], scale, rows, forced_mask[rows], online[rows], tol, ks,
                      _initial, _layout)  # fmt: skip

    todo = []
    for kx in range(int(i.min()) // b, int(i.max()) // b + 1):
        for ky in range(jmin // b, int(j.max()) // b + 1):
            rows = _block_rows(key, i_all, span, kx * b, (kx + 1) * b, ky * b, (ky + 1) * b,
                               jmin)  # fmt: skip
            if len(rows) < 3 or i[rows[0]] == i[rows[-1]]:  # (rows sorted by i)
                continue  # (a block of one line: the 1-D step did it)
            jr = j[rows]
            if jr.min() == jr.max():
                continue
            todo.append((rows,))
            if len(todo) == BATCH:
                out += in_parallel(carry(one), todo, threads)
                todo = []
    out += in_parallel(carry(one), todo, threads)
    ranked = np.concatenate(out)
    _, first = np.unique(ranked, return_index=True)
    return ranked[np.sort(first)], seg


def _block(sub, scale, rows, forced, online, tol, ks, initial, layout):
    """One block's greedy insertion: the rows it inserts (its hull's corners included)."""
    lay = layout(sub, scale)
    try:
        init, tv0, nb0 = initial(sub, lay, np.flatnonzero(forced), 1)  # (small: one thread)
    except DegenerateInputError:  # (all collinear: nothing to insert in two dimensions)
        return np.empty(0, np.int64)
    vert = np.zeros(len(sub), np.uint8)
    vert[lay.rows(init)] = 1
    vert[lay.rows(np.flatnonzero(online))] = 1  # (the lines' points: the 1-D step's)
    order = np.empty(len(sub), np.int64)
    status, inserted, _, _, _ = ks.greedy(lay.pts, lay.pid, lay.sx0, lay.sx1, lay.start, tv0,
                                          nb0, vert, tol, tol, 1 << 62, lay.zspan,
                                          order)  # fmt: skip
    if status == ks.BAD_INSERT:
        raise InputError("simplification: a point was not in its triangle (please report this)")
    return rows[np.concatenate([init, lay.pid[order[:inserted]]])]
