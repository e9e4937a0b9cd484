"""The Tin: the paper's tables as numpy arrays, built by :func:`triangulate`.

This is the thin Python layer over the kernels: it validates the input, raises typed errors,
times the phases, and owns the tables.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from tinbuild._jit import carry, chosen_kernels
from tinbuild.errors import (
    DegenerateInputError,
    DuplicatePointError,
    InputError,
    VerificationError,
)

DUPLICATE_RULES = ("first", "last", "min", "max", "mean", "error")
LEGALIZE_MODES = ("incremental", "after")


@dataclass
class TinStats:
    """Statistics of one triangulation (``Tin.stats``; ``as_dict()`` for JSON).

    ``comparisons_*`` are the hull-edge orientation tests made to insert each point after the
    first triangle (the measure of the paper's Table 1). ``legalize`` is ``"incremental"``
    (flips right after each insertion: ``seconds_sweep`` then includes the flips and
    ``seconds_flips`` is 0) or ``"after"`` (the paper's order: all flips after the sweep).
    ``vertical_runs`` counts runs of >= 3 points with equal x (columns of a grid) joined at once
    by a zipper (``run_points`` points in all); their hull walks are the run's two tangents,
    ``run_comparisons`` tests in all, and they are left out of ``comparisons_*``, which
    describe the points joined one at a time as in the paper. ``threads`` is 2 when two half
    sweeps (or the strips) ran at once and were stitched; ``strips`` > 1 when the points were
    cut into vertical strips, each swept along y, joined left to right (then ``flips`` and
    ``flip_tests`` include the stitches' and the comparisons are those of the strips' sweeps).

    With breaklines: ``segments_in`` segments given, ``segments_zero_length`` dropped (both ends
    the same point after duplicate merging), ``constrained_edges`` edges in the result,
    ``segment_splits_at_points`` splits where a segment runs through an existing point,
    ``segment_overlaps`` edges constrained twice (overlapping or repeated segments),
    ``crossing_points`` points inserted where two segments cross (``crossings_on_points`` of
    them rounded onto an existing point, so no point was added), ``constraint_crossed_flips``
    flips that removed crossed edges, and ``constraint_flip_tests`` / ``constraint_flips`` of
    the legalisation after each segment."""

    points_in: int
    duplicates_merged: int
    points: int
    hull_vertices: int
    triangles: int
    edges: int
    comparisons_min: int
    comparisons_max: int
    comparisons_avg: float
    comparisons_total: int
    flips: int
    flip_tests: int
    vertical_runs: int
    run_points: int
    run_comparisons: int
    legalize: str
    threads: int
    seconds_sort: float
    seconds_sweep: float
    seconds_flips: float
    tie_flips: int = 0  # cocircular edges flipped to the perturbation's diagonal (kernels.ties)
    strips: int = 1  # vertical strips swept along y and joined (kernels/strips.py); 1: not used
    # breaklines (triangulate(..., segments=...)); all 0 without them
    segments_in: int = 0
    segments_zero_length: int = 0
    constrained_edges: int = 0
    segment_splits_at_points: int = 0
    segment_overlaps: int = 0
    crossing_points: int = 0
    crossings_on_points: int = 0
    constraint_crossed_flips: int = 0
    constraint_flip_tests: int = 0
    constraint_flips: int = 0
    seconds_constrain: float = 0.0

    def as_dict(self) -> dict:
        return asdict(self)


def _sized(method):
    """A Tin method's kernels as :func:`tinbuild._jit.chosen_kernels` says for its points."""
    import functools

    @functools.wraps(method)
    def chosen(self, *args, **kwargs):
        with chosen_kernels(points=0 if self.points is None else len(self.points)):
            return method(self, *args, **kwargs)

    return chosen


class Tin:
    """A Delaunay TIN: its triangles and their neighbours, with the paper's edge tables
    derived from them on first use.

    Attributes (numpy arrays; ids are 0-based and -1 means "none"):

    points : (n, 3) float64
        The distinct points in scan-line order (x, then y). z is NaN when the input had none.
    has_z : bool
        Whether the input carried z.
    input_index : (n,) int32
        The input row of each ordered point (for merged duplicates: the first row of the group).
    point_of_input : (N,) int32
        For each input row, the ordered point it became (merged duplicates share one).
    triangles : (T, 3) int32
        The CCW vertex ids of each triangle. Side k of triangle t runs from
        ``triangles[t, k]`` to ``triangles[t, (k + 1) % 3]``.
    neighbors : (T, 3) int32
        The triangle across side k of t, -1 on the convex hull.
    hull_sides : (H, 2) int64
        The convex hull, CCW: ``[triangle, side k]`` of each hull edge (from its lowest-numbered
        vertex on).
    edge_table : (E, 4) int32
        Derived on first use (kernels/edges.py): directed edges, start point, end point, left
        triangle, right triangle. In its left triangle an edge runs start -> end
        (counter-clockwise), in its right one end -> start. Numbered triangle by triangle, side
        by side, each edge where first met.
    triangle_table : (T, 3) int32
        Derived with ``edge_table``: the edge id of each side, ``triangle_table[t, k]``.
    hull_table : (H, 3) int32
        Derived: the convex hull, CCW: edge id, start point, end point (the interior on the
        left). H is the number of hull vertices, collinear boundary points included.
    edge_constraint : (E,) uint8
        0 for an ordinary edge, 1 (``HARD``) or 2 (``SOFT``) for an edge of a breakline.
    stats : TinStats
    n_duplicates : int
        Input rows merged into another row (``points_in - points``).

    Counts: T = 2n - H - 2 and E = 3n - H - 3.

    With breaklines the triangulation is the constrained Delaunay triangulation: every edge
    that is not a breakline edge is locally Delaunay. Points added where breaklines cross come
    after the others in ``points``, with ``input_index`` -1. (Their edge tables are those the
    breaklines were inserted on, kept.)
    """

    def __init__(
        self,
        points,
        has_z,
        input_index,
        point_of_input,
        triangles,
        neighbors,
        hull_sides,
        stats,
        kernel_scale=1.0,
        edge_table=None,
        triangle_table=None,
        edge_constraint=None,
    ):
        self.points = points
        self.has_z = has_z
        self.input_index = input_index
        self.point_of_input = point_of_input
        self.triangles = triangles
        self.neighbors = neighbors
        self.hull_sides = hull_sides
        self.stats = stats
        self._edge_table = edge_table
        self._triangle_table = triangle_table
        self._edge_constraint = edge_constraint
        self._hull_table = None
        self._released = False
        self._surface = None  # (x, y scaled, z) for interpolate(), made on first use
        # the exact power of two the kernels multiplied x, y by (see _power_of_two_scale)
        self._kernel_scale = kernel_scale

    @property
    def n_duplicates(self) -> int:
        return self.stats.duplicates_merged

    @property
    def released(self) -> bool:
        """True once :meth:`release_tables` dropped the edge tables (and the input maps)."""
        return self._released

    def _edges(self) -> None:
        """Derive the edge tables (kernels/edges.py) unless they are there."""
        if self._edge_table is None and not self._released:
            from tinbuild.kernels.edges import edge_tables

            with chosen_kernels(points=len(self.points)):
                self._edge_table, self._triangle_table = edge_tables(
                    np.ascontiguousarray(self.triangles), np.ascontiguousarray(self.neighbors)
                )

    @property
    def edge_table(self):
        self._edges()
        return self._edge_table

    @property
    def triangle_table(self):
        self._edges()
        return self._triangle_table

    @property
    def edge_constraint(self):
        if self._edge_constraint is None and not self._released:
            self._edge_constraint = np.zeros(self.edge_table.shape[0], np.uint8)
        return self._edge_constraint

    @property
    def hull_table(self) -> np.ndarray:
        if self._hull_table is None:
            t, k = self.hull_sides[:, 0], self.hull_sides[:, 1]
            tv = self.triangles
            if self._triangle_table is not None:
                ids = self._triangle_table[t, k]
            else:  # the ids edge_tables() gives, without making the tables
                from tinbuild.kernels.edges import hull_edge_ids_of

                with chosen_kernels(points=len(self.points)):
                    ids = hull_edge_ids_of(
                        np.ascontiguousarray(self.neighbors),
                        np.ascontiguousarray(self.hull_sides),
                    )
            self._hull_table = np.column_stack([ids, tv[t, k], tv[t, (k + 1) % 3]]).astype(np.int32)
        return self._hull_table

    def release_tables(self, neighbors: bool = True) -> None:
        """Drop what a DEM or a mesh does not need, to free memory: the edge tables if they were
        derived (``edge_table``, ``triangle_table``, ``edge_constraint`` are None afterwards),
        ``input_index`` and ``point_of_input`` (set to None), and with ``neighbors=False`` the
        ``neighbors`` too (a DEM of the whole TIN needs only its hull, ``hull_sides``).
        ``points``, ``triangles``, ``hull_sides``, ``hull_table`` and ``stats`` stay.
        :meth:`verify` and :meth:`interpolate` then fail with an error. The pipeline does this
        with ``Job(keep_data=False)`` (the command) once every later step can do without
        them."""
        if self._released:
            if not neighbors:
                self.neighbors = None
            return
        self.hull_table  # noqa: B018 - made (and kept) while its tables and neighbours are here
        self._edge_table = self._triangle_table = self._edge_constraint = None
        self.input_index = self.point_of_input = None
        if not neighbors:
            self.neighbors = None
        self._released = True

    def _need_tables(self, what: str) -> None:
        if self.released:
            raise InputError(
                f"{what} needs the Tin's edge tables, which were released to save memory "
                "(a run with Job(keep_data=True), the default, keeps them)"
            )

    def __repr__(self) -> str:
        s = self.stats
        return (
            f"<Tin {s.points} points, {s.triangles} triangles, {s.hull_vertices} hull "
            f"vertices, {s.duplicates_merged} duplicates merged>"
        )

    def with_z(self, z) -> Tin:
        """The same TIN (tables shared) with ``z`` (n,) as its points' z: the surface of another
        value per point (``--value``), its geometry unchanged."""
        import copy

        z = np.asarray(z, dtype=np.float64)
        if z.shape != (len(self.points),):
            raise InputError(f"z must have one value per point ({len(self.points)}), "
                             f"got shape {z.shape}")  # fmt: skip
        other = copy.copy(self)
        other.points = np.column_stack([self.points[:, :2], z])
        other.has_z = True
        other._surface = None
        return other

    @_sized
    def interpolate(self, xy, triangles: bool = False) -> np.ndarray:
        """z of the TIN's linear surface at points ``xy`` (k, 2); NaN outside the TIN. With
        ``triangles``: ``(z, triangle of each point)`` (-1 outside)."""
        from tinbuild.kernels.locate import interpolate

        self._need_tables("interpolate()")
        q = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        s = self._kernel_scale
        if self._surface is None:
            # the kernel's copies of x, y (scaled) and z, made once: callers ask line by line
            self._surface = (
                np.ascontiguousarray(self.points[:, :2] * s),
                np.ascontiguousarray(self.points[:, 2]),
                self.points[:, :2].min(axis=0),
                self.points[:, :2].max(axis=0),
            )
        kxy, z, lo, hi = self._surface
        # Outside the bounding box is outside the TIN: such queries (and NaN) are left out,
        # so that the kernel never sees a coordinate whose differences (or scaled value)
        # could overflow. The walk starts from the last query found inside either way.
        inside = (q[:, 0] >= lo[0]) & (q[:, 0] <= hi[0]) & (q[:, 1] >= lo[1]) & (q[:, 1] <= hi[1])
        every = bool(inside.all())
        qin = q if every else q[inside]
        res, where = interpolate(
            kxy,
            z,
            np.ascontiguousarray(self.neighbors),
            np.ascontiguousarray(self.triangles),
            np.ascontiguousarray(qin[:, 0] * s),
            np.ascontiguousarray(qin[:, 1] * s),
        )
        if not every:
            out = np.full(q.shape[0], np.nan)
            out[inside] = res
            at = np.full(q.shape[0], -1, np.int32)
            at[inside] = where
            res, where = out, at
        return (res, where) if triangles else res

    @_sized
    def verify(self) -> None:
        """Check the tables and the empty-circle property exactly, in O(n).

        With breaklines: every edge that is not constrained must be locally Delaunay (the
        constrained Delaunay triangulation).

        Raises VerificationError naming the first failed check; returns None when valid."""
        from tinbuild.kernels import verify as kv
        from tinbuild.kernels.edges import bad_neighbors

        self._need_tables("verify()")
        xy = self.points if self._kernel_scale == 1.0 else self.points[:, :2] * self._kernel_scale
        tv = np.ascontiguousarray(self.triangles)
        same = self.neighbors.shape == tv.shape
        bad = bad_neighbors(tv, np.ascontiguousarray(self.neighbors)) if same else 0
        if bad >= 0:
            raise VerificationError(
                f"verification failed: the neighbours of triangle {max(bad, 0)} disagree"
            )
        code, index = kv.verify_tables(
            xy,
            np.ascontiguousarray(self.edge_table),
            np.ascontiguousarray(self.triangle_table),
            np.ascontiguousarray(self.triangles),
            np.ascontiguousarray(self.hull_table),
            np.ascontiguousarray(self.edge_constraint, dtype=np.uint8),
        )
        if code == kv.VALID:
            return
        messages = {
            kv.BAD_COUNT: "the counts break T = 2n - h - 2 or E = 3n - h - 3",
            kv.BAD_TRIANGLE_ORIENTATION: f"triangle {index} is not CCW with positive area",
            kv.BAD_EDGE_LINK: f"edge {index} and its triangles disagree",
            kv.UNUSED_POINT: f"point {index} is in no triangle",
            kv.BAD_HULL: f"the hull table is not a closed loop of boundary edges (row {index})",
            kv.NOT_CONVEX: f"the hull is not convex (row {index})",
            kv.NOT_DELAUNAY: f"edge {index} is illegal: not Delaunay",
            kv.BAD_CONSTRAINT: f"constraint flag of edge {index} is not 0, 1 or 2",
            kv.BAD_INDEX: f"triangle {index} has an out-of-range id",
        }
        raise VerificationError("verification failed: " + messages.get(code, f"code {code}"))


def _as_points(points) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool, float, float]:
    """(x, y, z, has_z, the largest |x| or |y|, the smallest non-zero one) of finite points;
    z is empty when the points have none."""
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"points must be an (n, 2) or (n, 3) array of numbers: {exc}") from None
    if arr.ndim != 2 or arr.shape[1] not in (2, 3):
        raise InputError(f"points must be an (n, 2) or (n, 3) array, got shape {arr.shape}")
    from tinbuild.kernels.sort import split_columns

    has_z = arr.shape[1] == 3
    arr = np.ascontiguousarray(arr)  # (one compiled signature: C-ordered rows)
    x = np.empty(arr.shape[0])
    y = np.empty(arr.shape[0])
    # +0.0 turns -0.0 into +0.0, so that the sort keys see one zero
    finite, big, tiny = split_columns(arr, x, y)
    names = ("x", "y", "z")
    for j in range(arr.shape[1] if not finite else 0):  # the message: first bad column and row
        bad = ~np.isfinite(arr[:, j])
        if bad.any():
            row = int(np.argmax(bad))
            raise InputError(
                f"{names[j]} of point {row} is {float(arr[row, j])!r}: coordinates must be finite "
                f"({_points_note(int(bad.sum()))})"
            )
    z = np.ascontiguousarray(arr[:, 2]) if has_z else np.empty(0)
    return x, y, z, has_z, big, tiny


