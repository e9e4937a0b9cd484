"""Output-grid arithmetic for the DEM: resolution, bounds, ``--tap`` and ``--like``.

The formulas are those of rasterio's ``rio rasterize`` and of
:func:`rasterio.warp.aligned_target` (``rio warp --target-aligned-pixels``), so a tinbuild DEM
lines up with what the rio tools would make from the same options:

- ``--res`` one value (square cells) or two (x, y); ``--bounds left bottom right top``
  (default: the extent of the points).
- ``width = max(ceil((right - left) / xres), 1)``, ``height = max(ceil((top - bottom) / yres), 1)``
  and ``transform = Affine(xres, 0, left, 0, -yres, top)``: the grid starts at the top-left
  corner and the right / bottom edges move out to a whole number of cells.
- ``tap``: left and bottom go down, right and top go up, to multiples of the resolution
  (``aligned_target``), so that tiles of separate runs line up.
- ``like``: the transform, size and CRS of another raster (or of a :class:`GridSpec`).

Pixel-is-area: cell (row, col) covers ``transform * (col, row)`` to
``transform * (col + 1, row + 1)`` and the DEM value is the TIN's height at the cell **centre**,
``transform * (col + 0.5, row + 0.5)``. :func:`cell_centers` gives those coordinates as the very
floats that the rasteriser uses.

This module imports no GDAL binding: reading a ``like`` raster goes through
:mod:`tinbuild.io.write.raster_out`.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from affine import Affine

from tinbuild.errors import CRSError, InputError, ParameterError, opt

__all__ = [
    "DEFAULT_MAX_CELLS",
    "GridSpec",
    "GridWindow",
    "cell_centers",
    "core_window",
    "default_resolution",
    "iter_windows",
]

MAX_DIMENSION = 2**31 - 1  # GDAL's raster size limit per axis

DEFAULT_MAX_CELLS = 2**22
"""Default window size for DEM output: at most 4,194,304 cells (about 4.2 million) at a time."""


@dataclass(frozen=True)
class GridWindow:
    """A block of cells: rows ``row_off .. row_off + height - 1``, same for columns.

    Has the attribute names of :class:`rasterio.windows.Window`, which is accepted wherever a
    :class:`GridWindow` is.
    """

    row_off: int
    col_off: int
    height: int
    width: int

    def toslices(self) -> tuple[slice, slice]:
        return (
            slice(self.row_off, self.row_off + self.height),
            slice(self.col_off, self.col_off + self.width),
        )


@dataclass(frozen=True)
class GridSpec:
    """A north-up output grid: pixel-is-area, values sampled at the cell centres.

    Cell (row, col) has its centre at ``transform * (col + 0.5, row + 0.5)``. ``crs`` is any
    object rasterio's ``CRS.from_user_input`` accepts (or None).
    """

    transform: Affine
    width: int
    height: int
    crs: object | None = None

    def __post_init__(self):
        t = self.transform
        if not isinstance(t, Affine):
            raise InputError(f"grid transform must be an affine.Affine, got {type(t).__name__}")
        if t.b != 0.0 or t.d != 0.0:
            raise InputError(f"rotated or sheared grids are not supported (transform {tuple(t)})")
        if not (t.a > 0.0 and t.e < 0.0 and math.isfinite(t.a) and math.isfinite(t.e)):
            raise InputError(
                f"only north-up grids are supported (pixel width {t.a} > 0 and "
                f"height {t.e} < 0 needed)"
            )
        if not (math.isfinite(t.c) and math.isfinite(t.f)):
            raise InputError(f"grid origin must be finite, got ({t.c}, {t.f})")
        for name in ("width", "height"):
            v = getattr(self, name)
            if int(v) != v or not 1 <= v <= MAX_DIMENSION:
                raise InputError(f"grid {name} must be an integer in 1..{MAX_DIMENSION}, got {v}")

    @property
    def res(self) -> tuple[float, float]:
        """Cell size (x, y), both positive."""
        return (self.transform.a, -self.transform.e)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(left, bottom, right, top)`` of the outer cell edges."""
        t = self.transform
        return (t.c, t.f + self.height * t.e, t.c + self.width * t.a, t.f)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    @property
    def n_cells(self) -> int:
        return self.width * self.height

    @classmethod
    def from_options(
        cls,
        *,
        points_xy=None,
        res=None,
        bounds=None,
        tap: bool = False,
        like=None,
        crs=None,
        triangles=None,
    ) -> GridSpec:
        """The grid of the ``--res/--bounds/--tap/--like`` options, as ``rio`` computes it.

        Parameters
        ----------
        points_xy
            (n, 2+) array of the point coordinates: the default bounds (their extent) and, with
            ``triangles``, the default resolution (:func:`default_resolution`).
        res
            One number (square cells) or two (x, y), positive. Default: from point spacing.
        bounds
            ``(left, bottom, right, top)`` with left < right and bottom < top. Default: the
            extent of ``points_xy``.
        tap
            Snap the bounds outwards to multiples of the resolution (rio's
            ``--target-aligned-pixels`` / :func:`rasterio.warp.aligned_target`).
        like
            A raster path or a :class:`GridSpec`: copy its transform, size and CRS. Excludes
            ``res``, ``bounds`` and ``tap``.
        crs
            The CRS of the points; written to the output. With ``like``, a CRS that differs from
            the raster's is a :class:`CRSError`.
        triangles
            (T, 3) triangles of the TIN, for the default resolution (without them the hull area
            is estimated from the points' bounding box).

        Raises
        ------
        InputError
            Bad ``res``, ``bounds`` or ``like`` values, or a grid too large for GDAL.
        """
        if like is not None:
            check_like(like, res, bounds, tap)
            return _grid_like(like, crs)

        if bounds is None:
            if points_xy is None:
                raise InputError(f"no {opt('bounds')} and no points to take the extent from")
            pts = np.asarray(points_xy, dtype=np.float64)
            if pts.ndim != 2 or pts.shape[0] == 0 or pts.shape[1] < 2:
                raise InputError("points_xy must be an (n, 2) array with n >= 1")
            xy = pts[:, :2]
            if not np.isfinite(xy).all():
                raise InputError("point coordinates contain NaN or infinity")
            left, bottom = (float(v) for v in xy.min(axis=0))
            right, top = (float(v) for v in xy.max(axis=0))
            if left == right or bottom == top:
                raise InputError(
                    f"the points have zero extent in {'x' if left == right else 'y'}; "
                    f"give {opt('bounds')}"
                )
        else:
            left, bottom, right, top = _parse_bounds(bounds)

        if res is None:
            if points_xy is None:
                raise InputError(
                    f"no {opt('res')} and no points to derive a default resolution from"
                )
            xres = yres = default_resolution(points_xy, triangles)
        else:
            xres, yres = _parse_res(res)

        width = max(int(math.ceil((right - left) / xres)), 1)
        height = max(int(math.ceil((top - bottom) / yres)), 1)
        transform = Affine(xres, 0.0, left, 0.0, -yres, top)
        if tap:
            transform, width, height = _aligned_target(transform, width, height, (xres, yres))
        for name, v in (("width", width), ("height", height)):
            if v > MAX_DIMENSION:
                raise InputError(
                    f"the grid would be {width} x {height} cells: {name} exceeds GDAL's limit "
                    f"of {MAX_DIMENSION}; use a coarser {opt('res')}"
                )
        return cls(transform=transform, width=width, height=height, crs=crs)

    def window_transform(self, window) -> Affine:
        """The transform of a window of this grid."""
        return self.transform @ Affine.translation(window.col_off, window.row_off)

    def window_grid(self, window) -> GridSpec:
        """The grid of a window of this grid (its cells, the same CRS)."""
        return GridSpec(self.window_transform(window), window.width, window.height, self.crs)


