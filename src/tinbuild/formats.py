"""The one table of what tinbuild reads and writes: extensions, kinds, drivers, sidecars, rules.

Every other module (the command's options, the readers, the writers) takes its formats from
here. Standard library only: ``tinbuild --help`` imports it, and it must stay instant (no numpy,
numba or GDAL bindings).
"""

from __future__ import annotations

import os

from tinbuild.errors import ParameterError, opt

__all__ = [
    "DERIVED_NAMES",
    "DRIVER_ALIASES",
    "DRIVER_KIND",
    "DUPLICATE_RULES",
    "INPUT_EXTENSIONS",
    "INPUT_FORMATS",
    "OUTPUT_EXTENSIONS",
    "SHAPEFILE_SIDECARS",
    "contour_sibling",
    "derived_sibling",
    "input_format_of",
    "output_kind",
    "output_targets",
]

#: Output extension (lower case) -> (kind, GDAL driver or format name). Kinds: ``vector`` (the
#: TIN's triangles, written by GDAL/our own writers), ``raster`` (a DEM), ``landxml``, ``mesh``,
#: ``dxf`` (a CAD drawing: 3DFACEs, contours as 3D polylines; written with ezdxf).
OUTPUT_EXTENSIONS = {
    ".shp": ("vector", "ESRI Shapefile"),
    ".gpkg": ("vector", "GPKG"),
    ".geojson": ("vector", "GeoJSON"),
    ".json": ("vector", "GeoJSON"),
    ".fgb": ("vector", "FlatGeobuf"),
    ".tif": ("raster", "GTiff"),
    ".tiff": ("raster", "GTiff"),
    ".asc": ("raster", "AAIGrid"),
    ".xml": ("landxml", "LandXML"),
    ".landxml": ("landxml", "LandXML"),
    ".ply": ("mesh", "PLY"),
    ".obj": ("mesh", "OBJ"),
    ".2dm": ("mesh", "2DM"),
    ".dxf": ("dxf", "DXF"),
}

#: Driver (format) name -> kind, in the order ``--help`` lists them.
DRIVER_KIND = {
    "GPKG": "vector",
    "ESRI Shapefile": "vector",
    "GeoJSON": "vector",
    "FlatGeobuf": "vector",
    "GTiff": "raster",
    "COG": "raster",
    "AAIGrid": "raster",
    "LandXML": "landxml",
    "PLY": "mesh",
    "OBJ": "mesh",
    "2DM": "mesh",
    "DXF": "dxf",
}

#: Further names the library's writers accept for a driver (case-insensitive); the command
#: takes the driver names themselves only.
DRIVER_ALIASES = {
    "shapefile": "ESRI Shapefile",
    "shp": "ESRI Shapefile",
    "geopackage": "GPKG",
    "fgb": "FlatGeobuf",
}

#: Shapefile sidecars that a ``.shp`` output also writes (and must therefore not clobber).
SHAPEFILE_SIDECARS = (".shx", ".dbf", ".prj", ".cpg")

#: Input formats (``--input-format``) and the extensions that select them.
INPUT_FORMATS = ("csv", "vector", "las", "raster")
INPUT_EXTENSIONS = {
    ".csv": "csv",
    ".txt": "csv",
    ".xyz": "csv",
    ".pts": "csv",
    ".tsv": "csv",
    ".shp": "vector",
    ".gpkg": "vector",
    ".geojson": "vector",
    ".fgb": "vector",
    ".las": "las",
    ".laz": "las",
    ".tif": "raster",
    ".tiff": "raster",
    ".asc": "raster",
    ".vrt": "raster",
    ".img": "raster",
    ".hgt": "raster",
    ".dem": "raster",
    ".bil": "raster",
    ".flt": "raster",
}

#: z of points with the same x, y (``--duplicates``).
DUPLICATE_RULES = ("first", "last", "min", "max", "mean", "error")

#: The derived rasters of ``--also``, in the order they are written (``dz``: the DEM minus the
#: ``--base`` surface, cell by cell).
DERIVED_NAMES = ("slope", "aspect", "hillshade", "dz")


def drivers_of(kind: str | None = None) -> dict[str, str]:
    """``{lower-case driver name: driver}`` of one kind (all kinds with None)."""
    return {d.lower(): d for d, k in DRIVER_KIND.items() if kind is None or k == kind}


