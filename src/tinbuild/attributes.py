"""Per-triangle attributes of a TIN, computed vectorised with numpy (no per-triangle Python).

Definitions, for a triangle with CCW vertices A, B, C (x, y, z) and the normal of the plane
through them, ``n = (B - A) x (C - A)`` (components ``nx, ny, nz``; ``nz > 0`` for a CCW
triangle of a TIN):

``z_min``, ``z_max``, ``z_mean``
    minimum, maximum and arithmetic mean of the three vertex elevations.
``area_2d``
    planimetric area, ``|nz| / 2``.
``area_3d``
    surface area of the 3D facet, ``|n| / 2``.
``slope_deg``
    inclination of the facet plane, ``degrees(atan2(hypot(nx, ny), |nz|))``, in [0, 90].
``slope_pct``
    slope in percent (rise over run times 100), ``100 * hypot(nx, ny) / |nz|``
    (45 degrees is 100 %).
``aspect``
    compass direction of steepest *descent* of the facet, degrees clockwise from north (the +y
    axis) in [0, 360): 0 the surface falls towards north, 90 towards east, 180 south, 270 west.
    It is ``-1`` where the facet is flat, that is where ``nx == ny == 0`` exactly (three equal
    elevations give exactly zero, as the products of the coordinate differences vanish).
    For the plane ``z = a x + b y + c`` the descent direction is ``(-a, -b)``; with
    ``n = nz (-a, -b, 1)`` this is ``sign(nz) (nx, ny)``, so
    ``aspect = degrees(atan2(s nx, s ny)) mod 360`` with ``s = sign(nz)`` (1 where nz = 0).
``max_edge``
    length of the longest side in 2D (x, y), each side computed as ``sqrt(dx*dx + dy*dy)``; the
    boundary control of :mod:`tinbuild.trim` uses the same formula, so a triangle's ``max_edge``
    and the ``--max-edge`` threshold compare consistently.

Coordinates are differenced from vertex A before the products, which keeps full precision for
projected coordinates of millions of metres. Elevations of any finite size are handled: where a
triangle's |z| exceeds 2**500 its z are multiplied by a power of two first (exact), so that the
differences and the normal do not overflow (:class:`FacetNormals`), and ``z_mean`` is taken as
``z0/3 + z1/3 + z2/3`` where the plain sum overflows. A value whose true size is beyond the
largest double (about 1.8e308: an ``area_3d`` or ``slope_pct`` of a facet with elevations near
1e308) is ``inf``; ``slope_deg`` is then 90. A triangle that is degenerate in 2D (never the case
in a Delaunay TIN) has ``nz == 0``: it gets ``slope_deg`` 90 and ``slope_pct`` inf. Where the points
carry no z (NaN), every z-dependent attribute is NaN; ``area_2d`` and ``max_edge`` stay defined.

The column names are at most 10 characters (the dBASE field-name limit of shapefiles).
"""

import numpy as np

from tinbuild.errors import InputError

ATTRIBUTE_NAMES = (
    "z_min",
    "z_max",
    "z_mean",
    "area_2d",
    "area_3d",
    "slope_deg",
    "slope_pct",
    "aspect",
    "max_edge",
)
"""The computed attribute columns, in output order."""

TABLE_COLUMNS = ("id", *ATTRIBUTE_NAMES, "nbr1", "nbr2", "nbr3")
"""The full column set of a TIN triangle layer, in output order."""


def _check_inputs(points, triangles):
    points = np.asarray(points, dtype=np.float64)
    triangles = np.asarray(triangles)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise InputError(f"points must have shape (n, 2) or (n, 3), got {points.shape}")
    if triangles.ndim != 2 or triangles.shape[1] != 3:
        raise InputError(f"triangles must have shape (T, 3), got {triangles.shape}")
    if not np.issubdtype(triangles.dtype, np.integer):
        raise InputError(f"triangles must hold integer vertex ids, got dtype {triangles.dtype}")
    if triangles.size and (triangles.min() < 0 or triangles.max() >= len(points)):
        raise InputError("triangles refer to vertex ids outside the points array")
    if points.shape[1] == 2:
        points = np.column_stack([points, np.full(len(points), np.nan)])
    return points, triangles


def _gather(points, triangles):
    """Per-vertex coordinate columns ``(xs, ys, zs)``, each a triple of (T,) arrays."""
    # Gather by column: three (T, 3) gathers are much faster than row gathers of (n, 3).
    out = []
    for k in range(3):
        col = np.ascontiguousarray(points[:, k])[triangles]
        out.append((col[:, 0], col[:, 1], col[:, 2]))
    return out


#: A triangle whose largest |z| exceeds this gets its z scaled down by a power of two before
#: the normal is computed: with |x|, |y| <= 1e150 (``tinbuild.tin.MAX_COORDINATE``) the
#: differences and products then stay below 2**1004.
Z_SCALE_ABOVE = 2.0**500


