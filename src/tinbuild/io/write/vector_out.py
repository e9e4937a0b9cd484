"""Vector TIN writers: shapefile, GeoPackage, GeoJSON, FlatGeobuf.

:func:`write_tin` writes the triangles of a :class:`~tinbuild.tin.Tin` (those that the
boundary-control mask ``keep`` keeps) with the attributes of :mod:`tinbuild.attributes`:

* ``.shp``: one PolygonZ per triangle, the ring clockwise as the shapefile format requires,
  written by the vectorised writer of :mod:`tinbuild.io.write.shapefile` (byte-identical to what
  GDAL writes for the same data and field widths, at about a million triangles a second).
  ``.prj`` in ESRI WKT, ``.cpg`` UTF-8. A shapefile that would pass the 2 GB limit is refused
  before anything is written.
* ``.gpkg``: layers ``triangles``, ``nodes`` (PointZ, ``input_id`` the input row),
  ``edges`` (LineStringZ, ``left`` / ``right`` triangle ids) and ``hull`` (PolygonZ of the
  area covered: the convex hull, or for a trimmed TIN the union of the kept triangles, one
  feature per connected piece). GDAL (pyogrio) creates the layers and writes the hull;
  :mod:`tinbuild.io.write.gpkg` writes the rows of the three big layers straight into the SQLite
  file (the same rows, byte for byte, as GDAL writes them, and their R-tree indexes).
  With ``styles``, the QGIS style of each layer goes into the table ``layer_styles``
  (:func:`_write_layer_styles`), where QGIS finds a layer's default style.
* ``.geojson`` / ``.json`` and ``.fgb``: the triangles layer, through pyogrio.

Outside the shapefile, rings are counter-clockwise (exterior) as RFC 7946 and the OGC simple
features convention have them. Triangle ids are the Tin's own; a neighbour (or an edge side)
that was trimmed away is -1. Every output is written atomically (:mod:`tinbuild.io.write.atomic`).
"""

from __future__ import annotations

import os
import time

import numpy as np

from tinbuild import formats
from tinbuild._jit import jit
from tinbuild.errors import InputError, OutputError

__all__ = ["DRIVERS", "EXTENSIONS", "LAYER_STYLES", "resolve_driver", "write_tin"]

EXTENSIONS = {e: d for e, (kind, d) in formats.OUTPUT_EXTENSIONS.items() if kind == "vector"}
"""Output extension (lower case) -> GDAL driver (from :mod:`tinbuild.formats`)."""

DRIVERS = {**formats.drivers_of("vector"), **formats.DRIVER_ALIASES}
"""Accepted ``driver=`` names (case-insensitive) -> GDAL driver."""

SHAPEFILE_SIDECARS = formats.SHAPEFILE_SIDECARS

EDGE_CONSTRAINTS = ("none", "hard", "soft")
"""The edges layer's ``constraint`` values, by the TIN's edge constraint code 0, 1, 2."""

LAYER_STYLES = "layer_styles"
"""The GeoPackage table of QGIS layer styles (QGIS applies a layer's ``useAsDefault`` row)."""


def resolve_driver(path, driver: str | None = None) -> str:
    """The GDAL driver for ``path``: ``driver`` if given, else from the extension."""
    return formats.library_driver(path, driver, "vector", "vector driver")


# --------------------------------------------------------------------------------------------
# selection of the triangles to write


def _has_z(tin) -> bool:
    has_z = getattr(tin, "has_z", None)
    if has_z is None:
        has_z = not np.isnan(tin.points[:, 2]).all()
    return bool(has_z)


def _selection(tin, keep):
    """(ids, triangles, neighbours with trimmed ones -1, keep mask) of the triangles written."""
    n_tri = len(tin.triangles)
    neighbors = np.asarray(tin.neighbors)
    if keep is None:
        return np.arange(n_tri, dtype=np.int32), np.asarray(tin.triangles), neighbors, None
    keep = np.asarray(keep)
    if keep.dtype != np.bool_ or keep.shape != (n_tri,):
        raise InputError(
            f"keep must be a boolean mask of shape ({n_tri},), got {keep.dtype} {keep.shape}"
        )
    ids = np.flatnonzero(keep).astype(np.int32)
    nb = neighbors[ids]
    valid = nb >= 0
    gone = np.zeros(nb.shape, dtype=bool)
    gone[valid] = ~keep[nb[valid]]
    nb = np.where(gone, -1, nb).astype(np.int32)
    return ids, np.asarray(tin.triangles)[ids], nb, keep


