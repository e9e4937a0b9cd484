r"""Edge flips on the triangle / neighbour tables, and the two flip loops.

The tables (all int32, -1 for "none"):

- ``tv`` (T, 3): the CCW vertices of each triangle. Side k of triangle t runs from
  ``tv[t, k]`` to ``tv[t, (k + 1) % 3]``: an edge is implicit, a side of each of its (one or two)
  triangles, traversed in opposite directions by the two.
- ``nb`` (T, 3): the triangle across side k of t, -1 on the convex hull.

Two optional per-vertex or per-side arrays ride along (an empty array: not kept):

- ``hl`` (n,): the hull triangle of each hull vertex v, the triangle whose side starting at v
  is the hull edge v -> next(v) (``sweep``, ``merge``, ``strips``). A flip can move a hull side
  from one of its two triangles to the other; :func:`flip` then updates ``hl``.
- ``mark`` (3T,) uint8: one byte per side, ``mark[3 t + k]``, equal on the two sides of an
  interior edge (the flip loops' "on the stack" / "tested and cocircular" flags, the ties'
  candidates). A flip moves the marks with the sides.

A flip keeps the two triangles' numbers; their contents change::

              C                               C
             / \                             /|\
            /   \                           / | \
           /  t1 \                         /  |  \
          A-------B        ==>            A t1|t2 B
           \  t2 /                         \  |  /
            \   /                           \ | /
             \ /                             \|/
              D                               D

    before: t1 = (A, B, C), side k1 = A -> B;  t2 = (B, A, D), side k2 = B -> A
    after:  t1 = (C, A, D) (sides CA, AD, DC);  t2 = (D, B, C) (sides DB, BC, CD)

so side AD moves from t2 to t1 and side BC from t1 to t2 (their outer triangles' neighbour
entries are updated). The flip test is the paper's S(A, B, C, D): flip iff S < 0 (D strictly
inside the circle through A, B, C), never when S == 0.

A stack entry is ``4 t + k``, a side. A later flip can move the edge of an entry away from that
side (it is then an outer side of the flipped quadrilateral); :func:`flip_loop` pushes a moved
edge again at its new side, and an entry whose side no longer carries the "on the stack" mark
is skipped.
"""

import numpy as np

from tinbuild._jit import jit, jit_inline
from tinbuild.kernels.predicates import flip_s_fast


@jit_inline
def nxt(k):
    """(k + 1) % 3 without a division."""
    return 0 if k == 2 else k + 1


@jit_inline
def prv(k):
    """(k + 2) % 3 without a division."""
    return 2 if k == 0 else k - 1


@jit_inline
def side_to(nb, t, u):
    """Position k (0, 1, 2) of the side of t across which lies triangle u (one of t's
    neighbours). Arithmetic, not branches: which side it is is random, so a branch on it is
    mispredicted about half the time."""
    return (nb[t, 1] == u) + 2 * (nb[t, 2] == u)


@jit_inline
def side_at(tv, t, v):
    """Position k (0, 1, 2) of the side of t that starts at vertex v (one of t's vertices;
    arithmetic, as :func:`side_to`)."""
    return (tv[t, 1] == v) + 2 * (tv[t, 2] == v)


@jit_inline
def set_mark(nb, mark, t, k, value):
    """``mark`` of side k of t and of its twin side (the same edge in the other triangle)."""
    mark[3 * t + k] = value
    u = nb[t, k]
    if u >= 0:
        mark[3 * u + side_to(nb, u, t)] = value


@jit_inline
def _repoint(nb, hl, tv, u, old, new, v):
    """Triangle u's neighbour entry ``old`` becomes ``new``; u < 0: the side (starting at v) is
    a hull side, now of ``new``."""
    if u >= 0:
        nb[u, side_to(nb, u, old)] = new
    elif hl.shape[0] > 0:
        hl[v] = new


@jit_inline
def flip_rows(arr, t1, k1, t2, k2, x1, x2):
    """The flip's permutation of a (T, 3) array of per-side values (``tv``, ``nb``, edge ids):
    t1's row becomes (CA, AD, x1) and t2's (DB, BC, x2), each outer side's value moving with
    it; x1, x2 are the new diagonal's (see the diagram)."""
    ca = arr[t1, prv(k1)]
    bc = arr[t1, nxt(k1)]
    ad = arr[t2, nxt(k2)]
    db = arr[t2, prv(k2)]
    arr[t1, 0] = ca
    arr[t1, 1] = ad
    arr[t1, 2] = x1
    arr[t2, 0] = db
    arr[t2, 1] = bc
    arr[t2, 2] = x2


