r"""Breaklines: segments inserted into a Delaunay triangulation, giving the constrained
Delaunay triangulation (CDT).

Each segment a -> b is inserted by a walk and edge flips (S. W. Sloan, "A fast algorithm for
generating constrained Delaunay triangulations", Computers & Structures 47 (1993) 441-450):

1. Around a, find the edge that runs along a -> b, or the triangle whose wedge at a holds the
   direction to b (exact orientation tests).
2. Walk from that triangle towards b, collecting the edges the segment crosses. The walk stops
   early at a point lying exactly on the segment (orient2d == 0): the segment is split there
   and the rest, x -> b, is inserted afterwards.
3. While edges still cross a -> b, flip one whose quadrilateral is strictly convex (one always
   is; Sloan's lemma); a flipped edge that still crosses goes back in the queue.
4. Mark the edge a -> b constrained, then restore the empty-circle property with the course's
   flip loop, which never flips a constrained edge (Lawson's flips converge to the CDT).

Cases the issue names, each counted:

- an edge already constrained along the segment (overlapping or repeated segments): kept once,
  ``hard`` wins over ``soft``;
- a segment through an existing point: split there;
- a segment crossing an already inserted constrained edge u -> w: the intersection point p is
  computed (see :func:`intersection`), inserted as a new vertex (in a triangle, on an edge, or
  onto an existing vertex when it rounds onto one), and both segments are re-inserted in two
  pieces through p. p is off the exact lines by rounding, so the pieces are re-walked, never
  assumed to be edges.

Lines through (almost) one point, as a star of lines through a centre whose ends were rounded,
must meet at one vertex, not at a cluster of crossing points a few ulps apart, each off the
lines through the others (which cross again: the points multiplied without end). Two rules:

- an end of either segment that lies within rounding of both (8 ulps of the segment's
  coordinates plus 2**-48 of its length, :func:`_on_both_segments`) is their crossing: once a
  crossing vertex exists, every further line through it goes through it, wherever the exact
  crossing of the two segments lies (nearly parallel lines cross far from where they meet
  within rounding);
- a crossing at an angle below 30 degrees (its point uncertain along the lines by twice the
  rounding or more) is put off until every other piece is in, and then tried again: by then a
  wider crossing may have placed the vertex it goes through (:func:`_shallow`).

The tables grow as vertices are added (capacity doubled when full); the function returns the
(possibly new) arrays. It never raises: the status says what went wrong.
"""

import math

import numpy as np

from tinbuild._jit import jit, jit_inline
from tinbuild.kernels.flips import flip_rows, grown, nxt, prv
from tinbuild.kernels.locate import _AT_VERTEX, _FAILED, _IN, _ON_EDGE, _OUTSIDE, _other, locate
from tinbuild.kernels.predicates import flip_s, orient2d, orient2d_value

OK = 0
LOOP_LIMIT = 1  # far more steps than any valid input needs: a broken table or a runaway cascade
OUTSIDE = 2  # an intersection point rounded outside the convex hull
BROKEN = 3  # a table inconsistency met during a walk

NONE = 0
HARD = 1
SOFT = 2

# counters (int64): 0 flip tests, 1 flips (legalisation), 2 splits at existing points,
# 3 overlaps (an edge constrained twice), 4 crossing points inserted, 5 crossing points that
# rounded onto an existing vertex, 6 crossed edges removed (Sloan flips), 7 turns of Sloan's
# queue (flipped or not)
N_COUNTERS = 8


# --- flips on the edge tables (the engine's own work on triangles and neighbours, see
# kernels/flips.py; the breaklines are inserted on the edge tables derived from those) ---------


@jit_inline
def side_of(te, t, e):
    """Position k (0, 1, 2) of edge e in triangle t."""
    if te[t, 0] == e:
        return 0
    if te[t, 1] == e:
        return 1
    return 2


@jit_inline
def _replace_triangle(ed, e, old, new):
    if ed[e, 2] == old:
        ed[e, 2] = new
    else:
        ed[e, 3] = new


@jit
def flip(ed, te, tv, e, t1, k1, t2, k2):
    """Flip edge e, which is side k1 of t1 (A -> B) and side k2 of t2 (B -> A): t1 = (A, B, C)
    and t2 = (B, A, D) become (C, A, D) and (D, B, C), e becomes D -> C with t1 on its left
    (the picture of kernels/flips.py, the edge keeping its number)."""
    c = tv[t1, prv(k1)]
    d = tv[t2, prv(k2)]
    e_bc = te[t1, nxt(k1)]
    e_ad = te[t2, nxt(k2)]
    flip_rows(tv, t1, k1, t2, k2, d, c)
    flip_rows(te, t1, k1, t2, k2, e, e)
    ed[e, 0] = d
    ed[e, 1] = c
    ed[e, 2] = t1
    ed[e, 3] = t2
    _replace_triangle(ed, e_ad, t2, t1)
    _replace_triangle(ed, e_bc, t1, t2)


@jit_inline
def _merge_kind(a, b):
    """The constraint kept when two segments share an edge: hard wins over soft."""
    if a == HARD or b == HARD:
        return np.uint8(HARD)
    if a == SOFT or b == SOFT:
        return np.uint8(SOFT)
    return np.uint8(NONE)


@jit_inline
def _flip_tracked(ed, te, tv, vedge, e, t1, k1, t2, k2):
    """flip() and keep ``vedge`` (one edge per vertex) valid: A and B lose edge e."""
    a = tv[t1, k1]
    b = tv[t1, nxt(k1)]
    flip(ed, te, tv, e, t1, k1, t2, k2)
    # after the flip t1 = (C, A, D) with sides e_CA, e_AD, e; t2 = (D, B, C): e_DB, e_BC, e
    vedge[a] = te[t1, 0]
    vedge[b] = te[t2, 1]


