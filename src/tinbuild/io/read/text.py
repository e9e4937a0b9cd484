"""Delimited text points (.csv .txt .xyz .pts, stdin): header and delimiter detection, fast parse.

The whole file is read as bytes. Python looks at the first lines only (header, delimiter,
columns); a numba kernel then walks every line once: it strips ``#`` comments and blank lines,
splits the fields (quotes respected), checks the field count, validates the three selected
tokens and converts them, correctly rounded, in three tiers:

1. mantissa <= 2**53 and decimal exponent within +-22: Clinger's fast path, one correctly
   rounded IEEE multiplication or division of two exact doubles;
2. otherwise, a mantissa of at most 18 digits (the 17 significant digits of Python's ``repr``
   included): the Eisel-Lemire algorithm (D. Lemire, "Number Parsing at a Gigabyte per Second",
   Software: Practice and Experience, 2021; the steps are those of the paper, as also used by
   Go's strconv), with a 128-bit table of powers of ten computed here with Python integers. It
   reports the rare cases it cannot decide;
3. those, longer mantissas, subnormals and overflows go to numpy's correctly rounded
   ``fromstring``.

So the values are bit-identical to ``float(token)`` whichever tier converts them.

The kernel never raises: it records each bad line (line number, reason, token span) and the
Python side turns the first one into an :class:`InputError`, or counts them all with
``skip_bad_rows``. A row whose x or y lies beyond ``COORD_LIMIT`` (1e307: differences of such
coordinates overflow) is a bad row too. A line of more than ``MAX_LINE_BYTES`` (1 MiB) among
the first lines (the ones header and delimiter are read from) is refused at once: such a file
is not point text, and splitting it in Python took minutes.
"""

from __future__ import annotations

import math
import os
import re
import warnings
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from tinbuild._jit import jit, jit_inline, running_python
from tinbuild.crs import parse_known_crs
from tinbuild.errors import CRSError, InputError
from tinbuild.io.read.points import COORD_LIMIT, FilePoints, all_usable, beyond_limit

TEXT_EXTENSIONS = (".csv", ".txt", ".xyz", ".pts", ".tsv")

# Header names recognised for each role, in order of preference (compared case-insensitively).
# (German survey exports say Rechtswert / Hochwert / Höhe.)
X_NAMES = ("x", "easting", "east", "e", "lon", "longitude", "long", "lng", "rechtswert")
Y_NAMES = ("y", "northing", "north", "n", "lat", "latitude", "hochwert")
Z_NAMES = ("z", "elevation", "elev", "height", "h", "alt", "altitude", "höhe", "hoehe")

_NUMBER_RE = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")
_NUMBER_COMMA_RE = re.compile(r"^[+-]?(\d+[.,]?\d*|[.,]\d+)([eE][+-]?\d+)?$")
_NONFINITE = {"nan", "+nan", "-nan", "inf", "+inf", "-inf", "infinity", "+infinity", "-infinity"}

# Kernel status codes of a bad line.
_BAD_FIELD_COUNT = 1
_BAD_NUMBER = 2
_BAD_EMPTY = 3
_BAD_NONFINITE = 4
_BAD_TOO_LARGE = 5  # set on the Python side: |x| or |y| beyond COORD_LIMIT

#: The longest line accepted among the first lines (those the header and delimiter are read
#: from): a file of one 100 MB line is refused at once instead of being split in Python.
MAX_LINE_BYTES = 1 << 20
#: Characters of a bad token quoted in a message.
_TOKEN_SHOWN = 40

# Exact powers of ten (every 10**k for k <= 22 is a double).
_P10 = np.array([10.0**k for k in range(23)], dtype=np.float64)

_MIN_E10 = -348
_MAX_E10 = 347


def _powers_of_ten_128() -> tuple[np.ndarray, np.ndarray]:
    """128-bit mantissas of 10**e, rounded down, top bit set, as (high, low) uint64 words."""
    hi = np.empty(_MAX_E10 - _MIN_E10 + 1, dtype=np.uint64)
    lo = np.empty_like(hi)
    for i, e in enumerate(range(_MIN_E10, _MAX_E10 + 1)):
        if e >= 0:
            v = 10**e
            b = v.bit_length()
            m = v >> (b - 128) if b >= 128 else v << (128 - b)
        else:
            d = 10 ** (-e)
            q = (1 << (128 + d.bit_length())) // d
            m = q >> (q.bit_length() - 128)  # floor of a floor is the floor
        hi[i] = m >> 64
        lo[i] = m & 0xFFFFFFFFFFFFFFFF
    return hi, lo