# --------------------------------------------------------------------------------------------
# WKB (ISO, little-endian), built as whole arrays


def _wkb_objects(records: np.ndarray) -> np.ndarray:
    """An object array of one ``bytes`` per record of a fixed-size structured array."""
    size = records.dtype.itemsize
    buffer = records.tobytes()
    out = np.empty(len(records), dtype=object)
    out[:] = [buffer[i : i + size] for i in range(0, len(buffer), size)]
    return out


def _polygon_wkb(points, triangles, has_z: bool) -> np.ndarray:
    """WKB of each triangle as a closed CCW Polygon (Z), one ``bytes`` each."""
    return _wkb_objects(_polygon_records(points, triangles, has_z))


def _polygon_records(points, triangles, has_z: bool) -> np.ndarray:
    """WKB of each triangle as a closed CCW Polygon (Z), as a structured array."""
    dim = 3 if has_z else 2
    dtype = np.dtype(
        [("order", "u1"), ("type", "<u4"), ("rings", "<u4"), ("n", "<u4"), ("xyz", "<f8", (4, dim))]
    )
    rec = np.empty(len(triangles), dtype=dtype)
    rec["order"] = 1
    rec["type"] = 1003 if has_z else 3
    rec["rings"] = 1
    rec["n"] = 4
    rec["xyz"] = points[np.asarray(triangles)[:, (0, 1, 2, 0)], :dim]
    return rec


# --------------------------------------------------------------------------------------------
# the area covered (hull layer)


@jit
def _boundary_rings(triangles, neighbors, keep):
    """Walk the boundary of the kept triangles into closed rings.

    triangles (T, 3) int32 CCW; neighbors (T, 3) int32 with -1 across every side whose other
    triangle is missing or not kept; keep (T,) bool. A boundary side is a side of a kept
    triangle with -1 across; it runs with the kept area on its left. From the end vertex v of
    a side the walk turns through the kept fan around v until the next boundary side, so a
    vertex where two pieces touch is left by the right side and every ring is simple.

    Returns (vertices, starts): the ring vertex ids (each ring not repeated at its end) and
    the start of each ring in ``vertices`` with a final sentinel. Rings with the area on their
    left (CCW) are shells, CW ones are holes.
    """
    t_count = triangles.shape[0]
    visited = np.zeros((t_count, 3), dtype=np.bool_)
    n_boundary = 0
    for t in range(t_count):
        if keep[t]:
            for k in range(3):
                if neighbors[t, k] < 0:
                    n_boundary += 1
    vertices = np.empty(n_boundary, dtype=np.int64)
    starts = np.empty(n_boundary + 1, dtype=np.int64)
    n_v = 0
    n_r = 0
    for t0 in range(t_count):
        if not keep[t0]:
            continue
        for k0 in range(3):
            if neighbors[t0, k0] >= 0 or visited[t0, k0]:
                continue
            starts[n_r] = n_v
            n_r += 1
            t = t0
            k = k0
            while not visited[t, k]:
                visited[t, k] = True
                vertices[n_v] = triangles[t, k]
                n_v += 1
                # turn around v = end of side k until the next boundary side
                side = (k + 1) % 3
                while neighbors[t, side] >= 0:
                    w = triangles[t, (side + 1) % 3]
                    t2 = neighbors[t, side]
                    j = 0
                    while triangles[t2, j] != w:
                        j += 1
                    t = t2
                    side = (j + 1) % 3
                k = side
    starts[n_r] = n_v
    return vertices, starts[: n_r + 1]


def _signed_area(xy: np.ndarray) -> float:
    """The ring's signed area (> 0: counter-clockwise), from coordinates relative to
    its first vertex (absolute map coordinates would cancel a small triangle's area away);
    where that rounds to 0, the sign of the exact orientation at the ring's lowest vertex (a
    convex corner)."""
    from tinbuild.kernels.predicates import orient2d

    rel = xy - xy[0]
    x, y = rel[:, 0], rel[:, 1]
    area = 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
    if area != 0.0 or len(xy) < 3:
        return area
    k = int(np.lexsort((xy[:, 1], xy[:, 0]))[0])
    p, q, r = xy[k - 1], xy[k], xy[(k + 1) % len(xy)]
    return float(orient2d(p[0], p[1], q[0], q[1], r[0], r[1]))