def _first(cond, estimate: float, n: int) -> int:
    """The first i in [0, n] with ``cond(i)`` (cond false, then true: monotone), n if none;
    ``estimate`` is a guess that the walks correct."""
    i = int(min(max(estimate, 0.0), float(n))) if math.isfinite(estimate) else 0
    while i > 0 and cond(i - 1):
        i -= 1
    while i < n and not cond(i):
        i += 1
    return i


def core_window(grid: GridSpec, core, bounds=None) -> GridWindow | None:
    """The cells of ``grid`` whose centres lie in the half-open box ``core`` =
    (xmin, ymin, xmax, ymax): ``xmin <= x < xmax`` and ``ymin <= y < ymax``, tested on the very
    floats the rasteriser uses (:func:`cell_centers`); None when no centre does.

    Half-open, so that the cores of a tiling give every cell to exactly one tile. With
    ``bounds`` (left, bottom, right, top) the centres must lie in them too (half-open the same
    way): a grid made from bounds may have one column or row beyond them after rounding.
    """
    x0, y0, x1, y1 = (float(v) for v in core)
    if bounds is not None:
        x0, y0 = max(x0, bounds[0]), max(y0, bounds[1])
        x1, y1 = min(x1, bounds[2]), min(y1, bounds[3])
    t = grid.transform
    a, xoff, e, yoff = t.a, t.c, t.e, t.f

    def cols_from(v):
        return _first(lambda c: a * (c + 0.5) + xoff >= v, (v - xoff) / a - 0.5, grid.width)

    def rows_below(v):
        return _first(lambda r: e * (r + 0.5) + yoff < v, (v - yoff) / e - 0.5, grid.height)

    c0, c1 = cols_from(x0), cols_from(x1)
    r0, r1 = rows_below(y1), rows_below(y0)
    if c1 <= c0 or r1 <= r0:
        return None
    return GridWindow(r0, c0, r1 - r0, c1 - c0)


