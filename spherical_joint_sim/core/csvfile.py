"""Rows of float64 as CSV text, fast: each value in decimal digits that read back to the same float64.

``format_rows(rows)`` turns an (N, C) float64 array into the bytes of N lines of C comma-separated
numbers. Each number is the Grisu2 digit string of Loitsch's "Printing floating-point numbers quickly
and accurately with integers" (PLDI 2010), as in nlohmann/json's ``to_chars``: 64-bit integer arithmetic
with a table of 79 cached powers of ten, computed here from exact integers at import. Grisu2 always
yields digits strictly inside the value's rounding interval (the interval is narrowed by one unit of the
64-bit intermediate on each side to absorb the error of the cached power), so ``float(s)`` and numpy
read every string back to the same float64, bit for bit. The digits are the shortest such string for
~99.8 % of random doubles (0.03 % of a simulation's values were longer); otherwise up to 17 significant
digits (1e23 is written ``9.999999999999999e+22``, -0.0007895 ``-0.0007895000000000001``). The layout is
Python's ``repr``: fixed notation for 1e-4 <= |x| < 1e16 (``0.00015``, ``12.5``, ``3.0``), else
``1.5e-05``, ``2e+16``; ``0.0``, ``-0.0``, ``inf``, ``-inf``, ``nan``. Where the digits are the
shortest the string is ``repr(x)``'s.

~0.8 us of CPU per row of 13 values, against ~4.2 us for ``"%.17g" %`` formatting of the same rows
(shared 2-core machine). The kernel compiles in ~2 s of CPU once per machine (cached like the
integration kernels; ``warmup`` compiles it).
"""
from __future__ import annotations


import numpy as np

from .jit import njit


# ---- the cached powers of ten: 10**k = f * 2**e, 2**63 <= f < 2**64, f rounded to nearest ----------
_MIN_DEC_EXP = -300
_DEC_STEP = 8
_N_POWERS = 79                                  # k = -300, -292, ..., 324


def _cached_powers():
    fs, es, ks = [], [], []
    for i in range(_N_POWERS):
        k = _MIN_DEC_EXP + _DEC_STEP * i
        num, den = (10 ** k, 1) if k >= 0 else (1, 10 ** -k)
        e = num.bit_length() - den.bit_length() - 64         # then num / den / 2**e is near [2**63, 2**64)
        while True:
            n, d = (num, den << e) if e >= 0 else (num << -e, den)
            f, r = divmod(n, d)
            if f >= 1 << 64:
                e += 1
            elif f < 1 << 63:
                e -= 1
            else:
                break
        if 2 * r >= d:                                        # round to nearest (ties up: none occur)
            f += 1
        if f == 1 << 64:                                      # (cannot happen for powers of ten)
            f, e = 1 << 63, e + 1
        fs.append(f)
        es.append(e)
        ks.append(k)
    return (np.array(fs, dtype=np.uint64), np.array(es, dtype=np.int64), np.array(ks, dtype=np.int64))


POW_F, POW_E, POW_K = _cached_powers()

_U32 = np.uint64(0xFFFFFFFF)
_HIDDEN = np.uint64(1 << 52)
_FRAC = np.uint64((1 << 52) - 1)
#: bytes per value at most: sign, 17 digits, point, "e-308" (Grisu2 gives <= 17 digits)
MAX_VALUE_BYTES = 25


@njit
def _mul_hi(xf, yf):
    """The upper 64 bits of the 128-bit product, rounded (Grisu's diy_fp multiply)."""
    a = xf >> np.uint64(32)
    b = xf & _U32
    c = yf >> np.uint64(32)
    d = yf & _U32
    ac = a * c
    bc = b * c
    ad = a * d
    bd = b * d
    tmp = (bd >> np.uint64(32)) + (ad & _U32) + (bc & _U32) + np.uint64(1 << 31)
    return ac + (ad >> np.uint64(32)) + (bc >> np.uint64(32)) + (tmp >> np.uint64(32))


@njit
def _normalize(f, e):
    """(f, e) shifted so that the top bit of f is set (f > 0)."""
    while (f >> np.uint64(63)) == np.uint64(0):
        f = f << np.uint64(1)
        e -= 1
    return f, e


@njit
def _round_weed(buf, end, dist, delta, rest, ten_k):
    """Grisu2's last step: move the last digit (buf[end - 1]) towards w while it stays inside."""
    while (rest < dist and delta - rest >= ten_k
           and (rest + ten_k < dist or dist - rest > rest + ten_k - dist)):
        buf[end - 1] -= 1
        rest += ten_k


