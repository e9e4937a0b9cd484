"""Boundary control of a TIN: ``--max-edge``, ``--concavity`` and ``--clip`` to polygons.

Nothing here changes the Tin. Every function returns (or works on) a boolean mask ``keep`` of
shape (T,) over the Tin's triangles; writers take ``(tin, keep)`` and write a neighbour that was
trimmed away as -1 (:func:`neighbors_after_trim`).

The 2D length of a side
-----------------------
Both length rules compare the 2D length of a triangle's side a-b, defined as the float64 value
``sqrt(dx*dx + dy*dy)`` with ``dx = x[b] - x[a]``, ``dy = y[b] - y[a]``, every operation rounded
to nearest (IEEE 754, no fused multiply-add: the kernels never use fastmath). A side is *longer
than* ``L`` when that value is strictly greater than ``L``; a side of exactly ``L`` stays. The
``max_edge`` attribute of the triangles (:mod:`tinbuild.attributes`) is the largest of the same
three values, so a written TIN can be checked against the threshold exactly.

Max edge (:func:`max_edge_mask`)
--------------------------------
``--max-edge L`` removes *every* triangle with a side longer than ``L``, wherever it lies --
what PDAL (``max_triangle_edge_length``), WhiteboxTools (``--max_triangle_edge_length``),
LAStools (``-kill``) and lidR (``max_edge``) mean by a maximum edge length. Besides the long
slivers of the convex hull it removes the triangles spanning interior gaps of the data (water
bodies without returns, building footprints in a ground-only cloud, voids between survey
lines): they become holes of the TIN and nodata in a DEM. The rule is local (one triangle at a
time) and idempotent.

Concavity: peeling from the outside (:func:`concavity_mask`)
------------------------------------------------------------
The Delaunay TIN covers the convex hull of the points; where the data has a concave outline
(a coast, a survey along a road, outliers far from the cloud) the hull is filled with long,
skinny triangles that interpolate over land nobody measured. ``--concavity L`` peels them from
the outside inwards:

    A triangle is removed when one of its sides lies on the *current* boundary -- a side on the
    convex hull (neighbour -1) or a side shared with a triangle already removed -- and that
    side is longer than ``L`` (2D length, strictly greater). This repeats until no
    triangle qualifies.

So the criterion is "the boundary side is long", not "any side is long". In other words a
triangle is removed exactly when it can be reached from outside the hull by crossing only
edges longer than ``L``. This is what a lidar or survey user expects of a concave hull
(LAStools' ``-concavity``, ArcGIS' Delineate TIN Data Area):

* the result has no boundary edge longer than ``L``: the outline follows the data;
* a long edge inside the data (across a lake with no returns, between two survey lines)
  stays, unless the outside reaches it through long edges: no holes are punched inside (that
  is what ``--max-edge`` does);
* with "any side is long" a hull triangle whose hull side is short but whose inner side is long
  would be removed, exposing that inner edge, and the peeling would eat along chains of long
  interior edges into the data, which is the hole-punching the rule must avoid.

The kept region may fall into several pieces, or pieces that touch at one vertex, where the data
itself has gaps wider than ``L``; an isolated outlier keeps no triangle at all (the point
stays in the Tin and in a ``nodes`` layer, it just has no facet). Peeling is idempotent.

``--max-edge`` used to mean this peel (issue 13 gave it the meaning of the other tools).

Both together (:func:`trim`)
----------------------------
The peel runs first on the whole TIN, then ``--max-edge`` removes every remaining triangle with
a long side, then the clip. Because the ``--max-edge`` rule is local, the result is the same as
applying the two length rules independently and keeping what both keep: the holes punched by
``--max-edge`` are not grown by the peel. ``--concavity`` with a length at least the
``--max-edge`` length removes nothing more (every triangle it reaches has a side longer than
both).

Automatic length (:func:`auto_max_edge`)
----------------------------------------
``--concavity auto`` and ``--max-edge auto`` take ``AUTO_EDGE_FACTOR`` (5) times the median 2D
length of the TIN's triangle sides (every interior edge counted from both of its triangles). The
median edge is the typical point spacing, insensitive to the few very long hull slivers it is
meant to remove and to clusters of near-duplicate points (a nearest-neighbour spacing is not:
overlapping lidar swaths or points dense along survey lines make it far smaller than the spacing
across them). In uniform random data (200,000 points, measured) none of the 1.05 million edges
away from the hull is longer than 5 median edges (2 are longer than 4, 618 longer than 3), so
neither rule removes anything from the interior of evenly spaced data; hull slivers towards
outliers or across concave bays, and the few slivers along a straight side whose hull edge spans
more than 5 spacings, go -- and with ``--max-edge auto`` also every interior gap wider than
about 5 spacings.

Clipping (:func:`clip_mask`)
----------------------------
A triangle is kept when it is entirely covered by the clip area (the union of the polygons,
boundary included) -- shapely's ``covers``. A triangle crossing the clip boundary is removed, so
the kept TIN never extends outside the area (it stops at the last whole triangle inside, it
does not cut triangles). A hole of a polygon is outside the area. The test is vectorised: the
vertices are tested with ``shapely.intersects_xy`` against the prepared area; a triangle with a
vertex outside is removed, one with all vertices inside and far from the area's boundary (a
grid over the TIN marks the cells the boundary passes near) is kept, and only the triangles near
the boundary get the exact ``shapely.covers`` test. The clip file itself is read by
:func:`tinbuild.io.read.lines_in.read_clip_polygons` (nothing here touches a file).
"""

