"""LAS/LAZ points via laspy (lazrs backend): scaled coordinates, class filter, header CRS.

The CRS records of the header are inspected one by one instead of trusting
``LasHeader.parse_crs()`` alone, because that returns None both for "no CRS record" and for an
empty WKT record; the two deserve different messages (a warning vs. an error asking for --crs).

Hostile files: before laspy reads anything, the sizes the header declares (header, VLRs,
EVLRs, point data, LAZ chunk table) are checked against the file size (:func:`check_layout`):
laspy and lazrs trust them and allocate or loop accordingly (a VLR count of 2**32 - 1 ran for
minutes in 11 GB; a damaged chunk table made lazrs abort the process on a 39 GB allocation).
An uncompressed file holding fewer records than declared is refused naming both counts, or read
as far as it goes with ``skip_bad_rows``. The points are read a bounded number at a time, and
coordinates that a header scale/offset makes non-finite or larger than ``COORD_LIMIT`` are an
error.
"""

from __future__ import annotations

import io
import logging
import math
import os
import struct
from dataclasses import dataclass

import numpy as np
from lazrs import LazrsError

from tinbuild.errors import InputError
from tinbuild.io.read.points import COORD_LIMIT, FilePoints, all_usable, beyond_limit, first_line


def _crs_records(header):
    """The LASF_Projection records of the header (VLRs and EVLRs)."""
    records = list(header.vlrs.get_by_id("LASF_Projection"))
    if header.evlrs is not None:
        records.extend(header.evlrs.get_by_id("LASF_Projection"))
    return records


def header_crs(header, source: str):
    """(crs or None, problem or None, warnings) from the LAS header's CRS records.

    No CRS record at all gives (None, None, []): the merge step warns "no CRS" once for all inputs.
    """
    from laspy.vlrs.known import GeoKeyDirectoryVlr, WktCoordinateSystemVlr
    from pyproj.exceptions import CRSError as ProjCRSError

    records = _crs_records(header)
    wkt_records = [r for r in records if isinstance(r, WktCoordinateSystemVlr)]
    geokey_records = [r for r in records if isinstance(r, GeoKeyDirectoryVlr)]
    if not wkt_records and not geokey_records:
        return None, None, []

    problems = []
    for rec in wkt_records:
        text = (rec.string or "").strip("\x00 \t\r\n")
        if not text:
            problems.append("the LAS header's WKT CRS record is empty")
            continue
        try:
            from tinbuild.crs import wkt_crs

            return (
                wkt_crs(text),
                None,
                [f"{source}: {p}; using the next CRS record" for p in problems],
            )
        except ProjCRSError as exc:
            reason = str(exc).splitlines()[0]
            problems.append(f"the LAS header's WKT CRS cannot be parsed ({reason})")
    for rec in geokey_records:
        try:
            crs = rec.parse_crs()
        except Exception as exc:  # laspy raises assorted errors on odd GeoTIFF keys
            problems.append(f"the LAS header's GeoTIFF CRS keys cannot be parsed ({exc})")
            continue
        if crs is not None:
            notes = [f"{source}: {p}; using its GeoTIFF CRS keys instead" for p in problems]
            return crs, None, notes
        problems.append("the LAS header's GeoTIFF CRS keys name no CRS that pyproj knows")
    return None, "; ".join(problems), []


# --- the header's sizes, checked against the file before laspy reads anything ----------------

_VLR_HEADER = 54  # bytes of a VLR's own header
_EVLR_HEADER = 60
CHUNK_POINTS = 1 << 21  # points decompressed per call: bounds the memory a header can claim


@dataclass
class LasLayout:
    """What the public header block declares (LAS 1.0-1.4), checked against the file size."""

    size: int  # bytes in the file
    header_size: int
    offset: int  # offset to point data
    n_vlrs: int
    compressed: bool
    record_length: int
    point_count: int
    scales: tuple
    offsets: tuple
    evlr_start: int
    n_evlrs: int


def _u(fmt: str, head: bytes, at: int) -> int:
    return struct.unpack_from("<" + fmt, head, at)[0]


