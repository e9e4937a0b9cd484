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
    # the corners in (x, y) order
    key = np.lexsort((P[t, 1].ravel(), P[t, 0].ravel(), np.repeat(np.arange(len(t)), 3)))
    t = t.ravel()[key].reshape(-1, 3)
    qx, qy = xy[found, 0], xy[found, 1]
    X, Y, Z = P[t, 0], P[t, 1], P[t, 2]
    ax, ay = X[:, 0], Y[:, 0]
    area = (X[:, 1] - ax) * (Y[:, 2] - ay) - (Y[:, 1] - ay) * (X[:, 2] - ax)
    wb = ((qx - ax) * (Y[:, 2] - ay) - (qy - ay) * (X[:, 2] - ax)) / area
    wc = ((X[:, 1] - ax) * (qy - ay) - (Y[:, 1] - ay) * (qx - ax)) / area
    z = Z[:, 0] + wb * (Z[:, 1] - Z[:, 0]) + wc * (Z[:, 2] - Z[:, 0])
    # on a side (or at a corner): decided exactly where the floating point cannot tell
    scale = np.maximum(np.abs(X - qx[:, None]).max(axis=1), np.abs(Y - qy[:, None]).max(axis=1))
    for a, b in ((0, 1), (0, 2), (1, 2)):
        o = (X[:, b] - X[:, a]) * (qy - Y[:, a]) - (Y[:, b] - Y[:, a]) * (qx - X[:, a])
        for i in np.flatnonzero(np.abs(o) <= 1e-10 * scale * scale):
            if orient2d(X[i, a], Y[i, a], X[i, b], Y[i, b], qx[i], qy[i]) != 0.0:
                continue
            dx, dy = X[i, b] - X[i, a], Y[i, b] - Y[i, a]
            f = (qx[i] - X[i, a]) / dx if abs(dx) >= abs(dy) else (qy[i] - Y[i, a]) / dy
            z[i] = Z[i, a] + f * (Z[i, b] - Z[i, a])
    for k in range(3):  # at a corner: its z
        at = (X[:, k] == qx) & (Y[:, k] == qy)
        z[at] = Z[at, k]
    out[found] = z
    return out


def assemble(points, sets, *, z_mode="line", surface=None, extra_soft=(), near=True,
             surface_z=None, hull=None):  # fmt: skip
    """Line vertices appended to the points, segments between consecutive vertices.

    ``surface`` is a callable returning the Tin of the points alone (built only when some line
    needs surface z); ``extra_soft`` lines (the --clip boundary) are added as soft lines
    taking the surface z. ``near``: a file none of whose lines comes near the points is an
    error (False in a tile, whose points are a part of the collection's). ``surface_z``: the
    surface's z at :func:`surface_xy` of the lines cut (a tile's: computed for the batch),
    instead of ``surface``, with ``hull`` the ring of the points' convex hull
    (:func:`hull_ring`) the lines are cut at (:func:`cut_lines`)."""
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    jobs = line_jobs(sets, z_mode, extra_soft)
    tin0 = None
    if any(j[2] for j in jobs) and surface_z is None:
        tin0 = surface()
        hull = hull_ring(tin0.points[tin0.hull_table[:, 1], :2])
    cut = cut_lines(jobs, hull)

    out_xyz = []
    segs = []
    kinds = []
    at = n
    # the surface z of every vertex that needs it, in one call: the kernel walks from each
    # vertex to the next along the lines instead of from the TIN's first triangle each time
    xy = surface_xy(jobs, cut)
    if surface_z is not None:
        flat = np.asarray(surface_z, dtype=np.float64)
        if len(flat) != len(xy) or np.isnan(flat).any():
            raise InputError("a breakline or clip ring leaves the points' surface in a tile "
                             "(please report)")  # fmt: skip
    else:
        flat = surface_at(tin0, xy) if len(xy) else np.empty(0)
    sizes = [len(p) for parts in cut.pieces if parts is not None for p in parts]
    next_z = iter(np.split(flat, np.cumsum(sizes)[:-1]) if sizes else ())
    if near:
        lo, hi = points[:, :2].min(axis=0), points[:, :2].max(axis=0)
        check_near(sets, jobs, cut, lo, hi, "TIN" if tin0 is not None else "extent")
    for (line, kind, need_surface, _), parts in zip(jobs, cut.pieces, strict=True):
        pieces = [np.column_stack([p, next(next_z)]) for p in parts] if need_surface else [line]
        for piece in pieces:
            k = len(piece)
            if k < 2:
                continue
            out_xyz.append(piece)
            segs.append(np.column_stack([np.arange(at, at + k - 1), np.arange(at + 1, at + k)]))
            kinds.append(np.full(k - 1, kind))
            at += k
    allpts = np.vstack([points] + out_xyz) if out_xyz else points
    seg = np.vstack(segs) if segs else np.zeros((0, 2), np.int64)
    kind = np.concatenate(kinds) if kinds else np.zeros(0, "<U4")
    return Assembled(
        points=allpts,
        segments=seg,
        kinds=kind,
        warnings=[cut.warning] if cut.warning else [],
        lines_in=len(jobs),
        lines_cut=cut.cut,
        lines_dropped=cut.dropped,
        vertices=at - n,
    )


