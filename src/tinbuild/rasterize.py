"""Python side of the DEM: the TIN sampled at cell centres, window by window.

Every cell whose centre lies in a kept triangle gets that triangle's plane at the centre
(linear interpolation); every other cell -- outside the convex hull, or in a triangle removed by
trimming (``keep[t] == False``) -- gets ``nodata``. Centres exactly on edges and vertices are
claimed by exactly one triangle (the tie rule of :mod:`tinbuild.kernels.raster`).

Memory: the per-triangle tables cost O(T) (about 21 bytes per kept triangle: the cell box 16,
the canonical rotation 1 and the triangle-to-window index about 4; a trimmed TIN adds the kept
triangles' ids, 4; the gradients are computed where they are used); a window of ``h x w``
cells costs ``h * w * (itemsize + 4)`` bytes (values and the owning triangle id). The whole
grid is never held unless a single window of that size is asked for.
"""

from __future__ import annotations

import numpy as np

from tinbuild.errors import InputError, VerificationError, opt
from tinbuild.grid import DEFAULT_MAX_CELLS, GridSpec, GridWindow, _window_shape

__all__ = ["Rasterizer", "iter_windows", "rasterize", "tin_arrays", "tin_neighbors"]

_DTYPES = {"float32": np.float32, "float64": np.float64}


def iter_windows(grid: GridSpec, max_cells: int = DEFAULT_MAX_CELLS, align=(256, 256)):
    """Block iteration over ``grid``: windows of at most ``max_cells`` cells (bounded memory).

    See :func:`tinbuild.grid.iter_windows`.
    """
    from tinbuild.grid import iter_windows as _iter

    return _iter(grid, max_cells, align)


def _neighbors_from_triangles(triangles: np.ndarray) -> np.ndarray:
    """(T, 3) int32: the triangle across side k (vertex k -> k+1) of each triangle, -1 if none."""
    T = triangles.shape[0]
    a = triangles.astype(np.int64)
    u = a.reshape(-1)
    v = np.roll(a, -1, axis=1).reshape(-1)
    lo = np.minimum(u, v)
    hi = np.maximum(u, v)
    n = int(a.max()) + 1 if T else 1
    key = lo * n + hi
    order = np.argsort(key, kind="stable")
    ks = key[order]
    nb = np.full(3 * T, -1, dtype=np.int64)
    same = np.flatnonzero(ks[1:] == ks[:-1])
    if same.size:
        triple = (same[1:] - same[:-1]) == 1
        if triple.any():
            raise InputError("an edge is shared by more than two triangles: not a triangulation")
        i = order[same]
        j = order[same + 1]
        nb[i] = j // 3
        nb[j] = i // 3
    return nb.reshape(T, 3).astype(np.int32)


def tin_arrays(tin):
    """``(points (n, 3) float64, triangles (T, 3) int32)`` of a Tin.

    Accepts the :class:`tinbuild.Tin` or any object with ``points`` and ``triangles``.
    """
    try:
        points = np.ascontiguousarray(tin.points, dtype=np.float64)
        triangles = np.ascontiguousarray(tin.triangles, dtype=np.int32)
    except AttributeError:
        raise InputError("rasterize needs a Tin (points and triangles)") from None
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"Tin points must be (n, 3), got {points.shape}")
    if triangles.ndim != 2 or triangles.shape[1] != 3:
        raise InputError(f"Tin triangles must be (T, 3), got {triangles.shape}")
    if triangles.size and (triangles.min() < 0 or triangles.max() >= points.shape[0]):
        raise InputError("Tin triangles refer to points that do not exist")
    return points, triangles


def tin_neighbors(tin, triangles) -> np.ndarray:
    """(T, 3) int32: the triangle across side k (vertex k -> k + 1), -1 on the hull.

    The Tin's ``neighbors`` when it has them (same convention), else computed from the
    triangles.
    """
    nbrs = getattr(tin, "neighbors", None)
    if nbrs is None:
        nbrs = _neighbors_from_triangles(triangles)
    nbrs = np.ascontiguousarray(nbrs, dtype=np.int32)
    if nbrs.shape != triangles.shape:
        raise InputError(f"Tin neighbors must be {triangles.shape}, got {nbrs.shape}")
    return nbrs


