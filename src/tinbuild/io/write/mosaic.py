"""The mosaic of a batch's tile DEMs: a GDAL VRT over them, or one Cloud-Optimized GeoTIFF.

The tiles are windows of one grid (the collection's), so the mosaic is that grid with each tile
DEM placed at its offset. :func:`write_vrt` writes the VRT XML itself (``SimpleSource`` entries,
paths relative to the VRT's folder, in row/column order: the same bytes for the same tiles), so
that no GDAL tool is needed. :func:`write_cog` reads the same VRT (held in memory, absolute
paths) window by window and writes it through :func:`tinbuild.io.write.raster_out.write_windows`
(COG: a temporary GeoTIFF copied by GDAL's COG driver). A cell that no tile covers is nodata.
Both write atomically (:mod:`tinbuild.io.write.atomic`).
"""

from __future__ import annotations

import os
import time
from xml.sax.saxutils import escape

import numpy as np

from tinbuild.errors import OutputError
from tinbuild.grid import GridSpec, GridWindow

__all__ = ["tile_rasters", "vrt_text", "write_cog", "write_preview_of", "write_vrt"]

_GDAL_TYPES = {"float32": "Float32", "float64": "Float64", "uint8": "Byte", "int16": "Int16",
               "uint16": "UInt16", "int32": "Int32", "uint32": "UInt32"}  # fmt: skip


def tile_rasters(grid: GridSpec, paths) -> list[dict]:
    """Each tile DEM's place in ``grid``: ``path, row, col, width, height, dtype, nodata, crs``
    (WKT), ``block`` (rows, cols). A DEM off the grid's cells is an :class:`OutputError`."""
    import rasterio

    out = []
    for path in paths:
        with rasterio.open(path) as ds:
            t = ds.transform
            col, row = (
                (t.c - grid.transform.c) / grid.res[0],
                (grid.transform.f - t.f) / grid.res[1],
            )
            same = abs(t.a - grid.res[0]) <= 1e-9 * grid.res[0] and abs(-t.e - grid.res[1]) <= (
                1e-9 * grid.res[1]
            )
            if not same or abs(col - round(col)) > 1e-6 or abs(row - round(row)) > 1e-6:
                raise OutputError(f"{path} is not a window of the collection's grid: no mosaic")
            out.append({"path": os.fspath(path), "row": round(row), "col": round(col),
                        "width": ds.width, "height": ds.height, "dtype": ds.dtypes[0],
                        "nodata": ds.nodata, "crs": ds.crs.to_wkt() if ds.crs else None,
                        "block": ds.block_shapes[0]})  # fmt: skip
    out.sort(key=lambda r: (r["row"], r["col"], r["path"]))
    return out


def _number(value) -> str:
    if value is None:
        return ""
    value = float(value)
    return "nan" if value != value else repr(value)


def vrt_text(grid: GridSpec, tiles: list[dict], folder=None) -> str:
    """The VRT XML of the tiles (:func:`tile_rasters`) on ``grid``: paths relative to
    ``folder`` (the VRT's), or absolute when it is None."""
    first = tiles[0]
    t = grid.transform
    dtype = _GDAL_TYPES[np.dtype(first["dtype"]).name]
    lines = [f'<VRTDataset rasterXSize="{grid.width}" rasterYSize="{grid.height}">']
    if first["crs"]:
        lines.append(f'  <SRS dataAxisToSRSAxisMapping="1,2">{escape(first["crs"])}</SRS>')
    lines.append(f"  <GeoTransform>{t.c!r}, {t.a!r}, 0.0, {t.f!r}, 0.0, {t.e!r}</GeoTransform>")
    lines.append(f'  <VRTRasterBand dataType="{dtype}" band="1">')
    if first["nodata"] is not None:
        lines.append(f"    <NoDataValue>{_number(first['nodata'])}</NoDataValue>")
    for r in tiles:
        if folder is None:
            name, relative = os.path.abspath(r["path"]), 0
        else:
            name, relative = os.path.relpath(os.path.abspath(r["path"]), folder), 1
        size = f'xSize="{r["width"]}" ySize="{r["height"]}"'
        lines += [
            "    <SimpleSource>",
            f'      <SourceFilename relativeToVRT="{relative}">{escape(name)}</SourceFilename>',
            "      <SourceBand>1</SourceBand>",
            f'      <SourceProperties RasterXSize="{r["width"]}" RasterYSize="{r["height"]}" '
            f'DataType="{_GDAL_TYPES[np.dtype(r["dtype"]).name]}" '
            f'BlockXSize="{r["block"][1]}" BlockYSize="{r["block"][0]}" />',
            f'      <SrcRect xOff="0" yOff="0" {size} />',
            f'      <DstRect xOff="{r["col"]}" yOff="{r["row"]}" {size} />',
            "    </SimpleSource>",
        ]
    lines += ["  </VRTRasterBand>", "</VRTDataset>", ""]
    return "\n".join(lines)


