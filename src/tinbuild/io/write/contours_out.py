"""Contour lines as vector data: LineString Z (x, y, elev) with ``id``, ``elev``, ``closed``.

* In a GeoPackage the lines are the layer ``contours`` next to the TIN layers:
  :func:`contour_layer` gives what :func:`tinbuild.io.write.vector_out.write_tin` adds through its
  ``extra_layers`` (inside the same atomic write).
* A single-layer format (``.shp``, ``.geojson``/``.json``, ``.fgb``) gets a sibling file
  ``<stem>_contours.<ext>`` (:func:`contour_path`), written by :func:`write_contours`,
  atomically like every output (a shapefile with its ``.shx .dbf .prj .cpg``).

Geometries are built as whole arrays (shapely ``linestrings`` from the flat vertex array, then
ISO WKB) and written by pyogrio in one call, never feature by feature.
"""

from __future__ import annotations

import contextlib
import os

import numpy as np

from tinbuild.errors import OutputError

__all__ = ["CONTOUR_LAYER", "contour_columns", "contour_layer", "contour_path", "write_contours"]

CONTOUR_LAYER = "contours"


def contour_path(path) -> str:
    """The sibling file of a single-layer output: ``dir/stem_contours.ext``."""
    stem, ext = os.path.splitext(os.fspath(path))
    return f"{stem}_contours{ext}"


def contour_columns(contours) -> dict:
    """The attributes: ``id`` (int32, 0-based), ``elev`` (float64), ``closed`` (int32 0/1)."""
    return {
        "id": np.arange(len(contours), dtype=np.int32),
        "elev": np.asarray(contours.elev, dtype=np.float64),
        "closed": np.asarray(contours.closed, dtype=np.int32),
    }


def _wkb(contours) -> np.ndarray:
    import shapely

    geoms = contours.geometries()
    if len(geoms) == 0:
        return np.empty(0, dtype=object)
    return np.asarray(shapely.to_wkb(geoms, output_dimension=3), dtype=object)


def contour_layer(contours) -> tuple:
    """``(name, wkb, columns, geometry_type)`` of the contours layer, for ``extra_layers``."""
    return (CONTOUR_LAYER, _wkb(contours), contour_columns(contours), "LineString Z")


def _crs_wkt(crs):
    if crs is None:
        return None
    from tinbuild.crs import parse_crs

    return parse_crs(crs).to_wkt()


@contextlib.contextmanager
def contours_file(path, contours, *, crs=None, driver: str, overwrite: bool = False):
    """Write the contours to ``path`` (a single-layer format) within a context.

    The file is complete (in a temporary name) when the block starts and is renamed into place
    when the block ends without an exception; on an exception nothing is left behind. This lets
    the CLI write the TIN inside the block, so the TIN and its contours appear together.
    """
    from tinbuild.io.write.atomic import STALE_SIDECARS, atomic_output
    from tinbuild.io.write.vector_out import SHAPEFILE_SIDECARS, _pyogrio_write

    if driver == "GPKG":
        raise OutputError("contours in a GeoPackage go into the TIN's file (layer 'contours')")
    shp = driver == "ESRI Shapefile"
    if shp and os.path.splitext(os.fspath(path))[1].lower() != ".shp":
        raise OutputError(f"a shapefile must be named *.shp, not {os.fspath(path)!r}")
    sidecars = SHAPEFILE_SIDECARS if shp else ()
    stale = STALE_SIDECARS if shp else ()
    layer_options = {"ENCODING": "UTF-8", "SHPT": "ARCZ"} if shp else None
    with atomic_output(
        path, overwrite=overwrite, sidecars=sidecars, stale_sidecars=stale
    ) as target:
        _pyogrio_write(
            target.tmp,
            CONTOUR_LAYER,
            _wkb(contours),
            contour_columns(contours),
            "LineString Z",
            _crs_wkt(crs),
            False,
            driver,
            layer_options=layer_options,
        )
        yield target


def write_contours(path, contours, *, crs=None, driver: str | None = None, overwrite=False):
    """Write contour lines to their own file (``.shp .geojson .json .fgb``; or ``.gpkg``).

    Returns ``{"driver", "features", "path"}``.
    """
    from tinbuild.io.write.atomic import atomic_output
    from tinbuild.io.write.vector_out import _pyogrio_write, resolve_driver

    driver = resolve_driver(path, driver)
    if driver == "GPKG":
        name, wkb, columns, gtype = contour_layer(contours)
        with atomic_output(path, overwrite=overwrite) as target:
            _pyogrio_write(
                target.tmp,
                name,
                wkb,
                columns,
                gtype,
                _crs_wkt(crs),
                False,
                "GPKG",
                dataset_options={"VERSION": "1.3"},
            )
    else:
        with contours_file(path, contours, crs=crs, driver=driver, overwrite=overwrite):
            pass
    return {"driver": driver, "features": len(contours), "path": os.fspath(path)}
