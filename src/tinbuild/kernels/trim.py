"""Numba kernels of the boundary control (see :mod:`tinbuild.trim`): the ``--concavity`` peel
from the outside and the ``--max-edge`` rule (every triangle with a long side)."""

import numpy as np

from tinbuild._jit import jit, jit_inline


@jit_inline
def _side_longer(x, y, triangles, t, k, limit):
    """Whether side k of triangle t (``triangles[t, k] -> triangles[t, (k + 1) % 3]``) is longer
    than ``limit`` in 2D: ``sqrt(dx*dx + dy*dy) > limit``, the one length of :mod:`tinbuild.trim`
    (and of the ``max_edge`` attribute)."""
    a = triangles[t, k]
    b = triangles[t, (k + 1) % 3]
    dx = x[b] - x[a]
    dy = y[b] - y[a]
    return np.sqrt(dx * dx + dy * dy) > limit


@jit
def peel_long_boundary_edges(x, y, triangles, neighbors, max_edge, keep):
    """Peel from the outside inwards every triangle reachable across sides longer than max_edge.

    Inputs: ``x``, ``y`` (n,) float64 vertex coordinates; ``triangles`` (T, 3) int32 CCW vertex
    ids; ``neighbors`` (T, 3) int32, the triangle across side k (``triangles[t, k] ->
    triangles[t, (k + 1) % 3]``) or -1 on the hull; ``max_edge`` float64 > 0 (the
    ``--concavity`` length); ``keep`` (T,) bool, cleared in place for every peeled
    triangle; a triangle False on entry is left alone and is a wall: the peel neither
    starts from its sides nor crosses it (the water of ``--flatten``; the caller sets it
    back). The caller has checked that every id is in range.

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
            if neighbors[t, k] < 0 and keep[t] and _side_longer(x, y, triangles, t, k, limit):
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
            # The side t-u is now on the boundary of what is kept: u goes if it is long.
            if _side_longer(x, y, triangles, t, k, limit):
                keep[u] = False
                stack[top] = u
                top += 1
                removed += 1
    return removed


@jit
def drop_long_edges(x, y, triangles, max_edge, keep):
    """Clear ``keep[t]`` for every triangle with a side longer than ``max_edge`` in 2D.

    Inputs as for :func:`peel_long_boundary_edges` (no neighbours needed: the rule is local);
    longer means strictly greater, with the length of :func:`_side_longer`.

    Returns the number of triangles cleared (among those ``keep`` held on entry).
    """
    limit = max_edge * 1.0
    removed = 0
    for t in range(triangles.shape[0]):
        if keep[t]:
            for k in range(3):
                if _side_longer(x, y, triangles, t, k, limit):
                    keep[t] = False
                    removed += 1
                    break
    return removed
