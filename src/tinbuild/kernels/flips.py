r"""Edge flips on the directed-edge / triangle tables, and the two flip loops.

The tables (all int32, -1 for "none"):

- ``ed`` (E, 4): start point, end point, left triangle, right triangle of each directed edge
  (one row per edge, so a flip touches one cache line per edge). In its left triangle an edge
  is traversed start -> end, in its right triangle end -> start.
- ``te`` (T, 3): the three edge ids of each triangle, counter-clockwise.
- ``tv`` (T, 3): the matching vertices: side k of triangle t runs from ``tv[t, k]`` to
  ``tv[t, (k + 1) % 3]`` and is edge ``te[t, k]``.

A flip keeps the edge's number; only its end points and its two triangles' contents change::

              C                               C
             / \                             /|\
       e_CA /   \ e_BC                 e_CA / | \ e_BC
           /  t1 \                         /  |  \
          A-------B        ==>            A t1|t2 B
           \  e  /                         \  |e /
       e_AD \ t2/ e_DB                 e_AD \ | / e_DB
             \ /                             \|/
              D                               D

    before: t1 = (A, B, C) with sides e (A->B), e_BC, e_CA;  t2 = (B, A, D): e (B->A), e_AD, e_DB
    after:  t1 = (C, A, D) with sides e_CA, e_AD, e (D->C);  t2 = (D, B, C): e_DB, e_BC, e (C->D)

so e becomes D -> C with t1 on its left and t2 on its right; e_AD moves from t2 to t1 and e_BC
from t1 to t2. The flip test is the paper's S(A, B, C, D): flip iff S < 0 (D strictly inside the
circle through A, B, C), never when S == 0.
"""

import numpy as np

from tinbuild._jit import jit, jit_inline
from tinbuild.kernels.predicates import flip_s_fast


@jit_inline
def side_of(te, t, e):
    """Position k (0, 1, 2) of edge e in triangle t."""
    if te[t, 0] == e:
        return 0
    if te[t, 1] == e:
        return 1
    return 2


@jit_inline
def nxt(k):
    """(k + 1) % 3 without a division."""
    return 0 if k == 2 else k + 1


@jit_inline
def prv(k):
    """(k + 2) % 3 without a division."""
    return 2 if k == 0 else k - 1


@jit_inline
def _replace_triangle(ed, e, old, new):
    if ed[e, 2] == old:
        ed[e, 2] = new
    else:
        ed[e, 3] = new


@jit
def flip(ed, te, tv, e, t1, k1, t2, k2):
    """Flip edge e, which is side k1 of t1 (A -> B) and side k2 of t2 (B -> A). See the diagram."""
    k1n = nxt(k1)
    k1p = prv(k1)
    k2n = nxt(k2)
    k2p = prv(k2)
    a = tv[t1, k1]
    b = tv[t1, k1n]
    c = tv[t1, k1p]
    d = tv[t2, k2p]
    e_bc = te[t1, k1n]
    e_ca = te[t1, k1p]
    e_ad = te[t2, k2n]
    e_db = te[t2, k2p]
    tv[t1, 0] = c
    tv[t1, 1] = a
    tv[t1, 2] = d
    te[t1, 0] = e_ca
    te[t1, 1] = e_ad
    te[t1, 2] = e
    tv[t2, 0] = d
    tv[t2, 1] = b
    tv[t2, 2] = c
    te[t2, 0] = e_db
    te[t2, 1] = e_bc
    te[t2, 2] = e
    ed[e, 0] = d
    ed[e, 1] = c
    ed[e, 2] = t1
    ed[e, 3] = t2
    _replace_triangle(ed, e_ad, t2, t1)
    _replace_triangle(ed, e_bc, t1, t2)


