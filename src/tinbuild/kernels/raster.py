"""Triangle scan conversion at cell centres (the DEM kernel).

Grid convention (pixel-is-area): cell (row, col) has its centre at
``x = a * (col + 0.5) + xoff`` and ``y = e * (row + 0.5) + yoff`` with ``a > 0`` and ``e < 0``
(a north-up affine transform without rotation). These two expressions, evaluated in binary64
exactly as written, *are* the cell centres: every test in this module is applied to those
floats. Both are monotone in row / col (rounding is monotone), which the range searches rely on.

Value of a cell: the plane of the triangle that claims its centre,
``z = z0 + gx * (x - x0) + gy * (y - y0)`` with ``(x0, y0, z0)`` the triangle's *canonical*
first vertex and ``(gx, gy)`` its gradient (:func:`_plane`), computed from the
vertices in the canonical order of :func:`canonical_vertices`: the CCW cycle rotated so that it
starts at the vertex opposite the longest side (ties: the smallest in (x, y) order). So a
cell's value depends only on the
triangle's three points, never on the triangle's number or on which vertex a table lists first:
the same triangle in two TINs (two tiles, or a tile and the whole collection) gives
bit-identical cells. The boundary edges of pass 2 are taken in the (x, y) order of their end
points for the same reason (:func:`tinbuild.rasterize.sort_edges`).

Tie rule (who claims a centre that lies exactly on an edge or a vertex). Pass 1 decides with a
symbolic perturbation: centre ``p`` is treated as ``p + (d, d**2)`` for an infinitesimal
``d > 0`` (a nudge to the right and a far smaller nudge up). The nudged point lies on no line
through two distinct points, so inside a tiling it is in exactly one open triangle. For a CCW
triangle and its edge ``u -> v``, with ``orient2d(u, v, p) == 0`` (exact sign, from
:mod:`tinbuild.kernels.predicates`) the nudged point is inside iff ``v.y < u.y``, or
``v.y == u.y`` and ``v.x > u.x``: the triangle's *left* and *bottom* edges are inclusive, its
right and top edges are not. Both comparisons are exact. Two triangles that share an edge see it
in opposite directions, so exactly one of them claims a centre on it; around a vertex, exactly
one triangle of the fan claims it.

Pass 2 closes the data region: the nudge can push a centre that lies exactly on a *boundary*
edge (a hull edge, or an edge whose neighbour was trimmed away) out of the region. For every
boundary edge of a kept triangle the centres exactly on the closed segment (exact orientation
test again) that are still unclaimed are given to that triangle. So every centre in the closed
kept region is claimed exactly once, and no centre outside it is claimed.

Kernels never raise on data: they return counters (``status``) that the Python layer checks.
"""

import math

import numpy as np

from tinbuild._jit import in_parallel, jit, running_python, threads
from tinbuild.kernels.predicates import orient2d

#: Triangles per thread below which :func:`prepare_triangles` runs in one call.
PREPARE_CHUNK = 65_536

# status array layout returned by rasterize_window
STATUS_DOUBLE_CLAIMS = 0  # centres claimed by two triangles in pass 1 (overlapping triangles)
STATUS_PASS1_CELLS = 1  # centres claimed in pass 1
STATUS_PASS2_CELLS = 2  # centres claimed in pass 2 (on boundary edges)
STATUS_LEN = 3


@jit
def _xc(col, a, xoff):
    return a * (col + 0.5) + xoff


@jit
def _yc(row, e, yoff):
    return e * (row + 0.5) + yoff


@jit
def lex_less(points, i, j):
    """Point i before point j in (x, y) order."""
    return points[i, 0] < points[j, 0] or (
        points[i, 0] == points[j, 0] and points[i, 1] < points[j, 1]
    )


@jit
def _sq(points, i, j):
    dx = points[i, 0] - points[j, 0]
    dy = points[i, 1] - points[j, 1]
    return dx * dx + dy * dy