@jit
def flip(tv, nb, hl, mark, t1, k1, t2, k2):
    """Flip the edge that is side k1 of t1 (A -> B) and side k2 of t2 (B -> A). See the
    diagram. ``hl``, ``mark``: updated when not empty."""
    if mark.shape[0] > 0:
        k1n = nxt(k1)
        k1p = prv(k1)
        k2n = nxt(k2)
        k2p = prv(k2)
        m_bc = mark[3 * t1 + k1n]
        m_ca = mark[3 * t1 + k1p]
        m_ad = mark[3 * t2 + k2n]
        m_db = mark[3 * t2 + k2p]
        mark[3 * t1] = m_ca
        mark[3 * t1 + 1] = m_ad
        mark[3 * t1 + 2] = 0
        mark[3 * t2] = m_db
        mark[3 * t2 + 1] = m_bc
        mark[3 * t2 + 2] = 0
    flip_tables(tv, nb, hl, t1, k1, t2, k2)


@jit
def flip_tables(tv, nb, hl, t1, k1, t2, k2):
    """:func:`flip` without the side marks (the insertions' flips keep none). Kept this small
    so that LLVM inlines it into ``legalize_around``: a call of a compiled kernel passes each
    array as seven or nine words on the stack, and inlined at numba's level (``jit_inline``)
    its arrays are reference-counted at each flip (docs/benchmarks.md, "Engine layout")."""
    a = tv[t1, k1]
    b = tv[t1, nxt(k1)]
    c = tv[t1, prv(k1)]
    d = tv[t2, prv(k2)]
    n_bc = nb[t1, nxt(k1)]
    n_ad = nb[t2, nxt(k2)]
    flip_rows(tv, t1, k1, t2, k2, d, c)
    flip_rows(nb, t1, k1, t2, k2, t2, t1)
    _repoint(nb, hl, tv, n_ad, t2, t1, a)
    _repoint(nb, hl, tv, n_bc, t1, t2, b)


@jit
def grown(stack, need):
    """``stack`` itself if it holds ``need`` entries, else a copy twice as large (or more)."""
    if need <= stack.shape[0]:
        return stack
    bigger = np.empty(max(2 * stack.shape[0], need), stack.dtype)
    for i in range(stack.shape[0]):
        bigger[i] = stack[i]
    return bigger


@jit
def legalize_around(xy, tv, nb, hl, p, stack, sp, counters):
    """Legalise after inserting point p.

    ``stack[:sp]`` holds ``4 * t + k`` for triangles t that contain p, k being the side of t
    opposite p. Only edges opposite p need re-testing: after a flip the two outer sides of the
    other triangle become opposite p and are pushed; the edges through p are legal. Each entry
    names the one side opposite p of a triangle around p, so no flip can invalidate an entry
    still on the stack. ``counters`` is int64 [flip tests, flips]. Returns the stack (grown
    when it had to be).

    The flip is :func:`flip_tables` written out here, with no helper that takes an array: a
    call of the compiled flip passes its arrays as about 30 words on the stack (LLVM does not
    inline it), and a helper inlined at numba's level (``jit_inline``) has its arrays
    reference-counted each time (docs/benchmarks.md, "Engine layout")."""
    while sp > 0:
        sp -= 1
        e = stack[sp]
        t1 = np.int32(e >> 2)
        k1 = np.int64(e & 3)
        t2 = nb[t1, k1]
        if t2 < 0:
            continue  # a hull edge
        k2 = np.int64(nb[t2, 1] == t1) + 2 * np.int64(nb[t2, 2] == t1)  # side_to
        k1n = nxt(k1)
        k2p = prv(k2)
        a = tv[t1, k1]
        b = tv[t1, k1n]
        d = tv[t2, k2p]
        counters[0] += 1
        if (
            flip_s_fast(
                xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[p, 0], xy[p, 1], xy[d, 0], xy[d, 1]
            )
            < 0.0
        ):
            # flip: t1 = (A, B, p) becomes (p, A, D), t2 = (B, A, D) becomes (D, B, p); p is
            # t1's third vertex (side k1 is opposite p)
            k1p = prv(k1)
            k2n = nxt(k2)
            n_ca = nb[t1, k1p]
            n_bc = nb[t1, k1n]
            n_ad = nb[t2, k2n]
            n_db = nb[t2, k2p]
            c = tv[t1, k1p]
            tv[t1, 0] = c
            tv[t1, 1] = a
            tv[t1, 2] = d
            tv[t2, 0] = d
            tv[t2, 1] = b
            tv[t2, 2] = c
            nb[t1, 0] = n_ca
            nb[t1, 1] = n_ad
            nb[t1, 2] = t2
            nb[t2, 0] = n_db
            nb[t2, 1] = n_bc
            nb[t2, 2] = t1
            if n_ad >= 0:  # its side across AD now faces t1
                nb[n_ad, np.int64(nb[n_ad, 1] == t2) + 2 * np.int64(nb[n_ad, 2] == t2)] = t1
            elif hl.shape[0] > 0:
                hl[a] = t1  # the hull side A -> D is now t1's
            if n_bc >= 0:
                nb[n_bc, np.int64(nb[n_bc, 1] == t1) + 2 * np.int64(nb[n_bc, 2] == t1)] = t2
            elif hl.shape[0] > 0:
                hl[b] = t2
            counters[1] += 1
            # now t1 = (p, a, d): side 1 (a -> d) is opposite p; t2 = (d, b, p): side 0 (d -> b)
            if sp + 2 > stack.shape[0]:  # no call (and no refcount) when it fits
                stack = grown(stack, sp + 2)
            stack[sp] = 4 * t1 + 1
            stack[sp + 1] = 4 * t2
            sp += 2
    return stack


