"""Slope, aspect and hillshade of the TIN's facets, for rasters on the DEM's grid.

Every triangle is a plane, so its slope, aspect and shading are constants of the triangle. A
derived raster gives each cell the value of the triangle that claims the cell's centre in the
DEM (:mod:`tinbuild.kernels.raster`, the same exact tie rule; the DEM writer hands over the
owning triangle of every cell), so its data cells are exactly the DEM's data cells: no edge
pixel is lost, unlike a 3 x 3 window over the DEM (``gdaldem``).

Definitions, as ``gdaldem`` (GDAL 3.6) and consistent with the triangle attributes of
:mod:`tinbuild.attributes` (the same normal ``n = (B - A) x (C - A)``, :func:`facet_normals`):

``slope``
    degrees, ``atan(z_factor * |grad z|)``, in [0, 90] (``percent=True``: ``100 * z_factor *
    |grad z|``, as ``gdaldem slope -p``). Float32, nodata :func:`float_nodata`.
``aspect``
    degrees clockwise from north in [0, 360): the compass direction the facet faces (steepest
    descent), 0 north, 90 east. A flat facet (``nx == ny == 0`` exactly) has no aspect: it
    gets the nodata value, as ``gdaldem aspect`` does by default (its flat value -9999 is its
    nodata), or 0 with ``zero_for_flat`` (``gdaldem -zero_for_flat``). Float32.
``hillshade``
    ``round(1 + 254 * max(0, cos i))``, ``i`` the angle between the facet's normal (with z
    scaled by ``z_factor``) and the direction of the sun (``azimuth`` degrees clockwise from
    north, ``altitude`` degrees above the horizon): 1..255, Byte, nodata 0, as ``gdaldem
    hillshade`` (checked against it cell for cell on planes). With unit vectors
    ``cos i = (nz sin(alt) + z (nx sin(az) + ny cos(az)) cos(alt)) / |(z nx, z ny, nz)|``
    for ``nz > 0``.

Elevations of any finite size work (see :class:`tinbuild.attributes.FacetNormals`): near-vertical
facets get slope 90 (a percentage beyond float32, above about 3.4e38 %, is ``inf``), and the
hillshade is computed from the slope angle and the downhill direction where the squares of the
normal's components would overflow or underflow.

``z_factor`` is the ratio of the vertical to the horizontal unit, as gdaldem's ``-z`` (its
``-s scale`` is ``1 / z_factor``): a DEM in degrees with elevations in metres needs about
``1 / 111120``. It applies to slope and hillshade; aspect does not depend on it (it must be
positive).
"""

from __future__ import annotations

import math

import numpy as np

from tinbuild import formats
from tinbuild.attributes import aspect_from_normals, facet_normals, slope_from_normals
from tinbuild.errors import InputError

__all__ = [
    "DERIVED_NAMES",
    "DerivedOptions",
    "derived_dtype",
    "facet_values",
    "float_nodata",
    "sibling_path",
]

DERIVED_NAMES = formats.DERIVED_NAMES
"""The derived rasters, in the order they are written (:mod:`tinbuild.formats`)."""

HILLSHADE_NODATA = 0
"""Nodata of a hillshade (Byte), as gdaldem: shaded cells are 1..255."""

GDALDEM_NODATA = -9999.0
"""gdaldem's nodata for slope and aspect."""


class DerivedOptions:
    """Parameters of the derived rasters (gdaldem's names and defaults)."""

    __slots__ = ("altitude", "azimuth", "percent", "z_factor", "zero_for_flat")

    def __init__(
        self,
        *,
        z_factor: float = 1.0,
        azimuth: float = 315.0,
        altitude: float = 45.0,
        percent: bool = False,
        zero_for_flat: bool = False,
    ):
        z_factor, azimuth, altitude = float(z_factor), float(azimuth), float(altitude)
        if not (math.isfinite(z_factor) and z_factor > 0):
            raise InputError(f"the z factor must be positive and finite, got {z_factor!r}")
        if not math.isfinite(azimuth):
            raise InputError(f"the azimuth must be a finite number of degrees, got {azimuth!r}")
        if not (math.isfinite(altitude) and 0.0 <= altitude <= 90.0):
            raise InputError(f"the altitude must lie in [0, 90] degrees, got {altitude!r}")
        self.z_factor = z_factor
        self.azimuth = azimuth
        self.altitude = altitude
        self.percent = bool(percent)
        self.zero_for_flat = bool(zero_for_flat)

    def as_dict(self) -> dict:
        return {name: getattr(self, name) for name in sorted(self.__slots__)}


def parse_names(names) -> tuple[str, ...]:
    """Derived raster names from ``"slope,aspect"`` or a sequence; unknown names are errors."""
    if isinstance(names, str):
        names = names.split(",")
    out = []
    for raw in names:
        name = str(raw).strip().lower()
        if not name:
            continue
        if name not in DERIVED_NAMES:
            raise InputError(
                f"unknown derived raster {raw!r}; choose from {', '.join(DERIVED_NAMES)}"
            )
        if name not in out:
            out.append(name)
    if not out:
        raise InputError(f"no derived raster named; choose from {', '.join(DERIVED_NAMES)}")
    return tuple(n for n in DERIVED_NAMES if n in out)