def _parse_header(head: bytes, size: int) -> LasLayout | None:
    """The sizes of the public header block, or None if ``head`` is not a LAS header."""
    if len(head) < 227 or head[:4] != b"LASF":
        return None
    las14 = head[25] >= 4 and len(head) >= 375 and _u("H", head, 94) >= 375
    return LasLayout(
        size=size,
        header_size=_u("H", head, 94),
        offset=_u("I", head, 96),
        n_vlrs=_u("I", head, 100),
        compressed=bool(head[104] & 0xC0),
        record_length=_u("H", head, 105),
        point_count=_u("Q", head, 247) if las14 else _u("I", head, 107),
        scales=struct.unpack_from("<3d", head, 131),
        offsets=struct.unpack_from("<3d", head, 155),
        evlr_start=_u("Q", head, 235) if las14 else 0,
        n_evlrs=_u("I", head, 243) if las14 else 0,
    )


def _walk_records(fh, start: int, count: int, header: int, fmt: str, end: int):
    """Follow ``count`` (E)VLRs from byte ``start`` (each: ``header`` bytes whose length field,
    of struct format ``fmt``, is at byte 20, then the payload). Returns [(user id, record id,
    payload start, payload length)], or None as soon as one would run past ``end``."""
    records = []
    pos = start
    for _ in range(count):
        if pos + header > end:
            return None
        fh.seek(pos)
        head = fh.read(header)
        length = _u(fmt, head, 20)
        records.append((head[2:18].rstrip(b"\0"), _u("H", head, 18), pos + header, length))
        pos += header + length
        if pos > end:
            return None
    return records


def _refuse(path: str, lay: LasLayout, what: str, *, size_note: bool = True):
    kind = "LAZ" if lay.compressed else "LAS"
    note = f", but the file has {lay.size:,} bytes" if size_note else ""
    raise InputError(f"{path}: truncated or damaged {kind} file: {what}{note}")


def _check_records(fh, lay: LasLayout, path: str) -> list:
    """The header, VLRs and EVLRs must fit the file; returns the VLRs (see _walk_records)."""
    if not 227 <= lay.header_size <= lay.size:
        _refuse(path, lay, f"the header declares a header of {lay.header_size:,} bytes")
    if not lay.header_size <= lay.offset <= lay.size:
        _refuse(path, lay, f"the header puts the point data at byte {lay.offset:,}")
    vlrs = _walk_records(fh, lay.header_size, lay.n_vlrs, _VLR_HEADER, "H", lay.offset)
    if vlrs is None:
        _refuse(
            path,
            lay,
            f"the header declares {lay.n_vlrs:,} VLRs that do not fit between the header and "
            f"the point data (byte {lay.offset:,})",
        )
    if lay.n_evlrs:
        if not lay.offset <= lay.evlr_start <= lay.size:
            _refuse(path, lay, f"the header puts the extended VLRs at byte {lay.evlr_start:,}")
        if _walk_records(fh, lay.evlr_start, lay.n_evlrs, _EVLR_HEADER, "Q", lay.size) is None:
            _refuse(path, lay, f"the header declares {lay.n_evlrs:,} extended VLRs past its end")
    return vlrs


