"""Numbers as text, fast and exact: the line formatter of the text exports (LandXML, OBJ, 2DM).

Python's ``repr(float)`` gives the shortest decimal that reads back as the same double, but at
0.5-1 us a number it would take longer to write the 3M coordinates of a 1M-point TIN than to
triangulate it. The numba kernels here produce the same digits at a few tens of nanoseconds:

**Floats** (:func:`shortest_decimals`). For a finite double ``v`` with ``1e-4 <= |v| < 1e16``
(the range in which ``repr`` writes positional notation) the kernel finds the smallest number of
decimals ``k`` for which the integer ``m`` nearest to ``|v| * 10**k`` satisfies
``|m - |v| * 10**k| < 10**k * ulp(v) / 2``: the decimal ``m / 10**k`` then lies strictly inside
the rounding interval of ``v``, so any correctly rounded reader (C's ``strtod``, Python's
``float``, .NET, Java, lxml) gives back ``v`` bit for bit. The product ``|v| * 10**k`` is
computed exactly as the unevaluated sum ``p + e`` of two doubles (Dekker's two-product;
``10**k`` is exact for ``k <= 22``), so the test is exact up to a relative margin of ``2**-40``
that only ever makes the kernel take one more digit in a near-tie. A decimal that fits at ``k``
also fits at ``k + 1``, so ``k`` is found by bisection. ``m`` is the nearest integer, so the
digits are those of ``repr`` (without its ``.0`` on whole numbers). The rounding interval of a
power of two is taken as the narrower of its two halves. Values outside that range (or
non-finite) get ``k = -1`` and are written with ``repr`` by the Python side.

**Integers** and literal text are copied by :func:`write_rows`, which fills one byte buffer for
a block of rows described by a template: ``literal0 column0 literal1 column1 ... literalN``,
each column an integer or a float column.
"""

from __future__ import annotations

import math

import numpy as np

from tinbuild._jit import jit

__all__ = ["RowFormat", "format_rows", "shortest_decimals"]

_POW10 = np.array([10.0**i for i in range(23)], dtype=np.float64)
_SPLITTER = 134217729.0  # 2**27 + 1, Dekker's splitting constant
_MARGIN = 1.0 - 2.0**-40
_FLOAT_MIN = 1e-4
_FLOAT_MAX = 1e16
# The widest text of one number: sign, 17 digits, "0." and up to 4 leading zeros, a margin.
_FLOAT_WIDTH = 28
_INT_WIDTH = 21


@jit
def _fits(a, k, pow10, half_ulp):
    """The integer nearest to ``a * 10**k`` if that decimal reads back as ``a``, else -1."""
    b = pow10[k]
    p = a * b
    # Dekker's two-product: p + e == a * b exactly
    c = _SPLITTER * a
    ah = c - (c - a)
    al = a - ah
    c = _SPLITTER * b
    bh = c - (c - b)
    bl = b - bh
    e = ((ah * bh - p) + ah * bl + al * bh) + al * bl
    # the integer nearest to p + e: p's own nearest integer, moved by the rounded remainder
    # (for p >= 2**53 the error e of the product can be several units)
    pi = np.rint(p)
    d0 = p - pi  # exact
    adj = np.rint(d0 + e)
    m = np.int64(pi) + np.int64(adj)
    r = abs((d0 - adj) + e)  # |(p + e) - m|, one rounding
    if r < half_ulp * b * _MARGIN:
        return m
    return np.int64(-1)


@jit
def _shortest_decimals_kernel(values, pow10, mant, dec):
    n = values.shape[0]
    for i in range(n):
        v = values[i]
        a = abs(v)
        if a == 0.0:
            mant[i] = 0
            dec[i] = 0
            continue
        if not (_FLOAT_MIN <= a < _FLOAT_MAX):  # also NaN and inf
            mant[i] = 0
            dec[i] = -1
            continue
        f, ex = math.frexp(a)  # a = f * 2**ex, 0.5 <= f < 1
        ulp = math.ldexp(1.0, ex - 53)
        half_ulp = ulp * 0.5
        if f == 0.5:
            half_ulp = ulp * 0.25  # the gap below a power of two is half as wide
        # k_max: the first k with 10**k * half_ulp >= 1, where the nearest integer always fits
        k_max = 0
        while k_max < 22 and pow10[k_max] * half_ulp < 1.0:
            k_max += 1
        m_hi = _fits(a, k_max, pow10, half_ulp)
        if m_hi < 0:
            mant[i] = 0
            dec[i] = -1
            continue
        lo = -1  # largest k known not to fit (-1: none)
        hi = k_max
        m_best = m_hi
        while hi - lo > 1:
            mid = (lo + hi) // 2
            m_mid = _fits(a, mid, pow10, half_ulp)
            if m_mid >= 0:
                hi = mid
                m_best = m_mid
            else:
                lo = mid
        mant[i] = m_best
        dec[i] = hi


