"""The cells a tile loads first, chosen from the index so that its first triangulation is
usually the one its certificate accepts (:mod:`tinbuild.collection.tile`).

- **The window**: every cell (holding points) whose square meets the core grown by the buffer
  (``auto``: :data:`tinbuild.collection.plan.AUTO_SPACINGS` point spacings around the core).
- **Across empty ground** (``auto``): a lake, a building with no ground return, a bay of the
  outline -- index cells without a point, inside the collection's hull, 4-connected to an empty
  cell of the window -- is crossed by long triangles whose circles reach its far shore: the
  cells holding points around such an empty region are loaded too, within :data:`REACH`
  buffers of the core.
- **Along the hull** (``auto``): the one run's triangles along the collection's convex hull are
  long slivers between hull vertices that may lie far from the core: the cells within a buffer
  of each edge of the collection's hull (exact: :attr:`tinbuild.collection.index.Store.hull`)
  that passes within a buffer of the core are loaded too, its two vertices with them.

Whatever this misses, the certificate names and the tile loads; these rules only save
triangulations.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["first_cells"]

#: How far (in buffers) the empty ground around a core is followed for its shores.
REACH = 16.0


def _span_cells(grid, count2d, span) -> np.ndarray:
    i0, j0, i1, j1 = span
    jj, ii = np.nonzero(count2d[j0 : j1 + 1, i0 : i1 + 1])
    return (jj + j0).astype(np.int64) * grid.nx + (ii + i0)


def _shores(store, count2d, core, buffer) -> np.ndarray:
    """The cells holding points around the empty regions (inside the hull) that reach the
    window, within ``REACH`` buffers of the core."""
    import shapely

    from tinbuild.kernels.cells import flood
    from tinbuild.ownership import grow

    g = store.grid
    i0, j0, i1, j1 = g.span(grow(core, REACH * buffer))
    sub = count2d[j0 : j1 + 1, i0 : i1 + 1]
    empty = sub == 0
    if not empty.any() or not store.hull:
        return np.empty(0, np.int64)
    jj, ii = np.nonzero(empty)
    cx = g.x0 + (ii + i0 + 0.5) * g.size
    cy = g.y0 + (jj + j0 + 0.5) * g.size
    hull = shapely.MultiPoint(store.hull).convex_hull
    inside = np.zeros_like(empty)
    inside[jj, ii] = shapely.contains_xy(hull, cx, cy)
    w0, v0, w1, v1 = g.span(grow(core, buffer))
    seeds = np.zeros(sub.shape, np.uint8)
    seeds[v0 - j0 : v1 - j0 + 1, w0 - i0 : w1 - i0 + 1] = 1
    reached = flood(inside.astype(np.uint8), seeds).astype(bool)
    if not reached.any():
        return np.empty(0, np.int64)
    near = reached.copy()  # the 8 neighbours of the reached cells
    near[1:] |= reached[:-1]
    near[:-1] |= reached[1:]
    near[:, 1:] |= near[:, :-1].copy()
    near[:, :-1] |= near[:, 1:].copy()
    jj, ii = np.nonzero(near & ~empty)
    return (jj + j0).astype(np.int64) * g.nx + (ii + i0)


def _along_hull(store, count2d, core, buffer) -> np.ndarray:
    """The cells holding points within ``buffer`` of an edge of the index's hull that passes
    within ``buffer`` of the core."""
    import shapely

    g = store.grid
    ring = np.asarray(store.hull, dtype=np.float64)
    if len(ring) < 2:
        return np.empty(0, np.int64)
    ring = np.concatenate([ring, ring[:1]])  # closed
    box = shapely.box(*core)
    out = []
    for a, b in zip(ring[:-1], ring[1:], strict=True):
        edge = shapely.LineString([a, b])
        if shapely.distance(edge, box) > buffer:
            continue
        n = max(2, math.ceil(float(np.hypot(*(b - a))) / (0.5 * g.size)) + 1)
        t = np.linspace(0.0, 1.0, n)[:, None]
        xy = a + t * (b - a)
        for x, y in xy:
            out.append(_span_cells(g, count2d, g.span((x - buffer, y - buffer,
                                                       x + buffer, y + buffer))))  # fmt: skip
    if not out:
        return np.empty(0, np.int64)
    return np.unique(np.concatenate(out))


def first_cells(store, core, buffer: float, auto: bool) -> tuple[np.ndarray, tuple]:
    """``(cells, square)``: the cells (holding points) a tile of ``core`` loads first, and the
    union of the squares of the window's cells (every cell meeting it is loaded)."""
    from tinbuild.ownership import grow

    g = store.grid
    count2d = np.asarray(store.count).reshape(g.ny, g.nx)
    span = g.span(grow(core, buffer))
    cells = [_span_cells(g, count2d, span)]
    if auto:
        cells.append(_shores(store, count2d, core, buffer))
        cells.append(_along_hull(store, count2d, core, buffer))
    return np.unique(np.concatenate(cells)), g.square(*span)