def _check_chunk_table(fh, lay: LasLayout, vlrs: list, path: str) -> None:
    """A LAZ file's chunk table must lie in the file and describe its compressed bytes and its
    points: lazrs trusts it and allocates what it says (a damaged table aborted the process)."""
    import lazrs

    if lay.offset + 8 > lay.size:
        _refuse(path, lay, f"the header puts the compressed points at byte {lay.offset:,}")
    fh.seek(lay.offset)
    table = _u("q", fh.read(8), 0)  # where the chunk table is; -1: in the file's last 8 bytes
    if table == -1 and lay.size >= lay.offset + 16:
        fh.seek(lay.size - 8)
        table = _u("q", fh.read(8), 0)
    if not lay.offset + 8 <= table <= lay.size - 8:
        _refuse(path, lay, f"its chunk table should be at byte {table:,}")
    fh.seek(table)
    version, n_chunks = struct.unpack("<II", fh.read(8))
    data_bytes = table - lay.offset - 8
    if version != 0 or not 1 <= n_chunks <= max(data_bytes, 1):
        _refuse(
            path,
            lay,
            f"its chunk table declares {n_chunks:,} chunks in {data_bytes:,} bytes",
            size_note=False,
        )
    laszip = [r for r in vlrs if r[0] == b"laszip encoded" and r[1] == 22204]
    if not laszip:
        return  # laspy says that the LasZip VLR is missing
    fh.seek(laszip[0][2])
    try:
        vlr = lazrs.LazVlr(fh.read(laszip[0][3]))
        fh.seek(lay.offset)
        chunks = lazrs.read_chunk_table(fh, vlr)
    except (lazrs.LazrsError, ValueError, OSError) as exc:
        _refuse(path, lay, f"its chunk table cannot be read ({first_line(exc)})", size_note=False)
    points = sum(int(c[0]) for c in chunks)  # a fixed chunk size counts the last one full
    stored = sum(int(c[1]) for c in chunks)
    fixed = vlr.chunk_size() != 0xFFFFFFFF
    if stored > data_bytes:
        _refuse(
            path,
            lay,
            f"its chunk table lists {stored:,} compressed bytes where there are {data_bytes:,}",
            size_note=False,
        )
    if points < lay.point_count or (fixed and points - vlr.chunk_size() >= lay.point_count):
        _refuse(
            path,
            lay,
            f"the header declares {lay.point_count:,} points but its chunk table "
            f"{points:,} (in {len(chunks):,} chunks)",
            size_note=False,
        )


def check_layout(fh, size: int, path: str) -> LasLayout | None:
    """Refuse at once a LAS/LAZ header whose sizes do not fit the file (a damaged header, or a
    truncated file), before laspy tries to read (or allocate) what it claims. None when the
    file is not LAS at all (laspy then says what it is not)."""
    fh.seek(0)
    lay = _parse_header(fh.read(375), size)
    if lay is None:
        return None
    vlrs = _check_records(fh, lay, path)
    if lay.compressed and lay.point_count:
        _check_chunk_table(fh, lay, vlrs, path)
    bad_scale = [v for v in lay.scales + lay.offsets if not math.isfinite(v)]
    if bad_scale:
        raise InputError(
            f"{path}: the LAS header's scale/offset holds {bad_scale[0]!r}: the coordinates "
            f"cannot be computed"
        )
    return lay


def points_in_file(lay: LasLayout) -> int | None:
    """How many whole point records an uncompressed file holds (None for LAZ: unknown)."""
    if lay.compressed or lay.record_length == 0:
        return None
    end = lay.evlr_start if lay.n_evlrs and lay.evlr_start >= lay.offset else lay.size
    return (end - lay.offset) // lay.record_length


def _points_to_read(lay: LasLayout | None, path: str, skip_bad_rows: bool) -> tuple[int, list]:
    """(how many points to read, warnings): all the header declares, or with
    ``skip_bad_rows`` those that are there when the file holds fewer."""
    if lay is None:
        return -1, []
    there = points_in_file(lay)
    if there is None or there >= lay.point_count:
        return lay.point_count, []
    what = f"the header declares {lay.point_count:,} points but the file holds {there:,}"
    if not skip_bad_rows:
        raise InputError(
            f"{path}: truncated LAS file: {what}; use --skip-bad-rows to read the {there:,} "
            f"that are there",
            param="skip_bad_rows",
        )
    return there, [f"{path}: truncated LAS file: {what}; read those {there:,}"]