def line_points(sets, *, z_mode, extra_soft, hull, duplicates, threads=None) -> np.ndarray:
    """(k, 2): the points the lines add to a TIN, in the order of its rows after the input
    points -- their vertices as :func:`assemble` cuts them at ``hull``, then the crossing points
    :func:`arrangement` makes among them -- whatever the points (a batch asks the value surface
    there: ``value`` with lines; the xy do not depend on the vertices' z)."""
    jobs = line_jobs(sets, z_mode, extra_soft)
    dummy = np.zeros(len(surface_xy(jobs, cut_lines(jobs, hull))))
    asm = assemble(np.empty((0, 3)), sets, z_mode=z_mode, extra_soft=extra_soft, near=False,
                   surface_z=dummy, hull=hull)  # fmt: skip
    asm, _ = arrangement(asm, 0, duplicates=duplicates, threads=threads)
    return np.ascontiguousarray(asm.points[:, :2])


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
    take the surface z; how many lines were cut and dropped, and the warning that says so."""

    pieces: list
    cut: int = 0
    dropped: int = 0

    @property
    def warning(self) -> str:
        if not (self.cut or self.dropped):
            return ""
        return (f"breaklines without z have no surface beyond the points' TIN: {self.cut} "
                f"line(s) cut at its edge, {self.dropped} outside it dropped")  # fmt: skip


def cut_lines(jobs, hull) -> Cut:
    """The lines of :func:`line_jobs` that take the points' surface z, cut at the closed
    convex ``hull`` of the points (:func:`hull_ring`; the points' TIN covers it exactly): a
    line inside it whole stays; one that leaves it is intersected with it (GEOS), each part's
    ends pulled inside where the rounding left them out, the vertices still outside dropped,
    parts of fewer than 2 vertices dropped. From the lines and the ring alone: a batch's tiles
    cut the very same pieces as the one run."""
    import shapely

    out, polygon = Cut(pieces=[]), None
    lines = [j[0][:, :2] for j in jobs if j[2]]
    inside = iter(np.split(in_hull(hull, np.vstack(lines)), np.cumsum([len(xy) for xy in lines])
                           [:-1]) if lines else ())  # fmt: skip
    for line, _, need_surface, _ in jobs:
        if not need_surface:
            out.pieces.append(None)
            continue
        xy = line[:, :2]
        if next(inside).all():
            out.pieces.append([xy])
            continue
        if polygon is None:
            polygon = shapely.Polygon(hull)
            shapely.prepare(polygon)
        geom = shapely.LineString(xy) if len(xy) > 1 else shapely.Point(xy[0])
        inter = shapely.intersection(geom, polygon)
        parts = [shapely.get_coordinates(p) for p in shapely.get_parts(inter)
                 if p.geom_type == "LineString" and not p.is_empty]  # fmt: skip
        pieces = []
        for pxy in parts:
            pxy = _pull_ends_inside(hull, pxy)
            ok = in_hull(hull, pxy)  # a cut end still outside: dropped
            if ok.sum() >= 2:
                pieces.append(pxy[ok])
        out.pieces.append(pieces)
        if pieces:
            out.cut += 1
        else:
            out.dropped += 1
    return out


def check_near(sets, jobs, cut, lo, hi, what: str) -> None:
    """A file none of whose lines comes near the points is an error (almost always a CRS
    mix-up): no piece of its lines that take the surface is left by the cut (``cut``:
    :func:`cut_lines`), and none of its lines with their own z meets the points' extent (``lo``,
    ``hi``); ``what``: the points' "TIN" or "extent", for the message."""
    close = np.zeros(len(sets), bool)
    for (line, _, need_surface, si), parts in zip(jobs, cut.pieces, strict=True):
        if si < 0 or close[si]:
            continue
        if need_surface:
            close[si] = bool(parts)
        else:
            inside = np.all((line[:, :2] >= lo) & (line[:, :2] <= hi), axis=1)
            close[si] = bool(inside.any()) or _crosses_box(line[:, :2], lo, hi)
    for si, s in enumerate(sets):
        if not close[si]:
            raise InputError(f"breakline file {s.path}: every line lies outside the points' "
                             f"{what} (a different CRS?)")  # fmt: skip


