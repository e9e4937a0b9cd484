"""The edge tables, derived from the triangles and their neighbours (and back).

The engine builds and keeps only ``tv`` (T, 3), the CCW vertices of each triangle, and ``nb``
(T, 3), the triangle across each side (kernels/flips.py): 48 bytes a point. Consumers that
want edges as rows (breaklines, verify, point location, contours, the edges layer, LandXML)
get them from :func:`edge_tables`, in a fixed order: triangle by triangle, side by side, an
edge numbered where it is first met (its lower-numbered triangle, or its only one on the
hull), running as that triangle's side runs.
"""

import numpy as np

from tinbuild._jit import jit
from tinbuild.kernels.flips import nxt, side_to


@jit
def edge_tables(tv, nb):
    """(ed (E, 4), te (T, 3)) int32 of the triangles ``tv`` and neighbours ``nb``: ``ed`` the
    directed edges (start, end, left triangle, right triangle; -1 on the hull), ``te`` the
    edge id of each side. Status-free: ``nb`` must be consistent (the engine's is)."""
    nt = tv.shape[0]
    hull = 0
    for t in range(nt):
        for k in range(3):
            if nb[t, k] < 0:
                hull += 1
    ne = (3 * nt + hull) // 2
    ed = np.empty((ne, 4), np.int32)
    te = np.full((nt, 3), -1, np.int32)
    e = 0
    for t in range(nt):
        for k in range(3):
            u = nb[t, k]
            if u >= 0 and u < t:
                continue  # numbered from u
            if e >= ne:
                return ed, te  # (an inconsistent nb: verify says which check fails)
            ed[e, 0] = tv[t, k]
            ed[e, 1] = tv[t, nxt(k)]
            ed[e, 2] = t
            ed[e, 3] = u
            te[t, k] = e
            if u >= 0:
                te[u, side_to(nb, u, t)] = e
            e += 1
    return ed, te


@jit
def neighbors_of(ed, te):
    """``nb`` (T, 3) int32 from the edge tables: the other triangle of each side's edge."""
    nt = te.shape[0]
    nb = np.empty((nt, 3), np.int32)
    for t in range(nt):
        for k in range(3):
            e = te[t, k]
            nb[t, k] = ed[e, 3] if ed[e, 2] == t else ed[e, 2]
    return nb


@jit
def hull_edge_ids_of(nb, sides):
    """The edge id :func:`edge_tables` gives each hull side ``sides`` (H, 2: triangle, side),
    without building the tables: one scan counting the edges numbered before each."""
    h = sides.shape[0]
    key = np.empty(h, np.int64)
    for i in range(h):
        key[i] = 3 * sides[i, 0] + sides[i, 1]
    order = np.argsort(key)
    out = np.empty(h, np.int32)
    e = 0
    q = 0
    for t in range(nb.shape[0]):
        for k in range(3):
            u = nb[t, k]
            if u >= 0 and u < t:
                continue
            while q < h and key[order[q]] == 3 * t + k:
                out[order[q]] = e
                q += 1
            e += 1
    return out


@jit
def bad_neighbors(tv, nb):
    """The first triangle whose neighbour entries disagree with the neighbours' (not mutual,
    or not the same edge reversed, or out of range), else -1."""
    nt = tv.shape[0]
    for t in range(nt):
        for k in range(3):
            u = nb[t, k]
            if u < 0:
                continue
            if u >= nt:
                return t
            j = side_to(nb, u, t)
            if nb[u, j] != t:
                return t
            if tv[u, j] != tv[t, nxt(k)] or tv[u, nxt(j)] != tv[t, k]:
                return t
    return -1
