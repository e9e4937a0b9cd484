"""Lines and areas from vector files: breaklines (:func:`read_lines`), the ``--clip``
area (:func:`read_clip_polygons`) and polygons with attributes (:func:`read_polygons`: the
water of ``--flatten``, the ``--volume-areas``).

Only the reading lives here (pyogrio, fiona, shapely); what is done with the geometry is
:mod:`tinbuild.breaklines` and :mod:`tinbuild.trim`.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from dataclasses import field as dc_field

import fiona
import numpy as np
import pyogrio
import shapely
from pyproj import CRS
from shapely.geometry import shape

from tinbuild.breaklines import LineSet
from tinbuild.errors import InputError
from tinbuild.io.read.points import first_line
from tinbuild.trim import clip_area

_LINE_TYPES = (1, 2, 5)  # LineString, LinearRing, MultiLineString (shapely type ids)
_ONE_LAYER = (".geojson", ".geojsonl", ".geojsons", ".shp", ".fgb")  # formats of one layer


def read_lines(path, kind: str = "hard") -> LineSet:
    """Read the LineString / MultiLineString features of a vector file (pyogrio + shapely).

    Raises InputError for a missing or unreadable file, a file without lines, features that are
    not lines (polygons are refused: an area boundary goes to ``--clip``), or non-finite
    coordinates."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputError(f"breakline file not found: {path}")
    try:
        # (a GeoJSON, a shapefile, a FlatGeobuf hold one layer: listing it would parse a
        # GeoJSON twice, 0.3 s for 80,000 features)
        one = os.path.splitext(path)[1].lower() in _ONE_LAYER
        layers = () if one else pyogrio.list_layers(path)
        layer = None
        warn = []
        if len(layers) > 1:
            lines_layers = [str(n) for n, g in layers if g and "line" in str(g).lower()]
            if not lines_layers:
                raise InputError(f"breakline file {path}: none of its layers holds lines")
            layer = lines_layers[0]
            if len(lines_layers) > 1:
                warn.append(
                    f"breakline file {path} has {len(lines_layers)} line layers; using the "
                    f"first, {layer!r}"
                )
        meta, _, wkb, _ = pyogrio.raw.read(path, layer=layer, columns=[])
        n_features = (
            len(wkb)
            if wkb is not None
            else int(pyogrio.read_info(path, layer=layer).get("features", 0) or 0)
        )
    except InputError:
        raise
    except Exception as exc:
        raise InputError(f"cannot read breakline file {path}: {first_line(exc)}") from None
    geoms = shapely.from_wkb(wkb) if wkb is not None and len(wkb) else np.empty(0, object)
    geoms = geoms[~shapely.is_missing(geoms)] if geoms.size else geoms
    if geoms.size:
        geoms = geoms[~shapely.is_empty(geoms)]
    if geoms.size == 0:
        if n_features:
            raise InputError(
                f"breakline file {path} has no lines: none of its {n_features} features has "
                "a geometry"
            )
        raise InputError(f"breakline file {path} has no lines (it is empty)")
    types = shapely.get_type_id(geoms)
    bad = ~np.isin(types, _LINE_TYPES)
    if bad.any():
        i = int(np.argmax(bad))
        name = shapely.GeometryType(int(types[i])).name.lower()
        hint = " (an area's boundary goes to --clip)" if "polygon" in name else ""
        raise InputError(
            f"breakline file {path}: feature {i} is a {name}; breaklines must be lines{hint}",
            param="breaklines" if kind == "hard" else "soft_breaklines",
        )
    parts = shapely.get_parts(geoms)
    parts = parts[~shapely.is_empty(parts)]
    has_z = np.asarray(shapely.has_z(parts), bool)
    coords, owner = shapely.get_coordinates(parts, include_z=True, return_index=True)
    if not np.isfinite(coords[:, :2]).all():
        raise InputError(f"breakline file {path}: a line has a non-finite coordinate")
    zbad = has_z[owner] & ~np.isfinite(coords[:, 2])
    if zbad.any():
        raise InputError(f"breakline file {path}: a line has a non-finite z")
    # the lines as views of the coordinates (np.split's own loop: 0.3 s for 80,000 lines)
    ends = np.r_[np.flatnonzero(np.diff(owner)) + 1, len(coords)].tolist()
    lines = [coords[a:b] for a, b in zip([0, *ends[:-1]], ends, strict=True)]
    crs = None
    crs_text = meta.get("crs") if isinstance(meta, dict) else None
    if crs_text:
        crs = CRS.from_user_input(crs_text)
    return LineSet(path=path, kind=kind, lines=lines, has_z=has_z, crs=crs, warnings=warn)