def _crosses_box(xy, lo, hi) -> bool:
    import shapely

    box = shapely.box(lo[0], lo[1], hi[0], hi[1])
    if len(xy) < 2:
        return False
    return bool(shapely.intersects(shapely.LineString(xy), box))


def _pull_ends_inside(hull, xy):
    """A line cut at the hull boundary may end a rounding error outside it: move such an end
    towards its neighbour by a tiny fraction of the segment until it is inside."""
    xy = np.array(xy, dtype=np.float64)
    if len(xy) < 2:
        return xy
    for end, nb in ((0, 1), (len(xy) - 1, len(xy) - 2)):
        if in_hull(hull, xy[end : end + 1])[0]:
            continue
        for f in (2.0**-40, 2.0**-30, 2.0**-20):
            q = xy[end] + f * (xy[nb] - xy[end])
            if in_hull(hull, q[None, :])[0]:
                xy[end] = q
                break
    return xy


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
    (None when no segment crosses another: ``asm`` is returned as it is)."""
    import dataclasses

    from tinbuild.errors import DegenerateInputError
    from tinbuild.tin import triangulate

    if len(asm.segments) < 2:
        return asm, None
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


def _degenerate(xy) -> bool:
    """Fewer than 3 distinct points, or all on one line (exact)."""
    from tinbuild.kernels.predicates import orient2d

    p = np.unique(np.asarray(xy, np.float64)[:, :2], axis=0)
    if len(p) < 3:
        return True
    a, b = p[0], p[-1]
    return all(orient2d(a[0], a[1], b[0], b[1], q[0], q[1]) == 0.0 for q in p[1:-1])


def pieces_in(asm: Assembled, n: int, box):
    """A tile's breaklines: ``(assembled, left_out)``, the pieces (segments of
    :func:`arrangement`, which cross nowhere) whose bounding box meets the closed ``box``, with
    the line vertices they use (the others dropped), and ``left_out`` (k, 4) the boxes
    (x0, y0, x1, y1) of the pieces left out. A tile triangulates only these: its certificate
    then checks that no piece left out comes near a triangle at its core."""
    import dataclasses

    xy = asm.points[:, :2]
    a, b = xy[asm.segments[:, 0]], xy[asm.segments[:, 1]]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    x0, y0, x1, y1 = box
    meets = (lo[:, 0] <= x1) & (hi[:, 0] >= x0) & (lo[:, 1] <= y1) & (hi[:, 1] >= y0)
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