_T_HI, _T_LO = _powers_of_ten_128()
# uint64 constants: numba, like numpy, turns uint64 (op) int64 into float64.
_U1 = np.uint64(1)
_U3 = np.uint64(3)
_U9 = np.uint64(9)
_U32 = np.uint64(32)
_U53 = np.uint64(53)
_U63 = np.uint64(63)
_U0 = np.uint64(0)
_MASK32 = np.uint64(0xFFFFFFFF)
_M1FF = np.uint64(0x1FF)
_TOP = np.uint64(1 << 63)


@jit
def _mul64(a, b):
    """The 128-bit product of two uint64 as (high, low) words."""
    a_lo = a & _MASK32
    a_hi = a >> _U32
    b_lo = b & _MASK32
    b_hi = b >> _U32
    p0 = a_lo * b_lo
    p1 = a_lo * b_hi
    p2 = a_hi * b_lo
    p3 = a_hi * b_hi
    mid = (p0 >> _U32) + (p1 & _MASK32) + (p2 & _MASK32)
    lo = (p0 & _MASK32) | (mid << _U32)
    hi = p3 + (p1 >> _U32) + (p2 >> _U32) + (mid >> _U32)
    return hi, lo


@jit
def _eisel_lemire(w, q):
    """(ok, value) of w * 10**q for 0 < w < 2**63 (int64) and int64 q; not ok = undecided.

    The 64 leading bits of w times the 128-bit 10**q give the 54 bits needed for rounding
    unless the truncated bits could carry into them (then undecided), or the result is a
    halfway case, subnormal or overflows (undecided as well: the slow path handles them).
    """
    if q < _MIN_E10 or q > _MAX_E10:
        return False, 0.0
    man = np.uint64(w)
    clz = 0
    while (man & _TOP) == _U0:
        man = man << _U1
        clz += 1
    exp2 = ((217706 * q) >> 16) + 64 + 1023 - clz
    idx = q - _MIN_E10
    x_hi, x_lo = _mul64(man, _T_HI[idx])
    if (x_hi & _M1FF) == _M1FF and x_lo + man < man:
        # The low word of the table may carry into the bits that decide the rounding.
        y_hi, y_lo = _mul64(man, _T_LO[idx])
        merged_hi = x_hi
        merged_lo = x_lo + y_hi
        if merged_lo < x_lo:
            merged_hi += _U1
        if (merged_hi & _M1FF) == _M1FF and merged_lo + _U1 == _U0 and y_lo + man < man:
            return False, 0.0
        x_hi = merged_hi
        x_lo = merged_lo
    msb = x_hi >> _U63
    mant = x_hi >> (msb + _U9)
    exp2 -= 1 - int(msb)
    if x_lo == _U0 and (x_hi & _M1FF) == _U0 and (mant & _U3) == _U1:
        return False, 0.0  # exactly halfway between two doubles: let the slow path decide
    mant += mant & _U1
    mant >>= _U1
    if (mant >> _U53) > _U0:
        mant >>= _U1
        exp2 += 1
    if exp2 <= 0 or exp2 >= 0x7FF:
        return False, 0.0  # subnormal or overflow
    return True, math.ldexp(float(mant), int(exp2) - 1075)


_SAMPLE_LINES = 50