def read_clip_polygons(path, layer=None):
    """Read the clip area from a vector file that fiona can open.

    Parameters
    ----------
    path : str or path-like
    layer : str or int, optional
        Layer of a multi-layer source (GeoPackage); default the first (with a warning when
        there are several).

    Returns
    -------
    (area, crs)
        ``area`` the union of the file's Polygon / MultiPolygon features as one 2D shapely
        geometry; ``crs`` a ``pyproj.CRS``, or None when the file has none.

    Raises InputError for a missing or unreadable file and for a file with no polygons (point
    or line features are refused, not skipped: a clip must be an area). Invalid polygons are
    repaired with ``shapely.make_valid``, keeping the polygonal part, with a warning.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputError(f"clip file not found: {path}")
    try:
        if layer is None:
            layers = fiona.listlayers(path)
            if len(layers) > 1:
                warnings.warn(
                    f"clip file {path} has {len(layers)} layers; using the first, {layers[0]!r}",
                    stacklevel=2,
                )
        with fiona.open(path, layer=layer) as src:
            crs_wkt = src.crs_wkt
            geoms = []
            for i, feature in enumerate(src):
                if feature.geometry is None:
                    continue
                g = shape(feature.geometry)
                if g.is_empty:
                    continue
                if g.geom_type not in ("Polygon", "MultiPolygon"):
                    raise InputError(
                        f"clip file {path}: feature {i} is a {g.geom_type}, "
                        "the clip area must be polygons"
                    )
                geoms.append(g)
    except InputError:
        raise
    except Exception as exc:  # fiona's DriverError, ValueError on a bad layer, ...
        raise InputError(f"cannot read clip file {path}: {first_line(exc)}") from None
    if not geoms:
        raise InputError(f"clip file {path} has no polygons")
    geoms = np.asarray(geoms, dtype=object)
    invalid = ~shapely.is_valid(geoms)
    if invalid.any():
        reason = shapely.is_valid_reason(geoms[invalid][0])
        warnings.warn(
            f"clip file {path}: {int(invalid.sum())} invalid polygon(s) repaired ({reason})",
            stacklevel=2,
        )
        fixed = shapely.make_valid(geoms[invalid])
        geoms[invalid] = [
            shapely.union_all(
                [p for p in shapely.get_parts(f) if p.geom_type in ("Polygon", "MultiPolygon")]
            )
            for f in fixed
        ]
    area = clip_area(geoms)
    crs = None
    if crs_wkt:
        crs = CRS.from_wkt(crs_wkt)
    return area, crs


_POLYGON_TYPES = (3, 6)  # Polygon, MultiPolygon (shapely type ids)


@dataclass
class PolygonSet:
    """The polygons of one file (``--flatten``, ``--volume-areas``): 2D (Multi)Polygons, the
    feature number of each (0-based, in the file's order, features without geometry
    counted), ``levels`` (the ``field``'s values as floats, or None), ``attributes`` (a dict
    per polygon, when asked for) and the file's CRS."""

    path: str
    geoms: np.ndarray
    features: np.ndarray
    levels: np.ndarray | None = None
    attributes: list | None = None
    crs: object = None
    warnings: list = dc_field(default_factory=list)