@jit
def legalize_constrained(xy, ed, te, tv, cons, vedge, mark, stack, sp, counters):
    """The course's flip loop on ``stack[:sp]`` (marked edges), never flipping a constrained
    or hull edge. Returns 0 when done, or the entries left (``stack[:returned]``, nothing
    popped) when the stack may not hold what the next flip pushes: the caller grows it and
    calls again. It never reallocates an array itself: an array reassigned in a loop is
    reference-counted at every call that passes it (docs/benchmarks.md, "Crossing
    breaklines")."""
    while sp > 0:
        if sp + 3 > stack.shape[0]:
            return sp
        sp -= 1
        e = stack[sp]
        mark[e] = 0
        if cons[e] != NONE:
            continue
        t1 = ed[e, 2]
        t2 = ed[e, 3]
        if t1 < 0 or t2 < 0:
            continue
        k1 = side_of(te, t1, e)
        k2 = side_of(te, t2, e)
        a = tv[t1, k1]
        b = tv[t1, nxt(k1)]
        c = tv[t1, prv(k1)]
        d = tv[t2, prv(k2)]
        counters[0] += 1
        if (
            flip_s(xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[c, 0], xy[c, 1], xy[d, 0], xy[d, 1])
            < 0.0
        ):
            _flip_tracked(ed, te, tv, vedge, e, t1, k1, t2, k2)
            counters[1] += 1
            for q in (te[t1, 0], te[t1, 1], te[t2, 0], te[t2, 1]):
                if mark[q] == 0 and cons[q] == NONE and ed[q, 2] >= 0 and ed[q, 3] >= 0:
                    mark[q] = 1
                    stack[sp] = q
                    sp += 1
    return 0


@jit_inline
def _push_edge(ed, cons, mark, stack, sp, q):
    if mark[q] == 0 and cons[q] == NONE and ed[q, 2] >= 0 and ed[q, 3] >= 0:
        mark[q] = 1
        stack[sp] = q
        sp += 1
    return sp


@jit
def intersection(xy, z, a, b, ka, u, w, ku):
    """The crossing point of segments a-b and u-w (which cross properly), and its z
    (:func:`crossing_of`)."""
    px, py, pz, _t, _s = crossing_of(xy, z, a, b, ka, u, w, ku)
    return px, py, pz


@jit
def crossing_of(xy, z, a, b, ka, u, w, ku):
    """The crossing point of segments a-b and u-w (which cross properly), its z, and where it
    lies along each: ``(px, py, pz, t, s)``, p = a + t (b - a) = u + s (w - u).

    With D1 = orient(u, w, a), D2 = orient(u, w, b) computed to about an ulp
    (:func:`~tinbuild.kernels.predicates.orient2d_value`: exact products of the rounded
    differences and the first-order terms of their rounding), t = D1 / (D1 - D2) has no
    cancellation (D1 and D2 have opposite signs) and is accurate to a few ulps; likewise s on
    u-w. The point is a + t (b - a) on the SHORTER of the two segments (a-b when they are as
    long), so its error is a few ulps of the shorter length (and of the coordinates'
    magnitude). z is interpolated along each line at t and s: a hard line's z wins over a soft
    one's; two lines of the same kind give the mean."""
    ax = xy[a, 0]
    ay = xy[a, 1]
    bx = xy[b, 0]
    by = xy[b, 1]
    ux = xy[u, 0]
    uy = xy[u, 1]
    wx = xy[w, 0]
    wy = xy[w, 1]
    d1 = orient2d_value(ux, uy, wx, wy, ax, ay)
    d2 = orient2d_value(ux, uy, wx, wy, bx, by)
    t = d1 / (d1 - d2)
    e1 = orient2d_value(ax, ay, bx, by, ux, uy)
    e2 = orient2d_value(ax, ay, bx, by, wx, wy)
    s = e1 / (e1 - e2)
    t = min(max(t, 0.0), 1.0)
    s = min(max(s, 0.0), 1.0)
    lab = (bx - ax) * (bx - ax) + (by - ay) * (by - ay)
    luw = (wx - ux) * (wx - ux) + (wy - uy) * (wy - uy)
    if lab <= luw:
        px = ax + t * (bx - ax)
        py = ay + t * (by - ay)
    else:
        px = ux + s * (wx - ux)
        py = uy + s * (wy - uy)
    z_ab = z[a] + t * (z[b] - z[a])
    z_uw = z[u] + s * (z[w] - z[u])
    if ka == HARD and ku != HARD:
        pz = z_ab
    elif ku == HARD and ka != HARD:
        pz = z_uw
    else:
        pz = 0.5 * (z_ab + z_uw)
    return px, py, pz, t, s