@jit
def canonical_vertices(points, triangles, t):
    """The vertex ids of triangle t in CCW order, starting at its canonical first vertex.

    The first vertex is the one opposite the longest side (the largest angle: the plane and the
    normal computed from it are the best conditioned); between sides of the same length, the
    vertex smallest in (x, y) order. A rotation, not a sort: the orientation is kept. The
    squared side lengths do not depend on the direction a side is walked, so two tables that
    list the same triangle (any numbering, any first vertex) give the same triple.
    """
    i0 = triangles[t, 0]
    i1 = triangles[t, 1]
    i2 = triangles[t, 2]
    l0 = _sq(points, i1, i2)
    l1 = _sq(points, i2, i0)
    l2 = _sq(points, i0, i1)
    k = 0
    if l1 > l0 or (l1 == l0 and lex_less(points, i1, i0)):
        k = 1
    lk = l1 if k == 1 else l0
    ik = i1 if k == 1 else i0
    if l2 > lk or (l2 == lk and lex_less(points, i2, ik)):
        k = 2
    if k == 1:
        return i1, i2, i0
    if k == 2:
        return i2, i0, i1
    return i0, i1, i2


@jit
def canonical_triangles(points, triangles):
    """(T, 3) int32: every triangle's vertices in the order of :func:`canonical_vertices`."""
    T = triangles.shape[0]
    out = np.empty((T, 3), dtype=np.int32)
    for t in range(T):
        a, b, c = canonical_vertices(points, triangles, t)
        out[t, 0] = a
        out[t, 1] = b
        out[t, 2] = c
    return out


@jit
def first_col_ge(x, a, xoff, ncols):
    """Smallest col in [0, ncols] with centre x >= ``x`` (ncols if none)."""
    est = (x - xoff) * (1.0 / a) - 0.5  # usually exact; the walks below make it so
    if not est > -1.0:  # also catches NaN
        est = -1.0
    if est > ncols:
        est = float(ncols)
    c = int(math.ceil(est))
    if c < 0:
        c = 0
    while c > 0 and _xc(c - 1, a, xoff) >= x:
        c -= 1
    while c < ncols and _xc(c, a, xoff) < x:
        c += 1
    return c


@jit
def last_col_le(x, a, xoff, ncols):
    """Largest col in [-1, ncols - 1] with centre x <= ``x`` (-1 if none)."""
    est = (x - xoff) * (1.0 / a) - 0.5  # usually exact; the walks below make it so
    if not est > -1.0:
        est = -1.0
    if est > ncols:
        est = float(ncols)
    c = int(math.floor(est))
    if c > ncols - 1:
        c = ncols - 1
    while c < ncols - 1 and _xc(c + 1, a, xoff) <= x:
        c += 1
    while c >= 0 and _xc(c, a, xoff) > x:
        c -= 1
    return c


@jit
def first_row_le(y, e, yoff, nrows):
    """Smallest row in [0, nrows] with centre y <= ``y`` (nrows if none). Needs e < 0."""
    est = (y - yoff) * (1.0 / e) - 0.5  # usually exact; the walks below make it so
    if not est > -1.0:
        est = -1.0
    if est > nrows:
        est = float(nrows)
    r = int(math.ceil(est))
    if r < 0:
        r = 0
    while r > 0 and _yc(r - 1, e, yoff) <= y:
        r -= 1
    while r < nrows and _yc(r, e, yoff) > y:
        r += 1
    return r


@jit
def last_row_ge(y, e, yoff, nrows):
    """Largest row in [-1, nrows - 1] with centre y >= ``y`` (-1 if none). Needs e < 0."""
    est = (y - yoff) * (1.0 / e) - 0.5  # usually exact; the walks below make it so
    if not est > -1.0:
        est = -1.0
    if est > nrows:
        est = float(nrows)
    r = int(math.floor(est))
    if r > nrows - 1:
        r = nrows - 1
    while r < nrows - 1 and _yc(r + 1, e, yoff) >= y:
        r += 1
    while r >= 0 and _yc(r, e, yoff) < y:
        r -= 1
    return r


def _python_numbers(*arrays):
    """The arrays a kernel only reads, for a run as plain Python: object arrays of the same
    numbers as Python floats and ints (the same values, so the same bits; plain Python does
    arithmetic on its own numbers several times faster than on numpy's scalars). Compiled: the
    arrays themselves."""
    if not running_python():
        return arrays
    return tuple(np.asarray(a).astype(object) for a in arrays)


