"""Contour tracing on the TIN's triangles (exact linear contours, no grid).

The rule at a level L: a vertex is *above* when ``z >= L`` and *below* when ``z < L`` (a vertex
exactly at the level counts as above, as if the level were infinitesimally lower). A triangle
with vertices on both sides is crossed by exactly two of its sides, those from an above to a
below vertex, and carries one segment between their crossing points. The segment is directed
with the above ground on its left::

          a (above)                    entry side: from an above to a below vertex (CCW)
         / \\                           exit side:  from a below to an above vertex
    in  *   *  out       in -> out     the exit side of one triangle is the entry side of
       /     \\                         the triangle across it, so segments join into lines
      b ----- c  (below)

The crossing point of a side depends on its edge and the level only: with u the below and w the
above end, it is w itself when ``z[w] == L`` (a *node* that is a TIN vertex), else
``u + (L - z[u]) / (z[w] - z[u]) * (w - u)`` (a node on TIN edge e, key ``n + e``; the z halved
first where ``z[w] - z[u]`` overflows). Both triangles of an edge therefore get bit-identical
coordinates.

Degenerate pieces, which only appear with vertices exactly at a level:

* a triangle whose two crossing points are the same vertex w (w its only vertex at or above
  L) has a zero-length segment: it is dropped (*loop*);
* a segment along an edge wq whose two ends are at the level is *cancelled* when the
  triangle across wq carries the reversed segment (lower ground on both sides: a crest exactly
  at the level has no width and no contour);
* a line then reaches a vertex w and leaves it by the next live segment turning around w
  (skipping loops, and jumping across a cancelled pair), which keeps the lines simple.

Triangles entirely at or above the level (flat triangles at the level included) carry nothing.
Lines end where the kept TIN ends (a neighbour of -1) and are closed when they come back (to
their first segment, or to the boundary vertex at the level they started from).
"""

import numpy as np

from tinbuild._jit import jit, jit_inline

OK = 0
BROKEN_CHAIN = 1  # a segment with two predecessors, or a walk that met a used segment
NO_EXIT = 2  # a line reached a vertex and found no way on (inconsistent tables)

_LIVE = 0
_LOOP = 1
_CANCELLED = 2


@jit_inline
def _first_above(levels, value):
    """The number of levels <= value (levels increasing)."""
    lo = 0
    hi = levels.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if levels[mid] <= value:
            lo = mid + 1
        else:
            hi = mid
    return lo


@jit
def level_buckets(z, triangles, keep, levels):
    """The kept triangles crossed by each level, as CSR arrays.

    z (n,) float64; triangles (T, 3) int32; keep (T,) bool; levels (L,) float64 increasing.
    Triangle t is crossed by the levels with zmin_t < level <= zmax_t. Returns (start (L + 1,)
    int64, triangles (S,) int32), the triangles of level k being
    ``triangles[start[k]:start[k + 1]]`` in increasing id order.
    """
    n_levels = levels.shape[0]
    n_tri = triangles.shape[0]
    lo = np.empty(n_tri, dtype=np.int64)
    hi = np.empty(n_tri, dtype=np.int64)
    for t in range(n_tri):
        za = z[triangles[t, 0]]
        zb = z[triangles[t, 1]]
        zc = z[triangles[t, 2]]
        lo[t] = _first_above(levels, min(za, zb, zc))
        hi[t] = _first_above(levels, max(za, zb, zc)) if keep[t] else lo[t]
    count = np.zeros(n_levels + 1, dtype=np.int64)
    for t in range(n_tri):
        for k in range(lo[t], hi[t]):
            count[k + 1] += 1
    for k in range(n_levels):
        count[k + 1] += count[k]
    fill = count[:-1].copy()
    out = np.empty(count[n_levels], dtype=np.int32)
    for t in range(n_tri):
        for k in range(lo[t], hi[t]):
            out[fill[k]] = t
            fill[k] += 1
    return count, out


@jit_inline
def _side_key(t, k, triangles, triangle_table, z, level, n):
    """Node key of the crossing on side k of t: a vertex id (< n) or n + edge id."""
    a = triangles[t, k]
    b = triangles[t, (k + 1) % 3]
    w = a if z[a] >= level else b
    if z[w] == level:
        return np.int64(w)
    return np.int64(n) + np.int64(triangle_table[t, k])


