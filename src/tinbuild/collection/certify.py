"""The certificate that a tile equals one big run in its core.

A tile is a *core* (a half-open box ``[xmin, xmax) x [ymin, ymax)``: the cores of a tiling
cover the plane without overlap) and a *window* (the core plus a buffer): the tile reads the
points inside the window (closed), triangulates them, and writes only its core.

Ownership (:func:`tinbuild.ownership.owned_triangles`)
    A triangle belongs to the tile whose core holds its centroid, computed from its three
    vertices sorted in (x, y) order as ``((a + b) + c) / 3`` per coordinate: the same triangle
    gives the same floats in every TIN (whatever its numbering or first vertex), so each
    triangle of the collection is written by exactly one tile. DEM cells belong to the tile
    whose core holds their centre (:func:`tinbuild.grid.core_window`).

The certificate (:func:`certify`)
    Let ``E`` be the collection's extent (the bounding box of all inputs; every point is in
    it), ``W`` the window, ``C`` the core grown by a tiny margin. The tile is *certified* when

    1. every triangle of its TIN whose bounding box meets ``C`` has its closed circumdisc,
       clipped to ``E``, inside ``W`` -- then every point of the collection in that disc was
       loaded, the disc holds none in its interior (the tile's TIN is Delaunay), so the
       triangle is Delaunay in the whole collection too;
    2. every edge of the TIN's convex hull that has a corner of ``C`` strictly beyond it has no
       corner of ``E`` minus ``W`` strictly beyond it (exact orientation tests) -- then no point
       of the collection lies beyond it, and the collection's hull meets ``C`` only where the
       tile's hull does.

    Then the triangles that touch the core are exactly those of the one-TIN run of the whole
    collection (2 gives that every triangle of the big run near ``C`` lies in the tile's hull;
    1 that each tile triangle there is one of them: cocircular points on its circle are all
    loaded, and every run breaks such ties the same way, :mod:`tinbuild.kernels.ties`), so
    the tile's owned triangles and its DEM cells (values from the canonical vertex order,
    :mod:`tinbuild.kernels.raster`) are bit-identical to the big run's. Test 1 is done in
    floating point with a margin that bounds the rounding of the circumcentre and radius
    (conservative: a triangle on the edge of certainty counts as uncertified, never the
    reverse). With no triangle meeting ``C``, 2
    alone proves that the big run has none there either: the tile is certified *empty*.

    It covers plain Delaunay TINs: breaklines, clip polygons and ``max_edge`` trimming reach
    beyond any buffer and are not certified (:mod:`tinbuild.collection.plan` refuses them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tinbuild.ownership import grow

__all__ = ["Certificate", "certify", "strips"]

EPS = 2.0**-52


def strips(extent, window) -> list[tuple]:
    """Closed boxes covering ``extent`` minus ``window`` (where unloaded points may be)."""
    ex0, ey0, ex1, ey1 = extent
    wx0, wy0, wx1, wy1 = window
    out = []
    if ex0 < wx0:
        out.append((ex0, ey0, min(wx0, ex1), ey1))
    if wx1 < ex1:
        out.append((max(wx1, ex0), ey0, ex1, ey1))
    mx0, mx1 = max(ex0, wx0), min(ex1, wx1)
    if mx0 <= mx1:
        if ey0 < wy0:
            out.append((mx0, ey0, mx1, min(wy0, ey1)))
        if wy1 < ey1:
            out.append((mx0, max(wy1, ey0), mx1, ey1))
    return out


def _corners(boxes) -> np.ndarray:
    pts = [(x, y) for x0, y0, x1, y1 in boxes for x in (x0, x1) for y in (y0, y1)]
    return np.array(pts, dtype=np.float64).reshape(-1, 2)


@dataclass
class Certificate:
    """What :func:`certify` found. ``certified``: the tile equals the big run in its core.

    ``touching``: triangles whose bounding box meets the core (the ones checked; 0: the tile is
    empty); ``open_discs``: of those, circumdiscs that may reach unloaded points,
    ``border_discs`` of those the ones that reach beyond the collection's extent (long thin
    triangles along its hull: only a window along the whole border could close them), and
    ``needed``: the buffer that would hold the others (inf if unknown); ``facing_hull`` /
    ``open_hull`` / ``inward_hull``:
    hull edges that face the core, of those the ones that unloaded points could lie beyond, and
    of those the ones that face a side where the window does not reach the collection's border
    yet (the others face the border: only a window along the whole border could close them).
    """

    touching: int = 0
    open_discs: int = 0
    border_discs: int = 0
    needed: float = 0.0
    facing_hull: int = 0
    open_hull: int = 0
    inward_hull: int = 0
    no_tin: bool = False

    @property
    def certified(self) -> bool:
        return not self.no_tin and not (self.open_discs or self.open_hull)

    @property
    def empty(self) -> bool:
        return self.touching == 0

    def next_buffer(self, buffer: float, cap: float, first: float):
        """The buffer to try after ``buffer`` (at most ``cap``; ``first``: the first one), or
        None: certified, or not worth a larger window. Open circles inside the extent: a
        buffer that holds them (at least twice this one); hull edges facing inwards, or no
        TIN: twice this one. Circles and hull edges that reach the collection's border are
        long thin triangles along the one-TIN run's convex hull, which only a window along the
        whole border could settle: for them the buffer doubles once (a slightly larger window
        often changes the tile's own hull there), not up to the cap."""
        if self.certified or buffer >= cap:
            return None
        grow = []
        if self.open_discs > self.border_discs:
            grow.append(max(2.0 * buffer, 1.01 * self.needed))
        if self.inward_hull or self.no_tin:
            grow.append(2.0 * buffer)
        border = self.border_discs or self.open_hull > self.inward_hull
        if border and buffer < 2.0 * first:
            grow.append(2.0 * buffer)
        nxt = min(max(grow, default=buffer), cap)
        return nxt if nxt > buffer else None

    def reason(self) -> str:
        """Why the tile is not certified, in words ("" when it is)."""
        parts = []
        if self.no_tin:
            parts.append("its window holds no triangle")
        if self.open_discs:
            parts.append(
                f"{self.open_discs} of the {self.touching} triangles at the core have circles "
                "reaching beyond the buffer"
                + (
                    f" ({self.border_discs} along the collection's border)"
                    if self.border_discs
                    else ""
                )  # fmt: skip
            )
        if self.open_hull:
            border = self.open_hull - self.inward_hull
            parts.append(
                f"{self.open_hull} hull edge(s) facing the core may have points beyond them "
                "outside the buffer"
                + (f" ({border} along the collection's border)" if border else "")
            )
        return "; ".join(parts)

    def as_dict(self) -> dict:
        return {
            "certified": self.certified,
            "empty": self.empty,
            "touching": self.touching,
            "open_discs": self.open_discs,
            "border_discs": self.border_discs,
            "facing_hull": self.facing_hull,
            "open_hull": self.open_hull,
            "inward_hull": self.inward_hull,
            "needed": self.needed if math.isfinite(self.needed) else None,
        }


def _margin(core) -> float:
    x0, y0, x1, y1 = core
    scale = max(abs(x0), abs(y0), abs(x1), abs(y1), x1 - x0, y1 - y0)
    return max(1e-9 * max(x1 - x0, y1 - y0), 8 * EPS * scale)


def _touching(points, triangles, box) -> np.ndarray:
    x0, y0, x1, y1 = box
    xs = np.ascontiguousarray(points[:, 0])[triangles]
    ys = np.ascontiguousarray(points[:, 1])[triangles]
    return np.flatnonzero(
        (xs.min(axis=1) <= x1) & (xs.max(axis=1) >= x0)
        & (ys.min(axis=1) <= y1) & (ys.max(axis=1) >= y0)
    )  # fmt: skip


def _needed(X, Y, reach, core, extent) -> float:
    """The buffer around ``core`` that holds these discs, clipped to ``extent``."""
    if len(X) == 0:
        return 0.0
    if not (np.isfinite(X).all() and np.isfinite(Y).all() and np.isfinite(reach).all()):
        return math.inf
    x0, y0 = np.maximum(X - reach, extent[0]), np.maximum(Y - reach, extent[1])
    x1, y1 = np.minimum(X + reach, extent[2]), np.minimum(Y + reach, extent[3])
    far = np.maximum.reduce([core[0] - x0, x1 - core[2], core[1] - y0, y1 - core[3]])
    return float(max(far.max(), 0.0))


def open_discs(points, triangles, extent, window, core=None):
    """(T,) bool: triangles whose closed circumdisc may meet ``extent`` outside ``window``;
    with ``core``, ``(open, border, needed)``: also which of them reach beyond ``extent``, and
    the buffer around ``core`` that would hold the others (:func:`_needed`).

    The circumcentre and radius are computed relative to the first vertex; the test keeps a
    margin of ``128 eps (R L^2 / |d| + R + |a|)`` (R the radius, L the longest side, d four
    times the signed area, |a| the first vertex's largest coordinate), which bounds their
    rounding errors, so a disc is only called closed when it surely is.
    """
    P = np.ascontiguousarray(points[:, :2], dtype=np.float64)
    a, b, c = P[triangles[:, 0]], P[triangles[:, 1]], P[triangles[:, 2]]
    bx, by = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    cx, cy = c[:, 0] - a[:, 0], c[:, 1] - a[:, 1]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        d = 2.0 * (bx * cy - by * cx)
        b2, c2 = bx * bx + by * by, cx * cx + cy * cy
        ux = (cy * b2 - by * c2) / d
        uy = (bx * c2 - cx * b2) / d
        r = np.hypot(ux, uy)
        longest = np.maximum(np.maximum(b2, c2), (cx - bx) ** 2 + (cy - by) ** 2)
        size = np.maximum(np.abs(a[:, 0]), np.abs(a[:, 1]))
        margin = 128.0 * EPS * (r * longest / np.abs(d) + r + size)
        X, Y = a[:, 0] + ux, a[:, 1] + uy
        reach = r + margin
        bad = ~(np.isfinite(reach) & np.isfinite(X) & np.isfinite(Y))
        for sx0, sy0, sx1, sy1 in strips(extent, window):
            dx = np.maximum(np.maximum(sx0 - X, 0.0), X - sx1)
            dy = np.maximum(np.maximum(sy0 - Y, 0.0), Y - sy1)
            dist = np.hypot(dx, dy)
            bad |= ~(dist > reach + 4.0 * EPS * (dist + reach))
    if core is None:
        return bad
    with np.errstate(invalid="ignore"):
        out = ~((X - reach > extent[0]) & (X + reach < extent[2])
                & (Y - reach > extent[1]) & (Y + reach < extent[3]))  # fmt: skip
    border = bad & out
    inner = bad & ~out
    return bad, border, _needed(X[inner], Y[inner], reach[inner], core, extent)


def certify(tin, core, window, extent) -> Certificate:
    """The :class:`Certificate` of a tile's TIN (``tin``: points, triangles, neighbors,
    hull_table; None when the window held no TIN) for its ``core``, the ``window`` it loaded
    and the collection's ``extent`` (all three boxes ``(xmin, ymin, xmax, ymax)``)."""
    from tinbuild.kernels.certify import open_hull_edges

    box = grow(core, _margin(core))
    unloaded = strips(extent, window)
    if tin is None or len(tin.triangles) == 0:
        # nothing loaded near the core: certified only if the collection cannot reach it
        ex0, ey0, ex1, ey1 = extent
        apart = box[0] > ex1 or box[2] < ex0 or box[1] > ey1 or box[3] < ey0
        return Certificate(no_tin=not apart)
    points = np.ascontiguousarray(tin.points, dtype=np.float64)
    triangles = np.ascontiguousarray(tin.triangles, dtype=np.int32)
    near = _touching(points, triangles, box)
    cert = Certificate(touching=len(near))
    if len(near) and unloaded:
        bad, border, cert.needed = open_discs(points, triangles[near], extent, window, core)
        cert.open_discs, cert.border_discs = int(bad.sum()), int(border.sum())
    hull = np.ascontiguousarray(tin.hull_table, dtype=np.int64)
    boxes = (np.array(window, dtype=np.float64), np.array(extent, dtype=np.float64))
    found = open_hull_edges(points, hull, _corners([box]), _corners(unloaded), *boxes)
    cert.facing_hull, cert.open_hull, cert.inward_hull = (int(v) for v in found)
    return cert
