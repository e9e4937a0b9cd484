"""Breaklines turned into TIN points and constraint segments (the files are read by
:func:`tinbuild.io.read.lines_in.read_lines`).

Decisions (documented in the README):

- Line vertices become TIN points, after the input points (so ``--duplicates first`` keeps a
  point's z where a line vertex falls on it; line vertices shared by several lines merge).
- z: a line with Z uses its own z (``z_mode="line"``, the default), or the points' surface
  (``z_mode="surface"``). A line without Z always takes the surface: the linear TIN of the
  points alone, interpolated at each vertex (as ArcGIS does for Z-less breaklines).
- Z-less lines have no surface beyond the points' TIN: their parts outside it are cut off at
  its boundary (shapely/GEOS intersection with the hull polygon), with a warning that counts
  the lines cut and dropped. Lines with Z are data: they are kept whole and extend the TIN.
- A breakline file none of whose lines comes near the points (every line outside the points'
  hull, for Z-less lines, or outside their bounding box, for lines with Z) is an error: it is
  almost always a CRS mix-up.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tinbuild.errors import InputError


@dataclass
class LineSet:
    """The lines of one file: ``lines`` a list of (k, 3) arrays (z NaN where the file has
    none), ``has_z`` per line, the ``kind`` ("hard" / "soft") and the file's CRS.
    ``z_fixed``: the lines keep their own z whatever ``z_mode`` says (the shorelines of
    ``--flatten``, at their water level)."""

    path: str
    kind: str
    lines: list
    has_z: np.ndarray
    crs: object = None
    warnings: list = field(default_factory=list)
    z_fixed: bool = False


def clip_rings(area) -> list:
    """The boundary rings of a clip area as (k, 3) lines with NaN z (they take the surface)."""
    import shapely

    rings = shapely.get_parts(shapely.get_parts(area.boundary))
    out = []
    for ring in rings:
        xy = shapely.get_coordinates(ring)
        out.append(np.column_stack([xy, np.full(len(xy), np.nan)]))
    return out


@dataclass
class Assembled:
    points: np.ndarray  # (N + V, 3): the input points, then the line vertices
    segments: np.ndarray  # (S, 2) rows of ``points``
    kinds: np.ndarray  # (S,) "hard" / "soft"
    warnings: list
    lines_in: int = 0
    lines_cut: int = 0
    lines_dropped: int = 0
    vertices: int = 0
    line_rows: np.ndarray | None = None  # :func:`pieces_in`: the line rows kept (of those after
    # the points), None: all


def line_jobs(sets, z_mode="line", extra_soft=()) -> list:
    """``(line (k, 3), kind, needs the surface's z, set index)`` of every line, in the order
    :func:`assemble` takes them (``extra_soft``: the clip rings, set index -1)."""
    if z_mode not in ("line", "surface"):
        raise InputError(f"unknown breakline z source {z_mode!r}: use 'line' or 'surface'")
    jobs = []
    for si, s in enumerate(sets):
        for line, hz in zip(s.lines, s.has_z, strict=True):
            jobs.append((line, s.kind, (not hz) or (z_mode == "surface" and not s.z_fixed), si))
    for line in extra_soft:
        jobs.append((line, "soft", True, -1))
    return jobs


def surface_xy(jobs, cut) -> np.ndarray:
    """(k, 2): the vertices that take the points' surface z (those of the pieces of ``cut``,
    :func:`cut_lines`), in the order :func:`assemble` asks for them."""
    xy = [p for parts in cut.pieces if parts is not None for p in parts]
    return np.vstack(xy) if xy else np.empty((0, 2))


def surface_at(tin, xy) -> np.ndarray:
    """z of the TIN's linear surface at ``xy`` (k, 2) (NaN outside), computed the same way in
    any TIN that holds the triangle: at a vertex its z; on an edge, along the edge from its
    lower end (in x, then y); inside a triangle, its plane from its lowest vertex. (The plane
    from whichever corner a TIN stores first, or either triangle of an edge, could differ in
    the last bits: a tile of a batch must give the one run's z.)"""
    from tinbuild.kernels.predicates import orient2d

    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    out, where = tin.interpolate(xy, triangles=True)
    found = np.flatnonzero(where >= 0)
    if not len(found):
        return out
    P = tin.points
    t = tin.triangles[where[found]].astype(np.int64)
    # the corners in (x, y) order (three compare-and-swaps: the corners are distinct)
    for i, j in ((0, 1), (1, 2), (0, 1)):
        xi, xj = P[t[:, i], 0], P[t[:, j], 0]
        swap = (xj < xi) | ((xj == xi) & (P[t[:, j], 1] < P[t[:, i], 1]))
        t[swap, i], t[swap, j] = t[swap, j], t[swap, i]
    qx, qy = xy[found, 0], xy[found, 1]
    X, Y, Z = P[t, 0], P[t, 1], P[t, 2]
    ax, ay = X[:, 0], Y[:, 0]
    area = (X[:, 1] - ax) * (Y[:, 2] - ay) - (Y[:, 1] - ay) * (X[:, 2] - ax)
    wb = ((qx - ax) * (Y[:, 2] - ay) - (qy - ay) * (X[:, 2] - ax)) / area
    wc = ((X[:, 1] - ax) * (qy - ay) - (Y[:, 1] - ay) * (qx - ax)) / area
    z = Z[:, 0] + wb * (Z[:, 1] - Z[:, 0]) + wc * (Z[:, 2] - Z[:, 0])
    # at a corner: its z (set last); on a side: decided exactly where the floating point
    # cannot tell (line vertices that are points too are corners: left out of the side tests)
    corner = (X == qx[:, None]) & (Y == qy[:, None])
    off = ~corner.any(axis=1)
    for a, b in ((0, 1), (0, 2), (1, 2)):
        t1 = (X[:, b] - X[:, a]) * (qy - Y[:, a])
        t2 = (Y[:, b] - Y[:, a]) * (qx - X[:, a])
        # |t1 - t2| above 1e-14 (|t1| + |t2|) (the rounding of three operations is below 4
        # ulps of that): the sign is not 0, the point is off that side
        for i in np.flatnonzero(off & (np.abs(t1 - t2) <= 1e-14 * (np.abs(t1) + np.abs(t2)))):
            if orient2d(X[i, a], Y[i, a], X[i, b], Y[i, b], qx[i], qy[i]) != 0.0:
                continue
            dx, dy = X[i, b] - X[i, a], Y[i, b] - Y[i, a]
            f = (qx[i] - X[i, a]) / dx if abs(dx) >= abs(dy) else (qy[i] - Y[i, a]) / dy
            z[i] = Z[i, a] + f * (Z[i, b] - Z[i, a])
    for k in range(3):  # at a corner: its z
        at = corner[:, k]
        z[at] = Z[at, k]
    out[found] = z
    return out


def assemble(points, sets, *, z_mode="line", surface=None, extra_soft=(), near=True,
             surface_z=None, hull=None, cut=()):  # fmt: skip
    """Line vertices appended to the points, segments between consecutive vertices.

    ``surface`` is a callable returning the Tin of the points alone (built only when some line
    needs surface z); ``extra_soft`` lines (the --clip boundary) are added as soft lines
    taking the surface z. ``near``: a file none of whose lines comes near the points is an
    error (False in a tile, whose points are a part of the collection's). A line that takes the
    surface z and leaves the points' TIN is cut at its convex hull (:func:`_cut_at_hull`).
    ``surface_z``: the surface's z at :func:`surface_xy` of the lines cut (a tile's: computed
    for the batch), instead of ``surface``, with ``cut`` the lines that leave the hull (their
    numbers in :func:`line_jobs`: ``Cut.outside``) and ``hull`` its ring (:func:`hull_ring`).

    Whole arrays, not line by line (a road network or a parcel map is thousands of two-vertex
    features): only a line that leaves the surface it takes its z from is cut one by one."""
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    jobs = line_jobs(sets, z_mode, extra_soft)
    tin0 = None
    if any(j[2] for j in jobs) and surface_z is None:
        tin0 = surface()
    if not jobs:
        return Assembled(points=points, segments=np.zeros((0, 2), np.int64),
                         kinds=np.zeros(0, "<U4"), warnings=[])  # fmt: skip
    lens = np.array([len(j[0]) for j in jobs], np.int64)
    need = np.array([j[2] for j in jobs], bool)
    xyz = np.concatenate([j[0] for j in jobs]).astype(np.float64, copy=False)  # ((k, 3) each)
    owner = np.repeat(np.arange(len(jobs)), lens)
    rows = need[owner]
    if surface_z is None:
        # the surface z of every vertex that needs it, in one call: the kernel walks from each
        # vertex to the next along the lines instead of from the TIN's first triangle each time
        if rows.any():
            xyz[rows, 2] = surface_at(tin0, xyz[rows, :2])
        outside = np.bincount(owner, weights=np.isnan(xyz[:, 2]) & rows, minlength=len(jobs)) > 0
        if outside.any():
            hull = hull_ring(tin0.points[tin0.hull_table[:, 1], :2])
    else:
        outside = np.zeros(len(jobs), bool)
        outside[np.asarray(cut, np.int64)] = True
    leaving = np.flatnonzero(outside)
    starts = np.concatenate([[0], np.cumsum(lens)])
    cuts = _cut_at_hull(hull, [xyz[starts[i] : starts[i + 1], :2] for i in leaving])
    pieces = dict(zip(leaving.tolist(), cuts, strict=True))
    _pieces_z(pieces, xyz, rows, outside, owner, tin0, surface_z)
    n_cut = sum(1 for p in pieces.values() if p)
    dropped = len(pieces) - n_cut
    if near:
        what = "TIN" if tin0 is not None else "extent"
        lo, hi = points[:, :2].min(axis=0), points[:, :2].max(axis=0)
        _check_near(sets, jobs, xyz, owner, need, outside, pieces, lo, hi, what)
    # the pieces in the lines' order: a line whole, or the pieces of a line that was cut
    blocks, sizes, kind_of = [], [], []
    prev = 0
    for i in [*sorted(pieces), len(jobs)]:
        keep = np.flatnonzero(lens[prev:i] >= 2) + prev
        if len(keep):
            blocks.append(xyz[starts[prev] : starts[i]][lens[owner[starts[prev] : starts[i]]] >= 2])
            sizes.append(lens[keep])
            kind_of.append(np.array([jobs[k][1] for k in keep], "<U4"))
        for piece in pieces.get(i, ()):
            blocks.append(piece)
            sizes.append(np.array([len(piece)], np.int64))
            kind_of.append(np.array([jobs[i][1]], "<U4"))
        prev = i + 1
    warning = Cut(pieces=[], cut=n_cut, dropped=dropped).warning
    sizes = np.concatenate(sizes) if sizes else np.zeros(0, np.int64)
    total = int(sizes.sum())
    last = np.cumsum(sizes) - 1  # the rows of each piece's last vertex
    first = np.ones(total, bool)
    first[last] = False
    seg = n + np.flatnonzero(first)
    return Assembled(
        points=np.vstack([points, *blocks]) if blocks else points,
        segments=np.column_stack([seg, seg + 1]).astype(np.int64),
        kinds=np.repeat(np.concatenate(kind_of), sizes - 1) if kind_of else np.zeros(0, "<U4"),
        warnings=[warning] if warning else [],
        lines_in=len(jobs),
        lines_cut=n_cut,
        lines_dropped=dropped,
        vertices=total,
    )


def _pieces_z(pieces: dict, xyz, rows, outside, owner, tin0, surface_z) -> None:
    """The surface z of the pieces (k, 2) of the lines cut (made (k, 3) in place); with
    ``surface_z`` (in :func:`surface_xy`'s order: each line that takes the surface, whole or its
    pieces) that of the vertices of the lines kept whole too, else those come from ``tin0``."""
    cut = [len(p) for i in sorted(pieces) for p in pieces[i]]
    if surface_z is None:
        if cut:  # (one call for all the pieces)
            z = iter(np.split(surface_at(tin0, np.vstack([p for i in sorted(pieces)
                                                          for p in pieces[i]])),
                              np.cumsum(cut)[:-1]))  # fmt: skip
            for i in sorted(pieces):
                pieces[i] = [np.column_stack([p, next(z)]) for p in pieces[i]]
        return
    flat = np.asarray(surface_z, dtype=np.float64)
    whole = rows & ~outside[owner]
    if len(flat) != int(whole.sum()) + sum(cut) or np.isnan(flat).any():
        raise InputError("a breakline or clip ring leaves the points' surface in a tile "
                         "(please report)")  # fmt: skip
    size = np.bincount(owner, minlength=len(outside))  # each line's vertices, or its pieces'
    for i, parts in pieces.items():
        size[i] = sum(len(p) for p in parts)
    taker = np.flatnonzero(np.bincount(owner, weights=rows, minlength=len(outside)) > 0)
    mask = np.repeat(~outside[taker], size[taker])
    xyz[whole, 2] = flat[mask]
    rest = iter(np.split(flat[~mask], np.cumsum(cut)[:-1]) if cut else ())
    for i in sorted(pieces):
        pieces[i] = [np.column_stack([p, next(rest)]) for p in pieces[i]]


def line_points(sets, *, z_mode, extra_soft, hull, duplicates, threads=None) -> np.ndarray:
    """(k, 2): the points the lines add to a TIN, in the order of its rows after the input
    points -- their vertices as :func:`assemble` cuts them at ``hull``, then the crossing points
    :func:`arrangement` makes among them -- whatever the points (a batch asks the value surface
    there: ``value`` with lines; the xy do not depend on the vertices' z)."""
    return line_pieces(sets, z_mode=z_mode, extra_soft=extra_soft, hull=hull,
                       duplicates=duplicates, threads=threads)[0]  # fmt: skip


def line_pieces(sets, *, z_mode, extra_soft, hull, duplicates, threads=None) -> tuple:
    """``(xy (k, 2), segments (s, 2))``: :func:`line_points` and the pieces of
    :func:`arrangement` between them (rows counted from the first line point): those a run
    over any points triangulates (:func:`pieces_in` chooses among them)."""
    jobs = line_jobs(sets, z_mode, extra_soft)
    cut = cut_lines(jobs, hull)
    dummy = np.zeros(len(surface_xy(jobs, cut)))
    asm = assemble(np.empty((0, 3)), sets, z_mode=z_mode, extra_soft=extra_soft, near=False,
                   surface_z=dummy, hull=hull, cut=cut.outside)  # fmt: skip
    asm, _ = arrangement(asm, 0, duplicates=duplicates, threads=threads)
    return np.ascontiguousarray(asm.points[:, :2]), np.asarray(asm.segments, np.int64)


def hull_ring(xy) -> np.ndarray:
    """(k, 2): the vertices of the convex hull of the points ``xy``, counter-clockwise from the
    lowest (x, y), collinear points left out (exact): the same ring from any set of points with
    that hull (all the points, the TIN's hull vertices, a batch's store:
    :attr:`tinbuild.collection.index.Store.hull`)."""
    from tinbuild.kernels.cells import convex_hull

    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if not len(xy):
        return np.empty((0, 2))
    x, y = np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1])
    return xy[convex_hull(x, y, np.lexsort((y, x)).astype(np.int64))]