def _hull_sides(tin, triangles):
    """Boundary edges ``[triangle, side]`` of an untrimmed Tin from its hull and edge tables.

    Saves deriving all neighbours when only the hull is needed. None when the Tin has no such
    tables or they do not match the triangles (the caller then uses the neighbours).
    """
    sides = getattr(tin, "hull_sides", None)  # a Tin's own (no edge table needed)
    if sides is not None:
        return np.ascontiguousarray(sides, dtype=np.int64)
    hull = getattr(tin, "hull_table", None)
    edge_table = getattr(tin, "edge_table", None)
    if hull is None or edge_table is None:
        return None
    hull = np.asarray(hull, dtype=np.int64)
    edge_table = np.asarray(edge_table, dtype=np.int64)
    if hull.ndim != 2 or hull.shape[1] != 3 or edge_table.ndim != 2 or edge_table.shape[1] != 4:
        return None
    if hull.size == 0 or hull[:, 0].max() >= len(edge_table) or hull[:, 0].min() < 0:
        return None
    lr = edge_table[hull[:, 0], 2:4]
    t = np.where(lr[:, 0] >= 0, lr[:, 0], lr[:, 1])
    if (t < 0).any() or (t >= len(triangles)).any() or ((lr >= 0).sum(axis=1) != 1).any():
        return None
    tri = triangles[t].astype(np.int64)
    nxt = np.roll(tri, -1, axis=1)
    match = (tri == hull[:, 1:2]) & (nxt == hull[:, 2:3])
    if not (match.sum(axis=1) == 1).all():
        return None
    return np.ascontiguousarray(np.column_stack([t, match.argmax(axis=1)]), dtype=np.int64)


def sort_edges(points, triangles, edges) -> np.ndarray:
    """Boundary edges ``[triangle, side]`` (B, 2) int64 in the (x, y) order of their end points
    (each edge's two ends taken in (x, y) order, then sorted by the first end, then the second).

    The order does not depend on the triangles' numbering: pass 2 of the kernel gives a centre
    that lies on two boundary edges (a hull vertex) to the first of them, so the same triangles
    give the same cells in every TIN that holds them (a tile and the whole collection).
    """
    edges = np.ascontiguousarray(edges, dtype=np.int64).reshape(-1, 2)
    if len(edges) < 2:
        return edges
    t, side = edges[:, 0], edges[:, 1]
    iu = triangles[t, side].astype(np.int64)
    iv = triangles[t, (side + 1) % 3].astype(np.int64)
    ux, uy, vx, vy = points[iu, 0], points[iu, 1], points[iv, 0], points[iv, 1]
    swap = (vx < ux) | ((vx == ux) & (vy < uy))
    first_x, first_y = np.where(swap, vx, ux), np.where(swap, vy, uy)
    second_x, second_y = np.where(swap, ux, vx), np.where(swap, uy, vy)
    order = np.lexsort((second_y, second_x, first_y, first_x))
    return np.ascontiguousarray(edges[order])


def _check_dtype(dtype):
    name = np.dtype(dtype).name if not isinstance(dtype, str) else dtype.lower()
    if name not in _DTYPES:
        raise InputError(f"DEM dtype must be float32 or float64, got {dtype!r}")
    return _DTYPES[name]


def _check_nodata(nodata, dtype):
    try:
        value = float(nodata)
    except (TypeError, ValueError):
        raise InputError(f"nodata must be a number or nan, got {nodata!r}") from None
    if np.isinf(value):
        raise InputError("nodata cannot be infinite")
    if not np.isnan(value):
        finfo = np.finfo(dtype)
        if abs(value) > float(finfo.max) or float(np.asarray(value, dtype=dtype)) != value:
            raise InputError(f"nodata {value!r} is not representable in {np.dtype(dtype).name}")
    return value