#: Non-zero coordinates must be at least this fraction of the largest |coordinate|.
EXACT_RANGE = 2.0**-120

#: The largest |x| or |y| accepted. Beyond about 1.3e154 the products of two coordinate
#: differences (areas, squared edge lengths, the normals of the facets) overflow float64;
#: beyond 9e307 even the differences do.
MAX_COORDINATE = 1e150


def _points_note(count) -> str:
    return "1 such point" if count == 1 else f"{count} such points"


def _check_range(x, y, big=None, tiny=None) -> None:
    """Refuse data outside the domain where the predicates are exact and the results finite,
    before any kernel runs.

    Huge: beyond ``MAX_COORDINATE`` the kernels would still triangulate (they scale by a
    power of two), but the edge lengths, areas and slopes of the result would be infinite.

    Tiny: the expansion arithmetic is exact as long as nothing underflows: two different
    coordinates differ by at least an ulp of the smaller, so it suffices that every non-zero
    |coordinate| is at least ``EXACT_RANGE`` (2**-120, about 7.5e-37) times the largest. Data
    outside that domain (a subnormal next to 1.0, say) get InputError rather than a wrong
    triangulation. ``big`` and ``tiny``: the largest and smallest non-zero |coordinate|, when
    already known (then the arrays are searched only to name an offending point)."""
    if big is not None and big <= MAX_COORDINATE and not tiny < big * EXACT_RANGE:
        return
    ax = np.abs(x)
    ay = np.abs(y)
    m = max(float(ax.max()), float(ay.max())) if ax.size else 0.0
    if m > MAX_COORDINATE:
        for name, a in (("x", ax), ("y", ay)):
            big = np.flatnonzero(a > MAX_COORDINATE)
            if big.size:
                i = int(big[0])
                v = float(x[i] if name == "x" else y[i])
                raise InputError(
                    f"{name} of point {i} = {v!r} is beyond the largest coordinate tinbuild "
                    f"accepts, {MAX_COORDINATE:g} in absolute value: edge lengths and areas "
                    f"(products of coordinate differences) would overflow "
                    f"({_points_note(big.size)})"
                )
    for name, a in (("x", ax), ("y", ay)):
        nz = np.flatnonzero((a > 0.0) & (a < m * EXACT_RANGE))
        if nz.size:
            i = int(nz[0])
            raise InputError(
                f"{name} of point {i} = {float(a[i]):.17g} is too small next to the largest "
                f"coordinate {m:.17g}: exact predicates need every non-zero coordinate to be "
                f"at least {EXACT_RANGE:.2g} times the largest (round such values to 0)"
            )