def in_hull(ring, xy) -> np.ndarray:
    """(k,) bool: each point of ``xy`` in the closed convex polygon ``ring`` (counter-clockwise,
    :func:`hull_ring`), exactly (a float filter, orient2d where it cannot tell) -- as the
    TIN of the points locates it (:meth:`tinbuild.tin.Tin.interpolate` is not NaN)."""
    from tinbuild.kernels.predicates import orient2d

    ring = np.asarray(ring, dtype=np.float64).reshape(-1, 2)
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(ring) < 3:
        return np.zeros(len(xy), bool)
    lo, hi = ring.min(axis=0), ring.max(axis=0)
    out = np.any((xy < lo) | (xy > hi), axis=1)
    for a, b in zip(ring, np.roll(ring, -1, axis=0), strict=True):
        o = (b[0] - a[0]) * (xy[:, 1] - a[1]) - (b[1] - a[1]) * (xy[:, 0] - a[0])
        scale = np.abs(b - a).max() * np.abs(xy - a).max(axis=1)
        out |= o < -1e-12 * scale  # surely right of the edge: outside
        for k in np.flatnonzero(~out & (np.abs(o) <= 1e-12 * scale)):  # decided exactly
            out[k] = orient2d(a[0], a[1], b[0], b[1], xy[k, 0], xy[k, 1]) < 0.0
    return ~out


