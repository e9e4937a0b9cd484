"""Vector points (.shp .gpkg .geojson .fgb) via fiona: z from the geometry or an attribute.

Point and MultiPoint layers only (each part of a MultiPoint is one row). The layer CRS is used.
A feature without geometry or without a usable z is a bad row: an InputError naming the feature,
or counted with ``skip_bad_rows``.

fiona hands out one Python object per feature (about 60,000 points a second here), so the data
are first read with pyogrio's vectorised reader and shapely 2 (about 6x faster). Whenever that
fast path meets anything unusual (a null or non-point geometry, a missing z, a bad attribute) it
gives up and the per-feature fiona loop produces the precise messages.
"""

from __future__ import annotations

import math

import numpy as np

from tinbuild.crs import parse_crs
from tinbuild.errors import CRSError, InputError
from tinbuild.io.read.points import COORD_LIMIT, FilePoints, all_usable, first_line

_POINT_TYPES = {"Point", "MultiPoint"}


def _choose_layer(path: str, wanted: str | None = None) -> str | None:
    """The layer to read: ``wanted`` (``--layer``), else the file's only point layer."""
    import fiona

    try:
        layers = fiona.listlayers(path)
    except Exception as exc:  # fiona raises DriverError and friends
        raise InputError(f"{path}: not a readable vector file ({first_line(exc)})") from None
    if wanted is not None:
        if wanted not in layers:
            raise InputError(
                f"{path}: no layer named {wanted!r} (layers: {', '.join(layers) or 'none'})",
                param="layer",
            )
        return wanted
    if len(layers) <= 1:
        return layers[0] if layers else None
    point_layers = []
    for name in layers:
        with fiona.open(path, layer=name) as src:
            if _base_type(src.schema.get("geometry")) in _POINT_TYPES:
                point_layers.append(name)
    if len(point_layers) == 1:
        return point_layers[0]
    if point_layers:
        raise InputError(
            f"{path}: {len(point_layers)} of its layers hold points "
            f"({', '.join(point_layers)}); name one with --layer",
            param="layer",
        )
    raise InputError(
        f"{path}: none of its layers ({', '.join(layers)}) hold points; "
        f"a TIN is built from Point or MultiPoint layers"
    )


def _base_type(gtype) -> str:
    if not gtype:
        return "Unknown"
    return str(gtype).replace("3D ", "").replace("Measured ", "").strip()


def _as_float(value) -> float | None:
    if value is None or isinstance(value, bool):
        return None
    try:
        out = float(value)
    except (TypeError, ValueError):
        return None
    return out if math.isfinite(out) else None


def _read_fast(path: str, layer: str | None, z_field: str | None,
               value_field: str | None = None) -> np.ndarray | None:  # fmt: skip
    """All points as (N, 3) via pyogrio + shapely (with ``value_field``: (N, 4), that attribute
    last), or None if anything needs the slow path."""
    try:
        import pyogrio
        import shapely
    except ImportError:  # pragma: no cover - both are dependencies
        return None
    try:
        columns = list(dict.fromkeys(f for f in (z_field, value_field) if f))
        _, _, wkb, field_data = pyogrio.raw.read(path, layer=layer, columns=columns)
    except Exception:
        return None
    if wkb is None or len(wkb) == 0 or any(g is None for g in wkb):
        return None
    geoms = shapely.from_wkb(wkb)
    types = shapely.get_type_id(geoms)
    if not np.isin(types, (0, 4)).all():  # Point, MultiPoint
        return None
    if (types == 4).any():
        parts, owner = shapely.get_parts(geoms, return_index=True)
        if np.unique(owner).shape[0] != geoms.shape[0]:  # an empty MultiPoint
            return None
    else:
        parts, owner = geoms, np.arange(geoms.shape[0])
    if shapely.is_empty(parts).any():
        return None
    attributes = [_float_column(data) for data in field_data]
    if any(a is None for a in attributes):
        return None
    if z_field is None:
        if not shapely.has_z(parts).all():
            return None
        xyz = shapely.get_coordinates(parts, include_z=True)
    else:
        xyz = np.column_stack([shapely.get_coordinates(parts), attributes[0][owner]])
    if xyz.shape[0] != parts.shape[0] or not all_usable(xyz):
        return None
    if value_field is not None:
        values = attributes[-1][owner]
        if not np.isfinite(values).all():
            return None
        xyz = np.column_stack([xyz, values])
    return np.ascontiguousarray(xyz, dtype=np.float64)