def library_driver(path, driver: str | None, kind: str, noun: str) -> str:
    """The driver of a library writer of one ``kind``: ``driver`` (a name of that kind, or for
    vectors an alias) if given, else the extension's. ``noun`` names it in messages ("vector
    driver", "mesh format"); errors are :class:`~tinbuild.errors.OutputError`."""
    from tinbuild.errors import OutputError

    names = drivers_of(kind)
    if kind == "vector":
        names = {**names, **DRIVER_ALIASES}
    if driver is not None:
        name = names.get(str(driver).lower())
        if name is None:
            known = ", ".join(dict.fromkeys(names.values()))
            raise OutputError(f"unknown {noun} {driver!r}; supported: {known}")
        return name
    ext = os.path.splitext(os.fspath(path))[1].lower()
    kind_of, name = OUTPUT_EXTENSIONS.get(ext, (None, None))
    if kind_of != kind:
        known = " ".join(e for e, (k, _) in OUTPUT_EXTENSIONS.items() if k == kind)
        what = "a TIN" if kind == "vector" else "a mesh"
        raise OutputError(
            f"cannot write {what} to {os.fspath(path)!r} ({ext or 'no extension'}); "
            f"supported extensions: {known}"
        )
    return name


def output_kind(path: str, driver: str | None) -> tuple[str, str]:
    """``(kind, driver)`` of an output path; ``driver`` (``-f``) wins over the extension.

    Raises :class:`~tinbuild.errors.ParameterError` (``driver`` or ``outputs``) when neither
    says what to write.
    """
    if driver is not None:
        key = driver.lower()
        name = drivers_of().get(key)
        if name is None:
            known = ", ".join(sorted(DRIVER_KIND))
            raise ParameterError("driver", f"unknown driver {driver!r}; known drivers: {known}")
        if name == "ESRI Shapefile" and os.path.splitext(path)[1].lower() != ".shp":
            # GDAL finds a shapefile by its .shp extension only
            raise ParameterError("outputs", f"a shapefile must be named *.shp, not {path!r}")
        if name == "FlatGeobuf" and os.path.splitext(path)[1].lower() != ".fgb":
            # without .fgb GDAL makes a folder of that name with one .fgb file per layer
            raise ParameterError("outputs", f"a FlatGeobuf file must be named *.fgb, not {path!r}")
        return DRIVER_KIND[name], name
    ext = os.path.splitext(path)[1].lower()
    if ext in OUTPUT_EXTENSIONS:
        return OUTPUT_EXTENSIONS[ext]
    known = " ".join(sorted(OUTPUT_EXTENSIONS))
    raise ParameterError(
        "outputs",
        f"cannot tell the output format of {path!r} from its extension "
        f"(known: {known}); name the driver with {opt('driver')}",
    )


def output_targets(path: str, kind: str, driver: str) -> list[str]:
    """The files an output of this kind and driver may create (none may be clobbered)."""
    stem = os.path.splitext(path)[0]
    if driver == "ESRI Shapefile":
        return [path, *(stem + ext for ext in SHAPEFILE_SIDECARS)]
    if driver == "AAIGrid":
        return [path, stem + ".prj", path + ".aux.xml"]
    if driver == "2DM":
        return [path, stem + ".prj"]  # the CRS of a 2DM mesh goes to a .prj sidecar
    if kind == "raster":
        return [path, path + ".aux.xml"]
    return [path]


def derived_sibling(dem_path, name: str) -> str:
    """``<stem>_<name><ext>`` next to the DEM: ``dem.tif`` -> ``dem_slope.tif``."""
    stem, ext = os.path.splitext(os.fspath(dem_path))
    return f"{stem}_{name}{ext}"


def contour_sibling(path) -> str:
    """The contour file next to a single-layer output: ``dir/stem_contours.ext``."""
    stem, ext = os.path.splitext(os.fspath(path))
    return f"{stem}_contours{ext}"


def style_sibling(path) -> str:
    """The QGIS style next to an output: ``dir/stem.qml``."""
    return os.path.splitext(os.fspath(path))[0] + ".qml"


def aaigrid_problem(path, driver: str, nodata, res, overviews) -> tuple[str, str] | None:
    """``(parameter, message)`` when an ESRI ASCII grid cannot hold what is asked, else None."""
    if driver != "AAIGrid":
        return None
    if nodata != nodata:  # NaN
        return "nodata", f"an ESRI ASCII grid ({path}) cannot use nodata nan; give a number"
    if res is not None and res[0] != res[1]:
        return "res", (
            f"an ESRI ASCII grid ({path}) needs square cells; give one {opt('res')} value"
        )
    if overviews:
        return "overviews", (f"an ESRI ASCII grid ({path}) cannot hold overviews; write a GeoTIFF")
    return None


