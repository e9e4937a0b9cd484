"""Hillshade and a coloured quick-look of a DEM (for ``--preview quicklook.png``).

Pure numpy; the PNG itself is written by :func:`tinbuild.io.write.raster_out.write_preview`, which
needs matplotlib (an optional extra, not a dependency of tinbuild).

Shading: the surface normal from central differences (:func:`numpy.gradient`, one-sided at the
borders and next to nodata), lit from ``azimuth`` degrees clockwise from north and ``altitude``
degrees above the horizon (315 and 45, as ``gdaldem hillshade``); the value is the cosine of
the angle between the normal and the light, clipped at 0. Cells next to nodata have no normal
(NaN); the quick-look shows them unshaded.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["hillshade", "quicklook_rgba"]


def hillshade(
    z: np.ndarray,
    res_x: float,
    res_y: float,
    *,
    azimuth: float = 315.0,
    altitude: float = 45.0,
    z_factor: float = 1.0,
) -> np.ndarray:
    """Illumination in [0, 1] of a north-up grid ``z`` (h, w); NaN where z or a neighbour is NaN.

    ``res_x``, ``res_y`` are the (positive) cell sizes in the units of ``z / z_factor``; row 0
    is the north edge.
    """
    z = np.asarray(z, dtype=np.float64) * z_factor
    if z.ndim != 2:
        raise ValueError("hillshade needs a 2-D grid")
    if min(z.shape) < 2:
        return np.where(np.isnan(z), np.nan, math.sin(math.radians(altitude)))
    dz_drow, dz_dcol = np.gradient(z)
    dz_dx = dz_dcol / res_x
    dz_dy = -dz_drow / res_y  # rows run south
    az = math.radians(azimuth)
    alt = math.radians(altitude)
    lx, ly, lz = math.cos(alt) * math.sin(az), math.cos(alt) * math.cos(az), math.sin(alt)
    norm = np.sqrt(dz_dx * dz_dx + dz_dy * dz_dy + 1.0)
    shade = (-dz_dx * lx - dz_dy * ly + lz) / norm
    shade = np.clip(shade, 0.0, 1.0)
    shade[np.isnan(z)] = np.nan
    return shade


def quicklook_rgba(z: np.ndarray, shade: np.ndarray, cmap) -> np.ndarray:
    """RGBA (h, w, 4) float in [0, 1]: ``cmap`` of the height range, darkened by ``shade``.

    Nodata (NaN in ``z``) is transparent. Cells whose shade is NaN but whose z is known (next to
    nodata) are shown unshaded.
    """
    valid = ~np.isnan(z)
    rgba = np.zeros(z.shape + (4,), dtype=np.float64)
    if not valid.any():
        return rgba
    lo, hi = np.nanpercentile(z, [1.0, 99.0])
    if not hi > lo:
        lo, hi = float(np.nanmin(z)), float(np.nanmax(z)) + 1.0
    t = np.clip((z - lo) / (hi - lo), 0.0, 1.0)
    colours = cmap(np.where(valid, t, 0.0))
    light = np.where(np.isnan(shade), 1.0, 0.35 + 0.65 * shade)
    rgba[..., :3] = colours[..., :3] * light[..., None]
    rgba[..., 3] = valid
    return rgba
