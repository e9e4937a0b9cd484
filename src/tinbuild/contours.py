"""Contour lines traced on the TIN (exact linear contours on the triangles, no grid).

:func:`contour_lines` intersects every kept triangle with the levels ``base + k * interval``
that cross it and joins the pieces across shared edges into lines
(:mod:`tinbuild.kernels.contours` does the work and documents the rules). In short:

* **A vertex exactly at a level counts as above it.** A contour at level L is the outline of
  the ground at or above L, drawn with the higher ground on its left (closed contours around a
  hill run counter-clockwise). It never has a zero-length piece and never runs twice along
  the same segment. Parts of the level set without width draw nothing: a summit or a pit
  exactly at L, a crest line exactly at L with lower ground on both sides, a valley floor
  exactly at L with higher ground on both sides. Flat triangles exactly at L draw nothing
  inside; a plateau at L is outlined where it meets lower ground.
* Lines end where the (trimmed) TIN ends and are **closed** (first vertex == last vertex)
  when they come back to their start.
* Each contour vertex lies on a TIN edge (or is a TIN vertex at the level); its coordinates
  depend on that edge and the level only, so the two triangles of an edge share them bit for
  bit.
* Levels are the decimal values ``base + k * interval`` (computed in decimal from the numbers
  as written, then rounded once to the nearest double, so ``--contours 0.1`` gives exactly the
  double 0.3, not 0.30000000000000004) for every k with ``zmin <= level <= zmax``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from decimal import Decimal, localcontext

import numpy as np

from tinbuild.errors import InputError, VerificationError

__all__ = ["MAX_LEVELS", "Contours", "contour_levels", "contour_lines"]

MAX_LEVELS = 100_000
"""The most levels one call may trace (a smaller interval is almost surely a unit mistake)."""


@dataclass(frozen=True)
class Contours:
    """Contour lines of a TIN, as flat arrays.

    Attributes
    ----------
    levels : (L,) float64
        Every level tried, increasing (some may have no line).
    elev : (N,) float64
        The level of each line.
    closed : (N,) bool
        Whether each line is closed (its last vertex repeats its first).
    starts : (N + 1,) int64
        Line i has the vertices ``xy[starts[i]:starts[i + 1]]``.
    xy : (P, 2) float64
        The vertices of all lines, one line after the other.
    nodes : (P,) int64
        Where each vertex lies: a TIN vertex id (``< n_points``, a vertex exactly at the level)
        or ``n_points + e`` for a crossing of TIN edge ``e`` (a row of ``edge_table``).
    n_points : int
        The TIN's number of points (to decode ``nodes``).
    cancelled, loops : int
        Degenerate pieces left out (see :mod:`tinbuild.kernels.contours`): segments along an
        edge at the level with lower ground on both sides, and zero-length pieces.
    """

    levels: np.ndarray
    elev: np.ndarray
    closed: np.ndarray
    starts: np.ndarray
    xy: np.ndarray
    nodes: np.ndarray
    n_points: int
    cancelled: int = 0
    loops: int = 0

    def __len__(self) -> int:
        return int(len(self.elev))

    def coords(self, i: int) -> np.ndarray:
        """(m, 3) x, y, elev of line i."""
        a, b = int(self.starts[i]), int(self.starts[i + 1])
        out = np.empty((b - a, 3))
        out[:, :2] = self.xy[a:b]
        out[:, 2] = self.elev[i]
        return out

    @property
    def line_of_vertex(self) -> np.ndarray:
        """(P,) int64: the line each vertex belongs to."""
        return np.repeat(np.arange(len(self), dtype=np.int64), np.diff(self.starts))

    def xyz(self) -> np.ndarray:
        """(P, 3) every vertex with its line's level as z."""
        out = np.empty((len(self.xy), 3))
        out[:, :2] = self.xy
        out[:, 2] = np.repeat(self.elev, np.diff(self.starts))
        return out

    def geometries(self) -> np.ndarray:
        """A shapely array of LineString Z (x, y, elev), one per line."""
        import shapely

        if len(self) == 0:
            return np.empty(0, dtype=object)
        return shapely.linestrings(self.xyz(), indices=self.line_of_vertex)


def _decimal(value: float) -> Decimal:
    return Decimal(repr(float(value)))