from dataclasses import asdict, dataclass
from numbers import Real

import numpy as np

from tinbuild.errors import InputError

AUTO_EDGE_FACTOR = 5.0
"""``--max-edge auto`` and ``--concavity auto`` are this many times the median edge length."""


@dataclass
class TrimReport:
    """What the boundary control removed. Counts are triangles."""

    triangles: int
    """Triangles of the Tin before trimming."""
    kept: int
    """Triangles kept."""
    removed_max_edge: int = 0
    """Removed by ``max_edge`` (a side longer than it), among those the peeling kept."""
    removed_clip: int = 0
    """Removed by the clip, among those both length rules kept."""
    max_edge: float | None = None
    """The ``max_edge`` length used (None without it)."""
    max_edge_auto: bool = False
    """Whether ``max_edge`` was chosen by :func:`auto_max_edge`."""
    removed_concavity: int = 0
    """Removed by the ``concavity`` peeling from the outside."""
    concavity: float | None = None
    """The peeling length used (None when there was no peeling)."""
    concavity_auto: bool = False
    """Whether ``concavity`` was chosen by :func:`auto_max_edge`."""

    def as_dict(self):
        return asdict(self)


def _check_tin_arrays(points, triangles, neighbors=None):
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] < 2:
        raise InputError(f"points must have shape (n, 2) or (n, 3), got {points.shape}")
    triangles = np.asarray(triangles)
    if triangles.ndim != 2 or triangles.shape[1] != 3:
        raise InputError(f"triangles must have shape (T, 3), got {triangles.shape}")
    if not np.issubdtype(triangles.dtype, np.integer):
        raise InputError(f"triangles must hold integer vertex ids, got dtype {triangles.dtype}")
    if triangles.size and (triangles.min() < 0 or triangles.max() >= len(points)):
        raise InputError("triangles refer to vertex ids outside the points array")
    triangles = np.ascontiguousarray(triangles, dtype=np.int32)
    if neighbors is None:
        return points, triangles
    neighbors = np.asarray(neighbors)
    if neighbors.shape != triangles.shape:
        raise InputError(f"neighbors must have shape {triangles.shape}, got {neighbors.shape}")
    if not np.issubdtype(neighbors.dtype, np.integer):
        raise InputError(f"neighbors must hold integer triangle ids, got dtype {neighbors.dtype}")
    if neighbors.size and (neighbors.min() < -1 or neighbors.max() >= len(triangles)):
        raise InputError("neighbors refer to triangle ids outside the triangles array")
    return points, triangles, np.ascontiguousarray(neighbors, dtype=np.int32)