def _float_column(data) -> np.ndarray | None:
    """An attribute's values as float64, or None when one is null or not a number."""
    try:
        values = np.asarray(data, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if np.ma.isMaskedArray(data) and np.ma.getmaskarray(data).any():
        return None
    return values


def _z_field(src, path: str, z, value=None) -> tuple[list[str], str | None, str | None]:
    """(the layer's attribute names, the one ``z`` names or None, the one ``value`` names or
    None); a layer of other geometries than points is an error."""
    schema_type = _base_type(src.schema.get("geometry"))
    if schema_type not in _POINT_TYPES and schema_type not in ("Unknown", "Any", "None"):
        raise InputError(
            f"{path}: the layer holds {schema_type} geometries, not points; "
            f"a TIN is built from Point or MultiPoint layers"
        )
    fields = list(src.schema.get("properties", {}))
    return fields, _attribute(fields, z, path, "z"), _attribute(fields, value, path, "value")


def _attribute(fields: list[str], wanted, path: str, param: str) -> str | None:
    """The attribute ``wanted`` names (case-insensitively), or None when not given."""
    if wanted is None:
        return None
    wanted = str(wanted).strip()
    lowered = {f.lower(): f for f in fields}
    if wanted.lower() not in lowered:
        raise InputError(
            f"{path}: no attribute named {wanted!r} for --{param} "
            f"(attributes: {', '.join(fields) or 'none'})",
            param=param,
        )
    return lowered[wanted.lower()]


def _point_row(part, number: int, zval):
    """(row, None) for one point of feature ``number``, or (None, why it is bad)."""
    if part is None or len(part) < 2:
        return None, f"feature {number}: an empty point"
    px, py = _as_float(part[0]), _as_float(part[1])
    if px is None or py is None:
        return None, f"feature {number}: coordinates {tuple(part)!r} are not finite"
    if abs(px) > COORD_LIMIT or abs(py) > COORD_LIMIT:
        return None, (
            f"feature {number}: coordinates {(px, py)!r} lie beyond +-{COORD_LIMIT:g} "
            f"(their differences would overflow)"
        )
    if zval is not None:
        return (px, py, zval), None
    if len(part) >= 3:
        pz = _as_float(part[2])
        if pz is None:
            return None, f"feature {number}: z {part[2]!r} is not a finite number"
        return (px, py, pz), None
    return None, f"feature {number}: the point has no z"


def _attribute_value(feat, number: int, field: str):
    """(the attribute as a finite float, None) or (None, why it is bad)."""
    value = _as_float(feat.properties.get(field))
    if value is None:
        raw = feat.properties.get(field)
        return None, f"feature {number}: attribute {field!r} = {raw!r} is not a finite number"
    return value, None


def _feature_rows(feat, number: int, path: str, z_field: str | None, value_field=None):
    """(rows, None) of one feature (with ``value_field``: that attribute last in each row), or
    (None, why it is bad)."""
    geom = feat.geometry
    if geom is None:
        return None, f"feature {number}: no geometry"
    if geom.type not in _POINT_TYPES:
        raise InputError(
            f"{path}: feature {number} is a {geom.type}, not a point; "
            f"a TIN is built from Point or MultiPoint layers"
        )
    parts = [geom.coordinates] if geom.type == "Point" else list(geom.coordinates)
    zval = extra = None
    if z_field is not None:
        zval, reason = _attribute_value(feat, number, z_field)
        if reason is not None:
            return None, reason
    if value_field is not None:
        extra, reason = _attribute_value(feat, number, value_field)
        if reason is not None:
            return None, reason
    rows = []
    for part in parts:
        row, reason = _point_row(part, number, zval)
        if reason is not None:
            return None, reason
        rows.append(row if extra is None else (*row, extra))
    if not rows:
        return None, f"feature {number}: an empty MultiPoint"
    return rows, None


def _read_features(src, path: str, z_field: str | None, value_field=None):
    """The slow path, feature by feature: (rows, bad-feature reasons, how many lack a z)."""
    rows: list[tuple[float, float, float]] = []
    bad: list[str] = []
    missing_z = 0
    for number, feat in enumerate(src, start=1):
        feature_rows, reason = _feature_rows(feat, number, path, z_field, value_field)
        if reason is None:
            rows.extend(feature_rows)
            continue
        bad.append(reason)
        missing_z += reason.endswith("the point has no z")
    return rows, bad, missing_z


def _open_layer(path: str, layer: str | None, z, value=None):
    """(fields, crs_wkt, fast xyz or None, rows, bad, missing_z, value_field) of the layer; any
    failure of the driver is one InputError (a binary file that GDAL took for CSV gives
    UnicodeDecodeError on the attribute names, for one)."""
    import fiona

    try:
        src = fiona.open(path, layer=layer) if layer is not None else fiona.open(path)
    except Exception as exc:
        raise InputError(f"{path}: not a readable vector file ({first_line(exc)})") from None
    try:
        with src:
            fields, z_field, value_field = _z_field(src, path, z, value)
            crs_wkt = src.crs_wkt
            fast = _read_fast(path, layer, z_field, value_field)
            rows, bad, missing_z = (
                ([], [], 0) if fast is not None else _read_features(src, path, z_field, value_field)
            )
    except InputError:
        raise
    except UnicodeDecodeError as exc:
        raise InputError(
            f"cannot read {path} as vector points: its text is not {exc.encoding.upper()} "
            f"(a binary file, or another encoding)"
        ) from None
    except Exception as exc:
        raise InputError(f"cannot read {path} as vector points: {first_line(exc)}") from None
    return fields, crs_wkt, fast, rows, bad, missing_z, value_field


def read_vector(path: str, *, x=None, y=None, z=None, skip_bad_rows=False, layer=None,
                value=None):  # fmt: skip
    """Read one point layer (``layer``, or the file's only one) into a FilePoints (``value``: an
    attribute read into ``FilePoints.value``; a feature where it is not a number is a bad
    row)."""
    warnings: list[str] = []
    if x is not None or y is not None:
        warnings.append(
            f"{path}: --x/--y are ignored for vector points (x, y come from the geometry)"
        )
    layer = _choose_layer(path, layer)
    fields, crs_wkt, fast, rows, bad, missing_z, value_field = _open_layer(path, layer, z, value)

    if missing_z and not rows:
        candidates = ", ".join(fields) if fields else "none"
        raise InputError(
            f"{path}: the points are 2D (no z in the geometry) and no z attribute was given; "
            f"pass --z FIELD (attributes: {candidates})",
            param="z",
        )
    if bad:
        if not skip_bad_rows:
            more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
            raise InputError(
                f"{path}, {bad[0]}{more}; use --skip-bad-rows to skip such features",
                param="skip_bad_rows",
            )
        warnings.append(f"{path}: skipped {len(bad)} bad feature(s): {'; '.join(bad[:3])}")
    if fast is None and not rows:
        raise InputError(f"{path}: the layer holds no usable points")

    crs = None
    problem = None
    if crs_wkt:
        try:
            crs = parse_crs(crs_wkt, what=f"{path} layer CRS")
        except CRSError as exc:
            problem = str(exc)
    width = 3 if value_field is None else 4
    xyz = fast if fast is not None else np.array(rows, dtype=np.float64).reshape(-1, width)
    values = None
    if value_field is not None:
        xyz, values = np.ascontiguousarray(xyz[:, :3]), np.ascontiguousarray(xyz[:, 3])
    return FilePoints(xyz=xyz, crs=crs, crs_problem=problem, warnings=warnings,
                      n_bad_rows=len(bad), n_filtered=0, value=values,
                      value_field=value_field)  # fmt: skip
