"""Numbers to text with numpy: the bytes of ``printf`` fixed-point formats for whole arrays.

The writers format millions of numbers per study (a Motive export of 3,600 frames has 36,000);
Python's ``%`` costs about 0.2 µs a number. :func:`format_rows` gives the same bytes for the
formats the writers use, ``%[w].[d]f`` and ``%d``, computed on whole columns:

* ``%.{d}f``: the value is rounded to ``d`` decimals as C's ``printf`` does, i.e. the exact
  binary value rounded half to even. ``k = rint(v 10^d)`` is that integer unless ``v 10^d``
  lies within rounding error of a half-integer; those few cells are rounded exactly
  (:class:`fractions.Fraction`). The sign is the sign bit of ``v`` (``-0.000000`` for a
  small negative value, as ``printf`` writes it). A width pads on the left with spaces.
* ``%d`` of a float truncates towards zero (Python's ``%d``).

NaN cells are written as the caller's ``nan`` text. Anything else (another format, an
infinite value, a magnitude beyond 2^52 after scaling) returns None and the caller formats
with Python, so the output never depends on which path ran.

Rows are built as a ``(n, width)`` byte matrix with 0 as filler, then the fillers are
dropped: :func:`format_rows` returns that matrix, :func:`matrix_bytes` the text.
"""

from __future__ import annotations

import re
from fractions import Fraction

import numpy as np

__all__ = ["format_rows", "matrix_bytes"]

_SPEC = re.compile(r"%(\d*)(?:\.(\d+))?([fd])\Z")
#: beyond this |v 10^d| a float no longer holds every integer plus a fraction
_LIMIT = float(2**52)
_MINUS, _SPACE = np.uint8(ord("-")), np.uint8(ord(" "))
_POW10 = np.array([10**p for p in range(19)], dtype=np.int64)
#: ``_DIGIT_AT[t][i]``: ASCII digit ``t`` (0 = hundreds) of ``i`` in 0..999
_DIGIT_AT = np.array([[ord(f"{i:03d}"[t]) for i in range(1000)] for t in range(3)], np.uint8)


def _parse(fmt: str):
    m = _SPEC.match(fmt)
    if m is None:
        return None
    width = int(m.group(1) or 0)
    kind = m.group(3)
    if kind == "d":
        if m.group(2) is not None:
            return None
        return ("d", 0, width)
    if m.group(2) is None:  # "%f" is "%.6f"
        return ("f", 6, width)
    d = int(m.group(2))
    if d > 15:
        return None
    return ("f", d, width)