def _hull_polygons(tin, keep, has_z: bool):
    """Shapely polygons of the area covered by the (kept) triangles."""
    import shapely

    dim = 3 if has_z else 2
    points = tin.points
    if keep is None:
        ring = np.asarray(tin.hull_table)[:, 1]
        coords = points[np.append(ring, ring[0]), :dim]
        return [shapely.Polygon(coords)]
    nb = np.asarray(tin.neighbors).copy()
    valid = nb >= 0
    gone = np.zeros(nb.shape, dtype=bool)
    gone[valid] = ~keep[nb[valid]]
    nb[gone] = -1
    vertices, starts = _boundary_rings(
        np.ascontiguousarray(tin.triangles, dtype=np.int32),
        np.ascontiguousarray(nb, dtype=np.int32),
        np.ascontiguousarray(keep, dtype=np.bool_),
    )
    shells, holes = [], []
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        ids = vertices[a:b]
        coords = points[np.append(ids, ids[0]), :dim]
        (shells if _signed_area(coords[:-1, :2]) > 0 else holes).append(coords)
    if not holes:
        return [shapely.Polygon(c) for c in shells]
    shell_polys = [shapely.Polygon(c) for c in shells]
    inside = [shapely.Polygon(c).point_on_surface() for c in holes]
    tree = shapely.STRtree(shell_polys)
    owners: list[list[np.ndarray]] = [[] for _ in shells]
    areas = shapely.area(np.array(shell_polys, dtype=object))
    for hole, probe in zip(holes, inside, strict=True):
        candidates = tree.query(probe, predicate="within")
        if len(candidates) == 0:  # cannot happen for a proper boundary; keep nothing unowned
            raise OutputError("internal error: a hole of the trimmed TIN lies in no shell")
        owner = candidates[np.argmin(areas[candidates])]
        owners[owner].append(hole)
    return [shapely.Polygon(s, owners[i]) for i, s in enumerate(shells)]


# --------------------------------------------------------------------------------------------
# layers


def _triangle_columns(tin, ids, triangles, neighbors):
    from tinbuild.attributes import attribute_table

    return attribute_table(tin.points, triangles, neighbors, ids)


def _triangle_column_chunks(tin, ids, triangles, neighbors):
    """The triangles layer's columns as ``columns(i0, i1)`` -> those of rows ``i0:i1``: the
    GeoPackage writer computes them chunk by chunk (each value is of its own triangle only, so
    the rows are those of :func:`_triangle_columns`), never the whole table at once."""
    from tinbuild.attributes import attribute_table

    points = tin.points

    def columns(i0, i1):
        return attribute_table(points, triangles[i0:i1], neighbors[i0:i1], ids[i0:i1])

    return columns


def value_description(value: str | None) -> str | None:
    """The triangles layer's description when its attributes are of a ``--value``."""
    if value is None:
        return None
    return (f"tinbuild TIN: z_min, z_max, z_mean, slope and aspect are of the value {value!r} "
            "(--value); the geometry's z is the elevation")  # fmt: skip


def _edge_layer(tin, keep):
    """(segments (E', 2), columns) of the edges to write; ``columns(i0, i1)`` -> the columns
    of rows ``i0:i1`` (see :func:`tinbuild.io.write.gpkg.append_rows`)."""
    edges = np.asarray(tin.edge_table)
    left = edges[:, 2].astype(np.int32)
    right = edges[:, 3].astype(np.int32)
    if keep is not None:
        left_kept = (left >= 0) & keep[np.maximum(left, 0)]
        right_kept = (right >= 0) & keep[np.maximum(right, 0)]
        rows = np.flatnonzero(left_kept | right_kept)
        left = np.where(left_kept, left, -1)[rows]
        right = np.where(right_kept, right, -1)[rows]
    else:
        rows = np.arange(len(edges))
    names = np.array(EDGE_CONSTRAINTS)
    constraint = getattr(tin, "edge_constraint", None)
    code = np.zeros(len(rows), np.uint8) if constraint is None else np.asarray(constraint)[rows]
    ids = rows.astype(np.int32)

    def columns(i0, i1):  # the constraint texts chunk by chunk (16 bytes an edge whole)
        return {
            "id": ids[i0:i1],
            "left": left[i0:i1],
            "right": right[i0:i1],
            "constraint": names[code[i0:i1]],
        }

    return edges[rows, :2], columns