@njit
def _grisu2(x, buf, start):
    """Digits of x > 0 (finite) into buf[start:], returns (end, decimal exponent): x ~ digits * 10**exp."""
    bits = np.float64(x).view(np.uint64)                      # (a scalar view: numba and numpy both)
    biased = np.int64(bits >> np.uint64(52))
    frac = bits & _FRAC
    if biased == 0:                                           # subnormal
        vf = frac
        ve = np.int64(1 - 1075)
    else:
        vf = frac + _HIDDEN
        ve = biased - 1075
    lower_closer = frac == np.uint64(0) and biased > 1
    # boundaries m- and m+ (halfway to the neighbours), m+ normalised, m- on m+'s exponent
    if biased == 0:
        mpf, mpe = _normalize(np.uint64(2) * vf + np.uint64(1), ve - 1)
    else:                                                     # 54 bits: the shift is known
        mpf = (np.uint64(2) * vf + np.uint64(1)) << np.uint64(10)
        mpe = ve - 11
    if lower_closer:
        mmf = np.uint64(4) * vf - np.uint64(1)
        mme = ve - 2
    else:
        mmf = np.uint64(2) * vf - np.uint64(1)
        mme = ve - 1
    mmf = mmf << np.uint64(mme - mpe)
    wf = vf << np.uint64(ve - mpe)                            # w on m+'s exponent (normalised too)
    # cached power c = 10**-k such that the product's exponent is in [-60, -32]
    ff = -60 - mpe - 1
    q = ff * 78913
    kk = (q >> 18) if q >= 0 else -((-q) >> 18)               # C's truncating division by 2**18
    if ff > 0:
        kk += 1
    idx = (-_MIN_DEC_EXP + kk + (_DEC_STEP - 1)) // _DEC_STEP
    cf = POW_F[idx]
    ce = POW_E[idx]
    dec_exp = -POW_K[idx]
    w = _mul_hi(wf, cf)
    lo = _mul_hi(mmf, cf) + np.uint64(1)                      # narrowed by one unit each side
    hi = _mul_hi(mpf, cf) - np.uint64(1)
    e = mpe + ce + 64                                         # in [-60, -32]
    sh = np.uint64(-e)
    one = np.uint64(1) << sh
    mask = one - np.uint64(1)
    delta = hi - lo
    dist = hi - w
    p1 = hi >> sh                                             # integral part (< 2**32)
    p2 = hi & mask                                            # fractional part
    # the largest power of ten <= p1, and its number of digits
    pow10 = np.uint64(1)
    n = 1
    while pow10 * np.uint64(10) <= p1:
        pow10 = pow10 * np.uint64(10)
        n += 1
    end = start
    while n > 0:
        d = p1 // pow10
        p1 = p1 - d * pow10
        buf[end] = np.uint8(48) + np.uint8(d)
        end += 1
        n -= 1
        rest = (p1 << sh) + p2
        if rest <= delta:
            _round_weed(buf, end, dist, delta, rest, pow10 << sh)
            return end, dec_exp + n
        pow10 = pow10 // np.uint64(10)
    m = 0
    while True:
        p2 = p2 * np.uint64(10)
        d = p2 >> sh
        p2 = p2 & mask
        buf[end] = np.uint8(48) + np.uint8(d)
        end += 1
        m += 1
        delta = delta * np.uint64(10)
        dist = dist * np.uint64(10)
        if p2 <= delta:
            break
    _round_weed(buf, end, dist, delta, p2, one)
    return end, dec_exp - m


@njit
def _put(buf, pos, text):
    for i in range(len(text)):
        buf[pos + i] = text[i]
    return pos + len(text)


_INF = np.frombuffer(b"inf", dtype=np.uint8).copy()
_NAN = np.frombuffer(b"nan", dtype=np.uint8).copy()
_ZERO = np.frombuffer(b"0.0", dtype=np.uint8).copy()


@njit
def format_value(x, buf, pos):
    """x as text into buf[pos:] (at least MAX_VALUE_BYTES free); returns the end. Python repr's layout."""
    if x != x:
        return _put(buf, pos, _NAN)
    if np.float64(x).view(np.uint64) >> np.uint64(63):       # the sign bit: -0.0 and negatives
        buf[pos] = 45                                         # '-'
        pos += 1
        x = -x
    if x == np.inf:
        return _put(buf, pos, _INF)
    if x == 0.0:
        return _put(buf, pos, _ZERO)
    end, exp = _grisu2(x, buf, pos)
    k = end - pos                                             # number of digits
    point = k + exp                                           # x = 0.digits * 10**point
    if -4 < point <= 16:                                      # fixed notation (as repr)
        if point >= k:                                        # digits, zeros, ".0"
            for i in range(end, pos + point):
                buf[i] = 48
            end = pos + point
            buf[end] = 46
            buf[end + 1] = 48
            return end + 2
        if point > 0:                                         # d.ddd: open a gap for the point
            for i in range(end, pos + point, -1):
                buf[i] = buf[i - 1]
            buf[pos + point] = 46
            return end + 1
        shift = 2 - point                                     # "0." and -point zeros before the digits
        for i in range(end - 1, pos - 1, -1):
            buf[i + shift] = buf[i]
        buf[pos] = 48
        buf[pos + 1] = 46
        for i in range(pos + 2, pos + shift):
            buf[i] = 48
        return end + shift
    # scientific: d[.ddd]e[+-]XX
    if k > 1:
        for i in range(end, pos + 1, -1):
            buf[i] = buf[i - 1]
        buf[pos + 1] = 46
        end += 1
    e10 = point - 1
    buf[end] = 101                                            # 'e'
    buf[end + 1] = 45 if e10 < 0 else 43
    end += 2
    if e10 < 0:
        e10 = -e10
    if e10 >= 100:
        buf[end] = 48 + e10 // 100
        end += 1
        e10 = e10 % 100
    buf[end] = 48 + e10 // 10
    buf[end + 1] = 48 + e10 % 10
    return end + 2


@njit
def _format_rows(rows, buf):
    pos = 0
    n, c = rows.shape
    for i in range(n):
        for j in range(c):
            pos = format_value(rows[i, j], buf, pos)
            buf[pos] = 44 if j < c - 1 else 10                # ',' or '\n'
            pos += 1
    return pos


def format_rows(rows) -> bytes:
    """The CSV lines (bytes, each ending in a newline) of an (N, C) array of floats."""
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    if rows.ndim != 2:
        raise ValueError(f"format_rows: expected an (N, C) array, got shape {rows.shape}")
    buf = np.empty(rows.shape[0] * rows.shape[1] * (MAX_VALUE_BYTES + 1), dtype=np.uint8)
    end = _format_rows(rows, buf)
    return buf[:end].tobytes()