def _float_list(value, what: str) -> list[float]:
    if isinstance(value, str):
        parts = value.replace(",", " ").split()
    elif isinstance(value, (int, float, np.number)):
        parts = [value]
    else:
        try:
            parts = list(value)
        except TypeError:
            raise InputError(f"{what}: expected numbers, got {value!r}") from None
    out = []
    for p in parts:
        try:
            out.append(float(p))
        except (TypeError, ValueError):
            raise InputError(f"{what}: {p!r} is not a number") from None
    return out


def _parse_res(res) -> tuple[float, float]:
    vals = _float_list(res, opt("res"))
    if len(vals) not in (1, 2):
        raise InputError(f"{opt('res')} takes one value or two (x y), got {len(vals)}: {res!r}")
    for v in vals:
        if not (math.isfinite(v) and v > 0.0):
            raise InputError(f"{opt('res')} must be positive and finite, got {v}")
    return (vals[0], vals[-1])


def _parse_bounds(bounds) -> tuple[float, float, float, float]:
    vals = _float_list(bounds, opt("bounds"))
    if len(vals) != 4:
        raise InputError(
            f"{opt('bounds')} takes four values (left bottom right top), got {len(vals)}"
        )
    if not all(math.isfinite(v) for v in vals):
        raise InputError(f"{opt('bounds')} must be finite, got {vals}")
    left, bottom, right, top = vals
    if not left < right:
        raise InputError(f"{opt('bounds')}: left ({left}) must be less than right ({right})")
    if not bottom < top:
        raise InputError(f"{opt('bounds')}: bottom ({bottom}) must be less than top ({top})")
    return left, bottom, right, top


def _aligned_target(transform: Affine, width: int, height: int, res):
    """rasterio.warp.aligned_target, restated (same arithmetic, same order of operations)."""
    xmin = transform.xoff
    ymin = transform.yoff + height * transform.e
    xmax = transform.xoff + width * transform.a
    ymax = transform.yoff
    xmin = math.floor(xmin / res[0]) * res[0]
    xmax = math.ceil(xmax / res[0]) * res[0]
    ymin = math.floor(ymin / res[1]) * res[1]
    ymax = math.ceil(ymax / res[1]) * res[1]
    dst_transform = Affine(res[0], 0, xmin, 0, -res[1], ymax)
    dst_width = max(int(math.ceil((xmax - xmin) / res[0])), 1)
    dst_height = max(int(math.ceil((ymax - ymin) / res[1])), 1)
    return dst_transform, dst_width, dst_height


def check_like(like, res, bounds, tap) -> None:
    """``like`` copies the whole grid: no ``res``, ``bounds`` or ``tap`` with it."""
    if like is None:
        return
    clash = [
        opt(n) for n, v in (("res", res), ("bounds", bounds), ("tap", tap or None)) if v is not None
    ]
    if clash:
        raise ParameterError(
            "like",
            f"{opt('like')} copies the whole grid; it cannot be combined with {', '.join(clash)}",
        )


def _grid_like(like, crs) -> GridSpec:
    """The grid of ``like`` (a GridSpec: :func:`tinbuild.io.write.raster_out.grid_from_raster` reads
    one from a raster), with the points' CRS checked against it."""
    from tinbuild.crs import crs_equal

    if not isinstance(like, GridSpec):
        raise InputError(
            f"{opt('like')} must be a GridSpec (grid_from_raster reads one from a raster), "
            f"got {type(like).__name__}"
        )
    grid = like
    if crs is None:
        return grid
    if grid.crs is None:
        return GridSpec(grid.transform, grid.width, grid.height, crs)
    if not crs_equal(crs, grid.crs):
        raise CRSError(
            f"the points' CRS differs from the {opt('like')} raster's CRS; "
            "reproject the points first"
        )
    return grid