@jit
def _grow_rows(a, rows):
    if rows <= a.shape[0]:
        return a
    out = np.empty((max(rows, a.shape[0] + a.shape[0] // 2 + 1024), a.shape[1]), a.dtype)
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            out[i, j] = a[i, j]
    return out


@jit
def _grow_flat(a, rows, fill):
    if rows <= a.shape[0]:
        return a
    out = np.full(max(rows, a.shape[0] + a.shape[0] // 2 + 1024), fill, a.dtype)
    for i in range(a.shape[0]):
        out[i] = a[i]
    return out


@jit_inline
def _set_triangle(tv, te, t, a, b, c, ea, eb, ec):
    """Triangle t = (a, b, c) CCW with sides ea (a -> b), eb (b -> c), ec (c -> a)."""
    tv[t, 0] = a
    tv[t, 1] = b
    tv[t, 2] = c
    te[t, 0] = ea
    te[t, 1] = eb
    te[t, 2] = ec


@jit_inline
def _set_edge(ed, e, start, end, left, right):
    ed[e, 0] = start
    ed[e, 1] = end
    ed[e, 2] = left
    ed[e, 3] = right


@jit
def _snap_vertex(xy, tv, t, a, b, u, w, px, py):
    """An existing vertex within rounding of the crossing point p, or -1.

    p is the exact crossing rounded: off both lines by a few ulps of the coordinates plus a few
    ulps of the shorter segment's length. A vertex closer than that bound (8 ulps of the
    coordinates + 2**-48 of the shorter length) is taken for p, so that lines crossing (almost)
    at one place do not spawn a cluster of new points a few ulps apart, each crossing the
    pieces made at the one before (a cascade that need not end). Candidates: the corners of
    the triangle p falls in and the four ends."""
    m = max(abs(px), abs(py))
    ulp = math.ldexp(1.0, math.frexp(m)[1] - 53) if m > 0.0 else 0.0
    lab = math.hypot(xy[b, 0] - xy[a, 0], xy[b, 1] - xy[a, 1])
    luw = math.hypot(xy[w, 0] - xy[u, 0], xy[w, 1] - xy[u, 1])
    tol = 8.0 * ulp + math.ldexp(min(lab, luw), -48)
    best = -1
    best_d = tol * tol
    for j in range(7):
        if j < 3:
            q = tv[t, j]
        elif j == 3:
            q = a
        elif j == 4:
            q = b
        elif j == 5:
            q = u
        else:
            q = w
        dx = xy[q, 0] - px
        dy = xy[q, 1] - py
        d = dx * dx + dy * dy
        if d <= best_d:
            best = q
            best_d = d
    return best


@jit_inline
def _line_tolerance(xy, a, b):
    """How far a point may be from segment a-b and still count as on it: the rounding of its
    ends (8 ulps of their largest coordinate) plus 2**-48 of its length."""
    m = max(max(abs(xy[a, 0]), abs(xy[a, 1])), max(abs(xy[b, 0]), abs(xy[b, 1])))
    ulp = math.ldexp(1.0, math.frexp(m)[1] - 53) if m > 0.0 else 0.0
    length = math.hypot(xy[b, 0] - xy[a, 0], xy[b, 1] - xy[a, 1])
    return 8.0 * ulp + math.ldexp(length, -48)


@jit
def _near_segment(xy, a, b, v, tol):
    """Whether vertex v is within ``tol`` of the closed segment a-b."""
    ax = xy[a, 0]
    ay = xy[a, 1]
    dx = xy[b, 0] - ax
    dy = xy[b, 1] - ay
    vx = xy[v, 0]
    vy = xy[v, 1]
    length2 = dx * dx + dy * dy
    t = ((vx - ax) * dx + (vy - ay) * dy) / length2
    if t <= 0.0:
        d = math.hypot(vx - ax, vy - ay)
    elif t >= 1.0:
        d = math.hypot(vx - xy[b, 0], vy - xy[b, 1])
    else:
        d = abs(orient2d_value(ax, ay, xy[b, 0], xy[b, 1], vx, vy)) / math.sqrt(length2)
    return d <= tol


@jit
def _on_both_segments(xy, a, b, u, w, px, py):
    """One of the four ends that lies within rounding of both segments a-b and u-w (the one
    nearest the crossing point p), or -1.

    Lines that pass (almost) through one point, as a star of lines through a centre whose ends
    were rounded, cross each other a few ulps apart, and when they are nearly parallel their
    crossing points scatter far more (by the rounding over the sine of their angle). Once one
    crossing vertex v exists, every further line that passes within rounding of v goes
    through v, wherever the exact crossing of the two segments lies."""
    tol_ab = _line_tolerance(xy, a, b)
    tol_uw = _line_tolerance(xy, u, w)
    best = -1
    best_d = np.inf
    for q in (u, w, a, b):
        if _near_segment(xy, a, b, q, tol_ab) and _near_segment(xy, u, w, q, tol_uw):
            d = math.hypot(xy[q, 0] - px, xy[q, 1] - py)
            if d < best_d:
                best = q
                best_d = d
    return best


@jit_inline
def _shallow(xy, a, b, u, w):
    """Whether segments a-b and u-w cross at an angle below 30 degrees (sine below 1/2): their
    crossing point is then uncertain along the lines by twice the rounding of their ends or
    more, and a line through the same place at a wider angle pins the place better."""
    abx = xy[b, 0] - xy[a, 0]
    aby = xy[b, 1] - xy[a, 1]
    uwx = xy[w, 0] - xy[u, 0]
    uwy = xy[w, 1] - xy[u, 1]
    cross = abs(abx * uwy - aby * uwx)
    return 2.0 * cross < math.hypot(abx, aby) * math.hypot(uwx, uwy)


@jit
def _insert_in_triangle(ed, te, tv, vedge, t, p, ne, nt):
    """Split triangle t = (v0, v1, v2) at p into (v0, v1, p), (v1, v2, p), (v2, v0, p).

    New edges f_k = v_k -> p (ne, ne + 1, ne + 2), new triangles nt, nt + 1. Returns the three
    old sides (now opposite p)."""
    v0 = tv[t, 0]
    v1 = tv[t, 1]
    v2 = tv[t, 2]
    e0 = te[t, 0]
    e1 = te[t, 1]
    e2 = te[t, 2]
    f0 = ne
    f1 = ne + 1
    f2 = ne + 2
    t0 = t
    t1 = nt
    t2 = nt + 1
    _set_triangle(tv, te, t0, v0, v1, p, e0, f1, f0)
    _set_triangle(tv, te, t1, v1, v2, p, e1, f2, f1)
    _set_triangle(tv, te, t2, v2, v0, p, e2, f0, f2)
    # f_k: v_k -> p, left where traversed v_k -> p
    _set_edge(ed, f0, v0, p, t2, t0)
    _set_edge(ed, f1, v1, p, t0, t1)
    _set_edge(ed, f2, v2, p, t1, t2)
    _replace_triangle(ed, e1, t, t1)
    _replace_triangle(ed, e2, t, t2)
    vedge[p] = f0
    return e0, e1, e2


@jit
def _insert_on_edge(ed, te, tv, cons, vedge, t1, k1, p, ne, nt):
    """Split side k1 of t1 (edge e: A -> B, t1 = (A, B, C)) at p, and the triangle t2 = (B, A,
    D) on its other side if there is one. e becomes A -> p, g = p -> B is new (both keep e's
    constraint), h = p -> C and i = p -> D are new. Returns (edges used, triangles used,
    outer edges: e_BC, e_CA, e_AD, e_DB with -1 for the missing ones on the hull)."""
    e = te[t1, k1]
    a = tv[t1, k1]
    b = tv[t1, nxt(k1)]
    c = tv[t1, prv(k1)]
    e_bc = te[t1, nxt(k1)]
    e_ca = te[t1, prv(k1)]
    t2 = _other(ed, e, t1)
    g = ne
    h = ne + 1
    t3 = nt
    # t1 -> (A, p, C): e (A -> p), h (p -> C), e_CA; t3 = (p, B, C): g, e_BC, h reversed
    _set_triangle(tv, te, t1, a, p, c, e, h, e_ca)
    _set_triangle(tv, te, t3, p, b, c, g, e_bc, h)
    _replace_triangle(ed, e_bc, t1, t3)
    _set_edge(ed, h, p, c, t1, t3)
    # e was A -> B with t1 on its left (t1 traverses A -> B)
    ed[e, 0] = a
    ed[e, 1] = p
    ed[e, 2] = t1
    ed[g, 0] = p
    ed[g, 1] = b
    ed[g, 2] = t3
    cons[g] = cons[e]
    vedge[p] = e
    vedge[b] = g
    e_ad = -1
    e_db = -1
    if t2 < 0:
        ed[e, 3] = -1
        ed[g, 3] = -1
        return ne + 2, nt + 1, e_bc, e_ca, e_ad, e_db
    k2 = side_of(te, t2, e)  # t2 = (B, A, D): side k2 runs B -> A
    d = tv[t2, prv(k2)]
    e_ad = te[t2, nxt(k2)]
    e_db = te[t2, prv(k2)]
    i = ne + 2
    t4 = nt + 1
    # t2 -> (p, A, D): e reversed (p -> A), e_AD, i reversed (D -> p); t4 = (B, p, D)
    _set_triangle(tv, te, t2, p, a, d, e, e_ad, i)
    _set_triangle(tv, te, t4, b, p, d, g, i, e_db)
    _replace_triangle(ed, e_db, t2, t4)
    ed[e, 3] = t2
    ed[g, 3] = t4
    _set_edge(ed, i, p, d, t4, t2)
    return ne + 3, nt + 2, e_bc, e_ca, e_ad, e_db


@jit
def _around(xy, ed, te, tv, vedge, a, b):
    """Around a: (0, edge) when an edge runs from a along the ray to b; (1, triangle) when b
    is strictly inside the triangle's wedge at a; (-1, -1) when neither is found."""
    e0 = vedge[a]
    if e0 < 0:
        return -1, -1
    t0 = ed[e0, 2] if ed[e0, 2] >= 0 else ed[e0, 3]
    ax = xy[a, 0]
    ay = xy[a, 1]
    bx = xy[b, 0]
    by = xy[b, 1]
    for direction in range(2):  # CCW from t0 until the hull, then CW
        t = t0
        for _ in range(te.shape[0] + 1):
            ka = 0
            if tv[t, 1] == a:
                ka = 1
            elif tv[t, 2] == a:
                ka = 2
            u = tv[t, nxt(ka)]
            w = tv[t, prv(ka)]
            o1 = orient2d(ax, ay, xy[u, 0], xy[u, 1], bx, by)
            if o1 == 0.0 and (xy[u, 0] - ax) * (bx - ax) + (xy[u, 1] - ay) * (by - ay) > 0.0:
                return 0, te[t, ka]
            o2 = orient2d(ax, ay, xy[w, 0], xy[w, 1], bx, by)
            if o2 == 0.0 and (xy[w, 0] - ax) * (bx - ax) + (xy[w, 1] - ay) * (by - ay) > 0.0:
                return 0, te[t, prv(ka)]
            if o1 > 0.0 and o2 < 0.0:
                return 1, t
            # CCW: across the side w -> a; CW: across the side a -> u
            e = te[t, prv(ka)] if direction == 0 else te[t, ka]
            t = _other(ed, e, t)
            if t < 0 or t == t0:
                break
        if t == t0:
            break  # a full turn: a is inside, nothing more to see
    return -1, -1


# what :func:`_insert_pieces` needs room for (it returns one of these, or a status below 0)
_DONE = 0
_ROOM_POINTS = 1  # xy, z, vedge
_ROOM_EDGES = 2  # ed, cons, mark
_ROOM_TRIANGLES = 3  # te, tv
_ROOM_WORK = 4  # wa, wb, wk
_ROOM_DEFERRED = 5  # da, db, dk
_ROOM_WALK = 6  # crossed, ctri
_ROOM_STACK = 7  # stack
_ROOM_CAVITY = 8  # fresh, frozen, stack

# the state of the insertion between calls of _insert_pieces (int64)
_SP = 0  # pieces on the work stack
_ND = 1  # pieces put off (shallow crossings)
_FINAL = 2  # the put-off pieces are being inserted
_STEPS = 3
_N = 4
_NE = 5
_NT = 6
_LEGAL = 7  # a flip loop left unfinished (its stack entries), to resume first
_NF = 8  # frozen edges to unmark once that flip loop is done
_REQ = 9  # the entries the array named by the returned need must hold
_N_STATE = 10


@jit
def constrain(xy, z, ed, te, tv, n, ne, nt, seg, kind, counters, max_steps, max_crossings):
    """Insert segments ``seg`` (S, 2) of point ids, of kinds ``kind`` (S,) (HARD / SOFT), into
    the Delaunay triangulation held in the first n / ne / nt rows of xy, z, ed, te / tv.
    ``max_steps`` bounds the segment pieces handled, ``max_crossings`` the crossing points
    (S segments cross S (S - 1) / 2 times at most): past either, LOOP_LIMIT.

    Returns (status, xy, z, ed, te, tv, cons, n, ne, nt): the arrays possibly reallocated
    (larger), ``cons`` the constraint of each edge (NONE / HARD / SOFT).

    The work is :func:`_insert_pieces`, which never reallocates an array: when one is full it
    returns what needs room, this grows it (by half) and calls it again where it stopped. (An
    array reassigned inside the loop would be reference-counted at each call that passes it:
    half the time of a dense net of crossing lines went to that.)"""
    cons = np.zeros(ed.shape[0], np.uint8)
    mark = np.zeros(ed.shape[0], np.uint8)
    vedge = np.full(xy.shape[0], -1, np.int32)
    for e in range(ne):
        vedge[ed[e, 0]] = e
        vedge[ed[e, 1]] = e
    ns = seg.shape[0]
    cap = ns + 64
    wa = np.empty(cap, np.int32)
    wb = np.empty(cap, np.int32)
    wk = np.empty(cap, np.uint8)
    for s in range(ns):
        wa[ns - 1 - s] = seg[s, 0]
        wb[ns - 1 - s] = seg[s, 1]
        wk[ns - 1 - s] = kind[s]
    crossed = np.empty(64, np.int32)
    ctri = np.empty(64, np.int32)
    stack = np.empty(64, np.int32)
    frozen = np.empty(64, np.int32)
    fresh = np.empty(64, np.int32)
    # pieces whose crossing is shallow, put off until every other piece is in
    da = np.empty(64, np.int32)
    db = np.empty(64, np.int32)
    dk = np.empty(64, np.uint8)
    st = np.zeros(_N_STATE, np.int64)
    st[_SP] = ns
    st[_N] = n
    st[_NE] = ne
    st[_NT] = nt
    status = OK
    while True:
        need = _insert_pieces(xy, z, ed, te, tv, cons, mark, vedge, wa, wb, wk, da, db, dk,
                              crossed, ctri, stack, frozen, fresh, st, counters, max_steps,
                              max_crossings)  # fmt: skip
        req = st[_REQ]
        if need < 0:
            status = -need
            break
        if need == _DONE:
            break
        if need == _ROOM_POINTS:
            xy = _grow_rows(xy, req)
            z = _grow_flat(z, req, np.nan)
            vedge = _grow_flat(vedge, req, -1)
        elif need == _ROOM_EDGES:
            ed = _grow_rows(ed, req)
            cons = _grow_flat(cons, req, 0)
            mark = _grow_flat(mark, req, 0)
        elif need == _ROOM_TRIANGLES:
            te = _grow_rows(te, req)
            tv = _grow_rows(tv, req)
        elif need == _ROOM_WORK:
            wa, wb, wk = _grow_work(wa, wb, wk, req)
        elif need == _ROOM_DEFERRED:
            da, db, dk = _grow_work(da, db, dk, req)
        elif need == _ROOM_WALK:
            crossed = grown(crossed, req)
            ctri = grown(ctri, req)
        elif need == _ROOM_STACK:
            stack = grown(stack, req)
        else:  # _ROOM_CAVITY
            fresh = grown(fresh, req)
            frozen = grown(frozen, 3 * req)
            stack = grown(stack, req + 8)
    return status, xy, z, ed, te, tv, cons, st[_N], st[_NE], st[_NT]


@jit
def _legalize_pending(xy, ed, te, tv, cons, vedge, mark, stack, frozen, st, counters):
    """Finish the flip loop left on the stack (``st[_LEGAL]`` entries), then unmark the
    frozen border of the cavity it worked in. Returns False when the stack must grow."""
    left = legalize_constrained(xy, ed, te, tv, cons, vedge, mark, stack, st[_LEGAL], counters)
    st[_LEGAL] = left
    if left > 0:
        st[_REQ] = 2 * stack.shape[0]
        return False
    for i in range(st[_NF]):
        mark[frozen[i]] = 0
    st[_NF] = 0
    return True


@jit
def _need(st, need, req, sp, nd, final, steps, n, ne, nt):
    """Return ``need`` (room for ``req`` entries) with the insertion's state saved in ``st``:
    as before the piece, which is done again once the driver made room."""
    st[_REQ] = req
    st[_SP] = sp
    st[_ND] = nd
    st[_FINAL] = 1 if final else 0
    st[_STEPS] = steps
    st[_N] = n
    st[_NE] = ne
    st[_NT] = nt
    return need


@jit
def _insert_pieces(xy, z, ed, te, tv, cons, mark, vedge, wa, wb, wk, da, db, dk, crossed,
                   ctri, stack, frozen, fresh, st, counters, max_steps, max_crossings):  # fmt: skip
    """The pieces on the work stack (``wa, wb, wk``), inserted one after the other (see the
    module); the state is ``st``. Returns _DONE, a need for room (``st[_REQ]`` entries: the
    state is as before the piece, which is done again after the growth), or -status. Every
    check for room comes before the piece changes anything."""
    sp = st[_SP]
    nd = st[_ND]
    final = st[_FINAL] != 0
    steps = st[_STEPS]
    n = st[_N]
    ne = st[_NE]
    nt = st[_NT]
    if (st[_LEGAL] > 0 or st[_NF] > 0) and not _legalize_pending(
        xy, ed, te, tv, cons, vedge, mark, stack, frozen, st, counters
    ):
        return _ROOM_STACK
    # (the state goes back into st only when the loop returns: a call at every piece costs
    # more than the rest of a piece)
    while True:
        if sp == 0 and nd == 0:
            return _need(st, _DONE, 0, sp, nd, final, steps, n, ne, nt)
        if sp == 0:
            if nd > wa.shape[0]:
                return _need(st, _ROOM_WORK, nd, sp, nd, final, steps, n, ne, nt)
            for i in range(nd - 1, -1, -1):  # the first put off comes first
                wa[sp] = da[i]
                wb[sp] = db[i]
                wk[sp] = dk[i]
                sp += 1
            nd = 0
            final = True
            continue
        if sp + 3 > wa.shape[0]:  # the pop, then up to four pushes
            return _need(st, _ROOM_WORK, sp + 3, sp, nd, final, steps, n, ne, nt)
        if nd + 1 > da.shape[0]:
            return _need(st, _ROOM_DEFERRED, nd + 1, sp, nd, final, steps, n, ne, nt)
        a = wa[sp - 1]
        b = wb[sp - 1]
        k = wk[sp - 1]
        if a == b:
            sp -= 1
            continue
        steps += 1
        if steps > max_steps:
            return -LOOP_LIMIT
        case, first = _around(xy, ed, te, tv, vedge, a, b)
        if case < 0:
            return -BROKEN
        if case == 0:
            sp -= 1
            e = first
            u = ed[e, 1] if ed[e, 0] == a else ed[e, 0]
            if cons[e] != NONE:
                counters[3] += 1
            cons[e] = _merge_kind(cons[e], k)
            if u != b:
                counters[2] += 1  # through an existing point
                wa[sp] = u
                wb[sp] = b
                wk[sp] = k
                sp += 1
            continue
        # the walk from the wedge triangle towards b (it changes nothing)
        t = first
        ka = 0
        if tv[t, 1] == a:
            ka = 1
        elif tv[t, 2] == a:
            ka = 2
        u = tv[t, nxt(ka)]
        w = tv[t, prv(ka)]
        e = te[t, nxt(ka)]
        nc = 0
        end = -1
        hit = -1  # a constrained edge crossed
        for _ in range(te.shape[0] + 1):
            if cons[e] != NONE:
                hit = e
                break
            if nc + 2 > crossed.shape[0] or nc + 2 > ctri.shape[0]:
                return _need(st, _ROOM_WALK, 2 * (nc + 2), sp, nd, final, steps - 1, n, ne, nt)
            crossed[nc] = e
            ctri[nc] = t
            nc += 1
            t2 = _other(ed, e, t)
            if t2 < 0:
                return -BROKEN
            k2 = side_of(te, t2, e)
            x = tv[t2, prv(k2)]
            if x == b:
                ctri[nc] = t2
                end = b
                break
            o = orient2d(xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[x, 0], xy[x, 1])
            if o == 0.0:
                ctri[nc] = t2
                end = x
                break
            if o > 0.0:
                e = te[t2, nxt(k2)]  # u -> x
                w = x
            else:
                e = te[t2, prv(k2)]  # x -> w
                u = x
            t = t2
        if hit >= 0:
            # the segment crosses the constrained edge u -> w: insert their crossing point
            ku = cons[hit]
            px, py, pz = intersection(xy, z, a, b, k, u, w, ku)
            lt = -1
            lk = _on_both_segments(xy, a, b, u, w, px, py)
            split = -1
            if lk >= 0:
                res = _AT_VERTEX
            elif not final and _shallow(xy, a, b, u, w):
                # an uncertain crossing point: made last, it may find a vertex to go through
                sp -= 1
                da[nd] = a
                db[nd] = b
                dk[nd] = k
                nd += 1
                continue
            else:
                split = _split_side(xy, ed, te, tv, t, hit, a, b, u, w, px, py)
                if split >= 0:
                    res = _ON_EDGE
                    lt = t
                    lk = split
                else:
                    res, lt, lk, px, py = _locate_crossing(xy, ed, te, tv, t, a, b, u, w, px, py)
            if res == _OUTSIDE:
                return -OUTSIDE
            if res == _FAILED:
                return -BROKEN
            if res != _AT_VERTEX:
                need, req = _room_for_a_point(xy, z, vedge, ed, cons, mark, te, tv, n, ne, nt)
                if need != _DONE:
                    return _need(st, need, req, sp, nd, final, steps - 1, n, ne, nt)
            if 16 > stack.shape[0]:
                return _need(st, _ROOM_STACK, 16, sp, nd, final, steps - 1, n, ne, nt)
            sp -= 1
            if split < 0:
                cons[hit] = NONE  # (re-inserted in two pieces through p below)
            counters[4] += 1
            if counters[4] > max_crossings:
                # more crossings than the segments can make: a cascade of rounded points
                return -LOOP_LIMIT
            sp0 = 0
            if res == _AT_VERTEX:
                v = lk
                counters[5] += 1
            else:
                v = n
                xy[v, 0] = px
                xy[v, 1] = py
                z[v] = pz
                n += 1
                if res == _IN:
                    o0, o1, o2 = _insert_in_triangle(ed, te, tv, vedge, lt, v, ne, nt)
                    ne += 3
                    nt += 2
                    sp0 = _push_edge(ed, cons, mark, stack, sp0, o0)
                    sp0 = _push_edge(ed, cons, mark, stack, sp0, o1)
                    sp0 = _push_edge(ed, cons, mark, stack, sp0, o2)
                else:
                    # (p on the crossed edge itself, or exactly on another one: both halves
                    # keep its kind)
                    ne, nt, q0, q1, q2, q3 = _insert_on_edge(
                        ed, te, tv, cons, vedge, lt, lk, v, ne, nt
                    )
                    sp0 = _push_edge(ed, cons, mark, stack, sp0, q0)
                    sp0 = _push_edge(ed, cons, mark, stack, sp0, q1)
                    if q2 >= 0:
                        sp0 = _push_edge(ed, cons, mark, stack, sp0, q2)
                        sp0 = _push_edge(ed, cons, mark, stack, sp0, q3)
            # LIFO: the crossed line's two pieces first (unless p went on its edge, whose
            # halves stay constrained), then the segment's
            ends = (np.int64(a), np.int64(v), np.int64(v), np.int64(b), np.int64(u),
                    np.int64(v), np.int64(v), np.int64(w))  # fmt: skip
            for j in range(2 if split >= 0 else 4):
                wa[sp] = ends[2 * j]
                wb[sp] = ends[2 * j + 1]
                wk[sp] = k if j < 2 else ku
                sp += 1
            if split < 0:
                # u -> w is free now: it may have to flip (wherever p landed)
                sp0 = _push_edge(ed, cons, mark, stack, sp0, hit)
            # (p went on the crossed edge: only the quadrilateral's sides may have to flip)
            st[_LEGAL] = sp0
            st[_NF] = 0
            if not _legalize_pending(xy, ed, te, tv, cons, vedge, mark, stack, frozen, st,
                                     counters):  # fmt: skip
                return _need(st, _ROOM_STACK, st[_REQ], sp, nd, final, steps, n, ne, nt)
            continue
        if end < 0:
            return -BROKEN
        if nc > fresh.shape[0] or 3 * (nc + 1) > frozen.shape[0] or nc + 4 > stack.shape[0]:
            return _need(st, _ROOM_CAVITY, 2 * (nc + 1), sp, nd, final, steps - 1, n, ne, nt)
        sp -= 1
        if end != b:
            counters[2] += 1
            wa[sp] = end
            wb[sp] = b
            wk[sp] = k
            sp += 1
        # Sloan: flip the crossed edges away (a queue; a flipped edge still crossing returns)
        head = 0
        count = nc
        guard = np.int64(0)
        limit = np.int64(nc) * np.int64(nc) * 4 + 64
        found = -1
        nfresh = 0
        while count > 0:
            guard += 1
            counters[7] += 1
            if guard > limit:
                return -LOOP_LIMIT
            e = crossed[head]
            head = head + 1 if head + 1 < nc else 0
            count -= 1
            t1 = ed[e, 2]
            t2 = ed[e, 3]
            k1 = side_of(te, t1, e)
            k2 = side_of(te, t2, e)
            pa = tv[t1, k1]
            pb = tv[t1, nxt(k1)]
            pc = tv[t1, prv(k1)]
            pd = tv[t2, prv(k2)]
            oa = orient2d(xy[pc, 0], xy[pc, 1], xy[pd, 0], xy[pd, 1], xy[pa, 0], xy[pa, 1])
            ob = orient2d(xy[pc, 0], xy[pc, 1], xy[pd, 0], xy[pd, 1], xy[pb, 0], xy[pb, 1])
            if (oa > 0.0 and ob < 0.0) or (oa < 0.0 and ob > 0.0):
                _flip_tracked(ed, te, tv, vedge, e, t1, k1, t2, k2)
                counters[6] += 1
                # the new edge pd -> pc: does it still cross a -> end?
                if pc != a and pc != end and pd != a and pd != end:
                    oc = orient2d(xy[a, 0], xy[a, 1], xy[end, 0], xy[end, 1], xy[pc, 0], xy[pc, 1])
                    od = orient2d(xy[a, 0], xy[a, 1], xy[end, 0], xy[end, 1], xy[pd, 0], xy[pd, 1])
                    if (oc > 0.0 and od < 0.0) or (oc < 0.0 and od > 0.0):
                        crossed[(head + count) % nc] = e
                        count += 1
                        continue
                if (pc == a and pd == end) or (pc == end and pd == a):
                    found = e
                fresh[nfresh] = e  # out of the queue for good: an edge of the new cavity
                nfresh += 1
            else:
                crossed[(head + count) % nc] = e
                count += 1
        if found < 0:
            return -BROKEN
        cons[found] = k
        # Restore the empty-circle property inside the cavity only. The cavity is two
        # polygons on either side of the new edge; once each is triangulated by its own
        # constrained Delaunay triangulation (Lawson's flips inside it, its border fixed), the
        # whole is the CDT (Anglada 1997; Shewchuk & Brown 2015), so the border edges need no
        # test: they are marked (frozen) while the loop runs, which also keeps the loop from
        # touching the triangles outside (cold in the cache).
        sp0 = 0
        nf = 0
        for i in range(nfresh):
            q = fresh[i]
            if cons[q] == NONE and mark[q] == 0:
                mark[q] = 1
                stack[sp0] = q
                sp0 += 1
        for i in range(nc + 1):
            tt = ctri[i]
            for j in range(3):
                q = te[tt, j]
                if mark[q] == 0 and cons[q] == NONE:
                    mark[q] = 1
                    frozen[nf] = q
                    nf += 1
        st[_LEGAL] = sp0
        st[_NF] = nf
        if not _legalize_pending(xy, ed, te, tv, cons, vedge, mark, stack, frozen, st,
                                 counters):  # fmt: skip
            return _need(st, _ROOM_STACK, st[_REQ], sp, nd, final, steps, n, ne, nt)


@jit
def _room_for_a_point(xy, z, vedge, ed, cons, mark, te, tv, n, ne, nt):
    """(_DONE, 0) when the tables hold one more point (3 edges, 2 triangles), else (what needs
    room, the entries it must hold)."""
    if n + 1 > xy.shape[0] or n + 1 > z.shape[0] or n + 1 > vedge.shape[0]:
        return _ROOM_POINTS, n + 1
    if ne + 3 > ed.shape[0] or ne + 3 > cons.shape[0] or ne + 3 > mark.shape[0]:
        return _ROOM_EDGES, ne + 3
    if nt + 2 > te.shape[0] or nt + 2 > tv.shape[0]:
        return _ROOM_TRIANGLES, nt + 2
    return _DONE, 0


@jit
def _split_side(xy, ed, te, tv, t, e, a, b, u, w, px, py):
    """The side of triangle t that is the crossed constrained edge e, when the crossing point
    p can go on e itself: the four triangles made by splitting e at p (and the triangle on its
    other side) are all strictly CCW, no vertex lies within rounding of p, and on the hull p is
    not outside. Else -1 (p is then located, and e re-inserted in two pieces through it).

    p is the exact crossing rounded, off the line u -> w by a few ulps: its halves u -> p and
    p -> w are the constrained edges the re-inserted pieces would give; splitting the edge
    makes them at once, and keeps the line's edge in place (releasing it would let the flips
    spread along a long line, and then undo them)."""
    k1 = side_of(te, t, e)
    pa = tv[t, k1]
    pb = tv[t, nxt(k1)]
    pc = tv[t, prv(k1)]
    if orient2d(xy[pa, 0], xy[pa, 1], px, py, xy[pc, 0], xy[pc, 1]) <= 0.0:
        return -1
    if orient2d(px, py, xy[pb, 0], xy[pb, 1], xy[pc, 0], xy[pc, 1]) <= 0.0:
        return -1
    t2 = _other(ed, e, t)
    if t2 < 0:
        if orient2d(xy[pa, 0], xy[pa, 1], xy[pb, 0], xy[pb, 1], px, py) < 0.0:
            return -1  # rounded outside the hull
    else:
        pd = tv[t2, prv(side_of(te, t2, e))]
        if orient2d(px, py, xy[pa, 0], xy[pa, 1], xy[pd, 0], xy[pd, 1]) <= 0.0:
            return -1
        if orient2d(xy[pb, 0], xy[pb, 1], px, py, xy[pd, 0], xy[pd, 1]) <= 0.0:
            return -1
        if _snap_vertex(xy, tv, t2, a, b, u, w, px, py) >= 0:
            return -1
    if _snap_vertex(xy, tv, t, a, b, u, w, px, py) >= 0:
        return -1
    return k1


@jit
def _locate_crossing(xy, ed, te, tv, t, a, b, u, w, px, py):
    """Locate the crossing point p of a-b and u-w from triangle t: (result, triangle, side or
    vertex, px, py) as :func:`locate`, with p pushed inside when it rounded outside the hull,
    and an existing vertex within rounding of p taken for it (:func:`_snap_vertex`)."""
    none_nb = np.empty((0, 3), np.int32)  # (locate walks the edge tables)
    res, lt, lk = locate(xy, ed, te, none_nb, tv, t, px, py)
    f = 2.0**-52
    while res == _OUTSIDE and f < 2.0**-20:
        # A crossing on (or within rounding of) the hull, as where a line crosses a hull
        # edge, rounds outside it half of the time: push the point inwards, square to the
        # hull edge it left by, a tiny fraction of that edge's length (from 2**-52, growing),
        # until it is inside.
        h0 = tv[lt, lk]
        h1 = tv[lt, nxt(lk)]
        qx = px - f * (xy[h1, 1] - xy[h0, 1])
        qy = py + f * (xy[h1, 0] - xy[h0, 0])
        res, lt2, lk2 = locate(xy, ed, te, none_nb, tv, lt, qx, qy)
        if res != _OUTSIDE:
            px = qx
            py = qy
        lt = lt2
        lk = lk2
        f *= 4.0
    if res == _IN or res == _ON_EDGE:
        near = _snap_vertex(xy, tv, lt, a, b, u, w, px, py)
        if near >= 0:
            res = _AT_VERTEX
            lk = near
    return res, lt, lk, px, py


@jit
def _grow_work(wa, wb, wk, need):
    if need <= wa.shape[0]:
        return wa, wb, wk
    m = max(need, 2 * wa.shape[0])
    na = np.empty(m, wa.dtype)
    nb = np.empty(m, wb.dtype)
    nk = np.empty(m, wk.dtype)
    for i in range(wa.shape[0]):
        na[i] = wa[i]
        nb[i] = wb[i]
        nk[i] = wk[i]
    return na, nb, nk
