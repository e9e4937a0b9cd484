"""DEM writer: the (trimmed) TIN rasterised to a GeoTIFF or an ESRI ASCII grid, window by window.

- GeoTIFF (``.tif``/``.tiff``, driver ``GTiff``): default creation options ``TILED=YES``,
  ``COMPRESS=DEFLATE``, ``PREDICTOR=3`` (the floating-point predictor), ``ZLEVEL=1``,
  ``BIGTIFF=IF_SAFER`` and ``NUM_THREADS=ALL_CPUS`` (parallel compression). DEFLATE level 1
  instead of GDAL's 6: on a noisy 4000 x 4000 float32 DEM it wrote 2-3 times faster for a file
  2 % larger (36.5 vs 35.7 MB); ``--co ZLEVEL=6`` restores GDAL's default.
  ``creation_options`` override the defaults by name; GDAL itself validates them (an unknown
  option or value is an :class:`OutputError`).
  ``overviews=True`` adds internal overviews (factors 2, 4, 8, ... down to about 256 cells,
  ``average`` resampling, which skips nodata).
- ESRI ASCII grid (``.asc``, driver ``AAIGrid``): GDAL cannot create it directly; the DEM is
  written window by window to a temporary GeoTIFF next to the output and then copied with
  GDAL's CreateCopy (:func:`rasterio.shutil.copy`). The CRS goes to a ``.prj``. The format
  needs square cells and a numeric nodata. Values are written with ``SIGNIFICANT_DIGITS=9``
  (float32) or ``17`` (float64), enough to read back the very same binary value.

Memory is bounded whatever the grid size: windows of at most ``max_cells`` cells (default
:data:`tinbuild.grid.DEFAULT_MAX_CELLS` = 4,194,304); one is computed while the previous one is
written, so at most ``max_cells * (2 * itemsize + 4)`` bytes of window buffers (the values of
two windows and the owner ids of one: about 50 MB for float32, 84 MB for float64), plus O(T)
for the per-triangle tables (about 70 bytes per triangle) and GDAL's block cache
(``GDAL_CACHEMAX``). Measured: a 12000 x 12000 float32 DEM (144 million cells,
576 MB of data) is written with a peak resident size of about 300 MB. With derived rasters
(``derived``: slope, aspect, hillshade, :mod:`tinbuild.derived`) the same windows also hold their
values, 4 + 4 + 1 bytes per cell, two windows at a time (about 75 MB more at the default
``max_cells``), plus a (T,) table per derived raster; they are computed in the same pass from the
DEM window's owning triangles, not by a second rasterisation. Output is atomic
(:func:`tinbuild.io.write.atomic.atomic_output`): nothing is left behind on error and an existing
file
is replaced only with ``overwrite=True``.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tinbuild.errors import CRSError, InputError, OutputError, opt
from tinbuild.grid import DEFAULT_MAX_CELLS, GridSpec, iter_windows
from tinbuild.io.gdal_errors import gdal_errors, verify_raster
from tinbuild.io.write.atomic import atomic_output

__all__ = [
    "DEFAULT_GTIFF_OPTIONS",
    "write_windows",
    "driver_for_path",
    "grid_from_raster",
    "same_crs",
    "write_dem",
]

DEFAULT_GTIFF_OPTIONS = {
    "TILED": "YES",
    "COMPRESS": "DEFLATE",
    "PREDICTOR": "3",
    "BIGTIFF": "IF_SAFER",
    "ZLEVEL": "1",
    "NUM_THREADS": "ALL_CPUS",
}
_PREDICTOR_CODECS = {"DEFLATE", "LZW", "ZSTD", "LZMA"}


def driver_for_path(path, driver=None) -> str:
    """``GTiff``, ``COG`` or ``AAIGrid``: ``driver`` if given, else from the extension."""
    from tinbuild.formats import OUTPUT_EXTENSIONS, drivers_of

    if driver:
        name = drivers_of("raster").get(str(driver).lower())
        if name is None:
            raise OutputError(f"DEM driver must be GTiff, COG or AAIGrid, got {driver!r}")
        return name
    kind, name = OUTPUT_EXTENSIONS.get(Path(os.fspath(path)).suffix.lower(), (None, None))
    if kind != "raster":
        raise OutputError(
            f"cannot tell the DEM format of {os.fspath(path)!r} from its extension; "
            f"use .tif or .asc (or {opt('driver')} GTiff|AAIGrid)"
        )
    return name


def _normalise_options(creation_options) -> dict[str, str]:
    if not creation_options:
        return {}
    if isinstance(creation_options, dict):
        items = list(creation_options.items())
    else:
        items = []
        for item in creation_options:
            if isinstance(item, tuple) and len(item) == 2:
                items.append(item)
                continue
            name, sep, val = str(item).partition("=")
            if not sep or not name.strip() or not val.strip():
                raise OutputError(f"creation option {item!r} is not of the form NAME=VALUE")
            items.append((name, val))
    out: dict[str, str] = {}
    for name, val in items:
        key = str(name).strip().upper()
        if not key or val is None or not str(val).strip():
            raise OutputError(f"creation option {name!r}={val!r} is not of the form NAME=VALUE")
        out[key] = str(val).strip()
    return out


#: The COG driver's defaults (GDAL's COG options: PREDICTOR=YES picks the predictor of the data
#: type; overviews are made by the driver, averaged as for --overviews).
DEFAULT_COG_OPTIONS = {
    "COMPRESS": "DEFLATE",
    "PREDICTOR": "YES",
    "LEVEL": "1",
    "BIGTIFF": "IF_SAFER",
    "NUM_THREADS": "ALL_CPUS",
    "RESAMPLING": "AVERAGE",
}


def _creation_options(driver: str, user: dict[str, str], dtype) -> dict[str, str]:
    if driver == "COG":
        opts = dict(DEFAULT_COG_OPTIONS)
        codec = user.get("COMPRESS", opts["COMPRESS"]).upper()
        if codec not in _PREDICTOR_CODECS and "PREDICTOR" not in user:
            del opts["PREDICTOR"]
        if codec not in ("DEFLATE", "ZSTD", "LZMA", "LERC_DEFLATE", "LERC_ZSTD"):
            del opts["LEVEL"]
        opts.update(user)
        return opts
    if driver == "AAIGrid":
        opts = dict(user)
        if "SIGNIFICANT_DIGITS" not in user and "DECIMAL_PRECISION" not in user:
            # the shortest text that still round-trips every value of the dtype
            opts["SIGNIFICANT_DIGITS"] = "9" if np.dtype(dtype) == np.float32 else "17"
        return opts
    if driver != "GTiff":
        return dict(user)
    opts = dict(DEFAULT_GTIFF_OPTIONS)
    codec = user.get("COMPRESS", opts["COMPRESS"]).upper()
    if codec not in _PREDICTOR_CODECS and "PREDICTOR" not in user:
        del opts["PREDICTOR"]
    if codec != "DEFLATE" and "ZLEVEL" not in user:
        del opts["ZLEVEL"]
    if user.get("TILED", "YES").upper() in ("NO", "FALSE", "OFF", "0"):
        opts.pop("TILED")
    opts.update(user)
    return opts


class _GdalWarnings(logging.Handler):
    """Collects GDAL's complaints about creation options (rasterio logs them as warnings)."""

    MARKERS = ("creation option", "is an unexpected value", "value not recognised")

    def __init__(self):
        super().__init__(level=logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record):
        msg = record.getMessage()
        if any(m in msg for m in self.MARKERS):
            self.messages.append(msg.replace("CPLE_NotSupported in ", "").replace(
                "CPLE_IllegalArg in ", ""))  # fmt: skip


