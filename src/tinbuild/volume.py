"""Cut and fill volumes of the TIN against a base (``--base LEVEL|RASTER``, ``--volume-areas``).

Definitions (the README's "Volumes" section says the same):

``dz``
    the TIN's linear surface minus the base, where both exist. *Cut* is the integral of
    ``max(dz, 0)`` (the surface above the base: material to take away), *fill* the integral of
    ``max(-dz, 0)`` (below it: material to bring), *net* = cut - fill (the integral of dz), and
    *area* the 2D area over which dz exists: the kept (trimmed) triangles, and with a raster
    base only where the raster has data. Volumes are in the CRS's horizontal unit squared times
    the unit of z, areas in the horizontal unit squared (metres: m³ and m²).
The base
    a level: the plane z = LEVEL. A raster: **the cells as they are (pixel-is-area)**: each data
    cell's value over the whole of its square, a step surface; nodata cells and the outside of
    the raster are no base (left out of all four numbers). A raster in another CRS is warped to
    the points' CRS first (bilinear, :func:`tinbuild.io.read.base_raster.read_base`): its base is
    the
    warped cells.
Exactness
    dz is linear over a triangle (a level) and over each piece of a triangle inside one cell
    (a raster: the triangle clipped to the cell's square, Sutherland-Hodgman, z carried
    linearly along the clipped sides, the convex piece cut into a fan of triangles). Over a
    triangle of area A with dz = d0, d1, d2 at its corners, sorted s0 >= s1 >= s2:

    * all >= 0: cut = A (s0 + s1 + s2) / 3 (the prism), fill 0; all <= 0 the other way round;
    * one above (s0 > 0 >= s1): the part above is the triangle cut off at the zero line, of
      area A s0² / ((s0 - s1)(s0 - s2)) and height s0 at its apex: cut = A s0³ / (3 (s0 - s1)
      (s0 - s2)), fill = cut - A (s0 + s1 + s2) / 3;
    * two above (s1 > 0 >= s2): fill = A (-s2)³ / (3 (s0 - s2)(s1 - s2)) likewise, cut = fill +
      A (s0 + s1 + s2) / 3.

    These are exact for the prisms split along the zero line; the arithmetic is floating point
    (in coordinates relative to the triangle's first corner). Each triangle is taken in its
    canonical vertex order (:func:`tinbuild.kernels.raster.canonical_vertices`), so a triangle
    gives the same bits in any TIN that holds it, and the per-triangle values are summed exactly
    (``math.fsum``: the correctly rounded sum), so the totals do not depend on the order of the
    triangles: the volumes of tiles' owned triangles add up to the single run's
    (:func:`exact_parts` gives a part's sum as floats that add up exactly).
``--volume-areas``
    each polygon's row is the same integral over the kept triangles' parts inside the polygon
    (triangles inside it whole; those crossing its boundary cut by shapely and the pieces
    triangulated, ``shapely.constrained_delaunay_triangles``, with z from the triangle's plane).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tinbuild.errors import InputError

__all__ = [
    "Base",
    "VolumeRow",
    "Volumes",
    "area_parts",
    "exact_parts",
    "joined",
    "summary",
    "volume_parts",
    "volume_rows",
    "volumes",
]


@dataclass
class Base:
    """The base surface: a ``level``, or a window of a raster's cells (``values`` (H, W)
    float64, NaN where there is no data). The raster's origin is (``x0``, ``y0``) (its top left
    corner) and the window starts at its column ``col0`` and row ``row0``: the window's cell
    (r, c) is the square ``x0 + (col0 + c) dx <= x < x0 + (col0 + c + 1) dx``, ``y0 - (row0 + r
    + 1) dy < y <= y0 - (row0 + r) dy``, its sides computed from the raster's origin so that
    every window of the raster (a tile's) gives the same sides, bit for bit."""

    level: float | None = None
    values: np.ndarray | None = None
    x0: float = 0.0
    y0: float = 0.0
    dx: float = 1.0
    dy: float = 1.0
    path: str | None = None
    crs_note: str | None = None  # how the raster came to the points' CRS (warped), if it did
    col0: int = 0
    row0: int = 0

    def sample(self, x, y) -> np.ndarray:
        """The base at points (x, y): the value of the cell holding each (NaN outside or
        nodata). A point on a cell's side belongs to the cell right of / below it."""
        x = np.asarray(x, dtype=np.float64)
        if self.level is not None:
            return np.full(x.shape, self.level)
        y = np.asarray(y, dtype=np.float64)
        h, w = self.values.shape
        with np.errstate(invalid="ignore"):
            col = np.floor((x - self.x0) / self.dx) - self.col0
            row = np.floor((self.y0 - y) / self.dy) - self.row0
        ok = (col >= 0) & (col < w) & (row >= 0) & (row < h)
        out = np.full(x.shape, np.nan)
        out[ok] = self.values[row[ok].astype(np.int64), col[ok].astype(np.int64)]
        return out

    def describe(self) -> dict:
        if self.level is not None:
            return {"level": self.level}
        h, w = self.values.shape
        return {
            "raster": self.path,
            "surface": "cells (pixel-is-area): each cell's value over its square",
            "window": {
                "col_off": self.col0,
                "row_off": self.row0,
                "width": w,
                "height": h,
                "res": [self.dx, self.dy],
                "bounds": [
                    self.x0 + self.col0 * self.dx,
                    self.y0 - (self.row0 + h) * self.dy,
                    self.x0 + (self.col0 + w) * self.dx,
                    self.y0 - self.row0 * self.dy,
                ],
            },  # fmt: skip
            "cells_with_data": int(np.count_nonzero(np.isfinite(self.values))),
            "warped": self.crs_note,
        }

    def label(self) -> str:
        return f"level {self.level:.12g}" if self.level is not None else f"raster {self.path}"


def _per_triangle(points, triangles, base: Base):
    """(cut, fill, area) (T,) float64 of each triangle, in its canonical vertex order."""
    from tinbuild.kernels.raster import canonical_triangles
    from tinbuild.kernels.volume import level_parts, raster_parts

    points = np.ascontiguousarray(points, dtype=np.float64)
    tri = canonical_triangles(points, np.ascontiguousarray(triangles, dtype=np.int32))
    n = len(tri)
    cut, fill, area = np.zeros(n), np.zeros(n), np.zeros(n)
    if not n:
        return cut, fill, area
    if base.level is not None:
        level_parts(points, tri, float(base.level), cut, fill, area)
    else:
        raster_parts(points, tri, base.values, base.x0, base.y0, base.dx, base.dy, base.col0,
                     base.row0, cut, fill, area)  # fmt: skip
    return cut, fill, area


def exact_parts(values) -> list[float]:
    """Non-overlapping floats whose exact sum is the exact sum of ``values`` (Shewchuk's
    partials, :func:`tinbuild.kernels.volume.exact_partials`; ``math.fsum`` of them is the
    correctly rounded sum): what a part of a batch hands on so that the total over all parts is
    the same bits as one run's ``math.fsum`` of every value."""
    from tinbuild.kernels.volume import exact_partials

    values = np.ascontiguousarray(values, dtype=np.float64).ravel()
    if not np.isfinite(values).all():  # (inf - inf has no partials)
        return [math.fsum(values.tolist())]
    out = np.empty(128)
    return out[: exact_partials(values, out)].tolist()


@dataclass
class VolumeRow:
    """Cut, fill, net and area of one region (the whole TIN, or one polygon)."""

    cut: float
    fill: float
    area: float

    @property
    def net(self) -> float:
        return self.cut - self.fill

    def as_dict(self) -> dict:
        return {"cut": self.cut, "fill": self.fill, "net": self.net, "area": self.area}

    @classmethod
    def of_parts(cls, parts) -> VolumeRow:
        """The row of ``parts`` (cut, fill, area: lists of :func:`exact_parts`, of one part or
        of many put together): each ``math.fsum``, the correctly rounded exact sum."""
        return cls(*(math.fsum(p) for p in parts))


def joined(*parts) -> list:
    """Several parts' (cut, fill, area) lists as one: what their sum is of."""
    return [[v for p in parts for v in p[k]] for k in range(3)]


#: Triangles computed at a time by :func:`volume_parts` (``check`` is called between).
TRIANGLES_PER_CALL = 1 << 19


def volume_parts(points, triangles, base: Base, check=None) -> list:
    """(cut, fill, area): the :func:`exact_parts` of the TIN's ``triangles`` (the kept ones)
    against ``base``, in chunks of :data:`TRIANGLES_PER_CALL` (``check()`` between them)."""
    if base.level is None and base.values is None:
        raise InputError("a volume needs a base: a level or a raster's values")
    parts = [[], [], []]
    for a in range(0, max(len(triangles), 1), TRIANGLES_PER_CALL):
        chunk = _per_triangle(points, triangles[a : a + TRIANGLES_PER_CALL], base)
        for k, values in enumerate(chunk):
            parts[k].extend(exact_parts(values))
        if check is not None:
            check()
    return parts


def volumes(points, triangles, base: Base, check=None) -> VolumeRow:
    """Cut, fill and area of the TIN's ``triangles`` (the kept ones) against ``base``: the
    same bits as one :func:`math.fsum` of every triangle's values, in any order and in any
    chunks (:func:`volume_parts`)."""
    return VolumeRow.of_parts(volume_parts(points, triangles, base, check))


def _pieces(points, triangles, polygon):
    """The parts of the triangles inside ``polygon``: ``(whole, pts, tri)``: the ids of the
    triangles it covers, and the pieces of those it crosses as their own small TIN (points
    (m, 3) with z from the cut triangle's plane, triangles (k, 3))."""
    import shapely

    from tinbuild.kernels.raster import canonical_triangles
    from tinbuild.trim import clip_mask

    lo_x, lo_y, hi_x, hi_y = polygon.bounds
    xs = points[:, 0][triangles]
    ys = points[:, 1][triangles]
    near = np.flatnonzero((xs.max(axis=1) >= lo_x) & (xs.min(axis=1) <= hi_x)
                          & (ys.max(axis=1) >= lo_y) & (ys.min(axis=1) <= hi_y))  # fmt: skip
    if not near.size:
        return near, np.zeros((0, 3)), np.zeros((0, 3), np.int32)
    covered = clip_mask(points, triangles[near], polygon)
    whole = near[covered]
    crossing = near[~covered]
    tri = canonical_triangles(points, np.ascontiguousarray(triangles[crossing], dtype=np.int32))
    corners = points[tri]  # (k, 3, 3)
    shapes = shapely.polygons(np.concatenate([corners[:, :, :2], corners[:, :1, :2]], axis=1))
    shapely.prepare(polygon)
    cut = shapely.intersection(shapes, polygon)
    keep = ~shapely.is_empty(cut) & (shapely.area(cut) > 0.0)
    parts = shapely.constrained_delaunay_triangles(_only_polygons(cut[keep]))
    pieces = shapely.get_parts(parts)
    owner = np.repeat(np.flatnonzero(keep), shapely.get_num_geometries(parts))
    xy = shapely.get_coordinates(pieces).reshape(-1, 4, 2)[:, :3]  # closed rings of 3
    z = _plane_at(corners[owner], xy)
    pts = np.concatenate([xy, z[:, :, None]], axis=2).reshape(-1, 3)
    order = np.arange(len(pts), dtype=np.int32).reshape(-1, 3)
    ccw = _orient(xy) > 0.0
    order[~ccw] = order[~ccw][:, ::-1]
    return whole, pts, order[_orient(xy) != 0.0]


def _only_polygons(geoms):
    """Each geometry's polygonal part (an intersection may add lines or points)."""
    import shapely

    out = np.empty(len(geoms), dtype=object)
    for k, g in enumerate(geoms):
        if g.geom_type in ("Polygon", "MultiPolygon"):
            out[k] = g
        else:
            polys = [p for p in shapely.get_parts(g) if p.geom_type == "Polygon"]
            out[k] = shapely.multipolygons(polys) if polys else shapely.Polygon()
    return out


def _orient(xy):
    a, b, c = xy[:, 0], xy[:, 1], xy[:, 2]
    return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])