def default_resolution(points_xy, triangles=None) -> float:
    """Default cell size: about one point per cell, rounded down to 1, 2 or 5 x 10^k.

    Rule: ``s = sqrt(A / n)`` with ``A`` the area covered by the TIN (the sum of the triangle
    areas, i.e. the convex-hull area; the bounding-box area when ``triangles`` is None) and
    ``n`` the number of points (every point of a TIN is a vertex): the side of a square that
    holds one point on average. The value is then rounded *down* to the nearest 1, 2 or 5 times
    a power of ten (0.37 -> 0.2, 1.3 -> 1, 7.9 -> 5) so that cells are no larger than the point
    spacing and have a round size. Lidar at 2 points per m^2 gives 0.5 m.

    ``triangles`` may also be a triangle count, in which case the bounding box is used for A.
    """
    pts = np.asarray(points_xy, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[0] < 3 or pts.shape[1] < 2:
        raise InputError("a default resolution needs at least 3 points")
    x = pts[:, 0]
    y = pts[:, 1]
    n = pts.shape[0]
    if triangles is not None and not np.isscalar(triangles):
        tri = np.asarray(triangles)
        if tri.ndim != 2 or tri.shape[1] != 3:
            raise InputError("triangles must be a (T, 3) array")
        x0 = x[tri[:, 0]]
        y0 = y[tri[:, 0]]
        area = (
            0.5
            * np.abs(
                (x[tri[:, 1]] - x0) * (y[tri[:, 2]] - y0)
                - (y[tri[:, 1]] - y0) * (x[tri[:, 2]] - x0)
            ).sum()
        )
    else:
        area = (x.max() - x.min()) * (y.max() - y.min())
    if not (math.isfinite(area) and area > 0.0):
        raise InputError(f"the points cover no area; give {opt('res')}")
    s = math.sqrt(area / n)
    k = math.floor(math.log10(s))
    for m in (5.0, 2.0, 1.0):
        cand = m * 10.0**k
        if cand <= s * (1.0 + 1e-12):
            return float(cand)
    return float(10.0 ** (k - 1) * 5.0)  # pragma: no cover  (log10 rounding guard)


def cell_centers(grid: GridSpec, window=None) -> tuple[np.ndarray, np.ndarray]:
    """Cell-centre coordinates ``(x (w,), y (h,))`` of a window, as the rasteriser computes them.

    ``x[c] = a * (col + 0.5) + xoff`` and ``y[r] = e * (row + 0.5) + yoff`` with global
    row/col, evaluated in float64 in exactly that order.
    """
    w = window or GridWindow(0, 0, grid.height, grid.width)
    t = grid.transform
    cols = np.arange(w.col_off, w.col_off + w.width, dtype=np.float64)
    rows = np.arange(w.row_off, w.row_off + w.height, dtype=np.float64)
    return t.a * (cols + 0.5) + t.c, t.e * (rows + 0.5) + t.f


def _window_shape(grid: GridSpec, max_cells: int, align: Sequence[int]) -> tuple[int, int]:
    bh, bw = (max(1, int(v)) for v in align)
    H, W = grid.height, grid.width
    if max_cells < 1:
        raise InputError(f"max_cells must be >= 1, got {max_cells}")
    if W * min(H, bh) <= max_cells:
        # full-width strips, a whole number of block rows when possible
        h = max(1, max_cells // W)
        if h >= bh:
            h = (h // bh) * bh
        return min(h, H), W
    # tiles: block-aligned widths
    h = min(H, bh)
    w = max(1, max_cells // h)
    if w >= bw:
        w = (w // bw) * bw
    return h, min(w, W)


def iter_windows(
    grid: GridSpec, max_cells: int = DEFAULT_MAX_CELLS, align: Sequence[int] = (256, 256)
) -> Iterator[GridWindow]:
    """Cover the grid with windows of at most ``max_cells`` cells, row-major.

    Windows are full-width strips when a strip of ``align[0]`` rows fits, tiles otherwise; their
    sizes are multiples of ``align`` (the output's block size) whenever ``max_cells`` allows.
    """
    h, w = _window_shape(grid, max_cells, align)
    for r in range(0, grid.height, h):
        for c in range(0, grid.width, w):
            yield GridWindow(r, c, min(h, grid.height - r), min(w, grid.width - c))
