"""LAS/LAZ points via laspy (lazrs backend): scaled coordinates, class filter, header CRS.

The CRS records of the header are inspected one by one instead of trusting
``LasHeader.parse_crs()`` alone, because that returns None both for "no CRS record" and for an
empty WKT record; the two deserve different messages (a warning vs. an error asking for --crs).
"""

from __future__ import annotations

import io

import numpy as np

from tinbuild.errors import InputError
from tinbuild.io.points import FilePoints, first_line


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
            from pyproj import CRS

            return (
                CRS.from_wkt(text),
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


#: Points decompressed at a time when a window is read.
CHUNK_POINTS = 1_000_000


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


def _read_window(path: str, classes, window):
    """The points of ``path`` inside the closed box ``window``: a file whose header bounds miss
    it is not read at all, the others in chunks of :data:`CHUNK_POINTS` (memory: one chunk plus
    the points kept)."""
    import laspy
    from laspy.errors import LaspyException

    wanted = None if classes is None else np.asarray(list(classes))
    parts, n_filtered = [], 0
    try:
        with laspy.open(path) as reader:
            h = reader.header
            if h.point_count == 0:
                raise InputError(f"{path}: the LAS file holds no points")
            crs, problem, warnings = header_crs(h, path)
            x0, y0, x1, y1 = window
            if not (h.mins[0] > x1 or h.maxs[0] < x0 or h.mins[1] > y1 or h.maxs[1] < y0):
                for chunk in reader.chunk_iterator(CHUNK_POINTS):
                    xyz = np.column_stack([np.asarray(chunk.x, dtype=np.float64),
                                           np.asarray(chunk.y, dtype=np.float64),
                                           np.asarray(chunk.z, dtype=np.float64)])  # fmt: skip
                    keep = in_window(xyz, window)
                    if wanted is not None:
                        cls = np.asarray(chunk.classification)
                        of_class = np.isin(cls, wanted.astype(cls.dtype))
                        n_filtered += int((keep & ~of_class).sum())
                        keep &= of_class
                    parts.append(xyz[keep])
    except (LaspyException, OSError, ValueError, EOFError) as exc:
        raise InputError(f"{path}: not a readable LAS/LAZ file ({first_line(exc)})") from None
    xyz = np.concatenate(parts) if parts else np.empty((0, 3))
    if not np.isfinite(xyz).all():
        raise InputError(f"{path}: points with non-finite coordinates (bad header scale/offset)")
    return FilePoints(xyz=np.ascontiguousarray(xyz), crs=crs, crs_problem=problem,
                      warnings=warnings, n_filtered=n_filtered)  # fmt: skip


def read_las(path: str, *, stream=None, classes=None, window=None):
    """Read one LAS/LAZ file (or ``stream``) into a FilePoints.

    With ``window`` (xmin, ymin, xmax, ymax; a file only) only the points inside it are kept
    (:func:`_read_window`); a window may hold none, and none of the ``classes``.
    """
    import laspy
    from laspy.errors import LaspyException

    if window is not None and stream is None:
        return _read_window(path, classes, window)
    try:
        if stream is not None:
            las = laspy.read(io.BytesIO(stream.read()))
        else:
            las = laspy.read(path)
    except (LaspyException, OSError, ValueError, EOFError) as exc:
        raise InputError(f"{path}: not a readable LAS/LAZ file ({first_line(exc)})") from None

    n = len(las.points)
    if n == 0:
        raise InputError(f"{path}: the LAS file holds no points")
    xyz = np.column_stack(
        [
            np.asarray(las.x, dtype=np.float64),
            np.asarray(las.y, dtype=np.float64),
            np.asarray(las.z, dtype=np.float64),
        ]
    )
    n_filtered = 0
    if classes is not None:
        cls = np.asarray(las.classification)
        keep = np.isin(cls, np.asarray(list(classes), dtype=cls.dtype))
        n_filtered = int(n - keep.sum())
        if not keep.any():
            present, count = np.unique(cls, return_counts=True)
            listing = ", ".join(
                f"{int(c)} ({int(k)} points)" for c, k in zip(present, count, strict=True)
            )
            wanted = ",".join(str(c) for c in classes)
            raise InputError(
                f"{path}: no point has class {wanted}; the classes present are: {listing}"
            )
        xyz = xyz[keep]
    bad = ~np.isfinite(xyz).all(axis=1)
    if bad.any():  # scaled integers cannot be NaN; a scale of inf/NaN in the header can
        raise InputError(
            f"{path}: {int(bad.sum())} points have non-finite coordinates (bad header scale/offset)"
        )

    crs, problem, warnings = header_crs(las.header, path)
    return FilePoints(
        xyz=np.ascontiguousarray(xyz),
        crs=crs,
        crs_problem=problem,
        warnings=warnings,
        n_bad_rows=0,
        n_filtered=n_filtered,
    )
