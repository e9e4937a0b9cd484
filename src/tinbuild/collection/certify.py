"""The certificate that a tile equals one run over the whole collection in its core.

A tile loads the points of a set of index cells (:mod:`tinbuild.collection.index`: every point
of a loaded cell, none of the others), triangulates them and writes only its core ``C`` (a
half-open box; what it owns: :mod:`tinbuild.ownership`). Let ``Cm`` be ``C`` grown by a tiny
margin. The tile is *certified* when

1. no point of the collection that the tile did not load lies in the closed circumdisc of a
   triangle of its TIN that meets ``Cm`` (exactly: :func:`tinbuild.kernels.cells.touching`)
   but strictly beyond a side of the triangle that is a breakline (hidden from it), and
2. no such point lies strictly beyond an edge of the TIN's convex hull *facing* the core: one
   that a point of ``Cm`` inside the collection's hull ``G`` lies strictly beyond (``G`` is
   exact, :attr:`tinbuild.collection.index.Store.hull`; the test takes a polygon a hair larger
   than ``Cm`` clipped to ``G``, :func:`in_hull`, so it only errs towards "facing").

Then the triangles that touch the core are exactly those of the one-TIN run: by 1 each is
Delaunay in the whole collection (its closed disc holds no other point; cocircular points on
its circle were all loaded, and every run breaks such ties the same way,
:mod:`tinbuild.kernels.ties`), and by 2 the part of ``C`` inside ``G`` lies in the tile's hull
(an edge of it with a point of ``C`` and ``G`` beyond it would have a point of the collection
beyond it), so the tile's triangles cover all of the one run's triangles at the core: these
lie in ``G``.
The tile's owned triangles and its DEM cells (values from the canonical vertex order,
:mod:`tinbuild.kernels.raster`) are then bit-identical to the one run's.

The index decides both without reading a point where it can: a cell that holds no point, or
whose points' bounding box a disc (or half-plane) cannot reach, holds no point that breaks 1 (or
2). :func:`certify` asks the index which cells, not loaded, a disc or facing half-plane may reach
(a floating-point distance with a margin that errs only towards "may reach", exact orientation
tests for the half-planes: :mod:`tinbuild.kernels.cells`); discs inside the square of cells the
tile loaded whole are not asked at all. :meth:`Certificate.check` then tests the points of those
cells exactly (in-circle >= 0, orientation < 0): a tile whose named cells hold no such point is
certified as it is; otherwise the tile loads them and triangulates again
(:mod:`tinbuild.collection.tile`), until it is certified -- the loaded set grows each time, so it
ends. With no triangle meeting ``Cm`` and no point beyond a facing edge, the one run has no
triangle there either: the tile is certified *empty*.

With breaklines the TIN is the constrained Delaunay triangulation: a triangle is the one run's
when no breakline crosses it and no point it can see (a segment from its interior to the point
crosses no breakline) lies in its circumdisc. The tile holds every breakline piece that comes
near those discs (:func:`tinbuild.collection.tile._lines_certified`), so none crosses them, and
1 counts every point in the disc but those beyond a breakline side of the triangle: the points
of the disc beyond that chord are hidden from the whole triangle (any segment between them and
the triangle's interior crosses the chord's open interior). Points hidden otherwise still count:
the certificate errs only towards "not certified", and the tile then loads them.

What the other options add (the trimming's reach) is certified by their own pieces
(:mod:`tinbuild.collection.plan`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tinbuild.ownership import grow

__all__ = ["Certificate", "certify"]

EPS = 2.0**-52


@dataclass
class Certificate:
    """What :func:`certify` found and :meth:`check` decided.

    ``touching``: triangles that meet the core (0: empty); ``asked``: of those,
    the discs that reach beyond the square the tile loaded whole (asked of the index);
    ``facing``: hull edges facing the core; ``cells``: the cells (not loaded) those discs and
    facing half-planes may reach, ``distance`` from the core to each (to their points' box);
    after :meth:`check` of some of them: ``checked`` points, ``triangles`` and ``edges`` the
    discs and half-planes that hold one, ``bad`` the cells those are in.
    """

    touching: int = 0
    asked: int = 0
    facing: int = 0
    no_tin: bool = False
    cells: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    distance: np.ndarray = field(default_factory=lambda: np.empty(0))
    checked: int = 0
    triangles: int = 0
    edges: int = 0
    bad: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    _done: np.ndarray = field(default=None, repr=False)  # per cell of `cells`: checked
    _disc_pairs: np.ndarray = field(default=None, repr=False)
    _edge_pairs: np.ndarray = field(default=None, repr=False)
    _tri: tuple = field(default=None, repr=False)
    _pair_of: np.ndarray = field(default=None, repr=False)
    _edge: tuple = field(default=None, repr=False)

    @property
    def unchecked(self) -> int:
        return 0 if self._done is None else int(np.count_nonzero(~self._done))

    @property
    def certified(self) -> bool:
        return not (self.no_tin or self.unchecked or len(self.bad))

    @property
    def empty(self) -> bool:
        return self.touching == 0

    def rings(self, first: float) -> list:
        """:attr:`cells` in bands of distance from the core -- up to ``first``, then each band
        twice as far -- nearest first."""
        if not len(self.cells):
            return []
        band = np.zeros(len(self.cells), np.int64)
        far = self.distance > first
        with np.errstate(divide="ignore"):
            band[far] = np.ceil(np.log2(self.distance[far] / first)).astype(np.int64)
        return [self.cells[band == b] for b in np.unique(band)]

    def check(self, rows: np.ndarray, cell: np.ndarray) -> np.ndarray:
        """Test exactly the points ``rows`` (x, y first; of some of :attr:`cells`, sorted by
        their ``cell``: :meth:`tinbuild.collection.index.Store.points_of`) against the discs
        and half-planes that named their cells; returns the cells that hold a point breaking
        the certificate (also added to :attr:`bad`)."""
        from tinbuild.kernels.cells import disc_conflicts, edge_conflicts

        given = np.unique(cell)
        starts = np.append(np.searchsorted(cell, given, side="left"), len(cell)).astype(np.int64)
        px, py = np.ascontiguousarray(rows[:, 0]), np.ascontiguousarray(rows[:, 1])
        self.checked += len(rows)
        bad = []
        for pairs, what, test in ((self._disc_pairs, self._tri, disc_conflicts),
                                  (self._edge_pairs, self._edge, edge_conflicts)):  # fmt: skip
            if pairs is None or not len(pairs):
                continue
            sel = np.flatnonzero(np.isin(pairs[:, 1], given))
            mine = pairs[sel]
            hits = test(*what, mine, starts, given, px, py) if len(mine) else np.zeros(0, int)
            hit = mine[hits > 0]
            bad.append(hit[:, 1])
            if test is disc_conflicts:
                self.triangles += len(np.unique(self._pair_of[sel][hits > 0]))
            else:
                self.edges += len(np.unique(hit[:, 0]))
        self._done[np.searchsorted(self.cells, given)] = True
        bad = np.unique(np.concatenate(bad)) if bad else np.empty(0, np.int64)
        self.bad = np.union1d(self.bad, bad)
        return bad

    def reason(self) -> str:
        """Why the tile is not certified, in words ("" when it is)."""
        parts = []
        if self.no_tin:
            parts.append("its points hold no triangle near the core")
        if self.triangles:
            parts.append(f"the circles of {self.triangles} triangle(s) at the core hold points "
                         "it did not load")  # fmt: skip
        if self.edges:
            parts.append(f"{self.edges} hull edge(s) facing the core have points it did not "
                         "load beyond them")  # fmt: skip
        if len(self.bad):
            parts[-1] += f" ({len(self.bad)} cell(s) of the index)"
        if self.unchecked:
            parts.append(f"{self.unchecked} cell(s) its circles and hull may reach are not "
                         "checked")  # fmt: skip
        return "; ".join(parts)

    def as_dict(self) -> dict:
        return {"certified": self.certified, "empty": self.empty, "touching": self.touching,
                "asked": self.asked, "facing": self.facing, "cells": len(self.cells),
                "checked": self.checked, "triangles": self.triangles, "edges": self.edges,
                "bad_cells": len(self.bad)}  # fmt: skip


def _margin(core) -> float:
    x0, y0, x1, y1 = core
    scale = max(abs(x0), abs(y0), abs(x1), abs(y1), x1 - x0, y1 - y0)
    return max(1e-9 * max(x1 - x0, y1 - y0), 8 * EPS * scale)


def _corners(box) -> np.ndarray:
    x0, y0, x1, y1 = box
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def in_hull(box, hull) -> np.ndarray:
    """(k, 2): the vertices of a convex polygon that holds the part of ``box`` inside the
    convex polygon ``hull`` (CCW vertices; empty: no clipping): the box clipped by each hull
    edge's half-plane moved outwards by a margin far above the rounding of the clipping, so
    that it never loses a point of the true intersection (no vertex: they surely miss)."""
    poly = _corners(box)
    ring = np.asarray(hull, dtype=np.float64).reshape(-1, 2)
    if len(ring) < 3 or not len(poly):
        return poly
    scale = max(float(np.abs(ring).max()), float(np.abs(poly).max()), 1.0)
    delta = 1e-9 * scale
    for a, b in zip(ring, np.roll(ring, -1, axis=0), strict=True):
        d = b - a
        norm = float(np.hypot(*d))
        if not norm > 0.0:
            continue
        side = (d[0] * (poly[:, 1] - a[1]) - d[1] * (poly[:, 0] - a[0])) / norm + delta
        keep = side >= 0.0
        if keep.all():
            continue
        if not keep.any():
            return np.empty((0, 2))
        out = []
        for k in range(len(poly)):
            p, q, sp, sq = poly[k], poly[(k + 1) % len(poly)], side[k], side[(k + 1) % len(poly)]
            if sp >= 0.0:
                out.append(p)
            if (sp >= 0.0) != (sq >= 0.0):
                out.append(p + (q - p) * (sp / (sp - sq)))
        poly = np.asarray(out)
    return poly


def certify(tin, core, store, loaded, square=None, extra=None, sides=None) -> Certificate:
    """The :class:`Certificate` of a tile's TIN (``tin``: points, triangles, hull_table; None
    when the tile's points hold no TIN) for its ``core``: the cells of the ``store``'s index
    that may break it (``loaded``: uint8 per cell, 1 for the cells the tile loaded; ``square``:
    a box every cell meeting which is loaded, whose discs need no question). ``extra`` (T,)
    uint8 and ``sides`` ((m, 2) point ids ``u, v`` of hull edges): more triangles whose discs
    must hold no point the tile did not load, and hull edges that must have none beyond them
    (what an option's outcome at the core depends on: the concavity peel's reach). Check the
    points of ``Certificate.cells`` with :meth:`Certificate.check`."""
    from tinbuild.kernels.cells import cells_reached, discs_to_ask, touching
    from tinbuild.kernels.certify import facing_hull_edges

    box = grow(core, _margin(core))
    if tin is None or len(tin.triangles) == 0:
        return Certificate(no_tin=True)
    points = np.ascontiguousarray(tin.points[:, :2], dtype=np.float64)
    px, py = np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1])
    triangles = np.ascontiguousarray(tin.triangles, dtype=np.int32)
    inf = np.inf
    square = np.asarray(square if square is not None else (inf, inf, -inf, -inf), np.float64)
    mask = touching(px, py, triangles, np.asarray(box, np.float64))
    cert = Certificate(touching=int(np.count_nonzero(mask)))
    if extra is not None:
        mask |= extra
    _, ask, X, Y, reach = discs_to_ask(px, py, triangles, mask, square)
    cert.asked = len(ask)
    pyramid = (np.asarray(store.boxes), np.asarray(store.offs, np.int64),
               np.asarray(store.widths, np.int64), np.asarray(store.heights, np.int64))  # fmt: skip
    found = []
    if len(ask):
        queries = np.column_stack([X, Y, reach, np.full(len(ask), np.nan)])
        pairs = cells_reached(*pyramid, loaded, queries)
        cert._pair_of = ask[pairs[:, 0]]  # the triangle of each pair
        t = triangles[cert._pair_of]
        pairs[:, 0] = np.arange(len(pairs))  # one row of corners a pair
        cert._tri = (np.ascontiguousarray(px[t]), np.ascontiguousarray(py[t]),
                     _walls(tin, cert._pair_of))  # fmt: skip
        cert._disc_pairs = pairs
        found.append(pairs[:, 1])
    hull = np.ascontiguousarray(tin.hull_table, dtype=np.int64)
    facing = facing_hull_edges(points, hull, in_hull(box, store.hull))
    cert.facing = len(facing)
    uv = np.column_stack([hull[facing, 1], hull[facing, 2]])
    if sides is not None and len(sides):
        uv = np.unique(np.concatenate([uv, np.asarray(sides, np.int64)]), axis=0)
    if len(uv):
        queries = np.column_stack([points[uv[:, 0]], points[uv[:, 1]]])
        pairs = cells_reached(*pyramid, loaded, queries)
        cert._edge = (np.ascontiguousarray(queries[:, [0, 2]]),
                      np.ascontiguousarray(queries[:, [1, 3]]))  # fmt: skip
        cert._edge_pairs = pairs
        found.append(pairs[:, 1])
    cert.cells = np.unique(np.concatenate(found)) if found else np.empty(0, np.int64)
    cert._done = np.zeros(len(cert.cells), dtype=bool)
    cert.distance = _distance(np.asarray(store.boxes)[cert.cells], core)
    return cert


def _walls(tin, triangles) -> np.ndarray:
    """(k, 3) uint8: which sides of ``triangles`` are breakline edges (zeros without any)."""
    cons = tin._edge_constraint
    if cons is None or not np.any(cons):
        return np.zeros((len(triangles), 3), np.uint8)
    return np.ascontiguousarray((np.asarray(cons)[tin.triangle_table[triangles]] > 0)
                                .astype(np.uint8))  # fmt: skip


def _distance(boxes: np.ndarray, core) -> np.ndarray:
    """The distance from the box ``core`` to each of ``boxes`` (0 where they meet)."""
    x0, y0, x1, y1 = core
    dx = np.maximum(np.maximum(boxes[:, 0] - x1, x0 - boxes[:, 2]), 0.0)
    dy = np.maximum(np.maximum(boxes[:, 1] - y1, y0 - boxes[:, 3]), 0.0)
    return np.hypot(dx, dy)
