"""Click parameter types of the ``tinbuild`` command.

This module is imported by ``tinbuild --help``: it imports click and the standard library only
(no numpy, numba, GDAL bindings or pyproj). Bad values raise ``click.BadParameter`` so that click
exits with status 2, like every usage error.
"""

from __future__ import annotations

import math

import click

from tinbuild import formats

#: The command's choices, from the one formats table.
INPUT_FORMATS = formats.INPUT_FORMATS
DUPLICATE_RULES = formats.DUPLICATE_RULES
DERIVED_NAMES = formats.DERIVED_NAMES


def _finite(value: float, param, ctx, what: str) -> float:
    if not math.isfinite(value):
        raise click.BadParameter(f"{what} must be a finite number, not {value!r}", ctx, param)
    return value


class ClassesParam(click.ParamType):
    """A comma-separated list of LAS classification codes, e.g. ``2,9``, or ``all``."""

    name = "CLASSES|all"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple) or value == "all":
            return value
        text = str(value).strip()
        if text.lower() == "all":
            return "all"
        parts = [p.strip() for p in text.split(",")]
        try:
            codes = tuple(int(p) for p in parts)
        except ValueError:
            self.fail(f"{value!r} is not a list of LAS class numbers such as 2,9", param, ctx)
        bad = [c for c in codes if not 0 <= c <= 255]
        if bad:
            self.fail(f"LAS class numbers run from 0 to 255, not {bad[0]}", param, ctx)
        return tuple(sorted(set(codes)))


class _LengthOrAuto(click.ParamType):
    """A finite length (positive, or >= 0 with ``zero_ok``), or ``auto``."""

    what = "the length"
    zero_ok = False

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
        if not (math.isfinite(length) and (length >= 0 if self.zero_ok else length > 0)):
            rule = ">= 0" if self.zero_ok else "positive"
            self.fail(f"{self.what} must be {rule} and finite, not {value!r}", param, ctx)
        return length


class MaxEdgeParam(_LengthOrAuto):
    """A positive edge length, or ``auto``."""

    name = "L|auto"
    what = "the edge length"


class BufferParam(_LengthOrAuto):
    """A tile's buffer: a distance >= 0 in map units, or ``auto``."""

    name = "B|auto"
    what = "the buffer"
    zero_ok = True


class AlsoParam(click.ParamType):
    """A comma-separated list of derived rasters: ``slope,aspect,hillshade,dz`` (any subset)."""

    name = "slope,aspect,hillshade,dz"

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


class BaseParam(click.ParamType):
    """``--base``: a finite level (a number), or the path of an existing raster file."""

    name = "LEVEL|RASTER"

    def convert(self, value, param, ctx):
        if isinstance(value, float):
            return _finite(value, param, ctx, "the level")
        text = str(value).strip()
        try:
            number = float(text)
        except ValueError:
            import os

            if not os.path.isfile(text):
                self.fail(f"{value!r} is neither a number (a level) nor a raster file that "
                          "exists", param, ctx)  # fmt: skip
            return value
        return _finite(number, param, ctx, "the level")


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