@contextlib.contextmanager
def _option_errors():
    handler = _GdalWarnings()
    logger = logging.getLogger("rasterio._env")
    logger.addHandler(handler)
    try:
        yield handler
    finally:
        logger.removeHandler(handler)
    if handler.messages:
        raise OutputError("bad creation option: " + "; ".join(dict.fromkeys(handler.messages)))


def _to_rasterio_crs(crs):
    if crs is None:
        return None
    from rasterio.crs import CRS as RioCRS
    from rasterio.errors import CRSError as RioCRSError

    try:
        if isinstance(crs, RioCRS):
            return crs
        if hasattr(crs, "to_wkt"):
            return RioCRS.from_wkt(crs.to_wkt())
        return RioCRS.from_user_input(crs)
    except (RioCRSError, TypeError, ValueError) as exc:
        raise CRSError(f"cannot write CRS {crs!r} to the DEM: {exc}") from None


def same_crs(a, b) -> bool:
    """Whether two CRS values (pyproj, rasterio, strings) describe the same system."""
    from tinbuild.crs import crs_equal, parse_crs

    def as_pyproj(c):
        if hasattr(c, "to_wkt") and not hasattr(c, "to_authority"):
            return parse_crs(c.to_wkt())
        return parse_crs(c)

    return crs_equal(as_pyproj(a), as_pyproj(b))


