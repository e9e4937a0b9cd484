"""Scan-line order (x, then y; input order on exact ties) and duplicate merging.

The order is a stable least-significant-digit radix sort on the IEEE-754 bit patterns of x,
mapped to unsigned integers that sort like the floats (negative numbers have all bits flipped,
positive numbers only the sign bit); passes whose digit is the same for every point are
skipped. From ``BUCKET_MIN`` points a first pass deals the points by x into buckets of about
``BUCKET_SIZE`` (a bucket number that never decreases with x), each then sorted alone in
cache, which replaces the six passes over the whole array. Runs of equal x are then sorted by
y. -0.0 must have been normalised to +0.0 by the
caller (``x + 0.0``).
"""

import math

import numpy as np

from tinbuild._jit import jit, jit_inline

DIGIT_BITS = 11
BUCKETS = 1 << DIGIT_BITS
BUCKET_MIN = 1 << 15  # points: the bucket pass from here
BUCKET_SIZE = 4096  # points a bucket on average

# z rules for merged duplicates
Z_FIRST = 0
Z_LAST = 1
Z_MIN = 2
Z_MAX = 3
Z_MEAN = 4


@jit
def split_columns(a, x, y):
    """``x[:] = a[:, 0] + 0.0`` and ``y[:] = a[:, 1] + 0.0`` (-0.0 becomes +0.0) in one pass
    over the rows of ``a`` (n, 2 or 3), which also checks every column. Returns (finite: every
    value of ``a`` is finite, the largest |x| or |y|, the smallest non-zero |x| or |y|; inf
    when there is none)."""
    finite = True
    big = 0.0
    tiny = math.inf
    ncol = a.shape[1]
    for i in range(a.shape[0]):
        u = a[i, 0] + 0.0
        v = a[i, 1] + 0.0
        x[i] = u
        y[i] = v
        for j in range(ncol):
            if not math.isfinite(a[i, j]):
                finite = False
        for w in (abs(u), abs(v)):
            if w > big:
                big = w
            if 0.0 < w < tiny:
                tiny = w
    return finite, big, tiny


@jit
def float_keys(v):
    """uint64 keys that sort like the float64 values v (no NaN)."""
    bits = v.view(np.uint64)
    out = np.empty(v.shape[0], np.uint64)
    sign = np.uint64(1) << np.uint64(63)
    for i in range(v.shape[0]):
        b = bits[i]
        if b & sign:
            out[i] = ~b
        else:
            out[i] = b | sign
    return out