@dataclass
class Cut:
    """:func:`cut_lines`: per line, None (it keeps its own z) or the (k, 2) pieces of it that
    take the surface z (the line whole, or its pieces inside the hull); how many lines were cut
    and dropped, and the warning that says so."""

    pieces: list
    cut: int = 0
    dropped: int = 0
    outside: list = field(default_factory=list)  # the lines cut (their numbers in the jobs)

    @property
    def warning(self) -> str:
        if not (self.cut or self.dropped):
            return ""
        return (f"breaklines without z have no surface beyond the points' TIN: {self.cut} "
                f"line(s) cut at its edge, {self.dropped} outside it dropped")  # fmt: skip


def cut_lines(jobs, hull) -> Cut:
    """The lines of :func:`line_jobs` that take the points' surface z, cut at the closed
    convex ``hull`` of the points (:func:`hull_ring`; the points' TIN covers it exactly) as
    :func:`assemble` cuts them: a line inside it whole stays, one that leaves it is cut
    (:func:`_cut_at_hull`). From the lines and the ring alone: a batch's tiles cut the very
    same pieces as the one run."""
    out = Cut(pieces=[])
    lines = [j[0][:, :2] for j in jobs if j[2]]
    inside = iter(np.split(in_hull(hull, np.vstack(lines)), np.cumsum([len(xy) for xy in lines])
                           [:-1]) if lines else ())  # fmt: skip
    for k, (line, _, need_surface, _) in enumerate(jobs):
        if not need_surface:
            out.pieces.append(None)
        elif next(inside).all():
            out.pieces.append([line[:, :2]])
        else:
            out.pieces.append(None)
            out.outside.append(k)
    for k, parts in zip(out.outside, _cut_at_hull(hull, [jobs[k][0][:, :2] for k in out.outside]),
                        strict=True):  # fmt: skip
        out.pieces[k] = parts
        out.cut += bool(parts)
        out.dropped += not parts
    return out