def grid_from_raster(path) -> GridSpec:
    """The grid (transform, size, CRS) of an existing raster, for ``--like``.

    The CRS is returned as a :class:`pyproj.CRS` (None when the raster has none).
    """
    import rasterio
    from rasterio.errors import RasterioError

    p = os.fspath(path)
    like = opt("like")
    if not os.path.exists(p):
        raise InputError(f"{like} {p}: no such file", param="like")
    try:
        with rasterio.open(p) as ds:
            transform, width, height = ds.transform, ds.width, ds.height
            crs_wkt = ds.crs.to_wkt() if ds.crs else None
    except RasterioError as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{like} {p}: cannot open as a raster ({reason})", param="like") from None
    crs = None
    if crs_wkt:
        from tinbuild.crs import parse_crs

        crs = parse_crs(crs_wkt, what=f"{like} {p}")
    try:
        return GridSpec(transform=transform, width=width, height=height, crs=crs)
    except InputError as exc:
        raise InputError(f"{like} {p}: {exc}", param="like") from None


def _overview_factors(grid: GridSpec, overviews) -> list[int]:
    if overviews is True:
        factors = []
        f = 2
        while max(grid.width, grid.height) / f >= 256:
            factors.append(f)
            f *= 2
        return factors or [2]
    try:
        factors = [int(v) for v in overviews]
    except (TypeError, ValueError):
        raise OutputError(
            f"overviews must be True or a list of factors, got {overviews!r}"
        ) from None
    if not factors or any(v < 2 for v in factors):
        raise OutputError(f"overview factors must be integers >= 2, got {overviews!r}")
    return sorted(set(factors))


@dataclass
class _Settings:
    """The writer's own checked parameters (everything but the values)."""

    driver: str
    options: dict
    factors: list
    crs: object


def _settings(path, grid, driver, dtype, nodata, creation_options, overviews, max_cells):
    """Check what the writer itself is given, before any value is computed."""
    from tinbuild.formats import aaigrid_problem
    from tinbuild.rasterize import _check_dtype, _check_nodata

    if not isinstance(grid, GridSpec):
        raise InputError(f"grid must be a GridSpec, got {type(grid).__name__}")
    drv = driver_for_path(path, driver)
    np_dtype = _check_dtype(dtype)
    nodata = _check_nodata(nodata, np_dtype)
    opts = _creation_options(drv, _normalise_options(creation_options), np_dtype)
    force = opts.get("FORCE_CELLSIZE", "NO").upper() in ("YES", "TRUE")
    problem = aaigrid_problem(os.fspath(path), drv, nodata, None if force else grid.res, overviews)
    if problem is not None:
        raise OutputError(problem[1], param=problem[0])
    factors = _overview_factors(grid, overviews) if overviews else []
    if not (isinstance(max_cells, int) and max_cells >= 1):
        raise InputError(f"max_cells must be a positive integer, got {max_cells!r}")
    return _Settings(drv, opts, factors, _to_rasterio_crs(grid.crs))