@jit
def _parse_number(buf, s, e, decimal_comma):
    """Validate the token buf[s:e] and convert it when the fast path is exact.

    Returns (status, value): 0 converted, 1 valid but needs the slow (correctly rounded) path,
    2 not a number, 3 empty.
    """
    if s >= e:
        return 3, 0.0
    i = s
    neg = False
    c = buf[i]
    if c == 43 or c == 45:  # + -
        neg = c == 45
        i += 1
    m = 0
    big = False
    scale = 0
    ndigits = 0
    while i < e and 48 <= buf[i] <= 57:
        if m < 100000000000000000:  # 1e17: m*10+9 still fits in int64
            m = m * 10 + (np.int64(buf[i]) - 48)
        else:
            big = True
            scale += 1
        ndigits += 1
        i += 1
    if i < e and (buf[i] == 46 or (decimal_comma and buf[i] == 44)):  # . or ,
        i += 1
        while i < e and 48 <= buf[i] <= 57:
            if m < 100000000000000000:
                m = m * 10 + (np.int64(buf[i]) - 48)
                scale -= 1
            else:
                big = True
            ndigits += 1
            i += 1
    if ndigits == 0:
        return 2, 0.0
    if i < e and (buf[i] == 101 or buf[i] == 69):  # e E
        i += 1
        eneg = False
        if i < e and (buf[i] == 43 or buf[i] == 45):
            eneg = buf[i] == 45
            i += 1
        ed = 0
        ex = 0
        while i < e and 48 <= buf[i] <= 57:
            if ex < 100000:
                ex = ex * 10 + (np.int64(buf[i]) - 48)
            ed += 1
            i += 1
        if ed == 0:
            return 2, 0.0
        scale += -ex if eneg else ex
    if i != e:
        return 2, 0.0
    if m == 0:
        return 0, (-0.0 if neg else 0.0)
    if big:
        return 1, 0.0
    if m > 9007199254740992 or scale < -22 or scale > 22:
        ok, v = _eisel_lemire(m, scale)
        if not ok:
            return 1, 0.0
        return 0, (-v if neg else v)
    v = float(m)
    if scale >= 0:
        v = v * _P10[scale]
    else:
        v = v / _P10[-scale]
    return 0, (-v if neg else v)


@jit_inline
def _note_bad(bad, nbad, lineno, code, arg, t0, t1):
    """Record bad line number ``nbad``: (line, code, arg, token start, token end)."""
    bad[nbad, 0] = lineno
    bad[nbad, 1] = code
    bad[nbad, 2] = arg
    bad[nbad, 3] = t0
    bad[nbad, 4] = t1
    return nbad + 1


@jit_inline
def _copy_slow(buf, fs, fe, vals, r, slow_buf, slow_idx, nslow, slen):
    """Append the NaN-marked tokens of row ``r`` to slow_buf (',' made '.', space-separated)
    and their flat index into vals to slow_idx. Returns the new (nslow, slen)."""
    nsel = vals.shape[1]
    for k in range(nsel):
        if np.isnan(vals[r, k]):
            slow_idx[nslow] = r * nsel + k
            nslow += 1
            for q in range(fs[k], fe[k]):
                c = buf[q]
                slow_buf[slen] = 46 if c == 44 else c
                slen += 1
            slow_buf[slen] = 32
            slen += 1
    return nslow, slen