@jit_inline
def node_xy(key, n, xy, z, edge_table, level):
    """Coordinates of a node (see the module docstring): a pure function of key and level."""
    if key < n:
        return xy[key, 0], xy[key, 1]
    e = key - n
    p = edge_table[e, 0]
    q = edge_table[e, 1]
    if z[p] < level:
        u = p
        w = q
    else:
        u = q
        w = p
    dz = z[w] - z[u]
    if dz == np.inf:
        # elevations near 1e308: the halves give the same ratio (halving is exact there)
        s = (0.5 * level - 0.5 * z[u]) / (0.5 * z[w] - 0.5 * z[u])
    else:
        s = (level - z[u]) / dz
    return xy[u, 0] + s * (xy[w, 0] - xy[u, 0]), xy[u, 1] + s * (xy[w, 1] - xy[u, 1])


@jit_inline
def _grow_xy(a, need):
    if need <= a.shape[0]:
        return a
    b = np.empty((max(need, 2 * a.shape[0]), 2), dtype=a.dtype)
    b[: a.shape[0]] = a
    return b


@jit_inline
def _grow_1d(a, need):
    if need <= a.shape[0]:
        return a
    b = np.empty(max(need, 2 * a.shape[0]), dtype=a.dtype)
    b[: a.shape[0]] = a
    return b