def check_max_edge(max_edge, name="max_edge"):
    """Return ``max_edge`` as a float, or raise InputError unless it is a positive length
    (``name`` is the parameter the message names)."""
    if isinstance(max_edge, bool) or not isinstance(max_edge, Real):
        raise InputError(f"{name} must be a positive length, got {max_edge!r}")
    value = float(max_edge)
    if not value > 0.0:  # also catches NaN
        raise InputError(f"{name} must be a positive length, got {value!r}")
    return value


def max_edge_mask(points, triangles, max_edge):
    """Keep the triangles whose three sides are all at most ``max_edge`` long (2D).

    Parameters
    ----------
    points : array_like, shape (n, 2 or 3) float64
    triangles : array_like, shape (T, 3) int
    max_edge : float
        Length in map units (> 0; ``inf`` removes nothing). A triangle with a side strictly
        longer (the float length of the module docstring) is removed, wherever it lies.

    Returns
    -------
    keep : ndarray, shape (T,) bool
        O(T) time, numba kernel, no temporary arrays.
    """
    limit = check_max_edge(max_edge)
    points, triangles = _check_tin_arrays(points, triangles)
    from tinbuild.kernels.trim import drop_long_edges

    keep = np.ones(len(triangles), dtype=np.bool_)
    if len(triangles):
        x = np.ascontiguousarray(points[:, 0])
        y = np.ascontiguousarray(points[:, 1])
        drop_long_edges(x, y, triangles, limit, keep)
    return keep


def concavity_mask(points, triangles, neighbors, concavity, protect=None):
    """Peel triangles with a long boundary side, from the outside inwards only.

    Parameters
    ----------
    points : array_like, shape (n, 2 or 3) float64
    triangles : array_like, shape (T, 3) int
        CCW vertex ids.
    neighbors : array_like, shape (T, 3) int
        The triangle across side k (``triangles[t, k] -> triangles[t, (k + 1) % 3]``), -1 on
        the hull.
    concavity : float
        Length in map units (> 0; ``inf`` peels nothing). A boundary side strictly longer is
        peeled.
    protect : (T,) bool, optional
        Triangles never peeled, and which the peel does not cross (the water of
        ``--flatten``: known surface, not a gap in the data).

    Returns
    -------
    keep : ndarray, shape (T,) bool
        See the module docstring for the exact rule. O(T) time, numba kernel.
    """
    limit = check_max_edge(concavity, "concavity")
    points, triangles, neighbors = _check_tin_arrays(points, triangles, neighbors)
    from tinbuild.kernels.trim import peel_long_boundary_edges

    keep = np.ones(len(triangles), dtype=np.bool_)
    if protect is not None:
        keep &= ~protect  # to the kernel, already removed: it never peels or crosses them
    if len(triangles):
        x = np.ascontiguousarray(points[:, 0])
        y = np.ascontiguousarray(points[:, 1])
        peel_long_boundary_edges(x, y, triangles, neighbors, limit, keep)
    if protect is not None:
        keep |= protect
    return keep


def auto_max_edge(points, triangles):
    """The automatic length of ``max_edge`` and ``concavity``: ``AUTO_EDGE_FACTOR`` times the
    median side length.

    The median is over the 2D lengths of all 3T triangle sides (an interior edge counts once
    from each of its two triangles, a hull edge once). See the module docstring for why.
    """
    points, triangles = _check_tin_arrays(points, triangles)
    if len(triangles) == 0:
        raise InputError("cannot choose an automatic max_edge: the TIN has no triangles")
    tx = np.ascontiguousarray(points[:, 0])[triangles]
    ty = np.ascontiguousarray(points[:, 1])[triangles]
    dx = np.roll(tx, -1, axis=1)
    dx -= tx
    dy = np.roll(ty, -1, axis=1)
    dy -= ty
    lengths = np.sqrt(dx * dx + dy * dy).ravel()
    median = float(np.median(lengths))
    if not median > 0.0 or not np.isfinite(median):
        raise InputError(f"cannot choose an automatic max_edge: median edge length is {median}")
    return AUTO_EDGE_FACTOR * median