@jit
def _parse_lines(
    buf, start, line0, delim, ncols, cols, comma, vals, row_line, slow_buf, slow_idx, bad, counts
):
    """Parse the data lines of ``buf`` (uint8; as plain Python also bytes) from byte ``start``.

    delim: byte value of the delimiter, 0 for runs of blanks. ncols: expected field count, or -1
    to take it from the first data line. cols: (3,) int64 0-based columns of x, y, z, or (4,)
    with the ``value`` column last (as plain Python also a list). comma: whether a decimal
    comma is allowed. line0: the 1-based number of the line that starts at ``start``.
    Outputs: vals (R, len(cols)) float64 and row_line (R,) int64 per good row; slow tokens
    copied to slow_buf (space-separated, ',' made '.') with their flat index into vals in
    slow_idx; bad lines in the rows of bad (line, code, arg = field count or column slot,
    token start, token end).
    counts gets [rows, slow tokens, bad lines, slow_buf length, ncols].

    The splitting of a line stays in this loop (not in a helper): as helpers, numba's code for
    it ran 4-15 % slower.
    """
    n = len(buf)
    nsel = len(cols)
    fs = np.zeros(nsel, dtype=np.int64)
    fe = np.zeros(nsel, dtype=np.int64)
    nrow = 0
    nslow = 0
    nbad = 0
    slen = 0
    lineno = line0 - 1
    pos = start
    while pos < n:
        ls = pos
        le = pos
        while le < n and buf[le] != 10:
            le += 1
        pos = le + 1
        lineno += 1
        while le > ls and buf[le - 1] == 13:
            le -= 1
        for k in range(nsel):
            fs[k] = -1
            fe[k] = -1
        nf = 0
        i = ls
        if delim == 0:
            while True:
                while i < le and (buf[i] == 32 or buf[i] == 9):
                    i += 1
                if i >= le or buf[i] == 35:
                    break
                if buf[i] == 34:
                    s = i + 1
                    j = s
                    while j < le and buf[j] != 34:
                        j += 1
                    f_end = j
                    i = j + 1 if j < le else j
                else:
                    s = i
                    while i < le and buf[i] != 32 and buf[i] != 9 and buf[i] != 35:
                        i += 1
                    f_end = i
                for k in range(nsel):
                    if cols[k] == nf:
                        fs[k] = s
                        fe[k] = f_end
                nf += 1
        else:
            j = ls
            while j < le and (buf[j] == 32 or buf[j] == 9):
                j += 1
            if j < le and buf[j] != 35:
                while True:
                    s = i
                    inq = False
                    while i < le:
                        c = buf[i]
                        if c == 34:
                            inq = not inq
                        elif not inq and (c == delim or c == 35):
                            break
                        i += 1
                    f_end = i
                    while s < f_end and (buf[s] == 32 or buf[s] == 9):
                        s += 1
                    while f_end > s and (buf[f_end - 1] == 32 or buf[f_end - 1] == 9):
                        f_end -= 1
                    if f_end - s >= 2 and buf[s] == 34 and buf[f_end - 1] == 34:
                        s += 1
                        f_end -= 1
                    for k in range(nsel):
                        if cols[k] == nf:
                            fs[k] = s
                            fe[k] = f_end
                    nf += 1
                    if i >= le or buf[i] == 35:
                        break
                    i += 1
        if nf == 0:
            continue
        if ncols < 0:
            ncols = nf
        if nf != ncols:
            nbad = _note_bad(bad, nbad, lineno, _BAD_FIELD_COUNT, nf, ls, le)
            continue
        ok = True
        nslow_row = 0
        for k in range(nsel):
            status, v = _parse_number(buf, fs[k], fe[k], comma)
            if status == 0:
                vals[nrow, k] = v
            elif status == 1:
                nslow_row += 1
                vals[nrow, k] = np.nan
            else:
                code = _BAD_NUMBER if status == 2 else _BAD_EMPTY
                nbad = _note_bad(bad, nbad, lineno, code, k, fs[k], fe[k])
                ok = False
                break
        if not ok:
            continue
        if nslow_row > 0:
            nslow, slen = _copy_slow(buf, fs, fe, vals, nrow, slow_buf, slow_idx, nslow, slen)
        row_line[nrow] = lineno
        nrow += 1
    counts[0] = nrow
    counts[1] = nslow
    counts[2] = nbad
    counts[3] = slen
    counts[4] = ncols


# ----------------------------------------------------------------------------------------------
# Python side: sampling the first lines


def _decode(raw: bytes) -> str:
    """A header line as text: UTF-8, else Latin-1 (older Windows exports)."""
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def _strip_comment(line: str) -> str:
    if "#" not in line:  # (the loops below cost ~1 ms a tiny file, in every tile of a batch)
        return line
    if '"' not in line:
        return line[: line.index("#")]
    inq = False
    for i, ch in enumerate(line):
        if ch == '"':
            inq = not inq
        elif ch == "#" and not inq:
            return line[:i]
    return line


def _split(line: str, delim: str | None) -> list[str]:
    """Split one (comment-stripped) line like the kernel does; quotes removed."""
    if delim is None:
        out = []
        for m in re.finditer(r'"([^"]*)"?|[^\s"]+', line):
            out.append(m.group(1) if m.group(0).startswith('"') else m.group(0))
        return out
    if '"' not in line:
        return [f.strip(" \t") for f in line.split(delim)]
    fields, cur, inq = [], [], False
    for ch in line:
        if ch == '"':
            inq = not inq
            cur.append(ch)
        elif ch == delim and not inq:
            fields.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    fields.append("".join(cur))
    out = []
    for f in fields:
        f = f.strip(" \t")
        if len(f) >= 2 and f[0] == '"' and f[-1] == '"':
            f = f[1:-1]
        out.append(f)
    return out


def _count_outside_quotes(line: str, ch: str) -> int:
    if '"' not in line:
        return line.count(ch)
    n, inq = 0, False
    for c in line:
        if c == '"':
            inq = not inq
        elif c == ch and not inq:
            n += 1
    return n


