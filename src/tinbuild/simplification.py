"""Simplified TINs: the fewest points within a vertical tolerance, or the N most important.

:func:`simplify` merges duplicates as :func:`tinbuild.triangulate` does, starts from the TIN of
the convex hull's vertices (and of the points that must stay: breakline and clip vertices), and
inserts the worst-fitting point until every point is proved within ``z_tolerance`` of the TIN
or the TIN has ``max_points`` vertices (greedy insertion, Garland and Heckbert 1995:
:mod:`tinbuild.kernels.simplify`). The kept points are then triangulated by the engine, and the
result is *checked*: every input point (after duplicate merging) is evaluated against the
triangles of the TIN that is returned, with the proved error bound of the kernel. Points not
proved within the tolerance there (only where the engine's TIN differs from the greedy one:
breaklines and clip rings, which the greedy loop does not see) are added and the TIN rebuilt
until the check passes; the number of such rounds is reported.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from tinbuild._jit import auto_kernels
from tinbuild.errors import DegenerateInputError, InputError, ParameterError, opt

__all__ = ["Simplified", "simplify"]

#: Fewer points per distinct x than this on average: scattered points, cut into strips.
COLUMN_POINTS = 4
#: Rebuilds of the TIN after the check (each adds every point that failed it).
MAX_ROUNDS = 20


@dataclass(eq=False)
class Simplified:
    """What :func:`simplify` made: the TIN of the kept points and the figures of the report.

    ``tin``: the Delaunay TIN of the kept points (a :class:`tinbuild.Tin`; its
    ``input_index`` names the input rows, its ``point_of_input`` is -1 for dropped rows).
    ``points_in``: distinct input points; ``kept``: the TIN's points; ``max_error`` and
    ``rms_error``: the vertical error of every distinct input point against the TIN
    (``max_error`` is an upper bound to a few ulps); ``stopped``: ``"z_tolerance"``,
    ``"max_points"`` or ``"all points"``; ``order``: the kept points' input rows, most
    important first (the hull and forced points, then in insertion order; with blocks the
    lines' kept points, then block by block: a ranking within each block only); ``rounds``:
    the TIN rebuilds the check asked for; ``mode``: ``"blocks"`` (:mod:`tinbuild.blocks`), or
    the one greedy order's layout (``"columns"``, ``"strips"``)."""

    tin: object
    points_in: int
    kept: int
    max_error: float
    rms_error: float
    z_tolerance: float | None
    max_points: int | None
    stopped: str
    order: np.ndarray
    rounds: int = 0
    duplicates_merged: int = 0
    mode: str = "columns"
    seconds: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {
            "points_in": self.points_in,
            "points_kept": self.kept,
            "kept_fraction": self.kept / self.points_in if self.points_in else 0.0,
            "max_error": self.max_error,
            "rms_error": self.rms_error,
            "z_tolerance": self.z_tolerance,
            "max_points": self.max_points,
            "stopped": self.stopped,
            "check_rounds": self.rounds,
            "layout": self.mode,
            "seconds": dict(self.seconds),
        }


def _check_options(z_tolerance, max_points, n_forced: int) -> tuple[float, float, int]:
    """(tolerance proved, level the loop stops at, vertex budget)."""
    if z_tolerance is None and max_points is None:
        raise ParameterError("z_tolerance", f"give {opt('z_tolerance')} or {opt('max_points')}")
    if z_tolerance is not None:
        z_tolerance = float(z_tolerance)
        if not (math.isfinite(z_tolerance) and z_tolerance > 0):
            raise ParameterError(
                "z_tolerance",
                f"{opt('z_tolerance')} must be a positive, finite number, not {z_tolerance!r}",
            )
    budget = (1 << 62) if max_points is None else int(max_points)
    if max_points is not None and budget < max(3, n_forced):
        raise ParameterError(
            "max_points",
            f"{opt('max_points')} {max_points} is fewer than the {n_forced} points every "
            "simplified TIN keeps (the convex hull's corners, breakline and clip vertices)",
        )
    tol = math.inf if z_tolerance is None else z_tolerance
    return tol, (-1.0 if z_tolerance is None else z_tolerance), budget


@dataclass(eq=False)
class _Layout:
    """The points as the kernels scan them: strips sorted by y (see kernels/simplify.py)."""

    pts: np.ndarray  # (n, 3) rows in strip order (x, y scaled by the engine's power of two)
    pid: np.ndarray  # (n,) scan-line number of each row
    pos: np.ndarray | None  # (n,) row of each scan-line number (None: the identity)
    sx0: np.ndarray
    sx1: np.ndarray
    start: np.ndarray
    mode: str
    zspan: float
    scale: float = 1.0

    def rows(self, pids) -> np.ndarray:
        pids = np.asarray(pids, dtype=np.int64)
        return pids if self.pos is None else self.pos[pids]


def _layout(pts: np.ndarray, scale: float) -> _Layout:
    """Columns (one strip per distinct x: rasters, grids) or strips of the points' spacing."""
    n = len(pts)
    x = pts[:, 0]
    change = np.flatnonzero(x[1:] != x[:-1]) + 1
    z = pts[:, 2]
    zspan = float(z.max() - z.min()) if n else 0.0
    kxy = pts if scale == 1.0 else np.column_stack([pts[:, :2] * scale, z])
    if n >= COLUMN_POINTS * (len(change) + 1):
        start = np.concatenate([[0], change, [n]]).astype(np.int64)
        sx = np.ascontiguousarray(kxy[start[:-1], 0])
        return _Layout(
            kxy, np.arange(n, dtype=np.int64), None, sx, sx, start, "columns", zspan, scale
        )
    lo = pts[:, :2].min(axis=0)
    hi = pts[:, :2].max(axis=0)
    area = float((hi[0] - lo[0]) * (hi[1] - lo[1]))
    width = math.sqrt(area / n) if area > 0 else float(hi[0] - lo[0]) / math.sqrt(n)
    width = width if width > 0 else 1.0
    strip = np.floor((x - lo[0]) / width).astype(np.int64)  # x sorted: strips contiguous
    perm = np.lexsort((pts[:, 1], strip))
    cut = np.flatnonzero(strip[1:] != strip[:-1]) + 1
    start = np.concatenate([[0], cut, [n]]).astype(np.int64)
    sx0 = np.ascontiguousarray(kxy[start[:-1], 0])
    sx1 = np.ascontiguousarray(kxy[start[1:] - 1, 0])
    pos = np.empty(n, np.int64)
    pos[perm] = np.arange(n)
    return _Layout(
        np.ascontiguousarray(kxy[perm]),
        perm.astype(np.int64),
        pos,
        sx0,
        sx1,
        start,
        "strips",
        zspan,
        scale,
    )


def _tables(tin, lay: _Layout, pids) -> tuple[np.ndarray, np.ndarray]:
    """A Tin of the points ``pids`` (scan-line numbers, sorted) as rows of the layout."""
    rows = lay.rows(np.asarray(pids)[tin.input_index])
    tv = np.ascontiguousarray(rows[tin.triangles].astype(np.int32))
    return tv, np.ascontiguousarray(tin.neighbors.astype(np.int32))


def _sorted_distinct(points):
    """``points`` itself (as C-ordered float64) when its rows are already distinct and in
    scan-line order (a north-up raster's cell centres, tinbuild.io.read.raster_in), else None."""
    if not isinstance(points, np.ndarray) or points.ndim != 2 or points.shape[1] != 3:
        return None
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if len(pts) < 3 or not np.isfinite(pts).all():
        return None
    x, y = pts[:, 0], pts[:, 1]
    dx = x[1:] - x[:-1]
    if not ((dx > 0) | ((dx == 0) & (y[1:] > y[:-1]))).all():
        return None
    if (x == 0).any() or (y == 0).any():
        return None  # (-0.0 and +0.0: the engine's merge makes them one zero)
    return pts


def _merged(points, duplicates, tolerance):
    from tinbuild.tin import _as_points, _check_range, _merge_duplicates, _power_of_two_scale

    ready = _sorted_distinct(points) if tolerance == 0 else None
    if ready is not None:  # nothing to sort and nothing to merge
        a = np.abs(ready[:, :2])
        big = float(a.max())
        nonzero = a[a > 0]
        _check_range(ready[:, 0], ready[:, 1], big, float(nonzero.min()) if nonzero.size else 0.0)
        ident = np.arange(len(ready), dtype=np.int32)
        return ident, ident.copy(), ready, _power_of_two_scale(big)

    x, y, z, has_z, big, tiny = _as_points(points)
    if not has_z:
        raise InputError("simplification needs z: the points have only x and y")
    _check_range(x, y, big, tiny)
    if x.shape[0] < 3:
        raise DegenerateInputError(f"need at least 3 points to triangulate, got {x.shape[0]}")
    rep, point_of_input, pts = _merge_duplicates(x, y, z, duplicates, tolerance)
    if tolerance > 0:
        big = max(float(np.abs(pts[:, 0]).max()), float(np.abs(pts[:, 1]).max()))
    return rep, point_of_input, pts, _power_of_two_scale(big)


def _initial(pts, lay: _Layout, forced_pids, threads):
    """The TIN the greedy loop starts from: the strict hull's vertices and the forced points."""
    from tinbuild.kernels import simplify as ks
    from tinbuild.tin import triangulate

    if lay.mode == "columns":  # a strict hull vertex is the lowest or highest of its column
        st = lay.start
        cand = np.unique(np.concatenate([st[:-1], st[1:] - 1]))
        hull = cand[ks.hull_indices(np.ascontiguousarray(pts[cand]))]
    else:
        hull = ks.hull_indices(pts)
    if len(hull) < 3:
        raise DegenerateInputError("all points are collinear: there is no TIN")
    init = np.union1d(hull, forced_pids).astype(np.int64)
    tin0 = triangulate(pts[init], threads=threads)
    tv0, nb0 = _tables(tin0, lay, init)
    return init, tv0, nb0


@auto_kernels
def simplify(
    points,
    *,
    z_tolerance=None,
    max_points=None,
    duplicates="first",
    tolerance=0.0,
    forced=None,
    segments=None,
    segment_kinds=None,
    threads=None,
    blocks=None,
) -> Simplified:
    """A simplified TIN of ``points`` (n, 3): see the module's docstring.

    ``z_tolerance``: every distinct input point within this vertical distance of the TIN
    (proved, see :mod:`tinbuild.kernels.simplify`). ``max_points``: at most this many vertices,
    the most important ones (the worst-fitting first). Both: whichever comes first.
    ``forced``: input rows kept whatever their error (breakline vertices); ``segments`` /
    ``segment_kinds``: breaklines between input rows, as :func:`tinbuild.triangulate` takes
    them (their ends must be ``forced``); the TIN is then their constrained Delaunay TIN.
    ``duplicates`` / ``tolerance``: merging as in :func:`tinbuild.triangulate`.
    ``blocks``: a :class:`tinbuild.blocks.Lattice` (a raster's cell centres): the blocked
    simplification (:func:`tinbuild.blocks.blocked_greedy`, the one tiles compute alone), with
    ``z_tolerance`` alone (``max_points`` is a budget over all the points: one greedy order);
    points that are not on the lattice fall back to the one greedy order (``layout`` says
    which ran).
    """
    from tinbuild.kernels import simplify as ks
    from tinbuild.tin import _check_options as check_engine

    check_engine(duplicates, tolerance, "incremental", threads, True)
    tolerance = float(tolerance)
    t0 = time.perf_counter()
    rep, point_of_input, pts, scale = _merged(points, duplicates, tolerance)
    n_in = len(point_of_input)
    n = len(pts)
    forced_pids = (
        np.unique(point_of_input[np.asarray(forced, dtype=np.int64)])
        if (forced is not None and len(forced))
        else np.empty(0, np.int64)
    )
    lay = _layout(pts, scale)
    t1 = time.perf_counter()
    got = None
    if blocks is not None and max_points is None:
        from tinbuild.blocks import blocked_greedy

        tol, _, _ = _check_options(z_tolerance, None, 3)
        got = blocked_greedy(pts, scale, blocks, forced_pids, tol, threads, (_initial, _layout))
    if got is None:
        ranked, status = _global_greedy(pts, lay, forced_pids, z_tolerance, max_points, threads)
        line_seg = None
    else:
        (ranked, line_seg), status = got, ks.DONE
    t2 = time.perf_counter()
    tol, _, _ = _check_options(z_tolerance, max_points, 3)
    seg, kinds = _segments(segments, point_of_input), segment_kinds
    if line_seg is not None and len(line_seg):  # the block lines: soft edges of the TIN
        seg, kinds = _with_lines(seg, kinds, line_seg)
    # a budget reached first: the tolerance does not hold, the check only measures
    held = math.inf if status == ks.BUDGET else tol
    tin, acc, rounds, kept_pids = _final(pts, lay, ranked, held, seg, kinds, threads,
                                         canonical=got is not None)  # fmt: skip
    ranked_mark = np.zeros(n, bool)
    ranked_mark[ranked] = True
    added = kept_pids[~ranked_mark[kept_pids]]  # by the check's rounds (kept_pids: sorted)
    ranked = np.concatenate([ranked, added])
    t3 = time.perf_counter()
    _link_inputs(tin, rep, point_of_input, kept_pids, n_in)
    stopped = (
        "max_points"
        if status == ks.BUDGET
        else ("z_tolerance" if z_tolerance is not None and len(kept_pids) < n else "all points")
    )
    return Simplified(
        tin=tin,
        points_in=n,
        kept=len(tin.points),
        max_error=float(acc[2]),
        rms_error=math.sqrt(acc[1] / n) if n else 0.0,
        z_tolerance=z_tolerance,
        max_points=max_points,
        stopped=stopped,
        order=rep[ranked],
        rounds=rounds,
        duplicates_merged=n_in - n,
        mode="blocks" if got is not None else lay.mode,
        seconds={"prepare": t1 - t0, "greedy": t2 - t1, "triangulate_and_check": t3 - t2},
    )


def _global_greedy(pts, lay, forced_pids, z_tolerance, max_points, threads):
    """One greedy order over all the points: (ranked scan-line numbers, status)."""
    from tinbuild.kernels import simplify as ks

    init, tv0, nb0 = _initial(pts, lay, forced_pids, threads)
    tol, stop, budget = _check_options(z_tolerance, max_points, len(init))
    vert = np.zeros(len(pts), np.uint8)
    vert[lay.rows(init)] = 1
    order = np.empty(len(pts), np.int64)
    status, inserted, _, _, _ = ks.greedy(lay.pts, lay.pid, lay.sx0, lay.sx1, lay.start, tv0,
                                          nb0, vert, tol, stop, budget, lay.zspan,
                                          order)  # fmt: skip
    if status == ks.BAD_INSERT:
        raise InputError("simplification: a point was not in its triangle (please report this)")
    return np.concatenate([init, lay.pid[order[:inserted]]]), status  # most important first


def _with_lines(seg, kinds, line_seg):
    """The user's segments and kinds with the block lines after them, as soft segments."""
    n_user = 0 if seg is None else len(seg)
    if kinds is None or isinstance(kinds, str):
        user = np.full(n_user, 2 if kinds == "soft" else 1, np.uint8)
    else:
        raw = np.asarray(kinds)
        user = (np.where(raw == "soft", 2, 1) if raw.dtype.kind in "US" else raw).astype(np.uint8)
    seg = line_seg if seg is None else np.concatenate([seg, line_seg])
    return seg, np.concatenate([user, np.full(len(line_seg), 2, np.uint8)])


def _segments(segments, point_of_input):
    if segments is None:
        return None
    seg = np.asarray(segments, dtype=np.int64).reshape(-1, 2)
    return point_of_input[seg]  # as scan-line numbers of the merged points


def _final(pts, lay: _Layout, kept_pids, tol, seg, kinds, threads, canonical=False):
    """The engine's TIN of the kept points (``canonical``: its cocircular ties made those of
    the greedy loop, :func:`_canonical`), checked against every point; the points that fail
    the check are added and the TIN rebuilt. Returns (tin, [points, sum of squares, max
    error, failures], rounds, the kept scan-line numbers, sorted)."""
    from tinbuild.kernels import simplify as ks
    from tinbuild.tin import triangulate

    n = len(pts)
    kept = np.unique(kept_pids)
    for rounds in range(MAX_ROUNDS + 1):
        local = None
        if seg is not None:
            where = np.searchsorted(kept, seg)
            local = where.astype(np.int64)
        tin = triangulate(pts[kept], segments=local, segment_kinds=kinds, threads=threads)
        if canonical and local is not None:
            _canonical(tin)
        big, tv = _check_tables(tin, lay, kept, n)
        vert = np.zeros(len(big), np.uint8)
        vert[lay.rows(kept)] = 1
        vert[n:] = 1
        seen = np.zeros(len(big), np.uint8)
        viol = np.empty(len(big), np.int64)
        acc = ks.check(
            big,
            lay.pid if len(big) == n else _pids(lay, len(big)),
            lay.sx0,
            lay.sx1,
            lay.start,
            tv,
            vert,
            tol,
            lay.zspan,
            seen,
            viol,
        )
        if int(acc[0]) != n:
            raise InputError(
                f"simplification check: {n - int(acc[0])} point(s) in no triangle of the TIN "
                "(please report this)"
            )
        failed = int(acc[3])
        if not failed:
            return tin, acc, rounds, kept
        kept = np.union1d(kept, lay.pid[viol[:failed]])
    raise InputError(
        f"simplification check: points still fail after {MAX_ROUNDS} rebuilds (please report this)"
    )


def _canonical(tin) -> None:
    """The constrained TIN's cocircular ties broken as the greedy loop breaks them (Lawson
    flips under its perturbed in-circle test, :func:`tinbuild.kernels.simplify.
    legalize_constrained`): inside a block closed by its lines the TIN is then the greedy's
    TIN of the block's points, whatever lies beyond the lines (the engine's insertion of the
    lines leaves ties as the triangles across them had them). In place."""
    from tinbuild.kernels import simplify as ks
    from tinbuild.kernels import sweep as kw

    cons = np.ascontiguousarray(tin.edge_constraint[tin.triangle_table], dtype=np.uint8)
    tv = np.ascontiguousarray(tin.triangles).copy()
    nb = np.ascontiguousarray(tin.neighbors).copy()
    scale = tin._kernel_scale
    kxy = np.ascontiguousarray(tin.points[:, :2] * scale if scale != 1.0 else tin.points[:, :2])
    if not ks.legalize_constrained(kxy, tv, nb, cons):
        return
    tin.triangles, tin.neighbors = tv, nb
    tin._edge_table = tin._triangle_table = tin._edge_constraint = tin._hull_table = None
    tin.hull_sides = kw.hull_walk(tv, nb)
    kind = np.zeros(tin.edge_table.shape[0], np.uint8)
    side = cons > 0
    kind[tin.triangle_table[side]] = cons[side]
    tin._edge_constraint = kind


def _pids(lay: _Layout, total: int) -> np.ndarray:
    """The layout's pid, extended over rows added after the points (breakline crossings)."""
    out = np.empty(total, np.int64)
    out[: len(lay.pid)] = lay.pid
    out[len(lay.pid) :] = np.arange(len(lay.pid), total)
    return out


def _check_tables(tin, lay: _Layout, kept, n: int):
    """(rows, triangles) for the check: the layout's rows, and after them the vertices the
    engine added where breaklines cross (they are vertices, no input points)."""
    idx = tin.input_index
    added = np.flatnonzero(idx < 0)
    ids = np.empty(len(idx), np.int64)
    inside = idx >= 0
    ids[inside] = lay.rows(kept[idx[inside]])
    rows = lay.pts
    if len(added):
        extra = tin.points[added].copy()
        extra[:, :2] *= lay.scale
        rows = np.concatenate([lay.pts, extra])
        ids[added] = n + np.arange(len(added))
    return np.ascontiguousarray(rows), np.ascontiguousarray(ids[tin.triangles].astype(np.int32))


def _link_inputs(tin, rep, point_of_input, kept, n_in: int) -> None:
    """The simplified Tin's maps to the input rows: ``input_index`` the row of each kept point
    (-1 for a breakline crossing), ``point_of_input`` the kept point of each row (-1: dropped)."""
    idx = tin.input_index
    local = np.full(len(rep), -1, np.int64)  # merged point -> kept point of the Tin
    inside = idx >= 0
    local[kept[idx[inside]]] = np.flatnonzero(inside)
    tin.input_index = np.where(inside, rep[kept[np.maximum(idx, 0)]], -1).astype(np.int32)
    tin.point_of_input = local[point_of_input].astype(np.int32)
    del n_in
