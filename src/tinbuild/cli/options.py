"""Click parameter types and the output-kind table of the ``tinbuild`` command.

This module is imported by ``tinbuild --help``: it imports click and the standard library only
(no numpy, numba, GDAL bindings or pyproj). Bad values raise ``click.BadParameter`` so that click
exits with status 2, like every usage error.
"""

from __future__ import annotations

import math
import os

import click

#: Output kinds by file extension (lower case). The writers choose the GDAL driver themselves;
#: the CLI only needs to know whether an output is a vector TIN or a raster DEM.
VECTOR_EXTENSIONS = {
    ".shp": "ESRI Shapefile",
    ".gpkg": "GPKG",
    ".geojson": "GeoJSON",
    ".json": "GeoJSON",
    ".fgb": "FlatGeobuf",
}
RASTER_EXTENSIONS = {
    ".tif": "GTiff",
    ".tiff": "GTiff",
    ".asc": "AAIGrid",
}
#: LandXML surfaces and meshes (tinbuild.io.landxml, tinbuild.io.mesh): extension -> driver name.
EXPORT_EXTENSIONS = {
    ".xml": "LandXML",
    ".landxml": "LandXML",
    ".ply": "PLY",
    ".obj": "OBJ",
    ".2dm": "2DM",
}
VECTOR_DRIVERS = {name.lower(): name for name in VECTOR_EXTENSIONS.values()}
EXPORT_DRIVERS = {name.lower(): name for name in EXPORT_EXTENSIONS.values()}
RASTER_DRIVERS = {name.lower(): name for name in RASTER_EXTENSIONS.values()}

#: Shapefile sidecars that a ``.shp`` output also writes (and must therefore not clobber).
SHAPEFILE_SIDECARS = (".shx", ".dbf", ".prj", ".cpg")

#: The input formats of ``--input-format``; kept equal to ``tinbuild.io.readers.INPUT_FORMATS``
#: (a test checks it) without importing the readers at ``--help`` time.
INPUT_FORMATS = ("csv", "vector", "las")

DUPLICATE_RULES = ("first", "last", "min", "max", "mean", "error")

#: The derived rasters of ``--also``; kept equal to ``tinbuild.derived.DERIVED_NAMES`` (a test
#: checks it) without importing numpy at ``--help`` time.
DERIVED_NAMES = ("slope", "aspect", "hillshade")


def output_kind(path: str, driver: str | None) -> tuple[str, str]:
    """Return ``(kind, driver)`` for an output path; kind is ``"vector"``, ``"raster"``,
    ``"landxml"`` or ``"mesh"``.

    ``driver`` (from ``-f/--driver``) wins over the extension. Raises ``click.BadParameter``
    when neither says what to write.
    """
    if driver is not None:
        key = driver.lower()
        if key in VECTOR_DRIVERS:
            if key == "esri shapefile" and os.path.splitext(path)[1].lower() != ".shp":
                # GDAL finds a shapefile by its .shp extension only
                raise click.BadParameter(
                    f"a shapefile must be named *.shp, not {path!r}", param_hint="'-o' / '--output'"
                )
            return "vector", VECTOR_DRIVERS[key]
        if key in RASTER_DRIVERS:
            return "raster", RASTER_DRIVERS[key]
        if key in EXPORT_DRIVERS:
            name = EXPORT_DRIVERS[key]
            return ("landxml" if name == "LandXML" else "mesh"), name
        known = ", ".join(
            sorted([*VECTOR_DRIVERS.values(), *RASTER_DRIVERS.values(), *EXPORT_DRIVERS.values()])
        )
        raise click.BadParameter(
            f"unknown driver {driver!r}; known drivers: {known}", param_hint="'-f' / '--driver'"
        )
    ext = os.path.splitext(path)[1].lower()
    if ext in VECTOR_EXTENSIONS:
        return "vector", VECTOR_EXTENSIONS[ext]
    if ext in RASTER_EXTENSIONS:
        return "raster", RASTER_EXTENSIONS[ext]
    if ext in EXPORT_EXTENSIONS:
        name = EXPORT_EXTENSIONS[ext]
        return ("landxml" if name == "LandXML" else "mesh"), name
    known = " ".join(sorted([*VECTOR_EXTENSIONS, *RASTER_EXTENSIONS, *EXPORT_EXTENSIONS]))
    raise click.BadParameter(
        f"cannot tell the output format of {path!r} from its extension "
        f"(known: {known}); name the driver with -f",
        param_hint="'-o' / '--output'",
    )


def _finite(value: float, param, ctx, what: str) -> float:
    if not math.isfinite(value):
        raise click.BadParameter(f"{what} must be a finite number, not {value!r}", ctx, param)
    return value