def detect_delimiter(lines: list[str]) -> str | None:
    """The delimiter of the sampled (comment-stripped) lines: ';', ',', tab, or None for blanks.

    A candidate must occur on most lines and split most of them into the same number (> 1) of
    fields; among those,
    the one that yields the most numbers wins (a decimal comma counts as a number for every
    delimiter but ','), ties going to ';' then ',' then tab then blanks. So "1,5;2,5" is ';' with
    decimal commas, "1,5<TAB>2,5" is tab, and "1, 2, 3" is ','.
    """
    best, best_score = None, -1
    data_lines = lines[1:] if len(lines) > 1 else lines
    for cand in (";", ",", "\t", None):
        if (
            cand is not None
            and sum(_count_outside_quotes(ln, cand) > 0 for ln in lines) < len(lines) / 2
        ):
            continue
        splits = [_split(line, cand) for line in data_lines]
        counts = Counter(len(fields) for fields in splits)
        ncols, agreeing = counts.most_common(1)[0]
        # Most lines must agree on the field count (a few bad rows are reported later).
        if ncols < 2 or agreeing < 0.5 * len(splits):
            continue
        score = sum(
            _is_number(f, cand != ",") for fields in splits if len(fields) == ncols for f in fields
        )
        if score > best_score:
            best, best_score = cand, score
    return best


def _uses_decimal_comma(lines: list[str], delim: str | None) -> bool:
    """Whether numbers are written with a decimal comma: always allowed with ';' (as in
    European spreadsheets); with tab or blanks only if the numbers use ',' and never '.'."""
    if delim == ";":
        return True
    if delim == ",":
        return False
    tokens = [f for line in lines for f in _split(line, delim) if _is_number(f, True)]
    return any("," in t for t in tokens) and not any("." in t for t in tokens)


def _is_number(field: str, decimal_comma: bool) -> bool:
    return bool((_NUMBER_COMMA_RE if decimal_comma else _NUMBER_RE).match(field.strip()))


def _delim_name(delim: str | None) -> str:
    return {None: "blanks", ",": "comma", ";": "semicolon", "\t": "tab"}[delim]


def _resolve_column(spec, role: str, header: list[str] | None, ncols: int, source: str) -> int:
    """0-based column of ``spec`` (name or 1-based index), or of the usual names for ``role``."""
    seen = ", ".join(header) if header is not None else f"{ncols} unnamed columns"
    param = role
    if spec is not None:
        text = str(spec).strip()
        if isinstance(spec, int) or text.isdigit():
            idx = int(text)
            if idx < 1:
                raise InputError(
                    f"{source}: --{role} {text}: column indices are 1-based", param=param
                )
            if idx > ncols:
                raise InputError(
                    f"{source}: --{role} {text}: the file has only {ncols} columns ({seen})",
                    param=param,
                )
            return idx - 1
        if header is None:
            raise InputError(
                f"{source}: --{role} {text!r} names a column, but the file has no header line "
                f"({ncols} columns); give a 1-based column number",
                param=param,
            )
        lowered = [h.strip().lower() for h in header]
        if text.lower() in lowered:
            return lowered.index(text.lower())
        raise InputError(
            f"{source}: no column named {text!r} for --{role} (columns: {seen})", param=param
        )
    if header is None:
        default = {"x": 0, "y": 1, "z": 2}[role]
        if default >= ncols:
            raise InputError(
                f"{source}: no {role} column: the file has {ncols} column(s) and no header; "
                f"pass --{role} with a column number",
                param=param,
            )
        return default
    names = {"x": X_NAMES, "y": Y_NAMES, "z": Z_NAMES}[role]
    lowered = [h.strip().lower() for h in header]
    for name in names:
        if name in lowered:
            return lowered.index(name)
    raise InputError(
        f"{source}: no {role} column found in the header (columns: {seen}); "
        f"pass --{role} NAME or a 1-based column number",
        param=param,
    )


def _bad_message(code, arg, token, lineno, header, cols, expected):
    """'line N: reason' for one bad row."""
    if code == _BAD_FIELD_COUNT:
        return f"line {lineno}: {arg} fields where {expected} were expected"
    k = int(arg)
    role = ("x", "y", "z", "value")[k]
    col = int(cols[k]) + 1
    name = f"column {col}" + (f" {header[cols[k]]!r}" if header is not None else "") + f" ({role})"
    if code == _BAD_EMPTY:
        return f"line {lineno}: {name} is empty"
    if code == _BAD_TOO_LARGE:
        return (
            f"line {lineno}: {token} in {name} lies beyond +-{COORD_LIMIT:g} (differences of "
            f"such coordinates overflow)"
        )
    shown = token if len(token) <= _TOKEN_SHOWN else token[: _TOKEN_SHOWN - 3] + "..."
    if code == _BAD_NONFINITE or token.strip().lower() in _NONFINITE:
        return f"line {lineno}: {shown!r} in {name} is not a finite number"
    return f"line {lineno}: {shown!r} in {name} is not a number"