@jit
def flip_loop(xy, tv, nb, hl, mark, stack, sp, counters, limit):
    """The course's flip loop (section VIII) on a marked stack ``stack[:sp]`` of sides.

    ``mark`` (per side, see the module) is 1 while the edge is on the stack, else 0 or 2. Pop
    a side; skip it unless marked 1 (its edge moved, and was pushed again where it went); if
    illegal, flip it and push those internal outer sides of its quadrilateral that are not on
    the stack, and the two that moved (hull edges are never pushed). A popped edge is marked 2
    when its test found its four points exactly cocircular (S == 0), else 0: an edge whose
    quadrilateral a flip changes is pushed and tested again, so on return the 2s are exactly
    the tested edges that are ties now (kernels/ties.py). With exact predicates the loop
    terminates; ``limit`` flips guard against a broken table (status 1 if reached).
    ``counters`` is int64 [flip tests, flips, ...]."""
    while sp > 0:
        sp -= 1
        t1 = np.int32(stack[sp] >> 2)
        k1 = stack[sp] & 3
        if mark[3 * t1 + k1] != 1:
            continue  # the edge moved (pushed again at its new side) or was tested already
        t2 = nb[t1, k1]
        if t2 < 0:
            mark[3 * t1 + k1] = 0
            continue  # (never pushed: hull sides are not marked 1)
        k2 = side_to(nb, t2, t1)
        a = tv[t1, k1]
        b = tv[t1, nxt(k1)]
        c = tv[t1, prv(k1)]
        d = tv[t2, prv(k2)]
        counters[0] += 1
        s = flip_s_fast(
            xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[c, 0], xy[c, 1], xy[d, 0], xy[d, 1]
        )
        v = 2 if s == 0.0 else 0  # (flipped: the new diagonal is strictly legal)
        mark[3 * t1 + k1] = v
        mark[3 * t2 + k2] = v
        if s < 0.0:
            flip(tv, nb, hl, mark, t1, k1, t2, k2)
            counters[1] += 1
            if counters[1] > limit:
                return 1
            k1p = prv(k1)
            k2p = prv(k2)
            # t1 = (c, a, d): sides CA (was side k1p), AD (from t2); t2 = (d, b, c): sides DB
            # (was side k2p), BC (from t1)
            if sp + 4 > stack.shape[0]:  # no call (and no refcount) when it fits
                stack = grown(stack, sp + 4)
            for q in range(4):
                t = t1 if q < 2 else t2
                k = q & 1
                moved = k == 1 or (k1p if q == 0 else k2p) != 0
                if nb[t, k] >= 0 and (moved or mark[3 * t + k] != 1):
                    set_mark(nb, mark, t, k, 1)
                    stack[sp] = 4 * t + k
                    sp += 1
    return 0


@jit
def flip_all(xy, tv, nb, counters):
    """The flip loop over the whole triangulation (the paper's order: after the sweep).

    Every internal edge is pushed (from the lower-numbered of its two triangles) and
    marked."""
    nt = tv.shape[0]
    mark = np.zeros(3 * nt, np.uint8)
    stack = np.empty(3 * nt // 2 + 4, np.int32)
    sp = np.int64(0)  # not Literal[int](0): one compiled signature per callee
    for t in range(nt):
        for k in range(3):
            u = nb[t, k]
            if u > t:
                mark[3 * t + k] = 1
                mark[3 * u + side_to(nb, u, t)] = 1
                stack[sp] = 4 * t + k
                sp += 1
    none = np.empty(0, np.int32)
    limit = np.int64(nt) * np.int64(nt) + 16
    return flip_loop(xy, tv, nb, none, mark, stack, sp, counters, limit)