def _plane_at(corners, xy):
    """z of each triangle's plane (``corners`` (k, 3, 3)) at points ``xy`` (k, m, 2)."""
    a = corners[:, 0, :]
    ab = corners[:, 1, :] - a
    ac = corners[:, 2, :] - a
    det = ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0]
    qx = xy[:, :, 0] - a[:, None, 0]
    qy = xy[:, :, 1] - a[:, None, 1]
    wb = (qx * ac[:, None, 1] - qy * ac[:, None, 0]) / det[:, None]
    wc = (ab[:, None, 0] * qy - ab[:, None, 1] * qx) / det[:, None]
    return a[:, None, 2] + wb * ab[:, None, 2] + wc * ac[:, None, 2]


def area_parts(points, triangles, base: Base, polygons, check=None) -> list:
    """Per polygon (2D Polygon / MultiPolygon), the (cut, fill, area) parts of the kept
    ``triangles``' parts inside it against ``base`` (``check()`` between polygons)."""
    out = []
    for polygon in polygons:
        whole, pts, tri = _pieces(points, triangles, polygon)
        out.append(joined(volume_parts(points, triangles[whole], base, check),
                          volume_parts(pts, tri, base, check)))  # fmt: skip
    return out


def volume_rows(points, triangles, base: Base, polygons, check=None) -> list[VolumeRow]:
    """One :class:`VolumeRow` per polygon: :func:`area_parts` summed."""
    return [VolumeRow.of_parts(p) for p in area_parts(points, triangles, base, polygons, check)]