@jit
def radix_sort_pairs(keys, idx):
    """Stable sort of (keys, idx) by keys, in place (LSD radix, 11-bit digits)."""
    n = keys.shape[0]
    k2 = np.empty_like(keys)
    i2 = np.empty_like(idx)
    count = np.zeros(BUCKETS, np.int64)
    mask = np.uint64(BUCKETS - 1)
    src_k = keys
    src_i = idx
    dst_k = k2
    dst_i = i2
    swapped = False
    for p in range((64 + DIGIT_BITS - 1) // DIGIT_BITS):
        shift = np.uint64(p * DIGIT_BITS)
        for b in range(BUCKETS):
            count[b] = 0
        for j in range(n):
            count[(src_k[j] >> shift) & mask] += 1
        single = False
        for b in range(BUCKETS):
            if count[b] == n:
                single = True
                break
            if count[b] != 0:
                break
        if single:
            continue
        total = 0
        for b in range(BUCKETS):
            c = count[b]
            count[b] = total
            total += c
        for j in range(n):
            d = (src_k[j] >> shift) & mask
            pos = count[d]
            dst_k[pos] = src_k[j]
            dst_i[pos] = src_i[j]
            count[d] = pos + 1
        src_k, dst_k = dst_k, src_k
        src_i, dst_i = dst_i, src_i
        swapped = not swapped
    if swapped:
        for j in range(n):
            keys[j] = src_k[j]
            idx[j] = src_i[j]


@jit
def _sort_run_by_y(idx, y, lo, hi):
    """Stable sort of idx[lo:hi] by y: insertion sort for short runs, the radix sort else."""
    if hi - lo <= 32:
        for i in range(lo + 1, hi):
            v = idx[i]
            yv = y[v]
            j = i - 1
            while j >= lo and y[idx[j]] > yv:
                idx[j + 1] = idx[j]
                j -= 1
            idx[j + 1] = v
        return
    m = hi - lo
    run = np.empty(m, np.int64)
    for i in range(m):
        run[i] = idx[lo + i]
    keys = _float_keys_of(y, run)
    radix_sort_pairs(keys, run)
    for i in range(m):
        idx[lo + i] = run[i]


@jit
def _float_keys_of(v, rows):
    sign = np.uint64(1) << np.uint64(63)
    bits = v.view(np.uint64)
    out = np.empty(rows.shape[0], np.uint64)
    for i in range(rows.shape[0]):
        b = bits[rows[i]]
        out[i] = ~b if b & sign else b | sign
    return out


@jit
def bucket_sort_pairs(x, keys, idx):
    """(keys, idx) sorted stably by keys (the float_keys of x), as new arrays: the points dealt
    into buckets by the value of x (a bucket number that is monotone in x, so each bucket
    holds a range of x and equal x share a bucket), each bucket then sorted alone: insertion
    for up to 64 points, else the radix sort. None when x has no usable range (then sort
    with radix_sort_pairs)."""
    n = keys.shape[0]
    lo = x.min()
    nb = max(1, n // BUCKET_SIZE)
    span = x.max() - lo
    if not span > 0.0:
        return None
    scale = nb / span
    if not scale < math.inf:
        return None
    count = np.zeros(nb + 1, np.int64)
    for i in range(n):
        count[min(int((x[i] - lo) * scale), nb - 1) + 1] += 1
    for b in range(nb):
        count[b + 1] += count[b]
    ks = np.empty_like(keys)
    js = np.empty_like(idx)
    pos = count[:nb].copy()
    for i in range(n):  # stable: each bucket in input order
        b = min(int((x[i] - lo) * scale), nb - 1)
        ks[pos[b]] = keys[i]
        js[pos[b]] = idx[i]
        pos[b] += 1
    for b in range(nb):
        s = count[b]
        e = count[b + 1]
        if e - s > 64:
            radix_sort_pairs(ks[s:e], js[s:e])
            continue
        for i in range(s + 1, e):  # stable insertion sort
            k = ks[i]
            v = js[i]
            j = i - 1
            while j >= s and ks[j] > k:
                ks[j + 1] = ks[j]
                js[j + 1] = js[j]
                j -= 1
            ks[j + 1] = k
            js[j + 1] = v
    return ks, js


@jit
def scanline_order(x, y):
    """Indices that sort the points by x, then y, then input index (all stable).

    One stable sort on x (input order is kept on ties), then each run of equal x, usually
    short, is sorted by y in place."""
    n = x.shape[0]
    idx = np.arange(n).astype(np.int64)
    kx = float_keys(x)
    sorted_pairs = bucket_sort_pairs(x, kx, idx) if n >= BUCKET_MIN else None
    if sorted_pairs is None:
        radix_sort_pairs(kx, idx)
    else:
        kx, idx = sorted_pairs
    lo = np.int64(0)  # not Literal[int](0): one compiled signature per callee
    while lo < n:
        hi = lo + 1
        while hi < n and kx[hi] == kx[lo]:
            hi += 1
        if hi - lo > 1:
            _sort_run_by_y(idx, y, lo, hi)
        lo = hi
    return idx


@jit
def _apply_z_rule(z, rule, members, m0, m1):
    """z of a merged group given by input rows members[m0:m1] in increasing input order."""
    if rule == Z_FIRST:
        return z[members[m0]]
    if rule == Z_LAST:
        return z[members[m1 - 1]]
    v = z[members[m0]]
    if rule == Z_MEAN:
        s = 0.0
        for j in range(m0, m1):
            s += z[members[j]]
        return s / (m1 - m0)
    for j in range(m0 + 1, m1):
        w = z[members[j]]
        if rule == Z_MIN:
            if w < v:
                v = w
        elif w > v:
            v = w
    return v


@jit
def merge_exact(x, y, z, order, rule, pts):
    """Merge points with equal (x, y). ``order`` is the scan-line order; ``z`` (n,), or empty
    when the points have no z (then every zm is NaN).

    Returns (rep, point_of_input, zm): ``rep[j]`` the input row (the first of its group) of the
    j-th distinct point in scan-line order, ``point_of_input[r]`` the distinct point of input
    row r, ``zm[j]`` its z by the rule. Unless ``pts`` is empty, it is (n, 3) and its first rows
    receive the distinct points (x, y, zm), in the same pass (each input row is read once)."""
    n = x.shape[0]
    rep = np.empty(n, np.int32)
    zm = np.empty(n, np.float64)
    point_of_input = np.empty(n, np.int32)
    has_z = z.shape[0] > 0
    write = pts.shape[0] > 0
    m = 0
    g0 = np.int64(0)  # not Literal[int](0): one compiled signature per callee
    while g0 < n:
        r0 = order[g0]
        x0 = x[r0]
        y0 = y[r0]
        g1 = g0 + 1
        while g1 < n and x[order[g1]] == x0 and y[order[g1]] == y0:
            g1 += 1
        rep[m] = r0  # stable sort: the group is in increasing input order
        zm[m] = _apply_z_rule(z, rule, order, g0, g1) if has_z else np.nan
        if write:
            pts[m, 0] = x0
            pts[m, 1] = y0
            pts[m, 2] = zm[m]
        for j in range(g0, g1):
            point_of_input[order[j]] = m
        m += 1
        g0 = g1
    return rep[:m], point_of_input, zm[:m]


@jit
def _cell_key(cx, cy):
    # wrapping int64 arithmetic: a hash, not an injective key (collisions are harmless)
    return (cx * np.int64(73856093)) ^ (cy * np.int64(19349663))


@jit_inline
def within_tol(ddx, ddy, tol):
    """Whether the offset (ddx, ddy) is at most ``tol`` long: squared lengths, or the length
    itself where ``tol * tol`` would underflow or overflow (the one test of every tolerance)."""
    if 1e-150 < tol < 1e150:
        return ddx * ddx + ddy * ddy <= tol * tol
    return math.hypot(ddx, ddy) <= tol


@jit
def cluster_tolerance(x, y, tol):
    """Greedy merge within ``tol``: in input order, each point within distance ``tol`` of an
    earlier kept point joins the earliest such point; otherwise it is kept.

    Uses a uniform grid of cell size ``tol``: only the 3 x 3 cells around a point can hold a
    kept point within ``tol``. Cells are hashed to a key (sorted, so a cell's points are found
    by binary search); two cells sharing a key only add candidates, each checked by distance.
    A cell is never smaller than 2**-52 of the data's extent (a cell larger than ``tol`` still
    finds every point within it), so a tiny ``tol`` cannot overflow the cell numbers into one
    cell. Within a key, candidates come in input order: the first kept one within ``tol`` is
    the earliest there, and rows from ``i`` on are never candidates.
    Returns ``leader[r]``, the input row that row r merges into (itself when kept)."""
    n = x.shape[0]
    cx, cy = tolerance_cells(x, y, tol)
    key = np.empty(n, np.int64)
    for i in range(n):
        key[i] = _cell_key(cx[i], cy[i])
    order = np.argsort(key, kind="mergesort")
    skey = key[order]
    leader = np.full(n, -1, np.int64)
    for i in range(n):
        best = -1
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                k = _cell_key(cx[i] + dx, cy[i] + dy)
                lo = np.searchsorted(skey, k, side="left")
                hi = np.searchsorted(skey, k, side="right")
                for s in range(lo, hi):
                    j = order[s]
                    if j >= i:
                        break
                    if leader[j] != j:
                        continue
                    if within_tol(x[j] - x[i], y[j] - y[i], tol):
                        if best < 0 or j < best:
                            best = j
                        break
        leader[i] = i if best < 0 else best
    return leader


@jit
def tolerance_cells(x, y, tol):
    """The grid cell (cx, cy) (n,) int64 of each point for :func:`cluster_tolerance`: cells of
    size ``tol``, or 2**-52 of the extent when that is larger."""
    n = x.shape[0]
    x0 = x.min()
    y0 = y.min()
    cell = tol
    span = max(x.max() - x0, y.max() - y0)
    if span > cell * 2.0**52:
        cell = span * 2.0**-52
    cx = np.empty(n, np.int64)
    cy = np.empty(n, np.int64)
    for i in range(n):
        cx[i] = np.int64(np.floor((x[i] - x0) / cell))
        cy[i] = np.int64(np.floor((y[i] - y0) / cell))
    return cx, cy


@jit
def merge_by_leader(x, y, z, leader, rule):
    """Merge the groups given by ``leader`` (from cluster_tolerance); the kept point's x, y.

    Returns (rep, point_of_input, zm) like merge_exact, reps in scan-line order."""
    n = x.shape[0]
    kept = np.zeros(n, np.bool_)
    nk = 0
    for r in range(n):
        if leader[r] == r:
            kept[r] = True
            nk += 1
    reps = np.empty(nk, np.int64)
    j = 0
    for r in range(n):
        if kept[r]:
            reps[j] = r
            j += 1
    xr = x[reps] + 0.0
    yr = y[reps] + 0.0
    o = scanline_order(xr, yr)
    rep = reps[o].astype(np.int32)
    slot = np.full(n, -1, np.int64)  # input row of a leader -> its distinct point id
    for m in range(nk):
        slot[rep[m]] = m
    gid = np.empty(n, np.int32)
    for r in range(n):
        gid[r] = slot[leader[r]]
    return rep, gid, merge_values(z, gid, nk, rule)


@jit
def merge_values(z, gid, nk, rule):
    """(nk,) the values ``z`` (one per input row) merged by ``rule`` over the groups ``gid``
    (the distinct point of each row: ``point_of_input``), as merge_exact and merge_by_leader
    merge z: each group's members in increasing input order (so "mean" sums in that order)."""
    n = z.shape[0]
    # members of each group in increasing input order, via counting sort by group id
    counts = np.zeros(nk + 1, np.int64)
    for r in range(n):
        counts[gid[r] + 1] += 1
    for m in range(nk):
        counts[m + 1] += counts[m]
    members = np.empty(n, np.int64)
    fill = counts[:nk].copy()
    for r in range(n):
        g = gid[r]
        members[fill[g]] = r
        fill[g] += 1
    zm = np.empty(nk, np.float64)
    for m in range(nk):
        zm[m] = _apply_z_rule(z, rule, members, counts[m], counts[m + 1])
    return zm


@jit
def gather_rows_inplace(a, rep, zm):
    """``a[:m] = a[rep]`` in place (m = len(rep), ``rep`` injective), column 2 then set to
    ``zm`` and columns 0, 1 normalised (+0.0, so -0.0 becomes +0.0): the scan-line ordered
    points made in the memory of the input rows, without a second (n, 3) array.

    The gather is completed to a permutation of all n rows (the rows not in ``rep`` after
    them, in any order) and applied cycle by cycle; rows m .. n - 1 are left holding the
    unused input rows."""
    n = a.shape[0]
    m = rep.shape[0]
    done = np.zeros(n, np.uint8)
    perm = np.empty(n, np.int32)
    for j in range(m):
        perm[j] = rep[j]
        done[rep[j]] = 1
    k = m
    for r in range(n):
        if done[r] == 0:
            perm[k] = r
            k += 1
    done[:] = 0
    for i in range(n):
        if done[i] or perm[i] == i:
            continue
        t0 = a[i, 0]
        t1 = a[i, 1]
        t2 = a[i, 2]
        j = i
        while True:
            done[j] = 1
            s = perm[j]
            if s == i:
                a[j, 0] = t0
                a[j, 1] = t1
                a[j, 2] = t2
                break
            a[j, 0] = a[s, 0]
            a[j, 1] = a[s, 1]
            a[j, 2] = a[s, 2]
            j = s
    for j in range(m):
        a[j, 0] += 0.0
        a[j, 1] += 0.0
        a[j, 2] = zm[j]