def prepare_triangles(points, triangles, tri_ids, a, xoff, e, yoff, nrows, ncols):
    """One parallel pass over the kept triangles ``tri_ids`` (k,) int32, or over all of them
    (k = T, triangle j is j) when ``tri_ids`` is None: no id array when nothing is trimmed.

    Returns ``(ranges, flags, rot)``: ``ranges``
    (k, 4) int32 ``[row_first, row_last, col_first, col_last]``, the centres in
    the triangle's closed bounding box, clipped to the grid (empty when first > last), and
    ``flags`` (k,) int8: 1 if the triangle is not strictly CCW (exact orientation), 2 if a
    vertex has a NaN or infinite coordinate or z, 3 if its gradient (:func:`_gradient`) is not
    finite although its area is positive (z differences that overflow float64, as with
    elevations near 1e308: its plane cannot be evaluated, and its cells would stay nodata), 0
    otherwise; ``rot`` (k,) int8: where the order of :func:`canonical_vertices` starts
    (position 0, 1 or 2 of the table's row), for the pass-1 kernel. The gradients are not kept
    (16 bytes a triangle): pass 1 computes each from the same vertices in the same order, so
    the same bits.
    """
    identity = tri_ids is None
    k = triangles.shape[0] if identity else tri_ids.shape[0]
    ids = _NO_IDS if identity else tri_ids
    ranges = np.empty((k, 4), dtype=np.int32)  # rows, cols in [-1, 2**31 - 1] (GridSpec)
    flags = np.zeros(k, dtype=np.int8)
    rot = np.zeros(k, dtype=np.int8)
    parts = max(1, min(threads(), k // PREPARE_CHUNK))
    cuts = [k * i // parts for i in range(parts + 1)]
    points, triangles, ids = _python_numbers(points, triangles, ids)
    in_parallel(
        _prepare_range,
        [
            (points, triangles, ids, identity, a, xoff, e, yoff, nrows, ncols, j0, j1,
             ranges, flags, rot)
            for j0, j1 in zip(cuts[:-1], cuts[1:], strict=True)
        ],
    )  # fmt: skip
    return ranges, flags, rot


#: the ``tri_ids`` the kernels get when every triangle is kept (with ``identity`` True)
_NO_IDS = np.zeros(0, dtype=np.int32)


@jit
def _prepare_range(
    points, triangles, tri_ids, identity, a, xoff, e, yoff, nrows, ncols, j0, j1, ranges,
    flags, rot,
):  # fmt: skip
    """:func:`prepare_triangles` for the triangles ``j0:j1`` (of ``tri_ids``), in place."""
    for j in range(j0, j1):
        t = j if identity else tri_ids[j]
        i0, i1, i2 = canonical_vertices(points, triangles, t)
        rot[j] = 0 if i0 == triangles[t, 0] else (1 if i0 == triangles[t, 1] else 2)
        x0 = points[i0, 0]
        y0 = points[i0, 1]
        z0 = points[i0, 2]
        x1 = points[i1, 0]
        y1 = points[i1, 1]
        z1 = points[i1, 2]
        x2 = points[i2, 0]
        y2 = points[i2, 1]
        z2 = points[i2, 2]
        ranges[j, 0] = 1
        ranges[j, 1] = 0
        ranges[j, 2] = 1
        ranges[j, 3] = 0
        if not (
            math.isfinite(x0) and math.isfinite(y0) and math.isfinite(z0)
            and math.isfinite(x1) and math.isfinite(y1) and math.isfinite(z1)
            and math.isfinite(x2) and math.isfinite(y2) and math.isfinite(z2)
        ):  # fmt: skip
            flags[j] = 2
            continue
        if not orient2d(x0, y0, x1, y1, x2, y2) > 0.0:
            flags[j] = 1
            continue
        gx, gy, solved = _plane(x0, y0, z0, x1, y1, z1, x2, y2, z2)
        if solved and not (math.isfinite(gx) and math.isfinite(gy)):
            flags[j] = 3
        ranges[j, 0] = first_row_le(max(y0, y1, y2), e, yoff, nrows)
        ranges[j, 1] = last_row_ge(min(y0, y1, y2), e, yoff, nrows)
        ranges[j, 2] = first_col_ge(min(x0, x1, x2), a, xoff, ncols)
        ranges[j, 3] = last_col_le(max(x0, x1, x2), a, xoff, ncols)


@jit
def _plane(x0, y0, z0, x1, y1, z1, x2, y2, z2):
    """``(gx, gy, solved)``: the gradient of the plane through three points, NaN and False
    when their determinant is zero. Pass 1, pass 2 and :func:`prepare_triangles` all use it
    (from the canonical order), so every caller gets the same bits."""
    d1x = x1 - x0
    d1y = y1 - y0
    d1z = z1 - z0
    d2x = x2 - x0
    d2y = y2 - y0
    d2z = z2 - z0
    det = d1x * d2y - d1y * d2x
    if det == 0.0:
        return np.nan, np.nan, False
    return (d1z * d2y - d2z * d1y) / det, (d1x * d2z - d2x * d1z) / det, True


@jit
def boundary_edges(triangles, neighbors, keep):
    """Boundary edges of the kept region, (B, 2) int64 ``[triangle, side]``.

    Side k of t (from vertex k to vertex k+1) is a boundary edge when t is kept and the
    triangle across it does not exist (-1) or is not kept.
    """
    T = triangles.shape[0]
    count = 0
    for t in range(T):
        if keep[t]:
            for k in range(3):
                nb = neighbors[t, k]
                if nb < 0 or not keep[nb]:
                    count += 1
    out = np.empty((count, 2), dtype=np.int64)
    j = 0
    for t in range(T):
        if keep[t]:
            for k in range(3):
                nb = neighbors[t, k]
                if nb < 0 or not keep[nb]:
                    out[j, 0] = t
                    out[j, 1] = k
                    j += 1
    return out


@jit
def edge_cell_ranges(points, triangles, edges, a, xoff, e, yoff, nrows, ncols):
    """Cell boxes (B, 4) of the boundary edges (B, 2) ``[triangle, side]``, as for triangles."""
    k = edges.shape[0]
    out = np.empty((k, 4), dtype=np.int32)
    for j in range(k):
        t = edges[j, 0]
        s = edges[j, 1]
        iu = triangles[t, s]
        iv = triangles[t, (s + 1) % 3]
        xmin = min(points[iu, 0], points[iv, 0])
        xmax = max(points[iu, 0], points[iv, 0])
        ymin = min(points[iu, 1], points[iv, 1])
        ymax = max(points[iu, 1], points[iv, 1])
        out[j, 0] = first_row_le(ymax, e, yoff, nrows)
        out[j, 1] = last_row_ge(ymin, e, yoff, nrows)
        out[j, 2] = first_col_ge(xmin, a, xoff, ncols)
        out[j, 3] = last_col_le(xmax, a, xoff, ncols)
    return out


@jit
def bin_by_window(ranges, win_h, win_w, nwin_r, nwin_c):
    """Assign items (rows of ``ranges``, (k, 4) int32) to the windows their cell box touches.

    Windows are ``win_h`` x ``win_w`` cells, ``nwin_r`` x ``nwin_c`` of them, numbered row-major.
    Returns CSR arrays ``(offsets (nwin + 1,) int64, items (m,) int32)``: the items of window w
    are ``items[offsets[w]:offsets[w + 1]]``. Memory O(k + nwin + m), never O(cells).
    """
    nwin = nwin_r * nwin_c
    counts = np.zeros(nwin + 1, dtype=np.int64)
    k = ranges.shape[0]
    for j in range(k):
        r0 = ranges[j, 0]
        r1 = ranges[j, 1]
        c0 = ranges[j, 2]
        c1 = ranges[j, 3]
        if r0 > r1 or c0 > c1:
            continue
        for wr in range(r0 // win_h, r1 // win_h + 1):
            for wc in range(c0 // win_w, c1 // win_w + 1):
                counts[wr * nwin_c + wc + 1] += 1
    for w in range(nwin):
        counts[w + 1] += counts[w]
    items = np.empty(counts[nwin], dtype=np.int32)  # k <= T, and T fits int32
    fill = counts[:nwin].copy()
    for j in range(k):
        r0 = ranges[j, 0]
        r1 = ranges[j, 1]
        c0 = ranges[j, 2]
        c1 = ranges[j, 3]
        if r0 > r1 or c0 > c1:
            continue
        for wr in range(r0 // win_h, r1 // win_h + 1):
            for wc in range(c0 // win_w, c1 // win_w + 1):
                w = wr * nwin_c + wc
                items[fill[w]] = j
                fill[w] += 1
    return counts, items


@jit
def _edge_claims(ux, uy, vx, vy, px, py):
    """Pass-1 test of one CCW edge u -> v: does the nudged centre lie on the inner side?"""
    o = orient2d(ux, uy, vx, vy, px, py)
    if o > 0.0:
        return True
    if o < 0.0:
        return False
    return vy < uy or (vy == uy and vx > ux)


@jit
def _claims(ax, ay, bx, by, cx, cy, px, py):
    return (
        _edge_claims(ax, ay, bx, by, px, py)
        and _edge_claims(bx, by, cx, cy, px, py)
        and _edge_claims(cx, cy, ax, ay, px, py)
    )


@jit
def _put(out, owner, rr, cc, t, z):
    """Claim a cell for triangle t; False if another triangle had claimed it (overlap)."""
    if owner[rr, cc] >= 0:
        return False
    owner[rr, cc] = t
    out[rr, cc] = z
    return True


@jit
def _band_pass1(
    points, triangles, rot, tri_ids, identity, tri_ranges, win_tris, a, xoff, e, yoff,
    row_off, col_off, b0, b1, out, owner, status,
):  # fmt: skip
    """Pass 1 for window rows [b0, b1) (window-relative); see the module docstring."""
    claimed = 0
    doubles = 0
    win_w = out.shape[1]
    gc0 = col_off
    gc1 = col_off + win_w - 1
    for jj in range(win_tris.shape[0]):
        j = win_tris[jj]
        r0 = max(tri_ranges[j, 0], row_off + b0)
        r1 = min(tri_ranges[j, 1], row_off + b1 - 1)
        if r0 > r1:
            continue
        c0 = max(tri_ranges[j, 2], gc0)
        c1 = min(tri_ranges[j, 3], gc1)
        if c0 > c1:
            continue
        t = j if identity else tri_ids[j]
        r = rot[j]
        i0 = triangles[t, r]
        i1 = triangles[t, 0 if r == 2 else r + 1]
        i2 = triangles[t, 2 if r == 0 else r - 1]
        ax_ = points[i0, 0]
        ay_ = points[i0, 1]
        az_ = points[i0, 2]
        bx_ = points[i1, 0]
        by_ = points[i1, 1]
        cx_ = points[i2, 0]
        cy_ = points[i2, 1]
        gx, gy, _ = _plane(ax_, ay_, az_, bx_, by_, points[i1, 2], cx_, cy_, points[i2, 2])
        if not (math.isfinite(gx) and math.isfinite(gy)):
            continue
        for r in range(r0, r1 + 1):
            py = _yc(r, e, yoff)
            rr = r - row_off
            dyz = gy * (py - ay_)
            if c1 - c0 < 4:
                # small triangle: the exact test on each centre of its box is cheapest
                for c in range(c0, c1 + 1):
                    px = _xc(c, a, xoff)
                    if _claims(ax_, ay_, bx_, by_, cx_, cy_, px, py):
                        if _put(out, owner, rr, c - col_off, t, az_ + gx * (px - ax_) + dyz):
                            claimed += 1
                        else:
                            doubles += 1
                continue
            # float estimate of the row's interval, then exact walks at both ends. The estimate
            # is off by a few ulps of the coordinates, far less than a cell: the exact search
            # one column around it finds the interval's ends.
            xl = np.inf
            xr = -np.inf
            for m in range(3):
                if m == 0:
                    ux, uy, vx, vy = ax_, ay_, bx_, by_
                elif m == 1:
                    ux, uy, vx, vy = bx_, by_, cx_, cy_
                else:
                    ux, uy, vx, vy = cx_, cy_, ax_, ay_
                if (uy <= py <= vy) or (vy <= py <= uy):
                    if uy == vy:
                        xs0 = min(ux, vx)
                        xs1 = max(ux, vx)
                    else:
                        xs0 = ux + (py - uy) * (vx - ux) / (vy - uy)
                        xs1 = xs0
                    xl = min(xl, xs0)
                    xr = max(xr, xs1)
            if xl > xr:
                continue
            cl = first_col_ge(xl, a, xoff, gc1 + 1)
            cr = last_col_le(xr, a, xoff, gc1 + 1)
            lo = max(min(cl, cr) - 1, c0)
            hi = min(max(cl, cr) + 1, c1)
            s = -1
            for c in range(lo, hi + 1):
                if _claims(ax_, ay_, bx_, by_, cx_, cy_, _xc(c, a, xoff), py):
                    s = c
                    break
            if s < 0:
                continue
            if s == lo:  # the interval may start further left than estimated
                while s - 1 >= c0 and _claims(
                    ax_, ay_, bx_, by_, cx_, cy_, _xc(s - 1, a, xoff), py
                ):
                    s -= 1
            f = max(s, min(max(cl, cr), c1))
            if _claims(ax_, ay_, bx_, by_, cx_, cy_, _xc(f, a, xoff), py):
                while f + 1 <= c1 and _claims(
                    ax_, ay_, bx_, by_, cx_, cy_, _xc(f + 1, a, xoff), py
                ):
                    f += 1
            else:
                while f > s and not _claims(ax_, ay_, bx_, by_, cx_, cy_, _xc(f, a, xoff), py):
                    f -= 1
            for c in range(s, f + 1):
                if _put(out, owner, rr, c - col_off, t, az_ + gx * (_xc(c, a, xoff) - ax_) + dyz):
                    claimed += 1
                else:
                    doubles += 1
    status[STATUS_PASS1_CELLS] += claimed
    status[STATUS_DOUBLE_CLAIMS] += doubles


@jit
def _gradient(points, triangles, t):
    """The plane gradient of triangle t, as :func:`prepare_triangles` computes it."""
    i0, i1, i2 = canonical_vertices(points, triangles, t)
    gx, gy, _ = _plane(
        points[i0, 0], points[i0, 1], points[i0, 2], points[i1, 0], points[i1, 1],
        points[i1, 2], points[i2, 0], points[i2, 1], points[i2, 2],
    )  # fmt: skip
    return gx, gy


@jit
def _band_items(ranges, items, row_off, h, band, nb):
    """CSR of ``items`` (indices into ``ranges``) by the bands of ``band`` rows they touch."""
    counts = np.zeros(nb + 1, dtype=np.int64)
    for jj in range(items.shape[0]):
        j = items[jj]
        r0 = max(ranges[j, 0] - row_off, 0)
        r1 = min(ranges[j, 1] - row_off, h - 1)
        if r0 > r1 or ranges[j, 2] > ranges[j, 3]:
            continue
        for b in range(r0 // band, r1 // band + 1):
            counts[b + 1] += 1
    for b in range(nb):
        counts[b + 1] += counts[b]
    out = np.empty(counts[nb], dtype=np.int32)
    fill = counts[:nb].copy()
    for jj in range(items.shape[0]):
        j = items[jj]
        r0 = max(ranges[j, 0] - row_off, 0)
        r1 = min(ranges[j, 1] - row_off, h - 1)
        if r0 > r1 or ranges[j, 2] > ranges[j, 3]:
            continue
        for b in range(r0 // band, r1 // band + 1):
            out[fill[b]] = j
            fill[b] += 1
    return counts, out


@jit
def _band_pass2(
    points, triangles, edges, edge_ranges, win_edges, a, xoff, e, yoff,
    row_off, col_off, b0, b1, out, owner, status,
):  # fmt: skip
    """Pass 2 for window rows [b0, b1): unclaimed centres exactly on boundary edges."""
    win_w = out.shape[1]
    gc0 = col_off
    gc1 = col_off + win_w - 1
    for jj in range(win_edges.shape[0]):
        j = win_edges[jj]
        r0 = max(edge_ranges[j, 0], row_off + b0)
        r1 = min(edge_ranges[j, 1], row_off + b1 - 1)
        if r0 > r1:
            continue
        c0 = max(edge_ranges[j, 2], gc0)
        c1 = min(edge_ranges[j, 3], gc1)
        if c0 > c1:
            continue
        t = edges[j, 0]
        side = edges[j, 1]
        gx, gy = _gradient(points, triangles, t)
        if not (math.isfinite(gx) and math.isfinite(gy)):
            continue
        i0 = canonical_vertices(points, triangles, t)[0]
        iu = triangles[t, side]
        iv = triangles[t, (side + 1) % 3]
        ux = points[iu, 0]
        uy = points[iu, 1]
        vx = points[iv, 0]
        vy = points[iv, 1]
        x0 = points[i0, 0]
        y0 = points[i0, 1]
        z0 = points[i0, 2]
        for r in range(r0, r1 + 1):
            py = _yc(r, e, yoff)
            if uy == vy:
                lo = c0
                hi = c1
            else:
                xs = ux + (py - uy) * (vx - ux) / (vy - uy)
                cm = first_col_ge(xs, a, xoff, gc1 + 1)
                lo = max(cm - 2, c0)
                hi = min(cm + 2, c1)
            for c in range(lo, hi + 1):
                cc = c - col_off
                rr = r - row_off
                if owner[rr, cc] >= 0:
                    continue
                px = _xc(c, a, xoff)
                if uy != vy and orient2d(ux, uy, vx, vy, px, py) != 0.0:
                    continue
                owner[rr, cc] = t
                out[rr, cc] = z0 + gx * (px - x0) + gy * (py - y0)
                status[STATUS_PASS2_CELLS] += 1


def rasterize_window(
    points, triangles, rot, tri_ids, tri_ranges, win_tris, edges, edge_ranges, win_edges,
    a, xoff, e, yoff, row_off, col_off, nbands, out, owner,
):  # fmt: skip
    """Rasterise one window in place, bands of rows in parallel (threads: the kernels release
    the GIL).

    Inputs: ``points`` (n, 3) float64; ``triangles`` (T, 3) int32 CCW; ``tri_ids`` (k,) int32
    the kept triangles (None: all of them, k = T), ``rot`` (k,) int8 their
    canonical first vertices and ``tri_ranges`` (k, 4) int32 their cell boxes (both from
    :func:`prepare_triangles`); ``win_tris`` (m,) int32
    indices into the k kept triangles of those touching this window; ``edges`` (B, 2),
    ``edge_ranges`` (B, 4), ``win_edges`` the same for boundary edges. ``out`` (h, w)
    float32/float64 is pre-filled with nodata and ``owner`` (h, w) int32 with -1; the window's
    top-left cell is (``row_off``, ``col_off``) of the grid. Returns the status counters
    (STATUS_LEN,) int64.
    """
    h = out.shape[0]
    python = running_python()  # the bands run one after the other: one band, the same cells
    nb = 1 if python else max(1, min(nbands, h))
    band = (h + nb - 1) // nb
    st = np.zeros((nb, STATUS_LEN), dtype=np.int64)
    identity = tri_ids is None
    ids = _NO_IDS if identity else tri_ids
    toff, titems = _band_items(tri_ranges, win_tris, row_off, h, band, nb)
    eoff, eitems = _band_items(edge_ranges, win_edges, row_off, h, band, nb)
    if python:
        points, triangles, rot, ids, tri_ranges, titems, edges, edge_ranges, eitems = (
            _python_numbers(
                points, triangles, rot, ids, tri_ranges, titems, edges, edge_ranges, eitems,
            )
        )  # fmt: skip
    in_parallel(
        _band,
        [
            (points, triangles, rot, ids, identity, tri_ranges, titems[toff[b] : toff[b + 1]],
             edges, edge_ranges, eitems[eoff[b] : eoff[b + 1]],
             a, xoff, e, yoff, row_off, col_off, b * band, min(h, b * band + band), out, owner,
             st[b])
            for b in range(nb)
            if b * band < h
        ],
    )  # fmt: skip
    return st.sum(axis=0)


@jit
def _band(
    points, triangles, rot, tri_ids, identity, tri_ranges, titems, edges, edge_ranges, eitems,
    a, xoff, e, yoff, row_off, col_off, b0, b1, out, owner, st,
):  # fmt: skip
    """Both passes of :func:`rasterize_window` over the rows ``b0:b1`` of the window."""
    _band_pass1(
        points, triangles, rot, tri_ids, identity, tri_ranges, titems,
        a, xoff, e, yoff, row_off, col_off, b0, b1, out, owner, st,
    )  # fmt: skip
    _band_pass2(
        points, triangles, edges, edge_ranges, eitems,
        a, xoff, e, yoff, row_off, col_off, b0, b1, out, owner, st,
    )  # fmt: skip