def _cut_at_hull(hull, lines) -> list:
    """For each line (k, 2): its pieces (k, 2) inside the closed convex ``hull`` (a ring): its
    intersection with it (GEOS), each part's ends pulled inside where the rounding left them
    out (:func:`_pull_ends_inside`), the vertices still outside dropped, then parts of fewer
    than 2 vertices. All the lines at once: a clip polygon or a road network larger than the
    data is cut in hundreds of places."""
    import shapely

    out = [[] for _ in lines]
    if not lines:
        return out
    polygon = shapely.Polygon(hull)
    shapely.prepare(polygon)
    geoms = np.array([shapely.LineString(xy) if len(xy) > 1 else shapely.Point(xy[0])
                      for xy in lines], dtype=object)  # fmt: skip
    parts, owner = shapely.get_parts(shapely.intersection(geoms, polygon), return_index=True)
    keep = (shapely.get_type_id(parts) == 1) & ~shapely.is_empty(parts)  # LineStrings
    parts, owner = parts[keep], owner[keep]
    if not len(parts):
        return out
    coords, which = shapely.get_coordinates(parts, return_index=True)
    ends = np.r_[np.flatnonzero(np.diff(which)) + 1, len(coords)].tolist()
    pxys = [coords[a:b].copy() for a, b in zip([0, *ends[:-1]], ends, strict=True)]
    _pull_ends_inside(hull, pxys)
    ok = np.split(in_hull(hull, np.vstack(pxys)), np.cumsum([len(p) for p in pxys])[:-1])
    for line, pxy, good in zip(owner.tolist(), pxys, ok, strict=True):
        if good.sum() >= 2:
            out[line].append(pxy[good])
    return out


