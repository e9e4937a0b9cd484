"""Cut and fill of each triangle against a base: a level, or a raster's cells (each cell's
value over its square). The formulas and the definitions are in :mod:`tinbuild.volume`."""

import math

import numpy as np

from tinbuild._jit import jit, jit_inline


@jit_inline
def split(d0, d1, d2, area):
    """(integral of max(d, 0), integral of max(-d, 0)) over a triangle of 2D ``area`` where d
    is linear with the values d0, d1, d2 at its corners (the prism split along d = 0)."""
    s0 = d0
    s1 = d1
    s2 = d2
    if s0 < s1:
        s0, s1 = s1, s0
    if s1 < s2:
        s1, s2 = s2, s1
    if s0 < s1:
        s0, s1 = s1, s0
    total = area * (s0 + s1 + s2) / 3.0
    if s2 >= 0.0:
        return total, 0.0
    if s0 <= 0.0:
        return 0.0, -total
    if s1 <= 0.0:  # one corner above: the part above is the corner's small triangle
        cut = area * s0 * s0 * s0 / (3.0 * (s0 - s1) * (s0 - s2))
        return cut, cut - total
    fill = area * (-s2) * (-s2) * (-s2) / (3.0 * (s0 - s2) * (s1 - s2))
    return total + fill, fill


@jit
def level_parts(points, tri, level, cut, fill, area):
    """Cut, fill and 2D area of each triangle ``tri`` (T, 3) against the plane z = level."""
    for t in range(tri.shape[0]):
        a = tri[t, 0]
        b = tri[t, 1]
        c = tri[t, 2]
        ax = points[a, 0]
        ay = points[a, 1]
        bx = points[b, 0] - ax
        by = points[b, 1] - ay
        cx = points[c, 0] - ax
        cy = points[c, 1] - ay
        s = 0.5 * (bx * cy - by * cx)
        area[t] = s
        cut[t], fill[t] = split(points[a, 2] - level, points[b, 2] - level,
                                points[c, 2] - level, s)  # fmt: skip


@jit_inline
def _clip(n, xs, ys, zs, ox, oy, oz, axis, bound, keep_above):
    """Clip the convex polygon (xs, ys, zs)[:n] by the half-plane x >= bound (axis 0,
    keep_above) / x <= bound / y >= bound / y <= bound into (ox, oy, oz); returns its size.
    z (and the other coordinate) are carried linearly along the cut sides; the coordinate cut
    is set to the bound itself."""
    m = 0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        pi = xs[i] if axis == 0 else ys[i]
        pj = xs[j] if axis == 0 else ys[j]
        ini = pi >= bound if keep_above else pi <= bound
        inj = pj >= bound if keep_above else pj <= bound
        if ini:
            ox[m] = xs[i]
            oy[m] = ys[i]
            oz[m] = zs[i]
            m += 1
        if ini != inj:
            f = (bound - pi) / (pj - pi)
            if axis == 0:
                ox[m] = bound
                oy[m] = ys[i] + f * (ys[j] - ys[i])
            else:
                ox[m] = xs[i] + f * (xs[j] - xs[i])
                oy[m] = bound
            oz[m] = zs[i] + f * (zs[j] - zs[i])
            m += 1
    return m


@jit
def raster_parts(points, tri, values, x0, y0, dx, dy, col0, row0, cut, fill, area):
    """Cut, fill and 2D area of each triangle against a window of a raster's cells: ``values``
    (H, W), NaN for no data; the window's cell (r, c) is the square [x0 + (col0 + c) dx, x0 +
    (col0 + c + 1) dx] x [y0 - (row0 + r + 1) dy, y0 - (row0 + r) dy] ((x0, y0) the raster's
    origin: the same sides in every window). Each triangle is clipped to each cell it overlaps
    (coordinates relative to its first corner), each piece cut into a fan of triangles and
    split (:func:`split`); the area is that of the pieces over data cells."""
    h = values.shape[0]
    w = values.shape[1]
    px = np.empty(8)
    py = np.empty(8)
    pz = np.empty(8)
    qx = np.empty(8)
    qy = np.empty(8)
    qz = np.empty(8)
    rx = np.empty(8)
    ry = np.empty(8)
    rz = np.empty(8)
    ux = np.empty(8)
    uy = np.empty(8)
    uz = np.empty(8)
    for t in range(tri.shape[0]):
        ax = points[tri[t, 0], 0]
        ay = points[tri[t, 0], 1]
        for k in range(3):
            v = tri[t, k]
            px[k] = points[v, 0] - ax
            py[k] = points[v, 1] - ay
            pz[k] = points[v, 2]
        lo_x = min(px[0], min(px[1], px[2])) + ax
        hi_x = max(px[0], max(px[1], px[2])) + ax
        c0 = max(0, int(math.floor((lo_x - x0) / dx)) - col0)
        c1 = min(w - 1, int(math.floor((hi_x - x0) / dx)) - col0)
        sc = 0.0
        sf = 0.0
        sa = 0.0
        for col in range(c0, c1 + 1):
            left = (x0 + (col0 + col) * dx) - ax
            right = (x0 + (col0 + col + 1) * dx) - ax
            m = _clip(3, px, py, pz, qx, qy, qz, 0, left, True)
            m = _clip(m, qx, qy, qz, rx, ry, rz, 0, right, False)
            if m < 3:
                continue
            lo_y = ry[0]
            hi_y = ry[0]
            for i in range(1, m):
                lo_y = min(lo_y, ry[i])
                hi_y = max(hi_y, ry[i])
            r0 = max(0, int(math.floor((y0 - (hi_y + ay)) / dy)) - row0)
            r1 = min(h - 1, int(math.floor((y0 - (lo_y + ay)) / dy)) - row0)
            for row in range(r0, r1 + 1):
                base = values[row, col]
                if not math.isfinite(base):
                    continue
                top = (y0 - (row0 + row) * dy) - ay
                bottom = (y0 - (row0 + row + 1) * dy) - ay
                n1 = _clip(m, rx, ry, rz, qx, qy, qz, 1, bottom, True)
                n2 = _clip(n1, qx, qy, qz, ux, uy, uz, 1, top, False)
                for i in range(1, n2 - 1):
                    x1 = ux[i] - ux[0]
                    y1 = uy[i] - uy[0]
                    x2 = ux[i + 1] - ux[0]
                    y2 = uy[i + 1] - uy[0]
                    s = 0.5 * (x1 * y2 - y1 * x2)
                    if s <= 0.0:
                        continue
                    u, f = split(uz[0] - base, uz[i] - base, uz[i + 1] - base, s)
                    sc += u
                    sf += f
                    sa += s
        cut[t] = sc
        fill[t] = sf
        area[t] = sa


@jit
def exact_partials(values, out):
    """Shewchuk's exact summation (the algorithm of Python's ``math.fsum``): ``out[:k]``, the
    returned ``k`` floats, are non-overlapping and add up exactly to the sum of ``values``
    (finite). ``out`` needs room for the partials (at most about 40 for doubles; 128 given)."""
    n = 0
    for v in range(values.shape[0]):
        x = values[v]
        i = 0
        for j in range(n):
            y = out[j]
            if abs(x) < abs(y):
                x, y = y, x
            hi = x + y
            lo = y - (hi - x)
            if lo != 0.0:
                out[i] = lo
                i += 1
            x = hi
        out[i] = x
        n = i + 1
    return n