def input_format_of(path: str, input_format: str | None) -> str:
    """The reader for ``path``: ``input_format`` if given, else from the extension."""
    from tinbuild.errors import InputError

    if input_format is not None:
        fmt = str(input_format).lower()
        if fmt not in INPUT_FORMATS:
            raise InputError(
                f"unknown input format {input_format!r}; choose one of {', '.join(INPUT_FORMATS)}",
                param="input_format",
            )
        return fmt
    if path == "-":
        return "csv"
    ext = os.path.splitext(path)[1].lower()
    fmt = INPUT_EXTENSIONS.get(ext)
    if fmt is None:
        known = " ".join(sorted(INPUT_EXTENSIONS))
        raise InputError(
            f"{path}: cannot tell the format from the extension {ext or '(none)'!r} "
            f"(known: {known}); use --input-format {'|'.join(INPUT_FORMATS)}",
            param="input_format",
        )
    return fmt


#: Fewest bytes a point takes in a file of each kind, to bound the points before reading:
#: a text row "1 2 3\n" is 6 bytes; a vector point feature more.
_BYTES_PER_POINT = {"csv": 6, "vector": 16}
#: Text files up to this size have their lines counted for the estimate.
_COUNT_LINES_UP_TO = 1 << 20


def points_upper_bound(paths, input_format: str | None = None) -> int:
    """An upper bound of the points the files hold, from their sizes, without reading them:
    a LAS/LAZ header's count, a small text file's lines; a large number when it cannot tell
    (standard input, a missing file: the reader reports it)."""
    total = 0
    for path in paths:
        try:
            fmt = input_format_of(path, input_format)
            size = os.path.getsize(path)
        except (OSError, ValueError, TypeError):  # (InputError is a ValueError)
            return 1 << 62
        if fmt == "las":
            total += _las_count(path, size)
        elif fmt == "raster":
            total += _raster_cells(path)
        elif fmt == "csv" and size <= _COUNT_LINES_UP_TO:
            with open(path, "rb") as f:
                total += f.read().count(b"\n") + 1
        else:
            total += size // _BYTES_PER_POINT[fmt]
    return total


def _las_count(path: str, size: int) -> int:
    """The point count of a LAS/LAZ header (the legacy 32-bit field, or the 64-bit one of LAS
    1.4), else the file size."""
    import struct

    try:
        with open(path, "rb") as f:
            head = f.read(255)
    except OSError:
        return size
    if len(head) < 111 or head[:4] != b"LASF":
        return size
    count = struct.unpack_from("<I", head, 107)[0]
    if head[25] >= 4 and len(head) >= 255:
        count = max(count, struct.unpack_from("<Q", head, 247)[0])
    return count


def _raster_cells(path: str) -> int:
    """width x height from a GeoTIFF's first directory, an ESRI ASCII grid's header or a VRT's
    root element (standard library only); a large number for any other raster."""
    import struct

    try:
        with open(path, "rb") as f:
            head = f.read(4096)
            if head[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
                return _tiff_cells(f, head)
    except (OSError, struct.error, ValueError):
        return 1 << 62
    text = head.decode("latin-1").lower()
    if text.lstrip().startswith("<vrtdataset"):
        import re

        w = re.search(r'rasterxsize\s*=\s*"(\d+)"', text)
        h = re.search(r'rasterysize\s*=\s*"(\d+)"', text)
        if w and h:
            return int(w.group(1)) * int(h.group(1))
    words = text.split()
    if "ncols" in words and "nrows" in words:
        try:
            ncols = int(words[words.index("ncols") + 1])
            nrows = int(words[words.index("nrows") + 1])
            return ncols * nrows
        except (ValueError, IndexError):
            pass
    return 1 << 62


def _tiff_cells(f, head: bytes) -> int:
    """ImageWidth x ImageLength of a (Big)TIFF's first image file directory."""
    import struct

    end = "<" if head[:2] == b"II" else ">"
    big = head[2:4] in (b"+\x00", b"\x00+")
    f.seek(8 if big else 4)
    (ifd,) = struct.unpack(end + ("Q" if big else "I"), f.read(8 if big else 4))
    f.seek(ifd)
    (count,) = struct.unpack(end + ("Q" if big else "H"), f.read(8 if big else 2))
    size = 20 if big else 12
    entries = f.read(size * min(count, 1000))
    dims = {}
    for i in range(len(entries) // size):
        entry = entries[i * size : (i + 1) * size]
        tag, kind = struct.unpack(end + "HH", entry[:4])
        if tag in (256, 257):
            at = 12 if big else 8
            code = "H" if kind == 3 else ("Q" if kind == 16 else "I")
            (dims[tag],) = struct.unpack_from(end + code, entry, at)
    if 256 in dims and 257 in dims:
        return int(dims[256]) * int(dims[257])
    return 1 << 62