def check_near(sets, jobs, cut, lo, hi, what: str) -> None:
    """:func:`assemble`'s error for a file none of whose lines comes near the points, from the
    lines cut (``cut``: :func:`cut_lines`) and the points' extent (``lo``, ``hi``): a batch's."""
    lens = np.array([len(j[0]) for j in jobs], np.int64)
    if not len(lens):
        return
    xyz = np.concatenate([j[0] for j in jobs]).astype(np.float64, copy=False)  # ((k, 3) each)
    owner = np.repeat(np.arange(len(jobs)), lens)
    need = np.array([j[2] for j in jobs], bool)
    outside = np.zeros(len(jobs), bool)
    outside[np.asarray(cut.outside, np.int64)] = True
    pieces = {int(i): cut.pieces[i] for i in np.flatnonzero(outside)}
    _check_near(sets, jobs, xyz, owner, need, outside, pieces, lo, hi, what)


def _check_near(sets, jobs, xyz, owner, need, outside, pieces, lo, hi, what) -> None:
    """A line file none of whose lines comes near the points is an error (a different CRS?):
    near is a line that takes the surface z and keeps a piece, or another line with a vertex
    in the points' bounding box (``lo``, ``hi``) or crossing it."""
    si = np.array([j[3] for j in jobs], np.int64)
    inbox = np.all((xyz[:, :2] >= lo) & (xyz[:, :2] <= hi), axis=1)
    near = np.bincount(owner, weights=inbox, minlength=len(jobs)) > 0
    near[need] = True
    near[outside] = [bool(pieces[int(i)]) for i in np.flatnonzero(outside)]
    for k, s in enumerate(sets):
        mine = np.flatnonzero(si == k)
        if near[mine].any():
            continue
        if any(_crosses_box(xyz[owner == i, :2], lo, hi) for i in mine if not need[i]):
            continue
        raise InputError(
            f"breakline file {s.path}: every line lies outside the points' {what} "
            "(a different CRS?)"
        )


def _crosses_box(xy, lo, hi) -> bool:
    import shapely

    box = shapely.box(lo[0], lo[1], hi[0], hi[1])
    if len(xy) < 2:
        return False
    return bool(shapely.intersects(shapely.LineString(xy), box))