@dataclass
class Volumes:
    """A run's volumes (the report's ``volume`` section): the total over the kept TIN and, with
    ``--volume-areas``, one row per polygon (``features`` their numbers in the file,
    ``attributes`` their attribute values)."""

    base: Base
    total: VolumeRow
    unit: str | None = None  # the CRS's horizontal unit (None: no CRS)
    areas_path: str | None = None
    rows: list | None = None
    features: list | None = None
    attributes: list | None = None
    parts: list | None = None  # the total's (cut, fill, area) exact parts
    row_parts: list | None = None  # each row's

    def tile_parts(self) -> dict:
        """What a tile hands its batch (plain lists): the exact parts of its total and of each
        row; the batch's volume is :meth:`VolumeRow.of_parts` of them :func:`joined`."""
        return {"total": self.parts, "areas": self.row_parts, "unit": self.unit}

    def as_dict(self) -> dict:
        out = {"base": self.base.describe(), **self.total.as_dict(),
               "unit": self.unit, "areas_file": self.areas_path, "areas": None}  # fmt: skip
        if self.rows is not None:
            out["areas"] = [
                {"feature": int(f), "attributes": a, **r.as_dict()}
                for f, a, r in zip(self.features, self.attributes, self.rows, strict=True)
            ]
        return out


_SHORT_UNITS = {"metre": "m", "meter": "m", "foot": "ft", "US survey foot": "ftUS"}


def summary(row: VolumeRow, unit: str | None) -> str:
    """``cut 12.5 m³, fill 3 m³, net 9.5 m³ over 40 m²`` (``units³`` without a known unit)."""
    u = _SHORT_UNITS.get(unit or "", unit or "units")
    return (f"cut {row.cut:.6g} {u}³, fill {row.fill:.6g} {u}³, net {row.net:.6g} {u}³ over "
            f"{row.area:.6g} {u}²")  # fmt: skip