def _cells(block: np.ndarray, kind: str, d: int, width: int, nan: bytes) -> np.ndarray | None:
    """``(w, g, n)`` bytes of one ``(n, g)`` group of columns sharing a format: character
    position first, then column (each a contiguous run of rows), right-aligned, 0 as
    filler."""
    shape = block.shape[::-1]
    x = np.ascontiguousarray(block.T).reshape(-1)
    if x.size == 0:
        return np.zeros((0,) + shape, np.uint8)
    isnan = np.isnan(x)
    has_nan = bool(isnan.any())
    if has_nan:
        x = np.where(isnan, 0.0, x)
    # an infinite value is refused below: it makes the largest magnitude infinite
    if kind == "d":
        k = np.trunc(x)
        if (np.abs(k) >= _LIMIT).any():
            return None
        ki = k.astype(np.int64)
        neg = ki < 0
        mag = np.abs(ki)
    else:
        s = x * float(10**d)
        top_s = float(np.max(np.abs(s)))
        if top_s >= _LIMIT:
            return None
        k = np.rint(s)
        # |v 10^d - s| <= ulp(s) / 2 <= 2^-53 |s|: a cell further than 2^-50 |s| from a
        # half-integer rounds like its exact value; the few closer ones are rounded exactly.
        # The bound is taken at the largest |s|: that can only add cells to round exactly
        # (which gives their printf digits too), never leave one out
        # |s - k| <= 1/2 is exact (Sterbenz), so |(|s - k| - 1/2)| is 1/2 - |s - k|, to the bit
        off = np.subtract(s, k, out=s)
        np.abs(off, out=off)
        np.subtract(0.5, off, out=off)
        amb = off <= max(top_s * 2.0**-50, 2.0**-60)
        if has_nan:
            amb &= ~isnan
        np.abs(k, out=k)
        mag = k.astype(np.int64)
        if amb.any():
            scale = 10**d
            for i in np.flatnonzero(amb):
                mag[i] = abs(round(Fraction(float(x[i])) * scale))
        neg = np.signbit(x)
    if has_nan:
        neg &= ~isnan
    # the magnitudes in 32-bit integers where they fit (half the memory, faster division)
    q = mag.astype(np.int32) if int(mag.max()) < 2**31 else mag
    if not d:
        ip = q
    elif 10**d > np.iinfo(q.dtype).max:  # every magnitude below 10^d: no integer digits
        ip = np.zeros_like(q)
    else:
        ip = q // 10**d
    # digits of the integer part (at least one)
    top = int(ip.max()) if ip.size else 0
    nd = np.ones(ip.shape, np.int8)
    for p in range(1, len(str(top))):
        nd += ip >= _POW10[p]
    n_int = int(nd.max()) if nd.size else 1
    dot = 1 if d else 0
    length = nd + neg.astype(np.int8)
    length += d + dot
    w = max(width, int(length.max()) if length.size else 1, len(nan))
    out = np.zeros((w, x.size), np.uint8)
    any_neg = bool(neg.any())
    # digit j from the right of the magnitude (decimals first), from chunks of three
    q2 = np.empty_like(q)
    c = np.empty(q.shape, np.intp)
    j = 0
    row = w - 1
    while j < d + n_int:
        np.floor_divide(q, 1000, out=q2)
        np.multiply(q2, 1000, out=c)
        np.subtract(q, c, out=c)
        q, q2 = q2, q
        for t in range(3):
            if j >= d + n_int:
                break
            if j == d and dot:
                out[row] = ord(".")
                row -= 1
            np.take(_DIGIT_AT[2 - t], c, out=out[row], mode="clip")
            if j >= d:
                p = j - d  # position in the integer part, 0 = ones
                if p > 0:
                    out[row] *= nd > p
                if p > 0 and any_neg:
                    out[row] += _MINUS * (neg & (nd == p))
            row -= 1
            j += 1
    # a sign left of the widest integer part
    if row >= 0 and any_neg:
        out[row] = _MINUS * (neg & (nd == n_int))
    if width:
        for r in range(min(width, w)):
            pos = w - 1 - r
            out[pos] += _SPACE * (length <= r)
    if has_nan:
        out *= ~isnan  # 0 in every position of a NaN cell
        if nan:
            out[w - len(nan) :, isnan] = np.frombuffer(nan, np.uint8)[:, None]
    return out.reshape((w,) + shape)


#: cells of the columns callers mark as repeating from call to call (the frame and time
#: columns of every export of a study), by format, NaN text and the column's bytes
_REPEAT_MEMO: dict[tuple, np.ndarray] = {}
_REPEAT_MEMO_SIZE = 16