def neighbors_after_trim(neighbors, keep):
    """Copy of ``neighbors`` with every neighbour that ``keep`` removes set to -1.

    Applied to all rows (the rows of removed triangles too); writers use the kept rows,
    ``neighbors_after_trim(neighbors, keep)[keep]``.
    """
    neighbors = np.asarray(neighbors)
    keep = np.asarray(keep, dtype=bool)
    if neighbors.ndim != 2 or neighbors.shape[1] != 3 or keep.shape != (len(neighbors),):
        raise InputError(
            f"neighbors (T, 3) and keep (T,) do not match: {neighbors.shape}, {keep.shape}"
        )
    out = neighbors.copy()
    valid = out >= 0
    gone = np.zeros(out.shape, dtype=bool)
    gone[valid] = ~keep[out[valid]]
    out[gone] = -1
    return out


# --- clipping -------------------------------------------------------------------------------


def clip_area(polygons):
    """The clip area as one 2D (Multi)Polygon, from a geometry or a sequence of geometries."""
    import shapely

    geoms = np.asarray(polygons, dtype=object).ravel()
    if geoms.size == 0:
        raise InputError("the clip area has no polygons")
    parts = shapely.get_parts(shapely.get_parts(geoms))
    parts = parts[~shapely.is_empty(parts)] if parts.size else parts
    if parts.size == 0:
        raise InputError("the clip area has no polygons")
    kinds = shapely.get_type_id(parts)
    if not np.all(kinds == shapely.GeometryType.POLYGON):
        bad = shapely.GeometryType(int(kinds[kinds != shapely.GeometryType.POLYGON][0])).name
        raise InputError(f"the clip area must be polygons, got a {bad.lower()} geometry")
    parts = shapely.force_2d(parts)
    area = shapely.union_all(parts)
    if area.is_empty:
        raise InputError("the clip area has no polygons")
    return area