@dataclass
class _Layout:
    """How the data lines of a text file are read: found from its first lines."""

    start: int  # byte offset of the first data line
    line0: int  # its 1-based line number
    delim: str | None  # ';', ',', tab, or None for runs of blanks
    decimal_comma: bool
    header: list[str] | None
    ncols: int
    cols: np.ndarray  # (3,) int64: 0-based columns of x, y, z; (4,): the value column last
    notes: list = field(default_factory=list)  # info lines (a z column taken by elimination)


def _sample_lines(data: bytes, source: str):
    """The first content lines (comments and blank lines left out), for header and delimiter:
    (lines, byte offset of the first, its line number, offset just past it)."""
    sample: list[str] = []
    first_offset = None
    first_lineno = 0
    header_end = 0
    offset = 0
    lineno = 0
    while offset < len(data) and len(sample) < _SAMPLE_LINES:
        nl = data.find(b"\n", offset, offset + MAX_LINE_BYTES + 2)
        end = len(data) if nl < 0 else nl
        lineno += 1
        if end - offset > MAX_LINE_BYTES + 1:  # (+1: a "\r" before the "\n")
            raise InputError(
                f"{source}, line {lineno}: more than {MAX_LINE_BYTES:,} bytes (1 MiB) without "
                f"a line break: not delimited point text"
            )
        raw = _decode(data[offset:end]).rstrip("\r")
        content = _strip_comment(raw)
        if content.strip():
            if first_offset is None:
                first_offset, first_lineno, header_end = offset, lineno, end + 1
            sample.append(content)
        offset = end + 1
    if not sample:
        if re.fullmatch(rb"\s*", data):
            raise InputError(f"{source}: the file is empty")
        raise InputError(f"{source}: no data: the file holds only comments and blank lines")
    return sample, first_offset, first_lineno, header_end


def _layout(data: bytes, source: str, x, y, z, value=None) -> _Layout:
    """Delimiter, decimal comma, header and the x, y, z columns (and the ``value`` column,
    named or numbered as x, y, z are), from the first lines."""
    sample, first_offset, first_lineno, header_end = _sample_lines(data, source)
    delim = detect_delimiter(sample)
    decimal_comma = _uses_decimal_comma(sample, delim)
    first_fields = _split(sample[0], delim)
    has_header = not any(_is_number(f, decimal_comma) for f in first_fields) and any(
        f.strip() for f in first_fields
    )
    header = [f.strip() for f in first_fields] if has_header else None
    ncols = len(first_fields)
    if has_header and len(sample) == 1:
        raise InputError(f"{source}: the file has a header ({', '.join(header)}) but no data rows")
    notes: list[str] = []
    roles = [_resolve_column(spec, role, header, ncols, source)
             for spec, role in ((x, "x"), (y, "y"))]  # fmt: skip
    roles.append(_z_column(z, header, ncols, source, roles, sample, delim, decimal_comma, notes))
    cols = np.array(roles, dtype=np.int64)
    if len(set(cols.tolist())) < 3:
        raise InputError(
            f"{source}: x, y and z must be three different columns (got columns "
            f"{', '.join(str(c + 1) for c in cols)})"
        )
    if value is not None:  # a fourth column read alongside (it may be one of x, y, z)
        cols = np.append(cols, _resolve_column(value, "value", header, ncols, source))
    return _Layout(
        start=header_end if has_header else first_offset,
        line0=first_lineno + 1 if has_header else first_lineno,
        delim=delim,
        decimal_comma=decimal_comma,
        header=header,
        ncols=ncols,
        cols=cols,
        notes=notes,
    )