def _node_layer(tin, triangles):
    n = len(tin.points)
    used = np.zeros(n, dtype=bool)
    used[np.asarray(triangles).ravel()] = True
    rows = np.flatnonzero(used) if not used.all() else np.arange(n)
    columns = {
        "id": rows.astype(np.int32),
        "input_id": np.asarray(tin.input_index)[rows].astype(np.int64),
    }
    return rows, columns


# --------------------------------------------------------------------------------------------


def _pyogrio_write(
    path,
    layer,
    geometry,
    columns,
    geometry_type,
    crs_wkt,
    append,
    driver,
    layer_options=None,
    dataset_options=None,
):
    import warnings

    import pyogrio.raw

    with warnings.catch_warnings():
        # "crs was not provided": a TIN without a CRS is written without one, on purpose.
        warnings.filterwarnings("ignore", message=".*crs.*not provided", category=UserWarning)
        pyogrio.raw.write(
            os.fspath(path),
            geometry,
            list(columns.values()),
            list(columns.keys()),
            layer=layer,
            driver=driver,
            geometry_type=geometry_type,
            crs=crs_wkt,
            append=append,
            promote_to_multi=False,
            layer_options=layer_options,
            dataset_options=dataset_options,
        )


def _write_gpkg(
    path,
    tin,
    triangles,
    columns,
    keep,
    has_z,
    crs_wkt,
    overwrite,
    seconds,
    features,
    progress,
    extra_layers=(),
    styles=None,
    description=None,
):
    """The four GeoPackage layers: GDAL makes them, :mod:`tinbuild.io.write.gpkg` fills the big
    ones.

    ``extra_layers``: further ``(name, wkb, columns, geometry_type)`` layers written by GDAL
    into the same file, inside the same atomic write (the contours); ``styles``: layer name ->
    QGIS style (``.qml`` text), into ``layer_styles`` inside the same atomic write."""
    from tinbuild.io.write import gpkg
    from tinbuild.io.write.atomic import atomic_output

    dim = 3 if has_z else 2
    z = " Z" if has_z else ""
    points = tin.points
    segments, edge_columns = _edge_layer(tin, keep)
    node_rows, node_columns = _node_layer(tin, triangles)
    bulk = [
        ("triangles", columns, "Polygon" + z),
        ("nodes", node_columns, "Point" + z),
        ("edges", edge_columns, "LineString" + z),
    ]
    with atomic_output(path, overwrite=overwrite) as target:
        t0 = time.perf_counter()
        for i, (name, cols, gtype) in enumerate(bulk):
            empty = gpkg.column_chunks(cols)(0, 0)
            _pyogrio_write(
                target.tmp,
                name,
                np.empty(0, dtype=object),
                empty,
                gtype,
                crs_wkt,
                i > 0,
                "GPKG",
                # GeoPackage 1.3: read without a version warning by older GDAL (Debian's 3.6)
                dataset_options=None if i else {"VERSION": "1.3"},
                layer_options={"DESCRIPTION": description} if description and not i else None,
            )
        seconds["write"] += time.perf_counter() - t0

        t0 = time.perf_counter()
        import shapely

        hull = _hull_polygons(tin, keep, has_z)
        hull_wkb = np.array(shapely.to_wkb(hull, output_dimension=dim), dtype=object)
        x, y = points[:, 0], points[:, 1]
        # the nodes are the vertices of every triangle and edge written: one extent for all
        extent = (x[node_rows].min(), y[node_rows].min(), x[node_rows].max(), y[node_rows].max())
        tables = [
            {"name": "triangles", "vertex_ids": triangles, "polygon": True},
            {"name": "nodes", "vertex_ids": node_rows[:, None], "polygon": False},
            {"name": "edges", "vertex_ids": segments, "polygon": False},
        ]
        for t, cols in zip(tables, (columns, node_columns, edge_columns), strict=True):
            t["columns"] = cols
            t["extent"] = extent
        seconds["geometry"] += time.perf_counter() - t0

        t0 = time.perf_counter()
        # geometry blobs and pages are built and written here (their time is in "write")
        gpkg.append_rows(target.tmp, points, tables, has_z=has_z)
        if progress is not None:
            progress(3, 4)
        hull_columns = {"id": np.arange(len(hull_wkb), dtype=np.int32)}
        _pyogrio_write(
            target.tmp, "hull", hull_wkb, hull_columns, "Polygon" + z, crs_wkt, True, "GPKG"
        )
        seconds["write"] += time.perf_counter() - t0
        for t in tables:
            features[t["name"]] = int(len(t["vertex_ids"]))
        features["hull"] = int(len(hull_wkb))
        for name, wkb, cols, gtype in extra_layers:
            t0 = time.perf_counter()
            _pyogrio_write(target.tmp, name, wkb, cols, gtype, crs_wkt, True, "GPKG")
            seconds["write"] += time.perf_counter() - t0
            features[name] = int(len(wkb))
        tables = dict(features)
        if styles:
            t0 = time.perf_counter()
            tables[LAYER_STYLES] = _write_layer_styles(target.tmp, styles)
            seconds["write"] += time.perf_counter() - t0
        gpkg.check_complete(target.tmp, tables)
        if progress is not None:
            progress(4, 4)