class FacetNormals(tuple):
    """``(nx, ny, nz)`` of :func:`facet_normals` (unpacks as a 3-tuple), with ``z_scale``.

    ``z_scale`` is 1.0, or (T,) powers of two the z of each triangle were multiplied by (those
    whose |z| exceeds :data:`Z_SCALE_ABOVE`): ``nx`` and ``ny`` are then ``z_scale`` times the
    true components, which would overflow; ``nz`` does not depend on z. Slope, aspect and
    hillshade (:func:`slope_from_normals`, :func:`aspect_from_normals`,
    :func:`tinbuild.derived.facet_values`) take it into account."""

    def __new__(cls, nx, ny, nz, z_scale=1.0):
        self = super().__new__(cls, (nx, ny, nz))
        self.z_scale = z_scale
        return self


def _normals(points, triangles):
    """The gathered columns and :class:`FacetNormals` of every triangle.

    The vertices are taken in their canonical order (the CCW cycle from the vertex opposite the
    longest side, :func:`tinbuild.kernels.raster.canonical_vertices`): every value depends on
    the triangle's points only, not on its numbering or first vertex, as the DEM's cells do.
    """
    from tinbuild.kernels.raster import canonical_triangles

    if len(triangles):
        triangles = canonical_triangles(points, np.ascontiguousarray(triangles, dtype=np.int32))
    (x0, x1, x2), (y0, y1, y2), (z0, z1, z2) = cols = _gather(points, triangles)
    z_scale = 1.0
    if np.max(np.abs(points[:, 2]), initial=0.0) > Z_SCALE_ABOVE:
        top = np.maximum(np.maximum(np.abs(z0), np.abs(z1)), np.abs(z2))
        shift = np.maximum(np.frexp(top)[1] - 500, 0)
        z0, z1, z2 = (np.ldexp(v, -shift) for v in (z0, z1, z2))
        z_scale = np.ldexp(1.0, -shift)
    abx, aby, abz = x1 - x0, y1 - y0, z1 - z0
    acx, acy, acz = x2 - x0, y2 - y0, z2 - z0
    normals = FacetNormals(
        aby * acz - abz * acy, abz * acx - abx * acz, abx * acy - aby * acx, z_scale
    )
    return cols, normals


def facet_normals(points, triangles):
    """``(nx, ny, nz)``, each (T,) float64: ``(B - A) x (C - A)`` of every triangle.

    Coordinates are differenced from vertex A first (full precision for projected
    coordinates). ``nz > 0`` for a CCW triangle. A :class:`FacetNormals`: for elevations
    above 2**500 (about 3e150), ``nx`` and ``ny`` are scaled by its ``z_scale``.
    """
    points, triangles = _check_inputs(points, triangles)
    return _normals(points, triangles)[1]


def slope_from_normals(nx, ny, nz, z_factor=1.0, z_scale=1.0):
    """``(slope_deg, slope_pct)`` of facets with normals (nx, ny, nz) (module docstring).

    ``z_factor`` multiplies the elevations first (it scales ``nx`` and ``ny``, not ``nz``),
    as gdaldem's ``-z``; ``z_scale`` is that of :class:`FacetNormals` (``nx``, ``ny`` are
    ``z_scale`` times the true ones). A slope whose tangent is beyond the largest double
    (elevations near 1e308, or a huge ``z_factor``) is 90 degrees and ``inf`` percent.
    """
    abs_nz = np.abs(nz)
    with np.errstate(over="ignore"):
        horizontal = np.hypot(nx, ny) * z_factor
        run = abs_nz if np.isscalar(z_scale) and z_scale == 1.0 else abs_nz * z_scale
    slope_deg = np.degrees(np.arctan2(horizontal, run))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        slope_pct = 100.0 * horizontal / run
    # 0/0 (flat and degenerate) is a flat facet, not NaN; x/0 with x > 0 stays inf.
    slope_pct[(horizontal == 0.0) & (run == 0.0)] = 0.0
    return slope_deg, slope_pct


def aspect_from_normals(nx, ny, nz, flat=-1.0):
    """Aspect in degrees clockwise from north, [0, 360), of facets with normals (nx, ny, nz).

    The compass direction of steepest descent (module docstring); ``flat`` where
    ``nx == ny == 0`` exactly.
    """
    flip = nz < 0.0
    sx = np.where(flip, -nx, nx)
    sy = np.where(flip, -ny, ny)
    aspect = np.degrees(np.arctan2(sx, sy)) % 360.0
    # x % 360 of a tiny negative x rounds to exactly 360.0, outside [0, 360).
    aspect[aspect >= 360.0] = 0.0
    aspect[(nx == 0.0) & (ny == 0.0)] = flat
    return aspect


def _mean3(z0, z1, z2):
    """(z0 + z1 + z2) / 3, or z0/3 + z1/3 + z2/3 where the sum overflows (|z| near 1e308)."""
    with np.errstate(over="ignore"):
        total = z0 + z1 + z2
    mean = total / 3.0
    over = np.isinf(total)
    if over.any():
        mean[over] = z0[over] / 3.0 + z1[over] / 3.0 + z2[over] / 3.0
    return mean