def sibling_path(dem_path, name: str) -> str:
    """``<stem>_<name><ext>`` next to the DEM: ``dem.tif`` -> ``dem_slope.tif``."""
    import os

    stem, ext = os.path.splitext(os.fspath(dem_path))
    return f"{stem}_{name}{ext}"


def derived_dtype(name: str):
    """numpy dtype of a derived raster: float32 (slope, aspect) or uint8 (hillshade)."""
    return np.dtype(np.uint8) if name == "hillshade" else np.dtype(np.float32)


def float_nodata(dem_nodata) -> float:
    """Nodata of the float32 siblings (slope, aspect) for a DEM with ``dem_nodata``.

    The DEM's own nodata when it is NaN, or negative and exact in float32 (the default -9999,
    which is also gdaldem's): it can never be a slope or an aspect. Otherwise (a nodata of 0 or
    more could be a real slope or aspect; or not exact in float32) gdaldem's -9999.
    """
    v = float(dem_nodata)
    if math.isnan(v):
        return v
    if v < 0 and abs(v) <= float(np.finfo(np.float32).max) and float(np.float32(v)) == v:
        return v
    return GDALDEM_NODATA


def facet_values(points, triangles, name: str, options: DerivedOptions, nodata=GDALDEM_NODATA,
                 normals=None):  # fmt: skip
    """Value of the derived raster ``name`` on each triangle, (T,) in its dtype.

    ``points`` (n, 3) float64 and ``triangles`` (T, 3) CCW vertex ids; ``nodata`` is the
    float nodata (used for flat aspect); ``normals`` the ``(nx, ny, nz)`` of
    :func:`tinbuild.attributes.facet_normals` when already computed (several rasters share
    them). Vectorised: O(T), no per-triangle Python.
    """
    if name not in DERIVED_NAMES:
        raise InputError(f"unknown derived raster {name!r}; choose from {', '.join(DERIVED_NAMES)}")
    if normals is None:
        normals = facet_normals(points, triangles)
    nx, ny, nz = normals
    z_scale = getattr(normals, "z_scale", 1.0)  # see tinbuild.attributes.FacetNormals
    zf = options.z_factor
    if name == "slope":
        with np.errstate(over="ignore"):  # a percentage beyond the largest double: inf
            deg, pct = slope_from_normals(nx, ny, nz, zf, z_scale)
            return (pct if options.percent else deg).astype(np.float32)
    if name == "aspect":
        flat = 0.0 if options.zero_for_flat else float(nodata)
        aspect = aspect_from_normals(nx, ny, nz, flat=flat).astype(np.float32)
        # float32 rounding can lift 359.99999... to 360.0: keep [0, 360)
        aspect[aspect == np.float32(360.0)] = 0.0
        return aspect
    return _hillshade(nx, ny, nz, z_scale, options)


def _hillshade(nx, ny, nz, z_scale, options):
    """Hillshade values (module docstring) from the normals, (T,) uint8."""
    # orient the normals upwards (nz > 0 for CCW triangles already); with z_scale the vector
    # is the true one times z_scale, which has the same direction
    zf = options.z_factor
    s = np.where(nz < 0.0, -1.0, 1.0)
    az = math.radians(options.azimuth)
    alt = math.radians(options.altitude)
    with np.errstate(over="ignore"):
        ux, uy = s * zf * nx, s * zf * ny
        uz = s * nz if np.isscalar(z_scale) and z_scale == 1.0 else s * nz * z_scale
        norm2 = ux * ux + uy * uy + uz * uz
    with np.errstate(divide="ignore", invalid="ignore"):
        cos_i = (
            uz * math.sin(alt) + (ux * math.sin(az) + uy * math.cos(az)) * math.cos(alt)
        ) / np.sqrt(norm2)
    # Where the squares overflowed or underflowed (elevations near 1e308, a huge z factor,
    # tiny facets), the same cosine from the facet's slope angle and downhill direction.
    poor = (~np.isfinite(norm2) | (norm2 < 2.0**-1022)) & ((ux != 0) | (uy != 0) | (uz != 0))
    if poor.any():
        cos_i[poor] = _cos_incidence(nx[poor], ny[poor], nz[poor], z_scale, poor, zf, az, alt)
    cos_i = np.where(np.isfinite(cos_i), cos_i, 0.0)
    shade = np.rint(1.0 + 254.0 * np.clip(cos_i, 0.0, 1.0))
    return shade.astype(np.uint8)


def _cos_incidence(nx, ny, nz, z_scale, rows, zf, az, alt):
    """cos i = sin(alt) cos(slope) + cos(alt) sin(slope) (sin(az) dx + cos(az) dy), with
    (dx, dy) the unit horizontal part of the upward normal: no squares of the components."""
    zs = z_scale if np.isscalar(z_scale) else z_scale[rows]
    s = np.where(nz < 0.0, -1.0, 1.0)
    h = np.hypot(nx, ny)
    with np.errstate(over="ignore"):
        slope = np.arctan2(h * zf, np.abs(nz) * zs)  # 90 degrees where h * zf overflows
    with np.errstate(divide="ignore", invalid="ignore"):
        dx = np.where(h > 0.0, s * nx / h, 0.0)
        dy = np.where(h > 0.0, s * ny / h, 0.0)
    return math.sin(alt) * np.cos(slope) + math.cos(alt) * np.sin(slope) * (
        math.sin(az) * dx + math.cos(az) * dy
    )
