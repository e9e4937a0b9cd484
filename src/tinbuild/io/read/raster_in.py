"""Rasters as inputs: every data cell's centre is a point (:func:`read_raster`).

Any raster GDAL opens (GeoTIFF, COG, ESRI ASCII grid, VRT, Erdas Imagine, ...) is read one band
(``band``, 1-based, default 1) window by window: a window holds about :data:`WINDOW_CELLS`
cells (whole blocks of the file's tiling), so the memory is one window plus the points. A cell
is a point when GDAL's mask says it holds data (its nodata value, a mask band or an alpha band)
and its value is finite (NaN is skipped even where the file declares no nodata); the band's
scale and offset are applied, as ``gdalinfo -stats`` and ``gdal_translate -unscale`` do. The
point of cell (row, col) is its centre, ``a * (col + 0.5) + c`` and ``e * (row + 0.5) + f`` for
a north-up transform: the very expressions the DEM writer uses for its cell centres
(:mod:`tinbuild.kernels.raster`), so a DEM read back on the same grid has a vertex at each data
cell's centre. A rotated transform gives the full affine map of the centre. The points of a
north-up raster come in scan-line order (x, then y, both ascending: column by column), the
order the engine sorts points into, so that neither the engine nor the simplification sorts
millions of cell centres again; a rotated raster's come in raster order.
"""

from __future__ import annotations

import os

import numpy as np

from tinbuild.errors import InputError, opt
from tinbuild.io.read.points import FilePoints, first_line

#: Cells read at a time (whole blocks): 4M cells, 32 MB of float64 values.
WINDOW_CELLS = 1 << 22


def _open(path: str):
    import rasterio
    from rasterio.errors import RasterioError

    try:
        return rasterio.open(path)
    except (RasterioError, OSError) as exc:
        raise InputError(f"{path}: cannot open as a raster ({first_line(exc)})") from None


def _band(ds, path: str, band) -> int:
    if band is None:
        return 1
    try:
        number = int(band)
    except (TypeError, ValueError):
        raise InputError(f"{opt('band')} {band!r} is not a band number", param="band") from None
    if number != band or not 1 <= number <= ds.count:
        raise InputError(
            f"{path}: {opt('band')} {band} does not exist: the raster has {ds.count} band(s), "
            f"numbered from 1",
            param="band",
        )
    return number


