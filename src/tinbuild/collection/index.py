"""The global structure of a collection: where its points are, built in the pass that reads every
point once (:mod:`tinbuild.collection.bins`), and read by every tile.

The *index* is a grid of square cells over the collection's extent, each about
:data:`CELL_POINTS` points at the collection's mean density (the cell size is fixed by the plan:
:meth:`CellGrid.of`), with each cell's point count and the tight bounding box of its points, and
above it a pyramid of boxes (each the union of 2 x 2 boxes below) that the certificate's
questions walk from the top (:func:`tinbuild.kernels.cells.cells_reached`). The points
themselves are in *blocks* of :data:`BLOCK_SIDE` x :data:`BLOCK_SIDE` cells: one raw file per
block and input (``b{block}.{input}.bin``: little-endian float64 rows of the store's columns,
``x y z`` and the extras some options need), each input's points in file order. A tile reads the
points of any set of cells (:meth:`Store.points`): its first window, and every cell its
certificate names.

Within a cell the points keep the one run's order -- the inputs in their order, each in file
order -- since a cell lies in one block and a block's files are read in input order: points
with equal x, y share a cell, so the duplicate rule keeps the same point as the one run.

Everything a tile needs is in the folder, named by a :class:`Store` (small, picklable): a tile
in another process, or on a Dask worker that sees the folder at the same path, opens the arrays
memory-mapped and reads only the pages its questions touch.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["BLOCK_SIDE", "CELL_POINTS", "CellGrid", "Store"]

#: Points a cell holds at the collection's mean density (its side: sqrt(32) ~ 5.7 spacings).
CELL_POINTS = 32

#: Cells a block has on a side (a block: about 8,000 points at the mean density).
BLOCK_SIDE = 16

#: Cells at the most in the index (160 MB, its pyramid 53 MB more): a collection of more than
#: 134 million points gets cells of more points.
MAX_CELLS = 1 << 22


@dataclass(frozen=True)
class CellGrid:
    """The index grid: cell (i, j) is ``[x0 + i size, x0 + (i + 1) size) x [y0 + j size, ...)``,
    numbered ``j nx + i``; blocks of ``side`` x ``side`` cells, numbered alike."""

    x0: float
    y0: float
    size: float
    nx: int
    ny: int
    side: int = BLOCK_SIDE

    @classmethod
    def of(cls, extent, points: int) -> CellGrid:
        """The grid of a collection of ``points`` points over ``extent`` (xmin, ymin, xmax,
        ymax): cells of about :data:`CELL_POINTS` points at its mean density."""
        x0, y0, x1, y1 = (float(v) for v in extent)
        w, h = max(x1 - x0, 0.0), max(y1 - y0, 0.0)
        area = w * h
        size = math.sqrt(area * CELL_POINTS / max(points, 1)) if area > 0 else max(w, h, 1.0)
        size = max(size, math.sqrt(area / MAX_CELLS) if area > 0 else 0.0, 1e-9 * max(w, h))
        nx = max(1, math.ceil(w / size)) if w > 0 else 1
        ny = max(1, math.ceil(h / size)) if h > 0 else 1
        return cls(x0, y0, size, nx, ny)

    @property
    def cells(self) -> int:
        return self.nx * self.ny

    @property
    def nbx(self) -> int:
        return -(-self.nx // self.side)

    @property
    def nby(self) -> int:
        return -(-self.ny // self.side)

    @property
    def blocks(self) -> int:
        return self.nbx * self.nby

    def ids(self, x, y) -> np.ndarray:
        """The cell of each point (:func:`tinbuild.kernels.cells.cell_ids`)."""
        from tinbuild.kernels.cells import cell_ids

        return cell_ids(np.ascontiguousarray(x, dtype=np.float64),
                        np.ascontiguousarray(y, dtype=np.float64), self.x0, self.y0,
                        self.size, self.nx, self.ny)  # fmt: skip

    def block_of(self, cells: np.ndarray) -> np.ndarray:
        j, i = np.divmod(np.asarray(cells, dtype=np.int64), self.nx)
        return (j // self.side) * self.nbx + i // self.side

    def span(self, box) -> tuple:
        """``(i0, j0, i1, j1)``: the cells (inclusive, clipped) whose squares meet the closed
        ``box``, one more on each side for rounding."""
        x0, y0, x1, y1 = box
        i0 = math.floor((x0 - self.x0) / self.size) - 1
        j0 = math.floor((y0 - self.y0) / self.size) - 1
        i1 = math.floor((x1 - self.x0) / self.size) + 1
        j1 = math.floor((y1 - self.y0) / self.size) + 1
        clip = lambda v, n: min(max(v, 0), n - 1)  # noqa: E731
        return clip(i0, self.nx), clip(j0, self.ny), clip(i1, self.nx), clip(j1, self.ny)

    def square(self, i0, j0, i1, j1) -> tuple:
        """The union of the squares of cells i0..i1 x j0..j1; a side at the grid's border is
        open to infinity (points beyond the grid belong to its border cells)."""
        s = self.size
        return (self.x0 + i0 * s if i0 > 0 else -math.inf,
                self.y0 + j0 * s if j0 > 0 else -math.inf,
                self.x0 + (i1 + 1) * s if i1 < self.nx - 1 else math.inf,
                self.y0 + (j1 + 1) * s if j1 < self.ny - 1 else math.inf)  # fmt: skip


def pyramid(boxes: np.ndarray, nx: int, ny: int) -> tuple:
    """``(all, offs, widths, heights)``: the cells' boxes (ncells, 4) and the levels above
    them, each box the union of 2 x 2 below, up to a single box; ``all`` holds every level,
    level ``l`` from row ``offs[l]``."""
    levels, widths, heights = [np.ascontiguousarray(boxes, dtype=np.float64)], [nx], [ny]
    while widths[-1] > 1 or heights[-1] > 1:
        w, h = widths[-1], heights[-1]
        b = levels[-1].reshape(h, w, 4)
        W, H = -(-w // 2), -(-h // 2)
        pad = np.empty((2 * H, 2 * W, 4))
        pad[..., :2], pad[..., 2:] = np.inf, -np.inf
        pad[:h, :w] = b
        q = pad.reshape(H, 2, W, 2, 4)
        up = np.empty((H, W, 4))
        up[..., :2] = q[..., :2].min(axis=(1, 3))
        up[..., 2:] = q[..., 2:].max(axis=(1, 3))
        levels.append(up.reshape(-1, 4))
        widths.append(W)
        heights.append(H)
    offs = np.cumsum([0] + [len(v) for v in levels[:-1]]).astype(np.int64)
    return (np.concatenate(levels), offs, np.asarray(widths, np.int64),
            np.asarray(heights, np.int64))  # fmt: skip


@dataclass(frozen=True)
class Store:
    """A batch's points and index in its folder (picklable: what a tile is handed).

    ``columns``: the names of each point row's values (``x``, ``y``, ``z``, then the extras:
    ``value``, ``seq``); ``parts``: (block, input) pairs that have a file; ``offs``,
    ``widths``, ``heights``: the pyramid's levels (``boxes.npy``); ``hull``: the convex hull of
    the cells' boxes (a ring of (x, y), CCW): no point lies outside it."""

    folder: str
    grid: CellGrid
    columns: tuple = ("x", "y", "z")
    crs: Any = None
    points: int = 0
    offs: tuple = ()
    widths: tuple = ()
    heights: tuple = ()
    hull: tuple = ()
    spacing: float = 0.0
    failed: tuple = ()  # (header bounds or None, error) of the inputs that could not be read
    value_fields: tuple = ()  # with a value column: where each input gave it from
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def _array(self, name: str) -> np.ndarray:
        a = self._cache.get(name)
        if a is None:
            a = self._cache[name] = np.load(os.path.join(self.folder, name + ".npy"),
                                            mmap_mode="r")  # fmt: skip
        return a

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_cache"] = {}
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)

    @property
    def count(self) -> np.ndarray:
        """(ncells,) int64 points per cell (memory-mapped)."""
        return self._array("count")

    @property
    def boxes(self) -> np.ndarray:
        """The pyramid's boxes (memory-mapped): the cells' first."""
        return self._array("boxes")

    def meets_hull(self, box) -> bool:
        """Whether the closed ``box`` meets the hull of the collection's cells."""
        import shapely

        if not self.hull:
            return False
        hull = shapely.MultiPoint(self.hull).convex_hull
        return bool(hull.intersects(shapely.box(*box)))

    def check_cells(self, cells) -> None:
        """An InputError naming an input that could not be read whose header bounds meet the
        box of one of ``cells`` (their points may be missing some of its)."""
        from tinbuild.errors import InputError

        b = np.asarray(self.boxes)[np.asarray(cells, dtype=np.int64)]
        for bounds, error in self.failed:
            if bounds is None or np.any(
                (b[:, 0] <= bounds[2])
                & (b[:, 2] >= bounds[0])
                & (b[:, 1] <= bounds[3])
                & (b[:, 3] >= bounds[1])
            ):
                raise InputError(error)  # fmt: skip

    def part_path(self, block: int, source: int) -> str:
        return os.path.join(self.folder, f"b{block:08d}.{source:06d}.bin")

    def parts_of(self, blocks) -> list:
        """The files of ``blocks`` (sorted), in block order and, within one, input order."""
        parts = self._array("parts")
        out = []
        for b in np.unique(np.asarray(blocks, dtype=np.int64)):
            lo, hi = np.searchsorted(parts[:, 0], [b, b + 1])
            out.extend((int(b), int(s)) for s in parts[lo:hi, 1])
        return out

    def points_of(self, cells, grouped: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """``(rows, cell)``: the points of ``cells`` ((m,) int64, any order), rows of the
        store's columns, and the cell of each row; ``grouped``: sorted by cell (stable: within
        a cell the one run's order, which they keep in any case)."""
        cells = np.unique(np.asarray(cells, dtype=np.int64))
        ncol = len(self.columns)
        if not len(cells):
            return np.empty((0, ncol)), np.empty(0, np.int64)
        if self.failed:
            self.check_cells(cells)
        pieces, ids = [], []
        for block, source in self.parts_of(self.grid.block_of(cells)):
            rows = np.fromfile(self.part_path(block, source), dtype="<f8").reshape(-1, ncol)
            cell = self.grid.ids(rows[:, 0], rows[:, 1])
            pos = np.searchsorted(cells, cell)
            keep = (pos < len(cells)) & (cells[np.minimum(pos, len(cells) - 1)] == cell)
            if keep.any():
                pieces.append(rows[keep])
                ids.append(cell[keep])
        if not pieces:
            return np.empty((0, ncol)), np.empty(0, np.int64)
        rows, cell = np.concatenate(pieces), np.concatenate(ids)
        if not grouped:
            return rows, cell
        order = np.argsort(cell, kind="stable")
        return np.ascontiguousarray(rows[order]), cell[order]