class _LogRecords(logging.Handler):
    """laspy's own log messages during a read, kept to become warnings of the file."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record):
        self.messages.append(record.getMessage())


#: Per-point fields read besides x, y, z: what the class, flag and return filters need.
_FIELDS = ("classification", "withheld", "overlap", "return_number", "number_of_returns")


def _field(pts, name: str) -> np.ndarray:
    """A per-point field, zeros where the point format lacks it (overlap before format 6)."""
    if name in pts.point_format.dimension_names:
        return np.asarray(getattr(pts, name)).astype(np.uint8, copy=False)
    return np.zeros(len(pts), np.uint8)


#: The key of the ``--value`` dimension (float64) among the fields of :func:`_read_records`.
VALUE = "value"


def value_dimension(point_format, wanted: str, path: str) -> str:
    """The dimension ``--value`` names (case-insensitively, extra-bytes dimensions included;
    x, y, z are the scaled coordinates); an InputError listing the dimensions otherwise."""
    names = [n.lower() if n in ("X", "Y", "Z") else n for n in point_format.dimension_names]
    text = str(wanted).strip()
    if text in names:
        return text
    matches = [n for n in names if n.lower() == text.lower()]
    if len(matches) == 1:
        return matches[0]
    raise InputError(
        f"{path}: no dimension named {text!r} for --value (dimensions: {', '.join(names)})",
        param="value",
    )


def _chunk(pts, value):
    """(xyz columns, fields list) of one chunk of laspy records (value last, as float64)."""
    with np.errstate(over="ignore", invalid="ignore"):
        xyz = [np.asarray(getattr(pts, c), dtype=np.float64) for c in "xyz"]
        fields = [_field(pts, name) for name in _FIELDS]
        if value is not None:
            fields.append(np.asarray(getattr(pts, value), dtype=np.float64))
    return xyz, fields


def _read_records(fh, n: int, value: str | None = None, path: str = "", keep=None):
    """(header, xyz (n, 3), {field: (n,) uint8} of :data:`_FIELDS`) of the first ``n`` points
    (-1: all) of an open file, read (and decompressed) a bounded number of points at a time.
    With ``value`` (a dimension name) the fields also hold it as float64 under :data:`VALUE`.

    Without ``keep`` the arrays are made once at the size the header declares and filled chunk
    by chunk (the scaled coordinates written straight into their columns): no list of parts to
    concatenate, no laspy record kept beyond its chunk; a short file gives the rows it held.
    ``keep(xyz, fields)``: the (n,) bool mask of each chunk's points to keep, so that only one
    chunk and the points kept are held at a time (a tile's window of a large file)."""
    import laspy

    with laspy.open(fh, closefd=False) as reader:
        header = reader.header
        if value is not None:
            value = value_dimension(header.point_format, value, path)
        names = [*_FIELDS, VALUE] if value is not None else list(_FIELDS)
        total = header.point_count if n < 0 else n
        if keep is not None:
            return header, *_kept_records(reader, total, value, names, keep)
        xyz = np.empty((total, 3))
        fields = {name: np.empty(total, np.float64 if name == VALUE else np.uint8)
                  for name in names}  # fmt: skip
        done = 0
        while done < total:
            pts = reader.read_points(min(total - done, CHUNK_POINTS))
            k = len(pts)
            if k == 0:
                break
            cols, parts = _chunk(pts, value)
            del pts
            for j in range(3):
                xyz[done : done + k, j] = cols[j]
            for name, part in zip(names, parts, strict=True):
                fields[name][done : done + k] = part
            done += k
    if done < total:
        xyz = xyz[:done].copy()
        fields = {name: v[:done].copy() for name, v in fields.items()}
    return header, xyz, fields


def _kept_records(reader, total: int, value, names, keep):
    """(xyz, fields) of the points ``keep`` keeps, chunk by chunk (see :func:`_read_records`)."""
    parts, left = [], total
    while left > 0:
        pts = reader.read_points(min(left, CHUNK_POINTS))
        if len(pts) == 0:
            break
        left -= len(pts)
        xyz, fields = _chunk(pts, value)
        del pts
        mask = keep(np.column_stack(xyz), dict(zip(names, fields, strict=True)))
        if not mask.all():
            xyz, fields = [v[mask] for v in xyz], [v[mask] for v in fields]
        parts.append((xyz, fields))
    if not parts:
        return np.empty((0, 3)), {name: np.empty(0, np.float64 if name == VALUE else np.uint8)
                                  for name in names}  # fmt: skip
    xyz = np.column_stack([np.concatenate([p[0][k] for p in parts]) for k in range(3)])
    fields = {name: np.concatenate([p[1][k] for p in parts]) for k, name in enumerate(names)}
    return xyz, fields


def _read_file(fh, size: int, path: str, skip_bad_rows: bool, value=None, keep=None):
    """(header, xyz, fields, warnings) of an open LAS/LAZ file (``value``, ``keep``: see
    :func:`_read_records`)."""
    from laspy.errors import LaspyException

    lay = check_layout(fh, size, path)
    n, warnings = _points_to_read(lay, path, skip_bad_rows)
    log = logging.getLogger("laspy")
    catcher = _LogRecords()
    log.addHandler(catcher)
    try:
        fh.seek(0)
        header, xyz, cls = _read_records(fh, n, value, path, keep)
    except InputError:  # no such --value dimension
        raise
    except (LaspyException, OSError, ValueError, EOFError) as exc:
        raise InputError(f"{path}: not a readable LAS/LAZ file ({first_line(exc)})") from None
    except LazrsError as exc:  # the decompressor ran out of data, or met nonsense
        declared = f"the header declares {lay.point_count:,} points but " if lay else ""
        raise InputError(
            f"{path}: truncated or damaged LAZ file: {declared}the compressed data cannot be "
            f"read ({first_line(exc)})"
        ) from None
    finally:
        log.removeHandler(catcher)
    warnings += [f"{path}: {m}" for m in catcher.messages]
    return header, xyz, cls, warnings


#: Left out by default (``classes=None``), as WhiteboxTools does: noise (low 7, high 18).
NOISE_CLASSES = (7, 18)


_DEFAULT_OUT = ("noise (class 7/18)", "withheld", "overlap")


def _default_mask(fields) -> tuple[np.ndarray, tuple]:
    """The points kept by default (no noise class, not withheld, not overlap) and how many of
    each of :data:`_DEFAULT_OUT` went."""
    cls = fields["classification"]
    noise = np.isin(cls, np.asarray(NOISE_CLASSES, dtype=cls.dtype))
    withheld = fields["withheld"] != 0
    overlap = (fields["overlap"] != 0) & ~noise & ~withheld
    withheld &= ~noise
    return ~(noise | withheld | overlap), (int(noise.sum()), int(withheld.sum()),
                                            int(overlap.sum()))  # fmt: skip


def _default_note(path: str, counts) -> list[str]:
    said = [f"{k:,} {what}" for k, what in zip(counts, _DEFAULT_OUT, strict=True) if k]
    if not said:
        return []
    return [f"{path}: left out {', '.join(said)} point(s) by default (--classes all keeps them)"]


def _return_filter(fields, returns: str) -> np.ndarray:
    if returns == "first":
        return fields["return_number"] <= 1
    if returns == "last":
        return fields["return_number"] >= fields["number_of_returns"]
    return np.ones(len(fields["return_number"]), dtype=bool)


def _filter_mask(fields, classes, returns) -> tuple[np.ndarray, tuple]:
    """(the points the class and return filters keep, the default filter's counts)."""
    counts = (0, 0, 0)
    if classes is None:
        keep, counts = _default_mask(fields)
    elif classes == "all":
        keep = np.ones(len(fields["classification"]), dtype=bool)
    else:
        cls = fields["classification"]
        keep = np.isin(cls, np.asarray(list(classes), dtype=cls.dtype))
    return keep & _return_filter(fields, returns), counts


def _class_filter(path: str, xyz, fields, classes, returns="all", may_empty=False):
    """(kept xyz, number filtered out, info lines, the kept rows' mask or None for all).
    ``classes``: None (the default: noise, withheld and overlap points left out), ``"all"`` or
    the codes to keep; no point left is an error listing the classes present."""
    cls = fields["classification"]
    keep, counts = _filter_mask(fields, classes, returns)
    notes = _default_note(path, counts)
    if not keep.any() and may_empty:  # a tile's window may hold none of the classes
        return xyz[keep], int(len(keep)), notes, keep
    if not keep.any():
        present, count = np.unique(cls, return_counts=True)
        listing = ", ".join(
            f"{int(c)} ({int(k)} points)" for c, k in zip(present, count, strict=True)
        )
        if classes is None or classes == "all":
            raise InputError(f"{path}: no point is left by --returns {returns} (and the default "
                             f"filters); the classes present are: {listing}")  # fmt: skip
        wanted = ",".join(str(c) for c in classes)
        raise InputError(f"{path}: no point has class {wanted}; the classes present are: {listing}")
    if keep.all():
        return xyz, 0, notes, None
    return compact_rows(xyz, keep), int(len(keep) - keep.sum()), notes, keep


def compact_rows(xyz: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """``xyz[keep]`` made in the memory of ``xyz`` (which is consumed): the kept rows are moved
    forward a chunk at a time and the array shrunk, so no second full-size array is made."""
    w = 0
    for a in range(0, len(xyz), CHUNK_POINTS):
        rows = np.flatnonzero(keep[a : a + CHUNK_POINTS]) + a
        xyz[w : w + len(rows)] = xyz[rows]  # rows >= w: the rows still to move are intact
        w += len(rows)
    if xyz.base is None and xyz.flags.owndata:
        xyz.resize((w, 3), refcheck=False)  # realloc: the tail goes back to the system
        return xyz
    return xyz[:w].copy()


def _check_coordinates(path: str, xyz, header) -> None:
    """Scaled integers cannot be NaN, but a header scale/offset can make them overflow."""
    if all_usable(xyz):
        return
    bad = ~np.isfinite(xyz).all(axis=1) | beyond_limit(xyz)
    if bad.any():
        i = int(np.argmax(bad))
        scales = ", ".join(f"{v:g}" for v in header.scales)
        offsets = ", ".join(f"{v:g}" for v in header.offsets)
        raise InputError(
            f"{path}: {int(bad.sum()):,} points have coordinates out of range (the first: "
            f"{xyz[i, 0]:g}, {xyz[i, 1]:g}, {xyz[i, 2]:g}; header scale {scales}, offset "
            f"{offsets}): x and y must lie within +-{COORD_LIMIT:g}, z must be finite"
        )


def las_extent(path: str) -> tuple:
    """``(xmin, ymin, xmax, ymax, points)`` from a LAS/LAZ file's header (nothing else read)."""
    import laspy
    from laspy.errors import LaspyException

    try:
        with laspy.open(path) as reader:
            h = reader.header
            return (float(h.mins[0]), float(h.mins[1]), float(h.maxs[0]), float(h.maxs[1]),
                    int(h.point_count))  # fmt: skip
    except (LaspyException, OSError, ValueError, EOFError) as exc:
        raise InputError(f"{path}: not a readable LAS/LAZ file ({first_line(exc)})") from None


def in_window(xyz: np.ndarray, window) -> np.ndarray:
    """(n,) bool: the rows whose x, y lie in the closed box ``window``."""
    x0, y0, x1, y1 = window
    x, y = xyz[:, 0], xyz[:, 1]
    return (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)


def _outside(path: str, window, value=None):
    """The FilePoints of a file whose header bounds miss ``window`` (nothing read), or None."""
    import laspy

    x0, y0, x1, y1, _ = las_extent(path)
    if not (x0 > window[2] or x1 < window[0] or y0 > window[3] or y1 < window[1]):
        return None
    with laspy.open(path) as reader:
        crs, problem, warnings = header_crs(reader.header, path)
        field = None if value is None else value_dimension(reader.header.point_format, value, path)
    return FilePoints(xyz=np.empty((0, 3)), crs=crs, crs_problem=problem, warnings=warnings,
                      **_no_values(field))  # fmt: skip


def _no_values(field) -> dict:
    """The value fields of a FilePoints without rows."""
    return {} if field is None else {"value": np.empty(0), "value_field": field}


def _bad_values(path: str, field: str, xyz, values, skip_bad_rows: bool):
    """(xyz, values, rows skipped, warnings): a point whose ``--value`` is NaN or infinite (a
    floating-point extra-bytes dimension) is a bad row, as a bad z is in text."""
    bad = ~np.isfinite(values)
    if not bad.any():
        return xyz, values, 0, []
    n_bad = int(bad.sum())
    warnings = _bad_said(path, field, n_bad, int(np.argmax(bad)), values[bad][0], skip_bad_rows)
    return xyz[~bad], values[~bad], n_bad, warnings


def _bad_said(path: str, field: str, n_bad: int, first: int, first_value, skip: bool) -> list:
    """The warning (``skip``) or the error of ``n_bad`` bad values, the first at row ``first``
    (from 0) of the points kept."""
    what = f"{n_bad:,} point(s) have a {field} that is not a finite number (the first: point " \
           f"{first + 1:,}, {first_value!r})"  # fmt: skip
    if not skip:
        raise InputError(f"{path}: {what}; use --skip-bad-rows to skip them",
                         param="skip_bad_rows")  # fmt: skip
    return [f"{path}: skipped {what}"]


def las_info(path: str) -> FilePoints:
    """A LAS/LAZ file's header as a FilePoints: its CRS, and the corners of its header bounds
    as the points (nothing else read)."""
    import laspy
    from laspy.errors import LaspyException

    try:
        with laspy.open(path) as reader:
            h = reader.header
            crs, problem, warnings = header_crs(h, path)
            corners = np.array([h.mins, h.maxs], dtype=np.float64)
    except (LaspyException, OSError, ValueError, EOFError) as exc:
        raise InputError(f"{path}: not a readable LAS/LAZ file ({first_line(exc)})") from None
    return FilePoints(xyz=corners, crs=crs, crs_problem=problem, warnings=warnings)


def is_copc(path: str) -> bool:
    """Whether ``path`` is a COPC file (LAS 1.4 whose first VLR is the COPC info record)."""
    try:
        with open(path, "rb") as fh:
            lay = _parse_header(fh.read(375), os.fstat(fh.fileno()).st_size)
            if lay is None or not lay.compressed or lay.n_vlrs < 1:
                return False
            fh.seek(lay.header_size)
            head = fh.read(_VLR_HEADER)
    except OSError:
        return False
    return (
        len(head) == _VLR_HEADER
        and head[2:18].rstrip(b"\0") == b"copc"
        and (_u("H", head, 18) == 1)
    )


def _read_copc(path: str, window, value=None):
    """(header, xyz, fields) of the points of a COPC file in ``window``: only the octree
    nodes that meet it are decompressed (laspy's CopcReader); ``value`` as in
    :func:`_read_records`."""
    import laspy
    from laspy.copc import Bounds
    from laspy.errors import LaspyException

    try:
        with laspy.CopcReader.open(path) as reader:
            header = reader.header
            pad = np.asarray(header.scales[:2], dtype=np.float64)  # a unit of the file's grid
            box = Bounds(mins=np.array(window[:2], dtype=np.float64) - pad,
                         maxs=np.array(window[2:], dtype=np.float64) + pad)  # fmt: skip
            pts = reader.query(bounds=box)
    except (LaspyException, LazrsError, OSError, ValueError, EOFError) as exc:
        raise InputError(f"{path}: not a readable COPC file ({first_line(exc)})") from None
    if value is not None:
        value = value_dimension(header.point_format, value, path)
    cols, parts = _chunk(pts, value)
    xyz = np.column_stack(cols)
    names = [*_FIELDS, VALUE] if value is not None else list(_FIELDS)
    fields = dict(zip(names, parts, strict=True))
    inside = in_window(xyz, window)
    return header, xyz[inside], {k: v[inside] for k, v in fields.items()}


def read_las(path: str, *, stream=None, classes=None, skip_bad_rows=False, returns="all",
             window=None, value=None):  # fmt: skip
    """Read one LAS/LAZ file (or ``stream``) into a FilePoints.

    The header's sizes are checked against the file first (:func:`check_layout`); an
    uncompressed file that holds fewer points than its header declares is an error, or with
    ``skip_bad_rows`` the points that are there with a warning naming both counts. With
    ``window`` (xmin, ymin, xmax, ymax; a file only) only the points inside it are kept, before
    the class filter: a file whose header bounds miss it is not read at all, a COPC file
    (:func:`is_copc`) decompresses only the octree nodes that meet it, any other is read in
    chunks that keep only the window's points; a window may hold no point, and none of the
    ``classes``. ``value``: a dimension (:func:`value_dimension`) read into
    ``FilePoints.value``.
    """
    windowed = window is not None and stream is None
    if windowed:
        missed = _outside(path, window, value)
        if missed is not None:
            return missed
    if stream is not None:
        data = stream.read()
        fh = io.BytesIO(data)
        header, xyz, cls, warnings = _read_file(fh, len(data), path, skip_bad_rows, value)
    elif windowed and is_copc(path):
        (header, xyz, cls), warnings = _read_copc(path, window, value), []
    else:
        with open(path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            keep = (lambda xyz, _: in_window(xyz, window)) if windowed else None
            header, xyz, cls, warnings = _read_file(fh, size, path, skip_bad_rows, value, keep)
    field = None if value is None else value_dimension(header.point_format, value, path)
    if xyz.shape[0] == 0 and not windowed:
        raise InputError(f"{path}: the LAS file holds no points")
    if windowed and not len(xyz):
        crs, problem, crs_warnings = header_crs(header, path)
        return FilePoints(xyz=np.empty((0, 3)), crs=crs, crs_problem=problem,
                          warnings=crs_warnings + warnings, **_no_values(field))  # fmt: skip
    xyz, n_filtered, notes, kept = _class_filter(path, xyz, cls, classes, returns, windowed)
    _check_coordinates(path, xyz, header)
    values, n_bad = None, 0
    if value is not None:
        values = cls[VALUE] if kept is None else cls[VALUE][kept]
        xyz, values, n_bad, bad_warnings = _bad_values(path, field, xyz, values, skip_bad_rows)
        warnings += bad_warnings
    crs, problem, crs_warnings = header_crs(header, path)
    return FilePoints(
        xyz=np.ascontiguousarray(xyz),
        crs=crs,
        crs_problem=problem,
        warnings=crs_warnings + warnings,
        n_bad_rows=n_bad,
        n_filtered=n_filtered,
        notes=notes,
        value=values,
        value_field=field,
    )


def scan_las(path: str, visit, *, classes=None, skip_bad_rows=False, returns="all", value=None):
    """Read a LAS/LAZ file chunk by chunk, handing each chunk's points that the class and
    return filters keep to ``visit(xyz)`` (in file order; one chunk is held at a time) -- with
    ``value`` (a dimension, :func:`value_dimension`) ``visit(xyz, values)``, the points whose
    value is not a finite number left out with ``skip_bad_rows`` (else an error naming the
    first, as :func:`read_las` says it). Returns the file's FilePoints without points: its
    CRS, warnings, notes and counts."""
    filtered, counts, box, seen = [0], np.zeros(3, np.int64), [], {"rows": 0, "bad": 0}

    def keep(xyz, fields):
        mask, out = _filter_mask(fields, classes, returns)
        counts[:] += out
        filtered[0] += int(len(mask) - mask.sum())
        xyz = xyz[mask] if not mask.all() else xyz
        if not all_usable(xyz):
            _check_coordinates(path, xyz, box[0])
        if value is None:
            if len(xyz):
                visit(np.ascontiguousarray(xyz))
        else:
            values = fields[VALUE][mask] if not mask.all() else fields[VALUE]
            bad = ~np.isfinite(values)
            if bad.any():
                if not seen["bad"]:
                    seen["first"] = seen["rows"] + int(np.argmax(bad))
                    seen["value"] = values[bad][0]
                seen["bad"] += int(bad.sum())
                xyz, values = xyz[~bad], values[~bad]
            seen["rows"] += int(len(bad))
            if len(xyz) and not (seen["bad"] and not skip_bad_rows):
                visit(np.ascontiguousarray(xyz), np.ascontiguousarray(values))
        return np.zeros(len(mask), dtype=bool)

    with open(path, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        lay = check_layout(fh, size, path)
        box.append(lay)  # its scales and offsets, for a coordinate error's message
        header, _, _, warnings = _read_file(fh, size, path, skip_bad_rows, value, keep=keep)
    if header.point_count == 0:
        raise InputError(f"{path}: the LAS file holds no points")
    field = None if value is None else value_dimension(header.point_format, value, path)
    n_bad = seen["bad"]
    if n_bad:
        warnings += _bad_said(path, field, n_bad, seen["first"], seen["value"], skip_bad_rows)
    crs, problem, crs_warnings = header_crs(header, path)
    return FilePoints(xyz=np.empty((0, 3)), crs=crs, crs_problem=problem,
                      warnings=crs_warnings + warnings, n_filtered=filtered[0], n_bad_rows=n_bad,
                      notes=_default_note(path, counts.tolist()), **_no_values(field))  # fmt: skip
