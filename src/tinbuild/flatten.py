"""Hydro-flattening (``--flatten POLYGONS``): lakes, reservoirs and double-line rivers made flat
in the TIN, as the USGS Lidar Base Specification asks of a hydro-flattened DEM (the polygon file
is read by :func:`tinbuild.io.read.lines_in.read_polygons`; this module is the geometry).

The rules, in the order a run applies them:

1. **Water bodies.** Polygons that overlap or touch (at a side or a single point) are one water
   body, their union: a TIN has one elevation per point, so water that meets has one level.
   With ``--flatten-z FIELD`` every polygon of a body must hold the same level (else an error).
   Holes are islands: they are not water and keep their ground.
2. **The extent.** Each body is cut to the convex hull of the points read (:func:`points_hull`:
   a water layer of a whole county over one lidar tile: only the water over the data counts,
   and the TIN does not grow beyond the points' hull, where it would only add slivers). The
   hull's sides inside the water are the water's boundary too. Where a shore crosses a side
   of the hull, the crossing point (never exactly on the side in floating point) is moved out
   by a few ulps until it is on or outside the side (exact orientation), so the hull of the
   TIN passes through it: rounded inside, it would leave a sliver triangle between the side
   and the water's edge, over the water. (On the land side of the crossing the TIN has its
   usual slivers along a straight side of the points' hull, which ``--concavity`` peels.)
   Bodies outside the hull are left out (counted in the report).
3. **The points inside are dropped**: every point in a body's cut area or on its boundary
   (shapely's ``intersects``: the closed area; points on an island's shore are on the shoreline
   too), and with ``--tolerance D`` every point nearer a shore than D (it would merge with a
   shore vertex and move the shore off its line). Points inside an island stay.
4. **The level.** ``--flatten-z FIELD``: the polygons' attribute. Otherwise the lowest
   elevation of the *ground around the water* along the shoreline: the linear TIN of the points
   that remain (those outside every water body, without breaklines: "the points alone"), taken
   along every ring of the body as given (before the cut: outer shores and island shores), over
   the parts of the rings that lie on that TIN. That surface is linear in each triangle, so its
   lowest value along a ring is the lowest of its values at the ring's vertices and where the
   ring crosses the TIN's edges; :func:`tinbuild.kernels.along.lowest_along` computes it so (the
   triangles a segment meets found exactly, the values in floating point). The water is then at
   or below the ground all around it, as the specification asks. A body whose shoreline nowhere
   lies on that TIN has no such level: an error that asks for ``--flatten-z``.
5. **The shoreline is a hard breakline at the level**: the rings of the cut area, vertices with
   z = level, inserted as breaklines (whatever ``--breakline-z`` says), so that no TIN edge
   crosses a shore and the triangles inside a body have their corners on its boundary.
6. **Flat inside**: after the triangulation every triangle inside a body (its centroid in the
   body's area; only triangles whose three corners are line vertices or crossing points can be)
   gets the body's level at its three corners. That also flattens what else lies in the water
   (parts of other breaklines, their crossings with the shore) and puts the shore's level on a
   shore vertex that merged with a nearby point (``--tolerance``).

The DEM, contours, the TIN's attributes and every export take their values from that TIN, so
they all honour it. :func:`water_bodies`, :func:`shoreline_levels` and the rest are separate
steps: a batch of tiles can compute a body's level once, from the points near its whole
shoreline, and give every tile the same level (``--flatten-z``'s path).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tinbuild.errors import InputError, opt

__all__ = [
    "WaterBody",
    "covered_points",
    "cut_to",
    "flat_triangles",
    "line_vertices",
    "lowest_along_shores",
    "no_ground",
    "points_hull",
    "shore_lines",
    "shoreline_levels",
    "water_bodies",
]


@dataclass
class WaterBody:
    """One water body: the polygons it is made of and its level."""

    index: int  # its number, in the order of its first polygon in the file
    features: tuple  # the polygon features (0-based, in the file's order) it is made of
    shape: object  # their union, as given: its rings are the shoreline the level is taken on
    level: float | None = None
    source: str = "shoreline"  # where the level comes from: "shoreline" or "field"
    area: object = None  # shape cut to the points' extent: what becomes flat (None: outside)
    points_dropped: int = 0
    triangles: int = 0  # triangles made flat
    flat: object = field(default=None, repr=False)  # their numbers in the TIN (a run's)

    def as_dict(self) -> dict:
        return {
            "index": self.index,
            "features": list(self.features),
            "level": self.level,
            "level_from": self.source,
            "area": None if self.area is None else float(self.area.area),
            "points_dropped": int(self.points_dropped),
            "triangles": int(self.triangles),
        }


def _groups(geoms) -> tuple[list[list[int]], np.ndarray]:
    """The polygons that overlap or touch, transitively: lists of indices, each sorted, in the
    order of their first polygon; and the (k, 2) pairs that overlap or touch."""
    import shapely

    n = len(geoms)
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    a, b = shapely.STRtree(geoms).query(geoms, predicate="intersects")
    for i, j in zip(a.tolist(), b.tolist(), strict=True):
        ri, rj = find(i), find(j)
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return sorted(groups.values(), key=lambda g: g[0]), np.column_stack([a, b])


def water_bodies(geoms, levels=None, *, features=None, path="", field=None) -> list[WaterBody]:
    """The water bodies of polygons ``geoms`` (2D Polygons / MultiPolygons): those that overlap
    or touch merged (rule 1 of the module docstring). ``levels`` (one per polygon, or None)
    are the ``--flatten-z`` values; ``features`` the polygons' feature numbers (default 0, 1,
    ...), ``path`` and ``field`` name them in messages."""
    import shapely

    geoms = np.asarray(geoms, dtype=object)
    features = np.arange(len(geoms)) if features is None else np.asarray(features)
    groups, pairs = _groups(geoms)
    if levels is not None:
        levels = np.asarray(levels, dtype=np.float64)
        clash = pairs[levels[pairs[:, 0]] != levels[pairs[:, 1]]]
        if len(clash):
            i, j = sorted(clash[np.lexsort((clash[:, 1], clash[:, 0]))][0].tolist())
            where = f"{opt('flatten')} {path}" if path else opt("flatten")
            raise InputError(
                f"{where}: features {features[i]} and {features[j]} overlap or touch but "
                f"{opt('flatten_z')} {field} gives them the levels {levels[i]:.12g} and "
                f"{levels[j]:.12g}; water that meets has one level (a TIN has one elevation "
                "at a point)",
                param="flatten_z",
            )
    bodies = []
    for members in groups:
        level, source = None, "shoreline"
        if levels is not None:
            level, source = float(levels[members[0]]), "field"
        shape = geoms[members[0]] if len(members) == 1 else shapely.union_all(geoms[members])
        numbers = tuple(int(features[m]) for m in members)
        bodies.append(WaterBody(index=len(bodies), features=numbers, shape=shape, level=level,
                                source=source))  # fmt: skip
    return bodies


def _polygonal(geom):
    """The polygons of a geometry (an intersection may add lines and points), or None."""
    import shapely

    parts = [p for p in shapely.get_parts(geom) if p.geom_type in ("Polygon", "MultiPolygon")]
    parts = [p for p in parts if not p.is_empty and p.area > 0.0]
    if not parts:
        return None
    return parts[0] if len(parts) == 1 else shapely.union_all(parts)


def points_hull(xy):
    """The convex hull of points ``xy`` (n, 2) as a shapely geometry: a Polygon of the exact
    hull's vertices (:func:`tinbuild.kernels.cells.convex_hull`: collinear points left out,
    counter-clockwise from the lowest (x, y)), so that any set of points with the same hull (a
    batch knows its collection's hull vertices, not every point) gives the same polygon; a line
    or point for degenerate sets. The points surely strictly inside the polygon of the extreme
    points in eight directions are left out first (Akl and Toussaint's heuristic,
    :func:`tinbuild.kernels.cells.hull_candidates`)."""
    import shapely

    from tinbuild.kernels.cells import convex_hull, hull_candidates

    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    x, y = np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1])
    keep = hull_candidates(x, y)
    x, y = np.ascontiguousarray(x[keep]), np.ascontiguousarray(y[keep])
    ring = np.column_stack([x, y])[convex_hull(x, y, np.lexsort((y, x)).astype(np.int64))]
    if len(ring) < 3:
        return shapely.convex_hull(shapely.multipoints(ring))
    return shapely.Polygon(ring)


def _outside(p, q, x, y) -> bool:
    """Whether (x, y) is on or outside the side p -> q of a counter-clockwise hull (exact)."""
    from tinbuild.kernels.predicates import orient2d

    return orient2d(p[0], p[1], q[0], q[1], x, y) <= 0.0


def _crossings_out(area, shape, hull):
    """``area`` with its crossing points (the vertices where a shore crosses the hull's
    sides: neither the shape's vertices nor the hull's) moved out by ulps until they are on or
    outside the side they cross (exact orientation). A crossing rounded inside would leave a
    sliver triangle between it and the hull's side, from the water's edge over the water to
    the next hull vertex; on or outside, the hull simply passes through it."""
    import shapely

    ring = shapely.get_coordinates(hull.exterior)
    if not bool(shapely.is_ccw(hull.exterior)):
        ring = ring[::-1]
    sides = np.stack([ring[:-1], ring[1:]], axis=1)  # (m, 2, 2), counter-clockwise
    given = {tuple(c) for c in shapely.get_coordinates(shape).tolist()}
    given |= {tuple(c) for c in ring.tolist()}

    def moved(xy):
        x, y = float(xy[0]), float(xy[1])
        if (x, y) in given:
            return x, y
        d = [shapely.distance(shapely.Point(x, y), shapely.LineString(s)) for s in sides]
        p, q = sides[int(np.argmin(d))]
        nx, ny = q[1] - p[1], p[0] - q[0]  # the outward normal of a CCW side
        step = 1.0
        while not _outside(p, q, x, y) and step < 2.0**20:
            x = float(xy[0]) + np.sign(nx) * step * np.spacing(abs(xy[0]))
            y = float(xy[1]) + np.sign(ny) * step * np.spacing(abs(xy[1]))
            step *= 2.0
        return x, y

    def remade(part):
        shell = [moved(c) for c in shapely.get_coordinates(part.exterior)]
        holes = [[moved(c) for c in shapely.get_coordinates(r)] for r in part.interiors]
        return shapely.Polygon(shell, holes)

    parts = [remade(part) for part in shapely.get_parts(area)]
    return parts[0] if len(parts) == 1 else shapely.MultiPolygon(parts)


def cut_to(bodies, hull) -> int:
    """Set each body's ``area``: its shape cut to the points' convex ``hull`` (rule 2), the
    crossing points on the hull's sides moved out onto or past them (:func:`_crossings_out`);
    None for a body outside the hull. Returns the number of bodies outside."""
    import shapely

    outside = 0
    for body in bodies:
        area = None
        if hull.geom_type == "Polygon":
            area = _polygonal(shapely.intersection(body.shape, hull))
            if area is not None:
                area = _crossings_out(area, body.shape, hull)
        body.area = area
        if area is None:
            outside += 1
    return outside


#: Points tested against the water at a time (``check`` is called between).
POINTS_PER_CALL = 1 << 20


def covered_points(xy, bodies, check=None, margin=0.0) -> np.ndarray:
    """(n,) bool: the points in (or on the boundary of) a body's area (rule 3), or nearer
    its boundary than ``margin`` (``--tolerance``: such a point would merge with a shore vertex
    and move the shore off its line); each body's ``points_dropped`` is set. ``check()`` is
    called between chunks of points."""
    import shapely

    xy = np.asarray(xy, dtype=np.float64)
    covered = np.zeros(len(xy), dtype=bool)
    inside = [b for b in bodies if b.area is not None]
    if not inside or not len(xy):
        return covered
    union = shapely.union_all([b.area for b in inside])
    if margin > 0:
        union = shapely.buffer(union, margin)
    lo_x, lo_y, hi_x, hi_y = union.bounds
    near = np.flatnonzero(
        (xy[:, 0] >= lo_x) & (xy[:, 0] <= hi_x) & (xy[:, 1] >= lo_y) & (xy[:, 1] <= hi_y)
    )
    shapely.prepare(union)
    hits = []
    for a in range(0, len(near), POINTS_PER_CALL):
        part = near[a : a + POINTS_PER_CALL]
        hits.append(part[shapely.intersects_xy(union, xy[part, 0], xy[part, 1])])
        if check is not None:
            check()
    hit = np.concatenate(hits) if hits else near[:0]
    covered[hit] = True
    for body in inside:
        near = shapely.buffer(body.area, margin) if margin > 0 else body.area
        shapely.prepare(near)
        body.points_dropped = int(
            np.count_nonzero(shapely.intersects_xy(near, xy[hit, 0], xy[hit, 1]))
        )
    return covered


def _rings(geom) -> list[np.ndarray]:
    """Every ring (exterior and holes) of a (Multi)Polygon as a closed (k, 2) array."""
    import shapely

    rings = shapely.get_rings(shapely.get_parts(geom))
    return [shapely.get_coordinates(r) for r in rings]


#: Shore segments handed to the level kernel at a time (``check`` is called between).
SEGMENTS_PER_CALL = 1 << 14


def _pieces(rings, owner, most: int):
    """The rings cut into polylines of at most ``most`` segments (consecutive pieces share a
    vertex: the lowest along a ring is the lowest of its pieces), with their owners."""
    lines, owners = [], []
    for ring, k in zip(rings, owner, strict=True):
        for a in range(0, max(len(ring) - 1, 1), most):
            lines.append(ring[a : a + most + 1])
            owners.append(k)
    return lines, owners


def shoreline_levels(tin, bodies, check=None) -> None:
    """Set the ``level`` of every body that has none: the lowest of the TIN's linear surface
    along the rings of its ``shape`` (rule 4; ``tin`` is the TIN of the points outside every
    body). Bodies outside the extent (no ``area``) are skipped. Raises :class:`InputError` for a
    body whose shoreline nowhere lies on the TIN. ``check()`` is called between batches of
    segments (to stop the run there)."""
    todo = [b for b in bodies if b.level is None and b.area is not None]
    for body, low in zip(todo, lowest_along_shores(tin, todo, check=check), strict=True):
        if not np.isfinite(low):
            raise no_ground(body)
        body.level = float(low)


def no_ground(body) -> InputError:
    """The error of a body whose shoreline nowhere lies on the TIN of the points outside."""
    return InputError(
        f"{opt('flatten')}: the water body of feature(s) "
        f"{', '.join(map(str, body.features))} has no ground around it: its shoreline "
        f"nowhere crosses the TIN of the points outside the water; give its level with "
        f"{opt('flatten_z')}",
        param="flatten",
    )


def lowest_along_shores(tin, bodies, use=None, check=None) -> np.ndarray:
    """(len(bodies),): the lowest of the TIN's linear surface along the rings of each body's
    ``shape``, over the triangles ``use`` (T,) bool names (default: all; a tile of a batch
    gives its owned ones: the lowest over the tiles is then the one run's, the values being the
    same bits in any TIN that holds the triangle); NaN where no such triangle meets them."""
    from tinbuild.kernels.along import lowest_along
    from tinbuild.kernels.locate import interpolate

    out = np.full(len(bodies), np.nan)
    if not bodies:
        return out
    rings, owner = [], []
    for k, body in enumerate(bodies):
        for ring in _rings(body.shape):
            rings.append(ring)
            owner.append(k)
    rings, owner = _pieces(rings, owner, SEGMENTS_PER_CALL)
    sizes = np.array([len(r) for r in rings], dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    coords = np.vstack(rings)
    s = tin._kernel_scale
    xy = np.ascontiguousarray(tin.points[:, :2] * s)
    z = np.ascontiguousarray(tin.points[:, 2])
    tv = np.ascontiguousarray(tin.triangles)
    nb = np.ascontiguousarray(tin.neighbors)
    use = np.ones(len(tv), np.uint8) if use is None else np.asarray(use).astype(np.uint8)
    lo, hi = tin.points[:, :2].min(axis=0), tin.points[:, :2].max(axis=0)
    inside = np.all((coords >= lo) & (coords <= hi), axis=1)
    where = np.full(len(coords), -1, np.int32)
    if inside.any():  # (a vertex outside the bounding box is outside the TIN)
        q = np.ascontiguousarray(coords[inside] * s)
        _, found = interpolate(xy, z, nb, tv, np.ascontiguousarray(q[:, 0]),
                               np.ascontiguousarray(q[:, 1]))  # fmt: skip
        where[inside] = found
    sides = np.asarray(tin.hull_sides)
    hull_tri = np.ascontiguousarray(np.unique(sides[:, 0]).astype(np.int64))
    rx, ry = np.ascontiguousarray(coords[:, 0] * s), np.ascontiguousarray(coords[:, 1] * s)
    stamp = np.full(len(tv), -1, np.int64)
    stack = np.empty(max(len(tv), 1), np.int64)
    low = np.full(len(rings), np.nan)
    seg, first = 0, 0
    while first < len(rings):  # batches of lines of about SEGMENTS_PER_CALL segments
        last = first + 1
        while last < len(rings) and starts[last + 1] - starts[first] <= SEGMENTS_PER_CALL:
            last += 1
        a, b = starts[first], starts[last]
        low[first:last], _, seg = lowest_along(
            xy, z, tv, nb, hull_tri, rx[a:b], ry[a:b], starts[first : last + 1] - a,
            where[a:b], stamp, stack, seg, use,
        )  # fmt: skip
        first = last
        if check is not None:
            check()
    owner = np.asarray(owner)
    for k in range(len(bodies)):
        values = low[owner == k]
        values = values[np.isfinite(values)]
        if values.size:
            out[k] = values.min()
    return out


def shore_lines(bodies, path: str = ""):
    """The shorelines as one hard :class:`~tinbuild.breaklines.LineSet` with z = the level
    (rule 5): every ring of every body's cut area."""
    from tinbuild.breaklines import LineSet

    lines = []
    for body in bodies:
        if body.area is None:
            continue
        for ring in _rings(body.area):
            lines.append(np.column_stack([ring, np.full(len(ring), body.level)]))
    return LineSet(path=path, kind="hard", lines=lines, has_z=np.ones(len(lines), bool),
                   z_fixed=True)  # fmt: skip


def flat_triangles(tin, bodies, n_points: int) -> np.ndarray:
    """(T,) bool: the triangles inside a body; their corners get its level, in ``tin.points``
    (rule 6). ``n_points``: the rows of the triangulated input that were points (the line
    vertices, shorelines included, come after them). Sets each body's ``triangles`` (and
    ``flat``, their numbers); a triangle's centroid is taken from its vertices in (x, y) order
    (:func:`tinbuild.kernels.certify.centroids`), the same bits in any TIN that holds it."""
    import shapely

    from tinbuild.kernels.certify import centroids

    inside = [b for b in bodies if b.area is not None]
    flat = np.zeros(len(tin.triangles), dtype=bool)
    if not inside:
        return flat
    line_vertex = line_vertices(tin, n_points)
    tv = tin.triangles
    candidates = np.flatnonzero(line_vertex[tv].all(axis=1))
    if not candidates.size:
        return flat
    # (the centroid from the vertices in (x, y) order: the same bits in a tile's TIN)
    centroid = centroids(np.ascontiguousarray(tin.points, dtype=np.float64),
                         np.ascontiguousarray(tv[candidates], dtype=np.int32))  # fmt: skip
    areas = [b.area for b in inside]
    hit, body = shapely.STRtree(areas).query(shapely.points(centroid), predicate="intersects")
    z = tin.points[:, 2]
    for k, b in enumerate(inside):
        mine = candidates[hit[body == k]]
        flat[mine] = True
        z[tv[mine].ravel()] = b.level
        b.triangles, b.flat = int(len(mine)), mine
    tin._surface = None  # (interpolate's copy of z)
    return flat


def line_vertices(tin, n_points: int) -> np.ndarray:
    """(P,) bool: the TIN's vertices that are line vertices or crossing points (those of
    the rows after the first ``n_points``, the points; a vertex both is a line vertex): only
    triangles whose corners all are can be flat (:func:`flat_triangles`)."""
    poi = np.asarray(tin.point_of_input)
    line_vertex = np.ones(len(tin.points), dtype=bool)  # crossing points are not points
    points, lines = poi[:n_points], poi[n_points:]
    line_vertex[points[points >= 0]] = False  # (-1: a point the simplification left out)
    line_vertex[lines[lines >= 0]] = True
    return line_vertex


@dataclass
class Flattening:
    """What a run's flattening found (the report's ``flatten`` section)."""

    path: str
    field: str | None
    polygons: int
    bodies: list = field(default_factory=list)
    outside: int = 0  # bodies outside the points' hull, left out

    def as_dict(self) -> dict:
        used = [b for b in self.bodies if b.area is not None]
        return {
            "file": self.path,
            "field": self.field,
            "polygons": self.polygons,
            "water_bodies": [b.as_dict() for b in used],
            "outside_hull": self.outside,
            "points_dropped": int(sum(b.points_dropped for b in used)),
            "triangles": int(sum(b.triangles for b in used)),
        }