def _near_boundary(x, y, triangles, boundary):
    """Conservative flags: True for triangles the clip boundary may touch.

    A uniform grid over the points' bounding box marks the cells of samples taken along the
    boundary at most half a cell apart; a triangle is flagged when its bounding box, grown by
    two cells, holds a marked cell (summed-area table, O(1) per triangle). Every boundary point
    is within a quarter cell of a sample, hence in the sample's cell or a neighbour of it, so a
    triangle that the boundary touches is always flagged (the extra cell absorbs rounding of
    the cell index).
    """
    import shapely

    n_tri = len(triangles)
    x0, x1 = float(x.min()), float(x.max())
    y0, y1 = float(y.min()), float(y.max())
    span = max(x1 - x0, y1 - y0)
    cells_long = int(min(2048, max(16, np.sqrt(len(x)))))
    h = span / cells_long
    if not h > 0.0:
        return np.ones(n_tri, dtype=bool)
    nx = int(np.floor((x1 - x0) / h)) + 1
    ny = int(np.floor((y1 - y0) / h)) + 1
    margin = 3.0 * h
    clipped = shapely.clip_by_rect(boundary, x0 - margin, y0 - margin, x1 + margin, y1 + margin)
    lines = shapely.get_parts(shapely.get_parts(clipped))
    marks = np.zeros((ny, nx), dtype=np.int32)
    if lines.size:
        coords, index = shapely.get_coordinates(lines, return_index=True)
        same = index[1:] == index[:-1]
        p0 = coords[:-1][same]
        p1 = coords[1:][same]
        seg_len = np.hypot(p1[:, 0] - p0[:, 0], p1[:, 1] - p0[:, 1])
        m = (np.ceil(2.0 * seg_len / h).astype(np.int64) + 1).clip(min=2)
        seg = np.repeat(np.arange(len(m)), m)
        first = np.cumsum(m) - m
        f = (np.arange(int(m.sum())) - first[seg]) / (m[seg] - 1)
        sx = p0[seg, 0] + f * (p1[seg, 0] - p0[seg, 0])
        sy = p0[seg, 1] + f * (p1[seg, 1] - p0[seg, 1])
        # isolated points (rings of one coordinate) are not segments; keep them as samples
        sx = np.concatenate([sx, coords[:, 0]])
        sy = np.concatenate([sy, coords[:, 1]])
        ix = np.floor((sx - x0) / h).astype(np.int64).clip(0, nx - 1)
        iy = np.floor((sy - y0) / h).astype(np.int64).clip(0, ny - 1)
        marks[iy, ix] = 1
    if not marks.any():
        return np.zeros(n_tri, dtype=bool)
    sat = np.zeros((ny + 1, nx + 1), dtype=np.int64)
    sat[1:, 1:] = marks.cumsum(axis=0).cumsum(axis=1)
    tx = x[triangles]
    ty = y[triangles]
    # column-wise min / max: a reduction along axis 1 of a (T, 3) array is several times slower
    xmin = np.minimum(np.minimum(tx[:, 0], tx[:, 1]), tx[:, 2])
    xmax = np.maximum(np.maximum(tx[:, 0], tx[:, 1]), tx[:, 2])
    ymin = np.minimum(np.minimum(ty[:, 0], ty[:, 1]), ty[:, 2])
    ymax = np.maximum(np.maximum(ty[:, 0], ty[:, 1]), ty[:, 2])
    i0 = (np.floor((xmin - x0) / h).astype(np.int64) - 2).clip(0, nx - 1)
    i1 = (np.floor((xmax - x0) / h).astype(np.int64) + 2).clip(0, nx - 1)
    j0 = (np.floor((ymin - y0) / h).astype(np.int64) - 2).clip(0, ny - 1)
    j1 = (np.floor((ymax - y0) / h).astype(np.int64) + 2).clip(0, ny - 1)
    count = sat[j1 + 1, i1 + 1] - sat[j0, i1 + 1] - sat[j1 + 1, i0] + sat[j0, i0]
    return count > 0


def clip_mask(points, triangles, polygons):
    """Keep the triangles entirely covered by the clip area.

    Parameters
    ----------
    points : array_like, shape (n, 2 or 3) float64
    triangles : array_like, shape (T, 3) int
    polygons : shapely geometry or sequence of geometries
        Polygons / MultiPolygons (z is ignored); their union is the clip area, holes are
        outside it.

    Returns
    -------
    keep : ndarray, shape (T,) bool
        True where ``area.covers(triangle)``; see the module docstring.
    """
    import shapely

    points, triangles = _check_tin_arrays(points, triangles)
    area = clip_area(polygons)
    keep = np.zeros(len(triangles), dtype=bool)
    if len(triangles) == 0:
        return keep
    x = np.ascontiguousarray(points[:, 0])
    y = np.ascontiguousarray(points[:, 1])
    shapely.prepare(area)
    inside = shapely.intersects_xy(area, x, y)
    candidates = np.flatnonzero(
        inside[triangles[:, 0]] & inside[triangles[:, 1]] & inside[triangles[:, 2]]
    )
    if candidates.size == 0:
        return keep
    keep[candidates] = True
    near = candidates[_near_boundary(x, y, triangles[candidates], area.boundary)]
    if near.size:
        corners = points[triangles[near]][:, :, :2]
        rings = np.concatenate([corners, corners[:, :1]], axis=1)
        keep[near] = shapely.covers(area, shapely.polygons(rings))
    return keep


