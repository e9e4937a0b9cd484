"""The global pieces of a batch: values of the whole collection that an option needs and a tile
cannot know alone, computed once for the batch and given to every tile's Job.

A :class:`Piece` says which jobs want it (:meth:`~Piece.wanted`), what each tile of a first
pass over the collection contributes from its certified TIN (:meth:`~Piece.of_tile`: that pass
triangulates and certifies every tile of a square tiling of the collection, writes nothing),
how the contributions make the value (:meth:`~Piece.merge`) and what the value changes in the
tiles' Jobs (:meth:`~Piece.apply`). Since every triangle of the one run is owned by exactly one
tile of that tiling and certified there, a value computed from the owned triangles is the one
run's, exactly. :data:`PIECES` is the list the batch runs; an option that needs a value of the
whole collection adds its piece there.

- :class:`AutoLength`: ``--max-edge auto`` and ``--concavity auto`` take
  :data:`tinbuild.trim.AUTO_EDGE_FACTOR` times the median 2D length of the TIN's triangle
  sides (:func:`tinbuild.trim.auto_max_edge`): each tile saves its owned triangles' side
  lengths, sorted, in the batch's folder; the median is then found exactly by counting
  (:func:`select`), as :func:`numpy.median` takes it.
- :class:`LineSurface`: the points' surface z at the line vertices that take it (lines
  without z, ``--breakline-z surface``, the ``--clip`` rings), from the first pass's TINs of
  the points alone.
- :class:`WaterLevel`: ``--flatten`` without ``--flatten-z``: each water body's level, the
  lowest of the TIN of the points outside every body along its whole shoreline, from the first
  pass's TINs of those points (each tile gives the lowest over the triangles it owns).

With ``--flatten`` the batch first makes the water bodies once (:func:`prepare_water`: merged
over the whole collection and cut to its convex hull, as the one run cuts them to its points'),
and every tile takes them from the batch's folder (:attr:`tinbuild.collection.plan.Tile.water`)
instead of reading the polygons.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = [
    "PIECES",
    "AutoLength",
    "LineSurface",
    "Piece",
    "WaterLevel",
    "dry_hull",
    "load_water",
    "needs_surface",
    "prepare_line_pieces",
    "prepare_water",
    "select",
    "wanted",
]


class Piece:
    """A value of the whole collection (see the module's docstring)."""

    name = "piece"
    tile_field: str | None = None  # the Tile field the value goes to (else the Job, apply)

    def wanted(self, job) -> bool:
        raise NotImplementedError

    def of_tile(self, tin, owned: np.ndarray, tile, folder: str):
        """What one tile of the first pass contributes (picklable), from its certified TIN
        and the mask of the triangles it owns; ``folder``: the batch's, for large parts."""
        raise NotImplementedError

    def merge(self, parts: list):
        """The value, from every tile's part (None where a tile had none)."""
        raise NotImplementedError

    def apply(self, job, value):
        """The Job with the value in place of what asked for it."""
        raise NotImplementedError

    def said(self, value) -> str:
        """What the batch says of the value (info)."""
        return f"{self.name}: {value}"


class AutoLength(Piece):
    """``max_edge`` / ``concavity`` ``auto``: the factor times the median side length of the
    one run's TIN."""

    name = "auto_length"

    def wanted(self, job) -> bool:
        return job.max_edge == "auto" or job.concavity == "auto"

    def of_tile(self, tin, owned, tile, folder):
        t = tin.triangles[owned]
        if not len(t):
            return None
        x = np.ascontiguousarray(tin.points[:, 0])[t]
        y = np.ascontiguousarray(tin.points[:, 1])[t]
        dx = np.roll(x, -1, axis=1)
        dx -= x
        dy = np.roll(y, -1, axis=1)
        dy -= y
        lengths = np.sort(np.sqrt(dx * dx + dy * dy).ravel())
        path = os.path.join(folder, f"lengths_{tile.index:06d}.npy")
        np.save(path, lengths)
        return path

    def merge(self, parts):
        from tinbuild.errors import InputError
        from tinbuild.trim import AUTO_EDGE_FACTOR

        arrays = [np.load(p, mmap_mode="r") for p in parts if p is not None]
        n = sum(len(a) for a in arrays)
        if n == 0:
            raise InputError("cannot choose an automatic max_edge: the TIN has no triangles")
        middle = [select(arrays, (n - 1) // 2), select(arrays, n // 2)]
        median = float(np.median(np.array(middle[: 1 if n % 2 else 2])))
        if not median > 0.0 or not np.isfinite(median):
            raise InputError(f"cannot choose an automatic max_edge: median edge length is {median}")
        return AUTO_EDGE_FACTOR * median

    def apply(self, job, value):
        change = {name: value for name in ("max_edge", "concavity") if getattr(job, name) == "auto"}
        return job.replace(**change)

    def said(self, value) -> str:
        return f"{self.name}: {value!r}"


def select(arrays: list, k: int) -> float:
    """The ``k``-th smallest value (from 0) of the sorted arrays ``arrays`` of non-negative
    floats together, exactly: a bisection over the doubles' bit patterns (ordered like the
    values), counting with :func:`numpy.searchsorted`."""
    lo, hi = 0, 0x7FF0_0000_0000_0000  # +0.0 .. +inf
    while lo < hi:
        mid = (lo + hi) // 2
        v = np.array([mid], dtype=np.uint64).view(np.float64)[0]
        below = sum(int(np.searchsorted(a, v, side="right")) for a in arrays)
        if below >= k + 1:
            hi = mid
        else:
            lo = mid + 1
    return float(np.array([lo], dtype=np.uint64).view(np.float64)[0])


def needs_surface(job) -> bool:
    """Some vertex of ``job``'s lines takes the points' surface z: ``clip`` (its rings),
    ``breakline_z`` surface, or a line without z."""
    if job.clip is not None:
        return True
    if not (job.breaklines or job.soft_breaklines):
        return False
    if job.breakline_z == "surface":
        return True
    from tinbuild.io.read.lines_in import read_lines

    return any(not np.all(read_lines(path, kind).has_z)
               for name, kind in (("breaklines", "hard"), ("soft_breaklines", "soft"))
               for path in getattr(job, name))  # fmt: skip


class LineSurface(Piece):
    """The z of the line vertices that take the points' surface (lines without z,
    ``breakline_z`` surface, the ``clip`` rings): the one run interpolates the TIN of the
    points alone there (:func:`tinbuild.breaklines.surface_at`, the same bits in any TIN that
    holds the triangle). :meth:`prepare` writes those vertices (``surface_xy.npy``, in the
    order a run asks for them) into the batch's folder; each tile of the first pass, which
    triangulates the points alone and certifies its core, gives the z of the vertices in its
    half-open core (their triangle touches it: it is certified); the merged z goes to every
    tile (``line_z.npz``, :attr:`tinbuild.collection.plan.Tile.line_z`). With ``value``, the
    same for the value surface at every point the lines add (``value_xy.npy``: their vertices
    and crossings, :func:`tinbuild.breaklines.line_points`), whatever their z."""

    name = "line_z"
    tile_field = "line_z"

    def wanted(self, job) -> bool:
        lines = bool(job.breaklines or job.soft_breaklines or job.clip is not None)
        return needs_surface(job) or (lines and job.value is not None)

    def first_pass_job(self, job):
        return job.replace(breaklines=(), soft_breaklines=(), clip=None)

    def prepare(self, plan, store) -> None:
        """The lines cut at the collection's convex hull as the one run cuts them at its
        points' (:func:`tinbuild.breaklines.cut_lines`; the same ring, so the same pieces: the
        tiles cut them again with it), the one run's error for a file that lies outside the
        points and its warning for the lines cut (said once here), and the vertices of the
        pieces written (with ``value``, every point the lines add)."""
        import logging

        from tinbuild import breaklines as bl
        from tinbuild.crs import parse_crs
        from tinbuild.pipeline import lines_of

        job = plan.job
        names = (plan.tiles or plan.skipped or [None])[0]
        sets, area = lines_of(job, store.crs, parse_crs(job.crs) if job.crs is not None else None,
                              getattr(names, "names", None))  # fmt: skip
        rings = bl.clip_rings(area) if area is not None else ()
        hull = np.asarray(store.hull, dtype=np.float64).reshape(-1, 2)
        if job.flatten is not None:
            sets, hull = _with_shores(job, store, sets)
        jobs = bl.line_jobs(sets, job.breakline_z, rings)
        np.save(os.path.join(store.folder, "hull.npy"), hull)
        cut = bl.cut_lines(jobs, hull)
        bl.check_near(sets, jobs, cut, hull.min(axis=0), hull.max(axis=0), "TIN")
        if cut.warning:
            logging.getLogger("tinbuild").warning("%s", cut.warning)
        np.save(os.path.join(store.folder, "surface_xy.npy"), bl.surface_xy(jobs, cut))
        np.save(os.path.join(store.folder, "cut.npy"), np.asarray(cut.outside, np.int64))
        if job.value is not None:
            duplicates = "first" if job.duplicates == "error" else job.duplicates
            xy = bl.line_points(sets, z_mode=job.breakline_z, extra_soft=rings, hull=hull,
                                duplicates=duplicates, threads=job.threads)  # fmt: skip
            np.save(os.path.join(store.folder, "value_xy.npy"), xy)

    def of_tile(self, tin, owned, tile, folder, surface=None):
        from tinbuild.breaklines import surface_at

        out = {}
        for name, on in (("z", tin), ("value", surface)):
            path = os.path.join(folder, f"{name if name == 'value' else 'surface'}_xy.npy")
            if not os.path.exists(path):
                continue
            xy = np.load(path)
            x0, y0, x1, y1 = tile.core
            mine = np.flatnonzero((xy[:, 0] >= x0) & (xy[:, 0] < x1) & (xy[:, 1] >= y0)
                                  & (xy[:, 1] < y1))  # fmt: skip
            if len(mine):
                out[name] = mine, surface_at(on, xy[mine])
        return out or None

    def merge(self, parts):
        raise NotImplementedError  # (merge_in: it needs the batch's folder)

    def merge_in(self, parts, folder):
        from tinbuild.errors import InputError

        arrays = {}
        for name in ("z", "value"):
            path = os.path.join(folder, f"{name if name == 'value' else 'surface'}_xy.npy")
            if not os.path.exists(path):
                continue
            z = np.full(len(np.load(path)), np.nan)
            seen = np.zeros(len(z), np.int64)
            for part in parts:
                if part is not None and name in part:
                    z[part[name][0]] = part[name][1]
                    seen[part[name][0]] += 1
            if np.any(seen > 1):
                raise InputError("a line vertex is in two cores of the pass over the "
                                 "collection (please report)")  # fmt: skip
            if np.isnan(z).any():  # (the lines were cut at the collection's hull: all inside)
                raise InputError(f"{int(np.isnan(z).sum())} point(s) of the breaklines or "
                                 "clip rings cut at the points' hull found in no tile's TIN "
                                 "(please report)")  # fmt: skip
            arrays[name] = z
        arrays["cut"] = np.load(os.path.join(folder, "cut.npy"))  # (the lines cut: assemble)
        arrays["hull"] = np.load(os.path.join(folder, "hull.npy"))  # (the ring they are cut at)
        path = os.path.join(folder, "line_z.npz")
        np.savez(path, **arrays)
        return path

    def apply(self, job, value):
        return job

    def said(self, value) -> str:
        return f"{self.name}: the surface z of the lines' vertices in {value}"


#: The pieces of the lines (their points' xy and segments) a batch with ``tolerance`` writes.
LINE_PIECES = "line_pieces.npz"


def prepare_line_pieces(job, store, names=None) -> None:
    """With ``tolerance`` and lines: every piece the lines make in a run
    (:func:`tinbuild.breaklines.line_pieces`, cut at the collection's hull as the tiles cut
    them) saved in the batch's folder (:data:`LINE_PIECES`): a tile takes the pieces whose
    vertices lie within the tolerance of its points or of each other, so that its points and
    line vertices merge as the one run's (:func:`tinbuild.collection.tile._close`). The one run
    cuts the lines that take the surface z at the hull of its merged points: that is the
    collection's hull when no other point lies within the tolerance of a hull vertex (else an
    error: not yet)."""
    from tinbuild import breaklines as bl
    from tinbuild.crs import parse_crs
    from tinbuild.pipeline import lines_of

    sets, area = lines_of(job, store.crs, parse_crs(job.crs) if job.crs is not None else None,
                          names)  # fmt: skip
    rings = bl.clip_rings(area) if area is not None else ()
    hull = np.asarray(store.hull, dtype=np.float64).reshape(-1, 2)
    if job.flatten is not None:
        sets, hull = _with_shores(job, store, sets)
    if any(j[2] for j in bl.line_jobs(sets, job.breakline_z, rings)):
        _check_hull_kept(store, hull, job.tolerance)
    duplicates = "first" if job.duplicates == "error" else job.duplicates
    xy, seg = bl.line_pieces(sets, z_mode=job.breakline_z, extra_soft=rings, hull=hull,
                             duplicates=duplicates, threads=job.threads)  # fmt: skip
    np.savez(os.path.join(store.folder, LINE_PIECES), xy=xy, seg=seg,
             group=near_groups(xy, job.tolerance))  # fmt: skip


def near_groups(xy: np.ndarray, tol: float) -> np.ndarray:
    """(k,) int64: a group number for each point of ``xy``, the same for two points within
    ``tol`` of each other, and so for every chain of such (a few more: GEOS's distance, with
    a margin above its rounding, errs towards "within")."""
    import shapely

    group = np.arange(len(xy), dtype=np.int64)
    if len(xy) < 2:
        return group
    pts = shapely.points(xy)
    scale = float(np.abs(xy).max()) if len(xy) else 1.0
    a, b = shapely.STRtree(pts).query(pts, predicate="dwithin",
                                      distance=tol * (1 + 1e-9) + 1e-12 * scale)  # fmt: skip
    while True:  # (the smallest number of each chain: propagate, then jump to the roots)
        before = group.copy()
        np.minimum.at(group, a, group[b])
        np.minimum.at(group, b, group[a])
        while True:
            jumped = group[group]
            if np.array_equal(jumped, group):
                break
            group = jumped
        if np.array_equal(group, before):
            return group


def _check_hull_kept(store, hull, tol: float) -> None:
    """No point lies within ``tol`` of a vertex of the collection's hull but the vertex's own
    (duplicates of it merge into its first): then every hull vertex is kept by the one run's
    merging, and its TIN's hull is the collection's."""
    from tinbuild.errors import ParameterError, opt
    from tinbuild.kernels.cells import within_tolerance

    g = store.grid
    cells = [np.arange(j0, j1 + 1)[:, None] * g.nx + np.arange(i0, i1 + 1)[None, :]
             for i0, j0, i1, j1 in (g.span((x - tol, y - tol, x + tol, y + tol))
                                    for x, y in hull.tolist())]  # fmt: skip
    rows, _ = store.points_of(np.unique(np.concatenate([c.ravel() for c in cells])))
    hx, hy = np.ascontiguousarray(hull[:, 0]), np.ascontiguousarray(hull[:, 1])
    near = within_tolerance(hx, hy, np.ascontiguousarray(rows[:, 0]),
                            np.ascontiguousarray(rows[:, 1]), float(tol)).astype(bool)  # fmt: skip
    on = {tuple(v) for v in hull.tolist()}
    if any(tuple(p) not in on for p in rows[near, :2].tolist()):
        raise ParameterError("tolerance", f"{opt('tolerance')} {tol:g} with lines that take "
                             "the points' surface z does not work in tiles yet where a point "
                             "lies within it of a vertex of the collection's convex hull "
                             "(the one run cuts those lines at the hull of its merged "
                             "points)")  # fmt: skip


def _with_shores(job, store, sets) -> tuple:
    """``(line sets, hull)`` of a run with ``flatten``: its shorelines after the other lines,
    as the one run appends them (their xy; their z, the levels, are not known yet here and
    are no surface's), and the hull of the points outside the water (:func:`dry_hull`: the
    one run's surface for the lines is the TIN of those points)."""
    import dataclasses

    from tinbuild.flatten import shore_lines

    bodies = load_water(os.path.join(store.folder, "water.pkl")).bodies
    shores = shore_lines([dataclasses.replace(b, level=b.level or 0.0) for b in bodies])
    return [*sets, shores], dry_hull(store, bodies, job.tolerance)


def dry_hull(store, bodies, tolerance: float = 0.0) -> np.ndarray:
    """(k, 2): the convex hull (:func:`tinbuild.breaklines.hull_ring`) of the collection's
    points outside the water ``bodies`` (those :func:`tinbuild.flatten.covered_points` keeps),
    exactly: the ring the one run cuts its surface lines at (its TIN of the points alone is
    of those points). The collection's hull vertices outside the water span a polygon ``H0``
    inside it; a point outside ``H0`` lies in an index cell whose points' box ``H0`` does not
    contain (exact tests of the box's corners), so the hull is that of those vertices and of
    the dry points of those cells (none to read when no hull vertex is in the water)."""
    from tinbuild.breaklines import hull_ring, in_hull
    from tinbuild.flatten import covered_points

    ring = np.asarray(store.hull, dtype=np.float64).reshape(-1, 2)
    dry = ring[~covered_points(ring, bodies, margin=tolerance)]
    if len(dry) == len(ring):
        return ring
    h0 = hull_ring(dry)
    count = np.asarray(store.count)
    cells = np.flatnonzero(count > 0)
    b = np.asarray(store.boxes)[cells]
    inside = np.ones(len(cells), bool)
    for cx, cy in ((0, 1), (2, 1), (2, 3), (0, 3)):
        inside &= in_hull(h0, b[:, [cx, cy]])
    rows, _ = store.points_of(cells[~inside])
    xy = rows[:, :2]
    xy = xy[~covered_points(xy, bodies, margin=tolerance)]
    return hull_ring(np.concatenate([dry, xy]))


def prepare_water(job, store) -> str:
    """The water bodies of ``job``'s ``flatten`` made once for the batch, as the one run makes
    them (:func:`tinbuild.pipeline.water_of`): merged over the whole collection, cut to its
    convex hull (the store's exact hull vertices: :func:`tinbuild.flatten.points_hull` gives the
    one run's polygon); saved in the batch's folder (``water.pkl``), its path returned. The
    polygon file's warnings (its CRS) are said here, once for the batch."""
    import logging

    from tinbuild.crs import parse_crs
    from tinbuild.flatten import points_hull
    from tinbuild.pipeline import water_of

    hull = points_hull(np.asarray(store.hull, dtype=np.float64))
    given = parse_crs(job.crs) if job.crs is not None else None
    found, warnings = water_of(job, store.crs, given, hull)
    for message in warnings:
        logging.getLogger("tinbuild").warning("%s", message)
    return save_water(found, store.folder, "water.pkl")


def save_water(found, folder: str, name: str) -> str:
    import pickle

    path = os.path.join(folder, name)
    with open(path, "wb") as f:
        pickle.dump(found, f, protocol=pickle.HIGHEST_PROTOCOL)
    return path


def load_water(path: str):
    """The batch's water bodies (a fresh :class:`tinbuild.flatten.Flattening`: a run counts
    its own points dropped and triangles made flat in it)."""
    import pickle

    with open(path, "rb") as f:
        return pickle.load(f)


class WaterLevel(Piece):
    """``flatten`` without ``flatten_z``: each water body's level. The one run takes the lowest
    of the TIN of the points outside every body along the body's rings
    (:func:`tinbuild.flatten.shoreline_levels`); each tile of the first pass, which triangulates
    those points (:attr:`tinbuild.pipeline.RunState.water_pass`) and certifies its core, gives
    the lowest over the triangles it owns (:func:`tinbuild.flatten.lowest_along_shores`: the
    same bits in any TIN that holds the triangle), and the lowest over the tiles is the one
    run's. The bodies with their levels (``water_levels.pkl``) go to every tile."""

    name = "water_level"
    tile_field = "water"

    def wanted(self, job) -> bool:
        return job.flatten is not None and job.flatten_z is None

    def of_tile(self, tin, owned, tile, folder):
        from tinbuild.flatten import lowest_along_shores

        bodies = [b for b in load_water(tile.water).bodies if b.area is not None]
        low = lowest_along_shores(tin, bodies, use=owned)
        return None if np.isnan(low).all() else low

    def merge(self, parts):
        raise NotImplementedError  # (merge_in: it needs the batch's folder)

    def merge_in(self, parts, folder):
        from tinbuild.flatten import no_ground

        found = load_water(os.path.join(folder, "water.pkl"))
        bodies = [b for b in found.bodies if b.area is not None]
        low = np.full(len(bodies), np.nan)
        for part in parts:
            if part is not None:
                low = np.fmin(low, part)
        for body, value in zip(bodies, low.tolist(), strict=True):
            if not np.isfinite(value):
                raise no_ground(body)
            body.level = float(value)
        return save_water(found, folder, "water_levels.pkl")

    def apply(self, job, value):
        return job

    def said(self, value) -> str:
        from tinbuild.errors import opt

        bodies = [b for b in load_water(value).bodies if b.area is not None]
        levels = ", ".join(f"{b.level:.12g}" for b in bodies[:10])
        return f"{opt('flatten')}: the levels of {len(bodies)} water body(ies) along their " \
               f"whole shorelines: {levels}{', ...' if len(bodies) > 10 else ''}"  # fmt: skip


#: The pieces a batch computes (in this order) before its tiles.
PIECES: list[Piece] = [AutoLength(), LineSurface(), WaterLevel()]


def wanted(job) -> list[Piece]:
    """The pieces ``job`` needs."""
    return [p for p in PIECES if p.wanted(job)]