def shortest_decimals(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(mantissa, decimals)`` int64 / int8 arrays: ``|v| == mantissa / 10**decimals`` read
    back exactly; ``decimals`` is -1 where the kernel does not handle the value."""
    values = np.ascontiguousarray(values, dtype=np.float64).ravel()
    mant = np.empty(values.shape[0], dtype=np.int64)
    dec = np.empty(values.shape[0], dtype=np.int8)
    _shortest_decimals_kernel(values, _POW10, mant, dec)
    return mant, dec


@jit
def _put_uint(out, pos, value):
    """Write the decimal digits of ``value >= 0`` at ``out[pos:]``; return the new position."""
    if value == 0:
        out[pos] = 48
        return pos + 1
    n = 0
    v = value
    while v > 0:
        n += 1
        v //= 10
    end = pos + n
    v = value
    j = end - 1
    while v > 0:
        out[j] = 48 + v % 10
        v //= 10
        j -= 1
    return end


@jit
def _put_decimal(out, pos, negative, m, k):
    """Write ``-m / 10**k`` or ``m / 10**k`` positionally, e.g. 12345, 3 -> ``12.345``."""
    if negative:
        out[pos] = 45  # '-'
        pos += 1
    if k == 0:
        return _put_uint(out, pos, m)
    n = 0
    v = m
    while v > 0:
        n += 1
        v //= 10
    if n <= k:  # 0.00ddd
        out[pos] = 48
        out[pos + 1] = 46
        pos += 2
        for _ in range(k - n):
            out[pos] = 48
            pos += 1
        return _put_uint(out, pos, m)
    end = pos + n + 1
    v = m
    j = end - 1
    for _ in range(k):
        out[j] = 48 + v % 10
        v //= 10
        j -= 1
    out[j] = 46  # '.'
    j -= 1
    while v > 0:
        out[j] = 48 + v % 10
        v //= 10
        j -= 1
    return end


@jit
def _write_rows_kernel(
    out, rows, lit, lit_off, kinds, ints, fneg, fmant, fdec, fb_text, fb_off, fb_index
):
    """Fill ``out`` with the rows; return the number of bytes written.

    ``lit`` uint8 holds the literals back to back, ``lit_off`` (ncol + 2,) their bounds;
    ``kinds[c] >= 0`` is integer column ``ints[:, kinds[c]]``, ``kinds[c] < 0`` float column
    ``-kinds[c] - 1`` of ``fneg / fmant / fdec`` (rows, nf). A float with ``fdec == -1`` is
    copied from ``fb_text[fb_off[j]:fb_off[j + 1]]`` where ``j = fb_index[row, col]``.
    """
    ncol = kinds.shape[0]
    pos = 0
    for r in range(rows):
        for c in range(ncol + 1):
            for b in range(lit_off[c], lit_off[c + 1]):
                out[pos] = lit[b]
                pos += 1
            if c == ncol:
                break
            kind = kinds[c]
            if kind >= 0:
                v = ints[r, kind]
                if v < 0:
                    out[pos] = 45
                    pos += 1
                    v = -v
                pos = _put_uint(out, pos, v)
            else:
                j = -kind - 1
                k = fdec[r, j]
                if k >= 0:
                    pos = _put_decimal(out, pos, fneg[r, j], fmant[r, j], k)
                else:
                    f = fb_index[r, j]
                    for b in range(fb_off[f], fb_off[f + 1]):
                        out[pos] = fb_text[b]
                        pos += 1
    return pos


class RowFormat:
    """A line template: literal text around integer (``"i"``) and float (``"f"``) columns.

    >>> fmt = RowFormat(['<P id="', "i", '">', "f", " ", "f", " ", "f", "</P>\\n"])
    """

    def __init__(self, parts):
        literals = [""]
        kinds = []
        n_int = n_float = 0
        for part in parts:
            if part == "i":
                kinds.append(n_int)
                n_int += 1
                literals.append("")
            elif part == "f":
                kinds.append(-n_float - 1)
                n_float += 1
                literals.append("")
            else:
                literals[-1] += part
        encoded = [s.encode("ascii") for s in literals]
        self.n_int = n_int
        self.n_float = n_float
        self.kinds = np.array(kinds, dtype=np.int64)
        self.lit = np.frombuffer(b"".join(encoded), dtype=np.uint8).copy()
        self.lit_off = np.concatenate([[0], np.cumsum([len(e) for e in encoded])]).astype(np.int64)
        self.row_width = len(self.lit) + n_int * _INT_WIDTH + n_float * _FLOAT_WIDTH


def format_rows(fmt: RowFormat, ints=None, floats=None) -> memoryview:
    """The rows as bytes (a memoryview) from ``ints`` (rows, n_int) and ``floats`` (rows, n_float).

    Floats are written as their shortest exact decimal (``repr``'s digits, positional between
    1e-4 and 1e16, ``repr`` itself outside that range); the caller rejects NaN and inf.
    """
    rows = len(ints) if ints is not None else len(floats)
    if ints is None:
        ints = np.zeros((rows, 0), dtype=np.int64)
    else:
        ints = np.ascontiguousarray(ints, dtype=np.int64).reshape(rows, fmt.n_int)
    if floats is None:
        floats = np.zeros((rows, 0), dtype=np.float64)
    floats = np.ascontiguousarray(floats, dtype=np.float64).reshape(rows, fmt.n_float)
    mant, dec = shortest_decimals(floats)
    mant = mant.reshape(floats.shape)
    dec = dec.reshape(floats.shape)
    neg = np.signbit(floats)
    hard = np.flatnonzero(dec.ravel() < 0)
    fb_index = np.zeros(floats.shape, dtype=np.int64)
    if len(hard):
        texts = [repr(float(v)).encode("ascii") for v in floats.ravel()[hard]]
        fb_text = np.frombuffer(b"".join(texts), dtype=np.uint8).copy()
        fb_off = np.concatenate([[0], np.cumsum([len(t) for t in texts])]).astype(np.int64)
        fb_index.ravel()[hard] = np.arange(len(hard))
        extra = len(fb_text)
    else:
        fb_text = np.zeros(0, dtype=np.uint8)
        fb_off = np.zeros(1, dtype=np.int64)
        extra = 0
    out = np.empty(rows * fmt.row_width + extra, dtype=np.uint8)
    n = _write_rows_kernel(
        out, rows, fmt.lit, fmt.lit_off, fmt.kinds, ints, neg, mant, dec, fb_text, fb_off, fb_index
    )
    return memoryview(out[:n])