def _z_column(z, header, ncols, source, xy_cols, sample, delim, decimal_comma, notes) -> int:
    """The z column: named or recognised as usual; else, in a file with a header, the one
    numeric column left besides x and y (an info line names it)."""
    if z is not None or header is None:
        return _resolve_column(z, "z", header, ncols, source)
    lowered = [h.strip().lower() for h in header]
    if any(name in lowered for name in Z_NAMES):
        return _resolve_column(z, "z", header, ncols, source)
    row = _split(sample[1], delim) if len(sample) > 1 else []
    named = row[: len(header)]  # (a field beyond the header has no name to give it)
    numeric = [k for k, f in enumerate(named) if k not in xy_cols and _is_number(f, decimal_comma)]
    if len(numeric) != 1:
        return _resolve_column(z, "z", header, ncols, source)  # the usual error
    k = numeric[0]
    notes.append(f"{source}: no z column named; taking the one other numeric column, "
                 f"{header[k]!r}, as z")  # fmt: skip
    return k


#: Header names that mean degrees of longitude and latitude (also 0..360 longitudes).
LON_NAMES = ("lon", "long", "longitude", "lng")
LAT_NAMES = ("lat", "latitude")


def degree_columns(lay) -> bool:
    """Whether the x and y columns are named as longitude and latitude."""
    if lay.header is None:
        return False
    xname, yname = (lay.header[int(c)].strip().lower() for c in lay.cols[:2])
    return xname in LON_NAMES and yname in LAT_NAMES