def _power_of_two_scale(m) -> float:
    """An exact power of two that brings the largest |coordinate| near 1 when the data are
    uniformly tiny (below 2**-64) or huge (above 2**64); ``m`` is the largest |x| or |y|.

    Multiplying by a power of two is exact and scales every orientation determinant by s**2
    and every in-circle determinant by s**4, so no predicate changes sign; it only keeps the
    products of coordinate differences away from underflow and overflow.

    When even the largest |coordinate| is subnormal (below 2**-1022), 2**-e would overflow:
    the scale is 2**1022 then, which brings the data to at least 2**-52 (every double is a
    multiple of 2**-1074), far enough from underflow."""
    if m == 0.0:
        return 1.0
    e = np.frexp(m)[1]
    if -64 <= e <= 64:
        return 1.0
    return float(np.ldexp(1.0, min(-int(e), 1022)))


PARALLEL_MIN_POINTS = 20_000


def _split_index(x) -> int:
    """A split near the middle between two different x values (0 if there is none)."""
    n = x.shape[0]
    change = np.flatnonzero(x[1:] != x[:-1]) + 1  # x[i - 1] < x[i]
    if change.size == 0:
        return 0
    m = int(change[np.argmin(np.abs(change - n // 2))])
    return m if 3 <= m <= n - 3 else 0


def _sweep_one(kxy, incremental, join_runs):
    """The paper's single sweep over all points (kernels/sweep.py)."""
    from tinbuild.kernels import sweep as kw

    n = kxy.shape[0]
    tv = np.empty((2 * n, 3), np.int32)
    nb = np.empty((2 * n, 3), np.int32)
    hull = [np.full(n, -1, np.int32) for _ in range(3)]
    comps = np.zeros(n, np.int32)
    counters = np.zeros(5, np.int64)
    status, first, nt = kw.sweep_into(kxy, incremental, join_runs, tv, nb, *hull, comps, counters)
    del hull  # (the hull is walked at the end, through the neighbours)
    comps[: first + 1] = -1  # the first hull: no hull walk
    cstats = _comparison_stats(comps)
    del comps
    return status, first, counters, tv[:nt], nb[:nt], cstats, None


def _sweep_two_halves(kxy, m, join_runs):
    """The left and right halves swept at once on two threads (the kernels release the GIL),
    then stitched (kernels/merge.py). Returns the sweep's tuple, or None to fall back."""
    from concurrent.futures import ThreadPoolExecutor

    from tinbuild.kernels import merge as km
    from tinbuild.kernels import sweep as kw

    n = kxy.shape[0]
    nr = n - m
    tv = np.empty((2 * n, 3), np.int32)
    nb = np.empty((2 * n, 3), np.int32)
    left = kxy[:m]
    right = km.right_half(kxy, m)
    hl = [np.full(m, -1, np.int32) for _ in range(3)]
    hr = [np.full(nr, -1, np.int32) for _ in range(3)]
    comps = np.zeros(n, np.int32)  # the two halves' counts side by side (order is irrelevant)
    comps_l = comps[:m]
    comps_r = comps[m:]
    counters = [np.zeros(5, np.int64), np.zeros(5, np.int64)]
    sweep = carry(kw.sweep_into)
    with ThreadPoolExecutor(2) as pool:
        fl = pool.submit(
            sweep, left, True, join_runs, tv[: 2 * m], nb[: 2 * m], *hl, comps_l, counters[0]
        )
        fr = pool.submit(
            sweep, right, True, join_runs, tv[2 * m :], nb[2 * m :], *hr, comps_r, counters[1]
        )
        st_l, k_l, nt_l = fl.result()
        st_r, k_r, nt_r = fr.result()
    del right
    if st_l != kw.OK or st_r != kw.OK:
        return None
    comps_l[: k_l + 1] = -1  # the first hull of each half: no comparisons
    comps_r[: k_r + 1] = -1
    cstats = _comparison_stats(comps)
    del comps, comps_l, comps_r
    count = counters[0] + counters[1]
    st, nt = km.stitch(kxy, m, tv, nb, nt_l, 2 * m, nt_r, *hl, *hr, count)
    if st != km.OK:
        return None
    return kw.OK, -1, count, tv[:nt], nb[:nt], cstats, None


# Strips (kernels/strips.py): used from this many points; about this many point spacings of
# front per strip (docs/benchmarks.md, "The engine at scale")
STRIPS_MIN_POINTS = 20_000
STRIP_FRONT = 10.0
STRIP_MIN_SIZE = 64  # points


def _strip_bounds(xy, threads) -> list[int]:
    """Strip boundaries (indices into the sorted points, each between two different x values,
    every strip >= 3 points). A strip is about STRIP_FRONT point spacings wide, the spacing
    being that of n points spread evenly over the bounding box: sqrt(n * width / height) /
    STRIP_FRONT strips (sqrt(n) / STRIP_FRONT on a square), at least ``threads``, at most one
    per STRIP_MIN_SIZE points."""
    x = xy[:, 0]
    n = x.shape[0]
    width = float(x[-1] - x[0])
    height = float(xy[:, 1].max() - xy[:, 1].min())
    most = n // STRIP_MIN_SIZE
    k = most if height == 0.0 else np.sqrt(n * min(width / height, n)) / STRIP_FRONT
    k = max(threads, min(int(round(k)), most))
    bounds = [0]
    for s in range(1, k):
        b = int(np.searchsorted(x, x[(s * n) // k], "left"))  # the first point of equal x
        if b - bounds[-1] >= 3 and n - b >= 3:
            bounds.append(b)
    bounds.append(n)
    return bounds


def _sweep_strips(kxy, bounds, threads, join_runs):
    """The strips swept along y on ``threads`` threads, each placed and joined to the strips on
    its left as soon as it is done (kernels/strips.py). Returns the sweep's tuple, or None to
    fall back."""
    from concurrent.futures import ThreadPoolExecutor

    from tinbuild.kernels import merge as km
    from tinbuild.kernels import strips as ks
    from tinbuild.kernels import sweep as kw
    from tinbuild.kernels import ties as kt

    n = kxy.shape[0]
    tv = np.empty((2 * n, 3), np.int32)
    nb = np.empty((2 * n, 3), np.int32)
    links = np.empty((3, n), np.int32)  # the hull so far: next, prev, triangle (global ids)
    # the joins' flip marks, a byte a side; on return, the tie candidates (kernels/ties.py)
    mark = np.zeros(6 * n, np.uint8)
    counters = np.zeros(5, np.int64)
    parts = []  # each strip's _comparison_part

    def sweep_strip(a, b):
        order = ks.strip_order(kxy, a, b)  # y descending, then x ascending
        hs = np.full((3, b - a), -1, np.int32)
        cnt = np.zeros(5, np.int64)
        comps = np.zeros(b - a, np.int32)
        txy = ks.turned(kxy, a, order)
        tv_s, nb_s = tv[2 * a : 2 * b], nb[2 * a : 2 * b]
        st, first, nt_s = kw.sweep_into(
            txy, True, join_runs, tv_s, nb_s, hs[0], hs[1], hs[2], comps, cnt
        )
        if st == kw.OK:  # its tie candidates, in its rows of the marks (moved with its rows)
            kt.mark_ties(txy, tv_s, nb_s, 0, nt_s, mark[6 * a : 6 * b])
        comps[: first + 1] = -1  # the strip's first hull: no hull walk
        return st, nt_s, order, hs, cnt, _comparison_part(comps)

    spans = list(zip(bounds[:-1], bounds[1:], strict=True))
    pool = ThreadPoolExecutor(threads) if threads > 1 else None  # 1: all in this thread
    done = (
        (sweep_strip(a, b) for a, b in spans)
        if pool is None
        else _ahead(pool, carry(sweep_strip), spans, 2 * threads)
    )
    nt = 0
    try:
        for s, (st, nt_s, order, hs, cnt, part) in enumerate(done):
            parts.append(part)
            if st != kw.OK:
                return None
            a = bounds[s]
            counters += cnt
            ks.place(tv, nb, a, order, 2 * a, nt_s, nt, hs, *links, mark)
            del order, hs
            nt += nt_s
            if s:
                st, nt = ks.join(kxy, a, tv, nb, nt, *links, mark, counters)
                if st != km.OK:
                    return None
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    del links
    cstats = _comparison_fields(parts)
    return kw.OK, -1, counters, tv[:nt], nb[:nt], cstats, mark[: 3 * nt]


def _break_ties(xy, tv, nb, threads, cand=None) -> int:
    """kernels/ties.py: the undecided in-circle tests flagged (the two halves of the triangles
    on two threads when ``threads`` is 2), then the ties among them broken in side order.
    ``cand``: the flags already made (by the strips). Returns the number of flips."""
    from tinbuild.kernels import ties as kt

    nt = tv.shape[0]
    if cand is not None:
        return kt.break_ties(xy, tv, nb, cand)
    cand = np.empty(3 * nt, np.uint8)
    if threads > 1 and nt >= 2 * PARALLEL_MIN_POINTS:
        from concurrent.futures import ThreadPoolExecutor

        half = nt // 2
        with ThreadPoolExecutor(1) as pool:
            job = pool.submit(carry(kt.mark_ties), xy, tv, nb, half, nt, cand)
            kt.mark_ties(xy, tv, nb, 0, half, cand)
            job.result()
    else:
        kt.mark_ties(xy, tv, nb, 0, nt, cand)
    return kt.break_ties(xy, tv, nb, cand)


def _ahead(pool, fn, spans, depth):
    """The results of ``fn(a, b)`` over ``spans`` in order, at most ``depth`` of them submitted
    to ``pool`` and not yet taken: a strip's order and hull links (20 bytes a point) are
    held from its sweep until it is placed, so no more strips than that are waiting."""
    from collections import deque
    from itertools import islice

    todo = iter(spans)
    pending = deque(pool.submit(fn, *span) for span in islice(todo, depth))
    while pending:
        result = pending.popleft().result()
        span = next(todo, None)
        if span is not None:
            pending.append(pool.submit(fn, *span))
        yield result


KIND_CODES = {"hard": 1, "soft": 2}


def _as_segments(segments, kinds, n_in, point_of_input):
    """Validate the segments (row pairs) and kinds; map them to the ordered points.

    Returns (segments (S', 2) int32 of point ids without the zero-length ones, kinds (S',)
    uint8, number dropped as zero-length, number given)."""
    if segments is None:
        if kinds is not None:
            raise InputError("segment_kinds given without segments")
        return None, None, 0, 0
    try:
        seg = np.asarray(segments)
    except (TypeError, ValueError) as exc:
        raise InputError(f"segments must be an (S, 2) array of point rows: {exc}") from None
    if seg.size == 0:
        seg = seg.reshape(0, 2)
    if seg.ndim != 2 or seg.shape[1] != 2:
        raise InputError(f"segments must be an (S, 2) array of point rows, got shape {seg.shape}")
    if seg.shape[0] and not np.issubdtype(seg.dtype, np.integer):
        if not np.issubdtype(seg.dtype, np.floating) or not np.all(seg == np.round(seg)):
            raise InputError("segments must hold integer row numbers of the points")
    seg = seg.astype(np.int64)
    bad = (seg < 0) | (seg >= n_in)
    if bad.any():
        i = int(np.argmax(bad.any(axis=1)))
        raise InputError(
            f"segment {i} refers to point row {int(seg[i][bad[i]][0])}, but there are {n_in} "
            f"points (rows 0 to {n_in - 1})"
        )
    ns = seg.shape[0]
    if kinds is None:
        kind = np.full(ns, 1, np.uint8)
    elif isinstance(kinds, str):
        if kinds not in KIND_CODES:
            raise InputError(f"unknown segment kind {kinds!r}: use 'hard' or 'soft'")
        kind = np.full(ns, KIND_CODES[kinds], np.uint8)
    else:
        raw = np.asarray(kinds)
        if raw.shape != (ns,):
            raise InputError(
                f"segment_kinds must have one entry per segment ({ns}), got {raw.shape}"
            )
        if raw.dtype.kind in "US":
            hard = raw == "hard"
            known = hard | (raw == "soft")
            if not known.all():
                unknown = raw[np.argmin(known)].item()
                raise InputError(f"unknown segment kind {unknown!r}: use 'hard' or 'soft'")
            kind = np.where(hard, KIND_CODES["hard"], KIND_CODES["soft"]).astype(np.uint8)
        else:
            if ns and not np.isin(raw, (1, 2)).all():
                raise InputError("segment_kinds must be 'hard'/'soft' or 1 (hard) / 2 (soft)")
            kind = raw.astype(np.uint8)
    ids = point_of_input[seg].astype(np.int32)
    keep = ids[:, 0] != ids[:, 1]
    return np.ascontiguousarray(ids[keep]), kind[keep], int(ns - keep.sum()), ns


def _constrain(pts, kxy, scale, tv, nb, seg, kinds, counters):
    """Insert the segments (kernels/constrain.py) on the edge tables derived from ``tv`` and
    ``nb`` (kernels/edges.py; the memory of breaklines is not the engine's), and the
    neighbours back from the result. Returns (pts, kxy, ed, te, tv, nb, constraint flags,
    the number of points added at crossings)."""
    from tinbuild.kernels import constrain as kc
    from tinbuild.kernels import edges as ke

    ed, te = ke.edge_tables(tv, nb)
    del nb

    n = pts.shape[0]
    ne = ed.shape[0]
    nt = te.shape[0]
    # In scan-line order of their first point: the tables are laid out in roughly that order
    # (the sweep numbers edges and triangles as it goes), so consecutive segments work on
    # memory that is already in the cache. The order does not change the result.
    order = np.argsort(np.minimum(seg[:, 0], seg[:, 1]), kind="stable")
    seg = np.ascontiguousarray(seg[order])
    kinds = np.ascontiguousarray(kinds[order])
    # The sweep's own arrays, not copies: without crossings nothing grows, and the kernel
    # reallocates (by an eighth) only when a crossing point needs room. It never writes into
    # the rows it was given beyond the tables' own updates.
    xy = kxy  # (n, 2) or (n, 3) C-ordered; the kernel reads columns 0 and 1
    z = np.ascontiguousarray(pts[:, 2])
    ed2, te2, tv2 = ed, te, tv
    # each crossing adds 4 pieces; S segments cross at most S (S - 1) / 2 times
    ns = np.int64(seg.shape[0])
    max_steps = 4 * ns * ns + 64 * ns + 100_000
    max_crossings = ns * (ns - 1) // 2 + 8 * ns + 64
    status, xy, z, ed2, te2, tv2, cons, n2, ne2, nt2 = kc.constrain(
        xy, z, ed2, te2, tv2, n, ne, nt, seg, kinds, counters, max_steps, max_crossings
    )
    if status == kc.OUTSIDE:
        raise DegenerateInputError(
            "two breaklines cross so close to the edge of the TIN that their crossing point "
            "rounds outside it; move or shorten one of them"
        )
    if status != kc.OK:
        raise InputError(f"inserting the breaklines failed with status {status} (please report)")
    added = n2 - n
    if added:
        new = np.empty((n2, 3))
        new[:n] = pts
        new[n:, :2] = xy[n:n2, :2] / scale
        new[n:, 2] = z[n:n2]
        pts = new
        kxy = pts if scale == 1.0 else np.ascontiguousarray(xy[:n2, :2])
    ed2, te2, tv2 = ed2[:ne2], te2[:nt2], tv2[:nt2]
    return pts, kxy, ed2, te2, tv2, ke.neighbors_of(ed2, te2), cons[:ne2], added


def segment_work(segments_xy, limit: int) -> int:
    """The points that inserting the segments ``segments_xy`` ((m, 4): x0, y0, x1, y1) adds
    where they cross, counted up to about ``limit`` (the kernels' mode needs to know whether
    the work is small, not how large: past the limit the count stops). A dense net of crossing
    lines over a few points makes a large TIN (600 lines in a grid: 90,000 crossings). Float
    orientations: an estimate (an overlap along a line is no crossing)."""
    s = np.asarray(segments_xy, dtype=np.float64).reshape(-1, 4)
    m = len(s)
    if limit < 0 or m * (m - 1) // 2 <= limit:  # even if every pair crossed, the work is small
        return m * (m - 1) // 2 if limit >= 0 else 0
    if m > 4 * max(limit, 1):  # so many segments: large work anyway
        return m
    crossings = 0
    with np.errstate(all="ignore"):
        for i0 in range(0, m, 256):
            a = s[i0 : i0 + 256, None, :]
            b = s[None, :, :]
            d1 = _orient_f(a[..., 0:2], a[..., 2:4], b[..., 0:2])
            d2 = _orient_f(a[..., 0:2], a[..., 2:4], b[..., 2:4])
            d3 = _orient_f(b[..., 0:2], b[..., 2:4], a[..., 0:2])
            d4 = _orient_f(b[..., 0:2], b[..., 2:4], a[..., 2:4])
            crossings += int(np.count_nonzero((d1 * d2 < 0) & (d3 * d4 < 0)))
            if crossings // 2 > limit:
                break
    return crossings // 2  # (each pair is counted from both of its segments)


def _orient_f(p, q, r):
    return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (
        r[..., 0] - p[..., 0]
    )


def _work_of(points, segments) -> int:
    """The points a triangulation of ``points`` with ``segments`` works on: the points, and
    the crossings of the segments when the points are few (:func:`segment_work`)."""
    from tinbuild._jit import PYTHON_POINTS

    try:
        n = len(points)
    except TypeError:
        return 1 << 62
    if segments is None or n > PYTHON_POINTS:
        return n
    try:
        xy = np.asarray(points, dtype=np.float64)[:, :2]
        seg = np.asarray(segments, dtype=np.int64).reshape(-1, 2)
        return n + segment_work(np.column_stack([xy[seg[:, 0]], xy[seg[:, 1]]]),
                                PYTHON_POINTS - n)  # fmt: skip
    except (TypeError, ValueError, IndexError):
        return n  # (bad segments: the triangulation says what is wrong with them)


def triangulate(
    points,
    *,
    duplicates: str = "first",
    tolerance: float = 0.0,
    legalize: str = "incremental",
    threads: int | None = None,
    join_runs: bool = True,
    segments=None,
    segment_kinds=None,
    overwrite_points: bool = False,
) -> Tin:
    """Delaunay-triangulate scattered points with the Chen-Huang sweep and exact flips.

    Parameters
    ----------
    points : array_like, (n, 2) or (n, 3)
        x, y and optionally z. z is carried to the Tin and never used by the geometry.
    duplicates : {"first", "last", "min", "max", "mean", "error"}
        How the z of points with equal x, y (or within ``tolerance``) is merged: the z of the
        first or last input row of the group, the lowest, the highest or the mean; ``"error"``
        raises DuplicatePointError instead. The merged point keeps the first row's x, y.
    tolerance : float
        0 merges exact duplicates only. Above 0, a point within ``tolerance`` (Euclidean, in
        x, y) of an earlier kept point, in input order, joins the earliest such point.
    legalize : {"incremental", "after"}
        Flip right after each insertion, re-testing only the edges opposite the new point
        (default, the faster), or run the course's flip loop once after the sweep (the paper).
    threads : {None, 1, 2}
        From 20,000 points (incremental, ``join_runs``) the points are cut into vertical
        strips (about sqrt(n) / 10, split between two x values), each swept along y by the
        paper's algorithm, and joined left to right along the pocket between their hulls
        (kernels/strips.py): a short front, so about 3 flips a point at any n instead of 11-16
        growing with n; ``threads`` strips are swept at once. Below that, or if a strip cannot
        be swept (all collinear), 1: one sweep over all points, exactly the paper's algorithm;
        2 (incremental only): the left and right halves (split between two x values) are swept
        at the same time on two cores, the right one from the right, then stitched and
        legalised. The result is always exactly Delaunay, the same triangulation (ties are
        broken after). None (default): 2 when there are at least 20,000 points and 2 cores.

    join_runs : bool
        True (default): a vertical run (>= 3 points with equal x, right of every earlier point:
        a grid column) is joined at once by a zipper, instead of fanning its first point to the
        whole previous column and undoing the fan with O(run length) flips a point. False
        joins every point on its own, as the paper does (with ``threads=1``: the paper's
        algorithm exactly, as used for its Table 1 in docs/benchmarks.md).
    segments : array_like of int, (S, 2), optional
        Breakline segments as pairs of row numbers of ``points``. Each becomes a chain of
        constrained edges and the result is the constrained Delaunay triangulation. Segments
        through an existing point are split there, overlapping ones merged, zero-length ones
        (both ends the same point after duplicate merging) dropped, and crossing ones split at
        a new point (its x, y rounded from the exact crossing, see kernels/constrain.py; its
        z interpolated along the lines). ``Tin.stats`` counts each case.
    segment_kinds : "hard", "soft" or array_like (S,) of those (or 1 / 2), optional
        Default "hard". Both kinds are edges of the TIN, so the linear surface follows both;
        the kind is kept in ``Tin.edge_constraint`` (hard wins where they share an edge) and
        decides the z of a crossing point (a hard line's z wins over a soft one's).
    overwrite_points : bool
        False (default): ``points`` is left as it is. True: when ``points`` is a writeable
        C-ordered (n, 3) float64 array, its memory becomes ``Tin.points`` (the rows are
        reordered in place, merged duplicates dropped), which saves a copy of the points; its
        contents are undefined afterwards (the pipeline passes the points it read this way).

    Raises
    ------
    InputError
        Not an (n, 2)/(n, 3) array, NaN or infinite coordinates, x or y beyond
        ``MAX_COORDINATE`` (1e150) in absolute value, non-zero coordinates too small next to
        the largest (``EXACT_RANGE``), bad option.
    DegenerateInputError
        Fewer than 3 distinct points, or all points collinear.
    DuplicatePointError
        Duplicates found and ``duplicates="error"``.

    Examples
    --------
    >>> import tinbuild
    >>> tin = tinbuild.triangulate([[0, 0, 1.0], [1, 0, 2.0], [0, 1, 3.0], [1, 1, 4.0]])
    >>> tin.triangles.shape, tin.hull_table.shape[0]
    ((2, 3), 4)
    >>> tin.verify()
    """
    with chosen_kernels(points=_work_of(points, segments)):
        return _triangulate(points, duplicates, tolerance, legalize, threads, join_runs, segments,
                            segment_kinds, overwrite_points)  # fmt: skip


def _triangulate(points, duplicates, tolerance, legalize, threads, join_runs, segments,
                 segment_kinds, overwrite_points) -> Tin:  # fmt: skip
    tolerance, join_runs = _check_options(duplicates, tolerance, legalize, threads, join_runs)
    x, y, z, has_z, big, tiny = _as_points(points)
    _check_range(x, y, big, tiny)
    n_in = x.shape[0]
    if n_in < 3:
        raise DegenerateInputError(f"need at least 3 points to triangulate, got {n_in}")
    reuse = points if overwrite_points and _reusable(points) else None
    del points

    t0 = time.perf_counter()
    rep, point_of_input, pts = _merge_duplicates(x, y, z, duplicates, tolerance, reuse)
    del reuse
    del x, y, z  # the input copies are no longer needed: keep the peak low
    m = pts.shape[0]
    if tolerance > 0:  # (exact duplicates share x, y: the largest |coordinate| stays)
        big = max(float(np.abs(pts[:, 0]).max()), float(np.abs(pts[:, 1]).max()))
    scale = _power_of_two_scale(big)
    # the kernels read columns 0 and 1 of a C-ordered (m, >= 2) array
    kxy = pts if scale == 1.0 else pts[:, :2] * scale
    t1 = time.perf_counter()
    incremental = legalize == "incremental"
    result, used, strips = _sweep(kxy, incremental, threads, join_runs)
    status, first, counters, tv, nb, cstats, ties = result
    del result
    t2 = time.perf_counter()
    if not incremental:
        from tinbuild.kernels import flips as kf

        if kf.flip_all(kxy, tv, nb, counters) != 0:
            raise InputError("the flip loop did not converge (please report this)")
    # cocircular points: one TIN in every run
    tie_flips = _break_ties(kxy, tv, nb, used, ties)
    del ties
    t3 = time.perf_counter()

    seg, kinds, n_zero, n_seg = _as_segments(segments, segment_kinds, n_in, point_of_input)
    edge_table = te = edge_constraint = None
    ccount = np.zeros(8, np.int64)
    t4 = time.perf_counter()
    if seg is not None and seg.shape[0]:
        pts, kxy, edge_table, te, tv, nb, edge_constraint, added = _constrain(
            pts, kxy, scale, tv, nb, seg, kinds, ccount
        )
        if added:
            rep = np.concatenate([rep, np.full(added, -1, rep.dtype)])
    t5 = time.perf_counter()
    from tinbuild.kernels import sweep as kw

    hull_sides = kw.hull_walk(tv, nb)
    del kxy
    h = int(hull_sides.shape[0])
    stats = TinStats(
        points_in=n_in,
        duplicates_merged=n_in - m,
        points=pts.shape[0],
        hull_vertices=h,
        triangles=int(tv.shape[0]),
        edges=(3 * int(tv.shape[0]) + h) // 2,
        **cstats,
        **_counter_fields(SWEEP_COUNTERS, counters),
        legalize=legalize,
        threads=used,
        seconds_sort=t1 - t0,
        seconds_sweep=t2 - t1,
        seconds_flips=0.0 if incremental else t3 - t2,
        tie_flips=int(tie_flips),
        strips=strips,
        segments_in=n_seg,
        segments_zero_length=n_zero,
        constrained_edges=0 if edge_constraint is None else int(np.count_nonzero(edge_constraint)),
        **_counter_fields(CONSTRAINT_COUNTERS, ccount),
        seconds_constrain=t5 - t4,
    )
    return Tin(
        points=pts,
        has_z=has_z,
        input_index=rep,
        point_of_input=point_of_input,
        triangles=tv,
        neighbors=nb,
        hull_sides=hull_sides,
        stats=stats,
        kernel_scale=scale,
        edge_table=edge_table,
        triangle_table=te,
        edge_constraint=edge_constraint,
    )


def _check_options(duplicates, tolerance, legalize, threads, join_runs) -> tuple[float, bool]:
    """Refuse unknown options; returns (tolerance as a float, join_runs as a bool)."""
    if duplicates not in DUPLICATE_RULES:
        raise InputError(
            f"unknown duplicate rule {duplicates!r}: use one of {', '.join(DUPLICATE_RULES)}"
        )
    if threads not in (None, 1, 2):
        raise InputError(f"threads must be 1 or 2 (or None for automatic), got {threads!r}")
    join_runs = bool(join_runs)
    if legalize not in LEGALIZE_MODES:
        raise InputError(f"unknown legalize mode {legalize!r}: use one of {LEGALIZE_MODES}")
    try:
        tolerance = float(tolerance)
    except (TypeError, ValueError):
        raise InputError(f"tolerance must be a number, got {tolerance!r}") from None
    if not np.isfinite(tolerance) or tolerance < 0:
        raise InputError(f"tolerance must be finite and >= 0, got {tolerance!r}")
    return tolerance, join_runs


def _z_rule(duplicates: str) -> int:
    """The kernels' code of a duplicate rule ("error" merges nothing: the first row's z)."""
    from tinbuild.kernels import sort as ks

    return {"first": ks.Z_FIRST, "last": ks.Z_LAST, "min": ks.Z_MIN, "max": ks.Z_MAX,
            "mean": ks.Z_MEAN, "error": ks.Z_FIRST}[duplicates]  # fmt: skip


def merge_values(tin: Tin, values, duplicates: str = "first") -> np.ndarray:
    """(n,) one value per point of ``tin``: the per-input-row ``values`` (N,) merged over each
    group of duplicates by the ``duplicates`` rule, exactly as :func:`triangulate` merged z
    (the same rows, in the same order: bit-identical to triangulating with z = ``values``).

    Points that no input row became (breakline crossings) get NaN."""
    from tinbuild.kernels import sort as ks

    values = np.ascontiguousarray(values, dtype=np.float64)
    poi = tin.point_of_input
    if values.shape != poi.shape:
        raise InputError(f"values must have one entry per input row ({poi.shape[0]}), "
                         f"got shape {values.shape}")  # fmt: skip
    n = len(tin.points)
    m = int(poi.max()) + 1 if poi.size else 0
    out = np.full(n, np.nan)
    out[:m] = ks.merge_values(values, poi, m, _z_rule(duplicates))
    return out


def _reusable(points) -> bool:
    """Whether ``points`` can hold the Tin's points in its own memory (overwrite_points)."""
    return (
        isinstance(points, np.ndarray)
        and points.dtype == np.float64
        and points.ndim == 2
        and points.shape[1] == 3
        and points.flags.c_contiguous
        and points.flags.writeable
    )


def _merge_duplicates(x, y, z, duplicates, tolerance, reuse=None):
    """Scan-line order and duplicate merging (kernels/sort.py).

    Returns (rep: the input row of each distinct point, point_of_input, pts (m, 3) in
    scan-line order); raises DuplicatePointError (``duplicates="error"``) or
    DegenerateInputError (fewer than 3 distinct points). ``reuse``: the (n, 3) input array
    whose memory holds ``pts`` (reordered in place) instead of a new array."""
    from tinbuild.kernels import sort as ks

    n_in = x.shape[0]
    rule = _z_rule(duplicates)
    pts = None
    if tolerance > 0:
        leader = ks.cluster_tolerance(x, y, tolerance)
        if z.shape[0] == 0:
            z = np.full(n_in, np.nan)
        rep, point_of_input, zm = ks.merge_by_leader(x, y, z, leader, rule)
    else:
        order = ks.scanline_order(x, y)
        # without reuse, the distinct points are written in the merge's own pass
        pts = np.empty((0 if reuse is not None else n_in, 3))
        rep, point_of_input, zm = ks.merge_exact(x, y, z, order, rule, pts)
        del order
    m = rep.shape[0]
    if duplicates == "error" and m < n_in:
        dup = np.flatnonzero(rep[point_of_input] != np.arange(n_in))[0]
        first = rep[point_of_input[dup]]
        how = "the same x, y" if tolerance == 0 else f"x, y within {tolerance}"
        raise DuplicatePointError(
            f"input rows {first} and {dup} have {how} ({float(x[dup])!r}, {float(y[dup])!r}); "
            f"{n_in - m} duplicate rows in all"
        )
    if m < 3:
        raise DegenerateInputError(
            f"need at least 3 distinct points to triangulate, got {m} "
            f"({n_in - m} of {n_in} input points are duplicates)"
        )
    if reuse is not None:
        ks.gather_rows_inplace(reuse, rep, zm)
        return rep, point_of_input, reuse[:m]
    if pts is not None:
        if m < n_in:
            pts.resize((m, 3), refcheck=False)  # (no view of it exists yet)
        return rep, point_of_input, pts
    pts = np.empty((m, 3))
    pts[:, 0] = x[rep]
    pts[:, 1] = y[rep]
    pts[:, 2] = zm
    return rep, point_of_input, pts


def _sweep(kxy, incremental, threads, join_runs):
    """One sweep, or two half sweeps stitched (threads); raises on collinear input.

    Returns (the sweep's tuple, the number of threads that ran, the number of strips)."""
    from tinbuild.kernels import sweep as kw

    m = kxy.shape[0]
    if threads is None:
        import os

        threads = 2 if m >= PARALLEL_MIN_POINTS and (os.cpu_count() or 1) >= 2 else 1
    result = None
    used = strips = 1
    if incremental and join_runs and m >= STRIPS_MIN_POINTS:
        bounds = _strip_bounds(kxy, threads)
        if len(bounds) > 2:
            result = _sweep_strips(kxy, bounds, threads, join_runs)
            used = min(threads, len(bounds) - 1)
            strips = len(bounds) - 1 if result is not None else 1
    split = _split_index(kxy[:, 0]) if result is None and threads == 2 and incremental else 0
    if split:
        result = _sweep_two_halves(kxy, split, join_runs)
        used = 2
    if result is None:
        result = _sweep_one(kxy, incremental, join_runs)
        used = 1
    status = result[0]
    if status == kw.COLLINEAR:
        raise DegenerateInputError(
            f"all {m} distinct points are collinear: there is no triangulation"
        )
    if status != kw.OK:
        raise InputError(f"the sweep failed with status {status} (please report this)")
    return result, used, strips


def _comparison_stats(comps) -> dict:
    """comparisons_* of TinStats from the per-point counts (-1: no hull walk)."""
    return _comparison_fields([_comparison_part(comps)])


def _comparison_part(comps) -> tuple[int, int, int, int]:
    """(points walked, min, max, total comparisons) of per-point counts (-1: no hull walk)."""
    walked = comps >= 0
    count = int(np.count_nonzero(walked))
    if not count:
        return 0, 0, 0, 0
    big = np.iinfo(np.int32).max
    total = int(comps.sum(dtype=np.int64)) + (comps.shape[0] - count)  # the -1 entries
    return count, int(np.where(walked, comps, big).min()), int(comps.max()), total


def _comparison_fields(parts) -> dict:
    """comparisons_* of TinStats from the :func:`_comparison_part` of each sweep."""
    parts = [p for p in parts if p[0]]
    if not parts:
        return {"comparisons_min": 0, "comparisons_max": 0, "comparisons_avg": 0.0,
                "comparisons_total": 0}  # fmt: skip
    count = sum(p[0] for p in parts)
    total = sum(p[3] for p in parts)
    return {
        "comparisons_min": min(p[1] for p in parts),
        "comparisons_max": max(p[2] for p in parts),
        "comparisons_avg": total / count,
        "comparisons_total": total,
    }


#: The sweep's counters (kernels/sweep.py) and the constrain kernel's (kernels/constrain.py),
#: in their index order, as TinStats fields.
SWEEP_COUNTERS = ("flip_tests", "flips", "vertical_runs", "run_points", "run_comparisons")
CONSTRAINT_COUNTERS = (
    "constraint_flip_tests",
    "constraint_flips",
    "segment_splits_at_points",
    "segment_overlaps",
    "crossing_points",
    "crossings_on_points",
    "constraint_crossed_flips",
)


def _counter_fields(names, counters) -> dict:
    return {name: int(counters[i]) for i, name in enumerate(names)}