class Rasterizer:
    """Prepared rasterisation of one (tin, keep) onto one grid.

    Construction costs O(T): kept triangles, their gradients and cell boxes, the boundary edges
    of the kept region, and -- with ``window_shape`` -- the triangle-to-window index of the
    regular windows of that shape (:func:`tinbuild.grid.iter_windows`). :meth:`render` then
    computes any window.
    """

    def __init__(self, tin, grid: GridSpec, *, keep=None, window_shape=None, nbands=None):
        from tinbuild.kernels import raster as K

        self._K = K
        if not isinstance(grid, GridSpec):
            raise InputError(f"grid must be a GridSpec, got {type(grid).__name__}")
        points, triangles = tin_arrays(tin)
        T = triangles.shape[0]
        if keep is None:
            keep_arr = np.ones(T, dtype=np.bool_)
        else:
            keep_arr = np.asarray(keep)
            if keep_arr.shape != (T,) or keep_arr.dtype != np.bool_:
                raise InputError(
                    f"keep must be a ({T},) boolean mask, got {keep_arr.dtype} {keep_arr.shape}"
                )
        if getattr(tin, "has_z", True) is False:
            raise InputError("the points have no z values: a DEM needs elevations")
        # the kept triangles' ids (T fits int32: the Tin's tables); None when all are kept
        tri_ids = None if keep_arr.all() else np.flatnonzero(keep_arr).astype(np.int32)
        t = grid.transform
        self.grid = grid
        self.points, self.triangles = points, triangles
        self.a, self.xoff, self.e, self.yoff = float(t.a), float(t.c), float(t.e), float(t.f)
        H, W = grid.height, grid.width
        self.tri_ids = tri_ids
        self.tri_ranges, flags, self.rot = K.prepare_triangles(
            points, triangles, tri_ids, self.a, self.xoff, self.e, self.yoff, H, W
        )
        nonfinite = np.flatnonzero(flags == 2)
        if nonfinite.size:
            raise InputError(
                f"{nonfinite.size} triangles have a vertex with NaN or infinite coordinates or z "
                f"(first: triangle {self._tri_id(nonfinite[0])}); a DEM needs finite elevations"
            )
        overflow = np.flatnonzero(flags == 3)
        if overflow.size:  # their cells stayed nodata, silently
            raise InputError(
                f"{overflow.size} triangles have z differences beyond the float64 range (first: "
                f"triangle {self._tri_id(overflow[0])}); the DEM cannot interpolate them"
            )
        not_ccw = int(np.count_nonzero(flags == 1))
        del flags
        if not_ccw:
            raise VerificationError(
                f"{not_ccw} triangles are not strictly counter-clockwise (zero area or CW); "
                "the TIN is invalid"
            )
        edges = _hull_sides(tin, triangles) if keep is None else None
        if edges is None:
            edges = K.boundary_edges(triangles, tin_neighbors(tin, triangles), keep_arr)
        self.edges = sort_edges(points, triangles, edges)
        self.edge_ranges = K.edge_cell_ranges(
            points, triangles, self.edges, self.a, self.xoff, self.e, self.yoff, H, W
        )
        if nbands is None:
            from tinbuild._jit import threads

            nbands = 4 * threads()
        self.nbands = int(nbands)
        self.window_shape = None
        if window_shape is not None:
            self.index_windows(window_shape)

    def _tri_id(self, j) -> int:
        """The triangle id of kept triangle j (of the prepared tables)."""
        return int(j) if self.tri_ids is None else int(self.tri_ids[j])

    def kept_triangles(self) -> np.ndarray:
        """(k, 3) int32: the kept triangles' vertices, in the order of the prepared tables
        (the Tin's own array, not a copy, when every triangle is kept)."""
        return self.triangles if self.tri_ids is None else self.triangles[self.tri_ids]

    def index_windows(self, window_shape):
        """Build the triangle-to-window index of the regular ``(h, w)`` windows (O(T))."""
        K = self._K
        H, W = self.grid.height, self.grid.width
        wh, ww = (int(v) for v in window_shape)
        nr = -(-H // wh)
        nc = -(-W // ww)
        self._nwin_c = nc
        if nr * nc == 1:
            # one window: every item is in it (the kernel skips the empty ones itself)
            k, b = len(self.tri_ranges), len(self.edge_ranges)
            self._tri_csr = (np.array([0, k]), np.arange(k, dtype=np.int32))
            self._edge_csr = (np.array([0, b]), np.arange(b, dtype=np.int32))
        else:
            self._tri_csr = K.bin_by_window(self.tri_ranges, wh, ww, nr, nc)
            self._edge_csr = K.bin_by_window(self.edge_ranges, wh, ww, nr, nc)
        self.window_shape = (wh, ww)

    @staticmethod
    def _select(ranges, window):
        r0, r1 = window.row_off, window.row_off + window.height - 1
        c0, c1 = window.col_off, window.col_off + window.width - 1
        m = (
            (ranges[:, 0] <= r1)
            & (ranges[:, 1] >= r0)
            & (ranges[:, 2] <= c1)
            & (ranges[:, 3] >= c0)
            & (ranges[:, 0] <= ranges[:, 1])
            & (ranges[:, 2] <= ranges[:, 3])
        )
        return np.flatnonzero(m).astype(np.int32)

    def _lists(self, window):
        if self.window_shape is not None:
            wh, ww = self.window_shape
            if window.row_off % wh == 0 and window.col_off % ww == 0:
                wr, wc = window.row_off // wh, window.col_off // ww
                full_h = min(wh, self.grid.height - window.row_off)
                full_w = min(ww, self.grid.width - window.col_off)
                if window.height == full_h and window.width == full_w:
                    w = wr * self._nwin_c + wc
                    off, items = self._tri_csr
                    eoff, eitems = self._edge_csr
                    return items[off[w] : off[w + 1]], eitems[eoff[w] : eoff[w + 1]]
        return self._select(self.tri_ranges, window), self._select(self.edge_ranges, window)

    def render(self, window=None, *, nodata=-9999.0, dtype="float32"):
        """Compute one window: ``(values (h, w), owner (h, w) int32, status dict)``.

        ``owner`` holds the id of the triangle that claimed each centre, -1 for nodata.
        """
        out_dtype = _check_dtype(dtype)
        nodata = _check_nodata(nodata, out_dtype)
        win = _as_window(window, self.grid)
        values = np.full((win.height, win.width), nodata, dtype=out_dtype)
        owner = np.full((win.height, win.width), -1, dtype=np.int32)
        tris, edges = self._lists(win)
        st = self._K.rasterize_window(
            self.points,
            self.triangles,
            self.rot,
            self.tri_ids,
            self.tri_ranges,
            tris,
            self.edges,
            self.edge_ranges,
            edges,
            self.a,
            self.xoff,
            self.e,
            self.yoff,
            win.row_off,
            win.col_off,
            self.nbands,
            values,
            owner,
        )
        K = self._K
        status = {
            "double_claims": int(st[K.STATUS_DOUBLE_CLAIMS]),
            "cells_in_triangles": int(st[K.STATUS_PASS1_CELLS]),
            "cells_on_boundary": int(st[K.STATUS_PASS2_CELLS]),
        }
        if status["double_claims"]:
            raise VerificationError(
                f"{status['double_claims']} cell centres lie in two triangles: the TIN has "
                "overlapping triangles"
            )
        return values, owner, status


def _as_window(window, grid: GridSpec) -> GridWindow:
    if window is None:
        return GridWindow(0, 0, grid.height, grid.width)
    if isinstance(window, tuple) and len(window) == 4:
        window = GridWindow(*(int(v) for v in window))
    try:
        w = GridWindow(
            int(window.row_off), int(window.col_off), int(window.height), int(window.width)
        )
    except (AttributeError, TypeError, ValueError):
        raise InputError(
            "window must be a GridWindow, a rasterio Window or (row_off, col_off, height, width)"
        ) from None
    if (
        w.row_off < 0
        or w.col_off < 0
        or w.height < 1
        or w.width < 1
        or w.row_off + w.height > grid.height
        or w.col_off + w.width > grid.width
    ):
        raise InputError(f"window {w} is not inside the {grid.height} x {grid.width} grid")
    return w


def rasterize(
    tin,
    grid: GridSpec,
    *,
    keep=None,
    nodata=-9999.0,
    dtype="float32",
    window=None,
    return_owner: bool = False,
):
    """Sample the TIN at the cell centres of ``grid`` (or of one ``window`` of it).

    Parameters
    ----------
    tin
        A :class:`tinbuild.Tin` (``points`` (n, 3), ``triangles`` (T, 3) CCW, ``neighbors``).
    grid
        The output grid (:class:`tinbuild.grid.GridSpec`).
    keep
        (T,) bool: the triangles that exist after trimming; cells in the others are nodata.
    nodata
        Value of cells outside the kept TIN (a number or ``nan``).
    dtype
        ``"float32"`` (default) or ``"float64"``. Values are computed in float64.
    window
        ``(row_off, col_off, height, width)``, a :class:`~tinbuild.grid.GridWindow` or a
        rasterio ``Window``; default the whole grid (then the whole grid is in memory: use
        :func:`tinbuild.io.write.raster_out.write_dem` for large grids).
    return_owner
        Also return the (h, w) int32 array of the triangle that claimed each cell (-1: nodata).

    Returns
    -------
    numpy.ndarray
        (h, w) values, row 0 at the top (north).
    """
    win = _as_window(window, grid)
    r = Rasterizer(tin, grid, keep=keep)
    values, owner, _ = r.render(win, nodata=nodata, dtype=dtype)
    if return_owner:
        return values, owner
    return values


def window_shape_for(grid: GridSpec, max_cells=DEFAULT_MAX_CELLS, align=(256, 256)):
    """``(h, w)`` of the regular windows :func:`iter_windows` yields for these settings."""
    return _window_shape(grid, max_cells, align)


def _check_range(r: Rasterizer, dtype) -> None:
    """Elevations that a float32 DEM cannot hold are an error, not cells of inf."""
    if np.dtype(dtype) != np.float32:
        return
    limit = float(np.finfo(np.float32).max)
    with np.errstate(invalid="ignore"):
        if not np.nanmax(np.abs(r.points[:, 2]), initial=0.0) > limit:
            return  # no point is that high: no vertex of a kept triangle is (no temporaries)
    triangles = r.kept_triangles()
    z = np.asarray(r.points[:, 2])[np.unique(triangles)] if len(triangles) else np.empty(0)
    z = z[np.isfinite(z)]
    if z.size and float(np.abs(z).max()) > limit:
        raise InputError(
            f"elevations up to {float(np.abs(z).max()):.6g} in absolute value do not fit a float32 "
            f"DEM (largest {limit:.6g}); write it with {opt('dtype')} float64",
            param="dtype",
        )


class DemSource:
    """The values of a DEM and of its derived rasters, window by window, for the writers.

    It owns the :class:`Rasterizer` of one (tin, keep) on one grid and, for each derived raster
    (``derived``: slope, aspect, hillshade), the (T + 1,) table of per-triangle values whose
    last entry is the nodata value, so that ``table[owner]`` is the derived window with exactly
    the DEM's data cells (owner -1 wraps to it). A writer asks for :meth:`windows` of the shape
    its file's blocks want; it never computes values itself.

    With ``window`` (a window of ``grid``: a tile's core, :func:`tinbuild.grid.core_window`)
    :attr:`grid` is that window's grid, and its cells are computed from the whole grid's cell
    centres: bit-identical to the same cells of the whole grid's DEM.

    ``bands``: one ``(name, dtype, nodata)`` per raster, the DEM first (name None).
    ``value``: the name of the value the TIN's z holds (``--value``), for the files' metadata.
    ``info``: what the preparation did (seconds, derived options), merged into the writer's.
    """

    def __init__(
        self,
        tin,
        grid: GridSpec,
        *,
        keep=None,
        nodata=-9999.0,
        dtype="float32",
        derived=(),
        derived_options=None,
        window=None,
        value=None,
        base=None,
    ):
        import time

        if not isinstance(grid, GridSpec):
            raise InputError(f"grid must be a GridSpec, got {type(grid).__name__}")
        # a window of the grid (a tile's core): its cells, computed on the whole grid's centres
        self.window = None if window is None else _as_window(window, grid)
        self.grid = grid if window is None else grid.window_grid(self.window)
        self.dtype = _check_dtype(dtype)
        self.nodata = _check_nodata(nodata, self.dtype)
        self.names = ()
        if derived:
            from tinbuild.derived import DerivedOptions, parse_names

            self.names = parse_names(derived)
            if derived_options is None:
                derived_options = DerivedOptions()
        if "dz" in self.names and base is None:
            raise InputError("the dz raster is the DEM minus a base: give base (a level or a "
                             "tinbuild.volume.Base)")  # fmt: skip
        if base is not None and not hasattr(base, "sample"):
            from tinbuild.volume import Base

            base = Base(level=float(base))
        self.base = base
        t0 = time.perf_counter()
        self.rasterizer = Rasterizer(tin, grid, keep=keep)
        _check_range(self.rasterizer, self.dtype)
        self.info = {"seconds": {"prepare": time.perf_counter() - t0}}
        self.bands = [(None, np.dtype(self.dtype), self.nodata)]
        self.tables = []
        if self.names:
            t1 = time.perf_counter()
            self._derived_tables(derived_options)
            self.info["derived_options"] = derived_options.as_dict()
            self.info["seconds"]["derived_prepare"] = time.perf_counter() - t1
        self.range = None
        self.value = value  # the --value the TIN's z holds (named in the files' metadata)

    def _derived_tables(self, options) -> None:
        from tinbuild.attributes import facet_normals
        from tinbuild.derived import HILLSHADE_NODATA, derived_dtype, facet_values, float_nodata

        r = self.rasterizer
        kept = r.kept_triangles()
        T = r.triangles.shape[0]
        where = slice(0, T) if r.tri_ids is None else r.tri_ids
        fnodata = float_nodata(self.nodata)
        normals = facet_normals(r.points, kept)  # shared by the derived rasters
        for name in self.names:
            if name == "dz":  # per cell, not per triangle: windows() computes it
                self.bands.append((name, np.dtype(self.dtype), self.nodata))
                self.tables.append(None)
                continue
            dt = derived_dtype(name)
            nd = HILLSHADE_NODATA if name == "hillshade" else fnodata
            # index T (owner -1 wraps to the last entry) is nodata; trimmed triangles too
            table = np.full(T + 1, nd, dtype=dt)
            table[where] = facet_values(r.points, kept, name, options, nd, normals=normals)
            self.bands.append((name, np.dtype(dt), nd))
            self.tables.append(table)

    def windows(self, block_shape, max_cells: int = DEFAULT_MAX_CELLS, want_range: bool = False):
        """Yield ``(window, [dem values, derived values...], cells with data, seconds)``
        over the grid, in windows of at most ``max_cells`` cells aligned to ``block_shape``.

        With ``want_range`` the data range of every raster is in :attr:`range` at the end:
        one ``(min, max)`` per band (``(inf, -inf)`` when it has no data cell).
        """
        import time

        grid, r = self.grid, self.rasterizer
        shape = _window_shape(grid, max_cells, block_shape)
        r0, c0 = (0, 0) if self.window is None else (self.window.row_off, self.window.col_off)
        if r.window_shape != shape and self.window is None:
            t0 = time.perf_counter()
            r.index_windows(shape)
            self.info["seconds"]["prepare"] += time.perf_counter() - t0
        self.window_shape = shape
        lo = [np.inf] * len(self.bands)
        hi = [-np.inf] * len(self.bands)
        H, W = grid.height, grid.width
        for row in range(0, H, shape[0]):
            for col in range(0, W, shape[1]):
                t0 = time.perf_counter()
                win = GridWindow(row, col, min(shape[0], H - row), min(shape[1], W - col))
                of_grid = GridWindow(r0 + row, c0 + col, win.height, win.width)
                dz = "dz" in self.names
                values, owner, st = r.render(of_grid, nodata=self.nodata,
                                             dtype=np.float64 if dz else self.dtype)  # fmt: skip
                exact, values = values, values.astype(self.dtype, copy=False)
                arrays = [values] + [self._dz(exact, owner, of_grid) if table is None
                                     else table[owner] for table in self.tables]  # fmt: skip
                if want_range:
                    mask = owner >= 0
                    if mask.any():
                        for k, arr in enumerate(arrays):
                            data = arr[mask]
                            if self.tables and k and self.tables[k - 1] is None:  # dz
                                data = data[(data != self.nodata) & ~np.isnan(data)]
                                if not data.size:
                                    continue
                            lo[k] = min(lo[k], float(data.min()))
                            hi[k] = max(hi[k], float(data.max()))
                cells = st["cells_in_triangles"] + st["cells_on_boundary"]
                yield win, arrays, cells, time.perf_counter() - t0
        if want_range:
            self.range = list(zip(lo, hi, strict=True))

    def _dz(self, values, owner, window):
        """The DEM (float64, before its cast) minus the base at the window's cell centres;
        nodata where the DEM has none or the base has no value there."""
        g = self.rasterizer.grid
        t = g.transform
        cols = window.col_off + np.arange(window.width) + 0.5
        rows = window.row_off + np.arange(window.height) + 0.5
        x = t.c + t.a * cols
        y = t.f + t.e * rows
        base = self.base.sample(*np.meshgrid(x, y))
        out = np.full(values.shape, self.nodata, dtype=self.dtype)
        ok = (owner >= 0) & np.isfinite(base)
        out[ok] = values[ok] - base[ok]
        return out