def _repeat_cells(col: np.ndarray, spec: tuple, nan: bytes) -> np.ndarray | None:
    """``(w, n)`` cells of one column, remembered by its content (a column's cells depend
    on nothing else: the width of a group only adds filler, which is dropped). A column of
    one value and NaN (a constant with lost rows) is the remembered cell of that value with
    the NaN cells written in."""
    isnan = np.isnan(col)
    if len(col) > 1 and isnan.any():
        first = col[np.argmin(isnan)]
        if not np.isnan(first) and bool(((col == first) | isnan).all()):
            # one value, bit for bit (a -0.0 among 0.0 is another value)
            same = col.view(np.uint64)[~isnan] == np.array(first).view(np.uint64)
            if bool(same.all()):
                one = _repeat_cells(np.array([first]), spec, nan)
                if one is None:
                    return None
                w = max(one.shape[0], len(nan))
                out = np.zeros((w, len(col)), np.uint8)
                out[w - one.shape[0] :] = one
                out[:, isnan] = 0
                if nan:
                    out[w - len(nan) :, isnan] = np.frombuffer(nan, np.uint8)[:, None]
                return out
    key = (spec, nan, col.tobytes())
    c = _REPEAT_MEMO.get(key)
    if c is None:
        kind, d, width = spec
        c = _cells(col[:, None], kind, d, width, nan)
        if c is None:
            return None
        c = c[:, 0]
        c.flags.writeable = False
        if len(_REPEAT_MEMO) >= _REPEAT_MEMO_SIZE:
            _REPEAT_MEMO.pop(next(iter(_REPEAT_MEMO)))
        _REPEAT_MEMO[key] = c
    return c


def format_rows(
    values: np.ndarray,
    fmts: list[str],
    sep: str,
    eol: str,
    nan: str = "",
    lead: str = "",
    repeat=(),
) -> np.ndarray | None:
    """Rows ``lead + sep.join(fmt % v) + eol`` of a 2-D float array as a ``(n, width)``
    uint8 matrix with 0 as filler (see :func:`matrix_bytes`); None when a format or a value
    is outside what this module reproduces exactly (the caller then uses Python's ``%``).

    ``repeat``: indices of columns likely to recur unchanged in later calls (a frame
    counter, a time base) or to hold one value and NaN; their cells are remembered by
    content and reused."""
    v = np.asarray(values, float)
    if v.ndim != 2 or v.shape[1] != len(fmts) or len(fmts) == 0:
        return None
    specs = [_parse(f) for f in fmts]
    if any(s is None for s in specs):
        return None
    n, m = v.shape
    nan_b, sep_b, eol_b, lead_b = (s.encode("ascii") for s in (nan, sep, eol, lead))
    cells: list[np.ndarray | None] = [None] * m
    groups: dict[tuple, list[int]] = {}
    for j, s in enumerate(specs):
        if j in repeat:
            cells[j] = _repeat_cells(np.ascontiguousarray(v[:, j]), s, nan_b)
            if cells[j] is None:
                return None
        else:
            groups.setdefault(s, []).append(j)
    for (kind, d, width), cols in groups.items():
        # the group's columns as one contiguous (g, n) block (a view for a run of columns
        # of a column-major table, else gathered in one copy): _cells then takes its
        # transpose without another copy
        run = cols[-1] - cols[0] == len(cols) - 1
        c = _cells((v.T[cols[0] : cols[-1] + 1] if run else v.T[cols]).T, kind, d, width, nan_b)
        if c is None:
            return None
        for i, j in enumerate(cols):
            cells[j] = c[:, i]
    widths = [c.shape[0] for c in cells if c is not None]
    total = len(lead_b) + sum(widths) + len(sep_b) * (m - 1) + len(eol_b)
    # built character position first (contiguous rows of bytes), returned transposed
    out = np.zeros((total, n), np.uint8)
    at = 0
    for ch in lead_b:
        out[at] = ch
        at += 1
    for j, c in enumerate(cells):
        assert c is not None
        out[at : at + c.shape[0]] = c
        at += c.shape[0]
        for ch in sep_b if j < m - 1 else eol_b:
            out[at] = ch
            at += 1
    return out.T


def matrix_bytes(mat: np.ndarray) -> bytes:
    """The text of a row matrix from :func:`format_rows`: its bytes in row order, fillers
    (0) dropped."""
    # the bytes in row order, the filler deleted by bytes.translate (one pass in C; a mask
    # and a compress over the matrix take two passes and a temporary as large)
    return mat.tobytes().translate(None, b"\0")