def triangle_attributes(points, triangles):
    """Compute the per-triangle attributes of a TIN.

    Parameters
    ----------
    points : array_like, shape (n, 3) float64
        Vertex coordinates x, y, z (a (n, 2) array is taken as having no z).
    triangles : array_like, shape (T, 3) int
        CCW vertex ids of each triangle.

    Returns
    -------
    dict of str to ndarray
        Float64 arrays of length T, keyed by :data:`ATTRIBUTE_NAMES` in that order. See the
        module docstring for the definitions.

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.array([[0.0, 0.0, 10.0], [1.0, 0.0, 9.0], [0.0, 1.0, 10.0]])
    >>> a = triangle_attributes(pts, np.array([[0, 1, 2]]))
    >>> float(a["slope_pct"][0]), float(a["aspect"][0])
    (100.0, 90.0)
    """
    points, triangles = _check_inputs(points, triangles)
    ((x0, x1, x2), (y0, y1, y2), (z0, z1, z2)), normals = _normals(points, triangles)
    nx, ny, nz = normals
    z_scale = normals.z_scale
    abx, aby = x1 - x0, y1 - y0
    acx, acy = x2 - x0, y2 - y0
    bcx, bcy = x2 - x1, y2 - y1

    z_min = np.minimum(np.minimum(z0, z1), z2)
    z_max = np.maximum(np.maximum(z0, z1), z2)
    z_mean = _mean3(z0, z1, z2)

    abs_nz = np.abs(nz)
    horizontal = np.hypot(nx, ny)
    area_2d = 0.5 * abs_nz
    if np.isscalar(z_scale):
        area_3d = 0.5 * np.hypot(horizontal, nz)
    else:
        with np.errstate(over="ignore"):  # inf where the area is beyond the largest double
            area_3d = 0.5 * np.hypot(horizontal, nz * z_scale) / z_scale
    slope_deg, slope_pct = slope_from_normals(nx, ny, nz, z_scale=z_scale)
    aspect = aspect_from_normals(nx, ny, nz)

    l_ab = np.sqrt(abx * abx + aby * aby)
    l_bc = np.sqrt(bcx * bcx + bcy * bcy)
    l_ca = np.sqrt(acx * acx + acy * acy)
    max_edge = np.maximum(np.maximum(l_ab, l_bc), l_ca)

    return {
        "z_min": z_min,
        "z_max": z_max,
        "z_mean": z_mean,
        "area_2d": area_2d,
        "area_3d": area_3d,
        "slope_deg": slope_deg,
        "slope_pct": slope_pct,
        "aspect": aspect,
        "max_edge": max_edge,
    }


def attribute_table(points, triangles, neighbors, ids):
    """The full, ordered column set of a TIN triangle layer.

    Parameters
    ----------
    points : array_like, shape (n, 3) float64
    triangles : array_like, shape (T, 3) int
        CCW vertex ids of the triangles to write (e.g. ``tin.triangles[keep]``).
    neighbors : array_like, shape (T, 3) int
        The triangle across side k (``triangles[t, k] -> triangles[t, (k + 1) % 3]``), -1 for
        none; for a trimmed TIN pass ``neighbors_after_trim(tin.neighbors, keep)[keep]``.
    ids : array_like, shape (T,) int
        The Tin's own triangle ids of these rows (e.g. ``np.flatnonzero(keep)``).

    Returns
    -------
    dict of str to ndarray
        Keys :data:`TABLE_COLUMNS` in order: ``id`` (int32), the attributes of
        :func:`triangle_attributes` (float64), ``nbr1 nbr2 nbr3`` (int32, neighbours across
        sides 0, 1, 2). int32 holds every id of a Tin (its tables are int32) and keeps
        the dBASE fields of a shapefile narrow.
    """
    points, triangles = _check_inputs(points, triangles)
    neighbors = np.asarray(neighbors)
    ids = np.asarray(ids)
    t = len(triangles)
    if neighbors.shape != (t, 3):
        raise InputError(f"neighbors must have shape ({t}, 3), got {neighbors.shape}")
    if ids.shape != (t,):
        raise InputError(f"ids must have shape ({t},), got {ids.shape}")
    limit = np.iinfo(np.int32).max
    for name, arr in (("ids", ids), ("neighbors", neighbors)):
        if not np.issubdtype(arr.dtype, np.integer):
            raise InputError(f"{name} must be integers, got dtype {arr.dtype}")
        if arr.size and (arr.max() > limit or arr.min() < -1):
            raise InputError(f"{name} must lie in [-1, {limit}]")
    table = {"id": ids.astype(np.int32)}
    table.update(triangle_attributes(points, triangles))
    for k in range(3):
        table[f"nbr{k + 1}"] = neighbors[:, k].astype(np.int32)
    return table