class ClassesParam(click.ParamType):
    """A comma-separated list of LAS classification codes, e.g. ``2,9``."""

    name = "CLASSES"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        text = str(value).strip()
        parts = [p.strip() for p in text.split(",")]
        try:
            codes = tuple(int(p) for p in parts)
        except ValueError:
            self.fail(f"{value!r} is not a list of LAS class numbers such as 2,9", param, ctx)
        bad = [c for c in codes if not 0 <= c <= 255]
        if bad:
            self.fail(f"LAS class numbers run from 0 to 255, not {bad[0]}", param, ctx)
        return tuple(sorted(set(codes)))


class MaxEdgeParam(click.ParamType):
    """A positive edge length, or ``auto``."""

    name = "L|auto"

    def convert(self, value, param, ctx):
        if isinstance(value, float) or value == "auto":
            return value
        text = str(value).strip().lower()
        if text == "auto":
            return "auto"
        try:
            length = float(text)
        except ValueError:
            self.fail(f"{value!r} is neither a length nor 'auto'", param, ctx)
        if not (math.isfinite(length) and length > 0):
            self.fail(f"the edge length must be positive and finite, not {value!r}", param, ctx)
        return length


class AlsoParam(click.ParamType):
    """A comma-separated list of derived rasters: ``slope,aspect,hillshade`` (any subset)."""

    name = "slope,aspect,hillshade"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        names = []
        for part in str(value).split(","):
            name = part.strip().lower()
            if not name:
                continue
            if name not in DERIVED_NAMES:
                self.fail(
                    f"unknown derived raster {part.strip()!r}; choose from "
                    f"{', '.join(DERIVED_NAMES)} (comma-separated)",
                    param,
                    ctx,
                )
            if name not in names:
                names.append(name)
        if not names:
            self.fail(f"name at least one of {', '.join(DERIVED_NAMES)}", param, ctx)
        return tuple(n for n in DERIVED_NAMES if n in names)


class PositiveFloat(click.ParamType):
    """A strictly positive, finite number (a resolution)."""

    name = "NUMBER"

    def convert(self, value, param, ctx):
        if isinstance(value, float):
            return value
        try:
            number = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number", param, ctx)
        if not (math.isfinite(number) and number > 0):
            self.fail(f"{value!r} must be a positive, finite number", param, ctx)
        return number


class FiniteFloat(click.ParamType):
    """Any finite number."""

    name = "NUMBER"

    def convert(self, value, param, ctx):
        if isinstance(value, float):
            return _finite(value, param, ctx, "the value")
        try:
            number = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number", param, ctx)
        return _finite(number, param, ctx, "the value")


class NodataParam(click.ParamType):
    """A number or ``nan``, as in ``rio``'s ``--nodata``."""

    name = "NUMBER|nan"

    def convert(self, value, param, ctx):
        if isinstance(value, float):
            return value
        text = str(value).strip().lower()
        if text == "nan":
            return math.nan
        try:
            number = float(text)
        except ValueError:
            self.fail(f"{value!r} is neither a number nor 'nan'", param, ctx)
        if math.isinf(number):
            self.fail("the nodata value must be finite or 'nan'", param, ctx)
        return number


class CreationOptionParam(click.ParamType):
    """A GDAL creation option ``NAME=VALUE``; the name is upper-cased as GDAL expects."""

    name = "NAME=VALUE"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        name, sep, val = str(value).partition("=")
        name = name.strip()
        if not sep or not name or not val.strip():
            self.fail(f"{value!r} is not of the form NAME=VALUE (e.g. COMPRESS=LZW)", param, ctx)
        return name.upper(), val.strip()


def check_res(ctx, param, value):
    """``-r/--res`` may be given once (square cells) or twice (x size, then y size)."""
    if not value:
        return None
    if len(value) > 2:
        raise click.BadParameter(
            f"give one value (square cells) or two (x and y), not {len(value)}", ctx, param
        )
    if len(value) == 1:
        return (value[0], value[0])
    return (value[0], value[1])


def check_bounds(ctx, param, value):
    """``--bounds left bottom right top`` must describe a non-empty box."""
    if value is None:
        return None
    left, bottom, right, top = (_finite(v, param, ctx, "each bound") for v in value)
    if not (left < right and bottom < top):
        raise click.BadParameter(
            f"need left < right and bottom < top, got {left:g} {bottom:g} {right:g} {top:g}",
            ctx,
            param,
        )
    return (left, bottom, right, top)


def check_creation_options(ctx, param, value):
    """Collect ``--co`` pairs into a dict; a name given twice is a usage error."""
    options: dict[str, str] = {}
    for name, val in value or ():
        if name in options and options[name] != val:
            raise click.BadParameter(
                f"{name} given twice ({options[name]!r} and {val!r})", ctx, param
            )
        options[name] = val
    return options