def _write_layer_styles(path, styles: dict[str, str]) -> int:
    """Write ``styles`` (layer name -> QGIS style text) as the GeoPackage's ``layer_styles``
    table, one default style per layer; returns the number of rows.

    The table is the one QGIS makes when it saves a style into a GeoPackage (the OGR
    provider's ``saveStyle``): a GDAL table without geometry (so registered in
    ``gpkg_contents`` as ``attributes``), FID ``id``, the columns ``f_table_catalog``,
    ``f_table_schema``, ``f_table_name``, ``f_geometry_column``, ``styleName``, ``styleQML``,
    ``styleSLD``, ``useAsDefault`` (boolean), ``description``, ``owner``, ``ui``,
    ``update_time``. QGIS takes a layer's style from the row with ``f_table_schema`` '',
    its table name and geometry column, ``useAsDefault`` first.
    """
    import sqlite3

    from tinbuild import __version__

    con = sqlite3.connect(os.fspath(path))
    try:
        geometry_column = dict(
            con.execute("SELECT table_name, column_name FROM gpkg_geometry_columns").fetchall()
        )
    finally:
        con.close()
    names = list(styles)
    missing = [n for n in names if n not in geometry_column]
    if missing:
        raise OutputError(f"internal error: a style for no layer of {path}: {', '.join(missing)}")
    n = len(names)

    def texts(values):
        return np.array(values, dtype=object)

    now = np.datetime64(time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime()), "ms")
    columns = {
        "f_table_catalog": texts([""] * n),
        "f_table_schema": texts([""] * n),
        "f_table_name": texts(names),
        "f_geometry_column": texts([geometry_column[name] for name in names]),
        "styleName": texts(names),
        "styleQML": texts([styles[name] for name in names]),
        "styleSLD": texts([""] * n),
        "useAsDefault": np.ones(n, dtype=bool),
        "description": texts([f"tinbuild {__version__}: {name}" for name in names]),
        "owner": texts([""] * n),
        "ui": texts([None] * n),
        "update_time": np.full(n, now),
    }
    _pyogrio_write(
        path, LAYER_STYLES, None, columns, None, None, True, "GPKG", layer_options={"FID": "id"}
    )
    return n


# --------------------------------------------------------------------------------------------
# GDAL does not report a write that failed when the file is closed (a full disk): pyogrio
# returns as if all was well and the file is cut short. So each file GDAL wrote is checked for
# its end before it is renamed into place.


def _incomplete(path) -> OutputError:
    return OutputError(f"cannot write {os.fspath(path)}: the file came out incomplete")


def _check_geojson_complete(path) -> None:
    """A GeoJSON FeatureCollection as GDAL writes it ends with its closing brackets and a
    newline (any cut removes some of it)."""
    with open(path, "rb") as fh:
        fh.seek(max(0, os.path.getsize(path) - 16))
        tail = fh.read()
    if not tail.endswith(b"\n]\n}\n"):
        raise _incomplete(path)


