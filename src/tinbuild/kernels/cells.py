"""Kernels of a collection's index (:mod:`tinbuild.collection.index`): the cell of each point,
the cells' counts and tight bounding boxes, the points ordered by block, and the questions a
tile's certificate asks -- which cells (holding points, not loaded by the tile) a closed disc or
the open half-plane beyond a hull edge may reach -- with the exact tests of the points fetched
from them.

A cell is the square ``[x0 + i s, x0 + (i + 1) s) x [y0 + j s, y0 + (j + 1) s)`` of the index
grid (``s`` the cell size), numbered ``j nx + i``; a point beyond the grid goes to the cell at
its border (the number is clipped), so every point has exactly one cell, computed by the same
floating-point operations wherever it is computed (:func:`cell_ids`). A box is ``(xmin, ymin,
xmax, ymax)`` of the points themselves, ``(inf, inf, -inf, -inf)`` for a cell without any.

The queries walk a pyramid of boxes (level 0 the cells, each level above it the union of 2 x 2
boxes of the level below) from the top, skipping every box the disc or half-plane cannot reach:
a disc is tested with a floating-point distance and a margin that errs only towards "may reach"
(:func:`box_may_meet_disc`), a half-plane exactly (a box holds a point strictly beyond a line
only if one of its corners is strictly beyond it: :func:`orient2d`). Nothing here raises.
"""

import math

import numpy as np

from tinbuild._jit import jit, jit_inline
from tinbuild.kernels.predicates import incircle, orient2d
from tinbuild.kernels.sort import _cell_key, within_tol

EPS = 2.0**-52


@jit
def cell_ids(x, y, x0, y0, size, nx, ny):
    """(n,) int64: the cell number ``j nx + i`` of each point (``i``, ``j`` clipped to the
    ``nx`` x ``ny`` grid)."""
    n = x.shape[0]
    out = np.empty(n, np.int64)
    last_i = np.int64(nx) - 1
    last_j = np.int64(ny) - 1
    for k in range(n):
        fi = math.floor((x[k] - x0) / size)
        fj = math.floor((y[k] - y0) / size)
        i = np.int64(0) if fi < 0 else (last_i if fi > last_i else np.int64(fi))
        j = np.int64(0) if fj < 0 else (last_j if fj > last_j else np.int64(fj))
        out[k] = j * np.int64(nx) + i
    return out


