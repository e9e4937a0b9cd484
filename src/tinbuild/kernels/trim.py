"""Numba kernel of the ``--max-edge`` boundary peeling (see :mod:`tinbuild.trim`)."""

import numpy as np

from tinbuild._jit import jit


@jit
def peel_long_boundary_edges(x, y, triangles, neighbors, max_edge, keep):
    """Peel from the outside inwards every triangle reachable across sides longer than max_edge.

    Inputs: ``x``, ``y`` (n,) float64 vertex coordinates; ``triangles`` (T, 3) int32 CCW vertex
    ids; ``neighbors`` (T, 3) int32, the triangle across side k (``triangles[t, k] ->
    triangles[t, (k + 1) % 3]``) or -1 on the hull; ``max_edge`` float64 > 0; ``keep`` (T,)
    bool, all True on entry, cleared in place for every peeled triangle. The caller has checked
    that every id is in range.

    A triangle is peeled when one of its sides lies on the current boundary (a hull side, or a
    side shared with a peeled triangle) and is longer than ``max_edge`` in 2D. A triangle is
    marked when it is pushed, so each one enters the stack at most once: O(T) time and memory.

    Returns the number of peeled triangles.
    """
    n_tri = triangles.shape[0]
    limit = max_edge * 1.0
    stack = np.empty(n_tri, dtype=np.int64)
    top = 0
    for t in range(n_tri):
        for k in range(3):
            if neighbors[t, k] < 0 and keep[t]:
                a = triangles[t, k]
                b = triangles[t, (k + 1) % 3]
                dx = x[b] - x[a]
                dy = y[b] - y[a]
                if np.sqrt(dx * dx + dy * dy) > limit:
                    keep[t] = False
                    stack[top] = t
                    top += 1
    removed = top
    while top > 0:
        top -= 1
        t = stack[top]
        for k in range(3):
            u = neighbors[t, k]
            if u < 0 or not keep[u]:
                continue
            a = triangles[t, k]
            b = triangles[t, (k + 1) % 3]
            dx = x[b] - x[a]
            dy = y[b] - y[a]
            # The side t-u is now on the boundary of what is kept: u goes if it is long.
            if np.sqrt(dx * dx + dy * dy) > limit:
                keep[u] = False
                stack[top] = u
                top += 1
                removed += 1
    return removed