def contour_levels(zmin: float, zmax: float, interval: float, base: float = 0.0) -> np.ndarray:
    """The levels ``base + k * interval`` in ``[zmin, zmax]``, increasing.

    Raises InputError for an interval that is not a positive finite number, a base that is not
    finite, or more than :data:`MAX_LEVELS` levels.
    """
    try:
        interval = float(interval)
        base = float(base)
    except (TypeError, ValueError):
        raise InputError(
            f"contour interval and base must be numbers, not {interval!r}, {base!r}"
        ) from None
    if not (math.isfinite(interval) and interval > 0):
        raise InputError(f"the contour interval must be a positive number, not {interval!r}")
    if not math.isfinite(base):
        raise InputError(f"the contour base must be a finite number, not {base!r}")
    with localcontext() as ctx:
        # enough digits that sums and products of the numbers' shortest decimals are exact
        # (doubles span about 630 decimal orders of magnitude, 17 significant digits each)
        ctx.prec = 800
        d_int, d_base = _decimal(interval), _decimal(base)
        k_lo = math.ceil((_decimal(zmin) - d_base) / d_int)
        k_hi = math.floor((_decimal(zmax) - d_base) / d_int)
        count = k_hi - k_lo + 1
        if count > MAX_LEVELS:
            raise InputError(
                f"contour interval {interval:g} gives {count} levels over z {zmin:g} .. "
                f"{zmax:g}; at most {MAX_LEVELS} are traced (choose a larger interval)"
            )
        # one more on each side: a quotient rounded in its last digit cannot lose a level
        values = [float(d_base + k * d_int) for k in range(k_lo - 1, k_hi + 2)]
    levels = np.array(values, dtype=np.float64)
    # the decimal -> double rounding may step just outside [zmin, zmax]: such a level crosses
    # nothing; and distinct decimals may round to the same double (a tiny interval far from 0)
    levels = np.unique(levels[(levels >= zmin) & (levels <= zmax)])
    return levels


def _kept_neighbors(tin, keep):
    neighbors = np.asarray(tin.neighbors, dtype=np.int32)
    n_tri = len(neighbors)
    if keep is None:
        return neighbors, None
    keep = np.asarray(keep)
    if keep.dtype != np.bool_ or keep.shape != (n_tri,):
        raise InputError(
            f"keep must be a boolean mask of shape ({n_tri},), got {keep.dtype} {keep.shape}"
        )
    valid = neighbors >= 0
    gone = np.zeros(neighbors.shape, dtype=bool)
    gone[valid] = ~keep[neighbors[valid]]
    return np.where(gone, -1, neighbors).astype(np.int32), keep


def contour_lines(tin, interval: float, base: float = 0.0, keep=None) -> Contours:
    """Contour lines of a TIN at ``base + k * interval``, traced on its (kept) triangles.

    Parameters
    ----------
    tin : Tin
        A TIN with z (``tin.has_z``).
    interval : float
        Positive contour interval.
    base : float
        A level every other level is a whole number of intervals away from (default 0).
    keep : (T,) bool array, optional
        The triangles to contour (boundary control); lines end at the boundary of the kept
        triangles. All when None.

    Returns
    -------
    Contours

    Raises
    ------
    InputError
        interval <= 0 or not finite, base not finite, a TIN without z, a bad ``keep``, or more
        than :data:`MAX_LEVELS` levels.

    Examples
    --------
    >>> import numpy as np, tinbuild
    >>> from tinbuild.contours import contour_lines
    >>> tin = tinbuild.triangulate([[0, 0, 0], [2, 0, 0], [2, 2, 2], [0, 2, 2]])
    >>> c = contour_lines(tin, 1.0)
    >>> c.elev.tolist(), c.closed.tolist()
    ([1.0, 2.0], [False, False])
    >>> c.coords(0).tolist()  # higher ground on the left; a vertex on the diagonal too
    [[0.0, 1.0, 1.0], [1.0, 1.0, 1.0], [2.0, 1.0, 1.0]]
    >>> c.coords(1).tolist()  # the top edge is exactly at 2, with lower ground below it
    [[0.0, 2.0, 2.0], [2.0, 2.0, 2.0]]
    """
    from tinbuild.kernels import contours as kc

    has_z = getattr(tin, "has_z", None)
    points = np.asarray(tin.points, dtype=np.float64)
    if has_z is None:
        has_z = not np.isnan(points[:, 2]).all()
    if not has_z:
        raise InputError("the TIN has no z: contours need elevations (give --z)")
    z = np.ascontiguousarray(points[:, 2])
    xy = np.ascontiguousarray(points[:, :2])
    neighbors, keep = _kept_neighbors(tin, keep)
    triangles = np.ascontiguousarray(tin.triangles, dtype=np.int32)
    used = triangles if keep is None else triangles[keep]
    if len(used) == 0:
        zmin = zmax = 0.0
    else:
        zt = z[used]
        zmin, zmax = float(zt.min()), float(zt.max())
    levels = contour_levels(zmin, zmax, interval, base) if len(used) else np.empty(0)
    kept = np.ones(len(triangles), dtype=bool) if keep is None else keep
    start, bucket = kc.level_buckets(z, triangles, kept, levels)
    status, vxy, vnode, lstart, llevel, lclosed, n_cancel, n_loop = kc.trace_contours(
        xy,
        z,
        triangles,
        np.ascontiguousarray(tin.triangle_table, dtype=np.int32),
        np.ascontiguousarray(tin.edge_table, dtype=np.int32),
        np.ascontiguousarray(neighbors),
        levels,
        start,
        bucket,
    )
    if status != kc.OK:
        raise VerificationError(
            f"contour tracing found the TIN's tables inconsistent (status {status})"
        )
    return Contours(
        levels=levels,
        elev=levels[llevel] if len(llevel) else np.empty(0),
        closed=np.asarray(lclosed, dtype=bool),
        starts=np.asarray(lstart, dtype=np.int64),
        xy=np.asarray(vxy),
        nodes=np.asarray(vnode),
        n_points=len(points),
        cancelled=int(n_cancel),
        loops=int(n_loop),
    )