def _pull_ends_inside(hull, pieces) -> None:
    """Lines cut at the hull boundary may end a rounding error outside it: move such an end
    towards its neighbour by a tiny fraction of the segment until it is inside (in place; the
    first ends of every piece, then the last ones, each test over all the pieces at once)."""
    idx = [i for i, p in enumerate(pieces) if len(p) >= 2]
    if not idx:
        return
    for end, nb in ((0, 1), (-1, -2)):
        at = np.array([pieces[i][end] for i in idx])
        near = np.array([pieces[i][nb] for i in idx])
        todo = np.flatnonzero(~in_hull(hull, at))
        for f in (2.0**-40, 2.0**-30, 2.0**-20):
            if not len(todo):
                break
            q = at[todo] + f * (near[todo] - at[todo])
            inside = in_hull(hull, q)
            for j, p in zip(todo[inside].tolist(), q[inside], strict=True):
                pieces[idx[j]][end] = p
            todo = todo[~inside]


def arrangement(asm: Assembled, n: int, *, duplicates: str, threads=None):
    """The lines' crossings made among the lines alone: ``(assembled, stats)``.

    The crossing points of the breaklines (and clip rings) are computed by inserting their
    segments into the TIN of their own vertices alone (the points ``asm.points[n:]``), not into
    the points' TIN: the kernel computes a crossing from the pieces the segments are cut into
    as it goes (:mod:`tinbuild.kernels.constrain`), and among the points those pieces would
    depend on every point the lines pass through exactly, and on the points near each crossing.
    Among the lines alone the crossings depend on the lines only, so a tile that holds every
    line computes the very same crossing points, bit for bit, whatever points it loaded
    (:mod:`tinbuild.collection`). The result: the points with the crossing points appended
    (``z`` interpolated along the lines from their vertices' z, those merged among the lines by
    ``duplicates``) and the segments replaced by the constrained edges of that TIN (they cross
    nowhere: inserted among the points they can only be split at points they run through
    exactly, which adds no coordinate). ``stats``: that TIN's :class:`tinbuild.tin.TinStats`
    (None when no segment crosses another: ``asm`` is returned as it is).

    When at most half of them cross another properly, only those go in (exact,
    :mod:`tinbuild.kernels.crossings`; a road net with a few bridges, lines across contours):
    the others are kept whole, as the final TIN splits them where they pass through a point
    anyway; if a rounded crossing point then puts a piece across one of them, every segment
    goes in. Either way a function of the lines alone, the same in every tile."""

    if len(asm.segments) < 2:
        return asm, None
    lines = asm.points[n:]
    found = _crossing_pairs(lines, asm.segments - n)
    if found is not None and len(found[0]) == 0:
        return asm, None  # (no crossing point to make: the lines as they are)
    if found is not None:
        pairs, near, pad = found
        out = _split_directly(asm, n, pairs, near, pad, duplicates)
        if out is not None:
            return out
        crossing = np.zeros(len(asm.segments), bool)
        crossing[pairs.ravel()] = True
        if 2 * np.count_nonzero(crossing) <= len(crossing):
            # (most segments cross: arranging them all costs less than checking the parts after)
            out = _arranged_in_part(asm, crossing, duplicates, threads)
            if out is not None:
                return out
    return _arranged(asm, n, duplicates, threads)


@dataclass
class ArrangedStats:
    """What :func:`_split_directly` did, named as in :class:`tinbuild.tin.TinStats` (the
    counts the pipeline adds to the final TIN's)."""

    crossing_points: int
    segments_zero_length: int
    seconds_constrain: float
    segment_splits_at_points: int = 0
    segment_overlaps: int = 0
    crossings_on_points: int = 0
    constraint_crossed_flips: int = 0


def _split_directly(asm: Assembled, n: int, pairs, near, pad: float, duplicates: str):
    """:func:`arrangement` made directly (:func:`tinbuild.kernels.crossings.split_at_crossings`):
    every crossing point computed from the two segments' own ends, each segment cut at its
    crossing points: ``(assembled, stats)``, or None when the constrain kernel must make it
    (crossing points that cluster, a rounded one that put a piece across another, or line
    vertices at one place with different z: the kernel merges those first).

    A road net or a grid of survey lines crosses at points apart from each other: this costs a
    fraction of inserting every segment into the lines' TIN, and its crossing points depend on
    the two segments alone (not on the order the kernel would meet them)."""
    import dataclasses
    import time

    from tinbuild.kernels.crossings import split_at_crossings

    t0 = time.perf_counter()
    lines = asm.points[n:]
    if not _one_z_a_place(lines, duplicates):
        return None
    xy = lines[:, :2]
    seg = asm.segments - n
    zero = (xy[seg[:, 0]] == xy[seg[:, 1]]).all(axis=1)
    if zero.any():
        return None  # (the kernel drops and counts those)
    kind = np.where(asm.kinds == "hard", 1, 2).astype(np.uint8)
    status, points, pieces = split_at_crossings(
        np.ascontiguousarray(xy, dtype=np.float64), np.ascontiguousarray(lines[:, 2]), kind,
        np.ascontiguousarray(seg, dtype=np.int64), pairs, near, pad,
    )  # fmt: skip
    if status != 0:
        return None
    kinds = np.repeat(asm.kinds, np.bincount(pairs.ravel(), minlength=len(seg)) + 1)
    out = dataclasses.replace(asm, points=np.vstack([asm.points, points]), segments=pieces + n,
                              kinds=kinds)  # fmt: skip
    return out, ArrangedStats(crossing_points=len(points), segments_zero_length=0,
                              seconds_constrain=time.perf_counter() - t0)  # fmt: skip