def _convert_slow(text: bytes, n: int) -> np.ndarray:
    """The ``n`` space-separated tokens of ``text``, correctly rounded."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            parsed = np.fromstring(text, dtype=np.float64, sep=" ")
        except ValueError:
            parsed = np.empty(0)
    if parsed.shape[0] != n:  # cannot happen for validated tokens; stay correct anyway
        parsed = np.array([float(t) for t in text.split()], dtype=np.float64)
    return parsed


def _parse_data(data: bytes, lay: _Layout):
    """Run the kernel over the data lines: (vals, row_line, bad (nbad, 5) int64)."""
    buf = np.frombuffer(data, dtype=np.uint8)
    nlines = int(np.count_nonzero(buf[lay.start :] == 10)) + 1
    vals = np.empty((nlines, len(lay.cols)), dtype=np.float64)
    row_line = np.empty(nlines, dtype=np.int64)
    slow_buf = np.empty(max(len(data) - lay.start, 0) + 4 * nlines + 8, dtype=np.uint8)
    slow_idx = np.empty(len(lay.cols) * nlines, dtype=np.int64)
    bad = np.empty((nlines, 5), dtype=np.int64)
    counts = np.zeros(5, dtype=np.int64)
    delim = 0 if lay.delim is None else ord(lay.delim)
    cols = lay.cols
    if running_python():
        # as plain Python the kernel indexes bytes and a list about twice as fast as arrays;
        # their items are the same ints, so are its answers
        buf, cols = bytes(data), cols.tolist()
    _parse_lines(
        buf,
        lay.start,
        lay.line0,
        delim,
        lay.ncols,
        cols,
        lay.decimal_comma,
        vals,
        row_line,
        slow_buf,
        slow_idx,
        bad,
        counts,
    )
    nrow, nslow, nbad, slen = (int(c) for c in counts[:4])
    vals = vals[:nrow]
    if nslow:
        vals.reshape(-1)[slow_idx[:nslow]] = _convert_slow(slow_buf[:slen].tobytes(), nslow)
    return vals, row_line[:nrow], bad[:nbad]


def _bad_rows(data: bytes, vals, row_line, bad):
    """The rows that cannot be used: the kernel's bad lines, the rows with a value that came
    back infinite (an overflowing token, 1e999, passes the syntax check) and those whose x or y
    lies beyond COORD_LIMIT. Returns (good vals, number of bad rows, the first three as (line,
    code, arg, token))."""
    bads = [(int(b[0]), int(b[1]), int(b[2]), _decode(data[b[3] : b[4]])) for b in bad[:3].tolist()]
    if all_usable(vals) and (vals.shape[1] == 3 or np.isfinite(vals[:, 3]).all()):
        return vals, len(bad), bads
    nonfinite = ~np.isfinite(vals)
    unusable = nonfinite.any(axis=1) | beyond_limit(vals)
    n_unusable = int(unusable.sum())
    if n_unusable:
        for r in np.flatnonzero(unusable)[:3]:
            if nonfinite[r].any():
                k = int(np.flatnonzero(nonfinite[r])[0])
                bads.append((int(row_line[r]), _BAD_NONFINITE, k, repr(float(vals[r, k]))))
            else:
                k = 0 if abs(vals[r, 0]) > COORD_LIMIT else 1
                bads.append((int(row_line[r]), _BAD_TOO_LARGE, k, repr(float(vals[r, k]))))
        bads.sort()
        vals = vals[~unusable]
    return vals, len(bad) + n_unusable, bads[:3]


def parse_text_bytes(
    data: bytes,
    source: str,
    *,
    x=None,
    y=None,
    z=None,
    skip_bad_rows: bool = False,
    layout_out: list | None = None,
    value=None,
) -> tuple[np.ndarray, list[str], int]:
    """Parse delimited text into (xyz (N, 3) float64, warnings, n_bad_rows); with ``value`` (a
    column name or 1-based number) the array is (N, 4), that column last (a row whose value is
    not a number is a bad row, as for x, y, z).

    Raises InputError for an empty file, a header without rows, unknown columns and (unless
    ``skip_bad_rows``) the first row that does not parse.
    """
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    if b"\x00" in data[:4096]:
        raise InputError(f"{source}: looks like a binary file, not delimited text")
    lay = _layout(data, source, x, y, z, value)
    if layout_out is not None:
        layout_out.append(lay)
    vals, n_bad, bads = _bad_rows(data, *_parse_data(data, lay))

    warnings_out: list[str] = []
    if n_bad:
        messages = [
            _bad_message(b[1], b[2], b[3], b[0], lay.header, lay.cols, lay.ncols) for b in bads
        ]
        if not skip_bad_rows:
            more = f" (and {n_bad - 1} more bad rows)" if n_bad > 1 else ""
            raise InputError(
                f"{source}, {messages[0]}{more}; use --skip-bad-rows to skip such rows",
                param="skip_bad_rows",
            )
        warnings_out.append(f"{source}: skipped {n_bad} bad row(s): {'; '.join(messages)}")
    if vals.shape[0] == 0:
        if n_bad:
            raise InputError(f"{source}: no valid rows (all {n_bad} rows are bad)")
        raise InputError(f"{source}: the file has a header but no data rows")
    return np.ascontiguousarray(vals), warnings_out, n_bad


def read_prj_sidecar(path: str):
    """The text of ``<stem>.prj`` next to ``path`` (any case of the extension), or None."""
    stem, _ = os.path.splitext(path)
    for ext in (".prj", ".PRJ", ".Prj"):
        candidate = stem + ext
        if os.path.isfile(candidate):
            with open(candidate, encoding="utf-8", errors="replace") as fh:
                return candidate, fh.read()
    return None


def read_text(path: str, *, stream=None, x=None, y=None, z=None, skip_bad_rows=False, value=None):
    """Read one delimited text file (or ``stream`` for stdin) into a FilePoints (with
    ``value``: that column in ``FilePoints.value``)."""
    if stream is not None:
        data = stream.read()
        if isinstance(data, str):
            data = data.encode("utf-8")
    else:
        try:
            with open(path, "rb") as fh:
                data = fh.read()
        except OSError as exc:
            raise InputError(f"cannot read {path}: {exc.strerror or exc}") from None
    layout: list = []
    xyz, warns, n_bad = parse_text_bytes(data, path, x=x, y=y, z=z, skip_bad_rows=skip_bad_rows,
                                         layout_out=layout, value=value)  # fmt: skip
    values = values_from = None
    if value is not None:
        xyz, values = np.ascontiguousarray(xyz[:, :3]), np.ascontiguousarray(xyz[:, 3])
        lay = layout[0]
        col = int(lay.cols[3])
        values_from = lay.header[col] if lay.header is not None else f"column {col + 1}"
    crs = None
    crs_problem = None
    if stream is None:
        sidecar = read_prj_sidecar(path)
        if sidecar is not None:
            prj_path, text = sidecar
            if not text.strip():
                crs_problem = f"{prj_path} is empty"
            else:
                try:
                    crs = parse_known_crs(text, what=prj_path)
                except CRSError as exc:
                    crs_problem = str(exc)
    return FilePoints(
        xyz=xyz,
        crs=crs,
        crs_problem=crs_problem,
        warnings=warns,
        n_bad_rows=n_bad,
        n_filtered=0,
        notes=layout[0].notes,
        degrees_by_name=degree_columns(layout[0]),
        value=values,
        value_field=values_from,
    )
