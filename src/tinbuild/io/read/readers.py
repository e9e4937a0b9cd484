"""Read elevation points from any supported input and merge them: :func:`read_points`.

The format comes from the extension (``--input-format`` overrides it); each file is read by its
reader (:mod:`tinbuild.io.read.text`, :mod:`tinbuild.io.read.vector_in`,
:mod:`tinbuild.io.read.lidar`) into a
:class:`FilePoints`; then the CRSs are reconciled (``--crs`` wins, ``--to-crs`` reprojects, a
conflict is an error) and the rows are concatenated in input order. Nothing is dropped silently:
skipped rows are counted in ``n_bad_rows``, class-filtered LAS points in ``n_filtered``, and
every suspicious thing becomes a one-line message in ``warnings``.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from tinbuild import crs as crsmod
from tinbuild.errors import CRSError, InputError, opt
from tinbuild.formats import input_format_of
from tinbuild.io.read.points import FilePoints
from tinbuild.io.read.text import read_text

if TYPE_CHECKING:  # pragma: no cover
    import pyproj


@dataclass
class PointCloud:
    xyz: np.ndarray  # (N, 3) float64, all input rows kept in input order (merged over files)
    crs: pyproj.CRS | None  # after --crs / --to-crs handling
    warnings: list[str]  # one-line human messages for stderr
    n_bad_rows: int  # rows skipped with skip_bad_rows=True
    n_filtered: int  # LAS points removed by the class filter
    sources: list[str]  # the input paths ("-" for stdin)
    source_of_row: np.ndarray  # (N,) int32 index into sources
    notes: list[str] = field(default_factory=list)  # info lines of the readers
    n_outside_window: int = 0  # rows read and left out by window= (LAS: not even read)
    value: np.ndarray | None = None  # (N,) float64: the value= of each row (None without it)
    value_fields: list = field(default_factory=list)  # per input: where the value came from
    n_points: int = -1  # rows of xyz (kept when the pipeline frees xyz; -1: not set)

    def __post_init__(self):
        if self.n_points < 0 and self.xyz is not None:
            self.n_points = len(self.xyz)


def _check_readable(path: str) -> None:
    if not os.path.exists(path):
        raise InputError(f"{path}: no such file")
    if os.path.isdir(path) and os.path.splitext(path)[1].lower() != ".gdb":
        raise InputError(f"{path}: is a directory, not a file")
    if not os.access(path, os.R_OK):
        raise InputError(f"{path}: cannot read the file (permission denied)")


def read_las(*args, **kwargs) -> FilePoints:
    """:func:`tinbuild.io.read.lidar.read_las`, imported on first use: a text input needs neither
    that module nor lazrs (3-4 ms of a tiny job)."""
    from tinbuild.io.read.lidar import read_las as read

    return read(*args, **kwargs)


def read_vector(*args, **kwargs) -> FilePoints:
    """:func:`tinbuild.io.read.vector_in.read_vector`, imported on first use (a text input does not
    need it)."""
    from tinbuild.io.read.vector_in import read_vector as read

    return read(*args, **kwargs)


def read_raster(*args, **kwargs) -> FilePoints:
    """:func:`tinbuild.io.read.raster_in.read_raster`, imported on first use (rasterio)."""
    from tinbuild.io.read.raster_in import read_raster as read

    return read(*args, **kwargs)


def _read_one(path, fmt, *, x, y, z, classes, skip_bad_rows, stdin, layer=None,
              returns="all", window=None, value=None, band=None) -> FilePoints:  # fmt: skip
    if path == "-":
        stream = stdin if stdin is not None else sys.stdin.buffer
        if fmt == "csv":
            return read_text("-", stream=stream, x=x, y=y, z=z, skip_bad_rows=skip_bad_rows,
                             value=value)  # fmt: skip
        if fmt == "las":
            return read_las("-", stream=stream, classes=classes, skip_bad_rows=skip_bad_rows,
                            returns=returns, value=value)  # fmt: skip
        what = "a raster" if fmt == "raster" else "vector points"
        raise InputError(f"-: {what} cannot be read from stdin; give a file name")
    _check_readable(path)
    if fmt == "csv":
        return read_text(path, x=x, y=y, z=z, skip_bad_rows=skip_bad_rows, value=value)
    if fmt == "vector":
        return read_vector(path, x=x, y=y, z=z, skip_bad_rows=skip_bad_rows, layer=layer,
                           value=value)  # fmt: skip
    if fmt == "raster":
        return read_raster(path, band=band, window=window, value=value)
    return read_las(path, classes=classes, skip_bad_rows=skip_bad_rows, returns=returns,
                    window=window, value=value)  # fmt: skip


def _ignored_column_options(path: str, fmt: str, x, y, z) -> list[str]:
    if fmt == "las" and (x is not None or y is not None or z is not None):
        return [f"{path}: --x/--y/--z are ignored for LAS/LAZ input (x, y, z are the point's)"]
    if fmt == "raster" and (x is not None or y is not None or z is not None):
        return [f"{path}: --x/--y/--z are ignored for a raster input (x, y are the cell "
                "centres, z the band's value)"]  # fmt: skip
    return []


def _check_band(band, formats) -> None:
    """``band`` selects a band of raster inputs: an error without one."""
    if band is None:
        return
    if "raster" not in formats:
        raise InputError(
            f"{opt('band')} selects a band of raster inputs, but no input is a raster",
            param="band",
        )


def _check_classes(classes):
    """The sorted distinct LAS classes to keep; None (the default filters) or "all" as given."""
    if classes is None or classes == "all":
        return classes
    try:
        classes = sorted({int(c) for c in classes}) or None
    except (TypeError, ValueError):
        raise InputError(
            f"--classes: {classes!r} is not a list of integers", param="classes"
        ) from None
    if classes is not None and not all(0 <= c <= 255 for c in classes):
        raise InputError(f"--classes: LAS classes are 0..255, got {classes}", param="classes")
    return classes


def _parse_crs_option(value, option: str, param: str):
    """``crs`` / ``to_crs`` parsed, or None; a CRSError names the parameter."""
    if value is None:
        return None
    try:
        return crsmod.parse_crs(value, option)
    except CRSError as exc:
        exc.param = param
        raise


def _source_crss(sources, files, override, warnings) -> list:
    """The CRS each input is in: ``--crs`` where given (with a note when it differs from the
    file's), else the file's own; a file with an unusable CRS and no ``--crs`` is an error."""
    src_crs: list = []
    for path, fp in zip(sources, files, strict=True):
        if override is not None:
            if fp.crs_problem is not None:
                warnings.append(
                    f"{path}: ignoring its unusable CRS ({fp.crs_problem}); using --crs"
                )
            elif fp.crs is not None and not crsmod.crs_equal(fp.crs, override):
                warnings.append(
                    f"{path}: --crs {crsmod.crs_label(override)} overrides the file's CRS "
                    f"{crsmod.crs_label(fp.crs)}"
                )
            src_crs.append(override)
        else:
            if fp.crs_problem is not None:
                raise CRSError(f"{path}: {fp.crs_problem}; pass --crs to set the CRS", param="crs")
            src_crs.append(fp.crs)
    return src_crs


def _distinct_crss(sources, src_crs, target, warnings) -> list:
    """The distinct horizontal CRSs of the inputs (an error when they differ without
    ``--to-crs``).

    Inputs are compatible when their horizontal CRSs agree (x, y is what the TIN is built on);
    a differing vertical part (EPSG:7415 = RD New + NAP vs EPSG:28992 = RD New) is a warning.
    """
    distinct: list = []
    for path, c in zip(sources, src_crs, strict=True):
        if c is None:
            continue
        same = [
            d
            for d in distinct
            if crsmod.crs_equal(crsmod.horizontal_crs(c), crsmod.horizontal_crs(d))
        ]
        if not same:
            distinct.append(c)
        elif not crsmod.crs_equal(c, same[0]):
            warnings.append(
                f"{path}: its CRS {crsmod.crs_label(c)} has the same horizontal system as "
                f"{crsmod.crs_label(same[0])} but differs in the vertical part; the z values "
                f"are merged as they are"
            )
    if len(distinct) > 1 and target is None:
        listing = "; ".join(
            f"{p}: {crsmod.crs_label(c)}" for p, c in zip(sources, src_crs, strict=True)
        )
        raise CRSError(
            f"the inputs have different CRSs ({listing}); pass --to-crs to reproject them to "
            f"one CRS, or --crs to override",
            param="to_crs",
        )
    return distinct


def _fill_missing_crs(sources, src_crs, distinct, target, warnings) -> None:
    """Inputs without a CRS take the one CRS of the others (with a note); none at all is a
    warning, or an error with ``--to-crs``."""
    missing = [i for i, c in enumerate(src_crs) if c is None]
    if missing and distinct:
        if len(distinct) > 1:
            raise CRSError(
                f"{sources[missing[0]]} has no CRS and the other inputs have different ones; "
                f"pass --crs",
                param="crs",
            )
        for i in missing:
            warnings.append(
                f"{sources[i]}: no CRS; assuming {crsmod.crs_label(distinct[0])} like the "
                f"other input(s)"
            )
            src_crs[i] = distinct[0]
    if not distinct:
        if target is not None:
            raise CRSError(
                "--to-crs needs the CRS of the input, but none has one; pass --crs to set it",
                param="to_crs",
            )
        names = ", ".join(sources)
        warnings.append(
            f"{names}: no CRS (no --crs, no .prj sidecar, no CRS in the file); the outputs "
            f"will have none"
        )


def _area_warnings(sources, files, src_crs, warnings) -> None:
    """Each input's CRS checked against its coordinates (the centre of their extent)."""
    for path, fp, c in zip(sources, files, src_crs, strict=True):
        if c is None or fp.xyz.shape[0] == 0:
            continue
        message = crsmod.area_of_use_warning(fp.xyz[:, :2], c, path)
        if message is not None:
            warnings.append(message)


def _merge(sources, files, src_crs, target, warnings):
    """(xyz, source_of_row): every input's rows, reprojected to ``target`` where given, in
    input order; each input's CRS is first checked against its coordinates."""
    _area_warnings(sources, files, src_crs, warnings)
    xyz_parts = []
    for fp, c in zip(files, src_crs, strict=True):
        xyz = fp.xyz
        if target is not None and not crsmod.crs_equal(c, target):
            xyz = xyz.copy()
            xyz[:, :2] = crsmod.reproject_xy(xyz[:, :2], c, target)
        xyz_parts.append(xyz)
    if len(xyz_parts) == 1:  # one input: its array itself, and no per-row source numbers
        xyz = np.ascontiguousarray(xyz_parts[0], dtype=np.float64)
        return xyz, np.broadcast_to(np.int32(0), (xyz.shape[0],))
    counts = [part.shape[0] for part in xyz_parts]
    xyz = np.concatenate(xyz_parts, axis=0).astype(np.float64, copy=False)
    xyz_parts.clear()
    for fp in files:  # the merged array holds them now: free each input's own
        fp.xyz = None
    return xyz, np.repeat(np.arange(len(files), dtype=np.int32), counts)


def _unit_notes(xyz, final_crs, warnings, named=()) -> None:
    """A note on feet, and a warning when the coordinates look like degrees: by their range, or
    (``named``: the text inputs whose x, y columns are named lon/lat) by their header, 0..360
    longitudes included."""
    if final_crs is not None:
        unit, _ = crsmod.horizontal_unit(final_crs)
        if "foot" in unit.lower() or "feet" in unit.lower():
            warnings.append(
                f"note: {crsmod.crs_label(final_crs)} has its x and y in {unit}; lengths and "
                f"areas of the TIN are in that unit"
            )
    if not xyz.shape[0]:
        return
    if crsmod.looks_like_degrees(xyz[:, :2], final_crs):
        why = (
            f"the CRS {crsmod.crs_label(final_crs)} is geographic"
            if final_crs is not None
            else "there is no CRS and every |x| <= 180, |y| <= 90"
        )
    elif final_crs is None and named and _degree_range(xyz):
        why = f"there is no CRS and the columns of {', '.join(named)} are named lon/lat"
    else:
        return
    warnings.append(
        f"the coordinates look like degrees ({why}): a planar TIN in degrees is distorted; "
        f"use --to-crs to reproject to a projected CRS"
        + ("" if final_crs is not None else " (after --crs), or --crs if they are not degrees")
    )


def _degree_range(xyz) -> bool:
    """Longitudes in -180..360 (both conventions) and latitudes in -90..90."""
    x, y = xyz[:, 0], xyz[:, 1]
    return bool(x.min() >= -180 and x.max() <= 360 and np.abs(y).max() <= 90)


def _reconcile(sources, files, override, target, warnings):
    """(the CRS of each input, the points' CRS): see :func:`read_points`."""
    src_crs = _source_crss(sources, files, override, warnings)
    distinct = _distinct_crss(sources, src_crs, target, warnings)
    _fill_missing_crs(sources, src_crs, distinct, target, warnings)
    return src_crs, target if target is not None else (distinct[0] if distinct else None)


def read_input(path: str, *, input_format=None, x=None, y=None, z=None, classes=None,
               skip_bad_rows=False, layer=None, returns="all",
               value=None, band=None) -> FilePoints:  # fmt: skip
    """One input file's points, as its reader gives them (no CRS handling: see
    :func:`reconcile`; ``value``: as :func:`read_points` reads it)."""
    fmt = input_format_of(path, input_format)
    fp = _read_one(path, fmt, x=x, y=y, z=z, classes=_check_classes(classes), stdin=None,
                   skip_bad_rows=skip_bad_rows, layer=layer, returns=returns,
                   value=value, band=band if fmt == "raster" else None)  # fmt: skip
    fp.warnings = _ignored_column_options(path, fmt, x, y, z) + fp.warnings
    return fp


def reconcile(sources, files, *, crs=None, to_crs=None, reprojected=None) -> tuple:
    """``(crs, warnings)`` of the inputs ``sources`` whose readers gave ``files`` (FilePoints;
    their ``xyz`` may be any points spanning each file's extent, e.g. its corners), as
    :func:`read_points` finds them: ``crs`` overrides, ``to_crs`` is the CRS they are
    reprojected to (``reprojected``: the same points there, for the degrees check), different
    CRSs are a CRSError without it, the coordinates are checked against each CRS's area of use
    and for degrees."""
    warnings: list[str] = []
    override = _parse_crs_option(crs, "--crs", "crs")
    target = _parse_crs_option(to_crs, "--to-crs", "to_crs")
    src_crs, final_crs = _reconcile(sources, files, override, target, warnings)
    _area_warnings(sources, files, src_crs, warnings)
    parts = reprojected if reprojected is not None else [fp.xyz for fp in files]
    xyz = np.concatenate(parts) if len(parts) else np.empty((0, 3))
    named = [p for p, fp in zip(sources, files, strict=True) if fp.degrees_by_name]
    _unit_notes(xyz, final_crs, warnings, named)
    return final_crs, warnings


def source_crss(sources, files, *, crs=None, to_crs=None) -> tuple:
    """``(the CRS of each input, the points' CRS)``, as :func:`read_points` takes them
    (``crs`` overrides; with ``to_crs`` the points' CRS is that one); raises a CRSError
    where it does."""
    override = _parse_crs_option(crs, "--crs", "crs")
    target = _parse_crs_option(to_crs, "--to-crs", "to_crs")
    return _reconcile(sources, files, override, target, [])


def read_points(
    paths,
    *,
    input_format=None,
    x=None,
    y=None,
    z=None,
    classes=None,
    skip_bad_rows=False,
    crs=None,
    to_crs=None,
    stdin=None,
    layer=None,
    returns="all",
    window=None,
    value=None,
    band=None,
) -> PointCloud:
    """Read and merge the points of ``paths`` (a path, "-" for stdin, or a sequence of them).

    x, y, z: column name or 1-based index for text (z: attribute name for vector points).
    classes: LAS classification codes to keep. crs: overrides the files' CRS. to_crs: reproject
    x, y to it. window: keep only the points inside this closed box (xmin, ymin, xmax, ymax;
    after ``to_crs``); LAS/LAZ files are then chosen by their header bounds and read in chunks
    (without ``to_crs``), the other inputs filtered once read. value: a LAS dimension, text
    column (name or 1-based number) or vector attribute read per point into
    ``PointCloud.value`` (its rows follow ``xyz``'s). band: the band of raster inputs (1-based,
    default 1; every data cell's centre is a point, :mod:`tinbuild.io.read.raster_in`). Raises
    InputError / CRSError with one-line messages.
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    sources = [os.fspath(p) for p in paths]
    if not sources:
        raise InputError("no input file given")
    if sources.count("-") > 1:
        raise InputError("stdin ('-') can be given only once")
    classes = _check_classes(classes)
    override = _parse_crs_option(crs, "--crs", "crs")
    target = _parse_crs_option(to_crs, "--to-crs", "to_crs")

    formats = [input_format_of(p, input_format) for p in sources]
    if classes not in (None, "all") and "las" not in formats:
        raise InputError(
            "--classes filters LAS/LAZ points, but no input is a LAS/LAZ file", param="classes"
        )

    _check_band(band, formats)
    warnings: list[str] = []
    if layer is not None and "vector" not in formats:
        warnings.append("--layer names a layer of vector inputs, and no input is one; ignored")
    files: list[FilePoints] = []
    for path, fmt in zip(sources, formats, strict=True):
        fp = _read_one(
            path,
            fmt,
            x=x,
            y=y,
            z=z,
            classes=classes,
            skip_bad_rows=skip_bad_rows,
            stdin=stdin,
            layer=layer,
            returns=returns,
            window=window if target is None else None,
            value=value,
            band=band if fmt == "raster" else None,
        )
        warnings.extend(_ignored_column_options(path, fmt, x, y, z))
        warnings.extend(fp.warnings)
        files.append(fp)

    src_crs, final_crs = _reconcile(sources, files, override, target, warnings)
    xyz, source_of_row = _merge(sources, files, src_crs, target, warnings)
    values = None if value is None else np.concatenate([fp.value for fp in files])
    outside = 0
    if window is not None:
        from tinbuild.io.read.lidar import in_window

        inside = in_window(xyz, window)
        outside = int(len(inside) - inside.sum())
        xyz, source_of_row = np.ascontiguousarray(xyz[inside]), source_of_row[inside]
        values = None if values is None else values[inside]
    named = [p for p, fp in zip(sources, files, strict=True) if fp.degrees_by_name]
    _unit_notes(xyz, final_crs, warnings, named)
    return PointCloud(
        xyz=xyz,
        crs=final_crs,
        warnings=warnings,
        n_bad_rows=sum(fp.n_bad_rows for fp in files),
        n_filtered=sum(fp.n_filtered for fp in files),
        sources=sources,
        source_of_row=source_of_row,
        notes=[n for fp in files for n in fp.notes],
        n_outside_window=outside,
        value=values,
        value_fields=[fp.value_field for fp in files] if value is not None else [],
    )