@jit
def trace_contours(
    xy, z, triangles, triangle_table, edge_table, neighbors, levels, bucket_start, bucket_tri
):
    """Trace the contour lines of every level.

    xy (n, 2) float64, z (n,) float64; triangles (T, 3) int32 CCW; triangle_table (T, 3) int32
    edge ids (side k of t is edge triangle_table[t, k]); edge_table (E, 4) int32; neighbors
    (T, 3) int32 with -1 across the boundary of the kept TIN; levels (L,) float64 increasing;
    bucket_start, bucket_tri from :func:`level_buckets` (kept triangles only).

    Returns (status, vertex_xy (P, 2) float64, vertex_node (P,) int64, line_start (N + 1,)
    int64, line_level (N,) int32, line_closed (N,) bool, n_cancelled, n_loops). A closed
    line repeats its first vertex at its end. status is OK or an error code (and the arrays
    then hold what was traced before the problem).
    """
    n = xy.shape[0]
    n_tri = triangles.shape[0]
    n_levels = levels.shape[0]
    local = np.full(n_tri, -1, dtype=np.int64)
    stamp = np.full(n_tri, -1, dtype=np.int64)
    max_m = 0
    for k in range(n_levels):
        max_m = max(max_m, bucket_start[k + 1] - bucket_start[k])
    ent = np.empty(max_m, dtype=np.int8)
    ext = np.empty(max_m, dtype=np.int8)
    key_in = np.empty(max_m, dtype=np.int64)
    key_out = np.empty(max_m, dtype=np.int64)
    state = np.empty(max_m, dtype=np.int8)
    succ = np.empty(max_m, dtype=np.int64)
    has_pred = np.empty(max_m, dtype=np.bool_)
    used = np.empty(max_m, dtype=np.bool_)

    cap = max(16, bucket_start[n_levels] + bucket_start[n_levels] // 8)
    out_xy = np.empty((cap, 2), dtype=np.float64)
    out_node = np.empty(cap, dtype=np.int64)
    line_start = np.empty(1024, dtype=np.int64)
    line_level = np.empty(1024, dtype=np.int32)
    line_closed = np.empty(1024, dtype=np.bool_)
    n_pts = 0
    n_lines = 0
    n_cancelled = np.int64(0)
    n_loops = np.int64(0)
    status = OK
    line_start[0] = 0

    for li in range(n_levels):
        level = levels[li]
        a0 = bucket_start[li]
        m = bucket_start[li + 1] - a0
        for j in range(m):
            t = bucket_tri[a0 + j]
            local[t] = j
            stamp[t] = li
        # entry / exit sides and their nodes
        for j in range(m):
            t = bucket_tri[a0 + j]
            e_in = -1
            e_out = -1
            for k in range(3):
                above_k = z[triangles[t, k]] >= level
                above_k1 = z[triangles[t, (k + 1) % 3]] >= level
                if above_k and not above_k1:
                    e_in = k
                elif above_k1 and not above_k:
                    e_out = k
            ent[j] = e_in
            ext[j] = e_out
            key_in[j] = _side_key(t, e_in, triangles, triangle_table, z, level, n)
            key_out[j] = _side_key(t, e_out, triangles, triangle_table, z, level, n)
        # loops (zero length) and cancelled pairs (an edge at the level, lower on both sides)
        for j in range(m):
            if key_in[j] == key_out[j]:
                state[j] = _LOOP
                n_loops += 1
            elif key_in[j] < n and key_out[j] < n:
                t = bucket_tri[a0 + j]
                t2 = neighbors[t, 3 - ent[j] - ext[j]]
                if t2 >= 0 and stamp[t2] == li:
                    state[j] = _CANCELLED
                    n_cancelled += 1
                else:
                    state[j] = _LIVE
            else:
                state[j] = _LIVE
        # successors
        for j in range(m):
            succ[j] = -1
            has_pred[j] = False
            used[j] = False
        for j in range(m):
            if state[j] != _LIVE:
                continue
            t = bucket_tri[a0 + j]
            side = ext[j]
            nxt = -1
            for _ in range(m + 1):
                t2 = neighbors[t, side]
                if t2 < 0:
                    break
                j2 = local[t2]
                if stamp[t2] != li:  # cannot happen: the edge is crossed, t2 is kept
                    status = NO_EXIT
                    break
                if state[j2] == _LIVE:
                    nxt = j2
                    break
                if state[j2] == _LOOP:
                    t = t2
                    side = ext[j2]
                else:  # cancelled: jump to its twin across the edge at the level
                    t3 = neighbors[t2, 3 - ent[j2] - ext[j2]]
                    t = t3
                    side = ext[local[t3]]
            if nxt >= 0:
                if has_pred[nxt]:
                    status = BROKEN_CHAIN
                has_pred[nxt] = True
            succ[j] = nxt
        if status != OK:
            break
        # emit: open lines from their first segment, then the closed ones
        for closed_pass in range(2):
            for j0 in range(m):
                if state[j0] != _LIVE or used[j0]:
                    continue
                if closed_pass == 0 and has_pred[j0]:
                    continue
                first = n_pts
                out_xy = _grow_xy(out_xy, n_pts + 1)
                out_node = _grow_1d(out_node, n_pts + 1)
                x, y = node_xy(key_in[j0], n, xy, z, edge_table, level)
                out_xy[n_pts, 0] = x
                out_xy[n_pts, 1] = y
                out_node[n_pts] = key_in[j0]
                n_pts += 1
                j = j0
                while True:
                    if used[j]:
                        status = BROKEN_CHAIN
                        break
                    used[j] = True
                    x, y = node_xy(key_out[j], n, xy, z, edge_table, level)
                    # equal coordinates from rounding next to a vertex: no zero-length piece
                    if x != out_xy[n_pts - 1, 0] or y != out_xy[n_pts - 1, 1]:
                        out_xy = _grow_xy(out_xy, n_pts + 1)
                        out_node = _grow_1d(out_node, n_pts + 1)
                        out_xy[n_pts, 0] = x
                        out_xy[n_pts, 1] = y
                        out_node[n_pts] = key_out[j]
                        n_pts += 1
                    j = succ[j]
                    if j < 0 or j == j0:
                        break
                if status != OK:
                    break
                # also closed: a line that leaves a boundary vertex at the level and comes back
                closed = j == j0 or (n_pts - first > 1 and out_node[n_pts - 1] == out_node[first])
                if closed and (
                    out_xy[n_pts - 1, 0] != out_xy[first, 0]
                    or out_xy[n_pts - 1, 1] != out_xy[first, 1]
                ):
                    out_xy = _grow_xy(out_xy, n_pts + 1)
                    out_node = _grow_1d(out_node, n_pts + 1)
                    out_xy[n_pts] = out_xy[first]
                    out_node[n_pts] = out_node[first]
                    n_pts += 1
                count = n_pts - first
                if count < (4 if closed else 2):  # collapsed to a point or a spike
                    n_pts = first
                    continue
                line_start = _grow_1d(line_start, n_lines + 2)
                line_level = _grow_1d(line_level, n_lines + 1)
                line_closed = _grow_1d(line_closed, n_lines + 1)
                line_level[n_lines] = li
                line_closed[n_lines] = closed
                n_lines += 1
                line_start[n_lines] = n_pts
            if status != OK:
                break
        if status != OK:
            break
    return (
        status,
        out_xy[:n_pts],
        out_node[:n_pts],
        line_start[: n_lines + 1],
        line_level[:n_lines],
        line_closed[:n_lines],
        n_cancelled,
        n_loops,
    )