def read_polygons(path, param: str, *, field=None, attributes=False) -> PolygonSet:
    """Read the Polygon / MultiPolygon features of a vector file (pyogrio + shapely).

    ``param`` is the parameter the file was given to (``"flatten"``, ``"volume_areas"``): the
    messages name it. ``field``: an attribute whose values are read as numbers (``--flatten-z``);
    ``attributes``: keep every feature's attributes. Raises :class:`InputError` for an unreadable
    file, a file without polygons, a feature that is not a polygon (a line or point file given
    by mistake), a ``field`` that does not exist or a value in it that is not a number.
    Invalid polygons are repaired (``shapely.make_valid``, the polygonal part) with a warning;
    z is dropped (a level comes from ``field`` or from the ground).
    """
    from tinbuild.errors import opt

    path = os.fspath(path)
    what = f"{opt(param)} {path}"
    if not os.path.exists(path):
        raise InputError(f"{opt(param)} file not found: {path}", param=param)
    warn = []
    try:
        layers = pyogrio.list_layers(path)
        layer = None
        if len(layers) > 1:
            found = [str(n) for n, g in layers if g and "polygon" in str(g).lower()]
            if not found:
                raise InputError(f"{what}: none of its layers holds polygons", param=param)
            layer = found[0]
            if len(found) > 1:
                warn.append(f"{what} has {len(found)} polygon layers; using the first, {layer!r}")
        meta, _, wkb, values = pyogrio.raw.read(path, layer=layer)
    except InputError:
        raise
    except Exception as exc:
        raise InputError(f"cannot read {what}: {first_line(exc)}", param=param) from None
    names = [str(n) for n in meta.get("fields", [])]
    column = None if field is None else _field_column(what, names, field, param)
    geoms = shapely.from_wkb(wkb) if wkb is not None and len(wkb) else np.empty(0, object)
    present = np.flatnonzero(~shapely.is_missing(geoms) & ~shapely.is_empty(geoms))
    if not present.size:
        raise InputError(f"{what} has no polygons", param=param)
    types = shapely.get_type_id(geoms[present])
    bad = ~np.isin(types, _POLYGON_TYPES)
    if bad.any():
        i = int(present[np.argmax(bad)])
        name = shapely.GeometryType(int(types[np.argmax(bad)])).name.lower()
        raise InputError(f"{what}: feature {i} is a {name}, not a polygon", param=param)
    geoms = shapely.force_2d(geoms[present])
    geoms = _repaired(geoms, what, warn)
    levels = None
    if column is not None:
        levels = _numbers(what, field, values[column][present], present, param)
    rows = None
    if attributes:
        rows = [{n: _plain(values[k][i]) for k, n in enumerate(names)} for i in present]
    crs_text = meta.get("crs") if isinstance(meta, dict) else None
    crs = CRS.from_user_input(crs_text) if crs_text else None
    return PolygonSet(path=path, geoms=geoms, features=present, levels=levels, attributes=rows,
                      crs=crs, warnings=warn)  # fmt: skip


def _field_column(what: str, names: list, field: str, param: str) -> int:
    """The column of ``field``: its exact name, else the one name equal but for case."""
    if field in names:
        return names.index(field)
    same = [k for k, n in enumerate(names) if n.lower() == field.lower()]
    if len(same) == 1:
        return same[0]
    listed = ", ".join(names) if names else "none"
    raise InputError(f"{what} has no attribute {field!r} (its attributes: {listed})",
                     param="flatten_z" if param == "flatten" else param)  # fmt: skip


def _numbers(what: str, field: str, column, rows, param: str) -> np.ndarray:
    """The values of ``field`` as finite floats; text must read as a number."""
    out = np.empty(len(column))
    for k, value in enumerate(column):
        try:
            number = float(value)
        except (TypeError, ValueError):
            number = None
        if number is None or not np.isfinite(number):
            shown = "NULL" if value is None else repr(_plain(value))
            raise InputError(
                f"{what}: feature {int(rows[k])} has {field} = {shown}, not a number (a level)",
                param="flatten_z" if param == "flatten" else param,
            )
        out[k] = number
    return out


def _plain(value):
    """A field's value as a plain Python value (numpy scalars, bytes)."""
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if hasattr(value, "item"):
        return value.item()
    return value


def _repaired(geoms, what: str, warn: list) -> np.ndarray:
    invalid = ~shapely.is_valid(geoms)
    if not invalid.any():
        return geoms
    reason = shapely.is_valid_reason(geoms[invalid][0])
    warn.append(f"{what}: {int(invalid.sum())} invalid polygon(s) repaired ({reason})")
    fixed = shapely.make_valid(geoms[invalid])
    geoms = geoms.copy()
    geoms[invalid] = [
        shapely.union_all(
            [p for p in shapely.get_parts(f) if p.geom_type in ("Polygon", "MultiPolygon")]
        )
        for f in fixed
    ]
    return geoms