def _windows(ds, band: int, rows: tuple[int, int], cols: tuple[int, int]):
    """Row windows of whole blocks over ``rows`` x ``cols`` (half-open), about
    :data:`WINDOW_CELLS` cells each."""
    from rasterio.windows import Window

    block_h = max(1, int(ds.block_shapes[band - 1][0]))
    width = cols[1] - cols[0]
    step = max(1, WINDOW_CELLS // max(width, 1) // block_h) * block_h
    r = rows[0]
    while r < rows[1]:
        # end on a block boundary so that no block is decoded twice
        end = min(rows[1], (r // block_h) * block_h + step)
        yield Window(cols[0], r, width, end - r)
        r = end


def _span(ds, window) -> tuple[tuple[int, int], tuple[int, int]]:
    """The rows and columns (half-open) whose cells may have their centre in ``window``
    (xmin, ymin, xmax, ymax): all of them for a rotated raster (filtered after)."""
    if window is None or ds.transform.b != 0 or ds.transform.d != 0:
        return (0, ds.height), (0, ds.width)
    t = ds.transform
    x0, y0, x1, y1 = window
    cols = sorted(((x0 - t.c) / t.a - 0.5, (x1 - t.c) / t.a - 0.5))
    rows = sorted(((y0 - t.f) / t.e - 0.5, (y1 - t.f) / t.e - 0.5))
    c0, c1 = max(0, int(np.floor(cols[0])) - 1), min(ds.width, int(np.ceil(cols[1])) + 2)
    r0, r1 = max(0, int(np.floor(rows[0])) - 1), min(ds.height, int(np.ceil(rows[1])) + 2)
    return (r0, max(r0, r1)), (c0, max(c0, c1))


def _centres(t, rows: np.ndarray, cols: np.ndarray):
    """(x, y) of the centres of the cells (``rows``, ``cols``: equal-length 1-D), as the DEM
    writer computes them for a north-up transform (``a * (col + 0.5) + c``)."""
    cc = cols.astype(np.float64) + 0.5
    rr = rows.astype(np.float64) + 0.5
    if t.b == 0 and t.d == 0:
        return t.a * cc + t.c, t.e * rr + t.f
    return t.a * cc + t.b * rr + t.c, t.d * cc + t.e * rr + t.f


def _valid(ds, band: int, data: np.ndarray, w) -> np.ndarray:
    """Cells holding data: GDAL's mask (its nodata value, a mask or alpha band) and finite."""
    from rasterio.enums import MaskFlags

    flags = ds.mask_flag_enums[band - 1]
    finite = np.isfinite(data)
    if MaskFlags.per_dataset in flags or MaskFlags.alpha in flags:
        return finite & (ds.read_masks(band, window=w) != 0)
    nodata = ds.nodatavals[band - 1]
    if nodata is None or MaskFlags.all_valid in flags:
        return finite
    if np.isnan(nodata):
        return finite
    return finite & (data != data.dtype.type(nodata) if data.dtype.kind in "iu" else data != nodata)


def _note_bands(ds, path: str, band, chosen: int) -> list[str]:
    if band is None and ds.count > 1:
        return [f"{path}: reading band 1 of {ds.count} (choose another with {opt('band')})"]
    del chosen
    return []


def _slots(t, rr, cc, height: int, width: int) -> np.ndarray:
    """Each cell's place in scan-line order (x, then y, both ascending) of a north-up grid of
    ``height`` x ``width`` cells (``rr``, ``cc`` from its first row and column)."""
    ci = cc if t.a > 0 else width - 1 - cc
    ri = height - 1 - rr if t.e < 0 else rr
    return ci * np.int64(height) + ri


def _compact(out: np.ndarray, present: np.ndarray, chunk: int = 1 << 20) -> int:
    """Move the rows of ``out`` marked in ``present`` to its front, in order, chunk by chunk
    (no second copy of the points); returns their count."""
    j = 0
    for s in range(0, len(present), chunk):
        idx = np.flatnonzero(present[s : s + chunk])
        m = len(idx)
        if m and not (j == s and m == len(present[s : s + chunk])):
            out[j : j + m] = out[idx + s]  # (a copy of the chunk's rows first: j <= idx + s)
        j += m
    return j


def _read_cells(ds, band: int, window) -> tuple[np.ndarray, int]:
    """(xyz of the data cells, cells looked at): in scan-line order (x, then y ascending, the
    engine's own order, so that it sorts nothing) for a north-up raster, else in raster
    order."""
    from tinbuild.io.read.lidar import in_window

    rows, cols = _span(ds, window)
    height, width = rows[1] - rows[0], cols[1] - cols[0]
    total = height * width
    t = ds.transform
    ordered = t.b == 0 and t.d == 0
    # the upper bound; pages never written are never resident, and the resize at the end
    # gives the tail back
    out = np.empty((total, 3))
    present = np.zeros(total if ordered else 0, bool)
    k = 0
    scale = float(ds.scales[band - 1] or 1.0)
    offset = float(ds.offsets[band - 1] or 0.0)
    for w in _windows(ds, band, rows, cols):
        data = ds.read(band, window=w)
        keep = np.flatnonzero(_valid(ds, band, data, w).ravel())
        rr = keep // w.width + w.row_off
        cc = keep % w.width + w.col_off
        x, y = _centres(t, rr, cc)
        z = data.ravel()[keep].astype(np.float64)
        if scale != 1.0 or offset != 0.0:
            z = z * scale + offset
        if window is not None:
            inside = in_window(np.column_stack([x, y]), window)
            x, y, z, rr, cc = x[inside], y[inside], z[inside], rr[inside], cc[inside]
        if ordered:
            slot = _slots(t, rr - rows[0], cc - cols[0], height, width)
            out[slot, 0], out[slot, 1], out[slot, 2] = x, y, z
            present[slot] = True
        else:
            m = len(z)
            out[k : k + m, 0], out[k : k + m, 1], out[k : k + m, 2] = x, y, z
            k += m
    if ordered:
        k = _compact(out, present)
    out.resize((k, 3), refcheck=False)
    return out, total


def read_raster(
    path: str, *, band=None, window=None, value=None, skip_bad_rows=False
) -> FilePoints:
    """The data cells' centres of one band of the raster ``path`` as points (x, y, z).

    ``band``: 1-based (default 1; a band that does not exist is an InputError naming
    ``band``). ``window``: only the centres inside this closed box (xmin, ymin, xmax, ymax),
    reading only the rows and columns that can hold them. A raster without a single data
    cell is an InputError. ``value`` is refused (a raster's values are its band).
    """
    del skip_bad_rows  # (every cell parses)
    if value is not None:
        raise InputError(
            f"{path}: {opt('value')} names a dimension or column of point inputs; a raster "
            f"holds one value per cell, its band: choose it with {opt('band')}",
            param="value",
        )
    from rasterio.errors import RasterioError

    with _open(path) as ds:
        chosen = _band(ds, path, band)
        try:
            xyz, cells = _read_cells(ds, chosen, window)
        except RasterioError as exc:
            raise InputError(f"{path}: cannot read band {chosen} ({first_line(exc)})") from None
        notes = _note_bands(ds, path, band, chosen)
        crs_wkt = ds.crs.to_wkt() if ds.crs else None
        size = (ds.width, ds.height)
    if not len(xyz) and window is None:
        raise InputError(
            f"{path}: band {chosen} holds no data: all {size[0]} x {size[1]} cells are nodata"
        )
    crs = problem = None
    if crs_wkt:
        from tinbuild.crs import parse_crs
        from tinbuild.errors import CRSError

        try:
            crs = parse_crs(crs_wkt, what=f"{path} raster CRS")
        except CRSError as exc:
            problem = str(exc)
    notes.append(f"{path}: {len(xyz)} data cells of {cells} read as points (band {chosen})")
    return FilePoints(xyz=xyz, crs=crs, crs_problem=problem, notes=notes)


def raster_cells(path: str) -> int:
    """width x height of a raster (the most points it can give), from GDAL."""
    with _open(os.fspath(path)) as ds:
        return int(ds.width) * int(ds.height)


def raster_lattice(path: str):
    """``(x0, y0, dx, dy)`` of a north-up raster: its first cell's centre (as the reader
    computes it) and its cell sizes (> 0); None for a rotated one."""
    with _open(os.fspath(path)) as ds:
        t = ds.transform
    if t.b != 0 or t.d != 0 or t.a == 0 or t.e == 0:
        return None
    x, y = _centres(t, np.zeros(1, np.int64), np.zeros(1, np.int64))
    return float(x[0]), float(y[0]), abs(float(t.a)), abs(float(t.e))
