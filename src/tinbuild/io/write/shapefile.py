"""A vectorised writer of triangle shapefiles (.shp .shx .dbf), with numpy and numba.

Library writers (fiona, pyogrio) create one OGR feature per triangle and manage 30,000 to
100,000 triangles a second; a TIN of 1M points has 2M triangles. A triangle is a fixed-size
record in every file of a shapefile, so the three files are built here as whole arrays:

``.shp`` / ``.shx``
    ESRI Shapefile Technical Description (1998). A 100-byte header (file code 9994 and file
    length in 16-bit words big-endian, version 1000 and shape type little-endian, then the
    bounding box xmin ymin xmax ymax zmin zmax mmin mmax). Each PolygonZ record (shape type 15)
    is 8 + 160 bytes: record number and content length (in words) big-endian, then shape type,
    box, NumParts = 1, NumPoints = 4, Parts = [0], four (x, y), the z range and four z. Like
    GDAL, no measures are written. The ring is closed and **clockwise** (the format's outer-ring
    orientation): a CCW TIN triangle (a, b, c) is written a, c, b, a -- exactly what GDAL writes
    when it is given the CCW polygon. A TIN without z gets Polygon records (shape type 5).
    The ``.shx`` holds, per record, its offset and content length in words, big-endian.
``.dbf``
    dBASE III: a 32-byte header (version 3, date of last update, record count, header and
    record length), 32-byte field descriptors, 0x0D, the records (a space as deletion flag,
    then each field right-aligned in its fixed width), 0x1A. Numeric fields are ``N``. The
    numbers are formatted by numba kernels that produce exactly what C's ``printf("%W.Df")``
    (which GDAL uses) produces: the decimal value correctly rounded, ties to even, with the
    exact product ``x * 10**D`` from Dekker's two-product, so GDAL reads the same doubles back.
    NaN is written as a null field (filled with ``*``, as GDAL writes a null), +-inf as
    ``inf``/``-inf`` (as printf, and GDAL, write them).

Field widths are chosen from the data, the way a careful GIS user sets them: integer fields
are ``N(9, 0)`` (GDAL's default width for 32-bit integers; wider when a value needs it), real
fields get ``15 - k`` decimals where ``k`` is the number of integer digits of the column's
largest finite magnitude -- 15 significant digits for the largest value, far finer than any
survey -- and the width that the largest value needs.

Because every record has a fixed size, the size of each file is known before anything is
written: :func:`shapefile_sizes` lets the caller refuse a shapefile that would pass the
format's 2 GB limit before a byte is written.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
from dataclasses import dataclass

import numpy as np

from tinbuild._jit import carry, jit
from tinbuild.errors import OutputError
from tinbuild.io.write.atomic import create_file

__all__ = [
    "SIZE_LIMIT",
    "DbfField",
    "dbf_fields",
    "shapefile_sizes",
    "write_triangle_shapefile",
]

SIZE_LIMIT = 2**31 - 1
"""The largest .shp or .dbf the writer produces (bytes): the format's 2 GB limit (offsets and
lengths are signed 32-bit counts; ESRI software and many readers stop at 2 GB)."""

_SHP_HEADER = 100
_POLYGONZ = 15
_POLYGON = 5
# Content length (bytes) of a one-ring, four-point record: type, box, NumParts, NumPoints,
# Parts[1], 4 (x, y); PolygonZ adds the z range and 4 z.
_CONTENT_2D = 4 + 32 + 4 + 4 + 4 + 4 * 16
_CONTENT_Z = _CONTENT_2D + 16 + 4 * 8
_MAX_DECIMALS = 15
_INT_WIDTH = 9


@dataclass(frozen=True)
class DbfField:
    """A dBASE numeric field: name (≤ 10 characters), width and decimals."""

    name: str
    width: int
    decimals: int
    is_integer: bool


def _digits(value: int) -> int:
    return len(str(abs(int(value))))


def dbf_fields(columns: dict[str, np.ndarray]) -> list[DbfField]:
    """Choose the dBASE field of each column from its values (see the module docstring)."""
    fields = []
    for name, values in columns.items():
        if len(name.encode("ascii")) > 10:
            raise OutputError(f"field name {name!r} is longer than the 10 characters of a .dbf")
        values = np.asarray(values)
        if np.issubdtype(values.dtype, np.integer):
            width = _INT_WIDTH
            if values.size:
                lo, hi = int(values.min()), int(values.max())
                width = max(width, _digits(hi), _digits(lo) + (lo < 0))
            fields.append(DbfField(name, width, 0, True))
            continue
        if not np.issubdtype(values.dtype, np.floating):
            raise OutputError(f"column {name!r} has dtype {values.dtype}; only numbers are written")
        finite = values[np.isfinite(values)]
        biggest = float(np.abs(finite).max()) if finite.size else 0.0
        if biggest >= 2.0**63:
            raise OutputError(
                f"column {name!r} holds {biggest:g}, too large for a .dbf numeric field; "
                "write a .gpkg instead"
            )
        int_digits = _digits(math.floor(biggest))
        decimals = max(0, _MAX_DECIMALS - int_digits)
        if round(biggest, decimals) >= 10.0**int_digits:  # 9.99... rounds up to 10
            int_digits += 1
            decimals = max(0, _MAX_DECIMALS - int_digits)
        negative = bool(np.signbit(values).any())
        width = int_digits + negative + (decimals + 1 if decimals else 0)
        if np.isinf(values).any():
            width = max(width, 4)  # room for "-inf"
        fields.append(DbfField(name, max(width, 1), decimals, False))
    return fields


def shapefile_sizes(n_records: int, fields: list[DbfField], has_z: bool = True):
    """Sizes in bytes of the .shp, .shx and .dbf of ``n_records`` triangles with ``fields``."""
    content = _CONTENT_Z if has_z else _CONTENT_2D
    shp = _SHP_HEADER + n_records * (8 + content)
    shx = _SHP_HEADER + n_records * 8
    record_length = 1 + sum(f.width for f in fields)
    dbf = 32 + 32 * len(fields) + 1 + n_records * record_length + 1
    return shp, shx, dbf


def check_shapefile_size(n_records: int, fields: list[DbfField], has_z: bool = True) -> None:
    """Raise :class:`OutputError` if the shapefile would pass :data:`SIZE_LIMIT`."""
    shp, _, dbf = shapefile_sizes(n_records, fields, has_z)
    for ext, size in ((".shp", shp), (".dbf", dbf)):
        if size > SIZE_LIMIT:
            raise OutputError(
                f"{n_records} triangles would make a {size:,}-byte {ext}, past the "
                f"shapefile format's 2 GB limit; write a GeoPackage (.gpkg) instead"
            )


# --------------------------------------------------------------------------------------------
# .shp and .shx


def _shp_header(file_bytes: int, shape_type: int, bbox: np.ndarray) -> bytes:
    header = np.zeros(
        1,
        dtype=[
            ("code", ">i4"),
            ("unused", ">i4", 5),
            ("length", ">i4"),
            ("version", "<i4"),
            ("type", "<i4"),
            ("bbox", "<f8", 8),
        ],
    )
    header["code"] = 9994
    header["length"] = file_bytes // 2
    header["version"] = 1000
    header["type"] = shape_type
    header["bbox"] = bbox
    return header.tobytes()


@jit
def _put_int32(row, at, value, big_endian):
    for k in range(4):
        byte = (value >> (8 * k)) & 0xFF
        if big_endian:
            row[at + 3 - k] = byte
        else:
            row[at + k] = byte


@jit
def _fill_records(points, triangles, has_z, as_bytes, as_words, scratch, scratch_bytes):
    """Fill the .shp records of the triangles and return the dataset's bounding box.

    points (n, 3) float64; triangles (T, 3) int32 CCW; as_bytes (T, R) uint8 and as_words
    (T, R // 8) float64 are two views of the same record buffer (R = 168 for PolygonZ, 120 for
    Polygon); scratch (4,) float64 with scratch_bytes its (32,) uint8 view, used to place the
    record's box at its unaligned offset 12. Returns [xmin ymin xmax ymax zmin zmax 0 0].
    """
    bbox = np.zeros(8)
    bbox[0] = bbox[1] = bbox[4] = np.inf
    bbox[2] = bbox[3] = bbox[5] = -np.inf
    record = as_bytes.shape[1]
    content_words = (record - 8) // 2
    shape_type = 15 if has_z else 5
    ring = np.empty(4, np.int64)
    for t in range(triangles.shape[0]):
        row = as_bytes[t]
        words = as_words[t]
        _put_int32(row, 0, t + 1, True)
        _put_int32(row, 4, content_words, True)
        _put_int32(row, 8, shape_type, False)
        _put_int32(row, 44, 1, False)
        _put_int32(row, 48, 4, False)
        _put_int32(row, 52, 0, False)
        # clockwise: a, c, b, a
        ring[0] = triangles[t, 0]
        ring[1] = triangles[t, 2]
        ring[2] = triangles[t, 1]
        ring[3] = triangles[t, 0]
        xmin = ymin = zmin = np.inf
        xmax = ymax = zmax = -np.inf
        for k in range(4):
            x = points[ring[k], 0]
            y = points[ring[k], 1]
            words[7 + 2 * k] = x
            words[8 + 2 * k] = y
            xmin = min(xmin, x)
            xmax = max(xmax, x)
            ymin = min(ymin, y)
            ymax = max(ymax, y)
            if has_z:
                z = points[ring[k], 2]
                words[17 + k] = z
                zmin = min(zmin, z)
                zmax = max(zmax, z)
        scratch[0] = xmin
        scratch[1] = ymin
        scratch[2] = xmax
        scratch[3] = ymax
        for k in range(32):
            row[12 + k] = scratch_bytes[k]
        if has_z:
            words[15] = zmin
            words[16] = zmax
        bbox[0] = min(bbox[0], xmin)
        bbox[1] = min(bbox[1], ymin)
        bbox[2] = max(bbox[2], xmax)
        bbox[3] = max(bbox[3], ymax)
        if has_z:
            bbox[4] = min(bbox[4], zmin)
            bbox[5] = max(bbox[5], zmax)
    if triangles.shape[0] == 0:
        bbox[:] = 0.0
    if not has_z:
        bbox[4] = bbox[5] = 0.0
    return bbox


def _shp_records(points, triangles, has_z: bool):
    """The .shp records (as a (T, R) uint8 array) and the bounding box of the dataset."""
    t = len(triangles)
    record = 8 + (_CONTENT_Z if has_z else _CONTENT_2D)
    buffer = np.empty(t * record, dtype=np.uint8)
    as_bytes = buffer.reshape(t, record)
    as_words = buffer.view(np.float64).reshape(t, record // 8)
    scratch = np.zeros(4)
    bbox = _fill_records(
        np.ascontiguousarray(points, dtype=np.float64),
        np.ascontiguousarray(triangles, dtype=np.int32),
        has_z,
        as_bytes,
        as_words,
        scratch,
        scratch.view(np.uint8),
    )
    return as_bytes, bbox


def _write_shp_shx(shp_path, shx_path, points, triangles, has_z: bool) -> float:
    """Write the .shp and .shx; returns the seconds spent building the records."""
    import time

    t0 = time.perf_counter()
    t = len(triangles)
    records, bbox = _shp_records(points, triangles, has_z)
    build = time.perf_counter() - t0
    record = records.shape[1]
    shape_type = _POLYGONZ if has_z else _POLYGON
    shp_bytes = _SHP_HEADER + t * record
    shx_bytes = _SHP_HEADER + t * 8
    with create_file(shp_path, "wb") as f:
        f.write(_shp_header(shp_bytes, shape_type, bbox))
        records.tofile(f)
    del records
    index = np.empty(t, dtype=[("offset", ">i4"), ("length", ">i4")])
    index["offset"] = (_SHP_HEADER + np.arange(t, dtype=np.int64) * record) // 2
    index["length"] = (record - 8) // 2
    with create_file(shx_path, "wb") as f:
        f.write(_shp_header(shx_bytes, shape_type, bbox))
        index.tofile(f)
    return build


# --------------------------------------------------------------------------------------------
# .dbf

_SPACE = 32
_STAR = 42
_MINUS = 45
_DOT = 46
_ZERO = 48


@jit
def _two_product_error(a, b):
    """The rounding error of ``a * b`` (Dekker 1971): ``a * b == fl(a * b) + error`` exactly."""
    p = a * b
    split = 134217729.0  # 2**27 + 1
    c = split * a
    a_hi = c - (c - a)
    a_lo = a - a_hi
    c = split * b
    b_hi = c - (c - b)
    b_lo = b - b_hi
    return ((a_hi * b_hi - p) + a_hi * b_lo + a_lo * b_hi) + a_lo * b_lo


_DIGIT_PAIRS = np.frombuffer(b"".join(b"%02d" % i for i in range(100)), dtype=np.uint8).copy()


@jit
def _format_reals(values, scale, decimals, width, out, offset, pairs):
    """Write ``printf("%{width}.{decimals}f")`` of each value right-aligned into ``out``.

    values (T,) float64; scale == 10.0**decimals exactly (decimals <= 15); out (T, L) uint8,
    prefilled with spaces; the field occupies ``out[:, offset:offset + width]``; pairs (200,)
    uint8 the digits "00" to "99". NaN becomes a null field (``*`` fill). Requires
    ``|x| * scale < 2**63``. Returns the first row whose text does not fit the width, or -1.
    """
    end = offset + width
    ten = np.uint64(10)
    hundred = np.uint64(100)
    for i in range(values.shape[0]):
        x = values[i]
        row = out[i]
        if x != x:
            for j in range(offset, end):
                row[j] = _STAR
            continue
        negative = math.copysign(1.0, x) < 0.0
        ax = abs(x)
        pos = end - 1
        if ax == math.inf:
            if width < 3 + negative:
                return i
            row[pos] = 102  # f
            row[pos - 1] = 110  # n
            row[pos - 2] = 105  # i
            if negative:
                row[pos - 3] = _MINUS
            continue
        # Round the exact ax * scale = p + err to an integer, ties to even (as printf does).
        p = ax * scale
        err = _two_product_error(ax, scale)
        fl = math.floor(p)
        frac = p - fl  # exact
        q = np.uint64(fl)
        if frac > 0.5 or (frac == 0.5 and (err > 0.0 or (err == 0.0 and q & np.uint64(1)))):
            q += np.uint64(1)
        # digits, right to left, two at a time
        if decimals + (decimals > 0) > width:
            return i
        k = 0
        while k + 2 <= decimals:
            r = q % hundred
            q //= hundred
            row[pos] = pairs[2 * r + 1]
            row[pos - 1] = pairs[2 * r]
            pos -= 2
            k += 2
        if k < decimals:
            row[pos] = np.uint8(_ZERO + q % ten)
            q //= ten
            pos -= 1
        if decimals > 0:
            row[pos] = _DOT
            pos -= 1
        while True:
            if pos < offset:
                return i
            row[pos] = np.uint8(_ZERO + q % ten)
            q //= ten
            pos -= 1
            if q == 0:
                break
        if negative:
            if pos < offset:
                return i
            row[pos] = _MINUS
    return -1


@jit
def _format_integers(values, width, out, offset):
    """Write each integer right-aligned into ``out[:, offset:offset + width]``.

    values (T,) int64; out (T, L) uint8 prefilled with spaces. Returns the first row that does
    not fit, or -1.
    """
    end = offset + width
    for i in range(values.shape[0]):
        v = values[i]
        row = out[i]
        negative = v < 0
        q = -v if negative else v
        pos = end - 1
        while True:
            if pos < offset:
                return i
            row[pos] = _ZERO + q % 10
            q //= 10
            pos -= 1
            if q == 0:
                break
        if negative:
            if pos < offset:
                return i
            row[pos] = _MINUS
    return -1


def _dbf_header(n_records: int, fields: list[DbfField], today: _dt.date | None = None) -> bytes:
    today = today or _dt.date.today()
    record_length = 1 + sum(f.width for f in fields)
    header_length = 32 + 32 * len(fields) + 1
    head = np.zeros(
        1,
        dtype=[
            ("version", "u1"),
            ("date", "u1", 3),
            ("count", "<u4"),
            ("header", "<u2"),
            ("record", "<u2"),
            ("reserved", "u1", 20),
        ],
    )
    head["version"] = 3
    head["date"] = (today.year - 1900, today.month, today.day)
    head["count"] = n_records
    head["header"] = header_length
    head["record"] = record_length
    parts = [head.tobytes()]
    for f in fields:
        descriptor = bytearray(32)
        name = f.name.encode("ascii")
        descriptor[: len(name)] = name
        descriptor[11] = ord("N")
        descriptor[16] = f.width
        descriptor[17] = f.decimals
        parts.append(bytes(descriptor))
    parts.append(b"\r")
    return b"".join(parts)


_BLOCK_ROWS = 4096  # a block of records stays in cache while its fields are formatted


def _format_block(out, columns, fields, start, stop):
    """Format rows ``start:stop`` of every field into ``out[start:stop]``; first bad row or -1."""
    block = out[start:stop]
    offset = 1
    for f, values in zip(fields, columns, strict=True):
        part = values[start:stop]
        if f.is_integer:
            bad = _format_integers(part, f.width, block, offset)
        else:
            bad = _format_reals(
                part, 10.0**f.decimals, f.decimals, f.width, block, offset, _DIGIT_PAIRS
            )
        if bad >= 0:
            return start + bad, f
        offset += f.width
    return -1, None


def _dbf_records(columns: dict[str, np.ndarray], fields: list[DbfField], threads: int = 2):
    """The .dbf records as a (T, record length) uint8 array."""
    from concurrent.futures import ThreadPoolExecutor

    n = len(next(iter(columns.values()))) if columns else 0
    record_length = 1 + sum(f.width for f in fields)
    if record_length > 65535 or any(f.width > 255 for f in fields):
        raise OutputError("the attribute table is too wide for a .dbf")
    arrays = [
        np.ascontiguousarray(columns[f.name], dtype=np.int64 if f.is_integer else np.float64)
        for f in fields
    ]
    out = np.full((n, record_length), _SPACE, dtype=np.uint8)
    blocks = [(s, min(s + _BLOCK_ROWS, n)) for s in range(0, n, _BLOCK_ROWS)]
    # The kernels release the GIL: the blocks are shared out between threads.
    share = max(1, -(-len(blocks) // max(threads, 1)))
    groups = [blocks[i : i + share] for i in range(0, len(blocks), share)]

    def run(group):
        for start, stop in group:
            bad, field = _format_block(out, arrays, fields, start, stop)
            if bad >= 0:
                return bad, field
        return -1, None

    if len(groups) > 1:
        with ThreadPoolExecutor(len(groups)) as pool:
            results = list(pool.map(carry(run), groups))
    else:
        results = [run(g) for g in groups]
    for bad, field in results:
        if bad >= 0:
            value = columns[field.name][bad]
            raise OutputError(
                f"value {value!r} of field {field.name} does not fit its .dbf width {field.width}"
            )
    return out


def _write_dbf(dbf_path, columns: dict[str, np.ndarray], fields: list[DbfField]) -> None:
    out = _dbf_records(columns, fields)
    with create_file(dbf_path, "wb") as fh:
        fh.write(_dbf_header(len(out), fields))
        out.tofile(fh)
        fh.write(b"\x1a")


# --------------------------------------------------------------------------------------------


def write_triangle_shapefile(
    paths: dict[str, os.PathLike],
    points: np.ndarray,
    triangles: np.ndarray,
    columns: dict[str, np.ndarray],
    *,
    has_z: bool = True,
    fields: list[DbfField] | None = None,
    prj_wkt: str | None = None,
    timings: dict | None = None,
) -> None:
    """Write triangles as a polygon shapefile.

    Parameters
    ----------
    paths
        File of each part, keyed ``".shp" ".shx" ".dbf" ".prj" ".cpg"`` (``.prj`` only used
        with ``prj_wkt``).
    points : (n, 3) float64
    triangles : (T, 3) int
        CCW vertex ids of the triangles to write, one record each, in this order.
    columns
        Attribute columns of length T (integer or float), written in dict order.
    has_z
        PolygonZ records when true, Polygon records otherwise.
    fields
        The dBASE fields (from :func:`dbf_fields`), computed here when not given.
    prj_wkt
        ESRI WKT of the CRS, written as the ``.prj``; none is written without it.
    timings
        If given, ``"geometry"`` and ``"write"`` seconds are added to it.
    """
    import time
    from concurrent.futures import ThreadPoolExecutor

    if fields is None:
        fields = dbf_fields(columns)
    check_shapefile_size(len(triangles), fields, has_z)
    t0 = time.perf_counter()
    # The .shp/.shx and the .dbf are independent and their kernels release the GIL: the
    # geometry is built in a second thread while the attributes are formatted.
    with ThreadPoolExecutor(1) as pool:
        geometry = pool.submit(
            carry(_write_shp_shx), paths[".shp"], paths[".shx"], points, triangles, has_z
        )
        try:
            _write_dbf(paths[".dbf"], columns, fields)
        finally:
            # wait for the other thread in every case: no file may appear after a cleanup
            geometry_error = geometry.exception()
    if geometry_error is not None:
        raise geometry_error
    with create_file(paths[".cpg"], "w", encoding="ascii") as f:
        f.write("UTF-8")
    if prj_wkt:
        with create_file(paths[".prj"], "w", encoding="utf-8") as f:
            f.write(prj_wkt)
    if timings is not None:
        # building the .shp records overlaps with the .dbf; "write" is the wall time of both
        timings["geometry"] = timings.get("geometry", 0.0) + geometry.result()
        timings["write"] = timings.get("write", 0.0) + (time.perf_counter() - t0)