def _flatgeobuf_field(header: bytes, k: int, fmt: str, default):
    """Field ``k`` of the FlatGeobuf header (a FlatBuffers table), or its default."""
    import struct

    root = struct.unpack_from("<I", header, 0)[0]
    vtable = root - struct.unpack_from("<i", header, root)[0]
    vtable_size = struct.unpack_from("<H", header, vtable)[0]
    if 4 + 2 * k >= vtable_size:
        return default
    offset = struct.unpack_from("<H", header, vtable + 4 + 2 * k)[0]
    return default if offset == 0 else struct.unpack_from(fmt, header, root + offset)[0]


def _check_flatgeobuf_complete(path, n_features: int) -> None:
    """A FlatGeobuf file (https://flatgeobuf.org): magic, header, packed Hilbert R-tree, then
    the features, each a 4-byte size and its bytes. The index leaves hold each feature's
    offset: the one furthest in must end exactly at the end of the file."""
    import struct

    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        head = fh.read(12)
        if len(head) < 12 or head[:3] != b"fgb":
            raise _incomplete(path)
        header = fh.read(struct.unpack_from("<I", head, 8)[0])
        try:
            count = _flatgeobuf_field(header, 8, "<Q", 0)  # features_count
            node_size = _flatgeobuf_field(header, 9, "<H", 16)  # index_node_size
        except struct.error:  # the header is cut short
            raise _incomplete(path) from None
        if count != n_features:
            raise _incomplete(path)
        if count == 0:
            return
        if node_size < 2:  # no index: read through to the last feature
            import pyogrio.raw

            pyogrio.raw.read(path, skip_features=count - 1, max_features=1)
            return
        nodes = level = count
        while True:  # the R-tree's levels, leaves last
            level = -(-level // node_size)
            nodes += level
            if level == 1:
                break
        features_start = 12 + len(header) + 40 * nodes
        fh.seek(features_start - 40 * count)
        leaves = np.fromfile(fh, dtype=[("box", "<f8", 4), ("offset", "<u8")], count=count)
        if len(leaves) != count:
            raise _incomplete(path)
        last = int(leaves["offset"].max())
        fh.seek(features_start + last)
        prefix = fh.read(4)
    if len(prefix) < 4 or features_start + last + 4 + struct.unpack("<I", prefix)[0] != size:
        raise _incomplete(path)


def write_tin(
    path,
    tin,
    *,
    keep=None,
    crs=None,
    driver: str | None = None,
    overwrite: bool = False,
    progress=None,
    extra_layers=(),
    styles=None,
    surface=None,
    value: str | None = None,
) -> dict:
    """Write a TIN as a vector dataset.

    Parameters
    ----------
    path
        Output file; the driver comes from its extension (``.shp .gpkg .geojson .json .fgb``)
        unless ``driver`` names it.
    tin : Tin
    keep : (T,) bool array, optional
        The triangles to write (boundary control); all when None.
    crs
        Anything :func:`tinbuild.crs.parse_crs` accepts, or None to write no CRS.
    driver
        ``"ESRI Shapefile"``, ``"GPKG"``, ``"GeoJSON"`` or ``"FlatGeobuf"`` (case-insensitive).
    overwrite
        Replace an existing output (otherwise :class:`OutputError`).
    progress
        Optional ``progress(done, total)`` callback, called per layer.
    extra_layers
        GeoPackage only: further ``(name, wkb, columns, geometry_type)`` layers written into
        the same file (for example the contours of :mod:`tinbuild.io.write.contours_out`).
    styles
        GeoPackage only: layer name -> QGIS style (``.qml`` text, :mod:`tinbuild.io.write.qml`),
        written into the file's ``layer_styles`` table as each layer's default style.
    surface : Tin, optional
        The same TIN with another value as its z (``--value``): the triangles' attributes
        (z_min, z_max, z_mean, slope, aspect) are computed from it, the geometry from ``tin``.
    value
        The name of that value, written in the triangles layer's description (GeoPackage,
        GeoJSON, FlatGeobuf; a shapefile has none).

    Returns
    -------
    dict
        ``driver``, ``features`` (per layer) and ``seconds`` (``attributes``, ``geometry``,
        ``write``, ``total``).
    """
    from tinbuild.io.write.atomic import STALE_SIDECARS, atomic_output

    t_start = time.perf_counter()
    driver = resolve_driver(path, driver)
    seconds = {"attributes": 0.0, "geometry": 0.0, "write": 0.0}
    crs_obj = None
    if crs is not None:
        from tinbuild.crs import parse_crs

        crs_obj = parse_crs(crs)

    if driver == "ESRI Shapefile" and os.path.splitext(os.fspath(path))[1].lower() != ".shp":
        raise OutputError(f"a shapefile must be named *.shp, not {os.fspath(path)!r}")
    if driver == "FlatGeobuf" and os.path.splitext(os.fspath(path))[1].lower() != ".fgb":
        # GDAL would make a folder of that name, one .fgb file per layer in it
        raise OutputError(f"a FlatGeobuf file must be named *.fgb, not {os.fspath(path)!r}")
    extra_layers = tuple(extra_layers or ())
    if extra_layers and driver != "GPKG":
        raise OutputError(f"only a GeoPackage holds several layers, not {driver}")
    if styles and driver != "GPKG":
        raise OutputError(f"only a GeoPackage holds layer styles, not {driver}")
    ids, triangles, neighbors, keep_mask = _selection(tin, keep)
    if len(ids) == 0:
        raise OutputError("no triangle to write (every triangle was trimmed)")
    has_z = _has_z(tin)
    t0 = time.perf_counter()
    column_source = _triangle_column_chunks if driver == "GPKG" else _triangle_columns
    columns = column_source(tin if surface is None else surface, ids, triangles, neighbors)
    description = value_description(value)
    seconds["attributes"] = time.perf_counter() - t0
    features = {"triangles": int(len(ids))}

    if driver == "ESRI Shapefile":
        from tinbuild.io.write import shapefile

        fields = shapefile.dbf_fields(columns)
        shapefile.check_shapefile_size(len(ids), fields, has_z)  # before anything is written
        prj = None
        if crs_obj is not None:
            from tinbuild.crs import crs_to_esri_wkt

            prj = crs_to_esri_wkt(crs_obj)
        with atomic_output(
            path, overwrite=overwrite, sidecars=SHAPEFILE_SIDECARS, stale_sidecars=STALE_SIDECARS
        ) as target:
            paths = {".shp": target.tmp}
            paths.update({ext: target.sidecar(ext) for ext in SHAPEFILE_SIDECARS})
            shapefile.write_triangle_shapefile(
                paths,
                tin.points,
                triangles,
                columns,
                has_z=has_z,
                fields=fields,
                prj_wkt=prj,
                timings=seconds,
            )
            if progress is not None:
                progress(1, 1)
    elif driver == "GPKG":
        crs_wkt = crs_obj.to_wkt() if crs_obj is not None else None
        _write_gpkg(
            path,
            tin,
            triangles,
            columns,
            keep_mask,
            has_z,
            crs_wkt,
            overwrite,
            seconds,
            features,
            progress,
            extra_layers,
            styles,
            description,
        )
    else:
        crs_wkt = crs_obj.to_wkt() if crs_obj is not None else None
        poly = "Polygon Z" if has_z else "Polygon"
        with atomic_output(path, overwrite=overwrite) as target:
            t0 = time.perf_counter()
            geometry = _polygon_wkb(tin.points, triangles, has_z)
            seconds["geometry"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            options = None
            if description is not None:
                options = {"DESCRIPTION": description}
                if driver == "FlatGeobuf":
                    options["TITLE"] = "triangles"
            _pyogrio_write(target.tmp, "triangles", geometry, columns, poly, crs_wkt, False, driver,
                           layer_options=options)  # fmt: skip
            if driver == "GeoJSON":
                _check_geojson_complete(target.tmp)
            elif driver == "FlatGeobuf":
                _check_flatgeobuf_complete(target.tmp, len(ids))
            seconds["write"] += time.perf_counter() - t0
            if progress is not None:
                progress(1, 1)
    seconds["total"] = time.perf_counter() - t_start
    return {"driver": driver, "features": features, "seconds": seconds}