def _one_z_a_place(lines, duplicates: str) -> bool:
    """Whether line vertices at one place all have one z (NaN counting as one), so that
    merging them by ``duplicates`` changes no z the crossing points interpolate."""
    if duplicates not in ("first", "last", "mean", "min", "max", "error"):
        return False
    order = np.lexsort((lines[:, 1], lines[:, 0]))
    p = lines[order]
    same = (p[1:, 0] == p[:-1, 0]) & (p[1:, 1] == p[:-1, 1])
    if not same.any():
        return True
    za, zb = p[1:, 2][same], p[:-1, 2][same]
    return bool(np.all((za == zb) | (np.isnan(za) & np.isnan(zb))))


def _arranged_in_part(asm: Assembled, crossing, duplicates: str, threads):
    """:func:`arrangement` of the segments that cross another (``crossing``) among their own
    vertices, the other segments kept whole: ``(assembled, stats)``, or None when a rounded
    crossing point put a piece across one of the others (then every segment goes in)."""
    import dataclasses

    used = np.unique(asm.segments[crossing].ravel())  # their vertices' rows
    row = np.full(len(asm.points), -1, np.int64)
    row[used] = np.arange(len(used))
    sub = dataclasses.replace(asm, points=asm.points[used], segments=row[asm.segments[crossing]],
                              kinds=asm.kinds[crossing])  # fmt: skip
    out, stats = _arranged(sub, 0, duplicates, threads)
    if stats is None:
        return asm, None
    k = len(used)
    back = np.concatenate([used, len(asm.points) + np.arange(len(out.points) - k)])
    rest = asm.segments[~crossing]
    segments = np.vstack([back[out.segments], rest])
    points = np.vstack([asm.points, out.points[k:]])
    if _may_cross(points, segments):
        return None
    xy = asm.points[:, :2]
    zero = int(np.count_nonzero((xy[rest[:, 0]] == xy[rest[:, 1]]).all(axis=1)))
    kinds = np.concatenate([out.kinds, asm.kinds[~crossing]])
    out = dataclasses.replace(asm, points=points, segments=segments, kinds=kinds)
    return out, dataclasses.replace(stats, segments_zero_length=stats.segments_zero_length + zero)


def _crossing_pairs(xy, seg):
    """``(pairs, near, pad)``: the pairs (i, j), i < j, of the segments that cross properly
    (exact), and those that do not but come within ``pad`` of each other, far over the
    rounding of a crossing point (64 times
    :func:`tinbuild.kernels.crossings.split_at_crossings`' cluster bound); or None when
    telling would take too long (:func:`tinbuild.kernels.crossings.crossing_pairs`)."""
    from tinbuild.kernels.crossings import crossing_pairs
    from tinbuild.tin import _power_of_two_scale

    xy = np.ascontiguousarray(xy[:, :2], dtype=np.float64)
    big = float(np.abs(xy).max()) if len(xy) else 0.0
    if not np.isfinite(big):
        return None
    scale = _power_of_two_scale(big)
    xy = xy * scale  # (exact: no orientation changes sign)
    seg = np.ascontiguousarray(seg, dtype=np.int64)
    longest = float(np.hypot(*(xy[seg[:, 1]] - xy[seg[:, 0]]).T).max()) if len(seg) else 0.0
    pad = 64.0 * 16.0 * (8.0 * float(np.spacing(big * scale)) + longest * 2.0**-48)
    found, pairs, near = crossing_pairs(xy, seg, np.int64(64 * len(seg) + 1_000_000), pad)
    return (pairs, near, pad / scale) if found >= 0 else None