class _Now:
    """An executor without a thread: a DEM of one window has nothing to overlap, and a thread's
    start and hand-offs cost 2-7 ms a tiny DEM (every tile of a batch of small files)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def submit(self, fn, *args):
        return _Done(fn, args)


class _Done:
    """A call made at once, as :meth:`_Now.submit` returns it: ``result()`` gives its value or
    raises its error, as a finished Future does (without importing concurrent.futures)."""

    def __init__(self, fn, args):
        self.value = self.error = None
        try:
            self.value = fn(*args)
        except Exception as exc:  # raised by result(), as from the writer thread
            self.error = exc

    def result(self):
        if self.error is not None:
            raise self.error
        return self.value


def _write_all(datasets, source, max_cells, progress, info, want_range):
    """Write the source's windows; writing overlaps the computing of the next window.

    One writer thread: while GDAL compresses and writes window i (rasterio releases the GIL),
    the numba kernel (nogil) computes window i + 1. At most two windows are held at a time.
    """
    from rasterio.windows import Window

    t_w = [0.0]

    def write(arrays, win):
        t0 = time.perf_counter()
        w = Window(win.col_off, win.row_off, win.width, win.height)
        for target, values in zip(datasets, arrays, strict=True):
            target.write(values, 1, window=w)
        t_w[0] += time.perf_counter() - t0

    total = source.grid.n_cells
    done = pending_cells = 0
    pending = None
    block = datasets[0].block_shapes[0]
    windows = source.windows(block, max_cells, want_range=want_range)
    one = len(list(itertools.islice(iter_windows(source.grid, max_cells, block), 2))) == 1
    if one:
        pool = _Now()
    else:
        from concurrent.futures import ThreadPoolExecutor

        pool = ThreadPoolExecutor(1, thread_name_prefix="tinbuild-dem-write")
    with pool:
        try:
            for win, arrays, cells, seconds in windows:
                info["seconds"]["rasterize"] += seconds
                info["cells_with_data"] += cells
                if pending is not None:
                    pending.result()
                    done += pending_cells
                    if progress is not None:
                        progress(done, total)
                pending = pool.submit(write, arrays, win)
                pending_cells = win.height * win.width
                info["windows"] += 1
            if pending is not None:
                pending.result()
                pending, done = None, done + pending_cells
                if progress is not None:
                    progress(done, total)
        finally:
            if pending is not None and not isinstance(pending, _Done):
                # an error or an interrupt: let the write in flight finish before the file closes
                from concurrent.futures import wait

                wait([pending])
    info["window_shape"] = source.window_shape
    info["seconds"]["gdal_write"] += t_w[0]


def write_dem(
    path,
    tin,
    grid: GridSpec,
    *,
    keep=None,
    nodata=-9999.0,
    dtype="float32",
    driver=None,
    creation_options=None,
    overviews=False,
    overwrite=False,
    progress=None,
    max_cells: int = DEFAULT_MAX_CELLS,
    derived=(),
    derived_options=None,
    qgis_style: bool = False,
) -> dict:
    """Write the TIN (with its ``keep`` mask) as a DEM on ``grid``.

    Parameters
    ----------
    path
        Output file, ``.tif``/``.tiff`` (GeoTIFF) or ``.asc`` (ESRI ASCII grid).
    tin, keep
        The TIN and its (T,) bool trimming mask (None: all triangles).
    grid
        :class:`tinbuild.grid.GridSpec`; its ``crs`` is written to the file.
    nodata
        Value of cells outside the kept TIN; a number representable in ``dtype`` or ``nan``.
    dtype
        ``"float32"`` (default) or ``"float64"``.
    driver
        ``"GTiff"`` or ``"AAIGrid"``; default from the extension.
    creation_options
        ``{NAME: VALUE}`` or ``["NAME=VALUE", ...]``; they override the defaults (GeoTIFF:
        :data:`DEFAULT_GTIFF_OPTIONS`).
    overviews
        False, True (factors 2, 4, ... until the smallest level is ~256 cells) or a factor list.
        GeoTIFF only.
    overwrite
        Replace an existing output; otherwise an existing output is an :class:`OutputError`.
    progress
        Called as ``progress(cells_done, cells_total)`` after each window.
    max_cells
        Memory bound: at most this many cells are held at a time.
    derived
        Names from :data:`tinbuild.formats.DERIVED_NAMES` (``slope``, ``aspect``,
        ``hillshade``): also write these rasters, ``<stem>_<name><ext>`` next to the DEM
        (same format, grid, CRS and creation options; hillshade Byte, predictor 2 instead of
        3), in the same pass, each cell the value of the triangle that gives the DEM cell its
        value (:mod:`tinbuild.derived`). All the files are written atomically together.
    derived_options
        :class:`tinbuild.derived.DerivedOptions` (z factor, sun, percent, flat aspect).
    qgis_style
        Also write a QGIS style ``<stem>.qml`` next to the DEM and each derived raster
        (:mod:`tinbuild.io.write.qml`), with the data range of the DEM.

    Returns
    -------
    dict
        ``path, driver, width, height, res, bounds, dtype, nodata, crs, creation_options,
        cells, cells_with_data, cells_nodata, windows, window_shape, overviews, seconds``;
        with ``derived`` also ``derived`` (``{name: {path, dtype, nodata}}``); with
        ``qgis_style`` also ``data_range`` (min, max of the DEM) and ``styles`` (paths).

    Raises
    ------
    InputError
        Bad TIN, keep mask, dtype or nodata.
    OutputError
        Existing output without ``overwrite``, bad driver / creation options / overviews, a
        format limit, or a GDAL write failure. Nothing is left behind.
    """
    from tinbuild.rasterize import DemSource

    t_start = time.perf_counter()
    _settings(path, grid, driver, dtype, nodata, creation_options, overviews, max_cells)
    source = DemSource(tin, grid, keep=keep, nodata=nodata, dtype=dtype, derived=derived,
                       derived_options=derived_options)  # fmt: skip
    return write_windows(path, source, driver=driver, creation_options=creation_options,
                         overviews=overviews, overwrite=overwrite, progress=progress,
                         max_cells=max_cells, qgis_style=qgis_style, t_start=t_start)  # fmt: skip


def _open_all(files, outputs, targets, drv, sources, value=None):
    """Open a GDAL dataset per raster: the final GeoTIFF, or a temporary one that GDAL copies
    into an ESRI ASCII grid or a COG (both drivers only create by copy). With ``value`` (the
    DEM is of that ``--value``), each is tagged ``TINBUILD_VALUE`` and its band described."""
    import rasterio

    datasets = []
    for (name, _p, prof, o_opts, _rs), target in zip(outputs, targets, strict=True):
        if drv == "GTiff":
            with _option_errors():
                ds = rasterio.open(target.tmp, "w", driver="GTiff", **prof, **o_opts)
        else:
            src = target.sidecar(".src.tif")
            sources.append(src)
            packed = {"COMPRESS": "DEFLATE", "ZLEVEL": "1"} if drv == "COG" else {}
            ds = rasterio.open(src, "w", driver="GTiff", tiled=True, BIGTIFF="IF_SAFER", **prof,
                               **packed)  # fmt: skip
        datasets.append(files.enter_context(ds))
        if value is not None:
            ds.update_tags(TINBUILD_VALUE=value)
            ds.set_band_description(1, value if name is None else f"{name} of {value}")
    return datasets


def _band_outputs(path, source, settings, info):
    """``(name, path, profile, options, overview resampling)`` of the DEM and its siblings."""
    from rasterio.enums import Resampling

    from tinbuild.formats import derived_sibling

    grid = source.grid
    profile = dict(width=grid.width, height=grid.height, count=1, dtype=info["dtype"],
                   transform=grid.transform, crs=settings.crs, nodata=source.nodata)  # fmt: skip
    outputs = [(None, path, profile, settings.options, Resampling.average)]
    if source.names:
        info["derived"] = {}
    for name, dt, nd in source.bands[1:]:
        sib_opts = dict(settings.options)
        if dt == np.uint8 and sib_opts.get("PREDICTOR") == "3":
            sib_opts["PREDICTOR"] = "2"  # the floating-point predictor needs floats
        resampling = Resampling.nearest if name == "aspect" else Resampling.average
        if settings.driver == "COG" and "RESAMPLING" in sib_opts and name == "aspect":
            sib_opts["RESAMPLING"] = "NEAREST"  # directions do not average
        sib_path = derived_sibling(path, name)
        sib_profile = dict(profile, dtype=dt.name, nodata=nd)
        outputs.append((name, sib_path, sib_profile, sib_opts, resampling))
        info["derived"][name] = {"path": sib_path, "dtype": dt.name, "nodata": nd}
    return outputs


_CRS_STRINGS: dict = {}


def _crs_string(crs) -> str | None:
    """``crs.to_string()`` (an authority code where GDAL finds one, else the WKT), once per CRS
    and process: identifying a CRS without an authority (an ESRI WKT) takes GDAL 0.2-0.3 s, on
    every DEM of a batch of tiles."""
    if not crs:
        return None
    key = crs.to_wkt()
    if key not in _CRS_STRINGS:
        if len(_CRS_STRINGS) > 64:
            _CRS_STRINGS.clear()
        _CRS_STRINGS[key] = _gdal_crs_string(crs, key)
    return _CRS_STRINGS[key]


def _gdal_crs_string(crs, wkt: str) -> str:
    """``crs.to_string()``, kept on disk by its WKT with the CRS facts (:mod:`tinbuild.crs_cache`,
    stamped with rasterio's and GDAL's versions and PROJ database): GDAL's search of the
    database takes 5-12 ms of every small DEM."""
    import rasterio

    from tinbuild import crs_cache

    proj_db = os.path.join(os.path.dirname(rasterio.__file__), "proj_data", "proj.db")
    extra = f"|{rasterio.__version__}|{rasterio.__gdal_version__}|{crs_cache.file_stamp(proj_db)}"
    known = crs_cache.load(wkt, "gdal", extra)
    if known is not None and isinstance(known.get("string"), str):
        return known["string"]
    text = crs.to_string()
    crs_cache.store(wkt, {"string": text}, "gdal", extra)
    return text


def write_windows(path, source, *, driver=None, creation_options=None, overviews=False,
                  overwrite=False, progress=None, max_cells: int = DEFAULT_MAX_CELLS,
                  qgis_style: bool = False, t_start=None) -> dict:  # fmt: skip
    """Write the rasters of a :class:`~tinbuild.rasterize.DemSource` (the DEM, then its derived
    siblings) to ``path`` and its siblings, window by window, atomically together.

    The parameters and the returned dict are those of :func:`write_dem`.
    """
    import rasterio.shutil
    from rasterio.errors import RasterioError

    t_start = time.perf_counter() if t_start is None else t_start
    grid = source.grid
    settings = _settings(path, grid, driver, source.dtype, source.nodata, creation_options,
                         overviews, max_cells)  # fmt: skip
    drv, opts = settings.driver, settings.options
    info = {
        "path": os.fspath(path), "driver": drv, "width": grid.width, "height": grid.height,
        "res": grid.res, "bounds": grid.bounds, "dtype": np.dtype(source.dtype).name,
        "nodata": source.nodata, "crs": _crs_string(settings.crs),
        "creation_options": opts, "cells": grid.n_cells, "cells_with_data": 0, "windows": 0,
        "overviews": settings.factors,
        "seconds": {"prepare": source.info["seconds"]["prepare"], "rasterize": 0.0,
                    "gdal_write": 0.0},
    }  # fmt: skip
    outputs = _band_outputs(path, source, settings, info)
    if "derived_options" in source.info:
        info["derived_options"] = source.info["derived_options"]
        info["seconds"]["derived_prepare"] = source.info["seconds"]["derived_prepare"]

    def sidecars_of(p):
        side = (".prj", ".asc.aux.xml") if drv == "AAIGrid" else (Path(p).suffix + ".aux.xml",)
        return (*side, ".qml") if qgis_style else side

    sources = []
    try:
        with contextlib.ExitStack() as outs:
            # every target is checked (exists, folder) before anything is computed
            targets = [
                outs.enter_context(
                    atomic_output(o[1], overwrite=overwrite, sidecars=sidecars_of(o[1]))
                )
                for o in outputs
            ]
            # GDAL reports a full disk through its error handler and on close, not always as an
            # exception: the writes and the closes are watched, and every file is verified
            # before it is renamed into place.
            with gdal_errors(path), contextlib.ExitStack() as files:
                datasets = _open_all(files, outputs, targets, drv, sources,
                                     getattr(source, "value", None))  # fmt: skip
                _write_all(datasets, source, max_cells, progress, info, qgis_style)
                if settings.factors and drv != "COG":  # the COG driver makes its own
                    t1 = time.perf_counter()
                    for ds, o in zip(datasets, outputs, strict=True):
                        ds.build_overviews(settings.factors, o[4])
                        ds.update_tags(ns="rio_overview", resampling=o[4].name)
                    info["seconds"]["overviews"] = time.perf_counter() - t1
            if sources:
                t1 = time.perf_counter()
                for src, target, o in zip(sources, targets, outputs, strict=True):
                    # no PAM .aux.xml: the copy would only carry AREA_OR_POINT=Area over
                    with gdal_errors(target.final), _option_errors():
                        with rasterio.Env(GDAL_PAM_ENABLED="NO"):
                            rasterio.shutil.copy(src, target.tmp, driver=drv, **o[3])
                    os.unlink(src)  # at once: the next copy may need the space
                info["seconds"]["gdal_write"] += time.perf_counter() - t1
            sparse = str(opts.get("SPARSE_OK", "NO")).upper() in ("YES", "TRUE", "ON", "1")
            for target in targets:
                verify_raster(target.tmp, grid.width, grid.height, 1, name=target.final,
                              sparse_ok=sparse)  # fmt: skip
            if qgis_style:
                info["range"] = source.range
                _write_styles(info, outputs, targets)
    except RasterioError as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise OutputError(f"cannot write {os.fspath(path)}: {reason}") from None
    finally:
        for src in sources:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(src)
    info["cells_nodata"] = info["cells"] - info["cells_with_data"]
    info["seconds"]["total"] = time.perf_counter() - t_start
    return info


def _write_styles(info, outputs, targets):
    """The ``.qml`` of the DEM and of each derived raster, as sidecars of their targets."""
    from tinbuild.io.write.qml import qml_path, raster_style

    ranges = info.pop("range")
    lo, hi = ranges[0]
    if not lo <= hi:  # no data cell at all: any range will do
        lo, hi = 0.0, 1.0
    info["data_range"] = (lo, hi)
    info["styles"] = []
    for k, (o, target) in enumerate(zip(outputs, targets, strict=True)):
        name = o[0] or "dem"
        s_lo, s_hi = ranges[k] if ranges[k][0] <= ranges[k][1] else (0.0, 1.0)
        if name == "dem":
            text = raster_style(lo, hi, "dem")
        else:
            text = raster_style(s_lo if name == "dz" else 0.0, s_hi, name)
        with open(target.sidecar(".qml"), "w", encoding="utf-8") as f:
            f.write(text)
        info["styles"].append(qml_path(o[1]))


PREVIEW_MAX_SIDE = 2048


def write_preview(dem_path, png_path, *, overwrite=False, max_side=PREVIEW_MAX_SIDE) -> dict:
    """A hillshaded, coloured PNG quick-look of a DEM (needs matplotlib).

    The DEM is read decimated (nearest cell) so that the longer side has at most ``max_side``
    pixels: memory stays bounded for any DEM. Nodata is transparent. In a geographic CRS the
    cell size is converted from degrees to metres at the centre latitude for the shading.
    """
    try:
        import matplotlib
        import matplotlib.image
    except ImportError:
        raise OutputError(
            f"{opt('preview')} needs matplotlib, which is not installed (pip install matplotlib)"
        ) from None
    import rasterio
    from rasterio.enums import Resampling
    from rasterio.errors import RasterioError

    from tinbuild.hillshade import hillshade, quicklook_rgba

    if Path(os.fspath(png_path)).suffix.lower() != ".png":
        raise OutputError(f"{opt('preview')} {os.fspath(png_path)}: the quick-look is a .png file")
    try:
        with rasterio.open(dem_path) as ds:
            scale = max(1.0, max(ds.width, ds.height) / max_side)
            out_shape = (max(1, round(ds.height / scale)), max(1, round(ds.width / scale)))
            z = ds.read(1, out_shape=out_shape, resampling=Resampling.nearest, masked=True)
            res_x = abs(ds.transform.a) * ds.width / out_shape[1]
            res_y = abs(ds.transform.e) * ds.height / out_shape[0]
            if ds.crs is not None and ds.crs.is_geographic:
                lat = math.radians((ds.bounds.bottom + ds.bounds.top) / 2.0)
                res_x *= 111_320.0 * math.cos(lat)
                res_y *= 110_574.0
    except RasterioError as exc:
        raise OutputError(f"cannot read {os.fspath(dem_path)} for the preview: {exc}") from None
    zf = z.astype(np.float64).filled(np.nan)
    shade = hillshade(zf, res_x, res_y)
    rgba = quicklook_rgba(zf, shade, matplotlib.colormaps["terrain"])
    with atomic_output(png_path, overwrite=overwrite) as target:
        matplotlib.image.imsave(target.tmp, rgba, format="png")
    return {"path": os.fspath(png_path), "width": out_shape[1], "height": out_shape[0]}