def _check_alike(tiles: list[dict]) -> None:
    first = tiles[0]
    for r in tiles[1:]:
        if (np.dtype(r["dtype"]) != np.dtype(first["dtype"])
                or _number(r["nodata"]) != _number(first["nodata"])):  # fmt: skip
            raise OutputError(f"{r['path']} and {first['path']} differ in data type or nodata: "
                              "no mosaic")  # fmt: skip


def write_vrt(path, grid: GridSpec, paths, *, overwrite=False) -> dict:
    """A VRT at ``path`` over the tile DEMs ``paths`` (windows of ``grid``), paths relative
    to its folder; written atomically. Returns ``path, driver, tiles, width, height``."""
    from tinbuild.io.write.atomic import atomic_output

    tiles = tile_rasters(grid, paths)
    if not tiles:
        raise OutputError(f"no tile wrote a DEM: the mosaic {os.fspath(path)} is not written")
    _check_alike(tiles)
    folder = os.path.dirname(os.path.abspath(path))
    text = vrt_text(grid, tiles, folder)
    with atomic_output(path, overwrite=overwrite) as target:
        with open(target.tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
    return {"path": os.fspath(path), "driver": "VRT", "tiles": len(tiles),
            "width": grid.width, "height": grid.height}  # fmt: skip


class _VrtSource:
    """The windows of a VRT dataset, in the protocol of :class:`tinbuild.rasterize.DemSource`
    that :func:`tinbuild.io.write.raster_out.write_windows` reads."""

    def __init__(self, dataset, grid: GridSpec, dtype, nodata):
        self.dataset, self.grid = dataset, grid
        self.dtype, self.nodata = np.dtype(dtype), nodata
        self.names = ()
        self.bands = [(None, self.dtype, nodata)]
        self.info = {"seconds": {"prepare": 0.0}}
        self.range = None
        self.window_shape = None

    def windows(self, block_shape, max_cells, want_range=False):
        from rasterio.windows import Window

        from tinbuild.grid import _window_shape

        shape = self.window_shape = _window_shape(self.grid, max_cells, block_shape)
        H, W = self.grid.height, self.grid.width
        for row in range(0, H, shape[0]):
            for col in range(0, W, shape[1]):
                t0 = time.perf_counter()
                win = GridWindow(row, col, min(shape[0], H - row), min(shape[1], W - col))
                values = self.dataset.read(1, window=Window(col, row, win.width, win.height))
                if self.nodata is None:
                    cells = values.size
                elif np.isnan(self.nodata):
                    cells = int(np.count_nonzero(~np.isnan(values)))
                else:
                    cells = int(np.count_nonzero(values != self.nodata))
                yield win, [values], cells, time.perf_counter() - t0


def write_cog(path, grid: GridSpec, paths, *, overwrite=False, progress=None) -> dict:
    """One Cloud-Optimized GeoTIFF at ``path`` of the tile DEMs ``paths`` on ``grid`` (read
    through a VRT held in memory), written atomically; returns what
    :func:`tinbuild.io.write.raster_out.write_windows` does."""
    from rasterio.io import MemoryFile

    from tinbuild.io.write.raster_out import write_windows

    tiles = tile_rasters(grid, paths)
    if not tiles:
        raise OutputError(f"no tile wrote a DEM: the mosaic {os.fspath(path)} is not written")
    _check_alike(tiles)
    crs = tiles[0]["crs"]
    whole = GridSpec(grid.transform, grid.width, grid.height, crs)
    with MemoryFile(vrt_text(whole, tiles).encode("utf-8"), ext=".vrt") as mem:
        with mem.open() as ds:
            source = _VrtSource(ds, whole, tiles[0]["dtype"], tiles[0]["nodata"])
            return write_windows(path, source, driver="COG", overwrite=overwrite,
                                 progress=progress)  # fmt: skip


def write_preview_of(path, grid: GridSpec, paths, *, overwrite=False) -> dict:
    """The quick-look PNG (:func:`tinbuild.io.write.raster_out.write_preview`) of the tile DEMs
    ``paths`` on ``grid``, read through a VRT held in memory: the one of a single run of the
    whole collection on that grid."""
    from rasterio.io import MemoryFile

    from tinbuild.io.write.raster_out import write_preview

    tiles = tile_rasters(grid, paths)
    if not tiles:
        raise OutputError(f"no tile wrote a DEM: the quick-look {os.fspath(path)} is not written")
    _check_alike(tiles)
    whole = GridSpec(grid.transform, grid.width, grid.height, tiles[0]["crs"])
    with MemoryFile(vrt_text(whole, tiles).encode("utf-8"), ext=".vrt") as mem:
        return write_preview(mem.name, path, overwrite=overwrite)
