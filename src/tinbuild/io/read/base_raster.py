"""The raster of ``--base RASTER`` read as a :class:`tinbuild.volume.Base`: band 1 over the
window that covers the TIN, nodata as NaN, warped to the points' CRS when it is in another.
"""

from __future__ import annotations

import math
import os

import numpy as np

from tinbuild.errors import InputError, opt
from tinbuild.io.read.points import first_line
from tinbuild.volume import Base


def _crs_of(ds):
    """The raster's CRS as a pyproj CRS (None without one)."""
    if ds.crs is None:
        return None
    from pyproj import CRS

    return CRS.from_user_input(ds.crs.to_wkt())


def raster_crs(path):
    """The CRS of a raster file (pyproj), None without one; :class:`InputError` when it cannot
    be opened."""
    import rasterio
    from rasterio.errors import RasterioError

    try:
        with rasterio.open(path) as ds:
            return _crs_of(ds)
    except RasterioError as exc:
        raise InputError(f"{opt('base')}: cannot read {path}: {first_line(exc)}",
                         param="base") from None  # fmt: skip


def read_base(path, bounds, crs=None, warp_from=None) -> Base:
    """Band 1 of the raster ``path`` over ``bounds`` (xmin, ymin, xmax, ymax, in the points'
    CRS ``crs``), whole cells: the :class:`~tinbuild.volume.Base` of the volumes.

    ``warp_from``: the raster's own CRS when it is another than ``crs``: it is read through a
    GDAL warped VRT in ``crs`` (bilinear resampling, GDAL's choice of cell size). Raises
    :class:`InputError` for a file GDAL cannot read, a rotated or sheared raster, a raster that
    does not overlap ``bounds`` or has no data cell there.
    """
    import rasterio
    from rasterio.enums import Resampling
    from rasterio.errors import RasterioError
    from rasterio.vrt import WarpedVRT

    path = os.fspath(path)
    try:
        with rasterio.open(path) as src:
            if warp_from is not None:
                from tinbuild.crs import crs_label

                where = (f"; it is in {crs_label(warp_from)}, warped to the points' "
                         f"{crs_label(crs)}")  # fmt: skip
                with WarpedVRT(src, crs=crs.to_wkt(), resampling=Resampling.bilinear) as vrt:
                    base = _window(vrt, path, bounds, src.bounds, where)
                base.crs_note = f"warped from {crs_label(warp_from)} (bilinear)"
                return base
            return _window(src, path, bounds, src.bounds, "")
    except InputError:
        raise
    except RasterioError as exc:
        raise InputError(f"{opt('base')}: cannot read {path}: {first_line(exc)}",
                         param="base") from None  # fmt: skip


def _window(ds, path: str, bounds, own_bounds, where: str) -> Base:
    t = ds.transform
    if t.b != 0.0 or t.d != 0.0:
        raise InputError(f"{opt('base')} {path} is rotated or sheared; warp it north-up first "
                         "(gdalwarp)", param="base")  # fmt: skip
    dx, dy = float(t.a), -float(t.e)
    left, top = float(t.c), float(t.f)
    if dy < 0:  # rows going north: read flipped
        raise InputError(f"{opt('base')} {path}: its rows run south to north; write it north-up "
                         "first (gdalwarp)", param="base")  # fmt: skip
    xmin, ymin, xmax, ymax = bounds
    c0 = max(0, math.floor((xmin - left) / dx))
    c1 = min(ds.width, math.ceil((xmax - left) / dx))
    r0 = max(0, math.floor((top - ymax) / dy))
    r1 = min(ds.height, math.ceil((top - ymin) / dy))
    if c0 >= c1 or r0 >= r1:
        b = own_bounds
        raise InputError(
            f"{opt('base')} {path} (bounds {b.left:.12g} {b.bottom:.12g} {b.right:.12g} "
            f"{b.top:.12g}) does not overlap the TIN ({' '.join(f'{v:.12g}' for v in bounds)})"
            f"{where}: a different CRS?",
            param="base",
        )
    from rasterio.windows import Window

    band = ds.read(1, window=Window(c0, r0, c1 - c0, r1 - r0), masked=True)
    values = np.ma.filled(band.astype(np.float64), np.nan)
    values[~np.isfinite(values)] = np.nan  # (an infinite cell is no base either)
    if not np.isfinite(values).any():
        raise InputError(f"{opt('base')} {path} has no data cell under the TIN", param="base")
    return Base(values=np.ascontiguousarray(values), x0=left, y0=top, dx=dx, dy=dy, path=path,
                col0=int(c0), row0=int(r0))  # fmt: skip