@jit_inline
def quad(ed, te, tv, e):
    """The quadrilateral of interior edge e: ``(t1, k1, t2, k2, a, b, c, d)``, e being side k1
    (A -> B) of t1 = (A, B, C) and side k2 of t2, whose third vertex is D (see the diagram)."""
    t1 = ed[e, 2]
    t2 = ed[e, 3]
    k1 = side_of(te, t1, e)
    k2 = side_of(te, t2, e)
    return t1, k1, t2, k2, tv[t1, k1], tv[t1, nxt(k1)], tv[t1, prv(k1)], tv[t2, prv(k2)]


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
def legalize_around(xy, ed, te, tv, p, stack, sp, counters):
    """Legalise after inserting point p.

    ``stack[:sp]`` holds ``4 * t + k`` for triangles t that contain p, k being the side of t
    opposite p. Only edges opposite p need re-testing: after a flip the two outer sides of the
    other triangle become opposite p and are pushed; the edges through p are legal. Each entry
    names the one side opposite p of a triangle around p, so no flip can invalidate an entry
    still on the stack. ``counters`` is int64 [flip tests, flips]. Returns the stack (grown
    when it had to be)."""
    while sp > 0:
        sp -= 1
        t1 = np.int32(stack[sp] >> 2)  # int32 like every other caller of flip(): one compile
        k1 = stack[sp] & 3
        e = te[t1, k1]
        t2 = ed[e, 3] if ed[e, 2] == t1 else ed[e, 2]
        if t2 < 0:
            continue  # a hull edge
        k2 = side_of(te, t2, e)
        a = tv[t1, k1]
        b = tv[t1, nxt(k1)]
        d = tv[t2, prv(k2)]
        counters[0] += 1
        if (
            flip_s_fast(
                xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[p, 0], xy[p, 1], xy[d, 0], xy[d, 1]
            )
            < 0.0
        ):
            flip(ed, te, tv, e, t1, k1, t2, k2)
            counters[1] += 1
            # now t1 = (p, a, d): side 1 (a -> d) is opposite p; t2 = (d, b, p): side 0 (d -> b)
            if sp + 2 > stack.shape[0]:  # no call (and no refcount) when it fits
                stack = grown(stack, sp + 2)
            stack[sp] = 4 * t1 + 1
            stack[sp + 1] = 4 * t2
            sp += 2
    return stack


@jit
def flip_loop(xy, ed, te, tv, mark, stack, sp, counters, limit):
    """The course's flip loop (section VIII) on a marked stack ``stack[:sp]``.

    ``mark[e]`` is 1 while e is on the stack (or for an edge never to push), else 0 or 2. Pop
    an edge; if illegal, flip it and push those internal edges of its quadrilateral that are
    not on the stack (hull edges are never pushed). A popped edge is marked 2 when its test
    found its four points exactly cocircular (S == 0), else 0: an edge whose quadrilateral a
    flip changes is pushed and tested again, so on return the 2s are exactly the tested edges
    that are ties now (kernels/ties.py). With exact predicates the loop terminates; ``limit``
    flips guard against a broken table (status 1 if reached). ``counters`` is int64 [flip
    tests, flips, ...]."""
    while sp > 0:
        sp -= 1
        e = stack[sp]
        t1 = ed[e, 2]
        t2 = ed[e, 3]
        k1 = side_of(te, t1, e)
        k2 = side_of(te, t2, e)
        a = tv[t1, k1]
        b = tv[t1, nxt(k1)]
        c = tv[t1, prv(k1)]
        d = tv[t2, prv(k2)]
        counters[0] += 1
        s = flip_s_fast(
            xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[c, 0], xy[c, 1], xy[d, 0], xy[d, 1]
        )
        mark[e] = 2 if s == 0.0 else 0  # (flipped: the new diagonal is strictly legal)
        if s < 0.0:
            flip(ed, te, tv, e, t1, k1, t2, k2)
            counters[1] += 1
            if counters[1] > limit:
                return 1
            # t1 = (c, a, d) sides e_ca, e_ad; t2 = (d, b, c) sides e_db, e_bc
            if sp + 4 > stack.shape[0]:  # no call (and no refcount) when it fits
                stack = grown(stack, sp + 4)
            for q in (te[t1, 0], te[t1, 1], te[t2, 0], te[t2, 1]):
                if mark[q] != 1 and ed[q, 2] >= 0 and ed[q, 3] >= 0:
                    mark[q] = 1
                    stack[sp] = q
                    sp += 1
    return 0


@jit
def flip_all(xy, ed, te, tv, counters):
    """The flip loop over the whole triangulation (the paper's order: after the sweep).

    Every internal edge is pushed and marked; hull edges are marked and never pushed."""
    ne = ed.shape[0]
    mark = np.ones(ne, np.uint8)
    stack = np.empty(ne, np.int32)
    sp = np.int64(0)  # not Literal[int](0): one compiled signature per callee
    for e in range(ne):
        if ed[e, 2] >= 0 and ed[e, 3] >= 0:
            stack[sp] = e
            sp += 1
    return flip_loop(xy, ed, te, tv, mark, stack, sp, counters, np.int64(ne) * np.int64(ne) + 16)
