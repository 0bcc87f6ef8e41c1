"""Compiled parser of the numeric tables of text dumps (issue 14: reading ≤ 0.2 s).

``parse_rows(buf, start, end, n, ncol)`` parses the n rows of ``buf[start:end]`` (each ending
in a newline) of ``ncol`` blank- or tab-separated decimal numbers into an ``(n, ncol)``
float64 array.  The block is cut at newlines into up to 64 chunks parsed in parallel (numba
``prange``), each chunk's first row known from a count of the newlines before it; every row
is parsed on its own, so the result does not depend on the thread count.
``nth_newline`` finds where the n rows end (a vectorised count, 4 MB at a time).

Bit for bit what ``np.loadtxt`` and ``float()`` give, by construction:

* A token ``[+-]digits[.digits][(e|E)[+-]digits]`` of at most 19 digits, whose digits make
  an integer M ≤ 2^53 and whose decimal exponent k has |k| ≤ 22 is M·10^k or M/10^-k: both operands
  are exact doubles, so the one IEEE operation is correctly rounded (Clinger's fast path),
  as are numpy's and Python's parsers.  ``%.10g`` output, as LIGGGHTS writes, is always
  on this path unless a value is below about 1e-13 or above 1e22.
* A syntactically valid token off that path (more digits, a larger exponent) marks its
  row 1: the caller parses those rows with ``float()`` (correctly rounded, David Gay).
* Anything else (another separator than blank or tab, a carriage return, ``nan``, ``inf``,
  ``_``, a row with another count of values) marks its row 2: the caller falls back to the
  reference parser, which names the line and what is wrong in it.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

_POW10 = np.array([float(10 ** k) for k in range(23)])   # exact doubles


@njit(cache=True, inline="always")
def _row(buf, p, ncol, pow10, out, r):
    """Parse the row starting at p (it ends at a newline, which must come); returns
    (offset after the newline, flag)."""
    c = 0
    f = 0
    slow = 0
    while True:
        while buf[p] == 32 or buf[p] == 9:
            p += 1
        if buf[p] == 10:
            break
        if c >= ncol:
            f = 2
            break
        ch = buf[p]
        neg = ch == 45
        if neg or ch == 43:
            p += 1
        mant = np.uint64(0)
        k = 0
        digits = 0
        while True:                      # integer digits
            d = np.uint64(buf[p]) - np.uint64(48)
            if d > 9:
                break
            mant = mant * np.uint64(10) + d
            digits += 1
            p += 1
        if buf[p] == 46:                 # '.', fraction digits
            p += 1
            q = p
            while True:
                d = np.uint64(buf[p]) - np.uint64(48)
                if d > 9:
                    break
                mant = mant * np.uint64(10) + d
                p += 1
            k -= p - q
            digits += p - q
        if digits == 0:
            f = 2
            break
        if digits > 19:
            slow = 1                     # mant may have wrapped: float() decides
        if (buf[p] | 32) == 101:         # 'e' or 'E'
            p += 1
            eneg = False
            if buf[p] == 45 or buf[p] == 43:
                eneg = buf[p] == 45
                p += 1
            ev = 0
            ed = 0
            while True:
                d2 = np.int64(buf[p]) - 48
                if d2 < 0 or d2 > 9:
                    break
                if ev < 100000:
                    ev = ev * 10 + d2
                ed += 1
                p += 1
            if ed == 0:
                f = 2
                break
            k += -ev if eneg else ev
        ch = buf[p]
        if not (ch == 32 or ch == 9 or ch == 10):
            f = 2
            break
        if mant > np.uint64(9007199254740992) or k > 22 or k < -22:
            v = 0.0
            slow = 1
        elif k >= 0:
            v = np.float64(mant) * pow10[k]
        else:
            v = np.float64(mant) / pow10[-k]
        out[r, c] = -v if neg else v
        c += 1
    if f == 0 and c != ncol:
        f = 2
    while buf[p] != 10:                  # a bad row: on to its end
        p += 1
    return p + 1, (f if f == 2 else slow)


@njit(cache=True, parallel=True)
def _parse(buf, bounds, first, ncol, pow10, out, flag, starts):
    for c in prange(bounds.shape[0] - 1):
        p = bounds[c]
        stop = bounds[c + 1]
        r = first[c]
        while p < stop:
            starts[r] = p
            p, flag[r] = _row(buf, p, ncol, pow10, out, r)
            r += 1


def parse_rows(buf, start: int, end: int, n: int, ncol: int):
    """(values, flags, starts) of the n rows buf[start:end], each ending in a newline (the
    caller checked that): flags 0 parsed, 1 parse with ``float()``, 2 not a plain number
    row; starts: each row's offset.  The block is cut at newlines into chunks parsed in
    parallel, each chunk's first row known from a count of newlines."""
    a = np.frombuffer(buf, dtype=np.uint8)
    out = np.empty((n, ncol), dtype=np.float64)
    flag = np.zeros(n, dtype=np.uint8)
    starts = np.empty(n, dtype=np.int64)
    if n == 0:
        return out, flag, starts
    nchunk = max(1, min(64, (end - start) >> 16))
    bounds = [start]
    for k in range(1, nchunk):
        q = buf.find(b"\n", start + (end - start) * k // nchunk, end)
        if q >= bounds[-1]:
            bounds.append(q + 1)
    bounds.append(end)
    bounds = np.array(sorted(set(bounds)), dtype=np.int64)
    counts = [np.count_nonzero(a[lo:hi] == 10) for lo, hi in zip(bounds[:-1], bounds[1:])]
    first = np.zeros(len(bounds) - 1, dtype=np.int64)
    np.cumsum(counts[:-1], out=first[1:])
    _parse(a, bounds, first, ncol, _POW10, out, flag, starts)
    return out, flag, starts


def nth_newline(buf, start: int, n: int):
    """(end, count): end is the offset after the n-th newline from start, or -1 when buf
    holds only count < n of them.  Counted 4 MB at a time (vectorised compare)."""
    a = np.frombuffer(buf, dtype=np.uint8)
    have, pos, step = 0, start, 1 << 22
    while pos < a.shape[0]:
        seg = a[pos:pos + step] == 10
        k = int(np.count_nonzero(seg))
        if have + k >= n:
            return pos + int(np.flatnonzero(seg)[n - have - 1]) + 1, n
        have += k
        pos += step
    return -1, have


def count_newlines(buf, start: int, stop: int) -> int:
    """Newlines in buf[start:stop] (buf: bytes, bytearray or mmap)."""
    return int(np.count_nonzero(np.frombuffer(buf, dtype=np.uint8)[start:stop] == 10))


@njit(cache=True)
def first_not_integral(a, lo, hi):
    """Index of the first value of a that is not an integer in [lo, hi] (NaN included), or -1:
    the check of id columns read as float64, in one pass."""
    for k in range(a.shape[0]):
        v = a[k]
        if not (v >= lo and v <= hi) or v != math.floor(v):
            return k
    return -1