@jit
def block_order(cell, nx, side, nbx, nblocks):
    """``(order, starts)``: the rows in the order of their block (``side`` x ``side`` cells,
    ``nbx`` blocks a row), stable (file order kept within a block); block ``b``'s rows are
    ``order[starts[b]:starts[b + 1]]``."""
    n = cell.shape[0]
    blk = np.empty(n, np.int64)
    starts = np.zeros(np.int64(nblocks) + 1, np.int64)
    w = np.int64(nx)
    s = np.int64(side)
    for k in range(n):
        c = cell[k]
        j = c // w
        i = c - j * w
        b = (j // s) * np.int64(nbx) + i // s
        blk[k] = b
        starts[b + 1] += 1
    for b in range(nblocks):
        starts[b + 1] += starts[b]
    fill = starts[:nblocks].copy()
    order = np.empty(n, np.int64)
    for k in range(n):
        b = blk[k]
        order[fill[b]] = k
        fill[b] += 1
    return order, starts


@jit
def add_cell_stats(x, y, cell, nx, i0, j0, count, box):
    """Count the points into ``count`` (h, w) and grow ``box`` (h, w, 4) by them: the window of
    the grid whose first cell is (``i0``, ``j0``) (it holds every point's cell)."""
    w = np.int64(nx)
    for k in range(x.shape[0]):
        c = cell[k]
        j = c // w
        i = c - j * w
        li = i - np.int64(i0)
        lj = j - np.int64(j0)
        count[lj, li] += 1
        if x[k] < box[lj, li, 0]:
            box[lj, li, 0] = x[k]
        if y[k] < box[lj, li, 1]:
            box[lj, li, 1] = y[k]
        if x[k] > box[lj, li, 2]:
            box[lj, li, 2] = x[k]
        if y[k] > box[lj, li, 3]:
            box[lj, li, 3] = y[k]


@jit_inline
def box_may_meet_disc(b0, b1, b2, b3, cx, cy, reach):
    """False only when the box (b0, b1, b2, b3) surely misses the closed disc of centre
    (cx, cy) and radius ``reach`` (NaN or inf: it may meet)."""
    dx = max(max(b0 - cx, 0.0), cx - b2)
    dy = max(max(b1 - cy, 0.0), cy - b3)
    dist = math.sqrt(dx * dx + dy * dy)
    return not (dist > reach + 4.0 * EPS * (dist + reach))


@jit_inline
def box_beyond(b0, b1, b2, b3, ux, uy, vx, vy):
    """A corner of the box is strictly right of the line from u to v (exact)."""
    return (
        orient2d(ux, uy, vx, vy, b0, b1) < 0.0
        or orient2d(ux, uy, vx, vy, b2, b1) < 0.0
        or orient2d(ux, uy, vx, vy, b0, b3) < 0.0
        or orient2d(ux, uy, vx, vy, b2, b3) < 0.0
    )


@jit
def _grown(a, n):
    out = np.empty((2 * a.shape[0] + 16, 2), np.int64)
    out[:n] = a[:n]
    return out


@jit
def _reached(boxes, offs, widths, heights, loaded, q, kind, out, n):
    """Append to ``out`` (rows ``[q, cell]``, ``n`` used) the cells not ``loaded`` holding
    points whose box may be reached by query ``q``: ``kind`` (cx, cy, reach) for a disc, or
    (ux, uy, vx, vy) for the half-plane right of u -> v (a disc when kind[3] is NaN)."""
    top = offs.shape[0] - 1
    stack = np.empty((64 + 4 * offs.shape[0] * 4, 2), np.int64)
    sp = 0
    for r in range(heights[top]):
        for c in range(widths[top]):
            if sp >= stack.shape[0]:
                stack = _grown(stack, sp)
            stack[sp, 0] = top
            stack[sp, 1] = r * widths[top] + c
            sp += 1
    disc = math.isnan(kind[3])
    while sp > 0:
        sp -= 1
        level = stack[sp, 0]
        node = stack[sp, 1]
        row = offs[level] + node
        b0 = boxes[row, 0]
        b1 = boxes[row, 1]
        b2 = boxes[row, 2]
        b3 = boxes[row, 3]
        if b0 > b2:
            continue  # no point below
        if disc:
            if not box_may_meet_disc(b0, b1, b2, b3, kind[0], kind[1], kind[2]):
                continue
        elif not box_beyond(b0, b1, b2, b3, kind[0], kind[1], kind[2], kind[3]):
            continue
        if level == 0:
            if loaded[node] == 0:
                if n >= out.shape[0]:
                    out = _grown(out, n)
                out[n, 0] = q
                out[n, 1] = node
                n += 1
            continue
        w = widths[level]
        r = node // w
        c = node - r * w
        below = level - 1
        wb = widths[below]
        hb = heights[below]
        for dr in range(2):
            for dc in range(2):
                rb = 2 * r + dr
                cb = 2 * c + dc
                if rb < hb and cb < wb:
                    if sp >= stack.shape[0]:
                        stack = _grown(stack, sp)
                    stack[sp, 0] = below
                    stack[sp, 1] = rb * wb + cb
                    sp += 1
    return out, n


@jit
def cells_reached(boxes, offs, widths, heights, loaded, queries):
    """(m, 2) int64 rows ``[query, cell]``: for each query (a row of ``queries``: ``cx, cy,
    reach, NaN`` for a closed disc, ``ux, uy, vx, vy`` for the open half-plane right of u -> v)
    the cells holding points, not ``loaded`` (uint8 per cell), that it may reach. ``boxes`` is
    the pyramid: level ``l`` is ``boxes[offs[l]:]``, ``heights[l]`` x ``widths[l]`` boxes in
    row order, level 0 the cells."""
    out = np.empty((256, 2), np.int64)
    n = 0
    for q in range(queries.shape[0]):
        out, n = _reached(boxes, offs, widths, heights, loaded, q, queries[q], out, n)
    return out[:n].copy()


@jit
def disc_conflicts(tx, ty, walls, pairs, starts, cells, px, py):
    """(m,) int64: for each pair (rows ``[triangle, cell]``) how many of the cell's points lie
    in the closed circumdisc of the triangle (exact in-circle test, >= 0) and are not hidden
    behind one of its walls; ``tx``, ``ty`` (T, 3) the triangles' corners (CCW), ``walls``
    (T, 3) uint8: side j (corner j to j + 1) is a breakline, and a point strictly beyond it is
    hidden (every segment from the triangle's interior to a point of the disc beyond the chord
    crosses the chord's open interior: it cannot see the triangle); ``cells`` the sorted cells
    whose points are given, ``px[starts[k]:starts[k + 1]]`` those of ``cells[k]`` (every pair's
    cell is there)."""
    out = np.zeros(pairs.shape[0], np.int64)
    for m in range(pairs.shape[0]):
        t = pairs[m, 0]
        k = np.searchsorted(cells, pairs[m, 1])
        for p in range(starts[k], starts[k + 1]):
            s = incircle(tx[t, 0], ty[t, 0], tx[t, 1], ty[t, 1], tx[t, 2], ty[t, 2], px[p], py[p])
            if s < 0.0:
                continue
            hidden = False
            for j in range(3):
                if walls[t, j] != 0:
                    i = j + 1 if j < 2 else 0
                    if orient2d(tx[t, j], ty[t, j], tx[t, i], ty[t, i], px[p], py[p]) < 0.0:
                        hidden = True
            if not hidden:
                out[m] += 1
    return out


@jit
def edge_conflicts(ex, ey, pairs, starts, cells, px, py):
    """(m,) int64: for each pair (rows ``[edge, cell]``) how many of the cell's points lie
    strictly right of the hull edge (``ex``, ``ey`` (H, 2): its start and end; exact)."""
    out = np.zeros(pairs.shape[0], np.int64)
    for m in range(pairs.shape[0]):
        h = pairs[m, 0]
        k = np.searchsorted(cells, pairs[m, 1])
        for p in range(starts[k], starts[k + 1]):
            if orient2d(ex[h, 0], ey[h, 0], ex[h, 1], ey[h, 1], px[p], py[p]) < 0.0:
                out[m] += 1
    return out


@jit
def flood(empty, seeds):
    """(h, w) uint8: the cells of ``empty`` (h, w uint8) 4-connected through empty cells to a
    cell of ``seeds`` (h, w uint8) that is empty."""
    h, w = empty.shape
    out = np.zeros((h, w), np.uint8)
    stack = np.empty(h * w, np.int64)
    sp = 0
    for r in range(h):
        for c in range(w):
            if seeds[r, c] and empty[r, c] and not out[r, c]:
                out[r, c] = 1
                stack[sp] = r * w + c
                sp += 1
    while sp > 0:
        sp -= 1
        r = stack[sp] // w
        c = stack[sp] - r * w
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            rr = r + dr
            cc = c + dc
            if 0 <= rr < h and 0 <= cc < w and empty[rr, cc] and not out[rr, cc]:
                out[rr, cc] = 1
                stack[sp] = rr * w + cc
                sp += 1
    return out


@jit
def hull_candidates(x, y):
    """(n,) bool: the points that may be vertices of the convex hull -- all but those surely
    strictly inside the polygon of the extreme points in eight directions (x, y, x + y, x - y;
    Akl and Toussaint's heuristic), tested in floating point with a margin far above its
    rounding, so that no hull vertex is ever left out."""
    n = x.shape[0]
    keep = np.ones(n, np.bool_)
    if n < 9:
        return keep
    ext = np.empty(8, np.int64)
    best = np.empty(8)
    for d in range(8):
        best[d] = -np.inf
    for k in range(n):
        vals = (-x[k], -x[k] - y[k], -y[k], x[k] - y[k], x[k], x[k] + y[k], y[k], y[k] - x[k])
        for d in range(8):
            if vals[d] > best[d]:
                best[d] = vals[d]
                ext[d] = k
    # the octagon, counter-clockwise: min x, min x + y, min y, max x - y, max x, max x + y, ...
    for k in range(n):
        inside = True
        for d in range(8):
            a = ext[d]
            b = ext[(d + 1) % 8]
            if a == b:
                continue
            ux = x[b] - x[a]
            uy = y[b] - y[a]
            vx = x[k] - x[a]
            vy = y[k] - y[a]
            det = ux * vy - uy * vx
            bound = 8.0 * EPS * (abs(ux * vy) + abs(uy * vx))
            if not det > bound:
                inside = False
                break
        if inside:
            keep[k] = False
    return keep


@jit
def convex_hull(x, y, order):
    """The vertices of the convex hull of the points (``order``: their indices sorted by x,
    then y; duplicates allowed), counter-clockwise from the lowest (x, y), collinear points
    left out: Andrew's monotone chain with the exact orientation test."""
    n = order.shape[0]
    out = np.empty(2 * n + 1, np.int64)
    m = 0
    for s in range(n):
        k = order[s]
        while m >= 2 and orient2d(x[out[m - 2]], y[out[m - 2]], x[out[m - 1]], y[out[m - 1]],
                                  x[k], y[k]) <= 0.0:  # fmt: skip
            m -= 1
        out[m] = k
        m += 1
    lower = m + 1
    for s in range(n - 2, -1, -1):
        k = order[s]
        while m >= lower and orient2d(x[out[m - 2]], y[out[m - 2]], x[out[m - 1]],
                                      y[out[m - 1]], x[k], y[k]) <= 0.0:  # fmt: skip
            m -= 1
        out[m] = k
        m += 1
    return out[: max(m - 1, 1)].copy() if n else out[:0].copy()


@jit
def discs_to_ask(px, py, triangles, mask, square):
    """``(near, ask, X, Y, reach)``: how many triangles ``mask`` (T,) uint8 names (those at the
    core, and those the options' certificates add), and of those the ones whose closed
    circumdisc may reach beyond the open ``square`` (the cells a tile loaded whole): their
    rows, circumcentres and
    radii grown by a margin of ``128 eps (R L^2 / |d| + R + |a|)`` (R the radius, L the longest
    side, d four times the signed area, |a| the first vertex's largest coordinate), which bounds
    the rounding of centre and radius (computed relative to the first vertex); inf where the
    triangle is too flat to tell. A disc is surely inside the square when its centre is
    farther than its radius (and a margin) from each side."""
    T = triangles.shape[0]
    ask = np.empty(T, np.int64)
    X = np.empty(T)
    Y = np.empty(T)
    R = np.empty(T)
    near = 0
    m = 0
    for t in range(T):
        if not mask[t]:
            continue
        a = triangles[t, 0]
        b = triangles[t, 1]
        c = triangles[t, 2]
        ax = px[a]
        ay = py[a]
        near += 1
        bx = px[b] - ax
        by = py[b] - ay
        cx = px[c] - ax
        cy = py[c] - ay
        d = 2.0 * (bx * cy - by * cx)
        b2 = bx * bx + by * by
        c2 = cx * cx + cy * cy
        longest = max(max(b2, c2), (cx - bx) * (cx - bx) + (cy - by) * (cy - by))
        if d != 0.0:
            ux = (cy * b2 - by * c2) / d
            uy = (bx * c2 - cx * b2) / d
            r = math.sqrt(ux * ux + uy * uy)
            reach = r + 128.0 * EPS * (r * longest / abs(d) + r + max(abs(ax), abs(ay)))
            cx0 = ax + ux
            cy0 = ay + uy
        else:
            reach = np.inf
            cx0 = ax
            cy0 = ay
        if not (math.isfinite(reach) and math.isfinite(cx0) and math.isfinite(cy0)):
            reach = np.inf
            cx0 = ax
            cy0 = ay
        grow = reach + 4.0 * EPS * (abs(cx0) + abs(cy0) + reach)
        if (cx0 - grow > square[0] and cx0 + grow < square[2]
                and cy0 - grow > square[1] and cy0 + grow < square[3]):  # fmt: skip
            continue
        ask[m] = t
        X[m] = cx0
        Y[m] = cy0
        R[m] = reach
        m += 1
    return near, ask[:m].copy(), X[:m].copy(), Y[:m].copy(), R[:m].copy()


@jit_inline
def _in_box(x, y, box):
    return box[0] <= x <= box[2] and box[1] <= y <= box[3]


@jit
def touching(px, py, triangles, box):
    """(T,) uint8: the triangles that meet the closed ``box`` (exactly: a triangle and a box,
    both convex, are apart only if an axis of the box or a side of the triangle separates them;
    a side does when every corner of the box lies strictly beyond it, :func:`orient2d`). A
    sliver whose bounding box spans the box but which passes beside it does not touch it (the
    long triangles of a tile's concave outline, which a bounding-box test took for the core's).
    A degenerate (collinear) triangle is taken by its bounding box."""
    T = triangles.shape[0]
    out = np.zeros(T, np.uint8)
    cx = (box[0], box[2], box[2], box[0])
    cy = (box[1], box[1], box[3], box[3])
    for t in range(T):
        a = triangles[t, 0]
        b = triangles[t, 1]
        c = triangles[t, 2]
        if not (min(px[a], min(px[b], px[c])) <= box[2] and max(px[a], max(px[b], px[c])) >= box[0]
                and min(py[a], min(py[b], py[c])) <= box[3]
                and max(py[a], max(py[b], py[c])) >= box[1]):  # fmt: skip
            continue
        if _in_box(px[a], py[a], box) or _in_box(px[b], py[b], box) or _in_box(px[c], py[c], box):
            out[t] = 1  # (most of them: a vertex in the box)
            continue
        turn = orient2d(px[a], py[a], px[b], py[b], px[c], py[c])
        apart = False
        if turn != 0.0:
            s = 1.0 if turn > 0.0 else -1.0
            for k in range(3):
                u = triangles[t, k]
                v = triangles[t, (k + 1) % 3]
                beyond = 0
                for q in range(4):
                    if s * orient2d(px[u], py[u], px[v], py[v], cx[q], cy[q]) < 0.0:
                        beyond += 1
                if beyond == 4:
                    apart = True
                    break
        if not apart:
            out[t] = 1
    return out


@jit
def long_reach(px, py, triangles, neighbors, limit, start):
    """``(reached, sides)``: the triangles reached from ``start`` (T,) uint8 by crossing sides
    longer than ``limit`` (2D length, as :mod:`tinbuild.trim` computes it) -- the only way the
    concavity peel goes from the hull inwards -- and the hull sides longer than ``limit`` of the
    reached triangles, rows ``[triangle, side]`` (through one the peel comes in)."""
    T = triangles.shape[0]
    reached = np.zeros(T, np.uint8)
    stack = np.empty(T, np.int64)
    sides = np.empty((T + 1, 2), np.int64)
    sp = 0
    m = 0
    for t in range(T):
        if start[t]:
            reached[t] = 1
            stack[sp] = t
            sp += 1
    while sp > 0:
        sp -= 1
        t = stack[sp]
        for k in range(3):
            a = triangles[t, k]
            b = triangles[t, (k + 1) % 3]
            dx = px[b] - px[a]
            dy = py[b] - py[a]
            if not math.sqrt(dx * dx + dy * dy) > limit:
                continue
            u = neighbors[t, k]
            if u < 0:
                if m >= sides.shape[0]:
                    sides = _grown(sides, m)
                sides[m, 0] = t
                sides[m, 1] = k
                m += 1
            elif not reached[u]:
                reached[u] = 1
                stack[sp] = u
                sp += 1
    return reached, sides[:m].copy()


@jit
def within_tolerance(ax, ay, bx, by, tol):
    """(m,) uint8: the points ``b`` that lie within ``tol`` of a point ``a`` -- the test of
    :func:`tinbuild.kernels.sort.cluster_tolerance`, to the bit (squared distances, or the
    distance itself where ``tol * tol`` would underflow or overflow), on a grid of cells of
    ``tol`` (or of 2**-52 of the points' extent when that is larger)."""
    n = ax.shape[0]
    m = bx.shape[0]
    out = np.zeros(m, np.uint8)
    if n == 0 or m == 0:
        return out
    x0 = min(ax.min(), bx.min())
    y0 = min(ay.min(), by.min())
    span = max(max(ax.max(), bx.max()) - x0, max(ay.max(), by.max()) - y0)
    cell = tol
    if span > cell * 2.0**52:
        cell = span * 2.0**-52
    key = np.empty(n, np.int64)
    for i in range(n):
        cx = np.int64(math.floor((ax[i] - x0) / cell))
        cy = np.int64(math.floor((ay[i] - y0) / cell))
        key[i] = _cell_key(cx, cy)
    order = np.argsort(key, kind="mergesort")
    skey = key[order]
    for k in range(m):
        cx = np.int64(math.floor((bx[k] - x0) / cell))
        cy = np.int64(math.floor((by[k] - y0) / cell))
        found = False
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                h = _cell_key(cx + dx, cy + dy)
                lo = np.searchsorted(skey, h, side="left")
                hi = np.searchsorted(skey, h, side="right")
                for s in range(lo, hi):
                    j = order[s]
                    if within_tol(ax[j] - bx[k], ay[j] - by[k], tol):
                        found = True
                        break
                if found:
                    break
            if found:
                break
        if found:
            out[k] = 1
    return out