def _scaled_xy(xy):
    """The lines' x, y brought by a power of two into the predicates' range (exact: no
    orientation changes sign), or None for a non-finite coordinate."""
    from tinbuild.tin import _power_of_two_scale

    xy = np.ascontiguousarray(xy[:, :2], dtype=np.float64)
    big = float(np.abs(xy).max()) if len(xy) else 0.0
    if not np.isfinite(big):
        return None
    return xy * _power_of_two_scale(big)


def _arranged(asm: Assembled, n: int, duplicates: str, threads):
    """:func:`arrangement` of every segment of ``asm``: the TIN of the lines' vertices with
    them, its constrained edges as the new segments."""
    import dataclasses

    from tinbuild.errors import DegenerateInputError
    from tinbuild.tin import triangulate

    lines = asm.points[n:]
    try:
        tin = triangulate(lines, duplicates=duplicates, segments=asm.segments - n,
                          segment_kinds=asm.kinds, threads=threads)  # fmt: skip
    except DegenerateInputError:
        if _degenerate(lines):
            return asm, None  # all on one line: no segment crosses another properly
        raise
    if tin.stats.crossing_points == 0:
        return asm, None  # (the segments as they are make the same TIN)
    rep = np.asarray(tin.input_index, np.int64)
    new = np.flatnonzero(rep < 0)  # the crossing points (after the lines' vertices)
    row = np.where(rep >= 0, n + rep, -1)
    row[new] = len(asm.points) + np.arange(len(new))
    edges, kind = tin.edge_table, np.asarray(tin.edge_constraint)
    k = np.flatnonzero(kind)
    segments = np.column_stack([row[edges[k, 0]], row[edges[k, 1]]]).astype(np.int64)
    kinds = np.where(kind[k] == 1, "hard", "soft")
    points = np.vstack([asm.points, tin.points[new]])
    out = dataclasses.replace(asm, points=points, segments=segments, kinds=kinds)
    return out, tin.stats


def _may_cross(xy, seg) -> bool:
    """Whether two of the segments may cross properly (:mod:`tinbuild.kernels.crossings`:
    exact; True also when telling would take too long)."""
    from tinbuild.kernels.crossings import any_crossing

    xy = _scaled_xy(xy)
    if xy is None:
        return True
    seg = np.ascontiguousarray(seg, dtype=np.int64)
    return any_crossing(xy, seg, np.int64(64 * len(seg) + 1_000_000)) != 0


def _degenerate(xy) -> bool:
    """Fewer than 3 distinct points, or all on one line (exact)."""
    from tinbuild.kernels.predicates import orient2d

    p = np.unique(np.asarray(xy, np.float64)[:, :2], axis=0)
    if len(p) < 3:
        return True
    a, b = p[0], p[-1]
    return all(orient2d(a[0], a[1], b[0], b[1], q[0], q[1]) == 0.0 for q in p[1:-1])


def pieces_in(asm: Assembled, n: int, box, also=None):
    """A tile's breaklines: ``(assembled, left_out)``, the pieces (segments of
    :func:`arrangement`, which cross nowhere) whose bounding box meets the closed ``box``, and
    those ``also`` (s,) bool names, with the line vertices they use (the others dropped), and
    ``left_out`` (k, 4) the boxes (x0, y0, x1, y1) of the pieces left out. A tile triangulates
    only these: its certificate then checks that no piece left out comes near a triangle at
    its core."""
    import dataclasses

    xy = asm.points[:, :2]
    a, b = xy[asm.segments[:, 0]], xy[asm.segments[:, 1]]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    meets = pieces_meeting(lo, hi, box)
    if also is not None:
        meets |= also
    left_out = np.column_stack([lo[~meets], hi[~meets]])
    if meets.all():
        return asm, left_out
    seg = asm.segments[meets]
    used = np.zeros(len(asm.points), bool)
    used[:n] = True
    used[seg.ravel()] = True
    row = np.cumsum(used) - 1
    out = dataclasses.replace(asm, points=asm.points[used], segments=row[seg],
                              kinds=asm.kinds[meets], vertices=int(used[n:].sum()),
                              line_rows=np.flatnonzero(used[n:]))  # fmt: skip
    return out, left_out


def pieces_meeting(lo, hi, box) -> np.ndarray:
    """(s,) bool: the pieces whose bounding box (``lo``, ``hi``: (s, 2)) meets the closed
    ``box`` (x0, y0, x1, y1)."""
    x0, y0, x1, y1 = box
    return (lo[:, 0] <= x1) & (hi[:, 0] >= x0) & (lo[:, 1] <= y1) & (hi[:, 1] >= y0)