def clip_mask_constrained(points, triangles, polygons):
    """Keep the triangles inside the clip area when its boundary is made of TIN edges (the
    clip rings were inserted as breaklines): then no triangle crosses the boundary, and a
    triangle is inside exactly when its centroid is (strictly inside, far from the edges by a
    third of its heights), so the kept TIN follows the polygon exactly."""
    import shapely

    points, triangles = _check_tin_arrays(points, triangles)
    area = clip_area(polygons)
    shapely.prepare(area)
    c = points[triangles][:, :, :2].mean(axis=1)
    return np.asarray(shapely.intersects_xy(area, c[:, 0], c[:, 1]), bool)


def _length(value, name, points, triangles, auto):
    """(length, chosen automatically) of a ``max_edge`` / ``concavity`` value; ``auto()`` is
    the automatic length (computed once for both)."""
    if isinstance(value, str):
        if value.strip().lower() != "auto":
            raise InputError(f"{name} must be a positive length or 'auto', got {value!r}")
        return auto(), True
    return check_max_edge(value, name), False


def trim(
    points,
    triangles,
    neighbors,
    *,
    max_edge=None,
    concavity=None,
    clip=None,
    clip_constrained=False,
    protect=None,
):
    """Apply the boundary control of the CLI: the peel, then the long-edge rule, then the clip.

    Parameters
    ----------
    max_edge : float, "auto" or None
        Remove every triangle with a side longer than this (see :func:`max_edge_mask`);
        ``"auto"`` uses :func:`auto_max_edge`.
    concavity : float, "auto" or None
        Peeling length from the outside (see :func:`concavity_mask`); ``"auto"`` uses
        :func:`auto_max_edge`.
    clip : shapely geometry, sequence of geometries, or None
        Clip area (see :func:`clip_mask`).
    clip_constrained : bool
        The clip rings are edges of the TIN (inserted as breaklines): keep the triangles
        inside them (:func:`clip_mask_constrained`) instead of the covered ones.
    protect : (T,) bool, optional
        Triangles that neither length rule removes (the water of ``--flatten``: its triangles
        span the water from shore to shore, and are surface, not a gap in the data); the
        peel does not cross them. The clip still applies to them.

    Returns
    -------
    (keep, TrimReport)
        Peeling runs on the whole TIN (so the outline follows the data, whatever the clip);
        ``max_edge`` then removes the triangles with a long side among those kept (a local rule:
        the same as applying both independently), and the clip what lies outside the area.
        ``removed_concavity``, ``removed_max_edge`` and ``removed_clip`` count in that order,
        each among the triangles still kept, so they add up to ``triangles - kept``.
    """
    points, triangles, neighbors = _check_tin_arrays(points, triangles, neighbors)
    keep = np.ones(len(triangles), dtype=bool)
    report = TrimReport(triangles=len(triangles), kept=len(triangles))
    median = []

    def auto():
        if not median:
            median.append(auto_max_edge(points, triangles))
        return median[0]

    if concavity is not None:
        report.concavity, report.concavity_auto = _length(
            concavity, "concavity", points, triangles, auto
        )
        keep = concavity_mask(points, triangles, neighbors, report.concavity, protect)
        report.removed_concavity = int(len(keep) - keep.sum())
    if max_edge is not None:
        report.max_edge, report.max_edge_auto = _length(
            max_edge, "max_edge", points, triangles, auto
        )
        short = max_edge_mask(points, triangles, report.max_edge)
        if protect is not None:
            short |= protect
        report.removed_max_edge = int((keep & ~short).sum())
        keep &= short
    if clip is not None:
        mask = clip_mask_constrained if clip_constrained else clip_mask
        inside = mask(points, triangles, clip)
        report.removed_clip = int((keep & ~inside).sum())
        keep &= inside
    report.kept = int(keep.sum())
    return keep, report
